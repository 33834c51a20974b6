"""Checkpoints: the whole state of a run in a sidecar file, replaced atomically.

The checkpoint of ``OUT.h5`` is ``OUT.h5.ckpt``, an uncompressed NumPy ``.npz``
(a zip archive, so every member carries a CRC-32 and a truncated file lacks its
central directory) holding

* ``meta.json``: a JSON document (format marker, the resolved config, where the
  stage loop stands, provenance), stored as bytes;
* ``sim/...``: the simulation state (:func:`sim_state`; its scalars are
  ``meta["sim"]``);
* ``out/...``: every sample and snapshot written so far, so that the output file
  can be rebuilt exactly as far as the checkpoint goes, whatever happened to it
  (:func:`pack`).

This module owns that layout: what is saved and under which name, both ways
(:func:`pack` and :func:`sim_state` write it, :class:`Checkpoint` and
:func:`restore` read it back).

It is written under a private name of its own (``.OUT.h5.ckpt.XXXXXXXX.tmp``, made
exclusively: no file or link already there is followed), flushed to disk, renamed
over the old one and the directory entry synced: a crash at any moment leaves either
the previous checkpoint or the new one, never a mixture. ``docs/reliability.md`` has the rest.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import math
import os
import pathlib
import tempfile
import time
import zipfile

import numpy as np

from .config import Config, ConfigError
from .errors import one_line
from .output.layout import private_files
from .output.writer import new_file_mode

FORMAT = "fibernet-checkpoint"
FORMAT_VERSION = 1
SUFFIX = ".ckpt"
_META = "meta.json"
_ZIP_MAGIC = b"PK\x03\x04"  # a zip's first local header: where every .npz starts

# The workspace arrays saved (``sim/ws/<name>``): the kernels' scratch that a kernel
# may carry from one step to the next (the yield flags ``moved`` that the next sample
# reads, the slide counts), so that a resumed run starts from the same bits. A new
# workspace array is added here, or stated below as not saved; a test compares this
# list with the workspace. Left out: the per-thread rows ``thread_rows`` (mu, dmu,
# sliding scratch; rewritten before every use, and their number is the thread count,
# which a resume may change), the press's slot images ``nimg`` (made afresh by each
# step loop that presses) and the parts of its virial ``w_node`` (written and summed
# within one step), the contact search's probes and hits (:data:`SEARCH_FIELDS`), and
# the arrays made on demand for diagnostics.
WORKSPACE_FIELDS = (
    "fib_col",
    "fnode",
    "e_fib",
    "vir_fib",
    "slide_count",
    "moved",
    "changed",
)
# written before they are read in every topology pass (collect_probes, bin_probes,
# strand_hits): not state. Checkpoints before 2026-12-17 hold them; a resume ignores
# them. They are the largest part of the workspace (~90 B per strand at 64^3), which
# a run also holds once more as its last safe point's copy (runner.Checkpointer).
SEARCH_FIELDS = ("q_f", "q_P", "q_w", "q_order", "q_of", "hit_n", "hit_i", "hit_x")
WORKSPACE_NOT_SAVED = ("thread_rows", "nimg", "w_node") + SEARCH_FIELDS
# the samples a simulation keeps between safe points (``sim/<key>/<observable>``)
SAMPLE_FIELDS = ("prev", "relaxed", "final")


class CheckpointError(Exception):
    """A checkpoint cannot be written or read; the message is one line naming the file.

    Not an :class:`~fibernet.output.OutputError`: a checkpoint is its own file, and
    callers that report both say which one failed."""


class ResumeError(CheckpointError):
    """The run cannot be resumed (no usable checkpoint, or another config)."""


class NotACheckpoint(CheckpointError):
    """The file at a checkpoint's name is not a fibernet checkpoint (nor a damaged one):
    the user's, never to be replaced."""


class ForeignCheckpoint(ResumeError):
    """The checkpoint beside an output belongs to another output or run."""


def path_for(out_path) -> str:
    """The checkpoint file of output file ``out_path``."""
    return os.fspath(out_path) + SUFFIX


