"""A short Python API over fibernet output files, for notebooks and scripts.

    import fibernet
    res = fibernet.load("quickstart.h5")
    res                              # one-line summary of the run
    res["sigma_c"]                   # an observable, numpy array, one row per sample
    res.time, res.step               # the samples' simulation time and step
    res.keys()                       # "step", "time", the observables' names (and with
                                     # [material] the physical columns, res.physical)
    df = res.to_pandas()             # the observables as a DataFrame (needs pandas)
    snap = res.snapshots[-1]         # the network at one moment
    snap.strand_vectors()            # true (unwrapped) strand vectors
    snap.to_pandas()                 # its strands as a DataFrame
    snap.polylines()[7]              # fiber 7 as an unwrapped polyline
    u = res.universe()               # the node trajectory in MDAnalysis
    res.plot()                       # sigma_c against d/d0, as `fibernet plot` draws it
    snap.plot()                      # the network, as `fibernet render` draws it
    res                              # in Jupyter: a table of the summary (_repr_html_)

Everything is read through :func:`fibernet.output.read`, which checks every
checksum, so a damaged file raises :class:`~fibernet.output.OutputError` (one line
naming the file) instead of giving different numbers. Units are the model's
reduced units (``docs/output.md``); ``res.units[name]`` gives each observable's.
``docs/api.md`` has a worked example.
"""

from __future__ import annotations

import html
import os
import shlex
from typing import Any

import numpy as np

from .output import OutputError, observable_attrs, read
from .vocabulary import TIME, Stage, column_names, ordered

__all__ = ["Run", "Snapshot", "load", "fiber_order", "describe", "describe_checkpoint"]

# per-sample arrays that are no observable: ``res["step"]``, ``res["time"]``
SAMPLE_KEYS = ("step", "time")


def _pandas(what: str):
    """pandas, or an ImportError that says how to install it."""
    try:
        import pandas as pd
    except ImportError:
        raise ImportError(
            f"fibernet: {what} needs pandas; install it with "
            "`pip install pandas` (or `pip install 'fibernet[pandas]'`)"
        ) from None
    return pd


