"""The compiled time-domain kernels against the numpy steps they replace (the same arithmetic:
equal to 1e-12), for every force law, and the expression law's stack machine against the
formula's own numpy evaluation."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shimmy_cli.expressions import Formula
from shimmy_cli.models.batch import ElementBatch
from shimmy_cli.models.build import load_model
from shimmy_cli.models.elements import Element
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers import kernels, window_source
from shimmy_cli.solvers.time_domain import (
    _judge,
    _rk4_coefficients,
    _rk4_steps,
    integrate_to_cycle,
    time_history,
)
from tests.conftest import CONFIGS

DATA = Path(__file__).resolve().parent / "data"


def _both(monkeypatch, run):
    monkeypatch.setenv("SHIMMY_KERNELS", "numpy")
    slow = run()
    monkeypatch.setenv("SHIMMY_KERNELS", "numba")
    fast = run()
    return slow, fast


def _expression_gear() -> ShimmyModel:
    """The paper's gear with its damper written as an expression law (C s |s|, C = 2268)."""
    _, model = load_model(CONFIGS / "nose_gear.toml")
    damper = model.elements[0]
    law = Element(
        "damper", "expression", {"expression": "2268 * s * abs(s) + 0 * sinh(s) ** 3"},
        damper.input, damper.output,
    )  # fmt: skip
    return ShimmyModel(
        model.mass, model.stiffness, model.stiffness_velocity, (law,), model.states,
        model.output_state, model.kind, None,
    )  # fmt: skip


CASES = [
    ("nose_gear.toml", [180.0, 200.0, 600.0, 1500.0]),
    ("pivot_freeplay.toml", None),
    ("swivel_friction.toml", None),
    ("tire_saturation.toml", None),
    ("two_dampers.toml", None),
    ("subcritical.toml", [1.3, 1.6, 2.5]),
]


@pytest.mark.parametrize("config, velocities", CASES)
def test_kernel_cycles_equal_the_numpy_steps(monkeypatch, config, velocities):
    cfg, model = load_model(CONFIGS / config)
    v = np.array(velocities or np.linspace(*cfg.critical_speed.velocity_range, 5)[1:4])
    x0 = np.zeros(model.n_states)
    x0[model.output_state] = 1e-3
    slow, fast = _both(monkeypatch, lambda: integrate_to_cycle(model, v, None, x0))
    assert list(slow.status) == list(fast.status)
    np.testing.assert_allclose(fast.amplitude, slow.amplitude, rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(fast.omega, slow.omega, rtol=1e-12, atol=0.0)
    np.testing.assert_array_equal(fast.simulated_time, slow.simulated_time)


def test_expression_law_in_the_kernel_equals_the_quadratic_law(monkeypatch):
    _, model = load_model(CONFIGS / "nose_gear.toml")
    v = np.array([250.0, 600.0])
    x0 = np.array([0.0, 1e-3, 0.0])
    monkeypatch.setenv("SHIMMY_KERNELS", "numba")
    plain = integrate_to_cycle(model, v, None, x0)
    written = integrate_to_cycle(_expression_gear(), v, None, x0)
    assert list(written.status) == ["ok", "ok"]
    np.testing.assert_allclose(written.amplitude, plain.amplitude, rtol=1e-12)


@pytest.mark.parametrize("config", ["nose_gear.toml", "pivot_freeplay.toml", "two_dampers.toml"])
def test_recorded_samples_equal_the_numpy_stepper(config):
    cfg, model = load_model(CONFIGS / config)
    p = 3
    v = np.linspace(*cfg.critical_speed.velocity_range, p + 2)[1:-1]
    elements = ElementBatch.from_model(model, p)
    a = np.ascontiguousarray(np.transpose(model.raw_state_matrix(v), (1, 2, 0)))
    b = np.ascontiguousarray(np.transpose(elements.directions, (2, 1, 0)))
    h = 2 * np.pi / 64 / np.abs(np.linalg.eigvals(model.state_matrix(v))).max(axis=1)
    coef = {"a": a, "b": b, **_rk4_coefficients(a, b, h, elements.inputs)}
    for j, values in enumerate(elements.parameters):
        for key, value in values.items():
            coef[f"law{j}:{key}"] = value
    steps, n = 400, model.n_states
    buf = np.empty((steps + 1, n, p))
    buf[0] = 1e-2 * np.arange(1, n + 1)[:, None]
    dbuf = np.empty_like(buf)
    _rk4_steps(coef, buf, dbuf, elements)
    samples, slopes = np.empty_like(buf), np.empty_like(buf)
    kernels.window(
        coef, kernels.law_arrays(elements, p), buf[0], h, np.zeros(p), model.phase_state, steps,
        samples, slopes,
    )  # fmt: skip
    scale = np.abs(buf).max()
    np.testing.assert_allclose(samples, buf, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(slopes, dbuf, rtol=1e-11, atol=1e-13 * np.abs(dbuf).max())


def test_time_history_is_the_same_either_way(monkeypatch):
    _, model = load_model(CONFIGS / "swivel_friction.toml")
    slow, fast = _both(
        monkeypatch, lambda: time_history(model, 600.0, None, np.array([0, 1e-3, 0.0]), 0.5)[1]
    )
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-13 * np.abs(slow).max())


def _program_value(formula: Formula, s: np.ndarray) -> np.ndarray:
    batch = ElementBatch(
        np.ones((1, 1)), np.ones((s.size, 1, 1)), ("expression",), ({},),
        ((formula.text, {}),), (None,),
    )  # fmt: skip
    laws = kernels.law_arrays(batch, s.size)
    stack = np.empty(laws["ops"].shape[1])
    return np.array(
        [
            kernels._unit(6, 0, 0, float(x), laws["params"], laws["ops"], laws["consts"], stack)
            for x in s
        ]
    )


ODD_LAWS = [
    "s * abs(s)",
    "2.5 * s ** 3 - s / (1 + s * s)",
    "tanh(3 * s) + atan(s) - sinh(s)",
    "sign(s) * sqrt(abs(s)) * exp(-abs(s))",
    "sign(s) * log(1 + abs(s)) + sin(s) * cos(s)",
    "-(-s) ** 3 / 4 + s ** 5",
    "sign(s) * abs(s) ** 1.5",
]


@settings(max_examples=60, deadline=None)
@given(
    law=st.sampled_from(ODD_LAWS),
    s=st.lists(st.floats(-50, 50, allow_nan=False), min_size=1, max_size=6),
)
def test_expression_program_equals_the_formula(law, s):
    formula = Formula(law, "s", {})
    values = np.array(s)
    expected = formula(values)
    got = _program_value(formula, values)
    np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-300)


