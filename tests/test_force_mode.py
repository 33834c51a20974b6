"""The force-controlled press (issue "Real presses"): ``compress.mode = "force"``.

The press holds the compressive stress ``compress.sigma`` after a linear ramp and the
gap follows from the network; a proportional controller sets the box's rate, at most
``compress.rate`` either way (kernels/step.py, ``press_rate``). Checked: the stress is
held within 2 % after the ramp on the quickstart system (mean over each sample
interval); the kinematics (constant volume, the exact end at d_final, the rate within
its cap); the three ways the stage ends, each said in one line in the summary and the
file; the hold keeps the gap; resume from every safe point is bitwise; bad keys are
one-line errors.
"""

from __future__ import annotations

import numpy as np
import pytest

from fibernet import api, engine, runner
from fibernet.config import load_config
from fibernet.kernels import state as ks
from fibernet.output import read
from helpers import (
    REPO,
    Capture,
    all_text,
    assert_one_line_error,
    invoke,
    resumed_from_each_safe_point,
    small_config,
    write,
)


class Recorder(engine.NullSink):
    """Samples, with the mean sigma_c over the steps since the previous sample (the
    press's per-step sums, reset after each sample), and snapshots."""

    def __init__(self):
        self.samples, self.means, self.snaps = [], [], []

    def on_sample(self, sim, s):
        n = sim.press[ks.SMP_N]
        self.samples.append(dict(s, stage_time=sim.clock.stage_time))
        self.means.append(sim.press[ks.SMP_SUM] / n if n else np.nan)

    def on_snapshot(self, sim, label, snap):
        self.snaps.append((label, snap))


def force_config(**over):
    return small_config(
        compress={"mode": "force", "rate": 0.2, "d_final": 0.5, "sample_dt": 0.2, **over}
    )


@pytest.fixture(scope="module")
def quickstart_force():
    cfg = load_config(
        REPO / "configs" / "quickstart.toml",
        [
            "compress.mode=force",
            "compress.sigma=0.3",
            "compress.ramp=4",
            "compress.t_max=10",
            "compress.sample_dt=1",
        ],
    )
    sim = engine.Simulation(cfg)
    rec = Recorder()
    sim.run(rec)
    return cfg, sim, rec


def test_the_press_holds_sigma_within_2_percent_after_the_ramp(quickstart_force):
    cfg, sim, rec = quickstart_force
    comp = [i for i, s in enumerate(rec.samples) if s["stage"] == 1]
    t = np.array([rec.samples[i]["stage_time"] for i in comp])
    mean = np.array([rec.means[i] for i in comp])
    after = t > cfg.compress.ramp + 1e-9
    assert after.sum() == 6  # t = 5 ... 10, each the mean over the second before it
    err = mean[after] / cfg.compress.sigma - 1
    assert np.all(np.abs(err) < 0.02), err
    # during the ramp the stress rises with its target
    assert np.all(np.diff(mean[~after]) > 0)
    assert sim.press_end.startswith("force press ended at compress.t_max = 10")


def test_the_force_press_moves_the_box_at_constant_volume_within_its_rate(quickstart_force):
    cfg, sim, rec = quickstart_force
    comp = [s for s in rec.samples if s["stage"] == 1]
    edges = np.array([s["edges"] for s in comp])
    np.testing.assert_allclose(edges.prod(axis=1), cfg.box.L**3, rtol=1e-12)
    rate = np.array([s["strain_rate"] for s in comp])
    assert np.all(np.abs(rate) <= cfg.compress.rate)
    d = np.array([s["d_over_d0"] for s in comp])
    assert np.all((d > cfg.compress.d_final) & (d < 1))
    W = np.array([s["press_work"] for s in comp])
    assert np.all(W > 0)


def test_the_stage_ends_exactly_at_d_final_and_says_so(tmp_path):
    # a target the network carries just past d_final = 0.97 (sigma_c ~ 0.05 at d/d0 ~
    # 0.96), approached below the rate cap (within cap/gain = 20 % of the target)
    cfg = force_config(sigma=0.05, ramp=0.5, d_final=0.97, t_max=20, gain=1.0)
    rec = Recorder()
    sim = engine.Simulation(cfg)
    sim.run(rec)
    last = [s for s in rec.samples if s["stage"] == 1][-1]
    assert last["d_over_d0"] == pytest.approx(0.97, abs=1e-13)
    assert 0 < last["strain_rate"] < cfg.compress.rate
    assert sim.press_end.startswith("force press reached d_final = 0.97")


def test_a_network_that_cannot_carry_the_force_stops_cleanly(tmp_path):
    """sigma far beyond what the network carries: the gap reaches d_final at the fastest
    allowed rate; the run says so, skips the hold and exits 0 with a complete file."""
    cfg = force_config(sigma=50.0, ramp=0.0, t_max=50).replace(**{"hold.t": 1.0})
    toml = write(tmp_path / "c.toml", cfg.to_toml())
    out = tmp_path / "o.h5"
    res = invoke("run", toml, "-o", out)
    text = all_text(res)
    assert res.exit_code == 0, text
    assert "Traceback" not in text
    line = [x for x in text.splitlines() if "could not carry" in x]
    assert len(line) == 1 and "d_final = 0.5" in line[0] and "(no hold)" in line[0], text
    data = read(out)
    assert data["complete"]
    assert "could not carry sigma = 50" in data["attrs"]["compress_end"]
    stage = data["observables"]["stage"]["value"]
    assert 2 not in set(stage.tolist())  # no hold
    rate = data["observables"]["strain_rate"]["value"][stage == 1]
    assert rate[-1] == cfg.compress.rate
    assert data["observables"]["d_over_d0"]["value"][-1] == pytest.approx(0.5, abs=1e-13)
    # the line's t is the run's time, as the samples give it (it was the press's own)
    t_end = data["observables"]["d_over_d0"]["step"][-1] * cfg.numerics.dt
    assert f"at t = {t_end:.4g} (" in line[0] and "into the press)" in line[0], line[0]
    # inspect says the hold was skipped, not "done (0 samples)"
    stages = dict(api.load(out).summary_rows())["stages"]
    assert stages.endswith("hold skipped (the network could not carry the press's force)")


