"""Harmonic balance: against tight-tolerance integration, exact scalings, every cycle found,
any element law, and several elements (the one-harmonic equations, a second method)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shimmy_cli.errors import ModelError
from shimmy_cli.io.config import load_config
from shimmy_cli.models.build import build_model
from shimmy_cli.models.elements import Element
from shimmy_cli.models.nose_gear import nose_gear_model
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.harmonic_balance import EQUIVALENT_DAMPING_FACTOR, harmonic_balance
from shimmy_cli.solvers.linear import critical_speeds
from tests.conftest import CONFIGS, PAPER, paper_matrices, reference_amplitude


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
    return ShimmyModel.from_damper(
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


# ---------------------------------------------------------------------- any element law
# Describing functions N(S) written here from their closed forms (or by scipy's quad), so
# the checks below do not rest on shimmy_cli.models.elements.
def dead_zone_n(k: float, gap: float, big_s: float) -> float:
    """Freeplay k (s - gap sgn s) outside |s| <= gap: k (1 - (2/pi)(asin r + r sqrt(1 - r^2)))."""
    if big_s <= gap:
        return 0.0
    r = gap / big_s
    return k * (1.0 - 2.0 / np.pi * (np.arcsin(r) + r * np.sqrt(1.0 - r * r)))


def quad_n(force, big_s: float) -> float:
    """(4 / (pi S)) int_0^{pi/2} f(S cos th) cos th dth, by adaptive quadrature."""
    from scipy.integrate import quad

    value, _ = quad(lambda th: force(big_s * np.cos(th)) * np.cos(th), 0.0, np.pi / 2, limit=400,
                    epsabs=0.0, epsrel=1e-13)  # fmt: skip
    return 4.0 / (np.pi * big_s) * value


def polynomial_n(a1: float, a3: float, a5: float, big_s: float) -> float:
    """a1 s + a3 s^3 + a5 s^5: N = a1 + (3/4) a3 S^2 + (5/8) a5 S^4."""
    return a1 + 0.75 * a3 * big_s**2 + 0.625 * a5 * big_s**4


def hb_residual(mass, k0, k1, laws, velocity, omega, x) -> float:
    """|[i W M + K0 + V K1 + sum_j N_j(|c_j . X|) d_j c_j^T] X|, relative to its terms; laws
    are (c, d, N) with N(S) a function."""
    z = 1j * omega * mass + k0 + velocity * k1
    size = np.abs(z) @ np.abs(x)
    for c, d, n_of in laws:
        g = n_of(abs(c @ x)) * np.outer(d, c)
        z = z + g
        size = size + np.abs(g) @ np.abs(x)
    return float(np.abs(z @ x).max() / size.max())


# The subcritical config's two-mode flutter model (configs/subcritical.toml), its elements
# replaced by other laws: q2'' + ... + (2.99 - kf) q2 + freeplay_kf(q2) + ... = 0.
FLUTTER_K0 = np.array([[0.18, 0, 1.0, 0], [0, 0.11, 0, 2.99], [-1, 0, 0, 0], [0, -1, 0, 0]])
FLUTTER_K1 = np.array([[0, 0, -0.3, -0.2], [0, 0, 0.8, -0.5], [0, 0, 0, 0], [0, 0, 0, 0]])
E4 = np.eye(4)


def flutter_model(elements, spring_in_freeplay: float = 0.0) -> ShimmyModel:
    k0 = FLUTTER_K0.copy()
    k0[1, 3] -= spring_in_freeplay
    return ShimmyModel(
        np.eye(4), k0, FLUTTER_K1, tuple(elements), ("q1_dot", "q2_dot", "q1", "q2"), 2
    )


FREEPLAY = dict(stiffness=1.0, gap=0.1)


def freeplay_flutter() -> ShimmyModel:
    """1.0 of q2's stiffness 2.99 behind a gap of 0.1: flutters at rest above V ~ 1.03, not
    with the spring engaged below V ~ 1.98, so a freeplay cycle lies between."""
    fp = Element("fp", "freeplay", FREEPLAY, E4[3], E4[1])
    return flutter_model([fp], spring_in_freeplay=FREEPLAY["stiffness"])


def settled_cycle(model: ShimmyModel, force, velocity, x0, t_end, periods):
    """Settled amplitude (half peak-to-peak per state) and frequency of a tight DOP853 run of
    x' = A x - M^-1 F(x), with the forces F written by the caller."""
    from scipy.integrate import solve_ivp

    a = -np.linalg.inv(model.mass) @ (model.stiffness + velocity * model.stiffness_velocity)
    minv = np.linalg.inv(model.mass)
    sol = solve_ivp(lambda _t, x: a @ x - minv @ force(x), (0, t_end), x0, method="DOP853",
                    rtol=1e-10, atol=1e-13, dense_output=True)  # fmt: skip
    assert sol.success

    def window(t1: float) -> np.ndarray:
        x = sol.sol(np.linspace(t1 - periods, t1, 40001))
        return (x.max(axis=1) - x.min(axis=1)) / 2

    first, last = window(t_end - periods), window(t_end)
    np.testing.assert_allclose(first, last, rtol=1e-4)  # settled
    t = np.linspace(t_end - periods, t_end, 200001)
    xm = sol.sol(t)[model.output_state]
    up = np.flatnonzero((xm[:-1] < 0) & (xm[1:] >= 0))
    tc = t[up] - xm[up] * (t[up + 1] - t[up]) / (xm[up + 1] - xm[up])
    return last, 2 * np.pi * (len(tc) - 1) / (tc[-1] - tc[0])


