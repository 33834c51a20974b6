r"""The initial random network: straight rods, contacts at their closest approaches.

``F = rho_s V n0 / n_t`` rods of contour ``n_t r0/n0``, centres uniform in the box,
directions isotropic (seeded). A contact (slip-link) sits midway between two rods
at their closest approach. The paper's strand density fixes the contact count:
strands per fiber are ``Z + 1`` (dangling ends counted), so
``<n> = n0`` needs ``N_c = F (n_t/n0 - 1) / 2`` contacts.

Instead of tuning a contact distance D_c and re-tuning after dropping contacts
closer than ``n_min`` in arc length (the model notes, shared/MODEL.md in the steering repository: one re-tune is not enough), the pairs
are taken in order of increasing distance and each is kept unless it lies within
``n_min`` (arc) of a rod end or of a contact already kept on either rod, until
exactly ``N_c`` are kept. ``D_c`` is then the distance of the last one kept, which
is the self-consistent limit of the re-tuning.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels import rods as K
from .kernels.geometry import images_of
from .kernels.state import NEXT_TAG, USED
from .network import Network


class BuildError(ValueError):
    """The requested network cannot be built (one-line message naming the key)."""


@dataclass(frozen=True)
class BuildInfo:
    n_fibers: int
    n_contacts: int
    D_c: float


def fiber_count(config) -> int:
    """F = rho_s L^3 n0 / n_t rods (at least 2). Overflows for absurd boxes: ask
    :func:`fibernet.limits.check` first, which refuses them in one line."""
    L = config.box.L
    return max(
        2, int(round(config.network.strand_density * L**3 * config.model.n0 / config.network.n_t))
    )


def contact_count(config) -> int:
    """N_c = F (n_t/n0 - 1) / 2 initial contacts, so that the mean strand content is n0
    (``network.n_t`` is given in units of n0)."""
    return int(round(fiber_count(config) * (config.network.n_t - 1.0) / 2.0))


def fiber_contour(config) -> float:
    """Rod length n_t r0/n0 (r0), with ``n_t`` in strand content (``network.n_t`` n0)."""
    m = config.model
    return (config.network.n_t * m.n0) * (m.r0 / m.n0)


def random_rods(rng: np.random.Generator, n_rods: int, edges: np.ndarray):
    centers = rng.random((n_rods, 3)) * edges
    dirs = rng.normal(size=(n_rods, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    return centers, dirs


def find_contacts(centers, dirs, length, edges, n_target, gap, reach):
    """Closest-first contacts; returns (pairs (k, 5), arcs (k, 2), D_c)."""
    n_rods = centers.shape[0]
    h = min(0.5, length / 4)
    acc = np.zeros(0, np.int64)
    max_out = max(1024, 4 * n_target)
    for _ in range(12):
        while True:
            pairs = np.empty((max_out, 5), np.int64)
            geo = np.empty((max_out, 3))
            n = K.close_pairs(centers, dirs, length, edges, reach, h, pairs, geo, max_out)
            if n >= 0:
                break
            max_out *= 2
        pairs, first = np.unique(pairs[:n], axis=0, return_index=True)
        geo = geo[:n][first]
        order = np.argsort(geo[:, 0], kind="stable")
        max_per_rod = int(length / max(gap, 1e-9)) + 2
        acc = K.greedy_contacts(
            order, pairs, geo[:, 1:], n_rods, length, gap, n_target, max_per_rod
        )
        if acc.size == n_target:
            return pairs[acc], geo[acc, 1:], float(geo[acc[-1], 0])
        if reach > 0.25 * float(np.min(edges)):
            break
        reach *= 1.6
    raise BuildError(
        f"network.strand_density: only {acc.size} of {n_target} contacts could be placed "
        f"(box too small or density too high for network.n_t)"
    )


def build_network(config, rng: np.random.Generator | None = None) -> tuple[Network, BuildInfo]:
    """Random rods and their contacts as a :class:`Network` (seeded by ``config.seed``)."""
    if rng is None:
        rng = np.random.default_rng(config.seed)
    m = config.model
    c0 = m.r0 / m.n0
    n_t = config.network.n_t * m.n0
    L = config.box.L
    edges = np.full(3, L)
    n_rods = fiber_count(config)
    n_target = contact_count(config)
    length = fiber_contour(config)
    gap = config.numerics.n_min * m.n0 * c0
    centers, dirs = random_rods(rng, n_rods, edges)
    centers, dirs = spatial_order(centers, dirs, edges, length)
    # first guess of D_c from the excluded volume of thin rods: z = rho_F (pi/2) l^2 D
    z = 2.0 * n_target / n_rods
    guess = z / (n_rods / L**3 * 0.5 * np.pi * length**2)
    pairs, arcs, D_c = find_contacts(centers, dirs, length, edges, n_target, gap, 1.5 * guess)
    net = assemble(centers, dirs, length, edges, pairs, arcs, n_t, c0)
    return net, BuildInfo(n_rods, n_target, D_c)


def spatial_order(centers, dirs, edges, length):
    """Rods sorted along a Morton (Z-order) curve through cells a quarter rod long.

    Fiber f and its neighbours in space then sit near each other in every per-fiber
    array, and (with nodes numbered along the fibers, see ``assemble``) a node's
    second fiber is usually close in memory too: at 10^6 nodes the force and node
    passes are bound by cache misses otherwise. The curve keeps neighbours in all
    three directions close, where a plain row-major cell order keeps only one.
    """
    n = np.clip((edges / max(0.25 * length, 1.0)).astype(np.int64), 1, 1 << 20)
    c = np.minimum((centers / edges * n).astype(np.int64), n - 1)
    key = np.zeros(centers.shape[0], np.int64)
    for bit in range(int(n.max()).bit_length()):
        for a in range(3):
            key |= ((c[:, a] >> bit) & 1) << (3 * bit + a)
    order = np.argsort(key, kind="stable")
    return centers[order], dirs[order]


def assemble(centers, dirs, length, edges, pairs, arcs, n_t, c0) -> Network:
    """Network from rods and accepted contacts (rows ``(i, j, image of j)``, arcs ``(s_i, s_j)``)."""
    n_rods = centers.shape[0]
    nc = pairs.shape[0]
    i, j = pairs[:, 0], pairs[:, 1]
    shift = pairs[:, 2:5] * edges
    p_i = centers[i] + arcs[:, :1] * dirs[i]
    p_j = centers[j] + shift + arcs[:, 1:] * dirs[j]
    mid_i = 0.5 * (p_i + p_j)  # contact in rod i's frame
    mid_j = mid_i - shift  # the same point in rod j's frame
    R = mid_i - np.floor(mid_i / edges) * edges
    # per rod: (arc, node, contact point in that rod's frame)
    rod = np.concatenate([i, j])
    arc = np.concatenate([arcs[:, 0], arcs[:, 1]])
    node = np.concatenate([np.arange(nc), np.arange(nc)])
    frame = np.concatenate([mid_i, mid_j])
    col = np.concatenate([np.zeros(nc, np.int64), np.ones(nc, np.int64)])
    order = np.lexsort((arc, rod))
    rod, arc, node, frame, col = rod[order], arc[order], node[order], frame[order], col[order]
    # number the nodes in order of first appearance walking the fibers, so that each
    # fiber's nodes are contiguous in memory (the force loop walks fibers)
    _, first = np.unique(node, return_index=True)
    new_id = np.empty(nc, np.int64)
    new_id[np.argsort(first, kind="stable")] = np.arange(nc)
    R_new = np.empty_like(R)
    R_new[new_id] = R
    R = R_new
    node = new_id[node]
    Z = np.bincount(rod, minlength=n_rods).astype(np.int32)
    zcap = int(Z.max()) + 4
    net = Network.empty(n_rods, node_capacity=2 * nc + 64, z_capacity=zcap, edges=edges, n_t=n_t)
    first = np.concatenate([[0], np.cumsum(Z)])
    slot = np.arange(rod.size) - first[rod]
    net.Z[:] = Z
    net.fib_nodes[rod, slot] = node
    net.R[:nc] = R
    net.node_alive[:nc] = True
    net.node_fib[node, col] = rod
    net.node_slot[node, col] = slot
    net.meta[USED] = nc
    net.node_tag[:nc] = np.arange(nc)
    net.meta[NEXT_TAG] = nc
    # fiber fractions from arc gaps; ends from the rod ends
    half = 0.5 * length
    net.fn[:] = 0.0
    has = Z > 0
    net.fn[~has, 0] = n_t
    last = first[1:] - 1
    net.fn[rod[first[:-1][has]], 0] = (arc[first[:-1][has]] + half) / c0
    net.fn[rod[last[has]], Z[has]] = (half - arc[last[has]]) / c0
    inner = slot > 0
    net.fn[rod[inner], slot[inner]] = (arc[inner] - arc[np.nonzero(inner)[0] - 1]) / c0
    # image vectors of the strands from the true (rod-frame) vectors
    prev = np.nonzero(inner)[0] - 1
    cur = np.nonzero(inner)[0]
    d_true = frame[cur] - frame[prev]
    img = images_of(d_true, R[node[prev]], R[node[cur]], edges)
    net.fimg[rod[cur], slot[cur]] = img.astype(np.int32)
    # n of each strand is its arc gap; fix the round-off so that sum(n) = n_t per fiber
    s = net.fiber_n_sum()
    net.fn[np.arange(n_rods), net.Z] += n_t - s
    return net
