"""Linear stability: batched eigenvalues and crossings of the stability boundary."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import eigvals

from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.linear import (
    critical_speeds,
    eigenvalues,
    eigenvectors_3,
    spectra,
    stability_margin,
)
from tests.conftest import paper_matrices


def test_batched_eigenvalues_match_generalized_problem(paper_model):
    mass, k0, k1, _ = paper_matrices()
    velocities = np.array([0.0, 150.0, 196.0, 600.0, 6000.0])
    batched = eigenvalues(paper_model, velocities)
    for v, s in zip(velocities, batched, strict=True):
        # Eq. (14) as the generalized problem -K u = s M u, solved by QZ, no inverse of M
        ref = eigvals(-(k0 + v * k1), mass)
        ref = ref[np.argsort(-ref.real, kind="stable")]
        np.testing.assert_allclose(np.sort_complex(s), np.sort_complex(ref), rtol=1e-9)
    assert np.all(np.diff(batched.real, axis=-1) <= 0)


def test_margin_vanishes_at_v0_and_changes_sign(paper_model):
    for c in critical_speeds(paper_model, (1.0, 1e4)):
        s = eigenvalues(paper_model, c.V0)
        assert abs(s[0].real) < 1e-9 * abs(s[0])
        assert abs(abs(s[0].imag) - c.omega0) < 1e-9 * c.omega0
        below, above = stability_margin(paper_model, [c.V0 * (1 - 1e-6), c.V0 * (1 + 1e-6)])
        if c.direction == "destabilizing":
            assert below < 0 < above
        else:
            assert above < 0 < below


def test_no_crossing_in_range(paper_model):
    assert critical_speeds(paper_model, (1.0, 150.0)) == []
    assert critical_speeds(paper_model, (300.0, 5000.0)) == []


def test_range_from_zero_and_narrow_brackets(paper_model):
    wide = critical_speeds(paper_model, (0.0, 1e4))
    narrow = critical_speeds(paper_model, (196.0, 196.5), grid_points=10)
    assert len(wide) == 2
    assert narrow[0].V0 == pytest.approx(wide[0].V0, rel=1e-12)


def divergence_model() -> ShimmyModel:
    """x' = -(1 - V / 100) x, y' = -2 y: a real eigenvalue crosses zero at V = 100."""
    return ShimmyModel.from_damper(
        np.eye(2),
        np.diag([1.0, 2.0]),
        np.diag([-0.01, 0.0]),
        np.array([1.0, 0.0]),
        damper_state=0,
        damper_coefficient=1.0,
        states=("x", "y"),
        output_state=0,
    )


def test_divergence_is_told_from_hopf():
    (c,) = critical_speeds(divergence_model(), (1.0, 1000.0))
    assert c.kind == "divergence"
    assert c.V0 == pytest.approx(100.0, rel=1e-12)
    assert c.omega0 == 0.0
    assert c.direction == "destabilizing"


def test_bad_range_is_refused(paper_model):
    with pytest.raises(ValueError):
        critical_speeds(paper_model, (10.0, 10.0))
    with pytest.raises(ValueError):
        critical_speeds(paper_model, (-1.0, 10.0))


def test_a_neutral_coordinate_changes_nothing(paper_model):
    """A free coordinate (z' = 0, eigenvalue 0 at every V) neither shimmies nor diverges."""
    n = paper_model.n_states
    mass, k0, k1 = (np.zeros((n + 1, n + 1)) for _ in range(3))
    mass[:n, :n], k0[:n, :n] = paper_model.mass, paper_model.stiffness
    k1[:n, :n], mass[n, n] = paper_model.stiffness_velocity, 1.0
    free = ShimmyModel.from_damper(
        mass, k0, k1, np.append(paper_model.damper_vector, 0.0), 0, 2268.0,
        (*paper_model.states, "z"), 1,
    )  # fmt: skip
    with_free = critical_speeds(free, (1.0, 1e4))
    plain = critical_speeds(paper_model, (1.0, 1e4))
    assert [c.kind for c in with_free] == ["hopf", "hopf"]
    np.testing.assert_allclose([c.V0 for c in with_free], [c.V0 for c in plain], rtol=1e-10)
    assert [c.direction for c in with_free] == [c.direction for c in plain]


@settings(max_examples=80, deadline=None)
@given(
    st.integers(1, 6),
    st.integers(1, 4),
    st.sampled_from(["general", "symmetric", "triangular", "zero"]),
    st.integers(0, 2**32 - 1),
)
def test_spectra_equal_numpy_eigvals_bit_for_bit(n, count, kind, seed):
    # real spectra (symmetric, triangular, zero) come back real, as numpy's do
    a = np.random.default_rng(seed).normal(size=(count, n, n)) * 10.0 ** (seed % 7 - 3)
    if kind == "symmetric":
        a = a + a.transpose(0, 2, 1)
    elif kind == "triangular":
        a = np.triu(a)
    elif kind == "zero":
        a = np.zeros_like(a)
    got, want = spectra(a), np.linalg.eigvals(a)
    assert got.dtype == want.dtype and got.shape == want.shape
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(spectra(a[0]), np.linalg.eigvals(a[0]))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_spectra_refuse_what_numpy_refuses(bad):
    a = np.eye(3)
    a[1, 2] = bad
    with pytest.raises(np.linalg.LinAlgError):
        spectra(a)
    with pytest.raises(np.linalg.LinAlgError):
        spectra(np.ones((2, 3)))
    assert spectra(np.zeros((0, 3, 3))).shape == np.linalg.eigvals(np.zeros((0, 3, 3))).shape


def test_spectra_fail_where_lapack_does_as_numpy_does_and_silently():
    # finite, but LAPACK does not converge (a blown-up orbit's Jacobian, clipped to the
    # largest float): numpy's LinAlgError, and no warning of the failure's float flags
    big = np.finfo(float).max
    a = np.array(
        [
            [-0.41399562265454154, big, -0.8195156015101923],
            [-big, 0.8757949584302469, -0.5738688725994918],
            [-0.307976369110124, 0.8101915162471502, -0.0979617849660991],
        ]
    )
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.eigvals(a)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(np.linalg.LinAlgError):
            spectra(a)


def test_spectra_of_other_types_are_numpys():
    a = np.random.default_rng(3).normal(size=(2, 3, 3))
    for typed in (a.astype(np.float32), a.astype(complex), (a * 10).astype(int)):
        got, want = spectra(typed), np.linalg.eigvals(typed)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)


