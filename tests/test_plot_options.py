"""Tests of the figure options of `fibernet plot` (fibernet.plot.figure_data and draw):
replicas as a mean in a band of ±1 s.d., math-text legends, --label, --title, axis
scales and ranges, --markers, --style, --stage hold and the corner note; and that no
command's short help in `fibernet --help` is cut. On small files written directly
through fibernet.output.Writer, so every value drawn is known by hand.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from click.testing import CliRunner

from fibernet import cli
from fibernet import plot as fplot
from fibernet.cli_reference import walk
from fibernet.config import config_from_dict
from helpers import all_text, assert_user_error, invoke, make_writer

D = np.array([0.95, 0.9, 0.8, 0.7, 0.6, 0.5])  # the compression's samples
HOLD_DT = 0.5


def sigma(d, scale=1.0):
    return scale * (0.05 * (1 / d**3 - 1) + 1e-3)


def hold_sigma(k, scale=1.0):
    """sigma_c at the k-th hold sample (k = 0: the end of the compression)."""
    return sigma(D[-1], scale) * (1.0 - 0.05 * k)


def fake_run(path, seed=1, scale=1.0, config=None, hold=4, n_compress=None, complete=True):
    """Two relax samples, ``n_compress`` compression samples (sigma(d) * scale) and
    ``hold`` hold samples every HOLD_DT; config ``config`` with ``seed``."""
    conf = {"seed": seed, **(config or {})}
    if hold:
        conf["hold"] = {"t": hold * HOLD_DT, "sample_dt": HOLD_DT}
    toml = config_from_dict(conf).to_toml()
    w = make_writer(path, config_toml=toml, seed=seed)
    step, t = 0, 0.0
    for _ in range(2):
        w.append_sample(step, t, {"stage": 0, "d_over_d0": 1.0, "sigma_c": 0.0, "Z_mean": 1.0})
        step, t = step + 10, t + 1.0
    for i, d in enumerate(D[: len(D) if n_compress is None else n_compress]):
        values = {"stage": 1, "d_over_d0": d, "sigma_c": sigma(d, scale), "Z_mean": 2.0 + i}
        w.append_sample(step, t, values)
        step, t = step + 10, t + 1.0
    t -= 1.0  # the hold starts where the compression's last sample was taken
    for k in range(1, hold + 1):
        values = {"stage": 2, "d_over_d0": D[-1], "sigma_c": hold_sigma(k, scale), "Z_mean": 9.0}
        w.append_sample(step, t + k * HOLD_DT, values)
        step += 5
    w.close(complete=complete)
    return path


@pytest.fixture
def replicas(tmp_path):
    """Three seeds of one config (sigma scaled by 0.9, 1.0, 1.3) and one other n_t."""
    files = [
        fake_run(tmp_path / f"rep_r{i}.h5", seed=10 + i, scale=s)
        for i, s in enumerate((0.9, 1.0, 1.3))
    ]
    other = fake_run(tmp_path / "long.h5", seed=10, config={"network": {"n_t": 20.0}})
    return files, other


def no_marker(line) -> bool:
    return line.get_marker() in (None, "None", "", " ")


# --------------------------------------------------------------------------
# replicas: one curve, the mean, in a band of ±1 sample standard deviation
# --------------------------------------------------------------------------


def test_replicas_are_one_series_with_mean_and_sample_std(replicas):
    files, other = replicas
    data = fplot.figure_data([*files, other])
    assert len(data.series) == 2
    reps, single = data.series
    scales = np.array([0.9, 1.0, 1.3])
    want = np.array([sigma(D, s) for s in scales])
    np.testing.assert_array_equal(reps.x, D)
    np.testing.assert_allclose(reps.y, want.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(reps.std, want.std(axis=0, ddof=1), rtol=1e-13)
    lo, hi = reps.band
    np.testing.assert_allclose(hi - lo, 2 * want.std(axis=0, ddof=1), rtol=1e-12)
    assert reps.files == tuple(map(str, files))
    assert single.std is None and single.band is None and single.files == (str(other),)
    np.testing.assert_array_equal(single.y, sigma(D))
    assert reps.label == "$n_t$ = 10 (3 seeds)" and single.label == "$n_t$ = 20"
    assert "bands: ±1 s.d. over seeds" in data.note


def test_replicas_without_the_same_samples_meet_on_their_common_range(tmp_path):
    a = fake_run(tmp_path / "a.h5", seed=1, scale=1.0)
    b = fake_run(tmp_path / "b.h5", seed=2, scale=2.0, n_compress=4, complete=False)
    [s] = fplot.figure_data([a, b]).series
    np.testing.assert_array_equal(s.x, D[:4])  # where both have samples
    np.testing.assert_allclose(s.y, 1.5 * sigma(D[:4]), rtol=1e-13)
    assert s.label.endswith("(2 seeds) (incomplete)")


def test_files_of_one_seed_are_not_averaged(tmp_path):
    """The same config and seed twice is one run given twice, not two replicas."""
    a = fake_run(tmp_path / "a.h5", seed=1)
    b = fake_run(tmp_path / "b.h5", seed=1)
    data = fplot.figure_data([a, b])
    assert [s.label for s in data.series] == ["a", "b"]
    assert all(s.std is None for s in data.series)


def test_draw_shows_lines_without_markers_and_bands(replicas, tmp_path):
    pytest.importorskip("matplotlib")
    files, other = replicas
    fig = fplot.plot([*files, other], tmp_path / "fig.png")
    ax = fig.axes[0]
    data = fplot.figure_data([*files, other])
    lines = ax.get_lines()
    assert [ln.get_label() for ln in lines] == [s.label for s in data.series]
    assert all(no_marker(ln) for ln in lines)
    np.testing.assert_array_equal(lines[0].get_ydata(), data.series[0].y)
    [band] = ax.collections  # only the replicas have one
    ys = band.get_paths()[0].vertices[:, 1]
    lo, hi = data.series[0].band
    assert ys.min() == pytest.approx(lo.min()) and ys.max() == pytest.approx(hi.max())
    assert np.allclose(band.get_facecolor()[0][:3], _rgb(lines[0].get_color()))
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [s.label for s in data.series]
    assert data.note in [t.get_text() for t in ax.texts]
    fig = fplot.plot([*files, other], tmp_path / "m.png", markers=True)
    assert [ln.get_marker() for ln in fig.axes[0].get_lines()] == ["o", "o"]


def _rgb(color):
    from matplotlib.colors import to_rgb

    return to_rgb(color)


# --------------------------------------------------------------------------
# legends in math text, --label
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "key,values,want",
    [
        (
            "compress.rate",
            (0.01, 0.1),
            [r"$\dot{\varepsilon}_b$ = 1e-02", r"$\dot{\varepsilon}_b$ = 1e-01"],
        ),
        (
            "model.F_y_slide",
            (0.001, 0.1),
            [r"$F_{y,\mathrm{slide}}$ = 0.001", r"$F_{y,\mathrm{slide}}$ = 0.1"],
        ),
        ("network.strand_density", (5.0, 8.0), ["strand_density = 5", "strand_density = 8"]),
    ],
)
def test_labels_name_the_swept_key_in_math_text(tmp_path, key, values, want):
    section, name = key.split(".")
    files = [
        fake_run(tmp_path / f"{i}.h5", seed=i, config={section: {name: v}})
        for i, v in enumerate(values)
    ]
    assert [s.label for s in fplot.figure_data(files).series] == want
    # the plain-text labels of curves() are left as they were
    if key == "compress.rate":
        assert [label for label, _, _ in fplot.curves(files)] == ["rate = 1e-02", "rate = 1e-01"]


def test_speed_label_and_the_symbol_table():
    assert fplot.symbol("compress.speed") == "$v$"
    assert fplot.symbol("network.n_t") == "$n_t$"
    assert fplot.symbol("hold.t") == r"$t_\mathrm{hold}$"
    # a last part other keys share is written in full
    assert fplot.symbol("hold.sample_dt") == "hold.sample_dt"


def test_labels_replace_the_automatic_ones(replicas, tmp_path):
    pytest.importorskip("matplotlib")
    files, other = replicas
    fig = fplot.plot(
        [*files, other], tmp_path / "l.png", labels=["three seeds", r"long $n_t$"], van_wyk=True
    )
    ax = fig.axes[0]
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts[:2] == ["three seeds", r"long $n_t$"]
    assert "scaled to three seeds at" in texts[2]  # the overlay names the first curve so
    result = invoke("plot", *files, other, "--label", "a", "--label", "b", "-o", tmp_path / "c.png")
    assert result.exit_code == 0, all_text(result)


def test_label_count_mismatch_is_a_one_line_error(replicas, tmp_path):
    files, other = replicas
    out = tmp_path / "x.png"
    # four files, two curves: replicas are one curve
    msg = assert_user_error(
        invoke("plot", *files, other, "--label", "a", "--label", "b", "--label", "c", "-o", out),
        "--label given 3 times for 2 curves",
    )
    assert "$n_t$ = 10; $n_t$ = 20" in msg
    assert not out.exists()


# --------------------------------------------------------------------------
# title, scales, ranges, style
# --------------------------------------------------------------------------


def test_title_scales_and_ranges(replicas, tmp_path):
    pytest.importorskip("matplotlib")
    files, _ = replicas
    fig = fplot.plot(
        files,
        tmp_path / "t.svg",
        title="Fig. 2",
        xscale="log",
        yscale="linear",
        xlim="0.4,0.9",
        ylim=(0, 0.5),
    )
    ax = fig.axes[0]
    assert ax.get_title() == "Fig. 2"
    assert ax.get_xscale() == "log" and ax.get_yscale() == "linear"
    assert ax.get_xlim() == pytest.approx((0.9, 0.4))  # d/d0 still runs from high to low
    assert ax.get_ylim() == pytest.approx((0.0, 0.5))
    # defaults: sigma_c on a log axis, d/d0 from 1 to the last sample
    ax = fplot.plot(files, tmp_path / "d.png").axes[0]
    assert (ax.get_xscale(), ax.get_yscale()) == ("linear", "log")
    assert ax.get_xlim() == pytest.approx((1.0, 0.5)) and ax.get_title() == ""
    assert fplot.figure_data(files, "Z").yscale == "linear"


@pytest.mark.parametrize(
    "args,parts",
    [
        (["--xlim", "1"], ["--xlim 1: expected two numbers LO,HI"]),
        (["--ylim", "a,b"], ["--ylim a,b: expected two numbers"]),
        (["--xlim", "0.5,0.5"], ["--xlim 0.5,0.5: the two ends are the same"]),
        (["--ylim", "0,1"], ["--ylim 0,1: a log axis needs LO > 0"]),
        (["--xscale", "log", "--xlim", "-1,1"], ["--xlim -1,1: a log axis needs LO > 0"]),
        (["--xscale", "cubic"], ["--xscale", "cubic"]),
        (["--style", "nothere.mplstyle"], ["--style nothere.mplstyle: no such file"]),
        (["--stage", "hold", "--van-wyk"], ["--van-wyk applies to --stage compress only"]),
        (["--title", r"$\foo$"], ["cannot draw the figure", r"Unknown symbol: \foo"]),
        (["--label", r"$x^{$"], ["cannot draw the figure", "--label and --title"]),
    ],
)
def test_bad_figure_options_are_one_line_errors(replicas, tmp_path, args, parts):
    files, _ = replicas
    out = tmp_path / "x.png"
    assert_user_error(invoke("plot", *files, *args, "-o", out), *parts)
    assert not out.exists()


def test_style_file_sets_what_it_names_and_nothing_after(replicas, tmp_path):
    mpl = pytest.importorskip("matplotlib")
    files, _ = replicas
    style = tmp_path / "paper.mplstyle"
    style.write_text("lines.linewidth: 3.5\nfigure.figsize: 3.0, 2.0\nfont.size: 7\n")
    before = mpl.rcParams["lines.linewidth"]
    fig = fplot.plot(files, tmp_path / "s.pdf", style=style)
    assert tuple(fig.get_size_inches()) == pytest.approx((3.0, 2.0))
    assert fig.axes[0].get_lines()[0].get_linewidth() == 3.5
    assert mpl.rcParams["lines.linewidth"] == before  # the style stays inside the figure
    # without a style: fibernet's own size and widths
    fig = fplot.plot(files, tmp_path / "n.png")
    assert tuple(fig.get_size_inches()) == pytest.approx((6.0, 4.5))
    assert fig.axes[0].get_lines()[0].get_linewidth() == 1.2
    # a style name of matplotlib's own is taken too
    result = invoke("plot", *files, "--style", "ggplot", "-o", tmp_path / "g.png")
    assert result.exit_code == 0, all_text(result)
    assert_user_error(
        invoke("plot", *files, "--style", tmp_path, "-o", tmp_path / "x.png"),
        f"--style {tmp_path}: a directory",
    )


# --------------------------------------------------------------------------
# the hold stage, the corner note
# --------------------------------------------------------------------------


def test_hold_stage_is_sigma_c_against_the_time_since_the_press_stopped(replicas, tmp_path):
    files, _ = replicas
    [s] = fplot.figure_data(files[:1], stage="hold").series
    np.testing.assert_allclose(s.x, HOLD_DT * np.arange(5), atol=1e-12)
    # t - t_hold = 0 is the compression's last sample
    np.testing.assert_allclose(s.y, [hold_sigma(k, 0.9) for k in range(5)], rtol=1e-13)
    data = fplot.figure_data(files, stage="hold")
    assert data.series[0].label == "rep (3 seeds)"  # the name the replicas' files share
    assert data.yscale == "linear" and data.xlim is None and r"t_\mathrm{hold}" in data.xlabel
    plain = fake_run(tmp_path / "nohold.h5", hold=0)
    out = tmp_path / "x.png"
    assert_user_error(
        invoke("plot", plain, "--stage", "hold", "-o", out),
        "no hold-stage samples to plot (its hold.t = 0",
    )


def test_cli_hold_stage_default_output(replicas, tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    files, _ = replicas
    monkeypatch.chdir(tmp_path)  # the default output goes to the current directory
    result = invoke("plot", *files, "--stage", "hold", "--xscale", "log", "--quantity", "Z")
    assert result.exit_code == 0, all_text(result)
    assert "wrote Z-hold.png" in all_text(result)
    assert (tmp_path / "Z-hold.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_hold_stage_draws_against_time(replicas, tmp_path):
    pytest.importorskip("matplotlib")
    files, _ = replicas
    fig = fplot.plot(files, tmp_path / "h.png", stage="hold")
    line = fig.axes[0].get_lines()[0]
    np.testing.assert_allclose(line.get_xdata(), HOLD_DT * np.arange(5), atol=1e-12)
    assert not fig.axes[0].xaxis_inverted()


@pytest.mark.parametrize(
    "model,reading",
    [
        ({}, "literal reading"),
        ({"F_y_slide": 1e-3}, "soft-slide"),
        ({"F_y_slide": 1e-3, "yield_rule": "bingham"}, "soft-slide, bingham yield"),
    ],
)
def test_note_gives_box_size_and_model_reading(tmp_path, model, reading):
    f = fake_run(tmp_path / "r.h5", config={"box": {"L": 16.0}, "model": model})
    assert fplot.figure_data([f]).note == f"$L$ = 16, {reading}"


def test_note_of_several_boxes(tmp_path):
    a = fake_run(tmp_path / "a.h5", config={"box": {"L": 8.0}})
    b = fake_run(tmp_path / "b.h5", config={"box": {"L": 12.0}, "model": {"F_y_slide": 0.01}})
    data = fplot.figure_data([a, b])
    assert data.note == "$L$ = 8, 12, literal reading; soft-slide"
    assert [s.label for s in data.series] == [
        r"$L$ = 8, $F_{y,\mathrm{slide}}$ = 0.1",
        r"$L$ = 12, $F_{y,\mathrm{slide}}$ = 0.01",
    ]


def test_summary_figures_refuse_the_curve_options(tmp_path):
    for option in (["--label", "a"], ["--stage", "hold"], ["--xlim", "1,2"], ["--markers"]):
        assert_user_error(
            invoke("plot", tmp_path, "--power-law", *option), "apply to curves against d/d0"
        )


# --------------------------------------------------------------------------
# command help: no short help cut mid-phrase
# --------------------------------------------------------------------------

# what click's own shortening leaves: "..." or a sentence cut after an abbreviation
CUT = re.compile(r"(\.\.\.|\b(Fig|Figs|Eq|Eqs|Sec|Ref|e\.g|i\.e|cf|vs|approx)\.)$")


def _command_rows(text: str) -> dict[str, str]:
    """{name: short help} of a help page's Commands section, wrapped lines joined."""
    rows: dict[str, str] = {}
    name = None
    section = text.split("Commands:\n", 1)[1]
    for line in section.splitlines():
        m = re.match(r"^  (\S+)\s{2,}(.*)$", line)
        if m:
            name = m.group(1)
            rows[name] = m.group(2).strip()
        elif line.strip() and name:
            rows[name] += " " + line.strip()
    return rows


