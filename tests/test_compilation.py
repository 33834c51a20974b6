"""fibernet.compilation: a first run says it compiles, and only a first run does.

numba's cache is asked through a private attribute; these tests pin that down on a
small function of their own, in fresh processes with a cache of their own, so that a
numba release that moves it fails here and not silently in every first run."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import textwrap

import pytest

from fibernet import compilation
from fibernet.progress import Reporter
from helpers import assert_outlived_by_nothing

PROBE = """
import sys
sys.path.insert(0, {folder!r})
from fibernet.compilation import cached
import probe_kernel
print("before", cached(probe_kernel.f))
probe_kernel.f(1.0)
print("after", cached(probe_kernel.f))
"""


def _probe(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(folder=str(tmp_path))],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_cached_tells_an_empty_cache_from_a_filled_one(tmp_path):
    (tmp_path / "probe_kernel.py").write_text(
        textwrap.dedent(
            """
            from numba import njit

            @njit(cache=True)
            def f(x):
                return 2.0 * x + 1.0
            """
        )
    )
    # a fresh cache: not there before the first call, there after it
    assert _probe(tmp_path) == ["before", "False", "after", "True"]
    # the next process finds it before calling
    assert _probe(tmp_path) == ["before", "True", "after", "True"]


def test_the_note_scales_the_builds_compilation(monkeypatch):
    monkeypatch.setattr(compilation, "step_loop_cold", lambda: True)
    monkeypatch.setattr(compilation, "_HELPER", None)
    assert compilation.note(1.0) == "compiling kernels, first run only, about 9 s"  # 9.0
    assert compilation.note(2.0) == "compiling kernels, first run only, about 18 s"
    assert compilation.note(2.8) == "compiling kernels, first run only, about 25 s"  # 5 s steps
    # the build's kernels came from the cache: nothing to scale
    assert compilation.note(0.0).endswith(f"about {compilation.DEFAULT_SECONDS:.0f} s")
    monkeypatch.setattr(compilation, "step_loop_cold", lambda: False)
    assert compilation.note(1.0) is None


@pytest.mark.parametrize("mode", ["log", "bar"])
@pytest.mark.parametrize("cold", [True, False])
def test_a_run_says_it_compiles_before_its_first_steps(tiny_sim, monkeypatch, mode, cold):
    monkeypatch.setattr(compilation, "step_loop_cold", lambda: cold)
    stream = io.StringIO()
    Reporter(mode, stream=stream).start(tiny_sim)
    lines = stream.getvalue().splitlines()
    said = [ln for ln in lines if ln.startswith("compiling kernels, first run only, about ")]
    assert len(said) == (1 if cold else 0), lines
    if cold:  # after the network's line, where the wait begins
        assert lines.index(said[0]) > 0 and lines[0].startswith("built ")


@pytest.fixture(scope="module")
def tiny_sim():
    from fibernet.engine import Simulation
    from helpers import small_config

    return Simulation(small_config())


# --------------------------------------------------------------------------
# the helper process of a first run
# --------------------------------------------------------------------------


def test_the_helpers_signatures_are_the_ones_the_step_loop_compiles(tiny_sim):
    """What the helper and the run compile (compilation.signatures) is what the step
    loop and the samples then look up: the same numba signatures (else a first run
    compiles all twice). The step loop has run, so each callee's signatures are in this process or
    in numba's cache (where a step loop loaded from the cache found them)."""
    tiny_sim.advance(2, tiny_sim.config.numerics.dt, tiny_sim.config.compress.rate)
    tiny_sim.sample()

    def known(dispatcher):
        cached = dispatcher._cache._cache_file._load_index()
        return set(dispatcher.signatures) | {key[0] for key in cached}

    from numba.core.types import Literal

    for group in compilation.GROUPS:
        for dispatcher, sig in compilation.signatures(group):
            name = dispatcher.py_func.__name__
            assert sig in known(dispatcher), (group, name)
            # a constant True/False passed inside the step loop would be typed as a
            # literal and compiled apart from the helper's (and once per value)
            for other in known(dispatcher):
                assert not any(isinstance(t, Literal) for t in other), (name, other)


RUN_IN_EVERY_MODE = """
import numpy as np
from fibernet import compilation
from fibernet.engine import Simulation
from fibernet.kernels import forces, step, topology
from helpers import small_config

cfg = small_config(compress={"mode": "force", "sigma": 0.5, "rate": 0.2, "d_final": 0.5})
sim = Simulation(cfg)
dt = cfg.numerics.dt
sim.advance(12, dt, 0.0)
sim.advance(12, dt, 0.1)
sim.advance(12, dt, 0.0, speed=0.01)
sim.advance(12, dt, 0.0, drive=sim.force_drive(0.0))
sim.sample()
listed = {d: s for g in compilation.GROUPS for d, s in compilation.signatures(g)}
for d in (step.fiber_step, step.node_step, step._total, forces.fiber_images,
          forces.fiber_columns, forces.compute_forces, topology.topology_pass):
    print(d.py_func.__name__, d.signatures == [listed[d]])
"""