@pytest.mark.parametrize(
    "config", ["nose_gear.toml", "pivot_freeplay.toml", "swivel_friction.toml", "two_dampers.toml"]
)
def test_shooting_flow_in_the_kernel_equals_the_numpy_flow(monkeypatch, config):
    from shimmy_cli.solvers.shooting import periodic_orbits

    cfg, model = load_model(CONFIGS / config)
    lo, hi = cfg.critical_speed.velocity_range
    v = np.linspace(lo, hi, 30)[3:12]
    slow, fast = _both(monkeypatch, lambda: periodic_orbits(model, v)[0])
    np.testing.assert_array_equal(slow.converged, fast.converged)
    np.testing.assert_array_equal(slow.newton_iterations, fast.newton_iterations)
    ok = slow.converged
    np.testing.assert_allclose(fast.amplitude[ok], slow.amplitude[ok], rtol=1e-11)
    np.testing.assert_allclose(fast.floquet_max[ok], slow.floquet_max[ok], rtol=1e-9)


def test_an_expression_law_in_the_shooting_kernel(monkeypatch):
    from shimmy_cli.solvers.shooting import periodic_orbits

    _, model = load_model(CONFIGS / "nose_gear.toml")
    v = np.array([300.0, 600.0])
    monkeypatch.setenv("SHIMMY_KERNELS", "numba")
    plain = periodic_orbits(model, v)[0]
    written = periodic_orbits(_expression_gear(), v)[0]
    assert written.converged.all()
    np.testing.assert_allclose(written.amplitude, plain.amplitude, rtol=1e-10)
    np.testing.assert_allclose(written.floquet_max, plain.floquet_max, rtol=1e-8)


@pytest.mark.parametrize("config", ["subcritical.toml", "two_dampers.toml", "pivot_freeplay.toml"])
def test_continuation_flow_in_the_kernel_equals_the_numpy_flow(monkeypatch, config):
    """The continuation flows two points of one model (V and V + dV): the kernel takes the
    laws' parameters of the first (a power law's exponent was once taken for both)."""
    from shimmy_cli.solvers.shooting import _flow

    _, model = load_model(CONFIGS / config)
    a0 = -model.mass_inverse @ model.stiffness
    a1 = -model.mass_inverse @ model.stiffness_velocity
    elements = ElementBatch.from_model(model, 2)
    x0 = np.zeros((model.n_states, 2))
    x0[0] = 0.3
    vel, h = np.array([1.7, 1.7001]), np.full(2, 2e-3)
    slow, fast = _both(monkeypatch, lambda: _flow(a0, a1, vel, elements, x0, h, 40, {}))
    for s, f in zip(slow, fast, strict=True):
        np.testing.assert_allclose(f, s, rtol=1e-12, atol=1e-14 * np.abs(s).max())


def test_the_near_v0_polish_is_the_same_either_way(monkeypatch):
    """Newton's polish of a slow approach (time_domain._polish) flows each point's own
    matrices: compiled (kernels.flow) and numpy (_variational_flow) alike."""
    _, model = load_model(CONFIGS / "nose_gear.toml")
    v = np.array([196.5, 197.0, 198.5])
    kick = np.array([0.0, 1e-3, 0.0])
    slow, fast = _both(monkeypatch, lambda: integrate_to_cycle(model, v, None, kick))
    np.testing.assert_array_equal(slow.status, fast.status)
    assert (slow.periods < 250).all()
    np.testing.assert_allclose(fast.amplitude, slow.amplitude, rtol=1e-10)
    np.testing.assert_allclose(fast.omega, slow.omega, rtol=1e-12)


THREE_KINKS = Path(__file__).parent / "data" / "three_kinked_laws.toml"


def test_three_kinked_laws_split_alike_either_way(monkeypatch):
    """Two freeplays and a regularized power damper: numpy's and the compiled flow split
    the same steps at the same kinks, and the time domain runs a per-point regularization
    on numpy's steps (it once raised on the truth value of an array)."""
    from shimmy_cli.solvers.shooting import _flow

    _, model = load_model(THREE_KINKS)
    a0 = -model.mass_inverse @ model.stiffness
    a1 = -model.mass_inverse @ model.stiffness_velocity
    elements = ElementBatch.from_model(model, 5)
    x0 = np.zeros((model.n_states, 5))
    x0[2] = np.linspace(0.2, 1.0, 5)
    vel, h = np.linspace(1.5, 3.0, 5), np.full(5, 5e-3)
    slow, fast = _both(monkeypatch, lambda: _flow(a0, a1, vel, elements, x0, h, 400, {}))
    for s, f in zip(slow, fast, strict=True):
        np.testing.assert_allclose(f, s, rtol=1e-12, atol=1e-13 * np.abs(s).max())
    v = np.array([1.5, 2.2, 3.0])
    kick = np.array([0.0, 0.0, 0.5, 0.0])
    slow, fast = _both(monkeypatch, lambda: integrate_to_cycle(model, v, None, kick))
    np.testing.assert_array_equal(slow.status, fast.status)
    np.testing.assert_allclose(fast.amplitude, slow.amplitude, rtol=1e-10)