def now_text() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def code_digest() -> str:
    """Hash of the sources that decide the dynamics: a resumed run is bitwise equal
    to an uninterrupted one only if they have not changed in between."""
    here = pathlib.Path(__file__).parent
    h = hashlib.sha1()
    for p in sorted(here.glob("kernels/*.py")) + [
        here / n for n in ("engine.py", "plan.py", "network.py", "observables.py", "checkpoint.py")
    ]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


# --------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------


def save(path, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write a checkpoint atomically; on any failure the previous file is untouched.

    Raises :class:`CheckpointError` (one line) when the file cannot be written, for
    instance on a full disk.
    """
    path = os.fspath(path)
    tmp = None
    doc = dict(meta, format=FORMAT, format_version=FORMAT_VERSION)
    try:
        text = json.dumps(doc, sort_keys=True, allow_nan=True)
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: cannot encode checkpoint ({one_line(e)})") from None
    members = {_META: np.frombuffer(text.encode("utf-8"), np.uint8)}
    members.update(arrays)
    try:
        # a fixed name (OUT.ckpt.tmp) opened for writing followed whatever link or hard
        # link was there and wrote into its target; mkstemp makes a new file or fails
        fd, tmp = tempfile.mkstemp(
            dir=os.path.dirname(os.path.abspath(path)), prefix=_tmp_prefix(path), suffix=TMP_SUFFIX
        )
        with os.fdopen(fd, "wb") as fh:
            os.chmod(tmp, new_file_mode())  # a checkpoint is as readable as its output
            np.savez(fh, **members)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _sync_directory(os.path.dirname(os.path.abspath(path)))
    except BaseException as e:
        # a failed write, a snapshot that no longer reads back (OutputError), a stop:
        # the half-written file goes, the previous checkpoint stays
        if tmp is not None:
            try:
                os.remove(tmp)
            except OSError:
                pass
        if not isinstance(e, OSError):
            raise
        why = e.strerror or one_line(e)
        raise CheckpointError(f"{path}: cannot write checkpoint ({why})") from None
    for left in tmp_files(path):  # of saves killed while writing (SIGKILL, power loss)
        try:
            os.remove(left)
        except OSError:
            pass


TMP_SUFFIX = ".tmp"


def _tmp_prefix(path) -> str:
    return "." + os.path.basename(os.fspath(path)) + "."


def tmp_files(path) -> list[str]:
    """The files a save of the checkpoint ``path`` writes before its rename and a kill
    left behind: ``.NAME.XXXXXXXX.tmp`` beside it (:func:`output.layout.private_files`)."""
    return private_files(path, _tmp_prefix(path), TMP_SUFFIX)


def tmp_name_example(path) -> str:
    """The longest name :func:`save` writes under, for the checks of name length."""
    return os.path.join(os.path.dirname(os.fspath(path)), _tmp_prefix(path) + "X" * 8 + TMP_SUFFIX)


def _sync_directory(directory: str) -> None:
    # the rename is durable only once the directory entry is on disk too
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class Checkpoint:
    """A checkpoint read back: ``meta`` (dict), ``arrays`` ({name: array}), ``path``."""

    def __init__(self, path: str, meta: dict, arrays: dict[str, np.ndarray]):
        self.path = path
        self.meta = meta
        self.arrays = arrays

    # -- views --------------------------------------------------------------
    def sim_arrays(self) -> dict[str, np.ndarray]:
        return {k[4:]: v for k, v in self.arrays.items() if k.startswith("sim/")}

    @property
    def config_toml(self) -> str:
        return self.meta["config_toml"]

    def config(self) -> Config:
        return Config.from_toml(self.config_toml, self.path)

    @property
    def where(self) -> str:
        """``step N, t = ..., d/d0 = ...`` of the saved state."""
        return self.meta["where"]

    def samples(self) -> list[tuple[int, float, dict]]:
        """[(step, time, sample)] written before the checkpoint, in order."""
        out = self.meta["out"]
        n = int(out["samples"])
        keys = out["sample_keys"]
        step, time = self.arrays["out/step"], self.arrays["out/time"]
        cols = {k: self.arrays[f"out/sample/{k}"] for k in keys}
        return [(int(step[i]), float(time[i]), {k: cols[k][i] for k in keys}) for i in range(n)]

    def snapshots(self) -> list[dict]:
        """Keyword arguments of ``Writer.write_snapshot`` of each snapshot written before it."""
        out = []
        for i, attrs in enumerate(self.meta["out"]["snapshots"]):
            snap = dict(attrs)
            prefix = f"out/snap/{i}/"
            snap.update(
                {k[len(prefix) :]: v for k, v in self.arrays.items() if k.startswith(prefix)}
            )
            out.append(snap)
        return out


def load(path) -> Checkpoint:
    """Read a checkpoint; :class:`CheckpointError` (one line) for anything unusable."""
    path = os.fspath(path)
    if not os.path.lexists(path):
        raise CheckpointError(f"{path}: no such checkpoint")
    if os.path.isdir(path):
        raise CheckpointError(f"{path}: is a directory")
    if is_foreign(path):
        # not a checkpoint, nor what a crash leaves of one (numpy would offer to
        # unpickle a file that is not a zip): is_foreign is the one test of that
        raise NotACheckpoint(f"{path}: not a fibernet checkpoint")
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError as e:
        raise CheckpointError(f"{path}: cannot read ({e.strerror or one_line(e)})") from None
    if head != _ZIP_MAGIC:  # empty or zero-filled by a crash (numpy would talk of pickles)
        raise CheckpointError(f"{path}: damaged or truncated checkpoint (no zip archive)")
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files") or _META not in z.files:
                raise NotACheckpoint(f"{path}: not a fibernet checkpoint")
            meta = json.loads(bytes(z[_META]).decode("utf-8"))
            if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                raise NotACheckpoint(f"{path}: not a fibernet checkpoint")
            version = meta.get("format_version")
            if not isinstance(version, int) or version > FORMAT_VERSION:
                raise CheckpointError(
                    f"{path}: checkpoint format_version {version!r} is newer "
                    f"than this fibernet reads ({FORMAT_VERSION})"
                )
            # reading every member in full is what makes the zip check each CRC
            arrays = {k: z[k] for k in z.files if k != _META}
        for key in ("config_toml", "sim", "out", "where", "run_id", "data_file"):
            if key not in meta:
                raise CheckpointError(f"{path}: damaged checkpoint (no {key})")
    except CheckpointError:
        raise
    except Exception as e:
        raise CheckpointError(f"{path}: damaged or truncated checkpoint ({one_line(e)})") from None
    return Checkpoint(path, meta, arrays)


def is_foreign(path) -> bool:
    """Whether the file at ``path`` is not a fibernet checkpoint, and must not be
    replaced: it does not begin as a zip does (every checkpoint is one), or it is a
    whole zip without a checkpoint's ``meta.json`` (an ``.npz`` of the user's). What
    a crash or a full disk leaves of one (empty, zero-filled, cut short) is ours. By
    the zip's directory alone: nothing is read in full."""
    from .output.reader import file_head, looks_damaged

    path = os.fspath(path)
    if not os.path.lexists(path):
        return False
    head = file_head(path, 4)
    if head is None:
        return True  # a FIFO, a device, a file it may not read: cannot tell, kept
    if looks_damaged(path, _ZIP_MAGIC):
        return False
    if head != _ZIP_MAGIC:
        return True
    try:
        with zipfile.ZipFile(path) as z:
            return f"{_META}.npy" not in z.namelist()  # np.savez's name of the member
    except Exception:  # cut short or damaged (BadZipFile, NotImplementedError, ...): ours
        return False


