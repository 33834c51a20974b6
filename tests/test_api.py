"""fibernet.load: the notebook API over an output file, checked against h5py reads."""

import sys

import h5py
import numpy as np
import pytest

import fibernet
from fibernet.api import Run, Snapshot
from fibernet.output import OutputError, Writer, read
from helpers import tomllib


@pytest.fixture(scope="module")
def res(quickstart_h5):
    return fibernet.load(quickstart_h5)


def _text(v):
    return v.decode() if isinstance(v, bytes) else str(v)


def test_load_is_exported():
    assert fibernet.load is fibernet.api.load
    assert "load" in fibernet.__all__


def test_observables_equal_the_stored_datasets(res, quickstart_h5):
    assert isinstance(res, Run)
    with h5py.File(quickstart_h5, "r") as f:
        obs = f["observables"]
        assert set(res.observables) == set(obs)
        assert res.keys() == ["step", "time", *res.observables]
        for name in obs:
            value = obs[name]["value"][()]
            got = res.observables[name]
            assert got.dtype == value.dtype and np.array_equal(got, value), name
            assert res[name] is got and getattr(res, name) is got
            assert res.units[name] == _text(obs[name]["value"].attrs["fibernet_unit"])
            assert res.descriptions[name] == _text(obs[name]["value"].attrs["description"])
        np.testing.assert_array_equal(res.step, obs["sigma_c/step"][()])
        np.testing.assert_array_equal(res.time, obs["sigma_c/time"][()])
        assert res.step.dtype == np.int64 and res.n_samples == obs["sigma_c/step"].shape[0]
        assert res.units["sigma_c"] == "k_e/(n0 r0)" and res.units["edges"] == "r0"
        # the engine's diagnostics carry a unit and a description too
        assert res.units["sliding_fraction"] == "1" and res.descriptions["unmatched"]
        traj = f["particles/nodes"]
        np.testing.assert_array_equal(res.trajectory["position"], traj["position/value"][()])
        np.testing.assert_array_equal(res.trajectory["id"], traj["id/value"][()])
        assert res.complete is bool(f["fibernet"].attrs["complete"]) is True
        assert res.seed == int(f["parameters"].attrs["seed"])
        assert res.config_toml == _text(f["parameters"].attrs["config_toml"])
        assert res.attrs["final_sigma_c"] == f["fibernet"].attrs["final_sigma_c"]
    assert "sigma_c" in res and "nope" not in res
    with pytest.raises(KeyError, match="no observable 'nope'"):
        _ = res["nope"]
    with pytest.raises(AttributeError):
        _ = res.nope


def test_dataframe(res):
    pd = pytest.importorskip("pandas")
    df = res.to_pandas()
    assert isinstance(df, pd.DataFrame) and len(df) == res.n_samples
    assert list(df.columns[:4]) == ["step", "time", "stage", "d_over_d0"]
    assert {
        "edges_x",
        "edges_z",
        "stress_xy",
        "stress_zz",
        "sigma_c",
        "Z_hist_0",
        f"Z_hist_{res['Z_hist'].shape[1] - 1}",
        "unmatched",
    } <= set(df.columns)
    n_cols = 2 + sum(int(np.prod(v.shape[1:])) for v in res.observables.values())
    assert df.shape[1] == n_cols and df.columns.is_unique
    np.testing.assert_array_equal(df["sigma_c"], res["sigma_c"])
    np.testing.assert_array_equal(df["stress_xy"], res["stress"][:, 0, 1])
    np.testing.assert_array_equal(df["Z_hist_3"], res["Z_hist"][:, 3])
    assert df["nodes"].dtype == np.int64 and df["step"].dtype == np.int64
    assert res.dataframe is res.dataframe


def test_dataframe_columns_match_the_csv_export(res):
    from fibernet import export

    pytest.importorskip("pandas")
    want = [c for c, _, _ in export.csv_columns(res._data["observables"])]
    assert list(res.to_pandas().columns[2:]) == want


