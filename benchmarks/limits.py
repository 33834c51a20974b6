"""How far is the step from this machine's limits? The full model step and two floors,
measured in the same run, and the step as a multiple of each floor.

    python benchmarks/limits.py [--threads 1,2] [--steps 300] [--repeats 5] [--json PATH]

* **step**: the full model step on the paper system (``configs/paper.toml``, 16^3,
  n_t = 10), compression at the config's rate, timed through the step loop
  (``Simulation.advance``) as in ``benchmarks/step.py``, in ns per node-step; and
  ``passes``, the fiber and node passes alone (``fibers`` + ``nodes`` of
  ``benchmarks/step.py``'s ``phases``: no topology pass).
* **memory floor**: the bytes the step's fiber and node passes read and write
  (:func:`step_bytes`, printed array by array) divided by the bandwidth of a streaming
  triad ``a = b + s c`` (numba, ``prange``; 24 bytes per element, STREAM's count, no
  write-allocate) on this machine, twice: over arrays four times the last-level cache
  (``DRAM``), and over arrays as large as the passes' footprint, each array counted
  once (``at footprint``: the cache level the step's data really lives in).
* **force floor**: the force pass alone (``step.parallel_forces``, no virial, the
  step loop's per-thread rows) on an L = 8 box whose arrays stay in L2, best of
  ``--repeats`` x 20 calls, per strand, times the paper system's strands per node.

A floor is what that resource alone would cost the step; ``step / floor`` says how far
the step is from it. The topology pass (every ``numerics.topology_every`` steps) is in
``step`` but in neither floor. Absolute times differ between machines and between runs
on a shared one (docs/performance.md: +-30 %); the ratios, measured in one process, are
what compare across machines.
"""

import argparse
import json
import os
import platform
import resource
import time

import numba
import numpy as np
from numba import njit, prange
from step import parallel_forces, phases  # benchmarks/step.py, next to this file

from fibernet.config import load_config
from fibernet.engine import Simulation
from fibernet.kernels.forces import fiber_columns
from fibernet.kernels.state import USED

CONFIG = "configs/paper.toml"
# arrays the fiber and node passes use that step_bytes does not count, and why
# (tests/test_benchmarks_limits.py checks that every other one is counted)
NOT_COUNTED = {
    "mu": "per-thread row, in L1",
    "dmu": "per-thread row, in L1",
    "delta": "per-thread row, in L1",
    "edges": "3 floats",
    "meta": "one int read (the high-water mark)",
    "vir_fib": "written only with the virial, which the step loop skips",
}
FLOOR_L = 8.0  # box of the force floor: fnode, R, fn, fimg ~0.6 MB, in L2


# ---- the machine ---------------------------------------------------------------------


def _read(path):
    with open(path) as fh:
        return fh.read().strip()


def machine():
    """CPU model, logical CPUs, cores and the cache sizes (bytes) of CPU 0, from Linux."""
    model, cores = platform.processor() or platform.machine(), set()
    try:
        phys = None
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                k, _, v = line.partition(":")
                k, v = k.strip(), v.strip()
                if k == "model name":
                    model = v
                elif k == "physical id":
                    phys = v
                elif k == "core id":
                    cores.add((phys, v))
    except OSError:
        pass
    caches = {}
    base = "/sys/devices/system/cpu/cpu0/cache"
    for d in sorted(os.listdir(base)) if os.path.isdir(base) else []:
        try:
            kind, level, size = (_read(os.path.join(base, d, f)) for f in ("type", "level", "size"))
            if kind != "Instruction":
                mult = {"K": 1024, "M": 1024**2}.get(size[-1], 1)
                caches[f"L{level}"] = int(size.rstrip("KM")) * mult
        except (OSError, ValueError):
            continue
    return dict(
        cpu=model,
        logical_cpus=os.cpu_count(),
        cores=len(cores) or os.cpu_count(),
        caches=caches,
        numba=numba.__version__,
    )


# ---- memory: what the step moves, and how fast this machine moves it -------------------


