"""Tests of figures (fibernet.plot, `fibernet plot`): the curves handed to matplotlib
come from the files, labels name the swept value, the van Wyk overlay is scaled as
documented, and bad input or a missing matplotlib are one-line errors.
"""

from __future__ import annotations

import os
import shutil
import sys

import numpy as np
import pytest

from fibernet import plot as fplot
from fibernet import sweep as sw
from fibernet.config import config_from_dict
from fibernet.output import read
from fibernet.theory import van_wyk
from helpers import all_text, assert_user_error, invoke

BASE = {
    "seed": 5,
    "box": {"L": 6.0},
    "network": {"n_t": 5.0},
    "relax": {"t_max": 2.0, "t_min": 1.0, "sample_dt": 1.0},
    "compress": {"rate": 0.2, "d_final": 0.5, "sample_dlnd": 0.05},
    "numerics": {"dt": 0.02, "threads": 1},
}


def sweep_dir(root, parameter, values):
    base = config_from_dict(BASE)
    out = os.path.join(root, parameter.split(".")[1])
    plan = sw.make_plan(base, parameter, values, out)
    os.makedirs(out)
    sw.write_manifest(plan, out, base, 1)
    results = sw.execute(plan)
    assert all(r["status"] == "done" for r in results.values()), results
    return out, plan


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("plot"))
    # values deliberately not in ascending order: a directory plots in sweep order
    lengths, length_plan = sweep_dir(root, "network.n_t", [5, 3])
    rates, _ = sweep_dir(root, "compress.rate", [0.2, 0.4])
    return {
        "lengths": lengths,
        "length_files": [p.path for p in length_plan],
        "rates": rates,
        "root": root,
    }


def compression(path, name):
    obs = read(path)["observables"]
    comp = obs["stage"]["value"] == 1
    return obs["d_over_d0"]["value"][comp], obs[name]["value"][comp].astype(float)


# --------------------------------------------------------------------------
# curves (no matplotlib needed)
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "quantity,name", [("sigma_c", "sigma_c"), ("Z", "Z_mean"), ("nodes", "nodes")]
)
def test_curves_are_the_files_compression_stage(runs, quantity, name):
    got = fplot.curves([runs["lengths"]], quantity)
    assert [label for label, _, _ in got] == ["n_t = 5", "n_t = 3"]
    for (label, d, y), path in zip(got, runs["length_files"]):
        want_d, want_y = compression(path, name)
        assert np.array_equal(d, want_d) and np.array_equal(y, want_y), (label, quantity)
        assert d[0] < 1.0 and abs(d[-1] - 0.5) < 1e-9


def test_curve_labels(runs, tmp_path):
    rates = fplot.curves([runs["rates"]])
    assert [label for label, _, _ in rates] == ["rate = 2e-01", "rate = 4e-01"]
    # files given one by one, in the order given
    files = fplot.curves(list(reversed(runs["length_files"])))
    assert [label for label, _, _ in files] == ["n_t = 3", "n_t = 5"]
    # files that differ in both
    both = fplot.curves([runs["length_files"][1], os.path.join(runs["rates"], "rate-4e-01.h5")])
    assert [label for label, _, _ in both] == ["n_t = 3, rate = 2e-01", "n_t = 5, rate = 4e-01"]
    # same n_t and rate: the file names
    a, b = tmp_path / "first.h5", tmp_path / "second.h5"
    shutil.copyfile(os.path.join(runs["rates"], "rate-2e-01.h5"), a)
    shutil.copyfile(runs["length_files"][0], b)
    assert [label for label, _, _ in fplot.curves([a, b])] == ["first", "second"]
    assert [label for label, _, _ in fplot.curves([a])] == ["first"]
    # runs that share a value (replicas) are told apart by their seed
    seeds = [read(f)["seed"] for f in (a, b)]
    shared = fplot.curves([a, runs["length_files"][1], b])
    assert [label for label, _, _ in shared] == [
        f"n_t = 5 (seed {seeds[0]})",
        "n_t = 3",
        f"n_t = 5 (seed {seeds[1]})",
    ]


def test_directory_without_manifest_is_ordered_by_value(runs, tmp_path):
    d = tmp_path / "loose"
    d.mkdir()
    for f in runs["length_files"]:
        shutil.copy(f, d)
    (d / "notes.h5").write_bytes(b"not hdf5")  # other files in the directory are passed over
    assert [label for label, _, _ in fplot.curves([d])] == ["n_t = 3", "n_t = 5"]


def test_van_wyk_curve_is_scaled_to_the_first_curve_at_0_9(runs):
    first = fplot.curves([runs["lengths"]])[0]
    label, d, y = fplot.van_wyk_curve(first)
    assert "van Wyk" in label and "n_t = 5" in label and "0.9" in label
    assert np.array_equal(d, first[1])
    k = y / van_wyk(d)
    assert np.allclose(k, k[0], rtol=1e-12)  # the van Wyk shape, one prefactor
    fd, fy = first[1][::-1], first[2][::-1]
    assert np.isclose(k[0] * van_wyk(0.9), np.interp(0.9, fd, fy), rtol=1e-12)


