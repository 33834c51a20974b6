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
import threading
import time
import uuid

import numpy as np

from . import __version__, compilation, guard
from . import checkpoint as ckpt
from .engine import Simulation, SimulationError
from .errors import one_line
from .guard import LockedError, StopFlag, pause_point, signal_name  # noqa: F401 (StopFlag: API)
from .output import OutputError, Writer, read
from .ownership import check_names, is_empty_start, partial_path, remove_stale, resume_state


def versions() -> dict:
    import h5py
    import numba

    return {
        "fibernet": __version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "h5py": h5py.__version__,
        "python": platform.python_version(),
    }


def set_threads(n: int) -> int:
    """Numba worker threads for the calling thread (0 = all numba may use); returns the
    count used, which is ``n`` capped at NUMBA_NUM_THREADS (numba's thread count is
    per calling thread, so this is set in the thread that runs the kernels)."""
    import numba

    limit = numba.config.NUMBA_NUM_THREADS
    used = limit if n <= 0 else min(n, limit)
    numba.set_num_threads(used)
    return used


class Interrupted(Exception):
    """The run stopped on request; ``checkpoint`` is the file it can resume from (or None:
    stopped before there was any state, and nothing was written)."""

    def __init__(self, signum: int, path: str | None, checkpoint: str | None, where: str):
        self.signum = signum
        self.path = path
        self.checkpoint = checkpoint
        self.where = where
        super().__init__(
            f"{signal_name(signum)} at {where}"
            + (f"; checkpoint in {checkpoint}" if checkpoint else "")
        )


class Aborted(Exception):
    """A second stop request: the run stopped at a safe point without a new checkpoint;
    ``checkpoint`` is the earlier one that stays (or None)."""

    def __init__(self, signum: int, checkpoint: str | None):
        self.signum = signum
        self.checkpoint = checkpoint
        super().__init__(f"stopped by a second {signal_name(signum)}")


