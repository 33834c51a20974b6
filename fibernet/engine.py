"""Stages (relax, compress, hold) stepped by the compiled loop, with samples on triggers.

The engine owns the network, its scratch arrays and the box clock; it calls
``kernels.step.run_steps`` for runs of steps between triggers (samples, snapshots,
progress) and hands samples to writers and reporters. No physics here beyond
deciding when to stop.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import observables as obs
from .build import BuildInfo, build_network
from .kernels import params as kparams
from .kernels import topology as ktopo
from .kernels.forces import compute_forces
from .kernels.motion import all_finite
from .kernels.step import NEED_CAPACITY, run_steps
from .network import Network

STAGES = ("relax", "compress", "hold")
MAX_CHUNK = 200  # steps between returns to Python, so progress stays live


class SimulationError(RuntimeError):
    """The run cannot go on (non-finite state, broken invariant); message is one line."""


class Workspace:
    """Scratch arrays of the kernels, sized to the network's capacities."""

    def __init__(self, net: Network):
        self.fit(net)

    def fit(self, net: Network) -> None:
        nf, zc, nc = net.n_fibers, net.z_capacity, net.node_capacity
        self.dvec = np.zeros((nf, zc + 1, 3))
        self.rlen = np.zeros((nf, zc + 1))
        self.fslot = np.zeros((nf, zc, 3))
        self.kslot = np.zeros((nf, zc))
        self.mu = np.zeros((nf, zc + 1))
        self.dmu = np.zeros((nf, zc + 1))
        self.e_fib = np.zeros((nf, 2))
        self.vir_fib = np.zeros((nf, 3, 3))
        self.delta = np.zeros((nf, zc))
        self.slide_count = np.zeros(nf, np.int64)
        self.Fn = np.zeros((nc, 3))
        self.Kn = np.zeros(nc)
        self.moved = np.zeros(nc, np.int8)
        self.changed = np.zeros(nf, np.bool_)
        self.shape = (nf, zc, nc)
        if not hasattr(self, "cell_start"):
            self.fit_cells(1, 2)

    def fit_cells(self, entries: int, cells: int) -> None:
        """Cell-list buffers of the contact search, reused across passes (grown 1.25x)."""
        n = int(entries * 1.25) + 16
        self.cell_start = np.zeros(max(int(cells * 1.25) + 1, 2), np.int64)
        self.ent_f = np.zeros(n, np.int32)
        self.ent_j = np.zeros(n, np.int32)
        self.ent_u = np.zeros(n)
        self.ent_x = np.zeros((n, 3))
        self.ent_c = np.zeros(n, np.int32)
        self.need = np.zeros(2, np.int64)


@dataclass
class Clock:
    """Where the run is: global step, time, stage, and the box at the stage start."""
    step: int = 0
    time: float = 0.0
    stage: str = "relax"
    stage_time: float = 0.0
    edges0: np.ndarray = field(default_factory=lambda: np.zeros(3))


