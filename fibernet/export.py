"""Export a fibernet output file for other tools: XDMF for ParaView, GSD for OVITO,
CSV for spreadsheets.

Every export only reads the result file (through :func:`fibernet.output.read`, which
checks every checksum) and never changes it. ``docs/export.md`` describes the files.

XDMF (:func:`export_xdmf`)
    Two files: ``OUT.xmf``, the XDMF 3 description, and ``OUT.xmf.h5``, an HDF5 file
    holding the derived geometry that ``OUT.xmf`` points at by its bare file name (so
    the pair can be moved together). One temporal collection, one uniform grid per
    network snapshot (``/fibernet/snapshots/<k>``), at the snapshot's time:

    * points: the slip-links of each fiber, *unwrapped*: a fiber starts at its first
      slip-link's position and each next point adds the true strand vector
      ``position[b] - position[a] + image * edges``, so no segment jumps across the
      periodic box. Points belong to one fiber each; a slip-link joining two fibers
      is one point on each of them. A fiber with Z slip-links (Z >= 2) has Z points;
      fibers with fewer have no strand and are not drawn; dangling ends have no
      position in the model and are not drawn.
    * cells: one 2-node ``Polyline`` per strand (XDMF ``TopologyType="Polyline"``,
      ``NodesPerElement="2"``), grouped by fiber and in order along it; the strands of
      a fiber share their points, so each fiber is one connected polyline.
    * cell data: ``n`` (fiber fraction of the strand, n0), ``fiber_id`` (index of the
      fiber), ``strand`` (row of the strand in the snapshot's ``strand_*`` arrays),
      ``stretch`` (``|r|/n``, in r0/n0; 1 at the spring's rest).
    * point data: ``node_id`` (persistent id of the slip-link).

    ``OUT.xmf.h5`` holds ``/snapshots/<k>/{points, segments, n, fiber_id, strand,
    stretch, node_id}`` and, as attributes of each group, the snapshot's ``step``,
    ``time``, ``stage``, ``d_over_d0``, ``label`` and box ``edges``.

GSD (:func:`export_gsd`)
    One HOOMD-schema GSD file (``OUT.gsd``), one frame per network snapshot, for OVITO
    (and any ``gsd.hoomd`` reader). The particles are the points of
    :func:`fiber_polylines`: per-fiber copies of the slip-links, unwrapped along each
    fiber, so a slip-link joining two fibers is two particles; ``log/particles/node_id``
    names the slip-link each copy stands for. Particle type ``slip_link`` (0) or
    ``end_link`` (1): the slip-link is the first or last one of at least one of its
    fibers. The bonds are the strands, in the order of the segments, with per-bond
    ``log/bonds/{n, fiber, strand, stretch}``. Positions are shifted by ``-edges/2``
    (a HOOMD box is centred on the origin, fibernet's has its corner there), in double
    precision where the installed gsd writes it (gsd >= 5), else float32. OVITO gives every bond the minimum image of its two ends,
    which folds a strand longer than half a box edge; ``log/bonds/Periodic Image``
    (zeros), which OVITO reads as its standard bond property of that name, makes it
    draw each bond as the straight segment between its two unwrapped ends instead.
    ``docs/export.md`` lists every chunk.

CSV (:func:`export_csv`)
    One row per sample of ``/observables``, one column per scalar: ``step``, ``time``,
    then each observable; vectors and tensors are split into named columns
    (``edges_x``, ``stress_xy``, ``Z_hist_0``, ...). Integers are written as integers,
    floats with Python's shortest round-trip representation (exact on reading back),
    NaN as an empty cell. A single header line, no comment lines. Where the run's
    config has ``[material]`` (docs/units.md) two columns follow the others,
    ``sigma_c_MPa`` and ``time_s`` (:mod:`fibernet.material`); without it the file is
    exactly as before the map existed.

Existing export files are replaced only with ``overwrite=True``, and only once the new
files are complete (they are written under temporary names and then renamed).
"""

from __future__ import annotations

