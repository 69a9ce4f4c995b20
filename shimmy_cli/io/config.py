"""Gear configuration files: TOML or YAML, validated by :mod:`shimmy_cli.io.schema`.

A config has a ``[model]`` table (a built-in ``nose-gear`` or a generic ``state-space``
model) and optional tables for each command. Every problem is reported as one
:class:`~shimmy_cli.errors.ConfigError` naming the file, the key path and what is expected.
"""

from __future__ import annotations

import math
import re
import stat
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np

from shimmy_cli.errors import ConfigError
from shimmy_cli.io.messages import did_you_mean, shown_path
from shimmy_cli.io.messages import short as _short
from shimmy_cli.io.schema import Field, Record, ValidationError, field_validator, model_validator

__all__ = [
    "LAW_PARAMETERS",
    "METHODS",
    "ContinuationOptions",
    "CriticalSpeedSettings",
    "Distribution",
    "ElementParameters",
    "ExecutorSettings",
    "NoseGearParameters",
    "ParameterGrid",
    "SampleSettings",
    "ShimmyConfig",
    "ShootingOptions",
    "StateSpaceParameters",
    "SweepSettings",
    "TimeDomainOptions",
    "UnitsSettings",
    "VelocityGrid",
    "did_you_mean",
    "load_config",
    "parse_config",
]

SUFFIXES = {".toml": "TOML", ".yaml": "YAML", ".yml": "YAML"}
#: No config needs more: a bound on what a bad path (/dev/zero through a link) can cost.
MAX_CONFIG_BYTES = 10 * 1024 * 1024
#: Values one grid axis may be asked for (the memory check refuses far fewer, with the
#: estimate; this bound keeps the count itself a finite integer).
MAX_GRID_VALUES = 10**15
#: Largest velocity accepted anywhere: far beyond any gear in any units, and small enough
#: that V K1 stays finite.
MAX_VELOCITY = 1e12

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Matrix = list[list[float | str]]  # a state-space entry may be an expression of parameters


LAW_NAMES = (
    "quadratic_damper", "power_damper", "coulomb", "freeplay", "cubic", "saturation", "expression",
)  # fmt: skip
#: The parameters of each force law (``shimmy_cli.models.elements.LAWS``), optional ones last.
LAW_PARAMETERS: dict[str, tuple[str, ...]] = {
    "quadratic_damper": ("coefficient",),
    "power_damper": ("coefficient", "exponent", "regularization"),
    "coulomb": ("force", "regularization"),
    "freeplay": ("stiffness", "gap"),
    "cubic": ("coefficient",),
    "saturation": ("force", "stiffness"),
    "expression": ("expression",),
}
_OPTIONAL_LAW_PARAMETERS = {"power_damper": ("regularization",)}


class ElementParameters(Record):
    """One nonlinear element, ``d f(c . x)``: a ``[[model.elements]]`` table."""

    name: str = Field(description="unique; studies address its parameters as name.parameter")
    law: Literal[
        "quadratic_damper", "power_damper", "coulomb", "freeplay", "cubic", "saturation",
        "expression",
    ] = Field(description="the force law f")  # fmt: skip
    input: str | list[float] = Field(description="c: a state name, or one number per state")
    output: list[float] | None = Field(
        default=None,
        description="d: one number per state, where the force enters (nose-gear: the torque "
        "equation by default)",
    )
    coefficient: float | None = Field(default=None, description="C (dampers), k3 (cubic)")
    # past ~340 the describing function's Gamma((p + 2) / 2) overflows; dampers have p ~ 0.5-3
    # le: expressions.MAX_EXPONENT, not imported here (its ast costs start-up 8 ms)
    exponent: Annotated[float, Field(gt=0, le=100)] | None = Field(
        default=None, description="0 < p <= 100"
    )
    force: Annotated[float, Field(gt=0)] | None = Field(default=None, description="F > 0")
    regularization: Annotated[float, Field(gt=0)] | None = Field(
        default=None, description="s_reg > 0, the input scale of the regularization"
    )
    stiffness: Annotated[float, Field(gt=0)] | None = Field(default=None, description="k > 0")
    gap: Annotated[float, Field(ge=0)] | None = Field(default=None, description="delta >= 0")
    expression: str | None = Field(
        default=None, description="f(s) as an expression of s and [model.parameters] names"
    )

    @field_validator("name")
    @staticmethod
    def _identifier(value: str, data: dict) -> str:
        if not value.isidentifier():
            raise ValueError(f"{_short(value)} is not a name (letters, digits and _)")
        return value

    @model_validator
    def _law_parameters(self) -> ElementParameters:
        takes = LAW_PARAMETERS[self.law]
        optional = _OPTIONAL_LAW_PARAMETERS.get(self.law, ())
        given = [k for k in _ALL_LAW_PARAMETERS if getattr(self, k) is not None]
        extra = [k for k in given if k not in takes]
        if extra:
            raise ValueError(
                f"law {self.law!r} takes {' and '.join(takes)}; {', '.join(extra)} "
                f"{'is' if len(extra) == 1 else 'are'} not among its parameters"
            )
        missing = [k for k in takes if k not in given and k not in optional]
        if missing:
            raise ValueError(f"law {self.law!r} needs {' and '.join(missing)}")
        if self.law in ("quadratic_damper", "power_damper") and not self.coefficient > 0:
            raise ValueError(f"a damper's coefficient must be > 0, got {self.coefficient:g}")
        if self.law == "cubic" and self.coefficient == 0:
            raise ValueError("a cubic coefficient of 0 is no element; leave the element out")
        return self

    def law_values(self) -> dict[str, float | str]:
        """The law's parameters that are set."""
        return {
            k: getattr(self, k) for k in LAW_PARAMETERS[self.law] if getattr(self, k) is not None
        }


