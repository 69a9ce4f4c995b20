"""Batched time-domain integration against tight-tolerance solve_ivp, and its invariants."""

from __future__ import annotations

import numpy as np
import pytest

from shimmy_cli.errors import ModelError
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.harmonic_balance import harmonic_balance
from shimmy_cli.solvers.time_domain import TimeDomainSettings, integrate_to_cycle
from tests.conftest import PAPER, paper_matrices, reference_amplitude

CD = PAPER["damper_coefficient"]
KICK = np.array([0.0, 1e-3, 0.0])


@pytest.fixture(scope="module")
def batch(paper_model):
    """One batch holding points near and far from both Hopf points (196.26 and 5948.28)."""
    v = np.array([150.0, 206.0, 300.0, 600.0, 1500.0, 5000.0, 5800.0])
    return v, integrate_to_cycle(paper_model, v, np.full(v.size, CD), KICK)


@pytest.mark.parametrize(
    "velocity, t_settle, x0",
    [
        (300.0, 14.0, KICK),  # far from V0
        (600.0, 8.0, KICK),
        (1500.0, 8.0, KICK),
        (5000.0, 30.0, KICK),
        (206.0, 55.0, KICK),  # near the first Hopf point: V - V0 = 9.7
        (5800.0, 70.0, KICK),  # near the second, on its cycle side below it
    ],
)
def test_amplitude_against_dop853(batch, velocity, t_settle, x0):
    v, result = batch
    i = int(np.flatnonzero(v == velocity)[0])
    ref, omega_ref = reference_amplitude(*paper_matrices(), velocity, x0, t_settle)
    assert result.status[i] == "ok"
    np.testing.assert_allclose(result.amplitude[i], ref, rtol=1e-3)
    assert result.omega[i] == pytest.approx(omega_ref, rel=1e-4)


def test_below_v0_decays_to_rest(batch):
    _, result = batch
    assert result.status[0] == "no_cycle"
    np.testing.assert_array_equal(result.amplitude[0], 0.0)
    assert np.isnan(result.omega[0])


def test_result_does_not_depend_on_the_batch(paper_model, batch):
    # to rounding: numpy's vector kernels may sum in another order for another batch length
    v, result = batch
    for i in (2, 4):
        alone = integrate_to_cycle(paper_model, v[i : i + 1], np.array([CD]), KICK)
        np.testing.assert_allclose(alone.amplitude[0], result.amplitude[i], rtol=1e-11)
        assert alone.status[0] == result.status[i]


def test_exact_inverse_damper_scaling(paper_model):
    # if x(t) solves Eq. (2) with C_d, then x(t) C_d / C_d' solves it with C_d'
    v = np.array([400.0, 1200.0])
    base = integrate_to_cycle(paper_model, v, np.full(2, CD), KICK)
    for cd in (0.25 * CD, 3.0 * CD):
        other = integrate_to_cycle(paper_model, v, np.full(2, cd), KICK * CD / cd)
        np.testing.assert_allclose(other.amplitude * cd, base.amplitude * CD, rtol=1e-9)
        np.testing.assert_allclose(other.omega, base.omega, rtol=1e-9)


def test_start_on_harmonic_balance_cycle_agrees(paper_model):
    v = np.array([250.0, 900.0])
    hb = harmonic_balance(paper_model, v)
    from_kick = integrate_to_cycle(paper_model, v, np.full(2, CD), KICK)
    from_hb = integrate_to_cycle(paper_model, v, np.full(2, CD), hb.mode_shape.real)
    np.testing.assert_allclose(from_hb.amplitude, from_kick.amplitude, rtol=2e-4)
    assert np.all(from_hb.simulated_time < from_kick.simulated_time)


def test_unsettled_point_is_not_converged(paper_model):
    # 5 in/s above V0 the approach takes far more than 40 periods: say so, with no number
    settings = TimeDomainSettings(max_periods=40.0)
    r = integrate_to_cycle(paper_model, np.array([201.0]), np.array([CD]), KICK, settings)
    assert r.status[0] == "not_converged"
    assert np.all(np.isnan(r.amplitude[0]))
    assert r.periods[0] == pytest.approx(42, abs=6)


def reversed_damper(model: ShimmyModel) -> ShimmyModel:
    """The paper's gear with the damper force reversed: it feeds the shimmy mode (gamma_R < 0)."""
    return ShimmyModel.from_damper(
        model.mass, model.stiffness, model.stiffness_velocity, -model.damper_vector,
        model.damper_state, model.damper_coefficient, model.states, model.output_state,
    )  # fmt: skip


