"""``fibernet sweep``: one run per value of a key, files and a summary in one directory.

The command group and its subcommands (length, rate, speed, param, summarize); the
sweeps themselves are :mod:`fibernet.sweep`'s. Registered on :data:`fibernet.cli.main`
by that module. No physics here.
"""

from __future__ import annotations

import os
import shlex
import sys

import click

from . import cli as _cli  # HARD_STOP is read where a sweep starts: the console script sets it
from .cli import FibernetGroup, OutPath, UserError, _echo_err, _load, _signal_name, set_option
from .errors import one_line


@click.group(short_help="Parameter sweeps: one run per value, then their summary.")
def sweep():
    """Parameter sweeps: one `fibernet run` per value, files and a summary in one directory.

    \b
    Examples:
      fibernet sweep length configs/paper-fig2.toml --values 3,5,10,20 --jobs 4
      fibernet sweep rate configs/paper-fig3.toml --values 1e-3,3e-3,1e-2,3e-2,1e-1
      fibernet sweep speed configs/paper.toml --values 0.032,0.1,0.32,1
      fibernet sweep param model.F_y_slide configs/paper.toml --values 1e-3,1e-2,0.1
      fibernet sweep length base.toml --values 3,5,10,20 --count      # size a SLURM array
      fibernet sweep length base.toml --values 3,5,10,20 --task-id 2  # one point of it
      fibernet sweep summarize paper-fig2-length

    Batch systems and clusters: docs/batch.md.
    """


def _sweep_options(f):
    options = [
        click.argument("base", type=click.Path()),
        click.option(
            "--values",
            required=True,
            metavar="V1,V2,...",
            help="Comma-separated values of the swept key.",
        ),
        click.option(
            "--out",
            "out_dir",
            type=OutPath(),
            help="Sweep directory (default: BASE's name and the sweep kind, e.g. paper-length).",
        ),
        click.option(
            "--replicas",
            type=click.IntRange(min=1),
            default=1,
            show_default=True,
            help="Runs (seeds) per value; the summary gives their mean and spread.",
        ),
        click.option(
            "-j",
            "--jobs",
            type=click.IntRange(min=1),
            default=1,
            show_default=True,
            help="Points run at once (processes, or local Dask workers); each gets "
            "cores/JOBS numba threads.",
        ),
        click.option(
            "--executor",
            type=click.Choice(["serial", "process", "dask"]),
            help="Where points run (default: serial, or process with --jobs > 1, "
            "or dask with --scheduler).",
        ),
        click.option(
            "--scheduler",
            metavar="ADDRESS|local",
            help="Dask scheduler address (tcp://host:8786), or 'local' for a LocalCluster "
            "of JOBS workers. Needs pip install 'fibernet[dask]'.",
        ),
        click.option("--force", is_flag=True, help="Redo every point, finished or not."),
        click.option(
            "--list",
            "list_points",
            is_flag=True,
            help="Print the points (index, value, output file) and exit; with a task id, "
            "that point's line only.",
        ),
        click.option("--count", is_flag=True, help="Print the number of points and exit."),
        click.option(
            "--task-id",
            "task_id",
            envvar="SLURM_ARRAY_TASK_ID",
            metavar="K",
            help="Run only point K (0-based; default: $SLURM_ARRAY_TASK_ID when set; "
            "'all' for every point).",
        ),
        click.option(
            "--summarize", is_flag=True, help="Only build the summary from the finished files."
        ),
        set_option,
        click.option(
            "-q", "--quiet", is_flag=True, help="No progress lines (failures are still shown)."
        ),
        click.option(
            "--progress-every",
            "progress_every",
            type=_cli.Seconds(),
            metavar="S",
            help="Seconds between a running point's progress lines (serial and process "
            "executors; default: each point's output.progress_every).",
        ),
    ]
    for option in reversed(options):
        f = option(f)
    return f


def _report_problems(problems, total, unfinished=0, what="points"):
    """The points left out of a summary; ``unfinished``: runs of a folder without
    sweep.json that were left out before its plan was made (named already)."""
    for p, why in problems:
        click.echo(
            f"fibernet: sweep: point {p.index} ({p.label}) left out of the summary: {why}", err=True
        )
    missing = len(problems) + unfinished
    if missing:
        click.echo(f"fibernet: sweep: summary covers {total - missing} of {total} {what}", err=True)


