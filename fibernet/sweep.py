"""Parameter sweeps over fiber length or press rate: plan, execute, summarize.

A sweep is a plan of :class:`Point` s, each a complete config (the base config with
the swept key and the seed changed) and the file it writes. Every executor (in
this process, a local process pool, a Dask cluster) runs a point through
:func:`run_point`, which calls :func:`fibernet.runner.run`, the path ``fibernet run``
takes, so a point's file is what ``fibernet run`` would have written for that config.

Files of one sweep live in one directory: one HDF5 file per point, ``sweep.json``
(what the sweep is, so that it can be summarized or plotted later from the
directory alone) and the summary (``summary.csv``, ``summary_stats.csv``,
``summary.h5``). The formats are described in ``docs/batch.md``.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import struct
import time
import uuid
import zlib
from collections import deque
from dataclasses import dataclass

import numpy as np

from . import __version__, runner
from .checkpoint import ResumeError
from .config import Config, ConfigError
from .errors import one_line
from .output import is_complete, read
from .vocabulary import OBSERVABLES, Stage

PARAMETERS = {"length": "network.n_t", "rate": "compress.rate"}
SHORT_NAMES = {"network.n_t": "n_t", "compress.rate": "rate"}

MANIFEST = "sweep.json"
SUMMARY_CSV = "summary.csv"
STATS_CSV = "summary_stats.csv"
SUMMARY_H5 = "summary.h5"

# the observables of the summary, interpolated to the d/d0 grid (their units are the
# registry's, fibernet.vocabulary)
SUMMARY_OBSERVABLES = ("sigma_c", "Z_mean", "nodes")
POINT_COLUMNS = ("parameter", "value", "seed", "d_over_d0", *SUMMARY_OBSERVABLES)
STATS_COLUMNS = ("parameter", "value", "d_over_d0", "n", "sigma_c_mean", "sigma_c_std",
                 "Z_mean_mean", "nodes_mean")

GRID_STEP = 0.05

_DASK_HINT = "install it with: pip install 'fibernet[dask]'"


class SweepError(Exception):
    """A problem with a sweep's inputs or directory; ``str(e)`` is one line."""



# --------------------------------------------------------------------------
# plan
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Point:
    """One run of a sweep. ``index`` is its place in the plan (the SLURM task id)."""

    index: int
    parameter: str
    value: float
    replica: int
    seed: int
    config: Config
    path: str

    @property
    def label(self) -> str:
        text = f"{SHORT_NAMES[self.parameter]} = {format_value(self.parameter, self.value)}"
        if os.path.basename(self.path).endswith(f"_r{self.replica}.h5"):
            text += f" replica {self.replica}"
        return text


def parse_values(text: str) -> list[float]:
    """``"3,5,10"`` -> ``[3.0, 5.0, 10.0]``; raises :class:`SweepError` on anything else."""
    items = [item.strip() for item in str(text).split(",")]
    if not any(items):
        raise SweepError("--values: expected a comma-separated list of numbers, got nothing")
    values: list[float] = []
    for item in items:
        if not item:
            raise SweepError(f"--values {text}: empty item")
        try:
            v = float(item)
        except ValueError:
            raise SweepError(f"--values {text}: {item!r} is not a number") from None
        if not math.isfinite(v):
            raise SweepError(f"--values {text}: {item!r} is not a finite number")
        if v in values:
            raise SweepError(f"--values {text}: {item} is given twice")
        values.append(v)
    return values


def format_value(parameter: str, value: float) -> str:
    """Shortest text that reads back as exactly ``value``: ``10``, ``2.5``, ``1e-02``.

    Rates take exponent form with as few digits as round-tripping needs, so
    distinct values always get distinct names, whatever else is in the sweep.
    """
    value = float(value)
    if parameter == "compress.rate":
        for digits in range(17):
            text = f"{value:.{digits}e}"
            if float(text) == value:
                return text
    text = repr(value)
    return text[:-2] if text.endswith(".0") else text


