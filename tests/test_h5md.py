"""The output against H5MD 1.1 (tests/h5md_check.py), and MDAnalysis (its stock reader
and fibernet's) reading it."""

import shutil

import h5py
import numpy as np
import pytest

from h5md_check import check

# -- conformance -----------------------------------------------------------------


def test_quickstart_output_conforms_to_h5md(quickstart_h5):
    assert check(quickstart_h5) == []


def test_checker_reads_the_metadata_it_checks(quickstart_h5):
    # Guard against a checker that passes because it looks at nothing.
    with h5py.File(quickstart_h5, "r") as f:
        assert f["h5md"].attrs["version"].tolist() == [1, 1]
        assert {"author", "creator"} <= set(f["h5md"])
        nodes = f["particles/nodes"]
        assert {"box", "position", "id"} <= set(nodes)
        assert nodes["box/edges/step"] == nodes["position/step"]
        # a varying node count: frames padded, the ids' fill value marking the padding
        ids = nodes["id/value"]
        assert ids.fillvalue == -1 and (ids[()] == -1).any()
        assert ids.id.get_create_plist().fill_value_defined() == h5py.h5d.FILL_VALUE_USER_DEFINED


def test_a_file_with_nothing_written_yet_conforms(tmp_path):
    # what a run killed before its first sample leaves
    from fibernet.output import Writer

    path = tmp_path / "early.h5"
    Writer(
        path, config_toml="seed = 3\n", seed=3, versions={"fibernet": "0"}, creator_version="0"
    ).close(complete=False)
    assert check(path) == []


def _del_version(f):
    del f["h5md"].attrs["version"]


def _version_1_0(f):
    f["h5md"].attrs["version"] = np.array([1, 0], np.int32)


def _float_version(f):
    f["h5md"].attrs["version"] = np.array([1.0, 1.0])


def _vlen_author(f):
    f["h5md/author"].attrs["name"] = "someone"  # h5py writes str as variable-length


def _no_creator_version(f):
    del f["h5md/creator"].attrs["version"]


def _no_author(f):
    del f["h5md/author"]


def _value_longer_than_step(f):
    f["observables/sigma_c/value"].resize((f["observables/sigma_c/step"].shape[0] + 1,))


def _float_step(f):
    g = f["observables/Z_mean"]
    s = g["step"][()]
    del g["step"]
    g.create_dataset("step", data=s.astype(np.float64), maxshape=(None,))


def _time_decreasing(f):
    t = f["observables/sigma_c/time"]
    t[1] = -1.0


def _box_not_hard_linked(f):
    g = f["particles/nodes/box/edges"]
    s = g["step"][()]
    del g["step"]
    g.create_dataset("step", data=s, maxshape=(None,))


def _no_box(f):
    del f["particles/nodes/box"]


def _bad_boundary(f):
    f["particles/nodes/box"].attrs["boundary"] = np.array([b"periodic", b"open", b"none"], "S8")


def _dimension_2(f):
    f["particles/nodes/box"].attrs["dimension"] = np.int32(2)


def _ids_without_fill_value(f):
    g = f["particles/nodes/id"]
    v = g["value"][()]
    del g["value"]
    g.create_dataset("value", data=v, maxshape=(None, None))


def _value_without_step(f):
    del f["observables/nodes/step"]


def _value_fixed_length(f):
    g = f["observables/Z_mean"]
    v = g["value"][()]
    del g["value"]
    g["value"] = v


def _numeric_unit(f):
    f["observables/sigma_c/value"].attrs["unit"] = 3.0


