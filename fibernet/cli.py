"""Command line: parse, load, call, report. No physics here."""

from __future__ import annotations

import contextlib
import math
import os
import shlex
import sys
from importlib import resources

import click

from . import __version__
from .config import ConfigError, load_config
from .errors import one_line
from .schema import RESULT_NEUTRAL_KEYS


class UserError(click.ClickException):
    """A mistake of the user's: one line on stderr, exit code 2."""

    exit_code = 2

    def show(self, file=None):
        click.echo(f"fibernet: error: {self.message}", err=True)


def _load(config_path, overrides, check=True):
    """The resolved config; with ``check``, also refused here, before any file is made,
    when it cannot or must not run (fibernet.limits). Its warnings are the run's
    reporter's to show, once the run really starts."""
    try:
        cfg = load_config(config_path, list(overrides))
        return _checked(cfg) if check else cfg
    except ConfigError as e:
        raise _user_error(e) from None


def _checked(cfg):
    """``cfg``, or a UserError from :func:`fibernet.limits.check`."""
    from .limits import check

    try:
        check(cfg)
    except ConfigError as e:
        raise _user_error(e) from None
    return cfg


def _user_error(e: ConfigError) -> UserError:
    """The one-line error of a config error; the embedded quickstart named as the user
    knows it (``fibernet run`` without CONFIG), not by its path inside the install."""
    if e.source == default_config_path():
        e = ConfigError("the built-in quickstart config", e.key, e.message)
    return UserError(str(e))


def default_config_path():
    """The embedded quickstart config shipped inside the package."""
    return str(resources.files("fibernet") / "quickstart.toml")


# A command-line process (the console script, python -m fibernet) may end itself at
# once when a stop request finds no safe point in time; the CLI called in-process
# (tests, notebooks) must not, and stops at the next safe point instead.
HARD_STOP = False


def entry():
    """The console script: :func:`main` as its own process.

    A stop signal (:data:`fibernet.guard.STOP_SIGNALS`) outside the commands' own
    handling of it (a run's safe points, an export's clean-up) raises
    :class:`~fibernet.guard.Signalled` in the main thread: the command's ``except`` and
    ``finally`` clauses remove what it was writing, and the process exits 128 + signal
    with one line. Before, Ctrl-C there was click's "Aborted!" with exit 1 (or a
    KeyboardInterrupt traceback), and SIGTERM, SIGHUP or SIGUSR1 ended the process
    with no clean-up (a plot's temporary picture was left)."""
    global HARD_STOP
    HARD_STOP = True
    import signal

    from .guard import STOP_SIGNALS, Signalled, signal_name
    from .machine import return_freed_memory

    def stop(signum, frame):
        raise Signalled(signum)

    for s in STOP_SIGNALS:
        signal.signal(s, stop)
    return_freed_memory()
    try:
        main()
    except Signalled as e:
        with contextlib.suppress(Exception):
            click.echo(f"fibernet: interrupted by {signal_name(e.signum)}", err=True)
        sys.exit(128 + e.signum)


set_option = click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="SECTION.KEY=VALUE",
    help="Override one config key (repeatable), e.g. --set compress.rate=0.1",
)


def check_thread_env() -> None:
    """Refuse a NUMBA_NUM_THREADS (or NUMBA_THREADING_LAYER) that numba cannot use,
    before anything imports numba.

    numba reads the variable once, at its import: 0 or a negative number then fail with
    a 22-line traceback, and text that is no number gives a 9-line warning and all the
    cores instead of the number meant. More threads than cores is numba's to allow.
    """
    layer = os.environ.get("NUMBA_THREADING_LAYER")
    if layer is not None and layer not in NUMBA_LAYERS:
        # numba reads it at the first parallel kernel: a traceback from inside the run
        raise UserError(
            f"environment variable NUMBA_THREADING_LAYER={layer!r}: expected one of "
            f"{', '.join(NUMBA_LAYERS)} (unset it for numba's default)"
        )
    text = os.environ.get("NUMBA_NUM_THREADS")
    if text is None:
        return
    try:
        n = int(text)  # the conversion numba applies
    except ValueError:
        n = 0
    if n < 1:
        raise UserError(
            f"environment variable NUMBA_NUM_THREADS={text!r}: expected a whole "
            f"number of threads >= 1 (unset it to use all cores)"
        )


# the values numba takes for NUMBA_THREADING_LAYER: a backend, or a property one must have
NUMBA_LAYERS = ("default", "safe", "forksafe", "threadsafe", "tbb", "omp", "workqueue")


class Seconds(click.FloatRange):
    """A finite number of seconds > 0 (click's FloatRange lets nan through: every
    comparison with it is false)."""

    name = "seconds"

    def __init__(self):
        super().__init__(min=0, min_open=True)

    def convert(self, value, param, ctx):
        x = super().convert(value, param, ctx)
        if not math.isfinite(x):
            self.fail(f"expected a finite number of seconds > 0, got {value!r}", param, ctx)
        return x