def test_freeplay_cycles_solve_the_one_harmonic_equations():
    model = freeplay_flutter()
    v = np.linspace(0.5, 2.5, 21)
    hb = harmonic_balance(model, v)
    laws = [(E4[3], E4[1], lambda s: dead_zone_n(FREEPLAY["stiffness"], FREEPLAY["gap"], s))]
    assert hb.velocity.size > 5 and hb.converged.all()
    for i in range(hb.velocity.size):
        x = hb.mode_shape[i]
        r = hb_residual(model.mass, model.stiffness, model.stiffness_velocity, laws,
                        hb.velocity[i], hb.omega[i], x)  # fmt: skip
        assert r < 1e-11
        assert hb.equivalent_damping[i] == pytest.approx(laws[0][2](abs(x[3])), rel=1e-12)
        xm = x[model.phase_state]  # x_m real and positive: it peaks at t = 0
        assert abs(xm.imag) <= 1e-14 * xm.real
    # the cycles lie between the two Hopf points: rest (V ~ 1.03) and engaged spring (~ 1.98)
    assert hb.velocity.min() > 1.0 and hb.velocity.max() < 2.0
    assert np.isnan(hb.damper_coefficient)


@pytest.mark.parametrize("velocity", [1.3, 1.6])
def test_freeplay_cycle_against_solve_ivp(velocity):
    model = freeplay_flutter()
    hb = harmonic_balance(model, velocity)
    assert hb.stable.sum() == 1
    i = int(np.flatnonzero(hb.stable)[0])
    gap, k = FREEPLAY["gap"], FREEPLAY["stiffness"]

    def force(x):
        s = x[3]
        return np.array([0.0, k * (s - gap * np.sign(s)) if abs(s) > gap else 0.0, 0.0, 0.0])

    period = 2 * np.pi / hb.omega[i]
    ref, omega = settled_cycle(model, force, velocity, 1.1 * hb.mode_shape[i].real, 150.0,
                               5 * period)  # fmt: skip
    # one harmonic: the displacements to 1 %, the rates (richer in harmonics) to 5 %
    np.testing.assert_allclose(hb.amplitude[i, 2:], ref[2:], rtol=0.01)
    np.testing.assert_allclose(hb.amplitude[i], ref, rtol=0.05)
    assert hb.omega[i] == pytest.approx(omega, rel=0.01)


def test_cubic_damper_amplitudes_scale_as_the_law():
    # k3 sgn-free cubic damper on q1': N = (3/4) k3 S^2, so S scales exactly as k3^(-1/2)
    d = np.array([1.0, 0.5, 0.0, 0.0])
    v = np.linspace(1.3, 2.4, 12)
    base = harmonic_balance(
        flutter_model([Element("c", "cubic", {"coefficient": 1.0}, E4[0], d)]), v
    )
    four = harmonic_balance(
        flutter_model([Element("c", "cubic", {"coefficient": 4.0}, E4[0], d)]), v
    )
    assert base.velocity.size > 10 and base.stable.any() and not base.stable.all()
    np.testing.assert_allclose(four.amplitude * 2.0, base.amplitude, rtol=1e-12)
    np.testing.assert_allclose(four.omega, base.omega, rtol=1e-13)
    for i in range(base.velocity.size):
        laws = [(E4[0], d, lambda s: 0.75 * s * s)]
        r = hb_residual(np.eye(4), FLUTTER_K0, FLUTTER_K1, laws, base.velocity[i],
                        base.omega[i], base.mode_shape[i])  # fmt: skip
        assert r < 1e-11


