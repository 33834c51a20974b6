"""Periodic geometry of the deforming box.

Conventions (as in freud): the box is the half-open orthorhombic cell
``[0, L_x) x [0, L_y) x [0, L_z)``; ``edges`` holds ``(L_x, L_y, L_z)``.

Strands never use the minimum image: each strand carries an integer image vector
``s`` so that its true vector is ``d = R_b - R_a + s * edges`` (exact for any strand
length, and unchanged by the affine deformation, which scales ``R`` and ``edges``
alike). The minimum image is used only for short probe distances (contact
search), where the config validation guarantees it is valid.
"""
import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def min_image_component(dx, L):
    """Minimum image of one component: result in ``[-L/2, L/2]``."""
    return dx - L * np.rint(dx / L)


@njit(cache=True)
def min_image(d, edges, out):
    """Minimum image of vector ``d`` (3,) in a box with ``edges`` (3,); writes ``out``."""
    for a in range(3):
        out[a] = d[a] - edges[a] * np.rint(d[a] / edges[a])
    return out


@njit(cache=True, inline="always")
def wrap_component(x, L):
    """Position component wrapped into ``[0, L)``."""
    y = x - L * np.floor(x / L)
    if y >= L:  # floor rounding can leave exactly L
        y -= L
    return y


@njit(cache=True)
def image_of(d_true, ra, rb, edges, out):
    """Integer image vector ``s`` with ``d_true = rb - ra + s * edges`` (rounded)."""
    for a in range(3):
        out[a] = np.int32(np.rint((d_true[a] - (rb[a] - ra[a])) / edges[a]))
    return out
