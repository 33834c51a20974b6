"""Reference curves outside the slip-link model.

van Wyk (1946): compressive stress of a fiber mass from bending between contacts,
``sigma = K E_f (phi^3 - phi0^3)``, independent of fiber length and rate. Under the
press the volume fraction of the fiber charge grows as the thickness falls, so
``phi/phi0 = d0/d``.

Toll (1998), S. Toll, "Packing mechanics of fiber reinforcements", Polym. Eng. Sci.
38, 1337-1350: the same bending picture with the contact statistics of straight
fibers of any orientation. A fiber of length l and diameter D meets on average
``n_c = (4/pi) phi (l/D) f`` others (long fibers, l >> D), with the orientation factor
``f = <|sin gamma|>`` over pairs of fibers (gamma: the angle between them): ``pi/4``
for isotropic directions in 3D, ``2/pi`` for planar random ones. The pressure is
``sigma = k E_f (phi^n - phi0^n)`` with ``n = 3`` (3D, van Wyk's) and ``n = 5``
(planar random, the fibers lie in the plane normal to the press axis).
"""

import math

import numpy as np

# Toll's orientation factor f = <|sin gamma|> of two independent fiber directions
ORIENTATION_FACTOR = {"isotropic": math.pi / 4, "planar": 2 / math.pi}
# Toll's packing exponent n of sigma ~ phi^n - phi0^n
TOLL_EXPONENT = {"isotropic": 3, "planar": 5}


def _planar(orientation) -> bool:
    """Whether a ``network.orientation`` value names the planar random distribution.

    Only the name ``"planar"`` counts: an orientation tensor ``[a_xx, a_yy, a_zz]``
    (even one with ``a_zz = 0``) and a missing value (files written before the key
    existed, ``None``) are read as isotropic, the distribution of the paper.
    """
    return isinstance(orientation, str) and orientation == "planar"


def orientation_factor(orientation) -> float:
    """Toll's ``f`` for a ``network.orientation`` value: ``2/pi`` (planar), else ``pi/4``."""
    return ORIENTATION_FACTOR["planar" if _planar(orientation) else "isotropic"]


def toll_exponent(orientation) -> int:
    """Toll's ``n`` for a ``network.orientation`` value: 5 (planar), else 3."""
    return TOLL_EXPONENT["planar" if _planar(orientation) else "isotropic"]


def toll(d_over_d0, n: int, phi0: float = 1.0):
    """``phi^n - phi0^n`` with ``phi = phi0 d0/d`` (Toll 1998; prefactor ``k E_f`` left
    to the caller). ``d_over_d0``: scalar or array, dimensionless; the result has its
    shape."""
    phi = phi0 / np.asarray(d_over_d0, dtype=float)
    return phi**n - phi0**n


def van_wyk(d_over_d0, phi0: float = 1.0):
    """``phi^3 - phi0^3`` with ``phi = phi0 d0/d`` (prefactor left to the caller):
    :func:`toll` with ``n = 3``."""
    return toll(d_over_d0, 3, phi0)
