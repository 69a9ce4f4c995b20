"""Time-domain integration of the full nonlinear equations, a whole batch of points at once.

``M x' + (K0 + V K1) x + C_d d_hat sgn(x_m) x_m^2 = 0`` is integrated as
``x' = A x + b sgn(x_m) x_m^2`` by the classical Runge-Kutta method with a fixed step per point
(a set number of steps per period of the shimmy mode, capped by the fastest eigenvalue). The
state of the batch is one array of shape (states, points): every step is a few numpy
operations over the whole batch, never a Python loop over points.

The run is cut into windows of a few periods. In each window the amplitude of every state
(half of peak-to-peak, peaks refined by a parabola through three samples) and the upward zero
crossings of x_m are measured. A point is finished when its amplitude sequence has settled
(the remaining change, estimated by Aitken extrapolation of the nearly geometric approach to
the cycle, is below ``rtol``), decays to rest, or diverges; finished points leave the batch.
What has not settled after ``max_periods`` is ``not_converged``, with no amplitude.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from shimmy_cli.model import ShimmyModel

__all__ = ["STATUSES", "TimeDomainResult", "TimeDomainSettings", "integrate_to_cycle"]

STATUSES = ("ok", "no_cycle", "diverged", "not_converged")
_OK, _NO_CYCLE, _DIVERGED, _NOT_CONVERGED, _RUNNING = range(5)


@dataclass(frozen=True)
class TimeDomainSettings:
    """Settings of the batched integration; the defaults give amplitudes within 0.1 %.

    Attributes
    ----------
    steps_per_period : int
        RK4 steps per period of the shimmy mode (the linear estimate at each V).
    window_periods : int
        Periods per measurement window; a window must hold four upward crossings of x_m
        (three whole cycles), so the cycle period may exceed the linear estimate by 1.5x.
    rtol : float
        Settled when the estimated remaining change of every amplitude is below ``rtol``.
    min_periods : float
        Periods simulated before any decision (lets fast transients die out).
    max_periods : float
        Give up (``not_converged``) after this many periods.
    divergence_factor : float
        ``diverged`` once an amplitude exceeds this multiple of the initial state's size.
    """

    steps_per_period: int = 64
    window_periods: int = 6
    rtol: float = 1e-4
    min_periods: float = 8.0
    max_periods: float = 4000.0
    divergence_factor: float = 1e8

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class TimeDomainResult:
    """Per point: amplitude of every state, frequency, status, simulated time and periods."""

    amplitude: np.ndarray  # (P, n); 0 for no_cycle, NaN for diverged / not_converged
    omega: np.ndarray  # (P,) rad/s; NaN where there is no settled cycle
    status: np.ndarray  # (P,) str, one of STATUSES
    simulated_time: np.ndarray  # (P,) s
    periods: np.ndarray  # (P,) simulated time / cycle (or estimated) period


def _linear_scales(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point: frequency of the least-damped oscillatory mode, spectral radius, growth rate."""
    s = np.linalg.eigvals(a)
    osc = np.abs(s.imag) > 1e-9 * np.abs(s).max(axis=-1, keepdims=True)
    lead = np.where(osc, s.real, -np.inf).argmax(axis=-1)
    omega = np.abs(s[np.arange(s.shape[0]), lead].imag)
    radius = np.abs(s).max(axis=-1)
    # no oscillatory mode at all: use the spectral radius as the time scale
    omega = np.where(osc.any(axis=-1), omega, np.maximum(radius, 1e-12))
    return omega, radius, s.real.max(axis=-1)


