r"""The initial random network: straight rods, contacts at their closest approaches.

``F = rho_s V n0 / <n_t>`` rods (``<n_t>`` the number-average length), centres
uniform in the box, directions and lengths drawn as ``network.orientation`` and
``network.n_t_dist`` / ``n_t_file`` say (:mod:`fibernet.charges`; seeded). Rod f
has contour ``n_t[f] r0/n0``. A contact (slip-link) sits midway between two rods at
their closest approach. The paper's strand density fixes the contact count:
strands per fiber are ``Z + 1`` (dangling ends counted), so ``<n> = n0`` needs
``N_c = (sum_f n_t[f]/n0 - F) / 2`` contacts, ``F (n_t/n0 - 1) / 2`` for one length.

Instead of tuning a contact distance D_c and re-tuning after dropping contacts
closer than ``n_min`` in arc length (the model notes, shared/MODEL.md in the steering repository: one re-tune is not enough), the pairs
are taken in order of increasing distance and each is kept unless it lies within
``n_min`` (arc) of a rod end or of a contact already kept on either rod, until
exactly ``N_c`` are kept. ``D_c`` is then the distance of the last one kept, which
is the self-consistent limit of the re-tuning.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from . import charges
from .errors import one_line
from .kernels import rods as K
from .kernels.geometry import images_of
from .kernels.state import NEXT_TAG, USED
from .network import Network

# strands per block of the images' computation in ``assemble`` (~1.5 MB of temporaries)
IMAGE_BLOCK = 1 << 16


class BuildError(ValueError):
    """The requested network cannot be built (one-line message naming the key)."""


@dataclass(frozen=True)
class BuildInfo:
    """What the build made: counts, the contact distance ``D_c`` (r0), the realised
    fiber lengths (``lengths``: :func:`fibernet.charges.length_stats`, n0) and the
    rods' length-weighted orientation tensor ``rod_a2`` (3x3 nested lists)."""

    n_fibers: int
    n_contacts: int
    D_c: float
    lengths: dict | None = None
    rod_a2: list | None = None


def length_file(config):
    """(values, counts) of ``network.n_t_file``. A file that cannot be read (moved,
    deleted or edited since the config was loaded) is a
    :class:`~fibernet.config.ConfigError` naming the config and the key, as when the
    config is loaded."""
    from .config import ConfigError

    try:
        return charges.read_length_file(config.network.n_t_file)
    except ValueError as e:
        raise ConfigError(config.source, "network.n_t_file", str(e)) from None