_ALL_LAW_PARAMETERS = (
    "coefficient", "exponent", "force", "regularization", "stiffness", "gap", "expression",
)  # fmt: skip


class FrictionParameters(Record):
    """A Coulomb friction torque F sgn(theta_dot), regularized as F tanh(theta_dot / s_reg)."""

    force: Positive = Field(description="F, the friction torque")
    regularization: Positive = Field(description="s_reg, rad/s: the rate below which it is viscous")


def _unique_elements(elements: list[ElementParameters], data: dict) -> list[ElementParameters]:
    names = [e.name for e in elements]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"element names must be unique, repeated: {', '.join(dupes)}")
    return elements


class NoseGearParameters(Record):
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
    damper_coefficient: Positive | None = Field(
        default=None, description="C_d, velocity-squared damper coefficient"
    )
    pivot_freeplay: NonNegative | None = Field(
        default=None, description="a dead band of +/- this angle in the pivot spring, rad"
    )
    swivel_friction: FrictionParameters | None = Field(
        default=None,
        description="{ force = F, regularization = s_reg }: Coulomb torque on theta_dot",
    )
    elements: list[ElementParameters] = Field(
        default_factory=list, description="further nonlinear elements"
    )
    swept_damper: str | None = Field(
        default=None, description="the element whose coefficient is the sweep's C_d axis"
    )

    _elements_unique = field_validator("elements")(_unique_elements)