@pytest.mark.parametrize(
    "element, n_of",
    [
        (
            Element("sat", "saturation", {"force": 0.05, "stiffness": 1.0}, E4[3], E4[1]),
            lambda s: quad_n(lambda u: 0.05 * np.tanh(u / 0.05), s),
        ),
        (
            Element(
                "rel",
                "quadratic_damper",
                {"coefficient": 1.0},
                [1.0, -1.0, 0, 0],
                [1.0, -0.3, 0, 0],
            ),
            lambda s: 8.0 / (3.0 * np.pi) * s,
        ),
        (
            Element(
                "fr", "coulomb", {"force": 0.02, "regularization": 1e-3}, E4[0], [1.0, 0.5, 0, 0]
            ),
            lambda s: quad_n(lambda u: 0.02 * np.tanh(u / 1e-3), s),
        ),
    ],
    ids=["saturation", "relative-rate-damper", "coulomb"],
)
def test_one_element_of_any_law_solves_the_one_harmonic_equations(element, n_of):
    spring = 1.0 if element.law == "saturation" else 0.0  # the saturating part of q2's spring
    model = flutter_model([element], spring_in_freeplay=spring)
    hb = harmonic_balance(model, np.linspace(0.5, 4.0, 29))
    assert hb.velocity.size > 5 and hb.converged.all()
    laws = [(element.input, element.output, n_of)]
    for i in range(hb.velocity.size):
        r = hb_residual(model.mass, model.stiffness, model.stiffness_velocity, laws,
                        hb.velocity[i], hb.omega[i], hb.mode_shape[i])  # fmt: skip
        assert r < 1e-10


def test_a_non_monotone_law_gives_a_cycle_for_every_amplitude():
    # f = a1 s + a3 s^3 + a5 s^5 with a3 < 0 < a5: N(S) falls then rises, so one N (one
    # frequency) can hold at two amplitudes; N is quartic in S, inverted here in closed form
    a1, a3, a5 = 0.5, -2.0, 1.5
    d = np.array([1.0, 0.5, 0.0, 0.0])
    law = Element("e", "expression", {"expression": f"{a1}*s + {a3}*s**3 + {a5}*s**5"}, E4[0], d)
    model = flutter_model([law])
    hb = harmonic_balance(model, np.linspace(0.5, 3.0, 26))
    assert hb.converged.all()
    laws = [(E4[0], d, lambda s: polynomial_n(a1, a3, a5, s))]
    doubled = 0
    for i in range(hb.velocity.size):
        x = hb.mode_shape[i]
        r = hb_residual(np.eye(4), FLUTTER_K0, FLUTTER_K1, laws, hb.velocity[i], hb.omega[i], x)
        assert r < 1e-9
        # every S > 0 with N(S) = this cycle's N is a cycle at the same V and frequency
        roots = np.roots([0.625 * a5, 0.75 * a3, a1 - hb.equivalent_damping[i]])
        big_s = np.sqrt(roots[(np.abs(roots.imag) < 1e-12) & (roots.real > 0)].real)
        same = (hb.velocity_index == hb.velocity_index[i]) & np.isclose(hb.omega, hb.omega[i])
        np.testing.assert_allclose(np.sort(hb.amplitude[same, 0]), np.sort(big_s), rtol=1e-9)
        doubled += big_s.size == 2
    assert doubled >= 2


# ---------------------------------------------------------------------- several elements
FRICTION = {"force": 500.0, "regularization": 0.01}
PIVOT_FREEPLAY = 0.002


def three_element_gear() -> ShimmyModel:
    """The paper's gear with a pivot freeplay and a swivel friction besides its damper."""
    return nose_gear_model(**PAPER, pivot_freeplay=PIVOT_FREEPLAY, swivel_friction=FRICTION)


