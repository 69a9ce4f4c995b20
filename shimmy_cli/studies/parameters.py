"""Studies over model parameters: grid axes (``[sweep.parameters]``) and Monte Carlo samples
(``[sweep.samples]``).

Each parameter combination is its own model: the config's ``[model]`` table with the values
substituted and validated again, then built into matrices as usual. For the nose-gear model
any physical parameter may vary; for a state-space model, ``damper_coefficient`` and the
named scalars of ``[model.parameters]`` that its matrix entries are expressions of. Every
numeric parameter of an element is a parameter too, as ``NAME.PARAMETER``
(``collar_freeplay.gap``), and so are the nose gear's ``swivel_friction.force`` and
``swivel_friction.regularization``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from shimmy_cli.errors import ConfigError, ModelError
from shimmy_cli.io.config import ShimmyConfig, did_you_mean
from shimmy_cli.io.schema import ValidationError
from shimmy_cli.models.build import build_model
from shimmy_cli.models.nose_gear import NOSE_GEAR_STATES
from shimmy_cli.models.system import ShimmyModel

__all__ = ["ParameterSets", "models_for", "parameter_sets", "varying_parameters"]

#: Parameter combinations a study may have.
MAX_COMBINATIONS = 1_000_000


#: Combinations ``shimmy validate`` builds and checks, about (a spread of them,
#: :meth:`ParameterSets.spread`): 1e6 had taken ten minutes; a run checks every one.
VALIDATE_COMBINATIONS = 2048
#: A grid's corners a spread takes at most (2^8: every corner of eight parameters).
_CORNERS = 256


@dataclass(frozen=True)
class ParameterSets:
    """The parameter combinations of a study: ``values[i, j]`` is parameter ``names[j]`` of
    combination ``i``."""

    names: tuple[str, ...]
    values: np.ndarray
    sampled: bool = False

    def __len__(self) -> int:
        return self.values.shape[0]

    def spread(self, count: int) -> np.ndarray:
        """Indices of about ``count`` combinations spread over the study, sorted: evenly
        strided (the first and last among them), and for each parameter one combination at
        each of its values (a grid's; a sample's smallest and largest), and a grid's
        corners (every parameter at an end, at most 256): at most ``count`` + the sum of the
        grid's axis lengths + 256. All of them where the study has no more than ``count``."""
        total = len(self)
        if total <= count:
            return np.arange(total)
        picks = [np.linspace(0, total - 1, count).round().astype(int)]
        for column in self.values.T:
            if self.sampled:  # a sample's values are all distinct: its ends
                picks.append(np.array([column.argmin(), column.argmax()]))
            else:  # every value of a grid axis, where the strides could alias past it
                picks.append(np.unique(column, return_index=True)[1])
        low, high = self.values.min(axis=0), self.values.max(axis=0)
        at_end = (self.values == low) | (self.values == high)
        picks.append(np.flatnonzero(at_end.all(axis=1))[:_CORNERS])
        return np.unique(np.concatenate(picks))

    def take(self, indices: np.ndarray) -> ParameterSets:
        """The combinations at ``indices``."""
        return ParameterSets(self.names, self.values[indices], self.sampled)


def _names_used(value: object) -> set[str]:
    """The names every string of a config's model uses (its expressions: matrix entries and
    laws; names of states and laws count too, which only widens it)."""
    from shimmy_cli.expressions import ExpressionError, names_in

    if isinstance(value, str):
        try:
            return names_in(value)
        except ExpressionError:
            return set()
    if isinstance(value, dict):
        return set().union(*(_names_used(v) for v in value.values()))
    if isinstance(value, list | tuple):
        return set().union(*(_names_used(v) for v in value))
    return set()


def _study_columns(states: tuple[str, ...], velocity_unit: str | None) -> set[str]:
    """The columns of the tables a study writes (a sweep's and a stability chart's) beside
    its parameters' own: amp_<state> of ``states``, and V_<unit> where the sweep has one."""
    from types import SimpleNamespace

    from shimmy_cli.io.units import velocity_column
    from shimmy_cli.studies.critical_speed import CHART_COLUMNS
    from shimmy_cli.studies.sweep import table_columns

    columns = {*table_columns(SimpleNamespace(states=states)), *CHART_COLUMNS}
    if velocity_unit is not None:
        columns.add(velocity_column(velocity_unit))
    return columns