# --------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------


def test_plot_hands_the_curves_to_matplotlib(runs, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "fig.png"
    fig = fplot.plot([runs["lengths"]], out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 1000
    ax = fig.axes[0]
    lines = ax.get_lines()
    want = fplot.figure_data([runs["lengths"]]).series
    assert len(lines) == len(want) == 2
    for line, series, path in zip(lines, want, runs["length_files"]):
        assert line.get_label() == series.label
        file_d, file_y = compression(path, "sigma_c")
        assert np.array_equal(line.get_xdata(), file_d)
        assert np.array_equal(line.get_ydata(), file_y)
    assert ax.get_yscale() == "log"
    assert ax.xaxis_inverted()
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["$n_t$ = 5", "$n_t$ = 3"]


def test_plot_van_wyk_and_other_quantities(runs, tmp_path):
    pytest.importorskip("matplotlib")
    fig = fplot.plot([runs["lengths"]], tmp_path / "vw.svg", van_wyk=True)
    lines = fig.axes[0].get_lines()
    assert len(lines) == 3
    label, d, y = fplot.van_wyk_curve(("$n_t$ = 5", *fplot.curves([runs["lengths"]])[0][1:]))
    assert lines[-1].get_label() == label
    assert np.array_equal(lines[-1].get_ydata(), y)
    assert (tmp_path / "vw.svg").read_text().lstrip().startswith("<?xml")

    fig = fplot.plot([runs["rates"]], tmp_path / "z.pdf", quantity="Z")
    assert (tmp_path / "z.pdf").read_bytes()[:4] == b"%PDF"
    ax = fig.axes[0]
    assert ax.get_yscale() == "linear"
    for line, (_, _, y) in zip(ax.get_lines(), fplot.curves([runs["rates"]], "Z")):
        assert np.array_equal(line.get_ydata(), y)
    assert [line.get_label() for line in ax.get_lines()] == [
        r"$\dot{\varepsilon}_b$ = 2e-01",
        r"$\dot{\varepsilon}_b$ = 4e-01",
    ]


def test_cli_plot_directory(runs, tmp_path):
    pytest.importorskip("matplotlib")
    d = tmp_path / "sweep"
    shutil.copytree(runs["lengths"], d)
    result = invoke("plot", d, "--van-wyk")
    assert result.exit_code == 0, all_text(result)
    assert (d / "sigma_c.png").stat().st_size > 1000  # default: inside the sweep directory
    result = invoke(
        "plot", *runs["length_files"], "-o", tmp_path / "nodes.png", "--quantity", "nodes"
    )
    assert result.exit_code == 0, all_text(result)
    assert (tmp_path / "nodes.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_plot_errors(runs, tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    summary = tmp_path / "summary-not-a-run.h5"
    import h5py

    with h5py.File(summary, "w") as f:
        f["x"] = 1
    out = tmp_path / "x.png"
    assert_user_error(invoke("plot", text, "-o", out), "not an HDF5 file")
    assert_user_error(invoke("plot", summary, "-o", out), "not a fibernet output file")
    assert_user_error(invoke("plot", tmp_path / "nope.h5", "-o", out), "no such file")
    assert_user_error(
        invoke("plot", runs["lengths"], "-o", tmp_path / "x.jpg"), "unsupported figure format"
    )
    assert_user_error(
        invoke("plot", runs["lengths"], "-o", out, "--quantity", "Z", "--van-wyk"),
        "--van-wyk applies to --quantity sigma_c only",
    )
    assert_user_error(invoke("plot", tmp_path / "empty_dir_missing"), "no such file")
    (tmp_path / "empty").mkdir()
    assert_user_error(invoke("plot", tmp_path / "empty", "-o", out), "no run files")
    assert not out.exists()


def test_cli_plot_without_matplotlib_says_how_to_install(runs, tmp_path, monkeypatch):
    for name in ("matplotlib", "matplotlib.figure", "matplotlib.backends.backend_agg"):
        monkeypatch.setitem(sys.modules, name, None)
    out = tmp_path / "x.png"
    assert_user_error(invoke("plot", runs["lengths"], "-o", out), "pip install 'fibernet[plot]'")
    assert not out.exists()


def test_plot_help():
    result = invoke("plot", "--help")
    assert result.exit_code == 0 and "Example" in result.stdout
    for opt in ("--output", "--quantity", "--van-wyk"):
        assert opt in result.stdout


def test_inputs_are_a_list_of_paths_or_one_path(runs):
    """figure_data([]) was a bare IndexError, and one path as a string was walked as its
    characters ("h: no such file or directory")."""
    path = runs["length_files"][0]
    assert fplot.expand(str(path)) == fplot.expand([path]) == [os.fspath(path)]
    # a sweep directory given alone is its points, as in a list
    assert fplot.expand(runs["lengths"]) == fplot.expand([runs["lengths"]])
    with pytest.raises(fplot.PlotError, match="nothing to plot"):
        fplot.figure_data([])