class StateSpaceParameters(Record):
    """Generic model ``M x' + (K0 + V K1) x + C_d d sgn(x_m) x_m^2 = 0``, Eq. (2)-(3)."""

    kind: Literal["state-space"]
    parameters: dict[str, float] = Field(
        default_factory=dict, description="named scalars the matrix entries may use"
    )
    states: list[str] = Field(min_length=1, description="names of the state variables")
    mass: Matrix = Field(description="M, n x n, invertible")
    stiffness: Matrix = Field(description="K0, n x n")
    stiffness_velocity: Matrix = Field(description="K1, n x n")
    damper_state: str | None = Field(
        default=None, description="x_m, the state the damper acts on (a name of states)"
    )
    damper_vector: list[float | str] | None = Field(default=None, description="d / C_d, n entries")
    damper_coefficient: Positive | None = Field(default=None, description="C_d")
    output_state: str | None = Field(
        default=None, description="state that headlines tables (default: damper_state)"
    )
    elements: list[ElementParameters] = Field(
        default_factory=list, description="further nonlinear elements"
    )
    swept_damper: str | None = Field(
        default=None, description="the element whose coefficient is the sweep's C_d axis"
    )

    _elements_unique = field_validator("elements")(_unique_elements)

    @model_validator
    def _damper_keys(self) -> StateSpaceParameters:
        keys = ("damper_state", "damper_vector", "damper_coefficient")
        given = [k for k in keys if getattr(self, k) is not None]
        if given and len(given) < 3:
            missing = [k for k in keys if k not in given]
            raise ValueError(
                f"the velocity-squared damper needs damper_state, damper_vector and "
                f"damper_coefficient together; missing {', '.join(missing)}"
            )
        if not given and not self.elements:
            raise ValueError(
                "no nonlinear element: give damper_state, damper_vector and damper_coefficient "
                "(the paper's damper) or [[model.elements]]"
            )
        if self.output_state is None and self.damper_state is None:
            raise ValueError("output_state: missing required key (the state that headlines tables)")
        return self

    @field_validator("states")
    @staticmethod
    def _unique_names(states: list[str], data: dict) -> list[str]:
        if any(not s.strip() for s in states):
            raise ValueError("state names must be non-empty")
        dupes = sorted({s for s in states if states.count(s) > 1})
        if dupes:
            raise ValueError(f"state names must be unique, repeated: {', '.join(dupes)}")
        return states

    @field_validator("mass", "stiffness", "stiffness_velocity")
    @staticmethod
    def _square(value: Matrix, data: dict) -> Matrix:
        n = len(data.get("states") or [])
        if n and (len(value) != n or any(len(row) != n for row in value)):
            shape = f"{len(value)} x {'/'.join(sorted({str(len(r)) for r in value})) or 0}"
            raise ValueError(
                f"expected a {n} x {n} matrix (one row and column per state), got {shape}"
            )
        for i, row in enumerate(value):
            for j, entry in enumerate(row):
                _check_entry(entry, data.get("parameters", {}), f"[{i}][{j}]")
        return value

    @field_validator("parameters")
    @staticmethod
    def _identifiers(value: dict[str, float], data: dict) -> dict[str, float]:
        bad = [k for k in value if not k.isidentifier()]
        if bad:
            raise ValueError(f"parameter names must be identifiers (letters, digits, _): {bad}")
        return value

    @field_validator("damper_vector")
    @staticmethod
    def _length(value: list[float] | None, data: dict) -> list[float] | None:
        n = len(data.get("states") or [])
        if value is None:
            return value
        if n and len(value) != n:
            raise ValueError(f"expected {n} entries (one per state), got {len(value)}")
        for i, entry in enumerate(value):
            _check_entry(entry, data.get("parameters", {}), f"[{i}]")
        return value

    def resolved(self, key: str) -> list:
        """The matrix (or vector) ``key`` with every expression evaluated."""
        from shimmy_cli.expressions import evaluate

        def value(entry: float | str) -> float:
            return evaluate(entry, self.parameters) if isinstance(entry, str) else float(entry)

        data = getattr(self, key)
        if data is None:
            return None
        if data and isinstance(data[0], list):
            return [[value(e) for e in row] for row in data]
        return [value(e) for e in data]

    @field_validator("damper_state", "output_state")
    @staticmethod
    def _known_state(value: str | None, data: dict) -> str | None:
        states = data.get("states") or []
        if value is not None and states and value not in states:
            raise ValueError(
                f"{value!r} is not one of the states {states}{did_you_mean(value, states)}"
            )
        return value


def _check_entry(entry: float | str, parameters: dict[str, float], where: str) -> None:
    """An expression entry must parse and name only known parameters."""
    if not isinstance(entry, str):
        return
    from shimmy_cli.expressions import ExpressionError, evaluate

    try:
        evaluate(entry, parameters)
    except ExpressionError as exc:
        hint = did_you_mean(exc.name, parameters) if exc.name else ""
        known = f" (parameters: {', '.join(parameters) or 'none; add [model.parameters]'})"
        raise ValueError(f"entry {where}: {exc}{hint}{known if exc.name else ''}") from None


class CriticalSpeedSettings(Record):
    """Where ``shimmy critical-speed`` looks for stability-boundary crossings."""

    velocity_range: list[float] = Field(
        default=[1.0, 10000.0],
        min_length=2,
        max_length=2,
        description="[low, high] velocities to search, 0 <= low < high",
    )
    grid_points: int = Field(
        default=2001, ge=10, le=100_000, description="velocities sampled to bracket crossings"
    )

    @field_validator("velocity_range")
    @staticmethod
    def _ordered(value: list[float], data: dict) -> list[float]:
        lo, hi = value
        if lo < 0:
            raise ValueError(f"the low end must be >= 0, got {lo}")
        if hi > MAX_VELOCITY:
            raise ValueError(f"the high end must be <= {MAX_VELOCITY:g}, got {hi:.6g}")
        if not hi > lo:
            raise ValueError(
                f"expected [low, high] with low < high, got [{lo}, {hi}] (empty or reversed)"
            )
        return value


METHODS = ("perturbation", "harmonic_balance", "time_domain", "shooting")


