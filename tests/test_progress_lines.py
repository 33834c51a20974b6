"""Progress without a terminal ("No silent minutes"): batch lines at the configured
cadence with a real ETA, a sweep's running points prefixed by ``[k/N] label:``, and
the summary's split of compile time from run time. Driven by a fake clock: nothing
here depends on the machine's speed."""

from __future__ import annotations

import io
import multiprocessing
import re
from types import SimpleNamespace

import pytest

from fibernet import progress, runner
from fibernet import sweep as sw
from fibernet.config import load_config
from fibernet.sweep import executors
from helpers import TINY, all_text, invoke, run_summary, write


class FakeClock:
    def __init__(self, t: float = 0.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def fake_sim(stage="relax", step=0):
    return SimpleNamespace(
        clock=SimpleNamespace(stage=stage, step=step, time=0.0),
        d_over_d0=1.0,
        net=SimpleNamespace(n_nodes=10, n_fibers=2),
        build_info=SimpleNamespace(D_c=0.1),
        config=None,
    )


PLAN = {"relax": 1000, "compress": 3000, "hold": 0}


def reporter(clock, every=30.0, **kw):
    rep = progress.Reporter("lines", every=every, clock=clock, **kw)
    return rep


def started(rep, sim, plan=PLAN):
    rep.start(sim)
    rep.plan = dict(plan)
    return rep


def test_batch_lines_at_the_configured_cadence():
    clock, lines = FakeClock(), []
    sim = fake_sim()
    rep = started(reporter(clock, every=30.0, echo=lines.append), sim)
    for t in (2, 10, 20, 32, 40, 61.5, 62, 90, 93):
        clock.t = t
        sim.clock.step += 100
        rep.progress(sim, sim.clock.step / 1000)
    # the first chunk's line, then one each 30 s after the last printed
    assert [line.split("]")[0] for line in lines] == ["[00:02", "[00:32", "[01:02", "[01:33"]
    assert all(" relax " in line and "d/d0=1.0000" in line for line in lines)


def test_a_sweeps_point_says_it_compiles_and_its_warnings(monkeypatch):
    """An array task's log showed 'started', then half a minute of silence while the
    kernels compiled, and no warning of the run's own (batch trial): a point's lines
    now carry both, with its prefix; still no start line."""
    from fibernet import compilation

    monkeypatch.setattr(
        compilation, "note", lambda s: "compiling kernels, first run only, about 9 s"
    )
    lines = []
    rep = started(reporter(FakeClock(), echo=lines.append, prefix="[2/4] n_t = 5: "), fake_sim())
    rep.warn("numerics.threads = 8 is more than the 1 threads numba may use here")
    assert lines == [
        "[2/4] n_t = 5: compiling kernels, first run only, about 9 s",
        "[2/4] n_t = 5: fibernet: warning: numerics.threads = 8 is more than the 1 threads "
        "numba may use here",
    ]
    monkeypatch.setattr(compilation, "note", lambda s: None)
    lines.clear()
    started(reporter(FakeClock(), echo=lines.append), fake_sim())
    assert lines == []


def test_the_log_mode_writes_to_its_stream_and_auto_is_log_without_a_terminal():
    clock, stream = FakeClock(), io.StringIO()
    sim = fake_sim()
    rep = progress.Reporter("auto", every=5.0, stream=stream, clock=clock)
    assert rep.mode == "log"
    rep.plan = dict(PLAN)
    rep.first = None
    clock.t = 1.0
    sim.clock.step = 200
    rep.progress(sim, 0.2)
    assert stream.getvalue().startswith("[00:01] relax  20.0% ")
    assert stream.getvalue().rstrip().endswith("ETA --:--")


def test_eta_from_the_planned_steps_done_per_wall_second():
    clock, lines = FakeClock(), []
    sim = fake_sim()
    rep = started(reporter(clock, every=1.0, echo=lines.append), sim)
    clock.t, sim.clock.step = 5.0, 100  # first chunk (compilation): no estimate yet
    rep.progress(sim, 0.1)
    assert lines[-1].endswith("ETA --:--")
    clock.t, sim.clock.step = 15.0, 600  # 500 steps in 10 s: 50 steps/s
    rep.progress(sim, 0.6)
    # left: 40% of relax's 1000 planned steps and compress's 3000 = 3400 steps, 68 s
    assert lines[-1].endswith("ETA 01:08"), lines[-1]
    sim.clock.stage = "compress"
    clock.t, sim.clock.step = 55.0, 2600  # relax settled at step 1000; compress 1600/3000
    rep.progress(sim, 1600 / 3000)
    # 2500 steps in 50 s since the first chunk: 1400 steps left take 28 s
    assert rep.eta("compress", 1600 / 3000, 2600, 55.0) == pytest.approx(28.0)
    assert lines[-1].endswith("ETA 00:28"), lines[-1]


def test_planned_steps_of_a_config():
    cfg = load_config(None).replace(**{"hold.t": 0.0})
    plan = progress.planned_steps(cfg)
    assert plan["relax"] == round(cfg.relax.t_max / cfg.numerics.dt)
    assert plan["compress"] > 0 and plan["hold"] == 0
    assert progress.planned_steps(None) == {}


def test_the_summary_separates_compile_time_from_run_time():
    clock = FakeClock(100.0)
    sim = fake_sim()
    rep = started(progress.Reporter("quiet", clock=clock), sim)
    clock.t, sim.clock.step = 108.0, 200
    rep.progress(sim, 0.2)
    clock.t = 130.5
    rep.finish(sim, {})
    assert rep.timing == (0.0, 8.0, 22.5)
    s = run_summary(wall_time=31.0)
    assert "wall time 31.0 s\n" in progress.format_summary(s) + "\n"
    text = progress.format_summary(dict(s, timing=rep.timing))
    assert "wall time 31.0 s (build: 0.0 s, compile and first steps: 8.0 s, run: 22.5 s)" in text


def test_the_summary_counts_the_build_and_a_resumes_earlier_pieces():
    clock = FakeClock(100.0)
    sim = fake_sim()
    rep = progress.Reporter("quiet", clock=clock)
    clock.t = 100.5  # the network built
    started(rep, sim)
    clock.t, sim.clock.step = 108.5, 200
    rep.progress(sim, 0.2)
    clock.t = 131.0
    rep.finish(sim, {})
    assert rep.timing == (0.5, 8.0, 22.5) and not rep.resumed
    text = progress.format_summary(dict(run_summary(wall_time=31.0), timing=rep.timing))
    assert "wall time 31.0 s (build: 0.5 s, compile and first steps: 8.0 s, run: 22.5 s)" in text
    # a resumed piece: its set-up is the resume, and the wall time's rest its earlier pieces
    resumed = dict(run_summary(wall_time=100.0), timing=(0.5, 8.0, 22.5), resumed=True)
    assert (
        "wall time 100.0 s (resume: 0.5 s, compile and first steps: 8.0 s, run: 22.5 s, "
        "earlier pieces to the checkpoint: 69.0 s)"
    ) in progress.format_summary(resumed)


class _Drive:
    """A stand-in for runner.run that drives the reporter it is given."""

    def __init__(self):
        self.every = []

    def __call__(self, config, path, *, reporter=None, resume=False, **kw):
        if resume:
            raise executors.ResumeError("no checkpoint")
        sim = fake_sim(step=0)
        sim.config = config
        if reporter is not None:
            self.every.append(reporter.every)
            reporter.start(sim)
            sim.clock.step = 200
            reporter.progress(sim, 0.2)
            reporter.finish(sim, {})
        return {"final_sigma_c": 0.5, "final_d_over_d0": 0.5}


@pytest.fixture
def plan(tmp_path):
    base = load_config(write(tmp_path / "base.toml", TINY))
    return sw.make_plan(base, "compress.rate", [0.1, 0.2], str(tmp_path / "out"))


def test_serial_sweep_prefixes_the_points_lines(plan, monkeypatch):
    drive = _Drive()
    monkeypatch.setattr(runner, "run", drive)
    lines = []
    results = sw.execute(plan, echo=lines.append, progress_every=7.0)
    assert all(r["status"] == "done" for r in results.values())
    assert drive.every == [7.0, 7.0]
    for k, p in enumerate(plan, 1):
        prefix = f"[{k}/2] {p.label}: "
        mine = [line for line in lines if line.startswith(prefix)]
        progress_lines = [line for line in mine if line[len(prefix) :].startswith("[")]
        assert len(progress_lines) == 1 and " relax  20.0% " in progress_lines[0], mine
        assert any("done in" in line and "compile and first steps:" in line for line in mine)


def test_quiet_sweep_points_print_no_progress(plan, monkeypatch):
    drive = _Drive()
    monkeypatch.setattr(runner, "run", drive)
    sw.execute(plan, echo=None)
    assert drive.every == []  # no reporter at all


def test_a_pool_workers_lines_reach_the_sweep_through_its_queue(plan, monkeypatch):
    # what a process-pool worker does, in this process: the initializer's queue
    drive = _Drive()
    monkeypatch.setattr(runner, "run", drive)
    monkeypatch.setattr(executors, "_QUEUE_ECHO", None)
    queue = multiprocessing.get_context("spawn").Queue()
    executors._init_worker(queue)
    p = plan[0]
    res = executors.run_point(p.config.to_toml(), p.path, progress="[1/2] x: ")
    assert res["status"] == "done"
    assert drive.every == [p.config.output.progress_every]
    got = []
    for _ in range(50):  # the queue's feeder thread delivers soon, not at once
        executors._drain(queue, got.append)
        if got:
            break
        import time

        time.sleep(0.05)
    assert len(got) == 1 and got[0].startswith("[1/2] x: [00:00] relax  20.0% ")


def test_run_quiet_with_progress_every_prints_nothing(tmp_path):
    cfg = write(tmp_path / "tiny.toml", TINY)
    result = invoke("run", cfg, "-o", tmp_path / "q.h5", "-q", "--progress-every", "0.001")
    assert result.exit_code == 0, all_text(result)
    assert all_text(result).strip() == ""


def test_run_prints_lines_and_the_split_summary(tmp_path):
    cfg = write(tmp_path / "tiny.toml", TINY)
    result = invoke("run", cfg, "-o", tmp_path / "r.h5", "--progress-every", "1000")
    text = all_text(result)
    assert result.exit_code == 0, text
    progress_lines = [line for line in text.splitlines() if line.startswith("[")]
    assert len(progress_lines) == 1, text  # the first chunk's, then none for 1000 s
    split = re.search(
        r"wall time ([\d.]+) s \(build: ([\d.]+) s, compile and first steps: ([\d.]+) s, "
        r"run: ([\d.]+) s\)",
        text,
    )
    assert split, text
    # the three parts are the command's whole wall time, to the summary's rounding
    wall, *parts = (float(x) for x in split.groups())
    assert abs(sum(parts) - wall) <= 0.25, text


def test_progress_every_must_be_positive(tmp_path):
    cfg = write(tmp_path / "tiny.toml", TINY)
    result = invoke("run", cfg, "-o", tmp_path / "z.h5", "--progress-every", "0")
    assert result.exit_code == 2
