"""Sweep plans: what a sweep runs, and where its files go.

A plan is a list of :class:`Point` s, each a complete config (the base config with
the swept key and the seed changed) and the file it writes. The plan is recorded in
the directory's ``sweep.json`` (:func:`write_manifest`) so that it can be rebuilt
from the directory alone (:func:`plan_from_directory`); a folder of runs made by
hand, without one, gives the plan its files would have had (:func:`plan_from_runs`).
:func:`point_status` says whether a point's file is missing, unfinished, finished,
or another config's.

Any numeric key that changes results can be swept (:func:`sweepable`); ``length``,
``rate`` and ``speed`` are the named sweeps of :data:`PARAMETERS`.
"""

from __future__ import annotations

import contextlib
import glob
import json
import math
import os
import struct
import uuid
import zlib
from dataclasses import dataclass

import numpy as np

from .. import __version__
from ..config import Config, ConfigError, _unknown_dotted
from ..errors import one_line
from ..output import OutputError, file_kind, is_complete, read
from ..schema import FIELDS, FLOAT, INT, OPT_FLOAT, SCHEMA


def short_name(key: str) -> str:
    """The key's last part (``"network.n_t"`` -> ``"n_t"``): file names and labels."""
    return key.rpartition(".")[2]


# the named sweeps (`fibernet sweep length|rate|speed`); `sweep param KEY` takes any
# key that sweepable() accepts
PARAMETERS = {"length": "network.n_t", "rate": "compress.rate", "speed": "compress.speed"}
SHORT_NAMES = {key: short_name(key) for key in PARAMETERS.values()}
# press rates and speeds are swept over decades: their values are written in
# exponent form (rate-1e-02.h5), every other key's as the shortest repr (n_t-10.h5)
EXPONENT_FORM = ("compress.rate", "compress.speed")
# keys a point sets along with the swept one: compress.speed is the press's only
# in speed mode, so a speed sweep presses at constant speed whatever its base says
IMPLIED = {"compress.speed": {"compress.mode": "speed"}}
NUMERIC_KINDS = (FLOAT, INT, OPT_FLOAT)
# the "parameter" of a folder of runs that differ in nothing but their seeds
# (plan_from_runs): one group of replicas, value NaN
SEED = "seed"

MANIFEST = "sweep.json"
# points one sweep may have: more is a typo (a batch system's array takes tens of
# thousands at most), and each costs a Config in memory
MAX_POINTS = 100_000


class SweepError(Exception):
    """A problem with a sweep's inputs or directory; ``str(e)`` is one line."""


@dataclass(frozen=True)
class Point:
    """One run of a sweep. ``index`` is its place in the plan (the SLURM task id)."""

    index: int
    parameter: str
    value: float
    replica: int
    seed: int
    config: Config
    path: str

    @property
    def label(self) -> str:
        if math.isnan(self.value):  # a folder of replicas of one config (plan_from_runs)
            return f"seed = {self.seed}"
        text = f"{short_name(self.parameter)} = {format_value(self.parameter, self.value)}"
        if os.path.basename(self.path).endswith(f"_r{self.replica}.h5"):
            text += f" replica {self.replica}"
        return text


def parse_values(text: str) -> list[float]:
    """``"3,5,10"`` -> ``[3.0, 5.0, 10.0]``; raises :class:`SweepError` on anything else."""
    items = [item.strip() for item in str(text).split(",")]
    if not any(items):
        raise SweepError("--values: expected a comma-separated list of numbers, got nothing")
    values: list[float] = []
    for item in items:
        if not item:
            raise SweepError(f"--values {text}: empty item")
        try:
            v = float(item)
        except ValueError:
            raise SweepError(f"--values {text}: {item!r} is not a number") from None
        if not math.isfinite(v):
            raise SweepError(f"--values {text}: {item!r} is not a finite number")
        if v in values:
            raise SweepError(f"--values {text}: {item} is given twice")
        values.append(v)
    return values


