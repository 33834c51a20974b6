"""Contacts between straight rods in a periodic box (initial network).

Rods are ``c_i + s u_i`` with ``s`` in ``[-l_i/2, l_i/2]`` (``lengths[i] = l_i``, one
per rod). Candidate pairs come from a cell list of sample points spaced at most ``h``
along each rod: two rods closer than D have samples closer than ``D + h``, so with
cell widths >= D + h the 27 neighbouring cells hold every candidate.
"""

import numpy as np
from numba import njit

from .geometry import cell_component, image_of, minimum_image, wrap_component


@njit(cache=True, nogil=True)
def segment_closest(c1, u1, h1, c2, u2, h2):
    """Closest approach of segments ``c1 + s u1`` (|s| <= h1), ``c2 + t u2`` (|t| <= h2).

    Unit directions. Returns ``(distance, s, t)``. Clamp-and-recompute on the convex
    quadratic: unconstrained s, clamp; t from s, clamp; s from t, clamp.
    """
    w0 = c1[0] - c2[0]
    w1 = c1[1] - c2[1]
    w2 = c1[2] - c2[2]
    b = u1[0] * u2[0] + u1[1] * u2[1] + u1[2] * u2[2]
    d = u1[0] * w0 + u1[1] * w1 + u1[2] * w2
    e = u2[0] * w0 + u2[1] * w1 + u2[2] * w2
    den = 1.0 - b * b
    s = (b * e - d) / den if den > 1e-12 else 0.0
    s = min(max(s, -h1), h1)
    t = b * s + e
    t = min(max(t, -h2), h2)
    s = min(max(b * t - d, -h1), h1)
    x0 = w0 + s * u1[0] - t * u2[0]
    x1 = w1 + s * u1[1] - t * u2[1]
    x2 = w2 + s * u1[2] - t * u2[2]
    return np.sqrt(x0 * x0 + x1 * x1 + x2 * x2), s, t