def point_filename(parameter: str, value: float, replica: int = 0, replicas: int = 1) -> str:
    stem = f"{SHORT_NAMES[parameter]}-{format_value(parameter, value)}"
    return f"{stem}_r{replica}.h5" if replicas > 1 else f"{stem}.h5"


def derive_seed(base_seed: int, parameter: str, value: float, replica: int) -> int:
    """Seed of one point, in [0, 2**32 - 1].

    A function of (base seed, parameter, value, replica) only, so a point keeps its
    seed when values are added, removed or reordered, and a rerun redoes the same run.
    """
    bits = struct.unpack("<Q", struct.pack("<d", float(value)))[0]
    entropy = [int(base_seed) & 0xFFFFFFFF, int(base_seed) >> 32, zlib.crc32(parameter.encode()),
               bits & 0xFFFFFFFF, bits >> 32, int(replica)]
    return int(np.random.SeedSequence(entropy).generate_state(1, np.uint32)[0])


def make_plan(base: Config, parameter: str, values, out_dir: str, replicas: int = 1) -> list[Point]:
    """Points in order: values as given, replicas of each value together."""
    if parameter not in SHORT_NAMES:
        raise SweepError(f"cannot sweep {parameter}; known: {', '.join(SHORT_NAMES)}")
    if replicas < 1:
        raise SweepError(f"--replicas: expected at least 1, got {replicas}")
    values = [float(v) for v in values]
    if len(set(values)) != len(values):
        raise SweepError("the same value is given twice")
    points: list[Point] = []
    for v in values:
        for r in range(replicas):
            seed = derive_seed(base.seed, parameter, v, r)
            try:
                cfg = base.replace(**{parameter: v, "seed": seed})
            except ConfigError as e:
                raise SweepError(f"{parameter} = {format_value(parameter, v)}: {e.message}") from None
            path = os.path.join(out_dir, point_filename(parameter, v, r, replicas))
            points.append(Point(len(points), parameter, v, r, seed, cfg, path))
    return points


def check_plan(plan: list[Point]) -> list[str]:
    """Every point through :func:`fibernet.limits.check` before anything is written.

    Raises :class:`SweepError` naming the first point refused (a point too big for this
    machine, a degenerate box at one n_t, a dt too long for one rate). Returns the
    points' warnings, each once: prefixed with its value, or with "every point" when
    all points share it; replicas of a value share theirs.
    """
    from . import limits

    found: dict[str, list[str]] = {}
    values = []
    for p in plan:
        try:
            notes = limits.check(p.config)
        except limits.LimitError as e:
            raise SweepError(f"point {p.index} ({p.label}): {e.key}: {e.message}") from None
        value = f"{SHORT_NAMES[p.parameter]} = {format_value(p.parameter, p.value)}"
        if value not in values:
            values.append(value)
        for note in notes:
            where = found.setdefault(note, [])
            if value not in where:
                where.append(value)
    return [f"{'every point' if len(where) == len(values) > 1 else ', '.join(where)}: {note}"
            for note, where in found.items()]


def write_manifest(plan: list[Point], out_dir: str, base: Config, replicas: int) -> str:
    """Record the sweep in ``out_dir/sweep.json`` (atomically: array tasks race on it)."""
    p0 = plan[0]
    doc = {
        "format": "fibernet-sweep",
        "format_version": 1,
        "fibernet": __version__,
        "parameter": p0.parameter,
        "values": list(dict.fromkeys(p.value for p in plan)),
        "replicas": replicas,
        "base_seed": base.seed,
        "base_config_toml": base.to_toml(),
        "points": [{"index": p.index, "value": p.value, "replica": p.replica, "seed": p.seed,
                    "file": os.path.basename(p.path)} for p in plan],
    }
    path = os.path.join(out_dir, MANIFEST)
    _write_atomic(path, json.dumps(doc, indent=1) + "\n")
    return path


