"""Whole runs on small boxes: conservation, invariants, reproducibility, convergence."""

import numba
import numpy as np
import pytest

from fibernet.engine import NullSink, Simulation
from fibernet.kernels.state import USED
from helpers import small_config


class Recorder(NullSink):
    def __init__(self):
        self.samples = []
        self.snaps = []

    def on_sample(self, sim, s):
        self.samples.append(s)
        sim.check()

    def on_snapshot(self, sim, label, snap):
        self.snaps.append((label, snap))


def run(cfg):
    sim = Simulation(cfg)
    rec = Recorder()
    sim.run(rec)
    return sim, rec


@pytest.fixture(scope="module")
def base_run():
    return run(small_config())


def test_conservation_and_invariants_through_a_run(base_run):
    sim, rec = base_run
    np.testing.assert_allclose(sim.net.fiber_n_sum(), sim.net.n_t, rtol=0, atol=1e-10)
    sim.net.check(n_min=sim.config.numerics.n_min)
    total = {k: sum(s[k] for s in rec.samples) for k in ("removals", "creations", "rejected")}
    # the run exercised every kind of topology event (else the checks above prove little)
    assert total["removals"] > 0 and total["creations"] > 0
    assert rec.samples[-1]["d_over_d0"] == pytest.approx(0.5, abs=1e-12)
    labels = [label for label, _ in rec.snaps]
    assert labels[0] == "relaxed" and labels[-1] == "final"
    # snapshots are self-consistent: every strand's n and both ends sum to n_t per fiber
    snap = rec.snaps[-1][1]
    per_fiber = np.bincount(
        snap["strand_fiber"], weights=snap["strand_n"], minlength=snap["fiber_Z"].size
    ) + snap["end_n"].sum(axis=1)
    np.testing.assert_allclose(per_fiber, sim.net.n_t, atol=1e-10)


def test_compression_is_volume_preserving_and_exact(base_run):
    sim, rec = base_run
    L0 = sim.config.box.L
    for s in rec.samples:
        e = s["edges"]
        assert np.prod(e) == pytest.approx(L0**3, rel=1e-12)
        assert e[2] / L0 == pytest.approx(s["d_over_d0"], rel=1e-14)
        assert e[0] == pytest.approx(e[1], rel=1e-14)


def test_same_seed_same_numbers(base_run):
    _, rec = base_run
    _, rec2 = run(small_config())
    for a, b in zip(rec.samples, rec2.samples, strict=True):
        for k in a:
            if k != "wall_time":
                assert np.array_equal(a[k], b[k]), k
    _, rec3 = run(small_config(seed=4))
    assert rec3.samples[-1]["sigma_c"] != rec.samples[-1]["sigma_c"]


def test_thread_count_does_not_change_results(base_run):
    _, rec = base_run
    n = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        _, rec1 = run(small_config())
    finally:
        numba.set_num_threads(n)
    assert [s["sigma_c"] for s in rec1.samples] == [s["sigma_c"] for s in rec.samples]
    assert [s["nodes"] for s in rec1.samples] == [s["nodes"] for s in rec.samples]


def test_compression_builds_stress(base_run):
    _, rec = base_run
    comp = [s for s in rec.samples if s["stage"] == 1]
    assert comp[-1]["sigma_c"] > 10 * abs(rec.samples[0]["sigma_c"]) + 0.01
    assert comp[-1]["energy_stretch"] > comp[0]["energy_stretch"]


def sigma_at(rec, d):
    s = [x for x in rec.samples if x["stage"] == 1]
    dd = np.array([x["d_over_d0"] for x in s])
    sc = np.array([x["sigma_c"] for x in s])
    return float(np.interp(d, dd[::-1], sc[::-1]))


def test_dt_convergence():
    """sigma_c with dt and dt/2 agree within a few per cent (same initial network)."""
    base = dict(
        box={"L": 7.0},
        network={"n_t": 10.0},
        compress={"rate": 0.05, "d_final": 0.5, "sample_dlnd": 0.05},
    )
    out = {}
    for dt in (0.02, 0.01):
        cfg = small_config(**base, numerics={"dt": dt})
        _, out[dt] = run(cfg)
    for d in (0.8, 0.6, 0.5):
        a, b = sigma_at(out[0.02], d), sigma_at(out[0.01], d)
        assert a == pytest.approx(b, rel=0.05), (d, a, b)


@pytest.mark.slow
def test_longer_fibers_give_higher_stress():
    res = {}
    for n_t in (3.0, 10.0):
        cfg = small_config(
            box={"L": 7.0},
            network={"n_t": n_t},
            compress={"rate": 0.05, "d_final": 0.5, "sample_dlnd": 0.05},
        )
        _, res[n_t] = run(cfg)
    for d in (0.8, 0.6):
        assert sigma_at(res[10.0], d) > 2 * sigma_at(res[3.0], d)


