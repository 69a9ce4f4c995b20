"""From a validated config to a model: the second stage of the pipeline."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shimmy_cli.errors import ConfigError, ModelError
from shimmy_cli.io.config import (
    ElementParameters,
    NoseGearParameters,
    ShimmyConfig,
    StateSpaceParameters,
    did_you_mean,
    load_config,
)
from shimmy_cli.io.messages import shown_path
from shimmy_cli.models.elements import Element
from shimmy_cli.models.nose_gear import NOSE_GEAR_STATES, TORQUE_EQUATION, nose_gear_model
from shimmy_cli.models.system import ShimmyModel

__all__ = ["build_model", "check_builds", "load_model"]


def build_model(parameters: NoseGearParameters | StateSpaceParameters) -> ShimmyModel:
    """Turn a validated ``[model]`` table into a :class:`ShimmyModel`.

    The legacy damper keys (``damper_coefficient``, and for a state-space model
    ``damper_state`` and ``damper_vector``) become the ``quadratic_damper`` element named
    ``damper``; ``[[model.elements]]`` follow in their order.

    Raises
    ------
    ModelError
        A model that does not build; ``key`` names the entry (``elements.0.input``...).
    """
    if parameters.kind == "nose-gear":
        states = NOSE_GEAR_STATES
        elements = _elements(parameters.elements, states, {}, TORQUE_EQUATION)
        values = parameters.model_dump(exclude={"kind", "elements", "swept_damper"})
        model = nose_gear_model(**values, elements=elements)
    else:
        states = tuple(parameters.states)
        constants = dict(parameters.parameters)
        built = []
        if parameters.damper_coefficient is not None:
            built.append(
                Element(
                    "damper", "quadratic_damper", {"coefficient": parameters.damper_coefficient},
                    np.eye(len(states))[states.index(parameters.damper_state)],
                    np.array(parameters.resolved("damper_vector"), dtype=float),
                )
            )  # fmt: skip
        built += _elements(parameters.elements, states, constants, None, offset=0)
        output = parameters.output_state or parameters.damper_state
        model = ShimmyModel(
            np.array(parameters.resolved("mass"), dtype=float),
            np.array(parameters.resolved("stiffness"), dtype=float),
            np.array(parameters.resolved("stiffness_velocity"), dtype=float),
            tuple(built),
            states=states,
            output_state=states.index(output),
            kind="state-space",
            swept_damper=0 if parameters.damper_coefficient is not None else None,
        )
    return _with_swept_damper(model, parameters.swept_damper)


def _elements(
    tables: list[ElementParameters],
    states: tuple[str, ...],
    constants: dict[str, float],
    default_output: tuple[float, ...] | None,
    offset: int = 0,
) -> list[Element]:
    """The ``[[model.elements]]`` tables as elements."""
    n = len(states)
    out = []
    for i, table in enumerate(tables):
        where = f"elements.{i + offset}"
        if isinstance(table.input, str):
            if table.input not in states:
                raise ModelError(
                    f"{table.input!r} is not one of the states {list(states)}"
                    f"{did_you_mean(table.input, states)}",
                    key=f"{where}.input",
                )
            row = np.eye(n)[states.index(table.input)]
        else:
            row = np.array(table.input, dtype=float)
            if row.size != n:
                raise ModelError(
                    f"expected {n} numbers (one per state), got {row.size}", key=f"{where}.input"
                )
        if table.output is None:
            if default_output is None:
                raise ModelError(
                    f"missing required key (d: {n} numbers, where the force enters)",
                    key=f"{where}.output",
                )
            column = np.array(default_output, dtype=float)
        else:
            column = np.array(table.output, dtype=float)
            if column.size != n:
                raise ModelError(
                    f"expected {n} numbers (one per state), got {column.size}",
                    key=f"{where}.output",
                )
        try:
            out.append(Element(table.name, table.law, table.law_values(), row, column, constants))
        except ModelError as exc:
            # the element's own keys are named by its place in the file
            sub = (exc.key or "").split(".", 2)[2:] if exc.key else []
            raise ModelError(str(exc), key=".".join([where, *sub])) from None
    return out


def _with_swept_damper(model: ShimmyModel, name: str | None) -> ShimmyModel:
    """The model with its C_d axis on the element ``name`` (a damper), or on its only
    ``quadratic_damper`` when no legacy damper and no name is given."""
    names = [e.name for e in model.elements]
    if name is None:
        if model.swept_damper is not None:
            return model
        quadratic = [j for j, e in enumerate(model.elements) if e.law == "quadratic_damper"]
        index = quadratic[0] if len(quadratic) == 1 else None
    else:
        if name not in names:
            raise ModelError(
                f"{name!r} is not an element ({', '.join(names)}){did_you_mean(name, names)}",
                key="swept_damper",
            )
        index = names.index(name)
        if model.elements[index].law not in ("quadratic_damper", "power_damper"):
            raise ModelError(
                f"{name!r} is a {model.elements[index].law} element; the C_d axis needs a damper "
                "(quadratic_damper or power_damper)",
                key="swept_damper",
            )
    return ShimmyModel(
        model.mass, model.stiffness, model.stiffness_velocity, model.elements, model.states,
        model.output_state, model.kind, index,
    )  # fmt: skip


def load_model(path: str | Path) -> tuple[ShimmyConfig, ShimmyModel]:
    """Read and validate a config file and build its model.

    Raises
    ------
    ConfigError
        Anything :func:`~shimmy_cli.io.config.load_config` refuses, or a model that does not
        build, naming the file and the key.
    """
    config = load_config(path)
    return config, check_builds(config, shown_path(path))


def check_builds(config: ShimmyConfig, source: str = "<config>") -> ShimmyModel:
    """The model of a validated config; a model that does not build (a singular mass matrix,
    say) is a :class:`ConfigError` naming the file and the key."""
    try:
        return build_model(config.model)
    except ModelError as exc:
        key = f"model.{exc.key}" if getattr(exc, "key", None) else "model"
        message = str(exc)
        derived = _NOSE_GEAR_INPUTS.get(exc.key or "")
        if config.model.kind == "nose-gear" and derived:
            # a nose gear has no matrix keys: name the parameters the bad matrix is built from
            key, message = "model", f"{exc} (the {exc.key} matrix is built from {derived})"
        raise ConfigError(f"{source}: invalid configuration:\n  - {key}: {message}") from None


_NOSE_GEAR_INPUTS = {
    "mass": "inertia, pivot_damping, relaxation_length",
    "stiffness": "pivot_stiffness, tire_lateral_stiffness, relaxation_length, "
    "mechanical_trail, pneumatic_trail, contact_half_length",
    "stiffness_velocity": "mechanical_trail, relaxation_length, contact_half_length",
}
