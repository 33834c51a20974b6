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
from numba import get_thread_id, njit, prange

from . import params as P
from .geometry import strand_vector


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


@njit(cache=True, inline="always")
def _store(fnode, i, c, fx, fy, fz, k):
    fnode[i, c, 0] = fx
    fnode[i, c, 1] = fy
    fnode[i, c, 2] = fz
    fnode[i, c, 3] = k


@njit(cache=True, inline="always")
def fiber_forces(
    f, row, R, edges, fib_nodes, Z, fn, fimg, p, fib_col, fnode, mu, dmu, e_fib, vir_fib, virial
):
    """Forces, stiffness and chemical potentials of fiber f (see :func:`compute_forces`).

    One walk along the fiber. Strand j's vector stays in registers for the bend at the
    slot it shares with strand j + 1, and the force and stiffness of the three slots
    that strand j and that bend touch (j - 2, j - 1, j) are summed in registers: slot
    j - 2 is complete after step j and is stored once, straight into its node's row
    ``fnode[i, c]`` (c = ``fib_col[f, k]``, the column of fiber f at node i), so that
    the node pass reads each node's two parts from one place. The chemical
    potentials go to ``mu[row]``/``dmu[row]``: row f of per-fiber arrays, or a
    thread's own scratch row when only this fiber's sliding reads them next.

    The arrays come one by one, not as the records ``NetArrays``/``StepScratch``
    (:mod:`~fibernet.kernels.state`): this runs inlined once per fiber in the parallel
    loops of :func:`compute_forces` and ``step.fiber_step``, where a write through a
    record's field is lost and each field read costs an atomic reference count (4 %
    of the step, measured). Network arrays are read; ``fib_col`` read; ``fnode``,
    ``mu``, ``dmu``, ``e_fib`` and, with ``virial``, ``vir_fib`` written.
    """
    k_e = p[P.K_E]
    c0 = p[P.C0]
    k_b = p[P.K_B]
    mode = int(p[P.STRETCH])
    z = Z[f]
    es = 0.0
    eb = 0.0
    # virial accumulated in registers, stored once per fiber
    v00 = v01 = v02 = v10 = v11 = v12 = v20 = v21 = v22 = 0.0
    mu[row, 0] = 0.0
    dmu[row, 0] = 0.0
    mu[row, z] = 0.0
    dmu[row, z] = 0.0
    # slot accumulators: p* = slot j - 2, q* = slot j - 1, c* = slot j
    px = py = pz = pk = 0.0
    qx = qy = qz = qk = 0.0
    # previous strand: vector a and inverse length ia (0: none, or zero length)
    a0 = a1 = a2 = 0.0
    ia = 0.0
    for j in range(1, z):
        na = fib_nodes[f, j - 1]
        nb = fib_nodes[f, j]
        b0 = strand_vector(R[na, 0], R[nb, 0], fimg[f, j, 0], edges[0])
        b1 = strand_vector(R[na, 1], R[nb, 1], fimg[f, j, 1], edges[1])
        b2 = strand_vector(R[na, 2], R[nb, 2], fimg[f, j, 2], edges[2])
        r = np.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
        ib = 1.0 / r if r > 0.0 else 0.0
        u, dudr, m, dm, krr = stretch_terms(r, 1.0 / fn[f, j], k_e, c0, mode)
        es += u
        mu[row, j] = m
        dmu[row, j] = dm
        g = dudr * ib
        # transverse stiffness dudr/r only stiffens when the strand is in tension
        kk = krr
        if g > 0.0:
            kk += g
        g0 = g * b0
        g1 = g * b1
        g2 = g * b2
        qx += g0
        qy += g1
        qz += g2
        qk += kk
        cx = -g0
        cy = -g1
        cz = -g2
        ck = kk
        if virial:
            v00 += g0 * b0
            v01 += g0 * b1
            v02 += g0 * b2
            v10 += g1 * b0
            v11 += g1 * b1
            v12 += g1 * b2
            v20 += g2 * b0
            v21 += g2 * b1
            v22 += g2 * b2
        # bend at slot j - 1, between strands a = d_{j-1} and b = d_j
        if k_b > 0.0 and ia != 0.0 and ib != 0.0:
            inv = ia * ib
            c = (a0 * b0 + a1 * b1 + a2 * b2) * inv
            eb += 0.5 * k_b * (c - 1.0) * (c - 1.0)
            dudc = k_b * (c - 1.0)
            sab = ia + ib
            kb = k_b * (1.0 + abs(c - 1.0)) * sab * sab
            ca = c * ia * ia
            cb = c * ib * ib
            # gradients of U wrt the two strand vectors
            ga0 = dudc * (b0 * inv - ca * a0)
            ga1 = dudc * (b1 * inv - ca * a1)
            ga2 = dudc * (b2 * inv - ca * a2)
            gb0 = dudc * (a0 * inv - cb * b0)
            gb1 = dudc * (a1 * inv - cb * b1)
            gb2 = dudc * (a2 * inv - cb * b2)
            # a = R_{j-1} - R_{j-2}, b = R_j - R_{j-1}
            px += ga0
            py += ga1
            pz += ga2
            pk += kb
            qx += gb0 - ga0
            qy += gb1 - ga1
            qz += gb2 - ga2
            qk += kb
            cx -= gb0
            cy -= gb1
            cz -= gb2
            ck += kb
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
        if j >= 2:
            _store(fnode, fib_nodes[f, j - 2], fib_col[f, j - 2], px, py, pz, pk)
        px = qx
        py = qy
        pz = qz
        pk = qk
        qx = cx
        qy = cy
        qz = cz
        qk = ck
        a0 = b0
        a1 = b1
        a2 = b2
        ia = ib
    # the last two slots (z >= 2), or the only one (z == 1; no force)
    if z >= 2:
        _store(fnode, fib_nodes[f, z - 2], fib_col[f, z - 2], px, py, pz, pk)
    if z >= 1:
        _store(fnode, fib_nodes[f, z - 1], fib_col[f, z - 1], qx, qy, qz, qk)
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


