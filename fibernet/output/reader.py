"""Reading a fibernet output file back, with its integrity checks.

:func:`read` loads a whole file and checks everything a damaged file could get
wrong silently: the chunk indexes, which HDF5 does not checksum, each sample's
CRC, each snapshot array's CRC and the node trajectory against the snapshots.
Every failure is an :class:`~.layout.OutputError` with a one-line message
naming the file.
"""

from __future__ import annotations

import itertools
import json
import os
import stat

import h5py
import numpy as np

from ..config import HDF5_SIGNATURE
from ..errors import one_line
from .layout import (
    FORMAT_VERSION,
    JSON_ATTRS,
    SAMPLE_CRC,
    SNAPSHOT_ARRAYS,
    OutputError,
    checked_array,
    sample_crc,
    stored_unit,
    to_python,
)

NOT_FIBERNET = "not a fibernet output file"  # an HDF5 file without fibernet's marks


def _open(path: str) -> h5py.File:
    if not str(path).strip():
        raise OutputError(f"{path!r}: expected a file name, got an empty one")
    if not os.path.exists(path):
        raise OutputError(f"{path}: no such file")
    if os.path.isdir(path):
        raise OutputError(f"{path}: is a directory")
    if not h5py.is_hdf5(path):
        from ..checkpoint import SUFFIX

        if str(path).endswith(SUFFIX):
            # a checkpoint is the run's state (a zip), not its output: say what to use
            out = str(path)[: -len(SUFFIX)]
            raise OutputError(
                f"{path}: a checkpoint (the state to resume from), not an output file; "
                f"its run's output is {out} (fibernet inspect {path} says what it holds)"
            )
        raise OutputError(f"{path}: not an HDF5 file")
    try:
        try:
            # Without locking, a run still in progress in another process can be inspected.
            return h5py.File(path, "r", locking=False)
        except OSError as exc:
            # HDF5 refuses a second open with different locking in one process,
            # e.g. reading back a file this process's Writer still holds.
            if "locking" not in str(exc):
                raise
            return h5py.File(path, "r")
    except OSError as exc:
        reason = one_line(exc)
        if "truncated" in reason.lower():
            raise OutputError(f"{path}: truncated HDF5 file") from None
        raise OutputError(f"{path}: cannot open HDF5 file ({reason})") from None


class _NotFibernet(OutputError):
    """An HDF5 file without fibernet's marks."""


class _Newer(OutputError):
    """A fibernet output of a newer format than this version reads."""


def _check_fibernet(f: h5py.File, path: str) -> h5py.Group:
    fib = f.get("fibernet")
    if not isinstance(fib, h5py.Group) or "format_version" not in fib.attrs or "h5md" not in f:
        raise _NotFibernet(f"{path}: {NOT_FIBERNET}")
    version = int(fib.attrs["format_version"])
    if version > FORMAT_VERSION:
        raise _Newer(
            f"{path}: format_version {version} is newer than this fibernet reads ({FORMAT_VERSION})"
        )
    return fib


def _element_arrays(group: h5py.Group, path: str = "", full: bool = True) -> dict:
    """Read an H5MD time-dependent element, keeping only frames that have a step.

    ``full``: every chunk of the value must exist (not so for the node trajectory,
    whose padding columns of early frames are never written).
    """
    step, time, value = group["step"], group["time"], group["value"]
    for ds in (step, time) + ((value,) if full else ()):
        _check_chunks(ds, path)
    n = min(step.shape[0], time.shape[0], value.shape[0])
    return {"step": step[:n], "time": time[:n], "value": value[:n]}


def _chunk_index(ds: h5py.Dataset) -> list:
    out: list = []
    try:
        ds.id.chunk_iter(out.append)
    except (AttributeError, NotImplementedError, TypeError):
        out = [ds.id.get_chunk_info(i) for i in range(ds.id.get_num_chunks())]
    return out


def _check_chunks(ds: h5py.Dataset, path: str, need=None) -> None:
    """Fail unless the dataset's chunk index is exactly what the writer made.

    Each chunk carries a Fletcher-32 checksum, but the index that finds it (a v1
    B-tree in files readable by HDF5 1.8) has none: a damaged entry can drop or
    move a chunk (it then reads as fill values), change its size or mark its
    checksum filter as skipped (it then reads the wrong bytes), all without an
    error. This catches most of that cheaply; the per-sample CRCs and the
    trajectory's match with the snapshots catch the rest (a chunk address bent
    onto a stale copy of the chunk, whose own checksum is fine).
    ``need``: the chunk offsets that must exist; default, every chunk.
    """
    if ds.chunks is None or ds.size == 0:
        return
    if need is None:
        need = itertools.product(*(range(0, n, c) for n, c in zip(ds.shape, ds.chunks)))
    need = [tuple(o) for o in need]
    size = int(np.prod(ds.chunks)) * ds.dtype.itemsize + (4 if ds.fletcher32 else 0)
    index = _chunk_index(ds)
    have = {tuple(c.chunk_offset) for c in index}
    ok = (
        len(have) == len(index)
        and all(o in have for o in need)
        and all(
            c.filter_mask == 0
            and c.size == size
            and all(x < n for x, n in zip(c.chunk_offset, ds.shape))
            for c in index
        )
    )
    if not ok:
        raise OutputError(
            f"{path}: damaged fibernet output file (chunk index of {ds.name} "
            f"does not match its data)"
        )


