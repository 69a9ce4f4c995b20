"""Linear stability: eigenvalues of Eq. (14) over velocity and the critical speeds V0.

The linearization at rest is ``M x' + (K0 + V K1 + sum_j f_j'(0) d_j c_j^T) x = 0`` (K0 below includes
the elements' slopes at rest, :attr:`ShimmyModel.linear_stiffness`); its eigenvalues s solve
``(s M + K0 + V K1) u = 0`` (Eq. 14 with s = i Omega_0 at the boundary). A crossing of the
stability boundary is a Hopf point when a complex pair crosses (a limit cycle is born there)
and a divergence when a real eigenvalue crosses zero (no limit cycle).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Literal

import numpy as np

from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.roots import brent_root

__all__ = [
    "CERTIFIED_ERROR",
    "MULTIPLIER_ERROR",
    "NEUTRAL_TOLERANCE",
    "Crossing",
    "batch_eigenvalues",
    "critical_speeds",
    "critical_speeds_batch",
    "eigenvalue_crossings",
    "eigenvalues",
    "eigenvalues_3",
    "margin_of",
    "neutral_counts",
    "neutral_mode_count",
    "spectra",
    "stability_margin",
    "unstable",
]

try:  # numpy's own eigenvalue routine, which np.linalg.eigvals calls after its checks
    from numpy.linalg._umath_linalg import eigvals as _eigvals_gufunc
except ImportError:  # pragma: no cover - a numpy that moved it: np.linalg.eigvals throughout
    _eigvals_gufunc = None


@dataclass(frozen=True)
class Crossing:
    """One crossing of the linear stability boundary.

    Attributes
    ----------
    V0 : float
        Critical velocity (model velocity units).
    omega0 : float
        Frequency of the crossing pair, rad/s (0 for a divergence).
    kind : {"hopf", "divergence"}
    direction : {"destabilizing", "restabilizing"}
        Whether the linear system becomes unstable or stable again as V increases through V0.
    """

    V0: float
    omega0: float
    kind: Literal["hopf", "divergence"]
    direction: Literal["destabilizing", "restabilizing"]


def eigenvalues(model: ShimmyModel, velocities: float | np.ndarray) -> np.ndarray:
    """Eigenvalues of ``x' = A(V) x`` for every velocity, sorted by decreasing real part.

    Returns an array of shape ``velocities.shape + (n,)``; one batched eigen-solve.
    """
    s = np.linalg.eigvals(model.state_matrix(velocities))
    order = np.argsort(-s.real, axis=-1, kind="stable")
    return np.take_along_axis(s, order, axis=-1)


def spectra(matrices: np.ndarray) -> np.ndarray:
    """Eigenvalues of matrices (..., n, n): ``np.linalg.eigvals``, bit for bit, without the
    20 us its checks cost on a few small float64 matrices (a branch point's step plan and
    multipliers); numpy's own call for other types and wherever its checks or LAPACK fail."""
    a = np.asarray(matrices)
    if (
        _eigvals_gufunc is None
        or a.dtype != np.float64  # numpy's own result types
        or a.ndim < 2
        or a.shape[-1] != a.shape[-2]
        or a.size == 0
        or not np.isfinite(a).all()
    ):
        return np.linalg.eigvals(a)  # its errors and its empty results
    with np.errstate(all="ignore"):  # as numpy's: LAPACK's failure flags no warning
        w = _eigvals_gufunc(a, signature="d->D")
    if np.isnan(w).any():  # LAPACK did not converge: numpy's LinAlgError
        return np.linalg.eigvals(a)
    return w if w.imag.any() else w.real  # real where every imaginary part is 0, as numpy


#: Eigenvalues within this fraction of the spectral radius of 0 are neutral (a free
#: coordinate, say): a mode neutral over the whole range neither shimmies nor diverges.
NEUTRAL_TOLERANCE = 1e-10


def neutral_counts(s: np.ndarray) -> np.ndarray:
    """Per spectrum (last axis = eigenvalues), how many eigenvalues are ~0; the minimum over
    the velocities (the next-to-last axis) is the number of modes neutral at every one."""
    mag = np.abs(s)
    return (mag <= NEUTRAL_TOLERANCE * mag.max(axis=-1, keepdims=True)).sum(axis=-1).min(axis=-1)


def neutral_mode_count(model: ShimmyModel, velocities: np.ndarray) -> int:
    """How many eigenvalues stay at 0 (within ``NEUTRAL_TOLERANCE``) at every velocity."""
    return int(neutral_mode_counts([model], velocities)[0])


