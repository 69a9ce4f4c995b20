"""The ``critical-speed`` study: every crossing in a range with its multiple-scales coefficients."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shimmy_cli.errors import SolverError
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.linear import Crossing, critical_speeds, critical_speeds_batch
from shimmy_cli.solvers.perturbation import (
    MultipleScalesResult,
    multiple_scales,
    perturbation_cycles,
)

__all__ = ["critical_speed_report", "crossing_record", "stability_chart", "verify_crossing"]


def _pair(z: complex) -> list[float]:
    return [float(z.real), float(z.imag)]


def crossing_record(
    model: ShimmyModel, crossing: Crossing, contributions: bool = True
) -> dict[str, Any]:
    """One crossing as a JSON-ready mapping; the cycle fields are None for a divergence, and
    for a degenerate Hopf point, whose reason is then in ``error``. Without
    ``contributions`` the elements' parts of Gamma, the reference amplitude, the
    first-order branches and their folds stay None (a stability chart keeps none of them)."""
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
        "reference_amplitude": None,
        "elements": None,
        "branches": None,
        "folds": None,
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
        eigenvector_scaling={"u": ms.u_scaled_by, "v": ms.v_scaled_by},
    )
    if ms.quadratic:  # amplitude linear in V - V0: Eq. (32)-(33)
        record.update(
            amplitude_slope=dict(zip(model.states, map(float, ms.amplitude_slope), strict=True)),
            frequency_slope=ms.frequency_slope,
        )
    if contributions:
        record.update(_element_contributions(model, ms))
    return record


#: The reference cycle of the element contributions lies this fraction of V0 from V0.
REFERENCE_OFFSET = 0.01


def _branch_scan(
    ms: MultipleScalesResult, a: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V(a) = V0 - Re Gamma(a) / b_R on the amplitudes ``a``, and where it lies within V0 of
    V0 (a local theory: its branches there). A scan whose smallest amplitude is already far
    from V0 (an element so strong, C_d = 1e13, that the branch lies below it) moves by the
    factor V(a) - V0 ~ a^p asks for, p from its two smallest amplitudes."""

    def at(a: np.ndarray) -> np.ndarray:
        return ms.V0 - ms.nonlinear_coefficient(a).real / ms.beta_per_velocity.real

    v = at(a)
    off = np.abs(v[:2] - ms.V0)
    if off[0] > _BRANCH_MISSED * ms.V0 and np.all(np.isfinite(off)) and off[1] > off[0]:
        power = math.log(off[1] / off[0]) / math.log(a[1] / a[0])
        with np.errstate(over="ignore", under="ignore"):  # a power near 0: no move
            factor = np.exp(math.log(_BRANCH_START * ms.V0 / off[0]) / power)
        moved = a * factor
        if moved[0] > _SMALLEST_AMPLITUDE and np.isfinite(moved[-1]):
            a, v = moved, at(moved)
    return a, v, (v >= 0) & (v <= 2 * ms.V0)


#: A scan whose smallest amplitude is this fraction of V0 from V0 has missed the branch's
#: start; it moves to start where V is _BRANCH_START of V0 from V0, never below the smallest
#: amplitude (where Gamma's powers of a underflow).
_BRANCH_MISSED, _BRANCH_START, _SMALLEST_AMPLITUDE = 1e-3, 1e-6, 1e-150


def _element_contributions(model: ShimmyModel, ms: MultipleScalesResult) -> dict[str, Any]:
    """Each element's part of Gamma(a) at a reference amplitude, and the first-order branches.

    The reference is the first-order cycle 1 % of V0 from V0 on its side (the smallest one),
    else an output amplitude of 1e-3. Branches are the pieces of V(a) = V0 - Re Gamma(a) / b_R
    of one stability within V0 of V0, each with its range of V and of the output amplitude;
    folds are where V(a) turns (a stable and an unstable cycle meet)."""
    from shimmy_cli.solvers.perturbation import _amplitude_grid

    side = 1.0 if ms.cycle_side == "above" else -1.0
    v_ref = ms.V0 * (1.0 + side * REFERENCE_OFFSET)
    cycles = perturbation_cycles(ms, np.array([v_ref]))
    out = ms.output_state
    # a cycle's a can underflow to 0 (a freeplay gap of 1e-200): the default reference then
    a_ref = (
        float(cycles.a[0]) if cycles.a.size and cycles.a[0] > 0 else 1e-3 / (2.0 * abs(ms.u[out]))
    )
    parts = ms.element_coefficients(np.array(a_ref))
    elements = [
        {"name": e.name, "law": e.law, "gamma": _pair(complex(parts[j]) / a_ref)}
        for j, e in enumerate(ms.elements)
    ]
    a, v, near = _branch_scan(ms, _amplitude_grid(ms))
    a, v = a[near], v[near]
    amp = 2.0 * a * abs(ms.u[out])
    if a.size < 2:  # no piece of the first-order branch within V0 of V0 on the scan
        return {
            "reference_amplitude": float(2.0 * a_ref * abs(ms.u[out])),
            "elements": elements, "branches": [], "folds": [],
        }  # fmt: skip
    slope = np.gradient(ms.nonlinear_coefficient(a).real, a)
    stable = slope > 0
    branches, folds = [], []
    cut = np.flatnonzero(np.diff(stable.astype(int)) != 0) + 1
    for lo, hi in zip(np.r_[0, cut], np.r_[cut, a.size], strict=True):
        if hi - lo < 2:
            continue
        seg_v, seg_a = v[lo:hi], amp[lo:hi]
        branches.append(
            {
                "stability": "stable" if stable[lo] else "unstable",
                "velocity": [float(seg_v.min()), float(seg_v.max())],
                "amplitude": [float(seg_a[0]), float(seg_a[-1])],
            }
        )
    for i in cut:  # the turning point lies between grid points i - 1 and i
        folds.append(
            {"V": float(v[i - 1 : i + 1].mean()), "amplitude": float(amp[i - 1 : i + 1].mean())}
        )
    return {
        "reference_amplitude": float(2.0 * a_ref * abs(ms.u[out])),
        "elements": elements,
        "branches": branches,
        "folds": folds,
    }