def three_element_laws():
    torque = np.array([1.0, 0.0, 0.0])
    cd, kt = PAPER["damper_coefficient"], PAPER["pivot_stiffness"]
    f, reg = FRICTION["force"], FRICTION["regularization"]
    return [
        (np.eye(3)[0], torque, lambda s: 8.0 / (3.0 * np.pi) * cd * s),
        (np.eye(3)[1], torque, lambda s: dead_zone_n(kt, PIVOT_FREEPLAY, s)),
        (np.eye(3)[0], torque, lambda s: quad_n(lambda u: f * np.tanh(u / reg), s)),
    ]


def test_three_elements_solve_the_one_harmonic_equations():
    model = three_element_gear()
    v = np.array([40.0, 300.0, 1000.0, 2700.0, 3000.0])
    hb = harmonic_balance(model, v)
    # none at 3000 in/s: there a tight integration from theta = 0.012 decays to rest
    assert hb.converged.all() and hb.velocity_index.tolist() == [0, 1, 1, 2, 2, 3, 3]
    mass, k0, k1, _ = paper_matrices()
    k0 = k0.copy()
    k0[0, 1] -= PAPER["pivot_stiffness"]  # the pivot spring is the freeplay element
    for i in range(hb.velocity.size):
        x = hb.mode_shape[i]
        r = hb_residual(mass, k0, k1, three_element_laws(), hb.velocity[i], hb.omega[i], x)
        assert r < 1e-9
        # equivalent_damping is the first element's (the damper's) gain
        assert hb.equivalent_damping[i] == pytest.approx(
            EQUIVALENT_DAMPING_FACTOR * PAPER["damper_coefficient"] * abs(x[0]), rel=1e-12
        )
    # at each speed past 40 in/s a small unstable cycle lies inside a large stable one
    assert hb.stable.tolist() == [True, False, True, False, True, False, True]
    assert hb.damper_coefficient == PAPER["damper_coefficient"]


def test_steep_friction_cycles_are_found():
    """F tanh(s / 1e-9) beside the damper: the rest matrix's spectral radius is the friction's
    1e9 rad/s, and a crossing's imaginary part was judged against 1e-6 of it, so no cycle
    (Im s ~ 110) counted and every velocity said no_cycle. Each cycle solves the one-harmonic
    equations with the Coulomb law's closed form 4F / (pi S) (off by (s_reg / S)^2)."""
    f = 200.0
    model = nose_gear_model(**PAPER, swivel_friction={"force": f, "regularization": 1e-9})
    v = np.array([400.0, 1000.0])
    hb = harmonic_balance(model, v)
    assert hb.converged.all() and hb.velocity_index.tolist() == [0, 0, 1, 1]
    assert hb.stable.tolist() == [False, True, False, True]
    mass, k0, k1, _ = paper_matrices()
    cd = PAPER["damper_coefficient"]
    laws = [
        (np.eye(3)[0], np.eye(3)[0], lambda s: 8.0 / (3.0 * np.pi) * cd * s),
        (np.eye(3)[0], np.eye(3)[0], lambda s: 4.0 * f / (np.pi * s)),
    ]
    for i in range(hb.velocity.size):
        r = hb_residual(mass, k0, k1, laws, hb.velocity[i], hb.omega[i], hb.mode_shape[i])
        assert r < 1e-9


def test_three_elements_against_solve_ivp():
    model = three_element_gear()
    velocity = 1000.0
    hb = harmonic_balance(model, velocity)
    i = int(np.flatnonzero(hb.stable)[-1])
    laws = three_element_laws()
    kt, cd = PAPER["pivot_stiffness"], PAPER["damper_coefficient"]
    f, reg = FRICTION["force"], FRICTION["regularization"]

    def force(x):
        theta = x[1]
        spring = (
            kt * (theta - PIVOT_FREEPLAY * np.sign(theta)) if abs(theta) > PIVOT_FREEPLAY else 0.0
        )
        torque = cd * x[0] * abs(x[0]) + spring + f * np.tanh(x[0] / reg)
        return torque * laws[0][1]

    period = 2 * np.pi / hb.omega[i]
    ref, omega = settled_cycle(model, force, velocity, hb.mode_shape[i].real, 1.5, 5 * period)
    np.testing.assert_allclose(hb.amplitude[i], ref, rtol=0.03)
    assert hb.omega[i] == pytest.approx(omega, rel=0.01)


