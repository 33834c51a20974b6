"""Tests of parameter sweeps (fibernet.sweep, `fibernet sweep ...`).

Tiny runs (a 6^3 box, short stages, one numba thread, well under a second each)
through every path: in-process, --jobs 2, --task-id, resume, a Dask LocalCluster.
Runs are bitwise reproducible from their seed for any thread count
(docs/architecture.md), so results of different paths are compared exactly.
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from fibernet import sweep as sw
from fibernet.config import config_from_dict, load_config
from fibernet.output import is_complete, read
from helpers import TINY as CLI_TINY
from helpers import all_text, assert_user_error, interrupted_run, invoke, stderr_of, tomllib, write

# the CLI tests' tiny run, on one thread so that parallel points do not oversubscribe
TINY = CLI_TINY + "threads = 1\n"

LENGTHS = "3,5"
FILES = ["n_t-3.h5", "n_t-5.h5"]


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------


def stored_config(path):
    return config_from_dict(tomllib.loads(read(path)["config_toml"]))


def read_csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def interpolate(d, y, g):
    """Linear interpolation at g between the two samples that bracket it (d falling)."""
    for i in range(len(d) - 1):
        if d[i] >= g >= d[i + 1]:
            if d[i] == d[i + 1]:
                return y[i]
            w = (d[i] - g) / (d[i] - d[i + 1])
            return y[i] + w * (y[i + 1] - y[i])
    if abs(g - d[-1]) < 1e-9:  # the grid's d_final and the last sample's, up to rounding
        return y[-1]
    raise AssertionError(f"{g} not inside the compression samples")


def mtimes(directory, names):
    return {n: os.stat(directory / n).st_mtime_ns for n in names}


def observables(path):
    obs = read(path)["observables"]
    return {k: obs[k]["value"] for k in ("d_over_d0", "sigma_c", "Z_mean", "nodes", "stage")}


def assert_same_run(a, b):
    oa, ob = observables(a), observables(b)
    for k in oa:
        assert np.array_equal(oa[k], ob[k]), (k, a, b)


@pytest.fixture(scope="module", autouse=True)
def not_an_array_task():
    # run inside a SLURM array job, every sweep below would run one point only
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("SLURM_ARRAY_TASK_ID", raising=False)
        yield


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return write(tmp_path_factory.mktemp("base") / "tiny.toml", TINY)


@pytest.fixture(scope="module")
def serial(base, tmp_path_factory):
    """One in-process length sweep (without --quiet) shared by several tests."""
    out = tmp_path_factory.mktemp("serial") / "sweep"
    result = invoke("sweep", "length", base, "--values", LENGTHS, "--out", out)
    assert result.exit_code == 0, (all_text(result), result.exception)
    return {"out": out, "result": result}


@pytest.fixture
def serial_copy(serial, tmp_path):
    """A private copy of the finished serial sweep, to damage and resume."""
    out = tmp_path / "sweep"
    shutil.copytree(serial["out"], out)
    return out


# --------------------------------------------------------------------------
# plan: values, names, seeds
# --------------------------------------------------------------------------


def test_parse_values():
    assert sw.parse_values("3,5,10,20") == [3.0, 5.0, 10.0, 20.0]
    assert sw.parse_values(" 1e-3, 3e-3 ,1e-2") == [1e-3, 3e-3, 1e-2]
    for bad, part in [
        ("3,abc", "'abc' is not a number"),
        ("", "nothing"),
        ("3,,5", "empty"),
        ("3,nan", "finite"),
        ("3,5,3", "given twice"),
        ("1e-2,0.01", "given twice"),
    ]:
        with pytest.raises(sw.SweepError, match=part):
            sw.parse_values(bad)


def test_file_names_are_compact_and_distinct():
    assert sw.point_filename("network.n_t", 10.0) == "n_t-10.h5"
    assert sw.point_filename("network.n_t", 2.5) == "n_t-2.5.h5"
    assert sw.point_filename("compress.rate", 1e-2) == "rate-1e-02.h5"
    assert sw.point_filename("compress.rate", 3e-3) == "rate-3e-03.h5"
    assert sw.point_filename("network.n_t", 10.0, 1, 3) == "n_t-10_r1.h5"
    # values that one digit would merge keep their own names
    rates = [1e-2, 1.5e-2, 2e-2, 1.04e-2]
    names = [sw.point_filename("compress.rate", v) for v in rates]
    assert names == ["rate-1e-02.h5", "rate-1.5e-02.h5", "rate-2e-02.h5", "rate-1.04e-02.h5"]
    lengths = [10.0, 10.000001, 1 / 3 + 2]
    assert len({sw.format_value("network.n_t", v) for v in lengths}) == 3
    for v in rates:
        assert float(sw.format_value("compress.rate", v)) == v
    for v in lengths:
        assert float(sw.format_value("network.n_t", v)) == v


def test_plan_seeds_are_reproducible_and_order_independent(base, tmp_path):
    cfg = load_config(base)
    plan = sw.make_plan(cfg, "network.n_t", [3, 5, 10, 20], str(tmp_path))
    assert [p.index for p in plan] == [0, 1, 2, 3]
    assert [os.path.basename(p.path) for p in plan] == [
        "n_t-3.h5",
        "n_t-5.h5",
        "n_t-10.h5",
        "n_t-20.h5",
    ]
    seeds = {p.value: p.seed for p in plan}
    assert len(set(seeds.values())) == 4
    assert all(0 <= s <= 2**32 - 1 for s in seeds.values())
    # reordered, or with other values, each point keeps its seed
    again = sw.make_plan(cfg, "network.n_t", [20, 3, 7], str(tmp_path))
    assert {p.value: p.seed for p in again if p.value in seeds} == {
        20.0: seeds[20.0],
        3.0: seeds[3.0],
    }
    # ... but another base seed or parameter gives other seeds
    other = sw.make_plan(cfg.replace(seed=4), "network.n_t", [3], str(tmp_path))
    assert other[0].seed != seeds[3.0]
    assert sw.derive_seed(3, "compress.rate", 3.0, 0) != sw.derive_seed(3, "network.n_t", 3.0, 0)
    # each point is the base config with exactly the swept key and the seed changed
    for p in plan:
        assert p.config.network.n_t == p.value and p.config.seed == p.seed
        changed = ["seed"] + (["network.n_t"] if p.value != cfg.network.n_t else [])
        assert list(cfg.changes(p.config)) == changed


def test_plan_replicas(base, tmp_path):
    cfg = load_config(base)
    plan = sw.make_plan(cfg, "compress.rate", [0.1, 0.2], str(tmp_path), replicas=3)
    assert len(plan) == 6
    assert [os.path.basename(p.path) for p in plan[:3]] == [
        "rate-1e-01_r0.h5",
        "rate-1e-01_r1.h5",
        "rate-1e-01_r2.h5",
    ]
    assert [(p.value, p.replica) for p in plan] == [(v, r) for v in (0.1, 0.2) for r in range(3)]
    assert len({p.seed for p in plan}) == 6


def test_plan_rejects_invalid_values(base, tmp_path):
    with pytest.raises(sw.SweepError, match="network.n_t = 0.5"):
        sw.make_plan(load_config(base), "network.n_t", [3, 0.5], str(tmp_path))


def test_grid():
    assert sw.grid(0.5) == [0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6, 0.55, 0.5]
    assert sw.grid(0.3)[-1] == 0.3 and len(sw.grid(0.3)) == 14
    assert sw.grid(0.33)[-1] == 0.35
    assert sw.grid(0.96) == []


# --------------------------------------------------------------------------
# in-process sweep and its summary
# --------------------------------------------------------------------------


def test_serial_sweep_writes_one_file_per_point(serial, base):
    out = serial["out"]
    plan = sw.make_plan(load_config(base), "network.n_t", [3, 5], str(out))
    for p, name in zip(plan, FILES):
        path = out / name
        assert is_complete(path)
        cfg = stored_config(path)
        assert cfg.network.n_t == p.value
        assert cfg.seed == p.seed == read(path)["seed"]
        assert p.config.changes(cfg) == {}
        assert read(path)["command"].startswith("fibernet sweep length ")
    text = stderr_of(serial["result"]) or all_text(serial["result"])
    for p in plan:
        assert sum(f"{p.label} (seed {p.seed}): started" in line for line in text.splitlines()) == 1
        assert sum(f"{p.label}: done" in line for line in text.splitlines()) == 1
    assert (out / sw.MANIFEST).is_file()


def test_summary_values_equal_interpolations_of_the_point_files(serial):
    out = serial["out"]
    header, rows = read_csv(out / "summary.csv")
    assert header == [
        "parameter",
        "value",
        "seed",
        "d_over_d0",
        "sigma_c",
        "Z_mean",
        "nodes",
        "a_zz",
    ]
    grid = [0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6, 0.55, 0.5]
    assert len(rows) == len(FILES) * (len(grid) + 1)
    for k, name in enumerate(FILES):
        data = read(out / name)
        obs = data["observables"]
        comp = obs["stage"]["value"] == 1
        d = obs["d_over_d0"]["value"][comp]
        block = rows[k * (len(grid) + 1) : (k + 1) * (len(grid) + 1)]
        for row in block:
            assert row[0] == "network.n_t"
            assert float(row[1]) == stored_config(out / name).network.n_t
            assert int(row[2]) == data["seed"]
        for row, g in zip(block, grid):
            assert float(row[3]) == g
            for col, q in ((4, "sigma_c"), (5, "Z_mean"), (6, "nodes"), (7, "a_zz")):
                y = (
                    obs["orientation"]["value"][comp][:, 2, 2]
                    if q == "a_zz"
                    else obs[q]["value"][comp]
                )
                want = interpolate(d, y.astype(float), g)
                assert math.isclose(float(row[col]), want, rel_tol=1e-12, abs_tol=1e-15), (
                    name,
                    g,
                    q,
                )
        end = block[-1]  # the run's last sample, as it is
        assert float(end[3]) == obs["d_over_d0"]["value"][-1]
        assert float(end[4]) == obs["sigma_c"]["value"][-1]
        assert float(end[5]) == obs["Z_mean"]["value"][-1]
        assert float(end[6]) == obs["nodes"]["value"][-1]
        assert float(end[7]) == obs["orientation"]["value"][-1][2, 2]


def test_summary_h5_and_stats_hold_the_same_tables(serial):
    out = serial["out"]
    header, rows = read_csv(out / "summary.csv")
    with h5py.File(out / "summary.h5", "r") as f:
        pts = f["points"]
        assert [x.decode() if isinstance(x, bytes) else x for x in pts["parameter"][()]] == [
            r[0] for r in rows
        ]
        for i, col in enumerate(header[1:], start=1):
            assert np.array_equal(pts[col][()].astype(float), [float(r[i]) for r in rows]), col
            assert "description" in pts[col].attrs
        assert list(pts["at_end"][()]) == ([0] * 10 + [1]) * 2
        assert list(pts["replica"][()]) == [0] * len(rows)
        assert f["points/sigma_c"].attrs["unit"] == "k_e/(n0 r0)"
        assert f.attrs["parameter"] == "network.n_t"
        assert list(f.attrs["values"]) == [3.0, 5.0]
        st = f["stats"]
        assert np.array_equal(st["sigma_c_mean"][()], pts["sigma_c"][()])
        assert np.all(st["n"][()] == 1)
    sheader, srows = read_csv(out / "summary_stats.csv")
    assert sheader == [
        "parameter",
        "value",
        "d_over_d0",
        "n",
        "sigma_c_mean",
        "sigma_c_std",
        "Z_mean_mean",
        "nodes_mean",
        "a_zz_mean",
        "a_zz_std",
    ]
    assert [(r[1], r[2], r[4], r[6], r[7], r[8]) for r in srows] == [
        (r[1], r[3], r[4], r[5], r[6], r[7]) for r in rows
    ]
    assert all(r[3] == "1" and r[5] == "nan" and r[9] == "nan" for r in srows)


def test_replicas_give_mean_and_spread(base, tmp_path):
    out = tmp_path / "rep"
    result = invoke("sweep", "length", base, "--values", "3", "--replicas", "2", "--out", out, "-q")
    assert result.exit_code == 0, all_text(result)
    assert sorted(p.name for p in out.glob("*.h5")) == ["n_t-3_r0.h5", "n_t-3_r1.h5", "summary.h5"]
    seeds = {read(out / f"n_t-3_r{r}.h5")["seed"] for r in range(2)}
    assert len(seeds) == 2
    _, rows = read_csv(out / "summary.csv")
    _, srows = read_csv(out / "summary_stats.csv")
    assert len(rows) == 2 * len(srows) == 22
    for k, s in enumerate(srows):
        a, b = float(rows[k][4]), float(rows[k + 11][4])
        assert s[3] == "2"
        assert math.isclose(float(s[4]), (a + b) / 2, rel_tol=1e-12)
        assert math.isclose(float(s[5]), abs(a - b) / math.sqrt(2), rel_tol=1e-9, abs_tol=1e-15)


# --------------------------------------------------------------------------
# resume
# --------------------------------------------------------------------------


def test_rerun_skips_complete_points(serial_copy, base):
    before = mtimes(serial_copy, FILES)
    result = invoke("sweep", "length", base, "--values", LENGTHS, "--out", serial_copy)
    assert result.exit_code == 0, all_text(result)
    assert mtimes(serial_copy, FILES) == before
    assert all_text(result).count("skipped") == 2
    assert "started" not in all_text(result)


def test_resume_redoes_a_truncated_and_a_deleted_point(serial, serial_copy, base):
    kept = mtimes(serial_copy, ["n_t-3.h5"])
    path = serial_copy / "n_t-5.h5"
    size = path.stat().st_size
    with open(path, "r+b") as f:  # as a job killed while writing would leave it
        f.truncate(size // 2)
    assert not is_complete(path)
    result = invoke("sweep", "length", base, "--values", LENGTHS, "--out", serial_copy, "-q")
    assert result.exit_code == 0, all_text(result)
    assert mtimes(serial_copy, ["n_t-3.h5"]) == kept
    assert is_complete(path)
    assert_same_run(path, serial["out"] / "n_t-5.h5")
    assert (serial_copy / "summary.csv").read_text() == (serial["out"] / "summary.csv").read_text()

    kept = mtimes(serial_copy, ["n_t-5.h5"])
    (serial_copy / "n_t-3.h5").unlink()
    result = invoke("sweep", "length", base, "--values", LENGTHS, "--out", serial_copy, "-q")
    assert result.exit_code == 0, all_text(result)
    assert mtimes(serial_copy, ["n_t-5.h5"]) == kept
    assert_same_run(serial_copy / "n_t-3.h5", serial["out"] / "n_t-3.h5")
    assert not list(serial_copy.glob(".*partial"))


def test_resume_redoes_a_file_marked_incomplete(serial_copy, base):
    path = serial_copy / "n_t-3.h5"
    with h5py.File(path, "a") as f:
        f["fibernet"].attrs["complete"] = np.bool_(False)
    kept = mtimes(serial_copy, ["n_t-5.h5"])
    result = invoke("sweep", "length", base, "--values", LENGTHS, "--out", serial_copy, "-q")
    assert result.exit_code == 0, all_text(result)
    assert is_complete(path)
    assert mtimes(serial_copy, ["n_t-5.h5"]) == kept


def test_force_redoes_every_point(serial_copy, base):
    before = mtimes(serial_copy, FILES)
    result = invoke(
        "sweep", "length", base, "--values", LENGTHS, "--out", serial_copy, "-q", "--force"
    )
    assert result.exit_code == 0, all_text(result)
    after = mtimes(serial_copy, FILES)
    assert all(after[n] != before[n] for n in FILES)
    assert all(is_complete(serial_copy / n) for n in FILES)


def test_finished_file_of_another_config_is_not_passed_off(serial_copy, base):
    before = mtimes(serial_copy, FILES)
    args = [
        "sweep",
        "length",
        base,
        "--values",
        LENGTHS,
        "--out",
        serial_copy,
        "-q",
        "--set",
        "compress.d_final=0.6",
    ]
    # what describes the finished sweep: refused before any of it is written
    kept = ["sweep.json", "summary.csv", "summary_stats.csv", "summary.h5"]
    described = {n: (serial_copy / n).read_bytes() for n in kept}
    result = invoke(*args)
    assert result.exit_code == 2, all_text(result)
    text = all_text(result)
    assert (
        "another base config" in text
        and "compress.d_final differs" in text
        and "nothing was changed" in text
    )
    assert "--force" in text and "Traceback" not in text
    assert mtimes(serial_copy, FILES) == before
    assert {n: (serial_copy / n).read_bytes() for n in kept} == described
    # so the finished sweep still summarizes, from its folder alone
    result = invoke("sweep", "summarize", serial_copy, "-q")
    assert result.exit_code == 0, all_text(result)
    result = invoke(*args, "--force")
    assert result.exit_code == 0, all_text(result)
    assert stored_config(serial_copy / "n_t-3.h5").compress.d_final == 0.6
    _, rows = read_csv(serial_copy / "summary.csv")
    assert min(float(r[3]) for r in rows) == 0.6


def test_inspect_of_a_sweep_directory_says_each_points_state(serial_copy, base):
    """`fibernet inspect DIR` said only "is a directory" (second trial). Now it reads
    sweep.json and says of each point what a rerun of the sweep would do with it;
    nothing in the folder changes."""
    from fibernet.config import load_config as load

    before = {p.name: p.read_bytes() for p in serial_copy.iterdir()}
    res = invoke("inspect", serial_copy)
    assert res.exit_code == 0, all_text(res)
    lines = res.stdout.splitlines()
    assert lines[0] == f"directory  : {serial_copy}: fibernet sweep of network.n_t (sweep.json)"
    assert lines[1] == "values     : 3, 5; 1 replica, 2 points"
    attrs = read(serial_copy / "n_t-3.h5")["attrs"]
    sig, d = attrs["final_sigma_c"], attrs["final_d_over_d0"]
    assert lines[2].split() == ["0", "n_t", "=", "3", "n_t-3.h5", "complete:", "sigma_c", "=",
                                f"{sig:.5g}", "at", "d/d0", "=", f"{d:.4f}"]  # fmt: skip
    assert lines[-2:] == [
        "points     : 2 complete",
        "summary    : summary.csv, summary_stats.csv, summary.h5",
    ]
    assert {p.name: p.read_bytes() for p in serial_copy.iterdir()} == before
    # one point stopped with its checkpoint, the other's file gone
    plan = sw.plan_from_directory(str(serial_copy))
    os.remove(plan[0].path)
    os.remove(plan[1].path)
    interrupted_run(plan[1].config, plan[1].path)
    res = invoke("inspect", serial_copy)
    assert res.exit_code == 0, all_text(res)
    lines = res.stdout.splitlines()
    assert lines[2].endswith("n_t-3.h5  missing")
    assert " n_t-5.h5  stopped at step " in lines[3] and lines[3].endswith(
        "; checkpoint: stop (SIGTERM)"
    ), lines[3]
    assert lines[-2] == "points     : 1 stopped, 1 missing"
    # and the summary says so too (it said "file incomplete"; batch trial)
    res = invoke("sweep", "summarize", serial_copy)
    assert res.exit_code == 1 and "stopped at step 0" in all_text(res), all_text(res)
    assert "with a checkpoint (the sweep run again goes on)" in all_text(res)
    # a finished file of another config in a point's place
    other = load(base).replace(**{"seed": 12345, "network.n_t": 3.0})
    from fibernet import runner

    runner.run(other, plan[0].path)
    res = invoke("inspect", serial_copy)
    assert "n_t-3.h5  conflict: was finished with a different config (seed differs)" in res.stdout
    # summary.h5 is described, and a folder without sweep.json named as such
    res = invoke("inspect", serial_copy / "summary.h5")
    assert res.exit_code == 0, all_text(res)
    assert res.stdout.startswith(
        f"file       : {serial_copy / 'summary.h5'}: fibernet sweep summary of network.n_t"
    )
    os.remove(serial_copy / "sweep.json")
    assert_user_error(invoke("inspect", serial_copy), "is a directory without sweep.json")


# --------------------------------------------------------------------------
# parallel, array tasks, Dask
# --------------------------------------------------------------------------


def test_jobs_2_matches_serial_and_caps_threads(serial, base, tmp_path):
    out = tmp_path / "jobs"
    # threads = 0 would let each worker use every core; --jobs 2 must split them
    result = invoke(
        "sweep",
        "length",
        base,
        "--values",
        LENGTHS,
        "--out",
        out,
        "--jobs",
        "2",
        "--set",
        "numerics.threads=0",
    )
    assert result.exit_code == 0, all_text(result)
    assert "process, 2 jobs" in all_text(result)
    for name in FILES:
        assert_same_run(out / name, serial["out"] / name)
        assert stored_config(out / name).numerics.threads == sw.threads_per_job(2)
    assert (out / "summary.csv").read_text() == (serial["out"] / "summary.csv").read_text()


def test_failing_point_does_not_stop_the_others(base, tmp_path, monkeypatch):
    from fibernet import runner
    from fibernet.engine import SimulationError

    real = runner.run

    def flaky(cfg, *a, **k):
        if cfg.network.n_t == 3.0:
            raise SimulationError("non-finite positions at step 7")
        return real(cfg, *a, **k)

    monkeypatch.setattr(runner, "run", flaky)
    out = tmp_path / "fail"
    result = invoke("sweep", "length", base, "--values", LENGTHS, "--out", out, "-q")
    text = all_text(result)
    assert result.exit_code == 1, text
    assert "Traceback" not in text
    assert "point 0 (n_t = 3) failed: SimulationError: non-finite positions at step 7" in text
    assert "1 of 2 points failed" in text
    assert is_complete(out / "n_t-5.h5") and not is_complete(out / "n_t-3.h5")
    _, rows = read_csv(out / "summary.csv")
    assert {r[1] for r in rows} == {"5.0"}


def test_failing_point_in_a_worker_process(base, tmp_path):
    out = tmp_path / "wfail"
    (out / "n_t-3.h5").mkdir(parents=True)  # the point cannot write its file
    result = invoke("sweep", "length", base, "--values", LENGTHS, "--out", out, "-q", "--jobs", "2")
    text = all_text(result)
    assert result.exit_code == 2, text  # a file problem, not a fault
    assert "point 0 (n_t = 3) failed:" in text and "is a directory" in text
    assert "Traceback" not in text
    assert is_complete(out / "n_t-5.h5")


def test_array_tasks_then_summarize(serial, base, tmp_path):
    out = tmp_path / "array"
    common = ["sweep", "length", base, "--values", LENGTHS, "--out", out]
    count = invoke(*common, "--count")
    assert count.exit_code == 0 and count.stdout.strip() == "2"
    listing = invoke(*common, "--list")
    assert listing.exit_code == 0
    assert listing.stdout.splitlines() == [f"0\t3\t{out / 'n_t-3.h5'}", f"1\t5\t{out / 'n_t-5.h5'}"]
    assert not out.exists()  # --list and --count write nothing

    result = invoke(*common, "--task-id", "1", "-q")
    assert result.exit_code == 0, all_text(result)
    assert is_complete(out / "n_t-5.h5") and not (out / "n_t-3.h5").exists()
    assert not (out / "summary.csv").exists()  # tasks leave the summary to --summarize

    # the batch system's task id when no --task-id is given
    result = invoke_env({"SLURM_ARRAY_TASK_ID": "0"}, *common, "-q")
    assert result.exit_code == 0, all_text(result)
    assert is_complete(out / "n_t-3.h5")

    result = invoke_env({"SLURM_ARRAY_TASK_ID": "0"}, *common, "--summarize", "-q")
    assert result.exit_code == 0, all_text(result)
    assert (out / "summary.csv").read_text() == (serial["out"] / "summary.csv").read_text()
    (out / "summary.csv").unlink()
    result = invoke("sweep", "summarize", out)
    assert result.exit_code == 0, all_text(result)
    assert (out / "summary.csv").read_text() == (serial["out"] / "summary.csv").read_text()
    for name in FILES:
        assert_same_run(out / name, serial["out"] / name)


def test_a_sweep_never_replaces_files_it_did_not_write(base, tmp_path):
    """A file of the user's at a point's name (or its checkpoint's), at sweep.json or
    at a summary's name was replaced by the sweep, with --force or without (hostile
    trial); each is now refused before anything is written."""
    args = ["sweep", "length", base, "--values", LENGTHS, "-q"]
    cases = {
        "n_t-3.h5": "is not a fibernet run",
        "n_t-5.h5.ckpt": "is not a fibernet checkpoint",
        "sweep.json": "is not a sweep manifest fibernet wrote",
        "summary.csv": "is not a summary fibernet wrote",
    }
    for name, why in cases.items():
        out = tmp_path / name.replace(".", "_")
        out.mkdir()
        (out / name).write_text("my notes\n")
        for extra in ([], ["--force"]):
            assert_user_error(invoke(*args, "--out", out, *extra), why, "nothing was")
            assert sorted(p.name for p in out.iterdir()) == [name], (name, extra)
        assert (out / name).read_text() == "my notes\n"
    # an HDF5 file of the user's is theirs too
    out = tmp_path / "h5"
    out.mkdir()
    with h5py.File(out / "n_t-5.h5", "w") as f:
        f["mydata"] = np.arange(10)
    assert_user_error(invoke(*args, "--out", out), "n_t-5.h5 is not a fibernet run")
    with h5py.File(out / "n_t-5.h5", "r") as f:
        assert list(f) == ["mydata"]
    # a FIFO at the manifest's or the summary's name: refused, not waited on (review)
    for name, why in (("sweep.json", "not a sweep manifest"), ("summary.csv", "not a summary")):
        out = tmp_path / f"fifo-{name}"
        out.mkdir()
        os.mkfifo(out / name)
        assert_user_error(invoke(*args, "--out", out), f"{name} is {why} fibernet wrote")
    # a directory at a point's name is a file problem: exit 2 (it was 1), and it stays
    out = tmp_path / "dir"
    (out / "n_t-3.h5").mkdir(parents=True)
    res = invoke(*args, "--out", out)
    assert res.exit_code == 2 and "n_t-3.h5 is a directory" in all_text(res), all_text(res)
    assert (out / "n_t-3.h5").is_dir()


def test_what_a_crash_leaves_of_a_sweeps_own_files_is_redone_not_refused(serial, serial_copy, base):
    """A point file zero-filled or cut short by a power loss, an empty sweep.json or
    summary were taken for the user's files and refused for good, --force or not
    (regression trial): each is redone; a user's CSV at summary.csv that merely
    begins parameter,value is still refused."""
    (serial_copy / "n_t-3.h5").write_bytes(bytes(4096))  # zero-filled
    (serial_copy / "n_t-5.h5").write_bytes(b"\x89HDF")  # cut inside the signature
    (serial_copy / "sweep.json").write_bytes(b"")
    (serial_copy / "summary.csv").write_bytes(b"parameter,value,se")  # cut in its header
    (serial_copy / "summary_stats.csv").write_bytes(bytes(100))
    res = invoke("sweep", "length", base, "--values", LENGTHS, "--out", serial_copy, "-q")
    assert res.exit_code == 0, all_text(res)
    for name in FILES:
        assert_same_run(serial_copy / name, serial["out"] / name)
    assert (serial_copy / "summary.csv").read_text() == (serial["out"] / "summary.csv").read_text()
    assert sw.read_manifest(str(serial_copy))["values"] == [3.0, 5.0]
    (serial_copy / "summary.csv").write_text("parameter,value,my_notes\nfoo,1,keep me\n")
    assert_user_error(
        invoke("sweep", "summarize", serial_copy, "-q"), "is not a summary fibernet wrote"
    )
    assert "keep me" in (serial_copy / "summary.csv").read_text()


def test_a_checkpoint_not_this_points_is_never_replaced_by_the_sweep(serial_copy, base, tmp_path):
    """Another run's checkpoint moved to a point's .ckpt, or a user's .npz there, was
    replaced and then removed by the sweep (its resume refused, the point started
    over; regression trial); `resume` of the .npz said "error: None"."""
    import shutil as sh

    other = tmp_path / "o.h5"
    interrupted_run(stored_config(serial_copy / "n_t-5.h5"), other)
    os.remove(serial_copy / "n_t-5.h5")
    sh.move(f"{other}.ckpt", serial_copy / "n_t-5.h5.ckpt")
    moved = (serial_copy / "n_t-5.h5.ckpt").read_bytes()
    res = invoke("sweep", "length", base, "--values", LENGTHS, "--out", serial_copy, "-q")
    assert res.exit_code == 2, all_text(res)
    assert "is the checkpoint of" in all_text(res) or "checkpoint" in all_text(res)
    assert (serial_copy / "n_t-5.h5.ckpt").read_bytes() == moved
    np.savez(tmp_path / "keep.npz", a=np.arange(3))
    sh.copy(tmp_path / "keep.npz", serial_copy / "n_t-5.h5.ckpt")
    res = invoke("sweep", "length", base, "--values", LENGTHS, "--out", serial_copy, "-q")
    assert_user_error(res, "n_t-5.h5.ckpt is not a fibernet checkpoint")
    assert (serial_copy / "n_t-5.h5.ckpt").read_bytes() == (tmp_path / "keep.npz").read_bytes()
    res = invoke("resume", serial_copy / "n_t-5.h5")
    assert_user_error(res, "n_t-5.h5.ckpt is not a fibernet checkpoint")


def test_damaged_checkpoints_are_redone_and_newer_results_kept(serial, serial_copy, base):
    """A zero-filled checkpoint of a point's was called the user's file ("move it"),
    so the point failed for good; a result of a newer fibernet was taken for an
    unfinished file and replaced (review)."""
    from fibernet import checkpoint

    os.remove(serial_copy / "n_t-5.h5")
    (serial_copy / "n_t-5.h5.ckpt").write_bytes(bytes(4096))
    with pytest.raises(checkpoint.CheckpointError, match="damaged or truncated") as e:
        checkpoint.load(serial_copy / "n_t-5.h5.ckpt")
    assert not isinstance(e.value, checkpoint.NotACheckpoint)
    res = invoke("sweep", "length", base, "--values", LENGTHS, "--out", serial_copy, "-q")
    assert res.exit_code == 0, all_text(res)
    assert_same_run(serial_copy / "n_t-5.h5", serial["out"] / "n_t-5.h5")
    with h5py.File(serial_copy / "n_t-3.h5", "a") as f:
        f["fibernet"].attrs["format_version"] = 99
    before = (serial_copy / "n_t-3.h5").read_bytes()
    for extra in ([], ["--force"]):
        res = invoke("sweep", "length", base, "--values", LENGTHS, "--out", serial_copy, *extra)
        assert_user_error(res, "n_t-3.h5 was written by a newer fibernet")
    assert (serial_copy / "n_t-3.h5").read_bytes() == before


def test_a_sweep_of_a_key_with_followers_reads_back_its_own_points(base, tmp_path):
    """sweep.json kept the base's derived keys written out (model.F_y_slide = 0.1), so a
    sweep of model.F_y rebuilt from it had them stay, not follow: `sweep summarize`
    called every finished point a conflict (review)."""
    out = tmp_path / "fy"
    args = ["sweep", "param", "model.F_y", base, "--values", "0.05,0.1", "--out", out, "-q"]
    assert invoke(*args).exit_code == 0
    plan = sw.plan_from_directory(str(out))
    assert [p.config.model.F_y_slide for p in plan] == [0.05, 0.1]
    assert [sw.point_status(p.config, p.path)[0] for p in plan] == ["complete", "complete"]
    res = invoke("sweep", "summarize", out, "-q")
    assert res.exit_code == 0, all_text(res)


def test_a_speed_sweep_from_a_speed_base_and_more_replicas_say_what_to_do(base, tmp_path):
    """The same speed sweep with compress.mode = speed in its base was refused as from
    another base config; adding replicas to a one-replica sweep was refused with a
    message that did not say how (regression trial)."""
    out = tmp_path / "sp"
    args = ["sweep", "speed", base, "--values", "0.5", "--out", out, "-q"]
    assert invoke(*args).exit_code == 0
    res = invoke(*args, "--set", "compress.mode=speed")
    assert res.exit_code == 0, all_text(res)
    msg = assert_user_error(invoke(*args, "--replicas", "2"), "holds a sweep of one replica")
    assert "rename each NAME.h5 to NAME_r0.h5" in msg


def test_a_second_sweep_in_a_folder_must_hold_its_plan(serial_copy, base):
    """A sweep of other values in a sweep's folder replaced its sweep.json and summary,
    and the first sweep's points dropped out of both (hostile and batch trials); a
    sweep of another base config there with values of its own was accepted. Both are
    refused, nothing changed; the folder's values and more extend it."""
    kept = ["sweep.json", "summary.csv", "summary_stats.csv", "summary.h5"]
    described = {n: (serial_copy / n).read_bytes() for n in kept}
    args = ["sweep", "length", base, "--out", serial_copy, "-q"]
    msg = assert_user_error(invoke(*args, "--values", "4"), "plans points this one leaves out")
    assert "(n_t = 3, n_t = 5)" in msg and "--values 3,5,4" in msg and "nothing was changed" in msg
    msg = assert_user_error(invoke(*args, "--values", "4", "--set", "box.L=7"),
                            "from another base config (box.L differs")  # fmt: skip
    assert {n: (serial_copy / n).read_bytes() for n in kept} == described
    assert not (serial_copy / "n_t-4.h5").exists()
    # an array task of the same sweep runs its point whatever the others' state
    res = invoke(*args, "--values", "3,5,4", "--task-id", "2")
    assert res.exit_code == 0, all_text(res)
    res = invoke("sweep", "summarize", serial_copy, "-q")
    assert res.exit_code == 0, all_text(res)
    _, rows = read_csv(serial_copy / "summary.csv")
    assert sorted({float(r[1]) for r in rows}) == [3.0, 4.0, 5.0]


