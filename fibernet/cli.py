"""Command line: parse, load, call, report. No physics here."""
from __future__ import annotations

import os
import shlex
import sys
from importlib import resources

import click

from . import __version__
from .config import ConfigError, load_config


class UserError(click.ClickException):
    """A mistake of the user's: one line on stderr, exit code 2."""
    exit_code = 2

    def show(self, file=None):
        click.echo(f"fibernet: error: {self.message}", err=True)


def _load(config_path, overrides):
    try:
        return load_config(config_path, list(overrides))
    except ConfigError as e:
        raise UserError(str(e)) from None


def default_config_path():
    """The embedded quickstart config shipped inside the package."""
    return str(resources.files("fibernet") / "quickstart.toml")


set_option = click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
                          help="Override one config key (repeatable), e.g. --set compress.rate=0.1")


class FibernetGroup(click.Group):
    """Keeps the arguments as given, so the output file records the real command line."""
    args: list[str] = []

    def main(self, args=None, *a, **kw):
        FibernetGroup.args = list(sys.argv[1:] if args is None else args)
        return super().main(args, *a, **kw)


@click.group(cls=FibernetGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="fibernet")
def main():
    """fibernet: slip-link simulations of long-fiber networks pressed in a mold.

    \b
    Examples:
      fibernet run                          # the embedded quickstart config
      fibernet run configs/paper.toml -o paper.h5
      fibernet validate configs/paper.toml --set compress.rate=1e-3
    """


@main.command()
@click.argument("config", required=False, type=click.Path())
@click.option("-o", "--output", "out", type=click.Path(),
              help="Output HDF5 file (default: CONFIG's name with .h5, in the current directory).")
@set_option
@click.option("--overwrite", is_flag=True, help="Replace an existing output file.")
@click.option("-q", "--quiet", is_flag=True, help="No progress output and no summary.")
def run(config, out, overrides, overwrite, quiet):
    """Build, relax and compress one network; write one HDF5 file.

    Without CONFIG the embedded quickstart config runs (a small box, under a
    minute). Progress goes to stderr: a live bar on a terminal, a log line every
    output.progress_every seconds otherwise.

    \b
    Examples:
      fibernet run configs/quickstart.toml
      fibernet run configs/paper.toml -o paper.h5 --set network.n_t=20
      fibernet run configs/paper.toml --set hold.t=50 --overwrite
    """
    from .build import BuildError
    from .engine import SimulationError
    from .output import OutputError
    from .progress import Reporter
    from .runner import run as run_config

    path = config or default_config_path()
    cfg = _load(path, overrides)
    if out is None:
        out = os.path.splitext(os.path.basename(path))[0] + ".h5"
    if os.path.isdir(out):
        raise UserError(f"output path {out} is a directory; expected a file name such as {out}/run.h5")
    if os.path.exists(out) and not overwrite:
        raise UserError(f"output file {out} exists; use --overwrite to replace it or -o to choose another")
    reporter = Reporter("quiet" if quiet else "auto", every=cfg.output.progress_every)
    try:
        run_config(cfg, out, overwrite=overwrite, reporter=reporter,
                   command=shlex.join(["fibernet", *FibernetGroup.args]))
    except (OutputError, BuildError) as e:
        raise UserError(str(e)) from None
    except SimulationError as e:
        click.echo(f"fibernet: run failed: {e}", err=True)
        sys.exit(1)


@main.command()
@click.argument("config", required=False, type=click.Path())
@set_option
def validate(config, overrides):
    """Check CONFIG and print the fully resolved config (all defaults filled in).

    \b
    Example:
      fibernet validate configs/paper.toml --set model.F_y_slide=1e-3
    """
    cfg = _load(config or default_config_path(), overrides)
    click.echo(cfg.to_toml(), nl=False)


# --------------------------------------------------------------------------
# fibernet sweep
# --------------------------------------------------------------------------


@main.group()
def sweep():
    """Parameter sweeps: one `fibernet run` per value, files and a summary in one directory.

    \b
    Examples:
      fibernet sweep length configs/paper-fig2.toml --values 3,5,10,20 --jobs 4
      fibernet sweep rate configs/paper-fig3.toml --values 1e-3,3e-3,1e-2,3e-2,1e-1
      fibernet sweep length base.toml --values 3,5,10,20 --count      # size a SLURM array
      fibernet sweep length base.toml --values 3,5,10,20 --task-id 2  # one point of it
      fibernet sweep summarize paper-fig2-length

    Batch systems and clusters: docs/batch.md.
    """