import contextlib
import csv
import inspect
import math
import os
import xml.etree.ElementTree as ET

import h5py
import numpy as np

from .api import fiber_order
from .errors import one_line
from .guard import pause_point
from .output import OutputError, read
from .output.writer import new_file_mode
from .vocabulary import column_names, ordered

__all__ = [
    "ExportError",
    "export_csv",
    "export_xdmf",
    "export_gsd",
    "gsd_frame",
    "end_links",
    "default_output",
    "csv_columns",
    "fiber_polylines",
    "XDMF_SUFFIXES",
    "SIDECAR_SUFFIX",
    "GSD_SUFFIX",
    "GSD_TYPES",
]

XDMF_SUFFIXES = (".xmf", ".xdmf")
SIDECAR_SUFFIX = ".h5"  # OUT.xmf -> OUT.xmf.h5
# the start of the sidecar's description attribute: how inspect knows one
SIDECAR_DESCRIPTION = "unwrapped fiber polylines of each network snapshot"
GSD_SUFFIX = ".gsd"
# particle types of the GSD export, by typeid: 1 where the slip-link is the first or
# last of at least one of its two fibers
GSD_TYPES = ("slip_link", "end_link")
_SUFFIX = {"xdmf": ".xmf", "csv": ".csv", "gsd": GSD_SUFFIX}


class ExportError(OutputError):
    """An export cannot be made; the message is one line naming the file."""


# -- file names and safe writing ------------------------------------------------


def default_output(path, fmt: str) -> str:
    """Default export name: the input's name with ``.xmf``, ``.csv`` or ``.gsd`` (or
    ``fmt`` itself where it is a suffix, ``".png"``), beside it."""
    stem, ext = os.path.splitext(os.fspath(path))
    if ext.lower() not in (".h5", ".hdf5", ".hdf"):
        stem = os.fspath(path)
    return stem + _SUFFIX.get(fmt, fmt)


def sidecar_path(xmf_path) -> str:
    """The HDF5 file that ``xmf_path`` refers to: ``OUT.xmf`` -> ``OUT.xmf.h5``."""
    return os.fspath(xmf_path) + SIDECAR_SUFFIX