def format_value(parameter: str, value: float) -> str:
    """Shortest text that reads back as exactly ``value``: ``10``, ``2.5``, ``1e-02``.

    Rates and speeds (:data:`EXPONENT_FORM`) take exponent form with as few digits as
    round-tripping needs, so distinct values always get distinct names, whatever
    else is in the sweep.
    """
    value = float(value)
    if parameter in EXPONENT_FORM:
        for digits in range(17):
            text = f"{value:.{digits}e}"
            if float(text) == value:
                return text
    text = repr(value)
    return text[:-2] if text.endswith(".0") else text


def point_filename(parameter: str, value: float, replica: int = 0, replicas: int = 1) -> str:
    """``n_t-10.h5``, ``rate-1e-02.h5``, ``F_y_slide-0.001_r1.h5``: the key's last part
    (two keys sharing it never meet in one sweep directory) and the value."""
    stem = f"{short_name(parameter)}-{format_value(parameter, value)}"
    return f"{stem}_r{replica}.h5" if replicas > 1 else f"{stem}.h5"


def derive_seed(base_seed: int, parameter: str, value: float, replica: int) -> int:
    """Seed of one point, in [0, 2**32 - 1].

    A function of (base seed, parameter, value, replica) only, so a point keeps its
    seed when values are added, removed or reordered, and a rerun redoes the same run.
    """
    bits = struct.unpack("<Q", struct.pack("<d", float(value)))[0]
    entropy = [
        int(base_seed) & 0xFFFFFFFF,
        int(base_seed) >> 32,
        zlib.crc32(parameter.encode()),
        bits & 0xFFFFFFFF,
        bits >> 32,
        int(replica),
    ]
    return int(np.random.SeedSequence(entropy).generate_state(1, np.uint32)[0])


def _numeric_problem(key: str) -> str | None:
    """Why ``key`` cannot be a sweep's parameter, or None: it must be a known, numeric
    key that changes results and is not the seed (each point derives its own)."""
    if key not in FIELDS:
        return _unknown_dotted(key)
    f = FIELDS[key]
    if key == SEED:
        return "each point's seed is derived from it; use --replicas for runs that differ in seed"
    if f.kind not in NUMERIC_KINDS:
        return f"it takes a {f.type_text}, not a number (sweeps take float or integer keys)"
    if f.neutral:
        # Field.neutral: every value would compute the same run, bit for bit
        return "it does not change results (every point would compute the same run)"
    return None


def sweepable(key: str) -> str:
    """``key`` if a sweep can vary it, else :class:`SweepError` naming it (one line)."""
    problem = _numeric_problem(key)
    if problem:
        raise SweepError(f"cannot sweep {key}: {problem}")
    return key


def _check_base(base: Config, parameter: str) -> None:
    """Refuse a base config in which ``parameter`` changes nothing."""
    if parameter == "network.n_t" and base.network.n_t_file:
        # the lengths are the file's: every point would be the same charge
        raise SweepError(
            f"cannot sweep network.n_t: the base config takes its lengths from network.n_t_file "
            f"({base.network.n_t_file}), which network.n_t does not change"
        )
    if parameter == "compress.rate" and base.compress.mode != "rate":
        # a constant-speed press ignores compress.rate: every point the same run
        raise SweepError(
            f"cannot sweep compress.rate: the base config presses at constant speed "
            f'(compress.mode = "{base.compress.mode}"), which compress.rate does not change; '
            f"sweep speed, or --set compress.mode=rate"
        )


def _point_value(parameter: str, v: float):
    """The value as the config takes it: an integer key's as an int."""
    if FIELDS[parameter].kind == INT:
        if not float(v).is_integer():
            raise SweepError(f"{parameter} = {v!r}: expected an integer")
        return int(v)
    return v


