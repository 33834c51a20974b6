"""From the model's reduced units to a real charge (docs/units.md): the one owner of the map.

A config's optional ``[material]`` section names the fiber and the matrix: diameter
``D`` (µm), Young's modulus ``E_f`` (GPa), volume fraction ``phi`` (at d/d0 = 1) and
matrix viscosity ``eta`` (Pa s). The orientation factor ``f`` of the contact
statistics is Toll's (:func:`fibernet.theory.orientation_factor`) for the run's own
``network.orientation``. In SI units:

* ``b = pi D / (4 phi f)``: mean contact spacing along a fiber (Toll 1998), the rest
  length ``r0`` of a strand;
* ``k_s = C E_f I / b^3`` with ``I = pi D^4/64`` and ``C = 48`` (:data:`BEAM_C`, a beam
  of span ``b``, simply supported at its contacts, loaded midway): the strand's
  stiffness, mapped onto the model strand's rest stiffness;
* ``zeta = 4 pi eta b / (ln(b/D) + 1/2)``: broadside slender-body drag of one strand
  length ``b`` of fiber, mapped onto the slip-link friction ``model.zeta``;
* stress unit ``S = k_s/b`` [Pa], time unit ``T = zeta/k_s`` [s], rate unit ``1/T``.

An order-of-magnitude map with the assumptions of docs/units.md, not a calibration.
Nothing here changes a run: the numbers computed are the same with or without
``[material]`` (its keys are ``neutral`` in the schema).
"""

from __future__ import annotations

import math

from . import theory

__all__ = [
    "BEAM_C",
    "DRAG_CONSTANT",
    "KEYS",
    "physical",
    "scales",
    "stored_scales",
    "sigma_c_MPa",
    "time_s",
    "rate_per_s",
    "summary",
]

# 48: midspan load on a simply supported beam (deflection F b^3 / (48 E I)); the
# contacts carry force but hardly any moment (crossing fibers turn about each other)
BEAM_C = 48.0
# the 1/2 of the broadside slender-body drag 4 pi eta L / (ln(L/D) + 1/2)
DRAG_CONSTANT = 0.5
# the [material] keys, all or none (schema.CROSS_CHECKS)
KEYS = (
    "material.fiber_diameter",
    "material.fiber_modulus",
    "material.fiber_fraction",
    "material.matrix_viscosity",
)


def physical(
    fiber_diameter: float,
    fiber_modulus: float,
    fiber_fraction: float,
    matrix_viscosity: float,
    orientation_factor: float,
) -> dict[str, float]:
    """The physical scales of one strand, in SI units.

    Args:
      fiber_diameter: ``D`` in µm.
      fiber_modulus: ``E_f`` in GPa.
      fiber_fraction: ``phi``, fiber volume fraction (dimensionless, 0 < phi < 1).
      matrix_viscosity: ``eta`` in Pa s.
      orientation_factor: Toll's ``f`` (``pi/4`` isotropic 3D, ``2/pi`` planar random).

    Returns:
      ``b`` [m] = pi D/(4 phi f); ``k_s`` [N/m] = 48 E_f (pi D^4/64)/b^3; ``zeta``
      [N s/m] = 4 pi eta b/(ln(b/D) + 1/2); ``stress`` [Pa] = k_s/b; ``time`` [s] =
      zeta/k_s; ``rate`` [1/s] = k_s/zeta.
    """
    D = fiber_diameter * 1e-6
    E_f = fiber_modulus * 1e9
    b = math.pi * D / (4.0 * fiber_fraction * orientation_factor)
    k_s = BEAM_C * E_f * (math.pi * D**4 / 64.0) / b**3
    zeta = 4.0 * math.pi * matrix_viscosity * b / (math.log(b / D) + DRAG_CONSTANT)
    return {
        "b": b,
        "k_s": k_s,
        "zeta": zeta,
        "stress": k_s / b,
        "time": zeta / k_s,
        "rate": k_s / zeta,
    }


def _rest_stiffness(model) -> float:
    """The model strand's spring constant d^2u/dr^2 at n = n0 (``model.stretch``:
    ``"paper"`` k_e/n^2, ``"hookean"`` k_e/n), in the config's own numbers: the model's
    counterpart of ``k_s``. Both are ``k_e`` at ``n0 = 1``, every shipped config."""
    n = model.n0 if model.stretch == "hookean" else model.n0**2
    return model.k_e / n


