r"""The contact search of the topology pass: every strand within the cutoff of a probe.

A dangling end that asks for a new slip-link (n_e > hi on a fiber with Z >= 2, see
:mod:`~fibernet.kernels.topology`) sends a probe ``P = R_end + r0 t``, t the outward
unit vector of its end strand (:func:`collect_probes`). The creation needs, for each
probe, every strand of another fiber closer than ``cutoff`` to P, with the closest
point Q on it and its parameter tau along the strand.

Turned around: the probes are few (the ends that ask for a link, a few hundred per
pass on the paper system) and the strands many, so the probes go into a cell grid
(:func:`cell_grid`, cells at least ``PROBE_CELL`` cutoffs wide; :func:`bin_probes`
sorts them by cell) and every strand, one fiber per thread (:func:`strand_hits`),
meets the probes in the cells its bounding box (grown by the cutoff) overlaps. That
is one parallel sweep over the strands per pass, with no per-pass cell list of the
whole network; every strand closer than the cutoff to a probe is a candidate,
exactly (no sampling). The hits go into a few rows per fiber; fibers with more are
searched again, in parallel, into scratch of the right size, and
:func:`group_candidates` hands them on grouped by probe, in (fiber, strand) order,
whatever the row and thread counts.

Images: no minimum image is taken. A strand runs from its first node, wrapped into
the box, along its true vector (``strand_vector`` with the strand's stored image,
:mod:`~fibernet.kernels.geometry`), and the probe grid is walked in the unfolded
frame of that strand (:func:`_fold`: an unfolded cell index as a cell of the box
and the box image it lies in), so each probe is met in the image next to the strand.
A hit stores that image; the creation makes ``Q - P`` in that frame again from it
(:func:`closest_offset`, the search's own arithmetic) and places Q from the unwrapped
probe without an image either.
"""

import numpy as np
from numba import njit, prange

from . import params as P
from .geometry import cell_component, strand_vector, wrap_component

# a hit's numbers: (probe, strand, image k of the probe) and (tau, distance)
HIT_INTS = 5
HIT_FLOATS = 2

# probe-grid cell width, in units of the cutoff: wide enough that a strand's grown
# bounding box meets few cells, narrow enough that a cell holds few probes
PROBE_CELL = 3.0


@njit(cache=True, nogil=True)
def cell_grid(edges, width, ncell):
    """Cells per edge, each at least ``width`` wide; returns the cell count."""
    for a in range(3):
        ncell[a] = max(1, int(edges[a] / width))
    return ncell[0] * ncell[1] * ncell[2]


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def collect_probes(net, p, topo):
    """Probe points of every dangling end that asks for a new slip-link; returns their count.

    Written into ``topo`` (TopoScratch; ``changed`` read): ``q_of[f, side]`` is the
    probe id of fiber f's left (0) / right (1) end, -1 when that end asks for nothing
    and -2 for a zero-length end strand (no direction). Probe q belongs to fiber
    ``q_f[q]`` and sits at ``q_P[q] = R_end + r0 t``. ``net`` (NetArrays) is read.
    """
    R, edges, fib_nodes, Z, fn, fimg = net.R, net.edges, net.fib_nodes, net.Z, net.fn, net.fimg
    changed, q_f, q_P, q_of = topo.changed, topo.q_f, topo.q_P, topo.q_of
    hi = p[P.END_HI]
    r0 = p[P.R0]
    nq = 0
    for f in range(Z.shape[0]):
        q_of[f, 0] = -1
        q_of[f, 1] = -1
        z = Z[f]
        if changed[f] or z < 2:
            continue
        for side in range(2):
            if fn[f, 0 if side == 0 else z] <= hi:
                continue
            ks = 0 if side == 0 else z - 1
            js = 1 if side == 0 else z - 1
            i = fib_nodes[f, ks]
            ia = fib_nodes[f, js - 1]
            ib = fib_nodes[f, js]
            t0 = strand_vector(R[ia, 0], R[ib, 0], fimg[f, js, 0], edges[0])
            t1 = strand_vector(R[ia, 1], R[ib, 1], fimg[f, js, 1], edges[1])
            t2 = strand_vector(R[ia, 2], R[ib, 2], fimg[f, js, 2], edges[2])
            if side == 0:
                # outward: away from the neighbouring slot along the end strand
                t0 = -t0
                t1 = -t1
                t2 = -t2
            rr = t0 * t0 + t1 * t1 + t2 * t2
            if rr == 0.0:
                q_of[f, side] = -2
                continue
            r = np.sqrt(rr)
            q_P[nq, 0] = R[i, 0] + r0 * t0 / r
            q_P[nq, 1] = R[i, 1] + r0 * t1 / r
            q_P[nq, 2] = R[i, 2] + r0 * t2 / r
            q_f[nq] = f
            q_of[f, side] = nq
            nq += 1
    return nq


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def bin_probes(topo, nq, edges, ncell, cell_start):
    """Probes wrapped into the box and sorted by cell: the probes of cell c are rows
    ``cell_start[c]:cell_start[c+1]`` of ``topo.q_w`` (wrapped position, then the
    fiber id as a float) with ids ``topo.q_order``, in increasing id order. Sorted rows
    keep the strand sweep's inner loop on contiguous memory. Reads the first ``nq``
    probes ``topo.q_P``/``q_f``; ``ncell`` (3,) cells per edge, ``cell_start``
    (cells + 1,) written."""
    q_P, q_f, q_w, q_order = topo.q_P, topo.q_f, topo.q_w, topo.q_order
    ncells = ncell[0] * ncell[1] * ncell[2]
    for c in range(ncells + 1):
        cell_start[c] = 0
    cid = np.empty(nq, np.int64)
    y = np.empty((nq, 3))
    for q in range(nq):
        ci = 0
        for a in range(3):
            y[q, a] = wrap_component(q_P[q, a], edges[a])
            ci = ci * ncell[a] + cell_component(y[q, a], edges[a], ncell[a])
        cid[q] = ci
        cell_start[ci + 1] += 1
    for c in range(ncells):
        cell_start[c + 1] += cell_start[c]
    for q in range(nq):
        k = cell_start[cid[q]]
        q_order[k] = q
        for a in range(3):
            q_w[k, a] = y[q, a]
        q_w[k, 3] = q_f[q]
        cell_start[cid[q]] = k + 1
    for c in range(ncells, 0, -1):
        cell_start[c] = cell_start[c - 1]
    cell_start[0] = 0