@pytest.mark.parametrize("config", ["subcritical.toml", "two_dampers.toml", "tire_saturation.toml"])
def test_the_compiled_corrector_takes_numpy_s_newton_steps(monkeypatch, config):
    """kernels.arclength_newton is continuation's Newton corrector compiled: from the same
    predicted point it takes the same iterations to the same orbit as the numpy one."""
    from shimmy_cli.solvers import continuation
    from shimmy_cli.solvers.shooting import ShootingSettings, periodic_orbits

    cfg, model = load_model(CONFIGS / config)
    lo, hi = cfg.critical_speed.velocity_range
    v = np.linspace(lo, hi, 30)[3:12]
    orbits, _ = periodic_orbits(model, v)
    k = int(np.flatnonzero(orbits.converged)[0])
    settings = continuation.ContinuationSettings(tol=1e-10)
    runs = []
    for engine in ("numpy", "numba"):
        monkeypatch.setenv("SHIMMY_KERNELS", engine)
        orb = continuation._Orbits(model, ShootingSettings())
        assert (orb.compiled(64) is None) == (engine == "numpy")
        u = np.concatenate([orbits.initial_state[k][orb.free], [orbits.period[k], v[k]]])
        scale = np.concatenate(
            [np.full(model.n_states - 1, np.abs(u[:-2]).max()), [u[-2], hi - lo]]
        )
        tangent = continuation._tangent(orb.flow(u, 1e-5, 64)[1], scale, None)
        pred = u + 0.05 * scale * tangent  # a step along the branch: Newton has work to do
        runs.append(
            continuation._arclength_newton(orb, pred, tangent, scale, 1e-5, settings, 10, 64)
        )
        # from a start off pred's plane Newton still ends on it (the plane is pred's)
        start = pred + 0.01 * scale * tangent
        off = continuation._arclength_newton(
            orb, pred, tangent, scale, 1e-5, settings, 10, 64, start
        )
        assert off[1] and abs(tangent @ ((off[0] - pred) / scale)) < 1e-9
        np.testing.assert_allclose(off[0], runs[-1][0], rtol=1e-7)
        runs.append(off)
    (u0, ok0, out0, it0), off0, (u1, ok1, out1, it1), off1 = runs
    assert off0[3] == off1[3]
    np.testing.assert_allclose(off1[0], off0[0], rtol=1e-11)
    assert ok0 and ok1 and it0 == it1 > 2
    np.testing.assert_allclose(u1, u0, rtol=1e-11)
    size = np.abs(u0[:-2]).max()
    np.testing.assert_allclose(out1[0], out0[0], atol=1e-12 * size)  # G: at rounding
    for slow, fast in zip(out0[1:5], out1[1:5], strict=True):  # dG/dV by differences: 1e-9
        np.testing.assert_allclose(fast, slow, rtol=1e-9, atol=1e-9 * np.abs(slow).max())


def test_the_compiled_orbit_amplitude_equals_numpy_s():
    from shimmy_cli.solvers.time_domain import hermite_extrema

    t = np.linspace(0.0, 1.0, 33)
    xs = np.stack([np.sin(2 * np.pi * t + 0.3), 0.2 * np.cos(6 * np.pi * t)], axis=1)
    fs = np.stack(
        [2 * np.pi * np.cos(2 * np.pi * t + 0.3), -1.2 * np.pi * np.sin(6 * np.pi * t)], 1
    )
    h = t[1] - t[0]
    top, bottom = hermite_extrema(xs[:, :, None], fs[:, :, None], np.array([h]))
    expected = np.abs(np.maximum(top.max(axis=0), -bottom.min(axis=0)))[:, 0]
    np.testing.assert_allclose(kernels.orbit_amplitude(xs, fs, h), expected, rtol=1e-15)
    np.testing.assert_allclose(expected, [1.0, 0.2], rtol=1e-4)  # the Hermite peaks: 1 and 0.2


@pytest.mark.parametrize("config", ["nose_gear.toml", "tire_saturation.toml", "two_dampers.toml"])
def test_a_few_points_flow_as_they_do_in_a_batch(config):
    """Up to four points the flow runs point after point (kernels._few_chunk): bit for bit
    what the batched loop (_flow_chunk) gives the same points among others."""
    _, model = load_model(CONFIGS / config)
    n = model.n_states
    elements = ElementBatch.from_model(model, 6)
    laws = kernels.law_arrays(elements, 6)
    vel = np.linspace(1.0, 3.0, 6)
    a0 = -model.mass_inverse @ model.stiffness
    a1 = -model.mass_inverse @ model.stiffness_velocity
    a = a0[:, :, None] + vel * a1[:, :, None]
    directions = np.repeat(elements.directions[0][:, :, None], 6, axis=2)
    directions[:, :, 1] = 0.0  # no element at point 1: the others' states still take 0 * g
    x0 = np.outer(np.linspace(0.1, 0.4, n), np.ones(6))
    h = np.full(6, 1e-3)
    batch = kernels.flow(a, directions, elements.inputs, laws, x0, h, 50, split_kinks=False)
    few = {"params": laws["params"][..., :3]}
    alone = kernels.flow(
        a[..., :3], directions[..., :3], elements.inputs, {**laws, **few}, x0[:, :3], h[:3], 50,
        split_kinks=False,
    )  # fmt: skip
    for together, apart in zip(batch, alone, strict=True):
        np.testing.assert_array_equal(apart, together[..., :3])
    # the orbit-only points of continuation's difference quotient: the same orbit, no Phi
    out = [np.empty((n, 3)), np.empty((n, n, 3)), np.empty((n, 3))]
    out += [np.empty((51, n, 3)), np.empty((51, n, 3))]
    ops, dops = laws["ops"], laws["dops"]
    args = (
        np.ascontiguousarray(a[..., :3]), np.ascontiguousarray(directions[..., :3]),
        np.ascontiguousarray(elements.inputs, dtype=float), laws["codes"],
        np.ascontiguousarray(laws["params"][..., :3]), ops, laws["consts"], dops,
        laws["dconsts"], kernels._stack(ops, dops), kernels._acting(directions[..., :3].copy()),
    )  # fmt: skip
    states, full, one = kernels.compiled_sizes(n)
    work, x3, h3 = kernels._few_work(n), np.ascontiguousarray(x0[:, :3]), h[:3].copy()
    for p, columns in ((0, full), (1, full), (2, one)):  # as continuation's corrector flows them
        kernels._few_point(args, np.int64(p), x3, h3, 50, work, *out, columns, states)
    x_end, phi, f_end, xs, fs = out
    for got, k in zip((x_end, f_end, xs, fs), (0, 2, 3, 4), strict=True):
        np.testing.assert_array_equal(got, batch[k][..., :3])
    np.testing.assert_array_equal(phi[..., :2], batch[1][..., :2])
    assert np.isnan(phi[..., 2]).all()