class OutPath(click.Path):
    """An output path that is not empty: ``-o ""`` would name no file, and the hidden
    name a file is written under until complete would be made from the directory's;
    nor ``-``, which names standard output in other tools, a file named ``-`` here."""

    def convert(self, value, param, ctx):
        if isinstance(value, str) and not value.strip():
            self.fail("expected a file name, got an empty one", param, ctx)
        if value == "-":  # not standard output: it would be a file named "-"
            self.fail("expected a file name; '-' (standard output) is not written to", param, ctx)
        if isinstance(value, str):
            try:
                value.encode("utf-8")
            except UnicodeEncodeError:
                # bytes the locale could not decode: the file records its own name as
                # UTF-8 text, which failed after the network was built
                self.fail(f"expected a name in UTF-8, got {value!r}", param, ctx)
        if isinstance(value, str) and value.endswith(os.sep) and not os.path.isdir(value):
            # a folder meant to hold the default name, which is not there
            self.fail(f"directory {value} does not exist", param, ctx)
        return super().convert(value, param, ctx)


_NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", ())  # click >= 8.2


def _one_line_usage(e: click.UsageError) -> click.ClickException:
    """click's usage error (usage, hint and message on 4+ lines) as one UserError line."""
    if isinstance(e, _NO_ARGS_IS_HELP):
        return e  # a bare group prints its help: asked for, not a mistake to shorten
    names = []
    ctx = e.ctx
    while ctx is not None and ctx.parent is not None:
        names.append(ctx.info_name)
        ctx = ctx.parent
    command = " ".join(["fibernet", *reversed(names)])
    text = one_line(e.format_message()).rstrip(".")
    return UserError(f"{text[:1].lower()}{text[1:]} (see {command} --help)")


class FibernetGroup(click.Group):
    """Keeps the arguments as given, so the output file records the real command line;
    reports every usage error (bad option value, missing argument) in one line."""

    args: list[str] = []

    def main(self, args=None, *a, **kw):
        FibernetGroup.args = list(sys.argv[1:] if args is None else args)
        return super().main(args, *a, **kw)

    def parse_args(self, ctx, args):
        try:
            return super().parse_args(ctx, args)
        except click.UsageError as e:
            raise _one_line_usage(e) from None

    def invoke(self, ctx):
        # Subcommands (and the sweep group's) parse their options in here.
        try:
            check_thread_env()
            return super().invoke(ctx)
        except click.UsageError as e:
            raise _one_line_usage(e) from None


@click.group(cls=FibernetGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="fibernet")
def main():
    """fibernet: slip-link simulations of long-fiber networks pressed in a mold.

    \b
    Examples:
      fibernet run                          # the embedded quickstart config
      fibernet run configs/paper.toml -o paper.h5
      fibernet validate configs/paper.toml --set compress.rate=1e-3
      fibernet resume paper.h5              # after an interruption
      fibernet inspect paper.h5

    \b
    Exit codes: 0 done; 1 the run failed (a fault, reported with step, time and
    d/d0) or, for a sweep, some of its points failed or are missing; 2 a mistake
    in the inputs or a file problem (one line on stderr);
    130 / 143 stopped by SIGINT / SIGTERM with a checkpoint to resume from (129 / 138:
    SIGHUP / SIGUSR1, handled as SIGTERM).
    """


progress_every_option = click.option(
    "--progress-every",
    "progress_every",
    type=Seconds(),
    metavar="S",
    help="Seconds between progress log lines without a terminal (default: output.progress_every).",
)


