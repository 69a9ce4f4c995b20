"""Force laws of the nonlinear elements and their describing functions, against independent numbers.

Every reference here is computed in the test: slopes by central finite differences of the
force, describing functions by scipy's adaptive quadrature of

    N(S) = (1 / (pi S)) int_0^{2 pi} f(S cos t) cos t dt

(split at the kinks) or by closed forms written out below, not taken from the library.
"""

from __future__ import annotations

import math
import time
import warnings
from math import pi

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import IntegrationWarning, quad
from scipy.special import beta, ive

from shimmy_cli.errors import ModelError
from shimmy_cli.expressions import MAX_DEPTH, MAX_LENGTH, ExpressionError, Formula
from shimmy_cli.models.elements import LAWS, Element, describing_function_quadrature
from shimmy_cli.models.nose_gear import nose_gear_model
from shimmy_cli.models.system import ShimmyModel
from tests.conftest import PAPER, paper_constants

N_STATES = 3
E0 = np.eye(N_STATES)[0]


def element(law: str, constants: dict | None = None, **parameters) -> Element:
    return Element("e", law, parameters, E0, E0, constants or {})


# --------------------------------------------------------------------------- the examples
# (law, parameters, constants, kinks in |s|, a scale of s where the law changes character)
EXAMPLES = {
    "quadratic": ("quadratic_damper", {"coefficient": 2268.0}, {}, (), 1.0),
    "power-1.5": ("power_damper", {"coefficient": 1.3, "exponent": 1.5}, {}, (), 1.0),
    "power-1": ("power_damper", {"coefficient": 0.7, "exponent": 1.0}, {}, (), 1.0),
    "power-2.7": ("power_damper", {"coefficient": 4.0, "exponent": 2.7}, {}, (), 1.0),
    "power-0.5-reg": (
        "power_damper", {"coefficient": 0.8, "exponent": 0.5, "regularization": 0.05}, {},
        (0.05,), 0.05,
    ),
    "power-2.5-reg": (
        "power_damper", {"coefficient": 3.0, "exponent": 2.5, "regularization": 0.2}, {},
        (0.2,), 0.2,
    ),
    "coulomb": ("coulomb", {"force": 500.0, "regularization": 0.01}, {}, (), 0.01),
    "freeplay": ("freeplay", {"stiffness": 2.4741e6, "gap": 1e-3}, {}, (1e-3,), 1e-3),
    "freeplay-wide": ("freeplay", {"stiffness": 3.0, "gap": 0.4}, {}, (0.4,), 0.4),
    "cubic-hard": ("cubic", {"coefficient": 2.5}, {}, (), 1.0),
    "cubic-soft": ("cubic", {"coefficient": -0.3}, {}, (), 1.0),
    "saturation": ("saturation", {"force": 3.0, "stiffness": 40.0}, {}, (), 3.0 / 40.0),
    "expr-poly": (
        "expression", {"expression": "c * s * abs(s) + k3 * s**3"}, {"c": 1.5, "k3": 0.7}, (),
        1.0,
    ),
    "expr-tanh": ("expression", {"expression": "F * tanh(s / r)"}, {"F": 2.0, "r": 0.3}, (), 0.3),
    "expr-gauss": ("expression", {"expression": "s * exp(-s**2)"}, {}, (), 1.0),
    "expr-orifice": (
        "expression", {"expression": "C * sign(s) * abs(s)**1.5"}, {"C": 1.3}, (), 1.0,
    ),
    "expr-trig": (
        "expression", {"expression": "atan(s) + sinh(s) / 10 - sin(2 * s) / sqrt(5)"}, {}, (),
        1.0,
    ),
}  # fmt: skip

CLOSED_FORM = {"quadratic_damper", "power_damper", "freeplay", "cubic"}


def example(key: str) -> Element:
    law, parameters, constants, _, _ = EXAMPLES[key]
    return element(law, constants, **parameters)


# a grid of |s| / scale that stays clear of every kink (kinks sit at |s| = scale)
RELATIVE_POINTS = np.array([0.013, 0.21, 0.37, 0.8, 1.25, 1.9, 3.3, 11.0, 47.0])


def central_difference(e: Element, s: np.ndarray, scale: float) -> np.ndarray:
    h = 1e-4 * np.minimum(np.abs(s), scale)
    return (e.force(s + h) - e.force(s - h)) / (2 * h)


def check_slope(e: Element, scale: float) -> None:
    s = np.concatenate([RELATIVE_POINTS, -RELATIVE_POINTS]) * scale
    fd = central_difference(e, s, scale)
    slope = e.slope(s)
    # the natural size of a slope at s is max(|f'(s)|, |f(s) / s|)
    size = np.abs(slope) + np.abs(e.force(s) / s)
    bad = np.abs(fd - slope) > 1e-6 * size
    assert not bad.any(), (e.law, e.values, s[bad], fd[bad], slope[bad])


def reference_describing(e: Element, amplitude: float, kinks: tuple[float, ...]) -> float:
    """(1 / (pi S)) int_0^{2 pi} f(S cos t) cos t dt by scipy quad, split where S cos t meets
    a kink of the law or 0 (where |s|^p is not smooth)."""
    big_s = float(amplitude)
    points = {pi / 2, 3 * pi / 2}
    for k in kinks:
        if 0 < k < big_s:
            a = float(np.arccos(k / big_s))
            points |= {a, pi - a, pi + a, 2 * pi - a}

    def integrand(t: float) -> float:
        c = np.cos(t)
        return float(e.force(np.array(big_s * c))) * c

    peak = float(np.max(np.abs(e.force(big_s * np.cos(np.linspace(0, pi, 2001))))))
    with warnings.catch_warnings():
        warnings.simplefilter("error", IntegrationWarning)  # a doubtful reference fails
        value, _ = quad(
            integrand, 0.0, 2 * pi, points=sorted(points), epsabs=1e-15 * peak, epsrel=1e-13,
            limit=2000,
        )  # fmt: skip
    return value / (pi * big_s)