def load(path) -> Run:
    """Load a fibernet output file (``fibernet run``'s ``OUT.h5``) into a :class:`Run`.

    Raises :class:`~fibernet.output.OutputError` with the same one-line message
    the command line prints for a missing, non-HDF5, truncated, damaged or
    non-fibernet file. A file of a run still going or killed loads up to its
    last flush (``res.complete`` is then False).
    """
    path = os.fspath(path)
    data = read(path)
    units, descriptions = observable_attrs(path, data["observables"])
    return Run(path, data, units, descriptions)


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
        sample; also ``res["step"]``, ``res["time"]`` (:meth:`keys` lists them).
    physical : dict[str, numpy.ndarray]
        For a run with ``[material]``: ``sigma_c_MPa`` (MPa) and ``time_s`` (s), the
        CSV's physical columns (docs/units.md); empty without it. Also ``res[name]``
        and ``res.sigma_c_MPa``; :meth:`keys` lists them last.
    units, descriptions : dict[str, str]
        The unit (``fibernet_unit``, docs/output.md#units) and description stored
        with each observable, and those of ``step`` and ``time``: one for each name
        :meth:`keys` lists.
    snapshots : Snapshots
        The network at each snapshot, in order: a list, also indexed by label
        (``res.snapshots["final"]``, ``res.snapshots["d=0.7"]``).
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
        # in the column order of ``fibernet export --format csv`` (vocabulary.ordered)
        self.observables: dict[str, np.ndarray] = {
            name: obs[name]["value"] for name in ordered(obs)
        }
        if obs:
            first = obs[next(iter(self.observables))]
            self.step, self.time = first["step"], first["time"]
        else:
            self.step, self.time = np.zeros(0, np.int64), np.zeros(0)
        # every name keys() lists: the sample's step and time, then the observables
        self.units = {"step": "", "time": TIME}
        self.units |= {name: units.get(name, "") for name in self.observables}
        self.descriptions = {
            "step": "integration step of the sample",
            "time": "simulation time of the sample",
        }
        self.descriptions |= {name: descriptions.get(name, "") for name in self.observables}
        # with [material] in the stored config: the CSV's columns in SI (export owns them)
        from .export import PHYSICAL

        self.physical: dict[str, np.ndarray] = self._physical(data, obs)
        self.units |= {name: PHYSICAL[name][0] for name in self.physical}
        self.descriptions |= {name: PHYSICAL[name][1] for name in self.physical}
        self.snapshots = Snapshots(Snapshot(s, run=self) for s in data["snapshots"])
        self.trajectory: dict = data["trajectory"]
        self.config_toml: str = data["config_toml"]
        self.seed: int = data["seed"]
        self.versions: dict = data["versions"]
        self.command: str = data["command"]
        self.complete: bool = data["complete"]
        self.attrs: dict = data["attrs"]
        self._config = None
        self._df = None

    def _physical(self, data: dict, obs: dict) -> dict[str, np.ndarray]:
        from .export import ExportError, _physical_columns

        try:
            columns = _physical_columns(self.path, data, obs, self.time, len(self.step))
        except ExportError as e:  # a [material] this version cannot read: as Run.config
            import warnings

            warnings.warn(f"{e}; the run has no physical columns", stacklevel=4)
            columns = []
        return {name: np.asarray(values) for name, values in columns}

    # -- observables ----------------------------------------------------

    def __getitem__(self, name: str) -> np.ndarray:
        if name in SAMPLE_KEYS:
            return getattr(self, name)
        if name in self.physical:
            return self.physical[name]
        try:
            return self.observables[name]
        except KeyError:
            raise KeyError(
                f"{self.path}: no observable {name!r}; it has {', '.join(self.keys())}"
            ) from None

    def __contains__(self, name) -> bool:
        return name in SAMPLE_KEYS or name in self.observables or name in self.physical

    def keys(self) -> list[str]:
        """``step``, ``time``, the names of the observables, then for a run with
        ``[material]`` ``sigma_c_MPa`` and ``time_s``: ``res[name]`` for each, in the
        column order of :meth:`to_pandas`."""
        return [*SAMPLE_KEYS, *self.observables, *self.physical]

    def __iter__(self):
        return iter(self.keys())

    def __getattr__(self, name: str):
        # Only reached when normal lookup fails: observables as attributes.
        if not name.startswith("_") and name in self.__dict__.get("observables", {}):
            return self.__dict__["observables"][name]
        if not name.startswith("_") and name in self.__dict__.get("physical", {}):
            return self.__dict__["physical"][name]
        raise AttributeError(f"{type(self).__name__!s} object has no attribute {name!r}")

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(self.observables) | set(self.physical))

    @property
    def n_samples(self) -> int:
        return len(self.step)

    def to_pandas(self):
        """The observables as a :class:`pandas.DataFrame`, one row per sample.

        Columns: ``step``, ``time``, then each observable; vectors and tensors
        are split into named columns (``edges_x``, ``stress_xy`` for row x,
        column y, ``Z_hist_3``), then, for a run with ``[material]``, ``sigma_c_MPa``
        and ``time_s``: the columns of ``fibernet export --format csv``.
        Integer observables keep an integer dtype. Needs pandas
        (``pip install pandas``).
        """
        pd = _pandas("Run.to_pandas()")
        columns: dict[str, np.ndarray] = {"step": self.step, "time": self.time}
        for name, value in self.observables.items():
            value = np.asarray(value)
            shape = value.shape[1:]
            flat = value.reshape(len(value), -1)
            for j, col in enumerate(column_names(name, shape)):
                columns[col] = flat[:, j]
        columns |= self.physical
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
            from .config import Config, ConfigError, tomllib
            from .errors import one_line

            try:
                self._config = Config.from_toml(self.config_toml, f"{self.path} (stored config)")
            except (ConfigError, ValueError) as exc:
                raw = tomllib.loads(self.config_toml)  # text that is no TOML raises, as before
                import warnings

                warnings.warn(
                    f"{self.path}: the stored config does not validate with this fibernet "
                    f"({one_line(exc)}); returning it as a dict",
                    stacklevel=2,
                )
                self._config = raw
        return self._config

    # -- MDAnalysis -----------------------------------------------------

    def universe(self, **kwargs):
        """The node trajectory (``/particles/nodes``) as an MDAnalysis ``Universe``.

        One atom per row of the padded position array (the largest node count
        of any frame); rows past a frame's node count are NaN, and atom ``i`` of
        frame ``k`` is the slip-link ``ts.data["id"][i]`` (rows are not one
        slip-link across frames). Lengths stay in r0 and time in zeta n0/k_e, the
        numbers as stored (MDAnalysis reads the file's stand-in units, Angstrom
        and ps, and converts by the identity). ``ts.data`` holds each observable
        sampled at the frame's step, where there is one. Needs MDAnalysis. See
        :class:`fibernet.mdanalysis.FibernetH5MDReader`.
        """
        try:
            import MDAnalysis as mda
        except ImportError:
            raise ImportError(
                "fibernet: Run.universe() needs MDAnalysis; install it with "
                "`pip install MDAnalysis`"
            ) from None
        n_atoms = int(self.trajectory["position"].shape[1])
        if not len(self.trajectory["step"]):
            raise OutputError(
                f"{self.path}: has no network snapshot, so no node trajectory for Run.universe()"
            )
        if not n_atoms:
            raise OutputError(f"{self.path}: its snapshots hold no slip-link, so no atom")
        u = mda.Universe.empty(n_atoms, trajectory=False)
        from .mdanalysis import FibernetH5MDReader

        u.load_new(self.path, format=FibernetH5MDReader, **kwargs)
        return u

    # -- figures --------------------------------------------------------

    def plot(
        self,
        quantity: str = "sigma_c",
        out=None,
        *,
        style=None,
        markers=False,
        overwrite: bool = False,
        **options,
    ):
        """This run's curve as ``fibernet plot FILE`` draws it, as a matplotlib Figure
        (a notebook shows it): :func:`fibernet.plot.figure_data` of this file, drawn
        by :func:`fibernet.plot.draw`. ``quantity``: ``sigma_c``, ``Z``, ``nodes``,
        ``a_zz``, ...; ``options``: figure_data's (``units``, ``stage``, ``van_wyk``,
        ``toll``, ``labels``, ``title``, ``xscale``, ``yscale``, ``xlim``, ``ylim``);
        ``out``: also save it there (.png, .pdf, .svg), an existing file only with
        ``overwrite``. Needs matplotlib; raises :class:`fibernet.plot.PlotError` with a
        one-line message.
        """
        from . import plot

        if out is not None:  # refused before anything is drawn
            out = plot._checked_out(out, overwrite, [self.path])
        data = plot.figure_data([self.path], quantity, **options)
        return plot.draw(data, out, style=style, markers=markers, overwrite=True)

    # -- summary --------------------------------------------------------

    def _final(self) -> dict:
        """The last sample's ``d_over_d0``, ``sigma_c``, ``nodes``, ``Z_mean`` (those it has)."""
        if not self.n_samples:
            return {}
        keys = ("d_over_d0", "sigma_c", "nodes", "Z_mean")
        return {k: self.observables[k][-1] for k in keys if k in self.observables}

    def summary_rows(self) -> list[tuple[str, str]]:
        """The run at a glance as (label, text) rows, what ``fibernet inspect``
        summarises: file and whether complete, config, seed, stages, samples,
        snapshots, final d/d0, sigma_c, slip-links and <Z>, command. The table of
        :meth:`_repr_html_` (a notebook's view of a Run)."""
        cfg = self.config
        validated = not isinstance(cfg, dict)
        state = "complete" if self.complete else "INCOMPLETE (running, killed or failed)"
        rows = [("file", f"{os.path.basename(self.path)}: {state}")]
        if validated:
            rows.append(("config", _config_line(cfg)))
        rows.append(("seed", str(self.seed)))
        if "fibers" in self.attrs:
            rows.append(("fibers", str(self.attrs["fibers"])))
        if validated:
            rows.append(("stages", _stages(self._data, cfg)))
        samples = str(self.n_samples)
        if self.n_samples:
            samples += f", t = {self.time[0]:.4g}..{self.time[-1]:.4g} zeta n0/k_e"
        rows.append(("samples", samples))
        labels = self.snapshots.labels()
        rows.append(("snapshots", f"{len(labels)}" + (f" ({', '.join(labels)})" if labels else "")))
        last = self._final()
        which = "final" if self.complete else "last"  # an unfinished run has no final state
        if "d_over_d0" in last:
            rows.append((f"{which} d/d0", f"{last['d_over_d0']:.4g}"))
        if "sigma_c" in last:
            unit = self.units.get("sigma_c", "")
            rows.append((f"{which} sigma_c", f"{last['sigma_c']:.5g} {unit}".rstrip()))
        if "nodes" in last:
            rows.append(("slip-links", str(int(last["nodes"]))))
        if "Z_mean" in last:
            rows.append(("<Z>", f"{last['Z_mean']:.4g}"))
        if self.command:
            rows.append(("command", self.command))
        return rows

    def _repr_html_(self) -> str:
        """A small HTML table of :meth:`summary_rows` (Jupyter shows it for ``res``)."""
        body = "".join(
            f"<tr><th style='text-align:left'>{html.escape(k)}</th>"
            f"<td style='text-align:left'>{html.escape(v)}</td></tr>"
            for k, v in self.summary_rows()
        )
        return f"<table class='fibernet-run'>{body}</table>"

    def __repr__(self) -> str:
        name = os.path.basename(self.path)
        state = "complete" if self.complete else "INCOMPLETE (running, killed or failed)"
        parts = [f"{self.n_samples} samples"]
        if self.n_samples:
            parts[0] += f", t = {self.time[0]:.4g}..{self.time[-1]:.4g} zeta n0/k_e"
        labels = self.snapshots.labels()
        noun = "snapshot" if len(labels) == 1 else "snapshots"
        parts.append(f"{len(labels)} {noun}" + (f" ({', '.join(labels)})" if labels else ""))
        if self.n_samples:
            last = self._final()
            if "d_over_d0" in last:
                parts.append(
                    f"d/d0 {self.observables['d_over_d0'][0]:.3g} -> {last['d_over_d0']:.3g}"
                )
            if "sigma_c" in last:
                # an unfinished run's last sample is not its final state
                which = "final" if self.complete else "last"
                parts.append(
                    f"{which} sigma_c {last['sigma_c']:.4g} {self.units.get('sigma_c', '')}".rstrip()
                )
            if "nodes" in last:
                parts.append(f"{int(last['nodes'])} slip-links")
            if "Z_mean" in last:
                parts.append(f"<Z> {last['Z_mean']:.3g}")
        head = f"<fibernet run {name}: {state}, seed {self.seed}"
        if "fibers" in self.attrs:
            head += f", {self.attrs['fibers']} fibers"
        return head + "\n  " + "\n  ".join(parts) + ">"


