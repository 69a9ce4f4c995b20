"""The ``critical-speed`` study: every crossing in a range with its multiple-scales coefficients."""

from __future__ import annotations

import math
from typing import Any

from shimmy_cli.errors import SolverError
from shimmy_cli.linear import Crossing, critical_speeds
from shimmy_cli.model import ShimmyModel
from shimmy_cli.perturbation import multiple_scales

__all__ = ["critical_speed_report", "crossing_record"]


def _pair(z: complex) -> list[float]:
    return [float(z.real), float(z.imag)]


def crossing_record(model: ShimmyModel, crossing: Crossing) -> dict[str, Any]:
    """One crossing as a JSON-ready mapping; the cycle fields are None for a divergence, and
    for a degenerate Hopf point, whose reason is then in ``error``."""
    record: dict[str, Any] = {
        "V0": crossing.V0,
        "omega0": crossing.omega0,
        "frequency_hz": crossing.omega0 / (2 * math.pi),
        "kind": crossing.kind,
        "direction": crossing.direction,
        "criticality": None,
        "cycle_side": None,
        "alpha": None,
        "beta_per_velocity": None,
        "gamma": None,
        "amplitude_slope": None,
        "frequency_slope": None,
        "eigenvector_scaling": None,
        "error": None,
    }
    if crossing.kind != "hopf":
        return record
    try:
        ms = multiple_scales(model, crossing)
    except SolverError as exc:  # one degenerate point does not sink the report
        record["error"] = str(exc)
        return record
    record.update(
        criticality=ms.criticality,
        cycle_side=ms.cycle_side,
        alpha=_pair(ms.alpha),
        beta_per_velocity=_pair(ms.beta_per_velocity),
        gamma=_pair(ms.gamma),
        amplitude_slope=dict(zip(model.states, map(float, ms.amplitude_slope), strict=True)),
        frequency_slope=ms.frequency_slope,
        eigenvector_scaling={"u": ms.u_scaled_by, "v": ms.v_scaled_by},
    )
    return record


def critical_speed_report(
    model: ShimmyModel, velocity_range: tuple[float, float], grid_points: int = 2001
) -> dict[str, Any]:
    """Crossings of the stability boundary in ``velocity_range``, JSON-ready.

    Returns ``{"velocity_range", "damper_coefficient", "states", "crossings": [...]}``; each
    crossing as :func:`crossing_record` gives it.
    """
    found = critical_speeds(model, velocity_range, grid_points)
    return {
        "velocity_range": [float(velocity_range[0]), float(velocity_range[1])],
        "damper_coefficient": model.damper_coefficient,
        "states": list(model.states),
        "crossings": [crossing_record(model, c) for c in found],
    }
