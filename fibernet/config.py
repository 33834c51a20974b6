"""Run configuration: TOML file -> validated, frozen dataclasses.

Reduced units throughout: length ``r0``, energy ``k_e r0^2/n0``, time
``zeta n0/k_e``. Wall-clock settings (``output.*_every``) are in seconds.

:mod:`fibernet.schema` (``SCHEMA``, ``CROSS_CHECKS``) is the single source of truth
of every key; this module validates a TOML file or dict against it into a frozen
:class:`Config` (``load_config``, ``config_from_dict``, ``--set`` overrides), writes
a config back as TOML (:mod:`fibernet.tomltext`) and generates the reference in
``docs/config.md`` (``reference_markdown()``). The schema's names are re-exported
here. Regenerate the docs with ``python -m fibernet.config > docs/config.md``.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib  # type: ignore[no-redef]

from .errors import one_line
from .schema import (
    BOOL,
    CROSS_CHECKS,
    FIELDS,
    FLOAT,
    FLOATS,
    GAIN_DEFAULT,
    INT,
    OPT_FLOAT,
    PATH,
    RESULT_NEUTRAL_KEYS,
    SCHEMA,
    SECTIONS,
    STR,
    STR_OR_FLOATS,
    CrossCheck,
    Field,
    Range,
)
from .tomltext import dict_to_toml, key_text
from .vocabulary import ENERGY, FRACTION, LENGTH, TIME

__all__ = [
    "ConfigError",
    "GAIN_DEFAULT",
    "Range",
    "Field",
    "CrossCheck",
    "SCHEMA",
    "FIELDS",
    "SECTIONS",
    "CROSS_CHECKS",
    "RESULT_NEUTRAL_KEYS",
    "BoxConfig",
    "NetworkConfig",
    "ModelConfig",
    "NumericsConfig",
    "RelaxConfig",
    "CompressConfig",
    "HoldConfig",
    "OutputConfig",
    "MaterialConfig",
    "Config",
    "load_config",
    "config_from_dict",
    "reference_markdown",
]

# A config is a page of text; anything this big was named by mistake (a result, a
# disk image), and reading it whole would only fill the memory
MAX_CONFIG_BYTES = 16 << 20
# the first bytes of an HDF5 file (a fibernet result named where a config goes)
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

# TOML integers are 64-bit and Numba works in int64, so larger values could
# only wrap around silently further down.
_INT64_MAX = 2**63 - 1


class ConfigError(Exception):
    """Invalid run configuration.

    ``str(e)`` is a single line ``"<source>: <key.path>: <problem>"`` (the key
    part is omitted for whole-file problems such as unreadable files), so it
    can go straight into a log or a CLI error. The parts are kept as
    ``source``, ``key`` and ``message``.
    """

    def __init__(self, source: str, key: str | None, message: str):
        # one_line knows every line-breaking character (\v, \x85, \u2028...) that
        # user-supplied keys or TOML messages might smuggle in
        self.source = one_line(str(source))
        self.key = None if key is None else one_line(str(key))
        self.message = one_line(str(message))
        parts = [self.source] + ([self.key] if self.key is not None else []) + [self.message]
        super().__init__(": ".join(parts))


# --------------------------------------------------------------------------
# Dataclasses
# --------------------------------------------------------------------------
# Defaults live only in SCHEMA; the classes deliberately have none so that
# the two cannot drift apart (checked at import below).


@dataclass(frozen=True)
class BoxConfig:
    """``L``: initial cubic box edge (r0)."""

    L: float


@dataclass(frozen=True)
class NetworkConfig:
    """``n_t``: fiber length (n0), the number-average of ``n_t_dist``; ``strand_density``:
    strands per r0^3; ``orientation``: "isotropic", "planar" or a diagonal tensor;
    ``n_t_file``: measured lengths ("" for none)."""

    n_t: float
    strand_density: float
    orientation: str | tuple[float, float, float]
    n_t_dist: str
    n_t_cv: float
    n_t_file: str


@dataclass(frozen=True)
class ModelConfig:
    """Slip-link model parameters; units as in ``SCHEMA`` (forces k_e r0/n0)."""

    k_e: float
    zeta: float
    r0: float
    n0: float
    zeta_s: float
    k_b: float
    F_y: float
    F_y_slide: float
    F_y_end: float
    yield_rule: str
    stretch: str
    end_window: tuple[float, float]
    contact_cutoff: float


@dataclass(frozen=True)
class NumericsConfig:
    """``dt`` in zeta n0/k_e, ``n_min`` in n0, step counts, thread count."""

    dt: float
    n_min: float
    topology_every: int
    renumber_every: int
    yield_cap: bool
    threads: int
    check_every: int


@dataclass(frozen=True)
class RelaxConfig:
    """Relaxation stage; times in zeta n0/k_e, ``tol`` dimensionless."""

    t_max: float
    t_min: float
    tol: float
    sample_dt: float


@dataclass(frozen=True)
class CompressConfig:
    """``mode`` "rate", "speed" or "force"; ``rate`` and ``gain`` in k_e/(zeta n0);
    ``speed`` in r0 per zeta n0/k_e; ``sigma`` in k_e/(n0 r0); ``ramp``, ``t_max`` and
    ``sample_dt`` in zeta n0/k_e; ``control_every`` in steps; ``d_final`` and
    ``sample_dlnd`` dimensionless."""

    mode: str
    rate: float
    speed: float
    sigma: float
    ramp: float
    gain: float
    control_every: int
    t_max: float
    sample_dt: float
    d_final: float
    sample_dlnd: float


@dataclass(frozen=True)
class HoldConfig:
    """Hold stage; times in zeta n0/k_e."""

    t: float
    sample_dt: float


@dataclass(frozen=True)
class OutputConfig:
    """``snapshots`` as d/d0; ``*_every`` in wall-clock seconds."""

    snapshots: tuple[float, ...]
    checkpoint_every: float
    progress_every: float


@dataclass(frozen=True)
class MaterialConfig:
    """The optional real charge (``fibernet.material``): ``fiber_diameter`` in µm,
    ``fiber_modulus`` in GPa, ``fiber_fraction`` dimensionless, ``matrix_viscosity`` in
    Pa s; all ``None`` when the config has no ``[material]``."""

    fiber_diameter: float | None
    fiber_modulus: float | None
    fiber_fraction: float | None
    matrix_viscosity: float | None


_SECTION_CLASSES: dict[str, type] = {
    "box": BoxConfig,
    "network": NetworkConfig,
    "model": ModelConfig,
    "numerics": NumericsConfig,
    "relax": RelaxConfig,
    "compress": CompressConfig,
    "hold": HoldConfig,
    "output": OutputConfig,
    "material": MaterialConfig,
}


@dataclass(frozen=True)
class Config:
    """A complete, validated run configuration (see ``SCHEMA`` for units).

    ``source`` names where it came from and ``derived`` holds the keys whose
    value was filled from another key (e.g. ``model.F_y_slide``); neither
    takes part in equality, so a config equals its TOML round trip.
    """

    seed: int
    box: BoxConfig
    network: NetworkConfig
    model: ModelConfig
    numerics: NumericsConfig
    relax: RelaxConfig
    compress: CompressConfig
    hold: HoldConfig
    output: OutputConfig
    material: MaterialConfig
    source: str = field(default="<manual>", compare=False, repr=False)
    derived: frozenset[str] = field(default=frozenset(), compare=False, repr=False)

    def get(self, key: str) -> Any:
        """Value of a dotted key such as ``"model.F_y"`` (``KeyError`` if unknown)."""
        if key not in FIELDS:
            raise KeyError(f"unknown config key {key!r}{_suggestion(key, FIELDS)}")
        section, _, name = key.rpartition(".")
        return getattr(getattr(self, section), name) if section else getattr(self, name)

    def to_dict(self) -> dict[str, Any]:
        """Fully resolved settings as plain Python types, nested by section; an absent
        optional key (``[material]``'s) is left out, its section then ``{}``."""
        out: dict[str, Any] = {}
        for f in SCHEMA:
            value = self.get(f.key)
            if value is None:
                continue  # an absent optional key ([material]) stays absent
            if isinstance(value, tuple):
                value = list(value)
            if f.section:
                out.setdefault(f.section, {})[f.name] = value
            else:
                out[f.name] = value
        for section in SECTIONS:  # every section, an absent [material] as {}
            if section:
                out.setdefault(section, {})
        return out

    def flat(self) -> dict[str, Any]:
        """Resolved values keyed by dotted path (``"model.F_y"``; ``"seed"``)."""
        out: dict[str, Any] = {}
        for section, value in self.to_dict().items():
            if isinstance(value, dict):
                out.update({f"{section}.{k}": v for k, v in value.items()})
            else:
                out[section] = value
        return out

    def changes(self, other: Config) -> dict[str, tuple[Any, Any]]:
        """``{key: (value here, value in other)}`` for every key whose values differ and
        that changes results (keys marked ``neutral`` in ``SCHEMA`` are left out), in
        schema order: whether ``other`` computes the same run as this config."""
        a, b = self.flat(), other.flat()
        return {k: (a[k], b.get(k)) for k in a if not FIELDS[k].neutral and a[k] != b.get(k)}

    def to_toml(self, template: bool = False) -> str:
        """Fully resolved TOML text; loading it gives an equal ``Config``.

        ``template`` (``fibernet validate``'s output, which users edit into their own
        configs): each derived key not set (``model.F_y_slide`` = ``model.F_y``, ...) is
        a comment, so that it still follows its key when that is edited, and
        ``network.n_t`` beside a length file says it is not used."""
        notes: dict[str, str] = {}
        if template:
            for key in self.derived:
                notes[key] = f"follows {FIELDS[key].default_from} unless set"
            if self.network.n_t_file:
                notes["network.n_t"] = "not used: network.n_t_file gives the lengths"
        return dict_to_toml(self.to_dict(), notes, commented=self.derived if template else ())

    @classmethod
    def from_toml(cls, text: str, source: str = "<toml>") -> Config:
        """The config of TOML ``text`` (a stored ``config_toml``, ``to_toml()``'s output).

        As :func:`config_from_dict` of the parsed text: ``ConfigError`` naming
        ``source`` for an invalid config; text that is no TOML raises the parser's
        ``TOMLDecodeError`` (a ``ValueError``), as ``tomllib.loads`` does.
        """
        return config_from_dict(tomllib.loads(text), source)

    def with_neutral_overrides(
        self, overrides: Sequence[str], source: str = "resume command line"
    ) -> Config:
        """This config with ``KEY=VALUE`` overrides (``--set``) applied, where every KEY
        must be one that does not change results (``Field.neutral``): what ``resume``
        may change. Any other key, or a bad value, raises a one-line ``ConfigError``
        (the value's naming ``source``)."""
        if not overrides:
            return self
        changes: dict[str, Any] = {}
        for item in overrides:
            key, value = _parse_override(item, source)  # an unknown key is said first
            if key not in RESULT_NEUTRAL_KEYS:
                raise ConfigError(
                    f"--set {key}",
                    None,
                    f"resume can change only {', '.join(RESULT_NEUTRAL_KEYS)}; "
                    f"other keys change the results (start a new run for them)",
                )
            changes[key] = value
        try:
            # checked on this config with the changes, not on the defaults: one key of
            # [material] is a whole [material] here
            return self.replace(**changes)
        except ConfigError as e:
            # its source would read <replace>: the values came from the caller
            given = e.key is not None and e.key.split("[", 1)[0] in changes
            key = f"--set {e.key}" if given else e.key
            raise ConfigError(source, key, e.message) from None

    def replace(self, **changes: Any) -> Config:
        """Validated copy with dotted keys changed: ``cfg.replace(**{"network.n_t": 20.0})``.

        Derived keys that were not set explicitly are derived again, so
        changing ``model.F_y`` moves a defaulted ``model.F_y_slide`` with it.
        Passing ``None`` for ``model.F_y_slide`` returns it to that state.
        """
        raw = self.to_dict()
        for key in self.derived:
            section, _, name = key.rpartition(".")
            (raw[section] if section else raw).pop(name, None)
        for key, value in changes.items():
            if key not in FIELDS:
                raise ConfigError("<replace>", key, _unknown_dotted(key))
            section, _, name = key.rpartition(".")
            (raw[section] if section else raw)[name] = value
        return _build(raw, "<replace>", lambda k: k)


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------


def _describe(value: Any) -> str:
    """Short one-line description of an offending value for error messages."""
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, numbers.Integral):
        value = int(value)
        # str() of a very long int is slow and, past 4300 digits, refused.
        if value.bit_length() > 100:
            return f"integer of {value.bit_length()} bits"
        return f"integer {value}"
    if isinstance(value, float):
        return f"float {value!r}"
    if isinstance(value, str):
        text = repr(value)
        return f"string {text if len(text) <= 40 else text[:37] + '...'}"
    if isinstance(value, (list, tuple)):
        return f"array of length {len(value)}"
    if isinstance(value, Mapping):
        return "table"
    return type(value).__name__


