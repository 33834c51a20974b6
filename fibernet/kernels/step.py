"""The time-step loop: Python, calling the compiled passes.

One step (docs/model.md): [topology pass when due] -> forces and chemical potentials ->
yield-gated sliding -> yield-gated node motion plus the affine box deformation.
:func:`run_steps` runs ``nsteps`` steps and returns to the engine only for sampling,
output and capacity growth (and, in force mode, where the gap reaches a snapshot or the
end). The box's motion in every press mode, the press's work and the force mode's
controller (:func:`press_rate`) are here.

The loop itself is Python, not compiled: each step costs three calls into compiled
code (fiber pass, node pass, the press's sum), about 20 us in all (5 us a call, most of
it numba unboxing the records), against 0.35 ms a step on the quickstart and 2 ms on
the paper system. Compiled, the loop made numba link and optimise every kernel it calls
into one module a second time: 4.3 s of a first run's compilation, after everything
else (docs/performance.md). Its arithmetic (the box, the press's work, the controller)
is the same to the bit as the compiled loop's was: ``math.exp``/``log``/``sqrt`` are
the C library's, which is what numba's ``np.exp`` on a float calls, and Python's float
operations are the same IEEE operations in the same order (whole outputs of runs in
every press mode compared with the compiled loop's, docs/performance.md).

Two fused passes do the work of four kernels: :func:`fiber_step` (forces, then that
fiber's sliding) and :func:`node_step` (force gather, then motion, and while the
press moves each node's part of the press's virial). They are tested,
to the bit, against the separate kernels called one by one (tests/test_engine.py,
tests/test_dynamics.py): ``forces.compute_forces`` then ``sliding.slide``, and
``forces.gather_nodes`` then ``motion.move_nodes``. Of these the engine calls only
``compute_forces`` (for samples, with the virial); ``slide``, ``gather_nodes`` and
``move_nodes`` are kept as the reference implementations.
"""

import math

import numpy as np
from numba import get_thread_id, njit, prange

from .forces import fiber_columns, fiber_forces, fiber_images, node_force
from .motion import move_node
from .params import RENUMBER_EVERY as P_RENUMBER_EVERY
from .sliding import slide_fiber
from .state import (
    BY_FORCE,
    BY_SPEED,
    CTL_MEAN,
    CTL_N,
    CTL_SUM,
    D_EPS_FINAL,
    D_EVERY,
    D_GAIN,
    D_RAMP,
    D_RATE,
    D_SIGMA,
    D_SPEED,
    D_Z_FINAL,
    D_Z_STOP,
    FIXED,
    FREE,
    MODE,
    RATE,
    SMP_N,
    SMP_SUM,
    STRAIN,
    USED,
    WORK,
)
from .topology import renumber, topology_pass

OK = 0
NEED_CAPACITY = 1
STOPPED = 2  # force mode: L_z reached drive[D_Z_STOP] (a snapshot's gap, or d_final)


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
def node_step(net, ws, p, dt, aff, press):
    """Gather each node's force and move it, in one pass over the node ids below the
    high-water mark ``net.meta[USED]`` (ids above it were never alive).

    ``aff`` (3,): diag(exp(kappa dt)). Writes ``net.R`` and ``ws.moved``, reads
    ``ws.fnode``. Equal, to the bit, to ``gather_nodes`` followed by ``move_nodes``.

    ``press`` (while the press moves) also writes each node's part of the biaxial
    virial,

    ``w_node[i] = -sum_c F_c . diag(1, 1, -2) (R_i + nimg[i, c] * L)``

    over the slot forces ``F_c = fnode[i, c]`` of its two fibers and its positions
    unfolded along them (``forces.fiber_images``, read from ``ws.nimg``), at the state
    the step starts from (before the move). Summed over the nodes this is
    ``sum_fibers -sum_k F_k (x) X_k`` contracted with diag(1, 1, -2), i.e.
    ``V sigma : diag(1, 1, -2) = 2 V sigma_c`` (the fiber pass's virial to round-off,
    tests/test_press_work.py): the press's power per unit Hencky biaxial rate. Here and
    not in the fiber pass, whose hot loop it slowed by 5-17 % in every form tried (the
    whole virial in registers, its image part at the strands across the boundary, at
    the slots' stores); here it costs about 3 % of the step (docs/performance.md,
    ``pressing``). One kernel for both, not two: the flag's branch costs nothing
    measurable and a second parallel kernel costs a first run 1-2 s of compilation.
    The motion is the same, to the bit, with and without ``press``.
    """
    R = net.R
    node_alive = net.node_alive
    edges = net.edges
    fnode = ws.fnode
    nimg = ws.nimg
    w_node = ws.w_node
    moved = ws.moved
    L0 = edges[0]
    L1 = edges[1]
    L2 = edges[2]
    for i in prange(net.meta[USED]):
        if not node_alive[i]:
            moved[i] = 0
            if press:
                w_node[i] = 0.0
            continue
        F0, F1, F2, K = node_force(i, fnode)
        if press:
            # F . R plus the images' part, sum_c F_c . (S_c L), per axis
            wx = F0 * R[i, 0] + L0 * (
                fnode[i, 0, 0] * nimg[i, 0, 0] + fnode[i, 1, 0] * nimg[i, 1, 0]
            )
            wy = F1 * R[i, 1] + L1 * (
                fnode[i, 0, 1] * nimg[i, 0, 1] + fnode[i, 1, 1] * nimg[i, 1, 1]
            )
            wz = F2 * R[i, 2] + L2 * (
                fnode[i, 0, 2] * nimg[i, 0, 2] + fnode[i, 1, 2] * nimg[i, 1, 2]
            )
            w_node[i] = 2.0 * wz - (wx + wy)
        moved[i] = 1 if move_node(i, R, F0, F1, F2, K, p, dt, aff) else 0


