"""ns per node-step of the full model step, total and by phase, on 1 and 2 threads.

    python benchmarks/step.py [--config configs/paper.toml] [--steps 300]

The network is built and relaxed briefly; the total is timed through the compiled
step loop (``Simulation.advance``, compression at the config's rate), then each
phase kernel is timed on its own over a copy of the same state. Phases: ``fibers``
(forces and sliding, one fused pass; ``forces`` and ``sliding`` are the same work
timed apart), ``nodes`` (force gather and motion, one fused pass), topology split
into ``removal``, ``search`` (probes, probe grid, the strand sweep) and
``creation``, per step (a pass every ``numerics.topology_every`` steps); then the
cost of one sample (observables with the virial) and of writing it to HDF5.
Ratios are against the 1-thread run measured in the same invocation.
"""

import argparse
import os
import tempfile
import time

import numba
import numpy as np
from numba import njit

from fibernet.config import load_config
from fibernet.engine import Simulation
from fibernet.kernels import from_python
from fibernet.kernels import params as P
from fibernet.kernels import search as S
from fibernet.kernels import topology as T
from fibernet.kernels.forces import compute_forces, fiber_columns
from fibernet.kernels.sliding import slide
from fibernet.kernels.state import USED
from fibernet.kernels.step import _total, fiber_step, node_step
from fibernet.kernels.workspace import Workspace

# forces.compute_forces (serial in the package: samples only) compiled over the threads
# from its own source, as the step's fiber pass runs: the force pass alone, timed on
# every thread count
parallel_forces = njit(parallel=True, nogil=True)(compute_forces.py_func)

# the topology pass's stages, each on its own (compiled without a CPython wrapper)
removal_pass = from_python(T.removal_pass)
collect_probes = from_python(S.collect_probes)
bin_probes = from_python(S.bin_probes)
strand_hits = from_python(S.strand_hits)
group_candidates = from_python(S.group_candidates)
creation_pass = from_python(T.creation_pass)

PHASES = ["forces", "sliding", "fibers", "nodes", "pressing", "removal", "search", "creation"]


def phases(sim, steps):
    p = sim.p
    dt = sim.config.numerics.dt
    aff = np.ones(3)
    t = dict.fromkeys(PHASES, 0.0)
    w = sim.net.copy()  # on a copy, with its own workspace: the state stays that of the total run
    ws = Workspace(w)

    def scratch():
        fiber_columns(w.fib_nodes, w.Z, w.node_fib, ws.fib_col)
        topo = ws.topo_scratch(np.zeros(T.N_COUNTERS, np.int64))
        return topo, ws.step_scratch(by_thread=False), ws.step_scratch()

    topo, per_fiber, per_thread = scratch()
    every = sim.config.numerics.topology_every
    rc = p[P.CUTOFF]
    ncell = np.empty(3, np.int64)
    fn = w.fn.copy()
    for s in range(steps):
        if w.reserve(spare_nodes=2 * w.n_fibers, z_headroom=2):
            # as the step loop grows between chunks (Simulation._ensure_capacity)
            ws.fit(w)
            topo, per_fiber, per_thread = scratch()
            fn = w.fn.copy()
        wa = w.arrays()
        t0 = time.perf_counter()
        parallel_forces(wa, p, per_fiber, False, False)
        t1 = time.perf_counter()
        fn[:] = w.fn
        t2 = time.perf_counter()
        slide(w.Z, fn, ws.mu, ws.dmu, p, dt, ws.delta, ws.slide_count)
        t3 = time.perf_counter()
        fiber_step(wa, p, dt, per_thread)
        t4 = time.perf_counter()
        node_step(wa, per_thread, p, dt, aff, False)
        t5 = time.perf_counter()
        # the node pass while the press moves: with the press's virial, and its sum
        node_step(wa, per_thread, p, dt, aff, True)
        _total(per_thread.w_node, w.meta[USED])
        t["pressing"] += time.perf_counter() - t5
        t["forces"] += t1 - t0
        t["sliding"] += t3 - t2
        t["fibers"] += t4 - t3
        t["nodes"] += t5 - t4
        if s % every == 0:
            # the pass of topology_pass, phase by phase
            topo.changed[:] = False
            a = time.perf_counter()
            removal_pass(wa, p, topo)
            b = time.perf_counter()
            nq = collect_probes(wa, p, topo)
            cells = S.cell_grid(w.edges, S.PROBE_CELL * rc, ncell)
            cs = np.empty(cells + 1, np.int64)
            bin_probes(topo, nq, w.edges, ncell, cs)
            strand_hits(wa, topo, rc, ncell, cs)
            cands = group_candidates(nq, wa, topo, rc, ncell, cs)
            c = time.perf_counter()
            creation_pass(wa, p, topo, *cands)
            fiber_columns(w.fib_nodes, w.Z, w.node_fib, ws.fib_col)
            d = time.perf_counter()
            t["removal"] += b - a
            t["search"] += c - b
            t["creation"] += d - c
    return t


def sample_costs(sim, reps=5):
    """Seconds per sample: observables (virial pass) and writing them to HDF5."""
    from fibernet.output import Writer

    ts, tw = [], []
    with tempfile.TemporaryDirectory() as d:
        w = Writer(
            os.path.join(d, "b.h5"), config_toml="", seed=0, versions={}, creator_version="bench"
        )
        for k in range(reps):
            t0 = time.perf_counter()
            s = sim.sample()
            t1 = time.perf_counter()
            w.append_sample(k, float(k), s)
            tw.append(time.perf_counter() - t1)
            ts.append(t1 - t0)
        w.close()
    return min(ts[1:]), min(tw[1:])


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--config", default="configs/paper.toml")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    a = ap.parse_args()
    cfg = load_config(a.config, a.overrides)
    dt = cfg.numerics.dt
    rows = []
    for th in [int(x) for x in a.threads.split(",")]:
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
        rows.append((th, nodes, total, ph, sample_costs(sim)))
    base = rows[0][2]
    print(
        f"config {a.config} {' '.join(a.overrides)}: L = {cfg.box.L:g}, n_t = {cfg.network.n_t:g}, "
        f"topology every {cfg.numerics.topology_every} steps, {a.steps} steps, "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print(
        f"{'threads':>7} {'nodes':>7} {'ms/step':>8} {'ns/node-step':>13} {'speed-up':>8}   "
        + "  ".join(f"{k:>8}" for k in PHASES)
        + f"  {'sample ms':>9} {'write ms':>8}"
    )
    for th, nodes, total, ph, (smp, wr) in rows:
        ns = total / a.steps / nodes * 1e9
        print(
            f"{th:>7} {nodes:>7} {total / a.steps * 1e3:8.3f} {ns:13.1f} {base / total:8.2f}x   "
            + "  ".join(f"{v / a.steps / nodes * 1e9:8.1f}" for v in ph.values())
            + f"  {smp * 1e3:9.2f} {wr * 1e3:8.2f}"
        )
    print(
        "phase columns: ns per node-step (topology phases: per pass / topology_every); "
        "fibers = forces + sliding fused, nodes = gather + motion fused, pressing = nodes with the press's virial and its sum"
    )


if __name__ == "__main__":
    main()
