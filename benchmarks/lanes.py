"""Would the force pass gain from fibers as SIMD lanes? A measured prototype.

    python benchmarks/lanes.py [--L 8] [--width 16] [--by-z] [--repeat 60]

Issue 15 asks for a layout in which the fiber pass vectorises. This is the force
arithmetic of ``forces.fiber_forces`` (stretch, bend, chemical potentials, energies, no
virial) with blocks of ``--width`` fibers as lanes: slot-major arrays
``nodes[block, slot, lane]``, ``img[block, slot, axis, lane]``, ``1/n[block, slot,
lane]``, each block walked up to its longest fiber, the branches of the scalar code as
selects, and each slot's force and stiffness stored as
``fslot[block, slot, component, lane]`` (not into the node rows the node pass reads:
a real layout would add that gather). It runs as a parallel kernel: numba marks the
arrays of a ``prange`` body as not aliasing, without which LLVM does not vectorise the
lane loop; numba leaves LLVM's SLP vectoriser off (``NUMBA_SLP_VECTORIZE``), so a lane
loop of 4 or 8 stays scalar.

The timing is best of ``--repeat`` calls on 1 thread, ns per strand, against the
package's pass (``forces.compute_forces``) on the same state, in the same run; the
prototype's chemical potentials and slot forces are checked equal to the bit, and the
vector instructions of its compiled loop are counted (``vsqrtpd``, ``vdivpd``: the
square root and divisions four at a time). ``--by-z`` puts fibers of equal slip-link
count in one block (as a layout would have to, else a block runs to its longest
fiber), at the cost of the fibers' Morton order in memory.

Measured 2026-12-17 (AMD EPYC, AVX2; docs/performance.md), equal to the bit every
time: width 64 in Morton order 0.86-0.97x the package's pass (slower: the lanes wait
for their block's longest fiber); sorted by Z, width 16 and 64, 1.24-1.30x at L = 8 and
16; width 4 not vectorised (0.79x). The ceiling for the force arithmetic on this
machine is about 1.3x, before the gather into the node rows and the loss of locality.
"""

import argparse
import re
import time

import numba
import numpy as np
from numba import njit, prange

from fibernet.config import load_config
from fibernet.engine import Simulation
from fibernet.kernels import params as P
from fibernet.kernels.forces import compute_forces, fiber_columns

STATE = 14  # per lane: slot accumulators p (4), q (4), previous strand (3) and 1/r, energies (2)


def lanes_kernel(width):
    """The prototype pass for blocks of ``width`` lanes (a compile-time constant)."""
    W = width

    @njit(nogil=True, parallel=True)
    def lanes_forces(R, nodes, img, inv_n, zmax, edges, k_e, c0, k_b, fslot, mu, dmu, energy):
        L0, L1, L2 = edges[0], edges[1], edges[2]
        for b in prange(nodes.shape[0]):
            # one flat row of state: constant offsets let LLVM see the rows apart
            st = np.zeros(STATE * W)
            for j in range(1, zmax[b]):
                for lane in range(W):
                    na = nodes[b, j - 1, lane]
                    nb = nodes[b, j, lane]
                    b0 = R[nb, 0] - R[na, 0] + img[b, j, 0, lane] * L0
                    b1 = R[nb, 1] - R[na, 1] + img[b, j, 1, lane] * L1
                    b2 = R[nb, 2] - R[na, 2] + img[b, j, 2, lane] * L2
                    r = np.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
                    ib = 1.0 / r if r > 0.0 else 0.0
                    inv = inv_n[b, j, lane]
                    x = r * inv
                    e = x - c0
                    dudr = k_e * e * inv
                    krr = k_e * inv * inv
                    st[12 * W + lane] += 0.5 * k_e * e * e
                    mu[b, j, lane] = -dudr * x
                    dmu[b, j, lane] = krr * (3.0 * x * x - 2.0 * c0 * x)
                    g = dudr * ib
                    kk = krr + g if g > 0.0 else krr
                    g0 = g * b0
                    g1 = g * b1
                    g2 = g * b2
                    px, py = st[0 * W + lane], st[1 * W + lane]
                    pz, pk = st[2 * W + lane], st[3 * W + lane]
                    qx, qy = st[4 * W + lane] + g0, st[5 * W + lane] + g1
                    qz, qk = st[6 * W + lane] + g2, st[7 * W + lane] + kk
                    cx, cy, cz, ck = -g0, -g1, -g2, kk
                    a0, a1 = st[8 * W + lane], st[9 * W + lane]
                    a2, ia = st[10 * W + lane], st[11 * W + lane]
                    # the bend in every lane, kept where the scalar code takes it
                    inv2 = ia * ib
                    c = (a0 * b0 + a1 * b1 + a2 * b2) * inv2
                    dudc = k_b * (c - 1.0)
                    sab = ia + ib
                    kb = k_b * (1.0 + abs(c - 1.0)) * sab * sab
                    ca = c * ia * ia
                    cb = c * ib * ib
                    ga0 = dudc * (b0 * inv2 - ca * a0)
                    ga1 = dudc * (b1 * inv2 - ca * a1)
                    ga2 = dudc * (b2 * inv2 - ca * a2)
                    gb0 = dudc * (a0 * inv2 - cb * b0)
                    gb1 = dudc * (a1 * inv2 - cb * b1)
                    gb2 = dudc * (a2 * inv2 - cb * b2)
                    take = (k_b > 0.0) & (ia != 0.0) & (ib != 0.0)
                    eb = st[13 * W + lane]
                    st[13 * W + lane] = eb + 0.5 * k_b * (c - 1.0) * (c - 1.0) if take else eb
                    px = px + ga0 if take else px
                    py = py + ga1 if take else py
                    pz = pz + ga2 if take else pz
                    pk = pk + kb if take else pk
                    qx = qx + (gb0 - ga0) if take else qx
                    qy = qy + (gb1 - ga1) if take else qy
                    qz = qz + (gb2 - ga2) if take else qz
                    qk = qk + kb if take else qk
                    cx = cx - gb0 if take else cx
                    cy = cy - gb1 if take else cy
                    cz = cz - gb2 if take else cz
                    ck = ck + kb if take else ck
                    if j >= 2:
                        fslot[b, j - 2, 0, lane] = px
                        fslot[b, j - 2, 1, lane] = py
                        fslot[b, j - 2, 2, lane] = pz
                        fslot[b, j - 2, 3, lane] = pk
                    st[0 * W + lane], st[1 * W + lane] = qx, qy
                    st[2 * W + lane], st[3 * W + lane] = qz, qk
                    st[4 * W + lane], st[5 * W + lane] = cx, cy
                    st[6 * W + lane], st[7 * W + lane] = cz, ck
                    st[8 * W + lane], st[9 * W + lane] = b0, b1
                    st[10 * W + lane], st[11 * W + lane] = b2, ib
            for lane in range(W):
                energy[b, 0, lane] = st[12 * W + lane]
                energy[b, 1, lane] = st[13 * W + lane]

    return lanes_forces


