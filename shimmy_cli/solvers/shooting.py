"""Periodic orbits directly: batched shooting with Floquet stability and continuation in V.

A periodic orbit of ``x' = f(x) = A x + sum_j B_j g_j(c_j . x)`` (the paper's case
``A x + b sgn(x_m) x_m^2``) is a start x(0) and a period T
with ``phi_T(x(0)) = x(0)``. The vector field is odd, f(-x) = -f(x), and the shimmy cycles are
symmetric: x(t + T/2) = -x(t). So the problem is solved over half a period,
``R = phi_{T/2}(x0) + x0 = 0``, with the phase condition x_m(0) = 0: the unknowns are the other
n - 1 states and T. Newton's method needs ``Phi = d phi_{T/2} / d x0`` (the variational
equations ``Phi' = J Phi``, ``J = A + sum_j g_j'(c_j . x) B_j c_j^T``, for the paper's damper
``A + 2 |x_m| b e_m^T``, integrated with the orbit; a law's slope is one-sided at a kink) and
``d phi_{T/2} / dT = x'(T/2) / 2``. Every point's Newton iteration advances together: one RK4
pass over the whole batch per iteration, a fixed number of steps per period, so that the zero
crossings of x_m (t = 0 and T/2) fall on step boundaries, where the kink of sgn(x) x^2 does
no harm.

Every law is odd, so J(-x) = J(x) and the monodromy matrix is Phi^2 and the Floquet multipliers are the squares of
Phi's eigenvalues: one is 1 (the orbit's own direction; its distance from 1 is reported as a
check), and the orbit is stable when every other one lies inside the unit circle. Unstable
orbits, which forward integration can never reach, are found as readily as stable ones.
Asymmetric orbits (which come in pairs x, -x) are not sought.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shimmy_cli.errors import ModelError, SolverError
from shimmy_cli.models.batch import ElementBatch
from shimmy_cli.models.elements import LAWS
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.harmonic_balance import harmonic_balance
from shimmy_cli.solvers.linear import (
    MULTIPLIER_ERROR,
    batch_eigenvalues,
    margin_of,
    neutral_counts,
    spectra,
)
from shimmy_cli.solvers.time_domain import (
    KINK_REFINEMENT,
    MAX_GROUP,
    SLOPE_FRACTIONS,
    compiled_kernels,
    hermite_extrema,
    numpy_seconds,
    slow_law_count,
    steps_for_accuracy,
    steps_for_accuracy_of_one,
)

__all__ = ["PeriodicOrbits", "ShootingSettings", "periodic_orbits", "shoot"]


@dataclass(frozen=True)
class ShootingSettings:
    """Settings of the shooting method.

    Attributes
    ----------
    steps_per_period : int
        RK4 steps per period (even), at least; more near V0 (``steps_for_accuracy``).
    tol : float
        Converged when max_k |phi_{T/2}(x0) + x0|_k <= tol max_k |x0_k| ...
    step_tol : float
        ... and the next Newton step changes x0 and T by at most this fraction: near V0 the
        orbit is nearly neutral, and a small residual alone admits a wrong amplitude.
    max_iterations : int
        Newton iterations before ``not_converged``.
    continuation_passes : int
        Passes of natural-parameter continuation: each extends every branch by one velocity.
    """

    steps_per_period: int = 64
    tol: float = 1e-9
    step_tol: float = 1e-7
    max_iterations: int = 30
    continuation_passes: int = 200


@dataclass(frozen=True)
class PeriodicOrbits:
    """Periodic orbits, one entry each (a velocity may hold 0, 1 or more).

    Attributes
    ----------
    velocity_index : (k,) int array
        Index into the velocities asked for.
    velocity : (k,) array
    initial_state : (k, n) array
        x(0), with x_m(0) = 0 (the phase condition).
    period, omega : (k,) arrays
        T (s) and 2 pi / T (rad/s).
    amplitude : (k, n) array
        Half of peak-to-peak of every state over the orbit, model units.
    multipliers : (k, n) complex array
        Floquet multipliers, nearest 1 first: the trivial one, then one per neutral mode.
    floquet_max : (k,) array
        Largest modulus of the nontrivial multipliers; stable iff < 1.
    trivial_error : (k,) array
        |mu_trivial - 1|, a check of the orbit and of the monodromy matrix.
    stable, converged : (k,) bool arrays
    newton_iterations : (k,) int array
    reason : (k,) object array
        Why a point did not converge (None where it did).
    damper_coefficient : float
    """

    velocity_index: np.ndarray
    velocity: np.ndarray
    initial_state: np.ndarray
    period: np.ndarray
    omega: np.ndarray
    amplitude: np.ndarray
    multipliers: np.ndarray
    floquet_max: np.ndarray
    trivial_error: np.ndarray
    stable: np.ndarray
    converged: np.ndarray
    newton_iterations: np.ndarray
    reason: np.ndarray
    damper_coefficient: float

    def take(self, index: np.ndarray) -> PeriodicOrbits:
        """The entries at ``index``."""
        fields = {k: v[index] for k, v in self.__dict__.items() if isinstance(v, np.ndarray)}
        return PeriodicOrbits(**fields, damper_coefficient=self.damper_coefficient)


def _flow(
    a0: np.ndarray,
    a1: np.ndarray,
    vel: np.ndarray,
    elements: ElementBatch,
    x0: np.ndarray,
    h: np.ndarray,
    steps: int,
    kernel_laws: dict | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """RK4 over ``steps`` steps for the orbit and its variational equations, batch layout.

    The orbit and Phi travel as one array Y = [x | Phi] of shape (n, n + 1, P), and
    A(V) = A0 + V A1 (Eq. 3), so each stage is two shared matrix products over the whole
    batch, A0 Y + V (A1 Y), rather than P small ones. Returns x(end) (n, P), Phi(end)
    (n, n, P), x'(end), and the samples and slopes of x (steps + 1, n, P). A caller that
    flows the same ``elements`` again passes a dict as ``kernel_laws``: the compiled
    kernels' view of them is kept there.
    """
    n, p = x0.shape
    kernels = compiled_kernels(flow_seconds(elements, n, p, steps), spend=True)
    if kernels is not None:  # the same arithmetic, compiled
        a = a0[:, :, None] + vel * a1[:, :, None]  # A(V) per point, as the kernel's arithmetic
        wide = _shared_laws(kernels, elements, p, kernel_laws)
        return kernels.flow(a, wide["directions"], elements.inputs, wide, x0, np.asarray(h), steps)
    y = np.empty((n, n + 1, p))
    y[:, 0], y[:, 1:] = x0, np.eye(n)[:, :, None]
    laws = elements.unit_laws()
    directions = [elements.directions[0, j][:, None, None] for j in range(elements.count)]
    params = [{k: v[0] for k, v in q.items()} for q in elements.parameters]
    inputs = elements.inputs
    unit_rows = [np.flatnonzero(c) for c in inputs]
    plain = [r.size == 1 and inputs[j, r[0]] == 1.0 for j, r in enumerate(unit_rows)]
    quadratic = [law == "quadratic_damper" for law in elements.laws]

    def rhs(y: np.ndarray, vel: np.ndarray = vel, params: list[dict] = params) -> np.ndarray:
        # d/dt [x | Phi] = A [x | Phi] + sum_j B_j [g_j(s_j) | g_j'(s_j) c_j . Phi]
        flat = y.reshape(n, -1)
        out = (a1 @ flat).reshape(y.shape)
        out *= vel
        out += (a0 @ flat).reshape(y.shape)
        for j, (unit, slope) in enumerate(laws):
            s = y[unit_rows[j][0]] if plain[j] else np.tensordot(inputs[j], y, axes=(0, 0))
            if quadratic[j]:  # the paper's damper: [|x_m| x_m | 2 |x_m| Phi_m]
                w = np.abs(s[0]) * s
                w[1:] *= 2.0
            else:
                w = np.empty_like(s)
                w[0] = unit(s[0], params[j])
                w[1:] = slope(s[0], params[j]) * s[1:]
            out += directions[j] * w
        return out

    def rk4(y: np.ndarray, h: np.ndarray, vel: np.ndarray = vel, params: list[dict] = params):
        k1 = rhs(y, vel, params)
        k2 = rhs(y + 0.5 * h * k1, vel, params)
        k3 = rhs(y + 0.5 * h * k2, vel, params)
        k4 = rhs(y + h * k3, vel, params)
        k2 += k3
        k2 *= 2.0
        k2 += k1
        k2 += k4
        k2 *= h / 6.0
        return y + k2, k1

    kinks = [(j, kink) for j, kink in enumerate(_kinks(elements.laws, params)) if kink > 0]
    locks = {}  # (element, region of each part): the laws' parameters held on that side
    for j, _ in kinks:
        for side in (1, 2):
            locks[j, side] = [q if i != j else {**q, "region": side} for i, q in enumerate(params)]
    xs = np.empty((steps + 1, n, p))
    fs = np.empty((steps + 1, n, p))
    xs[0] = x0
    for k in range(steps):
        y_next, k1 = rk4(y, h)
        fs[k] = k1[:, 0]
        if kinks:  # a step across a kink: again in two, split where the input crosses it
            theta, element, beyond, target = _kink_fractions(
                y, y_next, k1, h, kinks, inputs, lambda i, z: rhs(z, vel[i])
            )
            pairs = {(int(e), bool(b)) for e, b in zip(element, beyond, strict=True) if e >= 0}
            for j, start in pairs:
                i = np.flatnonzero((element == j) & (beyond == start))
                y_next[:, :, i] = _split_steps(
                    rk4, rhs, y[:, :, i], theta[i], h[i], vel[i], inputs[j], target[i],
                    locks[j, 2 if start else 1], locks[j, 1 if start else 2],
                )  # fmt: skip
        y = y_next
        xs[k + 1] = y[:, 0]
    f_end = rhs(y)[:, 0]
    fs[steps] = f_end
    return y[:, 0], y[:, 1:], f_end, xs, fs


def flow_seconds(elements: ElementBatch, n: int, p: int, steps: int) -> float:
    """What :func:`_flow` of ``p`` orbits of ``n`` states over ``steps`` steps costs numpy's
    steps (estimated, s): the kernels take it where that pays."""
    return numpy_seconds(steps * p * (n + 1), 4 * steps, slow_law_count(elements))


def _shared_laws(kernels, elements: ElementBatch, p: int, kernel_laws: dict | None) -> dict:
    """The kernels' law arrays of ``elements``' first point, with its directions, for ``p``
    points that share them (shooting's points share one model); ``kernel_laws``, if given,
    keeps them for the next call."""
    if not kernel_laws:
        laws = kernels.law_arrays(elements, 1)
        if kernel_laws is not None:
            kernel_laws.update(laws)
    else:
        laws = kernel_laws
    wide = laws.get(("points", p))
    if wide is None:
        directions = np.repeat(elements.directions[0][:, :, None], p, axis=2)
        wide = {**laws, "directions": directions,
                "params": np.repeat(laws["params"][..., :1], p, axis=2)}  # fmt: skip
        if kernel_laws is not None:
            kernel_laws["points", p] = wide
    return wide


def _kinks(laws: tuple[str, ...], params: list[dict]) -> list[float]:
    """Per element, where its slope jumps, |s| = this (0: nowhere): freeplay's gap, a power
    law's regularization (as the kernels' _kink)."""
    return [
        float(max(LAWS[law].kinks(q), default=0.0)) for law, q in zip(laws, params, strict=True)
    ]


def _kink_fractions(
    y0: np.ndarray, y1: np.ndarray, f0: np.ndarray, h: np.ndarray,
    kinks: list[tuple[int, float]], inputs: np.ndarray, field,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Per point, where in its step from y0 to y1 an element's input first crosses a kink:
    the fraction of the step on the cubic Hermite interpolant of s (-1 for none), that
    element (-1) and whether the step starts beyond the kink (as the kernels'
    _kink_fraction). ``field(i, y)`` is the right-hand side at points i."""
    best = np.full(y0.shape[-1], -1.0)
    element = np.full(y0.shape[-1], -1)
    beyond = np.zeros(y0.shape[-1], dtype=bool)
    crossed = np.zeros(y0.shape[-1])
    slopes = None
    for j, kink in kinks:
        s0, s1 = inputs[j] @ y0[:, 0], inputs[j] @ y1[:, 0]
        i = np.flatnonzero((np.abs(s0) - kink) * (np.abs(s1) - kink) < 0)
        if i.size == 0:
            continue
        if slopes is None:
            slopes = np.full((y0.shape[0], y0.shape[-1]), np.nan)
        todo = i[np.isnan(slopes[0, i])]
        if todo.size:
            slopes[:, todo] = field(todo, y1[:, :1, todo])[:, 0]
        s0, s1 = s0[i], s1[i]
        target = kink * np.where(np.where(np.abs(s0) > kink, s0, s1) > 0, 1.0, -1.0)
        d0, d1 = h[i] * (inputs[j] @ f0[:, 0, i]), h[i] * (inputs[j] @ slopes[:, i])
        theta = (target - s0) / (s1 - s0)
        for _ in range(8):  # Newton on the Hermite cubic H(theta) = target
            t2, t3 = theta * theta, theta * theta * theta
            value = (2 * t3 - 3 * t2 + 1) * s0 + (t3 - 2 * t2 + theta) * d0
            value += (3 * t2 - 2 * t3) * s1 + (t3 - t2) * d1
            slope = (6 * t2 - 6 * theta) * (s0 - s1) + (3 * t2 - 4 * theta + 1) * d0
            slope += (3 * t2 - 2 * theta) * d1
            with np.errstate(divide="ignore", invalid="ignore"):
                step = np.where(slope != 0.0, (value - target) / slope, 0.0)
            theta = np.minimum(np.maximum(theta - step, 0.0), 1.0)
        inside = (theta > 0) & (theta < 1)
        take = inside & ((best[i] < 0) | (theta < best[i]))
        best[i[take]] = theta[take]
        element[i[take]] = j
        beyond[i[take]] = np.abs(s0[take]) > kink
        crossed[i[take]] = target[take]
    return best, element, beyond, crossed


