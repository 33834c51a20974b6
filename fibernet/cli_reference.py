"""The command-line reference (``docs/cli.md``), generated from the click command tree.

Every command reachable from :data:`fibernet.cli.main` (groups and their subcommands,
recursively) gets a section with its usage line, its help text (``\\b`` blocks such as
the examples kept line for line) and a table of its arguments and options, read from
the click objects themselves, so a new command or option shows up without editing
this file.

Regenerate: ``python -m fibernet.cli_reference > docs/cli.md`` (``tests/test_docs.py``
fails when the file is stale). The output does not depend on the terminal: contexts
are made with a fixed width (:data:`WIDTH`) and the text is not wrapped.
"""

from __future__ import annotations

import inspect
import sys
import textwrap
from collections.abc import Iterator
from dataclasses import dataclass

import click

from .cli import main as _main

WIDTH = 80
"""Terminal width of every context made here (``--help`` text, usage lines)."""

PROG = "fibernet"
"""Name of the entry point (``[project.scripts]`` in pyproject.toml)."""

try:  # click >= 8.3 marks "no default given" with a sentinel instead of None
    from click._utils import UNSET as _UNSET
except ImportError:  # pragma: no cover - older click
    _UNSET = None


@dataclass(frozen=True)
class Entry:
    """One command of the tree, with the context it would run in."""

    path: str  # "fibernet sweep length"
    command: click.Command
    ctx: click.Context


def walk(root: click.Command = _main, prog: str = PROG) -> Iterator[Entry]:
    """Every visible command under ``root``, depth first, subcommands in click's order."""
    ctx = click.Context(
        root, info_name=prog, terminal_width=WIDTH, max_content_width=WIDTH, **root.context_settings
    )
    yield from _walk(root, ctx)


def _walk(command: click.Command, ctx: click.Context) -> Iterator[Entry]:
    yield Entry(ctx.command_path, command, ctx)
    if isinstance(command, click.Group):
        for name in command.list_commands(ctx):
            sub = command.get_command(ctx, name)
            if sub is None or sub.hidden:
                continue
            yield from _walk(
                sub, click.Context(sub, info_name=name, parent=ctx, **sub.context_settings)
            )


def leaves(root: click.Command = _main, prog: str = PROG) -> list[Entry]:
    """The commands that do something (not groups)."""
    return [e for e in walk(root, prog) if not isinstance(e.command, click.Group)]


def help_page(entry: Entry) -> str:
    """What ``COMMAND --help`` prints, at the fixed width."""
    return entry.command.get_help(entry.ctx)


def usage(entry: Entry) -> str:
    return " ".join([entry.path, *entry.command.collect_usage_pieces(entry.ctx)])


def anchor(path: str) -> str:
    """GitHub's anchor for a heading ``## PATH`` (command paths are words and spaces)."""
    return path.lower().replace(" ", "-")


# --------------------------------------------------------------------------
# help text -> markdown
# --------------------------------------------------------------------------


def _help_source(command: click.Command) -> str:
    """The help text as click uses it: the docstring cleaned, cut at ``\\f``."""
    text = command.help or ""
    return inspect.cleandoc(text).partition("\f")[0]


def _paragraphs(text: str) -> list[tuple[bool, list[str]]]:
    """(kept, lines) per paragraph, as click.formatting.wrap_text splits them: blank
    lines separate; a paragraph whose first line is ``\\b`` is kept line for line."""
    out: list[tuple[bool, list[str]]] = []
    buf: list[str] = []

    def flush():
        if buf:
            if buf[0].strip() == "\b":
                out.append((True, buf[1:]))
            else:
                out.append((False, list(buf)))
            buf.clear()

    for line in text.expandtabs().splitlines():
        if not line.strip():
            flush()
        else:
            buf.append(line.rstrip())
    flush()
    return out


def _md_text(text: str) -> str:
    """Running text: keep backticks (markdown already), stop '<' from opening HTML."""
    return text.replace("<", "&lt;")


def _fence(lines: list[str], lang: str) -> list[str]:
    return [f"```{lang}", *lines, "```"]


