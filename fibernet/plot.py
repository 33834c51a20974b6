"""Figures as in the paper: a quantity against d/d0 during compression, one curve per run.

Quantities: sigma_c (reduced units, or MPa through a run's ``[material]``), the mean
slip-links per fiber, the slip-links, the diagonal of the orientation tensor; overlays
of van Wyk's and Toll's packing laws (:mod:`fibernet.theory`). From a sweep's summary:
the power-law index m of sigma_c ~ value^m against d/d0, and sigma_c against the swept
value at chosen d/d0.

:func:`curves`, :func:`power_law_curves` and :func:`versus_curves` extract the data
(no matplotlib needed); :func:`plot`, :func:`plot_power_law` and :func:`plot_versus`
draw and save it. matplotlib is an optional extra, imported only when a figure is drawn.
"""

from __future__ import annotations

import glob
import os

import numpy as np

from . import material, theory
from .config import FIELDS, Config
from .errors import one_line
from .output import read
from .sweep import (
    MANIFEST,
    PARAMETERS,
    POWER_LAW_CSV,
    SEED,
    SHORT_NAMES,
    SUMMARY_H5,
    SweepError,
    format_value,
    power_law,
    read_manifest,
    read_power_law,
    read_summary,
    short_name,
)
from .vocabulary import UNITS, Stage

# option value -> (observable, axis label, log axis)
QUANTITIES = {
    "sigma_c": ("sigma_c", rf"compressive stress $\sigma_c$  [{UNITS['stress'].latex}]", True),
    "Z": ("Z_mean", r"mean slip-links per fiber $\langle Z\rangle$", False),
    "nodes": ("nodes", "slip-links", False),
    **{f"a_{c}{c}": ("orientation", rf"orientation tensor $a_{{{c}{c}}}$", False) for c in "xyz"},
}
# quantities that are one element of a per-sample tensor: its index
COMPONENTS = {f"a_{c}{c}": (i, i) for i, c in enumerate("xyz")}
UNITS_CHOICES = ("reduced", "physical")
PHYSICAL_LABEL = r"compressive stress $\sigma_c$  [MPa]"
FORMATS = (".png", ".pdf", ".svg")
VAN_WYK_MATCH = 0.9
# --at's default: early, middle and late in the paper's press (d_final = 0.3); those
# off a summary's grid are left out
DEFAULT_AT = (0.8, 0.5, 0.3)
# a d/d0 of --at is on the summary's grid within this (the grid is 0.05 steps)
AT_TOLERANCE = 1e-9
INSTALL_HINT = "install it with: pip install 'fibernet[plot]'"


class PlotError(Exception):
    """A problem with the plot's inputs; ``str(e)`` is one line."""


def expand(paths) -> list[str]:
    """Files to plot: files as given, a sweep directory as its points in sweep order.

    A directory without ``sweep.json`` gives its fibernet files ordered by n_t, then
    rate, then name.
    """
    out: list[str] = []
    for path in map(os.fspath, paths):
        if not os.path.isdir(path):
            if not os.path.exists(path):
                raise PlotError(f"{path}: no such file or directory")
            out.append(path)
            continue
        if os.path.exists(os.path.join(path, MANIFEST)):
            try:
                doc = read_manifest(path)
                files = [os.path.join(path, p["file"]) for p in doc["points"]]
            except (SweepError, KeyError, TypeError) as e:
                raise PlotError(str(e)) from None
            found = [f for f in files if os.path.exists(f)]
        else:
            found = _fibernet_files(path)
        if not found:
            raise PlotError(f"{path}: no run files to plot")
        out.extend(found)
    return out


def _fibernet_files(directory: str) -> list[str]:
    keyed = []
    for f in glob.glob(os.path.join(directory, "*.h5")):
        if os.path.basename(f) == SUMMARY_H5:
            continue
        try:
            cfg = _config(read(f))
        except Exception:
            continue  # other HDF5 files may share the directory
        keyed.append(
            ((cfg.network.n_t, cfg.compress.rate, cfg.compress.speed, os.path.basename(f)), f)
        )
    return [f for _, f in sorted(keyed)]


def _config(data: dict):
    return Config.from_toml(data["config_toml"], "<stored config>")


