"""The press's work on the network (issue "Real presses"): ``press_work``.

W = integral of V sigma : kappa dt = 2 integral of sigma_c V d(eps_b), accumulated in the
step loop from the node pass's biaxial virial at every step while the box moves
(kernels/step.py). Checked: the pass that sums it moves nothing differently, to the
bit; its sum is the virial's 2 V sigma_c; W is 0 in relaxation and hold and restarts
with each stage; and the energy balance W = Delta U + dissipation, with the yield forces
off and no topology changes, holds to first order in dt (docs/model.md, "Press work").
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fibernet.engine import NullSink, Simulation
from fibernet.kernels import state as ks
from fibernet.kernels.forces import compute_forces, fiber_columns, fiber_images
from fibernet.kernels.state import USED
from fibernet.kernels.step import _total, node_step
from fibernet.kernels.workspace import Workspace
from helpers import small_config


class Recorder(NullSink):
    def __init__(self):
        self.samples = []

    def on_sample(self, sim, s):
        self.samples.append(s)


def test_the_press_pass_moves_nothing_differently_and_sums_the_virial():
    """node_step with press moves every node as without it, to the bit, and its per-node
    parts add up to the fiber pass's biaxial virial, V sigma : diag(1, 1, -2) = 2 V sigma_c
    (with strands across the periodic boundary: the unfolded positions' images)."""
    cfg = small_config(seed=5)
    sim = Simulation(cfg)
    dt = cfg.numerics.dt
    sim.advance(25, dt, cfg.compress.rate)  # a deformed box, off the topology step
    net = sim.net
    assert np.any(net.fimg != 0)
    aff = np.array([math.exp(0.1 * dt), math.exp(0.1 * dt), math.exp(-0.2 * dt)])
    ws = Workspace(net)
    fiber_columns(net.fib_nodes, net.Z, net.node_fib, ws.fib_col)
    compute_forces(net.arrays(), sim.p, ws.step_scratch(by_thread=False), True)
    v = ws.vir_fib.sum(axis=0)
    biaxial = v[0, 0] + v[1, 1] - 2.0 * v[2, 2]
    fiber_images(net.fib_nodes, net.Z, net.fimg, ws.fib_col, ws.nimg, ws.changed, True)
    a, b = net.copy(), net.copy()
    ws.w_node[:] = np.nan  # written only with press
    node_step(a.arrays(), ws.step_scratch(), sim.p, dt, aff, False)
    assert np.isnan(ws.w_node).all()
    moved = ws.moved.copy()
    node_step(b.arrays(), ws.step_scratch(), sim.p, dt, aff, True)
    assert np.array_equal(a.R, b.R)
    assert np.array_equal(moved, ws.moved)
    assert abs(biaxial) > 1e-3
    used = net.meta[USED]
    assert ws.w_node[:used].sum() == pytest.approx(biaxial, rel=1e-11)
    assert _total(ws.w_node, used) == pytest.approx(biaxial, rel=1e-11)


def test_the_images_kept_through_topology_passes_are_those_made_afresh():
    """While pressing the step loop updates the nodes' images only for the fibers each
    topology pass changed; after passes that changed the network they equal images
    made afresh for every fiber."""
    cfg = small_config(seed=4)
    sim = Simulation(cfg)
    dt = cfg.numerics.dt
    sim.advance(5, dt, 0.0)
    before = sim.counters.copy()
    sim.advance(95, dt, cfg.compress.rate)  # one call: passes at steps 10, 20, ... 90
    assert (sim.counters - before).sum() > 0
    net, ws = sim.net, sim.ws
    kept = ws.nimg.copy()
    fiber_images(net.fib_nodes, net.Z, net.fimg, ws.fib_col, ws.nimg, ws.changed, True)
    alive = net.node_alive[: net.meta[USED]]
    assert np.array_equal(kept[: net.meta[USED]][alive], ws.nimg[: net.meta[USED]][alive])


def test_press_work_is_zero_outside_compression_and_grows_with_it():
    cfg = small_config(
        relax={"t_max": 1.0, "t_min": 0.5, "sample_dt": 0.5},
        compress={"rate": 0.2, "d_final": 0.7, "sample_dlnd": 0.02},
        hold={"t": 0.4, "sample_dt": 0.2},
    )
    rec = Recorder()
    Simulation(cfg).run(rec)
    stage = np.array([s["stage"] for s in rec.samples])
    W = np.array([s["press_work"] for s in rec.samples])
    assert np.all(W[stage == 0] == 0.0)
    assert np.all(W[stage == 2] == 0.0)  # "since the stage began": the hold's own, none
    comp = W[stage == 1]
    assert np.all(np.diff(comp) > 0) and comp[0] > 0


@pytest.mark.parametrize("mode", ["rate", "speed"])
def test_press_work_is_the_sum_over_steps_of_the_strain_times_the_virial(mode):
    """W = sum over steps of eps_step 2 V sigma_c, sigma_c the virial stress of the state
    each step starts from (the samples' own stress, compute_forces) and eps_step the
    step's Hencky biaxial strain ln(L_x after / L_x before): what the kernel sums, to
    round-off. No topology pass in the steps (a pass would change the state between the
    sample and the step's forces)."""
    cfg = small_config(seed=2, numerics__topology_every=10**9)
    sim = Simulation(cfg)
    dt = cfg.numerics.dt
    sim.advance(20, dt, 0.0)  # relaxed a little; step 0's pass behind
    sim._begin("compress")
    rate, speed = (cfg.compress.rate, 0.0) if mode == "rate" else (0.0, 0.5)
    ref = 0.0
    for _ in range(60):
        _, _, stress = sim.evaluate()
        V = float(np.prod(sim.net.edges))
        x0 = float(sim.net.edges[0])
        sim.advance(1, dt, rate, speed)
        ref += (
            math.log(sim.net.edges[0] / x0)
            * 2.0
            * V
            * (0.5 * (stress[0, 0] + stress[1, 1]) - stress[2, 2])
        )
    assert ref > 0
    assert sim.press[ks.WORK] == pytest.approx(ref, rel=1e-9)
    if mode == "rate":  # the step's strain is exactly rate dt there
        assert sim.sample()["press_work"] == sim.press[ks.WORK]


# --------------------------------------------------------------------------
# the energy balance
# --------------------------------------------------------------------------

# The balance system: the yield forces off (so the dissipation is zeta |v|^2 + zeta_s
# ndot^2, nothing lost at a yield surface), no topology pass after step 0, and stiffness
# softened (n_min 0.2, k_b 0.5: the largest node stiffness ~135 k_e/n0, against ~7500 at
# the defaults) so that dt = 2e-3 ... 5e-4 is in the asymptotic range of the first-order
# scheme, dt K_max < 0.3 zeta (docs/model.md, "Press work").
BALANCE = dict(
    model={"F_y": 0.0, "F_y_slide": 0.0, "F_y_end": 0.0, "k_b": 0.5},
    numerics={"topology_every": 10**9, "n_min": 0.2},
    relax={"t_max": 1.0, "t_min": 1.0, "sample_dt": 0.5},
)


def balance_terms(net0, dt: float, t: float, rate: float):
    """(W, Delta U, D) of a compression of ``net0`` at the Hencky ``rate`` for time ``t``
    in steps of dt, with the balance config; the test's own diagnostic, outside the step
    loop (which it leaves as it is).

    W is the engine's own ``press_work`` (the kernel's accumulator); U the sampled
    energy_stretch + energy_bend; D = sum over steps of zeta |dR_i|^2/dt + zeta_s
    sum_k dn_k^2/dt, read from the states before and after each step:
    dR_i = R_i' - exp(kappa dt) R_i is node i's non-affine displacement, and the
    transfer through slot k of a fiber, dn_k = sum_{j<=k} (n_j - n_j'), rebuilt from
    the fractions (a transfer takes from entry k what it gives to k + 1).
    """
    cfg = small_config(numerics__dt=dt, **BALANCE)
    sim = Simulation(cfg, net=net0.copy())
    sim.clock.step = 1  # not a topology step
    sim._begin("compress")
    zeta, zeta_s = cfg.model.zeta, cfg.model.zeta_s
    aff = np.array([math.exp(rate * dt), math.exp(rate * dt), math.exp(-2.0 * rate * dt)])
    es, eb, _ = sim.evaluate()
    u0 = es + eb
    net = sim.net
    D = 0.0
    for _ in range(int(round(t / dt))):
        R0, fn0, alive = net.R.copy(), net.fn.copy(), net.node_alive.copy()
        sim.advance(1, dt, rate)
        dR = net.R[alive] - aff * R0[alive]
        D += zeta * float(np.sum(dR * dR)) / dt
        moved = np.cumsum(fn0 - net.fn, axis=1)
        slots = np.arange(moved.shape[1])[None, :] < net.Z[:, None]
        D += zeta_s * float(np.sum(np.where(slots, moved, 0.0) ** 2)) / dt
    es, eb, _ = sim.evaluate()
    return float(sim.press[ks.WORK]), es + eb - u0, D


def test_press_work_balances_energy_and_dissipation_to_first_order_in_dt():
    """W - Delta U - D over one compression from the same relaxed state at dt, dt/2,
    dt/4: the residual halves with dt (first order, the scheme's order) and is under
    1 % of W at the smallest. Measured: 2.07 %, 1.12 %, 0.59 % of W, ratios 1.85, 1.89
    (docs/model.md, "Press work")."""
    cfg = small_config(numerics__dt=1e-3, **BALANCE)
    sim = Simulation(cfg)
    sim.relax(NullSink())  # the step-0 topology pass removed the ends born too short
    assert sim.net.n_nodes > 500
    res = []
    for dt in (2e-3, 1e-3, 5e-4):
        W, dU, D = balance_terms(sim.net, dt, 0.5, 0.1)
        assert W > 0 and D > 0
        res.append((W - dU - D) / W)
    ratios = [res[0] / res[1], res[1] / res[2]]
    assert all(1.6 < q < 2.4 for q in ratios), (res, ratios)
    assert 0 < res[2] < 0.01, res