def _sweep_options(f):
    options = [
        click.argument("base", type=click.Path()),
        click.option("--values", required=True, metavar="V1,V2,...",
                     help="Comma-separated values of the swept key."),
        click.option("--out", "out_dir", type=click.Path(),
                     help="Sweep directory (default: BASE's name and the sweep kind, e.g. paper-length)."),
        click.option("--replicas", type=click.IntRange(min=1), default=1, show_default=True,
                     help="Runs (seeds) per value; the summary gives their mean and spread."),
        click.option("-j", "--jobs", type=click.IntRange(min=1), default=1, show_default=True,
                     help="Points run at once (processes, or local Dask workers); each gets "
                          "cores/JOBS numba threads."),
        click.option("--executor", type=click.Choice(["serial", "process", "dask"]),
                     help="Where points run (default: serial, or process with --jobs > 1, "
                          "or dask with --scheduler)."),
        click.option("--scheduler", metavar="ADDRESS|local",
                     help="Dask scheduler address (tcp://host:8786), or 'local' for a LocalCluster "
                          "of JOBS workers. Needs pip install 'fibernet[dask]'."),
        click.option("--force", is_flag=True, help="Redo every point, finished or not."),
        click.option("--list", "list_points", is_flag=True,
                     help="Print the points (index, value, output file) and exit."),
        click.option("--count", is_flag=True, help="Print the number of points and exit."),
        click.option("--task-id", "task_id", envvar="SLURM_ARRAY_TASK_ID", metavar="K",
                     help="Run only point K (0-based; default: $SLURM_ARRAY_TASK_ID when set; "
                          "'all' for every point)."),
        click.option("--summarize", is_flag=True,
                     help="Only build the summary from the finished files."),
        set_option,
        click.option("-q", "--quiet", is_flag=True, help="No progress lines (failures are still shown)."),
    ]
    for option in reversed(options):
        f = option(f)
    return f


def _echo_err(text):
    click.echo(text, err=True)


def _report_problems(problems, total):
    for p, why in problems:
        click.echo(f"fibernet: sweep: point {p.index} ({p.label}) left out of the summary: {why}",
                   err=True)
    if problems:
        click.echo(f"fibernet: sweep: summary covers {total - len(problems)} of {total} points",
                   err=True)


def _sweep(parameter, kind, base, values, out_dir, replicas, jobs, executor, scheduler, force,
           list_points, count, task_id, summarize, overrides, quiet):
    from . import sweep as sw

    try:
        parsed = sw.parse_values(values)
    except sw.SweepError as e:
        raise UserError(str(e)) from None
    cfg = _load(base, overrides)
    if out_dir is None:
        out_dir = f"{os.path.splitext(os.path.basename(base))[0]}-{kind}"
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise UserError(f"--out {out_dir} exists and is not a directory")
    try:
        plan = sw.make_plan(cfg, parameter, parsed, out_dir, replicas)
    except sw.SweepError as e:
        raise UserError(str(e)) from None

    if sum(map(bool, (list_points, count, summarize))) > 1:
        raise UserError("--list, --count and --summarize exclude each other")
    if count:
        click.echo(len(plan))
        return
    if list_points:
        for p in plan:
            click.echo(f"{p.index}\t{sw.format_value(parameter, p.value)}\t{p.path}")
        return

    if scheduler is not None and executor is None:
        executor = "dask"
    if executor is None:
        executor = "process" if jobs > 1 else "serial"
    if scheduler is not None and executor != "dask":
        raise UserError("--scheduler needs --executor dask")
    if executor == "dask" and scheduler is None:
        scheduler = "local"

    task = None
    if task_id is not None and task_id.strip().lower() not in ("", "all") and not summarize:
        try:
            task = int(task_id)
        except ValueError:
            raise UserError(f"--task-id: expected a point index, got {task_id!r}") from None
        if not 0 <= task < len(plan):
            raise UserError(f"--task-id {task} is out of range: the sweep has {len(plan)} points "
                            f"(0..{len(plan) - 1})")

    try:
        os.makedirs(out_dir, exist_ok=True)
        sw.write_manifest(plan, out_dir, cfg, replicas)
    except OSError as e:
        raise UserError(f"cannot write to {out_dir} ({' '.join(str(e).split())})") from None
    echo = None if quiet else _echo_err

    if summarize:
        _write_summary(sw, plan, out_dir, echo)
        return

    points = plan if task is None else [plan[task]]
    if echo:
        where = (f"point {task} of {len(plan)}" if task is not None
                 else f"{len(plan)} point{'s' if len(plan) != 1 else ''}, {executor}"
                 + (f", {jobs} jobs" if executor == "process" or scheduler == "local" else "")
                 + (f" on {scheduler}" if executor == "dask" else ""))
        echo(f"sweep {parameter} in {out_dir}: {where}")
    try:
        results = sw.execute(points, executor="serial" if task is not None else executor, jobs=jobs,
                             scheduler=scheduler, force=force, echo=echo, total=len(plan),
                             command=shlex.join(["fibernet", *FibernetGroup.args]))
    except sw.SweepError as e:
        raise UserError(str(e)) from None
    failed = [(p, results[p.index]) for p in points if results[p.index]["status"] == "failed"]
    if task is None:
        _write_summary(sw, plan, out_dir, echo, report=not failed)
    if failed:
        for p, res in failed:
            click.echo(f"fibernet: sweep: point {p.index} ({p.label}) failed: {res['error']}", err=True)
        click.echo(f"fibernet: sweep: {len(failed)} of {len(points)} points failed; "
                   f"rerun the same command to redo them", err=True)
        sys.exit(1)


