"""Every snapshot's step has an observables sample (issue "Ecosystem II", "Snapshots
carry their numbers"): a snapshot off the sample grid gets a sample added at its step,
and the added rows leave every other sample's values as they were without the snapshot.
"""

import numpy as np
import pytest

from fibernet import engine, plan
from helpers import small_config

SNAPS = (0.9, 0.7, 0.5)  # the quickstart's (the default)


class Recorder(engine.NullSink):
    def __init__(self):
        self.samples, self.snaps = [], []

    def on_sample(self, sim, s):
        self.samples.append((sim.clock.step, sim.clock.time, s))

    def on_snapshot(self, sim, label, snap):
        self.snaps.append(snap)


CONFIGS = {
    # the quickstart's press (rate 0.05 down to d_final = 0.3, a sample every 0.02 in
    # ln d) and snapshots on small_config's network
    "quickstart-sized": dict(
        compress={"rate": 0.05, "d_final": 0.3, "sample_dlnd": 0.02},
        output={"snapshots": list(SNAPS)},
    ),
    # small_config's paper-like press, snapshots off its grid of 0.05 in ln d
    "small paper-like": dict(output={"snapshots": [0.93, 0.8, 0.66, 0.55]}),
    "speed": dict(
        compress={"mode": "speed", "speed": 0.5, "d_final": 0.5, "sample_dlnd": 0.05},
        output={"snapshots": [0.9, 0.75, 0.6]},
    ),
    "force": dict(
        compress={
            "mode": "force",
            "rate": 0.2,
            "sigma": 5.0,
            "ramp": 0.0,
            "t_max": 10.0,
            "sample_dt": 0.2,
            "d_final": 0.5,
        },
        output={"snapshots": [0.9, 0.8, 0.6]},
    ),
}


def _run(over):
    rec = Recorder()
    engine.Simulation(small_config(**over)).run(rec)
    return rec


@pytest.fixture(scope="module", params=list(CONFIGS))
def runs(request):
    """(name, the run, the same run without the added samples, the run with no
    snapshots). Without the added samples is the code before them: ``_emit`` skips
    the samples that do not reset the counts (the ones added at snapshots)."""
    over = CONFIGS[request.param]
    rec = _run(over)
    with pytest.MonkeyPatch.context() as mp:
        emit = engine.Simulation._emit
        mp.setattr(
            engine.Simulation,
            "_emit",
            lambda self, sink, reset=True: emit(self, sink) if reset else None,
        )
        before = _run(over)
    plain = _run({**over, "output": {"snapshots": []}})
    return request.param, rec, before, plain


def test_every_snapshot_has_a_sample_at_its_step(runs):
    name, rec, _, _ = runs
    by_step = {}
    for step, _, s in rec.samples:
        assert step not in by_step, (name, "two samples at step", step)
        by_step[step] = s
    labels = [snap["label"] for snap in rec.snaps]
    assert labels == [
        "relaxed",
        *[f"d={d:.3g}" for d in CONFIGS[name]["output"]["snapshots"]],
        "final",
    ]
    for snap in rec.snaps:
        assert snap["step"] in by_step, (name, snap["label"])
        s = by_step[snap["step"]]
        assert s["d_over_d0"] == snap["d_over_d0"], (name, snap["label"])
        assert s["stage"] == snap["stage"]
    steps = [step for step, _, _ in rec.samples]
    assert steps == sorted(steps)


def _same(x, y, where):
    assert list(x) == list(y), where
    for k in x:
        if k != "wall_time":
            assert np.asarray(x[k]).dtype == np.asarray(y[k]).dtype, (*where, k)
            assert np.array_equal(x[k], y[k]), (*where, k)


def test_added_samples_leave_the_other_samples_bit_for_bit(runs):
    name, rec, before, plain = runs
    snap_steps = {snap["step"] for snap in rec.snaps}
    old = {step: (t, s) for step, t, s in before.samples}
    new = {step: (t, s) for step, t, s in rec.samples}
    # only rows are added, each at a snapshot's step, and the old rows are unchanged
    assert set(old) <= set(new)
    added = set(new) - set(old)
    assert added and added <= snap_steps, name
    for step, (t, x) in old.items():
        assert t == new[step][0]
        _same(x, new[step][1], (name, step))
    # the snapshots too
    assert len(rec.snaps) == len(before.snaps)
    for a, b in zip(before.snaps, rec.snaps):
        assert list(a) == list(b)
        assert all(np.array_equal(a[k], b[k]) for k in a), (name, a["label"])


def test_the_sample_grid_is_that_of_a_run_without_snapshots(runs):
    # the rows of a run with no snapshots are on the same steps; their values are not
    # compared bit for bit: stopping the loop at a snapshot's step (as before the added
    # samples) splits the step loop's calls there, which moves the last bits
    name, rec, _, plain = runs
    snap_steps = {snap["step"] for snap in rec.snaps}
    steps = {step for step, _, _ in rec.samples}
    grid = {step for step, _, _ in plain.samples}
    assert steps == grid | snap_steps, name


def test_the_quickstart_plan_puts_three_snapshots_off_the_grid():
    # the case the issue names: d = 0.9, 0.7, 0.5 fall between the quickstart's samples
    cfg = small_config(**CONFIGS["quickstart-sized"])
    _, _, _, events, sample_steps, snaps = plan.compress_plan(cfg)
    assert len(snaps) == 3 and not set(snaps) & sample_steps
    assert set(events) == sample_steps | set(snaps) | {events[-1]}


@pytest.mark.parametrize("mode", ["rate", "force"])
def test_with_a_hold_d_final_is_the_press_end_and_final_comes_after_the_hold(mode, tmp_path):
    """With a hold, d_final in output.snapshots was folded into "final", written after
    the hold: the network at the end of pressing could not be kept. It is the press's
    last state: the final snapshot of the same run without the hold, to the bit; and a
    resume from every safe point writes it exactly once."""
    from helpers import Capture, resumed_from_each_safe_point

    press = {"d_final": 0.5}
    if mode == "force":  # a force the network carries, reaching d_final below the cap
        press = {
            "mode": "force",
            "rate": 0.5,
            "sigma": 0.3,
            "ramp": 1.0,
            "t_max": 100.0,
            "sample_dt": 0.5,
            "d_final": 0.5,
        }
    over = dict(compress=press, output={"snapshots": [0.9, 0.5]}, numerics={"dt": 0.005})
    held = small_config(hold={"t": 0.5, "sample_dt": 0.1}, **over)
    rec = Capture()
    sim = engine.Simulation(held)
    sim.run(rec)
    labels = [(s["label"], int(s["stage"])) for s in rec.snaps]
    assert labels == [("relaxed", 0), ("d=0.9", 1), ("d=0.5", 1), ("final", 2)]
    plain = _run(over)  # no hold: its final snapshot is the end of pressing
    end, last = rec.snaps[2], plain.snaps[-1]
    assert [s["label"] for s in plain.snaps] == ["relaxed", "d=0.9", "final"]
    for k in ("step", "position", "node_id", "edges", "strand_n", "end_n"):
        assert np.array_equal(end[k], last[k]), k
    # resumed from the safe points on either side of the press's end (each resume runs
    # to the end: all of them would take a minute)
    before = [x for x in rec.states if x[2] == 2][-2:]
    after = [x for x in rec.states if x[2] == 3][:2]
    assert len(before) == len(after) == 2
    rec.states = before + after
    assert len(list(resumed_from_each_safe_point(held, rec, sim.final, tmp_path / "c"))) == 4
