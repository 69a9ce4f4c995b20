"""Compiled kernels: the time domain's RK4 windows, with the cycle analysis fused in.

A window integrates every point of a batch over K steps of the folded RK4 step of
:func:`~shimmy_cli.solvers.time_domain._rk4_coefficients` and measures, on the way, what the
settling test needs: the last three whole cycles' amplitudes (half of peak-to-peak on the
cubic Hermite interpolant), their mean period, and the window's envelope. The generic window
stores nothing per step, so it costs its arithmetic, not numpy's dispatch or memory traffic.

Every force law of :data:`~shimmy_cli.models.elements.LAWS` runs here: the closed laws by
code, an ``expression`` law as a postfix program (:func:`expression_program`) that a small
stack machine evaluates. A model whose laws have a closed form in
:mod:`~shimmy_cli.solvers.window_source` runs a window compiled for its shape instead
(:func:`shaped_chunk`: one vectorized RK4 step, the samples kept and measured at the
window's end by :func:`_stored_cycles`), to the same numbers. The kernels are compiled by
numba on first use and cached on disk (``NUMBA_CACHE_DIR`` or next to this file); where no
cache directory is writable they are compiled in memory each run.

Layouts follow the time domain's: per-point arrays carry the points on the last axis.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import math
import os
import sys
import threading
import types
import warnings
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor, wait
from pathlib import Path

import numba
import numpy as np

from shimmy_cli.solvers import window_source
from shimmy_cli.solvers.environment import setting

__all__ = [
    "LAW_CODES",
    "arclength_newton",
    "bordered_tangent",
    "compiled_sizes",
    "end_helper_threads",
    "expression_program",
    "flow",
    "judge",
    "law_arrays",
    "orbit_amplitude",
    "orbit_amplitudes",
    "warm",
    "window",
]

#: Code of each law in the kernels.
LAW_CODES = {
    "quadratic_damper": 0,
    "power_damper": 1,
    "coulomb": 2,
    "freeplay": 3,
    "cubic": 4,
    "saturation": 5,
    "expression": 6,
}

# stack-machine opcodes of an expression law
_OPS = {"const": 0, "var": 1, "neg": 2, "+": 3, "-": 4, "*": 5, "/": 6, "**": 7}
_CALLS = ("sqrt", "exp", "log", "sin", "cos", "tanh", "atan", "sinh", "abs", "sign")
_CALL_BASE = 16
#: Points integrated together: their coefficients (about 50 numbers each) stay in L1.
CHUNK = 128


def _jit(function=None, inline: str = "never"):
    """numba.njit with an on-disk cache, or in memory where no cache can be written."""
    if function is None:
        return lambda f: _jit(f, inline)
    options = dict(error_model="numpy", nogil=True, inline=inline)
    try:
        return numba.njit(cache=True, **options)(function)
    except RuntimeError:  # no writable cache locator (a read-only install, no home)
        warnings.warn("numba cannot cache here: kernels compile every run", stacklevel=2)
        return numba.njit(**options)(function)


def expression_program(tree: tuple) -> tuple[np.ndarray, np.ndarray]:
    """A formula tree (:mod:`shimmy_cli.expressions` nodes) as a postfix program: opcodes
    and their constants, evaluated by the kernels' stack machine."""
    ops: list[int] = []
    consts: list[float] = []
    todo: list[tuple[tuple, bool]] = [(tree, False)]
    while todo:  # post-order without recursion
        node, expanded = todo.pop()
        op = node[0]
        if op == "const":
            ops.append(_OPS["const"])
            consts.append(float(node[1]))
        elif op == "var":
            ops.append(_OPS["var"])
            consts.append(0.0)
        elif expanded:
            code = _CALL_BASE + _CALLS.index(node[1]) if op == "call" else _OPS[op]
            ops.append(code)
            consts.append(0.0)
        else:
            todo.append((node, True))
            children = node[2:3] if op == "call" else node[1:]
            todo.extend((child, False) for child in reversed(children))
    return np.array(ops, dtype=np.int64), np.array(consts, dtype=float)


def law_arrays(elements, size: int) -> dict[str, np.ndarray]:
    """The kernels' view of an :class:`~shimmy_cli.models.batch.ElementBatch`: law codes
    (E,), two parameters per element and point and a region lock (E, 3, P: slot 2 holds a
    kinked law on one side of its kink, 1 within, 2 beyond, 0 by s), expression programs (E, L) of
    the law (``ops``, ``consts``) and of its slope (``dops``, ``dconsts``). A ``size`` below
    the batch's points takes its first ones (shooting's points share one model's laws)."""
    from shimmy_cli.expressions import Formula

    e = elements.count
    codes = np.array([LAW_CODES[law] for law in elements.laws], dtype=np.int64)
    params = np.zeros((e, 3, size))
    programs, slopes = [], []
    for j, (law, every) in enumerate(zip(elements.laws, elements.parameters, strict=True)):
        q = {k: np.asarray(v)[..., :size] for k, v in every.items()}
        if law == "power_damper":
            params[j, 0] = q["exponent"]
            params[j, 1] = q.get("regularization", 0.0)
        elif law == "coulomb":
            params[j, 0] = q["regularization"]
        elif law == "freeplay":
            params[j, 0] = q["gap"]
        elif law == "saturation":
            params[j, 0] = q["force"]
            params[j, 1] = q["stiffness"]
        if law == "expression":
            text, constants = elements.expressions[j]
            formula = Formula(text, "s", constants)
            programs.append(expression_program(formula.tree))
            slopes.append(expression_program(formula.derivative_tree))
        else:
            programs.append((np.zeros(0, dtype=np.int64), np.zeros(0)))
            slopes.append((np.zeros(0, dtype=np.int64), np.zeros(0)))
    out = {"codes": codes, "params": params, "kinked": elements.kinked}
    for name, progs in (("", programs), ("d", slopes)):
        length = max([1] + [len(p[0]) for p in progs])
        ops = np.zeros((e, length), dtype=np.int64)
        consts = np.zeros((e, length))
        for j, (o, c) in enumerate(progs):
            ops[j, : len(o)] = o
            consts[j, : len(c)] = c
        out[name + "ops"], out[name + "consts"] = ops, consts
    return out


@_jit
def _run_program(ops, consts, j, s, stack):
    top = 0
    for k in range(ops.shape[1]):
        op = ops[j, k]
        if op == 0:
            stack[top] = consts[j, k]
            top += 1
        elif op == 1:
            stack[top] = s
            top += 1
        elif op == 2:
            stack[top - 1] = -stack[top - 1]
        elif op < 16:
            b = stack[top - 1]
            a = stack[top - 2]
            top -= 1
            if op == 3:
                stack[top - 1] = a + b
            elif op == 4:
                stack[top - 1] = a - b
            elif op == 5:
                stack[top - 1] = a * b
            elif op == 6:
                stack[top - 1] = a / b
            else:
                stack[top - 1] = a**b if a >= 0.0 or b == math.floor(b) else np.nan
        else:
            u = stack[top - 1]
            fn = op - 16
            if fn == 0:
                v = math.sqrt(u) if u >= 0.0 else np.nan
            elif fn == 1:
                v = math.exp(u)
            elif fn == 2:
                v = math.log(u) if u > 0.0 else (-np.inf if u == 0.0 else np.nan)
            elif fn == 3:
                v = math.sin(u)
            elif fn == 4:
                v = math.cos(u)
            elif fn == 5:
                v = math.tanh(u)
            elif fn == 6:
                v = math.atan(u)
            elif fn == 7:
                v = math.sinh(u)
            elif fn == 8:
                v = abs(u)
            else:
                v = 0.0 if u == 0.0 else (math.copysign(1.0, u) if u == u else np.nan)
            stack[top - 1] = v
    return stack[0]


@_jit
def _beyond(a, kink, region):
    """|s| = a beyond the kink: by a, or held on one side (region 1 within, 2 beyond)."""
    if region == 0.0:
        return a > kink
    return region == 2.0


@_jit
def _unit(code, j, p, s, params, ops, consts, stack):
    """unit_j(s) of element j at point p (the law over its gain)."""
    if code == 0:
        return s * abs(s)
    if code == 4:
        return s * s * s
    if code == 1:
        expo = params[j, 0, p]
        reg = params[j, 1, p]
        a = abs(s)
        if reg > 0.0 and not _beyond(a, reg, params[j, 2, p]):
            return s * reg ** (expo - 1.0)
        sign = 0.0 if s == 0.0 else math.copysign(1.0, s)
        return sign * a**expo
    if code == 2:
        return math.tanh(s / params[j, 0, p])
    if code == 3:
        gap = params[j, 0, p]
        if _beyond(abs(s), gap, params[j, 2, p]):
            return s - gap * (0.0 if s == 0.0 else math.copysign(1.0, s))
        return 0.0
    if code == 5:
        return math.tanh(params[j, 1, p] * s / params[j, 0, p])
    return _run_program(ops, consts, j, s, stack)


@_jit
def _unit_slope(code, j, p, s, params, ops, consts, stack):
    """unit_j'(s) of element j at point p (the variational equations of shooting)."""
    if code == 0:
        return 2.0 * abs(s)
    if code == 4:
        return 3.0 * s * s
    if code == 1:
        expo = params[j, 0, p]
        reg = params[j, 1, p]
        a = abs(s)
        if reg > 0.0 and not _beyond(a, reg, params[j, 2, p]):
            return reg ** (expo - 1.0)
        return 1.0 if expo == 1.0 else expo * a ** (expo - 1.0)
    if code == 2:
        t = math.tanh(s / params[j, 0, p])
        return (1.0 - t * t) / params[j, 0, p]
    if code == 3:
        gap = params[j, 0, p]
        return 1.0 if (_beyond(abs(s), gap, params[j, 2, p]) or gap == 0.0) else 0.0
    if code == 5:
        force, stiffness = params[j, 0, p], params[j, 1, p]
        t = math.tanh(stiffness * s / force)
        return (1.0 - t * t) * stiffness / force
    return _run_program(ops, consts, j, s, stack)