class WriterSink:
    """Forwards samples and snapshots to the writer, progress to the reporter, safe
    points to the checkpoint keeper; keeps the samples written while there is a keeper
    (a checkpoint carries them and the snapshots, read back from the file when it is
    written: :meth:`snapshots`, so that the file can be rebuilt to match)."""

    def __init__(
        self, writer: Writer | None, reporter=None, keeper=None, stop=None, threads_from=None
    ):
        self.writer = writer
        self.reporter = reporter
        self.keeper = keeper
        self.stop = stop
        # a callable giving the threads the run may use from now on (a sweep's share of
        # its cores, which grows as other points finish); asked between chunks, where
        # numba's thread count may change without changing a bit of the results
        self.threads_from = threads_from
        self.samples: list[tuple[int, float, dict]] = []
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
        self.n_snapshots += 1

    def snapshots(self, n: int) -> list[dict]:
        """The first ``n`` snapshots written, as the file holds them (read when used)."""
        return [self.writer.stored_snapshot(k) for k in range(n)]

    def on_progress(self, sim, fraction):
        if self.reporter:
            self.reporter.progress(sim, fraction)
        if self.threads_from is not None:
            import numba

            n = self.threads_from()
            if n and n != numba.get_num_threads():
                set_threads(n)

    def at_safe_point(self, sim, stage_end):
        pause_point(sim.clock.stage, self.keeper.stop if self.keeper else self.stop)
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
        self.sink = None
        self.last: float | None = None
        self.written_at = ""  # `where` of the checkpoint on disk, "" before the first
        self.written_reason = ""
        # the run's thread and a hard stop from the main thread (guard.supervise) may
        # both want to write; one at a time, and the hard stop sees a finished write
        self.lock = threading.RLock()

    def safe_point(self, sim, sink, stage_end: bool) -> None:
        if self.stop.urgent:
            raise Aborted(self.stop.signum, self.path if self.written_at else None)
        with self.lock:
            self.good = (
                sim.state(),
                sim._where(),
                sim.clock.stage,
                sink.n_samples,
                sink.n_snapshots,
            )
            self.sink = sink
            now = time.monotonic()
            reason = None
            if self.stop:
                reason = f"stop ({signal_name(self.stop.signum)})"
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

    def on_abort(self, urgent: bool) -> str:
        """A hard stop (guard.supervise): checkpoint the last safe point unless ``urgent``
        or already done; says where the state to resume from is."""
        again = f"resume with: fibernet resume {self.out}"
        if not self.lock.acquire(timeout=30):
            return f"{self.kept()}; {again}"
        try:
            if (
                self.good is not None
                and not urgent
                and not (self.written_at == self.good[1] and self.written_reason.startswith("stop"))
            ):
                try:
                    self.write(
                        f"stop ({signal_name(self.stop.signum or signal.SIGTERM)})", self.sink
                    )
                except (ckpt.CheckpointError, OutputError) as e:
                    return f"{e}; {self.kept()}; {again}"
                return f"checkpoint at {self.written_at} in {self.path}; {again}"
            if not self.written_at:
                return "no checkpoint was written"
            return f"{self.kept()}; {again}"
        finally:
            self.lock.release()

    def write(self, reason: str, sink) -> None:
        state, where, stage, n_samples, n_snaps = self.good
        meta, arrays = ckpt.pack(
            self.base,
            state,
            sink.samples[:n_samples],
            sink.snapshots(n_snaps),
            reason=reason,
            created=ckpt.now_text(),
            where=where,
            stage=stage,
        )
        ckpt.save(self.path, meta, arrays)
        self.last = time.monotonic()
        self.written_at = where
        self.written_reason = reason
        try:
            # no flush of its own: the file reaches disk with the next sample, so a
            # checkpoint adds no moment at which a kill could catch the file mid-write
            self.writer.set_attr(
                "last_checkpoint",
                {
                    "where": where,
                    "stage": stage,
                    "reason": reason,
                    "created": meta["created"],
                    "samples": n_samples,
                    "file": os.path.basename(self.path),
                },
                flush=False,
            )
        except OutputError:
            pass  # a note for `inspect` only; the checkpoint itself is safe

    def fault(self, sink) -> str:
        """Checkpoint the last good state before a fault; says where it is."""
        if self.good is None:
            return f"no state to checkpoint (the last checkpoint, if any, is {self.path})"
        try:
            self.write("before fault", sink)
        except (ckpt.CheckpointError, OutputError) as e:
            return f"the last good state could not be checkpointed ({e})"
        return f"state at {self.good[1]} checkpointed in {self.path}"

    def kept(self) -> str:
        if not self.written_at:
            return "no checkpoint was written"
        return f"checkpoint at {self.written_at} kept in {self.path}"


# --------------------------------------------------------------------------
# run
# --------------------------------------------------------------------------


def _as_config(config):
    """``config`` as a :class:`~fibernet.config.Config` (see :func:`run`)."""
    from .config import Config, config_from_dict, load_config

    if isinstance(config, Config):
        return config
    if isinstance(config, (str, os.PathLike)):
        return load_config(config)
    if isinstance(config, dict):
        from .config import _resolve_length_file

        # a length file resolved once, against the working directory, as --set resolves
        # it: the stored config then names it wherever the run is resumed from
        raw = dict(config)
        if isinstance(raw.get("network"), dict):
            raw["network"] = dict(raw["network"])  # the caller's dict is not changed
        _resolve_length_file(raw, None, "<dict>", True, lambda k: k)
        return config_from_dict(raw)
    raise TypeError(
        f"config: expected a Config, a TOML file's path or a dict of sections, "
        f"got {type(config).__name__}"
    )


