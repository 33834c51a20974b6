"""What a config will cost, and whether it is sane to run, decided before anything is built.

A config can be valid key by key (``fibernet.config``) and still be one that cannot or
should not run: too big for this machine (``box.L = 1000`` asks for terabytes), a
degenerate box (two fibers crossing each other through their own periodic images), or
a time step the scheme is known to get wrong (``numerics.dt = 1`` at the paper's rate
gives sigma_c 29 % high at d/d0 = 0.5 and 79 % at 0.3, with exit 0). This module
owns those judgements:

* :func:`estimate`: fibers, slip-links, strands, peak memory and work of a run, from
  the config alone (the counts are the build's own, :func:`fibernet.build.fiber_count`
  and :func:`fibernet.build.contact_count`).
* :func:`check`: raises :class:`LimitError` (one line naming the keys) for a config
  that must not run and returns one-line warnings for one that runs with a known cost
  in accuracy. The command line calls it before it creates any file (``fibernet run``,
  ``resume``, ``validate`` and every point of a sweep, up front).
The machine's side (the memory available, and the allocator policy of fibernet's own
processes under which the peak memory the constants below describe was measured) is
:mod:`fibernet.machine`'s.

Thresholds and where they come from are in the comments next to each constant and in
``docs/model.md`` ("Limits checked before a run").
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from .config import ConfigError
from .machine import available_memory

__all__ = [
    "Estimate",
    "LimitError",
    "check",
    "estimate",
    "report",
    "warnings",
]


class LimitError(ConfigError):
    """A config that must not run. A :class:`~fibernet.config.ConfigError`, so every
    caller that reports config errors in one line (exit 2) reports these the same way;
    ``key`` names the keys to change."""


# --------------------------------------------------------------------------
# measured constants
# --------------------------------------------------------------------------

# Peak resident memory of a run = BASE_BYTES + strands x (BYTES_PER_STRAND + snapshots x
# BYTES_PER_STRAND_SNAPSHOT), strands = F + 2 N_c (= strand_density L^3) and snapshots
# the ones the run writes (relaxed, final and those of the compression). Measured with
# `python benchmarks/memory.py --sizes 32,64` (one `fibernet run configs/paper.toml --set
# box.L=L` per process, in few steps but holding what a full run holds; peak RSS from
# os.wait4's ru_maxrss; 2 threads, 2026-12-16, after checkpoints stopped holding the
# snapshots): with the 5 default snapshots the peak is 219 MB + 880 B/strand (484 / 2409
# MiB), with 2 (`--set compress.d_final=0.98`, which also compresses less, so fewer
# slip-links are made) 221 MB + 650. The difference, 77 B/strand a snapshot, is taken
# as the snapshot term: 880 - 5 x 77 = 495 for the rest. The base is kept at 240 MiB
# (the fits give 209-211 MiB). The build's contact search is not the peak (896 MiB at
# 64^3). docs/performance.md ("Memory") has the tables.
BASE_BYTES = 240 * 2**20
BYTES_PER_STRAND = 495
BYTES_PER_STRAND_SNAPSHOT = 77
# The run keeps every sample too (18 observables, ~2.8 kB each as Python objects; counted
# with sys.getsizeof and nbytes, not measured as RSS): negligible at the defaults (~160
# samples), gigabytes at compress.sample_dlnd = 1e-6.
BYTES_PER_SAMPLE = 3000
# the fraction of a length distribution's fibers longer than the box edge above which a
# run is warned of fibers that meet their own images
LONGER_THAN_BOX = 0.01
# Memory the estimate may use: a run whose estimate exceeds the available memory is
# refused; within 10 % of it, it gets a warning (the estimate is a fit, not a bound).
MEMORY_MARGIN = 0.9

# Steps are counted in int64 and stage times in float64: beyond 2^53 steps neither is
# exact, and no such run could end anyway.
MAX_STEPS = 2**53

# Work: ns per node-step of the whole step on one core, docs/performance.md ("Scaling
# with box size": 107 ns at 16^3 to 177-190 ns at 64^3). Only for the rough time shown,
# and for a warning when that is beyond a month (a step or rate typed wrong).
NS_PER_NODE_STEP = 150.0
LONG_RUN_S = 30 * 86400

# Degenerate boxes (issue 11): with fewer fibers than this a "network" is a handful
# of rods whose statistics mean nothing (box.L = 1, n_t = 20 builds 2 rods that cross
# each other 19 times through their own periodic images).
MIN_FIBERS = 10
# A box edge shorter than 2 r0 is shorter than two rest lengths of a strand: every
# strand reaches its own periodic image and the rods wrap the box many times.
MIN_EDGE_R0 = 2.0

# The time step. Measured (2026-12, `fibernet run configs/paper.toml --set
# numerics.dt=...` and the same for configs/paper-soft-slide.toml; the tables are in
# docs/model.md, "Time step limits"): sigma_c per cent high against the converged value,
# at d/d0 = 0.5 and 0.3.
#
# Literal reading (model.F_y_slide = model.F_y): the error is set by the strain per step
# rate x dt, as docs/model.md found (the same 7 % at rate 0.1, dt 0.01 and at rate 0.01,
# dt 0.1). Reference dt = 0.005 at rate 1e-2; the 1e-2 point is dt = 1 (issue 11).
LITERAL_ERRORS = {
    0.5: ((1e-4, 0.5), (3e-4, 2.4), (1e-3, 6.6), (3e-3, 13.7), (5e-3, 19.7), (1e-2, 29.0)),
    0.3: ((1e-4, 0.5), (3e-4, 1.8), (1e-3, 9.3), (3e-3, 25.7), (5e-3, 40.8), (1e-2, 79.0)),
}
# Accurate (0.5 %, less than the 2 % between seeds) up to rate x dt = 1e-4: the paper's
# rate 1e-2 with the default dt = 0.01 is at that bound.
ACCURATE_STRAIN_PER_STEP = 1e-4
# Refused from 1e-2 on, the first measured point where sigma_c is more than 50 % high
# (79 % at d/d0 = 0.3): a wrong number, not an approximate one. Between 1e-4 and 1e-2 a
# run goes ahead with a warning giving the expected error (the fastest point of the
# paper's rate sweep, rate 0.1 at dt = 0.01, is 1e-3: 7-9 % high).
REFUSED_STRAIN_PER_STEP = 1e-2
#
# Soft sliding (model.F_y_slide below model.F_y, e.g. 1e-3 in the soft-slide reading of
# Fig. 3): the error is set by dt itself, not by rate x dt. At rate 1e-2 dt = 0.01 is
# 45 % high (10^3 box, against dt -> 0 extrapolated from dt = 0.00125 and 0.0025, where
# the error halves with dt; the 16^3 box gives the same at dt = 0.005 and 0.01); 21 % at
# rate 1e-3 and 22 % at rate 0.1 (docs/rate-study.md), so the table is the worst case.
# Where a slip-link barely resists sliding, a step resolves the sliding of a short
# strand (stiffness ~ k_e/n_min^2 = 400) only when dt < zeta_s n_min^2/k_e = 5e-4; the
# yield cap, which makes the literal reading converge, does not bind when F_y_slide ~ 0.
SOFT_SLIDE_ERRORS = {  # (dt, % high) at rate 1e-2
    0.5: (
        (0.00125, 7.0),
        (0.0025, 14.0),
        (0.005, 25.0),
        (0.01, 45.0),
        (0.03, 106.0),
        (0.1, 253.0),
        (0.3, 490.0),
        (0.5, 634.0),
    ),
}
# The force press's controller (compress.mode = "force"): it oscillates (a limit cycle at
# +-compress.rate) once its gain per control interval, gain x control_every x dt, times
# the network's relative stiffness (d sigma_c/d eps_b)/sigma is of order 1. On the
# quickstart system (docs/model.md, "The force press") gain x interval first oscillates
# at ~0.06 for sigma = 0.1 (the stiffest relative to its stress, ~28), at 0.15-0.2 for
# sigma = 0.3 and 0.2-0.4 for sigma = 0.6; the default 3 x 1 x 0.01 = 0.03 keeps a factor
# 2 below the first.
CONTROL_GAIN_LIMIT = 0.06
SOFT_SLIDE_ACCURATE_DT = 5e-4  # ~3 %, first order from the 7 % at 0.00125
# Refused from dt = 0.03 on, the first measured point more than 50 % high (106 %).
SOFT_SLIDE_REFUSED_DT = 0.03


# --------------------------------------------------------------------------
# estimate
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Estimate:
    """What a run of a config will use, before it is built.

    ``fibers`` F and ``slip_links`` N_c are the build's exact counts (floats only when
    they are too large to build); ``strands`` = F + 2 N_c; ``snapshots`` the network
    snapshots the run writes and ``samples`` an upper bound of its samples
    (``sample_stages``: (samples, time key, spacing key) of relax, compress, hold);
    ``peak_bytes``
    the peak resident memory from the measured line (bytes); ``steps`` an upper bound
    (relaxation to ``relax.t_max``, compression, hold) and ``node_steps`` = N_c x steps,
    the work.
    """

    fibers: float
    slip_links: float
    strands: float
    snapshots: int
    samples: float
    sample_stages: tuple
    peak_bytes: float
    steps: float
    node_steps: float

    @property
    def cpu_seconds(self) -> float:
        """Rough single-core time at NS_PER_NODE_STEP."""
        return self.node_steps * NS_PER_NODE_STEP * 1e-9


def _cube(x: float) -> float:
    try:
        return x**3
    except OverflowError:  # float ** raises rather than giving inf
        return math.inf


def estimate(config) -> Estimate:
    """Counts, memory and work of ``config`` (a resolved Config), without building."""
    from .build import contact_count, fiber_count, mean_length
    from .plan import compress_steps, force_plan, press_end_snapshot, snapshot_plan, time_at

    net, m, num = config.network, config.model, config.numerics
    n_mean = mean_length(config)
    rods = net.strand_density * _cube(config.box.L) * m.n0 / n_mean
    if rods < 2**53:
        fibers, slip_links = fiber_count(config), contact_count(config)
    else:  # no such network can be built; the counts only have to say how far off it is
        fibers, slip_links = rods, rods * (n_mean - 1.0) / 2.0
    strands = fibers + 2 * slip_links
    t_end = time_at(config, config.compress.d_final)
    steps = (config.relax.t_max + t_end + config.hold.t) / num.dt
    snapshots = 2  # relaxed and final
    if steps <= MAX_STEPS:  # else the run is refused and no plan can be made
        dt, n_compress = compress_steps(config)
        if config.compress.mode == "force":  # at most one per requested gap
            snapshots += len(force_plan(config)[3]) + (press_end_snapshot(config) is not None)
        else:
            snapshots += len(snapshot_plan(config, dt)[0])
        steps = math.ceil(config.relax.t_max / num.dt - 1e-9) + n_compress
        if config.hold.t > 0:
            steps += max(1, round(config.hold.t / num.dt))
    c = config.compress
    # (samples, the stage's span key, its spacing key): kept in memory to the end
    stages = (
        (config.relax.t_max / config.relax.sample_dt, "relax.t_max", "relax.sample_dt"),
        (c.t_max / c.sample_dt, "compress.t_max", "compress.sample_dt")
        if c.mode == "force"
        else (-math.log(c.d_final) / c.sample_dlnd, "compress.d_final", "compress.sample_dlnd"),
        (config.hold.t / config.hold.sample_dt, "hold.t", "hold.sample_dt"),
    )
    samples = sum(n for n, _, _ in stages) + 3
    # in floats: a count past 1e308 (an absurd strand_density) must compare as inf,
    # not overflow while the estimate is made
    peak = (
        BASE_BYTES
        + float(strands) * (BYTES_PER_STRAND + snapshots * BYTES_PER_STRAND_SNAPSHOT)
        + samples * BYTES_PER_SAMPLE
    )
    return Estimate(
        fibers=fibers,
        slip_links=slip_links,
        strands=strands,
        snapshots=snapshots,
        samples=samples,
        sample_stages=stages,
        peak_bytes=peak,
        steps=steps,
        node_steps=float(slip_links) * steps,
    )


# --------------------------------------------------------------------------
# check
# --------------------------------------------------------------------------


def check(config, *, available: float | None = None) -> list[str]:
    """Refuse a config that must not run; return the warnings for one that may.

    Raises :class:`LimitError` (``str(e)``: ``"<source>: <keys>: <why, with numbers>"``)
    for, in this order: a box edge under MIN_EDGE_R0 r0, a strand count that overflows,
    more than MAX_STEPS steps, fewer than MIN_FIBERS fibers, lengths the build cannot
    draw (under MIN_ACCEPTANCE of a distribution or file above 2 end_window[0], or a fixed
    n_t below it), a time step longer than a
    sample spacing, a strain per step ``compress.rate x numerics.dt`` of
    REFUSED_STRAIN_PER_STEP or more, soft sliding with dt >= SOFT_SLIDE_REFUSED_DT, and a
    peak memory estimate above the ``available`` bytes (``None``: :func:`available_memory`,
    and no memory test where that cannot be read). Returns one-line warnings (no prefix):
    memory close to the available, a step above the accurate range with its expected
    error, a force ramp longer than compress.t_max, a force controller's gain where it
    oscillates, a run of more than a month on one core, fibers longer than the box (more
    than LONGER_THAN_BOX of a distribution's), an orientation tensor whose trace is not 1
    (:func:`charges.trace_note`), and each requested snapshot the run will not write,
    with why. A memory refusal names the network's keys or the sampled
    stage's, whichever takes more.
    """
    if available is None:
        available = available_memory()
    notes: list[str] = []

    def refuse(key: str, message: str) -> LimitError:
        return LimitError(config.source, key, message)

    m = config.model
    L = config.box.L
    if L < MIN_EDGE_R0 * m.r0:
        raise refuse(
            "box.L",
            f"a box edge of {L:g} is shorter than {MIN_EDGE_R0:g} r0 = "
            f"{MIN_EDGE_R0 * m.r0:g}: every strand would reach its own periodic "
            f"image; use box.L >= {MIN_EDGE_R0 * m.r0:g}",
        )
    est = estimate(config)
    if not math.isfinite(est.strands):
        raise refuse(
            "box.L, network.strand_density",
            f"strand_density x L^3 = {config.network.strand_density:g} x {L:g}^3 strands "
            f"is beyond any machine's memory",
        )
    if not est.steps <= MAX_STEPS:
        raise refuse(
            "numerics.dt, compress.rate",
            f"the run would take ~{est.steps:.3g} steps of {config.numerics.dt:g} "
            f"(relax.t_max + compression + hold.t over numerics.dt), more than 2^53",
        )
    if est.fibers < MIN_FIBERS:
        from .build import mean_length

        # the count before the build's floor of 2 fibers, from the lengths it is made
        # for: n_t, or the mean of network.n_t_file's (which replaces n_t)
        n_mean = mean_length(config)
        rho = config.network.strand_density
        rods = rho * _cube(config.box.L) * m.n0 / n_mean
        need = (MIN_FIBERS * n_mean / (rho * m.n0)) ** (1 / 3)
        lengths = "network.n_t_file" if config.network.n_t_file else "network.n_t"
        per = "the file's mean length" if config.network.n_t_file else "n_t"
        raise refuse(
            f"box.L, network.strand_density, {lengths}",
            f"the box holds only {_count(round(rods)) if rods >= 0.5 else f'{rods:.2g}'} "
            f"fiber{'' if round(rods) == 1 else 's'} (strand_density x L^3 / {per}); at "
            f"least {MIN_FIBERS} make a network: use box.L >= {_round_up(need)} at "
            f"this density and {per}",
        )
    from .build import length_law, min_length
    from .charges import MIN_ACCEPTANCE

    law, minimum = length_law(config), min_length(config)
    if law is not None and law.above(minimum) < MIN_ACCEPTANCE:
        raise refuse(law.key, law.too_short(minimum))
    if law is None and config.network.n_t < minimum:
        raise refuse(
            "network.n_t, model.end_window",
            f"fibers of n_t = {config.network.n_t:g} n0 are shorter than 2 end_window[0] = "
            f"{minimum:g} n0, the length a fiber needs to keep a slip-link (both dangling "
            f"ends at least end_window[0]): no network would form",
        )
    dt_notes = _dt_warnings(config, refuse)  # its refusals before memory: they name the cause
    if available is not None:
        keys, what = _memory_cause(est)
        if est.peak_bytes > available:
            raise refuse(
                keys,
                f"the run would need ~{_bytes(est.peak_bytes)} of memory ({what}) and "
                f"{_bytes(available)} is available",
            )
        if est.peak_bytes > MEMORY_MARGIN * available:
            notes.append(
                f"{keys}: the run needs ~{_bytes(est.peak_bytes)} of the "
                f"{_bytes(available)} of memory available ({what}); it may not fit"
            )
    notes += dt_notes
    notes += _press_warnings(config)
    if est.cpu_seconds > LONG_RUN_S:
        notes.append(
            f"numerics.dt, box.L: the run needs up to {est.node_steps:.3g} node-steps, "
            f"~{_duration(est.cpu_seconds)} on one core"
        )
    contour = _contour(config)
    if law is not None:
        # the drawn lengths, truncated at the minimum as the build draws them
        longer = law.above(max(L / m.r0, minimum)) / law.above(minimum)
        if longer > LONGER_THAN_BOX:
            notes.append(
                f"{law.key}: {longer:.0%} of the fibers (by number) are longer than the "
                f"box edge (box.L = {L:g}): such a fiber meets its own periodic images, "
                f"and no slip-link forms there (a fiber never links to itself)"
            )
    elif L < contour:
        # neither the build nor the topology pass links a fiber to itself (build.py,
        # kernels/search.py), so where a fiber crosses its own image nothing holds it
        notes.append(
            f"network.n_t: the fibers ({contour:g} r0 long) are longer than the box "
            f"edge (box.L = {L:g}): a fiber meets its own periodic images, and no "
            f"slip-link forms there (a fiber never links to itself)"
        )
    from .charges import trace_note

    trace = trace_note(config.network.orientation)
    notes += [trace] if trace else []
    notes += _snapshot_warnings(config)
    return notes


def _memory_cause(est: Estimate) -> tuple[str, str]:
    """(keys, what) of the larger part of :func:`estimate`'s memory: the network (box
    and density, with its snapshots) or the samples, kept in memory until the run ends
    (the stage that makes the most of them)."""
    network = float(est.strands) * (BYTES_PER_STRAND + est.snapshots * BYTES_PER_STRAND_SNAPSHOT)
    if est.samples * BYTES_PER_SAMPLE <= network:
        return (
            "box.L, network.strand_density",
            f"{_count(est.fibers)} fibers, {_count(est.strands)} strands",
        )
    n, span, spacing = max(est.sample_stages)
    return (
        f"{span}, {spacing}",
        f"{_count(round(est.samples))} samples kept to the end, {_count(round(n))} of them "
        f"from {span}; a longer {spacing} makes fewer",
    )


def lengths_gone(config) -> str | None:
    """The warning for a run resumed from its checkpoint whose ``network.n_t_file``
    cannot be read any more (moved with the project, or deleted), else None. The
    lengths are needed only to build the network, which the checkpoint holds, and the
    run was checked when it began: it goes on, without :func:`check`."""
    from .build import file_digest

    name = config.network.n_t_file
    if not name or file_digest(name) is not None:
        return None
    return (
        f"network.n_t_file: {name} cannot be read; the run goes on from its "
        f"checkpoint, which holds the network built from it"
    )


def warnings(config) -> list[str]:
    """:func:`check`'s warnings for a run already under way (its reporter shows them):
    no memory test (the network already holds its memory) and no refusal; for a resumed
    run whose length file is gone, :func:`lengths_gone`'s."""
    gone = lengths_gone(config)
    if gone:
        return [gone]
    try:
        return check(config, available=math.inf)
    except LimitError:
        return []