def _with_spectrum(real: np.ndarray, imag: np.ndarray, seed: int) -> np.ndarray:
    """A real matrix whose eigenvalues are known: real eigenvalues and pairs real +- i imag,
    as 1 x 1 and 2 x 2 blocks, behind a random similarity."""
    rng = np.random.default_rng(seed)
    blocks = []
    for re, im in zip(real, imag, strict=True):
        blocks.append([[re]] if im == 0 else [[re, im], [-im, re]])
    n = sum(len(b) for b in blocks)
    d = np.zeros((n, n))
    at = 0
    for b in blocks:
        k = len(b)
        d[at : at + k, at : at + k] = b
        at += k
    s = rng.standard_normal((n, n)) + 2 * np.eye(n)
    return s @ d @ np.linalg.inv(s)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from([0.0, 1e-14, -1e-14, 1e-9, -1e-9, 1e-3, -1e-3, 0.5, -0.5, -20.0]),
            st.sampled_from([0.0, 0.0, 1.0, 30.0]),
        ),
        min_size=1,
        max_size=3,
    ),
    st.integers(0, 2**16),
)
def test_unstable_matches_the_eigenvalues_and_the_known_spectrum(modes, seed):
    # Routh-Hurwitz where it is sure, the eigenvalues where a mode is near the axis
    from shimmy_cli.solvers.linear import unstable

    real = np.array([re for re, _ in modes])
    imag = np.array([im for _, im in modes])
    a = _with_spectrum(real, imag, seed)
    if a.shape[-1] > 4:
        a = a[:4, :4]  # still a real matrix: the eigenvalues decide
    margin = np.linalg.eigvals(a).real.max()
    assert unstable(a) == (margin > 0)
    if a.shape[-1] == len(real) + (imag != 0).sum() and np.abs(real).min() >= 1e-3:
        assert unstable(a) == (real.max() > 0)  # far from the axis: the construction's truth