BREAKAGES = [
    (_del_version, "/h5md: attribute 'version' missing"),
    (_version_1_0, "/h5md: version is (1, 0)"),
    (_float_version, "/h5md: attribute 'version' must be Integer[2]"),
    (_vlen_author, "/h5md/author: attribute 'name' must be a fixed-length string"),
    (_no_creator_version, "/h5md/creator: attribute 'version' missing"),
    (_no_author, "/h5md/author: required group missing"),
    (_value_longer_than_step, "/observables/sigma_c/value: first dimension"),
    (_float_step, "/observables/Z_mean/step: step must be of Integer type"),
    (_time_decreasing, "time values are not in increasing order"),
    (
        _box_not_hard_linked,
        "/particles/nodes/box/edges/step: a time-dependent box must share 'step'",
    ),
    (_no_box, "/particles/nodes/box: required group missing"),
    (_bad_boundary, "boundary value 'open'"),
    (_dimension_2, "/particles/nodes/box: attribute 'boundary' must have rank 1 and size D = 2"),
    (_ids_without_fill_value, "particle ids are not unique (no fill value"),
    (_value_without_step, "/observables/nodes: time-dependent element lacks the 'step' dataset"),
    (_value_fixed_length, "/observables/Z_mean/value: first dimension of value must be extendible"),
    (_numeric_unit, "/observables/sigma_c/value: attribute 'unit' must be a scalar string"),
]


@pytest.fixture(scope="module")
def broken_copy(quickstart_h5, tmp_path_factory):
    d = tmp_path_factory.mktemp("h5md_broken")

    def make(breakage):
        path = d / f"{breakage.__name__}.h5"
        shutil.copyfile(quickstart_h5, path)
        with h5py.File(path, "r+") as f:
            breakage(f)
        return path

    return make


@pytest.mark.parametrize(
    "breakage, expected", BREAKAGES, ids=[b.__name__.strip("_") for b, _ in BREAKAGES]
)
def test_checker_catches_a_broken_copy(broken_copy, breakage, expected):
    violations = check(broken_copy(breakage))
    assert any(expected in v for v in violations), violations


def _declare_units(f):
    m = f.create_group("h5md/modules/units")
    m.attrs["version"] = np.array([1, 0], np.int32)
    m.attrs["system"] = "SI"


def test_unit_attributes_have_the_units_module_type(broken_copy):
    # Declaring the units module makes the checker's rule for it apply: unit attributes
    # must then be variable-length ASCII strings. fibernet writes them so (MDAnalysis
    # looks them up as str; h5py reads fixed-length ones as bytes).
    with h5py.File(broken_copy(_declare_units), "r") as f:
        assert check(f) == []

    def _fixed_length_unit(f):
        _declare_units(f)
        f["observables/nodes/value"].attrs["unit"] = np.bytes_(b"1")

    violations = check(broken_copy(_fixed_length_unit))
    assert violations == [
        "/observables/nodes/value: with the units module, 'unit' must be a variable-length "
        "ASCII string"
    ]


def test_reduced_units_are_in_fibernet_unit_and_unit_only_where_parseable(quickstart_h5):
    # H5MD's `unit` only where a generic tool can parse it (the node trajectory's
    # stand-ins, and units H5MD spells as fibernet does); fibernet's own unit, reduced
    # or not, on every dataset that had one, as fixed-length text.
    from fibernet import vocabulary
    from fibernet.output.layout import FIBERNET_UNIT, H5MD_SPELLED, MDANALYSIS_STANDINS

    seen = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and (FIBERNET_UNIT in obj.attrs or "unit" in obj.attrs):
            mine = obj.attrs[FIBERNET_UNIT]
            assert isinstance(mine, bytes), name  # fixed-length: under the header checksum
            h5md = obj.attrs.get("unit")
            assert h5md is None or isinstance(h5md, str), name  # variable-length
            seen[name] = (mine.decode(), h5md)

    with h5py.File(quickstart_h5, "r") as f:
        f.visititems(visit)  # a hard-linked dataset once, under its first name
        for name in ("particles/nodes/position/time", "observables/sigma_c/time"):
            visit(name, f[name])
    nodes = "particles/nodes/"
    assert seen[nodes + "position/value"] == (vocabulary.LENGTH, "Angstrom")
    assert seen[nodes + "box/edges/value"] == (vocabulary.LENGTH, "Angstrom")
    assert seen[nodes + "position/time"] == (vocabulary.TIME, "ps")
    assert seen["observables/sigma_c/value"] == (vocabulary.STRESS, None)
    assert seen["observables/sigma_c/time"] == (vocabulary.TIME, None)
    assert seen["observables/wall_time/value"] == ("s", "s")
    assert seen["fibernet/snapshots/000/position"] == (vocabulary.LENGTH, None)
    for name, (mine, h5md) in seen.items():
        if name.startswith(nodes):
            assert h5md in (None, *MDANALYSIS_STANDINS.values()), name
        else:
            assert h5md == (mine if mine in H5MD_SPELLED else None), name