@njit(cache=True, nogil=True)
def _total(w, n):
    """sum(w[:n]) in a fixed order whatever the thread count: four running sums over
    interleaved elements (one would wait on each addition), then added in pairs."""
    s0 = s1 = s2 = s3 = 0.0
    m = n - n % 4
    for i in range(0, m, 4):
        s0 += w[i]
        s1 += w[i + 1]
        s2 += w[i + 2]
        s3 += w[i + 3]
    for i in range(m, n):
        s0 += w[i]
    return (s0 + s1) + (s2 + s3)


def _box_at_gap(edges, edges0, z):
    """The box at gap L_z = z, the volume of ``edges0`` kept: L_x = L_x0 sqrt(L_z0/z)."""
    edges[2] = z
    edges[0] = edges0[0] * math.sqrt(edges0[2] / edges[2])
    edges[1] = edges0[1] * math.sqrt(edges0[2] / edges[2])


def press_target(t, drive):
    """The force mode's target compressive stress at stage time t: sigma t / ramp
    during the ramp, sigma after it (``drive``: :mod:`~fibernet.kernels.state`'s slots)."""
    sigma = drive[D_SIGMA]
    ramp = drive[D_RAMP]
    if ramp > 0.0 and t < ramp:
        return sigma * t / ramp
    return sigma


def press_rate(sigma_c, t, drive):
    """The force mode's controller: the box's Hencky biaxial rate for the next interval,

    ``rate = gain (target(t) - sigma_c) / sigma``, clamped to ``[-cap, cap]``

    (proportional on the stress error relative to the final target sigma; ``sigma_c``
    the mean over the interval just closed, ``cap`` = ``compress.rate``). Positive
    closes the gap; negative opens it (the press backs off an overshoot)."""
    r = drive[D_GAIN] * (press_target(t, drive) - sigma_c) / drive[D_SIGMA]
    cap = drive[D_RATE]
    if r > cap:
        return cap
    if r < -cap:
        return -cap
    return r