@main.command(short_help="Build, relax and compress one network; write one HDF5 file.")
@click.argument("config", required=False, type=click.Path())
@click.option(
    "-o",
    "--output",
    "out",
    type=OutPath(),
    help="Output HDF5 file (default: CONFIG's name with .h5, in the current directory).",
)
@set_option
@click.option("--overwrite", is_flag=True, help="Replace an existing output file.")
@click.option(
    "--resume",
    is_flag=True,
    help="Continue OUT from its checkpoint (OUT.ckpt) if it has one (that of a stopped "
    "--overwrite of a finished OUT continues it, and it replaces OUT when it ends); a "
    "finished OUT without one is left as it is; otherwise the run starts. Refused if "
    "the config differs in anything but threads, check_every and output cadence.",
)
@click.option("-q", "--quiet", is_flag=True, help="No progress output, no warnings and no summary.")
@progress_every_option
def run(config, out, overrides, overwrite, resume, quiet, progress_every):
    """Build, relax and compress one network; write one HDF5 file.

    Without CONFIG the embedded quickstart config runs (a small box, under a
    minute). Progress goes to stderr: a live bar on a terminal, a log line every
    output.progress_every seconds (or --progress-every S) otherwise, with the
    stage, d/d0, sigma_c and the run's ETA. The summary splits the wall time into
    the build, compile and first steps (to the end of the first chunk) and the run
    after it.

    The run checkpoints to OUT.ckpt every output.checkpoint_every seconds and at
    the end of each stage. SIGINT (Ctrl-C), SIGTERM, SIGHUP or SIGUSR1 stops it at the
    next safe point with a checkpoint (exit 128 + signal: 130 / 143 / 129 / 138); `fibernet resume OUT` continues it,
    and the result is the same to the bit as an uninterrupted run's.

    \b
    Examples:
      fibernet run configs/quickstart.toml
      fibernet run configs/paper.toml -o paper.h5 --set network.n_t=20
      fibernet run configs/paper.toml --set hold.t=50 --overwrite
      fibernet run configs/paper.toml -o paper.h5 --resume     # in a requeued batch job
    """
    path = config or default_config_path()
    cfg = _load(path, overrides)
    if out is None:
        out = os.path.splitext(os.path.basename(path))[0] + ".h5"
    if os.path.isdir(out):
        raise UserError(
            f"output path {out} is a directory; expected a file name such as {out}/run.h5"
        )
    if resume and overwrite:
        raise UserError("--resume and --overwrite exclude each other")
    if not resume and not overwrite:
        from .checkpoint import CheckpointError
        from .guard import LockedError
        from .output import OutputError
        from .ownership import check_new_run

        try:
            note = check_new_run(out)
        except (CheckpointError, OutputError, LockedError) as e:
            raise UserError(str(e)) from None
        if note and not quiet:
            click.echo(f"fibernet: {note}", err=True)
    _run(cfg, out, overwrite=overwrite, resume=resume, quiet=quiet, every=progress_every)


def _run(cfg, out, *, overwrite, resume, quiet, every=None):
    """Run with signal handling and map every outcome to its message and exit code."""
    from . import checkpoint, guard
    from .build import BuildError
    from .engine import SimulationError
    from .output import OutputError, WriteError
    from .progress import Reporter
    from .runner import Aborted, Interrupted, StopFlag
    from .runner import run as run_config

    reporter = Reporter("quiet" if quiet else "auto", every=every or cfg.output.progress_every)
    stop = StopFlag()
    again = f"fibernet resume {shlex.quote(out)}"
    hook = sys.unraisablehook
    sys.unraisablehook = _quiet_hdf5_unraisable(hook)
    try:
        summary = guard.supervise(
            lambda: run_config(
                cfg,
                out,
                overwrite=overwrite,
                reporter=reporter,
                resume=resume,
                command=shlex.join(["fibernet", *FibernetGroup.args]),
                stop=stop,
            ),
            stop,
            echo=_echo_err,
            hard=HARD_STOP,
        )
    except Interrupted as e:
        if e.checkpoint is None:
            click.echo(
                f"fibernet: interrupted by {_signal_name(e.signum)} during {e.where}; "
                f"nothing was written",
                err=True,
            )
        else:
            click.echo(
                f"fibernet: interrupted by {_signal_name(e.signum)} at {e.where}; checkpoint "
                f"in {e.checkpoint}; resume with: {again}",
                err=True,
            )
        sys.exit(128 + e.signum)
    except Aborted as e:
        click.echo(
            f"fibernet: stopped by a second {_signal_name(e.signum)} without a new checkpoint"
            + (
                f"; resume from the last one with: {again}"
                if e.checkpoint
                else "; no checkpoint was written"
            ),
            err=True,
        )
        sys.exit(128 + e.signum)
    except checkpoint.ResumeError as e:
        hint = (
            ""
            if isinstance(e, checkpoint.ForeignCheckpoint)
            else " (--overwrite starts the run over)"
        )
        raise UserError(f"{e}{hint}") from None
    except checkpoint.CheckpointError as e:
        if not os.path.exists(checkpoint.path_for(out)):  # the first one failed
            raise UserError(f"{e}; no checkpoint was written, so nothing to resume") from None
        raise UserError(f"{e}; the previous checkpoint is kept; resume with: {again}") from None
    except WriteError as e:
        # HDF5 cannot be trusted to close a file whose writes failed (it may crash
        # flushing it at exit): report, then leave without the interpreter's cleanup
        click.echo(f"fibernet: error: {e}", err=True)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(UserError.exit_code)
    except ConfigError as e:
        raise _user_error(e) from None
    except (OutputError, BuildError) as e:
        raise UserError(str(e)) from None
    except SimulationError as e:
        click.echo(f"fibernet: run failed: {e}", err=True)
        sys.exit(1)
    finally:
        sys.unraisablehook = hook
    if summary.get("already_complete") and not quiet:
        click.echo(f"{out} is already complete; nothing to do", err=True)