class ParameterGrid(Record):
    """Values of a grid axis: ``{start, stop, num}``, ``{start, stop, step}`` or a list."""

    start: float | None = Field(default=None, description="first value")
    stop: float | None = Field(default=None, description="last value")
    num: Annotated[int, Field(ge=1)] | None = Field(default=None, description="number of values")
    step: float | None = Field(default=None, description="spacing, with the sign of stop - start")
    values: list[float] | None = Field(default=None, min_length=1, description="explicit values")

    @model_validator
    def _one_form(self) -> ParameterGrid:
        if self.values is not None:
            if any(v is not None for v in (self.start, self.stop, self.num, self.step)):
                raise ValueError(
                    "give either a list of values or {start, stop, num | step}, not both"
                )
            return self
        if self.start is None or self.stop is None:
            raise ValueError(
                "expected {start = ..., stop = ..., num = ...} (or step = ...) or a list"
            )
        if (self.num is None) == (self.step is None):
            raise ValueError("give exactly one of num (how many values) and step (their spacing)")
        if self.step is not None:
            span = self.stop - self.start
            if self.step == 0 or (span != 0 and np.sign(self.step) != np.sign(span)):
                raise ValueError(
                    f"step = {self.step:.6g} cannot go from start = {self.start:.6g} to stop = "
                    f"{self.stop:.6g}; it must be nonzero with the sign of stop - start"
                )
            with np.errstate(over="ignore"):
                count = span / self.step
            if not np.isfinite(count) or count >= MAX_GRID_VALUES:
                raise ValueError(
                    f"step = {self.step:.6g} from {self.start:.6g} to {self.stop:.6g} would give "
                    f"more than {MAX_GRID_VALUES:,} values; use a larger step"
                )
            if span != 0 and self.count() < 2:  # the grid would be start alone
                raise ValueError(
                    f"step = {self.step:.6g} is longer than stop - start = {span:.6g}: the grid "
                    f"would be [{self.start:.6g}] alone; give a smaller step, or values = "
                    f"[{self.start:.6g}]"
                )
        if self.num == 1 and self.start != self.stop:  # numpy's linspace would give start alone
            raise ValueError(
                f"num = 1 from {self.start:.6g} to {self.stop:.6g} would give [{self.start:.6g}] "
                "alone; give num >= 2, or start = stop"
            )
        if self.num is not None and self.num > MAX_GRID_VALUES:
            raise ValueError(f"num = {self.num:,}: at most {MAX_GRID_VALUES:,} values")
        if self.values is not None and len(self.values) > MAX_GRID_VALUES:
            raise ValueError(f"{len(self.values):,} values: at most {MAX_GRID_VALUES:,}")
        return self

    def count(self) -> int:
        """Number of values, without building the grid."""
        if self.values is not None:
            return len(self.values)
        if self.num is not None:
            return self.num
        return int(np.floor((self.stop - self.start) / self.step * (1 + 1e-12))) + 1

    def grid(self) -> np.ndarray:
        """The values."""
        if self.values is not None:
            return np.array(self.values, dtype=float)
        if self.num is not None:
            return np.linspace(self.start, self.stop, self.num)
        return self.start + self.step * np.arange(self.count())


Velocity = Annotated[float, Field(ge=0, le=MAX_VELOCITY)]


class VelocityGrid(ParameterGrid):
    """Velocities of a sweep: ``{start, stop, num}``, ``{start, stop, step}`` or a list."""

    start: Velocity | None = Field(default=None, description="first velocity")
    stop: Velocity | None = Field(default=None, description="last velocity")
    values: list[Velocity] | None = Field(
        default=None, min_length=1, description="explicit velocities, each >= 0"
    )
    unit: Literal["kn", "mph", "km/h", "m/s", "ft/s", "in/s"] | None = Field(
        default=None, description="unit of these velocities; needs [units] length"
    )

    def velocities(self) -> np.ndarray:
        """The velocities, in the unit given (converted by the sweep plan)."""
        return self.grid()


#: A unit as a label: short, printable text such as "rad", "lbf in s^2/rad^2".
UnitLabel = Annotated[str, Field(min_length=1, max_length=40, pattern=r"^[^\x00-\x1f\x7f]+$")]


