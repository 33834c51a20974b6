"""Details of the Python API (fibernet.api): Snapshot.to_pandas() (the strands as a
table), Run.keys() with step and time, the `fibernet[all]` extra, and what a notebook
uses: Run.plot(), Snapshot.plot() and Run._repr_html_."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import fibernet
from helpers import make_writer, sample_values, tomllib

ROOT = Path(__file__).resolve().parent.parent

# A snapshot by hand: two fibers in a box of edges (10, 10, 10). Fiber 0 runs
# 10 -> 20 -> 30 and crosses the +x face between 20 and 30 (image +1); fiber 1 is
# one strand 40 -> 20 (the slip-link 20 joins both fibers). Rows of the node arrays
# are deliberately not in id order.
EDGES = np.array([10.0, 10.0, 10.0])
NODE_ID = np.array([30, 10, 40, 20], dtype=np.int64)
POSITION = np.array([[0.5, 2.0, 3.0], [7.0, 2.0, 3.0], [8.0, 8.0, 1.0], [9.0, 2.0, 3.0]])
STRAND_NODES = np.array([[10, 20], [20, 30], [40, 20]], dtype=np.int64)
STRAND_IMAGE = np.array([[0, 0, 0], [1, 0, 0], [0, -1, 0]], dtype=np.int32)
STRAND_N = np.array([0.4, 0.3, 1.1])
STRAND_FIBER = np.array([0, 0, 1], dtype=np.int64)
# by hand: positions[b] - positions[a] + image * edges
VECTORS = np.array([[2.0, 0.0, 0.0], [1.5, 0.0, 0.0], [1.0, -16.0, 2.0]])


def hand_file(path):
    with make_writer(path) as w:
        for i in range(3):
            w.append_sample(10 * i, 0.5 * i, sample_values(i))
        w.write_snapshot(
            20,
            1.0,
            d_over_d0=0.8,
            stage=1,
            label="d=0.80",
            edges=EDGES,
            node_id=NODE_ID,
            position=POSITION,
            node_fibers=np.array([[0, 0], [0, 0], [1, 1], [0, 1]]),
            strand_nodes=STRAND_NODES,
            strand_n=STRAND_N,
            strand_fiber=STRAND_FIBER,
            strand_image=STRAND_IMAGE,
            end_n=np.array([[0.1, 0.2], [0.3, 0.4]]),
            fiber_Z=np.array([3, 2]),
        )
    return path


@pytest.fixture
def hand(tmp_path):
    return fibernet.load(hand_file(tmp_path / "hand.h5"))


def test_snapshot_to_pandas_is_the_strand_table(hand):
    pd = pytest.importorskip("pandas")
    snap = hand.snapshots[0]
    df = snap.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns) == ["fiber", "a", "b", "n", "r_x", "r_y", "r_z", "length"]
    assert df.index.name == "strand" and list(df.index) == [0, 1, 2]
    np.testing.assert_array_equal(df["fiber"], STRAND_FIBER)
    np.testing.assert_array_equal(df[["a", "b"]].to_numpy(), STRAND_NODES)  # node ids
    np.testing.assert_array_equal(df["n"], STRAND_N)
    np.testing.assert_allclose(df[["r_x", "r_y", "r_z"]].to_numpy(), VECTORS, atol=1e-12)
    np.testing.assert_allclose(df["length"], [2.0, 1.5, np.sqrt(1 + 256 + 4)], rtol=1e-13)
    assert df["a"].dtype == np.int64 and df["n"].dtype == np.float64
    assert df.attrs == {
        "index": 0,
        "label": "d=0.80",
        "step": 20,
        "time": 1.0,
        "stage": 1,
        "d_over_d0": 0.8,
        "edges": [10.0, 10.0, 10.0],
    }


def test_snapshot_to_pandas_with_time_columns_survive_concat(hand):
    pd = pytest.importorskip("pandas")
    snap = hand.snapshots[0]
    df = snap.to_pandas(with_time=True)
    assert list(df.columns[:4]) == ["snapshot", "step", "time", "d_over_d0"]
    assert set(df["step"]) == {20} and set(df["d_over_d0"]) == {0.8}
    both = pd.concat([df, df], ignore_index=True)
    assert len(both) == 6 and list(both["time"]) == [1.0] * 6


def test_snapshot_to_pandas_without_pandas_says_what_to_install(hand, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match=r"Snapshot.to_pandas\(\) needs pandas"):
        hand.snapshots[0].to_pandas()


def test_snapshot_to_pandas_of_a_real_run(quickstart_h5):
    """The table agrees with the snapshot's own arrays, and its vectors walk each
    fiber's polyline."""
    pytest.importorskip("pandas")
    snap = fibernet.load(quickstart_h5).snapshots[-1]
    df = snap.to_pandas()
    assert len(df) == snap.n_strands
    np.testing.assert_array_equal(df[["r_x", "r_y", "r_z"]].to_numpy(), snap.strand_vectors())
    np.testing.assert_array_equal(df[["a", "b"]].to_numpy(), snap.strand_nodes)
    assert df["n"].sum() == pytest.approx(snap.n.sum())
    lines = snap.polylines()
    for f in (0, 1, int(np.argmax(snap.fiber_Z))):
        rows = df[df["fiber"] == f]
        if len(rows):
            steps = np.diff(lines[f], axis=0)
            np.testing.assert_allclose(
                steps, rows[["r_x", "r_y", "r_z"]].to_numpy(), rtol=0, atol=1e-9
            )


