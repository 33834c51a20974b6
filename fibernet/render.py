"""Pictures of the network itself: the paper's Fig. 1 (bottom panel), one per snapshot.

Every fiber is a thin line, drawn unwrapped (:func:`fibernet.export.fiber_polylines`:
from its first slip-link, adding the true strand vectors, so no line jumps across the
periodic box) over the box outline ``[0, L_x) x [0, L_y) x [0, L_z)``; one or a few
fibers are bold with their slip-links marked. Views: along ``x``, ``y`` (default: x
across, the press axis z up) or ``z`` (the press plate's view), or ``3d`` (perspective,
z up). Thin lines are coloured by the strand's fiber fraction ``n`` (n0), by its
stretch ``r/(c0 n) - 1`` (0 where the spring is at rest; ``c0 = r0/n0`` of the run's
config) or by fiber.

:func:`render` writes one picture (a snapshot) or a movie (every snapshot: a PNG, PDF
or SVG sequence ``OUT-000.png``, ... or one GIF through matplotlib's PillowWriter) and
returns what it drew (:class:`Picture`), so that callers and tests can check the
caption against the file; :func:`figure` returns one picture as an unsaved Figure
(``Snapshot.plot()`` in a notebook). Files are written under temporary names and renamed once
complete; an existing file is replaced only with ``overwrite=True``. matplotlib (the
``plot`` extra) is imported only when drawing.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .export import (
    ExportError,
    _check_targets,
    _published,
    default_output,
    fiber_polylines,
    no_snapshot_why,
)
from .output import OutputError

__all__ = [
    "RenderError",
    "Picture",
    "render",
    "figure",
    "select_snapshot",
    "default_highlight",
    "VIEWS",
    "COLORS",
    "STILL_FORMATS",
    "MOVIE_FORMATS",
]

VIEWS = ("x", "y", "z", "3d")
COLORS = ("n", "stretch", "fiber")
STILL_FORMATS = (".png", ".pdf", ".svg")
MOVIE_FORMATS = (*STILL_FORMATS, ".gif")  # a sequence of stills, or one GIF
# (horizontal, vertical) coordinate index of each flat view
PLANES = {"x": (1, 2), "y": (0, 2), "z": (0, 1)}
AXIS_NAMES = "xyz"
# bold fibers, in the order given; thin lines use the colour map
HIGHLIGHT_COLORS = ("black", "crimson", "darkorange", "darkviolet", "teal", "saddlebrown")
GIF_FPS = 2  # snapshots are far apart in d/d0: slow enough to read each caption
INSTALL_HINT = "install it with: pip install 'fibernet[plot]'"


class RenderError(OutputError):
    """A picture cannot be made; the message is one line."""


@dataclass
class Picture:
    """What one picture shows.

    ``path``: the file it is in (for a GIF, the GIF); ``index``, ``label``,
    ``d_over_d0``: its snapshot; ``highlight``: {fiber: slip-links drawn on it} of the
    bold fibers, counted from the drawn markers; ``fibers``: (F_drawn,) int64 indices of
    the fibers drawn (those with a strand); ``caption``: the title, as drawn.
    """

    path: str
    index: int
    label: str
    d_over_d0: float
    highlight: dict[int, int]
    fibers: np.ndarray
    caption: str
    strands: int = 0


# -- choosing what to draw ------------------------------------------------------


def select_snapshot(snapshots, which, path: str = ""):
    """The snapshot ``which`` names: a label (``"final"``, ``"d=0.9"``) or an index in
    file order (0 first, -1 last); ``None``: the last. RenderError otherwise."""
    if not snapshots:
        raise RenderError(f"{path}: has no network snapshots to render")
    if which is None:
        return snapshots[-1]
    from .api import snapshot_index

    return snapshots[snapshot_index([s.label for s in snapshots], which, path, RenderError)]


def default_highlight(snap) -> int:
    """One of the longest-connected fibers: the most slip-links, the lowest index of
    those."""
    z = np.asarray(snap.fiber_Z)
    return int(np.argmax(z)) if z.size else 0


def _check_fibers(fibers, snapshots, path: str) -> list[int]:
    if isinstance(fibers, (int, np.integer)):  # one fiber: highlight=5
        fibers = [fibers]
    out = []
    for f in fibers:
        f = int(f)
        for s in snapshots:
            if not 0 <= f < s.n_fibers:
                raise RenderError(
                    f"{path}: no fiber {f} in snapshot {s.label} "
                    f"(it has {s.n_fibers} fibers, 0..{s.n_fibers - 1})"
                )
        if f not in out:
            out.append(f)
    return out


def _c0(run) -> float:
    """``r0/n0`` of the run's config: the rest extension of a strand."""
    cfg = run.config
    model = cfg.get("model", {}) if isinstance(cfg, dict) else getattr(cfg, "model", None)
    if isinstance(model, dict):
        return float(model.get("r0", 1.0)) / float(model.get("n0", 1.0))
    return float(model.r0) / float(model.n0) if model is not None else 1.0


