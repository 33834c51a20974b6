"""Tests of the map from reduced units to a real charge (fibernet.material, docs/units.md):
the scales on hand-computed cases, the optional ``[material]`` section of the config, and
that without it the config, the CSV export, ``fibernet inspect`` and the run summary are
exactly what they were; with it, the physical values they add.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fibernet import api, material, theory
from fibernet.config import ConfigError, config_from_dict, load_config
from fibernet.export import csv_columns, export_csv
from fibernet.output import read
from fibernet.progress import format_summary
from fibernet.schema import RESULT_NEUTRAL_KEYS
from helpers import make_writer, run_summary, tomllib

# D = 10 um, phi = 0.1, isotropic (f = pi/4): b = pi D/(4 phi f) = D/phi = 100 um exactly
HAND = {
    "fiber_diameter": 10.0,
    "fiber_modulus": 100.0,
    "fiber_fraction": 0.1,
    "matrix_viscosity": 100.0,
}
GMT = {
    "fiber_diameter": 17.0,
    "fiber_modulus": 72.0,
    "fiber_fraction": 0.2,
    "matrix_viscosity": 1000.0,
}


def with_material(mat=HAND, **sections):
    return config_from_dict({"material": dict(mat), **sections})


# --------------------------------------------------------------------------
# the scales, by hand
# --------------------------------------------------------------------------


def test_scales_on_a_hand_computed_isotropic_case():
    """b = D/phi = 1e-4 m; k_s = 48 E pi D^4/64 / b^3 = (3 pi/4) 1e11 1e-20/1e-12 = 750 pi
    N/m; S = k_s/b = 7.5e6 pi Pa; zeta = 4 pi 100 1e-4/(ln 10 + 1/2); T = zeta/k_s =
    0.04/(750 (ln 10 + 1/2)) s."""
    s = material.scales(with_material())
    assert s["orientation_factor"] == math.pi / 4
    assert s["length_m"] == pytest.approx(1e-4, rel=1e-14)
    assert s["k_s_N_per_m"] == pytest.approx(750 * math.pi, rel=1e-13)
    assert s["stress_Pa"] == pytest.approx(7.5e6 * math.pi, rel=1e-13)
    assert s["zeta_Ns_per_m"] == pytest.approx(0.04 * math.pi / (math.log(10) + 0.5), rel=1e-13)
    T = 0.04 / (750 * (math.log(10) + 0.5))
    assert s["time_s"] == pytest.approx(T, rel=1e-13)
    assert s["rate_per_s"] == pytest.approx(1 / T, rel=1e-13)
    assert material.sigma_c_MPa(0.7, s) == pytest.approx(0.7 * 7.5 * math.pi, rel=1e-13)
    assert material.time_s(60.0, s) == pytest.approx(60 * T, rel=1e-13)
    assert material.rate_per_s(1e-2, s) == pytest.approx(1e-2 / T, rel=1e-13)
    # arrays convert element by element
    np.testing.assert_allclose(
        material.sigma_c_MPa(np.array([0.1, 0.7]), s), [0.75 * math.pi, 5.25 * math.pi], rtol=1e-13
    )


def test_scales_of_the_worked_gmt_example():
    """docs/units.md's table: planar (f = 2/pi), b = pi^2 D/(8 phi)."""
    s = material.scales(with_material(GMT, network={"orientation": "planar"}))
    D, E, phi, eta = 17e-6, 72e9, 0.2, 1000.0
    b = math.pi**2 * D / (8 * phi)
    k_s = 48 * E * (math.pi * D**4 / 64) / b**3
    zeta = 4 * math.pi * eta * b / (math.log(b / D) + 0.5)
    assert s["orientation_factor"] == 2 / math.pi
    assert s["length_m"] == pytest.approx(b, rel=1e-13)
    assert s["stress_Pa"] == pytest.approx(k_s / b, rel=1e-13)
    assert s["time_s"] == pytest.approx(zeta / k_s, rel=1e-13)
    # the numbers quoted in docs/units.md
    assert round(b * 1e6, 1) == 104.9
    assert round(s["stress_Pa"] / 1e6) == 117
    assert round(s["time_s"] * 1e5, 2) == 4.62
    assert round(material.sigma_c_MPa(0.7, s)) == 82
    assert round(material.rate_per_s(1e-2, s)) == 216
    assert material.summary(with_material(GMT, network={"orientation": "planar"}), 0.7, 0.3) == (
        "sigma_c = 82.02 MPa at d/d0 = 0.3000, r0 = b = 104.9 um, stress unit 117.2 MPa, "
        "time unit 4.624e-05 s, rate 216.3 1/s"
    )