@njit(cache=True, inline="always")
def _fold(i, n):
    """Unfolded cell index i as (cell c in 0..n-1, box image k): i = c + k n."""
    if i >= 0 and i < n:
        return i, 0
    if i < 0 and i >= -n:
        return i + n, -1
    if i >= n and i < 2 * n:
        return i - n, 1
    c = i % n
    return c, (i - c) // n


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def _fiber_hits(
    g, R, edges, fib_nodes, Z, fimg, rc, ncell, cell_start, q_order, q_w, skip, out_i, out_x
):
    """Every (probe, strand of fiber g) pair closer than rc; returns how many.

    The strand's bounding box, grown by rc, is walked cell by cell of the probe grid
    (``ncell``, ``cell_start`` and the sorted probes ``q_w``/``q_order`` of
    :func:`bin_probes`) in the unfolded frame, so each probe is met in the image next
    to the strand and no minimum image is needed. Hit h (stored from the ``skip``-th
    on, while it fits the rows of ``out_i``) is ``out_i[h - skip] = (probe, strand j,
    k)`` with k (3 ints) the box image of the probe met, and ``out_x[h - skip] =
    (tau, distance)`` with tau the parameter of the strand's closest point Q: Q - P
    is :func:`closest_offset` of these, not stored (24 bytes of each row). The network
    arrays come one by one, not as a record: this runs once per fiber inside parallel
    loops, where each field taken from a record would cost an atomic reference count
    (:mod:`~fibernet.kernels.state`).
    """
    cap = out_i.shape[0]
    w0 = edges[0] / ncell[0]
    w1 = edges[1] / ncell[1]
    w2 = edges[2] / ncell[2]
    h = 0
    for j in range(1, Z[g]):
        ia = fib_nodes[g, j - 1]
        ib = fib_nodes[g, j]
        a0 = wrap_component(R[ia, 0], edges[0])
        a1 = wrap_component(R[ia, 1], edges[1])
        a2 = wrap_component(R[ia, 2], edges[2])
        d0 = strand_vector(R[ia, 0], R[ib, 0], fimg[g, j, 0], edges[0])
        d1 = strand_vector(R[ia, 1], R[ib, 1], fimg[g, j, 1], edges[1])
        d2 = strand_vector(R[ia, 2], R[ib, 2], fimg[g, j, 2], edges[2])
        dd = d0 * d0 + d1 * d1 + d2 * d2
        idd = 1.0 / dd if dd > 0.0 else 0.0
        # a probe closer than rc to the strand is within rc + l/2 of its midpoint
        m0 = a0 + 0.5 * d0
        m1 = a1 + 0.5 * d1
        m2 = a2 + 0.5 * d2
        reach = rc + 0.5 * np.sqrt(dd)
        reach2 = reach * reach
        x0 = int(np.floor((min(a0, a0 + d0) - rc) / w0))
        x1 = int(np.floor((max(a0, a0 + d0) + rc) / w0))
        y0 = int(np.floor((min(a1, a1 + d1) - rc) / w1))
        y1 = int(np.floor((max(a1, a1 + d1) + rc) / w1))
        z0 = int(np.floor((min(a2, a2 + d2) - rc) / w2))
        z1 = int(np.floor((max(a2, a2 + d2) + rc) / w2))
        nz = ncell[2]
        for ix in range(x0, x1 + 1):
            cx, kx = _fold(ix, ncell[0])
            sx = kx * edges[0]  # the box shift of that image
            for iy in range(y0, y1 + 1):
                cy, ky = _fold(iy, ncell[1])
                sy = ky * edges[1]
                col = (cx * ncell[1] + cy) * nz
                # the z cells of one column are consecutive in cell order: walk the
                # strand's z range as runs that do not cross the box, one probe range each
                iz = z0
                while iz <= z1:
                    cz, kz = _fold(iz, nz)
                    sz = kz * edges[2]
                    run = min(z1 - iz, nz - 1 - cz)
                    for e in range(cell_start[col + cz], cell_start[col + cz + run + 1]):
                        p0 = q_w[e, 0] + sx
                        p1 = q_w[e, 1] + sy
                        p2 = q_w[e, 2] + sz
                        e0 = p0 - m0
                        e1 = p1 - m1
                        e2 = p2 - m2
                        if e0 * e0 + e1 * e1 + e2 * e2 > reach2 or q_w[e, 3] == g:
                            continue
                        # strand start relative to the probe's image next to it
                        r0_ = a0 - p0
                        r1_ = a1 - p1
                        r2_ = a2 - p2
                        tau = -(r0_ * d0 + r1_ * d1 + r2_ * d2) * idd
                        if tau < 0.0:
                            tau = 0.0
                        elif tau > 1.0:
                            tau = 1.0
                        v0 = r0_ + tau * d0
                        v1 = r1_ + tau * d1
                        v2 = r2_ + tau * d2
                        dist = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
                        if dist < rc:
                            r = h - skip
                            if r >= 0 and r < cap:
                                out_i[r, 0] = q_order[e]
                                out_i[r, 1] = j
                                out_i[r, 2] = kx
                                out_i[r, 3] = ky
                                out_i[r, 4] = kz
                                out_x[r, 0] = tau
                                out_x[r, 1] = dist
                            h += 1
                    iz += run + 1
    return h