def test_divergence_is_detected(paper_model):
    # above V0 with a damper that feeds the mode, nothing bounds the growth
    r = integrate_to_cycle(reversed_damper(paper_model), np.array([600.0]), np.array([CD]), KICK)
    assert r.status[0] == "diverged"
    assert np.all(np.isnan(r.amplitude[0]))
    assert r.periods[0] < 50


@pytest.mark.slow  # 7.6 s
def test_large_kick_is_not_read_as_divergence(paper_model):
    # theta(0) = 10: the damper's rate C|theta'| along the transient is far past what the
    # linear system's step takes, and RK4 at that step blew up, below V0 (150) as above it
    v = np.array([150.0, 300.0, 600.0])
    r = integrate_to_cycle(paper_model, v, None, np.array([0.0, 10.0, 0.0]))
    np.testing.assert_array_equal(r.status, ["no_cycle", "ok", "ok"])
    for i, t_settle in ((1, 14.0), (2, 8.0)):
        ref, _ = reference_amplitude(*paper_matrices(), v[i], KICK, t_settle)
        np.testing.assert_allclose(r.amplitude[i], ref, rtol=1e-3)


def test_tiny_kick_still_reaches_the_cycle(paper_model):
    big = integrate_to_cycle(paper_model, np.array([600.0]), np.array([CD]), KICK)
    tiny = integrate_to_cycle(paper_model, np.array([600.0]), np.array([CD]), KICK * 1e-7)
    assert tiny.status[0] == "ok"
    np.testing.assert_allclose(tiny.amplitude[0], big.amplitude[0], rtol=2e-4)


def with_bystander(model: ShimmyModel) -> ShimmyModel:
    """The paper's gear plus a state z' = -z the shimmy mode does not move."""
    n = model.n_states
    grow = np.zeros((n + 1, n + 1))
    mass, k0, k1 = (grow.copy() for _ in range(3))
    mass[:n, :n], k0[:n, :n], k1[:n, :n] = model.mass, model.stiffness, model.stiffness_velocity
    mass[n, n], k0[n, n] = 1.0, 1.0
    return ShimmyModel.from_damper(
        mass, k0, k1, np.append(model.damper_vector, 0.0), model.damper_state,
        model.damper_coefficient, (*model.states, "z"), model.output_state,
    )  # fmt: skip


def test_state_outside_the_mode_does_not_block_settling(paper_model):
    ref = integrate_to_cycle(paper_model, np.array([600.0]), np.array([CD]), KICK)
    r = integrate_to_cycle(
        with_bystander(paper_model), np.array([600.0]), np.array([CD]), np.append(KICK, 1e-3)
    )
    assert r.status[0] == "ok"
    np.testing.assert_allclose(r.amplitude[0, :3], ref.amplitude[0], rtol=2e-4)


def test_model_without_oscillation_decays_to_rest():
    # x' = -(1 - V / 100) x - x |x|: no oscillatory mode at all; below V = 100 it decays
    model = ShimmyModel.from_damper(
        np.eye(1), np.eye(1), -0.01 * np.eye(1), np.ones(1), 0, 1.0, ("x",), 0
    )
    r = integrate_to_cycle(model, np.array([50.0]), np.array([1.0]), np.array([0.5]))
    assert r.status[0] == "no_cycle"
    assert r.amplitude[0, 0] == 0.0


def test_bad_arguments_are_refused(paper_model):
    with pytest.raises(ModelError):
        integrate_to_cycle(paper_model, np.array([600.0]), np.array([-CD]), KICK)
    with pytest.raises(ModelError):
        integrate_to_cycle(paper_model, np.array([600.0]), np.array([CD]), np.zeros(3))


@pytest.mark.parametrize("velocity, cd, t_settle", [(600.0, 1134.0, 8.0), (1500.0, 4536.0, 8.0)])
def test_other_damper_coefficients_against_dop853(paper_model, velocity, cd, t_settle):
    mass, k0, k1, d = paper_matrices()
    ref, omega_ref = reference_amplitude(mass, k0, k1, d * cd / CD, velocity, KICK, t_settle)
    r = integrate_to_cycle(paper_model, np.array([velocity]), np.array([cd]), KICK)
    assert r.status[0] == "ok"
    np.testing.assert_allclose(r.amplitude[0], ref, rtol=1e-3)
    assert r.omega[0] == pytest.approx(omega_ref, rel=1e-4)