def _contour(config) -> float:
    from .build import fiber_contour

    return fiber_contour(config)


def _dt_warnings(config, refuse) -> list[str]:
    """A step longer than a sample spacing cannot place the samples (several fall on
    one step and the d/d0 grid is lost); otherwise dt is judged by the measured errors
    above: the strain per step for the literal reading, dt itself for soft sliding."""
    from .plan import peak_rate

    dt = config.numerics.dt
    # at constant closing speed the rate grows as the gap closes: judged at its end
    rate = peak_rate(config)
    rname = (
        "the peak rate compress.speed / (2 d_final box.L)"
        if config.compress.mode == "speed"
        else "compress.rate"
    )
    spacings = [("relax.sample_dt", config.relax.sample_dt)] if config.relax.t_max > 0 else []
    if config.compress.mode == "force":  # compress.rate is the fastest it may go
        spacings.append(("compress.sample_dt", config.compress.sample_dt))
    else:
        spacings.append(
            (f"compress.sample_dlnd / (2 {rname})", config.compress.sample_dlnd / (2.0 * rate))
        )
    if config.hold.t > 0:
        spacings.append(("hold.sample_dt", config.hold.sample_dt))
    for name, spacing in spacings:
        if dt > spacing * (1 + 1e-9):
            raise refuse(
                "numerics.dt",
                f"a step of {dt:g} is longer than the sample spacing "
                f"{name} = {spacing:.4g}; use numerics.dt <= {spacing:.4g}",
            )
    strain = rate * dt
    m = config.model
    soft = m.F_y_slide < m.F_y
    good = _nice_dt(ACCURATE_STRAIN_PER_STEP / rate)
    if soft:
        good = min(good, SOFT_SLIDE_ACCURATE_DT)
    if strain >= REFUSED_STRAIN_PER_STEP * (1 - 1e-9):
        raise refuse(
            "numerics.dt",
            f"{rname} x numerics.dt = {strain:.3g} strain per step is at or above "
            f"{REFUSED_STRAIN_PER_STEP:g}, where sigma_c is measured 29 % (d/d0 = 0.5) "
            f"to 79 % (0.3) high (docs/model.md); use numerics.dt <= {good:g}",
        )
    if soft and dt >= SOFT_SLIDE_REFUSED_DT * (1 - 1e-9):
        raise refuse(
            "numerics.dt",
            f"a step of {dt:g} with model.F_y_slide = {m.F_y_slide:g} below model.F_y = "
            f"{m.F_y:g} (soft sliding) gives sigma_c "
            f"{_interpolate(SOFT_SLIDE_ERRORS[0.5], dt)} high at d/d0 = 0.5 "
            f"(measured at compress.rate = 0.01, docs/model.md); use numerics.dt <= {good:g}",
        )
    if soft and dt > SOFT_SLIDE_ACCURATE_DT * (1 + 1e-9):
        return [
            (
                f"numerics.dt: a step of {dt:g} with model.F_y_slide = {m.F_y_slide:g} below "
                f"model.F_y = {m.F_y:g} (soft sliding) is not converged: expect sigma_c at "
                f"d/d0 = 0.5 up to {_interpolate(SOFT_SLIDE_ERRORS[0.5], dt)} high (measured at "
                f"compress.rate = 0.01, the worst of 1e-3, 1e-2 and 1e-1; docs/model.md); "
                f"numerics.dt = {good:g} is accurate"
            )
        ]
    if strain > ACCURATE_STRAIN_PER_STEP * (1 + 1e-9):
        return [
            (
                f"numerics.dt: {rname} x numerics.dt = {strain:.3g} strain per step is "
                f"above {ACCURATE_STRAIN_PER_STEP:g}, the accurate range: expect sigma_c "
                f"{_interpolate(LITERAL_ERRORS[0.5], strain)} high at d/d0 = 0.5 and "
                f"{_interpolate(LITERAL_ERRORS[0.3], strain)} at 0.3"
                f"{' (more with soft sliding)' if soft else ''} (docs/model.md); numerics.dt = "
                f"{good:g} is accurate at this rate"
            )
        ]
    return []


