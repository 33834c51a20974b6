"""One run from a resolved config to one HDF5 file: the path every command shares.

``run`` builds the network (or restores it from a checkpoint), steps the stages
through :class:`engine.Simulation`, writes samples and snapshots with
:class:`output.Writer` as they come and checkpoints (:mod:`fibernet.checkpoint`)
at the safe points the engine offers. Sweeps call the same function for each point.
What is promised when a run is stopped or fails: ``docs/reliability.md``.
"""
from __future__ import annotations

import os
import platform
import signal
import sys
import time
import uuid

import numpy as np

from . import __version__
from . import checkpoint as ckpt
from .engine import Simulation, SimulationError
from .output import OutputError, Writer, read


def versions() -> dict:
    import h5py
    import numba
    return {"fibernet": __version__, "numpy": np.__version__, "numba": numba.__version__,
            "h5py": h5py.__version__, "python": platform.python_version()}


def set_threads(n: int) -> None:
    """Numba worker threads for this process (0 = all cores numba sees)."""
    import numba
    if n > 0:
        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))


class StopFlag:
    """Asks a run to stop at its next safe point; set from a signal handler (the CLI's)."""

    def __init__(self):
        self.signum = 0

    def request(self, signum: int) -> None:
        if not self.signum:
            self.signum = int(signum)

    def __bool__(self) -> bool:
        return self.signum != 0


class Interrupted(Exception):
    """The run stopped on request; ``checkpoint`` is the file it can resume from (or None)."""

    def __init__(self, signum: int, path: str | None, checkpoint: str | None, where: str):
        self.signum = signum
        self.path = path
        self.checkpoint = checkpoint
        self.where = where
        super().__init__(f"{_signal_name(signum)} at {where}"
                         + (f"; checkpoint in {checkpoint}" if checkpoint else ""))


class WriterSink:
    """Forwards samples and snapshots to the writer, progress to the reporter, safe
    points to the checkpoint keeper; keeps what was written while there is a keeper
    (a checkpoint carries it, so the file can be rebuilt to match)."""

    def __init__(self, writer: Writer | None, reporter=None, keeper=None, stop=None):
        self.writer = writer
        self.reporter = reporter
        self.keeper = keeper
        self.stop = stop
        self.samples: list[tuple[int, float, dict]] = []
        self.snaps: list[dict] = []
        self.n_samples = 0
        self.n_snapshots = 0

    def on_sample(self, sim, s):
        if self.writer is not None:
            self.writer.append_sample(sim.clock.step, sim.clock.time, s)
        if self.keeper is not None:
            self.samples.append((sim.clock.step, sim.clock.time, s))
        self.n_samples += 1
        if self.reporter:
            self.reporter.sample(sim, s)

    def on_snapshot(self, sim, label, snap):
        if self.writer is not None:
            self.writer.write_snapshot(**snap)
        if self.keeper is not None:
            self.snaps.append(snap)
        self.n_snapshots += 1

    def on_progress(self, sim, fraction):
        if self.reporter:
            self.reporter.progress(sim, fraction)

    def at_safe_point(self, sim, stage_end):
        if self.keeper is not None:
            self.keeper.safe_point(sim, self, stage_end)
        elif self.stop:
            raise Interrupted(self.stop.signum, None, None, sim._where())