@njit(cache=True, nogil=True)
def close_pairs(centers, dirs, lengths, edges, reach, h, out_pairs, out_geo, max_out):
    """Rod pairs (i < j, image m of rod j) whose closest approach is below ``reach``.

    Writes rows ``(i, j, mx, my, mz)`` into ``out_pairs`` and ``(distance, s_i, s_j)``
    into ``out_geo``; returns the row count, or -1 if ``max_out`` rows were not
    enough. Each contact is recorded once: only by the pair of samples nearest to
    its two closest points (that pair is always within ``reach + h``), so no
    candidate list with duplicates is ever held. Rows may still repeat when a box
    edge has fewer than three cells (neighbour cells alias); the caller dedupes.
    Rod i has ``m_i + 1`` samples, ``m_i = ceil(l_i / h)``, spacing ``l_i / m_i``;
    ``first[i]`` is its first sample's index.
    """
    nr = centers.shape[0]
    m = np.empty(nr, np.int64)
    spacing = np.empty(nr)
    first = np.empty(nr + 1, np.int64)
    first[0] = 0
    for i in range(nr):
        m[i] = int(np.ceil(lengths[i] / h))
        spacing[i] = lengths[i] / m[i]
        first[i + 1] = first[i] + m[i] + 1
    ns = first[nr]
    rod = np.empty(ns, np.int64)
    cut = reach + h
    ncell = np.empty(3, np.int64)
    for a in range(3):
        ncell[a] = max(1, int(edges[a] / cut))
    nc = ncell[0] * ncell[1] * ncell[2]
    pos = np.empty((ns, 3))
    cell = np.empty(ns, np.int64)
    start = np.zeros(nc + 1, np.int64)
    q = 0
    for i in range(nr):
        for k in range(m[i] + 1):
            s = -0.5 * lengths[i] + spacing[i] * k
            rod[q] = i
            ci = 0
            for a in range(3):
                xw = wrap_component(centers[i, a] + s * dirs[i, a], edges[a])
                pos[q, a] = xw
                ci = ci * ncell[a] + cell_component(xw, edges[a], ncell[a])
            cell[q] = ci
            start[ci + 1] += 1
            q += 1
    for c in range(nc):
        start[c + 1] += start[c]
    order = np.empty(ns, np.int64)
    cur = start[:nc].copy()
    for q in range(ns):
        order[cur[cell[q]]] = q
        cur[cell[q]] += 1
    cut2 = cut * cut
    c2 = np.empty(3)
    img = np.empty(3, np.int64)
    nout = 0
    for q in range(ns):
        i = rod[q]
        ki = q - first[i]
        hi = 0.5 * lengths[i]
        c = cell[q]
        cz = c % ncell[2]
        cy = (c // ncell[2]) % ncell[1]
        cx = c // (ncell[1] * ncell[2])
        for ox in range(-1, 2):
            for oy in range(-1, 2):
                for oz in range(-1, 2):
                    cn = (((cx + ox) % ncell[0]) * ncell[1] + (cy + oy) % ncell[1]) * ncell[2] + (
                        cz + oz
                    ) % ncell[2]
                    for pp in range(start[cn], start[cn + 1]):
                        q2 = order[pp]
                        j = rod[q2]
                        if j <= i:
                            continue
                        dd = 0.0
                        for a in range(3):
                            x = minimum_image(pos[q2, a] - pos[q, a], edges[a])
                            dd += x * x
                        if dd >= cut2:
                            continue
                        kj = q2 - first[j]
                        hj = 0.5 * lengths[j]
                        si = -hi + spacing[i] * ki
                        sj = -hj + spacing[j] * kj
                        for a in range(3):
                            # image of rod j that brings its sample next to rod i's
                            xi = centers[i, a] + si * dirs[i, a]
                            xj = centers[j, a] + sj * dirs[j, a]
                            img[a] = np.int64(image_of(0.0, xi, xj, edges[a]))
                            c2[a] = centers[j, a] + img[a] * edges[a]
                        d, s1, s2 = segment_closest(centers[i], dirs[i], hi, c2, dirs[j], hj)
                        if d >= reach:
                            continue
                        # record only from the samples nearest the closest points
                        if (
                            int(np.rint((s1 + hi) / spacing[i])) != ki
                            or int(np.rint((s2 + hj) / spacing[j])) != kj
                        ):
                            continue
                        if nout >= max_out:
                            return -1
                        out_pairs[nout, 0] = i
                        out_pairs[nout, 1] = j
                        out_pairs[nout, 2] = img[0]
                        out_pairs[nout, 3] = img[1]
                        out_pairs[nout, 4] = img[2]
                        out_geo[nout, 0] = d
                        out_geo[nout, 1] = s1
                        out_geo[nout, 2] = s2
                        nout += 1
    return nout


@njit(cache=True, nogil=True)
def greedy_contacts(order, pairs, arcs, n_rods, lengths, gap, n_target, max_per_rod):
    """Accept contacts in the given order (closest first) until ``n_target``.

    A contact is refused when it lies within ``gap`` (arc length) of a rod end or of
    a contact already accepted on either rod. Returns the accepted row indices.
    """
    cnt = np.zeros(n_rods, np.int64)
    arcs_on = np.empty((n_rods, max_per_rod))
    acc = np.empty(n_target, np.int64)
    na = 0
    for q in range(order.shape[0]):
        if na >= n_target:
            break
        k = order[q]
        i = pairs[k, 0]
        j = pairs[k, 1]
        si = arcs[k, 0]
        sj = arcs[k, 1]
        hi = 0.5 * lengths[i]
        hj = 0.5 * lengths[j]
        if si < -hi + gap or si > hi - gap or sj < -hj + gap or sj > hj - gap:
            continue
        if cnt[i] >= max_per_rod or cnt[j] >= max_per_rod:
            continue
        ok = True
        for p in range(cnt[i]):
            if abs(arcs_on[i, p] - si) < gap:
                ok = False
                break
        if ok:
            for p in range(cnt[j]):
                if abs(arcs_on[j, p] - sj) < gap:
                    ok = False
                    break
        if not ok:
            continue
        arcs_on[i, cnt[i]] = si
        cnt[i] += 1
        arcs_on[j, cnt[j]] = sj
        cnt[j] += 1
        acc[na] = k
        na += 1
    return acc[:na]
