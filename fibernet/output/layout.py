"""The layout of a fibernet output file, shared by its writer and its reader.

The format version, the chunk shapes, the names of the reserved attributes and
datasets, the snapshot arrays with their units, the unit attributes, the
per-sample checksum and the attribute encodings (fixed-length UTF-8 text,
JSON-valued attributes): what :mod:`.writer` puts in a file and :mod:`.reader`
expects to find there.
``docs/output.md`` describes every object.
"""

from __future__ import annotations

import os
import zlib

import h5py
import numpy as np

from ..vocabulary import DIMENSIONLESS, FRACTION, LENGTH, TIME, WALL

FORMAT_VERSION = 1
H5MD_VERSION = (1, 1)

# A position chunk of 1024 nodes is 24 KiB: large enough for cheap I/O on
# big networks, small enough that padding of small networks costs little.
NODE_CHUNK = 1024
FRAME_CHUNK = 256
SNAPSHOT_FRAME_CHUNK = 16

JSON_ATTRS = "_json_attrs"
SAMPLE_CRC = "sample_crc"
RESERVED_ATTRS = {"complete", "format_version", JSON_ATTRS}

# name -> (dtype, trailing shape, leading-size symbol, unit, description)
# Leading sizes: N nodes, M strands, F fibers; None = fixed shape.
SNAPSHOT_ARRAYS: dict[str, tuple[type, tuple[int, ...], str | None, str, str]] = {
    "edges": (np.float64, (3,), None, LENGTH, "box edge lengths (x, y, z)"),
    "node_id": (np.int64, (), "N", "", "persistent id of each slip-link"),
    "position": (np.float64, (3,), "N", LENGTH, "slip-link positions"),
    "node_fibers": (np.int64, (2,), "N", "", "indices of the two fibers joined by each slip-link"),
    "strand_nodes": (np.int64, (2,), "M", "", "node ids (a, b) at the ends of each strand"),
    "strand_n": (np.float64, (), "M", FRACTION, "fiber fraction n of each strand"),
    "strand_fiber": (np.int64, (), "M", "", "fiber index each strand belongs to"),
    "strand_image": (
        np.int32,
        (3,),
        "M",
        "",
        "periodic image shift: strand vector = position[b] - position[a] + image*edges",
    ),
    "end_n": (
        np.float64,
        (2,),
        "F",
        FRACTION,
        "fiber fraction n of the left and right dangling ends",
    ),
    "fiber_Z": (np.int64, (), "F", "", "number of slip-links on each fiber"),
}


# -- units ----------------------------------------------------------------------
# fibernet's reduced units (r0, zeta n0/k_e, ...) are outside H5MD's unit grammar
# (space-separated symbols with integer powers) and outside MDAnalysis's table,
# whose stock H5MDReader raises on a ``unit`` it does not know and, with its default
# convert_units=True, also on a ``unit`` that is missing. So each dataset's own
# unit is in FIBERNET_UNIT, the one fibernet reads; the H5MD ``unit`` attribute is
# written only where it says something a generic tool can parse (h5md_unit).
FIBERNET_UNIT = "fibernet_unit"
# fibernet units that H5MD's grammar spells the same way: the H5MD ``unit`` too
H5MD_SPELLED = frozenset({DIMENSIONLESS, WALL})
# The node trajectory's H5MD ``unit``: MDAnalysis's base units, so that its stock
# reader opens the file with default arguments and its conversion is the identity
# (1 r0 reads as 1 Angstrom, 1 zeta n0/k_e as 1 ps: the numbers as stored). They are
# stand-ins, not a claim about physical size; FIBERNET_UNIT beside them is the unit.
MDANALYSIS_STANDINS = {LENGTH: "Angstrom", TIME: "ps"}


def h5md_unit(unit: str, *, trajectory: bool = False) -> str | None:
    """The H5MD ``unit`` attribute for a dataset in fibernet unit ``unit``, or None
    for none: the stand-in on the node trajectory (``trajectory``), the unit itself
    where H5MD spells it so, else None."""
    if trajectory and unit in MDANALYSIS_STANDINS:
        return MDANALYSIS_STANDINS[unit]
    return unit if unit in H5MD_SPELLED else None