def file_digest(path) -> str | None:
    """SHA-256 of the file at ``path`` (hex), or None where it cannot be read."""
    try:
        with open(path, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()
    except OSError:
        return None


def lengths_changed(config, attrs: dict) -> str | None:
    """Why a result with the stored ``attrs`` (``/fibernet``'s, holding the build's
    ``lengths``) is not one of ``config`` although their configs are equal: its
    ``network.n_t_file`` now holds other lengths than the run was built from (the same
    name, edited or replaced). None where it is the same file, or nothing tells."""
    name = config.network.n_t_file
    if not name:
        return None
    was = (attrs.get("lengths") or {}).get("file_sha256")
    now = file_digest(name)
    # a file that cannot be read tells nothing here: loading a config that names it is
    # an error of its own, and a run resumed from its checkpoint needs no file
    if was is None or now is None or was == now:
        return None
    return f"the content of network.n_t_file {name}"


def mean_length(config) -> float:
    """The number-average fiber length (n0) the fiber count is made for: ``network.n_t``,
    or the count-weighted mean of ``network.n_t_file``'s lengths."""
    if config.network.n_t_file:
        values, counts = length_file(config)
        return float(np.sum(values * counts) / np.sum(counts))
    return config.network.n_t


def min_length(config) -> float:
    """The shortest fiber (n0) that can keep a slip-link, both dangling ends at least
    ``model.end_window[0]`` long; shorter drawn lengths are drawn again."""
    return 2.0 * config.model.end_window[0]


def fiber_count(config) -> int:
    """F = rho_s L^3 n0 / <n_t> rods (at least 2). Overflows for absurd boxes: ask
    :func:`fibernet.limits.check` first, which refuses them in one line."""
    L = config.box.L
    return max(
        2, int(round(config.network.strand_density * L**3 * config.model.n0 / mean_length(config)))
    )


def contact_count(config, lengths=None) -> int:
    """N_c = (sum_f n_t[f] - F) / 2 initial contacts, so that the mean strand content is
    n0 (``lengths`` in n0, one per fiber); without them, or for the one fixed length,
    F (<n_t> - 1) / 2."""
    if lengths is None or fixed_length(config):
        return int(round(fiber_count(config) * (mean_length(config) - 1.0) / 2.0))
    return int(round((float(np.sum(lengths)) - lengths.size) / 2.0))


def fiber_contour(config) -> float:
    """Mean rod length <n_t> r0/n0 (r0), with ``n_t`` in strand content (n0)."""
    m = config.model
    return (mean_length(config) * m.n0) * (m.r0 / m.n0)


def fixed_length(config) -> bool:
    """Every fiber of length ``network.n_t``: no distribution, no length file."""
    return config.network.n_t_dist == "fixed" and not config.network.n_t_file


def length_law(config):
    """The :class:`fibernet.charges.LengthLaw` the build draws lengths from, None for
    the fixed length (a ConfigError for a length file that cannot be read)."""
    net = config.network
    if net.n_t_file:
        return charges.LengthLaw("file", 0.0, file_lengths=length_file(config))
    if fixed_length(config) or net.n_t_cv == 0:
        return None
    return charges.LengthLaw(net.n_t_dist, net.n_t, net.n_t_cv)


def _sample(config, rng, n: int) -> np.ndarray:
    net = config.network
    try:
        if net.n_t_file:
            values, counts = length_file(config)
            return charges.sample_lengths(
                rng,
                n,
                mean_length(config),
                "file",
                0.0,
                file_lengths=(values, counts),
                minimum=min_length(config),
            )
        return charges.sample_lengths(
            rng, n, net.n_t, net.n_t_dist, net.n_t_cv, minimum=min_length(config)
        )
    except ValueError as e:
        raise BuildError(one_line(e)) from None


def draw_lengths(config, rng: np.random.Generator) -> np.ndarray:
    """Each fiber's length (n0), shape (F,); F follows from the strand density and the
    lengths' realised number-average.

    The fixed length draws nothing (F = :func:`fiber_count`). Otherwise F0 =
    :func:`fiber_count` lengths are drawn from ``network.n_t_dist`` or ``n_t_file``
    (:func:`fibernet.charges.sample_lengths`), and the count is corrected to the fixed
    point F = round(rho_s L^3 n0 / <first F drawn>): the draws continue for a larger F,
    the first F are kept for a smaller one. The redraw of short fibers raises the realised mean
    above the requested one (and so would a file's sampling noise): the charge then
    keeps ``network.strand_density`` rather than the nominal fiber count.
    """
    n0 = fiber_count(config)
    if fixed_length(config):
        return np.full(n0, config.network.n_t)
    lengths = _sample(config, rng, n0)
    target = config.network.strand_density * config.box.L**3 * config.model.n0
    n = n0
    for _ in range(50):  # a fixed point in a few rounds; a 2-cycle ends at the bound
        n_new = max(2, int(round(target / lengths[:n].mean())))
        if n_new == n:
            break
        if n_new > lengths.size:
            lengths = np.concatenate([lengths, _sample(config, rng, n_new - lengths.size)])
        n = n_new
    return lengths[:n]


def random_rods(rng: np.random.Generator, n_rods: int, edges: np.ndarray, orientation="isotropic"):
    """Centres uniform in the box and unit directions drawn as ``orientation`` says
    (:func:`fibernet.charges.sample_directions`), each shape (n_rods, 3)."""
    centers = rng.random((n_rods, 3)) * edges
    dirs = charges.sample_directions(rng, n_rods, orientation)
    return centers, dirs


def find_contacts(centers, dirs, length, edges, n_target, gap, reach):
    """Closest-first contacts; returns (pairs (k, 5), arcs (k, 2), D_c). ``length``: the
    rods' contour (r0), one for all or one per rod."""
    n_rods = centers.shape[0]
    lengths = np.broadcast_to(np.asarray(length, np.float64), (n_rods,)).copy()
    h = min(0.5, float(lengths.min()) / 4)
    acc = np.zeros(0, np.int64)
    max_out = max(1024, 4 * n_target)
    for _ in range(12):
        while True:
            pairs = np.empty((max_out, 5), np.int64)
            geo = np.empty((max_out, 3))
            n = K.close_pairs(centers, dirs, lengths, edges, reach, h, pairs, geo, max_out)
            if n >= 0:
                break
            max_out *= 2
        pairs, first = np.unique(pairs[:n], axis=0, return_index=True)
        geo = geo[:n][first]
        order = np.argsort(geo[:, 0], kind="stable")
        max_per_rod = int(float(lengths.max()) / max(gap, 1e-9)) + 2
        acc = K.greedy_contacts(
            order, pairs, geo[:, 1:], n_rods, lengths, gap, n_target, max_per_rod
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
    """Random rods and their contacts as a :class:`Network` (seeded by ``config.seed``).

    Draws, in this order: lengths (none for the fixed length, so that runs of one
    length are those of before lengths could be drawn: :func:`draw_lengths`), centres,
    directions.
    """
    if rng is None:
        rng = np.random.default_rng(config.seed)
    m = config.model
    c0 = m.r0 / m.n0
    L = config.box.L
    edges = np.full(3, L)
    n_t = draw_lengths(config, rng) * m.n0
    n_rods = n_t.size
    length = fiber_contour(config)  # the mean contour: cell sizes and the D_c guess
    gap = config.numerics.n_min * m.n0 * c0
    centers, dirs = random_rods(rng, n_rods, edges, config.network.orientation)
    n_target = contact_count(config, n_t / m.n0)
    centers, dirs, n_t = spatial_order(centers, dirs, edges, length, n_t)
    contours = n_t * c0
    # first guess of D_c from the excluded volume of thin rods: z = rho_F (pi/2) l^2 D
    z = 2.0 * n_target / n_rods
    guess = z / (n_rods / L**3 * 0.5 * np.pi * length**2)
    try:
        pairs, arcs, D_c = find_contacts(centers, dirs, contours, edges, n_target, gap, 1.5 * guess)
    except BuildError as e:
        orient = config.network.orientation
        if orient == "isotropic":
            raise
        # aligned rods cross seldom: an orientation near uniaxial is the likelier cause
        raise BuildError(
            f"{e}; or the rods are too nearly parallel (network.orientation = {orient})"
        ) from None
    net = assemble(centers, dirs, contours, edges, pairs, arcs, n_t, c0)
    stats = charges.length_stats(n_t / m.n0)
    if config.network.n_t_file:
        # the file's content, so that a result can be told from one of an edited file
        stats["file_sha256"] = file_digest(config.network.n_t_file)
    a2 = charges.rod_orientation(dirs, n_t)
    return net, BuildInfo(n_rods, n_target, D_c, stats, a2.tolist())


def spatial_order(centers, dirs, edges, length, *per_rod):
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
    return (centers[order], dirs[order], *(x[order] for x in per_rod))


def assemble(centers, dirs, length, edges, pairs, arcs, n_t, c0) -> Network:
    """Network from rods and accepted contacts (rows ``(i, j, image of j)``, arcs ``(s_i, s_j)``).

    ``length`` (r0) and ``n_t`` (n0): the rods' contours and fiber lengths, one value
    for all or one per rod.
    """
    n_rods = centers.shape[0]
    n_t = np.broadcast_to(np.asarray(n_t, np.float64), (n_rods,))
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
    # the build's peak memory is here, at ~200 B per strand beside the network: free
    # what is copied into the per-rod rows before the network's arrays are made
    del shift, p_i, p_j, mid_i, mid_j
    order = np.lexsort((arc, rod))
    # one at a time: each old row is freed as its sorted copy replaces it
    rod = rod[order]
    arc = arc[order]
    node = node[order]
    frame = frame[order]
    col = col[order]
    # number the nodes in order of first appearance walking the fibers, so that each
    # fiber's nodes are contiguous in memory (the force loop walks fibers)
    _, first = np.unique(node, return_index=True)
    new_id = np.empty(nc, np.int64)
    new_id[np.argsort(first, kind="stable")] = np.arange(nc)
    R_new = np.empty_like(R)
    R_new[new_id] = R
    R = R_new
    node = new_id[node]
    del R_new, new_id, first, order
    Z = np.bincount(rod, minlength=n_rods).astype(np.int32)
    zcap = int(Z.max()) + 4
    # room for one topology pass's creations (two ends per fiber, Simulation._ensure_capacity);
    # more comes as it is needed, and when it comes changes no result (tests/test_engine.py)
    cap = nc + 2 * n_rods + 64
    net = Network.empty(n_rods, node_capacity=cap, z_capacity=zcap, edges=edges, n_t=n_t)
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
    half = np.broadcast_to(0.5 * np.asarray(length, np.float64), (n_rods,))
    net.fn[:] = 0.0
    has = Z > 0
    net.fn[~has, 0] = n_t[~has]
    last = first[1:] - 1
    left, right = rod[first[:-1][has]], rod[last[has]]
    net.fn[left, 0] = (arc[first[:-1][has]] + half[left]) / c0
    net.fn[right, Z[has]] = (half[right] - arc[last[has]]) / c0
    inner = slot > 0
    net.fn[rod[inner], slot[inner]] = (arc[inner] - arc[np.nonzero(inner)[0] - 1]) / c0
    # image vectors of the strands from the true (rod-frame) vectors, in blocks of rows:
    # at once, the vectors and their temporaries (~8 arrays of 24 B per strand) were the
    # build's peak memory (docs/performance.md, "Memory at 64^3")
    cur = np.nonzero(inner)[0]
    img = np.empty((cur.size, 3), np.int32)
    for a in range(0, cur.size, IMAGE_BLOCK):
        c = cur[a : a + IMAGE_BLOCK]
        d_true = frame[c] - frame[c - 1]
        img[a : a + IMAGE_BLOCK] = images_of(d_true, R[node[c - 1]], R[node[c]], edges)
    net.fimg[rod[cur], slot[cur]] = img
    # n of each strand is its arc gap; fix the round-off so that sum(n) = n_t per fiber
    s = net.fiber_n_sum()
    net.fn[np.arange(n_rods), net.Z] += n_t - s
    return net
