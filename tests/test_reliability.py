"""Reliability (docs/reliability.md): checkpoints and resume, signals, faults, full
disks, damaged files, fuzzed configs and topology, and a long soak.

Runs that are killed and resumed are compared with an uninterrupted run of the same
config, sample by sample and bit for bit (wall-clock time aside). The subprocess
tests stop the run at a named pause point (``FIBERNET_PAUSE_AT``, guard.pause_point)
before they signal or kill it, so the moment is the test's, never a race with the
clock, and nothing depends on the speed of the machine.
"""

from __future__ import annotations

import errno
import math
import os
import resource
import signal
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fibernet import checkpoint, engine, guard, ownership, runner
from fibernet.config import ConfigError, config_from_dict, load_config
from fibernet.network import InvariantError, Network
from fibernet.output import OutputError, is_complete, read
from helpers import (
    REPO,
    Capture,
    all_text,
    assert_one_line_error,
    assert_same_run,
    fibernet_process,
    invoke,
    lines_of,
    paused_process,
    resumed_from_each_safe_point,
    small_config,
    through_checkpoint,
    tomllib,
)

# A fast one for in-process runs; hold included so that every stage is resumed.
QUICK = dict(
    relax={"t_max": 2.0, "t_min": 1.0, "sample_dt": 0.5},
    compress={"rate": 0.2, "d_final": 0.6, "sample_dlnd": 0.1},
    hold={"t": 0.3, "sample_dt": 0.1},
    output={"snapshots": [0.8]},
)


@pytest.fixture(scope="module")
def quick_ref(tmp_path_factory):
    d = tmp_path_factory.mktemp("quick")
    cfg = small_config(**QUICK)
    ref = d / "ref.h5"
    runner.run(cfg, ref)
    return {"dir": d, "config": cfg, "ref": ref}


def write_toml(path: Path, cfg) -> Path:
    path.write_text(cfg.to_toml())
    return path


# --------------------------------------------------------------------------
# killed runs, resumed (subprocesses)
# --------------------------------------------------------------------------


def test_sigkill_mid_compression_then_resume_is_bitwise_identical(kill_setup, tmp_path):
    out = tmp_path / "killed.h5"
    proc, _ = paused_process(
        ["run", kill_setup["config"], "-o", out, "-q"], tmp_path, "compress@4:hold"
    )
    proc.kill()
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    c = checkpoint.load(checkpoint.path_for(out))  # the last one written before the kill
    # what was written so far stays readable: an unfinished run, part of the way
    data = read(out)
    assert data["complete"] is False and not is_complete(out)
    assert len(data["observables"]["stage"]["step"]) >= c.meta["out"]["samples"]
    ins = invoke("inspect", out)
    assert ins.exit_code == 0 and "INCOMPLETE" in ins.stdout and "fibernet resume" in ins.stdout

    res = invoke("resume", out, "-q")
    assert res.exit_code == 0, all_text(res)
    assert_same_run(kill_setup["ref"], out)
    assert not os.path.exists(checkpoint.path_for(out))
    resumes = read(out)["attrs"]["resumes"]
    assert len(resumes) == 1 and resumes[0]["at"] == c.where


@pytest.mark.parametrize("signum", [signal.SIGHUP, signal.SIGUSR1])
def test_sighup_and_sigusr1_stop_a_run_at_a_checkpoint(signum, kill_setup, tmp_path):
    """A closed terminal (SIGHUP) and SLURM's warning before the time limit
    (--signal=USR1@T) ended a run at once, its work since the last checkpoint lost
    (batch trial); they now stop it as SIGTERM does."""
    out = tmp_path / "r.h5"
    proc, _ = paused_process(["run", kill_setup["config"], "-o", out], tmp_path, "compress@2")
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    name = signal.Signals(signum).name
    assert proc.returncode == 128 + signum, err
    assert lines_of(err)[-1].startswith(f"fibernet: interrupted by {name} at step "), err
    c = checkpoint.load(checkpoint.path_for(out))
    assert c.meta["reason"] == f"stop ({name})" and c.meta["sim"]["pos"]["phase"] == "compress"
    res = invoke("resume", out, "-q")
    assert res.exit_code == 0, all_text(res)
    assert_same_run(kill_setup["ref"], out)


def test_a_run_started_with_sighup_ignored_keeps_going(kill_setup, tmp_path):
    """`nohup fibernet run ... &` ignores SIGHUP on purpose; answering it, as a run now
    answers SIGHUP, would stop the run the user kept going (a closed ssh session)."""
    out = tmp_path / "r.h5"

    def nohup():
        signal.signal(signal.SIGHUP, signal.SIG_IGN)

    proc, marker = paused_process(["run", kill_setup["config"], "-o", out, "-q"], tmp_path,
                                  "compress@2", preexec_fn=nohup)  # fmt: skip
    proc.send_signal(signal.SIGHUP)
    marker.unlink()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "SIGHUP" not in err
    assert_same_run(kill_setup["ref"], out)


