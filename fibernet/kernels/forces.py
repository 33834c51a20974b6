r"""Energy, node forces, chemical potentials and virial of the slip-link network.

Energy (length r0, energy k_e r0^2/n0):

.. math::
    U = \sum_{strands} u_s(r_j, n_j) + \tfrac12 k_b \sum_{bends} (\cos\theta - 1)^2

with the stretch energy of one strand, ``c0 = r0/n0``,

* ``"paper"`` (eq. 3 as printed): :math:`u_s = \tfrac12 k_e (r/n - c_0)^2`
* ``"hookean"``:                   :math:`u_s = \tfrac12 k_e n (r/n - c_0)^2`

Derived: node force :math:`F_i = -\partial U/\partial R_i`; chemical potential of a
strand :math:`\mu_j = \partial U/\partial n_j` (0 for a dangling end); virial stress
:math:`\sigma = V^{-1} \sum (\partial U/\partial d) \otimes d` over every strand vector
``d`` of every interaction (tension positive), equal to :math:`V^{-1}\,\partial U/\partial\varepsilon`
of an affine deformation.
"""
import numpy as np
from numba import njit, prange

from . import params as P


@njit(cache=True, inline="always")
def stretch_terms(r, n, k_e, c0, mode):
    """One strand: ``(u, du/dr, mu = du/dn, dmu/dn, d2u/dr2)``."""
    x = r / n
    e = x - c0
    if mode == 0:
        u = 0.5 * k_e * e * e
        dudr = k_e * e / n
        mu = -k_e * e * x / n
        dmu = k_e * (3.0 * x * x - 2.0 * c0 * x) / (n * n)
        krr = k_e / (n * n)
    else:
        u = 0.5 * k_e * n * e * e
        dudr = k_e * e
        mu = -0.5 * k_e * (x * x - c0 * c0)
        dmu = k_e * x * x / n
        krr = k_e / n
    return u, dudr, mu, dmu, krr


@njit(cache=True, parallel=True)
def compute_forces(R, edges, fib_nodes, Z, fn, fimg, p,
                   dvec, rlen, fslot, kslot, mu, dmu, e_fib, vir_fib):
    """Per-fiber pass: strand vectors, forces and stiffness per fiber slot, mu per entry.

    Outputs (all preallocated, indexed by fiber):
      ``dvec[f, j]``, ``rlen[f, j]``: true vector and length of strand entry j (1..Z-1);
      ``fslot[f, k]``: force on the node at slot k from fiber f's strands and bends;
      ``kslot[f, k]``: diagonal stiffness estimate of that node from fiber f;
      ``mu[f, j]``, ``dmu[f, j]``: chemical potential and its n-derivative (0 at ends);
      ``e_fib[f, 0:2]``: stretch and bend energy of fiber f;
      ``vir_fib[f, 3, 3]``: sum of (dU/dd) outer d over fiber f's interactions.
    Each fiber is handled by one thread, so results are independent of thread count.
    """
    k_e = p[P.K_E]
    c0 = p[P.C0]
    k_b = p[P.K_B]
    mode = int(p[P.STRETCH])
    nf = Z.shape[0]
    for f in prange(nf):
        z = Z[f]
        es = 0.0
        eb = 0.0
        for a in range(3):
            for b in range(3):
                vir_fib[f, a, b] = 0.0
        for k in range(z):
            fslot[f, k, 0] = 0.0
            fslot[f, k, 1] = 0.0
            fslot[f, k, 2] = 0.0
            kslot[f, k] = 0.0
        mu[f, 0] = 0.0
        dmu[f, 0] = 0.0
        mu[f, z] = 0.0
        dmu[f, z] = 0.0
        # stretch
        for j in range(1, z):
            ia = fib_nodes[f, j - 1]
            ib = fib_nodes[f, j]
            rr = 0.0
            for a in range(3):
                d = R[ib, a] - R[ia, a] + fimg[f, j, a] * edges[a]
                dvec[f, j, a] = d
                rr += d * d
            r = np.sqrt(rr)
            rlen[f, j] = r
            u, dudr, m, dm, krr = stretch_terms(r, fn[f, j], k_e, c0, mode)
            es += u
            mu[f, j] = m
            dmu[f, j] = dm
            # transverse stiffness dudr/r only stiffens when the strand is in tension
            kk = krr
            if dudr > 0.0 and r > 0.0:
                kk += dudr / r
            kslot[f, j - 1] += kk
            kslot[f, j] += kk
            if r > 0.0:
                g = dudr / r
                for a in range(3):
                    ga = g * dvec[f, j, a]
                    fslot[f, j - 1, a] += ga
                    fslot[f, j, a] -= ga
                    for b in range(3):
                        vir_fib[f, a, b] += ga * dvec[f, j, b]
        # bending at interior slots k = 1..z-2, between strands k and k+1
        if k_b > 0.0:
            for k in range(1, z - 1):
                ra = rlen[f, k]
                rb = rlen[f, k + 1]
                if ra <= 0.0 or rb <= 0.0:
                    continue
                dot = 0.0
                for a in range(3):
                    dot += dvec[f, k, a] * dvec[f, k + 1, a]
                inv = 1.0 / (ra * rb)
                c = dot * inv
                eb += 0.5 * k_b * (c - 1.0) * (c - 1.0)
                dudc = k_b * (c - 1.0)
                kb = k_b * (1.0 + abs(c - 1.0)) * (1.0 / ra + 1.0 / rb) ** 2
                kslot[f, k - 1] += kb
                kslot[f, k] += kb
                kslot[f, k + 1] += kb
                for a in range(3):
                    # gradients of U wrt the two strand vectors
                    ga = dudc * (dvec[f, k + 1, a] * inv - c * dvec[f, k, a] / (ra * ra))
                    gb = dudc * (dvec[f, k, a] * inv - c * dvec[f, k + 1, a] / (rb * rb))
                    # d_k = R_k - R_{k-1}, d_{k+1} = R_{k+1} - R_k
                    fslot[f, k - 1, a] += ga
                    fslot[f, k, a] += gb - ga
                    fslot[f, k + 1, a] -= gb
                    for b in range(3):
                        vir_fib[f, a, b] += ga * dvec[f, k, b] + gb * dvec[f, k + 1, b]
        e_fib[f, 0] = es
        e_fib[f, 1] = eb


@njit(cache=True, parallel=True)
def gather_nodes(node_alive, node_fib, node_slot, fslot, kslot, F, K):
    """Node force and stiffness: sum of the two fibers' slot contributions (gather)."""
    for i in prange(node_alive.shape[0]):
        if not node_alive[i]:
            continue
        f1 = node_fib[i, 0]
        s1 = node_slot[i, 0]
        f2 = node_fib[i, 1]
        s2 = node_slot[i, 1]
        for a in range(3):
            F[i, a] = fslot[f1, s1, a] + fslot[f2, s2, a]
        K[i] = kslot[f1, s1] + kslot[f2, s2]