@_jit(inline="always")
def _hermite_extrema(y0, y1, dy0, dy1, h):
    """Highest and lowest value of the cubic Hermite interpolant on one step interval
    (as :func:`~shimmy_cli.solvers.time_domain.hermite_extrema`)."""
    top = max(y0, y1)
    bottom = min(y0, y1)
    if _negative(dy0) == _negative(dy1):
        return top, bottom
    value = _turning_value(y0, y1, dy0, dy1, h)
    return max(top, value), min(bottom, value)


@_jit(inline="always")
def _turning_value(y0, y1, dy0, dy1, h):
    """The cubic Hermite interpolant's value where its slope turns inside the interval (where
    the quadratic has no root there, at the linear guess or the midpoint, clipped to the
    interval); without branches, so a loop over such intervals vectorizes."""
    g0 = h * dy0
    g1 = h * dy1
    qa = 6.0 * (y0 - y1) + 3.0 * (g0 + g1)
    qb = 6.0 * (y1 - y0) - 4.0 * g0 - 2.0 * g1
    qc = g0
    root = math.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0))
    q = -0.5 * (qb + math.copysign(root, qb))
    s1 = q / qa
    s2 = qc / q
    s = s1 if (s1 >= 0.0) & (s1 <= 1.0) else s2
    linear = -qc / qb if abs(qb) > 0.0 else 0.5
    s = s if (s - s == 0.0) & (s >= 0.0) & (s <= 1.0) else linear  # s - s == 0: finite
    s = min(max(s, 0.0), 1.0)
    ss = s * s
    sss = ss * s
    value = (2 * sss - 3 * ss + 1) * y0 + (sss - 2 * ss + s) * g0
    value += (3 * ss - 2 * sss) * y1 + (sss - ss) * g1
    return value


@_jit(inline="always")
def _negative(slope):
    """Whether a slope counts as negative where :func:`_hermite_extrema` asks if it turns: below
    0, or a zero with its sign bit set (a NaN is not)."""
    return (slope < 0.0) | ((slope == 0.0) & (math.copysign(1.0, slope) < 0.0))


@_jit
def _laws(codes, params, ops, consts, stack, q, row, z, col):
    """z[col + j] = unit_j(q[row + j]) for every element j, every point (one loop per
    element and law: the plain laws vectorize over the points)."""
    p_count = q.shape[1]
    for j in range(codes.shape[0]):
        code = codes[j]
        if code == 0:
            for p in range(p_count):
                s = q[row + j, p]
                z[col + j, p] = s * abs(s)
        elif code == 4:
            for p in range(p_count):
                s = q[row + j, p]
                z[col + j, p] = s * s * s
        else:
            for p in range(p_count):
                z[col + j, p] = _unit(code, j, p, q[row + j, p], params, ops, consts, stack)


@_jit
def _chunk(
    step, rows, sigma, bt, codes, params, ops, consts, x, h, t0, m, steps, record, samples,
    slopes, x_end, cycles, period, envelope,
):  # fmt: skip
    n, p_count = x.shape
    e = codes.shape[0]
    n_rows = rows.shape[0]
    n_cols = step.shape[1]
    stack = np.empty(max(ops.shape[1], 1))
    q = np.empty((n_rows, p_count))  # s_1..s_4 (stage inputs), then A x
    z = np.empty((n_cols, p_count))  # [x; g(s_1); ...; g(s_4)]
    d = np.empty((n, p_count))  # x' at the current sample
    x_prev = np.empty((n, p_count))
    d_prev = np.empty((n, p_count))
    x_next = np.empty((n, p_count))
    # the last five upward crossings of x_m, in a ring: time, interval, and the extremes of
    # the segment each opens (to the next crossing) and of its own and the next interval
    ring_time = np.empty((5, p_count))
    ring_at = np.zeros((5, p_count), dtype=np.int64)
    seg_top = np.empty((5, n, p_count))
    seg_bottom = np.empty((5, n, p_count))
    two_top = np.empty((5, n, p_count))
    two_bottom = np.empty((5, n, p_count))
    cur_top = np.zeros((n, p_count))  # the newest crossing's open segment and pair
    cur_bottom = np.zeros((n, p_count))
    pair_top = np.zeros((n, p_count))
    pair_bottom = np.zeros((n, p_count))
    at = np.full(p_count, -10, dtype=np.int64)  # interval of the newest crossing
    total = np.zeros(p_count, dtype=np.int64)
    crossed = np.zeros(p_count, dtype=np.bool_)  # _interval's scratch
    prev_at = np.zeros(p_count, dtype=np.int64)
    for i in range(n):
        for p in range(p_count):
            z[i, p] = x[i, p]
            envelope[i, p] = abs(x[i, p])
    for k in range(steps + 1):
        # stage-1 inputs and A x, then x' = A x + sum_j b_j g_j(s_1): the sample's slope
        for r in range(n_rows):
            for p in range(p_count):
                q[r, p] = rows[r, 0, p] * z[0, p]
            for i in range(1, n):
                for p in range(p_count):
                    q[r, p] += rows[r, i, p] * z[i, p]
        # row 0 as an int64: a literal 0 would compile _laws a second time
        _laws(codes, params, ops, consts, stack, q, np.int64(0), z, n)
        for i in range(n):
            for p in range(p_count):
                d[i, p] = q[4 * e + i, p]
            for j in range(e):
                for p in range(p_count):
                    d[i, p] += bt[i, j, p] * z[n + j, p]
        if record:
            for i in range(n):
                for p in range(p_count):
                    samples[k, i, p] = z[i, p]
                    slopes[k, i, p] = d[i, p]
        if k > 0:
            _interval(
                x_prev, z, d_prev, d, h, t0, m, k - 1, envelope, ring_time, ring_at, seg_top,
                seg_bottom, two_top, two_bottom, cur_top, cur_bottom, pair_top, pair_bottom,
                at, total, crossed, prev_at,
            )  # fmt: skip
        if k == steps:
            break
        # stages 2-4: each stage's inputs take the earlier stages' g
        for j in range(e):
            for ll in range(e):
                for p in range(p_count):
                    g = z[n + ll, p]
                    q[e + j, p] += sigma[0, j, ll, p] * g
                    q[2 * e + j, p] += sigma[1, j, ll, p] * g
                    q[3 * e + j, p] += sigma[2, j, ll, p] * g
        _laws(codes, params, ops, consts, stack, q, e, z, n + e)
        for j in range(e):
            for ll in range(e):
                for p in range(p_count):
                    g = z[n + e + ll, p]
                    q[2 * e + j, p] += sigma[3, j, ll, p] * g
                    q[3 * e + j, p] += sigma[4, j, ll, p] * g
        _laws(codes, params, ops, consts, stack, q, 2 * e, z, n + 2 * e)
        for j in range(e):
            for ll in range(e):
                for p in range(p_count):
                    q[3 * e + j, p] += sigma[5, j, ll, p] * z[n + 2 * e + ll, p]
        _laws(codes, params, ops, consts, stack, q, 3 * e, z, n + 3 * e)
        # x+ = P(H) x + sum_i W_i g(s_i)
        for i in range(n):
            for p in range(p_count):
                x_prev[i, p] = z[i, p]
                d_prev[i, p] = d[i, p]
        for i in range(n):
            for p in range(p_count):
                x_next[i, p] = step[i, 0, p] * x_prev[0, p]
            for j in range(1, n_cols):
                if j < n:
                    for p in range(p_count):
                        x_next[i, p] += step[i, j, p] * x_prev[j, p]
                else:
                    for p in range(p_count):
                        x_next[i, p] += step[i, j, p] * z[j, p]
        for i in range(n):
            for p in range(p_count):
                z[i, p] = x_next[i, p]
    for i in range(n):
        for p in range(p_count):
            x_end[i, p] = z[i, p]
    _close_cycles(ring_time, seg_top, seg_bottom, two_top, two_bottom, pair_top, pair_bottom,
                  total, cycles, period)  # fmt: skip


@_jit(inline="always")
def _no_cycles(cycles, period, p):
    """Point p saw fewer than four upward crossings of x_m: no whole cycles, no period."""
    period[p] = np.nan
    for c in range(3):
        for i in range(cycles.shape[1]):
            cycles[c, i, p] = np.nan


@_jit
def _close_cycles(
    ring_time, seg_top, seg_bottom, two_top, two_bottom, pair_top, pair_bottom, total, cycles,
    period,
):  # fmt: skip
    """The last three whole cycles' amplitudes (3, n, P) and their mean period (P,) from the
    ring at a window's end: NaN where it saw fewer than four upward crossings of x_m."""
    n, p_count = pair_top.shape
    for p in range(p_count):
        number = total[p]
        if number < 4:
            _no_cycles(cycles, period, p)
            continue
        newest = (number - 1) % 5
        for i in range(n):
            two_top[newest, i, p] = pair_top[i, p]
            two_bottom[newest, i, p] = pair_bottom[i, p]
        period[p] = (ring_time[newest, p] - ring_time[(number - 4) % 5, p]) / 3.0
        for c in range(3):
            opens = (number - 4 + c) % 5
            closes = (number - 3 + c) % 5
            for i in range(n):
                high = max(seg_top[opens, i, p], two_top[closes, i, p])
                low = min(seg_bottom[opens, i, p], two_bottom[closes, i, p])
                cycles[c, i, p] = 0.5 * (high - low)


