"""Helpers shared by the test modules: configs, direct kernel evaluation, output
files, the command line, whole runs in other processes.

Test modules import them as ``from helpers import ...`` (pytest puts ``tests/`` on
``sys.path``, rootdir-style); fixtures live in ``conftest.py``. No test module imports
another test module or ``conftest``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from fibernet import checkpoint, cli, engine
from fibernet.build import build_network
from fibernet.config import config_from_dict
from fibernet.kernels import params as kparams
from fibernet.kernels.forces import compute_forces, fiber_columns, gather_nodes
from fibernet.kernels.workspace import Workspace
from fibernet.network import Network
from fibernet.output import Writer, read

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

__all__ = [
    "KILL_TOML",
    "REPO",
    "TINY",
    "all_text",
    "assert_one_line_error",
    "assert_same_run",
    "assert_user_error",
    "energy",
    "evaluate",
    "fibernet_process",
    "interrupted_run",
    "invoke",
    "lines_of",
    "make_writer",
    "params_for",
    "paused_process",
    "perturbed_network",
    "sample_values",
    "small_config",
    "snapshot_arrays",
    "stderr_of",
    "straight_fiber",
    "text_lines",
    "tomllib",
    "topology_pass",
    "write",
    "write_snapshot",
]

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------
# configs
# --------------------------------------------------------------------------

# A tiny CLI run: a few seconds at most.
TINY = """\
# tiny test run: a few seconds at most
seed = 3

[box]
L = 6.0

[network]
n_t = 5.0

[relax]
t_max = 2.0
t_min = 1.0
sample_dt = 1.0

[compress]
rate = 0.2
d_final = 0.5

