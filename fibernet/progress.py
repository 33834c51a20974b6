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


STAGES = ("relax", "compress", "hold")


def planned_steps(config) -> dict:
    """The most steps each stage of ``config`` takes: relax to ``relax.t_max`` (it stops
    earlier once settled), compress as planned (force mode: to ``compress.t_max``),
    hold ``hold.t``; {} where the plan cannot be computed."""
    import math

    from .plan import compress_steps

    try:
        dt = config.numerics.dt
        hold = config.hold.t
        return {
            "relax": int(math.ceil(config.relax.t_max / dt)),
            "compress": int(compress_steps(config)[1]),
            "hold": max(1, int(round(hold / dt))) if hold > 0 else 0,
        }
    except Exception:  # a config without a plan (a test's stand-in): the stage's ETA
        return {}


class Reporter:
    """Shows stage, d/d0, sigma_c and the run's ETA.

    ``mode``: "bar" (rewrites one terminal line), "log" (a line every ``every``
    seconds, the first after the first chunk of steps), "lines" (only those progress
    lines, for a sweep's points, with the compile note and the run's own warnings: no
    start lines, config warnings or summary) or "quiet".
    ``auto`` picks bar on a terminal and log otherwise. ``echo``: a callable taking one
    line, instead of writing to ``stream``; ``prefix`` starts every line (a sweep's
    ``[k/N] label: ``); ``clock``: the wall clock in seconds (tests pass a fake one).

    The ETA is the planned steps left (the rest of this stage and the stages after it,
    relax counted to its t_max) over the steps per wall second since the end of the
    first chunk: the first chunk carries numba's compilation and is left out.
    ``--:--`` until there is a second chunk to measure.
    """

    def __init__(
        self,
        mode: str = "auto",
        every: float = 5.0,
        stream=None,
        *,
        clock=time.perf_counter,
        echo=None,
        prefix: str = "",
    ):
        self.stream = stream or sys.stderr
        self.echo = echo
        if mode == "auto":
            tty = echo is None and getattr(self.stream, "isatty", lambda: False)()
            mode = "bar" if tty else "log"
        self.mode = mode
        self.every = every
        self.clock = clock
        self.prefix = prefix
        self.last_print = None
        self.sigma_c = float("nan")
        self.stage = None
        self.plan: dict = {}
        self.t0 = self.clock()
        self.made = self.t0  # the command's start, near enough: it makes its reporter first
        self.setup = None  # seconds from then to start(): the build, or reading a checkpoint
        self.resumed = False
        self.first = None  # (wall, step) at the end of the first chunk
        # (set-up, compile and first steps, run) in seconds, set by finish
        self.timing = None

    def start(self, sim, resumed: str = ""):
        """``resumed``: the line to show instead of the network's, for a resumed run."""
        self.t0 = self.clock()
        self.setup = self.t0 - self.made
        self.resumed = bool(resumed)
        self.first = None
        self.plan = planned_steps(getattr(sim, "config", None))
        if self.mode == "quiet":
            return
        if self.mode == "lines":
            # a sweep's point (an array task's log): its start line and the config's
            # warnings are the sweep's, but the first run's silent compilation is not
            self._compile_note(sim)
            return
        if resumed:
            self._line(resumed, final=True)
        else:
            n = sim.net
            self._line(
                f"built {n.n_fibers} fibers, {n.n_nodes} slip-links "
                f"(D_c = {sim.build_info.D_c:.4g}) in a {sim.config.box.L:g}^3 box",
                final=True,
            )
        # what the config costs in accuracy (fibernet.limits), said where the run
        # starts: after the checks that may still refuse it, so a refused command
        # stays one line, and on every resume
        from .limits import warnings

        for w in warnings(sim.config):
            self._line(f"fibernet: warning: {w}", final=True)
        self._compile_note(sim)

    def _compile_note(self, sim) -> None:
        # the first run's silent half minute, said before it starts
        from .compilation import note

        line = note(getattr(sim, "build_compile_s", 0.0))
        if line:
            self._line(line, final=True)

    def warn(self, text: str) -> None:
        """One ``fibernet: warning: ...`` line (not in quiet mode; a sweep's point
        prefixes it with its label)."""
        if self.mode != "quiet":
            self._line(f"fibernet: warning: {text}", final=True)

    def sample(self, sim, s):
        self.sigma_c = s["sigma_c"]

    def eta(self, stage: str, fraction: float, step: int, now: float) -> float:
        """Seconds left, or nan before there is an estimate (see the class)."""
        if self.first is None or stage not in self.plan:
            return float("nan")
        t1, step1 = self.first
        if now <= t1 or step <= step1:
            return float("nan")
        rate = (step - step1) / (now - t1)
        later = STAGES[STAGES.index(stage) + 1 :]
        left = (1.0 - min(max(fraction, 0.0), 1.0)) * self.plan[stage]
        left += sum(self.plan.get(s, 0) for s in later)
        return left / rate

    def progress(self, sim, fraction):
        now = self.clock()
        step = int(sim.clock.step)
        if self.first is None:
            self.first = (now, step)
        if self.mode == "quiet":
            return
        stage = sim.clock.stage
        self.stage = stage
        eta = self.eta(stage, fraction, step, now)
        if self.mode == "bar":
            if self.last_print is not None and now - self.last_print < 0.2 and fraction < 1.0:
                return
            width = 24
            fill = int(width * min(max(fraction, 0.0), 1.0))
            bar = "#" * fill + "." * (width - fill)
            self._line(
                f"{stage:8s} [{bar}] d/d0={sim.d_over_d0:.3f} sigma_c={self.sigma_c:.4g} "
                f"t={sim.clock.time:.4g} ETA {_fmt_time(eta)}"
            )
        elif self.last_print is None or now - self.last_print >= self.every:
            self._line(
                f"[{_fmt_time(now - self.t0)}] {stage} {100 * fraction:5.1f}% "
                f"d/d0={sim.d_over_d0:.4f} sigma_c={self.sigma_c:.5g} nodes={sim.net.n_nodes} "
                f"t={sim.clock.time:.5g} ETA {_fmt_time(eta)}",
                final=True,
            )
        else:
            return
        self.last_print = now

    def finish(self, sim, summary):
        now = self.clock()
        if self.first is not None:
            self.timing = (self.setup or 0.0, self.first[0] - self.t0, now - self.first[0])
        if self.mode in ("quiet", "lines"):
            return
        if self.mode == "bar":
            self.stream.write("\n")
        s = dict(summary)
        if self.timing is not None:
            s["timing"] = self.timing
            s["resumed"] = self.resumed
        self._line(format_summary(s, sim.config), final=True)

    def _line(self, text: str, final: bool = False):
        if self.echo is not None:
            for line in text.splitlines():
                self.echo(self.prefix + line)
            return
        if self.mode == "bar" and not final:
            self.stream.write("\r" + (self.prefix + text)[:160].ljust(100))
        else:
            self.stream.write("".join(self.prefix + ln + "\n" for ln in text.splitlines()))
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


