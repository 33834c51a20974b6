"""Direct tests of the initial network (fibernet/build.py) and its rod kernels
(fibernet/kernels/rods.py): the claims of their docstrings on small exact cases.

- ``segment_closest``: the closest approach of two segments, against an exact
  enumeration of the minimum of the convex quadratic over the box ``|s|, |t| <= h``.
- ``close_pairs``: every rod pair (and periodic image) closer than ``reach``, each once,
  against a brute-force loop over all pairs and images.
- ``greedy_contacts``: closest first, refusing contacts within ``gap`` (arc length) of a
  rod end or of a contact kept on either rod, until ``n_target``.
- ``find_contacts`` / ``build_network``: exactly ``N_c = F (n_t/n0 - 1) / 2`` contacts,
  the gap rule, ``D_c`` the distance of the last pair kept, closest-first order, and each
  slip-link midway between its two rods at their closest approach.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fibernet.build import (
    BuildError,
    build_network,
    contact_count,
    fiber_contour,
    fiber_count,
    find_contacts,
    random_rods,
    spatial_order,
)
from fibernet.kernels import rods as K
from helpers import small_config

IMAGES = np.array(list(itertools.product((-1, 0, 1), repeat=3)), np.int64)


# --------------------------------------------------------------------------
# independent reference computations (plain numpy, no kernel code)
# --------------------------------------------------------------------------


def exact_closest(c1, u1, h1, c2, u2, h2):
    """Closest approach of ``c1 + s u1`` and ``c2 + t u2`` (|s| <= h1, |t| <= h2),
    unit directions: the minimum of ``|w + s u1 - t u2|^2`` over the box, taken among
    the interior stationary point and the optimum on each of the four edges (the
    objective is a convex quadratic, so one of them is the minimum). Returns
    ``(distance, s, t)``."""
    c1, u1, c2, u2 = (np.asarray(x, float) for x in (c1, u1, c2, u2))
    w = c1 - c2
    b, d, e = u1 @ u2, u1 @ w, u2 @ w

    def dist(s, t):
        return float(np.linalg.norm(w + s * u1 - t * u2))

    cands = []
    if 1.0 - b * b > 1e-12:
        # grad = 0: s - b t = -d, -b s + t = e
        s, t = np.linalg.solve([[1.0, -b], [-b, 1.0]], [-d, e])
        if abs(s) <= h1 and abs(t) <= h2:
            cands.append((s, t))
    for s in (-h1, h1):
        cands.append((s, float(np.clip(b * s + e, -h2, h2))))
    for t in (-h2, h2):
        cands.append((float(np.clip(b * t - d, -h1, h1)), t))
    best = min(cands, key=lambda st: dist(*st))
    return dist(*best), float(best[0]), float(best[1])


def brute_pairs(centers, dirs, length, edges, reach):
    """{(i, j, mx, my, mz): (distance, s_i, s_j)} for every i < j and image m of rod j
    (``c_j + m * edges``) closer than ``reach``."""
    half = 0.5 * np.broadcast_to(np.asarray(length, float), (len(centers),))
    out = {}
    for i in range(len(centers)):
        for j in range(i + 1, len(centers)):
            for m in IMAGES:
                dist, s, t = exact_closest(
                    centers[i], dirs[i], half[i], centers[j] + m * edges, dirs[j], half[j]
                )
                if dist < reach:
                    out[(i, j, *map(int, m))] = (dist, s, t)
    return out


def reference_greedy(candidates, length, gap, n_target):
    """Keep candidates ``(key, distance, s_i, s_j)`` closest first unless an arc is within
    ``gap`` of a rod end or of a kept contact's arc on the same rod; stop at ``n_target``."""
    half = 0.5 * length
    on_rod: dict[int, list[float]] = {}
    kept = []
    for key, dist, si, sj in sorted(candidates, key=lambda c: c[1]):
        if len(kept) == n_target:
            break
        i, j = key[0], key[1]
        if any(abs(x) > half - gap for x in (si, sj)):
            continue
        if any(abs(a - si) < gap for a in on_rod.get(i, [])) or any(
            abs(a - sj) < gap for a in on_rod.get(j, [])
        ):
            continue
        on_rod.setdefault(i, []).append(si)
        on_rod.setdefault(j, []).append(sj)
        kept.append((key, dist, si, sj))
    return kept