def set_units(attrs, unit: str, *, trajectory: bool = False) -> None:
    """Write ``unit`` (a fibernet unit, ``""`` for none) into the attributes ``attrs``
    of one dataset: FIBERNET_UNIT always, H5MD's ``unit`` as :func:`h5md_unit` says.

    ``unit`` is a variable-length ASCII string, unlike every other text attribute
    (:func:`text_attr`): MDAnalysis looks it up as ``str``, and h5py reads
    fixed-length text as bytes. fibernet reads it only in files without
    FIBERNET_UNIT (:func:`stored_unit`), so in its own files a damage in the
    unchecksummed global heap cannot change what fibernet reads.
    """
    attrs[FIBERNET_UNIT] = text_attr(unit)
    h5md = h5md_unit(unit, trajectory=trajectory)
    if h5md is not None:
        attrs.create("unit", h5md, dtype=h5py.string_dtype("ascii"))


def stored_unit(attrs) -> str:
    """The fibernet unit of a dataset from its attributes ``attrs``; ``""`` if none.

    Files written before FIBERNET_UNIT existed kept the reduced unit in ``unit``.
    """
    for key in (FIBERNET_UNIT, "unit"):
        if key in attrs:
            return str(to_python(attrs[key]))
    return ""


# -- a new file's name while it is made -------------------------------------------
# A new output is built under a name of its own, ``.OUT.XXXXXXXX.creating`` beside
# OUT (made exclusively, so never a file fibernet did not create), and renamed to OUT
# once its skeleton is on disk: a kill while HDF5 writes a new file's first blocks
# then leaves no truncated OUT, which neither a reader nor a resume could open, only
# this file, which the next run of OUT removes (fibernet.ownership.remove_stale).
CREATING_SUFFIX = ".creating"


def creating_prefix(out: str) -> str:
    """The start of the name ``out`` is built under (:data:`CREATING_SUFFIX`)."""
    return "." + os.path.basename(out) + "."


def private_files(beside: str, prefix: str, suffix: str) -> list[str]:
    """The files in ``beside``'s directory named ``prefix``, eight characters and
    ``suffix``: the names ``tempfile.mkstemp`` makes, under which fibernet writes a file
    of its own (made exclusively, never a name the user gave) before renaming it."""
    d = os.path.dirname(os.path.abspath(beside))
    try:
        names = os.listdir(d)
    except OSError:
        return []
    return sorted(
        os.path.join(d, n)
        for n in names
        if n.startswith(prefix) and n.endswith(suffix) and len(n) == len(prefix) + 8 + len(suffix)
    )


def creating_files(out: str) -> list[str]:
    """The files beside ``out`` a fibernet writer left while building it (killed before
    the rename), by name: hidden, ``out``'s name, eight characters, CREATING_SUFFIX."""
    return private_files(out, creating_prefix(out), CREATING_SUFFIX)


class OutputError(Exception):
    """A fibernet output file cannot be written or read; the message is one line naming the file."""


class WriteError(OutputError):
    """Writing to an open file failed (full disk, file size limit, I/O error).

    After this HDF5 may hold unwritable state for the file: the caller should not
    expect a clean close, and the file is to be rebuilt from its checkpoint.
    """


def checked_array(ds: h5py.Dataset, path: str, what: str) -> np.ndarray:
    """The data of a snapshot dataset, checked against the CRC it was written with
    (its ``crc32`` attribute, where it has one); :class:`OutputError` naming ``what``
    where they differ."""
    a = ds[()]
    crc = ds.attrs.get("crc32")
    if crc is not None and int(crc) != zlib.crc32(np.ascontiguousarray(a).tobytes()):
        raise OutputError(
            f"{path}: damaged fibernet output file ({what} does not match its checksum)"
        )
    return a


def sample_crc(step: int, time: float, values: dict) -> int:
    c = zlib.crc32(np.int64(step).tobytes())
    c = zlib.crc32(np.float64(time).tobytes(), c)
    for name in sorted(values):
        c = zlib.crc32(np.ascontiguousarray(values[name]).tobytes(), c)
    return c


def text_attr(value: str) -> np.ndarray:
    """A string attribute value as fixed-length UTF-8.

    Variable-length strings live in HDF5's global heap, which has no checksum: a
    damaged byte there reads back as silently different text, and a damaged heap
    length can hang the reader. Fixed-length strings sit in the attribute itself,
    under the object header's checksum.
    """
    data = str(value).encode("utf-8")
    return np.array(data, dtype=h5py.string_dtype("utf-8", max(1, len(data))))


def json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


def to_python(value):
    """HDF5 attribute -> plain Python value (str, int, float, bool, list or ndarray)."""
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.generic):
        return to_python(value.item())
    if isinstance(value, np.ndarray):
        if value.dtype.kind in ("S", "O", "U"):
            return [to_python(v) for v in value.tolist()]
        return value
    return value
