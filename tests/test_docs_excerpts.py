"""The outputs and run-dependent numbers of README.md and docs/tutorial.md are what the
current code prints: ``docs/make_excerpts.py`` makes every block between
``<!-- excerpt: NAME -->`` and ``<!-- end excerpt -->``, and these tests make them
again and compare.

The cheap excerpts (the quickstart and smaller: one quickstart run, shared by the
module, and a few commands on its file) are compared on every run of the tests; the
ones that need the paper's system (the tutorial's section 6) by the slow test. The
Fig. 2 table is checked against ``docs/figures/fig2-summary.csv`` itself, without
rerunning the sweep. Besides: the README's config example is a valid config, its
commands exist, its Python snippet runs, and no output file name of the two pages is
used by two different runs.
"""

from __future__ import annotations

import importlib.util
import re
import shlex
import shutil
import sys
from pathlib import Path

import pytest

from helpers import REPO

_spec = importlib.util.spec_from_file_location("make_excerpts", REPO / "docs" / "make_excerpts.py")
X = importlib.util.module_from_spec(_spec)
sys.modules["make_excerpts"] = X
_spec.loader.exec_module(X)

REGENERATE = X.REGENERATE


def _stale(name: str) -> str:
    return (
        f"the excerpt {name!r} of README.md / docs/tutorial.md is stale (the code prints "
        f"something else now); regenerate with: {REGENERATE} {name}  (or {REGENERATE} for all)"
    )


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """One scratch directory for the module: the quickstart runs once in it."""
    return X.Session(tmp_path_factory.mktemp("excerpts"))


@pytest.fixture(scope="module")
def cheap(session):
    names = [n for n in X.CHEAP if n != "plot" or _has_matplotlib()]
    return X.generate(names, session)


def _has_matplotlib() -> bool:
    return importlib.util.find_spec("matplotlib") is not None


# --------------------------------------------------------------------------
# the markers
# --------------------------------------------------------------------------


def test_every_excerpt_is_marked_once_and_every_marker_is_known():
    have = X.current()  # raises on a name marked twice
    assert set(have) == set(X.BY_NAME), (
        f"marked but unknown to docs/make_excerpts.py: {sorted(set(have) - set(X.BY_NAME))}; "
        f"known but not marked: {sorted(set(X.BY_NAME) - set(have))}"
    )
    for page, text in X.read_pages().items():
        opens = len(re.findall(r"<!-- excerpt: ", text))
        closes = text.count("<!-- end excerpt -->")
        assert opens == closes == len(X.MARKER.findall(text)), f"{page}: unbalanced markers"


def test_block_and_inline_markers_are_where_their_kind_says():
    for name, text in X.current().items():
        inline = X.BY_NAME[name].inline
        assert ("\n" not in text) == inline, (
            f"{name}: an {'inline' if inline else 'block'} excerpt marked as the other kind"
        )
    for page, text in X.read_pages().items():
        for line in text.splitlines():
            # a line that starts with "<!--" starts an HTML block (CommonMark), which
            # would take the rest of the sentence out of its paragraph
            m = re.match(r"<!-- excerpt: ([\w.-]+) -->", line)
            if m and X.BY_NAME.get(m.group(1)) and X.BY_NAME[m.group(1)].inline:
                pytest.fail(f"{page}: inline excerpt {m.group(1)} starts a line: {line[:60]}")


def test_mask_hides_the_clock_and_the_machine(tmp_path):
    text = "\n".join(
        [
            "[00:26] relax   5.0% d/d0=1.0000 sigma_c=0.0027 nodes=4972 t=2 ETA --:--",
            "[00:31] relax  55.0% d/d0=1.0000 sigma_c=0.0021 nodes=4975 t=22 ETA 00:04",
            "  run       : 2204 steps, 67 samples, 5 snapshots, wall time 29.8 s",
            "checkpoint : last (end of compress, written 2026-12-16T19:05:05+00:00)",
            "# estimate: ~253 MiB peak memory of 23.1 GiB available",
            f"  output    : {tmp_path}/quickstart.h5   ",
        ]
    )
    assert X.mask(text, tmp_path).splitlines() == [
        "[…] relax   5.0% d/d0=1.0000 sigma_c=0.0027 nodes=4972 t=2 ETA --:--",
        "  run       : 2204 steps, 67 samples, 5 snapshots, wall time … s",
        "checkpoint : last (end of compress, written …)",
        "# estimate: ~253 MiB peak memory of … GiB available",
        "  output    : quickstart.h5",
    ]


