r"""Slip-link removal and creation at dangling ends.

Per fiber f the slip-links sit in ``fib_nodes[f, 0:Z]``; the entries
``fn[f, 0:Z+1]`` are: 0 = left dangling end, j = 1..Z-1 the strand between slots j-1
and j, Z = right dangling end. ``fimg[f, j]`` is the strand's integer image vector
(zero for ends). Each node i records its two fibers ``node_fib[i]`` and its slot on
each ``node_slot[i]``.

Removal (end n_e < lo): the end slip-link goes; on both fibers it joins the two
entries beside it into one (n summed, images summed), which on its own fiber makes
the end strand part of the dangling end.

Creation (end n_e > hi, Z >= 2): probe ``P = R_end + r0 t`` with t the outward unit
vector of the end strand; the partner is the nearest strand of another fiber
within ``cutoff`` of P; the new slip-link sits at the closest point Q
on it, splitting its n in proportion; the new end strand takes ``|Q - R_end| / c0``
from the dangling end. Guards: strands beside the end slip-link are excluded;
the new strand and both halves must keep n >= n_min and the new end n >= lo; each
fiber changes at most once per pass, and strands of fibers changed in this pass
are skipped (their indices and geometry are no longer those of the search).

The candidate strands of the creations come from the contact search
(:mod:`~fibernet.kernels.search`): every strand of another fiber closer than
``cutoff`` to a probe, exactly, found by one parallel sweep of the strands past
the probes.
"""

import numpy as np
from numba import njit

from . import params as P
from .geometry import image_of, strand_vector, wrap_component
from .search import (
    PROBE_CELL,
    bin_probes,
    candidate_i,
    candidate_x,
    cell_grid,
    closest_offset,
    collect_probes,
    group_candidates,
    strand_hits,
)
from .state import FREE, NEXT_TAG, USED

# counters[...] indices
REMOVED = 0
CREATED = 1
REJECTED = 2
UNMATCHED = 3  # creation attempts that found no strand within the cutoff
N_COUNTERS = 4


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def remove_slot(net, f, k):
    """Take slot k out of fiber f: entries k and k+1 merge, later slots shift left.

    ``net`` (NetArrays): writes ``fib_nodes``, ``Z``, ``fn``, ``fimg``, ``node_slot``.
    """
    fib_nodes, Z, fn, fimg = net.fib_nodes, net.Z, net.fn, net.fimg
    node_slot, node_fib = net.node_slot, net.node_fib
    z = Z[f]
    fn[f, k] += fn[f, k + 1]
    for a in range(3):
        fimg[f, k, a] += fimg[f, k + 1, a]
    for j in range(k + 1, z):
        fn[f, j] = fn[f, j + 1]
        for a in range(3):
            fimg[f, j, a] = fimg[f, j + 1, a]
    for s in range(k, z - 1):
        i = fib_nodes[f, s + 1]
        fib_nodes[f, s] = i
        if node_fib[i, 0] == f and node_slot[i, 0] == s + 1:
            node_slot[i, 0] = s
        else:
            node_slot[i, 1] = s
    fib_nodes[f, z - 1] = -1
    fn[f, z] = 0.0
    z -= 1
    Z[f] = z
    # ends have no position: keep their image zero
    for a in range(3):
        fimg[f, 0, a] = 0
        fimg[f, z, a] = 0


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def insert_slot(net, f, k, node, n_left, n_right, img_left, img_right, side):
    """Put ``node`` at slot k of fiber f, splitting entry k into (n_left, n_right).

    Entry k becomes the part before the node and entry k+1 the part after it,
    with image vectors ``img_left``/``img_right`` ((3,) int32); ``side`` (0/1) says
    which column of ``node_fib``/``node_slot`` of the new node refers to fiber f.
    ``net`` (NetArrays): writes ``fib_nodes``, ``Z``, ``fn``, ``fimg``, ``node_slot``,
    ``node_fib``.
    """
    fib_nodes, Z, fn, fimg = net.fib_nodes, net.Z, net.fn, net.fimg
    node_slot, node_fib = net.node_slot, net.node_fib
    z = Z[f]
    for j in range(z, k, -1):
        fn[f, j + 1] = fn[f, j]
        for a in range(3):
            fimg[f, j + 1, a] = fimg[f, j, a]
    for s in range(z - 1, k - 1, -1):
        i = fib_nodes[f, s]
        fib_nodes[f, s + 1] = i
        if node_fib[i, 0] == f and node_slot[i, 0] == s:
            node_slot[i, 0] = s + 1
        else:
            node_slot[i, 1] = s + 1
    fib_nodes[f, k] = node
    fn[f, k] = n_left
    fn[f, k + 1] = n_right
    for a in range(3):
        fimg[f, k, a] = img_left[a]
        fimg[f, k + 1, a] = img_right[a]
    node_fib[node, side] = f
    node_slot[node, side] = k
    Z[f] = z + 1


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def remove_node(net, i):
    """Remove slip-link i from both its fibers and put its id on the free list."""
    node_fib = net.node_fib
    meta = net.meta
    f1 = node_fib[i, 0]
    f2 = node_fib[i, 1]
    remove_slot(net, f1, net.node_slot[i, 0])
    remove_slot(net, f2, net.node_slot[i, 1])
    net.node_alive[i] = False
    node_fib[i, 0] = -1
    node_fib[i, 1] = -1
    net.free_nodes[meta[FREE]] = i
    meta[FREE] += 1


