"""Figures as in the paper: a quantity against d/d0 during compression, one curve per run.

Quantities: sigma_c (reduced units, or MPa through a run's ``[material]``), the mean
slip-links per fiber, the slip-links, the diagonal of the orientation tensor; overlays
of van Wyk's and Toll's packing laws (:mod:`fibernet.theory`).

:func:`curves` extracts the data (no matplotlib needed); :func:`plot` draws and saves
it. matplotlib is an optional extra, imported only when a figure is drawn.
"""

from __future__ import annotations

import glob
import os

import numpy as np

from . import material, theory
from .config import Config
from .errors import one_line
from .output import read
from .sweep import MANIFEST, SHORT_NAMES, SUMMARY_H5, SweepError, format_value, read_manifest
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
        keyed.append(((cfg.network.n_t, cfg.compress.rate, os.path.basename(f)), f))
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
    out = os.fspath(out)
    ext = os.path.splitext(out)[1].lower()
    if ext not in FORMATS:
        raise PlotError(
            f"{out}: unsupported figure format {ext or '(none)'}; use {', '.join(FORMATS)}"
        )
    if van_wyk and quantity != "sigma_c":
        raise PlotError("--van-wyk applies to --quantity sigma_c only")
    if toll and quantity != "sigma_c":
        raise PlotError("--toll applies to --quantity sigma_c only")
    data = curves(paths, quantity, units)
    overlays = [van_wyk_curve(data[0])] if van_wyk else []
    if toll:
        overlays.append(toll_curve(data[0], toll_exponent_of(list(paths)[0])))
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise PlotError(f"plotting needs matplotlib; {INSTALL_HINT}") from None

    # A bare Figure on the Agg canvas: no pyplot state, no display needed, and the
    # caller's own matplotlib backend is left alone.
    fig = Figure(figsize=(6.0, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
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
