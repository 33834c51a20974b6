"""A short Python API over fibernet output files, for notebooks and scripts.

    import fibernet
    res = fibernet.load("quickstart.h5")
    res                              # one-line summary of the run
    res["sigma_c"]                   # an observable, numpy array, one row per sample
    res.time, res.step               # the samples' simulation time and step
    df = res.to_pandas()             # the observables as a DataFrame (needs pandas)
    snap = res.snapshots[-1]         # the network at one moment
    snap.strand_vectors()            # true (unwrapped) strand vectors
    snap.polylines()[7]              # fiber 7 as an unwrapped polyline
    u = res.universe()               # the node trajectory in MDAnalysis

Everything is read through :func:`fibernet.output.read`, which checks every
checksum, so a damaged file raises :class:`~fibernet.output.OutputError` (one line
naming the file) instead of giving different numbers. Units are the model's
reduced units (``docs/output.md``); ``res.units[name]`` gives each observable's.
``docs/api.md`` has a worked example.
"""

from __future__ import annotations

import os
from typing import Any

import h5py
import numpy as np

from .output import (LENGTH_UNIT, OBSERVABLES, TIME_UNIT, OutputError, _open,
                     _to_python, read)

__all__ = ["Run", "Snapshot", "load"]

_AXES = "xyz"
# observables whose axes are the box's x, y, z; others get numeric column suffixes
_SPATIAL = {"edges", "stress"}


def load(path) -> "Run":
    """Load a fibernet output file (``fibernet run``'s ``OUT.h5``) into a :class:`Run`.

    Raises :class:`~fibernet.output.OutputError` with the same one-line message
    the command line prints for a missing, non-HDF5, truncated, damaged or
    non-fibernet file. A file of a run still going or killed loads up to its
    last flush (``res.complete`` is then False).
    """
    path = os.fspath(path)
    data = read(path)
    units, descriptions = _observable_attrs(path, data["observables"])
    return Run(path, data, units, descriptions)


def _observable_attrs(path: str, observables: dict) -> tuple[dict, dict]:
    """The ``unit`` and ``description`` attributes of each ``/observables/<name>/value``."""
    units: dict[str, str] = {}
    descriptions: dict[str, str] = {}
    f = _open(path)
    try:
        for name in observables:
            attrs = f[f"observables/{name}/value"].attrs
            units[name] = str(_to_python(attrs["unit"])) if "unit" in attrs else ""
            descriptions[name] = str(_to_python(attrs["description"])) if "description" in attrs else ""
    except (OSError, KeyError, RuntimeError) as exc:
        raise OutputError(f"{path}: damaged fibernet output file ({' '.join(str(exc).split())})") from None
    finally:
        f.close()
    return units, descriptions


def _column_names(name: str, shape: tuple) -> list[str]:
    """``edges_x``, ``stress_xy`` (row x, column y), ``Z_hist_3``; C order."""
    if not shape:
        return [name]
    if name in _SPATIAL and all(d == 3 for d in shape):
        return [f"{name}_{''.join(_AXES[i] for i in idx)}" for idx in np.ndindex(*shape)]
    return [f"{name}_{'_'.join(map(str, idx))}" for idx in np.ndindex(*shape)]


def _ordered(names) -> list[str]:
    """``stage``, ``d_over_d0``, the rest of OBSERVABLES in order, then others by name
    (the column order of ``fibernet export --format csv``)."""
    first = ("stage", "d_over_d0")
    known = [*first, *(k for k in OBSERVABLES if k not in first)]
    rank = {k: i for i, k in enumerate(known)}
    return sorted(names, key=lambda k: (rank.get(k, len(rank)), k))


