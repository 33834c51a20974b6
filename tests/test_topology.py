"""Slip-link removal and creation: exact small cases, guards, invariants, conservation."""
import numpy as np
import pytest

from fibernet.kernels import params as P
from fibernet.kernels import topology as T
from fibernet.network import Network

from conftest import params_for, small_config, topology_pass

L = 20.0


def four_fibers(a_left=0.3):
    """A: [0,1,2]  B: [3,0,4]  C: [1,3]  D: [2,4]; node 0 sits at A's left end."""
    R = np.array([[5.0, 5.0, 5.0], [6.0, 5.0, 5.0], [7.0, 5.0, 5.0],
                  [5.0, 4.0, 5.0], [5.0, 6.0, 5.0]])
    fibers = [[0, 1, 2], [3, 0, 4], [1, 3], [2, 4]]
    n_t = 4.0
    fn = [[a_left, 1.0, 1.0, n_t - 2.0 - a_left],
          [1.0, 1.0, 1.0, 1.0],
          [1.0, 1.414, n_t - 2.414],
          [1.0, 1.414, n_t - 2.414]]
    return Network.from_fibers(fibers, R, fn, [L, L, L], n_t=n_t)


def run_pass(net, p):
    return topology_pass(net, p)


def true_vectors(net, f):
    z = net.Z[f]
    nodes = net.fib_nodes[f, :z]
    return [net.R[nodes[j]] - net.R[nodes[j - 1]] + net.fimg[f, j] * net.edges for j in range(1, z)]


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
    assert list(net.fib_nodes[0, :net.Z[0]]) == [1, 2]
    assert net.fn[0, 0] == pytest.approx(1.3)              # end + end strand
    assert list(net.fib_nodes[1, :net.Z[1]]) == [3, 4]
    assert net.fn[1, 1] == pytest.approx(2.0)              # two strands merged
    np.testing.assert_allclose(true_vectors(net, 1)[0], vB, atol=1e-12)
    np.testing.assert_allclose(net.fiber_n_sum(), net.n_t, atol=1e-12)
    assert list(net.free_nodes[:net.meta[0]]) == [0]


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
    assert list(net.fib_nodes[1, :net.Z[1]]) == [0, 4]
    assert net.fn[1, 0] == pytest.approx(2.0)   # B's left end swallowed its first strand
    assert list(net.fib_nodes[2, :net.Z[2]]) == [1]
    np.testing.assert_allclose(net.fiber_n_sum(), net.n_t, atol=1e-12)


def crossing_for_creation(end_n=2.5, gap=0.3, spare_ids=0):
    """Fiber A along x (nodes at x = 4, 6) ends at node 1 with right end n = end_n; fiber E runs
    along y at x = 7 + gap, so A's probe (7, 5, 5) lands next to E's strand.
    Every other end sits inside the window; partner fibers have a single link."""
    n_t = 3.0 + end_n
    e_s = n_t - 2.0   # E: ends 1.0, strand e_s centred on y = 5
    R = np.array([[4.0, 5.0, 5.0], [6.0, 5.0, 5.0],
                  [7.0 + gap, 5.0 - e_s / 2, 5.0], [7.0 + gap, 5.0 + e_s / 2, 5.0]]
                 + [[0.0, 0.0, 0.0]] * spare_ids)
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
    net = crossing_for_creation(end_n=1.6)   # 1.6 - 1.3 = 0.3 < 0.5: would flip-flop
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
    net.fimg[1, 1] = -np.rint((net.R[3] - net.R[2] - np.array([0, 3.5, 0])) / L).astype(np.int32)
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
    assert list(net.free_nodes[:net.meta[0]]) == [0]
    net = crossing_for_creation(spare_ids=1)   # id 4 exists but is unused: on the free list
    assert net.meta[0] == 1 and net.meta[1] == 5
    run_pass(net, p)
    net.check()
    assert net.meta[0] == 0 and net.meta[1] == 5 and net.fib_nodes[0, 2] == 4