@pytest.mark.parametrize("pause", ["compress@3", "compress@3:hold"], ids=["safe-point", "grace"])
def test_sigterm_checkpoints_and_exits_143_then_resume(pause, kill_setup, tmp_path):
    """The promise: SIGTERM ends the run with exit 143 and a checkpoint of the safe point
    named in the last line, whatever cadence wrote checkpoints before it. Before, the
    test sent the signal at a wall-clock moment and found the label of a periodic
    checkpoint written at the same safe point on a slow machine; now the run is
    paused at a known safe point when the signal comes. With ``:hold`` the run does
    not look at the stop request (as inside a long compiled chunk), and the hard stop
    after the grace period checkpoints the last safe point itself."""
    out = tmp_path / "termed.h5"
    proc, _ = paused_process(["run", kill_setup["config"], "-o", out], tmp_path, pause)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    last = lines_of(err)[-1]
    if pause.endswith(":hold"):
        assert "no safe point within 1 s" in last, last
    else:
        assert last.startswith("fibernet: interrupted by SIGTERM at step "), last
    assert f"resume with: fibernet resume {out}" in last
    c = checkpoint.load(checkpoint.path_for(out))
    assert c.meta["reason"] == "stop (SIGTERM)" and c.where in last
    assert c.meta["sim"]["pos"]["phase"] == "compress"
    assert not is_complete(out)
    assert not os.path.exists(guard.lock_path(out))

    # `run --resume` with the same config (and another checkpoint cadence) continues it
    res = invoke(
        "run",
        kill_setup["config"],
        "-o",
        out,
        "--resume",
        "-q",
        "--set",
        "output.checkpoint_every=30",
    )
    assert res.exit_code == 0, all_text(res)
    assert_same_run(kill_setup["ref"], out)
    # a second resume of a finished file does nothing
    again = invoke("resume", out)
    assert again.exit_code == 0 and "already complete" in all_text(again)


def test_second_signal_stops_at_once_and_keeps_the_last_checkpoint(kill_setup, tmp_path):
    """A run that cannot reach a safe point (paused with ``:hold``) gets SIGTERM, then a
    second one: it ends at once, without a new checkpoint; the earlier one resumes."""
    out = tmp_path / "twice.h5"
    proc, _ = paused_process(
        ["run", kill_setup["config"], "-o", out],
        tmp_path,
        "compress@3:hold",
        env={"FIBERNET_STOP_GRACE": "600"},
    )
    before = checkpoint.load(checkpoint.path_for(out))
    proc.send_signal(signal.SIGTERM)
    for line in proc.stderr:  # the first one has been handled when it says so
        if "SIGTERM received" in line:
            break
    else:
        pytest.fail("the first SIGTERM was not acknowledged")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    last = lines_of(err)[-1]
    assert "second SIGTERM" in last and f"fibernet resume {out}" in last, last
    c = checkpoint.load(checkpoint.path_for(out))
    assert c.where == before.where and c.meta["reason"] != "stop (SIGTERM)"
    assert not is_complete(out) and not os.path.exists(guard.lock_path(out))
    assert invoke("resume", out, "-q").exit_code == 0
    assert_same_run(kill_setup["ref"], out)


def test_sigterm_while_building_exits_143_and_leaves_nothing(kill_setup, tmp_path):
    """Issue 11.4: the build (a compiled contact search that never looks at the stop
    request, here a pause with ``:hold``) answers SIGTERM within the grace period:
    exit 143, no output, checkpoint or lock left; the plain rerun then works."""
    out = tmp_path / "built.h5"
    proc, marker = paused_process(["run", kill_setup["config"], "-o", out], tmp_path, "build:hold")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "nothing was written" in lines_of(err)[-1]
    marker.unlink()
    assert os.listdir(tmp_path) == []
    proc = fibernet_process(["run", kill_setup["config"], "-o", out, "-q"], tmp_path)
    assert proc.wait(timeout=240) == 0
    assert_same_run(kill_setup["ref"], out)


@pytest.mark.parametrize("every", ["0.05", "1000"], ids=["checkpoint-or-file", "file-first"])
def test_full_disk_keeps_the_previous_checkpoint(every, kill_setup, tmp_path):
    """A file size limit put on the running process makes every later write fail as
    on a full disk: the run stops with one line, the last checkpoint survives. With
    rare checkpoints the output file's next write is the one that fails."""
    out = tmp_path / "full.h5"

    def no_sigxfsz():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # write() fails with EFBIG instead

    proc, marker = paused_process(
        ["run", kill_setup["config"], "-o", out, "-q", "--set", f"output.checkpoint_every={every}"],
        tmp_path,
        "compress@4:hold",
        preexec_fn=no_sigxfsz,
    )
    c = checkpoint.load(checkpoint.path_for(out))
    limit = os.path.getsize(out) + 1024
    resource.prlimit(proc.pid, resource.RLIMIT_FSIZE, (limit, limit))
    marker.unlink()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err
    assert "Traceback" not in err
    line = lines_of(err)[-1]
    assert line.startswith("fibernet: error: ") and "File too large" in line, line
    assert f"resume with: fibernet resume {out}" in line
    kept = checkpoint.load(checkpoint.path_for(out))
    assert kept.meta["out"]["samples"] >= c.meta["out"]["samples"]
    assert checkpoint.tmp_files(checkpoint.path_for(out)) == []

    res = invoke("resume", out, "-q")
    assert res.exit_code == 0, all_text(res)
    assert_same_run(kill_setup["ref"], out)


# --------------------------------------------------------------------------
# resume from any safe point (in process)
# --------------------------------------------------------------------------


def stop_at(monkeypatch, k: int, stop: runner.StopFlag, signum=signal.SIGTERM) -> dict:
    """Make the k-th safe point from now request a stop (``control["at"]`` moves it)."""
    control = {"n": 0, "at": k}
    real = runner._Keeper.safe_point

    def safe_point(self, sim, sink, stage_end):
        control["n"] += 1
        if control["n"] == control["at"]:
            stop.request(signum)
        return real(self, sim, sink, stage_end)

    monkeypatch.setattr(runner._Keeper, "safe_point", safe_point)
    return control


