"""The full step on 1 and 2 threads, alternating, on the same state; and the fiber pass
alone against the fiber pass after the node pass.

    python benchmarks/threads.py [--config configs/paper.toml] [--rounds 6] [--set K=V]

Part 1: two Simulations of the same config (same seed) advance in turns, one on 1
thread and one on 2, ``--steps`` steps a turn; their states stay equal to the bit
(thread counts change no result), so each round times both on the same state, and a
shared core's slow moment shows as one bad round instead of a wrong ratio. Prints
ms per step and the speed-up per round and their medians.

Part 2: on one state, the fiber pass timed alone (repeated) and timed in turn with the
node pass, as in the step: on 2 threads the second costs more where the node pass moved
positions, and the fibers of the other thread wrote slot forces, that the fiber pass
then reads from the other core's cache (docs/performance.md, "Third session").
"""

import argparse
import os
import time

import numba
import numpy as np

from fibernet.config import load_config
from fibernet.engine import Simulation
from fibernet.kernels.forces import fiber_columns
from fibernet.kernels.step import fiber_step, node_step


def alternating_steps(cfg, threads, rounds, steps):
    dt = cfg.numerics.dt
    sims = {th: Simulation(cfg) for th in threads}
    for th, s in sims.items():
        numba.set_num_threads(th)
        s.advance(steps, dt, cfg.compress.rate)
    times = {th: [] for th in threads}
    for _ in range(rounds):
        for th, s in sims.items():
            numba.set_num_threads(th)
            t0 = time.perf_counter()
            s.advance(steps, dt, cfg.compress.rate)
            times[th].append((time.perf_counter() - t0) / steps)
    first = sims[threads[0]]
    for s in sims.values():
        if not np.array_equal(s.net.R, first.net.R):
            raise SystemExit("thread counts gave different states: a bug, not a timing")
    return first.net.n_nodes, times


def fiber_pass_alone_and_in_turn(cfg, threads, reps=20, rounds=5):
    sim = Simulation(cfg)
    dt = cfg.numerics.dt
    sim.advance(300, dt, cfg.compress.rate)
    net, ws, p = sim.net, sim.ws, sim.p
    fiber_columns(net.fib_nodes, net.Z, net.node_fib, ws.fib_col)
    aff = np.ones(3)
    fn0, R0 = net.fn.copy(), net.R.copy()
    out = {}
    for _ in range(rounds):
        for th in threads:
            numba.set_num_threads(th)
            wa, sc = net.arrays(), ws.step_scratch()
            for mode in ("alone", "in turn"):
                net.fn[:] = fn0
                net.R[:] = R0
                tf = tn = 0.0
                for _ in range(reps):
                    t0 = time.perf_counter()
                    fiber_step(wa, p, dt, sc)
                    t1 = time.perf_counter()
                    tf += t1 - t0
                    if mode == "in turn":
                        node_step(wa, sc, p, dt, aff, False)
                        tn += time.perf_counter() - t1
                out.setdefault((th, mode), []).append((tf / reps, tn / reps))
    return net.n_nodes, out


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--config", default="configs/paper.toml")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    a = ap.parse_args()
    cfg = load_config(a.config, a.overrides)
    threads = (1, min(2, numba.config.NUMBA_NUM_THREADS))
    nodes, times = alternating_steps(cfg, threads, a.rounds, a.steps)
    t1, t2 = (np.array(times[th]) for th in threads)
    print(
        f"config {a.config} {' '.join(a.overrides)}: {nodes} nodes, {a.rounds} rounds of "
        f"{a.steps} steps, load average {os.getloadavg()[0]:.2f}"
    )
    print(
        f"full step: 1 thread {np.median(t1) * 1e3:.3f} ms, {threads[1]} threads "
        f"{np.median(t2) * 1e3:.3f} ms, speed-up {np.median(t1 / t2):.2f}x (median); rounds "
        + ", ".join(f"{x:.2f}" for x in t1 / t2)
    )
    nodes, out = fiber_pass_alone_and_in_turn(cfg, threads)
    for th in threads:
        for mode in ("alone", "in turn"):
            f = np.median([x[0] for x in out[(th, mode)]]) / nodes * 1e9
            n = np.median([x[1] for x in out[(th, mode)]]) / nodes * 1e9
            extra = f", node pass {n:.1f}" if mode == "in turn" else ""
            print(f"{th} thread(s), fiber pass {mode:7s}: {f:.1f} ns/node{extra}")


if __name__ == "__main__":
    main()
