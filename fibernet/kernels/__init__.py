"""Pure ``@njit`` kernels over the flat arrays of :class:`fibernet.network.Network`.

Every kernel takes preallocated outputs, allocates nothing on the hot path and is
gather-style, so its result does not depend on the number of threads. The scratch
arrays they take are allocated by :class:`~fibernet.kernels.workspace.Workspace`.

Numba's on-disk cache (``cache=True``) keys a function on its own source file
only: a kernel that calls into another file (``topology.topology_pass`` calls the
search's and the creation's) would keep running a stale copy of its callees after they
change. So the kernels are compiled into a cache directory named after a hash of all
kernel sources, below ``$NUMBA_CACHE_DIR`` if set, else ``~/.cache/fibernet/numba``.

The stages of the topology pass (the removal and creation passes, the search's steps,
the slot and node edits) are compiled without numba's CPython wrapper
(``no_cpython_wrapper=True``): only compiled code calls them in a run, and their
wrappers, which unbox every array of the records they take, were a sixth of the
topology pass's compilation (15.0 -> 12.2 s, docs/performance.md). Tests and
benchmarks that call one on its own go through :func:`from_python`.
"""

import hashlib
import os
import pathlib

from numba import njit
from numba.core import config as _numba_config

_ENTRIES = {}


def from_python(kernel):
    """A Python-callable entry to ``kernel``, one of the kernels compiled without
    numba's CPython wrapper: a compiled function that calls it with the arguments it
    is given, one per kernel and process. For tests and benchmarks: compiled where
    first called (not cached), so a run never pays for it."""
    call = _ENTRIES.get(kernel)
    if call is None:

        @njit(nogil=True)
        def call(*args):
            return kernel(*args)

        _ENTRIES[kernel] = call
    return call


def _cache_dir() -> str:
    here = pathlib.Path(__file__).parent
    digest = hashlib.sha1()
    for p in sorted(here.glob("*.py")):
        digest.update(p.name.encode())
        digest.update(p.read_bytes())
    base = _numba_config.CACHE_DIR or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "fibernet",
        "numba",
    )
    return os.path.join(base, "kernels-" + digest.hexdigest()[:16])


# Decorate every kernel under our cache directory, then give numba back the user's
# setting so that their own cached functions are not affected.
_user_cache_dir = _numba_config.CACHE_DIR
_numba_config.CACHE_DIR = _cache_dir()
try:
    from . import (  # noqa: F401,E402
        forces,
        geometry,
        motion,
        orientation,
        params,
        rods,
        search,
        sliding,
        step,
        topology,
    )
finally:
    _numba_config.CACHE_DIR = _user_cache_dir
