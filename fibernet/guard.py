"""What keeps a user's results safe while a run is under way.

* :class:`OutputLock`: ``OUT.h5.lock`` beside an output file, held with ``flock``
  for the whole run by the one process that writes ``OUT.h5`` (and its checkpoint).
  A second process (a requeued batch job, a second ``fibernet resume``, a sweep
  started twice on one folder) is refused in one line naming the owner's host and
  pid, before it opens anything for writing. The lock dies with its process, so a
  killed run leaves at most a stale lock file, which the next run takes over.
* :class:`StopFlag` and :func:`supervise`: the handling of SIGINT, SIGTERM, SIGHUP and SIGUSR1 that answers in
  every phase. The work runs in a worker thread while the main thread waits for it
  and handles signals (Python runs signal handlers in the main thread only, and the
  compiled kernels release the GIL, ``nogil=True``). The first signal asks the run to
  stop at its next safe point, where it checkpoints; if no safe point comes within
  ``GRACE`` seconds (a long build, a long compiled chunk on a big box) or a second
  signal comes, the abort actions the run registered on the flag run (write the
  checkpoint of the last safe point, remove a file that holds nothing yet, release
  the lock) and the process exits 128 + signal at once.

``docs/reliability.md`` lists every promise and the test that checks it.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import socket
import stat
import sys
import threading
import time

from .errors import one_line

LOCK_SUFFIX = ".lock"
_LOCK_FORMAT = "fibernet-lock"
# seconds between a stop request and the hard stop when no safe point comes: short
# enough that Ctrl-C answers within 2 s, long enough for a checkpoint of the paper
# system (~10 ms) or a 64^3 box (~0.3 s) to be written at the safe point itself
GRACE = 1.0

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None


class LockedError(OSError):
    """Another live process owns the output; the message is one line naming it."""


def lock_path(out_path) -> str:
    return os.fspath(out_path) + LOCK_SUFFIX


def _owner_text(record: dict) -> str:
    host, pid = record.get("host", "?"), record.get("pid", "?")
    since = record.get("started", "")
    return f"pid {pid} on {host}" + (f" (since {since})" if since else "")


def _read_record(fd: int) -> dict | None:
    """The lock file's JSON record; {} when empty; None when it is not a fibernet lock."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        raw = os.read(fd, 65536)
    except OSError:
        return None
    if not raw.strip():
        return {}
    try:
        rec = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return None
    return rec if isinstance(rec, dict) and rec.get("format") == _LOCK_FORMAT else None


def _pid_alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except (OSError, ValueError, TypeError) as e:
        return getattr(e, "errno", None) == errno.EPERM
    return True


def busy(out_path, owner: str) -> LockedError:
    """The error for ``out_path`` held by a live process, ``owner`` ("pid N on HOST")."""
    return LockedError(
        f"{os.fspath(out_path)} is being written by another fibernet process, {owner} "
        f"(lock {lock_path(out_path)}); wait for it to finish or stop it first"
    )


# owner_of holds a shared lock for microseconds; an exclusive lock refused that long
# is tried again, this often, this far apart (a run's lock is held for hours)
PROBE_RETRIES = 20
PROBE_WAIT_S = 0.005