def read_manifest(out_dir: str) -> dict:
    path = os.path.join(out_dir, MANIFEST)
    if os.path.isfile(out_dir):
        raise SweepError(f"{out_dir} is a file, not a sweep directory")
    if not os.path.isdir(out_dir):
        raise SweepError(f"{out_dir}: no such directory")
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except FileNotFoundError:
        raise SweepError(f"{out_dir}: not a sweep directory (no {MANIFEST})") from None
    except (OSError, ValueError) as e:
        raise SweepError(f"{path}: cannot read ({one_line(e, typed=True)})") from None
    if not isinstance(doc, dict) or doc.get("format") != "fibernet-sweep":
        raise SweepError(f"{path}: not a fibernet sweep manifest")
    return doc


def plan_from_directory(out_dir: str) -> list[Point]:
    """The plan a sweep directory was made with, rebuilt from its ``sweep.json``."""
    doc = read_manifest(out_dir)
    path = os.path.join(out_dir, MANIFEST)
    try:
        base = Config.from_toml(doc["base_config_toml"], path)
        plan = make_plan(base, doc["parameter"], doc["values"], out_dir, int(doc["replicas"]))
    except (KeyError, TypeError, ValueError, ConfigError) as e:
        raise SweepError(f"{path}: damaged sweep manifest ({one_line(e, typed=True)})") from None
    return plan


# --------------------------------------------------------------------------
# one point
# --------------------------------------------------------------------------


def point_status(config: Config, path: str) -> tuple[str, str]:
    """(state, detail): state is "missing", "incomplete", "complete" or "conflict".

    "conflict" is a finished file from another config (another base config or
    seed in the same directory): skipping it would pass off the wrong result and
    redoing it would destroy a result nobody asked to redo, so it needs ``--force``.
    """
    if not os.path.lexists(path):
        return "missing", ""
    if not is_complete(path):
        return "incomplete", ""
    try:
        stored = Config.from_toml(read(path)["config_toml"], path)
    except Exception:
        return "incomplete", ""
    # a file that differs from its point only in keys that do not change results
    # (threads, cadences: Config.changes) is still that point's result
    diff = list(config.changes(stored))
    if diff:
        return "conflict", (f"{path} was finished with a different config ({', '.join(diff[:3])}"
                            f"{', ...' if len(diff) > 3 else ''} differ); use --force to redo it "
                            f"or --out to choose another directory")
    return "complete", ""


def run_point(config_toml: str, path: str, *, force: bool = False, threads: int = 0,
              command: str = "", stop=None) -> dict:
    """Run one point unless its file is already complete; never raises for a failed run.

    The single entry point of every executor: it takes plain values (the resolved
    config as TOML text, the output path) so that it travels to a process pool or
    Dask worker unchanged. ``threads`` caps numba's threads for this run (0: as
    the config says). Returns ``{"status": "done" | "skipped" | "failed", ...}``.
    ``stop`` (a :class:`fibernet.guard.StopFlag`, in-process executors only) stops the
    point at its next safe point with a checkpoint: :class:`runner.Interrupted` is
    raised, not reported as a failure.
    """
    t0 = time.perf_counter()
    try:
        config = Config.from_toml(config_toml, "<sweep point>")
        if threads and (config.numerics.threads == 0 or config.numerics.threads > threads):
            config = config.replace(**{"numerics.threads": int(threads)})
        if os.path.isdir(path):
            return {"status": "failed", "path": path, "error": f"{path} is a directory",
                    "wall_time": time.perf_counter() - t0}
        state, detail = point_status(config, path)
        if state == "complete" and not force:
            return {"status": "skipped", "path": path, "wall_time": time.perf_counter() - t0}
        if state == "conflict" and not force:
            return {"status": "failed", "path": path, "error": detail,
                    "wall_time": time.perf_counter() - t0}
        # runner.run is looked up here, not imported by name, so that there is one
        # run path to replace in tests and no copy of it here. An unfinished point
        # continues from its checkpoint; one that cannot (none, damaged, another
        # config) starts over, as before checkpoints existed.
        summary = None
        if not force:
            try:
                summary = runner.run(config, path, overwrite=True, reporter=None, command=command,
                                     resume=True, stop=stop)
            except ResumeError:
                summary = None
        if summary is None:
            summary = runner.run(config, path, overwrite=True, reporter=None, command=command,
                                 stop=stop)
        import numba
        return {"status": "done", "path": path, "final_sigma_c": summary["final_sigma_c"],
                "final_d_over_d0": summary["final_d_over_d0"], "threads": numba.get_num_threads(),
                "pid": os.getpid(), "wall_time": time.perf_counter() - t0}
    except (runner.Interrupted, runner.Aborted):
        raise
    except Exception as e:
        return {"status": "failed", "path": path, "error": one_line(e, typed=True),
                "wall_time": time.perf_counter() - t0}