def help_markdown(command: click.Command, prog: str = PROG) -> list[str]:
    """The help text as markdown lines: ordinary paragraphs joined into one line each;
    a ``\\b`` block shown as it is: its heading line ("Examples:") as a paragraph and
    its indented body as a code block (``bash`` when every line is a command)."""
    out: list[str] = []
    for kept, lines in _paragraphs(_help_source(command)):
        if out:
            out.append("")
        if not kept:
            out.append(_md_text(" ".join(line.strip() for line in lines)))
            continue
        body = lines
        first = lines[0]
        indent = len(first) - len(first.lstrip())
        rest = lines[1:]
        if (
            first.rstrip().endswith(":")
            and rest
            and all(len(x) - len(x.lstrip()) > indent for x in rest)
        ):
            out.append(_md_text(first.strip()))
            out.append("")
            body = rest
        body = textwrap.dedent("\n".join(body)).splitlines()
        commands = all(x.startswith(prog + " ") or x.startswith("#") for x in body)
        out.extend(_fence(body, "bash" if commands else "text"))
    return out


# --------------------------------------------------------------------------
# parameters -> tables
# --------------------------------------------------------------------------


def _cell(text: str) -> str:
    return _md_text(text).replace("|", "\\|").replace("\n", " ")


def _code(text: str) -> str:
    return f"`{text}`"


def _metavar(param: click.Parameter, ctx: click.Context) -> str:
    try:
        return param.make_metavar(ctx)
    except TypeError:  # pragma: no cover - click < 8.2
        return param.make_metavar()