def _task(task_id, n_points: int, name: str) -> int | None:
    """The point ``task_id`` names, or None for every point; ``name``: where it came
    from (``--task-id`` or ``$SLURM_ARRAY_TASK_ID``), as its messages say."""
    if task_id is None or task_id.strip().lower() in ("", "all"):
        return None
    try:
        task = int(task_id)
    except ValueError:
        raise UserError(f"{name}: expected a point index or 'all', got {task_id!r}") from None
    if not 0 <= task < n_points:
        # an array of 1..N (the usual first guess) misses point 0 and ends past the last
        hint = f"; ids start at 0: #SBATCH --array=0-{n_points - 1}" if task == n_points else ""
        raise UserError(
            f"{name} {task} is out of range: the sweep has {n_points} points "
            f"(0..{n_points - 1}){hint}"
        )
    return task


def _sweep(
    parameter,
    kind,
    base,
    values,
    out_dir,
    replicas,
    jobs,
    executor,
    scheduler,
    force,
    list_points,
    count,
    task_id,
    summarize,
    overrides,
    quiet,
    progress_every=None,
):
    from . import sweep as sw

    try:
        parsed = sw.parse_values(values)
    except sw.SweepError as e:
        raise UserError(str(e)) from None
    cfg = _load(base, overrides, check=False)  # the points are checked, not the base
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
    # a summary covers every point, and --count counts them, in an array job too
    source = click.get_current_context().get_parameter_source("task_id")
    from_env = source is click.core.ParameterSource.ENVIRONMENT
    task_name = "$SLURM_ARRAY_TASK_ID" if from_env else "--task-id"
    task = None if summarize or (count and from_env) else _task(task_id, len(plan), task_name)
    if task is not None and count:
        raise UserError("--count counts every point; it takes no --task-id")
    try:
        # every point, before anything is written (a summary runs nothing); the memory
        # test only where points run here: a task's own, none for --count and --list
        runs = set() if (count or list_points) else None if task is None else {task}
        notes = [] if summarize else sw.check_plan(plan, runs)
    except sw.SweepError as e:
        raise UserError(str(e)) from None
    if count:
        click.echo(len(plan))
        return
    if list_points:  # in an array job: the one line of this task's point
        for p in plan if task is None else [plan[task]]:
            click.echo(f"{p.index}\t{sw.format_value(parameter, p.value)}\t{p.path}")
        return
    if task is not None and (executor == "dask" or scheduler is not None):
        raise UserError(
            f"{task_name} runs point {task} in this process; it takes no --executor dask "
            f"or --scheduler (--task-id all runs every point there)"
        )

    if task is not None and jobs > 1 and not summarize:
        # an array task's one point runs in this process with the threads its config
        # (or the job's cores) gives: --jobs in a shared job script changes nothing
        notes.append(f"--jobs {jobs} is not used: {task_name} runs one point, in this process")
    try:
        executor, scheduler = sw.choose_executor(executor, jobs, scheduler)
    except sw.SweepError as e:
        raise UserError(str(e)) from None

    if summarize and not any(os.path.exists(p.path) for p in plan):
        # nothing to summarize: no folder, sweep.json or empty summary files made for it
        raise UserError(
            f"--summarize: none of the {len(plan)} points has a file in {out_dir} yet; "
            f"run the sweep (or its array tasks) first"
        )
    points = plan if task is None else [plan[task]]
    states = {p.index: sw.point_status(p.config, p.path) for p in points}
    for state, detail in states.values():
        if state == "foreign":  # the user's file at a point's name: --force or not
            raise UserError(f"{detail}; nothing was changed")
    if not force:
        _refuse_other_configs(sw, plan, points, states, out_dir, cfg)
    made = not os.path.lexists(out_dir)
    try:  # files of the user's at the summary's names: before any point runs
        sw.check_summary_names(out_dir, parameter)
    except sw.SweepError as e:
        raise UserError(str(e)) from None
    try:
        os.makedirs(out_dir, exist_ok=True)
        written = os.stat(sw.write_manifest(plan, out_dir, cfg, replicas))
    except OSError as e:
        raise UserError(f"cannot write to {out_dir} ({one_line(e)})") from None
    except sw.SweepError as e:
        raise UserError(str(e)) from None
    echo = None if quiet else _echo_err

    if summarize:
        _write_summary(sw, plan, out_dir, echo)
        return

    if echo:
        echo(sw.start_line(parameter, out_dir, len(plan), task, executor, jobs, scheduler))
        for note in notes:
            echo(f"fibernet: warning: {note}")
    from . import guard
    from .runner import Aborted, Interrupted

    stop = guard.StopFlag()
    try:
        results = guard.supervise(
            lambda: sw.execute(
                points,
                executor="serial" if task is not None else executor,
                jobs=jobs,
                scheduler=scheduler,
                force=force,
                echo=echo,
                total=len(plan),
                command=shlex.join(["fibernet", *FibernetGroup.args]),
                stop=stop,
                progress_every=progress_every,
            ),
            stop,
            echo=_echo_err,
            hard=_cli.HARD_STOP,
            what="the sweep",
            grace=sw.stop_grace("serial" if task is not None else executor),
        )
    except sw.SweepError as e:
        if made:
            _remove_if_unused(out_dir, written)
        raise UserError(str(e)) from None
    except (Interrupted, Aborted) as e:
        click.echo(
            f"fibernet: sweep interrupted by {_signal_name(e.signum)}; finished points are "
            f"kept and the others continue from their checkpoints when the same command "
            f"is run again",
            err=True,
        )
        sys.exit(128 + e.signum)
    failed = [(p, results[p.index]) for p in points if results[p.index]["status"] == "failed"]
    if task is None:
        _write_summary(sw, plan, out_dir, echo, report=not failed)
    if failed:
        for p, res in failed:
            click.echo(
                f"fibernet: sweep: point {p.index} ({p.label}) failed: {res['error']}", err=True
            )
        click.echo(
            f"fibernet: sweep: {len(failed)} of {len(points)} points failed; "
            f"rerun the same command to redo them",
            err=True,
        )
        # 2 where every failure is a problem of the inputs or the files (a point
        # another process is writing, a full disk), 1 where one is a fault
        sys.exit(2 if all(res.get("user") for _, res in failed) else 1)


