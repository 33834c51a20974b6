"""How fast can the force pass be? ns per node and per strand of the force kernel alone,
1 thread, on boxes from cache-resident to the paper size, with and without bends.

    python benchmarks/forces_floor.py [--sizes 8,16,24]

The force pass is the largest phase of the step (benchmarks/step.py). If its cost per
strand is the same in a box whose arrays fit in L2 as in the paper box, it is bound by
arithmetic (one square root and two divisions per strand, ~100 flops with the bend),
not by memory; ratios are against the smallest box, measured in the same run.
"""

import argparse
import time

import numba
import numpy as np

from fibernet.config import load_config
from fibernet.engine import Simulation
from fibernet.kernels import params as P
from fibernet.kernels.forces import compute_forces, fiber_columns  # serial: 1 thread here


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", default="8,16,24")
    ap.add_argument("--repeat", type=int, default=30)
    a = ap.parse_args()
    numba.set_num_threads(1)
    rows = []
    for L in [float(x) for x in a.sizes.split(",")]:
        cfg = load_config("configs/paper.toml", [f"box.L={L}"])
        sim = Simulation(cfg)
        sim.advance(50, cfg.numerics.dt, 0.0)
        net, ws, p = sim.net, sim.ws, sim.p
        fiber_columns(net.fib_nodes, net.Z, net.node_fib, ws.fib_col)
        strands = int((net.Z[net.Z > 1] - 1).sum())
        row = [L, net.n_nodes, strands]
        for k_b in (p[P.K_B], 0.0):
            q = p.copy()
            q[P.K_B] = k_b
            args = (net.arrays(), q, ws.step_scratch(by_thread=False), False)
            compute_forces(*args)
            best = np.inf
            for _ in range(a.repeat):
                t0 = time.perf_counter()
                compute_forces(*args)
                best = min(best, time.perf_counter() - t0)
            row += [best / net.n_nodes * 1e9, best / strands * 1e9]
        rows.append(row)
    print("force pass alone, 1 thread (best of", a.repeat, "calls)")
    print(
        f"{'L':>4} {'nodes':>8} {'strands':>8} {'ns/node':>8} {'ns/strand':>9} {'ratio':>6}"
        f" {'no-bend ns/node':>15} {'ns/strand':>9}"
    )
    for L, n, s, a1, b1, a2, b2 in rows:
        print(
            f"{L:4g} {n:8d} {s:8d} {a1:8.1f} {b1:9.1f} {b1 / rows[0][4]:6.2f} {a2:15.1f} {b2:9.1f}"
        )


if __name__ == "__main__":
    main()
