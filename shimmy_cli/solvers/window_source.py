"""Source of the time-domain window's RK4 step compiled for one model shape.

The generic window (:func:`~shimmy_cli.solvers.kernels._chunk`) loops over a model's states,
elements and RK4 stages, and within each loop over the points of a chunk, so every stage's
inputs and forces pass through arrays. With the shape fixed in the source (n states, E
elements, each with a law written out here), one loop over the points holds a whole folded
RK4 step (:func:`~shimmy_cli.solvers.time_domain._rk4_coefficients`) in registers, and the
compiler vectorizes it across points. Its arithmetic is the generic window's, term for term
in the same order, so the numbers are the same bit for bit. The window keeps its samples
and measures its last three cycles once, at its end
(:func:`~shimmy_cli.solvers.kernels._stored_cycles`); a window too long to keep runs the
generic one, which measures every interval as it steps.

:mod:`~shimmy_cli.solvers.kernels` writes each shape's source to a file once (numba caches
compiled code only for a function with a source file) and imports it from there.
"""

from __future__ import annotations

#: The laws written into the source, by kernel law code; a model with another law runs the
#: generic window.
SHAPED_LAWS = {0: "{s} * abs({s})", 4: "{s} * {s} * {s}"}


#: Bytes a chunk's window may keep of its samples and slopes (each thread's, reused) to
#: measure them at its end: 1.2 MB for three states over six periods, 11 MB where the step
#: refines 8x near V0; a longer window runs the generic one, which measures as it steps.
STORED_BYTES = 16 * 1024**2


def stored_rows(n: int, steps: int, chunk: int) -> int:
    """Rows of samples (steps + 2) a chunk of ``n`` states keeps, or 0 where they would take
    more than STORED_BYTES (with as many rows of slopes, steps + 1): no shaped window."""
    fits = (2 * steps + 3) * n * row_stride(chunk) * 8 <= STORED_BYTES
    return steps + 2 if fits else 0


def row_stride(chunk: int) -> int:
    """Doubles between two rows of a chunk's coefficients and states: rows a multiple of
    1 KiB apart (128 points) had fallen on a few L1 sets, and a step's fifty coefficient rows
    evicted each other (a step took 4x as long)."""
    return chunk + 4


def shaped(codes: tuple[int, ...]) -> bool:
    """Whether elements with these kernel law codes have a shaped step."""
    return all(code in SHAPED_LAWS for code in codes)


def window_source(n: int, codes: tuple[int, ...], chunk: int, cache: bool) -> str:
    """The module source of the window for ``n`` states and elements with law ``codes``.

    It defines ``chunk(step, rows, sigma, bt, x, p0, p_count, steps, xs, ds)``: the RK4
    steps of :func:`~shimmy_cli.solvers.kernels._chunk` for one chunk of at most ``chunk``
    points of the batch's arrays, from point p0 (no copies of a chunk's slices),
    every sample and slope into ``xs`` and ``ds`` (:func:`stored_rows` rows, ``n``,
    row_stride(chunk)), which :func:`~shimmy_cli.solvers.kernels._stored_cycles` then
    measures (compiled once for every shape); ``cache`` is numba's option.
    """
    if not shaped(codes):
        raise ValueError(f"no shaped step for law codes {codes}")
    e = len(codes)
    n_rows, n_cols = 4 * e + n, n + 4 * e
    stride = row_stride(chunk)
    # rows of the flat coefficient array: the stages' input rows and A, sigma, b, the step
    sig0 = n_rows * n
    bt0 = sig0 + 6 * e * e
    st0 = bt0 + n * e
    c_rows = st0 + n * n_cols

    def c(row: int) -> str:
        return f"c[{row * stride} + p]"

    def law(j: int, s: str) -> str:
        return SHAPED_LAWS[codes[j]].format(s=s)

    lines = [f"x{i} = xc[{i * stride} + p]" for i in range(n)]
    for r in range(n_rows):  # the stage-1 inputs, s_2..s_4's rows, then A x
        lines.append(f"q{r} = " + " + ".join(f"{c(r * n + i)} * x{i}" for i in range(n)))
    lines += [f"g1_{j} = {law(j, f'q{j}')}" for j in range(e)]
    for i in range(n):  # the sample's slope, A x + sum_j b_j g_j(s_1)
        terms = "".join(f" + {c(bt0 + i * e + j)} * g1_{j}" for j in range(e))
        lines.append(f"dc[{i * stride} + p] = q{4 * e + i}{terms}")
    # each stage's inputs take the earlier stages' forces, in the generic window's order
    for stage, (first, targets) in enumerate([(0, (1, 2, 3)), (3, (2, 3)), (5, (3,))], 2):
        for offset, target in enumerate(targets):
            for j in range(e):
                weights = [c(sig0 + ((first + offset) * e + j) * e + ll) for ll in range(e)]
                terms = "".join(f" + {wt} * g{stage - 1}_{ll}" for ll, wt in enumerate(weights))
                lines.append(f"q{target * e + j} = q{target * e + j}{terms}")
        lines += [f"g{stage}_{j} = {law(j, f'q{(stage - 1) * e + j}')}" for j in range(e)]
    for i in range(n):  # x+ = P(H) x + sum_i W_i g(s_i)
        parts = []
        for col in range(n_cols):
            value = f"x{col}" if col < n else f"g{(col - n) // e + 1}_{(col - n) % e}"
            parts.append(f"{c(st0 + i * n_cols + col)} * {value}")
        lines.append(f"xn[{i * stride} + p] = " + " + ".join(parts))
    body = "\n".join(" " * 8 + line for line in lines)

    return f'''"""The time-domain window for {n} states and law codes {codes}
(generated by shimmy_cli.solvers.window_source)."""

import numba
import numpy as np

OPTIONS = dict(cache={cache}, error_model="numpy", nogil=True)


@numba.njit(**OPTIONS)
def step(c, xc, xn, dc, p_count):
    """One RK4 step of every point: x' at xc into dc, the next state into xn."""
    for p in range(p_count):
{body}


@numba.njit(**OPTIONS)
def chunk(step_coef, rows, sigma, bt, x, p0, p_count, steps, xs, ds):
    """``steps`` steps of the chunk of points p0 to p0 + p_count of x and the coefficients,
    every sample and slope into ``xs`` and ``ds`` (steps + 2 and steps + 1 rows at least)."""
    if p_count > {chunk}:
        raise ValueError("more points than a chunk")
    c = np.zeros({c_rows * stride})
    for r in range({n_rows}):
        for i in range({n}):
            for p in range(p_count):
                c[(r * {n} + i) * {stride} + p] = rows[r, i, p0 + p]
    for k in range(6):
        for j in range({e}):
            for ll in range({e}):
                for p in range(p_count):
                    c[({sig0} + (k * {e} + j) * {e} + ll) * {stride} + p] = sigma[k, j, ll, p0 + p]
    for i in range({n}):
        for j in range({e}):
            for p in range(p_count):
                c[({bt0} + i * {e} + j) * {stride} + p] = bt[i, j, p0 + p]
        for j in range({n_cols}):
            for p in range(p_count):
                c[({st0} + i * {n_cols} + j) * {stride} + p] = step_coef[i, j, p0 + p]
    if xs.shape[0] < steps + 2 or ds.shape[0] < steps + 1:
        raise ValueError("no room for the window's samples")
    for i in range({n}):
        for p in range(p_count):
            xs[0, i, p] = x[i, p0 + p]
    for k in range(steps + 1):
        step(c, xs[k].reshape({n * stride}), xs[k + 1].reshape({n * stride}),
             ds[k].reshape({n * stride}), p_count)
'''
