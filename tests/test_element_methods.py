"""Every method with nonlinear elements, checked against independent references.

1. A gear with pivot freeplay, swivel friction and the quadratic damper together: shooting,
   the time domain and harmonic balance against a long tight-tolerance DOP853 transient of the
   full equations (written out here from the physics, and checked to be the model's); the
   friction gear's Floquet multipliers against a DOP853 monodromy matrix.
2. Homogeneous laws f(a s) = a^p f(s): the first-order (multiple-scales) amplitude against
   shooting as V -> V0 (its error shrinks in proportion to V - V0), and shooting's own
   amplitude growing as (V - V0)^(1 / (p - 1)).
3. The fold of configs/two_dampers.toml: predicted by ``critical-speed``, confirmed by shooting.
4. The exact 1/C_d scaling holds for the damper alone, and the sweep stops using it otherwise.
5. Studies over element parameters (``NAME.gap``, the nose gear's ``pivot_freeplay``).
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from shimmy_cli.cli import main as app
from shimmy_cli.io.config import parse_config
from shimmy_cli.models.build import check_builds, load_model
from shimmy_cli.models.elements import Element
from shimmy_cli.models.nose_gear import nose_gear_model
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.harmonic_balance import harmonic_balance
from shimmy_cli.solvers.linear import critical_speeds
from shimmy_cli.solvers.perturbation import multiple_scales, perturbation_cycles
from shimmy_cli.solvers.shooting import periodic_orbits
from shimmy_cli.solvers.time_domain import integrate_to_cycle
from shimmy_cli.studies.sweep import plan_sweep, run_sweep
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS, PAPER
from tests.test_element_configs import LEGACY_DAMPER, STATE_SPACE_TOML

runner = CliRunner()
EYE = np.eye(3)

# ---------------------------------------------------------------------------------------------
# 1. Freeplay + friction + quadratic damper against a DOP853 transient
# ---------------------------------------------------------------------------------------------
GAP = 5e-4  # rad, the pivot's dead band is +/- GAP
FRICTION = {"force": 200.0, "regularization": 1e-3}  # lb in, rad/s
VELOCITIES = (300.0, 700.0, 1200.0)  # in/s
# theta(0) = 2e-3 rad lies between the small unstable cycle around the dead band (theta
# amplitude <= 6e-4 at these speeds) and the stable one (5e-3 ... 1.5e-2): the transient has
# to grow onto the stable cycle by itself.
KICK = np.array([0.0, 2e-3, 0.0])
# The slowest approach is at 300 in/s, nontrivial Floquet multiplier 0.83 per 0.063 s period:
# an e-fold every 0.34 s, so 10 s of settling is ~30 e-folds; the two measurement windows must
# then agree to 1e-6 (measured: 1.7e-8 at worst), far below the tolerances tested.
SETTLE, WINDOW = 10.0, 1.5  # s
SAMPLES_PER_SECOND = 20000  # ~900 samples per cycle, peaks refined by a parabola


@pytest.fixture(scope="module")
def rough_gear() -> ShimmyModel:
    return nose_gear_model(**PAPER, pivot_freeplay=GAP, swivel_friction=FRICTION)


def torque(theta_dot: float, theta: float) -> float:
    """The three elements' torque about the pivot, from the physics: C_d sgn(w) w^2, the
    regularized Coulomb torque F tanh(w / s_reg), and k_t (theta -+ gap) outside the band."""
    if theta > GAP:
        spring = PAPER["pivot_stiffness"] * (theta - GAP)
    elif theta < -GAP:
        spring = PAPER["pivot_stiffness"] * (theta + GAP)
    else:
        spring = 0.0
    damper = PAPER["damper_coefficient"] * theta_dot * abs(theta_dot)
    friction = FRICTION["force"] * math.tanh(theta_dot / FRICTION["regularization"])
    return damper + friction + spring


def test_reference_torque_is_the_models_element_forces(rough_gear):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, 400)) * np.array([[1.0], [3 * GAP], [0.05]])
    expected = np.zeros_like(x)
    expected[0] = [torque(w, th) for w, th in x[:2].T]
    np.testing.assert_allclose(rough_gear.element_forces(x), expected, rtol=1e-13, atol=1e-12)


def _peak(values: np.ndarray) -> float:
    """The largest value of a finely sampled smooth curve, refined by the parabola through
    the sample at the maximum and its neighbours."""
    i = int(np.clip(np.argmax(values), 1, values.size - 2))
    y0, y1, y2 = values[i - 1 : i + 2]
    curvature = 2 * y1 - y0 - y2
    return float(y1 + (y2 - y0) ** 2 / (8 * curvature)) if curvature > 0 else float(y1)


def _half_peak_to_peak(sol, t0: float) -> np.ndarray:
    x = sol.sol(np.linspace(t0, t0 + WINDOW, int(WINDOW * SAMPLES_PER_SECOND) + 1))
    return np.array([(_peak(row) + _peak(-row)) / 2 for row in x])


def _period(sol, t0: float) -> float:
    """Mean period between upward zero crossings of theta in [t0, t0 + WINDOW], each crossing
    found on the dense output by Brent's method."""
    t = np.linspace(t0, t0 + WINDOW, int(WINDOW * SAMPLES_PER_SECOND) + 1)
    theta = sol.sol(t)[1]
    up = np.flatnonzero((theta[:-1] < 0) & (theta[1:] >= 0))
    crossings = [brentq(lambda s: sol.sol(s)[1], t[i], t[i + 1], xtol=1e-14) for i in up]
    return (crossings[-1] - crossings[0]) / (len(crossings) - 1)