def test_memory_is_tested_only_for_the_points_run_here(base, tmp_path, monkeypatch):
    """--count and --list (on a login node) and an array task refused for the memory of
    points they do not run (batch trial): now each task tests its own point's."""
    from fibernet import limits
    from fibernet.config import load_config as load

    small = limits.estimate(load(base).replace(**{"box.L": 6.0})).peak_bytes
    big = limits.estimate(load(base).replace(**{"box.L": 40.0})).peak_bytes
    assert big > 2 * small
    monkeypatch.setattr(limits, "available_memory", lambda: 1.5 * small)
    args = ["sweep", "param", "box.L", base, "--values", "6,40", "--out", tmp_path / "s"]
    res = invoke(*args, "--count")
    assert res.exit_code == 0 and res.stdout.strip() == "2", all_text(res)
    assert invoke(*args, "--list").exit_code == 0
    assert_user_error(invoke(*args, "--task-id", "1", "-q"), "point 1 (L = 40)", "of memory")
    res = invoke(*args, "--task-id", "0", "-q")
    assert res.exit_code == 0, all_text(res)
    assert is_complete(tmp_path / "s" / "L-6.h5")
    assert_user_error(invoke(*args, "-q"), "point 1 (L = 40)", "of memory")


def test_jobs_with_a_task_id_is_said_to_be_unused(serial_copy, base):
    # accepted silently before (second trial): the task's one point runs in-process
    args = ["sweep", "length", base, "--values", LENGTHS, "--out", serial_copy, "--jobs", "2"]
    result = invoke(*args, "--task-id", "1")
    assert result.exit_code == 0, all_text(result)
    warning = "fibernet: warning: --jobs 2 is not used: --task-id runs one point, in this process"
    assert warning in stderr_of(result).splitlines()
    result = invoke_env({"SLURM_ARRAY_TASK_ID": "0"}, *args)
    assert "warning: --jobs 2 is not used: $SLURM_ARRAY_TASK_ID runs one point" in all_text(result)
    assert "is not used" not in all_text(invoke(*args))