def run(
    config,
    out: str | os.PathLike | None = None,
    *,
    overwrite: bool = False,
    reporter=None,
    command: str = "",
    resume: bool = False,
    stop: StopFlag | None = None,
    threads_from=None,
) -> dict:
    """Run ``config`` and write ``out``. ``config``: a resolved
    :class:`fibernet.config.Config`, or a TOML file's path (``load_config``), or a dict
    of sections (``config_from_dict``); anything else is a TypeError.

    Returns a summary: counts after relaxation, the final sample, wall time, path.
    ``out=None`` runs without writing a file (tests, benchmarks).

    The output is owned for the whole run through ``OUT.lock`` (:class:`guard.OutputLock`):
    a second process on the same output raises :class:`guard.LockedError` before it
    opens anything. The network is built before the output file is created, so a run
    that fails or is stopped before its first step leaves no file.

    ``resume=True`` continues ``out`` from its checkpoint (``OUT.h5.ckpt``) when
    there is one of this output's run, returns the stored summary (with
    ``already_complete``) when the file is finished, and starts afresh otherwise;
    :class:`checkpoint.ResumeError` when the config differs or the checkpoint is
    unusable or another run's. ``stop`` (a :class:`StopFlag`) makes the run
    checkpoint and raise :class:`Interrupted` at its next safe point once set.
    Faults raise :class:`engine.SimulationError` after checkpointing the last good state.
    ``threads_from`` (a callable returning a thread count, 0 or None for no change) is
    asked between chunks of steps (:class:`WriterSink`): a sweep's point takes over the
    cores of points that finished.
    """
    config = _as_config(config)
    used = set_threads(config.numerics.threads)
    if config.numerics.threads > used and reporter is not None and hasattr(reporter, "warn"):
        reporter.warn(
            f"numerics.threads = {config.numerics.threads} is more than the {used} "
            f"threads numba may use here (NUMBA_NUM_THREADS or the cores); running on "
            f"{used}"
        )
    t0 = time.perf_counter()
    stop = stop if stop is not None else StopFlag()
    if out is None:
        sim = _build(config, stop)
        sink = WriterSink(None, reporter, stop=stop, threads_from=threads_from)
        if reporter:
            reporter.start(sim)
        sim.run(sink)
        summary = _summary(sim, sink, None, time.perf_counter() - t0)
        if reporter:
            reporter.finish(sim, summary)
        return summary

    out = os.fspath(out)
    check_names(out)
    command = command or " ".join(sys.argv)
    lock = guard.OutputLock(out, command)
    try:
        lock.acquire()
    except LockedError as e:
        raise OutputError(str(e)) from None
    release = stop.on_abort(lambda urgent: lock.release())
    try:
        return _run_owned(
            config,
            out,
            overwrite=overwrite,
            reporter=reporter,
            command=command,
            resume=resume,
            stop=stop,
            t0=t0,
            threads_from=threads_from,
        )
    finally:
        stop.forget(release)
        lock.release()


def _start_helper(stop: StopFlag) -> None:
    """compilation.start_helper for a run on this thread's numba threads; a stop,
    even a hard one (which skips the exit handlers), kills the helper with the run."""
    import numba

    if compilation.start_helper(numba.get_num_threads()):
        stop.on_abort(compilation.stop_helper)


def _build(config, stop: StopFlag) -> Simulation:
    """The network, built while no file exists yet: a stop during the build (hard, from
    guard.supervise, or at its end) leaves nothing behind."""
    from . import limits

    limits.check(config)  # a LimitError (ConfigError) for what cannot fit or run sanely
    # a first run: the topology pass compiles in a second process meanwhile, where the
    # run has more than one thread (a sweep's point on one does not)
    _start_helper(stop)
    note = stop.on_abort(lambda urgent: "stopped while building the network; nothing was written")
    try:
        pause_point("build", stop)
        sim = Simulation(config)
    finally:
        stop.forget(note)
    if stop:
        raise Interrupted(stop.signum, None, None, "the network build")
    return sim


