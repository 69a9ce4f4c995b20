"""Bifurcation diagrams: ``shimmy continue``.

One parameter (V): the rest state's branch over the velocity range with its Hopf points (HB)
and real-eigenvalue crossings (BP, a divergence), and from every Hopf point the branch of
cycles it gives birth to, continued in V through its folds (:mod:`shimmy_cli.solvers.continuation`)
with its special points located.

Two parameters (V and a model parameter p): the Hopf curve V0(p) of the first destabilizing
Hopf point, its generalized Hopf points (GH, Bautin: Re gamma = 0, where shimmy turns from
supercritical to subcritical) located by Brent's method, and the curve of folds of cycles in
(p, V) on the subcritical side: for each p, the fold of the cycle branch from the Hopf point.
Between the fold curve and the Hopf curve a large enough disturbance starts shimmy below V0.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from shimmy_cli.errors import SolverError
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.continuation import (
    START_FAILED,
    Branch,
    ContinuationSettings,
    continue_orbits,
    prepare_kernels,
)
from shimmy_cli.solvers.linear import (
    Crossing,
    critical_speeds,
    eigenvalue_crossings,
    eigenvalues,
    neutral_mode_count,
    stability_margin,
)
from shimmy_cli.solvers.perturbation import multiple_scales, perturbation_cycles
from shimmy_cli.solvers.roots import brent_root
from shimmy_cli.solvers.shooting import ShootingSettings

__all__ = [
    "DiagramSettings",
    "diagram_columns",
    "diagram_table",
    "one_parameter_diagram",
    "two_parameter_diagram",
]


@dataclass(frozen=True)
class DiagramSettings:
    """Settings of a diagram.

    Attributes
    ----------
    equilibrium_points : int
        Velocities sampled along the rest state's branch (besides its crossings).
    start_offset : float
        A cycle branch starts on the first-order cycle this fraction of V0 from V0.
    second_points : int
        Values of the second parameter on the Hopf curve.
    fold_points : int
        Values of the second parameter whose fold of cycles is located.
    """

    equilibrium_points: int = 201
    start_offset: float = 1e-3
    second_points: int = 41
    fold_points: int = 8
    continuation: ContinuationSettings = field(default_factory=ContinuationSettings)
    shooting: ShootingSettings = field(default_factory=ShootingSettings)


def diagram_columns(model: ShimmyModel, second: str | None = None) -> list[str]:
    """The columns of a diagram table, in order."""
    return [
        "branch", "kind", "point", *([second] if second else []), "V",
        *(f"amp_{s}" for s in model.states), "frequency_hz", "period", "floquet_max",
        "stability", "label", "status", "reason",
    ]  # fmt: skip


def _row(model: ShimmyModel, **values: Any) -> dict[str, Any]:
    row = {
        "branch": 0, "kind": "", "point": 0, "V": np.nan, "frequency_hz": np.nan,
        "period": np.nan, "floquet_max": np.nan, "stability": None, "label": "",
        "status": "ok", "reason": None,
    }  # fmt: skip
    # a row found without a cycle (not_converged) has no amplitude: NaN, as the sweep's rows
    missing = np.nan if values.get("status") == "not_converged" else 0.0
    amplitude = values.pop("amplitude", np.full(model.n_states, missing))
    row.update({f"amp_{s}": float(a) for s, a in zip(model.states, amplitude, strict=True)})
    row.update(values)
    return row


def one_parameter_diagram(
    model: ShimmyModel,
    velocity_range: tuple[float, float],
    settings: DiagramSettings | None = None,
    grid_points: int = 2001,
    start_velocities: tuple[float, ...] = (),
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The rest state and every cycle branch born at a Hopf point in ``velocity_range``, and
    the branches through the cycles shooting finds at ``start_velocities`` that no such
    branch holds (an isola, a branch whose Hopf point lies outside the range).

    Returns the table's rows (branch 0 is the rest state, then one branch per Hopf point,
    then one per further start) and the special points as records (label, V, amplitude per
    state, period, branch).
    """
    settings = settings or DiagramSettings()
    lo, hi = velocity_range
    crossings = eigenvalue_crossings(model, velocity_range, grid_points)
    rows = _equilibrium_rows(model, velocity_range, crossings, settings)
    special: list[dict[str, Any]] = [
        {"label": "HB" if c.kind == "hopf" else "BP", "branch": 0, "V": c.V0, "period": (
            2 * np.pi / c.omega0 if c.omega0 else np.nan), "amplitude": [0.0] * model.n_states}
        for c in crossings
    ]  # fmt: skip
    hopf = [c for c in crossings if c.kind == "hopf"]
    if hopf:  # the kernels for all the branches at once, costed away from V0's fine steps
        prepare_kernels(model, 2.0 * hopf[0].V0, 2 * np.pi / hopf[0].omega0,
                        len(hopf) + len(start_velocities), settings.shooting)  # fmt: skip
    elif start_velocities:  # branches from given cycles only: costed at the first of them
        v = float(start_velocities[0])
        omega = float(np.abs(eigenvalues(model, v).imag).max())
        if omega > 0:
            prepare_kernels(model, v, 2 * np.pi / omega, len(start_velocities), settings.shooting)
    reached: set[int] = set()  # Hopf points another branch already ended at
    branch_id = 0
    for k, crossing in enumerate(hopf):
        if k in reached:
            continue
        branch_id += 1
        branch, why = _branch_from_hopf(model, crossing, (lo, hi), settings)
        rows += _cycle_rows(model, branch_id, crossing, branch, why)
        end = _ending_hopf(branch, hopf, k)
        if end is not None:  # the branch returned to another Hopf point: the same branch
            reached.add(end)
            rows.append(_row(
                model, branch=branch_id, kind="cycle", point=len(rows), V=hopf[end].V0,
                frequency_hz=hopf[end].omega0 / (2 * np.pi), period=2 * np.pi / hopf[end].omega0,
                label="HB",
            ))  # fmt: skip
        special += _special_records(branch, branch_id)
    for v in start_velocities:
        for branch in _branches_through(model, float(v), (lo, hi), rows, settings):
            branch_id += 1
            rows += _cycle_rows(model, branch_id, None, branch, None)
            special += _special_records(branch, branch_id)
    return rows, special