def test_a_law_that_blows_up_blows_up_alike_in_a_few_points():
    """A power damper of exponent 0.5 has an infinite slope at 0: where one point has no
    damper its state still takes 0 * inf in the batch, and in a few points alike."""
    _, model = load_model(CONFIGS / "nose_gear.toml")
    elements = ElementBatch.from_model(model, 5)
    laws = kernels.law_arrays(elements, 5)
    laws["codes"] = np.array([kernels.LAW_CODES["power_damper"]])
    laws["params"][0, 0] = 0.5
    a = np.repeat((-model.mass_inverse @ model.stiffness)[:, :, None], 5, axis=2)
    directions = np.repeat(elements.directions[0][:, :, None], 5, axis=2)
    directions[:, :, 1] = 0.0
    x0 = np.zeros((model.n_states, 5))
    h = np.full(5, 1e-3)
    batch = kernels.flow(a, directions, elements.inputs, laws, x0, h, 4, split_kinks=False)
    params = {"params": laws["params"][..., :2]}
    two = kernels.flow(
        a[..., :2], directions[..., :2], elements.inputs, {**laws, **params}, x0[:, :2], h[:2], 4,
        split_kinks=False,
    )  # fmt: skip
    assert np.isnan(batch[1][..., 1]).any()
    np.testing.assert_array_equal(two[1], batch[1][..., :2])


def test_shootings_compiled_amplitudes_are_its_numpy_ones_bit_for_bit():
    # a batch of half periods, each point its own step and phase, a few columns picked
    from shimmy_cli.solvers.time_domain import hermite_extrema

    rng = np.random.default_rng(5)
    p = 40
    phase, scale = rng.uniform(0, 2 * np.pi, p), 10.0 ** rng.uniform(-6, 3, p)
    h = rng.uniform(0.01, 0.05, p)
    t = np.arange(33)[:, None] * h
    xs = np.stack([scale * np.sin(7 * t + phase), scale * np.cos(3 * t - phase), t * 0], 1)
    fs = np.stack([7 * scale * np.cos(7 * t + phase), -3 * scale * np.sin(3 * t - phase), t], 1)
    xs[5, 1, 3] = np.nan  # a blown-up orbit: NaN as numpy's maximum gives
    hit = rng.random(p) < 0.6
    hit[3] = True
    top, bottom = hermite_extrema(xs[:, :, hit], fs[:, :, hit], h[hit])
    expected = np.abs(np.maximum(top.max(axis=0), -bottom.min(axis=0)))
    got = kernels.orbit_amplitudes(xs, fs, h, np.flatnonzero(hit))
    np.testing.assert_array_equal(got, expected)
    assert np.isnan(got[1, np.flatnonzero(hit).tolist().index(3)])


def test_finite_is_nan_to_num():
    from shimmy_cli.solvers.shooting import _finite

    x = np.array([[np.nan, np.inf, -np.inf, 1.5, -0.0, 1e308]])
    np.testing.assert_array_equal(_finite(x), np.nan_to_num(x))


def test_a_blown_up_orbit_has_no_compiled_amplitude():
    xs = np.array([[0.0, 1.0], [np.nan, 2.0], [0.5, 3.0]])
    fs = np.ones_like(xs)
    got = kernels.orbit_amplitude(xs, fs, 0.1)
    assert np.isnan(got[0]) and got[1] == 3.0


def test_numpy_work_too_small_to_decide_alone_adds_up_to_loading_the_kernels(monkeypatch):
    # a sweep's shooting groups, a branch's flows: each below the break-even, together above
    import shimmy_cli.solvers as solvers
    from shimmy_cli.solvers import time_domain

    monkeypatch.delenv("SHIMMY_KERNELS", raising=False)
    monkeypatch.setattr(time_domain, "_numpy_spent", 0.0)
    monkeypatch.delitem(sys.modules, "shimmy_cli.solvers.kernels")  # as in a new process
    monkeypatch.setattr(solvers, "kernels", solvers.kernels)  # put back after the re-import
    third = time_domain.KERNEL_BREAK_EVEN / 3 * 1.01
    assert time_domain.compiled_kernels(third) is None  # a forecast spends nothing
    assert time_domain.compiled_kernels(third, spend=True) is None
    assert time_domain.compiled_kernels(third, spend=True) is None
    assert time_domain._numpy_spent == pytest.approx(2 * third)
    assert time_domain.compiled_kernels(third) is not None  # what it ran, and this, pay


def test_the_numpy_work_forecast_follows_the_steps_a_sweep_takes(monkeypatch):
    """The bundled example's time domain, on numpy's steps: each group's forecast of numpy's
    work against the steps it really ran, at the forecast's own rates. A point next to V0
    (no linear decay) ends at a polish: forecast at max_periods it had been 17x too much,
    and the kernels were loaded (~1.2 s) for ~0.3 s of numpy work."""
    from shimmy_cli.solvers import time_domain
    from shimmy_cli.studies.sweep import plan_sweep, run_sweep

    monkeypatch.setenv("SHIMMY_KERNELS", "numpy")
    groups = []  # [forecast s, sequential steps run, point-steps run]
    coefficients, choose = time_domain._rk4_coefficients, time_domain.compiled_kernels
    rk4_steps = time_domain._rk4_steps

    def start(*args):  # once at each group's start
        groups.append([None, 0, 0])
        return coefficients(*args)

    def chosen(numpy_work=np.inf, spend=False):
        if groups[-1][0] is None:
            groups[-1][0] = numpy_work
        return choose(numpy_work, spend)

    def steps(state, buf, dbuf, elements):
        groups[-1][1] += buf.shape[0] - 1  # a window of the group's points, in sequence
        groups[-1][2] += (buf.shape[0] - 1) * buf.shape[2]
        return rk4_steps(state, buf, dbuf, elements)

    monkeypatch.setattr(time_domain, "_rk4_coefficients", start)
    monkeypatch.setattr(time_domain, "compiled_kernels", chosen)
    monkeypatch.setattr(time_domain, "_rk4_steps", steps)
    cfg, model = load_model(CONFIGS / "nose_gear.toml")
    run_sweep(model, plan_sweep(cfg, model, source="nose_gear.toml"))
    assert groups and all(g[1] > 0 for g in groups)
    for planned, sequential, point_steps in groups:
        taken = time_domain.numpy_seconds(point_steps, sequential)
        assert taken / 2 <= planned <= 5 * taken  # the last polish is 4x the first
    # so a process runs it without the kernels
    assert sum(g[0] for g in groups) < time_domain.KERNEL_BREAK_EVEN