def _run_owned(
    config, out, *, overwrite, reporter, command, resume, stop, t0, threads_from=None
) -> dict:
    state = None
    if resume:
        state, found = resume_state(out, config)
        if state == "complete":
            summary = {k: v for k, v in found["attrs"].items() if k in _SUMMARY_KEYS}
            return dict(summary, path=out, already_complete=True)
        if state == "checkpoint":
            return _resume(
                config,
                out,
                found,
                reporter=reporter,
                command=command,
                stop=stop,
                threads_from=threads_from,
            )
    empty = os.path.lexists(out) and is_empty_start(out, owned=True)
    if os.path.lexists(out) and not overwrite and state != "restart" and not empty:
        raise OutputError(f"output file {out} exists; use --overwrite (overwrite=True in Python)")
    write_path = out
    if os.path.lexists(out) and overwrite and state is None and not empty:
        write_path = partial_path(out)  # keep the old result until the new one is complete
    sim = _build(config, stop)

    vers = versions()
    for path in {out, write_path}:  # a killed writer's half-made files (we hold the lock)
        remove_stale(path)
    writer = Writer(
        write_path,
        config_toml=config.to_toml(),
        seed=config.seed,
        versions=vers,
        creator_version=__version__,
        overwrite=True,
        command=command,
    )
    keeper = None

    def remove_if_empty(urgent):
        # a file with no checkpoint beside it holds nothing to resume: ours, so removed
        if keeper is None or not keeper.written_at:
            _close_quietly(writer)
            _remove_quietly(write_path)
        return None

    cleanup = stop.on_abort(remove_if_empty)
    try:
        try:
            run_id = uuid.uuid4().hex
            writer.set_attr("run_id", run_id)
            base = {
                "run_id": run_id,
                "config_toml": config.to_toml(),
                "seed": config.seed,
                "command": command,
                "versions": vers,
                "fibernet": __version__,
                "code": ckpt.code_digest(),
                "data_file": os.path.basename(write_path),
                "output": os.path.basename(out),
                "resumes": [],
            }
            keeper = _Keeper(
                ckpt.path_for(out), out, base, config.output.checkpoint_every, stop, writer
            )
            sink = WriterSink(writer, reporter, keeper, threads_from=threads_from)
            if reporter:
                reporter.start(sim)
        except BaseException:
            remove_if_empty(True)
            raise
        return _execute(
            sim,
            sink,
            keeper,
            writer,
            out,
            write_path,
            reporter,
            t0,
            stop=stop,
            on_failure=remove_if_empty,
        )
    finally:
        stop.forget(cleanup)


def _resume(config, out, found, *, reporter, command, stop, threads_from=None):
    from . import limits

    t0 = time.perf_counter()
    if not limits.lengths_gone(config):  # the reporter says it goes on without the file
        limits.check(config)
    _start_helper(stop)
    meta = found.meta
    try:
        sim = Simulation.from_state(config, meta["sim"], found.sim_arrays())
        samples, snaps = found.samples(), found.snapshots()
    except (ValueError, KeyError, TypeError) as e:
        raise ckpt.ResumeError(
            f"{found.path}: checkpoint does not fit this fibernet ({one_line(e)})"
        ) from None
    # check_belongs made sure this is OUT or its .partial, written by this run
    write_path = os.path.join(os.path.dirname(os.path.abspath(out)), meta["data_file"])
    remove_stale(write_path)
    # The file is rebuilt from the checkpoint rather than cut back: whatever a kill
    # left in it (a half-flushed sample, damaged metadata) then cannot matter.
    writer = Writer(
        write_path,
        config_toml=meta["config_toml"],
        seed=meta["seed"],
        versions=meta["versions"],
        creator_version=__version__,
        overwrite=True,
        command=meta["command"],
    )
    try:
        writer.set_attr("run_id", meta["run_id"])
        for step, t, s in samples:
            writer.append_sample(step, t, s, flush=False)
        for snap in snaps:
            writer.write_snapshot(**snap, flush=False)
        resumes = list(meta.get("resumes", [])) + [
            {
                "command": command or " ".join(sys.argv),
                "date": ckpt.now_text(),
                "at": found.where,
                "checkpoint_reason": meta.get("reason", ""),
                "versions": versions(),
                "code_changed": meta.get("code") != ckpt.code_digest(),
            }
        ]
        writer.set_attr("resumes", resumes)
        base = {
            k: meta[k]
            for k in (
                "run_id",
                "config_toml",
                "seed",
                "command",
                "versions",
                "fibernet",
                "code",
                "data_file",
                "output",
            )
            if k in meta
        }
        base.update(resumes=resumes, code=ckpt.code_digest())
        keeper = _Keeper(
            ckpt.path_for(out), out, base, config.output.checkpoint_every, stop, writer
        )
        keeper.written_at = found.where
        sink = WriterSink(writer, reporter, keeper, threads_from=threads_from)
        sink.samples = list(samples)
        sink.n_samples, sink.n_snapshots = len(samples), len(snaps)
        if reporter:
            reporter.start(
                sim, resumed=f"resumed {out} at {found.where} ({sim.pos.phase}) from {found.path}"
            )
            if samples:
                reporter.sample(sim, samples[-1][2])
    except BaseException:
        _close_quietly(writer)
        raise
    return _execute(
        sim, sink, keeper, writer, out, write_path, reporter, t0, sim_wall=True, stop=stop
    )


