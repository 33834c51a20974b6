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
    assert compilation.note(1.0) == "compiling kernels, first run only, about 14 s"
    assert compilation.note(2.0) == "compiling kernels, first run only, about 30 s"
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
