"""Sliding and node motion: conservation, yield gating, floor, the Euler limit."""

import numpy as np
import pytest

from fibernet.kernels import params as P
from fibernet.kernels.motion import move_nodes
from fibernet.kernels.sliding import slide
from helpers import evaluate, params_for, perturbed_network, straight_fiber


def slide_once(net, p, dt):
    _, _, mu, _, ws = evaluate(net, p)
    slide(net.Z, net.fn, ws.mu, ws.dmu, p, dt, ws.delta, ws.slide_count)
    return mu, ws


def test_sliding_conserves_n_and_respects_floor():
    cfg, net = perturbed_network("paper", seed=11)
    p = params_for(cfg)
    p[P.F_Y_SLIDE] = p[P.F_Y_END] = 0.0
    n_min = p[P.N_MIN]
    for _ in range(200):
        slide_once(net, p, 0.05)
    s = net.fiber_n_sum()
    np.testing.assert_allclose(s, net.n_t, rtol=0, atol=1e-12)
    entries = np.arange(net.z_capacity + 1)[None, :] <= net.Z[:, None]
    assert net.fn[entries].min() >= n_min - 1e-15
    # the floor was actually reached (the test would be empty otherwise)
    assert np.isclose(net.fn[entries].min(), n_min, atol=1e-9)


def test_yield_threshold_gates_sliding():
    cfg, net = perturbed_network("paper", seed=12)
    p = params_for(cfg)
    before = net.fn.copy()
    p[P.F_Y_SLIDE] = p[P.F_Y_END] = 1e9
    slide_once(net, p, 0.05)
    assert np.array_equal(net.fn, before)
    p[P.F_Y_SLIDE] = p[P.F_Y_END] = 0.1
    mu, ws = slide_once(net, p, 0.05)
    moved = net.fn != before
    assert moved.any()
    # a slot slides only where |mu_a - mu_b| > F_y: check every slot of every fiber
    for f in range(net.n_fibers):
        for k in range(net.Z[f]):
            ft = mu[f, k] - mu[f, k + 1]
            if abs(ft) <= 0.1:
                assert ws.delta[f, k] == 0.0
            else:
                assert np.sign(ws.delta[f, k]) == np.sign(ft)


def test_stretched_strand_gains_fiber():
    net, cfg = straight_fiber()
    net.R[3, 0] += 0.5
    p = params_for(cfg)
    p[P.F_Y_SLIDE] = 0.0
    n_before = net.fn[0, 3]
    slide_once(net, p, 0.01)
    assert net.fn[0, 3] > n_before


def test_implicit_step_tends_to_euler():
    net, cfg = straight_fiber()
    net.R[3, 0] += 0.5
    p = params_for(cfg)
    p[P.F_Y_SLIDE] = 0.0
    _, _, mu, _, _ = evaluate(net, p)
    ft = mu[0, 2] - mu[0, 3]
    for dt, tol in [(1e-4, 1e-2), (1e-8, 1e-6)]:
        _, ws = slide_once(net.copy(), p, dt)
        assert ws.delta[0, 2] / dt == pytest.approx(ft / p[P.ZETA_S], rel=tol)


