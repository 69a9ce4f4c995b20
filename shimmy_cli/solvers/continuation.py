"""Branches of symmetric periodic orbits by pseudo-arclength continuation in V.

An orbit is the zero of the shooting residual of :mod:`shimmy_cli.solvers.shooting`,
``G(x0, T, V) = phi_{T/2}(x0; V) + x0`` with x_m(0) = 0: n equations in the n + 1 unknowns
u = (the other states of x0, T, V). Its solutions form curves; each is followed by
pseudo-arclength continuation (Keller): from a point u with unit tangent t (the null vector
of dG/du), predict u + ds t, then correct by Newton's method on ``[G(u); t . (u - u_pred)]``,
in scaled variables so that states, period and velocity weigh alike. The step adapts to the
Newton iterations. A branch passes through its folds, where V turns, with no special care.

Along the branch the eigenvalues kappa of the symmetric half-period map ``-Phi`` give the
Floquet multipliers mu = kappa^2 (one kappa is the trivial +1). Special points, where a
nontrivial kappa crosses the unit circle, are detected by a sign change of a test function
and located by the secant method along the chord between the two branch points that
bracket them, each evaluation the branch point on the plane normal to the chord there:

- LP, fold of cycles: the tangent's V component changes sign (kappa through +1);
- BP, symmetry breaking: a real kappa through -1 (mu through +1 in the antisymmetric
  subspace; the asymmetric orbits that branch off are not followed);
- PD, period doubling: kappa through +-i (mu through -1);
- NS, torus: a complex pair of kappa crosses the unit circle elsewhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from shimmy_cli.errors import SolverError
from shimmy_cli.models.batch import ElementBatch
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.linear import neutral_mode_count, spectra
from shimmy_cli.solvers.shooting import (
    OnePointPlan,
    ShootingSettings,
    _flow,
    _half_period_steps,
    _shared_laws,
    flow_seconds,
)
from shimmy_cli.solvers.time_domain import compiled_kernels, hermite_extrema

__all__ = [
    "START_FAILED",
    "Branch",
    "ContinuationSettings",
    "SpecialPoint",
    "continue_orbits",
    "prepare_kernels",
]


@dataclass(frozen=True)
class ContinuationSettings:
    """Settings of the continuation.

    Attributes
    ----------
    initial_step, min_step, max_step : float
        Arclength steps in scaled variables (states by the start's amplitude, T by its
        period, V by the V range).
    max_points : int
        Points of one branch at most.
    amplitude_bound : float
        Stop when the phase state's amplitude exceeds this many times the start's.
    tol : float or None
        Newton's residual, relative to the orbit's size; None: the shooting method's.
    locate_tol : float
        Special points are located to this relative change in V.
    stop_at_fold : bool
        End the branch at its first fold (status ``fold``): all a fold curve needs.
    """

    initial_step: float = 0.02
    min_step: float = 1e-6
    max_step: float = 0.5
    max_points: int = 400
    amplitude_bound: float = 1e4
    tol: float | None = None
    locate_tol: float = 1e-9
    stop_at_fold: bool = False


@dataclass(frozen=True)
class SpecialPoint:
    """A located special point: its label (LP, BP, PD, NS), where, and the orbit there;
    ``located`` False for a fold bracketed by two branch points but not located (its V,
    period and amplitudes then interpolated between them), with ``reason``."""

    label: str
    V: float
    period: float
    amplitude: np.ndarray
    index: int  # the branch point after which it lies
    located: bool = True
    reason: str | None = None


@dataclass
class Branch:
    """One continued branch: per point V, period, x(0), amplitudes, multipliers, stability.

    ``status`` says why it ended (``range``, ``amplitude``, ``hopf``, ``max_points``, or
    ``not_converged`` with ``reason``)."""

    V: list[float] = field(default_factory=list)
    period: list[float] = field(default_factory=list)
    x0: list[np.ndarray] = field(default_factory=list)
    amplitude: list[np.ndarray] = field(default_factory=list)
    kappa: list[np.ndarray] = field(default_factory=list)
    special: list[SpecialPoint] = field(default_factory=list)
    status: str = "max_points"
    reason: str | None = None

    @property
    def floquet_max(self) -> np.ndarray:
        """Largest modulus of the nontrivial Floquet multipliers mu = kappa^2 per point."""
        return np.array([_nontrivial(k).__abs__().max(initial=0.0) ** 2 for k in self.kappa])

    @property
    def stable(self) -> np.ndarray:
        return self.floquet_max < 1.0


def _nontrivial(kappa: np.ndarray) -> np.ndarray:
    """kappa without the trivial +1 (the one nearest it)."""
    i = int(np.argmin(np.abs(kappa - 1.0)))
    return np.delete(kappa, i)


class _Orbits:
    """The shooting residual of one model, for one point at a time, in scaled unknowns."""

    def __init__(self, model: ShimmyModel, shooting: ShootingSettings, refinement: int = 1) -> None:
        self.model = model
        self.shooting = shooting
        self.refinement = refinement  # times the sweep's shooting steps
        self.n, self.m = model.n_states, model.phase_state
        self.a0 = -model.mass_inverse @ model.stiffness
        self.a1 = -model.mass_inverse @ model.stiffness_velocity
        self.elements = ElementBatch.from_model(model, 1)
        self._elements2 = self.elements.take(np.array([0, 0]))  # the flow's two points
        self.free = [k for k in range(self.n) if k != self.m]
        self._plan: OnePointPlan | None = None  # the step plan (its free coordinates counted)
        self._amplitude: np.ndarray | None = None  # the last flow's max |x|: the orbit's size
        self._kernel_laws: dict = {}
        self.plan: int | None = None  # the step plan of the last corrected point
        self._finer: _Orbits | None = None
        self._kernel_model: tuple | None = None

    def compiled(self, steps: int) -> tuple | None:
        """The compiled kernels and this model's arrays for their corrector
        (:func:`~shimmy_cli.solvers.kernels.arclength_newton`), where the flows of ``steps``
        steps take them (as shooting's flow decides) and no law has a kink, else None."""
        if self.elements.kinked:
            return None
        kernels = compiled_kernels(flow_seconds(self.elements, self.n, 2, steps))
        if kernels is None:
            return None
        if self._kernel_model is None:  # the flow's two points: V and V + dv, as in flow()
            laws = _shared_laws(kernels, self.elements, 2, self._kernel_laws)
            self._kernel_model = (
                np.ascontiguousarray(self.a0), np.ascontiguousarray(self.a1), laws["directions"],
                np.ascontiguousarray(self.elements.inputs, dtype=float), laws["codes"],
                laws["params"], laws["ops"], laws["consts"], laws["dops"], laws["dconsts"],
                np.array(self.free, dtype=np.int64),
            )  # fmt: skip
        return kernels, self._kernel_model

    def finer(self) -> _Orbits:
        """The same orbits on LOCATE_REFINEMENT times the steps, starting from this one's
        step plan and last orbit: where special points are located (RK4's own damping of
        the crossing mode moved NS and PD points 1.2-1.7e-5 at 64 steps a period)."""
        if self._finer is None:
            self._finer = _Orbits(self.model, self.shooting, self.refinement * LOCATE_REFINEMENT)
        self._finer.plan = None if self.plan is None else self.plan * LOCATE_REFINEMENT
        self._finer._amplitude = self._amplitude
        return self._finer

    def unpack(self, u: np.ndarray) -> tuple[np.ndarray, float, float]:
        x0 = np.zeros(self.n)
        x0[self.free] = u[: self.n - 1]
        return x0, float(u[-2]), float(u[-1])

    @staticmethod
    def size(u: np.ndarray) -> float:
        """max |x(0)| of u: of its free coordinates (the phase state's is 0); NaN if one is,
        as numpy's max (in Python floats: three a point cost numpy more to enter)."""
        size = 0.0
        for value in u[:-2].tolist():
            if value != value:
                return math.nan
            size = max(size, abs(value))
        return size

    def steps(self, u: np.ndarray) -> int:
        """RK4 steps over half a period at u: the sweep's shooting takes the same there,
        and along a large orbit (the last flow's) what a law's slope needs."""
        t, v = float(u[-2]), float(u[-1])
        if self._plan is None:
            neutral = neutral_mode_count(self.model, np.array([v]))
            self._plan = OnePointPlan(self.model, self.shooting, self.elements, neutral)
        return self._plan.half_period_steps(v, t, self._amplitude) * self.refinement

    def flow(self, u: np.ndarray, dv: float, steps: int | None = None) -> tuple[np.ndarray, ...]:
        """G(u), dG/du (n x (n + 1)), -Phi and the orbit's samples, at u and V + dv for dG/dV
        (one batched flow of two points: the same steps at both). ``steps`` held fixed during
        a correction: the step plan changes in jumps with V, and Newton must not see them."""
        x0, t, v = self.unpack(u)
        steps = self.steps(u) if steps is None else steps
        x = np.stack([x0, x0], axis=1)
        vel = np.array([v, v + dv])
        h = np.full(2, 0.5 * t / steps)
        with np.errstate(over="ignore", invalid="ignore"):
            x_end, phi, f_end, xs, fs = _flow(
                self.a0, self.a1, vel, self._elements2, x, h, steps, self._kernel_laws
            )
        g = x_end[:, 0] + x0
        self._amplitude = np.abs(xs[:, :, 0]).max(axis=0)  # half an orbit: max |x| per state
        jac = np.empty((self.n, self.n + 1))
        jac[:, : self.n - 1] = (phi[:, :, 0] + np.eye(self.n))[:, self.free]
        jac[:, -2] = 0.5 * f_end[:, 0]
        jac[:, -1] = (x_end[:, 1] - x_end[:, 0]) / dv
        return g, jac, -phi[:, :, 0], xs[:, :, 0], fs[:, :, 0], h[0]


#: Flows of the shooting residual one branch takes (the paper's: 220 for 47 points).
FLOWS_PER_BRANCH = 250


def prepare_kernels(
    model: ShimmyModel, velocity: float, period: float, branches: int,
    shooting: ShootingSettings | None = None,
) -> None:  # fmt: skip
    """Load the compiled kernels now if ``branches`` branches of orbits of period T near V
    would take numpy's flow longer than loading them costs: each of a branch's flows is too
    small to decide alone. (A Hopf point's branch is best costed at 2 V0, away from the
    fine steps at V0.)"""
    shooting = shooting or ShootingSettings()
    steps = int(_half_period_steps(model, np.array([velocity]), np.array([period]), shooting)[0])
    elements = ElementBatch.from_model(model, 1)
    compiled_kernels(branches * FLOWS_PER_BRANCH * flow_seconds(elements, model.n_states, 2, steps))


def _amplitude(xs: np.ndarray, fs: np.ndarray, h: float) -> np.ndarray:
    """max |x| per state over the orbit's samples (K + 1, n) and their Hermite cubics."""
    kernels = compiled_kernels(0.0)  # where loaded already
    if kernels is not None:
        return kernels.orbit_amplitude(np.ascontiguousarray(xs), np.ascontiguousarray(fs), h)
    top, bottom = hermite_extrema(xs[:, :, None], fs[:, :, None], np.array([h]))
    return np.abs(np.maximum(top.max(axis=0), -bottom.min(axis=0)))[:, 0]


def continue_orbits(
    model: ShimmyModel,
    x0: np.ndarray,
    period: float,
    velocity: float,
    velocity_range: tuple[float, float],
    direction: float,
    settings: ContinuationSettings | None = None,
    shooting: ShootingSettings | None = None,
) -> Branch:
    """Follow the branch of symmetric orbits through a converged (or nearly) orbit.

    Parameters
    ----------
    model : ShimmyModel
    x0 : (n,) array
        x(0) of the orbit, x_m(0) = 0.
    period, velocity : float
        Its T and V.
    velocity_range : (float, float)
        Stop when V leaves it.
    direction : float
        +1 or -1: the sign of the first step's change in the phase state's amplitude
        (+1 follows the branch away from a Hopf point).
    settings, shooting : optional

    Returns
    -------
    Branch
    """
    settings = settings or ContinuationSettings()
    shooting = shooting or ShootingSettings()
    if settings.tol is None:  # the sweep's shooting tolerance: the same orbits, to it
        settings = replace(settings, tol=shooting.tol)
    orb = _Orbits(model, shooting)
    n = orb.n
    u = np.concatenate([np.asarray(x0, dtype=float)[orb.free], [period, velocity]])
    lo, hi = velocity_range
    x_scale = max(float(np.abs(x0).max()), 1e-300)
    scale = np.concatenate([np.full(n - 1, x_scale), [period, max(hi - lo, 1e-12)]])
    dv = _velocity_step(velocity)
    branch = Branch()

    # the start, corrected at its V: to an orbit of about its size (x0 = 0 solves G too)
    u, ok, out = _correct_fixed_v(orb, u, dv, settings, x_scale)
    if not (ok and _of_about(x_scale, orb.size(u))):
        branch.status, branch.reason = "not_converged", START_FAILED
        return branch
    tangent = _tangent(out[1], scale, None)
    amp0 = _amplitude(out[3], out[4], out[5])
    if not amp0[orb.m] > 1e-8 * amp0.max():  # x_m = 0 all along: the section fixes no phase
        branch.status = "not_converged"
        branch.reason = (
            f"the orbit leaves the phase state {model.states[orb.m]} at rest: shooting's "
            "section through it fixes no phase"
        )
        return branch
    # orient: the phase state's amplitude grows along +direction
    probe = u + 1e-3 * scale * tangent
    _, _, trial = _correct_fixed_v(orb, probe, dv, settings, x_scale, iterations=3)
    grow = _amplitude(trial[3], trial[4], trial[5])[orb.m] - amp0[orb.m]
    if np.sign(grow) != np.sign(direction):
        tangent = -tangent
    _record(branch, orb, u, out)
    counts = (None, _outside(branch.kappa[-1]))  # of the last two points' multipliers
    step = settings.initial_step
    base = peak = amp0[orb.m]
    before = None  # the point before u: Newton starts on the parabola through it
    while len(branch.V) < settings.max_points:
        held = orb.plan  # the last branch point's: a rejected trial must not change it
        # halving from the parabola's start, then (where that failed even at the smallest
        # step) from the tangent line's, as before the parabola: no branch ends sooner
        corrected, tried = None, step
        for bent in (True, False) if before is not None else (False,):
            step = tried
            while corrected is None and step >= settings.min_step:
                pred = u + step * scale * tangent
                dv = _velocity_step(pred[-1])
                orb.plan = held
                start = _start(before, u, tangent, scale, step) if bent else None
                new, ok, out_new, iters = _correct_arclength(
                    orb, pred, tangent, scale, dv, settings, start=start
                )
                # x0 = 0 solves G at every (T, V): a step must not jump onto the equilibrium
                # (nor so far that the orbit's size changes threefold)
                if ok and _of_about(orb.size(u), orb.size(new)):
                    corrected = (new, out_new, iters)
                else:
                    step *= 0.5
            if corrected is not None:
                break
        if corrected is None:
            mu = float(np.abs(_nontrivial(branch.kappa[-1])).max(initial=0.0)) ** 2
            branch.status = "not_converged"
            branch.reason = (
                f"Newton's corrector failed past V = {u[-1]:.6g} even at the smallest step "
                f"(the largest Floquet multiplier there is {mu:.3g})"
            )
            break
        new, out_new, iters = corrected
        # states weigh by the orbit's own size as it grows or shrinks
        size = max(orb.size(new), 1e-3 * x_scale)
        old_scale, scale = scale, scale.copy()
        scale[: n - 1] = size
        new_tangent = _tangent(out_new[1], scale, tangent * old_scale / scale)
        if not lo <= new[-1] <= hi:  # past the end of the range: the branch ends before it
            branch.status = "range"
            break
        before = u
        previous = (u, tangent, out)
        u, tangent, out = new, new_tangent, out_new
        _record(branch, orb, u, out)
        counts = (counts[1], _outside(branch.kappa[-1]))
        _detect(branch, orb, previous, (u, tangent, out), counts, scale, dv, settings)
        if settings.stop_at_fold and any(s.label == "LP" for s in branch.special):
            branch.status = "fold"
            break
        step = min(settings.max_step, step * (1.5 if iters <= 5 else 0.6 if iters > 9 else 1.0))
        amp = branch.amplitude[-1][orb.m]
        if amp > settings.amplitude_bound * max(base, 1e-300):
            branch.status = "amplitude"
            break
        peak = max(peak, amp)
        if amp < 1e-2 * peak and amp < branch.amplitude[-2][orb.m]:
            branch.status = "hopf"  # the orbit shrinks back onto the equilibrium
            break
    return branch


def _of_about(size: float, other: float) -> bool:
    """Whether an orbit of size ``other`` is within a factor 3 of ``size`` (not NaN)."""
    return size / 3 <= other <= 3 * size


def _start(
    before: np.ndarray, u: np.ndarray, tangent: np.ndarray, scale: np.ndarray, step: float
) -> np.ndarray:
    """Newton's start for the step from u: the parabola through u along its tangent t and
    through the point ``before`` (at arclength -h along t, h = -t . (before - u) / scale),
    at ``step``, moved onto the corrector's plane t . (start - pred) / scale = 0 (Newton's
    first iteration would do that anyway); the tangent line's point where h is not > 0."""
    pred = u + step * scale * tangent
    back = (before - u) / scale
    h = -float(tangent @ back)
    if not h > 0:
        return pred
    off = (step / h) ** 2 * (back + h * tangent)
    return pred + scale * (off - tangent * (tangent @ off))


#: A branch's reason where Newton did not converge at its start (a better start may).
START_FAILED = "Newton failed at the start"


def _velocity_step(v: float) -> float:
    """dV of the forward difference dG/dV at V: relative to V itself (a branch from a Hopf
    point at 6,178 in/s folds near 17 in/s, where that point's dV was 36 ppm of V)."""
    return 1e-7 * max(abs(v), 1.0)


def _record(branch: Branch, orb: _Orbits, u: np.ndarray, out: tuple) -> None:
    x0, t, v = orb.unpack(u)
    branch.V.append(v)
    branch.period.append(t)
    branch.x0.append(x0)
    branch.amplitude.append(_amplitude(out[3], out[4], out[5]))
    branch.kappa.append(spectra(out[2]))


def _tangent(jac: np.ndarray, scale: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """Unit null vector of dG/du in scaled variables, oriented along ``previous``: from the
    bordered system [dG/du; previous] t = e_last (Keller's), else the last singular vector."""
    kernels = compiled_kernels(0.0) if previous is not None else None  # where loaded already
    if kernels is not None:
        t, ok = kernels.bordered_tangent(jac, scale, previous)
        if ok:
            return t
    scaled = jac * scale[None, :]
    if previous is not None:
        rhs = np.zeros(scale.size)
        rhs[-1] = 1.0
        with np.errstate(all="ignore"):
            try:
                t = np.linalg.solve(np.vstack([scaled, previous]), rhs)
            except np.linalg.LinAlgError:
                t = np.full(scale.size, np.nan)
            norm = np.linalg.norm(t)
            # a nearly singular border (dG/du of rank below n) gives no null vector: the SVD
            null = np.abs(scaled @ t).max() <= 1e-8 * np.abs(scaled).max() * norm
        if np.isfinite(norm) and norm > 0 and t @ previous > 0 and null:
            return t / norm
    _, _, vh = np.linalg.svd(scaled)
    t = vh[-1]
    if previous is not None and t @ previous < 0:
        t = -t
    return t


def _correct_fixed_v(
    orb: _Orbits, u: np.ndarray, dv: float, settings: ContinuationSettings, x_scale: float,
    iterations: int = 30, steps: int | None = None,
) -> tuple[np.ndarray, bool, tuple]:  # fmt: skip
    """Newton on G at fixed V (the start of a branch), with the step plan of u (or
    ``steps``, already known)."""
    u = u.copy()
    steps = orb.steps(u) if steps is None else steps
    orb.plan = steps
    out = orb.flow(u, dv, steps)
    for _ in range(iterations):
        g, jac = out[0], out[1]
        if np.abs(g).max() <= settings.tol * x_scale:
            return u, True, out
        try:
            delta = np.linalg.lstsq(jac[:, :-1], -g, rcond=None)[0]
        except np.linalg.LinAlgError:
            break
        u[:-1] += delta
        out = orb.flow(u, dv, steps)
        if not np.all(np.isfinite(out[0])):
            break
    return u, bool(np.abs(out[0]).max() <= settings.tol * x_scale), out


def _correct_arclength(
    orb: _Orbits, pred: np.ndarray, tangent: np.ndarray, scale: np.ndarray, dv: float,
    settings: ContinuationSettings, iterations: int = 10, start: np.ndarray | None = None,
) -> tuple[np.ndarray, bool, tuple, int]:  # fmt: skip
    """Newton on [G(u); t . (u - pred) / scale] = 0 from ``start`` (default ``pred``), the
    step plan of the last corrected point held (the plan changes in jumps with V and
    amplitude, and Newton must not see them); if the new point's own plan differs, it is
    corrected again at its V with that one (so that every point is the orbit the sweep's
    shooting finds at its V)."""
    used = orb.steps(pred) if orb.plan is None else orb.plan
    u, ok, out, iters = _arclength_newton(
        orb, pred, tangent, scale, dv, settings, iterations, used, start
    )
    if ok:
        own = orb.steps(u)
        if own != used:
            u, ok, out = _correct_fixed_v(orb, u, dv, settings, max(scale[0], 1e-300), steps=own)
        orb.plan = own
    return u, ok, out, iters


#: The largest residual accepted when Newton's steps have reached rounding (relative).
_FLOOR_TOL = 1e-6


def _arclength_newton(
    orb: _Orbits, pred: np.ndarray, tangent: np.ndarray, scale: np.ndarray, dv: float,
    settings: ContinuationSettings, iterations: int, steps: int, start: np.ndarray | None = None,
) -> tuple[np.ndarray, bool, tuple, int]:  # fmt: skip
    start = pred if start is None else start
    compiled = orb.compiled(steps)
    if compiled is not None:  # the same iterations, compiled
        kernels, model = compiled
        u, ok, it, g, jac, phi, xs, fs, h = kernels.arclength_newton(
            model,
            pred,
            start,
            tangent,
            scale,
            dv,
            settings.tol,
            _FLOOR_TOL,
            iterations,
            steps,
            kernels.compiled_sizes(orb.n),
        )
        orb._amplitude = np.abs(xs).max(axis=0)
        return u, bool(ok), (g, jac, -phi, xs, fs, h), int(it)
    u = start.copy()
    size = scale[0]
    last_step = np.inf
    for it in range(1, iterations + 1):
        out = orb.flow(u, dv, steps)
        g, jac = out[0], out[1]
        if not np.all(np.isfinite(g)) or not np.all(np.isfinite(jac)):
            return u, False, out, it
        residual = np.abs(g).max() / max(orb.size(u), 1e-3 * size)
        if it > 1 and residual <= settings.tol:
            return u, True, out, it
        # an unstable orbit amplifies rounding by its largest multiplier: once Newton's steps
        # are at rounding, the residual is as small as this orbit allows
        if it > 1 and last_step <= 1e-11 and residual <= _FLOOR_TOL:
            return u, True, out, it
        full = np.vstack([jac, tangent / scale])
        rhs = -np.concatenate([g, [tangent @ ((u - pred) / scale)]])
        try:
            delta = np.linalg.solve(full, rhs)
        except np.linalg.LinAlgError:
            return u, False, out, it
        u = u + delta
        last_step = float(np.abs(delta / scale).max())
        if u[-2] <= 0:
            return u, False, out, it
    out = orb.flow(u, dv, steps)
    ok = np.abs(out[0]).max() <= settings.tol * max(orb.size(u), 1e-3 * size)
    return u, bool(ok), out, iterations


# --------------------------------------------------------------------------- special points


#: A multiplier is real where its imaginary part is below this fraction of its modulus.
_REAL = 1e-7


def _outside(kappa: np.ndarray) -> dict[str, int]:
    """How many nontrivial kappa lie outside the unit circle: real negative, complex (in
    Python numbers: a point's few multipliers cost numpy more to enter than to count). The
    kappa are finite (eigenvalues of a finite -Phi): NaN would sort unlike np.argmin's."""
    k = kappa.tolist()
    del k[min(range(len(k)), key=lambda i: abs(k[i] - 1.0))]  # as _nontrivial
    counts = {"BP": 0, "NS": 0}
    for z in k:
        if abs(z) > 1.0:
            if abs(z.imag) > _REAL * max(abs(z), 1e-300):
                counts["NS"] += 1
            elif z.real < 0:
                counts["BP"] += 1
    return counts


def _test(kappa: np.ndarray, label: str) -> float:
    """A function of the multipliers that changes sign at the label's crossing: the real
    negative kappa nearest -1 (BP), the complex kappa nearest the unit circle (NS, PD)."""
    k = _nontrivial(kappa)
    real = np.abs(k.imag) <= _REAL * np.maximum(np.abs(k), 1e-300)
    pick = k[real & (k.real < 0)].real if label == "BP" else k[~real]
    if pick.size == 0:
        return np.nan
    if label == "BP":
        return float(pick[np.argmin(np.abs(pick + 1.0))] + 1.0)
    mags = np.abs(pick)
    return float(mags[np.argmin(np.abs(mags - 1.0))] - 1.0)


def _detect(
    branch: Branch, orb: _Orbits, before: tuple, after: tuple, counts: tuple[dict, dict],
    scale: np.ndarray, dv: float, settings: ContinuationSettings,
) -> None:  # fmt: skip
    """Locate each special point between two consecutive branch points: LP where the
    tangent's V component changes sign, BP and NS where the count of multipliers outside the
    unit circle changes (``counts``: :func:`_outside` of both points; a pair of complex
    ones crossing at +-i is a PD of the full orbit)."""
    (u0, t0, _), (u1, t1, _) = before, after
    labels = []
    if np.sign(t0[-1]) != np.sign(t1[-1]) and t0[-1] != 0:
        labels.append("LP")
    c0, c1 = counts  # of the eigenvalues of -Phi
    labels += [k for k in c0 if c0[k] != c1[k]]
    held = orb.plan  # the branch's last point's, whatever the locating corrects
    for label in labels:
        point = _locate(orb, label, u0, t0, u1, scale, dv, settings)
        orb.plan = held
        why = None
        if point is not None:  # again on finer steps, from where the coarse one lies
            s = point[-1]
            fine = _locate(orb.finer(), label, u0, t0, u1, scale, dv, settings,
                           (s, s + 1e-3 * float(np.linalg.norm((u1 - u0) / scale))))  # fmt: skip
            if fine is None:  # the branch's own steps' point: RK4's damping may move it
                why = (
                    f"located on the branch's own steps only: on {LOCATE_REFINEMENT}x finer "
                    "ones the corrector failed"
                )
            else:
                point = fine
        elif label == "LP":  # V turned between the two points: say so, though not located
            branch.special.append(_bracketed_fold(branch, t0[-1], t1[-1]))
            continue
        if point is not None:
            v, period, amplitude, kappa, _ = point
            name = label
            if label == "NS":  # kappa = +-i: mu = kappa^2 = -1, a period doubling
                k = _nontrivial(kappa)
                k = k[np.abs(k.imag) > _REAL * np.abs(k)]
                near = k[np.argmin(np.abs(np.abs(k) - 1.0))] if k.size else 0j
                if abs(abs(np.angle(near)) - np.pi / 2) < 1e-3:
                    name = "PD"
            branch.special.append(
                SpecialPoint(name, v, period, amplitude, len(branch.V) - 2, reason=why)
            )


def _bracketed_fold(branch: Branch, turn0: float, turn1: float) -> SpecialPoint:
    """A fold between the branch's last two points that locating missed: where the
    tangent's V component (``turn0``, ``turn1`` there) crosses 0 if it were linear."""
    f = turn0 / (turn0 - turn1)
    v0, v1 = branch.V[-2], branch.V[-1]
    mid = lambda a, b: a + f * (b - a)  # noqa: E731
    return SpecialPoint(
        "LP", mid(v0, v1), mid(branch.period[-2], branch.period[-1]),
        mid(np.asarray(branch.amplitude[-2]), np.asarray(branch.amplitude[-1])),
        len(branch.V) - 2, located=False,
        reason=f"a fold between V = {min(v0, v1):.8g} and {max(v0, v1):.8g} (V turns there), "
        "not located: the corrector failed between them; V and amplitudes interpolated",
    )  # fmt: skip


def _locate(
    orb: _Orbits, label: str, u0: np.ndarray, t0: np.ndarray, u1: np.ndarray,
    scale: np.ndarray, dv: float, settings: ContinuationSettings,
    start: tuple[float, float] | None = None,
) -> tuple[float, float, np.ndarray, np.ndarray, float] | None:  # fmt: skip
    """The zero of the label's test function between u0 and u1, by the secant method on the
    distance s from u0 along the chord to u1 (each evaluation the branch point on the plane
    normal to the chord there), from the distances ``start`` (default: u0 and u1). Returns
    V, T, the amplitudes, kappa and s. Along the chord, not u0's tangent: where a fold turns
    the branch sharply in the scaled variables, planes normal to the tangent past the turn
    miss the branch, and the fold went unlocated (state units 1e4 apart)."""
    chord = (u1 - u0) / scale
    s1 = float(np.linalg.norm(chord))
    chord = chord / s1 if s1 > 0 else t0

    def at(s: float) -> tuple[float, np.ndarray, tuple]:
        pred = u0 + s * scale * chord
        u, ok, out, _ = _correct_arclength(orb, pred, chord, scale, dv, settings)
        if not ok:
            raise SolverError("corrector failed while locating a special point")
        value = (
            _tangent(out[1], scale, chord)[-1] if label == "LP" else _test(spectra(out[2]), label)
        )
        if not np.isfinite(value):
            raise SolverError("the crossing multiplier is not there")
        return value, u, out

    try:
        a, b = (0.0, s1) if start is None else start
        fa, ua, _ = at(a)
        fb, ub, outb = at(b)
        for _ in range(60):
            if fb == fa:
                break
            c = b - fb * (b - a) / (fb - fa)
            reach = abs(b - a) if start is None else max(abs(b - a), s1)
            if not (min(a, b) - reach <= c <= max(a, b) + reach):
                c = 0.5 * (a + b)  # the secant left the bracket: bisect
            fc, uc, outc = at(c)
            a, fa, ua = b, fb, ub
            b, fb, ub, outb = c, fc, uc, outc
            if abs(ub[-1] - ua[-1]) <= settings.locate_tol * max(abs(ub[-1]), 1.0):
                break
    except SolverError:
        return None
    if label != "LP" and not abs(fb) <= _ON_THE_CIRCLE:
        # the count changed without a crossing (two real multipliers outside the circle
        # turning into a complex pair, next to a fold): no special point
        return None
    _, t, v = orb.unpack(ub)
    return v, t, _amplitude(outb[3], outb[4], outb[5]), spectra(outb[2]), b


#: A located BP, PD or NS has its multiplier this close to the unit circle, or it is none.
_ON_THE_CIRCLE = 1e-6
#: Times the branch's steps per period on which special points are located.
LOCATE_REFINEMENT = 8
