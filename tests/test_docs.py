"""Tests of the documentation: docs/cli.md is generated from the command tree and
current, every command's --help has an example, shell completion works with the
installed entry point, and the README links every page under docs/.

(`fibernet --version` is tested in tests/test_cli.py.)
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import click
import pytest

from fibernet import cli
from fibernet import cli_reference as R
from helpers import REPO

DOCS = REPO / "docs"
REGENERATE = "python -m fibernet.cli_reference > docs/cli.md"


# --------------------------------------------------------------------------
# docs/cli.md
# --------------------------------------------------------------------------


def test_docs_cli_md_is_generated():
    assert (DOCS / "cli.md").read_text(encoding="utf-8") == R.reference_markdown(), (
        f"docs/cli.md is stale (the command line changed); regenerate with: {REGENERATE}"
    )


def test_reference_covers_every_command_and_option():
    md = R.reference_markdown()
    entries = list(R.walk())
    paths = [e.path for e in entries]
    assert "fibernet" in paths and "fibernet run" in paths and "fibernet sweep length" in paths
    for e in entries:
        assert f"\n## {e.path}\n" in md, e.path
        assert f"```text\n{R.usage(e)}\n```" in md, e.path
        for p in e.command.get_params(e.ctx):
            if p is e.command.get_help_option(e.ctx) or getattr(p, "hidden", False):
                continue
            names = p.opts if isinstance(p, click.Option) else [p.human_readable_name]
            section = md.split(f"\n## {e.path}\n", 1)[1].split("\n## ", 1)[0]
            for name in names:
                assert name in section, f"{e.path}: {name} missing from its section"


def test_reference_keeps_examples_line_for_line():
    md = R.reference_markdown()
    for e in R.walk():
        for line in R._help_source(e.command).splitlines():
            if line.strip().startswith("fibernet "):
                assert f"\n{line.strip()}\n" in md, f"{e.path}: example {line.strip()!r} lost"


def test_reference_does_not_depend_on_the_terminal(monkeypatch):
    expected = R.reference_markdown()
    pages = [R.help_page(e) for e in R.walk()]
    for columns in (40, 250):
        monkeypatch.setenv("COLUMNS", str(columns))
        monkeypatch.setattr(
            shutil,
            "get_terminal_size",
            lambda fallback=(80, 24), c=columns: os.terminal_size((c, 24)),
        )
        assert R.reference_markdown() == expected
        assert [R.help_page(e) for e in R.walk()] == pages


def test_reference_sees_a_new_command():
    @click.group()
    def root():
        """Root."""

    @root.group()
    def tools():
        """Tools."""

    @tools.command("frob")
    @click.argument("things", nargs=-1, required=True)
    @click.option(
        "--level",
        type=click.IntRange(0, 3),
        default=2,
        show_default=True,
        help="How much | how hard.",
    )
    @click.option("--mode", type=click.Choice(["a", "b"]), envvar="FROB_MODE", help="Mode.")
    def frob(things, level, mode):
        """Frobnicate THINGS.

        \b
        Example:
          prog tools frob x y --level 3
        """

    md = R.reference_markdown(root, prog="prog")
    assert "\n## prog tools frob\n" in md
    assert "```text\nprog tools frob [OPTIONS] THINGS...\n```" in md
    assert "```bash\nprog tools frob x y --level 3\n```" in md
    assert "| `--level INTEGER RANGE` | integer ≥ 0, ≤ 3 | `2` | How much \\| how hard. |" in md
    assert "one of `a`, `b` | `$FROB_MODE` if set | Mode. |" in md


# --------------------------------------------------------------------------
# every command's --help
# --------------------------------------------------------------------------


@pytest.mark.parametrize("entry", R.leaves(), ids=lambda e: e.path)
def test_every_command_help_has_an_example(entry):
    text = R.help_page(entry)
    assert "Example" in text or any(
        line.strip().startswith("fibernet ") for line in text.splitlines()
    ), f"`{entry.path} --help` shows no example; add an 'Example:' block to its docstring"


def test_help_pages_match_the_cli():
    """help_page() is what `--help` prints (at the fixed width)."""
    from click.testing import CliRunner

    for e in R.leaves():
        args = e.path.split()[1:] + ["--help"]
        result = CliRunner().invoke(cli.main, args, prog_name="fibernet", terminal_width=R.WIDTH)
        assert result.exit_code == 0, (e.path, result.output)
        assert result.output.rstrip("\n") == R.help_page(e).rstrip("\n"), e.path


# --------------------------------------------------------------------------
# shell completion
# --------------------------------------------------------------------------


def _entry_point() -> list[str]:
    """The installed `fibernet` script next to this interpreter, else the same entry
    point called under its own name (what `_FIBERNET_COMPLETE` is derived from)."""
    script = Path(sys.executable).with_name("fibernet")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [
        sys.executable,
        "-c",
        "import sys; from fibernet.cli import main; sys.exit(main(prog_name='fibernet'))",
    ]


def _completion(env_extra: dict[str, str]) -> subprocess.CompletedProcess:
    env = {**os.environ, **env_extra}
    return subprocess.run(
        _entry_point(), env=env, capture_output=True, text=True, timeout=60, cwd=REPO
    )


@pytest.mark.parametrize("shell", ["bash", "zsh", "fish"])
def test_completion_script_is_produced(shell):
    proc = _completion({"_FIBERNET_COMPLETE": f"{shell}_source"})
    assert proc.returncode == 0, proc.stderr
    assert "_fibernet_completion" in proc.stdout
    assert "_FIBERNET_COMPLETE" in proc.stdout
    if shell == "bash":
        assert "complete -o nosort -F _fibernet_completion fibernet" in proc.stdout


def test_completion_completes_commands_and_choices():
    proc = _completion(
        {"_FIBERNET_COMPLETE": "bash_complete", "COMP_WORDS": "fibernet sw", "COMP_CWORD": "1"}
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["plain,sweep"]
    proc = _completion(
        {
            "_FIBERNET_COMPLETE": "bash_complete",
            "COMP_WORDS": "fibernet sweep length base.toml --executor ",
            "COMP_CWORD": "5",
        }
    )
    assert proc.stdout.split() == ["plain,serial", "plain,process", "plain,dask"]


def test_cli_md_documents_completion_for_each_shell():
    md = R.reference_markdown()
    for shell in ("bash", "zsh", "fish"):
        assert f"_FIBERNET_COMPLETE={shell}_source fibernet" in md


# --------------------------------------------------------------------------
# README and the pages under docs/
# --------------------------------------------------------------------------


def test_readme_links_every_doc_page():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    linked = set(re.findall(r"\]\((docs/[^)#\s]+\.md)", readme))
    pages = {f"docs/{p.name}" for p in DOCS.glob("*.md")}
    assert not pages - linked, f"README.md does not link {sorted(pages - linked)}"


def test_readme_starts_with_the_two_commands():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    first = text.split("```bash\n", 1)[1].split("```", 1)[0]
    assert (
        "pip install . && fibernet run" in first
        and "pip install '.[test]' && python -m pytest -q -n auto" in first
    )


def _tutorial_commands() -> list[list[str]]:
    import shlex

    text = (DOCS / "tutorial.md").read_text(encoding="utf-8")
    out = []
    for lang, block in re.findall(r"```(bash|console)\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            if lang == "console":  # commands after "$ ", the rest is their output
                if not line.startswith("$ "):
                    continue
                line = line[2:]
            line = line.split(" #", 1)[0].strip()
            if not line.startswith("fibernet "):
                continue
            lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
            lexer.whitespace_split = True
            words = []
            for token in lexer:  # stop at the first shell operator (&, ;, |, >)
                if set(token) <= set("();<>|&"):
                    break
                words.append(token)
            out.append(words[1:])
    return out


def test_tutorial_commands_exist():
    """Every `fibernet ...` line of the tutorial names a real command and real options."""
    commands = _tutorial_commands()
    assert len(commands) > 10
    for args in commands:
        command, ctx = (
            cli.main,
            click.Context(cli.main, info_name="fibernet", **cli.main.context_settings),
        )
        rest = list(args)
        while isinstance(command, click.Group) and rest and not rest[0].startswith("-"):
            sub = command.get_command(ctx, rest[0])
            assert sub is not None, f"tutorial: fibernet {' '.join(args)}: no command {rest[0]!r}"
            command, ctx = sub, click.Context(sub, info_name=rest.pop(0), parent=ctx)
        known = {
            o
            for p in command.get_params(ctx)
            if isinstance(p, click.Option)
            for o in (*p.opts, *p.secondary_opts)
        }
        for token in rest:
            if token.startswith("-") and token != "-":
                assert token.split("=", 1)[0] in known, (
                    f"tutorial: fibernet {' '.join(args)}: {token} is not an option of "
                    f"{ctx.command_path}"
                )


def test_doc_links_resolve():
    """Relative links of the README, the tutorial and the CLI reference point at files."""
    broken = []
    for page in (REPO / "README.md", DOCS / "tutorial.md", DOCS / "cli.md"):
        text = page.read_text(encoding="utf-8")
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
            if "://" in target or (page.parent / target).exists():
                continue
            broken.append(f"{page.name}: broken link {target}")
    assert not broken, broken


# --------------------------------------------------------------------------
# docs/architecture.md
# --------------------------------------------------------------------------


def test_architecture_table_names_every_module_and_no_other():
    """A module added, moved or removed without its row in docs/architecture.md fails here."""
    pkg = REPO / "fibernet"
    modules = {
        p.relative_to(pkg).as_posix()
        for p in pkg.rglob("*.py")
        if p.name not in ("__init__.py", "__main__.py")
    }
    page = (DOCS / "architecture.md").read_text(encoding="utf-8")
    rows = set(re.findall(r"^\| `([\w/]+\.py)` \|", page, re.M))
    assert modules - rows == set(), (
        f"modules without a row in docs/architecture.md: {sorted(modules - rows)}"
    )
    assert rows - modules == set(), f"rows for modules that do not exist: {sorted(rows - modules)}"
