"""numerics.renumber_every: slip-link ids back in fiber order (kernels.topology.renumber).

Ids are labels: a renumbered network is the same network (every slip-link keeps its
position, fibers, slots and tag), and a run that renumbers gives the same samples as
one that does not, to the bit, except the press's work (a sum over node ids, so its
round-off changes)."""

import numpy as np
import pytest

from fibernet.engine import Simulation
from fibernet.kernels.state import FREE, USED
from fibernet.kernels.topology import renumber
from fibernet.output import read
from fibernet.runner import run
from helpers import small_config


def by_tag(net):
    """{tag: (position, {(fiber, slot)})} of every live slip-link."""
    out = {}
    for i in np.flatnonzero(net.node_alive[: net.meta[USED]]):
        out[int(net.node_tag[i])] = (
            tuple(net.R[i]),
            {(int(net.node_fib[i, c]), int(net.node_slot[i, c])) for c in range(2)},
        )
    return out


def first_appearance(net):
    seen, out = set(), []
    for f in range(net.n_fibers):
        for s in range(net.Z[f]):
            i = int(net.fib_nodes[f, s])
            if i not in seen:
                seen.add(i)
                out.append(i)
    return out


def test_renumbering_changes_ids_only():
    cfg = small_config(seed=7)
    sim = Simulation(cfg)
    sim.advance(200, cfg.numerics.dt, cfg.compress.rate)  # passes have made ids
    net = sim.net
    assert first_appearance(net) != list(range(int(net.node_alive.sum())))  # out of order
    before = net.copy()
    renumber(net.arrays())
    net.check()
    assert by_tag(net) == by_tag(before)
    k = int(net.meta[USED])
    assert k == int(before.node_alive.sum()) and net.meta[FREE] == 0
    # ids 0..k-1 in order of first appearance along the fibers
    assert first_appearance(net) == list(range(k))
    for f in range(net.n_fibers):
        for s in range(net.Z[f]):
            # the fiber's slot holds the same slip-link as before
            assert net.node_tag[net.fib_nodes[f, s]] == before.node_tag[before.fib_nodes[f, s]]
    for name in ("Z", "fn", "fimg"):
        assert np.array_equal(getattr(net, name), getattr(before, name)), name


@pytest.mark.parametrize("threads", [1, 2])
def test_a_run_that_renumbers_gives_the_same_samples(tmp_path, threads):
    cfg = small_config(seed=3).replace(**{"numerics.threads": threads})
    a = tmp_path / "plain.h5"
    b = tmp_path / "renumbered.h5"
    run(cfg, a)
    run(cfg.replace(**{"numerics.renumber_every": 30}), b)
    oa, ob = read(a)["observables"], read(b)["observables"]
    assert oa.keys() == ob.keys()
    for name in oa:
        if name == "wall_time":
            continue
        x, y = oa[name]["value"], ob[name]["value"]
        if name == "press_work":
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
        else:
            assert np.array_equal(x, y, equal_nan=True), name
    # the snapshots hold the same slip-links (named by their tags), rows in another order
    sa_all, sb_all = read(a)["snapshots"], read(b)["snapshots"]
    assert len(sa_all) == len(sb_all) >= 2
    # and renumbering did happen: some snapshot's rows are in another order
    assert any(not np.array_equal(x["node_id"], y["node_id"]) for x, y in zip(sa_all, sb_all))
    for sa, sb in zip(sa_all, sb_all):
        ia, ib = np.argsort(sa["node_id"]), np.argsort(sb["node_id"])
        assert np.array_equal(sa["node_id"][ia], sb["node_id"][ib])
        assert np.array_equal(sa["position"][ia], sb["position"][ib])
        for key in ("strand_nodes", "strand_n", "strand_fiber", "end_n", "fiber_Z"):
            assert np.array_equal(sa[key], sb[key]), key


def test_a_renumbering_run_stopped_and_resumed_is_the_same_to_the_bit(tmp_path, monkeypatch):
    """Renumbering happens at fixed global steps inside the step loop, so a run
    resumed from a checkpoint between them renumbers where the uninterrupted one did."""
    import signal

    from fibernet import runner
    from helpers import assert_same_run

    cfg = small_config(seed=3).replace(**{"numerics.renumber_every": 30})
    ref = tmp_path / "ref.h5"
    run(cfg, ref)
    out = tmp_path / "stopped.h5"
    stop = runner.StopFlag()
    real = runner._Keeper.safe_point
    count = {"n": 0}

    def safe_point(self, sim, sink, stage_end):
        count["n"] += 1
        if count["n"] == 4:
            stop.request(signal.SIGTERM)
        return real(self, sim, sink, stage_end)

    with monkeypatch.context() as m:
        m.setattr(runner._Keeper, "safe_point", safe_point)
        with pytest.raises(runner.Interrupted):
            run(cfg, out, stop=stop)
    run(cfg, out, resume=True)
    assert_same_run(ref, out)
