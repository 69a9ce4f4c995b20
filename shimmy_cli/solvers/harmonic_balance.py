"""Harmonic balance (describing function) limit cycles of any model, vectorized where cheap.

On a cycle x(t) = Re(X e^{i Omega t}) each element's input ``s_j = c_j . x`` is
``S_j cos(Omega t + phi_j)`` with ``S_j = |c_j . X|``, and the first harmonic of its force
``f_j(s_j)`` is ``N_j(S_j) s_j`` (``N_j`` is :meth:`Element.describing`, which includes the
element's linear part f_j'(0)). Balancing the first harmonic of
``M x' + (K0 + V K1) x + sum_j d_j f_j(c_j . x) = 0`` gives the one-harmonic equations

    [i Omega M + K0 + V K1 + sum_j N_j(|c_j . X|) d_j c_j^T] X = 0          (HB)

(K0 raw, without the elements). Two methods solve (HB):

**One element** (the paper's gear, Eq. 2, and any model with a single law): with
A = -M^-1 (K0 + V K1) and b = M^-1 d the equivalent linear system is ``A - N b c^T``, and by
the matrix determinant lemma its characteristic polynomial is ``P + N Q`` with
P(s) = det(sI - A) and Q(s) = P(s) c^T (sI - A)^-1 b. A cycle is an eigenvalue i Omega, so
the frequencies are the real roots of ``Im(P(i Omega) conj Q(i Omega)) = 0``, an odd
polynomial in Omega, with ``N = -P / Q`` real. Every root is found (all cycles, stable and
unstable), polished by Newton's method on the eigenvalue, and each N is inverted for the
element's input amplitude S: in closed form for a homogeneous law, else every root of
N(S) = N bracketed on a log-spaced grid and refined (an expression law's N need not be
monotone, so one N may give several cycles). For the paper's damper N = (8 / 3 pi) C_d X_m,
and the amplitudes are exactly proportional to 1 / C_d.

**Several elements**: (HB) is 2n real equations in X (phase fixed by X_k real, k the phase
state), Omega and V, so its solutions form branches, curves in (amplitude a = X_k, V).
They are traced by pseudo-arclength continuation from every Hopf point of the linearization
at rest (a -> 0) and, when every N_j has a finite limit as S -> infinity, of that
large-amplitude limit system (a -> infinity); each crossing of a branch with a requested
velocity is polished there by Newton's method. A branch that reaches neither end at the
searched velocities (0 .. 2 max V + 1), or none at all (an isola), is found by a scan at
each requested velocity: every eigenpair of the linearization at rest is followed as the
amplitude grows (the gains N_j(a |c_j . u|) of its own shape u), and each sign change of
Re s of a complex pair brackets a cycle, polished the same way. Both are cross-checked on
one-element models, where they reproduce the polynomial method to rounding.

Stability (both methods): the cycle is stable if a larger amplitude damps its mode,
``d Re s / d amplitude < 0`` for its eigenvalue of the equivalent linear system, and every
other eigenvalue of that system is stable (neutral ones, a free coordinate, ignored).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shimmy_cli.errors import ModelError
from shimmy_cli.models.elements import Element
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.linear import (
    NEUTRAL_TOLERANCE,
    batch_eigenvalues,
    characteristic_polynomial_3,
    critical_speeds,
    eigenvectors_3,
)

__all__ = [
    "EQUIVALENT_DAMPING_FACTOR",
    "HarmonicBalanceCycles",
    "harmonic_balance",
    "harmonic_balance_models",
]

# Describing function of sgn(x) x^2: (1 / pi) int |cos|^3 = 8 / (3 pi).
EQUIVALENT_DAMPING_FACTOR = 8.0 / (3.0 * np.pi)

_NEWTON_STEPS = 2  # from the polynomial roots, two steps reach rounding (quadratic convergence)
_AT_V0 = 1e-13  # a growth rate this fraction of the spectrum is V0 to rounding (as sweep's)
_S_FLOOR = 1e-250  # element amplitudes are floored here: N(0) of a quadrature law is 0 / 0
_SLOPE_STEP = 1e-5  # relative step of the central difference for N'(S)
# tables of N for the continuation and the scan (their points are polished with N itself)
_TABLE_LN_S = np.linspace(-60.0, 60.0, 481)
# N(S) = value is bracketed on this grid of S / reference (24 points a decade), then bisected
_INVERSION_GRID = np.logspace(-8.0, 12.0, 20 * 24 + 1)
_ROOT_ITERATIONS = 60  # Illinois steps in a grid cell: superlinear, rounding in ~10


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
        N(S), the describing-function gain of the model's element at the cycle's input
        amplitude S = |c . X| (the first element's when the model has several). For the
        paper's damper, c = (8 / 3 pi) C_d X_m, independent of C_d.
    amplitude : (k, n) array
        Amplitude (half of peak-to-peak) of every state, model units, at ``damper_coefficient``.
    stable : (k,) bool array
        True if a larger amplitude damps the cycle (d Re s / d amplitude < 0) and every other
        eigenvalue of the equivalent linear system is stable.
    converged : (k,) bool array
        Newton polishing reached |Re s| <= 1e-9 |s| (one element) or a residual of (HB)
        <= 1e-9 of its terms (several), and N(S) matches.
    mode_shape : (k, n) complex array
        The cycle as ``x(t) = Re(mode_shape e^{i omega t})``, phased so that x_m peaks at t = 0
        (m = ``model.phase_state``).
    damper_coefficient : float
        C_d of the swept damper, NaN when the model has none.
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


@dataclass(frozen=True)
class _Cycles:
    """Cycles of one method before ordering: rows index the velocities."""

    rows: np.ndarray
    omega: np.ndarray
    gain: np.ndarray
    mode_shape: np.ndarray
    stable: np.ndarray
    converged: np.ndarray

    @classmethod
    def empty(cls, n: int) -> _Cycles:
        z = np.zeros(0)
        return cls(np.zeros(0, dtype=int), z, z, np.zeros((0, n), dtype=complex), z > 0, z > 0)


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
        C_d of the swept damper; the model's by default. When the damper is the model's only
        element it only scales the amplitudes (exactly as 1 / C_d); otherwise the cycles are
        those of ``model.with_damper_coefficient(damper_coefficient)``.

    Returns
    -------
    HarmonicBalanceCycles
        All cycles, ordered by velocity index then amplitude of the phase state.

    Examples
    --------
    >>> from shimmy_cli.models.nose_gear import nose_gear_model
    >>> m = nose_gear_model(189.0, 2268.0, 2.4741e6, 6861.4, 10.24, 3.0, 5.75, 6.72, 2268.0)
    >>> hb = harmonic_balance(m, [150.0, 600.0])
    >>> hb.velocity.tolist(), bool(hb.stable[0])   # no cycle below V0 ~ 196
    ([600.0], True)
    """
    scale = 1.0
    cd = model.damper_coefficient
    if damper_coefficient is not None:
        given = float(damper_coefficient)
        if not (np.isfinite(given) and given > 0):
            raise ModelError(f"C_d must be finite and > 0, got {given}", key="damper_coefficient")
        if cd is None:
            raise ModelError("the model has no swept damper to give a C_d", key="damper")
        if given != cd:
            if model.only_swept_damper:
                scale = cd / given  # x(t) C_d / C_d' solves the equations with C_d'
            else:
                model = model.with_damper_coefficient(given)
        cd = given
    vel = np.atleast_1d(np.asarray(velocities, dtype=float))
    if vel.size == 0:
        found = _Cycles.empty(model.n_states)
    elif len(model.elements) == 1:
        found = _single_element_cycles(model, vel)
    else:
        found = _multi_element_cycles(model, vel)
    return _ordered(found, vel, scale, cd, model.phase_state)