def _special_records(branch: Branch | None, branch_id: int) -> list[dict[str, Any]]:
    out = []
    for s in branch.special if branch is not None else []:
        record = {"label": s.label, "branch": branch_id, "V": s.V, "period": s.period}
        if s.reason is not None:
            record["reason"] = s.reason
        out.append({**record, "amplitude": s.amplitude.tolist()})
    return out


def _branches_through(
    model: ShimmyModel,
    v: float,
    velocity_range: tuple[float, float],
    rows: list[dict[str, Any]],
    settings: DiagramSettings,
) -> list[Branch]:
    """Branches through each orbit shooting finds at v that the rows do not hold yet, each
    continued both ways and joined into one."""
    from shimmy_cli.solvers.shooting import periodic_orbits

    orbits, _ = periodic_orbits(model, np.array([v]), settings=settings.shooting)
    m = model.phase_state
    column = f"amp_{model.states[m]}"
    known: dict[int, list[tuple[float, float]]] = {}
    for r in rows:
        if r["kind"] == "cycle" and r["label"] == "":
            known.setdefault(r["branch"], []).append((r["V"], r[column]))
    traced = list(known.values())
    out = []
    for k in np.flatnonzero(orbits.converged):
        amp = float(orbits.amplitude[k, m])
        if any(_passes_through(points, v, amp) for points in traced):
            continue
        halves = [
            continue_orbits(
                model, orbits.initial_state[k], float(orbits.period[k]), v, velocity_range,
                direction, settings.continuation, settings.shooting,
            )
            for direction in (-1.0, 1.0)
        ]  # fmt: skip
        branch = _join(*halves)
        out.append(branch)
        traced.append([(bv, a[m]) for bv, a in zip(branch.V, branch.amplitude, strict=True)])
    return out


def _passes_through(points: list[tuple[float, float]], v: float, amp: float) -> bool:
    """Whether a traced branch (its points in order) passes through (v, amp): some segment
    spans v with an amplitude there, linearly interpolated, within 2 % of amp."""
    for (v0, a0), (v1, a1) in itertools.pairwise(points):
        if min(v0, v1) <= v <= max(v0, v1) and v1 != v0:
            at = a0 + (a1 - a0) * (v - v0) / (v1 - v0)
            if abs(at - amp) <= 0.02 * abs(amp):
                return True
        elif v0 == v1 == v and abs(a0 - amp) <= 0.02 * abs(amp):
            return True
    return False