class OutputLock:
    """Exclusive ownership of one output file, for one process, for one run.

    ``acquire()`` raises :class:`LockedError` while another process holds it, and
    refuses a ``OUT.lock`` that is not a fibernet lock (a file fibernet did not
    write is never overwritten). ``release()`` removes the lock file. Safe across
    processes on one host and, where the file system supports ``flock`` (local
    disks, NFSv4, Lustre with flock), across hosts.
    """

    def __init__(self, out_path, command: str = ""):
        self.out = os.fspath(out_path)
        self.path = lock_path(self.out)
        self.command = command
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> OutputLock:
        if self._fd is not None:
            return self
        for _ in range(100):  # a lock file released and removed between open and flock: again
            # never through a link: a symbolic link at OUT.lock would have the record
            # written into (or a new file made at) its target, a hard link into the
            # user's other name for the file
            flags = (
                os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0)
            )
            try:
                fd = os.open(self.path, flags, 0o644)
            except OSError as e:
                if os.path.islink(self.path):
                    raise LockedError(
                        f"{self.path} is a symbolic link, not a fibernet lock file; remove "
                        f"it or choose another output name"
                    ) from None
                raise LockedError(
                    f"{self.out}: cannot create lock file {self.path} ({e.strerror or e})"
                ) from None
            if os.fstat(fd).st_nlink > 1:
                os.close(fd)
                raise LockedError(
                    f"{self.path} has other names (hard links), so it is not a fibernet lock "
                    f"file; remove it or choose another output name"
                )
            try:
                locked = self._try_lock(fd)
            except BaseException:
                os.close(fd)
                raise
            if not locked:
                rec = _read_record(fd) or {}
                os.close(fd)
                if getattr(self, "_unsure", False):
                    # a requeued job on another node after a node failure: said how to
                    # go on, or it is refused the same way forever
                    raise LockedError(
                        f"{self.out} may be being written by {_owner_text(rec)}: this file "
                        f"system has no flock, so fibernet cannot tell whether a process "
                        f"on another host still runs; if it does not (a failed node), "
                        f"remove {self.path} and run again"
                    )
                raise busy(self.out, _owner_text(rec))
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            rec = _read_record(fd)
            if rec is None:
                os.close(fd)
                raise LockedError(
                    f"{self.path} exists and is not a fibernet lock file; "
                    f"remove it or choose another output name"
                )
            record = {
                "format": _LOCK_FORMAT,
                "host": socket.gethostname(),
                "pid": os.getpid(),
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "output": self.out,
                "command": self.command,
            }
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, (json.dumps(record) + "\n").encode("utf-8"))
            self._fd = fd
            return self
        raise LockedError(
            f"{self.out}: lock file {self.path} keeps changing; is another "
            f"process starting the same run?"
        )

    def _try_lock(self, fd: int) -> bool:
        if fcntl is None:
            return True
        try:
            for attempt in range(PROBE_RETRIES):
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    return True
                except BlockingIOError:
                    # held: by a live run (for good), or for a moment by owner_of's
                    # shared probe (`fibernet inspect DIR` of a running sweep), which
                    # must not fail a point that is starting
                    if attempt + 1 == PROBE_RETRIES:
                        return False
                    time.sleep(PROBE_WAIT_S)
            return False
        except OSError as e:
            if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                raise
        # no flock on this file system: the record's pid decides, on this host only
        rec = _read_record(fd)
        if (
            rec
            and rec.get("host") == socket.gethostname()
            and _pid_alive(rec.get("pid"))
            and rec.get("pid") != os.getpid()
        ):
            return False
        if rec and rec.get("host") not in (None, socket.gethostname()):
            self._unsure = True
            return False  # cannot tell whether it lives: the safe answer
        return True

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            # removed while still held, so nobody can lock the old file and think it theirs
            os.unlink(self.path)
        except OSError:
            pass
        os.close(fd)

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc) -> bool:
        self.release()
        return False


def owner_of(out_path) -> str | None:
    """Who holds ``out_path``'s lock now ("pid N on HOST"), or None when nobody does."""
    path = lock_path(out_path)
    if fcntl is None or not os.path.lexists(path):
        return None
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return None  # not a lock (a FIFO there made this open wait for good)
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _owner_text(_read_record(fd) or {})
        except OSError:
            return None
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def remove_dead_lock(out_path, pids) -> bool:
    """Remove ``out_path``'s lock file if it is a fibernet lock of this host written by
    one of ``pids``, processes known to be dead (a sweep's workers it killed, which ran
    no handler to release it), and nobody holds it now. Returns
    whether it was removed. Any other lock file, or a lock some process holds, stays."""
    path = lock_path(out_path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return False
    try:
        rec = _read_record(fd)
        if not rec or rec.get("host") != socket.gethostname() or rec.get("pid") not in pids:
            return False
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                return False
        os.unlink(path)
        return True
    except OSError:
        return False
    finally:
        os.close(fd)


# --------------------------------------------------------------------------
# stopping
# --------------------------------------------------------------------------


class StopFlag:
    """Asks a run to stop at its next safe point; set from a signal handler.

    ``on_abort(fn)`` registers what must happen if the process has to stop before
    the next safe point: ``fn(urgent)`` returns a short note or None, and ``urgent``
    (a second signal) asks it to skip anything slow, such as writing a checkpoint.
    The run removes its actions with the returned handle when they no longer apply.
    ``urgent`` set on the flag itself means: stop at the next safe point without a
    new checkpoint (a second signal where the process cannot be ended at once).
    """

    def __init__(self):
        self.signum = 0
        self.urgent = False
        self._actions: dict[int, object] = {}
        self._next = 0
        self.lock = threading.RLock()

    def request(self, signum: int) -> None:
        if not self.signum:
            self.signum = int(signum)

    def __bool__(self) -> bool:
        return self.signum != 0

    def on_abort(self, fn) -> int:
        with self.lock:
            self._next += 1
            self._actions[self._next] = fn
            return self._next

    def forget(self, handle: int) -> None:
        with self.lock:
            self._actions.pop(handle, None)

    def abort(self, urgent: bool = False) -> list[str]:
        """Run the abort actions, newest first; their notes, in that order."""
        notes = []
        with self.lock:
            actions = list(self._actions.values())[::-1]
            self._actions.clear()
        for fn in actions:
            try:
                note = fn(urgent)
            except Exception as e:  # an abort action must never stop the others
                note = f"({one_line(e)})"
            if note:
                notes.append(note)
        return notes


def exit_with_parent(parent: int) -> None:
    """In a process fibernet started (a first run's compile helper, a sweep's pool
    worker): end it when the process that started it, pid ``parent``, is gone: killed
    with -9, where nothing in it could stop its children, which would otherwise compile
    for nobody or wait for points forever. A daemon thread looks twice a second; a
    ``parent`` already gone ends it at once. A point cut off this way keeps its last
    checkpoint, as on any kill."""

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch, daemon=True, name="fibernet-parent-watch").start()