def _geometry(snap, c0: float, path: str) -> dict:
    """:func:`fiber_polylines` of ``snap`` plus per segment ``strain`` = r/(c0 n) - 1."""
    try:
        geo = fiber_polylines(snap.data, path, snap.label)
    except ExportError as e:
        raise RenderError(str(e)) from None
    geo["strain"] = geo["stretch"] / c0 - 1.0
    return geo


def _highlight_points(snap, geo: dict, f: int) -> np.ndarray:
    """(Z, 3) slip-links of fiber ``f`` in order along it (unwrapped); one point for a
    fiber with one slip-link, none for a fiber without."""
    rows = np.flatnonzero(geo["fiber_id"] == f)
    if rows.size:
        seg = geo["segments"][rows]
        return geo["points"][np.r_[seg[:, 0], seg[-1, 1]]]
    return snap.polylines()[f] if int(snap.fiber_Z[f]) == 1 else np.zeros((0, 3))


def _caption(path: str, snap, highlight: dict[int, int], position: int, n_snaps: int) -> str:
    """Two lines: file, snapshot (label, place in the file), d/d0; the bold fibers and
    the slip-links drawn on each."""
    d = snap.d_over_d0
    when = f"d/d0 = {d:.3f}" if np.isfinite(d) else "d/d0 = n/a"
    head = f"{os.path.basename(path)}: snapshot {snap.label} ({position + 1} of {n_snaps}), {when}"
    bold = "; ".join(
        f"fiber {f}: {z} slip-link{'' if z == 1 else 's'}" for f, z in highlight.items()
    )
    return f"{head}\nbold {bold}" if bold else head


# -- drawing --------------------------------------------------------------------


def _matplotlib():
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise RenderError(f"rendering needs matplotlib; {INSTALL_HINT}") from None
    from matplotlib import colormaps, colors
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    return {
        "Figure": Figure,
        "Canvas": FigureCanvasAgg,
        "LineCollection": LineCollection,
        "ScalarMappable": ScalarMappable,
        "colormaps": colormaps,
        "colors": colors,
    }


def _box_edges(edges) -> np.ndarray:
    """(12, 2, 3) the box's edges as segments, corner at the origin."""
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]) * edges
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.array([[corners[a], corners[b]] for a, b in pairs])


