"""Harmonic balance (describing function) limit cycles, vectorized over velocities.

On a cycle with x_m = X_m cos(Omega t), the damper force ``C_d sgn(x_m) x_m^2`` has the
fundamental ``c x_m`` with the equivalent linear damping ``c = (8 / 3 pi) C_d X_m``. A cycle
is a pair (Omega, c > 0) for which ``M x' + (K0 + V K1 + c d_hat e_m^T) x = 0`` has the
eigenvalue ``i Omega``. With P(s) = det(sI - A) and N(s) = P(s) e_m^T (sI - A)^-1 M^-1 d_hat,
the characteristic polynomial is ``P + c N`` (matrix determinant lemma), so the cycles are
the real roots of ``Im(P(i Omega) conj N(i Omega)) = 0``, an odd polynomial in Omega, with
``c = -P / N`` real and positive. Every root is found (all cycles, stable and unstable), then
polished by Newton's method on the eigenvalue so the answer does not rest on the polynomial.

c does not depend on C_d, so every amplitude is exactly proportional to 1 / C_d.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shimmy_cli.errors import ModelError
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.linear import NEUTRAL_TOLERANCE

__all__ = ["EQUIVALENT_DAMPING_FACTOR", "HarmonicBalanceCycles", "harmonic_balance"]

# Describing function of sgn(x) x^2: (1 / pi) int |cos|^3 = 8 / (3 pi).
EQUIVALENT_DAMPING_FACTOR = 8.0 / (3.0 * np.pi)

_NEWTON_STEPS = 2  # from the polynomial roots, two steps reach rounding (quadratic convergence)


@dataclass(frozen=True)
class HarmonicBalanceCycles:
    """Every harmonic-balance cycle found, one entry per cycle (a velocity may have 0, 1 or more).

    Attributes
    ----------
    velocity_index : (k,) int array
        Index into the velocities passed in.
    velocity : (k,) array
    omega : (k,) array
        Cycle frequency, rad/s.
    equivalent_damping : (k,) array
        c = (8 / 3 pi) C_d X_m, independent of C_d.
    amplitude : (k, n) array
        Amplitude (half of peak-to-peak) of every state, model units, at ``damper_coefficient``.
    stable : (k,) bool array
        True if a larger amplitude damps the cycle (d Re s / d X_m < 0) and every other
        eigenvalue of the equivalent linear system is stable.
    converged : (k,) bool array
        Newton polishing reached |Re s| <= 1e-9 |s|.
    mode_shape : (k, n) complex array
        The cycle as ``x(t) = Re(mode_shape e^{i omega t})``, phased so that x_m peaks at t = 0.
    damper_coefficient : float
    """

    velocity_index: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    equivalent_damping: np.ndarray
    amplitude: np.ndarray
    stable: np.ndarray
    converged: np.ndarray
    mode_shape: np.ndarray
    damper_coefficient: float


def _charpoly(matrices: np.ndarray) -> np.ndarray:
    """Characteristic polynomial coefficients, descending, shape (..., n + 1), from eigenvalues."""
    lam = np.linalg.eigvals(matrices)
    n = lam.shape[-1]
    coef = np.zeros((*lam.shape[:-1], n + 1), dtype=complex)
    coef[..., 0] = 1.0
    for j in range(n):
        coef[..., 1 : j + 2] -= lam[..., j, None] * coef[..., : j + 1]
    return coef.real


def _polyval_iw(desc: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Evaluate polynomials (descending coefficients, batched) at s = i omega."""
    s = 1j * omega
    out = np.zeros_like(s)
    for k in range(desc.shape[-1]):
        out = out * s + desc[..., k]
    return out