def kernel_pairs(centers, dirs, length, edges, reach, h):
    """``close_pairs`` as the builder calls it (rows deduplicated), as a dict like
    :func:`brute_pairs`."""
    max_out = 4096
    pairs = np.empty((max_out, 5), np.int64)
    geo = np.empty((max_out, 3))
    n = K.close_pairs(
        np.ascontiguousarray(centers),
        np.ascontiguousarray(dirs),
        np.broadcast_to(np.asarray(length, float), (len(centers),)).copy(),
        np.asarray(edges, float),
        reach,
        h,
        pairs,
        geo,
        max_out,
    )
    assert n >= 0
    rows = {}
    for row, g in zip(pairs[:n], geo[:n]):
        key = tuple(int(x) for x in row)
        if key in rows:  # a repeat (aliased neighbour cells) is the same contact
            assert np.allclose(rows[key], g, rtol=0, atol=1e-12)
        rows[key] = tuple(float(x) for x in g)
    return rows, n


def unit(*v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


# --------------------------------------------------------------------------
# segment_closest
# --------------------------------------------------------------------------


def test_segment_closest_hand_cases():
    x, y, z = unit(1, 0, 0), unit(0, 1, 0), unit(0, 0, 1)
    # crossing perpendicular segments 0.3 apart, both at their middles
    d, s, t = K.segment_closest(np.zeros(3), x, 2.0, np.array([0.0, 0.0, 0.3]), y, 2.0)
    assert (d, s, t) == pytest.approx((0.3, 0.0, 0.0), abs=1e-15)
    # the second one displaced along x and y: the closest points follow
    d, s, t = K.segment_closest(np.zeros(3), x, 2.0, np.array([0.7, -0.4, 0.3]), y, 2.0)
    assert (d, s, t) == pytest.approx((0.3, 0.7, 0.4), abs=1e-15)
    # end to end: collinear, a gap of 0.5 between the tips
    d, s, t = K.segment_closest(np.zeros(3), x, 1.0, np.array([2.5, 0.0, 0.0]), x, 1.0)
    assert d == pytest.approx(0.5, abs=1e-15)
    # tip against a middle: the closest point of the first is clamped at its end
    d, s, t = K.segment_closest(np.zeros(3), x, 1.0, np.array([1.6, 0.0, -2.0]), z, 3.0)
    assert (d, s, t) == pytest.approx((0.6, 1.0, 2.0), abs=1e-15)
    # parallel side by side: distance of the lines, any overlapping s
    d, s, t = K.segment_closest(np.zeros(3), x, 1.0, np.array([0.5, 0.2, 0.0]), x, 1.0)
    assert d == pytest.approx(0.2, abs=1e-15)
    assert abs(s) <= 1.0 and abs(t) <= 1.0 and s - t == pytest.approx(0.5, abs=1e-15)


def test_segment_closest_equals_the_exact_minimum():
    rng = np.random.default_rng(12)
    for _ in range(300):
        c1, c2 = rng.normal(size=3), rng.normal(size=3)
        u1, u2 = unit(*rng.normal(size=3)), unit(*rng.normal(size=3))
        h1, h2 = rng.uniform(0.1, 2.0, 2)
        got = K.segment_closest(c1, u1, h1, c2, u2, h2)
        want = exact_closest(c1, u1, h1, c2, u2, h2)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12)
        # and no point pair on a fine grid is closer
        s = np.linspace(-h1, h1, 81)[:, None, None]
        t = np.linspace(-h2, h2, 81)[None, :, None]
        grid = np.linalg.norm(c1 + s * u1 - (c2 + t * u2), axis=-1).min()
        assert grid >= got[0] - 1e-12


# --------------------------------------------------------------------------
# close_pairs
# --------------------------------------------------------------------------


def test_close_pairs_hand_placed_rods_across_the_boundary():
    edges = np.full(3, 10.0)
    length = 4.0
    centers = np.array(
        [
            [0.5, 5.0, 5.0],  # 0: along x, sticks out of the box on the low side
            [9.8, 5.0, 5.4],  # 1: along y; its image at x = -0.2 crosses rod 0, 0.4 above
            [5.0, 5.0, 5.0],  # 2: along z
            [5.0, 5.5, 6.0],  # 3: along x, passes rod 2 at z = 6, 0.5 away
        ]
    )
    dirs = np.array([unit(1, 0, 0), unit(0, 1, 0), unit(0, 0, 1), unit(1, 0, 0)])
    rows, _ = kernel_pairs(centers, dirs, length, edges, reach=1.0, h=0.5)
    assert rows.keys() == {(0, 1, -1, 0, 0), (2, 3, 0, 0, 0)}
    assert rows[(0, 1, -1, 0, 0)] == pytest.approx((0.4, -0.7, 0.0), abs=1e-12)
    assert rows[(2, 3, 0, 0, 0)] == pytest.approx((0.5, 1.0, 0.0), abs=1e-12)
    want = brute_pairs(centers, dirs, length, edges, 1.0)
    assert rows.keys() == want.keys()
    for key in want:
        assert rows[key] == pytest.approx(want[key], abs=1e-12), key