def test_resume_from_every_safe_point_is_bitwise_identical(tmp_path, monkeypatch):
    """The state at each safe point, through a checkpoint file and back, runs on to
    exactly the samples, snapshots and final state of the run that never stopped."""
    monkeypatch.setattr(engine, "MAX_CHUNK", 4)  # many safe points between samples
    cfg = small_config(
        relax={"t_max": 0.6, "t_min": 0.3, "sample_dt": 0.2},
        compress={"rate": 0.4, "d_final": 0.7, "sample_dlnd": 0.1},
        hold={"t": 0.1, "sample_dt": 0.06},
        output={"snapshots": [0.8]},
    )
    sim = engine.Simulation(cfg)
    ref = Capture()
    final = sim.run(ref)
    assert len(ref.states) > 15
    phases = set()
    for meta, back in resumed_from_each_safe_point(cfg, ref, final, tmp_path / "s.ckpt"):
        for name in ("R", "fn", "fib_nodes", "Z", "fimg", "free_nodes", "meta", "edges"):
            assert np.array_equal(getattr(sim.net, name), getattr(back.net, name)), name
        assert (back.relaxed["nodes"], back.relax_time, back.relax_settled) == (
            sim.relaxed["nodes"],
            sim.relax_time,
            sim.relax_settled,
        )
        pos = meta["pos"]
        phases.add((pos["phase"], pos["done"] > 0))
    # stops at stage starts and inside every stage were among them
    assert {
        ("relax", True),
        ("compress", True),
        ("hold", True),
        ("compress", False),
        ("final", False),
    } <= phases


def test_interrupted_runs_resume_to_the_same_file(quick_ref, tmp_path, monkeypatch):
    cfg, ref = quick_ref["config"], quick_ref["ref"]
    stop = runner.StopFlag()
    control = stop_at(monkeypatch, 0, stop)
    for k in (2, 9):  # in relaxation, in compression
        out = tmp_path / f"stop{k}.h5"
        stop.signum = 0
        control.update(n=0, at=k)
        with pytest.raises(runner.Interrupted) as info:
            runner.run(cfg, out, stop=stop)
        assert info.value.signum == signal.SIGTERM
        assert info.value.checkpoint == checkpoint.path_for(out)
        assert not is_complete(out)
        control["at"] = -1  # no stop while resuming
        summary = runner.run(cfg, out, resume=True)
        assert summary["samples"] == read(ref)["attrs"]["samples"]
        assert_same_run(ref, out)
        assert not os.path.exists(checkpoint.path_for(out))


def test_checkpoint_round_trip_restores_every_array(quick_ref, tmp_path):
    cfg = quick_ref["config"]
    sim = engine.Simulation(cfg)
    sim.relax(engine.NullSink())
    sim.advance(7, cfg.numerics.dt, 0.0)
    meta, arrays = sim.state()
    back = through_checkpoint(cfg, meta, arrays, tmp_path / "s.ckpt")
    meta2, arrays2 = back.state()
    assert arrays.keys() == arrays2.keys()
    for k in arrays:
        assert arrays[k].dtype == arrays2[k].dtype and np.array_equal(arrays[k], arrays2[k]), k
    meta.pop("wall_elapsed"), meta2.pop("wall_elapsed")
    assert meta == meta2
    back.net.check()


def test_a_checkpoint_with_the_search_arrays_resumes_to_the_same_bits(quick_ref):
    """Checkpoints written before the search's probes and hits were left out
    (checkpoint.SEARCH_FIELDS) still resume, and every later step is the same: those
    arrays are rewritten before they are read in every topology pass."""
    cfg = quick_ref["config"]
    every = cfg.numerics.topology_every
    sim = engine.Simulation(cfg)
    sim.relax(engine.NullSink())
    sim.advance(every + 3, cfg.numerics.dt, 0.0)  # mid-way between two passes
    meta, arrays = sim.state()
    assert not set(checkpoint.SEARCH_FIELDS) & {k.partition("/")[2] for k in arrays}
    old = dict(arrays)
    for name in checkpoint.SEARCH_FIELDS:
        # as an older version saved them, with this run's own numbers
        old[f"ws/{name}"] = getattr(sim.ws, name).copy()
    runs = [engine.Simulation.from_state(cfg, meta, a) for a in (arrays, old)]
    for s in (sim, *runs):
        s.advance(3 * every, cfg.numerics.dt, cfg.compress.rate)
    ref = sim.state()[1]
    for back in runs:
        got = back.state()[1]
        assert got.keys() == ref.keys()
        for k in ref:
            assert np.array_equal(got[k], ref[k]), k


def test_every_workspace_array_is_saved_or_stated_as_not_saved():
    """Checkpoints save the workspace by an explicit list (checkpoint.WORKSPACE_FIELDS):
    an array added to the workspace must join it, or be stated as not saved."""
    ws = engine.Simulation(small_config()).ws
    held = {
        k
        for k, v in vars(ws).items()
        if isinstance(v, np.ndarray)
        or (isinstance(v, tuple) and v and all(isinstance(x, np.ndarray) for x in v))
    }
    assert held == set(checkpoint.WORKSPACE_FIELDS) | set(checkpoint.WORKSPACE_NOT_SAVED)