def peek(path) -> Checkpoint | None:
    """:func:`load` if the file exists, else None (errors still raise)."""
    return load(path) if os.path.lexists(os.fspath(path)) else None


# --------------------------------------------------------------------------
# configs
# --------------------------------------------------------------------------


def _show(v) -> str:
    if isinstance(v, float) and math.isfinite(v):
        return repr(v)
    return json.dumps(v) if isinstance(v, (list, str)) else str(v)


def config_changes(stored: Config, given: Config) -> list[str]:
    """``key: stored -> given`` for every key that differs and changes results
    (:meth:`Config.changes`)."""
    return [f"{k}: {_show(a)} -> {_show(b)}" for k, (a, b) in stored.changes(given).items()]


def stored_config(text: str, source: str) -> Config:
    try:
        return Config.from_toml(text, source)
    except (ConfigError, ValueError) as e:
        raise ResumeError(f"{source}: unreadable stored config ({one_line(e)})") from None


# --------------------------------------------------------------------------
# the layout: what a checkpoint holds, under which names
# --------------------------------------------------------------------------
# The dynamics are deterministic once the network is built (the seed is used only
# there), so the arrays below plus the stage position determine every later sample.


def sim_state(sim) -> tuple[dict, dict[str, np.ndarray]]:
    """The full state of ``sim`` (an :class:`fibernet.engine.Simulation`) as
    (JSON-able meta, {name: array}); arrays are copies.

    Names: ``net/<field>`` for every array field of the network (its other fields in
    ``meta["net"]``), ``ws/<name>`` for :data:`WORKSPACE_FIELDS`, ``counters``,
    ``clock/edges0``, ``press`` (the press's work, rate, strain and controller sums,
    kernels/state.py) and ``<key>/<observable>`` for the kept samples of
    :data:`SAMPLE_FIELDS`; ``meta["press_end"]`` the force press's end line.
    """
    arrays: dict[str, np.ndarray] = {}
    meta: dict = {"net": {}, "samples": {}}
    for f in dataclasses.fields(sim.net):
        v = getattr(sim.net, f.name)
        if isinstance(v, np.ndarray):
            arrays[f"net/{f.name}"] = v.copy()
        else:
            meta["net"][f.name] = v
    for name in WORKSPACE_FIELDS:
        arrays[f"ws/{name}"] = getattr(sim.ws, name).copy()
    arrays["counters"] = sim.counters.copy()
    arrays["clock/edges0"] = sim.clock.edges0.copy()
    arrays["press"] = sim.press.copy()
    for key in SAMPLE_FIELDS:
        s = getattr(sim, key)
        if s is not None:
            meta["samples"][key] = list(s)
            for name, v in s.items():
                arrays[f"{key}/{name}"] = np.array(v)
    c = sim.clock
    meta.update(
        clock={
            "step": int(c.step),
            "time": float(c.time),
            "stage": c.stage,
            "stage_time": float(c.stage_time),
        },
        pos=dataclasses.asdict(sim.pos),
        ws_shape=list(sim.ws.shape),
        relax_time=float(sim.relax_time),
        relax_settled=bool(sim.relax_settled),
        press_end=sim.press_end,
        build_info=dataclasses.asdict(sim.build_info),
        wall_elapsed=time.perf_counter() - sim.wall0,
    )
    return meta, arrays


