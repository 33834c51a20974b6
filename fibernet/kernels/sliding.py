r"""Yield-gated fiber sliding through slip-links (eq. 5 of the paper).

At slot k of fiber f the fiber passes from entry ``a = k`` (strand or end before the
slip-link) to entry ``b = k + 1`` (after it) driven by

.. math::  f_t = \mu_a - \mu_b, \qquad \zeta_s\, dn_b/dt = -\zeta_s\, dn_a/dt = f_t \quad (|f_t| > F_{y,slide})

and not at all otherwise ("gate", the paper's rule; the threshold is ``F_y_end`` at
a fiber's first and last slip-link). With ``model.yield_rule = "bingham"`` the drive
is ``f_t - F_y sign(f_t)`` instead. The step is diagonally linearly implicit,
``dn = dt f_t / (zeta_s + dt k)`` with ``k = max(dmu_a/dn_a + dmu_b/dn_b, 0)``, which
tends to explicit Euler as dt -> 0. Transfers are then scaled down per donor entry
so that no n falls below ``n_min``; every transfer removes from one entry exactly
what it adds to the other, so sum(n) per fiber is conserved to round-off.
"""

from numba import njit, prange

from . import params as P


@njit(cache=True, inline="always")
def slide_fiber(f, row, Z, fn, mu, dmu, p, dt, delta, slide_count):
    """One sliding step of fiber f's entries ``fn[f]`` in place (see :func:`slide`),
    from its chemical potentials in ``mu[row]``/``dmu[row]``, scratch ``delta[row]``."""
    zeta_s = p[P.ZETA_S]
    fy_in = p[P.F_Y_SLIDE]
    fy_end = p[P.F_Y_END]
    yield_cap = p[P.YIELD_CAP] != 0.0
    bingham = p[P.BINGHAM] != 0.0
    n_min = p[P.N_MIN]
    z = Z[f]
    cnt = 0
    for k in range(z):
        ft = mu[row, k] - mu[row, k + 1]
        fy = fy_end if (k == 0 or k == z - 1) else fy_in
        if abs(ft) > fy:
            kk = dmu[row, k] + dmu[row, k + 1]
            if kk < 0.0:
                kk = 0.0
            if bingham:
                # drive reduced by the threshold; never reaches past it, so no cap
                drive = ft - fy if ft > 0.0 else ft + fy
                delta[row, k] = dt * drive / (zeta_s + dt * kk)
                cnt += 1
                continue
            d = dt * ft / (zeta_s + dt * kk)
            if yield_cap and kk > 0.0:
                # stop at |f_t| = F_y_slide instead of jumping past it (see motion.py)
                cap = (abs(ft) - fy) / kk
                if abs(d) > cap:
                    d = cap if d > 0.0 else -cap
            delta[row, k] = d
            cnt += 1
        else:
            delta[row, k] = 0.0
    slide_count[f] = cnt
    if cnt == 0:
        return
    # limit the outflow of each entry j (to j+1 if delta[j] > 0, to j-1 if delta[j-1] < 0)
    for j in range(z + 1):
        out = 0.0
        if j < z and delta[row, j] > 0.0:
            out += delta[row, j]
        if j > 0 and delta[row, j - 1] < 0.0:
            out -= delta[row, j - 1]
        if out > 0.0 and fn[f, j] - out < n_min:
            room = fn[f, j] - n_min
            s = room / out if room > 0.0 else 0.0
            if j < z and delta[row, j] > 0.0:
                delta[row, j] *= s
            if j > 0 and delta[row, j - 1] < 0.0:
                delta[row, j - 1] *= s
    for k in range(z):
        d = delta[row, k]
        fn[f, k] -= d
        fn[f, k + 1] += d


@njit(cache=True, parallel=True, nogil=True)
def slide(Z, fn, mu, dmu, p, dt, delta, slide_count):
    """The reference the fused step in kernels/step.py is tested against; not called by the engine.

    Apply one sliding step to ``fn`` in place from ``mu``/``dmu`` one row per fiber;
    ``delta[f, k]`` is scratch. ``slide_count[f]`` receives the number of slip-links
    of fiber f that slid. ``step.fiber_step`` runs :func:`slide_fiber` right after each
    fiber's forces instead; tests/test_engine.py and tests/test_dynamics.py check it
    against ``forces.compute_forces`` followed by this kernel, to the bit.
    """
    for f in prange(Z.shape[0]):
        slide_fiber(f, f, Z, fn, mu, dmu, p, dt, delta, slide_count)