@pytest.mark.parametrize("width", [80, 52])
def test_no_short_help_is_cut(width):
    groups = [e for e in walk() if hasattr(e.command, "commands")]
    assert [e.path for e in groups] == ["fibernet", "fibernet sweep"]
    for entry in groups:
        args = [*entry.path.split()[1:], "--help"]
        result = CliRunner().invoke(cli.main, args, terminal_width=width)
        assert result.exit_code == 0, all_text(result)
        rows = _command_rows(result.stdout)
        assert set(rows) == set(entry.command.commands)
        for name, text in rows.items():
            assert not CUT.search(text), f"{entry.path} {name}: {text!r}"
            assert text.endswith("."), f"{entry.path} {name}: {text!r}"
            # the whole short help, as written: nothing left out
            sub = entry.command.commands[name]
            assert text == " ".join(sub.get_short_help_str(limit=10_000).split())
    # the ones that used to be cut
    result = CliRunner().invoke(cli.main, ["sweep", "--help"], terminal_width=80)
    rows = _command_rows(result.stdout)
    assert rows["length"].endswith("(the paper's Fig. 2).")
    assert rows["rate"].endswith("(the paper's Fig. 3).")


def test_an_existing_picture_is_replaced_only_with_overwrite(replicas, tmp_path):
    """The rule of every output: an existing file is kept unless --overwrite asks, and a
    plot that fails leaves the old picture whole and no half-written file beside it."""
    pytest.importorskip("matplotlib")
    files, _ = replicas
    out = tmp_path / "x.png"
    out.write_bytes(b"my precious data")
    assert_user_error(invoke("plot", *files, "-o", out), f"picture {out} exists", "--overwrite")
    assert out.read_bytes() == b"my precious data"
    # the input itself is never a picture's name, --overwrite or not
    assert_user_error(invoke("plot", files[0], "-o", files[0], "--overwrite"), "input file itself")
    # a failing plot with --overwrite: the old file stays as it was, nothing else is left
    res = invoke("plot", *files, "-o", out, "--overwrite", "--title", r"$\foo$")
    assert_user_error(res, "cannot draw the figure")
    assert out.read_bytes() == b"my precious data"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []
    res = invoke("plot", *files, "-o", out, "--overwrite")
    assert res.exit_code == 0, all_text(res)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_python_plots_keep_an_existing_picture_unless_asked(replicas, tmp_path):
    """The same rule from Python: fibernet.plot.plot and Run.plot refuse an existing
    picture, and one of their inputs, before they draw; overwrite=True replaces it."""
    pytest.importorskip("matplotlib")
    import fibernet

    files, _ = replicas
    out = tmp_path / "x.png"
    out.write_bytes(b"my precious data")
    for draw in (
        lambda **kw: fplot.plot(files, out, **kw),
        lambda **kw: fibernet.load(files[0]).plot(out=out, **kw),
    ):
        with pytest.raises(fplot.PlotError, match="overwrite=True"):
            draw()
        assert out.read_bytes() == b"my precious data"
    with pytest.raises(fplot.PlotError, match="input file itself"):
        fibernet.load(files[0]).plot(out=files[0], overwrite=True)
    with pytest.raises(fplot.PlotError, match="input file itself"):
        fplot.plot(str(files[1]), files[1], overwrite=True)
    fibernet.load(files[0]).plot(out=out, overwrite=True)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # paths as a generator, read once for the checks and the curves alike
    fig = fplot.plot((f for f in files), tmp_path / "g.png")
    assert len(fig.axes[0].get_lines()) >= 1


def test_a_folder_of_a_running_sweep_plots_the_points_that_have_samples(tmp_path):
    """One point still relaxing failed the plot of the whole folder (exit 2) where
    `sweep summarize` left it out; a file given by name is still checked as given."""
    pytest.importorskip("matplotlib")
    d = tmp_path / "runs"
    d.mkdir()
    fake_run(d / "a.h5", seed=1)
    fake_run(d / "b.h5", seed=2, config={"network": {"n_t": 20.0}})
    early = fake_run(d / "c.h5", seed=3, n_compress=0, hold=0, complete=False)
    res = invoke("plot", d, "-o", tmp_path / "p.png")
    assert res.exit_code == 0, all_text(res)
    warned = [ln for ln in all_text(res).splitlines() if "left out" in ln]
    assert warned == [f"fibernet: warning: {early}: left out, no compress-stage sample yet"]
    assert_user_error(invoke("plot", early, "-o", tmp_path / "q.png"), "no compression-stage")
    # nothing in the folder has a compression sample: still an error, not an empty figure
    (d / "a.h5").unlink()
    (d / "b.h5").unlink()
    assert_user_error(invoke("plot", d, "-o", tmp_path / "r.png"), "nothing to plot")
