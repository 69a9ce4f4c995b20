"""Time-domain integration of the full nonlinear equations, a whole batch of points at once.

``M x' + (K0 + V K1) x + sum_j d_j f_j(c_j . x) = 0`` is integrated as
``x' = A x + sum_j B_j unit_j(c_j . x)`` (B_j = -gain_j M^-1 d_j; the paper's case is
``x' = A x + b sgn(x_m) x_m^2``) by the classical Runge-Kutta method with a fixed step per
point (a set number of steps per period of the shimmy mode, capped by the fastest
eigenvalue). The state of the batch is one array of shape (states, points): every step is a
few numpy operations over the whole batch, never a Python loop over points.

The run is cut into windows of a few periods. In each window the amplitudes of the last three
whole cycles (between upward zero crossings of x_m; peaks on the cubic Hermite interpolant of
the samples and their slopes) and the envelope max |x| are measured. A point is finished when
its amplitude has settled (the change still to come, estimated by Aitken extrapolation of the
nearly geometric approach to the cycle, is below ``rtol``), when it decays to rest, or when it
diverges; finished points leave the batch. What has not settled after ``max_periods`` is
``not_converged``, with no amplitude.

States are compared in the units of x_m through the shimmy mode's shape ``|u_k / u_m|`` (so
that theta in rad and theta_dot in rad/s weigh alike); a state the mode does not move is
left out of the settling test.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np

from shimmy_cli.errors import ConfigError, ModelError
from shimmy_cli.models.batch import ElementBatch
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.environment import setting
from shimmy_cli.solvers.linear import (
    CERTIFIED_ERROR,
    MULTIPLIER_ERROR,
    NEUTRAL_TOLERANCE,
    eigenvalues_3,
    eigenvectors_3,
    margin_of,
    neutral_mode_count,
    spectral_radius_bound,
)

__all__ = [
    "STATUSES",
    "TimeDomainResult",
    "TimeDomainSettings",
    "hermite_extrema",
    "integrate_points",
    "integrate_to_cycle",
    "prepare_kernels",
    "step_groups",
    "step_plan",
    "steps_for_accuracy",
    "time_history",
    "window_group",
]

STATUSES = ("ok", "no_cycle", "diverged", "not_converged")
_OK, _NO_CYCLE, _DIVERGED, _NOT_CONVERGED, _RUNNING = range(5)
#: Steps of a single time history (each sample is kept: 10^7 x n doubles at most).
_MAX_HISTORY_STEPS = 10_000_000
#: A state moves with the mode if |u_k| exceeds this fraction of the largest component.
_PARTICIPATION = 1e-8


@dataclass(frozen=True)
class TimeDomainSettings:
    """Settings of the batched integration; the defaults give amplitudes within 0.1 %.

    Attributes
    ----------
    steps_per_period : int
        RK4 steps per period of the shimmy mode (the linear estimate at each V), at least;
        more near V0, where the integrator's own damping would bias the small cycle
        (:func:`steps_for_accuracy`).
    window_periods : int
        Periods per measurement window; a window must hold four upward crossings of x_m
        (three whole cycles), so the cycle period may exceed the linear estimate by 1.5x.
    rtol : float
        Settled when the estimated remaining change of every amplitude is below ``rtol``.
    min_periods : float
        Periods simulated before a point may be called settled or at rest (it may be called
        diverged earlier).
    max_periods : float
        Give up (``not_converged``) after this many periods of the linear estimate.
    divergence_factor : float
        ``diverged`` once |x| (in x_m units) exceeds this multiple of the larger of the
        initial state and the amplitude at which the damper force matches the linear forces.
    """

    steps_per_period: int = 32
    window_periods: int = 6
    rtol: float = 1e-4
    min_periods: float = 8.0
    max_periods: float = 4000.0
    divergence_factor: float = 1e6

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


@dataclass(frozen=True)
class TimeDomainResult:
    """Per point: amplitude of every state, frequency, status, simulated time and periods."""

    amplitude: np.ndarray  # (P, n); 0 for no_cycle, NaN for diverged / not_converged
    omega: np.ndarray  # (P,) rad/s; NaN where there is no settled cycle
    status: np.ndarray  # (P,) str, one of STATUSES
    simulated_time: np.ndarray  # (P,) s
    periods: np.ndarray  # (P,) simulated time / cycle (or estimated) period


def spectrum_of(a: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """What :func:`step_plan` takes as ``spectrum``: A's eigenvalues, and its eigenvectors
    where the lead mode's vector is not a cross product (n != 3). For 3 states
    :func:`~shimmy_cli.solvers.linear.eigenvalues_3` at any batch size, so that a plan of many
    points is the plans of its parts bit for bit."""
    return (_own_eigenvalues(a), None) if a.shape[-1] == 3 else np.linalg.eig(a)


def _own_eigenvalues(a: np.ndarray, tolerance: float = CERTIFIED_ERROR) -> np.ndarray:
    """Eigenvalues of matrices (P, n, n), each matrix's own whatever the batch (as
    :func:`spectrum_of`'s): :func:`~shimmy_cli.solvers.linear.eigenvalues_3` to ``tolerance``
    for 3 states at any size, else eigvals."""
    return eigenvalues_3(a, tolerance) if a.shape[-1] == 3 else np.linalg.eigvals(a)


def _linear_scales(
    a: np.ndarray,
    m: int,
    neutral: int = 0,
    spectrum: tuple[np.ndarray, np.ndarray | None] | None = None,
    shaped: bool = True,
) -> dict[str, np.ndarray]:
    """Per point: frequency of the least-damped oscillatory mode (or the spectral radius where
    there is none), spectral radius, growth rate, the fastest growth of a mode that does not
    oscillate (``drift``; -inf where none), and (if ``shaped``) the mode's shape
    |u_k / u_m| (n, P). ``spectrum``: :func:`spectrum_of` ``a``, where the caller has it."""
    if spectrum is None:
        spectrum = spectrum_of(a) if shaped else (_own_eigenvalues(a), None)
    s, vecs = spectrum
    k = np.arange(s.shape[0])
    osc = np.abs(s.imag) > 1e-9 * np.abs(s).max(axis=-1, keepdims=True)
    lead = np.where(
        osc.any(axis=-1), np.where(osc, s.real, -np.inf).argmax(axis=-1), s.real.argmax(axis=-1)
    )
    radius = np.abs(s).max(axis=-1)
    omega = np.where(osc.any(axis=-1), np.abs(s[k, lead].imag), np.maximum(radius, 1e-12))
    growth = margin_of(s, neutral)  # of the equilibrium, modes neutral over the batch left out
    # the fastest growth of a mode that does not oscillate (a divergence), neutral ones apart
    still = ~osc & (np.abs(s) > NEUTRAL_TOLERANCE * radius[:, None])
    drift = np.where(still, s.real, -np.inf).max(axis=-1)
    if not shaped:
        return {"omega": omega, "radius": radius, "growth": growth, "drift": drift}
    shape = np.abs(vecs[k, :, lead] if vecs is not None else eigenvectors_3(a, s[k, lead]))
    ref = np.where(shape[:, m] > _PARTICIPATION * shape.max(axis=1), shape[:, m], shape.max(axis=1))
    shape = shape / ref[:, None]
    shape[shape < _PARTICIPATION * shape.max(axis=1, keepdims=True)] = np.nan  # not in the mode
    return {"omega": omega, "radius": radius, "growth": growth, "drift": drift, "shape": shape.T}


from shimmy_cli.models.elements import LAWS  # noqa: E402

_QUADRATIC = LAWS["quadratic_damper"].unit

#: A point refined past this many times the coarse step gets proportionally fewer periods.
MAX_REFINED_WORK = 8

#: Times more steps per period for a law with a kink (freeplay's dead band): RK4 loses
#: orders where the slope jumps, and at 32 steps the cycle amplitude jitters by ~1e-3.
KINK_REFINEMENT = 4

#: Bias allowed in an amplitude from the integrator's own numerical damping (see below).
DISCRETIZATION_TOLERANCE = 2e-5


def steps_for_accuracy(
    omega: np.ndarray, growth: np.ndarray, minimum: int, tol: float = DISCRETIZATION_TOLERANCE
) -> np.ndarray:
    """RK4 steps per period that keep the cycle amplitude's bias below ``tol``.

    RK4 damps an oscillation of frequency omega by about omega (omega h)^5 / 144 per unit time.
    Near V0 the cycle amplitude is proportional to the growth rate sigma of the equilibrium
    (Eq. 27), so that damping biases it by about omega (omega h)^5 / (144 |sigma|): the step
    must shrink as V -> V0. At least ``minimum``; at most 64 times that.
    """
    with np.errstate(divide="ignore"):
        theta = (_RK4_DAMPING * tol * np.abs(growth) / omega) ** 0.2  # omega h
        needed = np.ceil(2 * np.pi / theta)
    # NaN -> minimum, then clipped (np.nan_to_num and np.clip, without their overhead)
    return np.minimum(
        np.maximum(np.where(np.isnan(needed), minimum, needed), minimum), _MOST * minimum
    )


def steps_for_accuracy_of_one(
    omega: float, growth: float, minimum: float, tol: float = DISCRETIZATION_TOLERANCE
) -> float:
    """:func:`steps_for_accuracy` of one point in Python floats, NaN and inf as numpy has
    them (continuation's step plan: numpy costs more to enter than this to compute)."""
    num = _RK4_DAMPING * tol * abs(growth)
    base = (math.inf if num > 0 else math.nan) if omega == 0 else num / omega
    theta = base**0.2 if base >= 0 else math.nan  # a negative base: numpy's NaN
    needed = 2 * math.pi / theta if theta != 0 else math.inf
    needed = float(math.ceil(needed)) if math.isfinite(needed) else needed
    return min(max(minimum if math.isnan(needed) else needed, minimum), _MOST * minimum)


#: RK4's damping of omega: omega (omega h)^5 / _RK4_DAMPING per unit time; steps at most
#: _MOST times the minimum.
_RK4_DAMPING, _MOST = 144.0, 64


def step_plan(
    a: np.ndarray,
    m: int,
    settings: TimeDomainSettings,
    neutral: int | np.ndarray = 0,
    raw: np.ndarray | None = None,
    large: np.ndarray | None = None,
    kinked: bool | np.ndarray = False,
    spectrum: tuple[np.ndarray, np.ndarray | None] | None = None,
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The linear scales, the RK4 step and the window group of every point of A (P, n, n),
    the linearization at rest; ``raw``, the matrices without the elements, if they differ
    (an element's stiffness or damping at rest), also bounds the step, and ``large``, the
    linear system of large amplitudes (freeplay's spring), bounds both: the step resolves
    the faster of the two shimmy modes, a window holds whole cycles of the slower. Points
    whose laws have a kink (``kinked``, one flag or one per point) take finer steps.

    Each point's plan is its own (the eigenvalues of its matrices alone): a plan of many
    points is the plans of its parts, so that a sweep's batches can take theirs from it.

    Parameters
    ----------
    a : (P, n, n) array
        A = -M^-1 K(V), the linearization at rest (Eq. 3).
    m : int
        The phase state.
    settings : TimeDomainSettings
    neutral : int or (P,) int array
        Eigenvalues neutral at every velocity (free coordinates), left out of the growth.
    raw, large : (P, n, n) arrays, optional
        As :func:`integrate_points`' ``raw_matrices`` and ``large_matrices``.
    kinked : bool or (P,) bool array
    spectrum : (eigenvalues, eigenvectors or None) of A, optional
        :func:`spectrum_of` ``a``, where the caller solved it already.

    Returns
    -------
    scales : dict of arrays
        Per point: ``omega`` (rad/s), ``radius``, ``growth`` and ``drift`` (1/s; a mode
        growing without oscillating, -inf where none), the mode ``shape`` (n, P).
    step : (P,) array
        The RK4 step h, s.
    group : (P,) int array
        Windows of 2^group times the base steps.
    """
    lin = _linear_scales(a, m, neutral, spectrum)
    lin["omega_step"] = lin["omega"]
    for other in (raw, large):
        if other is not None:
            radius = np.abs(_own_eigenvalues(other)).max(axis=-1)
            lin["radius"] = np.maximum(lin["radius"], radius)
    if large is not None:
        omega = _linear_scales(large, m, neutral, shaped=False)["omega"]
        lin["omega_step"] = np.maximum(lin["omega"], omega)
        lin["omega"] = np.minimum(lin["omega"], omega)
    # the bias may use the settling tolerance: together they stay well inside 0.1 %; a law
    # with a kink (freeplay) costs RK4 an order at each crossing, so it takes finer steps
    minimum = settings.steps_per_period * np.where(kinked, KINK_REFINEMENT, 1)
    steps = steps_for_accuracy(lin["omega"], lin["growth"], minimum, settings.rtol)
    dt = 2 * np.pi / (lin.pop("omega_step") * steps)
    dt = np.minimum(dt, 1.5 / np.maximum(lin["radius"], 1e-300))  # RK4 stays accurate and stable
    # Points that need a finer step (near V0, or a fast mode) take more steps per window.
    steps_needed = 2 * np.pi / (lin["omega"] * dt) / settings.steps_per_period
    group = window_group(steps_needed)
    return lin, dt, group


def window_group(refinement: np.ndarray) -> np.ndarray:
    """The window group g of points needing ``refinement`` times the base steps per period:
    the least g >= 0 with 2^g at least that (to rounding)."""
    return np.maximum(np.ceil(np.log2(refinement * (1 - 1e-12))), 0).astype(int)


def step_groups(
    state_matrices: np.ndarray,
    damper_state: int,
    settings: TimeDomainSettings | None = None,
    neutral: int | np.ndarray = 0,
    raw_matrices: np.ndarray | None = None,
    large_matrices: np.ndarray | None = None,
    kinked: bool | np.ndarray = False,
) -> np.ndarray:
    """The window group of every point: group g integrates windows of 2^g times
    ``steps_per_period * window_periods`` steps (g > 0 near V0, where the step must shrink).

    :func:`integrate_points` runs its groups one after the other, so a sweep that batches
    points by group lets a process pool run them side by side.
    """
    settings = settings or TimeDomainSettings()
    return step_plan(
        state_matrices, damper_state, settings, neutral, raw_matrices, large_matrices, kinked
    )[2]


def integrate_to_cycle(
    model: ShimmyModel,
    velocity: np.ndarray,
    damper_coefficient: np.ndarray | None,
    initial_state: np.ndarray,
    settings: TimeDomainSettings | None = None,
) -> TimeDomainResult:
    """Integrate every point until its cycle settles, it decays to rest, or it diverges.

    Parameters
    ----------
    model : ShimmyModel
    velocity : (P,) array
        V of every point.
    damper_coefficient : (P,) array or None
        C_d (> 0) of the swept damper at every point; None: the model's own.
    initial_state : (P, n) or (n,) array
        x(0) of every point, not all zero.
    settings : TimeDomainSettings, optional

    Returns
    -------
    TimeDomainResult
        In the order of the points given. A point's result depends on the other points of
        its batch only through rounding (numpy's kernels may sum in another order).
    """
    vel = np.atleast_1d(np.asarray(velocity, dtype=float))
    cd = None
    if damper_coefficient is not None:
        cd = np.broadcast_to(np.asarray(damper_coefficient, dtype=float), vel.shape)
        if not np.all(np.isfinite(cd) & (cd > 0)):
            raise ModelError("C_d must be finite and > 0 at every point", key="damper_coefficient")
    elements = ElementBatch.from_model(model, vel.size, cd)
    return integrate_points(
        model.state_matrix(vel), elements, model.phase_state, initial_state, settings,
        neutral_mode_count(model, vel), model.raw_state_matrix(vel),
        model.large_amplitude_state_matrix(vel),
    )  # fmt: skip


def integrate_points(
    state_matrices: np.ndarray,
    elements: ElementBatch,
    phase_state: int,
    initial_state: np.ndarray,
    settings: TimeDomainSettings | None = None,
    neutral: int | np.ndarray = 0,
    raw_matrices: np.ndarray | None = None,
    large_matrices: np.ndarray | None = None,
    threads: int = 1,
    plan: tuple[dict[str, np.ndarray], np.ndarray, np.ndarray] | None = None,
) -> TimeDomainResult:
    """:func:`integrate_to_cycle` for points that each carry their own matrices, so that one
    batch can hold points of different models (a parameter study).

    Parameters
    ----------
    state_matrices : (P, n, n) array
        A = -M^-1 K(V) of every point's linearization at rest (Eq. 3).
    elements : ElementBatch
        The elements of every point: x' = A_raw x + sum_j B_j unit_j(c_j . x).
    phase_state : int
        m, the state whose upward zero crossings delimit cycles.
    initial_state : (P, n) or (n,) array
        x(0) of every point, not all zero.
    settings : TimeDomainSettings, optional
    neutral : int or (P,) int array
        Eigenvalues that stay at 0 over the point's model's velocities (free coordinates),
        left out of the growth rate.
    raw_matrices : (P, n, n) array, optional
        -M^-1 (K0 + V K1) without the elements, when the elements have slopes at rest (else
        the same as ``state_matrices``).
    large_matrices : (P, n, n) array, optional
        The linear system large amplitudes see
        (:meth:`~shimmy_cli.models.system.ShimmyModel.large_amplitude_state_matrix`), where
        it differs from the one at rest.
    threads : int
        Threads of this process that share the compiled kernels' windows (the same numbers;
        numpy's steps run in one).
    plan : (dict, array, array), optional
        These points' :func:`step_plan` (from the same settings, matrices, neutral counts
        and kink flag), where it is known already: a sweep's batching computed it for all
        its points.
    """
    settings = settings or TimeDomainSettings()
    a = np.asarray(state_matrices, dtype=float)
    raw = a if raw_matrices is None else np.asarray(raw_matrices, dtype=float)
    differs = raw is not a and not np.array_equal(raw, a)
    p, n = a.shape[0], a.shape[1]
    m = phase_state
    x0 = np.broadcast_to(np.asarray(initial_state, dtype=float), (p, n))
    if not np.all(np.isfinite(x0)) or not np.all(np.abs(x0).max(axis=1) > 0):
        raise ModelError("the initial state must be finite and not all zero", key="initial_state")
    large = None if large_matrices is None else np.asarray(large_matrices, dtype=float)
    if plan is None:
        plan = step_plan(a, m, settings, neutral, raw if differs else None, large, elements.kinked)
    lin, dt, group = plan
    if dt.shape != (p,) or group.shape != (p,):
        raise ValueError(f"plan: one step and group per point expected ({p}), got {dt.shape}")

    out = {
        "amplitude": np.full((p, n), np.nan),
        "omega": np.full(p, np.nan),
        "status": np.full(p, _NOT_CONVERGED),
        "simulated_time": np.zeros(p),
        "restart_x": np.full((p, n), np.nan),  # where a diverged point's last window began
        "restart_t": np.zeros(p),
        "size0": np.zeros(p),  # the first run's start sizes, which the divergence limit keeps
    }
    window_steps = settings.steps_per_period * settings.window_periods

    def run(members: np.ndarray, groups: np.ndarray, finer: int, restart: bool = False) -> None:
        # each group's points at 2^finer times their planned steps (the same window time),
        # from x0, or from where a diverged point's last window began
        for g, k in _group_chunks(groups, n, window_steps):
            i = members[k]
            point = {key: value[..., i] for key, value in lin.items()}
            point["a"] = np.ascontiguousarray(np.transpose(raw[i], (1, 2, 0)))  # (n, n, P)
            part = elements.take(i)
            point["b"] = np.ascontiguousarray(np.transpose(part.directions, (2, 1, 0)))
            for j, values in enumerate(part.parameters):
                for key, value in values.items():
                    point[f"law{j}:{key}"] = value
            point["h"] = dt[i] / 2**finer
            start = (
                (out["restart_x"][i].T, out["restart_t"][i], out["size0"][i]) if restart else None
            )
            result = _run_group(
                point, x0[i].T, part, m, window_steps * 2**g, settings, threads, start
            )
            for key, value in result.items():
                out[key][i] = value

    run(np.arange(p), group, 0)
    # The step resolves the linear system; a large transient can make an element stiffer
    # than that step can take (RK4 blows up). Diverged stands only where finer steps agree.
    tried = np.zeros(p, dtype=int)
    before = out["simulated_time"].copy()
    first_window = window_steps * 2.0**group * dt * (1 + 1e-9)
    while elements.count:
        again = (out["status"] == _DIVERGED) & (tried < DIVERGENCE_RETRIES)
        again &= group + DIVERGENCE_REFINEMENT * (tried + 1) <= MAX_GROUP
        # past the first window and in the window the coarser steps diverged in: physical
        now = out["simulated_time"]
        again &= (tried == 0) | (now <= first_window) | (now > before * (1 + 1e-9))
        if not again.any():
            break
        members = np.flatnonzero(again)
        before[members] = now[members]
        tried[members] += 1
        finer = DIVERGENCE_REFINEMENT * tried[members]
        kept = {key: value[members] for key, value in out.items()}
        for f in np.unique(finer):
            sub = members[finer == f]
            run(sub, group[sub] + f, int(f), restart=True)
        # finer steps that ran out of periods before the divergence time say nothing against it
        short = (out["status"][members] == _NOT_CONVERGED) & (
            out["simulated_time"][members] < kept["simulated_time"]
        )
        for key, value in kept.items():
            out[key][members[short]] = value[short]
        tried[members[short]] = DIVERGENCE_RETRIES
    # Along a cycle an element's slope (a damper's 2 C |s| at its amplitude) can make the flow
    # far stiffer than the plan's linear system: where the step does not resolve the
    # Jacobian there (h |lambda| <= 1, as shooting's), the point runs on with finer steps
    refined, frozen = np.zeros(p, dtype=int), tried > 0
    for _ in range(RESOLUTION_PASSES):
        ok = np.flatnonzero((out["status"] == _OK) & ~frozen)
        if ok.size == 0 or not elements.count:
            break
        with np.errstate(all="ignore"):
            h = dt[ok] / 2.0 ** refined[ok]
            jac = _cycle_jacobian(raw[ok], elements.take(ok), out["amplitude"][ok])
            stiff = spectral_radius_bound(jac) * h  # a bound: exact where it could matter
            near = stiff > 1.0
            stiff[near] = np.abs(_own_eigenvalues(jac[near])).max(axis=-1) * h[near]
            finer = np.ceil(np.log2(np.where(stiff > 1.0, stiff, 1.0))).astype(int)
        pick = (finer >= 1) & (group[ok] + refined[ok] + finer <= MAX_GROUP)
        if not pick.any():
            break
        members, finer = ok[pick], finer[pick]
        refined[members] += finer
        kept = {key: value[members] for key, value in out.items()}
        for f in np.unique(refined[members]):
            sub = members[refined[members] == f]
            run(sub, group[sub] + f, int(f), restart=True)
        # finer steps that ran out of periods before settling again say nothing against the
        # coarser cycle: it stays (a finer decay to rest or divergence stands)
        lost = out["status"][members] == _NOT_CONVERGED
        for key, value in kept.items():
            out[key][members[lost]] = value[lost]
        refined[members[lost]] -= finer[lost]
        frozen[members[lost]] = True
    period = 2 * np.pi / np.where(np.isfinite(out["omega"]), out["omega"], lin["omega"])
    return TimeDomainResult(
        out["amplitude"],
        out["omega"],
        np.array(STATUSES)[out["status"]],
        out["simulated_time"],
        out["simulated_time"] / period,
    )


#: Times a settled point runs on with finer steps that resolve its cycle's Jacobian.
RESOLUTION_PASSES = 2
#: Where each law's slope is sampled over [0, a cycle's amplitude of its input] (the time
#: domain's resolution pass and shooting's step groups).
SLOPE_FRACTIONS = np.linspace(0.0, 1.0, 9)


def _cycle_jacobian(raw: np.ndarray, elements: ElementBatch, amplitude: np.ndarray) -> np.ndarray:
    """Per point (P, n, n), A_raw + sum_j f_j'(s_j) B_j c_j^T with each law at its steepest
    slope over |s_j| up to its cycle amplitude |c_j| . amplitude (P, n)."""
    jac = raw.copy()
    laws = elements.unit_laws()
    for j, (_, slope_of) in enumerate(laws):
        c = elements.inputs[j]
        reach = amplitude @ np.abs(c)
        params = elements.parameters[j]
        slopes = np.stack([np.broadcast_to(slope_of(f * reach, params), reach.shape)
                           for f in SLOPE_FRACTIONS])  # fmt: skip
        slopes = np.where(np.isfinite(slopes), slopes, 0.0)
        steepest = np.take_along_axis(slopes, np.abs(slopes).argmax(axis=0)[None], 0)[0]
        jac += steepest[:, None, None] * elements.directions[:, j, :, None] * c[None, None, :]
    return jac


#: A diverged point's last window runs again with 2^DIVERGENCE_REFINEMENT times finer steps,
#: up to DIVERGENCE_RETRIES times, until it diverges past its first window where it did before.
DIVERGENCE_REFINEMENT, DIVERGENCE_RETRIES = 2, 2
#: Finest refinement integrated (2^12 times the coarse step); a point that needs more (its
#: fastest mode far faster than its shimmy mode, V at 1e12) stays not_converged, unintegrated.
MAX_GROUP = 12
#: Bytes the samples of one group's window may take; larger groups run in chunks.
_WINDOW_BYTES = 512 * 1024**2


def _group_chunks(group: np.ndarray, n: int, window_steps: int) -> list[tuple[int, np.ndarray]]:
    """(group, point indices) to integrate: each group in chunks whose window samples (and
    their slopes) fit in _WINDOW_BYTES; groups past MAX_GROUP are left out."""
    out = []
    for g in np.unique(group):
        if g > MAX_GROUP:
            continue
        members = np.flatnonzero(group == g)
        per_point = 2 * (window_steps * 2 ** int(g) + 1) * n * 8
        size = max(1, _WINDOW_BYTES // per_point)
        out += [(int(g), members[k : k + size]) for k in range(0, members.size, size)]
    return out


def time_history(
    model: ShimmyModel,
    velocity: float,
    damper_coefficient: float | None,
    initial_state: np.ndarray,
    duration: float,
    steps_per_period: int = 64,
) -> tuple[np.ndarray, np.ndarray]:
    """One time history of the full equations by fixed-step RK4, every step sampled.

    Parameters
    ----------
    model : ShimmyModel
    velocity : float
        V.
    damper_coefficient : float or None
        C_d (> 0) of the swept damper; None: the model's own.
    initial_state : (n,) array
    duration : float
        Simulated time, s (> 0).
    steps_per_period : int
        RK4 steps per period of the shimmy mode (refined near V0 as in the sweep).

    Returns
    -------
    t : (k,) array
    x : (k, n) array
    """
    cd = None
    if damper_coefficient is not None:
        cd = float(damper_coefficient)
        if not (np.isfinite(cd) and cd > 0):
            raise ModelError(f"C_d must be finite and > 0, got {cd}", key="damper_coefficient")
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be > 0, got {duration}")
    v = np.array([float(velocity)])
    a = model.state_matrix(v)
    raw = model.raw_state_matrix(v)
    m = model.phase_state
    large = model.large_amplitude_state_matrix(v)
    lin = _linear_scales(a, m, neutral_mode_count(model, v))
    radius = max(lin["radius"][0], float(np.abs(_own_eigenvalues(raw)[0]).max()))
    omega = lin["omega"]
    if large is not None:
        omega = np.maximum(omega, _linear_scales(large, m, shaped=False)["omega"])
        radius = max(radius, float(np.abs(_own_eigenvalues(large)[0]).max()))
    elements = ElementBatch.from_model(model, 1, None if cd is None else np.array([cd]))
    minimum = steps_per_period * (KINK_REFINEMENT if elements.kinked else 1)
    steps = steps_for_accuracy(omega, lin["growth"], minimum)
    h = float(min(2 * np.pi / (omega[0] * steps[0]), 1.5 / max(radius, 1e-300)))
    n_steps = max(int(np.ceil(duration / h)), 1)
    if n_steps > _MAX_HISTORY_STEPS:
        raise ConfigError(
            f"--duration {duration:g}: the history would take {n_steps:,} steps; at most "
            f"{_MAX_HISTORY_STEPS:,} (about {_MAX_HISTORY_STEPS * h:.3g} s here)"
        )
    h = duration / n_steps
    point = {
        "a": np.ascontiguousarray(np.transpose(raw, (1, 2, 0))),
        "b": np.ascontiguousarray(np.transpose(elements.directions, (2, 1, 0))),
    }
    for j, values in enumerate(elements.parameters):
        for key, value in values.items():
            point[f"law{j}:{key}"] = value
    coef = {**point, **_rk4_coefficients(point["a"], point["b"], np.array([h]), elements.inputs)}
    coef["h"] = np.array([h])
    buf = np.empty((n_steps + 1, model.n_states, 1))
    buf[0, :, 0] = np.asarray(initial_state, dtype=float).reshape(-1)
    kernels = compiled_kernels(
        numpy_seconds(n_steps, n_steps, slow_law_count(elements)), spend=True
    )
    if kernels is not None:  # the sweep's stepper, compiled
        laws = kernels.law_arrays(elements, 1)
        kernels.window(
            coef, laws, buf[0], coef["h"], np.zeros(1), m, n_steps, buf, np.empty_like(buf)
        )
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            _rk4_steps(coef, buf, None, elements)  # the sweep's stepper
    return np.linspace(0.0, duration, n_steps + 1), buf[:, :, 0]


#: Estimated seconds of numpy work past which loading the compiled kernels (numba's import
#: and its cached code once per process: 0.6 s in benchmark case 12, 0.7-0.9 s in whole
#: sweeps) pays.
KERNEL_BREAK_EVEN = 1.0
#: Times the forecast of numpy's work for a kinked or steep law (freeplay, friction): the
#: approach to its cycle is not in the spectrum at rest, and its stages cost more (the bundled
#: pivot_freeplay and swivel_friction ran 3.6x and 5x their forecasts on numpy's steps).
ROUGH_LAW_WORK = 4.0
#: The numpy work (estimated, s) this process has run while the kernels were not loaded.
_numpy_spent = 0.0


#: What each law off the paper damper's closed path adds to numpy's steps, in times their
#: cost without it (:func:`slow_law_count`; a power damper's shooting flow cost 3.1x).
SLOW_LAW_WORK = 2.0


def numpy_seconds(step_points: float, sequential_steps: float, slow_laws: int = 0) -> float:
    """What numpy's batched steps would take for ``step_points`` RK4 steps over all points in
    ``sequential_steps`` batched steps: ~15 us a batched step plus ~5 ns a point and step,
    and SLOW_LAW_WORK times that again for each of ``slow_laws`` laws off the paper
    damper's closed path."""
    return (15e-6 * sequential_steps + 5e-9 * step_points) * (1 + SLOW_LAW_WORK * slow_laws)


#: Flows a polish takes, about (Newton's iterations and their halved steps: 4-8 on the
#: bundled configs and studies).
POLISH_FLOWS = 8


def polish_seconds(points: int, steps: int, slow_laws: int = 0) -> float:
    """What numpy's polish of ``points`` points would take: POLISH_FLOWS flows of the orbit
    and its variational equations over ``steps`` RK4 steps, ~110 us a step and ~2 us a point
    and step (measured, three states: a step's four right-hand sides on (n, n + 1, P)
    arrays), the laws as :func:`numpy_seconds`."""
    flow = steps * (110e-6 + 2e-6 * points)
    return POLISH_FLOWS * flow * (1 + SLOW_LAW_WORK * slow_laws)


def slow_law_count(elements: ElementBatch) -> int:
    """The elements whose law numpy's steps evaluate by a call per stage: all but the paper's
    velocity-squared damper."""
    return sum(law != "quadratic_damper" for law in elements.laws)


def compiled_kernels(numpy_work: float = np.inf, spend: bool = False):
    """The compiled kernels module where it pays, else None (the numpy steps).

    ``SHIMMY_KERNELS=numba`` or ``numpy`` forces the choice; by default the kernels run once
    loaded in this process, or where the work would take numpy's steps more than
    KERNEL_BREAK_EVEN seconds (``numpy_work``, from :func:`numpy_seconds`), together with
    the numpy work this process ran already where the caller ``spend`` s it on None (a
    sweep's shooting groups, a branch's flows: each alone too small to decide). Equal to
    1e-12.
    """
    global _numpy_spent
    choice = setting("SHIMMY_KERNELS")
    if choice == "numpy":
        return None
    loaded = sys.modules.get("shimmy_cli.solvers.kernels")
    if loaded is not None:
        return loaded
    if choice != "numba" and numpy_work + _numpy_spent < KERNEL_BREAK_EVEN:
        if spend:
            _numpy_spent += numpy_work
        return None
    try:
        from shimmy_cli.solvers import kernels
    except ImportError:  # numba missing or broken: the numpy steps give the same numbers
        return None
    return kernels


def prepare_kernels(points: int, shapes: Iterable[tuple[int, tuple[str, ...]]] = ()) -> None:
    """Load the compiled kernels now if a time domain of ``points`` points would pay for them
    (about 0.23 ms of numpy work a point: 0.2 ms of batched steps, 6,000 steps at 5 ns): a
    process pool forked afterwards inherits them instead of loading them in every worker,
    with the windows compiled for ``shapes`` (states and element laws of the models to run).
    Their helper threads end first: the pool forks from one thread, whose blocked signals
    then reach no other."""
    kernels = compiled_kernels(points * 2.3e-4)
    if kernels is not None:
        kernels.warm([(n, tuple(kernels.LAW_CODES[law] for law in laws)) for n, laws in shapes])
        kernels.end_helper_threads()


def _run_group(
    point: dict[str, np.ndarray],
    x0: np.ndarray,
    elements: ElementBatch,
    m: int,
    steps: int,
    settings: TimeDomainSettings,
    threads: int = 1,
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Integrate one group of points sharing the number of steps per window.

    ``point`` holds per-point arrays, points on the last axis; finished points are dropped
    from all of them at once. ``start``: the state (n, P) and time (P,) to start from, and
    the sizes of the points' x0 (P,), where they resume a run (a diverged point's last
    window, on finer steps): x0 still sets the divergence limit and the windows count on.
    Returns also ``size0`` and, for a diverged point, where its last window began.
    """
    n, p = x0.shape
    amplitude = np.full((p, n), np.nan)
    omega = np.full(p, np.nan)
    status = np.full(p, _NOT_CONVERGED)
    sim_time = np.zeros(p)
    restart_x, restart_t = np.full((p, n), np.nan), np.zeros(p)

    shape = point["shape"]
    # amplitude scale at which the elements' forces (|b| x_m^2 for the paper's damper) match
    # the linear forces |A| x
    a_ref = elements.reference_amplitude(np.linalg.norm(point["a"], axis=(0, 1)))
    size0 = np.nanmax(np.abs(x0) / shape, axis=0) if start is None else start[2]
    x_first, t_first = (x0, np.zeros(p)) if start is None else start[:2]
    window_time = steps * point["h"]
    period_est = 2 * np.pi / point["omega"]
    # within ~0.1 % of V0 the step refines up to 64x and the approach to the cycle turns
    # algebraic: past 8x (times a kink's own refinement) such a point gets fewer periods, so
    # that none costs more than 8 max_periods of coarse steps (one exactly at V0 took 106 s)
    refine = steps / (settings.steps_per_period * settings.window_periods)
    allowed = MAX_REFINED_WORK * (KINK_REFINEMENT if elements.kinked else 1)
    max_periods = settings.max_periods * min(1.0, allowed / refine)
    state = {
        **point,
        "id": np.arange(p),
        "x": np.ascontiguousarray(x_first),
        "t0": np.asarray(t_first, dtype=float).copy(),
        "size0": size0,
        "window_time": window_time,
        "limit": settings.divergence_factor * np.maximum(size0, a_ref),
        "min_windows": np.ceil(settings.min_periods * period_est / window_time),
        "max_windows": np.maximum(np.ceil(max_periods * period_est / window_time), 1),
        "history": np.full((2, n, p), np.nan),  # last-cycle amplitudes of two previous windows
        "envelope": np.full((n, p), np.nan),
        "decaying": np.zeros(p, dtype=bool),
        "repels": np.zeros(p, dtype=bool),  # its settled cycle's Newton orbit does not attract
        "polish_at": np.maximum(np.ceil(POLISH_PERIODS * period_est / window_time), 1.0),
        "polish_last": np.maximum(np.ceil(POLISH_PERIODS * period_est / window_time), 1.0)
        * 2 ** (POLISH_TRIES - 1),
    }
    if start is not None:  # windows run before this start: a resumed point counts on
        state["done"] = np.round(t_first / window_time)
    state.update(_rk4_coefficients(state["a"], state["b"], state["h"], elements.inputs))
    # windows each point should take: the linear rate's e-folds to rtol (near V0, where it
    # vanishes, up to max_periods): what the numpy steps would cost against the kernels
    with np.errstate(divide="ignore"):
        folds = np.log(1.0 / settings.rtol) / (np.abs(point["growth"]) * window_time)
    expected = np.clip(np.ceil(folds), state["min_windows"], state["max_windows"])
    if elements.count:  # a point still running at its last polish is solved there, mostly
        expected = np.minimum(expected, np.maximum(state["polish_last"], state["min_windows"]))
    slow = slow_law_count(elements)
    rough = ROUGH_LAW_WORK if elements.kinked or elements.steep else 1.0
    work = numpy_seconds(steps * float(expected.sum()), steps * float(expected.max()), slow)
    charged = work * rough  # numpy's work: spent on the forecast, then as it runs
    kernels = compiled_kernels(charged, spend=True)
    kernel_laws = None
    ran = 0.0
    window = 0
    while state["id"].size:
        if kernels is not None and kernel_laws is None:  # from the start, or taken over
            kernel_laws = _kernel_laws(kernels, elements, p, state)
        window += 1
        h = state["h"]
        # inf and NaN of diverging points are expected in what follows
        if kernels is not None:  # one compiled pass: steps, last three cycles, envelope
            x, cycles, period, envelope = kernels.window(
                state, {**kernel_laws, "params": state["params"]}, state["x"], h, state["t0"],
                m, steps, threads=threads,
            )  # fmt: skip
        else:
            buf = np.empty((steps + 1, n, state["id"].size))  # contiguous: a view would stride
            buf[0] = state["x"]
            dbuf = np.empty_like(buf)
            with np.errstate(over="ignore", invalid="ignore"):  # a diverging point may overflow
                x = _rk4_steps(state, buf, dbuf, elements)
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                cycles, period = _last_cycles(buf, dbuf, m, state["t0"], h)  # (3, n, P), (P,)
                envelope = np.abs(buf).max(axis=0)
        if kernels is not None:
            verdict, cycle_amp, decaying = kernels.judge(
                cycles, period, envelope, state, settings.rtol
            )
        else:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                verdict, cycle_amp, decaying = _judge(cycles, period, envelope, state, settings)
        run_windows = window if start is None else window + state["done"]
        verdict[(run_windows < state["min_windows"]) & (verdict != _DIVERGED)] = _RUNNING
        t_end = state["t0"] + steps * h
        # a slow approach (near V0): Newton's method on the orbit the transient nears
        due = (verdict == _RUNNING) & (run_windows >= state["polish_at"]) & np.isfinite(period)
        due &= run_windows >= state["min_windows"]
        due &= state["polish_at"] <= state["polish_last"]
        # a mode growing at rest without oscillating moves the cycle's centre too slowly for
        # the windows to see (a cycle may repel along it): such a settled cycle must attract
        state["repels"] &= verdict == _OK  # moving again: its next settling is checked anew
        settling = (verdict == _OK) & (state["drift"] > 0)
        confirm = settling & ~state["repels"]
        per_period = steps // settings.window_periods
        polishing = int((due | confirm).sum()) if elements.count else 0
        if kernels is None and polishing:  # numpy's polish costs ~10x a window's steps
            kernels = compiled_kernels(polish_seconds(polishing, per_period, slow) * rough,
                                       spend=True)  # fmt: skip
            if kernels is not None:
                kernel_laws = _kernel_laws(kernels, elements, p, state)
        if due.any() and elements.count:
            sel = np.flatnonzero(due)
            found, collapsed, amp, orbit_period, _ = _polish(
                state, sel, x, period[sel], cycles[2][:, sel], elements, kernels,
                kernel_laws, m, per_period,
            )  # fmt: skip
            state["polish_at"][sel] *= 2  # the next try, if this one failed
            at_rest = collapsed & (state["growth"][sel] < 0)  # onto a stable equilibrium only
            found &= ~collapsed | at_rest
            verdict[sel[found]] = np.where(at_rest[found], _NO_CYCLE, _OK)
            cycle_amp[:, sel[found]] = amp[:, found]
            period[sel[found]] = orbit_period[found]
        if confirm.any() and elements.count:
            sel = np.flatnonzero(confirm)
            found, collapsed, amp, orbit_period, repelling = _polish(
                state, sel, x, period[sel], cycles[2][:, sel], elements, kernels,
                kernel_laws, m, per_period, settled=True,
            )  # fmt: skip
            found &= ~collapsed
            # Newton's orbit repels: on till the point moves; where Newton did not converge
            # the windows' verdict stands
            state["repels"][sel[repelling]] = True
            cycle_amp[:, sel[found]] = amp[:, found]
            period[sel[found]] = orbit_period[found]
        verdict[settling & state["repels"]] = _RUNNING  # on till it diverges or runs out
        verdict[(run_windows >= state["max_windows"]) & (verdict == _RUNNING)] = _NOT_CONVERGED

        done = verdict != _RUNNING
        ids = state["id"][done]
        status[ids] = verdict[done]
        sim_time[ids] = t_end[done]
        ok = verdict[done] == _OK
        amplitude[ids[ok]] = cycle_amp[:, done].T[ok]
        amplitude[ids[verdict[done] == _NO_CYCLE]] = 0.0
        omega[ids[ok]] = 2 * np.pi / period[done][ok]
        blown = done & (verdict == _DIVERGED)  # where its last window began, to resume there
        if blown.any():
            restart_x[state["id"][blown]] = state["x"][:, blown].T
            restart_t[state["id"][blown]] = state["t0"][blown]
        settled = done & (verdict == _OK)  # on its cycle: where finer steps may resume it
        if settled.any():
            restart_x[state["id"][settled]] = x[:, settled].T
            restart_t[state["id"][settled]] = t_end[settled]

        state.update(
            x=x, t0=t_end, envelope=envelope, decaying=decaying,
            history=np.stack([state["history"][1], cycles[2]]),
        )  # fmt: skip
        if done.any():  # C order again: a masked copy is laid out for the mask's axis
            keep = ~done
            state = {key: np.ascontiguousarray(value[..., keep]) for key, value in state.items()}
        if kernels is None and state["id"].size:
            # a forecast far under (a kinked law's slow approach to its cycle): numpy's steps
            # as run, at the forecast's rates, count on, and the kernels take over where they pay
            ran += numpy_seconds(steps * (state["id"].size + done.sum()), steps, slow) * rough
            if ran > charged:
                kernels = compiled_kernels(ran - charged, spend=True)
                charged = ran
    return {
        "amplitude": amplitude, "omega": omega, "status": status, "simulated_time": sim_time,
        "restart_x": restart_x, "restart_t": restart_t, "size0": size0,
    }  # fmt: skip


#: Periods after which a point still approaching its cycle is solved for it by Newton's
#: method (again after twice as many if that fails, POLISH_TRIES in all): near V0 the
#: approach takes thousands.
POLISH_PERIODS, POLISH_TRIES = 100.0, 3
#: Periods at the last polish: where a slow point's run ends, mostly (the estimates' cap).
LAST_POLISH_PERIODS = POLISH_PERIODS * 2 ** (POLISH_TRIES - 1)
#: Newton's residual on the orbit and its next step, relative to its size (shooting's).
_POLISH_TOL, _POLISH_STEP = 1e-9, 1e-7
#: Newton's iterations at most, each one period of the orbit and its variational equations.
_POLISH_ITERATIONS = 16


def _kernel_laws(kernels, elements: ElementBatch, points: int, state: dict) -> dict:
    """The compiled kernels' view of a group's ``elements`` (of ``points`` points), its
    per-point parameters into ``state`` (those of the points still running)."""
    laws = kernels.law_arrays(elements, points)
    state["params"] = np.ascontiguousarray(laws.pop("params")[..., state["id"]])
    return laws


def _polish(
    state: dict[str, np.ndarray],
    sel: np.ndarray,
    x: np.ndarray,
    period: np.ndarray,
    last_cycle: np.ndarray,
    elements: ElementBatch,
    kernels,
    kernel_laws: dict | None,
    m: int,
    steps_per_period: int,
    settled: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Newton's method on the periodic orbit that points ``sel`` of a window approach, from
    their states ``x`` now (n, P) and the period of their last cycles, with the window's
    steps per period: x(T) = x(0) with x_m(0) = 0 (shooting's equations, in full periods),
    started at the transient's next upward crossing of x_m. Steps are halved where they do
    not reduce the residual (near V0 the cycle attracts so weakly that a full step from a
    transient tens of percent off can overshoot).

    An orbit counts only if Newton converged, it attracts (every nontrivial Floquet
    multiplier inside the unit circle) and the transient's ``last_cycle`` amplitudes (n, k)
    lie nearer to its amplitudes than those of the window before (so it is the cycle the
    transient nears; not asked of points the windows found ``settled``); or if Newton
    collapsed onto the equilibrium while the transient shrinks (the caller checks the
    equilibrium is stable). Returns which did, which of them collapsed, their amplitudes
    (n, k) (half of highest minus lowest on the Hermite interpolant; 0 for the collapsed),
    periods, and which converged on an orbit that does not attract.
    """
    n, k = x.shape[0], sel.size
    a = state["a"][:, :, sel]
    directions = np.transpose(state["b"][:, :, sel], (1, 0, 2))  # (E, n, k)
    part = elements.take(state["id"][sel])
    params = None if kernels is None else state["params"][..., sel]
    shape = state["shape"][:, sel]
    moves = np.isfinite(shape)
    free = np.array([q for q in range(n) if q != m], dtype=int)

    def flow(i: np.ndarray, x0: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, ...]:
        h = t / steps_per_period
        if kernels is not None:
            laws = {**kernel_laws, "params": np.ascontiguousarray(params[..., i])}
            # the window's own RK4, as _variational_flow: steps straddling a kink unsplit
            out = kernels.flow(a[..., i], directions[..., i], elements.inputs, laws, x0, h,
                               steps_per_period, split_kinks=False)  # fmt: skip
        else:
            out = _variational_flow(a[..., i], directions[..., i], part.take(i), x0, h,
                                    steps_per_period)  # fmt: skip
        return (*out, h)

    def newton_step(i: np.ndarray, x0: np.ndarray, t: np.ndarray) -> dict[str, np.ndarray]:
        """The flow from (x0, T) of points i, its residual in x_m units and Newton's step."""
        x_end, phi, f_end, xs, fs, h = flow(i, x0, t)
        residual = x_end - x0
        matrix = np.empty((i.size, n, n))
        matrix[:, :, : n - 1] = np.transpose(phi[:, free] - np.eye(n)[:, free, None], (2, 0, 1))
        matrix[:, :, n - 1] = f_end.T
        ok = np.all(np.isfinite(matrix), axis=(1, 2)) & np.all(np.isfinite(residual), axis=0)
        delta = np.zeros((n, i.size))  # the free states' changes, then T's
        for q in np.flatnonzero(ok):  # a few points: singular ones must not stop the rest
            try:
                delta[:, q] = np.linalg.solve(matrix[q], -residual[:, q])
            except np.linalg.LinAlgError:
                ok[q] = False
        norm = np.where(moves[:, i], np.abs(residual) / shape[:, i], 0.0).max(axis=0)
        return {"x0": x0, "t": t, "phi": phi, "xs": xs, "fs": fs, "h": h, "delta": delta,
                "ok": ok & np.isfinite(norm), "norm": np.where(ok, norm, np.inf),
                "size": np.abs(x0).max(axis=0), "residual": np.abs(residual).max(axis=0)}  # fmt: skip

    every = np.arange(k)
    with np.errstate(all="ignore"):
        # the start: the transient at its first upward crossing of x_m within a period
        _, _, _, xs, _, _ = flow(every, np.ascontiguousarray(x[:, sel]), period)
        xm = xs[:, m]
        up = (xm[:-1] < 0) & (xm[1:] >= 0)
        has = up.any(axis=0)
        j = np.argmax(up, axis=0)
        w = -xm[j, every] / (xm[j + 1, every] - xm[j, every])
        start = (1 - w) * xs[j, :, every].T + w * xs[j + 1, :, every].T
        start[m] = 0.0
        cur = newton_step(every, np.ascontiguousarray(start), period.copy())
        cur["ok"] &= has
        damping = np.ones(k)

        def done() -> np.ndarray:
            # the residual at rounding and the next step too (near V0 a small residual
            # alone has passed orbits of half the amplitude)
            return (
                cur["ok"]
                & (cur["residual"] <= _POLISH_TOL * cur["size"])
                & (np.abs(cur["delta"][:-1]).max(axis=0) <= _POLISH_STEP * cur["size"])
                & (np.abs(cur["delta"][-1]) <= _POLISH_STEP * cur["t"])
            )

        for _ in range(_POLISH_ITERATIONS):
            converged = done()
            i = np.flatnonzero(~converged & cur["ok"] & (damping > 1e-3))
            if i.size == 0:
                break
            step = damping[i] * cur["delta"][:, i]
            x0 = cur["x0"][:, i].copy()
            x0[free] += step[:-1]
            trial = newton_step(i, x0, cur["t"][i] + step[-1])
            better = trial["ok"] & (trial["norm"] < cur["norm"][i])
            for key, value in cur.items():
                value[..., i[better]] = trial[key][..., better]
            damping[i] = np.where(better, np.minimum(1.0, 2.0 * damping[i]), 0.5 * damping[i])
        converged = done()  # the last step's point too
        phi = np.where(np.isfinite(cur["phi"]), cur["phi"], 0.0)
        mu = _own_eigenvalues(phi.transpose(2, 0, 1), MULTIPLIER_ERROR)
        mu[every, np.argmin(np.abs(mu - 1.0), axis=1)] = 0.0  # the trivial multiplier
        attracts = np.abs(mu).max(axis=1) < 1.0
        top, bottom = hermite_extrema(cur["xs"], cur["fs"], cur["h"])
        amplitude = 0.5 * (top.max(axis=0) - bottom.min(axis=0))
        before = state["history"][1][:, sel]  # the last cycle of the window before

        def apart(cycle: np.ndarray) -> np.ndarray:
            return np.where(moves, np.abs(amplitude - cycle) / shape, 0.0).max(axis=0)

        nearing = apart(last_cycle) < apart(before)
        # Newton collapsed onto the equilibrium the transient decays to (slowly, near V0)
        at_rest = (cur["size"] <= 1e-12 * np.abs(x[:, sel]).max(axis=0)) & nearing
        amplitude[:, at_rest] = 0.0
    t = cur["t"]
    # a ``settled`` point's transient is on its cycle already: it nears it no further
    found = converged & attracts & (nearing | settled) & (t > 0)
    found &= np.all(np.isfinite(amplitude), axis=0)
    return found | at_rest, at_rest, amplitude, t, converged & ~attracts & ~at_rest


def _variational_flow(
    a: np.ndarray,
    directions: np.ndarray,
    elements: ElementBatch,
    x0: np.ndarray,
    h: np.ndarray,
    steps: int,
) -> tuple[np.ndarray, ...]:
    """numpy's RK4 for orbits and their variational equations, every point with its own A
    (n, n, P), element directions (E, n, P) and parameters (``elements``): as the compiled
    :func:`~shimmy_cli.solvers.kernels.flow` with ``split_kinks=False`` (steps straddling a
    kink unsplit, as the window's). Returns x(end), Phi(end), x'(end), and the
    samples and slopes of x (steps + 1, n, P)."""
    n, p = x0.shape
    laws = elements.unit_laws()
    inputs = elements.inputs

    def rhs(y: np.ndarray) -> np.ndarray:
        out = np.einsum("ikp,kcp->icp", a, y)
        for j, (unit, slope) in enumerate(laws):
            s = np.tensordot(inputs[j], y, axes=(0, 0))  # (n + 1, P)
            w = np.empty_like(s)
            w[0] = unit(s[0], elements.parameters[j])
            w[1:] = slope(s[0], elements.parameters[j]) * s[1:]
            out += directions[j][:, None, :] * w[None]
        return out

    y = np.zeros((n, n + 1, p))
    y[:, 0], y[:, 1:] = x0, np.eye(n)[:, :, None]
    xs, fs = np.empty((steps + 1, n, p)), np.empty((steps + 1, n, p))
    xs[0] = x0
    for k in range(steps):
        k1 = rhs(y)
        fs[k] = k1[:, 0]
        k2 = rhs(y + 0.5 * h * k1)
        k3 = rhs(y + 0.5 * h * k2)
        k4 = rhs(y + h * k3)
        y = y + (2.0 * (k2 + k3) + k1 + k4) * (h / 6.0)
        xs[k + 1] = y[:, 0]
    fs[steps] = rhs(y)[:, 0]
    return y[:, 0], y[:, 1:], fs[steps], xs, fs


def _rk4_coefficients(
    at: np.ndarray, bt: np.ndarray, h: np.ndarray, inputs: np.ndarray
) -> dict[str, np.ndarray]:
    """Classical RK4 for x' = A x + sum_j b_j g_j(c_j . x), folded into per-point matrices.

    The nonlinearity is one scalar per element and stage, so with H = hA and C_j = h b_j a
    step is x+ = P(H) x + sum_i W_i g(s_i), P = I + H + H^2/2 + H^3/6 + H^4/24, where each
    stage's inputs s_i are fixed rows times x plus earlier g's. One step is then two small
    contractions and a dozen operations on (E, P) arrays instead of four full right-hand
    sides: the batch is dispatch-bound, so fewer numpy calls is what makes it faster.
    Layout: A (n, n, P), b (n, E, P), c (E, n).
    """
    n = bt.shape[0]
    hh = np.moveaxis(at * h, -1, 0)  # H, (P, n, n)
    c = np.moveaxis(bt * h, -1, 0)  # C = h b, (P, n, E)
    eye = np.broadcast_to(np.eye(n), hh.shape)
    h2 = hh @ hh
    h3 = h2 @ hh
    prop = eye + hh + h2 / 2 + h3 / 6 + (h3 @ hh) / 24
    hc, h2c, h3c = hh @ c, h2 @ c, h3 @ c
    w = np.concatenate(
        [(c + hc + h2c / 2 + h3c / 4) / 6, (2 * c + hc + h2c / 2) / 6, (2 * c + hc) / 6, c / 6],
        axis=2,
    )  # (P, n, 4E): weights of g(s_1) ... g(s_4)
    stages = [eye, eye + hh / 2, eye + hh / 2 + h2 / 4, eye + hh + h2 / 2 + h3 / 4]
    rows = np.concatenate([inputs @ s for s in stages], axis=1)  # (P, 4E, n): s_i = rows_i . x
    rows = np.concatenate([rows, np.moveaxis(at, -1, 0)], axis=1)  # and A x, for the slope
    ec, ehc, eh2c = inputs @ c, inputs @ hc, inputs @ h2c  # (P, E, E): c_j . C_l ...
    # weights of g1 in s_2, s_3, s_4; of g2 in s_3, s_4; of g3 in s_4 (6, E, E, P)
    sigma = np.stack([ec / 2, ehc / 4, eh2c / 4, ec / 2, ehc / 2, ec])
    return {
        "step": np.ascontiguousarray(np.moveaxis(np.concatenate([prop, w], axis=2), 0, -1)),
        "rows": np.ascontiguousarray(np.moveaxis(rows, 0, -1)),  # (4E + n, n, P)
        "sigma": np.ascontiguousarray(np.moveaxis(sigma, 1, -1)),
    }


def _law_into(
    laws: list, params: list[dict[str, np.ndarray]], s: np.ndarray, out: np.ndarray
) -> None:
    """g_j(s_j) of every element into ``out`` (E, P); the paper's damper without temporaries."""
    for j, (unit, _) in enumerate(laws):
        if unit is _QUADRATIC:
            np.multiply(s[j], np.abs(s[j]), out=out[j])
        else:
            out[j] = unit(s[j], params[j])


def _rk4_steps(
    coef: dict[str, np.ndarray], buf: np.ndarray, slopes: np.ndarray | None, elements: ElementBatch
) -> np.ndarray:
    """RK4 from ``buf[0]`` over ``len(buf) - 1`` steps, every step's state written to ``buf``
    and x' at it to ``slopes`` (unless None)."""
    step, rows, bt, sigma = coef["step"], coef["rows"], coef["b"], coef["sigma"]
    e = elements.count
    n, p = buf.shape[1:]
    laws = elements.unit_laws()
    params = [
        {k.split(":", 1)[1]: v for k, v in coef.items() if k.startswith(f"law{j}:")}
        for j in range(e)
    ]
    # views made once: at this batch size a step costs its numpy calls, not its arithmetic
    z = np.empty((n + 4 * e, p))  # [x; g(s_1); ...; g(s_4)]
    x, g1, g2, g3, g4 = (z[:n], *(z[n + k * e : n + (k + 1) * e] for k in range(4)))
    q = np.empty((rows.shape[0], p))  # s_1, then s_2..s_4 less the later stages' terms, A x
    s1, rest, s2, later, s3, s4, ax = (
        q[:e], q[e : 4 * e], q[e : 2 * e], q[2 * e : 4 * e], q[2 * e : 3 * e], q[3 * e : 4 * e],
        q[4 * e :],
    )  # fmt: skip
    multiply, einsum = np.multiply, np.einsum
    scratch = np.empty((n, p))
    if e == 1:  # one element: the weights are scalars per point, broadcasting suffices
        first, second, third = sigma[0:3, 0, 0], sigma[3:5, 0, 0], sigma[5, 0, 0]
        b1 = bt[:, 0]
        unit = laws[0][0]
        quadratic = unit is _QUADRATIC
        absolute = np.abs
        p0 = params[0]
        for k in range(buf.shape[0] - 1):
            x[...] = buf[k]
            einsum("rjp,jp->rp", rows, x, out=q)
            if quadratic:
                multiply(s1, absolute(s1), out=g1)
            else:
                g1[0] = unit(s1[0], p0)
            slope = multiply(b1, g1, out=scratch if slopes is None else slopes[k])
            slope += ax  # x' = A x + b g(x_m): RK4's first stage
            rest += first * g1
            if quadratic:
                multiply(s2, absolute(s2), out=g2)
            else:
                g2[0] = unit(s2[0], p0)
            later += second * g2
            if quadratic:
                multiply(s3, absolute(s3), out=g3)
            else:
                g3[0] = unit(s3[0], p0)
            s4 += third * g3
            if quadratic:
                multiply(s4, absolute(s4), out=g4)
            else:
                g4[0] = unit(s4[0], p0)
            einsum("ijp,jp->ip", step, z, out=buf[k + 1])
    else:
        first, second, third = sigma[0:3], sigma[3:5], sigma[5]  # (3, E, E, P) ...
        for k in range(buf.shape[0] - 1):
            x[...] = buf[k]
            einsum("rjp,jp->rp", rows, x, out=q)
            _law_into(laws, params, s1, g1)
            slope = einsum("ijp,jp->ip", bt, g1, out=scratch if slopes is None else slopes[k])
            slope += ax
            rest += einsum("kjlp,lp->kjp", first, g1).reshape(3 * e, p)
            _law_into(laws, params, s2, g2)
            later += einsum("kjlp,lp->kjp", second, g2).reshape(2 * e, p)
            _law_into(laws, params, s3, g3)
            s4 += einsum("jlp,lp->jp", third, g3)
            _law_into(laws, params, s4, g4)
            einsum("ijp,jp->ip", step, z, out=buf[k + 1])
    if slopes is not None:
        slopes[-1] = _rhs(coef["a"], bt, buf[-1], elements.inputs, laws, params)
    return buf[-1].copy()


def _rhs(
    at: np.ndarray,
    bt: np.ndarray,
    y: np.ndarray,
    inputs: np.ndarray,
    laws: list,
    params: list[dict[str, np.ndarray]],
) -> np.ndarray:
    """x' = A x + sum_j b_j g_j(c_j . x) for the whole batch, layout (n, P)."""
    s = inputs @ y
    g = np.empty_like(s)
    _law_into(laws, params, s, g)
    return np.einsum("ijp,jp->ip", at, y) + np.einsum("ijp,jp->ip", bt, g)


def hermite_extrema(y: np.ndarray, dy: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Highest and lowest value of the cubic Hermite interpolant on each step interval.

    ``y``, ``dy`` are samples and slopes (rows = time); the result has one row per interval.
    Only intervals where the slope changes sign hold an interior extremum; the cubic is
    solved there alone (a few per cycle), elsewhere the end values bound the interval.
    """
    y0, y1 = y[:-1], y[1:]
    top, bottom = np.maximum(y0, y1), np.minimum(y0, y1)
    turn = np.nonzero(np.signbit(dy[:-1]) != np.signbit(dy[1:]))
    if turn[0].size == 0:
        return top, bottom
    hh = np.broadcast_to(h, y0.shape)[turn]
    a0, a1 = y0[turn], y1[turn]
    g0, g1 = hh * dy[:-1][turn], hh * dy[1:][turn]
    # p'(s) = qa s^2 + qb s + qc on s in [0, 1]
    qa = 6.0 * (a0 - a1) + 3.0 * (g0 + g1)
    qb = 6.0 * (a1 - a0) - 4.0 * g0 - 2.0 * g1
    qc = g0
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0))
        q = -0.5 * (qb + np.copysign(root, qb))
        s1, s2 = q / qa, qc / q
        s = np.where((s1 >= 0) & (s1 <= 1), s1, s2)
        linear = np.where(np.abs(qb) > 0, -qc / qb, 0.5)
        s = np.clip(np.where(np.isfinite(s) & (s >= 0) & (s <= 1), s, linear), 0.0, 1.0)
    s2_, s3_ = s * s, s * s * s
    value = (2 * s3_ - 3 * s2_ + 1) * a0 + (s3_ - 2 * s2_ + s) * g0
    value += (3 * s2_ - 2 * s3_) * a1 + (s3_ - s2_) * g1
    top[turn] = np.maximum(top[turn], value)
    bottom[turn] = np.minimum(bottom[turn], value)
    return top, bottom


def _last_cycles(
    buf: np.ndarray, dbuf: np.ndarray, m: int, t0: np.ndarray, h: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Amplitudes of the last three whole cycles in a window (3, n, P) and their mean period.

    A cycle runs from one upward zero crossing of x_m to the next; its amplitude per state is
    half of (highest peak - lowest trough) on the cubic Hermite interpolant (error O(h^4),
    far below rtol). Row 0 of ``buf`` is at time t0. NaN where the window holds fewer than
    four crossings. Only the few crossing intervals are refined, and each cycle's extremes
    are one segmented reduction: this runs once per window over every sample of the batch.
    """
    k, n, p = dbuf.shape[0] - 1, buf.shape[1], buf.shape[2]
    xm = buf[:, m, :]
    up = (xm[:-1] < 0) & (xm[1:] >= 0)
    total = up.sum(axis=0)
    rows, cols = np.nonzero(up.T)  # by point, then in time: crossing j of point c
    number = np.arange(rows.size) - np.searchsorted(rows, rows)  # 0-based crossing number
    lo, hi = xm[cols, rows], xm[cols + 1, rows]
    hp = h[rows]
    g0, g1 = hp * dbuf[cols, m, rows], hp * dbuf[cols + 1, m, rows]
    with np.errstate(divide="ignore", invalid="ignore"):
        # the crossing: linear guess, then one Newton step on the cubic Hermite interpolant
        s = -lo / (hi - lo)
        s2, s3 = s * s, s * s * s
        val = (2 * s3 - 3 * s2 + 1) * lo + (s3 - 2 * s2 + s) * g0
        val += (3 * s2 - 2 * s3) * hi + (s3 - s2) * g1
        slope = (6 * s2 - 6 * s) * lo + (3 * s2 - 4 * s + 1) * g0
        slope += (6 * s - 6 * s2) * hi + (3 * s2 - 2 * s) * g1
        s = np.clip(s - val / slope, 0.0, 1.0)
    last = np.full((5, p), -1)  # interval index of the last five crossings, oldest first
    times = np.full((5, p), np.nan)
    slot = number - (total[rows] - 5)
    keep = slot >= 0
    last[slot[keep], rows[keep]] = cols[keep]
    times[slot[keep], rows[keep]] = (t0[rows] + (cols + s) * hp)[keep]
    period = (times[4] - times[1]) / 3.0
    short = total < 4
    amps = np.full((3, n, p), np.nan)
    period[short] = np.nan
    if short.all():
        return amps, period
    # cycle q runs over intervals (c_q, c_q+1], widened by one interval on each side; only
    # the window's tail from the earliest such start is interpolated
    starts = np.clip(last[1:4], 0, k - 1)
    ends = np.clip(last[2:5] + 2, 1, k)
    tail = int(starts[0, ~short].min())
    starts[:, short], ends[:, short] = tail, tail + 1
    starts, ends, k = starts - tail, ends - tail, k - tail
    top, bottom = hermite_extrema(buf[tail:], dbuf[tail:], h)  # one row per step interval
    flat_top = np.moveaxis(top, 0, -1).reshape(n, p * k)
    flat_bottom = np.moveaxis(bottom, 0, -1).reshape(n, p * k)
    flat_top = np.concatenate([flat_top, flat_top[:, :1]], axis=1)  # room for the last end
    flat_bottom = np.concatenate([flat_bottom, flat_bottom[:, :1]], axis=1)
    offset = np.arange(p) * k
    for i in range(3):
        bounds = np.stack([offset + starts[i], offset + ends[i]], axis=1).ravel()
        high = np.maximum.reduceat(flat_top, bounds, axis=1)[:, ::2]
        low = np.minimum.reduceat(flat_bottom, bounds, axis=1)[:, ::2]
        amps[i] = 0.5 * (high - low)
    amps[:, :, short] = np.nan
    return amps, period


def _judge(
    cycles: np.ndarray,
    period: np.ndarray,
    envelope: np.ndarray,
    state: dict[str, np.ndarray],
    settings: TimeDomainSettings,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Status of every active point after a window, its cycle amplitude, and the decay flag.

    Amplitudes are compared in x_m units (divided by the mode shape), over the states the
    mode moves. The drift per window D and its ratio R = D_w / D_{w-1} (the contraction
    towards the cycle) are measured where D stands clear of the measurement noise (estimated
    from the second difference of the window's three cycles); elsewhere R is bounded by the
    contraction the amplitude equation predicts near V0, exp(-|growth| t) (Eq. 19 linearized
    about the cycle), and only where D is within the noise: a drift clear of it must have its
    ratio measured (a window before, 0 < R < 1). Settled when the remaining change
    (|D| + noise) R / (1 - R), the Aitken extrapolation of the approach, is below ``rtol``;
    the amplitude is reported extrapolated where R was measured. Decaying to rest: the
    linear system is stable and two windows in a row shrink the cycle amplitude (or, without
    oscillation, the envelope) at the linear rate.
    """
    shape, growth = state["shape"], state["growth"]
    moves = np.isfinite(shape)
    a0, a1, a2 = cycles
    older, previous = state["history"]
    w_time = state["window_time"]

    def norm(v: np.ndarray) -> np.ndarray:
        return np.where(moves, np.abs(v) / shape, 0.0)

    size = norm(a2).max(axis=0)
    noise = np.maximum(norm(a2 - 2.0 * a1 + a0), 1e-12 * size)
    drift, drift_before = norm(a2 - previous), norm(previous - older)
    ratio = (a2 - previous) / (previous - older)
    clear = drift > 10 * noise
    measured = clear & (drift_before > 10 * noise) & (ratio > 0) & (ratio < 1)
    predicted = np.exp(-np.abs(growth) * w_time)[None, :]
    contraction = np.where(measured, ratio, predicted)
    remaining = (drift + 3 * noise) * contraction / (1 - contraction) + noise
    # a drift clear of the noise whose ratio is not measured (no window before it, or it
    # grows or turns) is not settled: the rest state's rate says nothing of the cycle's
    remaining = np.where(clear & ~measured, np.inf, remaining)
    checked = np.where(moves, remaining, 0.0)
    settled = np.all(checked <= settings.rtol * size, axis=0) & np.all(np.isfinite(checked), axis=0)
    settled &= np.isfinite(period) & (size > 1e-9 * state["size0"])
    cycle_amp = np.where(
        measured, a2 + (a2 - previous) * contraction / (1 - contraction), (a0 + a1 + a2) / 3
    )

    # decay to rest at the linear rate: per cycle where it oscillates, else by the envelope
    rate_cycle = np.log(a2 / a1) / (growth * period)
    rate_window = np.log(envelope / state["envelope"]) / (growth * w_time)
    rate = np.where(np.isfinite(period), rate_cycle, rate_window)
    decaying = (growth < 0) & np.all(~moves | (np.abs(rate - 1) <= 0.02), axis=0)
    at_rest = norm(envelope).max(axis=0) <= 1e-12 * state["size0"]

    verdict = np.full(size.shape, _RUNNING)
    verdict[settled] = _OK
    verdict[(decaying & state["decaying"]) | at_rest] = _NO_CYCLE
    extent = np.where(moves, np.abs(envelope) / shape, 0.0).max(axis=0)
    blown = ~np.all(np.isfinite(envelope), axis=0) | (extent > state["limit"])
    verdict[blown] = _DIVERGED
    return verdict, cycle_amp, decaying