class _Keeper:
    """When to checkpoint: at the first safe point of each process, at every stage end,
    every ``output.checkpoint_every`` wall seconds and on a stop request. Keeps a copy of
    the state at the latest safe point, so that a fault is preceded by a checkpoint of
    the last good state. Wall time only decides *when* a copy is written, never what
    the engine does."""

    def __init__(self, path: str, out: str, base: dict, every: float, stop, writer: Writer):
        self.path = path
        self.out = out
        self.base = base
        self.every = float(every)
        self.stop = stop if stop is not None else StopFlag()
        self.writer = writer
        self.good = None
        self.last: float | None = None
        self.written_at = ""        # `where` of the checkpoint on disk, "" before the first

    def safe_point(self, sim, sink, stage_end: bool) -> None:
        self.good = (sim.state(), sim._where(), sim.clock.stage, sink.n_samples, sink.n_snapshots)
        now = time.monotonic()
        reason = None
        if self.stop:
            reason = f"stop ({_signal_name(self.stop.signum)})"
        elif self.last is None:
            reason = "start" if not self.base["resumes"] else "resume"
        elif stage_end:
            reason = f"end of {sim.clock.stage}"
        elif self.every > 0 and now - self.last >= self.every:
            reason = "periodic"
        if reason is not None:
            self.write(reason, sink)
        if self.stop:
            raise Interrupted(self.stop.signum, self.out, self.path, self.good[1])

    def write(self, reason: str, sink) -> None:
        (sim_meta, sim_arrays), where, stage, n_samples, n_snaps = self.good
        arrays = {f"sim/{k}": v for k, v in sim_arrays.items()}
        samples = sink.samples[:n_samples]
        keys = list(samples[0][2]) if samples else []
        arrays["out/step"] = np.array([s[0] for s in samples], np.int64)
        arrays["out/time"] = np.array([s[1] for s in samples], np.float64)
        for k in keys:
            arrays[f"out/sample/{k}"] = np.stack([np.asarray(s[2][k]) for s in samples])
        snap_attrs = []
        for i, snap in enumerate(sink.snaps[:n_snaps]):
            attrs = {}
            for k, v in snap.items():
                if isinstance(v, np.ndarray):
                    arrays[f"out/snap/{i}/{k}"] = v
                else:
                    attrs[k] = v.item() if isinstance(v, np.generic) else v
            snap_attrs.append(attrs)
        meta = dict(self.base, reason=reason, created=ckpt.now_text(), where=where, stage=stage,
                    sim=sim_meta, out={"samples": n_samples, "sample_keys": keys,
                                       "snapshots": snap_attrs})
        ckpt.save(self.path, meta, arrays)
        self.last = time.monotonic()
        self.written_at = where
        try:
            # no flush of its own: the file reaches disk with the next sample, so a
            # checkpoint adds no moment at which a kill could catch the file mid-write
            self.writer.set_attr("last_checkpoint", {"where": where, "stage": stage, "reason": reason,
                                                     "created": meta["created"], "samples": n_samples,
                                                     "file": os.path.basename(self.path)},
                                 flush=False)
        except OutputError:
            pass  # a note for `inspect` only; the checkpoint itself is safe

    def fault(self, sink) -> str:
        """Checkpoint the last good state before a fault; says where it is."""
        if self.good is None:
            return f"no state to checkpoint (the last checkpoint, if any, is {self.path})"
        try:
            self.write("before fault", sink)
        except OutputError as e:
            return f"the last good state could not be checkpointed ({e})"
        return f"state at {self.good[1]} checkpointed in {self.path}"

    def kept(self) -> str:
        if not self.written_at:
            return "no checkpoint was written"
        return f"checkpoint at {self.written_at} kept in {self.path}"


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


# --------------------------------------------------------------------------
# what --resume finds
# --------------------------------------------------------------------------


def resume_state(out_path, config=None):
    """What resuming ``out_path`` would do: ``(state, found)`` with state

    * ``"checkpoint"``: continue from ``found``, a :class:`checkpoint.Checkpoint`;
    * ``"complete"``: the file is finished, nothing to do (``found``: its data);
    * ``"restart"``: an unfinished file with no checkpoint (killed while building the
      network): start it again (``found``: its data);
    * ``"missing"``: neither file nor checkpoint.

    With ``config``, one that differs from the stored config in anything that changes
    results raises :class:`checkpoint.ResumeError`, as does a damaged checkpoint or file.
    """
    out = os.fspath(out_path)
    cpath = ckpt.path_for(out)
    try:
        found = ckpt.peek(cpath)
    except ckpt.CheckpointError as e:
        raise ckpt.ResumeError(str(e)) from None
    data = None
    if os.path.lexists(out):
        try:
            data = read(out)
        except OutputError as e:
            if found is None:
                raise ckpt.ResumeError(str(e)) from None
            # the checkpoint holds everything the file should: it is rebuilt from it
    if found is not None:
        if data is not None and data["complete"]:
            if data["attrs"].get("run_id") == found.meta["run_id"]:
                _same_config(data["config_toml"], config, out, out)
                try:
                    os.remove(cpath)  # left over from the moment the run finished
                except OSError:
                    pass
                return "complete", data
            if found.meta["data_file"] == os.path.basename(out):
                raise ckpt.ResumeError(f"{out} is a finished run that {cpath} does not belong to; "
                                       f"remove one of them")
        _same_config(found.config_toml, config, out, cpath)
        return "checkpoint", found
    if data is None:
        return "missing", None
    _same_config(data["config_toml"], config, out, out)
    return ("complete" if data["complete"] else "restart"), data


