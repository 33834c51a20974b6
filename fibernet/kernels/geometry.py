r"""Periodic geometry of the deforming box: the one owner of the periodic convention.

Box: orthorhombic, edges ``edges = (L_x, L_y, L_z)`` (shape (3,), length r0), primary
cell ``[0, L_x) x [0, L_y) x [0, L_z)`` with the origin at a corner (freud centres its
boxes on the origin, ``[-L/2, L/2)``; fibernet does not). Node positions ``R`` are
stored unwrapped; the affine deformation scales ``R`` and ``edges`` alike.

Strands never use the minimum image. Each strand a -> b carries an integer image
vector ``s`` (``fimg[f, j]``, shape (3,) per strand) and its true vector is

.. math::  d = R_b - R_a + s \circ L                    \qquad (\texttt{strand\_vector})

exact for any strand length and for any box; ``s`` stays valid through the affine
deformation. Where a strand is made with a known true vector ``d`` (a new strand,
the halves of a split one, a strand of the initial rods), its image vector is
recovered as

.. math::  s = \mathrm{rint}((d - (R_b - R_a)) / L)     \qquad (\texttt{image\_of})

which is exact when ``d`` is that strand's true vector up to rounding (far below
half a box edge). With ``d = 0`` the same formula gives the minimum image, used only
where true vectors are not known: ``Network.from_fibers`` without images and the
rod-pair search of the initial build. The contact search does not need it either: it
walks the probe grid in the unfolded frame of each strand (``search._fiber_hits``).

Every helper works on one component: scalars inside kernels
(``@njit(inline="always")``: compiled into the caller, so each site keeps exactly the
arithmetic it had when written out by hand), and, being plain arithmetic, numpy arrays
from Python through ``.py_func``, exported as :func:`strand_vectors` and
:func:`images_of` (rows of shape (M, 3) broadcast against ``edges``). One definition
for both, so Python readers and kernels cannot drift apart to the bit.
"""

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def strand_vector(x_a, x_b, s, L):
    """Component of the true strand vector ``x_b - x_a + s * L`` (evaluated in that order).

    ``x_a``, ``x_b``: positions of the strand's start and end node (r0); ``s``: its
    image vector component (integer; float only in tests that fold offsets into it);
    ``L``: box edge (r0). Scalars in kernels, or broadcasting arrays.
    """
    return x_b - x_a + s * L


@njit(cache=True, inline="always")
def image_of(d, x_a, x_b, L):
    """Image vector component ``rint((d - (x_b - x_a)) / L)`` of a strand from ``x_a``
    to ``x_b`` whose true vector component is ``d`` (``d = 0``: the minimum image).

    Returned as a float; callers cast to int32 (the stored type of ``fimg``).
    """
    return np.rint((d - (x_b - x_a)) / L)


@njit(cache=True, inline="always")
def minimum_image(x, L):
    """Displacement component ``x`` folded to its nearest image ``x - L rint(x / L)``,
    in ``[-L/2, L/2]``: for short distances between points that carry no image
    vector (samples of the initial rods), never for strands."""
    return x - L * np.rint(x / L)


# the same formulas uncompiled, for numpy arrays from Python (rows (M, 3), edges (3,))
strand_vectors = strand_vector.py_func
images_of = image_of.py_func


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