def _split_steps(
    rk4, rhs, y0: np.ndarray, theta: np.ndarray, h: np.ndarray, vel: np.ndarray,
    c: np.ndarray, target: np.ndarray, before: list[dict], after: list[dict],
) -> np.ndarray:  # fmt: skip
    """Steps across a kink in two parts, the law held on its side in each (``before``,
    ``after``: the laws' parameters so held), theta corrected by Newton's method until the
    first part ends on the kink c . x = target (as the kernels' _split_step)."""
    for attempt in range(_SPLIT_ATTEMPTS):
        part = rk4(y0, theta * h, vel, before)[0]
        reached = c @ part[:, 0]
        done = np.abs(reached - target) <= 1e-13 * np.abs(target)
        if done.all() or attempt == _SPLIT_ATTEMPTS - 1:
            break
        rate = c @ rhs(part[:, :1], vel, before)[:, 0]
        move = ~done & (rate != 0.0)
        if not move.any():
            break
        with np.errstate(divide="ignore", invalid="ignore"):
            new = np.minimum(np.maximum(theta - (reached - target) / (rate * h), 0.0), 1.0)
        theta = np.where(move, new, theta)
    return rk4(part, (1.0 - theta) * h, vel, after)[0]


#: Tries of a split step's first part (as the kernels').
_SPLIT_ATTEMPTS = 5


