"""HDF5 output of fibernet runs, laid out after H5MD 1.1.

One run writes one file.  Standard H5MD tools can read the time series under
``/observables`` and the node trajectory under ``/particles/nodes``; the full
network topology at selected moments, which H5MD has no element for, is kept
in ``/fibernet/snapshots``.  ``docs/output.md`` describes every object.

Units are the model's reduced units; each observable's unit and description, as
stored with it, come from the registry :mod:`fibernet.vocabulary`.
"""

from __future__ import annotations

import itertools
import json
import os
import zlib

import h5py
import numpy as np

from .errors import one_line
from .vocabulary import DIAGNOSTICS, FRACTION, LENGTH, OBSERVABLES, TIME, observable

__all__ = [
    "DIAGNOSTICS",
    "FORMAT_VERSION",
    "OBSERVABLES",
    "OutputError",
    "WriteError",
    "Writer",
    "is_complete",
    "observable_attrs",
    "read",
]

FORMAT_VERSION = 1
H5MD_VERSION = (1, 1)

# A position chunk of 1024 nodes is 24 KiB: large enough for cheap I/O on
# big networks, small enough that padding of small networks costs little.
_NODE_CHUNK = 1024
_FRAME_CHUNK = 256
_SNAPSHOT_FRAME_CHUNK = 16

_JSON_ATTRS = "_json_attrs"
_SAMPLE_CRC = "sample_crc"
_RESERVED_ATTRS = {"complete", "format_version", _JSON_ATTRS}

# name -> (dtype, trailing shape, leading-size symbol, unit, description)
# Leading sizes: N nodes, M strands, F fibers; None = fixed shape.
_SNAPSHOT_ARRAYS: dict[str, tuple[type, tuple[int, ...], str | None, str, str]] = {
    "edges": (np.float64, (3,), None, LENGTH, "box edge lengths (x, y, z)"),
    "node_id": (np.int64, (), "N", "", "persistent id of each slip-link"),
    "position": (np.float64, (3,), "N", LENGTH, "slip-link positions"),
    "node_fibers": (np.int64, (2,), "N", "", "indices of the two fibers joined by each slip-link"),
    "strand_nodes": (np.int64, (2,), "M", "", "node ids (a, b) at the ends of each strand"),
    "strand_n": (np.float64, (), "M", FRACTION, "fiber fraction n of each strand"),
    "strand_fiber": (np.int64, (), "M", "", "fiber index each strand belongs to"),
    "strand_image": (
        np.int32,
        (3,),
        "M",
        "",
        "periodic image shift: strand vector = position[b] - position[a] + image*edges",
    ),
    "end_n": (np.float64, (2,), "F", FRACTION, "fiber fraction n of the left and right dangling ends"),
    "fiber_Z": (np.int64, (), "F", "", "number of slip-links on each fiber"),
}


class OutputError(Exception):
    """A fibernet output file cannot be written or read; the message is one line naming the file."""


class WriteError(OutputError):
    """Writing to an open file failed (full disk, file size limit, I/O error).

    After this HDF5 may hold unwritable state for the file: the caller should not
    expect a clean close, and the file is to be rebuilt from its checkpoint.
    """


# h5py objects of files whose writes failed, kept until the process ends (Writer._broke)
_WRECKS: list = []


def _sample_crc(step: int, time: float, values: dict) -> int:
    c = zlib.crc32(np.int64(step).tobytes())
    c = zlib.crc32(np.float64(time).tobytes(), c)
    for name in sorted(values):
        c = zlib.crc32(np.ascontiguousarray(values[name]).tobytes(), c)
    return c


def _text(value: str) -> np.ndarray:
    """A string attribute value as fixed-length UTF-8.

    Variable-length strings live in HDF5's global heap, which has no checksum: a
    damaged byte there reads back as silently different text, and a damaged heap
    length can hang the reader. Fixed-length strings sit in the attribute itself,
    under the object header's checksum.
    """
    data = str(value).encode("utf-8")
    return np.array(data, dtype=h5py.string_dtype("utf-8", max(1, len(data))))


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


