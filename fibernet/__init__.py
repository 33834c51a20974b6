"""fibernet: slip-link simulations of long-fiber networks under uniaxial compression.

Public API::

    cfg = fibernet.load_config("configs/quickstart.toml", ["compress.rate=0.1"])
    summary = fibernet.run(cfg, "out.h5")
    res = fibernet.load("out.h5")        # observables, snapshots, config (docs/api.md)
"""

__version__ = "0.1.0"

from .config import Config, ConfigError, load_config  # noqa: E402

__all__ = ["Config", "ConfigError", "load", "load_config", "run", "__version__"]


def __getattr__(name):
    # run and load are imported on first use, not here: they import numba, and numba
    # reads NUMBA_NUM_THREADS once, at its import, failing with a long traceback on a
    # bad value. Importing fibernet.cli must stay numba-free so the command line can
    # refuse a bad value in one line first (cli.check_thread_env).
    if name == "run":
        from .runner import run as value
    elif name == "load":
        from .api import load as value
    else:
        raise AttributeError(f"module 'fibernet' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
