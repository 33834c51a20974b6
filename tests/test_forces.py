"""Forces, chemical potentials and stress against finite differences and exact cases."""

import numpy as np
import pytest

from fibernet.network import Network
from helpers import energy, evaluate, params_for, perturbed_network, small_config, straight_fiber

MODES = ["paper", "hookean"]


@pytest.mark.parametrize("mode", MODES)
def test_force_is_minus_gradient(mode):
    cfg, net = perturbed_network(mode)
    p = params_for(cfg)
    _, F, _, _, _ = evaluate(net, p)
    rng = np.random.default_rng(1)
    nodes = rng.choice(np.nonzero(net.node_alive)[0], 25, replace=False)
    h = 1e-6
    for i in nodes:
        for a in range(3):
            x = net.R[i, a]
            net.R[i, a] = x + h
            up = energy(net, p)
            net.R[i, a] = x - h
            um = energy(net, p)
            net.R[i, a] = x
            fd = -(up - um) / (2 * h)
            assert F[i, a] == pytest.approx(fd, rel=1e-5, abs=1e-7)


@pytest.mark.parametrize("mode", MODES)
def test_chemical_potential_is_dU_dn(mode):
    cfg, net = perturbed_network(mode, seed=2)
    p = params_for(cfg)
    _, _, mu, _, _ = evaluate(net, p)
    h = 1e-7
    checked = 0
    for f in range(0, net.n_fibers, 3):
        for j in range(0, net.Z[f] + 1):
            # only fiber f depends on its n: difference its own energy (less cancellation)
            x = net.fn[f, j]
            net.fn[f, j] = x + h
            up = evaluate(net, p)[4].e_fib[f].sum()
            net.fn[f, j] = x - h
            um = evaluate(net, p)[4].e_fib[f].sum()
            net.fn[f, j] = x
            assert mu[f, j] == pytest.approx((up - um) / (2 * h), rel=1e-5, abs=1e-6)
            checked += 1
    assert checked > 50
    # dangling ends carry no energy
    assert np.all(mu[np.arange(net.n_fibers), 0] == 0.0)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("which", ["xx", "zz", "xy", "yz", "biaxial"])
def test_virial_is_dU_deps_over_V(mode, which):
    cfg, net = perturbed_network(mode, seed=3)
    p = params_for(cfg)
    _, _, _, sigma, _ = evaluate(net, p)
    V = np.prod(net.edges)
    E = {
        "xx": [[1, 0, 0], [0, 0, 0], [0, 0, 0]],
        "zz": [[0, 0, 0], [0, 0, 0], [0, 0, 1]],
        "xy": [[0, 1, 0], [0, 0, 0], [0, 0, 0]],
        "yz": [[0, 0, 0], [0, 0, 1], [0, 0, 0]],
        "biaxial": [[1, 0, 0], [0, 1, 0], [0, 0, -2]],
    }[which]
    E = np.array(E, float)

    def U_of(eps):
        # affine deformation of every true strand vector: positions and images alike.
        # Off-diagonal strains would need a triclinic box; deform strand vectors directly.
        trial = net.copy()
        if np.allclose(E, np.diag(np.diag(E))):
            s = np.exp(eps * np.diag(E))
            trial.R *= s
            trial.edges = net.edges * s
            return energy(trial, p)
        return energy_of_vectors(trial, p, np.eye(3) + eps * E)

    h = 1e-6
    dU = (U_of(h) - U_of(-h)) / (2 * h)
    assert np.sum(sigma * E) * V == pytest.approx(dU, rel=1e-5, abs=1e-8)


def energy_of_vectors(net, p, A):
    """Energy with every strand vector d replaced by A d (affine map, images kept)."""
    # Unwrap each fiber: place node positions along the fiber from its first node;
    # since nodes are shared by two fibers, deform the unwrapped positions R -> A R
    # with images folded in via a fictitious huge box, which keeps all vectors exact.
    big = net.copy()
    d_img = big.fimg * big.edges  # integer images times edges
    big.R = big.R @ A.T
    # rebuild image displacement as real offsets in a box that is effectively infinite
    scale = 1e6
    off = np.einsum("ab,fjb->fja", A, d_img)
    # store offsets exactly: edges = scale, images = offset/scale (not integers) -> use float images
    from fibernet.kernels.forces import compute_forces, fiber_columns
    from fibernet.kernels.workspace import Workspace

    ws = Workspace(big)
    fimg = off / scale
    fiber_columns(big.fib_nodes, big.Z, big.node_fib, ws.fib_col)
    compute_forces(
        big.arrays()._replace(edges=np.full(3, scale), fimg=fimg),
        p,
        ws.step_scratch(by_thread=False),
    )
    return float(ws.e_fib.sum())