def shoot(
    model: ShimmyModel,
    velocity: np.ndarray,
    initial_state: np.ndarray,
    period: np.ndarray,
    damper_coefficient: float | None = None,
    settings: ShootingSettings | None = None,
    velocity_index: np.ndarray | None = None,
) -> PeriodicOrbits:
    """Newton's method on the half-period flow map, all points at once, from given guesses.

    Parameters
    ----------
    model : ShimmyModel
    velocity : (P,) array
    initial_state : (P, n) array
        Guesses of x(0); x_m(0) is set to 0 (the phase condition).
    period : (P,) array
        Guesses of T, s.
    damper_coefficient : float, optional
        C_d (> 0); the model's by default.
    settings : ShootingSettings, optional
    velocity_index : (P,) int array, optional
        Carried into the result (default ``arange(P)``).

    Returns
    -------
    PeriodicOrbits
        Entry i belongs to guess i; ``converged`` says which ones Newton solved.
    """
    settings = settings or ShootingSettings()
    model = _at_damper_coefficient(model, damper_coefficient)
    orbits, group = _shoot(model, velocity, initial_state, period, settings, velocity_index)
    # The steps follow the linear scales at the guess; along a large orbit a law's slope
    # (a quadratic damper's 2 C |s|) can make the flow far stiffer: an orbit found with too
    # long a step is solved again, from itself, with the step that resolves it
    for _ in range(_RESOLUTION_PASSES):
        need = _orbit_groups(model, orbits, settings)
        redo = np.flatnonzero(orbits.converged & (need > group))
        if redo.size == 0:
            break
        orbits = _solved_again(model, orbits, group, redo, need[redo], settings)
    # a true orbit's trivial multiplier is 1: one far off it says the steps missed part of
    # the flow (a steep law's spike), and the other multipliers may be as far off
    for _ in range(_TRIVIAL_PASSES):
        redo = np.flatnonzero(_unresolved(orbits) & (group < 2**MAX_GROUP))
        if redo.size == 0:
            break
        finer = np.minimum(2 * group[redo], 2**MAX_GROUP)
        orbits = _solved_again(model, orbits, group, redo, finer, settings)
    return _doubtful_not_converged(orbits, group, settings)


def _solved_again(
    model: ShimmyModel, orbits: PeriodicOrbits, group: np.ndarray, redo: np.ndarray,
    steps: np.ndarray, settings: ShootingSettings,
) -> PeriodicOrbits:  # fmt: skip
    """``orbits`` with those at ``redo`` solved again from themselves at step groups
    ``steps``; ``group`` takes the groups they were solved at."""
    again, group[redo] = _shoot(
        model, orbits.velocity[redo], orbits.initial_state[redo], orbits.period[redo],
        settings, orbits.velocity_index[redo], steps,
    )  # fmt: skip
    return _replaced(orbits, redo, again)


#: Times an orbit is solved again with finer steps (each pass at least doubles them).
_RESOLUTION_PASSES = 3
#: The trivial multiplier's largest error |mu - 1| taken as resolved: past it (or past half
#: the nontrivial multipliers' distance from the unit circle) the steps double, up to
#: _TRIVIAL_PASSES times; a friction gear at 512 steps had been 0.16 off, its stability inverted.
TRIVIAL_TOLERANCE, _TRIVIAL_PASSES, _TRIVIAL_FLOOR = 1e-2, 4, 1e-4


def _unresolved(orbits: PeriodicOrbits) -> np.ndarray:
    """Converged orbits whose trivial multiplier is off 1 by more than TRIVIAL_TOLERANCE, or
    by half the distance of the largest multiplier from the unit circle, but not less than
    _TRIVIAL_FLOOR (at a fold that distance is 0; a resolved orbit's error is ~1e-6)."""
    with np.errstate(invalid="ignore"):
        near = np.maximum(0.5 * np.abs(orbits.floquet_max - 1.0), _TRIVIAL_FLOOR)
        return orbits.converged & (orbits.trivial_error > np.minimum(TRIVIAL_TOLERANCE, near))


def _doubtful_not_converged(
    orbits: PeriodicOrbits, group: np.ndarray, settings: ShootingSettings
) -> PeriodicOrbits:
    """``orbits`` with those still :func:`_unresolved` not converged, saying why."""
    doubt = np.flatnonzero(_unresolved(orbits))
    if doubt.size == 0:
        return orbits
    fields = {k: v.copy() for k, v in orbits.__dict__.items() if isinstance(v, np.ndarray)}
    fields["converged"][doubt] = False
    fields["stable"][doubt] = False
    for key in ("initial_state", "period", "omega", "amplitude", "multipliers", "floquet_max",
                "trivial_error"):  # fmt: skip
        fields[key][doubt] = np.nan
    for i in doubt:
        fields["reason"][i] = (
            f"its Floquet multipliers are not resolved: the trivial one is off 1 by "
            f"{orbits.trivial_error[i]:.2g} at {settings.steps_per_period * int(group[i])} RK4 "
            "steps a period (a steep law); raise [shooting] steps_per_period"
        )
    return PeriodicOrbits(**fields, damper_coefficient=orbits.damper_coefficient)


def _orbit_groups(
    model: ShimmyModel, orbits: PeriodicOrbits, settings: ShootingSettings
) -> np.ndarray:
    """Per orbit, the group whose step resolves the Jacobian along it, h |lambda| <= 1 (as
    :func:`_groups` for the linear system): A + sum_j f_j'(s_j) M^-1 d_j c_j^T at each
    law's steepest slope over |s_j| up to the orbit's amplitude of c_j . x; 1 where there is
    no orbit."""
    group = np.ones(orbits.converged.size, dtype=int)
    ok = np.flatnonzero(orbits.converged)
    if ok.size == 0:
        return group
    group[ok] = resolving_group(
        model, orbits.velocity[ok], orbits.amplitude[ok], orbits.period[ok], settings
    )
    return group


def resolving_group(
    model: ShimmyModel,
    velocity: np.ndarray,
    amplitude: np.ndarray,
    period: np.ndarray,
    settings: ShootingSettings,
) -> np.ndarray:
    """Per orbit of amplitude (k, n) and period T at V, the step group that resolves the
    Jacobian along it (:func:`_orbit_groups`)."""
    jac = _orbit_jacobian(model, velocity, amplitude)
    with np.errstate(invalid="ignore", over="ignore"):
        radius = np.abs(batch_eigenvalues(np.nan_to_num(jac))).max(axis=-1)
        return _group_of(np.ceil(radius * period), settings)


