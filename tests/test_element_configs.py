"""Nonlinear elements in config files: ``[[model.elements]]``, ``pivot_freeplay``,
``swivel_friction``, ``swept_damper``, in TOML and YAML.

Bad configs go through ``shimmy critical-speed``: exit code 2, one ``error: FILE: ...``
message on stderr naming the key, nothing on stdout, no traceback. Good configs are parsed
with :func:`parse_config` and built with :func:`check_builds`; the built model is compared
with what the config says, and the YAML and TOML spellings of one config with each other.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
import yaml

from shimmy_cli.cli import main as app
from shimmy_cli.expressions import evaluate
from shimmy_cli.io.config import parse_config
from shimmy_cli.models.build import check_builds, load_model
from shimmy_cli.models.nose_gear import nose_gear_model
from shimmy_cli.models.system import ShimmyModel
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS, PAPER, paper_constants, paper_matrices

STATES = ["theta_dot", "theta", "y"]
EYE = np.eye(3)
TORQUE = [1.0, 0.0, 0.0]
K_T = PAPER["pivot_stiffness"]

# The paper's gear (conftest.PAPER), written out here so the shipped configs may change.
NOSE_TOML = """name = "elements-test"

[model]
kind = "nose-gear"
inertia = 189.0
pivot_damping = 2268.0
pivot_stiffness = 2.4741e6
tire_lateral_stiffness = 6861.4
relaxation_length = 10.24
mechanical_trail = 3.0
pneumatic_trail = 5.75
contact_half_length = 6.72
damper_coefficient = 2268.0
"""

# The same gear as matrices (k_1, k_3, k_4 of Eq. 37-41), without the legacy damper keys.
STATE_SPACE_TOML = """name = "elements-test-matrices"

