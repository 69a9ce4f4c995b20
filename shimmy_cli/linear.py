"""Linear stability: eigenvalues of Eq. (14) over velocity and the critical speeds V0.

The linear system (d = 0) is ``M x' + (K0 + V K1) x = 0``; its eigenvalues s solve
``(s M + K0 + V K1) u = 0`` (Eq. 14 with s = i Omega_0 at the boundary). A crossing of the
stability boundary is a Hopf point when a complex pair crosses (a limit cycle is born there)
and a divergence when a real eigenvalue crosses zero (no limit cycle).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import brentq

from shimmy_cli.model import ShimmyModel

__all__ = ["Crossing", "critical_speeds", "eigenvalues", "stability_margin"]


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


def stability_margin(model: ShimmyModel, velocities: float | np.ndarray) -> np.ndarray:
    """Largest real part of the eigenvalues: < 0 stable, > 0 unstable (1/s)."""
    return np.linalg.eigvals(model.state_matrix(velocities)).real.max(axis=-1)


def critical_speeds(
    model: ShimmyModel,
    velocity_range: tuple[float, float],
    grid_points: int = 2001,
) -> list[Crossing]:
    """Every velocity in ``velocity_range`` where the linear system crosses the stability boundary.

    The range is sampled at ``grid_points`` velocities (linearly and geometrically spaced
    together, so both ends are resolved) in one batched eigen-solve; each sign change of the
    stability margin is then refined by Brent's method to full precision. Two crossings closer
    than the sampling step can be missed; raise ``grid_points`` for such a model.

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
    lo, hi = float(velocity_range[0]), float(velocity_range[1])
    if not (0 <= lo < hi and np.isfinite(hi)):
        raise ValueError(f"velocity_range must satisfy 0 <= low < high, got {velocity_range}")
    grid = np.linspace(lo, hi, grid_points)
    if lo > 0:
        grid = np.union1d(grid, np.geomspace(lo, hi, grid_points))
    margin = stability_margin(model, grid)
    unstable = margin > 0
    crossings = []
    for i in np.flatnonzero(unstable[:-1] != unstable[1:]):
        a, b = grid[i], grid[i + 1]
        v0 = brentq(
            lambda v: float(stability_margin(model, v)), a, b, xtol=1e-13 * max(b, 1.0), rtol=1e-15
        )
        s = eigenvalues(model, v0)
        scale = max(np.abs(s).max(), 1.0)
        # At V0 the crossing eigenvalue (or pair) has the largest real part.
        lead = s[s.real >= s.real.max() - 1e-9 * scale]
        omega = float(lead.imag.max())
        hopf = omega > 1e-9 * scale
        crossings.append(
            Crossing(
                V0=float(v0),
                omega0=omega if hopf else 0.0,
                kind="hopf" if hopf else "divergence",
                direction="destabilizing" if unstable[i + 1] else "restabilizing",
            )
        )
    return crossings
