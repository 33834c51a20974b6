"""The configuration schema: every key of a run's TOML with its kind, default, unit,
allowed values and meaning (:data:`SCHEMA`, by key :data:`FIELDS`), the sections
(:data:`SECTIONS`), the keys that do not change results (:data:`RESULT_NEUTRAL_KEYS`)
and the constraints between keys (:data:`CROSS_CHECKS`).

The single source of truth: the defaults, the validation (:mod:`fibernet.config`)
and the reference in ``docs/config.md`` all come from it, so a key added here is
documented and checked without further edits. Reduced units throughout: length
``r0``, energy ``k_e r0^2/n0``, time ``zeta n0/k_e``; wall-clock settings
(``output.*_every``) in seconds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from .tomltext import toml_value
from .vocabulary import DENSITY, ENERGY, FORCE, FRACTION, LENGTH, RATE, STRESS, TIME, WALL


@dataclass(frozen=True)
class Range:
    """Allowed interval of a numeric key; ``None`` leaves that side unbounded."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def contains(self, x: float) -> bool:
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            return False
        if self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi):
            return False
        return True

    @property
    def text(self) -> str:
        if self.lo is not None and self.hi is not None:
            left = "(" if self.lo_open else "["
            right = ")" if self.hi_open else "]"
            return f"in {left}{self.lo}, {self.hi}{right}"
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {self.lo}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {self.hi}"
        return "any"


# Value kinds understood by the validator.
INT, FLOAT, STR, FLOATS, OPT_FLOAT, BOOL = "int", "float", "str", "floats", "opt_float", "bool"
# a string among ``choices`` or an array of ``length`` floats in ``range`` (an
# orientation: a named distribution or a tensor's diagonal)
STR_OR_FLOATS = "str_or_floats"
# any string: a file name, "" for none (relative names are taken from the config
# file's directory by load_config)
PATH = "path"


@dataclass(frozen=True)
class Field:
    """One configuration key.

    ``key`` is the dotted path (``"model.F_y"``; top-level keys have no dot).
    For ``FLOATS`` the range applies to every element and ``length`` (if not
    ``None``) fixes the array length. ``default_from`` names the key whose
    resolved value is used when this one is absent. ``neutral`` marks a key that
    changes how a run is carried out but not one bit of what it computes (results
    do not depend on the thread count; the invariant checks and the wall-clock
    cadences only read the state): a run may be resumed, and a sweep point's file
    counts as its result, with other values of it.
    """

    key: str
    kind: str
    default: Any
    unit: str
    doc: str
    range: Range | None = None
    choices: tuple[str, ...] = ()
    length: int | None = None
    default_from: str | None = None
    neutral: bool = False

    @property
    def section(self) -> str:
        return self.key.rpartition(".")[0]

    @property
    def name(self) -> str:
        return self.key.rpartition(".")[2]

    @property
    def type_text(self) -> str:
        if self.kind == STR:
            return "string"
        if self.kind == FLOATS:
            return f"array of {self.length} floats" if self.length else "array of floats"
        if self.kind == OPT_FLOAT:
            return "float, optional"
        if self.kind == STR_OR_FLOATS:
            return f"string or array of {self.length} floats"
        if self.kind == PATH:
            return "file name"
        return self.kind

    @property
    def default_text(self) -> str:
        if self.default_from is not None:
            return f"= {self.default_from}"
        if self.default is None:
            return "absent"
        return toml_value(self.default)


_POS = Range(lo=0, lo_open=True)
# the force controller's gain, updating every step (docs/model.md, "The force press":
# measured stability limit and tracking on the quickstart system)
GAIN_DEFAULT = 3.0
_NONNEG = Range(lo=0)
_TIME = TIME
_ENERGY = ENERGY
_FORCE = FORCE

SECTIONS: dict[str, str] = {
    "": "Top-level keys.",
    "box": "Periodic simulation box.",
    "network": "Initial fiber network.",
    "model": "Slip-link model parameters.",
    "numerics": "Integration and bookkeeping.",
    "relax": "Relaxation stage before compression; it ends at `t_max` or once the network has settled.",
    "compress": "Compression stage: the press closes at a constant Hencky strain rate, at a "
    "constant speed, or holds a compressive stress (`mode`).",
    "hold": "Optional hold stage at `d_final` after compression.",
    "output": "Snapshots, checkpoints and progress logging.",
    "material": "Optional: the fiber and matrix of a real charge, for results in physical units "
    "(docs/units.md). All four keys or none; they change no number the run computes.",
}

