"""The figures of a sweep's summary: the local and fitted power-law index m of
sigma_c ~ value^m against d/d0 (``fibernet plot DIR --power-law``), and sigma_c
against the swept value at chosen d/d0 (``--versus KEY --at ...``). The summary is
:mod:`fibernet.sweep`'s; the drawing helpers and options are :mod:`fibernet.plot`'s,
which names these functions too (``fibernet.plot.plot_power_law``).
"""

from __future__ import annotations

import os

import numpy as np

from .plot import (
    AT_TOLERANCE,
    DEFAULT_AT,
    QUANTITIES,
    PlotError,
    _checked_out,
    _figure,
    _save,
    _styled,
    check_style,
)
from .schema import FIELDS
from .sweep import (
    PARAMETERS,
    POWER_LAW_CSV,
    SEED,
    SUMMARY_H5,
    SweepError,
    format_value,
    power_law,
    read_power_law,
    read_summary,
    short_name,
)

# --------------------------------------------------------------------------
# from a sweep's summary: the power law, sigma_c against the swept value
# --------------------------------------------------------------------------


def _summary(directory) -> dict:
    try:
        return read_summary(os.fspath(directory))
    except SweepError as e:
        raise PlotError(str(e)) from None


def _positive_values(summary: dict, directory, option: str) -> str:
    """The summary's parameter, or PlotError where it has no positive swept values
    (a folder of replicas has none; the logs need v > 0)."""
    parameter = summary["parameter"]
    if parameter == SEED:
        raise PlotError(f"{option}: {directory}'s runs differ only in their seeds: no swept value")
    if any(not r["value"] > 0 for r in summary["stats"]):
        raise PlotError(
            f"{option}: {directory} sweeps {parameter} over values <= 0; log axes need v > 0"
        )
    return parameter


def power_law_curves(directory):
    """(parameter, [(label, d/d0, m, error)]): the power-law index m of sigma_c ~ v^m
    (v: the swept value) against d/d0, from ``directory``'s ``power_law.csv``, or
    computed from its ``summary.h5`` (:func:`fibernet.sweep.power_law`) where there
    is none.

    First the least-squares slope over all values, ``error`` its standard error
    ``m_se`` (NaN where undefined: two values); then the local index of each
    neighbouring pair of values, ``error`` None. Arrays in the file's d/d0 order
    (0.95 first); NaN where sigma_c <= 0 made the log undefined.
    """
    directory = os.fspath(directory)
    if os.path.isfile(os.path.join(directory, POWER_LAW_CSV)):
        try:
            rows = read_power_law(directory)
        except SweepError as e:
            raise PlotError(str(e)) from None
    else:
        if not os.path.isdir(directory):
            raise PlotError(f"{directory}: no such directory")
        if not os.path.isfile(os.path.join(directory, SUMMARY_H5)):
            raise PlotError(
                f"--power-law: {directory} has no {POWER_LAW_CSV} and no {SUMMARY_H5}; "
                f"make them with: fibernet sweep summarize {directory}"
            )
        summary = _summary(directory)
        _positive_values(summary, directory, "--power-law")
        rows = power_law(summary["points"])
    if not rows:
        raise PlotError(f"--power-law: {directory}'s summary has no grid rows to fit")
    parameter = rows[0]["parameter"]
    name = short_name(parameter)
    fits = [r for r in rows if r["kind"] == "fit"]
    lo, hi = min(r["value_lo"] for r in fits), max(r["value_hi"] for r in fits)
    out = [
        (
            f"least squares over {name} = {format_value(parameter, lo)} .. "
            f"{format_value(parameter, hi)}",
            np.array([r["d_over_d0"] for r in fits]),
            np.array([r["m"] for r in fits]),
            np.array([r["m_se"] for r in fits]),
        )
    ]
    pairs = dict.fromkeys((r["value_lo"], r["value_hi"]) for r in rows if r["kind"] == "local")
    for a, b in pairs:
        local = [
            r for r in rows if r["kind"] == "local" and (r["value_lo"], r["value_hi"]) == (a, b)
        ]
        out.append(
            (
                f"local, {name} = {format_value(parameter, a)} .. {format_value(parameter, b)}",
                np.array([r["d_over_d0"] for r in local]),
                np.array([r["m"] for r in local]),
                None,
            )
        )
    return parameter, out


def _swept_key(versus: str, parameter: str, directory) -> str:
    """The summary's parameter if ``versus`` names it (the key, its last part, or the
    sweep's name: rate, speed, length), else PlotError."""
    if versus in (parameter, short_name(parameter)) or PARAMETERS.get(versus) == parameter:
        return parameter
    raise PlotError(f"--versus {versus}: {directory} sweeps {parameter}, not {versus}")


def parse_at(text: str) -> list[float]:
    """``"0.8,0.5"`` -> ``[0.8, 0.5]``: --at's d/d0 values, PlotError on anything else."""
    out = []
    for item in str(text).split(","):
        try:
            d = float(item)
        except ValueError:
            raise PlotError(f"--at {text}: {item.strip()!r} is not a number") from None
        if not 0 < d <= 1:
            raise PlotError(f"--at {text}: d/d0 = {item.strip()} is not in (0, 1]")
        out.append(d)
    return out


