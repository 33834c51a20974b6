"""Reference curves outside the slip-link model.

van Wyk (1946): compressive stress of a fiber mass from bending between contacts,
``sigma = K E_f (phi^3 - phi0^3)``, independent of fiber length and rate. Under the
press the volume fraction of the fiber charge grows as the thickness falls, so
``phi/phi0 = d0/d``.
"""

import numpy as np


def van_wyk(d_over_d0, phi0: float = 1.0):
    """``phi^3 - phi0^3`` with ``phi = phi0 d0/d`` (prefactor left to the caller)."""
    phi = phi0 / np.asarray(d_over_d0, dtype=float)
    return phi**3 - phi0**3