def test_straight_fiber_has_no_bending_force():
    net, cfg = straight_fiber()
    p = params_for(cfg)
    U, F, mu, _, ws = evaluate(net, p)
    assert ws.e_fib[:, 1].sum() < 1e-28  # round-off of cos(theta) = 1
    # strands at rest (r/n = r0/n0): no force at all
    assert np.abs(F[:4]).max() < 1e-12
    # bend the middle node: force pushes it back towards the line
    net.R[1, 1] += 0.1
    _, F, _, _, ws = evaluate(net, p)
    assert ws.e_fib[:, 1].sum() > 0
    assert F[1, 1] < 0


@pytest.mark.parametrize("mode", MODES)
def test_stretched_strand_pulls_fiber_in(mode):
    net, cfg = straight_fiber(mode=mode)
    net.R[3, 0] += 0.5  # stretch the last strand (between slots 2 and 3)
    p = params_for(cfg)
    _, _, mu, _, _ = evaluate(net, p)
    # mu < 0 on the stretched strand, 0 on the relaxed ones and ends
    assert mu[0, 3] < 0
    assert mu[0, 2] == pytest.approx(0.0, abs=1e-12)
    # driving force at slot 2, from entry 2 into entry 3: positive, fiber flows in
    assert mu[0, 2] - mu[0, 3] > 0
    # and the end strand pulls fiber out of the dangling end through slot 3
    assert mu[0, 3] - mu[0, 4] < 0


def test_translation_and_image_invariance():
    cfg, net = perturbed_network("paper", seed=5)
    p = params_for(cfg)
    U0, F0, mu0, s0, _ = evaluate(net, p)
    t = net.copy()
    t.R += np.array([0.37, -1.2, 2.9])
    U1, F1, _, s1, _ = evaluate(t, p)
    assert U1 == pytest.approx(U0, rel=1e-12)
    np.testing.assert_allclose(F1, F0, atol=1e-10)
    np.testing.assert_allclose(s1, s0, atol=1e-12)
    # move one node by a box vector and fix up its strands' images: nothing changes
    t = net.copy()
    i = int(np.nonzero(t.node_alive)[0][7])
    shift = np.array([1, -2, 1])
    t.R[i] += shift * t.edges
    for c in range(2):
        f, k = t.node_fib[i, c], t.node_slot[i, c]
        if k >= 1:
            t.fimg[f, k] -= shift  # strand ending at i
        if k + 1 <= t.Z[f] - 1:
            t.fimg[f, k + 1] += shift  # strand starting at i
    U2, F2, _, s2, _ = evaluate(t, p)
    assert U2 == pytest.approx(U0, rel=1e-12)
    np.testing.assert_allclose(F2, F0, atol=1e-9)


def test_zero_net_force():
    cfg, net = perturbed_network("paper", seed=6)
    _, F, _, _, _ = evaluate(net, params_for(cfg))
    total = F[net.node_alive].sum(axis=0)
    assert np.abs(total).max() < 1e-9 * max(1.0, np.abs(F).max())


def test_hand_computed_single_strand():
    # two nodes r = 2 apart, n = 1.5: paper U = 0.5 k_e (r/n - 1)^2
    R = [[1.0, 1.0, 1.0], [3.0, 1.0, 1.0]]
    fibers = [[0, 1], [0], [1]]
    fn = [[1.0, 1.5, 1.0], [2.0, 2.0], [2.0, 2.0]]
    for mode, u_exact, mu_exact in [
        ("paper", 0.5 * (2 / 1.5 - 1) ** 2, -(2 / 1.5 - 1) * 2 / 1.5**2),
        ("hookean", 0.5 * 1.5 * (2 / 1.5 - 1) ** 2, -0.5 * ((2 / 1.5) ** 2 - 1)),
    ]:
        net = Network.from_fibers(fibers, R, fn, [10, 10, 10], n_t=3.5)
        cfg = small_config(model={"stretch": mode, "k_b": 0.0})
        U, F, mu, sigma, _ = evaluate(net, params_for(cfg))
        assert U == pytest.approx(u_exact, rel=1e-14)
        assert mu[0, 1] == pytest.approx(mu_exact, rel=1e-14)
        # tension along x: positive sigma_xx = (1/V) U'(r) r
        assert sigma[0, 0] > 0 and abs(sigma[1, 1]) < 1e-15