@pytest.mark.parametrize("edges", [(10.0, 10.0, 10.0), (9.0, 7.0, 4.0)])
def test_close_pairs_equals_brute_force_over_images(edges):
    """Random rods, some longer than the thin box edge (so one pair meets in two images,
    and the z neighbour cells alias): each contact found exactly once per image."""
    edges = np.array(edges)
    rng = np.random.default_rng(4)
    length, reach, h = 4.0, 1.0, 0.5
    centers, dirs = random_rods(rng, 30, edges)
    rows, n = kernel_pairs(centers, dirs, length, edges, reach, h)
    want = brute_pairs(centers, dirs, length, edges, reach)
    assert len(want) >= 10  # the case is not empty
    assert rows.keys() == want.keys()
    for key in want:
        assert rows[key] == pytest.approx(want[key], rel=1e-9, abs=1e-12), key
    if edges[2] >= 3 * (reach + h):
        assert n == len(rows)  # no repeats where every edge has three cells


def test_close_pairs_of_rods_of_many_lengths_equals_brute_force():
    """Rods of lengths 0.8 to 6 (a polydisperse charge): every contact found, once, with
    each rod's own ends."""
    edges = np.array([9.0, 8.0, 7.0])
    rng = np.random.default_rng(12)
    centers, dirs = random_rods(rng, 40, edges)
    lengths = rng.uniform(0.8, 6.0, 40)
    reach, h = 1.0, 0.2
    rows, _ = kernel_pairs(centers, dirs, lengths, edges, reach, h)
    want = brute_pairs(centers, dirs, lengths, edges, reach)
    assert len(want) >= 20
    assert rows.keys() == want.keys()
    for key in want:
        assert rows[key] == pytest.approx(want[key], rel=1e-9, abs=1e-12), key


def test_close_pairs_reports_a_full_buffer():
    edges = np.full(3, 10.0)
    centers, dirs = random_rods(np.random.default_rng(4), 30, edges)
    out = np.empty((2, 5), np.int64), np.empty((2, 3))
    assert K.close_pairs(centers, dirs, np.full(len(centers), 4.0), edges, 1.0, 0.5, *out, 2) == -1


# --------------------------------------------------------------------------
# greedy_contacts
# --------------------------------------------------------------------------


def test_greedy_contacts_gap_rule_exact_case():
    """Rods of length 4 (arcs in [-2, 2]), gap 0.5; rows already closest first."""
    pairs = np.array([[0, 1], [0, 2], [1, 2], [1, 2], [0, 2], [0, 2], [1, 2]], np.int64)
    arcs = np.array(
        [
            [0.0, 0.0],  # kept
            [0.3, 1.0],  # refused: 0.3 from the contact at 0.0 on rod 0
            [1.7, -1.0],  # refused: 0.3 from rod 1's end (2.0)
            [0.6, 0.4],  # kept: 0.6 from rod 1's contact
            [-1.0, 0.0],  # refused: 0.4 from the contact at 0.4 on rod 2
            [-1.0, -0.1],  # kept: exactly the gap (0.5) from rod 2's contact is allowed
            [-1.5, 1.5],  # kept: exactly the gap from both rods' ends
        ]
    )
    order = np.arange(len(pairs))
    acc = K.greedy_contacts(order, pairs, arcs, 3, np.full(3, 4.0), 0.5, 10, 10)
    assert acc.tolist() == [0, 3, 5, 6]
    # the target stops it early
    assert K.greedy_contacts(order, pairs, arcs, 3, np.full(3, 4.0), 0.5, 2, 10).tolist() == [0, 3]
    # the order given is the order of acceptance: closest first decides who blocks whom
    # (row 1 first blocks row 0 on rod 0, and its arc 1.0 on rod 2 leaves rows 3, 5, 6)
    order = np.array([1, 0, 2, 3, 4, 5, 6])
    assert K.greedy_contacts(order, pairs, arcs, 3, np.full(3, 4.0), 0.5, 10, 10).tolist() == [
        1,
        3,
        5,
        6,
    ]


# --------------------------------------------------------------------------
# find_contacts and build_network
# --------------------------------------------------------------------------


def test_find_contacts_keeps_the_closest_pairs_the_gap_rule_allows():
    edges = np.full(3, 6.0)
    length, gap = 5.0, 0.4
    centers, dirs = random_rods(np.random.default_rng(8), 24, edges)
    n_target = 30
    pairs, arcs, D_c = find_contacts(centers, dirs, length, edges, n_target, gap, reach=0.3)
    assert pairs.shape == (n_target, 5) and arcs.shape == (n_target, 2)
    cands = [(key, *v) for key, v in brute_pairs(centers, dirs, length, edges, 2.0).items()]
    want = reference_greedy(cands, length, gap, n_target)
    assert len(want) == n_target and want[-1][1] < 2.0  # the brute-force reach was enough
    assert [tuple(map(int, p)) for p in pairs] == [w[0] for w in want]
    assert arcs == pytest.approx(np.array([w[2:] for w in want]), abs=1e-12)
    # D_c is the distance of the last pair kept, the largest of them (closest first)
    dist = [w[1] for w in want]
    assert D_c == pytest.approx(dist[-1], abs=1e-12) and D_c == max(dist)
    # the gap rule: no arc within `gap` of a rod end or of another contact on its rod
    assert np.all(np.abs(arcs) <= 0.5 * length - gap)
    for rod in range(len(centers)):
        on = np.sort(np.concatenate([arcs[pairs[:, 0] == rod, 0], arcs[pairs[:, 1] == rod, 1]]))
        assert np.all(np.diff(on) >= gap)