def test_orientation_factor_follows_network_orientation():
    assert theory.orientation_factor("planar") == 2 / math.pi
    for other in ("isotropic", (0.5, 0.5, 0.0), None):
        assert theory.orientation_factor(other) == math.pi / 4
    iso = material.scales(with_material())
    planar = material.scales(with_material(network={"orientation": "planar"}))
    # b ~ 1/f, S = k_s/b ~ 1/b^4
    assert planar["length_m"] / iso["length_m"] == pytest.approx((math.pi / 4) / (2 / math.pi))
    assert planar["stress_Pa"] / iso["stress_Pa"] == pytest.approx(
        ((2 / math.pi) / (math.pi / 4)) ** 4
    )


def test_reference_values_other_than_one_are_divided_out():
    """A stored stress is in k/r0 (k: the strand's rest stiffness, k_e/n0 hookean, k_e/n0^2
    paper), a time in zeta/k, a length in r0."""
    base = material.scales(with_material())
    model = {"k_e": 2.0, "zeta": 3.0, "r0": 0.5, "n0": 2.0}
    for stretch, k in (("hookean", 2.0 / 2.0), ("paper", 2.0 / 4.0)):
        s = material.scales(with_material(model={**model, "stretch": stretch}))
        assert s["length_m"] == pytest.approx(base["length_m"] / 0.5)
        assert s["stress_Pa"] == pytest.approx(base["stress_Pa"] / (k / 0.5))
        assert s["time_s"] == pytest.approx(base["time_s"] / (3.0 / k))
        assert s["b_m"] == base["b_m"]  # the physical inputs do not move


# --------------------------------------------------------------------------
# the config section
# --------------------------------------------------------------------------


def test_material_is_all_or_nothing():
    assert material.scales(load_config(None)) is None
    for missing in HAND:
        partial = {k: v for k, v in HAND.items() if k != missing}
        with pytest.raises(ConfigError) as e:
            config_from_dict({"material": partial})
        assert len(str(e.value).splitlines()) == 1
        assert f"material.{missing}" in str(e.value) and "[material]" in str(e.value)
    with pytest.raises(ConfigError, match="material.fiber_fraction"):
        with_material({**HAND, "fiber_fraction": 1.0})
    with pytest.raises(ConfigError, match="material.fiber_diameter"):
        with_material({**HAND, "fiber_diameter": 0.0})


def test_absent_material_leaves_the_config_text_unchanged():
    plain = load_config(None, ["box.L=12", "model.F_y=0.2"])
    text = plain.to_toml()
    assert "material" not in text and "None" not in text
    assert "material" not in tomllib.loads(text)
    assert plain.to_dict()["material"] == {}
    assert all(v is None for v in vars(plain.material).values())
    # with [material] the text is the same plus the section at its end
    mat = plain.replace(**{f"material.{k}": v for k, v in HAND.items()})
    head, _, tail = mat.to_toml().partition("\n[material]\n")
    assert head == text
    assert tomllib.loads("[material]\n" + tail)["material"] == HAND
    assert config_from_dict(tomllib.loads(mat.to_toml())) == mat
    # removing it again gives the plain config back, text and all
    back = mat.replace(**{f"material.{k}": None for k in HAND})
    assert back == plain and back.to_toml() == text


def test_material_keys_are_neutral():
    """They change no number a run computes: resume may change them, and a sweep point's
    file that differs only in them is still its result."""
    for key in material.KEYS:
        assert key in RESULT_NEUTRAL_KEYS
    plain = load_config(None)
    assert with_material().changes(plain) == {}
    sets = [f"material.{k}={v}" for k, v in HAND.items()]
    assert plain.with_neutral_overrides(sets) == with_material()
    # one key of a run that has [material]: checked on the whole config, as units.md
    # promises (it was refused as missing the other three)
    thinner = with_material().with_neutral_overrides(["material.fiber_diameter=10"])
    assert thinner.material.fiber_diameter == 10
    assert thinner.material.fiber_modulus == with_material().material.fiber_modulus
    # on a run without [material], one key alone still is no [material]
    with pytest.raises(ConfigError, match="needs all of its 4 keys"):
        plain.with_neutral_overrides(["material.fiber_diameter=10"])


# --------------------------------------------------------------------------
# files: CSV export and inspect
# --------------------------------------------------------------------------


def compression_values(i, n=6):
    d = 1.0 - 0.1 * i
    return {
        "stage": 1,
        "d_over_d0": d,
        "sigma_c": 0.1 * i * i,
        "nodes": 40 + i,
        "Z_mean": 2.0 + 0.1 * i,
        "stress": np.eye(3) * i,
        "orientation": np.diag([0.4 + 0.01 * i, 0.4 + 0.01 * i, 0.2 - 0.02 * i]),
    }


def fake_run(path, config_toml, samples=6):
    with make_writer(path, config_toml=config_toml) as w:
        for i in range(samples):
            w.append_sample(10 * i, 0.5 * i, compression_values(i))
    return path


