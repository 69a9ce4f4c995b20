"""The paper's example: a pivoted nose gear with a stretched-string tire, Eq. (35)-(41)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from shimmy_cli.models.elements import Element
from shimmy_cli.models.system import ShimmyModel

__all__ = ["NOSE_GEAR_STATES", "TORQUE_EQUATION", "nose_gear_model"]

NOSE_GEAR_STATES = ("theta_dot", "theta", "y")
#: d of an element acting as a torque about the pivot: the first equation of Eq. (35).
TORQUE_EQUATION = (1.0, 0.0, 0.0)


def nose_gear_model(
    inertia: float,
    pivot_damping: float,
    pivot_stiffness: float,
    tire_lateral_stiffness: float,
    relaxation_length: float,
    mechanical_trail: float,
    pneumatic_trail: float,
    contact_half_length: float,
    damper_coefficient: float | None,
    pivot_freeplay: float | None = None,
    swivel_friction: Mapping[str, float] | None = None,
    elements: Sequence[Element] = (),
) -> ShimmyModel:
    """The paper's pivoted nose gear, Eq. (35)-(41), states ``(theta_dot, theta, y)``.

    Parameters are I, C_t, k_t, k_y, lambda, L_m, L_n, h and C_d in any consistent
    units (the paper: inches, pounds, seconds, radians); C_d may be None for a gear without
    the velocity-squared damper.

    pivot_freeplay : float, optional
        A dead band of +/- this angle (rad) in the pivot spring: k_t then leaves K0 and acts
        as a ``freeplay`` element on theta, outside the band only.
    swivel_friction : mapping, optional
        ``{"force": F, "regularization": s_reg}``: a Coulomb torque F sgn(theta_dot),
        regularized as F tanh(theta_dot / s_reg).
    elements : sequence of Element
        Further elements.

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
    spring_in_k0 = pivot_freeplay is None
    k1 = (pivot_stiffness if spring_in_k0 else 0.0) + k2  # Eq. (37), read k_1 = k_t + k_2
    k4 = -lm + lam + h  # Eq. (40)
    mass = [[inertia, pivot_damping, 0.0], [0.0, 0.0, lam], [0.0, 1.0, 0.0]]  # Eq. (35)
    stiffness = [[0.0, k1, k3], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]
    stiffness_velocity = [[0.0, 0.0, 0.0], [0.0, k4, 1.0], [0.0, 0.0, 0.0]]
    eye, torque = np.eye(3), np.array(TORQUE_EQUATION)
    built = []
    if damper_coefficient is not None:
        built.append(
            Element(
                "damper", "quadratic_damper", {"coefficient": damper_coefficient}, eye[0], torque
            )
        )
    if pivot_freeplay is not None:
        built.append(
            Element(
                "pivot_freeplay", "freeplay",
                {"stiffness": pivot_stiffness, "gap": pivot_freeplay}, eye[1], torque,
            )
        )  # fmt: skip
    if swivel_friction is not None:
        built.append(Element("swivel_friction", "coulomb", dict(swivel_friction), eye[0], torque))
    built += list(elements)
    return ShimmyModel(
        np.array(mass),
        np.array(stiffness),
        np.array(stiffness_velocity),
        tuple(built),
        states=NOSE_GEAR_STATES,
        output_state=1,
        kind="nose-gear",
        swept_damper=0 if damper_coefficient is not None else None,
    )