def test_a_run_compiles_only_the_signatures_listed():
    """The kernels the step loop (Python) and a sample call, in a fresh process,
    relaxing and pressing in every press mode: each is compiled or loaded for one
    signature, the one compilation.signatures gives the helper and the run (a second
    one would compile the kernel again on every first run)."""
    folder = os.path.dirname(__file__)
    out = subprocess.run(
        [sys.executable, "-c", f"import sys; sys.path.insert(0, {folder!r})\n" + RUN_IN_EVERY_MODE],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    rows = [line.split() for line in out.stdout.splitlines()]
    assert len(rows) == 7 and all(ok == "True" for _, ok in rows), out.stdout


def _helper(monkeypatch, code):
    proc = subprocess.Popen([sys.executable, "-c", code])
    monkeypatch.setattr(compilation, "_HELPER", proc)
    return proc


def test_a_failed_helper_costs_the_run_nothing(monkeypatch):
    calls = []
    monkeypatch.setattr(compilation, "compile_group", calls.append)
    proc = _helper(monkeypatch, "import sys; sys.exit(3)")
    compilation.before_first_steps()
    assert calls == ["passes"] and proc.returncode == 3
    assert compilation._HELPER is None
    compilation.before_first_steps()  # nothing left to wait for
    assert calls == ["passes"]


def test_a_run_stopped_while_compiling_leaves_no_helper(monkeypatch):
    """Ctrl-C in the run's own compilation: the helper is killed, not left running."""

    def interrupted(group):
        raise KeyboardInterrupt

    monkeypatch.setattr(compilation, "compile_group", interrupted)
    proc = _helper(monkeypatch, "import time; time.sleep(600)")
    with pytest.raises(KeyboardInterrupt):
        compilation.before_first_steps()
    assert proc.poll() is not None and compilation._HELPER is None


@pytest.mark.parametrize(
    "cores,cold,env,started",
    [
        (2, True, None, True),
        (1, True, None, False),
        (2, False, None, False),
        (2, True, "0", False),
    ],
)
def test_a_helper_only_for_a_first_run_on_more_than_one_core(
    monkeypatch, cores, cold, env, started
):
    monkeypatch.setattr(compilation, "step_loop_cold", lambda: cold)
    if env is not None:
        monkeypatch.setenv("FIBERNET_COMPILE_HELPER", env)
    monkeypatch.setattr(compilation, "_HELPER", None)
    made = []
    monkeypatch.setattr(
        compilation.subprocess, "Popen", lambda *a, **k: made.append(a[0]) or _FakeProc()
    )
    assert compilation.start_helper(cores) is started
    assert made == ([[sys.executable, "-m", "fibernet.compilation", "topology"]] if started else [])
    monkeypatch.setattr(compilation, "_HELPER", None)


class _FakeProc:
    def poll(self):
        return 0


def test_a_hung_helper_is_given_up(monkeypatch):
    monkeypatch.setattr(compilation, "compile_group", lambda group: None)
    monkeypatch.setattr(compilation, "HELPER_TIMEOUT", 0.5)
    proc = _helper(monkeypatch, "import time; time.sleep(600)")
    compilation.before_first_steps()
    assert proc.poll() is not None and compilation._HELPER is None


def test_a_hard_stop_kills_the_helper(monkeypatch):
    """A hard stop ends the run with os._exit, which skips the exit handlers: the run
    registers the helper's kill as one of the stop's abort actions."""
    from fibernet import runner
    from fibernet.guard import StopFlag

    proc = _helper(monkeypatch, "import time; time.sleep(600)")
    monkeypatch.setattr(compilation, "start_helper", lambda cores: True)
    stop = StopFlag()
    runner._start_helper(stop)
    stop.abort(urgent=True)
    assert proc.wait(timeout=60) is not None


def test_the_helper_ends_when_its_run_is_killed(tmp_path):
    """The run killed with -9 cannot stop its helper: the helper watches its parent."""
    code = (
        "import subprocess, sys, time\n"
        "import os\n"
        "p = subprocess.Popen([sys.executable, '-c', "
        "'from fibernet import guard; import time; "
        "guard.exit_with_parent(%d); time.sleep(600)' % os.getpid()])\n"
        "print(p.pid, flush=True)\n"
        "time.sleep(600)\n"
    )
    assert_outlived_by_nothing([sys.executable, "-c", code], "the compile helper")