def test_dataframe_without_pandas_says_what_to_install(res, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas -> ImportError
    with pytest.raises(ImportError, match="pip install pandas"):
        res.to_pandas()


def test_config(res):
    from fibernet.config import Config, config_from_dict

    assert isinstance(res.config, Config)
    assert res.config == config_from_dict(tomllib.loads(res.config_toml))
    assert res.config.network.n_t == 10.0 and res.config.seed == res.seed == 1


def test_snapshots_agree_with_the_raw_groups(res, quickstart_h5):
    with h5py.File(quickstart_h5, "r") as f:
        groups = f["fibernet/snapshots"]
        names = sorted(groups, key=int)
        assert len(res.snapshots) == len(names)
        for snap, name in zip(res.snapshots, names):
            g = groups[name]
            assert isinstance(snap, Snapshot) and snap.index == int(name)
            assert snap.label == _text(g.attrs["label"]) and snap.step == g.attrs["step"]
            assert snap.time == g.attrs["time"] and snap.d_over_d0 == g.attrs["d_over_d0"]
            assert snap.stage == g.attrs["stage"]
            ids, pos = g["node_id"][()], g["position"][()]
            sn, n = g["strand_nodes"][()], g["strand_n"][()]
            img, edges = g["strand_image"][()], g["edges"][()]
            np.testing.assert_array_equal(snap.positions, pos)
            np.testing.assert_array_equal(snap.node_id, ids)
            np.testing.assert_array_equal(snap.fiber, g["strand_fiber"][()])
            np.testing.assert_array_equal(snap.image, img)
            np.testing.assert_array_equal(snap.edges, edges)
            np.testing.assert_array_equal(snap.strand_nodes, sn)
            assert snap.n_strands == len(sn) == len(snap.strands) and snap.n_nodes == len(ids)
            assert snap.n.sum() == n.sum()
            # strands: rows of positions holding the stored node ids
            np.testing.assert_array_equal(ids[snap.strands], sn)
            # each fiber's strands and dangling ends add up to its length n_t
            per_fiber = np.bincount(snap.fiber, weights=snap.n, minlength=snap.n_fibers)
            np.testing.assert_allclose(
                per_fiber + snap.end_n.sum(axis=1), res.config.network.n_t, rtol=1e-9
            )
            # fibers with Z slip-links have Z - 1 strands
            np.testing.assert_array_equal(
                np.bincount(snap.fiber, minlength=snap.n_fibers), np.maximum(snap.fiber_Z - 1, 0)
            )
            row = {i: r for r, i in enumerate(ids)}
            vec = pos[[row[b] for b in sn[:, 1]]] - pos[[row[a] for a in sn[:, 0]]] + img * edges
            np.testing.assert_array_equal(snap.strand_vectors(), vec)
    assert [s.label for s in res.snapshots][0] == "relaxed" and res.snapshots[-1].label == "final"


def test_polylines_are_unwrapped_fibers(res):
    snap = res.snapshots[-1]
    lines = snap.polylines()
    assert len(lines) == snap.n_fibers
    assert [len(p) for p in lines] == snap.fiber_Z.tolist()
    vec = snap.strand_vectors()
    # every strand vector is one step of its fiber's polyline, in order along the fiber
    for f in np.flatnonzero(snap.fiber_Z >= 2)[:50]:
        rows = np.flatnonzero(snap.fiber == f)
        np.testing.assert_allclose(np.diff(lines[f], axis=0), vec[rows], atol=1e-12)
        assert np.any(np.all(np.isclose(snap.positions, lines[f][0]), axis=1))
    # unwrapped: where a strand crosses the periodic box, the polyline does not jump
    crossing = np.flatnonzero(np.any(snap.image != 0, axis=1))
    assert crossing.size
    f = snap.fiber[crossing[0]]
    rows = np.flatnonzero(snap.fiber == f)
    k = int(np.flatnonzero(rows == crossing[0])[0])
    a, b = snap.strands[crossing[0]]
    step = lines[f][k + 1] - lines[f][k]
    np.testing.assert_allclose(step, vec[crossing[0]], atol=1e-12)
    assert not np.allclose(step, snap.positions[b] - snap.positions[a])


def test_polylines_match_the_xdmf_export(res):
    from fibernet import export

    snap = res.snapshots[-1]
    geo = export.fiber_polylines(snap.data)
    lines = snap.polylines()
    mine = np.concatenate([lines[f] for f in np.flatnonzero(snap.fiber_Z >= 2)])
    np.testing.assert_allclose(geo["points"], mine, atol=1e-12)


def test_repr(res, quickstart_h5):
    text = repr(res)
    assert quickstart_h5.name in text and "complete" in text
    assert f"{res.n_samples} samples" in text and f"{len(res.snapshots)} snapshots" in text
    assert "final sigma_c" in text
    assert repr(res.snapshots[-1]).startswith("<Snapshot 4 'final'")


@pytest.mark.parametrize("kind", ["missing", "directory", "not_hdf5", "not_fibernet"])
def test_bad_paths_raise_the_cli_error(tmp_path, kind):
    from click.testing import CliRunner

    from fibernet import cli

    path = tmp_path / "x.h5"
    if kind == "directory":
        path.mkdir()
    elif kind == "not_hdf5":
        path.write_text("hello")
    elif kind == "not_fibernet":
        with h5py.File(path, "w") as f:
            f["a"] = 1
    with pytest.raises(OutputError) as exc:
        fibernet.load(path)
    message = str(exc.value)
    assert "\n" not in message and str(path) in message
    with pytest.raises(OutputError) as again:
        read(path)
    assert str(again.value) == message
    result = CliRunner().invoke(cli.main, ["inspect", str(path)])
    assert result.exit_code == 2
    if kind == "directory":  # inspect takes a sweep's directory: it says what it needs
        message = f"{path} is a directory without sweep.json (not a sweep's)"
    assert f"fibernet: error: {message}" in result.output


def test_a_file_without_samples_or_snapshots_loads(tmp_path):
    path = tmp_path / "early.h5"
    w = Writer(
        path, config_toml="seed = 3\n", seed=3, versions={"fibernet": "0"}, creator_version="0"
    )
    w.close(complete=False)  # as after a crash before the first sample
    r = fibernet.load(path)
    assert r.n_samples == 0 and r.snapshots == [] and r.observables == {} and not r.complete
    assert r.step.dtype == np.int64 and len(r.time) == 0
    assert "INCOMPLETE" in repr(r)
    assert r.config.seed == 3
    pytest.importorskip("MDAnalysis")
    with pytest.raises(OutputError, match="has no network snapshot"):
        r.universe()


def test_run_takes_a_config_a_toml_path_or_a_dict(tmp_path):
    """fibernet.run("cfg.toml", ...) was AttributeError: 'str' object has no attribute
    'numerics'. The three forms of one config give the same run, to the bit."""
    from helpers import TINY, assert_same_run

    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    cfg = fibernet.load_config(path)
    outs = [tmp_path / f"{k}.h5" for k in ("config", "path", "dict")]
    fibernet.run(cfg, out=outs[0])  # the keyword api.md names
    fibernet.run(str(path), outs[1])
    fibernet.run(tomllib.loads(TINY), outs[2])
    for out in outs[1:]:
        assert_same_run(outs[0], out)
    with pytest.raises(TypeError, match="expected a Config, a TOML file's path or a dict"):
        fibernet.run(42, tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists()


def test_load_of_an_empty_name_says_so():
    with pytest.raises(OutputError, match="expected a file name, got an empty one"):
        fibernet.load("")


def test_units_and_descriptions_cover_every_key(quickstart_h5):
    res = fibernet.load(quickstart_h5)
    assert list(res.units) == res.keys() == list(res.descriptions)
    assert res.units["time"] == "zeta n0/k_e" and res.units["step"] == ""
    assert res.units["sigma_c"] == "k_e/(n0 r0)"