def versus_curves(directory, versus: str, at=None):
    """(parameter, [(label, values, sigma_c_mean, sigma_c_std)]): sigma_c against the
    swept value, one curve per d/d0 of ``at``, from ``directory``'s ``summary.h5``.

    ``versus`` must name the summary's parameter (:func:`_swept_key`). ``at``: d/d0
    values, each on the summary's grid (PlotError otherwise); None: those of
    :data:`DEFAULT_AT` on it. Values ascending; ``sigma_c`` in k_e/(n0 r0), the mean
    over replicas and its sample standard deviation (NaN for one replica).
    """
    directory = os.fspath(directory)
    if not os.path.isdir(directory):
        raise PlotError(f"{directory}: no such directory")
    summary = _summary(directory)
    parameter = _swept_key(versus, summary["parameter"], directory)
    _positive_values(summary, directory, "--versus")
    rows = [r for r in summary["stats"] if not r["at_end"]]
    grid = sorted({r["d_over_d0"] for r in rows}, reverse=True)

    def on_grid(d):
        return any(abs(d - g) < AT_TOLERANCE for g in grid)

    if at is None:
        at = [d for d in DEFAULT_AT if on_grid(d)]
        if not at:
            raise PlotError(
                f"--versus: none of d/d0 = {', '.join(map(str, DEFAULT_AT))} is on "
                f"{directory}'s grid; choose them with --at"
            )
    for d in at:
        if not on_grid(d):
            span = f"{grid[0]:g} .. {grid[-1]:g}" if grid else "empty"
            raise PlotError(f"--at {d:g}: not on {directory}'s d/d0 grid ({span}, step 0.05)")
    out = []
    for d in at:
        here = sorted(
            (r for r in rows if abs(r["d_over_d0"] - d) < AT_TOLERANCE), key=lambda r: r["value"]
        )
        out.append(
            (
                f"$d/d_0$ = {d:g}",
                np.array([r["value"] for r in here]),
                np.array([r["sigma_c_mean"] for r in here]),
                np.array([r["sigma_c_std"] for r in here]),
            )
        )
    return parameter, out


def _errors(err):
    """yerr for errorbar: None where no error is known, 0 for the NaN ones."""
    if err is None or not np.isfinite(err).any():
        return None
    return np.where(np.isfinite(err), err, 0.0)


def plot_power_law(
    directory, out, *, title: str | None = None, style=None, overwrite: bool = False
):
    """Draw :func:`power_law_curves` of ``directory`` and save to ``out``; returns the
    Figure: the least-squares m with error bars (its standard error), the local
    indices as thin lines, against d/d0 (1 on the left). ``title``, ``style``,
    ``overwrite``: as :func:`plot`'s."""
    out = _checked_out(out, overwrite, [directory])
    check_style(style)
    parameter, data = power_law_curves(directory)
    with _styled(style):
        return _draw_power_law(parameter, data, out, title, style is not None)


def _draw_power_law(parameter, data, out, title, styled):
    fig, ax = _figure(styled)
    (label, d, m, err), local = data[0], data[1:]
    ax.errorbar(d, m, yerr=_errors(err), marker="o", markersize=3, capsize=2, label=label)
    for label, d, m, _ in local:
        ax.plot(d, m, linewidth=0.8, alpha=0.7, label=label)
    ax.axhline(0.0, color="grey", linewidth=0.5)
    ax.set_xlabel(r"$d/d_0$")
    ax.set_ylabel(rf"power-law index $m$ of $\sigma_c \propto$ {short_name(parameter)}$^m$")
    ax.set_xlim(1.0, min(float(np.min(c[1])) for c in data) - 0.025)
    ax.legend(fontsize="small")
    _save(fig, ax, title, out)
    return fig


def plot_versus(
    directory,
    out,
    versus: str,
    at=None,
    *,
    title: str | None = None,
    style=None,
    overwrite: bool = False,
):
    """Draw :func:`versus_curves` of ``directory`` and save to ``out``; returns the
    Figure: sigma_c against the swept value on log-log axes, one curve per d/d0,
    error bars the spread over replicas where there are replicas. ``title``,
    ``style``, ``overwrite``: as :func:`plot`'s."""
    out = _checked_out(out, overwrite, [directory])
    check_style(style)
    parameter, data = versus_curves(directory, versus, at)
    with _styled(style):
        return _draw_versus(parameter, data, out, title, style is not None)


def _draw_versus(parameter, data, out, title, styled):
    fig, ax = _figure(styled)
    for label, v, sigma, std in data:
        ax.errorbar(v, sigma, yerr=_errors(std), marker="o", markersize=3, capsize=2, label=label)
    ax.set_xscale("log", nonpositive="mask")
    ax.set_yscale("log", nonpositive="mask")
    unit = FIELDS[parameter].unit
    ax.set_xlabel(f"{parameter}" + (f"  [{unit}]" if unit not in ("", "-") else ""))
    ax.set_ylabel(QUANTITIES["sigma_c"][1])
    ax.legend(fontsize="small")
    _save(fig, ax, title, out)
    return fig
