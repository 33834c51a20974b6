"""The fiber orientation of the network: the second-moment tensor of its strands.

``a2 = sum_j r_j (d_j/r_j) (x) (d_j/r_j) / sum_j r_j = sum_j d_j (x) d_j / r_j / sum_j r_j``
over every strand j (dangling ends carry no vector), with ``d_j`` the true strand
vector (:func:`~fibernet.kernels.geometry.strand_vector`) and ``r_j = |d_j|``:
the length-weighted orientation tensor of the fiber-orientation literature
(Advani and Tucker), trace 1. Serial and in a fixed order, so the value is the
same to the bit for any thread count.
"""

import numpy as np
from numba import njit

from .geometry import strand_vector


@njit(cache=True, nogil=True)
def strand_orientation(R, fib_nodes, Z, fimg, edges, out):
    """Write a2 (3, 3) into ``out``; returns the total strand length sum_j r_j (r0).

    Zero-length strands are left out (no direction); with no strand ``out`` is 0.
    """
    out[:, :] = 0.0
    total = 0.0
    for f in range(Z.shape[0]):
        for j in range(1, Z[f]):
            na = fib_nodes[f, j - 1]
            nb = fib_nodes[f, j]
            d0 = strand_vector(R[na, 0], R[nb, 0], fimg[f, j, 0], edges[0])
            d1 = strand_vector(R[na, 1], R[nb, 1], fimg[f, j, 1], edges[1])
            d2 = strand_vector(R[na, 2], R[nb, 2], fimg[f, j, 2], edges[2])
            r = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if r == 0.0:
                continue
            ir = 1.0 / r
            out[0, 0] += d0 * d0 * ir
            out[0, 1] += d0 * d1 * ir
            out[0, 2] += d0 * d2 * ir
            out[1, 1] += d1 * d1 * ir
            out[1, 2] += d1 * d2 * ir
            out[2, 2] += d2 * d2 * ir
            total += r
    out[1, 0] = out[0, 1]
    out[2, 0] = out[0, 2]
    out[2, 1] = out[1, 2]
    if total > 0.0:
        for a in range(3):
            for b in range(3):
                out[a, b] /= total
    return total
