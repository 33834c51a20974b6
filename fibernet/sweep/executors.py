"""Sweep executors: run a plan's points in this process, a process pool or Dask.

Every executor runs a point through :func:`run_point`, which calls
:func:`fibernet.runner.run`, the path ``fibernet run`` takes, so a point's file is
what ``fibernet run`` would have written for that config. :func:`execute` is the
one entry point; :func:`choose_executor` turns the command line's options into
an executor.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import uuid
from collections import deque

from .. import ownership, runner
from ..checkpoint import ForeignCheckpoint, ResumeError
from ..config import Config
from ..errors import one_line
from ..guard import StopFlag
from ..machine import available_cores
from ..progress import timing_text
from .plans import Point, SweepError, point_status, short_name

_DASK_HINT = "install it with: pip install 'fibernet[dask]'"


def run_point(
    config_toml: str,
    path: str,
    *,
    force: bool = False,
    threads: int = 0,
    command: str = "",
    stop=None,
    progress: str | None = None,
    progress_every: float | None = None,
    echo=None,
    share: int | None = None,
) -> dict:
    """Run one point unless its file is already complete; never raises for a failed run.

    The single entry point of every executor: it takes plain values (the resolved
    config as TOML text, the output path) so that it travels to a process pool or
    Dask worker unchanged. ``threads`` caps numba's threads for this run (0: as
    the config says). Returns ``{"status": "done" | "skipped" | "failed", ...}``.
    ``stop`` (a :class:`fibernet.guard.StopFlag`, in-process executors only) stops the
    point at its next safe point with a checkpoint: :class:`runner.Interrupted` is
    raised, not reported as a failure.

    ``progress`` (the prefix of its lines, ``[k/N] label: ``; None: none) makes the
    run print its progress lines (:class:`fibernet.progress.Reporter`, "lines" mode)
    every ``progress_every`` seconds (None: the point's ``output.progress_every``) to
    ``echo``, or, in a process-pool worker, to the queue the pool's initializer gave
    it (:func:`_init_worker`), which the sweep's process prints from.

    ``share`` (a process-pool worker's point): the slot of the sweep's table of
    threads per running point (:func:`_init_worker`) that this point reads between
    chunks of steps, so that it takes over the cores of points that finished; never
    more than a ``numerics.threads`` the config sets.
    """
    t0 = time.perf_counter()
    pooled = stop is None and _STOP is not None  # a pool worker: the sweep stops it
    if pooled:
        stop = _SharedStop(_STOP)
    try:
        config = Config.from_toml(config_toml, "<sweep point>")
        threads_from = _share_reader(share, config.numerics.threads)
        if threads and (config.numerics.threads == 0 or config.numerics.threads > threads):
            config = config.replace(**{"numerics.threads": int(threads)})
        if os.path.isdir(path):
            return _failed(path, f"{path} is a directory", t0)
        state, detail = point_status(config, path)
        if state == "foreign":  # the user's file at the point's name: never replaced
            return _failed(path, detail, t0)
        if state == "complete" and not force:
            return {"status": "skipped", "path": path, "wall_time": time.perf_counter() - t0}
        if state == "conflict" and not force:
            return _failed(path, detail, t0)
        reporter = None
        sink = echo if echo is not None else _QUEUE_ECHO
        if progress is not None and sink is not None:
            from ..progress import Reporter

            every = progress_every if progress_every else config.output.progress_every
            reporter = Reporter("lines", every=every, echo=sink, prefix=progress)
        # runner.run is looked up here, not imported by name, so that there is one
        # run path to replace in tests and no copy of it here. An unfinished point
        # continues from its checkpoint; one that cannot (none, damaged, another
        # config) starts over, as before checkpoints existed.
        summary = None
        if not force:
            try:
                summary = runner.run(
                    config,
                    path,
                    overwrite=True,
                    reporter=reporter,
                    command=command,
                    resume=True,
                    stop=stop,
                    threads_from=threads_from,
                )
            except ForeignCheckpoint as e:
                # another run's checkpoint (moved here), or the user's file: starting
                # over would replace it, the only copy of that run
                return _failed(path, str(e), t0)
            except ResumeError:
                summary = None
        if summary is None:
            summary = runner.run(
                config,
                path,
                overwrite=True,
                reporter=reporter,
                command=command,
                stop=stop,
                threads_from=threads_from,
            )
        import numba

        timing = getattr(reporter, "timing", None)
        return {
            **({"timing": list(timing)} if timing else {}),
            "resumed": bool(getattr(reporter, "resumed", False)),
            "status": "done",
            "path": path,
            "final_sigma_c": summary["final_sigma_c"],
            "final_d_over_d0": summary["final_d_over_d0"],
            "threads": numba.get_num_threads(),
            "pid": os.getpid(),
            "wall_time": time.perf_counter() - t0,
        }
    except runner.Interrupted as e:
        if not pooled:
            raise
        # back to the sweep's process as a result: it reports the stop for all points
        return {
            "status": "stopped",
            "path": path,
            "checkpoint": e.checkpoint,
            "wall_time": time.perf_counter() - t0,
        }
    except runner.Aborted:
        raise
    except Exception as e:
        from ..build import BuildError
        from ..checkpoint import CheckpointError
        from ..config import ConfigError
        from ..output import OutputError

        # fibernet's own one-line errors (the inputs, a file, a lock) need no type name;
        # anything else is a fault, named by its type
        user = isinstance(e, (BuildError, CheckpointError, ConfigError, OutputError, SweepError))
        return _failed(path, one_line(e, typed=not user), t0, user=user)


def _failed(path: str, error: str, t0: float, user: bool = True) -> dict:
    """:func:`run_point`'s result for a point that failed: ``user`` for a problem of
    the inputs or the files (the sweep then exits 2), else a fault."""
    return {
        "status": "failed",
        "path": path,
        "error": error,
        "user": user,
        "wall_time": time.perf_counter() - t0,
    }


def threads_per_job(jobs: int, cores: int | None = None) -> int:
    return max(1, (cores or available_cores()) // max(1, jobs))


_QUEUE_ECHO = None  # in a process-pool worker: puts a progress line on the sweep's queue
_SHARES = None  # in a process-pool worker: the sweep's threads per running point
_STOP = None  # in a process-pool worker: the sweep's stop request (a shared int)


class _SharedStop(StopFlag):
    """A pool worker's :class:`~fibernet.guard.StopFlag`, set by the sweep's process:
    the shared int ``value`` holds the signal number, negative for a stop without a
    new checkpoint (a second signal)."""

    def __init__(self, value):
        self._value = value
        super().__init__()

    @property
    def signum(self) -> int:
        return abs(int(self._value.value))

    @signum.setter
    def signum(self, _):  # only the sweep's process sets it
        pass

    @property
    def urgent(self) -> bool:
        return int(self._value.value) < 0

    @urgent.setter
    def urgent(self, _):
        pass


def _init_worker(queue, shares=None, parent=None, stop=None) -> None:
    """A process-pool worker's initializer: its points' progress lines go to ``queue``
    (None: none are printed); ``shares`` is the sweep's table of threads per point
    (a shared int array, written by the sweep's process, read by :func:`run_point`);
    ``parent``, the sweep's pid: the worker ends when the sweep is gone
    (:func:`fibernet.guard.exit_with_parent`); ``stop``, a shared int the sweep sets
    to stop the worker's point at its next safe point with a checkpoint.

    The stop signals (:data:`fibernet.guard.STOP_SIGNALS`) are ignored here: Ctrl-C in
    a terminal, a closed terminal and a batch system's scancel signal the whole
    process group, and the sweep's process answers them for its workers, through
    ``stop`` (it kills a worker that does not stop in time)."""
    global _QUEUE_ECHO, _SHARES, _STOP
    import signal

    from ..machine import return_freed_memory

    return_freed_memory()  # as the command line's own process (fibernet.cli.entry)
    _QUEUE_ECHO = queue.put if queue is not None else None
    _SHARES = shares
    if stop is not None:
        from ..guard import STOP_SIGNALS

        _STOP = stop
        for s in STOP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)
    if parent is not None:
        from ..guard import exit_with_parent

        exit_with_parent(parent)


def _share_reader(share: int | None, cap: int):
    """The callable :func:`runner.run` asks for its threads between chunks: slot
    ``share`` of the worker's table, at most ``cap`` (0: no cap); None outside a pool."""
    table = _SHARES
    if share is None or table is None:
        return None

    def threads() -> int:
        n = int(table[share])
        return min(n, cap) if cap > 0 else n

    return threads


def work(p: Point) -> float:
    """A point's work in node-steps (:func:`fibernet.limits.estimate`: slip-links x
    the most steps it can take), to start the longest points first; 0 where the
    estimate cannot be made (the point then fails or runs last, as it would)."""
    from .. import limits

    try:
        return float(limits.estimate(p.config).node_steps)
    except Exception:
        return 0.0


def shares(works: list[float], cores: int) -> list[int]:
    """Threads for each running point (``works``: their :func:`work`): every core
    used, ``cores // n`` each and one more for the ``cores % n`` with the most work
    (ties: the earlier point), at least 1."""
    n = len(works)
    if n == 0:
        return []
    base, extra = divmod(max(cores, n), n)
    order = sorted(range(n), key=lambda k: -works[k])
    out = [base] * n
    for k in order[:extra]:
        out[k] += 1
    return out


def _drain(queue, echo) -> None:
    """Print the progress lines the workers have put on ``queue`` so far."""
    import queue as q

    while True:
        try:
            line = queue.get_nowait()
        except (q.Empty, OSError, EOFError, ValueError):
            return
        echo(line)


class _Log:
    """Start and finish lines per point, for ``echo`` (None: silent)."""

    def __init__(self, total: int, echo=None):
        self.total = total
        self.echo = echo

    def _tag(self, p: Point) -> str:
        return f"[{p.index + 1}/{self.total}] {p.label}"

    def prefix(self, p: Point) -> str | None:
        """What starts each of ``p``'s progress lines; None when silent."""
        return f"{self._tag(p)}: " if self.echo else None

    def info(self, text: str) -> None:
        if self.echo:
            self.echo(text)

    def start(self, p: Point, verb: str = "started") -> None:
        self.info(f"{self._tag(p)} (seed {p.seed}): {verb} -> {p.path}")

    def finish(self, p: Point, res: dict) -> None:
        if res["status"] == "done":
            # this piece's time only (res["wall_time"] is this process's): no earlier pieces
            split = timing_text(res.get("timing"), res.get("resumed", False))
            self.info(
                f"{self._tag(p)}: done in {res['wall_time']:.1f} s{split}, "
                f"sigma_c = {res['final_sigma_c']:.5g} at d/d0 = {res['final_d_over_d0']:.4g}"
            )
        elif res["status"] == "skipped":
            self.info(f"{self._tag(p)}: skipped, {p.path} is complete")
        elif res["status"] == "stopped":
            where = f", checkpoint in {res['checkpoint']}" if res.get("checkpoint") else ""
            self.info(f"{self._tag(p)}: stopped{where}")
        else:
            self.info(f"{self._tag(p)}: FAILED: {res['error']}")


def choose_executor(
    executor: str | None, jobs: int, scheduler: str | None
) -> tuple[str, str | None]:
    """(executor, scheduler) for the sweep options ``--executor``, ``--jobs`` and
    ``--scheduler``: a scheduler means dask, and dask without one a local cluster
    ("local"); otherwise a process pool for more than one job, else serial.
    :class:`SweepError` for a scheduler with another executor."""
    if scheduler is not None and executor is None:
        executor = "dask"
    if executor is None:
        executor = "process" if jobs > 1 else "serial"
    if scheduler is not None and executor != "dask":
        raise SweepError("--scheduler needs --executor dask")
    if executor == "dask" and scheduler is None:
        scheduler = "local"
    return executor, scheduler


def start_line(
    parameter: str,
    out_dir: str,
    n_points: int,
    task: int | None,
    executor: str,
    jobs: int,
    scheduler: str | None,
) -> str:
    """The line a sweep starts with: what runs where (``task``: the one point of an
    array job, else None for the whole plan)."""
    if task is not None:
        where = f"point {task} of {n_points}"
    else:
        where = (
            f"{n_points} point{'s' if n_points != 1 else ''}, {executor}"
            + (f", {jobs} jobs" if executor == "process" or scheduler == "local" else "")
            + (f" on {scheduler}" if executor == "dask" else "")
        )
    return f"sweep {parameter} in {out_dir}: {where}"


def execute(
    points: list[Point],
    *,
    executor: str = "serial",
    jobs: int = 1,
    scheduler: str | None = None,
    force: bool = False,
    command: str = "",
    echo=None,
    total: int | None = None,
    stop=None,
    progress_every: float | None = None,
) -> dict[int, dict]:
    """Run ``points``; returns {point index: run_point result}. Never stops at a failure.

    ``stop`` (a :class:`fibernet.guard.StopFlag`) ends the sweep with
    :class:`runner.Interrupted`: a serial point checkpoints at its next safe point,
    process workers are terminated (their points continue from their last
    checkpoint when the sweep is run again).

    Complete files are skipped here already, so a finished sweep starts no workers.
    ``echo`` (a callable taking one line) gets the progress lines; ``total`` is the
    plan's size when ``points`` is part of it (a SLURM array task).

    A running point prints progress lines (stage, d/d0, sigma_c, ETA) prefixed by
    ``[k/N] label:`` every ``progress_every`` seconds (None: the point's
    ``output.progress_every``): a serial point to ``echo`` directly, a process-pool
    worker through a queue the sweep's process prints from while it waits. Dask
    points print only their submitted and done lines.
    """
    log = _Log(total or len(points), echo)
    results: dict[int, dict] = {}
    todo: list[Point] = []
    for p in points:
        state, detail = point_status(p.config, p.path)
        if force or state in ("missing", "incomplete"):
            todo.append(p)
            continue
        res = (
            {"status": "skipped", "path": p.path, "wall_time": 0.0}
            if state == "complete"
            else {"status": "failed", "path": p.path, "error": detail, "wall_time": 0.0}
        )
        results[p.index] = res
        log.finish(p, res)
    if not todo:
        return results

    def record(p: Point, res: dict) -> None:
        results[p.index] = res
        log.finish(p, res)

    if executor == "serial":
        for p in todo:
            log.start(p, "resumed" if _resumes(p, force) else "started")
            record(
                p,
                run_point(
                    p.config.to_toml(),
                    p.path,
                    force=force,
                    command=command,
                    stop=stop,
                    progress=log.prefix(p),
                    progress_every=progress_every,
                    echo=log.echo,
                ),
            )
    elif executor == "process":
        _execute_processes(todo, jobs, force, command, log, record, stop, progress_every)
    elif executor == "dask":
        _execute_dask(todo, jobs, scheduler or "local", force, command, log, record)
    else:
        raise SweepError(f"unknown executor {executor!r}; expected serial, process or dask")
    return results


def _resumes(p: Point, force: bool) -> bool:
    """Whether run_point will continue ``p`` from its checkpoint, for its start line.

    The runner's own answer (resume_state), so the line says what run_point does:
    a checkpoint it would refuse (damaged, another run's) means a fresh start.
    """
    if force:
        return False
    try:
        return ownership.resume_state(p.path, p.config)[0] == "checkpoint"
    except Exception:  # ResumeError, or anything run_point will report as the point's failure
        return False


def _workers(jobs: int, n_points: int, log: _Log) -> int:
    cores = available_cores()
    if jobs > cores:
        log.info(
            f"--jobs {jobs} is more than the {cores} cores available: running {cores} at a time"
        )
    return max(1, min(jobs, n_points, cores))


# the points of a stopped sweep get this many times the stop's grace
# (guard.grace_seconds) to reach a safe point and write their checkpoints before
# their workers are killed: 10 s by default
WORKER_GRACE = 10.0


def stop_grace(executor: str) -> float | None:
    """Seconds from a stop request to the hard stop (:func:`fibernet.guard.supervise`)
    for a sweep on ``executor``: a process pool waits WORKER_GRACE graces for its
    workers' checkpoints and then ends them itself, so its process exits as a stopped
    run does (the hard stop is for a second signal, or a sweep that hangs); None: the
    default."""
    if executor != "process":
        return None
    from ..guard import grace_seconds

    return 2.0 * WORKER_GRACE * grace_seconds() + 1.0


@contextlib.contextmanager
def _stop_signals_blocked():
    """Block the stop signals in this thread for the block, so that the processes it
    starts inherit them blocked: multiprocessing's resource tracker ignores SIGINT and
    SIGTERM itself, but SIGHUP or SIGUSR1 to the sweep's process group (a closed
    terminal, SLURM's warning) killed it (tracebacks of "process died unexpectedly"),
    and a worker not yet through its imports (where it ignores them) died of any.
    The sweep's main thread, where they are handled, is not this one."""
    import signal

    from ..guard import STOP_SIGNALS

    if threading.current_thread() is threading.main_thread() or not hasattr(
        signal, "pthread_sigmask"
    ):
        yield  # in the main thread they must stay deliverable (the serial sweep's own)
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, set(STOP_SIGNALS))
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _execute_processes(*args, **kw) -> None:
    """:func:`_run_pool` with the stop signals blocked for the processes it starts
    (:func:`_stop_signals_blocked`), the resource tracker among them."""
    from multiprocessing import resource_tracker

    with _stop_signals_blocked():
        resource_tracker.ensure_running()
        # which unblocks SIGINT and SIGTERM after its own spawn: blocked again, for
        # the workers (found by a hostile trial: a Ctrl-C while they start up)
        with _stop_signals_blocked():
            _run_pool(*args, **kw)


def _run_pool(todo, jobs, force, command, log, record, stop=None, progress_every=None) -> None:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    workers = _workers(jobs, len(todo), log)
    cores = available_cores()
    # spawn, not fork: forking a process whose numba thread pool is running can
    # deadlock the child. Workers load the kernels from numba's on-disk cache.
    context = multiprocessing.get_context("spawn")
    # the workers' progress lines: put on this queue by each worker (its pool's
    # initializer hands it over), printed here between the waits below
    lines = context.Queue() if log.echo else None
    # Longest first, so that the last point to finish is not a long one started late;
    # each running point's threads are its slot of this table, rewritten whenever a
    # point starts or ends (shares): the points still running take over the cores of
    # one that finished, at their next chunk of steps.
    works = {p.index: work(p) for p in todo}
    # a first sweep compiles the kernels once, here, for all its workers (each would
    # compile them all at the same time, on the same cores)
    from .. import compilation

    compilation.warm(cores, say=lambda line: log.info(f"{line} (once, for every point)"), stop=stop)
    pending = deque(sorted(todo, key=lambda p: -works[p.index]))
    table = context.RawArray("i", len(todo))
    slot = {p.index: k for k, p in enumerate(todo)}
    running: dict = {}

    def rebalance() -> None:
        pts = list(running.values())
        for p, n in zip(pts, shares([works[p.index] for p in pts], cores)):
            table[slot[p.index]] = n

    pool = None
    clean = False
    # the sweep's stop request, as the workers read it (_SharedStop): a signal number,
    # negative for a stop without a new checkpoint
    asked = context.RawValue("i", 0)

    def ask_workers() -> None:
        if stop is not None and stop.signum:
            asked.value = -stop.signum if stop.urgent else stop.signum

    def kill_workers() -> None:
        # they ignore the stop signals (_init_worker); a killed point keeps its last
        # checkpoint and continues from it when the sweep is run again. Their locks:
        # no handler of theirs released them (a rerun would take them over; removed
        # here, nothing is left for it to explain)
        from ..guard import remove_dead_lock

        procs = list((getattr(pool, "_processes", None) or {}).values())
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.join(timeout=10.0)
        pids = {proc.pid for proc in procs}
        for p in todo:
            remove_dead_lock(p.path, pids)

    def terminate(urgent=False):
        # the hard stop (a second signal, or a sweep that hangs past stop_grace; the
        # loop below has ended late workers by then): the points still at work stop
        # without a new checkpoint, their workers are killed
        asked.value = -abs(stop.signum) if stop is not None and stop.signum else -1
        n = sum(1 for f in list(running) if not f.done())
        kill_workers()
        return (
            f"{n} running point{'s' if n != 1 else ''} stopped; run the same command again "
            f"to continue"
            if n
            else "the running points stopped at a checkpoint; run the same command again "
            "to continue"
        )

    abort = stop.on_abort(terminate) if stop is not None else None
    try:
        asked_at = None
        while pending or running:
            if stop:
                # the running points stop at their next safe point with a checkpoint;
                # the sweep ends when they have, or ends those that are late
                ask_workers()
                asked_at = asked_at or time.monotonic()
                from ..guard import grace_seconds

                late = time.monotonic() - asked_at > WORKER_GRACE * grace_seconds()
                if late:
                    kill_workers()
                if not running or late:
                    raise runner.Interrupted(stop.signum, None, None, "the sweep")
            if pool is None:
                pool = ProcessPoolExecutor(
                    max_workers=workers,
                    mp_context=context,
                    initializer=_init_worker,
                    initargs=(lines, table, os.getpid(), asked),
                )
            # At most one point per worker is handed out, so "started" is when a
            # point really starts and an interrupted sweep leaves nothing queued.
            while pending and len(running) < workers and not stop:
                p = pending.popleft()
                # asked before the submit: the worker then has the file to itself
                verb = "resumed" if _resumes(p, force) else "started"
                fut = pool.submit(
                    run_point,
                    p.config.to_toml(),
                    os.path.abspath(p.path),
                    force=force,
                    threads=threads_per_job(workers, cores),
                    command=command,
                    progress=log.prefix(p),
                    progress_every=progress_every,
                    share=slot[p.index],
                )
                running[fut] = p
                rebalance()
                log.start(p, verb)
            # woken now and then to see a stop request
            done, _ = wait(list(running), timeout=0.2, return_when=FIRST_COMPLETED)
            if lines is not None:
                _drain(lines, log.echo)
            broken = False
            for fut in done:
                p = running.pop(fut)
                if not pending:  # else the next point takes its cores (rebalanced there)
                    rebalance()
                try:
                    res = fut.result()
                except BrokenProcessPool:
                    broken = True
                    res = {
                        "status": "failed",
                        "path": p.path,
                        "wall_time": 0.0,
                        "error": "a worker process died (killed, out of memory or crashed)",
                    }
                except Exception as e:
                    res = {
                        "status": "failed",
                        "path": p.path,
                        "wall_time": 0.0,
                        "error": one_line(e, typed=True),
                    }
                res["path"] = p.path
                record(p, res)
            if broken:
                # A broken pool has terminated all its workers: the points still
                # running died with it. The rest go to a fresh pool.
                for p in list(running.values()):
                    record(
                        p,
                        {
                            "status": "failed",
                            "path": p.path,
                            "wall_time": 0.0,
                            "error": "its worker pool broke (another worker died)",
                        },
                    )
                running.clear()
                pool.shutdown(wait=False, cancel_futures=True)
                pool = None
        if stop:  # the last running points stopped with nothing pending
            raise runner.Interrupted(stop.signum, None, None, "the sweep")
        clean = True
    finally:
        if pool is not None:
            if not clean:
                # Interrupted, or failed: without this the interpreter's exit would
                # wait for running points to finish (none is left running after a
                # stop: each stopped at a checkpoint). (_processes is private, hence
                # the guard.)
                kill_workers()
            pool.shutdown(wait=clean, cancel_futures=True)
        if lines is not None:
            _drain(lines, log.echo)
            lines.close()
        if abort is not None:
            stop.forget(abort)


def _execute_dask(todo, jobs, scheduler, force, command, log, record) -> None:
    try:
        import logging

        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise SweepError(f"the dask executor needs dask.distributed; {_DASK_HINT}") from None

    cluster = None
    threads = 0
    try:
        if scheduler == "local":
            workers = _workers(jobs, len(todo), log)
            threads = threads_per_job(workers)
            # One single-threaded worker process per job: the parallelism inside a
            # run comes from numba's threads, not from dask's.
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout="30s")
    except ImportError as e:
        raise SweepError(
            f"the dask executor cannot start ({one_line(e, typed=True)}); {_DASK_HINT}"
        ) from None
    except (OSError, TimeoutError, ValueError) as e:
        if cluster is not None:
            cluster.close()
        raise SweepError(
            f"cannot connect to the dask scheduler {scheduler} ({one_line(e, typed=True)})"
        ) from None
    try:
        token = uuid.uuid4().hex[:8]
        futures = {}
        for p in todo:
            verb = "submitted to resume" if _resumes(p, force) else "submitted"
            # Absolute paths: workers need not share the client's working directory,
            # only its file system.
            fut = client.submit(
                run_point,
                p.config.to_toml(),
                os.path.abspath(p.path),
                force=force,
                threads=threads,
                command=command,
                pure=False,
                key=f"fibernet-{short_name(p.parameter)}-{p.index}-{token}",
            )
            futures[fut] = p
            # the scheduler decides when it starts
            log.start(p, verb)
        for fut in as_completed(list(futures)):
            p = futures[fut]
            try:
                res = fut.result()
            except Exception as e:
                res = {"status": "failed", "wall_time": 0.0, "error": one_line(e, typed=True)}
            res["path"] = p.path
            record(p, res)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