def test_resume_refuses_another_config(kill_setup, tmp_path, monkeypatch):
    cfg = load_config(kill_setup["config"])
    out = tmp_path / "r.h5"
    stop = runner.StopFlag()
    stop_at(monkeypatch, 3, stop)
    with pytest.raises(runner.Interrupted):
        runner.run(cfg, out, stop=stop)
    monkeypatch.undo()
    msg = assert_one_line_error(
        invoke("run", kill_setup["config"], "-o", out, "--resume", "--set", "compress.rate=0.03"),
        2,
        "compress.rate: 0.01 -> 0.03",
        str(out),
    )
    assert "only numerics.threads" in msg
    assert_one_line_error(invoke("resume", out, "--set", "model.F_y=0.2"), 2, "--set model.F_y")
    assert_one_line_error(invoke("run", kill_setup["config"], "-o", out), 2, "--resume")
    assert_one_line_error(
        invoke("run", kill_setup["config"], "-o", out, "--resume", "--overwrite"), 2, "exclude"
    )
    # cadence and threads may change
    res = invoke(
        "resume", out, "-q", "--set", "output.checkpoint_every=0", "--set", "numerics.threads=1"
    )
    assert res.exit_code == 0, all_text(res)
    assert_same_run(kill_setup["ref"], out)


def test_run_resume_starts_a_run_that_has_nothing_to_resume(quick_ref, tmp_path):
    cfg_path = write_toml(tmp_path / "q.toml", quick_ref["config"])
    out = tmp_path / "new.h5"
    res = invoke("run", cfg_path, "-o", out, "--resume", "-q")
    assert res.exit_code == 0, all_text(res)
    assert_same_run(quick_ref["ref"], out)
    assert_one_line_error(invoke("resume", tmp_path / "nothing.h5"), 2, "no such file")


def test_a_build_that_fails_leaves_no_file(quick_ref, tmp_path):
    """Issue 11.3: the network is built before the output exists. Before: the failed
    build left an empty unfinished early.h5 that blocked the rerun without --overwrite."""
    out = tmp_path / "early.h5"
    with pytest.raises(RuntimeError):
        with pytest.MonkeyPatch.context() as mp:

            def boom(*a, **k):
                raise RuntimeError("killed while building")

            mp.setattr(runner, "Simulation", boom)
            runner.run(quick_ref["config"], out)
    assert sorted(os.listdir(tmp_path)) == []  # no output, checkpoint or lock
    cfg_path = write_toml(tmp_path.parent / f"{tmp_path.name}.toml", quick_ref["config"])
    res = invoke("run", cfg_path, "-o", out, "-q")  # the plain rerun, no --overwrite
    assert res.exit_code == 0, all_text(res)
    assert_same_run(quick_ref["ref"], out)


def test_an_empty_failed_start_is_replaced_by_the_rerun(quick_ref, tmp_path):
    """A kill between the file's creation and its first checkpoint (a window of a few
    ms) leaves an unfinished file with no sample and no checkpoint: `run` without
    --overwrite and `resume` both start it again."""
    from fibernet.output import Writer

    cfg_path = write_toml(tmp_path / "q.toml", quick_ref["config"])
    for command in (["run", cfg_path, "-o"], ["resume"]):
        out = tmp_path / f"empty-{command[0]}.h5"
        Writer(
            out,
            config_toml=quick_ref["config"].to_toml(),
            seed=quick_ref["config"].seed,
            versions={},
            creator_version="0",
        ).close(complete=False)
        assert ownership.is_empty_start(str(out))
        res = invoke(*command, out, "-q")
        assert res.exit_code == 0, all_text(res)
        assert_same_run(quick_ref["ref"], out)
    # a file with samples is a result: never replaced without --overwrite
    res = invoke("run", cfg_path, "-o", tmp_path / "empty-run.h5", "-q")
    assert_one_line_error(res, 2, "exists", "--overwrite")


def test_checkpoint_name_too_long_is_refused_before_any_file(quick_ref, tmp_path):
    """Before: a name that fit but whose checkpoint's temporary did not failed at the first
    checkpoint, leaving an unfinished file behind."""
    limit = os.pathconf(tmp_path, "PC_NAME_MAX")
    out = tmp_path / ("x" * (limit - 3) + ".h5")  # fits; its checkpoint's temporary does not
    cfg_path = write_toml(tmp_path.parent / f"{tmp_path.name}-long.toml", quick_ref["config"])
    assert_one_line_error(invoke("run", cfg_path, "-o", out, "-q"), 2, "too long")
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------
# signals through the command line (in process)
# --------------------------------------------------------------------------


def signal_at_safe_point(monkeypatch, k, signums):
    count = {"n": 0}
    real = runner._Keeper.safe_point

    def safe_point(self, sim, sink, stage_end):
        count["n"] += 1
        if count["n"] == k:
            for s in signums:
                os.kill(os.getpid(), s)
        return real(self, sim, sink, stage_end)

    monkeypatch.setattr(runner._Keeper, "safe_point", safe_point)


def test_sigint_exits_130_with_a_checkpoint(quick_ref, tmp_path, monkeypatch):
    cfg_path = write_toml(tmp_path / "q.toml", quick_ref["config"])
    out = tmp_path / "int.h5"
    before = signal.getsignal(signal.SIGINT)
    signal_at_safe_point(monkeypatch, 6, [signal.SIGINT])
    res = invoke("run", cfg_path, "-o", out, "-q")
    assert signal.getsignal(signal.SIGINT) is before  # handlers are the CLI's only while it runs
    text = all_text(res)
    assert res.exit_code == 130, text
    assert "Traceback" not in text
    last = lines_of(text)[-1]
    assert last.startswith("fibernet: interrupted by SIGINT at step ")
    assert last.endswith(f"resume with: fibernet resume {out}")
    # the promise: a checkpoint of the safe point named in the message. The signal is
    # sent from the run's thread and handled in the main thread a moment later, so the
    # safe point it stops at may already have been checkpointed for its own reason
    # (a stage end): then that checkpoint is the stop's, under its first label
    c = checkpoint.load(checkpoint.path_for(out))
    assert c.where in last
    assert c.meta["reason"] in ("stop (SIGINT)", "end of relax", "end of compress", "periodic")
    monkeypatch.undo()
    assert invoke("resume", out, "-q").exit_code == 0
    assert_same_run(quick_ref["ref"], out)