[numerics]
dt = 0.02
"""


def small_config(**over):
    """A tiny but complete run config (seconds to run).

    ``section__name=value`` sets one key, ``section={...}`` replaces a section."""
    d = {
        "seed": 3,
        "box": {"L": 6.0},
        "network": {"n_t": 5.0},
        "relax": {"t_max": 4.0, "t_min": 2.0, "sample_dt": 1.0},
        "compress": {"rate": 0.1, "d_final": 0.5, "sample_dlnd": 0.05},
        "numerics": {"dt": 0.02},
    }
    for key, v in over.items():
        sec, _, name = key.partition("__")
        if name:
            d.setdefault(sec, {})[name] = v
        else:
            d[sec] = v
    return config_from_dict(d)


# small_config's network at a slow rate: about 1700 steps of compression with many
# safe points to pause at, and a checkpoint every 0.05 s of wall time.
KILL_TOML = small_config(compress__rate=0.01, output__checkpoint_every=0.05).to_toml()


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


# --------------------------------------------------------------------------
# networks and direct kernel evaluation
# --------------------------------------------------------------------------


def params_for(config):
    return kparams.pack(config)


def evaluate(net, p):
    """(U, forces (N,3), mu per entry, stress virial 3x3 / V, workspace)."""
    ws = Workspace(net)
    fiber_columns(net.fib_nodes, net.Z, net.node_fib, ws.fib_col)
    compute_forces(net.arrays(), p, ws.step_scratch(by_thread=False))
    gather_nodes(net.node_alive, ws.fnode, ws.Fn, ws.Kn)
    U = float(ws.e_fib.sum())
    V = float(np.prod(net.edges))
    return U, ws.Fn.copy(), ws.mu.copy(), ws.vir_fib.sum(axis=0) / V, ws


def energy(net, p):
    return evaluate(net, p)[0]


def topology_pass(net, p, changed=None, counters=None, hit_rows=4):
    """One topology pass on ``net`` with fresh contact-search scratch of ``hit_rows``
    hit rows per fiber; returns counters."""
    from fibernet.kernels import search as S
    from fibernet.kernels import topology as T

    nf = net.n_fibers
    if counters is None:
        counters = np.zeros(T.N_COUNTERS, np.int64)
    topo = (
        Workspace(net)
        .topo_scratch(counters)
        ._replace(
            hit_i=np.zeros((nf, hit_rows, S.HIT_INTS), np.int32),
            hit_x=np.zeros((nf, hit_rows, S.HIT_FLOATS)),
        )
    )
    if changed is not None:
        topo = topo._replace(changed=changed)
    T.topology_pass(net.arrays(), p, topo)
    return counters


def perturbed_network(mode, seed=0, k_b=5.0):
    cfg = small_config(model={"stretch": mode, "k_b": k_b})
    net, _ = build_network(cfg)
    rng = np.random.default_rng(seed)
    alive = np.nonzero(net.node_alive)[0]
    net.R[alive] += 0.15 * rng.normal(size=(alive.size, 3))
    # move some fiber fraction between neighbours so strands are not at rest
    for f in range(net.n_fibers):
        z = net.Z[f]
        for j in range(1, z):
            x = 0.2 * rng.random() * (net.fn[f, j] - 0.05)
            net.fn[f, j] -= x
            net.fn[f, j - 1] += x
    return cfg, net


def straight_fiber(n_nodes=4, spacing=1.3, mode="paper"):
    """One straight fiber along x crossing short perpendicular fibers at each node."""
    L = 50.0
    nodes_main = list(range(n_nodes))
    R = [[5.0 + spacing * k, 5.0, 5.0] for k in range(n_nodes)]
    fibers = [nodes_main]
    fn = [[0.7] + [spacing] * (n_nodes - 1) + [0.7]]
    # each crossing fiber has only one slip-link: no strand, no force of its own
    for k in range(n_nodes):
        fibers.append([k])
        fn.append([0.5 * (sum(fn[0])), 0.5 * (sum(fn[0]))])
    return Network.from_fibers(fibers, R, fn, [L, L, L]), small_config(model={"stretch": mode})


# --------------------------------------------------------------------------
# output files written directly
# --------------------------------------------------------------------------


def make_writer(path, **kw):
    args = dict(
        config_toml="[box]\nL = 10.0\n",
        seed=1234,
        versions={"fibernet": "0.1.0", "numpy": np.__version__, "h5py": h5py.__version__},
        creator_version="0.1.0",
    )
    args.update(kw)
    return Writer(path, **args)


def sample_values(i, zbins=6):
    return {
        "stage": i % 3,
        "d_over_d0": 1.0 - 0.01 * i,
        "edges": np.array([10.0, 10.0, 10.0 - 0.1 * i]),
        "stress": np.arange(9, dtype=float).reshape(3, 3) * i,
        "sigma_c": 0.5 * i,
        "energy_stretch": 100.0 + i,
        "energy_bend": 3.0 * i,
        "nodes": 50 + i,
        "fibers_active": 20,
        "Z_mean": 2.5,
        "Z_hist": np.arange(zbins) + i,
        "removals": i,
        "creations": 2 * i,
        "rejected": 0,
        "orientation": np.diag([0.4, 0.4 - 0.001 * i, 0.2 + 0.001 * i]),
        "press_force": 50.0 * i,
        "strain_rate": 0.01 if i % 3 == 1 else 0.0,
        "press_work": 2.5 * i if i % 3 == 1 else 0.0,
        "wall_time": 0.1 * i,
        "dt": 1e-3,
    }


def snapshot_arrays(n_nodes, rng, n_fibers=4):
    n_strands = n_nodes + 1
    return dict(
        edges=np.array([10.0, 11.0, 12.0]),
        node_id=rng.permutation(10 * n_nodes + 7)[:n_nodes].astype(np.int64),
        position=rng.random((n_nodes, 3)) * 10,
        node_fibers=rng.integers(0, n_fibers, (n_nodes, 2)),
        strand_nodes=rng.integers(0, 100, (n_strands, 2)),
        strand_n=rng.random(n_strands),
        strand_fiber=rng.integers(0, n_fibers, n_strands),
        strand_image=rng.integers(-1, 2, (n_strands, 3)).astype(np.int32),
        end_n=rng.random((n_fibers, 2)),
        fiber_Z=rng.integers(0, 5, n_fibers),
    )


def write_snapshot(w, k, arrays, stage=1, label=None):
    w.write_snapshot(
        10 * k,
        0.5 * k,
        d_over_d0=1.0 - 0.1 * k,
        stage=stage,
        label=label or f"d={1.0 - 0.1 * k:.2f}",
        **arrays,
    )


# --------------------------------------------------------------------------
# the command line, in this process
# --------------------------------------------------------------------------


def invoke(*args: str):
    """Run the CLI in-process; exceptions are caught as the real entry point would."""
    return CliRunner().invoke(cli.main, [str(a) for a in args], catch_exceptions=True)


def stderr_of(result) -> str:
    # click >= 8.2 always captures stderr separately; older versions raise
    # ValueError when it was mixed into stdout.
    try:
        return result.stderr or ""
    except ValueError:
        return ""


def all_text(result) -> str:
    """stdout and stderr together, each once, whatever the click version."""
    return result.stdout + stderr_of(result)


def lines_of(text: str) -> list[str]:
    """The non-blank lines of ``text``."""
    return [line for line in text.splitlines() if line.strip()]


def text_lines(result) -> list[str]:
    return lines_of(all_text(result))


def assert_user_error(result, *parts: str) -> str:
    """Exit code 2, one line ``fibernet: error: ...`` containing ``parts``, no traceback."""
    text = all_text(result)
    assert result.exit_code == 2, (result.exit_code, text, result.exception)
    assert "Traceback" not in text
    # An unexpected exception would be caught by CliRunner and reported here.
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    lines = text_lines(result)
    assert len(lines) == 1, text
    msg = lines[0]
    assert msg.startswith("fibernet: error:"), msg
    for part in parts:
        assert part in msg, (part, msg)
    return msg


def assert_one_line_error(result, code: int, *parts: str) -> str:
    text = all_text(result)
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
    for k in (
        "final_sigma_c",
        "final_nodes",
        "relaxed_nodes",
        "relaxed_sigma_c",
        "relax_time",
        "relax_settled",
        "steps",
        "samples",
        "snapshots",
        "initial_contacts",
    ):
        assert a["attrs"][k] == b["attrs"][k], k
    assert a["seed"] == b["seed"]
    assert (
        checkpoint.config_changes(
            checkpoint.stored_config(a["config_toml"], "a"),
            checkpoint.stored_config(b["config_toml"], "b"),
        )
        == []
    )


def _as_from_a_terminal(then=None):
    """A child's stop signals at their defaults, as a command typed in a terminal has
    them, whatever this test process was left with (an ignored signal is inherited,
    and fibernet leaves it ignored: nohup); then ``then``, the test's own."""

    def setup():
        for name in ("SIGINT", "SIGTERM", "SIGHUP", "SIGUSR1"):
            signal.signal(getattr(signal, name), signal.SIG_DFL)
        if then is not None:
            then()

    return setup


