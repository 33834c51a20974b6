"""Observables of a network state: stress, energies, contact statistics.

Stress unit: energy per volume, k_e r0^2/n0 / r0^3. Tension positive.
"""

from __future__ import annotations

import numpy as np

from .kernels.orientation import strand_orientation

Z_HIST_BINS = 64  # Z = 0 .. 62, last bin: 63 or more


def sigma_c(stress: np.ndarray) -> float:
    """Compressive stress ``(s_xx + s_yy)/2 - s_zz`` (positive when the network resists)."""
    return float(0.5 * (stress[0, 0] + stress[1, 1]) - stress[2, 2])


def contact_stats(Z: np.ndarray):
    """(fibers still in the network, <Z> over those fibers, histogram of Z over all fibers)."""
    active = Z > 0
    n_active = int(np.count_nonzero(active))
    z_mean = float(Z[active].mean()) if n_active else 0.0
    hist = np.bincount(np.minimum(Z, Z_HIST_BINS - 1), minlength=Z_HIST_BINS).astype(np.int64)
    return n_active, z_mean, hist


def orientation(net) -> np.ndarray:
    """The strands' length-weighted orientation tensor a2, shape (3, 3), trace 1
    (:func:`fibernet.kernels.orientation.strand_orientation`)."""
    out = np.zeros((3, 3))
    strand_orientation(net.R, net.fib_nodes, net.Z, net.fimg, net.edges, out)
    return out
