"""An independent conformance check of HDF5 files against H5MD 1.1.

Written from the specification (https://www.nongnu.org/h5md/h5md.html, version
1.1.0, and its units module https://www.nongnu.org/h5md/modules/units.html),
not from fibernet's writer: it knows nothing of ``/fibernet`` and checks only
what H5MD prescribes.

    violations = check("run.h5")     # [] when the file conforms

Each violation is one readable line naming the HDF5 path and the rule.

Rules checked (section names of the specification in brackets):

* [H5MD root level] ``h5md`` is a group; ``particles``, ``observables``,
  ``connectivity``, ``parameters`` are groups where present.
* [H5MD metadata] ``h5md@version``: Integer, rank 1, size 2, equal to the
  expected version; ``h5md/author@name`` and ``h5md/creator@name``,
  ``@version``: fixed-length strings of scalar dataspace; ``author@email``
  likewise where present and of the form ``x@y.z``.
* [Modules] every ``h5md/modules/<m>@version`` is Integer[2]; with the
  ``units`` module, ``@system`` is a scalar variable-length string and every
  ``unit`` attribute a scalar variable-length ASCII string.
* [Time-dependent data] an element group holds ``step`` and ``value``
  (``time`` optional). Explicit mode: ``step`` Integer[variable], ``time``
  Float or Integer of the same length, both in increasing order, and the first
  dimension of ``value`` equal to that length. Fixed mode: ``step`` and ``time``
  scalar, ``offset`` attributes of matching type. ``value`` has an extendible
  first dimension (``[variable]``).
* [Particles group] every subgroup holds ``box``. ``position``, ``image``,
  ``velocity``, ``force``: ``[variable][N][D]`` (``[N][D]`` if
  time-independent) of Float or Integer; ``mass`` Float, ``species``
  Enumeration or Integer, ``id`` Integer, ``charge`` Integer or Float, all
  ``[variable][N]`` / ``[N]``; one ``N`` per subgroup. ``image`` needs
  ``position`` and shares its ``step``/``time`` by hard link. ``id`` values are
  unique within each frame, except entries equal to a user-defined fill value
  (placeholders for absent particles).
* [Simulation box] ``box@dimension`` Integer scalar; ``box@boundary``
  fixed-length strings, rank 1, size ``D``, each ``periodic`` or ``none``;
  ``edges`` present unless all boundaries are ``none``; ``edges`` is ``D`` or
  ``D x D`` (per frame if time-dependent) of Float or Integer; a
  time-dependent box shares ``step``/``time`` with ``position`` by hard link.
* [Observables group] every member is an element (dataset, or time-dependent
  group) or a group of such.
* [Connectivity group] every element is Integer with a ``particles_group``
  object reference to a group under ``/particles``.
* [Units] a ``unit`` attribute, where present, is a scalar string.
"""

from __future__ import annotations

import os
import re

import h5py
import numpy as np

__all__ = ["check"]

# element name -> (rank of one particle's item, allowed type classes)
_PARTICLE_ELEMENTS = {
    "position": (1, ("float", "integer")),
    "image": (1, ("float", "integer")),
    "velocity": (1, ("float", "integer")),
    "force": (1, ("float", "integer")),
    "mass": (0, ("float",)),
    "species": (0, ("enum", "integer")),
    "id": (0, ("integer",)),
    "charge": (0, ("integer", "float")),
}

_CLASS_NAMES = {
    h5py.h5t.INTEGER: "integer",
    h5py.h5t.FLOAT: "float",
    h5py.h5t.STRING: "string",
    h5py.h5t.ENUM: "enum",
    h5py.h5t.COMPOUND: "compound",
    h5py.h5t.REFERENCE: "reference",
}


def check(target, expect_version=(1, 1)) -> list[str]:
    """Violations of H5MD found in ``target`` (a path or an open ``h5py.File``)."""
    if isinstance(target, (str, os.PathLike)):
        with h5py.File(target, "r", locking=False) as f:
            return _Checker(f, expect_version).run()
    return _Checker(target, expect_version).run()