def test_find_contacts_refuses_an_impossible_target():
    edges = np.full(3, 6.0)
    centers, dirs = random_rods(np.random.default_rng(8), 6, edges)
    with pytest.raises(BuildError, match=r"only \d+ of 500 contacts could be placed"):
        find_contacts(centers, dirs, 5.0, edges, 500, 0.4, reach=0.3)


@pytest.fixture(scope="module")
def built():
    cfg = small_config()
    net, info = build_network(cfg)
    # the same rods again: build_network draws them first from default_rng(seed)
    edges = np.full(3, cfg.box.L)
    centers, dirs = random_rods(np.random.default_rng(cfg.seed), fiber_count(cfg), edges)
    centers, dirs = spatial_order(centers, dirs, edges, fiber_contour(cfg))
    return cfg, net, info, centers, dirs


def test_build_has_exactly_n_c_contacts(built):
    cfg, net, info, _, _ = built
    n_t = cfg.network.n_t  # in units of n0
    F = fiber_count(cfg)
    assert F == round(cfg.network.strand_density * cfg.box.L**3 * cfg.model.n0 / n_t)
    assert contact_count(cfg) == round(F * (n_t - 1) / 2)
    assert info.n_fibers == net.n_fibers == F
    assert info.n_contacts == contact_count(cfg) == int(net.node_alive.sum())
    assert int(net.Z.sum()) == 2 * info.n_contacts
    # hence the mean strand content (Z + 1 strands per fiber, ends counted) is n0
    mean_n = F * n_t * cfg.model.n0 / (F + 2 * info.n_contacts)
    assert mean_n == pytest.approx(cfg.model.n0, rel=1.0 / (F + 2 * info.n_contacts))


def test_build_keeps_the_gap_rule_in_arc_length(built):
    """Every strand and dangling end holds at least n_min (the gap in arc length is
    ``n_min n0`` times r0/n0), and each fiber's fractions sum to n_t."""
    cfg, net, _, _, _ = built
    n_min = cfg.numerics.n_min * cfg.model.n0
    for f in range(net.n_fibers):
        fn = net.fn[f, : net.Z[f] + 1]
        assert fn.min() >= n_min - 1e-9, f
        assert fn.sum() == pytest.approx(net.n_t, rel=1e-12)


def test_build_places_each_slip_link_midway_at_the_closest_approach(built):
    """Each node sits midway between its two rods at their closest approach, no farther
    apart than D_c, and the farthest of them is D_c (the last pair kept)."""
    cfg, net, info, centers, dirs = built
    edges = net.edges
    half = 0.5 * fiber_contour(cfg)
    gaps = []
    for node in np.nonzero(net.node_alive)[0]:
        f, g = net.node_fib[node]
        assert f < g  # column 0 is the rod with the lower index
        found = []
        for m in IMAGES:
            dist, s, t = exact_closest(
                centers[f], dirs[f], half, centers[g] + m * edges, dirs[g], half
            )
            mid = 0.5 * (centers[f] + s * dirs[f] + centers[g] + m * edges + t * dirs[g])
            off = (net.R[node] - mid) / edges
            if dist <= info.D_c + 1e-12 and np.allclose(off, np.rint(off), rtol=0, atol=1e-9):
                found.append(dist)
        assert len(found) == 1, (node, found)
        gaps.append(found[0])
    assert max(gaps) == pytest.approx(info.D_c, abs=1e-12)


def test_build_strand_images_are_the_true_vectors(built):
    """With the stored images, each inner strand's vector spans its arc gap along the
    fiber (up to the contacts' offsets from the rod, at most D_c in total)."""
    cfg, net, info, _, _ = built
    c0 = cfg.model.r0 / cfg.model.n0
    for f in range(net.n_fibers):
        nodes = net.fib_nodes[f, : net.Z[f]]
        for j in range(1, net.Z[f]):
            d = net.R[nodes[j]] - net.R[nodes[j - 1]] + net.fimg[f, j] * net.edges
            assert abs(np.linalg.norm(d) - net.fn[f, j] * c0) <= info.D_c + 1e-9, (f, j)
