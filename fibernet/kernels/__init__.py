"""Pure ``@njit`` kernels over the flat arrays of :class:`fibernet.network.Network`.

Every kernel takes preallocated outputs, allocates nothing on the hot path and is
gather-style, so its result does not depend on the number of threads. The scratch
arrays they take are allocated by :class:`~fibernet.kernels.workspace.Workspace`.

Numba's on-disk cache (``cache=True``) keys a function on its own source file
only: a kernel that calls into another file (``topology.topology_pass`` calls the
search's and the creation's) would keep running a stale copy of its callees after they
change. So the
kernels are compiled into a cache directory named after a hash of all kernel
sources, below
``$NUMBA_CACHE_DIR`` if set, else ``~/.cache/fibernet/numba``.
"""

import hashlib
import os
import pathlib

from numba.core import config as _numba_config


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