def _same_config(stored_toml: str, config, out: str, source: str) -> None:
    if config is None:
        return
    stored = ckpt.stored_config(stored_toml, source)
    changes = ckpt.config_changes(stored, config)
    if changes:
        shown = "; ".join(changes[:5]) + ("; ..." if len(changes) > 5 else "")
        raise ckpt.ResumeError(f"cannot resume {out}: the config differs from the one in {source} "
                               f"({shown}); only {', '.join(ckpt.RESUME_NEUTRAL_KEYS)} may change")


# --------------------------------------------------------------------------
# run
# --------------------------------------------------------------------------


def run(config, out_path: str | os.PathLike | None = None, *, overwrite: bool = False,
        reporter=None, command: str = "", resume: bool = False, stop: StopFlag | None = None) -> dict:
    """Run ``config`` (a resolved :class:`fibernet.config.Config`) and write ``out_path``.

    Returns a summary: counts after relaxation, the final sample, wall time, path.
    ``out_path=None`` runs without writing a file (tests, benchmarks).

    ``resume=True`` continues ``out_path`` from its checkpoint (``OUT.h5.ckpt``) when
    there is one, returns the stored summary (with ``already_complete``) when the file
    is finished, and starts afresh otherwise; :class:`checkpoint.ResumeError` when the
    config differs or the checkpoint is unusable. ``stop`` (a :class:`StopFlag`) makes
    the run checkpoint and raise :class:`Interrupted` at its next safe point once set.
    Faults raise :class:`engine.SimulationError` after checkpointing the last good state.
    """
    set_threads(config.numerics.threads)
    t0 = time.perf_counter()
    if out_path is None:
        sim = Simulation(config)
        sink = WriterSink(None, reporter, stop=stop)
        if reporter:
            reporter.start(sim)
        sim.run(sink)
        summary = _summary(sim, sink, None, time.perf_counter() - t0)
        if reporter:
            reporter.finish(sim, summary)
        return summary

    out = os.fspath(out_path)
    if resume:
        state, found = resume_state(out, config)
        if state == "complete":
            summary = {k: v for k, v in found["attrs"].items() if k in _SUMMARY_KEYS}
            return dict(summary, path=out, already_complete=True)
        if state == "checkpoint":
            return _resume(config, out, found, reporter=reporter, command=command, stop=stop)
        if state == "restart":
            overwrite = True  # an unfinished file without a checkpoint holds nothing to keep

    write_path = out
    if overwrite and os.path.exists(write_path) and not (resume and state == "restart"):
        # keep the old result until the new one is complete
        d, name = os.path.split(os.path.abspath(write_path))
        write_path = os.path.join(d, f".{name}.partial")
    command = command or " ".join(sys.argv)
    vers = versions()
    writer = Writer(write_path, config_toml=config.to_toml(), seed=config.seed,
                    versions=vers, creator_version=__version__, overwrite=overwrite,
                    command=command)
    try:
        run_id = uuid.uuid4().hex
        writer.set_attr("run_id", run_id)
        base = {"run_id": run_id, "config_toml": config.to_toml(), "seed": config.seed,
                "command": command, "versions": vers, "fibernet": __version__,
                "code": ckpt.code_digest(), "data_file": os.path.basename(write_path),
                "output": os.path.basename(out), "resumes": []}
        sim = Simulation(config)
        keeper = _Keeper(ckpt.path_for(out), out, base, config.output.checkpoint_every, stop, writer)
        sink = WriterSink(writer, reporter, keeper)
        if reporter:
            reporter.start(sim)
    except BaseException:
        _close_quietly(writer)
        raise
    return _execute(sim, sink, keeper, writer, out, write_path, reporter, t0)