def _closest(name: str, candidates: Sequence[str] | Mapping[str, Any]) -> str | None:
    candidates = list(candidates)
    for c in candidates:
        if c.lower() == name.lower():
            return c
    close = difflib.get_close_matches(name, candidates, n=1)
    return close[0] if close else None


def _suggestion(name: str, candidates: Sequence[str] | Mapping[str, Any]) -> str:
    match = _closest(name, candidates)
    return f"; did you mean {match}?" if match else ""


def _unknown_dotted(key: str) -> str:
    """Message for an unknown dotted key given to --set or replace()."""
    match = _closest(key, FIELDS)
    if match is None:
        name = key.rpartition(".")[2].lower()
        match = next((f.key for f in SCHEMA if f.name.lower() == name), None)
    return f"unknown key; did you mean {match}?" if match else "unknown key"


def _unknown_key_message(section: str, name: str) -> str:
    where = f"[{section}]" if section else "the top level"
    if section:
        known = [f.name for f in SCHEMA if f.section == section]
        match = _closest(name, known)
        if match:
            return f"unknown key in {where}; did you mean {section}.{match}?"
    else:
        known = [s for s in SECTIONS if s] + [f.name for f in SCHEMA if not f.section]
        match = _closest(name, known)
        if match:
            return f"unknown section or key; did you mean {match}?"
    # A key put in the wrong section is a common slip; point to its home.
    for f in SCHEMA:
        if f.name.lower() == name.lower() and f.section != section:
            return f"unknown key in {where}; did you mean {f.key}?"
    return f"unknown key in {where}; known: {', '.join(known)}"


