"""Tests of `fibernet export` (fibernet.export): XDMF for ParaView, CSV for spreadsheets.

The external-tool tests read the real quickstart output (session fixture
``quickstart_h5``) back with meshio's XDMF reader and pandas, and compare with the
raw arrays of the result file read through h5py alone.
"""

from __future__ import annotations

import csv
import hashlib
import os
import shutil

import h5py
import numpy as np
import pytest

from fibernet.export import csv_columns, export_csv, export_xdmf, fiber_polylines
from fibernet.output import Writer, read
from helpers import TINY, interrupted_run, invoke, text_lines, tomllib, write

meshio_xdmf = pytest.importorskip("meshio.xdmf")
pd = pytest.importorskip("pandas")


def digest(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def raw_snapshots(path) -> list[dict]:
    """The snapshots straight from the file with h5py, in numeric order."""
    with h5py.File(path, "r") as f:
        g = f["fibernet/snapshots"]
        out = []
        for name in sorted((k for k in g if k.isdigit()), key=int):
            s = {k: g[name][k][()] for k in g[name]}
            s.update({k: g[name].attrs[k] for k in ("time", "step", "label")})
            out.append(s)
        return out


@pytest.fixture(scope="module")
def exported(quickstart_h5, tmp_path_factory):
    """quickstart.h5 exported once both ways through the CLI (the input is copied first)."""
    d = tmp_path_factory.mktemp("export")
    src = d / "quickstart.h5"
    shutil.copyfile(quickstart_h5, src)
    before = digest(src)
    r1 = invoke("export", src, "--format", "xdmf")
    r2 = invoke("export", src, "--format", "csv")
    assert r1.exit_code == 0, r1.output
    assert r2.exit_code == 0, r2.output
    return {
        "src": src,
        "xmf": d / "quickstart.xmf",
        "h5": d / "quickstart.xmf.h5",
        "csv": d / "quickstart.csv",
        "before": before,
        "snaps": raw_snapshots(src),
    }


def read_xdmf_steps(xmf):
    """Every time step of an XDMF temporal collection through meshio's reader.

    meshio.xdmf.TimeSeriesReader takes the mesh of the first step for all steps; our
    mesh changes at every snapshot, so each step's own grid is read as the mesh.
    """
    steps = []
    with meshio_xdmf.TimeSeriesReader(str(xmf)) as reader:
        for k in range(reader.num_steps):
            reader.mesh_grid = reader.collection[k]
            points, cells = reader.read_points_cells()
            t, point_data, cell_data = reader.read_data(k)
            steps.append(
                {
                    "t": t,
                    "points": points,
                    "cells": cells,
                    "point_data": point_data,
                    "cell_data": cell_data,
                }
            )
        return reader.num_steps, steps


def true_vectors(s):
    row = {int(i): r for r, i in enumerate(s["node_id"])}
    a = np.array([row[int(i)] for i in s["strand_nodes"][:, 0]], dtype=np.int64)
    b = np.array([row[int(i)] for i in s["strand_nodes"][:, 1]], dtype=np.int64)
    wrapped = s["position"][b] - s["position"][a]
    return wrapped + s["strand_image"] * s["edges"], wrapped, a


# -- XDMF -------------------------------------------------------------------------


def test_export_leaves_the_input_unchanged(exported):
    assert digest(exported["src"]) == exported["before"]
    read(exported["src"])  # still a valid fibernet file


def test_xdmf_meshio_reads_every_snapshot(exported):
    snaps = exported["snaps"]
    assert len(snaps) >= 2
    num_steps, steps = read_xdmf_steps(exported["xmf"])
    assert num_steps == len(snaps)
    for s, st in zip(snaps, steps):
        assert st["t"] == float(s["time"])
        m = len(s["strand_n"])
        assert len(st["cells"]) == 1 and st["cells"][0].type == "line"
        seg = st["cells"][0].data
        assert seg.shape == (m, 2)
        # points per fiber: Z slip-links on each fiber with at least one strand
        drawn = np.unique(s["strand_fiber"]).size
        assert drawn == np.count_nonzero(s["fiber_Z"] >= 2)
        assert st["points"].shape == (m + drawn, 3)
        assert seg.min() == 0 and seg.max() == len(st["points"]) - 1
        # the writer stores strands fiber by fiber in order along each fiber: same order
        np.testing.assert_array_equal(st["cell_data"]["strand"][0], np.arange(m))
        np.testing.assert_array_equal(st["cell_data"]["n"][0], s["strand_n"])
        np.testing.assert_array_equal(st["cell_data"]["fiber_id"][0], s["strand_fiber"])
        np.testing.assert_array_equal(
            st["point_data"]["node_id"][seg[:, 0]], s["strand_nodes"][:, 0]
        )
        np.testing.assert_array_equal(
            st["point_data"]["node_id"][seg[:, 1]], s["strand_nodes"][:, 1]
        )


def test_xdmf_fibers_are_unwrapped_polylines(exported):
    _, steps = read_xdmf_steps(exported["xmf"])
    crossing = 0
    for s, st in zip(exported["snaps"], steps):
        pts, seg = st["points"], st["cells"][0].data
        fib = st["cell_data"]["fiber_id"][0]
        vec, wrapped, a = true_vectors(s)
        drawn = pts[seg[:, 1]] - pts[seg[:, 0]]
        # every segment is the true strand vector (image vectors applied) ...
        np.testing.assert_allclose(drawn, vec, rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            np.linalg.norm(drawn, axis=1), np.linalg.norm(vec, axis=1), rtol=1e-12, atol=1e-12
        )
        # ... so strands that cross the periodic box are not drawn across it
        img = np.any(s["strand_image"] != 0, axis=1)
        crossing += int(img.sum())
        jump = np.linalg.norm(drawn[img] - wrapped[img], axis=1)
        assert np.all(jump >= 0.999 * s["edges"].min())
        # consecutive strands of a fiber share their point: one connected polyline per fiber
        same = fib[1:] == fib[:-1]
        np.testing.assert_array_equal(seg[1:, 0][same], seg[:-1, 1][same])
        assert np.all(seg[1:, 0][~same] != seg[:-1, 1][~same])
        # each fiber starts at its first slip-link's position
        first = np.r_[True, ~same]
        np.testing.assert_array_equal(pts[seg[first, 0]], s["position"][a[first]])
    assert crossing > 0  # the test data do have strands across the box


def test_xdmf_n_along_each_fiber_sums_to_fiber_length(exported):
    # docs/model.md: sum of n over the strands and both dangling ends of a fiber = n_t
    with h5py.File(exported["src"], "r") as f:
        n_t = tomllib.loads(f["parameters"].attrs["config_toml"].decode())["network"]["n_t"]
    _, steps = read_xdmf_steps(exported["xmf"])
    for s, st in zip(exported["snaps"], steps):
        fib = st["cell_data"]["fiber_id"][0]
        n = st["cell_data"]["n"][0]
        total = np.bincount(fib, weights=n, minlength=len(s["fiber_Z"])) + s["end_n"].sum(axis=1)
        np.testing.assert_allclose(total, n_t, rtol=1e-9)
        stretch = st["cell_data"]["stretch"][0]
        np.testing.assert_allclose(
            stretch, np.linalg.norm(true_vectors(s)[0], axis=1) / n, rtol=1e-12
        )


def test_xdmf_sidecar_is_found_relative_to_the_xmf(exported, tmp_path):
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    shutil.copy(exported["xmf"], moved / "quickstart.xmf")
    shutil.copy(exported["h5"], moved / "quickstart.xmf.h5")
    n, steps = read_xdmf_steps(moved / "quickstart.xmf")
    assert n == len(exported["snaps"]) and len(steps[-1]["points"]) > 0
    with h5py.File(moved / "quickstart.xmf.h5", "r") as f:
        g = f["snapshots/000"]
        assert g.attrs["label"].decode() == exported["snaps"][0]["label"].decode()
        assert g.attrs["time"] == exported["snaps"][0]["time"]


def test_inspect_of_the_xdmf_data_file_says_what_it_is(exported):
    # it said "not a fibernet output file" (third trial)
    res = invoke("inspect", exported["h5"])
    assert res.exit_code == 0, res.output
    head, snaps = res.stdout.splitlines()
    assert head.startswith(f"file       : {exported['h5']}: data of a fibernet XDMF export of ")
    assert f"open {exported['xmf']} in ParaView" in head
    labels = [s["label"].decode() for s in exported["snaps"]]
    assert snaps == f"snapshots  : {len(labels)} ({', '.join(labels)})"


@pytest.mark.skipif(not hasattr(os, "setpgid"), reason="POSIX resource limits")
@pytest.mark.parametrize("fmt", ["xdmf", "gsd", "csv"])
def test_a_file_size_limit_during_an_export_is_one_line(fmt, quickstart_h5, tmp_path):
    """Under `ulimit -f` the XDMF export ended in a RuntimeError traceback, exit 1: the
    HDF5 file that could not be extended failed again at its close (hostile trial)."""
    import resource

    from helpers import fibernet_process

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (100 * 1024, 100 * 1024))

    out = tmp_path / f"x.{ {'xdmf': 'xmf'}.get(fmt, fmt) }"
    proc = fibernet_process(["export", quickstart_h5, "--format", fmt, "-o", out], tmp_path,
                            preexec_fn=limit)  # fmt: skip
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:  # the export fits in 100 KiB: nothing to test here
        assert fmt == "csv", err
        return
    assert proc.returncode == 2 and "Traceback" not in err, err
    assert err.strip().startswith("fibernet: error: ") and len(err.strip().splitlines()) == 1
    assert "File too large" in err and os.listdir(tmp_path) == []


