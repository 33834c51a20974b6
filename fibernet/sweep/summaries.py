"""Sweep summaries: the finished points' results on one d/d0 grid.

:func:`summarize` reads every complete point file of a plan and writes
``summary.csv`` (one row per point and grid value, plus each run's last sample),
``summary_stats.csv`` (mean and spread over replicas) and ``summary.h5`` (both
tables, each column with its unit and description). The formats are described
in ``docs/batch.md``.
"""

from __future__ import annotations

import csv
import io
import os
import uuid

import numpy as np

from .. import __version__
from ..config import Config
from ..errors import one_line
from ..output import read
from ..vocabulary import OBSERVABLES, Stage
from .plans import Point, SweepError, _write_atomic, point_status

SUMMARY_CSV = "summary.csv"
STATS_CSV = "summary_stats.csv"
SUMMARY_H5 = "summary.h5"

# the observables of the summary, interpolated to the d/d0 grid (their units are the
# registry's, fibernet.vocabulary)
SUMMARY_OBSERVABLES = ("sigma_c", "Z_mean", "nodes")
# a_zz: the press-axis component of the strands' orientation tensor (observable
# "orientation"); NaN for files written before it was recorded
POINT_COLUMNS = ("parameter", "value", "seed", "d_over_d0", *SUMMARY_OBSERVABLES, "a_zz")
STATS_COLUMNS = (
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
)

GRID_STEP = 0.05


def grid(d_final: float) -> list[float]:
    """0.95, 0.90, ... down to the last value not below ``d_final``."""
    out = []
    k = 1
    while True:
        g = round(1.0 - GRID_STEP * k, 10)
        if g <= 0 or g < d_final - 1e-9:
            return out
        out.append(g)
        k += 1


def file_rows(data: dict, parameter: str) -> list[dict]:
    """Summary rows of one run read with :func:`fibernet.output.read`.

    Grid rows interpolate linearly in d/d0 between the compression stage's samples,
    preceded by the last relaxation sample, which is the state at d/d0 = 1. The
    last row is the run's last sample as it is (``at_end``): the end of
    compression, or of the hold stage when there is one.
    """
    cfg = Config.from_toml(data["config_toml"], "<stored config>")
    obs = data["observables"]
    stage = np.asarray(obs["stage"]["value"])
    d = np.asarray(obs["d_over_d0"]["value"], dtype=float)
    q = {name: np.asarray(obs[name]["value"], dtype=float) for name in SUMMARY_OBSERVABLES}
    q["a_zz"] = (
        np.asarray(obs["orientation"]["value"], dtype=float)[:, 2, 2]
        if "orientation" in obs
        else np.full(d.shape, np.nan)
    )
    comp = np.nonzero(stage == Stage.COMPRESS)[0]
    if comp.size == 0:
        raise SweepError("no compression-stage samples")
    relax = np.nonzero(stage == Stage.RELAX)[0]
    idx = np.concatenate([relax[-1:], comp])
    # np.interp wants increasing x; d/d0 falls during compression.
    x = d[idx][::-1]
    common = {"parameter": parameter, "value": float(cfg.get(parameter)), "seed": int(data["seed"])}
    rows = []
    for g in grid(cfg.compress.d_final):
        row = dict(common, d_over_d0=g, at_end=0)
        for name, y in q.items():
            row[name] = float(np.interp(g, x, y[idx][::-1]))
        rows.append(row)
    end = dict(common, d_over_d0=float(d[-1]), at_end=1)
    for name, y in q.items():
        end[name] = float(y[-1])
    rows.append(end)
    return rows


def collect(plan: list[Point]) -> tuple[list[dict], list[tuple[Point, str]]]:
    """(rows of every finished point, [(point, why it is left out)])."""
    rows: list[dict] = []
    problems: list[tuple[Point, str]] = []
    for p in plan:
        state, detail = point_status(p.config, p.path)
        if state != "complete":
            problems.append((p, detail or ("no file" if state == "missing" else "file incomplete")))
            continue
        try:
            point_rows = file_rows(read(p.path), p.parameter)
        except Exception as e:
            problems.append((p, f"cannot summarize {p.path} ({one_line(e, typed=True)})"))
            continue
        for row in point_rows:
            row["replica"] = p.replica
        rows.extend(point_rows)
    return rows, problems


