"""Presses (issue 14): the mold closing at constant speed, and what a press measures.

Speed mode's kinematics are checked exactly (L_z linear in time, constant volume, the
end exactly at d_final); its dynamics against rate mode at the equivalent rate; the
new observables against their definitions.
"""

from __future__ import annotations

import numpy as np
import pytest

from fibernet import api, runner
from fibernet.plan import compress_plan, peak_rate, time_at
from helpers import assert_one_line_error, invoke, small_config, write


def compression(res):
    obs = res.observables
    comp = np.nonzero(obs["stage"] == 1)[0]
    t0 = res.time[np.nonzero(obs["stage"] == 0)[0][-1]]
    return obs, comp, t0


@pytest.fixture(scope="module")
def speed_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("speed")
    cfg = small_config(
        compress={"mode": "speed", "speed": 0.6, "d_final": 0.5, "sample_dlnd": 0.05}
    )
    runner.run(cfg, d / "s.h5")
    return cfg, api.load(d / "s.h5")


def test_speed_mode_closes_linearly_at_constant_volume_and_ends_at_d_final(speed_run):
    cfg, res = speed_run
    obs, comp, t0 = compression(res)
    L = cfg.box.L
    edges = np.asarray(obs["edges"])[comp]
    t = res.time[comp] - t0
    np.testing.assert_allclose(edges[:, 2], L - cfg.compress.speed * t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(edges.prod(axis=1), L**3, rtol=1e-13)
    assert obs["d_over_d0"][comp[-1]] == pytest.approx(cfg.compress.d_final, abs=1e-13)
    assert t[-1] == pytest.approx(time_at(cfg, cfg.compress.d_final), rel=1e-12)
    # the samples sit on the d/d0 grid, to the nearest step (apart from those added at
    # the snapshots' steps)
    dt, _, _, _, sample_steps, _ = compress_plan(cfg)
    step0 = res.step[np.nonzero(obs["stage"] == 0)[0][-1]]
    on_grid = np.isin(res.step[comp] - step0, sorted(sample_steps))
    grid = np.exp(-np.arange(1, 14) * cfg.compress.sample_dlnd)
    got = np.asarray(obs["d_over_d0"])[comp][on_grid][: len(grid)]
    assert np.all(np.abs(got - grid) <= cfg.compress.speed * dt / L + 1e-12)


def test_strain_rate_and_press_force_follow_their_definitions(speed_run):
    cfg, res = speed_run
    obs, comp, _ = compression(res)
    edges = np.asarray(obs["edges"])
    np.testing.assert_allclose(
        obs["strain_rate"][comp], cfg.compress.speed / (2 * edges[comp, 2]), rtol=1e-14
    )
    assert obs["strain_rate"][comp[-1]] == pytest.approx(peak_rate(cfg), rel=1e-12)
    assert np.all(obs["strain_rate"][obs["stage"] == 0] == 0)
    np.testing.assert_allclose(
        obs["press_force"], obs["sigma_c"] * edges[:, 0] * edges[:, 1], rtol=1e-14
    )


def test_speed_mode_agrees_with_rate_mode_over_a_small_step(tmp_path):
    """Over d/d0 = 1 -> 0.96 the instantaneous rate of a constant speed changes by 4 %;
    sigma_c then matches a rate-mode run at the mean rate much more closely than it
    matches one at twice that rate."""
    L, v, d_final = 6.0, 0.12, 0.96
    mean_rate = v / (2 * L) * np.mean(1 / np.linspace(1, d_final, 101))
    common = dict(compress__d_final=d_final, compress__sample_dlnd=0.01, numerics__dt=0.01)
    runs = {
        "speed": small_config(compress__mode="speed", compress__speed=v, **common),
        "rate": small_config(compress__rate=mean_rate, **common),
        "rate2": small_config(compress__rate=2 * mean_rate, **common),
    }
    end = {}
    for name, cfg in runs.items():
        runner.run(cfg, tmp_path / f"{name}.h5")
        end[name] = api.load(tmp_path / f"{name}.h5").observables["sigma_c"][-1]
    near = abs(end["speed"] - end["rate"])
    far = abs(end["rate2"] - end["rate"])
    assert far > 0
    assert near < 0.2 * far, end


def test_the_default_mode_is_the_rate_mode():
    cfg = small_config()
    assert cfg.compress.mode == "rate"
    assert peak_rate(cfg) == cfg.compress.rate
    assert time_at(cfg, 0.5) == -np.log(0.5) / (2 * cfg.compress.rate)


@pytest.mark.parametrize(
    "override, key",
    [
        ("compress.speed=-1", "compress.speed"),
        ("compress.speed=0", "compress.speed"),
        ("compress.mode=squeeze", "compress.mode"),
    ],
)
def test_bad_press_values_are_one_line_errors(tmp_path, override, key):
    toml = write(tmp_path / "c.toml", small_config().to_toml())
    assert_one_line_error(invoke("validate", toml, "--set", override), 2, key)


def test_a_speed_too_fast_for_the_step_is_refused_with_the_peak_rate(tmp_path):
    toml = write(tmp_path / "c.toml", small_config().to_toml())
    res = invoke("validate", toml, "--set", "compress.mode=speed", "--set", "compress.speed=20")
    assert_one_line_error(res, 2, "numerics.dt", "peak rate")
