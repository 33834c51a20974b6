"""Tests of `fibernet render` (fibernet.render): pictures of the fiber network.

A small run is made once for the module. Each picture is checked for being written
and not blank, and its caption for the snapshot drawn and, for every bold fiber, the
slip-links drawn on it against the snapshot's ``fiber_Z``.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import sys

import numpy as np
import pytest

import fibernet
from fibernet.render import Picture, default_highlight, render
from fibernet.runner import run
from helpers import assert_user_error, invoke, lines_of, paused_process, small_config

mpl_image = pytest.importorskip("matplotlib.image", reason="rendering needs matplotlib")


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("render")
    src = d / "small.h5"
    run(small_config(compress__d_final=0.7), src)
    return {"src": src, "dir": d, "run": fibernet.load(src)}


def assert_not_blank(path):
    img = mpl_image.imread(str(path))
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    colours = np.unique(img.reshape(-1, img.shape[2]), axis=0)
    assert len(colours) > 10, f"{path}: {len(colours)} colours"


def bold_counts(caption: str) -> dict[int, int]:
    """{fiber: slip-links} as the caption states them."""
    return {int(f): int(z) for f, z in re.findall(r"fiber (\d+): (\d+) slip-links?", caption)}


def assert_caption_matches(pic: Picture, snap):
    assert pic.label == snap.label and pic.index == snap.index
    assert f"snapshot {snap.label} " in pic.caption
    assert f"d/d0 = {snap.d_over_d0:.3f}" in pic.caption
    stated = bold_counts(pic.caption)
    assert stated == pic.highlight
    for f, z in stated.items():
        assert z == int(snap.fiber_Z[f]), (f, z, int(snap.fiber_Z[f]))


def test_still_of_the_last_snapshot(made, tmp_path):
    out = tmp_path / "net.png"
    (pic,) = render(made["src"], out)
    assert pic.path == str(out)
    assert_not_blank(out)
    snap = made["run"].snapshots[-1]
    assert_caption_matches(pic, snap)
    # the default bold fiber is one with the most slip-links
    (f,) = pic.highlight
    assert f == default_highlight(snap) and snap.fiber_Z[f] == snap.fiber_Z.max() >= 2
    # every fiber with a strand is drawn, and only those
    np.testing.assert_array_equal(pic.fibers, np.flatnonzero(snap.fiber_Z >= 2))
    assert pic.strands == snap.n_strands
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


@pytest.mark.parametrize(
    "view, color, suffix",
    [
        ("x", "stretch", ".png"),
        ("z", "fiber", ".svg"),
        ("3d", "n", ".png"),
        ("3d", "fiber", ".pdf"),
    ],
)
def test_views_colourings_and_formats(made, tmp_path, view, color, suffix):
    out = tmp_path / f"net{suffix}"
    r = invoke(
        "render", made["src"], "--snapshot", "relaxed", "--view", view, "--color", color, "-o", out
    )
    assert r.exit_code == 0, r.output
    assert out.stat().st_size > 1000
    if suffix == ".png":
        assert_not_blank(out)


def test_snapshot_by_label_or_index_and_several_bold_fibers(made, tmp_path):
    snaps = made["run"].snapshots
    snap = snaps[1]
    fibers = [int(f) for f in np.argsort(-snap.fiber_Z, kind="stable")[:3]]
    by_label = render(made["src"], tmp_path / "a.png", snapshot=snap.label, highlight=fibers)
    by_index = render(made["src"], tmp_path / "b.png", snapshot="1", highlight=fibers)
    last = render(made["src"], tmp_path / "c.png", snapshot=-1)
    assert by_label[0].caption == by_index[0].caption
    assert last[0].label == snaps[-1].label
    assert list(by_label[0].highlight) == fibers
    assert_caption_matches(by_label[0], snap)


def test_movie_as_png_sequence_and_gif(made, tmp_path):
    snaps = made["run"].snapshots
    pics = render(made["src"], tmp_path / "press.png", movie=True, color="stretch")
    assert [p.path for p in pics] == [
        str(tmp_path / f"press-{k:03d}.png") for k in range(len(snaps))
    ]
    # one bold fiber throughout, chosen in the first snapshot
    assert {tuple(p.highlight) for p in pics} == {(default_highlight(snaps[0]),)}
    for pic, snap in zip(pics, snaps):
        assert_not_blank(pic.path)
        assert_caption_matches(pic, snap)
    r = invoke("render", made["src"], "--movie", "--highlight", "3", "-o", tmp_path / "press.gif")
    assert r.exit_code == 0, r.output
    from PIL import Image

    with Image.open(tmp_path / "press.gif") as gif:
        assert gif.n_frames == len(snaps)
        sizes = set()
        for k in range(gif.n_frames):
            gif.seek(k)
            sizes.add(gif.size)
        assert len(sizes) == 1


def test_bad_snapshot_and_fiber_are_one_line_exit_2(made, tmp_path):
    src, out = made["src"], tmp_path / "x.png"
    nf = made["run"].snapshots[-1].n_fibers
    assert_user_error(
        invoke("render", src, "--snapshot", "squashed", "-o", out), "squashed", "final"
    )
    assert_user_error(invoke("render", src, "--snapshot", "99", "-o", out), "'99'")
    assert_user_error(invoke("render", src, "--highlight", str(nf), "-o", out), f"no fiber {nf}")
    assert_user_error(invoke("render", src, "--highlight", "-1", "-o", out), "no fiber -1")
    assert_user_error(invoke("render", src, "--highlight", "two", "-o", out), "--highlight")
    assert_user_error(invoke("render", src, "--view", "w", "-o", out), "--view")
    assert_user_error(invoke("render", src, "--movie", "--snapshot", "0", "-o", out), "--movie")
    assert_user_error(invoke("render", src, "-o", tmp_path / "x.gif"), "--movie")
    assert_user_error(invoke("render", src, "-o", tmp_path / "x.jpg"), ".jpg")
    missing = tmp_path / "nope.h5"
    assert_user_error(invoke("render", missing, "-o", out), str(missing))
    assert not list(tmp_path.iterdir())


def test_refuses_to_overwrite_then_overwrites(made, tmp_path):
    out = tmp_path / "net.png"
    out.write_bytes(b"mine")
    assert_user_error(invoke("render", made["src"], "-o", out), str(out), "--overwrite")
    assert out.read_bytes() == b"mine"
    # one existing frame of a sequence blocks the whole movie
    (tmp_path / "m-002.png").write_bytes(b"mine")
    assert_user_error(
        invoke("render", made["src"], "--movie", "-o", tmp_path / "m.png"), "m-002.png"
    )
    assert not (tmp_path / "m-000.png").exists()
    r = invoke("render", made["src"], "-o", out, "--overwrite")
    assert r.exit_code == 0, r.output
    assert_not_blank(out)


def test_output_directory_takes_the_default_name(made, tmp_path):
    r = invoke("render", made["src"], "-o", tmp_path)
    assert r.exit_code == 0, r.output
    assert (tmp_path / "small.png").is_file()


def test_without_matplotlib_it_says_how_to_install_it(made, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib raises ImportError
    r = invoke("render", made["src"], "-o", tmp_path / "x.png")
    assert_user_error(r, "pip install 'fibernet[plot]'")


def test_sigterm_during_a_movie_leaves_no_file(made, tmp_path):
    src = tmp_path / "src.h5"
    shutil.copy(made["src"], src)
    args = ["render", src, "--movie", "-o", tmp_path / "m.png"]
    proc, _ = paused_process(args, tmp_path, "render")
    assert any(".tmp-" in p for p in os.listdir(tmp_path))  # the frames, not yet renamed
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "render interrupted by SIGTERM; nothing was written" in lines_of(err)[-1]
    assert sorted(os.listdir(tmp_path)) in (["fibernet-paused", "src.h5"], ["src.h5"])


def test_help_has_examples():
    r = invoke("render", "--help")
    assert r.exit_code == 0
    assert "Examples:" in r.output and "fibernet render" in r.output and "--highlight" in r.output