def classic_rk4(f, x: np.ndarray, h: float) -> np.ndarray:
    """One textbook RK4 step of x' = f(x) for a single point."""
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


# (laws, parameters) of the elements of each case: the paper's damper alone, and three laws
ELEMENT_CASES = {
    "quadratic": [("quadratic_damper", {"coefficient": 1.0})],
    "three": [
        ("quadratic_damper", {"coefficient": 1.0}),
        ("cubic", {"coefficient": 1.0}),
        ("saturation", {"force": 1.0, "stiffness": 2.0}),
    ],
}


@pytest.mark.parametrize("case", list(ELEMENT_CASES))
@pytest.mark.parametrize("n, m", [(3, 0), (4, 2), (2, 1)])
def test_folded_rk4_equals_the_textbook_step(n, m, case):
    from shimmy_cli.models.batch import ElementBatch
    from shimmy_cli.models.elements import LAWS
    from shimmy_cli.solvers.time_domain import _rk4_coefficients, _rk4_steps

    rng = np.random.default_rng(n)
    p, steps = 7, 5
    laws = ELEMENT_CASES[case]
    e = len(laws)
    a = rng.normal(size=(p, n, n))
    b = rng.normal(size=(p, e, n)) / e  # with the cubic, a large b would blow up in 5 steps
    inputs = np.vstack([np.eye(n)[m], rng.normal(size=(e - 1, n))])
    h = rng.uniform(0.01, 0.3 / e, p)
    x0 = (0.3 if e == 1 else 0.1) * rng.normal(size=(p, n))  # the nonlinear terms stay tame
    elements = ElementBatch(
        inputs, b, tuple(law for law, _ in laws),
        tuple({k: np.full(p, v) for k, v in q.items()} for _, q in laws),
        (None,) * e, (None,) * e,
    )  # fmt: skip
    at, bt = np.moveaxis(a, 0, -1).copy(), np.ascontiguousarray(np.transpose(b, (2, 1, 0)))
    coef = _rk4_coefficients(at, bt, h, inputs)
    coef["a"], coef["b"] = at, bt
    for j, (_, q) in enumerate(laws):
        for k, v in q.items():
            coef[f"law{j}:{k}"] = np.full(p, v)
    buf = np.empty((steps + 1, n, p))
    buf[0] = x0.T
    slopes = np.empty_like(buf)
    end = _rk4_steps(coef, buf, slopes, elements)
    for i in range(p):

        def f(y, i=i):
            s = inputs @ y
            g = [LAWS[law].unit(s[j], q) for j, (law, q) in enumerate(laws)]
            return a[i] @ y + sum(b[i, j] * g[j] for j in range(e))

        x = x0[i]
        for k in range(steps + 1):
            np.testing.assert_allclose(slopes[k, :, i], f(x), rtol=1e-12, atol=1e-12)
            if k < steps:
                x = classic_rk4(f, x, h[i])
                np.testing.assert_allclose(buf[k + 1, :, i], x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(end[:, i], x, rtol=1e-12, atol=1e-12)


def test_last_cycles_of_known_signals():
    """Three cycles of x_m = A sin(w t) with growing amplitude, another state phase-shifted."""
    from shimmy_cli.solvers.time_domain import _last_cycles

    w = np.array([2.0, 3.0, 5.0])
    k = 400
    t0 = np.array([0.3, 0.0, 1.1])
    h = 5.5 * 2 * np.pi / w / k  # 5.5 periods in the window
    t = t0 + np.arange(k + 1)[:, None] * h  # (k + 1, P)
    grow = 1 + 0.01 * (t - t0)  # slow growth: each cycle a little bigger
    x = np.stack([grow * np.sin(w * t), 2 * grow * np.cos(w * t + 0.4)], axis=1)
    dx = np.stack(
        [0.01 * np.sin(w * t) + grow * w * np.cos(w * t),
         2 * (0.01 * np.cos(w * t + 0.4) - grow * w * np.sin(w * t + 0.4))],
        axis=1,
    )  # fmt: skip
    amps, period = _last_cycles(x, dx, 0, t0, h)
    np.testing.assert_allclose(period, 2 * np.pi / w, rtol=1e-6)
    # the upward crossings of sin(w t): t = 2 pi j / w; cycle q holds the peak at (2 pi q + pi/2) / w
    last = np.floor(t[-1] * w / (2 * np.pi))
    for i, q in enumerate((last - 3, last - 2, last - 1)):
        peak_t = (2 * np.pi * q + np.pi / 2) / w
        trough_t = (2 * np.pi * q + 3 * np.pi / 2) / w
        expected = 0.5 * ((1 + 0.01 * (peak_t - t0)) + (1 + 0.01 * (trough_t - t0)))
        np.testing.assert_allclose(amps[i, 0], expected, rtol=2e-4)
        assert np.all(amps[i, 1] > 1.9 * amps[i, 0])  # the second state's larger cycle
    few = _last_cycles(x[:60], dx[:60], 0, t0, h)  # under one period: no whole cycles
    assert np.all(np.isnan(few[0])) and np.all(np.isnan(few[1]))
    # a point without crossings beside the others leaves their cycles as they were
    flat = np.concatenate([x, np.full((k + 1, 2, 1), 0.5)], axis=2)
    dflat = np.concatenate([dx, np.zeros((k + 1, 2, 1))], axis=2)
    mixed, mixed_period = _last_cycles(flat, dflat, 0, np.append(t0, 0.0), np.append(h, h[0]))
    np.testing.assert_array_equal(mixed[:, :, :-1], amps)
    np.testing.assert_array_equal(mixed_period[:-1], period)
    assert np.all(np.isnan(mixed[:, :, -1])) and np.isnan(mixed_period[-1])


# ----------------------------------------------------------------- near V0: Newton's polish

V0 = 196.26036  # the paper's first Hopf point (corrected Eq. 42)


@pytest.mark.parametrize("distance", [1e-3, 3e-3, 1e-2, 3e-2])
def test_near_v0_the_kick_settles_on_the_shooting_orbit_within_a_few_hundred_periods(
    paper_model, distance
):
    # Near V0 the transient nears the cycle at ~ the growth rate: from the kick it took
    # thousands of periods; a point still running after 100 is solved by Newton's method
    from shimmy_cli.solvers.shooting import periodic_orbits

    v = np.array([V0 * (1.0 + distance)])
    result = integrate_to_cycle(paper_model, v, None, KICK)
    orbits, _ = periodic_orbits(paper_model, v)
    assert result.status[0] == "ok"
    assert result.periods[0] <= 250
    np.testing.assert_allclose(result.amplitude[0], orbits.amplitude[0], rtol=1e-4)


@pytest.mark.parametrize("distance", [1e-3, 1e-2])
def test_near_v0_the_oscillator_cycle_against_its_closed_form(distance):
    from tests.test_shooting import _near_neutral_oscillator

    model = _near_neutral_oscillator()
    v = np.array([100.0 * (1.0 + distance)])
    result = integrate_to_cycle(model, v, None, np.array([0.0, 0.05]))
    assert result.status[0] == "ok"
    assert result.periods[0] <= 250
    expected = 3 * np.pi * distance / 8  # first order: relative error O(distance)
    assert abs(result.amplitude[0, 0] / expected - 1) < 1e-3 + 2 * distance


def test_just_below_v0_the_kick_decays_to_rest_within_a_few_hundred_periods(paper_model):
    # the rest state is stable but the quadratic damper, not the linear rate, sets the decay
    v = np.array([V0 * (1.0 - 2e-3)])
    result = integrate_to_cycle(paper_model, v, None, KICK)
    assert result.status[0] == "no_cycle"
    assert result.periods[0] <= 250
    assert np.all(result.amplitude[0] == 0.0)


def test_a_step_plan_of_many_points_is_the_plans_of_its_parts():
    """What lets a sweep's batches take their plans from the batching's: each point's step,
    scales and group depend on its own matrices alone, a kink's finer steps on its own flag
    (the whole and one part past the 128 matrices where eigenvalues_3 beats LAPACK, two
    parts below it: the plan takes eigenvalues_3 at any size)."""
    from shimmy_cli.models.build import load_model
    from shimmy_cli.solvers.time_domain import step_plan
    from tests.conftest import CONFIGS

    _, model = load_model(CONFIGS / "pivot_freeplay.toml")
    v = np.geomspace(2.0, 2e4, 301)
    a, raw = model.state_matrix(v), model.raw_state_matrix(v)
    large = model.large_amplitude_state_matrix(v)
    kinked = np.arange(v.size) % 3 == 0
    settings = TimeDomainSettings()
    whole = step_plan(a, model.phase_state, settings, 0, raw, large, kinked)
    assert set(whole[2][kinked]) != set(whole[2][~kinked])  # the flags matter here
    for part in (np.arange(0, 301, 2), np.arange(7, 60), np.array([300])):
        flag = kinked[part] if part.size > 1 else bool(kinked[part[0]])
        alone = step_plan(a[part], model.phase_state, settings, 0, raw[part], large[part], flag)
        np.testing.assert_array_equal(alone[1], whole[1][part])
        np.testing.assert_array_equal(alone[2], whole[2][part])
        for key, value in whole[0].items():
            np.testing.assert_array_equal(alone[0][key], value[..., part], err_msg=key)


def _freeplay_gear(stiffness: float, gap: float):
    from shimmy_cli.models.nose_gear import nose_gear_model

    return nose_gear_model(**{**PAPER, "pivot_stiffness": stiffness}, pivot_freeplay=gap)


def test_a_drift_without_its_ratio_does_not_settle():
    # Regression (round 5 R2): where a window's drift stood clear of the noise but its ratio
    # to the window before was not measured, the contraction was taken from the rest state's
    # growth rate (21 /s here, where the cycle contracts by 0.07 a window) and the point
    # settled at its second window, 2.2e-3 off. The reference: shooting's stable orbit.
    from shimmy_cli.solvers.shooting import periodic_orbits

    model, v = _freeplay_gear(2.5e6, 1e-4), 250.0
    orbits, _ = periodic_orbits(model, np.array([v]))
    (k,) = np.flatnonzero(orbits.converged & orbits.stable)
    td = integrate_to_cycle(model, np.array([v]), None, np.array([0.0, 5e-3, 0.0]))
    assert td.status.tolist() == ["ok"]
    np.testing.assert_allclose(td.amplitude[0], orbits.amplitude[k], rtol=1e-3)


@pytest.mark.slow
def test_passing_an_unstable_cycle_is_not_settling():
    # Regression (round 5 R1): the transient lingers about 10 s near this gear's only cycle,
    # which is unstable (shooting's multiplier 1.05; an independent monodromy gives 1.0524),
    # then wanders without settling; the time domain had called the saddle "ok", stable
    from shimmy_cli.solvers.shooting import periodic_orbits

    model, v = _freeplay_gear(2.5e7, 2e-3), 50.0
    orbits, _ = periodic_orbits(model, np.array([v]))
    assert orbits.converged.any() and not orbits.stable[orbits.converged].any()
    td = integrate_to_cycle(model, np.array([v]), None, np.array([0.0, 5e-3, 0.0]))
    assert td.status.tolist() == ["not_converged"]


def test_a_large_cycle_takes_the_steps_its_own_slopes_need():
    # Regression: subcritical.toml's damper slope 2 C |q1'| along its large cycles makes the
    # flow stiffer than the linearization at rest that planned 32 steps a period; the RK4 bias
    # was 3.9e-3 at V = 2.4 (1.2e-3 from 2.05). Settled points whose step does not resolve
    # their cycle's Jacobian now run on with finer steps. The reference: shooting's orbit.
    from shimmy_cli.io.config import load_config
    from shimmy_cli.models.build import build_model
    from shimmy_cli.solvers.shooting import periodic_orbits
    from tests.conftest import CONFIGS

    model = build_model(load_config(CONFIGS / "subcritical.toml").model)
    v = np.array([2.05, 2.4])
    orbits, _ = periodic_orbits(model, v)
    td = integrate_to_cycle(model, v, None, np.array([0.0, 0.0, 1.0, 0.0]))
    assert td.status.tolist() == ["ok", "ok"]
    for i in range(2):
        (k,) = np.flatnonzero(orbits.converged & orbits.stable & (orbits.velocity_index == i))
        # measured 4.7e-5 and 1.3e-5 (3.9e-3 before)
        np.testing.assert_allclose(td.amplitude[i], orbits.amplitude[k], rtol=2e-4)


def test_finer_steps_that_do_not_settle_again_keep_the_coarse_cycle(monkeypatch):
    # a point refined for its cycle's slopes with too few periods left to settle again keeps
    # what the coarse steps settled on, as if it had not been refined (not not_converged)
    import shimmy_cli.solvers.time_domain as td
    from shimmy_cli.io.config import load_config
    from shimmy_cli.models.build import build_model
    from tests.conftest import CONFIGS

    model = build_model(load_config(CONFIGS / "subcritical.toml").model)
    v, x0 = np.array([2.4]), np.array([0.0, 0.0, 1.0, 0.0])
    tight = TimeDomainSettings(max_periods=75.0)  # coarse settles in them, refined not
    refined = integrate_to_cycle(model, v, None, x0, tight)
    monkeypatch.setattr(td, "RESOLUTION_PASSES", 0)
    coarse = integrate_to_cycle(model, v, None, x0, tight)
    assert coarse.status.tolist() == refined.status.tolist() == ["ok"]
    np.testing.assert_array_equal(refined.amplitude, coarse.amplitude)
    np.testing.assert_array_equal(refined.simulated_time, coarse.simulated_time)


_REPELLING = """
[model]
kind = "state-space"
states = ["q_dot", "q", "z"]
mass = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
stiffness = [[1.0, 100.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.2]]
stiffness_velocity = [[-0.01, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -0.001]]
damper_state = "q_dot"
damper_vector = [1.0, 0.0, 0.0]
damper_coefficient = 1.0
"""


def test_a_cycle_that_repels_along_a_divergence_is_not_called_stable():
    # an oscillator with a limit cycle and a lag state z that it drives, whose rest mode
    # 0.001 V - 0.2 grows without oscillating past V = 200: z's mean drifts off too slowly
    # for the windows (-4.5e-5 after 23 s), and the cycle had been called ok, stable. Found
    # by an adversarial round; the references: DOP853 leaves the cycle, shooting's
    # multipliers put it outside the unit circle
    from scipy.integrate import solve_ivp

    from shimmy_cli.io.config import parse_config
    from shimmy_cli.models.build import build_model
    from shimmy_cli.solvers.shooting import periodic_orbits

    model = build_model(parse_config(_REPELLING, source="r.toml").model)
    v, x0 = 250.67, np.array([0.0, 0.01, 0.0])
    result = integrate_to_cycle(model, np.array([v]), None, x0)
    assert result.status[0] in ("diverged", "not_converged"), result.status[0]
    orbits, _ = periodic_orbits(model, np.array([v]))
    assert orbits.converged.any() and np.all(orbits.floquet_max[orbits.converged] > 1.01)
    a, b = model.state_matrix(np.array([v]))[0], model.mass_inverse @ model.elements[0].output

    def rhs(_t, x):
        s = model.elements[0].input @ x
        return a @ x - b * (s * abs(s))

    late = solve_ivp(rhs, (0.0, 300.0), x0, method="DOP853", rtol=1e-10, atol=1e-14)
    assert abs(late.y[2, -1]) > 10 * np.abs(orbits.amplitude[orbits.converged][:, 2]).max()


def test_a_divergence_a_cubic_bounds_settles_on_its_offset_cycle():
    # the repelling gear with a cubic on z (0.05 z^3): the centre cycle still repels, but the
    # cubic bounds the drift and the transient settles on an offset cycle that attracts. The
    # first check finds the centre cycle repelling; once the windows see the point move
    # again its next settling is checked anew (a review found it refused for good:
    # not_converged after 4,000 periods). Reference: DOP853 on that cycle
    from scipy.integrate import solve_ivp

    from shimmy_cli.io.config import parse_config
    from shimmy_cli.models.build import build_model

    text = _REPELLING + (
        '[[model.elements]]\nname = "z_cubic"\nlaw = "cubic"\ninput = "z"\n'
        "output = [0.0, 0.0, 1.0]\ncoefficient = 0.05\n"
    )
    model = build_model(parse_config(text, source="c.toml").model)
    v, x0 = 230.0, np.array([0.0, 0.01, 0.0])
    result = integrate_to_cycle(model, np.array([v]), None, x0)
    assert result.status[0] == "ok"
    a = model.state_matrix(np.array([v]))[0]
    damper, cubic = model.elements

    def rhs(_t, x):
        s, z = damper.input @ x, cubic.input @ x
        return a @ x - model.mass_inverse @ (
            damper.output * s * abs(s) + cubic.output * 0.05 * z**3
        )

    # the transient reaches its cycle (z's mean -0.774) by ~500 s; the time domain's Newton
    # solves that cycle where the transient is still on its way
    period = 2 * np.pi / float(result.omega[0])
    t = np.linspace(600.0 - period, 600.0, 2001)
    ref = solve_ivp(rhs, (0.0, 600.0), x0, method="DOP853", rtol=1e-9, atol=1e-12, t_eval=t)
    assert abs(ref.y[2].mean()) > 0.5  # an offset cycle, not the centre one
    amplitude = 0.5 * (ref.y.max(axis=1) - ref.y.min(axis=1))
    np.testing.assert_allclose(result.amplitude[0], amplitude, rtol=1e-4)