@_jit
def _interval(
    x_prev, z, d_prev, d, h, t0, m, interval, envelope, ring_time, ring_at, seg_top,
    seg_bottom, two_top, two_bottom, cur_top, cur_bottom, pair_top, pair_bottom, at, total,
    crossed, prev_at,
):  # fmt: skip
    """The interval from sample ``interval`` to the next: its Hermite extremes, the envelope,
    and the upward crossing of x_m that opens a new cycle, for every point. One pass over the
    states after the crossings' scan (``crossed``, ``prev_at``: its per-point scratch): four
    passes through arrays of the chunk had cost two thirds of a window."""
    n, p_count = cur_top.shape
    for p in range(p_count):  # a crossing is rare: a scalar scan, its extremes below
        lo = x_prev[m, p]
        hi = z[m, p]
        crossed[p] = lo < 0.0 and hi >= 0.0
        if crossed[p]:
            hp = h[p]
            s = _crossing_fraction(lo, hi, hp * d_prev[m, p], hp * d[m, p])
            slot = total[p] % 5
            ring_time[slot, p] = t0[p] + (interval + s) * hp
            ring_at[slot, p] = interval
            prev_at[p] = at[p]
            at[p] = interval
            total[p] += 1
    for i in range(n):
        for p in range(p_count):
            y0 = x_prev[i, p]
            y1 = z[i, p]
            top = max(y0, y1)
            bottom = min(y0, y1)
            a = abs(y1)
            envelope[i, p] = envelope[i, p] if a <= envelope[i, p] else a
            # the slope turns in a few intervals a cycle: refine those (a cheap superset of
            # _hermite_extrema's own test, which costs this loop 5 % more alone)
            if (d_prev[i, p] < 0.0) != (d[i, p] < 0.0) or d_prev[i, p] == 0.0 or d[i, p] == 0.0:
                top, bottom = _hermite_extrema(y0, y1, d_prev[i, p], d[i, p], h[p])
            if crossed[p]:  # it opens a segment, and closes the last crossing's
                if total[p] > 1:
                    last = (total[p] - 2) % 5
                    pair_high, pair_low = pair_top[i, p], pair_bottom[i, p]
                    if interval == prev_at[p] + 1:
                        pair_high, pair_low = max(pair_high, top), min(pair_low, bottom)
                    seg_top[last, i, p] = cur_top[i, p]
                    seg_bottom[last, i, p] = cur_bottom[i, p]
                    two_top[last, i, p] = pair_high
                    two_bottom[last, i, p] = pair_low
                cur_top[i, p] = top
                cur_bottom[i, p] = bottom
                pair_top[i, p] = top
                pair_bottom[i, p] = bottom
            else:
                cur_top[i, p] = max(cur_top[i, p], top)
                cur_bottom[i, p] = min(cur_bottom[i, p], bottom)
                if interval == at[p] + 1:
                    pair_top[i, p] = max(pair_top[i, p], top)
                    pair_bottom[i, p] = min(pair_bottom[i, p], bottom)


@_jit(inline="always")
def _crossing_fraction(lo, hi, g0, g1):
    """Where in its interval x_m crosses 0 upward, from lo to hi (slopes times h g0, g1): on
    the cubic Hermite interpolant, one Newton step from the secant's root."""
    s = -lo / (hi - lo)
    s2 = s * s
    s3 = s2 * s
    val = (2 * s3 - 3 * s2 + 1) * lo + (s3 - 2 * s2 + s) * g0
    val += (3 * s2 - 2 * s3) * hi + (s3 - s2) * g1
    slope = (6 * s2 - 6 * s) * lo + (3 * s2 - 4 * s + 1) * g0
    slope += (6 * s - 6 * s2) * hi + (3 * s2 - 2 * s) * g1
    s = s - val / slope
    if s == s:
        s = min(max(s, 0.0), 1.0)
    return s


@_jit
def _stored_cycles(xs, ds, h, t0, m, steps, x_end, cycles, period, envelope, p0, p_count):
    """What a window's :func:`_interval` passes and :func:`_close_cycles` give, from its
    samples ``xs`` and slopes ``ds`` (steps + 1 or more, n, p_count or more) once it has
    run, for points p0 to p0 + p_count of ``h``, ``t0`` and the outputs: the end state, the
    last three whole cycles' amplitudes (3, n, .), their mean period and the envelope. The
    same numbers: a cycle's extremes are those of its intervals, taken in step order, and
    only the last four upward crossings of x_m are looked for, from the end back.

    Every pass takes a row of samples for all points at once, vectorized: a pass of each
    point through time had met a new cache line at every sample. Running extremes go from
    one buffer to another (an update in place compiles to masked stores, slow on AMD)."""
    n = x_end.shape[0]
    env, env_next = np.empty((n, p_count)), np.empty((n, p_count))
    for i in range(n):
        for p in range(p_count):
            env[i, p] = abs(xs[0, i, p])
            x_end[i, p0 + p] = xs[steps, i, p]
    for k in range(1, steps + 1):  # in order: a NaN is passed over as _interval passes it
        for i in range(n):
            for p in range(p_count):
                a = abs(xs[k, i, p])
                env_next[i, p] = env[i, p] if a <= env[i, p] else a
        env, env_next = env_next, env
    for i in range(n):
        for p in range(p_count):
            envelope[i, p0 + p] = env[i, p]
    # the last four upward crossings' intervals, in order, searched from the end back
    marks = np.empty((4, p_count), dtype=np.int64)
    found = np.zeros(p_count, dtype=np.int64)
    j, left = steps - 1, p_count
    while j >= 0 and left > 0:
        for p in range(p_count):
            if found[p] < 4 and xs[j, m, p] < 0.0 and xs[j + 1, m, p] >= 0.0:
                marks[3 - found[p], p] = j
                found[p] += 1
                left -= found[p] == 4
        j -= 1
    # cycle c: from its crossing's interval to the interval after the next crossing's
    start, stop = np.full((3, p_count), np.inf), np.full((3, p_count), -np.inf)
    first = np.full(3, steps)
    last = np.full(3, -1)
    times = np.empty(2)
    for p in range(p_count):
        if found[p] < 4:
            _no_cycles(cycles, period, p0 + p)
            continue
        hp = h[p0 + p]
        for slot, j in enumerate((marks[0, p], marks[3, p])):  # the first and last crossing
            s = _crossing_fraction(xs[j, m, p], xs[j + 1, m, p], hp * ds[j, m, p],
                                   hp * ds[j + 1, m, p])  # fmt: skip
            times[slot] = t0[p0 + p] + (j + s) * hp
        period[p0 + p] = (times[1] - times[0]) / 3.0
        for c in range(3):
            stop_c = min(marks[c + 1, p] + 1, steps - 1)
            start[c, p], stop[c, p] = marks[c, p], stop_c
            first[c] = min(first[c], marks[c, p])
            last[c] = max(last[c], stop_c)
    # each cycle's extremes: -inf / +inf, then every interval in it in turn (a NaN at the
    # cycle's first sample, which _interval would have kept, is put back below)
    extremes = np.empty((2, 2, 3, n, p_count))  # (buffer, high / low, cycle, state, point)
    extremes[0, 0] = -np.inf
    extremes[0, 1] = np.inf
    now = np.zeros(3, dtype=np.int64)  # each cycle's current buffer
    top, bottom = np.empty((n, p_count)), np.empty((n, p_count))
    turns = np.empty(p_count, dtype=np.bool_)
    picked = np.empty(p_count, dtype=np.int64)
    turning = np.empty((6, p_count))  # y0, y1, y0', y1', h, the value: of the picked points
    for j in range(min(first[0], first[1], first[2]), max(last[0], last[1], last[2]) + 1):
        for i in range(n):  # the ends' extremes; the Hermite interpolant's where slopes turn
            turned = False
            for p in range(p_count):
                y0, y1 = xs[j, i, p], xs[j + 1, i, p]
                top[i, p] = max(y0, y1)
                bottom[i, p] = min(y0, y1)
                turns[p] = _negative(ds[j, i, p]) != _negative(ds[j + 1, i, p])
                turned |= turns[p]
            if turned:  # gathered, so that the divisions and root vectorize (2x)
                count = 0
                for p in range(p_count):
                    picked[count] = p
                    count += turns[p]
                for q in range(count):
                    p = picked[q]
                    turning[0, q], turning[1, q] = xs[j, i, p], xs[j + 1, i, p]
                    turning[2, q], turning[3, q] = ds[j, i, p], ds[j + 1, i, p]
                    turning[4, q] = h[p0 + p]
                for q in range(count):
                    turning[5, q] = _turning_value(
                        turning[0, q], turning[1, q], turning[2, q], turning[3, q], turning[4, q]
                    )
                for q in range(count):
                    p = picked[q]
                    top[i, p] = max(top[i, p], turning[5, q])
                    bottom[i, p] = min(bottom[i, p], turning[5, q])
        at = float(j)
        for c in range(3):
            if j < first[c] or j > last[c]:
                continue
            high, low = extremes[now[c], 0, c], extremes[now[c], 1, c]
            high_next, low_next = extremes[1 - now[c], 0, c], extremes[1 - now[c], 1, c]
            for i in range(n):
                for p in range(p_count):
                    inside = (at >= start[c, p]) & (at <= stop[c, p])
                    hi, lo = high[i, p], low[i, p]
                    high_next[i, p] = top[i, p] if inside & (top[i, p] > hi) else hi
                    low_next[i, p] = bottom[i, p] if inside & (bottom[i, p] < lo) else lo
            now[c] = 1 - now[c]
    for p in range(p_count):
        if found[p] < 4:
            continue
        for c in range(3):
            opening = marks[c, p]
            for i in range(n):
                x = xs[opening, i, p]
                if x != x:  # its extremes were this NaN itself, as in step order
                    cycles[c, i, p0 + p] = 0.5 * (x - x)
                else:
                    high, low = extremes[now[c], 0, c, i, p], extremes[now[c], 1, c, i, p]
                    cycles[c, i, p0 + p] = 0.5 * (high - low)