# --------------------------------------------------------------------------
# executors
# --------------------------------------------------------------------------


def available_cores() -> int:
    """Cores this process may use (the batch system's allocation where it sets one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def threads_per_job(jobs: int, cores: int | None = None) -> int:
    return max(1, (cores or available_cores()) // max(1, jobs))


class _Log:
    """Start and finish lines per point, for ``echo`` (None: silent)."""

    def __init__(self, total: int, echo=None):
        self.total = total
        self.echo = echo

    def _tag(self, p: Point) -> str:
        return f"[{p.index + 1}/{self.total}] {p.label}"

    def info(self, text: str) -> None:
        if self.echo:
            self.echo(text)

    def start(self, p: Point, verb: str = "started") -> None:
        self.info(f"{self._tag(p)} (seed {p.seed}): {verb} -> {p.path}")

    def finish(self, p: Point, res: dict) -> None:
        if res["status"] == "done":
            self.info(f"{self._tag(p)}: done in {res['wall_time']:.1f} s, "
                      f"sigma_c = {res['final_sigma_c']:.5g} at d/d0 = {res['final_d_over_d0']:.4g}")
        elif res["status"] == "skipped":
            self.info(f"{self._tag(p)}: skipped, {p.path} is complete")
        else:
            self.info(f"{self._tag(p)}: FAILED: {res['error']}")


def choose_executor(executor: str | None, jobs: int, scheduler: str | None) -> tuple[str, str | None]:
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


def execute(points: list[Point], *, executor: str = "serial", jobs: int = 1,
            scheduler: str | None = None, force: bool = False, command: str = "",
            echo=None, total: int | None = None, stop=None) -> dict[int, dict]:
    """Run ``points``; returns {point index: run_point result}. Never stops at a failure.

    ``stop`` (a :class:`fibernet.guard.StopFlag`) ends the sweep with
    :class:`runner.Interrupted`: a serial point checkpoints at its next safe point,
    process workers are terminated (their points continue from their last
    checkpoint when the sweep is run again).

    Complete files are skipped here already, so a finished sweep starts no workers.
    ``echo`` (a callable taking one line) gets the progress lines; ``total`` is the
    plan's size when ``points`` is part of it (a SLURM array task).
    """
    log = _Log(total or len(points), echo)
    results: dict[int, dict] = {}
    todo: list[Point] = []
    for p in points:
        state, detail = point_status(p.config, p.path)
        if force or state in ("missing", "incomplete"):
            todo.append(p)
            continue
        res = ({"status": "skipped", "path": p.path, "wall_time": 0.0} if state == "complete"
               else {"status": "failed", "path": p.path, "error": detail, "wall_time": 0.0})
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
            record(p, run_point(p.config.to_toml(), p.path, force=force, command=command,
                                stop=stop))
    elif executor == "process":
        _execute_processes(todo, jobs, force, command, log, record, stop)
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
        return runner.resume_state(p.path, p.config)[0] == "checkpoint"
    except Exception:  # ResumeError, or anything run_point will report as the point's failure
        return False


def _workers(jobs: int, n_points: int, log: _Log) -> int:
    cores = available_cores()
    if jobs > cores:
        log.info(f"--jobs {jobs} is more than the {cores} cores available: running {cores} at a time")
    return max(1, min(jobs, n_points, cores))


def _execute_processes(todo, jobs, force, command, log, record, stop=None) -> None:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    workers = _workers(jobs, len(todo), log)
    threads = threads_per_job(workers)
    # spawn, not fork: forking a process whose numba thread pool is running can
    # deadlock the child. Workers load the kernels from numba's on-disk cache.
    context = multiprocessing.get_context("spawn")
    pending = deque(todo)
    running: dict = {}
    pool = None
    clean = False

    def terminate(urgent=False):
        # SIGTERM ends a worker at once (it has no handler): its point keeps its last
        # checkpoint and continues from it when the sweep is run again
        n = 0
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.terminate()
            n += 1
        return f"{n} running point{'s' if n != 1 else ''} stopped; run the same command again " \
               f"to continue" if n else None

    abort = stop.on_abort(terminate) if stop is not None else None
    try:
        while pending or running:
            if stop:
                raise runner.Interrupted(stop.signum, None, None, "the sweep")
            if pool is None:
                pool = ProcessPoolExecutor(max_workers=workers, mp_context=context)
            # At most one point per worker is handed out, so "started" is when a
            # point really starts and an interrupted sweep leaves nothing queued.
            while pending and len(running) < workers:
                p = pending.popleft()
                # asked before the submit: the worker then has the file to itself
                verb = "resumed" if _resumes(p, force) else "started"
                running[pool.submit(run_point, p.config.to_toml(), os.path.abspath(p.path),
                                    force=force, threads=threads, command=command)] = p
                log.start(p, verb)
            # woken now and then to see a stop request
            done, _ = wait(list(running), timeout=0.2, return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                p = running.pop(fut)
                try:
                    res = fut.result()
                except BrokenProcessPool:
                    broken = True
                    res = {"status": "failed", "path": p.path, "wall_time": 0.0,
                           "error": "a worker process died (killed, out of memory or crashed)"}
                except Exception as e:
                    res = {"status": "failed", "path": p.path, "wall_time": 0.0,
                           "error": one_line(e, typed=True)}
                res["path"] = p.path
                record(p, res)
            if broken:
                # A broken pool has terminated all its workers: the points still
                # running died with it. The rest go to a fresh pool.
                for p in list(running.values()):
                    record(p, {"status": "failed", "path": p.path, "wall_time": 0.0,
                               "error": "its worker pool broke (another worker died)"})
                running.clear()
                pool.shutdown(wait=False, cancel_futures=True)
                pool = None
        clean = True
    finally:
        if pool is not None:
            if not clean:
                # Interrupted: without this the interpreter's exit would wait for
                # the running points to finish. Their files stay incomplete and
                # are redone by the next run.
                # (_processes is private, hence the guard.)
                terminate()
            pool.shutdown(wait=clean, cancel_futures=True)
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
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None,
                                   silence_logs=logging.ERROR)
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout="30s")
    except ImportError as e:
        raise SweepError(f"the dask executor cannot start ({one_line(e, typed=True)}); {_DASK_HINT}") from None
    except (OSError, TimeoutError, ValueError) as e:
        if cluster is not None:
            cluster.close()
        raise SweepError(f"cannot connect to the dask scheduler {scheduler} ({one_line(e, typed=True)})") from None
    try:
        token = uuid.uuid4().hex[:8]
        futures = {}
        for p in todo:
            verb = "submitted to resume" if _resumes(p, force) else "submitted"
            # Absolute paths: workers need not share the client's working directory,
            # only its file system.
            fut = client.submit(run_point, p.config.to_toml(), os.path.abspath(p.path), force=force,
                                threads=threads, command=command, pure=False,
                                key=f"fibernet-{SHORT_NAMES[p.parameter]}-{p.index}-{token}")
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


# --------------------------------------------------------------------------
# summary
# --------------------------------------------------------------------------


def grid(d_final: float) -> list[float]:
    """0.95, 0.90, ... down to the last value not below ``d_final``."""
    out = []
    k = 1
    while True:
        g = round(1.0 - GRID_STEP * k, 10)
        if g <= 0 or g < d_final - 1e-9:
            return out
        out.append(g)
        k += 1


def file_rows(data: dict, parameter: str) -> list[dict]:
    """Summary rows of one run read with :func:`fibernet.output.read`.

    Grid rows interpolate linearly in d/d0 between the compression stage's samples,
    preceded by the last relaxation sample, which is the state at d/d0 = 1. The
    last row is the run's last sample as it is (``at_end``): the end of
    compression, or of the hold stage when there is one.
    """
    cfg = Config.from_toml(data["config_toml"], "<stored config>")
    obs = data["observables"]
    stage = np.asarray(obs["stage"]["value"])
    d = np.asarray(obs["d_over_d0"]["value"], dtype=float)
    q = {name: np.asarray(obs[name]["value"], dtype=float) for name in SUMMARY_OBSERVABLES}
    comp = np.nonzero(stage == Stage.COMPRESS)[0]
    if comp.size == 0:
        raise SweepError("no compression-stage samples")
    relax = np.nonzero(stage == Stage.RELAX)[0]
    idx = np.concatenate([relax[-1:], comp])
    # np.interp wants increasing x; d/d0 falls during compression.
    x = d[idx][::-1]
    common = {"parameter": parameter, "value": float(cfg.get(parameter)), "seed": int(data["seed"])}
    rows = []
    for g in grid(cfg.compress.d_final):
        row = dict(common, d_over_d0=g, at_end=0)
        for name, y in q.items():
            row[name] = float(np.interp(g, x, y[idx][::-1]))
        rows.append(row)
    end = dict(common, d_over_d0=float(d[-1]), at_end=1)
    for name, y in q.items():
        end[name] = float(y[-1])
    rows.append(end)
    return rows


def collect(plan: list[Point]) -> tuple[list[dict], list[tuple[Point, str]]]:
    """(rows of every finished point, [(point, why it is left out)])."""
    rows: list[dict] = []
    problems: list[tuple[Point, str]] = []
    for p in plan:
        state, detail = point_status(p.config, p.path)
        if state != "complete":
            problems.append((p, detail or ("no file" if state == "missing" else "file incomplete")))
            continue
        try:
            point_rows = file_rows(read(p.path), p.parameter)
        except Exception as e:
            problems.append((p, f"cannot summarize {p.path} ({one_line(e, typed=True)})"))
            continue
        for row in point_rows:
            row["replica"] = p.replica
        rows.extend(point_rows)
    return rows, problems


def stats(rows: list[dict]) -> list[dict]:
    """Mean and spread over replicas, per value and grid row (the end rows apart)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        key = (r["parameter"], r["value"], r["at_end"], None if r["at_end"] else r["d_over_d0"])
        groups.setdefault(key, []).append(r)
    out = []
    for (parameter, value, at_end, _), members in groups.items():
        sig = np.array([m["sigma_c"] for m in members])
        out.append({
            "parameter": parameter, "value": value,
            "d_over_d0": float(np.mean([m["d_over_d0"] for m in members])),
            "n": len(members),
            "sigma_c_mean": float(sig.mean()),
            # sample standard deviation; undefined (NaN) for a single replica
            "sigma_c_std": float(sig.std(ddof=1)) if len(members) > 1 else float("nan"),
            "Z_mean_mean": float(np.mean([m["Z_mean"] for m in members])),
            "nodes_mean": float(np.mean([m["nodes"] for m in members])),
            "at_end": at_end,
        })
    return out


