"""Property tests of the config loader: whatever the input, only ConfigError escapes."""

from __future__ import annotations

import copy
import math
import re
import tomllib
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from shimmy_cli.errors import ConfigError
from shimmy_cli.io.config import (
    CriticalSpeedSettings,
    NoseGearParameters,
    ShimmyConfig,
    StateSpaceParameters,
    SweepSettings,
    TimeDomainOptions,
    UnitsSettings,
    VelocityGrid,
    parse_config,
)
from tests.conftest import CONFIGS

NOSE_TOML = (CONFIGS / "nose_gear.toml").read_text(encoding="utf-8")
NOSE_YAML = (CONFIGS / "nose_gear.yaml").read_text(encoding="utf-8")
BASE = tomllib.loads(NOSE_TOML)
SOURCE = "gear-under-test.yaml"
MODEST = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Every key path the schema knows, as the loader prints it.
SCHEMA_PATHS = {
    *ShimmyConfig.model_fields,
    *(f"model.{k}" for k in NoseGearParameters.model_fields),
    *(f"model.{k}" for k in StateSpaceParameters.model_fields),
    *(f"critical_speed.{k}" for k in CriticalSpeedSettings.model_fields),
    *(f"sweep.{k}" for k in SweepSettings.model_fields),
    *(f"sweep.velocity.{k}" for k in VelocityGrid.model_fields),
    *(f"time_domain.{k}" for k in TimeDomainOptions.model_fields),
    *(f"units.{k}" for k in UnitsSettings.model_fields),  # the bundled config has [units]
}
LINE_AND_COLUMN = re.compile(r"line \d+, column \d+")

# --------------------------------------------------------------------------- strategies

keys = st.one_of(
    st.sampled_from([*BASE, *BASE["model"], *BASE["critical_speed"], "kind", "states"]),
    st.text(max_size=12),  # includes unicode, empty and whitespace keys
)
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.sampled_from([0, -1, 2**63, -(10**400), 10**400]),
    st.floats(),  # includes NaN, +-inf, subnormals and huge values
    st.sampled_from([1e308, -1e308, 5e-324, -0.0, math.nan, math.inf, 1e-20]),
    st.text(max_size=20),
    st.sampled_from(["nose-gear", "state-space", "1e6", "-e5", "2001-13-45", "0x_", "theta"]),
)
values = st.recursive(
    scalars,
    lambda children: st.one_of(
        st.lists(children, max_size=4),
        st.dictionaries(keys, children, max_size=4),
    ),
    max_leaves=10,
)


def _containers(data: Any, path: tuple = ()) -> list[tuple[tuple, Any]]:
    """Every dict and list in ``data`` with its path."""
    found = []
    if isinstance(data, dict | list):
        found.append((path, data))
        items = data.items() if isinstance(data, dict) else enumerate(data)
        for key, child in items:
            found.extend(_containers(child, (*path, key)))
    return found


def _paths(data: Any, prefix: str = "") -> set[str]:
    """Every key path in ``data`` written the way the loader writes them (``a.b.0``)."""
    found = set()
    items = data.items() if isinstance(data, dict) else enumerate(data)
    for key, child in items:
        path = f"{prefix}{key}"
        found.add(path)
        if isinstance(child, dict | list):
            found |= _paths(child, f"{path}.")
    return found


@st.composite
def mutated_configs(draw: st.DrawFn) -> dict[str, Any]:
    """The valid nose-gear config with 1-4 random replacements, deletions or additions."""
    data = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 4))):
        _, container = draw(st.sampled_from(_containers(data)))
        op = draw(st.sampled_from(["replace", "delete", "add"]))
        if op == "add" and isinstance(container, dict):
            container[draw(keys)] = draw(values)
        elif op == "add":
            container.append(draw(values))
        elif not container:
            continue
        elif isinstance(container, dict):
            key = draw(st.sampled_from(sorted(container)))
            if op == "delete":
                del container[key]
            else:
                container[key] = draw(values)
        else:
            index = draw(st.integers(0, len(container) - 1))
            if op == "delete":
                del container[index]
            else:
                container[index] = draw(values)
    return data