@njit(cache=True, inline="always")
def new_node(net):
    """A node id for a new slip-link, alive and tagged: the last freed id, else the
    next never-used one (the caller has checked that one is there)."""
    meta = net.meta
    if meta[FREE] > 0:
        meta[FREE] -= 1
        m = net.free_nodes[meta[FREE]]
    else:
        m = meta[USED]
        meta[USED] += 1
    net.node_alive[m] = True
    net.node_tag[m] = meta[NEXT_TAG]
    meta[NEXT_TAG] += 1
    return m


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def removal_pass(net, p, topo):
    """Remove end slip-links whose dangling end n fell below the window.

    ``net`` (NetArrays) read and written; ``topo`` (TopoScratch): ``changed`` and
    ``counters`` read and written.
    """
    fib_nodes, Z, fn, node_fib = net.fib_nodes, net.Z, net.fn, net.node_fib
    changed = topo.changed
    lo = p[P.END_LO]
    for f in range(Z.shape[0]):
        if changed[f] or Z[f] == 0:
            continue
        z = Z[f]
        k = -1
        if fn[f, 0] < lo:
            k = 0
        elif fn[f, z] < lo:
            k = z - 1
        if k < 0:
            continue
        i = fib_nodes[f, k]
        g = node_fib[i, 0] if node_fib[i, 0] != f else node_fib[i, 1]
        if changed[g]:
            continue
        remove_node(net, i)
        changed[f] = True
        changed[g] = True
        topo.counters[REMOVED] += 1