def _echo_err(text):
    click.echo(text, err=True)


def _quiet_hdf5_unraisable(default):
    """After a failed write, h5py objects that are freed report the same failure again
    as "Exception ignored" tracebacks; the one-line error already said it."""

    def hook(unraisable):
        if "h5py" in repr(getattr(unraisable, "object", "")) or "file write failed" in str(
            getattr(unraisable, "exc_value", "")
        ):
            return
        default(unraisable)

    return hook


def _signal_name(signum: int) -> str:
    from .guard import signal_name

    return signal_name(signum)


@main.command("resume", short_help="Continue the run of OUTPUT from its checkpoint OUTPUT.ckpt.")
@click.argument("output", type=click.Path())
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="SECTION.KEY=VALUE",
    help=f"Change a setting that does not change results ({', '.join(RESULT_NEUTRAL_KEYS)}).",
)
@click.option("-q", "--quiet", is_flag=True, help="No progress output, no warnings and no summary.")
@progress_every_option
def resume_command(output, overrides, quiet, progress_every):
    """Continue the run of OUTPUT from its checkpoint OUTPUT.ckpt.

    The config is the one stored with the run. The resumed run's samples are
    identical to the bit to those of a run that was never stopped. A finished
    OUTPUT is left as it is (exit 0), unless the checkpoint beside it is that of a
    stopped `run --overwrite` of it: that run goes on, and replaces OUTPUT when it
    ends. An unfinished OUTPUT without a checkpoint (killed while building its
    network) is started again from its stored config.

    \b
    Examples:
      fibernet resume paper.h5
      fibernet resume paper.h5 --set numerics.threads=8 --set output.checkpoint_every=60
    """
    from . import checkpoint
    from .output import OutputError
    from .ownership import resume_state

    if os.path.isdir(output):
        raise UserError(f"{output}: is a directory")
    if str(output).lower().endswith(".toml") and not os.path.lexists(checkpoint.path_for(output)):
        # a config, not an output: no hint at --overwrite near the user's own file
        raise UserError(
            f"{output}: is a config, not a run's output; resume takes the output file "
            f"(run it with: fibernet run {shlex.quote(str(output))})"
        )
    try:
        state, found = resume_state(output)
    except (checkpoint.CheckpointError, OutputError) as e:
        hint = (
            ""
            if isinstance(e, checkpoint.ForeignCheckpoint)
            else " (--overwrite with fibernet run starts the run over)"
        )
        raise UserError(f"{e}{hint}") from None
    if state == "missing":
        raise UserError(f"{output}: no such file, and no checkpoint {checkpoint.path_for(output)}")
    if state == "complete":
        try:
            # its --set checked all the same, on its own config (one [material] key is
            # a whole [material] there): a mistyped key is said, not passed over
            try:
                stored = checkpoint.stored_config(found["config_toml"], output)
            except checkpoint.CheckpointError:  # another version's: the keys at least
                stored = load_config(None)
            stored.with_neutral_overrides(overrides)
        except ConfigError as e:
            raise UserError(str(e)) from None
        if not quiet:
            click.echo(f"{output} is already complete; nothing to do", err=True)
        return
    toml = found.config_toml if state == "checkpoint" else found["config_toml"]
    source = found.path if state == "checkpoint" else output
    try:
        cfg = checkpoint.stored_config(toml, source)
    except checkpoint.CheckpointError as e:
        raise UserError(str(e)) from None
    try:
        cfg = cfg.with_neutral_overrides(overrides)
    except ConfigError as e:
        raise UserError(str(e)) from None
    from .limits import lengths_gone

    if not (state == "checkpoint" and lengths_gone(cfg)):  # the run says it goes on without
        cfg = _checked(cfg)
    if state == "checkpoint" and found.meta.get("code") != checkpoint.code_digest() and not quiet:
        click.echo(
            f"fibernet: warning: {found.path} was written by other fibernet code; the "
            f"resumed samples may differ in the last bits from an uninterrupted run's",
            err=True,
        )
    _run(cfg, output, overwrite=False, resume=True, quiet=quiet, every=progress_every)


@main.command(short_help="Check CONFIG and print the fully resolved config.")
@click.argument("config", required=False, type=click.Path())
@set_option
def validate(config, overrides):
    """Check CONFIG and print the fully resolved config (all defaults filled in; a
    derived key left unset, such as model.F_y_slide, as a comment, so that an edited copy
    keeps deriving it).

    The config is also checked as a run would check it before building: refused
    (exit 2) when it cannot fit in this machine's memory, when its box is degenerate
    or its time step is known to give wrong numbers; warnings go to stderr. The
    estimate (fibers, slip-links, peak memory, work) ends the output as TOML
    comments, so the output stays a valid config.

    \b
    Example:
      fibernet validate configs/paper.toml --set model.F_y_slide=1e-3
    """
    from . import limits

    cfg = _load(config or default_config_path(), overrides, check=False)
    try:
        notes = limits.check(cfg)
    except ConfigError as e:
        raise _user_error(e) from None
    for note in notes:
        click.echo(f"fibernet: warning: {note}", err=True)
    click.echo(cfg.to_toml(template=True), nl=False)
    click.echo("\n".join(f"# {line}" for line in limits.report(cfg)))


