"""TOML text: config values, keys and tables as ``Config.to_toml`` writes them and as
messages show a key. fibernet's one writer of TOML (``tomllib`` reads it); every
value it writes reads back to the same value (floats by their shortest repr).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

_BARE_KEY_CHARS = set("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")


def toml_string(s: str) -> str:
    out = []
    for ch in s:
        code = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif code < 0x20 or code == 0x7F:
            out.append({"\n": "\\n", "\t": "\\t", "\r": "\\r"}.get(ch, f"\\u{code:04x}"))
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def key_text(section: str, name: str) -> str:
    """Dotted key for messages, quoting a name that is not a bare TOML key."""
    shown = name if name and set(name) <= _BARE_KEY_CHARS else toml_string(name)
    return f"{section}.{shown}" if section else shown


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write non-finite float {value!r}")
        return repr(value)  # shortest repr round-trips exactly and is valid TOML
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as a TOML value")


def dict_to_toml(d: Mapping[str, Any], notes=None, commented=()) -> str:
    """TOML of a config dict; ``notes``: {dotted key: text} written after the value as a
    comment, ``commented``: dotted keys written as comments (loading leaves them out)."""
    notes = notes or {}
    lines = ["# fibernet run configuration (fully resolved)"]
    tables = [(k, v) for k, v in d.items() if isinstance(v, Mapping)]

    def line(key: str, k: str, v) -> str:
        text = f"{'# ' if key in commented else ''}{k} = {toml_value(v)}"
        return f"{text}  # {notes[key]}" if key in notes else text

    # Top-level keys must precede the first table header in TOML.
    for k, v in d.items():
        if not isinstance(v, Mapping):
            lines.append(line(k, k, v))
    for name, table in tables:
        if not table:
            continue  # no header for an absent optional section ([material])
        lines.append("")
        lines.append(f"[{name}]")
        for k, v in table.items():
            lines.append(line(f"{name}.{k}", k, v))
    return "\n".join(lines) + "\n"
