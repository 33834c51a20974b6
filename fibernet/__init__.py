"""fibernet: slip-link simulations of long-fiber networks under uniaxial compression.

Public API::

    cfg = fibernet.load_config("configs/quickstart.toml", ["compress.rate=0.1"])
    summary = fibernet.run(cfg, "out.h5")
    res = fibernet.load("out.h5")        # observables, snapshots, config (docs/api.md)
"""
__version__ = "0.1.0"

from .config import Config, ConfigError, load_config  # noqa: E402
from .runner import run  # noqa: E402
from .api import load  # noqa: E402

__all__ = ["Config", "ConfigError", "load", "load_config", "run", "__version__"]
