"""The words every module shares: stages, units and the observables of a sample.

Each is defined here once and read from here by the engine (the stage numbers it
writes), the writer (each observable's unit and description in the file), the
reader API and the exporter (column names and order), the sweep summary (its
columns' units), the plots (axis units), the config schema (units of its keys) and
the documentation (``docs/output.md``'s tables, regenerated with
``python -m fibernet.vocabulary docs/output.md``). Nothing here imports the rest of
fibernet, so any module may import it.
"""

from __future__ import annotations

import enum
import itertools
import sys
from dataclasses import dataclass
from typing import NamedTuple

__all__ = [
    "Stage",
    "STAGES",
    "Unit",
    "UNITS",
    "Observable",
    "OBSERVABLES",
    "DIAGNOSTICS",
    "observable",
    "ordered",
    "column_names",
]


# --------------------------------------------------------------------------
# stages
# --------------------------------------------------------------------------


class Stage(enum.IntEnum):
    """The protocol stages in order; the number is what files store (the ``stage``
    observable, a snapshot's ``stage`` attribute), the lower-case name what the engine,
    its checkpoints and the progress lines use (``Stage.COMPRESS.label == "compress"``)."""

    RELAX = 0
    COMPRESS = 1
    HOLD = 2

    @property
    def label(self) -> str:
        return self.name.lower()


STAGES: tuple[str, ...] = tuple(s.label for s in Stage)  # ("relax", "compress", "hold")


# --------------------------------------------------------------------------
# units
# --------------------------------------------------------------------------


class Unit(NamedTuple):
    """``text``: as written in files, configs and docs; ``latex``: for figure labels."""

    text: str
    latex: str
    meaning: str = ""


# The model's reduced units (docs/output.md#units): the scales are set by the
# reference parameters k_e, zeta, r0 and n0 of the config.
UNITS: dict[str, Unit] = {
    "length": Unit("r0", r"$r_0$", "reference strand length"),
    "time": Unit(
        "zeta n0/k_e", r"$\zeta n_0/k_e$", "friction `zeta`, fiber fraction `n0`, spring `k_e`"
    ),
    "fraction": Unit("n0", r"$n_0$", "reference fiber fraction of a strand"),
    "energy": Unit("k_e r0^2/n0", r"$k_e r_0^2/n_0$"),
    "stress": Unit(
        "k_e/(n0 r0)", r"$k_e/(n_0 r_0)$", "energy per volume, `k_e r0^2/n0` per `r0^3`"
    ),
    "force": Unit("k_e r0/n0", r"$k_e r_0/n_0$"),
    "rate": Unit("k_e/(zeta n0)", r"$k_e/(\zeta n_0)$", "strain per unit time"),
    "density": Unit("r0^-3", r"$r_0^{-3}$", "per unit volume"),
    "dimensionless": Unit("1", "1", "ratios and counts"),
    "wall": Unit("s", "s", "seconds"),
}

LENGTH = UNITS["length"].text
TIME = UNITS["time"].text
FRACTION = UNITS["fraction"].text
ENERGY = UNITS["energy"].text
STRESS = UNITS["stress"].text
FORCE = UNITS["force"].text
RATE = UNITS["rate"].text
DENSITY = UNITS["density"].text
DIMENSIONLESS = UNITS["dimensionless"].text
WALL = UNITS["wall"].text


# --------------------------------------------------------------------------
# observables
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Observable:
    """One entry of a sample (``/observables/<name>`` in the file).

    ``unit`` and ``description`` are stored with its values; ``shape`` is the shape of
    one sample as documented (``B``: the bins of the Z histogram).
    """

    unit: str
    description: str
    shape: str = "()"


# The physical observables every sample holds, in the order of the CSV export's and
# the DataFrame's columns (stage and d_over_d0 first). The engine makes them
# (engine.Simulation.sample), the writer stores each with its unit and description.
OBSERVABLES: dict[str, Observable] = {
    "stage": Observable(
        DIMENSIONLESS, "protocol stage: " + ", ".join(f"{int(s)} {s.label}" for s in Stage)
    ),
    "d_over_d0": Observable(
        DIMENSIONLESS,
        "box length along the compression axis over its value at the start of compression",
    ),
    "edges": Observable(
        LENGTH, "box edge lengths (x, y, z) of the orthorhombic periodic box", "(3,)"
    ),
    "stress": Observable(
        STRESS,
        "stress tensor sigma_ab of the network, energy per volume (k_e r0^2/n0 per r0^3)",
        "(3, 3)",
    ),
    "sigma_c": Observable(
        STRESS,
        "compressive stress along the compression axis, positive in compression "
        "(k_e r0^2/n0 per r0^3)",
    ),
    "energy_stretch": Observable(
        ENERGY, "total stretching (spring) energy of all strands and dangling ends"
    ),
    "energy_bend": Observable(ENERGY, "total bending energy of all fibers"),
    "nodes": Observable(DIMENSIONLESS, "number of slip-links (nodes)"),
    "fibers_active": Observable(DIMENSIONLESS, "number of fibers carrying at least one slip-link"),
    "Z_mean": Observable(DIMENSIONLESS, "mean number of slip-links per fiber"),
    "Z_hist": Observable(
        DIMENSIONLESS,
        "Z_hist[z] = number of fibers with z slip-links; the last bin counts that many or more",
        "(B,)",
    ),
    "removals": Observable(DIMENSIONLESS, "slip-links removed since the previous sample"),
    "creations": Observable(DIMENSIONLESS, "slip-links created since the previous sample"),
    "rejected": Observable(
        DIMENSIONLESS, "rejected slip-link creation/removal attempts since the previous sample"
    ),
    "orientation": Observable(
        DIMENSIONLESS,
        "fiber orientation tensor a2 = sum_j r_j u_j u_j / sum_j r_j over all strands "
        "(u_j: unit strand vector, r_j: its length), trace 1; a_zz along the press axis",
        "(3, 3)",
    ),
    "press_force": Observable(
        FORCE,
        "force on the mold: sigma_c L_x L_y, the compressive stress over the box cross-section",
    ),
    "strain_rate": Observable(
        RATE,
        "instantaneous Hencky biaxial strain rate of the box, positive in compression "
        "(d ln L_x/dt; 0 outside compression; in force mode the rate the controller set)",
    ),
    "press_work": Observable(
        ENERGY,
        "work done by the press on the network since the stage began, "
        "W = integral of V sigma : kappa dt = 2 integral of sigma_c V d(eps_b), summed step by "
        "step (eps_b the Hencky biaxial strain ln L_x; 0 in relaxation and hold)",
    ),
    "wall_time": Observable(WALL, "wall-clock seconds since the start of the run"),
}

