"""Hostile input that must be refused in one line (issue 11, items 7 and 8).

Every refusal here is ``fibernet: error: ...`` as the only line on stderr, nothing on
stdout, exit code 2, and no traceback or click usage block. Each case was reproduced
on the code before its fix (a traceback, click's 4-line usage block, a wrong or
misleading message); the tests keep it from coming back.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fibernet import checkpoint
from fibernet import sweep as sw
from fibernet.config import load_config
from fibernet.output import read
from helpers import REPO, TINY, assert_user_error, interrupted_run, invoke, stderr_of, write

BOM = b"\xef\xbb\xbf"


def assert_one_line_error(result, *parts: str) -> str:
    """Exit 2; stderr exactly one ``fibernet: error:`` line containing ``parts``."""
    if isinstance(result, subprocess.CompletedProcess):
        code, out, err = result.returncode, result.stdout, result.stderr
    else:
        code, out, err = result.exit_code, result.stdout, stderr_of(result)
        # an exception click did not handle would otherwise pass as exit code 1
        assert result.exception is None or isinstance(result.exception, SystemExit), (
            result.exception
        )
    text = out + err
    assert code == 2, (code, text)
    assert "Traceback" not in text and "Usage:" not in text, text
    assert out == "", out
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("fibernet: error: "), lines[0]
    for part in parts:
        assert part in lines[0], (part, lines[0])
    return lines[0]


def fibernet_process(*args, cwd, **env):
    """``python -m fibernet ARGS`` as its own process, with ``env`` added."""
    full = dict(os.environ)
    full["PYTHONPATH"] = str(REPO) + os.pathsep + full.get("PYTHONPATH", "")
    full.update(env)
    return subprocess.run(
        [sys.executable, "-m", "fibernet", *map(str, args)],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
        env=full,
    )


@pytest.fixture
def tiny(tmp_path) -> Path:
    return write(tmp_path / "tiny.toml", TINY)


# --------------------------------------------------------------------------
# 7. thread settings
# --------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["0", "-1", "abc", ""])
def test_bad_numba_num_threads_is_one_line_at_start_up(value, tiny, tmp_path):
    # numba reads the variable when it is imported: before the fix, 0 and -1 were a
    # 22-line traceback (exit 1), abc and '' a 9-line warning and all cores (exit 0)
    proc = fibernet_process("run", tiny, "-o", "out.h5", cwd=tmp_path, NUMBA_NUM_THREADS=value)
    assert_one_line_error(proc, f"NUMBA_NUM_THREADS={value!r}", ">= 1")
    assert not (tmp_path / "out.h5").exists()


def test_a_bad_numba_threading_layer_is_one_line_at_start_up(tiny, tmp_path):
    # a ValueError traceback from numba's first parallel kernel, exit 1 (hostile trial)
    proc = fibernet_process(
        "run", tiny, "-o", "out.h5", cwd=tmp_path, NUMBA_THREADING_LAYER="bogus"
    )
    assert_one_line_error(proc, "NUMBA_THREADING_LAYER='bogus'", "expected one of default")
    assert not (tmp_path / "out.h5").exists()


def test_good_numba_num_threads_is_accepted(tiny, tmp_path):
    proc = fibernet_process("validate", tiny, cwd=tmp_path, NUMBA_NUM_THREADS=" 1")
    assert proc.returncode == 0, proc.stderr
    assert "NUMBA_NUM_THREADS" not in proc.stderr and "Traceback" not in proc.stderr


def test_the_command_line_module_does_not_import_numba(tmp_path):
    # what makes the one-line refusal possible: numba is imported after the check
    code = (
        "import sys, fibernet.cli; print(sorted(m for m in sys.modules if m.startswith('numba')))"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run(
        [sys.executable, "-c", code],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


@pytest.mark.parametrize("module", ["cli_sweep", "cli_results", "plot_sweeps", "schema"])
def test_a_module_split_from_another_imports_first(module, tmp_path):
    """Modules that register on, or draw with, the one they were split from import it
    at their top: imported before it, `fibernet.cli_sweep` failed on a circular
    import (review)."""
    code = f"import fibernet.{module}, fibernet.cli as c; print(sorted(c.main.commands))"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True,
                          text=True, timeout=120, cwd=tmp_path, env=env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["['export',", "'inspect',", "'plot',", "'render',",
                                   "'resume',", "'run',", "'sweep',", "'validate']"]  # fmt: skip


def test_more_threads_than_numba_has_is_one_warning_line(tiny, tmp_path):
    # no machine has this many cores: numba's limit (NUMBA_NUM_THREADS) is always below it
    result = invoke("run", tiny, "-o", tmp_path / "out.h5", "--set", "numerics.threads=100000")
    assert result.exit_code == 0, stderr_of(result)
    warnings = [line for line in stderr_of(result).splitlines() if "numerics.threads" in line]
    assert len(warnings) == 1, stderr_of(result)
    assert warnings[0].startswith("fibernet: warning: ") and "100000" in warnings[0]


# --------------------------------------------------------------------------
# 8a. a UTF-8 byte order mark is accepted (the TOML spec allows it)
# --------------------------------------------------------------------------


@pytest.mark.parametrize("extra", [[], ["--set", "compress.rate=0.1"]])
def test_config_with_a_byte_order_mark_is_read_as_without(extra, tmp_path):
    # before: "bom.toml: invalid TOML: Invalid statement (at line 1, column 1)", exit 2
    plain = write(tmp_path / "plain.toml", TINY)
    bom = tmp_path / "bom.toml"
    bom.write_bytes(BOM + plain.read_bytes())
    with_bom, without = invoke("validate", bom, *extra), invoke("validate", plain, *extra)
    assert with_bom.exit_code == 0, stderr_of(with_bom)
    assert with_bom.stdout == without.stdout
    assert load_config(bom, extra[1:]) == load_config(plain, extra[1:])


def test_a_config_or_length_file_that_is_no_regular_file_is_refused(tmp_path):
    """/dev/zero as the config or the length file hung while the memory grew, then a
    MemoryError traceback; a result given as the config was "not UTF-8 text" (hostile
    trial). A config read from a pipe, `fibernet run <(sed ... base.toml)`, is fine."""
    if os.path.exists("/dev/zero"):
        res = invoke("validate", "/dev/zero")
        assert_user_error(res, "/dev/zero: expected a TOML file, got more than 16 MiB")
        res = invoke("validate", "--set", "network.n_t_file=/dev/zero")
        assert_user_error(res, "network.n_t_file", "cannot read the length file (a device or FIFO)")
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)  # opening it would block until a writer comes: refused before
    res = invoke("validate", "--set", f"network.n_t_file={fifo}")
    assert_user_error(res, "cannot read the length file (a device or FIFO)")
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (17 << 20))
    assert_user_error(invoke("validate", big), "expected a TOML file, got more than 16 MiB")
    h5 = tmp_path / "result.h5"
    h5.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(64))
    assert_user_error(invoke("run", h5), "expected a TOML config, got an HDF5 file", "resume")
    # from a pipe, as a shell's process substitution gives it (regression, trial)
    proc = subprocess.run(
        [sys.executable, "-m", "fibernet", "validate", "/dev/stdin"],
        input=TINY, capture_output=True, text=True, timeout=120, cwd=tmp_path,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "[box]" in proc.stdout


def test_byte_order_mark_does_not_hide_a_bad_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(BOM + b"[compress]\nd_final = 1.5\n")
    assert_one_line_error(invoke("validate", bad), str(bad), "compress.d_final")


# --------------------------------------------------------------------------
# 8b. click's usage errors (bad option values, missing arguments) in one line
# --------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["length", "rate"])
@pytest.mark.parametrize("option", ["--jobs", "-j", "--replicas"])
def test_sweep_jobs_and_replicas_zero_are_one_line(kind, option, tiny, tmp_path):
    # before: click's "Usage: ... / Try ... / (blank) / Error: ..." on 4 lines
    out = tmp_path / "sweep"
    msg = assert_one_line_error(
        invoke("sweep", kind, tiny, "--values", "5", "--out", out, option, "0"),
        "'--jobs'" if option == "-j" else f"'{option}'",
        "x>=1",
        f"fibernet sweep {kind} --help",
    )
    assert "0 is not in the range" in msg
    assert not out.exists()


@pytest.mark.parametrize(
    "args, parts",
    [
        (["export", "{h5}", "--format", "vtk"], ["'--format'", "'vtk'", "fibernet export --help"]),
        (["export", "{h5}"], ["missing option '--format'", "xdmf, gsd, csv"]),
        (["plot", "{h5}", "--quantity", "foo"], ["'--quantity'", "'foo'"]),
        (["plot"], ["missing argument 'INPUTS...'", "fibernet plot --help"]),
        (["inspect"], ["missing argument 'FILE'"]),
        (["resume"], ["missing argument 'OUTPUT'"]),
        (["run", "--badflag"], ["no such option '--badflag'", "fibernet run --help"]),
        (["run", "a.toml", "b.toml"], ["unexpected extra argument (b.toml)"]),
        (
            ["sweep", "length", "{cfg}", "--values", "5", "--executor", "foo"],
            ["'--executor'", "'foo'"],
        ),
        (["sweep", "rate", "{cfg}"], ["missing option '--values'", "fibernet sweep rate --help"]),
        (["run", "--progress-every", "nan"], ["'--progress-every'", "finite number of seconds"]),
        (
            ["sweep", "length", "{cfg}", "--values", "3", "--replicas", "100000000", "--count"],
            ["1 x 100000000 = 100000000 points, more than the 100000"],
        ),
        (["frobnicate"], ["no such command 'frobnicate'", "fibernet --help"]),
        (["--badflag"], ["no such option '--badflag'", "fibernet --help"]),
    ],
)
def test_usage_errors_are_one_line(args, parts, tiny, tmp_path):
    h5 = tmp_path / "x.h5"
    h5.write_bytes(b"")
    args = [a.format(h5=h5, cfg=tiny) for a in args]
    assert_one_line_error(invoke(*args), *parts)


def test_a_group_without_its_command_still_prints_its_help():
    # click's "no command given" is help the user asked for, not an error to shorten
    result = invoke("sweep")
    text = result.stdout + stderr_of(result)
    assert "Commands:" in text and "summarize" in text
    assert "fibernet: error" not in text


# --------------------------------------------------------------------------
# 8c. sweep summarize FILE
# --------------------------------------------------------------------------


def test_sweep_summarize_a_file_says_it_is_a_file(tmp_path):
    # before: "x.h5: no such directory" for a file that is there
    f = tmp_path / "x.h5"
    f.write_bytes(b"")
    assert_one_line_error(
        invoke("sweep", "summarize", f), f"{f} is a file", "not a sweep directory"
    )
    assert_one_line_error(invoke("sweep", "summarize", tmp_path / "nothere"), "no such directory")


# --------------------------------------------------------------------------
# 8d. --set with an empty key
# --------------------------------------------------------------------------


@pytest.mark.parametrize("item", ["=", "=3", " = 3"])
@pytest.mark.parametrize("command", ["validate", "run"])
def test_set_with_an_empty_key_says_so(item, command, tiny, tmp_path):
    # before: "--set: unknown key"
    extra = ["-o", tmp_path / "out.h5"] if command == "run" else []
    assert_one_line_error(
        invoke(command, tiny, *extra, "--set", item), f"--set {item}:", "key before '=' is empty"
    )
    assert not (tmp_path / "out.h5").exists()


# --------------------------------------------------------------------------
# 8e. --set errors of `fibernet resume` name their source
# --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def unfinished(tmp_path_factory):
    d = tmp_path_factory.mktemp("unfinished")
    out = d / "part.h5"
    interrupted_run(load_config(write(d / "tiny.toml", TINY)), out)
    return out


@pytest.mark.parametrize(
    "item, parts",
    [
        ("numerics.threads=abc", ["--set numerics.threads:", "expected an integer"]),
        ("numerics.threads=-1", ["--set numerics.threads:", ">= 0"]),
        ("output.checkpoint_every=x", ["--set output.checkpoint_every:", "expected a number"]),
        ("numerics.threads", ["--set numerics.threads:", "section.key=value"]),
        ("=3", ["--set =3:", "key before '=' is empty"]),
    ],
)
def test_resume_set_errors_name_the_resume_command_line(item, parts, unfinished):
    # before: "<defaults>: --set numerics.threads: ...", as if from a config file
    msg = assert_one_line_error(
        invoke("resume", unfinished, "-q", "--set", item), "resume command line", *parts
    )
    assert "<defaults>" not in msg and "<replace>" not in msg
    assert os.path.exists(checkpoint.path_for(unfinished))  # nothing was resumed


# --------------------------------------------------------------------------
# 8f. a sweep point that continues from its checkpoint says "resumed"
# --------------------------------------------------------------------------


def test_sweep_point_with_a_checkpoint_says_resumed(tiny, tmp_path):
    # before: "[1/2] n_t = 5 (seed ...): started -> ..." for a point that resumed
    out = tmp_path / "sweep"
    plan = sw.make_plan(load_config(tiny), "network.n_t", [5.0, 4.0], str(out), 1)
    out.mkdir()
    interrupted_run(plan[0].config, plan[0].path)
    result = invoke("sweep", "length", tiny, "--values", "5,4", "--out", out)
    assert result.exit_code == 0, stderr_of(result)
    lines = stderr_of(result).splitlines()
    first = [line for line in lines if line.startswith("[1/2]") and "->" in line]
    second = [line for line in lines if line.startswith("[2/2]") and "->" in line]
    assert len(first) == 1 and ": resumed -> " in first[0], lines
    assert len(second) == 1 and ": started -> " in second[0], lines
    resumes = read(plan[0].path)["attrs"]["resumes"]
    assert len(resumes) == 1  # it did continue from the checkpoint