def test_csv_without_material_is_unchanged_and_with_it_adds_two_columns(tmp_path):
    plain_cfg = load_config(None)
    plain = fake_run(tmp_path / "plain.h5", plain_cfg.to_toml())
    mat = fake_run(
        tmp_path / "mat.h5",
        plain_cfg.replace(**{f"material.{k}": v for k, v in HAND.items()}).to_toml(),
    )
    bare = fake_run(tmp_path / "bare.h5", "seed = 1\n")  # a minimal stored config
    p_out, _ = export_csv(plain)
    m_out, rows = export_csv(mat)
    b_out, _ = export_csv(bare)
    p_lines = open(p_out).read().splitlines()
    m_lines = open(m_out).read().splitlines()
    obs = read(plain)["observables"]
    assert p_lines[0] == ",".join(["step", "time", *(c for c, _, _ in csv_columns(obs))])
    assert open(b_out).read() == open(p_out).read()
    # the same rows, two more cells at the end of each
    assert m_lines[0] == p_lines[0] + ",sigma_c_MPa,time_s"
    assert rows == len(p_lines) - 1 == 6
    s = material.scales(config_from_dict({"material": HAND}))
    for i, (p, m) in enumerate(zip(p_lines[1:], m_lines[1:])):
        assert m.startswith(p + ",")
        mpa, sec = (float(x) for x in m[len(p) + 1 :].split(","))
        assert mpa == pytest.approx(0.1 * i * i * 7.5 * math.pi, rel=1e-13, abs=1e-300)
        assert sec == pytest.approx(0.5 * i * s["time_s"], rel=1e-13, abs=1e-300)
    # Run.to_pandas has the CSV's columns, the physical two included, and its numbers
    pytest.importorskip("pandas")
    import pandas as pd

    for path, out in ((plain, p_out), (mat, m_out)):
        df, csv = api.load(path).to_pandas(), pd.read_csv(out)
        assert list(df.columns) == list(csv.columns)
        np.testing.assert_array_equal(df.to_numpy(float), csv.to_numpy(float))
    # and Run's mapping too (keys, in, [], units), as api.md says (trial: it had not)
    res = api.load(mat)
    assert res.keys()[-2:] == ["sigma_c_MPa", "time_s"] and "time_s" in res
    np.testing.assert_array_equal(res["sigma_c_MPa"], pd.read_csv(m_out)["sigma_c_MPa"])
    assert res.units["sigma_c_MPa"] == "MPa" and res.units["time_s"] == "s"
    assert res.time_s is res["time_s"] and "sigma_c_MPa" in dir(res)
    assert "sigma_c_MPa" not in api.load(plain) and "time_s" not in api.load(plain).units


def describe(path):
    data = read(path)
    from fibernet.checkpoint import stored_config

    return api.describe(path, data, stored_config(data["config_toml"], str(path)))


def test_inspect_adds_one_physical_line_only_with_material(tmp_path):
    plain_cfg = load_config(None)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    plain = fake_run(tmp_path / "a" / "run.h5", plain_cfg.to_toml())
    mat_cfg = plain_cfg.replace(**{f"material.{k}": v for k, v in HAND.items()})
    mat = fake_run(tmp_path / "b" / "run.h5", mat_cfg.to_toml())
    p_lines = [line.replace(str(tmp_path / "a"), "X") for line in describe(plain)]
    m_lines = [line.replace(str(tmp_path / "b"), "X") for line in describe(mat)]
    assert not any(line.startswith("physical") for line in p_lines)
    extra = [line for line in m_lines if line not in p_lines]
    assert [line for line in m_lines if line not in extra] == p_lines
    assert len(extra) == 1 and extra[0].startswith("physical   : sigma_c = ")
    last = 0.1 * 5 * 5 * 7.5 * math.pi
    assert f"sigma_c = {last:.4g} MPa at d/d0 = 0.5000" in extra[0]
    assert "stress unit 23.56 MPa" in extra[0] and "1/s" in extra[0]


def test_run_summary_adds_the_physical_line(tmp_path):
    s = run_summary(wall_time=1.0)
    plain = format_summary(s)
    assert format_summary(s, load_config(None)) == plain
    lines = format_summary(s, with_material()).splitlines()
    extra = [line for line in lines if line not in plain.splitlines()]
    assert len(extra) == 1 and extra[0].startswith("  physical  : sigma_c = ")
    assert f"{0.7 * 7.5 * math.pi:.4g} MPa at d/d0 = 0.3000" in extra[0]
    assert lines.index(extra[0]) == 4  # right after the final line


def test_resume_of_a_finished_run_with_material_takes_one_material_key(tmp_path):
    """Checked on the run's own config, as a resume from a checkpoint is: one key of
    its [material] was refused as missing the other three."""
    from helpers import all_text, invoke, small_config, write

    cfg = small_config().replace(**{f"material.{k}": v for k, v in HAND.items()})
    toml = write(tmp_path / "m.toml", cfg.to_toml())
    out = tmp_path / "m.h5"
    assert invoke("run", toml, "-o", out, "-q").exit_code == 0
    res = invoke("resume", out, "--set", "material.fiber_diameter=10")
    assert res.exit_code == 0, all_text(res)
    assert "already complete" in all_text(res)
