"""Model building: physical parameters become the matrices of Eq. (2)-(3).

Every solver in shimmy takes a :class:`ShimmyModel`, which is only the matrices

    M x' + (K0 + V K1) x + C_d d sgn(x_m) x_m^2 = 0,

so a user's own state-space model works with every solver unchanged. The paper's
example, a pivoted nose gear with a stretched-string tire, is built by
:func:`nose_gear_model` (Eq. 35-41).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from shimmy_cli.errors import ModelError

if TYPE_CHECKING:
    from shimmy_cli.config import NoseGearParameters, StateSpaceParameters

__all__ = ["NOSE_GEAR_STATES", "ShimmyModel", "build_model", "nose_gear_model"]

NOSE_GEAR_STATES = ("theta_dot", "theta", "y")

# A mass matrix this ill-conditioned is singular for every practical purpose.
_MAX_CONDITION = 1e12


@dataclass(frozen=True, eq=False)
class ShimmyModel:
    """The matrices of ``M x' + (K0 + V K1) x + C_d d_hat sgn(x_m) x_m^2 = 0``.

    Parameters
    ----------
    mass : (n, n) array
        M, invertible.
    stiffness : (n, n) array
        K0, the velocity-independent part of K (Eq. 3).
    stiffness_velocity : (n, n) array
        K1, the part of K proportional to the taxi velocity V (Eq. 3).
    damper_vector : (n,) array
        d_hat = d / C_d: where the damper force enters the equations.
    damper_state : int
        m, index of the state x_m whose square the damper force follows.
    damper_coefficient : float
        C_d > 0, so that Eq. (2)'s d is ``C_d * damper_vector``.
    states : tuple of str
        State names, one per row.
    output_state : int
        Index of the state that headlines tables and scales eigenvectors.
    """

    mass: np.ndarray
    stiffness: np.ndarray
    stiffness_velocity: np.ndarray
    damper_vector: np.ndarray
    damper_state: int
    damper_coefficient: float
    states: tuple[str, ...]
    output_state: int
    kind: str = "state-space"
    mass_inverse: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.states)
        arrays = {}
        for key in ("mass", "stiffness", "stiffness_velocity"):
            a = np.array(getattr(self, key), dtype=float)
            if a.shape != (n, n):
                raise ModelError(f"expected a {n} x {n} matrix, got shape {a.shape}", key=key)
            arrays[key] = a
        d = np.array(self.damper_vector, dtype=float).reshape(-1)
        if d.shape != (n,):
            raise ModelError(f"expected {n} entries, got {d.size}", key="damper_vector")
        arrays["damper_vector"] = d
        for key, a in arrays.items():
            if not np.all(np.isfinite(a)):
                raise ModelError("entries must be finite numbers", key=key)
            a.setflags(write=False)
            object.__setattr__(self, key, a)
        if not 0 <= self.damper_state < n:
            raise ModelError(f"index {self.damper_state} is not a state", key="damper_state")
        if not 0 <= self.output_state < n:
            raise ModelError(f"index {self.output_state} is not a state", key="output_state")
        if not (np.isfinite(self.damper_coefficient) and self.damper_coefficient > 0):
            raise ModelError("C_d must be a finite number > 0", key="damper_coefficient")
        if not np.any(d):
            raise ModelError(
                "the damper vector is all zeros: the damper acts nowhere", key="damper_vector"
            )
        cond = np.linalg.cond(arrays["mass"])
        if not np.isfinite(cond) or cond > _MAX_CONDITION:
            raise ModelError(
                f"the mass matrix M is singular (condition number {cond:.3g}); "
                "it must be invertible to write the equations as x' = A x",
                key="mass",
            )
        object.__setattr__(self, "mass_inverse", np.linalg.inv(arrays["mass"]))
        self.mass_inverse.setflags(write=False)

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def damper_force_vector(self) -> np.ndarray:
        """Eq. (2)'s d = C_d * d_hat."""
        return self.damper_coefficient * self.damper_vector

    def stiffness_at(self, velocity: float | np.ndarray) -> np.ndarray:
        """K(V) = K0 + V K1 (Eq. 3), shape ``V.shape + (n, n)``."""
        v = np.asarray(velocity, dtype=float)[..., None, None]
        return self.stiffness + v * self.stiffness_velocity

    def state_matrix(self, velocity: float | np.ndarray) -> np.ndarray:
        """A(V) = -M^-1 (K0 + V K1), so that the linear system is x' = A x."""
        return -self.mass_inverse @ self.stiffness_at(velocity)

    def with_damper_coefficient(self, damper_coefficient: float) -> ShimmyModel:
        """The same model with another C_d."""
        return ShimmyModel(
            self.mass,
            self.stiffness,
            self.stiffness_velocity,
            self.damper_vector,
            self.damper_state,
            damper_coefficient,
            self.states,
            self.output_state,
            self.kind,
        )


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