# Text that looks a bit like a config: random text rarely reaches the YAML constructors.
config_like_text = st.lists(
    st.one_of(
        st.sampled_from(
            [
                "model",
                "kind",
                "nose-gear",
                "state-space",
                "inertia",
                "critical_speed",
                "velocity_range",
                "name",
                "[model]",
                "[",
                "]",
                "{",
                "}",
                ",",
                ":",
                ": ",
                "=",
                " = ",
                "- ",
                "\n",
                "\n  ",
                "  ",
                "\t",
                "#",
                "'",
                '"',
                "? ",
                "&a ",
                "*a",
                "!!int ",
                "!!float ",
                "!!bool ",
                "!!timestamp ",
                "!!str ",
                "!!binary ",
                "<<: ",
                "1e6",
                "-1E+3",
                "2.5e-3",
                ".5",
                "0b_",
                "0x_",
                "0o7",
                "1:30",
                "2001-13-45",
                "2001-02-03T04:05:06+99:99",
                "nan",
                "inf",
                ".nan",
                "-.inf",
                "true",
                "null",
                "~",
                "1_000",
                "---",
                "...",
                "%YAML 1.1\n",
                '"\\u',
            ]
        ),
        st.text(max_size=4),
    ),
    max_size=30,
).map("".join)
texts = st.one_of(st.text(), config_like_text)


def _check(text: str, fmt: str) -> None:
    """parse_config succeeds or raises a ConfigError that starts with the source."""
    try:
        parse_config(text, fmt, SOURCE)
    except ConfigError as exc:
        assert str(exc).startswith(f"{SOURCE}: "), str(exc)


# --------------------------------------------------------------------------- (a) mutations


@MODEST
@given(mutated_configs())
@example({k: v for k, v in BASE.items() if k != "model"})
@example({**BASE, "model": {**BASE["model"], "inertia": 1e-20}})
@example({**BASE, "model": {**BASE["model"], "tire_lateral_stiffness": 1e308}})
@example({**BASE, "model": {**BASE["model"], "kind": "state-space"}})
@example({**BASE, "name": "2001-13-45", "model": {**BASE["model"], "ü": [{"∂": None}]}})
@example({**BASE, "\x85": None})  # a key YAML reads back as " "
@example({**BASE, "literal[": None})  # a key named like a union member's tag: no key named
@example({**BASE, "model": {**BASE["model"], "dict[str,float]": 3}})
def test_mutated_config_raises_only_config_error(data):
    text = yaml.safe_dump(data, allow_unicode=True)
    try:
        parse_config(text, "YAML", SOURCE)
    except ConfigError as exc:
        message = str(exc)
        assert message.startswith(f"{SOURCE}: "), message
        # keys as the file holds them: YAML folds a line break inside a key (U+0085, say) on
        # the way back, so the key the message names may differ from the one dumped
        try:
            loaded = _paths(yaml.safe_load(text) or {})
        except (yaml.YAMLError, TypeError, AttributeError):
            loaded = set()
        named = [p for p in SCHEMA_PATHS | _paths(data) | loaded if f"\n  - {p}: " in message]
        assert named or LINE_AND_COLUMN.search(message), message


def test_unmutated_base_config_parses():
    config = parse_config(yaml.safe_dump(BASE), "YAML", SOURCE)
    assert config.model.kind == "nose-gear"
    assert config.model.model_dump(exclude_unset=True) == {
        "kind": "nose-gear",
        **{k: v for k, v in BASE["model"].items() if k != "kind"},
    }


# --------------------------------------------------------------------------- (b) random text


@MODEST
@given(texts)
@example("a=" + "[" * 5000)  # nesting deeper than the recursion limit
@example('name = "x"\n[model]\nkind = "nose-gear"\ninertia = 2001-02-30\n')
def test_random_text_as_toml_raises_only_config_error(text):
    _check(text, "TOML")


@MODEST
@given(texts)
@example("[" * 5000)  # nesting deeper than the recursion limit
@example("a: 2001-13-45")  # PyYAML's timestamp constructor raised ValueError
@example("a: 2001-02-03T04:05:06+99:99")
@example("0b_")  # PyYAML's int constructor raised ValueError
@example("0x_")
@example("-e5")  # the loader's own float resolver matched a float without digits
@example(".e5")
@example("a: !!int ''")
@example("a: !!float 1:x")
@example("a: !!bool maybe")
@example("a: !!timestamp soon")
@example("a: &x [*x]\nmodel: &m {kind: nose-gear, self: *m}")  # cyclic structures
def test_random_text_as_yaml_raises_only_config_error(text):
    _check(text, "YAML")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            "name: 0b_\n",
            "invalid int '0b_': invalid literal for int() with base 2: '' (at line 1, column 7)",
        ),
        (
            "name: x\nmodel:\n  inertia: 2001-13-45\n",
            "invalid timestamp '2001-13-45': month must be in 1..12 (at line 3, column 12)",
        ),
        ("name: !!float ''\n", "invalid float '': string index out of range (at line 1, column 7)"),
    ],
)
def test_yaml_constructor_errors_have_line_and_column(text, expected):
    with pytest.raises(ConfigError) as info:
        parse_config(text, "YAML", SOURCE)
    assert str(info.value) == f"{SOURCE}: YAML syntax error: {expected}"


