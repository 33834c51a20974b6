"""benchmarks/limits.py: its byte count of the step covers every array the step's passes
use, within the arrays' extents, and its triad computes what it times."""

import inspect
import re
import sys
from pathlib import Path

import numpy as np

from fibernet.engine import Simulation
from fibernet.kernels import step as K
from helpers import small_config

# benchmarks/limits.py, which imports benchmarks/step.py: not a package, so by its folder
sys.path.append(str(Path(__file__).resolve().parent.parent / "benchmarks"))
import limits  # noqa: E402


def _fields(kernel):
    """Record fields (``net.X``, ``ws.X``) a kernel's source reads."""
    return set(re.findall(r"\b(?:net|ws)\.(\w+)", inspect.getsource(kernel.py_func)))


def test_every_array_of_the_passes_is_counted_or_excused():
    used = _fields(K.fiber_step) | _fields(K.node_step)
    cfg = small_config()
    sim = Simulation(cfg)
    sim.advance(3, cfg.numerics.dt, cfg.compress.rate)
    rows = limits.step_bytes(sim)
    counted = {r[1] for r in rows}
    assert used - counted - set(limits.NOT_COUNTED) == set()
    assert counted & set(limits.NOT_COUNTED) == set()
    Z = sim.net.Z.astype(np.int64)
    for p, name, access, touched, nbytes in rows:
        assert 0 < touched <= nbytes, (p, name, access)
    # each slot's force and stiffness: one 32-byte store per slot
    (fw,) = [r[3] for r in rows if r[:3] == ("fibers", "fnode", "write")]
    assert fw == 32 * Z.sum()
    assert limits.footprint(rows) < sum(r[3] for r in rows)


def test_triad():
    a, b, c = limits.triad_arrays(24 * 4096)
    limits.triad(a, b, c, 0.5)
    assert np.array_equal(a, b + 0.5 * c)
    assert limits.bandwidth((a, b, c), repeats=1, min_time=0.001) > 0.0