# -- type helpers ----------------------------------------------------------


def _type_class(tid) -> str:
    return _CLASS_NAMES.get(tid.get_class(), f"class {tid.get_class()}")


def _attr(obj, name):
    """(type id, dataspace id) of an attribute."""
    aid = obj.attrs.get_id(name)
    return aid.get_type(), aid.get_space()


def _is_scalar(space) -> bool:
    return space.get_simple_extent_type() == h5py.h5s.SCALAR


def _text(value) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    return str(value)


def _increasing(a: np.ndarray) -> bool:
    return a.size < 2 or bool(np.all(np.diff(a) >= 0))


class _Checker:
    def __init__(self, f: h5py.File, expect_version):
        self.f = f
        self.expect_version = tuple(expect_version)
        self.out: list[str] = []
        self.vl_units = False

    def bad(self, where: str, what: str) -> None:
        self.out.append(f"{where}: {what}")

    def run(self) -> list[str]:
        f = self.f
        if not isinstance(f.get("h5md"), h5py.Group):
            self.bad("/h5md", "required group missing (H5MD root level)")
        else:
            self.check_metadata(f["h5md"])
        for name in ("particles", "observables", "connectivity", "parameters"):
            if name in f and not isinstance(f[name], h5py.Group):
                self.bad(f"/{name}", "must be a group (H5MD root level)")
        if isinstance(f.get("particles"), h5py.Group):
            for g in f["particles"].values():
                if isinstance(g, h5py.Group):
                    self.check_particle_group(g)
                else:
                    self.bad(g.name, "a particles subgroup must be a group")
        if isinstance(f.get("observables"), h5py.Group):
            self.check_observables(f["observables"])
        if isinstance(f.get("connectivity"), h5py.Group):
            self.check_connectivity(f["connectivity"])
        for tree in ("particles", "observables", "connectivity"):
            if isinstance(f.get(tree), h5py.Group):
                f[tree].visititems(self.check_units)
        return self.out

    # -- /h5md -----------------------------------------------------------

    def check_metadata(self, h5md: h5py.Group) -> None:
        if "version" not in h5md.attrs:
            self.bad("/h5md", "attribute 'version' missing (H5MD metadata)")
        else:
            tid, space = _attr(h5md, "version")
            v = np.asarray(h5md.attrs["version"])
            if _type_class(tid) != "integer" or _is_scalar(space) or space.shape != (2,):
                self.bad(
                    "/h5md",
                    f"attribute 'version' must be Integer[2], got {_type_class(tid)} "
                    f"of shape {() if _is_scalar(space) else space.shape}",
                )
            elif tuple(int(x) for x in v) != self.expect_version:
                self.bad(
                    "/h5md",
                    f"version is {tuple(int(x) for x in v)}, expected {self.expect_version}",
                )
        for group, names in (("author", ("name",)), ("creator", ("name", "version"))):
            g = h5md.get(group)
            if not isinstance(g, h5py.Group):
                self.bad(f"/h5md/{group}", "required group missing (H5MD metadata)")
                continue
            for name in names:
                self.fixed_string(g, name, required=True)
            if group == "author" and "email" in g.attrs:
                if self.fixed_string(g, "email", required=True):
                    email = _text(g.attrs["email"])
                    if not re.fullmatch(r"[^@\s]+@[^@\s]+\.[^@\s]+", email):
                        self.bad(
                            g.name,
                            f"attribute 'email' {email!r} is not of the form email@domain.tld",
                        )
        modules = h5md.get("modules")
        if modules is not None:
            if not isinstance(modules, h5py.Group):
                self.bad(modules.name, "must be a group (Modules)")
                return
            for m in modules.values():
                if not isinstance(m, h5py.Group):
                    self.bad(m.name, "a module must be a group (Modules)")
                    continue
                if "version" not in m.attrs:
                    self.bad(m.name, "module attribute 'version' missing (Modules)")
                else:
                    tid, space = _attr(m, "version")
                    if _type_class(tid) != "integer" or _is_scalar(space) or space.shape != (2,):
                        self.bad(m.name, "module attribute 'version' must be Integer[2]")
            units = modules.get("units")
            if isinstance(units, h5py.Group):
                self.vl_units = True
                if "system" not in units.attrs:
                    self.bad(units.name, "attribute 'system' missing (units module)")
                else:
                    tid, space = _attr(units, "system")
                    if not (
                        _type_class(tid) == "string" and tid.is_variable_str() and _is_scalar(space)
                    ):
                        self.bad(
                            units.name, "attribute 'system' must be a scalar variable-length string"
                        )

    def fixed_string(self, obj, name: str, required: bool) -> bool:
        if name not in obj.attrs:
            if required:
                self.bad(obj.name, f"attribute '{name}' missing (H5MD metadata)")
            return False
        tid, space = _attr(obj, name)
        if _type_class(tid) != "string":
            self.bad(obj.name, f"attribute '{name}' must be a string, got {_type_class(tid)}")
            return False
        if tid.is_variable_str():
            self.bad(
                obj.name, f"attribute '{name}' must be a fixed-length string, got variable-length"
            )
            return False
        if not _is_scalar(space):
            self.bad(
                obj.name,
                f"attribute '{name}' must have a scalar dataspace, got shape {space.shape}",
            )
            return False
        return True

    # -- elements --------------------------------------------------------

    def element(self, obj, item_rank=None, classes=None) -> dict | None:
        """Check an H5MD element; return {"td": bool, "value": dataset, "n": frames}."""
        if isinstance(obj, h5py.Dataset):
            self.value_type(obj, obj.name, classes)
            if item_rank is not None and obj.ndim != item_rank:
                self.bad(
                    obj.name, f"time-independent element must have rank {item_rank}, got {obj.ndim}"
                )
            return {"td": False, "value": obj, "n": None}
        g = obj
        ok = True
        for name in ("step", "value"):
            if not isinstance(g.get(name), h5py.Dataset):
                self.bad(
                    g.name,
                    f"time-dependent element lacks the '{name}' dataset (Time-dependent data)",
                )
                ok = False
        if "time" in g and not isinstance(g["time"], h5py.Dataset):
            self.bad(g.name, "'time' must be a dataset")
            ok = False
        if not ok:
            return None
        step, value = g["step"], g["value"]
        time = g.get("time")
        if value.ndim < 1:
            self.bad(value.name, "value must have a [variable] first dimension, got a scalar")
            return None
        if value.maxshape[0] is not None:
            self.bad(
                value.name,
                "first dimension of value must be extendible ([variable]), "
                f"maxshape is {value.maxshape}",
            )
        self.value_type(value, value.name, classes)
        if item_rank is not None and value.ndim != item_rank + 1:
            self.bad(
                value.name, f"must have rank {item_rank + 1} ([variable] + item), got {value.ndim}"
            )
        if _type_class(step.id.get_type()) != "integer":
            self.bad(
                step.name, f"step must be of Integer type, got {_type_class(step.id.get_type())}"
            )
        if time is not None and _type_class(time.id.get_type()) not in ("float", "integer"):
            self.bad(
                time.name, f"time must be Float or Integer, got {_type_class(time.id.get_type())}"
            )
        if step.ndim == 0:  # fixed step and time storage
            if time is not None and time.ndim != 0:
                self.bad(
                    time.name,
                    "with a scalar step, time must be scalar too (fixed step and time storage)",
                )
            for ds in (step,) + ((time,) if time is not None else ()):
                if "offset" in ds.attrs:
                    tid, space = _attr(ds, "offset")
                    if not _is_scalar(space) or _type_class(tid) != _type_class(ds.id.get_type()):
                        self.bad(
                            ds.name, "attribute 'offset' must be a scalar of the dataset's type"
                        )
            return {"td": True, "value": value, "n": value.shape[0]}
        if step.ndim != 1:
            self.bad(step.name, f"step must be scalar or of rank 1, got rank {step.ndim}")
            return None
        n = step.shape[0]
        if value.shape[0] != n:
            self.bad(value.name, f"first dimension {value.shape[0]} does not match len(step) = {n}")
        if not _increasing(step[()]):
            self.bad(step.name, "step values are not in increasing order")
        if time is not None:
            if time.ndim != 1 or time.shape[0] != n:
                self.bad(time.name, f"shape {time.shape} does not match step's ({n},)")
            elif not _increasing(time[()]):
                self.bad(time.name, "time values are not in increasing order (or are NaN)")
        return {"td": True, "value": value, "n": n}

    def value_type(self, ds, where, classes) -> None:
        if classes is None:
            return
        cls = _type_class(ds.id.get_type())
        if cls not in classes:
            self.bad(
                where, f"type must be {' or '.join(c.capitalize() for c in classes)}, got {cls}"
            )

    # -- /particles ------------------------------------------------------

    def check_particle_group(self, g: h5py.Group) -> None:
        elements = {}
        for name, (rank, classes) in _PARTICLE_ELEMENTS.items():
            if name in g:
                el = self.element(g[name], rank + 1, classes)
                if el is not None:
                    elements[name] = el
        box = g.get("box")
        dim = None
        if not isinstance(box, h5py.Group):
            self.bad(f"{g.name}/box", "required group missing (Simulation box)")
        else:
            dim = self.check_box(box, elements)
        # One particle count and D per subgroup.
        counts = {}
        for name, el in elements.items():
            v = el["value"]
            axis = 1 if el["td"] else 0
            if v.ndim > axis:
                counts[name] = v.shape[axis]
            rank = _PARTICLE_ELEMENTS[name][0]
            if rank == 1 and dim is not None and v.ndim == axis + 2 and v.shape[-1] != dim:
                self.bad(v.name, f"last dimension {v.shape[-1]} differs from box dimension {dim}")
        if len(set(counts.values())) > 1:
            self.bad(g.name, f"elements disagree on the particle count N: {counts}")
        if "image" in elements and "position" not in elements:
            self.bad(f"{g.name}/image", "image requires position")
        if "image" in elements and "position" in elements:
            self.same_clock(g["image"], g["position"], "image")
        if "id" in elements:
            self.check_ids(elements["id"])

    def same_clock(self, a, b, what: str) -> None:
        """``a`` and ``b`` time-dependent: their step and time must be hard links to one object."""
        if not (isinstance(a, h5py.Group) and isinstance(b, h5py.Group)):
            return
        for name in ("step", "time"):
            if name in a or name in b:
                if not (name in a and name in b) or a[name].id != b[name].id:
                    self.bad(
                        f"{a.name}/{name}", f"{what} must share '{name}' with {b.name} by hard link"
                    )

    def check_box(self, box: h5py.Group, elements: dict):
        dim = None
        if "dimension" not in box.attrs:
            self.bad(box.name, "attribute 'dimension' missing (Simulation box)")
        else:
            tid, space = _attr(box, "dimension")
            if _type_class(tid) != "integer" or not _is_scalar(space):
                self.bad(box.name, "attribute 'dimension' must be an Integer scalar")
            else:
                dim = int(box.attrs["dimension"])
        boundary = None
        if "boundary" not in box.attrs:
            self.bad(box.name, "attribute 'boundary' missing (Simulation box)")
        else:
            tid, space = _attr(box, "boundary")
            if _type_class(tid) != "string" or tid.is_variable_str():
                self.bad(box.name, "attribute 'boundary' must be of fixed-length string type")
            if (
                _is_scalar(space)
                or len(space.shape) != 1
                or (dim is not None and space.shape[0] != dim)
            ):
                self.bad(box.name, f"attribute 'boundary' must have rank 1 and size D = {dim}")
            else:
                boundary = [
                    _text(b).rstrip("\0") for b in np.asarray(box.attrs["boundary"]).tolist()
                ]
                for b in boundary:
                    if b not in ("periodic", "none"):
                        self.bad(box.name, f"boundary value {b!r} is neither 'periodic' nor 'none'")
        edges = box.get("edges")
        if edges is None:
            if boundary is None or any(b != "none" for b in boundary):
                self.bad(
                    f"{box.name}/edges", "required unless every boundary is 'none' (Simulation box)"
                )
            return dim
        el = self.element(edges, None, ("float", "integer"))
        if el is not None and dim is not None:
            shape = el["value"].shape[1:] if el["td"] else el["value"].shape
            if shape not in ((dim,), (dim, dim)):
                self.bad(
                    el["value"].name,
                    f"box edges must be D or D x D with D = {dim}, got item shape {shape}",
                )
        if el is not None and el["td"] and "position" in elements and elements["position"]["td"]:
            self.same_clock(edges, box.parent["position"], "a time-dependent box")
        return dim

    def check_ids(self, el: dict) -> None:
        ds = el["value"]
        plist = ds.id.get_create_plist()
        fill = None
        if plist.fill_value_defined() == h5py.h5d.FILL_VALUE_USER_DEFINED:
            fill = ds.fillvalue
        frames = range(ds.shape[0]) if el["td"] else [None]
        for k in frames:
            ids = ds[k] if k is not None else ds[()]
            ids = np.asarray(ids).ravel()
            if fill is not None:
                ids = ids[ids != fill]
            if np.unique(ids).size != ids.size:
                where = ds.name + (f" frame {k}" if k is not None else "")
                extra = (
                    ""
                    if fill is not None
                    else " (no fill value is defined to mark absent particles)"
                )
                self.bad(where, f"particle ids are not unique{extra}")
                return

    # -- /observables ----------------------------------------------------

    def check_observables(self, g: h5py.Group) -> None:
        for obj in g.values():
            if isinstance(obj, h5py.Dataset):
                self.element(obj)
            elif any(k in obj for k in ("step", "time", "value")):
                self.element(obj)
            elif len(obj) == 0:
                self.bad(obj.name, "neither an observable element nor a group of them")
            else:
                self.check_observables(obj)

    # -- /connectivity ---------------------------------------------------

    def check_connectivity(self, g: h5py.Group) -> None:
        for obj in g.values():
            if isinstance(obj, h5py.Group) and not any(k in obj for k in ("step", "value")):
                self.check_connectivity(obj)
                continue
            self.element(obj, None, ("integer",))
            if "particles_group" not in obj.attrs:
                self.bad(obj.name, "attribute 'particles_group' missing (Connectivity group)")
                continue
            ref = obj.attrs["particles_group"]
            try:
                target = self.f[ref]
            except (TypeError, ValueError, KeyError):
                self.bad(obj.name, "attribute 'particles_group' is not an object reference")
                continue
            if not (isinstance(target, h5py.Group) and target.name.startswith("/particles/")):
                self.bad(
                    obj.name, "attribute 'particles_group' must refer to a group in /particles"
                )

    # -- units -----------------------------------------------------------

    def check_units(self, name, obj) -> None:
        if "unit" not in obj.attrs:
            return
        tid, space = _attr(obj, "unit")
        if _type_class(tid) != "string" or not _is_scalar(space):
            self.bad(obj.name, "attribute 'unit' must be a scalar string")
        elif self.vl_units and (not tid.is_variable_str() or tid.get_cset() != h5py.h5t.CSET_ASCII):
            self.bad(
                obj.name, "with the units module, 'unit' must be a variable-length ASCII string"
            )