# --------------------------------------------------------------------------
# fibernet inspect
# --------------------------------------------------------------------------


@main.command(
    "inspect", short_help="Say what an output file, a checkpoint or a sweep directory holds."
)
@click.argument("file", type=click.Path())
def inspect_command(file):
    """Say what an output file (or a checkpoint, FILE.ckpt, or a sweep) holds.

    Config summary, stages done, samples, snapshots, whether the run finished, and
    its last checkpoint. The whole file is read, so a damaged one is reported
    (one line, exit 2) rather than described. Of a sweep directory: what it sweeps
    and each point's state (complete, running, stopped with a checkpoint,
    incomplete, missing, or a conflict). A sweep's summary.h5 and an XDMF export's
    data file are named as such.

    \b
    Examples:
      fibernet inspect paper.h5
      fibernet inspect paper.h5.ckpt
      fibernet inspect paper-fig2-length
    """
    from . import api, checkpoint
    from .output import OutputError, read

    if os.path.isdir(file):
        from .sweep import MANIFEST, SweepError
        from .sweep.status import describe_directory

        if not os.path.isfile(os.path.join(file, MANIFEST)):
            raise UserError(
                f"{file} is a directory without {MANIFEST} (not a sweep's); inspect one of "
                f"its files: fibernet inspect {shlex.quote(os.path.join(file, 'NAME.h5'))}"
            )
        try:
            click.echo("\n".join(describe_directory(file)))
        except SweepError as e:
            raise UserError(str(e)) from None
        return
    if file.endswith(checkpoint.SUFFIX):
        try:
            c = checkpoint.load(file)
            cfg = checkpoint.stored_config(c.config_toml, file)
        except checkpoint.CheckpointError as e:
            raise UserError(str(e)) from None
        click.echo("\n".join(api.describe_checkpoint(c, cfg)))
        return
    try:
        data = read(file)
    except OutputError as e:
        if not os.path.lexists(file) and os.path.lexists(checkpoint.path_for(file)):
            raise UserError(
                f"{e}; its checkpoint is there: fibernet inspect {checkpoint.path_for(file)}"
            ) from None
        from .export import describe_sidecar
        from .sweep.summaries import describe_summary

        other = os.path.isfile(file) and (describe_summary(file) or describe_sidecar(file))
        if other:
            click.echo("\n".join(other))
            return
        cpath = checkpoint.path_for(file)
        if os.path.lexists(cpath) and not checkpoint.is_foreign(cpath):
            # a file a full disk or a crash damaged: its checkpoint holds what it should
            raise UserError(
                f"{e}; its checkpoint {cpath} is there: fibernet resume "
                f"{shlex.quote(file)} rebuilds the file from it"
            ) from None
        raise UserError(str(e)) from None
    try:
        cfg = checkpoint.stored_config(data["config_toml"], file)
    except checkpoint.CheckpointError as e:
        raise UserError(str(e)) from None
    click.echo("\n".join(api.describe(file, data, cfg)))


# --------------------------------------------------------------------------
# fibernet plot
# --------------------------------------------------------------------------


