"""Issue 11, data loss: one owner per output file, checkpoints that only resume their
own run, and a run that notices its file was damaged under it.

Each case here destroyed or hid a user's result on d9bb961 (the issue's reports):
a second ``fibernet resume`` on a live run truncated its file; a checkpoint copied
beside another file wrote into the file named inside it and renamed it over the
other. The moments are driven by pause points (``FIBERNET_PAUSE_AT``), never by
the clock.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import random
import shutil
import signal
import stat
import subprocess
import threading
import time

import h5py
import numba
import pytest

from fibernet import checkpoint, guard, kernels, ownership, runner
from fibernet.output import OutputError, is_complete, read
from helpers import (
    all_text,
    assert_one_line_error,
    assert_same_run,
    fibernet_process,
    invoke,
    lines_of,
    paused_process,
)


def digest(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def stopped_run(config, out, monkeypatch, k=5, **run_kw):
    """``out`` stopped at its k-th safe point with a checkpoint (in process)."""
    stop = runner.StopFlag()
    real = runner._Keeper.safe_point
    count = {"n": 0}

    def safe_point(self, sim, sink, stage_end):
        count["n"] += 1
        if count["n"] == k:
            stop.request(signal.SIGTERM)
        return real(self, sim, sink, stage_end)

    with monkeypatch.context() as m:
        m.setattr(runner._Keeper, "safe_point", safe_point)
        with pytest.raises(runner.Interrupted):
            runner.run(config, out, stop=stop, **run_kw)
    assert os.path.exists(checkpoint.path_for(out))


# --------------------------------------------------------------------------
# 1. a second process on a live run's file
# --------------------------------------------------------------------------


def test_a_second_process_is_refused_and_the_first_finishes_a_correct_file(kill_setup, tmp_path):
    out = tmp_path / "live.h5"
    proc, marker = paused_process(
        ["run", kill_setup["config"], "-o", out, "-q"], tmp_path, "compress@3:hold"
    )
    lock = guard.lock_path(out)
    record = open(lock).read()
    assert f'"pid": {proc.pid}' in record
    before = digest(out), digest(checkpoint.path_for(out))
    # what a requeued batch job, a second terminal or a careless script would do
    for args in (
        ["resume", out],
        ["run", kill_setup["config"], "-o", out, "--resume"],
        ["run", kill_setup["config"], "-o", out, "--overwrite"],
        # neither: the live run is said first, not its checkpoint's "use --resume"
        ["run", kill_setup["config"], "-o", out],
    ):
        line = assert_one_line_error(invoke(*args), 2, str(out), f"pid {proc.pid}")
        assert "being written by another fibernet process" in line and "--resume" not in line
    # the same from another process, as the issue ran it
    second = fibernet_process(["resume", out], tmp_path)
    _, err = second.communicate(timeout=240)
    assert second.returncode == 2 and len(lines_of(err)) == 1 and f"pid {proc.pid}" in err, err
    assert (digest(out), digest(checkpoint.path_for(out))) == before
    ins = invoke("inspect", out)
    assert ins.exit_code == 0 and f"being written now by pid {proc.pid}" in ins.stdout
    assert "resume with" not in ins.stdout  # it would be refused while the run goes on

    marker.unlink()
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    assert_same_run(kill_setup["ref"], out)
    assert sorted(os.listdir(tmp_path)) == ["live.h5"]  # no checkpoint, no lock left


def test_a_stale_lock_of_a_killed_run_is_taken_over(kill_setup, tmp_path):
    out = tmp_path / "stale.h5"
    proc, _ = paused_process(
        ["run", kill_setup["config"], "-o", out, "-q"], tmp_path, "compress@2:hold"
    )
    proc.kill()
    proc.wait(timeout=60)
    assert os.path.exists(guard.lock_path(out)) and guard.owner_of(out) is None
    res = invoke("resume", out, "-q")
    assert res.exit_code == 0, all_text(res)
    assert_same_run(kill_setup["ref"], out)
    assert not os.path.exists(guard.lock_path(out))


class _Killed(BaseException):
    """Stands for SIGKILL at one instant: no handler runs, nothing is cleaned up."""


@pytest.mark.parametrize("overwrite", [False, True])
def test_a_kill_while_the_file_is_made_leaves_no_truncated_output(
    overwrite, kill_setup, tmp_path, monkeypatch
):
    """Killed after HDF5 created the new file but before its skeleton was renamed into
    place (the moment a kill left a truncated OUT that neither resume nor run could
    open): OUT is not there (or is the old result, untouched), only the writer's own
    ``.OUT.XXXXXXXX.creating``; the next run removes that and writes the same file as
    an uninterrupted run."""
    from fibernet.config import load_config
    from fibernet.output import layout, writer

    out = tmp_path / "k.h5"
    if overwrite:
        shutil.copy(kill_setup["ref"], out)
        before = digest(out)
    with monkeypatch.context() as m:
        m.setattr(writer.os, "replace", lambda a, b: (_ for _ in ()).throw(_Killed()))
        with pytest.raises(_Killed):
            runner.run(load_config(kill_setup["config"]), out, overwrite=overwrite)
    left = [p for p in os.listdir(tmp_path) if p != "k.h5.lock"]
    if overwrite:
        assert digest(out) == before
        assert len(layout.creating_files(runner.partial_path(str(out)))) == 1, left
    else:
        assert not os.path.exists(out)
        (made,) = layout.creating_files(str(out))
        assert h5py.is_hdf5(made)  # the writer's own file, under its own name
    res = invoke(
        "run", kill_setup["config"], "-o", out, "-q", *(["--overwrite"] if overwrite else [])
    )
    assert res.exit_code == 0, all_text(res)
    assert_same_run(kill_setup["ref"], out)
    assert sorted(os.listdir(tmp_path)) == ["k.h5"]


def test_a_lock_file_fibernet_did_not_write_is_never_overwritten(kill_setup, tmp_path):
    out = tmp_path / "mine.h5"
    lock = guard.lock_path(out)
    with open(lock, "w") as fh:
        fh.write("my notes\n")
    assert_one_line_error(
        invoke("run", kill_setup["config"], "-o", out, "-q"), 2, "not a fibernet lock file"
    )
    assert open(lock).read() == "my notes\n" and not os.path.exists(out)


@pytest.mark.parametrize("link", ["symlink", "hardlink", "dangling"])
def test_a_link_at_a_name_the_run_writes_is_never_written_through(link, kill_setup, tmp_path):
    """The checkpoint was written to the fixed name OUT.ckpt.tmp, opened for writing:
    a symbolic or hard link there had the user's file overwritten, then removed; a
    link at OUT.lock had the lock's record written into its target, or a file made
    where a dangling one pointed (hostile trial). The checkpoint's name is now made
    exclusively, and a link at OUT.lock is refused."""
    precious = tmp_path / "thesis.txt"
    precious.write_text("my thesis notes\n")
    out = tmp_path / "r.h5"
    old_tmp = tmp_path / "r.h5.ckpt.tmp"  # the name the checkpoint was written under
    make = os.link if link == "hardlink" else os.symlink
    target = tmp_path / "elsewhere" if link == "dangling" else precious
    make(target, old_tmp)
    res = invoke("run", kill_setup["config"], "-o", out, "-q")
    assert res.exit_code == 0, all_text(res)
    assert_same_run(kill_setup["ref"], out)
    assert precious.read_text() == "my thesis notes\n" and not (tmp_path / "elsewhere").exists()
    assert os.path.lexists(old_tmp) and checkpoint.tmp_files(checkpoint.path_for(out)) == []
    os.remove(out)
    make(target, guard.lock_path(out))
    what = "has other names (hard links)" if link == "hardlink" else "is a symbolic link"
    assert_one_line_error(invoke("run", kill_setup["config"], "-o", out, "-q"), 2, what)
    assert precious.read_text() == "my thesis notes\n" and not (tmp_path / "elsewhere").exists()
    assert not out.exists()


def test_special_files_and_a_foreign_checkpoint_are_never_replaced(kill_setup, tmp_path):
    """--overwrite replaced a FIFO (or, as root, /dev/null's node) with a file, and a
    user's file at OUT.ckpt with the run's checkpoint, removed at its end; without
    --overwrite that file was called "a checkpoint of an unfinished run" (trial)."""
    fifo = tmp_path / "pipe.h5"
    os.mkfifo(fifo)
    for cmd in (["run", kill_setup["config"], "-o", fifo, "--overwrite", "-q"],
                ["export", kill_setup["ref"], "--format", "csv", "-o", fifo, "--overwrite"],
                ["plot", kill_setup["ref"], "-o", tmp_path / "p.png"]):  # fmt: skip
        if cmd[0] == "plot":
            os.mkfifo(cmd[-1])
            cmd += ["--overwrite"]
        res = invoke(*cmd)
        assert_one_line_error(res, 2, "is a FIFO, not a regular file")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and stat.S_ISFIFO(
        os.lstat(tmp_path / "p.png").st_mode
    )
    # a FIFO at OUT.lock, or at OUT.ckpt: the probes of their owner waited on them for
    # good (regression trial, review)
    os.mkfifo(guard.lock_path(tmp_path / "q.h5"))
    res = invoke("run", kill_setup["config"], "-o", tmp_path / "q.h5", "-q")
    assert_one_line_error(res, 2, "q.h5.lock is a FIFO, not a regular file")
    os.mkfifo(checkpoint.path_for(tmp_path / "c.h5"))
    res = invoke("run", kill_setup["config"], "-o", tmp_path / "c.h5", "-q")
    assert_one_line_error(res, 2, "c.h5.ckpt is not a fibernet checkpoint")
    out = tmp_path / "r.h5"
    notes = checkpoint.path_for(out)
    with open(notes, "w") as fh:
        fh.write("my notes\n")
    for extra in ([], ["--overwrite"], ["--resume"]):
        res = invoke("run", kill_setup["config"], "-o", out, "-q", *extra)
        assert_one_line_error(res, 2, "is not a fibernet checkpoint")
        assert "pickle" not in all_text(res)
    assert open(notes).read() == "my notes\n" and not out.exists()


def test_a_lock_of_another_host_without_flock_says_how_to_go_on(tmp_path, monkeypatch):
    """Where the file system has no flock, a lock left by a failed node refused every
    requeue as "being written ... wait for it to finish" (batch trial): the message now
    says that fibernet cannot tell, and what to remove."""
    import errno
    import json

    def no_flock(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(guard.fcntl, "flock", no_flock)
    out = tmp_path / "p.h5"
    record = {"format": "fibernet-lock", "host": "node17-not-here", "pid": 4242}
    with open(guard.lock_path(out), "w") as fh:
        fh.write(json.dumps(record) + "\n")
    with pytest.raises(guard.LockedError) as e:
        guard.OutputLock(out).acquire()
    msg = str(e.value)
    assert "pid 4242 on node17-not-here" in msg and "this file system has no flock" in msg
    assert msg.endswith(f"remove {guard.lock_path(out)} and run again")
    # the same record of this host's own dead process is taken over
    record.update(host=__import__("socket").gethostname(), pid=999_999_999)  # no such pid
    with open(guard.lock_path(out), "w") as fh:
        fh.write(json.dumps(record) + "\n")
    with guard.OutputLock(out):
        assert guard.lock_path(out)


def test_two_locks_in_one_process_exclude_each_other(tmp_path):
    out = tmp_path / "x.h5"
    with guard.OutputLock(out):
        with pytest.raises(guard.LockedError, match=f"pid {os.getpid()}"):
            guard.OutputLock(out).acquire()
        assert guard.owner_of(out).startswith(f"pid {os.getpid()}")
    assert guard.owner_of(out) is None and not os.path.exists(guard.lock_path(out))


def test_a_run_whose_file_is_damaged_under_it_does_not_exit_0(kill_setup, tmp_path):
    """A process that ignores the lock (an older fibernet, a script) truncates the file
    of a live run: the run must not report success; the checkpoint rebuilds it."""
    out = tmp_path / "hit.h5"
    proc, marker = paused_process(
        ["run", kill_setup["config"], "-o", out, "-q"], tmp_path, "compress@3:hold"
    )
    with open(out, "r+b") as fh:
        fh.truncate(0)  # what h5py.File(out, "w") did before it met HDF5's own lock
    marker.unlink()
    _, err = proc.communicate(timeout=240)
    assert proc.returncode != 0, err
    assert "Traceback" not in err
    assert os.path.exists(checkpoint.path_for(out))
    res = invoke("resume", out, "-q")
    assert res.exit_code == 0, all_text(res)
    assert_same_run(kill_setup["ref"], out)


def test_a_file_replaced_under_the_run_is_reported(kill_setup, tmp_path):
    out = tmp_path / "swapped.h5"
    proc, marker = paused_process(
        ["run", kill_setup["config"], "-o", out, "-q"], tmp_path, "compress@3:hold"
    )
    os.replace(shutil.copy(kill_setup["ref"], tmp_path / "other.h5"), out)
    marker.unlink()
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 2, err
    line = lines_of(err)[-1]
    assert "was damaged while this run wrote it" in line and "another run id" in line, line
    assert digest(out) == digest(kill_setup["ref"])  # the file put there is not touched


# --------------------------------------------------------------------------
# 2. a checkpoint resumes only its own output
# --------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["resume", "run --resume"])
def test_a_checkpoint_beside_another_file_is_refused(command, kill_setup, tmp_path, monkeypatch):
    from fibernet.config import load_config

    cfg = load_config(kill_setup["config"])
    a, b, c = tmp_path / "a.h5", tmp_path / "b.h5", tmp_path / "c.h5"
    stopped_run(cfg, a, monkeypatch)
    shutil.copy(kill_setup["ref"], b)  # a finished, unrelated result
    kept = {p: digest(p) for p in (a, b, checkpoint.path_for(a))}

    def call(out):
        args = (
            ["resume", out]
            if command == "resume"
            else ["run", kill_setup["config"], "-o", out, "--resume"]
        )
        return invoke(*args, "-q")

    # a complete file is complete, whatever lies beside it
    shutil.copy(checkpoint.path_for(a), checkpoint.path_for(b))
    res = call(b)
    assert res.exit_code == 0, all_text(res)
    # a checkpoint renamed beside a missing file is not another file's to write
    os.replace(checkpoint.path_for(b), checkpoint.path_for(c))
    assert_one_line_error(call(c), 2, "is the checkpoint of a.h5, not of c.h5")
    assert not os.path.exists(c)
    assert {p: digest(p) for p in kept} == kept

    # the same name, but another run's checkpoint (a copy from another directory)
    other = tmp_path / "elsewhere"
    other.mkdir()
    stopped_run(cfg.replace(seed=99), other / "a.h5", monkeypatch, k=4)
    os.remove(checkpoint.path_for(c))
    shutil.copy(checkpoint.path_for(other / "a.h5"), checkpoint.path_for(a))
    assert_one_line_error(call(a), 2, "belongs to another run")
    assert digest(a) == kept[a]


def test_an_overwrite_run_resumes_into_its_partial_file(kill_setup, tmp_path, monkeypatch):
    """``--overwrite`` keeps the old result until the new one ends: a kill in between
    resumes the new run (its checkpoint names the partial file, which carries its run
    id) instead of calling the old file complete."""
    from fibernet.config import load_config

    out = tmp_path / "o.h5"
    shutil.copy(kill_setup["ref"], out)
    cfg = load_config(kill_setup["config"]).replace(seed=5)
    stopped_run(cfg, out, monkeypatch, k=4, overwrite=True)
    assert digest(out) == digest(kill_setup["ref"])
    assert os.path.exists(ownership.partial_path(out))
    state, _ = ownership.resume_state(out)
    assert state == "checkpoint"
    # inspect says whose the checkpoint is: not the finished file's own run
    ins = invoke("inspect", out)
    assert ins.exit_code == 0 and "of another run, which replaces this finished one" in ins.stdout
    ref = tmp_path / "ref5.h5"
    runner.run(cfg, ref)
    runner.run(cfg, out, resume=True)
    assert_same_run(ref, out)
    assert not os.path.exists(ownership.partial_path(out))


# --------------------------------------------------------------------------
# 4. every phase answers a signal
# --------------------------------------------------------------------------


def test_every_compiled_entry_point_releases_the_gil():
    """A kernel that holds the GIL would keep the main thread, and with it the signal
    handlers of guard.supervise, from running until it returns (the n_t = 1e6 build
    ignored SIGTERM for minutes)."""
    import importlib
    import pkgutil

    found = []
    for mod in pkgutil.iter_modules(kernels.__path__):
        m = importlib.import_module(f"fibernet.kernels.{mod.name}")
        for name, obj in vars(m).items():
            if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.__module__ == m.__name__:
                if obj.targetoptions.get("inline", "never") == "always":
                    continue  # compiled into its callers only
                found.append((f"{mod.name}.{name}", obj.targetoptions.get("nogil", False)))
    assert len(found) > 10
    assert [n for n, nogil in found if not nogil] == []


def test_a_failed_read_leaves_h5py_usable_from_other_threads(tmp_path, kill_setup):
    """Reading a damaged file used to leave a suspended h5py iterator, holding h5py's
    global lock, in the error's traceback: the next run, in guard.supervise's worker
    thread, then waited for ever (found while making this change)."""
    blob = open(kill_setup["ref"], "rb").read()
    at = [i for i in range(len(blob)) if blob.startswith(b"OHDR", i)]
    bad = bytearray(blob)
    bad[at[len(at) // 2] + 12 : at[len(at) // 2] + 20] = b"\xa5" * 8
    path = tmp_path / "bad.h5"
    path.write_bytes(bytes(bad))
    try:
        read(path)
    except OutputError as e:
        err = e  # kept alive, as click keeps the error it reports
    else:
        pytest.skip("this damage happens to be readable with this HDF5")
    box = {}
    t = threading.Thread(target=lambda: box.setdefault("ok", h5py.is_hdf5(str(path))), daemon=True)
    t.start()
    t.join(60)
    assert not t.is_alive() and box["ok"], err


def test_sigterm_stops_a_process_sweep_and_its_workers(kill_setup, tmp_path):
    """Worker processes used to outlive a SIGTERM'd sweep and finish their points."""
    cfg = kill_setup["config"]
    d = tmp_path / "sw"
    args = ["sweep", "rate", cfg, "--values", "0.01,0.02", "--jobs", "2", "--out", d, "-q"]
    # held workers (inside a compiled kernel, as it were) never reach a safe point: the
    # hard stop waits WORKER_GRACE graces for them, then kills them (a grace of 0.1 s)
    quick = {"FIBERNET_STOP_GRACE": "0.1"}
    proc, marker = paused_process(args, tmp_path, "compress@3:hold", env=quick, count=2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "run the same command again" in lines_of(err)[-1] or "interrupted" in lines_of(err)[-1]
    # no worker holds a point any more: every lock is free
    points = [n for n in os.listdir(d) if n.startswith("rate-") and n.endswith(".h5")]
    assert len(points) == 2
    for name in points:
        assert guard.owner_of(d / name) is None, name
        # and no lock file is left behind by the workers the sweep stopped
        assert not os.path.lexists(guard.lock_path(d / name)), name
    marker.unlink()
    res = invoke(*args)
    assert res.exit_code == 0, all_text(res)
    assert all(is_complete(d / n) for n in points)


@pytest.mark.parametrize(
    "signum",
    [signal.SIGINT, signal.SIGTERM, signal.SIGHUP],
    ids=["ctrl-c", "scancel", "hangup"],  # SIGHUP killed the resource tracker: tracebacks
)
def test_a_signal_to_a_process_sweeps_group_stops_its_points_at_a_checkpoint(
    signum, kill_setup, tmp_path
):
    """Ctrl-C in a terminal, and a batch system's scancel, signal the whole process
    group. The workers died of it: the sweep said "Aborted!" and exited 1 (SIGINT) or
    reported its points as crashed (SIGTERM), and each point lost everything since its
    last periodic checkpoint. Now the sweep's process answers for its workers: each
    running point stops at its next safe point with a checkpoint, and the sweep exits
    128 + signal; run again, it finishes every point."""
    cfg = kill_setup["config"]
    d = tmp_path / "sw"
    args = ["sweep", "rate", cfg, "--values", "0.01,0.02", "--jobs", "2", "--out", d, "-q"]
    proc, _ = paused_process(args, tmp_path, "compress@3", count=2, start_new_session=True)
    os.killpg(proc.pid, signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err and "Aborted" not in err and "FAILED" not in err, err
    assert "resource_tracker" not in err, err
    name = signal.Signals(signum).name
    points = sorted(n for n in os.listdir(d) if n.startswith("rate-") and n.endswith(".h5"))
    assert len(points) == 2
    for n in points:
        c = checkpoint.load(checkpoint.path_for(d / n))
        assert c.meta["reason"] == f"stop ({name})", (n, c.meta["reason"])
        assert c.meta["sim"]["pos"]["phase"] == "compress"
        assert not os.path.lexists(guard.lock_path(d / n)), n
    (tmp_path / "fibernet-paused").unlink(missing_ok=True)
    res = invoke(*args)
    assert res.exit_code == 0, all_text(res)
    ref = tmp_path / "ref"
    assert invoke("sweep", "rate", cfg, "--values", "0.01,0.02", "--out", ref, "-q").exit_code == 0
    for n in points:
        assert_same_run(ref / n, d / n)


# --------------------------------------------------------------------------
# stress: kill at a random moment, resume, compare; once with a second process
# --------------------------------------------------------------------------


@pytest.mark.slow
def test_kills_at_random_moments_each_resume_bit_for_bit(kill_setup, tmp_path):
    rng = random.Random(11)
    phases = ["relax@2", "relax@4", "compress@1", "compress@4", "compress@8", "compress@12"]
    # an uninterrupted run in a process of its own: the same file, and how long a run
    # lasts here, so the kills below fall within one on any machine
    t0 = time.monotonic()
    whole = fibernet_process(
        ["run", kill_setup["config"], "-o", tmp_path / "whole.h5", "-q"], tmp_path
    )
    _, err = whole.communicate(timeout=240)
    lasts = time.monotonic() - t0
    assert whole.returncode == 0, err
    assert_same_run(kill_setup["ref"], tmp_path / "whole.h5")
    # even cycles: a kill at a random moment within a run; odd: at a random safe point
    for cycle in range(14):
        d = tmp_path / f"c{cycle}"
        d.mkdir()
        out = d / "s.h5"
        if cycle % 2:
            # at a safe point chosen at random (stage end, mid-stage, just after start)
            proc, marker = paused_process(
                ["run", kill_setup["config"], "-o", out, "-q"], d, rng.choice(phases) + ":hold"
            )
            if cycle == 7:
                second = fibernet_process(["resume", out], d)
                _, err = second.communicate(timeout=240)
                assert second.returncode == 2 and "being written" in err, err
        else:
            # anywhere at all: start-up, build, a kernel, an HDF5 write
            proc = fibernet_process(["run", kill_setup["config"], "-o", out, "-q"], d)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=rng.uniform(0.0, lasts))
        proc.kill()
        proc.wait(timeout=60)
        res = (
            invoke("resume", out, "-q")
            if os.path.exists(out) or os.path.exists(checkpoint.path_for(out))
            else invoke("run", kill_setup["config"], "-o", out, "-q")
        )
        assert res.exit_code == 0, (cycle, all_text(res))
        assert_same_run(kill_setup["ref"], out)


@pytest.mark.parametrize("fmt", ["csv", "xdmf"])
def test_sigterm_during_an_export_leaves_no_file(fmt, kill_setup, tmp_path):
    src = tmp_path / "src.h5"
    shutil.copy(kill_setup["ref"], src)
    before = digest(src)
    proc, _ = paused_process(["export", src, "--format", fmt], tmp_path, "export")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "export interrupted by SIGTERM; nothing was written" in lines_of(err)[-1]
    assert sorted(os.listdir(tmp_path)) == ["fibernet-paused", "src.h5"] or sorted(
        os.listdir(tmp_path)
    ) == ["src.h5"]
    assert digest(src) == before


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_stop_signal_during_a_plot_leaves_the_old_picture_and_no_other(signum, kill_setup,
                                                                          tmp_path):  # fmt: skip
    """SIGTERM or SIGHUP ended `fibernet plot` at once, its temporary picture left for
    good, and Ctrl-C was click's "Aborted!" with exit 1 (hostile trial)."""
    pytest.importorskip("matplotlib")
    old = tmp_path / "p.png"
    old.write_bytes(b"my old picture")
    args = ["plot", kill_setup["ref"], "-o", old, "--overwrite"]
    proc, _ = paused_process(args, tmp_path, "plot")
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    name = signal.Signals(signum).name
    assert proc.returncode == 128 + signum, err
    assert lines_of(err)[-1] == f"fibernet: interrupted by {name}" and "Traceback" not in err
    assert old.read_bytes() == b"my old picture"
    assert sorted(os.listdir(tmp_path)) in (["fibernet-paused", "p.png"], ["p.png"])


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_a_new_output_has_the_mode_the_umask_gives(umask, tmp_path):
    """The writer makes a new file under a private name (mkstemp: 0600) and renames it;
    the result must still be as readable as any file the user makes."""
    from fibernet.output import Writer

    old = os.umask(umask)
    try:
        w = Writer(tmp_path / "m.h5", config_toml="", seed=0, versions={}, creator_version="t")
        w.close()
    finally:
        os.umask(old)
    assert os.stat(tmp_path / "m.h5").st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_exports_and_pictures_have_the_mode_the_umask_gives(umask, quickstart_h5, tmp_path):
    """Exports and pictures are written under hidden names too, by libraries with their
    own modes (the gsd library makes its files 0640): each published file gets the mode
    of a file the user makes."""
    src = tmp_path / "q.h5"
    shutil.copy(quickstart_h5, src)
    commands = [["export", src, "--format", "csv"], ["export", src, "--format", "xdmf"]]
    try:
        import gsd  # noqa: F401

        commands.append(["export", src, "--format", "gsd"])
    except ImportError:
        pass
    try:
        import matplotlib  # noqa: F401

        commands.append(["plot", src, "-o", tmp_path / "q.png"])
    except ImportError:
        pass
    before = set(os.listdir(tmp_path))
    old = os.umask(umask)
    try:
        for args in commands:
            res = invoke(*args)
            assert res.exit_code == 0, all_text(res)
    finally:
        os.umask(old)
    made = set(os.listdir(tmp_path)) - before
    assert len(made) >= len(commands)
    for name in made:
        assert os.stat(tmp_path / name).st_mode & 0o777 == 0o666 & ~umask, name