def _press_warnings(config) -> list[str]:
    """A force ramp longer than the press may last; the force controller's gain per
    control interval against where it was measured to oscillate (CONTROL_GAIN_LIMIT)."""
    cfg = config.compress
    if cfg.mode != "force":
        return []
    notes = []
    if cfg.ramp > cfg.t_max:
        notes.append(
            f"compress.ramp: the ramp ({cfg.ramp:g}) is longer than compress.t_max = "
            f"{cfg.t_max:g}: the press stops at {cfg.t_max / cfg.ramp:.3g} of sigma = "
            f"{cfg.sigma:g} unless the gap reaches d_final first"
        )
    per_interval = cfg.gain * cfg.control_every * config.numerics.dt
    if per_interval <= CONTROL_GAIN_LIMIT * (1 + 1e-9):
        return notes
    return notes + [
        f"compress.gain: gain x control_every x numerics.dt = {per_interval:.3g} is above "
        f"{CONTROL_GAIN_LIMIT:g}, where the force controller was measured to oscillate "
        f"(sigma = 0.1 on the quickstart system; higher targets tolerate up to ~3x more, "
        f"docs/model.md); compress.gain <= "
        f"{CONTROL_GAIN_LIMIT / (cfg.control_every * config.numerics.dt):.3g} is stable there"
    ]


