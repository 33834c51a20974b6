"""Shared fixtures: small configs and networks, and direct kernel evaluation."""
import numpy as np
import pytest

from fibernet.config import config_from_dict
from fibernet.engine import Workspace
from fibernet.kernels import params as kparams
from fibernet.kernels.forces import compute_forces, fiber_columns, gather_nodes


def small_config(**over):
    """A tiny but complete run config (seconds to run)."""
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


@pytest.fixture
def cfg():
    return small_config()


def evaluate(net, p):
    """(U, forces (N,3), mu per entry, stress virial 3x3 / V, workspace)."""
    ws = Workspace(net)
    fiber_columns(net.fib_nodes, net.Z, net.node_fib, ws.fib_col)
    compute_forces(net.R, net.edges, net.fib_nodes, net.Z, net.fn, net.fimg, p,
                   ws.fib_col, ws.fnode, ws.mu, ws.dmu, ws.e_fib, ws.vir_fib)
    gather_nodes(net.node_alive, ws.fnode, ws.Fn, ws.Kn)
    U = float(ws.e_fib.sum())
    V = float(np.prod(net.edges))
    return U, ws.Fn.copy(), ws.mu.copy(), ws.vir_fib.sum(axis=0) / V, ws


def energy(net, p):
    return evaluate(net, p)[0]


def params_for(config):
    return kparams.pack(config)


def topology_pass(net, p, changed=None, counters=None, hit_rows=4):
    """One topology pass on ``net`` with fresh contact-search scratch; returns counters."""
    from fibernet.kernels import topology as T
    nf = net.n_fibers
    if changed is None:
        changed = np.zeros(nf, np.bool_)
    if counters is None:
        counters = np.zeros(T.N_COUNTERS, np.int64)
    T.topology_pass(net.R, net.edges, net.fib_nodes, net.Z, net.fn, net.fimg, net.node_slot,
                    net.node_fib, net.node_alive, net.node_tag, net.free_nodes, net.meta, p,
                    changed, counters,
                    np.zeros(2 * nf, np.int32), np.zeros((2 * nf, 3)), np.zeros((2 * nf, 4)),
                    np.zeros(2 * nf, np.int64), np.zeros((nf, 2), np.int64),
                    np.zeros((nf, hit_rows, 2), np.int32), np.zeros((nf, hit_rows, 5)),
                    np.zeros(nf, np.int64))
    return counters


@pytest.fixture(scope="session")
def quickstart_h5(tmp_path_factory):
    """The real output of ``configs/quickstart.toml`` (run once per test session).

    Tests of external readers (ParaView via XDMF, MDAnalysis, pandas) open this file,
    so they check what a user of the quickstart actually gets.
    """
    from pathlib import Path

    from fibernet.config import load_config
    from fibernet.runner import run

    root = Path(__file__).resolve().parent.parent
    out = tmp_path_factory.mktemp("quickstart") / "quickstart.h5"
    run(load_config(root / "configs" / "quickstart.toml"), out)
    return out


@pytest.fixture(scope="session")
def kill_setup(tmp_path_factory):
    """The kill-test config and an uninterrupted run of it, made in this process."""
    from helpers import KILL_TOML

    from fibernet.config import load_config
    from fibernet.runner import run

    d = tmp_path_factory.mktemp("kill")
    cfg_path = d / "kill.toml"
    cfg_path.write_text(KILL_TOML)
    ref = d / "ref.h5"
    run(load_config(cfg_path), ref)
    return {"dir": d, "config": cfg_path, "ref": ref}