def with_negligible(model: ShimmyModel, law: str) -> ShimmyModel:
    """The model with a second element too weak to matter, on its output state: 1e-12 s^3,
    or a saturation at 1e-12 (then every N has a finite limit, so the large-amplitude
    Hopf points start branches too)."""
    n = model.n_states
    parameters = {"coefficient": 1e-12} if law == "cubic" else {"force": 1e-12, "stiffness": 1e-12}
    tiny = Element("tiny", law, parameters, np.eye(n)[model.output_state], model.elements[0].output)
    return model.with_elements((*model.elements, tiny))


@pytest.mark.parametrize(
    "which, law, velocities",
    [
        ("paper", "cubic", np.array([197.0, 300.0, 600.0, 1500.0, 5000.0, 5940.0])),
        ("subcritical", "cubic", np.linspace(1.3, 2.4, 12)),
        ("freeplay", "saturation", np.linspace(0.9, 2.1, 13)),
    ],
)
def test_one_and_several_element_methods_agree(paper_model, which, law, velocities):
    # the polynomial method (one element) and continuation + scan (several) are independent
    model = {
        "paper": lambda: paper_model,
        "subcritical": lambda: build_model(load_config(CONFIGS / "subcritical.toml").model),
        "freeplay": freeplay_flutter,
    }[which]()
    one = harmonic_balance(model, velocities)
    two = harmonic_balance(with_negligible(model, law), velocities)
    assert one.velocity.size > 5
    assert two.velocity_index.tolist() == one.velocity_index.tolist()
    np.testing.assert_allclose(two.amplitude, one.amplitude, rtol=1e-9)
    np.testing.assert_allclose(two.omega, one.omega, rtol=1e-10)
    np.testing.assert_array_equal(two.stable, one.stable)
    assert two.converged.all()
    if which == "subcritical":
        assert (np.bincount(one.velocity_index) == 2).any()  # both branches below V0


def test_several_elements_found_whichever_velocities_are_asked():
    # the damper and a pivot freeplay: at rest the gear has no pivot spring, and its only Hopf
    # point (~6180 in/s) lies far above these speeds; every cycle comes from the scan
    model = nose_gear_model(**PAPER, pivot_freeplay=PIVOT_FREEPLAY)
    v = np.array([10.0, 70.0, 400.0, 1200.0])
    together = harmonic_balance(model, v)
    assert together.velocity_index.tolist() == [0, 1, 2, 3] and together.converged.all()
    for i, velocity in enumerate(v):
        alone = harmonic_balance(model, velocity)
        np.testing.assert_allclose(alone.amplitude, together.amplitude[[i]], rtol=1e-9)


STIFF_PIVOT = {**PAPER, "pivot_stiffness": 5e7}  # lb in / rad: 20x the paper's k_t
STIFF_GAP = 5e-4  # rad, configs/pivot_freeplay.toml's


def stiff_pivot_gear() -> ShimmyModel:
    return nose_gear_model(**STIFF_PIVOT, pivot_freeplay=STIFF_GAP)


def test_stiff_pivot_freeplay_cycles_found_by_the_scan():
    # Regression: the scan measured its amplitude on theta' (the phase state), so freeplay's
    # input theta = a / |s| moved with the mode; past the gap the stiff spring flipped the
    # mode at every step, no Re s sign change was bracketed, and every speed was "diverged"
    model = stiff_pivot_gear()
    v = np.array([50.0, 200.0, 500.0])
    hb = harmonic_balance(model, v)
    assert hb.velocity_index.tolist() == [0, 1, 2]
    assert hb.converged.all() and hb.stable.all()
    torque = np.eye(3)[0]
    cd, kt = STIFF_PIVOT["damper_coefficient"], STIFF_PIVOT["pivot_stiffness"]
    laws = [
        (np.eye(3)[0], torque, lambda s: 8.0 / (3.0 * np.pi) * cd * s),
        (np.eye(3)[1], torque, lambda s: dead_zone_n(kt, STIFF_GAP, s)),
    ]
    for i in range(3):
        r = hb_residual(model.mass, model.stiffness, model.stiffness_velocity, laws,
                        hb.velocity[i], hb.omega[i], hb.mode_shape[i])  # fmt: skip
        assert r < 1e-10
        assert STIFF_GAP < hb.amplitude[i, 1] < 1.5 * STIFF_GAP  # just past the gap