@njit(cache=True, parallel=True, nogil=True, no_cpython_wrapper=True)
def fiber_hits(fibers, skip, off, out_i, out_x, counts, net, topo, rc, ncell, cell_start):
    """Hits of the fibers ``fibers``, one fiber per thread: fiber ``fibers[m]``'s from
    its ``skip``-th on into rows ``off[m]:off[m+1]`` of ``out_i``/``out_x`` (more than
    those rows hold are counted, not stored), and ``counts[m]`` = all its hits.
    Independent of the thread count. One parallel kernel for the first search and the
    overflow's (:func:`strand_hits`, :func:`group_candidates`): each parallel kernel
    costs a first run 1.5-2 s of compilation (docs/performance.md)."""
    # every array the loop uses taken out of the records before it (kernels/state.py)
    R, edges, fib_nodes, Z, fimg = net.R, net.edges, net.fib_nodes, net.Z, net.fimg
    q_order, q_w = topo.q_order, topo.q_w
    for m in prange(fibers.shape[0]):
        counts[m] = _fiber_hits(
            fibers[m],
            R,
            edges,
            fib_nodes,
            Z,
            fimg,
            rc,
            ncell,
            cell_start,
            q_order,
            q_w,
            skip,
            out_i[off[m] : off[m + 1]],
            out_x[off[m] : off[m + 1]],
        )


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def strand_hits(net, topo, rc, ncell, cell_start):
    """Probe hits of every fiber g into its own rows ``topo.hit_i[g]``/``hit_x[g]``
    (``hit_n[g]`` counts them; more than the rows hold are counted, not stored)."""
    nf = net.Z.shape[0]
    rows = topo.hit_i.shape[1]
    fiber_hits(
        np.arange(nf),
        np.int64(0),
        np.arange(nf + 1) * rows,
        topo.hit_i.reshape((nf * rows, HIT_INTS)),
        topo.hit_x.reshape((nf * rows, HIT_FLOATS)),
        topo.hit_n,
        net,
        topo,
        rc,
        ncell,
        cell_start,
    )


@njit(cache=True, inline="always")
def candidate_x(hit_x, ov_x, g, ref, a):
    """Number ``a`` (0: tau, 1: distance, as in :func:`_fiber_hits`) of a candidate of
    fiber ``g`` whose hit is at ``ref`` (:func:`group_candidates`)."""
    if ref >= 0:
        return hit_x[g, ref, a]
    return ov_x[-1 - ref, a]