def test_a_checkpoint_given_for_an_output_is_named_as_one(tmp_path):
    """export, render, inspect's neighbours and fibernet.load said "not an HDF5 file" of
    a checkpoint (trial): they now say what it is and which file to use."""
    import fibernet
    from fibernet.config import load_config
    from fibernet.output import OutputError

    out = tmp_path / "r.h5"
    interrupted_run(load_config(write(tmp_path / "t.toml", TINY)), out)
    ckpt = f"{out}.ckpt"
    expect = f"{ckpt}: a checkpoint (the state to resume from), not an output file; its run's output is {out}"
    for args in (["export", ckpt, "--format", "csv"], ["export", ckpt, "--format", "gsd"],
                 ["render", ckpt], ["plot", ckpt, "-o", tmp_path / "p.png"]):  # fmt: skip
        r = invoke(*args)
        assert r.exit_code == 2 and expect in r.output, (args, r.output)
    with pytest.raises(OutputError, match="a checkpoint .the state to resume from"):
        fibernet.load(ckpt)
    assert sorted(os.listdir(tmp_path)) == ["r.h5", "r.h5.ckpt", "t.toml"]


def test_xdmf_vtk_reader_as_in_paraview(exported):
    """ParaView's "XDMF Reader" is VTK's vtkXdmfReader; run only where VTK is installed."""
    xdmf2 = pytest.importorskip("vtkmodules.vtkIOXdmf2")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as sddp

    r = xdmf2.vtkXdmfReader()
    r.SetFileName(str(exported["xmf"]))
    r.UpdateInformation()
    times = r.GetOutputInformation(0).Get(sddp.TIME_STEPS())
    snaps = exported["snaps"]
    assert list(times) == [float(s["time"]) for s in snaps]
    for t, s in zip(times, snaps):
        r.UpdateTimeStep(t)
        out = r.GetOutputDataObject(0)
        assert out.GetNumberOfCells() == len(s["strand_n"])
        assert {out.GetCellType(i) for i in range(out.GetNumberOfCells())} == {4}  # VTK_POLY_LINE
        np.testing.assert_array_equal(vtk_to_numpy(out.GetCellData().GetArray("n")), s["strand_n"])