def _by_chunks(p: int, run, outputs: list[np.ndarray], threads: int = 1) -> None:
    """``run(c, parts)`` for each chunk c of the P points (slices of CHUNK), with fresh
    contiguous ``parts`` of the ``outputs`` (points last) copied into them afterwards (none
    where ``run`` writes the outputs itself, at the chunk's points): the kernels' loops over a
    chunk's points start at 0 (LLVM then drops numba's negative-index checks and vectorizes
    them) and its coefficients stay in the L1 cache. The chunks are
    shared among ``threads`` threads, this one included (the kernels release the GIL), each
    taking the next chunk when it is free: a core slowed by other load takes fewer."""
    stop = threading.Event()  # set on an error or Ctrl-C: the others stop after their chunk
    starts = iter(range(0, p, CHUNK))
    taking = threading.Lock()

    def share() -> None:
        try:
            while not stop.is_set():
                with taking:
                    p0 = next(starts, None)
                if p0 is None:
                    return
                c = slice(p0, min(p0 + CHUNK, p))
                parts = [np.empty_like(out[..., c]) for out in outputs]
                run(c, parts)
                for out, part in zip(outputs, parts, strict=True):
                    out[..., c] = part
        except BaseException:
            stop.set()
            raise

    threads = max(1, min(threads, -(-p // CHUNK)))
    if threads == 1:
        share()
        return
    helpers = _helper_threads(threads - 1)
    shares = [helpers.submit(share) for _ in range(1, threads)]
    try:
        share()
    finally:
        wait(shares)
    for done in shares:
        done.result()  # a helper's error, where this thread had none


_helpers: tuple[int, ThreadPoolExecutor] | None = None


def _helper_threads(count: int) -> ThreadPoolExecutor:
    """Threads that run kernels beside the caller's: started when first needed, and again
    after :func:`end_helper_threads` or when more are asked for."""
    global _helpers
    if _helpers is None or _helpers[0] < count:
        end_helper_threads()
        _helpers = (count, ThreadPoolExecutor(count, thread_name_prefix="shimmy-kernel"))
    return _helpers[1]


def end_helper_threads() -> None:
    """End the helper threads (idle between windows): before a process pool is forked, so
    that no worker is forked from a process with threads; they start again when needed."""
    global _helpers
    if _helpers is not None:
        _helpers[1].shutdown(wait=True)
        _helpers = None


if hasattr(os, "register_at_fork"):  # POSIX: whoever forks, the child has one thread
    os.register_at_fork(before=end_helper_threads)


def window(
    coef: dict[str, np.ndarray],
    laws: dict[str, np.ndarray],
    x: np.ndarray,
    h: np.ndarray,
    t0: np.ndarray,
    m: int,
    steps: int,
    samples: np.ndarray | None = None,
    slopes: np.ndarray | None = None,
    threads: int = 1,
    generic: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One window of ``steps`` RK4 steps for every point, from ``x`` (n, P) at times ``t0``,
    its chunks of points shared among ``threads`` threads (the same numbers), in the window
    compiled for the model's shape (:func:`shaped_chunk`) where it has one, its samples fit
    (:func:`~shimmy_cli.solvers.window_source.stored_rows`) and not ``generic``.

    Returns the state at the end (n, P), the amplitudes of the last three whole cycles
    (3, n, P; NaN where fewer than four upward crossings of x_m), their mean period (P,) and
    the envelope max |x| over the window (n, P). ``samples`` and ``slopes`` (steps + 1, n, P),
    if given, receive every sample and x' there.
    """
    n, p = x.shape
    record = samples is not None
    x_end, cycles = np.empty((n, p)), np.empty((3, n, p))
    period, envelope = np.empty(p), np.empty((n, p))
    empty = np.empty((0, 0, 0))
    kept = window_source.stored_rows(n, steps, CHUNK)
    shaped = (
        None if record or generic or not kept else shaped_chunk(n, tuple(laws["codes"].tolist()))
    )

    if shaped is not None:  # the steps, then their measurement (one code for every shape)
        batch = [np.ascontiguousarray(coef[key]) for key in ("step", "rows", "sigma", "b")]
        batch += [np.ascontiguousarray(v) for v in (x, h, t0)]

        def measured(c: slice, parts: list[np.ndarray]) -> None:
            # the kernels take the batch's arrays and write the outputs at the chunk's points
            xs, ds = _samples_scratch(kept, n)
            shaped(*batch[:5], c.start, c.stop - c.start, steps, xs, ds)
            _stored_cycles(xs, ds, batch[5], batch[6], m, steps, x_end, cycles, period,
                           envelope, c.start, c.stop - c.start)  # fmt: skip

        _by_chunks(p, measured, [], threads)
        return x_end, cycles, period, envelope

    def run(c: slice, parts: list[np.ndarray]) -> None:
        recorded = parts[4:] if record else [empty, empty]
        _chunk(
            *(np.ascontiguousarray(coef[key][..., c]) for key in ("step", "rows", "sigma", "b")),
            laws["codes"], np.ascontiguousarray(laws["params"][..., c]), laws["ops"],
            laws["consts"], np.ascontiguousarray(x[..., c]), np.ascontiguousarray(h[c]),
            np.ascontiguousarray(t0[c]), m, steps, record, *recorded, *parts[:4],
        )  # fmt: skip

    outputs = [x_end, cycles, period, envelope] + ([samples, slopes] if record else [])
    _by_chunks(p, run, outputs, threads)
    return x_end, cycles, period, envelope


_shaped_chunks: dict[tuple[int, tuple[int, ...]], object] = {}
_scratch = threading.local()


def _samples_scratch(rows: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """This thread's arrays for a shaped window's samples (``rows``, n, stride) and slopes
    (one row fewer), kept from window to window: fresh megabytes for every chunk had cost
    more in page faults than the measurement saves."""
    stride = window_source.row_stride(CHUNK)
    have = getattr(_scratch, "arrays", None)
    if have is None or have[0].shape[0] < rows or have[0].shape[1] != n:
        have = _scratch.arrays = (np.empty((rows, n, stride)), np.empty((rows - 1, n, stride)))
    return have


def shaped_chunk(n: int, codes: tuple[int, ...]):
    """The window compiled for ``n`` states and elements with law ``codes``
    (:mod:`~shimmy_cli.solvers.window_source`), or None where a law has no shaped form:
    imported from its source file, written on first use, and compiled or loaded from the
    disk cache as the other kernels are. ``SHIMMY_SHAPED_WINDOWS=0`` turns them off (the
    generic window then runs every model: the same numbers, where a shape's first compile,
    a few seconds, would not pay)."""
    if setting("SHIMMY_SHAPED_WINDOWS") == "0":
        return None
    key = (n, codes)
    if key not in _shaped_chunks:
        _shaped_chunks[key] = _load_shaped(*key) if window_source.shaped(codes) else None
    return _shaped_chunks[key]


def _load_shaped(n: int, codes: tuple[int, ...]):
    text = window_source.window_source(n, codes, CHUNK, cache=True)
    # the name holds what the compiled code depends on: numba's cache checks the file alone
    digest = hashlib.sha256(
        "\0".join([text, _own_source(), numba.__version__]).encode()
    ).hexdigest()[:16]
    name = f"window_{n}_{'_'.join(map(str, codes)) or 'linear'}_{digest}"
    for folder in _shaped_folders():
        path = folder / f"{name}.py"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            if not path.is_file() or path.read_text() != text:
                scratch = folder / f".{name}.{os.getpid()}.{threading.get_ident()}.tmp"
                try:
                    scratch.write_text(text)
                    os.replace(scratch, path)  # whole or not at all, whoever writes it too
                finally:
                    with contextlib.suppress(OSError):
                        scratch.unlink()
                _drop_stale(folder, name)
            spec = importlib.util.spec_from_file_location(f"shimmy_shaped_{name}", path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[spec.name] = module  # numba's cached code names its module
            spec.loader.exec_module(module)
            return module.chunk
        except (OSError, RuntimeError):  # not writable here, or numba cannot cache beside it
            continue
    # nowhere to write: compiled in memory, every run (as the other kernels then are)
    module = types.ModuleType(f"shimmy_shaped_{name}")
    exec(compile(window_source.window_source(n, codes, CHUNK, cache=False), name, "exec"),
         module.__dict__)  # fmt: skip
    return module.chunk


def _drop_stale(folder: Path, name: str) -> None:
    """Remove the same shape's windows of other kernel versions, and their compiled code."""
    shape = name.rsplit("_", 1)[0]
    # numba keeps a file's compiled code beside it, or under NUMBA_CACHE_DIR in a folder
    # named after the file's folder
    caches = [folder / "__pycache__"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        caches += Path(os.environ["NUMBA_CACHE_DIR"]).glob(f"{folder.name}_*")
    for old in folder.glob(f"{shape}_*.py"):
        if old.stem != name and old.stem.rsplit("_", 1)[0] == shape:
            for stale in [old, *(p for cache in caches for p in cache.glob(f"{old.stem}.*"))]:
                with contextlib.suppress(OSError):
                    stale.unlink()


def _own_source() -> str:
    try:
        return Path(__file__).read_text()
    except OSError:
        return ""


def _shaped_folders() -> list[Path]:
    """Where a shaped window's source may be written, in turn: beside numba's own cache of
    the kernels where one is set, else in this package, else in the user's cache."""
    folders = []
    if os.environ.get("NUMBA_CACHE_DIR"):
        folders.append(Path(os.environ["NUMBA_CACHE_DIR"]) / "shimmy_windows")
    folders.append(Path(__file__).parent / "__pycache__" / "shimmy_windows")
    home = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    folders.append(Path(home) / "shimmy" / "windows")
    return folders


def judge(
    cycles: np.ndarray,
    period: np.ndarray,
    envelope: np.ndarray,
    state: dict[str, np.ndarray],
    rtol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~shimmy_cli.solvers.time_domain._judge` in one compiled pass: the status of
    every point after a window (the time domain's codes), its cycle amplitude (n, P) and its
    decay flag; the same numbers (its numpy form has a score of calls on (n, P) arrays)."""
    n, p = envelope.shape
    verdict = np.empty(p, dtype=np.int64)
    amplitude = np.empty((n, p))
    decaying = np.empty(p, dtype=np.bool_)
    # C order always: a transposed mode shape had compiled the pass a second time
    _judge_points(
        cycles, period, envelope, np.ascontiguousarray(state["shape"]), state["growth"],
        state["history"], state["window_time"], state["envelope"], state["size0"],
        state["limit"], state["decaying"], rtol, verdict, amplitude, decaying,
    )  # fmt: skip
    return verdict, amplitude, decaying


#: The time domain's status codes (time_domain's _OK, _NO_CYCLE, _DIVERGED, _RUNNING).
_OK, _NO_CYCLE, _DIVERGED, _RUNNING = 0, 1, 2, 4


@_jit(inline="always")
def _nan_max(a, b):
    """numpy's maximum: NaN if either is."""
    if a != a or b != b:
        return np.nan
    return a if a >= b else b


@_jit
def _judge_points(
    cycles, period, envelope, shape, growth, history, window_time, envelope_before, size0,
    limit, decaying_before, rtol, verdict, amplitude, decaying,
):  # fmt: skip
    n, p_count = envelope.shape
    for p in range(p_count):
        size = -np.inf
        extent = -np.inf
        for q in range(n):
            moves = np.isfinite(shape[q, p])  # not: the mode leaves the state still
            value = abs(cycles[2, q, p]) / shape[q, p] if moves else 0.0
            size = _nan_max(size, value)
            value = abs(envelope[q, p]) / shape[q, p] if moves else 0.0
            extent = _nan_max(extent, value)
        predicted = np.exp(-abs(growth[p]) * window_time[p])
        within, finite, steady, bounded = True, True, True, True
        for q in range(n):
            moves = np.isfinite(shape[q, p])
            a0, a1, a2 = cycles[0, q, p], cycles[1, q, p], cycles[2, q, p]
            older, previous = history[0, q, p], history[1, q, p]
            sq = shape[q, p]
            noise = _nan_max(abs(a2 - 2.0 * a1 + a0) / sq if moves else 0.0, 1e-12 * size)
            drift = abs(a2 - previous) / sq if moves else 0.0
            drift_before = abs(previous - older) / sq if moves else 0.0
            ratio = (a2 - previous) / (previous - older)
            clear = drift > 10 * noise
            measured = clear and drift_before > 10 * noise and ratio > 0 and ratio < 1
            contraction = ratio if measured else predicted
            remaining = (drift + 3 * noise) * contraction / (1 - contraction) + noise
            if clear and not measured:  # not settled: as time_domain._judge
                remaining = np.inf
            checked = remaining if moves else 0.0
            within = within and checked <= rtol * size
            finite = finite and np.isfinite(checked)
            if measured:
                amplitude[q, p] = a2 + (a2 - previous) * contraction / (1 - contraction)
            else:
                amplitude[q, p] = (a0 + a1 + a2) / 3
            if np.isfinite(period[p]):
                rate = np.log(a2 / a1) / (growth[p] * period[p])
            else:
                rate = np.log(envelope[q, p] / envelope_before[q, p]) / (growth[p] * window_time[p])
            steady = steady and (not moves or abs(rate - 1) <= 0.02)
            bounded = bounded and np.isfinite(envelope[q, p])
        settled = within and finite and np.isfinite(period[p]) and size > 1e-9 * size0[p]
        decaying[p] = growth[p] < 0 and steady
        code = _RUNNING
        if settled:
            code = _OK
        if (decaying[p] and decaying_before[p]) or extent <= 1e-12 * size0[p]:
            code = _NO_CYCLE
        if not bounded or extent > limit[p]:
            code = _DIVERGED
        verdict[p] = code


def _one_step(n: int, codes: tuple[int, ...], generic: bool = False) -> None:
    """A one-point, one-step window of n states and law ``codes``: what compiles or loads it."""
    e = len(codes)
    coef = {
        "step": np.zeros((n, n + 4 * e, 1)), "rows": np.zeros((4 * e + n, n, 1)),
        "sigma": np.zeros((6, e, e, 1)), "b": np.zeros((n, e, 1)),
    }  # fmt: skip
    laws = {
        "codes": np.array(codes, dtype=np.int64), "params": np.zeros((e, 3, 1)),
        "ops": np.zeros((e, 1), dtype=np.int64), "consts": np.zeros((e, 1)),
    }  # fmt: skip
    window(coef, laws, np.ones((n, 1)), np.ones(1), np.zeros(1), 0, 1, generic=generic)


def warm(shapes: Iterable[tuple[int, tuple[int, ...]]] = ()) -> None:
    """Load the compiled window and settling test (from the disk cache, or compile them)
    with a one-step run, and the windows of ``shapes`` ((states, law codes) of models, see
    :func:`shaped_chunk`) too."""
    for n, codes in shapes:
        _one_step(n, codes)
    _one_step(1, (LAW_CODES["quadratic_damper"],), generic=True)
    point = {key: np.ones(1) for key in ("growth", "window_time", "size0", "limit")}
    state = {
        **point, "shape": np.ones((1, 1)), "history": np.ones((2, 1, 1)),
        "envelope": np.ones((1, 1)), "decaying": np.zeros(1, dtype=np.bool_),
    }  # fmt: skip
    judge(np.ones((3, 1, 1)), np.ones(1), np.ones((1, 1)), state, 1e-4)


@_jit
def _flow_rhs(
    a, dirs, inputs, codes, params, ops, consts, dops, dconsts, stack, acting, y, s, w, out
):  # fmt: skip
    """d/dt [x | Phi] = A [x | Phi] + sum_j B_j [g_j(s_j) | g_j'(s_j) c_j . Phi], points last
    (each point its own A (n, n, P), directions B (E, n, P) and law parameters)."""
    n, c1, p_count = y.shape
    e = codes.shape[0]
    for i in range(n):
        for c in range(c1):
            for p in range(p_count):
                out[i, c, p] = a[i, 0, p] * y[0, c, p]
            for k in range(1, n):
                for p in range(p_count):
                    out[i, c, p] += a[i, k, p] * y[k, c, p]
    for j in range(e):
        for c in range(c1):
            for p in range(p_count):
                s[j, c, p] = 0.0
            for k in range(n):
                weight = inputs[j, k]
                if weight != 0.0:
                    for p in range(p_count):
                        s[j, c, p] += weight * y[k, c, p]
        code = codes[j]
        if code == 0:  # the paper's damper, vectorized over the points
            for p in range(p_count):
                x = s[j, 0, p]
                w[j, 0, p] = x * abs(x)
                w[j, 1, p] = 2.0 * abs(x)
        elif code == 4:
            for p in range(p_count):
                x = s[j, 0, p]
                w[j, 0, p] = x * x * x
                w[j, 1, p] = 3.0 * x * x
        else:
            for p in range(p_count):
                x = s[j, 0, p]
                w[j, 0, p] = _unit(code, j, p, x, params, ops, consts, stack)
                w[j, 1, p] = _unit_slope(code, j, p, x, params, dops, dconsts, stack)
        for c in range(2, c1):
            for p in range(p_count):
                w[j, c, p] = w[j, 1, p] * s[j, c, p]
        for p in range(p_count):
            w[j, 1, p] *= s[j, 1, p]
        for i in range(n):
            if acting[j, i]:  # element j acts on state i at some point
                for c in range(c1):
                    for p in range(p_count):
                        out[i, c, p] += dirs[j, i, p] * w[j, c, p]


@_jit
def _euler_stage(y, h, slope, out):
    """out = y + h slope, per point: an RK4 stage's state."""
    n, c1, p_count = y.shape
    for i in range(n):
        for c in range(c1):
            for p in range(p_count):
                out[i, c, p] = y[i, c, p] + h[p] * slope[i, c, p]


@_jit
def _flow_step(args, y, h, half, sixth, k1, k2, k3, k4, tmp, s, w):
    """One RK4 step of [x | Phi] for every point, in place (``half`` and ``sixth`` of ``h``);
    k1 keeps the slopes at its start."""
    n, c1, p_count = y.shape
    _flow_rhs(*args, y, s, w, k1)
    _euler_stage(y, half, k1, tmp)
    _flow_rhs(*args, tmp, s, w, k2)
    _euler_stage(y, half, k2, tmp)
    _flow_rhs(*args, tmp, s, w, k3)
    _euler_stage(y, h, k3, tmp)
    _flow_rhs(*args, tmp, s, w, k4)
    for i in range(n):
        for c in range(c1):
            for p in range(p_count):
                y[i, c, p] += (
                    2.0 * (k2[i, c, p] + k3[i, c, p]) + k1[i, c, p] + k4[i, c, p]
                ) * sixth[p]


@_jit
def _kink(code, j, p, params):
    """Where element j's slope jumps, |s| = this (0: nowhere): freeplay's gap, a power
    law's regularization."""
    if code == 3:
        return params[j, 0, p]
    if code == 1 and params[j, 1, p] > 0.0:
        return params[j, 1, p]
    return 0.0


@_jit
def _field_x(a, dirs, inputs, codes, params, ops, consts, stack, y, p, out):
    """x' of point p alone (the orbit, not Phi)."""
    n = y.shape[0]
    for i in range(n):
        out[i] = 0.0
        for k in range(n):
            out[i] += a[i, k, p] * y[k, 0, p]
    for j in range(codes.shape[0]):
        sj = 0.0
        for k in range(n):
            sj += inputs[j, k] * y[k, 0, p]
        g = _unit(codes[j], j, p, sj, params, ops, consts, stack)
        for i in range(n):
            out[i] += dirs[j, i, p] * g


@_jit
def _kink_fraction(args, y0, y1, f0, h, p, fx):
    """Where in the step of point p from y0 to y1 an element's input first crosses a kink
    (a fraction of the step, on the cubic Hermite interpolant of s), or -1 for none."""
    a, dirs, inputs, codes, params, ops, consts, _, _, stack, _ = args
    n = y0.shape[0]
    best = -1.0
    element = -1
    start_beyond = False
    crossed = 0.0
    computed = False
    for j in range(codes.shape[0]):
        kink = _kink(codes[j], j, p, params)
        if kink <= 0.0:
            continue
        s0 = 0.0
        s1 = 0.0
        for k in range(n):
            s0 += inputs[j, k] * y0[k, 0, p]
            s1 += inputs[j, k] * y1[k, 0, p]
        if (abs(s0) - kink) * (abs(s1) - kink) >= 0.0:
            continue  # no crossing (or both kinks at once: left to the step)
        if not computed:
            _field_x(a, dirs, inputs, codes, params, ops, consts, stack, y1, p, fx)
            computed = True
        target = kink * (1.0 if (s0 if abs(s0) > kink else s1) > 0.0 else -1.0)
        d0 = 0.0
        d1 = 0.0
        for k in range(n):
            d0 += inputs[j, k] * f0[k, 0, p]
            d1 += inputs[j, k] * fx[k]
        d0 *= h
        d1 *= h
        theta = (target - s0) / (s1 - s0)
        for _ in range(8):  # Newton on the Hermite cubic H(theta) = target
            t2 = theta * theta
            t3 = t2 * theta
            value = (2 * t3 - 3 * t2 + 1) * s0 + (t3 - 2 * t2 + theta) * d0
            value += (3 * t2 - 2 * t3) * s1 + (t3 - t2) * d1
            slope = (6 * t2 - 6 * theta) * (s0 - s1) + (3 * t2 - 4 * theta + 1) * d0
            slope += (3 * t2 - 2 * theta) * d1
            if slope == 0.0:
                break
            theta = min(max(theta - (value - target) / slope, 0.0), 1.0)
        if 0.0 < theta < 1.0 and (best < 0.0 or theta < best):
            best = theta
            element = j
            start_beyond = abs(s0) > kink
            crossed = target
    return best, element, start_beyond, crossed


#: Tries of a split step's first part (Newton on where it must end: on the kink).
_SPLIT_ATTEMPTS = 5


@_jit
def _split_step(one, y0, theta, h, j, start_beyond, target, fx):
    """The step of one point (``one``: its arrays, C-ordered, A, directions and parameters
    copied out of the batch's; y0 (n, n + 1, 1)) in two parts, at the fraction theta where
    element j's input reaches the kink at ``target``, each part with the law held on its
    side; theta is corrected by Newton's method until the first part ends on the kink (the
    estimate from the unsplit step is only as good as that step)."""
    a, dirs, inputs, codes, locked, ops, consts, _, _, stack, _ = one
    n, c1 = y0.shape[0], y0.shape[1]
    e = codes.shape[0]
    k1 = np.empty((n, c1, 1))
    k2 = np.empty((n, c1, 1))
    k3 = np.empty((n, c1, 1))
    k4 = np.empty((n, c1, 1))
    tmp = np.empty((n, c1, 1))
    s = np.empty((e, c1, 1))
    w = np.empty((e, c1, 1))
    part = y0.copy()
    for attempt in range(_SPLIT_ATTEMPTS):
        locked[j, 2, 0] = 2.0 if start_beyond else 1.0
        part = y0.copy()
        first = theta * h
        _flow_step(one, part, np.full(1, first), np.full(1, 0.5 * first),
                   np.full(1, first / 6.0), k1, k2, k3, k4, tmp, s, w)  # fmt: skip
        reached = 0.0
        for k in range(n):
            reached += inputs[j, k] * part[k, 0, 0]
        if abs(reached - target) <= 1e-13 * abs(target) or attempt == _SPLIT_ATTEMPTS - 1:
            break
        # point 0 as an int64: a literal 0 would compile _field_x a second time
        _field_x(a, dirs, inputs, codes, locked, ops, consts, stack, part, np.int64(0), fx)
        rate = 0.0
        for k in range(n):
            rate += inputs[j, k] * fx[k]
        if rate == 0.0:
            break
        theta = min(max(theta - (reached - target) / (rate * h), 0.0), 1.0)
    locked[j, 2, 0] = 1.0 if start_beyond else 2.0
    rest = (1.0 - theta) * h
    _flow_step(one, part, np.full(1, rest), np.full(1, 0.5 * rest), np.full(1, rest / 6.0),
               k1, k2, k3, k4, tmp, s, w)  # fmt: skip
    return part


@_jit
def _acting(dirs):
    """(E, n): whether element j acts on state i at some point of directions (E, n, P)."""
    e, n, p_count = dirs.shape
    acting = np.zeros((e, n), dtype=np.bool_)
    for j in range(e):
        for i in range(n):
            for p in range(p_count):
                if dirs[j, i, p] != 0.0:
                    acting[j, i] = True
    return acting


#: Up to this many points (and no kink) the flow runs point after point (:func:`_few_chunk`).
_FEW_POINTS = 4


def compiled_sizes(n: int) -> tuple:
    """The sizes of the few-point flow for n states as tuples, whose lengths (n, n + 1, 1)
    numba compiles in: a kernel given these is compiled once per n and its loops over the
    states and columns unroll (the paper's two-point flow 2.6x faster)."""
    return ((0.0,) * n, (0.0,) * (n + 1), (0.0,))


@_jit(inline="always")
def _few_rhs(args, p, y, out, columns, states):
    """d/dt [x | Phi] of point p alone (:func:`_flow_rhs`, ``args`` its arrays), y and out
    (n, n + 1), in its first ``len(columns)`` columns (1: the orbit alone), n = len(states)
    (:func:`compiled_sizes`). Inlined: a call per stage cost as much."""
    a, dirs, inputs, codes, params, ops, consts, dops, dconsts, stack, acting = args
    n = len(states)
    for i in range(n):
        for c in range(len(columns)):
            total = a[i, 0, p] * y[0, c]
            for k in range(1, n):
                total += a[i, k, p] * y[k, c]
            out[i, c] = total
    for j in range(codes.shape[0]):
        x = 0.0
        for k in range(n):
            if inputs[j, k] != 0.0:
                x += inputs[j, k] * y[k, 0]
        code = codes[j]
        if code == 0:
            g, slope = x * abs(x), 2.0 * abs(x)
        elif code == 4:
            g, slope = x * x * x, 3.0 * x * x
        else:
            g = _unit(code, j, p, x, params, ops, consts, stack)
            slope = _unit_slope(code, j, p, x, params, dops, dconsts, stack)
        # every state others act on, as _flow_rhs: there 0 * inf is NaN
        for i in range(n):
            if acting[j, i]:
                out[i, 0] += dirs[j, i, p] * g
        for c in range(1, len(columns)):
            sc = 0.0
            for k in range(n):
                if inputs[j, k] != 0.0:
                    sc += inputs[j, k] * y[k, c]
            for i in range(n):
                if acting[j, i]:
                    out[i, c] += dirs[j, i, p] * (slope * sc)


@_jit(inline="always")
def _stage_input(tmp, y, weight, k, columns, states):
    """tmp = y + weight k, in the first ``len(columns)`` columns: the next RK4 stage's input."""
    for i in range(len(states)):
        for c in range(len(columns)):
            tmp[i, c] = y[i, c] + weight * k[i, c]


@_jit
def _few_steps(args, p, y, k1, k2, k3, k4, tmp, hp, steps, xs, fs, columns, states):
    """``steps`` RK4 steps of point p's [x | Phi] in its first ``len(columns)`` columns,
    then its slope at the end into k1."""
    n = len(states)
    half = 0.5 * hp
    sixth = hp / 6.0
    for k in range(steps):
        _few_rhs(args, p, y, k1, columns, states)
        _stage_input(tmp, y, half, k1, columns, states)
        _few_rhs(args, p, tmp, k2, columns, states)
        _stage_input(tmp, y, half, k2, columns, states)
        _few_rhs(args, p, tmp, k3, columns, states)
        _stage_input(tmp, y, hp, k3, columns, states)
        _few_rhs(args, p, tmp, k4, columns, states)
        for i in range(n):
            fs[k, i, p] = k1[i, 0]
            for c in range(len(columns)):
                y[i, c] += (2.0 * (k2[i, c] + k3[i, c]) + k1[i, c] + k4[i, c]) * sixth
            xs[k + 1, i, p] = y[i, 0]
    _few_rhs(args, p, y, k1, columns, states)


@_jit
def _few_chunk(
    a, dirs, inputs, codes, params, ops, consts, dops, dconsts, x0, h, steps, x_end, phi_end,
    f_end, xs, fs, sizes,
):  # fmt: skip
    """:func:`_flow_chunk` point after point, each point's [x | Phi] (n, n + 1) in arrays of
    its own: for a few points (continuation flows two) loops over the points cost more to
    enter than their arithmetic. The same arithmetic in the same order. ``sizes``:
    :func:`compiled_sizes`, so a compile for each n (its loops unroll)."""
    states, full, _ = sizes
    args = (a, dirs, inputs, codes, params, ops, consts, dops, dconsts,
            _stack(ops, dops), _acting(dirs))  # fmt: skip
    work = _few_work(len(states))
    for p in range(x0.shape[1]):
        _few_point(args, p, x0, h, steps, work, x_end, phi_end, f_end, xs, fs, full, states)


@_jit
def _stack(ops, dops):
    """The expression programs' stack."""
    return np.empty(max(ops.shape[1], dops.shape[1], 1))


@_jit
def _few_work(n):
    """y, k1..k4 and the stage input of one point's [x | Phi], (n, n + 1) each."""
    return (np.zeros((n, n + 1)), np.empty((n, n + 1)), np.empty((n, n + 1)),
            np.empty((n, n + 1)), np.empty((n, n + 1)), np.empty((n, n + 1)))  # fmt: skip


@_jit
def _few_point(args, p, x0, h, steps, work, x_end, phi_end, f_end, xs, fs, columns, states):
    """Point p of :func:`_few_chunk` in ``work`` (:func:`_few_work`): its [x | Phi] in the
    first ``len(columns)`` columns, 1 for the orbit alone (its Phi is then NaN: a derivative
    by differences). Each column count its own compile: shooting's flows never need 1."""
    y, k1, k2, k3, k4, tmp = work
    n = len(states)
    y[:] = 0.0
    for i in range(n):
        y[i, 0] = x0[i, p]
        y[i, 1 + i] = 1.0
        xs[0, i, p] = x0[i, p]
    _few_steps(args, p, y, k1, k2, k3, k4, tmp, h[p], steps, xs, fs, columns, states)
    for i in range(n):
        x_end[i, p] = y[i, 0]
        f_end[i, p] = k1[i, 0]
        fs[steps, i, p] = k1[i, 0]
        for c in range(n):
            phi_end[i, c, p] = y[i, 1 + c] if len(columns) > 1 else np.nan


@_jit
def _flow_chunk(
    a, dirs, inputs, codes, params, ops, consts, dops, dconsts, x0, h, steps, kinked, x_end,
    phi_end, f_end, xs, fs,
):  # fmt: skip
    n, p_count = x0.shape
    e = codes.shape[0]
    c1 = n + 1
    stack = np.empty(max(ops.shape[1], dops.shape[1], 1))
    y = np.zeros((n, c1, p_count))
    for i in range(n):
        for p in range(p_count):
            y[i, 0, p] = x0[i, p]
            y[i, 1 + i, p] = 1.0
            xs[0, i, p] = x0[i, p]
    k1 = np.empty((n, c1, p_count))
    k2 = np.empty((n, c1, p_count))
    k3 = np.empty((n, c1, p_count))
    k4 = np.empty((n, c1, p_count))
    tmp = np.empty((n, c1, p_count))
    before = np.empty((n, c1, p_count))
    s = np.empty((e, c1, p_count))
    w = np.empty((e, c1, p_count))
    fx = np.empty(n)
    acting = _acting(dirs)
    half = np.empty(p_count)
    sixth = np.empty(p_count)
    for p in range(p_count):
        half[p] = 0.5 * h[p]
        sixth[p] = h[p] / 6.0
    args = (a, dirs, inputs, codes, params, ops, consts, dops, dconsts, stack, acting)
    for k in range(steps):
        if kinked:  # loops, not before[:] = y: numba's slice assignment costs seconds to compile
            for i in range(n):
                for c in range(c1):
                    for p in range(p_count):
                        before[i, c, p] = y[i, c, p]
        _flow_step(args, y, h, half, sixth, k1, k2, k3, k4, tmp, s, w)
        for i in range(n):
            for p in range(p_count):
                fs[k, i, p] = k1[i, 0, p]
        if kinked:  # a step across a kink: again in two, split where the input crosses it
            for p in range(p_count):
                theta, j, start_beyond, target = _kink_fraction(args, before, y, k1, h[p], p, fx)
                if theta > 0.0:
                    # copies: C-ordered as args' arrays, so that the callees compile once
                    one = (a[:, :, p : p + 1].copy(), dirs[:, :, p : p + 1].copy(), inputs, codes,
                           params[:, :, p : p + 1].copy(), ops, consts, dops, dconsts, stack,
                           acting)  # fmt: skip
                    part = _split_step(one, before[:, :, p : p + 1].copy(), theta, h[p], j,
                                       start_beyond, target, fx)  # fmt: skip
                    for i in range(n):
                        for c in range(c1):
                            y[i, c, p] = part[i, c, 0]
        for i in range(n):
            for p in range(p_count):
                xs[k + 1, i, p] = y[i, 0, p]
    _flow_rhs(*args, y, s, w, k1)
    for i in range(n):
        for p in range(p_count):
            x_end[i, p] = y[i, 0, p]
            f_end[i, p] = k1[i, 0, p]
            fs[steps, i, p] = k1[i, 0, p]
            for c in range(n):
                phi_end[i, c, p] = y[i, 1 + c, p]


def flow(
    a: np.ndarray,
    directions: np.ndarray,
    inputs: np.ndarray,
    laws: dict[str, np.ndarray],
    x0: np.ndarray,
    h: np.ndarray,
    steps: int,
    split_kinks: bool = True,
) -> tuple[np.ndarray, ...]:
    """RK4 for the orbits and their variational equations over ``steps`` steps (shooting's
    flow, :func:`~shimmy_cli.solvers.shooting._flow`): x(end) (n, P), Phi(end) (n, n, P),
    x'(end), and the samples and slopes of x (steps + 1, n, P). Every point has its own
    A (n, n, P), element directions (E, n, P) and law parameters (``laws["params"]``,
    (E, 3, P)); the inputs c_j (E, n) are shared. A step across a kinked law's kink is taken
    in two parts that meet on the kink (``split_kinks``), each with the law on its side:
    RK4 straddling freeplay's kink had put Floquet multipliers up to 27 % off. Up to four
    points without kinks flow point after point with n compiled in (:func:`compiled_sizes`:
    a compile for each n, 3.5x faster than with n as data, shared with continuation's)."""
    n, p = x0.shape
    sizes = compiled_sizes(n)
    out = [np.empty((n, p)), np.empty((n, n, p)), np.empty((n, p))]
    xs, fs = np.empty((steps + 1, n, p)), np.empty((steps + 1, n, p))
    kinked = split_kinks and laws.get("kinked", True)

    def run(c: slice, parts: list[np.ndarray]) -> None:
        args = (
            np.ascontiguousarray(a[..., c]), np.ascontiguousarray(directions[..., c]),
            np.ascontiguousarray(inputs), laws["codes"], np.ascontiguousarray(laws["params"][..., c]),
            laws["ops"], laws["consts"], laws["dops"], laws["dconsts"],
            np.ascontiguousarray(x0[..., c]), np.ascontiguousarray(h[c]), steps,
        )  # fmt: skip
        if p <= _FEW_POINTS and not kinked:  # its own entry: compiled only where used
            _few_chunk(*args, *parts, sizes)
        else:
            _flow_chunk(*args, kinked, *parts)

    if p <= CHUNK:  # one chunk: the outputs are fresh and contiguous already
        run(slice(0, p), [*out, xs, fs])
    else:
        _by_chunks(p, run, [*out, xs, fs])
    return out[0], out[1], out[2], xs, fs


@_jit
def _solve_in_place(matrix, rhs):
    """rhs := matrix^-1 rhs by Gaussian elimination with partial pivoting (LAPACK's pivots,
    not its rounding); False if a pivot is zero or not finite. ``matrix`` is overwritten."""
    k = rhs.shape[0]
    for col in range(k):
        pivot = col
        for r in range(col + 1, k):
            if abs(matrix[r, col]) > abs(matrix[pivot, col]):
                pivot = r
        if matrix[pivot, col] == 0.0 or not np.isfinite(matrix[pivot, col]):
            return False
        if pivot != col:
            for c in range(k):
                matrix[col, c], matrix[pivot, c] = matrix[pivot, c], matrix[col, c]
            rhs[col], rhs[pivot] = rhs[pivot], rhs[col]
        for r in range(col + 1, k):
            factor = matrix[r, col] / matrix[col, col]
            for c in range(col + 1, k):
                matrix[r, c] -= factor * matrix[col, c]
            rhs[r] -= factor * rhs[col]
    for col in range(k - 1, -1, -1):
        total = rhs[col]
        for c in range(col + 1, k):
            total -= matrix[col, c] * rhs[c]
        rhs[col] = total / matrix[col, col]
    return True


@_jit
def _residual_flow(model, u, dv, steps, work, sizes):
    """G(u) and dG/du of continuation's shooting residual into ``work`` (as
    :meth:`~shimmy_cli.solvers.continuation._Orbits.flow`): x0 and V + dv flowed together,
    the second point's orbit alone. Laws without kinks only: calling the kink-splitting
    flow from here would have this kernel compile it again (18 s more on a first run)."""
    a0, a1, dirs, inputs, codes, params, ops, consts, dops, dconsts, free = model
    x0, a, h, x_end, phi, f_end, xs, fs, g, jac = work
    n = len(sizes[0])
    for i in range(n):
        x0[i, 0] = 0.0
    for i in range(n - 1):
        x0[free[i], 0] = u[i]
    for i in range(n):
        x0[i, 1] = x0[i, 0]
    v = u[n]
    for i in range(n):
        for k in range(n):
            a[i, k, 0] = a0[i, k] + v * a1[i, k]
            a[i, k, 1] = a0[i, k] + (v + dv) * a1[i, k]
    h[0] = 0.5 * u[n - 1] / steps
    h[1] = h[0]
    # the second point's orbit alone: from V + dv, a derivative by differences
    states, full, one = sizes
    args = (a, dirs, inputs, codes, params, ops, consts, dops, dconsts,
            _stack(ops, dops), _acting(dirs))  # fmt: skip
    flowed = _few_work(n)
    # points as int64s: literals would compile _few_point again for each
    _few_point(args, np.int64(0), x0, h, steps, flowed, x_end, phi, f_end, xs, fs, full, states)
    _few_point(args, np.int64(1), x0, h, steps, flowed, x_end, phi, f_end, xs, fs, one, states)
    for i in range(n):
        g[i] = x_end[i, 0] + x0[i, 0]
        for c in range(n - 1):
            jac[i, c] = phi[i, free[c], 0] + (1.0 if i == free[c] else 0.0)
        jac[i, n - 1] = 0.5 * f_end[i, 0]
        jac[i, n] = (x_end[i, 1] - x_end[i, 0]) / dv


@_jit
def _orbit_size(x0, floor):
    """max |x0| of the first point, at least ``floor``."""
    size = floor
    for i in range(x0.shape[0]):
        size = max(size, abs(x0[i, 0]))
    return size


@_jit
def arclength_newton(
    model, pred, start, tangent, scale, dv, tol, floor_tol, iterations, steps, sizes
):  # fmt: skip
    """Continuation's corrector, every iteration compiled: Newton's method on
    [G(u); t . (u - pred) / scale] = 0 from ``start`` with ``steps`` RK4 steps a half period
    (:func:`~shimmy_cli.solvers.continuation._arclength_newton`, the same tests in the same
    order). ``model`` holds A0, A1, the elements' arrays for two points (laws without kinks)
    and the free coordinates; ``sizes`` are :func:`compiled_sizes` (n, the states, compiled
    in: the flows' loops unroll). Returns u, converged, iterations, and the last flow's G,
    dG/du, Phi and samples and slopes of x."""
    n = len(sizes[0])
    if model[0].shape[0] != n or pred.shape[0] != n + 1 or start.shape[0] != n + 1:
        raise ValueError("arclength_newton: sizes are not the model's")
    x0 = np.zeros((n, 2))
    work = (x0, np.empty((n, n, 2)), np.empty(2), np.empty((n, 2)), np.empty((n, n, 2)),
            np.empty((n, 2)), np.empty((steps + 1, n, 2)), np.empty((steps + 1, n, 2)),
            np.empty(n), np.empty((n, n + 1)))  # fmt: skip
    g, jac = work[8], work[9]
    full = np.empty((n + 1, n + 1))
    rhs = np.empty(n + 1)
    u = start.copy()
    size = scale[0]
    last_step = np.inf
    status = 0  # 1 converged, -1 failed, 0 out of iterations
    it = 0
    while it < iterations:
        it += 1
        _residual_flow(model, u, dv, steps, work, sizes)
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(jac))):
            status = -1
            break
        residual = np.abs(g).max() / _orbit_size(x0, 1e-3 * size)
        if it > 1 and residual <= tol:
            status = 1
            break
        # an unstable orbit amplifies rounding by its largest multiplier: once Newton's
        # steps are at rounding, the residual is as small as this orbit allows
        if it > 1 and last_step <= 1e-11 and residual <= floor_tol:
            status = 1
            break
        along = 0.0
        for c in range(n + 1):
            along += tangent[c] * ((u[c] - pred[c]) / scale[c])
        for r in range(n):
            for c in range(n + 1):
                full[r, c] = jac[r, c]
            rhs[r] = -g[r]
        for c in range(n + 1):
            full[n, c] = tangent[c] / scale[c]
        rhs[n] = -along
        if not _solve_in_place(full, rhs):
            status = -1
            break
        last_step = 0.0
        for c in range(n + 1):
            u[c] += rhs[c]
            last_step = max(last_step, abs(rhs[c] / scale[c]))
        if u[n - 1] <= 0.0:
            status = -1
            break
    if status == 0:
        _residual_flow(model, u, dv, steps, work, sizes)
        ok = np.abs(g).max() <= tol * _orbit_size(x0, 1e-3 * size)
        status = 1 if ok else -1
    phi, xs, fs = work[4], work[6], work[7]
    return (u, status == 1, it, g.copy(), jac.copy(), phi[:, :, 0].copy(), xs[:, :, 0].copy(),
            fs[:, :, 0].copy(), work[2][0])  # fmt: skip


@_jit
def bordered_tangent(jac, scale, previous):
    """Continuation's tangent from the bordered system [dG/du * scale; previous] t = e_last
    (:func:`~shimmy_cli.solvers.continuation._tangent`, the same tests): the unit t and
    True, or False where it is no null vector there (the caller then takes the SVD's)."""
    n, k = jac.shape
    t = np.full(k, np.nan)
    if n != k - 1 or previous.shape[0] != k or scale.shape[0] != k:
        return t, False
    full = np.empty((k, k))
    rhs = np.zeros(k)
    biggest = 0.0
    for r in range(n):
        for c in range(k):
            full[r, c] = jac[r, c] * scale[c]
            biggest = max(biggest, abs(full[r, c]))
    for c in range(k):
        full[n, c] = previous[c]
    rhs[n] = 1.0
    if not _solve_in_place(full.copy(), rhs):
        return t, False
    norm = 0.0
    along = 0.0
    for c in range(k):
        norm += rhs[c] * rhs[c]
        along += rhs[c] * previous[c]
    norm = math.sqrt(norm)
    residual = 0.0
    for r in range(n):
        total = 0.0
        for c in range(k):
            total += full[r, c] * rhs[c]
        residual = max(residual, abs(total))
    null = residual <= 1e-8 * biggest * norm
    if not (np.isfinite(norm) and norm > 0.0 and along > 0.0 and null):
        return t, False
    for c in range(k):
        t[c] = rhs[c] / norm
    return t, True


@_jit
def orbit_amplitudes(xs, fs, h, columns):
    """:func:`orbit_amplitude` of the orbits ``columns`` of samples ``xs`` and slopes ``fs``
    (K + 1, n, P), each at its step ``h`` (P,): (n, columns.size), as shooting's numpy form
    (its hermite_extrema, then the largest |x| over the intervals) bit for bit where the
    samples and slopes are finite; NaN where any is not (numpy's gives inf for an inf
    sample, and may pass over a NaN slope)."""
    n = xs.shape[1]
    out = np.empty((n, columns.size))
    for q in range(columns.size):
        p = columns[q]
        hp = h[p]
        for i in range(n):
            top = -np.inf
            bottom = np.inf
            finite = True
            for k in range(xs.shape[0]):
                finite &= (xs[k, i, p] - xs[k, i, p] == 0.0) & (fs[k, i, p] - fs[k, i, p] == 0.0)
            if not finite:
                out[i, q] = np.nan  # as numpy's maximum: a blown-up orbit has no amplitude
                continue
            for k in range(xs.shape[0] - 1):
                hi, lo = _hermite_extrema(xs[k, i, p], xs[k + 1, i, p], fs[k, i, p],
                                          fs[k + 1, i, p], hp)  # fmt: skip
                top = max(top, hi)
                bottom = min(bottom, lo)
            out[i, q] = abs(max(top, -bottom))
    return out


@_jit
def orbit_amplitude(xs, fs, h):
    """max |x_i| over the cubic Hermite interpolant of samples ``xs`` and slopes ``fs``
    (K + 1, n) at step h, per state (continuation's amplitudes, as its numpy form)."""
    n = xs.shape[1]
    out = np.empty(n)
    for i in range(n):
        top = -np.inf
        bottom = np.inf
        if not (np.all(np.isfinite(xs[:, i])) and np.all(np.isfinite(fs[:, i]))):
            out[i] = np.nan  # as numpy's: a blown-up orbit has no amplitude
            continue
        for k in range(xs.shape[0] - 1):
            hi, lo = _hermite_extrema(xs[k, i], xs[k + 1, i], fs[k, i], fs[k + 1, i], h)
            top = max(top, hi)
            bottom = min(bottom, lo)
        out[i] = abs(max(top, -bottom))
    return out