def test_unstable_batches_with_neutral_modes_and_large_systems():
    from shimmy_cli.solvers.linear import margin_of, neutral_counts, unstable

    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 4, 5, 6):
        a = rng.standard_normal((3, 500, n, n)) - rng.uniform(0, 2, (3, 500, 1, 1)) * np.eye(n)
        s = np.linalg.eigvals(a)
        np.testing.assert_array_equal(unstable(a), margin_of(s) > 0)
        # a neutral coordinate: its zero eigenvalue is left out by the eigenvalues' count
        z = a.copy()
        z[..., 0] = 0.0
        neutral = neutral_counts(np.linalg.eigvals(z))
        got = unstable(z, neutral[:, None])
        np.testing.assert_array_equal(got, margin_of(np.linalg.eigvals(z), neutral[:, None]) > 0)


def test_unstable_refuses_what_eigvals_refuses():
    from shimmy_cli.solvers.linear import unstable

    with pytest.raises(np.linalg.LinAlgError):
        unstable(np.array([[np.nan, 0.0], [0.0, -1.0]]))


@pytest.mark.parametrize("grid_points", [201, 2001])
def test_batched_crossings_equal_one_model_at_a_time(paper_model, grid_points):
    # the Hurwitz brackets of the batch against each model's own search
    from shimmy_cli.solvers.linear import critical_speeds_batch

    rng = np.random.default_rng(3)
    models = []
    for trail in rng.normal(3.0, 1.0, 40):
        k1 = paper_model.stiffness_velocity.copy()
        k1[0, 0] *= trail / 3.0
        models.append(dataclasses.replace(paper_model, stiffness_velocity=k1))
    batch = critical_speeds_batch(models, (1.0, 1e4), grid_points)
    for model, found in zip(models, batch, strict=True):
        alone = critical_speeds(model, (1.0, 1e4), grid_points)
        assert [c.kind for c in found] == [c.kind for c in alone]
        assert [c.direction for c in found] == [c.direction for c in alone]
        np.testing.assert_allclose([c.V0 for c in found], [c.V0 for c in alone], rtol=1e-12)


@pytest.mark.parametrize("scale", [1e-106, 1e-107, 1e-108, 1e-109, 1e-150, 1e60, 1e150])
def test_unstable_at_extreme_scales_matches_the_eigenvalues(paper_model, scale):
    # a condition's rounding scale near underflow, or products overflowing, leave the verdict
    # to the eigenvalues, silently (found in review: at 1e-109 V = 196.3 was judged stable)
    from shimmy_cli.solvers.linear import margin_of, unstable

    a = paper_model.state_matrix(np.linspace(190.0, 200.0, 101)) * scale  # V0 = 196.26
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = unstable(a)
    np.testing.assert_array_equal(got, margin_of(np.linalg.eigvals(a)) > 0)


@pytest.mark.parametrize("scale", [1.0, 1e-150, 1e-160, 1e-300])
def test_brent_root_of_tiny_values_is_scipys(scale):
    # a margin of 1e-154 (a mass of 1e150) had its interpolation's differences underflow to
    # 0: ZeroDivisionError; it bisects there now, as scipy's brentq does
    from scipy.optimize import brentq

    from shimmy_cli.solvers.roots import brent_root

    def f(x: float) -> float:
        return scale * (x - 0.3) * (1 + x) ** 3

    assert brent_root(f, 0.0, 1.0) == pytest.approx(brentq(f, 0.0, 1.0), abs=4e-12)


