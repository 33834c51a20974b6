"""Cost per node-step and memory per strand against box size (full model, compression).

    python benchmarks/scaling.py [--sizes 16,24,32,48,64] [--steps 100] [--threads 1]

Each size runs in its own process (so peak memory is its own): build, a short
warm-up, then ``--steps`` compression steps timed through the step loop.
Columns: strands (with dangling ends), ms/step, ns per node-step and its ratio to
the smallest size measured in this run, bytes per strand of the run's arrays
(network + kernel workspace + contact cell list) and the process's peak RSS per
strand (which includes the build).
"""

import argparse
import json
import subprocess
import sys


def one(L, steps, threads):
    import resource
    import time

    import numba
    import numpy as np

    from fibernet.config import load_config
    from fibernet.engine import Simulation
    from fibernet.limits import return_freed_memory

    return_freed_memory()  # the allocator policy of fibernet's own processes (fibernet run)
    numba.set_num_threads(threads)
    cfg = load_config("configs/paper.toml", [f"box.L={L}"])
    t0 = time.perf_counter()
    sim = Simulation(cfg)
    t_build = time.perf_counter() - t0
    dt = cfg.numerics.dt
    sim.advance(4 * cfg.numerics.topology_every, dt, 0.0)
    t0 = time.perf_counter()
    sim.advance(steps, dt, cfg.compress.rate)
    t = time.perf_counter() - t0
    net = sim.net
    strands = int(net.Z[net.Z > 0].sum() - np.count_nonzero(net.Z) + 2 * net.n_fibers)
    arrays = sum(v.nbytes for v in vars(net).values() if isinstance(v, np.ndarray))
    for v in vars(sim.ws).values():
        # arrays kept in tuples too (per-thread rows, diagnostics allocated on demand)
        for a in v if isinstance(v, tuple) else (v,):
            if isinstance(a, np.ndarray):
                arrays += a.nbytes
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return dict(
        L=L,
        nodes=net.n_nodes,
        strands=strands,
        build_s=t_build,
        ms_step=1e3 * t / steps,
        ns_node_step=1e9 * t / steps / net.n_nodes,
        bytes_per_strand=arrays / strands,
        rss_per_strand=rss / strands,
    )


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", default="16,24,32,48,64")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--one", type=float, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        print(json.dumps(one(a.one, a.steps, a.threads)))
        return
    rows = []
    for L in (float(x) for x in a.sizes.split(",")):
        out = subprocess.run(
            [
                sys.executable,
                __file__,
                "--one",
                str(L),
                "--steps",
                str(a.steps),
                "--threads",
                str(a.threads),
            ],
            capture_output=True,
            text=True,
            check=True,
        )
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        print(f"L={r['L']:g} done", file=sys.stderr)
    base = rows[0]["ns_node_step"]
    print(f"full model, compression at the paper's rate, {a.steps} steps, {a.threads} thread(s)")
    print(
        f"{'L':>4} {'nodes':>9} {'strands':>9} {'build s':>8} {'ms/step':>9} {'ns/node-step':>13} "
        f"{'ratio':>6} {'B/strand':>9} {'peak RSS B/strand':>18}"
    )
    for r in rows:
        print(
            f"{r['L']:4g} {r['nodes']:9d} {r['strands']:9d} {r['build_s']:8.1f} {r['ms_step']:9.2f} "
            f"{r['ns_node_step']:13.1f} {r['ns_node_step'] / base:6.2f} {r['bytes_per_strand']:9.0f} "
            f"{r['rss_per_strand']:18.0f}"
        )


if __name__ == "__main__":
    main()
