"""The kernels' scratch arrays, sized to the network's capacities: :class:`Workspace`.

The engine keeps one per simulation and grows it with the network; the kernels take
its arrays as the records of :mod:`~fibernet.kernels.state` that
:meth:`Workspace.step_scratch` and :meth:`Workspace.topo_scratch` build. Checkpoints
save its arrays by name, those listed in :data:`fibernet.checkpoint.WORKSPACE_FIELDS`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba
import numpy as np

from .search import HIT_FLOATS, HIT_INTS
from .state import StepScratch, TopoScratch

if TYPE_CHECKING:
    from ..network import Network

# contact-search hits stored per fiber; a fiber with more is searched again (in
# parallel). 16 rows (36 B each) hold 99.6 % of the fibers on the paper system at
# ~55 B per strand; rows grown to the largest count would cost ~220 B per strand.
HIT_ROWS = 16


# Workspace arrays made only when asked for: name -> shape from (fibers, slots, nodes)
_ON_DEMAND = {
    "mu": lambda nf, zc, nc: (nf, zc + 1),
    "dmu": lambda nf, zc, nc: (nf, zc + 1),
    "delta": lambda nf, zc, nc: (nf, zc),
    "Fn": lambda nf, zc, nc: (nc, 3),
    "Kn": lambda nf, zc, nc: (nc,),
}


class Workspace:
    """Scratch arrays of the kernels, sized to the network's capacities.

    Kept as plain attributes (checkpoints save them by name); the kernels take them
    as the records :meth:`step_scratch` and :meth:`topo_scratch` build.
    """

    def __init__(self, net: Network):
        self.fit(net)

    def fit(self, net: Network) -> None:
        nf, zc, nc = net.n_fibers, net.z_capacity, net.node_capacity
        self.fib_col = np.zeros((nf, zc), np.int8)
        self.fnode = np.zeros((nc, 2, 4))
        self.e_fib = np.zeros((nf, 2))
        self.vir_fib = np.zeros((nf, 3, 3))
        self.slide_count = np.zeros(nf, np.int64)
        # mu, dmu and the sliding scratch live one row per thread in the step loop;
        # kept in a tuple, not as arrays, so checkpoints (which save the workspace's
        # arrays) do not depend on the thread count
        nt = numba.config.NUMBA_NUM_THREADS
        self.thread_rows = (np.zeros((nt, zc + 1)), np.zeros((nt, zc + 1)), np.zeros((nt, zc)))
        self._on_demand = {}
        self.moved = np.zeros(nc, np.int8)
        # the press's virial (step.node_step with press): each node's images along its two
        # fibers (forces.fiber_images; made afresh by every step loop that presses, kept
        # up to date by it after each topology pass) and each node's part, summed within
        # its step; neither saved
        self.nimg = np.zeros((nc, 2, 3), np.int16)
        self.w_node = np.zeros(nc)
        self.changed = np.zeros(nf, np.bool_)
        self.shape = (nf, zc, nc)
        # contact search: two probes per fiber at most, and hit rows per fiber
        self.q_f = np.zeros(2 * nf, np.int32)
        self.q_P = np.zeros((2 * nf, 3))
        self.q_w = np.zeros((2 * nf, 4))
        self.q_order = np.zeros(2 * nf, np.int64)
        self.q_of = np.zeros((nf, 2), np.int64)
        self.hit_n = np.zeros(nf, np.int64)
        self.hit_i = np.zeros((nf, HIT_ROWS, HIT_INTS), np.int32)
        self.hit_x = np.zeros((nf, HIT_ROWS, HIT_FLOATS))

    def __getattr__(self, name):
        # arrays the step loop never holds (it keeps mu in per-thread rows and gathers
        # node forces on the fly): for diagnostics and tests (compute_forces, slide,
        # gather_nodes), made on first use and kept in a dict, outside the checkpoints
        shape = _ON_DEMAND.get(name)
        made = self.__dict__.get("_on_demand")
        if shape is None or made is None:
            raise AttributeError(name)
        if name not in made:
            made[name] = np.zeros(shape(*self.shape))
        return made[name]

    def step_scratch(self, by_thread: bool = True) -> StepScratch:
        """Force, sliding and motion scratch as the kernels take it: mu, dmu and the
        sliding scratch one row per thread (the step loop, ``compute_forces(...,
        by_thread=True)``), or one row per fiber, kept (``by_thread=False``)."""
        rows = self.thread_rows if by_thread else (self.mu, self.dmu, self.delta)
        return StepScratch(
            fib_col=self.fib_col,
            fnode=self.fnode,
            mu=rows[0],
            dmu=rows[1],
            delta=rows[2],
            e_fib=self.e_fib,
            vir_fib=self.vir_fib,
            nimg=self.nimg,
            w_node=self.w_node,
            slide_count=self.slide_count,
            moved=self.moved,
        )

    def topo_scratch(self, counters: np.ndarray) -> TopoScratch:
        """The topology pass's scratch, adding its events to ``counters``."""
        return TopoScratch(
            changed=self.changed,
            counters=counters,
            q_f=self.q_f,
            q_P=self.q_P,
            q_w=self.q_w,
            q_order=self.q_order,
            q_of=self.q_of,
            hit_i=self.hit_i,
            hit_x=self.hit_x,
            hit_n=self.hit_n,
        )