class Simulation:
    """One run of the model for a resolved config."""

    def __init__(self, config, net: Network | None = None):
        self.config = config
        self.p = kparams.pack(config)
        if net is None:
            net, info = build_network(config)
        else:
            info = BuildInfo(net.n_fibers, net.n_nodes, float("nan"))
        self.net = net
        self.build_info = info
        self.ws = Workspace(net)
        self.counters = np.zeros(ktopo.N_COUNTERS, np.int64)
        self.clock = Clock(edges0=net.edges.copy())
        self.L0 = config.box.L
        self.wall0 = time.perf_counter()

    # ---- geometry --------------------------------------------------------------
    @property
    def d_over_d0(self) -> float:
        return float(self.net.edges[2] / self.L0)

    # ---- the compiled loop -------------------------------------------------------
    def _ensure_capacity(self) -> None:
        net = self.net
        if net.reserve(spare_nodes=2 * net.n_fibers, z_headroom=2) or self.ws.shape != (
                net.n_fibers, net.z_capacity, net.node_capacity):
            self.ws.fit(net)

    def advance(self, nsteps: int, dt: float, rate: float) -> None:
        """Run ``nsteps`` steps of the current stage."""
        net, ws, c = self.net, self.ws, self.clock
        done = 0
        while done < nsteps:
            self._ensure_capacity()
            k, status = run_steps(
                net.R, net.node_alive, net.node_fib, net.node_slot, net.free_nodes, net.meta,
                net.fib_nodes, net.Z, net.fn, net.fimg, net.edges, c.edges0, self.p,
                dt, rate, c.stage_time, c.step, nsteps - done, self.config.numerics.topology_every,
                ws.dvec, ws.rlen, ws.fslot, ws.kslot, ws.mu, ws.dmu, ws.e_fib, ws.vir_fib,
                ws.delta, ws.slide_count, ws.Fn, ws.Kn, ws.moved, ws.changed, self.counters,
                ws.cell_start, ws.ent_f, ws.ent_j, ws.ent_u, ws.ent_x, ws.ent_c, ws.need)
            done += k
            c.step += k
            c.time += k * dt
            c.stage_time += k * dt
            if status == NEED_CAPACITY:
                net.reserve(spare_nodes=2 * net.n_fibers, z_headroom=2)
                self.ws.fit(net)
                if ws.need[0] > ws.ent_f.shape[0] or ws.need[1] > ws.cell_start.shape[0]:
                    ws.fit_cells(ws.need[0], ws.need[1])
        ce = self.config.numerics.check_every
        if not all_finite(net.R, net.node_alive, net.Z, net.fn):
            raise SimulationError(self._where() + ": non-finite node position or fiber fraction")
        if ce and (c.step // ce) != ((c.step - nsteps) // ce):
            self.check()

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
        self._ensure_capacity()
        compute_forces(net.R, net.edges, net.fib_nodes, net.Z, net.fn, net.fimg, self.p,
                       ws.dvec, ws.rlen, ws.fslot, ws.kslot, ws.mu, ws.dmu, ws.e_fib, ws.vir_fib)
        V = float(np.prod(net.edges))
        stress = ws.vir_fib.sum(axis=0) / V
        return float(ws.e_fib[:, 0].sum()), float(ws.e_fib[:, 1].sum()), stress

    def sample(self) -> dict:
        """All time-series observables now; resets the event counters."""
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
            "unmatched": int(self.counters[ktopo.UNMATCHED]),
            "sliding_fraction": float(self.ws.slide_count.sum() / max(2 * nodes, 1)),
            "yield_fraction": float(self.ws.moved[: net.meta[1]].sum() / max(nodes, 1)),
            "wall_time": time.perf_counter() - self.wall0,
        }
        self.counters[:] = 0
        return s

    def snapshot(self, label: str) -> dict:
        net = self.net
        a, b, n, f, img, _ = net.strands()
        alive = np.nonzero(net.node_alive)[0]
        return dict(
            step=self.clock.step, time=self.clock.time, d_over_d0=self.d_over_d0,
            stage=STAGES.index(self.clock.stage), label=label, edges=net.edges.copy(),
            node_id=alive.astype(np.int64), position=net.R[alive].copy(),
            node_fibers=net.node_fib[alive].astype(np.int64),
            strand_nodes=np.stack([a, b], axis=1).astype(np.int64), strand_n=n.copy(),
            strand_fiber=f.astype(np.int64), strand_image=img.astype(np.int32),
            end_n=net.end_n(), fiber_Z=net.Z.astype(np.int64))

    # ---- stages -------------------------------------------------------------------
    def _begin(self, stage: str) -> None:
        c = self.clock
        c.stage = stage
        c.stage_time = 0.0
        c.edges0 = self.net.edges.copy()

    def run(self, sink=None) -> dict:
        """Relax, compress and (optionally) hold; returns the final sample.

        ``sink`` receives ``on_sample(sim, sample)``, ``on_snapshot(sim, label, snap)``
        and ``on_progress(sim, fraction)`` calls.
        """
        sink = sink or NullSink()
        self.relax(sink)
        self.compress(sink)
        if self.config.hold.t > 0:
            self.hold(sink)
        last = self.sample()
        self.final = last
        sink.on_snapshot(self, "final", self.snapshot("final"))
        return last

    def _emit(self, sink) -> dict:
        s = self.sample()
        sink.on_sample(self, s)
        return s

    def relax(self, sink) -> dict:
        """kappa = 0 until node count, <Z> and stress settle (after t_min) or t_max."""
        cfg = self.config.relax
        dt = self.config.numerics.dt
        self._begin("relax")
        prev = self._emit(sink)
        every = max(1, int(round(cfg.sample_dt / dt)))
        n_max = int(math.ceil(cfg.t_max / dt))
        steps = 0
        self.relax_settled = False
        while steps < n_max:
            k = min(every, n_max - steps)
            self._advance_with_progress(sink, k, dt, 0.0, steps, n_max)
            steps += k
            cur = self._emit(sink)
            if self.clock.stage_time >= cfg.t_min - 1e-12 and _settled(prev, cur, cfg.tol):
                self.relax_settled = True
                break
            prev = cur
        self.relaxed = cur if steps else prev
        self.relax_time = self.clock.stage_time
        sink.on_snapshot(self, "relaxed", self.snapshot("relaxed"))
        return self.relaxed

    def compress(self, sink) -> None:
        """Constant-volume compression at Hencky rate ``rate`` down to ``d_final``.

        The step is shortened to ``dt' = t_end / ceil(t_end/dt)`` so that the run ends
        exactly at d_final; samples fall on the nearest step to each ln(d/d0) grid value.
        """
        cfg = self.config.compress
        rate = cfg.rate
        t_end = -math.log(cfg.d_final) / (2.0 * rate)
        n_steps = max(1, int(math.ceil(t_end / self.config.numerics.dt - 1e-9)))
        dt = t_end / n_steps
        self._begin("compress")
        grid = np.arange(0.0, -math.log(cfg.d_final), cfg.sample_dlnd)[1:]
        sample_steps = set(int(round(g / (2 * rate) / dt)) for g in grid)
        snaps = {}
        for d in self.config.output.snapshots:
            if cfg.d_final < d < 1.0:
                snaps[int(round(-math.log(d) / (2 * rate) / dt))] = d
        events = sorted((sample_steps | set(snaps) | {n_steps}) - {0})
        done = 0
        for ev in events:
            if ev > n_steps:
                break
            self._advance_with_progress(sink, ev - done, dt, rate, done, n_steps)
            done = ev
            if ev in sample_steps or ev == n_steps:
                self._emit(sink)
            if ev in snaps:
                sink.on_snapshot(self, f"d={snaps[ev]:.3g}", self.snapshot(f"d={snaps[ev]:.3g}"))

    def hold(self, sink) -> None:
        """Box fixed after pressing: stress relaxation."""
        cfg = self.config.hold
        dt = self.config.numerics.dt
        self._begin("hold")
        n_steps = max(1, int(round(cfg.t / dt)))
        every = max(1, int(round(cfg.sample_dt / dt)))
        done = 0
        while done < n_steps:
            k = min(every, n_steps - done)
            self._advance_with_progress(sink, k, dt, 0.0, done, n_steps)
            done += k
            self._emit(sink)

    def _advance_with_progress(self, sink, nsteps, dt, rate, done, total) -> None:
        left = nsteps
        while left > 0:
            k = min(left, MAX_CHUNK)
            self.advance(k, dt, rate)
            left -= k
            sink.on_progress(self, (done + nsteps - left) / max(total, 1))


def _settled(prev: dict, cur: dict, tol: float) -> bool:
    def rel(a, b, floor):
        return abs(a - b) <= tol * max(abs(a), abs(b), floor)
    s0 = float(np.linalg.norm(prev["stress"]))
    s1 = float(np.linalg.norm(cur["stress"]))
    return (rel(prev["nodes"], cur["nodes"], 1.0) and rel(prev["Z_mean"], cur["Z_mean"], 1.0)
            and rel(s0, s1, 1e-6))


class NullSink:
    def on_sample(self, sim, sample):
        pass

    def on_snapshot(self, sim, label, snap):
        pass

    def on_progress(self, sim, fraction):
        pass
