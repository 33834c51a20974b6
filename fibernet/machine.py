"""What this machine gives a process: the cores it may use, the memory it may still
take (the batch system's allocation where it sets one), and how freed memory goes
back to the system. Read, never assumed: a batch job's cgroup and CPU set are
smaller than the node.
"""

from __future__ import annotations

import os


def available_cores() -> int:
    """Cores this process may use (the batch system's allocation where it sets one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


# glibc's mallopt parameters, and the size from which allocations are mapped, not taken
# from the heap (glibc's own starting value, kept fixed)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
MMAP_FROM_BYTES = 128 * 1024


def return_freed_memory() -> bool:
    """Make glibc give freed memory back to the system: allocations from
    :data:`MMAP_FROM_BYTES` up mapped and unmapped by themselves, and the heap's free top
    trimmed from that size. True where set (glibc), False elsewhere (nothing changes).

    By default glibc raises its mapping threshold after each large block is freed (up
    to 32 MiB), so the temporaries of the build and of the first topology passes come
    from the heap and stay in the process when freed; the next ones are placed beside
    them, not in them. Measured at 64^3 (paper.toml, build, 40 relaxation and 60
    compression steps): peak RSS 344 -> 319 B per strand, resident after the first
    passes 303 -> 263 (docs/performance.md, "Memory"). Numbers are unchanged: this is
    where memory comes from, not what is computed. For fibernet's own processes only (the
    command line, sweep workers): a library import changes no allocator of its caller.
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (macOS, musl builds without mallopt)
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, MMAP_FROM_BYTES) == 1
    return bool(mallopt(_M_TRIM_THRESHOLD, MMAP_FROM_BYTES) == 1 and ok)


def available_memory() -> int | None:
    """Bytes this process may still use: MemAvailable from /proc/meminfo (else free
    physical pages from ``os.sysconf``), lowered to the room left under this process's
    cgroup memory limit where there is one (batch systems set it per job). ``None``
    when none of these can be read."""
    free = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    free = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if free is None:
        try:
            free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return None
    room = _cgroup_room()
    return free if room is None else min(free, room)


def _cgroup_room() -> int | None:
    """limit - usage of this process's memory cgroup (v2 or v1), None when unlimited."""
    try:
        with open("/proc/self/cgroup") as fh:
            entries = [line.rstrip("\n").split(":", 2) for line in fh]
    except OSError:
        return None
    candidates = []
    for _, controllers, path in (e for e in entries if len(e) == 3):
        if controllers == "":  # v2
            for d in (f"/sys/fs/cgroup{path}", "/sys/fs/cgroup"):
                candidates.append((f"{d}/memory.max", f"{d}/memory.current"))
        elif "memory" in controllers.split(","):  # v1
            for d in (f"/sys/fs/cgroup/memory{path}", "/sys/fs/cgroup/memory"):
                candidates.append((f"{d}/memory.limit_in_bytes", f"{d}/memory.usage_in_bytes"))
    for limit_file, usage_file in candidates:
        try:
            with open(limit_file) as fh:
                limit = fh.read().strip()
            with open(usage_file) as fh:
                usage = int(fh.read().strip())
        except (OSError, ValueError):
            continue
        if limit == "max" or int(limit) >= 2**62:  # v1 writes "unlimited" as ~2^63
            return None
        return max(0, int(limit) - usage)
    return None