@njit(cache=True, nogil=True, no_cpython_wrapper=True)
def creation_pass(net, p, topo, start, cg, cd, cref, ov_i, ov_x):
    """Create slip-links at dangling ends whose n exceeds the window (see module doc).

    Fibers are taken in order; each probe takes its nearest candidate strand that is
    still valid now: on a fiber not changed in this pass (so its strand index and
    geometry are those of the search) and not beside the end link. Ties go to the
    first candidate in (fiber, strand) order. Candidates ``(start, cg, cd, cref,
    ov_i, ov_x)`` as :func:`group_candidates` returns them, their numbers (the strand's
    index among them) in ``topo.hit_i``/``hit_x`` or ``ov_i``/``ov_x``; ``net`` read
    and written; ``topo``: probes and hits read, ``changed`` and ``counters`` read and
    written.
    """
    R, edges, fib_nodes, Z, fn, fimg = net.R, net.edges, net.fib_nodes, net.Z, net.fn, net.fimg
    node_slot, node_fib = net.node_slot, net.node_fib
    changed, counters, q_of, q_P = topo.changed, topo.counters, topo.q_of, topo.q_P
    hit_i, hit_x = topo.hit_i, topo.hit_x
    lo = p[P.END_LO]
    hi = p[P.END_HI]
    n_min = p[P.N_MIN]
    c0 = p[P.C0]
    Q = np.empty(3)
    t = np.empty(3)
    img_a = np.empty(3, np.int32)
    img_b = np.empty(3, np.int32)
    img_new = np.empty(3, np.int32)
    img0 = np.zeros(3, np.int32)
    for f in range(Z.shape[0]):
        if changed[f] or Z[f] < 2:
            continue
        for side in range(2):
            z = Z[f]
            ent = 0 if side == 0 else z
            q = q_of[f, side]
            if q == -1 or fn[f, ent] <= hi:
                continue
            if q == -2:
                counters[REJECTED] += 1
                continue
            ks = 0 if side == 0 else z - 1
            i = fib_nodes[f, ks]
            # the partner fiber of the end link, and its strands beside that link
            col = 0 if node_fib[i, 0] != f else 1
            g_ex = node_fib[i, col]
            s_ex = node_slot[i, col]
            best = -1
            for m in range(start[q], start[q + 1]):
                gm = cg[m]
                if changed[gm]:
                    continue
                if gm == g_ex:  # the strand read from its hit only here: rare
                    jm = candidate_i(hit_i, ov_i, gm, cref[m], 1)
                    if jm == s_ex or jm == s_ex + 1:
                        continue
                if best < 0 or cd[m] < cd[best]:
                    best = m
            if best < 0:
                counters[UNMATCHED] += 1
                continue
            g = cg[best]
            ref = cref[best]
            j = candidate_i(hit_i, ov_i, g, ref, 1)
            tau = candidate_x(hit_x, ov_x, g, ref, 0)
            for a in range(3):
                # Q in the frame of P = R_i + r0 t, so Q - R_i needs no image
                k = candidate_i(hit_i, ov_i, g, ref, 2 + a)
                Q[a] = q_P[q, a] + closest_offset(
                    R, edges, fib_nodes, fimg, g, j, q_P[q], k, tau, a
                )
            ll = 0.0
            for a in range(3):
                x = Q[a] - R[i, a]
                t[a] = x
                ll += x * x
            n_new = np.sqrt(ll) / c0
            n_g = fn[g, j]
            n_left = tau * n_g
            n_right = n_g - n_left
            n_end = fn[f, ent] - n_new
            if n_new < n_min or n_left < n_min or n_right < n_min or n_end < lo:
                counters[REJECTED] += 1
                continue
            m = new_node(net)
            for a in range(3):
                R[m, a] = wrap_component(R[i, a] + t[a], edges[a])
            # split the partner strand: true vectors tau*d and (1-tau)*d
            ia = fib_nodes[g, j - 1]
            ib = fib_nodes[g, j]
            for a in range(3):
                d = strand_vector(R[ia, a], R[ib, a], fimg[g, j, a], edges[a])
                img_a[a] = np.int32(image_of(tau * d, R[ia, a], R[m, a], edges[a]))
                img_b[a] = fimg[g, j, a] - img_a[a]
            # every call with int64 values, none a literal: one compiled specialisation
            insert_slot(
                net, np.int64(g), np.int64(j), m, n_left, n_right, img_a, img_b, np.int64(1)
            )
            # the new strand on fiber f between the new link and the old end link
            if side == 0:
                for a in range(3):
                    # true vector m -> i is -t
                    img_new[a] = np.int32(image_of(-t[a], R[m, a], R[i, a], edges[a]))
                insert_slot(net, f, np.int64(0), m, n_end, n_new, img0, img_new, np.int64(0))
            else:
                for a in range(3):
                    img_new[a] = np.int32(image_of(t[a], R[i, a], R[m, a], edges[a]))
                insert_slot(net, f, np.int64(z), m, n_new, n_end, img_new, img0, np.int64(0))
            changed[f] = True
            changed[g] = True
            counters[CREATED] += 1
            break