def _color_spec(mpl, color: str, geos: list[dict]):
    """(values per frame -> RGBA, ScalarMappable or None, colour-bar label)."""
    if color == "fiber":
        cmap = mpl["colormaps"]["tab20"]
        return (lambda g: cmap(g["fiber_id"] % cmap.N)), None, ""
    key = "n" if color == "n" else "strain"
    allv = np.concatenate([g[key] for g in geos]) if geos else np.zeros(0)
    allv = allv[np.isfinite(allv)]
    if color == "n":
        lo, hi = (float(allv.min()), float(allv.max())) if allv.size else (0.0, 1.0)
        cmap, label = mpl["colormaps"]["viridis"], r"strand fiber fraction $n$  [$n_0$]"
    else:
        # symmetric about the rest state: red stretched, blue compressed
        top = float(np.abs(allv).max()) if allv.size else 1.0
        lo, hi = -top, top
        cmap, label = mpl["colormaps"]["coolwarm"], r"stretch $r/(c_0 n) - 1$"
    if hi <= lo:
        hi = lo + 1.0
    norm = mpl["colors"].Normalize(lo, hi)
    sm = mpl["ScalarMappable"](norm=norm, cmap=cmap)
    return (lambda g: cmap(norm(g[key]))), sm, label


def _limits(geos, snaps) -> np.ndarray:
    """(3, 2) lower and upper bound of each coordinate over every frame: the fibers'
    extent and the box, so that a movie keeps one frame of reference."""
    lo = np.zeros(3)
    hi = np.max([s.edges for s in snaps], axis=0)
    for g in geos:
        if len(g["points"]):
            lo = np.minimum(lo, g["points"].min(axis=0))
            hi = np.maximum(hi, g["points"].max(axis=0))
    pad = 0.02 * (hi - lo).max()
    return np.stack([lo - pad, hi + pad], axis=1)


def _draw(fig, mpl, snap, geo, highlight_pts, caption, view, colorize, sm, label, limits):
    seg = geo["points"][geo["segments"]]  # (M, 2, 3)
    rgba = colorize(geo)
    if view == "3d":
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        # drawn in the order below, not sorted by depth: mplot3d's depth sort put the
        # bold fiber, a line among thousands, under the thin ones
        ax = fig.add_subplot(projection="3d", computed_zorder=False)
        ax.set_proj_type("persp")
        ax.add_collection3d(Line3DCollection(seg, colors=rgba, linewidths=0.5, zorder=1))
        ax.add_collection3d(
            Line3DCollection(_box_edges(snap.edges), colors="0.3", linewidths=0.8, zorder=2)
        )
        for k, (f, pts) in enumerate(highlight_pts.items()):
            c = HIGHLIGHT_COLORS[k % len(HIGHLIGHT_COLORS)]
            ax.plot(*pts.T, color=c, linewidth=2.2, zorder=3, label=f"fiber {f}")
            ax.plot(*pts.T, "o", color=c, markersize=3.5, markerfacecolor="white", zorder=4)
        ax.set(xlim=limits[0], ylim=limits[1], zlim=limits[2])
        ax.set_box_aspect(limits[:, 1] - limits[:, 0])
        ax.set_xlabel(r"$x$  [$r_0$]")
        ax.set_ylabel(r"$y$  [$r_0$]")
        ax.set_zlabel(r"$z$  [$r_0$]")
        ax.view_init(elev=18, azim=-60)
    else:
        h, v = PLANES[view]
        ax = fig.add_subplot()
        ax.add_collection(
            mpl["LineCollection"](seg[:, :, [h, v]], colors=rgba, linewidths=0.5, zorder=1)
        )
        box = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]) * snap.edges[[h, v]]
        ax.plot(*box.T, color="0.3", linewidth=1.0, zorder=2)
        for k, (f, pts) in enumerate(highlight_pts.items()):
            c = HIGHLIGHT_COLORS[k % len(HIGHLIGHT_COLORS)]
            ax.plot(pts[:, h], pts[:, v], color=c, linewidth=2.2, zorder=3, label=f"fiber {f}")
            ax.plot(
                pts[:, h], pts[:, v], "o", color=c, markersize=4, markerfacecolor="white", zorder=4
            )
        ax.set_xlim(*limits[h])
        ax.set_ylim(*limits[v])
        ax.set_aspect("equal")
        ax.set_xlabel(rf"${AXIS_NAMES[h]}$  [$r_0$]")
        ax.set_ylabel(rf"${AXIS_NAMES[v]}$  [$r_0$]")
    if highlight_pts:
        ax.legend(fontsize="small", loc="upper right")
    if sm is not None:
        fig.colorbar(sm, ax=ax, label=label, shrink=0.8)
    ax.set_title(caption, fontsize="small")