def fibernet_process(args, cwd, env=None, **kw):
    env = dict(os.environ, PYTHONPATH=str(REPO), **(env or {}))
    kw["preexec_fn"] = _as_from_a_terminal(kw.get("preexec_fn"))
    return subprocess.Popen(
        [sys.executable, "-m", "fibernet", *map(str, args)],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def paused_process(args, cwd, pause: str, env=None, timeout=240.0, count=1, **kw):
    """A fibernet process stopped at pause point ``pause`` (guard.pause_point): the test,
    not the clock, decides the moment of what it does next. ``count``: how many processes
    (a sweep's workers) must have arrived there. Returns (process, marker); deleting the
    marker lets every one of them go on."""
    marker = Path(cwd) / "fibernet-paused"
    arrivals = Path(tempfile.mkdtemp(prefix="fibernet-arrivals-"))  # not in cwd: tests list it
    proc = fibernet_process(
        args,
        cwd,
        env=dict(
            env or {},
            FIBERNET_PAUSE_AT=pause,
            FIBERNET_PAUSE_DIR=str(cwd),
            FIBERNET_PAUSE_ARRIVALS=str(arrivals),
        ),
        **kw,
    )
    t0 = time.monotonic()
    while not marker.exists() or len(os.listdir(arrivals)) < count:
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the run ended (exit {proc.returncode}) before pausing at {pause}: {err}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail(f"no pause at {pause} in {timeout} s")
        time.sleep(0.01)
    return proc, marker


def assert_outlived_by_nothing(argv, what: str) -> None:
    """Run ``argv``, a process that starts a child and prints the child's pid; kill it
    with -9 (nothing in it can stop the child then) and check that the child ends by
    itself, within a minute (it watches its parent twice a second)."""
    parent = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    parent.kill()
    parent.wait()
    if not gone_within(child):
        os.kill(child, 9)
        pytest.fail(f"{what} outlived the process that started it")


def gone_within(pid: int, seconds: float = 60.0) -> bool:
    """Whether process ``pid`` ends within ``seconds`` (a zombie counts as ended: its
    parent may be gone, and init reaps it when it gets to it). A bound, not a wait the
    test's result depends on: a process that ends ends well inside it."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
            with open(f"/proc/{pid}/stat") as fh:
                if fh.read().split()[2] == "Z":
                    return True
        except (ProcessLookupError, FileNotFoundError):
            return True
        time.sleep(0.1)
    return False


# --------------------------------------------------------------------------
# resuming from every safe point
# --------------------------------------------------------------------------


class Capture(engine.NullSink):
    """Samples and snapshots as they come, and the state at every safe point."""

    def __init__(self):
        self.samples, self.snaps, self.states = [], [], []

    def on_sample(self, sim, s):
        self.samples.append((sim.clock.step, sim.clock.time, s))

    def on_snapshot(self, sim, label, snap):
        self.snaps.append(snap)

    def at_safe_point(self, sim, stage_end):
        self.states.append((sim.state(), len(self.samples), len(self.snaps)))


def assert_same_samples(a, b):
    assert len(a) == len(b)
    for (s1, t1, x), (s2, t2, y) in zip(a, b):
        assert (s1, t1) == (s2, t2) and list(x) == list(y)
        for k in x:
            if k != "wall_time":
                assert np.asarray(x[k]).dtype == np.asarray(y[k]).dtype, k
                assert np.array_equal(x[k], y[k]), k


def through_checkpoint(cfg, meta, arrays, path):
    """The Simulation of state ``(meta, arrays)`` (``Simulation.state()``) written to a
    checkpoint file at ``path`` and read back."""
    checkpoint.save(
        path,
        {
            "config_toml": cfg.to_toml(),
            "sim": meta,
            "out": {},
            "where": "",
            "run_id": "x",
            "data_file": "x.h5",
        },
        {f"sim/{k}": v for k, v in arrays.items()},
    )
    c = checkpoint.load(path)
    return engine.Simulation.from_state(cfg, c.meta["sim"], c.sim_arrays())


def resumed_from_each_safe_point(cfg, ref, final, path):
    """For each state ``ref`` (a :class:`Capture` of an uninterrupted run of ``cfg``
    that ended in sample ``final``) kept at a safe point: the state through a
    checkpoint file at ``path`` and back, run on to its end, checked to give exactly
    the samples, snapshots and final sample of the run that never stopped. Yields
    ``(meta, back)``, the state's metadata and the resumed Simulation, for the
    caller's own checks."""
    for (meta, arrays), n_samples, n_snaps in ref.states:
        back = through_checkpoint(cfg, meta, arrays, path)
        rest = Capture()
        back.run(rest)
        assert_same_samples(ref.samples[n_samples:], rest.samples)
        assert len(rest.snaps) == len(ref.snaps) - n_snaps
        for x, y in zip(ref.snaps[n_snaps:], rest.snaps):
            assert all(np.array_equal(x[k], y[k]) for k in x)
        assert_same_samples([(0, 0, final)], [(0, 0, back.final)])
        yield meta, back


def run_summary(**over) -> dict:
    """A run's summary dict (runner.run's keys) with plain made-up values, for tests of
    the lines it is printed as (progress.format_summary)."""
    s = {
        "fibers": 10,
        "initial_contacts": 20,
        "D_c": 0.06,
        "relaxed_nodes": 25,
        "relaxed_Z_mean": 4.0,
        "relaxed_sigma_c": 0.001,
        "relax_time": 20.0,
        "relax_settled": True,
        "final_d_over_d0": 0.3,
        "final_sigma_c": 0.7,
        "final_nodes": 30,
        "final_Z_mean": 5.0,
        "steps": 100,
        "samples": 10,
        "snapshots": 3,
        "wall_time": 1.0,
    }
    s.update(over)
    return s


class _StopAtFirstSample:
    """A reporter that asks the run to stop once it has a sample: a checkpoint follows."""

    def __init__(self, stop):
        self.stop = stop

    def start(self, sim, resumed=""):
        pass

    def sample(self, sim, s):
        self.stop.request(signal.SIGTERM)

    def progress(self, sim, fraction):
        pass

    def finish(self, sim, summary):
        pass


def interrupted_run(config, path) -> None:
    """An unfinished ``path`` with its checkpoint, as a SIGTERM leaves it."""
    from fibernet import runner

    stop = runner.StopFlag()
    with pytest.raises(runner.Interrupted):
        runner.run(config, path, stop=stop, reporter=_StopAtFirstSample(stop))
    assert os.path.exists(checkpoint.path_for(path))