def curves(
    paths, quantity: str = "sigma_c", units: str = "reduced"
) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """[(label, d/d0, values)] of the compression stage of each file, in order.

    Labels name n_t and/or rate where those differ between the files, else the
    file name; runs that would share a label get their seed added. ``a_xx``,
    ``a_yy``, ``a_zz`` are the diagonal of the ``orientation`` observable (shape
    (3, 3) per sample). ``units="physical"``: sigma_c in MPa, each file through the
    ``[material]`` of its stored config (:mod:`fibernet.material`).
    """
    if quantity not in QUANTITIES:
        raise PlotError(f"unknown quantity {quantity!r}; expected one of {', '.join(QUANTITIES)}")
    if units not in UNITS_CHOICES:
        raise PlotError(f"unknown units {units!r}; expected one of {', '.join(UNITS_CHOICES)}")
    if units == "physical" and quantity != "sigma_c":
        raise PlotError("--units physical applies to --quantity sigma_c only")
    name = QUANTITIES[quantity][0]
    files = expand(paths)
    runs = []
    for f in files:
        data = read(f)
        try:
            cfg = _config(data)
        except Exception as e:
            raise PlotError(f"{f}: unreadable stored config ({one_line(e)})") from None
        obs = data["observables"]
        stage = np.asarray(obs["stage"]["value"])
        comp = stage == Stage.COMPRESS
        d = np.asarray(obs["d_over_d0"]["value"], dtype=float)[comp]
        if name not in obs:
            written = (
                " (written by fibernet before the orientation tensor was sampled)"
                if name == "orientation"
                else ""
            )
            raise PlotError(f"{f}: no {name} observable{written}")
        y = np.asarray(obs[name]["value"], dtype=float)[comp]
        if quantity in COMPONENTS:
            y = y[(slice(None), *COMPONENTS[quantity])]
        if units == "physical":
            scales = material.scales(cfg)
            if scales is None:
                raise PlotError(
                    f"{f}: no [material] in its stored config; --units physical needs "
                    f"one (docs/units.md)"
                )
            y = material.sigma_c_MPa(y, scales)
        if d.size == 0:
            raise PlotError(f"{f}: no compression-stage samples to plot")
        runs.append((f, data, cfg, d, y))

    swept = [k for k in SHORT_NAMES if len({r[2].get(k) for r in runs}) > 1]
    labels = []
    for f, _data, cfg, _, _ in runs:
        if swept:
            label = ", ".join(f"{SHORT_NAMES[k]} = {format_value(k, cfg.get(k))}" for k in swept)
        else:
            label = os.path.splitext(os.path.basename(f))[0]
        labels.append(label)
    out = []
    for (_f, data, _cfg, d, y), label in zip(runs, labels):
        if labels.count(label) > 1:
            label = f"{label} (seed {data['seed']})"
        if not data["complete"]:
            label += " (incomplete)"
        out.append((label, d, y))
    return out


def _prefactor(first, shape, option: str, match: float) -> float:
    """K of the overlay ``K shape(d/d0)`` that meets the curve ``first`` at d/d0 = ``match``."""
    label, d, y = first
    if not (d.min() <= match <= d.max()):
        raise PlotError(f"{option}: the first curve ({label}) does not reach d/d0 = {match}")
    order = np.argsort(d)
    y_match = float(np.interp(match, d[order], y[order]))
    if not y_match > 0:
        raise PlotError(
            f"{option}: the first curve ({label}) has sigma_c = {y_match:.3g} "
            f"at d/d0 = {match}; cannot scale to it"
        )
    return y_match / float(shape(match))


def van_wyk_curve(first: tuple[str, np.ndarray, np.ndarray], match: float = VAN_WYK_MATCH):
    """(label, d/d0, sigma) of K (phi^3 - phi0^3), phi ~ d0/d, with K set to meet ``first`` at ``match``."""
    label, d, _ = first
    k = _prefactor(first, theory.van_wyk, "--van-wyk", match)
    text = (
        rf"van Wyk $\sigma \propto \phi^3-\phi_0^3$, $\phi \propto d_0/d$ "
        rf"(scaled to {label} at $d/d_0$ = {match:g})"
    )
    return text, d, k * theory.van_wyk(d)


def toll_curve(first: tuple[str, np.ndarray, np.ndarray], n: int, match: float = VAN_WYK_MATCH):
    """(label, d/d0, sigma) of Toll's K (phi^n - phi0^n), phi ~ d0/d
    (:func:`fibernet.theory.toll`), with K set to meet ``first`` at ``match`` as
    :func:`van_wyk_curve` does; ``n``: :func:`fibernet.theory.toll_exponent` of the run."""
    label, d, _ = first

    def shape(x):
        return theory.toll(x, n)

    k = _prefactor(first, shape, "--toll", match)
    text = (
        rf"Toll $\sigma \propto \phi^{n}-\phi_0^{n}$, $\phi \propto d_0/d$ "
        rf"(scaled to {label} at $d/d_0$ = {match:g})"
    )
    return text, d, k * shape(d)


def toll_exponent_of(path) -> int:
    """Toll's exponent for the run of ``path`` (the first file of a plot): 5 where its
    stored ``network.orientation`` is ``"planar"``, else 3 (also for a config from
    before the key existed)."""
    cfg = _config(read(expand([path])[0]))
    return theory.toll_exponent(getattr(cfg.network, "orientation", None))


