"""Tests of `fibernet export --format gsd` (fibernet.export.export_gsd): the network
snapshots as a HOOMD-schema GSD file for OVITO.

A small run is made once for the module; its GSD export is read back with the gsd
package's own reader and with OVITO's (``ovito.io.import_file``), and compared with
the snapshot arrays through :class:`fibernet.Snapshot` (positions, strands, images).
A hand-made file with strands longer than half a box edge checks that OVITO draws
every bond as the true strand, although it gives bonds the minimum image.
"""

from __future__ import annotations

import os
import shutil
import signal
import sys

import numpy as np
import pytest

import fibernet
from fibernet.api import fiber_order
from fibernet.export import GSD_TYPES, ExportError, export_gsd
from fibernet.runner import run
from helpers import (
    assert_user_error,
    invoke,
    lines_of,
    make_writer,
    paused_process,
    small_config,
)

gsd_hoomd = pytest.importorskip("gsd.hoomd", reason="the gsd export needs the gsd package")


def _ovito():
    return pytest.importorskip(
        "ovito.io", reason="OVITO's Python module (pip install ovito) is not installed"
    )


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A small compressed run, exported once through the CLI."""
    d = tmp_path_factory.mktemp("gsd")
    src = d / "small.h5"
    run(small_config(compress__d_final=0.7), src)
    r = invoke("export", src, "--format", "gsd")
    assert r.exit_code == 0, r.output
    return {"src": src, "gsd": d / "small.gsd", "run": fibernet.load(src)}


def expected_chains(snap):
    """Per fiber with a strand, in fiber order: (fiber, node ids, unwrapped points), the
    points as positions[a] + the cumulative true strand vectors along the fiber, and
    the strand rows in order."""
    ab = snap.strands
    order = fiber_order(snap.fiber, ab[:, 0], ab[:, 1])
    vec = snap.strand_vectors()
    out = []
    for f in np.unique(snap.fiber):
        rows = order[np.asarray(snap.fiber)[order] == f]
        a0 = ab[rows[0], 0]
        pts = snap.positions[a0] + np.vstack([np.zeros(3), np.cumsum(vec[rows], axis=0)])
        ids = np.r_[snap.node_id[a0], snap.node_id[ab[rows, 1]]]
        out.append((int(f), ids, pts, rows))
    return out


def end_ids(snap) -> set[int]:
    """Slip-links that are the first or last of at least one of their fibers."""
    ends = set()
    for _, ids, _, _ in expected_chains(snap):
        ends.update((int(ids[0]), int(ids[-1])))
    single = np.flatnonzero(np.asarray(snap.fiber_Z) == 1)
    nf = np.asarray(snap.node_fibers)
    ends.update(int(i) for i in snap.node_id[np.isin(nf, single).any(axis=1)])
    return ends


def tolerance(frame) -> float:
    # gsd >= 5 writes double precision; gsd 4 (Python 3.10) float32
    return 1e-12 if frame.particles.position.dtype == np.float64 else 1e-5


# -- the gsd reader -----------------------------------------------------------------


def test_gsd_reader_round_trips_every_snapshot(exported):
    snaps = exported["run"].snapshots
    assert len(snaps) >= 3
    with gsd_hoomd.open(exported["gsd"]) as traj:
        assert len(traj) == len(snaps)
        for frame, snap in zip(traj, snaps):
            chains = expected_chains(snap)
            m = snap.n_strands
            assert frame.particles.N == m + len(chains)  # one copy per fiber of each link
            assert frame.bonds.N == m and frame.bonds.types == ["strand"]
            assert frame.particles.types == list(GSD_TYPES)
            assert int(frame.configuration.step) == snap.step
            np.testing.assert_allclose(frame.configuration.box[:3], snap.edges, rtol=1e-6)
            np.testing.assert_array_equal(frame.configuration.box[3:], 0)
            log = frame.log
            np.testing.assert_array_equal(log["fibernet/edges"], snap.edges)
            assert log["fibernet/d_over_d0"][0] == snap.d_over_d0
            assert log["fibernet/time"][0] == snap.time
            assert log["fibernet/snapshot"][0] == snap.index

            # positions: HOOMD's box is centred on the origin, fibernet's has a corner there
            pos = frame.particles.position + snap.edges / 2
            tol = tolerance(frame) * max(1.0, float(np.abs(pos).max()))
            node_id, fiber = log["particles/node_id"], log["particles/fiber"]
            start = 0
            for f, ids, pts, _ in chains:
                sl = slice(start, start + len(ids))
                np.testing.assert_allclose(pos[sl], pts, rtol=0, atol=tol)
                np.testing.assert_array_equal(node_id[sl], ids)
                np.testing.assert_array_equal(fiber[sl], f)
                start += len(ids)
            assert start == frame.particles.N

            # bonds: consecutive copies along one fiber, one per strand, with its n
            g = frame.bonds.group.astype(np.int64)
            np.testing.assert_array_equal(g[:, 1], g[:, 0] + 1)
            np.testing.assert_array_equal(fiber[g[:, 0]], fiber[g[:, 1]])
            strand = log["bonds/strand"]
            rows = np.concatenate([c[3] for c in chains]) if chains else np.zeros(0, int)
            np.testing.assert_array_equal(strand, rows)
            np.testing.assert_array_equal(np.sort(strand), np.arange(m))
            np.testing.assert_array_equal(log["bonds/n"], snap.n[strand])
            np.testing.assert_array_equal(log["bonds/fiber"], snap.fiber[strand])
            np.testing.assert_array_equal(node_id[g], snap.strand_nodes[strand])
            # every bond is its strand's true vector
            np.testing.assert_allclose(
                pos[g[:, 1]] - pos[g[:, 0]], snap.strand_vectors()[strand], rtol=0, atol=2 * tol
            )
            np.testing.assert_array_equal(log["bonds/Periodic Image"], 0)

            # types: end_link where the slip-link ends one of its fibers
            ends = end_ids(snap)
            np.testing.assert_array_equal(frame.particles.typeid, [int(i) in ends for i in node_id])
            assert 0 < frame.particles.typeid.sum() < frame.particles.N


def test_export_leaves_no_temporary_files(exported):
    assert [p.name for p in exported["gsd"].parent.iterdir() if ".tmp-" in p.name] == []


# -- OVITO --------------------------------------------------------------------------


def ovito_bond_vectors(data) -> np.ndarray:
    """(M, 3) the bond vectors OVITO draws: r_b - r_a + its periodic image times the cell."""
    pos = np.asarray(data.particles.positions)
    bonds = data.particles.bonds
    top = np.asarray(bonds.topology)
    image = np.asarray(bonds.pbc_vectors)
    return pos[top[:, 1]] - pos[top[:, 0]] + image @ np.asarray(data.cell)[:3, :3].T


def test_ovito_opens_every_frame(exported):
    ovito_io = _ovito()
    snaps = exported["run"].snapshots
    pipeline = ovito_io.import_file(str(exported["gsd"]))
    assert pipeline.num_frames == len(snaps)
    for k, snap in enumerate(snaps):
        data = pipeline.compute(k)
        chains = expected_chains(snap)
        assert data.particles.count == snap.n_strands + len(chains)
        assert data.particles.bonds.count == snap.n_strands
        assert [t.name for t in data.particles.particle_types.types] == list(GSD_TYPES)
        strand = np.asarray(data.particles.bonds["strand"])
        np.testing.assert_array_equal(np.asarray(data.particles.bonds["n"]), snap.n[strand])
        np.testing.assert_allclose(np.diag(np.asarray(data.cell)[:3, :3]), snap.edges, rtol=1e-6)
        np.testing.assert_allclose(
            ovito_bond_vectors(data), snap.strand_vectors()[strand], rtol=0, atol=1e-5
        )
        assert data.attributes["fibernet/d_over_d0"] == pytest.approx(snap.d_over_d0)


def long_strands(box=4.0) -> dict:
    """Snapshot arrays: two fibers over three slip-links, with strands of length 3 and
    2.8 in a box of 4, longer than half its edge, where the minimum image folds them."""
    return dict(
        edges=np.full(3, box),
        node_id=np.array([10, 11, 12]),
        position=np.array([[0.5, 1.0, 1.0], [3.5, 1.0, 1.2], [0.7, 1.2, 1.1]]),
        node_fibers=np.array([[0, 1], [0, 1], [0, 1]]),
        strand_nodes=np.array([[10, 11], [11, 12], [12, 11], [11, 10]]),
        strand_n=np.array([2.9, 1.3, 2.7, 1.1]),
        strand_fiber=np.array([0, 0, 1, 1]),
        strand_image=np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0]], dtype=np.int32),
        end_n=np.full((2, 2), 0.5),
        fiber_Z=np.array([3, 3]),
    )


def no_strands(box=4.0) -> dict:
    """Snapshot arrays: one slip-link joining two fibers of one slip-link each."""
    return dict(
        edges=np.full(3, box),
        node_id=np.array([5]),
        position=np.array([[1.0, 2.0, 3.0]]),
        node_fibers=np.array([[0, 1]]),
        strand_nodes=np.zeros((0, 2), np.int64),
        strand_n=np.zeros(0),
        strand_fiber=np.zeros(0, np.int64),
        strand_image=np.zeros((0, 3), np.int32),
        end_n=np.full((2, 2), 0.5),
        fiber_Z=np.array([1, 1]),
    )


def file_of(path, *snapshots):
    w = make_writer(path)
    w.append_sample(0, 0.0, {"stage": 0})
    for k, arrays in enumerate(snapshots):
        w.write_snapshot(k, float(k), d_over_d0=1.0, stage=0, label=f"s{k}", **arrays)
    w.close(complete=True)
    return path


def test_ovito_draws_strands_longer_than_half_the_box(tmp_path):
    ovito_io = _ovito()
    from ovito.modifiers import WrapPeriodicImagesModifier

    src = file_of(tmp_path / "long.h5", long_strands())
    out, frames = export_gsd(src, tmp_path / "long.gsd")
    snap = fibernet.load(src).snapshots[0]
    true = snap.strand_vectors()
    assert np.abs(true).max() > snap.edges[0] / 2  # what the minimum image gets wrong
    pipeline = ovito_io.import_file(out)
    data = pipeline.compute()
    strand = np.asarray(data.particles.bonds["strand"])
    np.testing.assert_allclose(ovito_bond_vectors(data), true[strand], atol=1e-6)
    # and after OVITO folds the particles into the box, the bonds still are the strands
    pipeline.modifiers.append(WrapPeriodicImagesModifier())
    data = pipeline.compute()
    assert np.all(np.abs(np.asarray(data.particles.positions)) <= snap.edges / 2 + 1e-9)
    np.testing.assert_allclose(ovito_bond_vectors(data), true[strand], atol=1e-6)


def test_a_snapshot_without_strands_is_an_empty_frame(tmp_path):
    """Readers take a chunk missing from a frame from frame 0: every chunk is in every
    frame, with zero rows where the frame has none."""
    src = file_of(tmp_path / "three.h5", long_strands(), no_strands(), long_strands())
    out, frames = export_gsd(src, tmp_path / "three.gsd")
    assert frames == 3
    with gsd_hoomd.open(out) as traj:
        assert [(int(f.particles.N), int(f.bonds.N)) for f in traj] == [(6, 4), (0, 0), (6, 4)]
        assert len(traj[1].log["bonds/n"]) == 0 and len(traj[1].log["particles/node_id"]) == 0
    pipeline = _ovito().import_file(out)
    assert [pipeline.compute(k).particles.count for k in range(3)] == [6, 0, 6]


# -- command line -------------------------------------------------------------------


def test_refuses_to_overwrite_then_overwrites(exported, tmp_path):
    target = tmp_path / "mine.gsd"
    target.write_text("mine\n")
    r = invoke("export", exported["src"], "--format", "gsd", "-o", target)
    assert_user_error(r, str(target), "--overwrite")
    assert target.read_text() == "mine\n"
    r = invoke("export", exported["src"], "--format", "gsd", "-o", target, "--overwrite")
    assert r.exit_code == 0, r.output
    with gsd_hoomd.open(target) as traj:
        assert len(traj) == len(exported["run"].snapshots)


def test_bad_inputs_are_one_line_exit_2(exported, tmp_path):
    assert_user_error(
        invoke("export", exported["src"], "--format", "gsd", "-o", tmp_path / "x.h5"), ".gsd"
    )
    missing = tmp_path / "nope.h5"
    assert_user_error(invoke("export", missing, "--format", "gsd"), str(missing))
    early = file_of(tmp_path / "early.h5")  # stopped before its first snapshot
    assert_user_error(invoke("export", early, "--format", "gsd"), "no network snapshots")
    assert not (tmp_path / "early.gsd").exists()
    r = invoke("export", exported["src"], "--format", "gsd", "-o", tmp_path)
    assert r.exit_code == 0 and (tmp_path / "small.gsd").is_file()


def test_snapshot_option_exports_the_named_frames_as_the_full_export_has_them(exported, tmp_path):
    # there was no way to export one snapshot (trial): --snapshot, by label or index
    labels = exported["run"].snapshots.labels()
    out = tmp_path / "sub.gsd"
    r = invoke("export", exported["src"], "--format", "gsd", "-o", out,
               "--snapshot", "-1", "--snapshot", labels[0])  # fmt: skip
    assert r.exit_code == 0, r.output
    with gsd_hoomd.open(exported["gsd"]) as full, gsd_hoomd.open(out) as sub:
        assert len(sub) == 2  # in file order, whatever the order asked
        for frame, k in zip(sub, (0, len(full) - 1)):
            want = full[k]
            assert frame.log["fibernet/snapshot"][0] == want.log["fibernet/snapshot"][0]
            np.testing.assert_array_equal(frame.particles.position, want.particles.position)
            np.testing.assert_array_equal(frame.bonds.group, want.bonds.group)
    xmf = tmp_path / "one.xmf"
    r = invoke("export", exported["src"], "--format", "xdmf", "-o", xmf, "--snapshot", "final")
    assert r.exit_code == 0, r.output
    assert xmf.read_text().count("<Grid Name=") - 1 == 1  # the collection and one step
    bad = invoke("export", exported["src"], "--format", "gsd", "-o", tmp_path / "x.gsd",
                 "--snapshot", "d=0.4")  # fmt: skip
    assert_user_error(bad, "no snapshot 'd=0.4'; it has " + ", ".join(labels))
    twice = ["--snapshot", "final", "--snapshot", "-1"]
    assert_user_error(invoke("export", exported["src"], "--format", "gsd", "-o",
                             tmp_path / "x.gsd", *twice), "named twice")  # fmt: skip
    assert_user_error(invoke("export", exported["src"], "--format", "csv", "--snapshot", "0"),
                      "the csv export is of the samples")  # fmt: skip
    assert not (tmp_path / "x.gsd").exists()
    # from Python one name need not be a list (0 exported every frame, "final" was
    # taken letter by letter: review)
    for one in (0, -1, "final"):
        assert (
            export_gsd(exported["src"], tmp_path / "p.gsd", overwrite=True, snapshots=one)[1] == 1
        )
    with pytest.raises(ExportError, match="expected a label, an index or a list"):
        export_gsd(exported["src"], tmp_path / "p.gsd", overwrite=True, snapshots=1.5)


def test_a_running_file_without_a_snapshot_yet_is_not_said_to_have_stopped(tmp_path):
    # "the run stopped before its first snapshot" of a run still going (trial)
    from fibernet import guard

    w = make_writer(tmp_path / "live.h5")
    w.append_sample(0, 0.0, {"stage": 0})
    w.flush()
    with guard.OutputLock(tmp_path / "live.h5"):
        for fmt, what in (("gsd", "GSD"), ("xdmf", "XDMF")):
            r = invoke("export", tmp_path / "live.h5", "--format", fmt)
            assert_user_error(
                r, f"no network snapshots to export as {what} (none yet: the run is still going"
            )
        assert_user_error(
            invoke("render", tmp_path / "live.h5"), "(none yet: the run is still going"
        )
    w.close(complete=False)
    r = invoke("export", tmp_path / "live.h5", "--format", "gsd")
    assert_user_error(r, "(the run stopped before its first snapshot)")


def test_without_gsd_the_export_says_how_to_install_it(exported, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "gsd.hoomd", None)  # import gsd.hoomd raises ImportError
    r = invoke("export", exported["src"], "--format", "gsd", "-o", tmp_path / "x.gsd")
    assert_user_error(r, "pip install 'fibernet[gsd]'")


def test_sigterm_during_the_export_leaves_no_file(exported, tmp_path):
    src = tmp_path / "src.h5"
    shutil.copy(exported["src"], src)
    proc, _ = paused_process(["export", src, "--format", "gsd"], tmp_path, "export")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "export interrupted by SIGTERM; nothing was written" in lines_of(err)[-1]
    assert sorted(os.listdir(tmp_path)) in (["fibernet-paused", "src.h5"], ["src.h5"])


def test_help_names_the_gsd_format():
    r = invoke("export", "--help")
    assert r.exit_code == 0 and "gsd" in r.output and "OVITO" in r.output
