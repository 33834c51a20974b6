r"""The rods of an initial charge: how their directions and lengths are drawn.

Directions
----------
``network.orientation`` names the distribution of the unit vectors ``u``:

* ``"isotropic"``: uniform on the sphere, ``u = x/|x|`` with ``x ~ N(0, I)``
  (the paper; bit for bit the draws fibernet has always made).
* ``"planar"``: uniform in the xy plane, normal to the press axis z: the same
  ``N(0, I)`` draw with ``x_z`` set to 0, so ``a_zz = 0`` exactly.
* ``[a_xx, a_yy, a_zz]``: the angular central Gaussian (ACG) distribution,
  ``u = x/|x|`` with ``x ~ N(0, diag(lam))``, with ``lam`` fitted
  (:func:`fit_acg`) so that its second moment ``E[u u^T]`` is ``diag(a)``.

Every kind draws one ``rng.normal(size=(n, 3))``, so the random stream after the
directions is the same whatever the orientation.

Lengths
-------
``network.n_t_dist`` (in units of n0): ``"fixed"`` (every rod ``n_t``, nothing
drawn), ``"weibull"`` or ``"lognormal"`` with number-average ``n_t`` and
coefficient of variation ``n_t_cv``, or ``"file"`` (measured lengths, sampled with
replacement). A rod shorter than ``minimum`` cannot keep a slip-link: such lengths
are drawn again (rejection), so the lengths follow the distribution truncated
below ``minimum``, whose parameters are those of the untruncated one; the realised
averages (:func:`length_stats`) are therefore above the requested ones and are
what a run reports.
"""

from __future__ import annotations

import math
import os
import stat
from collections.abc import Sequence

import numpy as np

ORIENTATIONS = ("isotropic", "planar")
LENGTH_DISTS = ("fixed", "weibull", "lognormal", "file")

# |trace - 1| of a tensor orientation taken as 1 (a TOML list of exact thirds, say)
TRACE_TOL = 1e-9
# |trace - 1| accepted, the tensor used as a/tr(a) with a warning: a measured tensor
# rounded to two decimals ([0.33, 0.33, 0.33]) is off by up to 0.015
TRACE_ACCEPT = 0.02
# fit_acg stops once max_i |m_i(lam) - a_i| is below this
FIT_TOL = 1e-12
FIT_MAX_ITER = 500
# rejection of short lengths: give up below this acceptance, or after these rounds
MIN_ACCEPTANCE = 1e-3
MAX_ROUNDS = 1000
# candidates one redraw round may draw at most (memory), unless more remain
ROUND_CAP = 1 << 20


# --------------------------------------------------------------------------------
# ACG moments by quadrature