def _checked_out(out) -> str:
    """``out`` as a str, or PlotError for a format that cannot be written."""
    out = os.fspath(out)
    ext = os.path.splitext(out)[1].lower()
    if ext not in FORMATS:
        raise PlotError(
            f"{out}: unsupported figure format {ext or '(none)'}; use {', '.join(FORMATS)}"
        )
    return out


def _figure():
    """(Figure, Axes) to draw on; PlotError without matplotlib."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise PlotError(f"plotting needs matplotlib; {INSTALL_HINT}") from None

    # A bare Figure on the Agg canvas: no pyplot state, no display needed, and the
    # caller's own matplotlib backend is left alone.
    fig = Figure(figsize=(6.0, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def plot(
    paths,
    out,
    quantity: str = "sigma_c",
    van_wyk: bool = False,
    toll: bool = False,
    units: str = "reduced",
):
    """Draw the curves of ``paths`` and save to ``out`` (.png, .pdf or .svg); returns the
    Figure. ``van_wyk``, ``toll``: overlays scaled to the first curve at d/d0 = 0.9
    (sigma_c only); ``units``: ``"reduced"`` or ``"physical"`` (sigma_c in MPa)."""
    out = _checked_out(out)
    if van_wyk and quantity != "sigma_c":
        raise PlotError("--van-wyk applies to --quantity sigma_c only")
    if toll and quantity != "sigma_c":
        raise PlotError("--toll applies to --quantity sigma_c only")
    data = curves(paths, quantity, units)
    overlays = [van_wyk_curve(data[0])] if van_wyk else []
    if toll:
        overlays.append(toll_curve(data[0], toll_exponent_of(list(paths)[0])))
    fig, ax = _figure()
    for label, d, y in data:
        ax.plot(d, y, marker="o", markersize=2.5, linewidth=1.2, label=label)
    for (label, d, y), style in zip(overlays, ("--", ":")):
        ax.plot(d, y, linestyle=style, color="black", linewidth=1.0, label=label)
    _, ylabel, log = QUANTITIES[quantity]
    if units == "physical":
        ylabel = PHYSICAL_LABEL
    if log:
        ax.set_yscale("log", nonpositive="mask")
    ax.set_xlabel(r"$d/d_0$")
    ax.set_ylabel(ylabel)
    # compression runs from d/d0 = 1 on the left towards d_final on the right
    ax.set_xlim(1.0, min(float(d.min()) for _, d, _ in data))
    ax.legend(fontsize="small")
    fig.savefig(out)
    return fig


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


def plot_power_law(directory, out):
    """Draw :func:`power_law_curves` of ``directory`` and save to ``out``; returns the
    Figure: the least-squares m with error bars (its standard error), the local
    indices as thin lines, against d/d0 (1 on the left)."""
    out = _checked_out(out)
    parameter, data = power_law_curves(directory)
    fig, ax = _figure()
    (label, d, m, err), local = data[0], data[1:]
    ax.errorbar(d, m, yerr=_errors(err), marker="o", markersize=3, capsize=2, label=label)
    for label, d, m, _ in local:
        ax.plot(d, m, linewidth=0.8, alpha=0.7, label=label)
    ax.axhline(0.0, color="grey", linewidth=0.5)
    ax.set_xlabel(r"$d/d_0$")
    ax.set_ylabel(rf"power-law index $m$ of $\sigma_c \propto$ {short_name(parameter)}$^m$")
    ax.set_xlim(1.0, min(float(np.min(c[1])) for c in data) - 0.025)
    ax.legend(fontsize="small")
    fig.savefig(out)
    return fig


def plot_versus(directory, out, versus: str, at=None):
    """Draw :func:`versus_curves` of ``directory`` and save to ``out``; returns the
    Figure: sigma_c against the swept value on log-log axes, one curve per d/d0,
    error bars the spread over replicas where there are replicas."""
    out = _checked_out(out)
    parameter, data = versus_curves(directory, versus, at)
    fig, ax = _figure()
    for label, v, sigma, std in data:
        ax.errorbar(v, sigma, yerr=_errors(std), marker="o", markersize=3, capsize=2, label=label)
    ax.set_xscale("log", nonpositive="mask")
    ax.set_yscale("log", nonpositive="mask")
    unit = FIELDS[parameter].unit
    ax.set_xlabel(f"{parameter}" + (f"  [{unit}]" if unit not in ("", "-") else ""))
    ax.set_ylabel(QUANTITIES["sigma_c"][1])
    ax.legend(fontsize="small")
    fig.savefig(out)
    return fig
