"""The time-step loop, entirely in compiled code.

One step (MODEL.md): [topology pass when due] -> forces and chemical potentials ->
yield-gated sliding -> yield-gated node motion plus the affine box deformation.
The loop runs ``nsteps`` steps and returns to Python only for sampling, output
and capacity growth.
"""
import numpy as np
from numba import njit

from .forces import compute_forces, gather_nodes
from .motion import move_nodes
from .sliding import slide
from . import params as P
from .topology import SAMPLE_STEP, cell_grid, count_samples, topology_pass

OK = 0
NEED_CAPACITY = 1


@njit(cache=True)
def run_steps(R, node_alive, node_fib, node_slot, free_nodes, meta,
              fib_nodes, Z, fn, fimg, edges, edges0, p,
              dt, rate, tau0, step0, nsteps, topology_every,
              dvec, rlen, fslot, kslot, mu, dmu, e_fib, vir_fib, delta, slide_count,
              Fn, Kn, moved, changed, counters,
              cell_start, ent_f, ent_j, ent_u, ent_x, ent_c, need):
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
    ncell = np.empty(3, np.int64)
    aff = np.empty(3)
    aff[0] = np.exp(rate * dt)
    aff[1] = aff[0]
    aff[2] = np.exp(-2.0 * rate * dt)
    for s in range(nsteps):
        if (step0 + s) % topology_every == 0:
            zmax = 0
            for f in range(nf):
                if Z[f] > zmax:
                    zmax = Z[f]
            # each fiber changes at most once per pass: one more slot, at most nf new ids
            h = SAMPLE_STEP * p[P.CUTOFF]
            need[0] = count_samples(R, edges, fib_nodes, Z, fimg, h)
            need[1] = cell_grid(edges, p[P.CUTOFF] + 0.5 * h, ncell) + 1
            if (zmax + 1 > zcap or meta[0] + cap - meta[1] < nf
                    or need[0] > ent_f.shape[0] or need[1] > cell_start.shape[0]):
                return s, NEED_CAPACITY
            topology_pass(R, edges, fib_nodes, Z, fn, fimg, node_slot, node_fib, node_alive,
                          free_nodes, meta, p, changed, counters,
                          cell_start, ent_f, ent_j, ent_u, ent_x, ent_c)
        compute_forces(R, edges, fib_nodes, Z, fn, fimg, p,
                       dvec, rlen, fslot, kslot, mu, dmu, e_fib, vir_fib, False)
        gather_nodes(node_alive, node_fib, node_slot, fslot, kslot, Fn, Kn)
        slide(Z, fn, mu, dmu, p, dt, delta, slide_count)
        move_nodes(R, node_alive, Fn, Kn, p, dt, aff, moved)
        tau = tau0 + (s + 1) * dt
        edges[0] = edges0[0] * np.exp(rate * tau)
        edges[1] = edges0[1] * np.exp(rate * tau)
        edges[2] = edges0[2] * np.exp(-2.0 * rate * tau)
    return nsteps, OK
