"""The kernel state as three named records, and the named slots of ``meta``.

Kernels take the network, the step scratch and the topology scratch as named tuples
of arrays (numba types a ``collections.namedtuple`` field by field, so ``net.R`` in a
kernel is as fast as an ``R`` argument) instead of one positional argument per array.
The records hold references, not copies: a kernel writing ``net.R[i, 0]`` writes the
:class:`fibernet.network.Network`'s array. Python builds them per call
(``Network.arrays``, ``Workspace.step_scratch``/``topo_scratch``), since capacity
growth between calls replaces arrays.

Records stop at the ``prange`` loops. Inside one, numba (0.68) loses a write
through a record's field (``ws.moved[i] = 1``, also in a helper inlined into the
loop: numba issues #5872, #7135, #10338, open), and every field read or passed on
costs an atomic reference count per iteration (plain array arguments of the loop
cost none; records there made the step 4-6 % slower). So a parallel kernel takes
every array its loop uses out of the records before the loop (``moved =
ws.moved``), and the per-fiber helpers called in the loop (``forces.fiber_forces``,
``sliding.slide_fiber``, ``motion.move_node``, ``search._fiber_hits``) take
arrays one by one. Sequential kernels take the records all the way down.

The classes live here, among the kernel sources, because numba's cache knows a
record by its class name and field types, not its field names: two fields of one
type swapped in a module outside ``kernels/`` (whose sources name the cache
directory, see ``kernels/__init__``) would leave cached code reading the wrong one.
The ``meta`` slot names live here for the same reason (numba freezes globals).

``meta`` (int64, shape (META_SIZE,), read and written by the topology pass) holds
the node-id bookkeeping: ``free_nodes[0:meta[FREE]]`` are dead ids ready for reuse,
ids at or above ``meta[USED]`` (the high-water mark) were never alive, and
``meta[NEXT_TAG]`` is the tag the next new slip-link gets.
"""

from collections import namedtuple

FREE = 0  # number of ids on the free list
USED = 1  # high-water mark: ids >= meta[USED] were never alive
NEXT_TAG = 2  # tag of the next slip-link created
META_SIZE = 3

# ``press`` (float64, shape (PRESS_SIZE,), read and written by ``step.run_steps``): what
# the press carries from step to step, zeroed when a stage begins and saved in
# checkpoints (``sim/press``). Accumulated only while the box deforms (compression).
WORK = 0  # work done by the press on the network since the stage began (k_e r0^2/n0)
RATE = 1  # force mode: the box's Hencky biaxial rate the controller set (k_e/(zeta n0))
STRAIN = 2  # force mode: Hencky biaxial strain ln(L_x/L_x0) since the stage began
CTL_SUM = 3  # force mode: sum of the per-step sigma_c over the open controller interval
CTL_N = 4  # force mode: steps in that sum
CTL_MEAN = 5  # force mode: the mean sigma_c of the last closed interval (what it acted on)
SMP_SUM = 6  # sum of the per-step sigma_c since the last sample (reset by the engine)
SMP_N = 7  # steps in that sum
PRESS_SIZE = 8

# ``drive`` (float64, shape (DRIVE_SIZE,), read by ``step.run_steps``): how the box moves
# in the steps of one call, made by the engine from the stage and the config.
MODE = 0  # one of the modes below
D_RATE = 1  # rate mode: the Hencky biaxial rate; force mode: the fastest allowed |rate|
D_SPEED = 2  # speed mode: the closing speed (r0 per time unit)
D_SIGMA = 3  # force mode: the target compressive stress sigma (k_e/(n0 r0))
D_RAMP = 4  # force mode: time of the linear ramp of the target from 0 to sigma
D_GAIN = 5  # force mode: controller gain, rate per relative stress error (k_e/(zeta n0))
D_EVERY = 6  # force mode: controller interval in steps
D_Z_FINAL = 7  # force mode: L_z at d_final, where the stage ends exactly
D_EPS_FINAL = 8  # force mode: the strain there, ln(L_z0/L_z_final)/2
D_Z_STOP = 9  # force mode: the loop returns STOPPED once L_z <= this (snapshot or end)
DRIVE_SIZE = 10
FIXED = 0  # box fixed (relaxation, hold): no virial, no work
BY_RATE = 1  # compress.mode = "rate"
BY_SPEED = 2  # compress.mode = "speed"
BY_FORCE = 3  # compress.mode = "force"

NetArrays = namedtuple(
    "NetArrays",
    [
        "R",  # (N, 3) float64, node positions, unwrapped (r0)
        "node_alive",  # (N,) bool
        "node_fib",  # (N, 2) int32, the node's two fibers (-1: dead)
        "node_slot",  # (N, 2) int32, its slot on each
        "node_tag",  # (N,) int64, the slip-link's name for the whole run
        "free_nodes",  # (N,) int32, free list: rows 0:meta[FREE]
        "meta",  # (META_SIZE,) int64, see the module doc
        "fib_nodes",  # (F, zc) int32, slip-links along each fiber
        "Z",  # (F,) int32, slip-links per fiber
        "fn",  # (F, zc + 1) float64, fiber fractions (ends, strands) (n0)
        "fimg",  # (F, zc + 1, 3) int32, strand image vectors (kernels/geometry.py)
        "edges",  # (3,) float64, box edges (r0)
    ],
)
NetArrays.__doc__ = "The arrays of a Network (``Network.arrays()``), as the kernels see them."

StepScratch = namedtuple(
    "StepScratch",
    [
        "fib_col",  # (F, zc) int8, column of node_fib that is fiber f at slot k
        "fnode",  # (N, 2, 4) float64, force (3) and stiffness of each node from each fiber
        "mu",  # (rows, zc + 1) float64, chemical potentials: per fiber, or per thread
        "dmu",  # (rows, zc + 1) float64, their n-derivatives, rows as mu
        "delta",  # (rows, zc) float64, sliding transfers, rows as mu
        "e_fib",  # (F, 2) float64, stretch and bend energy per fiber
        "vir_fib",  # (F, 3, 3) float64, virial per fiber
        "nimg",  # (N, 2, 3) int16, press: image of each node along each of its fibers
        "w_node",  # (N,) float64, press: each node's part of the biaxial virial
        "slide_count",  # (F,) int64, slip-links of the fiber that slid this step
        "moved",  # (N,) int8, 1 where the node yielded this step
    ],
)
StepScratch.__doc__ = (
    "Scratch of forces, sliding and motion (``Workspace.step_scratch``); "
    "mu, dmu and delta have one row per fiber or one per thread."
)

TopoScratch = namedtuple(
    "TopoScratch",
    [
        "changed",  # (F,) bool, fiber changed in this pass
        "counters",  # (topology.N_COUNTERS,) int64, events since the last sample
        "q_f",  # (2F,) int32, probe -> fiber
        "q_P",  # (2F, 3) float64, probe positions (unwrapped)
        "q_w",  # (2F, 4) float64, probes wrapped and sorted by cell: position, fiber
        "q_order",  # (2F,) int64, probe id of each sorted row
        "q_of",  # (F, 2) int64, probe of each fiber end (-1: none, -2: no direction)
        "hit_i",  # (F, rows, 5) int32, hits per fiber: (probe, strand, image k of the probe)
        "hit_x",  # (F, rows, 2) float64, hits per fiber: (tau, distance)
        "hit_n",  # (F,) int64, hits per fiber (more than rows: counted, not stored)
    ],
)
TopoScratch.__doc__ = (
    "Scratch and event counters of the topology pass (``Workspace.topo_scratch``)."
)
