"""Whole runs on small boxes: conservation, invariants, reproducibility, convergence."""
import numba
import numpy as np
import pytest

from fibernet.engine import NullSink, Simulation

from conftest import small_config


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
    labels = [l for l, _ in rec.snaps]
    assert labels[0] == "relaxed" and labels[-1] == "final"
    # snapshots are self-consistent: every strand's n and both ends sum to n_t per fiber
    snap = rec.snaps[-1][1]
    per_fiber = np.bincount(snap["strand_fiber"], weights=snap["strand_n"],
                            minlength=snap["fiber_Z"].size) + snap["end_n"].sum(axis=1)
    np.testing.assert_allclose(per_fiber, sim.net.n_t, atol=1e-10)


def test_compression_is_volume_preserving_and_exact(base_run):
    sim, rec = base_run
    L0 = sim.config.box.L
    for s in rec.samples:
        e = s["edges"]
        assert np.prod(e) == pytest.approx(L0 ** 3, rel=1e-12)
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
    base = dict(box={"L": 7.0}, network={"n_t": 10.0}, compress={"rate": 0.05, "d_final": 0.5,
                                                                  "sample_dlnd": 0.05})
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
        cfg = small_config(box={"L": 7.0}, network={"n_t": n_t},
                           compress={"rate": 0.05, "d_final": 0.5, "sample_dlnd": 0.05})
        _, res[n_t] = run(cfg)
    for d in (0.8, 0.6):
        assert sigma_at(res[10.0], d) > 2 * sigma_at(res[3.0], d)


def test_defaults_are_the_literal_reading(base_run):
    """Spelling out the literal reading's options changes nothing, bit for bit."""
    _, rec = base_run
    cfg = small_config(model={"F_y_slide": 0.1, "F_y_end": 0.1, "yield_rule": "gate",
                              "stretch": "paper"})
    _, rec2 = run(cfg)
    assert [s["sigma_c"] for s in rec2.samples] == [s["sigma_c"] for s in rec.samples]
    _, rec3 = run(small_config(model={"F_y_end": 0.01}))
    assert [s["sigma_c"] for s in rec3.samples] != [s["sigma_c"] for s in rec.samples]
