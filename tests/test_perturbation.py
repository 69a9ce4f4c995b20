"""Multiple scales (Eq. 13-34): identities, invariances and convergence as V -> V0."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from shimmy_cli.solvers.harmonic_balance import harmonic_balance
from shimmy_cli.solvers.linear import critical_speeds, eigenvalues
from shimmy_cli.solvers.perturbation import (
    first_harmonic_coefficient,
    limit_cycle_amplitude,
    limit_cycle_frequency,
    multiple_scales,
    multiple_scales_coefficients,
)


@pytest.fixture(scope="module")
def crossings(paper_model):
    return critical_speeds(paper_model, (1.0, 1e4))


@pytest.mark.parametrize("u_m", [1j, 1.0, 0.3 - 2.0j, -1.7 + 0.2j, 106.6j])
def test_f1_closed_form_against_quadrature(u_m):
    # Eq. (16) with A = 1: (1 / 2 pi) int sgn(q) q^2 e^{-i psi}, q = u e^{i psi} + conj(u) e^{-i psi}
    def q(psi):
        return 2 * (u_m * np.exp(1j * psi)).real

    def part(f):
        return quad(
            lambda p: f(np.sign(q(p)) * q(p) ** 2 * np.exp(-1j * p)), 0, 2 * np.pi, limit=200
        )[0]

    numeric = complex(part(np.real), part(np.imag)) / (2 * np.pi)
    assert first_harmonic_coefficient(u_m) == pytest.approx(numeric, rel=1e-9)


def test_growth_rate_is_eigenvalue_derivative(paper_model, crossings):
    # -b = ds/dV at V0: the multiple-scales linear coefficient against central differences
    for c in crossings:
        r = multiple_scales(paper_model, c)
        h = 1e-4 * c.V0
        s_plus, s_minus = (eigenvalues(paper_model, c.V0 + e)[0] for e in (h, -h))
        ds_dv = (s_plus - s_minus) / (2 * h)
        if ds_dv.imag < 0:  # the branch with Im s = +Omega0
            ds_dv = ds_dv.conjugate()
        assert r.growth_rate_slope == pytest.approx(ds_dv.real, rel=1e-6)
        assert -r.beta_per_velocity.imag == pytest.approx(ds_dv.imag, rel=1e-5)


@pytest.mark.parametrize("cu, cv", [(2.0, 1.0), (1j, 3.0), (0.3 - 0.7j, -2j), (1e3 + 5e2j, 1e-3)])
def test_amplitude_and_criticality_invariant_to_eigenvector_scaling(paper_model, crossings, cu, cv):
    c = crossings[0]
    ref = multiple_scales(paper_model, c)
    scaled = multiple_scales_coefficients(paper_model, c.V0, c.omega0, cu * ref.u, cv * ref.v)
    assert np.sign(scaled.gamma.real) == np.sign(ref.gamma.real)
    assert scaled.beta_per_velocity == pytest.approx(ref.beta_per_velocity, rel=1e-12)
    velocities = c.V0 + np.array([1.0, 10.0, 100.0])
    np.testing.assert_allclose(
        limit_cycle_amplitude(scaled, velocities),
        limit_cycle_amplitude(ref, velocities),
        rtol=1e-12,
    )
    assert scaled.frequency_slope == pytest.approx(ref.frequency_slope, rel=1e-10)


def test_amplitude_inverse_in_damper_coefficient_through_the_model(paper_model, crossings):
    # gamma is rebuilt from Eq. (16) and (22) with the other model's d = C_d d_hat
    r = multiple_scales(paper_model, crossings[0])
    v = crossings[0].V0 + np.array([5.0, 50.0])
    base = limit_cycle_amplitude(r, v)
    for cd in (1134.0, 9072.0):
        other = multiple_scales(paper_model.with_damper_coefficient(cd), crossings[0])
        np.testing.assert_allclose(limit_cycle_amplitude(other, v), base * 2268.0 / cd, rtol=1e-10)
        np.testing.assert_allclose(limit_cycle_amplitude(r, v, cd), base * 2268.0 / cd, rtol=1e-12)


def test_no_cycle_on_the_stable_side(paper_model, crossings):
    first, second = (multiple_scales(paper_model, c) for c in crossings)
    assert np.all(limit_cycle_amplitude(first, [100.0, 196.0]) == 0)
    assert np.all(limit_cycle_amplitude(second, [6000.0, 9000.0]) == 0)
    assert np.all(limit_cycle_amplitude(second, [5900.0]) > 0)


@pytest.mark.parametrize("index", [0, 1])
def test_slopes_are_the_derivatives_of_harmonic_balance_at_v0(paper_model, crossings, index):
    """Eq. (32)-(33) slopes against Richardson-extrapolated differences of harmonic balance."""
    c = crossings[index]
    r = multiple_scales(paper_model, c)
    side = 1.0 if r.cycle_side == "above" else -1.0
    h = 0.02 * (1.0 if index == 0 else 20.0)
    hb = harmonic_balance(paper_model, c.V0 + side * np.array([h, 2 * h]))
    amp_slope = 2 * hb.amplitude[0] / h - hb.amplitude[1] / (2 * h)
    freq_slope = side * (2 * (hb.omega[0] - c.omega0) / h - (hb.omega[1] - c.omega0) / (2 * h))
    np.testing.assert_allclose(r.amplitude_slope, amp_slope, rtol=1e-4)
    assert r.frequency_slope == pytest.approx(freq_slope, rel=1e-3)
    assert limit_cycle_frequency(r, r.V0) == pytest.approx(r.omega0)


@pytest.mark.parametrize("index", [0, 1])
def test_error_shrinks_linearly_as_v_approaches_v0(paper_model, crossings, index):
    """The first-order result's relative error against harmonic balance is O(V - V0)."""
    c = crossings[index]
    r = multiple_scales(paper_model, c)
    side = 1.0 if r.cycle_side == "above" else -1.0
    deltas = np.array([0.25, 1.0, 4.0, 16.0]) * (1.0 if index == 0 else 20.0)
    velocities = c.V0 + side * deltas
    hb = harmonic_balance(paper_model, velocities)
    assert hb.velocity_index.tolist() == [0, 1, 2, 3]
    amp_err = np.abs(limit_cycle_amplitude(r, velocities) / hb.amplitude - 1).max(axis=1)
    freq_err = np.abs(limit_cycle_frequency(r, velocities) - hb.omega)
    # ratio -> 1, and each 4x step closer to V0 cuts the error by about 4 (first order)
    assert amp_err[0] < 2e-3
    np.testing.assert_allclose(amp_err[1:] / amp_err[:-1], 4.0, rtol=0.25)
    # the frequency error is second order: each 4x step cuts it by about 16
    assert np.all(freq_err[1:] / freq_err[:-1] > 10)