@pytest.mark.slow
def test_stiff_pivot_freeplay_cycle_against_dop853():
    from scipy.integrate import solve_ivp

    model, v = stiff_pivot_gear(), 200.0
    hb = harmonic_balance(model, v)
    (i,) = np.flatnonzero(hb.stable)
    a, b = model.raw_state_matrix(v), model.mass_inverse @ np.eye(3)[0]
    cd, kt = STIFF_PIVOT["damper_coefficient"], STIFF_PIVOT["pivot_stiffness"]

    def rhs(_t, x):
        w, th, _ = x
        spring = kt * (th - STIFF_GAP * np.sign(th)) if abs(th) > STIFF_GAP else 0.0
        return a @ x - b * (cd * w * abs(w) + spring)

    period = 2 * np.pi / hb.omega[i]
    sol = solve_ivp(rhs, (0.0, 60 * period), 1.2 * hb.mode_shape[i].real, method="DOP853",
                    rtol=1e-10, atol=1e-13, dense_output=True)  # fmt: skip

    def half_range(t1):
        x = sol.sol(np.linspace(t1 - 5 * period, t1, 40001))
        return (x.max(axis=1) - x.min(axis=1)) / 2

    ref = half_range(60 * period)
    np.testing.assert_allclose(half_range(45 * period), ref, rtol=1e-6)  # settled
    # one harmonic of a cycle just past the gap, whose spring impacts fill theta' with
    # harmonics: measured theta 3.1 % off (5.672e-4 / 5.856e-4), y 10 %, Omega 7 %
    assert hb.amplitude[i, 1] == pytest.approx(ref[1], rel=0.05)
    assert hb.amplitude[i, 2] == pytest.approx(ref[2], rel=0.15)


def test_damper_coefficient_with_other_elements():
    model = three_element_gear()
    v = np.array([300.0, 1000.0])
    hb = harmonic_balance(model, v, damper_coefficient=4536.0)
    direct = harmonic_balance(model.with_damper_coefficient(4536.0), v)
    np.testing.assert_array_equal(hb.amplitude, direct.amplitude)
    assert hb.damper_coefficient == 4536.0
    # with other elements the damper no longer only scales the amplitudes
    base = harmonic_balance(model, v)
    assert not np.allclose(hb.amplitude * 2.0, base.amplitude, rtol=1e-3)
    with pytest.raises(ModelError):
        harmonic_balance(freeplay_flutter(), 1.5, damper_coefficient=1.0)


def test_paper_cycles_unchanged_with_another_damper_coefficient(paper_model):
    # the damper alone: 1 / C_d scaling for any C_d, not only powers of two
    v = np.array([250.0, 800.0])
    base = harmonic_balance(paper_model, v)
    other = harmonic_balance(paper_model, v, damper_coefficient=1000.0)
    np.testing.assert_allclose(other.amplitude * 1000.0, base.amplitude * 2268.0, rtol=1e-13)
    np.testing.assert_allclose(other.equivalent_damping, base.equivalent_damping, rtol=0)


# ---------------------------------------------------------------------- any time scale, near V0
FIVE_STATE = Path(__file__).resolve().parent / "data" / "five_state.toml"


def _five_state(time_scale: float = 1.0) -> ShimmyModel:
    """tests/data/five_state.toml (Omega0 = 105.6 rad/s) run ``time_scale`` times faster:
    M / k in place of M, so x(k t) solves it wherever x(t) solves the original."""
    model = build_model(load_config(FIVE_STATE).model)
    return ShimmyModel.from_damper(
        model.mass / time_scale, model.stiffness, model.stiffness_velocity,
        model.damper_vector, model.damper_state, model.damper_coefficient, model.states,
        model.output_state,
    )  # fmt: skip


def test_cycles_found_at_any_time_scale():
    # Regression: at Omega ~ 100 rad/s (the paper's units) the polynomial's highest
    # coefficients of five states were 1e-16 of its lowest, taken for rounding and dropped:
    # no cycle at all, where the first order, shooting and this slower copy all have one
    velocities = np.array([150.0, 180.0, 189.0])
    slow = harmonic_balance(_five_state(0.2), velocities)  # Omega0 = 21 rad/s: always found
    assert slow.converged.all() and slow.velocity.tolist() == velocities.tolist()
    for k in (2e-3, 1.0, 20.0, 2e3):
        hb = harmonic_balance(_five_state(k), velocities)
        assert hb.converged.all() and hb.velocity.tolist() == velocities.tolist(), k
        np.testing.assert_allclose(hb.amplitude, slow.amplitude, rtol=1e-8, err_msg=str(k))
        np.testing.assert_allclose(hb.omega, slow.omega * k / 0.2, rtol=1e-10, err_msg=str(k))