def restore(cls, config, meta: dict, arrays):
    """The simulation (of class ``cls``) that :func:`sim_state` described, ready to run.

    ``config`` must be the one the state was taken with, apart from settings that do
    not change results. Raises ``ValueError`` (one line) when the state does not fit
    this version's arrays.
    """
    from .build import BuildInfo
    from .engine import PHASES, Clock, Position
    from .network import Network

    def get(name):
        if name not in arrays:
            raise ValueError(f"state has no array {name!r}")
        return np.asarray(arrays[name])

    kw = {}
    for f in dataclasses.fields(Network):
        kw[f.name] = meta["net"][f.name] if f.name in meta["net"] else get(f"net/{f.name}").copy()
    net = Network(**kw)
    sim = cls(config, net=net)
    saved = {k.partition("/")[2] for k in arrays if k.startswith("ws/")}
    # an older checkpoint's search arrays are ignored (SEARCH_FIELDS)
    odd = (saved - set(SEARCH_FIELDS)) ^ set(WORKSPACE_FIELDS)
    if odd:
        raise ValueError(f"workspace arrays differ from this version's ({', '.join(sorted(odd))})")
    for name in WORKSPACE_FIELDS:
        a, v = getattr(sim.ws, name), get(f"ws/{name}")
        if v.dtype != a.dtype or v.ndim != a.ndim:
            raise ValueError(
                f"workspace array {name!r} is {v.dtype} {v.shape}, "
                f"expected {a.dtype} with {a.ndim} dimensions"
            )
        setattr(sim.ws, name, v.copy())
    sim.ws.shape = tuple(meta["ws_shape"])
    sim.counters[:] = get("counters")
    c = meta["clock"]
    sim.clock = Clock(
        step=int(c["step"]),
        time=float(c["time"]),
        stage=c["stage"],
        stage_time=float(c["stage_time"]),
        edges0=get("clock/edges0").copy(),
    )
    sim.pos = Position(**meta["pos"])
    if sim.pos.phase not in PHASES:
        raise ValueError(f"unknown phase {sim.pos.phase!r}")
    if "press" in arrays:
        press = get("press")
        if press.shape != sim.press.shape:
            raise ValueError(f"press state has shape {press.shape}, expected {sim.press.shape}")
        sim.press[:] = press
    elif sim.pos.phase != "relax":
        # a checkpoint from before press_work: its press work cannot be rebuilt
        raise ValueError("state has no array 'press' (written before the press state existed)")
    sim.press_end = meta.get("press_end")
    for key, names in meta["samples"].items():
        setattr(sim, key, {n: _plain(get(f"{key}/{n}")) for n in names})
    sim.relax_time = float(meta["relax_time"])
    sim.relax_settled = bool(meta["relax_settled"])
    sim.build_info = BuildInfo(**meta["build_info"])
    sim.wall0 = time.perf_counter() - float(meta["wall_elapsed"])
    return sim