def test_a_node_id_names_one_slip_link_for_the_whole_run(quickstart_h5):
    # A slip-link joins the same two fibers all its life, so an id whose fiber pair
    # changes between snapshots has been given to another slip-link.
    from fibernet.output import read

    snaps = read(quickstart_h5)["snapshots"]
    pairs = {}
    for s in snaps:
        for i, fib in zip(s["node_id"].tolist(), np.sort(s["node_fibers"], axis=1).tolist()):
            assert pairs.setdefault(i, fib) == fib, f"node id {i} joins {pairs[i]}, later {fib}"


# -- MDAnalysis --------------------------------------------------------------------


def _n_atoms(path) -> int:
    with h5py.File(path, "r") as f:
        return f["particles/nodes/position/value"].shape[1]


@pytest.fixture(scope="module")
def mda():
    return pytest.importorskip("MDAnalysis")


def test_stock_mdanalysis_reader_reads_the_quickstart_output(mda, quickstart_h5):
    # MDAnalysis's own H5MDReader, default arguments (convert_units=True): positions,
    # box and time as fibernet's reader gives them (the stand-in units make its
    # conversion the identity).
    from MDAnalysis.coordinates.H5MD import H5MDReader

    from fibernet.output import read

    traj = read(quickstart_h5)["trajectory"]
    u = mda.Universe.empty(traj["position"].shape[1], trajectory=False)
    u.load_new(str(quickstart_h5), format="H5MD")
    assert type(u.trajectory) is H5MDReader
    assert u.trajectory.convert_units is True
    assert u.trajectory.units["length"] == "Angstrom" and u.trajectory.units["time"] == "ps"
    assert u.trajectory.n_frames == len(traj["step"]) >= 2
    for ts in u.trajectory:
        k = ts.frame
        present = traj["id"][k] != -1
        np.testing.assert_array_equal(
            ts.positions[present], traj["position"][k][present].astype(np.float32)
        )
        assert np.isnan(ts.positions[~present]).all()
        np.testing.assert_array_equal(
            ts.dimensions, np.r_[traj["edges"][k], 90, 90, 90].astype(np.float32)
        )
        assert ts.time == traj["time"][k] and ts.data["step"] == traj["step"][k]


def _as_written_before_fibernet_unit(f):
    # the reduced units themselves in `unit`, fixed-length; no fibernet_unit
    from fibernet.output.layout import FIBERNET_UNIT

    def visit(name, obj):
        if FIBERNET_UNIT in obj.attrs:
            unit = obj.attrs[FIBERNET_UNIT]
            del obj.attrs[FIBERNET_UNIT]
            obj.attrs["unit"] = np.array(unit, dtype=h5py.string_dtype("utf-8", max(1, len(unit))))

    f.visititems(visit)


def test_files_from_before_fibernet_unit_still_read(mda, broken_copy):
    import fibernet
    from fibernet.mdanalysis import FibernetH5MDReader

    path = broken_copy(_as_written_before_fibernet_unit)
    res = fibernet.load(path)
    assert res.units["sigma_c"] == "k_e/(n0 r0)" and res.units["edges"] == "r0"
    u = mda.Universe.empty(_n_atoms(path), trajectory=False)
    with pytest.raises(RuntimeError, match="not recognized"):
        u.load_new(str(path), format="H5MD")
    u.load_new(str(path), format=FibernetH5MDReader)
    assert u.trajectory.units["length"] == "Angstrom" and u.trajectory.units["time"] == "ps"
    u.trajectory[-1]
    assert u.trajectory.ts.time == res.trajectory["time"][-1]
    np.testing.assert_array_equal(
        u.trajectory.ts.dimensions[:3], res.trajectory["edges"][-1].astype(np.float32)
    )


