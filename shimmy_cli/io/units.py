"""Velocity units for configs and tables.

shimmy computes in whatever consistent units the model is written in; it never converts the
model. A config that names its length unit (``[units] length = "in"``) may give sweep
velocities in another unit (``unit = "kn"``); they are converted to model units (length per
second) once, when the grid is built, and the table carries both.

Factors are exact by definition: 1 in = 0.0254 m, 1 ft = 0.3048 m, 1 kn = 1852 m / 3600 s,
1 mph = 0.44704 m/s, 1 km/h = 1 / 3.6 m/s.
"""

from __future__ import annotations

__all__ = ["LENGTH_UNITS", "VELOCITY_UNITS", "velocity_column", "velocity_factor"]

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