def fiber_order(fiber, a, b) -> np.ndarray:
    """Strand rows grouped by fiber and in order along each fiber (a -> b -> ...).

    ``fiber``, ``a``, ``b``: (M,) the fiber of each strand and the nodes (ids or rows,
    one numbering) at its two ends. Returns (M,) int64 row indices: fibers in
    increasing order, each fiber's strands chained from the node no strand of it
    ends at. The snapshot writer stores strands already in this order (the stable
    sort by fiber is then the answer); only a fiber whose strands were stored
    otherwise is re-chained. Raises ``ValueError`` naming a fiber whose strands do
    not form one chain. The one ordering :class:`Snapshot` and the exporter
    (:func:`fibernet.export.fiber_polylines`) use.
    """
    fiber, a, b = np.asarray(fiber), np.asarray(a), np.asarray(b)
    order = np.argsort(fiber, kind="stable")
    f, aa, bb = fiber[order], a[order], b[order]
    same = f[1:] == f[:-1]
    broken = same & (aa[1:] != bb[:-1])
    if not broken.any():
        return order
    bad = set(f[1:][broken].tolist())
    out = []
    starts = np.flatnonzero(np.r_[True, ~same])
    ends = np.r_[starts[1:], len(f)]
    for s, e in zip(starts, ends):
        rows = order[s:e]
        if f[s] not in bad:
            out.append(rows)
            continue
        nxt = {int(a[r]): int(r) for r in rows}
        heads = set(nxt) - {int(b[r]) for r in rows}
        chain = []
        if len(nxt) == len(rows) and len(heads) == 1:
            node = heads.pop()
            while node in nxt and len(chain) <= len(rows):
                r = nxt[node]
                chain.append(r)
                node = int(b[r])
        if len(chain) != len(rows):
            raise ValueError(f"the strands of fiber {int(f[s])} do not form a chain")
        out.append(np.array(chain, dtype=order.dtype))
    return np.concatenate(out) if out else order


