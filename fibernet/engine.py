"""Stages (relax, compress, hold) stepped by the step loop, with samples on triggers.

The engine owns the network, its scratch arrays and the box clock; it calls
``kernels.step.run_steps`` for runs of steps between triggers (samples, snapshots,
progress) and hands samples to writers and reporters. No physics here beyond
deciding when to stop.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import compilation
from . import observables as obs
from .build import BuildInfo, build_network
from .kernels import params as kparams
from .kernels import state as kstate
from .kernels import topology as ktopo
from .kernels.forces import compute_forces, fiber_columns
from .kernels.motion import all_finite
from .kernels.state import USED
from .kernels.step import NEED_CAPACITY, STOPPED, press_target, run_steps
from .kernels.workspace import Workspace
from .network import Network
from .plan import NO_HOLD, compress_plan, force_plan, press_end_snapshot
from .vocabulary import STAGES

PHASES = STAGES + ("final", "done")  # final: the closing sample and snapshot
MAX_CHUNK = 200  # steps between returns to Python, so progress stays live


class SimulationError(RuntimeError):
    """The run cannot go on (non-finite state, broken invariant); message is one line."""


@dataclass
class Clock:
    """Where the run is: global step, time, stage, and the box at the stage start."""

    step: int = 0
    time: float = 0.0
    stage: str = "relax"
    stage_time: float = 0.0
    edges0: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class Position:
    """Where the stage loop stands: ``phase`` (one of PHASES), whether its stage has
    begun, the steps it has taken and the sample/snapshot events it has handled."""

    phase: str = "relax"
    begun: bool = False
    done: int = 0
    events: int = 0
    snaps: int = 0  # force mode: snapshot gaps passed (force_plan's list)


class Simulation:
    """One run of the model for a resolved config."""

    def __init__(self, config, net: Network | None = None):
        self.config = config
        self.p = kparams.pack(config)
        # seconds numba spent compiling the build's kernels: the scale of the estimate
        # a first run prints for the step loop's compilation (fibernet.compilation)
        self.build_compile_s = 0.0
        if net is None:
            with compilation.timer() as compiled:
                net, info = build_network(config)
            self.build_compile_s = compiled[0]
        else:
            info = BuildInfo(net.n_fibers, net.n_nodes, float("nan"))
        self.net = net
        self.build_info = info
        self.ws = Workspace(net)
        self.counters = np.zeros(ktopo.N_COUNTERS, np.int64)
        self.clock = Clock(edges0=net.edges.copy())
        self.L0 = config.box.L
        self.wall0 = time.perf_counter()
        self.pos = Position()
        self.prev = None  # relaxation: the sample the settling test compares with
        self.relaxed = None
        self.relax_time = 0.0
        self.relax_settled = False
        self.final = None
        # what the press carries from step to step (kernels/state.py: WORK, RATE, ...)
        self.press = np.zeros(kstate.PRESS_SIZE)
        # force mode: the line saying how the compression ended (None before it ends)
        self.press_end = None

    # ---- geometry --------------------------------------------------------------
    @property
    def d_over_d0(self) -> float:
        return float(self.net.edges[2] / self.L0)

    # ---- the step loop -------------------------------------------------------
    def _ensure_capacity(self) -> None:
        net = self.net
        self._fit_workspace(net.reserve(spare_nodes=2 * net.n_fibers, z_headroom=2))

    def _fit_workspace(self, grown: bool = False) -> None:
        """Refit the workspace where the network grew or it does not fit the network."""
        net = self.net
        if grown or self.ws.shape != (net.n_fibers, net.z_capacity, net.node_capacity):
            self.ws.fit(net)

    def advance(self, nsteps: int, dt: float, rate: float, speed: float = 0.0, drive=None) -> bool:
        """Run ``nsteps`` steps of the current stage: the box at the Hencky biaxial
        ``rate``, or closing at ``speed`` where that is positive, or as ``drive`` says
        (:meth:`force_drive`; kernels.step.run_steps). Returns True when the force
        press stopped early, at a snapshot's gap or at the end."""
        net, ws, c = self.net, self.ws, self.clock
        compilation.before_first_steps()  # a first run's helper process (compilation.py)
        if drive is None:
            drive = np.zeros(kstate.DRIVE_SIZE)
            if speed > 0.0:
                drive[kstate.MODE], drive[kstate.D_SPEED] = kstate.BY_SPEED, speed
            elif rate != 0.0:
                drive[kstate.MODE], drive[kstate.D_RATE] = kstate.BY_RATE, rate
        done = 0
        stopped = False
        while done < nsteps:
            self._ensure_capacity()
            # records built afresh: capacity growth may have replaced arrays
            k, status = run_steps(
                net.arrays(),
                ws.step_scratch(),
                ws.topo_scratch(self.counters),
                self.p,
                self.press,
                drive,
                c.edges0,
                dt,
                c.stage_time,
                c.step,
                nsteps - done,
                self.config.numerics.topology_every,
            )
            done += k
            c.step += k
            c.time += k * dt
            c.stage_time += k * dt
            if status == NEED_CAPACITY:
                net.reserve(spare_nodes=2 * net.n_fibers, z_headroom=2)
                self.ws.fit(net)
            elif status == STOPPED:
                stopped = True
                break
        ce = self.config.numerics.check_every
        if not all_finite(net.R, net.node_alive, net.Z, net.fn):
            raise SimulationError(self._where() + ": non-finite node position or fiber fraction")
        if ce and (c.step // ce) != ((c.step - done) // ce):
            self.check()
        return stopped

    def force_drive(self, z_stop: float) -> np.ndarray:
        """The ``drive`` of a force-mode compression (kernels/state.py's slots): the
        controller's settings from ``compress.*`` and the gaps where the loop stops,
        ``z_stop`` (a snapshot's, or d_final's)."""
        cfg = self.config.compress
        z0 = float(self.clock.edges0[2])
        z_final = cfg.d_final * self.L0
        d = np.zeros(kstate.DRIVE_SIZE)
        d[kstate.MODE] = kstate.BY_FORCE
        d[kstate.D_RATE] = cfg.rate
        d[kstate.D_SIGMA] = cfg.sigma
        d[kstate.D_RAMP] = cfg.ramp
        d[kstate.D_GAIN] = cfg.gain
        d[kstate.D_EVERY] = cfg.control_every
        d[kstate.D_Z_FINAL] = z_final
        d[kstate.D_EPS_FINAL] = 0.5 * math.log(z0 / z_final)
        d[kstate.D_Z_STOP] = max(z_stop, z_final)
        return d

    def check(self) -> None:
        from .network import InvariantError

        try:
            self.net.check(n_min=0.0)
        except InvariantError as e:
            raise SimulationError(f"{self._where()}: broken invariant: {e}") from None

    def _where(self) -> str:
        c = self.clock
        return f"step {c.step}, t = {c.time:.6g}, d/d0 = {self.d_over_d0:.4f}"

    # ---- observables ------------------------------------------------------------
    def evaluate(self):
        """Energies and virial at the current state: (e_stretch, e_bend, stress 3x3)."""
        net, ws = self.net, self.ws
        # no growth here: a refit zeroes the last step's slide counts and yield flags,
        # which the sample reads (the step loop grows before its next chunk)
        self._fit_workspace()
        fiber_columns(net.fib_nodes, net.Z, net.node_fib, ws.fib_col)
        compute_forces(net.arrays(), self.p, ws.step_scratch(by_thread=True), True, True)
        V = float(np.prod(net.edges))
        stress = ws.vir_fib.sum(axis=0) / V
        return float(ws.e_fib[:, 0].sum()), float(ws.e_fib[:, 1].sum()), stress

    def sample(self, reset: bool = True) -> dict:
        """All time-series observables now; resets the event counters unless ``reset``
        is false (a sample added at a snapshot's step, :meth:`_emit`)."""
        net, c = self.net, self.clock
        es, eb, stress = self.evaluate()
        n_active, z_mean, hist = obs.contact_stats(net.Z)
        nodes = net.n_nodes
        s = {
            "stage": STAGES.index(c.stage),
            "d_over_d0": self.d_over_d0,
            "edges": net.edges.copy(),
            "stress": stress,
            "sigma_c": obs.sigma_c(stress),
            "energy_stretch": es,
            "energy_bend": eb,
            "nodes": nodes,
            "fibers_active": n_active,
            "Z_mean": z_mean,
            "Z_hist": hist,
            "removals": int(self.counters[ktopo.REMOVED]),
            "creations": int(self.counters[ktopo.CREATED]),
            "rejected": int(self.counters[ktopo.REJECTED]),
            "orientation": obs.orientation(net),
            "press_force": obs.sigma_c(stress) * float(net.edges[0] * net.edges[1]),
            "strain_rate": self.strain_rate(),
            "press_work": float(self.press[kstate.WORK]),
            "unmatched": int(self.counters[ktopo.UNMATCHED]),
            "sliding_fraction": float(self.ws.slide_count.sum() / max(2 * nodes, 1)),
            "yield_fraction": float(self.ws.moved[: net.meta[USED]].sum() / max(nodes, 1)),
            "wall_time": time.perf_counter() - self.wall0,
        }
        if reset:
            self.counters[:] = 0
        return s

    def strain_rate(self) -> float:
        """The box's Hencky biaxial rate now (k_e/(zeta n0)), positive in compression:
        ``compress.rate``, or speed / (2 L_z) when the mold closes at constant speed, or
        the rate the force controller set; 0 in relaxation and hold."""
        if self.clock.stage != "compress":
            return 0.0
        cfg = self.config.compress
        if cfg.mode == "force":
            return float(self.press[kstate.RATE])
        if cfg.mode == "speed":
            return cfg.speed / (2.0 * float(self.net.edges[2]))
        return cfg.rate

    def snapshot(self, label: str) -> dict:
        net = self.net
        a, b, n, f, img, _ = net.strands()
        alive = np.nonzero(net.node_alive)[0]
        # the file names slip-links by their tags (ids are reused within a run)
        tag = net.node_tag
        return dict(
            step=self.clock.step,
            time=self.clock.time,
            d_over_d0=self.d_over_d0,
            stage=STAGES.index(self.clock.stage),
            label=label,
            edges=net.edges.copy(),
            node_id=tag[alive],
            position=net.R[alive].copy(),
            node_fibers=net.node_fib[alive].astype(np.int64),
            strand_nodes=np.stack([tag[a], tag[b]], axis=1),
            strand_n=n.copy(),
            strand_fiber=f.astype(np.int64),
            strand_image=img.astype(np.int32),
            end_n=net.end_n(),
            fiber_Z=net.Z.astype(np.int64),
        )

    # ---- state for checkpoints ------------------------------------------------------
    # What is saved, and under which names, is the checkpoint format's
    # (fibernet.checkpoint.sim_state / restore): state that is added to the simulation
    # (or a workspace array a kernel carries from step to step) is added there.
    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The full state as (JSON-able meta, {name: array}); arrays are copies
        (:func:`fibernet.checkpoint.sim_state`)."""
        from .checkpoint import sim_state

        return sim_state(self)

    @classmethod
    def from_state(cls, config, meta: dict, arrays) -> Simulation:
        """The simulation that :meth:`state` described, ready to ``run`` on.

        ``config`` must be the one the state was taken with, apart from settings that
        do not change results (threads, output cadence). Raises ``ValueError`` (one
        line) when the state does not fit this version's arrays
        (:func:`fibernet.checkpoint.restore`).
        """
        from .checkpoint import restore

        return restore(cls, config, meta, arrays)

    # ---- stages -------------------------------------------------------------------
    # The stage loops keep their place in ``self.pos`` (and the relaxation's previous
    # sample in ``self.prev``) rather than in local variables, so that a run rebuilt
    # from a checkpoint (:meth:`from_state`) continues on exactly the steps, chunks
    # and samples of the run that wrote it. Sinks are offered a *safe point*
    # (``at_safe_point(sim, stage_end)``) between chunks and after each sample: there
    # the state is complete and consistent, and a checkpoint taken there resumes
    # bit for bit.
    def _begin(self, stage: str) -> None:
        c = self.clock
        c.stage = stage
        c.stage_time = 0.0
        c.edges0 = self.net.edges.copy()
        self.press[:] = 0.0  # press_work is the work since the stage began

    def run(self, sink=None) -> dict:
        """Relax, compress and (optionally) hold; returns the final sample.

        ``sink`` receives ``on_sample(sim, sample)``, ``on_snapshot(sim, label, snap)``
        and ``on_progress(sim, fraction)`` calls, and ``at_safe_point(sim, stage_end)``
        where it has one. A simulation restored with :meth:`from_state` carries on
        from where its state was taken.
        """
        sink = sink or NullSink()
        self._safe_point(sink)
        phases = {
            "relax": self.relax,
            "compress": self.compress,
            "hold": self.hold,
            "final": self._finish,
        }
        while self.pos.phase != "done":
            phases[self.pos.phase](sink)
        return self.final

    def _finish(self, sink) -> None:
        self._enter("final")
        with _memory_fault(self):
            self.final = self.sample()
        sink.on_snapshot(self, "final", self.snapshot("final"))
        self.pos = Position("done")

    def _enter(self, phase: str) -> Position:
        # a stage method called directly (not from run) starts that stage afresh
        if self.pos.phase != phase:
            self.pos = Position(phase)
        return self.pos

    def _next(self, sink, phase: str) -> None:
        self.pos = Position(phase)
        self._safe_point(sink, stage_end=True)

    def _safe_point(self, sink, stage_end: bool = False) -> None:
        hook = getattr(sink, "at_safe_point", None)
        if hook is not None:
            hook(self, stage_end)

    def _emit(self, sink, reset: bool = True) -> dict:
        """Hand a sample to ``sink``. ``reset=False`` is the sample added at a snapshot's
        step that is not on the stage's own grid: it leaves what is counted since the
        previous sample (event counters, the per-step sigma_c sum) to the next grid
        sample, so that sample's values are those of a run without the snapshot."""
        with _memory_fault(self):
            s = self.sample(reset)
        sink.on_sample(self, s)
        if reset:
            # the per-step sigma_c summed since the previous sample (kernels/state.py)
            self.press[kstate.SMP_SUM] = self.press[kstate.SMP_N] = 0.0
        return s

    def relax(self, sink) -> dict:
        """kappa = 0 until node count, <Z> and stress settle (after t_min) or t_max."""
        cfg = self.config.relax
        dt = self.config.numerics.dt
        every = max(1, int(round(cfg.sample_dt / dt)))
        n_max = int(math.ceil(cfg.t_max / dt))
        pos = self._enter("relax")
        if not pos.begun:
            self._begin("relax")
            pos.begun = True
            self.relax_settled = False
            self.prev = self._emit(sink)
            self._safe_point(sink)
        while pos.done < n_max:
            self._run_to(sink, min((pos.events + 1) * every, n_max), dt, 0.0, n_max)
            cur = self._emit(sink)
            pos.events += 1
            settled = self.clock.stage_time >= cfg.t_min - 1e-12 and _settled(
                self.prev, cur, cfg.tol
            )
            self.prev = cur
            if settled:
                self.relax_settled = True
                break
            self._safe_point(sink)
        self.relaxed = self.prev
        self.prev = None
        self.relax_time = self.clock.stage_time
        sink.on_snapshot(self, "relaxed", self.snapshot("relaxed"))
        self._next(sink, "compress")
        return self.relaxed

    def compress_plan(self):
        """The compression's schedule: :func:`compress_plan` of this run's config."""
        return compress_plan(self.config)

    def compress(self, sink) -> None:
        """Constant-volume compression down to ``d_final`` at the Hencky rate ``rate`` or
        the closing speed ``speed`` (``compress.mode``; see :meth:`compress_plan`), or
        holding a compressive stress (:meth:`compress_force`). A snapshot off the sample
        grid gets a sample at its step too (one that does not reset the counts, see
        :meth:`_emit`)."""
        if self.config.compress.mode == "force":
            return self.compress_force(sink)
        dt, rate, n_steps, events, sample_steps, snaps = self.compress_plan()
        speed = 0.0
        if self.config.compress.mode == "speed":
            rate, speed = 0.0, self.config.compress.speed
        pos = self._enter("compress")
        if not pos.begun:
            self._begin("compress")
            pos.begun = True
        while pos.events < len(events):
            ev = events[pos.events]
            self._run_to(sink, ev, dt, rate, n_steps, speed)
            if ev in sample_steps or ev == n_steps:
                self._emit(sink)
            elif ev in snaps:  # every snapshot has a sample at its step
                self._emit(sink, reset=False)
            if ev in snaps:
                sink.on_snapshot(self, f"d={snaps[ev]:.3g}", self.snapshot(f"d={snaps[ev]:.3g}"))
            pos.events += 1
            if pos.events < len(events):
                self._safe_point(sink)
        self._next(sink, "hold" if self.config.hold.t > 0 else "final")

    def compress_force(self, sink) -> None:
        """The press holds ``compress.sigma`` (after the ramp) and the gap follows: steps
        of ``numerics.dt`` with the rate the controller sets (kernels.step.press_rate),
        samples every ``compress.sample_dt``, where the stage ends and with each snapshot,
        snapshots where the gap passes ``output.snapshots`` (:func:`force_plan`), and at
        d_final where a hold follows (:func:`~fibernet.plan.press_end_snapshot`). The stage ends at
        d_final or after ``compress.t_max``; :attr:`press_end` says which, or that the
        network could not carry the stress (the gap reached d_final at the fastest
        allowed rate), in which case the run ends there (no hold)."""
        dt, n_max, every, snaps = force_plan(self.config)
        pos = self._enter("compress")
        if not pos.begun:
            self._begin("compress")
            self.press_end = None
            pos.begun = True
        z_final = self.config.compress.d_final * self.L0
        while True:
            z_next = snaps[pos.snaps][1] if pos.snaps < len(snaps) else z_final
            target = min((pos.events + 1) * every, n_max)
            drive = self.force_drive(z_next)
            self._run_to(sink, target, dt, 0.0, n_max, drive=drive)
            z = float(self.net.edges[2])
            at_end = z <= z_final
            passed = None
            while pos.snaps < len(snaps) and z <= snaps[pos.snaps][1]:
                passed = snaps[pos.snaps][0]
                pos.snaps += 1
            if at_end or pos.done >= target:
                self._emit(sink)
                pos.events += 1
            elif passed is not None:  # every snapshot has a sample at its step
                self._emit(sink, reset=False)
            if passed is not None and not at_end:
                label = f"d={passed:.3g}"
                sink.on_snapshot(self, label, self.snapshot(label))
            if at_end or pos.done >= n_max:
                self.press_end = self._force_end(at_end)
                break
            self._safe_point(sink)
        collapsed = self.press_end.startswith("the network could not carry")
        if at_end and not collapsed and press_end_snapshot(self.config) is not None:
            label = f"d={self.config.compress.d_final:.3g}"  # the hold's final comes later
            sink.on_snapshot(self, label, self.snapshot(label))
        self._next(sink, "hold" if self.config.hold.t > 0 and not collapsed else "final")

    def _force_end(self, at_d_final: bool) -> str:
        """The one line that says how a force-mode compression ended."""
        cfg = self.config.compress
        t = self.clock.stage_time
        # run time, as every other line and the samples give it, and the press's own
        when = f"t = {self.clock.time:.4g} ({t:.4g} into the press)"
        seen = float(self.press[kstate.CTL_MEAN])
        target = float(press_target(t, self.force_drive(0.0)))
        state = f"sigma_c = {seen:.4g} (mean of the last control interval), target {target:.4g}"
        if not at_d_final:
            return (
                f"force press ended at compress.t_max = {cfg.t_max:g} with the gap at "
                f"d/d0 = {self.d_over_d0:.4f}, {state}"
            )
        if self.press[kstate.RATE] >= cfg.rate * (1.0 - 1e-12):
            return (
                f"the network could not carry sigma = {cfg.sigma:g}: the gap reached "
                f"d_final = {cfg.d_final:g} at {when} closing at the fastest allowed rate "
                f"(compress.rate = {cfg.rate:g}), {state}; the run stops there"
                + (NO_HOLD if self.config.hold.t > 0 else "")
            )
        return f"force press reached d_final = {cfg.d_final:g} at {when}, {state}"

    def hold(self, sink) -> None:
        """Box fixed after pressing: stress relaxation."""
        cfg = self.config.hold
        dt = self.config.numerics.dt
        n_steps = max(1, int(round(cfg.t / dt)))
        every = max(1, int(round(cfg.sample_dt / dt)))
        pos = self._enter("hold")
        if not pos.begun:
            self._begin("hold")
            pos.begun = True
        while pos.done < n_steps:
            self._run_to(sink, min((pos.events + 1) * every, n_steps), dt, 0.0, n_steps)
            self._emit(sink)
            pos.events += 1
            if pos.done < n_steps:
                self._safe_point(sink)
        self._next(sink, "final")

    def _run_to(self, sink, target, dt, rate, total, speed=0.0, drive=None) -> None:
        """Step the stage on to step ``target`` in chunks of at most MAX_CHUNK steps, or
        until a force press stops early (``drive``, :meth:`advance`).

        Chunks are counted from the start of the interval, so a run resumed from a
        safe point between chunks makes the same calls as one that never stopped.
        """
        pos = self.pos
        while pos.done < target:
            k = min(target - pos.done, MAX_CHUNK)
            step = self.clock.step
            with _memory_fault(self):
                stopped = self.advance(k, dt, rate, speed, drive)
            pos.done += self.clock.step - step
            sink.on_progress(self, pos.done / max(total, 1))
            if stopped:
                return
            if pos.done < target:
                self._safe_point(sink)


@contextlib.contextmanager
def _memory_fault(sim):
    # capacity growth (Network.reserve, Workspace.fit) is where a large run runs out
    try:
        yield
    except MemoryError:
        net = sim.net
        raise SimulationError(
            f"{sim._where()}: capacity growth failed: out of memory with {net.n_nodes} slip-links "
            f"({net.node_capacity} node ids, {net.z_capacity} slots per fiber allocated)"
        ) from None


def _settled(prev: dict, cur: dict, tol: float) -> bool:
    def rel(a, b, floor):
        return abs(a - b) <= tol * max(abs(a), abs(b), floor)

    s0 = float(np.linalg.norm(prev["stress"]))
    s1 = float(np.linalg.norm(cur["stress"]))
    return (
        rel(prev["nodes"], cur["nodes"], 1.0)
        and rel(prev["Z_mean"], cur["Z_mean"], 1.0)
        and rel(s0, s1, 1e-6)
    )


class NullSink:
    def on_sample(self, sim, sample):
        pass

    def on_snapshot(self, sim, label, snap):
        pass

    def on_progress(self, sim, fraction):
        pass