def scales(cfg) -> dict[str, float] | None:
    """What one unit of the numbers a run stores is physically; None without ``[material]``.

    ``cfg``: a :class:`fibernet.config.Config`. Returns ``length_m`` (metres per
    length unit, ``b/r0``), ``stress_Pa`` (pascals per stress unit, ``S/(k/r0)``),
    ``time_s`` (seconds per time unit, ``T/(zeta/k)``) and ``rate_per_s``
    (``1/time_s``: a stored rate times it is in 1/s), with ``k`` the model strand's
    rest stiffness (``k_e/n0`` in the units table; ``k_e`` at the default n0 = 1) and
    ``r0``, ``zeta`` the config's reference values; at the defaults (all 1) they are
    ``b``, ``S``, ``T`` and ``1/T`` of :func:`physical`. Also ``b_m``, ``k_s_N_per_m``,
    ``zeta_Ns_per_m`` and ``orientation_factor``, the inputs of the map.
    """
    mat = getattr(cfg, "material", None)
    if mat is None or mat.fiber_diameter is None:
        return None
    # network.orientation is read defensively: configs of other fibernet versions may
    # lack it (then the paper's isotropic network)
    f = theory.orientation_factor(getattr(cfg.network, "orientation", None))
    p = physical(mat.fiber_diameter, mat.fiber_modulus, mat.fiber_fraction, mat.matrix_viscosity, f)
    k = _rest_stiffness(cfg.model)
    r0, zeta = cfg.model.r0, cfg.model.zeta
    time_s = p["time"] / (zeta / k)
    return {
        "length_m": p["b"] / r0,
        "stress_Pa": p["stress"] / (k / r0),
        "time_s": time_s,
        "rate_per_s": 1.0 / time_s,
        "b_m": p["b"],
        "k_s_N_per_m": p["k_s"],
        "zeta_Ns_per_m": p["zeta"],
        "orientation_factor": f,
    }


def stored_scales(config_toml: str, source: str) -> dict[str, float] | None:
    """:func:`scales` of a file's stored config text; None when it has no
    ``[material]`` table (or no TOML), decided on the parsed text alone, so that a file
    without one takes exactly the path it took before the map existed. A ``[material]`` that does
    not validate raises :class:`fibernet.config.ConfigError` naming ``source``."""
    from .config import Config, tomllib

    try:
        raw = tomllib.loads(config_toml)
    except ValueError:  # no TOML at all: no [material] either, and exports went on before
        return None
    if "material" not in raw:
        return None
    return scales(Config.from_toml(config_toml, source))


def sigma_c_MPa(sigma_c, s: dict[str, float]):
    """A stored stress (``sigma_c``; scalar or array) in MPa."""
    return sigma_c * (s["stress_Pa"] * 1e-6)


def time_s(t, s: dict[str, float]):
    """A stored time (or time step) in seconds."""
    return t * s["time_s"]


def rate_per_s(rate, s: dict[str, float]):
    """A stored rate (``compress.rate``, the biaxial Hencky rate) in 1/s."""
    return rate * s["rate_per_s"]


def summary(cfg, sigma_c: float | None = None, d_over_d0: float | None = None) -> str:
    """One line of the physical scales of ``cfg`` (``""`` without ``[material]``), the
    words of ``fibernet inspect`` and of the run summary: ``sigma_c`` in MPa (when
    given, at ``d_over_d0``), r0 = b, the stress and time units (what one stored unit is),
    ``compress.rate`` in 1/s."""
    s = scales(cfg)
    if s is None:
        return ""
    parts = []
    if sigma_c is not None:
        at = "" if d_over_d0 is None else f" at d/d0 = {d_over_d0:.4f}"
        parts.append(f"sigma_c = {sigma_c_MPa(sigma_c, s):.4g} MPa{at}")
    parts += [
        f"r0 = b = {s['b_m'] * 1e6:.4g} um",
        f"stress unit {s['stress_Pa'] * 1e-6:.4g} MPa",
        f"time unit {s['time_s']:.4g} s",
        f"rate {rate_per_s(cfg.compress.rate, s):.4g} 1/s",
    ]
    return ", ".join(parts)