@pytest.mark.parametrize("fmt", ["TOML", "YAML"])
def test_too_deep_nesting_is_a_config_error(fmt):
    text = ("a = " if fmt == "TOML" else "a: ") + "[" * 5000
    with pytest.raises(
        ConfigError,
        match=rf"^{re.escape(SOURCE)}: {fmt} syntax error: values are nested too deeply$",
    ):
        parse_config(text, fmt, SOURCE)


# --------------------------------------------------------------------------- (c) YAML floats


def test_yaml_reads_exponent_floats():
    assert "pivot_stiffness: 2.4741e6" in NOSE_YAML
    config = parse_config(NOSE_YAML, "YAML", "configs/nose_gear.yaml")
    assert type(config.model.pivot_stiffness) is float
    assert config.model.pivot_stiffness == 2474100.0
    assert config == parse_config(NOSE_TOML, "TOML", "configs/nose_gear.toml")


@pytest.mark.parametrize(
    "merge",
    ["{inertia: 100.0, mechanical_trail: 3.0}", "[{inertia: 100.0}, {relaxation_length: 1.0}]"],
)
def test_yaml_merge_keys_merge_and_explicit_keys_override(merge):
    # YAML 1.1's merge key: the merged keys fill in, the mapping's own win
    text = NOSE_YAML.replace("model:\n", f"model:\n  <<: {merge}\n", 1)
    assert text.count("<<:") == 1
    assert parse_config(text, "YAML", SOURCE) == parse_config(NOSE_YAML, "YAML", SOURCE)
    dropped = text.replace("  inertia: 189.0 ", "  # no inertia ")
    assert parse_config(dropped, "YAML", SOURCE).model.inertia == 100.0


def test_yaml_merge_key_does_not_hide_a_duplicate_key():
    text = NOSE_YAML.replace(
        "  inertia: 189.0", "  <<: {pivot_damping: 1.0}\n  inertia: 189.0\n  inertia: 190.0"
    )
    with pytest.raises(ConfigError, match="duplicate key 'inertia'"):
        parse_config(text, "YAML", SOURCE)


def _with_trail(written: str) -> str:
    old = "mechanical_trail: 3.0"
    assert NOSE_YAML.count(old) == 1
    return NOSE_YAML.replace(old, f"mechanical_trail: {written}")


@pytest.mark.parametrize(
    ("written", "value"),
    [
        ("1e6", 1e6),
        ("2.5e-3", 2.5e-3),
        ("-1E+3", -1000.0),
        ("+3e0", 3.0),
        (".5e1", 5.0),
        ("1_000e-3", 1.0),
        ("3.", 3.0),
        ("-.25", -0.25),
    ],
)
def test_yaml_float_spellings(written, value):
    config = parse_config(_with_trail(written), "YAML", SOURCE)
    assert type(config.model.mechanical_trail) is float
    assert config.model.mechanical_trail == value


@pytest.mark.parametrize("written", ["-e5", ".e5", "+e5", "e5"])
def test_exponent_without_digits_is_a_string(written):
    with pytest.raises(ConfigError) as info:
        parse_config(_with_trail(written), "YAML", SOURCE)
    assert f"  - model.mechanical_trail: Input should be a valid number, got '{written}'" in str(
        info.value
    )


@MODEST
@given(
    st.floats(min_value=-1e6, max_value=1e6, allow_nan=False),
    st.sampled_from(["{!r}", "{:e}", "{:E}", "{:.3e}", "{:g}", "{:.0e}"]),
)
def test_yaml_float_round_trip(x, spelling):
    written = spelling.format(x)
    config = parse_config(_with_trail(written), "YAML", SOURCE)
    assert type(config.model.mechanical_trail) is float
    assert config.model.mechanical_trail == float(written)


def test_a_step_equal_to_the_span_to_rounding_gives_both_ends():
    # 0.3 - 0.1 is 0.19999999999999998: the grid's own 1e-12 tolerance keeps the stop
    from shimmy_cli.io.config import ParameterGrid

    assert ParameterGrid(start=0.1, stop=0.3, step=0.2).grid().tolist() == [
        0.1,
        0.30000000000000004,
    ]
    with pytest.raises(ValueError, match=r"the grid would be \[300\] alone"):
        ParameterGrid(start=300.0, stop=600.0, step=1000.0)