class UnitsSettings(Record):
    """The model's units, for velocity conversion and labels; shimmy never converts the model.

    Time is in seconds. ``states`` and ``damper_coefficient`` are labels, shown beside the
    amplitudes and C_d; a nose-gear model's states default to rad/s, rad and the length unit,
    and its C_d to ``<force> <length> s^2/rad^2`` when ``force`` is given.
    """

    length: Literal["m", "cm", "mm", "in", "ft"] = Field(
        description="length unit the model is written in (velocities are length / s)"
    )
    force: Literal["N", "kN", "lbf"] | None = Field(
        default=None, description="force unit (a nose-gear C_d is then in force length s^2/rad^2)"
    )
    states: dict[str, UnitLabel] = Field(
        default_factory=dict, description='the unit of each state, e.g. { theta = "rad" }'
    )
    damper_coefficient: UnitLabel | None = Field(
        default=None, description='the unit of C_d, e.g. "lbf in s^2/rad^2"'
    )


class Distribution(Record):
    """How one parameter is sampled: normal (mean, std), uniform (low, high) or lognormal
    (mean and sigma of the logarithm)."""

    distribution: Literal["normal", "uniform", "lognormal"]
    mean: float | None = Field(default=None, description="normal: mean; lognormal: mean of log")
    std: Annotated[float, Field(ge=0)] | None = Field(default=None, description="normal: std")
    sigma: Annotated[float, Field(ge=0)] | None = Field(
        default=None, description="lognormal: std of log"
    )
    low: float | None = Field(default=None, description="uniform: lower bound")
    high: float | None = Field(default=None, description="uniform: upper bound")

    @model_validator
    def _parameters(self) -> Distribution:
        need = {
            "normal": ("mean", "std"),
            "uniform": ("low", "high"),
            "lognormal": ("mean", "sigma"),
        }[self.distribution]
        given = {k for k in ("mean", "std", "sigma", "low", "high") if getattr(self, k) is not None}
        if given != set(need):
            raise ValueError(
                f"a {self.distribution} distribution takes exactly {' and '.join(need)}"
            )
        if self.distribution == "uniform" and not self.low < self.high:
            raise ValueError(f"expected low < high, got low = {self.low:g}, high = {self.high:g}")
        if self.distribution == "uniform" and not math.isfinite(self.high - self.low):
            raise ValueError(  # numpy's uniform draws from low + (high - low) u
                f"expected high - low to be finite, got low = {self.low:g}, high = {self.high:g}"
            )
        return self


class SampleSettings(Record):
    """Monte Carlo over model parameters, reproducible by seed."""

    n: int = Field(ge=1, le=10_000_000, description="number of samples")
    seed: int = Field(default=0, ge=0, description="random seed")
    parameters: dict[str, Distribution] = Field(
        min_length=1, description="parameter -> distribution"
    )


class SweepSettings(Record):
    """The grid and methods of ``shimmy sweep``."""

    velocity: VelocityGrid = Field(description="{start, stop, num}, {start, stop, step} or a list")
    damper_coefficient: list[Positive] | None = Field(
        default=None, min_length=1, description="C_d values (default: the model's C_d)"
    )
    methods: list[Literal["perturbation", "harmonic_balance", "time_domain", "shooting"]] = Field(
        default=list(METHODS[:3]), min_length=1, description="any of " + ", ".join(METHODS)
    )
    parameters: dict[str, ParameterGrid] | None = Field(
        default=None, description="model parameters as further grid axes"
    )
    samples: SampleSettings | None = Field(default=None, description="Monte Carlo samples")

    @field_validator("parameters", mode="before")
    @staticmethod
    def _lists_are_values(value: Any, data: dict) -> Any:
        if isinstance(value, dict):
            return {k: {"values": v} if isinstance(v, list) else v for k, v in value.items()}
        return value

    @model_validator
    def _grid_or_samples(self) -> SweepSettings:
        if self.parameters and self.samples:
            raise ValueError("give [sweep.parameters] (a grid) or [sweep.samples], not both")
        return self

    @field_validator("velocity", mode="before")
    @staticmethod
    def _list_is_values(value: Any, data: dict) -> Any:
        return {"values": value} if isinstance(value, list) else value

    @field_validator("damper_coefficient", mode="before")
    @staticmethod
    def _scalar_is_list(value: Any, data: dict) -> Any:
        return [value] if isinstance(value, int | float) and not isinstance(value, bool) else value

    @field_validator("methods")
    @staticmethod
    def _dedupe(value: list[str], data: dict) -> list[str]:
        return list(dict.fromkeys(value))


