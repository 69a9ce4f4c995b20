"""The paper's example: a pivoted nose gear with a stretched-string tire, Eq. (35)-(41)."""

from __future__ import annotations

import numpy as np

from shimmy_cli.models.system import ShimmyModel

__all__ = ["NOSE_GEAR_STATES", "nose_gear_model"]

NOSE_GEAR_STATES = ("theta_dot", "theta", "y")


def nose_gear_model(
    inertia: float,
    pivot_damping: float,
    pivot_stiffness: float,
    tire_lateral_stiffness: float,
    relaxation_length: float,
    mechanical_trail: float,
    pneumatic_trail: float,
    contact_half_length: float,
    damper_coefficient: float,
) -> ShimmyModel:
    """The paper's pivoted nose gear, Eq. (35)-(41), states ``(theta_dot, theta, y)``.

    Parameters are I, C_t, k_t, k_y, lambda, L_m, L_n, h and C_d in any consistent
    units (the paper: inches, pounds, seconds, radians).

    Examples
    --------
    >>> m = nose_gear_model(189.0, 2268.0, 2.4741e6, 6861.4, 10.24, 3.0, 5.75, 6.72, 2268.0)
    >>> round(float(m.stiffness[0, 1]))  # k_1 = k_t + k_2
    2104195
    """
    lam, h, lm = relaxation_length, contact_half_length, mechanical_trail
    l_bar = mechanical_trail + pneumatic_trail  # Eq. (41)
    k2 = tire_lateral_stiffness * l_bar * (1 + h / lam) * (lm - h)  # Eq. (38)
    k3 = -tire_lateral_stiffness * l_bar * (1 + h / lam)  # Eq. (39)
    k1 = pivot_stiffness + k2  # Eq. (37), read k_1 = k_t + k_2
    k4 = -lm + lam + h  # Eq. (40)
    mass = [[inertia, pivot_damping, 0.0], [0.0, 0.0, lam], [0.0, 1.0, 0.0]]  # Eq. (35)
    stiffness = [[0.0, k1, k3], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]
    stiffness_velocity = [[0.0, 0.0, 0.0], [0.0, k4, 1.0], [0.0, 0.0, 0.0]]
    return ShimmyModel(
        np.array(mass),
        np.array(stiffness),
        np.array(stiffness_velocity),
        np.array([1.0, 0.0, 0.0]),
        damper_state=0,
        damper_coefficient=damper_coefficient,
        states=NOSE_GEAR_STATES,
        output_state=1,
        kind="nose-gear",
    )