def step_bytes(sim):
    """Bytes the fiber pass (``step.fiber_step``) and the node pass while pressing
    (``step.node_step`` with ``press``, then ``step._total`` over ``w_node``) read and write in
    one step, array by array: ``[(pass, array, access, touched, nbytes)]``.

    ``touched`` counts the elements the kernels address (a fiber's slots ``Z[f]``, its
    entries ``Z[f] + 1``, its inner strands ``Z[f] - 1``; live node rows; ids below the
    high-water mark ``meta[USED]``), each array once per pass that touches it, reads and
    writes apart: the traffic if nothing stayed in cache from one pass to the next and
    nothing is read twice within a pass (a node's R is read by both its fibers: counted
    once). ``nbytes`` is the whole allocated array (capacity: about twice the live ids,
    ``z_capacity`` slots a fiber), for comparison. Not counted: :data:`NOT_COUNTED`,
    ``p`` (a few cache lines) and the topology pass. ``fn`` is written only by fibers
    whose sliding moved (``slide_count``, of the step before).
    """
    net, ws = sim.net, sim.ws
    Z = net.Z.astype(np.int64)
    nf, slots, live, used = len(Z), int(Z.sum()), net.n_nodes, int(net.meta[USED])
    entries = slots + nf
    strands = int(np.maximum(Z - 1, 0).sum())
    slid = ws.slide_count > 0
    fn_written = int((Z[slid] + 1).sum())

    def per(a, rows):  # bytes of `rows` rows of array a
        return rows * a.itemsize * (a.size // a.shape[0])

    def per_item(a, n):  # bytes of n items of a's last axis
        return n * a.itemsize * (a.shape[-1] if a.ndim == 3 else 1)

    F, N = "fibers", "nodes"
    rows = [
        (F, "Z", "read", per(net.Z, nf), net.Z.nbytes),
        (F, "fib_nodes", "read", per_item(net.fib_nodes, slots), net.fib_nodes.nbytes),
        (F, "fib_col", "read", per_item(ws.fib_col, slots), ws.fib_col.nbytes),
        (F, "R", "read", per(net.R, live), net.R.nbytes),
        (F, "fimg", "read", per_item(net.fimg, strands), net.fimg.nbytes),
        (F, "fn", "read", per_item(net.fn, entries), net.fn.nbytes),
        (F, "fn", "write", per_item(net.fn, fn_written), net.fn.nbytes),
        (F, "fnode", "write", per_item(ws.fnode, slots), ws.fnode.nbytes),
        (F, "e_fib", "write", per(ws.e_fib, nf), ws.e_fib.nbytes),
        (F, "slide_count", "write", per(ws.slide_count, nf), ws.slide_count.nbytes),
        (N, "node_alive", "read", per(net.node_alive, used), net.node_alive.nbytes),
        (N, "fnode", "read", per(ws.fnode, live), ws.fnode.nbytes),
        (N, "nimg", "read", per(ws.nimg, live), ws.nimg.nbytes),
        (N, "R", "read", per(net.R, live), net.R.nbytes),
        (N, "R", "write", per(net.R, live), net.R.nbytes),
        (N, "w_node", "write", per(ws.w_node, used), ws.w_node.nbytes),
        (N, "moved", "write", per(ws.moved, used), ws.moved.nbytes),
        (N, "w_node", "read (sum)", per(ws.w_node, used), ws.w_node.nbytes),
    ]
    return rows


def footprint(rows):
    """Distinct bytes the passes touch: each array once, at its largest touched extent."""
    big = {}
    for _, name, _, touched, _ in rows:
        big[name] = max(big.get(name, 0), touched)
    return sum(big.values())


@njit(cache=True, parallel=True, nogil=True)
def triad(a, b, c, s):
    """``a = b + s c`` (all (n,) float64; a written, b and c read), over the threads."""
    for i in prange(a.shape[0]):
        a[i] = b[i] + s * c[i]


def triad_arrays(total_bytes):
    """Three (n,) float64 arrays of ``total_bytes`` together, written (the pages real)."""
    n = max(int(total_bytes // 24), 1024)
    return np.zeros(n), np.ones(n), np.full(n, 2.0)


def bandwidth(arrays, repeats, min_time=0.05):
    """GB/s (1e9 B/s) of :func:`triad` over ``arrays`` (:func:`triad_arrays`), 24 B per
    element, at the current thread count; best of ``repeats`` timings of enough calls
    to last ``min_time`` s."""
    a, b, c = arrays
    triad(a, b, c, 0.5)
    t0 = time.perf_counter()
    triad(a, b, c, 0.5)
    calls = max(1, int(min_time / max(time.perf_counter() - t0, 1e-9)))
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            triad(a, b, c, 0.5)
        best = min(best, (time.perf_counter() - t0) / calls)
    return 24 * a.shape[0] / best / 1e9


def dram_bytes(caches):
    """Triad size for the DRAM floor: four times the last-level cache, at least 256 MiB,
    at most a quarter of the memory available."""
    want = max(4 * max(caches.values(), default=0), 256 * 1024**2)
    try:
        avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        want = min(want, avail // 4)
    except (ValueError, OSError):
        pass
    return want


# ---- the force pass alone, in cache ------------------------------------------------------


def force_setup(overrides=()):
    """The L = ``FLOOR_L`` box after a short relaxation; returns (sim, strands)."""
    cfg = load_config(CONFIG, [f"box.L={FLOOR_L}", *overrides])
    sim = Simulation(cfg)
    sim.advance(50, cfg.numerics.dt, 0.0)
    net = sim.net
    fiber_columns(net.fib_nodes, net.Z, net.node_fib, sim.ws.fib_col)
    return sim, int((net.Z[net.Z > 1] - 1).sum())


def force_floor(sim, strands, repeats, calls=20):
    """Seconds of one force pass (best of ``repeats`` x ``calls``), per node and per
    strand, at the current thread count."""
    args = (sim.net.arrays(), sim.p, sim.ws.step_scratch(), False, True)
    parallel_forces(*args)
    best = np.inf
    for _ in range(repeats * calls):
        t0 = time.perf_counter()
        parallel_forces(*args)
        best = min(best, time.perf_counter() - t0)
    return best / sim.net.n_nodes, best / strands


# ---- the step ------------------------------------------------------------------------------


def measure_step(cfg, steps, segments, phase_steps):
    """The step as benchmarks/step.py times it: build, warm up (two topology passes, no
    deformation, the phase kernels compiled), ``steps`` compression steps through the
    step loop (in ``segments`` consecutive parts, timed apart), per node alive after
    the warm-up; then the fiber and node passes alone over ``phase_steps`` steps.
    Returns a dict: nodes, strands and the :func:`step_bytes` rows at the start of the
    timed steps; ns/node-step of the step (``step``: over all the steps, as step.py;
    ``step_best``: its fastest part) and of the two passes; the involuntary context
    switches of this process during the timed steps (another process took a core)."""
    dt = cfg.numerics.dt
    sim = Simulation(cfg)
    sim.advance(2 * cfg.numerics.topology_every, dt, 0.0)
    phases(sim, 2)
    net = sim.net
    nodes, rows = net.n_nodes, step_bytes(sim)
    strands = int((net.Z[net.Z > 1] - 1).sum())
    parts = [steps // segments + (k < steps % segments) for k in range(segments)]
    times = []
    cs = resource.getrusage(resource.RUSAGE_SELF).ru_nivcsw
    for n in (k for k in parts if k):
        t0 = time.perf_counter()
        sim.advance(n, dt, cfg.compress.rate)
        times.append((time.perf_counter() - t0) / n)
    cs = resource.getrusage(resource.RUSAGE_SELF).ru_nivcsw - cs
    ph = phases(sim, phase_steps)
    per = 1e9 / nodes
    return dict(
        nodes=nodes,
        strands=strands,
        rows=rows,
        step=sum(t * n for t, n in zip(times, parts)) / steps * per,
        step_best=min(times) * per,
        passes=(ph["fibers"] + ph["nodes"]) / phase_steps * per,
        preempted=cs,
    )


# ---- the table ------------------------------------------------------------------------------


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--steps", type=int, default=300, help="compression steps timed")
    ap.add_argument("--repeats", type=int, default=5, help="timings per floor (best kept)")
    ap.add_argument("--json", help="write the numbers here")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    m = machine()
    cfg = load_config(CONFIG, a.overrides)
    big = dram_bytes(m["caches"])
    out = dict(machine=m, config=CONFIG, steps=a.steps, dram_triad_bytes=big, runs=[])
    load = [os.getloadavg()[0]]
    threads = []
    for th in (int(x) for x in a.threads.split(",")):
        if th > numba.config.NUMBA_NUM_THREADS:
            print(f"skipping {th} threads: numba has {numba.config.NUMBA_NUM_THREADS}")
        else:
            threads.append(th)
    # the steps first, the floors in cache next, the DRAM triad last (its arrays,
    # 4x the last-level cache, made once for every thread count)
    steps = {}
    for th in threads:
        numba.set_num_threads(th)
        steps[th] = measure_step(cfg, a.steps, a.repeats, max(a.steps // 6, 10))
    fsim, fstrands = force_setup(a.overrides)
    fp = {th: footprint(steps[th]["rows"]) for th in threads}
    fp_arrays = triad_arrays(max(fp.values(), default=0))
    cache = {}
    for th in threads:
        numba.set_num_threads(th)
        cache[th] = force_floor(fsim, fstrands, a.repeats), bandwidth(fp_arrays, a.repeats)
    del fp_arrays
    dram_arrays = triad_arrays(big)
    dram = {}
    for th in threads:
        numba.set_num_threads(th)
        dram[th] = bandwidth(dram_arrays, a.repeats)
    del dram_arrays
    load.append(os.getloadavg()[0])
    out["load_average"] = load
    for th in threads:
        st = steps[th]
        nodes, strands, rows = st["nodes"], st["strands"], st["rows"]
        moved = sum(r[3] for r in rows)
        (f_node, f_strand), bw_fp = cache[th]
        floors = {
            "memory (DRAM)": (dram[th], moved / dram[th] / nodes),  # B / (GB/s) = ns
            "memory (at footprint)": (bw_fp, moved / bw_fp / nodes),
            "force pass (L=8, in L2)": (None, f_strand * 1e9 * strands / nodes),
        }
        out["runs"].append(
            dict(
                threads=th,
                nodes=nodes,
                strands=strands,
                step_ns_node_step=st["step"],
                step_best_ns_node_step=st["step_best"],
                preempted=st["preempted"],
                passes_ns_node_step=st["passes"],
                bytes_per_step=moved,
                footprint_bytes=fp[th],
                bytes=[
                    dict(zip(("pass", "array", "access", "touched", "nbytes"), r)) for r in rows
                ],
                force_floor_ns_node=f_node * 1e9,
                force_floor_ns_strand=f_strand * 1e9,
                floors={
                    k: dict(gb_s=g, ns_node_step=ns, step_over_floor=st["step_best"] / ns)
                    for k, (g, ns) in floors.items()
                },
            )
        )
    if not out["runs"]:
        return out
    c = ", ".join(f"{k} {v / 1024:g} KiB" for k, v in m["caches"].items())
    print(
        f"machine: {m['cpu']}, {m['cores']} cores ({m['logical_cpus']} logical CPUs); "
        f"caches per CPU 0: {c}; numba {m['numba']}; "
        f"load average {load[0]:.2f} at the start, {load[1]:.2f} at the end"
    )
    r0 = out["runs"][0]
    print(
        f"step: {CONFIG}, {r0['nodes']} nodes, {r0['strands']} strands, {a.steps} compression "
        f"steps in {a.repeats} parts; floors: best of {a.repeats}; DRAM triad over "
        f"{big / 2**20:.0f} MiB, footprint triad over {r0['footprint_bytes'] / 2**20:.2f} MiB"
    )
    print(f"\nbytes the fiber and node passes move per step ({r0['threads']} thread run):")
    print(
        f"  {'pass':<7} {'array':<12} {'access':<11} {'touched B':>10} {'B/node':>7} {'nbytes':>10}"
    )
    for p, name, acc, t, nb in out_rows(r0):
        print(f"  {p:<7} {name:<12} {acc:<11} {t:10d} {t / r0['nodes']:7.1f} {nb:10d}")
    print(
        f"  {'total':<32} {r0['bytes_per_step']:10d} {r0['bytes_per_step'] / r0['nodes']:7.1f}"
        f"   (footprint, each array once: {r0['footprint_bytes']} B)"
    )
    print(
        f"\n{'threads':>7} {'step':>6} {'best':>6} {'passes':>6}  {'floor':<23} {'GB/s':>6} "
        f"{'floor':>6} {'step/floor':>10} {'passes/floor':>12}"
    )
    for r in out["runs"]:
        for i, (k, f) in enumerate(r["floors"].items()):
            lead = (
                f"{r['threads']:7d} {r['step_ns_node_step']:6.1f} {r['step_best_ns_node_step']:6.1f}"
                f" {r['passes_ns_node_step']:6.1f}"
                if i == 0
                else " " * 28
            )
            g = f"{f['gb_s']:6.1f}" if f["gb_s"] else f"{'-':>6}"
            print(
                f"{lead}  {k:<23} {g} {f['ns_node_step']:6.1f} {f['step_over_floor']:9.2f}x"
                f" {r['passes_ns_node_step'] / f['ns_node_step']:11.2f}x"
            )
    print(
        "\nns per node-step. step: the full step (topology pass included), mean over the "
        "steps as benchmarks/step.py; best: its fastest part, which step/floor uses (the "
        "floors are bests too); passes: the fiber and node passes alone (no topology), "
        "benchmarks/step.py's fibers + nodes.\nforce floor: "
        + ", ".join(
            f"{r['threads']} thread(s) {r['force_floor_ns_node']:.1f} ns/node, "
            f"{r['force_floor_ns_strand']:.1f} ns/strand"
            for r in out["runs"]
        )
        + f" (L={FLOOR_L:g}). Absolute numbers depend on the machine and its load; the "
        "ratios (step/floor), measured in one process, are what compare across machines."
    )
    for r in out["runs"]:
        if r["step_ns_node_step"] > 1.3 * r["step_best_ns_node_step"]:
            print(
                f"warning: {r['threads']} thread(s): the mean step is "
                f"{r['step_ns_node_step'] / r['step_best_ns_node_step']:.1f}x its best part "
                f"({r['preempted']} involuntary context switches): another process took a "
                "core; run again on an idle machine"
            )
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return out


def out_rows(run):
    """The byte rows of one run back as tuples."""
    return [(b["pass"], b["array"], b["access"], b["touched"], b["nbytes"]) for b in run["bytes"]]


if __name__ == "__main__":
    main()