_NUMERIC_LAW_PARAMETERS = ("coefficient", "exponent", "force", "regularization", "stiffness", "gap")


def varying_parameters(config: ShimmyConfig) -> tuple[str, ...]:
    """The parameters of the config's model that a study may vary."""
    model = config.model
    elements = tuple(
        f"{e.name}.{k}"
        for e in model.elements
        for k in _NUMERIC_LAW_PARAMETERS
        if getattr(e, k) is not None
    )
    if model.kind == "nose-gear":
        own = tuple(
            k
            for k, f in type(model).model_fields.items()
            if k not in ("kind", "elements", "swept_damper", "swivel_friction")
        )
        friction = (
            ("swivel_friction.force", "swivel_friction.regularization")
            if model.swivel_friction is not None
            else ()
        )
        return (*own, *friction, *elements)
    return ("damper_coefficient", *model.parameters, *elements)


def parameter_sets(
    config: ShimmyConfig, source: str = "<config>", sweep_table: bool = True
) -> ParameterSets | None:
    """The combinations of ``[sweep.parameters]`` (every one of the grid) or the draws of
    ``[sweep.samples]`` (reproducible by seed); None when the config has neither."""
    sweep = config.sweep
    if sweep is None or not (sweep.parameters or sweep.samples):
        return None
    table = "sweep.parameters" if sweep.parameters else "sweep.samples.parameters"
    chosen = sweep.parameters or sweep.samples.parameters
    allowed = varying_parameters(config)
    for name in chosen:
        if name not in allowed:
            raise ConfigError(
                f"{source}: invalid configuration:\n  - {table}.{name}: not a parameter a study "
                f"of a {config.model.kind} model can vary ({', '.join(allowed)})"
                f"{did_you_mean(name, allowed)}"
            )
    model = config.model
    if model.kind == "state-space":
        used = _names_used(model.model_dump())
        for name in chosen:
            if name in model.parameters and name not in used:
                raise ConfigError(
                    f"{source}: invalid configuration:\n  - {table}.{name}: no matrix entry "
                    "or law uses this parameter, so the study would change nothing; use it in "
                    "an entry, or leave it out"
                )
    states = tuple(model.states) if model.kind == "state-space" else NOSE_GEAR_STATES
    columns = _study_columns(states, sweep.velocity.unit)
    for name in chosen:
        if name in columns:  # its values would overwrite the column, or the column them
            raise ConfigError(
                f"{source}: invalid configuration:\n  - {table}.{name}: the tables of a study "
                "have a column of this name already; rename the parameter (in "
                "[model.parameters] and the matrices' expressions)"
            )
    if "damper_coefficient" in chosen and sweep.damper_coefficient is not None:
        # the swept C_d is every combination's: the study's axis would change nothing
        raise ConfigError(
            f"{source}: invalid configuration:\n  - {table}.damper_coefficient: C_d is swept "
            "by sweep.damper_coefficient already; give C_d in one of the two"
        )
    names = tuple(chosen)
    _check_size(config, source, table, sweep_table)
    if sweep.parameters:
        total = int(np.prod([g.count() for g in sweep.parameters.values()]))
        if total > MAX_COMBINATIONS:
            raise ConfigError(
                f"{source}: sweep.parameters: {total:,} combinations; at most "
                f"{MAX_COMBINATIONS:,} (split the study into several configs)"
            )
        axes = [sweep.parameters[n].grid() for n in names]
        values = np.array(list(itertools.product(*axes)), dtype=float).reshape(-1, len(names))
        return ParameterSets(names, values)
    rng = np.random.default_rng(sweep.samples.seed)
    columns = []
    for name in names:
        d = sweep.samples.parameters[name]
        if d.distribution == "normal":
            columns.append(rng.normal(d.mean, d.std, sweep.samples.n))
        elif d.distribution == "uniform":
            columns.append(rng.uniform(d.low, d.high, sweep.samples.n))
        else:
            columns.append(rng.lognormal(d.mean, d.sigma, sweep.samples.n))
    return ParameterSets(names, np.stack(columns, axis=1), sampled=True)