def _to_float(value: Any, fail: Callable[[str], ConfigError]) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise fail(f"expected a number, got {_describe(value)}")
    try:
        x = float(value)
    except (OverflowError, ValueError, TypeError):
        raise fail(f"expected a finite number, got {_describe(value)}") from None
    if not math.isfinite(x):
        raise fail(f"expected a finite number, got {x!r}")
    return x


def _to_int(value: Any, fail: Callable[[str], ConfigError]) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise fail(f"expected an integer, got {_describe(value)}")
    n = int(value)
    if abs(n) > _INT64_MAX:
        raise fail(f"expected a 64-bit integer, got {_describe(n)}")
    return n


def _check_range(f: Field, x: float, fail: Callable[[str], ConfigError]) -> None:
    if f.range is not None and not f.range.contains(x):
        raise fail(f"expected a value {f.range.text}, got {x!r}")


def _convert(f: Field, value: Any, label: str, source: str) -> Any:
    """Validate one value of field ``f``; returns the stored (immutable) form."""

    def fail(message: str, where: str = label) -> ConfigError:
        return ConfigError(source, where, message)

    if f.kind == INT:
        n = _to_int(value, fail)
        _check_range(f, n, fail)
        return n
    if f.kind in (FLOAT, OPT_FLOAT):
        x = _to_float(value, fail)
        _check_range(f, x, fail)
        return x
    if f.kind == BOOL:
        if not isinstance(value, bool):
            raise fail(f"expected true or false, got {_describe(value)}")
        return value
    if f.kind == STR:
        if not isinstance(value, str):
            raise fail(f"expected a string, got {_describe(value)}")
        if value not in f.choices:
            options = " or ".join(f'"{c}"' for c in f.choices)
            raise fail(f"expected {options}, got {_describe(value)}{_suggestion(value, f.choices)}")
        return value
    if f.kind == PATH:
        if not isinstance(value, str):
            raise fail(f"expected a file name (string), got {_describe(value)}")
        return value
    if f.kind == STR_OR_FLOATS:
        if isinstance(value, str):
            return _convert(dataclasses.replace(f, kind=STR), value, label, source)
        if not isinstance(value, (list, tuple)):
            options = " or ".join(f'"{c}"' for c in f.choices)
            raise fail(
                f"expected {options} or an array of {f.length} floats, got {_describe(value)}"
            )
        return _convert(dataclasses.replace(f, kind=FLOATS), value, label, source)
    if f.kind == FLOATS:
        if not isinstance(value, (list, tuple)):
            raise fail(f"expected an array of floats, got {_describe(value)}")
        if f.length is not None and len(value) != f.length:
            raise fail(f"expected an array of {f.length} floats, got {_describe(value)}")
        out = []
        for i, item in enumerate(value):

            def item_fail(message: str, i: int = i) -> ConfigError:
                return fail(message, f"{label}[{i}]")

            x = _to_float(item, item_fail)
            _check_range(f, x, item_fail)
            out.append(x)
        return tuple(out)
    raise AssertionError(f"unhandled kind {f.kind!r}")


