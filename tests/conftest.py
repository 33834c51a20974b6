"""Shared fixtures (the helpers they use live in ``helpers.py``)."""

import os

# Before numba starts its OpenMP threads (here and in every subprocess a test starts):
# idle OpenMP threads sleep instead of spinning. On a busy 2-core machine (another
# test process, a sweep worker, pytest-xdist) spinning threads take the cores from the
# working ones and a 0.07 s test run takes 4-6 s. Results are the same bit for bit.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import pytest  # noqa: E402

from helpers import KILL_TOML, small_config  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def _step_loop_compiled():
    """The step's kernels compiled, or loaded from numba's cache, before the first test: no
    run a test starts (here or in a subprocess) meets a cold cache, so none prints the
    first run's "compiling kernels" line (fibernet.compilation), in any test order."""
    from fibernet import compilation
    from fibernet.engine import Simulation

    if compilation.step_loop_cold():
        _share_the_first_compilation(compilation)
    c = small_config()
    sim = Simulation(c)
    sim.advance(1, c.numerics.dt, c.compress.rate)


def _share_the_first_compilation(compilation, timeout=600.0):
    """Under pytest-xdist with a cold cache (CI): the first two workers split the step's
    kernels between them as a first run and its helper process do
    (fibernet.compilation), and every worker waits until both halves are in numba's
    cache, instead of each compiling it all.
    Waiting only saves time: past ``timeout`` a worker compiles what is missing."""
    import time

    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    mine = {"gw0": "topology", "gw1": "passes"}.get(worker)
    if not worker or int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) < 2:
        return
    if mine:
        compilation.compile_group(mine)
    t0 = time.monotonic()
    for group in ("topology", "passes"):
        for dispatcher, _ in compilation.signatures(group):
            while not compilation.cached(dispatcher) and time.monotonic() - t0 < timeout:
                time.sleep(0.2)


@pytest.fixture
def cfg():
    return small_config()


@pytest.fixture(scope="session")
def quickstart_h5(tmp_path_factory):
    """The real output of ``configs/quickstart.toml`` (run once per test session).

    Tests of external readers (ParaView via XDMF, MDAnalysis, pandas) open this file,
    so they check what a user of the quickstart actually gets.
    """
    from pathlib import Path

    from fibernet.config import load_config
    from fibernet.runner import run

    root = Path(__file__).resolve().parent.parent
    out = tmp_path_factory.mktemp("quickstart") / "quickstart.h5"
    run(load_config(root / "configs" / "quickstart.toml"), out)
    return out


@pytest.fixture(scope="session")
def kill_setup(tmp_path_factory):
    """The kill-test config and an uninterrupted run of it, made in this process."""
    from fibernet.config import load_config
    from fibernet.runner import run

    d = tmp_path_factory.mktemp("kill")
    cfg_path = d / "kill.toml"
    cfg_path.write_text(KILL_TOML)
    ref = d / "ref.h5"
    run(load_config(cfg_path), ref)
    return {"dir": d, "config": cfg_path, "ref": ref}