def _snap(edges, pos, ids, strands, n, fiber, image):
    return {
        "edges": np.array(edges, float),
        "position": np.array(pos, float),
        "node_id": np.array(ids),
        "strand_nodes": np.array(strands).reshape(-1, 2),
        "strand_n": np.array(n, float),
        "strand_fiber": np.array(fiber),
        "strand_image": np.array(image).reshape(-1, 3),
    }


def test_fiber_polylines_unwrap_and_rechain_by_hand():
    # fiber 0: nodes 7 -> 3 -> 5, crossing x = 10 between 7 and 3; fiber 1: 5 -> 9 stored
    # after fiber 0's strands were stored in reverse order
    s = _snap(
        [10, 10, 10],
        [[0.5, 5, 5], [9.5, 5, 5], [1.5, 5, 5], [2, 2, 2]],
        [3, 7, 5, 9],
        [[3, 5], [5, 9], [7, 3]],
        [1.0, 2.0, 1.5],
        [0, 1, 0],
        [[0, 0, 0], [0, 0, 0], [1, 0, 0]],
    )
    g = fiber_polylines(s)
    np.testing.assert_array_equal(g["strand"], [2, 0, 1])
    np.testing.assert_array_equal(g["fiber_id"], [0, 0, 1])
    np.testing.assert_array_equal(g["segments"], [[0, 1], [1, 2], [3, 4]])
    np.testing.assert_allclose(
        g["points"], [[9.5, 5, 5], [10.5, 5, 5], [11.5, 5, 5], [1.5, 5, 5], [2, 2, 2]]
    )
    np.testing.assert_array_equal(g["node_id"], [7, 3, 5, 5, 9])
    np.testing.assert_allclose(g["n"], [1.5, 1.0, 2.0])
    np.testing.assert_allclose(g["stretch"], [1 / 1.5, 1.0, np.sqrt(0.25 + 9 + 9) / 2.0])


