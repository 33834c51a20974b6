"""Numba's compilation as a run meets it: whether this run compiles the step's
kernels (numba's on-disk cache does not hold them for this code and machine), about
how long that takes, and how long it took.

The first run after an install (or after the kernels' source changed) compiles the
step's kernels, ten seconds and more on a laptop core (docs/performance.md,
"Performance II"); every later run loads them from the cache in well under a second.
The step loop itself is Python (``kernels.step.run_steps``): nothing compiles it.
The estimate scales this machine's compilation of the network build's kernels, which a
run compiles first, by :data:`STEP_OVER_BUILD`, the ratio of the two measured on the
development machine: compile speed differs between machines far more than that ratio
does.

A first run on more than one core compiles in two processes at once
(:func:`start_helper`, :func:`before_first_steps`): numba compiles one function at a
time under a global lock, and the topology pass is about half of the step's
compilation. A helper process (``python -m fibernet.compilation topology``) compiles it
into numba's on-disk cache while the run builds its network and compiles the fiber and
node passes; the step loop then finds the topology pass in the cache. The kernels are
compiled for explicit signatures, the types of the records a run passes, taken from a
network of two free fibers: nothing is executed. Whatever becomes of the helper
(killed, failed, slow), the run compiles what is not in the cache itself: the helper
can only save time.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import os
import subprocess
import sys

# seconds a first run spends compiling and taking its first steps, without the helper,
# over seconds to compile the build's kernels (rods.close_pairs, greedy_contacts,
# segment_closest), both from an empty cache, in one process: 28.4 s / 2.8-3.3 s
# (quickstart, numba 0.68, Python 3.11, 2026-12-17), less the 2.6 s the topology
# pass's stages lost with their CPython wrappers (12.5 while the step loop was compiled)
STEP_OVER_BUILD = 9.0
# the estimate where the build's kernels came from the cache (nothing to scale)
DEFAULT_SECONDS = 25.0
# the compilation with the helper process over the compilation without it: a new
# user's first quickstart on a fresh install took 10.5 s where the build's kernels
# took ~2.8 s (2026-12-17, ceddbdd; the estimate with 0.6 said 16 s)
WITH_HELPER = 0.45


def cached(dispatcher) -> bool | None:
    """Whether ``dispatcher`` (an ``@njit(cache=True)`` function) is compiled in this
    process or held by numba's cache for its present source (an index with entries);
    None where numba's cache cannot be asked (its private API changed)."""
    if dispatcher.signatures:
        return True
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:
        return None


def step_loop_cold() -> bool:
    """True when the next run compiles one of the kernels the step loop calls (the
    groups "topology" and "passes" of :func:`signatures`)."""
    return any(cached(d) is False for g in GROUPS for d, _ in signatures(g))


@contextlib.contextmanager
def timer():
    """Times numba's compilation inside the block: yields a one-element list that holds
    the seconds spent compiling (nested compilations counted once) after it."""
    from numba.core import event

    out = [0.0]
    listener = event.TimingListener()
    with event.install_listener("numba:compile", listener):
        yield out
    out[0] = listener.duration if listener.done else 0.0


# -- compiling in two processes ---------------------------------------------------

_HELPER: subprocess.Popen | None = None
HELPER_TIMEOUT = 600.0  # seconds a run waits for its helper at most


@functools.lru_cache(maxsize=1)
def _signature_types():
    """numba types of what a run passes the step's kernels, from a network of two free
    fibers (the records' types do not depend on their sizes)."""
    import numpy as np
    from numba import typeof, types

    from .kernels import params as kparams
    from .kernels import topology as ktopo
    from .kernels.workspace import Workspace
    from .network import Network

    net = Network.empty(2, 8, 4, [6.0, 6.0, 6.0], 10.0)
    ws = Workspace(net)
    a = lambda x: typeof(x)  # noqa: E731
    return {
        # the arrays the step loop hands fiber_columns and fiber_images
        "images": (
            a(net.fib_nodes),
            a(net.Z),
            a(net.fimg),
            a(ws.fib_col),
            a(ws.nimg),
            a(ws.changed),
        ),
        "columns": (a(net.fib_nodes), a(net.Z), a(net.node_fib), a(ws.fib_col)),
        "net": typeof(net.arrays()),
        "ws": typeof(ws.step_scratch()),  # one row per thread, as the run passes it
        "topo": typeof(ws.topo_scratch(np.zeros(ktopo.N_COUNTERS, np.int64))),
        "p": typeof(np.zeros(kparams.SIZE)),
        "vec": typeof(np.zeros(3)),
        "w": typeof(ws.w_node),
        "f8": types.float64,
        "i8": types.int64,
        "b1": types.boolean,
    }


GROUPS = ("topology", "passes")