def make_plan(base: Config, parameter: str, values, out_dir: str, replicas: int = 1) -> list[Point]:
    """Points in order: values as given, replicas of each value together.

    Each point is ``base`` with ``parameter`` set to the value, its seed from
    :func:`derive_seed`, and the keys :data:`IMPLIED` by the parameter.
    """
    sweepable(parameter)
    if replicas < 1:
        raise SweepError(f"--replicas: expected at least 1, got {replicas}")
    _check_base(base, parameter)
    values = [float(v) for v in values]
    if len(set(values)) != len(values):
        raise SweepError("the same value is given twice")
    if len(values) * replicas > MAX_POINTS:
        # each point is a Config in memory: 1e8 replicas took gigabytes before a word
        raise SweepError(
            f"--values x --replicas: {len(values)} x {replicas} = {len(values) * replicas} "
            f"points, more than the {MAX_POINTS} one sweep may have"
        )
    implied = IMPLIED.get(parameter, {})
    points: list[Point] = []
    for v in values:
        given = _point_value(parameter, v)
        for r in range(replicas):
            seed = derive_seed(base.seed, parameter, v, r)
            try:
                cfg = base.replace(**{**implied, parameter: given, "seed": seed})
            except ConfigError as e:
                raise SweepError(
                    f"{parameter} = {format_value(parameter, v)}: {e.message}"
                ) from None
            path = os.path.join(out_dir, point_filename(parameter, v, r, replicas))
            points.append(Point(len(points), parameter, v, r, seed, cfg, path))
    return points


def check_plan(plan: list[Point], runs=None) -> list[str]:
    """Every point through :func:`fibernet.limits.check` before anything is written;
    the memory test only for the points this process runs (``runs``: their indices,
    None for all): an array task's memory is its own point's, and ``--count`` or
    ``--list`` on a login node runs none.

    Raises :class:`SweepError` naming the first point refused (a point too big for this
    machine, a degenerate box at one n_t, a dt too long for one rate). Returns the
    points' warnings, each once: prefixed with its value, or with "every point" when
    all points share it; replicas of a value share theirs.
    """
    from .. import limits

    found: dict[str, list[str]] = {}
    values = []
    for p in plan:
        try:
            here = runs is None or p.index in runs
            notes = limits.check(p.config, available=None if here else math.inf)
        except limits.LimitError as e:
            raise SweepError(f"point {p.index} ({p.label}): {e.key}: {e.message}") from None
        value = f"{short_name(p.parameter)} = {format_value(p.parameter, p.value)}"
        if value not in values:
            values.append(value)
        for note in notes:
            where = found.setdefault(note, [])
            if value not in where:
                where.append(value)
    return [
        f"{'every point' if len(where) == len(values) > 1 else ', '.join(where)}: {note}"
        for note, where in found.items()
    ]


def write_manifest(plan: list[Point], out_dir: str, base: Config, replicas: int) -> str:
    """Record the sweep in ``out_dir/sweep.json`` (atomically: array tasks race on it);
    :class:`SweepError` where a file there is not a fibernet sweep manifest."""
    p0 = plan[0]
    doc = {
        "format": "fibernet-sweep",
        "format_version": 1,
        "fibernet": __version__,
        "parameter": p0.parameter,
        "values": list(dict.fromkeys(p.value for p in plan)),
        "replicas": replicas,
        "base_seed": base.seed,
        # as a template: a derived key the base does not set (model.F_y_slide) is a
        # comment, so that the rebuilt points have it follow the swept key (model.F_y)
        "base_config_toml": base.to_toml(template=True),
        "points": [
            {
                "index": p.index,
                "value": p.value,
                "replica": p.replica,
                "seed": p.seed,
                "file": os.path.basename(p.path),
            }
            for p in plan
        ],
    }
    path = os.path.join(out_dir, MANIFEST)
    if os.path.lexists(path) and not _manifest_is_ours(out_dir):
        raise SweepError(
            f"{path} is not a sweep manifest fibernet wrote, and a sweep writes its "
            f"plan there; move it or choose another --out (nothing was written)"
        )
    _write_atomic(path, json.dumps(doc, indent=1) + "\n")
    return path


def _manifest_is_ours(out_dir: str) -> bool:
    """Whether ``out_dir``'s sweep.json is one fibernet wrote: readable as one, or
    what a crash or a full disk leaves of one (empty, zero-filled, cut short: its
    format line, or its first byte, is there). Someone else's file is not."""
    from ..output.reader import file_head, looks_damaged

    path = os.path.join(out_dir, MANIFEST)
    try:
        read_manifest(out_dir)
        return True
    except SweepError:
        pass
    head = file_head(path)
    if head is None:  # a FIFO, an unreadable file: cannot tell, never replaced
        return False
    return looks_damaged(path, b"{") or b'"format": "fibernet-sweep"' in head


