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