def _orbit_jacobian(
    model: ShimmyModel, velocity: np.ndarray, amplitude: np.ndarray, raw: np.ndarray | None = None
) -> np.ndarray:
    """A + sum_j f_j'(s_j) M^-1 d_j c_j^T per orbit (k, n, n), each law at its steepest slope
    over |s_j| up to the orbit's amplitude of c_j . x (``raw``: A at ``velocity``, if known)."""
    jac = model.raw_state_matrix(velocity) if raw is None else raw
    for e in model.elements:
        s = amplitude @ np.abs(e.input)  # |c_j . x| <= this on the orbit
        with np.errstate(all="ignore"):
            slope = _finite(e.slope(np.outer(s, SLOPE_FRACTIONS).ravel()).reshape(s.size, -1))
        steepest = np.take_along_axis(slope, np.argmax(np.abs(slope), axis=1)[:, None], 1)
        jac = jac - steepest[:, :, None] * np.outer(model.mass_inverse @ e.output, e.input)
    return jac


_LARGEST = np.finfo(float).max


def _finite(x: np.ndarray) -> np.ndarray:
    """np.nan_to_num(x) (NaN -> 0, +-inf -> +-largest), without its overhead on small arrays."""
    return np.where(np.isnan(x), 0.0, np.minimum(np.maximum(x, -_LARGEST), _LARGEST))


def _steepest(slope: np.ndarray) -> float:
    """``_finite(slope)`` at its largest modulus (the first of equals), in Python floats."""
    best, steepest = -1.0, 0.0
    for value in slope.tolist():
        value = 0.0 if value != value else min(max(value, -_LARGEST), _LARGEST)
        if abs(value) > best:
            best, steepest = abs(value), value
    return steepest


def _replaced(orbits: PeriodicOrbits, index: np.ndarray, new: PeriodicOrbits) -> PeriodicOrbits:
    """``orbits`` with entries ``index`` replaced by ``new`` (Newton iterations added up)."""
    fields = {}
    for key, value in orbits.__dict__.items():
        if isinstance(value, np.ndarray):
            value = value.copy()
            if key == "newton_iterations":
                value[index] += new.newton_iterations
            else:
                value[index] = getattr(new, key)
            fields[key] = value
    return PeriodicOrbits(**fields, damper_coefficient=orbits.damper_coefficient)


#: Of the phase state's own extent, the least size its residual is held to: a phase state
#: in units 1e8 times the others' (theta_dot in micro-rad/s) had met the tolerance with its
#: rounding alone, where held to the others' size at t = 0; within 1e3 of theirs (every
#: bundled gear's: ~50) the test is as before.
_PHASE_EXTENT = 1e-3


def _half_period_amplitudes(
    xs: np.ndarray, fs: np.ndarray, h: np.ndarray, hit: np.ndarray
) -> np.ndarray:
    """max |x| per state (P_hit, n) over the cubic Hermite interpolant of the half-period
    samples and slopes (K + 1, n, P) of the orbits ``hit`` (a mask), each at its step h:
    compiled where the kernels are loaded, the same numbers (the orbits here are converged,
    their samples finite)."""
    kernels = compiled_kernels(0.0)
    if kernels is not None:
        return kernels.orbit_amplitudes(xs, fs, h, np.flatnonzero(hit)).T
    top, bottom = hermite_extrema(xs[:, :, hit], fs[:, :, hit], h[hit])
    return np.abs(np.maximum(top.max(axis=0), -bottom.min(axis=0))).T