def test_cycles_found_next_to_v0_and_none_at_v0_to_rounding():
    # Regression: Im N = Im(-P / Q) was held to 1e-6 of N itself, which vanishes at V0 while
    # the root's rounding does not: every cycle within ~1e-5 of V0 was missed. Next to V0 the
    # amplitude is proportional to V0 - V (the branch's tangent); at V0 to rounding the rest
    # state is no cycle, as the sweep's no_cycle there
    model = _five_state()
    v0 = critical_speeds(model, (1.0, 3000.0))[0].V0
    distance = np.array([1e-3, 1e-5, 1e-7, 1e-9])
    hb = harmonic_balance(model, v0 * (1 - distance))
    assert hb.converged.all() and hb.velocity_index.tolist() == [0, 1, 2, 3]
    slope = hb.amplitude[:, model.output_state] / distance
    np.testing.assert_allclose(slope, slope[-1], rtol=2e-3)
    np.testing.assert_allclose(hb.omega, hb.omega[-1], rtol=1e-6)
    at_v0 = np.array([np.nextafter(v0, 0.0), v0, np.nextafter(v0, np.inf)])
    assert harmonic_balance(model, at_v0).velocity.size == 0


@pytest.mark.parametrize(
    ("config", "batch_rows"),
    [
        ("nose_gear.toml", 100_000),
        ("nose_gear.toml", 40),
        ("bautin.toml", 100_000),
        ("subcritical.toml", 40),
        ("nose_gear_state_space.toml", 100_000),
    ],
)
def test_a_batch_of_models_finds_each_models_own_cycles(config, batch_rows, monkeypatch):
    """harmonic_balance_models (a study's batch: models sharing their element, each with its
    own matrices; also in batches of a few models) against harmonic_balance model by model."""
    import dataclasses

    from shimmy_cli.solvers import harmonic_balance as hb_module
    from shimmy_cli.solvers.harmonic_balance import harmonic_balance_models

    monkeypatch.setattr(hb_module, "_BATCH_ROWS", batch_rows)
    base = build_model(load_config(CONFIGS / config).model)
    rng = np.random.default_rng(5)
    models = [
        dataclasses.replace(
            base,
            stiffness_velocity=base.stiffness_velocity * rng.uniform(0.8, 1.25),
            mass=base.mass * rng.uniform(0.9, 1.1, base.mass.shape[0])[:, None],
        )
        for _ in range(12)
    ]
    # and one of two elements among them, solved on its own
    models.insert(5, build_model(load_config(CONFIGS / "tire_saturation.toml").model))
    v0 = critical_speeds(base, (0.1, 1e4))[0].V0  # one-element configs: a batch; else one by one
    velocities = np.linspace(0.5 * v0, 6.0 * v0, 15)
    batched = harmonic_balance_models(models, velocities)
    assert len(batched) == len(models)
    for model, hb in zip(models, batched, strict=True):
        alone = harmonic_balance(model, velocities)
        np.testing.assert_array_equal(hb.velocity_index, alone.velocity_index)
        np.testing.assert_array_equal(hb.stable, alone.stable)
        np.testing.assert_array_equal(hb.converged, alone.converged)
        np.testing.assert_array_equal(hb.damper_coefficient, alone.damper_coefficient)
        for key in ("omega", "equivalent_damping", "amplitude", "mode_shape"):
            np.testing.assert_allclose(getattr(hb, key), getattr(alone, key), rtol=1e-12, atol=0)
    assert sum(hb.velocity.size for hb in batched) > 0  # cycles were found and compared