@pytest.mark.parametrize(
    ("law", "parameters"),
    [
        ("freeplay", {"stiffness": 1e5, "gap": 1e3}),
        ("freeplay", {"stiffness": 1e5, "gap": 1e6}),
        ("freeplay", {"stiffness": 1e5, "gap": 1e100}),
        ("coulomb", {"force": 1.0, "regularization": 1e10}),
    ],
)
def test_an_element_that_never_engages_leaves_the_dampers_cycle(
    paper_model, crossings, law, parameters
):
    """A freeplay gap (or a friction law's linear zone) far past the cycle adds nothing to
    Gamma(a) there, so the first-order cycles are the paper's Eq. (27). The scan had been
    built around the gap alone: from a gap of 1e6 it began above the cycle and found none."""
    import dataclasses

    from shimmy_cli.models.elements import Element
    from shimmy_cli.solvers.perturbation import perturbation_cycles

    theta = np.eye(paper_model.n_states)[paper_model.states.index("theta")]
    moment = np.eye(paper_model.n_states)[0]
    extra = Element("extra", law, parameters, theta, moment)
    model = dataclasses.replace(paper_model, elements=(*paper_model.elements, extra))
    ms = multiple_scales(model, crossings[0])
    v = np.array([300.0, 600.0, 1500.0])
    cycles = perturbation_cycles(ms, v)
    np.testing.assert_array_equal(cycles.velocity_index, [0, 1, 2])
    expected = limit_cycle_amplitude(multiple_scales(paper_model, crossings[0]), v)
    np.testing.assert_allclose(cycles.amplitude, expected, rtol=1e-9)
    assert cycles.stable.all()