class TimeDomainOptions(Record):
    """Settings of the time-domain method; every one is optional."""

    initial_state: dict[str, float] | Literal["harmonic_balance"] | None = Field(
        default=None,
        description='x(0) as {state = value, ...} (others 0), or "harmonic_balance" to start '
        "on the predicted cycle; default: 1e-3 in the output state",
    )
    steps_per_period: int = Field(default=32, ge=16, le=4096, description="RK4 steps per period")
    window_periods: int = Field(default=6, ge=4, le=1000, description="periods per window")
    rtol: float = Field(default=1e-4, gt=0, lt=0.1, description="settling tolerance")
    min_periods: float = Field(default=8.0, ge=0, description="periods before any verdict")
    max_periods: float = Field(default=4000.0, gt=0, le=1e7, description="give up after this")
    batch_points: int = Field(
        default=512, ge=1, le=1_000_000, description="points per batch of the process pool"
    )
    damper_scaling: bool = Field(
        default=True,
        description="integrate each velocity once and use the exact 1/C_d scaling for other C_d",
    )

    @model_validator
    def _periods_ordered(self) -> TimeDomainOptions:
        if self.min_periods > self.max_periods:
            raise ValueError(
                f"min_periods = {self.min_periods:g} exceeds max_periods = {self.max_periods:g}: "
                "no point could ever settle"
            )
        return self

    @field_validator("initial_state", mode="before")
    @staticmethod
    def _initial_state_form(value: Any, data: dict) -> Any:
        if isinstance(value, str) and value != "harmonic_balance":
            raise ValueError(
                f'expected a table of state values such as {{ theta = 1e-3 }} or "harmonic_balance", got {value!r}'
            )
        return value


class ShootingOptions(Record):
    """Settings of the shooting method; every one is optional."""

    steps_per_period: int = Field(
        default=64, ge=16, le=4096, multiple_of=2, description="RK4 steps per period, even"
    )
    tol: float = Field(default=1e-9, gt=0, lt=1e-3, description="Newton residual, relative")
    max_iterations: int = Field(default=30, ge=1, le=1000, description="Newton iterations")
    continuation_passes: int = Field(
        default=200, ge=0, le=100_000, description="passes of continuation along V"
    )


class ExecutorSettings(Record):
    """Where the time-domain batches run: the local process pool or a Dask cluster."""

    kind: Literal["local", "dask"] = Field(default="local", description="local or dask")
    address: str | None = Field(
        default=None, description="the Dask scheduler, e.g. tcp://host:8786 (kind = dask)"
    )

    @model_validator
    def _address(self) -> ExecutorSettings:
        if self.kind == "dask" and not self.address:
            raise ValueError('kind = "dask" needs address = "tcp://host:8786"')
        if self.kind == "local" and self.address:
            raise ValueError('address is for kind = "dask"')
        return self

    def scheduler(self) -> str | None:
        return self.address if self.kind == "dask" else None


class ContinuationOptions(Record):
    """Settings of ``shimmy continue``; every one is optional."""

    velocity_range: list[float] | None = Field(
        default=None, min_length=2, max_length=2,
        description="[low, high] of V (default: [critical_speed] velocity_range)",
    )  # fmt: skip
    second: str | None = Field(default=None, description="a model parameter: two-parameter diagram")
    second_range: list[float] | None = Field(
        default=None, min_length=2, max_length=2, description="[low, high] of the second parameter"
    )
    second_points: int = Field(default=41, ge=3, le=2001, description="values on the Hopf curve")
    fold_points: int = Field(default=8, ge=1, le=200, description="folds located per GH point")
    max_points: int = Field(default=400, ge=10, le=100_000, description="points per branch")
    start_velocities: list[Annotated[float, Field(ge=0, le=MAX_VELOCITY)]] | None = Field(
        default=None,
        max_length=100,
        description="velocities where every cycle shooting finds starts a branch too (isolas)",
    )

    @field_validator("velocity_range", "second_range")
    @staticmethod
    def _ordered(value: list[float] | None, data: dict) -> list[float] | None:
        if value is not None and not value[0] < value[1]:
            raise ValueError(f"expected [low, high] with low < high, got {value}")
        if value is not None and not math.isfinite(value[1] - value[0]):
            raise ValueError(f"expected a finite [low, high] (and high - low finite), got {value}")
        return value


ModelParameters = Annotated[NoseGearParameters | StateSpaceParameters, Field(discriminator="kind")]


