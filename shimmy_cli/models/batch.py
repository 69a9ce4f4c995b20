"""The elements of many points at once, as arrays: what the batched kernels integrate.

A batch of points (velocities, C_d values, parameter combinations) shares the elements'
laws and input rows; each point has its own force directions B_j = -gain_j M^-1 d_j and
law parameters, so that the full equations of every point read

    x' = A x + sum_j B_j unit_j(c_j . x; parameters_j)

with A the matrix without the elements. The batch pickles (it holds no compiled formulas),
so it can travel to a process pool or a Dask worker.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from shimmy_cli.expressions import functions_in
from shimmy_cli.models.elements import LAWS, expression_kinks
from shimmy_cli.models.system import ShimmyModel

__all__ = ["ElementBatch"]


@functools.lru_cache(maxsize=256)
def _expression_kinked(text: str, constants: tuple[tuple[str, float], ...]) -> bool:
    """Whether an expression law's value or slope jumps: it uses sign, or its slope jumps
    somewhere (:func:`~shimmy_cli.models.elements.expression_kinks`)."""
    return "sign" in functions_in(text) or bool(expression_kinks(text, constants))


@dataclass
class ElementBatch:
    """Elements of P points.

    Attributes
    ----------
    inputs : (E, n) array
        c_j, shared by every point.
    directions : (P, E, n) array
        B_j = -gain_j M^-1 d_j of every point.
    laws : tuple of str
        The law of each element.
    parameters : tuple of dict
        Per element, each numeric law parameter as a (P,) array.
    expressions : tuple
        Per element, ``(text, constants)`` for an expression law, else None; the same for
        every point of a batch.
    degrees : tuple
        Per element, the homogeneity degree (None if not homogeneous).
    """

    inputs: np.ndarray
    directions: np.ndarray
    laws: tuple[str, ...]
    parameters: tuple[dict[str, np.ndarray], ...]
    expressions: tuple[tuple[str, dict] | None, ...]
    degrees: tuple[float | None, ...]
    _formulas: list = field(default_factory=list, repr=False, compare=False)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_formulas"] = []  # compiled closures do not pickle; rebuilt where used
        return state

    @property
    def size(self) -> int:
        return self.directions.shape[0]

    @property
    def count(self) -> int:
        return self.inputs.shape[0]

    @property
    def steep(self) -> bool:
        """Whether a law's slope spikes (a regularized Coulomb friction: F / s_reg at s = 0)."""
        return "coulomb" in self.laws

    @property
    def kinked(self) -> bool:
        """Whether a law's slope jumps somewhere (freeplay with a gap, a regularized power, an
        expression with abs or sign: written so, freeplay had been integrated as smooth)."""
        for law, q, expr in zip(self.laws, self.parameters, self.expressions, strict=True):
            if law == "freeplay" and np.any(q["gap"] > 0):
                return True
            if law == "power_damper" and "regularization" in q:
                return True
            if expr is not None and _expression_kinked(expr[0], tuple(sorted(expr[1].items()))):
                return True
        return False

    @classmethod
    def from_model(
        cls, model: ShimmyModel, points: int, damper_coefficient: np.ndarray | None = None
    ) -> ElementBatch:
        """The model's elements at ``points`` points; ``damper_coefficient`` (P,) gives the
        swept damper another C_d at each point."""
        base = model.element_directions  # (E, n)
        directions = np.repeat(base[None], points, axis=0)
        parameters = []
        for e in model.elements:
            values = {
                k: np.full(points, float(v))
                for k, v in e.values.items()
                if k not in ("formula", "expression")
            }
            parameters.append(values)
        if damper_coefficient is not None and model.swept_damper is not None:
            j = model.swept_damper
            cd = np.broadcast_to(np.asarray(damper_coefficient, dtype=float), (points,))
            unit = model.mass_inverse @ model.elements[j].output
            directions[:, j] = -cd[:, None] * unit[None, :]  # -C_d M^-1 d_hat, Eq. (2)
            gain = model.elements[j].spec.gain
            if gain is not None:
                parameters[j][gain] = cd.copy()
        expressions = tuple(
            (str(e.values["expression"]), dict(e.constants)) if e.law == "expression" else None
            for e in model.elements
        )
        return cls(
            model.element_inputs, directions, tuple(e.law for e in model.elements),
            tuple(parameters), expressions, tuple(e.degree for e in model.elements),
        )  # fmt: skip

    @classmethod
    def concatenate(cls, parts: Sequence[ElementBatch]) -> ElementBatch:
        """One batch of the points of several (same laws, inputs and expressions)."""
        first = parts[0]
        return cls(
            first.inputs,
            np.concatenate([p.directions for p in parts]),
            first.laws,
            tuple(
                {
                    k: np.concatenate([p.parameters[j][k] for p in parts])
                    for k in first.parameters[j]
                }
                for j in range(first.count)
            ),
            first.expressions,
            first.degrees,
        )

    def signature(self) -> tuple:
        """What points must share to be integrated together: laws, inputs, expressions."""
        return (self.laws, self.inputs.tobytes(), repr(self.expressions))

    def take(self, index: np.ndarray) -> ElementBatch:
        """The points at ``index``."""
        return ElementBatch(
            self.inputs,
            self.directions[index],
            self.laws,
            tuple({k: v[index] for k, v in p.items()} for p in self.parameters),
            self.expressions,
            self.degrees,
        )

    def unit_laws(self) -> list:
        """Per element, ``(unit, unit_slope)``: functions of (s, parameters) -> arrays, with
        an expression law's formula filled in."""
        if not self._formulas:
            from shimmy_cli.expressions import Formula

            for expr in self.expressions:
                self._formulas.append(None if expr is None else Formula(expr[0], "s", expr[1]))
        out = []
        for law, formula in zip(self.laws, self._formulas, strict=True):
            spec = LAWS[law]
            if formula is None:
                out.append((spec.unit, spec.unit_slope))
            else:
                out.append((lambda s, q, f=formula: f(s), lambda s, q, f=formula: f.derivative(s)))
        return out

    def reference_amplitude(self, state_norm: np.ndarray) -> np.ndarray:
        """Per point, the input amplitude at which the elements' forces match the linear
        forces |A| (``state_norm``): (|A| / |B|)^(1 / (p - 1)) for a homogeneous law of
        degree p > 1, the law's own scale otherwise; the largest over the elements."""
        ref = np.zeros(self.size)
        for j, law in enumerate(self.laws):
            p = self.degrees[j]
            b = np.linalg.norm(self.directions[:, j], axis=1)
            if p is not None and p > 1:
                with np.errstate(divide="ignore"):
                    ref = np.maximum(ref, (state_norm / b) ** (1.0 / (p - 1)))
            else:
                q = self.parameters[j]
                if law == "saturation":
                    ref = np.maximum(ref, q["force"] / q["stiffness"])
                elif law in ("coulomb", "power_damper") and "regularization" in q:
                    ref = np.maximum(ref, q["regularization"])
                elif law == "freeplay":
                    ref = np.maximum(ref, q["gap"])
        return ref