def _join(back: Branch, ahead: Branch) -> Branch:
    """One branch from two continued from the same orbit in opposite directions."""
    joined = Branch()
    n_back = len(back.V)
    for name in ("V", "period", "x0", "amplitude", "kappa"):
        setattr(joined, name, getattr(back, name)[::-1] + getattr(ahead, name)[1:])
    for s in back.special:  # indices count from the joined start
        joined.special.append(replace(s, index=n_back - 2 - s.index))
    for s in ahead.special:
        joined.special.append(replace(s, index=n_back - 1 + s.index))
    failed = [b for b in (back, ahead) if b.status == "not_converged"]
    short = [b for b in (back, ahead) if b.status == "max_points"]
    joined.status = failed[0].status if failed else "max_points" if short else ahead.status
    joined.reason = failed[0].reason if failed else None
    if short and not failed:  # the half that stopped short names its own end
        joined.reason = _short_of_points(short[0])
    return joined


def _short_of_points(branch: Branch) -> str:
    return (
        f"the branch reached max_points at V = {branch.V[-1]:.6g}; raise [continuation] "
        "max_points to follow it further"
    )


def _ending_hopf(branch: Branch | None, hopf: list[Crossing], own: int) -> int | None:
    """The Hopf point (index) a branch that shrank back to rest ended at, if not its own."""
    if branch is None or branch.status != "hopf":
        return None
    v = branch.V[-1]
    near = [j for j, c in enumerate(hopf) if j != own and abs(v - c.V0) <= 0.05 * c.V0]
    return min(near, key=lambda j: abs(v - hopf[j].V0)) if near else None


def _equilibrium_rows(
    model: ShimmyModel,
    velocity_range: tuple[float, float],
    crossings: list[Crossing],
    settings: DiagramSettings,
) -> list[dict[str, Any]]:
    """The rest state: stable or not at sampled velocities, and at each crossing (labelled)."""
    v = np.linspace(*velocity_range, settings.equilibrium_points)
    v = np.union1d(v, [c.V0 for c in crossings])
    neutral = neutral_mode_count(model, v)
    margin = stability_margin(model, v, neutral)
    labels = {c.V0: ("HB" if c.kind == "hopf" else "BP") for c in crossings}
    rows = []
    for i, (vi, g) in enumerate(zip(v, margin, strict=True)):
        label = labels.get(float(vi), "")
        rows.append(
            _row(
                model, branch=0, kind="equilibrium", point=i, V=float(vi),
                stability="stable" if g < 0 and not label else "unstable" if g > 0 and not label else None,
                label=label,
            )
        )  # fmt: skip
    return rows


def _branch_from_hopf(
    model: ShimmyModel,
    crossing: Crossing,
    velocity_range: tuple[float, float],
    settings: DiagramSettings,
) -> tuple[Branch | None, str | None]:
    """The cycle branch of a Hopf point: started from the first-order cycle just past V0 on
    its side (continuation corrects it at its V first), continued away from V0."""
    try:
        ms = multiple_scales(model, crossing)
    except SolverError as exc:
        return None, str(exc)
    side = 1.0 if ms.cycle_side == "above" else -1.0
    offset = settings.start_offset
    branch = None
    for _ in range(6):  # closer to V0 where the first-order cycle is not good enough to converge
        v = crossing.V0 * (1.0 + side * offset)
        cycles = perturbation_cycles(ms, np.array([v]))
        if cycles.a.size:
            m = model.phase_state
            phase = abs(ms.u[m]) / ms.u[m] if abs(ms.u[m]) > 0 else 1.0
            guess = (2.0 * cycles.a[0] * ms.u * phase).imag  # x_m = 0, rising
            branch = continue_orbits(
                model, guess, float(2 * np.pi / cycles.omega[0]), v, velocity_range, +1.0,
                settings.continuation, settings.shooting,
            )  # fmt: skip
            if branch.V or branch.reason != START_FAILED:  # started, or never will
                return branch, None
        offset *= 0.3
    if branch is not None:  # every start failed: the last one's reason
        return branch, None
    return None, "no cycle converged near the Hopf point (Newton failed from the first-order cycle)"