# The signals a fibernet command answers by stopping at its next safe point with a
# checkpoint: Ctrl-C, a batch system's stop (SIGTERM, and SIGUSR1 for SLURM's
# --signal=USR1@T warning before the time limit), a closed terminal (SIGHUP). Their
# default, ending the process at once, lost the work since the last checkpoint.
STOP_SIGNALS = tuple(
    getattr(signal, name)
    for name in ("SIGINT", "SIGTERM", "SIGHUP", "SIGUSR1")
    if hasattr(signal, name)
)


def answered_signals() -> tuple[int, ...]:
    """The :data:`STOP_SIGNALS` this process is to answer: all, but SIGHUP where it was
    started with it ignored. `nohup fibernet run ... &` ignores SIGHUP on purpose:
    answering it would stop the run the user kept going. (A shell's background job
    starts with SIGINT ignored too, yet `kill -INT` of a run has always stopped it at
    a checkpoint: that stays.)"""
    hup = getattr(signal, "SIGHUP", None)
    return tuple(
        s for s in STOP_SIGNALS if not (s == hup and signal.getsignal(s) is signal.SIG_IGN)
    )


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def grace_seconds() -> float:
    """Seconds from a stop request to the hard stop: ``FIBERNET_STOP_GRACE`` or GRACE."""
    try:
        return max(0.0, float(os.environ.get("FIBERNET_STOP_GRACE", GRACE)))
    except ValueError:
        return GRACE


def supervise(
    work, stop: StopFlag, *, echo=None, hard: bool = True, what: str = "the run", grace=None
):
    """Run ``work()`` in a worker thread and return its result (or raise its error).

    In the main thread the :data:`STOP_SIGNALS` set ``stop`` and print one line; the work is
    expected to stop at its next safe point. With ``hard`` (a command-line process),
    if the work has not ended :func:`grace_seconds` later, or on a second signal,
    ``stop.abort()`` runs and the process exits with 128 + signal (``echo`` gets the
    last line). Without ``hard`` (the CLI called in-process, as tests do) a second
    signal sets ``stop.urgent`` and the work stops at its next safe point without a
    new checkpoint, and a third leaves the worker behind. Called from another thread,
    where signals cannot be handled, it simply calls ``work()``. ``grace``: seconds to
    the hard stop instead of :func:`grace_seconds` (a sweep that waits for its workers'
    checkpoints itself, and ends them when they are late).
    """
    if threading.current_thread() is not threading.main_thread():
        return work()
    echo = echo or (lambda text: print(text, file=sys.stderr, flush=True))
    grace = grace_seconds() if grace is None else grace
    box: dict = {}
    asked = {"at": None, "count": 0}

    def handler(signum, frame):
        asked["count"] += 1
        if asked["count"] == 1:
            stop.request(signum)
            asked["at"] = time.monotonic()
            echo(
                f"fibernet: {signal_name(signum)} received; stopping at the next safe point "
                f"with a checkpoint (send it again to stop at once)"
            )
        else:
            stop.urgent = True

    def target():
        try:
            box["result"] = work()
        except BaseException as e:  # handed to the main thread as it is
            box["error"] = e

    old = {s: signal.signal(s, handler) for s in answered_signals()}
    try:
        worker = threading.Thread(target=target, name="fibernet-run", daemon=True)
        worker.start()
        while worker.is_alive():
            worker.join(0.05)
            if not worker.is_alive():
                break
            late = asked["at"] is not None and time.monotonic() - asked["at"] > grace
            if hard and (asked["count"] > 1 or late):
                _hard_stop(stop, echo, what, second=asked["count"] > 1, grace=grace)
            if not hard and asked["count"] > 2:
                # in process a stuck worker cannot be ended; a third signal leaves it
                # behind (a daemon thread) so that the caller, e.g. a test run under
                # `timeout`, can stop
                raise _abandoned(stop)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if "error" in box:
        raise box["error"]
    return box.get("result")


