"""The time-step loop, entirely in compiled code.

One step (MODEL.md): [topology pass when due] -> forces and chemical potentials ->
yield-gated sliding -> yield-gated node motion plus the affine box deformation.
The loop runs ``nsteps`` steps and returns to Python only for sampling, output
and capacity growth.
"""
import numpy as np
from numba import njit

from numba import get_thread_id, prange

from .forces import fiber_columns, fiber_forces, node_force
from .motion import move_node
from .sliding import slide_fiber
from .topology import topology_pass

OK = 0
NEED_CAPACITY = 1


@njit(cache=True, parallel=True, nogil=True)
def fiber_step(R, edges, fib_nodes, Z, fn, fimg, p, dt, fib_col, fnode, mu, dmu, e_fib,
               vir_fib, delta, slide_count):
    """Forces of each fiber, then its sliding step, in one pass over the fibers.

    Equal, to the bit, to ``compute_forces`` (no virial) followed by ``slide``: a
    fiber's sliding reads only its own mu, and its n were read before they change.
    So mu, dmu and the sliding scratch delta are one row per thread (rows
    ``numba.get_thread_id()``), which stay in cache, not arrays over all fibers.
    """
    for f in prange(Z.shape[0]):
        row = np.int64(get_thread_id())
        fiber_forces(f, row, R, edges, fib_nodes, Z, fn, fimg, p, fib_col, fnode, mu, dmu,
                     e_fib, vir_fib, False)
        slide_fiber(f, row, Z, fn, mu, dmu, p, dt, delta, slide_count)


@njit(cache=True, parallel=True, nogil=True)
def node_step(R, node_alive, fnode, p, dt, aff, moved, n_used):
    """Gather each node's force and move it, in one pass over the node ids below
    ``n_used`` (the high-water mark ``meta[1]``: ids above it were never alive).

    Equal, to the bit, to ``gather_nodes`` followed by ``move_nodes``.
    """
    for i in prange(n_used):
        if not node_alive[i]:
            moved[i] = 0
            continue
        F0, F1, F2, K = node_force(i, fnode)
        moved[i] = 1 if move_node(i, R, F0, F1, F2, K, p, dt, aff) else 0


@njit(cache=True, nogil=True)
def run_steps(R, node_alive, node_fib, node_slot, node_tag, free_nodes, meta,
              fib_nodes, Z, fn, fimg, edges, edges0, p,
              dt, rate, tau0, step0, nsteps, topology_every,
              fib_col, fnode, mu, dmu, e_fib, vir_fib, delta, slide_count, moved,
              changed, counters,
              q_f, q_P, q_w, q_order, q_of, hit_i, hit_x, hit_n):
    """Advance up to ``nsteps`` steps of size dt; returns ``(steps_done, status)``.

    The box edges follow ``edges0 * exp(kappa tau)``, ``kappa = rate * (1, 1, -2)``,
    with ``tau = tau0 + steps * dt`` the time since the stage began. ``step0`` is the
    global step count, which times the topology passes. Status NEED_CAPACITY means
    the next topology pass might need more node ids or fiber slots than allocated:
    grow and call again from the returned step.
    """
    nf = Z.shape[0]
    cap = R.shape[0]
    zcap = fib_nodes.shape[1]
    aff = np.empty(3)
    aff[0] = np.exp(rate * dt)
    aff[1] = aff[0]
    aff[2] = np.exp(-2.0 * rate * dt)
    # the state may come from Python (build, restore, growth): columns afresh
    fiber_columns(fib_nodes, Z, node_fib, fib_col)
    for s in range(nsteps):
        if (step0 + s) % topology_every == 0:
            zmax = 0
            for f in range(nf):
                if Z[f] > zmax:
                    zmax = Z[f]
            # each fiber changes at most once per pass: one more slot, at most nf new ids
            if zmax + 1 > zcap or meta[0] + cap - meta[1] < nf:
                return s, NEED_CAPACITY
            topology_pass(R, edges, fib_nodes, Z, fn, fimg, node_slot, node_fib, node_alive,
                          node_tag, free_nodes, meta, p, changed, counters,
                          q_f, q_P, q_w, q_order, q_of, hit_i, hit_x, hit_n)
            fiber_columns(fib_nodes, Z, node_fib, fib_col)
        fiber_step(R, edges, fib_nodes, Z, fn, fimg, p, dt, fib_col, fnode, mu, dmu, e_fib,
                   vir_fib, delta, slide_count)
        node_step(R, node_alive, fnode, p, dt, aff, moved, meta[1])
        tau = tau0 + (s + 1) * dt
        edges[0] = edges0[0] * np.exp(rate * tau)
        edges[1] = edges0[1] * np.exp(rate * tau)
        edges[2] = edges0[2] * np.exp(-2.0 * rate * tau)
    return nsteps, OK