def test_fiber_polylines_refuse_a_broken_fiber():
    from fibernet.export import ExportError

    s = _snap(
        [10, 10, 10],
        [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]],
        [0, 1, 2, 3],
        [[0, 1], [2, 3]],
        [1.0, 1.0],
        [0, 0],
        [[0, 0, 0], [0, 0, 0]],
    )
    with pytest.raises(ExportError, match="fiber 0"):
        fiber_polylines(s, "x.h5", "000")


# -- CSV --------------------------------------------------------------------------


def test_csv_matches_the_observables(exported):
    path = exported["csv"]
    text = path.read_text()
    assert not text.startswith("#") and text.count("\n") == len(text.splitlines())
    major = int(pd.__version__.split(".")[0])
    # pandas >= 3 reads shortest round-trip floats exactly by default; older pandas needs this
    df = pd.read_csv(path) if major >= 3 else pd.read_csv(path, float_precision="round_trip")
    with h5py.File(exported["src"], "r") as f:
        obs = f["observables"]
        frames = obs["stage/step"].shape[0]
        assert len(df) == frames
        assert list(df.columns[:4]) == ["step", "time", "stage", "d_over_d0"]
        np.testing.assert_array_equal(df["step"].to_numpy(), obs["stage/step"][()])
        np.testing.assert_array_equal(df["time"].to_numpy(), obs["stage/time"][()])
        assert df["stage"].dtype.kind == "i" and df["step"].dtype.kind == "i"
        expected = ["step", "time"]
        for name in obs:
            v = obs[name]["value"][:frames]
            if v.ndim == 1:
                cols = {name: v}
            elif name == "edges":
                cols = {f"edges_{c}": v[:, i] for i, c in enumerate("xyz")}
            elif name in ("stress", "orientation"):
                cols = {
                    f"{name}_{a}{b}": v[:, i, j]
                    for i, a in enumerate("xyz")
                    for j, b in enumerate("xyz")
                }
            else:
                cols = {f"{name}_{i}": v[:, i] for i in range(v.shape[1])}
            for col, want in cols.items():
                assert col in df.columns
                got = df[col].to_numpy()
                assert got.dtype.kind == want.dtype.kind, col
                np.testing.assert_array_equal(got, want, err_msg=col)  # exact, NaN == NaN
            expected += list(cols)
        assert sorted(df.columns) == sorted(expected)
        assert {"edges_x", "stress_xy", "sigma_c", "Z_hist_0"} <= set(df.columns)
    # the plain csv module and float() read the same numbers (no pandas-specific format)
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["sigma_c"]) for r in rows] == df["sigma_c"].tolist()


