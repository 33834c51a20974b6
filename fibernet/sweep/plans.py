"""Sweep plans: what a sweep runs, and where its files go.

A plan is a list of :class:`Point` s, each a complete config (the base config with
the swept key and the seed changed) and the file it writes. The plan is recorded in
the directory's ``sweep.json`` (:func:`write_manifest`) so that it can be rebuilt
from the directory alone (:func:`plan_from_directory`); :func:`point_status` says
whether a point's file is missing, unfinished, finished, or another config's.
"""

from __future__ import annotations

import json
import math
import os
import struct
import uuid
import zlib
from dataclasses import dataclass

import numpy as np

from .. import __version__
from ..config import Config, ConfigError
from ..errors import one_line
from ..output import is_complete, read

PARAMETERS = {"length": "network.n_t", "rate": "compress.rate"}
SHORT_NAMES = {"network.n_t": "n_t", "compress.rate": "rate"}

MANIFEST = "sweep.json"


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
        text = f"{SHORT_NAMES[self.parameter]} = {format_value(self.parameter, self.value)}"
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

    Rates take exponent form with as few digits as round-tripping needs, so
    distinct values always get distinct names, whatever else is in the sweep.
    """
    value = float(value)
    if parameter == "compress.rate":
        for digits in range(17):
            text = f"{value:.{digits}e}"
            if float(text) == value:
                return text
    text = repr(value)
    return text[:-2] if text.endswith(".0") else text


def point_filename(parameter: str, value: float, replica: int = 0, replicas: int = 1) -> str:
    stem = f"{SHORT_NAMES[parameter]}-{format_value(parameter, value)}"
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


def make_plan(base: Config, parameter: str, values, out_dir: str, replicas: int = 1) -> list[Point]:
    """Points in order: values as given, replicas of each value together."""
    if parameter not in SHORT_NAMES:
        raise SweepError(f"cannot sweep {parameter}; known: {', '.join(SHORT_NAMES)}")
    if replicas < 1:
        raise SweepError(f"--replicas: expected at least 1, got {replicas}")
    if parameter == "network.n_t" and base.network.n_t_file:
        # the lengths are the file's: every point would be the same charge
        raise SweepError(
            f"sweep length: the base config takes its lengths from network.n_t_file "
            f"({base.network.n_t_file}), which network.n_t does not change"
        )
    values = [float(v) for v in values]
    if len(set(values)) != len(values):
        raise SweepError("the same value is given twice")
    points: list[Point] = []
    for v in values:
        for r in range(replicas):
            seed = derive_seed(base.seed, parameter, v, r)
            try:
                cfg = base.replace(**{parameter: v, "seed": seed})
            except ConfigError as e:
                raise SweepError(
                    f"{parameter} = {format_value(parameter, v)}: {e.message}"
                ) from None
            path = os.path.join(out_dir, point_filename(parameter, v, r, replicas))
            points.append(Point(len(points), parameter, v, r, seed, cfg, path))
    return points


def check_plan(plan: list[Point]) -> list[str]:
    """Every point through :func:`fibernet.limits.check` before anything is written.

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
            notes = limits.check(p.config)
        except limits.LimitError as e:
            raise SweepError(f"point {p.index} ({p.label}): {e.key}: {e.message}") from None
        value = f"{SHORT_NAMES[p.parameter]} = {format_value(p.parameter, p.value)}"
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
    """Record the sweep in ``out_dir/sweep.json`` (atomically: array tasks race on it)."""
    p0 = plan[0]
    doc = {
        "format": "fibernet-sweep",
        "format_version": 1,
        "fibernet": __version__,
        "parameter": p0.parameter,
        "values": list(dict.fromkeys(p.value for p in plan)),
        "replicas": replicas,
        "base_seed": base.seed,
        "base_config_toml": base.to_toml(),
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
    _write_atomic(path, json.dumps(doc, indent=1) + "\n")
    return path


def read_manifest(out_dir: str) -> dict:
    path = os.path.join(out_dir, MANIFEST)
    if os.path.isfile(out_dir):
        raise SweepError(f"{out_dir} is a file, not a sweep directory")
    if not os.path.isdir(out_dir):
        raise SweepError(f"{out_dir}: no such directory")
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except FileNotFoundError:
        raise SweepError(f"{out_dir}: not a sweep directory (no {MANIFEST})") from None
    except (OSError, ValueError) as e:
        raise SweepError(f"{path}: cannot read ({one_line(e, typed=True)})") from None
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
    return plan


def point_status(config: Config, path: str) -> tuple[str, str]:
    """(state, detail): state is "missing", "incomplete", "complete" or "conflict".

    "conflict" is a finished file from another config (another base config or
    seed in the same directory): skipping it would pass off the wrong result and
    redoing it would destroy a result nobody asked to redo, so it needs ``--force``.
    """
    if not os.path.lexists(path):
        return "missing", ""
    if not is_complete(path):
        return "incomplete", ""
    try:
        stored = Config.from_toml(read(path)["config_toml"], path)
    except Exception:
        return "incomplete", ""
    # a file that differs from its point only in keys that do not change results
    # (threads, cadences: Config.changes) is still that point's result
    diff = list(config.changes(stored))
    if diff:
        return "conflict", (
            f"{path} was finished with a different config ({', '.join(diff[:3])}"
            f"{', ...' if len(diff) > 3 else ''} differ); use --force to redo it "
            f"or --out to choose another directory"
        )
    return "complete", ""


def _write_atomic(path: str, text: str) -> None:
    tmp = f"{path}.{os.getpid()}.{uuid.uuid4().hex[:6]}.tmp"
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(text)
    os.replace(tmp, path)