def invoke_env(env, *args):
    from click.testing import CliRunner

    from fibernet import cli

    return CliRunner().invoke(cli.main, [str(a) for a in args], env=env, catch_exceptions=True)


def test_summarize_names_missing_points(serial_copy):
    (serial_copy / "n_t-3.h5").unlink()
    result = invoke("sweep", "summarize", serial_copy)
    text = all_text(result)
    assert result.exit_code == 1, text
    assert "point 0 (n_t = 3) left out of the summary: no file" in text
    assert "summary covers 1 of 2 points" in text
    _, rows = read_csv(serial_copy / "summary.csv")
    assert {r[1] for r in rows} == {"5.0"}


def test_summarize_of_a_sweep_that_never_ran_writes_nothing(base, tmp_path):
    """It made the folder, sweep.json and empty summary files, and exited 1."""
    out = tmp_path / "never"
    res = invoke("sweep", "length", base, "--values", LENGTHS, "--out", out, "--summarize")
    assert_user_error(res, "--summarize: none of the 2 points has a file")
    assert not out.exists()


def test_task_id_errors(base, tmp_path):
    common = ["sweep", "length", base, "--values", LENGTHS, "--out", tmp_path / "t"]
    msg = assert_user_error(
        invoke(*common, "--task-id", "2"), "--task-id 2 is out of range", "2 points"
    )
    assert msg.endswith("ids start at 0: #SBATCH --array=0-1")  # an array of 1..N
    assert_user_error(invoke(*common, "--task-id", "x"), "--task-id")
    # a task id from the batch system is named as such
    assert_user_error(
        invoke_env({"SLURM_ARRAY_TASK_ID": "7"}, *common), "$SLURM_ARRAY_TASK_ID 7 is out of range"
    )
    # one point runs here: not on a Dask cluster, and --count counts them all
    assert_user_error(
        invoke(*common, "--task-id", "1", "--executor", "dask"), "--task-id runs point 1 in"
    )
    assert_user_error(
        invoke_env({"SLURM_ARRAY_TASK_ID": "0"}, *common, "--scheduler", "local"),
        "$SLURM_ARRAY_TASK_ID runs point 0 in this process",
        "--task-id all",
    )
    assert_user_error(invoke(*common, "--count", "--task-id", "1"), "--count counts every point")
    assert not (tmp_path / "t").exists()
    # in an array job, --count still counts every point (whatever the array's ids) and
    # --list names the task's own
    for k in ("1", "7"):
        count = invoke_env({"SLURM_ARRAY_TASK_ID": k}, *common, "--count")
        assert count.exit_code == 0 and count.stdout.strip() == "2", all_text(count)
    listing = invoke_env({"SLURM_ARRAY_TASK_ID": "1"}, *common, "--list")
    assert listing.exit_code == 0
    assert listing.stdout.splitlines() == [f"1\t5\t{tmp_path / 't' / 'n_t-5.h5'}"]
    assert not (tmp_path / "t").exists()