def _build(raw: Any, source: str, label: Callable[[str], str]) -> Config:
    """Validate a nested mapping and resolve defaults.

    ``label`` maps a dotted key to the name used in error messages, so that
    values coming from ``--set`` are reported as such.
    """
    if not isinstance(raw, Mapping):
        raise ConfigError(source, None, f"expected a table at the top level, got {_describe(raw)}")

    given: dict[str, Any] = {}

    def take(key: str, value: Any) -> None:
        f = FIELDS[key]
        if f.kind == OPT_FLOAT and value is None:
            return  # None means "absent": the derived default applies
        given[key] = _convert(f, value, label(key), source)

    for name, value in raw.items():
        if not isinstance(name, str):
            raise ConfigError(source, repr(name)[:40], "expected a string key")
        if name in FIELDS:
            take(name, value)
        elif name in SECTIONS and name:
            if not isinstance(value, Mapping):
                raise ConfigError(
                    source, name, f"expected a table [{name}], got {_describe(value)}"
                )
            for sub, subvalue in value.items():
                if not isinstance(sub, str):
                    raise ConfigError(source, f"{name}.{repr(sub)[:40]}", "expected a string key")
                key = f"{name}.{sub}"
                if key not in FIELDS:
                    raise ConfigError(
                        source, label(key_text(name, sub)), _unknown_key_message(name, sub)
                    )
                take(key, subvalue)
        else:
            raise ConfigError(source, label(key_text("", name)), _unknown_key_message("", name))

    values: dict[str, Any] = {}
    derived = set()
    for f in SCHEMA:  # a default_from target always precedes its dependent
        if f.key in given:
            values[f.key] = given[f.key]
        elif f.default_from is not None:
            values[f.key] = values[f.default_from]
            derived.add(f.key)
        else:
            values[f.key] = f.default

    for cc in CROSS_CHECKS:
        message = cc.check(values)
        if message is not None:
            raise ConfigError(source, label(cc.key), message)

    sections = {
        s: cls(**{f.name: values[f.key] for f in SCHEMA if f.section == s})
        for s, cls in _SECTION_CLASSES.items()
    }
    return Config(seed=values["seed"], **sections, source=source, derived=frozenset(derived))