def integrate_to_cycle(
    model: ShimmyModel,
    velocity: np.ndarray,
    damper_coefficient: np.ndarray,
    initial_state: np.ndarray,
    settings: TimeDomainSettings | None = None,
) -> TimeDomainResult:
    """Integrate every point until its cycle settles, it decays to rest, or it diverges.

    Parameters
    ----------
    model : ShimmyModel
    velocity, damper_coefficient : (P,) arrays
        V and C_d of every point.
    initial_state : (P, n) or (n,) array
        x(0) of every point.
    settings : TimeDomainSettings, optional

    Returns
    -------
    TimeDomainResult
        In the order of the points given; the result of a point does not depend on which
        other points share its batch.
    """
    settings = settings or TimeDomainSettings()
    vel = np.atleast_1d(np.asarray(velocity, dtype=float))
    cd = np.broadcast_to(np.asarray(damper_coefficient, dtype=float), vel.shape)
    n, p = model.n_states, vel.size
    x0 = np.broadcast_to(np.asarray(initial_state, dtype=float), (p, n))

    a = model.state_matrix(vel)  # (P, n, n)
    omega_est, radius, growth = _linear_scales(a)
    dt = 2 * np.pi / (omega_est * settings.steps_per_period)
    dt = np.minimum(dt, 1.5 / np.maximum(radius, 1e-300))  # RK4 stays accurate and stable
    # Points whose step the fastest mode caps need more steps per window: group them.
    steps_needed = 2 * np.pi / (omega_est * dt) / settings.steps_per_period
    group = np.maximum(np.ceil(np.log2(steps_needed * (1 - 1e-12))), 0).astype(int)

    amplitude = np.full((p, n), np.nan)
    omega = np.full(p, np.nan)
    status = np.full(p, _NOT_CONVERGED)
    sim_time = np.zeros(p)
    periods = np.zeros(p)
    b = -cd[:, None] * (model.mass_inverse @ model.damper_vector)[None, :]  # (P, n)
    window_steps = settings.steps_per_period * settings.window_periods
    for g in np.unique(group):
        i = np.flatnonzero(group == g)
        out = _run_group(
            a[i], b[i], dt[i], x0[i], model.damper_state, window_steps * 2**g,
            (omega_est[i], growth[i]), settings,
        )  # fmt: skip
        amplitude[i], omega[i], status[i], sim_time[i], periods[i] = out
    return TimeDomainResult(amplitude, omega, np.array(STATUSES)[status], sim_time, periods)


def _run_group(
    a: np.ndarray,
    b: np.ndarray,
    dt: np.ndarray,
    x0: np.ndarray,
    m: int,
    steps: int,
    linear: tuple[np.ndarray, np.ndarray],
    settings: TimeDomainSettings,
) -> tuple[np.ndarray, ...]:
    """Integrate one group of points sharing the number of steps per window."""
    p, n = x0.shape
    omega_est, growth = linear
    amplitude = np.full((p, n), np.nan)
    omega = np.full(p, np.nan)
    status = np.full(p, _NOT_CONVERGED)
    sim_time = np.zeros(p)

    # Structure-of-arrays layout: (n, n, P) and (n, P) make the batched A x one fast einsum.
    at = np.ascontiguousarray(np.transpose(a, (1, 2, 0)))
    bt = np.ascontiguousarray(b.T)
    x = np.ascontiguousarray(x0.T)
    h, lin_growth = dt.copy(), growth.copy()
    active = np.arange(p)
    scale0 = np.maximum(np.abs(x0).max(axis=1), 1e-300)
    max_windows = max(int(np.ceil(settings.max_periods / settings.window_periods)), 1)
    min_windows = int(np.ceil(settings.min_periods / settings.window_periods))
    prev = np.stack([x, x])  # the last two samples and their slopes, to join windows
    dprev = np.stack([_rhs(at, bt, x, m)] * 2)
    history = np.full((2, n, p), np.nan)  # last-cycle amplitudes of the two previous windows
    last_decay = np.zeros(p, dtype=bool)
    t0 = np.zeros(p)
    buf = np.empty((steps + 2, n, p))
    dbuf = np.empty((steps + 2, n, p))
    for window in range(1, max_windows + 1):
        buf, dbuf = buf[:, :, : active.size], dbuf[:, :, : active.size]
        buf[:2], dbuf[:2] = prev, dprev
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging point may overflow
            for k in range(steps):
                x = _rk4_step(at, bt, x, h, m, dbuf[k + 1])
                buf[k + 2] = x
            dbuf[-1] = _rhs(at, bt, x, m)
        prev, dprev = buf[-2:].copy(), dbuf[-2:].copy()
        t_end = t0 + steps * h
        with np.errstate(
            over="ignore", invalid="ignore", divide="ignore"
        ):  # inf of diverged points
            cycles, period = _last_cycles(buf, dbuf, m, t0, h)  # (3, n, P), (P,)
            verdict, limit, decay = _judge(
                cycles,
                period,
                history,
                last_decay,
                x,
                scale0[active],
                lin_growth,
                settings.window_periods,
                settings,
            )
        if window <= min_windows:
            verdict = np.where(verdict == _DIVERGED, _DIVERGED, _RUNNING)
        if window == max_windows:
            verdict = np.where(verdict == _RUNNING, _NOT_CONVERGED, verdict)
        done = verdict != _RUNNING
        ids = active[done]
        status[ids] = verdict[done]
        sim_time[ids] = t_end[done]
        ok = verdict[done] == _OK
        amplitude[ids[ok]] = limit[:, done].T[ok]
        amplitude[ids[verdict[done] == _NO_CYCLE]] = 0.0
        omega[ids[ok]] = 2 * np.pi / period[done][ok]
        keep = ~done
        active, x, h, t0, lin_growth = (
            active[keep],
            x[:, keep],
            h[keep],
            t_end[keep],
            lin_growth[keep],
        )
        at, bt, prev, dprev = at[:, :, keep], bt[:, keep], prev[:, :, keep], dprev[:, :, keep]
        history = np.stack([history[1], cycles[2]])[:, :, keep]
        last_decay = decay[keep]
        if active.size == 0:
            break
    sim_time[active] = t0
    cycle_omega = np.where(np.isfinite(omega), omega, omega_est)
    periods = sim_time * cycle_omega / (2 * np.pi)
    return amplitude, omega, status, sim_time, periods