def timing_text(timing, resumed: bool = False, wall: float = 0.0) -> str:
    """The wall time split of :attr:`Reporter.timing` (this process only) as
    ``" (build: B s, compile and first steps: C s, run: R s)"``, or ``""`` without one:
    the set-up (the network's build, or for a resumed run, ``"resume"``: reading its
    checkpoint and output), from the start of stepping to the end of the first chunk of
    steps (numba's compilation or cache load, the first sample and checkpoint, the first
    steps), and the rest of the run to its end (the last sample, the file closed and
    verified). A resumed run's wall time ``wall`` also counts its earlier pieces from
    the end of their build to the checkpoint it resumed from (the checkpoint's
    ``wall_elapsed``; their split is not kept, and work past that checkpoint was done
    again): they are the rest."""
    if not timing:
        return ""
    t = timing
    parts = [
        f"{'resume' if resumed else 'build'}: {t[0]:.1f} s",
        f"compile and first steps: {t[1]:.1f} s",
        f"run: {t[2]:.1f} s",
    ]
    if resumed and wall - sum(t) >= 0.05:
        parts.append(f"earlier pieces to the checkpoint: {wall - sum(t):.1f} s")
    return f" ({', '.join(parts)})"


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
        f"wall time {s['wall_time']:.1f} s"
        f"{timing_text(s.get('timing'), s.get('resumed', False), s['wall_time'])}",
    ]
    if s.get("path"):
        lines.append(f"  output    : {s['path']}")
    return "\n".join(lines)