def config_from_dict(d: Mapping[str, Any], source: str = "<dict>") -> Config:
    """Validate a nested dict (as parsed from TOML) into a ``Config``.

    ``d`` is not modified. Any problem raises ``ConfigError`` naming ``source``.
    """
    return _build(d, source, lambda k: k)


def _parse_override(item: str, source: str) -> tuple[str, Any]:
    if not isinstance(item, str) or "=" not in item:
        raise ConfigError(source, f"--set {item}", "expected section.key=value")
    key, _, text = item.partition("=")
    key = key.strip()
    if not key:
        raise ConfigError(
            source, f"--set {item}", "the key before '=' is empty; expected section.key=value"
        )
    if key not in FIELDS:
        raise ConfigError(source, f"--set {key}", _unknown_dotted(key))
    try:
        parsed = tomllib.loads(f"v = {text}")
    except ValueError:  # TOMLDecodeError, or a number too long to convert
        parsed = None
    # Anything that is not exactly one TOML value (a bare word, or text that
    # smuggles in more keys) is taken literally, as the shell user typed it.
    if parsed is not None and list(parsed) == ["v"]:
        return key, parsed["v"]
    return key, text.strip()


def load_config(path: str | os.PathLike | None, overrides: Sequence[str] = ()) -> Config:
    """Read a TOML run config, apply ``section.key=value`` overrides, validate.

    ``path=None`` starts from the defaults. Override values are parsed as TOML
    values, falling back to a plain string (so ``model.stretch=hookean``
    works), and go through the same validation as the file; errors in them
    are reported as ``--set section.key``.
    """
    if path is None:
        source = "<defaults>"
        raw: dict[str, Any] = {}
    else:
        source = os.fspath(path)
        try:
            # at most MAX_CONFIG_BYTES: /dev/zero given by mistake read on while the
            # memory grew (a pipe, `fibernet run <(sed ... base.toml)`, is fine)
            with open(path, "rb") as fh:
                data = fh.read(MAX_CONFIG_BYTES + 1)
            if len(data) > MAX_CONFIG_BYTES:
                raise ConfigError(
                    source,
                    None,
                    f"expected a TOML file, got more than {MAX_CONFIG_BYTES >> 20} MiB",
                )
            if data.startswith(HDF5_SIGNATURE):
                raise ConfigError(
                    source,
                    None,
                    "expected a TOML config, got an HDF5 file (a result? fibernet inspect "
                    "says what it is, fibernet resume continues an unfinished one)",
                )
            # utf-8-sig drops one leading byte order mark (Notepad and PowerShell write
            # one): the TOML spec allows it in a UTF-8 document (toml-lang/toml#437),
            # but tomllib reads it as a stray character at line 1, column 1.
            raw = tomllib.loads(data.decode("utf-8-sig"))
        except OSError as e:
            raise ConfigError(source, None, f"cannot read config file: {e.strerror or e}") from None
        except UnicodeDecodeError as e:
            raise ConfigError(source, None, f"invalid TOML: not UTF-8 text ({e.reason})") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(source, None, f"invalid TOML: {e}") from None
        except ValueError as e:  # e.g. an integer of more digits than Python converts
            raise ConfigError(source, None, f"invalid TOML: {e}") from None

    if isinstance(overrides, str):
        overrides = (overrides,)
    set_keys: set[str] = set()
    for item in overrides:
        key, value = _parse_override(item, source)
        section, _, name = key.rpartition(".")
        if section:
            table = raw.get(section)
            if table is None:
                table = raw[section] = {}
            elif not isinstance(table, dict):
                raise ConfigError(
                    source, section, f"expected a table [{section}], got {_describe(table)}"
                )
            table[name] = value
        else:
            raw[name] = value
        set_keys.add(key)

    def label(key: str) -> str:
        base = key.split("[", 1)[0]
        return f"--set {key}" if base in set_keys else key

    _resolve_length_file(raw, path, source, "network.n_t_file" in set_keys, label)
    return _build(raw, source, label)


