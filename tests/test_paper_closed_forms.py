"""The paper's closed forms for its nose gear, Eq. (42)-(49), against the general matrix solver.

The closed forms are evaluated here from the physical parameters alone. Where the OCR'd text
is misprinted (see the seed README), the corrected form is used and the printed one is shown
to disagree with the matrices of Eq. (35), which are the authority.
"""

from __future__ import annotations

import numpy as np
import pytest

from shimmy_cli.solvers.linear import critical_speeds
from shimmy_cli.solvers.perturbation import multiple_scales
from tests.conftest import PAPER, paper_constants, paper_matrices

I = PAPER["inertia"]  # noqa: E741 - the paper's symbol
CT = PAPER["pivot_damping"]
KT = PAPER["pivot_stiffness"]
LAM = PAPER["relaxation_length"]
CD = PAPER["damper_coefficient"]
K = paper_constants()


def eq42_roots(k_last: float) -> np.ndarray:
    # Eq. (42): V0^2 + V0 (lambda C_t / I + k3 k4 lambda / C_t) + k lambda^2 / I = 0
    coeffs = [1.0, LAM * CT / I + K["k3"] * K["k4"] * LAM / CT, k_last * LAM**2 / I]
    return np.sort(np.roots(coeffs).real)


@pytest.fixture(scope="module")
def crossings(paper_model):
    return critical_speeds(paper_model, (1.0, 10000.0))


@pytest.fixture(scope="module")
def results(paper_model, crossings):
    return [multiple_scales(paper_model, c) for c in crossings]


def test_model_matrices_are_eq35(paper_model):
    mass, k0, k1, d = paper_matrices()
    np.testing.assert_allclose(paper_model.mass, mass, rtol=1e-15)
    np.testing.assert_allclose(paper_model.stiffness, k0, rtol=1e-15)
    np.testing.assert_allclose(paper_model.stiffness_velocity, k1, rtol=1e-15)
    np.testing.assert_allclose(
        paper_model.damper_coefficient * paper_model.damper_vector, d, rtol=1e-15
    )


def test_eq42_with_k1_gives_both_critical_speeds(crossings):
    expected = eq42_roots(K["k1"])
    assert [c.kind for c in crossings] == ["hopf", "hopf"]
    np.testing.assert_allclose([c.V0 for c in crossings], expected, rtol=1e-10)
    assert [c.direction for c in crossings] == ["destabilizing", "restabilizing"]


def test_eq42_as_printed_with_k_t_disagrees_with_eq14(crossings):
    printed = eq42_roots(KT)
    # the misprint moves the first shimmy speed by far more than any numerical error
    assert abs(printed[0] / crossings[0].V0 - 1) > 0.05


def test_eq43_frequency(crossings):
    for c in crossings:
        omega0 = np.sqrt((LAM * K["k1"] + CT * c.V0) / (I * LAM))  # Eq. (43)
        assert c.omega0 == pytest.approx(omega0, rel=1e-10)


def test_eq44_eq45_eigenvectors(crossings, results):
    for c, r in zip(crossings, results, strict=True):
        v0, w = c.V0, c.omega0
        u = np.array([1j * w, 1.0, -K["k4"] * v0 / (v0 + 1j * LAM * w)])  # Eq. (44)
        v = np.array([1.0, -K["k3"] / (1j * LAM * w + v0), 1j * I * w])  # Eq. (45)
        np.testing.assert_allclose(r.u, u, rtol=1e-9)
        np.testing.assert_allclose(r.v, v, rtol=1e-9)
        assert (r.u_scaled_by, r.v_scaled_by) == ("theta", "theta_dot")


def corrected_alpha(v0: float, w: float) -> complex:
    """Eq. (46)-(47) re-derived from Eq. (23) with (44)-(45): squared denominators, lambda^2."""
    k34 = K["k3"] * K["k4"]
    den = (LAM**2 * w**2 + v0**2) ** 2
    alpha_r = CT + LAM * k34 * v0 * (v0**2 - LAM**2 * w**2) / den
    alpha_i = 2 * I * w - 2 * LAM**2 * k34 * v0**2 * w / den
    return complex(alpha_r, alpha_i)


def test_eq46_eq47_alpha(crossings, results):
    for c, r in zip(crossings, results, strict=True):
        assert r.alpha == pytest.approx(corrected_alpha(c.V0, c.omega0), rel=1e-9)


def test_eq46_as_printed_disagrees(crossings, results):
    c, r = crossings[0], results[0]
    k34 = K["k3"] * K["k4"]
    printed_r = CT + LAM * k34 * c.V0 * (c.V0**2 - LAM * c.omega0**2) / (
        LAM**2 * c.omega0**2 + c.V0**2
    )
    assert abs(printed_r / r.alpha.real - 1) > 0.1


def test_eq48_beta(crossings, results):
    for c, r in zip(crossings, results, strict=True):
        v0, w = c.V0, c.omega0
        k34 = K["k3"] * K["k4"]
        bracket = complex(-2 * LAM**2 * w**2 * v0, LAM**3 * w**3 - LAM * w * v0**2)
        beta_per_v1 = k34 / corrected_alpha(v0, w) * bracket / (v0**2 + LAM**2 * w**2) ** 2
        assert r.beta_per_velocity == pytest.approx(beta_per_v1, rel=1e-9)


def test_eq49_gamma(crossings, results):
    for c, r in zip(crossings, results, strict=True):
        gamma = 16 * c.omega0**2 * CD * 1j / (3 * np.pi * corrected_alpha(c.V0, c.omega0))
        assert r.gamma == pytest.approx(gamma, rel=1e-9)
        assert r.criticality == "supercritical"  # the paper: gamma_R > 0, a stable cycle


def test_cycle_lies_between_the_two_crossings(results):
    assert [r.cycle_side for r in results] == ["above", "below"]