@pytest.mark.parametrize("factor", [1e-8, 1e12, 1e16, 1e100])
def test_a_model_in_slower_units_has_the_same_crossings(paper_model, factor):
    """M -> c M is the same gear with time in units c times longer (Eq. 1): every
    eigenvalue is divided by c, so V0, kind, direction and the rest state's stability stay,
    and Omega0 is divided by c. Tolerances fixed in 1/s had read the slow gear's Hopf
    points as divergence and its rest state as neutral."""
    import shimmy_cli as shimmy

    slow = dataclasses.replace(paper_model, mass=factor * paper_model.mass)
    plain, scaled = (critical_speeds(m, (1.0, 1e4)) for m in (paper_model, slow))
    assert [c.kind for c in scaled] == [c.kind for c in plain] == ["hopf", "hopf"]
    assert [c.direction for c in scaled] == [c.direction for c in plain]
    np.testing.assert_allclose([c.V0 for c in scaled], [c.V0 for c in plain], rtol=1e-9)
    np.testing.assert_allclose(
        [c.omega0 * factor for c in scaled], [c.omega0 for c in plain], rtol=1e-9
    )
    rest = [shimmy.rest_stability(m, (1.0, 1e4)) for m in (paper_model, slow)]
    assert [r["stability"] for r in rest[1]] == [r["stability"] for r in rest[0]]
    assert [r["stability"] for r in rest[0]] == ["stable", "unstable", "stable"]


@pytest.mark.parametrize("factor", [1e-8, 1e8])
def test_an_equation_multiplied_through_is_the_same_gear(paper_model, factor):
    """Row j of M, K0, K1 and of every element's output times c is the same equation: the
    model builds (its M had been refused as singular by a condition number that the row's
    scale set: 2.7e12 at c = 1e8) and its crossings are the gear's."""
    from shimmy_cli.models.elements import Element

    row = np.ones(paper_model.n_states)
    row[0] = factor
    scaled = dataclasses.replace(
        paper_model,
        mass=row[:, None] * paper_model.mass,
        stiffness=row[:, None] * paper_model.stiffness,
        stiffness_velocity=row[:, None] * paper_model.stiffness_velocity,
        elements=tuple(
            Element(e.name, e.law, e.parameters, e.input, row * e.output, e.constants)
            for e in paper_model.elements
        ),
    )
    plain, other = (critical_speeds(m, (1.0, 1e4)) for m in (paper_model, scaled))
    np.testing.assert_allclose([c.V0 for c in other], [c.V0 for c in plain], rtol=1e-9)
    np.testing.assert_allclose([c.omega0 for c in other], [c.omega0 for c in plain], rtol=1e-9)


def test_eigenvectors_3_solve_a_u_equals_s_u():
    # the step plan's lead vector and harmonic balance's right and left vectors: the cross
    # product of two rows of A - s I, against the defining identity A u = s u
    rng = np.random.default_rng(7)
    a = rng.normal(size=(200, 3, 3)) * 10.0 ** rng.uniform(-3, 3, size=(200, 1, 1))
    a[0] = np.diag([2.0, 2.0, 1.0])  # the lead s = 2 twice: every cross product of A - 2I is 0
    a[1] = [[0.0, 1.0, 0.0], [-1e4, -2.0, 5.0], [0.0, 0.0, -3.0]]  # an oscillator and a lag
    s = np.linalg.eigvals(a)
    lead = s[np.arange(200), s.real.argmax(axis=1)]
    u = eigenvectors_3(a, lead)
    residual = np.abs(np.einsum("pij,pj->pi", a, u) - lead[:, None] * u).max(axis=1)
    size = np.abs(a).max(axis=(1, 2)) * np.abs(u).max(axis=1)
    assert np.all(np.abs(u).max(axis=1) > 0)
    assert np.all(residual <= 1e-12 * size), residual / size


def test_spectral_radius_bound_bounds_the_radius():
    # Fujiwara's bound of the characteristic polynomial: rho <= B <= 2 n rho
    from shimmy_cli.solvers.linear import spectral_radius_bound

    rng = np.random.default_rng(3)
    a = rng.normal(size=(500, 3, 3)) * 10.0 ** rng.uniform(-4, 4, size=(500, 1, 1))
    rho = np.abs(np.linalg.eigvals(a)).max(axis=-1)
    bound = spectral_radius_bound(a)
    assert np.all(bound >= rho * (1 - 1e-12)) and np.all(bound <= 6 * rho * (1 + 1e-12))
    four = rng.normal(size=(20, 4, 4))
    np.testing.assert_array_equal(
        spectral_radius_bound(four), np.abs(np.linalg.eigvals(four)).max(axis=-1)
    )