def harmonic_balance_models(
    models: list[ShimmyModel], velocities: np.ndarray
) -> list[HarmonicBalanceCycles]:
    """:func:`harmonic_balance` of many models at the same velocities, each at its own C_d
    (a study's combinations): the one-element models that share their element (its law,
    parameters and input; its force may enter each model's equations differently) are
    solved in one batch, whose small eigen-solves cost a tenth of one per model; the same
    cycles, to rounding."""
    vel = np.atleast_1d(np.asarray(velocities, dtype=float))
    out: list[HarmonicBalanceCycles | None] = [None] * len(models)
    groups: dict = {}
    for i, model in enumerate(models):
        if len(model.elements) == 1 and vel.size:
            groups.setdefault(_element_key(model), []).append(i)
    per_batch = max(2, _BATCH_ROWS // vel.size) if vel.size else 0
    for group in groups.values():  # in batches: their eigen-solves hold ~1.4 kB a row
        for start in range(0, len(group), per_batch):
            members = group[start : start + per_batch]
            if len(members) > 1:
                for i, cycles in zip(members, _batch_cycles(models, members, vel), strict=True):
                    out[i] = cycles
    return [
        hb if hb is not None else harmonic_balance(model, vel)
        for hb, model in zip(out, models, strict=True)
    ]


#: Rows (models x velocities) of one harmonic-balance batch: ~140 MB of temporaries.
_BATCH_ROWS = 100_000


def _batch_cycles(
    models: list[ShimmyModel], members: list[int], vel: np.ndarray
) -> list[HarmonicBalanceCycles]:
    """The cycles of ``models[i]`` for i in ``members`` (one element, the same) in one batch:
    its rows model by model, each its velocities."""
    first = models[members[0]]
    a = np.concatenate([models[i].raw_state_matrix(vel) for i in members])
    b = np.stack([models[i].mass_inverse @ models[i].elements[0].output for i in members])
    b_norm = np.repeat([float(np.linalg.norm(row)) for row in b], vel.size)
    b = np.repeat(b, vel.size, axis=0)
    found = _element_cycles(a, b, b_norm, first.elements[0], first.phase_state)
    model_of = found.rows // vel.size
    out = []
    for at, i in enumerate(members):
        mine = np.flatnonzero(model_of == at)
        part = _Cycles(
            rows=found.rows[mine] - at * vel.size, omega=found.omega[mine], gain=found.gain[mine],
            mode_shape=found.mode_shape[mine], stable=found.stable[mine],
            converged=found.converged[mine],
        )  # fmt: skip
        out.append(_ordered(part, vel, 1.0, models[i].damper_coefficient, first.phase_state))
    return out


def _element_key(model: ShimmyModel) -> tuple:
    """What a batch of one-element models must share: size, phase state and the element's
    law, parameters, input and constants (its output enters through each model's M^-1)."""
    e = model.elements[0]
    return (
        model.n_states, model.phase_state, e.law, tuple(sorted(e.parameters.items())),
        tuple(e.input.tolist()), tuple(sorted(e.constants.items())),
    )  # fmt: skip


def _ordered(
    found: _Cycles, vel: np.ndarray, scale: float, cd: float | None, m: int
) -> HarmonicBalanceCycles:
    """The cycles in the order of :class:`HarmonicBalanceCycles`: by velocity, then by the
    amplitude of the phase state m; amplitudes times ``scale`` (C_d's exact scaling)."""
    mode_shape = found.mode_shape * scale
    amplitude = np.abs(mode_shape)
    order = np.lexsort((amplitude[:, m], found.rows))
    return HarmonicBalanceCycles(
        velocity_index=found.rows[order],
        velocity=vel[found.rows][order],
        omega=found.omega[order],
        equivalent_damping=found.gain[order],
        amplitude=amplitude[order],
        stable=found.stable[order],
        converged=found.converged[order],
        mode_shape=mode_shape[order],
        damper_coefficient=float("nan") if cd is None else float(cd),
    )


# ---------------------------------------------------------------------- describing functions
def _describing(element: Element, amplitude: np.ndarray) -> np.ndarray:
    """N(S), with S floored just above 0 (where it is f'(0) but quadrature would give 0 / 0)."""
    return element.describing(np.maximum(np.asarray(amplitude, dtype=float), _S_FLOOR))


def _describing_and_slope(element: Element, amplitude: np.ndarray) -> tuple[np.ndarray, ...]:
    """N(S) and N'(S): exact for a homogeneous law (N' = (p - 1) N / S), else by a central
    difference with one call to :meth:`Element.describing`."""
    s = np.maximum(np.asarray(amplitude, dtype=float), _S_FLOOR)
    p = element.degree
    if p is not None:
        n = element.describing(s)
        return n, (p - 1.0) * n / s
    h, flat = _SLOPE_STEP, s.reshape(-1)
    low, mid, high = element.describing(np.outer([1 - h, 1.0, 1 + h], flat))
    return mid.reshape(s.shape), ((high - low) / (2.0 * h * flat)).reshape(s.shape)


def _hermite(table: tuple[np.ndarray, np.ndarray], amplitude: np.ndarray) -> tuple[np.ndarray, ...]:
    """N(S) and N'(S) from a table of N and dN / d ln S on ``_TABLE_LN_S`` (cubic Hermite in
    ln S; clamped to the table's ends)."""
    nodes, (n, dn) = _TABLE_LN_S, table
    h = nodes[1] - nodes[0]
    ln_s = np.clip(np.log(np.maximum(amplitude, _S_FLOOR)), nodes[0], nodes[-1])
    i = np.clip(((ln_s - nodes[0]) / h).astype(int), 0, nodes.size - 2)
    u = (ln_s - nodes[i]) / h
    u2, u3 = u * u, u * u * u
    value = (
        (2 * u3 - 3 * u2 + 1) * n[i]
        + (u3 - 2 * u2 + u) * h * dn[i]
        + (-2 * u3 + 3 * u2) * n[i + 1]
        + (u3 - u2) * h * dn[i + 1]
    )
    d_ln = (
        (6 * u2 - 6 * u) * (n[i] - n[i + 1]) / h
        + (3 * u2 - 4 * u + 1) * dn[i]
        + (3 * u2 - 2 * u) * dn[i + 1]
    )
    return value, d_ln / np.exp(ln_s)


def _invert_describing(
    element: Element, values: np.ndarray, grid: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Every S > 0 with N(S) = values[i]: pairs (i, S), an i once per root.

    A homogeneous law of degree p has N(S) = N(1) S^(p - 1); any other is bracketed on
    ``grid`` (S, N(S)) (by default :func:`_inversion_grid`) and each bracket refined by the
    Illinois variant of regula falsi in log S (roots outside the grid, or closer together
    than a grid cell, are missed).
    """
    values = np.asarray(values, dtype=float)
    p = element.degree
    if p is not None:
        if p == 1.0:  # a linear law: N is constant, cycles are not isolated
            return np.zeros(0, dtype=int), np.zeros(0)
        with np.errstate(divide="ignore", invalid="ignore"):
            q = values / float(element.describing(np.array(1.0)))
            big_s = q if p == 2.0 else q ** (1.0 / (p - 1.0))
        ok = np.flatnonzero(np.isfinite(big_s) & (q > 0))
        return ok, big_s[ok]
    s_grid, n_grid = _inversion_grid(element) if grid is None else grid
    diff = n_grid[None, :] - values[:, None]
    finite = np.isfinite(diff)
    up = diff >= 0  # an exact root on a node counts as up: it is found from the cell below
    change = (up[:, :-1] != up[:, 1:]) & finite[:, :-1] & finite[:, 1:]
    which, cell = np.nonzero(change)
    if which.size == 0:
        return which, np.zeros(0)
    target = values[which]
    lo, hi = np.log(s_grid[cell]), np.log(s_grid[cell + 1])
    f_lo, f_hi = diff[which, cell], diff[which, cell + 1]
    mid = 0.5 * (lo + hi)
    for _ in range(_ROOT_ITERATIONS):
        with np.errstate(divide="ignore", invalid="ignore"):
            mid = np.where(f_hi != f_lo, lo - f_lo * (hi - lo) / (f_hi - f_lo), 0.5 * (lo + hi))
        mid = np.where((mid > lo) & (mid < hi), mid, 0.5 * (lo + hi))
        f_mid = _describing(element, np.exp(mid)) - target
        above = (f_mid >= 0) == (f_lo >= 0)  # the root lies above mid
        # Illinois: the kept end's value is halved, so the bracket closes from both sides
        f_lo, f_hi = np.where(above, f_mid, 0.5 * f_lo), np.where(above, 0.5 * f_hi, f_mid)
        lo, hi = np.where(above, mid, lo), np.where(above, hi, mid)
        tight = hi - lo <= 4e-16 * np.maximum(np.abs(mid), 1.0)
        if np.all(tight | (np.abs(f_mid) <= 4e-16 * np.abs(target))):
            break
    return which, np.exp(mid)


def _inversion_grid(element: Element) -> tuple[np.ndarray, np.ndarray]:
    """S on a log grid around the element's characteristic amplitude, and N(S) there."""
    s_grid = element.characteristic_amplitude * _INVERSION_GRID
    return s_grid, _describing(element, s_grid)


def _limit_at_infinity(element: Element) -> float | None:
    """lim N(S) as S -> infinity when it is finite, else None."""
    law, p = element.law, element.degree
    if p is not None:
        return float(element.describing(np.array(1.0))) if p <= 1.0 else None
    if law in ("coulomb", "saturation"):
        return 0.0
    if law == "freeplay":
        return element.gain
    if law == "power_damper":
        q = float(element.values["exponent"])
        return 0.0 if q < 1 else (element.gain if q == 1 else None)
    return element.large_amplitude_gain  # an expression: N far past its reference, if it settles


# ---------------------------------------------------------------------- one element
def _single_element_cycles(model: ShimmyModel, vel: np.ndarray) -> _Cycles:
    """All cycles of a one-element model from the polynomial P + N Q (module docstring)."""
    element = model.elements[0]
    b = model.mass_inverse @ element.output
    a = model.raw_state_matrix(vel)  # (nV, n, n)
    return _element_cycles(a, b, np.linalg.norm(b), element, model.phase_state)


def _element_cycles(
    a: np.ndarray, b: np.ndarray, b_norm: float | np.ndarray, element: Element, m: int
) -> _Cycles:
    """The cycles of x' = A x - b f(c . x) for every row of ``a`` (R, n, n): ``b`` is M^-1 d,
    one (n,) for every row or one per row (R, n), ``b_norm`` its norm (the same, or (R,)),
    and the element f, c is shared."""
    n = a.shape[-1]
    c = element.input
    bc = np.outer(b, c) if b.ndim == 1 else b[:, :, None] * c
    # every spectral quantity below is invariant under a diagonal change of units D: each is
    # computed from D^-1 A D where A's rows and columns are far apart in size (states in
    # units 1e8 apart had lost every cycle); D = I otherwise, the numbers as before
    d = _balancing(a)
    a_balanced = _similar(a, d)
    p, q, rho = _transfer_polynomials(a_balanced, _similar(bc, d), b_norm * np.linalg.norm(c), d)
    # h(Omega) = Im(P conj Q) at s = i Omega, ascending in Omega: odd, so h = Omega r(Omega^2)
    powers = 1j ** np.arange(n + 1)
    pc = p[:, ::-1] * powers
    qc = q[:, ::-1] * powers
    prod = np.zeros((a.shape[0], 2 * n + 1), dtype=complex)
    for j in range(n + 1):
        prod[:, j : j + n + 1] += pc[:, j, None] * qc.conj()
    rows, w = _positive_roots_in_w(prod.imag[:, 1::2])
    omega_hat = np.sqrt(w)
    omega = omega_hat * rho[rows]
    with np.errstate(divide="ignore", invalid="ignore"):
        q_at = _polyval_iw(q[rows], omega_hat)
        ratio = -_polyval_iw(p[rows], omega_hat) / q_at
        # next to V0 P(i Omega) nearly cancels (N -> 0), so Im N is held to the size of P's
        # terms, not to N: relative to N alone the root's rounding had rejected every cycle
        # within ~1e-5 of V0
        terms = _polyval_abs(p[rows], omega_hat) / np.abs(q_at)
    grid = None if element.degree is not None else _inversion_grid(element)
    # Omega ~ 0 is a root of every odd h(Omega): a static deflection, not a cycle
    scale = np.linalg.norm(a_balanced, axis=(-2, -1))[rows]
    keep = (
        np.isfinite(ratio)
        & _admissible(element, ratio.real, grid)
        & (np.abs(ratio.imag) <= 1e-6 * np.maximum(np.abs(ratio), 1e-4 * terms))
        & (omega > 1e-7 * scale)
    )
    rows, omega, gain = rows[keep], omega[keep], ratio.real[keep]
    if rows.size == 0:
        return _Cycles.empty(n)

    a, d = a[rows], None if d is None else d[rows]
    if b.ndim == 2:
        b, bc = b[rows], bc[rows]
    target = 1j * omega
    for _ in range(_NEWTON_STEPS):
        _, _, lam, _, dsdn = _cycle_eigenpair(a, gain, target, b, c, bc, d)
        gain = gain - lam.real / np.where(dsdn.real != 0, dsdn.real, np.inf)
        target = 1j * lam.imag
    s, j, lam, u, dsdn = _cycle_eigenpair(a, gain, target, b, c, bc, d)
    scale = np.abs(s).max(axis=-1)
    balanced = np.abs(lam.real) <= 1e-9 * scale
    # every other mode must decay; a neutral mode (eigenvalue ~0, a free coordinate) is ignored
    others = np.where(np.arange(n) == j[:, None], -np.inf, s.real)
    pair = np.abs(s - lam.conj()[:, None]) + np.where(np.arange(n) == j[:, None], np.inf, 0.0)
    others[np.arange(rows.size), np.argmin(pair, axis=-1)] = -np.inf
    neutral = np.abs(s) <= NEUTRAL_TOLERANCE * scale[:, None]
    others_stable = np.where(neutral, -np.inf, others).max(axis=-1) < 1e-9 * scale

    # each N becomes one cycle per amplitude S with N(S) = N (several if N is not monotone)
    k, big_s = _invert_describing(element, gain, grid)
    # within rounding of V0 the "cycle" is the rest state: N moves its eigenvalue from the
    # rest linearization's by at most rounding (the sweep's no_cycle there, _AT_V0)
    shift = np.abs((gain - element.slope_at_rest) * dsdn)
    off_rest = (shift > _AT_V0 * scale)[k]
    k, big_s = k[off_rest], big_s[off_rest]
    n_at, slope = _describing_and_slope(element, big_s)
    matched = np.abs(n_at - gain[k]) <= 1e-9 * np.maximum(np.abs(gain[k]), 1e-300)
    u, cu = u[k], u[k] @ c
    um = u[:, m]
    # |c . X| = S, and x_m real and positive (peaks at t = 0); (S u / u_m) when c = e_m
    tiny = np.abs(um) <= 1e-12 * np.abs(u).max(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        phased = np.where(
            tiny[:, None],
            big_s[:, None] * u / cu[:, None],
            big_s[:, None] * u / um[:, None] * (np.abs(um) / np.abs(cu))[:, None],
        )
    return _Cycles(
        rows=rows[k],
        omega=np.abs(lam.imag)[k],
        gain=gain[k],
        mode_shape=phased,
        stable=(dsdn.real[k] * slope < 0) & others_stable[k],  # d Re s / dS = (d Re s / dN) N'
        converged=balanced[k] & matched,
    )


def _admissible(
    element: Element, gain: np.ndarray, grid: tuple[np.ndarray, np.ndarray] | None
) -> np.ndarray:
    """Whether N(S) = gain can hold for some S > 0 (before the exact inversion)."""
    p = element.degree
    if p is not None:
        if p == 1.0:
            return np.zeros(gain.shape, dtype=bool)
        return gain * float(element.describing(np.array(1.0))) > 0
    on_grid = grid[1][np.isfinite(grid[1])]
    if on_grid.size == 0:
        return np.zeros(gain.shape, dtype=bool)
    lo, hi = on_grid.min(), on_grid.max()
    pad = 1e-9 * max(abs(lo), abs(hi))
    return (gain >= lo - pad) & (gain <= hi + pad)


def _transfer_polynomials(
    a: np.ndarray, bc: np.ndarray, bc_norm: float | np.ndarray, d: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P = det(s I - A) and Q = c^T adj(s I - A) b of every row (R, n, n), in s / rho (rho
    A's spectral radius, also returned), from ``bc`` = b c^T and |b| |c|, all in the units
    of the balancing ``d`` (:func:`_similar`): |D^-1 b c^T D| where d is not 1."""
    if d is not None:
        bc_norm = np.where((d != 1.0).any(axis=-1), np.linalg.norm(bc, axis=(-2, -1)), bc_norm)
    # Q = (charpoly(A - c_s b c^T) - P) / c_s is exact for any c_s; c_s ~ |A| against cancellation
    c_s = np.linalg.norm(a, axis=(-2, -1)) / bc_norm
    # The polynomials are built in s / rho (rho the spectral radius of A; N unchanged): in s
    # itself the coefficient of Omega^(2k) scales as rho^(-2k) against the constant, and at
    # rho ~ 100 rad/s and five states the leading one fell below the degree test's 1e-13 and
    # was dropped (a wrong polynomial: no cycle found at all)
    rho = np.abs(batch_eigenvalues(a)).max(axis=-1)
    rho = np.where(np.isfinite(rho) & (rho > 0), rho, 1.0)
    a_hat, bc_hat = a / rho[:, None, None], bc / rho[:, None, None]
    p = _charpoly(a_hat)
    q = (_charpoly(a_hat - c_s[:, None, None] * bc_hat) - p) / c_s[:, None]
    return p, q, rho


#: Balancing factors whose spread is within this are left at 1 (the polynomials as built
#: before: bit for bit the same numbers for every model whose units are not far apart).
_BALANCE_SPREAD = 2.0**14


def _similar(a: np.ndarray, d: np.ndarray | None) -> np.ndarray:
    """D^-1 A D of every row (R, n, n), D = diag(d) (exact: d are powers of 2); A if None."""
    return a if d is None else a / d[:, :, None] * d[:, None, :]


def _balancing(a: np.ndarray, sweeps: int = 8) -> np.ndarray | None:
    """Per matrix (R, n, n), powers of 2 d with D^-1 A D's rows and columns of like size
    (Parlett and Reinsch's balancing, as LAPACK's gebal without permutations), all 1 where
    their spread is within _BALANCE_SPREAD; None where every row's are (the usual case:
    then only one sweep's test is paid, and every number is as before)."""
    r, n = a.shape[0], a.shape[-1]
    work = np.abs(np.where(np.isfinite(a), a, 0.0))
    off = ~np.eye(n, dtype=bool)

    def factors(w: np.ndarray, i: int) -> np.ndarray:
        col = (w[:, :, i] * off[:, i]).sum(axis=-1)
        row = (w[:, i, :] * off[i]).sum(axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.exp2(np.round(0.5 * np.log2(row / col)))
        return np.where(np.isfinite(f) & (f > 0), f, 1.0)

    # rows whose first factors are all within 2^10 are taken as balanced already (the
    # bundled configs' are within 2^7; states in units 1e8 apart give 2^26)
    off_diagonal = work * off
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = off_diagonal.sum(axis=-1) / off_diagonal.sum(axis=-2)
    far = np.abs(np.log2(ratio)) > 20  # 2^10 squared; 0 / 0 and x / 0 are NaN, inf: not far
    todo = np.flatnonzero((far & np.isfinite(ratio) & (ratio > 0)).any(axis=-1))
    if todo.size == 0:
        return None
    work = work[todo]
    d = np.ones((todo.size, n))
    for _ in range(sweeps):
        for i in range(n):
            f = factors(work, i)
            d[:, i] *= f
            work[:, :, i] *= f[:, None]
            work[:, i, :] /= f[:, None]
    spread = d.max(axis=-1) / d.min(axis=-1)
    out = np.ones((r, n))
    out[todo] = np.where((spread > _BALANCE_SPREAD)[:, None], d, 1.0)
    return out if (out != 1.0).any() else None


def _charpoly(matrices: np.ndarray) -> np.ndarray:
    """Characteristic polynomial coefficients, descending, shape (..., n + 1): of 3 x 3
    matrices from the trace, the principal minors and the determinant, else from the
    eigenvalues."""
    if matrices.shape[-1] == 3:
        return characteristic_polynomial_3(matrices)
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


def _polyval_abs(desc: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """sum_k |c_k| omega^k of polynomials (descending coefficients, batched), omega >= 0:
    the size of their terms at |s| = omega."""
    out = np.zeros_like(omega)
    for k in range(desc.shape[-1]):
        out = out * omega + np.abs(desc[..., k])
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


def _cycle_eigenpair(
    a: np.ndarray,
    gain: np.ndarray,
    target: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    bc: np.ndarray,
    d: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eigen-solve of A - N b c^T: all eigenvalues, the index and value of the one nearest
    ``target``, its right eigenvector u and ds/dN = -(w_l . b)(c . u) / (w_l . u); solved as
    D^-1 (A - N b c^T) D with ``d`` (:func:`_balancing`), the vectors then in A's units."""
    matrices = a - gain[:, None, None] * bc
    matrices = matrices if d is None else _similar(matrices, d)
    k = np.arange(a.shape[0])
    if a.shape[-1] == 3:  # the eigenvalues, then the chosen one's two vectors only
        s = batch_eigenvalues(matrices)
        j = np.argmin(np.abs(s - target[:, None]), axis=-1)
        u = eigenvectors_3(matrices, s[k, j], fallback=False)
        left = eigenvectors_3(np.swapaxes(matrices, 1, 2), s[k, j], fallback=False)
        # at a repeated eigenvalue (no cross product) both come from one eig, the left one
        # its inverse's row, so that they pair (w . u = 1); as also where they barely pair
        paired = np.abs(np.einsum("ij,ij->i", left, u))
        loose = ~(paired > 1e-6 * np.linalg.norm(left, axis=1) * np.linalg.norm(u, axis=1))
        if loose.any():
            _, _, u[loose], left[loose] = _eig_pair(matrices[loose], s[loose, j[loose]])
    else:
        s, j, u, left = _eig_pair(matrices, target)
    if d is not None:  # right vectors D u, left ones w D^-1
        u, left = u * d, left / d
    left_b = left @ b if b.ndim == 1 else np.einsum("ij,ij->i", left, b)  # b: shared or per row
    dsdn = -left_b * (u @ c) / np.einsum("ij,ij->i", left, u)
    return s, j, s[k, j], u, dsdn


def _eig_pair(matrices: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, ...]:
    """eig of every matrix (R, n, n): its eigenvalues, the index of the one nearest ``target``
    (R,), its right vector and the left one that pairs with it (the inverse's row)."""
    s, right = np.linalg.eig(matrices)
    j = np.argmin(np.abs(s - target[:, None]), axis=-1)
    k = np.arange(matrices.shape[0])
    return s, j, right[k, :, j], np.linalg.inv(right)[k, j, :]


# ---------------------------------------------------------------------- several elements
# Continuation settings, in the scaled unknowns w of _Frame (shape ~1, Omega / Omega_0,
# V / V_scale, ln a): step lengths, Newton tolerances, and when a branch ends.
_STEP_FIRST, _STEP_MIN, _STEP_MAX = 0.05, 1e-5, 0.8
# a last Newton step below the tolerance leaves an error ~ its square (quadratic convergence)
_TRACE_TOL, _POLISH_TOL, _CONVERGED = 1e-6, 1e-8, 1e-9
_MAX_STEPS = 2000
_REFRAME = 4.0  # a shape coordinate past this has outgrown its scale: the frame is rebuilt
_START_SHIFT = 1e-6  # an end point: the nonlinearity moves the eigenvalue by this / Omega_0


@dataclass(frozen=True)
class _Frame:
    """Coordinates of a batch of points: X = a s (xi) with xi_k = 1, so the unknowns are
    ``w = (Re xi_free, Im xi_free, Omega / omega_scale, V / velocity_scale, ln a)``; (HB) is
    divided by a and by ``rows`` (its terms' size) so every residual is relative.
    ``s`` and ``rows`` are (B, n), the scales (B,), one row per point."""

    k: int
    free: np.ndarray
    s: np.ndarray
    rows: np.ndarray
    omega_scale: np.ndarray
    velocity_scale: np.ndarray


class _Equations:
    """(HB) of one model, its residual and Jacobian in a frame's unknowns, batched."""

    def __init__(self, model: ShimmyModel) -> None:
        self.model = model
        self.elements = model.elements
        self.n = model.n_states
        self.mass, self.k0, self.k1 = model.mass, model.stiffness, model.stiffness_velocity
        self.inputs = model.element_inputs  # (E, n)
        self.outputs = np.stack([e.output for e in self.elements])  # (E, n)
        self._tables: dict[int, tuple[np.ndarray, np.ndarray] | None] = {}

    def gains(
        self, x: np.ndarray, slopes: bool = False, tabled: bool = False
    ) -> tuple[np.ndarray, ...]:
        """z_j = c_j . X, N_j(|z_j|) and (if ``slopes``) N_j'(|z_j|), each (B, E).

        With ``tabled``, a law without a closed form is interpolated (cubic Hermite in ln S,
        relative error ~1e-5) instead of integrated: for points that only seed a polish."""
        z = x @ self.inputs.T
        amp = np.abs(z)
        gain = np.empty(amp.shape)
        slope = np.empty(amp.shape)
        for j, e in enumerate(self.elements):
            table = self._table(j) if tabled else None
            if table is not None:
                gain[:, j], slope[:, j] = _hermite(table, amp[:, j])
            elif slopes:
                gain[:, j], slope[:, j] = _describing_and_slope(e, amp[:, j])
            else:
                gain[:, j] = _describing(e, amp[:, j])
        return z, gain, slope

    def _table(self, j: int) -> tuple[np.ndarray, np.ndarray] | None:
        """N and dN / d ln S of element j on ``_TABLE_LN_S``; None for a closed form or a
        law with kinks (N itself is read then)."""
        if j not in self._tables:
            e = self.elements[j]
            closed = e.spec.unit_describing
            has_closed = closed is not None and closed(np.ones(1), e.values) is not None
            if has_closed or e.kinks:  # a kink: cubic pieces in ln S misread N's corner there
                self._tables[j] = None
            else:
                # node slopes dN / d ln S by fourth-order differences of the table itself
                n = _describing(e, np.exp(_TABLE_LN_S))
                h = _TABLE_LN_S[1] - _TABLE_LN_S[0]
                padded = np.concatenate([[n[0]] * 2, n, [n[-1]] * 2])
                slope = (padded[:-4] - 8 * padded[1:-3] + 8 * padded[3:-1] - padded[4:]) / (12 * h)
                self._tables[j] = (n, slope)
        return self._tables[j]

    def equivalent_stiffness(self, gain: np.ndarray, v: np.ndarray) -> np.ndarray:
        """K0 + V K1 + sum_j N_j d_j c_j^T, (B, n, n)."""
        return self.k0 + v[:, None, None] * self.k1 + self._rank_ones(gain)

    def _rank_ones(self, weight: np.ndarray) -> np.ndarray:
        """sum_j weight_j d_j c_j^T, (B, n, n), for weights (B, E)."""
        return (self.outputs.T * weight[:, None, :]) @ self.inputs

    def frame(
        self, k: int, x: np.ndarray, omega: np.ndarray, v: np.ndarray, scales: tuple[Any, Any]
    ) -> _Frame:
        """The frame of points (X (B, n) with X_k > 0, Omega, V): components scaled by their
        size, rows by the size of their terms; ``scales`` = (omega_scale, velocity_scale)."""
        size = np.abs(x) / x[:, k].real[:, None]
        s = np.maximum(size, 1e-3 * size.max(axis=1, keepdims=True))
        s[:, k] = 1.0
        omega_scale, velocity_scale = (
            np.broadcast_to(q, omega.shape).astype(float) for q in scales
        )
        _, gain, _ = self.gains(x)
        terms = (
            omega[:, None, None] * np.abs(self.mass)
            + np.abs(self.equivalent_stiffness(gain, v))
            + velocity_scale[:, None, None] * np.abs(self.k1)
        )
        rows = np.maximum(np.einsum("bjl,bl->bj", terms, s), 1e-300)
        free = np.delete(np.arange(self.n), k)
        return _Frame(k, free, s, rows, omega_scale, velocity_scale)

    @staticmethod
    def pack(frame: _Frame, x: np.ndarray, omega: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The unknowns w (B, 2n + 1) of points X (X_k > 0), Omega, V."""
        a = x[:, frame.k].real
        xi = x[:, frame.free] / (a[:, None] * frame.s[:, frame.free])
        return np.column_stack(
            [
                xi.real,
                xi.imag,
                omega / frame.omega_scale,
                v / frame.velocity_scale,
                np.log(a),
            ]
        )

    def unpack(self, frame: _Frame, w: np.ndarray) -> tuple[np.ndarray, ...]:
        """X (B, n), Omega (B,), V (B,), a (B,) from the unknowns (B, 2n + 1)."""
        f = frame.free.size
        xi = np.ones((w.shape[0], self.n), dtype=complex)
        xi[:, frame.free] = w[:, :f] + 1j * w[:, f : 2 * f]
        a = np.exp(np.clip(w[:, -1], -700.0, 700.0))
        x = a[:, None] * frame.s * xi
        return x, w[:, 2 * f] * frame.omega_scale, w[:, 2 * f + 1] * frame.velocity_scale, a

    def system(
        self, frame: _Frame, w: np.ndarray, tabled: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Scaled residual of (HB), (B, 2n) real, and its Jacobian in w, (B, 2n, 2n + 1)."""
        x, omega, v, a = self.unpack(frame, w)
        z, gain, slope = self.gains(x, slopes=True, tabled=tabled)
        keq = 1j * omega[:, None, None] * self.mass + self.equivalent_stiffness(gain, v)
        denom = a[:, None] * frame.rows
        g = np.einsum("bjl,bl->bj", keq, x) / denom
        # dS_j / dRe X = c_j Re(z_j) / S_j and dS_j / dIm X = c_j Im(z_j) / S_j
        amp = np.abs(z)
        unit = np.divide(z, amp, out=np.zeros_like(z), where=amp > 0)
        weight = slope * z
        d_re = keq + self._rank_ones(weight * unit.real)
        d_im = 1j * keq + self._rank_ones(weight * unit.imag)
        step = (a[:, None] * frame.s[:, frame.free])[:, None, :]
        d_lna = np.einsum("bjl,bl->bj", d_re, x.real) + np.einsum("bjl,bl->bj", d_im, x.imag)
        columns = [
            d_re[:, :, frame.free] * step,
            d_im[:, :, frame.free] * step,
            (1j * frame.omega_scale[:, None] * (x @ self.mass.T))[:, :, None],
            (frame.velocity_scale[:, None] * (x @ self.k1.T))[:, :, None],
            d_lna[:, :, None],
        ]
        jac = np.concatenate(columns, axis=2) / denom[:, :, None]
        jac[:, :, -1] -= g  # d / d ln a of the 1 / a in the scaling
        residual = np.concatenate([g.real, g.imag], axis=1)
        return residual, np.concatenate([jac.real, jac.imag], axis=1)

    def newton(
        self,
        frame: _Frame,
        w: np.ndarray,
        direction: np.ndarray,
        anchor: np.ndarray,
        tol: float,
        max_iter: int,
        tabled: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
        """Solve (HB) with ``direction . (w - anchor) = 0`` (a fixed coordinate, or the
        pseudo-arclength condition), batched; each point stops when its step was below ``tol``
        and its residual below ``_CONVERGED``. Returns w, converged, iterations, Jacobian."""
        w = w.copy()
        size = w.shape[0]
        done = np.zeros(size, dtype=bool)
        small_step = np.zeros(size, dtype=bool)
        jac = np.zeros((size, w.shape[1] - 1, w.shape[1]))
        it = 0
        for it in range(max_iter + 1):
            act = np.flatnonzero(~done)
            sub = _Frame(
                frame.k, frame.free, frame.s[act], frame.rows[act],
                frame.omega_scale[act], frame.velocity_scale[act],
            )  # fmt: skip
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                g, jac[act] = self.system(sub, w[act], tabled)  # runaways are given up
            # converged: the last step was small and the residual is small at the new w
            done[act] = small_step[act] & (np.abs(g).max(axis=1) <= _CONVERGED)
            go = ~done[act]
            if not go.any() or it == max_iter:
                break
            act, g, j_act = act[go], g[go], jac[act[go]]
            extra = np.einsum("bi,bi->b", direction[act], w[act] - anchor[act])
            full = np.concatenate([j_act, direction[act][:, None, :]], axis=1)
            rhs = -np.concatenate([g, extra[:, None]], axis=1)
            try:
                dw = np.linalg.solve(full, rhs[..., None])[..., 0]
            except np.linalg.LinAlgError:
                dw = np.stack([_least_squares(f, r) for f, r in zip(full, rhs, strict=True)])
            dw = np.where(np.isfinite(dw), dw, np.inf)
            w[act] += dw
            small_step[act] = np.abs(dw).max(axis=1) <= tol
            # a point run off to non-numbers is given up
            lost = act[~np.all(np.isfinite(w[act]), axis=1)]
            done[lost] = True
            small_step[lost] = False
        ok = done & small_step & np.all(np.isfinite(w), axis=1)
        return w, ok, it, jac


def _least_squares(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """A Newton step for a singular system (infinite where there is none)."""
    if not (np.all(np.isfinite(matrix)) and np.all(np.isfinite(rhs))):
        return np.full(rhs.shape, np.inf)
    try:
        return np.linalg.lstsq(matrix, rhs, rcond=None)[0]
    except np.linalg.LinAlgError:
        return np.full(rhs.shape, np.inf)


def _tangent(jac: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Unit null vector of the (2n, 2n + 1) Jacobian, oriented along ``previous``."""
    full = np.vstack([jac, previous])
    rhs = np.zeros(full.shape[0])
    rhs[-1] = 1.0
    try:
        t = np.linalg.solve(full, rhs)
    except np.linalg.LinAlgError:
        t = np.linalg.svd(jac)[2][-1]
        t = t if t @ previous >= 0 else -t
    return t / np.linalg.norm(t)


@dataclass(frozen=True)
class _Start:
    """An end of a branch: a Hopf point of the rest (a -> 0) or large-amplitude limit."""

    velocity: float
    omega: float
    shape: np.ndarray  # null vector, shape[k] = 1
    k: int
    amplitude: float  # a at which the branch is started
    bounds: tuple[float, float]  # ln a where the branch ends
    upward: bool  # traced to larger amplitude


@dataclass(frozen=True)
class _Branch:
    """Traced points of one branch, physical: X (P, n) with X_k > 0, Omega (P,), V (P,)."""

    k: int
    x: np.ndarray
    omega: np.ndarray
    velocity: np.ndarray
    scales: tuple[float, float]


def _multi_element_cycles(model: ShimmyModel, vel: np.ndarray) -> _Cycles:
    """All cycles at every velocity: branches traced from Hopf points, and an amplitude scan
    at each velocity for cycles on branches that reach no Hopf point (module docstring)."""
    eq = _Equations(model)
    high = 2.0 * max(float(vel.max()), 0.0) + 1.0
    starts = _starts(model, eq, (0.0, high))
    far = 100.0 * max([high] + [abs(s.velocity) for s in starts])
    found = []
    reached: set[int] = set()
    for i, start in enumerate(starts):
        if i in reached:
            continue
        scales = (start.omega, max(0.5 * abs(start.velocity), 0.25 * high))
        branch = _trace(eq, start, scales, far)
        reached |= _ends_at(branch, starts, i)
        found.append(_crossings(eq, branch, vel))
    found.extend(_scan(model, eq, vel, found))
    parts = [np.concatenate(p) for p in zip(*found, strict=True)] if found else []
    if not parts or parts[0].size == 0:
        return _Cycles.empty(model.n_states)
    return _finish(model, eq, vel, *parts)


# the amplitudes of an element's input on which its end values are located, 2 a unit of ln S
_S_GRID = np.exp(np.linspace(-80.0, 80.0, 321))
_DOMINANT = 1e4  # an unbounded N is followed until it moves the eigenvalues this much (/ rho)


def _amplitude_range(
    model: ShimmyModel, shapes: np.ndarray, scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For cycles shaped ``a shapes`` (shape[k] = 1), the amplitudes a where the elements
    leave their rest values and where they settle: (a_low, a_high), each (B,).

    a_low is the largest a where every N_j is within ``_START_SHIFT scale`` of N_j(0+) (as a
    shift of the eigenvalues, |dN_j| |M^-1 d_j| |c_j|), from the first a where it is (below
    it an expression's N can be its rounding over S); a_high the smallest a beyond which
    every N_j with a finite limit stays that close to it, and every other has grown past
    ``_DOMINANT scale``. Elements the shape does not excite (c_j . shape = 0) are left out."""
    low = np.full(shapes.shape[0], np.inf)
    high = np.full(shapes.shape[0], -np.inf)
    tol = _START_SHIFT * scale
    for e in model.elements:
        excited = np.abs(shapes @ e.input)
        reach = np.linalg.norm(model.mass_inverse @ e.output) * np.linalg.norm(e.input)
        with np.errstate(invalid="ignore", over="ignore"):
            n_grid = _describing(e, _S_GRID)
            rest = np.nan_to_num(np.abs(n_grid - e.slope_at_rest) * reach, nan=np.inf)
        # the largest shift up to each S, from the first S within tol: below it an
        # expression's N is its rounding over S (freeplay written with abs: 1e-13 / S)
        inside = rest[None, :] <= tol[:, None]
        first = np.where(inside.any(axis=1), inside.argmax(axis=1), 0)
        late = np.arange(_S_GRID.size)[None, :] >= first[:, None]
        onward = np.maximum.accumulate(np.where(late, rest[None, :], 0.0), axis=1)
        s_low = _S_GRID[np.maximum((onward <= tol[:, None]).sum(axis=1) - 1, 0)]
        prefix = np.maximum.accumulate(rest)
        limit = _limit_at_infinity(e)
        if limit is None:
            end = np.searchsorted(prefix, _DOMINANT * scale, side="left")
        else:
            gap = np.nan_to_num(np.abs(n_grid - limit) * reach, nan=np.inf)
            suffix = np.maximum.accumulate(gap[::-1])[::-1]  # the largest shift beyond each S
            end = np.searchsorted(-suffix, -tol, side="left")
        s_high = _S_GRID[np.minimum(end, _S_GRID.size - 1)]
        with np.errstate(divide="ignore"):
            low = np.where(excited > 0, np.minimum(low, s_low / excited), low)
            high = np.where(excited > 0, np.maximum(high, s_high / excited), high)
    return low, high


def _starts(model: ShimmyModel, eq: _Equations, search: tuple[float, float]) -> list[_Start]:
    """Hopf points of the linearization at rest and, when every N_j has a finite limit, of the
    large-amplitude limit system, each with its null vector and start amplitude."""
    starts = []
    limits = [_limit_at_infinity(e) for e in model.elements]
    systems = [(model, model.linear_stiffness, True)]
    if all(x is not None for x in limits):
        k_inf = model.stiffness + np.einsum("j,ji,jl->il", limits, eq.outputs, eq.inputs)
        e0 = model.elements[0]
        none = Element("_limit", "cubic", {"coefficient": 0.0}, e0.input, e0.output)
        temp = ShimmyModel(
            model.mass, k_inf, model.stiffness_velocity, (none,), model.states, model.output_state
        )
        systems.append((temp, k_inf, False))
    for system, k_lin, upward in systems:
        for crossing in critical_speeds(system, search):
            if crossing.kind != "hopf":
                continue
            v0, w0 = crossing.V0, crossing.omega0
            z = 1j * w0 * model.mass + k_lin + v0 * model.stiffness_velocity
            u = np.linalg.svd(z)[2][-1].conj()
            k = model.phase_state
            if abs(u[k]) <= 1e-8 * np.abs(u).max():  # x_m does not move in this mode
                k = int(np.argmax(np.abs(u)))
            u = u / u[k]
            low, high = (float(q[0]) for q in _amplitude_range(model, u[None], np.array([w0])))
            if not np.isfinite(low) or not np.isfinite(high):
                continue  # no element moves in this mode: it stays linear at every amplitude
            a = low if upward else high
            bounds = (np.log(low) - np.log(1e3), np.log(high) + np.log(1e3))
            starts.append(_Start(v0, w0, u, k, a, bounds, upward))
    return starts


def _ends_at(branch: _Branch, starts: list[_Start], own: int) -> set[int]:
    """The other starts a traced branch ended at (the same branch traced from its far end)."""
    if branch.x.shape[0] < 2:
        return set()
    a_end = branch.x[-1, branch.k].real
    out = set()
    for i, s in enumerate(starts):
        near = (
            i != own
            and abs(branch.velocity[-1] - s.velocity)
            <= 1e-3 * max(abs(s.velocity), branch.scales[1])
            and abs(branch.omega[-1] - s.omega) <= 1e-3 * s.omega
        )
        if near and (a_end <= s.amplitude if s.upward else a_end >= s.amplitude):
            out.add(i)
    return out


def _trace(eq: _Equations, start: _Start, scales: tuple[float, float], far: float) -> _Branch:
    """One branch by pseudo-arclength continuation from ``start``, until ln a leaves the
    start's bounds, |V| exceeds ``far``, the frequency collapses or the steps fail."""
    k, bounds = start.k, start.bounds
    x0 = (start.amplitude * start.shape)[None]
    omega0, v0 = np.array([start.omega]), np.array([start.velocity])
    frame = eq.frame(k, x0, omega0, v0, scales)
    w = eq.pack(frame, x0, omega0, v0)
    fixed = np.zeros_like(w)
    fixed[0, -1] = 1.0
    w, ok, _, jac = eq.newton(frame, w, fixed, w, _TRACE_TOL, 20, tabled=True)
    if not ok[0]:
        return _Branch(k, np.zeros((0, eq.n), dtype=complex), np.zeros(0), np.zeros(0), scales)
    t = _tangent(jac[0], fixed[0] if start.upward else -fixed[0])
    points = [w[0]]
    physical = [eq.unpack(frame, w)[:3]]
    f = frame.free.size
    ds, failures = _STEP_FIRST, 0
    for _ in range(_MAX_STEPS):
        guess = points[-1] + ds * t
        new, ok, iters, jac = eq.newton(
            frame, guess[None], t[None], guess[None], _TRACE_TOL, 8, tabled=True
        )
        good = bool(ok[0]) and np.abs(new[0] - guess).max() <= max(ds, 0.05)
        if good:
            t_new = _tangent(jac[0], t)
            good = t_new @ t > 0.9 or ds <= 10 * _STEP_MIN  # no sharp turn: no branch jump
        if not good:
            ds *= 0.5
            failures += 1
            if ds < _STEP_MIN or failures > 60:
                break
            continue
        failures, t = 0, t_new
        ds = min(_STEP_MAX, ds * (1.5 if iters <= 3 else 1.0))
        x, omega, v, _ = eq.unpack(frame, new)
        points.append(new[0])
        physical.append((x, omega, v))
        if np.abs(new[0, : 2 * f]).max() > _REFRAME:  # rescale, carrying the tangent over
            old = frame.s[0, frame.free]
            frame = eq.frame(k, x, omega, v, scales)
            ratio = np.tile(old / frame.s[0, frame.free], 2)
            points[-1] = eq.pack(frame, x, omega, v)[0]
            t = np.concatenate([t[: 2 * f] * ratio, t[2 * f :]])
            t /= np.linalg.norm(t)
        if (
            not bounds[0] <= points[-1][-1] <= bounds[1]
            or abs(v[0]) > far
            or omega[0] <= 1e-3 * start.omega  # the frequency collapses: no cycle beyond
        ):
            break
    x, omega, v = (np.concatenate(p) for p in zip(*physical, strict=True))
    return _Branch(k, x, omega, v, scales)


def _crossings(eq: _Equations, branch: _Branch, vel: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each crossing of a traced branch with each requested velocity, polished there."""
    d = branch.velocity[None, :] - vel[:, None]  # (nV, P)
    up = d >= 0
    row, cell = np.nonzero(up[:, :-1] != up[:, 1:])
    frac = d[row, cell] / (d[row, cell] - d[row, cell + 1])
    x = branch.x[cell] + frac[:, None] * (branch.x[cell + 1] - branch.x[cell])
    omega = branch.omega[cell] + frac * (branch.omega[cell + 1] - branch.omega[cell])
    return _polish(eq, branch.k, row, x, omega, vel, branch.scales[1], keep_failed=True)


# the fixed-velocity scan: steps in ln a; where an eigenvalue jumps (or its eigenvector turns)
# over a step, the step is cut into _SCAN_SPLIT, at most _SCAN_DEPTH times
_SCAN_STEP, _SCAN_STEP_MAX, _SCAN_MAX_STEPS, _SCAN_SPLIT, _SCAN_DEPTH = 0.2, 1.6, 1000, 8, 2
_SCAN_JUMP, _SCAN_TURN = 0.25, 0.9


class _Scan:
    """The eigenpairs of one scan: item i is an eigenpair at velocity ``v[i]``, its
    amplitude measured by ``ref[i]`` (its shape has ref . shape = 1), its guesses phased
    with state ``k[i]`` real."""

    def __init__(
        self, eq: _Equations, v: np.ndarray, k: np.ndarray, rho: np.ndarray, ref: np.ndarray
    ) -> None:
        self.eq, self.v, self.k, self.rho, self.ref = eq, v, k, rho, ref
        self.minv = eq.model.mass_inverse
        self.guesses: list[tuple[np.ndarray, ...]] = []

    def eigenpair(
        self, it: np.ndarray, shape: np.ndarray, ln_a: np.ndarray
    ) -> tuple[np.ndarray, ...]:
        """At amplitudes exp(ln_a), the eigenpair of the equivalent system whose eigenvector
        is nearest ``shape`` (largest |u* u'|): new shape, eigenvalue, that alignment; the
        shape scaled to r . u = 1 (:func:`_scan_reference`)."""
        x = np.exp(ln_a)[:, None] * shape
        _, gain, _ = self.eq.gains(x, tabled=True)
        a_eq = -self.minv @ self.eq.equivalent_stiffness(gain, self.v[it])
        if not np.all(np.isfinite(a_eq)):
            a_eq = np.nan_to_num(a_eq, nan=0.0, posinf=0.0, neginf=0.0)
        s_all, u_all = np.linalg.eig(a_eq)
        s_all, u_all = s_all.astype(complex), u_all.astype(complex)  # real when all are real
        mac = np.abs(np.einsum("bi,bij->bj", shape.conj(), u_all))
        mac /= np.linalg.norm(u_all, axis=1) * np.linalg.norm(shape, axis=1)[:, None]
        j = np.argmax(mac, axis=1)
        rows = np.arange(it.size)
        u = u_all[rows, :, j]
        lead = np.einsum("bi,bi->b", u, self.ref[it])
        usable = np.abs(lead) > 1e-10 * np.abs(u).max(axis=1)
        new = np.where(usable[:, None], u / np.where(usable, lead, 1.0)[:, None], shape)
        return new, s_all[rows, j], mac[rows, j]

    def step(
        self,
        it: np.ndarray,
        shape: np.ndarray,
        s: np.ndarray,
        ln_from: np.ndarray,
        ln_to: np.ndarray,
        depth: int = 0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Items ``it`` from ln_from to ln_to: their new shape and eigenvalue, each sign change
        of Re s with Im s != 0 recorded as a guess (item, X, Omega), and whether the step was
        calm (the eigenpair barely moved, far from the imaginary axis)."""
        new, s_new, mac = self.eigenpair(it, shape, ln_to)
        scale = np.maximum(np.maximum(np.abs(s), np.abs(s_new)), 1e-3 * self.rho[it])
        jump = np.abs(s_new - s)
        # only a step whose eigenvalue could reach the imaginary axis in it is refined
        axis = np.minimum(np.abs(s.real), np.abs(s_new.real))
        rough = ((jump > _SCAN_JUMP * scale) | (mac < _SCAN_TURN)) & (axis < jump)
        calm = (jump < 0.1 * _SCAN_JUMP * scale) & (mac > 0.99) & (axis > 2 * jump)
        if depth < _SCAN_DEPTH and rough.any():
            sub = np.flatnonzero(rough)
            sh, ss, ln = shape[sub], s[sub], ln_from[sub]
            width = (ln_to[sub] - ln_from[sub]) / _SCAN_SPLIT
            for q in range(1, _SCAN_SPLIT + 1):
                sh, ss, _ = self.step(it[sub], sh, ss, ln, ln_from[sub] + q * width, depth + 1)
                ln = ln_from[sub] + q * width
            new[sub], s_new[sub] = sh, ss
            smooth = np.flatnonzero(~rough)
        else:
            smooth = np.arange(it.size)
        self._crossings(it[smooth], shape[smooth], s[smooth], ln_from[smooth],
                        new[smooth], s_new[smooth], ln_to[smooth])  # fmt: skip
        return new, s_new, calm

    def _crossings(
        self,
        it: np.ndarray,
        shape0: np.ndarray,
        s0: np.ndarray,
        ln0: np.ndarray,
        shape1: np.ndarray,
        s1: np.ndarray,
        ln1: np.ndarray,
    ) -> None:
        # of the pair itself (a stiff mode sets rho), above a near-defective real pair's
        # split, ~sqrt(eps) rho
        tiny = np.maximum(1e-6 * np.maximum(np.abs(s0), np.abs(s1)), 3e-8 * self.rho[it])
        pair = (np.abs(s0.imag) > tiny) & (np.abs(s1.imag) > tiny)
        c = np.flatnonzero((np.sign(s0.real) != np.sign(s1.real)) & pair)
        if c.size == 0:
            return
        frac = s0.real[c] / (s0.real[c] - s1.real[c])
        near = frac[:, None] < 0.5
        u = np.where(near, shape0[c], shape1[c])
        s = np.where(near[:, 0], s0[c], s1[c])
        # an eigenvalue with Im s < 0 is the conjugate cycle: X = conj(u), Omega = |Im s|
        u = np.where(s.imag[:, None] < 0, u.conj(), u)
        lead = u[np.arange(c.size), self.k[it[c]]]
        u = u * np.where(lead != 0, np.abs(lead) / np.where(lead != 0, lead, 1.0), 1.0)[:, None]
        a = np.exp(ln0[c] + frac * (ln1[c] - ln0[c]))
        self.guesses.append((it[c], a[:, None] * u, np.abs(s.imag)))


def _scan(
    model: ShimmyModel,
    eq: _Equations,
    vel: np.ndarray,
    known: list[tuple[np.ndarray, ...]] = (),
) -> list[tuple[np.ndarray, ...]]:
    """Cycles at each velocity from its eigenpairs followed in amplitude.

    Every eigenpair (s, u) of the linearization at rest is followed as a grows: at each a the
    gains N_j(a |c_j . u|) make the equivalent system, and its eigenpair whose eigenvector is
    nearest u is the next (u, s) (the shape is so made consistent with its gains, one step
    late). Where Re s changes sign with Im s != 0, the one-harmonic equations hold in
    between; each such bracket is polished by Newton's method at that velocity, unless a
    cycle already ``known`` (rows, X, Omega, converged) or another guess is that close."""
    m = model.phase_state
    lam, vec = np.linalg.eig(model.state_matrix(vel))
    rho = np.maximum(np.abs(lam).max(axis=1), 1e-300)
    row, idx = np.nonzero(lam.imag >= 0)  # one of each conjugate pair
    shape, s = vec[row, :, idx], lam[row, idx]
    k = np.where(np.abs(shape[:, m]) > 1e-8 * np.abs(shape).max(axis=1), m, -1)
    k = np.where(k < 0, np.argmax(np.abs(shape), axis=1), k)
    shape = shape / shape[np.arange(row.size), k][:, None]
    ref = _scan_reference(model, shape, k)
    shape = shape / np.einsum("bi,bi->b", shape, ref)[:, None]
    low, high = _amplitude_range(model, shape, rho[row])
    ok = np.isfinite(low) & np.isfinite(high) & (high > low)
    row, k, shape, s, low, high = row[ok], k[ok], shape[ok], s[ok], low[ok], high[ok]
    if row.size == 0:
        return []
    scan = _Scan(eq, vel[row], k, rho[row], ref[ok])
    ln, end = np.log(low), np.log(high)
    shape, s, _ = scan.eigenpair(np.arange(row.size), shape, ln)
    step = np.full(row.size, _SCAN_STEP)
    for _ in range(_SCAN_MAX_STEPS):
        it = np.flatnonzero(ln < end)
        if it.size == 0:
            break
        to = np.minimum(ln[it] + step[it], end[it])
        shape[it], s[it], calm = scan.step(it, shape[it], s[it], ln[it], to)
        ln[it] = to
        # longer steps where nothing happens, back to the base step where something does
        step[it] = np.where(calm, np.minimum(2 * step[it], _SCAN_STEP_MAX), _SCAN_STEP)
    if not scan.guesses:
        return []
    item, x, omega = (np.concatenate(g) for g in zip(*scan.guesses, strict=True))
    finite = np.all(np.isfinite(x), axis=1) & np.isfinite(omega)
    item, x, omega = item[finite], x[finite], omega[finite]
    fresh = _unexplained(row[item], x, omega, known)
    item, x, omega = item[fresh], x[fresh], omega[fresh]
    out = []
    for kk in np.unique(k[item]):
        pick = k[item] == kk
        rows = row[item[pick]]
        speed = np.maximum(np.abs(vel[rows]), 1.0)
        out.append(_polish(eq, int(kk), rows, x[pick], omega[pick], vel, speed, False))
    return out


def _scan_reference(model: ShimmyModel, shape: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Per scanned mode (B, n), the functional r its amplitude a is measured by (r . u = 1):
    the input c_j of the element without a homogeneous law whose N moves the eigenvalues
    most sharply (the largest step of |N| |M^-1 d_j| |c_j| on the S grid) that the mode
    excites, else the state k. With a on that element's input its N depends on a alone:
    measured on another state it moved with the shape too, one step late, and past a stiff
    freeplay's corner that flipped the shape between two modes at every step (no bracket)."""
    ref = np.eye(shape.shape[1])[k]
    ranked = []
    for e in model.elements:
        if e.degree is not None:
            continue
        reach = np.linalg.norm(model.mass_inverse @ e.output) * np.linalg.norm(e.input)
        with np.errstate(invalid="ignore", over="ignore"):
            steps = np.abs(np.diff(_describing(e, _S_GRID))) * reach
        ranked.append((float(np.nanmax(steps, initial=0.0)), e.input))
    chosen = np.zeros(shape.shape[0], dtype=bool)
    for _, c in sorted(ranked, key=lambda item: -item[0]):
        excited = np.abs(shape @ c) > 1e-8 * np.abs(shape).max(axis=1) * np.abs(c).max()
        take = excited & ~chosen
        ref = np.where(take[:, None], c[None, :], ref)
        chosen |= take
    return ref


def _unexplained(
    rows: np.ndarray, x: np.ndarray, omega: np.ndarray, known: list[tuple[np.ndarray, ...]]
) -> np.ndarray:
    """Which guesses (rows, X, Omega) are neither near a converged known cycle nor near an
    earlier guess: within 2 % in Omega and in |X|, at the same velocity."""
    ref = [(r[c], np.abs(xx[c]), w[c]) for r, xx, w, c in known if r.size]
    ref_rows, ref_amp, ref_omega = (
        (np.concatenate(p) for p in zip(*ref, strict=True))
        if ref
        else (np.zeros(0, dtype=int), np.zeros((0, x.shape[1])), np.zeros(0))
    )
    amp = np.abs(x)
    fresh = np.ones(rows.size, dtype=bool)
    for i in range(rows.size):
        same = ref_rows == rows[i]
        earlier = fresh[:i] & (rows[:i] == rows[i])
        for other_amp, other_omega in (
            (ref_amp[same], ref_omega[same]),
            (amp[:i][earlier], omega[:i][earlier]),
        ):
            close = (np.abs(other_omega - omega[i]) <= 0.02 * omega[i]) & np.all(
                np.abs(other_amp - amp[i]) <= 0.02 * amp[i].max(), axis=1
            )
            if close.any():
                fresh[i] = False
    return fresh


def _polish(
    eq: _Equations,
    k: int,
    rows: np.ndarray,
    x: np.ndarray,
    omega: np.ndarray,
    vel: np.ndarray,
    velocity_scale: float | np.ndarray,
    keep_failed: bool,
) -> tuple[np.ndarray, ...]:
    """Newton's method on (HB) at the velocities ``vel[rows]`` from guesses X (X_k > 0), Omega:
    rows, X, Omega and whether each converged; a failed guess is kept (flagged) only if
    ``keep_failed`` and it stayed finite."""
    if rows.size == 0:
        return rows, np.zeros((0, eq.n), dtype=complex), np.zeros(0), np.zeros(0, dtype=bool)
    frame = eq.frame(k, x, omega, vel[rows], (omega, velocity_scale))
    guess = eq.pack(frame, x, omega, vel[rows])
    fixed = np.zeros_like(guess)
    fixed[:, -2] = 1.0
    w, ok, _, _ = eq.newton(frame, guess, fixed, guess, _POLISH_TOL, 30)
    with np.errstate(invalid="ignore", over="ignore"):  # points given up may be infinite
        x, omega, _, _ = eq.unpack(frame, w)
    ok &= omega > 0
    keep = np.all(np.isfinite(w), axis=1) & (True if keep_failed else ok)
    return rows[keep], x[keep], omega[keep], ok[keep]


def _finish(
    model: ShimmyModel,
    eq: _Equations,
    vel: np.ndarray,
    rows: np.ndarray,
    x: np.ndarray,
    omega: np.ndarray,
    converged: np.ndarray,
) -> _Cycles:
    """Cycles from polished points: phased, deduplicated, with stability."""
    m = model.phase_state
    xm = x[:, m]  # x_m real and positive: x_m peaks at t = 0
    phase = np.where(np.abs(xm) > 0, np.abs(xm) / np.where(xm != 0, xm, 1.0), 1.0)
    x = x * phase[:, None]
    # a cycle reached twice (two branches, a branch and the scan) is kept once, converged
    # first; an unconverged point near a converged cycle is that cycle, missed
    keep: list[int] = []
    order = np.lexsort((~converged, rows))
    for group in np.split(order, np.flatnonzero(np.diff(rows[order])) + 1):
        kept: list[int] = []
        for i in group:
            tol = 1e-6 if converged[i] else 1e-3
            twin = any(
                abs(omega[j] - omega[i]) <= tol * abs(omega[i])
                and np.abs(x[j] - x[i]).max() <= tol * np.abs(x[i]).max()
                for j in kept
            )
            if not twin:
                kept.append(int(i))
        keep.extend(kept)
    idx = np.array(sorted(keep), dtype=int)
    rows, x, omega, converged = rows[idx], x[idx], omega[idx], converged[idx]
    # the rest state polished into a "cycle" (amplitude ~1e-300) is none; and a cycle is
    # converged only if it solves the one-harmonic equations, checked here on their own
    size = np.abs(x).max(axis=1) if x.size else np.zeros(0)
    real = size > _S_FLOOR * 1e50
    rows, x, omega, converged = rows[real], x[real], omega[real], converged[real]
    converged = converged & (_one_harmonic_residual(model, vel[rows], omega, x) <= 1e-8)
    stable, gain = _stability(eq, x, omega, vel[rows])
    return _Cycles(rows, omega, gain, x, stable, converged)


def _one_harmonic_residual(
    model: ShimmyModel, vel: np.ndarray, omega: np.ndarray, x: np.ndarray
) -> np.ndarray:
    """|Z X| against the size of its terms, Z = i Omega M + K0 + V K1 + sum_j N_j d_j c_j^T
    (the equations (HB)), per cycle; computed from the model alone."""
    if x.shape[0] == 0:
        return np.zeros(0)
    inertia = 1j * omega[:, None] * (x @ model.mass.T)
    linear = x @ model.stiffness.T + vel[:, None] * (x @ model.stiffness_velocity.T)
    total = inertia + linear
    scale = np.abs(inertia) + np.abs(linear)
    for e in model.elements:
        s = x @ e.input  # c . X, complex
        with np.errstate(all="ignore"):
            term = (e.describing(np.abs(s)) * s)[:, None] * e.output[None, :]
        total = total + term
        scale = scale + np.abs(term)
    with np.errstate(all="ignore"):
        return np.nan_to_num(np.abs(total).max(axis=1) / scale.max(axis=1), nan=np.inf)


def _stability(
    eq: _Equations, x: np.ndarray, omega: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Stability of cycles (module docstring) and the first element's gain N_1.

    d Re s / d a is a central difference of the equivalent system's eigenvalue nearest
    i Omega, with the whole X scaled by 1 +- eps."""
    n = eq.n
    minv = eq.model.mass_inverse
    eps = 1e-4
    spectra, gains = [], []
    for factor in (1.0, 1.0 + eps, 1.0 - eps):
        _, gain, _ = eq.gains(factor * x)
        gains.append(gain[:, 0])
        spectra.append(np.linalg.eigvals(-minv @ eq.equivalent_stiffness(gain, v)))
    s, s_up, s_down = spectra
    target = 1j * omega
    k = np.arange(x.shape[0])
    j = np.argmin(np.abs(s - target[:, None]), axis=-1)
    up = s_up[k, np.argmin(np.abs(s_up - target[:, None]), axis=-1)]
    down = s_down[k, np.argmin(np.abs(s_down - target[:, None]), axis=-1)]
    scale = np.abs(s).max(axis=-1)
    others = np.where(np.arange(n) == j[:, None], -np.inf, s.real)
    mirror = np.abs(s - np.conj(s[k, j])[:, None]) + np.where(np.arange(n) == j[:, None], np.inf, 0)
    others[k, np.argmin(mirror, axis=-1)] = -np.inf
    neutral = np.abs(s) <= NEUTRAL_TOLERANCE * scale[:, None]
    others_stable = np.where(neutral, -np.inf, others).max(axis=-1) < 1e-9 * scale
    return (up.real - down.real < 0) & others_stable, gains[0]
