"""Harmonic balance: against tight-tolerance integration, exact scalings, and every cycle found."""

from __future__ import annotations

import numpy as np
import pytest

from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.harmonic_balance import EQUIVALENT_DAMPING_FACTOR, harmonic_balance
from tests.conftest import paper_matrices, reference_amplitude


@pytest.mark.parametrize(
    "velocity, t_settle",
    [(300.0, 14.0), (600.0, 8.0), (1500.0, 8.0), (5000.0, 30.0)],
)
def test_far_from_v0_against_solve_ivp(paper_model, velocity, t_settle):
    mass, k0, k1, d = paper_matrices()
    ref, omega_ref = reference_amplitude(
        mass, k0, k1, d, velocity, np.array([0.0, 1e-3, 0.0]), t_settle
    )
    hb = harmonic_balance(paper_model, velocity)
    assert hb.velocity.tolist() == [velocity]
    np.testing.assert_allclose(hb.amplitude[0], ref, rtol=0.01)
    assert hb.omega[0] == pytest.approx(omega_ref, rel=0.01)
    assert hb.stable[0] and hb.converged[0]


def test_no_cycle_where_the_gear_is_stable(paper_model):
    hb = harmonic_balance(paper_model, [50.0, 150.0, 196.0, 6000.0, 9000.0])
    assert hb.velocity.size == 0
    assert hb.amplitude.shape == (0, 3)


def test_amplitudes_exactly_inverse_in_damper_coefficient(paper_model):
    v = np.array([250.0, 800.0, 3000.0])
    base = harmonic_balance(paper_model, v)
    for cd in (100.0, 4536.0):
        other = harmonic_balance(paper_model, v, damper_coefficient=cd)
        np.testing.assert_allclose(
            other.amplitude * cd, base.amplitude * base.damper_coefficient, rtol=1e-12
        )
        np.testing.assert_array_equal(other.omega, base.omega)


def test_equivalent_damping_balances_the_mode(paper_model):
    # with c = (8 / 3 pi) C_d X_m the linear system has the pure imaginary pair +- i Omega
    hb = harmonic_balance(paper_model, [250.0, 2000.0])
    for v, x, w in zip(hb.velocity, hb.amplitude, hb.omega, strict=True):
        c = EQUIVALENT_DAMPING_FACTOR * hb.damper_coefficient * x[paper_model.damper_state]
        mass, k0, k1, _ = paper_matrices()
        z = 1j * w * mass + k0 + v * k1 + c * np.outer([1.0, 0, 0], [1.0, 0, 0])
        assert abs(np.linalg.det(z)) < 1e-9 * np.prod(np.linalg.norm(z, axis=1))


def brute_force_cycle_count(model: ShimmyModel, velocity: float) -> int:
    """Crossings of the imaginary axis by a complex pair as c runs over (0, inf), by scan.

    A pair crossing changes the count of unstable eigenvalues by 2, a real eigenvalue passing
    through 0 by 1 (no cycle); the grid is fine enough that events do not share a cell."""
    a = model.state_matrix(velocity)
    b = model.mass_inverse @ model.damper_vector
    bc = np.zeros_like(a)
    bc[:, model.damper_state] = b
    c = (
        np.concatenate([[0.0], np.geomspace(1e-6, 1e6, 24001)])
        * np.linalg.norm(a)
        / np.linalg.norm(b)
    )
    s = np.linalg.eigvals(a[None] - c[:, None, None] * bc[None])
    unstable = (s.real > 0).sum(axis=1)
    return int((np.abs(np.diff(unstable)) == 2).sum())


def random_gear(seed: int) -> ShimmyModel:
    """A random second-order model q'' + C q' + (K + V K_c) q + d sgn(q'_m) q'_m^2 = 0,
    x = (q', q): circulatory stiffness makes flutter-like cycles, often several per speed."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 3))
    zero, eye = np.zeros((k, k)), np.eye(k)
    damping = 0.1 * abs(rng.standard_normal()) * eye + 0.3 * rng.standard_normal((k, k))
    k0 = np.block([[damping, np.diag(rng.uniform(0.5, 3, k))], [-eye, zero]])
    k1 = np.block([[0.3 * rng.standard_normal((k, k)), rng.standard_normal((k, k))], [zero, zero]])
    return ShimmyModel(
        np.eye(2 * k),
        k0,
        k1,
        np.concatenate([rng.standard_normal(k), np.zeros(k)]),
        damper_state=int(rng.integers(k)),
        damper_coefficient=1.0,
        states=tuple(f"x{i}" for i in range(2 * k)),
        output_state=0,
    )


@pytest.mark.parametrize("seed", [1, 3, 8, 13, 16, 17, 19, 22, 26])
def test_every_cycle_is_found(seed):
    model = random_gear(seed)
    velocities = np.linspace(0.0, 3.0, 4)
    hb = harmonic_balance(model, velocities)
    assert hb.converged.all()
    for i, v in enumerate(velocities):
        assert np.sum(hb.velocity_index == i) == brute_force_cycle_count(model, v), (seed, v)


def test_several_cycles_at_one_speed():
    hb = harmonic_balance(random_gear(17), [0.0])
    assert hb.velocity.size == 3
    assert np.all(np.diff(hb.amplitude[:, 0]) > 0)  # ordered by amplitude
    assert hb.stable.any() and not hb.stable.all()
