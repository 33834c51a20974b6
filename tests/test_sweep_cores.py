"""A sweep keeps every core busy to its end (docs/batch.md, "Cores"): the longest
points start first, and the points still running take over the threads of the ones
that finished, between chunks of steps (which changes no bit of a result:
tests/test_engine.py::test_thread_count_does_not_change_results)."""

from __future__ import annotations

import numba
import pytest

from fibernet import sweep as sw
from fibernet.config import config_from_dict
from fibernet.sweep import executors
from helpers import TINY, assert_outlived_by_nothing, assert_same_run, tomllib


def tiny_plan(tmp_path, parameter="compress.rate", values=(0.2, 0.05, 0.1), threads=1):
    base = config_from_dict(tomllib.loads(TINY + f"threads = {threads}\n"))
    return sw.make_plan(base, parameter, list(values), str(tmp_path))


# --------------------------------------------------------------------------
# the policy
# --------------------------------------------------------------------------


WORKS = [[5.0], [1.0, 9.0], [3.0, 3.0, 1.0], [4.0, 2.0, 8.0, 1.0]]


# only the cases that occur: a pool never runs more points than cores
@pytest.mark.parametrize(
    "works, cores", [(w, c) for w in WORKS for c in (1, 2, 3, 7, 16) if len(w) <= c]
)
def test_shares_use_every_core_and_favour_the_most_work(works, cores):
    got = executors.shares(works, cores)
    assert sum(got) == cores
    assert min(got) >= 1
    assert max(got) - min(got) <= 1
    # a point with more work never has fewer threads than one with less
    for a in range(len(works)):
        for b in range(len(works)):
            if works[a] > works[b]:
                assert got[a] >= got[b]


def test_work_orders_a_rate_sweep_by_its_steps(tmp_path):
    plan = tiny_plan(tmp_path)
    work = {p.value: executors.work(p) for p in plan}
    # the same network size at each point: the work goes with the steps, more at a slower rate
    assert work[0.05] > work[0.1] > work[0.2] > 0


# --------------------------------------------------------------------------
# a point takes over cores between chunks
# --------------------------------------------------------------------------


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two numba threads")
def test_a_running_point_takes_the_threads_its_share_gives(tmp_path, monkeypatch):
    """In one process, deterministically: the point starts on 1 thread; its share
    grows to 2 at its first progress line (as when another point ends); it ends on 2
    threads with the same file as a point run on 1 thread throughout. Its config
    leaves the threads to the machine (numerics.threads = 0), as a sweep's do."""
    p = tiny_plan(tmp_path, values=(0.2,), threads=0)[0]
    table = [1, 1]
    monkeypatch.setattr(executors, "_SHARES", table)
    seen = []

    def echo(line):
        seen.append(numba.get_num_threads())
        table[0] = 2

    before = numba.get_num_threads()
    try:
        res = executors.run_point(
            p.config.to_toml(),
            p.path,
            threads=1,
            share=0,
            progress="",
            echo=echo,
            progress_every=1e-9,
        )
        assert res["status"] == "done", res
        assert seen[0] == 1 and res["threads"] == 2
        # the same point, its share fixed at 1: the same numbers, to the bit
        ref = str(tmp_path / "ref.h5")
        monkeypatch.setattr(executors, "_SHARES", [1])
        assert executors.run_point(p.config.to_toml(), ref, threads=1, share=0)["threads"] == 1
    finally:
        numba.set_num_threads(before)
    assert_same_run(ref, p.path)


def test_a_share_never_exceeds_the_configs_own_threads(monkeypatch):
    monkeypatch.setattr(executors, "_SHARES", [4])
    assert executors._share_reader(0, 2)() == 2
    assert executors._share_reader(0, 0)() == 4
    assert executors._share_reader(None, 0) is None


def test_a_process_sweep_starts_its_longest_point_first(tmp_path):
    plan = tiny_plan(tmp_path)
    lines = []
    res = sw.execute(plan, executor="process", jobs=1, echo=lines.append)
    assert all(r["status"] == "done" for r in res.values()), res
    started = [ln for ln in lines if "started" in ln]
    labels = [p.label + " " for p in sorted(plan, key=lambda p: p.value)]
    # one worker: the points start in the order of their work, the slowest rate first
    assert len(started) == 3
    for line, label in zip(started, labels):
        assert label in line, started


def test_a_first_sweep_compiles_once_before_its_workers(tmp_path, monkeypatch):
    from fibernet import compilation

    calls = []
    monkeypatch.setattr(compilation, "warm", lambda cores, say, stop: calls.append(cores))
    plan = tiny_plan(tmp_path, values=(0.1, 0.2))
    res = sw.execute(plan, executor="process", jobs=2)
    assert all(r["status"] == "done" for r in res.values()), res
    assert calls == [executors.available_cores()]


POOL_PARENT = """
import os, sys, time
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from fibernet.sweep import executors

if __name__ == "__main__":
    pool = ProcessPoolExecutor(
        1,
        mp_context=mp.get_context("spawn"),
        initializer=executors._init_worker,
        initargs=(None, None, os.getpid()),
    )
    print(pool.submit(os.getpid).result(), flush=True)
    time.sleep(600)
"""


def test_a_sweep_killed_with_minus_9_leaves_no_worker_behind(tmp_path):
    """Nothing in a sweep killed with -9 can stop its pool; the workers watch it."""
    import sys

    script = tmp_path / "parent.py"
    script.write_text(POOL_PARENT)
    assert_outlived_by_nothing([sys.executable, str(script)], "a pool worker")