def _check_samples(fib: h5py.Group, observables: dict, path: str) -> None:
    if SAMPLE_CRC not in fib or not observables:
        return  # written before samples had checksums
    crc = fib[SAMPLE_CRC]
    _check_chunks(crc, path)
    crc = crc[()]
    first = next(iter(observables.values()))
    n = min(len(el["value"]) for el in observables.values())
    for k in range(min(n, len(crc))):
        values = {name: el["value"][k] for name, el in observables.items()}
        if sample_crc(int(first["step"][k]), float(first["time"][k]), values) != int(crc[k]):
            raise OutputError(
                f"{path}: damaged fibernet output file (sample {k} does not match its checksum)"
            )


def _check_trajectory(nodes: h5py.Group, traj: dict, snapshots: list, path: str) -> None:
    """Frame k of the node trajectory is snapshot k's nodes, padded: the two must agree."""
    for ds in (nodes["position/value"], nodes["id/value"]):
        width = ds.chunks[1] if ds.chunks else 1
        need = [
            (k, j) + (0,) * (ds.ndim - 2)
            for k in range(min(ds.shape[0], len(snapshots)))
            for j in range(0, len(snapshots[k]["node_id"]), width)
        ]
        _check_chunks(ds, path, need)
    for k in range(min(len(traj["step"]), len(snapshots))):
        snap, n = snapshots[k], len(snapshots[k]["node_id"])
        ids, pos = traj["id"][k], traj["position"][k]
        if not (
            int(traj["step"][k]) == snap.get("step")
            and float(traj["time"][k]) == snap.get("time")
            and np.array_equal(traj["edges"][k], snap["edges"])
            and np.array_equal(ids[:n], snap["node_id"])
            and np.all(ids[n:] == -1)
            and np.array_equal(pos[:n], snap["position"])
            and np.all(np.isnan(pos[n:]))
        ):
            raise OutputError(
                f"{path}: damaged fibernet output file (trajectory frame {k} "
                f"does not match snapshot {k})"
            )


def _read_file(f: h5py.File, path: str) -> dict:
    fib = _check_fibernet(f, path)
    params = f["parameters"].attrs
    seed = to_python(params["seed"])
    versions = json.loads(to_python(params["versions"]))

    # h5py's item iterators hold its global lock while suspended: lists, so that an
    # error raised mid-iteration leaves no suspended generator holding it (see read)
    observables = {name: _element_arrays(g, path) for name, g in list(f["observables"].items())}

    nodes = f["particles/nodes"]
    pos = _element_arrays(nodes["position"], path, full=False)
    ids = _element_arrays(nodes["id"], path, full=False)
    edges = _element_arrays(nodes["box/edges"], path)
    n = min(len(pos["step"]), len(ids["step"]), len(edges["step"]))
    trajectory = {
        "step": pos["step"][:n],
        "time": pos["time"][:n],
        "edges": edges["value"][:n],
        "position": pos["value"][:n],
        "id": ids["value"][:n],
    }

    snapshots = []
    snap_group = fib["snapshots"]
    for name in sorted((k for k in snap_group if k.isdigit()), key=int):
        g = snap_group[name]
        snap = {"index": int(name)}
        snap.update({k: to_python(v) for k, v in list(g.attrs.items())})
        for key in SNAPSHOT_ARRAYS:
            ds = g[key]
            _check_chunks(ds, path)
            snap[key] = checked_array(ds, path, f"snapshot {name} {key}")
        snapshots.append(snap)
    _check_samples(fib, observables, path)
    _check_trajectory(nodes, trajectory, snapshots, path)

    json_names = (
        set(json.loads(to_python(fib.attrs[JSON_ATTRS]))) if JSON_ATTRS in fib.attrs else set()
    )
    attrs = {}
    for key, v in list(fib.attrs.items()):
        if key == JSON_ATTRS:
            continue
        v = to_python(v)
        attrs[key] = json.loads(v) if key in json_names else v

    return {
        "observables": observables,
        "trajectory": trajectory,
        "snapshots": snapshots,
        "config_toml": to_python(params["config_toml"]),
        "seed": int(seed),
        "versions": versions,
        "command": to_python(params["command"]) if "command" in params else "",
        "complete": bool(fib.attrs["complete"]),
        "attrs": attrs,
    }


