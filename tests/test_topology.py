"""Slip-link removal and creation: exact small cases, guards, invariants, conservation."""

import numpy as np
import pytest

from fibernet.kernels import from_python
from fibernet.kernels import params as P
from fibernet.kernels import search as S
from fibernet.kernels import topology as T
from fibernet.kernels.geometry import images_of, strand_vectors
from fibernet.kernels.state import FREE, USED
from fibernet.network import Network
from helpers import params_for, small_config, topology_pass

L = 20.0


def four_fibers(a_left=0.3):
    """A: [0,1,2]  B: [3,0,4]  C: [1,3]  D: [2,4]; node 0 sits at A's left end."""
    R = np.array(
        [[5.0, 5.0, 5.0], [6.0, 5.0, 5.0], [7.0, 5.0, 5.0], [5.0, 4.0, 5.0], [5.0, 6.0, 5.0]]
    )
    fibers = [[0, 1, 2], [3, 0, 4], [1, 3], [2, 4]]
    n_t = 4.0
    fn = [
        [a_left, 1.0, 1.0, n_t - 2.0 - a_left],
        [1.0, 1.0, 1.0, 1.0],
        [1.0, 1.414, n_t - 2.414],
        [1.0, 1.414, n_t - 2.414],
    ]
    return Network.from_fibers(fibers, R, fn, [L, L, L], n_t=n_t)


def run_pass(net, p):
    return topology_pass(net, p)


def true_vectors(net, f):
    z = net.Z[f]
    nodes = net.fib_nodes[f, :z]
    return [
        strand_vectors(net.R[nodes[j - 1]], net.R[nodes[j]], net.fimg[f, j], net.edges)
        for j in range(1, z)
    ]


def test_removal_at_end_merges_both_fibers():
    net = four_fibers()
    net.check()
    # put node 4 across the boundary so the merged strand of B needs its images summed
    net.R[4, 1] -= L
    net.fimg[1, 2, 1] += 1
    vB = sum(true_vectors(net, 1))
    p = params_for(small_config())
    c = run_pass(net, p)
    assert c[T.REMOVED] == 1
    net.check()
    assert not net.node_alive[0]
    assert list(net.fib_nodes[0, : net.Z[0]]) == [1, 2]
    assert net.fn[0, 0] == pytest.approx(1.3)  # end + end strand
    assert list(net.fib_nodes[1, : net.Z[1]]) == [3, 4]
    assert net.fn[1, 1] == pytest.approx(2.0)  # two strands merged
    np.testing.assert_allclose(true_vectors(net, 1)[0], vB, atol=1e-12)
    np.testing.assert_allclose(net.fiber_n_sum(), net.n_t, atol=1e-12)
    assert list(net.free_nodes[: net.meta[FREE]]) == [0]


def test_removal_at_partner_end():
    net = four_fibers(a_left=1.0)
    # C = [1, 3]: make its right end short, so node 3 goes; on B it is the end slot
    net.fn[2, 2] = 0.2
    net.fn[2, 0] = 4.0 - 1.414 - 0.2
    net.check()
    p = params_for(small_config())
    c = run_pass(net, p)
    assert c[T.REMOVED] == 1 and not net.node_alive[3]
    net.check()
    assert list(net.fib_nodes[1, : net.Z[1]]) == [0, 4]
    assert net.fn[1, 0] == pytest.approx(2.0)  # B's left end swallowed its first strand
    assert list(net.fib_nodes[2, : net.Z[2]]) == [1]
    np.testing.assert_allclose(net.fiber_n_sum(), net.n_t, atol=1e-12)


def crossing_for_creation(end_n=2.5, gap=0.3, spare_ids=0):
    """Fiber A along x (nodes at x = 4, 6) ends at node 1 with right end n = end_n; fiber E runs
    along y at x = 7 + gap, so A's probe (7, 5, 5) lands next to E's strand.
    Every other end sits inside the window; partner fibers have a single link."""
    n_t = 3.0 + end_n
    e_s = n_t - 2.0  # E: ends 1.0, strand e_s centred on y = 5
    R = np.array(
        [
            [4.0, 5.0, 5.0],
            [6.0, 5.0, 5.0],
            [7.0 + gap, 5.0 - e_s / 2, 5.0],
            [7.0 + gap, 5.0 + e_s / 2, 5.0],
        ]
        + [[0.0, 0.0, 0.0]] * spare_ids
    )
    fibers = [[0, 1], [2, 3], [0], [1], [2], [3]]
    fn = [[1.0, 2.0, end_n], [1.0, e_s, 1.0]] + [[n_t / 2, n_t / 2]] * 4
    return Network.from_fibers(fibers, R, fn, [L, L, L], n_t=n_t)