def check_describing(e: Element, amplitudes, kinks, rtol: float) -> None:
    for big_s in amplitudes:
        got = float(e.describing(np.array(big_s)))
        want = reference_describing(e, big_s, kinks)
        peak = float(np.max(np.abs(e.force(big_s * np.cos(np.linspace(0, pi, 2001))))))
        # N is relative to its own size; the absolute floor only matters where N = 0 exactly
        # (freeplay inside its gap) or N underflows far below the law's peak / S
        floor = 1e-14 * peak / big_s
        assert abs(got - want) <= rtol * abs(want) + floor, (e.law, e.values, big_s, got, want)


# --------------------------------------------------------------------------- slopes


@pytest.mark.parametrize("key", list(EXAMPLES))
def test_slope_is_the_derivative_of_the_force(key):
    check_slope(example(key), EXAMPLES[key][4])


def logs(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Log-uniform floats in [lo, hi]."""
    return st.floats(np.log(lo), np.log(hi)).map(lambda x: float(np.exp(x)))


# Hypothesis draws a law and its parameters: (law, parameters, constants, kinks, scale).
@st.composite
def laws(draw: st.DrawFn) -> tuple:
    name = draw(st.sampled_from([*LAWS, "power_damper_regularized", "expression_tanh"]))
    if name == "quadratic_damper":
        return name, {"coefficient": draw(logs(1e-3, 1e4))}, {}, (), 1.0
    if name == "power_damper":
        p = {"coefficient": draw(logs(1e-3, 1e4)), "exponent": draw(st.floats(1.0, 3.5))}
        return name, p, {}, (), 1.0
    if name == "power_damper_regularized":
        r = draw(logs(1e-4, 1.0))
        p = {"coefficient": draw(logs(1e-3, 1e4)), "exponent": draw(st.floats(0.1, 3.5))}
        return "power_damper", {**p, "regularization": r}, {}, (r,), r
    if name == "coulomb":
        r = draw(logs(1e-5, 1.0))
        return name, {"force": draw(logs(1e-2, 1e5)), "regularization": r}, {}, (), r
    if name == "freeplay":
        gap = draw(st.one_of(st.just(0.0), logs(1e-5, 1.0)))
        return name, {"stiffness": draw(logs(1.0, 1e7)), "gap": gap}, {}, (gap,), gap or 1.0
    if name == "cubic":
        k3 = draw(logs(1e-3, 1e3)) * draw(st.sampled_from([-1.0, 1.0]))
        return name, {"coefficient": k3}, {}, (), 1.0
    if name == "saturation":
        force, k = draw(logs(1e-2, 1e4)), draw(logs(1e-2, 1e6))
        return name, {"force": force, "stiffness": k}, {}, (), force / k
    if name == "expression_tanh":
        big_f, r = draw(logs(1e-2, 1e4)), draw(logs(1e-3, 10.0))
        return "expression", {"expression": "F * tanh(s / r)"}, {"F": big_f, "r": r}, (), r
    signs = st.sampled_from([-1.0, 0.0, 1.0])
    c, k3 = draw(logs(1e-3, 10.0)) * draw(signs), draw(logs(1e-3, 10.0)) * draw(signs)
    text = draw(st.sampled_from(["c * s * abs(s) + k3 * s**3", "c * s + k3 * s * exp(-s**2)"]))
    if c == 0 and k3 == 0:
        c = 1.0
    return "expression", {"expression": text}, {"c": c, "k3": k3}, (), 1.0


@settings(max_examples=300, deadline=None)
@given(laws())
def test_slope_is_the_derivative_of_the_force_for_any_parameters(spec):
    law, parameters, constants, _, scale = spec
    check_slope(element(law, constants, **parameters), scale)


def test_expression_slope_is_symbolic_and_exact():
    e = example("expr-poly")  # f = 1.5 s |s| + 0.7 s^3, f' = 3 |s| + 2.1 s^2
    s = np.linspace(-7.0, 7.0, 57)
    np.testing.assert_allclose(e.force(s), 1.5 * s * np.abs(s) + 0.7 * s**3, rtol=1e-15)
    np.testing.assert_allclose(e.slope(s), 3.0 * np.abs(s) + 2.1 * s**2, rtol=1e-15, atol=0)
    g = example("expr-gauss")  # f' = (1 - 2 s^2) exp(-s^2)
    np.testing.assert_allclose(g.slope(s), (1 - 2 * s**2) * np.exp(-(s**2)), rtol=1e-13)


# --------------------------------------------------------------------------- oddness


@settings(max_examples=200, deadline=None)
@given(laws(), st.lists(logs(1e-6, 1e3), min_size=1, max_size=8))
def test_every_law_is_odd(spec, magnitudes):
    law, parameters, constants, _, scale = spec
    e = element(law, constants, **parameters)
    s = np.array(magnitudes) * scale
    rtol = 1e-14 if e.law == "expression" else 0.0
    np.testing.assert_allclose(e.force(-s), -e.force(s), rtol=rtol, atol=0)
    np.testing.assert_allclose(e.slope(-s), e.slope(s), rtol=1e-14, atol=0)  # f' is even
    assert e.force(np.zeros(1))[0] == 0.0


@pytest.mark.parametrize("key", list(EXAMPLES))
def test_every_example_is_odd(key):
    e = example(key)
    s = np.geomspace(1e-8, 1e4, 97) * EXAMPLES[key][4]
    # exact for the catalogue; an expression's numpy power may round -s and s differently
    rtol = 1e-14 if e.law == "expression" else 0.0
    np.testing.assert_allclose(e.force(-s), -e.force(s), rtol=rtol, atol=0)


@pytest.mark.parametrize(
    "text", ["s**2", "s + 1", "abs(s)", "cos(s)", "exp(s)", "s**2 + s", "s / abs(s)", "1 / s"]
)
def test_expression_that_is_not_odd_is_refused(text):
    with pytest.raises(ModelError) as info:
        element("expression", expression=text)
    message = str(info.value)
    assert "not an odd law" in message or "f(0)" in message, message
    assert info.value.key == "elements.e.expression"


# LIBRARY BUG: Element._check_odd adds f(s) + f(-s) outside np.errstate, so a valid odd
# expression that overflows somewhere in |s| <= 1e6 (sinh(s), s * exp(s**2)...) leaks
# "RuntimeWarning: invalid value encountered in add" (elements.py, `bad = both & ...`);
# `shimmy critical-speed` prints it on stderr for a config that is fine.
@pytest.mark.parametrize("text", ["sinh(s) / 1000", "s * exp(s**2)"])
def test_odd_expression_that_overflows_builds_without_warnings(text):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        e = element("expression", expression=text)
    assert e.slope_at_rest == pytest.approx(1e-3 if "sinh" in text else 1.0)


@pytest.mark.parametrize(
    ("text", "name"), [("q * s", "q"), ("k3 * s**3", "k3"), ("s * exp(-x)", "x"), ("S", "S")]
)
def test_expression_naming_unknown_names_is_refused(text, name):
    with pytest.raises(ModelError, match=f"uses {name!r}") as info:
        element("expression", {"c": 1.0}, expression=text)
    assert info.value.key == "elements.e.expression"


@pytest.mark.parametrize(
    "text", ["__import__('os')", "s.real", "s if s else 0", "[s][0]", "s +", "'s'", "max(s, 1)"]
)
def test_expression_that_is_not_arithmetic_is_refused(text):
    with pytest.raises(ModelError) as info:
        element("expression", expression=text)
    assert info.value.key == "elements.e.expression"


BOUNDS = {
    "minus-5000": "-" * 5000 + "s",
    "plus-3000": "+".join(["s"] * 3000),
    "minus-at-length-limit": "-" * (MAX_LENGTH - 1) + "s",
    "plus-at-length-limit": "+".join(["s"] * (MAX_LENGTH // 2)),
    "nested-tanh": "tanh(" * 300 + "s" + ")" * 300,
    "power-tower": "s" + "**s" * 600,
    "parentheses": "(" * 900 + "s" + ")" * 900,
    "depth-just-over": "-" * MAX_DEPTH + "s",
}


@pytest.mark.parametrize("text", ["s**3**3**3", "s**101", "abs(s)**-101 * s", "s**p"])
def test_a_power_of_the_input_past_the_power_laws_bound_is_refused(text):
    # s**3**3**3 (s to 7.6e12) had passed, and every method then called the gear diverged
    with pytest.raises(ExpressionError, match=r"a power of 's' to .*; its size may be at most 100"):
        Formula(text, "s", {"p": 150.0})
    from shimmy_cli.expressions import MAX_EXPONENT
    from shimmy_cli.io.config import ElementParameters
    from shimmy_cli.io.schema import ValidationError

    past = math.nextafter(MAX_EXPONENT, math.inf)  # the power law's bound is the same
    power = {"name": "e", "law": "power_damper", "input": "theta", "coefficient": 1.0}
    ElementParameters.model_validate({**power, "exponent": MAX_EXPONENT})
    with pytest.raises(ValidationError):
        ElementParameters.model_validate({**power, "exponent": past})
    Formula(f"s * abs(s)**{MAX_EXPONENT!r}", "s", {})
    with pytest.raises(ExpressionError):
        Formula(f"s * abs(s)**{past!r}", "s", {})
    law = Formula("s * abs(s)**99 + 2**200 * s", "s", {})  # within the bound; a big constant
    assert law(np.array([1.0]))[0] == 1.0 + 2.0**200


def test_a_parameter_named_as_the_law_input_is_refused_not_shadowed():
    # 'c * s * abs(s)' beside a parameter s = 100: which s was meant cannot be told
    with pytest.raises(ExpressionError, match="'s', which is both the law's input and a parameter"):
        Formula("c * s * abs(s)", "s", {"c": 2.0, "s": 100.0})
    assert Formula("c * abs(x)", "x", {"c": 2.0, "s": 100.0})(np.array([-3.0])) == 6.0


@pytest.mark.parametrize("text", list(BOUNDS.values()), ids=list(BOUNDS))
def test_expression_bounds_are_quick_errors(text):
    start = time.perf_counter()
    with pytest.raises(ExpressionError):
        Formula(text, "s", {})
    with pytest.raises(ModelError) as info:
        element("expression", expression=text)
    # bounded time, not speed: these are refused in milliseconds, and a limit of 0.5 s failed
    # once on a loaded CI machine (0.52 s)
    assert time.perf_counter() - start < 5.0
    assert info.value.key == "elements.e.expression"
    assert len(str(info.value)) < 300  # the text is shortened in the message


def test_expression_within_the_bounds_builds_quickly():
    # deep, long and with a derivative that repeats subtrees: still fast
    text = "tanh(" * 18 + "s * (1 + s * s / 7) / (1 + abs(s))" + ")" * 18
    start = time.perf_counter()
    e = element("expression", expression=text)
    e.describing(np.geomspace(1e-3, 1e3, 200))
    check_slope(e, 1.0)
    assert time.perf_counter() - start < 5.0  # 0.1 s; an exponential derivative takes far more


# --------------------------------------------------------------------------- describing functions


def amplitudes_for(key: str) -> list[float]:
    scale = EXAMPLES[key][4]
    relative = [0.03, 0.5, 1.01, 1.1, 1.7, 4.0, 30.0, 300.0]
    if key == "expr-gauss":  # a law that fades at large |s|: see test_localized_law_...
        relative = relative[:-1]
    return [scale * r for r in relative]


@pytest.mark.parametrize("key", list(EXAMPLES))
def test_describing_function_against_quadrature(key):
    law, parameters, _, kinks, _ = EXAMPLES[key]
    e = example(key)
    closed = law in CLOSED_FORM and "regularization" not in parameters
    check_describing(e, amplitudes_for(key), kinks, rtol=1e-10 if closed else 1e-9)


def test_localized_law_describing_function_closed_form():
    """f = s exp(-s^2): N(S) = exp(-b) (I0(b) - I1(b)), b = S^2 / 2 (int cos^2 exp(-a cos^2))."""
    e = example("expr-gauss")
    big_s = np.array([0.03, 0.5, 1.0, 2.0, 4.0, 10.0, 30.0])
    b = big_s**2 / 2
    np.testing.assert_allclose(e.describing(big_s), ive(0, b) - ive(1, b), rtol=1e-12)


# LIBRARY BUG (accuracy): the fixed ~150-node tanh-sinh rule of
# describing_function_quadrature under-resolves a law that lives at |s| << S (its integrand
# is a spike of width ~ 1 / S at theta = pi / 2). For f = s exp(-s^2) the relative error of
# N is 6.6e-10 at S = 100, 6.4e-8 at S = 300 and 1.3e-6 at S = 1000 (scipy quad and the
# Bessel closed form agree with each other to 1e-11). Stribeck-like laws,
# F tanh(s / r) + G s exp(-(s / v)^2), hit this at S >> v.
@pytest.mark.parametrize("big_s", [300.0, 1000.0])
def test_localized_law_describing_function_at_large_amplitude(big_s):
    e = example("expr-gauss")
    b = big_s**2 / 2
    exact = ive(0, b) - ive(1, b)  # cancellation costs ~ 2 b eps: 1e-11 at S = 1000
    assert reference_describing(e, big_s, ()) == pytest.approx(exact, rel=1e-10, abs=0)
    assert float(e.describing(np.array(big_s))) == pytest.approx(exact, rel=1e-9, abs=0)


@settings(max_examples=60, deadline=None)
@given(laws(), st.sampled_from([0.02, 0.6, 1.3, 2.0, 9.0, 70.0]))
def test_describing_function_against_quadrature_for_any_parameters(spec, relative):
    law, parameters, constants, kinks, scale = spec
    e = element(law, constants, **parameters)
    closed = law in CLOSED_FORM and "regularization" not in parameters
    check_describing(e, [relative * scale], kinks, rtol=1e-10 if closed else 1e-9)


def freeplay_reference(gap: float, big_s: np.ndarray) -> np.ndarray:
    """The dead zone's N / k written as (w - sin w) / pi with w = 2 acos(gap / S), evaluated
    without cancellation (a series for small w) so it stays accurate right above the gap."""
    big_s = np.asarray(big_s, dtype=float)
    out = np.zeros_like(big_s)
    above = big_s > gap
    # acos(r) = 2 asin(sqrt((1 - r) / 2)), 1 - r = (S - gap) / S
    w = 4.0 * np.arcsin(np.sqrt((big_s[above] - gap) / big_s[above] / 2.0))
    series = np.zeros_like(w)
    term = w**3 / 6.0
    for n in range(1, 30):  # w - sin w = sum_{n>=1} (-1)^(n+1) w^(2n+1) / (2n+1)!
        series += term
        term = -term * w * w / ((2 * n + 2) * (2 * n + 3))
    out[above] = np.where(w < 0.5, series, w - np.sin(w)) / pi
    return out


def power_reference(p: float, big_s: np.ndarray) -> np.ndarray:
    """N of sgn(s) |s|^p: (4 / pi) S^(p-1) int_0^{pi/2} cos^(p+1) = (2 / pi) B((p + 2) / 2, 1/2) S^(p-1)."""
    return (2.0 / pi) * beta((p + 2) / 2, 0.5) * np.asarray(big_s) ** (p - 1)


AMPLITUDES = np.geomspace(1e-3, 1e3, 37)


@pytest.mark.parametrize("p", [0.1, 0.3, 0.5, 0.9, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0])
def test_quadrature_matches_the_power_law_closed_form(p):
    n = describing_function_quadrature(lambda s: np.sign(s) * np.abs(s) ** p, AMPLITUDES)
    np.testing.assert_allclose(n, power_reference(p, AMPLITUDES), rtol=1e-10)


@pytest.mark.parametrize(
    ("force", "closed"),
    [
        (lambda s: s * np.abs(s), lambda S: 8.0 / (3.0 * pi) * S),
        (lambda s: s**3, lambda S: 0.75 * S**2),
        (lambda s: s, lambda S: np.ones_like(S)),
        (lambda s: np.sign(s), lambda S: 4.0 / (pi * S)),
        (lambda s: s**5, lambda S: 0.625 * S**4),  # (4/pi) int cos^6 = 5/8
    ],
    ids=["quadratic", "cubic", "linear", "relay", "quintic"],
)
def test_quadrature_matches_closed_forms(force, closed):
    n = describing_function_quadrature(force, AMPLITUDES)
    np.testing.assert_allclose(n, closed(AMPLITUDES), rtol=1e-10)


@pytest.mark.parametrize("gap", [1e-4, 0.01, 0.3, 1.0, 7.0])
def test_quadrature_matches_the_freeplay_closed_form(gap):
    big_s = gap * np.concatenate([[0.2, 0.999, 1.0], 1 + np.geomspace(1e-3, 1e4, 40)])
    dead = lambda s: np.where(np.abs(s) > gap, s - gap * np.sign(s), 0.0)  # noqa: E731
    n = describing_function_quadrature(dead, big_s, (gap,))
    np.testing.assert_allclose(n, freeplay_reference(gap, big_s), rtol=1e-10, atol=1e-300)


def test_quadrature_keeps_the_shape_of_the_amplitudes():
    big_s = np.geomspace(0.1, 10.0, 6).reshape(2, 3)
    n = describing_function_quadrature(lambda s: s**3, big_s)
    assert n.shape == (2, 3)
    np.testing.assert_allclose(n, 0.75 * big_s**2, rtol=1e-12)


@pytest.mark.parametrize("gap", [1e-3, 0.4, 5.0])
def test_freeplay_closed_form_against_a_stable_reference(gap):
    e = element("freeplay", stiffness=3.0, gap=gap)
    big_s = gap * (1 + np.geomspace(1e-3, 1e5, 60))
    np.testing.assert_allclose(
        e.describing(big_s), 3.0 * freeplay_reference(gap, big_s), rtol=1e-10
    )
    # right above the gap, where N ~ (S - gap)^(3/2) is tiny, the closed form
    # 1 - (2/pi)(asin r + r sqrt(1 - r^2)) loses relative digits (sqrt(1 - r * r) cancels,
    # about 3e-13 k absolute; slightly negative N at S = gap (1 + 1e-12)): bound it absolutely
    near = gap * (1 + np.geomspace(1e-12, 1e-3, 30))
    np.testing.assert_allclose(
        e.describing(near), 3.0 * freeplay_reference(gap, near), rtol=0, atol=3.0 * 1e-12
    )


def test_describing_function_accepts_arrays():
    for key in EXAMPLES:
        e = example(key)
        big_s = np.array([[0.3, 1.7], [4.0, 11.0]]) * EXAMPLES[key][4]
        n = e.describing(big_s)
        assert n.shape == (2, 2)
        for index in np.ndindex(2, 2):
            assert n[index] == pytest.approx(float(e.describing(big_s[index])), rel=1e-14, abs=0)


# --------------------------------------------------------------------------- limits


@pytest.mark.parametrize(("force", "regularization"), [(500.0, 0.01), (2.0, 3.0), (1e-2, 1e-5)])
def test_coulomb_tends_to_the_relay_with_a_quadratic_error(force, regularization):
    """N(S) = (4 F / (pi S)) (1 - (pi^2 / 24) (s_reg / S)^2 + ...): int_0^inf v (1 - tanh v) dv
    = pi^2 / 24 is the tanh's deficit near the switch."""
    e = element("coulomb", force=force, regularization=regularization)
    ratios = 10.0 ** -np.arange(1, 6)  # s_reg / S over five decades
    big_s = regularization / ratios
    relay = 4.0 * force / (pi * big_s)
    error = 1.0 - e.describing(big_s) / relay
    assert np.all(error > 0)
    # the error falls by 100 per decade of s_reg / S (from s_reg / S = 1e-2 on)...
    np.testing.assert_allclose(error[2:] / error[1:-1], 1e-2, rtol=2e-3)
    assert 0.98e-2 < error[1] / error[0] < 1e-2  # the (s_reg / S)^4 term still shows at 0.1
    # ...and its constant is pi^2 / 24
    np.testing.assert_allclose(error[1:4] / ratios[1:4] ** 2, pi**2 / 24, rtol=2e-4)


def test_freeplay_is_dead_inside_the_gap_and_linear_far_outside():
    k, gap = 2.4741e6, 1e-3
    e = element("freeplay", stiffness=k, gap=gap)
    inside = gap * np.array([1e-6, 0.3, 0.9, 0.999999, 1.0])
    assert np.all(e.describing(inside) == 0.0)
    assert np.all(e.force(inside) == 0.0) and np.all(e.force(-inside) == 0.0)
    r = 10.0 ** -np.arange(2, 7)  # gap / S
    deficit = 1.0 - e.describing(gap / r) / k
    # 1 - N / k = (4 / pi) r - (2 / (3 pi)) r^3 + ...
    np.testing.assert_allclose(deficit / r, 4.0 / pi, rtol=1e-4)
    assert float(e.describing(np.array(1e9 * gap))) == pytest.approx(k, rel=1e-8, abs=0)


def test_freeplay_without_a_gap_is_the_linear_spring():
    e = element("freeplay", stiffness=5.0, gap=0.0)
    s = np.linspace(-3.0, 3.0, 31)
    np.testing.assert_array_equal(e.force(s), 5.0 * s)
    np.testing.assert_allclose(e.describing(np.geomspace(1e-3, 1e3, 13)), 5.0, rtol=1e-15)
    assert e.degree == 1.0


# LIBRARY BUG: freeplay's slope is (|s| > gap), which at gap = 0 and s = 0 gives 0 instead
# of 1, so a freeplay element with gap 0 (the plain spring k s, degree 1) has f'(0) = 0 and
# drops out of the linearization at rest. The config accepts gap = 0 (and pivot_freeplay = 0).
def test_freeplay_without_a_gap_has_the_spring_slope_at_rest():
    e = element("freeplay", stiffness=5.0, gap=0.0)
    assert e.slope_at_rest == 5.0  # fails: 0.0


def test_saturation_is_the_linear_spring_at_small_amplitude():
    force, k = 3.0, 40.0
    e = element("saturation", force=force, stiffness=k)
    x = 10.0 ** -np.arange(1, 5)  # k S / F
    big_s = x * force / k
    deficit = 1.0 - e.describing(big_s) / k
    # tanh x = x - x^3 / 3 + ...: 1 - N / k = x^2 / 4 + ...
    np.testing.assert_allclose(deficit[:3] / x[:3] ** 2, 0.25, rtol=3e-2)
    np.testing.assert_allclose(e.describing(np.array([1e-9, 1e-12])), k, rtol=1e-12)
    # and the relay 4 F / (pi S) at large amplitude
    far = np.array([1e4, 1e6]) * force / k
    np.testing.assert_allclose(e.describing(far), 4 * force / (pi * far), rtol=1e-3)


def test_power_damper_of_exponent_two_is_the_quadratic_damper():
    s = np.concatenate([-np.geomspace(1e-4, 1e4, 41), [0.0], np.geomspace(1e-4, 1e4, 41)])
    power = element("power_damper", coefficient=2268.0, exponent=2.0)
    quadratic = element("quadratic_damper", coefficient=2268.0)
    np.testing.assert_array_equal(power.force(s), quadratic.force(s))
    np.testing.assert_array_equal(power.slope(s), quadratic.slope(s))
    assert power.slope_at_rest == quadratic.slope_at_rest == 0.0
    assert power.degree == quadratic.degree == 2.0
    big_s = np.geomspace(1e-4, 1e4, 41)
    # (2 / sqrt(pi)) Gamma(2) / Gamma(5 / 2) and 8 / (3 pi) differ in the last bit at most
    np.testing.assert_allclose(power.describing(big_s), quadratic.describing(big_s), rtol=1e-15)


@pytest.mark.parametrize("regularization", [None, 0.01])
def test_power_damper_of_exponent_one_is_linear(regularization):
    e = element("power_damper", coefficient=0.7, exponent=1.0, regularization=regularization)
    s = np.linspace(-5.0, 5.0, 41)
    np.testing.assert_allclose(e.force(s), 0.7 * s, rtol=1e-15, atol=0)
    np.testing.assert_allclose(e.slope(s), 0.7, rtol=1e-15)
    assert e.slope_at_rest == pytest.approx(0.7, rel=1e-15, abs=0)
    np.testing.assert_allclose(e.describing(np.geomspace(1e-4, 1e4, 17)), 0.7, rtol=1e-13)


def test_regularized_power_damper_is_linear_below_its_regularization():
    c, p, r = 0.8, 0.5, 0.05
    e = element("power_damper", coefficient=c, exponent=p, regularization=r)
    s = np.linspace(-r, r, 21)
    np.testing.assert_allclose(e.force(s), c * s * r ** (p - 1), rtol=1e-14)
    big = np.array([0.07, 0.5, 3.0])
    np.testing.assert_allclose(e.force(big), c * big**p, rtol=1e-14)
    # continuous at the kink
    assert float(e.force(np.array(r * (1 + 1e-12)))) == pytest.approx(c * r**p, rel=1e-10, abs=0)
    # for S >> s_reg it is the unregularized law
    assert float(e.describing(np.array(1e4 * r))) == pytest.approx(
        c * power_reference(p, 1e4 * r), rel=1e-5, abs=0
    )


@pytest.mark.parametrize(
    ("key", "twin"),
    [
        ("expr-orifice", ("power_damper", {"coefficient": 1.3, "exponent": 1.5})),
        ("expr-tanh", ("coulomb", {"force": 2.0, "regularization": 0.3})),
    ],
)
def test_expression_laws_match_the_catalogue(key, twin):
    e, other = example(key), element(twin[0], **twin[1])
    s = np.linspace(-4.0, 4.0, 81)
    np.testing.assert_allclose(e.force(s), other.force(s), rtol=1e-14)
    np.testing.assert_allclose(e.slope(s), other.slope(s), rtol=1e-13)
    big_s = np.geomspace(1e-2, 1e2, 17)
    np.testing.assert_allclose(e.describing(big_s), other.describing(big_s), rtol=1e-12)


@pytest.mark.parametrize(
    ("law", "parameters", "degree"),
    [
        ("quadratic_damper", {"coefficient": 3.0}, 2.0),
        ("cubic", {"coefficient": -2.0}, 3.0),
        ("power_damper", {"coefficient": 1.0, "exponent": 1.7}, 1.7),
        ("freeplay", {"stiffness": 4.0, "gap": 0.0}, 1.0),
        ("freeplay", {"stiffness": 4.0, "gap": 0.1}, None),
        ("power_damper", {"coefficient": 1.0, "exponent": 1.7, "regularization": 0.1}, None),
        ("coulomb", {"force": 1.0, "regularization": 0.1}, None),
        ("saturation", {"force": 1.0, "stiffness": 2.0}, None),
    ],
)
def test_degree_is_the_homogeneity(law, parameters, degree):
    e = element(law, **parameters)
    assert e.degree == degree
    if degree is not None:
        s, big_s = np.linspace(-3.0, 3.0, 13), np.array([0.2, 1.0, 6.0])
        for a in (0.1, 7.0):
            np.testing.assert_allclose(e.force(a * s), a**degree * e.force(s), rtol=1e-13)
            np.testing.assert_allclose(
                e.describing(a * big_s), a ** (degree - 1) * e.describing(big_s), rtol=1e-13
            )


# --------------------------------------------------------------------------- slope at rest


@pytest.mark.parametrize(
    ("law", "parameters", "slope"),
    [
        ("quadratic_damper", {"coefficient": 2268.0}, 0.0),
        ("saturation", {"force": 3.0, "stiffness": 40.0}, 40.0),
        ("saturation", {"force": 7.0, "stiffness": 3.0}, 3.0),
        ("coulomb", {"force": 500.0, "regularization": 0.01}, 500.0 / 0.01),
        ("freeplay", {"stiffness": 2.4741e6, "gap": 1e-3}, 0.0),
        ("power_damper", {"coefficient": 0.7, "exponent": 1.0}, 0.7),
        ("power_damper", {"coefficient": 0.7, "exponent": 1.5}, 0.0),
        ("power_damper", {"coefficient": 0.8, "exponent": 0.5, "regularization": 0.04}, 4.0),
        ("cubic", {"coefficient": 5.0}, 0.0),
    ],
)
def test_slope_at_rest(law, parameters, slope):
    e = element(law, **parameters)
    assert e.slope_at_rest == pytest.approx(slope, rel=1e-15, abs=0)


def test_expression_slope_at_rest():
    assert (
        element("expression", {"F": 2.0, "r": 0.5}, expression="F * tanh(s / r)").slope_at_rest
        == 4.0
    )
    assert element("expression", expression="s * abs(s)").slope_at_rest == 0.0
    assert element("expression", expression="sin(3 * s)").slope_at_rest == 3.0


@pytest.mark.parametrize("exponent", [0.3, 0.5, 0.99])
def test_sublinear_power_damper_needs_a_regularization(exponent):
    with pytest.raises(ModelError, match="regularization") as info:
        element("power_damper", coefficient=1.0, exponent=exponent)
    assert info.value.key == "elements.e"
    element("power_damper", coefficient=1.0, exponent=exponent, regularization=1e-3)  # builds


def test_expression_with_an_infinite_slope_at_rest_is_refused():
    with pytest.raises(ModelError, match="slope at s = 0 is not finite"):
        element("expression", expression="sign(s) * sqrt(abs(s))")


@pytest.mark.parametrize(
    ("text", "jump"),
    [
        ("200.0*sign(s)", 200.0),
        ("s + 0.5*sign(s)", 0.5),
        ("sign(s)*(1 + s**2)", 1.0),
        # 0 only where s**3 underflows, or exp(s) - 1 rounds to 0: read at every scale
        ("200*sign(s**3)", 200.0),
        ("200*sign(exp(s) - 1)", 200.0),
        ("200*sign(atan(s)**3)", 200.0),
        ("1e-30*sign(s)", 1e-30),
    ],
)
def test_expression_that_jumps_at_rest_is_refused(text, jump):
    # its slope is 0 on both sides of the jump: rest would be read as frictionless, and
    # harmonic balance and shooting called the bounded gear diverged
    with pytest.raises(ModelError, match="jumps at s = 0") as info:
        element("expression", expression=text)
    assert info.value.key == "elements.e.expression"
    assert f"f(0+) = {jump:.6g})" in str(info.value)


@pytest.mark.parametrize(
    "text",
    [
        "200.0*tanh(s/1e-9)",
        "200.0*tanh(s/1e-20)",  # steep, but its slope at rest, 2e22, explains it
        "sign(s)*s**2",
        "1e120*s",
        "s + 1e-150*sign(s)",  # a jump of 1e-150: rounding beside s
        "2474100.0*(s - (abs(s + 0.0005) - abs(s - 0.0005))/2)",  # rounding in the gap
    ],
)
def test_steep_or_flat_expression_at_rest_is_accepted(text):
    assert np.isfinite(element("expression", expression=text).slope_at_rest)


# --------------------------------------------------------------------------- in a model

RNG = np.random.default_rng(20240601)
MASS = np.eye(3) + 0.1 * RNG.standard_normal((3, 3))
K0 = RNG.standard_normal((3, 3))
K1 = RNG.standard_normal((3, 3))
STATES = ("a", "b", "c")


def model_with(*elements: Element) -> ShimmyModel:
    return ShimmyModel(MASS, K0, K1, elements, STATES, output_state=1)


def test_saturation_shifts_the_linear_stiffness_by_k_d_c():
    c, d = np.array([0.3, -1.2, 0.5]), np.array([1.5, 0.0, -0.25])
    k = 40.0
    sat = Element("sat", "saturation", {"force": 3.0, "stiffness": k}, c, d)
    m = model_with(sat)
    np.testing.assert_allclose(m.linear_stiffness, K0 + k * np.outer(d, c), rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(m.stiffness, K0)  # K0 itself is untouched
    for v in (0.0, 2.5):
        np.testing.assert_allclose(
            m.stiffness_at(v), K0 + v * K1 + k * np.outer(d, c), rtol=1e-14, atol=1e-14
        )
        np.testing.assert_allclose(
            m.state_matrix(v),
            -np.linalg.solve(MASS, K0 + v * K1 + k * np.outer(d, c)),
            rtol=1e-12,
            atol=1e-12,
        )


ROWS = {
    "c1": np.array([1.0, 0.0, 0.0]),
    "c2": np.array([0.0, 1.0, -1.0]),  # a relative displacement
    "c3": np.array([0.2, 0.0, 0.7]),
    "d1": np.array([1.0, 0.5, 0.0]),
    "d2": np.array([0.0, -1.0, 1.0]),
    "d3": np.array([0.3, 0.0, -2.0]),
}


def mixed_elements() -> tuple[Element, ...]:
    r = ROWS
    return (
        Element("sat", "saturation", {"force": 3.0, "stiffness": 40.0}, r["c3"], r["d1"]),
        Element("fric", "coulomb", {"force": 2.0, "regularization": 0.05}, r["c1"], r["d2"]),
        Element("damp", "quadratic_damper", {"coefficient": 1.7}, r["c1"], r["d1"]),
        Element("hard", "cubic", {"coefficient": -0.4}, r["c2"], r["d3"]),
        Element("gap", "freeplay", {"stiffness": 9.0, "gap": 0.2}, r["c2"], r["d2"]),
        Element("pow", "power_damper", {"coefficient": 0.6, "exponent": 1.5}, r["c3"], r["d3"]),
        Element(
            "expr", "expression", {"expression": "c * s * abs(s) + k3 * s**3"}, r["c3"], r["d2"],
            {"c": 0.5, "k3": 0.25},
        ),
    )  # fmt: skip


def test_linear_stiffness_sums_the_slopes_at_rest():
    m = model_with(*mixed_elements())
    r = ROWS
    # f'(0): saturation k = 40, coulomb F / s_reg = 40, the others 0
    want = K0 + 40.0 * np.outer(r["d1"], r["c3"]) + (2.0 / 0.05) * np.outer(r["d2"], r["c1"])
    np.testing.assert_allclose(m.linear_stiffness, want, rtol=1e-14, atol=1e-13)


def test_element_forces_is_the_hand_written_sum():
    m = model_with(*mixed_elements())
    r = ROWS
    x = RNG.standard_normal((3, 5, 4))

    def s(c):
        return np.einsum("i,i...->...", c, x)

    def dead(v):
        return np.where(v > 0.2, v - 0.2, np.where(v < -0.2, v + 0.2, 0.0))

    parts = [
        (r["d1"], 3.0 * np.tanh(40.0 * s(r["c3"]) / 3.0)),
        (r["d2"], 2.0 * np.tanh(s(r["c1"]) / 0.05)),
        (r["d1"], 1.7 * s(r["c1"]) * np.abs(s(r["c1"]))),
        (r["d3"], -0.4 * s(r["c2"]) ** 3),
        (r["d2"], 9.0 * dead(s(r["c2"]))),
        (r["d3"], 0.6 * np.sign(s(r["c3"])) * np.abs(s(r["c3"])) ** 1.5),
        (r["d2"], 0.5 * s(r["c3"]) * np.abs(s(r["c3"])) + 0.25 * s(r["c3"]) ** 3),
    ]
    want = sum(d[:, None, None] * f[None] for d, f in parts)
    np.testing.assert_allclose(m.element_forces(x), want, rtol=1e-13, atol=1e-13)
    # one state vector, too
    np.testing.assert_allclose(m.element_forces(x[:, 2, 3]), want[:, 2, 3], rtol=1e-13, atol=1e-13)
    # and the directions B of x' = A x + sum_j B_j unit_j(c_j . x)
    b = m.element_directions
    u = np.stack([e.unit_force(s(e.input)) for e in m.elements])
    np.testing.assert_allclose(
        np.einsum("ji,j...->i...", b, u), -np.linalg.solve(MASS, want.reshape(3, -1)).reshape(want.shape),
        rtol=1e-11, atol=1e-11,
    )  # fmt: skip


# --------------------------------------------------------------------------- the nose gear

K_T = PAPER["pivot_stiffness"]


def theta_states(thetas) -> np.ndarray:
    """States (theta_dot, theta, y) with the given theta, other entries of similar size."""
    thetas = np.asarray(thetas, dtype=float)
    rng = np.random.default_rng(7)
    return np.stack(
        [3.0 * rng.standard_normal(thetas.size), thetas, 0.2 * rng.standard_normal(thetas.size)]
    )


def test_nose_gear_with_tiny_freeplay_is_the_plain_gear_away_from_the_gap():
    gap = 1e-12
    plain = nose_gear_model(**PAPER)
    loose = nose_gear_model(**PAPER, pivot_freeplay=gap)
    assert [e.name for e in loose.elements] == ["damper", "pivot_freeplay"]
    np.testing.assert_allclose(loose.stiffness[0, 1], paper_constants()["k2"], rtol=1e-15)
    thetas = np.concatenate([-np.geomspace(1e-6, 0.5, 20), np.geomspace(1e-6, 0.5, 20)])
    x = theta_states(thetas)
    lhs = loose.element_forces(x) + loose.stiffness @ x
    rhs = plain.element_forces(x) + plain.stiffness @ x
    # the whole difference is the band's offset k_t gap sgn(theta) in the torque equation
    shift = np.zeros_like(x)
    shift[0] = -K_T * gap * np.sign(thetas)
    scale = np.abs(rhs).max(axis=0) + K_T * np.abs(thetas)
    assert np.all(np.abs(lhs - rhs - shift) <= 1e-14 * scale)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-5, atol=1e-9 * scale.max())


def test_nose_gear_with_zero_freeplay_has_the_plain_forces():
    plain = nose_gear_model(**PAPER)
    tight = nose_gear_model(**PAPER, pivot_freeplay=0.0)
    x = theta_states(np.concatenate([np.linspace(-0.5, 0.5, 21), [0.0]]))
    np.testing.assert_allclose(
        tight.element_forces(x) + tight.stiffness @ x,
        plain.element_forces(x) + plain.stiffness @ x,
        rtol=1e-12,
        atol=1e-9,
    )


# LIBRARY BUG (same cause as test_freeplay_without_a_gap_has_the_spring_slope_at_rest):
# nose_gear_model(pivot_freeplay=0.0) takes k_t out of K0 and the gap-0 freeplay element
# reports f'(0) = 0, so the linearization at rest loses the pivot spring: K(V)[0, 1] is
# k_2 = -369904.5 instead of k_1 = 2104195.5, and `critical-speed` finds only the
# restabilizing crossing near 6178 in/s instead of the paper's V0 = 196.26 in/s.
def test_nose_gear_with_zero_freeplay_has_the_plain_linearization():
    plain = nose_gear_model(**PAPER)
    tight = nose_gear_model(**PAPER, pivot_freeplay=0.0)
    np.testing.assert_allclose(tight.linear_stiffness, plain.linear_stiffness, rtol=1e-14)


def test_nose_gear_swivel_friction_is_a_coulomb_torque_on_the_rate():
    m = nose_gear_model(**PAPER, swivel_friction={"force": 500.0, "regularization": 0.01})
    plain = nose_gear_model(**PAPER)
    names = [e.name for e in m.elements]
    assert names == ["damper", "swivel_friction"]
    friction = m.elements[1]
    assert friction.law == "coulomb" and friction.gain == 500.0
    np.testing.assert_array_equal(friction.input, [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(friction.output, [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(m.stiffness, plain.stiffness)
    # at rest the friction is a viscous pivot damper F / s_reg on theta_dot
    want = plain.linear_stiffness.copy()
    want[0, 0] += 500.0 / 0.01
    np.testing.assert_allclose(m.linear_stiffness, want, rtol=1e-15)
    x = theta_states(np.linspace(-0.1, 0.1, 9))
    extra = m.element_forces(x) - plain.element_forces(x)
    np.testing.assert_allclose(extra[0], 500.0 * np.tanh(x[0] / 0.01), rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(extra[1:], 0.0)


@pytest.mark.parametrize(
    ("text", "kinked"),
    [
        ("2474100.0*(s - (abs(s + 0.0005) - abs(s - 0.0005))/2)", True),  # freeplay
        ("2474100.0*(s - (abs(s + 0.0005) - abs(s - 0.0005))/2) + 1.0*s*abs(s)", True),
        ("2474100.0*(s - (abs(s + 0.0005) - abs(s - 0.0005))/2) + 1e3*s**3", True),
        ("200*sign(s)", True),  # its value jumps
        ("s*abs(s)", False),  # slope 2 |s|: continuous
        ("abs(s)**1.5*s", False),
        ("2268 * s * abs(s) + 0 * sinh(s) ** 3", False),
        ("200.0*tanh(s/0.001)", False),  # steep, but smooth
    ],
)
def test_an_expression_is_kinked_where_its_slope_or_value_jumps(text, kinked):
    """The time domain refines its step for a kinked law: an expression's kink is found by
    its slope's jumps, whatever smooth terms stand beside it (a growing s |s| had hidden
    freeplay's kink when jumps were judged against the largest slope anywhere)."""
    from shimmy_cli.models.batch import _expression_kinked

    assert _expression_kinked(text, ()) is kinked


@pytest.mark.parametrize("extra", ["", " + 1.0*s*abs(s)", " + 1e3*s**3"])
def test_an_expressions_kink_is_located(extra):
    """Freeplay written with abs has its slope jump at the gap, found to rounding beside
    smooth terms: the describing function's quadrature splits there, as for the built-in
    law, whose N(S) it then equals."""
    from shimmy_cli.models.elements import expression_kinks

    text = "2474100.0*(s - (abs(s + 0.0005) - abs(s - 0.0005))/2)"
    (kink,) = expression_kinks(text + extra)
    assert kink == pytest.approx(5e-4, rel=1e-12)
    written = Element("e", "expression", {"expression": text}, E0, E0)
    built_in = Element("e", "freeplay", {"stiffness": 2474100.0, "gap": 5e-4}, E0, E0)
    s = np.array([6e-4, 1e-3, 3e-3, 1e-2])
    np.testing.assert_allclose(written.describing(s), built_in.describing(s), rtol=1e-9)
