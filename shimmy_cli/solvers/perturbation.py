"""Multiple time scales near a Hopf point: limit-cycle amplitude, frequency and stability.

With ``x = 2 a Re(u e^{i psi})`` near V = V0, the solvability condition Eq. (17) gives the
physical amplitude and phase equations (Eq. 19-20 written in time t, a = eps A):

    da/dt   = -(V - V0) b_R a - gamma_R a^2
    dpsi/dt = Omega0 - (V - V0) b_I - gamma_I a

with ``b = beta / V1 = v.K1 u / alpha`` (Eq. 21), ``gamma = v.F(1) / alpha`` (Eq. 22) and
``alpha = v.M u`` (Eq. 23). The cycle ``a* = -(V - V0) b_R / gamma_R`` exists where a* > 0
and is stable iff gamma_R > 0, whichever way the linear system crosses (the paper's case is
b_R < 0 above V0).

With any nonlinear elements (the generalized Eq. 2) the first harmonic of each element on the
mode shape, projected with v, gives an amplitude-dependent coefficient in place of gamma a:

    da/dt   = -(V - V0) b_R a - Re Gamma(a) a
    dpsi/dt = Omega0 - (V - V0) b_I - Im Gamma(a)
    Gamma(a) = sum_j (v . d_j) (c_j . u) [N_j(2 a |c_j . u|) - f_j'(0)] / alpha

(N_j the describing function; f_j'(0) is in the linearization already). For the quadratic
damper N(S) = (8 / 3 pi) C S and Gamma(a) = gamma a: Eq. (22)-(33) exactly. Cycles solve
Re Gamma(a) = -b_R (V - V0), so V(a) = V0 - Re Gamma(a) / b_R is explicit: every root is
found by scanning a, each stable iff d Re Gamma / da > 0 there, and a fold of that curve
near V0 is a predicted fold of cycles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shimmy_cli.errors import ModelError, SolverError
from shimmy_cli.models.elements import Element
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.linear import Crossing

__all__ = [
    "MultipleScalesResult",
    "PerturbationCycles",
    "first_harmonic_coefficient",
    "limit_cycle_amplitude",
    "limit_cycle_frequency",
    "multiple_scales",
    "multiple_scales_coefficients",
    "perturbation_cycles",
]

# Eq. (16) in closed form: the first Fourier coefficient of sgn(q) q^2 for q = 2|u| cos(psi + arg u)
# is (16 / 3 pi) |u| u, from (1 / 2 pi) * integral of |cos|^3 = 4 / (3 pi).
_F1_FACTOR = 16.0 / (3.0 * np.pi)


def first_harmonic_coefficient(u_m: complex) -> complex:
    """F(1) / (A^2 d) of Eq. (16): the first Fourier coefficient of ``sgn(q) q^2``.

    For ``q_m0 = A (u_m e^{i psi} + conj(u_m) e^{-i psi})``,
    ``(1 / 2 pi) int_0^{2 pi} sgn(q_m0) q_m0^2 e^{-i psi} dpsi = A^2 (16 / 3 pi) |u_m| u_m``.

    Examples
    --------
    >>> complex(first_harmonic_coefficient(1j)) == 16 / (3 * np.pi) * 1j
    True
    """
    return _F1_FACTOR * abs(u_m) * u_m


@dataclass(frozen=True)
class MultipleScalesResult:
    """Multiple-scales coefficients at one Hopf point (Eq. 21-23), for the model's C_d.

    From :func:`multiple_scales`, ``u`` is scaled so that its ``u_scaled_by`` component is 1
    (the output state unless that component vanishes) and ``v`` so that its ``v_scaled_by``
    component is 1 (the first); None where the caller gave its own scaling.
    ``alpha`` and ``gamma`` depend on that scaling; ``beta_per_velocity``, the criticality and
    every amplitude do not.
    """

    V0: float
    omega0: float
    u: np.ndarray
    v: np.ndarray
    alpha: complex
    beta_per_velocity: complex
    gamma: complex
    damper_coefficient: float
    states: tuple[str, ...]
    u_scaled_by: str | None
    v_scaled_by: str | None
    elements: tuple[Element, ...] = field(default=(), repr=False)
    output_state: int = 0

    @property
    def quadratic(self) -> bool:
        """Whether every element is homogeneous of degree 2 (the paper's case): then
        Gamma(a) = gamma a and the cycle's amplitude is linear in V - V0."""
        return all(e.degree == 2.0 for e in self.elements)

    def element_coefficients(self, a: float | np.ndarray) -> np.ndarray:
        """Each element's part of Gamma(a), shape (E,) + a.shape (complex)."""
        a = np.asarray(a, dtype=float)
        out = np.zeros((len(self.elements), *a.shape), dtype=complex)
        for j, e in enumerate(self.elements):
            cu = complex(e.input @ self.u)
            weight = complex(self.v @ e.output) * cu / self.alpha
            if weight == 0:
                continue
            with np.errstate(all="ignore"):
                n = e.describing(2.0 * a * abs(cu)) - e.slope_at_rest
            out[j] = weight * np.where(a > 0, n, 0.0)
        return out

    def nonlinear_coefficient(self, a: float | np.ndarray) -> np.ndarray:
        """Gamma(a): the elements' first harmonic on the mode, projected, per unit a."""
        return self.element_coefficients(a).sum(axis=0)

    def output_amplitude(self, a: float | np.ndarray) -> np.ndarray:
        """The output state's amplitude 2 a |u_out| for the amplitude parameter a."""
        return 2.0 * np.asarray(a) * abs(self.u[self.output_state])

    @property
    def growth_rate_slope(self) -> float:
        """d Re(s)/dV at V0 = -b_R, 1/s per velocity unit."""
        return -self.beta_per_velocity.real

    @property
    def criticality(self) -> str:
        """``supercritical`` (the small cycle is stable: gamma_R > 0, or generally Re Gamma > 0
        at the smallest amplitude where it is not 0) or ``subcritical``."""
        if self.quadratic:
            return "supercritical" if self.gamma.real > 0 else "subcritical"
        return "supercritical" if self.leading_sign() > 0 else "subcritical"

    def leading_sign(self) -> float:
        """The sign of Re Gamma(a) at the smallest amplitude where it is not 0 (to rounding
        of the elements' forces): what decides the small cycle's side and stability."""
        a = _amplitude_grid(self)
        g = self.nonlinear_coefficient(a).real
        noise = 1e-10 * sum(
            abs(complex(self.v @ e.output) * complex(e.input @ self.u) / self.alpha) * abs(e.gain)
            for e in self.elements
        )
        lead = g[np.flatnonzero(np.abs(g) > noise)[:1]]
        return float(np.sign(lead[0])) if lead.size else 0.0

    @property
    def cycle_side(self) -> str:
        """Side of V0 on which a* > 0: ``above`` iff b_R and gamma_R (generally, Re Gamma at
        the smallest amplitude) have opposite signs."""
        # Re Gamma 0 at every amplitude (no element acts on the mode): taken as positive
        lead = self.gamma.real if self.quadratic else (self.leading_sign() or 1.0)
        return "above" if self.beta_per_velocity.real * lead < 0 else "below"

    @property
    def amplitude_slope(self) -> np.ndarray:
        """d|x_k|/d|V - V0| of the cycle for every state, Eq. (32): 2 |u_k| |b_R / gamma_R|;
        NaN unless every element is of degree 2 (the amplitude is then not linear in V)."""
        if not self.quadratic:
            return np.full(self.u.size, np.nan)
        return 2.0 * np.abs(self.u) * abs(self.beta_per_velocity.real / self.gamma.real)

    @property
    def frequency_slope(self) -> float:
        """dOmega/dV along the cycle, Eq. (33): b_R gamma_I / gamma_R - b_I (rad/s per
        velocity); NaN unless every element is of degree 2."""
        if not self.quadratic:
            return float("nan")
        b, g = self.beta_per_velocity, self.gamma
        return b.real * g.imag / g.real - b.imag


def multiple_scales(model: ShimmyModel, crossing: Crossing) -> MultipleScalesResult:
    """Multiple-scales coefficients at a Hopf crossing, Eq. (13)-(23).

    Parameters
    ----------
    model : ShimmyModel
    crossing : Crossing
        A ``kind == "hopf"`` crossing from :func:`shimmy_cli.solvers.linear.critical_speeds`.

    Returns
    -------
    MultipleScalesResult
    """
    if crossing.kind != "hopf":
        raise SolverError(f"V0 = {crossing.V0:g} is a divergence crossing: it has no limit cycle")
    v0, omega0 = crossing.V0, crossing.omega0
    # Eq. (14) and (18): right and left null vectors of Z = i Omega0 M + K0 + V0 K1.
    z = 1j * omega0 * model.mass + model.stiffness_at(v0)
    left, sigma, right_h = np.linalg.svd(z)
    if sigma[-1] > 1e-6 * sigma[0]:
        raise SolverError(
            f"i Omega0 M + K(V0) is not singular at V0 = {v0:g} (sigma_min/sigma_max = "
            f"{sigma[-1] / sigma[0]:.2g}); the crossing was not resolved"
        )
    u, u_by = _scale(right_h[-1].conj(), model.output_state)
    v, v_by = _scale(left[:, -1].conj(), 0)
    return multiple_scales_coefficients(model, v0, omega0, u, v, u_by, v_by)


def _quadratic_gamma(model: ShimmyModel, u: np.ndarray, v: np.ndarray, alpha: complex) -> complex:
    """gamma of Eq. (22) from the degree-2 elements: sum_j v . F_j(1) / alpha, Eq. (16)."""
    gamma = 0j
    for e in model.elements:
        if e.degree == 2.0:
            # the law is k sgn(s) s^2 in effect (N(S) = (8 / 3 pi) k S), so Eq. (16) holds
            k = e.gain if e.law == "quadratic_damper" else float(e.describing(1.0)) * 3 * np.pi / 8
            cu = complex(e.input @ u)
            f1 = first_harmonic_coefficient(cu) * (k * e.output)  # Eq. (16)
            gamma += complex(v @ f1) / alpha  # Eq. (22)
    return gamma


def multiple_scales_coefficients(
    model: ShimmyModel,
    V0: float,
    omega0: float,
    u: np.ndarray,
    v: np.ndarray,
    u_scaled_by: int | None = None,
    v_scaled_by: int | None = None,
) -> MultipleScalesResult:
    """alpha, beta / V1 and gamma (Eq. 21-23) from given right and left eigenvectors u, v.

    Any scaling of u and v is allowed; the amplitudes and criticality do not depend on it.
    """
    u = np.asarray(u, dtype=complex)
    v = np.asarray(v, dtype=complex)
    alpha = complex(v @ model.mass @ u)  # Eq. (23)
    b = complex(v @ model.stiffness_velocity @ u) / alpha  # Eq. (21), beta / V1
    gamma = _quadratic_gamma(model, u, v, alpha)
    quadratic = all(e.degree == 2.0 for e in model.elements)
    if abs(b.real) <= 1e-12 * abs(b) or (quadratic and abs(gamma.real) <= 1e-12 * abs(gamma)):
        raise SolverError(
            f"degenerate Hopf point at V0 = {V0:g}: gamma_R or beta_R vanishes, so the "
            "first-order amplitude is undefined"
        )
    return MultipleScalesResult(
        V0=V0,
        omega0=omega0,
        u=u,
        v=v,
        alpha=alpha,
        beta_per_velocity=b,
        gamma=gamma,
        damper_coefficient=model.damper_coefficient,
        states=model.states,
        u_scaled_by=None if u_scaled_by is None else model.states[u_scaled_by],
        v_scaled_by=None if v_scaled_by is None else model.states[v_scaled_by],
        elements=model.elements,
        output_state=model.output_state,
    )


def _scale(vector: np.ndarray, index: int) -> tuple[np.ndarray, int]:
    """Scale so that component ``index`` is 1, or the largest one if that one vanishes."""
    if abs(vector[index]) < 1e-12 * np.abs(vector).max():
        index = int(np.argmax(np.abs(vector)))
    return vector / vector[index], index


def _cycle_amplitude_a(
    result: MultipleScalesResult, velocity: np.ndarray, damper_coefficient: float | None
) -> np.ndarray:
    cd = result.damper_coefficient if damper_coefficient is None else float(damper_coefficient)
    gamma_r = result.gamma.real * cd / result.damper_coefficient  # gamma is linear in C_d
    a = -(velocity - result.V0) * result.beta_per_velocity.real / gamma_r
    return np.where(a > 0, a, 0.0)


def limit_cycle_amplitude(
    result: MultipleScalesResult,
    velocity: float | np.ndarray,
    damper_coefficient: float | np.ndarray | None = None,
) -> np.ndarray:
    """Amplitude of every state on the cycle, Eq. (32): ``2 a* |u_k|``.

    Half of peak-to-peak, in model units; 0 on the side of V0 with no cycle. ``velocity``
    and ``damper_coefficient`` broadcast; the result has shape ``broadcast + (n,)``.
    """
    v = np.asarray(velocity, dtype=float)
    cd = result.damper_coefficient if damper_coefficient is None else np.asarray(damper_coefficient)
    if not np.all(np.isfinite(cd) & (np.asarray(cd) > 0)):
        raise ModelError("C_d must be finite and > 0", key="damper_coefficient")
    a = _cycle_amplitude_a(result, v, 1.0) / cd  # a* is exactly proportional to 1 / C_d
    return 2.0 * a[..., None] * np.abs(result.u)


def limit_cycle_frequency(result: MultipleScalesResult, velocity: float | np.ndarray) -> np.ndarray:
    """Cycle frequency Omega (rad/s), Eq. (33): ``Omega0 + (V - V0) (b_R gamma_I / gamma_R - b_I)``."""
    v = np.asarray(velocity, dtype=float)
    return result.omega0 + (v - result.V0) * result.frequency_slope


@dataclass(frozen=True)
class PerturbationCycles:
    """First-order cycles at each velocity (0, 1 or several), from :func:`perturbation_cycles`.

    Attributes
    ----------
    velocity_index : (k,) int array
    velocity : (k,) array
    a : (k,) array
        The amplitude parameter: x = 2 a Re(u e^{i psi}).
    amplitude : (k, n) array
        2 a |u_k|, half of peak-to-peak, model units.
    omega : (k,) array
        Omega0 - (V - V0) b_I - Im Gamma(a), rad/s.
    stable : (k,) bool array
        d Re Gamma / da > 0 at the cycle.
    converged : (k,) bool array
        All True (a root of an explicit equation).
    damper_coefficient : float
    """

    velocity_index: np.ndarray
    velocity: np.ndarray
    a: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    stable: np.ndarray
    converged: np.ndarray
    damper_coefficient: float


#: Points per decade of the amplitude scan of :func:`perturbation_cycles`.
_SCAN_PER_DECADE = 24


def _amplitude_grid(result: MultipleScalesResult, velocity: np.ndarray | None = None) -> np.ndarray:
    """The scanned values of a: 18 decades around the elements' own scales (in a units), and
    around the cycles each homogeneous element would bound alone at ``velocity`` if given: a
    damper's cycle of 0.002 had lain below the scan of a freeplay gap of 1e6 beside it,
    which never engages there. Where the scan covers those cycles already it stays as it
    was, and so do its roots to the last bit."""
    scales = []
    for e in result.elements:
        cu = abs(complex(e.input @ result.u))
        scale = e.scale / (2.0 * cu) if e.scale and cu > 0 else 0.0
        if 0.0 < scale < math.inf:  # a gap of 5e-324 underflows here: a law without a scale
            scales.append(scale)
    grid = _scan(scales)
    outside = [a for a in _homogeneous_cycles(result, velocity) if not grid[0] <= a <= grid[-1]]
    if outside:  # a second window: one spanning both can pass the doubles' range (gap 1e308)
        grid = np.sort(np.concatenate([grid, _scan(outside)]))
    return grid


def _scan(scales: list[float]) -> np.ndarray:
    """The geometric scan around amplitudes ``scales`` (a units), of at least 12 decades."""
    centre = float(np.exp(np.mean(np.log(scales)))) if scales else 1.0
    # laws without a scale of their own compete at any amplitude: scan wider around them
    reach = 1e6 if scales else 1e12
    # within the doubles' range: a freeplay gap of 1e308 (or 1e-200) took the scan past it
    hi = min(max([*scales, centre]) * reach, 1e300)
    lo = min(max(min([*scales, centre]) / reach, 1e-300), hi / reach**2)
    count = int(np.ceil((math.log10(hi) - math.log10(lo)) * _SCAN_PER_DECADE)) + 1
    return np.geomspace(lo, hi, count)


def _homogeneous_cycles(result: MultipleScalesResult, velocity: np.ndarray | None) -> list[float]:
    """The smallest and largest a* of each homogeneous element of degree p != 1 taken alone,
    a* = (|b_R (V - V0)| / |Re Gamma_j(1)|)^(1/(p - 1)), over ``velocity`` (none if None)."""
    if velocity is None:
        return []
    offsets = np.abs(np.asarray(velocity, dtype=float) - result.V0)
    offsets = offsets[np.isfinite(offsets) & (offsets > 0)]
    parts = result.element_coefficients(np.array(1.0)).real
    out = []
    for e, g1 in zip(result.elements, parts, strict=True):
        p = e.degree
        if e.scale or p is None or p == 1.0 or g1 == 0.0 or not offsets.size:
            continue
        with np.errstate(all="ignore"):
            a = (abs(result.beta_per_velocity.real) * offsets / abs(g1)) ** (1.0 / (p - 1.0))
        a = a[np.isfinite(a) & (a > 0)]
        if a.size:
            out += [float(a.min()), float(a.max())]
    return out


def perturbation_cycles(
    result: MultipleScalesResult, velocity: float | np.ndarray
) -> PerturbationCycles:
    """Every first-order cycle at each velocity: the roots a > 0 of Re Gamma(a) = -b_R (V - V0).

    For the paper's case (every element of degree 2) the one root is Eq. (27); otherwise the
    explicit curve V(a) = V0 - Re Gamma(a) / b_R is scanned over many decades of a and each
    crossing refined by bisection, so several cycles (a fold near V0) are all found. Two
    roots closer than the scan's spacing (10 % in a) can be missed.
    """
    vel = np.atleast_1d(np.asarray(velocity, dtype=float))
    b = result.beta_per_velocity
    n = result.u.size
    degrees = {e.degree for e in result.elements}
    if result.quadratic and result.damper_coefficient is not None:
        amp = limit_cycle_amplitude(result, vel)
        has = amp.max(axis=1) > 0
        idx = np.flatnonzero(has)
        a = -(vel[idx] - result.V0) * b.real / result.gamma.real
        return PerturbationCycles(
            idx, vel[idx], a, amp[idx], limit_cycle_frequency(result, vel[idx]),
            np.full(idx.size, result.gamma.real > 0), np.ones(idx.size, dtype=bool),
            result.damper_coefficient,
        )  # fmt: skip
    if len(degrees) == 1 and None not in degrees and degrees != {1.0}:
        # one degree p: Gamma(a) = Gamma(1) a^(p-1), so a* = (-b_R (V - V0) / Re Gamma(1))^(1/(p-1))
        p = degrees.pop()
        g1 = complex(result.nonlinear_coefficient(np.array(1.0)))
        with np.errstate(invalid="ignore", divide="ignore"):
            a = (-b.real * (vel - result.V0) / g1.real) ** (1.0 / (p - 1.0))
        idx = np.flatnonzero(np.isfinite(a) & (a > 0))
        a = a[idx]
        gamma = g1 * a ** (p - 1.0)
        return PerturbationCycles(
            idx, vel[idx], a, 2.0 * a[:, None] * np.abs(result.u)[None, :n],
            result.omega0 - (vel[idx] - result.V0) * b.imag - gamma.imag,
            np.full(idx.size, g1.real * (p - 1.0) > 0), np.ones(idx.size, dtype=bool),
            result.damper_coefficient,
        )  # fmt: skip
    grid = _amplitude_grid(result, vel)
    g = result.nonlinear_coefficient(grid).real
    h = g[None, :] + b.real * (vel[:, None] - result.V0)  # (nV, na): H(a) = 0 at a cycle
    sign = np.signbit(h)
    rows, cols = np.nonzero(sign[:, :-1] != sign[:, 1:])
    lo, hi = grid[cols], grid[cols + 1]
    h_lo = h[rows, cols]
    for _ in range(60):  # bisection in log a, vectorized over every bracket
        mid = np.sqrt(lo * hi)
        h_mid = result.nonlinear_coefficient(mid).real + b.real * (vel[rows] - result.V0)
        same = np.signbit(h_mid) == np.signbit(h_lo)
        lo, h_lo = np.where(same, mid, lo), np.where(same, h_mid, h_lo)
        hi = np.where(same, hi, mid)
    a = np.sqrt(lo * hi)
    gamma = result.nonlinear_coefficient(a)
    step = 1e-6
    slope = (
        result.nonlinear_coefficient(a * (1 + step)).real
        - result.nonlinear_coefficient(a * (1 - step)).real
    )
    order = np.lexsort((a, rows))
    rows, a, gamma, slope = rows[order], a[order], gamma[order], slope[order]
    return PerturbationCycles(
        velocity_index=rows,
        velocity=vel[rows],
        a=a,
        amplitude=2.0 * a[:, None] * np.abs(result.u)[None, :n],
        omega=result.omega0 - (vel[rows] - result.V0) * b.imag - gamma.imag,
        stable=slope > 0,
        converged=np.ones(rows.size, dtype=bool),
        damper_coefficient=result.damper_coefficient,
    )