@main.command(
    "plot", short_help="Plot a quantity against d/d0 or hold time, or a sweep's power law."
)
@click.argument("inputs", nargs=-1, required=True, type=click.Path())
@click.option(
    "-o",
    "--output",
    "out",
    type=OutPath(),
    help="Figure file, .png, .pdf or .svg (default: QUANTITY.png, QUANTITY-hold.png with "
    "--stage hold, inside the sweep directory when one directory is given).",
)
@click.option(
    "--quantity",
    type=click.Choice(["sigma_c", "Z", "nodes", "a_xx", "a_yy", "a_zz"]),
    default="sigma_c",
    show_default=True,
    help="Compressive stress, mean slip-links per fiber, slip-links, or a diagonal "
    "component of the strands' orientation tensor.",
)
@click.option(
    "--van-wyk",
    is_flag=True,
    help="Overlay van Wyk's sigma ~ phi^3 - phi0^3 (phi ~ d0/d), scaled to the first "
    "curve at d/d0 = 0.9.",
)
@click.option(
    "--toll",
    is_flag=True,
    help="Overlay Toll's sigma ~ phi^n - phi0^n (phi ~ d0/d; n = 5 where the first "
    'file\'s network.orientation is "planar", else 3), scaled like --van-wyk.',
)
@click.option(
    "--units",
    type=click.Choice(["reduced", "physical"]),
    default="reduced",
    show_default=True,
    help="sigma_c in the model's units, or in MPa through each file's [material] (docs/units.md).",
)
@click.option(
    "--power-law",
    "power_law",
    is_flag=True,
    help="Plot the index m of sigma_c ~ value^m against d/d0 (least-squares slope over the "
    "swept values, error bars its standard error; local indices as thin lines) from the "
    "sweep directory's power_law.csv, or its summary.",
)
@click.option(
    "--versus",
    metavar="KEY",
    help="Plot sigma_c against the swept value (rate, speed, length, or the swept key) at "
    "the d/d0 of --at, on log-log axes, from the sweep directory's summary.",
)
@click.option(
    "--at",
    metavar="D1,D2,...",
    help="d/d0 values for --versus, each on the summary's grid (default: those of "
    "0.8,0.5,0.3 that are on it).",
)
@click.option(
    "--stage",
    type=click.Choice(["compress", "hold"]),
    default="compress",
    show_default=True,
    help="compress: QUANTITY against d/d0; hold: against the time since the press stopped, "
    "t - t_hold (the files need hold.t > 0).",
)
@click.option(
    "--label",
    "labels",
    multiple=True,
    metavar="TEXT",
    help="Legend text of one curve, instead of the automatic ones (repeatable: one per "
    "curve, in order; replicas of one config are one curve). $...$ is math text.",
)
@click.option("--title", metavar="TEXT", help="Title over the axes.")
@click.option(
    "--xscale",
    type=click.Choice(["linear", "log"]),
    help="Scale of the x axis (default: linear).",
)
@click.option(
    "--yscale",
    type=click.Choice(["linear", "log"]),
    help="Scale of the y axis (default: log for sigma_c against d/d0, else linear).",
)
@click.option(
    "--xlim",
    metavar="LO,HI",
    help="Range of the x axis, two numbers (a d/d0 axis still runs from the higher on the "
    "left to the lower).",
)
@click.option("--ylim", metavar="LO,HI", help="Range of the y axis.")
@click.option("--markers", is_flag=True, help="A marker at every sample (default: lines only).")
@click.option(
    "--style",
    metavar="FILE",
    type=click.Path(),
    help="A matplotlib style file (.mplstyle), or a style name, for fonts, line widths and "
    "the figure size.",
)
@click.option("--overwrite", is_flag=True, help="Replace an existing picture file.")
def plot_command(
    inputs,
    out,
    quantity,
    van_wyk,
    toll,
    units,
    power_law,
    versus,
    at,
    stage,
    labels,
    title,
    xscale,
    yscale,
    xlim,
    ylim,
    markers,
    style,
    overwrite,
):
    """Plot QUANTITY against d/d0 during compression, one curve per config.

    INPUTS are output files or sweep directories (all points of a directory, in
    sweep order). Files that differ only in their seed (replicas) are one curve:
    their mean, in a band of +-1 sample standard deviation. Curves are labelled
    with the config keys in which they differ (n_t, rate, ...), else with the file
    name; a note in a corner gives the box edge L and the model reading. With
    --stage hold, QUANTITY against the time since the press stopped. With
    --power-law or --versus, INPUTS is one summarized sweep directory. Needs pip
    install 'fibernet[plot]'.

    \b
    Examples:
      fibernet plot paper-fig2-length -o fig2.png --van-wyk
      fibernet plot paper-fig3-rate --quantity Z -o fig3-Z.pdf
      fibernet plot paper-fig3-rate --power-law -o fig3-m.png
      fibernet plot paper-speed --versus speed --at 0.8,0.5,0.3
      fibernet plot gmt.h5 --units physical --toll -o gmt.png
      fibernet plot gmt.h5 --quantity a_zz -o gmt-azz.png
      fibernet plot a.h5 b.h5 -o ab.svg --label 'soft' --label 'literal'
      fibernet plot held.h5 --stage hold --xscale log -o relax.pdf
      fibernet plot runs/ --style paper.mplstyle --title 'Fig. 2' --ylim 1e-3,10
    """
    from .output import OutputError
    from .plot import PlotError
    from .plot import plot as make_plot

    summary = "--power-law" if power_law else "--versus" if versus is not None else None
    if power_law and versus is not None:
        raise UserError("--power-law and --versus exclude each other")
    if at is not None and versus is None:
        raise UserError("--at applies to --versus only")
    if summary and (len(inputs) != 1 or not os.path.isdir(inputs[0])):
        raise UserError(f"{summary} takes one sweep directory, got {' '.join(inputs)}")
    curve_only = (
        van_wyk
        or toll
        or quantity != "sigma_c"
        or units != "reduced"
        or stage != "compress"
        or labels
        or markers
        or any(v is not None for v in (xscale, yscale, xlim, ylim))
    )
    if summary and curve_only:
        raise UserError(
            f"{summary}: --quantity, --van-wyk, --toll, --units, --stage, --label, --markers, "
            f"--xscale, --yscale, --xlim and --ylim apply to curves against d/d0"
        )
    if out is None:
        where = inputs[0] if len(inputs) == 1 and os.path.isdir(inputs[0]) else ""
        name = (
            "power_law"
            if power_law
            else f"sigma_c-vs-{versus.rpartition('.')[2]}"
            if summary
            else quantity
            if stage == "compress"
            else f"{quantity}-{stage}"
        )
        out = os.path.join(where, f"{name}.png")
    try:
        if power_law:
            from .plot import plot_power_law

            plot_power_law(inputs[0], out, title=title, style=style, overwrite=overwrite)
        elif summary:
            from .plot import parse_at, plot_versus

            at_values = None if at is None else parse_at(at)
            plot_versus(
                inputs[0], out, versus, at_values, title=title, style=style, overwrite=overwrite
            )
        else:
            import warnings

            from .plot import PlotWarning

            with warnings.catch_warnings(record=True) as left_out:
                warnings.simplefilter("always", PlotWarning)
                make_plot(
                    list(inputs),
                    out,
                    quantity=quantity,
                    van_wyk=van_wyk,
                    toll=toll,
                    units=units,
                    stage=stage,
                    labels=list(labels) or None,
                    title=title,
                    xscale=xscale,
                    yscale=yscale,
                    xlim=xlim,
                    ylim=ylim,
                    style=style,
                    markers=markers,
                    overwrite=overwrite,
                )
            for w in left_out:
                if issubclass(w.category, PlotWarning):
                    click.echo(f"fibernet: warning: {w.message}", err=True)
    except (PlotError, OutputError) as e:
        raise UserError(str(e)) from None
    except OSError as e:
        raise UserError(f"cannot write {out} ({one_line(e)})") from None
    click.echo(f"wrote {out}", err=True)