def _resolve_length_file(raw: dict, path, source: str, from_set: bool, label) -> None:
    """Make ``network.n_t_file`` in ``raw`` absolute and check that it reads, before the
    config is validated (so that every later message names the config's own source).

    A name in the config file is taken relative to that file's directory; one given
    with ``--set`` (or without a config file) relative to the working directory. A
    missing or malformed file is a ``ConfigError`` naming the key.
    """
    net = raw.get("network")
    name = net.get("n_t_file") if isinstance(net, dict) else None
    if not isinstance(name, str) or not name:
        return  # absent, or not a string: the validator says what was expected
    from .charges import read_length_file

    name = os.path.expanduser(name)
    if not os.path.isabs(name):
        in_file = path is not None and not from_set
        base = os.path.dirname(os.path.abspath(os.fspath(path))) if in_file else os.getcwd()
        name = os.path.join(base, name)
    try:
        read_length_file(name)
    except ValueError as e:
        raise ConfigError(source, label("network.n_t_file"), str(e)) from None
    net["n_t_file"] = os.path.normpath(name)


# --------------------------------------------------------------------------
# Docs
# --------------------------------------------------------------------------


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def reference_markdown() -> str:
    """The configuration reference (``docs/config.md``), generated from ``SCHEMA``."""
    out = [
        "# Run configuration reference",
        "",
        "<!-- Generated by fibernet.config.reference_markdown(); do not edit by hand. -->",
        "<!-- Regenerate: python -m fibernet.config > docs/config.md -->",
        "",
        "A run is described by a TOML file; every key is optional and falls back to the",
        "default below. Any key can be overridden from the command line with",
        "`--set section.key=value`, where the value is read as a TOML value",
        "(`--set model.end_window=[0.4,1.6]`) or else taken as a plain string",
        "(`--set model.stretch=hookean`). Overrides are validated like the file.",
        "",
        f"Units: length `{LENGTH}`, energy `{ENERGY}`, time `{TIME}`, strand content `{FRACTION}`;",
        "`reference` marks the four parameters that define these scales.",
        "Booleans are never accepted as numbers; an integer is accepted where a float is",
        "expected, but not the other way round. NaN and infinity are rejected everywhere.",
        "",
    ]
    for section, blurb in SECTIONS.items():
        out.append("## Top level" if not section else f"## `[{section}]`")
        out.append("")
        out.append(blurb)
        out.append("")
        out.append("| key | type | default | unit | allowed | meaning |")
        out.append("|---|---|---|---|---|---|")
        for f in SCHEMA:
            if f.section != section:
                continue
            allowed = f"`{f.range.text}`" if f.range is not None else "-"
            if f.kind == FLOATS and f.range is not None:
                allowed = f"each `{f.range.text}`"
            if f.kind == STR:
                allowed = ", ".join(f'`"{c}"`' for c in f.choices)
            cells = [
                f"`{f.name}`",
                f.type_text,
                f"`{f.default_text}`",
                f.unit,
                allowed,
                f.doc,
            ]
            out.append("| " + " | ".join(_cell(c) for c in cells) + " |")
        out.append("")
    out.append("## Constraints between keys")
    out.append("")
    out.append("Checked after the individual keys; an error names the first key listed.")
    out.append("")
    for cc in CROSS_CHECKS:
        out.append(f"- `{cc.key}`: {cc.doc}")
    out.append("")
    out.append("## Keys that do not change results")
    out.append("")
    out.append(
        "These change how a run is carried out, not one bit of what it computes: "
        "`fibernet resume --set`"
    )
    out.append(
        "may change them, and a sweep point's finished file that differs from its "
        "point only in them"
    )
    out.append("is still its result.")
    out.append("")
    for f in SCHEMA:
        if f.neutral:
            out.append(f"- `{f.key}`")
    out.append("")
    out.append("## Defaults as TOML")
    out.append("")
    out.append("```toml")
    out.append(Config.to_toml(config_from_dict({}, "<defaults>")).rstrip("\n"))
    out.append("```")
    out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    sys.stdout.write(reference_markdown())
