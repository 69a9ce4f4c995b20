"""Velocity units for configs and tables.

shimmy computes in whatever consistent units the model is written in; it never converts the
model. A config that names its length unit (``[units] length = "in"``) may give sweep
velocities in another unit (``unit = "kn"``); they are converted to model units (length per
second) once, when the grid is built, and the table carries both.

Factors are exact by definition: 1 in = 0.0254 m, 1 ft = 0.3048 m, 1 kn = 1852 m / 3600 s,
1 mph = 0.44704 m/s, 1 km/h = 1 / 3.6 m/s.

The same ``[units]`` table labels every number shimmy shows (:func:`model_units`): the
velocity unit ``<length>/s``, each state's unit (``[units] states``; a nose-gear model's
``theta_dot``, ``theta`` and ``y`` are in rad/s, rad and the length unit) and C_d's.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "LENGTH_UNITS",
    "NOSE_GEAR_STATE_UNITS",
    "VELOCITY_UNITS",
    "ModelUnits",
    "model_units",
    "velocity_column",
    "velocity_factor",
    "with_unit",
]

#: metres per length unit
LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
#: metres per second per velocity unit
VELOCITY_UNITS = {
    "m/s": 1.0,
    "km/h": 1.0 / 3.6,
    "kn": 1852.0 / 3600.0,
    "mph": 0.44704,
    "ft/s": 0.3048,
    "in/s": 0.0254,
}


def velocity_factor(unit: str, length: str) -> float:
    """Model velocity units (``length`` per second) in one ``unit``.

    Examples
    --------
    >>> round(velocity_factor("kn", "in"), 6)   # one knot in in/s
    20.253718
    >>> velocity_factor("in/s", "in")
    1.0
    """
    return VELOCITY_UNITS[unit] / LENGTH_UNITS[length]


def velocity_column(unit: str) -> str:
    """Name of the table column holding V in ``unit``: ``V_kn``, ``V_km_h``, ``V_m_s``..."""
    return "V_" + unit.replace("/", "_")


#: Angular units the nose-gear model's states are in whatever the length unit (its equations
#: are written in radians); ``y``, the tire's lateral deflection, is in the length unit.
NOSE_GEAR_STATE_UNITS = {"theta_dot": "rad/s", "theta": "rad", "y": None}


@dataclass(frozen=True)
class ModelUnits:
    """The units of a config's quantities, for labels: what ``[units]`` says and implies.

    Every field is None (or empty) where the config does not say: the quantity is then shown
    without a unit. Time is always in seconds, angular frequency in rad/s and frequency in Hz
    (the solvers' own units); shimmy never converts the model.

    Attributes
    ----------
    length : str or None
        The model's length unit (``[units] length``).
    velocity : str or None
        The model's velocity unit, ``<length>/s``: the unit of ``V``, ``V0`` and every
        velocity in tables, JSON, plots and messages.
    states : dict of str to str
        The unit of each state whose unit is known (``[units] states``; for a nose-gear
        model ``theta_dot`` in rad/s, ``theta`` in rad and ``y`` in the length unit by
        default). Amplitudes of a state are in its unit.
    damper_coefficient : str or None
        The unit of C_d: ``[units] damper_coefficient``, else for a nose-gear model with
        ``[units] force`` the torque per rate squared, ``<force> <length> s^2/rad^2``.
    sweep_velocity : str or None
        The unit the sweep's velocities are given in (``sweep.velocity.unit``), whose
        column ``V_<unit>`` the table has beside ``V``.
    """

    length: str | None = None
    velocity: str | None = None
    states: dict[str, str] = field(default_factory=dict)
    damper_coefficient: str | None = None
    sweep_velocity: str | None = None

    @property
    def declared(self) -> bool:
        """Whether the config has ``[units]`` at all."""
        return self.length is not None

    def of_state(self, state: str) -> str | None:
        """The unit of ``state``, or None if unknown."""
        return self.states.get(state)

    def rate(self, quantity: str | None) -> str | None:
        """The unit of ``quantity`` per unit velocity (a slope d/dV), or None."""
        if quantity is None or self.velocity is None:
            return None
        return f"{quantity} per {self.velocity}"

    def as_dict(self) -> dict[str, Any] | None:
        """JSON-ready; None without ``[units]``."""
        if not self.declared:
            return None
        return {
            "length": self.length,
            "velocity": self.velocity,
            "time": "s",
            "angular_frequency": "rad/s",
            "frequency": "Hz",
            "states": dict(self.states),
            "damper_coefficient": self.damper_coefficient,
            **({"sweep_velocity": self.sweep_velocity} if self.sweep_velocity else {}),
        }

    def columns(self, names: Iterable[str]) -> dict[str, str]:
        """The unit of each table column whose unit is known (``V``, ``amp_theta``...)."""
        known: dict[str, str | None] = {
            "V": self.velocity,
            "V0": self.velocity,
            "Cd": self.damper_coefficient,
            "omega": "rad/s",
            "omega0": "rad/s",
            "frequency_hz": "Hz",
            "simulated_time": "s",
            "period": "s",
            "t": "s",
        }
        if self.sweep_velocity is not None:
            known[velocity_column(self.sweep_velocity)] = self.sweep_velocity
        for state, unit in self.states.items():
            known[f"amp_{state}"] = unit
            known.setdefault(state, unit)
        return {c: known[c] for c in names if known.get(c) is not None}


def with_unit(text: str, unit: str | None, style: str = "paren") -> str:
    """``text`` with ``unit`` after it: ``"V0 (in/s)"`` (``style="paren"``) or
    ``"196.26 in/s"`` (``style="space"``); ``text`` alone when the unit is unknown."""
    if not unit:
        return text
    return f"{text} ({unit})" if style == "paren" else f"{text} {unit}"


def model_units(config: Any) -> ModelUnits:
    """What a validated config (:class:`~shimmy_cli.io.config.ShimmyConfig`) says of its units.

    Examples
    --------
    >>> from shimmy_cli.io.config import parse_config
    >>> cfg = parse_config('''
    ... [units]
    ... length = "in"
    ... force = "lbf"
    ... [model]
    ... kind = "nose-gear"
    ... inertia = 189.0
    ... pivot_damping = 2268.0
    ... pivot_stiffness = 2.4741e6
    ... tire_lateral_stiffness = 6861.4
    ... relaxation_length = 10.24
    ... mechanical_trail = 3.0
    ... pneumatic_trail = 5.75
    ... contact_half_length = 6.72
    ... damper_coefficient = 2268.0
    ... ''')
    >>> u = model_units(cfg)
    >>> u.velocity, u.states, u.damper_coefficient
    ('in/s', {'theta_dot': 'rad/s', 'theta': 'rad', 'y': 'in'}, 'lbf in s^2/rad^2')
    """
    declared = getattr(config, "units", None)
    sweep = getattr(config, "sweep", None)
    sweep_unit = sweep.velocity.unit if sweep is not None else None
    if declared is None:
        return ModelUnits()
    length = declared.length
    states: dict[str, str] = {}
    cd = declared.damper_coefficient
    if config.model.kind == "nose-gear":
        states = {s: (u or length) for s, u in NOSE_GEAR_STATE_UNITS.items()}
        if cd is None and declared.force is not None:
            cd = f"{declared.force} {length} s^2/rad^2"
    states.update(declared.states)
    order = list(NOSE_GEAR_STATE_UNITS) if config.model.kind == "nose-gear" else config.model.states
    return ModelUnits(
        length=length,
        velocity=f"{length}/s",
        states={s: states[s] for s in order if s in states},
        damper_coefficient=cd,
        sweep_velocity=sweep_unit,
    )