def _exact_eigenvalues(a: np.ndarray) -> np.ndarray:
    """Eigenvalues of one real matrix in 50-digit arithmetic (mpmath), the reference."""
    import mpmath

    with mpmath.workdps(50):
        values, _ = mpmath.eig(mpmath.matrix(a.tolist()))
        return np.array([complex(v) for v in values])


def _matched_error(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Per value of ``want``, its distance to the nearest of ``got`` (each matched once)."""
    left = list(got)
    errors = []
    for w in sorted(want, key=lambda z: -abs(z)):
        k = int(np.argmin([abs(g - w) for g in left]))
        errors.append(abs(left.pop(k) - w))
    return np.array(errors)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from(["general", "oscillator", "units", "close", "real", "near_double", "pair"]),
    st.sampled_from(["certified", "multiplier"]),
)
def test_eigenvalues_3_are_never_worse_than_lapack_by_more_than_certified(seed, kind, bound):
    # against 50-digit eigenvalues: every root is within the certified bound of the exact
    # one, or no further from it than LAPACK's (a matrix that failed the bound takes LAPACK)
    from shimmy_cli.solvers.linear import CERTIFIED_ERROR, MULTIPLIER_ERROR, eigenvalues_3

    tolerance = CERTIFIED_ERROR if bound == "certified" else MULTIPLIER_ERROR

    rng = np.random.default_rng(seed)
    a = rng.normal(size=(8, 3, 3)) * 10.0 ** rng.uniform(-6, 6, size=(8, 1, 1))
    if kind == "oscillator":  # a gear's shape: a lightly damped pair and a fast lag
        w = 10.0 ** rng.uniform(0, 3, size=8)
        a[:, 0] = 0.0
        a[:, 0, 1] = 1.0
        a[:, 1, 0] = -(w**2)
        a[:, 2, 2] = -(10.0 ** rng.uniform(1, 5, size=8))
    elif kind == "units":  # states in units far apart: D^-1 A D
        d = 10.0 ** rng.uniform(-8, 8, size=(8, 3))
        a = a / d[:, :, None] * d[:, None, :]
    elif kind == "close":  # two eigenvalues 1e-7 apart
        q = np.linalg.qr(rng.normal(size=(8, 3, 3)))[0]
        lam = np.stack([np.ones(8), 1 + 1e-7 * np.ones(8), rng.normal(size=8)], axis=1)
        a = q @ (lam[:, :, None] * np.swapaxes(q, 1, 2))
    elif kind == "real":  # three real eigenvalues
        v = rng.normal(size=(8, 3, 3))
        a = v @ (rng.normal(size=(8, 3))[:, :, None] * np.linalg.inv(v))
    elif kind in ("near_double", "pair"):  # two roots 1e-12-1e-3 apart, or a pair near the
        # real axis, beside a third up to 1e8 times larger, in a skewed basis
        r = rng.normal(size=8)
        gap = np.abs(r) * 10.0 ** rng.uniform(-12, -3, size=8)
        a = np.zeros((8, 3, 3))
        a[:, 0, 0], a[:, 1, 1] = r, r + (gap if kind == "near_double" else 0.0)
        if kind == "pair":
            a[:, 0, 1], a[:, 1, 0] = gap, -gap
        a[:, 2, 2] = r * 10.0 ** rng.uniform(0, 8, size=8) * rng.choice([-1, 1], size=8)
        v = np.eye(3) + 10.0 ** rng.uniform(-3, 0, size=(8, 1, 1)) * rng.normal(size=(8, 3, 3))
        a = v @ a @ np.linalg.inv(v)
    got, lapack = eigenvalues_3(a, tolerance), np.linalg.eigvals(a)
    for k in range(8):
        exact = _exact_eigenvalues(a[k])
        ours, theirs = _matched_error(got[k], exact), _matched_error(lapack[k], exact)
        allowed = 1.02 * tolerance * np.abs(exact).max()  # first order, within 1 %
        assert np.all((ours <= allowed) | (ours <= theirs * (1 + 1e-9))), (k, ours, theirs)


def test_eigenvalues_3_next_to_a_double_root_are_within_their_bound():
    # found in review: two roots ~3e-6 apart beside one of 7e5 (and 1e-6 apart beside 3e7)
    # passed the first-order bound 1.99x and 1.72x past it, a near-real pair as two reals;
    # a bound must now also be within 1 % of the root's distance to the others
    from shimmy_cli.solvers.linear import CERTIFIED_ERROR, MULTIPLIER_ERROR, eigenvalues_3

    cases = [
        (MULTIPLIER_ERROR, [[-1.3295937434350751, 7.1998007550661894e-02, 9.2875250176431521e01],
                            [1.2665736317886402, -1.2546027971924594, -3.4416594426838151e02],
                            [2.5908566098500046e03, -5.4575950812606266e02, -7.0401423204805586e05]]),
        (CERTIFIED_ERROR, [[8.3331228323854534e-01, 1.1711740013996830e-01, -4.1416101975428575e02],
                           [1.9576725326803661e01, 1.3699723709034165e01, -4.1643301738040282e04],
                           [1.3121764592414407e04, 8.7545372042635936e03, -2.7912410325299513e07]]),
    ]  # fmt: skip
    for tolerance, a in cases:
        a = np.array(a)
        exact = _exact_eigenvalues(a)
        got = eigenvalues_3(a, tolerance)
        assert _matched_error(got, exact).max() <= tolerance * np.abs(exact).max()


def test_eigenvalues_3_take_numpys_conversions_and_errors():
    # integers (whose products would wrap), float32, complex and a non-square stack go to
    # np.linalg.eigvals as they are; entries near 1e150 overflow quietly, to LAPACK
    import warnings

    from shimmy_cli.solvers.linear import batch_eigenvalues, eigenvalues_3

    big = np.array([[3_000_000, 1, 0], [0, 2_000_000, 1], [1, 0, 2_500_000]])
    np.testing.assert_allclose(sorted(eigenvalues_3(big).real), [2e6, 2.5e6, 3e6], rtol=1e-12)
    for a in (big.astype(np.float32), big + 1j * np.eye(3), np.tile(big, (200, 1, 1))):
        got, want = eigenvalues_3(a), np.linalg.eigvals(a)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
    with pytest.raises(np.linalg.LinAlgError):
        batch_eigenvalues(np.ones((384, 3)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        huge = np.random.default_rng(1).normal(size=(200, 3, 3)) * 1e150
        got = eigenvalues_3(huge)
    np.testing.assert_allclose(np.abs(got).max(axis=1), np.abs(np.linalg.eigvals(huge)).max(axis=1))


def test_eigenvalues_3_come_as_numpys():
    # conjugate pairs exactly, +imag first after the real root; real where every one is;
    # numpy's errors for what it refuses; empty in, empty out
    from shimmy_cli.solvers.linear import eigenvalues_3

    a = np.array([[[0.0, 1.0, 0.0], [-4.0, -0.2, 1.0], [0.0, 0.0, -3.0]], np.diag([1.0, 2, 3])])
    s = eigenvalues_3(a)
    assert s.dtype == complex and s.shape == (2, 3)
    assert s[0, 0].imag == 0 and s[0, 1].imag > 0 and s[0, 2] == s[0, 1].conj()
    np.testing.assert_allclose(s[0, 1], -0.1 + 1j * np.sqrt(4 - 0.01), rtol=1e-15)
    np.testing.assert_allclose(sorted(s[1].real), [1.0, 2.0, 3.0], rtol=1e-15)
    real = eigenvalues_3(a[1:])
    assert real.dtype == float and eigenvalues_3(a[1]).shape == (3,)
    assert eigenvalues_3(np.zeros((0, 3, 3))).shape == (0, 3)
    with pytest.raises(np.linalg.LinAlgError):
        eigenvalues_3(np.full((1, 3, 3), np.nan))


def test_eigenvalues_3_of_the_paper_gear_are_lapacks(paper_model):
    # the state matrices the step plans and harmonic balance take, over the whole range
    from shimmy_cli.solvers.linear import eigenvalues_3

    a = paper_model.state_matrix(np.linspace(1.0, 5000.0, 2001))
    got, want = eigenvalues_3(a), np.linalg.eigvals(a)
    size = np.abs(want).max(axis=1)
    for k in range(0, 2001, 50):
        assert np.all(_matched_error(got[k], want[k]) <= 1e-14 * size[k])
