"""Tests of fibernet.output: H5MD layout, round trips, crash safety, damaged files."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from fibernet import vocabulary
from fibernet.output import OBSERVABLES, OutputError, is_complete, observable_attrs, read
from helpers import REPO, make_writer, sample_values, snapshot_arrays, write_snapshot


def text(attr) -> str:
    """A string attribute as str (the writer stores fixed-length UTF-8, read back as bytes)."""
    return attr.decode("utf-8") if isinstance(attr, bytes) else str(attr)


# -- round trips -----------------------------------------------------------


def test_samples_round_trip(tmp_path):
    path = tmp_path / "run.h5"
    with make_writer(path) as w:
        for i in range(5):
            w.append_sample(100 * i, 0.25 * i, sample_values(i))
    data = read(path)
    assert data["complete"] is True
    assert set(data["observables"]) == set(sample_values(0))
    for name, obs in data["observables"].items():
        np.testing.assert_array_equal(obs["step"], 100 * np.arange(5))
        np.testing.assert_array_equal(obs["time"], 0.25 * np.arange(5))
        expected = np.array([sample_values(i)[name] for i in range(5)])
        assert obs["value"].shape == expected.shape
        np.testing.assert_array_equal(obs["value"], expected)
    assert data["observables"]["nodes"]["value"].dtype == np.int64
    assert data["observables"]["stress"]["value"].dtype == np.float64
    assert data["config_toml"] == "[box]\nL = 10.0\n"
    assert data["seed"] == 1234
    assert data["versions"]["fibernet"] == "0.1.0"


def test_observable_units_and_shared_step(tmp_path):
    path = tmp_path / "run.h5"
    with make_writer(path) as w:
        vals = sample_values(1)
        vals["my_extra"] = 7.0
        w.append_sample(0, 0.0, vals)
    with h5py.File(path, "r") as f:
        for name, known in OBSERVABLES.items():
            value = f[f"observables/{name}/value"]
            assert text(value.attrs["fibernet_unit"]) == known.unit
            assert text(value.attrs["description"]) == known.description
        extra = f["observables/my_extra/value"].attrs
        assert text(extra["fibernet_unit"]) == "" and "unit" not in extra
        stress = f["observables/stress/value"].attrs
        assert text(stress["fibernet_unit"]) == vocabulary.STRESS
        # a reduced unit is no H5MD unit string: no H5MD `unit`; seconds and 1 are
        assert "unit" not in stress
        assert f["observables/wall_time/value"].attrs["unit"] == "s"
        assert f["observables/nodes/value"].attrs["unit"] == "1"
        # One step/time pair, hard-linked into every observable.
        steps = [f[f"observables/{n}/step"] for n in f["observables"]]
        assert all(s == steps[0] for s in steps)
        time = f["observables/dt/time"].attrs
        assert text(time["fibernet_unit"]) == vocabulary.TIME and "unit" not in time
    units, _ = observable_attrs(path, ["stress", "my_extra", "wall_time"])
    assert units == {"stress": vocabulary.STRESS, "my_extra": "", "wall_time": "s"}


def test_sample_keys_and_shapes_must_match(tmp_path):
    with make_writer(tmp_path / "run.h5") as w:
        w.append_sample(0, 0.0, {"nodes": 3, "Z_hist": np.zeros(4)})
        with pytest.raises(OutputError, match="missing Z_hist"):
            w.append_sample(1, 0.1, {"nodes": 3})
        with pytest.raises(OutputError, match="unexpected dt"):
            w.append_sample(1, 0.1, {"nodes": 3, "Z_hist": np.zeros(4), "dt": 0.1})
        with pytest.raises(OutputError, match="shape"):
            w.append_sample(1, 0.1, {"nodes": 3, "Z_hist": np.zeros(5)})
        w.append_sample(1, 0.1, {"nodes": 4, "Z_hist": np.ones(4)})
    obs = read(tmp_path / "run.h5")["observables"]
    np.testing.assert_array_equal(obs["nodes"]["value"], [3, 4])
    np.testing.assert_array_equal(obs["nodes"]["step"], [0, 1])


def test_snapshots_round_trip_with_variable_node_count(tmp_path):
    path = tmp_path / "run.h5"
    rng = np.random.default_rng(0)
    # 1500 nodes crosses the 1024-node chunk boundary of the trajectory.
    counts = [5, 3, 1500, 2, 0]
    snaps = [snapshot_arrays(n, rng) for n in counts]
    with make_writer(path) as w:
        for k, arrays in enumerate(snaps):
            write_snapshot(w, k, arrays, label="final" if k == len(snaps) - 1 else None)
    data = read(path)
    assert len(data["snapshots"]) == len(counts)
    for k, (got, want) in enumerate(zip(data["snapshots"], snaps)):
        assert got["index"] == k
        assert got["step"] == 10 * k
        assert got["time"] == pytest.approx(0.5 * k)
        assert got["d_over_d0"] == pytest.approx(1.0 - 0.1 * k)
        assert got["stage"] == 1
        for name, arr in want.items():
            assert got[name].shape == arr.shape, name
            np.testing.assert_array_equal(got[name], arr, err_msg=name)
        assert got["strand_image"].dtype == np.int32
        assert got["node_id"].dtype == np.int64
    assert data["snapshots"][-1]["label"] == "final"
    assert data["snapshots"][0]["label"] == "d=1.00"

    traj = data["trajectory"]
    n_max = max(counts)
    assert traj["position"].shape == (len(counts), n_max, 3)
    assert traj["id"].shape == (len(counts), n_max)
    np.testing.assert_array_equal(traj["step"], 10 * np.arange(len(counts)))
    for k, (n, arrays) in enumerate(zip(counts, snaps)):
        np.testing.assert_array_equal(traj["position"][k, :n], arrays["position"])
        np.testing.assert_array_equal(traj["id"][k, :n], arrays["node_id"])
        # Frames written before the widest one are padded too.
        assert np.isnan(traj["position"][k, n:]).all()
        assert (traj["id"][k, n:] == -1).all()
        np.testing.assert_array_equal(traj["edges"][k], arrays["edges"])

    with h5py.File(path, "r") as f:
        pos = f["particles/nodes/position/value"]
        assert pos.maxshape == (None, None, 3)
        assert pos.chunks is not None
        # r0 for fibernet; for MDAnalysis's stock reader, its identity stand-in
        assert text(pos.attrs["fibernet_unit"]) == "r0" and pos.attrs["unit"] == "Angstrom"
        assert np.isnan(pos.fillvalue)
        assert f["particles/nodes/id/value"].fillvalue == -1
        assert f["particles/nodes/id/value"].maxshape == (None, None)
        assert f["particles/nodes/box/edges/value"].shape == (len(counts), 3)
        # Box, position and id share one step/time pair.
        assert f["particles/nodes/position/step"] == f["particles/nodes/box/edges/step"]
        assert f["particles/nodes/id/time"] == f["particles/nodes/box/edges/time"]
        assert sorted(f["fibernet/snapshots"]) == ["000", "001", "002", "003", "004"]


def test_snapshot_shape_errors(tmp_path):
    rng = np.random.default_rng(1)
    with make_writer(tmp_path / "run.h5") as w:
        bad = snapshot_arrays(4, rng)
        bad["position"] = bad["position"][:3]
        with pytest.raises(OutputError, match="disagree on N"):
            write_snapshot(w, 0, bad)
        bad = snapshot_arrays(4, rng)
        bad["strand_image"] = np.zeros((5, 2), dtype=np.int32)
        with pytest.raises(OutputError, match="strand_image"):
            write_snapshot(w, 0, bad)
        bad = snapshot_arrays(4, rng)
        bad["node_id"] = bad["node_id"].astype(float)
        with pytest.raises(OutputError, match="integer"):
            write_snapshot(w, 0, bad)
        write_snapshot(w, 0, snapshot_arrays(4, rng))
    assert [s["index"] for s in read(tmp_path / "run.h5")["snapshots"]] == [0]


def test_set_attr_round_trip(tmp_path):
    path = tmp_path / "run.h5"
    with make_writer(path) as w:
        w.set_attr("relaxed", {"energy": 1.5, "nodes": 12})
        w.set_attr("note", "hello")
        w.set_attr("n_relax_steps", 1000)
        w.set_attr("zs", [1.0, 2.0])
        with pytest.raises(OutputError, match="reserved"):
            w.set_attr("complete", True)
    attrs = read(path)["attrs"]
    assert attrs["relaxed"] == {"energy": 1.5, "nodes": 12}
    assert attrs["note"] == "hello"
    assert attrs["n_relax_steps"] == 1000
    np.testing.assert_array_equal(attrs["zs"], [1.0, 2.0])
    assert attrs["format_version"] == 1
    assert "_json_attrs" not in attrs


def test_seed_beyond_int64_is_kept_exact(tmp_path):
    seed = 2**100 + 3
    with make_writer(tmp_path / "run.h5", seed=seed):
        pass
    assert read(tmp_path / "run.h5")["seed"] == seed


def test_command_is_stored(tmp_path):
    with make_writer(tmp_path / "run.h5", command="fibernet run cfg.toml"):
        pass
    assert read(tmp_path / "run.h5")["command"] == "fibernet run cfg.toml"


# -- creating files --------------------------------------------------------


def test_refuses_existing_file_unless_overwrite(tmp_path):
    path = tmp_path / "run.h5"
    path.write_bytes(b"old contents")
    with pytest.raises(OutputError, match="exists; use --overwrite") as info:
        make_writer(path)
    assert str(path) in str(info.value)
    assert path.read_bytes() == b"old contents"
    with make_writer(path, overwrite=True) as w:
        w.append_sample(0, 0.0, {"nodes": 1})
    assert is_complete(path)


def test_missing_directory_is_refused(tmp_path):
    path = tmp_path / "no" / "such" / "dir" / "run.h5"
    with pytest.raises(OutputError, match="does not exist"):
        make_writer(path)
    assert not path.parent.exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write to read-only directories")
def test_unwritable_directory_is_refused(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    try:
        with pytest.raises(OutputError, match="not writable"):
            make_writer(d / "run.h5")
    finally:
        d.chmod(0o700)


def test_writer_closed_refuses_writes(tmp_path):
    w = make_writer(tmp_path / "run.h5")
    w.close()
    w.close()
    assert w.closed
    with pytest.raises(OutputError, match="closed"):
        w.append_sample(0, 0.0, {"nodes": 1})


# -- completeness and crashes ----------------------------------------------


def test_complete_flag_false_until_close(tmp_path):
    path = tmp_path / "run.h5"
    w = make_writer(path)
    w.append_sample(0, 0.0, sample_values(0))
    assert not is_complete(path)
    data = read(path)  # readable while the writer still holds it
    assert data["complete"] is False
    assert data["observables"]["nodes"]["value"].tolist() == [50]
    w.append_sample(1, 0.1, sample_values(1))
    assert read(path)["observables"]["nodes"]["value"].tolist() == [50, 51]
    w.close()
    assert is_complete(path)
    assert read(path)["complete"] is True


def test_other_process_reads_running_file(tmp_path):
    path = tmp_path / "live.h5"
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(REPO)!r})
        from fibernet.output import read, is_complete
        d = read({str(path)!r})
        print(d["complete"], is_complete({str(path)!r}), d["observables"]["nodes"]["value"].tolist())
        """
    )
    with make_writer(path) as w:
        w.append_sample(0, 0.0, sample_values(0))
        w.append_sample(1, 0.1, sample_values(1))
        out = subprocess.run(
            [sys.executable, "-c", script], check=True, capture_output=True, text=True, timeout=120
        ).stdout
    assert out.split() == ["False", "False", "[50,", "51]"]