def _cycle_rows(
    model: ShimmyModel,
    branch_id: int,
    crossing: Crossing | None,
    branch: Branch | None,
    why: str | None,
) -> list[dict[str, Any]]:
    """A cycle branch's rows: its Hopf point (if it has one), then every continued point,
    special points labelled on the row after which they lie; the last row carries a
    failure's status."""
    rows = []
    if crossing is not None:
        rows.append(
            _row(
                model, branch=branch_id, kind="cycle", point=0, V=crossing.V0,
                frequency_hz=crossing.omega0 / (2 * np.pi), period=2 * np.pi / crossing.omega0,
                label="HB",
            )
        )  # fmt: skip
    if branch is None:
        rows[-1].update(status="not_converged", reason=why)
        return rows
    labels: dict[int, list[str]] = {}
    for s in branch.special:
        labels.setdefault(s.index + 1, []).append(s.label)
    floquet = branch.floquet_max
    for i in range(len(branch.V)):
        rows.append(
            _row(
                model, branch=branch_id, kind="cycle", point=i + 1, V=branch.V[i],
                amplitude=branch.amplitude[i], period=branch.period[i],
                frequency_hz=1.0 / branch.period[i], floquet_max=float(floquet[i]),
                stability="stable" if floquet[i] < 1 else "unstable",
            )
        )  # fmt: skip
    # special points as rows of their own, where they were located
    for s in branch.special:
        rows.append(
            _row(
                model, branch=branch_id, kind="cycle", point=s.index + 1, V=s.V,
                amplitude=s.amplitude, period=s.period, frequency_hz=1.0 / s.period,
                label=s.label, reason=s.reason,
                **({} if s.located else {"status": "not_converged"}),
            )
        )  # fmt: skip
    rows.sort(key=lambda r: (r["point"], r["label"] != ""))
    for i, r in enumerate(rows):
        r["point"] = i
    if branch.status == "not_converged":
        rows[-1].update(status="not_converged", reason=branch.reason)
    elif branch.status == "max_points":  # stopped short: the table must say where and why
        rows[-1].update(status="not_converged", reason=branch.reason or _short_of_points(branch))
    return rows


# --------------------------------------------------------------------------- two parameters