# --------------------------------------------------------------------------
# faults: one line with step, t and d/d0, exit 1, the last good state checkpointed
# --------------------------------------------------------------------------


def _nonfinite(monkeypatch):
    calls = {"n": 0}
    real = engine.all_finite

    def all_finite(*a):
        calls["n"] += 1
        return False if calls["n"] == 8 else real(*a)

    monkeypatch.setattr(engine, "all_finite", all_finite)
    return "non-finite node position or fiber fraction"


def _memory(monkeypatch):
    calls = {"n": 0}
    real = Network.reserve

    def reserve(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 8:  # mid-run: the run asks 14 times (before each chunk)
            raise MemoryError()
        return real(self, *a, **k)

    monkeypatch.setattr(Network, "reserve", reserve)
    return "capacity growth failed"


def _invariant(monkeypatch):
    calls = {"n": 0}
    real = Network.check

    def check(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 6:
            raise InvariantError("free list does not match the dead node ids")
        return real(self, *a, **k)

    monkeypatch.setattr(Network, "check", check)
    return "broken invariant: free list does not match"


@pytest.mark.parametrize(
    "fault", [_nonfinite, _memory, _invariant], ids=["non-finite", "capacity", "invariant"]
)
def test_fault_stops_with_one_line_and_a_checkpoint_just_before(fault, tmp_path, monkeypatch):
    cfg = small_config(**QUICK, numerics={"dt": 0.02, "check_every": 10})
    cfg_path = write_toml(tmp_path / "f.toml", cfg)
    ref = tmp_path / "ref.h5"
    runner.run(cfg, ref)
    out = tmp_path / "fault.h5"
    what = fault(monkeypatch)
    res = invoke("run", cfg_path, "-o", out, "-q")
    line = assert_one_line_error(res, 1, "fibernet: run failed: step ", "t = ", "d/d0 = ", what)
    fault_step = int(line.split("step ")[1].split(",")[0])
    c = checkpoint.load(checkpoint.path_for(out))
    assert c.meta["reason"] == "before fault" and c.where in line
    assert 0 <= fault_step - c.meta["sim"]["clock"]["step"] <= engine.MAX_CHUNK
    assert not is_complete(out)
    # the checkpoint is the last good state: without the fault the run completes as it should
    monkeypatch.undo()
    assert invoke("resume", out, "-q").exit_code == 0
    assert_same_run(ref, out)


def test_check_every_does_not_change_results(quick_ref, tmp_path):
    out = tmp_path / "checked.h5"
    runner.run(quick_ref["config"].replace(**{"numerics.check_every": 1}), out)
    a, b = read(quick_ref["ref"]), read(out)
    for name in a["observables"]:
        if name != "wall_time":
            assert np.array_equal(a["observables"][name]["value"], b["observables"][name]["value"])


def test_write_failure_keeps_the_previous_checkpoint(quick_ref, tmp_path, monkeypatch):
    cfg_path = write_toml(tmp_path / "q.toml", quick_ref["config"])
    out = tmp_path / "enospc.h5"
    calls = {"n": 0}
    real = np.savez

    def savez(fh, **members):
        calls["n"] += 1
        if calls["n"] == 3:
            fh.write(b"PK\x03\x04 half a checkpoint")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fh, **members)

    monkeypatch.setattr(checkpoint.np, "savez", savez)
    line = assert_one_line_error(
        invoke("run", cfg_path, "-o", out, "-q"),
        2,
        "cannot write checkpoint (No space left on device)",
        "the previous checkpoint is kept",
        "fibernet resume",
    )
    assert str(checkpoint.path_for(out)) in line
    assert checkpoint.tmp_files(checkpoint.path_for(out)) == []
    c = checkpoint.load(checkpoint.path_for(out))  # the second one, whole
    assert c.meta["reason"] == "end of relax"
    monkeypatch.undo()
    assert invoke("resume", out, "-q").exit_code == 0
    assert_same_run(quick_ref["ref"], out)


def test_unwritable_output_is_reported_before_the_run(quick_ref, tmp_path):
    cfg_path = write_toml(tmp_path / "q.toml", quick_ref["config"])
    for target in (tmp_path / "no" / "dir" / "x.h5", Path("/proc/fibernet-test.h5")):
        t0 = time.monotonic()
        msg = assert_one_line_error(invoke("run", cfg_path, "-o", target, "-q"), 2, str(target))
        assert time.monotonic() - t0 < 5.0, msg  # refused before the network is built
        assert not os.path.exists(checkpoint.path_for(target))


# --------------------------------------------------------------------------
# damaged, truncated and foreign files
# --------------------------------------------------------------------------


def _chunk_ranges(path) -> np.ndarray:
    """Mask of the bytes that are chunk data (the rest is metadata)."""
    raw = np.zeros(os.path.getsize(path), bool)
    with h5py.File(path, "r") as f:

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and obj.chunks:
                for i in range(obj.id.get_num_chunks()):
                    ci = obj.id.get_chunk_info(i)
                    raw[ci.byte_offset : ci.byte_offset + ci.size] = True

        f.visititems(visit)
    return raw


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, np.ndarray):
        return (
            isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and np.array_equal(a, b, equal_nan=True)
        )
    return type(a) is type(b) and (
        a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))
    )


