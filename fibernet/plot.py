"""Figures as in the paper: a quantity against d/d0 during compression (or against the
time since the press stopped, in the hold), one curve per config.

Quantities: sigma_c (reduced units, or MPa through a run's ``[material]``), the mean
slip-links per fiber, the slip-links, the diagonal of the orientation tensor; overlays
of van Wyk's and Toll's packing laws (:mod:`fibernet.theory`). Replicas (files that
differ only in their seed) are one curve, their mean, in a band of ±1 sample standard
deviation. From a sweep's summary: the power-law index m of sigma_c ~ value^m against
d/d0, and sigma_c against the swept value at chosen d/d0.

:func:`curves` (one per file), :func:`figure_data` (what :func:`plot` draws),
:func:`power_law_curves` and :func:`versus_curves` extract the data (no matplotlib
needed); :func:`plot`, :func:`plot_power_law` and :func:`plot_versus` draw and save
it. matplotlib is an optional extra, imported only when a figure is drawn.
"""

from __future__ import annotations

import contextlib
import glob
import os
import re
from dataclasses import dataclass

import numpy as np

from . import material, theory
from .config import Config
from .errors import one_line
from .output import read
from .schema import FIELDS, SCHEMA
from .sweep import (
    MANIFEST,
    SEED,
    SHORT_NAMES,
    SUMMARY_H5,
    SweepError,
    format_value,
    read_manifest,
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
STAGES = ("compress", "hold")
SCALES = ("linear", "log")
# a legend names at most this many differing config keys, else the file names
MAX_LABEL_KEYS = 3
# legend symbols (math text) of config keys: the paper's; other keys by their last part
SYMBOLS = {
    key: text
    for key, text in {
        "network.n_t": r"$n_t$",
        "compress.rate": r"$\dot{\varepsilon}_b$",
        "compress.speed": r"$v$",
        "compress.sigma": r"$\sigma_c$",
        "box.L": r"$L$",
        "model.k_e": r"$k_e$",
        "model.k_b": r"$k_b$",
        "model.zeta": r"$\zeta$",
        "model.zeta_s": r"$\zeta_s$",
        "model.F_y": r"$F_y$",
        "model.F_y_slide": r"$F_{y,\mathrm{slide}}$",
        "model.F_y_end": r"$F_{y,\mathrm{end}}$",
        "model.n0": r"$n_0$",
        "model.r0": r"$r_0$",
        "hold.t": r"$t_\mathrm{hold}$",
    }.items()
    if key in FIELDS  # a key another version lacks is left out, not an import error
}


class PlotError(Exception):
    """A problem with the plot's inputs; ``str(e)`` is one line."""


class PlotWarning(UserWarning):
    """A file of a folder left out of a figure (a running sweep's point with no sample
    of the stage yet); ``fibernet plot`` prints it as a warning line."""


def expand(paths) -> list[str]:
    """Files to plot: files as given, a sweep directory as its points in sweep order.

    A directory without ``sweep.json`` gives its fibernet files ordered by n_t, then
    rate, then name. ``paths``: a list of paths, or one path (a string or path-like).
    """
    return [f for f, _ in _expand(paths)]


def _expand(paths) -> list[tuple[str, bool]]:
    """:func:`expand`'s files, each with whether it came from a directory."""
    if isinstance(paths, (str, bytes, os.PathLike)):
        paths = [paths]  # one file or folder, not the characters of its name
    paths = list(paths)
    if not paths:
        raise PlotError("nothing to plot: no output files or sweep directories given")
    out: list[tuple[str, bool]] = []
    for path in map(os.fspath, paths):
        if not os.path.isdir(path):
            if not os.path.exists(path):
                raise PlotError(f"{path}: no such file or directory")
            out.append((path, False))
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
        out.extend((f, True) for f in found)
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


@dataclass(frozen=True)
class _Run:
    """One file's samples of a stage: x (d/d0, or t - t_hold) and the quantity."""

    path: str
    data: dict
    cfg: Config
    x: np.ndarray
    y: np.ndarray


def _runs(paths, quantity: str, units: str, stage: str = "compress") -> list[_Run]:
    """Each file's samples of ``stage``, in :func:`expand` order (PlotError on bad input)."""
    if quantity not in QUANTITIES:
        raise PlotError(f"unknown quantity {quantity!r}; expected one of {', '.join(QUANTITIES)}")
    if units not in UNITS_CHOICES:
        raise PlotError(f"unknown units {units!r}; expected one of {', '.join(UNITS_CHOICES)}")
    if stage not in STAGES:
        raise PlotError(f"unknown stage {stage!r}; expected one of {', '.join(STAGES)}")
    if units == "physical" and quantity != "sigma_c":
        raise PlotError("--units physical applies to --quantity sigma_c only")
    name = QUANTITIES[quantity][0]
    runs = []
    for f, in_folder in _expand(paths):
        data = read(f)
        try:
            cfg = _config(data)
        except Exception as e:
            raise PlotError(f"{f}: unreadable stored config ({one_line(e)})") from None
        obs = data["observables"]
        if in_folder and not data["complete"] and not _has_stage(obs, stage):
            # a running sweep's point not that far yet: the others are what was asked for
            import warnings

            warnings.warn(f"{f}: left out, no {stage}-stage sample yet", PlotWarning, stacklevel=2)
            continue
        if not any(len(el["step"]) for el in obs.values()):
            raise PlotError(f"{f}: no sample yet (the run stopped or is still before its first)")
        if name not in obs:
            written = (
                " (written by fibernet before the orientation tensor was sampled)"
                if name == "orientation"
                else ""
            )
            raise PlotError(f"{f}: no {name} observable{written}")
        rows = _stage_rows(f, obs, cfg, stage)
        if stage == "hold":
            time = np.asarray(obs["stage"]["time"], dtype=float)
            x = time[rows] - time[rows[0]]
        else:
            x = np.asarray(obs["d_over_d0"]["value"], dtype=float)[rows]
        y = np.asarray(obs[name]["value"], dtype=float)[rows]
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
        runs.append(_Run(f, data, cfg, x, y))
    if not runs:
        raise PlotError(f"nothing to plot: no file has {stage}-stage samples yet")
    return runs


def _has_stage(obs: dict, stage: str) -> bool:
    """Whether the observables hold a sample of ``stage``."""
    code = np.asarray(obs["stage"]["value"]) if "stage" in obs else np.zeros(0)
    return bool(np.any(code == (Stage.COMPRESS if stage == "compress" else Stage.HOLD)))


def _stage_rows(path: str, obs: dict, cfg, stage: str) -> np.ndarray:
    """Sample rows of ``stage``; for the hold, led by the sample before its first (the
    compression's last, taken where the press stops: t - t_hold = 0)."""
    code = np.asarray(obs["stage"]["value"])
    if stage == "compress":
        rows = np.flatnonzero(code == Stage.COMPRESS)
        if rows.size == 0:
            raise PlotError(f"{path}: no compression-stage samples to plot")
        return rows
    rows = np.flatnonzero(code == Stage.HOLD)
    if rows.size == 0:
        why = " (its hold.t = 0: no hold stage)" if cfg.hold.t == 0 else ""
        raise PlotError(f"{path}: no hold-stage samples to plot{why}")
    if rows[0] > 0 and code[rows[0] - 1] == Stage.COMPRESS:
        rows = np.r_[rows[0] - 1, rows]
    return rows


def curves(
    paths, quantity: str = "sigma_c", units: str = "reduced"
) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """[(label, d/d0, values)] of the compression stage of each file, in order.

    Labels (plain text) name n_t and/or rate where those differ between the files,
    else the file name; runs that would share a label get their seed added. ``a_xx``,
    ``a_yy``, ``a_zz`` are the diagonal of the ``orientation`` observable (shape
    (3, 3) per sample). ``units="physical"``: sigma_c in MPa, each file through the
    ``[material]`` of its stored config (:mod:`fibernet.material`). One curve per
    file: :func:`figure_data` is what :func:`plot` draws (replicas as a mean and a
    band, math-text labels).
    """
    runs = _runs(paths, quantity, units)
    swept = [k for k in SHORT_NAMES if len({r.cfg.get(k) for r in runs}) > 1]
    labels = []
    for r in runs:
        if swept:
            label = ", ".join(f"{SHORT_NAMES[k]} = {format_value(k, r.cfg.get(k))}" for k in swept)
        else:
            label = os.path.splitext(os.path.basename(r.path))[0]
        labels.append(label)
    out = []
    for r, label in zip(runs, labels):
        if labels.count(label) > 1:
            label = f"{label} (seed {r.data['seed']})"
        if not r.data["complete"]:
            label += " (incomplete)"
        out.append((label, r.x, r.y))
    return out


# --------------------------------------------------------------------------
# what plot() draws: series (replicas as mean and band), overlays, axes
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Series:
    """One curve of a figure: the mean of its files' samples, and their spread.

    ``x``: d/d0 (compression) or t - t_hold (hold); ``y`` the quantity, the mean over
    the replicas; ``std`` their sample standard deviation (ddof = 1) at each x, None
    for one file; ``files`` the files averaged (replicas: the same config but for
    the seed).
    """

    label: str
    x: np.ndarray
    y: np.ndarray
    std: np.ndarray | None
    files: tuple[str, ...]

    @property
    def band(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(y - std, y + std), the band drawn around the mean; None for one file."""
        return None if self.std is None else (self.y - self.std, self.y + self.std)


@dataclass(frozen=True)
class FigureData:
    """Everything :func:`plot` draws, without matplotlib: :func:`figure_data`.

    ``overlays``: (label, x, y) of the van Wyk / Toll curves, dashed then dotted;
    ``xlim``, ``ylim``: (left, right) / (bottom, top) as set on the axes, None for
    matplotlib's own; ``note``: the box size and model reading, written in the
    ``note_corner`` of the axes.
    """

    series: list[Series]
    overlays: list[tuple[str, np.ndarray, np.ndarray]]
    xlabel: str
    ylabel: str
    xscale: str
    yscale: str
    xlim: tuple[float, float] | None
    ylim: tuple[float, float] | None
    title: str | None
    note: str
    note_corner: str
    stage: str


def symbol(key: str) -> str:
    """The legend text of a config key: the paper's symbol in math text where there
    is one (:data:`SYMBOLS`), else its last part where no other key shares that
    (``strand_density``), else the key (``hold.t``)."""
    if key in SYMBOLS:
        return SYMBOLS[key]
    name = short_name(key)
    shared = sum(short_name(f.key) == name for f in SCHEMA) > 1
    return _escape(key if shared else name)


def _escape(text: str) -> str:
    """Text shown as is by matplotlib (a ``$`` would start math text)."""
    return str(text).replace("$", r"\$")


def _value_text(key: str, value) -> str:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return format_value(key, value)
    return _escape(value)


def _replica_groups(runs: list[_Run]) -> list[list[int]]:
    """Indices of ``runs`` in groups of replicas (configs equal but for the seed, seeds
    distinct), groups in the order of their first file."""
    groups: list[list[int]] = []
    for i, r in enumerate(runs):
        for g in groups:
            first = runs[g[0]]
            if not set(first.cfg.changes(r.cfg)) - {SEED} and r.data["seed"] not in {
                runs[j].data["seed"] for j in g
            }:
                g.append(i)
                break
        else:
            groups.append([i])
    return groups


def _mean_and_std(members: list[_Run]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(x, mean, std) over replicas: on their common samples where they share them, else
    on the first one's x inside the range all of them cover (linear interpolation)."""
    if len(members) == 1:
        return members[0].x, members[0].y, None
    x0 = members[0].x
    if all(m.x.shape == x0.shape and np.allclose(m.x, x0, rtol=1e-9, atol=1e-12) for m in members):
        x, ys = x0, [m.y for m in members]
    else:
        lo, hi = max(m.x.min() for m in members), min(m.x.max() for m in members)
        x = x0[(x0 >= lo) & (x0 <= hi)]
        ys = []
        for m in members:
            order = np.argsort(m.x, kind="stable")
            ys.append(np.interp(x, m.x[order], m.y[order]))
    stack = np.vstack(ys)
    return x, stack.mean(axis=0), stack.std(axis=0, ddof=1)


def _swept_keys(cfgs: list) -> list[str]:
    """Config keys (schema order) whose values differ between ``cfgs``, the seed and a
    defaulted key that only follows another (model.F_y_slide = model.F_y) apart."""
    differ = {k for c in cfgs[1:] for k in cfgs[0].changes(c)} - {SEED}
    follows = {
        k
        for k in differ
        if FIELDS[k].default_from in differ
        and all(c.get(k) == c.get(FIELDS[k].default_from) for c in cfgs)
    }
    return [f.key for f in SCHEMA if f.key in differ - follows]


def _stem(paths) -> str:
    """The file name the paths share (``rate-1e-02`` of ``rate-1e-02_r0.h5``,
    ``rate-1e-02_r1.h5``), else the first one's, without ``.h5``."""
    stems = [os.path.splitext(os.path.basename(p))[0] for p in paths]
    common = re.sub(r"[-_.]?r?$", "", os.path.commonprefix(stems)) if len(stems) > 1 else ""
    return _escape(common or stems[0])


def _auto_labels(runs: list[_Run], groups: list[list[int]]) -> list[str]:
    """Each group's legend text: the config keys in which the groups differ, else the
    file name; groups that would share one get their file name added."""
    cfgs = [runs[g[0]].cfg for g in groups]
    keys = _swept_keys(cfgs)
    stems = [_stem([runs[i].path for i in g]) for g in groups]
    if 0 < len(keys) <= MAX_LABEL_KEYS:
        labels = [
            ", ".join(f"{symbol(k)} = {_value_text(k, c.get(k))}" for k in keys) for c in cfgs
        ]
    else:
        labels = list(stems)
    return [
        f"{label} ({stem})" if labels.count(label) > 1 and label != stem else label
        for label, stem in zip(labels, stems)
    ]


def _suffix(runs: list[_Run], group: list[int]) -> str:
    """`` (3 seeds)`` for replicas, `` (incomplete)`` where a file is unfinished."""
    text = f" ({len(group)} seeds)" if len(group) > 1 else ""
    if not all(runs[i].data["complete"] for i in group):
        text += " (incomplete)"
    return text


def _reading(cfg) -> str:
    """The model reading of a config, for the figure's note."""
    m = cfg.model
    if m.F_y_slide < m.F_y:
        text = "soft-slide"
    elif m.F_y_slide == m.F_y:
        text = "literal reading"
    else:
        text = r"$F_{y,\mathrm{slide}} > F_y$"
    rule = getattr(m, "yield_rule", "gate")
    return text if rule == "gate" else f"{text}, {rule} yield"


def _note(cfgs: list, bands: bool = False) -> str:
    """``$L$ = 16, literal reading``: the box edge(s) and model reading(s) of the runs;
    with ``bands``, what the bands are."""
    sizes = ", ".join(format_value("box.L", v) for v in sorted({c.box.L for c in cfgs}))
    readings = "; ".join(dict.fromkeys(_reading(c) for c in cfgs))
    band = "\nbands: ±1 s.d. over seeds" if bands else ""
    return f"$L$ = {sizes}, {readings}{band}"


def parse_limits(text, option: str) -> tuple[float, float] | None:
    """``"0.3,1"`` -> ``(0.3, 1.0)``: an axis range, two distinct finite numbers in
    either order (given as text ``LO,HI`` or as a pair), returned ascending; None
    stays None. PlotError naming ``option`` otherwise."""
    if text is None:
        return None
    items = str(text).split(",") if isinstance(text, str) else list(text)
    try:
        values = [float(v) for v in items]
    except (TypeError, ValueError):
        values = []
    if len(values) != 2 or not all(np.isfinite(values)):
        raise PlotError(f"{option} {text}: expected two numbers LO,HI, e.g. {option} 0.3,1")
    lo, hi = sorted(values)
    if lo == hi:
        raise PlotError(f"{option} {text}: the two ends are the same")
    return lo, hi


def figure_data(
    paths,
    quantity: str = "sigma_c",
    units: str = "reduced",
    *,
    van_wyk: bool = False,
    toll: bool = False,
    stage: str = "compress",
    labels=None,
    title: str | None = None,
    xscale: str | None = None,
    yscale: str | None = None,
    xlim=None,
    ylim=None,
) -> FigureData:
    """What :func:`plot` draws for ``paths``, as data (no matplotlib needed).

    One :class:`Series` per config: files that differ only in their seed
    (replicas, e.g. a sweep with ``--replicas``) are one series, the mean and
    ±1 sample standard deviation over them. ``stage``: ``"compress"`` (x is d/d0,
    1 on the left) or ``"hold"`` (x is t - t_hold, the time since the press
    stopped; the compression's last sample, where it stopped, is t - t_hold = 0).
    Labels in math text name the config keys in which the series differ
    (``$n_t$ = 5``, ``$\\dot{\\varepsilon}_b$ = 1e-02``, :func:`symbol`), else the
    file names; `` (3 seeds)`` follows a mean, `` (incomplete)`` an unfinished
    file. ``labels``: one per series, in order, used as given instead. ``xscale``,
    ``yscale``: ``"linear"`` or ``"log"`` (default: log for sigma_c against d/d0,
    else linear); ``xlim``, ``ylim``: ``"lo,hi"`` or a pair (:func:`parse_limits`;
    a d/d0 axis still runs from high to low). ``van_wyk``, ``toll``: overlays
    scaled to the first series at d/d0 = 0.9 (sigma_c, compression only).
    """
    for flag, option in ((van_wyk, "--van-wyk"), (toll, "--toll")):
        if flag and quantity != "sigma_c":
            raise PlotError(f"{option} applies to --quantity sigma_c only")
        if flag and stage != "compress":
            raise PlotError(f"{option} applies to --stage compress only")
    for scale, option in ((xscale, "--xscale"), (yscale, "--yscale")):
        if scale is not None and scale not in SCALES:
            raise PlotError(f"{option} {scale}: expected one of {', '.join(SCALES)}")
    xlim, ylim = parse_limits(xlim, "--xlim"), parse_limits(ylim, "--ylim")
    runs = _runs(paths, quantity, units, stage)
    groups = _replica_groups(runs)
    names = _auto_labels(runs, groups)
    if labels is None:
        labels = [name + _suffix(runs, g) for name, g in zip(names, groups)]
    else:
        labels = [str(label) for label in labels]
        if len(labels) != len(groups):
            raise PlotError(
                f"--label given {len(labels)} time{'s' if len(labels) != 1 else ''} for "
                f"{len(groups)} curve{'s' if len(groups) != 1 else ''} (one per curve, in "
                f"order; replicas of one config are one curve): {'; '.join(names)}"
            )
        names = labels
    series = []
    for g, label in zip(groups, labels):
        members = [runs[i] for i in g]
        x, y, std = _mean_and_std(members)
        series.append(Series(label, x, y, std, tuple(m.path for m in members)))
    # the overlays name the first curve as the legend does, without its suffixes
    first = (names[0], series[0].x, series[0].y)
    overlays = [van_wyk_curve(first)] if van_wyk else []
    if toll:
        overlays.append(toll_curve(first, toll_exponent_of(list(paths)[0])))
    _, ylabel, log = QUANTITIES[quantity]
    if units == "physical":
        ylabel = PHYSICAL_LABEL
    xscale = xscale or "linear"
    yscale = yscale or ("log" if log and stage == "compress" else "linear")
    for scale, lim, option in ((xscale, xlim, "--xlim"), (yscale, ylim, "--ylim")):
        if scale == "log" and lim is not None and lim[0] <= 0:
            raise PlotError(f"{option} {lim[0]:g},{lim[1]:g}: a log axis needs LO > 0")
    if stage == "compress":
        xlabel = r"$d/d_0$"
        # compression runs from d/d0 = 1 on the left towards d_final on the right
        lo, hi = xlim or (min(float(s.x.min()) for s in series), 1.0)
        xlim, corner = (hi, lo), "lower right"
    else:
        xlabel = rf"time in the hold $t - t_\mathrm{{hold}}$  [{UNITS['time'].latex}]"
        corner = "lower left"
    return FigureData(
        series=series,
        overlays=overlays,
        xlabel=xlabel,
        ylabel=ylabel,
        xscale=xscale,
        yscale=yscale,
        xlim=xlim,
        ylim=ylim,
        title=title,
        note=_note([r.cfg for r in runs], bands=any(s.std is not None for s in series)),
        note_corner=corner,
        stage=stage,
    )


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


def _checked_out(out, overwrite: bool, sources=()) -> str:
    """``out`` as a str, or PlotError for a format that cannot be written, for an
    existing file without ``overwrite`` and for one of the ``sources`` (the files
    or folders drawn) itself: :func:`fibernet.export._check_targets`, the rule
    every file fibernet publishes follows."""
    from .export import ExportError, _check_targets

    out = os.fspath(out)
    try:
        _check_targets(sources, [out], overwrite, what="picture")
    except ExportError as e:
        raise PlotError(str(e)) from None
    ext = os.path.splitext(out)[1].lower()
    if ext not in FORMATS:
        raise PlotError(
            f"{out}: unsupported figure format {ext or '(none)'}; use {', '.join(FORMATS)}"
        )
    return out


def check_style(style) -> None:
    """PlotError unless ``style`` is None, a file, or one of matplotlib's style names."""
    if style is None:
        return
    style = os.fspath(style)
    if os.path.isfile(style):
        return
    try:
        import matplotlib.style
    except ImportError:
        raise PlotError(f"plotting needs matplotlib; {INSTALL_HINT}") from None
    if style not in matplotlib.style.available:
        what = "a directory, not a style file" if os.path.isdir(style) else "no such file"
        raise PlotError(f"--style {style}: {what}")


@contextlib.contextmanager
def _styled(style):
    """matplotlib's rc settings of the style file ``style`` inside the block (nothing
    for None); PlotError where matplotlib cannot read it."""
    if style is None:
        yield
        return
    check_style(style)
    import matplotlib.style

    context = matplotlib.style.context(os.fspath(style))
    try:
        context.__enter__()
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise PlotError(f"--style {style}: cannot read it ({one_line(e)})") from None
    try:
        yield
    finally:
        context.__exit__(None, None, None)


def _figure(styled: bool = False):
    """(Figure, Axes) to draw on; PlotError without matplotlib. ``styled``: the size
    comes from the style in effect (rcParams), not fibernet's 6 x 4.5 in."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise PlotError(f"plotting needs matplotlib; {INSTALL_HINT}") from None

    # A bare Figure on the Agg canvas: no pyplot state, no display needed, and the
    # caller's own matplotlib backend is left alone.
    fig = Figure(figsize=None if styled else (6.0, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def _save(fig, ax, title, out) -> None:
    """Title, then save under a hidden name renamed onto ``out`` when complete
    (``export._published``: a plot stopped at any moment leaves no file, nor half of
    one, and an old ``out`` stays whole until then); text that is no valid math text
    (``$\\foo$`` in a --label or --title) is a PlotError."""
    from .export import _published

    if title:
        ax.set_title(title)
    with _published(out, keep_suffix=True, pause="plot", error=PlotError, name=out) as (tmp,):
        try:
            fig.savefig(tmp)
        except ValueError as e:
            why = one_line(e).rpartition("ParseFatalException: ")[2] or one_line(e)
            raise PlotError(
                f"{out}: cannot draw the figure ({why}); check the math text ($...$) of "
                f"--label and --title"
            ) from None


# FigureData.note_corner -> (x, y, ha, va) in axes fractions
_CORNERS = {
    "lower right": (0.98, 0.03, "right", "bottom"),
    "lower left": (0.02, 0.03, "left", "bottom"),
}


def draw(data: FigureData, out=None, style=None, markers: bool = False, *, overwrite: bool = False):
    """Draw ``data`` (:func:`figure_data`) and save it to ``out``; returns the Figure.
    ``out`` None: nothing is saved (``Run.plot()`` in a notebook, which shows it); an
    existing ``out`` is replaced only with ``overwrite``.

    Each series a line through its samples (a marker at each with ``markers``), its
    replicas' ±1 s.d. as a band of the line's colour; the overlays in black; the
    note in its corner. ``style``: a matplotlib style file (or style name) for
    everything it sets, the figure size and line widths included.
    """
    out = None if out is None else _checked_out(out, overwrite)
    with _styled(style):
        fig, ax = _figure(styled=style is not None)
        line_kw = {} if style is not None else {"linewidth": 1.2}
        if markers:
            line_kw.update(marker="o", markersize=2.5)
        for s in data.series:
            (line,) = ax.plot(s.x, s.y, label=s.label, **line_kw)
            if s.band is not None:
                ax.fill_between(s.x, *s.band, color=line.get_color(), alpha=0.25, linewidth=0)
        for (label, x, y), dash in zip(data.overlays, ("--", ":")):
            ax.plot(x, y, linestyle=dash, color="black", linewidth=1.0, label=label)
        for scale, set_scale in ((data.xscale, ax.set_xscale), (data.yscale, ax.set_yscale)):
            set_scale(scale, **({"nonpositive": "mask"} if scale == "log" else {}))
        ax.set_xlabel(data.xlabel)
        ax.set_ylabel(data.ylabel)
        if data.xlim is not None:
            ax.set_xlim(*data.xlim)
        if data.ylim is not None:
            ax.set_ylim(*data.ylim)
        x, y, ha, va = _CORNERS[data.note_corner]
        ax.text(
            x, y, data.note, transform=ax.transAxes, ha=ha, va=va, fontsize="x-small", color="0.35"
        )
        ax.legend(fontsize="small")
        if out is not None:
            _save(fig, ax, data.title, out)
        elif data.title:
            ax.set_title(data.title)
    return fig


def plot(
    paths,
    out,
    quantity: str = "sigma_c",
    van_wyk: bool = False,
    toll: bool = False,
    units: str = "reduced",
    *,
    stage: str = "compress",
    labels=None,
    title: str | None = None,
    xscale: str | None = None,
    yscale: str | None = None,
    xlim=None,
    ylim=None,
    style=None,
    markers: bool = False,
    overwrite: bool = False,
):
    """Draw the curves of ``paths`` and save to ``out`` (.png, .pdf or .svg); returns the
    Figure: :func:`draw` of :func:`figure_data` (the other arguments are theirs).
    ``van_wyk``, ``toll``: overlays scaled to the first curve at d/d0 = 0.9 (sigma_c
    only); ``units``: ``"reduced"`` or ``"physical"`` (sigma_c in MPa); an existing
    ``out`` is replaced only with ``overwrite``, and never one of ``paths``."""
    # one pass over what was given (a generator of paths, say), for both uses below
    paths = [paths] if isinstance(paths, (str, bytes, os.PathLike)) else list(paths)
    out = _checked_out(out, overwrite, paths)
    check_style(style)
    data = figure_data(
        paths,
        quantity,
        units,
        van_wyk=van_wyk,
        toll=toll,
        stage=stage,
        labels=labels,
        title=title,
        xscale=xscale,
        yscale=yscale,
        xlim=xlim,
        ylim=ylim,
    )
    return draw(data, out, style=style, markers=markers, overwrite=True)


# the figures of a sweep's summary (power law, sigma_c against the swept value) are
# plot_sweeps.py's, on the helpers above; named here as before (on first use, so
# that either module may be imported first)
_SWEEP_FIGURES = ("parse_at", "plot_power_law", "plot_versus", "power_law_curves", "versus_curves")


def __getattr__(name: str):
    if name in _SWEEP_FIGURES:
        from . import plot_sweeps

        return getattr(plot_sweeps, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
