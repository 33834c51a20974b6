"""The MDAnalysis reader for fibernet output files: :class:`FibernetH5MDReader`.

    import MDAnalysis as mda
    from fibernet.mdanalysis import FibernetH5MDReader
    u = mda.Universe.empty(n_atoms, trajectory=False)
    u.load_new("quickstart.h5", format=FibernetH5MDReader)

(or ``fibernet.load(path).universe()``). The class is made on first use, so that
importing fibernet does not import MDAnalysis, which loads slowly; it is named
``fibernet.mdanalysis.FibernetH5MDReader`` and readers pickle by that name.
``fibernet.api.FibernetH5MDReader``, its name before, is kept as an alias of it.
``docs/api.md`` says what it reads and how.
"""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np

from .vocabulary import LENGTH, TIME

# fibernet's reduced units, which MDAnalysis has no conversion for: they are read
# as "no unit" (None), so MDAnalysis leaves the numbers as stored.
_REDUCED_UNITS = {"length": {LENGTH}, "time": {TIME}}
_READER = None


def _mda_reader():
    """The :class:`FibernetH5MDReader` class, made on first use (MDAnalysis loads slowly)."""
    global _READER
    if _READER is not None:
        return _READER
    from MDAnalysis.coordinates.H5MD import H5MDReader

    class _Units(dict):
        """H5MDReader's unit table for one quantity, also taking fixed-length
        (bytes) unit attributes and fibernet's reduced units (-> None)."""

        def __init__(self, table, reduced):
            super().__init__(table)
            self.reduced = frozenset(reduced)

        def __missing__(self, key):
            if isinstance(key, (bytes, np.bytes_)):
                key = bytes(key).decode("utf-8", "replace")
                if key in self:
                    return self[key]
            if key in self.reduced:
                return None
            raise KeyError(key)

    class FibernetH5MDReader(H5MDReader):
        """MDAnalysis's H5MD reader for fibernet output files.

        The stock ``H5MDReader`` refuses any file whose ``unit`` attributes it
        does not know, even with ``convert_units=False``; fibernet's lengths
        (``r0``) and times (``zeta n0/k_e``) are reduced units with no value in
        nm or ps. This reader takes them as "no unit": ``u.trajectory.units``
        is all None and nothing is converted (``convert_units`` defaults to
        False; True raises MDAnalysis's "must have readable units" error).
        Besides, ``ts.data`` holds each observable *at the frame's step* (the
        stock reader takes row ``frame`` of every observable, which belongs to
        another time here: observables are sampled more often than frames) and
        ``ts.data["id"]``, the slip-link id of each row.
        """

        _unit_translation = {
            kind: _Units(table, _REDUCED_UNITS.get(kind, ()))
            for kind, table in H5MDReader._unit_translation.items()
        }

        def __init__(self, filename, convert_units=False, **kwargs):
            super().__init__(filename, convert_units=convert_units, **kwargs)

        def _copy_to_data(self):
            ts, k = self.ts, self._frame
            pg = self._particle_group
            src = next(name for name in ("position", "velocity", "force") if self._has[name])
            step = int(pg[src]["step"][k])
            if "time" in pg[src]:
                ts.time = float(pg[src]["time"][k])  # stored in ts.data["time"]
            set_before = self.__dict__.setdefault("_fibernet_keys", set())
            for key in set_before:  # observables of the previous frame
                ts.data.pop(key, None)
            set_before.clear()
            ts.data["step"] = step
            if "id" in pg and isinstance(pg["id"], h5py.Group):
                ts.data["id"] = pg["id/value"][k]
            obs = self._file.get("observables")
            if obs is None:
                return
            cache = self.__dict__.setdefault("_fibernet_steps", {})
            for name, el in obs.items():
                if name in ("step", "time", "id", "dt"):
                    continue  # would shadow the frame's own

                if not (isinstance(el, h5py.Group) and "step" in el and "value" in el):
                    continue
                steps = cache.get(name)
                if steps is None:
                    steps = cache[name] = el["step"][()]
                j = int(np.searchsorted(steps, step))
                if j < len(steps) and steps[j] == step and j < el["value"].shape[0]:
                    ts.data[name] = el["value"][j]
                    set_before.add(name)

    FibernetH5MDReader.__module__ = __name__
    FibernetH5MDReader.__qualname__ = "FibernetH5MDReader"
    _READER = FibernetH5MDReader
    return _READER


def __getattr__(name: str) -> Any:
    # ``fibernet.mdanalysis.FibernetH5MDReader`` without importing MDAnalysis at import
    # time (and so that readers pickle by that name).
    if name == "FibernetH5MDReader":
        return _mda_reader()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