@pytest.mark.parametrize(
    ("config", "units", "velocities"),
    [
        ("nose_gear_state_space.toml", [1e-4, 1.0, 1e4], [200.0, 600.0]),
        ("subcritical.toml", [1e-4, 1.0, 1.0, 1e4], [1.5, 1.9, 2.2]),
    ],
)
def test_cycles_are_the_same_in_other_state_units(config, units, velocities):
    """x = S z with S diagonal is a change of units: M S, K0 S, K1 S and inputs S c give the
    same cycles, each state's amplitude divided by its s_i. With units 1e8 apart the
    one-element polynomials had lost every cycle (diverged, no_cycle)."""
    import dataclasses

    from shimmy_cli.models.build import load_model

    model = load_model(CONFIGS / config)[1]
    s = np.array(units)
    scaled = dataclasses.replace(
        model,
        mass=model.mass * s,
        stiffness=model.stiffness * s,
        stiffness_velocity=model.stiffness_velocity * s,
        elements=tuple(
            Element(e.name, e.law, e.parameters, s * e.input, e.output, e.constants)
            for e in model.elements
        ),
    )
    v = np.array(velocities)
    plain, other = harmonic_balance(model, v), harmonic_balance(scaled, v)
    assert plain.velocity_index.size >= len(velocities)
    np.testing.assert_array_equal(other.velocity_index, plain.velocity_index)
    np.testing.assert_array_equal(other.stable, plain.stable)
    np.testing.assert_allclose(other.omega, plain.omega, rtol=1e-8)
    np.testing.assert_allclose(other.amplitude * s, plain.amplitude, rtol=1e-6)


SATURATION_FREEPLAY = Path(__file__).resolve().parent / "data" / "saturation_freeplay.toml"


def test_scan_finds_the_cycle_whichever_element_comes_first():
    # Regression (round 5 R3): the scan measured a mode's amplitude on the first element
    # without a homogeneous law, the tire's saturation (y): past the stiff freeplay's corner
    # the shape flipped at every step and no cycle was found, where DOP853 settles on one
    # (theta 2.5775e-3 at 60 in/s). Now on the input whose N moves the eigenvalues most.
    model = build_model(load_config(SATURATION_FREEPLAY).model)
    swapped = ShimmyModel(
        model.mass, model.stiffness, model.stiffness_velocity, model.elements[::-1],
        model.states, model.output_state,
    )  # fmt: skip
    v = np.array([60.0, 150.0])
    hb, other = harmonic_balance(model, v), harmonic_balance(swapped, v)
    assert hb.velocity_index.tolist() == [0, 1] and hb.converged.all() and hb.stable.all()
    np.testing.assert_allclose(other.amplitude, hb.amplitude, rtol=1e-9)
    damper, sat, fp = model.elements  # the swept damper, then the file's two
    k_y, f_max = sat.values["stiffness"], sat.values["force"]
    k_t, gap = fp.values["stiffness"], fp.values["gap"]
    laws = [
        (damper.input, damper.output,
         lambda s: EQUIVALENT_DAMPING_FACTOR * model.damper_coefficient * s),
        (sat.input, sat.output, lambda s: quad_n(lambda u: f_max * np.tanh(k_y * u / f_max), s)),
        (fp.input, fp.output, lambda s: dead_zone_n(k_t, gap, s)),
    ]  # fmt: skip
    for i in range(2):
        r = hb_residual(model.mass, model.stiffness, model.stiffness_velocity, laws,
                        hb.velocity[i], hb.omega[i], hb.mode_shape[i])  # fmt: skip
        assert r < 1e-10


def test_cycle_eigenpair_at_a_repeated_eigenvalue_pairs_its_vectors():
    # review: at a repeated eigenvalue the cross products all vanish and the right and left
    # vectors were each LAPACK's, unrelated (w . u ~ 0, and ds/dN divides by it); they are
    # now eig's vector and its inverse's row, as ds/dN = -(w . b)(c . u) / (w . u) written
    # out here from np.linalg.eig
    from shimmy_cli.solvers.harmonic_balance import _cycle_eigenpair

    rng = np.random.default_rng(5)
    p = rng.normal(size=(3, 3))
    a = (p @ np.diag([2.0, 2.0, 1.0]) @ np.linalg.inv(p))[None]  # s = 2 twice, not normal
    b, c = np.array([1.0, 0.3, -0.2]), np.array([0.5, 1.0, 0.0])
    *_, lam, _, dsdn = _cycle_eigenpair(a, np.zeros(1), np.array([2.0 + 0j]), b, c,
                                        np.outer(b, c)[None])  # fmt: skip
    vals, right = np.linalg.eig(a[0])
    i = int(np.argmin(np.abs(vals - lam[0])))  # of the two, the one it chose
    w = np.linalg.inv(right)[i]
    expected = -(w @ b) * (c @ right[:, i]) / (w @ right[:, i])
    assert lam[0] == pytest.approx(2.0) and np.isfinite(dsdn[0])
    assert dsdn[0] == pytest.approx(expected, rel=1e-9)
