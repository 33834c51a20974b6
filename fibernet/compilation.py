"""Numba's compilation as a run meets it: whether this run compiles the step loop
(numba's on-disk cache holds none for this code and this machine), about how long
that takes, and how long it took.

The first run after an install (or after the kernels' source changed) compiles the
step loop, tens of seconds on a laptop core (docs/performance.md, "Start-up"); every
later run loads it from the cache in well under a second. The estimate scales this
machine's compilation of the network build's kernels, which a run compiles first, by
:data:`STEP_OVER_BUILD`, the ratio of the two measured on the development machine:
compile speed differs between machines far more than that ratio does.
"""

from __future__ import annotations

import contextlib

# seconds to compile the step loop and the sampling kernels over seconds to compile
# the build's kernels (rods.close_pairs, greedy_contacts, segment_closest), both from an
# empty cache: 22.5 s / 1.6 s on the development machine (numba 0.68, Python 3.11)
STEP_OVER_BUILD = 14.0
# the estimate where the build's kernels came from the cache (nothing to scale)
DEFAULT_SECONDS = 25.0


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
    """True when the next run compiles the step loop (``kernels.step.run_steps``)."""
    from .kernels.step import run_steps

    return cached(run_steps) is False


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


def note(build_compile_seconds: float) -> str | None:
    """The line a run prints before its first steps when they compile the step loop
    (None when they do not): ``compiling kernels, first run only, about N s``."""
    if not step_loop_cold():
        return None
    if build_compile_seconds > 0.2:
        seconds = STEP_OVER_BUILD * build_compile_seconds
    else:
        seconds = DEFAULT_SECONDS
    return f"compiling kernels, first run only, about {_round(seconds)} s"


def _round(s: float) -> str:
    """To the second below 20 s, to 5 s above, 5 s at least: an estimate, not a
    measurement."""
    s = max(s, 5.0)
    if s < 20:
        return f"{round(s):d}"
    return f"{int(s / 5.0 + 0.5) * 5:d}"
