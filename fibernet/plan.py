"""The compression's plan, from the config alone: when the gap reaches a value, how many
steps of what size the stage takes, and on which steps it samples and writes snapshots.

No network is needed, so the plan can be checked (:mod:`fibernet.limits`) and shown
(:mod:`fibernet.progress`) before anything is built; :class:`fibernet.engine.Simulation`
runs the compression by it.
"""

from __future__ import annotations

import math

import numpy as np


def time_at(config, d: float) -> float:
    """Time after the start of compression at which the gap is d/d0 = ``d``:
    -ln(d)/(2 rate) at the Hencky rate (``compress.mode = "rate"``), (1 - d) L / speed
    when the mold closes at constant speed (L = ``box.L``, the gap at the start). In
    force mode the gap follows from the network: ``compress.t_max`` at ``d_final`` (the
    longest the stage may take), and ValueError for any other d."""
    cfg = config.compress
    if cfg.mode == "force":
        if d == cfg.d_final:
            return cfg.t_max
        raise ValueError("in force mode the time at a gap is known only by running")
    if cfg.mode == "speed":
        return (1.0 - d) * config.box.L / cfg.speed
    return -math.log(d) / (2.0 * cfg.rate)


def peak_rate(config) -> float:
    """The largest Hencky biaxial rate of the compression (k_e/(zeta n0)): ``rate``, or at
    constant speed its value at the end, speed / (2 d_final L)."""
    cfg = config.compress
    if cfg.mode == "speed":
        return cfg.speed / (2.0 * cfg.d_final * config.box.L)
    return cfg.rate


def compress_steps(config) -> tuple[float, int]:
    """(dt', n_steps): the compression's step dt' = t_end / ceil(t_end/dt), shortened from
    ``numerics.dt`` so that the run ends exactly at d_final after t_end =
    :func:`time_at` (d_final). In force mode (dt, the most steps: ``compress.t_max``
    over dt): the last step is cut to end exactly at d_final instead."""
    if config.compress.mode == "force":
        return force_plan(config)[:2]
    t_end = time_at(config, config.compress.d_final)
    n_steps = max(1, int(math.ceil(t_end / config.numerics.dt - 1e-9)))
    return t_end / n_steps, n_steps


def force_plan(config) -> tuple[float, int, int, list]:
    """(dt, most steps, steps between samples, [(d, L_z)] of the snapshots) of a force-mode
    compression: dt is ``numerics.dt``; the stage takes at most ceil(t_max/dt) steps
    and samples every round(sample_dt/dt) of them (and where it ends); a snapshot is
    written at the first step whose gap is at or below each ``output.snapshots`` value
    in (d_final, 1), largest first (several passed in one step: the smallest one's)."""
    cfg = config.compress
    dt = config.numerics.dt
    n_max = max(1, int(math.ceil(cfg.t_max / dt - 1e-9)))
    every = max(1, int(round(cfg.sample_dt / dt)))
    snaps = sorted({d for d in config.output.snapshots if cfg.d_final < d < 1.0}, reverse=True)
    return dt, n_max, every, [(d, d * config.box.L) for d in snaps]


# how the force press's end line (``Simulation.press_end``, stored as the attribute
# ``compress_end``) ends where the network could not carry the force and the run skips
# its hold: what ``fibernet inspect`` reads back
NO_HOLD = " (no hold)"


def press_end_snapshot(config) -> float | None:
    """``compress.d_final`` where ``output.snapshots`` asks for it and a hold follows:
    the network at the end of pressing is then written there (labelled ``d=...``), the
    final snapshot after the hold. None otherwise: without a hold the final snapshot is
    that state."""
    d = config.compress.d_final
    asked = any(math.isclose(x, d, rel_tol=1e-9) for x in config.output.snapshots)
    return d if asked and config.hold.t > 0 else None


def snapshot_plan(config, dt: float) -> tuple[dict, list]:
    """({step: d/d0} of the snapshots written during compression, [(d, why, other d)] of
    the requested ones that are not).

    Each ``output.snapshots`` value d in (d_final, 1) goes to its nearest step,
    round(time_at(d)/dt), and d_final to the last step where a hold follows
    (:func:`press_end_snapshot`). ``why`` says why one is not written: "outside" (d is
    not in (d_final, 1); d = d_final or 1 is the final or the relaxed snapshot), "start"
    (its nearest step is the compression's step 0, which is the relaxed state) or "same
    step" (``other`` is a later value on the same step, which replaces it).
    """
    cfg = config.compress
    snaps: dict[int, float] = {}
    dropped = []
    for d in config.output.snapshots:
        if not cfg.d_final < d < 1.0:
            dropped.append((d, "outside", None))
            continue
        if cfg.mode == "force":  # its steps are known only by running (force_plan)
            continue
        step = int(round(time_at(config, d) / dt))
        if step == 0:
            dropped.append((d, "start", None))
            continue
        if step in snaps:
            dropped.append((snaps[step], "same step", d))
        snaps[step] = d
    end = press_end_snapshot(config)
    if end is not None and cfg.mode != "force":  # force_plan's gaps: compress_force's
        dropped = [x for x in dropped if not (x[1] == "outside" and math.isclose(x[0], end))]
        last = compress_steps(config)[1]
        if last in snaps:
            dropped.append((snaps[last], "same step", end))
        snaps[last] = end
    return snaps, dropped


def compress_plan(config):
    """(dt', rate, n_steps, events, sample steps, {snapshot step: d/d0}) of the compression.

    dt' and n_steps from :func:`compress_steps`; samples fall on the nearest step to each
    value of a grid of spacing ``compress.sample_dlnd`` in ln(d/d0), snapshots as
    :func:`snapshot_plan` says. Computed from the config alone (no network), so the plan
    can be checked (:mod:`fibernet.limits`) before anything is built.
    """
    cfg = config.compress
    rate = cfg.rate
    dt, n_steps = compress_steps(config)
    grid = np.arange(0.0, -math.log(cfg.d_final), cfg.sample_dlnd)[1:]
    if cfg.mode == "speed":
        sample_steps = set(int(round(time_at(config, math.exp(-g)) / dt)) for g in grid)
    else:
        sample_steps = set(int(round(g / (2 * rate) / dt)) for g in grid)
    snaps, _ = snapshot_plan(config, dt)
    events = [ev for ev in sorted((sample_steps | set(snaps) | {n_steps}) - {0}) if ev <= n_steps]
    return dt, rate, n_steps, events, sample_steps, snaps
