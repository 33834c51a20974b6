"""Sweep summaries: the finished points' results on one d/d0 grid.

:func:`summarize` reads every complete point file of a plan and writes
``summary.csv`` (one row per point and grid value, plus each run's last sample),
``summary_stats.csv`` (mean and spread over replicas) and ``summary.h5`` (both
tables, each column with its unit and description); for a rate or speed sweep
also ``power_law.csv`` (:func:`power_law`: the index m of sigma_c ~ value^m at
each d/d0). The formats are described in ``docs/batch.md``; :func:`read_summary`
and :func:`read_power_law` read them back.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import uuid

import numpy as np

from .. import __version__
from ..config import Config
from ..errors import one_line
from ..output import read
from ..vocabulary import OBSERVABLES, Stage
from .plans import Point, SweepError, _write_atomic, format_value, point_status

SUMMARY_CSV = "summary.csv"
STATS_CSV = "summary_stats.csv"
SUMMARY_H5 = "summary.h5"
POWER_LAW_CSV = "power_law.csv"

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

# the press rate and speed: sweeps whose summary gets power_law.csv, the index of
# sigma_c ~ value^m being the question a rate study asks
POWER_LAW_PARAMETERS = ("compress.rate", "compress.speed")
# kind "local": one neighbouring pair of values; kind "fit": all values
POWER_LAW_COLUMNS = (
    "parameter",
    "d_over_d0",
    "kind",
    "value_lo",
    "value_hi",
    "n_values",
    "n_replicas",
    "m",
    "m_se",
    "m_std",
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


def file_rows(data: dict, parameter: str, value: float | None = None) -> list[dict]:
    """Summary rows of one run read with :func:`fibernet.output.read`.

    ``value``: the swept value of the rows (default: the stored config's value of
    ``parameter``; NaN for a folder of replicas, :func:`plan_from_runs`).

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
    if value is None:
        value = float(cfg.get(parameter))
    common = {"parameter": parameter, "value": float(value), "seed": int(data["seed"])}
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
            problems.append((p, detail or _unfinished(p.path, state)))
            continue
        try:
            point_rows = file_rows(read(p.path), p.parameter, p.value)
        except Exception as e:
            problems.append((p, f"cannot summarize {p.path} ({one_line(e, typed=True)})"))
            continue
        for row in point_rows:
            row["replica"] = p.replica
        rows.extend(point_rows)
    return rows, problems


def _unfinished(path: str, state: str) -> str:
    """Why a missing or unfinished point is left out: with its checkpoint's place
    where it has one (the sweep run again goes on from there)."""
    from ..checkpoint import CheckpointError, path_for, peek

    try:
        found = peek(path_for(path))
    except CheckpointError:
        found = None
    if found is not None:
        return f"stopped at {found.where}, with a checkpoint (the sweep run again goes on)"
    return "no file" if state == "missing" else "file incomplete"


def _same(value: float):
    """A grouping key for a value: NaN (a folder of replicas) equal to itself."""
    return "nan" if math.isnan(value) else value


def stats(rows: list[dict]) -> list[dict]:
    """Mean and spread over replicas, per value and grid row (the end rows apart)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        key = (
            r["parameter"],
            _same(r["value"]),
            r["at_end"],
            None if r["at_end"] else r["d_over_d0"],
        )
        groups.setdefault(key, []).append(r)
    out = []
    for (parameter, _, at_end, _), members in groups.items():
        value = members[0]["value"]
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


def _ln(x: float) -> float:
    """ln x; NaN where x <= 0 (or NaN), the log being undefined there."""
    return math.log(x) if x > 0 else math.nan


def _fit(x, y) -> tuple[float, float]:
    """(m, se): slope of the least-squares line y = a + m x and its standard error.

    m = sum (x - <x>)(y - <y>) / Sxx with Sxx = sum (x - <x>)^2, and
    se = sqrt(sum e^2 / (N - 2) / Sxx), e the residuals: the regression's standard
    error, NaN for N = 2 (the line meets both points; no degree of freedom is left).
    Both NaN for N < 2 or where any x or y is NaN.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size < 2 or not (np.isfinite(x).all() and np.isfinite(y).all()):
        return math.nan, math.nan
    xc = x - x.mean()
    sxx = float(xc @ xc)
    m = float(xc @ (y - y.mean())) / sxx
    if x.size < 3:
        return m, math.nan
    e = y - y.mean() - m * xc
    return m, math.sqrt(float(e @ e) / (x.size - 2) / sxx)


