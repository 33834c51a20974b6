"""``python -m fibernet`` and the ``fibernet`` console script: :func:`main`.

A stop signal before :func:`fibernet.cli.entry` installs its own handling (while
Python imports click and the command line, the first ~0.1 s) ends the process with
one line and 128 + signal; it was a KeyboardInterrupt traceback (Ctrl-C) or a bare
kill. Nothing has been written by then.
"""

import os
import signal
import sys


def _stop_at_once(signum, frame):
    try:
        sys.stderr.write(f"fibernet: interrupted by {signal.Signals(signum).name}\n")
        sys.stderr.flush()
    except Exception:  # the exit below is all that matters here
        pass
    os._exit(128 + signum)


def main() -> None:
    for name in ("SIGINT", "SIGTERM", "SIGHUP", "SIGUSR1"):
        s = getattr(signal, name, None)
        # not nohup's SIGHUP (guard.answered_signals, which cannot be imported yet)
        if s is not None and not (name == "SIGHUP" and signal.getsignal(s) is signal.SIG_IGN):
            signal.signal(s, _stop_at_once)
    from .cli import entry

    entry()


if __name__ == "__main__":
    main()