def test_numpy_steps_far_over_their_forecast_hand_over_to_the_kernels(monkeypatch):
    """A forecast far under (a kinked law's slow approach to its cycle: the freeplay gear
    at 20 in/s ran ~4,000 periods, 77 s on numpy's steps, forecast at 0.14 s): once numpy's
    steps as run pass it, the kernels take the group over, with a run's numbers on the
    kernels alone (to 1e-12, as the engines agree)."""
    import shimmy_cli.solvers as solvers
    from shimmy_cli.solvers import time_domain

    _, model = load_model(CONFIGS / "pivot_freeplay.toml")
    v, x0 = np.array([60.0]), np.array([0.0, 1e-3, 0.0])  # one point, one group
    monkeypatch.setenv("SHIMMY_KERNELS", "numba")
    alone = time_domain.integrate_to_cycle(model, v, None, x0)

    monkeypatch.delenv("SHIMMY_KERNELS")
    monkeypatch.setattr(time_domain, "_numpy_spent", 0.0)
    monkeypatch.setattr(time_domain, "KERNEL_BREAK_EVEN", 0.02)
    forecast = time_domain.numpy_seconds
    calls = []

    def under(*args):  # the group's forecast (its first call) far under; the windows as run
        calls.append(1)
        return forecast(*args) * (1e-3 if len(calls) == 1 else 1.0)

    monkeypatch.setattr(time_domain, "numpy_seconds", under)
    monkeypatch.delitem(sys.modules, "shimmy_cli.solvers.kernels")  # as in a new process
    monkeypatch.setattr(solvers, "kernels", solvers.kernels)  # put back after the re-import
    engines = []  # each window's engine, in order
    rk4_steps, window = time_domain._rk4_steps, kernels.window

    def on_numpy(*args):
        engines.append("numpy")
        return rk4_steps(*args)

    def on_kernels(*args, **kwargs):
        engines.append("kernels")
        return window(*args, **kwargs)

    monkeypatch.setattr(time_domain, "_rk4_steps", on_numpy)
    monkeypatch.setattr(kernels, "window", on_kernels)
    handed = time_domain.integrate_to_cycle(model, v, None, x0)
    # numpy's steps first, then the kernels to the end
    first = engines.index("kernels")
    assert first > 0 and set(engines[first:]) == {"kernels"}
    for key in ("amplitude", "omega", "simulated_time"):
        np.testing.assert_allclose(getattr(handed, key), getattr(alone, key), rtol=1e-12)
    np.testing.assert_array_equal(handed.status, alone.status)


@pytest.mark.parametrize(
    "config, velocities",
    [
        ("nose_gear.toml", (400.0, 3000.0)),  # one step group: four chunks at once
        pytest.param("pivot_freeplay.toml", None, marks=pytest.mark.slow),
    ],
)
def test_threads_share_a_batch_to_the_same_numbers(monkeypatch, config, velocities):
    """A batch of several chunks (CHUNK points each) shared among threads: every output of
    every point equal to one thread's, bit for bit (each chunk is integrated alone)."""
    from shimmy_cli.solvers.time_domain import integrate_points

    cfg, model = load_model(CONFIGS / config)
    v = np.linspace(*(velocities or cfg.critical_speed.velocity_range), 3 * kernels.CHUNK + 20)
    x0 = np.zeros(model.n_states)
    x0[model.output_state] = 1e-3
    monkeypatch.setenv("SHIMMY_KERNELS", "numba")
    asked = []
    helper_threads = kernels._helper_threads
    monkeypatch.setattr(kernels, "_helper_threads", lambda k: asked.append(k) or helper_threads(k))

    def run(threads):
        return integrate_points(
            model.state_matrix(v), ElementBatch.from_model(model, v.size), model.phase_state,
            x0, None, 0, model.raw_state_matrix(v), model.large_amplitude_state_matrix(v),
            threads,
        )  # fmt: skip

    one = run(1)
    assert not asked
    three = run(3)
    assert 2 in asked  # two helpers beside this thread: three chunks or more at once
    for key in ("amplitude", "omega", "simulated_time", "periods"):
        np.testing.assert_array_equal(getattr(three, key), getattr(one, key))
    assert list(three.status) == list(one.status)