def to_lanes(net, width, order):
    """The network's fibers in the lane layout, fiber ``order[m]`` in lane m % width of
    block m // width; past its last slot a lane repeats its last node (zero-length
    strands, whose results nobody reads)."""
    nf, zc = net.n_fibers, net.fib_nodes.shape[1]
    nb = (nf + width - 1) // width
    nodes = np.zeros((nb, zc, width), np.int32)
    img = np.zeros((nb, zc + 1, 3, width), np.int32)
    inv_n = np.ones((nb, zc + 1, width))
    zmax = np.zeros(nb, np.int64)
    for m, f in enumerate(order):
        b, lane = divmod(m, width)
        z = int(net.Z[f])
        nodes[b, :z, lane] = net.fib_nodes[f, :z]
        if z > 0:
            nodes[b, z:, lane] = net.fib_nodes[f, z - 1]
        img[b, : z + 1, :, lane] = net.fimg[f, : z + 1]
        fn = net.fn[f]
        inv_n[b, :, lane] = 1.0 / np.where(fn > 0, fn, 1.0)
        zmax[b] = max(zmax[b], z)
    return nodes, img, inv_n, zmax


def best_of(fn, args, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(*args)
        best = min(best, time.perf_counter() - t0)
    return best


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--L", type=float, default=8.0)
    ap.add_argument("--width", type=int, default=16)
    ap.add_argument("--by-z", action="store_true")
    ap.add_argument("--repeat", type=int, default=60)
    a = ap.parse_args()
    numba.set_num_threads(1)
    cfg = load_config("configs/paper.toml", [f"box.L={a.L}"])
    sim = Simulation(cfg)
    sim.advance(50, cfg.numerics.dt, 0.0)
    net, ws, p = sim.net, sim.ws, sim.p
    fiber_columns(net.fib_nodes, net.Z, net.node_fib, ws.fib_col)
    strands = int((net.Z[net.Z > 1] - 1).sum())
    ref = (net.arrays(), p, ws.step_scratch(by_thread=False), False, False)
    compute_forces(*ref)
    t_ref = best_of(compute_forces, ref, a.repeat)

    order = np.argsort(net.Z, kind="stable") if a.by_z else np.arange(net.n_fibers)
    nodes, img, inv_n, zmax = to_lanes(net, a.width, order)
    nb, zc = nodes.shape[0], nodes.shape[1]
    fslot = np.zeros((nb, zc, 4, a.width))
    mu = np.zeros((nb, zc + 1, a.width))
    dmu = np.zeros_like(mu)
    energy = np.zeros((nb, 2, a.width))
    kernel = lanes_kernel(a.width)
    args = (net.R, nodes, img, inv_n, zmax, net.edges, p[P.K_E], p[P.C0], p[P.K_B])
    args += (fslot, mu, dmu, energy)
    kernel(*args)
    t_lanes = best_of(kernel, args, a.repeat)

    # the package's pass, to the bit: chemical potentials and every complete slot
    wrong = 0
    for m, f in enumerate(order):
        b, lane = divmod(m, a.width)
        z = int(net.Z[f])
        wrong += int(np.count_nonzero(mu[b, 1:z, lane] != ws.mu[f, 1:z]))
        for k in range(max(z - 2, 0)):
            i, c = net.fib_nodes[f, k], ws.fib_col[f, k]
            wrong += int(not np.array_equal(fslot[b, k, :, lane], ws.fnode[i, c]))
    lib = kernel.overloads[kernel.signatures[0]].library
    asm = lib.get_asm_str() + "".join(x.get_asm_str() for x in lib._linking_libraries)
    counts = {k: len(re.findall(rf"\b{k}\b", asm)) for k in ("vsqrtpd", "vdivpd", "vsqrtsd")}
    print(
        f"L = {a.L:g}, {strands} strands, width {a.width}, "
        f"{'fibers by slip-link count' if a.by_z else 'fibers in Morton order'}, 1 thread"
    )
    print(
        f"  package's force pass {t_ref / strands * 1e9:6.1f} ns/strand\n"
        f"  lanes prototype      {t_lanes / strands * 1e9:6.1f} ns/strand  "
        f"({t_ref / t_lanes:.2f}x the package's speed)\n"
        f"  values different from the package's pass: {wrong}\n"
        f"  vector square roots / divisions in its loop: {counts['vsqrtpd']} / "
        f"{counts['vdivpd']} (scalar square roots {counts['vsqrtsd']})"
    )


if __name__ == "__main__":
    main()