SCHEMA: tuple[Field, ...] = (
    Field(
        "seed",
        INT,
        0,
        "-",
        "Random seed; the whole run is reproducible from it.",
        Range(0, 2**32 - 1),
    ),
    # Numba's np.random.seed() takes a uint32, hence the upper bound above.
    Field("box.L", FLOAT, 16.0, LENGTH, "Edge of the initial cubic box.", _POS),
    Field(
        "network.n_t",
        FLOAT,
        10.0,
        FRACTION,
        "Fiber length: total strand content n summed along one fiber.",
        Range(lo=1.0, lo_open=True),
    ),
    Field(
        "network.strand_density",
        FLOAT,
        10.0,
        DENSITY,
        "Strands (dangling ends included) per unit volume before relaxation.",
        _POS,
    ),
    Field(
        "network.orientation",
        STR_OR_FLOATS,
        "isotropic",
        "-",
        'Rod directions: `"isotropic"` (uniform on the sphere, the paper), `"planar"` '
        "(uniform in the xy plane, normal to the press axis z), or the diagonal "
        "`[a_xx, a_yy, a_zz]` of the orientation tensor (non-negative, trace 1; within 0.02 "
        "it is divided by its trace, with a warning): directions "
        "from the angular central Gaussian distribution with that second moment.",
        _NONNEG,
        choices=("isotropic", "planar"),
        length=3,
    ),
    Field(
        "network.n_t_dist",
        STR,
        "fixed",
        "-",
        'Fiber-length distribution: `"fixed"` (every fiber `n_t`), `"weibull"` or '
        '`"lognormal"` with number-average `n_t` and coefficient of variation `n_t_cv`. '
        "Lengths below `2 model.end_window[0]` (too short to keep a slip-link) are drawn "
        "again; the realised averages are reported.",
        choices=("fixed", "weibull", "lognormal"),
    ),
    Field(
        "network.n_t_cv",
        FLOAT,
        0.0,
        "-",
        "Coefficient of variation (std/mean) of the fiber length for `n_t_dist` "
        '`"weibull"` or `"lognormal"`; at most 3 (measured LFT charges lie near 0.3 to 1.5; '
        "beyond 3 the longest fibers of even a small charge are hundreds of boxes long).",
        Range(0, 3),
    ),
    Field(
        "network.n_t_file",
        PATH,
        "",
        FRACTION,
        "Measured fiber lengths instead of a distribution: a file with one length (in n0) "
        "per line, or `length,count` rows (a histogram), sampled with replacement; the path "
        "relative to the config file (given with `--set`, or in a dict from Python, "
        "relative to the working directory). Blank lines, `#` comments and a first line "
        "of words (a header such as `length,count`) are skipped. The fiber count then "
        "follows from the number-average of the lengths drawn (`n_t` is not used). "
        "The run stores the file's digest: a result of an edited file is not taken for "
        'one of the new lengths by `--resume` or a sweep. `""`: none.',
    ),
    Field(
        "model.k_e",
        FLOAT,
        1.0,
        "reference",
        "Strand spring constant; its value sets the energy scale.",
        _POS,
    ),
    Field(
        "model.zeta",
        FLOAT,
        1.0,
        "reference",
        "Friction coefficient of a slip-link; its value sets the time scale.",
        _POS,
    ),
    Field("model.r0", FLOAT, 1.0, "reference", "Reference length.", _POS),
    Field("model.n0", FLOAT, 1.0, "reference", "Reference strand content.", _POS),
    Field(
        "model.zeta_s",
        FLOAT,
        0.2,
        "zeta",
        "Friction coefficient for fiber sliding through a slip-link.",
        _POS,
    ),
    Field("model.k_b", FLOAT, 5.0, _ENERGY, "Bending intensity.", _NONNEG),
    Field(
        "model.F_y",
        FLOAT,
        0.1,
        _FORCE,
        "Yield force: a slip-link moves only where the force on it exceeds this.",
        _NONNEG,
    ),
    Field(
        "model.F_y_slide",
        OPT_FLOAT,
        None,
        _FORCE,
        "Yield force for fiber sliding through a slip-link; `model.F_y` when absent.",
        _NONNEG,
        default_from="model.F_y",
    ),
    Field(
        "model.F_y_end",
        OPT_FLOAT,
        None,
        _FORCE,
        "Yield force for sliding through the end slip-link of a fiber (between its last "
        "strand and its dangling end); `model.F_y_slide` when absent.",
        _NONNEG,
        default_from="model.F_y_slide",
    ),
    Field(
        "model.yield_rule",
        STR,
        "gate",
        "-",
        'How a yield force acts: "gate" (the paper: move with the full force F when |F| > F_y, '
        'else not at all) or "bingham" (move with F - F_y F/|F| when |F| > F_y).',
        choices=("gate", "bingham"),
    ),
    Field(
        "model.stretch",
        STR,
        "paper",
        "-",
        'Stretch energy of a strand: "paper" = eq. 3 as printed, 0.5 k_e (r/n - r0/n0)^2 '
        '(stiffness k_e/n^2); "hookean" = 0.5 k_e n (r/n - r0/n0)^2 (stiffness k_e/n, an elastic '
        "rod of length proportional to n).",
        choices=("paper", "hookean"),
    ),
    Field(
        "model.end_window",
        FLOATS,
        (0.5, 1.5),
        FRACTION,
        "Dangling-end content window `[lo, hi]` with `0 < lo < hi`: an end longer than `hi` "
        "creates a slip-link, one shorter than `lo` releases its last slip-link.",
        _POS,
        length=2,
    ),
    Field(
        "model.contact_cutoff",
        FLOAT,
        1.0,
        LENGTH,
        "Search radius for the partner of a new slip-link.",
        _POS,
    ),
    Field("numerics.dt", FLOAT, 0.01, _TIME, "Time step.", _POS),
    Field(
        "numerics.n_min",
        FLOAT,
        0.05,
        FRACTION,
        "Smallest strand content any strand may reach; below `model.end_window[0]`.",
        _POS,
    ),
    Field(
        "numerics.topology_every",
        INT,
        10,
        "steps",
        "Time steps between topology passes (slip-link creation and removal). 10 changes "
        "sigma_c by < 0.5% against 1 (docs/model.md) at a fraction of the cost.",
        Range(lo=1),
    ),
    Field(
        "numerics.renumber_every",
        INT,
        0,
        "steps",
        "Steps between renumberings of the slip-link ids in the order of the fibers (0: "
        "never). Slip-links made later take ids far from their fibers' others; in order "
        "again the fiber pass runs ~30 % faster on a 64^3 box (docs/performance.md). "
        "Changes no sigma_c, only the order of snapshot rows and, by round-off, the "
        "press's work.",
        _NONNEG,
    ),
    Field(
        "numerics.yield_cap",
        BOOL,
        True,
        "-",
        "Stop each implicit node and sliding step at the linearised yield surface instead of "
        "letting stiff links jump past it (docs/model.md: makes sigma_c converge in dt).",
    ),
    Field(
        "numerics.threads", INT, 0, "-", "Numba threads; 0 uses all cores.", _NONNEG, neutral=True
    ),
    Field(
        "numerics.check_every",
        INT,
        0,
        "steps",
        "Time steps between invariant checks; 0 never checks.",
        _NONNEG,
        neutral=True,
    ),
    Field("relax.t_max", FLOAT, 200.0, _TIME, "Maximum relaxation time.", _NONNEG),
    Field(
        "relax.t_min",
        FLOAT,
        20.0,
        _TIME,
        "Minimum relaxation time before settling is tested; at most `relax.t_max`.",
        _NONNEG,
    ),
    Field(
        "relax.tol",
        FLOAT,
        0.02,
        "-",
        "Relaxation stops once the relative changes of node count, mean coordination and "
        "stress norm between successive checks are all below this.",
        _POS,
    ),
    Field(
        "relax.sample_dt",
        FLOAT,
        5.0,
        _TIME,
        "Time between samples (and settling checks) during relaxation.",
        _POS,
    ),
    Field(
        "compress.mode",
        STR,
        "rate",
        "-",
        'How the press closes: `"rate"` at the constant Hencky biaxial rate `compress.rate` '
        '(the paper), `"speed"` at the constant closing speed `compress.speed` '
        '(L_z = L_z0 - speed t), or `"force"`: it holds the compressive stress '
        "`compress.sigma` (after a ramp of `compress.ramp`) and the gap follows from the "
        "network, the rate set by a controller no faster than `compress.rate`, until "
        '`d_final` or `compress.t_max` (docs/model.md, "The force press").',
        choices=("rate", "speed", "force"),
    ),
    Field(
        "compress.rate",
        FLOAT,
        1e-2,
        RATE,
        "Hencky biaxial strain rate: the transverse edges grow as exp(rate t) and the gap d "
        'shrinks as exp(-2 rate t), at constant volume. In `mode = "force"` the fastest '
        "rate the controller may set, closing or opening.",
        _POS,
    ),
    Field(
        "compress.speed",
        FLOAT,
        0.32,
        f"{LENGTH} per time unit",
        'Closing speed of the mold in `compress.mode = "speed"`: the box edge along z '
        "shrinks by this much per time unit (0.32 on the paper's box starts at the "
        "paper's rate 1e-2).",
        _POS,
    ),
    Field(
        "compress.sigma",
        FLOAT,
        0.5,
        STRESS,
        'The compressive stress sigma_c the press holds in `mode = "force"`.',
        _POS,
    ),
    Field(
        "compress.ramp",
        FLOAT,
        10.0,
        _TIME,
        'Time over which the target of `mode = "force"` rises linearly from 0 to '
        "`compress.sigma`; 0 asks for sigma at once.",
        _NONNEG,
    ),
    Field(
        "compress.gain",
        FLOAT,
        GAIN_DEFAULT,
        RATE,
        'Gain of the force controller (`mode = "force"`): the rate it sets per relative '
        "stress error, rate = gain (target - sigma_c)/sigma, clamped to +-`compress.rate`.",
        _POS,
    ),
    Field(
        "compress.control_every",
        INT,
        1,
        "steps",
        'Steps between updates of the force controller (`mode = "force"`); it acts on the '
        "mean sigma_c of those steps.",
        Range(1, 2**31 - 1),
    ),
    Field(
        "compress.t_max",
        FLOAT,
        200.0,
        _TIME,
        'Longest compression in `mode = "force"`: the stage ends at `d_final` or after this '
        "time, whichever comes first.",
        _POS,
    ),
    Field(
        "compress.sample_dt",
        FLOAT,
        1.0,
        _TIME,
        'Time between samples of the compression in `mode = "force"` (the other modes '
        "sample on `sample_dlnd`).",
        _POS,
    ),
    Field(
        "compress.d_final",
        FLOAT,
        0.3,
        "-",
        "Final compression ratio d/d0 (d: box edge along the compression axis).",
        Range(0, 1, lo_open=True, hi_open=True),
    ),
    Field(
        "compress.sample_dlnd",
        FLOAT,
        0.01,
        "-",
        "Sample spacing in the magnitude of ln(d/d0).",
        _POS,
    ),
    Field(
        "hold.t", FLOAT, 0.0, _TIME, "Hold time after compression; 0 skips the hold stage.", _NONNEG
    ),
    Field("hold.sample_dt", FLOAT, 1.0, _TIME, "Time between samples during the hold.", _POS),
    Field(
        "output.snapshots",
        FLOATS,
        (0.9, 0.7, 0.5),
        "-",
        "Values of d/d0 at which network snapshots are written; a snapshot is also always "
        "written after relaxation and at the end. `compress.d_final` in the list is the "
        "end, or, with a hold, the end of pressing (the final snapshot then follows the "
        "hold).",
        Range(0, 1, lo_open=True),
    ),
    Field(
        "output.checkpoint_every",
        FLOAT,
        300.0,
        f"{WALL} (wall)",
        "Wall-clock time between checkpoints; 0 disables periodic checkpoints.",
        _NONNEG,
        neutral=True,
    ),
    Field(
        "output.progress_every",
        FLOAT,
        5.0,
        f"{WALL} (wall)",
        "Wall-clock time between progress log lines without a terminal (batch jobs, "
        "sweep points; not the terminal bar's redraw); --progress-every overrides it.",
        _POS,
        neutral=True,
    ),
    # [material] (fibernet.material, docs/units.md): absent unless given, all four or
    # none. Neutral: the map only converts what a run stores, it changes no number
    Field(
        "material.fiber_diameter",
        OPT_FLOAT,
        None,
        "µm",
        "Fiber diameter D; with the fraction it sets r0 = b = pi D/(4 phi f), the mean "
        "contact spacing (Toll; f = 2/pi for a planar `network.orientation`, else pi/4).",
        _POS,
        neutral=True,
    ),
    Field(
        "material.fiber_modulus",
        OPT_FLOAT,
        None,
        "GPa",
        "Fiber Young's modulus E_f; sets the strand stiffness k_s = 48 E_f (pi D^4/64)/b^3.",
        _POS,
        neutral=True,
    ),
    Field(
        "material.fiber_fraction",
        OPT_FLOAT,
        None,
        "-",
        "Fiber volume fraction phi of the charge at d/d0 = 1.",
        Range(0, 1, lo_open=True, hi_open=True),
        neutral=True,
    ),
    Field(
        "material.matrix_viscosity",
        OPT_FLOAT,
        None,
        "Pa s",
        "Matrix viscosity eta at the processing temperature; sets the slip-link friction "
        "zeta = 4 pi eta b/(ln(b/D) + 1/2).",
        _POS,
        neutral=True,
    ),
)