def test_a_free_thread_takes_the_next_chunk():
    """Chunks go to whichever thread is free: a helper slowed down (its core busy with other
    work) takes fewer, and every chunk is run once, into its own place."""
    import threading
    import time

    main = threading.get_ident()
    taken = []

    def run(c: slice, parts: list[np.ndarray]) -> None:
        taken.append((c.start, threading.get_ident()))
        if threading.get_ident() != main:
            time.sleep(0.05)
        parts[0][...] = c.start

    out = np.zeros((1, 8 * kernels.CHUNK - 5))
    kernels._by_chunks(out.shape[1], run, [out], threads=2)
    starts = list(range(0, out.shape[1], kernels.CHUNK))
    assert sorted(start for start, _ in taken) == starts
    np.testing.assert_array_equal(out[0], np.repeat(starts, kernels.CHUNK)[: out.shape[1]])
    assert sum(thread == main for _, thread in taken) >= 6  # the slow helper took one or two


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="no fork here")
def test_a_fork_finds_no_helper_threads():
    """The helpers a threaded window started end before a fork (a process pool forked after
    an in-process sweep), so that no child is forked from a process with threads; they
    start again when next needed."""
    import os
    import threading

    def helpers() -> list:
        return [t for t in threading.enumerate() if t.name.startswith("shimmy-kernel")]

    kernels._helper_threads(1).submit(lambda: None).result()
    assert helpers()
    pid = os.fork()
    if pid == 0:  # the child leaves at once
        os._exit(0)
    os.waitpid(pid, 0)
    assert not helpers() and kernels._helpers is None  # ended before the fork
    kernels._helper_threads(1).submit(lambda: None).result()


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 6), st.integers(0, 2**32 - 1), st.floats(-0.9, 0.9))
def test_the_compiled_tangent_is_numpy_s(n, seed, tilt):
    """kernels.bordered_tangent against continuation's numpy tangent (the bordered solve,
    then the SVD where that is no null vector): the same unit vector; no border, refused."""
    import os
    from unittest import mock

    from shimmy_cli.solvers import continuation

    rng = np.random.default_rng(seed)
    jac = rng.normal(size=(n, n + 1))
    scale = np.exp(rng.normal(size=n + 1))
    null = np.linalg.svd(jac * scale)[2][-1]
    previous = null + tilt * rng.normal(size=n + 1) / np.sqrt(n + 1)
    previous *= np.sign(previous @ null) or 1.0
    with mock.patch.dict(os.environ, {"SHIMMY_KERNELS": "numpy"}):
        expected = continuation._tangent(jac, scale, previous)
    t, ok = kernels.bordered_tangent(jac, scale, previous)
    assert ok  # a full-rank dG/du and a border along its null vector
    np.testing.assert_allclose(t, expected, atol=1e-12)
    np.testing.assert_allclose(np.abs(jac * scale @ t).max(), 0.0, atol=1e-12)
    # refused, where numpy's bordered solve is no null vector either and it takes the SVD:
    # no border (a singular bordered matrix), dG/du of rank n - 1 (two null directions)
    assert not kernels.bordered_tangent(jac, scale, np.zeros(n + 1))[1]
    low = jac.copy()
    low[-1] = low[0]  # rank n - 1
    assert not kernels.bordered_tangent(low, scale, previous)[1]
    with mock.patch.dict(os.environ, {"SHIMMY_KERNELS": "numba"}):
        loaded = continuation._tangent(low, scale, previous)
    with mock.patch.dict(os.environ, {"SHIMMY_KERNELS": "numpy"}):
        np.testing.assert_array_equal(loaded, continuation._tangent(low, scale, previous))