def test_dask_local_cluster(serial, base, tmp_path):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "dask"
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=40,
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        result = invoke(
            "sweep",
            "length",
            base,
            "--values",
            LENGTHS,
            "--out",
            out,
            "--executor",
            "dask",
            "--scheduler",
            address,
        )
        assert result.exit_code == 0, all_text(result)
        # the points really went through this cluster's scheduler
        assert "fibernet" in cluster.scheduler.task_prefixes
    for name in FILES:
        assert_same_run(out / name, serial["out"] / name)
    assert (out / "summary.csv").read_text() == (serial["out"] / "summary.csv").read_text()


def test_dask_missing_says_how_to_install(base, tmp_path, monkeypatch):
    """...and leaves no folder (it left one with sweep.json, as a sweep that could not
    reach its scheduler did; second trial); a folder that was there stays."""
    monkeypatch.setitem(sys.modules, "distributed", None)
    args = ["sweep", "rate", base, "--values", "0.2", "--executor", "dask", "-q"]
    assert_user_error(invoke(*args, "--out", tmp_path / "d"), "pip install 'fibernet[dask]'")
    assert not (tmp_path / "d").exists()
    (tmp_path / "mine").mkdir()
    assert_user_error(invoke(*args, "--out", tmp_path / "mine"), "pip install 'fibernet[dask]'")
    assert (tmp_path / "mine").is_dir()


