r"""Slip-link removal and creation at dangling ends, and the strand cell list.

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
within ``cutoff`` of P (cell list); the new slip-link sits at the closest point Q
on it, splitting its n in proportion; the new end strand takes ``|Q - R_end| / c0``
from the dangling end. Guards: strands beside the end slip-link are excluded;
the new strand and both halves must keep n >= n_min and the new end n >= lo; each
fiber changes at most once per pass, and strands of fibers changed in this pass
are skipped (their indices in the cell list are stale).
"""
import numpy as np
from numba import njit

from . import params as P
from .geometry import wrap_component

# counters[...] indices
REMOVED = 0
CREATED = 1
REJECTED = 2
UNMATCHED = 3  # creation attempts that found no strand within the cutoff
N_COUNTERS = 4

# cell-list sampling step along a strand, as a fraction of the cutoff
SAMPLE_STEP = 0.5


@njit(cache=True)
def remove_slot(f, k, fib_nodes, Z, fn, fimg, node_slot, node_fib):
    """Take slot k out of fiber f: entries k and k+1 merge, later slots shift left."""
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


@njit(cache=True)
def insert_slot(f, k, node, n_left, n_right, img_left, img_right,
                fib_nodes, Z, fn, fimg, node_slot, node_fib, side):
    """Put ``node`` at slot k of fiber f, splitting entry k into (n_left, n_right).

    Entry k becomes the part before the node and entry k+1 the part after it,
    with image vectors ``img_left``/``img_right``; ``side`` (0/1) says which column
    of ``node_fib``/``node_slot`` of the new node refers to fiber f.
    """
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


@njit(cache=True)
def remove_node(i, fib_nodes, Z, fn, fimg, node_slot, node_fib, node_alive, free_nodes, meta):
    """Remove slip-link i from both its fibers and put its id on the free list."""
    f1 = node_fib[i, 0]
    f2 = node_fib[i, 1]
    remove_slot(f1, node_slot[i, 0], fib_nodes, Z, fn, fimg, node_slot, node_fib)
    remove_slot(f2, node_slot[i, 1], fib_nodes, Z, fn, fimg, node_slot, node_fib)
    node_alive[i] = False
    node_fib[i, 0] = -1
    node_fib[i, 1] = -1
    free_nodes[meta[0]] = i
    meta[0] += 1


@njit(cache=True)
def removal_pass(fib_nodes, Z, fn, fimg, node_slot, node_fib, node_alive,
                 free_nodes, meta, p, changed, counters):
    """Remove end slip-links whose dangling end n fell below the window."""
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
        remove_node(i, fib_nodes, Z, fn, fimg, node_slot, node_fib, node_alive, free_nodes, meta)
        changed[f] = True
        changed[g] = True
        counters[REMOVED] += 1


@njit(cache=True)
def count_samples(R, edges, fib_nodes, Z, fimg, h):
    """Cell-list entries the strands need now: per strand ceil(r/h) + 1 samples.

    A removal merges two strands into one of at most their summed length, so the
    count before a pass bounds the count after its removals.
    """
    total = 0
    for f in range(Z.shape[0]):
        for j in range(1, Z[f]):
            ia = fib_nodes[f, j - 1]
            ib = fib_nodes[f, j]
            rr = 0.0
            for a in range(3):
                d = R[ib, a] - R[ia, a] + fimg[f, j, a] * edges[a]
                rr += d * d
            total += int(np.ceil(np.sqrt(rr) / h)) + 1
    return total


@njit(cache=True)
def cell_grid(edges, width, ncell):
    """Cells per edge, each at least ``width`` wide; returns the cell count."""
    for a in range(3):
        ncell[a] = max(1, int(edges[a] / width))
    return ncell[0] * ncell[1] * ncell[2]