def _nice_dt(limit: float) -> float:
    """The largest 1-2-5 value at most ``limit``."""
    e = math.floor(math.log10(limit))
    for mant in (5, 2, 1):
        if mant * 10.0**e <= limit * (1 + 1e-9):
            return float(f"{mant * 10.0**e:.1g}")
    return float(f"{5 * 10.0 ** (e - 1):.1g}")


def _interpolate(points, x: float) -> str:
    """Percent at x from measured (x, percent) points, log-log between them."""
    (x0, y0), (x1, y1) = points[0], points[-1]
    if x < x0:
        return f"under {y0:g} %"
    if x > x1:
        return f"over {y1:g} %"
    for (a, ya), (b, yb) in itertools.pairwise(points):
        if a <= x <= b:
            t = math.log(x / a) / math.log(b / a)
            v = math.exp(math.log(ya) + t * math.log(yb / ya))
            return f"about {v:.0f} %" if v >= 9.5 else f"about {v:.1f} %"
    return f"about {y1:g} %"


def _snapshot_warnings(config) -> list[str]:
    """One warning per requested snapshot the compression will not write."""
    from .plan import compress_steps, snapshot_plan

    dt, _ = compress_steps(config)
    _, dropped = snapshot_plan(config, dt)
    d_final = config.compress.d_final
    out = []
    for d, why, other in dropped:
        if why == "outside":
            # d = d_final is the final snapshot, d = 1 the relaxed one: nothing is lost
            if math.isclose(d, d_final, rel_tol=1e-9) or math.isclose(d, 1.0, rel_tol=1e-9):
                continue
            out.append(
                f"output.snapshots: d/d0 = {d:g} is below compress.d_final = {d_final:g}; "
                f"the compression never reaches it, so it is not written"
            )
        elif why == "start":
            out.append(
                f"output.snapshots: d/d0 = {d:g} is less than half a compression step "
                f"(dt = {dt:.4g}) from d/d0 = 1, so it is not written (the relaxed "
                f"snapshot is the state there); a smaller numerics.dt places it"
            )
        elif other == d:
            out.append(f"output.snapshots: d/d0 = {d:g} is given twice; it is written once")
        else:
            out.append(
                f"output.snapshots: d/d0 = {d:g} and {other:g} fall on the same "
                f"compression step (dt = {dt:.4g}); only d/d0 = {other:g} is written; "
                f"a smaller numerics.dt separates them"
            )
    return out