def test_csv_columns_names():
    obs = {
        "stress": {"value": np.zeros((2, 3, 3))},
        "Z_hist": {"value": np.zeros((2, 3), int)},
        "edges": {"value": np.zeros((2, 3))},
        "other": {"value": np.zeros((2, 2, 2))},
        "stage": {"value": np.zeros(2, int)},
    }
    names = [c for c, _, _ in csv_columns(obs)]
    assert names[:4] == ["stage", "edges_x", "edges_y", "edges_z"]
    assert names[4:13] == ["stress_" + a + b for a in "xyz" for b in "xyz"]
    assert names[13:16] == ["Z_hist_0", "Z_hist_1", "Z_hist_2"]
    assert names[16:] == ["other_0_0", "other_0_1", "other_1_0", "other_1_1"]


def test_csv_writes_nan_as_empty_and_round_trips(tmp_path):
    path = tmp_path / "tiny.h5"
    with Writer(path, config_toml="seed = 1\n", seed=1, versions={}, creator_version="0") as w:
        for k, x in enumerate([0.1, np.nan, 1 / 3, 1e-300]):
            w.append_sample(k, 0.5 * k, {"stage": 0, "x": x, "v": [x, 2 * k, 3.0]})
    out, rows = export_csv(path)
    assert rows == 4 and out.endswith("tiny.csv")
    lines = open(out).read().splitlines()
    assert lines[0] == "step,time,stage,v_0,v_1,v_2,x"
    assert lines[2] == "1,0.5,0,,2.0,3.0,"
    df = pd.read_csv(out)
    np.testing.assert_array_equal(df["x"].to_numpy(), [0.1, np.nan, 1 / 3, 1e-300])


# -- command line ------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["xdmf", "csv"])
def test_missing_file_is_one_line_exit_2(fmt, tmp_path):
    missing = tmp_path / "nope.h5"
    r = invoke("export", missing, "--format", fmt)
    assert r.exit_code == 2
    lines = text_lines(r)
    assert len(lines) == 1 and str(missing) in lines[0] and "Traceback" not in r.output
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("fmt", ["xdmf", "csv"])
def test_not_a_fibernet_file_exit_2(fmt, tmp_path):
    text = tmp_path / "text.h5"
    text.write_text("not hdf5\n")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    for path, why in ((text, "not an HDF5 file"), (other, "not a fibernet output file")):
        r = invoke("export", path, "--format", fmt)
        assert r.exit_code == 2
        lines = text_lines(r)
        assert len(lines) == 1 and str(path) in lines[0] and why in lines[0]


def test_refuses_to_overwrite_then_overwrites(exported, tmp_path):
    src = exported["src"]
    for fmt, target in (("xdmf", tmp_path / "v.xmf"), ("csv", tmp_path / "v.csv")):
        target.write_text("mine\n")
        r = invoke("export", src, "--format", fmt, "-o", target)
        assert r.exit_code == 2
        lines = text_lines(r)
        assert len(lines) == 1 and str(target) in lines[0] and "--overwrite" in lines[0]
        assert target.read_text() == "mine\n"
        r = invoke("export", src, "--format", fmt, "-o", target, "--overwrite")
        assert r.exit_code == 0, r.output
        assert target.read_text() != "mine\n"
    # the sidecar alone existing also blocks an xdmf export
    (tmp_path / "w.xmf.h5").write_text("mine\n")
    r = invoke("export", src, "--format", "xdmf", "-o", tmp_path / "w.xmf")
    assert r.exit_code == 2 and "w.xmf.h5" in text_lines(r)[0]
    assert not (tmp_path / "w.xmf").exists()
    assert read_xdmf_steps(tmp_path / "v.xmf")[0] == len(exported["snaps"])
    assert digest(src) == exported["before"]


