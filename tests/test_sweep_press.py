"""Tests of the press sweeps (issue "Real presses"): `sweep speed`, `sweep param KEY`,
`sweep summarize` of a folder of runs made by hand, and power_law.csv.

The power law is checked exactly on synthetic summaries (rows built here, no
simulation) with a known sigma_c = A v^m(d), and its standard error against
numpy.polyfit; the sweeps themselves run the tiny config of tests/test_sweep.py
(a 6^3 box, one thread, about a second per point).
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil

import numpy as np
import pytest

from fibernet import sweep as sw
from fibernet.config import config_from_dict, load_config
from fibernet.output import is_complete, read
from helpers import TINY as CLI_TINY
from helpers import all_text, assert_user_error, invoke, small_config, stderr_of, tomllib, write

TINY = CLI_TINY + "threads = 1\n"
SPEEDS = "0.5,1"
SPEED_FILES = ["speed-5e-01.h5", "speed-1e+00.h5"]


def stored_config(path):
    return config_from_dict(tomllib.loads(read(path)["config_toml"]))


def read_csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module", autouse=True)
def not_an_array_task():
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("SLURM_ARRAY_TASK_ID", raising=False)
        yield


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return write(tmp_path_factory.mktemp("base") / "tiny.toml", TINY)


@pytest.fixture(scope="module")
def speed(base, tmp_path_factory):
    """A real tiny `sweep speed` of two values, serial, from a base in rate mode."""
    out = tmp_path_factory.mktemp("speed") / "sweep"
    result = invoke("sweep", "speed", base, "--values", SPEEDS, "--out", out)
    assert result.exit_code == 0, (all_text(result), result.exception)
    return {"out": out, "result": result}


@pytest.fixture(scope="module")
def replicas(base, tmp_path_factory):
    """Two replicas of one speed: runs that differ only in their seeds."""
    out = tmp_path_factory.mktemp("replicas") / "sweep"
    result = invoke(
        "sweep", "speed", base, "--values", "0.5", "--replicas", "2", "--out", out, "-q"
    )
    assert result.exit_code == 0, all_text(result)
    return out


# --------------------------------------------------------------------------
# plans: speed and param
# --------------------------------------------------------------------------


def test_speed_plan_sets_the_mode_on_every_point(base, tmp_path):
    cfg = load_config(base)
    assert cfg.compress.mode == "rate"
    plan = sw.make_plan(cfg, "compress.speed", [0.5, 1.0], str(tmp_path))
    assert [os.path.basename(p.path) for p in plan] == SPEED_FILES
    for p in plan:
        assert p.config.compress.mode == "speed" and p.config.compress.speed == p.value
        assert p.seed == sw.derive_seed(cfg.seed, "compress.speed", p.value, 0)
        assert set(cfg.changes(p.config)) == {"seed", "compress.mode", "compress.speed"}
    assert [p.label for p in plan] == ["speed = 5e-01", "speed = 1e+00"]
    # a base already in speed mode is fine: the same points
    again = sw.make_plan(
        cfg.replace(**{"compress.mode": "speed"}), "compress.speed", [0.5, 1.0], "x"
    )
    assert [(p.seed, p.config) for p in again] == [(p.seed, p.config) for p in plan]


def test_param_plan_names_files_after_the_keys_last_part(base, tmp_path):
    cfg = load_config(base)
    plan = sw.make_plan(cfg, "model.F_y_slide", [1e-3, 0.01], str(tmp_path), replicas=2)
    assert [os.path.basename(p.path) for p in plan] == [
        "F_y_slide-0.001_r0.h5",
        "F_y_slide-0.001_r1.h5",
        "F_y_slide-0.01_r0.h5",
        "F_y_slide-0.01_r1.h5",
    ]
    for p in plan:
        assert p.config.model.F_y_slide == p.value
        assert p.seed == sw.derive_seed(cfg.seed, "model.F_y_slide", p.value, p.replica)
        # model.F_y_end follows a defaulted F_y_slide (Config.replace)
        assert set(cfg.changes(p.config)) == {"seed", "model.F_y_slide", "model.F_y_end"}
    # an integer key takes whole numbers, stored as integers
    ints = sw.make_plan(cfg, "numerics.topology_every", [5, 20], str(tmp_path))
    assert [p.config.numerics.topology_every for p in ints] == [5, 20]
    assert isinstance(ints[0].config.numerics.topology_every, int)
    assert os.path.basename(ints[0].path) == "topology_every-5.h5"
    with pytest.raises(sw.SweepError, match=r"numerics.topology_every = 2.5: expected an integer"):
        sw.make_plan(cfg, "numerics.topology_every", [2.5], str(tmp_path))


def test_param_of_a_named_key_is_the_named_sweep(base, tmp_path):
    for kind, values in (("length", "3,5"), ("rate", "0.1,0.2"), ("speed", "0.5,1")):
        out = tmp_path / kind
        named = invoke("sweep", kind, base, "--values", values, "--out", out, "--list")
        key = sw.PARAMETERS[kind]
        param = invoke("sweep", "param", key, base, "--values", values, "--out", out, "--list")
        assert named.exit_code == param.exit_code == 0, all_text(param)
        assert named.stdout == param.stdout and named.stdout.count("\n") == 2
    cfg = load_config(base)
    assert [p.seed for p in sw.make_plan(cfg, "network.n_t", [3, 5], "x")] == [
        sw.derive_seed(cfg.seed, "network.n_t", v, 0) for v in (3.0, 5.0)
    ]


@pytest.mark.parametrize(
    "key,part",
    [
        ("model.F_ys", "cannot sweep model.F_ys: unknown key; did you mean model.F_y?"),
        ("F_y_slide", "did you mean model.F_y_slide?"),
        ("model.yield_rule", "cannot sweep model.yield_rule: it takes a string, not a number"),
        ("network.orientation", "cannot sweep network.orientation: it takes a string or"),
        ("numerics.yield_cap", "cannot sweep numerics.yield_cap: it takes a bool, not a number"),
        ("network.n_t_file", "it takes a file name, not a number"),
        ("numerics.threads", "does not change results"),
        ("material.fiber_diameter", "does not change results"),
        ("seed", "use --replicas"),
    ],
)
def test_unsweepable_keys(key, part):
    with pytest.raises(sw.SweepError) as e:
        sw.sweepable(key)
    assert part in str(e.value) and "\n" not in str(e.value)


def test_rate_of_a_speed_mode_base_is_refused(base, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = load_config(base).replace(**{"compress.mode": "speed"})
    with pytest.raises(sw.SweepError, match="compress.mode"):
        sw.make_plan(cfg, "compress.rate", [0.1], str(tmp_path))
    msg = assert_user_error(
        invoke("sweep", "rate", base, "--values", "0.1", "--set", "compress.mode=speed"),
        "cannot sweep compress.rate",
    )
    assert "sweep speed" in msg


@pytest.mark.parametrize(
    "args,parts",
    [
        (["model.F_ys", "{base}"], ["cannot sweep model.F_ys", "did you mean model.F_y?"]),
        (["model.yield_rule", "{base}"], ["model.yield_rule", "not a number"]),
        (["numerics.threads", "{base}"], ["numerics.threads", "does not change results"]),
        # the key is judged before the base is read
        (["model.F_ys", "{missing}"], ["cannot sweep model.F_ys"]),
    ],
    ids=["unknown", "string", "neutral", "before-base"],
)
def test_param_cli_errors(args, parts, base, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fill = {"base": str(base), "missing": str(tmp_path / "nope.toml")}
    argv = ["sweep", "param", *[a.format(**fill) for a in args], "--values", "1,2"]
    assert_user_error(invoke(*argv), *parts)
    assert os.listdir(tmp_path) == []


def test_param_cli_lists_its_points(base, tmp_path):
    out = tmp_path / "p"
    args = ["sweep", "param", "network.strand_density", base, "--values", "8,12", "--out", out]
    listing = invoke(*args, "--list")
    assert listing.exit_code == 0, all_text(listing)
    assert listing.stdout.splitlines() == [
        f"0\t8\t{out / 'strand_density-8.h5'}",
        f"1\t12\t{out / 'strand_density-12.h5'}",
    ]
    # the default directory: BASE's name and the key's last part
    plan = invoke("sweep", "param", "model.F_y_slide", base, "--values", "0.01", "--list")
    assert plan.stdout.split("\t")[2].strip() == os.path.join("tiny-F_y_slide", "F_y_slide-0.01.h5")


# --------------------------------------------------------------------------
# power law on synthetic summaries
# --------------------------------------------------------------------------

D_GRID = sw.grid(0.3)


def index(d):
    """The known power-law index m(d) of the synthetic summaries."""
    return 0.1 + 0.5 * (1.0 - d)


def synthetic_rows(values, replicas=1, noise=None, parameter="compress.rate", amplitude=3.0):
    """summary point rows with sigma_c = A v^m(d) (times noise[value][replica][d] if given),
    and end rows that power_law must pass over."""
    rows = []
    for i, v in enumerate(values):
        for r in range(replicas):
            common = {"parameter": parameter, "value": v, "seed": 100 * i + r, "replica": r}
            for k, d in enumerate(D_GRID):
                f = 1.0 if noise is None else noise[i][r][k]
                sigma = amplitude * v ** index(d) * f
                rows.append(
                    dict(
                        common,
                        d_over_d0=d,
                        at_end=0,
                        sigma_c=sigma,
                        Z_mean=4.0,
                        nodes=100.0,
                        a_zz=0.3,
                    )
                )
            rows.append(
                dict(
                    common, d_over_d0=0.3, at_end=1, sigma_c=-1.0, Z_mean=4.0, nodes=100.0, a_zz=0.3
                )
            )
    return rows


def test_power_law_is_exact_on_a_known_power_law():
    values = [3e-3, 1e-3, 1e-2, 3e-2]  # not in order: rows are sorted by value
    table = sw.power_law(synthetic_rows(values))
    assert [r["d_over_d0"] for r in table[::4]] == D_GRID
    assert len(table) == len(D_GRID) * 4  # 3 neighbouring pairs and the fit per d/d0
    ordered = sorted(values)
    for k, d in enumerate(D_GRID):
        block = table[4 * k : 4 * k + 4]
        assert [r["kind"] for r in block] == ["local"] * 3 + ["fit"]
        assert [(r["value_lo"], r["value_hi"]) for r in block] == [
            *zip(ordered[:-1], ordered[1:]),
            (ordered[0], ordered[-1]),
        ]
        assert [r["n_values"] for r in block] == [2, 2, 2, 4]
        for r in block:
            assert r["parameter"] == "compress.rate" and r["d_over_d0"] == d
            assert math.isclose(r["m"], index(d), rel_tol=1e-12), (d, r)
            assert r["n_replicas"] == 1 and math.isnan(r["m_std"])
        assert all(math.isnan(r["m_se"]) for r in block[:3])
        assert abs(block[3]["m_se"]) < 1e-12  # a perfect fit: no residual


def test_power_law_standard_error_is_the_regressions():
    rng = np.random.default_rng(7)
    values = [1e-3, 3e-3, 1e-2, 3e-2, 1e-1]
    noise = np.exp(0.05 * rng.normal(size=(len(values), 1, len(D_GRID))))
    table = sw.power_law(synthetic_rows(values, noise=noise))
    fits = [r for r in table if r["kind"] == "fit"]
    x = np.log(values)
    for k, (d, r) in enumerate(zip(D_GRID, fits)):
        y = np.log([3.0 * v ** index(d) * noise[i][0][k] for i, v in enumerate(values)])
        (slope, _), cov = np.polyfit(x, y, 1, cov=True)
        # by hand: residual variance over N - 2 degrees of freedom, over Sxx
        e = y - np.polyval(np.polyfit(x, y, 1), x)
        se = math.sqrt((e @ e) / (len(x) - 2) / np.sum((x - x.mean()) ** 2))
        assert math.isclose(r["m"], slope, rel_tol=1e-10)
        assert math.isclose(r["m_se"], math.sqrt(cov[0, 0]), rel_tol=1e-8)
        assert math.isclose(r["m_se"], se, rel_tol=1e-10)
        assert r["m_se"] > 0
    # local indices: the finite difference of the logs
    local = [r for r in table if r["kind"] == "local" and r["d_over_d0"] == D_GRID[0]]
    y0 = np.log([3.0 * v ** index(D_GRID[0]) * noise[i][0][0] for i, v in enumerate(values)])
    for i, r in enumerate(local):
        assert math.isclose(r["m"], (y0[i + 1] - y0[i]) / (x[i + 1] - x[i]), rel_tol=1e-10)


def test_power_law_with_replicas_fits_the_means_and_gives_their_spread():
    rng = np.random.default_rng(3)
    values = [1e-3, 1e-2, 1e-1]
    noise = np.exp(0.1 * rng.normal(size=(len(values), 3, len(D_GRID))))
    table = sw.power_law(synthetic_rows(values, replicas=3, noise=noise))
    x = np.log(values)
    for k, d in enumerate(D_GRID):
        sigma = np.array(
            [[3.0 * v ** index(d) * noise[i][r][k] for r in range(3)] for i, v in enumerate(values)]
        )
        fit = next(r for r in table if r["kind"] == "fit" and r["d_over_d0"] == d)
        (slope, _), cov = np.polyfit(x, np.log(sigma.mean(axis=1)), 1, cov=True)
        assert math.isclose(fit["m"], slope, rel_tol=1e-10)
        assert math.isclose(fit["m_se"], math.sqrt(cov[0, 0]), rel_tol=1e-8)
        per_replica = [np.polyfit(x, np.log(sigma[:, r]), 1)[0] for r in range(3)]
        assert fit["n_replicas"] == 3
        assert math.isclose(fit["m_std"], np.std(per_replica, ddof=1), rel_tol=1e-8)
        first = next(r for r in table if r["kind"] == "local" and r["d_over_d0"] == d)
        pair = [np.log(sigma[1, r] / sigma[0, r]) / (x[1] - x[0]) for r in range(3)]
        assert math.isclose(first["m_std"], np.std(pair, ddof=1), rel_tol=1e-8)


def test_power_law_is_nan_where_sigma_c_is_not_positive():
    values = [1e-3, 1e-2, 1e-1]
    rows = synthetic_rows(values)
    d = D_GRID[2]
    for r in rows:
        if r["value"] == 1e-1 and r["d_over_d0"] == d and not r["at_end"]:
            r["sigma_c"] = 0.0
    table = sw.power_law(rows)
    here = [r for r in table if r["d_over_d0"] == d]
    low, high, fit = here
    assert math.isclose(low["m"], index(d), rel_tol=1e-12)  # 1e-3 .. 1e-2 is untouched
    assert math.isnan(high["m"]) and math.isnan(fit["m"]) and math.isnan(fit["m_se"])
    others = [r for r in table if r["d_over_d0"] != d]
    assert all(math.isclose(r["m"], index(r["d_over_d0"]), rel_tol=1e-12) for r in others)


def test_power_law_of_one_value_has_no_slope():
    table = sw.power_law(synthetic_rows([1e-2]))
    assert [r["kind"] for r in table] == ["fit"] * len(D_GRID)
    assert all(math.isnan(r["m"]) and r["n_values"] == 1 for r in table)


def test_rate_and_speed_summaries_write_power_law_csv(tmp_path):
    cfg = small_config(compress__d_final=0.3)
    for parameter, name in (
        ("compress.rate", True),
        ("compress.speed", True),
        ("network.n_t", False),
    ):
        out = tmp_path / parameter
        out.mkdir()
        values = [3.0, 5.0, 10.0]
        plan = sw.make_plan(cfg, parameter, values, str(out))
        rows = synthetic_rows(values, parameter=parameter)
        paths = sw.write_summary(str(out), plan, rows)
        assert (out / sw.POWER_LAW_CSV).exists() == name
        if not name:
            assert len(paths) == 3
            continue
        assert paths[-1] == str(out / sw.POWER_LAW_CSV)
        with open(out / sw.POWER_LAW_CSV, newline="", encoding="utf-8") as f:
            assert next(csv.reader(f)) == list(sw.POWER_LAW_COLUMNS)
        back = sw.read_power_law(str(out))
        want = sw.power_law(rows)
        assert len(back) == len(want)
        for a, b in zip(back, want):
            assert a.keys() == b.keys()
            for c in a:
                assert a[c] == b[c] or (
                    isinstance(a[c], float) and math.isnan(a[c]) and math.isnan(b[c])
                ), c
        # summary.h5 reads back the rows it was written from
        summary = sw.read_summary(str(out))
        assert summary["parameter"] == parameter
        assert [{c: r[c] for c in rows[0]} for r in summary["points"]] == rows
        assert len(summary["stats"]) == len(sw.stats(rows))


# --------------------------------------------------------------------------
# a real speed sweep, end to end
# --------------------------------------------------------------------------


def test_speed_sweep_end_to_end(speed, base):
    out = speed["out"]
    assert load_config(base).compress.mode == "rate"
    assert sorted(os.listdir(out)) == sorted(
        [
            *SPEED_FILES,
            "sweep.json",
            "summary.csv",
            "summary_stats.csv",
            "summary.h5",
            "power_law.csv",
        ]
    )
    for name, v in zip(SPEED_FILES, (0.5, 1.0)):
        assert is_complete(out / name)
        cfg = stored_config(out / name)
        assert cfg.compress.mode == "speed" and cfg.compress.speed == v
        assert cfg.seed == sw.derive_seed(load_config(base).seed, "compress.speed", v, 0)
        assert read(out / name)["command"].startswith("fibernet sweep speed ")
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["parameter"] == "compress.speed" and doc["values"] == [0.5, 1.0]
    assert "sweep compress.speed in" in stderr_of(speed["result"])

    points = read_csv(out / "summary.csv")
    assert {r["parameter"] for r in points} == {"compress.speed"}
    table = read_csv(out / "power_law.csv")
    assert list(table[0]) == list(sw.POWER_LAW_COLUMNS)
    grid = sw.grid(0.5)
    assert [float(r["d_over_d0"]) for r in table] == [d for d in grid for _ in range(2)]
    assert [r["kind"] for r in table] == ["local", "fit"] * len(grid)
    for r in table:
        assert r["parameter"] == "compress.speed"
        assert (float(r["value_lo"]), float(r["value_hi"])) == (0.5, 1.0)
        assert r["n_values"] == "2" and r["m_se"] == "nan" and r["m_std"] == "nan"
        at = {
            float(p["value"]): float(p["sigma_c"])
            for p in points[:-1]
            if float(p["d_over_d0"]) == float(r["d_over_d0"])
        }
        want = math.log(at[1.0] / at[0.5]) / math.log(2.0)
        assert math.isclose(float(r["m"]), want, rel_tol=1e-12), r

    # summarize from the directory alone gives the same files
    before = {n: (out / n).read_text() for n in ("summary.csv", "power_law.csv")}
    result = invoke("sweep", "summarize", out, "-q")
    assert result.exit_code == 0, all_text(result)
    assert {n: (out / n).read_text() for n in before} == before
    # a rerun finds every point finished
    result = invoke("sweep", "speed", base, "--values", SPEEDS, "--out", out)
    assert result.exit_code == 0 and all_text(result).count("skipped") == 2


# --------------------------------------------------------------------------
# summarize a folder of runs made by hand
# --------------------------------------------------------------------------


def test_folder_of_runs_grouped_by_the_one_differing_key(speed, replicas, tmp_path):
    loose = tmp_path / "loose"
    loose.mkdir()
    for name in SPEED_FILES:
        shutil.copy(speed["out"] / name, loose / f"a-{name}")
    for r in range(2):
        shutil.copy(replicas / f"speed-5e-01_r{r}.h5", loose / f"b-{r}.h5")
    (loose / "notes.h5").write_bytes(b"not hdf5")
    result = invoke("sweep", "summarize", loose)
    text = all_text(result)
    assert result.exit_code == 0, text
    assert "no sweep.json; 4 finished runs differing in compress.speed" in text
    assert "notes.h5 left out of the summary: not a fibernet run" in text
    assert sorted(os.listdir(loose)) == sorted(
        ["a-speed-5e-01.h5", "a-speed-1e+00.h5", "b-0.h5", "b-1.h5", "notes.h5"]
        + ["summary.csv", "summary_stats.csv", "summary.h5", "power_law.csv"]
    )
    points = read_csv(loose / "summary.csv")
    n = len(sw.grid(0.5)) + 1
    # values in order, then file names: 0.5 from a-speed-5e-01, b-0, b-1; then 1.0
    seeds = [
        read(loose / f)["seed"]
        for f in ("a-speed-5e-01.h5", "b-0.h5", "b-1.h5", "a-speed-1e+00.h5")
    ]
    assert [int(r["seed"]) for r in points[::n]] == seeds
    assert [float(r["value"]) for r in points[::n]] == [0.5, 0.5, 0.5, 1.0]
    assert {r["parameter"] for r in points} == {"compress.speed"}
    # each run's rows are those of its own sweep's summary
    sweep_rows = read_csv(speed["out"] / "summary.csv")
    assert points[:n] == sweep_rows[:n] and points[3 * n :] == sweep_rows[n:]
    stats = read_csv(loose / "summary_stats.csv")
    assert [r["n"] for r in stats] == ["3"] * n + ["1"] * n
    for k in range(n - 1):
        three = [float(points[j * n + k]["sigma_c"]) for j in range(3)]
        assert math.isclose(float(stats[k]["sigma_c_mean"]), np.mean(three), rel_tol=1e-12)
        assert math.isclose(float(stats[k]["sigma_c_std"]), np.std(three, ddof=1), rel_tol=1e-9)
    fits = [r for r in read_csv(loose / "power_law.csv") if r["kind"] == "fit"]
    assert all(r["n_replicas"] == "1" for r in fits)  # replica 0 is the only one at both values


def test_folder_with_an_unfinished_run_exits_1(speed, tmp_path):
    loose = tmp_path / "loose"
    loose.mkdir()
    for name in SPEED_FILES:
        shutil.copy(speed["out"] / name, loose / name)
    broken = loose / "c.h5"
    shutil.copy(speed["out"] / SPEED_FILES[0], broken)
    import h5py

    with h5py.File(broken, "a") as f:
        f["fibernet"].attrs["complete"] = np.bool_(False)
    result = invoke("sweep", "summarize", loose, "-q")
    text = all_text(result)
    assert result.exit_code == 1, text
    assert "c.h5 left out of the summary: file incomplete" in text
    assert "summary covers 2 of 3 runs" in text
    assert "Traceback" not in text
    assert {float(r["value"]) for r in read_csv(loose / "summary.csv")} == {0.5, 1.0}


def test_folder_of_replicas_of_one_config(replicas, tmp_path):
    loose = tmp_path / "same"
    loose.mkdir()
    for r in range(2):
        shutil.copy(replicas / f"speed-5e-01_r{r}.h5", loose / f"run{r}.h5")
    result = invoke("sweep", "summarize", loose)
    assert result.exit_code == 0, all_text(result)
    assert "differing only in their seeds" in all_text(result)
    points = read_csv(loose / "summary.csv")
    assert {r["parameter"] for r in points} == {"seed"}
    assert {r["value"] for r in points} == {"nan"}
    stats = read_csv(loose / "summary_stats.csv")
    assert len(stats) == len(sw.grid(0.5)) + 1 and {r["n"] for r in stats} == {"2"}
    assert not (loose / "power_law.csv").exists()
    plan, skipped = sw.plan_from_runs(str(loose))
    assert [p.label for p in plan] == [f"seed = {p.seed}" for p in plan] and skipped == []
    assert [p.replica for p in plan] == [0, 1]


def test_folder_of_runs_differing_in_several_keys_is_refused(speed, base, tmp_path):
    loose = tmp_path / "mixed"
    loose.mkdir()
    shutil.copy(speed["out"] / SPEED_FILES[0], loose)
    other = invoke("run", base, "-o", loose / "other.h5", "-q", "--set", "network.n_t=4")
    assert other.exit_code == 0, all_text(other)
    msg = assert_user_error(invoke("sweep", "summarize", loose), "the runs differ in 3 config keys")
    assert "network.n_t" in msg and "compress.mode" in msg and "compress.speed" in msg
    assert not (loose / "summary.csv").exists()


def test_folder_without_runs_is_a_user_error(tmp_path):
    (tmp_path / "x.h5").write_bytes(b"junk")
    assert_user_error(
        invoke("sweep", "summarize", tmp_path), "not a sweep directory", "no finished"
    )


def test_folder_of_an_f_y_sweep_has_one_parameter(base, tmp_path):
    # model.F_y_slide and model.F_y_end follow a defaulted model.F_y: not keys of their own
    out = tmp_path / "fy"
    result = invoke("sweep", "param", "model.F_y", base, "--values", "0.1,0.2", "--out", out, "-q")
    assert result.exit_code == 0, all_text(result)
    cfgs = [stored_config(out / f"F_y-{v}.h5") for v in ("0.1", "0.2")]
    assert set(cfgs[0].changes(cfgs[1])) >= {"model.F_y", "model.F_y_slide", "model.F_y_end"}
    (out / "sweep.json").unlink()
    plan, skipped = sw.plan_from_runs(str(out))
    assert [(p.parameter, p.value) for p in plan] == [("model.F_y", 0.1), ("model.F_y", 0.2)]
    assert skipped == []
    assert not (out / "power_law.csv").exists()  # not a rate or speed sweep
