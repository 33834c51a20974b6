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

    from .guard import Signalled, answered_signals, signal_name
    from .machine import return_freed_memory

    def stop(signum, frame):
        raise Signalled(signum)

    def default():
        # from here on (the one line, the interpreter's exit handlers) the command is
        # done: a signal then is not to raise into the exit, nor to kill a command
        # that succeeded ("wrote ..." and then -15)
        for s in answered:
            signal.signal(s, signal.SIG_IGN)

    answered = answered_signals()  # not nohup's SIGHUP
    for s in answered:
        signal.signal(s, stop)
    return_freed_memory()
    try:
        main()
    except Signalled as e:
        default()
        with contextlib.suppress(Exception):
            click.echo(f"fibernet: interrupted by {signal_name(e.signum)}", err=True)
        sys.exit(128 + e.signum)
    finally:
        default()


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


# the commands that read results (inspect, plot, export, render) and the sweep
# commands live in their own modules, which take the helpers above and register
# their commands on main when imported (in either order, or before this module)
from . import cli_results, cli_sweep  # noqa: E402, F401
