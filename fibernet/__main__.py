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
        # not one it was started with ignored: nohup's SIGHUP, a background job's SIGINT
        if hasattr(signal, name) and signal.getsignal(getattr(signal, name)) is not signal.SIG_IGN:
            signal.signal(getattr(signal, name), _stop_at_once)
    from .cli import entry

    entry()


if __name__ == "__main__":
    main()
