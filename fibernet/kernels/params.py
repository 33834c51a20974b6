"""Model constants packed into one flat float64 array for the kernels.

Numba kernels take many constants; one array with named indices keeps their
signatures short and lets the engine hand the same array to every kernel.
"""

import numpy as np

K_E = 0  # spring constant k_e
C0 = 1  # rest extension r0/n0
K_B = 2  # bending intensity k_b
ZETA = 3  # node friction zeta
ZETA_S = 4  # sliding friction zeta_s
F_Y = 5  # yield force on node motion
F_Y_SLIDE = 6  # yield force on fiber sliding
N_MIN = 7  # floor on n
END_LO = 8  # removal bound on dangling-end n
END_HI = 9  # creation bound on dangling-end n
R0 = 10  # probe length r0
CUTOFF = 11  # contact search radius
STRETCH = 12  # 0 = eq. 3 as printed ("paper"), 1 = Hookean
N0 = 13
YIELD_CAP = 14  # 1: implicit steps stop at the yield surface (numerics.yield_cap)
F_Y_END = 15  # yield force on sliding through a fiber's end slip-link
BINGHAM = 16  # 1: drive reduced by the yield force (model.yield_rule = "bingham")
RENUMBER_EVERY = 17  # steps between renumberings of the node ids (0: never)
SIZE = 18

STRETCH_MODES = {"paper": 0, "hookean": 1}


def pack(config):
    """Flat parameter array from a resolved :class:`fibernet.config.Config`."""
    m = config.model
    p = np.zeros(SIZE)
    p[K_E] = m.k_e
    p[C0] = m.r0 / m.n0
    p[K_B] = m.k_b
    p[ZETA] = m.zeta
    p[ZETA_S] = m.zeta_s
    p[F_Y] = m.F_y
    p[F_Y_SLIDE] = m.F_y_slide
    p[N_MIN] = config.numerics.n_min * m.n0
    p[END_LO] = m.end_window[0] * m.n0
    p[END_HI] = m.end_window[1] * m.n0
    p[R0] = m.r0
    p[CUTOFF] = m.contact_cutoff * m.r0
    p[STRETCH] = STRETCH_MODES[m.stretch]
    p[N0] = m.n0
    p[YIELD_CAP] = 1.0 if config.numerics.yield_cap else 0.0
    p[F_Y_END] = m.F_y_end
    p[BINGHAM] = 1.0 if m.yield_rule == "bingham" else 0.0
    p[RENUMBER_EVERY] = config.numerics.renumber_every
    return p