class Run:
    """One fibernet run as read from its output file (see :func:`load`).

    Attributes
    ----------
    path : str
    observables : dict[str, numpy.ndarray]
        Each observable's values, first axis the sample (``res["sigma_c"]`` and
        ``res.sigma_c`` are the same array).
    step, time : numpy.ndarray
        Integration step (int64) and simulation time (``zeta n0/k_e``) of each
        sample.
    units, descriptions : dict[str, str]
        The ``unit`` and ``description`` attributes stored with each observable.
    snapshots : list[Snapshot]
        The network at each snapshot, in order.
    trajectory : dict
        The H5MD node trajectory as stored (``step``, ``time``, ``edges``,
        ``position``, ``id``; padded with NaN / -1 to the largest node count).
    config : fibernet.Config or dict
        The resolved configuration of the run (a plain dict, with a warning, if
        this fibernet cannot validate it, e.g. a file written by another version).
    config_toml, seed, versions, command, complete, attrs
        As stored; ``attrs`` holds the run summary (``final_sigma_c``, ...).
    """

    def __init__(self, path: str, data: dict, units: dict, descriptions: dict):
        self.path = path
        self._data = data
        obs = data["observables"]
        self.observables: dict[str, np.ndarray] = {name: obs[name]["value"] for name in _ordered(obs)}
        if obs:
            first = obs[next(iter(self.observables))]
            self.step, self.time = first["step"], first["time"]
        else:
            self.step, self.time = np.zeros(0, np.int64), np.zeros(0)
        self.units = {name: units.get(name, "") for name in self.observables}
        self.descriptions = {name: descriptions.get(name, "") for name in self.observables}
        self.snapshots = [Snapshot(s) for s in data["snapshots"]]
        self.trajectory: dict = data["trajectory"]
        self.config_toml: str = data["config_toml"]
        self.seed: int = data["seed"]
        self.versions: dict = data["versions"]
        self.command: str = data["command"]
        self.complete: bool = data["complete"]
        self.attrs: dict = data["attrs"]
        self._config = None
        self._df = None

    # -- observables ----------------------------------------------------

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.observables[name]
        except KeyError:
            raise KeyError(f"{self.path}: no observable {name!r}; it has {', '.join(self.observables)}") from None

    def __contains__(self, name) -> bool:
        return name in self.observables

    def keys(self):
        """Names of the observables (``res[name]`` for each)."""
        return self.observables.keys()

    def __getattr__(self, name: str):
        # Only reached when normal lookup fails: observables as attributes.
        if not name.startswith("_") and name in self.__dict__.get("observables", {}):
            return self.__dict__["observables"][name]
        raise AttributeError(f"{type(self).__name__!s} object has no attribute {name!r}")

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(self.observables))

    @property
    def n_samples(self) -> int:
        return len(self.step)

    def to_pandas(self):
        """The observables as a :class:`pandas.DataFrame`, one row per sample.

        Columns: ``step``, ``time``, then each observable; vectors and tensors
        are split into named columns (``edges_x``, ``stress_xy`` for row x,
        column y, ``Z_hist_3``), as in ``fibernet export --format csv``.
        Integer observables keep an integer dtype. Needs pandas
        (``pip install pandas``).
        """
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("fibernet: Run.to_pandas() needs pandas; install it with "
                              "`pip install pandas` (or `pip install 'fibernet[pandas]'`)") from None
        columns: dict[str, np.ndarray] = {"step": self.step, "time": self.time}
        for name, value in self.observables.items():
            value = np.asarray(value)
            shape = value.shape[1:]
            flat = value.reshape(len(value), -1)
            for j, col in enumerate(_column_names(name, shape)):
                columns[col] = flat[:, j]
        df = pd.DataFrame(columns)
        df.index.name = "sample"
        return df

    @property
    def dataframe(self):
        """:meth:`to_pandas`, computed once and kept."""
        if self._df is None:
            self._df = self.to_pandas()
        return self._df

    # -- provenance -----------------------------------------------------

    @property
    def config(self):
        """The resolved run configuration as a :class:`fibernet.Config` (or a dict)."""
        if self._config is None:
            from .config import ConfigError, config_from_dict
            try:
                import tomllib
            except ModuleNotFoundError:  # Python < 3.11
                import tomli as tomllib  # type: ignore[no-redef]
            raw = tomllib.loads(self.config_toml)
            try:
                self._config = config_from_dict(raw, f"{self.path} (stored config)")
            except (ConfigError, ValueError) as exc:
                import warnings
                warnings.warn(f"{self.path}: the stored config does not validate with this fibernet "
                              f"({' '.join(str(exc).split())}); returning it as a dict", stacklevel=2)
                self._config = raw
        return self._config

    # -- MDAnalysis -----------------------------------------------------

    def universe(self, **kwargs):
        """The node trajectory (``/particles/nodes``) as an MDAnalysis ``Universe``.

        One atom per row of the padded position array (the largest node count
        of any frame); rows past a frame's node count are NaN, and atom ``i`` of
        frame ``k`` is the slip-link ``ts.data["id"][i]`` (rows are not one
        slip-link across frames). Lengths stay in r0 and time in zeta n0/k_e:
        MDAnalysis does not convert them (``convert_units`` is False).
        ``ts.data`` holds each observable sampled at the frame's step, where
        there is one. Needs MDAnalysis. See :class:`FibernetH5MDReader`.
        """
        try:
            import MDAnalysis as mda
        except ImportError:
            raise ImportError("fibernet: Run.universe() needs MDAnalysis; install it with "
                              "`pip install MDAnalysis`") from None
        n_atoms = int(self.trajectory["position"].shape[1])
        u = mda.Universe.empty(n_atoms, trajectory=False)
        u.load_new(self.path, format=_mda_reader(), **kwargs)
        return u

    # -- summary --------------------------------------------------------

    def __repr__(self) -> str:
        name = os.path.basename(self.path)
        state = "complete" if self.complete else "INCOMPLETE (running, killed or failed)"
        parts = [f"{self.n_samples} samples"]
        if self.n_samples:
            parts[0] += f", t = {self.time[0]:.4g}..{self.time[-1]:.4g} zeta n0/k_e"
        labels = [s.label for s in self.snapshots]
        parts.append(f"{len(labels)} snapshots" + (f" ({', '.join(labels)})" if labels else ""))
        if self.n_samples:
            last = {k: self.observables[k][-1] for k in ("d_over_d0", "sigma_c", "nodes", "Z_mean")
                    if k in self.observables}
            if "d_over_d0" in last:
                parts.append(f"d/d0 {self.observables['d_over_d0'][0]:.3g} -> {last['d_over_d0']:.3g}")
            if "sigma_c" in last:
                parts.append(f"final sigma_c {last['sigma_c']:.4g} {self.units.get('sigma_c', '')}".rstrip())
            if "nodes" in last:
                parts.append(f"{int(last['nodes'])} slip-links")
            if "Z_mean" in last:
                parts.append(f"<Z> {last['Z_mean']:.3g}")
        head = f"<fibernet run {name}: {state}, seed {self.seed}"
        if "fibers" in self.attrs:
            head += f", {self.attrs['fibers']} fibers"
        return head + "\n  " + "\n  ".join(parts) + ">"