@njit(cache=True, nogil=True)
def compute_forces(net, p, ws, virial=True, by_thread=False):
    """Per-fiber pass: forces and stiffness of each node from each of its fibers, mu per entry.

    ``net`` (:class:`~fibernet.kernels.state.NetArrays`) is read; ``ws``
    (:class:`~fibernet.kernels.state.StepScratch`) holds the outputs, and its
    ``fib_col`` must be current (:func:`fiber_columns`). Outputs (all preallocated):
      ``fnode[i, c, 0:3]``: force on node i from its fiber in column c (``node_fib[i, c]``),
      its strands and bends; ``fnode[i, c, 3]``: diagonal stiffness estimate of that
      node from that fiber;
      ``mu[f, j]``, ``dmu[f, j]``: chemical potential and its n-derivative (0 at ends);
      with ``by_thread`` they are scratch instead, one row per thread (not kept);
      ``e_fib[f, 0:2]``: stretch and bend energy of fiber f;
      ``vir_fib[f, 3, 3]``: sum of (dU/dd) outer d over fiber f's interactions
      (only when ``virial``; the step loop skips it, samples ask for it).
    Serial, on the calling thread (``by_thread``: its row, 0): the step loop's fiber pass
    is ``step.fiber_step``, and what calls this (a sample, the reference the fused pass
    is tested against) runs a few times per run, where a parallel kernel costs a first
    run 2-3 s more of compilation (docs/performance.md). Each fiber's numbers are those
    of the fused pass to the bit.
    """
    R, edges, fib_nodes, Z, fn, fimg = net.R, net.edges, net.fib_nodes, net.Z, net.fn, net.fimg
    fib_col, fnode, mu, dmu = ws.fib_col, ws.fnode, ws.mu, ws.dmu
    e_fib, vir_fib = ws.e_fib, ws.vir_fib
    # prange, run as range here: benchmarks/step.py compiles this source parallel
    # (``parallel_forces``) to time the force pass alone on every thread count
    for f in prange(Z.shape[0]):
        # (int64 both ways: numba would unify the unsigned thread id and f to float)
        row = np.int64(get_thread_id()) if by_thread else np.int64(f)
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
            virial,
        )


@njit(cache=True, parallel=True, nogil=True)
def fiber_columns(fib_nodes, Z, node_fib, fib_col):
    """``fib_col[f, k]``: which column (0/1) of ``node_fib`` of the node at slot k is f."""
    for f in prange(Z.shape[0]):
        for k in range(Z[f]):
            fib_col[f, k] = 0 if node_fib[fib_nodes[f, k], 0] == f else 1


@njit(cache=True, nogil=True)
def fiber_images(fib_nodes, Z, fimg, fib_col, nimg, changed, every):
    """``nimg[i, c]``: the image of node i along its fiber in column c (``fib_col``,
    current), the sum ``S_k = s_1 + ... + s_k`` of the image vectors of that fiber's
    strands up to its slot k (0 at slot 0). ``X_k = R_i + S_k * L`` is then
    the slot's position unfolded along the fiber (``X_k - X_{k-1} = d_k``, the strand
    vector), so that the fiber's virial is ``-sum_k F_k (x) X_k`` over its slot forces
    (``step.node_step`` with ``press``). For every fiber, or (``every`` False) only those a
    topology pass changed (``changed``): a node's images change only with its fibers.
    ``nimg`` (N, 2, 3) int16 written (a fiber would have to wrap around the box 32767
    times to overflow it; as floats the node pass converts nothing, but its 48 bytes a
    node cost the whole step more in cache than the conversions, measured), the rest
    read. Serial: it runs once per chunk of steps over every fiber (a few tens of
    microseconds at the paper's size) and after each topology pass over the few fibers
    it changed, and as a parallel kernel it cost a first run 1.5 s of compilation.
    Its output does not depend on the order of the fibers."""
    for f in range(Z.shape[0]):
        if not every and not changed[f]:
            continue
        s0 = s1 = s2 = 0
        for k in range(Z[f]):
            if k > 0:
                s0 += fimg[f, k, 0]
                s1 += fimg[f, k, 1]
                s2 += fimg[f, k, 2]
            i = fib_nodes[f, k]
            c = fib_col[f, k]
            nimg[i, c, 0] = s0
            nimg[i, c, 1] = s1
            nimg[i, c, 2] = s2


@njit(cache=True, inline="always")
def node_force(i, fnode):
    """Force (3 components) and stiffness of node i: the sum of its two fibers' parts."""
    return (
        fnode[i, 0, 0] + fnode[i, 1, 0],
        fnode[i, 0, 1] + fnode[i, 1, 1],
        fnode[i, 0, 2] + fnode[i, 1, 2],
        fnode[i, 0, 3] + fnode[i, 1, 3],
    )


@njit(cache=True, parallel=True, nogil=True)
def gather_nodes(node_alive, fnode, F, K):
    """The reference the fused step in kernels/step.py is tested against; not called by the engine.

    Node force and stiffness: the sum of the two fibers' parts (gather), into ``F``
    (N, 3) and ``K`` (N,). ``step.node_step`` does this gather fused with the motion;
    tests/test_engine.py and tests/test_dynamics.py check it, to the bit, against this
    kernel followed by :func:`~fibernet.kernels.motion.move_nodes`.
    """
    for i in prange(node_alive.shape[0]):
        if not node_alive[i]:
            continue
        F[i, 0], F[i, 1], F[i, 2], K[i] = node_force(i, fnode)
