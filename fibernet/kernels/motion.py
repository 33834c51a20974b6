r"""Overdamped, yield-gated slip-link motion in the deforming box (eq. 1 of the paper).

.. math::  \zeta (dR/dt - \kappa R) = F_t \quad\text{if } |F_t| > F_y, \qquad dR/dt = \kappa R \text{ otherwise}

("gate", the paper's rule). ``model.yield_rule = "bingham"`` drives with
``F_t - F_y F_t/|F_t|`` instead.

One step: ``R <- exp(kappa dt) R + c F`` with ``c = dt / (zeta + dt K)``, ``K`` the node's
diagonal stiffness estimate (linearly implicit; explicit Euler as dt -> 0). With
``numerics.yield_cap`` the step is also capped at ``c <= (|F| - F_y) / (K |F|)``, the
linearised distance to the yield surface, so that no node overshoots into the
pinned region; the cap never binds as dt -> 0. The affine part
is applied to the stored (unwrapped) positions together with the box edges, so
strand image vectors stay valid.
"""

import numpy as np
from numba import njit, prange

from . import params as P


@njit(cache=True, inline="always")
def move_node(i, R, F0, F1, F2, K, p, dt, aff):
    """Advance node i with force (F0, F1, F2) and stiffness K; True if it yielded."""
    zeta = p[P.ZETA]
    fy = p[P.F_Y]
    f2 = F0 * F0 + F1 * F1 + F2 * F2
    if f2 > fy * fy:
        c = dt / (zeta + dt * K)
        if p[P.BINGHAM] != 0.0:
            # move with F - F_y F/|F|: the same direction, a shorter drive; since
            # c < 1/K this never passes the yield surface, so no cap is needed
            c *= 1.0 - fy / np.sqrt(f2)
        elif p[P.YIELD_CAP] != 0.0 and K > 0.0:
            # a stiff node would jump past the yield surface |F| = F_y (down to F = 0
            # for dt K >> zeta) and lose force the exact motion keeps: stop at it
            fm = np.sqrt(f2)
            cap = (fm - fy) / (K * fm)
            if cap < c:
                c = cap
        R[i, 0] = aff[0] * R[i, 0] + c * F0
        R[i, 1] = aff[1] * R[i, 1] + c * F1
        R[i, 2] = aff[2] * R[i, 2] + c * F2
        return True
    R[i, 0] = aff[0] * R[i, 0]
    R[i, 1] = aff[1] * R[i, 1]
    R[i, 2] = aff[2] * R[i, 2]
    return False


@njit(cache=True, parallel=True, nogil=True)
def move_nodes(R, node_alive, F, K, p, dt, aff, moved):
    """The reference the fused step in kernels/step.py is tested against; not called by the engine.

    Advance node positions in place from the gathered forces ``F`` and stiffness ``K``
    (:func:`~fibernet.kernels.forces.gather_nodes`); ``aff`` (3,) is
    diag(exp(kappa dt)). ``moved[i]`` is set to 1 when node i yielded (moved
    non-affinely). ``step.node_step`` fuses the gather and this motion into one pass
    over the nodes; tests/test_engine.py and tests/test_dynamics.py check it against
    the two, to the bit.
    """
    for i in prange(R.shape[0]):
        if not node_alive[i]:
            moved[i] = 0
            continue
        moved[i] = 1 if move_node(i, R, F[i, 0], F[i, 1], F[i, 2], K[i], p, dt, aff) else 0


@njit(cache=True, nogil=True)
def all_finite(R, node_alive, Z, fn):
    """True if every live position and every fiber fraction is finite."""
    for i in range(R.shape[0]):
        if node_alive[i]:
            for a in range(3):
                if not np.isfinite(R[i, a]):
                    return False
    for f in range(Z.shape[0]):
        for j in range(Z[f] + 1):
            if not np.isfinite(fn[f, j]):
                return False
    return True
