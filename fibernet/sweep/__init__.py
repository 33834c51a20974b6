"""Parameter sweeps over fiber length, press rate or speed, or any numeric key:
plan, execute, summarize.

A sweep is a plan of :class:`Point` s, each a complete config (the base config with
the swept key and the seed changed) and the file it writes. Every executor (in
this process, a local process pool, a Dask cluster) runs a point through
:func:`run_point`, which calls :func:`fibernet.runner.run`, the path ``fibernet run``
takes, so a point's file is what ``fibernet run`` would have written for that config.

Files of one sweep live in one directory: one HDF5 file per point, ``sweep.json``
(what the sweep is, so that it can be summarized or plotted later from the
directory alone) and the summary (``summary.csv``, ``summary_stats.csv``,
``summary.h5``). The formats are described in ``docs/batch.md``.

The package has three parts, each name below re-exported here (``sweep.make_plan``):

* :mod:`.plans`: the plan (:class:`Point`, :func:`make_plan`, which keys can be
  swept (:func:`sweepable`), seeds, file names, :func:`check_plan`), ``sweep.json``
  (:func:`write_manifest`, :func:`plan_from_directory`), the plan of a folder of
  runs made by hand (:func:`plan_from_runs`), the state of a point's file
  (:func:`point_status`) and :class:`SweepError`, the one error of the package.
* :mod:`.executors`: running points (:func:`execute`, serially, in a process pool or
  on Dask, chosen by :func:`choose_executor`); :func:`run_point` is what each runs.
* :mod:`.summaries`: the finished points on one d/d0 grid (:func:`summarize`,
  :func:`collect`, :func:`stats`), the power law sigma_c ~ value^m of a rate or
  speed sweep (:func:`power_law`) and the summary files (written and read back).
"""

from __future__ import annotations

from .executors import (
    available_cores,
    choose_executor,
    execute,
    run_point,
    start_line,
    stop_grace,
    threads_per_job,
)
from .plans import (
    EXPONENT_FORM,
    IMPLIED,
    MANIFEST,
    PARAMETERS,
    SEED,
    SHORT_NAMES,
    Point,
    SweepError,
    check_plan,
    derive_seed,
    format_value,
    make_plan,
    parse_values,
    plan_from_directory,
    plan_from_runs,
    point_filename,
    point_status,
    read_manifest,
    short_name,
    sweepable,
    write_manifest,
)
from .summaries import (
    GRID_STEP,
    POINT_COLUMNS,
    POWER_LAW_COLUMNS,
    POWER_LAW_CSV,
    POWER_LAW_PARAMETERS,
    STATS_COLUMNS,
    STATS_CSV,
    SUMMARY_CSV,
    SUMMARY_H5,
    SUMMARY_OBSERVABLES,
    check_summary_names,
    collect,
    file_rows,
    grid,
    power_law,
    read_power_law,
    read_summary,
    stats,
    summarize,
    write_summary,
)

__all__ = [
    # plans
    "PARAMETERS",
    "SHORT_NAMES",
    "EXPONENT_FORM",
    "IMPLIED",
    "SEED",
    "MANIFEST",
    "SweepError",
    "Point",
    "parse_values",
    "format_value",
    "short_name",
    "sweepable",
    "point_filename",
    "derive_seed",
    "make_plan",
    "check_plan",
    "write_manifest",
    "read_manifest",
    "plan_from_directory",
    "plan_from_runs",
    "point_status",
    # executors
    "run_point",
    "available_cores",
    "check_summary_names",
    "threads_per_job",
    "choose_executor",
    "execute",
    "start_line",
    "stop_grace",
    # summaries
    "SUMMARY_CSV",
    "STATS_CSV",
    "SUMMARY_H5",
    "POWER_LAW_CSV",
    "SUMMARY_OBSERVABLES",
    "POINT_COLUMNS",
    "STATS_COLUMNS",
    "POWER_LAW_COLUMNS",
    "POWER_LAW_PARAMETERS",
    "GRID_STEP",
    "grid",
    "file_rows",
    "collect",
    "stats",
    "power_law",
    "write_summary",
    "summarize",
    "read_summary",
    "read_power_law",
]