# -- files ----------------------------------------------------------------------


def _targets(path: str, out, movie: bool, n_snaps: int) -> tuple[str, list[str]]:
    """(out, the files it means): one for a still or a GIF, OUT-000.EXT... for a
    sequence."""
    out = default_output(path, ".gif" if movie else ".png") if out is None else os.fspath(out)
    stem, ext = os.path.splitext(out)
    ext = ext.lower()
    allowed = MOVIE_FORMATS if movie else STILL_FORMATS
    if ext not in allowed:
        hint = "; a .gif is a movie: add --movie" if ext == ".gif" else ""
        raise RenderError(
            f"{out}: unsupported picture format {ext or '(none)'}; use {', '.join(allowed)}{hint}"
        )
    if movie and ext != ".gif":
        return out, [f"{stem}-{k:03d}{os.path.splitext(out)[1]}" for k in range(n_snaps)]
    return out, [out]


def _check_choices(view: str, color: str) -> None:
    if view not in VIEWS:
        raise RenderError(f"unknown view {view!r}; expected one of {', '.join(VIEWS)}")
    if color not in COLORS:
        raise RenderError(f"unknown colouring {color!r}; expected one of {', '.join(COLORS)}")


def _scene(mpl, run, chosen, highlight, color: str, path: str) -> dict:
    """What every frame of one picture or movie shares: the bold fibers, each chosen
    snapshot's geometry, the colouring and the axis limits."""
    fibers = _check_fibers(highlight, chosen, path) or [default_highlight(chosen[0])]
    c0 = _c0(run)
    geos = [_geometry(s, c0, path) for s in chosen]
    colorize, sm, label = _color_spec(mpl, color, geos)
    return dict(
        fibers=fibers,
        geos=geos,
        colorize=colorize,
        sm=sm,
        label=label,
        limits=_limits(geos, chosen),
    )


def _new_figure(mpl, view: str):
    """A bare Figure on the Agg canvas: no pyplot state, the caller's backend left alone."""
    fig = mpl["Figure"](figsize=(7.0, 5.5) if view == "3d" else (7.0, 4.8), layout="constrained")
    mpl["Canvas"](fig)
    return fig


def _frame(fig, mpl, path: str, snaps, snap, geo, scene: dict, view: str):
    """Draw ``snap`` onto ``fig`` (cleared first); return ({fiber: slip-links drawn}, caption)."""
    pts = {f: _highlight_points(snap, geo, f) for f in scene["fibers"]}
    counts = {f: len(p) for f, p in pts.items()}
    place = next(i for i, s in enumerate(snaps) if s is snap)
    caption = _caption(path, snap, counts, place, len(snaps))
    fig.clear()
    _draw(
        fig,
        mpl,
        snap,
        geo,
        pts,
        caption,
        view,
        scene["colorize"],
        scene["sm"],
        scene["label"],
        scene["limits"],
    )
    return counts, caption


def figure(run, snapshot=None, *, highlight=(), view: str = "y", color: str = "n"):
    """The picture :func:`render` writes of one snapshot of ``run`` (a
    :class:`fibernet.api.Run`), as a matplotlib Figure that is not saved: for notebooks
    (``Snapshot.plot()``). ``snapshot``: a :class:`~fibernet.api.Snapshot` of ``run``,
    or what :func:`select_snapshot` takes (default the last); the other arguments as
    :func:`render`'s. Raises :class:`RenderError` with a one-line message.
    """
    _check_choices(view, color)
    mpl = _matplotlib()
    snaps = run.snapshots
    if any(snapshot is s for s in snaps):
        snap = snapshot
    else:
        snap = select_snapshot(snaps, snapshot, run.path)
    scene = _scene(mpl, run, [snap], highlight, color, run.path)
    fig = _new_figure(mpl, view)
    _frame(fig, mpl, run.path, snaps, snap, scene["geos"][0], scene, view)
    return fig