# --------------------------------------------------------------------------
# fibernet export
# --------------------------------------------------------------------------


@main.command("export", short_help="Export FILE for other tools (ParaView, OVITO, pandas).")
@click.argument("file", type=click.Path())
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["xdmf", "gsd", "csv"]),
    required=True,
    help="xdmf: the network snapshots as fiber polylines for ParaView (OUT.xmf and "
    "OUT.xmf.h5); gsd: the network snapshots as particles and bonds for OVITO "
    "(OUT.gsd); csv: the observables time series as one table.",
)
@click.option(
    "-o",
    "--output",
    "out",
    type=OutPath(),
    help="Export file OUT: .xmf/.xdmf for xdmf (its data go beside it, in OUT "
    "plus .h5), .gsd for gsd, any name for csv (default: FILE's name with .xmf, "
    ".gsd or .csv, beside FILE; a directory puts that name inside it).",
)
@click.option(
    "--snapshot",
    "snapshots",
    multiple=True,
    metavar="LABEL",
    help="Export only this snapshot (xdmf, gsd): a label (final, relaxed, d=0.5) or an "
    "index (0 the first, -1 the last); repeat for several (default: every one).",
)
@click.option("--overwrite", is_flag=True, help="Replace existing export files.")
def export_command(file, fmt, out, overwrite, snapshots):
    """Export FILE for other tools; FILE itself is only read.

    \b
    --format xdmf: OUT.xmf (XDMF 3) and OUT.xmf.h5 (its data, referred to by file
    name: move the two together). One time step per network snapshot; each fiber
    is drawn unwrapped (no segment crosses the periodic box) as a chain of 2-node
    polyline cells, one per strand, with cell data n, fiber_id, strand and stretch
    and point data node_id. Open OUT.xmf in ParaView with the XDMF reader.
    --format gsd: OUT.gsd (HOOMD schema), one frame per snapshot: the slip-links as
    particles (one copy per fiber, unwrapped along it; types slip_link, end_link;
    node_id names the slip-link), the strands as bonds with n, stretch, fiber and
    strand. Open it in OVITO. Needs pip install 'fibernet[gsd]'.
    --format csv: one row per sample, columns step, time and every observable,
    vectors and tensors split (edges_x, stress_xy, Z_hist_0, ...); floats round-trip
    exactly. Layout and units: docs/export.md.

    \b
    Examples:
      fibernet export paper.h5 --format xdmf             # paper.xmf + paper.xmf.h5
      fibernet export paper.h5 --format gsd              # paper.gsd, for OVITO
      fibernet export paper.h5 --format gsd --snapshot final -o final.gsd
      fibernet export paper.h5 --format csv -o paper-observables.csv
      fibernet export paper.h5 --format xdmf -o views/paper.xmf --overwrite
    """
    from . import export as ex
    from . import guard
    from .output import OutputError

    if snapshots and fmt == "csv":
        raise UserError("--snapshot: the csv export is of the samples, not the snapshots")
    if out is not None and os.path.isdir(out):
        out = os.path.join(out, os.path.basename(ex.default_output(file, fmt)))
    try:
        with guard.raise_on_signals():
            if fmt == "xdmf":
                written = ex.export_xdmf(file, out, overwrite=overwrite, snapshots=snapshots)
            elif fmt == "gsd":
                written = (ex.export_gsd(file, out, overwrite=overwrite, snapshots=snapshots)[0],)
            else:
                written = (ex.export_csv(file, out, overwrite=overwrite)[0],)
    except OutputError as e:
        raise UserError(str(e)) from None
    except guard.Signalled as e:
        # the exporter writes temporary files and removes them on any exception
        click.echo(
            f"fibernet: export interrupted by {_signal_name(e.signum)}; nothing was written",
            err=True,
        )
        sys.exit(128 + e.signum)
    click.echo(f"wrote {', '.join(written)}", err=True)