def damper_and_friction(theta_dot: float, _theta: float) -> float:
    """The torque of the gear without freeplay (k_t linear, in K0): damper and friction."""
    damper = PAPER["damper_coefficient"] * theta_dot * abs(theta_dot)
    return damper + FRICTION["force"] * math.tanh(theta_dot / FRICTION["regularization"])


def reference_rhs(model: ShimmyModel, velocity: float, tau=torque):
    """x' = A_raw(V) x - M^-1 d tau(x) in plain floats (a tenth of the cost of numpy's small
    arrays, which matters for the half million calls of each run)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = model.raw_state_matrix(velocity).tolist()
    b0, b1, b2 = (model.mass_inverse @ np.array([1.0, 0.0, 0.0])).tolist()  # torques: row 0

    def rhs(_t: float, x: np.ndarray) -> list[float]:
        w, th, y = x
        f = tau(w, th)
        return [
            a00 * w + a01 * th + a02 * y - b0 * f,
            a10 * w + a11 * th + a12 * y - b1 * f,
            a20 * w + a21 * th + a22 * y - b2 * f,
        ]

    return rhs


@pytest.fixture(scope="module")
def transients(rough_gear) -> dict[float, tuple[np.ndarray, float]]:
    """Per velocity: the settled amplitude of every state and the period, from DOP853
    (rtol 1e-10, atol 1e-13; rtol 1e-12 gives the same amplitudes to 8 digits), ~3 s each."""
    out = {}
    for v in VELOCITIES:
        sol = solve_ivp(
            reference_rhs(rough_gear, v), (0.0, SETTLE + 2 * WINDOW), KICK, method="DOP853",
            rtol=1e-10, atol=1e-13, dense_output=True,
        )  # fmt: skip
        assert sol.success, sol.message
        first, last = _half_peak_to_peak(sol, SETTLE), _half_peak_to_peak(sol, SETTLE + WINDOW)
        # settled: the two windows agree far below the tolerances tested
        np.testing.assert_allclose(first, last, rtol=1e-6)
        out[v] = (last, _period(sol, SETTLE + WINDOW))
    return out


@pytest.fixture(scope="module")
def rough_orbits(rough_gear):
    orbits, _ = periodic_orbits(rough_gear, np.array(VELOCITIES))
    return orbits


def _the_stable_orbit(orbits, i: int) -> int:
    (k,) = np.flatnonzero((orbits.velocity_index == i) & orbits.stable)
    return int(k)


@pytest.mark.parametrize("i", range(len(VELOCITIES)), ids=[f"V={v:g}" for v in VELOCITIES])
def test_shooting_against_a_dop853_transient(rough_orbits, transients, i):
    # measured at V = 300 / 700 / 1200 in/s: amplitude errors 2.4e-4 / 2.3e-6 / 8.9e-6;
    # the 300 in/s orbit is off by 2.4e-4 at the default 64 (x4 for freeplay) steps and by
    # 7e-7 at 128 (x4): the kink refinement does not resolve the friction's steep tanh
    amplitude, period = transients[VELOCITIES[i]]
    k = _the_stable_orbit(rough_orbits, i)
    np.testing.assert_allclose(rough_orbits.amplitude[k], amplitude, rtol=1e-4)
    # periods measured: 1.6e-5 / 1.3e-7 / 1.8e-7 off (at 128 steps: 1e-9 / 4e-9 / 1.4e-7)
    np.testing.assert_allclose(rough_orbits.period[k], period, rtol=1e-6)


def test_time_domain_against_a_dop853_transient(rough_gear, transients):
    result = integrate_to_cycle(rough_gear, np.array(VELOCITIES), None, KICK)
    assert result.status.tolist() == ["ok"] * len(VELOCITIES)
    for i, v in enumerate(VELOCITIES):
        amplitude, period = transients[v]
        # measured: amplitudes 5.5e-6, 1.8e-5, 5.8e-6 off, frequencies 3.6e-6, 2.8e-6, 2.7e-7
        # (the settings promise 0.1 %)
        np.testing.assert_allclose(result.amplitude[i], amplitude, rtol=1e-3)
        np.testing.assert_allclose(result.omega[i], 2 * np.pi / period, rtol=1e-3)


def test_harmonic_balance_against_shooting(rough_gear, rough_orbits):
    # One harmonic of a freeplay-and-friction cycle: measured (harmonic_balance.py of commit
    # edda44f) at most 2.8 % (theta_dot at 300 in/s; 0.68 % at 700, 0.58 % at 1200); the
    # bound is 5 %.
    hb = harmonic_balance(rough_gear, np.array(VELOCITIES))
    for i in range(len(VELOCITIES)):
        (j,) = np.flatnonzero((hb.velocity_index == i) & hb.stable)
        k = _the_stable_orbit(rough_orbits, i)
        error = np.abs(hb.amplitude[j] / rough_orbits.amplitude[k] - 1).max()
        assert error < 0.05, (VELOCITIES[i], error)
        # frequencies: measured 0.049 %, 0.024 %, 0.030 % apart; the bound is 0.5 %
        assert hb.omega[j] == pytest.approx(rough_orbits.omega[k], rel=0.005)


@pytest.mark.parametrize("velocity", [400.0, 700.0])
def test_friction_cycles_floquet_multipliers_against_dop853(velocity):
    # The swivel-friction gear (configs/swivel_friction.toml) has a small unstable cycle inside
    # the damper's large stable one. Each orbit's monodromy matrix by central differences of
    # DOP853 flows (rtol 1e-12) over its period, from shooting's own start: measured largest
    # nontrivial multipliers (DOP853 / shooting) at 400 in/s 1.158 / 0.653 (small cycle) and
    # 0.864 / 0.567 (large), at 700 in/s 1.419 / 1.424 and 0.706 / 0.606. Shooting tends to
    # DOP853's values as its steps are refined (steps_per_period = 1024: 1.1577 / 0.8634 at 400
    # in/s, 1.4193 / 0.7058 at 700): the Coulomb law's steep slope F / s_reg = 2e5 at rest is
    # what the variational equations must resolve.
    gear = nose_gear_model(**PAPER, swivel_friction=FRICTION)
    rhs = reference_rhs(gear, velocity, damper_and_friction)
    orbits, _ = periodic_orbits(gear, np.array([velocity]))
    assert orbits.converged.sum() == 2
    for k in np.flatnonzero(orbits.converged):
        x0, period, amplitude = orbits.initial_state[k], orbits.period[k], orbits.amplitude[k]

        def flow(start, period=period):
            return solve_ivp(rhs, (0.0, period), start, method="DOP853", rtol=1e-12, atol=1e-15).y[
                :, -1
            ]

        # the start is on a periodic orbit (to shooting's accuracy: measured <= 5e-4)
        assert np.all(np.abs(flow(x0) - x0) < 2e-3 * amplitude)
        columns = []
        for j in range(3):
            step = np.zeros(3)
            step[j] = 1e-6 * amplitude[j]
            columns.append((flow(x0 + step) - flow(x0 - step)) / (2 * step[j]))
        mu = np.linalg.eigvals(np.array(columns).T)
        trivial = np.argmin(np.abs(mu - 1))
        largest = np.abs(np.delete(mu, trivial)).max()
        assert orbits.stable[k] == (largest < 1.0), (amplitude, orbits.floquet_max[k], largest)
        assert orbits.floquet_max[k] == pytest.approx(largest, rel=0.02)


# ---------------------------------------------------------------------------------------------
# 2. Homogeneous laws: first order as V -> V0, and the power of the growth
# ---------------------------------------------------------------------------------------------
# The paper's gear with its damper replaced by each law (k_t and C_t stay linear). Each Hopf
# point at V0 = 196.26 in/s is supercritical: Re Gamma > 0 projects every law's first harmonic
# on the shimmy mode as damping, the hardening cubic spring too (through the mode's phase).
LAW_CASES = {
    "power_damper": (Element("damper", "power_damper", {"coefficient": 2268.0, "exponent": 1.5}, EYE[0], EYE[0]), 1.5),
    "quadratic_damper": (Element("damper", "quadratic_damper", {"coefficient": 2268.0}, EYE[0], EYE[0]), 2.0),
    "cubic_spring": (Element("stop", "cubic", {"coefficient": 1e9}, EYE[1], EYE[0]), 3.0),
    "cubic_damper": (Element("damper", "cubic", {"coefficient": 2268.0}, EYE[0], EYE[0]), 3.0),
}  # fmt: skip
LINEAR_PARTS = {k: v for k, v in PAPER.items() if k != "damper_coefficient"}
# V - V0 = D, D/4, D/16 for the first-order error; the growth law from D/16 down to D/256
D = 80.0  # in/s


def law_model(law: str) -> ShimmyModel:
    if law == "quadratic_damper":  # the paper's gear itself, its damper the swept C_d
        return nose_gear_model(**PAPER)
    return nose_gear_model(**LINEAR_PARTS, damper_coefficient=None, elements=[LAW_CASES[law][0]])


def hopf(model: ShimmyModel):
    crossings = critical_speeds(model, (1.0, 10000.0))
    assert crossings[0].kind == "hopf" and crossings[0].direction == "destabilizing"
    return crossings[0]


def stable_amplitudes(model: ShimmyModel, velocities: np.ndarray) -> np.ndarray:
    """The stable orbit's amplitude at each velocity, (nV, n); repeats of one orbit (found
    twice near V0, see test_shooting_reports_each_cycle_once) must agree to 1e-5."""
    orbits, _ = periodic_orbits(model, velocities)
    out = np.empty((velocities.size, model.n_states))
    for i in range(velocities.size):
        found = orbits.amplitude[(orbits.velocity_index == i) & orbits.stable]
        assert found.shape[0] >= 1, velocities[i]
        np.testing.assert_allclose(found, found[[0]].repeat(found.shape[0], 0), rtol=1e-5)
        out[i] = found[0]
    return out


@pytest.mark.parametrize("law", list(LAW_CASES))
def test_first_order_error_shrinks_in_proportion_to_v_minus_v0(law):
    model = law_model(law)
    crossing = hopf(model)
    ms = multiple_scales(model, crossing)
    assert ms.criticality == "supercritical"
    eps = D / 4.0 ** np.arange(3)[::-1]  # D/16, D/4, D: sorted for continuation
    velocity = crossing.V0 + eps
    exact = stable_amplitudes(model, velocity)
    first = perturbation_cycles(ms, velocity)
    assert first.velocity_index.tolist() == [0, 1, 2] and first.stable.all()
    error = np.abs(first.amplitude / exact - 1).max(axis=1)  # every state
    ratio = error[1:] / error[:-1]  # per 4x step in V - V0
    # measured (D, D/4, D/16 = 80, 20, 5 in/s): power 1.5: errors 16 %, 5.6 %, 1.6 %,
    # ratios 2.8, 3.6; quadratic 21.5 %, 7.1 %, 1.9 %: 3.0, 3.7; cubic spring 14 %, 4.2 %,
    # 1.1 %: 3.4, 3.8; cubic damper 24 %, 7.9 %, 2.1 %: 3.1, 3.7 (towards 4)
    assert np.all((ratio > 2.5) & (ratio < 6.0)), (error, ratio)
    assert error[0] < 0.03


@pytest.mark.parametrize("law", list(LAW_CASES))
def test_shooting_amplitude_grows_as_the_power_of_the_law(law):
    model = law_model(law)
    expected = 1.0 / (LAW_CASES[law][1] - 1.0)  # a^(p-1) ~ V - V0
    eps = D / 16 / 4.0 ** np.arange(3)[::-1]  # 0.3125, 1.25, 5 in/s
    amplitude = stable_amplitudes(model, hopf(model).V0 + eps)
    log_eps, log_amp = np.log(eps), np.log(amplitude)
    fitted = np.polyfit(log_eps, log_amp, 1)[0]  # one slope per state
    # measured: the fitted slopes lie within 1.5 % of 1 / (p - 1) (cubic damper, y), every state
    np.testing.assert_allclose(fitted, expected, rtol=0.03)
    local = np.diff(log_amp, axis=0) / np.diff(log_eps)[:, None]
    # and the slope tends to it: the deviation of the nearer pair is about 4x smaller
    near, far = np.abs(local[0] - expected), np.abs(local[1] - expected)
    assert np.all(near <= far / 2 + 1e-4 * expected), local


@pytest.mark.parametrize("law", list(LAW_CASES))
def test_first_order_cycles_reach_down_to_v0(law):
    # A homogeneous law has no amplitude scale: its first-order cycle exists at every
    # V > V0, however small (a ~ (V - V0)^(1 / (p - 1))). Agreement with shooting to 1 %
    # (the error at 5 in/s is <= 2 % and shrinks in proportion to V - V0).
    model = law_model(law)
    eps = np.array([0.3125, 1.25])
    velocity = hopf(model).V0 + eps
    first = perturbation_cycles(multiple_scales(model, hopf(model)), velocity)
    assert first.velocity_index.tolist() == [0, 1]
    np.testing.assert_allclose(first.amplitude, stable_amplitudes(model, velocity), rtol=0.01)


@pytest.mark.parametrize("law", list(LAW_CASES))
def test_cycle_side_of_a_homogeneous_law(law):
    # destabilizing, supercritical: the stable cycle lies above V0 (shooting finds it there,
    # above); MultipleScalesResult.cycle_side must say so for every law
    model = law_model(law)
    assert multiple_scales(model, hopf(model)).cycle_side == "above"


@pytest.mark.parametrize("law", list(LAW_CASES))
def test_shooting_reports_each_cycle_once(law):
    # a supercritical gear has one cycle near V0, and the sweep table one row for it
    model = law_model(law)
    velocity = hopf(model).V0 + np.array([0.078125, 0.3125, 1.25, 5.0])
    orbits, _ = periodic_orbits(model, velocity)
    assert orbits.velocity_index[orbits.converged].tolist() == [0, 1, 2, 3]


def test_quadratic_dampers_without_a_swept_damper():
    # two quadratic dampers of C_d / 2 on theta_dot are the paper's damper, but neither is the
    # C_d axis (swept_damper None): the first-order cycles are still the paper's
    split = nose_gear_model(
        **LINEAR_PARTS, damper_coefficient=None,
        elements=[
            Element(name, "quadratic_damper", {"coefficient": 1134.0}, EYE[0], EYE[0])
            for name in ("left", "right")
        ],
    )  # fmt: skip
    assert split.swept_damper is None
    paper = nose_gear_model(**PAPER)
    velocity = np.array([250.0, 600.0])
    got = perturbation_cycles(multiple_scales(split, hopf(split)), velocity)
    want = perturbation_cycles(multiple_scales(paper, hopf(paper)), velocity)
    np.testing.assert_allclose(got.amplitude, want.amplitude, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# 3. The fold of configs/two_dampers.toml
# ---------------------------------------------------------------------------------------------
SMALL = 0.1  # q1 amplitude below which a cycle is one of the small pair (the large one: ~1.07)


def test_two_dampers_fold_predicted_and_confirmed_by_shooting():
    path = CONFIGS / "two_dampers.toml"
    r = runner.invoke(app, ["critical-speed", str(path), "--json"])
    assert r.exit_code == 0, r.stderr
    record = json.loads(r.stdout)["crossings"][0]
    assert record["kind"] == "hopf" and record["criticality"] == "supercritical"
    (fold,) = record["folds"]
    v0 = record["V0"]
    assert v0 < fold["V"] < 1.01 * v0  # just above V0 (measured: 1.9e-3 above 1.978)
    gap = fold["V"] - v0

    config, model = load_model(path)
    (crossing,) = critical_speeds(model, config.critical_speed.velocity_range)
    assert crossing.V0 == pytest.approx(v0, rel=1e-12)
    ms = multiple_scales(model, crossing)
    q1 = model.states.index("q1")

    # between V0 and the fold: a small stable and a small unstable cycle, as predicted
    between = v0 + gap * np.array([0.3, 0.5, 0.7])
    orbits, _ = periodic_orbits(model, between)
    first = perturbation_cycles(ms, between)
    errors: dict[bool, list[float]] = {True: [], False: []}
    for i in range(between.size):
        here = orbits.take(np.flatnonzero((orbits.velocity_index == i) & orbits.converged))
        small = here.take(np.flatnonzero(here.amplitude[:, q1] < SMALL))
        assert sorted(small.stable.tolist()) == [False, True], between[i]
        mine = first.velocity_index == i
        # two roots, by amplitude: the smaller stable
        assert first.stable[mine].tolist() == [True, False]
        for stable in (True, False):
            exact = small.amplitude[small.stable == stable][0]
            approx = first.amplitude[mine & (first.stable == stable)][0]
            # first order: measured, every state, at 0.3 / 0.5 / 0.7 of the way to the fold:
            # stable 0.97 / 1.8 / 2.8 %, unstable 4.0 / 3.4 / 2.5 %
            np.testing.assert_allclose(approx, exact, rtol=0.06)
            errors[stable].append(np.abs(approx / exact - 1).max())
        assert here.amplitude[:, q1].max() > SMALL  # the square-law damper's large cycle
    # the small stable cycle's amplitude ~ (V - V0)^2 (the 1.5 power damper rules it), its
    # first-order error ~ V - V0: 0.3 / 0.7 of the way, the error shrinks to 0.34 of it
    assert errors[True][0] < 0.6 * errors[True][-1], errors

    # the predicted fold, first-order accurate: both small cycles at 0.9 of the way to it
    # from V0, none at 1.1 or beyond (only the large cycle is left); none predicted either
    near = v0 + gap * np.array([0.9, 1.1, 1.5, 3.0])
    orbits, _ = periodic_orbits(model, near)
    small = orbits.converged & (orbits.amplitude[:, q1] < SMALL)
    assert orbits.velocity_index[small].tolist() == [0, 0]
    assert sorted(orbits.stable[small].tolist()) == [False, True]
    for i in (1, 2, 3):
        assert np.any((orbits.velocity_index == i) & orbits.stable), near[i]
    assert perturbation_cycles(ms, near[1:]).velocity_index.size == 0


# ---------------------------------------------------------------------------------------------
# 4. The exact 1/C_d scaling switches itself off
# ---------------------------------------------------------------------------------------------
def _with_sweep(text: str, sweep: str) -> str:
    """The config text with its [sweep] table replaced."""
    replaced, count = re.subn(r"\[sweep\]\n.*?(?=\n\[|\Z)", sweep.rstrip("\n"), text, flags=re.S)
    assert count == 1
    return replaced


def test_damper_scaling_is_off_for_a_damper_with_freeplay():
    text = _with_sweep(
        (CONFIGS / "pivot_freeplay.toml").read_text(),
        "[sweep]\nvelocity = [300.0, 800.0]\ndamper_coefficient = [2268.0, 4536.0]\n"
        "methods = ['time_domain', 'shooting']\n",
    )
    config = parse_config(text)
    model = check_builds(config)
    plan = plan_sweep(config, model)
    assert plan.damper_scaling is False
    table = run_sweep(model, plan)
    cols = [f"amp_{s}" for s in model.states]
    rows = {}
    for cd in plan.damper_coefficients:
        alone = model.with_damper_coefficient(cd)
        td = integrate_to_cycle(alone, plan.velocities, None, plan.initial_state, plan.time_domain)
        orbits, _ = periodic_orbits(alone, plan.velocities, settings=plan.shooting)
        orbits = orbits.take(np.flatnonzero(orbits.converged))
        got_td = table[(table.method == "time_domain") & (table.Cd == cd)].sort_values("V")
        got_sh = table[(table.method == "shooting") & (table.Cd == cd)].sort_values(["V", "branch"])
        assert got_td.status.tolist() == td.status.tolist() == ["ok", "ok"]
        np.testing.assert_allclose(got_td[cols].to_numpy(), td.amplitude, rtol=1e-12)
        np.testing.assert_allclose(got_td.omega.to_numpy(), td.omega, rtol=1e-12)
        assert got_sh.V.tolist() == orbits.velocity.tolist()
        np.testing.assert_allclose(got_sh[cols].to_numpy(), orbits.amplitude, rtol=1e-12)
        rows[cd] = (got_td[cols].to_numpy(), got_sh[cols].to_numpy())
    # ... and they are not the 1/C_d-scaled amplitudes (measured: 17-27 % off at 300 in/s,
    # 3-7 % at 800, both methods)
    low, high = plan.damper_coefficients
    for method in range(2):
        scaled = rows[low][method] * low / high
        assert np.all(np.abs(rows[high][method] / scaled - 1).max(axis=1) > 0.02)


def test_damper_scaling_stays_on_for_the_damper_alone():
    config, model = load_model(CONFIGS / "nose_gear.toml")
    assert model.only_swept_damper
    assert plan_sweep(config, model).damper_scaling is True


# ---------------------------------------------------------------------------------------------
# 5. Studies over element parameters
# ---------------------------------------------------------------------------------------------
# The paper's gear with a pivot dead band and a stiff collar (a freeplay spring) engaging
# beyond +/- gap: both are element parameters, collar.gap and the short key pivot_freeplay.
NOSE_BASE = (CONFIGS / "nose_gear.toml").read_text().split("[critical_speed]")[0]
SWEEP = (
    "[sweep]\nvelocity = [300.0, 700.0]\nmethods = ['perturbation', 'time_domain', 'shooting']\n"
)
GRIDS = {"collar.gap": [0.002, 0.006], "pivot_freeplay": [3e-4, 1e-3]}


def collar_config(gap: float = 0.004, freeplay: float = 5e-4, study: str = "") -> str:
    return (
        NOSE_BASE
        + f"pivot_freeplay = {freeplay!r}\n\n[[model.elements]]\nname = 'collar'\n"
        + f"law = 'freeplay'\ninput = 'theta'\nstiffness = 4.0e5\ngap = {gap!r}\n\n"
        + "[time_domain]\ninitial_state = { theta = 5e-3 }\n\n"
        + SWEEP
        + study
    )


def sweep_table(tmp_path, name: str, text: str) -> pd.DataFrame:
    path, out = tmp_path / f"{name}.toml", tmp_path / f"{name}.parquet"
    path.write_text(text)
    r = runner.invoke(app, ["sweep", str(path), "-o", str(out), "--workers", "1", "-q"])
    assert r.exit_code == 0, r.stderr
    return pd.read_parquet(out)


def test_study_over_element_parameters_equals_plain_sweeps(tmp_path):
    study = "[sweep.parameters]\n" + "".join(f"{json.dumps(k)} = {v!r}\n" for k, v in GRIDS.items())
    table = sweep_table(tmp_path, "study", collar_config(study=study))
    names = list(GRIDS)
    assert list(table.columns[:2]) == names  # one column per parameter, first
    combos = table[names].drop_duplicates().to_numpy().tolist()
    assert combos == [[g, f] for g in GRIDS["collar.gap"] for f in GRIDS["pivot_freeplay"]]
    for gap, freeplay in combos:
        plain = sweep_table(tmp_path, f"plain_{gap}_{freeplay}", collar_config(gap, freeplay))
        rows = table[(table["collar.gap"] == gap) & (table.pivot_freeplay == freeplay)]
        rows = rows.drop(columns=names).reset_index(drop=True)
        assert rows.columns.tolist() == plain.columns.tolist()
        assert len(rows) == len(plain) == 6 and set(rows.status) == {"ok"}
        for col in plain.columns:
            if pd.api.types.is_float_dtype(plain[col]):
                np.testing.assert_allclose(rows[col], plain[col], rtol=1e-12, err_msg=col)
            else:
                assert rows[col].tolist() == plain[col].tolist(), col


def test_study_refuses_a_misspelt_element_parameter(tmp_path):
    path, out = tmp_path / "bad.toml", tmp_path / "bad.parquet"
    path.write_text(collar_config(study="[sweep.parameters]\n'collar.gapp' = [0.002, 0.006]\n"))
    r = runner.invoke(app, ["sweep", str(path), "-o", str(out)])
    assert r.exit_code == 2
    assert "sweep.parameters.collar.gapp" in r.stderr
    assert "did you mean 'collar.gap'?" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


# the paper's gear as matrices, its pivot spring k_t moved out of K0 into a freeplay {law}
_PIVOT_SPRING = (
    STATE_SPACE_TOML.replace("2104195.4934375", "-369904.5065624998")
    + LEGACY_DAMPER
    + '[[model.elements]]\nname = "fp"\ninput = "theta"\noutput = [1.0, 0.0, 0.0]\n{law}\n'
    + "[critical_speed]\nvelocity_range = [1.0, 10000.0]\n"
    + '[sweep]\nvelocity = [50.0, 1000.0]\nmethods = ["time_domain", "shooting"]\n'
    + "[time_domain]\ninitial_state = {{ theta = 0.005 }}\n"
)


def _builtin_and_expression_freeplay(tmp_path, edit=lambda text: text, k=2474100.0):
    """The sweep tables of _PIVOT_SPRING (its text through ``edit``) with the built-in
    freeplay law of stiffness ``k`` and with the same law written as an expression with abs."""
    import shimmy_cli as shimmy

    tables = []
    for name, law in (
        ("builtin", f'law = "freeplay"\nstiffness = {k!r}\ngap = 0.0005'),
        ("expression", 'law = "expression"\n'
         f'expression = "{k!r}*(s - (abs(s + 0.0005) - abs(s - 0.0005))/2)"'),
    ):  # fmt: skip
        config = tmp_path / f"{name}.toml"
        config.write_text(edit(_PIVOT_SPRING.format(law=law)))
        tables.append(shimmy.sweep(config))
    return tables


def test_freeplay_written_as_an_expression_is_the_built_in_law(tmp_path):
    """The pivot spring k_t behind a 0.5 mrad gap as k (s - clip(s, -g, g)), written with
    abs: the same law. The time domain had integrated it as smooth and without the spring's
    stiffness (it acts only past the gap): theta 12 % low and Omega 17 % high at 50 in/s,
    with ok, and not_converged at 1000. Now abs marks it kinked and its gain for large
    amplitudes is found (the spring), so both methods take the built-in law's steps."""
    builtin, expression = _builtin_and_expression_freeplay(tmp_path)
    assert (expression.status == "ok").all() and (builtin.status == "ok").all()
    np.testing.assert_allclose(expression.amp_theta, builtin.amp_theta, rtol=1e-4)
    np.testing.assert_allclose(expression.omega, builtin.omega, rtol=1e-4)


@pytest.mark.parametrize("k", [247410.0, 2474100.0, 24741000.0])
def test_freeplay_written_as_an_expression_has_the_built_in_laws_harmonic_balance(tmp_path, k):
    """Inside the gap the expression's N(S) is its rounding over S (1e-13 / S), which rose
    past every tolerance at tiny amplitudes: the scan started there, lost the mode, and
    harmonic balance called the bounded gear diverged at 200 in/s. The scan now starts past
    that noise, and reads N itself, not its table (cubic in ln S, which misread N's corner
    at the gap: with k 10x stiffer the cycle, at 1.1 times the gap, was lost at 50 in/s)."""
    builtin, expression = _builtin_and_expression_freeplay(
        tmp_path,
        lambda text: text.replace("[50.0, 1000.0]", "[50.0, 200.0, 1000.0]").replace(
            '["time_domain", "shooting"]', '["harmonic_balance"]'
        ),
        k,
    )
    assert len(builtin) == len(expression) == 3
    assert (expression.status == "ok").all() and (builtin.status == "ok").all()
    np.testing.assert_allclose(expression.amp_theta, builtin.amp_theta, rtol=1e-6)
    np.testing.assert_allclose(expression.omega, builtin.omega, rtol=1e-6)
