"""The equations of motion: matrices and nonlinear elements, Eq. (2)-(3) generalized.

Every solver in shimmy takes a :class:`ShimmyModel`, which is only data,

    M x' + (K0 + V K1) x + sum_j d_j f_j(c_j . x) = 0,

so a user's own state-space model works with every solver unchanged. The paper's gear is
the case of one element, the velocity-squared damper C_d d sgn(x_m) x_m^2. The paper's
example, a pivoted nose gear with a stretched-string tire, is built by
:func:`shimmy_cli.models.nose_gear.nose_gear_model` (Eq. 35-41).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shimmy_cli.errors import ModelError
from shimmy_cli.models.elements import Element

__all__ = ["ShimmyModel"]

# A mass matrix this ill-conditioned is singular for every practical purpose.
_MAX_CONDITION = 1e12


@dataclass(frozen=True, eq=False)
class ShimmyModel:
    """The matrices and elements of ``M x' + (K0 + V K1) x + sum_j d_j f_j(c_j . x) = 0``.

    Parameters
    ----------
    mass : (n, n) array
        M, invertible.
    stiffness : (n, n) array
        K0, the velocity-independent part of K (Eq. 3), without the elements.
    stiffness_velocity : (n, n) array
        K1, the part of K proportional to the taxi velocity V (Eq. 3).
    elements : tuple of Element
        The nonlinear elements, at least one.
    states : tuple of str
        State names, one per row.
    output_state : int
        Index of the state that headlines tables and scales eigenvectors.
    kind : str
        ``nose-gear`` or ``state-space``.
    swept_damper : int or None
        Index of the element whose coefficient is the sweep's C_d axis (the paper's damper),
        or None when the model has none.
    """

    mass: np.ndarray
    stiffness: np.ndarray
    stiffness_velocity: np.ndarray
    elements: tuple[Element, ...]
    states: tuple[str, ...]
    output_state: int
    kind: str = "state-space"
    swept_damper: int | None = None
    mass_inverse: np.ndarray = field(init=False, repr=False)
    linear_stiffness: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.states)
        for key in ("mass", "stiffness", "stiffness_velocity"):
            a = np.array(getattr(self, key), dtype=float)
            if a.shape != (n, n):
                raise ModelError(f"expected a {n} x {n} matrix, got shape {a.shape}", key=key)
            if not np.all(np.isfinite(a)):
                raise ModelError("entries must be finite numbers", key=key)
            a.setflags(write=False)
            object.__setattr__(self, key, a)
        object.__setattr__(self, "elements", tuple(self.elements))
        if not self.elements:
            raise ModelError(
                "the model has no nonlinear element, so nothing bounds a cycle; add a damper "
                "(damper_coefficient) or [[model.elements]]",
                key="elements",
            )
        names = [e.name for e in self.elements]
        for e in self.elements:
            if names.count(e.name) > 1:
                raise ModelError(f"two elements are named {e.name!r}", key="elements")
            for key in ("input", "output"):
                if getattr(e, key).shape != (n,):
                    raise ModelError(
                        f"expected {n} entries (one per state), got {getattr(e, key).size}",
                        key=f"elements.{e.name}.{key}",
                    )
        if not 0 <= self.output_state < n:
            raise ModelError(f"index {self.output_state} is not a state", key="output_state")
        if self.swept_damper is not None and not 0 <= self.swept_damper < len(self.elements):
            raise ModelError(f"no element {self.swept_damper}", key="swept_damper")
        # each equation scaled to its largest mass entry: multiplying an equation through
        # by a constant changes nothing, and had made an invertible M 'singular'
        rows = np.abs(self.mass).max(axis=1, keepdims=True)
        cond = np.linalg.cond(self.mass / np.where(rows > 0, rows, 1.0)) if rows.all() else np.inf
        if not np.isfinite(cond) or cond > _MAX_CONDITION:
            raise ModelError(
                f"the mass matrix M is singular (condition number {cond:.3g}); "
                "it must be invertible to write the equations as x' = A x",
                key="mass",
            )
        object.__setattr__(self, "mass_inverse", np.linalg.inv(self.mass))
        self.mass_inverse.setflags(write=False)
        k_lin = self.stiffness.copy()
        for e in self.elements:
            slope = e.slope_at_rest
            if slope:
                k_lin += slope * np.outer(e.output, e.input)
        k_lin.setflags(write=False)
        object.__setattr__(self, "linear_stiffness", k_lin)

    @classmethod
    def from_damper(
        cls,
        mass: np.ndarray,
        stiffness: np.ndarray,
        stiffness_velocity: np.ndarray,
        damper_vector: np.ndarray,
        damper_state: int,
        damper_coefficient: float,
        states: tuple[str, ...],
        output_state: int,
        kind: str = "state-space",
    ) -> ShimmyModel:
        """The paper's form, Eq. (2): ``M x' + (K0 + V K1) x + C_d d_hat sgn(x_m) x_m^2 = 0``,
        its damper the ``quadratic_damper`` element ``damper`` (and the C_d axis)."""
        n = len(states)
        if not 0 <= damper_state < n:
            raise ModelError(f"index {damper_state} is not a state", key="damper_state")
        cd = float(damper_coefficient)
        if not (np.isfinite(cd) and cd > 0):
            raise ModelError("C_d must be a finite number > 0", key="damper_coefficient")
        d = np.array(damper_vector, dtype=float).reshape(-1)
        if d.shape != (n,):
            raise ModelError(f"expected {n} entries, got {d.size}", key="damper_vector")
        if not np.any(d):
            raise ModelError(
                "the damper vector is all zeros: the damper acts nowhere", key="damper_vector"
            )
        damper = Element(
            "damper", "quadratic_damper", {"coefficient": cd}, np.eye(n)[damper_state], d
        )
        return cls(
            mass, stiffness, stiffness_velocity, (damper,), tuple(states), output_state, kind, 0
        )

    @property
    def n_states(self) -> int:
        return len(self.states)

    # ------------------------------------------------------------------ linearization
    def stiffness_at(self, velocity: float | np.ndarray) -> np.ndarray:
        """K(V) of the linearization at rest, K0 + V K1 + sum_j f_j'(0) d_j c_j^T (Eq. 3),
        shape ``V.shape + (n, n)``."""
        v = np.asarray(velocity, dtype=float)[..., None, None]
        return self.linear_stiffness + v * self.stiffness_velocity

    def state_matrix(self, velocity: float | np.ndarray) -> np.ndarray:
        """A(V) = -M^-1 K(V) of the linearization at rest: near x = 0, x' = A x."""
        return -self.mass_inverse @ self.stiffness_at(velocity)

    @property
    def large_amplitude_stiffness(self) -> np.ndarray:
        """K0 + sum_j N_j(inf) d_j c_j^T, each element at its describing gain for very large
        amplitudes where that is finite (else at its slope at rest): the linear system a
        large cycle sees (freeplay: the whole spring; friction and saturation: nothing)."""
        k = self.stiffness.copy()
        for e in self.elements:
            gain = e.large_amplitude_gain
            gain = e.slope_at_rest if gain is None else gain
            if gain:
                k += gain * np.outer(e.output, e.input)
        return k

    def large_amplitude_state_matrix(self, velocity: float | np.ndarray) -> np.ndarray | None:
        """-M^-1 (K(V) at large amplitude), or None where it is the linearization at rest."""
        k = self.large_amplitude_stiffness
        if np.array_equal(k, self.linear_stiffness):
            return None
        v = np.asarray(velocity, dtype=float)[..., None, None]
        return -self.mass_inverse @ (k + v * self.stiffness_velocity)

    @property
    def acts_at_rest(self) -> bool:
        """Whether an element has a slope at rest (saturation, friction; not the paper's
        damper or freeplay): only then does :meth:`state_matrix` differ from
        :meth:`raw_state_matrix` (else they are equal bit for bit)."""
        return not np.array_equal(self.linear_stiffness, self.stiffness)

    def raw_state_matrix(self, velocity: float | np.ndarray) -> np.ndarray:
        """-M^-1 (K0 + V K1), the linear part without the elements: the full equations are
        x' = this x - M^-1 sum_j d_j f_j(c_j . x)."""
        v = np.asarray(velocity, dtype=float)[..., None, None]
        return -self.mass_inverse @ (self.stiffness + v * self.stiffness_velocity)

    # ------------------------------------------------------------------ elements
    @property
    def element_inputs(self) -> np.ndarray:
        """C, (E, n): row j is c_j."""
        return np.stack([e.input for e in self.elements])

    @property
    def element_directions(self) -> np.ndarray:
        """B, (E, n): row j is -gain_j M^-1 d_j, so x' = A x + sum_j B_j unit_j(c_j . x)."""
        return np.stack([-e.gain * (self.mass_inverse @ e.output) for e in self.elements])

    def element_forces(self, x: np.ndarray) -> np.ndarray:
        """sum_j d_j f_j(c_j . x) for states ``x`` of shape (n, ...)."""
        x = np.asarray(x, dtype=float)
        total = np.zeros_like(x)
        for e in self.elements:
            s = np.tensordot(e.input, x, axes=(0, 0))
            total += np.multiply.outer(e.output, e.force(s))
        return total

    @property
    def phase_state(self) -> int:
        """The state whose zero crossings phase a cycle: the swept damper's input state if
        it is one state (the paper's x_m), else the first such element's, else the output."""
        order = ([self.swept_damper] if self.swept_damper is not None else []) + list(
            range(len(self.elements))
        )
        for j in order:
            c = self.elements[j].input
            nz = np.flatnonzero(c)
            if nz.size == 1:
                return int(nz[0])
        return self.output_state

    @property
    def only_swept_damper(self) -> bool:
        """Whether the swept damper is the one nonlinearity and homogeneous: then x(t) C_d / C_d'
        solves the equations with C_d' (amplitudes scale exactly as 1 / C_d)."""
        return (
            self.swept_damper is not None
            and len(self.elements) == 1
            and self.elements[0].degree == 2.0
        )

    # ------------------------------------------------------------------ the paper's damper
    @property
    def damper_state(self) -> int:
        """m of Eq. (2): :attr:`phase_state`."""
        return self.phase_state

    @property
    def damper_coefficient(self) -> float | None:
        """C_d: the swept damper's coefficient, None if the model has no swept damper."""
        if self.swept_damper is None:
            return None
        return self.elements[self.swept_damper].gain

    @property
    def damper_vector(self) -> np.ndarray:
        """d_hat = d / C_d of the swept damper (Eq. 2)."""
        if self.swept_damper is None:
            raise ModelError("the model has no swept damper", key="damper")
        return self.elements[self.swept_damper].output

    def with_damper_coefficient(self, damper_coefficient: float) -> ShimmyModel:
        """The same model with another C_d."""
        if self.swept_damper is None:
            raise ModelError("the model has no swept damper to give a C_d", key="damper")
        cd = float(damper_coefficient)
        if not (np.isfinite(cd) and cd > 0):
            raise ModelError(f"C_d must be finite and > 0, got {cd}", key="damper_coefficient")
        j = self.swept_damper
        e = self.elements[j]
        elements = list(self.elements)
        elements[j] = e.with_parameter(e.spec.gain or "coefficient", cd)
        return self.with_elements(tuple(elements))

    def with_elements(self, elements: tuple[Element, ...]) -> ShimmyModel:
        """The same matrices with other elements."""
        return ShimmyModel(
            self.mass, self.stiffness, self.stiffness_velocity, elements, self.states,
            self.output_state, self.kind, self.swept_damper,
        )  # fmt: skip

    def describe(self) -> dict:
        """The model as plain data (checkpoint keys, metadata)."""
        return {
            "kind": self.kind,
            "states": list(self.states),
            "output_state": self.states[self.output_state],
            "elements": [e.describe() for e in self.elements],
            "swept_damper": None
            if self.swept_damper is None
            else self.elements[self.swept_damper].name,
        }