def models_for(
    config: ShimmyConfig,
    sets: ParameterSets,
    source: str = "<config>",
    numbers: np.ndarray | None = None,
) -> list[ShimmyModel]:
    """One validated model per combination; ``numbers``: each combination's number in the
    whole study, where ``sets`` is a part of it (:meth:`ParameterSets.take`).

    Raises
    ------
    ConfigError
        A combination the model refuses (a negative inertia drawn from a wide normal, say),
        naming the combination and what is wrong.
    """
    base = config.model.model_dump()
    models = []
    for i, row in enumerate(sets.values):
        values = dict(zip(sets.names, map(float, row), strict=True))
        update = {k: v for k, v in values.items() if "." not in k}
        if config.model.kind == "state-space":  # named parameters live in [model.parameters]
            named = {k: v for k, v in update.items() if k in base["parameters"]}
            update = {k: v for k, v in update.items() if k not in named}
            update["parameters"] = {**base["parameters"], **named}
        dotted = {k: v for k, v in values.items() if "." in k}
        if dotted:
            update.update(_dotted_update(base, dotted))
        try:
            params = type(config.model).model_validate({**base, **update})
            models.append(build_model(params))
        except (ValidationError, ModelError) as exc:
            detail = (
                "; ".join(e["msg"] for e in exc.errors())
                if isinstance(exc, ValidationError)
                else str(exc)
            )
            shown = ", ".join(f"{k} = {v:g}" for k, v in values.items())
            kind = "sample" if sets.sampled else "combination"
            number = i if numbers is None else int(numbers[i])
            raise ConfigError(
                f"{source}: {kind} {number} of the study ({shown}) gives an invalid model: {detail}"
            ) from None
    return models


def _dotted_update(base: dict, dotted: dict[str, float]) -> dict:
    """``NAME.PARAMETER`` values as updates of the ``[model]`` table: an element's parameter,
    or a field of a nested table (``swivel_friction.force``)."""
    update: dict = {}
    elements = [dict(e) for e in base.get("elements", [])]
    for key, value in dotted.items():
        name, parameter = key.split(".", 1)
        for e in elements:
            if e["name"] == name:
                e[parameter] = value
                break
        else:
            table = dict(update.get(name) or base.get(name) or {})
            table[parameter] = value
            update[name] = table
    if elements:
        update["elements"] = elements
    return update


#: Memory of one combination's model (matrices, inverses, elements, Python objects), bytes.
_MODEL_BYTES = 8192
#: Bytes per table cell (as the sweep's own estimate).
_CELL_BYTES = 24


def _check_size(
    config: ShimmyConfig,
    source: str,
    table: str,
    sweep_table: bool = True,
    memory_limit: int | None = None,
) -> None:
    """Refuse a study whose models (and, for a sweep, table) would not fit in memory, before
    drawing a sample or building a model, with the estimate and how many parts to split it."""
    from shimmy_cli.studies.sweep import _available_memory

    sweep = config.sweep
    grid = sweep.parameters
    count = (
        int(np.prod([g.count() for g in grid.values()], dtype=float)) if grid else sweep.samples.n
    )
    n = 3 if config.model.kind == "nose-gear" else len(config.model.states)
    points = sweep.velocity.count() * len(sweep.damper_coefficient or [1.0]) if sweep_table else 0
    rows = points * len(sweep.methods) * count
    need = (
        count * _MODEL_BYTES + rows * (n + 10 + len(grid or sweep.samples.parameters)) * _CELL_BYTES
    )
    limit = memory_limit if memory_limit is not None else _available_memory() // 2
    if need > limit:
        parts = int(np.ceil(need / limit))
        kind = "combinations" if grid else "samples"
        what = (
            f"{count:,} {kind} x {points:,} grid points x {len(sweep.methods)} methods"
            if sweep_table
            else f"the models of {count:,} {kind}"
        )
        raise ConfigError(
            f"{source}: {table}: {what} would need about {need / 1024**3:,.1f} GiB, more than "
            f"the {limit / 1024**3:,.1f} GiB at hand; split the study into {parts:,} or more "
            "configs and run them one by one"
        )