class Snapshot:
    """The network at one moment (one ``/fibernet/snapshots/<k>`` group).

    N nodes (slip-links), M strands, F fibers. Lengths in r0, n in n0.

    Attributes
    ----------
    index, label, step, time, stage, d_over_d0
        Which snapshot and when (time in zeta n0/k_e; stage 0 relax,
        1 compress, 2 hold).
    edges : (3,) box edge lengths
    node_id : (N,) persistent id of each slip-link (``strand_nodes`` refers to these)
    positions : (N, 3) slip-link positions
    node_fibers : (N, 2) the two fibers each slip-link joins
    strands : (M, 2) rows of ``positions`` at the two ends (a, b) of each strand
    strand_nodes : (M, 2) node ids at the two ends, as stored
    n : (M,) fiber fraction of each strand
    image : (M, 3) periodic image: strand vector = positions[b] - positions[a] + image * edges
    fiber : (M,) fiber each strand belongs to
    end_n : (F, 2) fiber fraction of the left and right dangling ends
    fiber_Z : (F,) slip-links on each fiber
    """

    def __init__(self, snap: dict):
        self.data = snap
        self.index = int(snap["index"])
        self.label = str(snap.get("label", f"{self.index:03d}"))
        self.step = int(snap["step"]) if "step" in snap else None
        self.time = float(snap["time"]) if "time" in snap else float("nan")
        self.stage = int(snap["stage"]) if "stage" in snap else None
        self.d_over_d0 = float(snap["d_over_d0"]) if "d_over_d0" in snap else float("nan")
        self.edges = np.asarray(snap["edges"], dtype=np.float64)
        self.node_id = snap["node_id"]
        self.positions = snap["position"]
        self.node_fibers = snap["node_fibers"]
        self.strand_nodes = snap["strand_nodes"]
        self.n = snap["strand_n"]
        self.image = snap["strand_image"]
        self.fiber = snap["strand_fiber"]
        self.end_n = snap["end_n"]
        self.fiber_Z = snap["fiber_Z"]
        self._strands = None

    @property
    def n_nodes(self) -> int:
        return len(self.node_id)

    @property
    def n_strands(self) -> int:
        return len(self.n)

    @property
    def n_fibers(self) -> int:
        return len(self.fiber_Z)

    @property
    def strands(self) -> np.ndarray:
        """(M, 2) int64: rows of :attr:`positions` at the ends (a, b) of each strand."""
        if self._strands is None:
            ids = np.asarray(self.node_id, dtype=np.int64)
            row = np.full(int(ids.max()) + 1 if ids.size else 1, -1, dtype=np.int64)
            row[ids] = np.arange(ids.size)
            sn = np.asarray(self.strand_nodes, dtype=np.int64).reshape(-1, 2)
            if sn.size and (sn.min() < 0 or sn.max() >= row.size or np.any(row[sn] < 0)):
                raise ValueError(f"snapshot {self.label}: a strand names a node that is not in the snapshot")
            self._strands = row[sn]
        return self._strands

    def strand_vectors(self) -> np.ndarray:
        """(M, 3) true strand vectors ``positions[b] - positions[a] + image * edges`` (r0)."""
        ab = self.strands
        return self.positions[ab[:, 1]] - self.positions[ab[:, 0]] + self.image * self.edges

    def _fiber_order(self) -> np.ndarray:
        """Strand rows grouped by fiber and in order along each fiber (a -> b -> ...)."""
        fib = np.asarray(self.fiber)
        ab = self.strands
        order = np.argsort(fib, kind="stable")
        f, a, b = fib[order], ab[order, 0], ab[order, 1]
        same = f[1:] == f[:-1]
        if not np.any(same & (a[1:] != b[:-1])):
            return order
        out = []  # stored out of order: chain each fiber from the node no strand ends at
        for fiber in np.unique(f):
            rows = order[f == fiber]
            nxt = {int(ab[r, 0]): int(r) for r in rows}
            heads = set(nxt) - {int(ab[r, 1]) for r in rows}
            chain = []
            node = heads.pop() if len(heads) == 1 and len(nxt) == len(rows) else None
            while node in nxt and len(chain) < len(rows):
                chain.append(nxt[node])
                node = int(ab[nxt[node], 1])
            if len(chain) != len(rows):
                raise ValueError(f"snapshot {self.label}: the strands of fiber {int(fiber)} do not form a chain")
            out.extend(chain)
        return np.asarray(out, dtype=np.int64)

    def polylines(self) -> list[np.ndarray]:
        """Each fiber's slip-links in order along it, unwrapped: a list of F arrays (Z_f, 3).

        A fiber starts at its first slip-link's stored position; each next point
        adds the true strand vector, so no segment jumps across the periodic box.
        A fiber with one slip-link is one point; one with none is empty, (0, 3).
        Dangling ends have no position in the model and are not included.
        """
        out = [np.zeros((0, 3)) for _ in range(self.n_fibers)]
        order = self._fiber_order()
        if order.size:
            vec = self.strand_vectors()[order]
            f = np.asarray(self.fiber)[order]
            a = self.strands[order, 0]
            starts = np.flatnonzero(np.r_[True, f[1:] != f[:-1]])
            ends = np.r_[starts[1:], len(f)]
            for s, e in zip(starts, ends):
                p0 = self.positions[a[s]]
                out[int(f[s])] = np.vstack([p0, p0 + np.cumsum(vec[s:e], axis=0)])
        # fibers without strands but with one slip-link: a single point
        nf = np.asarray(self.node_fibers).reshape(-1, 2)
        for f in np.flatnonzero(np.asarray(self.fiber_Z) == 1):
            rows = np.flatnonzero((nf == f).any(axis=1))
            if rows.size:
                out[int(f)] = self.positions[rows[:1]].astype(np.float64)
        return out

    def __repr__(self) -> str:
        return (f"<Snapshot {self.index} {self.label!r}: t = {self.time:.4g}, d/d0 = {self.d_over_d0:.3g}, "
                f"{self.n_nodes} slip-links, {self.n_strands} strands, {self.n_fibers} fibers>")


# -- MDAnalysis ------------------------------------------------------------

# fibernet's reduced units, which MDAnalysis has no conversion for: they are read
# as "no unit" (None), so MDAnalysis leaves the numbers as stored.
_REDUCED_UNITS = {"length": {LENGTH_UNIT}, "time": {TIME_UNIT}}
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

        _unit_translation = {kind: _Units(table, _REDUCED_UNITS.get(kind, ()))
                             for kind, table in H5MDReader._unit_translation.items()}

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
    # ``fibernet.api.FibernetH5MDReader`` without importing MDAnalysis at import time
    # (and so that readers pickle by that name).
    if name == "FibernetH5MDReader":
        return _mda_reader()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