def run_steps(net, ws, topo, p, press, drive, edges0, dt, tau0, step0, nsteps, topology_every):
    """Advance up to ``nsteps`` steps of size dt; returns ``(steps_done, status)``.

    ``net`` (:class:`~fibernet.kernels.state.NetArrays`), ``ws``
    (:class:`~fibernet.kernels.state.StepScratch`, mu/dmu/delta one row per thread)
    and ``topo`` (:class:`~fibernet.kernels.state.TopoScratch`) are read and written;
    ``p`` is :mod:`~fibernet.kernels.params`' array. ``drive`` (read) says how the box
    moves and ``press`` (read and written) is what the press carries from step to step
    (both: slots named in :mod:`~fibernet.kernels.state`). ``tau = tau0 + steps * dt``
    is the time since the stage began:

    * ``FIXED`` (relaxation, hold) and ``BY_RATE``: ``edges0 * exp(kappa tau)``,
      ``kappa = rate * (1, 1, -2)`` (rate 0 when fixed);
    * ``BY_SPEED`` (the mold closing at constant speed): ``L_z = L_z0 - speed tau`` and
      ``L_x = L_x0 sqrt(L_z0 / L_z)`` (likewise y), the affine map of each step being
      the ratio of the box after it to the box before it;
    * ``BY_FORCE``: the rate ``press[RATE]`` set by :func:`press_rate` every
      ``drive[D_EVERY]`` steps from the mean sigma_c of those steps; the strain
      ``press[STRAIN]`` grows by rate dt per step (never below 0) and the box is
      ``L_x = L_x0 exp(strain)``, ``L_z = L_z0 exp(-2 strain)``; the step that would
      pass ``drive[D_Z_FINAL]`` ends exactly there. Status STOPPED: L_z reached
      ``drive[D_Z_STOP]``.

    While the box moves, the node pass writes the press's virial and each step adds
    the press's work on the network, ``press[WORK] += eps * sum_i w_node[i]`` (eps = ln
    of the step's transverse affine factor; the sum is V sigma : diag(1, 1, -2) =
    2 V sigma_c at the state the step starts from), and sigma_c to
    ``press[SMP_SUM]``/``press[SMP_N]``. ``step0`` is the
    global step count, which times the topology passes (every ``topology_every``
    steps) and the renumberings of the node ids in fiber order (every
    ``p[RENUMBER_EVERY]`` steps, 0 never: :func:`~fibernet.kernels.topology.renumber`).
    Status NEED_CAPACITY means the next topology pass might need more node
    ids or fiber slots than allocated: grow and call again from the returned step.
    """
    Z = net.Z
    meta = net.meta
    edges = net.edges
    w_node = ws.w_node
    nf = Z.shape[0]
    cap = net.R.shape[0]
    zcap = net.fib_nodes.shape[1]
    mode = int(drive[MODE])
    rate = drive[D_RATE] if mode != BY_SPEED and mode != BY_FORCE else 0.0
    speed = drive[D_SPEED] if mode == BY_SPEED else 0.0
    aff = np.empty(3)
    aff[0] = math.exp(rate * dt)
    aff[1] = aff[0]
    aff[2] = math.exp(-2.0 * rate * dt)
    eps = rate * dt  # Hencky biaxial strain of one step
    # the state may come from Python (build, restore, growth): columns (and, while
    # pressing, the nodes' images along their fibers) afresh
    fiber_columns(net.fib_nodes, Z, net.node_fib, ws.fib_col)
    pressing = mode != FIXED
    renumber_every = int(p[P_RENUMBER_EVERY])
    if pressing:
        fiber_images(net.fib_nodes, Z, net.fimg, ws.fib_col, ws.nimg, topo.changed, True)
    for s in range(nsteps):
        last = False
        if mode == BY_SPEED:
            za = edges0[2] - speed * (tau0 + s * dt)
            zb = edges0[2] - speed * (tau0 + (s + 1) * dt)
            aff[2] = zb / za
            aff[0] = math.sqrt(za / zb)
            aff[1] = aff[0]
            eps = 0.5 * math.log(za / zb)
        elif mode == BY_FORCE:
            strain = press[STRAIN]
            eps = press[RATE] * dt
            if strain + eps < 0.0:
                eps = -strain  # the press does not open past where the stage began
            if edges0[2] * math.exp(-2.0 * (strain + eps)) <= drive[D_Z_FINAL]:
                last = True
                eps = drive[D_EPS_FINAL] - strain
            aff[0] = math.exp(eps)
            aff[1] = aff[0]
            aff[2] = math.exp(-2.0 * eps)
        if (step0 + s) % topology_every == 0:
            zmax = int(Z.max()) if nf else 0
            # each fiber changes at most once per pass: one more slot, at most nf new ids
            if zmax + 1 > zcap or meta[FREE] + cap - meta[USED] < nf:
                return s, NEED_CAPACITY
            topology_pass(net, p, topo)
            fiber_columns(net.fib_nodes, Z, net.node_fib, ws.fib_col)
            if pressing:  # the fibers the pass changed (topo.changed)
                fiber_images(net.fib_nodes, Z, net.fimg, ws.fib_col, ws.nimg, topo.changed, False)
        if renumber_every > 0 and (step0 + s) % renumber_every == 0:
            # ids back in fiber order (numerics.renumber_every), at fixed global steps:
            # where chunks end, checkpoints and thread counts change nothing
            renumber(net)
            fiber_columns(net.fib_nodes, Z, net.node_fib, ws.fib_col)
            if pressing:
                fiber_images(net.fib_nodes, Z, net.fimg, ws.fib_col, ws.nimg, topo.changed, True)
        fiber_step(net, p, dt, ws)
        sig = 0.0
        if pressing:
            volume = edges[0] * edges[1] * edges[2]
            node_step(net, ws, p, dt, aff, pressing)
            w = _total(w_node, meta[USED])
            sig = 0.5 * w / volume
            press[WORK] += eps * w
            press[SMP_SUM] += sig
            press[SMP_N] += 1.0
        else:
            node_step(net, ws, p, dt, aff, pressing)
        tau = tau0 + (s + 1) * dt
        if mode == BY_SPEED:
            _box_at_gap(edges, edges0, edges0[2] - speed * tau)
        elif mode == BY_FORCE:
            if last:
                press[STRAIN] = drive[D_EPS_FINAL]
                _box_at_gap(edges, edges0, drive[D_Z_FINAL])
            else:
                press[STRAIN] += eps
                edges[0] = edges0[0] * math.exp(press[STRAIN])
                edges[1] = edges0[1] * math.exp(press[STRAIN])
                edges[2] = edges0[2] * math.exp(-2.0 * press[STRAIN])
            press[CTL_SUM] += sig
            press[CTL_N] += 1.0
            if press[CTL_N] >= drive[D_EVERY]:
                mean = press[CTL_SUM] / press[CTL_N]
                press[CTL_MEAN] = mean
                press[CTL_SUM] = 0.0
                press[CTL_N] = 0.0
                press[RATE] = press_rate(mean, tau, drive)
            if edges[2] <= drive[D_Z_STOP]:
                return s + 1, STOPPED
        else:
            edges[0] = edges0[0] * math.exp(rate * tau)
            edges[1] = edges0[1] * math.exp(rate * tau)
            edges[2] = edges0[2] * math.exp(-2.0 * rate * tau)
    return nsteps, OK
