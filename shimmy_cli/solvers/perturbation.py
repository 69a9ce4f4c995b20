"""Multiple time scales near a Hopf point: limit-cycle amplitude, frequency and stability.

With ``x = 2 a Re(u e^{i psi})`` near V = V0, the solvability condition Eq. (17) gives the
physical amplitude and phase equations (Eq. 19-20 written in time t, a = eps A):

    da/dt   = -(V - V0) b_R a - gamma_R a^2
    dpsi/dt = Omega0 - (V - V0) b_I - gamma_I a

with ``b = beta / V1 = v.K1 u / alpha`` (Eq. 21), ``gamma = v.F(1) / alpha`` (Eq. 22) and
``alpha = v.M u`` (Eq. 23). The cycle ``a* = -(V - V0) b_R / gamma_R`` exists where a* > 0
and is stable iff gamma_R > 0, whichever way the linear system crosses (the paper's case is
b_R < 0 above V0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shimmy_cli.errors import ModelError, SolverError
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.linear import Crossing

__all__ = [
    "MultipleScalesResult",
    "first_harmonic_coefficient",
    "limit_cycle_amplitude",
    "limit_cycle_frequency",
    "multiple_scales",
    "multiple_scales_coefficients",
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

    @property
    def growth_rate_slope(self) -> float:
        """d Re(s)/dV at V0 = -b_R, 1/s per velocity unit."""
        return -self.beta_per_velocity.real

    @property
    def criticality(self) -> str:
        """``supercritical`` (gamma_R > 0, stable cycle) or ``subcritical`` (unstable cycle)."""
        return "supercritical" if self.gamma.real > 0 else "subcritical"

    @property
    def cycle_side(self) -> str:
        """Side of V0 on which a* > 0: ``above`` iff b_R and gamma_R have opposite signs."""
        return "above" if self.beta_per_velocity.real * self.gamma.real < 0 else "below"

    @property
    def amplitude_slope(self) -> np.ndarray:
        """d|x_k|/d|V - V0| of the cycle for every state, Eq. (32): 2 |u_k| |b_R / gamma_R|."""
        return 2.0 * np.abs(self.u) * abs(self.beta_per_velocity.real / self.gamma.real)

    @property
    def frequency_slope(self) -> float:
        """dOmega/dV along the cycle, Eq. (33): b_R gamma_I / gamma_R - b_I (rad/s per velocity)."""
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
    f1 = first_harmonic_coefficient(u[model.damper_state]) * model.damper_force_vector  # Eq. (16)
    gamma = complex(v @ f1) / alpha  # Eq. (22)
    if abs(gamma.real) <= 1e-12 * abs(gamma) or abs(b.real) <= 1e-12 * abs(b):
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