def _resume(config, out, found, *, reporter, command, stop):
    t0 = time.perf_counter()
    meta = found.meta
    try:
        sim = Simulation.from_state(config, meta["sim"], found.sim_arrays())
        samples, snaps = found.samples(), found.snapshots()
    except (ValueError, KeyError, TypeError) as e:
        raise ckpt.ResumeError(f"{found.path}: checkpoint does not fit this fibernet "
                               f"({' '.join(str(e).split())})") from None
    write_path = os.path.join(os.path.dirname(os.path.abspath(out)), meta["data_file"])
    # The file is rebuilt from the checkpoint rather than cut back: whatever a kill
    # left in it (a half-flushed sample, damaged metadata) then cannot matter.
    writer = Writer(write_path, config_toml=meta["config_toml"], seed=meta["seed"],
                    versions=meta["versions"], creator_version=__version__, overwrite=True,
                    command=meta["command"])
    try:
        writer.set_attr("run_id", meta["run_id"])
        for step, t, s in samples:
            writer.append_sample(step, t, s, flush=False)
        for snap in snaps:
            writer.write_snapshot(**snap, flush=False)
        resumes = list(meta.get("resumes", [])) + [{
            "command": command or " ".join(sys.argv), "date": ckpt.now_text(), "at": found.where,
            "checkpoint_reason": meta.get("reason", ""), "versions": versions(),
            "code_changed": meta.get("code") != ckpt.code_digest()}]
        writer.set_attr("resumes", resumes)
        base = {k: meta[k] for k in ("run_id", "config_toml", "seed", "command", "versions",
                                     "fibernet", "code", "data_file", "output") if k in meta}
        base.update(resumes=resumes, code=ckpt.code_digest())
        keeper = _Keeper(ckpt.path_for(out), out, base, config.output.checkpoint_every, stop, writer)
        keeper.written_at = found.where
        sink = WriterSink(writer, reporter, keeper)
        sink.samples = list(samples)
        sink.snaps = list(snaps)
        sink.n_samples, sink.n_snapshots = len(samples), len(snaps)
        if reporter:
            reporter.start(sim, resumed=f"resumed {out} at {found.where} ({sim.pos.phase}) "
                                        f"from {found.path}")
            if samples:
                reporter.sample(sim, samples[-1][2])
    except BaseException:
        _close_quietly(writer)
        raise
    return _execute(sim, sink, keeper, writer, out, write_path, reporter, t0, sim_wall=True)


_SUMMARY_KEYS = ("fibers", "initial_contacts", "D_c", "relaxed_nodes", "relaxed_Z_mean",
                 "relaxed_sigma_c", "relaxed_stress", "relax_time", "relax_settled",
                 "final_d_over_d0", "final_sigma_c", "final_nodes", "final_Z_mean", "steps",
                 "samples", "snapshots", "wall_time")


def _summary(sim, sink, path, wall) -> dict:
    relaxed, final = sim.relaxed, sim.final
    return {
        "path": path,
        "fibers": sim.net.n_fibers,
        "initial_contacts": sim.build_info.n_contacts,
        "D_c": sim.build_info.D_c,
        "relaxed_nodes": int(relaxed["nodes"]),
        "relaxed_Z_mean": float(relaxed["Z_mean"]),
        "relaxed_sigma_c": float(relaxed["sigma_c"]),
        "relaxed_stress": np.asarray(relaxed["stress"]).tolist(),
        "relax_time": float(sim.relax_time),
        "relax_settled": bool(sim.relax_settled),
        "final_d_over_d0": float(final["d_over_d0"]),
        "final_sigma_c": float(final["sigma_c"]),
        "final_nodes": int(final["nodes"]),
        "final_Z_mean": float(final["Z_mean"]),
        "steps": int(sim.clock.step),
        "samples": sink.n_samples,
        "snapshots": sink.n_snapshots,
        "wall_time": wall,
    }


def _execute(sim, sink, keeper, writer, out, write_path, reporter, t0, sim_wall=False) -> dict:
    try:
        try:
            sim.run(sink)
        except SimulationError as e:
            raise SimulationError(f"{e}; {keeper.fault(sink)}") from None
        except ckpt.CheckpointError:
            raise  # names its file and says the previous checkpoint is kept
        except OutputError as e:
            hint = f"; resume with: fibernet resume {out}" if keeper.written_at else ""
            raise type(e)(f"{e}; {keeper.kept()}{hint}") from None
        # a resumed run reports the wall time of all its pieces
        wall = time.perf_counter() - (sim.wall0 if sim_wall else t0)
        summary = _summary(sim, sink, out, wall)
        for k, v in summary.items():
            if k != "path":
                writer.set_attr(k, v)
        writer.close(complete=True)
        writer = None
        if write_path != out:
            os.replace(write_path, out)
        try:
            os.remove(keeper.path)
        except OSError:
            pass  # a leftover checkpoint of a complete file is recognised by its run_id
        if reporter:
            reporter.finish(sim, summary)
        return summary
    finally:
        if writer is not None:
            _close_quietly(writer)


def _close_quietly(writer: Writer) -> None:
    try:
        writer.close(complete=False)
    except Exception:
        pass  # the error that got us here is the one to report