def _csv_text(rows: list[dict], columns) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([repr(r[c]) if isinstance(r[c], float) else r[c] for c in columns])
    return buf.getvalue()


def _write_atomic(path: str, text: str) -> None:
    tmp = f"{path}.{os.getpid()}.{uuid.uuid4().hex[:6]}.tmp"
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(text)
    os.replace(tmp, path)


def _unit(name: str) -> str:
    return OBSERVABLES[name].unit


_COLUMN_DOCS = {
    "parameter": ("", "swept config key"),
    "value": ("", "value of the swept key"),
    "seed": ("", "random seed of the run"),
    "replica": ("", "replica number of the value (0 when there is one replica)"),
    "d_over_d0": (_unit("d_over_d0"),
                  "compression ratio d/d0: the grid value, or the last sample's where at_end"),
    "at_end": ("", "1 for the run's last sample, 0 for an interpolated grid value"),
    "sigma_c": (_unit("sigma_c"), "compressive stress"),
    "Z_mean": (_unit("Z_mean"), "mean slip-links per fiber in the network"),
    "nodes": (_unit("nodes"), "number of slip-links (interpolated between samples)"),
    "n": ("", "number of replicas averaged"),
    "sigma_c_mean": (_unit("sigma_c"), "compressive stress, mean over replicas"),
    "sigma_c_std": (_unit("sigma_c"), "compressive stress, sample standard deviation over replicas"),
    "Z_mean_mean": (_unit("Z_mean"), "mean slip-links per fiber, mean over replicas"),
    "nodes_mean": (_unit("nodes"), "number of slip-links, mean over replicas"),
}