def test_damaged_output_reads_exactly_or_fails_cleanly(quick_ref, tmp_path):
    """A flipped byte anywhere (data, checksums, chunk index, object headers, the
    superblock) gives a one-line OutputError or exactly the original content, never
    silently different numbers."""
    src = quick_ref["ref"]
    good = read(src)
    blob = src.read_bytes()
    raw = _chunk_ranges(src)
    meta_offsets = np.nonzero(~raw)[0]
    data_offsets = np.nonzero(raw)[0]
    rng = np.random.default_rng(7)
    offsets = sorted(
        set(
            rng.choice(meta_offsets, 150, replace=False).tolist()
            + rng.choice(data_offsets, 30, replace=False).tolist()
            + list(range(0, 48, 3))
        )
    )
    errors = 0
    for off in offsets:
        bad = bytearray(blob)
        bad[off] ^= 0xFF
        path = tmp_path / "flip.h5"
        path.write_bytes(bytes(bad))
        try:
            data = read(path)
        except OutputError as e:
            assert "\n" not in str(e) and str(path) in str(e)
            errors += 1
            continue
        assert _same(good, data), f"byte {off} changed the content without an error"
    assert errors > len(offsets) // 3


@pytest.fixture(scope="module")
def bad_files(quick_ref, tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    blob = quick_ref["ref"].read_bytes()
    raw = _chunk_ranges(quick_ref["ref"])
    contents = {
        "cut0": b"",
        "cut8": blob[:8],
        "cut600": blob[:600],
        "cut-half": blob[: len(blob) // 2],
        "cut-end": blob[:-5],
        "random": np.random.default_rng(1).bytes(5000),
    }
    # inside an object header (after its "OHDR" signature) and inside a data chunk
    ohdr = [i for i in range(len(blob)) if blob.startswith(b"OHDR", i)]
    for name, off in (
        ("superblock", 20),
        ("metadata", ohdr[len(ohdr) // 2] + 12),
        ("data", int(np.nonzero(raw)[0][100])),
    ):
        bad = bytearray(blob)
        bad[off : off + 8] = b"\xa5" * 8
        contents[f"corrupt-{name}"] = bytes(bad)
    files = {"missing": d / "missing.h5"}
    for name, data in contents.items():
        files[name] = d / f"{name}.h5"
        files[name].write_bytes(data)
    files["foreign"] = d / "foreign.h5"
    with h5py.File(files["foreign"], "w") as f:
        f["x"] = np.arange(4)
    return files


@pytest.mark.parametrize(
    "kind",
    [
        "missing",
        "cut0",
        "cut8",
        "cut600",
        "cut-half",
        "cut-end",
        "corrupt-superblock",
        "corrupt-metadata",
        "corrupt-data",
        "random",
        "foreign",
    ],
)
def test_bad_file_gives_one_line_exit_2(kind, bad_files, tmp_path):
    path = bad_files[kind]
    assert_one_line_error(invoke("inspect", path), 2, str(path))
    assert_one_line_error(invoke("resume", path), 2, str(path))
    assert_one_line_error(invoke("plot", path, "-o", tmp_path / "p.png"), 2, str(path))
    if kind != "missing":
        cfg = tmp_path / "c.toml"
        cfg.write_text(small_config(**QUICK).to_toml())
        # the same file given to `run --resume` is refused, not silently replaced
        before = path.read_bytes()
        assert_one_line_error(invoke("run", cfg, "-o", path, "--resume", "-q"), 2, str(path))
        assert path.read_bytes() == before


def test_damaged_checkpoint_gives_one_line_exit_2(kill_setup, tmp_path, monkeypatch):
    out = tmp_path / "c.h5"
    stop = runner.StopFlag()
    stop_at(monkeypatch, 3, stop)
    with pytest.raises(runner.Interrupted):
        runner.run(load_config(kill_setup["config"]), out, stop=stop)
    monkeypatch.undo()
    cpath = Path(checkpoint.path_for(out))
    blob = cpath.read_bytes()
    for cut in (0, 10, len(blob) // 3, len(blob) - 30):
        cpath.write_bytes(blob[:cut])
        assert_one_line_error(invoke("resume", out), 2, str(cpath), "checkpoint")
        assert_one_line_error(invoke("inspect", cpath), 2, str(cpath))
    for off in (len(blob) // 5, len(blob) // 2, len(blob) - 200):
        bad = bytearray(blob)
        bad[off] ^= 0x5A
        cpath.write_bytes(bytes(bad))
        assert_one_line_error(invoke("resume", out), 2, str(cpath), "checkpoint")
    cpath.write_bytes(b"not a checkpoint at all")
    assert_one_line_error(invoke("resume", out), 2, str(cpath))
    cpath.write_bytes(blob)
    assert invoke("inspect", cpath).exit_code == 0
    assert invoke("resume", out, "-q").exit_code == 0
    assert_same_run(kill_setup["ref"], out)


def test_sweep_summary_of_damaged_point_is_clean(quick_ref, tmp_path):
    base = write_toml(tmp_path / "base.toml", quick_ref["config"])
    out = tmp_path / "sw"
    res = invoke("sweep", "length", base, "--values", "5", "--out", out, "-q")
    assert res.exit_code == 0, all_text(res)
    point = out / "n_t-5.h5"
    blob = point.read_bytes()
    point.write_bytes(blob[: len(blob) // 2])
    res = invoke("sweep", "summarize", out, "-q")
    text = all_text(res)
    assert res.exit_code == 1 and "Traceback" not in text
    assert all(line.startswith("fibernet: sweep: ") for line in lines_of(text)), text


def test_inspect_describes_a_finished_file(quick_ref):
    res = invoke("inspect", quick_ref["ref"])
    assert res.exit_code == 0, all_text(res)
    out = res.stdout
    assert "fibernet output, complete" in out
    assert "relax done" in out and "compress done" in out and "hold done" in out
    assert f"samples    : {read(quick_ref['ref'])['attrs']['samples']}," in out
    assert "snapshots  : 3 (relaxed, d=0.8, final)" in out
    assert "checkpoint : last at step" in out and "result     : sigma_c = " in out


# --------------------------------------------------------------------------
# sweeps continue unfinished points from their checkpoints
# --------------------------------------------------------------------------


def test_sweep_resumes_a_point_from_its_checkpoint(quick_ref, tmp_path, monkeypatch):
    from fibernet import sweep as sw

    base = write_toml(tmp_path / "base.toml", quick_ref["config"])
    clean, cut = tmp_path / "clean", tmp_path / "cut"
    assert invoke("sweep", "length", base, "--values", "4,5", "--out", clean, "-q").exit_code == 0
    plan = sw.make_plan(load_config(base), "network.n_t", [4.0, 5.0], str(cut), 1)
    os.makedirs(cut)
    stop = runner.StopFlag()
    stop_at(monkeypatch, 8, stop)
    with pytest.raises(runner.Interrupted):
        runner.run(plan[1].config, plan[1].path, overwrite=True, stop=stop)
    monkeypatch.undo()
    resumed = []
    real = runner._resume
    monkeypatch.setattr(runner, "_resume", lambda *a, **k: resumed.append(a[1]) or real(*a, **k))
    res = invoke("sweep", "length", base, "--values", "4,5", "--out", cut, "-q")
    assert res.exit_code == 0, all_text(res)
    assert resumed == [plan[1].path]
    for name in ("n_t-4.h5", "n_t-5.h5"):
        assert_same_run(clean / name, cut / name)
    assert (clean / "summary.csv").read_text() == (cut / "summary.csv").read_text()


# --------------------------------------------------------------------------
# property-based: configs from arbitrary TOML never raise anything but ConfigError
# --------------------------------------------------------------------------


_KEYS = [
    "seed",
    "box",
    "network",
    "model",
    "numerics",
    "relax",
    "compress",
    "hold",
    "output",
    "L",
    "n_t",
    "rate",
    "d_final",
    "dt",
    "F_y",
    "end_window",
    "snapshots",
    "threads",
    "check_every",
    "stretch",
    "yield_cap",
    "t_max",
    "t_min",
    "sample_dt",
    "x",
    "é",
    "1",
]
_SECTION_KEYS = {
    "box": ["L"],
    "network": ["n_t", "strand_density"],
    "model": ["k_e", "zeta", "F_y", "F_y_slide", "stretch", "end_window", "contact_cutoff", "k_b"],
    "numerics": ["dt", "n_min", "topology_every", "yield_cap", "threads", "check_every"],
    "relax": ["t_max", "t_min", "tol", "sample_dt"],
    "compress": ["rate", "d_final", "sample_dlnd"],
    "hold": ["t", "sample_dt"],
    "output": ["snapshots", "checkpoint_every", "progress_every"],
}
_numbers = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, 1, -1, 2**63 - 1, -(2**63), 2**64, 10**30]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-320, 5e-324, 1e308, -1e308, math.inf, -math.inf, math.nan, 0.5]),
)
_scalars = st.one_of(
    _numbers,
    st.booleans(),
    st.text(max_size=20),
    st.sampled_from(["paper", "hookean", "nan", "inf", ""]),
)
_values = st.recursive(
    _scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=6), st.dictionaries(st.sampled_from(_KEYS), inner, max_size=4)
    ),
    max_leaves=20,
)
_section = st.sampled_from(sorted(_SECTION_KEYS)).flatmap(
    lambda s: st.tuples(
        st.just(s),
        st.dictionaries(
            st.one_of(st.sampled_from(_SECTION_KEYS[s]), st.sampled_from(_KEYS)),
            _values,
            max_size=5,
        ),
    )
)
_documents = st.dictionaries(
    st.one_of(st.sampled_from(sorted(_SECTION_KEYS)), st.sampled_from(_KEYS)), _values, max_size=6
).flatmap(lambda top: st.lists(_section, max_size=4).map(lambda secs: {**top, **dict(secs)}))


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").isalnum() and k.isascii() else '"' + k.replace('"', '\\"') + '"'


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return (
            '"'
            + "".join(c if c.isprintable() and c not in '"\\' else f"\\u{ord(c):04x}" for c in v)
            + '"'
        )
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


def _toml_document(doc: dict) -> str:
    """TOML text of ``doc``: tables as [headers] (so deep ones nest), the rest inline."""
    lines = [
        f"{_toml_key(k)} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)
    ]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{_toml_key(k)}]")
            lines += [f"{_toml_key(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _load_or_config_error(path):
    try:
        cfg = load_config(path)
    except ConfigError as e:
        assert "\n" not in str(e) and str(path) in str(e)
        return None
    # a valid result is a usable config: it round-trips through TOML
    assert config_from_dict(tomllib.loads(cfg.to_toml())) == cfg
    return cfg


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(doc=_documents)
def test_generated_toml_gives_config_or_config_error(doc, tmp_path):
    path = tmp_path / "gen.toml"
    path.write_text(_toml_document(doc), encoding="utf-8")
    _load_or_config_error(path)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    text=st.one_of(
        st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))
    ),
    valid=st.booleans(),
)
def test_arbitrary_text_gives_config_or_config_error(text, valid, tmp_path):
    base = small_config().to_toml() if valid else ""
    path = tmp_path / "gen.toml"
    path.write_bytes((base + text).encode("utf-8", "surrogatepass"))
    _load_or_config_error(path)