def _plain(a: np.ndarray):
    """A stored sample value back as the engine made it: 0-d arrays as Python scalars."""
    return a.item() if a.ndim == 0 else a.copy()


def pack(
    base: dict, state: tuple[dict, dict], samples: list, snapshots: list, **about
) -> tuple[dict, dict[str, np.ndarray]]:
    """(meta, arrays) of a checkpoint, for :func:`save`.

    ``base``: the run's provenance (run id, config, versions, files); ``state``: the
    simulation's :func:`sim_state`; ``samples``: ``[(step, time, sample)]`` and
    ``snapshots``: ``Writer.write_snapshot`` keyword dicts, everything written to the
    output so far; ``about``: where and why (``reason``, ``created``, ``where``,
    ``stage``). Samples go to ``out/step``, ``out/time`` and ``out/sample/<name>``
    (one row each), snapshot arrays to ``out/snap/<k>/<name>`` and their other values
    to ``meta["out"]["snapshots"]``: what :meth:`Checkpoint.samples` and
    :meth:`Checkpoint.snapshots` read back.
    """
    sim_meta, sim_arrays = state
    arrays = {f"sim/{k}": v for k, v in sim_arrays.items()}
    keys = list(samples[0][2]) if samples else []
    arrays["out/step"] = np.array([s[0] for s in samples], np.int64)
    arrays["out/time"] = np.array([s[1] for s in samples], np.float64)
    for k in keys:
        arrays[f"out/sample/{k}"] = np.stack([np.asarray(s[2][k]) for s in samples])
    snap_attrs = []
    for i, snap in enumerate(snapshots):
        attrs = {}
        for k, v in snap.items():
            # arrays, or what numpy converts to one when it writes it (StoredArray)
            if isinstance(v, np.ndarray) or (
                hasattr(v, "__array__") and not isinstance(v, np.generic)
            ):
                arrays[f"out/snap/{i}/{k}"] = v
            else:
                attrs[k] = v.item() if isinstance(v, np.generic) else v
        snap_attrs.append(attrs)
    meta = dict(
        base,
        **about,
        sim=sim_meta,
        out={"samples": len(samples), "sample_keys": keys, "snapshots": snap_attrs},
    )
    return meta, arrays
