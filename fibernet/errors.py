"""One-line messages: the formatter every error text of fibernet passes through.

A fibernet error is one line naming the file or key it is about (docs/reliability.md),
so that it fits a log, a batch system's mail or a sweep's summary. The reasons it
quotes come from elsewhere (the operating system, HDF5, numpy, a TOML parser, a
user's value) and may span many lines; :func:`one_line` folds them.
"""

from __future__ import annotations

import re

__all__ = ["one_line"]

# HDF5 puts the operating system's reason deep inside a long, multi-line text
_HDF5_REASON = re.compile(r"error message = '([^']*)'")


def one_line(what: BaseException | str, *, typed: bool = False) -> str:
    """``what`` (an exception, or a text) as one line.

    Every line break, with the indentation around it, becomes one space; the text
    within a line is kept as it is (a value quoted in a message stays the user's).
    For an exception: HDF5's long texts are cut to their first part and the
    operating system's reason (``Unable to create file: Permission denied``), an
    exception without text gives its type name, and ``typed`` puts the type name in
    front (``OSError: ...``), for reports that gather errors of any kind.
    """
    text = " ".join(part.strip() for part in str(what).splitlines() if part.strip())
    if not isinstance(what, BaseException):
        return text
    why = _HDF5_REASON.search(text)
    if why:
        text = f"{text.split(' (')[0]}: {why.group(1)}"
    name = type(what).__name__
    if not text:
        return name
    return f"{name}: {text}" if typed else text
