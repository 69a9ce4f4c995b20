"""Bad config files through ``shimmy critical-speed``: one clear message on stderr, exit code 2.

Every case starts from a shipped config in ``configs/``, mutates its text, writes it into
``tmp_path`` and checks that the CLI names the file, the offending key and what is expected,
prints nothing on stdout and shows no traceback.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from shimmy_cli.cli import main as app
from shimmy_cli.errors import ConfigError
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS

NOSE_TOML = (CONFIGS / "nose_gear.toml").read_text(encoding="utf-8")
NOSE_YAML = (CONFIGS / "nose_gear.yaml").read_text(encoding="utf-8")
STATE_SPACE_TOML = (CONFIGS / "nose_gear_state_space.toml").read_text(encoding="utf-8")


def mutate(text: str, old: str, new: str) -> str:
    """Replace the single occurrence of ``old`` (so the test fails loudly if a config changes)."""
    assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times in the base config"
    return text.replace(old, new)


def replace_matrix(text: str, key: str, new: str) -> str:
    """Replace the multi-line ``key = [...]`` matrix of the state-space config."""
    pattern = re.compile(rf"^{key} = \[.*?^\]", re.S | re.M)
    assert len(pattern.findall(text)) == 1, key
    return pattern.sub(lambda _: f"{key} = {new}", text)


def line_of(text: str, fragment: str) -> int:
    """1-based number of the line holding ``fragment``."""
    (number,) = [i for i, line in enumerate(text.splitlines(), 1) if fragment in line]
    return number


def write(tmp_path: Path, text: str, name: str = "gear.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def run(path: Path, *options: str):
    return CliRunner().invoke(app, ["critical-speed", str(path), *options])


def assert_config_error(result, path: Path, *expected: str) -> None:
    """Exit 2, nothing on stdout, no traceback, stderr names the file and holds ``expected``."""
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    assert result.stdout == ""
    # an exception escaping the command would be kept here (CliRunner prints no traceback)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.stderr
    assert result.stderr.startswith(f"error: {path}: "), result.stderr
    for fragment in expected:
        assert fragment in result.stderr, (fragment, result.stderr)


# --------------------------------------------------------------------------- files and syntax


def test_missing_file(tmp_path):
    path = tmp_path / "absent.toml"
    assert_config_error(run(path), path, f"error: {path}: config file not found")


def test_unsupported_suffix(tmp_path):
    path = write(tmp_path, json.dumps({"model": {"kind": "nose-gear"}}), "gear.json")
    assert_config_error(
        run(path), path, "unsupported config file type '.json'; expected .toml, .yaml or .yml"
    )


def test_toml_syntax_error_has_line_and_column(tmp_path):
    text = mutate(NOSE_TOML, "inertia = 189.0", "inertia = = 189.0")
    path = write(tmp_path, text)
    line = line_of(text, "inertia = = 189.0")
    column = len("inertia = ") + 1  # the second "="
    assert_config_error(
        run(path), path, f"TOML syntax error: Invalid value (at line {line}, column {column})"
    )


def test_toml_unclosed_array(tmp_path):
    text = mutate(NOSE_TOML, "inertia = 189.0", "inertia = [189.0")
    path = write(tmp_path, text)
    next_line = line_of(text, "inertia = [189.0") + 1
    assert_config_error(
        run(path), path, f"TOML syntax error: Unclosed array (at line {next_line}, column 1)"
    )


def test_yaml_syntax_error_has_line_and_column(tmp_path):
    text = mutate(NOSE_YAML, "inertia: 189.0", "inertia: 189.0: 1")
    path = write(tmp_path, text, "gear.yaml")
    line = line_of(text, "inertia: 189.0: 1")
    column = len("  inertia: 189.0") + 1  # the second ":"
    assert_config_error(
        run(path),
        path,
        f"YAML syntax error: mapping values are not allowed here (at line {line}, column {column})",
    )


def test_yaml_tab_indentation(tmp_path):
    text = mutate(NOSE_YAML, "  inertia: 189.0", "\tinertia: 189.0")
    path = write(tmp_path, text, "gear.yml")
    line = line_of(text, "\tinertia")
    assert_config_error(
        run(path),
        path,
        f"YAML syntax error: found character '\\t' that cannot start any token "
        f"(at line {line}, column 1)",
    )


def test_yaml_impossible_date(tmp_path):
    # PyYAML reads 2024-02-30 as a timestamp and its constructor raised a bare ValueError.
    text = mutate(NOSE_YAML, "name: gordon-merchant-nose-gear", "name: 2024-02-30")
    path = write(tmp_path, text, "gear.yaml")
    line = line_of(text, "name: 2024-02-30")
    assert_config_error(
        run(path),
        path,
        "YAML syntax error: invalid timestamp '2024-02-30': day is out of range for month "
        f"(at line {line}, column 7)",
    )


def test_yaml_top_level_list(tmp_path):
    path = write(tmp_path, "- model\n- critical_speed\n", "gear.yaml")
    assert_config_error(run(path), path, "expected a mapping of keys at the top level, got list")


# --------------------------------------------------------------------------- keys


def test_unknown_model_key_suggests(tmp_path):
    path = write(tmp_path, mutate(NOSE_TOML, "inertia = 189.0", "inertai = 189.0"))
    assert_config_error(
        run(path),
        path,
        "invalid configuration:",
        "  - model.inertai: unknown key; did you mean 'inertia'?",
        "  - model.inertia: missing required key (I, moment of inertia about the pivot)",
    )


def test_unknown_model_key_suggests_yaml(tmp_path):
    text = mutate(NOSE_YAML, "pivot_damping: 2268.0", "pivot_dampnig: 2268.0")
    path = write(tmp_path, text, "gear.yaml")
    assert_config_error(
        run(path), path, "  - model.pivot_dampnig: unknown key; did you mean 'pivot_damping'?"
    )


def test_unknown_top_level_table_suggests(tmp_path):
    path = write(tmp_path, mutate(NOSE_TOML, "[critical_speed]", "[critical_sped]"))
    assert_config_error(
        run(path), path, "  - critical_sped: unknown key; did you mean 'critical_speed'?"
    )


def test_unknown_critical_speed_key_suggests(tmp_path):
    path = write(tmp_path, mutate(NOSE_TOML, "velocity_range =", "velocity_rang ="))
    assert_config_error(
        run(path),
        path,
        "  - critical_speed.velocity_rang: unknown key; did you mean 'velocity_range'?",
    )


def test_unknown_model_kind_suggests(tmp_path):
    path = write(tmp_path, mutate(NOSE_TOML, 'kind = "nose-gear"', 'kind = "nose-gaer"'))
    assert_config_error(
        run(path),
        path,
        "  - model.kind: 'nose-gaer' is not a model kind; expected 'nose-gear' or "
        "'state-space'; did you mean 'nose-gear'?",
    )


def test_missing_model_kind(tmp_path):
    path = write(tmp_path, mutate(NOSE_TOML, 'kind = "nose-gear"', ""))
    assert_config_error(
        run(path), path, "  - model.kind: missing required key (one of 'nose-gear', 'state-space')"
    )


def test_missing_required_key(tmp_path):
    text = re.sub(r"^pivot_stiffness = .*\n", "", NOSE_TOML, flags=re.M)
    assert "pivot_stiffness" not in text
    path = write(tmp_path, text)
    assert_config_error(
        run(path),
        path,
        "  - model.pivot_stiffness: missing required key (k_t, pivot torsional stiffness)",
    )


# --------------------------------------------------------------------------- values


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            "inertia = 189.0",
            'inertia = "189.0"',
            "  - model.inertia: Input should be a valid number, got '189.0'",
        ),
        (
            "damper_coefficient = 2268.0",
            "damper_coefficient = true",
            "  - model.damper_coefficient: Input should be a valid number, got True",
        ),
        (
            "velocity_range = [1.0, 10000.0]",
            'velocity_range = [1.0, "10000"]',
            "  - critical_speed.velocity_range.1: Input should be a valid number, got '10000'",
        ),
    ],
    ids=["string-for-number", "bool-for-number", "string-in-range"],
)
def test_wrong_type(tmp_path, old, new, expected):
    path = write(tmp_path, mutate(NOSE_TOML, old, new))
    assert_config_error(run(path), path, expected)


def test_wrong_type_yaml_quoted_number(tmp_path):
    text = mutate(NOSE_YAML, "inertia: 189.0", 'inertia: "189"')
    path = write(tmp_path, text, "gear.yaml")
    assert_config_error(
        run(path), path, "  - model.inertia: Input should be a valid number, got '189'"
    )


@pytest.mark.parametrize(
    "key",
    [
        "inertia",
        "pivot_stiffness",
        "relaxation_length",
        "tire_lateral_stiffness",
        "damper_coefficient",
    ],
)
@pytest.mark.parametrize("value", ["0.0", "-1.5"])
def test_non_positive(tmp_path, key, value):
    text = re.sub(rf"^{key} = \S+", f"{key} = {value}", NOSE_TOML, count=1, flags=re.M)
    assert f"{key} = {value} " in text
    path = write(tmp_path, text)
    assert_config_error(
        run(path), path, f"  - model.{key}: Input should be greater than 0, got {float(value)}"
    )


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "+inf"])
def test_non_finite_value(tmp_path, value):
    path = write(
        tmp_path, mutate(NOSE_TOML, "pivot_stiffness = 2.4741e6", f"pivot_stiffness = {value}")
    )
    shown = repr(float(value))
    assert_config_error(
        run(path), path, f"  - model.pivot_stiffness: Input should be a finite number, got {shown}"
    )


def test_nose_gear_singular_mass_names_its_parameters(tmp_path):
    # The nose gear has no `mass` key: the message points at the parameters M is built from.
    path = write(tmp_path, mutate(NOSE_TOML, "inertia = 189.0", "inertia = 1e-20"))
    assert_config_error(
        run(path),
        path,
        "  - model: the mass matrix M is singular (condition number ",
        "(the mass matrix is built from inertia, pivot_damping, relaxation_length)",
    )


# --------------------------------------------------------------------------- state-space model


def test_singular_mass_matrix(tmp_path):
    text = replace_matrix(
        STATE_SPACE_TOML, "mass", "[[189.0, 2268.0, 0.0], [0.0, 0.0, 10.24], [0.0, 0.0, 10.24]]"
    )
    path = write(tmp_path, text)
    assert_config_error(
        run(path),
        path,
        "  - model.mass: the mass matrix M is singular (condition number ",
        "it must be invertible to write the equations as x' = A x",
    )


@pytest.mark.parametrize(
    ("key", "matrix", "shape"),
    [
        ("stiffness", "[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]", "2 x 3"),
        ("stiffness", "[[1.0, 2.0, 3.0], [4.0, 5.0], [6.0, 7.0, 8.0]]", "3 x 2/3"),
        ("mass", "[[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]", "3 x 2"),
        ("stiffness_velocity", "[[0.0, 0.0, 0.0, 0.0]] ", "1 x 4"),
        ("stiffness_velocity", "[]", "0 x 0"),
    ],
    ids=["stiffness-2x3", "stiffness-ragged", "mass-3x2", "k1-1x4", "k1-empty"],
)
def test_matrix_shape(tmp_path, key, matrix, shape):
    path = write(tmp_path, replace_matrix(STATE_SPACE_TOML, key, matrix))
    assert_config_error(
        run(path),
        path,
        f"  - model.{key}: expected a 3 x 3 matrix (one row and column per state), got {shape}",
    )


@pytest.mark.parametrize("vector", ["[1.0, 0.0]", "[1.0, 0.0, 0.0, 0.0]"])
def test_damper_vector_length(tmp_path, vector):
    text = mutate(STATE_SPACE_TOML, "damper_vector = [1.0, 0.0, 0.0]", f"damper_vector = {vector}")
    path = write(tmp_path, text)
    n = vector.count(",") + 1
    assert_config_error(
        run(path), path, f"  - model.damper_vector: expected 3 entries (one per state), got {n}"
    )


def test_damper_state_not_a_state_suggests(tmp_path):
    text = mutate(STATE_SPACE_TOML, 'damper_state = "theta_dot"', 'damper_state = "theta_dto"')
    path = write(tmp_path, text)
    assert_config_error(
        run(path),
        path,
        "  - model.damper_state: 'theta_dto' is not one of the states "
        "['theta_dot', 'theta', 'y']; did you mean 'theta_dot'?",
    )


def test_output_state_not_a_state(tmp_path):
    text = mutate(STATE_SPACE_TOML, 'output_state = "theta"', 'output_state = "psi"')
    path = write(tmp_path, text)
    assert_config_error(
        run(path),
        path,
        "  - model.output_state: 'psi' is not one of the states ['theta_dot', 'theta', 'y']",
    )


def test_duplicate_state_names(tmp_path):
    text = mutate(
        STATE_SPACE_TOML,
        'states = ["theta_dot", "theta", "y"]',
        'states = ["theta_dot", "theta", "theta"]',
    )
    path = write(tmp_path, text)
    assert_config_error(
        run(path), path, "  - model.states: state names must be unique, repeated: theta"
    )


# --------------------------------------------------------------------------- velocity range


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("[5.0, 5.0]", "expected [low, high] with low < high, got [5.0, 5.0] (empty or reversed)"),
        (
            "[100.0, 5.0]",
            "expected [low, high] with low < high, got [100.0, 5.0] (empty or reversed)",
        ),
        ("[-1.0, 5.0]", "the low end must be >= 0, got -1.0"),
        ("[1.0]", "List should have at least 2 items after validation, not 1, got [1.0]"),
        (
            "[1.0, 5.0, 9.0]",
            "List should have at most 2 items after validation, not 3, got [1.0, 5.0, 9.0]",
        ),
    ],
    ids=["empty", "reversed", "negative-low", "one-entry", "three-entries"],
)
def test_bad_velocity_range(tmp_path, value, expected):
    path = write(tmp_path, mutate(NOSE_TOML, "[1.0, 10000.0]", value))
    assert_config_error(run(path), path, f"  - critical_speed.velocity_range: {expected}")


# --------------------------------------------------------------------------- not errors / --debug


def test_range_without_crossing_is_not_an_error(tmp_path):
    path = write(tmp_path, mutate(NOSE_TOML, "[1.0, 10000.0]", "[1.0, 50.0]"))
    result = run(path)
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    text = " ".join(result.stdout.split())  # rich wraps long lines
    assert text == (
        "gordon-merchant-nose-gear (nose-gear), V in [1, 50] in/s: "
        "no crossing of the stability boundary in this range; rest is stable throughout."
    )


def test_range_without_crossing_json(tmp_path):
    path = write(tmp_path, mutate(NOSE_TOML, "[1.0, 10000.0]", "[1.0, 50.0]"))
    result = run(path, "--json")
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    report = json.loads(result.stdout)
    assert report["crossings"] == []
    assert report["rest"] == [{"from": 1.0, "to": 50.0, "stability": "stable"}]  # below V0
    assert report["velocity_range"] == [1.0, 50.0]
    assert report["config"] == str(path)
    assert '"crossings": []' in result.stdout


@pytest.mark.parametrize("where", ["command", "root"])
def test_debug_reraises_config_error(tmp_path, where):
    path = write(tmp_path, mutate(NOSE_TOML, "inertia = 189.0", "inertia = -1.0"))
    args = ["critical-speed", str(path), "--debug"]
    if where == "root":
        args = ["--debug", "critical-speed", str(path)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code != 0
    assert isinstance(result.exception, ConfigError)
    assert "model.inertia: Input should be greater than 0, got -1.0" in str(result.exception)