@njit(cache=True, nogil=True)
def renumber(net):
    """Give the live slip-links the ids 0..N-1 in order of first appearance along the
    fibers (fiber 0's slots, then fiber 1's not yet numbered, ...), the order the build
    gives them (build.assemble), so that each fiber's nodes sit together in memory again.

    Slip-links made by topology passes take freed ids or ids past the high-water mark,
    far from their fibers' other nodes; the fiber pass then gathers positions and
    scatters forces across memory (docs/performance.md, "node ids back in fiber
    order"). Rewrites ``R``, ``node_alive``, ``node_fib``, ``node_slot``, ``node_tag``
    (a slip-link keeps its tag) and ``fib_nodes``; the free list empties, ids from N up
    are unused (``meta[USED] = N``). Every slip-link keeps its position, fibers, slots
    and tag, every fiber its fractions and images: only the ids change.
    """
    R, alive, node_fib, node_slot, tag = (
        net.R,
        net.node_alive,
        net.node_fib,
        net.node_slot,
        net.node_tag,
    )
    fib_nodes, Z, meta = net.fib_nodes, net.Z, net.meta
    used = meta[USED]
    new_of = np.full(used, -1, np.int64)
    k = 0
    for f in range(Z.shape[0]):
        for s in range(Z[f]):
            i = fib_nodes[f, s]
            if new_of[i] < 0:
                new_of[i] = k
                k += 1
    R0 = R[:used].copy()
    fib0 = node_fib[:used].copy()
    slot0 = node_slot[:used].copy()
    tag0 = tag[:used].copy()
    for i in range(used):
        j = new_of[i]
        if j >= 0:
            for a in range(3):
                R[j, a] = R0[i, a]
            node_fib[j, 0] = fib0[i, 0]
            node_fib[j, 1] = fib0[i, 1]
            node_slot[j, 0] = slot0[i, 0]
            node_slot[j, 1] = slot0[i, 1]
            tag[j] = tag0[i]
    for j in range(used):
        alive[j] = j < k
        if j >= k:
            node_fib[j, 0] = -1
            node_fib[j, 1] = -1
            node_slot[j, 0] = -1
            node_slot[j, 1] = -1
            tag[j] = -1
    for f in range(Z.shape[0]):
        for s in range(Z[f]):
            fib_nodes[f, s] = new_of[fib_nodes[f, s]]
    meta[USED] = k
    meta[FREE] = 0


@njit(cache=True, nogil=True)
def topology_pass(net, p, topo):
    """One pass: removals, then creations found by one sweep of the strands past the probes.

    ``net`` (:class:`~fibernet.kernels.state.NetArrays`) is edited in place; ``topo``
    (:class:`~fibernet.kernels.state.TopoScratch`) is the caller's scratch, reused
    across passes: probe arrays of 2 per fiber (``q_f``, ``q_P``, ``q_w``,
    ``q_order``; ``q_of`` per fiber and side), hit rows per fiber (``hit_i``,
    ``hit_x``, ``hit_n``), ``changed`` per fiber, and ``counters`` (added to).
    """
    nf = net.Z.shape[0]
    for f in range(nf):
        topo.changed[f] = False
    removal_pass(net, p, topo)
    nq = collect_probes(net, p, topo)
    if nq == 0:
        # nothing can be created, so every end with a zero-length strand is a rejection
        for f in range(nf):
            for side in range(2):
                if topo.q_of[f, side] == -2:
                    topo.counters[REJECTED] += 1
        return
    rc = p[P.CUTOFF]
    ncell = np.empty(3, np.int64)
    ncells = cell_grid(net.edges, PROBE_CELL * rc, ncell)
    cell_start = np.empty(ncells + 1, np.int64)
    bin_probes(topo, nq, net.edges, ncell, cell_start)
    strand_hits(net, topo, rc, ncell, cell_start)
    cands = group_candidates(nq, net, topo, rc, ncell, cell_start)
    creation_pass(net, p, topo, *cands)