@njit(cache=True)
def build_strand_cells(R, edges, fib_nodes, Z, fimg, h, ncell, cell_start,
                       ent_f, ent_j, ent_u, ent_x, ent_c):
    """Cell list of sample points spaced <= h along every strand, stored in cell order.

    A point at parameter u (0..1) on strand (f, j) is kept with its wrapped position.
    A strand passing within ``rc`` of a point P has a sample within ``rc + h/2`` of P,
    so with cell widths >= rc + h/2 the 27 cells around P hold every candidate.
    Entries of cell c end up at ``cell_start[c]:cell_start[c+1]``. The buffers are
    the caller's (sized by ``count_samples``) and reused from pass to pass: fresh
    large arrays every pass cost more in page faults than the build itself.
    Two walks over the strands in the same order: bin (cell ids kept in ``ent_c``),
    then place each sample at its cell's cursor.
    """
    ncells = ncell[0] * ncell[1] * ncell[2]
    for c in range(ncells + 1):
        cell_start[c] = 0
    inv = np.empty(3)
    scale = np.empty(3)
    for a in range(3):
        inv[a] = 1.0 / edges[a]
        scale[a] = ncell[a] * inv[a]
    x = np.empty(3)
    for walk in range(2):
        if walk == 1:
            for c in range(ncells):
                cell_start[c + 1] += cell_start[c]
            # cell_start[c] now serves as the cursor of cell c; restored below
        e = 0
        for f in range(Z.shape[0]):
            for j in range(1, Z[f]):
                ia = fib_nodes[f, j - 1]
                ib = fib_nodes[f, j]
                d0 = R[ib, 0] - R[ia, 0] + fimg[f, j, 0] * edges[0]
                d1 = R[ib, 1] - R[ia, 1] + fimg[f, j, 1] * edges[1]
                d2 = R[ib, 2] - R[ia, 2] + fimg[f, j, 2] * edges[2]
                m = int(np.ceil(np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) / h))
                du = 1.0 / m if m > 0 else 0.0
                for q in range(m + 1):
                    u = q * du
                    x[0] = R[ia, 0] + u * d0
                    x[1] = R[ia, 1] + u * d1
                    x[2] = R[ia, 2] + u * d2
                    ci = 0
                    for a in range(3):
                        y = x[a] - edges[a] * np.floor(x[a] * inv[a])
                        if y >= edges[a] or y < 0.0:
                            y = wrap_component(x[a], edges[a])
                        x[a] = y
                        c = int(y * scale[a])
                        if c >= ncell[a]:
                            c = ncell[a] - 1
                        ci = ci * ncell[a] + c
                    if walk == 0:
                        ent_c[e] = ci
                        cell_start[ci + 1] += 1
                    else:
                        k = cell_start[ci]
                        cell_start[ci] = k + 1
                        ent_f[k] = f
                        ent_j[k] = j
                        ent_u[k] = u
                        ent_x[k, 0] = x[0]
                        ent_x[k, 1] = x[1]
                        ent_x[k, 2] = x[2]
                    e += 1
    # each cursor stopped at the next cell's start: shift back by one cell
    for c in range(ncells, 0, -1):
        cell_start[c] = cell_start[c - 1]
    cell_start[0] = 0


@njit(cache=True, inline="always")
def _neighbour_cell(i, n, L):
    """Cell index i folded into 0..n-1, with the box shift that brings it next to i."""
    if i < 0:
        return i + n, -L
    if i >= n:
        return i - n, L
    return i, 0.0