FIELDS: dict[str, Field] = {f.key: f for f in SCHEMA}

# The keys that do not change results (``Field.neutral``), in schema order.
RESULT_NEUTRAL_KEYS: tuple[str, ...] = tuple(f.key for f in SCHEMA if f.neutral)


@dataclass(frozen=True)
class CrossCheck:
    """A constraint between keys; ``check`` returns an error message or ``None``."""

    key: str
    doc: str
    check: Callable[[Mapping[str, Any]], str | None]


def _check_n_min(v: Mapping[str, Any]) -> str | None:
    lo = v["model.end_window"][0]
    if v["numerics.n_min"] < lo:
        return None
    return f"expected a value < model.end_window[0] = {lo!r}, got {v['numerics.n_min']!r}"


def _check_t_min(v: Mapping[str, Any]) -> str | None:
    if v["relax.t_min"] <= v["relax.t_max"]:
        return None
    return f"expected a value <= relax.t_max = {v['relax.t_max']!r}, got {v['relax.t_min']!r}"


def _check_end_window(v: Mapping[str, Any]) -> str | None:
    lo, hi = v["model.end_window"]
    if lo < hi:
        return None
    return f"expected [lo, hi] with lo < hi, got [{lo!r}, {hi!r}]"


def _check_orientation(v: Mapping[str, Any]) -> str | None:
    a = v["network.orientation"]
    if isinstance(a, str):
        return None
    from .charges import check_orientation  # the one owner of what a tensor may be

    message = check_orientation(list(a))
    if message:
        return message
    if sum(x == 0.0 for x in a) >= 2:
        # every rod along one axis: parallel rods never cross, no network can be built
        return f"expected at most one zero component (rods all along one axis never cross), got {list(a)}"
    return None