# Diagnostics of the dynamics that the engine writes with every sample: known (so
# they get a unit and a description), but not physical observables; in tables they
# follow the observables, by name.
DIAGNOSTICS: dict[str, Observable] = {
    "unmatched": Observable(
        DIMENSIONLESS,
        "slip-link creation attempts since the previous sample that found no strand within "
        "the cutoff",
    ),
    "sliding_fraction": Observable(
        DIMENSIONLESS,
        "fraction of the 2 x nodes (slip-link, fiber) contacts whose fiber slid in the last "
        "time step",
    ),
    "yield_fraction": Observable(
        DIMENSIONLESS,
        "fraction of the slip-links that yielded (moved non-affinely) in the last time step",
    ),
}

_UNKNOWN = Observable("", "")
# observables whose axes are the box's x, y, z (others get numeric column suffixes)
_SPATIAL = ("edges", "stress", "orientation")
_AXES = "xyz"


def observable(name: str) -> Observable:
    """The registry's entry for ``name``; unit and description ``""`` for a name it does
    not know (such names are still written)."""
    return OBSERVABLES.get(name) or DIAGNOSTICS.get(name, _UNKNOWN)


def ordered(names) -> list[str]:
    """``names`` in table order: the observables in :data:`OBSERVABLES`' order, then
    every other name (diagnostics included) alphabetically."""
    rank = {k: i for i, k in enumerate(OBSERVABLES)}
    return sorted(names, key=lambda k: (rank.get(k, len(rank)), k))


def column_names(name: str, shape: tuple) -> list[str]:
    """One column per element of an observable of per-sample ``shape``, in C order:
    ``sigma_c``; ``edges_x``; ``stress_xy`` (row x, column y); ``Z_hist_3``; an
    observable of shape ``(2, 4)`` gives ``name_0_3``."""
    if not shape:
        return [name]
    index = list(itertools.product(*(range(d) for d in shape)))
    if name in _SPATIAL and all(d == 3 for d in shape):
        return [f"{name}_{''.join(_AXES[i] for i in idx)}" for idx in index]
    return [f"{name}_{'_'.join(map(str, idx))}" for idx in index]


# --------------------------------------------------------------------------
# documentation
# --------------------------------------------------------------------------

_BEGIN = "<!-- generated by fibernet.vocabulary: {name}; do not edit by hand -->"
_END = "<!-- end of {name} -->"


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    cells = [head] + rows
    width = [max(len(r[i]) for r in cells) for i in range(len(head))]
    out = ["| " + " | ".join(c.ljust(w) for c, w in zip(r, width)) + " |" for r in cells]
    out.insert(1, "|" + "|".join("-" * (w + 2) for w in width) + "|")
    return out


def markdown() -> dict[str, str]:
    """The generated tables of ``docs/output.md``: {block name: markdown}."""
    quantities = {
        "length": "length",
        "time": "time",
        "fraction": "fiber fraction n",
        "energy": "energy",
        "stress": "stress",
        "dimensionless": "dimensionless",
        "wall": "wall-clock time",
    }
    units = _table(
        ["quantity", "unit string", "meaning"],
        [[q, f"`{UNITS[k].text}`", UNITS[k].meaning] for k, q in quantities.items()],
    )

    def rows(table):
        return [[f"`{name}`", o.shape, o.unit, o.description] for name, o in table.items()]

    head = ["name", "shape", "unit", "meaning"]
    return {
        "units": "\n".join(units),
        "observables": "\n".join(_table(head, rows(OBSERVABLES))),
        "diagnostics": "\n".join(_table(head, rows(DIAGNOSTICS))),
    }


def regenerate(text: str) -> str:
    """``text`` (a docs page) with every generated block replaced by its current form."""
    for name, block in markdown().items():
        begin, end = _BEGIN.format(name=name), _END.format(name=name)
        if begin not in text:
            continue
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
        text = f"{head}{begin}\n{block}\n{end}{tail}"
    return text


if __name__ == "__main__":
    # python -m fibernet.vocabulary docs/output.md: rewrite the page's generated tables
    for page in sys.argv[1:]:
        with open(page, encoding="utf-8") as fh:
            old = fh.read()
        new = regenerate(old)
        if new != old:
            with open(page, "w", encoding="utf-8") as fh:
                fh.write(new)