def snapshot_index(labels, which, path: str = "", error=OutputError) -> int:
    """The index, in file order, of the snapshot ``which`` names among those labelled
    ``labels``: a label (``"final"``, ``"d=0.9"``; the first so labelled) or an index
    (0 first, -1 last), as ``render --snapshot`` and ``export --snapshot`` take it.
    Raises ``error`` (one line naming ``path`` and the labels there are) otherwise."""
    labels = list(labels)
    text = str(which).strip()
    if text in labels:
        return labels.index(text)
    try:
        k = int(text)
    except ValueError:
        k = None
    if k is not None and -len(labels) <= k < len(labels):
        return k % len(labels)
    if not labels:
        raise error(f"{path}: has no network snapshots")
    raise error(
        f"{path}: no snapshot {text!r}; it has {', '.join(labels)} "
        f"(or an index 0..{len(labels) - 1}, -1 the last)"
    )


class Snapshots(list):
    """:attr:`Run.snapshots`: the :class:`Snapshot` list in file order, also indexed
    by label: ``snaps["final"]``, ``snaps["d=0.7"]`` (KeyError naming the labels there
    are, where none has it)."""

    def __getitem__(self, key):
        if isinstance(key, str):
            found = self.labelled(key)
            if found is None:
                labels = ", ".join(s.label for s in self) or "none"
                raise KeyError(f"no snapshot labelled {key!r}; the labels are {labels}")
            return found
        if isinstance(key, (int, np.integer)) and not -len(self) <= key < len(self):
            raise IndexError(
                f"snapshot {key} out of range: there are {len(self)} (0..{len(self) - 1})"
            )
        return super().__getitem__(key)

    def __contains__(self, item) -> bool:
        if isinstance(item, str):  # "final" in res.snapshots, as res.snapshots["final"]
            return self.labelled(item) is not None
        return super().__contains__(item)

    def labelled(self, label: str):
        """The first snapshot labelled ``label``, or None."""
        return next((s for s in self if s.label == label), None)

    def labels(self) -> list[str]:
        return [s.label for s in self]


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
    run : Run or None
        The run it was read with (:func:`load`); :meth:`plot` needs it.
    """

    def __init__(self, snap: dict, run: Run | None = None):
        self.data = snap
        self.run = run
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
                raise ValueError(
                    f"snapshot {self.label}: a strand names a node that is not in the snapshot"
                )
            self._strands = row[sn]
        return self._strands

    def strand_vectors(self) -> np.ndarray:
        """(M, 3) true strand vectors ``positions[b] - positions[a] + image * edges`` (r0)."""
        # imported here: the kernels package imports numba, which reading a file does not need
        from .kernels.geometry import strand_vectors

        pos, ab = self.positions, self.strands
        return strand_vectors(pos[ab[:, 0]], pos[ab[:, 1]], self.image, self.edges)

    def _fiber_order(self) -> np.ndarray:
        """Strand rows grouped by fiber and in order along each fiber (:func:`fiber_order`)."""
        ab = self.strands
        try:
            return fiber_order(self.fiber, ab[:, 0], ab[:, 1])
        except ValueError as e:
            raise ValueError(f"snapshot {self.label}: {e}") from None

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

    def to_pandas(self, with_time: bool = False):
        """The strands as a :class:`pandas.DataFrame`, one row per strand (index
        ``strand``: the row in the stored arrays, strands grouped by fiber in order
        along it).

        Columns: ``fiber``; ``a``, ``b`` the node ids at its two ends (as
        :attr:`strand_nodes`; :attr:`node_id` numbers the positions); ``n`` its
        fiber fraction (n0); ``r_x``, ``r_y``, ``r_z`` the true strand vector
        (:meth:`strand_vectors`, r0); ``length`` its norm (r0). ``df.attrs`` holds
        the snapshot's ``index``, ``label``, ``step``, ``time``, ``stage``,
        ``d_over_d0`` and ``edges``; ``with_time``: ``snapshot`` (the index),
        ``step``, ``time`` and ``d_over_d0`` also as the first columns, which
        ``pandas.concat`` of several snapshots keeps (attrs it may drop). Needs
        pandas.
        """
        pd = _pandas("Snapshot.to_pandas()")
        nodes = np.asarray(self.strand_nodes, dtype=np.int64).reshape(-1, 2)
        vec = self.strand_vectors() if self.n_strands else np.zeros((0, 3))
        columns: dict[str, Any] = {}
        if with_time:
            columns.update(
                snapshot=self.index, step=self.step, time=self.time, d_over_d0=self.d_over_d0
            )
        columns.update(
            fiber=np.asarray(self.fiber),
            a=nodes[:, 0],
            b=nodes[:, 1],
            n=np.asarray(self.n, dtype=np.float64),
            r_x=vec[:, 0],
            r_y=vec[:, 1],
            r_z=vec[:, 2],
            length=np.linalg.norm(vec, axis=1),
        )
        df = pd.DataFrame(columns, index=pd.RangeIndex(self.n_strands, name="strand"))
        df.attrs.update(
            index=self.index,
            label=self.label,
            step=self.step,
            time=self.time,
            stage=self.stage,
            d_over_d0=self.d_over_d0,
            edges=self.edges.tolist(),
        )
        return df

    def plot(self, *, highlight=(), view: str = "y", color: str = "n"):
        """This network as ``fibernet render FILE --snapshot INDEX`` draws it, as a
        matplotlib Figure (a notebook shows it): :func:`fibernet.render.figure`.
        ``highlight``: a fiber or a list of fibers drawn bold with their slip-links (default one of the
        longest-connected); ``view``: ``x``, ``y``, ``z`` or ``3d``; ``color``: ``n``,
        ``stretch`` or ``fiber``. Needs matplotlib; raises
        :class:`fibernet.render.RenderError` with a one-line message.
        """
        from .render import RenderError, figure

        if self.run is None:
            raise RenderError(
                f"snapshot {self.label}: plot() needs the run it belongs to; "
                "read it with fibernet.load(path)"
            )
        return figure(self.run, self, highlight=highlight, view=view, color=color)

    def __repr__(self) -> str:
        return (
            f"<Snapshot {self.index} {self.label!r}: t = {self.time:.4g}, d/d0 = {self.d_over_d0:.3g}, "
            f"{self.n_nodes} slip-links, {self.n_strands} strands, {self.n_fibers} fibers>"
        )


# -- what a file holds (fibernet inspect) -----------------------------------


def _count(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def _charge_text(net) -> str:
    """The charge where it is not the paper's one (isotropic, one length)."""
    parts = []
    orientation = getattr(net, "orientation", "isotropic")
    if orientation != "isotropic":
        parts.append(
            f"orientation = {orientation if isinstance(orientation, str) else list(orientation)}"
        )
    if getattr(net, "n_t_file", ""):
        parts.append(f"lengths from {net.n_t_file}")
    elif getattr(net, "n_t_dist", "fixed") != "fixed":
        parts.append(f"{net.n_t_dist} lengths, cv = {net.n_t_cv:g}")
    return "".join(f", {p}" for p in parts)