def _to_python(value):
    """HDF5 attribute -> plain Python value (str, int, float, bool, list or ndarray)."""
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.generic):
        return _to_python(value.item())
    if isinstance(value, np.ndarray):
        if value.dtype.kind in ("S", "O", "U"):
            return [_to_python(v) for v in value.tolist()]
        return value
    return value


class Writer:
    """Write one fibernet run to an HDF5 file with H5MD 1.1 layout.

    Parameters
    ----------
    path
        Output file.  Its directory must exist and be writable.
    config_toml
        The fully resolved configuration, as TOML text.
    seed
        Random seed of the run.
    versions
        Versions of the software used, e.g. ``{"fibernet": ..., "numpy": ...}``.
    creator_version
        fibernet version string, stored in ``/h5md/creator``.
    author
        Person responsible for the run (``/h5md/author``).
    overwrite
        Replace an existing file instead of refusing it.
    command
        Command line that started the run, kept for provenance.

    The file is marked incomplete (``/fibernet`` attribute ``complete`` is
    False) until :meth:`close` is called with ``complete=True``; it is
    flushed after every sample and snapshot so that a crash leaves a readable
    file holding everything written up to the last flush.
    """

    def __init__(
        self,
        path,
        *,
        config_toml: str,
        seed: int,
        versions: dict,
        creator_version: str,
        author: str = "fibernet user",
        overwrite: bool = False,
        command: str = "",
    ):
        self.path = os.fspath(path)
        self._file: h5py.File | None = None
        self._obs: dict[str, h5py.Dataset] | None = None
        self._crc: h5py.Dataset | None = None
        self._broken = False
        self._obs_step: h5py.Dataset | None = None
        self._obs_time: h5py.Dataset | None = None
        self._n_samples = 0
        self._n_frames = 0
        self._n_snapshots = 0
        self._json_attrs: list[str] = []

        self._check_target(overwrite)
        try:
            versions_json = json.dumps(dict(versions), sort_keys=True, default=_json_default)
        except (TypeError, ValueError) as exc:
            raise OutputError(f"{self.path}: versions must be a JSON-serialisable dict ({one_line(exc)})") from None
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
            raise OutputError(f"{self.path}: seed must be an integer, got {seed!r}")

        try:
            # File format version 2 (HDF5 >= 1.8 superblock), as H5MD recommends.
            self._file = h5py.File(self.path, "w", libver=("v108", "latest"))
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot create file ({one_line(exc)})") from None
        try:
            self._build_layout(
                config_toml=str(config_toml),
                seed=int(seed),
                versions_json=versions_json,
                creator_version=str(creator_version),
                author=str(author),
                command=str(command),
            )
            self._file.flush()
        except Exception as exc:
            # A half-built file would look like a crashed run; remove it.
            self._file.close()
            self._file = None
            try:
                os.remove(self.path)
            except OSError:
                pass
            raise OutputError(f"{self.path}: cannot initialise output file ({one_line(exc)})") from None

    # -- set-up ---------------------------------------------------------

    def _check_target(self, overwrite: bool) -> None:
        directory = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(directory):
            raise OutputError(f"{self.path}: directory {directory} does not exist")
        if not os.access(directory, os.W_OK | os.X_OK):
            raise OutputError(f"{self.path}: directory {directory} is not writable")
        if os.path.isdir(self.path):
            raise OutputError(f"{self.path}: is a directory")
        if os.path.lexists(self.path) and not overwrite:
            raise OutputError(f"output file {self.path} exists; use --overwrite")
        if os.path.lexists(self.path) and not os.access(self.path, os.W_OK):
            raise OutputError(f"{self.path}: existing file is not writable")

    def _build_layout(self, *, config_toml, seed, versions_json, creator_version, author, command) -> None:
        f = self._file
        h5md = f.create_group("h5md")
        h5md.attrs["version"] = np.array(H5MD_VERSION, dtype=np.int32)
        h5md.create_group("author").attrs["name"] = _text(author)
        creator = h5md.create_group("creator")
        creator.attrs["name"] = _text("fibernet")
        creator.attrs["version"] = _text(creator_version)

        params = f.create_group("parameters")
        params.attrs["config_toml"] = _text(config_toml)
        # Seeds from SeedSequence entropy can exceed int64; keep them exact as text.
        if -(2**63) <= seed < 2**63:
            params.attrs["seed"] = np.int64(seed)
        else:
            params.attrs["seed"] = _text(str(seed))
        params.attrs["versions"] = _text(versions_json)
        if command:
            params.attrs["command"] = _text(command)

        nodes = f.create_group("particles").create_group("nodes")
        box = nodes.create_group("box")
        box.attrs["dimension"] = np.int32(3)
        # H5MD requires fixed-length strings for boundary.
        box.attrs["boundary"] = np.array([b"periodic"] * 3, dtype="S8")
        edges = self._element(box, "edges", (3,), np.float64, np.nan, LENGTH,
                              "box edge lengths (x, y, z)", frame_chunk=_SNAPSHOT_FRAME_CHUNK)
        # Box, positions and ids are sampled together: one step/time pair, hard-linked.
        step, time = edges.parent["step"], edges.parent["time"]
        self._frame_step, self._frame_time = step, time
        self._edges = edges
        self._position = self._element(nodes, "position", (0, 3), np.float64, np.nan, LENGTH,
                                       "slip-link positions; rows past the frame's node count are NaN",
                                       step=step, time=time, grow=(None, 3),
                                       chunks=(1, _NODE_CHUNK, 3))
        self._id = self._element(nodes, "id", (0,), np.int64, -1, "",
                                 "slip-link ids; -1 marks padding past the frame's node count",
                                 step=step, time=time, grow=(None,), chunks=(1, _NODE_CHUNK))

        f.create_group("observables")
        fib = f.create_group("fibernet")
        fib.attrs["complete"] = np.bool_(False)
        fib.attrs["format_version"] = np.int64(FORMAT_VERSION)
        fib.create_group("snapshots")

    @staticmethod
    def _element(parent, name, shape, dtype, fill, unit, description, *, step=None, time=None,
                 grow=None, chunks=None, frame_chunk=_FRAME_CHUNK) -> h5py.Dataset:
        """Create an H5MD time-dependent element; return its ``value`` dataset."""
        group = parent.create_group(name)
        if step is None:
            step = group.create_dataset("step", shape=(0,), maxshape=(None,), dtype=np.int64,
                                        chunks=(frame_chunk,), fletcher32=True)
            time = group.create_dataset("time", shape=(0,), maxshape=(None,), dtype=np.float64,
                                        chunks=(frame_chunk,), fletcher32=True)
            time.attrs["unit"] = _text(TIME)
        else:
            group["step"] = step
            group["time"] = time
        tail = tuple(shape) if grow is None else tuple(grow)
        if chunks is None:
            chunks = (frame_chunk,) + tuple(shape)
        value = group.create_dataset("value", shape=(0,) + tuple(shape), maxshape=(None,) + tail,
                                     dtype=dtype, chunks=chunks, fillvalue=fill, fletcher32=True)
        value.attrs["unit"] = _text(unit)
        value.attrs["description"] = _text(description)
        return value

    # -- writing --------------------------------------------------------

    def _check_open(self) -> h5py.File:
        if self._file is None:
            raise OutputError(f"{self.path}: writer is closed")
        if self._broken:
            raise WriteError(f"{self.path}: an earlier write to this file failed")
        return self._file

    def append_sample(self, step: int, time: float, values: dict, *, flush: bool = True) -> None:
        """Append one sample of the observables.

        ``step`` is the integration step, ``time`` the simulation time in
        ``zeta n0/k_e``; ``values`` maps observable names (see
        :data:`fibernet.vocabulary.OBSERVABLES` for names and units) to scalars or fixed-shape
        arrays.  The first call fixes the set of names and each shape.
        ``flush=False`` leaves the flush to a later call (rebuilding a file).
        """
        f = self._check_open()
        arrays = {}
        for name, v in values.items():
            a = np.asarray(v)
            if a.dtype.kind not in "biuf":
                raise OutputError(f"{self.path}: observable {name!r} is not numeric ({a.dtype})")
            arrays[name] = a
        if self._obs is None:
            self._create_observables(f, arrays)
        else:
            given, known = set(arrays), set(self._obs)
            if given != known:
                parts = []
                if known - given:
                    parts.append("missing " + ", ".join(sorted(known - given)))
                if given - known:
                    parts.append("unexpected " + ", ".join(sorted(given - known)))
                raise OutputError(f"{self.path}: sample keys differ from the first sample ({'; '.join(parts)})")
            for name, a in arrays.items():
                if a.shape != self._obs[name].shape[1:]:
                    raise OutputError(f"{self.path}: observable {name!r} has shape {a.shape}, "
                                      f"expected {self._obs[name].shape[1:]}")
        k = self._n_samples
        stored = {name: np.asarray(a, self._obs[name].dtype) for name, a in arrays.items()}
        try:
            # Values before step/time: a reader trusts only frames that have a step.
            for name, a in stored.items():
                ds = self._obs[name]
                ds.resize(k + 1, axis=0)
                ds[k] = a
            self._crc.resize((k + 1,))
            self._crc[k] = _sample_crc(int(step), float(time), stored)
            self._obs_step.resize((k + 1,))
            self._obs_step[k] = int(step)
            self._obs_time.resize((k + 1,))
            self._obs_time[k] = float(time)
            if flush:
                f.flush()
        except (OSError, RuntimeError) as exc:
            raise self._broke(f"cannot write sample ({one_line(exc)})", locals()) from None
        self._n_samples = k + 1

    def _create_observables(self, f: h5py.File, arrays: dict) -> None:
        if not arrays:
            raise OutputError(f"{self.path}: first sample has no observables")
        # Check everything first so a refused sample leaves no half-made elements.
        for name, a in arrays.items():
            if not isinstance(name, str) or "/" in name or name in (".", ""):
                raise OutputError(f"{self.path}: invalid observable name {name!r}")
            if a.size == 0:
                raise OutputError(f"{self.path}: observable {name!r} is empty")
        group = f["observables"]
        self._obs = {}
        for name, a in arrays.items():
            dtype = np.int64 if a.dtype.kind in "biu" else np.float64
            fill = -1 if dtype is np.int64 else np.nan
            known = observable(name)
            unit, description = known.unit, known.description
            value = self._element(group, name, a.shape, dtype, fill, unit, description,
                                  step=self._obs_step, time=self._obs_time)
            if self._obs_step is None:
                # The first observable owns step/time; the rest hard-link them.
                self._obs_step = value.parent["step"]
                self._obs_time = value.parent["time"]
            self._obs[name] = value
        self._crc = f["fibernet"].create_dataset(
            _SAMPLE_CRC, shape=(0,), maxshape=(None,), dtype=np.uint32, chunks=(_FRAME_CHUNK,),
            fletcher32=True)
        self._crc.attrs["description"] = _text(
            "CRC-32 of each sample: step, time and every observable's value, in name order")

    def write_snapshot(self, step, time, *, d_over_d0, stage, label, edges, node_id, position,
                       node_fibers, strand_nodes, strand_n, strand_fiber, strand_image, end_n,
                       fiber_Z, flush: bool = True) -> None:
        """Store the full network state and append a frame to the node trajectory.

        Shapes: ``edges`` (3,) in r0; ``node_id`` (N,); ``position`` (N, 3) in
        r0; ``node_fibers`` (N, 2); ``strand_nodes`` (M, 2) node ids;
        ``strand_n`` (M,) in n0; ``strand_fiber`` (M,); ``strand_image``
        (M, 3) with strand vector = position[b] - position[a] + image*edges;
        ``end_n`` (F, 2) in n0; ``fiber_Z`` (F,).  ``time`` in zeta n0/k_e,
        ``stage`` as for the ``stage`` observable, ``label`` free text.
        """
        f = self._check_open()
        given = dict(edges=edges, node_id=node_id, position=position, node_fibers=node_fibers,
                     strand_nodes=strand_nodes, strand_n=strand_n, strand_fiber=strand_fiber,
                     strand_image=strand_image, end_n=end_n, fiber_Z=fiber_Z)
        arrays = self._check_snapshot_arrays(given)
        k = self._n_snapshots
        snaps = f["fibernet/snapshots"]
        final = f"{k:03d}"
        # Build under a temporary name and rename when whole, so a crash
        # mid-snapshot never leaves a numbered group with arrays missing.
        tmp = f".partial_{final}"
        try:
            if tmp in snaps:
                del snaps[tmp]
            g = snaps.create_group(tmp)
            g.attrs["step"] = np.int64(step)
            g.attrs["time"] = np.float64(time)
            g.attrs["d_over_d0"] = np.float64(d_over_d0)
            g.attrs["stage"] = np.int64(stage)
            g.attrs["label"] = _text(str(label))
            made = []  # held until the end: a dataset freed after a failed write fails again
            for name, a in arrays.items():
                # contiguous: its address sits in the checksummed object header, and
                # the CRC attribute checks the data (no chunk index to go astray)
                ds = g.create_dataset(name, data=a)
                made.append(ds)
                ds.attrs["crc32"] = np.uint32(zlib.crc32(np.ascontiguousarray(a).tobytes()))
                unit, description = _SNAPSHOT_ARRAYS[name][3:]
                if unit:
                    ds.attrs["unit"] = _text(unit)
                ds.attrs["description"] = _text(description)
            snaps.move(tmp, final)
            self._append_frame(int(step), float(time), arrays["edges"], arrays["node_id"], arrays["position"])
            if flush:
                f.flush()
        except (OSError, RuntimeError) as exc:
            raise self._broke(f"cannot write snapshot {final} ({one_line(exc)})", locals()) from None
        self._n_snapshots = k + 1

    def _check_snapshot_arrays(self, given: dict) -> dict:
        sizes: dict[str, tuple[int, str]] = {}
        out = {}
        for name, (dtype, tail, sym, _unit, _desc) in _SNAPSHOT_ARRAYS.items():
            a = np.asarray(given[name])
            if np.dtype(dtype).kind == "i" and a.size and a.dtype.kind not in "biu":
                raise OutputError(f"{self.path}: snapshot array {name!r} must be integer, got {a.dtype}")
            if a.size == 0 and sym is not None:
                a = a.reshape((0,) + tail)
            want_ndim = len(tail) + (0 if sym is None else 1)
            if a.ndim != want_ndim or a.shape[a.ndim - len(tail):] != tail:
                lead = "" if sym is None else f"{sym}, "
                raise OutputError(f"{self.path}: snapshot array {name!r} has shape {a.shape}, "
                                  f"expected ({lead}{', '.join(map(str, tail))})")
            if sym is not None:
                n = a.shape[0]
                if sym in sizes and sizes[sym][0] != n:
                    other_n, other = sizes[sym]
                    raise OutputError(f"{self.path}: snapshot arrays {other!r} and {name!r} disagree "
                                      f"on {sym} ({other_n} vs {n})")
                sizes.setdefault(sym, (n, name))
            out[name] = a.astype(dtype, copy=False)
        return out

    def _append_frame(self, step, time, edges, node_id, position) -> None:
        k = self._n_frames
        n = node_id.shape[0]
        width = max(self._position.shape[1], n)
        # Older frames' new columns read as the fill values (NaN, -1).
        self._position.resize((k + 1, width, 3))
        self._id.resize((k + 1, width))
        self._edges.resize((k + 1, 3))
        row = np.full((width, 3), np.nan)
        row[:n] = position
        self._position[k] = row
        ids = np.full(width, -1, dtype=np.int64)
        ids[:n] = node_id
        self._id[k] = ids
        self._edges[k] = edges
        self._frame_step.resize((k + 1,))
        self._frame_step[k] = step
        self._frame_time.resize((k + 1,))
        self._frame_time[k] = time
        self._n_frames = k + 1

    def set_attr(self, name: str, value, *, flush: bool = True) -> None:
        """Store extra run metadata as an attribute of ``/fibernet``.

        Strings, numbers, booleans and numeric arrays are stored as they are;
        dicts, lists of non-numbers and None are stored as JSON text and
        decoded again by :func:`read`. ``flush=False`` lets it reach the file
        with the next flush.
        """
        f = self._check_open()
        if name in _RESERVED_ATTRS:
            raise OutputError(f"{self.path}: attribute name {name!r} is reserved")
        attrs = f["fibernet"].attrs
        as_json = False
        if isinstance(value, (dict, type(None))):
            as_json = True
        elif isinstance(value, (list, tuple)):
            arr = np.asarray(value) if value else np.asarray([], dtype=np.float64)
            as_json = arr.dtype.kind not in "biuf"
            if not as_json:
                value = arr
        try:
            if as_json:
                attrs[name] = _text(json.dumps(value, sort_keys=True, default=_json_default))
                if name not in self._json_attrs:
                    self._json_attrs.append(name)
            else:
                attrs[name] = _text(value) if isinstance(value, str) else value
                if name in self._json_attrs:
                    self._json_attrs.remove(name)
            if self._json_attrs:
                attrs[_JSON_ATTRS] = _text(json.dumps(self._json_attrs))
            elif _JSON_ATTRS in attrs:
                del attrs[_JSON_ATTRS]
            if flush:
                f.flush()
        except (OSError, RuntimeError) as exc:
            raise self._broke(f"cannot store attribute {name!r} ({one_line(exc)})", locals()) from None
        except (TypeError, ValueError) as exc:
            raise OutputError(f"{self.path}: cannot store attribute {name!r} ({one_line(exc)})") from None

    def flush(self) -> None:
        """Push everything written so far to the file."""
        f = self._check_open()
        try:
            f.flush()
        except (OSError, RuntimeError) as exc:
            raise self._broke(f"cannot flush file ({one_line(exc)})", locals()) from None

    def _broke(self, what: str, frame: dict) -> WriteError:
        # A failed write leaves HDF5 with dirty state it cannot flush: every h5py
        # object freed from now on fails again and prints a traceback, and closing
        # the file can crash the process. So the objects involved are kept alive,
        # nothing more is written, and close() lets the file go without flushing.
        self._broken = True
        _WRECKS.append((self._file, frame))
        return WriteError(f"{self.path}: {what}")

    def close(self, complete: bool = True) -> None:
        """Close the file; ``complete=False`` marks a run that did not finish."""
        if self._file is None:
            return
        if self._broken:
            self._file = None
            if complete:
                raise WriteError(f"{self.path}: cannot finalise file after a failed write")
            return
        f, self._file = self._file, None
        try:
            f["fibernet"].attrs["complete"] = np.bool_(bool(complete))
            f.flush()
        except (OSError, RuntimeError) as exc:
            self._file = f
            raise self._broke(f"cannot finalise file ({one_line(exc)})", locals()) from None
        f.close()

    @property
    def closed(self) -> bool:
        return self._file is None

    def __enter__(self) -> Writer:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.close(complete=exc_type is None)
        return False