def _positive_roots_in_w(r_asc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positive real roots w of batched polynomials (ascending coefficients); (row, w) pairs."""
    scale = np.abs(r_asc).max(axis=-1, keepdims=True)
    scale[scale == 0] = 1.0
    r = r_asc / scale
    big = np.abs(r) > 1e-13
    degree = np.where(big.any(axis=-1), r.shape[-1] - 1 - np.argmax(big[..., ::-1], axis=-1), 0)
    rows, roots = [], []
    for d in range(1, r.shape[-1]):
        idx = np.flatnonzero(degree == d)
        if idx.size == 0:
            continue
        monic = r[idx, :d] / r[idx, d : d + 1]
        comp = np.zeros((idx.size, d, d))
        comp[:, np.arange(1, d), np.arange(d - 1)] = 1.0
        comp[:, :, -1] = -monic
        w = np.linalg.eigvals(comp)
        ok = (w.real > 0) & (np.abs(w.imag) <= 1e-7 * np.abs(w))
        rr, cc = np.nonzero(ok)
        rows.append(idx[rr])
        roots.append(w.real[rr, cc])
    if not rows:
        return np.zeros(0, dtype=int), np.zeros(0)
    return np.concatenate(rows), np.concatenate(roots)


def harmonic_balance(
    model: ShimmyModel,
    velocities: float | np.ndarray,
    damper_coefficient: float | None = None,
) -> HarmonicBalanceCycles:
    """Harmonic-balance limit cycles of the full model at every velocity.

    Parameters
    ----------
    model : ShimmyModel
    velocities : float or (nV,) array
        Taxi velocities, model units.
    damper_coefficient : float, optional
        C_d; the model's by default. Only scales the amplitudes (exactly as 1 / C_d).

    Returns
    -------
    HarmonicBalanceCycles
        All cycles, ordered by velocity index then amplitude.

    Examples
    --------
    >>> from shimmy_cli.models.nose_gear import nose_gear_model
    >>> m = nose_gear_model(189.0, 2268.0, 2.4741e6, 6861.4, 10.24, 3.0, 5.75, 6.72, 2268.0)
    >>> hb = harmonic_balance(m, [150.0, 600.0])
    >>> hb.velocity.tolist(), bool(hb.stable[0])   # no cycle below V0 ~ 196
    ([600.0], True)
    """
    cd = model.damper_coefficient if damper_coefficient is None else float(damper_coefficient)
    if not (np.isfinite(cd) and cd > 0):
        raise ModelError(f"C_d must be finite and > 0, got {cd}", key="damper_coefficient")
    vel = np.atleast_1d(np.asarray(velocities, dtype=float))
    n, m = model.n_states, model.damper_state
    a = model.state_matrix(vel)  # (nV, n, n)
    b = model.mass_inverse @ model.damper_vector  # M^-1 d_hat
    bc = np.zeros((n, n))
    bc[:, m] = b  # B e_m^T
    # N = (charpoly(A - c_s B C) - P) / c_s is exact for any c_s; pick c_s ~ |A| against cancellation.
    c_s = np.linalg.norm(a, axis=(-2, -1)) / np.linalg.norm(b)
    p = _charpoly(a)
    nn = (_charpoly(a - c_s[:, None, None] * bc) - p) / c_s[:, None]
    # h(Omega) = Im(P conj N) at s = i Omega, ascending in Omega: odd, so h = Omega r(Omega^2).
    powers = 1j ** np.arange(n + 1)
    pc = p[:, ::-1] * powers
    nc = nn[:, ::-1] * powers
    prod = np.zeros((vel.size, 2 * n + 1), dtype=complex)
    for j in range(n + 1):
        prod[:, j : j + n + 1] += pc[:, j, None] * nc.conj()
    r = prod.imag[:, 1::2]
    rows, w = _positive_roots_in_w(r)
    omega = np.sqrt(w)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = -_polyval_iw(p[rows], omega) / _polyval_iw(nn[rows], omega)
    keep = np.isfinite(ratio) & (ratio.real > 0) & (np.abs(ratio.imag) <= 1e-6 * np.abs(ratio))
    rows, omega, c = rows[keep], omega[keep], ratio.real[keep]

    if rows.size == 0:
        empty = np.zeros(0)
        return HarmonicBalanceCycles(
            rows, empty, empty, empty, np.zeros((0, n)), empty.astype(bool), empty.astype(bool),
            np.zeros((0, n), dtype=complex), cd,
        )  # fmt: skip
    a = a[rows]
    target = 1j * omega
    for _ in range(_NEWTON_STEPS):
        _, _, lam, _, dsdc = _cycle_eigenpair(a, c, target, b, bc, m)
        c = c - lam.real / np.where(dsdc.real != 0, dsdc.real, np.inf)
        target = 1j * lam.imag
    s, j, lam, u, dsdc = _cycle_eigenpair(a, c, target, b, bc, m)
    scale = np.abs(s).max(axis=-1)
    converged = (np.abs(lam.real) <= 1e-9 * scale) & (c > 0)
    # Stable: growing X_m damps the cycle's mode, and every other mode decays.
    others = np.where(np.arange(n) == j[:, None], -np.inf, s.real)
    pair = np.abs(s - lam.conj()[:, None]) + np.where(np.arange(n) == j[:, None], np.inf, 0.0)
    others[np.arange(rows.size), np.argmin(pair, axis=-1)] = -np.inf
    # a neutral mode (eigenvalue ~0, a free coordinate) does not make the cycle unstable
    neutral = np.abs(s) <= NEUTRAL_TOLERANCE * scale[:, None]
    others = np.where(neutral, -np.inf, others)
    stable = (dsdc.real < 0) & (others.max(axis=-1) < 1e-9 * scale)

    x_m = c / (EQUIVALENT_DAMPING_FACTOR * cd)
    mode_shape = x_m[:, None] * u / u[:, m : m + 1]
    amplitude = np.abs(mode_shape)
    order = np.lexsort((x_m, rows))
    return HarmonicBalanceCycles(
        velocity_index=rows[order],
        velocity=vel[rows][order],
        omega=np.abs(lam.imag)[order],
        equivalent_damping=c[order],
        amplitude=amplitude[order],
        stable=stable[order],
        converged=converged[order],
        mode_shape=mode_shape[order],
        damper_coefficient=cd,
    )


def _cycle_eigenpair(
    a: np.ndarray, c: np.ndarray, target: np.ndarray, b: np.ndarray, bc: np.ndarray, m: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eigen-solve of A - c B e_m^T: all eigenvalues, the index and value of the one nearest
    ``target``, its right eigenvector and ds/dc = -(w_l . B) u_m / (w_l . u)."""
    s, right = np.linalg.eig(a - c[:, None, None] * bc)
    j = np.argmin(np.abs(s - target[:, None]), axis=-1)
    k = np.arange(a.shape[0])
    u = right[k, :, j]
    left = np.linalg.inv(right)[k, j, :]
    dsdc = -(left @ b) * u[:, m] / np.einsum("ij,ij->i", left, u)
    return s, j, s[k, j], u, dsdc
