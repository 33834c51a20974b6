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
def wrap_component(x, L):
    """Position component wrapped into ``[0, L)``."""
    y = x - L * np.floor(x / L)
    if y >= L:  # floor rounding can leave exactly L
        y -= L
    return y


@njit(cache=True, inline="always")
def cell_component(y, L, n):
    """Index 0..n-1 of the cell holding wrapped coordinate ``y`` (n cells across L)."""
    c = int(y / L * n)
    if c >= n:  # y / L rounds to 1 for y just below L
        c = n - 1
    return c