def _remove_if_unused(out_dir: str, written: os.stat_result) -> None:
    """Remove the folder this sweep made when nothing but the ``sweep.json`` it wrote
    (``written``: its stat, the same file still) is in it: a sweep that could not
    start (an unreachable Dask scheduler) leaves no folder behind for the next
    command to take for a started sweep's; one another sweep wrote there since (each
    write is a new file) stays."""
    from .sweep import MANIFEST

    path = os.path.join(out_dir, MANIFEST)
    try:
        if os.listdir(out_dir) == [MANIFEST] and os.path.samestat(os.stat(path), written):
            os.remove(path)
            os.rmdir(out_dir)
    except OSError:
        pass


def _refuse_other_configs(sw, plan, points, states, out_dir, base):
    """Refuse, before anything is written, a sweep whose folder holds another sweep (of
    another parameter, another base config, or points this plan leaves out: its
    sweep.json), points finished with another config (another base config, ``--set``
    or seed), or files that are not fibernet results at its points' names: the
    folder's sweep.json and summary describe its results, and a new manifest and
    summary would put another plan over them (``points``: those this command runs,
    of ``plan``; ``states``: their :func:`~fibernet.sweep.point_status` by index)."""
    try:
        made = sw.read_manifest(out_dir)
    except sw.SweepError:
        made = None  # no sweep there yet (or a folder of runs made by hand)
    if made is not None and points and made.get("parameter") != points[0].parameter:
        raise UserError(
            f"{out_dir} holds a sweep of {made.get('parameter')} (its {sw.MANIFEST}), "
            f"nothing was changed: a sweep of {points[0].parameter} goes in another folder "
            f"(--out), or --force replaces that sweep"
        )
    if made is not None and plan:
        _refuse_another_plan(sw, plan, out_dir, base)
    clashes = []
    for p in points:
        state, detail = states[p.index]
        if state == "conflict":
            clashes.append((p, detail))
    if clashes:
        p, detail = clashes[0]
        n = len(clashes) - 1
        more = f" (and {n} more point{'s' if n > 1 else ''})" if n else ""
        raise UserError(
            f"{out_dir} holds another sweep's results, nothing was changed: point {p.index} "
            f"({p.label}): {detail}{more}"
        )