def neutral_mode_counts(models: list[ShimmyModel], velocities: np.ndarray) -> np.ndarray:
    """:func:`neutral_mode_count` of many models at the same velocities: batched eigenvalue
    solves per model size (a study's thousands of combinations). The count is the fewest
    over the velocities, so a model with none at the first, middle or last is done there."""
    v = np.atleast_1d(velocities)
    probe = _probe_velocities(v)
    counts = np.zeros(len(models), dtype=int)
    sizes = np.array([m.n_states for m in models])
    for n in sorted(set(sizes.tolist())):  # not np.unique: it imports numpy.ma (~10 ms)
        same = np.flatnonzero(sizes == n)
        a = np.stack([models[i].state_matrix(probe) for i in same])  # (models, 3, n, n)
        counts[same] = neutral_counts(np.linalg.eigvals(a))
        more = same[counts[same] > 0]
        if more.size and probe.size < v.size:
            a = np.stack([models[i].state_matrix(v) for i in more])  # (models, V, n, n)
            counts[more] = neutral_counts(np.linalg.eigvals(a))
    return counts


def _probe_velocities(v: np.ndarray) -> np.ndarray:
    """The first, middle and last of velocities ``v`` (all of up to three): a model with no
    neutral mode at one of them has none over ``v`` (the fewest is 0; V = 0 often has one)."""
    return v[[0, v.size // 2, -1]] if v.size > 3 else v


def margin_of(s: np.ndarray, neutral: int | np.ndarray = 0) -> np.ndarray:
    """Largest real part of spectra ``s`` (eigenvalues on the last axis), leaving out the
    ``neutral`` eigenvalues nearest 0 (an int, or one count per spectrum)."""
    real = s.real.copy()
    neutral = np.asarray(neutral)
    if neutral.any():
        rank = np.argsort(np.argsort(np.abs(s), axis=-1), axis=-1)
        real[rank < neutral[..., None]] = -np.inf
    return real.max(axis=-1)


def stability_margin(
    model: ShimmyModel, velocities: float | np.ndarray, neutral: int = 0
) -> np.ndarray:
    """Largest real part of the eigenvalues: < 0 stable, > 0 unstable (1/s).

    ``neutral`` eigenvalues nearest 0 (modes neutral over the whole range, from
    :func:`neutral_mode_count`) are left out.
    """
    return margin_of(np.linalg.eigvals(model.state_matrix(velocities)), neutral)


#: A Routh-Hurwitz quantity within this fraction of its rounding scale of 0 leaves the
#: verdict to the eigenvalues (its rounding error is ~1e-15 of that scale).
HURWITZ_TOLERANCE = 1e-8
#: Matrices per pass of the Hurwitz test: its few dozen temporaries stay in the cache.
_HURWITZ_CHUNK = 16384
#: Below this a condition's scale times HURWITZ_TOLERANCE is subnormal: no verdict is sure.
_SURE_SCALE = np.finfo(float).tiny / HURWITZ_TOLERANCE


def _principal_minor_sums(entries: dict, size: int, absolute: bool) -> list:
    """c_k, the sums of the k x k principal minors (k = 1..size) of a matrix given by its
    ``entries[i, j]`` (arrays over the batch), by Laplace expansion with shared minors; with
    ``absolute`` every sign is + (the entries then |a_ij|): the sums' rounding scales."""
    memo: dict = {}

    def det(rows: tuple, cols: tuple):
        if (rows, cols) not in memo:
            if len(rows) == 1:
                out = entries[rows[0], cols[0]]
            else:
                out = 0.0
                for at, col in enumerate(cols):
                    term = entries[rows[0], col] * det(rows[1:], cols[:at] + cols[at + 1 :])
                    out = out - term if at % 2 and not absolute else out + term
            memo[rows, cols] = out
        return memo[rows, cols]

    return [
        sum(det(s, s) for s in itertools.combinations(range(size), k)) for k in range(1, size + 1)
    ]


def _hurwitz_verdicts(entries: dict, scales: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per matrix of a batch given by its ``entries[i, j]`` (arrays, n <= 4): whether an
    eigenvalue has a positive real part, by the Hurwitz conditions on its characteristic
    polynomial, and whether that verdict is certain: each condition clear of 0 by
    HURWITZ_TOLERANCE of its rounding scale, from ``scales[i, j]`` (bounds on |a_ij| and on
    its rounding)."""
    with np.errstate(over="ignore", invalid="ignore"):  # huge entries: inf, never sure
        c = _principal_minor_sums(entries, n, absolute=False)
        cs = _principal_minor_sums(scales, n, absolute=True)
        # det(lambda I - A) = lambda^n + b_1 lambda^(n-1) + ... + b_n, b_k = (-1)^k c_k
        b = [c[k] if k % 2 else -c[k] for k in range(n)]
        conditions = list(zip(b, cs, strict=True))  # stable iff every b_k > 0 ...
        if n >= 3:  # ... and the Hurwitz determinants Delta_2 (and Delta_3) > 0
            delta2 = b[0] * b[1] - b[2]
            scale2 = cs[0] * cs[1] + cs[2]
            conditions.append((delta2, scale2))
        if n == 4:
            delta3 = b[2] * delta2 - b[0] * b[0] * b[3]
            conditions.append((delta3, cs[2] * scale2 + cs[0] ** 2 * cs[3]))
        stable = certain = True
        for value, scale in conditions:
            stable = stable & (value > 0)
            # a scale near underflow (or inf, NaN) is never sure: the eigenvalues decide
            certain = certain & (np.abs(value) > HURWITZ_TOLERANCE * scale) & (scale > _SURE_SCALE)
    return ~stable, certain


def unstable(a: np.ndarray, neutral: int | np.ndarray = 0) -> np.ndarray:
    """``margin_of(np.linalg.eigvals(a), neutral) > 0`` for matrices ``a`` (..., n, n): whether
    an eigenvalue other than the ``neutral`` ones nearest 0 has a positive real part.

    For n <= 4 and no neutral modes the verdict comes from the Routh-Hurwitz conditions on
    the characteristic polynomial (the principal minors' sums, a few dozen products), about
    10x cheaper than an eigen-solve; where a condition is within rounding of 0 (an eigenvalue
    near the imaginary axis) and for larger or neutral systems, from the eigenvalues.
    """
    a = np.asarray(a, dtype=float)
    batch = a.shape[:-2]
    flat = a.reshape(-1, *a.shape[-2:])
    neutral = np.broadcast_to(np.asarray(neutral), batch).reshape(-1)
    out = np.zeros(flat.shape[0], dtype=bool)
    todo = np.ones(flat.shape[0], dtype=bool)
    n = flat.shape[-1]
    if n <= 4 and np.isfinite(flat).all():
        for start in range(0, flat.shape[0], _HURWITZ_CHUNK):
            part = slice(start, start + _HURWITZ_CHUNK)
            entries = {(i, j): flat[part, i, j] for i in range(n) for j in range(n)}
            scales = {key: np.abs(value) for key, value in entries.items()}
            verdict, certain = _hurwitz_verdicts(entries, scales, n)
            certain &= neutral[part] == 0
            out[part] = verdict
            todo[part] = ~certain
    rest = np.flatnonzero(todo)
    if rest.size:
        out[rest] = margin_of(np.linalg.eigvals(flat[rest]), neutral[rest]) > 0
    return out.reshape(batch)


def _grid_verdicts(
    minv: np.ndarray, k0: np.ndarray, k1: np.ndarray, grid: np.ndarray, state_matrices, per: int
) -> tuple[np.ndarray, np.ndarray]:
    """For models given by M^-1, K0 and K1 (m, n, n): the fewest neutral modes over the
    ``grid`` velocities, and where A(V) = -M^-1 (K0 + V K1) is unstable (m, V): what
    :func:`neutral_counts` and ``margin_of(eigvals(A), neutral) > 0`` give, ``per`` models at
    a time. ``state_matrices(rows, v)`` forms A as the caller's other routines do.

    A model without neutral modes at one of three probe velocities has none (the fewest is
    0), and its verdicts come from the Hurwitz conditions on A's entries A0 + V A1, 10x cheaper
    than eigenvalues; their rounding differs from A's product, so the rounding scales bound
    both, |M^-1| (|K0| + V |K1|). Uncertain verdicts, and n > 4, take A's eigenvalues.
    """
    m, n = minv.shape[:2]
    neutral = np.zeros(m, dtype=int)
    unstable_at = np.zeros((m, grid.size), dtype=bool)
    a0, a1 = -minv @ k0, -minv @ k1
    s0, s1 = np.abs(minv) @ np.abs(k0), np.abs(minv) @ np.abs(k1)
    rows_per_pass = max(1, _HURWITZ_CHUNK // grid.size)
    for start in range(0, m, per):
        rows = np.arange(start, min(start + per, m))
        probe = _probe_velocities(grid)[None]
        first = neutral_counts(np.linalg.eigvals(state_matrices(rows, probe)))
        plain = rows[first == 0] if n <= 4 else rows[:0]
        unsure = []
        for at in range(0, plain.size, rows_per_pass):
            r = plain[at : at + rows_per_pass, None]
            entries = {(i, j): a0[r, i, j] + grid * a1[r, i, j] for i in range(n) for j in range(n)}
            scales = {(i, j): s0[r, i, j] + grid * s1[r, i, j] for i in range(n) for j in range(n)}
            verdict, certain = _hurwitz_verdicts(entries, scales, n)
            unstable_at[r[:, 0]] = verdict
            rest = np.argwhere(~certain)
            unsure.append(np.column_stack([r[rest[:, 0], 0], rest[:, 1]]))
        unsure = np.concatenate(unsure) if unsure else np.zeros((0, 2), dtype=int)
        if unsure.size:  # the eigenvalues of A itself, formed as everywhere else
            r, i = unsure[:, 0], unsure[:, 1]
            unstable_at[r, i] = unstable(state_matrices(r, grid[i][:, None])[:, 0])
        some = rows[(first > 0) | (n > 4)]
        if some.size:
            a = state_matrices(some, np.broadcast_to(grid, (some.size, grid.size)))
            neutral[some] = neutral_counts(np.linalg.eigvals(a))
            unstable_at[some] = unstable(a, neutral[some, None])
    return neutral, unstable_at


def critical_speeds(
    model: ShimmyModel,
    velocity_range: tuple[float, float],
    grid_points: int = 2001,
) -> list[Crossing]:
    """Every velocity in ``velocity_range`` where the linear system crosses the stability boundary.

    The range is sampled at ``grid_points`` velocities (linearly and geometrically spaced
    together, so both ends are resolved), each one's stability decided by the Hurwitz
    conditions (the eigenvalues where those are not clear of rounding, :func:`unstable`);
    each sign change of the stability margin is then refined by Brent's method to full
    precision. Two crossings closer than the sampling step can be missed; raise
    ``grid_points`` for such a model.

    Parameters
    ----------
    model : ShimmyModel
    velocity_range : (float, float)
        ``(low, high)`` with ``0 <= low < high``.
    grid_points : int
        Sampled velocities used to bracket crossings.

    Returns
    -------
    list of Crossing
        In increasing V0; empty if the range holds no crossing.
    """
    grid = _bracketing_grid(velocity_range, grid_points)
    neutral, unstable_at = _grid_verdicts(
        model.mass_inverse[None], model.linear_stiffness[None], model.stiffness_velocity[None],
        grid, lambda rows, v: model.state_matrix(v), 1,
    )  # fmt: skip
    neutral, unstable_at = int(neutral[0]), unstable_at[0]
    crossings = []
    for i in np.flatnonzero(unstable_at[:-1] != unstable_at[1:]):
        a, b = grid[i], grid[i + 1]
        v0 = brent_root(
            lambda v: float(stability_margin(model, v, neutral)),
            a, b, xtol=1e-13 * max(b, 1.0), rtol=1e-15,
        )  # fmt: skip
        crossings.append(_crossing(eigenvalues(model, v0), neutral, v0, bool(unstable_at[i + 1])))
    return crossings


def eigenvalue_crossings(
    model: ShimmyModel,
    velocity_range: tuple[float, float],
    grid_points: int = 2001,
) -> list[Crossing]:
    """The velocities in ``velocity_range`` where an eigenvalue (pair) of the rest state
    crosses the imaginary axis, also where another is unstable already: the Hopf and
    divergence points of a bifurcation diagram's equilibrium branch (:func:`critical_speeds`
    holds the crossings of the stability boundary alone, a subset). Per sampled interval
    the net change of the unstable count is seen: two crossings in one interval show as
    one, or none if they cancel (raise ``grid_points`` for such a model).

    Where the count of unstable eigenvalues rises from c to more between two sampled
    velocities, the (c + 1)-th largest real part crosses 0 there (falling to c: the same);
    Brent's method finds it, as :func:`critical_speeds` (for c = 0 the same function, so the
    same V0). ``direction`` says whether the count rises or falls through V0.
    """
    grid = _bracketing_grid(velocity_range, grid_points)
    spectra = np.linalg.eigvals(model.state_matrix(grid))
    neutral = int(neutral_counts(spectra))

    def real_parts(v: float | np.ndarray, s: np.ndarray | None = None) -> np.ndarray:
        """Real parts, the neutral ones left out (-inf), in decreasing order."""
        s = np.linalg.eigvals(model.state_matrix(v)) if s is None else s
        real = s.real.copy()
        if neutral:
            rank = np.argsort(np.argsort(np.abs(s), axis=-1), axis=-1)
            real[rank < neutral] = -np.inf
        return -np.sort(-real, axis=-1)

    counts = (real_parts(grid, spectra) > 0).sum(axis=-1)
    crossings = []
    for i in np.flatnonzero(counts[:-1] != counts[1:]):
        a, b = grid[i], grid[i + 1]
        k = int(min(counts[i], counts[i + 1]))  # the (k + 1)-th largest crosses
        v0 = brent_root(
            lambda v, k=k: float(real_parts(v)[k]), a, b, xtol=1e-13 * max(b, 1.0), rtol=1e-15
        )
        s = eigenvalues(model, v0)
        if neutral:
            s = s[np.argsort(np.abs(s))[neutral:]]
        omega = float(np.abs(s[np.argmin(np.abs(s.real))].imag))  # the crossing one
        hopf = omega > 1e-9 * _spectral_scale(s)
        crossings.append(Crossing(
            V0=float(v0), omega0=omega if hopf else 0.0, kind="hopf" if hopf else "divergence",
            direction="destabilizing" if counts[i + 1] > counts[i] else "restabilizing",
        ))  # fmt: skip
    return crossings


def _bracketing_grid(velocity_range: tuple[float, float], grid_points: int) -> np.ndarray:
    """Velocities spaced linearly and geometrically together, so both ends are resolved."""
    lo, hi = float(velocity_range[0]), float(velocity_range[1])
    if not (0 <= lo < hi and np.isfinite(hi)):
        raise ValueError(f"velocity_range must satisfy 0 <= low < high, got {velocity_range}")
    grid = np.linspace(lo, hi, grid_points)
    if lo == 0:
        return grid
    # np.union1d's result, without the numpy.ma import its np.unique costs (~10 ms of start-up)
    both = np.sort(np.concatenate([grid, np.geomspace(lo, hi, grid_points)]))
    keep = np.ones(both.size, dtype=bool)
    keep[1:] = both[1:] != both[:-1]
    return both[keep]


def _spectral_scale(s: np.ndarray) -> float:
    """max |s| (1/s), the scale of "the crossing pair has a frequency": relative, so that a
    model in slow units (eigenvalues of 1e-10, the mass x 1e10) is read as in fast ones."""
    return float(np.abs(s).max()) if s.size else 0.0


def _crossing(s: np.ndarray, neutral: int, v0: float, rising: bool) -> Crossing:
    """The crossing at V0 from the spectrum there: Hopf if the leading eigenvalue is complex."""
    if neutral:
        s = s[np.argsort(np.abs(s))[neutral:]]
    scale = _spectral_scale(s)
    # At V0 the crossing eigenvalue (or pair) has the largest real part.
    lead = s[s.real >= s.real.max() - 1e-9 * scale]
    omega = float(lead.imag.max())
    hopf = omega > 1e-9 * scale
    return Crossing(
        V0=float(v0),
        omega0=omega if hopf else 0.0,
        kind="hopf" if hopf else "divergence",
        direction="destabilizing" if rising else "restabilizing",
    )


def critical_speeds_batch(
    models: list[ShimmyModel],
    velocity_range: tuple[float, float],
    grid_points: int = 2001,
    chunk_eigensolves: int = 2_000_000,
) -> list[list[Crossing]]:
    """:func:`critical_speeds` of many models of one size at once (a study's combinations).

    The same grid brackets every model's crossings (``chunk_eigensolves`` matrices at a time,
    to bound memory), each velocity's stability decided as in :func:`critical_speeds`; the
    brackets of all models are then refined together by bisection to full precision. Results
    agree with :func:`critical_speeds` to rounding.
    """
    if not models:
        return []
    n = models[0].n_states
    if any(m.n_states != n for m in models):
        return [critical_speeds(m, velocity_range, grid_points) for m in models]
    grid = _bracketing_grid(velocity_range, grid_points)
    minv = np.stack([m.mass_inverse for m in models])
    k0 = np.stack([m.linear_stiffness for m in models])  # the linearization at rest
    k1 = np.stack([m.stiffness_velocity for m in models])

    def state_matrices(rows: np.ndarray, v: np.ndarray) -> np.ndarray:
        # A = -M^-1 (K0 + V K1), rows x velocities
        return -minv[rows, None] @ (k0[rows, None] + v[..., None, None] * k1[rows, None])

    neutral, unstable_at = _grid_verdicts(
        minv, k0, k1, grid, state_matrices, max(1, chunk_eigensolves // grid.size)
    )
    model_of, left = np.nonzero(unstable_at[:, :-1] != unstable_at[:, 1:])
    a, b = grid[left], grid[left + 1]
    rising = unstable_at[model_of, left + 1]  # unstable at b: the margin goes - to +
    moving = np.arange(model_of.size)
    for _ in range(64):  # halvings: the bracket falls below rounding of V
        mid = 0.5 * (a[moving] + b[moving])
        rows = model_of[moving]
        up = unstable(state_matrices(rows, mid[:, None])[:, 0], neutral[rows])
        go_left = up == rising[moving]  # the sign at mid matches b's: the root is in [a, mid]
        new_a = np.where(go_left, a[moving], mid)
        new_b = np.where(go_left, mid, b[moving])
        # a bracket a halving left as it was stays so (the same mid, the same verdict)
        still = (new_a == a[moving]) & (new_b == b[moving])
        a[moving], b[moving] = new_a, new_b
        moving = moving[~still]
        if not moving.size:
            break
    v0 = 0.5 * (a + b)
    s = np.linalg.eigvals(state_matrices(model_of, v0[:, None])[:, 0])
    out: list[list[Crossing]] = [[] for _ in models]
    for k, i in enumerate(model_of):
        out[i].append(_crossing(s[k], int(neutral[i]), v0[k], bool(rising[k])))
    return out


def eigenvectors_3(a: np.ndarray, s: np.ndarray, fallback: bool = True) -> np.ndarray:
    """An eigenvector of each 3 x 3 A (P, 3, 3) for its eigenvalue s (P,): the largest cross
    product of two rows of A - s I, which are orthogonal to it; LAPACK's where all three
    vanish (a repeated eigenvalue), or NaN there without ``fallback``."""
    s = np.asarray(s, dtype=complex)  # a real eigenvalue's vector is then complex too
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = (
        [a[:, i, j] - s if i == j else a[:, i, j] for j in range(3)] for i in range(3)
    )
    crosses = np.array([
        [b01 * b12 - b02 * b11, b02 * b10 - b00 * b12, b00 * b11 - b01 * b10],  # r0 x r1
        [b01 * b22 - b02 * b21, b02 * b20 - b00 * b22, b00 * b21 - b01 * b20],  # r0 x r2
        [b11 * b22 - b12 * b21, b12 * b20 - b10 * b22, b10 * b21 - b11 * b20],  # r1 x r2
    ])  # fmt: skip
    size = np.abs(crosses).max(axis=1)  # (3, P)
    best = size.argmax(axis=0)
    k = np.arange(a.shape[0])
    u = crosses[best, :, k]
    flat = size[best, k] <= 1e-8 * np.abs(a).max(axis=(1, 2)) ** 2
    if flat.any() and not fallback:
        u[flat] = np.nan
    elif flat.any():
        vals, vecs = np.linalg.eig(a[flat])
        u[flat] = vecs[np.arange(vals.shape[0]), :, np.abs(vals - s[flat, None]).argmin(axis=1)]
    return u


def characteristic_polynomial_3(a: np.ndarray) -> np.ndarray:
    """det(s I - A) of 3 x 3 matrices (..., 3, 3): descending coefficients (..., 4), from the
    trace, the principal 2 x 2 minors and the determinant."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = (
        [a[..., i, j] for j in range(3)] for i in range(3)
    )
    minors = (a00 * a11 - a01 * a10) + (a00 * a22 - a02 * a20) + (a11 * a22 - a12 * a21)
    det = (a00 * (a11 * a22 - a12 * a21) - a01 * (a10 * a22 - a12 * a20)
           + a02 * (a10 * a21 - a11 * a20))  # fmt: skip
    return np.stack([np.ones_like(a00), -(a00 + a11 + a22), minors, -det], axis=-1)


#: Rounding bound of each coefficient of a 3 x 3 characteristic polynomial, relative to the
#: sum of its terms' sizes (the determinant sums six triple products: 8 u is generous).
_POLYNOMIAL_ROUNDING = 4 * np.finfo(float).eps
#: A 3 x 3 matrix's roots are kept where each one's first-order error bound is within this
#: times its largest root (~45 u; LAPACK's error is a few u times ||A|| where the eigenvalue
#: is well conditioned); the other matrices take LAPACK.
CERTIFIED_ERROR = 1e-14
#: The bound taken for Floquet multipliers: their monodromy matrix comes from RK4 to ~1e-6,
#: and shooting's neutral-orbit test reads |mu - 1| to eps / step_tol (~2e-8).
MULTIPLIER_ERROR = 1e-12
#: A root's first-order bound must be within this of its distance to the other roots: then
#: the second-order term (the bound squared over that distance) adds at most 1 % to it.
SEPARATION = 0.01


def eigenvalues_3(a: np.ndarray, tolerance: float = CERTIFIED_ERROR) -> np.ndarray:
    """Eigenvalues of real 3 x 3 matrices (..., 3, 3), as np.linalg.eigvals gives them (complex
    where any is, else real), to within ``tolerance`` of each matrix's largest.

    They are the roots of det(s I - A) = s^3 - t s^2 + m s - d (trace, principal minors,
    determinant): a real root in closed form, the other two from the quadratic it leaves,
    each polished by two Newton steps. Each root's error is bounded to first order by its
    residual and the coefficients' rounding, |p(s)| + 8 u (|s|^3 + T |s|^2 + M |s| + D),
    over |p'(s)|, where T, M and D sum the sizes of the coefficients' terms (so a diagonal
    change of units leaves the bound as it is). The bound is first order, so it must also be
    within SEPARATION of the root's distance to the others (next to a double root the second
    order rules). A matrix whose bound fails (close roots, terms that cancel) takes LAPACK,
    as does any input that is not a stack of float64 3 x 3 matrices (np.linalg.eigvals'
    conversions and errors). About 4x faster than eigvals on 1,000 matrices. Order: a real
    root first, then a pair (+imag first) or two real roots; LAPACK's where it took over.

    Examples
    --------
    >>> s = eigenvalues_3(np.array([[0.0, 1.0, 0.0], [-4.0, 0.0, 0.0], [0.0, 0.0, -1.0]]))
    >>> np.allclose(sorted(s, key=lambda z: z.imag), [-2j, -1, 2j])
    True
    """
    a = np.asarray(a)
    if a.dtype != np.float64 or a.shape[-2:] != (3, 3) or a.size == 0:
        return np.linalg.eigvals(a)  # its conversions, errors and empty results
    flat = a.reshape(-1, 3, 3)
    if not np.isfinite(flat).all():
        return np.linalg.eigvals(a)  # its errors
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = np.ascontiguousarray(flat.reshape(-1, 9).T)
    with np.errstate(all="ignore"):  # huge entries overflow: their bounds send them to LAPACK
        minors = (a00 * a11, a01 * a10, a00 * a22, a02 * a20, a11 * a22, a12 * a21)
        triples = (a00 * minors[4], a00 * minors[5], minors[1] * a22, a01 * a12 * a20,
                   a02 * a10 * a21, minors[3] * a11)  # fmt: skip
        t = a00 + a11 + a22
        m = (minors[0] - minors[1]) + (minors[2] - minors[3]) + (minors[4] - minors[5])
        d = (triples[0] - triples[1]) - (triples[2] - triples[3]) + (triples[4] - triples[5])
        sizes = np.abs(np.stack([a00, a11, a22, *minors, *triples]))
        terms = (sizes[:3].sum(axis=0), sizes[3:9].sum(axis=0), sizes[9:].sum(axis=0))
        real = _real_cubic_root(t, m, d)
        # the quadratic s^2 + b s + c that the real root leaves; c from whichever of the
        # two products is free of cancellation (the root larger or smaller than the others)
        b = real - t
        c = m + real * b
        c = np.where((real * real > np.abs(c)) & (real != 0), d / real, c)
        disc = b * b - 4.0 * c
        root = np.sqrt(np.abs(disc))
        pair = disc < 0
        far = -0.5 * (b + np.copysign(root, b))
        x2, y2 = np.where(pair, -0.5 * b, far), np.where(pair, 0.5 * root, 0.0)
        x3 = np.where(far != 0, c / far, 0.0)  # where there is no pair
        for _ in range(2):
            x2, y2 = _cubic_newton(x2, y2, t, m, d)
            x3 = _real_cubic_newton(x3, t, m, d)
        y2 = np.abs(y2)
        x3, y3 = np.where(pair, x2, x3), np.where(pair, -y2, 0.0)
        error_1, size_1 = _cubic_error(real, None, t, m, d, terms)
        error_2, size_2 = _cubic_error(x2, y2, t, m, d, terms)
        error_3, size_3 = _cubic_error(x3, None, t, m, d, terms)
        error_3 = np.where(pair, error_2, error_3)  # the conjugate's bound is the same
        bound = tolerance * np.maximum(np.maximum(size_1, size_2), size_3)
        # each root's distance to the nearest other, where the first order must hold
        gap_12 = np.hypot(real - x2, y2)
        gap_13 = np.hypot(real - x3, y3)
        gap_23 = np.hypot(x2 - x3, y2 - y3)
        ok = error_1 <= np.minimum(bound, SEPARATION * np.minimum(gap_12, gap_13))
        ok &= error_2 <= np.minimum(bound, SEPARATION * np.minimum(gap_12, gap_23))
        ok &= error_3 <= np.minimum(bound, SEPARATION * np.minimum(gap_13, gap_23))
    s = np.empty((t.size, 3), dtype=complex)
    s[:, 0] = real
    s[:, 1].real, s[:, 1].imag = x2, y2
    s[:, 2].real, s[:, 2].imag = x3, y3
    rest = np.flatnonzero(~ok)
    if rest.size:
        s[rest] = np.linalg.eigvals(flat[rest])
    s = s.reshape(a.shape[:-1])
    return s if s.imag.any() else s.real


#: Matrices below which LAPACK is the faster: eigenvalues_3 costs ~0.25 ms a call in numpy's
#: dispatch and 0.2 us a matrix, eigvals ~2 us a matrix (both 0.2 ms at ~100).
POLYNOMIAL_BATCH = 128


def batch_eigenvalues(a: np.ndarray, tolerance: float = CERTIFIED_ERROR) -> np.ndarray:
    """Eigenvalues of real matrices (..., n, n): :func:`eigenvalues_3` (to ``tolerance``)
    for POLYNOMIAL_BATCH or more 3 x 3 ones, else np.linalg.eigvals. A matrix's eigenvalues
    may so differ in their last bits with the size of the call: a caller whose numbers must
    be each point's own whatever its batch takes :func:`eigenvalues_3` alone."""
    if a.shape[-2:] == (3, 3) and a.size >= 9 * POLYNOMIAL_BATCH:
        return eigenvalues_3(a, tolerance)
    return np.linalg.eigvals(a)


def _real_cubic_root(t: np.ndarray, m: np.ndarray, d: np.ndarray) -> np.ndarray:
    """A real root of s^3 - t s^2 + m s - d: Cardano's where it has one, the largest of three
    by the trigonometric form, then two Newton steps."""
    shift = t / 3.0
    p = m - t * shift  # y^3 + p y + q with s = y + t / 3
    q = (m - 2.0 * shift * shift) * shift - d
    disc = 0.25 * q * q + p * p * p / 27.0
    half = -0.5 * q
    big = np.cbrt(half + np.copysign(np.sqrt(np.abs(disc)), half))  # no cancellation
    real = big - np.where(big != 0, p / (3.0 * big), 0.0) + shift
    three = np.flatnonzero(disc <= 0)
    if three.size:
        r = np.sqrt(np.maximum(-p[three] / 3.0, 0.0))
        cosine = np.clip(np.where(r > 0, half[three] / (r * r * r), 0.0), -1.0, 1.0)
        real[three] = 2.0 * r * np.cos(np.arccos(cosine) / 3.0) + shift[three]
    for _ in range(2):
        real = _real_cubic_newton(real, t, m, d)
    return real


def _real_cubic_newton(x, t, m, d):
    """One Newton step for a real root x of s^3 - t s^2 + m s - d (none at a flat point)."""
    slope = (3.0 * x - 2.0 * t) * x + m
    return x - (((x - t) * x + m) * x - d) / np.where(slope != 0, slope, np.inf)


def _cubic_values(x, y, t, m, d):
    """p(s) and p'(s) of p = s^3 - t s^2 + m s - d at s = x + i y, in real arithmetic: their
    real and imaginary parts."""
    y2 = y * y
    p_re = ((x - t) * x - 3.0 * y2 + m) * x + t * y2 - d
    p_im = ((3.0 * x - 2.0 * t) * x - y2 + m) * y
    g_re = (3.0 * x - 2.0 * t) * x - 3.0 * y2 + m
    g_im = (6.0 * x - 2.0 * t) * y
    return p_re, p_im, g_re, g_im


def _cubic_newton(x, y, t, m, d):
    """One Newton step for a root x + i y of s^3 - t s^2 + m s - d, in real arithmetic."""
    p_re, p_im, g_re, g_im = _cubic_values(x, y, t, m, d)
    size = g_re * g_re + g_im * g_im
    size = np.where(size > 0, size, np.inf)  # a flat point: no step
    return x - (p_re * g_re + p_im * g_im) / size, y - (p_im * g_re - p_re * g_im) / size


def _cubic_error(x, y, t, m, d, terms):
    """The first-order error bound of a root x + i y (y None: real) of :func:`eigenvalues_3`'s
    polynomial, and |s|."""
    if y is None:
        size = np.abs(x)
        value = np.abs(((x - t) * x + m) * x - d)
        slope = np.abs((3.0 * x - 2.0 * t) * x + m)
    else:
        p_re, p_im, g_re, g_im = _cubic_values(x, y, t, m, d)
        size = np.sqrt(x * x + y * y)
        value = np.sqrt(p_re * p_re + p_im * p_im)
        slope = np.sqrt(g_re * g_re + g_im * g_im)
    rounding = _POLYNOMIAL_ROUNDING * (((size + terms[0]) * size + terms[1]) * size + terms[2])
    return (value + rounding) / slope, size


def spectral_radius_bound(a: np.ndarray) -> np.ndarray:
    """An upper bound on the spectral radius of each matrix (..., n, n), at most 2n times it:
    Fujiwara's, 2 max(|c_1|, |c_2|^(1/2), ..., |c_n / 2|^(1/n)) of the monic characteristic
    polynomial s^n + c_1 s^(n-1) + ... + c_n (closed form for n = 3; else the radius itself,
    from eigvals)."""
    n = a.shape[-1]
    if n != 3:
        return np.abs(np.linalg.eigvals(a)).max(axis=-1)
    c = np.abs(characteristic_polynomial_3(a)[..., 1:])
    c[..., -1] /= 2.0
    return 2.0 * (c ** (1.0 / np.arange(1, n + 1))).max(axis=-1)
