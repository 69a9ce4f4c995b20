"""Shooting: orbits against tight-tolerance solve_ivp, Floquet stability, both branches, folds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import shimmy_cli.solvers.shooting as shooting_module
from shimmy_cli.io.config import load_config, parse_config
from shimmy_cli.models.build import build_model
from shimmy_cli.models.nose_gear import nose_gear_model
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.harmonic_balance import harmonic_balance
from shimmy_cli.solvers.shooting import ShootingSettings, periodic_orbits, shoot
from shimmy_cli.solvers.time_domain import integrate_to_cycle
from tests.conftest import CONFIGS, PAPER
from tests.test_element_configs import LEGACY_DAMPER, STATE_SPACE_TOML


@pytest.fixture(scope="module")
def subcritical() -> ShimmyModel:
    return build_model(load_config(CONFIGS / "subcritical.toml").model)


def rhs_of(model: ShimmyModel, velocity: float):
    a = model.state_matrix(velocity)
    b = -model.damper_coefficient * model.mass_inverse @ model.damper_vector
    m = model.damper_state

    def rhs(_t, x):
        return a @ x + b * (np.sign(x[m]) * x[m] ** 2)

    return rhs


def dop853_period(model, velocity, x0, period, **kw):
    return solve_ivp(
        rhs_of(model, velocity), (0, period), x0, method="DOP853", rtol=1e-12, atol=1e-15,
        dense_output=True, **kw,
    )  # fmt: skip


@pytest.mark.parametrize("velocity", [197.0, 200.0, 600.0, 1500.0, 5900.0, 5940.0])
def test_orbit_against_dop853(paper_model, velocity):
    orbits, _ = periodic_orbits(paper_model, np.array([velocity]))
    assert orbits.converged.tolist() == [True]
    x0, period = orbits.initial_state[0], orbits.period[0]
    sol = dop853_period(paper_model, velocity, x0, period)
    x = sol.sol(np.linspace(0, period, 20001))
    ref = (x.max(axis=1) - x.min(axis=1)) / 2
    # the independent integration returns to its start after one period ...
    assert np.all(np.abs(sol.y[:, -1] - x0) < 2e-5 * ref)
    # ... and its amplitudes agree to 0.01 %
    np.testing.assert_allclose(orbits.amplitude[0], ref, rtol=1e-4)


def test_floquet_multipliers_against_finite_differences(paper_model):
    v = 600.0
    orbits, _ = periodic_orbits(paper_model, np.array([v]))
    x0, period = orbits.initial_state[0], orbits.period[0]
    eps = 1e-6 * np.abs(x0).max()
    cols = []
    for j in range(3):
        step = np.zeros(3)
        step[j] = eps
        plus, minus = (
            dop853_period(paper_model, v, x0 + s, period).y[:, -1] for s in (step, -step)
        )
        cols.append((plus - minus) / (2 * eps))
    mu = np.linalg.eigvals(np.array(cols).T)
    trivial = np.argmin(np.abs(mu - 1))
    assert abs(mu[trivial] - 1) < 1e-5
    assert orbits.trivial_error[0] < 1e-5
    ref_max = np.abs(np.delete(mu, trivial)).max()
    assert orbits.floquet_max[0] == pytest.approx(ref_max, rel=1e-4)
    assert orbits.stable[0]


def test_transient_started_on_a_stable_orbit_stays(paper_model):
    orbits, _ = periodic_orbits(paper_model, np.array([900.0]))
    r = integrate_to_cycle(
        paper_model,
        np.array([900.0]),
        np.array([PAPER["damper_coefficient"]]),
        orbits.initial_state,
    )
    assert r.status[0] == "ok"
    np.testing.assert_allclose(r.amplitude[0], orbits.amplitude[0], rtol=1e-4)
    assert r.omega[0] == pytest.approx(orbits.omega[0], rel=1e-5)


def test_subcritical_has_both_branches(subcritical):
    orbits, _ = periodic_orbits(subcritical, np.array([1.8]))
    assert orbits.converged.tolist() == [True, True]
    small, large = orbits.amplitude[:, 0]
    assert small < large
    assert orbits.stable.tolist() == [False, True]
    assert orbits.floquet_max[0] > 1 > orbits.floquet_max[1]


@pytest.mark.parametrize("factor, grows", [(1.001, True), (0.999, False)])
def test_transient_started_just_off_the_unstable_orbit_leaves_it(subcritical, factor, grows):
    orbits, _ = periodic_orbits(subcritical, np.array([1.8]))
    x0, period = orbits.initial_state[0], orbits.period[0]
    sol = dop853_period(subcritical, 1.8, x0 * factor, 80 * period)
    late = sol.sol(np.linspace(78 * period, 80 * period, 4001))
    amp = (late.max(axis=1) - late.min(axis=1)) / 2
    ratio = amp[0] / orbits.amplitude[0, 0]
    # a 0.1 % offset has grown by far more than 0.1 %: outward to the large cycle, inward to rest
    assert (ratio > 1.05) if grows else (ratio < 0.95)


def test_fold_is_found_between_the_branches(subcritical):
    v = np.linspace(1.40, 1.52, 25)
    orbits, folds = periodic_orbits(subcritical, v)
    assert len(folds) == 1
    lo, hi = folds[0]
    assert hi - lo == pytest.approx(0.005)
    ok = orbits.converged
    # no orbit below the fold, two above it (one stable, one unstable)
    assert np.all(orbits.velocity[ok] >= hi)
    at_hi = ok & (orbits.velocity == hi)
    assert sorted(orbits.stable[at_hi].tolist()) == [False, True]
    # harmonic balance puts its fold lower: those guesses fail, with a reason
    failed = ~ok
    assert failed.any() and all(isinstance(r, str) and r for r in orbits.reason[failed])


def test_continuation_traces_a_branch_from_one_guess(paper_model, monkeypatch):
    v = np.linspace(300.0, 1200.0, 10)
    full = harmonic_balance(paper_model, v)

    def first_only(model, velocities, cd=None):
        hb = full
        keep = hb.velocity_index == 0
        return type(hb)(
            *(getattr(hb, f)[keep] for f in hb.__dataclass_fields__ if f != "damper_coefficient"),
            hb.damper_coefficient,
        )

    monkeypatch.setattr(shooting_module, "harmonic_balance", first_only)
    orbits, _ = periodic_orbits(paper_model, v)
    assert orbits.converged.all() and orbits.velocity_index.tolist() == list(range(10))
    monkeypatch.undo()
    direct, _ = periodic_orbits(paper_model, v)
    np.testing.assert_allclose(orbits.amplitude, direct.amplitude, rtol=1e-7)


def test_failure_is_reported_with_its_reason(paper_model):
    hb = harmonic_balance(paper_model, np.array([600.0]))
    r = shoot(
        paper_model, hb.velocity, hb.mode_shape.imag * 3.0, 2 * np.pi / hb.omega,
        settings=ShootingSettings(max_iterations=1),
    )  # fmt: skip
    assert not r.converged[0]
    assert np.all(np.isnan(r.amplitude[0]))
    assert "no convergence in 1 Newton iterations" in r.reason[0]


def test_sweep_shooting_rows_scale_with_damper_and_match_time_domain(tmp_path):
    from shimmy_cli.io.config import parse_config
    from shimmy_cli.studies.sweep import plan_sweep, run_sweep

    base = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
    cfg = parse_config(
        base + "[sweep]\nvelocity = [150.0, 400.0, 1200.0]\ndamper_coefficient = [1134.0, 4536.0]\n"
        "methods = ['time_domain', 'shooting']\n[time_domain]\ndamper_scaling = false\n",
        source="t.toml",
    )
    model = build_model(cfg.model)
    frame = run_sweep(model, plan_sweep(cfg, model))
    sh, td = frame[frame.method == "shooting"], frame[frame.method == "time_domain"]
    assert sh.status.tolist() == td.status.tolist() == ["no_cycle", "ok", "ok"] * 2
    np.testing.assert_allclose(sh.amp_theta, td.amp_theta, rtol=2e-4)
    ok = sh[sh.status == "ok"]
    assert (ok.floquet_max < 1).all() and (ok.floquet_trivial_error < 1e-5).all()
    assert (ok.newton_iterations >= 1).all() and ok.reason.isna().all()
    assert set(ok.stability) == {"stable"}


def test_subcritical_sweep_reports_the_fold(tmp_path):
    from shimmy_cli.cli import main as app
    from shimmy_cli.io.table import read_metadata
    from tests.clirunner import CliRunner

    out = tmp_path / "sub.parquet"
    result = CliRunner().invoke(
        app, ["sweep", str(CONFIGS / "subcritical.toml"), "-o", str(out), "--methods", "shooting"]
    )
    assert result.exit_code == 0, result.stderr
    assert "fold: a stable and an unstable cycle meet between V = 1.45 and 1.5" in result.stderr
    assert read_metadata(out)["folds"] == [[1.45, 1.5]]


@pytest.mark.parametrize(
    "config, criticality",
    [("nose_gear.toml", "supercritical"), ("subcritical.toml", "subcritical")],
)
def test_critical_speed_verify(config, criticality):
    import json

    from shimmy_cli.cli import main as app
    from tests.clirunner import CliRunner

    result = CliRunner().invoke(
        app, ["critical-speed", str(CONFIGS / config), "--verify", "--json"]
    )
    assert result.exit_code == 0, result.stderr
    for crossing in json.loads(result.stdout)["crossings"]:
        ver = crossing["verification"]
        assert crossing["criticality"] == criticality
        assert ver["agrees"] is True
        assert ver["stability"] == ("stable" if criticality == "supercritical" else "unstable")
        # 0.5 % from V0 the first-order amplitude is already close to the orbit's
        for state, amp in ver["amplitude"].items():
            assert amp == pytest.approx(ver["predicted_amplitude"][state], rel=0.1)


def test_sweep_branches_are_ranks_within_each_velocity():
    from shimmy_cli.io.config import parse_config
    from shimmy_cli.studies.sweep import plan_sweep, run_sweep

    text = (CONFIGS / "subcritical.toml").read_text().split("[sweep]")[0]
    cfg = parse_config(
        text
        + "[sweep]\nvelocity = { start = 1.40, stop = 1.52, num = 25 }\nmethods = ['shooting']\n",
        source="t.toml",
    )
    model = build_model(cfg.model)
    frame = run_sweep(model, plan_sweep(cfg, model))
    assert not frame.duplicated(["V", "Cd", "method", "branch"]).any()
    for _, group in frame.groupby("V"):
        assert sorted(group.branch) == list(range(len(group)))
        ok = group[group.status == "ok"]
        assert (np.diff(ok.sort_values("branch").amp_q1_dot) > 0).all()
    assert frame.attrs["folds"] == [(1.47, 1.475)]


def _near_neutral_oscillator() -> ShimmyModel:
    """x'' + (1 - V / 100) x' + x + |x'| x' = 0: V0 = 100, and one harmonic of
    |v| v (8 a^2 / (3 pi)) gives the cycle a_v = 3 pi (V / 100 - 1) / 8 to first order."""
    return ShimmyModel.from_damper(
        np.eye(2), np.array([[1.0, 1.0], [-1.0, 0.0]]), np.array([[-0.01, 0.0], [0.0, 0.0]]),
        np.array([1.0, 0.0]), 0, 1.0, ("v", "x"), 1,
    )  # fmt: skip


@pytest.mark.parametrize("distance", [1e-9, 1e-7, 1e-5, 1e-3])
def test_a_nearly_neutral_orbit_is_accepted_only_with_its_right_amplitude(distance):
    # Near V0 the return map is within 2 sigma T of the identity, so a residual of 1e-9
    # admitted orbits of half the amplitude; the Newton step now bounds the error instead.
    model = _near_neutral_oscillator()
    v = 100.0 * (1.0 + distance)
    expected = 3 * np.pi * distance / 8
    guesses = np.array([[0.0, f * expected] for f in (0.5, 1.0, 1.25)])
    r = shoot(model, np.full(3, v), guesses, np.full(3, 2 * np.pi))
    got = r.amplitude[r.converged, 0]
    # first-order closed form: relative error O(distance); the orbit itself to 1e-7 / (2 sigma T)
    assert np.all(np.abs(got / expected - 1) < 1e-3 + 2 * distance), (got, expected)
    if distance >= 1e-5:
        assert r.converged.all()


def test_no_orbit_of_nonzero_amplitude_exactly_at_v0():
    model = _near_neutral_oscillator()
    r = shoot(model, np.full(2, 100.0), np.array([[0.0, 1e-9], [0.0, 1e-6]]), np.full(2, 2 * np.pi))
    assert not r.converged.any()
    assert all("nearly neutral" in reason or "collapsed" in reason for reason in r.reason)


@pytest.mark.parametrize(
    "config",
    sorted(CONFIGS.glob("*.toml")) + sorted((CONFIGS.parent / "tests" / "data").glob("*.toml")),
    ids=lambda path: path.name,
)
def test_one_point_plan_equals_the_batched_plan(config):
    # continuation's step plan of one orbit (Python floats, one eigenvalue call) against the
    # batched numpy plan shooting takes, over V, T and orbit sizes from 1e-6 to 1e4 (and
    # none, an infinite and a NaN one; T infinite, 0 and NaN)
    from shimmy_cli.models.batch import ElementBatch
    from shimmy_cli.models.build import load_model
    from shimmy_cli.solvers.linear import neutral_mode_count
    from shimmy_cli.solvers.shooting import OnePointPlan, _half_period_steps

    cfg, model = load_model(config)
    settings, elements = ShootingSettings(), ElementBatch.from_model(model, 1)
    lo, hi = cfg.critical_speed.velocity_range
    neutral = neutral_mode_count(model, np.array([lo]))
    plan = OnePointPlan(model, settings, elements, neutral)
    rng = np.random.default_rng(7)
    sizes = [None, np.full(model.n_states, np.inf), np.full(model.n_states, np.nan)]
    sizes += [np.exp(rng.uniform(-14, 9, model.n_states)) for _ in range(57)]
    periods = [np.inf, 0.0, np.nan] + [None] * 57  # else drawn
    for amplitude, period in zip(sizes, periods, strict=True):
        v = float(np.exp(rng.uniform(np.log(max(lo, 1e-3)), np.log(hi))))
        t = float(np.exp(rng.uniform(np.log(1e-3), np.log(10.0)))) if period is None else period
        with np.errstate(all="ignore"):  # the batched plan's inf and NaN orbits warn
            batched = _half_period_steps(
                model, np.array([v]), np.array([t]), settings, elements, neutral,
                None if amplitude is None else amplitude[None, :],
            )  # fmt: skip
        assert plan.half_period_steps(v, t, amplitude) == int(batched[0]), (v, t, amplitude)


# the paper's gear as matrices with a friction element {law} on theta_dot, at 400 in/s
_SWIVEL_FRICTION = (
    STATE_SPACE_TOML
    + LEGACY_DAMPER
    + '[[model.elements]]\nname = "fr"\ninput = "theta_dot"\noutput = [1.0, 0.0, 0.0]\n{law}\n'
    + "[critical_speed]\nvelocity_range = [1.0, 10000.0]\n"
    + '[sweep]\nvelocity = [400.0]\nmethods = ["shooting"]\n'
)


def test_a_steep_laws_multipliers_are_resolved_whatever_its_form(tmp_path):
    """Friction on the paper's gear at 400 in/s: rest is stable and so is the large cycle,
    so the small cycle between them is unstable. Written as an expression, or with a
    regularization of 1e-5 (cycles within ~1e-9), the default steps had missed the slope's
    spike: multipliers 0.65-0.75 (the trivial one 0.16 off 1), the unstable cycle called
    stable. Now the steps double until the trivial multiplier is within 1e-2 of 1, and the
    forms agree with the built-in law's multipliers (held to DOP853's in
    test_element_methods)."""
    import shimmy_cli as shimmy

    laws = [
        'law = "coulomb"\nforce = 200.0\nregularization = 0.001',
        'law = "expression"\nexpression = "200.0*tanh(s/0.001)"',  # the same law
        'law = "coulomb"\nforce = 200.0\nregularization = 1e-5',
    ]
    tables = []
    for i, law in enumerate(laws):
        config = tmp_path / f"friction{i}.toml"
        config.write_text(_SWIVEL_FRICTION.format(law=law))
        table = shimmy.sweep(config).sort_values("amp_theta")
        assert list(table.status) == ["ok", "ok"], law
        assert list(table.stability) == ["unstable", "stable"], law
        tables.append(table)
    for table in tables[1:]:
        np.testing.assert_allclose(table.amp_theta, tables[0].amp_theta, rtol=1e-4)
        np.testing.assert_allclose(table.floquet_max, tables[0].floquet_max, atol=2e-3)


def test_a_time_domain_point_short_of_max_periods_says_how_many_it_had(tmp_path):
    """A friction regularized at 1e-5 refines the time domain's step past 8x, so the point
    gets proportionally fewer periods than max_periods; its reason had blamed V0's nearness
    (this V is twice V0) and quoted the 4000 periods it never had."""
    import shimmy_cli as shimmy

    config = tmp_path / "friction.toml"
    law = 'law = "coulomb"\nforce = 200.0\nregularization = 1e-5'
    config.write_text(_SWIVEL_FRICTION.format(law=law).replace('"shooting"', '"time_domain"'))
    (row,) = shimmy.sweep(config).itertuples()
    assert row.status == "not_converged"
    assert row.periods < 4000
    assert f"within the {row.periods:.0f} periods its step allows" in row.reason
    assert "V0" not in row.reason


@pytest.mark.slow
def test_stiff_pivot_freeplay_orbit_found_from_a_relaxed_seed():
    # A pivot spring 20x the paper's behind a 5e-4 rad freeplay: one harmonic of its cycle is
    # 7 % off in Omega and 40 % in theta' (the spring's impacts), out of Newton's reach.
    # Its flow runs toward the stable cycle, and Newton solves the orbit from there.
    gap, kt, cd = 5e-4, 5e7, PAPER["damper_coefficient"]
    model = nose_gear_model(**{**PAPER, "pivot_stiffness": kt}, pivot_freeplay=gap)
    orbits, _ = periodic_orbits(model, np.array([50.0, 200.0]))
    (k,) = np.flatnonzero(orbits.converged)
    assert orbits.velocity[k] == 200.0 and orbits.stable[k]
    a, b = model.raw_state_matrix(200.0), model.mass_inverse @ np.eye(3)[0]

    def rhs(_t, x):
        w, th, _ = x
        spring = kt * (th - gap * np.sign(th)) if abs(th) > gap else 0.0
        return a @ x - b * (cd * w * abs(w) + spring)

    x0, period = orbits.initial_state[k], orbits.period[k]
    sol = solve_ivp(rhs, (0.0, period), x0, method="DOP853", rtol=1e-12, atol=1e-15,
                    dense_output=True)  # fmt: skip
    # periodic in an independent integrator (measured 1.8e-5, 3e-8, 4e-6 of each state's
    # amplitude: RK4's error), its extremes the orbit's amplitude (measured 3.5e-5 off; theta
    # 5.8556e-4, as a 60-period DOP853 transient settles to)
    assert np.all(np.abs(sol.y[:, -1] - x0) < 1e-4 * orbits.amplitude[k])
    x = sol.sol(np.linspace(0.0, period, 20001))
    np.testing.assert_allclose(np.abs(x).max(axis=1), orbits.amplitude[k], rtol=1e-4)
    # at 50 in/s the motion does not settle (DOP853: periods 0.11-0.19 s over 100 periods):
    # no orbit, and its reason does not blame V0, where the residual is far from small
    (j,) = np.flatnonzero(~orbits.converged)
    assert orbits.velocity[j] == 50.0 and "V0" not in orbits.reason[j]


@pytest.mark.parametrize(
    ("friction", "velocity"),
    [(None, 60.0), pytest.param(150.0, 150.0, marks=pytest.mark.slow)],  # 8 s: slow tier
    ids=["freeplay", "with-friction"],
)
def test_a_stable_cycle_far_from_its_harmonic_balance_is_found(friction, velocity):
    # Regression (round 5 R6): one harmonic of these cycles is 10-11 % off in frequency. The
    # relaxed seed's period had been measured over its last two guessed periods, which held
    # one rise of x_m only: Newton started 11 % off in T and failed, silently where another
    # (unstable) orbit was found. The reference: the time domain, a second method (DOP853
    # transients, measured: theta 2.5775e-3 at 8.078 Hz; 2.5654e-3 at 8.413 Hz).
    text = (Path(__file__).parent / "data" / "saturation_freeplay.toml").read_text()
    if friction is not None:
        text = text.replace("force = 1000.0", "force = 40.0") + (
            '\n[[model.elements]]\nname = "swivel_friction"\nlaw = "coulomb"\n'
            f'input = "theta_dot"\noutput = [1.0, 0.0, 0.0]\nforce = {friction}\n'
            "regularization = 0.001\n"
        )
    model = build_model(parse_config(text).model)
    orbits, _ = periodic_orbits(model, np.array([velocity]))
    (k,) = np.flatnonzero(orbits.converged & orbits.stable)
    td = integrate_to_cycle(model, np.array([velocity]), None, np.array([0.0, 5e-3, 0.0]))
    assert td.status.tolist() == ["ok"]
    np.testing.assert_allclose(orbits.amplitude[k], td.amplitude[0], rtol=1e-3)
    assert orbits.omega[k] == pytest.approx(td.omega[0], rel=1e-4)


def test_an_orbit_run_several_times_is_not_a_second_cycle():
    # Regression (round 5 R4): from harmonic balance's small unstable cycle Newton closed the
    # stable 9.5 Hz orbit after five turns (T = 5 x 0.1052064 to 1e-7, its multiplier the
    # one-turn's to the fifth, 0.441^5), and it was listed as a second stable cycle at
    # 1.9 Hz. The reference for the one stable cycle: the time domain.
    model = nose_gear_model(
        **PAPER, pivot_freeplay=0.001, swivel_friction={"force": 100.0, "regularization": 0.001}
    )
    orbits, _ = periodic_orbits(model, np.array([100.0]))
    stable = np.flatnonzero(orbits.converged & orbits.stable)
    assert stable.size == 1
    td = integrate_to_cycle(model, np.array([100.0]), None, np.array([0.0, 5e-3, 0.0]))
    assert orbits.omega[stable[0]] == pytest.approx(td.omega[0], rel=1e-4)
    np.testing.assert_allclose(orbits.amplitude[stable[0]], td.amplitude[0], rtol=1e-3)


_MICRO_RAD = """
[model]
kind = "state-space"
states = ["theta_dot", "theta", "y"]
mass = [[189e-6, 2268.0, 0.0], [0.0, 0.0, 10.24], [0.0, 1.0, 0.0]]
stiffness = [[0.0, 2104195.4934375, -99436.6953125], [0.0, 0.0, 0.0], [-1e-6, 0.0, 0.0]]
stiffness_velocity = [[0.0, 0.0, 0.0], [0.0, 13.96, 1.0], [0.0, 0.0, 0.0]]
damper_state = "theta_dot"
damper_vector = [1.0, 0.0, 0.0]
damper_coefficient = 2.268e-9
output_state = "theta"
"""


def test_a_phase_state_in_units_far_from_the_others_converges_as_in_its_own():
    # nose_gear_state_space.toml with theta_dot in micro-rad/s (M and K's first column /1e6,
    # C_d / 1e12): x_m(0) = 0 by the phase condition, and its residual had been held to the
    # other states' size at t = 0, 1e8 below its own, where rounding alone passes the
    # tolerance (an adversarial round: a third of a 300-point sweep not_converged). The gear
    # in its own units is the reference: the same orbits, theta_dot 1e6 times
    from tests.conftest import CONFIGS

    plain = build_model(load_config(CONFIGS / "nose_gear_state_space.toml").model)
    scaled = build_model(parse_config(_MICRO_RAD, source="micro.toml").model)
    v = np.linspace(200.0, 1500.0, 20)
    want, _ = periodic_orbits(plain, v)
    got, _ = periodic_orbits(scaled, v)
    assert want.converged.all() and got.converged.all()
    order_w, order_g = np.argsort(want.velocity), np.argsort(got.velocity)
    np.testing.assert_allclose(
        got.amplitude[order_g] / [1e6, 1.0, 1.0], want.amplitude[order_w], rtol=1e-7
    )