def _refuse_another_plan(sw, plan, out_dir, base) -> None:
    """The sweep already in ``out_dir`` (same parameter) must be this plan or a part
    of it, from the same base config: a second sweep of other values replaced its
    sweep.json and summary, and the first one's points dropped out of both."""
    from .config import Config, ConfigError

    try:
        old = sw.plan_from_directory(out_dir)
        old_base = Config.from_toml(sw.read_manifest(out_dir)["base_config_toml"], out_dir)
    except (sw.SweepError, ConfigError, KeyError):
        return  # a damaged manifest: rewritten from this plan
    parameter = plan[0].parameter
    # the swept key, and what it implies (a speed sweep sets compress.mode), are the
    # points' own: a base config that sets them already makes the same points
    implied = {parameter, *sw.IMPLIED.get(parameter, {})}
    diff = [k for k in base.changes(old_base) if k not in implied]
    if diff:
        keys = ", ".join(diff[:3]) + (", ..." if len(diff) > 3 else "")
        raise UserError(
            f"{out_dir} holds a sweep of {parameter} from another base config ({keys} "
            f"{'differs' if len(diff) == 1 else 'differ'}; its {sw.MANIFEST}), nothing was "
            f"changed: choose another --out, or --force replaces that sweep"
        )
    names = {os.path.basename(p.path) for p in plan}
    left = [p for p in old if os.path.basename(p.path) not in names]
    if not left:
        return
    old_replicas = max(p.replica for p in old) + 1
    new_replicas = max(p.replica for p in plan) + 1
    if old_replicas == 1 < new_replicas:
        # one replica's files have no _r0 in their names; replica 0 has their seeds
        first = os.path.basename(left[0].path)
        raise UserError(
            f"{out_dir} holds a sweep of one replica ({first}, ...), nothing was changed: "
            f"its files are replica 0 of this sweep of {new_replicas} (the same seeds) under "
            f"other names; rename each NAME.h5 to NAME_r0.h5 (here "
            f"{first[:-3]}_r0.h5) to add replicas to it, or choose another --out"
        )
    shown = ", ".join(p.label for p in left[:4]) + (", ..." if len(left) > 4 else "")
    values = list(dict.fromkeys([*(p.value for p in old), *(p.value for p in plan)]))
    union = ",".join(sw.format_value(parameter, v) for v in values)
    raise UserError(
        f"{out_dir} holds a sweep whose {sw.MANIFEST} plans points this one leaves out "
        f"({shown}), nothing was changed: one folder holds one plan, so give its values "
        f"and yours (--values {union}, the same --replicas) to add to it, or choose another "
        f"--out; --force replaces that sweep"
    )


def _write_summary(sw, plan, out_dir, echo, report=True, unfinished=None):
    """Summary of the finished points; exit 1 when some are missing (unless already failing).
    ``unfinished``: for a folder of runs without sweep.json, its runs left out before
    its plan was made (None for a sweep)."""
    try:
        paths, problems = sw.summarize(plan, out_dir)
    except OSError as e:
        raise UserError(f"cannot write the summary in {out_dir} ({one_line(e)})") from None
    except sw.SweepError as e:  # a file of the user's at a summary's name
        raise UserError(str(e)) from None
    if echo:
        echo(f"summary: {', '.join(paths)}")
    if report and (problems or unfinished):
        what = "points" if unfinished is None else "runs"
        _report_problems(problems, len(plan) + (unfinished or 0), unfinished or 0, what)
        sys.exit(1)


@sweep.command("length", short_help="Sweep the fiber length network.n_t (the paper's Fig. 2).")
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


@sweep.command("rate", short_help="Sweep the press rate compress.rate (the paper's Fig. 3).")
@_sweep_options
def sweep_rate(**kw):
    """Sweep the press rate compress.rate (the paper's Fig. 3).

    Each value runs as `fibernet run` would with --set compress.rate=VALUE and its
    own seed (derived from BASE's seed), into OUT/rate-VALUE.h5 (e.g. rate-1e-02.h5).
    Finished points are skipped, so rerunning a killed sweep completes it. The
    summary adds power_law.csv, the index m of sigma_c ~ rate^m at each d/d0.

    \b
    Examples:
      fibernet sweep rate configs/paper-fig3.toml --values 1e-3,3e-3,1e-2,3e-2,1e-1
      fibernet sweep rate configs/paper-fig3.toml --values 1e-3,1e-2,1e-1 --list
    """
    _sweep("compress.rate", "rate", **kw)