def stats(rows: list[dict]) -> list[dict]:
    """Mean and spread over replicas, per value and grid row (the end rows apart)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        key = (r["parameter"], r["value"], r["at_end"], None if r["at_end"] else r["d_over_d0"])
        groups.setdefault(key, []).append(r)
    out = []
    for (parameter, value, at_end, _), members in groups.items():
        sig = np.array([m["sigma_c"] for m in members])
        azz = np.array([m["a_zz"] for m in members])
        out.append(
            {
                "parameter": parameter,
                "value": value,
                "d_over_d0": float(np.mean([m["d_over_d0"] for m in members])),
                "n": len(members),
                "sigma_c_mean": float(sig.mean()),
                # sample standard deviation; undefined (NaN) for a single replica
                "sigma_c_std": float(sig.std(ddof=1)) if len(members) > 1 else float("nan"),
                "Z_mean_mean": float(np.mean([m["Z_mean"] for m in members])),
                "nodes_mean": float(np.mean([m["nodes"] for m in members])),
                "a_zz_mean": float(azz.mean()),
                "a_zz_std": float(azz.std(ddof=1)) if len(members) > 1 else float("nan"),
                "at_end": at_end,
            }
        )
    return out


def _csv_text(rows: list[dict], columns) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([repr(r[c]) if isinstance(r[c], float) else r[c] for c in columns])
    return buf.getvalue()


def _unit(name: str) -> str:
    return OBSERVABLES[name].unit


_COLUMN_DOCS = {
    "parameter": ("", "swept config key"),
    "value": ("", "value of the swept key"),
    "seed": ("", "random seed of the run"),
    "replica": ("", "replica number of the value (0 when there is one replica)"),
    "d_over_d0": (
        _unit("d_over_d0"),
        "compression ratio d/d0: the grid value, or the last sample's where at_end",
    ),
    "at_end": ("", "1 for the run's last sample, 0 for an interpolated grid value"),
    "sigma_c": (_unit("sigma_c"), "compressive stress"),
    "Z_mean": (_unit("Z_mean"), "mean slip-links per fiber in the network"),
    "nodes": (_unit("nodes"), "number of slip-links (interpolated between samples)"),
    "n": ("", "number of replicas averaged"),
    "sigma_c_mean": (_unit("sigma_c"), "compressive stress, mean over replicas"),
    "sigma_c_std": (
        _unit("sigma_c"),
        "compressive stress, sample standard deviation over replicas",
    ),
    "Z_mean_mean": (_unit("Z_mean"), "mean slip-links per fiber, mean over replicas"),
    "nodes_mean": (_unit("nodes"), "number of slip-links, mean over replicas"),
    "a_zz": (
        _unit("orientation"),
        "press-axis component a_zz of the strands' orientation tensor (NaN: not recorded)",
    ),
    "a_zz_mean": (_unit("orientation"), "a_zz, mean over replicas"),
    "a_zz_std": (_unit("orientation"), "a_zz, sample standard deviation over replicas"),
}


def _h5_table(group, rows: list[dict], columns) -> None:
    import h5py

    for c in columns:
        values = [r[c] for r in rows]
        if c == "parameter":
            ds = group.create_dataset(
                c,
                data=np.array(values, dtype=object),
                dtype=h5py.string_dtype(),
                shape=(len(values),),
            )
        elif c in ("seed", "n", "replica", "at_end"):
            ds = group.create_dataset(
                c, data=np.array(values, dtype=np.int64), shape=(len(values),)
            )
        else:
            ds = group.create_dataset(
                c, data=np.array(values, dtype=np.float64), shape=(len(values),)
            )
        unit, description = _COLUMN_DOCS[c]
        ds.attrs["unit"] = unit
        ds.attrs["description"] = description


def write_summary(out_dir: str, plan: list[Point], rows: list[dict]) -> list[str]:
    """Write summary.csv, summary_stats.csv and summary.h5; returns their paths."""
    import h5py

    st = stats(rows)
    csv_path = os.path.join(out_dir, SUMMARY_CSV)
    stats_path = os.path.join(out_dir, STATS_CSV)
    h5_path = os.path.join(out_dir, SUMMARY_H5)
    _write_atomic(csv_path, _csv_text(rows, POINT_COLUMNS))
    _write_atomic(stats_path, _csv_text(st, STATS_COLUMNS))
    tmp = f"{h5_path}.{os.getpid()}.{uuid.uuid4().hex[:6]}.tmp"
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = "fibernet-sweep-summary"
        f.attrs["fibernet_version"] = __version__
        f.attrs["parameter"] = plan[0].parameter if plan else ""
        f.attrs["values"] = np.array(list(dict.fromkeys(p.value for p in plan)), dtype=np.float64)
        f.attrs["replicas"] = np.int64(max((p.replica for p in plan), default=0) + 1)
        f.attrs["points_planned"] = np.int64(len(plan))
        f.attrs["points_summarized"] = np.int64(len({(r["value"], r["replica"]) for r in rows}))
        f.attrs["grid_step"] = GRID_STEP
        f.attrs["description"] = (
            "points: one row per point, replica and d/d0 grid value plus the "
            "run's last sample (at_end = 1); stats: mean and spread over replicas"
        )
        _h5_table(f.create_group("points"), rows, POINT_COLUMNS + ("replica", "at_end"))
        _h5_table(f.create_group("stats"), st, STATS_COLUMNS + ("at_end",))
    os.replace(tmp, h5_path)
    return [csv_path, stats_path, h5_path]


def summarize(plan: list[Point], out_dir: str) -> tuple[list[str], list[tuple[Point, str]]]:
    """Build the summary from the plan's finished files: (paths written, points left out)."""
    rows, problems = collect(plan)
    return write_summary(out_dir, plan, rows), problems