def _check_material(v: Mapping[str, Any]) -> str | None:
    keys = [f.key for f in SCHEMA if f.section == "material"]
    missing = [k for k in keys if v[k] is None]
    if not missing or len(missing) == len(keys):
        return None
    return f"[material] needs all of its {len(keys)} keys or none; missing {', '.join(missing)}"


def _check_n_t_cv(v: Mapping[str, Any]) -> str | None:
    if v["network.n_t_cv"] > 0 and v["network.n_t_dist"] == "fixed":
        return 'needs network.n_t_dist = "weibull" or "lognormal" (the fixed length has cv 0)'
    return None


def _check_n_t_file(v: Mapping[str, Any]) -> str | None:
    if v["network.n_t_file"] and v["network.n_t_dist"] != "fixed":
        return 'a length file replaces network.n_t_dist: leave n_t_dist at "fixed"'
    return None


CROSS_CHECKS: tuple[CrossCheck, ...] = (
    CrossCheck(
        "network.orientation", "a tensor `network.orientation` has trace 1", _check_orientation
    ),
    CrossCheck(
        "network.n_t_cv",
        '`network.n_t_cv > 0` only with a `"weibull"` or `"lognormal"` `network.n_t_dist`',
        _check_n_t_cv,
    ),
    CrossCheck(
        "network.n_t_file",
        '`network.n_t_file` only with `network.n_t_dist = "fixed"`',
        _check_n_t_file,
    ),
    CrossCheck(
        "model.end_window", "`model.end_window[0] < model.end_window[1]`", _check_end_window
    ),
    CrossCheck("numerics.n_min", "`numerics.n_min < model.end_window[0]`", _check_n_min),
    CrossCheck("relax.t_min", "`relax.t_min <= relax.t_max`", _check_t_min),
    CrossCheck(
        "material.fiber_diameter", "`[material]` gives all four keys or none", _check_material
    ),
)