def test_keys_list_step_and_time(hand):
    assert hand.keys()[:2] == ["step", "time"]
    assert hand.keys()[2:] == list(hand.observables)
    assert list(hand) == hand.keys()
    assert hand["step"] is hand.step and hand["time"] is hand.time
    np.testing.assert_array_equal(hand["time"], [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(hand["step"], [0, 10, 20])
    assert "time" in hand and "step" in hand and "sigma_c" in hand and "nope" not in hand
    # every key indexes, and gives one row per sample
    assert all(len(hand[k]) == hand.n_samples for k in hand.keys())
    with pytest.raises(KeyError, match="it has step, time, "):
        _ = hand["nope"]


def test_all_extra_names_every_optional_dependency():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    features = [req for name in ("plot", "gsd", "dask", "pandas") for req in extras[name]]
    mdanalysis = [req for req in extras["test"] if req.startswith("MDAnalysis")]
    assert len(mdanalysis) == 1
    assert extras["all"] == [*features, *mdanalysis]


# -- notebooks: figures and the HTML summary ------------------------------------------


@pytest.fixture(scope="module")
def real(quickstart_h5):
    return fibernet.load(quickstart_h5)


def test_run_plot_draws_what_fibernet_plot_draws(real, tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure

    from fibernet import plot

    monkeypatch.chdir(tmp_path)
    fig = real.plot()
    assert isinstance(fig, Figure) and list(tmp_path.iterdir()) == []  # nothing saved
    (line,) = fig.axes[0].get_lines()
    (series,) = plot.figure_data([real.path]).series
    np.testing.assert_array_equal(line.get_xdata(), series.x)
    np.testing.assert_array_equal(line.get_ydata(), series.y)
    assert fig.axes[0].get_yscale() == "log"
    # the command's options, and a file where asked
    fig = real.plot("Z", tmp_path / "z.png", title="Z here", markers=True)
    assert (tmp_path / "z.png").stat().st_size > 0
    assert fig.axes[0].get_title() == "Z here" and fig.axes[0].get_yscale() == "linear"
    (line,) = fig.axes[0].get_lines()
    assert line.get_marker() == "o"
    np.testing.assert_array_equal(line.get_ydata(), plot.figure_data([real.path], "Z").series[0].y)
    with pytest.raises(plot.PlotError, match="unknown"):
        real.plot(units="furlongs")


def test_snapshot_plot_draws_what_fibernet_render_draws(real, tmp_path):
    pytest.importorskip("matplotlib")
    from fibernet.api import Snapshot
    from fibernet.render import RenderError, render

    snap = real.snapshots[1]
    fig = snap.plot(highlight=(3,), view="z", color="fiber")
    (picture,) = render(
        real.path, tmp_path / "s.png", snapshot=1, highlight=(3,), view="z", color="fiber"
    )
    ax = fig.axes[0]
    assert ax.get_title() == picture.caption and f"snapshot {snap.label} (2 of" in ax.get_title()
    assert ax.get_xlabel() == "$x$  [$r_0$]" and ax.get_ylabel() == "$y$  [$r_0$]"
    # the thin lines are the snapshot's strands; the bold one fiber 3 with its slip-links
    assert len(ax.collections[0].get_segments()) == picture.strands
    bold = [ln for ln in ax.get_lines() if ln.get_label() == "fiber 3"]
    assert len(bold) == 1 and len(bold[0].get_xdata()) == picture.highlight[3]
    ax3 = snap.plot(view="3d", highlight=3).axes[0]
    assert ax3.name == "3d"
    # drawn in order, the bold fiber over the strands (mplot3d's depth sort buried it)
    assert ax3.computed_zorder is False
    (bold3,) = [ln for ln in ax3.get_lines() if ln.get_label() == "fiber 3"]
    assert bold3.get_zorder() > max(c.get_zorder() for c in ax3.collections)
    with pytest.raises(RenderError, match="unknown view"):
        snap.plot(view="w")
    with pytest.raises(RenderError, match="needs the run"):
        Snapshot(snap.data).plot()
    # one fiber as a plain int draws what a list of it draws
    one = snap.plot(highlight=3, view="z", color="fiber").axes[0]
    assert [ln.get_label() for ln in one.get_lines()] == [ln.get_label() for ln in ax.get_lines()]


def test_snapshots_by_label_and_by_index(real):
    snaps = real.snapshots
    assert snaps.labels() == [s.label for s in snaps] and len(snaps.labels()) > 2
    for k, label in enumerate(snaps.labels()):
        assert snaps[label] is snaps[k]
    assert snaps["final"] is snaps[-1]
    assert "final" in snaps and "d=0.65" not in snaps and snaps[0] in snaps
    with pytest.raises(IndexError, match=f"snapshot 99 out of range: there are {len(snaps)}"):
        snaps[99]
    with pytest.raises(KeyError, match="no snapshot labelled 'd=0.65'; the labels are relaxed"):
        snaps["d=0.65"]


def test_run_html_summary_is_a_table_of_what_inspect_says(real):
    import html

    text = real._repr_html_()
    assert text.startswith("<table") and text.endswith("</table>")
    rows = dict(real.summary_rows())
    cells = re.findall(r"<tr><th[^>]*>(.*?)</th><td[^>]*>(.*?)</td></tr>", text)
    assert [(html.unescape(k), html.unescape(v)) for k, v in cells] == list(rows.items())
    assert rows["file"] == f"{Path(real.path).name}: complete"
    assert rows["seed"] == str(real.seed)
    assert rows["slip-links"] == str(int(real["nodes"][-1])) == str(real.snapshots[-1].n_nodes)
    assert float(rows["<Z>"]) == pytest.approx(real["Z_mean"][-1], rel=1e-3)
    assert rows["final sigma_c"] == f"{real['sigma_c'][-1]:.5g} k_e/(n0 r0)"
    assert "&lt;Z&gt;" in text  # escaped
    # config and stages as fibernet inspect prints them
    from fibernet.api import describe

    lines = describe(real.path, real._data, real.config)
    assert f"config     : {rows['config']}" in lines
    assert f"stages     : {rows['stages']}" in lines
    assert rows["stages"].startswith("relax done") and "compress done" in rows["stages"]


def test_run_html_summary_of_an_incomplete_file(tmp_path):
    path = tmp_path / "killed.h5"
    w = make_writer(path)
    w.append_sample(0, 0.0, sample_values(0))
    w.close(complete=False)
    rows = dict(fibernet.load(path).summary_rows())
    assert rows["file"] == "killed.h5: INCOMPLETE (running, killed or failed)"
    assert rows["snapshots"] == "0" and rows["samples"].startswith("1, ")
    # its last sample is not a final state, and neither says so
    assert "last sigma_c" in rows and "final sigma_c" not in rows
    assert "last sigma_c" in repr(fibernet.load(path)) and "final" not in repr(fibernet.load(path))