def _judge_inputs(seed: int, n: int, p: int, still: float, bad: float) -> tuple:
    """A window's cycles and a state for the settling test: cycles near a drifting cycle
    (measured ratios, noise, decays, blow-ups), some states out of the mode (NaN shape),
    some numbers NaN or inf."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(0.1, 2.0, (n, p))
    drift = base * rng.choice([0.0, 1e-6, 1e-3, 0.1], (n, p))
    ratio = rng.choice([0.3, 0.9, 1.0, 1.5, -0.5], (1, p))
    older = base + drift / ratio**2
    previous = base + drift / ratio
    a = [
        base * rng.choice([1.0, 0.98], (1, p)) ** k + rng.normal(0, 1e-9, (n, p)) for k in (2, 1, 0)
    ]
    cycles = np.stack(a)
    period = rng.choice([0.02, 0.05, np.nan], p)
    envelope = np.abs(base) * rng.choice([1.0, 1e-14, 1e3], (1, p))
    shape = rng.uniform(0.2, 1.5, (n, p))
    shape[rng.random((n, p)) < still] = np.nan
    shape[0, rng.random(p) < 0.5] = 1.0
    growth = rng.choice([-5.0, -0.1, 0.0, 0.2], p) * rng.uniform(0.5, 1.5, p)
    window_time = rng.uniform(0.01, 0.2, p)
    state = {
        "shape": shape, "growth": growth, "history": np.stack([older, previous]),
        "window_time": window_time, "size0": rng.choice([1.0, 1e6], p),
        "envelope": envelope * rng.choice([1.0, 1.02, np.exp(-0.1 * 5 * 0.05)], (1, p)),
        "limit": rng.choice([10.0, 1e9], p), "decaying": rng.random(p) < 0.5,
    }  # fmt: skip
    # a third decays at the linear rate (per cycle, or by the envelope where no period)
    rest = rng.random(p) < 1 / 3
    with np.errstate(invalid="ignore"):
        cycles[1][:, rest] = (cycles[2] * np.exp(-growth * period))[:, rest]
    state["envelope"][:, rest] = (envelope * np.exp(-growth * window_time))[:, rest]
    for array in (cycles, envelope, state["history"]):
        flat = array.reshape(-1)
        hit = rng.random(flat.size) < bad
        flat[hit] = rng.choice([np.nan, np.inf, -np.inf, 0.0], int(hit.sum()))
    return cycles, period, envelope, state


@settings(max_examples=80, deadline=None)
@given(
    st.integers(0, 2**32 - 1), st.integers(1, 5), st.integers(1, 300),
    st.sampled_from([0.0, 0.3]), st.sampled_from([0.0, 0.02]),
    st.sampled_from([1e-4, 3e-3]),
)  # fmt: skip
def test_the_compiled_settling_test_is_numpy_s(seed, n, p, still, bad, rtol):
    cycles, period, envelope, state = _judge_inputs(seed, n, p, still, bad)
    with np.errstate(all="ignore"):
        slow = _judge(cycles, period, envelope, state, SimpleNamespace(rtol=rtol))
    fast = kernels.judge(cycles, period, envelope, state, rtol)
    for s, f in zip(slow, fast, strict=True):
        np.testing.assert_array_equal(f, s)


def _shaped_gear(config: str, laws: tuple[str, ...] | None) -> tuple[np.ndarray, ShimmyModel]:
    """A config's velocity range and model, its elements' laws replaced by ``laws``."""
    cfg, model = load_model(CONFIGS / config)
    if laws is None:
        return cfg.critical_speed.velocity_range, model
    elements = tuple(  # each law's coefficient the one it replaces
        Element(f"e{j}", law, {"coefficient": old.parameters["coefficient"]}, old.input, old.output)
        for j, (law, old) in enumerate(zip(laws, model.elements, strict=True))
    )
    return cfg.critical_speed.velocity_range, ShimmyModel(
        model.mass, model.stiffness, model.stiffness_velocity, elements, model.states,
        model.output_state, model.kind, None,
    )  # fmt: skip


@pytest.mark.parametrize(
    "config, laws, points, steps",
    [
        ("nose_gear.toml", None, 130, 400),  # a whole chunk and two points
        ("nose_gear.toml", None, 70, 2400),  # about the longest window kept (16 MB)
        ("nose_gear.toml", ("cubic",), 7, 400),
        ("subcritical.toml", None, 5, 400),
        (DATA / "five_state.toml", None, 6, 400),
        (DATA / "two_flutter_modes.toml", ("quadratic_damper", "cubic"), 9, 400),
    ],
    ids=["chunk_and_two", "longest_kept", "cubic", "subcritical", "five_state", "two_laws"],
)
def test_the_shaped_window_is_the_generic_window_bit_for_bit(
    monkeypatch, config, laws, points, steps
):
    """The window compiled for a model's shape (kernels.shaped_chunk) against the generic one
    (its arithmetic, term for term in the same order): end states, cycles, periods and
    envelopes exactly equal, over windows that see crossings, up to about the longest it
    keeps. The last point diverges."""
    monkeypatch.setenv("SHIMMY_SHAPED_WINDOWS", "1")
    velocity_range, model = _shaped_gear(config, laws)
    elements = ElementBatch.from_model(model, points)
    codes = tuple(int(c) for c in kernels.law_arrays(elements, points)["codes"])
    assert kernels.shaped_chunk(model.n_states, codes) is not None
    v = np.linspace(*velocity_range, points)
    a = np.ascontiguousarray(np.transpose(model.raw_state_matrix(v), (1, 2, 0)))
    b = np.ascontiguousarray(np.transpose(elements.directions, (2, 1, 0)))
    s = np.linalg.eigvals(model.state_matrix(v))
    h = 2 * np.pi / 40 / np.where(s.imag > 0, s.imag, np.inf).min(axis=1)  # the slowest mode's
    coef = {"a": a, "b": b, **_rk4_coefficients(a, b, h, elements.inputs)}
    laws_in = kernels.law_arrays(elements, points)
    x0 = 1e-2 * np.cos(np.arange(model.n_states))[:, None] * np.linspace(1, 3, points)
    x0[:, -1] *= 1e12
    t0 = np.linspace(0.0, 1.0, points)

    def run(generic, threads=1):
        return kernels.window(coef, laws_in, x0, h, t0, model.phase_state, steps,
                              generic=generic, threads=threads)  # fmt: skip

    with np.errstate(all="ignore"):
        assert window_source.stored_rows(model.n_states, steps, kernels.CHUNK)
    shaped, generic = run(False), run(True)
    assert np.isfinite(shaped[1]).any()  # some point's three cycles were measured
    assert not np.isfinite(shaped[3][:, -1]).all()
    for fast, slow in zip(shaped, generic, strict=True):
        np.testing.assert_array_equal(fast, slow)
    if points > kernels.CHUNK:  # the chunks shared by two threads, written in place
        for fast, slow in zip(run(False, threads=2), generic, strict=True):
            np.testing.assert_array_equal(fast, slow)


def test_a_shaped_window_is_written_once_and_compiles_in_memory_where_nothing_is_writable(
    monkeypatch, tmp_path
):
    """Its source is written once (a second load leaves the file as it was), and where no
    folder takes it the window compiles in memory, to the same numbers."""
    monkeypatch.setenv("SHIMMY_SHAPED_WINDOWS", "1")
    monkeypatch.setattr(kernels, "_shaped_folders", lambda: [tmp_path / "windows"])
    monkeypatch.setattr(kernels, "_shaped_chunks", {})
    first = kernels.shaped_chunk(2, (4,))
    (path,) = (tmp_path / "windows").glob("window_2_4_*.py")
    stamp = path.stat().st_mtime_ns
    monkeypatch.setattr(kernels, "_shaped_chunks", {})
    again = kernels.shaped_chunk(2, (4,))
    assert path.stat().st_mtime_ns == stamp
    assert not list((tmp_path / "windows").glob("*.tmp"))

    blocked = tmp_path / "blocked"
    blocked.write_text("a file where the folder would be")
    monkeypatch.setattr(kernels, "_shaped_folders", lambda: [blocked / "windows"])
    monkeypatch.setattr(kernels, "_shaped_chunks", {})
    in_memory = kernels.shaped_chunk(2, (4,))
    assert in_memory is not None and not (blocked / "windows").exists()

    p, steps = 3, 300
    omega = np.array([1.0, 2.0, 3.0])
    a = np.zeros((2, 2, p))
    a[0, 1], a[1, 0], a[1, 1] = 1.0, -(omega**2), 0.05  # negative damping, a cubic spring
    b = np.zeros((2, 1, p))
    b[1, 0] = -1.0
    h = 2 * np.pi / omega / 32
    coef = _rk4_coefficients(a, b, h, np.array([[1.0, 0.0]]))
    args = [coef[k] for k in ("step", "rows", "sigma")] + [b, np.full((2, p), 0.1), h, np.zeros(p)]
    outs = []
    stride = window_source.row_stride(kernels.CHUNK)
    for window in (first, again, in_memory):
        out = [np.empty((2, p)), np.empty((3, 2, p)), np.empty(p), np.empty((2, p))]
        xs, ds = np.empty((steps + 2, 2, stride)), np.empty((steps + 1, 2, stride))
        window(*args[:5], 0, p, steps, xs, ds)
        kernels._stored_cycles(xs, ds, *args[5:], 0, steps, *out, 0, p)
        outs.append(out)
    for other in outs[1:]:
        for x, y in zip(outs[0], other, strict=True):
            np.testing.assert_array_equal(x, y)
    assert np.isfinite(outs[0][1]).all()


def _cycles_in_step_order(xs, ds, h, t0, m, steps):
    """The last three cycles as the generic window takes them (plain Python, one point and
    one interval at a time): extremes in step order, Python's max and min."""
    n, p_count = xs.shape[1], h.size
    cycles, period = np.full((3, n, p_count), np.nan), np.full(p_count, np.nan)
    opening = {}  # point: its cycles' first intervals
    for p in range(p_count):
        marks = [j for j in range(steps) if xs[j, m, p] < 0.0 and xs[j + 1, m, p] >= 0.0][-4:]
        if len(marks) < 4:
            continue
        opening[p] = marks[:3]
        times = [
            t0[p] + (j + kernels._crossing_fraction(xs[j, m, p], xs[j + 1, m, p],
                                                    h[p] * ds[j, m, p], h[p] * ds[j + 1, m, p]))
            * h[p]
            for j in (marks[0], marks[3])
        ]  # fmt: skip
        period[p] = (times[1] - times[0]) / 3.0
        for c in range(3):
            for i in range(n):
                high = low = None
                for j in range(marks[c], min(marks[c + 1] + 1, steps - 1) + 1):
                    top, bottom = kernels._hermite_extrema(
                        xs[j, i, p], xs[j + 1, i, p], ds[j, i, p], ds[j + 1, i, p], h[p]
                    )
                    high = top if high is None else max(high, top)
                    low = bottom if low is None else min(low, bottom)
                cycles[c, i, p] = 0.5 * (high - low)
    return cycles, period, opening


