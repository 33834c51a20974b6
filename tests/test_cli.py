"""Tests of the command line (fibernet.cli): run, validate, errors, help, version.

One real simulation on a tiny box is shared by most tests (module-scoped fixture);
the other runs are tiny too, so the whole file stays well under a minute.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

import fibernet
from fibernet import cli
from fibernet.config import config_from_dict, load_config
from fibernet.output import is_complete, read
from fibernet.schema import SECTIONS
from helpers import (
    REPO,
    TINY,
    all_text,
    assert_user_error,
    invoke,
    stderr_of,
    text_lines,
    tomllib,
    write,
)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """One successful `fibernet run` (without --quiet) shared by several tests."""
    d = tmp_path_factory.mktemp("cli_run")
    cfg_path = write(d / "tiny.toml", TINY)
    out = d / "tiny_out.h5"
    result = invoke("run", cfg_path, "-o", out)
    return {"config": cfg_path, "out": out, "result": result}


@pytest.fixture
def tiny_config(tmp_path) -> Path:
    return write(tmp_path / "tiny.toml", TINY)


# --------------------------------------------------------------------------
# fibernet run
# --------------------------------------------------------------------------


def test_run_succeeds_and_writes_complete_file(tiny_run):
    result = tiny_run["result"]
    assert result.exit_code == 0, (all_text(result), result.exception)
    assert result.exception is None
    assert tiny_run["out"].is_file()
    assert is_complete(tiny_run["out"])


def test_run_output_observables(tiny_run):
    assert tiny_run["result"].exit_code == 0
    data = read(tiny_run["out"])
    assert data["complete"] is True
    obs = data["observables"]
    assert "sigma_c" in obs and "d_over_d0" in obs
    d = np.asarray(obs["d_over_d0"]["value"], dtype=float)
    sigma = np.asarray(obs["sigma_c"]["value"], dtype=float)
    assert len(d) >= 2 and len(sigma) == len(d)
    assert np.all(np.isfinite(sigma))
    assert abs(d[-1] - 0.5) <= 1e-9, d[-1]
    assert abs(d[0] - 1.0) <= 1e-9, d[0]
    # compression only ever makes the box thinner
    assert np.all(np.diff(d) <= 1e-12)
    # the summary attributes agree with the series
    assert abs(data["attrs"]["final_d_over_d0"] - 0.5) <= 1e-9
    assert math.isclose(data["attrs"]["final_sigma_c"], sigma[-1], rel_tol=1e-12, abs_tol=1e-15)


def test_run_stores_the_resolved_config(tiny_run, tmp_path):
    assert tiny_run["result"].exit_code == 0
    data = read(tiny_run["out"])
    resolved = load_config(tiny_run["config"])  # what the CLI resolves from that file
    # through tomllib + config_from_dict ...
    from_text = config_from_dict(tomllib.loads(data["config_toml"]), "<file>")
    assert from_text == resolved
    assert from_text.to_dict() == resolved.to_dict()
    # ... and through load_config on a file holding the stored text
    stored = write(tmp_path / "stored.toml", data["config_toml"])
    assert load_config(stored).to_dict() == resolved.to_dict()
    # values from the tiny config really made it into the file
    assert from_text.box.L == 6.0 and from_text.compress.d_final == 0.5
    assert from_text.numerics.dt == 0.02
    assert data["seed"] == 3 == resolved.seed


def test_run_config_matches_validate_output(tiny_run):
    validated = invoke("validate", tiny_run["config"])
    assert validated.exit_code == 0
    stored = read(tiny_run["out"])["config_toml"]
    assert (
        config_from_dict(tomllib.loads(stored)).to_dict()
        == config_from_dict(tomllib.loads(validated.stdout)).to_dict()
    )


def test_run_summary_mentions_output_path(tiny_run):
    text = all_text(tiny_run["result"])
    assert "fibernet run finished" in text
    assert str(tiny_run["out"]) in text
    assert "d/d0 = 0.5000" in text


def test_run_non_terminal_progress_is_plain_log_lines(tiny_run):
    # CliRunner's streams are not terminals: plain lines, no carriage-return bar.
    text = all_text(tiny_run["result"])
    assert "\r" not in text
    lines = text_lines(tiny_run["result"])
    assert lines[0].startswith("built "), lines[0]
    assert any(line.startswith("[") and "relax" in line for line in lines), lines
    # progress goes to stderr, not stdout (only checkable where click separates them)
    if stderr_of(tiny_run["result"]):
        assert "fibernet run finished" in stderr_of(tiny_run["result"])
        assert "fibernet run finished" not in tiny_run["result"].stdout


def test_run_quiet_prints_nothing(tiny_config, tmp_path):
    out = tmp_path / "quiet.h5"
    result = invoke("run", tiny_config, "-o", out, "--quiet", "--set", "compress.d_final=0.7")
    assert result.exit_code == 0, all_text(result)
    assert all_text(result).strip() == ""
    assert is_complete(out)
    data = read(out)
    assert abs(data["observables"]["d_over_d0"]["value"][-1] - 0.7) <= 1e-9
    assert config_from_dict(tomllib.loads(data["config_toml"])).compress.d_final == 0.7


def test_run_refuses_to_overwrite_then_overwrites(tiny_run, tmp_path):
    assert tiny_run["result"].exit_code == 0
    target = tmp_path / "existing.h5"
    shutil.copyfile(tiny_run["out"], target)
    with h5py.File(target, "a") as f:
        f["marker"] = np.arange(5)
    before = target.read_bytes()
    st = target.stat()

    result = invoke("run", tiny_run["config"], "-o", target, "--quiet")
    assert_user_error(result, "--overwrite", str(target))
    assert target.read_bytes() == before
    assert target.stat().st_mtime_ns == st.st_mtime_ns
    with h5py.File(target, "r") as f:
        assert "marker" in f

    # also refused when the override would make it a different run
    result = invoke("run", tiny_run["config"], "-o", target, "-q", "--set", "seed=4")
    assert_user_error(result, "--overwrite")
    assert target.read_bytes() == before

    result = invoke(
        "run", tiny_run["config"], "-o", target, "--quiet", "--overwrite", "--set", "seed=4"
    )
    assert result.exit_code == 0, all_text(result)
    assert is_complete(target)
    with h5py.File(target, "r") as f:
        assert "marker" not in f
    assert read(target)["seed"] == 4


def test_run_default_output_name(tiny_config, tmp_path, monkeypatch):
    # Without -o the file is CONFIG's name with .h5, in the current directory.
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    result = invoke("run", tiny_config, "-q")
    assert result.exit_code == 0, all_text(result)
    assert (work / "tiny.h5").is_file()
    assert is_complete(work / "tiny.h5")
    assert not (tiny_config.parent / "tiny.h5").exists()


def test_run_records_command_line(tiny_run):
    assert read(tiny_run["out"])["command"].startswith("fibernet ")


def test_run_records_command_line_of_programmatic_call(tiny_run):
    command = read(tiny_run["out"])["command"]
    assert command == f"fibernet run {tiny_run['config']} -o {tiny_run['out']}"


def test_python_dash_m_run(tiny_config, tmp_path):
    # The real entry point: exit status, a complete file and the command line as typed.
    out = tmp_path / "sub.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "fibernet", "run", str(tiny_config), "-o", str(out), "-q"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and proc.stderr == ""
    assert is_complete(out)
    assert read(out)["command"] == f"fibernet run {tiny_config} -o {out} -q"


def test_directory_arguments_exit_2(tiny_config, tmp_path):
    # one-line user errors, exit 2, no traceback and no file.
    for args in (
        ["run", tmp_path, "-o", tmp_path / "x.h5", "-q"],
        ["run", tiny_config, "-o", tmp_path, "-q"],
        ["validate", tmp_path],
    ):
        result = invoke(*args)
        assert result.exit_code == 2, (args, all_text(result))
        assert "Traceback" not in all_text(result)
        assert "is a directory" in all_text(result).lower()
        assert all_text(result).strip().count("\n") == 0
    assert not (tmp_path / "x.h5").exists()


def test_run_missing_output_directory_is_a_user_error(tiny_config, tmp_path):
    out = tmp_path / "no" / "such" / "dir" / "out.h5"
    result = invoke("run", tiny_config, "-o", out, "-q")
    assert_user_error(result, "does not exist")
    assert not out.exists()


def test_run_simulation_error_exits_1(tiny_config, tmp_path, monkeypatch):
    from fibernet import runner
    from fibernet.engine import SimulationError

    def boom(*a, **k):
        raise SimulationError("non-finite positions at step 7")

    monkeypatch.setattr(runner, "run", boom)
    result = invoke("run", tiny_config, "-o", tmp_path / "x.h5", "-q")
    text = all_text(result)
    assert result.exit_code == 1, text
    assert "Traceback" not in text
    lines = text_lines(result)
    assert len(lines) == 1 and lines[0].startswith("fibernet: run failed:"), lines
    assert "step 7" in lines[0]


def test_run_build_error_is_a_user_error(tiny_config, tmp_path, monkeypatch):
    from fibernet import runner
    from fibernet.build import BuildError

    def boom(*a, **k):
        raise BuildError("cannot place fibers")

    monkeypatch.setattr(runner, "run", boom)
    assert_user_error(
        invoke("run", tiny_config, "-o", tmp_path / "x.h5", "-q"), "cannot place fibers"
    )


# --------------------------------------------------------------------------
# fibernet validate
# --------------------------------------------------------------------------


def test_validate_prints_resolved_toml(tiny_config):
    result = invoke("validate", tiny_config)
    assert result.exit_code == 0, all_text(result)
    parsed = tomllib.loads(result.stdout)
    # every section, every key, defaults filled in; the optional [material] only when given
    assert set(parsed) == {s for s in SECTIONS if s and s != "material"} | {"seed"}
    assert parsed["model"]["F_y"] == 0.1
    # a derived key left unset is a comment: an edited copy keeps deriving it (a copy
    # with F_y_slide = 0.1 written out, then F_y = 0.3, was the soft-slide reading)
    assert "F_y_slide" not in parsed["model"]
    assert "# F_y_slide = 0.1  # follows model.F_y unless set" in result.stdout.splitlines()
    edited = tomllib.loads(result.stdout.replace("F_y = 0.1", "F_y = 0.3"))
    assert config_from_dict(edited).model.F_y_slide == 0.3
    assert "n_t = " in result.stdout and "not used" not in result.stdout  # no length file
    assert parsed["box"]["L"] == 6.0
    assert parsed["hold"]["t"] == 0.0  # a default, not in the file
    assert config_from_dict(parsed) == load_config(tiny_config)
    # the resolved config, then the run's estimate as TOML comments (fibernet.limits)
    text = load_config(tiny_config).to_toml(template=True)
    assert result.stdout.startswith(text)
    assert all(line.startswith("# estimate: ") for line in result.stdout[len(text) :].splitlines())


def test_validate_set_override(tiny_config):
    result = invoke("validate", tiny_config, "--set", "model.F_y=0.2")
    assert result.exit_code == 0, all_text(result)
    parsed = tomllib.loads(result.stdout)
    assert parsed["model"]["F_y"] == 0.2
    assert config_from_dict(parsed).model.F_y_slide == 0.2  # derived default follows F_y
    assert "F_y = 0.2" in result.stdout

    result = invoke(
        "validate",
        tiny_config,
        "--set",
        "model.F_y=0.2",
        "--set",
        "model.F_y_slide=0.05",
        "--set",
        "model.stretch=hookean",
    )
    assert result.exit_code == 0, all_text(result)
    parsed = tomllib.loads(result.stdout)
    assert parsed["model"]["F_y_slide"] == 0.05
    assert parsed["model"]["stretch"] == "hookean"


def test_validate_without_config_uses_quickstart():
    result = invoke("validate")
    assert result.exit_code == 0, all_text(result)
    expected = load_config(cli.default_config_path())
    assert config_from_dict(tomllib.loads(result.stdout)) == expected
    assert expected.box.L == 10.0  # really the quickstart, not the bare defaults


# --------------------------------------------------------------------------
# bad configurations: exit 2, one line naming key and file, no traceback
# --------------------------------------------------------------------------

# (id, file text, key that the message must name)
BAD_FILES = [
    ("unknown-key", "[box]\nLx = 6.0\n", "box.Lx"),
    ("unknown-section", "[boxx]\nL = 6.0\n", "boxx"),
    ("unknown-top-level", "sede = 1\n", "sede"),
    ("string-for-float", '[box]\nL = "six"\n', "box.L"),
    ("bool-for-int", "seed = true\n", "seed"),
    ("bool-for-int-in-section", "[numerics]\nthreads = true\n", "numerics.threads"),
    ("bool-for-float", "[model]\nF_y = false\n", "model.F_y"),
    ("negative-rate", "[compress]\nrate = -0.1\n", "compress.rate"),
    ("d_final-1", "[compress]\nd_final = 1.0\n", "compress.d_final"),
    ("d_final-0", "[compress]\nd_final = 0.0\n", "compress.d_final"),
    ("d_final-1.5", "[compress]\nd_final = 1.5\n", "compress.d_final"),
    ("nan", "[box]\nL = nan\n", "box.L"),
    ("inf", "[relax]\nt_max = inf\n", "relax.t_max"),
    ("t_min-above-t_max", "[relax]\nt_min = 5.0\nt_max = 2.0\n", "relax.t_min"),
]


@pytest.mark.parametrize("command", ["validate", "run"])
@pytest.mark.parametrize("text,key", [b[1:] for b in BAD_FILES], ids=[b[0] for b in BAD_FILES])
def test_bad_config_file(command, text, key, tmp_path):
    cfg = write(tmp_path / "bad.toml", text)
    out = tmp_path / "out.h5"
    args = [command, cfg] + (["-o", out, "-q"] if command == "run" else [])
    result = invoke(*args)
    msg = assert_user_error(result, str(cfg), key)
    assert msg.startswith(f"fibernet: error: {cfg}: {key}"), msg
    assert not out.exists()


def test_small_compressed_box_is_valid(tmp_path):
    # the contact search needs no minimum image, so a box compressed below
    # 2.5 cutoffs is fine (it used to be refused)
    cfg = write(tmp_path / "small.toml", "[box]\nL = 4.0\n[compress]\nd_final = 0.3\n")
    result = invoke("validate", cfg)
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("command", ["validate", "run"])
def test_invalid_toml(command, tmp_path):
    cfg = write(tmp_path / "broken.toml", "[box\nL = 6.0\n")
    out = tmp_path / "out.h5"
    result = invoke(command, cfg, *(["-o", out] if command == "run" else []))
    assert_user_error(result, str(cfg), "invalid TOML", "line 1")
    assert not out.exists()


@pytest.mark.parametrize("command", ["validate", "run"])
def test_missing_config_file(command, tmp_path):
    cfg = tmp_path / "nope.toml"
    out = tmp_path / "out.h5"
    result = invoke(command, cfg, *(["-o", out] if command == "run" else []))
    assert_user_error(result, str(cfg), "cannot read")
    assert not out.exists()


BAD_SETS = [
    ("no-equals", "model.F_y", "--set model.F_y"),
    ("unknown-key", "model.Fy=0.2", "--set model.Fy"),
    ("unknown-section", "modle.F_y=0.2", "--set modle.F_y"),
    ("bad-value", "compress.rate=-1", "--set compress.rate"),
    ("nan-value", "box.L=nan", "--set box.L"),
    ("string-value", "box.L=big", "--set box.L"),
    ("box-negative", "box.L=-4", "--set box.L"),
]


@pytest.mark.parametrize("command", ["validate", "run"])
@pytest.mark.parametrize("item,key", [b[1:] for b in BAD_SETS], ids=[b[0] for b in BAD_SETS])
def test_bad_set(command, item, key, tiny_config, tmp_path):
    out = tmp_path / "out.h5"
    args = [command, tiny_config, "--set", item] + (["-o", out, "-q"] if command == "run" else [])
    result = invoke(*args)
    assert_user_error(result, str(tiny_config), key)
    assert not out.exists()


def test_unknown_key_suggests_the_right_one(tmp_path):
    cfg = write(tmp_path / "typo.toml", "[box]\nLx = 6.0\n")
    assert_user_error(invoke("validate", cfg), "did you mean box.L?")
    assert_user_error(invoke("validate", cfg, "--set", "model.Fy=1"), "did you mean model.F_y?")


# --------------------------------------------------------------------------
# version and help
# --------------------------------------------------------------------------


def test_version():
    result = invoke("--version")
    assert result.exit_code == 0
    assert fibernet.__version__ in result.stdout
    assert "fibernet" in result.stdout


def test_one_version_source(tiny_run):
    """``fibernet/__init__.py`` holds the version; the package metadata (pyproject's
    dynamic version), ``--version`` and the output file's creator all read it."""
    from importlib.metadata import version

    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    assert "version" not in pyproject["project"]
    assert pyproject["project"]["dynamic"] == ["version"]
    assert pyproject["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "fibernet.__version__"}
    assert version("fibernet") == fibernet.__version__
    assert invoke("--version").stdout.split() == ["fibernet,", "version", fibernet.__version__]
    with h5py.File(tiny_run["out"], "r") as f:
        creator = f["h5md/creator"].attrs["version"]
    assert (creator.decode() if isinstance(creator, bytes) else creator) == fibernet.__version__
    assert read(tiny_run["out"])["versions"]["fibernet"] == fibernet.__version__


@pytest.mark.parametrize("args", [["--help"], ["-h"], ["run", "--help"], ["validate", "--help"]])
def test_help(args):
    result = invoke(*args)
    assert result.exit_code == 0, all_text(result)
    assert "Example" in result.stdout
    assert "Usage:" in result.stdout


def test_run_help_lists_options():
    text = invoke("run", "--help").stdout
    for opt in ("--output", "--set", "--overwrite", "--quiet"):
        assert opt in text


def test_unknown_command_exits_2():
    result = invoke("frobnicate")
    assert result.exit_code == 2
    assert "Traceback" not in all_text(result)


def test_python_dash_m_version():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run(
        [sys.executable, "-m", "fibernet", "--version"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    assert fibernet.__version__ in proc.stdout
    assert "Traceback" not in proc.stderr


def test_python_dash_m_bad_config_exit_2(tmp_path):
    cfg = write(tmp_path / "bad.toml", "[compress]\nd_final = 1.5\n")
    proc = subprocess.run(
        [sys.executable, "-m", "fibernet", "validate", str(cfg)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fibernet: error:"), proc.stderr
    assert "compress.d_final" in lines[0] and str(cfg) in lines[0]


def test_an_error_in_the_built_in_config_names_it_not_its_install_path():
    """``fibernet run --set box.L=-3`` without CONFIG: the error says which config it
    is the way the user knows it (a new user's report showed the site-packages path)."""
    result = invoke("run", "--set", "box.L=-3")
    msg = assert_user_error(result, "the built-in quickstart config", "box.L", "> 0")
    assert "site-packages" not in msg and "quickstart.toml" not in msg


@pytest.mark.parametrize(
    "args",
    [
        ["run", "-o", ""],
        ["export", "q.h5", "-o", " "],
        ["plot", "q.h5", "-o", ""],
        ["render", "q.h5", "-o", ""],
        ["sweep", "rate", "q.toml", "--values", "0.1", "--out", ""],
    ],
)
def test_an_empty_output_name_is_a_one_line_error(args, tmp_path, monkeypatch):
    """-o "" names no file (and the hidden name a file is made under would be made from
    the directory's): refused before anything is read, made or written."""
    monkeypatch.chdir(tmp_path)
    assert_user_error(invoke(*args), "expected a file name, got an empty one")
    assert os.listdir(tmp_path) == []
    assert not [n for n in os.listdir(tmp_path.parent) if n.startswith(f".{tmp_path.name}")]


@pytest.mark.parametrize("cmd", [["run"], ["export", "q.h5", "--format", "csv"], ["plot", "q.h5"],
                                 ["render", "q.h5"]])  # fmt: skip
def test_dash_as_output_is_refused_not_a_file_named_dash(cmd, tmp_path, monkeypatch):
    # `-o -` wrote a file named "-" (trial), where other tools write to standard output
    monkeypatch.chdir(tmp_path)
    assert_user_error(invoke(*cmd, "-o", "-"), "'-' (standard output) is not written to")
    assert os.listdir(tmp_path) == []


def test_inspect_of_a_damaged_file_beside_its_checkpoint_points_to_resume(tmp_path):
    # a full disk left a damaged file and an intact checkpoint; inspect said "damaged"
    # only (hostile trial)
    from helpers import interrupted_run

    out = tmp_path / "r.h5"
    interrupted_run(load_config(write(tmp_path / "t.toml", TINY)), out)
    data = out.read_bytes()
    out.write_bytes(data[: len(data) // 2])
    msg = assert_user_error(invoke("inspect", out))
    assert msg.endswith(
        f"its checkpoint {out}.ckpt is there: fibernet resume {out} rebuilds the file from it"
    )


def test_an_output_name_that_is_not_utf8_is_refused_before_the_build(tmp_path, monkeypatch):
    # refused only after the network was built, by h5py (hostile trial)
    monkeypatch.chdir(tmp_path)
    bad = os.fsdecode(b"out-\xff.h5")  # a surrogate escape, as Python gives such a name
    assert_user_error(invoke("run", "-o", bad), "expected a name in UTF-8")
    assert os.listdir(tmp_path) == []


def test_resume_of_a_config_says_what_it_is_and_points_to_run(tmp_path):
    cfg = tmp_path / "mine.toml"
    cfg.write_text("seed = 1\n")
    msg = assert_user_error(
        invoke("resume", cfg), "is a config, not a run's output", "fibernet run"
    )
    assert "--overwrite" not in msg
    assert cfg.read_text() == "seed = 1\n" and os.listdir(tmp_path) == ["mine.toml"]


def test_resume_checks_its_set_keys_even_when_nothing_is_left_to_do(quickstart_h5, tmp_path):
    out = tmp_path / "q.h5"
    shutil.copy(quickstart_h5, out)
    assert_user_error(
        invoke("resume", out, "--set", "compress.ratee=0.1"),
        "compress.ratee",
        "unknown key",
        "did you mean compress.rate",
    )
    assert_user_error(invoke("resume", out, "--set", "compress.rate=0.1"), "resume can change only")
    res = invoke("resume", out, "--set", "numerics.threads=1")
    assert res.exit_code == 0 and "nothing to do" in all_text(res)