@pytest.mark.parametrize(
    "text",
    [
        "[output]\nsnapshots = [" + ", ".join(["0.5"] * 200000) + "]\n",  # huge array
        "[box]\nL = [" + ", ".join(["1.0"] * 200000) + "]\n",
        "[" + ".".join(["t"] * 500) + "]\nx = 1\n",  # deep tables
        "x = " + "[" * 300 + "1" + "]" * 300 + "\n",  # deep arrays
        "seed = " + "9" * 5000 + "\n",  # huge integer
        "[box]\nL = 1e400\n",
        "[compress]\nrate = -inf\n",
        "[numerics]\ndt = nan\n",
        "[model]\nend_window = [nan, 1.5]\n",
        "[numerics]\nthreads = 1e3\n",
        "[relax]\nt_max = 1.7976931348623157e308\nt_min = 5e-324\n",
    ],
)
def test_extreme_documents(text, tmp_path):
    path = tmp_path / "x.toml"
    path.write_text(text)
    _load_or_config_error(path)


# --------------------------------------------------------------------------
# property-based: random removals and creations keep the invariants and n
# --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_network():
    from fibernet.build import build_network

    net, _ = build_network(
        small_config(box={"L": 5.0}, network={"n_t": 4.0}, compress={"d_final": 0.6})
    )
    net.reserve(spare_nodes=2 * net.n_fibers, z_headroom=8)
    return net


