"""From a validated config to a model: the second stage of the pipeline."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shimmy_cli.errors import ConfigError, ModelError
from shimmy_cli.io.config import NoseGearParameters, ShimmyConfig, StateSpaceParameters, load_config
from shimmy_cli.models.nose_gear import nose_gear_model
from shimmy_cli.models.system import ShimmyModel

__all__ = ["build_model", "check_builds", "load_model"]


def build_model(parameters: NoseGearParameters | StateSpaceParameters) -> ShimmyModel:
    """Turn a validated ``[model]`` table into a :class:`ShimmyModel`."""
    if parameters.kind == "nose-gear":
        values = parameters.model_dump(exclude={"kind"})
        return nose_gear_model(**values)
    states = tuple(parameters.states)
    output = parameters.output_state or parameters.damper_state
    return ShimmyModel(
        np.array(parameters.resolved("mass"), dtype=float),
        np.array(parameters.resolved("stiffness"), dtype=float),
        np.array(parameters.resolved("stiffness_velocity"), dtype=float),
        np.array(parameters.resolved("damper_vector"), dtype=float),
        damper_state=states.index(parameters.damper_state),
        damper_coefficient=parameters.damper_coefficient,
        states=states,
        output_state=states.index(output),
        kind="state-space",
    )


def load_model(path: str | Path) -> tuple[ShimmyConfig, ShimmyModel]:
    """Read and validate a config file and build its model.

    Raises
    ------
    ConfigError
        Anything :func:`~shimmy_cli.io.config.load_config` refuses, or a model that does not
        build, naming the file and the key.
    """
    config = load_config(path)
    return config, check_builds(config, str(path))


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