def _write_summary(sw, plan, out_dir, echo, report=True):
    """Summary of the finished points; exit 1 when some are missing (unless already failing)."""
    try:
        paths, problems = sw.summarize(plan, out_dir)
    except OSError as e:
        raise UserError(f"cannot write the summary in {out_dir} ({' '.join(str(e).split())})") from None
    if echo:
        echo(f"summary: {', '.join(paths)}")
    if report and problems:
        _report_problems(problems, len(plan))
        sys.exit(1)


@sweep.command("length")
@_sweep_options
def sweep_length(**kw):
    """Sweep the fiber length network.n_t (the paper's Fig. 2).

    Each value runs as `fibernet run` would with --set network.n_t=VALUE and its own
    seed (derived from BASE's seed), into OUT/n_t-VALUE.h5. Finished points are
    skipped, so rerunning a killed sweep completes it. The summary (summary.csv,
    summary_stats.csv, summary.h5) is written when all points are done.

    \b
    Examples:
      fibernet sweep length configs/paper-fig2.toml --values 3,5,10,20
      fibernet sweep length configs/paper-fig2.toml --values 3,5,10,20 --jobs 4 --replicas 3
      fibernet sweep length base.toml --values 3,5 --executor dask --scheduler tcp://node1:8786
    """
    _sweep("network.n_t", "length", **kw)


@sweep.command("rate")
@_sweep_options
def sweep_rate(**kw):
    """Sweep the press rate compress.rate (the paper's Fig. 3).

    Each value runs as `fibernet run` would with --set compress.rate=VALUE and its
    own seed (derived from BASE's seed), into OUT/rate-VALUE.h5 (e.g. rate-1e-02.h5).
    Finished points are skipped, so rerunning a killed sweep completes it.

    \b
    Examples:
      fibernet sweep rate configs/paper-fig3.toml --values 1e-3,3e-3,1e-2,3e-2,1e-1
      fibernet sweep rate configs/paper-fig3.toml --values 1e-3,1e-2,1e-1 --list
    """
    _sweep("compress.rate", "rate", **kw)


@sweep.command("summarize")
@click.argument("directory", type=click.Path())
@click.option("-q", "--quiet", is_flag=True, help="Do not print the summary's paths.")
def sweep_summarize(directory, quiet):
    """Build DIRECTORY's summary from its finished point files.

    For a sweep run as a job array: run this once all tasks have ended. Exit code 1
    when some points are not finished (they are named; the summary covers the rest).

    \b
    Example:
      fibernet sweep summarize paper-fig2-length
    """
    from . import sweep as sw

    try:
        plan = sw.plan_from_directory(directory)
    except sw.SweepError as e:
        raise UserError(str(e)) from None
    _write_summary(sw, plan, directory, None if quiet else _echo_err)


# --------------------------------------------------------------------------
# fibernet plot
# --------------------------------------------------------------------------


@main.command("plot")
@click.argument("inputs", nargs=-1, required=True, type=click.Path())
@click.option("-o", "--output", "out", type=click.Path(),
              help="Figure file, .png, .pdf or .svg (default: QUANTITY.png, inside the sweep "
                   "directory when one directory is given).")
@click.option("--quantity", type=click.Choice(["sigma_c", "Z", "nodes"]), default="sigma_c",
              show_default=True, help="Compressive stress, mean slip-links per fiber, or slip-links.")
@click.option("--van-wyk", is_flag=True,
              help="Overlay van Wyk's sigma ~ phi^3 - phi0^3 (phi ~ d0/d), scaled to the first "
                   "curve at d/d0 = 0.9.")
def plot_command(inputs, out, quantity, van_wyk):
    """Plot QUANTITY against d/d0 during compression, one curve per file.

    INPUTS are output files or sweep directories (all points of a directory, in
    sweep order). Curves are labelled with the swept value where the files differ
    in n_t or rate, else with the file name. Needs pip install 'fibernet[plot]'.

    \b
    Examples:
      fibernet plot paper-fig2-length -o fig2.png --van-wyk
      fibernet plot paper-fig3-rate --quantity Z -o fig3-Z.pdf
      fibernet plot a.h5 b.h5 -o ab.svg
    """
    from .output import OutputError
    from .plot import PlotError, plot as make_plot

    if out is None:
        where = inputs[0] if len(inputs) == 1 and os.path.isdir(inputs[0]) else ""
        out = os.path.join(where, f"{quantity}.png")
    try:
        make_plot(list(inputs), out, quantity=quantity, van_wyk=van_wyk)
    except (PlotError, OutputError) as e:
        raise UserError(str(e)) from None
    except OSError as e:
        raise UserError(f"cannot write {out} ({' '.join(str(e).split())})") from None
    click.echo(f"wrote {out}", err=True)
