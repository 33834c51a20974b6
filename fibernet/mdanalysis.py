"""fibernet's MDAnalysis reader: :class:`FibernetH5MDReader`, a thin convenience.

MDAnalysis's stock ``H5MDReader`` opens fibernet output files with its default
arguments (the node trajectory's ``unit`` attributes are MDAnalysis's base units,
stand-ins that make its conversion the identity: ``docs/output.md#units``)::

    import MDAnalysis as mda
    u = mda.Universe.empty(n_atoms, trajectory=False)  # n_atoms: position/value.shape[1]
    u.load_new("quickstart.h5", format="H5MD")

This subclass adds what the stock reader gets wrong for fibernet's sampling:
``ts.data`` holds each observable at the frame's step, and the slip-link ids; it
also opens files written before the stand-ins. ``fibernet.load(path).universe()``
uses it. The class is made on first use, so that importing fibernet does not import
MDAnalysis, which loads slowly; it is named ``fibernet.mdanalysis.FibernetH5MDReader``
and readers pickle by that name. ``fibernet.api.FibernetH5MDReader``, its name
before, is kept as an alias of it. ``docs/api.md`` says what it reads and how.
"""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np

from .output.layout import MDANALYSIS_STANDINS
from .vocabulary import LENGTH, TIME

_READER = None
_FILE = None  # the reader's file class, made with it


def _mda_reader():
    """The :class:`FibernetH5MDReader` class, made on first use (MDAnalysis loads slowly)."""
    global _READER, _FILE
    if _READER is not None:
        return _READER
    from MDAnalysis.coordinates.H5MD import H5MDReader, H5PYPicklable

    # Files written before the stand-ins have the reduced units themselves as ``unit``
    # (fixed-length, so h5py reads bytes): read them as the stand-ins new files have.
    translation = {kind: dict(table) for kind, table in H5MDReader._unit_translation.items()}
    for reduced, kind in ((LENGTH, "length"), (TIME, "time")):
        translation[kind][reduced.encode()] = MDANALYSIS_STANDINS[reduced]

    class FibernetH5File(H5PYPicklable):
        """MDAnalysis's picklable ``h5py.File`` (reopened so when unpickled) that also
        opens a file another process is writing: HDF5's file lock refuses that one,
        which is then opened without the lock, as :mod:`fibernet.output` reads it. A
        file nobody writes is opened as h5py does by default, so that ``h5py.File(path)``
        beside it in the same process still works (HDF5 refuses one file open twice
        with different locking in one process)."""

        def __init__(self, name, mode="r", driver=None):
            try:
                super().__init__(name=name, mode=mode, driver=driver)
            except OSError as exc:
                if "lock" not in str(exc):  # not the lock: missing, damaged, ...
                    raise
                super().__init__(name=name, mode=mode, driver=driver, locking=False)

        def __setstate__(self, state):
            self.__init__(name=state["name"], mode=state["mode"], driver=state["driver"])

    class FibernetH5MDReader(H5MDReader):
        """MDAnalysis's H5MD reader for fibernet output files (``format=`` of
        ``Universe.load_new``).

        As the stock ``H5MDReader``, but ``ts.data`` holds each observable *at the
        frame's step*, where a sample was taken there (the stock reader takes row
        ``frame`` of every observable, which belongs to another time here:
        observables are sampled more often than frames), ``ts.data["step"]`` and
        ``ts.data["id"]``, the slip-link id of each row. Units as the stock reader
        reads them: the stand-ins ``Angstrom`` and ``ps``, numbers unconverted
        (r0 and zeta n0/k_e).
        """

        _unit_translation = translation

        def open_trajectory(self):
            # a run still being written is read as fibernet.load reads it (without
            # HDF5's file lock, output.reader); the stock reader's lock refused it
            if isinstance(self.filename, h5py.File) or self._comm is not None:
                return super().open_trajectory()
            self._frame = -1
            self._file = FibernetH5File(name=self.filename, mode="r", driver=self._driver)
            self._particle_group = self._file["particles"][list(self._file["particles"])[0]]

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

    for cls in (FibernetH5MDReader, FibernetH5File):  # pickled by these names
        cls.__module__, cls.__qualname__ = __name__, cls.__name__
    _READER, _FILE = FibernetH5MDReader, FibernetH5File
    return _READER


def __getattr__(name: str) -> Any:
    # ``fibernet.mdanalysis.FibernetH5MDReader`` (and its file class) without importing
    # MDAnalysis at import time, and so that readers pickle by these names.
    if name == "FibernetH5MDReader":
        return _mda_reader()
    if name == "FibernetH5File":
        _mda_reader()
        return _FILE
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
