"""The five-state subcritical gear of the issue (tests/data/five_state.toml), every method.

A torsion mode coupled to a lateral mode through a relaxation-length tire, the damper's
reaction entering two equations, ~100 rad/s as in the paper's units. Every expected value
comes from the matrices themselves, read here from the TOML: the Hopf point from numpy's
eigenvalues and Brent's method, gamma from the null vectors of i Omega0 M + K(V0), every
solution of the one-harmonic equations from a scan of their determinant, and the true
periodic orbits from Newton's method on a DOP853 flow (rtol 1e-12). Measured on this gear:
the first-order amplitude is 1.7 % high at V0 - 40 and its error halves with the distance;
harmonic balance's error is 4.3e-6 per unit of V0 - V; shooting's stays below 2e-5.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from shimmy_cli.cli import main as app
from shimmy_cli.models.build import load_model
from shimmy_cli.solvers.harmonic_balance import harmonic_balance
from shimmy_cli.solvers.linear import critical_speeds
from shimmy_cli.solvers.perturbation import multiple_scales, perturbation_cycles
from shimmy_cli.solvers.shooting import periodic_orbits, shoot
from tests.clirunner import CliRunner

CONFIG = Path(__file__).resolve().parent / "data" / "five_state.toml"
RAW = tomllib.loads(CONFIG.read_text())["model"]
M, K0, K1 = (np.array(RAW[key], dtype=float) for key in ("mass", "stiffness", "stiffness_velocity"))
D = np.array(RAW["damper_vector"], dtype=float)
CD = float(RAW["damper_coefficient"])
STATES = RAW["states"]
N = len(STATES)
XM = STATES.index(RAW["damper_state"])  # the damper's state, theta_dot
OUT = STATES.index(RAW["output_state"])  # theta
E_M = np.eye(N)[XM]
MINV = np.linalg.inv(M)
# distances below V0 of the checks against the true orbits
DISTANCES = np.array([40.0, 20.0, 10.0, 5.0, 2.5])
ABOVE = np.array([191.0, 200.0, 220.0, 400.0])  # velocities above V0 (189.94)

runner = CliRunner()


# ---------------------------------------------------------------------- independent references
def state_matrix(v: float) -> np.ndarray:
    return -MINV @ (K0 + v * K1)


def margin(v: float) -> float:
    return float(np.linalg.eigvals(state_matrix(v)).real.max())


def hopf_point() -> tuple[float, float]:
    """V0 and Omega0: the sign change of the largest real part on a grid, then brentq."""
    grid = np.geomspace(1.0, 3000.0, 3001)
    up = np.array([margin(v) for v in grid]) > 0
    (i,) = np.flatnonzero(up[:-1] != up[1:])  # exactly one crossing in the range
    v0 = brentq(margin, grid[i], grid[i + 1], xtol=1e-12, rtol=1e-15)
    s = np.linalg.eigvals(state_matrix(v0))
    return v0, float(abs(s[np.argmax(s.real)].imag))


def null_vectors(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Right and left null vectors of a (numerically) singular matrix: z u = 0, v z = 0."""
    left, _, right_h = np.linalg.svd(z)
    return right_h[-1].conj(), left[:, -1].conj()


def field(v: float, variational: bool = False):
    """x' = A x - C_d M^-1 d sgn(x_m) x_m^2 (with Phi' = J Phi if ``variational``)."""
    a, b = state_matrix(v), CD * MINV @ D

    def f(_t: float, y: np.ndarray) -> np.ndarray:
        x = y[:N]
        dx = a @ x - b * abs(x[XM]) * x[XM]
        if not variational:
            return dx
        jac = a - 2.0 * abs(x[XM]) * np.outer(b, E_M)
        return np.concatenate([dx, (jac @ y[N:].reshape(N, N)).ravel()])

    return f


def flow(v: float, x0: np.ndarray, period: float, rtol: float) -> tuple[np.ndarray, ...]:
    """DOP853 over one period with the variational equations: x(T), Phi(T) and x(t) on a
    fine grid (for the amplitude, half of peak-to-peak)."""
    y0 = np.concatenate([x0, np.eye(N).ravel()])
    sol = solve_ivp(
        field(v, True), (0.0, period), y0, method="DOP853", rtol=rtol, atol=1e-16,
        dense_output=True,
    )  # fmt: skip
    assert sol.success, sol.message
    xs = sol.sol(np.linspace(0.0, period, 8001))[:N]
    amplitude = 0.5 * (xs.max(axis=1) - xs.min(axis=1))
    return sol.y[:N, -1], sol.y[N:, -1].reshape(N, N), amplitude