def _shoot(
    model: ShimmyModel,
    velocity: np.ndarray,
    initial_state: np.ndarray,
    period: np.ndarray,
    settings: ShootingSettings,
    velocity_index: np.ndarray | None,
    min_group: np.ndarray | None = None,
) -> tuple[PeriodicOrbits, np.ndarray]:
    """:func:`shoot`'s Newton iterations, each point's steps per period at least
    ``min_group`` times ``settings.steps_per_period``; the orbits and the groups taken."""
    cd = model.damper_coefficient
    if settings.steps_per_period % 2:
        raise ValueError("steps_per_period must be even (a zero crossing at T/2)")
    vel = np.atleast_1d(np.asarray(velocity, dtype=float))
    p, n, m = vel.size, model.n_states, model.phase_state
    x0 = np.array(initial_state, dtype=float).reshape(p, n).T.copy()  # (n, P)
    x0[m] = 0.0
    t = np.array(period, dtype=float).reshape(p).copy()
    if p == 0:  # no guesses: no orbits, and nothing to reduce over
        empty = np.zeros(0)
        return _orbits(
            vel, x0.T, t, np.zeros((0, n)), np.zeros((0, n), dtype=complex),
            empty.astype(bool), empty.astype(int), np.full(0, None, dtype=object), cd,
            velocity_index,
        ), empty.astype(int)  # fmt: skip
    a0 = -model.mass_inverse @ model.stiffness  # A(V) = A0 + V A1, the elements apart
    a1 = -model.mass_inverse @ model.stiffness_velocity
    elements = ElementBatch.from_model(model, 1)
    kernel_laws: dict = {}  # the compiled kernels' view of the elements, made once
    size0 = np.abs(x0).max(axis=0)

    done = np.zeros(p, dtype=bool)
    iterations = np.zeros(p, dtype=int)
    amplitude = np.full((p, n), np.nan)
    multipliers = np.full((p, n), np.nan, dtype=complex)
    reason = np.full(p, None, dtype=object)
    residual = np.full(p, np.inf)
    step_size = np.full(p, np.inf)
    active = np.arange(p)
    # neutral: free coordinates (multiplier 1, growth 0), from the step plan's eigenvalues
    group, neutral = _groups(model, vel, t, settings, elements)
    if min_group is not None:
        group = np.maximum(group, min_group)
    for it in range(settings.max_iterations + 1):
        if active.size == 0:
            break
        x_end, f_end = np.empty((n, active.size)), np.empty((n, active.size))
        phi = np.empty((n, n, active.size))
        samples = {}
        for g in np.unique(group[active]):
            sel = np.flatnonzero(group[active] == g)
            steps = settings.steps_per_period * int(g) // 2  # half a period
            ids = active[sel]
            with np.errstate(over="ignore", invalid="ignore"):
                xe, ph, fe, xs, fs = _flow(
                    a0, a1, vel[ids], elements, x0[:, ids], 0.5 * t[ids] / steps, steps,
                    kernel_laws,
                )  # fmt: skip
            x_end[:, sel], phi[:, :, sel], f_end[:, sel] = xe, ph, fe
            samples[int(g)] = (sel, xs, fs, 0.5 * t[ids] / steps)
        res_vec = x_end + x0[:, active]  # the symmetric orbit: x(T/2) = -x(0)
        scale = np.abs(x0[:, active]).max(axis=0)
        # x_m(0) = 0 by the phase condition: its residual x_m(T/2) is held to the others'
        # size, or to _PHASE_EXTENT of its own extent over the orbit where that is larger
        extent = np.zeros(active.size)
        for sel, xs, _, _ in samples.values():
            extent[sel] = np.abs(xs[:, m]).max(axis=0)
        free_res = np.abs(np.delete(res_vec, m, axis=0)).max(axis=0, initial=0.0)
        res = np.maximum(
            free_res / np.maximum(scale, 1e-300),
            np.abs(res_vec[m]) / np.maximum(np.maximum(_PHASE_EXTENT * extent, scale), 1e-300),
        )
        residual[active] = res
        finite = np.all(np.isfinite(res_vec), axis=0) & np.all(np.isfinite(phi), axis=(0, 1))
        collapsed = finite & (scale < 1e-8 * size0[active])
        # Newton step: columns of Phi + I for the free states, x'(T/2) / 2 for T (x_m(0) = 0)
        trial = finite & ~collapsed
        delta = np.zeros((active.size, n))
        if trial.any():
            jac = np.moveaxis(phi[:, :, trial], -1, 0) + np.eye(n)
            jac[:, :, m] = 0.5 * f_end[:, trial].T
            rhs = -res_vec[:, trial].T
            with np.errstate(over="ignore", invalid="ignore"):
                try:
                    delta[trial] = np.linalg.solve(jac, rhs[..., None])[..., 0]
                except np.linalg.LinAlgError:
                    delta[trial] = [_least_squares(j, r) for j, r in zip(jac, rhs, strict=True)]
        # a small residual is not enough near V0, where the orbit is nearly neutral: the
        # next Newton step (the error estimate of x0 and T) must be small too
        with np.errstate(invalid="ignore"):
            dx = np.abs(np.where(np.arange(n)[None, :] == m, 0.0, delta)).max(axis=1)
            step_error = np.maximum(dx / np.maximum(scale, 1e-300), np.abs(delta[:, m]) / t[active])
        step_size[active] = step_error
        conditioned = (step_error <= settings.step_tol) | (neutral > 0)  # free coordinate
        ok = finite & (res <= settings.tol) & conditioned
        if ok.any():
            # the Newton step itself is rounding where the orbit is neutral to rounding (at
            # V0): a nontrivial multiplier within eps / step_tol of 1 leaves x0 undetermined
            half = batch_eigenvalues(np.moveaxis(phi[:, :, ok], -1, 0), MULTIPLIER_ERROR)
            mu = np.sort(np.abs(half**2 - 1))
            neutral_orbit = mu[:, min(1 + neutral, n - 1)] < _NEUTRAL_ORBIT / settings.step_tol
            step_size[active[np.flatnonzero(ok)[neutral_orbit]]] = np.inf
            ok[np.flatnonzero(ok)[neutral_orbit]] = False
            half = half[~neutral_orbit]
        if ok.any():
            ids = active[ok]
            for sel, xs, fs, h in samples.values():
                # over half a period x runs from x0 to -x0: the largest |x| is the amplitude
                hit = ok[sel]
                amplitude[active[sel[hit]]] = _half_period_amplitudes(xs, fs, h, hit)
            multipliers[ids] = half**2
            iterations[ids] = it
            done[ids] = True
        bad = ~finite | collapsed
        reason[active[~finite]] = "the orbit blew up during Newton's iterations"
        reason[active[collapsed & ~ok]] = "Newton's iterations collapsed onto the equilibrium x = 0"
        iterations[active[bad]] = it
        keep = ~(ok | bad)
        active = active[keep]
        if it == settings.max_iterations or active.size == 0:
            break
        delta = delta[keep]
        dt = delta[:, m].copy()
        delta[:, m] = 0.0
        # damped step: T changes by at most 20 %, the state by at most half its size
        t_now, x_now = t[active], x0[:, active]
        limit = np.minimum(
            0.2 * t_now / np.maximum(np.abs(dt), 1e-300),
            0.5 * np.abs(x_now).max(axis=0) / np.maximum(np.abs(delta).max(axis=1), 1e-300),
        )
        step = np.minimum(1.0, limit)
        t[active] = t_now + step * dt
        x0[:, active] = x_now + step[None, :] * delta.T
    left = ~done & (reason == None)  # noqa: E711 - object array
    iterations[left] = settings.max_iterations
    for i in np.flatnonzero(left):
        reason[i] = (
            f"no convergence in {settings.max_iterations} Newton iterations "
            f"(residual {residual[i]:.2g}, next step {step_size[i]:.2g} of the state"
            + (
                "; near V0 the orbit is nearly neutral and its amplitude is set by rounding)"
                if residual[i] <= settings.tol
                else ")"
            )
        )
    orbits = _orbits(
        vel, x0.T, t, amplitude, multipliers, done, iterations, reason, cd, velocity_index, neutral
    )
    return orbits, group


#: 10 eps: a multiplier this close to 1, over step_tol, is 1 to rounding.
_NEUTRAL_ORBIT = 10 * np.finfo(float).eps

#: Times more steps per period for a regularized friction: at 64 steps the Floquet
#: multipliers of a friction gear were 40 % off (a cycle called stable that is not), at 512
#: within 0.2 % of a DOP853 monodromy matrix.
STEEP_REFINEMENT = 8