@pytest.fixture(scope="module")
def universe(mda, quickstart_h5):
    from fibernet.mdanalysis import FibernetH5MDReader

    u = mda.Universe.empty(_n_atoms(quickstart_h5), trajectory=False)
    u.load_new(str(quickstart_h5), format=FibernetH5MDReader)
    return u


def test_mdanalysis_reads_the_node_trajectory(universe, quickstart_h5):
    with h5py.File(quickstart_h5, "r") as f:
        nodes = f["particles/nodes"]
        step, time = nodes["position/step"][()], nodes["position/time"][()]
        pos, ids, edges = nodes["position/value"], nodes["id/value"], nodes["box/edges/value"][()]
        obs_step = f["observables/sigma_c/step"][()]
        sigma = f["observables/sigma_c/value"][()]
        assert universe.trajectory.n_frames == len(step) == pos.shape[0]
        assert universe.atoms.n_atoms == pos.shape[1]
        # the stand-in units: converted by the identity, numbers as stored
        assert universe.trajectory.units == {
            "time": "ps",
            "length": "Angstrom",
            "velocity": None,
            "force": None,
        }
        for ts in universe.trajectory:
            k = ts.frame
            present = ids[k] != -1
            want = pos[k]
            # MDAnalysis keeps positions as float32; absent nodes stay NaN
            np.testing.assert_array_equal(ts.positions[present], want[present].astype(np.float32))
            assert np.isnan(ts.positions[~present]).all() and np.isnan(want[~present]).all()
            np.testing.assert_array_equal(
                ts.dimensions, np.r_[edges[k], 90, 90, 90].astype(np.float32)
            )
            assert ts.time == time[k]
            assert ts.data["step"] == step[k]
            np.testing.assert_array_equal(ts.data["id"], ids[k])
            # observables: the sample at this frame's step, or none
            j = np.flatnonzero(obs_step == step[k])
            if j.size:
                assert ts.data["sigma_c"] == sigma[j[0]]
            else:
                assert "sigma_c" not in ts.data
        assert sum("sigma_c" in ts.data for ts in universe.trajectory) >= 2  # relaxed and final


def test_fibernet_reader_is_the_stock_one_plus_observables(mda, universe, quickstart_h5):
    # by its old name, fibernet.api's alias of fibernet.mdanalysis.FibernetH5MDReader
    from MDAnalysis.coordinates.H5MD import H5MDReader

    from fibernet import mdanalysis
    from fibernet.api import FibernetH5MDReader

    assert FibernetH5MDReader is mdanalysis.FibernetH5MDReader
    assert issubclass(FibernetH5MDReader, H5MDReader)
    stock = mda.Universe.empty(_n_atoms(quickstart_h5), trajectory=False)
    stock.load_new(str(quickstart_h5), format="H5MD")
    for ts, ref in zip(universe.trajectory, stock.trajectory):
        np.testing.assert_array_equal(ts.positions, ref.positions)
        np.testing.assert_array_equal(ts.dimensions, ref.dimensions)
        assert ts.time == ref.time


@pytest.mark.filterwarnings("ignore:Reader has no dt information")  # one frame yet
def test_fibernet_reader_reads_a_run_still_being_written(mda, tmp_path):
    """Run.universe() of a running file failed on HDF5's file lock (the writer holds
    it), with MDAnalysis's noise after the error; fibernet.load read the same file
    (trial). The reader now opens it as fibernet.load does, and still pickles."""
    import pickle

    import fibernet
    from helpers import TINY, paused_process, write

    out = tmp_path / "live.h5"
    proc, marker = paused_process(["run", write(tmp_path / "t.toml", TINY), "-o", out],
                                  tmp_path, "compress")  # fmt: skip
    try:
        res = fibernet.load(out)
        assert not res.complete and len(res.trajectory["step"]) >= 1
        u = res.universe()
        assert u.trajectory.n_frames == len(res.trajectory["step"])
        u.trajectory[0]
        np.testing.assert_array_equal(u.trajectory.ts.data["id"], res.trajectory["id"][0])
        assert pickle.loads(pickle.dumps(u.trajectory)).n_frames == u.trajectory.n_frames
        u.trajectory.close()
    finally:
        marker.unlink()
        proc.communicate(timeout=120)
    assert proc.returncode == 0