def signatures(group: str) -> list:
    """``[(dispatcher, signature), ...]`` of ``group``: "topology" (the helper's: the
    topology pass, with the search and creation it calls) or "passes" (the run's own
    share: the fiber and node passes and the press's sum as the step loop calls them,
    the sampling force pass as the engine calls it). Together they are every compiled
    kernel a run calls from the step loop except ``topology.renumber``
    (``numerics.renumber_every``, off by default), compiled where first used."""
    t = _signature_types()
    if group == "topology":
        from .kernels.topology import topology_pass

        return [(topology_pass, (t["net"], t["p"], t["topo"]))]
    if group == "passes":
        from .kernels.forces import compute_forces, fiber_columns, fiber_images
        from .kernels.step import _total, fiber_step, node_step

        return [
            (fiber_step, (t["net"], t["p"], t["f8"], t["ws"])),
            (node_step, (t["net"], t["ws"], t["p"], t["f8"], t["vec"], t["b1"])),
            (_total, (t["w"], t["i8"])),
            (compute_forces, (t["net"], t["p"], t["ws"], t["b1"], t["b1"])),
            (fiber_images, (*t["images"], t["b1"])),
            (fiber_columns, t["columns"]),
        ]
    raise ValueError(f"unknown group {group!r}; expected topology or passes")


def compile_group(group: str) -> None:
    """Compile :func:`signatures` of ``group`` into numba's cache (nothing runs)."""
    for dispatcher, sig in signatures(group):
        dispatcher.compile(sig)


def start_helper(cores: int | None = None) -> bool:
    """Start the helper process that compiles the topology pass, where the step's
    kernels are not in the cache and there is more than one core; True when started."""
    global _HELPER
    if _HELPER is not None or os.environ.get("FIBERNET_COMPILE_HELPER") == "0":
        return False
    if cores is None:
        from .machine import available_cores

        cores = available_cores()
    if cores < 2 or not step_loop_cold():
        return False
    try:
        _HELPER = subprocess.Popen(
            [sys.executable, "-m", "fibernet.compilation", "topology"],
            env=dict(os.environ, FIBERNET_COMPILE_PARENT=str(os.getpid())),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    except OSError:
        return False
    return True


def before_first_steps() -> None:
    """Where the run first steps: with a helper at work, compile the fiber and node
    passes here, then wait for the helper (the step loop then loads the topology
    pass from the cache). A no-op without a helper."""
    global _HELPER
    helper = _HELPER
    if helper is None:
        return
    try:
        compile_group("passes")
        try:
            # a helper that hangs must not hang the run: past this the run compiles
            # what is missing itself (a helper takes ~11 s on a 2-core laptop)
            helper.wait(timeout=HELPER_TIMEOUT)
        except subprocess.TimeoutExpired:
            pass
    finally:
        stop_helper()
        _HELPER = None


@atexit.register
def stop_helper(urgent: bool = False) -> None:
    """Kill the helper if it is still at work: a run that ends or is stopped first
    leaves no compiler behind (at exit, and as a stop's abort action, which also runs
    where a hard stop skips the exit handlers; ``urgent`` is that action's argument)."""
    helper = _HELPER
    if helper is not None and helper.poll() is None:
        helper.kill()
        helper.wait()


def warm(cores: int, say=None, stop=None) -> bool:
    """Compile the step's kernels into the cache here, if they are not there, with the
    helper where ``cores`` > 1: what a sweep does once before its points start, so that
    its workers load the kernels instead of each compiling them. ``say`` gets the
    :func:`note` line; ``stop`` (a StopFlag) kills the helper with the sweep. True if
    it compiled."""
    if not step_loop_cold():
        return False
    if start_helper(cores) and stop is not None:
        stop.on_abort(stop_helper)
    line = note(0.0)
    if line and say is not None:
        say(line)
    before_first_steps()
    for group in GROUPS:  # what the helper and before_first_steps did not
        compile_group(group)
    return True


def note(build_compile_seconds: float) -> str | None:
    """The line a run prints before its first steps when they compile the step's
    kernels (None when they do not): ``compiling kernels, first run only, about N s``."""
    if not step_loop_cold():
        return None
    if build_compile_seconds > 0.2:
        seconds = STEP_OVER_BUILD * build_compile_seconds
    else:
        seconds = DEFAULT_SECONDS
    if _HELPER is not None and _HELPER.poll() in (None, 0):  # at work, or done
        seconds *= WITH_HELPER
    return f"compiling kernels, first run only, about {_round(seconds)} s"


def _round(s: float) -> str:
    """To the second below 20 s, to 5 s above, 5 s at least: an estimate, not a
    measurement."""
    s = max(s, 5.0)
    if s < 20:
        return f"{round(s):d}"
    return f"{int(s / 5.0 + 0.5) * 5:d}"


if __name__ == "__main__":  # the helper process: python -m fibernet.compilation topology
    if sys.argv[1:] == ["topology"]:
        from .guard import exit_with_parent

        exit_with_parent(int(os.environ.get("FIBERNET_COMPILE_PARENT", os.getppid())))
        compile_group("topology")
    else:
        sys.exit("usage: python -m fibernet.compilation topology")