class ShimmyConfig(Record):
    """A whole gear configuration file."""

    name: str | None = Field(default=None, description="a label for the study")
    model: ModelParameters
    # after model: its states are known when the units of states are checked
    units: UnitsSettings | None = Field(default=None, description="the model's units")
    critical_speed: CriticalSpeedSettings = CriticalSpeedSettings()
    sweep: SweepSettings | None = Field(default=None, description="the grid of `shimmy sweep`")
    time_domain: TimeDomainOptions = TimeDomainOptions()
    shooting: ShootingOptions = ShootingOptions()
    executor: ExecutorSettings = ExecutorSettings()
    continuation: ContinuationOptions = ContinuationOptions()

    @field_validator("units")
    @staticmethod
    def _units_of_known_states(value: UnitsSettings | None, data: dict) -> Any:
        model = data.get("model")
        if value is None or model is None or not value.states:
            return value
        states = list(model.states) if model.kind == "state-space" else ["theta_dot", "theta", "y"]
        for name in value.states:
            if name not in states:
                raise ValueError(
                    f"states: {name!r} is not one of the states {states}{did_you_mean(name, states)}"
                )
        return value


# --------------------------------------------------------------------------- loading


def load_config(path: str | Path) -> ShimmyConfig:
    """Read and validate a TOML or YAML config file.

    Parameters
    ----------
    path : str or Path
        A ``.toml``, ``.yaml`` or ``.yml`` file.

    Returns
    -------
    ShimmyConfig
        The validated configuration. Whether its model builds (an invertible mass matrix,
        say) is the next stage's check: :func:`shimmy_cli.models.build.load_model`.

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
            f"{shown_path(path)}: unsupported config file type {path.suffix!r}; expected .toml, .yaml or .yml"
        )
    try:
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError(
                f"{shown_path(path)}: not a regular file (a FIFO, device or directory); give a config file"
            )
        if info.st_size > MAX_CONFIG_BYTES:
            raise ConfigError(
                f"{shown_path(path)}: {info.st_size:,} bytes; a config has at most {MAX_CONFIG_BYTES:,}"
            )
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)  # the file may grow after the check
        if len(raw) > MAX_CONFIG_BYTES:
            raise ConfigError(
                f"{shown_path(path)}: more than {MAX_CONFIG_BYTES:,} bytes; not a config"
            )
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{shown_path(path)}: config file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{shown_path(path)}: cannot read config file ({exc})") from None
    return parse_config(text, fmt, source=shown_path(path))


def parse_config(text: str, fmt: str = "TOML", source: str = "<config>") -> ShimmyConfig:
    """Parse and validate config text; ``fmt`` is ``"TOML"`` or ``"YAML"``."""
    data = _parse_text(text, fmt, source)
    try:
        config = ShimmyConfig.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        meant = [err for err in errors if not _other_union_member(err, data)]
        lines = [_describe(err, data) for err in meant or errors]  # never an empty message
        raise ConfigError(f"{source}: invalid configuration:\n" + "\n".join(lines)) from None
    return config


#: Deepest bracket nesting a config may have (none needs more than a few levels).
MAX_BRACKET_DEPTH = 200


def _bracket_depth(text: str) -> int:
    """Deepest nesting of [ and { in ``text`` (quotes not excluded: a bound, not a parse)."""
    import numpy as np

    chars = np.frombuffer(text.encode("utf-8", "replace"), dtype=np.uint8)
    step = np.isin(chars, (ord("["), ord("{"))).astype(np.int64)
    step -= np.isin(chars, (ord("]"), ord("}")))
    return int(np.cumsum(step).max(initial=0))


def _parse_text(text: str, fmt: str, source: str) -> dict[str, Any]:
    # a parser takes ~1 s to hit its recursion limit on 5,000 levels: refuse those first
    if _bracket_depth(text) > MAX_BRACKET_DEPTH:
        raise ConfigError(f"{source}: {fmt} syntax error: values are nested too deeply")
    try:
        return _parse_text_unguarded(text, fmt, source)
    except RecursionError:
        raise ConfigError(f"{source}: {fmt} syntax error: values are nested too deeply") from None


def _parse_text_unguarded(text: str, fmt: str, source: str) -> dict[str, Any]:
    text = text.removeprefix("\ufeff")  # a UTF-8 byte-order mark is no syntax error
    if fmt == "TOML":
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{source}: TOML syntax error: {exc}") from None
    import yaml

    from shimmy_cli.io.yaml_reader import load_yaml

    try:
        data = load_yaml(text)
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


# --------------------------------------------------------------------------- messages


def _is_member_tag(part: Any) -> bool:
    """pydantic names union members in error locations by their type, e.g. ``dict[str,float]``."""
    return (
        isinstance(part, str) and "[" in part and part.split("[")[0] in {"dict", "literal", "list"}
    )


def _member_tags(loc: tuple, data: Any) -> list[bool]:
    """Per part of an error's location, whether it is a union member's tag (:func:`_is_member_tag`)
    rather than a key of the file: a file's own key 'literal[' is a key (it had hidden every
    error, so that the message named none)."""
    tags, node = [], data
    for p in loc:
        keyed = isinstance(node, dict) and p in node
        if keyed or (isinstance(node, list) and isinstance(p, int) and 0 <= p < len(node)):
            tags.append(False)
            node = node[p]
        else:  # a member's tag, or a union's discriminator ('nose-gear'): no data of its own
            tags.append(_is_member_tag(p))
    return tags


def _other_union_member(err: dict[str, Any], data: Any) -> bool:
    """The error of a union member the input plainly was not meant for (a table vs a string)."""
    loc = err.get("loc", ())
    tags = _member_tags(loc, data)
    literal = any(t and str(p).startswith("literal[") for p, t in zip(loc, tags, strict=True))
    return literal and not isinstance(err.get("input"), str)


def check_methods(names: typing.Iterable[str], where: str) -> list[str]:
    """``names`` without repeats, each one of :data:`METHODS`.

    Raises
    ------
    ConfigError
        None given, or an unknown name; the message starts with ``where`` (a key or option).
    """
    chosen = list(dict.fromkeys(names))
    expected = f"expected any of {', '.join(METHODS)}"
    if not chosen:
        raise ConfigError(f"{where}: give at least one method; {expected}")
    for name in chosen:
        if name not in METHODS:
            raise ConfigError(
                f"{where}: unknown method {name!r}; {expected}{did_you_mean(name, METHODS)}"
            )
    return chosen


def _resolve(loc: tuple[Any, ...]) -> tuple[type[Record] | None, list[str]]:
    """Walk an error location through the schema: the model class there and the shown path."""
    cls: type[Record] | None = ShimmyConfig
    shown: list[str] = []
    items = list(loc)
    through_list = False
    while items:
        key = items.pop(0)
        shown.append(str(key))
        if isinstance(key, int) and through_list:
            through_list = False  # an item of a list of tables: the table's class stays
            continue
        field = cls.model_fields.get(key) if cls is not None and isinstance(key, str) else None
        if field is None:
            cls = None
            shown.extend(str(k) for k in items)
            break
        models = field.records
        if len(models) == 1:
            cls = models[0]
            through_list = typing.get_origin(field.annotation) is list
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


def _as_in_file(shown: list[str], raw: Any) -> list[str]:
    """The key path as the file spells it: drop what before-validators added (a list read as
    ``{values = [...]}``, a number read as a one-item list)."""
    out: list[str] = []
    for i, part in enumerate(shown):
        last = i == len(shown) - 1
        if isinstance(raw, dict):
            if part in raw:
                raw = raw[part]
            elif not last:
                continue  # a key the loader inserted
            out.append(part)
        elif isinstance(raw, list):
            if not part.isdigit():
                continue  # a key the loader inserted over a list
            if int(part) < len(raw):
                raw = raw[int(part)]
            elif not last:
                continue
            out.append(part)
        else:
            break  # a scalar the loader wrapped in a list
    return out


def _describe(err: dict[str, Any], raw: Any = None) -> str:
    loc = err.get("loc", ())
    loc = tuple(p for p, t in zip(loc, _member_tags(loc, raw), strict=True) if not t)
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        parent, shown = _resolve(loc[:-1])
        key = str(loc[-1])
        valid = list(parent.model_fields) if parent is not None else []
        where = (
            ".".join([*_as_in_file(shown, raw), key])
            if raw is not None
            else ".".join([*shown, key])
        )
        return f"  - {where}: unknown key{did_you_mean(key, valid)}"
    parent, shown = _resolve(loc)
    if raw is not None:
        shown = _as_in_file(shown, raw)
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
        hint = did_you_mean(tag, ["nose-gear", "state-space"])
        return f"  - {where}.kind: {tag!r} is not a model kind; expected 'nose-gear' or 'state-space'{hint}"
    if kind == "literal_error":
        expected = re.findall(r"'([^']*)'", str(err.get("ctx", {}).get("expected", "")))
        hint = did_you_mean(err.get("input", ""), expected)
        return f"  - {where}: {err.get('input')!r} is not one of {', '.join(expected)}{hint}"
    msg = str(err.get("msg", "invalid value"))
    if "input" in err and kind not in {"value_error", "assertion_error"}:
        msg = f"{msg}, got {_short(err['input'])}"
    return f"  - {where}: {msg}"