@njit(cache=True)
def _nearest_strand(Px, R, edges, fib_nodes, fimg, ncell, cell_start,
                    ent_f, ent_j, ent_u, ent_x, f_self, g_excl, j_excl0, j_excl1, changed, rc,
                    reach2, Qout):
    """Nearest strand of another fiber to point Px within rc; returns (g, j, tau, dist).

    Each of the 27 neighbour cells is visited with the box shift that brings it next
    to P's cell, so sample points need no minimum-image rounding; a cheap test on the
    stored sample position (within the sampling reach) precedes the exact
    point-segment distance. Ties keep the first candidate in cell order.
    """
    best_g = -1
    best_j = -1
    best_t = 0.0
    best_d = rc
    Pw0 = wrap_component(Px[0], edges[0])
    Pw1 = wrap_component(Px[1], edges[1])
    Pw2 = wrap_component(Px[2], edges[2])
    # P relative to its own wrapped copy: adds back to candidate points below
    o0 = Px[0] - Pw0
    o1 = Px[1] - Pw1
    o2 = Px[2] - Pw2
    cx = min(int(Pw0 / edges[0] * ncell[0]), ncell[0] - 1)
    cy = min(int(Pw1 / edges[1] * ncell[1]), ncell[1] - 1)
    cz = min(int(Pw2 / edges[2] * ncell[2]), ncell[2] - 1)
    for ox in range(-1, 2):
        ix, sx = _neighbour_cell(cx + ox, ncell[0], edges[0])
        for oy in range(-1, 2):
            iy, sy = _neighbour_cell(cy + oy, ncell[1], edges[1])
            for oz in range(-1, 2):
                iz, sz = _neighbour_cell(cz + oz, ncell[2], edges[2])
                ci = (ix * ncell[1] + iy) * ncell[2] + iz
                for e in range(cell_start[ci], cell_start[ci + 1]):
                    # sample point in P's wrapped frame
                    y0 = ent_x[e, 0] + sx - Pw0
                    y1 = ent_x[e, 1] + sy - Pw1
                    y2 = ent_x[e, 2] + sz - Pw2
                    if y0 * y0 + y1 * y1 + y2 * y2 > reach2:
                        continue
                    g = ent_f[e]
                    if g == f_self or changed[g]:
                        continue
                    j = ent_j[e]
                    if g == g_excl and (j == j_excl0 or j == j_excl1):
                        continue
                    ia = fib_nodes[g, j - 1]
                    ib = fib_nodes[g, j]
                    d0 = R[ib, 0] - R[ia, 0] + fimg[g, j, 0] * edges[0]
                    d1 = R[ib, 1] - R[ia, 1] + fimg[g, j, 1] * edges[1]
                    d2 = R[ib, 2] - R[ia, 2] + fimg[g, j, 2] * edges[2]
                    dd = d0 * d0 + d1 * d1 + d2 * d2
                    u = ent_u[e]
                    # segment start relative to P: A = sample - u d
                    a0 = y0 - u * d0
                    a1 = y1 - u * d1
                    a2 = y2 - u * d2
                    tau = -(a0 * d0 + a1 * d1 + a2 * d2) / dd if dd > 0.0 else 0.0
                    if tau < 0.0:
                        tau = 0.0
                    elif tau > 1.0:
                        tau = 1.0
                    q0 = a0 + tau * d0
                    q1 = a1 + tau * d1
                    q2 = a2 + tau * d2
                    dist = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
                    if dist < best_d:
                        best_d = dist
                        best_g = g
                        best_j = j
                        best_t = tau
                        # closest point, expressed in P's (unwrapped) frame
                        Qout[0] = Px[0] + q0
                        Qout[1] = Px[1] + q1
                        Qout[2] = Px[2] + q2
    return best_g, best_j, best_t, best_d


