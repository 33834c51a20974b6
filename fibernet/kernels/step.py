"""The time-step loop, entirely in compiled code.

One step (docs/model.md): [topology pass when due] -> forces and chemical potentials ->
yield-gated sliding -> yield-gated node motion plus the affine box deformation.
The loop runs ``nsteps`` steps and returns to Python only for sampling, output
and capacity growth.

Two fused passes do the work of four kernels: :func:`fiber_step` (forces, then that
fiber's sliding) and :func:`node_step` (force gather, then motion). They are tested,
to the bit, against the separate kernels called one by one (tests/test_engine.py,
tests/test_dynamics.py): ``forces.compute_forces`` then ``sliding.slide``, and
``forces.gather_nodes`` then ``motion.move_nodes``. Of these the engine calls only
``compute_forces`` (for samples, with the virial); ``slide``, ``gather_nodes`` and
``move_nodes`` are kept as the reference implementations.
"""

import numpy as np
from numba import get_thread_id, njit, prange

from .forces import fiber_columns, fiber_forces, node_force
from .motion import move_node
from .sliding import slide_fiber
from .state import FREE, USED
from .topology import topology_pass

OK = 0
NEED_CAPACITY = 1


@njit(cache=True, parallel=True, nogil=True)
def fiber_step(net, p, dt, ws):
    """Forces of each fiber, then its sliding step, in one pass over the fibers.

    Equal, to the bit, to ``compute_forces`` (no virial) followed by ``slide``: a
    fiber's sliding reads only its own mu, and its n were read before they change.
    So ``ws.mu``, ``ws.dmu`` and the sliding scratch ``ws.delta`` are one row per
    thread (rows ``numba.get_thread_id()``), which stay in cache, not arrays over all
    fibers. ``net`` (NetArrays): ``fn`` written, the rest read; ``ws`` (StepScratch):
    ``fib_col`` read, ``fnode``, the rows, ``e_fib`` and ``slide_count`` written.
    """
    # every array the loop uses taken out of the records before it (kernels/state.py)
    R, edges, fib_nodes, Z, fn, fimg = net.R, net.edges, net.fib_nodes, net.Z, net.fn, net.fimg
    fib_col, fnode, mu, dmu = ws.fib_col, ws.fnode, ws.mu, ws.dmu
    e_fib, vir_fib, delta, slide_count = ws.e_fib, ws.vir_fib, ws.delta, ws.slide_count
    for f in prange(Z.shape[0]):
        row = np.int64(get_thread_id())
        fiber_forces(
            f,
            row,
            R,
            edges,
            fib_nodes,
            Z,
            fn,
            fimg,
            p,
            fib_col,
            fnode,
            mu,
            dmu,
            e_fib,
            vir_fib,
            False,
        )
        slide_fiber(f, row, Z, fn, mu, dmu, p, dt, delta, slide_count)


@njit(cache=True, parallel=True, nogil=True)
def node_step(net, ws, p, dt, aff):
    """Gather each node's force and move it, in one pass over the node ids below the
    high-water mark ``net.meta[USED]`` (ids above it were never alive).

    ``aff`` (3,): diag(exp(kappa dt)). Writes ``net.R`` and ``ws.moved``, reads
    ``ws.fnode``. Equal, to the bit, to ``gather_nodes`` followed by ``move_nodes``.
    """
    # every array the loop uses taken out of the records before it (kernels/state.py)
    R = net.R
    node_alive = net.node_alive
    fnode = ws.fnode
    moved = ws.moved
    for i in prange(net.meta[USED]):
        if not node_alive[i]:
            moved[i] = 0
            continue
        F0, F1, F2, K = node_force(i, fnode)
        moved[i] = 1 if move_node(i, R, F0, F1, F2, K, p, dt, aff) else 0


@njit(cache=True, nogil=True)
def run_steps(net, ws, topo, p, edges0, dt, rate, speed, tau0, step0, nsteps, topology_every):
    """Advance up to ``nsteps`` steps of size dt; returns ``(steps_done, status)``.

    ``net`` (:class:`~fibernet.kernels.state.NetArrays`), ``ws``
    (:class:`~fibernet.kernels.state.StepScratch`, mu/dmu/delta one row per thread)
    and ``topo`` (:class:`~fibernet.kernels.state.TopoScratch`) are read and written;
    ``p`` is :mod:`~fibernet.kernels.params`' array. The box edges ``net.edges`` follow
    ``edges0 * exp(kappa tau)``, ``kappa = rate * (1, 1, -2)``, with
    ``tau = tau0 + steps * dt`` the time since the stage began; or, with ``speed > 0``
    (the mold closing at constant speed), ``L_z = L_z0 - speed tau`` and
    ``L_x = L_x0 sqrt(L_z0 / L_z)`` (likewise y), the affine map of each step being the
    ratio of the box after it to the box before it. ``step0`` is the
    global step count, which times the topology passes (every ``topology_every``
    steps). Status NEED_CAPACITY means the next topology pass might need more node
    ids or fiber slots than allocated: grow and call again from the returned step.
    """
    Z = net.Z
    meta = net.meta
    edges = net.edges
    nf = Z.shape[0]
    cap = net.R.shape[0]
    zcap = net.fib_nodes.shape[1]
    aff = np.empty(3)
    aff[0] = np.exp(rate * dt)
    aff[1] = aff[0]
    aff[2] = np.exp(-2.0 * rate * dt)
    # the state may come from Python (build, restore, growth): columns afresh
    fiber_columns(net.fib_nodes, Z, net.node_fib, ws.fib_col)
    for s in range(nsteps):
        if speed > 0.0:
            za = edges0[2] - speed * (tau0 + s * dt)
            zb = edges0[2] - speed * (tau0 + (s + 1) * dt)
            aff[2] = zb / za
            aff[0] = np.sqrt(za / zb)
            aff[1] = aff[0]
        if (step0 + s) % topology_every == 0:
            zmax = 0
            for f in range(nf):
                if Z[f] > zmax:
                    zmax = Z[f]
            # each fiber changes at most once per pass: one more slot, at most nf new ids
            if zmax + 1 > zcap or meta[FREE] + cap - meta[USED] < nf:
                return s, NEED_CAPACITY
            topology_pass(net, p, topo)
            fiber_columns(net.fib_nodes, Z, net.node_fib, ws.fib_col)
        fiber_step(net, p, dt, ws)
        node_step(net, ws, p, dt, aff)
        tau = tau0 + (s + 1) * dt
        if speed > 0.0:
            edges[2] = edges0[2] - speed * tau
            edges[0] = edges0[0] * np.sqrt(edges0[2] / edges[2])
            edges[1] = edges0[1] * np.sqrt(edges0[2] / edges[2])
        else:
            edges[0] = edges0[0] * np.exp(rate * tau)
            edges[1] = edges0[1] * np.exp(rate * tau)
            edges[2] = edges0[2] * np.exp(-2.0 * rate * tau)
    return nsteps, OK