def _abandoned(stop: StopFlag):
    from .runner import Aborted

    return Aborted(stop.signum or signal.SIGTERM, None)


def _hard_stop(stop: StopFlag, echo, what: str, second: bool, grace: float):
    signum = stop.signum or signal.SIGTERM
    why = (
        f"a second {signal_name(signum)}"
        if second
        else f"{signal_name(signum)} (no safe point within {grace:g} s)"
    )
    notes = stop.abort(urgent=second)
    echo(f"fibernet: {what} stopped by {why}" + (": " + "; ".join(notes) if notes else ""))
    with contextlib.suppress(Exception):
        sys.stdout.flush()
        sys.stderr.flush()
    # the worker may be inside a compiled kernel or an HDF5 call: no interpreter
    # clean-up can be trusted to finish, and the abort actions have done what matters
    os._exit(128 + signum)


class Signalled(BaseException):
    """One of the :data:`STOP_SIGNALS` inside :func:`raise_on_signals`."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def raise_on_signals():
    """The :data:`STOP_SIGNALS` raise :class:`Signalled` in the main thread: for work that is plain
    Python and numpy (export), whose clean-up is its ``except`` clauses, so no worker
    thread or hard stop is needed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Signalled(signum)

    old = {s: signal.signal(s, handler) for s in answered_signals()}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


# --------------------------------------------------------------------------
# pause points: tests drive the moment of a signal or a kill, not the clock
# --------------------------------------------------------------------------

_PAUSE_COUNTS: dict[str, int] = {}


def pause_point(phase: str, stop: StopFlag | None = None) -> None:
    """Block here when ``FIBERNET_PAUSE_AT`` names this point; for tests only.

    ``FIBERNET_PAUSE_AT=PHASE[@K][:hold]`` pauses at the K-th (default 1st) pass of
    this process through a point of ``PHASE`` ("build", or the stage of a safe
    point: "relax", "compress", "hold"). While paused the file
    ``$FIBERNET_PAUSE_DIR/fibernet-paused`` (default: the working directory) exists,
    and ``$FIBERNET_PAUSE_ARRIVALS/PID`` for each process paused there where that
    directory is given;
    deleting it ends the pause, and so does a stop request unless ``:hold`` is given
    (which stands for a compiled kernel that cannot look at the flag). Unset, it
    costs one dictionary look-up.
    """
    spec = os.environ.get("FIBERNET_PAUSE_AT")
    if not spec:
        return
    name, _, mode = spec.partition(":")
    where, _, k = name.partition("@")
    if where != phase:
        return
    _PAUSE_COUNTS[phase] = _PAUSE_COUNTS.get(phase, 0) + 1
    if _PAUSE_COUNTS[phase] != (int(k) if k else 1):
        return
    marker = os.path.join(os.environ.get("FIBERNET_PAUSE_DIR", "."), "fibernet-paused")
    # and, where asked, one arrival file per process, so that a test of several
    # processes (the workers of a sweep) can wait until every one of them is paused
    arrivals = os.environ.get("FIBERNET_PAUSE_ARRIVALS")
    arrival = os.path.join(arrivals, str(os.getpid())) if arrivals else None
    if arrival:
        with open(arrival, "w") as fh:
            fh.write(f"{phase}\n")
    with open(marker, "w") as fh:
        fh.write(f"{os.getpid()} {phase}\n")
    t0 = time.monotonic()
    while os.path.exists(marker) and time.monotonic() - t0 < 600:
        if stop and mode != "hold":
            break
        time.sleep(0.01)
    with contextlib.suppress(OSError):
        os.remove(marker)
    if arrival:
        with contextlib.suppress(OSError):
            os.remove(arrival)