def read_manifest(out_dir: str) -> dict:
    path = os.path.join(out_dir, MANIFEST)
    if os.path.isfile(out_dir):
        raise SweepError(f"{out_dir} is a file, not a sweep directory")
    if not os.path.isdir(out_dir):
        raise SweepError(f"{out_dir}: no such directory")
    if os.path.lexists(path) and not os.path.isfile(path):  # a FIFO's open would wait
        raise SweepError(f"{path}: not a sweep manifest (not a regular file)")
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except FileNotFoundError:
        raise SweepError(f"{out_dir}: not a sweep directory (no {MANIFEST})") from None
    except OSError as e:
        raise SweepError(f"{path}: cannot read ({e.strerror or one_line(e)})") from None
    except ValueError as e:  # JSON, or UTF-8: a damaged manifest or someone else's file
        raise SweepError(f"{path}: damaged or not a sweep manifest ({one_line(e)})") from None
    if not isinstance(doc, dict) or doc.get("format") != "fibernet-sweep":
        raise SweepError(f"{path}: not a fibernet sweep manifest")
    return doc


def plan_from_directory(out_dir: str) -> list[Point]:
    """The plan a sweep directory was made with, rebuilt from its ``sweep.json``."""
    doc = read_manifest(out_dir)
    path = os.path.join(out_dir, MANIFEST)
    try:
        base = Config.from_toml(doc["base_config_toml"], path)
        plan = make_plan(base, doc["parameter"], doc["values"], out_dir, int(doc["replicas"]))
    except (KeyError, TypeError, ValueError, ConfigError) as e:
        raise SweepError(f"{path}: damaged sweep manifest ({one_line(e, typed=True)})") from None
    if not plan:
        raise SweepError(f"{path}: damaged sweep manifest (no points)")
    return plan


def plan_from_runs(directory: str) -> tuple[list[Point], list[tuple[str, str, bool]]]:
    """The plan of a folder of runs made by hand (no ``sweep.json``): (points, skipped).

    Every complete fibernet file ``*.h5`` of ``directory`` (``summary.h5`` apart) is a
    point. The parameter is the one config key in which the runs differ, their seeds
    and the keys that do not change results (:meth:`Config.changes`) apart; a
    defaulted key that only follows it (``model.F_y_slide`` = ``model.F_y``) does not
    count. Points are ordered by value, then file name; the files of one value are
    its replicas 0, 1, ... Runs that differ in nothing but their seeds are replicas
    of one config: parameter :data:`SEED`, value NaN. Runs that differ in several
    keys are refused (:class:`SweepError`): a summary's rows have one swept value.

    ``skipped``: (path, why, is_run) for the files left out; ``is_run`` is True for a
    fibernet run that is not finished or cannot be read back (the summary then does
    not cover it), False for files that are not fibernet output.
    """
    from .summaries import SUMMARY_H5  # summaries imports this module

    if os.path.isfile(directory):
        raise SweepError(f"{directory} is a file, not a sweep directory")
    if not os.path.isdir(directory):
        raise SweepError(f"{directory}: no such directory")
    runs: list[tuple[str, Config, int]] = []
    skipped: list[tuple[str, str, bool]] = []
    for path in sorted(glob.glob(os.path.join(directory, "*.h5"))):
        if os.path.basename(path) == SUMMARY_H5:
            continue
        try:
            data = read(path)
        except OutputError as e:
            why = str(e).removeprefix(f"{path}: ")
            skipped.append((path, f"not a fibernet run ({why})", False))
            continue
        if not data["complete"] or not is_complete(path):
            skipped.append((path, "file incomplete", True))
            continue
        try:
            runs.append((path, Config.from_toml(data["config_toml"], path), int(data["seed"])))
        except Exception as e:  # ConfigError, or a TOML error of a damaged file
            skipped.append((path, f"unreadable stored config ({one_line(e)})", True))
    if not runs:
        unfinished = sum(is_run for _, _, is_run in skipped)
        raise SweepError(
            f"{directory}: not a sweep directory (no {MANIFEST}) and no finished fibernet "
            f"runs in it" + (f" ({unfinished} unfinished)" if unfinished else "")
        )
    configs = [c for _, c, _ in runs]
    differ = {k for c in configs[1:] for k in configs[0].changes(c)} - {SEED}
    # a key equal to the one it defaults from in every run follows it (a chain:
    # model.F_y -> F_y_slide -> F_y_end); the first key of the chain is the parameter
    follows = {
        k
        for k in differ
        if FIELDS[k].default_from in differ
        and all(c.get(k) == c.get(FIELDS[k].default_from) for c in configs)
    }
    keys = [f.key for f in SCHEMA if f.key in differ - follows]  # schema order
    if len(keys) > 1:
        raise SweepError(
            f"{directory}: the runs differ in {len(keys)} config keys ({', '.join(keys)}); "
            f"a summary takes runs that differ in one key (and their seeds): put each "
            f"series in its own directory"
        )
    if keys and _numeric_problem(keys[0]):
        raise SweepError(f"{directory}: the runs differ in {keys[0]}; {_numeric_problem(keys[0])}")
    if keys and any(c.get(keys[0]) is None for c in configs):
        raise SweepError(f"{directory}: the runs differ in {keys[0]}, which some leave unset")
    parameter = keys[0] if keys else SEED

    def group(cfg: Config) -> float:  # replicas of one config: one group, no value
        return float(cfg.get(parameter)) if keys else 0.0

    runs.sort(key=lambda run: (group(run[1]), os.path.basename(run[0])))
    points: list[Point] = []
    replicas: dict[float, int] = {}
    for path, cfg, seed in runs:
        g = group(cfg)
        r = replicas[g] = replicas.get(g, -1) + 1
        points.append(Point(len(points), parameter, g if keys else math.nan, r, seed, cfg, path))
    return points, skipped