def _config_line(cfg) -> str:
    n_t = "n_t from file" if getattr(cfg.network, "n_t_file", "") else f"n_t = {cfg.network.n_t:g}"
    return (
        f"seed {cfg.seed}; box.L = {cfg.box.L:g}, {n_t}{_charge_text(cfg.network)}, "
        + (
            f"speed = {cfg.compress.speed:g}, "
            if getattr(cfg.compress, "mode", "rate") == "speed"
            else f"rate = {cfg.compress.rate:g}, "
        )
        + f"d_final = {cfg.compress.d_final:g}, "
        f"hold.t = {cfg.hold.t:g}, dt = {cfg.numerics.dt:g}"
    )


def _stages(data: dict, cfg) -> str:
    """How far each stage got, from the samples' ``stage`` and ``d_over_d0``."""
    obs, attrs, complete = data["observables"], data["attrs"], data["complete"]
    stage = obs["stage"]["value"] if "stage" in obs else []
    d = obs["d_over_d0"]["value"] if "d_over_d0" in obs else []
    labels = [s.get("label", "?") for s in data["snapshots"]]
    n = {st: sum(1 for s in stage if s == st) for st in Stage}
    relax = (
        "done"
        if complete or "relaxed" in labels
        else ("in progress" if n[Stage.RELAX] else "not started")
    )
    if "relax_time" in attrs:
        relax += f", t = {attrs['relax_time']:.4g}" + (
            "" if attrs.get("relax_settled") else ", t_max"
        )
    comp_d = [x for x, s in zip(d, stage) if s == Stage.COMPRESS]
    if complete or (comp_d and abs(comp_d[-1] - cfg.compress.d_final) < 1e-9):
        comp = "done"
    elif comp_d:
        comp = f"in progress, d/d0 = {comp_d[-1]:.4g} of {cfg.compress.d_final:g}"
    else:
        comp = "not started"
    parts = [
        f"relax {relax} ({_count(n[Stage.RELAX], 'sample')})",
        f"compress {comp} ({_count(n[Stage.COMPRESS], 'sample')})",
    ]
    from .plan import NO_HOLD

    if cfg.hold.t > 0 and str(attrs.get("compress_end", "")).endswith(NO_HOLD):
        parts.append("hold skipped (the network could not carry the press's force)")
    elif cfg.hold.t > 0:
        hold = "done" if complete else ("in progress" if n[Stage.HOLD] else "not started")
        parts.append(f"hold {hold} ({_count(n[Stage.HOLD], 'sample')})")
    return "; ".join(parts)


