"""Progress reporting: a live bar on a terminal, plain log lines in batch jobs."""

from __future__ import annotations

import sys
import time


def _fmt_time(s: float) -> str:
    if s != s or s == float("inf"):
        return "--:--"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h:d}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


class Reporter:
    """Shows stage, d/d0, sigma_c and the stage's ETA.

    ``mode``: "bar" (rewrites one terminal line), "log" (a line every ``every``
    seconds) or "quiet". ``auto`` picks bar on a terminal and log otherwise.
    """

    def __init__(self, mode: str = "auto", every: float = 5.0, stream=None):
        self.stream = stream or sys.stderr
        if mode == "auto":
            mode = "bar" if getattr(self.stream, "isatty", lambda: False)() else "log"
        self.mode = mode
        self.every = every
        self.last_print = 0.0
        self.sigma_c = float("nan")
        self.stage_start = time.perf_counter()
        self.stage = None

    def start(self, sim, resumed: str = ""):
        """``resumed``: the line to show instead of the network's, for a resumed run."""
        self.t0 = time.perf_counter()
        if self.mode != "quiet" and resumed:
            self._line(resumed, final=True)
        elif self.mode != "quiet":
            n = sim.net
            self._line(
                f"built {n.n_fibers} fibers, {n.n_nodes} slip-links "
                f"(D_c = {sim.build_info.D_c:.4g}) in a {sim.config.box.L:g}^3 box",
                final=True,
            )
        if self.mode != "quiet":
            # what the config costs in accuracy (fibernet.limits), said where the run
            # starts: after the checks that may still refuse it, so a refused command
            # stays one line, and on every resume
            from .limits import warnings

            for w in warnings(sim.config):
                self._line(f"fibernet: warning: {w}", final=True)

    def warn(self, text: str) -> None:
        """One ``fibernet: warning: ...`` line (not in quiet mode)."""
        if self.mode != "quiet":
            self._line(f"fibernet: warning: {text}", final=True)

    def sample(self, sim, s):
        self.sigma_c = s["sigma_c"]

    def progress(self, sim, fraction):
        if self.mode == "quiet":
            return
        now = time.perf_counter()
        stage = sim.clock.stage
        if stage != self.stage:
            self.stage = stage
            self.stage_start = now
            self.stage_frac0 = fraction
        el = now - self.stage_start
        df = fraction - self.stage_frac0
        eta = el * (1.0 - fraction) / df if df > 0 else float("nan")
        if self.mode == "bar":
            if now - self.last_print < 0.2 and fraction < 1.0:
                return
            width = 24
            fill = int(width * min(max(fraction, 0.0), 1.0))
            bar = "#" * fill + "." * (width - fill)
            self._line(
                f"{stage:8s} [{bar}] d/d0={sim.d_over_d0:.3f} sigma_c={self.sigma_c:.4g} "
                f"t={sim.clock.time:.4g} ETA {_fmt_time(eta)}"
            )
        elif now - self.last_print >= self.every:
            self._line(
                f"[{_fmt_time(now - self.t0)}] {stage} {100 * fraction:5.1f}% "
                f"d/d0={sim.d_over_d0:.4f} sigma_c={self.sigma_c:.5g} nodes={sim.net.n_nodes} "
                f"t={sim.clock.time:.5g} ETA {_fmt_time(eta)}",
                final=True,
            )
        self.last_print = now

    def finish(self, sim, summary):
        if self.mode == "quiet":
            return
        if self.mode == "bar":
            self.stream.write("\n")
        self._line(format_summary(summary, sim.config), final=True)

    def _line(self, text: str, final: bool = False):
        if self.mode == "bar" and not final:
            self.stream.write("\r" + text[:160].ljust(100))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def _charge_lines(s: dict) -> list[str]:
    """The realised lengths and the rods' orientation, where the run has them."""
    out = []
    n = s.get("lengths")
    if n:
        out.append(
            f"  lengths   : number-average {n['number_average']:.4g}, weight-average "
            f"{n['weight_average']:.4g}, cv {n['cv']:.3g} (n0; {n['min']:.3g} to {n['max']:.3g})"
        )
    a = s.get("rod_a2")
    if a:
        out.append(
            f"  rods a2   : a_xx = {a[0][0]:.4f}, a_yy = {a[1][1]:.4f}, a_zz = {a[2][2]:.4f}"
        )
    return out


def _physical_lines(s: dict, config) -> list[str]:
    """The final sigma_c and the scales in SI units, where ``config`` has ``[material]``
    (:func:`fibernet.material.summary`)."""
    from .material import summary

    text = summary(config, s["final_sigma_c"], s["final_d_over_d0"]) if config else ""
    return [f"  physical  : {text}"] if text else []


def format_summary(s: dict, config=None) -> str:
    """The lines ``fibernet run`` ends with; ``config``: the run's, for the physical
    values of a ``[material]``."""
    lines = [
        "fibernet run finished",
        f"  network   : {s['fibers']} fibers, {s['initial_contacts']} initial contacts (D_c = {s['D_c']:.4g})",
        *_charge_lines(s),
        f"  relaxed   : {s['relaxed_nodes']} slip-links, <Z> = {s['relaxed_Z_mean']:.3f}, "
        f"sigma_c = {s['relaxed_sigma_c']:.4g} after t = {s['relax_time']:.4g}"
        f"{'' if s['relax_settled'] else ' (t_max reached before settling)'}",
        f"  final     : d/d0 = {s['final_d_over_d0']:.4f}, sigma_c = {s['final_sigma_c']:.5g}, "
        f"{s['final_nodes']} slip-links, <Z> = {s['final_Z_mean']:.3f}",
        *([f"  press     : {s['compress_end']}"] if s.get("compress_end") else []),
        *_physical_lines(s, config),
        f"  run       : {s['steps']} steps, {s['samples']} samples, {s['snapshots']} snapshots, "
        f"wall time {s['wall_time']:.1f} s",
    ]
    if s.get("path"):
        lines.append(f"  output    : {s['path']}")
    return "\n".join(lines)