def _h5_table(group, rows: list[dict], columns) -> None:
    import h5py
    for c in columns:
        values = [r[c] for r in rows]
        if c == "parameter":
            ds = group.create_dataset(c, data=np.array(values, dtype=object),
                                      dtype=h5py.string_dtype(), shape=(len(values),))
        elif c in ("seed", "n", "replica", "at_end"):
            ds = group.create_dataset(c, data=np.array(values, dtype=np.int64), shape=(len(values),))
        else:
            ds = group.create_dataset(c, data=np.array(values, dtype=np.float64), shape=(len(values),))
        unit, description = _COLUMN_DOCS[c]
        ds.attrs["unit"] = unit
        ds.attrs["description"] = description


def write_summary(out_dir: str, plan: list[Point], rows: list[dict]) -> list[str]:
    """Write summary.csv, summary_stats.csv and summary.h5; returns their paths."""
    import h5py
    st = stats(rows)
    csv_path = os.path.join(out_dir, SUMMARY_CSV)
    stats_path = os.path.join(out_dir, STATS_CSV)
    h5_path = os.path.join(out_dir, SUMMARY_H5)
    _write_atomic(csv_path, _csv_text(rows, POINT_COLUMNS))
    _write_atomic(stats_path, _csv_text(st, STATS_COLUMNS))
    tmp = f"{h5_path}.{os.getpid()}.{uuid.uuid4().hex[:6]}.tmp"
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = "fibernet-sweep-summary"
        f.attrs["fibernet_version"] = __version__
        f.attrs["parameter"] = plan[0].parameter if plan else ""
        f.attrs["values"] = np.array(list(dict.fromkeys(p.value for p in plan)), dtype=np.float64)
        f.attrs["replicas"] = np.int64(max((p.replica for p in plan), default=0) + 1)
        f.attrs["points_planned"] = np.int64(len(plan))
        f.attrs["points_summarized"] = np.int64(len({(r["value"], r["replica"]) for r in rows}))
        f.attrs["grid_step"] = GRID_STEP
        f.attrs["description"] = ("points: one row per point, replica and d/d0 grid value plus the "
                                  "run's last sample (at_end = 1); stats: mean and spread over replicas")
        _h5_table(f.create_group("points"), rows, POINT_COLUMNS + ("replica", "at_end"))
        _h5_table(f.create_group("stats"), st, STATS_COLUMNS + ("at_end",))
    os.replace(tmp, h5_path)
    return [csv_path, stats_path, h5_path]


def summarize(plan: list[Point], out_dir: str) -> tuple[list[str], list[tuple[Point, str]]]:
    """Build the summary from the plan's finished files: (paths written, points left out)."""
    rows, problems = collect(plan)
    return write_summary(out_dir, plan, rows), problems