# --------------------------------------------------------------------------
# fibernet render
# --------------------------------------------------------------------------


@main.command("render", short_help="Draw the fiber network of FILE as in the paper's Fig. 1.")
@click.argument("file", type=click.Path())
@click.option(
    "--snapshot",
    metavar="LABEL|INDEX",
    help="Snapshot to draw: its label (relaxed, d=0.9, final, ...) or its index in the "
    "file (0 the first, -1 the last; default: the last).",
)
@click.option(
    "-o",
    "--output",
    "out",
    type=OutPath(),
    help="Picture file, .png, .pdf or .svg; with --movie also .gif (default: FILE's name "
    "with .png, .gif with --movie, beside FILE; a directory puts that name inside it).",
)
@click.option(
    "--highlight",
    type=int,
    multiple=True,
    metavar="FIBER",
    help="Fiber index to draw bold with its slip-links marked (repeatable; default: the "
    "fiber with the most slip-links).",
)
@click.option(
    "--view",
    type=click.Choice(["x", "y", "z", "3d"]),
    default="y",
    show_default=True,
    help="Look along x, y or z (x and y: the press axis z vertical), or 3d: a perspective view.",
)
@click.option(
    "--color",
    type=click.Choice(["n", "stretch", "fiber"]),
    default="n",
    show_default=True,
    help="Colour the fibers by the strand's fiber fraction n, by its stretch r/(c0 n) - 1, "
    "or one colour per fiber.",
)
@click.option(
    "--movie",
    is_flag=True,
    help="One frame per snapshot: OUT-000.png, OUT-001.png, ... (or .pdf, .svg), or one "
    "GIF where OUT ends in .gif.",
)
@click.option("--overwrite", is_flag=True, help="Replace existing picture files.")
def render_command(file, snapshot, out, highlight, view, color, movie, overwrite):
    """Draw the fiber network of FILE as in the paper's Fig. 1 (bottom panel).

    Every fiber as a thin line, unwrapped (no line jumps across the periodic
    box), over the box outline; the highlighted fibers bold, their slip-links
    marked. The title gives the snapshot, d/d0 and the slip-links of each bold
    fiber. Needs pip install 'fibernet[plot]'. Details: docs/export.md.

    \b
    Examples:
      fibernet render paper.h5 -o net.png
      fibernet render paper.h5 --snapshot relaxed --view 3d --color stretch -o relaxed.png
      fibernet render paper.h5 --highlight 12 --highlight 40 --color fiber -o two.pdf
      fibernet render paper.h5 --movie -o press.gif
    """
    from . import guard
    from .export import default_output
    from .output import OutputError
    from .render import render

    if out is not None and os.path.isdir(out):
        name = default_output(os.path.basename(file), ".gif" if movie else ".png")
        out = os.path.join(out, name)
    try:
        with guard.raise_on_signals():
            pictures = render(
                file,
                out,
                snapshot=snapshot,
                highlight=highlight,
                view=view,
                color=color,
                movie=movie,
                overwrite=overwrite,
            )
    except OutputError as e:
        raise UserError(str(e)) from None
    except guard.Signalled as e:
        # render writes temporary files and removes them on any exception
        click.echo(
            f"fibernet: render interrupted by {_signal_name(e.signum)}; nothing was written",
            err=True,
        )
        sys.exit(128 + e.signum)
    files = list(dict.fromkeys(p.path for p in pictures))
    shown = files[0] if len(files) == 1 else f"{files[0]} ... {files[-1]} ({len(files)} files)"
    click.echo(f"wrote {shown}", err=True)


# the sweep commands live in their own module, which takes the helpers above
from .cli_sweep import sweep  # noqa: E402

main.add_command(sweep)
