"""One run from a resolved config to one HDF5 file: the path every command shares.

``run`` builds the network, steps the stages through :class:`engine.Simulation` and
writes samples and snapshots with :class:`output.Writer` as they come. Sweeps call
the same function for each point.
"""
from __future__ import annotations

import os
import platform
import sys
import time

import numpy as np

from . import __version__
from .engine import Simulation
from .output import Writer


def versions() -> dict:
    import h5py
    import numba
    return {"fibernet": __version__, "numpy": np.__version__, "numba": numba.__version__,
            "h5py": h5py.__version__, "python": platform.python_version()}


def set_threads(n: int) -> None:
    """Numba worker threads for this process (0 = all cores numba sees)."""
    import numba
    if n > 0:
        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))


class WriterSink:
    """Forwards samples and snapshots to the writer, progress to the reporter."""

    def __init__(self, writer: Writer | None, reporter=None):
        self.writer = writer
        self.reporter = reporter
        self.n_samples = 0
        self.n_snapshots = 0

    def on_sample(self, sim, s):
        if self.writer is not None:
            self.writer.append_sample(sim.clock.step, sim.clock.time, s)
        self.n_samples += 1
        if self.reporter:
            self.reporter.sample(sim, s)

    def on_snapshot(self, sim, label, snap):
        if self.writer is not None:
            self.writer.write_snapshot(**snap)
        self.n_snapshots += 1

    def on_progress(self, sim, fraction):
        if self.reporter:
            self.reporter.progress(sim, fraction)


def run(config, out_path: str | os.PathLike | None = None, *, overwrite: bool = False,
        reporter=None, command: str = "") -> dict:
    """Run ``config`` (a resolved :class:`fibernet.config.Config`) and write ``out_path``.

    Returns a summary: counts after relaxation, the final sample, wall time, path.
    ``out_path=None`` runs without writing a file (tests, benchmarks).
    """
    set_threads(config.numerics.threads)
    t0 = time.perf_counter()
    writer = None
    write_path = None
    if out_path is not None:
        write_path = os.fspath(out_path)
        if overwrite and os.path.exists(write_path):
            # keep the old result until the new one is complete
            d, name = os.path.split(os.path.abspath(write_path))
            write_path = os.path.join(d, f".{name}.partial")
        writer = Writer(write_path, config_toml=config.to_toml(), seed=config.seed,
                        versions=versions(), creator_version=__version__, overwrite=overwrite,
                        command=command or " ".join(sys.argv))
    try:
        sim = Simulation(config)
        sink = WriterSink(writer, reporter)
        if reporter:
            reporter.start(sim)
        final = sim.run(sink)
        relaxed = sim.relaxed
        summary = {
            "path": None if out_path is None else os.fspath(out_path),
            "fibers": sim.net.n_fibers,
            "initial_contacts": sim.build_info.n_contacts,
            "D_c": sim.build_info.D_c,
            "relaxed_nodes": int(relaxed["nodes"]),
            "relaxed_Z_mean": float(relaxed["Z_mean"]),
            "relaxed_sigma_c": float(relaxed["sigma_c"]),
            "relaxed_stress": np.asarray(relaxed["stress"]).tolist(),
            "relax_time": float(sim.relax_time),
            "relax_settled": bool(sim.relax_settled),
            "final_d_over_d0": float(final["d_over_d0"]),
            "final_sigma_c": float(final["sigma_c"]),
            "final_nodes": int(final["nodes"]),
            "final_Z_mean": float(final["Z_mean"]),
            "steps": int(sim.clock.step),
            "samples": sink.n_samples,
            "snapshots": sink.n_snapshots,
            "wall_time": time.perf_counter() - t0,
        }
        if writer is not None:
            for k, v in summary.items():
                if k != "path":
                    writer.set_attr(k, v)
            writer.close(complete=True)
            writer = None
            if write_path != os.fspath(out_path):
                os.replace(write_path, out_path)
        if reporter:
            reporter.finish(sim, summary)
        return summary
    finally:
        if writer is not None:
            writer.close(complete=False)