def _bound(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def type_text(param: click.Parameter) -> str:
    """What kind of value a parameter takes, in words."""
    t = param.type
    if isinstance(param, click.Option) and param.count:
        text = "count (repeatable flag)"
    elif isinstance(param, click.Option) and param.is_flag:
        text = "flag"
    elif isinstance(t, click.Choice):
        text = "one of " + ", ".join(_code(str(c)) for c in t.choices)
    elif isinstance(t, (click.IntRange, click.FloatRange)):
        text = "integer" if isinstance(t, click.IntRange) else "float"
        bounds = []
        if t.min is not None:
            bounds.append(f"{'>' if t.min_open else '≥'} {_bound(t.min)}")
        if t.max is not None:
            bounds.append(f"{'<' if t.max_open else '≤'} {_bound(t.max)}")
        if bounds:
            text += " " + ", ".join(bounds)
    elif isinstance(t, click.Path):
        text = "directory" if not t.file_okay else "file" if not t.dir_okay else "path"
        if t.exists:
            text += " (must exist)"
    elif isinstance(t, click.File):
        text = "file"
    elif isinstance(t, click.Tuple):
        text = "tuple of " + ", ".join(x.name for x in t.types)
    else:
        text = {"text": "text", "integer": "integer", "float": "float", "boolean": "boolean"}.get(
            t.name, t.name
        )
    if param.nargs == -1:
        text += ", one or more" if param.required else ", any number"
    elif param.nargs > 1 and not isinstance(t, click.Tuple):
        text += f", {param.nargs} values"
    if getattr(param, "multiple", False):
        text += ", repeatable"
    return text


def default_text(param: click.Parameter, ctx: click.Context) -> str:
    """The default as the reader needs it: a value, "required", an environment variable
    that supplies it, or "-"."""
    if param.required:
        return "required"
    if isinstance(param, click.Option) and isinstance(param.show_default, str):
        return param.show_default
    value = param.get_default(ctx, call=False)
    if callable(value):
        text = "computed"
    elif value is None or value is _UNSET or value in ((), []):
        text = ""
    elif isinstance(param, click.Option) and param.is_flag and not param.count:
        text = "" if value is False or value == 0 else "on"
    elif isinstance(value, (list, tuple)):
        text = _code(" ".join(str(v) for v in value))
    else:
        text = _code(str(value))
    env = param.envvar
    if env:
        names = [env] if isinstance(env, str) else list(env)
        given = " or ".join(_code("$" + e) for e in names)
        text = f"{text}; {given} if set" if text else f"{given} if set"
    return text or "-"


def _visible_params(entry: Entry) -> list[click.Parameter]:
    help_option = entry.command.get_help_option(entry.ctx)
    return [
        p
        for p in entry.command.get_params(entry.ctx)
        if p is not help_option and not getattr(p, "hidden", False)
    ]


def params_markdown(entry: Entry) -> list[str]:
    params = _visible_params(entry)
    arguments = [p for p in params if isinstance(p, click.Argument)]
    options = [p for p in params if isinstance(p, click.Option)]
    out: list[str] = []
    if arguments:
        out += ["", "| argument | type | default |", "|---|---|---|"]
        for p in arguments:
            out.append(
                "| "
                + " | ".join(
                    [
                        _cell(_code(_metavar(p, entry.ctx))),
                        _cell(type_text(p)),
                        _cell(default_text(p, entry.ctx)),
                    ]
                )
                + " |"
            )
    if options:
        out += ["", "| option | type | default | description |", "|---|---|---|---|"]
        for p in options:
            record = p.get_help_record(entry.ctx)
            names = record[0] if record else ", ".join(p.opts)
            out.append(
                "| "
                + " | ".join(
                    [
                        _cell(_code(names)),
                        _cell(type_text(p)),
                        _cell(default_text(p, entry.ctx)),
                        _cell(" ".join((p.help or "").split())),
                    ]
                )
                + " |"
            )
    return out


def _short_help(command: click.Command) -> str:
    """The command's ``short_help``, else the first paragraph of its help (click's own
    short help stops at the first ". ", which cuts "Fig. 2" in two)."""
    if command.short_help:
        return " ".join(command.short_help.split())
    for kept, lines in _paragraphs(_help_source(command)):
        if not kept:
            return " ".join(line.strip() for line in lines)
    return ""


# --------------------------------------------------------------------------
# the page
# --------------------------------------------------------------------------

_HEADER = """\
# Command-line reference

<!-- Generated by fibernet.cli_reference.reference_markdown(); do not edit by hand. -->
<!-- Regenerate: python -m fibernet.cli_reference > docs/cli.md -->

Every command of `fibernet`, generated from the command line's own definitions:
what `fibernet COMMAND --help` says, with each argument and option, its type and
its default. Every command also takes `-h` / `--help`. A walk from installing to
the paper's figures: [tutorial.md](tutorial.md); config keys for `--set`:
[config.md](config.md).

Exit codes (all commands): 0 done (also "already complete, nothing to do"); 1 a
run failed, or a sweep has failed or missing points; 2 a mistake in the inputs or
a file problem (one line `fibernet: error: ...` on stderr); 130 / 143 stopped by
SIGINT / SIGTERM with a checkpoint to resume from (129 / 138: SIGHUP / SIGUSR1, handled as
SIGTERM; [reliability.md](reliability.md)).

## Shell completion

`fibernet` completes its commands, options, choices (`--executor`, `--quantity`)
and file names in bash (4.4 or later), zsh and fish, through click's completion
variable `_FIBERNET_COMPLETE`. Add one line to your shell's startup file:

| shell | startup file | line |
|---|---|---|
| bash | `~/.bashrc` | `eval "$(_FIBERNET_COMPLETE=bash_source fibernet)"` |
| zsh | `~/.zshrc` | `eval "$(_FIBERNET_COMPLETE=zsh_source fibernet)"` |
| fish | `~/.config/fish/completions/fibernet.fish` | `_FIBERNET_COMPLETE=fish_source fibernet \\| source` |

The `eval` line runs `fibernet` (a Python start) each time a shell opens; to avoid
that, write the script once and source the file instead:

```bash
_FIBERNET_COMPLETE=bash_source fibernet > ~/.fibernet-complete.bash
echo '. ~/.fibernet-complete.bash' >> ~/.bashrc
# zsh: _FIBERNET_COMPLETE=zsh_source fibernet > ~/.fibernet-complete.zsh, source it from ~/.zshrc
```

`fibernet` must be the installed entry point (on `PATH`, e.g. inside the activated
virtual environment); `python -m fibernet` does not answer the variable. Regenerate
the script after upgrading fibernet. Check what it offers:

```console
$ COMP_WORDS="fibernet sw" COMP_CWORD=1 _FIBERNET_COMPLETE=bash_complete fibernet
plain,sweep
```
"""


def reference_markdown(root: click.Command = _main, prog: str = PROG) -> str:
    """The command-line reference (``docs/cli.md``), generated from the click tree."""
    entries = list(walk(root, prog))
    out = [_HEADER.rstrip("\n"), "", "## Commands", "", "| command | what it does |", "|---|---|"]
    for e in entries:
        out.append(f"| [`{e.path}`](#{anchor(e.path)}) | {_cell(_short_help(e.command))} |")
    for e in entries:
        out += ["", f"## {e.path}", ""]
        out += _fence([usage(e)], "text")
        help_lines = help_markdown(e.command, prog)
        if help_lines:
            out += ["", *help_lines]
        if e.command.deprecated:
            out += ["", "**Deprecated.**"]
        if isinstance(e.command, click.Group):
            subs = [
                (name, e.command.get_command(e.ctx, name))
                for name in e.command.list_commands(e.ctx)
            ]
            subs = [(n, c) for n, c in subs if c is not None and not c.hidden]
            if subs:
                out += ["", "| subcommand | what it does |", "|---|---|"]
                for name, c in subs:
                    path = f"{e.path} {name}"
                    out.append(f"| [`{name}`](#{anchor(path)}) | {_cell(_short_help(c))} |")
        out += params_markdown(e)
    out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    sys.stdout.write(reference_markdown())