# --------------------------------------------------------------------------
# formatting
# --------------------------------------------------------------------------


def report(config, available: float | None = None) -> list[str]:
    """The estimate as lines for ``fibernet validate`` (which prints them as comments)."""
    est = estimate(config)
    if available is None:
        available = available_memory()
    room = "" if available is None else f" of {_bytes(available)} available"
    return [
        (
            f"estimate: {_count(est.fibers)} fibers, {_count(est.slip_links)} slip-links, "
            f"{_count(est.strands)} strands (before relaxation)"
        ),
        f"estimate: ~{_bytes(est.peak_bytes)} peak memory{room}",
        (
            f"estimate: <= {_count(est.steps)} steps, {est.node_steps:.3g} node-steps, "
            f"~{_duration(est.cpu_seconds)} on one core"
        ),
    ]


def _count(x: float) -> str:
    return f"{int(x)}" if x < 1e9 else f"{x:.3g}"


def _bytes(n: float) -> str:
    for unit, size in (
        ("EiB", 2**60),
        ("PiB", 2**50),
        ("TiB", 2**40),
        ("GiB", 2**30),
        ("MiB", 2**20),
    ):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n / 2**10:.3g} KiB"


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    if s < 2 * 86400:
        return f"{s / 3600:.3g} h"
    if s < 2 * 365 * 86400:
        return f"{s / 86400:.3g} days"
    return f"{s / (365 * 86400):.3g} years"


def _round_up(x: float) -> str:
    """x rounded up to two significant digits."""
    if x <= 0 or not math.isfinite(x):
        return f"{x:g}"
    e = math.floor(math.log10(x)) - 1
    return f"{math.ceil(x / 10.0**e - 1e-9) * 10.0**e:g}"
