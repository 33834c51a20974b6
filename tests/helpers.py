"""Helpers shared by the test modules (imported as ``from helpers import ...``; the
tests directory is on sys.path through pytest's rootdir conftest)."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from fibernet import checkpoint, cli
from fibernet.output import read

REPO = Path(__file__).resolve().parents[1]

# About 1700 steps of compression with many safe points to pause at, and a
# checkpoint every 0.05 s of wall time.
KILL_TOML = """\
seed = 3
[box]
L = 6.0
[network]
n_t = 5.0
[relax]
t_max = 4.0
t_min = 2.0
sample_dt = 1.0
[compress]
rate = 0.01
d_final = 0.5
sample_dlnd = 0.05
[numerics]
dt = 0.02
[output]
checkpoint_every = 0.05
"""


def invoke(*args):
    return CliRunner().invoke(cli.main, [str(a) for a in args], catch_exceptions=True)


def text_of(result) -> str:
    try:
        err = result.stderr or ""
    except ValueError:
        err = ""
    return result.stdout + err


def lines_of(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def assert_one_line_error(result, code: int, *parts: str) -> str:
    text = text_of(result)
    assert result.exit_code == code, (result.exit_code, text, result.exception)
    assert "Traceback" not in text
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    lines = lines_of(text)
    assert len(lines) == 1, text
    for part in parts:
        assert part in lines[0], (part, lines[0])
    return lines[0]


def assert_same_run(ref, path) -> None:
    """Every sample, snapshot and trajectory frame equal to the bit (wall time aside)."""
    a, b = read(ref), read(path)
    assert b["complete"]
    assert a["observables"].keys() == b["observables"].keys()
    for name, el in a["observables"].items():
        for part in ("step", "time", "value"):
            if name == "wall_time" and part == "value":
                continue
            x, y = el[part], b["observables"][name][part]
            assert x.dtype == y.dtype and np.array_equal(x, y), (name, part)
    assert len(a["snapshots"]) == len(b["snapshots"])
    for x, y in zip(a["snapshots"], b["snapshots"]):
        assert x.keys() == y.keys()
        for k in x:
            assert np.array_equal(x[k], y[k]), k
    for k in a["trajectory"]:
        assert np.array_equal(a["trajectory"][k], b["trajectory"][k], equal_nan=True), k
    for k in ("final_sigma_c", "final_nodes", "relaxed_nodes", "relaxed_sigma_c", "relax_time",
              "relax_settled", "steps", "samples", "snapshots", "initial_contacts"):
        assert a["attrs"][k] == b["attrs"][k], k
    assert a["seed"] == b["seed"]
    assert checkpoint.config_changes(checkpoint.stored_config(a["config_toml"], "a"),
                                     checkpoint.stored_config(b["config_toml"], "b")) == []


def fibernet_process(args, cwd, env=None, **kw):
    env = dict(os.environ, PYTHONPATH=str(REPO), **(env or {}))
    return subprocess.Popen([sys.executable, "-m", "fibernet", *map(str, args)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def paused_process(args, cwd, pause: str, env=None, timeout=240.0, **kw):
    """A fibernet process stopped at pause point ``pause`` (guard.pause_point): the test,
    not the clock, decides the moment of what it does next. Returns (process, marker);
    deleting the marker lets the process go on."""
    marker = Path(cwd) / "fibernet-paused"
    proc = fibernet_process(args, cwd, env=dict(env or {}, FIBERNET_PAUSE_AT=pause,
                                                FIBERNET_PAUSE_DIR=str(cwd)), **kw)
    t0 = time.monotonic()
    while not marker.exists():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the run ended (exit {proc.returncode}) before pausing at {pause}: {err}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail(f"no pause at {pause} in {timeout} s")
        time.sleep(0.01)
    return proc, marker


