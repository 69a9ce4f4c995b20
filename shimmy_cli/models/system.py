"""Model building: physical parameters become the matrices of Eq. (2)-(3).

Every solver in shimmy takes a :class:`ShimmyModel`, which is only the matrices

    M x' + (K0 + V K1) x + C_d d sgn(x_m) x_m^2 = 0,

so a user's own state-space model works with every solver unchanged. The paper's
example, a pivoted nose gear with a stretched-string tire, is built by
:func:`nose_gear_model` (Eq. 35-41).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shimmy_cli.errors import ModelError

__all__ = ["ShimmyModel"]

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
