"""The slip-link network as a structure of flat arrays.

Nodes (slip-links) ``i``:
    ``R[i]`` position (unwrapped; the box is ``[0, L)^3`` at build time),
    ``node_alive[i]``, ``node_fib[i] = (f, g)`` its two distinct fibers and
    ``node_slot[i]`` its slot on each. Dead ids sit on the free list
    ``free_nodes[0:meta[FREE]]``; ``meta[USED]`` is the high-water mark of ids ever
    used. Ids are reused; ``node_tag[i]`` names the slip-link for the whole run (tags
    are handed out in creation order, the next one is ``meta[NEXT_TAG]``), which is
    what the output calls a slip-link's id. (The names of ``meta``'s slots are
    :mod:`fibernet.kernels.state`'s.)
Fibers ``f``:
    ``Z[f]`` slip-links at ``fib_nodes[f, 0:Z]`` in order along the fiber;
    ``fn[f, 0:Z+1]`` fiber fractions (0 = left dangling end, 1..Z-1 strands,
    Z = right dangling end), summing to the fiber's length ``n_t[f]`` (n0) at all
    times; ``fimg[f, j]`` the strand's integer
    image vector: true strand vector ``R[b] - R[a] + fimg * edges``
    (:mod:`fibernet.kernels.geometry`).

Capacity grows in Python between kernel calls (amortised doubling), never inside a kernel.
Kernels see the arrays as one record, :meth:`Network.arrays`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels.geometry import images_of, strand_vectors
from .kernels.state import FREE, META_SIZE, NEXT_TAG, USED, NetArrays


class InvariantError(RuntimeError):
    """A network invariant is broken (a bug, never a user error)."""


@dataclass
class Network:
    R: np.ndarray
    node_alive: np.ndarray
    node_fib: np.ndarray
    node_slot: np.ndarray
    node_tag: np.ndarray
    free_nodes: np.ndarray
    meta: np.ndarray
    fib_nodes: np.ndarray
    Z: np.ndarray
    fn: np.ndarray
    fimg: np.ndarray
    edges: np.ndarray
    n_t: np.ndarray  # (F,) each fiber's length in n0: the sum of its fractions

    def __post_init__(self):
        # one length for every fiber in checkpoints written before lengths could differ
        self.n_t = np.broadcast_to(np.asarray(self.n_t, np.float64), self.Z.shape).copy()

    # ---- construction -------------------------------------------------------
    @classmethod
    def empty(cls, n_fibers: int, node_capacity: int, z_capacity: int, edges, n_t) -> Network:
        """A network of ``n_fibers`` free fibers (no slip-link) of length ``n_t`` (n0:
        one value for all, or one per fiber)."""
        nc = max(int(node_capacity), 1)
        zc = max(int(z_capacity), 2)
        fn = np.zeros((n_fibers, zc + 1))
        fn[:, 0] = n_t
        return cls(
            R=np.zeros((nc, 3)),
            node_alive=np.zeros(nc, np.bool_),
            node_fib=np.full((nc, 2), -1, np.int32),
            node_slot=np.full((nc, 2), -1, np.int32),
            node_tag=np.full(nc, -1, np.int64),
            free_nodes=np.zeros(nc, np.int32),
            meta=np.zeros(META_SIZE, np.int64),
            fib_nodes=np.full((n_fibers, zc), -1, np.int32),
            Z=np.zeros(n_fibers, np.int32),
            fn=fn,
            fimg=np.zeros((n_fibers, zc + 1, 3), np.int32),
            edges=np.asarray(edges, np.float64).copy(),
            n_t=np.broadcast_to(np.asarray(n_t, np.float64), (n_fibers,)).copy(),
        )

    @classmethod
    def from_fibers(cls, fibers, R, fn, edges, n_t=None, fimg=None, spare: int = 8) -> Network:
        """Network from explicit fibers (small exact cases, tests, restarts).

        ``fibers[f]`` lists node ids along fiber f; ``fn[f]`` its Z+1 fiber fractions
        (ends included); ``fimg[f]`` optional (Z+1, 3) image vectors (default: the
        minimum image of each strand in the current positions, ``images_of(0, ...)``).
        """
        R = np.asarray(R, np.float64)
        edges = np.asarray(edges, np.float64)
        n_nodes = R.shape[0]
        n_t = np.array([float(np.sum(x)) for x in fn]) if n_t is None else n_t
        zc = max(len(f) for f in fibers) + 2
        net = cls.empty(len(fibers), n_nodes + spare, zc, edges, n_t)
        net.R[:n_nodes] = R
        net.meta[USED] = n_nodes
        seen = np.zeros(n_nodes, np.int64)
        for f, nodes in enumerate(fibers):
            z = len(nodes)
            if len(fn[f]) != z + 1:
                raise ValueError(f"fiber {f}: {z} nodes need {z + 1} fiber fractions")
            net.Z[f] = z
            net.fib_nodes[f, :z] = nodes
            net.fn[f, : z + 1] = fn[f]
            for k, i in enumerate(nodes):
                col = seen[i]
                if col > 1:
                    raise ValueError(f"node {i} is on more than two fibers")
                net.node_fib[i, col] = f
                net.node_slot[i, col] = k
                seen[i] += 1
            for j in range(1, z):
                if fimg is not None:
                    net.fimg[f, j] = fimg[f][j]
                else:
                    img = images_of(0.0, R[nodes[j - 1]], R[nodes[j]], edges)
                    net.fimg[f, j] = img.astype(np.int32)
        net.node_alive[:n_nodes] = seen == 2
        net.node_tag[:n_nodes] = np.arange(n_nodes)
        net.meta[NEXT_TAG] = n_nodes
        dead = np.nonzero(seen[:n_nodes] == 0)[0]
        net.free_nodes[: dead.size] = dead
        net.meta[FREE] = dead.size
        return net

    # ---- sizes ----------------------------------------------------------------
    @property
    def n_fibers(self) -> int:
        return self.Z.shape[0]

    @property
    def node_capacity(self) -> int:
        return self.R.shape[0]

    @property
    def z_capacity(self) -> int:
        return self.fib_nodes.shape[1]

    @property
    def n_nodes(self) -> int:
        return int(np.count_nonzero(self.node_alive))

    @property
    def spare_nodes(self) -> int:
        """Node ids available without growth: free list plus never-used ids."""
        return int(self.meta[FREE] + self.node_capacity - self.meta[USED])

    # ---- capacity growth --------------------------------------------------------
    def reserve(self, spare_nodes: int, z_headroom: int) -> bool:
        """Grow so that ``spare_nodes`` ids are free and every fiber can gain
        ``z_headroom`` slots. Returns True if any array was reallocated."""
        grown = False
        if self.spare_nodes < spare_nodes:
            need = self.node_capacity + spare_nodes - self.spare_nodes
            # grow by a quarter: per node id the run holds ~140 B (network and workspace)
            new = max(need, int(1.25 * self.node_capacity) + 1)
            old = self.node_capacity
            self.R = _grow(self.R, new, 0.0)
            self.node_alive = _grow(self.node_alive, new, False)
            self.node_fib = _grow(self.node_fib, new, -1)
            self.node_slot = _grow(self.node_slot, new, -1)
            self.node_tag = _grow(self.node_tag, new, -1)
            self.free_nodes = _grow(self.free_nodes, new, 0)
            assert self.node_capacity == new > old
            grown = True
        zmax = int(self.Z.max()) if self.n_fibers else 0
        if zmax + z_headroom > self.z_capacity:
            # rows are padded to the longest fiber: grow gently, the padding is memory
            new = max(zmax + z_headroom, int(1.25 * self.z_capacity) + 1)
            nf = self.n_fibers
            fib_nodes = np.full((nf, new), -1, np.int32)
            fib_nodes[:, : self.z_capacity] = self.fib_nodes
            fn = np.zeros((nf, new + 1))
            fn[:, : self.z_capacity + 1] = self.fn
            fimg = np.zeros((nf, new + 1, 3), np.int32)
            fimg[:, : self.z_capacity + 1] = self.fimg
            self.fib_nodes, self.fn, self.fimg = fib_nodes, fn, fimg
            grown = True
        return grown

    # ---- derived views -----------------------------------------------------------
    def fiber_n_sum(self) -> np.ndarray:
        """Sum of n over each fiber (strands and both ends), shape (F,); equals n_t."""
        mask = np.arange(self.z_capacity + 1)[None, :] <= self.Z[:, None]
        return np.where(mask, self.fn, 0.0).sum(axis=1)

    def strands(self):
        """All strands as flat arrays: (node_a, node_b, n, fiber, image, entry index)."""
        zc = self.z_capacity
        j = np.arange(1, zc)[None, :]
        mask = j < self.Z[:, None]
        f_idx, j_idx = np.nonzero(mask)
        j_idx = j_idx + 1
        a = self.fib_nodes[f_idx, j_idx - 1]
        b = self.fib_nodes[f_idx, j_idx]
        return a, b, self.fn[f_idx, j_idx], f_idx, self.fimg[f_idx, j_idx], j_idx

    def strand_vectors(self) -> np.ndarray:
        a, b, _, _, img, _ = self.strands()
        return strand_vectors(self.R[a], self.R[b], img, self.edges)

    def arrays(self) -> NetArrays:
        """The arrays as the kernels take them (references, not copies; build anew
        after :meth:`reserve`, which may replace them)."""
        return NetArrays(*(getattr(self, name) for name in NetArrays._fields))

    def end_n(self) -> np.ndarray:
        """Dangling-end n, shape (F, 2): left and right. A fiber with no slip-link
        (Z = 0) is one free piece: (n_t[f], 0)."""
        right = np.where(self.Z > 0, self.fn[np.arange(self.n_fibers), self.Z], 0.0)
        return np.stack([self.fn[:, 0], right], axis=1)

    def copy(self) -> Network:
        return Network(
            **{k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}
        )

    # ---- invariants ------------------------------------------------------------------
    def check(self, n_min: float = 0.0, rtol: float = 1e-9) -> None:
        """Raise :class:`InvariantError` if any structural invariant is broken.

        - each live node joins two distinct fibers, and sits on each at the slot it records;
        - every slot of every fiber holds a live node, each node exactly once per fiber;
        - sum(n) per fiber equals n_t (to ``rtol``) and every n >= n_min (minus round-off);
        - dead nodes are on the free list exactly once; positions and n are finite;
        - live nodes carry distinct tags below the next tag ``meta[NEXT_TAG]``;
        - dangling ends carry a zero image vector.
        """
        nf = self.n_fibers
        alive = np.nonzero(self.node_alive)[0]
        if np.any(alive >= self.meta[USED]):
            raise InvariantError("live node id above the high-water mark")
        fib = self.node_fib[alive]
        slot = self.node_slot[alive]
        if np.any(fib < 0) or np.any(fib >= nf):
            raise InvariantError("live node with an invalid fiber")
        if np.any(fib[:, 0] == fib[:, 1]):
            raise InvariantError("slip-link joins a fiber to itself")
        for c in range(2):
            f, s = fib[:, c], slot[:, c]
            if np.any(s < 0) or np.any(s >= self.Z[f]):
                raise InvariantError("node slot outside its fiber")
            if np.any(self.fib_nodes[f, s] != alive):
                raise InvariantError("fiber slot does not hold the node that records it")
        total_slots = int(self.Z.sum())
        if total_slots != 2 * alive.size:
            raise InvariantError(
                f"{total_slots} fiber slots for {alive.size} nodes (expected 2 per node)"
            )
        zc = self.z_capacity
        used = np.arange(zc)[None, :] < self.Z[:, None]
        ids = self.fib_nodes[used]
        if np.any(ids < 0) or not np.all(self.node_alive[ids]):
            raise InvariantError("fiber slot holds a dead node")
        s = self.fiber_n_sum()
        if not np.allclose(
            s, self.n_t, rtol=rtol, atol=rtol * float(np.max(self.n_t, initial=1.0))
        ):
            worst = np.max(np.abs(s - self.n_t))
            raise InvariantError(f"sum of n per fiber differs from its n_t by {worst:.3e}")
        entries = np.arange(zc + 1)[None, :] <= self.Z[:, None]
        vals = self.fn[entries]
        if not np.all(np.isfinite(vals)):
            raise InvariantError("non-finite fiber fraction")
        if vals.size and vals.min() < n_min - 1e-9 * float(np.max(self.n_t, initial=1.0)):
            raise InvariantError(f"fiber fraction {vals.min():.3e} below n_min {n_min}")
        if not np.all(np.isfinite(self.R[alive])):
            raise InvariantError("non-finite node position")
        if np.any(self.fimg[:, 0]) or np.any(self.fimg[np.arange(nf), self.Z]):
            raise InvariantError("dangling end with a non-zero image vector")
        tags = self.node_tag[alive]
        if (
            np.any(tags < 0)
            or np.any(tags >= self.meta[NEXT_TAG])
            or np.unique(tags).size != tags.size
        ):
            raise InvariantError("live slip-links without distinct tags below the next tag")
        dead = np.setdiff1d(np.arange(self.meta[USED]), alive)
        free = self.free_nodes[: self.meta[FREE]]
        if free.size != np.unique(free).size or not np.array_equal(np.sort(free), dead):
            raise InvariantError("free list does not match the dead node ids")


def _grow(a: np.ndarray, n: int, fill) -> np.ndarray:
    out = np.full((n,) + a.shape[1:], fill, dtype=a.dtype)
    out[: a.shape[0]] = a
    return out
