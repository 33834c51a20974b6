"""Does numbering the node ids in fiber order again speed the passes?

    python benchmarks/renumber.py L      (e.g. 16 or 64)

The build numbers the slip-links in the order of the fibers (``build.assemble``); nodes
made later take free ids or ids past the high-water mark, so the order decays as the
network changes. After 30 steps of compression (3 topology passes) of the paper system
in an L^3 box, this copies the network with its live nodes renumbered in fiber order
(the engine does not do this) and times the fiber and node passes on both,
alternately, best of 3 x 20 calls, in ns per live node, on 1 and 2 threads. The ratio
between the two rows of one run is what compares across machines.
"""

import sys
import time

import numba
import numpy as np

from fibernet.config import load_config
from fibernet.engine import Simulation
from fibernet.kernels.forces import fiber_columns
from fibernet.kernels.state import FREE, USED
from fibernet.kernels.step import fiber_step, node_step
from fibernet.kernels.workspace import Workspace


def renumbered(net):
    """A copy of ``net`` whose live node ids run 0..N-1 in order of first appearance
    along the fibers (fiber 0's slots first), the free list empty above them."""
    out = net.copy()
    new_of = np.full(net.R.shape[0], -1, np.int64)
    k = 0
    for f in range(net.Z.shape[0]):
        for s in range(net.Z[f]):
            i = net.fib_nodes[f, s]
            if new_of[i] < 0:
                new_of[i] = k
                k += 1
    alive = np.flatnonzero(net.node_alive[: int(net.meta[USED])])
    assert (new_of[alive] >= 0).all() and k == alive.size
    old = np.empty(k, np.int64)
    old[new_of[alive]] = alive
    for name in ("R", "node_fib", "node_slot", "node_tag"):
        src, dst = getattr(net, name), getattr(out, name)
        dst[:k] = src[old]
        dst[k:] = -1 if src.dtype.kind in "iu" else 0
    out.node_alive[:] = False
    out.node_alive[:k] = True
    for f in range(net.Z.shape[0]):
        z = net.Z[f]
        out.fib_nodes[f, :z] = new_of[net.fib_nodes[f, :z]]
    out.meta[USED] = k
    out.meta[FREE] = 0
    return out


def time_passes(net, p, dt, reps=20):
    """Best ns per live node of the fiber pass and of the node pass."""
    ws = Workspace(net)
    fiber_columns(net.fib_nodes, net.Z, net.node_fib, ws.fib_col)
    wa, st = net.arrays(), ws.step_scratch()
    aff = np.ones(3)
    fiber_step(wa, p, dt, st)
    node_step(wa, st, p, dt, aff, False)
    best_f = best_n = 1e9
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(reps):
            fiber_step(wa, p, dt, st)
        t1 = time.perf_counter()
        for _ in range(reps):
            node_step(wa, st, p, dt, aff, False)
        t2 = time.perf_counter()
        best_f = min(best_f, (t1 - t0) / reps)
        best_n = min(best_n, (t2 - t1) / reps)
    live = int(net.node_alive.sum())
    return 1e9 * best_f / live, 1e9 * best_n / live


def main():
    size = float(sys.argv[1]) if len(sys.argv) > 1 else 16.0
    cfg = load_config("configs/paper.toml").replace(**{"box.L": size})
    sim = Simulation(cfg)
    dt = cfg.numerics.dt
    sim.advance(30, dt, cfg.compress.rate)
    as_is, ordered = sim.net.copy(), renumbered(sim.net)
    for threads in (1, 2):
        numba.set_num_threads(threads)
        for name, net in (("as is", as_is), ("fiber order", ordered)) * 2:
            f, n = time_passes(net.copy(), sim.p, dt)
            print(f"L={size:g} threads {threads} {name:12s} fibers {f:6.1f} nodes {n:5.1f} ns/node")


if __name__ == "__main__":
    main()