def _replica_spread(x, by_value: dict, values: list) -> tuple[float, int]:
    """(spread, replicas): sample standard deviation (ddof = 1) of the slopes fitted to
    each replica number present at every one of ``values`` on its own; NaN for fewer
    than two such replicas, or where a replica has sigma_c <= 0 at one of them."""
    common = set.intersection(*(set(by_value[v]) for v in values))
    slopes = [_fit(x, [_ln(by_value[v][r]) for v in values])[0] for r in sorted(common)]
    return (float(np.std(slopes, ddof=1)) if len(slopes) > 1 else math.nan), len(slopes)


def power_law(rows: list[dict]) -> list[dict]:
    """The index m of sigma_c ~ value^m at each d/d0 of the grid: power_law.csv's rows.

    ``rows``: point rows as :func:`collect` returns them (with ``replica`` and
    ``at_end``; the end rows are not used). At each grid value d/d0, in the order of
    the summary (0.95 first), with the values v_1 < ... < v_N summarized there and
    S(v) the mean of sigma_c over v's replicas (as ``sigma_c_mean`` of :func:`stats`):

    * one ``local`` row per neighbouring pair: m = (ln S(v_i+1) - ln S(v_i)) /
      (ln v_i+1 - ln v_i); ``m_se`` NaN;
    * one ``fit`` row: m, ``m_se`` = the least-squares slope of ln S against ln v over
      all N values and its standard error from the residuals (:func:`_fit`; NaN for
      N = 2, and both NaN for N < 2).

    ``m_std`` is the spread over replicas: the same slope fitted to each replica
    number on its own (replicas present at every value of the row, ``n_replicas``
    of them), their sample standard deviation; NaN for one replica. Where any
    sigma_c a number uses is <= 0 (at small strain, or noise) the log is undefined
    and the number is NaN. Slopes are dimensionless.
    """
    grid_rows = [r for r in rows if not r["at_end"]]
    by_d: dict[float, dict[float, dict[int, float]]] = {}
    for r in grid_rows:
        by_d.setdefault(r["d_over_d0"], {}).setdefault(r["value"], {})[r["replica"]] = r["sigma_c"]
    out = []
    for d in sorted(by_d, reverse=True):
        by_value = by_d[d]
        values = sorted(by_value)
        x = [_ln(v) for v in values]
        # the replica mean, as stats() takes it
        y = [_ln(float(np.mean(list(by_value[v].values())))) for v in values]
        spans = [("local", i, i + 2) for i in range(len(values) - 1)]
        for kind, i, j in [*spans, ("fit", 0, len(values))]:
            m, se = _fit(x[i:j], y[i:j])
            spread, n_replicas = _replica_spread(x[i:j], by_value, values[i:j])
            out.append(
                {
                    "parameter": grid_rows[0]["parameter"],
                    "d_over_d0": d,
                    "kind": kind,
                    "value_lo": values[i],
                    "value_hi": values[j - 1],
                    "n_values": j - i,
                    "n_replicas": n_replicas,
                    "m": m,
                    "m_se": se,
                    "m_std": spread,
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
    """Write summary.csv, summary_stats.csv and summary.h5, and power_law.csv for a
    rate or speed sweep (:data:`POWER_LAW_PARAMETERS`); returns their paths."""
    import h5py

    st = stats(rows)
    parameter = plan[0].parameter if plan else ""
    csv_path = os.path.join(out_dir, SUMMARY_CSV)
    stats_path = os.path.join(out_dir, STATS_CSV)
    h5_path = os.path.join(out_dir, SUMMARY_H5)
    power_path = os.path.join(out_dir, POWER_LAW_CSV)
    check_summary_names(out_dir, parameter)
    _write_atomic(csv_path, _csv_text(rows, POINT_COLUMNS))
    _write_atomic(stats_path, _csv_text(st, STATS_COLUMNS))
    tmp = f"{h5_path}.{os.getpid()}.{uuid.uuid4().hex[:6]}.tmp"
    f = h5py.File(tmp, "w-")  # a new file, or an error: ours to remove
    try:
        with f:
            f.attrs["format"] = "fibernet-sweep-summary"
            f.attrs["fibernet_version"] = __version__
            f.attrs["parameter"] = parameter
            values = {_same(p.value): p.value for p in plan}
            f.attrs["values"] = np.array(list(values.values()), dtype=np.float64)
            f.attrs["replicas"] = np.int64(max((p.replica for p in plan), default=0) + 1)
            f.attrs["points_planned"] = np.int64(len(plan))
            f.attrs["points_summarized"] = np.int64(
                len({(_same(r["value"]), r["replica"]) for r in rows})
            )
            f.attrs["grid_step"] = GRID_STEP
            f.attrs["description"] = (
                "points: one row per point, replica and d/d0 grid value plus the "
                "run's last sample (at_end = 1); stats: mean and spread over replicas"
            )
            _h5_table(f.create_group("points"), rows, POINT_COLUMNS + ("replica", "at_end"))
            _h5_table(f.create_group("stats"), st, STATS_COLUMNS + ("at_end",))
        os.replace(tmp, h5_path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise
    paths = [csv_path, stats_path, h5_path]
    if parameter in POWER_LAW_PARAMETERS:
        paths.append(power_path)
        _write_atomic(paths[-1], _csv_text(power_law(rows), POWER_LAW_COLUMNS))
    elif _is_power_law_csv(power_path):
        # an earlier sweep's, of a rate or a speed, that this one replaced (--force):
        # left beside this summary it would be read as this sweep's
        os.remove(power_path)
    return paths


def check_summary_names(out_dir: str, parameter: str) -> None:
    """:class:`SweepError` where a file at the name of a summary a sweep of
    ``parameter`` writes in ``out_dir`` is not one fibernet wrote (a user's
    ``summary.csv``): the summary is never written over it."""
    power = (POWER_LAW_CSV,) if parameter in POWER_LAW_PARAMETERS else ()
    for name in (SUMMARY_CSV, STATS_CSV, SUMMARY_H5, *power):
        path = os.path.join(out_dir, name)
        if os.path.lexists(path) and not _is_ours(path):
            raise SweepError(
                f"{path} is not a summary fibernet wrote, and the summary is written "
                f"there; move it or choose another --out (nothing was written)"
            )


# the headers summary.csv and summary_stats.csv had before the orientation (a_zz)
_EARLIER = {
    SUMMARY_CSV: tuple(c for c in POINT_COLUMNS if c != "a_zz"),
    STATS_CSV: tuple(c for c in STATS_COLUMNS if not c.startswith("a_zz")),
}


def _header(columns) -> bytes:
    return (",".join(columns) + "\n").encode()


def _is_ours(path: str) -> bool:
    """Whether the summary file ``path`` (by its name) is one fibernet wrote: its own
    header (this version's or an earlier one's) or signature, or what a crash or a
    full disk leaves of one (:func:`fibernet.output.reader.looks_damaged`). A user's
    CSV that merely begins ``parameter,value`` is not."""
    from ..config import HDF5_SIGNATURE
    from ..output.reader import looks_damaged

    name = os.path.basename(path)
    if name == SUMMARY_H5:
        return (
            describe_summary(path) is not None
            or looks_damaged(path, HDF5_SIGNATURE)
            or (_hdf5_unreadable(path))
        )
    columns = {SUMMARY_CSV: POINT_COLUMNS, STATS_CSV: STATS_COLUMNS}.get(name, POWER_LAW_COLUMNS)
    headers = [_header(columns)] + ([_header(_EARLIER[name])] if name in _EARLIER else [])
    from ..output.reader import file_head

    first = file_head(path)  # None for a FIFO (its open would wait) or an unreadable file
    if first is None:
        return False
    head = first.split(b"\n", 1)[0] + b"\n"
    return head in [h.replace(b"\n", b"\r\n") for h in headers] + headers or any(
        looks_damaged(path, h) for h in headers
    )


def _hdf5_unreadable(path: str) -> bool:
    """An HDF5 file that cannot be opened (damaged: a cut-short summary of ours)."""
    import h5py

    from ..output.reader import file_head

    if file_head(path, 1) is None:
        return False
    try:
        if not h5py.is_hdf5(path):
            return False
        h5py.File(path, "r", locking=False).close()
    except OSError:
        return True
    return False


def _is_power_law_csv(path: str) -> bool:
    """Whether ``path`` is a power_law.csv as :func:`write_summary` writes it."""
    try:
        with open(path, encoding="utf-8") as f:
            head = f.readline()
    except (OSError, UnicodeDecodeError):
        return False
    return head == _csv_text([], POWER_LAW_COLUMNS).splitlines(keepends=True)[0]


def read_summary(out_dir: str) -> dict:
    """``{"parameter": key, "points": rows, "stats": rows}`` of ``out_dir/summary.h5``:
    the rows :func:`collect` and :func:`stats` made (with ``replica``, ``at_end``).
    :class:`SweepError` (one line) where there is none or it cannot be read."""
    import h5py

    path = os.path.join(out_dir, SUMMARY_H5)
    if not os.path.isfile(path):
        raise SweepError(
            f"{out_dir}: no {SUMMARY_H5}; make it with: fibernet sweep summarize {out_dir}"
        )
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != "fibernet-sweep-summary":
                raise SweepError(f"{path}: not a fibernet sweep summary")
            tables = {}
            for name in ("points", "stats"):
                columns = {}
                for c, ds in f[name].items():
                    v = ds[()]
                    columns[c] = [
                        x.decode() if isinstance(x, bytes) else x.item() for x in np.atleast_1d(v)
                    ]
                n = len(next(iter(columns.values()), []))
                tables[name] = [{c: columns[c][i] for c in columns} for i in range(n)]
            parameter = str(f.attrs["parameter"])
    except SweepError:
        raise
    except Exception as e:
        raise SweepError(f"{path}: cannot read ({one_line(e, typed=True)})") from None
    return {"parameter": parameter, **tables}


def describe_summary(path: str) -> list[str] | None:
    """The lines ``fibernet inspect`` prints for a ``summary.h5`` (what was swept, the
    points it covers), or None for any other file."""
    import h5py

    from ..output.reader import file_head

    if file_head(path, 1) is None:  # a FIFO (h5py's open would wait on it), a directory
        return None
    try:
        # without HDF5's lock: a notebook holding it open must not make it someone else's
        with h5py.File(path, "r", locking=False) as f:
            if f.attrs.get("format") != "fibernet-sweep-summary":
                return None
            a = dict(f.attrs)
            rows = len(next(iter(f["points"].values()))) if len(f.get("points", {})) else 0
    except (OSError, KeyError, TypeError, ValueError):  # not HDF5, or damaged
        return None
    parameter = str(a.get("parameter", "?"))
    values = ", ".join(
        format_value(parameter, float(v)) for v in np.atleast_1d(a.get("values", []))
    )
    return [
        f"file       : {path}: fibernet sweep summary of {a.get('parameter', '?')} "
        f"(fibernet {a.get('fibernet_version', '?')})",
        f"points     : {a.get('points_summarized', '?')} of {a.get('points_planned', '?')} "
        f"summarized; values {values}; {a.get('replicas', '?')} replica(s)",
        f"tables     : /points ({rows} rows, on a d/d0 grid of step {a.get('grid_step', '?')}), "
        f"/stats (mean and spread over replicas); the same as {SUMMARY_CSV} and {STATS_CSV}",
    ]


def read_power_law(out_dir: str) -> list[dict]:
    """The rows of ``out_dir/power_law.csv`` (:func:`power_law`'s); :class:`SweepError`
    (one line) where there is none or it cannot be read."""
    path = os.path.join(out_dir, POWER_LAW_CSV)
    text = {"parameter", "kind"}
    counts = {"n_values", "n_replicas"}
    try:
        with open(path, newline="", encoding="utf-8") as f:
            table = list(csv.DictReader(f))
        if table and set(table[0]) != set(POWER_LAW_COLUMNS):
            raise ValueError(f"columns {', '.join(table[0])}")
        return [
            {
                c: r[c] if c in text else int(r[c]) if c in counts else float(r[c])
                for c in POWER_LAW_COLUMNS
            }
            for r in table
        ]
    except FileNotFoundError:
        raise SweepError(f"{out_dir}: no {POWER_LAW_CSV}") from None
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise SweepError(f"{path}: cannot read ({one_line(e, typed=True)})") from None


def summarize(plan: list[Point], out_dir: str) -> tuple[list[str], list[tuple[Point, str]]]:
    """Build the summary from the plan's finished files: (paths written, points left out)."""
    rows, problems = collect(plan)
    return write_summary(out_dir, plan, rows), problems
