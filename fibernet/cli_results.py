"""The ``fibernet`` commands that read results: ``inspect``, ``plot``, ``export``,
``render``. Registered on :data:`fibernet.cli.main` when that module is imported; what
they do is :mod:`fibernet.api`'s, :mod:`fibernet.plot`'s, :mod:`fibernet.export`'s and
:mod:`fibernet.render`'s. No physics here.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import sys

import click

from .cli import OutPath, UserError, _signal_name, main
from .errors import one_line


@contextlib.contextmanager
def _all_or_nothing(what: str):
    """The block of a command that writes its files under temporary names and removes
    them on any exception (:func:`fibernet.export._published`): a stop signal raises
    there, and ends the command with one line and 128 + signal; a file problem is a
    one-line error."""
    from . import guard
    from .output import OutputError

    try:
        with guard.raise_on_signals():
            yield
    except OutputError as e:
        raise UserError(str(e)) from None
    except guard.Signalled as e:
        click.echo(
            f"fibernet: {what} interrupted by {_signal_name(e.signum)}; nothing was written",
            err=True,
        )
        sys.exit(128 + e.signum)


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

        if not os.path.lexists(os.path.join(file, MANIFEST)):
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

    if snapshots and fmt == "csv":
        raise UserError("--snapshot: the csv export is of the samples, not the snapshots")
    if out is not None and os.path.isdir(out):
        out = os.path.join(out, os.path.basename(ex.default_output(file, fmt)))
    with _all_or_nothing("export"):
        if fmt == "xdmf":
            written = ex.export_xdmf(file, out, overwrite=overwrite, snapshots=snapshots)
        elif fmt == "gsd":
            written = (ex.export_gsd(file, out, overwrite=overwrite, snapshots=snapshots)[0],)
        else:
            written = (ex.export_csv(file, out, overwrite=overwrite)[0],)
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
    from .export import default_output
    from .render import render

    if out is not None and os.path.isdir(out):
        name = default_output(os.path.basename(file), ".gif" if movie else ".png")
        out = os.path.join(out, name)
    with _all_or_nothing("render"):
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
    files = list(dict.fromkeys(p.path for p in pictures))
    shown = files[0] if len(files) == 1 else f"{files[0]} ... {files[-1]} ({len(files)} files)"
    click.echo(f"wrote {shown}", err=True)