[model]
kind = "state-space"
states = ["theta_dot", "theta", "y"]
mass = [[189.0, 2268.0, 0.0], [0.0, 0.0, 10.24], [0.0, 1.0, 0.0]]
stiffness = [[0.0, 2104195.4934375, -99436.6953125], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]
stiffness_velocity = [[0.0, 0.0, 0.0], [0.0, 13.96, 1.0], [0.0, 0.0, 0.0]]
output_state = "theta"
"""

LEGACY_DAMPER = """damper_state = "theta_dot"
damper_vector = [1.0, 0.0, 0.0]
damper_coefficient = 2268.0
"""


def table(**entries) -> str:
    """One ``[[model.elements]]`` table; values in TOML (JSON's spelling of strings, numbers
    and lists is TOML's too)."""
    body = "".join(f"{k} = {json.dumps(v)}\n" for k, v in entries.items())
    return "\n[[model.elements]]\n" + body


def nose(*tables: str, extra: str = "") -> str:
    return NOSE_TOML + extra + "".join(tables)


def state_space(*tables: str, extra: str = "") -> str:
    return STATE_SPACE_TOML + extra + "".join(tables)


GAP = dict(name="gap", law="freeplay", input="theta", stiffness=1.0e5, gap=0.01)


def gap(**changes) -> str:
    entries = {**GAP, **changes}
    return table(**{k: v for k, v in entries.items() if v is not None})


def write(tmp_path: Path, text: str, name: str = "gear.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def run(path: Path, *options: str):
    return CliRunner().invoke(app, ["critical-speed", str(path), *options])


def assert_one_error(result, path: Path, key: str, *expected: str) -> None:
    """Exit 2, nothing on stdout, no traceback; stderr is the one line ``error: FILE: invalid
    configuration:`` and one ``  - KEY: ...`` item holding every ``expected`` fragment."""
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    assert result.stdout == ""
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    stderr = result.stderr
    assert "Traceback" not in stderr
    assert stderr.startswith(f"error: {path}: invalid configuration:\n"), stderr
    assert stderr.count("error:") == 1, stderr
    lines = stderr.rstrip("\n").split("\n")
    assert len(lines) == 2, stderr  # the header and a single item
    assert lines[1].startswith(f"  - {key}: "), (key, stderr)
    for fragment in expected:
        assert fragment in lines[1], (fragment, stderr)


# --------------------------------------------------------------------------- bad elements

BAD = [
    pytest.param(
        nose(gap(law="freeplya")),
        "model.elements.0.law",
        ("'freeplya' is not one of quadratic_damper, power_damper, coulomb, freeplay, cubic, "
         "saturation, expression", "did you mean 'freeplay'?"),
        id="unknown-law",
    ),
    pytest.param(
        nose(gap(), gap(name="pump", law="cubicc", stiffness=None, gap=None, coefficient=1.0)),
        "model.elements.1.law",
        ("'cubicc' is not one of", "did you mean 'cubic'?"),
        id="unknown-law-second-table",
    ),
    pytest.param(
        nose(gap(stifness=2.0)), "model.elements.0.stifness", ("unknown key",),
        id="unknown-parameter",
    ),
    pytest.param(
        nose(gap(force=2.0)),
        "model.elements.0",
        ("law 'freeplay' takes stiffness and gap; force is not among its parameters",),
        id="parameter-of-another-law",
    ),
    pytest.param(
        nose(gap(force=2.0, regularization=0.1)),
        "model.elements.0",
        ("law 'freeplay' takes stiffness and gap; force, regularization are not among",),
        id="parameters-of-another-law",
    ),
    pytest.param(
        nose(gap(gap=None)), "model.elements.0", ("law 'freeplay' needs gap",),
        id="missing-parameter",
    ),
    pytest.param(
        nose(table(name="fric", law="coulomb", input="theta_dot", force=3.0)),
        "model.elements.0",
        ("law 'coulomb' needs regularization",),
        id="missing-regularization",
    ),
    pytest.param(
        nose(gap(gap=-0.1)),
        "model.elements.0.gap",
        ("Input should be greater than or equal to 0, got -0.1",),
        id="negative-gap",
    ),
    pytest.param(
        nose(gap(stiffness=0.0)),
        "model.elements.0.stiffness",
        ("Input should be greater than 0, got 0.0",),
        id="zero-stiffness",
    ),
    pytest.param(
        nose(table(name="sat", law="saturation", input="theta", force=-1.0, stiffness=2.0)),
        "model.elements.0.force",
        ("Input should be greater than 0, got -1.0",),
        id="negative-force",
    ),
    pytest.param(
        nose(table(name="d2", law="quadratic_damper", input="theta_dot", coefficient=-3.0)),
        "model.elements.0",
        ("a damper's coefficient must be > 0, got -3",),
        id="negative-damper-coefficient",
    ),
    pytest.param(
        nose(table(name="k3", law="cubic", input="y", coefficient=0.0)),
        "model.elements.0",
        ("a cubic coefficient of 0 is no element",),
        id="zero-cubic",
    ),
    pytest.param(
        nose(gap(input=[0.0, 1.0])),
        "model.elements.0.input",
        ("expected 3 numbers (one per state), got 2",),
        id="short-input-row",
    ),
    pytest.param(
        nose(gap(input=[0.0, 1.0, 0.0, 0.0])),
        "model.elements.0.input",
        ("expected 3 numbers (one per state), got 4",),
        id="long-input-row",
    ),
    pytest.param(
        nose(gap(input=[0.0, 0.0, 0.0])),
        "model.elements.0.input",
        ("expected finite numbers, not all zero",),
        id="zero-input-row",
    ),
    pytest.param(
        nose(gap(output=[1.0, 0.0])),
        "model.elements.0.output",
        ("expected 3 numbers (one per state), got 2",),
        id="short-output-row",
    ),
    pytest.param(
        nose(gap(input="thta")),
        "model.elements.0.input",
        ("'thta' is not one of the states ['theta_dot', 'theta', 'y']; did you mean 'theta'?",),
        id="unknown-input-state",
    ),
    pytest.param(
        state_space(gap(output=[1.0, 0.0, 0.0]), gap(name="gap2", input="thetadot"),
                    extra=LEGACY_DAMPER),
        "model.elements.1.input",
        ("'thetadot' is not one of the states", "did you mean 'theta_dot'?"),
        id="unknown-input-state-after-legacy-damper",
    ),
    pytest.param(
        state_space(gap(), extra=LEGACY_DAMPER),
        "model.elements.0.output",
        ("missing required key (d: 3 numbers, where the force enters)",),
        id="state-space-output-missing",
    ),
    pytest.param(
        nose(gap(), gap(stiffness=2.0)),
        "model.elements",
        ("element names must be unique, repeated: gap",),
        id="two-elements-one-name",
    ),
    pytest.param(
        nose(gap(name="damper")),
        "model.elements",
        ("two elements are named 'damper'",),
        id="element-named-like-the-legacy-damper",
    ),
    pytest.param(
        nose(gap(name="pivot_freeplay"), extra="pivot_freeplay = 0.001\n"),
        "model.elements",
        ("two elements are named 'pivot_freeplay'",),
        id="element-named-like-pivot-freeplay",
    ),
    pytest.param(
        nose(gap(name="x y")),
        "model.elements.0.name",
        ("'x y' is not a name (letters, digits and _)",),
        id="element-name-not-identifier",
    ),
    pytest.param(
        nose(table(name="f", law="expression", input="theta", expression="s**2")),
        "model.elements.0.expression",
        ("'s**2' is not an odd law", "f(-s) = -f(s)"),
        id="non-odd-expression",
    ),
    pytest.param(
        nose(table(name="f", law="expression", input="theta", expression="abs(s) + s")),
        "model.elements.0.expression",
        ("is not an odd law",),
        id="non-odd-expression-abs",
    ),
    pytest.param(  # accepted, where a cubic of coefficient 0 is refused as no element
        nose(table(name="f", law="expression", input="theta", expression="0 * s")),
        "model.elements.0.expression",
        ("'0 * s' is 0 for every s: no element; leave it out",),
        id="expression-zero-everywhere",
    ),
    pytest.param(  # six digits of each side look alike: the sum says what is wrong
        nose(table(name="f", law="expression", input="theta", expression="s*abs(s) + 1e-9*s**2")),
        "model.elements.0.expression",
        ("f(1e-06) = 1e-12 but f(-1e-06) = -1e-12 (their sum is 2e-21, not 0)",),
        id="non-odd-expression-by-a-hair",
    ),
    pytest.param(
        state_space(
            table(name="f", law="expression", input="y", output=TORQUE, expression="k * s**3"),
            extra=LEGACY_DAMPER + "\n[model.parameters]\nkk = 2.0\n",
        ),
        "model.elements.0.expression",
        ("'k * s**3' uses 'k', which is neither 's' nor a parameter",),
        id="expression-unknown-name",
    ),
    pytest.param(
        nose(table(name="f", law="expression", input="y", expression="-" * 5000 + "s")),
        "model.elements.0.expression",
        ("5,001 characters; an expression may have at most 2,000",),
        id="expression-too-long",
    ),
    pytest.param(
        nose(table(name="f", law="expression", input="y", expression="-" * 100 + "s")),
        "model.elements.0.expression",
        ("is nested more than 60 levels deep",),
        id="expression-too-deep",
    ),
    pytest.param(
        nose(table(name="orifice", law="power_damper", input="theta_dot", coefficient=10.0,
                   exponent=0.5)),
        "model.elements.0",
        ("the law's slope at s = 0 is not finite", "give a regularization"),
        id="sublinear-power-without-regularization",
    ),
    pytest.param(
        nose(gap(), extra='swept_damper = "dampr"\n'),
        "model.swept_damper",
        ("'dampr' is not an element (damper, gap); did you mean 'damper'?",),
        id="swept-damper-names-no-element",
    ),
    pytest.param(
        nose(gap(), extra='swept_damper = "gap"\n'),
        "model.swept_damper",
        ("'gap' is a freeplay element; the C_d axis needs a damper",),
        id="swept-damper-names-a-spring",
    ),
    pytest.param(
        state_space(),
        "model",
        ("no nonlinear element: give damper_state, damper_vector and damper_coefficient",
         "or [[model.elements]]"),
        id="state-space-without-any-element",
    ),
    pytest.param(
        state_space(extra='damper_state = "theta_dot"\ndamper_coefficient = 2268.0\n'),
        "model",
        ("needs damper_state, damper_vector and damper_coefficient together; missing "
         "damper_vector",),
        id="state-space-partial-legacy-damper",
    ),
    pytest.param(
        state_space(gap(output=TORQUE)).replace('output_state = "theta"\n', ""),
        "model",
        ("output_state: missing required key",),
        id="state-space-elements-without-output-state",
    ),
    pytest.param(
        nose(extra="pivot_freeplay = -0.001\n"),
        "model.pivot_freeplay",
        ("Input should be greater than or equal to 0, got -0.001",),
        id="negative-pivot-freeplay",
    ),
    pytest.param(
        nose(extra="swivel_friction = { force = 500.0 }\n"),
        "model.swivel_friction.regularization",
        ("missing required key",),
        id="swivel-friction-without-regularization",
    ),
    pytest.param(
        nose(extra="swivel_friction = { force = 0.0, regularization = 0.01 }\n"),
        "model.swivel_friction.force",
        ("Input should be greater than 0, got 0.0",),
        id="swivel-friction-zero-force",
    ),
]  # fmt: skip


@pytest.mark.parametrize(("text", "key", "expected"), BAD)
def test_bad_element_config(tmp_path, text, key, expected):
    path = write(tmp_path, text)
    assert_one_error(run(path), path, key, *expected)


def test_swivel_friction_typo_suggests(tmp_path):
    # the misspelt key is unknown and the intended one missing: both are reported
    path = write(
        tmp_path, nose(extra="swivel_friction = { forse = 500.0, regularization = 0.01 }\n")
    )
    result = run(path)
    assert result.exit_code == 2 and result.stdout == ""
    assert result.stderr == (
        f"error: {path}: invalid configuration:\n"
        "  - model.swivel_friction.force: missing required key (F, the friction torque)\n"
        "  - model.swivel_friction.forse: unknown key; did you mean 'force'?\n"
    )


# LIBRARY BUG: an unknown key inside a [[model.elements]] table gets no did-you-mean
# (`model.elements.0.stifness: unknown key`), unlike every other table ("model.inertai:
# unknown key; did you mean 'inertia'?", "model.swivel_friction.forse: ...; did you mean
# 'force'?"): io/config.py's _resolve stops at the list index 0 of `elements`, so the
# parent model (ElementParameters) and its field names are lost.
def test_unknown_element_parameter_suggests(tmp_path):
    path = write(tmp_path, nose(gap(stifness=2.0)))
    assert_one_error(
        run(path), path, "model.elements.0.stifness", "unknown key; did you mean 'stiffness'?"
    )


NOSE_YAML = """name: elements-test
model:
  kind: nose-gear
  inertia: 189.0
  pivot_damping: 2268.0
  pivot_stiffness: 2.4741e6
  tire_lateral_stiffness: 6861.4
  relaxation_length: 10.24
  mechanical_trail: 3.0
  pneumatic_trail: 5.75
  contact_half_length: 6.72
  damper_coefficient: 2268.0
"""


@pytest.mark.parametrize(
    ("element", "key", "expected"),
    [
        (
            "{name: gap, law: freeplya, input: theta, stiffness: 1.0e5, gap: 0.01}",
            "model.elements.0.law",
            ("'freeplya' is not one of", "did you mean 'freeplay'?"),
        ),
        (
            "{name: gap, law: freeplay, input: theta, stiffness: 1.0e5, gap: -0.1}",
            "model.elements.0.gap",
            ("Input should be greater than or equal to 0, got -0.1",),
        ),
        (
            "{name: gap, law: freeplay, input: thta, stiffness: 1.0e5, gap: 0.01}",
            "model.elements.0.input",
            ("'thta' is not one of the states", "did you mean 'theta'?"),
        ),
        (
            '{name: f, law: expression, input: theta, expression: "s + 1"}',
            "model.elements.0.expression",
            ("'s + 1' is not an odd law",),
        ),
        (
            "{name: gap, law: freeplay, input: theta, stiffness: '1e5', gap: 0.01}",
            "model.elements.0.stiffness",
            ("Input should be a valid number, got '1e5'",),
        ),
    ],
    ids=["unknown-law", "negative-gap", "unknown-input-state", "non-odd", "quoted-number"],
)
def test_bad_element_config_yaml(tmp_path, element, key, expected):
    path = write(tmp_path, NOSE_YAML + f"  elements:\n    - {element}\n", "gear.yaml")
    assert_one_error(run(path), path, key, *expected)


# --------------------------------------------------------------------------- good elements


def build(text: str, fmt: str = "TOML") -> ShimmyModel:
    return check_builds(parse_config(text, fmt), f"<{fmt}>")


def assert_same_model(a: ShimmyModel, b: ShimmyModel) -> None:
    for key in ("mass", "stiffness", "stiffness_velocity", "linear_stiffness"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert a.states == b.states
    assert (a.output_state, a.kind, a.swept_damper) == (b.output_state, b.kind, b.swept_damper)
    assert [e.describe() for e in a.elements] == [e.describe() for e in b.elements]
    assert a.describe() == b.describe()
    s = np.linspace(-2.0, 2.0, 17)
    for ea, eb in zip(a.elements, b.elements, strict=True):
        np.testing.assert_array_equal(ea.force(s), eb.force(s))


# A nose gear with the built-in extras and three further elements.
RICH_NOSE_TOML = (
    NOSE_TOML
    + """pivot_freeplay = 0.001
swivel_friction = { force = 500.0, regularization = 0.01 }

[[model.elements]]
name = "orifice"
law = "power_damper"
input = "theta_dot"
coefficient = 150.0
exponent = 1.5

[[model.elements]]
name = "tire"
law = "cubic"
input = "y"
output = [0.0, 0.0, 1.0]
coefficient = -40.0

[[model.elements]]
name = "stop"
law = "expression"
input = [0.0, 1.0, -0.05]
expression = "3e6 * s * abs(s) + 1e7 * s**3"

[[model.elements]]
name = "soft"
law = "saturation"
input = "theta"
force = 2e4
stiffness = 1e5
"""
)

RICH_NOSE_YAML = (
    NOSE_YAML
    + """  pivot_freeplay: 1.0e-3
  swivel_friction: {force: 500.0, regularization: 0.01}
  elements:
    - name: orifice
      law: power_damper
      input: theta_dot
      coefficient: 150.0
      exponent: 1.5
    - name: tire
      law: cubic
      input: y
      output: [0.0, 0.0, 1.0]
      coefficient: -40.0
    - name: stop
      law: expression
      input: [0.0, 1.0, -0.05]
      expression: 3e6 * s * abs(s) + 1e7 * s**3
    - {name: soft, law: saturation, input: theta, force: 2.0e4, stiffness: 1.0e5}
"""
)


@pytest.mark.parametrize(("text", "fmt"), [(RICH_NOSE_TOML, "TOML"), (RICH_NOSE_YAML, "YAML")])
def test_nose_gear_elements_build(text, fmt):
    m = build(text, fmt)
    assert m.kind == "nose-gear" and m.states == tuple(STATES)
    want = [
        ("damper", "quadratic_damper", {"coefficient": 2268.0}, EYE[0], TORQUE),
        ("pivot_freeplay", "freeplay", {"stiffness": K_T, "gap": 0.001}, EYE[1], TORQUE),
        ("swivel_friction", "coulomb", {"force": 500.0, "regularization": 0.01}, EYE[0], TORQUE),
        ("orifice", "power_damper", {"coefficient": 150.0, "exponent": 1.5}, EYE[0], TORQUE),
        ("tire", "cubic", {"coefficient": -40.0}, EYE[2], [0.0, 0.0, 1.0]),
        (
            "stop", "expression", {"expression": "3e6 * s * abs(s) + 1e7 * s**3"},
            [0.0, 1.0, -0.05], TORQUE,
        ),
        ("soft", "saturation", {"force": 2e4, "stiffness": 1e5}, EYE[1], TORQUE),
    ]  # fmt: skip
    assert len(m.elements) == len(want)
    for e, (name, law, parameters, row, column) in zip(m.elements, want, strict=True):
        assert (e.name, e.law) == (name, law)
        assert e.describe()["parameters"] == parameters
        np.testing.assert_array_equal(e.input, row)
        np.testing.assert_array_equal(e.output, column)
    assert m.swept_damper == 0 and m.damper_coefficient == 2268.0
    # k_t left K0 for the freeplay element; the rest of K0, M and K1 are the paper's
    plain = nose_gear_model(**PAPER)
    k0 = plain.stiffness.copy()
    k0[0, 1] = paper_constants()["k2"]
    np.testing.assert_allclose(m.stiffness, k0, rtol=1e-15)
    np.testing.assert_array_equal(m.mass, plain.mass)
    np.testing.assert_array_equal(m.stiffness_velocity, plain.stiffness_velocity)
    # at rest: the friction is viscous (F / s_reg on theta_dot), the saturation a spring k,
    # the freeplay, dampers, cubic and expression have no slope
    k_lin = k0.copy()
    k_lin[0, 0] += 500.0 / 0.01
    k_lin[0, 1] += 1e5
    np.testing.assert_allclose(m.linear_stiffness, k_lin, rtol=1e-15)
    # the expression law is the one written
    s = np.linspace(-0.02, 0.02, 9)
    np.testing.assert_allclose(m.elements[5].force(s), 3e6 * s * np.abs(s) + 1e7 * s**3, rtol=1e-14)


def test_rich_nose_gear_toml_and_yaml_are_the_same_model():
    assert_same_model(build(RICH_NOSE_TOML, "TOML"), build(RICH_NOSE_YAML, "YAML"))


STATE_SPACE_ELEMENTS_TOML = (
    STATE_SPACE_TOML
    + """
[model.parameters]
c_d = 2268.0
k_stop = 5.0e7
F = 300.0

[[model.elements]]
name = "main"
law = "quadratic_damper"
input = "theta_dot"
output = [1.0, 0.0, 0.0]
coefficient = 2268.0

[[model.elements]]
name = "stop"
law = "expression"
input = "theta"
output = [1.0, 0.0, 0.0]
expression = "k_stop * s**3"

[[model.elements]]
name = "slip"
law = "expression"
input = [0.0, 0.0, 1.0]
output = [0.0, 0.5, -0.5]
expression = "F * tanh(s / 0.02) + c_d * 1e-6 * s"
"""
)

STATE_SPACE_ELEMENTS_YAML = """name: elements-test-matrices
model:
  kind: state-space
  states: [theta_dot, theta, y]
  mass: [[189.0, 2268.0, 0.0], [0.0, 0.0, 10.24], [0.0, 1.0, 0.0]]
  stiffness:
    - [0.0, 2104195.4934375, -99436.6953125]
    - [0.0, 0.0, 0.0]
    - [-1.0, 0.0, 0.0]
  stiffness_velocity: [[0.0, 0.0, 0.0], [0.0, 13.96, 1.0], [0.0, 0.0, 0.0]]
  output_state: theta
  parameters: {c_d: 2268.0, k_stop: 5.0e7, F: 300.0}
  elements:
    - name: main
      law: quadratic_damper
      input: theta_dot
      output: [1.0, 0.0, 0.0]
      coefficient: 2268.0
    - name: stop
      law: expression
      input: theta
      output: [1.0, 0.0, 0.0]
      expression: "k_stop * s**3"
    - name: slip
      law: expression
      input: [0.0, 0.0, 1.0]
      output: [0.0, 0.5, -0.5]
      expression: "F * tanh(s / 0.02) + c_d * 1e-6 * s"
"""


@pytest.mark.parametrize(
    ("text", "fmt"), [(STATE_SPACE_ELEMENTS_TOML, "TOML"), (STATE_SPACE_ELEMENTS_YAML, "YAML")]
)
def test_state_space_elements_build(text, fmt):
    m = build(text, fmt)
    mass, k0, k1, _ = paper_matrices()
    np.testing.assert_allclose(m.mass, mass, rtol=1e-15)
    np.testing.assert_allclose(m.stiffness, k0, rtol=1e-15)
    np.testing.assert_allclose(m.stiffness_velocity, k1, rtol=1e-15)
    assert [e.name for e in m.elements] == ["main", "stop", "slip"]
    assert [e.law for e in m.elements] == ["quadratic_damper", "expression", "expression"]
    main, stop, slip = m.elements
    np.testing.assert_array_equal(main.input, EYE[0])
    np.testing.assert_array_equal(stop.input, EYE[1])
    np.testing.assert_array_equal(slip.input, EYE[2])
    np.testing.assert_array_equal(slip.output, [0.0, 0.5, -0.5])
    # without legacy keys the C_d axis is the only quadratic damper
    assert m.swept_damper == 0 and m.damper_coefficient == 2268.0
    np.testing.assert_array_equal(m.damper_vector, [1.0, 0.0, 0.0])
    assert m.output_state == 1 and m.kind == "state-space"
    # expressions use [model.parameters]
    s = np.linspace(-0.1, 0.1, 11)
    np.testing.assert_allclose(stop.force(s), 5e7 * s**3, rtol=1e-14)
    np.testing.assert_allclose(
        slip.force(s), 300.0 * np.tanh(s / 0.02) + 2268.0e-6 * s, rtol=1e-14, atol=1e-12
    )
    # at rest: the slip law's slope F / 0.02 + c_d 1e-6 enters K at (rows of d, column y)
    k_lin = k0 + (300.0 / 0.02 + 2268.0e-6) * np.outer([0.0, 0.5, -0.5], EYE[2])
    np.testing.assert_allclose(m.linear_stiffness, k_lin, rtol=1e-14, atol=1e-12)


def test_state_space_toml_and_yaml_are_the_same_model():
    assert_same_model(
        build(STATE_SPACE_ELEMENTS_TOML, "TOML"), build(STATE_SPACE_ELEMENTS_YAML, "YAML")
    )


def test_state_space_with_only_elements_is_the_legacy_model():
    legacy = build(state_space(extra=LEGACY_DAMPER))
    rewritten = build(
        state_space(
            table(
                name="damper", law="quadratic_damper", input="theta_dot", output=TORQUE,
                coefficient=2268.0,
            )
        )
    )  # fmt: skip
    assert_same_model(legacy, rewritten)


@pytest.mark.parametrize(
    ("extra", "names", "laws", "k0_01"),
    [
        ("", ["damper"], ["quadratic_damper"], "k1"),
        ("pivot_freeplay = 0.002\n", ["damper", "pivot_freeplay"], ["quadratic_damper", "freeplay"],
         "k2"),
        ("swivel_friction = { force = 800.0, regularization = 0.05 }\n",
         ["damper", "swivel_friction"], ["quadratic_damper", "coulomb"], "k1"),
        ("pivot_freeplay = 0.002\nswivel_friction = { force = 800.0, regularization = 0.05 }\n",
         ["damper", "pivot_freeplay", "swivel_friction"],
         ["quadratic_damper", "freeplay", "coulomb"], "k2"),
    ],
    ids=["plain", "freeplay", "friction", "both"],
)  # fmt: skip
def test_pivot_freeplay_and_swivel_friction_build_their_elements(extra, names, laws, k0_01):
    m = build(nose(extra=extra))
    assert [e.name for e in m.elements] == names
    assert [e.law for e in m.elements] == laws
    for e in m.elements:
        np.testing.assert_array_equal(e.output, TORQUE)  # torques about the pivot
    by_name = {e.name: e for e in m.elements}
    if "pivot_freeplay" in by_name:
        e = by_name["pivot_freeplay"]
        np.testing.assert_array_equal(e.input, EYE[1])  # on theta
        assert e.describe()["parameters"] == {"stiffness": K_T, "gap": 0.002}
        assert e.kinks == (0.002,)
    if "swivel_friction" in by_name:
        e = by_name["swivel_friction"]
        np.testing.assert_array_equal(e.input, EYE[0])  # on theta_dot
        assert e.describe()["parameters"] == {"force": 800.0, "regularization": 0.05}
    # k_t is in K0 exactly when there is no pivot_freeplay
    plain = nose_gear_model(**PAPER)
    assert m.stiffness[0, 1] == pytest.approx(paper_constants()[k0_01], rel=1e-15, abs=0)
    mask = np.ones((3, 3), dtype=bool)
    mask[0, 1] = False
    np.testing.assert_array_equal(m.stiffness[mask], plain.stiffness[mask])
    assert m.swept_damper == 0


def test_nose_gear_without_the_legacy_damper_sweeps_its_power_damper():
    text = nose(
        table(name="orifice", law="power_damper", input="theta_dot", coefficient=900.0,
              exponent=1.8),
        gap(),
        extra='swept_damper = "orifice"\n',
    ).replace("damper_coefficient = 2268.0\n", "")  # fmt: skip
    m = build(text)
    assert [e.name for e in m.elements] == ["orifice", "gap"]
    assert m.swept_damper == 0 and m.damper_coefficient == 900.0
    m2 = m.with_damper_coefficient(1800.0)
    assert m2.elements[0].describe()["parameters"] == {"coefficient": 1800.0, "exponent": 1.8}


def test_nose_gear_without_any_element_is_refused(tmp_path):
    path = write(tmp_path, NOSE_TOML.replace("damper_coefficient = 2268.0\n", ""))
    assert_one_error(run(path), path, "model.elements", "the model has no nonlinear element")


# --------------------------------------------------------------------------- legacy configs

LEGACY = sorted([*CONFIGS.glob("*.toml"), *CONFIGS.glob("*.yaml")])


@pytest.mark.parametrize("path", LEGACY, ids=[p.name for p in LEGACY])
def test_legacy_config_builds_one_quadratic_damper(path):
    text = path.read_text(encoding="utf-8")
    raw = (tomllib.loads(text) if path.suffix == ".toml" else yaml.safe_load(text))["model"]
    extras = ("elements", "pivot_freeplay", "swivel_friction")
    if "damper_coefficient" not in raw or any(raw.get(k) is not None for k in extras):
        pytest.skip("not a legacy single-damper config")
    _, m = load_model(path)
    assert len(m.elements) == 1
    (e,) = m.elements
    assert (e.name, e.law) == ("damper", "quadratic_damper")
    assert e.describe()["parameters"] == {"coefficient": raw["damper_coefficient"]}
    if raw["kind"] == "state-space":
        states = raw["states"]
        np.testing.assert_array_equal(
            e.input, np.eye(len(states))[states.index(raw["damper_state"])]
        )
        params = raw.get("parameters", {})
        column = [evaluate(v, params) if isinstance(v, str) else v for v in raw["damper_vector"]]
        np.testing.assert_array_equal(e.output, column)
    else:
        np.testing.assert_array_equal(e.input, EYE[0])
        np.testing.assert_array_equal(e.output, TORQUE)
    assert m.swept_damper == 0
    assert m.damper_coefficient == raw["damper_coefficient"]
    assert m.only_swept_damper


def test_shipped_nose_gear_configs_are_the_paper_model():
    _, toml_model = load_model(CONFIGS / "nose_gear.toml")
    _, yaml_model = load_model(CONFIGS / "nose_gear.yaml")
    _, matrices = load_model(CONFIGS / "nose_gear_state_space.toml")
    plain = nose_gear_model(**PAPER)
    assert_same_model(toml_model, yaml_model)
    assert_same_model(toml_model, plain)
    np.testing.assert_allclose(matrices.stiffness, plain.stiffness, rtol=1e-15)
    assert [e.describe() for e in matrices.elements] == [e.describe() for e in plain.elements]


# --------------------------------------------------------------------------- through the CLI


def test_element_config_runs_critical_speed(tmp_path):
    path = write(tmp_path, RICH_NOSE_TOML)
    result = run(path, "--json")
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    report = json.loads(result.stdout)
    assert report["model"] == "nose-gear"
    assert report["states"] == STATES