def test_node_motion_gated_and_affine():
    cfg, net = perturbed_network("paper", seed=13)
    p = params_for(cfg)
    _, F, _, _, ws = evaluate(net, p)
    dt = 0.01
    aff = np.array([np.exp(0.1 * dt), np.exp(0.1 * dt), np.exp(-0.2 * dt)])
    R0 = net.R.copy()
    moved = np.zeros(net.node_capacity, np.int8)
    move_nodes(net.R, net.node_alive, ws.Fn, ws.Kn, p, dt, aff, moved)
    alive = net.node_alive
    big = np.linalg.norm(F, axis=1) > p[P.F_Y]
    assert (big & alive).any() and (~big & alive).any()
    np.testing.assert_array_equal(net.R[alive & ~big], R0[alive & ~big] * aff)
    fm = np.linalg.norm(F, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cap = (fm - p[P.F_Y]) / (ws.Kn * fm)
    c = np.minimum(dt / (p[P.ZETA] + dt * ws.Kn), cap)
    sel = alive & big
    np.testing.assert_allclose(net.R[sel], R0[sel] * aff + c[sel, None] * F[sel], rtol=1e-14)
    assert np.array_equal(moved[alive].astype(bool), big[alive])


def test_relaxation_lowers_energy_without_topology():
    """With yield forces off and no topology changes, the step descends U (gradient flow)."""
    cfg, net = perturbed_network("paper", seed=14)
    p = params_for(cfg)
    p[P.F_Y] = 0.0
    p[P.F_Y_SLIDE] = p[P.F_Y_END] = 0.0
    aff = np.ones(3)
    moved = np.zeros(net.node_capacity, np.int8)
    U_prev = evaluate(net, p)[0]
    for _ in range(50):
        _, _, _, _, ws = evaluate(net, p)
        slide(net.Z, net.fn, ws.mu, ws.dmu, p, 0.01, ws.delta, ws.slide_count)
        move_nodes(net.R, net.node_alive, ws.Fn, ws.Kn, p, 0.01, aff, moved)
        U = evaluate(net, p)[0]
        assert U <= U_prev + 1e-12
        U_prev = U


@pytest.mark.parametrize("cap_on", [True, False])
def test_yield_cap_stops_stiff_steps_at_the_yield_surface(cap_on):
    """A node with dt K >> zeta: without the cap the implicit step goes (almost) to F = 0;
    with it the step ends where the linearised force has fallen to F_y."""
    cfg, net = perturbed_network("paper", seed=15)
    p = params_for(cfg)
    p[P.YIELD_CAP] = 1.0 if cap_on else 0.0
    _, F, _, _, ws = evaluate(net, p)
    dt = 10.0
    R0 = net.R.copy()
    moved = np.zeros(net.node_capacity, np.int8)
    move_nodes(net.R, net.node_alive, ws.Fn, ws.Kn, p, dt, np.ones(3), moved)
    fm = np.linalg.norm(F, axis=1)
    sel = net.node_alive & (fm > p[P.F_Y])
    step = np.linalg.norm(net.R - R0, axis=1)[sel]
    if cap_on:
        expect = (fm[sel] - p[P.F_Y]) / ws.Kn[sel]
    else:
        expect = dt * fm[sel] / (p[P.ZETA] + dt * ws.Kn[sel])
    np.testing.assert_allclose(step, expect, rtol=1e-12, atol=1e-13)
    # the capped step is shorter by the F_y/K that the uncapped one overshoots
    if cap_on:
        assert np.all(step < fm[sel] / ws.Kn[sel])


def test_yield_cap_does_not_bind_for_small_dt():
    cfg, net = perturbed_network("paper", seed=16)
    p_on = params_for(cfg)
    p_off = p_on.copy()
    p_off[P.YIELD_CAP] = 0.0
    a, b = net.copy(), net.copy()
    for t, p in ((a, p_on), (b, p_off)):
        _, _, _, _, ws = evaluate(t, p)
        move_nodes(
            t.R, t.node_alive, ws.Fn, ws.Kn, p, 1e-7, np.ones(3), np.zeros(t.node_capacity, np.int8)
        )
        slide(t.Z, t.fn, ws.mu, ws.dmu, p, 1e-7, ws.delta, ws.slide_count)
    # almost nowhere: only links whose force is within ~1e-7 K of the threshold
    assert np.mean(a.R != b.R) < 1e-3 and np.mean(a.fn != b.fn) < 1e-3


def test_end_threshold_gates_only_end_slip_links():
    cfg, net = perturbed_network("paper", seed=17)
    p = params_for(cfg)
    p[P.F_Y_SLIDE] = 1e9  # interior slip-links pinned
    p[P.F_Y_END] = 0.0  # end slip-links free
    _, ws = slide_once(net, p, 0.01)
    for f in range(net.n_fibers):
        z = net.Z[f]
        for k in range(z):
            if 0 < k < z - 1:
                assert ws.delta[f, k] == 0.0
    ends = [ws.delta[f, k] for f in range(net.n_fibers) for k in (0, net.Z[f] - 1) if net.Z[f] >= 2]
    assert np.count_nonzero(ends) > 10
    np.testing.assert_allclose(net.fiber_n_sum(), net.n_t, atol=1e-12)


def test_bingham_rule_drives_with_excess_force():
    cfg, net = perturbed_network("paper", seed=18)
    p = params_for(cfg)
    p[P.BINGHAM] = 1.0
    _, F, mu, _, ws = evaluate(net, p)
    dt = 0.01
    R0 = net.R.copy()
    move_nodes(
        net.R, net.node_alive, ws.Fn, ws.Kn, p, dt, np.ones(3), np.zeros(net.node_capacity, np.int8)
    )
    fm = np.linalg.norm(F, axis=1)
    sel = net.node_alive & (fm > p[P.F_Y])
    expect = (
        R0[sel] + (dt / (p[P.ZETA] + dt * ws.Kn[sel]) * (1 - p[P.F_Y] / fm[sel]))[:, None] * F[sel]
    )
    np.testing.assert_allclose(net.R[sel], expect, rtol=1e-13, atol=1e-13)
    assert np.array_equal(net.R[net.node_alive & ~sel], R0[net.node_alive & ~sel])
    # sliding: drive f_t - F_y sign(f_t), conserved
    p[P.YIELD_CAP] = 0.0
    slide(net.Z, net.fn, ws.mu, ws.dmu, p, dt, ws.delta, ws.slide_count)
    for f in range(0, net.n_fibers, 7):
        for k in range(net.Z[f]):
            ft = mu[f, k] - mu[f, k + 1]
            fy = p[P.F_Y_SLIDE]
            kk = max(ws.dmu[f, k] + ws.dmu[f, k + 1], 0.0)
            want = dt * (ft - fy * np.sign(ft)) / (p[P.ZETA_S] + dt * kk) if abs(ft) > fy else 0.0
            # the floor may scale transfers down, never up or across zero
            assert abs(ws.delta[f, k]) <= abs(want) + 1e-15
            assert ws.delta[f, k] * want >= 0
    np.testing.assert_allclose(net.fiber_n_sum(), net.n_t, atol=1e-12)


@pytest.mark.parametrize("rule", ["gate", "bingham"])
def test_fused_step_kernels_equal_the_separate_kernels_to_the_bit(rule):
    """The step loop runs forces+sliding per fiber and gather+motion per node in one
    pass each; that must be the same arithmetic as the separate kernels."""
    from fibernet.kernels.forces import fiber_columns
    from fibernet.kernels.step import fiber_step, node_step
    from fibernet.kernels.workspace import Workspace

    cfg, net = perturbed_network("paper", seed=4)
    p = params_for(cfg.replace(**{"model.yield_rule": rule, "model.F_y_slide": 0.02}))
    dt, aff = 0.05, np.array([1.001, 1.001, 1.0 / 1.001**2])
    ref = net.copy()
    _, _, _, _, ws = evaluate(ref, p)  # compute_forces + gather_nodes
    slide(ref.Z, ref.fn, ws.mu, ws.dmu, p, dt, ws.delta, ws.slide_count)
    moved_ref = np.zeros(ref.node_capacity, np.int8)
    move_nodes(ref.R, ref.node_alive, ws.Fn, ws.Kn, p, dt, aff, moved_ref)
    w2 = Workspace(net)
    fiber_columns(net.fib_nodes, net.Z, net.node_fib, w2.fib_col)
    fiber_step(net.arrays(), p, dt, w2.step_scratch())
    node_step(net.arrays(), w2.step_scratch(), p, dt, aff, False)
    assert ws.slide_count.sum() > 0 and moved_ref.sum() > 0
    np.testing.assert_array_equal(net.fn, ref.fn)
    np.testing.assert_array_equal(net.R, ref.R)
    np.testing.assert_array_equal(w2.slide_count, ws.slide_count)
    np.testing.assert_array_equal(w2.moved, moved_ref)
