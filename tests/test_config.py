"""Tests for fibernet.config: defaults, round trips, overrides and errors."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fibernet import config as C
from fibernet.config import ConfigError, config_from_dict, load_config
from fibernet.tomltext import toml_string
from helpers import tomllib

DOCS = Path(__file__).resolve().parents[1] / "docs" / "config.md"


def write(tmp_path: Path, text: str, name: str = "run.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def assert_one_line_error(exc: ConfigError, *parts: str) -> None:
    msg = str(exc)
    assert len(msg.splitlines()) == 1, msg
    for part in parts:
        assert part in msg, (part, msg)


# --- defaults ---------------------------------------------------------------


def test_defaults_are_paper_values():
    c = load_config(None)
    assert c.source == "<defaults>"
    assert c.seed == 0
    assert c.box.L == 16.0
    assert c.network.strand_density == 10.0
    assert c.network.n_t == 10.0
    assert c.model.F_y == 0.1
    assert c.model.k_b == 5.0
    assert c.model.zeta_s == 0.2
    assert c.model.stretch == "paper"
    assert c.model.end_window == (0.5, 1.5)
    assert c.compress.rate == 1e-2
    assert c.compress.d_final == 0.3
    assert c.output.snapshots == (0.9, 0.7, 0.5)
    assert c == config_from_dict({})


def test_section_classes_follow_the_schema():
    """Each section's dataclass has the schema's fields of that section, in schema order;
    the sections are the schema's, and ``seed`` is the one top-level key (checked here,
    not by import-time asserts that ``python -O`` would drop)."""
    for section, cls in C._SECTION_CLASSES.items():
        names = [f.name for f in dataclasses.fields(cls)]
        assert names == [f.name for f in C.SCHEMA if f.section == section], section
    assert list(C.SECTIONS) == [""] + list(C._SECTION_CLASSES)
    assert [f.key for f in C.SCHEMA if not f.section] == ["seed"]


def test_defaults_come_from_schema():
    c = load_config(None)
    for f in C.SCHEMA:
        expected = c.get(f.default_from) if f.default_from else f.default
        assert c.get(f.key) == expected, f.key


def test_types_of_resolved_values():
    c = load_config(None)
    assert type(c.seed) is int and type(c.numerics.threads) is int
    assert type(c.box.L) is float
    assert isinstance(c.model.end_window, tuple)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.box.L = 3.0  # type: ignore[misc]
    hash(c)  # frozen and made of tuples, so usable as a dict key


def test_int_accepted_for_float_and_converted():
    c = config_from_dict({"box": {"L": 20}, "model": {"end_window": [1, 2]}})
    assert c.box.L == 20.0 and type(c.box.L) is float
    assert c.model.end_window == (1.0, 2.0)
    assert all(type(x) is float for x in c.model.end_window)


# --- F_y_slide ----------------------------------------------------------------


def test_f_y_slide_resolves_to_f_y():
    assert load_config(None).model.F_y_slide == 0.1
    c = load_config(None, ["model.F_y=0.25"])
    assert c.model.F_y_slide == 0.25
    assert c.to_dict()["model"]["F_y_slide"] == 0.25


def test_f_y_slide_explicit_value_kept(tmp_path):
    p = write(tmp_path, "[model]\nF_y = 0.3\nF_y_slide = 0.05\n")
    c = load_config(p)
    assert (c.model.F_y, c.model.F_y_slide) == (0.3, 0.05)
    assert load_config(p, ["model.F_y=0.4"]).model.F_y_slide == 0.05


def test_replace_rederives_f_y_slide_only_when_defaulted():
    c = load_config(None)
    assert c.replace(**{"model.F_y": 0.4}).model.F_y_slide == 0.4
    explicit = c.replace(**{"model.F_y_slide": 0.02})
    assert explicit.replace(**{"model.F_y": 0.4}).model.F_y_slide == 0.02
    back = explicit.replace(**{"model.F_y_slide": None, "model.F_y": 0.3})
    assert back.model.F_y_slide == 0.3


# --- round trip ---------------------------------------------------------------


def test_toml_round_trip(tmp_path):
    c = load_config(
        None,
        [
            "seed=12345",
            "box.L=21.5",
            "model.F_y=0.123456789012345678",
            "model.stretch=hookean",
            "model.end_window=[0.4, 1.7]",
            "output.snapshots=[]",
            "compress.rate=3.3e-7",
            "numerics.threads=4",
            "model.F_y_slide=1e-300",
        ],
    )
    text = c.to_toml()
    p = write(tmp_path, text)
    again = load_config(p)
    assert again == c
    assert again.to_toml() == text
    assert config_from_dict(c.to_dict()) == c


def test_to_dict_plain_types():
    d = load_config(None).to_dict()
    assert d["seed"] == 0
    assert d["model"]["end_window"] == [0.5, 1.5]
    assert isinstance(d["output"]["snapshots"], list)
    assert set(d) == {"seed"} | {s for s in C.SECTIONS if s}


def test_toml_string_escaping_round_trips():
    s = 'a"b\\c\n\t\x00\x7f\u00e9\U0001f600'
    assert tomllib.loads("v = " + toml_string(s))["v"] == s


# --- overrides --------------------------------------------------------------


def test_set_number_string_list(tmp_path):
    p = write(tmp_path, "[box]\nL = 30.0\n")
    c = load_config(
        p,
        [
            "box.L=40",
            "model.stretch=hookean",
            "model.F_y = 0.2",
            "model.end_window=[0.6, 1.4]",
            "seed=7",
            "numerics.dt=1e-3",
        ],
    )
    assert c.box.L == 40.0
    assert c.model.stretch == "hookean"
    assert c.model.F_y == 0.2
    assert c.model.end_window == (0.6, 1.4)
    assert c.seed == 7
    assert c.numerics.dt == 1e-3
    assert load_config(None, ['model.stretch="hookean"']).model.stretch == "hookean"
    # later --set wins
    assert load_config(None, ["box.L=20", "box.L=25"]).box.L == 25.0
    # a single string is one override, not a sequence of characters
    assert load_config(None, "box.L=20").box.L == 20.0


@pytest.mark.parametrize(
    "item, parts",
    [
        ("box.L", ["--set box.L", "section.key=value"]),
        ("box.Lx=3", ["--set box.Lx", "box.L"]),
        ("nosuch=3", ["--set nosuch"]),
        ("dt=3", ["--set dt", "numerics.dt"]),
        ("box.L=-1", ["--set box.L", "> 0"]),
        ("box.L=abc", ["--set box.L", "expected a number"]),
        ("model.stretch=hooke", ["--set model.stretch", "hookean"]),
        ("model.end_window=[1]", ["--set model.end_window", "2 floats"]),
        ("model.end_window=[0.5, nan]", ["--set model.end_window[1]", "finite"]),
        ("numerics.n_min=0.6", ["--set numerics.n_min", "end_window"]),
        ("numerics.threads=2.0", ["--set numerics.threads", "integer"]),
        ("box.L=-2", ["--set box.L", "> 0"]),
        ("box.L=1\nseed = 3", ["--set box.L"]),
    ],
)
def test_set_errors(tmp_path, item, parts):
    p = write(tmp_path, "seed = 1\n")
    with pytest.raises(ConfigError) as ei:
        load_config(p, [item])
    assert_one_line_error(ei.value, str(p), *parts)


def test_set_into_non_table_section(tmp_path):
    p = write(tmp_path, "model = 3\n")
    with pytest.raises(ConfigError) as ei:
        load_config(p, ["model.F_y=0.2"])
    assert_one_line_error(ei.value, str(p), "model", "table")


def test_file_errors_not_labelled_as_set(tmp_path):
    p = write(tmp_path, "[box]\nL = -1.0\n")
    with pytest.raises(ConfigError) as ei:
        load_config(p, ["model.F_y=0.2"])
    assert "--set" not in str(ei.value)
    assert_one_line_error(ei.value, str(p), "box.L")


# --- replace / get ------------------------------------------------------------


def test_replace_validates():
    c = load_config(None)
    c2 = c.replace(**{"network.n_t": 20.0, "seed": 3})
    assert c2.network.n_t == 20.0 and c2.seed == 3
    assert c.network.n_t == 10.0  # original untouched
    with pytest.raises(ConfigError) as ei:
        c.replace(**{"network.n_t": 0.5})
    assert_one_line_error(ei.value, "network.n_t", "> 1.0")
    with pytest.raises(ConfigError) as ei:
        c.replace(**{"network.nt": 20.0})
    assert_one_line_error(ei.value, "network.nt", "network.n_t")
    with pytest.raises(ConfigError):
        c.replace(**{"relax.t_min": 500.0})


def test_get():
    c = load_config(None)
    assert c.get("model.F_y") == 0.1
    assert c.get("seed") == 0
    with pytest.raises(KeyError):
        c.get("model.nope")


# --- file and value errors ----------------------------------------------------


def test_missing_file(tmp_path):
    p = tmp_path / "absent.toml"
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert_one_line_error(ei.value, str(p), "cannot read")
    with pytest.raises(ConfigError) as ei:
        load_config(tmp_path)  # a directory
    assert_one_line_error(ei.value, str(tmp_path), "cannot read")


def test_invalid_toml(tmp_path):
    p = write(tmp_path, "[box]\nL = = 3\n")
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert_one_line_error(ei.value, str(p), "invalid TOML", "line 2")
    p.write_bytes(b"[box]\nL = 3.0 # \xff\n")
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert_one_line_error(ei.value, str(p), "invalid TOML")


@pytest.mark.parametrize(
    "text, parts",
    [
        ("[modle]\nF_y = 1.0\n", ["modle", "did you mean model"]),
        ("[model]\nFy = 1.0\n", ["model.Fy", "model.F_y"]),
        ("[model]\ndt = 1.0\n", ["model.dt", "numerics.dt"]),
        ("dt = 1.0\n", ["dt", "numerics.dt"]),
        ('[model]\n"a\\nb" = 1\n', ["model."]),
        ("[model.sub]\nx = 1\n", ["model.sub"]),
        ("model = 1\n", ["model", "expected a table"]),
        ("[box]\nL = true\n", ["box.L", "expected a number", "boolean"]),
        ('[box]\nL = "16"\n', ["box.L", "expected a number", "string"]),
        ("[box]\nL = 1979-05-27\n", ["box.L", "expected a number"]),
        ("[box]\nL = nan\n", ["box.L", "finite"]),
        ("[box]\nL = inf\n", ["box.L", "finite"]),
        ("[box]\nL = 0.0\n", ["box.L", "> 0"]),
        ("seed = -1\n", ["seed", "expected a value in [0"]),
        ("seed = 1.0\n", ["seed", "expected an integer"]),
        ("seed = true\n", ["seed", "expected an integer"]),
        ("[numerics]\ntopology_every = 0\n", ["numerics.topology_every", ">= 1"]),
        ("[numerics]\nthreads = 9223372036854775807\ndt = 0.0\n", ["numerics.dt"]),
        ("[model]\nstretch = 3\n", ["model.stretch", "expected a string"]),
        ("[model]\nstretch = 'Paper'\n", ["model.stretch", '"paper"']),
        ("[model]\nend_window = 0.5\n", ["model.end_window", "array"]),
        ("[model]\nend_window = [0.5, 1.0, 1.5]\n", ["model.end_window", "2 floats"]),
        ("[model]\nend_window = [1.5, 0.5]\n", ["model.end_window", "lo < hi"]),
        ("[model]\nend_window = [0.0, 0.5]\n", ["model.end_window[0]", "> 0"]),
        ("[model]\nend_window = [0.5, 'x']\n", ["model.end_window[1]", "number"]),
        ("[numerics]\nn_min = 0.5\n", ["numerics.n_min", "model.end_window[0]"]),
        ("[relax]\nt_min = 300.0\n", ["relax.t_min", "relax.t_max"]),
        ("[compress]\nd_final = 1.0\n", ["compress.d_final", "(0, 1)"]),
        ("[compress]\nd_final = 0.0\n", ["compress.d_final", "(0, 1)"]),
        ("[output]\nsnapshots = [0.9, 1.5]\n", ["output.snapshots[1]", "(0, 1]"]),
        ("[output]\nsnapshots = [0.0]\n", ["output.snapshots[0]", "(0, 1]"]),
        ("[output]\nprogress_every = 0\n", ["output.progress_every", "> 0"]),
        ("[hold]\nt = -1.0\n", ["hold.t", ">= 0"]),
    ],
)
def test_value_errors(tmp_path, text, parts):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert_one_line_error(ei.value, str(p), *parts)
    assert ei.value.source == str(p)


def test_accepted_edge_values():
    c = config_from_dict(
        {
            "seed": 2**32 - 1,
            "compress": {"d_final": 0.99},
            "output": {"snapshots": [1.0], "checkpoint_every": 0},
            "relax": {"t_min": 0.0, "t_max": 0.0},
            "model": {"k_b": 0, "F_y": 0},
            "box": {"L": 10.000001},
        }
    )
    assert c.output.snapshots == (1.0,)
    assert c.model.F_y_slide == 0.0


def test_dict_errors_name_source():
    with pytest.raises(ConfigError) as ei:
        config_from_dict({"box": {"L": float("inf")}}, source="sweep.toml#3")
    assert_one_line_error(ei.value, "sweep.toml#3: box.L: ")
    with pytest.raises(ConfigError) as ei:
        config_from_dict({"box": {"L": 10**400}})
    assert_one_line_error(ei.value, "<dict>", "box.L", "finite")
    with pytest.raises(ConfigError) as ei:
        config_from_dict({1: 2})
    assert_one_line_error(ei.value, "<dict>", "string key")
    with pytest.raises(ConfigError):
        config_from_dict([])  # type: ignore[arg-type]


def test_input_dict_not_mutated():
    d = {"model": {"F_y": 0.3}}
    config_from_dict(d)
    assert d == {"model": {"F_y": 0.3}}


# --- property test ------------------------------------------------------------

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 0.3, 1.0, 16.0, 1e308, 5e-324, math.inf, math.nan]),
    st.text(max_size=8),
    st.sampled_from(["paper", "hookean"]),
)
_values = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=8,
)
_plausible = st.one_of(
    st.floats(0.01, 40.0),
    st.integers(0, 40),
    st.sampled_from([0.3, 0.5, 1.5, 2.0, 200.0]),
    st.lists(st.floats(0.01, 2.0), min_size=0, max_size=3),
)
_junk_key = st.text(max_size=6)


def _section_strategy(section):
    names = st.sampled_from([f.name for f in C.SCHEMA if f.section == section])
    # one_of picks branches about evenly, so repeating a branch weights it.
    return st.dictionaries(
        st.one_of(names, names, names, _junk_key),
        st.one_of(_plausible, _plausible, _values),
        max_size=4,
    )


# Mostly well-formed sections and keys, so that type, range and cross-key
# checks are reached, with junk keys and values mixed in.
_structured = st.fixed_dictionaries(
    {},
    optional={
        **{
            s: st.one_of(_section_strategy(s), _section_strategy(s), _values)
            for s in C.SECTIONS
            if s
        },
        "seed": st.one_of(_plausible, _values),
    },
)
_top = st.one_of(
    _structured, _structured, _structured, st.dictionaries(_junk_key, _values, max_size=3)
)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_top)
def test_random_dicts_give_config_or_config_error(d):
    try:
        c = config_from_dict(d)
    except ConfigError as e:
        assert len(str(e).splitlines()) == 1
        assert str(e).startswith("<dict>: ")
    else:
        assert config_from_dict(c.to_dict()) == c


_valid_changes = st.fixed_dictionaries(
    {},
    optional={
        "seed": st.integers(0, 2**32 - 1),
        "box.L": st.floats(20.0, 1e6),
        "network.n_t": st.floats(1.0001, 1e4),
        "model.F_y": st.floats(0.0, 1e3),
        "model.F_y_slide": st.floats(0.0, 1e3) | st.none(),
        "model.k_b": st.floats(0.0, 1e3),
        "model.stretch": st.sampled_from(["paper", "hookean"]),
        "numerics.dt": st.floats(1e-12, 1.0),
        "compress.d_final": st.floats(0.5, 0.999),
        "output.snapshots": st.lists(st.floats(0.01, 1.0), max_size=5),
    },
)


@settings(max_examples=100, deadline=None)
@given(_valid_changes)
def test_valid_configs_round_trip_through_toml(changes):
    c = load_config(None).replace(**changes)
    assert config_from_dict(tomllib.loads(c.to_toml())) == c


# --- docs ---------------------------------------------------------------------


def test_reference_covers_schema():
    md = C.reference_markdown()
    for f in C.SCHEMA:
        assert f"`{f.name}`" in md, f.key
    for cc in C.CROSS_CHECKS:
        assert cc.doc in md


def test_docs_config_md_is_generated():
    assert DOCS.read_text(encoding="utf-8") == C.reference_markdown(), (
        "docs/config.md is stale; regenerate with: python -m fibernet.config > docs/config.md"
    )
