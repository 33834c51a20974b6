"""ns per node-step of the full model step, total and by phase, on 1 and 2 threads.

    python benchmarks/step.py [--config configs/paper.toml] [--steps 200]

The network is built and relaxed briefly, then each phase kernel is timed on
its own over the same states (the total is timed through the compiled step loop).
Ratios are against the 1-thread run measured in the same invocation.
"""
import argparse
import time

import numba
import numpy as np

from fibernet.config import load_config
from fibernet.engine import Simulation
from fibernet.kernels import topology as T
from fibernet.kernels.forces import compute_forces, gather_nodes
from fibernet.kernels.motion import move_nodes
from fibernet.kernels.sliding import slide


def phases(sim, steps):
    net, ws, p = sim.net, sim.ws, sim.p
    dt = sim.config.numerics.dt
    aff = np.ones(3)
    t = dict.fromkeys(["forces", "gather", "sliding", "motion", "topology"], 0.0)
    work = net.copy()  # phase timings on a copy: the state stays that of the total run
    ch = np.zeros(net.n_fibers, np.bool_)
    cnt = np.zeros(T.N_COUNTERS, np.int64)
    every = sim.config.numerics.topology_every
    for s in range(steps):
        t0 = time.perf_counter()
        compute_forces(work.R, work.edges, work.fib_nodes, work.Z, work.fn, work.fimg, p,
                       ws.fslot, ws.kslot, ws.mu, ws.dmu, ws.e_fib, ws.vir_fib, False)
        t1 = time.perf_counter()
        gather_nodes(work.node_alive, work.node_fib, work.node_slot, ws.fslot, ws.kslot, ws.Fn, ws.Kn)
        t2 = time.perf_counter()
        slide(work.Z, work.fn, ws.mu, ws.dmu, p, dt, ws.delta, ws.slide_count)
        t3 = time.perf_counter()
        move_nodes(work.R, work.node_alive, ws.Fn, ws.Kn, p, dt, aff, ws.moved)
        t4 = time.perf_counter()
        if s % every == 0:
            T.topology_pass(work.R, work.edges, work.fib_nodes, work.Z, work.fn, work.fimg,
                            work.node_slot, work.node_fib, work.node_alive, work.free_nodes,
                            work.meta, p, ch, cnt, *ws.search_buffers)
        t5 = time.perf_counter()
        for k, a, b in (("forces", t0, t1), ("gather", t1, t2), ("sliding", t2, t3),
                        ("motion", t3, t4), ("topology", t4, t5)):
            t[k] += b - a
        if work.spare_nodes < 2 * work.n_fibers:
            break
    return t


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="configs/paper.toml")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    a = ap.parse_args()
    cfg = load_config(a.config, a.overrides)
    dt = cfg.numerics.dt
    rows = []
    for th in (1, 2):
        if th > numba.config.NUMBA_NUM_THREADS:
            continue
        numba.set_num_threads(th)
        # the same state for every thread count: same seed, same warm-up
        sim = Simulation(cfg)
        sim.advance(2 * cfg.numerics.topology_every, dt, 0.0)
        phases(sim, 2)
        nodes = sim.net.n_nodes
        t0 = time.perf_counter()
        sim.advance(a.steps, dt, cfg.compress.rate)
        total = time.perf_counter() - t0
        ph = phases(sim, a.steps)
        rows.append((th, nodes, total, ph))
    base = rows[0][2]
    print(f"config {a.config} {' '.join(a.overrides)}: L = {cfg.box.L:g}, n_t = {cfg.network.n_t:g}, "
          f"topology every {cfg.numerics.topology_every} steps, {a.steps} steps")
    print(f"{'threads':>7} {'nodes':>7} {'ms/step':>8} {'ns/node-step':>13} {'speed-up':>8}   "
          + "  ".join(f"{k:>9}" for k in rows[0][3]))
    for th, nodes, total, ph in rows:
        ns = total / a.steps / nodes * 1e9
        print(f"{th:>7} {nodes:>7} {total / a.steps * 1e3:8.3f} {ns:13.1f} {base / total:8.2f}x   "
              + "  ".join(f"{v / a.steps / nodes * 1e9:9.1f}" for v in ph.values()))
    print("phase columns: ns per node-step")


if __name__ == "__main__":
    main()