def _same_file(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


# suffixes a CSV export refuses: what fibernet's results, checkpoints and configs are named
NOT_CSV = (".h5", ".hdf5", ".ckpt", ".toml")


def _check_targets(sources, targets: list[str], overwrite: bool, what: str = "export file") -> None:
    """ExportError unless every target may be written: none is one of ``sources``
    (a path or a list of them: the files read), a directory, a device, FIFO or socket
    (:func:`fibernet.ownership.not_replaceable`), or in a folder that does not exist,
    and none exists unless ``overwrite`` (``--overwrite`` on the command line)."""
    sources = [sources] if isinstance(sources, (str, bytes, os.PathLike)) else list(sources)
    for t in targets:
        if any(_same_file(os.fspath(s), t) for s in sources):
            raise ExportError(f"{t}: is the input file itself; choose another output name")
        if os.path.isdir(t):
            raise ExportError(f"{t}: is a directory")
        from .ownership import not_replaceable

        if why := not_replaceable(t):
            raise ExportError(why)
        directory = os.path.dirname(os.path.abspath(t))
        if not os.path.isdir(directory):
            raise ExportError(f"{t}: directory {directory} does not exist")
    existing = [t for t in targets if os.path.lexists(t)]
    if existing and not overwrite:
        raise ExportError(
            f"{what} {existing[0]} exists; use --overwrite (overwrite=True in Python) to replace it"
        )


def _tmp_name(path: str, keep_suffix: bool = False) -> str:
    """A hidden name beside ``path`` for the file until it is complete; with
    ``keep_suffix`` it ends in ``path``'s suffix (for writers that choose the format
    by the name, as Pillow does)."""
    d, name = os.path.split(os.path.abspath(path))
    suffix = os.path.splitext(name)[1] if keep_suffix else ""
    return os.path.join(d, f".{name}.tmp-{os.getpid()}{suffix}")


def _cleanup(*paths: str) -> None:
    for p in paths:
        try:
            os.remove(p)
        except OSError:
            pass


@contextlib.contextmanager
def _published(*targets: str, keep_suffix=False, pause="export", error=ExportError, name=None):
    """Hidden names (:func:`_tmp_name`, ``keep_suffix`` as there) to write ``targets``
    under: renamed onto them when the block ends (after the tests' pause point
    ``pause``), removed when it fails, whatever the failure; an OSError becomes an
    ``error`` naming ``name`` (default: the last target). So an export or a picture
    stopped at any moment leaves no file, nor half of one."""
    tmps = [_tmp_name(t, keep_suffix) for t in targets]
    try:
        yield tmps
        pause_point(pause)
        for tmp, target in zip(tmps, targets):
            # the mode of a file the user makes, whatever the writer gave it (the gsd
            # library makes its files 0640)
            os.chmod(tmp, new_file_mode())
            os.replace(tmp, target)
    except OSError as exc:
        _cleanup(*tmps)
        raise error(f"{name or targets[-1]}: cannot write ({one_line(exc)})") from None
    except BaseException:
        _cleanup(*tmps)
        raise


@contextlib.contextmanager
def _new_h5(path: str):
    """``h5py.File(path, "w")``, closed at the end of the block; HDF5's failure to close
    a file it could not extend (a full disk, a file-size limit: a RuntimeError from
    h5py, which replaced the write's OSError and came out as a traceback) is an
    OSError, for :func:`_published` to report in one line."""
    f = h5py.File(path, "w")
    try:
        yield f
    finally:
        try:
            f.close()
        except RuntimeError as e:
            raise OSError(one_line(e)) from None


def _load(path) -> dict:
    """The input, read before anything is said of the outputs: OutputError, one line,
    for a missing, non-HDF5, damaged or non-fibernet file (a checkpoint named as such)."""
    return read(path)


def no_snapshot_why(path: str, complete: bool) -> str:
    """Why the output ``path`` holds no network snapshot, for an error message."""
    from .guard import owner_of

    if complete:
        return "the file holds none"
    if owner_of(path):
        return "none yet: the run is still going (try again after its first snapshot)"
    return "the run stopped before its first snapshot"


def _snapshots(path: str, data: dict, what: str, which=None) -> list:
    """``data``'s snapshots, or those ``which`` names (labels or indices:
    :func:`fibernet.api.snapshot_index`), in file order; ExportError where there are
    none, saying why, or one named is not there."""
    snaps = data["snapshots"]
    if not snaps:
        why = no_snapshot_why(path, data["complete"])
        raise ExportError(f"{path}: has no network snapshots to export as {what} ({why})")
    if isinstance(which, (str, int, np.integer)):
        which = [which]  # one name; a str is not a list of one-letter names
    elif which is not None:
        try:
            which = list(which)
        except TypeError:
            raise ExportError(
                f"snapshots: expected a label, an index or a list of them, got {which!r}"
            ) from None
    if not which:  # None, or no --snapshot given
        return snaps
    from .api import snapshot_index

    labels = [_text(s.get("label", "")) for s in snaps]
    chosen = [snapshot_index(labels, w, path, ExportError) for w in which]
    if len(set(chosen)) < len(chosen):
        raise ExportError(f"{path}: a snapshot is named twice in {', '.join(map(str, which))}")
    return [snaps[k] for k in sorted(chosen)]


# -- geometry -------------------------------------------------------------------


def fiber_polylines(snap: dict, path: str = "", label: str = "") -> dict:
    """Unwrapped polylines of one snapshot (a dict as in ``read(path)["snapshots"]``).

    Returns ``points`` (P, 3) float64 in r0, ``segments`` (M, 2) int64 point indices,
    and per segment ``n`` (n0), ``fiber_id``, ``strand`` (row in the snapshot's
    strand arrays) and ``stretch`` (|r|/n, r0/n0), and per point ``node_id``.
    ``P = M + (number of fibers with at least one strand)``.
    """
    edges = np.asarray(snap["edges"], dtype=np.float64)
    ids = np.asarray(snap["node_id"])
    pos = np.asarray(snap["position"], dtype=np.float64)
    sn = np.asarray(snap["strand_nodes"]).reshape(-1, 2)
    m = sn.shape[0]
    row_of = np.full(int(ids.max()) + 1 if ids.size else 1, -1, dtype=np.int64)
    row_of[ids] = np.arange(ids.size)
    if m and (sn.min() < 0 or sn.max() >= row_of.size or np.any(row_of[sn] < 0)):
        raise ExportError(
            f"{path}: snapshot {label}: a strand names a node that is not in the snapshot"
        )
    fiber = np.asarray(snap["strand_fiber"], dtype=np.int64)
    try:
        order = fiber_order(fiber, sn[:, 0], sn[:, 1])
    except ValueError as e:
        raise ExportError(f"{path}: snapshot {label}: {e}") from None
    a, b = row_of[sn[order, 0]], row_of[sn[order, 1]]
    image = np.asarray(snap["strand_image"], dtype=np.float64)[order]
    # imported here: the kernels package imports numba, which reading a file does not need
    from .kernels.geometry import strand_vectors

    vec = strand_vectors(pos[a], pos[b], image, edges)  # true strand vectors
    f = fiber[order]
    n = np.asarray(snap["strand_n"], dtype=np.float64)[order]

    starts = np.flatnonzero(np.r_[True, f[1:] != f[:-1]]) if m else np.zeros(0, np.int64)
    ends = np.r_[starts[1:], m].astype(np.int64)
    points = np.empty((m + starts.size, 3))
    node_id = np.empty(m + starts.size, dtype=np.int64)
    seg = np.empty((m, 2), dtype=np.int64)
    for k, (s, e) in enumerate(zip(starts, ends)):
        p0 = s + k  # first point of this fiber
        points[p0] = pos[a[s]]
        points[p0 + 1 : e + k + 1] = pos[a[s]] + np.cumsum(vec[s:e], axis=0)
        node_id[p0] = ids[a[s]]
        node_id[p0 + 1 : e + k + 1] = ids[b[s:e]]
        seg[s:e, 0] = np.arange(p0, e + k)
        seg[s:e, 1] = seg[s:e, 0] + 1
    with np.errstate(divide="ignore", invalid="ignore"):
        stretch = np.linalg.norm(vec, axis=1) / n
    return {
        "points": points,
        "segments": seg,
        "n": n,
        "fiber_id": f,
        "strand": order.astype(np.int64),
        "stretch": stretch,
        "node_id": node_id,
    }


# -- XDMF -----------------------------------------------------------------------

_XDMF_TYPES = {"f": ("Float", 8), "i": ("Int", 8)}


def _text_attr(value: str) -> np.ndarray:
    data = str(value).encode("utf-8")
    return np.array(data, dtype=h5py.string_dtype("utf-8", max(1, len(data))))


def _data_item(parent, h5name: str, dataset: str, array: np.ndarray) -> None:
    kind, precision = _XDMF_TYPES[array.dtype.kind]
    item = ET.SubElement(
        parent,
        "DataItem",
        DataType=kind,
        Precision=str(precision),
        Format="HDF",
        Dimensions=" ".join(str(d) for d in array.shape),
    )
    item.text = f"{h5name}:{dataset}"


def _text(value) -> str:
    """An attribute :func:`_text_attr` wrote, as str."""
    value = value.item() if isinstance(value, np.ndarray) and value.size == 1 else value
    return value.decode() if isinstance(value, bytes) else str(value)


def describe_sidecar(path: str) -> list[str] | None:
    """The lines ``fibernet inspect`` prints for the HDF5 file of an XDMF export
    (``OUT.xmf.h5``: its source and snapshots), or None for any other file."""
    try:
        with h5py.File(path, "r") as h5:
            description = _text(h5.attrs.get("description", ""))
            if not description.startswith(SIDECAR_DESCRIPTION) or "snapshots" not in h5:
                return None
            labels = [_text(g.attrs.get("label", "?")) for g in h5["snapshots"].values()]
            source = _text(h5.attrs.get("source", "?"))
    except (OSError, KeyError, TypeError, ValueError):  # not HDF5, or damaged
        return None
    xmf = path[: -len(SIDECAR_SUFFIX)] if path.endswith(SIDECAR_SUFFIX) else "its .xmf"
    return [
        f"file       : {path}: data of a fibernet XDMF export of {source} (open {xmf} in "
        f"ParaView; OVITO reads the GSD export: docs/export.md)",
        f"snapshots  : {len(labels)}" + (f" ({', '.join(labels)})" if labels else ""),
    ]


def export_xdmf(path, out=None, *, overwrite: bool = False, snapshots=None) -> tuple[str, str]:
    """Write ``out`` (``.xmf``/``.xdmf``; default: ``path`` with ``.xmf``) and its HDF5
    sidecar ``out + ".h5"``; return both paths.

    ParaView (File > Open, "XDMF Reader"; its Xdmf3 readers were not tested) and meshio's
    ``meshio.xdmf.TimeSeriesReader`` read the result; see the module docstring
    and ``docs/export.md`` for the layout. ``snapshots``: the labels or indices of
    the snapshots to export (``["final"]``, ``[0, -1]``; default all), written in file
    order. Raises :class:`ExportError` (or :class:`~fibernet.output.OutputError` for
    an unreadable input) with a one-line message.
    """
    path = os.fspath(path)
    out = default_output(path, "xdmf") if out is None else os.fspath(out)
    if not out.lower().endswith(XDMF_SUFFIXES):
        raise ExportError(f"{out}: an XDMF export must be named .xmf or .xdmf")
    h5_out = sidecar_path(out)
    h5_name = os.path.basename(h5_out)
    if ":" in h5_name:
        raise ExportError(f"{out}: XDMF cannot refer to a file whose name holds ':'")
    snaps = _snapshots(path, _load(path), "XDMF", snapshots)
    _check_targets(path, [out, h5_out], overwrite)

    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    series = ET.SubElement(
        domain, "Grid", Name="fibers", GridType="Collection", CollectionType="Temporal"
    )
    with _published(h5_out, out) as (tmp_h5, tmp_xmf):
        with _new_h5(tmp_h5) as h5:
            h5.attrs["description"] = _text_attr(
                f"{SIDECAR_DESCRIPTION}, for the XDMF file " + os.path.basename(out)
            )
            h5.attrs["source"] = _text_attr(os.path.basename(path))
            from . import __version__

            h5.attrs["fibernet_version"] = _text_attr(__version__)
            group = h5.create_group("snapshots")
            for snap in snaps:
                name = f"{int(snap['index']):03d}"
                label = str(snap.get("label", name))
                geo = fiber_polylines(snap, path, name)
                g = group.create_group(name)
                for key in ("step", "stage"):
                    if key in snap:
                        g.attrs[key] = np.int64(snap[key])
                for key in ("time", "d_over_d0"):
                    if key in snap:
                        g.attrs[key] = np.float64(snap[key])
                g.attrs["label"] = _text_attr(label)
                g.attrs["edges"] = np.asarray(snap["edges"], dtype=np.float64)
                for key, arr in geo.items():
                    g.create_dataset(key, data=arr)

                grid = ET.SubElement(
                    series, "Grid", Name=f"snapshot {name} {label}", GridType="Uniform"
                )
                ET.SubElement(grid, "Time", Value=repr(float(snap["time"])))
                for key in ("label", "step", "stage", "d_over_d0"):
                    if key in snap:
                        ET.SubElement(grid, "Information", Name=key, Value=str(snap[key]))
                ET.SubElement(
                    grid,
                    "Information",
                    Name="edges",
                    Value=" ".join(repr(float(x)) for x in snap["edges"]),
                )
                topo = ET.SubElement(
                    grid,
                    "Topology",
                    TopologyType="Polyline",
                    NodesPerElement="2",
                    NumberOfElements=str(len(geo["segments"])),
                )
                _data_item(topo, h5_name, f"/snapshots/{name}/segments", geo["segments"])
                geom = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
                _data_item(geom, h5_name, f"/snapshots/{name}/points", geo["points"])
                for key, center in (
                    ("n", "Cell"),
                    ("fiber_id", "Cell"),
                    ("strand", "Cell"),
                    ("stretch", "Cell"),
                    ("node_id", "Node"),
                ):
                    att = ET.SubElement(
                        grid, "Attribute", Name=key, AttributeType="Scalar", Center=center
                    )
                    _data_item(att, h5_name, f"/snapshots/{name}/{key}", geo[key])
        ET.indent(root)
        with open(tmp_xmf, "wb") as fh:
            fh.write(b'<?xml version="1.0" encoding="utf-8"?>\n')
            fh.write(b'<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n')
            fh.write(ET.tostring(root, encoding="utf-8"))
            fh.write(b"\n")
    return out, h5_out


# -- GSD ------------------------------------------------------------------------

# display diameter of the particles (r0): the model gives slip-links no size, and
# the GSD default (1 r0) hides strands, which are about 1 r0 long
GSD_DIAMETER = 0.2


def end_links(snap: dict, geo: dict) -> np.ndarray:
    """(P,) bool: point ``i`` of ``geo`` (:func:`fiber_polylines` of ``snap``) is a
    copy of a slip-link that is the first or last slip-link of at least one of its
    fibers (a fiber with one slip-link, which has no strand and no points, counts:
    that slip-link is both)."""
    seg, f = geo["segments"], geo["fiber_id"]
    ends = np.zeros(0, dtype=np.int64)
    if len(seg):
        first = np.flatnonzero(np.r_[True, f[1:] != f[:-1]])
        last = np.r_[first[1:], len(f)] - 1
        ends = geo["node_id"][np.r_[seg[first, 0], seg[last, 1]]]
    z = np.asarray(snap["fiber_Z"])
    nf = np.asarray(snap["node_fibers"]).reshape(-1, 2)
    if nf.size and z.size:
        valid = (nf >= 0) & (nf < z.size)
        single = np.zeros(nf.shape, dtype=bool)
        single[valid] = z[nf[valid]] == 1
        ends = np.r_[ends, np.asarray(snap["node_id"])[single.any(axis=1)]]
    return np.isin(geo["node_id"], ends)


def gsd_frame(snap: dict, path: str = "", label: str = ""):
    """One ``gsd.hoomd.Frame`` of one snapshot (a dict as in ``read(path)["snapshots"]``).

    Particles (P of them, :func:`fiber_polylines`' points): ``position`` (P, 3) r0, the
    unwrapped per-fiber copies shifted by ``-edges/2`` into HOOMD's centred box;
    ``typeid`` 0 ``slip_link``, 1 ``end_link`` (:func:`end_links`); ``diameter``
    :data:`GSD_DIAMETER`. Bonds (M, the strands in order along each fiber): ``group``
    (M, 2) particle indices. Logged per particle ``node_id``, ``fiber`` (int64); per
    bond ``n`` (n0), ``stretch`` (|r|/n, r0/n0), ``fiber``, ``strand`` and
    ``Periodic Image`` (M, 3) int32 zeros, OVITO's bond image: each bond is the
    straight segment between its unwrapped ends. Per frame ``fibernet/time``
    (zeta n0/k_e), ``fibernet/d_over_d0``, ``fibernet/stage``, ``fibernet/snapshot``
    and ``fibernet/edges`` (3,) r0 in double precision (the box chunk is float32).
    """
    import gsd.hoomd

    geo = fiber_polylines(snap, path, label)
    edges = np.asarray(snap["edges"], dtype=np.float64)
    seg = geo["segments"]
    p, m = len(geo["points"]), len(seg)
    point_fiber = np.empty(p, dtype=np.int64)
    point_fiber[seg[:, 0]] = geo["fiber_id"]
    point_fiber[seg[:, 1]] = geo["fiber_id"]

    frame = gsd.hoomd.Frame()
    if "step" in snap:
        frame.configuration.step = int(snap["step"])
    frame.configuration.box = [*edges, 0.0, 0.0, 0.0]
    frame.configuration.dimensions = 3
    # Every chunk is written in every frame, with zero rows where a frame has none:
    # a reader takes a chunk missing from a frame from frame 0 (gsd.hoomd and OVITO
    # both do), which for a frame of another size is wrong or an error.
    frame.particles.N = p
    frame.particles.types = list(GSD_TYPES)
    frame.particles.position = geo["points"] - edges / 2
    frame.particles.typeid = end_links(snap, geo).astype(np.uint32)
    frame.particles.diameter = np.full(p, GSD_DIAMETER)
    frame.bonds.N = m
    frame.bonds.types = ["strand"]
    frame.bonds.group = seg
    frame.bonds.typeid = np.zeros(m, dtype=np.uint32)
    frame.log = {
        "particles/node_id": geo["node_id"],
        "particles/fiber": point_fiber,
        "bonds/n": geo["n"],
        "bonds/stretch": geo["stretch"],
        "bonds/fiber": geo["fiber_id"],
        "bonds/strand": geo["strand"],
        "bonds/Periodic Image": np.zeros((m, 3), dtype=np.int32),
        "fibernet/edges": edges,
    }
    frame.log["fibernet/snapshot"] = np.array([int(snap["index"])], dtype=np.int64)
    for key, dtype in (("time", np.float64), ("d_over_d0", np.float64), ("stage", np.int64)):
        if key in snap:
            frame.log[f"fibernet/{key}"] = np.array([snap[key]], dtype=dtype)
    return frame


def export_gsd(path, out=None, *, overwrite: bool = False, snapshots=None) -> tuple[str, int]:
    """Write the network snapshots of ``path`` as a HOOMD-schema GSD file ``out``
    (``.gsd``; default: ``path`` with ``.gsd``); return ``(out, frames)``.

    One frame per snapshot, in order (:func:`gsd_frame`; ``docs/export.md``). OVITO
    opens it (File > Load File); so does ``gsd.hoomd.open``. Needs the ``gsd``
    package (``pip install 'fibernet[gsd]'``). ``snapshots``: the labels or indices
    of the snapshots to export (default all), as :func:`export_xdmf` takes them.
    Raises :class:`ExportError` (or :class:`~fibernet.output.OutputError` for an
    unreadable input) with a one-line message.
    """
    path = os.fspath(path)
    out = default_output(path, "gsd") if out is None else os.fspath(out)
    if not out.lower().endswith(GSD_SUFFIX):
        raise ExportError(f"{out}: a GSD export must be named .gsd")
    try:
        import gsd.hoomd
    except ImportError:
        raise ExportError(
            "the gsd export needs the gsd package; install it with: pip install 'fibernet[gsd]'"
        ) from None
    snaps = _snapshots(path, _load(path), "GSD", snapshots)
    _check_targets(path, [out], overwrite)
    frames = [gsd_frame(s, path, f"{int(s['index']):03d}") for s in snaps]
    # double precision where gsd can write it (gsd >= 5, HOOMD schema 2.0, which OVITO
    # reads from 3.15.2 on): positions to the bit of fiber_polylines'; older gsd (the
    # newest for Python 3.10 is 4.0) stores float32
    kw = (
        {"precision": "double"}
        if "precision" in inspect.signature(gsd.hoomd.open).parameters
        else {}
    )
    with _published(out) as (tmp,):
        with gsd.hoomd.open(tmp, "w", **kw) as traj:
            for frame in frames:
                traj.append(frame)
    return out, len(frames)


# -- CSV ------------------------------------------------------------------------


def csv_columns(observables: dict) -> list[tuple[str, str, tuple]]:
    """(column, observable, index) for every CSV column after ``step`` and ``time``.

    Observables in table order (:func:`fibernet.vocabulary.ordered`); vectors and
    tensors flattened in C order (:func:`fibernet.vocabulary.column_names`):
    ``edges_x``, ``stress_xy`` (row x, column y), ``Z_hist_3``; an observable of other
    shape ``(2, 4)`` gives ``name_0_3``.
    """
    cols = []
    for name in ordered(observables):
        shape = tuple(np.asarray(observables[name]["value"]).shape[1:])
        idx = list(np.ndindex(*shape)) if shape else [()]
        cols.extend((c, name, i) for c, i in zip(column_names(name, shape), idx))
    return cols


def _cell(v) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return ""
        return repr(v)
    return str(v)


# the physical columns of a run with [material]: name -> (unit, description)
PHYSICAL = {
    "sigma_c_MPa": ("MPa", "compressive stress sigma_c in MPa ([material], docs/units.md)"),
    "time_s": ("s", "simulation time of the sample in seconds ([material], docs/units.md)"),
}


def _physical_columns(path: str, data: dict, obs: dict, time, rows: int) -> list:
    """``[(name, values)]`` of the physical columns, ``sigma_c_MPa`` (MPa) and ``time_s``
    (s), where the stored config has ``[material]``; ``[]`` without one."""
    from . import material
    from .config import ConfigError

    try:
        s = material.stored_scales(data["config_toml"], f"{path} (stored config)")
    except (ConfigError, ValueError) as e:
        raise ExportError(f"{path}: cannot read its [material] ({one_line(e)})") from None
    if s is None:
        return []
    out = []
    if "sigma_c" in obs:
        sigma = np.asarray(obs["sigma_c"]["value"][:rows], dtype=np.float64)
        out.append(("sigma_c_MPa", material.sigma_c_MPa(sigma, s).tolist()))
    out.append(("time_s", material.time_s(time.astype(np.float64), s).tolist()))
    return out


def export_csv(path, out=None, *, overwrite: bool = False) -> tuple[str, int]:
    """Write the observables of ``path`` as CSV to ``out`` (default: ``path`` with
    ``.csv``); return ``(out, rows)``.

    Columns: ``step`` (int), ``time`` (zeta n0/k_e), then the observables (see
    :func:`csv_columns`), ``stage`` and ``d_over_d0`` first, and with a ``[material]``
    in the stored config ``sigma_c_MPa`` and ``time_s`` last. One header line, one
    row per sample. Raises :class:`ExportError` with a one-line message.
    """
    path = os.fspath(path)
    out = default_output(path, "csv") if out is None else os.fspath(out)
    data = _load(path)
    _check_targets(path, [out], overwrite)
    if os.path.splitext(out)[1].lower() in NOT_CSV:
        # with --overwrite a typo in -o replaced a result or a config with a table
        raise ExportError(
            f"{out}: a CSV export is not named {', '.join(NOT_CSV)} (the names of results, "
            f"checkpoints and configs); choose another name"
        )
    obs = data["observables"]
    if not obs:
        raise ExportError(
            f"{path}: has no observables to export (the run stopped before its first sample)"
        )
    rows = min(len(el["step"]) for el in obs.values())
    first = obs[ordered(obs)[0]]
    step, time = first["step"][:rows], first["time"][:rows]
    for name, el in obs.items():
        if not (
            np.array_equal(el["step"][:rows], step) and np.array_equal(el["time"][:rows], time)
        ):
            raise ExportError(f"{path}: observable {name} is not sampled with the others")
    cols = csv_columns(obs)
    columns = [step.tolist(), time.astype(np.float64).tolist()]
    for _, name, idx in cols:
        v = np.asarray(obs[name]["value"][:rows])
        v = v[(slice(None),) + idx] if idx else v
        columns.append(v.astype(np.int64 if v.dtype.kind in "biu" else np.float64).tolist())
    names = ["step", "time", *(c for c, _, _ in cols)]
    for name, values in _physical_columns(path, data, obs, time, rows):
        names.append(name)
        columns.append(values)
    with _published(out) as (tmp,):
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(names)
            for r in zip(*columns):
                w.writerow([_cell(v) for v in r])
    return out, rows