def test_creation_places_link_on_nearest_strand():
    net = crossing_for_creation()
    net.check()
    p = params_for(small_config())
    c = run_pass(net, p)
    assert c[T.CREATED] == 1 and c[T.REJECTED] == 0
    net.check()
    m = net.fib_nodes[0, 2]
    assert net.Z[0] == 3 and net.Z[1] == 3
    # the closest point on E's strand to the probe (7, 5, 5) is (7.3, 5, 5)
    np.testing.assert_allclose(net.R[m], [7.3, 5.0, 5.0], atol=1e-12)
    # E's strand (n = 3.5 over 3.5 length units) split at the middle
    assert net.fn[1, 1] == pytest.approx(1.75) and net.fn[1, 2] == pytest.approx(1.75)
    assert list(net.fib_nodes[1, :3]) == [2, m, 3]
    # A's new strand takes n = distance / (r0/n0) = 1.3 from the dangling end
    assert net.fn[0, 2] == pytest.approx(1.3)
    assert net.fn[0, 3] == pytest.approx(2.5 - 1.3)
    np.testing.assert_allclose(net.fiber_n_sum(), net.n_t, atol=1e-12)


def test_creation_rejected_when_new_end_too_short():
    net = crossing_for_creation(end_n=1.6)  # 1.6 - 1.3 = 0.3 < 0.5: would flip-flop
    p = params_for(small_config())
    c = run_pass(net, p)
    assert c[T.CREATED] == 0 and c[T.REJECTED] == 1
    net.check()


def test_creation_out_of_reach_is_unmatched():
    net = crossing_for_creation(gap=1.5)
    p = params_for(small_config())
    c = run_pass(net, p)
    assert c[T.CREATED] == 0 and c[T.UNMATCHED] == 1


def test_creation_across_periodic_boundary():
    net = crossing_for_creation()
    # shift E's nodes by box vectors: the strand is the same physical object
    net.R[2] += [L, 0, -L]
    net.R[3] += [0, -L, 0]
    net.fimg[1, 1] = images_of(np.array([0, 3.5, 0]), net.R[2], net.R[3], L).astype(np.int32)
    net.check()
    p = params_for(small_config())
    c = run_pass(net, p)
    assert c[T.CREATED] == 1
    net.check()
    m = net.fib_nodes[0, 2]
    # position equal modulo the box, and all true strand vectors as without the shift
    d = net.R[m] - np.array([7.3, 5.0, 5.0])
    np.testing.assert_allclose(d - L * np.rint(d / L), 0, atol=1e-12)
    va = true_vectors(net, 0)
    np.testing.assert_allclose(va[1], [1.3, 0, 0], atol=1e-12)
    ve = true_vectors(net, 1)
    np.testing.assert_allclose(ve[0], [0, 1.75, 0], atol=1e-12)
    np.testing.assert_allclose(ve[1], [0, 1.75, 0], atol=1e-12)


def test_node_ids_are_reused():
    net = four_fibers()
    p = params_for(small_config())
    run_pass(net, p)
    assert list(net.free_nodes[: net.meta[FREE]]) == [0]
    net = crossing_for_creation(spare_ids=1)  # id 4 exists but is unused: on the free list
    assert net.meta[FREE] == 1 and net.meta[USED] == 5
    run_pass(net, p)
    net.check()
    assert net.meta[FREE] == 0 and net.meta[USED] == 5 and net.fib_nodes[0, 2] == 4


# ---- the contact search against brute force ------------------------------------------


def relaxed_small_network(seed=3, L_box=6.0, steps=60, press=60):
    from fibernet.engine import Simulation

    cfg = small_config(
        seed=seed, box={"L": L_box}, compress={"rate": 0.1, "d_final": 0.2, "sample_dlnd": 0.05}
    )
    sim = Simulation(cfg)
    sim.advance(steps, cfg.numerics.dt, 0.0)
    sim.advance(press, cfg.numerics.dt, cfg.compress.rate)  # a deformed box too
    return sim


