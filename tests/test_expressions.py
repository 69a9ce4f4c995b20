"""Named parameters and expression entries of state-space models, and studies over them."""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shimmy_cli.cli import main as app
from shimmy_cli.expressions import ExpressionError, evaluate, names_in
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS

runner = CliRunner()

# The paper's gear as a state-space model whose entries are expressions of Eq. (37)-(41).
PARAMETRIC = """
[model]
kind = "state-space"
states = ["theta_dot", "theta", "y"]
mass = [["I", "C_t", 0.0], [0.0, 0.0, "lam"], [0.0, 1.0, 0.0]]
stiffness = [
  [0.0, "k_t + k_y * (L_m + L_n) * (1 + h / lam) * (L_m - h)", "-k_y * (L_m + L_n) * (1 + h / lam)"],
  [0.0, 0.0, 0.0],
  [-1.0, 0.0, 0.0],
]
stiffness_velocity = [[0.0, 0.0, 0.0], [0.0, "-L_m + lam + h", 1.0], [0.0, 0.0, 0.0]]
damper_state = "theta_dot"
damper_vector = [1.0, 0.0, 0.0]
damper_coefficient = 2268.0
output_state = "theta"

[model.parameters]
I = 189.0
C_t = 2268.0
k_t = 2.4741e6
k_y = 6861.4
lam = 10.24
L_m = 3.0
L_n = 5.75
h = 6.72
"""


def test_evaluate_and_names():
    assert evaluate("2 * a ** 2 - sqrt(b) / 4", {"a": 3.0, "b": 16.0}) == 17.0
    assert evaluate("-(1 + 2)", {}) == -3.0
    assert names_in("k_t + k2 * sqrt(x)") == {"k_t", "k2", "x"}


@pytest.mark.parametrize(
    "text",
    [
        "__import__('os')",
        "a.real",
        "(lambda: 1)()",
        "a if a else 1",
        "[1][0]",
        "1 +",
        "1 / 0",
        "'s'",
    ],
)
def test_only_arithmetic_is_allowed(text):
    with pytest.raises(ExpressionError):
        evaluate(text, {"a": 1.0})


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="ab0123456789+-*/()._ e", max_size=20))
def test_random_text_raises_only_expression_errors(text):
    with contextlib.suppress(ExpressionError):  # anything else escaping fails the test
        evaluate(text, {"a": 1.5, "b": -2.0})


def write(tmp_path, text: str, extra: str = "") -> str:
    path = tmp_path / "ss.toml"
    path.write_text(text + extra)
    return str(path)


def crossings(path: str) -> list[dict]:
    r = runner.invoke(app, ["critical-speed", path, "--json"])
    assert r.exit_code == 0, r.stderr
    return json.loads(r.stdout)["crossings"]


def test_parametric_state_space_equals_the_nose_gear(tmp_path):
    got = crossings(write(tmp_path, PARAMETRIC))
    want = crossings(str(CONFIGS / "nose_gear.toml"))
    np.testing.assert_allclose([c["V0"] for c in got], [c["V0"] for c in want], rtol=1e-12)
    np.testing.assert_allclose([c["gamma"] for c in got], [c["gamma"] for c in want], rtol=1e-10)


def test_study_over_a_named_parameter_equals_the_nose_gear_study(tmp_path):
    sweep = "\n[sweep]\nvelocity = [300.0]\n[sweep.parameters]\n"
    ss = write(tmp_path, PARAMETRIC, sweep + "k_t = [2.0e6, 3.0e6]\n")
    nose = tmp_path / "nose.toml"
    nose.write_text(
        (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
        + sweep
        + "pivot_stiffness = [2.0e6, 3.0e6]\n"
    )
    a = runner.invoke(app, ["critical-speed", ss, "--json"])
    b = runner.invoke(app, ["critical-speed", str(nose), "--json"])
    assert a.exit_code == 0 and b.exit_code == 0, (a.stderr, b.stderr)
    va = [r["V0"] for r in json.loads(a.stdout)["chart"]]
    vb = [r["V0"] for r in json.loads(b.stdout)["chart"]]
    np.testing.assert_allclose(va, vb, rtol=1e-12)


@pytest.mark.parametrize(
    "old, new, message",
    [
        ('"k_t + k_y', '"kt + k_y', "model.stiffness: entry [0][1]: 'kt + k_y"),
        ('"k_t + k_y', '"kt + k_y', "did you mean 'k_t'?"),
        ('"-L_m + lam + h"', '"-L_m + lam +"', "model.stiffness_velocity: entry [1][1]: '-L_m + lam +' is not an arithmetic expression"),
        ('"I"', '"I.real"', "only numbers, parameter names"),
        ("h = 6.72", 'h = "6.72"', "model.parameters.h: Input should be a valid number"),
    ],
)  # fmt: skip
def test_bad_expressions(tmp_path, old, new, message):
    assert old in PARAMETRIC
    r = runner.invoke(app, ["critical-speed", write(tmp_path, PARAMETRIC.replace(old, new, 1))])
    assert r.exit_code == 2, r.stderr
    assert message in r.stderr