def _panel_rule(order: int = 16, levels: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre rule on (0, 1]: ``order`` nodes on each of the
    panels ``[0, 2^-levels]``, ``[2^-k, 2^-(k-1)]`` for ``k = levels .. 1``.

    The integrands below change on the scale ``w ~ sqrt(lam_j / lam_max)``; panels
    halving towards 0 resolve every such scale down to ``2^-levels`` with the same
    relative accuracy, where one Gauss-Legendre rule on [0, 1] would need thousands
    of nodes for a strongly anisotropic ``lam``. Returns (nodes (N,), weights (N,)).
    """
    x, wt = np.polynomial.legendre.leggauss(order)
    edges = np.concatenate(([0.0], 2.0 ** -np.arange(levels, -1, -1.0)))
    lo, hi = edges[:-1, None], edges[1:, None]
    nodes = 0.5 * (hi + lo) + 0.5 * (hi - lo) * x
    weights = 0.5 * (hi - lo) * wt
    return nodes.ravel(), weights.ravel()


_W, _WT = _panel_rule()


def _acg_integrands(lam, rule=None):
    """(lam normalised to max 1 (3,), D (3, N), P (N,), w (N,), weights (N,))."""
    lam = np.asarray(lam, dtype=float)
    if lam.shape != (3,) or not np.all(np.isfinite(lam)) or lam.min() < 0 or lam.max() <= 0:
        raise ValueError(f"lam: expected 3 non-negative finite numbers, not all 0, got {lam}")
    lam = lam / lam.max()
    w, wt = (_W, _WT) if rule is None else rule
    w2 = w * w
    # D_j = w^2 (1 + 2 lam_j t); for lam_j = 0 it is w^2 itself, so no special case
    D = lam[:, None] + (1.0 - lam[:, None]) * w2
    P = 1.0 / np.sqrt(D[0] * D[1] * D[2])
    return lam, D, P, w2, wt


def acg_moments(lam, rule=None) -> np.ndarray:
    r"""Second moments ``m_i = E[u_i^2]`` (3,) of the ACG with ``x ~ N(0, diag(lam))``.

    ``lam`` (3,): non-negative, any scale (the moments depend only on ratios).

    With ``1/|x|^2 = \int_0^\infty e^{-t|x|^2} dt`` and, for one Gaussian
    coordinate of variance ``l``, ``E[e^{-t x^2}] = (1 + 2 l t)^{-1/2}`` and
    ``E[x^2 e^{-t x^2}] = l (1 + 2 l t)^{-3/2}``, independence of the coordinates
    gives

        m_i = E[x_i^2/|x|^2] = \int_0^\infty E[x_i^2 e^{-t|x|^2}] dt
            = \int_0^\infty l_i/(1 + 2 l_i t) \prod_j (1 + 2 l_j t)^{-1/2} dt.

    With ``max(lam) = 1`` and ``w = (1 + 2t)^{-1/2}`` (``t = (w^-2 - 1)/2``,
    ``dt = -w^-3 dw``, ``1 + 2 l_j t = D_j/w^2`` with ``D_j = l_j + (1 - l_j) w^2``):

        m_i = \int_0^1 l_i w^2 / (D_i \sqrt{D_x D_y D_z}) dw,

    a smooth integrand on [0, 1] (``D_j >= w^2``, and ``D_j = w^2`` for ``l_j = 0``
    cancels against ``w^2``), integrated by :func:`_panel_rule` (absolute error
    below 1e-15, checked in the tests against a rule twice as fine and against the
    2-D closed form ``E[u_y^2] = sqrt(l_y)/(sqrt(l_x) + sqrt(l_y))``). Isotropic:
    ``D = 1``, ``m_i = \int w^2 dw = 1/3``. ``lam_i = 0`` gives ``m_i = 0`` exactly.
    """
    lam, D, P, w2, wt = _acg_integrands(lam, rule)
    return (lam[:, None] * w2 * P / D) @ wt


def acg_fourth_moments(lam, rule=None) -> np.ndarray:
    r"""Fourth moments ``M_ij = E[u_i^2 u_j^2]`` (3, 3) of the ACG with ``diag(lam)``.

    With ``1/|x|^4 = \int_0^\infty t e^{-t|x|^2} dt``,
    ``E[x^4 e^{-t x^2}] = 3 l^2 (1 + 2 l t)^{-5/2}`` and independence,

        M_ii = \int_0^\infty t 3 l_i^2/(1 + 2 l_i t)^2 \prod_k (1 + 2 l_k t)^{-1/2} dt,
        M_ij = \int_0^\infty t l_i l_j/((1 + 2 l_i t)(1 + 2 l_j t))
                             \prod_k (1 + 2 l_k t)^{-1/2} dt      (i != j),

    and with the substitution of :func:`acg_moments` (``t = (1 - w^2)/(2 w^2)``)

        M_ij = c_ij l_i l_j \int_0^1 (1 - w^2) w^2 / (2 D_i D_j \sqrt{D_x D_y D_z}) dw,

    ``c_ii = 3``, ``c_ij = 1``. Isotropic: ``M_ii = (3/2)(1/3 - 1/5) = 1/5`` and
    ``M_ij = 1/15``; planar: ``M_xx = 3/8``. ``sum_j M_ij = m_i`` (``|u| = 1``).
    """
    lam, D, P, w2, wt = _acg_integrands(lam, rule)
    base = 0.5 * (1.0 - w2) * w2 * P
    f = lam[:, None] / D  # (3, N): l_i/D_i
    M = np.einsum("in,jn,n,n->ij", f, f, base, wt)
    M[np.diag_indices(3)] *= 3.0
    return M


def _fit_acg(a) -> tuple[np.ndarray, int]:
    """:func:`fit_acg` and the number of fixed-point steps it took."""
    a = np.asarray(a, dtype=float)
    message = check_orientation(a)
    if message is not None:
        raise ValueError(message)
    # the moments sum to 1 exactly, so a/tr(a) is fitted (TRACE_ACCEPT)
    a = a / a.sum()
    lam = a / a.max()
    for iteration in range(FIT_MAX_ITER + 1):
        m = acg_moments(lam)
        if np.max(np.abs(m - a)) < FIT_TOL:
            return lam, iteration
        # m_i grows with lam_i and falls with the others: lam_i a_i/m_i moves every
        # moment towards its target; lam_i = 0 (a_i = 0) stays 0
        lam = np.divide(lam * a, m, out=np.zeros(3), where=lam > 0)
        lam /= lam.max()
    raise ValueError(f"fit_acg: no convergence for a = {a.tolist()} in {FIT_MAX_ITER} steps")


def fit_acg(a) -> np.ndarray:
    r"""ACG parameter ``lam`` (3,), normalised to ``max(lam) = 1``, whose second
    moment ``E[u u^T]`` is ``diag(a)``.

    ``a`` (3,): ``[a_xx, a_yy, a_zz]``, non-negative with trace 1 (within
    TRACE_ACCEPT; ``a/tr(a)`` is fitted). Solves ``m(lam) = a`` (:func:`acg_moments`) by the
    fixed point ``lam_i <- lam_i a_i / m_i(lam)``, renormalised, from
    ``lam = a/max(a)``, until ``max_i |m_i - a_i| < 1e-12``. Near isotropy
    ``d ln m_i = (3/5) d ln lam_i`` (traceless part), so each step shrinks the error
    by about 0.4: some 30 steps. ``a_i = 0`` gives ``lam_i = 0`` exactly; isotropic
    ``a`` gives ``lam = (1, 1, 1)`` exactly (``m_x = m_y = m_z`` bit for bit).
    Raises ValueError for an invalid ``a``.
    """
    return _fit_acg(a)[0]


# --------------------------------------------------------------------------------
# orientation


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(
        x, (bool, np.bool_)
    )


def _show(value) -> str:
    """One short line for a value in a message."""
    text = repr(value.tolist() if isinstance(value, np.ndarray) else value)
    text = " ".join(text.split())
    return text if len(text) <= 60 else text[:57] + "..."


def check_orientation(value) -> str | None:
    """None for a valid ``network.orientation``, else a one-line message of what was
    expected (the caller prefixes the key): ``"isotropic"``, ``"planar"``, or three
    finite non-negative numbers ``[a_xx, a_yy, a_zz]`` with ``|trace - 1| <=
    TRACE_ACCEPT`` (:func:`trace_note` says when it is not 1)."""
    expected = 'expected "isotropic", "planar" or [a_xx, a_yy, a_zz], non-negative with trace 1'
    if isinstance(value, str):
        return None if value in ORIENTATIONS else f"{expected}, got {_show(value)}"
    if isinstance(value, np.ndarray) and value.ndim != 1:
        return f"{expected}, got {_show(value)}"
    if not isinstance(value, (Sequence, np.ndarray)) or len(value) != 3:
        return f"{expected}, got {_show(value)}"
    items = list(value)
    if not all(_is_number(x) for x in items):
        return f"{expected}, got {_show(value)}"
    a = np.array(items, dtype=float)
    shown = [float(x) for x in a]
    if not np.all(np.isfinite(a)) or a.min() < 0:
        return f"{expected}, got {shown}"
    if abs(a.sum() - 1.0) > TRACE_ACCEPT * (1 + 1e-9):  # 0.34 x 3 is 1.0200000000000002
        return f"{expected} (to {TRACE_ACCEPT:g}), got {shown} (trace {a.sum():.12g})"
    return None


def trace_note(value) -> str | None:
    """The warning for a valid tensor ``network.orientation`` whose trace is not 1
    (within TRACE_TOL): the tensor the build uses is ``a/tr(a)``. None otherwise."""
    if isinstance(value, str) or check_orientation(value) is not None:
        return None
    a = np.array(list(value), dtype=float)
    if abs(a.sum() - 1.0) <= TRACE_TOL:
        return None
    used = ", ".join(f"{x:.6g}" for x in a / a.sum())
    return (
        f"network.orientation: {[float(x) for x in a]} has trace {a.sum():.6g}, not 1; "
        f"the build uses it divided by its trace, [{used}]"
    )


def orientation_lam(orientation) -> np.ndarray:
    """The ``lam`` (3,) of the Gaussian behind ``orientation``: (1, 1, 1) isotropic,
    (1, 1, 0) planar, :func:`fit_acg` of a tensor. Raises ValueError if invalid."""
    message = check_orientation(orientation)
    if message is not None:
        raise ValueError(f"network.orientation: {message}")
    if isinstance(orientation, str):
        return np.array([1.0, 1.0, 1.0] if orientation == "isotropic" else [1.0, 1.0, 0.0])
    return fit_acg(orientation)


def sample_directions(rng: np.random.Generator, n: int, orientation) -> np.ndarray:
    """``n`` unit vectors (n, 3) drawn for ``orientation`` (see the module docstring).

    All kinds consume exactly one ``rng.normal(size=(n, 3))``. ``"isotropic"`` is
    ``x/|x|`` of that draw and nothing else (bitwise the legacy build); ``"planar"``
    sets ``x_z = 0.0`` first; a tensor multiplies column i by ``sqrt(lam_i)``
    (:func:`fit_acg`). A row of zero norm (only possible when two ``lam_i`` are 0,
    e.g. ``[1, 0, 0]``, with a draw of exactly 0 in the remaining column) becomes
    ``+e_k`` along the largest ``lam_k``.
    """
    message = check_orientation(orientation)
    if message is not None:
        raise ValueError(f"network.orientation: {message}")
    dirs = rng.normal(size=(n, 3))
    if isinstance(orientation, str):
        lam = np.array([1.0, 1.0, 1.0])
        if orientation == "planar":
            dirs[:, 2] = 0.0
            lam[2] = 0.0
    else:
        lam = fit_acg(orientation)
        dirs *= np.sqrt(lam)
    norm = np.linalg.norm(dirs, axis=1)
    zero = norm == 0.0
    if zero.any():
        norm[zero] = 1.0
    # the division is the legacy one (norm of the same row), so "isotropic" stays bitwise
    dirs /= norm[:, None]
    if zero.any():
        dirs[zero] = 0.0
        dirs[zero, int(np.argmax(lam))] = 1.0
    return dirs


def rod_orientation(dirs, lengths) -> np.ndarray:
    """Length-weighted orientation tensor (3, 3): ``a2 = sum_i l_i u_i u_i^T / sum_i l_i``.

    ``dirs`` (n, 3) unit vectors (read); ``lengths`` (n,) or a scalar (read), any unit.
    """
    dirs = np.asarray(dirs, dtype=float)
    lengths = np.broadcast_to(np.asarray(lengths, dtype=float), dirs.shape[:1])
    return np.einsum("n,ni,nj->ij", lengths, dirs, dirs) / lengths.sum()


def sampling_error(a, n: int) -> np.ndarray:
    """Standard error (3,) of each diagonal component of ``a2`` (:func:`rod_orientation`)
    estimated from ``n`` rods of equal length drawn for orientation ``a`` (a config
    value: ``"isotropic"``, ``"planar"`` or a tensor):
    ``sqrt((E[u_i^4] - a_i^2)/n)`` with ``E[u_i^4]`` from :func:`acg_fourth_moments`
    (isotropic: ``sqrt((1/5 - 1/9)/n)``). Off-diagonal components (mean 0) have
    standard error ``sqrt(E[u_i^2 u_j^2]/n)``, the off-diagonal of that matrix."""
    lam = orientation_lam(a)
    m = acg_moments(lam)
    m4 = np.diag(acg_fourth_moments(lam))
    return np.sqrt(np.maximum(m4 - m * m, 0.0) / n)


# --------------------------------------------------------------------------------
# lengths


def _zeta(n: int) -> float:
    """Riemann zeta(n), n >= 2: 1000 terms and the Euler-Maclaurin tail (error < 1e-20)."""
    j = np.arange(1.0, 1001.0)
    J = 1001.0
    tail = J ** (1 - n) / (n - 1) + 0.5 * J**-n + n * J ** (-n - 1) / 12.0
    return float(np.sum(j**-n) + tail)


# Taylor coefficients of g(x) = lgamma(1 + 2x) - 2 lgamma(1 + x) = sum_n c_n x^n,
# from lgamma(1 + x) = -gamma x + sum_{n>=2} (-1)^n zeta(n) x^n / n: the linear terms
# cancel exactly, which math.lgamma cannot do once x = 1/k is small (against a
# 50-digit Decimal Stirling sum: the difference of lgammas is off by 3e-14 relative at
# x = 0.05, 5e-12 at 0.01, 3e-8 at 1e-4; the series by < 4e-16 for x <= 0.2)
_G_SERIES = tuple((-1) ** n * _zeta(n) * (2.0**n - 2.0) / n for n in range(2, 41))
_SERIES_X = 0.2


def _weibull_log_ratio(x: float) -> float:
    """``ln(Gamma(1 + 2x)/Gamma(1 + x)^2)`` for ``x = 1/k > 0``, relative error ~1e-15."""
    if x > _SERIES_X:
        return math.lgamma(1 + 2 * x) - 2 * math.lgamma(1 + x)
    # |c_n x^n| <= zeta(2) (2x)^n / n: the 39 terms reach 0.4^40 ~ 1e-16 at x = 0.2
    total = 0.0
    for c in reversed(_G_SERIES):
        total = (total + c) * x
    return total * x


def weibull_cv(k: float) -> float:
    """Coefficient of variation of the Weibull distribution of shape ``k``:
    ``cv^2 = Gamma(1 + 2/k)/Gamma(1 + 1/k)^2 - 1`` (``k = 1``: 1; large k:
    ``pi/(sqrt(6) k)``)."""
    return math.sqrt(math.expm1(_weibull_log_ratio(1.0 / k)))


def weibull_shape(cv: float) -> float:
    """Weibull shape ``k`` with coefficient of variation ``cv`` (:func:`weibull_cv`,
    decreasing in ``k``), by bisection on ``ln k`` in [ln 0.05, ln 1e12] to a
    relative width of 1e-15 in ``ln k``; ``cv`` must lie in [cv(1e12), cv(0.05)]
    (about [1.3e-12, 3.9e5])."""
    lo, hi = math.log(0.05), math.log(1e12)
    if not (weibull_cv(math.exp(hi)) <= cv <= weibull_cv(math.exp(lo))):
        raise ValueError(
            f"network.n_t_cv: {cv} is outside the Weibull range "
            f"[{weibull_cv(math.exp(hi)):.3g}, {weibull_cv(math.exp(lo)):.3g}]"
        )
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * max(1.0, abs(mid)) or mid in (lo, hi):
            break
        if weibull_cv(math.exp(mid)) > cv:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


def _length_table(file_lengths) -> tuple[np.ndarray, np.ndarray]:
    """(values, weights) from an array of lengths or a (values, counts) pair."""
    if isinstance(file_lengths, tuple) and len(file_lengths) == 2 and np.ndim(file_lengths[0]) == 1:
        values = np.asarray(file_lengths[0], dtype=float)
        counts = np.asarray(file_lengths[1], dtype=float)
    else:
        values = np.asarray(file_lengths, dtype=float).ravel()
        counts = np.ones_like(values)
    if values.shape != counts.shape or values.size == 0:
        raise ValueError("network.n_t_file: expected lengths, or (values, counts) of equal size")
    if not (np.all(np.isfinite(values)) and values.min() > 0):
        raise ValueError("network.n_t_file: the lengths must be positive and finite")
    if not (np.all(np.isfinite(counts)) and counts.min() >= 0 and counts.sum() > 0):
        raise ValueError("network.n_t_file: the counts must be non-negative, not all 0")
    return values, counts


class LengthLaw:
    """The untruncated length distribution ``dist`` of :func:`sample_lengths` (n0):
    ``"weibull"`` or ``"lognormal"`` of ``mean`` and ``cv`` > 0, or ``"file"`` (the
    weights of ``file_lengths``). What a build draws from, for the checks made before
    it (:mod:`fibernet.limits`) and for the draw itself."""

    def __init__(self, dist: str, mean: float, cv: float = 0.0, file_lengths=None):
        self.dist = dist
        if dist == "file":
            if file_lengths is None:
                raise ValueError('network.n_t_file: n_t_dist "file" needs the measured lengths')
            self.values, counts = _length_table(file_lengths)
            self.p = counts / counts.sum()
            self.key, self.what = "network.n_t_file", f"the {self.values.size} measured lengths"
            return
        if not (mean > 0 and math.isfinite(mean)):
            raise ValueError(f"network.n_t: expected a positive mean length, got {mean}")
        if not (cv > 0 and math.isfinite(cv)):
            raise ValueError(f"network.n_t_cv: expected a finite cv >= 0, got {cv}")
        self.key, self.what = "network.n_t_cv", f"{dist} with mean {mean:g} and cv {cv:g}"
        if dist == "weibull":
            self.k = weibull_shape(cv)
            self.scale = mean / math.gamma(1 + 1 / self.k)
        else:
            self.sigma = math.sqrt(math.log1p(cv * cv))
            self.mu = math.log(mean) - 0.5 * self.sigma * self.sigma

    def above(self, x: float) -> float:
        """P(l >= x); 1 for x <= 0."""
        if self.dist == "file":
            return float(self.p[self.values >= x].sum())
        if self.dist == "weibull":
            return math.exp(-((x / self.scale) ** self.k)) if x > 0 else 1.0
        z = (math.log(x) - self.mu) / self.sigma if x > 0 else -math.inf
        return 0.5 * math.erfc(z / math.sqrt(2.0))

    def too_short(self, minimum: float) -> str:
        """Why the lengths cannot be drawn where under MIN_ACCEPTANCE of them reach
        ``minimum`` (the message of :attr:`key`)."""
        return (
            f"more than 99.9% of the lengths fall below the minimum {minimum:g} n0 "
            f"({self.what}: a fraction {self.above(minimum):.3g} reaches it); a fiber "
            f"needs that length to keep a slip-link"
        )


def sample_lengths(
    rng: np.random.Generator,
    n: int,
    mean: float,
    dist: str,
    cv: float = 0.0,
    file_lengths=None,
    minimum: float = 0.0,
) -> np.ndarray:
    """``n`` rod lengths (n,) in n0.

    ``dist``:

    * ``"fixed"``: ``np.full(n, mean)``, nothing drawn from ``rng`` (old runs stay
      bitwise). ``cv`` and ``minimum`` are not used; the caller's validation of
      ``network.n_t`` applies.
    * ``"weibull"``: shape ``k`` from ``cv`` (:func:`weibull_shape`),
      scale ``mean/Gamma(1 + 1/k)``.
    * ``"lognormal"``: ``ln l ~ N(mu, sigma^2)``, ``sigma^2 = ln(1 + cv^2)``,
      ``mu = ln(mean) - sigma^2/2``.
    * ``"file"``: ``file_lengths``, an array of lengths or a ``(values, counts)``
      histogram, sampled with replacement with weights proportional to the counts;
      ``mean`` and ``cv`` are not used.

    ``cv = 0`` with ``"weibull"``/``"lognormal"`` is ``"fixed"`` (all ``mean``,
    nothing drawn). Lengths below ``minimum`` are drawn again (rejection: the
    result follows the distribution truncated at ``minimum``; its parameters stay
    those of the untruncated one, so the realised mean is above ``mean``). Rounds
    draw ``n`` candidates first, then about ``remaining/acceptance`` (at most
    ``2^20``), and keep the accepted in order of drawing. Raises ValueError when the
    acceptance ``P(l >= minimum)`` is below 1e-3, or lengths remain after 1000 rounds.
    """
    if dist not in LENGTH_DISTS:
        raise ValueError(f"network.n_t_dist: expected one of {LENGTH_DISTS}, got {dist!r}")
    n = int(n)
    if dist == "fixed" or (dist != "file" and cv == 0):
        return np.full(n, float(mean))
    law = LengthLaw(dist, mean, cv, file_lengths)
    accept = law.above(minimum)
    if dist == "file":
        values, p = law.values, law.p

        def draw(m):
            return values[rng.choice(values.size, size=m, p=p)]

    elif dist == "weibull":
        k, scale = law.k, law.scale

        def draw(m):
            return scale * rng.weibull(k, size=m)

    else:
        mu, sigma = law.mu, law.sigma

        def draw(m):
            return rng.lognormal(mu, sigma, size=m)

    too_few = ValueError(f"{law.key}: {law.too_short(minimum)}")
    if accept < MIN_ACCEPTANCE:
        raise too_few
    out = np.empty(n)
    filled = 0
    for rounds in range(MAX_ROUNDS):
        if filled == n:
            break
        remaining = n - filled
        size = (
            remaining
            if rounds == 0
            else max(remaining, min(ROUND_CAP, math.ceil(1.2 * remaining / accept) + 16))
        )
        kept = draw(size)
        kept = kept[kept >= minimum][:remaining]
        out[filled : filled + kept.size] = kept
        filled += kept.size
    if filled < n:
        raise too_few
    return out


def length_stats(lengths) -> dict:
    """Averages of ``lengths`` (n,), any unit: ``number_average = sum l/N``,
    ``weight_average = sum l^2/sum l``, ``cv = std/mean`` (population std, ddof 0),
    ``min``, ``max``, ``count`` (int)."""
    lengths = np.asarray(lengths, dtype=float).ravel()
    if lengths.size == 0:
        raise ValueError("length_stats: no lengths")
    mean = float(lengths.mean())
    return {
        "number_average": mean,
        "weight_average": float(np.sum(lengths * lengths) / np.sum(lengths)),
        "cv": float(lengths.std() / mean),
        "min": float(lengths.min()),
        "max": float(lengths.max()),
        "count": int(lengths.size),
    }


# --------------------------------------------------------------------------------
# the length file


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def read_length_file(path) -> tuple[np.ndarray, np.ndarray]:
    """Measured lengths (n0) from a text/CSV file: (values (k,), counts (k,)).

    One length per line (count 1 each), or ``length,count`` rows (a histogram; the
    counts may be non-integer weights, at least one > 0). Fields are separated by a
    comma, or else by white space. Blank lines and lines starting with ``#`` are
    skipped, and so is a header whose first field is a word (no digit), if it is the
    first other line. Every problem (missing or unreadable file, a non-numeric field,
    a length <= 0 or not finite, a negative count, all counts 0, 1- and 2-column rows
    mixed, no lengths) raises ValueError with one line naming the file and, where
    there is one, the line: ``lengths.csv: line 3: expected a length or
    length,count, got 'abc'``.
    """
    name = os.fspath(path)
    try:
        if not stat.S_ISREG(os.stat(path).st_mode) and not os.path.isdir(path):
            # a device or a FIFO (/dev/zero): its read, or its open, would never end
            raise ValueError(f"{name}: cannot read the length file (a device or FIFO)")
        with open(path, encoding="utf-8-sig") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ValueError(f"{name}: cannot read the length file ({reason})") from None
    values, counts = [], []
    columns = None
    first = True
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")] if "," in line else line.split()
        where = f"{name}: line {number}"
        # a header is words: a first field with a digit in it ("1O", "12,5") is a
        # mistyped length, reported as such rather than skipped
        if first and _number(fields[0]) is None and not any(c.isdigit() for c in fields[0]):
            first = False
            continue  # a header
        first = False
        parsed = [_number(f) for f in fields]
        if len(fields) > 2 or any(x is None for x in parsed):
            raise ValueError(f"{where}: expected a length or length,count, got {line!r}")
        if columns is None:
            columns = len(fields)
        elif len(fields) != columns:
            raise ValueError(
                f"{where}: {len(fields)} field(s) after {columns}-field rows "
                f"(either one length per line or length,count on every line), got {line!r}"
            )
        value = parsed[0]
        count = parsed[1] if columns == 2 else 1.0
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{where}: expected a positive length, got {fields[0]!r}")
        if not (math.isfinite(count) and count >= 0):
            raise ValueError(f"{where}: expected a count >= 0, got {fields[1]!r}")
        values.append(value)
        counts.append(count)
    if not values:
        raise ValueError(f"{name}: no lengths in the file")
    counts = np.array(counts)
    if counts.sum() <= 0:
        raise ValueError(f"{name}: all counts are 0")
    return np.array(values), counts