def describe(path, data: dict, cfg) -> list[str]:
    """What ``fibernet inspect PATH`` says of an output file: its lines.

    ``data``: the file as :func:`fibernet.output.read` gives it; ``cfg``: its stored
    config. Whether it is complete, how far each stage got, its samples (the last
    in physical units where the config has ``[material]``, :mod:`fibernet.material`)
    and snapshots, its checkpoint (:mod:`fibernet.checkpoint`, beside it or as last
    noted in the file), the result, resumes, a live writer (:mod:`fibernet.guard`)
    and the command that made it.
    """
    from . import checkpoint, guard, material

    path = os.fspath(path)
    obs, attrs, complete = data["observables"], data["attrs"], data["complete"]
    stage = obs["stage"]["value"] if "stage" in obs else []
    d = obs["d_over_d0"]["value"] if "d_over_d0" in obs else []
    labels = [s.get("label", "?") for s in data["snapshots"]]
    lines = [
        f"file       : {path}: fibernet output, "
        + ("complete" if complete else "INCOMPLETE (stopped, killed, failed or still running)"),
        f"config     : {_config_line(cfg)}",
        f"stages     : {_stages(data, cfg)}",
    ]
    if len(stage):
        last = len(stage) - 1
        sig = obs["sigma_c"]["value"][last] if "sigma_c" in obs else float("nan")
        lines.append(
            f"samples    : {len(stage)}, the last at step {int(obs['stage']['step'][last])}, "
            f"t = {float(obs['stage']['time'][last]):.6g}, d/d0 = {float(d[last]):.4f}, "
            f"sigma_c = {float(sig):.5g}"
        )
    else:
        lines.append("samples    : 0")
    physical = material.summary(cfg, *((float(sig), float(d[last])) if len(stage) else ()))
    if physical:  # the config has [material]: the last sample and the scales, in SI
        lines.append(f"physical   : {physical}")
    lines.append(f"snapshots  : {len(labels)}" + (f" ({', '.join(labels)})" if labels else ""))
    cpath = checkpoint.path_for(path)
    note = attrs.get("last_checkpoint")
    if os.path.lexists(cpath):
        try:
            c = checkpoint.load(cpath)
        except checkpoint.CheckpointError as e:
            lines.append(f"checkpoint : damaged: {e}")
        else:
            if complete and c.meta.get("run_id") == attrs.get("run_id"):
                lines.append(f"checkpoint : {cpath} is left over from the finished run")
            else:
                lines.append(
                    f"checkpoint : {cpath}, {c.where}, {c.meta['sim']['pos']['phase']} "
                    f"({c.meta.get('reason', '?')}, written {c.meta.get('created', '?')})"
                )
                if complete:
                    # another run's: an --overwrite of this file, stopped; resumed, it
                    # replaces this finished run when it ends (ownership.overwriting)
                    lines.append(
                        "             of another run, which replaces this finished one "
                        "when it is resumed to its end"
                    )
                if not guard.owner_of(path):  # while the run goes on a resume is refused
                    lines.append(f"resume with: fibernet resume {shlex.quote(path)}")
    elif isinstance(note, dict):
        lines.append(
            f"checkpoint : last at {note.get('where', '?')} ({note.get('reason', '?')}, "
            f"written {note.get('created', '?')})"
            + ("" if complete else f"; {note.get('file', cpath)} is gone")
        )
    else:
        lines.append("checkpoint : none")
    if complete and "final_sigma_c" in attrs:
        lines.append(
            f"result     : sigma_c = {attrs['final_sigma_c']:.6g} at d/d0 = "
            f"{attrs['final_d_over_d0']:.4f}, {attrs.get('steps', '?')} steps, "
            f"wall time {attrs.get('wall_time', float('nan')):.1f} s"
        )
    resumes = attrs.get("resumes")
    if isinstance(resumes, list) and resumes:
        lines.append(
            f"resumed    : {_count(len(resumes), 'time')}, the last at {resumes[-1].get('at', '?')}"
        )
    owner = guard.owner_of(path)
    if owner:
        lines.append(f"running    : being written now by {owner}")
    if data.get("command"):
        lines.append(f"command    : {data['command']}")
    return lines