def true_orbit(
    v: float, x0: np.ndarray, period: float, iterations: int = 4
) -> tuple[np.ndarray, float]:
    """The periodic orbit by Newton's method on the DOP853 flow (rtol 1e-12), phase
    x_m(0) = 0, from a start near it: its amplitude per state and its period."""
    x0, free = x0.copy(), [j for j in range(N) if j != XM]
    for _ in range(iterations):
        x_end, phi, _ = flow(v, x0, period, 1e-12)
        jac = np.column_stack([(phi - np.eye(N))[:, free], field(v)(0.0, x_end)])
        step = np.linalg.solve(jac, x0 - x_end)
        x0[free] += step[:-1]
        period += step[-1]
    x_end, _, amplitude = flow(v, x0, period, 1e-12)
    assert np.abs(x_end - x0).max() < 1e-9 * np.abs(amplitude).max()
    return amplitude, period


def one_harmonic_solutions(v: float) -> list[tuple[float, np.ndarray]]:
    """Every (Omega, X) with [i Omega M + K0 + V K1 + N d e_m^T] X = 0, N = (8 / 3 pi) C_d |X_m|.

    det(Z + N d e_m^T) = p + N q with p = det Z and q = det(Z + d e_m^T) - det Z (rank one),
    so N = -p / q must be real and positive: the roots of Im(p conj q) on a fine grid of
    Omega, refined by brentq."""
    k = K0 + v * K1
    radius = np.abs(np.linalg.eigvals(state_matrix(v))).max()
    omega = np.linspace(1e-3 * radius, 10.0 * radius, 20001)

    def pq(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        zz = 1j * np.asarray(w)[..., None, None] * M + k
        p = np.linalg.det(zz)
        return p, np.linalg.det(zz + np.outer(D, E_M)) - p

    def h(w: float) -> float:
        p, q = pq(w)
        return float((p * np.conj(q)).imag)

    p, q = pq(omega)
    sign = np.sign((p * np.conj(q)).imag)
    found = []
    for i in np.flatnonzero(sign[:-1] * sign[1:] < 0):
        w = brentq(h, omega[i], omega[i + 1], xtol=1e-14 * omega[i], rtol=1e-15)
        p_w, q_w = pq(w)
        gain = float((-p_w / q_w).real)
        if not np.isfinite(gain) or gain <= 0:
            continue
        x, _ = null_vectors(1j * w * M + k + gain * np.outer(D, E_M))
        x = x / x[XM] * (3.0 * np.pi * gain / (8.0 * CD))  # x_m real, |x_m| from N
        found.append((w, x))
    return found


def one_harmonic_residual(v: float, omega: float, x: np.ndarray) -> float:
    gain = 8.0 / (3.0 * np.pi) * CD * abs(x[XM])
    terms = (1j * omega * M @ x, (K0 + v * K1) @ x, gain * D * x[XM])
    return float(np.abs(sum(terms)).max() / max(np.abs(t).max() for t in terms))


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def model():
    return load_model(CONFIG)[1]


@pytest.fixture(scope="module")
def hopf() -> tuple[float, float]:
    return hopf_point()


@pytest.fixture(scope="module")
def below(model, hopf):
    """Velocities V0 - DISTANCES (ascending), shimmy's orbits there and the true ones."""
    v = hopf[0] - DISTANCES
    orbits, folds = periodic_orbits(model, v)
    assert folds == []
    ok = orbits.take(np.flatnonzero(orbits.converged))
    assert ok.velocity_index.tolist() == list(range(v.size))  # one orbit at each
    truth = [
        true_orbit(vv, x0, t) for vv, x0, t in zip(v, ok.initial_state, ok.period, strict=True)
    ]
    return v, ok, np.array([a for a, _ in truth]), np.array([t for _, t in truth])


# ---------------------------------------------------------------------- 1. linear analysis
def test_critical_speed_reports_a_subcritical_hopf_point(hopf):
    result = runner.invoke(app, ["critical-speed", str(CONFIG), "--json"])
    assert result.exit_code == 0, result.output
    (crossing,) = json.loads(result.stdout)["crossings"]
    assert crossing["kind"] == "hopf" and crossing["direction"] == "destabilizing"
    assert crossing["criticality"] == "subcritical" and crossing["cycle_side"] == "below"
    v0, omega0 = hopf
    assert crossing["V0"] == pytest.approx(v0, rel=1e-10)
    assert crossing["omega0"] == pytest.approx(omega0, rel=1e-10)
    # Eq. (21)-(23) from the null vectors, u scaled to 1 in theta and v to 1 in theta_dot
    u, w = null_vectors(1j * omega0 * M + K0 + v0 * K1)
    u, w = u / u[OUT], w / w[0]
    alpha = w @ M @ u
    f1 = 16.0 / (3.0 * np.pi) * abs(u[XM]) * u[XM] * CD * D  # Eq. (16)
    gamma, b = w @ f1 / alpha, w @ K1 @ u / alpha
    assert complex(*crossing["gamma"]) == pytest.approx(gamma, rel=1e-7)
    assert complex(*crossing["beta_per_velocity"]) == pytest.approx(b, rel=1e-7)
    # gamma_R < 0: the small cycle is unstable; a* = -(V - V0) b_R / gamma_R > 0 below V0
    assert gamma.real < 0 and b.real < 0


# ---------------------------------------------------------------------- 2. perturbation
def test_first_order_unstable_cycle_below_v0_converges_to_the_true_orbit(model, hopf, below):
    v, _, truth, _ = below
    ms = multiple_scales(model, critical_speeds(model, (1.0, 3000.0))[0])
    cycles = perturbation_cycles(ms, v)
    assert cycles.velocity_index.tolist() == list(range(v.size))
    assert not cycles.stable.any()
    assert perturbation_cycles(ms, ABOVE).velocity.size == 0  # no cycle above V0
    error = np.abs(cycles.amplitude[:, OUT] / truth[:, OUT] - 1)
    # first order: the relative error is proportional to V0 - V (measured 1.7 % at 40)
    rate = np.diff(np.log(error)) / np.diff(np.log(DISTANCES))
    assert np.all((rate > 0.9) & (rate < 1.1)), (error, rate)
    assert error[0] < 0.02 and error[-1] < 1.5e-3, error


# ---------------------------------------------------------------------- 3. harmonic balance
def test_harmonic_balance_finds_every_one_harmonic_cycle_on_both_sides(model, hopf):
    v0, _ = hopf
    velocities = np.concatenate([v0 - np.array([100.0, 40.0, 10.0, 1.0, 1e-3]), ABOVE])
    velocities.sort()
    hb = harmonic_balance(model, velocities)
    assert hb.converged.all()
    for i, v in enumerate(velocities):
        expected = one_harmonic_solutions(v)
        assert len(expected) == (1 if v < v0 else 0), (v, expected)
        sel = np.flatnonzero(hb.velocity_index == i)
        assert sel.size == len(expected), (v, hb.omega[sel], expected)
        for k, (omega, x) in zip(sel, expected, strict=True):
            assert hb.omega[k] == pytest.approx(omega, rel=1e-9)
            np.testing.assert_allclose(hb.amplitude[k], np.abs(x), rtol=1e-7)
            assert one_harmonic_residual(v, hb.omega[k], hb.mode_shape[k]) < 1e-10
            assert not hb.stable[k]  # the subcritical cycle


def test_harmonic_balance_against_the_true_orbits_and_shooting(model, below):
    v, orbits, truth, period = below
    hb = harmonic_balance(model, v)
    assert hb.velocity_index.tolist() == list(range(v.size))
    distance = DISTANCES  # V0 - V
    error = np.abs(hb.amplitude / truth - 1).max(axis=1)
    # one harmonic: the error is proportional to the amplitude, ~4.3e-6 per unit of V0 - V
    assert np.all(error < 1e-5 * distance), error
    np.testing.assert_allclose(2 * np.pi / hb.omega, period, rtol=1e-6 * distance.max())
    # shooting: its own discretization, < 2e-5, against the true orbit
    np.testing.assert_allclose(orbits.amplitude, truth, rtol=3e-5)
    np.testing.assert_allclose(orbits.period, period, rtol=1e-7)
    off = np.abs(hb.amplitude / orbits.amplitude - 1).max(axis=1)
    assert np.all(off < 1e-5 * distance + 3e-5), off


# ---------------------------------------------------------------------- 4. the shooting sweep
def sweep_table(tmp_path: Path, velocities: np.ndarray) -> pd.DataFrame:
    text = CONFIG.read_text().split("[sweep]")[0]
    values = ", ".join(repr(float(x)) for x in velocities)
    config = tmp_path / "five.toml"
    config.write_text(f'{text}[sweep]\nvelocity = [{values}]\nmethods = ["shooting"]\n')
    out = tmp_path / "five.csv"
    result = runner.invoke(app, ["sweep", str(config), "-o", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output
    return pd.read_csv(out)


def test_shooting_sweep_below_and_above_v0(model, hopf, tmp_path):
    v0, _ = hopf
    velocities = np.concatenate([v0 - np.array([40.0, 20.0, 5.0, 1.0, 0.04]), ABOVE])
    velocities.sort()
    table = sweep_table(tmp_path, velocities)
    assert sorted(table.V) == sorted(velocities)  # one row each: one cycle or none
    assert table.status.notna().all()
    below = table[table.V < v0]
    above = table[table.V > v0]
    assert (below.status == "ok").all() and (below.stability == "unstable").all()
    assert (below.floquet_max > 1).all()
    # above V0 the rest state is unstable and no cycle holds the growth: diverged
    assert all(margin(v) > 0 for v in above.V)
    assert (above.status == "diverged").all() and above.amp_theta.isna().all()

    orbits, _ = periodic_orbits(model, velocities)
    assert orbits.converged.sum() == len(below)
    for k in np.flatnonzero(orbits.converged):
        v, x0, period = orbits.velocity[k], orbits.initial_state[k], orbits.period[k]
        row = table[table.V == v].iloc[0]
        assert row.amp_theta == pytest.approx(orbits.amplitude[k, OUT], rel=1e-12)
        x_end, phi, amplitude = flow(v, x0, period, 1e-10)
        size = np.abs(amplitude).max()
        assert np.abs(x_end - x0).max() < 1e-5 * size, v  # periodic under DOP853
        mu = np.linalg.eigvals(phi)
        mu = mu[np.argsort(np.abs(mu - 1))]
        assert abs(mu[0] - 1) < 1e-5  # the trivial multiplier
        largest = np.abs(mu[1:]).max()
        assert largest > 1  # unstable, as the subcritical branch must be
        assert row.floquet_max - 1 == pytest.approx(largest - 1, rel=0.02, abs=1e-6)


# ---------------------------------------------------------------------- 5. no seeds
def test_no_seeds_at_all_gives_rows_not_an_exception(model, tmp_path):
    # above V0 no method predicts a cycle: shooting has nothing to start from
    assert harmonic_balance(model, ABOVE).velocity.size == 0
    orbits, folds = periodic_orbits(model, ABOVE)
    assert orbits.velocity.size == 0 and folds == []
    none = shoot(model, np.zeros(0), np.zeros((0, N)), np.zeros(0))
    assert none.velocity.size == 0 and none.amplitude.shape == (0, N)
    table = sweep_table(tmp_path, ABOVE)
    assert table.V.tolist() == ABOVE.tolist()
    assert (table.status == "diverged").all()


# ---------------------------------------------------------------------- far below V0
def test_large_slow_orbits_are_solved_with_the_step_they_need(model):
    # Below V ~ 20 a second, stable cycle exists, theta ~ 10-20 rad with the damper nearly
    # locked: there its slope 2 C_d |theta_dot| makes the flow 50-70 times stiffer than the
    # linear scales the step was chosen from (h |lambda| ~ 5-9 at 64 steps per period).
    # Regression: continued to V = 10 that orbit converged to theta 15.19, unstable (floquet
    # 1.12), not periodic under DOP853 (9e-4 of its size), where the true orbit is 21.04 and
    # stable; an orbit is now solved again with the step its own Jacobian needs
    velocities = np.array([2.0, 5.0, 10.0])
    orbits, _ = periodic_orbits(model, velocities)
    large = np.flatnonzero(orbits.converged & (np.nan_to_num(orbits.amplitude[:, OUT]) > 1))
    assert orbits.velocity_index[large].tolist() == [0, 1, 2]
    for k in large:
        v, x0, period = orbits.velocity[k], orbits.initial_state[k], orbits.period[k]
        x_end, phi, amplitude = flow(v, x0, period, 1e-10)
        assert np.abs(x_end - x0).max() < 1e-6 * np.abs(amplitude).max(), v
        mu = np.sort(np.abs(np.linalg.eigvals(phi)))
        assert orbits.stable[k] and mu[-2] < 1  # stable: every nontrivial |mu| < 1
    k = large[-1]  # V = 10, against the true orbit
    truth, true_period = true_orbit(10.0, orbits.initial_state[k], orbits.period[k], 2)
    np.testing.assert_allclose(orbits.amplitude[k], truth, rtol=1e-5)
    assert orbits.period[k] == pytest.approx(true_period, rel=1e-7)
