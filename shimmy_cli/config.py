"""Gear configuration files: TOML or YAML, validated by pydantic.

A config has a ``[model]`` table (a built-in ``nose-gear`` or a generic ``state-space``
model) and optional tables for each command. Every problem is reported as one
:class:`~shimmy_cli.errors.ConfigError` naming the file, the key path and what is expected.
"""

from __future__ import annotations

import difflib
import re
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from shimmy_cli.errors import ConfigError, ModelError

__all__ = [
    "CriticalSpeedSettings",
    "NoseGearParameters",
    "ShimmyConfig",
    "StateSpaceParameters",
    "load_config",
    "parse_config",
]

SUFFIXES = {".toml": "TOML", ".yaml": "YAML", ".yml": "YAML"}

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Matrix = list[list[float]]


class _Strict(BaseModel):
    # strict: a string is never silently read as a number; ints are accepted as floats.
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


class NoseGearParameters(_Strict):
    """Pivoted nose gear with a stretched-string tire, Eq. (35)-(41). Any consistent units."""

    kind: Literal["nose-gear"]
    inertia: Positive = Field(description="I, moment of inertia about the pivot")
    pivot_damping: NonNegative = Field(description="C_t, linear pivot damping")
    pivot_stiffness: Positive = Field(description="k_t, pivot torsional stiffness")
    tire_lateral_stiffness: Positive = Field(description="k_y, tire lateral stiffness")
    relaxation_length: Positive = Field(description="lambda, tire relaxation length")
    mechanical_trail: float = Field(description="L_m, mechanical trail")
    pneumatic_trail: float = Field(description="L_n, pneumatic trail")
    contact_half_length: NonNegative = Field(description="h, half-length of the contact patch")
    damper_coefficient: Positive = Field(description="C_d, velocity-squared damper coefficient")


class StateSpaceParameters(_Strict):
    """Generic model ``M x' + (K0 + V K1) x + C_d d sgn(x_m) x_m^2 = 0``, Eq. (2)-(3)."""

    kind: Literal["state-space"]
    states: list[str] = Field(min_length=1, description="names of the state variables")
    mass: Matrix = Field(description="M, n x n, invertible")
    stiffness: Matrix = Field(description="K0, n x n")
    stiffness_velocity: Matrix = Field(description="K1, n x n")
    damper_state: str = Field(description="x_m, the state the damper acts on (a name of states)")
    damper_vector: list[float] = Field(description="d / C_d, n entries")
    damper_coefficient: Positive = Field(description="C_d")
    output_state: str | None = Field(
        default=None, description="state that headlines tables (default: damper_state)"
    )

    @field_validator("states")
    @classmethod
    def _unique_names(cls, states: list[str]) -> list[str]:
        if any(not s.strip() for s in states):
            raise ValueError("state names must be non-empty")
        dupes = sorted({s for s in states if states.count(s) > 1})
        if dupes:
            raise ValueError(f"state names must be unique, repeated: {', '.join(dupes)}")
        return states

    @field_validator("mass", "stiffness", "stiffness_velocity")
    @classmethod
    def _square(cls, value: Matrix, info: Any) -> Matrix:
        n = len(info.data.get("states") or [])
        if n and (len(value) != n or any(len(row) != n for row in value)):
            shape = f"{len(value)} x {'/'.join(sorted({str(len(r)) for r in value})) or 0}"
            raise ValueError(
                f"expected a {n} x {n} matrix (one row and column per state), got {shape}"
            )
        return value

    @field_validator("damper_vector")
    @classmethod
    def _length(cls, value: list[float], info: Any) -> list[float]:
        n = len(info.data.get("states") or [])
        if n and len(value) != n:
            raise ValueError(f"expected {n} entries (one per state), got {len(value)}")
        return value

    @field_validator("damper_state", "output_state")
    @classmethod
    def _known_state(cls, value: str | None, info: Any) -> str | None:
        states = info.data.get("states") or []
        if value is not None and states and value not in states:
            raise ValueError(
                f"{value!r} is not one of the states {states}{_did_you_mean(value, states)}"
            )
        return value


class CriticalSpeedSettings(_Strict):
    """Where ``shimmy critical-speed`` looks for stability-boundary crossings."""

    velocity_range: list[float] = Field(
        default=[1.0, 10000.0],
        min_length=2,
        max_length=2,
        description="[low, high] velocities to search, 0 <= low < high",
    )
    grid_points: int = Field(
        default=2001, ge=10, le=1_000_000, description="velocities sampled to bracket crossings"
    )

    @field_validator("velocity_range")
    @classmethod
    def _ordered(cls, value: list[float]) -> list[float]:
        lo, hi = value
        if lo < 0:
            raise ValueError(f"the low end must be >= 0, got {lo}")
        if not hi > lo:
            raise ValueError(
                f"expected [low, high] with low < high, got [{lo}, {hi}] (empty or reversed)"
            )
        return value


ModelParameters = Annotated[NoseGearParameters | StateSpaceParameters, Field(discriminator="kind")]


class ShimmyConfig(_Strict):
    """A whole gear configuration file."""

    name: str | None = Field(default=None, description="a label for the study")
    model: ModelParameters
    critical_speed: CriticalSpeedSettings = CriticalSpeedSettings()


# --------------------------------------------------------------------------- loading