def two_parameter_diagram(
    models: list[ShimmyModel],
    values: np.ndarray,
    name: str,
    velocity_range: tuple[float, float],
    build: Any,
    settings: DiagramSettings | None = None,
    grid_points: int = 2001,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The Hopf curve V0(p), its GH points and the fold curve, over ``values`` of ``name``.

    ``models[i]`` is the model at ``values[i]`` (sorted); ``build(p)`` makes the model at any
    p, for locating GH points and folds between the grid values.
    """
    settings = settings or DiagramSettings()
    base = models[0]
    rows: list[dict[str, Any]] = []
    special: list[dict[str, Any]] = []
    first = [_first_hopf(m, velocity_range, grid_points) for m in models]
    sign = np.array([_criticality_sign(m, c) for m, c in zip(models, first, strict=True)])
    for i, (p, c) in enumerate(zip(values, first, strict=True)):
        where = {name: float(p)}
        if c is None:
            reason = "no destabilizing Hopf point in the range"
            rows.append(
                _row(base, kind="hopf", point=i, **where, status="not_converged", reason=reason)
            )
            continue
        criticality = "supercritical" if sign[i] > 0 else "subcritical"
        rows.append(_hopf_row(base, c, point=i, **where, stability=criticality))

    def gamma_r(p: float) -> float:
        model = build(p)
        return _criticality_value(model, _first_hopf(model, velocity_range, grid_points))

    gh_points = []
    for i in np.flatnonzero(sign[:-1] * sign[1:] < 0):
        a, b = float(values[i]), float(values[i + 1])
        try:
            p_gh = brent_root(gamma_r, a, b, xtol=1e-14 * max(abs(a), abs(b), 1.0), rtol=1e-15)
        except (ValueError, SolverError, AttributeError):
            continue
        c = _first_hopf(build(p_gh), velocity_range, grid_points)
        gh_points.append((p_gh, i))
        rows.append(_hopf_row(base, c, point=i, **{name: p_gh}, label="GH"))
        special.append({"label": "GH", name: p_gh, "V": c.V0, "branch": 0})
    # the fold curve, from each GH point into its subcritical side (denser near the GH point)
    for k, (p_gh, i) in enumerate(gh_points):
        side = 1.0 if sign[i + 1] < 0 else -1.0
        span = (values[-1] - p_gh) if side > 0 else (p_gh - values[0])
        ps = p_gh + side * span * np.linspace(0, 1, settings.fold_points + 1)[1:] ** 2
        gh = _first_hopf(build(p_gh), velocity_range, grid_points)
        prepare_kernels(build(p_gh), 2.0 * gh.V0, 2 * np.pi / gh.omega0, settings.fold_points,
                        settings.shooting)  # fmt: skip
        rows.append(_hopf_row(base, gh, branch=k + 1, point=0, **{name: p_gh}, label="GH")
                    | {"kind": "fold"})  # the fold curve starts at the GH point  # fmt: skip
        for j, p in enumerate(ps):
            rows.append(_fold_row(build(float(p)), base, k + 1, j + 1, name, float(p),
                                  velocity_range, settings, grid_points))  # fmt: skip
    return rows, special


def _first_hopf(
    model: ShimmyModel, velocity_range: tuple[float, float], grid_points: int
) -> Crossing | None:
    """The model's first destabilizing Hopf point in the range, or None."""
    for c in critical_speeds(model, velocity_range, grid_points):
        if c.kind == "hopf" and c.direction == "destabilizing":
            return c
    return None


def _hopf_row(model: ShimmyModel, c: Crossing, **values: Any) -> dict[str, Any]:
    return _row(
        model, kind="hopf", V=c.V0, frequency_hz=c.omega0 / (2 * np.pi),
        period=2 * np.pi / c.omega0, **values,
    )  # fmt: skip


def _fold_row(
    model: ShimmyModel,
    base: ShimmyModel,
    branch: int,
    point: int,
    name: str,
    p: float,
    velocity_range: tuple[float, float],
    settings: DiagramSettings,
    grid_points: int,
) -> dict[str, Any]:
    """The first fold of cycles of the branch born at the Hopf point of the model at p."""
    hopf = _first_hopf(model, velocity_range, grid_points)
    to_fold = replace(settings, continuation=replace(settings.continuation, stop_at_fold=True))
    cycles, why = (None, "no Hopf point") if hopf is None else _branch_from_hopf(
        model, hopf, velocity_range, to_fold
    )  # fmt: skip
    folds = [s for s in (cycles.special if cycles is not None else []) if s.label == "LP"]
    where = {name: p}
    if not folds:
        reason = why or "the cycle branch showed no fold"
        return _row(base, branch=branch, kind="fold", point=point, **where,
                    status="not_converged", reason=reason)  # fmt: skip
    lp = folds[0]
    return _row(
        base, branch=branch, kind="fold", point=point, **where, V=lp.V, amplitude=lp.amplitude,
        period=lp.period, frequency_hz=1.0 / lp.period, label="LP",
    )  # fmt: skip


def _criticality_value(model: ShimmyModel, crossing: Crossing) -> float:
    """Re gamma (the paper's case) or the sign-deciding Re Gamma at small amplitude; 0 where
    gamma_R vanishes to rounding (multiple_scales calls that point degenerate)."""
    try:
        ms = multiple_scales(model, crossing)
    except SolverError:
        return 0.0
    return ms.gamma.real if ms.quadratic else ms.leading_sign()


def _criticality_sign(model: ShimmyModel, crossing: Crossing | None) -> float:
    if crossing is None:
        return np.nan
    try:
        return float(np.sign(_criticality_value(model, crossing)))
    except SolverError:
        return np.nan


def diagram_table(
    config: Any,
    model: ShimmyModel,
    source: str = "<config>",
    second: str | None = None,
    second_range: tuple[float, float] | None = None,
) -> tuple[Any, list[dict[str, Any]], dict[str, Any]]:
    """The diagram a config asks for (its ``[continuation]`` table, ``second`` overriding),
    as a pandas DataFrame, its special points and the settings used.

    Raises
    ------
    ConfigError
        A second parameter the model does not have, or a range without a Hopf point.
    """
    import pandas as pd

    from shimmy_cli.errors import ConfigError
    from shimmy_cli.io.config import did_you_mean
    from shimmy_cli.studies.parameters import ParameterSets, models_for, varying_parameters
    from shimmy_cli.studies.sweep import shooting_settings

    options = config.continuation
    vrange = tuple(options.velocity_range or config.critical_speed.velocity_range)
    grid = config.critical_speed.grid_points
    settings = DiagramSettings(
        second_points=options.second_points,
        fold_points=options.fold_points,
        continuation=ContinuationSettings(max_points=options.max_points),
        shooting=shooting_settings(config),
    )
    second = second or options.second
    used = {"velocity_range": list(vrange), "second": second}
    if second is None:
        starts = tuple(options.start_velocities or ())
        outside = [v for v in starts if not vrange[0] <= v <= vrange[1]]
        if outside:  # a branch is continued within the range only: it would find nothing
            raise ConfigError(
                f"{source}: continuation.start_velocities: {', '.join(f'{v:g}' for v in outside)} "
                f"outside V = [{vrange[0]:g}, {vrange[1]:g}]; expected velocities within "
                "[continuation] velocity_range (default: [critical_speed] velocity_range)"
            )
        rows, special = one_parameter_diagram(model, vrange, settings, grid, starts)
        if not any(r["kind"] == "cycle" for r in rows):
            raise ConfigError(
                f"{source}: no Hopf point in V = [{vrange[0]:g}, {vrange[1]:g}]: no cycle branch "
                "starts there; widen [continuation] velocity_range or [critical_speed] "
                "velocity_range, or give [continuation] start_velocities where shooting finds "
                "a cycle"
            )
        frame = pd.DataFrame(rows)[diagram_columns(model)]
        return frame, special, used
    allowed = varying_parameters(config)
    if second not in allowed:
        raise ConfigError(
            f"{source}: --second {second!r}: not a parameter of this {config.model.kind} model "
            f"({', '.join(allowed)}){did_you_mean(second, allowed)}"
        )
    if second in diagram_columns(model):
        raise ConfigError(
            f"{source}: --second {second!r}: the diagram table has a column {second!r} "
            "already; rename the parameter"
        )
    origin = "--second-range"
    if second_range is None and options.second_range is not None:
        second_range, origin = tuple(options.second_range), "continuation.second_range"
    if second_range is None:
        grid_axis = (config.sweep.parameters or {}).get(second) if config.sweep else None
        if grid_axis is not None:
            values = grid_axis.grid()
            second_range = (float(values.min()), float(values.max()))
            origin = f"the study's grid sweep.parameters.{second}"
        else:
            value = _current_value(config, second)
            second_range = (0.5 * value, 1.5 * value) if value else (-1.0, 1.0)
            second_range = (min(second_range), max(second_range))
            origin = f"+-50 % of {second}'s value"
    values = np.linspace(*second_range, settings.second_points)
    if not np.all(np.isfinite(values)) or not values[0] < values[-1]:
        raise ConfigError(
            f"{source}: the range of {second!r} from {origin}: expected a finite [low, high] "
            f"with low < high, got {list(second_range)}; give continuation.second_range or "
            "--second-range"
        )

    def build(p: float) -> ShimmyModel:
        return models_for(config, ParameterSets((second,), np.array([[p]])), source)[0]

    models = models_for(config, ParameterSets((second,), values[:, None]), source)
    rows, special = two_parameter_diagram(models, values, second, vrange, build, settings, grid)
    used["second_range"] = list(second_range)
    frame = pd.DataFrame(rows)[diagram_columns(model, second)]
    return frame, special, used


def _current_value(config: Any, name: str) -> float:
    """The value a parameter has in the config."""
    model = config.model.model_dump()
    if "." in name:
        head, key = name.split(".", 1)
        for e in model.get("elements", []):
            if e["name"] == head:
                return float(e[key])
        return float((model.get(head) or {}).get(key, 0.0))
    if name in model.get("parameters", {}) or {}:
        return float(model["parameters"][name])
    return float(model.get(name) or 0.0)