@pytest.mark.parametrize("seed", range(6))
def test_the_stored_cycles_are_measured_as_in_step_order(seed):
    """_stored_cycles (every point of a row at once, running extremes from buffer to buffer)
    gives what one point at a time in step order gives, bit for bit: on noisy cycles of
    different periods with NaN, infinite, signed-zero and flat samples among them."""
    rng = np.random.default_rng(seed)
    n, p, steps = int(rng.integers(2, 5)), int(rng.integers(1, 40)), int(rng.integers(120, 400))
    t = np.arange(steps + 2)[:, None, None]
    phase = rng.uniform(0, 2 * np.pi, (n, p))
    period_steps = rng.uniform(6, 30, p)
    xs = np.sin(2 * np.pi * t / period_steps + phase) * rng.uniform(0.1, 2, (n, p))
    xs += rng.normal(0, 0.05, xs.shape)
    ds = np.cos(2 * np.pi * t / period_steps + phase) + rng.normal(0, 0.2, xs.shape)
    if seed % 2:
        xs, ds = np.round(xs, 1), np.round(ds, 1)  # flat stretches, exact zeros
    hits = rng.integers(0, [steps + 2, n, p], size=(max(3, steps * n * p // 200), 3)).T
    xs[tuple(hits)] = rng.choice([np.nan, np.inf, -np.inf, 0.0, -0.0], hits.shape[1])
    ds[tuple(rng.permutation(hits, axis=1))] = rng.choice([np.nan, -0.0, 0.0], hits.shape[1])
    h, t0, m = rng.uniform(0.01, 1.0, p), rng.uniform(0, 10, p), int(rng.integers(0, n))
    # a NaN opening a cycle of a state other than x_m (the crossings stay where they are)
    _, _, opening = _cycles_in_step_order(xs, ds, h, t0, m, steps)
    some = min(opening)
    xs[opening[some][1], (m + 1) % n, some] = np.nan
    # the chunk's points at p0 of the batch's arrays, its samples in wider scratch rows
    p0, wide = 5, np.full((steps + 4, n, p + 3), np.inf)
    wide_xs, wide_ds = wide.copy(), wide.copy()
    wide_xs[: steps + 2, :, :p], wide_ds[: steps + 2, :, :p] = xs, ds
    batch = [np.full((n, p0 + p + 2), 7.0), np.full((3, n, p0 + p + 2), 7.0)]
    batch += [np.full(p0 + p + 2, 7.0), np.full((n, p0 + p + 2), 7.0)]
    h_batch, t0_batch = np.full(p0 + p + 2, np.nan), np.full(p0 + p + 2, np.nan)
    h_batch[p0 : p0 + p], t0_batch[p0 : p0 + p] = h, t0
    kernels._stored_cycles(wide_xs, wide_ds, h_batch, t0_batch, m, steps, *batch, p0, p)
    out = [x[..., p0 : p0 + p] for x in batch]
    cycles, period, _ = _cycles_in_step_order(xs, ds, h, t0, m, steps)
    np.testing.assert_array_equal(out[1], cycles)
    np.testing.assert_array_equal(out[2], period)
    for x in batch:  # nothing written outside the chunk's points
        assert (x[..., :p0] == 7.0).all() and (x[..., p0 + p :] == 7.0).all()
    assert np.isnan(cycles[1, (m + 1) % n, some])
    assert np.isfinite(cycles).sum() > cycles.size // 4  # most cycles were measured


_POLISH_PROBE = """
import sys
import numpy as np
from shimmy_cli.models.build import load_model
import shimmy_cli.solvers.time_domain as T
loaded_at_numpy_flows = []
numpy_flow = T._variational_flow
def counted(*args):
    loaded_at_numpy_flows.append("shimmy_cli.solvers.kernels" in sys.modules)
    return numpy_flow(*args)
T._variational_flow = counted
_, model = load_model(sys.argv[1])
# just past V0 = 196.5 in/s: slow approaches, each polished by Newton's method
T.integrate_to_cycle(model, np.linspace(197.0, 215.0, 60), None, np.array([0.0, 1e-3, 0.0]))
print(len(loaded_at_numpy_flows), any(loaded_at_numpy_flows), "shimmy_cli.solvers.kernels" in sys.modules)
"""


def test_numpy_polishes_count_toward_loading_the_kernels(tmp_path):
    # a fresh process whose windows are too few for the kernels: each polish (~10x a
    # window's steps in numpy) counts its forecast, the kernels load once it pays, and no
    # numpy flow runs after (a 78-combination study had spent 3 s in numpy's polish)
    import os
    import subprocess
    import sys

    from tests.conftest import CONFIGS

    env = {**os.environ, "SHIMMY_KERNELS": "auto"}
    out = subprocess.run(
        [sys.executable, "-c", _POLISH_PROBE, str(CONFIGS / "nose_gear.toml")],
        capture_output=True, text=True, check=True, env=env, cwd=tmp_path,
    ).stdout.split()  # fmt: skip
    numpy_flows, after_loading, loaded = int(out[0]), out[1] == "True", out[2] == "True"
    assert numpy_flows > 0 and loaded and not after_loading