def test_defaults_are_the_literal_reading(base_run):
    """Spelling out the literal reading's options changes nothing, bit for bit."""
    _, rec = base_run
    cfg = small_config(
        model={"F_y_slide": 0.1, "F_y_end": 0.1, "yield_rule": "gate", "stretch": "paper"}
    )
    _, rec2 = run(cfg)
    assert [s["sigma_c"] for s in rec2.samples] == [s["sigma_c"] for s in rec.samples]
    _, rec3 = run(small_config(model={"F_y_end": 0.01}))
    assert [s["sigma_c"] for s in rec3.samples] != [s["sigma_c"] for s in rec.samples]


def test_step_loop_equals_the_plain_kernels_to_the_bit():
    """run_steps (per-thread mu rows, fused passes, its own topology scratch) against the
    plain per-fiber kernels called one by one from Python, over steps that include
    topology passes: the same network to the bit (the fused passes of kernels/step.py
    checked against the reference kernels they fuse)."""
    import math

    import numpy as np

    from fibernet.engine import Simulation
    from fibernet.kernels.forces import compute_forces, fiber_columns, gather_nodes
    from fibernet.kernels.motion import move_nodes
    from fibernet.kernels.sliding import slide
    from helpers import params_for, topology_pass

    cfg = small_config(seed=7)
    sim = Simulation(cfg)
    dt, rate, every = cfg.numerics.dt, cfg.compress.rate, cfg.numerics.topology_every
    sim.advance(3 * every, dt, 0.0)  # relaxed a little, off step 0
    ref = sim.net.copy()
    p = params_for(cfg)
    n = 4 * every + 3
    edges0 = sim.clock.edges0.copy()
    tau0, step0 = sim.clock.stage_time, sim.clock.step
    sim.advance(n, dt, rate)

    from fibernet.kernels.workspace import Workspace

    ws = Workspace(ref)
    aff = np.array([math.exp(rate * dt), math.exp(rate * dt), math.exp(-2.0 * rate * dt)])
    created = 0
    for s in range(n):
        if (step0 + s) % every == 0:
            ref.reserve(spare_nodes=2 * ref.n_fibers, z_headroom=2)
            if ws.shape != (ref.n_fibers, ref.z_capacity, ref.node_capacity):
                ws = Workspace(ref)
            c = topology_pass(ref, p)
            created += int(c[0] + c[1])
        fiber_columns(ref.fib_nodes, ref.Z, ref.node_fib, ws.fib_col)
        compute_forces(ref.arrays(), p, ws.step_scratch(by_thread=False), False)
        gather_nodes(ref.node_alive, ws.fnode, ws.Fn, ws.Kn)
        slide(ref.Z, ref.fn, ws.mu, ws.dmu, p, dt, ws.delta, ws.slide_count)
        move_nodes(ref.R, ref.node_alive, ws.Fn, ws.Kn, p, dt, aff, ws.moved)
        # math.exp, as the step loop (libm); numpy's vector exp may differ by an ulp
        tau = tau0 + (s + 1) * dt
        ref.edges[:] = [
            edges0[0] * math.exp(rate * tau),
            edges0[1] * math.exp(rate * tau),
            edges0[2] * math.exp(-2.0 * rate * tau),
        ]
    assert created > 0  # the passes did change the network
    net = sim.net
    zc = min(net.z_capacity, ref.z_capacity)
    np.testing.assert_array_equal(net.Z, ref.Z)
    np.testing.assert_array_equal(
        net.node_alive[: ref.node_capacity], ref.node_alive[: net.node_capacity]
    )
    np.testing.assert_array_equal(net.fib_nodes[:, :zc], ref.fib_nodes[:, :zc])
    np.testing.assert_array_equal(net.fn[:, : zc + 1], ref.fn[:, : zc + 1])
    alive = np.nonzero(net.node_alive)[0]
    np.testing.assert_array_equal(net.R[alive], ref.R[alive])
    np.testing.assert_array_equal(net.edges, ref.edges)


def test_growth_at_a_sample_does_not_change_it(base_run):
    """The node ids a network has room for are not physics: a run whose network must
    grow gives every sample to the bit of one that never needs to. (Growth refits the
    workspace, which holds the last step's slide counts and yield flags that a sample
    reads: a sample that grew the network read them as zeros.)"""
    _, ref = base_run
    sim = Simulation(small_config())
    # as little room as the step loop accepts (Simulation._ensure_capacity): growth
    # comes at once and often
    net = sim.net
    tight = net.copy()
    n = int(net.meta[USED]) + 2 * net.n_fibers
    for name in ("R", "node_alive", "node_fib", "node_slot", "node_tag", "free_nodes"):
        setattr(tight, name, getattr(net, name)[:n].copy())
    sim.net = tight
    sim.ws.fit(tight)
    rec = Recorder()
    sim.run(rec)
    assert sim.net.node_capacity > n  # it grew
    assert len(rec.samples) == len(ref.samples)
    for a, b in zip(ref.samples, rec.samples):
        for k in a.keys() - {"wall_time"}:
            assert np.array_equal(a[k], b[k]), k