# --------------------------------------------------------------------------
# the cheap excerpts, made again
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", X.CHEAP)
def test_cheap_excerpt_is_current(cheap, name):
    if name not in cheap:
        pytest.skip("needs matplotlib (pip install '.[plot]')")
    assert X.current()[name] == cheap[name], _stale(name)


def test_nothing_cheap_takes_the_paper_system():
    """The fast lane stays fast: a cheap excerpt never runs configs/paper*.toml."""
    for name in X.CHEAP:
        text = X.current()[name]
        assert not re.search(r"^\$ fibernet (run|resume) .*paper", text, re.M), name


# --------------------------------------------------------------------------
# the slow ones: the paper's system, stopped and resumed
# --------------------------------------------------------------------------


@pytest.mark.slow
def test_slow_excerpts_are_current(tmp_path):
    new = X.generate(X.SLOW, X.Session(tmp_path))
    have = X.current()
    stale = [n for n in X.SLOW if have[n] != new[n]]
    assert not stale, _stale(", ".join(stale))


# --------------------------------------------------------------------------
# the Fig. 2 table against the shipped summary, read directly
# --------------------------------------------------------------------------


def test_fig2_table_matches_the_shipped_summary():
    import csv

    text = X.current()["python-fig2"]
    table = text.split("```text\n", 1)[1].split("```", 1)[0].splitlines()
    values = [float(v) for v in table[0].split()[1:]]
    shown = {}
    for row in table[2:]:
        d, *cells = row.split()
        for v, c in zip(values, cells, strict=True):
            shown[(v, float(d))] = float(c)
    assert len(shown) == 16

    with open(REPO / "docs" / "figures" / "fig2-summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    grid = {}
    for r in rows:  # the first row of each (value, d/d0): the grid, not the end row
        grid.setdefault((float(r["value"]), round(float(r["d_over_d0"]), 2)), float(r["sigma_c"]))
    for key, value in shown.items():
        assert value == pytest.approx(grid[key], abs=5e-5), (
            f"tutorial's Fig. 2 table at n_t = {key[0]:g}, d/d0 = {key[1]}: {value}, "
            f"docs/figures/fig2-summary.csv: {grid[key]:.4f}; regenerate with: {REGENERATE}"
        )
    # and the ratio quoted in the prose is that of the same file
    ratio = grid[(20.0, 0.3)] / grid[(3.0, 0.3)]
    assert X.current()["fig2-ratio-0.3"] == f"{ratio:.0f}"


# --------------------------------------------------------------------------
# the README
# --------------------------------------------------------------------------


def _readme() -> str:
    return (REPO / "README.md").read_text(encoding="utf-8")


def test_readme_config_example_is_a_valid_config(tmp_path):
    from fibernet.config import load_config

    block = _readme().split("```toml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "example.toml"
    path.write_text(block)
    cfg = load_config(path)
    assert cfg.network.n_t == 10.0 and cfg.compress.d_final == 0.3 and cfg.hold.t == 50.0


def _commands(text: str) -> list[list[str]]:
    """The ``fibernet ...`` command lines of ```bash and ```console blocks."""
    out = []
    for lang, block in re.findall(r"```(bash|console)\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            if lang == "console":
                if not line.startswith("$ "):
                    continue
                line = line[2:]
            for part in re.split(r"&&|;|&", line.split(" #", 1)[0]):
                words = shlex.split(part.strip()) if part.strip() else []
                if words[:1] == ["fibernet"]:
                    out.append(words)
    return out


def test_readme_commands_exist():
    import click
    from click.testing import CliRunner

    from fibernet import cli

    commands = _commands(_readme())
    assert len(commands) >= 6
    for words in commands:
        # the subcommands named, as deep as they go; their --help lists the options
        command, path = cli.main, []
        for w in words[1:]:
            if not isinstance(command, click.Group) or w.startswith("-"):
                break
            sub = command.get_command(click.Context(command), w)
            assert sub is not None, f"README: {' '.join(words)}: no command {w!r}"
            command, path = sub, [*path, w]
        res = CliRunner().invoke(cli.main, [*path, "--help"], prog_name="fibernet")
        assert res.exit_code == 0, f"README: {' '.join(words)}: {res.output}"
        for w in words[1:]:
            if w.startswith("--"):
                assert w.split("=", 1)[0] in res.output, f"README: {' '.join(words)}: no {w}"


def test_readme_python_snippet_runs(session, cheap, tmp_path, monkeypatch):
    """The README's example, run on the quickstart's file under the name it uses."""
    code = _readme().split("```python\n", 1)[1].split("```", 1)[0]
    name = re.search(r'fibernet\.load\("([^"]+)"\)', code).group(1)
    shutil.copyfile(session.dir / "quickstart.h5", tmp_path / name)
    monkeypatch.chdir(tmp_path)
    if importlib.util.find_spec("pandas") is None:
        code = code.replace("res.to_pandas()", "None")
    exec(compile(code, "README.md", "exec"), {})


def test_no_output_name_serves_two_different_runs():
    """One file name, one run: the README's paper run and the tutorial's quickstart at
    another rate once were both ``slow.h5``."""
    seen: dict[str, tuple[str, str]] = {}
    clashes = []
    for page in ("README.md", "docs/tutorial.md"):
        for words in _commands((REPO / page).read_text(encoding="utf-8")):
            if words[1:2] != ["run"] or "-o" not in words:
                continue
            out = words[words.index("-o") + 1]
            rest = words[:]
            del rest[rest.index("-o") : rest.index("-o") + 2]
            what = " ".join(w for w in rest if w not in ("--resume", "--overwrite"))
            if out in seen and seen[out][1] != what and "CONFIG" not in what + seen[out][1]:
                clashes.append(f"{out}: {seen[out][0]}: {seen[out][1]!r} and {page}: {what!r}")
            seen.setdefault(out, (page, what))
    assert not clashes, clashes


# --------------------------------------------------------------------------
# what the prose says about the inputs
# --------------------------------------------------------------------------


def test_the_embedded_quickstart_is_configs_quickstart_toml():
    """The tutorial runs `fibernet run` (the embedded config) and describes
    configs/quickstart.toml, 'the same file'."""
    from fibernet import cli

    embedded = Path(cli.default_config_path()).read_text(encoding="utf-8")
    assert embedded == (REPO / "configs" / "quickstart.toml").read_text(encoding="utf-8")


def test_the_oldest_python_named_is_the_one_supported():
    from helpers import tomllib

    with open(REPO / "pyproject.toml", "rb") as fh:
        oldest = re.fullmatch(r">=\s*(3\.\d+)", tomllib.load(fh)["project"]["requires-python"])[1]
    assert f"Python {oldest} and later" in _readme()
    assert f"(Python {oldest} or later)" in (REPO / "docs" / "tutorial.md").read_text("utf-8")


def test_the_tutorial_names_the_safe_point_the_script_stops_at():
    k = int(X.PAPER_STOP.split("@")[1])
    text = (REPO / "docs" / "tutorial.md").read_text(encoding="utf-8")
    assert f"after its {k}th sample or snapshot" in text, X.PAPER_STOP


def test_the_first_runs_compile_line_is_not_part_of_an_excerpt():
    """Whether a command compiles depends on what ran before it, not on the code."""
    text = "built 8 fibers\ncompiling kernels, first run only, about 25 s\n[00:03] relax 1.0% x"
    assert X.mask(text) == f"built 8 fibers\n[{X.MASK}] relax 1.0% x"