def test_t_max_ends_the_stage_in_the_summary_and_the_file(tmp_path):
    cfg = force_config(sigma=0.05, ramp=0.2, t_max=0.6)
    out = tmp_path / "o.h5"
    summary = runner.run(cfg, out)
    assert summary["compress_end"].startswith("force press ended at compress.t_max = 0.6")
    data = read(out)
    assert data["attrs"]["compress_end"] == summary["compress_end"]
    obs = data["observables"]
    comp = obs["stage"]["value"] == 1
    t = obs["stage"]["time"][comp] - obs["stage"]["time"][~comp][-1]
    np.testing.assert_allclose(t, [0.2, 0.4, 0.6], atol=1e-9)  # on the sample_dt grid


def test_hold_after_a_force_press_keeps_the_gap():
    cfg = force_config(sigma=0.05, ramp=0.2, t_max=0.6).replace(
        **{"hold.t": 0.3, "hold.sample_dt": 0.1}
    )
    rec = Recorder()
    engine.Simulation(cfg).run(rec)
    comp = [s for s in rec.samples if s["stage"] == 1]
    hold = [s for s in rec.samples if s["stage"] == 2]
    assert len(hold) == 3
    for s in hold:
        assert np.array_equal(s["edges"], comp[-1]["edges"])
        assert s["strain_rate"] == 0.0 and s["press_work"] == 0.0


def test_snapshots_where_the_gap_passes_them():
    cfg = force_config(sigma=5.0, ramp=0.0, t_max=10).replace(**{"output.snapshots": (0.8, 0.6)})
    rec = Recorder()
    engine.Simulation(cfg).run(rec)
    labels = [label for label, _ in rec.snaps]
    assert labels == ["relaxed", "d=0.8", "d=0.6", "final"]
    dt, step = cfg.numerics.dt, np.exp(-2 * cfg.compress.rate * cfg.numerics.dt)
    for (label, snap), d in zip(rec.snaps[1:3], (0.8, 0.6)):
        # the first step at or below the gap: within one step's strain of it
        assert d * step <= snap["d_over_d0"] <= d, (label, snap["d_over_d0"], dt)


def test_resume_from_every_safe_point_of_a_force_press_is_bitwise(tmp_path, monkeypatch):

    monkeypatch.setattr(engine, "MAX_CHUNK", 7)
    cfg = small_config(
        relax={"t_max": 0.4, "t_min": 0.2, "sample_dt": 0.2},
        compress={
            "mode": "force",
            "rate": 0.3,
            "sigma": 0.2,
            "ramp": 0.3,
            "t_max": 1.2,
            "sample_dt": 0.3,
            "control_every": 3,
            "d_final": 0.5,
        },
        hold={"t": 0.1, "sample_dt": 0.05},
        output={"snapshots": [0.97]},
    )
    sim = engine.Simulation(cfg)
    ref = Capture()
    final = sim.run(ref)
    assert any(np.any(s["d_over_d0"] < 0.97) for _, _, s in ref.samples)
    assert [s["label"] for s in ref.snaps] == ["relaxed", "d=0.97", "final"]
    phases = set()
    for meta, back in resumed_from_each_safe_point(cfg, ref, final, tmp_path / "s.ckpt"):
        assert back.press_end == sim.press_end
        phases.add((meta["pos"]["phase"], meta["pos"]["done"] > 0))
    assert ("compress", True) in phases and ("hold", True) in phases


@pytest.mark.parametrize(
    "override, key",
    [
        ("compress.sigma=0", "compress.sigma"),
        ("compress.sigma=-1", "compress.sigma"),
        ("compress.ramp=-1", "compress.ramp"),
        ("compress.t_max=0", "compress.t_max"),
        ("compress.t_max=-2", "compress.t_max"),
        ("compress.sample_dt=0", "compress.sample_dt"),
        ("compress.gain=0", "compress.gain"),
        ("compress.control_every=0", "compress.control_every"),
        ("compress.mode=squeeze", "compress.mode"),
    ],
)
def test_bad_force_keys_are_one_line_errors(tmp_path, override, key):
    toml = write(tmp_path / "c.toml", force_config().to_toml())
    assert_one_line_error(invoke("validate", toml, "--set", override), 2, key)


def test_a_step_longer_than_the_sample_spacing_is_refused(tmp_path):
    toml = write(tmp_path / "c.toml", force_config().to_toml())
    res = invoke("validate", toml, "--set", "compress.sample_dt=0.01")
    assert_one_line_error(res, 2, "numerics.dt", "compress.sample_dt")


def test_force_is_a_documented_mode():
    from fibernet.schema import FIELDS

    assert "force" in FIELDS["compress.mode"].choices
    assert force_config().compress.mode == "force"


def test_a_ramp_longer_than_the_press_may_last_is_warned():
    """compress.ramp = 100 with t_max = 10 ended at a target of sigma / 10, silently."""
    from fibernet import limits

    def ramp_notes(**over):
        notes = limits.check(force_config(sigma=0.2, **over), available=float("inf"))
        return [w for w in notes if w.startswith("compress.ramp")]

    (note,) = ramp_notes(ramp=100.0, t_max=10.0)
    assert "stops at 0.1 of sigma = 0.2" in note
    assert ramp_notes(ramp=5.0, t_max=10.0) == []