def read(path) -> dict:
    """Load a whole fibernet output file into memory.

    Returns a dict with keys ``observables`` ({name: {"step", "time",
    "value"}}), ``trajectory`` ({"step", "time", "edges", "position", "id"},
    padded as in the file), ``snapshots`` (list of dicts: the snapshot's
    attributes, its arrays and ``index``), ``config_toml``, ``seed``,
    ``versions``, ``command``, ``complete`` and ``attrs`` (the ``/fibernet``
    attributes).  Units are those documented in ``docs/output.md``.

    Raises :class:`OutputError` with a one-line message for a missing,
    non-HDF5, truncated or non-fibernet file.  Files of runs still going or
    killed are read up to their last flush (``complete`` is then False).
    """
    path = os.fspath(path)
    f = _open(path)
    problem = None
    try:
        return _read_file(f, path)
    except OutputError as exc:
        problem = str(exc)
    except Exception as exc:
        problem = f"{path}: damaged fibernet output file ({one_line(exc)})"
    finally:
        f.close()
    # raised outside the handler, so the error carries no traceback of h5py's frames:
    # a suspended h5py iterator in them would hold h5py's global lock for as long as
    # the error lives, and every other thread (a run in guard.supervise's worker)
    # would wait on it for ever
    raise OutputError(problem)


def observable_attrs(path, names) -> tuple[dict[str, str], dict[str, str]]:
    """({name: unit}, {name: description}): the fibernet unit
    (:func:`~.layout.stored_unit`) and the description stored with each
    ``/observables/<name>/value`` of the file ``path``, ``""`` where one is missing
    (a file that :func:`read` has read: an unreadable one raises :class:`OutputError`)."""
    path = os.fspath(path)
    units: dict[str, str] = {}
    descriptions: dict[str, str] = {}
    f = _open(path)
    try:
        for name in names:
            attrs = f[f"observables/{name}/value"].attrs
            units[name] = stored_unit(attrs)
            descriptions[name] = (
                str(to_python(attrs["description"])) if "description" in attrs else ""
            )
    except (OSError, KeyError, RuntimeError) as exc:
        raise OutputError(f"{path}: damaged fibernet output file ({one_line(exc)})") from None
    finally:
        f.close()
    return units, descriptions


def file_kind(path) -> str:
    """What is at ``path``, never raising: "complete" (a fibernet output whose run
    closed normally), "unfinished" (one that did not), "newer" (one a newer fibernet
    wrote, which this one cannot read), "foreign" (anything else that is there and
    that fibernet cannot tell for its own: not HDF5, an HDF5 file that opens and is
    not a fibernet output, a file it may not read, a FIFO or device), or "" (no
    file, or what a killed run or a full disk leaves of fibernet's own: empty,
    zero-filled, a damaged or truncated HDF5 file)."""
    path = os.fspath(path)
    try:
        st = os.stat(path)
    except OSError:
        return "" if not os.path.lexists(path) else "foreign"  # a dangling link
    if stat.S_ISDIR(st.st_mode):
        return ""  # said of its own where a file should be written ("is a directory")
    if not stat.S_ISREG(st.st_mode) or not os.access(path, os.R_OK):
        return "foreign"  # cannot tell: never replaced
    try:
        if st.st_size and not h5py.is_hdf5(path):
            return "" if looks_damaged(path, HDF5_SIGNATURE) else "foreign"
        f = _open(path)
    except Exception:
        return ""
    try:
        fib = _check_fibernet(f, path)
        return "complete" if bool(fib.attrs["complete"]) else "unfinished"
    except _NotFibernet:
        return "foreign"
    except _Newer:
        return "newer"
    except Exception:
        return ""
    finally:
        try:
            f.close()
        except Exception:
            pass


def file_head(path, n: int = 4096) -> bytes | None:
    """The first ``n`` bytes of the regular file ``path``; None where it is not one
    (a FIFO, whose open would wait for a writer, a device, a directory) or cannot be
    read. Never raises."""
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return None
        with open(os.fspath(path), "rb") as fh:
            return fh.read(n)
    except OSError:
        return None


def looks_damaged(path, start: bytes) -> bool:
    """Whether the file ``path``, which should begin with ``start`` (a format's
    signature, a header line), is what a crash, a power loss or a full disk leaves of
    such a file: empty, zero-filled (its first 4 KiB), or cut short inside ``start``.
    Such a file is fibernet's own, to be redone; one that begins with anything else,
    or that cannot be read (a FIFO, a file of another user's), is someone else's,
    never replaced. Never raises."""
    head = file_head(path)
    if head is None:
        return False
    return not head.strip(b"\0") or (len(head) < len(start) and start.startswith(head))


def is_foreign(path) -> bool:
    """True for a file fibernet did not write (:func:`file_kind`); a sweep never replaces one."""
    return file_kind(path) == "foreign"


def is_complete(path) -> bool:
    """True only for a readable fibernet file whose run closed normally; never raises."""
    return file_kind(path) == "complete"