def _least_squares(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """A least-squares Newton step for a singular matrix; NaN where even that fails (a
    matrix that is not finite), which the next iteration reports as a blown-up orbit."""
    try:
        return np.linalg.lstsq(matrix, rhs, rcond=None)[0]
    except (np.linalg.LinAlgError, ValueError):
        return np.full(rhs.shape, np.nan)


def _groups(
    model: ShimmyModel,
    vel: np.ndarray,
    period: np.ndarray,
    settings: ShootingSettings,
    elements: ElementBatch,
    neutral: int | None = None,
    amplitude: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """Per point, the multiple of ``steps_per_period`` it takes (a power of 2): more near V0,
    where RK4's own damping would bias the small orbit, and for kinked or steep laws; with
    an orbit's ``amplitude`` (P, n), at least its :func:`resolving_group`. One batched
    eigenvalue solve for all the matrices; with it the neutral mode count
    (:func:`~shimmy_cli.solvers.linear.neutral_mode_count`), where the caller has none."""
    a = model.state_matrix(vel)
    raw_differs = model.acts_at_rest  # else A is the raw matrix: its eigenvalues once
    raw = model.raw_state_matrix(vel) if raw_differs else a
    matrices = [a, raw] if raw_differs else [a]
    if amplitude is not None:
        matrices.append(_finite(_orbit_jacobian(model, vel, amplitude, raw)))
    s = spectra(np.stack(matrices))
    if neutral is None:  # spectra is eigvals bit for bit: neutral_mode_count's own count
        neutral = int(neutral_counts(s[0]))
    growth = margin_of(s[0], neutral)
    # a law with a kink (freeplay) costs RK4 orders where the slope jumps, and friction's
    # slope spike (F / s_reg) must be resolved in the variational equations: finer steps
    refine = max(
        KINK_REFINEMENT if elements.kinked else 1, STEEP_REFINEMENT if elements.steep else 1
    )
    per_period = steps_for_accuracy(2 * np.pi / period, growth, settings.steps_per_period * refine)
    # a mode much faster than the orbit (a stiff model) must be resolved too: h |lambda| <= 1,
    # well inside RK4's stability region (the monodromy was 3e-3 off its trivial multiplier)
    radius = np.abs(s[: 1 + raw_differs]).max(axis=-1).max(axis=0)
    per_period = np.maximum(per_period, np.ceil(radius * np.abs(period)))
    if amplitude is not None:  # one _group_of of the larger need (it is monotone, NaN -> 1)
        per_period = np.fmax(per_period, np.ceil(np.abs(s[-1]).max(axis=-1) * period))
    return _group_of(per_period, settings).astype(int), neutral


def _group_of(per_period: np.ndarray, settings: ShootingSettings) -> np.ndarray:
    """The power-of-2 multiple of ``steps_per_period`` that gives ``per_period`` steps."""
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        group = np.exp2(np.ceil(np.log2(per_period / settings.steps_per_period - 1e-9)))
    # NaN -> 1, then clipped to [1, 2^MAX_GROUP] (np.nan_to_num and np.clip, without their
    # overhead on arrays of one point)
    return np.minimum(np.maximum(np.where(np.isnan(group), 1.0, group), 1.0), 2.0**MAX_GROUP)


def _half_period_steps(
    model: ShimmyModel,
    vel: np.ndarray,
    period: np.ndarray,
    settings: ShootingSettings,
    elements: ElementBatch | None = None,
    neutral: int | None = None,
    amplitude: np.ndarray | None = None,
) -> np.ndarray:
    """RK4 steps over half a period at each (V, T), as :func:`shoot` takes them (the model's
    ``elements`` batch and ``neutral`` mode count, if the caller has them already), and at
    least what resolves an orbit of ``amplitude`` (P, n) there (:func:`resolving_group`)."""
    elements = ElementBatch.from_model(model, 1) if elements is None else elements
    group, _ = _groups(model, vel, period, settings, elements, neutral, amplitude)
    return settings.steps_per_period * group // 2


def _ceil(x: float) -> float:
    """np.ceil of a float: NaN and inf as they are."""
    return float(math.ceil(x)) if math.isfinite(x) else x


class OnePointPlan:
    """:func:`_half_period_steps` of one point at a time, (V, T) and an orbit's amplitude,
    for continuation's one orbit a step: the same matrices, one eigenvalue call, the rest in
    Python floats (about half the batched numpy's cost at one point; tests hold the two
    equal)."""

    def __init__(
        self, model: ShimmyModel, settings: ShootingSettings, elements: ElementBatch, neutral: int
    ) -> None:
        minv = model.mass_inverse
        self.model, self.minv, self.neutral = model, minv, neutral
        self.raw_differs = model.acts_at_rest
        self.terms = [
            (e, np.abs(e.input), np.outer(minv @ e.output, e.input)) for e in model.elements
        ]
        refine = max(
            KINK_REFINEMENT if elements.kinked else 1, STEEP_REFINEMENT if elements.steep else 1
        )
        self.minimum = float(settings.steps_per_period * refine)
        self.steps_per_period = settings.steps_per_period
        self._matrices = np.empty((3, model.n_states, model.n_states))

    def half_period_steps(
        self, velocity: float, period: float, amplitude: np.ndarray | None
    ) -> int:
        k_v = velocity * self.model.stiffness_velocity
        a = -self.minv @ (self.model.linear_stiffness + k_v)  # state_matrix, raw_state_matrix
        raw = -self.minv @ (self.model.stiffness + k_v) if self.raw_differs else a
        matrices = self._matrices  # a, raw (if it differs: else its eigenvalues are a's), jac
        matrices[0] = a
        count = 1
        if self.raw_differs:
            matrices[1] = raw
            count = 2
        if amplitude is not None:  # _orbit_jacobian of one orbit
            jac = raw
            with np.errstate(all="ignore"):  # a blown-up orbit's inf and NaN: _finite below
                for e, weights, outer in self.terms:
                    jac = jac - _steepest(e.slope((amplitude @ weights) * SLOPE_FRACTIONS)) * outer
            matrices[count] = jac if np.isfinite(jac).all() else _finite(jac)
            count += 1
        s = spectra(matrices[:count])  # of finite matrices (spectra raises else): no NaN
        radii = np.abs(s).max(axis=-1).tolist()  # numpy's |z| (Python's differs in the last bit)
        neutral = self.neutral  # none: the largest real part in Python floats (s is finite)
        growth = float(margin_of(s[0], neutral)) if neutral else max(s[0].real.tolist())
        omega = 2 * math.pi / period if period != 0 else math.inf
        per_period = steps_for_accuracy_of_one(omega, growth, self.minimum)
        radius = max(radii[0], radii[int(self.raw_differs)])
        cap = _ceil(radius * abs(period))  # np.maximum: NaN wins
        per_period = cap if math.isnan(cap) else max(per_period, cap)
        if amplitude is not None:  # np.fmax: NaN loses
            orbit = _ceil(radii[-1] * period)
            per_period = orbit if math.isnan(per_period) else per_period
            per_period = per_period if math.isnan(orbit) else max(per_period, orbit)
        ratio = per_period / self.steps_per_period - 1e-9  # _group_of: NaN -> 1, clipped
        if math.isnan(ratio) or ratio <= 0:
            group = 1.0
        else:
            group = min(max(2.0 ** _ceil(math.log2(ratio)), 1.0), 2.0**MAX_GROUP)
        return int(self.steps_per_period * int(group) // 2)


def _at_damper_coefficient(model: ShimmyModel, damper_coefficient: float | None) -> ShimmyModel:
    """The model with the swept damper at ``damper_coefficient`` (None: as it is)."""
    if damper_coefficient is None or damper_coefficient == model.damper_coefficient:
        return model
    cd = float(damper_coefficient)
    if not (np.isfinite(cd) and cd > 0):
        raise ModelError(f"C_d must be finite and > 0, got {cd}", key="damper_coefficient")
    return model.with_damper_coefficient(cd)


def _orbits(
    vel: np.ndarray,
    x0: np.ndarray,
    t: np.ndarray,
    amplitude: np.ndarray,
    multipliers: np.ndarray,
    converged: np.ndarray,
    iterations: np.ndarray,
    reason: np.ndarray,
    cd: float | None,
    velocity_index: np.ndarray | None,
    neutral: int = 0,
) -> PeriodicOrbits:
    # nearest 1 first: the trivial multiplier, then one per neutral mode (also exactly 1)
    order = np.argsort(np.abs(multipliers - 1.0), axis=1, kind="stable")
    ordered = np.take_along_axis(multipliers, order, axis=1)
    skip = 1 + neutral
    with np.errstate(invalid="ignore"):
        floquet_max = (
            np.abs(ordered[:, skip:]).max(axis=1)
            if vel.size and x0.shape[1] > skip
            else np.zeros(vel.size)
        )
        trivial_error = np.abs(ordered[:, 0] - 1.0)
    converged = converged & np.isfinite(floquet_max)
    stable = converged & (floquet_max < 1.0)
    nan = ~converged
    return PeriodicOrbits(
        velocity_index=np.arange(vel.size)
        if velocity_index is None
        else np.asarray(velocity_index),
        velocity=vel,
        initial_state=np.where(nan[:, None], np.nan, x0),
        period=np.where(nan, np.nan, t),
        omega=np.where(nan, np.nan, 2 * np.pi / t),
        amplitude=np.where(nan[:, None], np.nan, amplitude),
        multipliers=ordered,
        floquet_max=np.where(nan, np.nan, floquet_max),
        trivial_error=np.where(nan, np.nan, trivial_error),
        stable=stable,
        converged=converged,
        newton_iterations=iterations,
        reason=reason,
        damper_coefficient=np.nan if cd is None else cd,
    )


def _concat(parts: list[PeriodicOrbits]) -> PeriodicOrbits:
    fields = {
        k: np.concatenate([getattr(p, k) for p in parts])
        for k, v in parts[0].__dict__.items()
        if isinstance(v, np.ndarray)
    }
    return PeriodicOrbits(**fields, damper_coefficient=parts[0].damper_coefficient)


def periodic_orbits(
    model: ShimmyModel,
    velocities: np.ndarray,
    damper_coefficient: float | None = None,
    settings: ShootingSettings | None = None,
) -> tuple[PeriodicOrbits, list[tuple[float, float]]]:
    """Every periodic orbit on a velocity grid, stable and unstable, with folds located.

    Newton starts from every harmonic-balance cycle, then natural-parameter continuation
    along V seeds each velocity next to a found orbit with that orbit, where no orbit of
    about that amplitude was found, until no branch grows. A fold (two branches, one stable
    and one unstable, ending together between neighbouring velocities) is reported.

    Parameters
    ----------
    model : ShimmyModel
    velocities : (nV,) array, sorted
    damper_coefficient : float, optional
        C_d; the model's by default. Amplitudes scale exactly as 1 / C_d.
    settings : ShootingSettings, optional

    Returns
    -------
    orbits : PeriodicOrbits
        Converged orbits, by velocity index then amplitude, followed by guesses that failed
        at velocities where no orbit was found (``converged`` False, with ``reason``).
    folds : list of (float, float)
        Velocity intervals holding a fold.
    """
    settings = settings or ShootingSettings()
    model = _at_damper_coefficient(model, damper_coefficient)
    vel = np.atleast_1d(np.asarray(velocities, dtype=float))
    if np.any(np.diff(vel) < 0):
        raise ValueError("velocities must be sorted for continuation")
    hb = harmonic_balance(model, vel)
    index, guess_x, guess_t = _multiple_scales_seeds(model, vel, np.unique(hb.velocity_index))
    index = np.concatenate([hb.velocity_index, index])
    guess_x = np.concatenate([hb.mode_shape.imag, guess_x])  # x_m = 0 and rising at t = 0
    guess_t = np.concatenate([2 * np.pi / hb.omega, guess_t])
    found = shoot(model, vel[index], guess_x, guess_t, None, settings, index)
    from_hb = np.arange(found.velocity.size) < hb.velocity.size
    # one harmonic of a stable cycle can lie outside Newton's reach (freeplay's impacts: 7 %
    # in Omega, 40 % in theta'); its flow runs toward the cycle, and Newton starts again there
    retry = np.flatnonzero(
        ~found.converged & from_hb & np.pad(hb.stable, (0, index.size - hb.velocity.size))
    )
    if retry.size:
        x_r, t_r = _relaxed_seeds(
            model, vel[index[retry]], guess_x[retry], guess_t[retry], settings
        )
        again = shoot(model, vel[index[retry]], x_r, t_r, None, settings, index[retry])
        solved = np.flatnonzero(again.converged)
        found = _replaced(found, retry[solved], again.take(solved))
    kept = found.take(np.flatnonzero(found.converged))
    # a first-order guess that fails proves nothing where harmonic balance saw no cycle
    failed = [found.take(np.flatnonzero(~found.converged & from_hb))]
    tried: set[tuple[int, int]] = set()  # (target velocity, source orbit's velocity and rank)
    for _ in range(settings.continuation_passes):
        seeds = _continuation_seeds(kept, vel.size)
        keys = [
            (int(t), int(kept.velocity_index[src]), round(float(kept.period[src]), 12))
            for t, src in seeds
        ]
        fresh = [i for i, key in enumerate(keys) if key not in tried]
        tried.update(keys)
        seeds = seeds[fresh]
        if seeds.size == 0:
            break
        target, source = seeds[:, 0], seeds[:, 1]
        trial = shoot(
            model, vel[target], kept.initial_state[source], kept.period[source], None,
            settings, target,
        )  # fmt: skip
        new = trial.converged & ~_matches(kept, trial)
        if not new.any():
            break
        kept = _concat([kept, trial.take(np.flatnonzero(new))])
    kept = _dedupe(kept)
    order = np.lexsort((kept.amplitude[:, model.damper_state], kept.velocity_index))
    kept = kept.take(order)
    failures = _concat(failed)
    # one failure per velocity, and only where no orbit was found at all
    lost = ~np.isin(failures.velocity_index, kept.velocity_index)
    _, first = np.unique(failures.velocity_index[lost], return_index=True)
    failures = failures.take(np.flatnonzero(lost)[first])
    folds = _folds(kept, vel, failures.velocity_index)
    for k, i in enumerate(failures.velocity_index):
        near = [f for f in folds if i in (f[2] - 1, f[2], f[2] + 1, f[2] + 2)]
        if near:  # just past a fold the cycles vanish: say so next to the Newton failure
            lo, hi, _ = near[0]
            failures.reason[k] = (
                f"{failures.reason[k]}; a fold lies between V = {lo:g} and {hi:g}, past which "
                "the cycles vanish, so there may be no orbit here"
            )
    orbits = _concat([kept, failures])
    order = np.lexsort((~orbits.converged, orbits.velocity_index))  # by velocity, found first
    return orbits.take(order), [(lo, hi) for lo, hi, _ in folds]


#: Periods a stable cycle's seed is flowed before Newton starts again (:func:`_relaxed_seeds`).
RELAX_PERIODS = 20


def _relaxed_seeds(
    model: ShimmyModel, vel: np.ndarray, x0: np.ndarray, period: np.ndarray,
    settings: ShootingSettings,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Seeds (P, n) and periods (P,) from flowing seeds x0 (P, n) of stable cycles of period
    about T over RELAX_PERIODS T: the state where x_m last rises through 0, and the time since
    the rise before it (the guess T, where the flow did not rise twice in its last three
    periods: a true period up to 1.5 T is measured)."""
    m = model.phase_state
    elements = ElementBatch.from_model(model, 1)
    a0, a1 = -model.mass_inverse @ model.stiffness, -model.mass_inverse @ model.stiffness_velocity
    group, _ = _groups(model, vel, period, settings, elements)
    x, t_out = x0.T.copy(), period.copy()
    for g in np.unique(group):
        sel = np.flatnonzero(group == g)
        steps = settings.steps_per_period * int(g)
        h = period[sel] / steps
        y, samples = x[:, sel], []
        for k in range(RELAX_PERIODS):
            with np.errstate(over="ignore", invalid="ignore"):
                y, _, _, xs, _ = _flow(a0, a1, vel[sel], elements, y, h, steps)
            if k >= RELAX_PERIODS - 3:
                samples.append(xs if not samples else xs[1:])
        xs = np.concatenate(samples)  # the last three periods, (3 steps + 1, n, P)
        xm = xs[:, m]
        rising = (xm[:-1] < 0) & (xm[1:] >= 0)
        for j, i in enumerate(sel):
            up = np.flatnonzero(rising[:, j])
            if up.size == 0 or not np.all(np.isfinite(xs[:, :, j])):
                continue
            frac = xm[up, j] / (xm[up, j] - xm[up + 1, j])
            at = (up + frac) * h[j]
            last = up[-1]
            x[:, i] = xs[last, :, j] + frac[-1] * (xs[last + 1, :, j] - xs[last, :, j])
            if up.size >= 2:
                t_out[i] = at[-1] - at[-2]
    return x.T, t_out


def _multiple_scales_seeds(
    model: ShimmyModel, vel: np.ndarray, seeded: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Guesses from the first-order cycles of every Hopf point (Eq. 27, or the roots of the
    generalized amplitude equation) at the velocities harmonic balance left without one:
    (velocity index, x(0) with x_m(0) = 0 rising, period)."""
    from shimmy_cli.solvers.linear import critical_speeds
    from shimmy_cli.solvers.perturbation import multiple_scales, perturbation_cycles

    n, m = model.n_states, model.phase_state
    empty = (np.zeros(0, dtype=int), np.zeros((0, n)), np.zeros(0))
    todo = np.setdiff1d(np.arange(vel.size), seeded)
    if todo.size == 0 or vel.size == 0:
        return empty
    lo, hi = float(vel.min()), float(vel.max())
    parts = []
    for crossing in critical_speeds(model, (0.5 * lo, 2.0 * hi + 1e-9), grid_points=201):
        if crossing.kind != "hopf":
            continue
        try:
            ms = multiple_scales(model, crossing)
        except SolverError:
            continue
        cycles = perturbation_cycles(ms, vel[todo])
        phase = abs(ms.u[m]) / ms.u[m] if abs(ms.u[m]) > 0 else 1.0
        shape = 2.0 * cycles.a[:, None] * (ms.u * phase)[None, :]
        parts.append((todo[cycles.velocity_index], shape.imag, 2 * np.pi / cycles.omega))
    if not parts:
        return empty
    return tuple(np.concatenate(x) for x in zip(*parts, strict=True))


def _by_velocity(kept: PeriodicOrbits, n_v: int) -> np.ndarray:
    """Amplitudes of the kept orbits grouped by velocity index, (n_v, most per velocity, n),
    NaN-padded."""
    idx = kept.velocity_index
    order = np.argsort(idx, kind="stable")
    counts = np.bincount(idx, minlength=n_v)
    rank = np.arange(order.size) - np.repeat(np.cumsum(counts) - counts, counts)
    padded = np.full((n_v, max(int(counts.max(initial=0)), 1), kept.amplitude.shape[1]), np.nan)
    padded[idx[order], rank] = kept.amplitude[order]
    return padded


def _similar(padded: np.ndarray, at: np.ndarray, amplitude: np.ndarray, rel: float) -> np.ndarray:
    """Whether velocity ``at[i]`` holds an orbit whose every amplitude is within ``rel`` of
    ``amplitude[i]``."""
    others = padded[at]  # (K, most per velocity, n); NaN padding compares False
    close = np.abs(others - amplitude[:, None]) <= rel * np.abs(amplitude)[:, None] + 1e-300
    return np.all(close, axis=2).any(axis=1)


def _continuation_seeds(kept: PeriodicOrbits, n_v: int) -> np.ndarray:
    """(target velocity index, source orbit) pairs: neighbours of each orbit that lack one
    of about its amplitude."""
    source = np.repeat(np.arange(kept.velocity_index.size), 2)
    target = np.repeat(kept.velocity_index, 2) + np.tile([-1, 1], kept.velocity_index.size)
    inside = (target >= 0) & (target < n_v)
    source, target = source[inside], target[inside]
    lack = ~_similar(_by_velocity(kept, n_v), target, kept.amplitude[source], 0.2)
    return np.stack([target[lack], source[lack]], axis=1).astype(int)


#: Orbits at one velocity whose amplitudes agree this closely are one orbit: near V0 the
#: orbit is nearly neutral and Newton's answer is uncertain to ~1e-6 (seen: two copies 1.2e-6 apart).
_SAME_ORBIT = 1e-5


def _matches(kept: PeriodicOrbits, trial: PeriodicOrbits) -> np.ndarray:
    """Which converged trials repeat an orbit already kept (same velocity, same amplitude)."""
    n_v = int(max(kept.velocity_index.max(initial=-1), trial.velocity_index.max(initial=-1))) + 1
    padded = _by_velocity(kept, n_v)
    return trial.converged & _similar(padded, trial.velocity_index, trial.amplitude, _SAME_ORBIT)


def _dedupe(kept: PeriodicOrbits) -> PeriodicOrbits:
    """Drop repeats of an orbit (same velocity, amplitudes equal to _SAME_ORBIT) and orbits
    that run another several times (a period k >= 2 times its, to _MULTIPLE, the same
    amplitudes to _MULTIPLE_AMPLITUDE and largest multiplier its to the k-th power to
    _MULTIPLE_MULTIPLIER: Newton can close an orbit after k turns, its steps k times coarser,
    and it had been listed as a second stable cycle; a subharmonic born of it has its own)."""
    index = kept.velocity_index
    if np.unique(index).size == index.size:  # one orbit a velocity (most sweeps): no repeats
        return kept
    seen: dict[int, list[tuple[np.ndarray, float, float]]] = {}
    keep = []
    for k in np.lexsort((kept.period, index)):  # by velocity, the shortest period first
        i, amp, period = int(index[k]), kept.amplitude[k], float(kept.period[k])
        repeat = False
        for other, other_period, other_mu in seen.get(i, []):
            turns = round(period / other_period)
            if np.allclose(other, amp, rtol=_SAME_ORBIT, atol=0.0) or (
                turns >= 2
                and abs(period / other_period - turns) <= _MULTIPLE * turns
                and np.allclose(other, amp, rtol=_MULTIPLE_AMPLITUDE, atol=0.0)
                and abs(float(kept.floquet_max[k]) - other_mu**turns)
                <= _MULTIPLE_MULTIPLIER * max(other_mu**turns, 1e-3)
            ):
                repeat = True
                break
        if not repeat:
            seen.setdefault(i, []).append((amp, period, float(kept.floquet_max[k])))
            keep.append(k)
    return kept.take(np.sort(np.array(keep, dtype=int)))


#: An orbit whose period is k >= 2 times another's at its velocity to this (relative), with
#: amplitudes equal to _MULTIPLE_AMPLITUDE, is that orbit run k times (seen: 5 and 7 turns,
#: periods equal to 1e-7, amplitudes to 5e-5).
_MULTIPLE, _MULTIPLE_AMPLITUDE, _MULTIPLE_MULTIPLIER = 1e-4, 1e-3, 0.1


def _folds(
    kept: PeriodicOrbits, vel: np.ndarray, failed: np.ndarray
) -> list[tuple[float, float, int]]:
    """Intervals (V_i, V_i+1, i) where a stable and an unstable branch both end.

    Where Newton failed at a velocity, a drop in the count of orbits there is a fold only if
    the branches do not come back at the next velocity beyond (a lone failure is no fold)."""
    idx = kept.velocity_index
    stable = np.bincount(idx[kept.stable], minlength=vel.size)
    unstable = np.bincount(idx[~kept.stable], minlength=vel.size)
    total = stable + unstable
    folds = []
    for i in np.flatnonzero(np.abs(np.diff(total)) >= 2):
        more, less = (i, i + 1) if total[i] > total[i + 1] else (i + 1, i)
        if not (stable[more] >= 1 and unstable[more] >= 1):
            continue  # the side with the extra orbits must hold one of each kind
        beyond = less + (less - more)
        if less in failed and 0 <= beyond < vel.size and total[beyond] > total[less]:
            continue
        folds.append((float(vel[i]), float(vel[i + 1]), int(i)))
    return folds