def test_exception_in_context_leaves_file_incomplete(tmp_path):
    path = tmp_path / "run.h5"
    with pytest.raises(RuntimeError):
        with make_writer(path) as w:
            w.append_sample(0, 0.0, {"nodes": 1})
            raise RuntimeError("simulation blew up")
    assert not is_complete(path)
    data = read(path)
    assert data["complete"] is False
    assert data["observables"]["nodes"]["value"].tolist() == [1]


def test_crash_without_close_leaves_readable_file(tmp_path):
    path = tmp_path / "crash.h5"
    script = textwrap.dedent(
        f"""
        import os, sys
        import numpy as np
        sys.path.insert(0, {str(REPO)!r})
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from helpers import make_writer, sample_values, snapshot_arrays, write_snapshot
        w = make_writer({str(path)!r})
        rng = np.random.default_rng(5)
        for i in range(3):
            w.append_sample(i, 0.1 * i, sample_values(i))
        write_snapshot(w, 0, snapshot_arrays(7, rng))
        write_snapshot(w, 1, snapshot_arrays(9, rng))
        os._exit(0)  # no close, no atexit handlers: as after a crash
        """
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    subprocess.run([sys.executable, "-c", script], check=True, env=env, timeout=120)
    assert not is_complete(path)
    data = read(path)
    assert data["complete"] is False
    assert data["observables"]["nodes"]["value"].tolist() == [50, 51, 52]
    assert len(data["snapshots"]) == 2
    rng = np.random.default_rng(5)
    for snap, want in zip(data["snapshots"], [snapshot_arrays(7, rng), snapshot_arrays(9, rng)]):
        np.testing.assert_array_equal(snap["position"], want["position"])
    assert data["trajectory"]["position"].shape == (2, 9, 3)


# -- damaged and foreign files ---------------------------------------------


def assert_rejected(path):
    with pytest.raises(OutputError) as info:
        read(path)
    message = str(info.value)
    assert str(path) in message
    assert "\n" not in message
    assert info.value.__cause__ is None
    assert is_complete(path) is False


def test_missing_file(tmp_path):
    assert_rejected(tmp_path / "nothing.h5")


def test_random_bytes_file(tmp_path):
    path = tmp_path / "noise.h5"
    path.write_bytes(np.random.default_rng(2).bytes(4096))
    assert_rejected(path)


def test_empty_file(tmp_path):
    path = tmp_path / "empty.h5"
    path.write_bytes(b"")
    assert_rejected(path)


def test_plain_hdf5_file_is_not_fibernet(tmp_path):
    path = tmp_path / "plain.h5"
    with h5py.File(path, "w") as f:
        f["x"] = np.arange(3)
        f.create_group("h5md").attrs["version"] = [1, 1]
    assert_rejected(path)
    with h5py.File(path, "a") as f:
        f.create_group("fibernet")  # no format_version
    assert_rejected(path)


def test_truncated_files(tmp_path):
    full = tmp_path / "full.h5"
    rng = np.random.default_rng(3)
    with make_writer(full) as w:
        for i in range(4):
            w.append_sample(i, 0.1 * i, sample_values(i))
        write_snapshot(w, 0, snapshot_arrays(30, rng))
    blob = full.read_bytes()
    assert read(full)["complete"]
    for cut in sorted(
        {4, 8, 64, 512, 2048, len(blob) // 3, len(blob) // 2, len(blob) - 100, len(blob) - 1}
    ):
        path = tmp_path / f"cut_{cut}.h5"
        path.write_bytes(blob[:cut])
        assert_rejected(path)


# -- H5MD conformance --------------------------------------------------------


def test_h5md_required_attributes(tmp_path):
    path = tmp_path / "run.h5"
    rng = np.random.default_rng(4)
    with make_writer(path, author="A. Tester") as w:
        w.append_sample(0, 0.0, sample_values(0))
        write_snapshot(w, 0, snapshot_arrays(3, rng))
    with h5py.File(path, "r") as f:
        h5md = f["h5md"]
        np.testing.assert_array_equal(h5md.attrs["version"], [1, 1])
        assert h5md.attrs["version"].dtype.kind == "i"
        assert text(h5md["author"].attrs["name"]) == "A. Tester"
        assert text(h5md["creator"].attrs["name"]) == "fibernet"
        assert text(h5md["creator"].attrs["version"]) == "0.1.0"
        box = f["particles/nodes/box"]
        assert box.attrs["dimension"] == 3
        boundary = box.attrs["boundary"]
        assert [b.decode() for b in boundary] == ["periodic"] * 3
        # Fixed-length strings, as H5MD requires for boundary.
        tid = box.attrs.get_id("boundary").get_type()
        assert isinstance(tid, h5py.h5t.TypeStringID) and not tid.is_variable_str()
        for elem in (
            "particles/nodes/position",
            "particles/nodes/id",
            "particles/nodes/box/edges",
            "observables/stress",
        ):
            g = f[elem]
            assert g["step"].dtype == np.int64
            assert g["time"].dtype == np.float64
            assert g["step"].shape[0] == g["time"].shape[0] == g["value"].shape[0]
        assert f["fibernet"].attrs["format_version"] == 1
        assert bool(f["fibernet"].attrs["complete"]) is True
        params = f["parameters"].attrs
        assert params["seed"] == 1234
        assert "numpy" in text(params["versions"])
        assert text(params["config_toml"]).startswith("[box]")
    # Fresh file before any sample: still H5MD-shaped and marked incomplete.
    early = tmp_path / "early.h5"
    w = make_writer(early)
    with h5py.File(early, "r") as f:  # second handle in the writing process
        assert "h5md" in f and "particles/nodes/box/edges/value" in f
        assert bool(f["fibernet"].attrs["complete"]) is False
    w.close()


def test_docs_output_md_tables_are_generated():
    """docs/output.md's units and observables tables are the registry's (vocabulary)."""
    page = (REPO / "docs" / "output.md").read_text(encoding="utf-8")
    for name, block in vocabulary.markdown().items():
        assert f"do not edit by hand -->\n{block}\n<!-- end of {name} -->" in page, (
            f"docs/output.md: table {name} is stale; regenerate with: "
            f"python -m fibernet.vocabulary docs/output.md"
        )
    assert vocabulary.regenerate(page) == page


def test_a_checkpoint_carries_the_snapshots_as_the_file_holds_them(tmp_path):
    """Checkpoints read the snapshots back from the output when they are written
    (Writer.stored_snapshot), instead of a copy of each held in memory: what they carry
    is what was written, and a snapshot that no longer matches its CRC fails the
    checkpoint with the previous one kept and no half-written file left."""
    from fibernet import checkpoint

    rng = np.random.default_rng(7)
    given = [snapshot_arrays(n, rng) for n in (5, 8)]
    ck = tmp_path / "r.h5.ckpt"
    base = dict(config_toml="", run_id="x", data_file="r.h5", where="")
    with make_writer(str(tmp_path / "r.h5")) as w:
        for k, arrays in enumerate(given):
            write_snapshot(w, k, arrays, label="relaxed" if k == 0 else None)
        snaps = [w.stored_snapshot(k) for k in range(2)]
        checkpoint.save(ck, *checkpoint.pack(base, ({}, {}), [], snaps))
        back = checkpoint.load(ck).snapshots()
        for k, arrays in enumerate(given):
            assert back[k]["label"] == ("relaxed" if k == 0 else "d=0.90")
            assert back[k]["step"] == 10 * k and back[k]["time"] == 0.5 * k
            for name, a in arrays.items():
                assert np.array_equal(back[k][name], a), name
        before = ck.read_bytes()
        # the file's data changed under the run (its CRC attribute did not)
        w._file["fibernet/snapshots/001/position"][0, 0] += 1.0
        with pytest.raises(OutputError, match="001/position does not match its checksum"):
            checkpoint.save(ck, *checkpoint.pack(base, ({}, {}), [], snaps))
    assert ck.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5", "r.h5.ckpt"]
