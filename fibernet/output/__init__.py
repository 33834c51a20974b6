"""HDF5 output of fibernet runs, laid out after H5MD 1.1.

One run writes one file.  Standard H5MD tools can read the time series under
``/observables`` and the node trajectory under ``/particles/nodes``; the full
network topology at selected moments, which H5MD has no element for, is kept
in ``/fibernet/snapshots``.  ``docs/output.md`` describes every object.

Units are the model's reduced units; each observable's unit and description, as
stored with it, come from the registry :mod:`fibernet.vocabulary`.

Three parts: :mod:`.layout` (what is where in a file: shared by the other two),
:mod:`.writer` (:class:`Writer`) and :mod:`.reader` (:func:`read` and the
integrity checks, :func:`is_complete`, :func:`observable_attrs`).
"""

from ..vocabulary import DIAGNOSTICS, OBSERVABLES
from .layout import FORMAT_VERSION, OutputError, WriteError
from .reader import file_kind, is_complete, is_foreign, observable_attrs, read
from .writer import Writer

__all__ = [
    "DIAGNOSTICS",
    "FORMAT_VERSION",
    "OBSERVABLES",
    "OutputError",
    "WriteError",
    "Writer",
    "file_kind",
    "is_complete",
    "is_foreign",
    "observable_attrs",
    "read",
]