def _rhs(at: np.ndarray, bt: np.ndarray, y: np.ndarray, m: int) -> np.ndarray:
    """x' = A x + b sgn(x_m) x_m^2 for the whole batch, layout (n, P)."""
    ym = y[m]
    return np.einsum("ijp,jp->ip", at, y) + bt * (ym * np.abs(ym))


def _rk4_step(
    at: np.ndarray, bt: np.ndarray, x: np.ndarray, h: np.ndarray, m: int, slope: np.ndarray
) -> np.ndarray:
    """One classical Runge-Kutta step; x'(t) at the step's start is written to ``slope``."""
    k1 = _rhs(at, bt, x, m)
    slope[...] = k1
    k2 = _rhs(at, bt, x + (0.5 * h) * k1, m)
    k3 = _rhs(at, bt, x + (0.5 * h) * k2, m)
    k4 = _rhs(at, bt, x + h * k3, m)
    return x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def _hermite_extrema(y: np.ndarray, dy: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Highest and lowest value of the cubic Hermite interpolant on each step interval.

    ``y``, ``dy`` are samples and slopes (rows = time); returns arrays for the intervals
    between rows (one row fewer), holding the interval's end values where x' keeps its sign.
    """
    y0, y1 = y[:-1], y[1:]
    g0, g1 = h * dy[:-1], h * dy[1:]
    # p'(s) = A s^2 + B s + C on s in [0, 1]
    qa = 6.0 * (y0 - y1) + 3.0 * (g0 + g1)
    qb = 6.0 * (y1 - y0) - 4.0 * g0 - 2.0 * g1
    qc = g0
    turn = np.signbit(g0) != np.signbit(g1)
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0))
        q = -0.5 * (qb + np.copysign(root, qb))
        s1, s2 = q / qa, qc / q
        s = np.where((s1 >= 0) & (s1 <= 1), s1, s2)
        s = np.where(
            np.isfinite(s) & (s >= 0) & (s <= 1), s, np.where(np.abs(qb) > 0, -qc / qb, 0.5)
        )
    s = np.clip(s, 0.0, 1.0)
    s2_, s3_ = s * s, s * s * s
    value = (
        (2 * s3_ - 3 * s2_ + 1) * y0
        + (s3_ - 2 * s2_ + s) * g0
        + (3 * s2_ - 2 * s3_) * y1
        + (s3_ - s2_) * g1
    )
    value = np.where(turn, value, y0)
    top = np.maximum(np.maximum(y0, y1), np.where(turn, value, -np.inf))
    bottom = np.minimum(np.minimum(y0, y1), np.where(turn, value, np.inf))
    return top, bottom


def _last_cycles(
    buf: np.ndarray, dbuf: np.ndarray, m: int, t0: np.ndarray, h: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Amplitudes of the last three complete cycles in a window and their mean period.

    A cycle runs from one upward zero crossing of x_m to the next; its amplitude per state is
    half of (highest peak - lowest trough), found on the cubic Hermite interpolant of the
    samples and their slopes (error O(h^4), far below rtol). Rows 0 and 1 of ``buf`` are the
    previous window's last samples (row 1 at time t0). NaN where the window holds fewer than
    four crossings.
    """
    top, bottom = _hermite_extrema(buf[1:], dbuf[1:], h)  # intervals j = 1..K

    xm = buf[:, m, :]
    lo, hi = xm[1:-1], xm[2:]  # crossing between rows j and j + 1, j = 1..K
    up = (lo < 0) & (hi >= 0)
    count = np.cumsum(up, axis=0)
    total = count[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = -lo / (hi - lo)
    times = t0 + (np.arange(lo.shape[0])[:, None] + frac) * h

    def crossing_time(k: np.ndarray) -> np.ndarray:
        hit = up & (count == k)
        return np.take_along_axis(times, hit.argmax(axis=0)[None], axis=0)[0]

    period = (crossing_time(total) - crossing_time(total - 3)) / 3.0
    # cycle id of interval j = crossings strictly before it
    cycle_id = np.concatenate([np.zeros((1, up.shape[1]), dtype=count.dtype), count[:-1]])
    amps = np.empty((3, *buf.shape[1:]))
    for i, q in enumerate((total - 3, total - 2, total - 1)):
        # widen by one row each side: an extremum of another state can sit on the boundary
        own = cycle_id == q
        member = own.copy()
        member[1:] |= own[:-1]
        member[:-1] |= own[1:]
        member = member[:, None, :]
        hi_ = np.where(member, top, -np.inf).max(axis=0)
        lo_ = np.where(member, bottom, np.inf).min(axis=0)
        amps[i] = 0.5 * (hi_ - lo_)
    short = total < 4
    amps[:, :, short] = np.nan
    period[short] = np.nan
    return amps, period


def _judge(
    cycles: np.ndarray,
    period: np.ndarray,
    history: np.ndarray,
    last_decay: np.ndarray,
    x: np.ndarray,
    scale0: np.ndarray,
    lin_growth: np.ndarray,
    window_cycles: float,
    settings: TimeDomainSettings,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Status of every active point after a window, its cycle amplitude, and the decay flag.

    ``history`` holds the last-cycle amplitudes of the two previous windows. The drift per
    window D and its ratio R = D_w / D_{w-1} (the contraction towards the cycle) are measured
    where D stands clear of the measurement noise (estimated from the second difference of
    the window's three cycles); elsewhere R is bounded by the contraction the amplitude
    equation predicts near V0, exp(-|growth| t) (Eq. 19 linearized about the cycle). The point
    is settled when the remaining change (|D| + noise) R / (1 - R), the Aitken extrapolation
    of the approach, is below ``rtol``; it is reported extrapolated where R was measured.
    Decaying to rest: the linear system is stable and two windows in a row shrink the
    amplitude at the linear rate (the damper no longer matters).
    """
    a0, a1, a2 = cycles
    older, previous = history
    with np.errstate(divide="ignore", invalid="ignore"):
        size = np.abs(a2)
        noise = np.maximum(np.abs(a2 - 2.0 * a1 + a0), 1e-12 * size)
        drift, drift_before = a2 - previous, previous - older
        ratio = drift / drift_before
        measured = (
            (np.abs(drift) > 10 * noise)
            & (np.abs(drift_before) > 10 * noise)
            & (ratio > 0)
            & (ratio < 1)
        )
        predicted = np.exp(-np.abs(lin_growth) * period * window_cycles)[None, :]
        contraction = np.where(measured, ratio, np.maximum(predicted, 0.0))
        remaining = (np.abs(drift) + 3 * noise) * contraction / (1 - contraction) + noise
        settled = np.all(remaining <= settings.rtol * size, axis=0) & np.all(
            np.isfinite(remaining), axis=0
        )
        limit = np.where(measured, a2 + drift * contraction / (1 - contraction), (a0 + a1 + a2) / 3)
        shrink = np.log(a2 / a1)  # per cycle; the linear system gives growth * period
        linear_rate = lin_growth * period
        decay = (
            (lin_growth < 0)
            & np.all(a2 < a1, axis=0)
            & np.all(np.abs(shrink - linear_rate) <= 0.02 * np.abs(linear_rate), axis=0)
        )
        blown = ~np.all(np.isfinite(x), axis=0) | (
            np.abs(x).max(axis=0) > settings.divergence_factor * scale0
        )
    verdict = np.full(x.shape[1], _RUNNING)
    big_enough = np.all(a2 > 1e-9 * scale0, axis=0)
    verdict[settled & big_enough] = _OK
    verdict[(decay & last_decay) | np.all(a2 <= 1e-12 * scale0, axis=0)] = _NO_CYCLE
    verdict[blown] = _DIVERGED
    return verdict, limit, decay