@njit(cache=True)
def creation_pass(R, edges, fib_nodes, Z, fn, fimg, node_slot, node_fib, node_alive,
                  free_nodes, meta, p, changed, counters,
                  ncell, cell_start, ent_f, ent_j, ent_u, ent_x):
    """Create slip-links at dangling ends whose n exceeds the window (see module doc)."""
    lo = p[P.END_LO]
    hi = p[P.END_HI]
    n_min = p[P.N_MIN]
    c0 = p[P.C0]
    r0 = p[P.R0]
    rc = p[P.CUTOFF]
    reach = rc * (1.0 + 0.5 * SAMPLE_STEP)
    reach2 = reach * reach
    Px = np.empty(3)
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
            if fn[f, ent] <= hi:
                continue
            # end slot, and the strand entry next to it
            ks = 0 if side == 0 else z - 1
            js = 1 if side == 0 else z - 1
            i = fib_nodes[f, ks]
            rr = 0.0
            for a in range(3):
                dj = R[fib_nodes[f, js], a] - R[fib_nodes[f, js - 1], a] + fimg[f, js, a] * edges[a]
                # outward: away from the neighbouring slot along the end strand
                t[a] = -dj if side == 0 else dj
                rr += t[a] * t[a]
            r = np.sqrt(rr)
            if r == 0.0:
                counters[REJECTED] += 1
                continue
            for a in range(3):
                Px[a] = R[i, a] + r0 * t[a] / r
            # the partner fiber of the end link, and its strands beside that link
            col = 0 if node_fib[i, 0] != f else 1
            g_ex = node_fib[i, col]
            s_ex = node_slot[i, col]
            g, j, tau, dist = _nearest_strand(Px, R, edges, fib_nodes, fimg, ncell, cell_start,
                                              ent_f, ent_j, ent_u, ent_x, f, g_ex, s_ex,
                                              s_ex + 1, changed, rc, reach2, Q)
            if g < 0:
                counters[UNMATCHED] += 1
                continue
            # Q is expressed in the frame of P = R_i + r0 t, so Q - R_i needs no image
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
            # allocate the node id
            if meta[0] > 0:
                meta[0] -= 1
                m = free_nodes[meta[0]]
            else:
                m = meta[1]
                meta[1] += 1
            node_alive[m] = True
            for a in range(3):
                R[m, a] = wrap_component(R[i, a] + t[a], edges[a])
            # split the partner strand: true vectors tau*d and (1-tau)*d
            ia = fib_nodes[g, j - 1]
            ib = fib_nodes[g, j]
            for a in range(3):
                d = R[ib, a] - R[ia, a] + fimg[g, j, a] * edges[a]
                s = np.rint((tau * d - (R[m, a] - R[ia, a])) / edges[a])
                img_a[a] = np.int32(s)
                img_b[a] = fimg[g, j, a] - img_a[a]
            insert_slot(g, j, m, n_left, n_right, img_a, img_b,
                        fib_nodes, Z, fn, fimg, node_slot, node_fib, 1)
            # the new strand on fiber f between the new link and the old end link
            if side == 0:
                for a in range(3):
                    # true vector m -> i is -t
                    img_new[a] = np.int32(np.rint((-t[a] - (R[i, a] - R[m, a])) / edges[a]))
                insert_slot(f, 0, m, n_end, n_new, img0, img_new,
                            fib_nodes, Z, fn, fimg, node_slot, node_fib, 0)
            else:
                for a in range(3):
                    img_new[a] = np.int32(np.rint((t[a] - (R[m, a] - R[i, a])) / edges[a]))
                insert_slot(f, z, m, n_new, n_end, img_new, img0,
                            fib_nodes, Z, fn, fimg, node_slot, node_fib, 0)
            changed[f] = True
            changed[g] = True
            counters[CREATED] += 1
            break


@njit(cache=True)
def wants_creation(Z, fn, p, changed):
    """True if some unchanged fiber with Z >= 2 has a dangling end above the window."""
    hi = p[P.END_HI]
    for f in range(Z.shape[0]):
        z = Z[f]
        if z >= 2 and not changed[f] and (fn[f, 0] > hi or fn[f, z] > hi):
            return True
    return False


@njit(cache=True)
def topology_pass(R, edges, fib_nodes, Z, fn, fimg, node_slot, node_fib, node_alive,
                  free_nodes, meta, p, changed, counters,
                  cell_start, ent_f, ent_j, ent_u, ent_x, ent_c):
    """One pass: removals, then creations against a fresh strand cell list.

    The cell-list buffers must hold ``count_samples`` entries and
    ``cell_grid`` + 1 cell starts (``run_steps`` checks before each pass).
    """
    for f in range(Z.shape[0]):
        changed[f] = False
    removal_pass(fib_nodes, Z, fn, fimg, node_slot, node_fib, node_alive,
                 free_nodes, meta, p, changed, counters)
    if not wants_creation(Z, fn, p, changed):
        return
    rc = p[P.CUTOFF]
    h = SAMPLE_STEP * rc
    ncell = np.empty(3, np.int64)
    cell_grid(edges, rc + 0.5 * h, ncell)
    build_strand_cells(R, edges, fib_nodes, Z, fimg, h, ncell, cell_start,
                       ent_f, ent_j, ent_u, ent_x, ent_c)
    creation_pass(R, edges, fib_nodes, Z, fn, fimg, node_slot, node_fib, node_alive,
                  free_nodes, meta, p, changed, counters,
                  ncell, cell_start, ent_f, ent_j, ent_u, ent_x)