def brute_force_candidates(net, P_, q_f, rc):
    """{(probe, fiber, strand): distance} over every strand of every other fiber and
    every periodic image in -2..2, straight from the definition."""
    out = {}
    E = net.edges
    shifts = (
        np.array(
            [(i, j, k) for i in range(-2, 3) for j in range(-2, 3) for k in range(-2, 3)], float
        )
        * E
    )
    # every strand (g, j) as rows: start A, true vector D
    G, J = [], []
    for g in range(net.n_fibers):
        for j in range(1, net.Z[g]):
            G.append(g)
            J.append(j)
    G, J = np.array(G), np.array(J)
    A = net.R[net.fib_nodes[G, J - 1]]
    D = net.R[net.fib_nodes[G, J]] - A + net.fimg[G, J] * E
    dd = np.einsum("sk,sk->s", D, D)
    # a point closer than rc to a segment is within rc + half its length of its
    # midpoint (a margin for rounding): only those (strand, image) pairs are measured
    M = A + 0.5 * D
    reach = rc + 0.5 * np.sqrt(dd) + 1e-6
    reach2 = reach**2
    offsets = np.arange(-2, 3)[:, None] * E  # (5, 3): the images along each axis
    for q in range(len(P_)):
        # within reach on all three axes, for some image along each, is necessary: only
        # those strands get the test of all 125 images
        axis_near = np.abs(P_[q] + offsets[None] - M[:, None, :]) <= reach[:, None, None]
        c = np.flatnonzero(axis_near.any(axis=1).all(axis=1))
        near = (P_[q] + shifts[None, :, :] - M[c, None, :]) ** 2
        sc, i = np.nonzero(near.sum(axis=2) <= reach2[c, None])
        s = c[sc]
        rel = P_[q] + shifts[i] - A[s]  # probe images relative to A
        tau = np.clip(np.einsum("nk,nk->n", rel, D[s]) / dd[s], 0.0, 1.0)
        dist = np.linalg.norm(rel - tau[:, None] * D[s], axis=1)
        for k in np.flatnonzero((dist < rc) & (G[s] != q_f[q])):
            key = (q, int(G[s[k]]), int(J[s[k]]))
            out[key] = min(out.get(key, np.inf), dist[k])
    return out


@pytest.mark.slow
@pytest.mark.parametrize("rows,press", [(1, 60), (64, 60), (8, 350)])
def test_contact_search_finds_exactly_the_strands_within_the_cutoff(rows, press):
    # press = 350 steps leaves a z edge of 6 exp(-2 0.1 7) ~ 1.5 < 2.5 cutoffs: probes
    # meet strands through several images at once
    sim = relaxed_small_network(press=press)
    net, p = sim.net, sim.p
    nf = net.n_fibers
    arrays = net.arrays()
    topo = sim.ws.topo_scratch(np.zeros(T.N_COUNTERS, np.int64))._replace(
        changed=np.zeros(nf, np.bool_),
        hit_i=np.zeros((nf, rows, S.HIT_INTS), np.int32),
        hit_x=np.zeros((nf, rows, S.HIT_FLOATS)),
    )
    # ask every end with a direction for a probe, so the test sees many probes
    p_all = p.copy()
    p_all[P.END_HI] = -1.0
    nq = from_python(S.collect_probes)(arrays, p_all, topo)
    assert nq > 50
    q_f, q_P = topo.q_f, topo.q_P
    rc = p[P.CUTOFF]
    ncell = np.empty(3, np.int64)
    cells = S.cell_grid(net.edges, S.PROBE_CELL * rc, ncell)
    cell_start = np.empty(cells + 1, np.int64)
    from_python(S.bin_probes)(topo, nq, net.edges, ncell, cell_start)
    from_python(S.strand_hits)(arrays, topo, rc, ncell, cell_start)
    start, cg, cd, cref, ov_i, ov_x = from_python(S.group_candidates)(
        nq, arrays, topo, rc, ncell, cell_start
    )
    found = {}
    for q in range(nq):
        for m in range(start[q], start[q + 1]):
            g, r = int(cg[m]), int(cref[m])
            # each candidate's numbers where group_candidates refers to them
            tau, dist = (S.candidate_x.py_func(topo.hit_x, ov_x, g, r, a) for a in (0, 1))
            i = [S.candidate_i.py_func(topo.hit_i, ov_i, g, r, a) for a in range(5)]
            key = (q, g, int(i[1]))
            assert i[0] == q and cd[m] == dist
            found[key] = min(found.get(key, np.inf), dist)
            # Q - P made again from the stored image has the stored distance
            v = [
                S.closest_offset.py_func(
                    net.R, net.edges, net.fib_nodes, net.fimg, g, i[1], q_P[q], i[2 + a], tau, a
                )
                for a in range(3)
            ]
            assert abs(np.linalg.norm(v) - dist) <= 1e-12, (key, v, dist)
    expect = brute_force_candidates(net, q_P[:nq], q_f[:nq], rc)
    assert len(expect) > 100
    # a probe sits exactly r0 = cutoff from its end link, so the strands at that link
    # are at distance 1.0 up to rounding: either side of the cutoff is right for them
    clear = lambda d: {k for k, v in d.items() if abs(v - rc) > 1e-9}  # noqa: E731
    assert clear(found) == clear(expect)
    for key in clear(expect):
        assert found[key] == pytest.approx(expect[key], abs=1e-10)


def test_hit_rows_do_not_change_the_pass():
    """Fibers with more hits than their rows take the slow path: same result."""
    sim = relaxed_small_network(seed=5)
    a, b = sim.net.copy(), sim.net.copy()
    ca = topology_pass(a, sim.p, hit_rows=1)
    cb = topology_pass(b, sim.p, hit_rows=32)
    assert ca[T.CREATED] + ca[T.REJECTED] > 0
    np.testing.assert_array_equal(ca, cb)
    for name in ("R", "fib_nodes", "Z", "fn", "fimg", "node_fib", "node_slot", "node_alive"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