# -- reading -------------------------------------------------------------


def _open(path: str) -> h5py.File:
    if not os.path.exists(path):
        raise OutputError(f"{path}: no such file")
    if os.path.isdir(path):
        raise OutputError(f"{path}: is a directory")
    if not h5py.is_hdf5(path):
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


def _check_fibernet(f: h5py.File, path: str) -> h5py.Group:
    fib = f.get("fibernet")
    if not isinstance(fib, h5py.Group) or "format_version" not in fib.attrs or "h5md" not in f:
        raise OutputError(f"{path}: not a fibernet output file")
    version = int(fib.attrs["format_version"])
    if version > FORMAT_VERSION:
        raise OutputError(f"{path}: format_version {version} is newer than this fibernet reads ({FORMAT_VERSION})")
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
    ok = (len(have) == len(index) and all(o in have for o in need)
          and all(c.filter_mask == 0 and c.size == size
                  and all(x < n for x, n in zip(c.chunk_offset, ds.shape)) for c in index))
    if not ok:
        raise OutputError(f"{path}: damaged fibernet output file (chunk index of {ds.name} "
                          f"does not match its data)")


def _check_samples(fib: h5py.Group, observables: dict, path: str) -> None:
    if _SAMPLE_CRC not in fib or not observables:
        return  # written before samples had checksums
    crc = fib[_SAMPLE_CRC]
    _check_chunks(crc, path)
    crc = crc[()]
    first = next(iter(observables.values()))
    n = min(len(el["value"]) for el in observables.values())
    for k in range(min(n, len(crc))):
        values = {name: el["value"][k] for name, el in observables.items()}
        if _sample_crc(int(first["step"][k]), float(first["time"][k]), values) != int(crc[k]):
            raise OutputError(f"{path}: damaged fibernet output file (sample {k} does not match "
                              f"its checksum)")


def _check_trajectory(nodes: h5py.Group, traj: dict, snapshots: list, path: str) -> None:
    """Frame k of the node trajectory is snapshot k's nodes, padded: the two must agree."""
    for ds in (nodes["position/value"], nodes["id/value"]):
        width = ds.chunks[1] if ds.chunks else 1
        need = [(k, j) + (0,) * (ds.ndim - 2) for k in range(min(ds.shape[0], len(snapshots)))
                for j in range(0, len(snapshots[k]["node_id"]), width)]
        _check_chunks(ds, path, need)
    for k in range(min(len(traj["step"]), len(snapshots))):
        snap, n = snapshots[k], len(snapshots[k]["node_id"])
        ids, pos = traj["id"][k], traj["position"][k]
        if not (int(traj["step"][k]) == snap.get("step") and float(traj["time"][k]) == snap.get("time")
                and np.array_equal(traj["edges"][k], snap["edges"])
                and np.array_equal(ids[:n], snap["node_id"]) and np.all(ids[n:] == -1)
                and np.array_equal(pos[:n], snap["position"]) and np.all(np.isnan(pos[n:]))):
            raise OutputError(f"{path}: damaged fibernet output file (trajectory frame {k} "
                              f"does not match snapshot {k})")


def _read_file(f: h5py.File, path: str) -> dict:
    fib = _check_fibernet(f, path)
    params = f["parameters"].attrs
    seed = _to_python(params["seed"])
    versions = json.loads(_to_python(params["versions"]))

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
        snap.update({k: _to_python(v) for k, v in list(g.attrs.items())})
        for key in _SNAPSHOT_ARRAYS:
            ds = g[key]
            _check_chunks(ds, path)
            snap[key] = ds[()]
            if "crc32" in ds.attrs and int(ds.attrs["crc32"]) != zlib.crc32(
                    np.ascontiguousarray(snap[key]).tobytes()):
                raise OutputError(f"{path}: damaged fibernet output file (snapshot {name} "
                                  f"{key} does not match its checksum)")
        snapshots.append(snap)
    _check_samples(fib, observables, path)
    _check_trajectory(nodes, trajectory, snapshots, path)

    json_names = set(json.loads(_to_python(fib.attrs[_JSON_ATTRS]))) if _JSON_ATTRS in fib.attrs else set()
    attrs = {}
    for key, v in list(fib.attrs.items()):
        if key == _JSON_ATTRS:
            continue
        v = _to_python(v)
        attrs[key] = json.loads(v) if key in json_names else v

    return {
        "observables": observables,
        "trajectory": trajectory,
        "snapshots": snapshots,
        "config_toml": _to_python(params["config_toml"]),
        "seed": int(seed),
        "versions": versions,
        "command": _to_python(params["command"]) if "command" in params else "",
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
    """({name: unit}, {name: description}): the attributes stored with each
    ``/observables/<name>/value`` of the file ``path``, ``""`` where one is missing
    (a file that :func:`read` has read: an unreadable one raises :class:`OutputError`)."""
    path = os.fspath(path)
    units: dict[str, str] = {}
    descriptions: dict[str, str] = {}
    f = _open(path)
    try:
        for name in names:
            attrs = f[f"observables/{name}/value"].attrs
            units[name] = str(_to_python(attrs["unit"])) if "unit" in attrs else ""
            descriptions[name] = str(_to_python(attrs["description"])) if "description" in attrs else ""
    except (OSError, KeyError, RuntimeError) as exc:
        raise OutputError(f"{path}: damaged fibernet output file ({one_line(exc)})") from None
    finally:
        f.close()
    return units, descriptions


def is_complete(path) -> bool:
    """True only for a readable fibernet file whose run closed normally; never raises."""
    try:
        f = _open(os.fspath(path))
    except Exception:
        return False
    try:
        fib = _check_fibernet(f, os.fspath(path))
        return bool(fib.attrs["complete"])
    except Exception:
        return False
    finally:
        try:
            f.close()
        except Exception:
            pass
