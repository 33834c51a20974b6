"""Tests of the figures drawn from a sweep's summary (`fibernet plot DIR --power-law`,
`--versus KEY --at ...`): the series handed to matplotlib are those of the summary
files, which are written here by fibernet.sweep from synthetic rows with a known
power law sigma_c = A v^m(d) (no simulation), and bad input is a one-line error.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from fibernet import plot as fplot
from fibernet import sweep as sw
from helpers import all_text, assert_user_error, invoke, small_config

RATES = [1e-3, 3e-3, 1e-2, 3e-2]
A = 2.0


def index(d):
    """The known power-law index m(d) of the synthetic sweeps."""
    return 0.2 + (1.0 - d)


def sigma(v, d, replica=0):
    # replicas scatter by a factor that is the same at every value: the index stays exact
    return A * v ** index(d) * (1.0 + 0.1 * replica)


def summarized(directory, parameter="compress.rate", values=RATES, replicas=1, d_final=0.3):
    """A sweep directory whose summary files hold sigma_c = A v^m(d)."""
    os.makedirs(directory)
    base = small_config(compress__d_final=d_final)
    plan = sw.make_plan(base, parameter, values, str(directory), replicas)
    sw.write_manifest(plan, str(directory), base, replicas)
    rows = []
    for p in plan:
        common = {"parameter": parameter, "value": p.value, "seed": p.seed, "replica": p.replica}
        for d in sw.grid(d_final):
            s = sigma(p.value, d, p.replica)
            rows.append(
                dict(common, d_over_d0=d, at_end=0, sigma_c=s, Z_mean=4.0, nodes=90.0, a_zz=0.3)
            )
        rows.append(
            dict(common, d_over_d0=d_final, at_end=1, sigma_c=1.0, Z_mean=4.0, nodes=90.0, a_zz=0.3)
        )
    sw.write_summary(str(directory), plan, rows)
    return str(directory)


@pytest.fixture
def rates(tmp_path):
    return summarized(tmp_path / "rates")


# --------------------------------------------------------------------------
# the series
# --------------------------------------------------------------------------


def test_power_law_curves_hold_the_fitted_index(rates):
    assert os.path.exists(os.path.join(rates, sw.POWER_LAW_CSV))
    parameter, curves = fplot.power_law_curves(rates)
    assert parameter == "compress.rate"
    (label, d, m, err), local = curves[0], curves[1:]
    assert "least squares" in label and "1e-03" in label and "3e-02" in label
    assert list(d) == sw.grid(0.3)
    assert np.allclose(m, index(d), rtol=1e-12, atol=0)
    assert np.all(np.abs(err) < 1e-12)  # an exact power law: no residual
    assert [c[0] for c in local] == [
        "local, rate = 1e-03 .. 3e-03",
        "local, rate = 3e-03 .. 1e-02",
        "local, rate = 1e-02 .. 3e-02",
    ]
    for _, d_local, m_local, e_local in local:
        assert list(d_local) == sw.grid(0.3) and e_local is None
        assert np.allclose(m_local, index(d_local), rtol=1e-12, atol=0)


def test_power_law_curves_from_the_summary_without_power_law_csv(rates):
    want = fplot.power_law_curves(rates)
    os.remove(os.path.join(rates, sw.POWER_LAW_CSV))
    got = fplot.power_law_curves(rates)
    assert got[0] == want[0] and len(got[1]) == len(want[1])
    for (la, da, ma, ea), (lb, db, mb, eb) in zip(got[1], want[1]):
        assert la == lb and np.array_equal(da, db) and np.array_equal(ma, mb)
        assert (ea is None and eb is None) or np.array_equal(ea, eb)


def test_power_law_of_any_positive_sweep_from_its_summary(tmp_path):
    # a length sweep writes no power_law.csv; its summary still gives sigma_c ~ n_t^m
    lengths = summarized(tmp_path / "n_t", "network.n_t", [3.0, 5.0, 10.0], d_final=0.5)
    assert not os.path.exists(os.path.join(lengths, sw.POWER_LAW_CSV))
    parameter, curves = fplot.power_law_curves(lengths)
    assert parameter == "network.n_t"
    assert np.allclose(curves[0][2], index(curves[0][1]), rtol=1e-12, atol=0)


def test_versus_curves_are_sigma_c_against_the_swept_value(tmp_path):
    # values deliberately out of order: curves are in ascending value
    rates = summarized(tmp_path / "r", values=[3e-2, 1e-3, 1e-2], replicas=2)
    for name in ("rate", "compress.rate"):
        parameter, curves = fplot.versus_curves(rates, name, [0.8, 0.35])
        assert parameter == "compress.rate"
        assert [c[0] for c in curves] == ["$d/d_0$ = 0.8", "$d/d_0$ = 0.35"]
        for (_, v, mean, std), d in zip(curves, (0.8, 0.35)):
            assert list(v) == [1e-3, 1e-2, 3e-2]
            pair = [[sigma(x, d, r) for r in range(2)] for x in v]
            assert np.allclose(mean, np.mean(pair, axis=1), rtol=1e-12, atol=0)
            assert np.allclose(std, np.std(pair, axis=1, ddof=1), rtol=1e-9, atol=0)
    # the default: 0.8, 0.5, 0.3 where they are on the grid
    assert [c[0] for c in fplot.versus_curves(rates, "rate")[1]] == [
        "$d/d_0$ = 0.8",
        "$d/d_0$ = 0.5",
        "$d/d_0$ = 0.3",
    ]
    short = summarized(tmp_path / "short", d_final=0.5)
    assert [c[0] for c in fplot.versus_curves(short, "rate")[1]] == [
        "$d/d_0$ = 0.8",
        "$d/d_0$ = 0.5",
    ]
    speeds = summarized(tmp_path / "s", "compress.speed", [0.1, 0.32, 1.0])
    _, curves = fplot.versus_curves(speeds, "speed", [0.5])
    assert np.allclose(curves[0][2], [sigma(v, 0.5) for v in (0.1, 0.32, 1.0)], rtol=1e-12)
    fy = summarized(tmp_path / "fy", "model.F_y_slide", [1e-3, 1e-2])
    assert fplot.versus_curves(fy, "F_y_slide", [0.5])[0] == "model.F_y_slide"


# --------------------------------------------------------------------------
# the figures draw those series
# --------------------------------------------------------------------------


def test_plot_power_law_draws_the_fit_with_error_bars(rates, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "m.png"
    fig = fplot.plot_power_law(rates, out)
    assert out.stat().st_size > 0
    ax = fig.axes[0]
    _, curves = fplot.power_law_curves(rates)
    (label, d, m, err) = curves[0]
    bars = [c for c in ax.containers if c.get_label() == label]
    assert len(bars) == 1 and bars[0].has_yerr
    line = bars[0].lines[0]
    assert np.array_equal(line.get_xdata(), d) and np.array_equal(line.get_ydata(), m)
    drawn = {ln.get_label(): ln for ln in ax.get_lines()}
    for lab, d_local, m_local, _ in curves[1:]:
        assert np.array_equal(drawn[lab].get_xdata(), d_local)
        assert np.array_equal(drawn[lab].get_ydata(), m_local)
    assert ax.get_xlim()[0] == 1.0


def test_plot_versus_draws_log_log(tmp_path):
    pytest.importorskip("matplotlib")
    rates = summarized(tmp_path / "r", replicas=2)
    fig = fplot.plot_versus(rates, tmp_path / "v.svg", "rate", [0.8, 0.5])
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    _, curves = fplot.versus_curves(rates, "rate", [0.8, 0.5])
    assert [c.get_label() for c in ax.containers] == [c[0] for c in curves]
    for container, (_, v, mean, _) in zip(ax.containers, curves):
        assert container.has_yerr
        assert np.array_equal(container.lines[0].get_xdata(), v)
        assert np.array_equal(container.lines[0].get_ydata(), mean)
    assert "compress.rate" in ax.get_xlabel()


def test_cli_power_law_and_versus_write_their_figures(rates):
    pytest.importorskip("matplotlib")
    result = invoke("plot", rates, "--power-law")
    assert result.exit_code == 0, all_text(result)
    assert os.path.getsize(os.path.join(rates, "power_law.png")) > 0
    result = invoke("plot", rates, "--versus", "rate", "--at", "0.8,0.3")
    assert result.exit_code == 0, all_text(result)
    assert os.path.getsize(os.path.join(rates, "sigma_c-vs-rate.png")) > 0


# --------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args,parts",
    [
        (["{rates}", "--versus", "speed"], ["--versus speed", "sweeps compress.rate, not speed"]),
        (["{rates}", "--versus", "rate", "--at", "0.33"], ["--at 0.33", "not on", "grid"]),
        (["{rates}", "--versus", "rate", "--at", "0.8,x"], ["--at 0.8,x", "'x' is not a number"]),
        (["{rates}", "--versus", "rate", "--at", "1.5"], ["not in (0, 1]"]),
        (["{rates}", "--at", "0.5"], ["--at applies to --versus only"]),
        (["{rates}", "--power-law", "--versus", "rate"], ["exclude each other"]),
        (["{rates}", "--power-law", "--quantity", "Z"], ["--power-law", "--quantity"]),
        (["{rates}", "--versus", "rate", "--van-wyk"], ["--versus", "--van-wyk"]),
        (["{rates}", "{rates}", "--power-law"], ["--power-law takes one sweep directory"]),
        (["{rates}", "--power-law", "-o", "{rates}/m.gif"], ["unsupported figure format"]),
        (["{empty}", "--power-law"], ["no power_law.csv and no summary.h5", "sweep summarize"]),
        (["{empty}", "--versus", "rate"], ["no summary.h5", "sweep summarize"]),
        (["{damaged}", "--power-law"], ["power_law.csv", "cannot read"]),
    ],
    ids=[
        "versus-other-key",
        "at-off-grid",
        "at-not-a-number",
        "at-out-of-range",
        "at-without-versus",
        "both",
        "power-law-with-quantity",
        "versus-with-van-wyk",
        "two-inputs",
        "bad-format",
        "no-summary-power-law",
        "no-summary-versus",
        "damaged-power-law-csv",
    ],
)
def test_bad_input_is_a_one_line_error(args, parts, rates, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / sw.POWER_LAW_CSV).write_text("parameter,oops\nx,1\n")
    fill = {"rates": rates, "empty": str(empty), "damaged": str(damaged)}
    assert_user_error(invoke("plot", *[a.format(**fill) for a in args]), *parts)


def test_a_folder_of_replicas_has_no_swept_value(tmp_path):
    directory = tmp_path / "same"
    directory.mkdir()
    base = small_config()
    plan = [
        sw.Point(
            r, sw.SEED, math.nan, r, 10 + r, base.replace(seed=10 + r), str(directory / f"{r}.h5")
        )
        for r in range(2)
    ]
    rows = [
        {
            "parameter": sw.SEED,
            "value": math.nan,
            "seed": 10 + r,
            "replica": r,
            "d_over_d0": d,
            "at_end": 0,
            "sigma_c": 1.0 + r,
            "Z_mean": 4.0,
            "nodes": 90.0,
            "a_zz": 0.3,
        }
        for r in range(2)
        for d in sw.grid(0.5)
    ]
    sw.write_summary(str(directory), plan, rows)
    assert_user_error(invoke("plot", directory, "--power-law"), "differ only in their seeds")
    assert_user_error(invoke("plot", directory, "--versus", "seed"), "differ only in their seeds")