def test_never_writes_over_the_input(exported, tmp_path):
    src = tmp_path / "run.h5"
    shutil.copyfile(exported["src"], src)
    before = digest(src)
    r = invoke("export", src, "--format", "csv", "-o", src, "--overwrite")
    assert r.exit_code == 2 and "input file" in text_lines(r)[0]
    assert digest(src) == before


def test_output_directory_and_bad_suffix(exported, tmp_path):
    r = invoke("export", exported["src"], "--format", "csv", "-o", tmp_path)
    assert r.exit_code == 0 and (tmp_path / "quickstart.csv").is_file()
    r = invoke("export", exported["src"], "--format", "xdmf", "-o", tmp_path / "x.h5")
    assert r.exit_code == 2 and ".xmf" in text_lines(r)[0]
    r = invoke("export", exported["src"], "--format", "xdmf", "-o", tmp_path / "no" / "x.xmf")
    assert r.exit_code == 2 and "does not exist" in text_lines(r)[0]
    assert invoke("export", exported["src"]).exit_code == 2  # --format is required


def test_file_without_snapshots(tmp_path):
    path = tmp_path / "early.h5"
    w = Writer(path, config_toml="seed = 1\n", seed=1, versions={}, creator_version="0")
    w.append_sample(0, 0.0, {"stage": 0, "sigma_c": 0.25})
    w.close(complete=False)
    r = invoke("export", path, "--format", "xdmf")
    assert r.exit_code == 2
    lines = text_lines(r)
    assert len(lines) == 1 and "no network snapshots" in lines[0] and str(path) in lines[0]
    assert not (tmp_path / "early.xmf").exists() and not (tmp_path / "early.xmf.h5").exists()
    assert invoke("export", path, "--format", "csv").exit_code == 0
    assert (tmp_path / "early.csv").read_text() == "step,time,stage,sigma_c\n0,0.0,0,0.25\n"


def test_api_returns_paths(exported, tmp_path):
    xmf, h5 = export_xdmf(exported["src"], tmp_path / "a.xdmf")
    assert xmf.endswith("a.xdmf") and h5.endswith("a.xdmf.h5")
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_help_has_examples():
    r = invoke("export", "--help")
    assert r.exit_code == 0
    assert "--format" in r.output and "Examples:" in r.output and "fibernet export" in r.output


def test_a_csv_export_never_takes_a_result_or_config_name(quickstart_h5, tmp_path):
    """With --overwrite, `-o victim.h5` replaced a finished result (and `-o base.toml` a
    config) with a CSV table; a missing folder named with a trailing slash said
    "Not a directory" of a hidden temporary file."""
    from helpers import assert_one_line_error

    src = tmp_path / "q.h5"
    shutil.copy(quickstart_h5, src)
    for name in ("victim.h5", "base.toml", "x.h5.ckpt"):
        target = tmp_path / name
        target.write_bytes(b"precious")
        res = invoke("export", src, "--format", "csv", "-o", target, "--overwrite")
        assert_one_line_error(res, 2, "a CSV export is not named")
        assert target.read_bytes() == b"precious"
    for fmt in ("csv", "xdmf", "gsd"):
        res = invoke("export", src, "--format", fmt, "-o", f"{tmp_path}/nodir/")
        assert_one_line_error(res, 2, f"directory {tmp_path}/nodir/ does not exist")
