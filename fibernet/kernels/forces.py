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
def stretch_terms(r, inv_n, k_e, c0, mode):
    """One strand of length r and fiber fraction n = 1/inv_n:
    ``(u, du/dr, mu = du/dn, dmu/dn, d2u/dr2)``. Takes 1/n so the hot loop divides once."""
    x = r * inv_n
    e = x - c0
    if mode == 0:
        u = 0.5 * k_e * e * e
        dudr = k_e * e * inv_n
        mu = -dudr * x
        krr = k_e * inv_n * inv_n
        dmu = krr * (3.0 * x * x - 2.0 * c0 * x)
    else:
        u = 0.5 * k_e * e * e / inv_n
        dudr = k_e * e
        mu = -0.5 * k_e * (x * x - c0 * c0)
        dmu = k_e * x * x * inv_n
        krr = k_e * inv_n
    return u, dudr, mu, dmu, krr


@njit(cache=True, parallel=True)
def compute_forces(R, edges, fib_nodes, Z, fn, fimg, p,
                   dvec, rinv, fslot, kslot, mu, dmu, e_fib, vir_fib, virial=True):
    """Per-fiber pass: strand vectors, forces and stiffness per fiber slot, mu per entry.

    Outputs (all preallocated, indexed by fiber):
      ``dvec[f, j]``, ``rinv[f, j]``: true vector and inverse length (0 for a zero-length
      strand) of strand entry j (1..Z-1);
      ``fslot[f, k]``: force on the node at slot k from fiber f's strands and bends;
      ``kslot[f, k]``: diagonal stiffness estimate of that node from fiber f;
      ``mu[f, j]``, ``dmu[f, j]``: chemical potential and its n-derivative (0 at ends);
      ``e_fib[f, 0:2]``: stretch and bend energy of fiber f;
      ``vir_fib[f, 3, 3]``: sum of (dU/dd) outer d over fiber f's interactions
      (only when ``virial``; the step loop skips it, samples ask for it).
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
        # virial accumulated in registers, stored once per fiber
        v00 = v01 = v02 = v10 = v11 = v12 = v20 = v21 = v22 = 0.0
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
            ir = 1.0 / r if r > 0.0 else 0.0
            rinv[f, j] = ir
            u, dudr, m, dm, krr = stretch_terms(r, 1.0 / fn[f, j], k_e, c0, mode)
            es += u
            mu[f, j] = m
            dmu[f, j] = dm
            g = dudr * ir
            # transverse stiffness dudr/r only stiffens when the strand is in tension
            kk = krr
            if g > 0.0:
                kk += g
            kslot[f, j - 1] += kk
            kslot[f, j] += kk
            if r > 0.0:
                x0 = dvec[f, j, 0]
                x1 = dvec[f, j, 1]
                x2 = dvec[f, j, 2]
                g0 = g * x0
                g1 = g * x1
                g2 = g * x2
                fslot[f, j - 1, 0] += g0
                fslot[f, j - 1, 1] += g1
                fslot[f, j - 1, 2] += g2
                fslot[f, j, 0] -= g0
                fslot[f, j, 1] -= g1
                fslot[f, j, 2] -= g2
                if virial:
                    v00 += g0 * x0
                    v01 += g0 * x1
                    v02 += g0 * x2
                    v10 += g1 * x0
                    v11 += g1 * x1
                    v12 += g1 * x2
                    v20 += g2 * x0
                    v21 += g2 * x1
                    v22 += g2 * x2
        # bending at interior slots k = 1..z-2, between strands k and k+1
        if k_b > 0.0:
            for k in range(1, z - 1):
                ia = rinv[f, k]
                ib = rinv[f, k + 1]
                if ia == 0.0 or ib == 0.0:
                    continue
                a0 = dvec[f, k, 0]
                a1 = dvec[f, k, 1]
                a2 = dvec[f, k, 2]
                b0 = dvec[f, k + 1, 0]
                b1 = dvec[f, k + 1, 1]
                b2 = dvec[f, k + 1, 2]
                inv = ia * ib
                c = (a0 * b0 + a1 * b1 + a2 * b2) * inv
                eb += 0.5 * k_b * (c - 1.0) * (c - 1.0)
                dudc = k_b * (c - 1.0)
                kb = k_b * (1.0 + abs(c - 1.0)) * (ia + ib) ** 2
                kslot[f, k - 1] += kb
                kslot[f, k] += kb
                kslot[f, k + 1] += kb
                ca = c * ia * ia
                cb = c * ib * ib
                # gradients of U wrt the two strand vectors a = d_k, b = d_{k+1}
                ga0 = dudc * (b0 * inv - ca * a0)
                ga1 = dudc * (b1 * inv - ca * a1)
                ga2 = dudc * (b2 * inv - ca * a2)
                gb0 = dudc * (a0 * inv - cb * b0)
                gb1 = dudc * (a1 * inv - cb * b1)
                gb2 = dudc * (a2 * inv - cb * b2)
                # d_k = R_k - R_{k-1}, d_{k+1} = R_{k+1} - R_k
                fslot[f, k - 1, 0] += ga0
                fslot[f, k - 1, 1] += ga1
                fslot[f, k - 1, 2] += ga2
                fslot[f, k, 0] += gb0 - ga0
                fslot[f, k, 1] += gb1 - ga1
                fslot[f, k, 2] += gb2 - ga2
                fslot[f, k + 1, 0] -= gb0
                fslot[f, k + 1, 1] -= gb1
                fslot[f, k + 1, 2] -= gb2
                if virial:
                    v00 += ga0 * a0 + gb0 * b0
                    v01 += ga0 * a1 + gb0 * b1
                    v02 += ga0 * a2 + gb0 * b2
                    v10 += ga1 * a0 + gb1 * b0
                    v11 += ga1 * a1 + gb1 * b1
                    v12 += ga1 * a2 + gb1 * b2
                    v20 += ga2 * a0 + gb2 * b0
                    v21 += ga2 * a1 + gb2 * b1
                    v22 += ga2 * a2 + gb2 * b2
        e_fib[f, 0] = es
        e_fib[f, 1] = eb
        if virial:
            vir_fib[f, 0, 0] = v00
            vir_fib[f, 0, 1] = v01
            vir_fib[f, 0, 2] = v02
            vir_fib[f, 1, 0] = v10
            vir_fib[f, 1, 1] = v11
            vir_fib[f, 1, 2] = v12
            vir_fib[f, 2, 0] = v20
            vir_fib[f, 2, 1] = v21
            vir_fib[f, 2, 2] = v22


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
