"""Tests of the plot options beside the paper's figures (fibernet.plot, `fibernet plot`):
the orientation tensor's diagonal (`--quantity a_zz`), Toll's overlay (`--toll`, its
exponent from the stored `network.orientation`) and sigma_c in MPa (`--units physical`),
on small files written directly through fibernet.output.Writer.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fibernet import material, theory
from fibernet import plot as fplot
from fibernet.config import config_from_dict
from helpers import all_text, assert_user_error, invoke, make_writer

MATERIAL = {
    "fiber_diameter": 10.0,
    "fiber_modulus": 100.0,
    "fiber_fraction": 0.1,
    "matrix_viscosity": 100.0,
}
D = np.array([1.0, 0.95, 0.9, 0.8, 0.7, 0.6, 0.5])


def values(i, orientation=True):
    d = float(D[i])
    out = {
        "stage": 1,
        "d_over_d0": d,
        "sigma_c": 0.05 * (1 / d**3 - 1) + 1e-3,
        "nodes": 40 + i,
        "Z_mean": 2.0 + 0.1 * i,
    }
    if orientation:
        out["orientation"] = np.diag([0.45 + 0.01 * i, 0.35 + 0.01 * i, 0.2 - 0.02 * i])
    return out


def fake_run(path, config=None, orientation=True):
    toml = config_from_dict(config or {}).to_toml()
    with make_writer(path, config_toml=toml) as w:
        for i in range(len(D)):
            w.append_sample(10 * i, 0.5 * i, values(i, orientation))
    return path


# --------------------------------------------------------------------------
# the orientation tensor
# --------------------------------------------------------------------------


@pytest.mark.parametrize("axis", range(3))
def test_orientation_components_are_the_diagonal(tmp_path, axis):
    f = fake_run(tmp_path / "run.h5")
    quantity = "a_" + "xyz"[axis] * 2
    [(label, d, y)] = fplot.curves([f], quantity)
    want = np.array([values(i)["orientation"][axis, axis] for i in range(len(D))])
    assert label == "run"
    np.testing.assert_array_equal(d, D)
    np.testing.assert_array_equal(y, want)


def test_file_without_orientation_is_a_one_line_error(tmp_path):
    old = fake_run(tmp_path / "old.h5", orientation=False)
    with pytest.raises(fplot.PlotError) as e:
        fplot.curves([old], "a_zz")
    msg = str(e.value)
    assert len(msg.splitlines()) == 1
    assert str(old) in msg and "no orientation observable (written by fibernet before" in msg
    assert_user_error(
        invoke("plot", old, "--quantity", "a_zz", "-o", tmp_path / "x.png"),
        "no orientation observable",
    )
    # sigma_c of the same file still plots
    assert len(fplot.curves([old])) == 1


# --------------------------------------------------------------------------
# Toll's overlay
# --------------------------------------------------------------------------


def test_toll_by_hand():
    """phi = phi0/(d/d0): at d/d0 = 0.5 and phi0 = 1, 2^n - 1."""
    assert theory.toll(0.5, 5) == 31.0
    assert theory.toll(0.5, 3) == 7.0
    np.testing.assert_allclose(theory.toll([1.0, 0.8], 5, phi0=0.2), [0.0, 0.25**5 - 0.2**5])
    # van Wyk is Toll's n = 3, to the bit
    np.testing.assert_array_equal(theory.van_wyk(D), theory.toll(D, 3))


def test_toll_exponent_from_the_stored_orientation(tmp_path):
    assert theory.toll_exponent("planar") == 5
    for other in ("isotropic", (0.5, 0.5, 0.0), None):
        assert theory.toll_exponent(other) == 3
    planar = fake_run(tmp_path / "planar.h5", {"network": {"orientation": "planar"}})
    iso = fake_run(tmp_path / "iso.h5")
    assert fplot.toll_exponent_of(planar) == 5
    assert fplot.toll_exponent_of(iso) == 3
    # a stored config from before network.orientation existed: the paper's isotropic
    bare = tmp_path / "bare.h5"
    with make_writer(bare, config_toml="seed = 1\n") as w:
        w.append_sample(0, 0.0, values(0))
    assert fplot.toll_exponent_of(bare) == 3


@pytest.mark.parametrize("orientation,n", [("planar", 5), ("isotropic", 3)])
def test_toll_curve_is_scaled_to_the_first_curve_at_0_9(tmp_path, orientation, n):
    f = fake_run(tmp_path / "run.h5", {"network": {"orientation": orientation}})
    first = fplot.curves([f])[0]
    label, d, y = fplot.toll_curve(first, fplot.toll_exponent_of(f))
    assert "Toll" in label and f"phi^{n}" in label and "0.9" in label
    np.testing.assert_array_equal(d, D)
    # by hand: at d/d0 = 0.9 (a sample) the first curve is values(2)["sigma_c"]
    k = values(2)["sigma_c"] / ((1 / 0.9) ** n - 1)
    np.testing.assert_allclose(y, k * ((1 / D) ** n - 1), rtol=1e-12)
    assert y[2] == pytest.approx(values(2)["sigma_c"], rel=1e-12)


def test_plot_toll_and_van_wyk_together(tmp_path):
    pytest.importorskip("matplotlib")
    f = fake_run(tmp_path / "run.h5", {"network": {"orientation": "planar"}})
    fig = fplot.plot([f], tmp_path / "fig.png", van_wyk=True, toll=True)
    lines = fig.axes[0].get_lines()
    assert len(lines) == 3
    first = fplot.curves([f])[0]
    assert lines[1].get_label() == fplot.van_wyk_curve(first)[0]
    assert lines[2].get_label() == fplot.toll_curve(first, 5)[0]
    np.testing.assert_array_equal(lines[2].get_ydata(), fplot.toll_curve(first, 5)[2])
    assert_user_error(
        invoke("plot", f, "--quantity", "Z", "--toll", "-o", tmp_path / "x.png"),
        "--toll applies to --quantity sigma_c only",
    )
    result = invoke("plot", f, "--toll", "-o", tmp_path / "toll.png")
    assert result.exit_code == 0, all_text(result)


# --------------------------------------------------------------------------
# sigma_c in MPa
# --------------------------------------------------------------------------


def test_units_physical_is_sigma_c_in_mpa(tmp_path):
    f = fake_run(tmp_path / "run.h5", {"material": MATERIAL})
    [(_, d, y)] = fplot.curves([f], units="physical")
    [(_, _, reduced)] = fplot.curves([f])
    # isotropic, b = D/phi = 100 um: S = 48 E pi D^4/64/b^4 = 7.5 pi MPa
    np.testing.assert_allclose(y, reduced * 7.5 * math.pi, rtol=1e-13)
    s = material.scales(config_from_dict({"material": MATERIAL}))
    np.testing.assert_array_equal(y, material.sigma_c_MPa(reduced, s))


def test_units_physical_needs_material(tmp_path):
    plain = fake_run(tmp_path / "plain.h5")
    out = tmp_path / "x.png"
    msg = assert_user_error(
        invoke("plot", plain, "--units", "physical", "-o", out), str(plain), "no [material]"
    )
    assert "--units physical" in msg
    assert not out.exists()
    assert_user_error(
        invoke("plot", plain, "--units", "physical", "--quantity", "Z", "-o", out),
        "--units physical applies to --quantity sigma_c only",
    )


def test_cli_plot_physical_units_axis(tmp_path):
    pytest.importorskip("matplotlib")
    f = fake_run(tmp_path / "run.h5", {"material": MATERIAL})
    fig = fplot.plot([f], tmp_path / "mpa.svg", units="physical", van_wyk=True)
    ax = fig.axes[0]
    assert "MPa" in ax.get_ylabel()
    # the overlay meets the MPa curve at 0.9
    assert ax.get_lines()[1].get_ydata()[2] == pytest.approx(ax.get_lines()[0].get_ydata()[2])
    result = invoke("plot", f, "--units", "physical", "-o", tmp_path / "mpa.png")
    assert result.exit_code == 0, all_text(result)
    assert (tmp_path / "mpa.png").read_bytes()[:4] == b"\x89PNG"
    result = invoke("plot", f, "--quantity", "a_zz", "-o", tmp_path / "azz.png")
    assert result.exit_code == 0, all_text(result)


def test_a_file_without_a_sample_says_so(tmp_path):
    """A run stopped before its first sample: the file exists, nothing to draw."""
    from fibernet import plot
    from helpers import make_writer

    path = tmp_path / "empty.h5"
    make_writer(path).close()
    with pytest.raises(plot.PlotError, match="no sample yet"):
        plot.figure_data([str(path)], quantity="sigma_c")