@sweep.command(
    "speed", short_help="Sweep the closing speed compress.speed of a constant-speed press."
)
@_sweep_options
def sweep_speed(**kw):
    """Sweep the closing speed compress.speed of a constant-speed press.

    Every point sets compress.mode = "speed" (the mold closes as L_z = L_z0 - speed t,
    speed in r0 per time unit), whatever BASE's mode: a base in rate mode is pressed
    at constant speed here, one already in speed mode is fine. Each value runs as
    `fibernet run` would with --set compress.mode=speed --set compress.speed=VALUE
    and its own seed, into OUT/speed-VALUE.h5 (e.g. speed-3.2e-01.h5). The summary
    adds power_law.csv, the index m of sigma_c ~ speed^m at each d/d0 (docs/batch.md).

    \b
    Examples:
      fibernet sweep speed configs/paper.toml --values 0.032,0.1,0.32,1
      fibernet sweep speed configs/paper.toml --values 0.1,0.32,1 --replicas 3 --jobs 4
    """
    _sweep("compress.speed", "speed", **kw)


@sweep.command("param", short_help="Sweep any numeric config KEY, e.g. model.F_y_slide.")
@click.argument("key")
@_sweep_options
def sweep_param(key, **kw):
    """Sweep any numeric config KEY (float or integer), e.g. model.F_y_slide.

    Each value runs as `fibernet run` would with --set KEY=VALUE and its own seed,
    into OUT/NAME-VALUE.h5, NAME being KEY's last part (F_y_slide-0.001.h5). Keys
    that do not change results (numerics.threads, output cadences, [material]) and
    the seed (use --replicas) cannot be swept; param compress.speed is sweep speed.

    \b
    Examples:
      fibernet sweep param model.F_y_slide configs/paper.toml --values 1e-3,1e-2,0.1
      fibernet sweep param network.strand_density base.toml --values 5,10,20 --jobs 3
    """
    from . import sweep as sw

    try:
        sw.sweepable(key)
    except sw.SweepError as e:
        raise UserError(str(e)) from None
    _sweep(key, sw.short_name(key), **kw)


@sweep.command("summarize", short_help="Build DIRECTORY's summary from its finished point files.")
@click.argument("directory", type=click.Path())
@click.option("-q", "--quiet", is_flag=True, help="Do not print the summary's paths.")
def sweep_summarize(directory, quiet):
    """Build DIRECTORY's summary from its finished point files.

    For a sweep run as a job array: run this once all tasks have ended. Exit code 1
    when some points are not finished (they are named; the summary covers the rest).

    A directory without sweep.json (runs made by hand) is summarized from its
    finished fibernet files: the swept key is the one config key in which they
    differ (seeds apart); runs that differ in nothing else are replicas of one
    config; runs that differ in several keys are refused (docs/batch.md).

    \b
    Examples:
      fibernet sweep summarize paper-fig2-length
      fibernet sweep summarize my-runs
    """
    from . import sweep as sw

    echo = None if quiet else _echo_err
    skipped, unfinished = [], None
    try:
        if os.path.isdir(directory) and not os.path.exists(os.path.join(directory, sw.MANIFEST)):
            plan, skipped = sw.plan_from_runs(directory)
            unfinished = sum(is_run for *_, is_run in skipped)
            p0 = plan[0]
            if echo:
                what = (
                    f"differing in {p0.parameter}"
                    if p0.parameter != sw.SEED
                    else "differing only in their seeds (replicas of one config)"
                )
                echo(f"{directory}: no {sw.MANIFEST}; {len(plan)} finished runs {what}")
        else:
            plan = sw.plan_from_directory(directory)
    except sw.SweepError as e:
        raise UserError(str(e)) from None
    for path, why, _ in skipped:
        click.echo(f"fibernet: sweep: {path} left out of the summary: {why}", err=True)
    _write_summary(sw, plan, directory, echo, unfinished=unfinished)


_cli.main.add_command(sweep)  # registered here, so that this module may be imported first