class _YamlLoader(yaml.SafeLoader):
    """SafeLoader that reads ``1e6`` and ``2.5e-3`` as floats, as TOML and YAML 1.2 do."""

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        # PyYAML's constructors raise bare ValueError & co. on values such as 2001-13-45,
        # 0x_ or `!!int ''`: report them as YAML errors at the node, with line and column.
        try:
            return super().construct_object(node, deep=deep)
        except yaml.YAMLError:
            raise
        except (ArithmeticError, AttributeError, LookupError, TypeError, ValueError) as exc:
            kind = str(node.tag).rsplit(":", 1)[-1]
            raise yaml.constructor.ConstructorError(
                None, None, f"invalid {kind} {_short(node.value)}: {exc}", node.start_mark
            ) from None


_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"^[-+]?(?:\d[\d_]*(?:\.\d*)?|\.\d+)[eE][-+]?\d+$|^[-+]?\d[\d_]*\.\d*$|^[-+]?\.\d+$"
    ),
    list("-+0123456789."),
)


def load_config(path: str | Path) -> ShimmyConfig:
    """Read and validate a TOML or YAML config file.

    Parameters
    ----------
    path : str or Path
        A ``.toml``, ``.yaml`` or ``.yml`` file.

    Returns
    -------
    ShimmyConfig
        The validated configuration; its model is known to build (invertible mass matrix).

    Raises
    ------
    ConfigError
        For a missing or unreadable file, a syntax error (with line and column), or any
        invalid key or value; the message names the file and every offending key.
    """
    path = Path(path)
    fmt = SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise ConfigError(
            f"{path}: unsupported config file type {path.suffix!r}; expected .toml, .yaml or .yml"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read config file ({exc})") from None
    return parse_config(text, fmt, source=str(path))


def parse_config(text: str, fmt: str = "TOML", source: str = "<config>") -> ShimmyConfig:
    """Parse and validate config text; ``fmt`` is ``"TOML"`` or ``"YAML"``."""
    data = _parse_text(text, fmt, source)
    try:
        config = ShimmyConfig.model_validate(data)
    except ValidationError as exc:
        lines = [_describe(err) for err in exc.errors()]
        raise ConfigError(f"{source}: invalid configuration:\n" + "\n".join(lines)) from None
    _check_model_builds(config, source)
    return config


def _parse_text(text: str, fmt: str, source: str) -> dict[str, Any]:
    try:
        return _parse_text_unguarded(text, fmt, source)
    except RecursionError:
        raise ConfigError(f"{source}: {fmt} syntax error: values are nested too deeply") from None


def _parse_text_unguarded(text: str, fmt: str, source: str) -> dict[str, Any]:
    if fmt == "TOML":
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{source}: TOML syntax error: {exc}") from None
    try:
        data = yaml.load(text, Loader=_YamlLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (at line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{source}: YAML syntax error: {problem}{where}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: expected a mapping of keys at the top level, got {type(data).__name__}"
        )
    return data


def _check_model_builds(config: ShimmyConfig, source: str) -> None:
    from shimmy_cli.model import build_model

    try:
        build_model(config.model)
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


# --------------------------------------------------------------------------- messages


def _did_you_mean(word: str, choices: typing.Iterable[str]) -> str:
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def _resolve(loc: tuple[Any, ...]) -> tuple[type[BaseModel] | None, list[str]]:
    """Walk an error location through the schema: the model class there and the shown path."""
    cls: type[BaseModel] | None = ShimmyConfig
    shown: list[str] = []
    items = list(loc)
    while items:
        key = items.pop(0)
        shown.append(str(key))
        field = cls.model_fields.get(key) if cls is not None and isinstance(key, str) else None
        if field is None:
            cls = None
            shown.extend(str(k) for k in items)
            break
        members = [a for a in (typing.get_args(field.annotation) or (field.annotation,))]
        models = [m for m in members if isinstance(m, type) and issubclass(m, BaseModel)]
        if len(models) == 1:
            cls = models[0]
        elif len(models) > 1 and items:
            tag = items.pop(0)  # discriminated union: the tag is in the location, not the file
            cls = next(
                (m for m in models if tag in typing.get_args(m.model_fields["kind"].annotation)),
                None,
            )
        else:
            cls = None
            shown.extend(str(k) for k in items)
            break
    return cls, shown


def _describe(err: dict[str, Any]) -> str:
    loc = tuple(err.get("loc", ()))
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        parent, shown = _resolve(loc[:-1])
        key = str(loc[-1])
        valid = list(parent.model_fields) if parent is not None else []
        where = ".".join([*shown, key])
        return f"  - {where}: unknown key{_did_you_mean(key, valid)}"
    parent, shown = _resolve(loc)
    where = ".".join(shown) or "(top level)"
    if kind == "missing":
        owner, _ = _resolve(loc[:-1])
        field = owner.model_fields.get(str(loc[-1])) if owner is not None else None
        desc = f" ({field.description})" if field is not None and field.description else ""
        return f"  - {where}: missing required key{desc}"
    if kind == "union_tag_not_found":
        return f"  - {where}.kind: missing required key (one of 'nose-gear', 'state-space')"
    if kind == "union_tag_invalid":
        tag = err.get("ctx", {}).get("tag", "")
        hint = _did_you_mean(tag, ["nose-gear", "state-space"])
        return f"  - {where}.kind: {tag!r} is not a model kind; expected 'nose-gear' or 'state-space'{hint}"
    msg = str(err.get("msg", "invalid value"))
    msg = msg.removeprefix("Value error, ")
    if "input" in err and kind not in {"value_error", "assertion_error"}:
        msg = f"{msg}, got {_short(err['input'])}"
    return f"  - {where}: {msg}"


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