#: Verification runs this fraction of V0 away from the Hopf point, on the cycle's side.
VERIFY_OFFSET = 0.005


def verify_crossing(model: ShimmyModel, record: dict[str, Any]) -> dict[str, Any] | None:
    """Shooting just on the cycle side of a Hopf point: does it find the cycle, of the
    stability the multiple-scales criticality predicts?

    Returns None for a crossing without multiple-scales data (a divergence, a degenerate
    point); otherwise the velocity used, the orbit's amplitudes, the first-order prediction,
    the largest nontrivial Floquet multiplier, the stability, and ``agrees``.
    """
    from shimmy_cli.solvers.perturbation import limit_cycle_amplitude
    from shimmy_cli.solvers.shooting import periodic_orbits

    if record["criticality"] is None:
        return None
    side = 1.0 if record["cycle_side"] == "above" else -1.0
    v = record["V0"] * (1.0 + side * VERIFY_OFFSET)
    ms = multiple_scales(
        model, Crossing(record["V0"], record["omega0"], "hopf", record["direction"])
    )
    predicted = limit_cycle_amplitude(ms, v)
    orbits, _ = periodic_orbits(model, np.array([v]), settings=None)
    found = np.flatnonzero(orbits.converged)
    out: dict[str, Any] = {
        "method": "shooting",
        "velocity": v,
        "predicted_amplitude": dict(zip(model.states, map(float, predicted), strict=True)),
        "amplitude": None,
        "floquet_max": None,
        "stability": None,
        "agrees": None,
        "reason": None,
    }
    if found.size == 0:
        reasons = [r for r in orbits.reason if r]
        out["reason"] = reasons[0] if reasons else "no periodic orbit found near the Hopf point"
        return out
    # the orbit born at this Hopf point is the one nearest the first-order prediction
    m = model.damper_state
    k = found[np.argmin(np.abs(orbits.amplitude[found, m] - predicted[m]))]
    expected = "stable" if record["criticality"] == "supercritical" else "unstable"
    stability = "stable" if orbits.stable[k] else "unstable"
    out.update(
        amplitude=dict(zip(model.states, map(float, orbits.amplitude[k]), strict=True)),
        floquet_max=float(orbits.floquet_max[k]),
        stability=stability,
        agrees=stability == expected,
    )
    return out


def critical_speed_report(
    model: ShimmyModel,
    velocity_range: tuple[float, float],
    grid_points: int = 2001,
    verify: bool = False,
) -> dict[str, Any]:
    """Crossings of the stability boundary in ``velocity_range``, JSON-ready.

    Returns ``{"velocity_range", "damper_coefficient", "states", "crossings": [...]}``; each
    crossing as :func:`crossing_record` gives it, with ``verification`` (see
    :func:`verify_crossing`) when ``verify`` is set.
    """
    found = critical_speeds(model, velocity_range, grid_points)
    records = [crossing_record(model, c) for c in found]
    if verify:
        for record in records:
            record["verification"] = verify_crossing(model, record)
    return {
        "velocity_range": [float(velocity_range[0]), float(velocity_range[1])],
        "damper_coefficient": model.damper_coefficient,
        "inverse_damper_scaling": model.only_swept_damper,
        "elements": [e.describe() for e in model.elements],
        "states": list(model.states),
        "crossings": records,
    }


CHART_COLUMNS = (
    "crossing", "V0", "omega0", "frequency_hz", "kind", "direction", "criticality", "cycle_side",
)  # fmt: skip


def stability_chart(
    models: list[ShimmyModel],
    names: tuple[str, ...],
    values: np.ndarray,
    velocity_range: tuple[float, float],
    grid_points: int = 2001,
) -> Any:
    """Critical speeds for every parameter combination: a stability chart (pandas DataFrame).

    One row per crossing of each combination (``crossing`` counts them from 0 in V), with
    the parameter values as the first columns; a combination without any crossing in the
    range has one row with ``kind = "none"`` and V0 empty.
    """
    import pandas as pd

    rows = []
    every = critical_speeds_batch(models, velocity_range, grid_points)  # all models at once
    for model, row, crossings in zip(models, values, every, strict=True):
        params = dict(zip(names, map(float, row), strict=True))
        # the chart's columns only: the elements' parts and branches were three quarters of
        # a crossing's record (1.1 of 1.5 s a thousand samples)
        found = [crossing_record(model, c, contributions=False) for c in crossings]
        if not found:
            rows.append({**params, "crossing": 0, "V0": np.nan, "omega0": np.nan, "frequency_hz": np.nan,
                         "kind": "none", "direction": None, "criticality": None, "cycle_side": None})  # fmt: skip
        for k, rec in enumerate(found):
            rows.append({**params, "crossing": k, **{c: rec[c] for c in CHART_COLUMNS[1:]}})
    return pd.DataFrame(rows, columns=[*names, *CHART_COLUMNS])