_ops = st.lists(
    st.one_of(
        st.tuples(st.just("remove"), st.floats(0, 1)),
        st.tuples(st.just("create"), st.floats(0, 1), st.floats(0, 1), st.floats(0.05, 0.95)),
        st.tuples(st.just("pass"), st.floats(0, 1), st.booleans(), st.floats(-1.5, 1.5)),
    ),
    min_size=1,
    max_size=40,
)


@settings(max_examples=60, deadline=None)
@given(ops=_ops)
def test_random_removals_and_creations_keep_invariants(small_network, ops):
    from fibernet.kernels import from_python
    from fibernet.kernels import topology as T
    from helpers import params_for, topology_pass

    net = small_network.copy()
    p = params_for(small_config())
    n_min = small_config().numerics.n_min
    total = float(net.fn[np.arange(net.z_capacity + 1)[None, :] <= net.Z[:, None]].sum())
    for op in ops:
        if net.spare_nodes < 2 * net.n_fibers or int(net.Z.max()) + 3 > net.z_capacity:
            net.reserve(spare_nodes=2 * net.n_fibers, z_headroom=8)
        if op[0] == "remove":
            alive = np.nonzero(net.node_alive)[0]
            if alive.size:
                i = int(alive[int(op[1] * (alive.size - 1))])
                from_python(T.remove_node)(net.arrays(), i)
        elif op[0] == "create":
            # a new slip-link joining two entries of two different fibers, each split at tau
            _, f_frac, g_frac, tau = op
            f = int(f_frac * (net.n_fibers - 1))
            g = int(g_frac * (net.n_fibers - 1))
            if f == g:
                continue
            jf, jg = int(tau * net.Z[f]), int((1 - tau) * net.Z[g])
            if min(net.fn[f, jf], net.fn[g, jg]) * min(tau, 1 - tau) < n_min:
                continue
            m = int(T.new_node(net.arrays()))
            net.R[m] = 0.5 * net.edges
            zero = np.zeros(3, np.int32)
            for h, j, side in ((f, jf, 0), (g, jg, 1)):
                n = net.fn[h, j]
                from_python(T.insert_slot)(
                    net.arrays(), h, j, m, tau * n, n - tau * n, net.fimg[h, j].copy(), zero, side
                )
        else:
            # move fiber fraction between a dangling end and its strand, then a real pass
            _, f_frac, right, dn = op
            f = int(f_frac * (net.n_fibers - 1))
            z = int(net.Z[f])
            if z >= 2:
                e, s = (z, z - 1) if right else (0, 1)
                dn = float(np.clip(dn, -(net.fn[f, e] - n_min), net.fn[f, s] - n_min))
                net.fn[f, e] += dn
                net.fn[f, s] -= dn
            topology_pass(net, p)
        net.check(n_min=0.0)
        sums = net.fiber_n_sum()
        np.testing.assert_allclose(sums, net.n_t, rtol=0, atol=1e-9)
        now = float(net.fn[np.arange(net.z_capacity + 1)[None, :] <= net.Z[:, None]].sum())
        assert now == pytest.approx(total, rel=1e-12)


# --------------------------------------------------------------------------
# soak: the paper's system with invariant checks on
# --------------------------------------------------------------------------


@pytest.mark.slow
def test_soak_paper_system_relax_and_compression_with_checks(tmp_path):
    cfg = load_config(
        REPO / "configs" / "paper.toml",
        [
            "compress.d_final=0.7",
            "compress.rate=0.1",
            "numerics.check_every=50",
            "output.checkpoint_every=30",
        ],
    )
    checks = {"n": 0}
    real = Network.check

    def counting(self, *a, **k):
        checks["n"] += 1
        return real(self, *a, **k)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Network, "check", counting)
        summary = runner.run(cfg, tmp_path / "soak.h5")
    steps = summary["steps"]
    assert checks["n"] >= steps // max(50, engine.MAX_CHUNK)
    data = read(tmp_path / "soak.h5")
    assert data["complete"] and abs(summary["final_d_over_d0"] - 0.7) < 1e-12
    assert np.all(np.isfinite(data["observables"]["sigma_c"]["value"]))
    assert sum(data["observables"]["removals"]["value"]) > 0
    assert sum(data["observables"]["creations"]["value"]) > 0