def describe_checkpoint(found, cfg) -> list[str]:
    """What ``fibernet inspect OUT.ckpt`` says of a checkpoint (a
    :class:`fibernet.checkpoint.Checkpoint`, ``cfg`` its stored config): its lines."""
    from . import checkpoint

    meta = found.meta
    out = meta["out"]
    labels = [s["label"] for s in out["snapshots"]]
    lines = [
        f"file       : {found.path}: fibernet checkpoint of {meta.get('output', '?')}",
        f"config     : {_config_line(cfg)}",
        f"state      : {found.where}, {meta['sim']['pos']['phase']} "
        f"({meta.get('reason', '?')}, written {meta.get('created', '?')})",
        f"samples    : {out['samples']}",
        f"snapshots  : {len(labels)}" + (f" ({', '.join(labels)})" if labels else ""),
    ]
    if meta.get("resumes"):
        lines.append(f"resumed    : {_count(len(meta['resumes']), 'time')} before")
    if meta.get("code") != checkpoint.code_digest():
        lines.append("code       : written by other fibernet code than this one")
    return lines


def __getattr__(name: str) -> Any:
    # ``fibernet.api.FibernetH5MDReader``: the reader's name before it moved to
    # fibernet.mdanalysis, kept as an alias of it (the same class, made on first use
    # there, so that importing fibernet.api does not import MDAnalysis).
    if name == "FibernetH5MDReader":
        from .mdanalysis import FibernetH5MDReader

        return FibernetH5MDReader
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