@njit(cache=True, inline="always")
def candidate_i(hit_i, ov_i, g, ref, a):
    """Integer ``a`` (0: probe, 1: strand, 2-4: image, as in :func:`_fiber_hits`) of a
    candidate of fiber ``g`` whose hit is at ``ref`` (:func:`group_candidates`)."""
    if ref >= 0:
        return hit_i[g, ref, a]
    return ov_i[-1 - ref, a]


@njit(cache=True, inline="always")
def closest_offset(R, edges, fib_nodes, fimg, g, j, P, k, tau, a):
    """Component ``a`` of Q - P for probe position ``P`` (3,) and strand j of fiber g,
    Q its point at ``tau``, the probe met in box image ``k`` (3 ints) of its wrapped
    position: the arithmetic of :func:`_fiber_hits`, operation for operation, so the
    value is the one that found the hit, to the bit."""
    ia = fib_nodes[g, j - 1]
    ib = fib_nodes[g, j]
    a_w = wrap_component(R[ia, a], edges[a])
    d = strand_vector(R[ia, a], R[ib, a], fimg[g, j, a], edges[a])
    p = wrap_component(P[a], edges[a]) + k * edges[a]
    return (a_w - p) + tau * d


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def group_candidates(nq, net, topo, rc, ncell, cell_start):
    """Hits of :func:`strand_hits` (in ``topo``) grouped by probe, each group in
    (fiber, strand) order.

    Returns ``(start, cg, cd, cref, ov_i, ov_x)``: probe q's candidates are rows
    ``start[q]:start[q+1]`` with fiber ``cg``, distance ``cd`` and, where its numbers
    of :func:`_fiber_hits` are (its strand among them), ``cref``: row ``cref`` of fiber
    ``cg``'s ``topo.hit_i``/``hit_x`` for ``cref >= 0``, else row ``-1 - cref`` of
    ``ov_i``/``ov_x`` (:func:`candidate_i`, :func:`candidate_x`). Fibers whose hits
    overflowed their rows are searched again (in parallel) for the hits past them, into
    ``ov_i``/``ov_x``. Only the distance, which the creation pass reads for every
    candidate, is copied: early in a relaxation a pass has ~50 hits per probe, most of
    its fibers overflow, and a copy of every hit's numbers was the largest array of
    the run at 64^3. 16 bytes a candidate (int32 fiber and reference, float distance):
    these are the peak memory of a run's first topology passes (docs/performance.md).
    """
    nf = net.Z.shape[0]
    hit_i, hit_x, hit_n = topo.hit_i, topo.hit_x, topo.hit_n
    cap = hit_i.shape[1]
    n_over = 0
    for g in range(nf):
        if hit_n[g] > cap:
            n_over += 1
    over = np.empty(n_over, np.int64)
    off = np.zeros(n_over + 1, np.int64)
    where = np.full(nf, -1, np.int64)
    m = 0
    for g in range(nf):
        if hit_n[g] > cap:
            over[m] = g
            where[g] = m
            off[m + 1] = off[m] + hit_n[g] - cap
            m += 1
    ov_i = np.empty((off[n_over], HIT_INTS), np.int32)
    ov_x = np.empty((off[n_over], HIT_FLOATS))
    if n_over > 0:
        counts = np.empty(n_over, np.int64)  # hit_n's again
        fiber_hits(over, np.int64(cap), off, ov_i, ov_x, counts, net, topo, rc, ncell, cell_start)
    start = np.zeros(nq + 1, np.int64)
    for g in range(nf):
        for k in range(min(hit_n[g], cap)):
            start[hit_i[g, k, 0] + 1] += 1
        if where[g] >= 0:
            for k in range(off[where[g]], off[where[g] + 1]):
                start[ov_i[k, 0] + 1] += 1
    for q in range(nq):
        start[q + 1] += start[q]
    total = start[nq]
    cg = np.empty(total, np.int32)
    cd = np.empty(total)
    cref = np.empty(total, np.int32)
    cur = start[:nq].copy()
    # a fiber's hits in its rows, then those past them: two loops without a branch per
    # hit (one loop with the branch took 0.59 ms on the paper system, these 0.16)
    for g in range(nf):
        for k in range(min(hit_n[g], cap)):
            q = hit_i[g, k, 0]
            r = cur[q]
            cur[q] = r + 1
            cg[r] = g
            cd[r] = hit_x[g, k, 1]
            cref[r] = k
        w = where[g]
        for k in range(cap, hit_n[g]):
            e = off[w] + k - cap
            q = ov_i[e, 0]
            r = cur[q]
            cur[q] = r + 1
            cg[r] = g
            cd[r] = ov_x[e, 1]
            cref[r] = -1 - e
    return start, cg, cd, cref, ov_i, ov_x