# --------------------------------------------------------------------------
# bad input and help
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args,parts",
    [
        (["sweep", "length", "{missing}", "--values", "3,5"], ["cannot read"]),
        (["sweep", "length", "{base}", "--values", "3,abc"], ["'abc' is not a number"]),
        (["sweep", "length", "{base}", "--values", "3,0.5"], ["network.n_t = 0.5"]),
        (["sweep", "rate", "{base}", "--values", "-1"], ["compress.rate = -1e+00"]),
        (
            [
                "sweep",
                "rate",
                "{base}",
                "--values",
                "0.1",
                "--executor",
                "process",
                "--scheduler",
                "local",
            ],
            ["--scheduler needs --executor dask"],
        ),
        (
            ["sweep", "rate", "{base}", "--values", "0.1", "--list", "--count"],
            ["exclude each other"],
        ),
        (["sweep", "rate", "{base}", "--values", "0.1", "--out", "{base}"], ["not a directory"]),
        (["sweep", "summarize", "{missing}"], ["no such directory"]),
        (["sweep", "summarize", "{tmp}"], ["not a sweep directory"]),
    ],
    ids=[
        "missing-base",
        "bad-value",
        "invalid-n_t",
        "invalid-rate",
        "scheduler-without-dask",
        "list-and-count",
        "out-is-a-file",
        "summarize-missing-dir",
        "summarize-not-a-sweep",
    ],
)
def test_bad_input_is_a_user_error(args, parts, base, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = sorted(os.listdir(tmp_path))
    fill = {"missing": str(tmp_path / "nope"), "base": str(base), "tmp": str(tmp_path)}
    assert_user_error(invoke(*[a.format(**fill) for a in args]), *parts)
    assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.parametrize(
    "args",
    [
        ["sweep", "--help"],
        ["sweep", "length", "--help"],
        ["sweep", "rate", "--help"],
        ["sweep", "summarize", "--help"],
    ],
)
def test_help(args):
    result = invoke(*args)
    assert result.exit_code == 0, all_text(result)
    assert "Example" in result.stdout


def test_paper_configs():
    repo = Path(__file__).resolve().parents[1]
    fig2 = load_config(repo / "configs" / "paper-fig2.toml")
    fig3 = load_config(repo / "configs" / "paper-fig3.toml")
    paper = load_config(repo / "configs" / "paper.toml")
    assert fig2.compress.rate == 1e-2 and fig3.network.n_t == 10.0
    literal = load_config(repo / "configs" / "paper-fig3-literal.toml")
    soft = load_config(repo / "configs" / "paper-soft-slide.toml")
    # the paper's system; the sweep varies one key. Fig. 3 uses the soft-slide reading
    # (docs/rate-study.md), which differs from the literal one in F_y_slide only
    assert fig2 == paper and literal == paper and fig3 == soft
    assert soft.replace(**{"model.F_y_slide": paper.model.F_y_slide}) == paper
    assert soft.model.F_y_slide == 1e-3 and soft.model.F_y == 0.1
    assert len(sw.make_plan(fig2, "network.n_t", [3, 5, 10, 20], "x")) == 4
    assert len(sw.make_plan(fig3, "compress.rate", [1e-3, 3e-3, 1e-2, 3e-2, 1e-1], "x")) == 5


def test_a_sweep_of_another_parameter_is_refused_in_a_sweeps_folder(serial_copy, base):
    """A length sweep's folder is its sweep.json and summary: a rate sweep started there
    changes nothing (exit 2); with --force it replaces that sweep, and no power_law.csv
    of another sweep is left beside a summary it does not belong to."""
    kept = ["sweep.json", "summary.csv", "summary_stats.csv", "summary.h5"]
    described = {n: (serial_copy / n).read_bytes() for n in kept}
    args = ["sweep", "rate", base, "--values", "0.2", "--out", serial_copy, "-q"]
    msg = assert_user_error(invoke(*args), "holds a sweep of network.n_t", "--force")
    assert "nothing was changed" in msg
    assert {n: (serial_copy / n).read_bytes() for n in kept} == described
    assert not list(serial_copy.glob("compress.rate*")) and not list(serial_copy.glob("rate-*"))
    # a rate sweep's power law there, as a rate sweep made with --force would leave it
    res = invoke(*args, "--force")
    assert res.exit_code == 0, all_text(res)
    assert (serial_copy / "power_law.csv").exists()
    # and back to a length sweep: the rate sweep's power law goes with its summary
    res = invoke(
        "sweep", "length", base, "--values", LENGTHS, "--out", serial_copy, "-q", "--force"
    )
    assert res.exit_code == 0, all_text(res)
    assert not (serial_copy / "power_law.csv").exists()
    # a file of the user's own under that name is theirs: kept
    (serial_copy / "power_law.csv").write_text("my notes\n")
    res = invoke("sweep", "summarize", serial_copy, "-q")
    assert res.exit_code == 0 and (serial_copy / "power_law.csv").read_text() == "my notes\n"
