"""What ``fibernet inspect DIR`` says of a sweep directory: the plan from its
``sweep.json`` and the state of each point's file, read without changing anything.

A point is *complete* (with its result), *running* (its file's lock is held:
:mod:`fibernet.guard`), *stopped* (a checkpoint the sweep run again, or ``fibernet
resume FILE``, goes on from: :func:`fibernet.ownership.resume_state` decides), *incomplete* (a file but no checkpoint:
it is run again from the start), *missing*, a *conflict* (a finished file of
another config) or *foreign* (a file fibernet did not write, never replaced:
:func:`~fibernet.sweep.plans.point_status`).
"""

from __future__ import annotations

import os

from ..errors import one_line
from .plans import MANIFEST, Point, format_value, plan_from_directory, point_status


def _result(path: str) -> str:
    from ..output import OutputError, read

    try:
        attrs = read(path)["attrs"]
    except OutputError:
        return ""
    if "final_sigma_c" not in attrs:
        return ""
    return f": sigma_c = {attrs['final_sigma_c']:.5g} at d/d0 = {attrs['final_d_over_d0']:.4f}"


def _state(p: Point) -> tuple[str, str]:
    """(state, detail) of one point for :func:`describe_directory`."""
    from .. import checkpoint, guard

    state, detail = point_status(p.config, p.path)
    if state == "complete":
        return state, _result(p.path)
    if state == "foreign":  # point_status's reason, without the point's path
        return state, ": " + detail.removeprefix(f"{p.path} ").split("; ")[0]
    if state == "conflict":
        return state, ": " + detail.removeprefix(f"{p.path} ")
    owner = guard.owner_of(p.path)
    if owner:
        return "running", f" (by {owner})"
    if not os.path.lexists(checkpoint.path_for(p.path)):
        return state, ""
    from ..ownership import resume_state

    # what the rerun will do with the checkpoint, decided as it decides (its run, its
    # config), not by the file's being there; nothing is changed for an unfinished file
    try:
        how, found = resume_state(p.path, p.config)
    except checkpoint.ForeignCheckpoint as e:  # the rerun refuses the point: kept
        return "foreign", f": {one_line(e)} (the point is refused, nothing replaced)"
    except checkpoint.CheckpointError as e:
        return state, f" (its checkpoint is not resumed, the rerun starts over: {one_line(e)})"
    if how == "checkpoint":
        return "stopped", f" at {found.where}; checkpoint: {found.meta.get('reason', '?')}"
    return state, ""


def describe_directory(out_dir: str) -> list[str]:
    """The lines ``fibernet inspect DIR`` prints for a sweep directory: what is swept,
    then one line per point (index, value, replica, file, state) and a count by state.
    Raises :class:`~fibernet.sweep.plans.SweepError` for a directory without (or with
    a damaged) ``sweep.json``."""
    from .summaries import STATS_CSV, SUMMARY_CSV, SUMMARY_H5

    plan = plan_from_directory(out_dir)
    p0 = plan[0]
    values = list(dict.fromkeys(p.value for p in plan))
    replicas = max(p.replica for p in plan) + 1
    shown = ", ".join(format_value(p0.parameter, v) for v in values)
    lines = [
        f"directory  : {out_dir}: fibernet sweep of {p0.parameter} ({MANIFEST})",
        f"values     : {shown}; {replicas} replica{'s' if replicas > 1 else ''}, "
        f"{len(plan)} point{'s' if len(plan) > 1 else ''}",
    ]
    counts: dict[str, int] = {}
    for p in plan:
        state, detail = _state(p)
        counts[state] = counts.get(state, 0) + 1
        lines.append(f"  {p.index:>3}  {p.label}  {os.path.basename(p.path)}  {state}{detail}")
    order = ("complete", "running", "stopped", "incomplete", "missing", "conflict", "foreign")
    lines.append("points     : " + ", ".join(f"{counts[s]} {s}" for s in order if s in counts))
    summaries = [
        n for n in (SUMMARY_CSV, STATS_CSV, SUMMARY_H5) if os.path.isfile(os.path.join(out_dir, n))
    ]
    lines.append("summary    : " + (", ".join(summaries) if summaries else "none yet"))
    return lines