_SUMMARY_KEYS = (
    "fibers",
    "initial_contacts",
    "D_c",
    "lengths",
    "rod_a2",
    "relaxed_nodes",
    "relaxed_Z_mean",
    "relaxed_sigma_c",
    "relaxed_stress",
    "relax_time",
    "relax_settled",
    "final_d_over_d0",
    "final_sigma_c",
    "final_nodes",
    "final_Z_mean",
    "compress_end",
    "steps",
    "samples",
    "snapshots",
    "wall_time",
)


def _summary(sim, sink, path, wall) -> dict:
    relaxed, final = sim.relaxed, sim.final
    return {
        "path": path,
        "fibers": sim.net.n_fibers,
        "initial_contacts": sim.build_info.n_contacts,
        "D_c": sim.build_info.D_c,
        # the realised fiber lengths (n0) and the rods' orientation tensor; absent for
        # a run resumed from a checkpoint written before they were recorded
        **{
            k: v
            for k, v in (("lengths", sim.build_info.lengths), ("rod_a2", sim.build_info.rod_a2))
            if v is not None
        },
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
        # force mode: how the compression ended (d_final, t_max, or a press the network
        # could not carry)
        **({"compress_end": sim.press_end} if sim.press_end is not None else {}),
        "steps": int(sim.clock.step),
        "samples": sink.n_samples,
        "snapshots": sink.n_snapshots,
        "wall_time": wall,
    }


def _execute(
    sim,
    sink,
    keeper,
    writer,
    out,
    write_path,
    reporter,
    t0,
    sim_wall=False,
    *,
    stop: StopFlag,
    on_failure=None,
) -> dict:
    abort = stop.on_abort(keeper.on_abort)
    try:
        try:
            sim.run(sink)
        except SimulationError as e:
            raise SimulationError(f"{e}; {keeper.fault(sink)}") from None
        except ckpt.CheckpointError:
            if on_failure is not None:
                on_failure(False)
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
        _verify(write_path, out, keeper, sink)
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
        stop.forget(abort)
        if writer is not None:
            _close_quietly(writer)


def _verify(write_path: str, out: str, keeper: _Keeper, sink: WriterSink) -> None:
    """The finished file, read back, is this run's and holds every sample written: what
    another process (one that ignores the lock) or the file system did to it under the
    run is found here, and the run fails with its checkpoint kept instead of exiting 0."""
    try:
        data = read(write_path)
        problem = None
        if data["attrs"].get("run_id") != keeper.base["run_id"]:
            problem = "it carries another run id"
        elif not data["complete"]:
            problem = "it is not marked complete"
        elif any(len(el["step"]) != sink.n_samples for el in data["observables"].values()):
            problem = "samples are missing"
        elif len(data["snapshots"]) != sink.n_snapshots:
            problem = "snapshots are missing"
    except OutputError as e:
        problem = str(e)
    if problem:
        raise OutputError(
            f"{write_path} was damaged while this run wrote it ({problem}); "
            f"{keeper.kept()}; rebuild it with: fibernet resume {out}"
        )


def _remove_quietly(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass


def _close_quietly(writer: Writer) -> None:
    try:
        writer.close(complete=False)
    except Exception:
        pass  # the error that got us here is the one to report