def render(
    path,
    out=None,
    *,
    snapshot=None,
    highlight=(),
    view: str = "y",
    color: str = "n",
    movie: bool = False,
    overwrite: bool = False,
    dpi: int = 150,
) -> list[Picture]:
    """Draw the network of ``path`` and write it to ``out``; return one :class:`Picture`
    per picture drawn.

    ``snapshot``: label or index (:func:`select_snapshot`; default the last), not with
    ``movie``. ``highlight``: fiber indices to draw bold with their slip-links
    (default :func:`default_highlight` of the snapshot drawn, for a movie of the
    first). ``view``: one of :data:`VIEWS`; ``color``: one of :data:`COLORS`.
    ``movie``: every snapshot, to ``OUT-000.EXT``, ... (``out`` .png, .pdf, .svg) or to
    one GIF (``out`` .gif). ``out`` default: ``path`` with ``.png`` (``.gif`` for a
    movie). Raises :class:`RenderError` (an :class:`~fibernet.output.OutputError`)
    with a one-line message. :func:`figure` draws the same, unsaved.
    """
    path = os.fspath(path)
    _check_choices(view, color)
    if movie and snapshot is not None:
        raise RenderError("--movie draws every snapshot; --snapshot does not apply")
    mpl = _matplotlib()
    from .api import load

    run = load(path)
    snaps = run.snapshots
    if not snaps:
        why = no_snapshot_why(path, run.complete)
        raise RenderError(f"{path}: has no network snapshots to render ({why})")
    chosen = snaps if movie else [select_snapshot(snaps, snapshot, path)]
    # a bad --highlight is reported before anything about the targets
    _check_fibers(highlight, chosen, path)
    out, files = _targets(path, out, movie, len(chosen))
    try:
        _check_targets(path, files, overwrite, what="picture")
    except ExportError as e:
        raise RenderError(str(e)) from None
    scene = _scene(mpl, run, chosen, highlight, color, path)

    pictures = []
    fig = _new_figure(mpl, view)
    gif = files[0].lower().endswith(".gif")
    writer = None
    with _published(*files, keep_suffix=True, pause="render", error=RenderError, name=out) as tmps:
        if gif:
            from matplotlib import animation

            if not animation.writers.is_available("pillow"):
                raise RenderError(f"{out}: a GIF needs Pillow; {INSTALL_HINT}")
            writer = animation.PillowWriter(fps=GIF_FPS)
            writer.setup(fig, tmps[0], dpi=dpi)
        for k, (snap, geo) in enumerate(zip(chosen, scene["geos"])):
            counts, caption = _frame(fig, mpl, path, snaps, snap, geo, scene, view)
            if writer is not None:
                writer.grab_frame()
            else:
                # a still is cut to what it shows (an aspect-equal view of a flat box
                # left the axis label cut off and wide empty bands); a sequence's frames
                # keep one size, for a video made of them
                fit = {"bbox_inches": "tight", "pad_inches": 0.15} if len(files) == 1 else {}
                ext = os.path.splitext(files[k])[1][1:].lower()
                fig.savefig(tmps[k], format=ext, dpi=dpi, **fit)
            pictures.append(
                Picture(
                    path=files[0] if gif else files[k],
                    index=snap.index,
                    label=snap.label,
                    d_over_d0=snap.d_over_d0,
                    highlight=counts,
                    fibers=np.unique(geo["fiber_id"]),
                    caption=caption,
                    strands=len(geo["segments"]),
                )
            )
        if writer is not None:
            writer.finish()
    return pictures