def point_status(config: Config, path: str) -> tuple[str, str]:
    """(state, detail): state is "missing", "incomplete", "complete", "conflict" or
    "foreign".

    "conflict" is a finished file from another config (another base config or
    seed in the same directory): skipping it would pass off the wrong result and
    redoing it would destroy a result nobody asked to redo, so it needs ``--force``.
    "foreign" is a file fibernet did not write at the point's name (or its
    checkpoint's), never replaced, even with ``--force``.
    """
    from ..ownership import foreign_checkpoint

    why = foreign_checkpoint(path)
    if why:
        return "foreign", why
    if not os.path.lexists(path):
        return "missing", ""
    kind = file_kind(path)
    if kind == "foreign":
        return "foreign", (
            f"{path} is not a fibernet run (a file fibernet did not write, at this point's "
            f"name); move it or choose another --out"
        )
    if kind == "newer":  # a result this version cannot read: never redone over
        return "foreign", (
            f"{path} was written by a newer fibernet, which this one cannot read; run the "
            f"sweep with that version, or choose another --out"
        )
    if kind != "complete":
        return "incomplete", ""
    try:
        data = read(path)
        stored = Config.from_toml(data["config_toml"], path)
    except Exception:
        return "incomplete", ""
    # a file that differs from its point only in keys that do not change results
    # (threads, cadences: Config.changes) is still that point's result
    diff = list(config.changes(stored))
    if not diff:
        from ..build import lengths_changed

        # the same file name may now hold other lengths: the run stored their digest
        diff = [why] if (why := lengths_changed(config, data["attrs"])) else []
    if diff:
        return "conflict", (
            f"{path} was finished with a different config ({', '.join(diff[:3])}"
            f"{', ...' if len(diff) > 3 else ''} {'differs' if len(diff) == 1 else 'differ'}); use --force to redo it "
            f"or --out to choose another directory"
        )
    return "complete", ""


def _write_atomic(path: str, text: str) -> None:
    tmp = f"{path}.{os.getpid()}.{uuid.uuid4().hex[:6]}.tmp"
    f = open(tmp, "x", encoding="utf-8", newline="")  # a new file, or an error: ours
    try:
        with f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        # a full disk, a stop: the half-written file goes, the old one stays
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise
