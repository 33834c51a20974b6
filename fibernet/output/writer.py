"""Writing one run to an HDF5 file laid out after H5MD 1.1 (:class:`Writer`).

Every sample is flushed as it comes, with its checksum, so that a killed run
leaves a file readable up to its last sample; a failed write turns into a
:class:`~.layout.WriteError` and the file is to be rebuilt from its checkpoint.
"""

from __future__ import annotations

import json
import os
import tempfile
import zlib

import h5py
import numpy as np

from ..errors import one_line
from ..vocabulary import LENGTH, TIME, observable
from .layout import (
    CREATING_SUFFIX,
    FORMAT_VERSION,
    FRAME_CHUNK,
    H5MD_VERSION,
    JSON_ATTRS,
    NODE_CHUNK,
    RESERVED_ATTRS,
    SAMPLE_CRC,
    SNAPSHOT_ARRAYS,
    SNAPSHOT_FRAME_CHUNK,
    OutputError,
    WriteError,
    checked_array,
    creating_prefix,
    json_default,
    sample_crc,
    set_units,
    text_attr,
    to_python,
)

# h5py objects of files whose writes failed, kept until the process ends (Writer._broke)
_WRECKS: list = []


class StoredArray:
    """A dataset of an open output file that numpy reads when it converts it
    (``np.asarray``): ``np.savez`` then reads and writes one at a time. Raises
    :class:`OutputError` where the data no longer matches the CRC it was written with."""

    def __init__(self, ds: h5py.Dataset, path: str):
        self.ds, self.path = ds, path
        self.shape, self.dtype = ds.shape, ds.dtype

    def __array__(self, dtype=None, copy=None):
        a = checked_array(self.ds, self.path, self.ds.name)
        return a if dtype is None else a.astype(dtype)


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
            versions_json = json.dumps(dict(versions), sort_keys=True, default=json_default)
        except (TypeError, ValueError) as exc:
            raise OutputError(
                f"{self.path}: versions must be a JSON-serialisable dict ({one_line(exc)})"
            ) from None
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
            raise OutputError(f"{self.path}: seed must be an integer, got {seed!r}")

        # Built under a name of its own, renamed to path once its skeleton is flushed
        # (layout.CREATING_SUFFIX: a kill in between leaves no truncated file at path).
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(
                dir=os.path.dirname(os.path.abspath(self.path)),
                prefix=creating_prefix(self.path),
                suffix=CREATING_SUFFIX,
            )
            os.close(fd)
            # mkstemp makes it private (0600); a result is as readable as any other
            # file the user makes (the umask's mode), as it was before the rename
            os.chmod(tmp, new_file_mode())
            # File format version 2 (HDF5 >= 1.8 superblock), as H5MD recommends.
            self._file = h5py.File(tmp, "w", libver=("v108", "latest"))
        except OSError as exc:
            _remove(tmp)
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
            # HDF5 keeps writing through its open descriptor, whatever the name
            os.replace(tmp, self.path)
        except Exception as exc:
            # A half-built file would look like a crashed run; remove it.
            self._file.close()
            self._file = None
            _remove(tmp)
            raise OutputError(
                f"{self.path}: cannot initialise output file ({one_line(exc)})"
            ) from None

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
            raise OutputError(
                f"output file {self.path} exists; use --overwrite (overwrite=True in Python)"
            )
        if os.path.lexists(self.path) and not os.access(self.path, os.W_OK):
            raise OutputError(f"{self.path}: existing file is not writable")

    def _build_layout(
        self, *, config_toml, seed, versions_json, creator_version, author, command
    ) -> None:
        f = self._file
        h5md = f.create_group("h5md")
        h5md.attrs["version"] = np.array(H5MD_VERSION, dtype=np.int32)
        h5md.create_group("author").attrs["name"] = text_attr(author)
        creator = h5md.create_group("creator")
        creator.attrs["name"] = text_attr("fibernet")
        creator.attrs["version"] = text_attr(creator_version)

        params = f.create_group("parameters")
        params.attrs["config_toml"] = text_attr(config_toml)
        # Seeds from SeedSequence entropy can exceed int64; keep them exact as text.
        if -(2**63) <= seed < 2**63:
            params.attrs["seed"] = np.int64(seed)
        else:
            params.attrs["seed"] = text_attr(str(seed))
        params.attrs["versions"] = text_attr(versions_json)
        if command:
            params.attrs["command"] = text_attr(command)

        nodes = f.create_group("particles").create_group("nodes")
        box = nodes.create_group("box")
        box.attrs["dimension"] = np.int32(3)
        # H5MD requires fixed-length strings for boundary.
        box.attrs["boundary"] = np.array([b"periodic"] * 3, dtype="S8")
        edges = self._element(
            box,
            "edges",
            (3,),
            np.float64,
            np.nan,
            LENGTH,
            "box edge lengths (x, y, z)",
            frame_chunk=SNAPSHOT_FRAME_CHUNK,
            trajectory=True,
        )
        # Box, positions and ids are sampled together: one step/time pair, hard-linked.
        step, time = edges.parent["step"], edges.parent["time"]
        self._frame_step, self._frame_time = step, time
        self._edges = edges
        self._position = self._element(
            nodes,
            "position",
            (0, 3),
            np.float64,
            np.nan,
            LENGTH,
            "slip-link positions; rows past the frame's node count are NaN",
            step=step,
            time=time,
            trajectory=True,
            grow=(None, 3),
            chunks=(1, NODE_CHUNK, 3),
        )
        self._id = self._element(
            nodes,
            "id",
            (0,),
            np.int64,
            -1,
            "",
            "slip-link ids; -1 marks padding past the frame's node count",
            step=step,
            time=time,
            grow=(None,),
            chunks=(1, NODE_CHUNK),
        )

        f.create_group("observables")
        fib = f.create_group("fibernet")
        fib.attrs["complete"] = np.bool_(False)
        fib.attrs["format_version"] = np.int64(FORMAT_VERSION)
        fib.create_group("snapshots")

    @staticmethod
    def _element(
        parent,
        name,
        shape,
        dtype,
        fill,
        unit,
        description,
        *,
        step=None,
        time=None,
        grow=None,
        chunks=None,
        frame_chunk=FRAME_CHUNK,
        trajectory=False,
    ) -> h5py.Dataset:
        """Create an H5MD time-dependent element; return its ``value`` dataset.

        ``unit``: the fibernet unit of ``value`` (:func:`~.layout.set_units`; the
        ``time`` made here is in zeta n0/k_e); ``trajectory``: an element of the node
        trajectory, which MDAnalysis reads (its stand-in H5MD units).
        """
        group = parent.create_group(name)
        if step is None:
            step = group.create_dataset(
                "step",
                shape=(0,),
                maxshape=(None,),
                dtype=np.int64,
                chunks=(frame_chunk,),
                fletcher32=True,
            )
            time = group.create_dataset(
                "time",
                shape=(0,),
                maxshape=(None,),
                dtype=np.float64,
                chunks=(frame_chunk,),
                fletcher32=True,
            )
            set_units(time.attrs, TIME, trajectory=trajectory)
        else:
            group["step"] = step
            group["time"] = time
        tail = tuple(shape) if grow is None else tuple(grow)
        if chunks is None:
            chunks = (frame_chunk,) + tuple(shape)
        value = group.create_dataset(
            "value",
            shape=(0,) + tuple(shape),
            maxshape=(None,) + tail,
            dtype=dtype,
            chunks=chunks,
            fillvalue=fill,
            fletcher32=True,
        )
        set_units(value.attrs, unit, trajectory=trajectory)
        value.attrs["description"] = text_attr(description)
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
                raise OutputError(
                    f"{self.path}: sample keys differ from the first sample ({'; '.join(parts)})"
                )
            for name, a in arrays.items():
                if a.shape != self._obs[name].shape[1:]:
                    raise OutputError(
                        f"{self.path}: observable {name!r} has shape {a.shape}, "
                        f"expected {self._obs[name].shape[1:]}"
                    )
        k = self._n_samples
        stored = {name: np.asarray(a, self._obs[name].dtype) for name, a in arrays.items()}
        try:
            # Values before step/time: a reader trusts only frames that have a step.
            for name, a in stored.items():
                ds = self._obs[name]
                ds.resize(k + 1, axis=0)
                ds[k] = a
            self._crc.resize((k + 1,))
            self._crc[k] = sample_crc(int(step), float(time), stored)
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
            value = self._element(
                group,
                name,
                a.shape,
                dtype,
                fill,
                unit,
                description,
                step=self._obs_step,
                time=self._obs_time,
            )
            if self._obs_step is None:
                # The first observable owns step/time; the rest hard-link them.
                self._obs_step = value.parent["step"]
                self._obs_time = value.parent["time"]
            self._obs[name] = value
        self._crc = f["fibernet"].create_dataset(
            SAMPLE_CRC,
            shape=(0,),
            maxshape=(None,),
            dtype=np.uint32,
            chunks=(FRAME_CHUNK,),
            fletcher32=True,
        )
        self._crc.attrs["description"] = text_attr(
            "CRC-32 of each sample: step, time and every observable's value, in name order"
        )

    def write_snapshot(
        self,
        step,
        time,
        *,
        d_over_d0,
        stage,
        label,
        edges,
        node_id,
        position,
        node_fibers,
        strand_nodes,
        strand_n,
        strand_fiber,
        strand_image,
        end_n,
        fiber_Z,
        flush: bool = True,
    ) -> None:
        """Store the full network state and append a frame to the node trajectory.

        Shapes: ``edges`` (3,) in r0; ``node_id`` (N,); ``position`` (N, 3) in
        r0; ``node_fibers`` (N, 2); ``strand_nodes`` (M, 2) node ids;
        ``strand_n`` (M,) in n0; ``strand_fiber`` (M,); ``strand_image``
        (M, 3) with strand vector = position[b] - position[a] + image*edges;
        ``end_n`` (F, 2) in n0; ``fiber_Z`` (F,).  ``time`` in zeta n0/k_e,
        ``stage`` as for the ``stage`` observable, ``label`` free text.
        """
        f = self._check_open()
        given = dict(
            edges=edges,
            node_id=node_id,
            position=position,
            node_fibers=node_fibers,
            strand_nodes=strand_nodes,
            strand_n=strand_n,
            strand_fiber=strand_fiber,
            strand_image=strand_image,
            end_n=end_n,
            fiber_Z=fiber_Z,
        )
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
            g.attrs["label"] = text_attr(str(label))
            made = []  # held until the end: a dataset freed after a failed write fails again
            for name, a in arrays.items():
                # contiguous: its address sits in the checksummed object header, and
                # the CRC attribute checks the data (no chunk index to go astray)
                ds = g.create_dataset(name, data=a)
                made.append(ds)
                ds.attrs["crc32"] = np.uint32(zlib.crc32(np.ascontiguousarray(a).tobytes()))
                unit, description = SNAPSHOT_ARRAYS[name][3:]
                if unit:
                    set_units(ds.attrs, unit)
                ds.attrs["description"] = text_attr(description)
            snaps.move(tmp, final)
            self._append_frame(
                int(step), float(time), arrays["edges"], arrays["node_id"], arrays["position"]
            )
            if flush:
                f.flush()
        except (OSError, RuntimeError) as exc:
            raise self._broke(
                f"cannot write snapshot {final} ({one_line(exc)})", locals()
            ) from None
        self._n_snapshots = k + 1

    def stored_snapshot(self, k: int) -> dict:
        """Snapshot ``k`` as :meth:`write_snapshot` took it (the same keys), its arrays
        as :class:`StoredArray` s of this file: read, and checked against their CRC,
        when numpy converts them. What a checkpoint carries of the snapshots, without
        a copy of each held in memory for the whole run (~108 B per strand each)."""
        f = self._check_open()
        if self._broken:
            raise WriteError(f"{self.path}: cannot read back snapshot {k} after a failed write")
        g = f["fibernet/snapshots"][f"{k:03d}"]
        snap = {name: to_python(g.attrs[name]) for name in ("step", "time", "d_over_d0", "stage")}
        snap["label"] = to_python(g.attrs["label"])
        snap.update({name: StoredArray(g[name], self.path) for name in SNAPSHOT_ARRAYS})
        return snap

    def _check_snapshot_arrays(self, given: dict) -> dict:
        sizes: dict[str, tuple[int, str]] = {}
        out = {}
        for name, (dtype, tail, sym, _unit, _desc) in SNAPSHOT_ARRAYS.items():
            a = np.asarray(given[name])
            if np.dtype(dtype).kind == "i" and a.size and a.dtype.kind not in "biu":
                raise OutputError(
                    f"{self.path}: snapshot array {name!r} must be integer, got {a.dtype}"
                )
            if a.size == 0 and sym is not None:
                a = a.reshape((0,) + tail)
            want_ndim = len(tail) + (0 if sym is None else 1)
            if a.ndim != want_ndim or a.shape[a.ndim - len(tail) :] != tail:
                lead = "" if sym is None else f"{sym}, "
                raise OutputError(
                    f"{self.path}: snapshot array {name!r} has shape {a.shape}, "
                    f"expected ({lead}{', '.join(map(str, tail))})"
                )
            if sym is not None:
                n = a.shape[0]
                if sym in sizes and sizes[sym][0] != n:
                    other_n, other = sizes[sym]
                    raise OutputError(
                        f"{self.path}: snapshot arrays {other!r} and {name!r} disagree "
                        f"on {sym} ({other_n} vs {n})"
                    )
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
        if name in RESERVED_ATTRS:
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
                attrs[name] = text_attr(json.dumps(value, sort_keys=True, default=json_default))
                if name not in self._json_attrs:
                    self._json_attrs.append(name)
            else:
                attrs[name] = text_attr(value) if isinstance(value, str) else value
                if name in self._json_attrs:
                    self._json_attrs.remove(name)
            if self._json_attrs:
                attrs[JSON_ATTRS] = text_attr(json.dumps(self._json_attrs))
            elif JSON_ATTRS in attrs:
                del attrs[JSON_ATTRS]
            if flush:
                f.flush()
        except (OSError, RuntimeError) as exc:
            raise self._broke(
                f"cannot store attribute {name!r} ({one_line(exc)})", locals()
            ) from None
        except (TypeError, ValueError) as exc:
            raise OutputError(
                f"{self.path}: cannot store attribute {name!r} ({one_line(exc)})"
            ) from None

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


def _remove(path: str | None) -> None:
    """Remove ``path`` (a file this writer created) if it is there."""
    if path is not None:
        try:
            os.remove(path)
        except OSError:
            pass


def new_file_mode() -> int:
    """The mode a file the user makes gets (0o666 under the umask): what every file
    fibernet writes under a private name (mkstemp's 0600, or a library's own) is given
    before it is renamed onto its name."""
    return 0o666 & ~_umask()


def _umask() -> int:
    """The process's umask: from /proc on Linux (reading it there changes nothing for
    other threads), else by setting it and putting it back."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
