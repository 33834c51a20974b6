"""Checkpoints: the whole state of a run in a sidecar file, replaced atomically.

The checkpoint of ``OUT.h5`` is ``OUT.h5.ckpt``, an uncompressed NumPy ``.npz``
(a zip archive, so every member carries a CRC-32 and a truncated file lacks its
central directory) holding

* ``meta.json``: a JSON document (format marker, the resolved config, where the
  stage loop stands, provenance), stored as bytes;
* ``sim/...``: the simulation state of :meth:`fibernet.engine.Simulation.state`;
* ``out/...``: every sample and snapshot written so far, so that the output file
  can be rebuilt exactly as far as the checkpoint goes, whatever happened to it.

It is written to ``OUT.h5.ckpt.tmp``, flushed to disk, renamed over the old one
and the directory entry synced: a crash at any moment leaves either the previous
checkpoint or the new one, never a mixture. ``docs/reliability.md`` has the rest.
"""
from __future__ import annotations

import datetime
import hashlib
import json
import math
import os
import pathlib
import tomllib

import numpy as np

from .config import Config, ConfigError, config_from_dict
from .output import OutputError

FORMAT = "fibernet-checkpoint"
FORMAT_VERSION = 1
SUFFIX = ".ckpt"
_META = "meta.json"

# Settings that change how a run is carried out but not one bit of what it computes
# (results do not depend on the thread count; check_every only reads the state), so
# a run may be resumed with other values of them.
RESUME_NEUTRAL_KEYS = ("numerics.threads", "numerics.check_every",
                       "output.checkpoint_every", "output.progress_every")


class CheckpointError(OutputError):
    """A checkpoint cannot be written or read; the message is one line naming the file."""


class ResumeError(CheckpointError):
    """The run cannot be resumed (no usable checkpoint, or another config)."""


class ForeignCheckpoint(ResumeError):
    """The checkpoint beside an output belongs to another output or run."""


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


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
    for p in sorted(here.glob("kernels/*.py")) + [here / n for n in
                                                  ("engine.py", "network.py", "observables.py")]:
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
    tmp = path + ".tmp"
    doc = dict(meta, format=FORMAT, format_version=FORMAT_VERSION)
    try:
        text = json.dumps(doc, sort_keys=True, allow_nan=True)
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: cannot encode checkpoint ({_one_line(e)})") from None
    members = {_META: np.frombuffer(text.encode("utf-8"), np.uint8)}
    members.update(arrays)
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **members)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _sync_directory(os.path.dirname(os.path.abspath(path)))
    except OSError as e:
        try:
            os.remove(tmp)
        except OSError:
            pass
        why = e.strerror or _one_line(e)
        raise CheckpointError(f"{path}: cannot write checkpoint ({why})") from None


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
        return config_from_dict(tomllib.loads(self.config_toml), self.path)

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
            snap.update({k[len(prefix):]: v for k, v in self.arrays.items() if k.startswith(prefix)})
            out.append(snap)
        return out


def load(path) -> Checkpoint:
    """Read a checkpoint; :class:`CheckpointError` (one line) for anything unusable."""
    path = os.fspath(path)
    if not os.path.lexists(path):
        raise CheckpointError(f"{path}: no such checkpoint")
    if os.path.isdir(path):
        raise CheckpointError(f"{path}: is a directory")
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files") or _META not in z.files:
                raise CheckpointError(f"{path}: not a fibernet checkpoint")
            meta = json.loads(bytes(z[_META]).decode("utf-8"))
            if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                raise CheckpointError(f"{path}: not a fibernet checkpoint")
            version = meta.get("format_version")
            if not isinstance(version, int) or version > FORMAT_VERSION:
                raise CheckpointError(f"{path}: checkpoint format_version {version!r} is newer "
                                      f"than this fibernet reads ({FORMAT_VERSION})")
            # reading every member in full is what makes the zip check each CRC
            arrays = {k: z[k] for k in z.files if k != _META}
        for key in ("config_toml", "sim", "out", "where", "run_id", "data_file"):
            if key not in meta:
                raise CheckpointError(f"{path}: damaged checkpoint (no {key})")
    except CheckpointError:
        raise
    except Exception as e:
        raise CheckpointError(f"{path}: damaged or truncated checkpoint ({_one_line(e)})") from None
    return Checkpoint(path, meta, arrays)


def peek(path) -> Checkpoint | None:
    """:func:`load` if the file exists, else None (errors still raise)."""
    return load(path) if os.path.lexists(os.fspath(path)) else None


# --------------------------------------------------------------------------
# configs
# --------------------------------------------------------------------------


def _flat(cfg: Config) -> dict:
    return cfg.flat()


def _show(v) -> str:
    if isinstance(v, float) and math.isfinite(v):
        return repr(v)
    return json.dumps(v) if isinstance(v, (list, str)) else str(v)


def config_changes(stored: Config, given: Config, neutral=RESUME_NEUTRAL_KEYS) -> list[str]:
    """``key: stored -> given`` for every key that differs and changes results."""
    a, b = _flat(stored), _flat(given)
    return [f"{k}: {_show(a[k])} -> {_show(b.get(k))}" for k in a
            if k not in neutral and a[k] != b.get(k)]


def stored_config(text: str, source: str) -> Config:
    try:
        return config_from_dict(tomllib.loads(text), source)
    except (ConfigError, ValueError) as e:
        raise ResumeError(f"{source}: unreadable stored config ({_one_line(e)})") from None
