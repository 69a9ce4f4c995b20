"""Nonlinear elements: the forces ``sum_j d_j f_j(c_j . x)`` of the generalized Eq. (2).

An element takes one scalar input ``s = c . x`` (a state, or a combination of states such as
a relative rate), passes it through an odd force law ``f`` and puts the force where the
output vector ``d`` says:

    M x' + (K0 + V K1) x + sum_j d_j f_j(c_j . x) = 0

Every law is odd, f(-s) = -f(s), so a cycle's first harmonic carries the method's first
order, and symmetric cycles x(t + T/2) = -x(t) exist. Each law is ``gain * unit(s)``: the
gain (C, k, F...) can be folded into the output vector, so a gain that scales the whole law
costs nothing in the kernels.

For every law the catalogue gives the force, its slope f'(s) (for the linearization at rest
and the variational equations of shooting) and the describing function N(S), the gain of
the first harmonic of f(S cos theta):

    N(S) = (1 / (pi S)) int_0^{2 pi} f(S cos theta) cos theta dtheta

in closed form where one is known, else by double-exponential quadrature
(:func:`describing_function_quadrature`).

>>> e = Element("damper", "quadratic_damper", {"coefficient": 2.0}, np.eye(3)[0], np.eye(3)[0])
>>> round(float(e.describing(np.array(1.5))), 12) == round(8 / (3 * np.pi) * 2.0 * 1.5, 12)
True
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from math import gamma as gamma_function
from math import pi, sqrt

import numpy as np

from shimmy_cli.errors import ModelError
from shimmy_cli.expressions import ExpressionError, Formula, functions_in

__all__ = [
    "LAWS",
    "Element",
    "Law",
    "describing_function_quadrature",
]

Array = np.ndarray
Params = Mapping[str, float]


@dataclass(frozen=True)
class Law:
    """A force law of the catalogue.

    Attributes
    ----------
    name : str
    parameters : tuple of str
        Its parameters, by the names configs use; ``optional`` ones may be left out.
    gain : str or None
        The parameter the whole law is proportional to (None: the expression law).
    unit : callable (s, params) -> f(s) / gain
    unit_slope : callable (s, params) -> f'(s) / gain
    unit_describing : callable (S, params) -> N(S) / gain, or None (quadrature)
    kinks : callable params -> |s| values where f' jumps (quadrature splits there)
    degree : callable params -> p if f is homogeneous of degree p, else None
    scale : callable params -> an amplitude of s at which the law changes character, or None
    limit : callable params -> N(S) / gain as S -> infinity where finite, else None
    """

    name: str
    parameters: tuple[str, ...]
    gain: str | None
    unit: Callable[[Array, Params], Array]
    unit_slope: Callable[[Array, Params], Array]
    unit_describing: Callable[[Array, Params], Array] | None
    kinks: Callable[[Params], tuple[float, ...]] = lambda p: ()
    degree: Callable[[Params], float | None] = lambda p: None
    scale: Callable[[Params], float | None] = lambda p: None
    limit: Callable[[Params], float | None] = lambda p: None
    optional: tuple[str, ...] = ()
    description: str = ""


# (4 / pi) int_0^{pi/2} cos^(p+1) = (2 / sqrt(pi)) Gamma((p + 2) / 2) / Gamma((p + 3) / 2)
def _power_factor(p: float) -> float:
    return 2.0 / sqrt(pi) * gamma_function((p + 2) / 2) / gamma_function((p + 3) / 2)


def _beyond(a: Array, kink: float, q: Params) -> Array:
    """Whether |s| = ``a`` lies beyond the law's kink: by ``a`` itself, or held on one side
    by ``q["region"]`` (1 within, 2 beyond), as an integration step across a kink needs on
    each of its two parts (the law's smooth extension there)."""
    region = q.get("region", 0)
    return a > kink if not region else np.full(np.shape(a), region == 2)


def _power_unit(s: Array, q: Params) -> Array:
    p, r = q["exponent"], q.get("regularization")
    a = np.abs(s)
    # below s_reg the law is linear, matching at s_reg (a sub-linear law's slope at 0)
    if np.any(r):
        with np.errstate(divide="ignore", invalid="ignore"):
            linear = (r > 0) & ~_beyond(a, r, q)  # r may differ point by point
            return np.where(linear, s * r ** (p - 1), np.sign(s) * a**p)
    return np.sign(s) * a**p


def _power_slope(s: Array, q: Params) -> Array:
    p, r = q["exponent"], q.get("regularization")
    a = np.abs(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(p == 1, 1.0, p * a ** (p - 1))  # p may differ point by point
    if np.any(r):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where((r > 0) & ~_beyond(a, r, q), r ** (p - 1), slope)
    return slope


def _power_describing(big_s: Array, q: Params) -> Array | None:
    p = q["exponent"]
    return _power_factor(p) * np.abs(big_s) ** (p - 1)


def _freeplay_unit(s: Array, q: Params) -> Array:
    gap = q["gap"]
    return np.where(_beyond(np.abs(s), gap, q), s - gap * np.sign(s), 0.0)


def _freeplay_describing(big_s: Array, q: Params) -> Array:
    # the dead zone's describing function: 1 - (2/pi) (asin(r) + r sqrt(1 - r^2)), r = gap / S
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.clip(q["gap"] / np.abs(big_s), 0.0, 1.0)
    return 1.0 - (2.0 / pi) * (np.arcsin(r) + r * np.sqrt(1.0 - r * r))


def _tanh_slope(x: Array) -> Array:
    t = np.tanh(x)
    return 1.0 - t * t


LAWS: dict[str, Law] = {
    law.name: law
    for law in (
        Law(
            "quadratic_damper",
            ("coefficient",),
            "coefficient",
            lambda s, q: s * np.abs(s),
            lambda s, q: 2.0 * np.abs(s),
            lambda S, q: (8.0 / (3.0 * pi)) * np.abs(S),
            degree=lambda q: 2.0,
            description="C sgn(s) s^2, the paper's velocity-squared damper",
        ),
        Law(
            "power_damper",
            ("coefficient", "exponent", "regularization"),
            "coefficient",
            _power_unit,
            _power_slope,
            lambda S, q: None if q.get("regularization") else _power_describing(S, q),
            kinks=lambda q: (q["regularization"],) if q.get("regularization") else (),
            degree=lambda q: None if q.get("regularization") else q["exponent"],
            scale=lambda q: q.get("regularization"),
            limit=lambda q: (
                {True: 0.0, False: None}[q["exponent"] < 1] if q["exponent"] != 1 else 1.0
            ),
            optional=("regularization",),
            description="C sgn(s) |s|^p; p = 1 linear, 2 quadratic, 1.5 orifice-like",
        ),
        Law(
            "coulomb",
            ("force", "regularization"),
            "force",
            lambda s, q: np.tanh(s / q["regularization"]),
            lambda s, q: _tanh_slope(s / q["regularization"]) / q["regularization"],
            None,
            scale=lambda q: q["regularization"],
            limit=lambda q: 0.0,
            description="F sgn(s), regularized as F tanh(s / s_reg)",
        ),
        Law(
            "freeplay",
            ("stiffness", "gap"),
            "stiffness",
            _freeplay_unit,
            # without a gap the law is the plain spring, slope k at rest too
            lambda s, q: (_beyond(np.abs(s), q["gap"], q) | (q["gap"] == 0)).astype(float),
            _freeplay_describing,
            kinks=lambda q: (q["gap"],) if q["gap"] > 0 else (),
            degree=lambda q: 1.0 if q["gap"] == 0 else None,
            scale=lambda q: q["gap"] or None,
            limit=lambda q: 1.0,
            description="k (s - delta sgn(s)) outside a dead band |s| <= delta, 0 inside",
        ),
        Law(
            "cubic",
            ("coefficient",),
            "coefficient",
            lambda s, q: s * s * s,
            lambda s, q: 3.0 * s * s,
            lambda S, q: 0.75 * S * S,
            degree=lambda q: 3.0,
            description="k3 s^3, hardening (k3 > 0) or softening (k3 < 0)",
        ),
        Law(
            "saturation",
            ("force", "stiffness"),
            "force",
            lambda s, q: np.tanh(q["stiffness"] * s / q["force"]),
            lambda s, q: _tanh_slope(q["stiffness"] * s / q["force"]) * q["stiffness"] / q["force"],
            None,
            scale=lambda q: q["force"] / q["stiffness"],
            limit=lambda q: 0.0,
            description="F_max tanh(k s / F_max): slope k at rest, saturating at F_max",
        ),
        Law(
            "expression",
            ("expression",),
            None,
            lambda s, q: q["formula"](s),
            lambda s, q: q["formula"].derivative(s),
            None,
            description="any odd law of s written as an arithmetic expression",
        ),
    )
}


# Double-exponential (tanh-sinh) nodes on [-1, 1]: spectrally accurate for analytic
# integrands, and for the algebraic end-point singularities of |s|^p laws.
def _tanh_sinh(step: float = 1.0 / 24.0, reach: float = 3.2) -> tuple[Array, Array]:
    t = np.arange(-reach, reach + step / 2, step)
    u = 0.5 * pi * np.sinh(t)
    x = np.tanh(u)
    w = step * 0.5 * pi * np.cosh(t) / np.cosh(u) ** 2
    return x, w


_NODES, _WEIGHTS = _tanh_sinh()
#: s / S where the quadrature splits its interval, besides the kinks.
_DECADES = (1e-1, 1e-2, 1e-3, 1e-4)


#: Where an expression law is read toward s = 0 for a jump: 1e-2, 1e-4, ..., 1e-300.
_TOWARD_REST = 10.0 ** -np.arange(2.0, 301.0, 2.0)


def _jump_at_rest(force: Callable[[Array], Array], slope: float) -> float | None:
    """f(0+) of a law that jumps at s = 0, else None: |f(s)| stops shrinking as s -> 0 (on
    _TOWARD_REST) at a value neither rounding (1e-6 of the law's largest there) nor its
    slope at rest explains. Read at every scale, as 200*sign(s**3) is 0 only once s**3
    underflows, and sign(exp(s) - 1) once exp(s) - 1 rounds to 0."""
    with np.errstate(all="ignore"):
        values = np.asarray(force(_TOWARD_REST), dtype=float)
    f = np.abs(values)
    finite = f[np.isfinite(f)]
    if finite.size == 0:
        return None
    floor = 1e-6 * finite.max()
    held = (f[1:] >= 0.5 * f[:-1]) & (f[1:] >= floor) & (f[1:] > 0) & np.isfinite(f[1:])
    held &= f[1:] > 1e3 * _TOWARD_REST[1:] * abs(slope)
    at = np.flatnonzero(held)
    return None if at.size == 0 else float(values[at[-1] + 1])


def describing_function_quadrature(
    force: Callable[[Array], Array], amplitude: Array, kinks: tuple[float, ...] = ()
) -> Array:
    """N(S) of an odd law by quadrature: ``(4 / (pi S)) int_0^{pi/2} f(S cos theta) cos theta``.

    The interval is split where ``S cos theta`` meets a kink of the law, so each piece is
    smooth, and where s / S passes 1e-1 ... 1e-4, so that a law acting only at small s stays
    resolved at large S; each piece is integrated by the tanh-sinh rule (about 150 points).

    Parameters
    ----------
    force : callable
        f(s), vectorized.
    amplitude : array
        S > 0, any shape.
    kinks : tuple of float
        Values of |s| where f' jumps.
    """
    big_s = np.asarray(amplitude, dtype=float)
    flat = np.abs(big_s.reshape(-1))
    # breakpoints in theta: 0, arccos(kink / S) for each kink below S, and where s / S falls
    # through each decade (a law that acts only at small s is then resolved at large S), pi/2
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = [np.clip(k / flat, 0.0, 1.0) for k in kinks]
    ratios += [np.full_like(flat, r) for r in _DECADES]
    ratios = np.sort(np.stack(ratios), axis=0)[::-1] if ratios else np.zeros((0, flat.size))
    cuts = [np.zeros_like(flat), *np.arccos(ratios), np.full_like(flat, 0.5 * pi)]
    total = np.zeros_like(flat)
    for lo, hi in itertools.pairwise(cuts):
        half = 0.5 * (hi - lo)
        theta = (lo + half)[:, None] + half[:, None] * _NODES[None, :]
        c = np.cos(theta)
        with np.errstate(all="ignore"):
            values = force(flat[:, None] * c) * c
        total += half * np.nansum(values * _WEIGHTS[None, :], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = 4.0 / (pi * flat) * total
    return n.reshape(big_s.shape)


@dataclass(frozen=True, eq=False)
class Element:
    """One nonlinear element: force ``d f(c . x)``.

    Parameters
    ----------
    name : str
        Unique in its model; studies address its parameters as ``name.parameter``.
    law : str
        A key of :data:`LAWS`.
    parameters : mapping
        The law's parameters by name (``expression`` is a string).
    input : (n,) array
        c, the row that makes the element's input s = c . x from the state.
    output : (n,) array
        d, where the force enters the equations (a column of Eq. 2).
    constants : mapping, optional
        Named values an expression law may use (a state-space model's ``[model.parameters]``).
    """

    name: str
    law: str
    parameters: Mapping[str, float | str]
    input: np.ndarray
    output: np.ndarray
    constants: Mapping[str, float] = field(default_factory=dict)
    _values: dict = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise ModelError(f"{self.law!r} is not a force law", key=f"elements.{self.name}.law")
        law = LAWS[self.law]
        values: dict = {k: v for k, v in self.parameters.items() if v is not None}
        missing = [k for k in law.parameters if k not in values and k not in law.optional]
        if missing:
            raise ModelError(
                f"law {self.law!r} needs {', '.join(missing)}", key=f"elements.{self.name}"
            )
        if self.law == "expression":
            try:
                values["formula"] = Formula(str(values["expression"]), "s", self.constants)
            except ExpressionError as exc:
                raise ModelError(str(exc), key=f"elements.{self.name}.expression") from None
        for key in ("input", "output"):
            a = np.array(getattr(self, key), dtype=float).reshape(-1)
            if not np.all(np.isfinite(a)) or not np.any(a):
                raise ModelError(
                    "expected finite numbers, not all zero", key=f"elements.{self.name}.{key}"
                )
            a.setflags(write=False)
            object.__setattr__(self, key, a)
        object.__setattr__(self, "_values", values)
        if self.law == "expression":
            self._check_odd()
        slope = self.slope_at_rest
        if not np.isfinite(slope):
            raise ModelError(
                "the law's slope at s = 0 is not finite, so rest has no linearization"
                + ("; give a regularization" if self.law == "power_damper" else ""),
                key=f"elements.{self.name}",
            )
        if self.law == "expression":
            # a jump at 0 (200*sign(s)) has slope 0 on both sides, and rest no linearization
            step = _jump_at_rest(self.force, slope)
            if step is not None:
                raise ModelError(
                    f"the law jumps at s = 0 (f(0+) = {step:.6g}), so rest has no "
                    'linearization; regularize it (F*tanh(s/s_reg), or law = "coulomb" '
                    "with a regularization)",
                    key=f"elements.{self.name}.expression",
                )

    # ------------------------------------------------------------------ the law
    @property
    def spec(self) -> Law:
        return LAWS[self.law]

    @property
    def values(self) -> dict:
        """The law's parameters (numbers; an expression law also holds its ``formula``)."""
        return self._values

    @property
    def gain(self) -> float:
        """The factor the law is proportional to (1 for an expression law)."""
        g = self.spec.gain
        return 1.0 if g is None else float(self._values[g])

    def unit_force(self, s: Array) -> Array:
        """f(s) / gain."""
        return self.spec.unit(np.asarray(s, dtype=float), self._values)

    def unit_slope(self, s: Array) -> Array:
        """f'(s) / gain."""
        return self.spec.unit_slope(np.asarray(s, dtype=float), self._values)

    def force(self, s: Array) -> Array:
        """f(s)."""
        return self.gain * self.unit_force(s)

    def slope(self, s: Array) -> Array:
        """f'(s)."""
        return self.gain * self.unit_slope(s)

    @property
    def slope_at_rest(self) -> float:
        """f'(0): the element's part of the linearization at x = 0."""
        with np.errstate(all="ignore"):
            return float(self.slope(np.zeros(1))[0])

    def describing(self, amplitude: Array) -> Array:
        """N(S): the first harmonic of f(S cos theta) is N(S) S cos theta (S > 0)."""
        big_s = np.asarray(amplitude, dtype=float)
        closed = self.spec.unit_describing
        unit = closed(big_s, self._values) if closed is not None else None
        if unit is None:
            unit = describing_function_quadrature(self.unit_force, big_s, self.kinks)
        return self.gain * unit

    @property
    def kinks(self) -> tuple[float, ...]:
        """|s| where the law's slope jumps (the quadrature splits there); for an expression
        law, found by :func:`expression_kinks`."""
        if self.law == "expression":
            return expression_kinks(
                str(self._values["expression"]), tuple(sorted(self.constants.items()))
            )
        return tuple(self.spec.kinks(self._values))

    @property
    def degree(self) -> float | None:
        """p if f is homogeneous of degree p (f(a s) = a^p f(s)), else None."""
        return self.spec.degree(self._values)

    @property
    def characteristic_amplitude(self) -> float:
        """An input amplitude where the law changes character (its scale or kink), else 1."""
        ref = self.scale or max(self.kinks, default=0.0)
        return float(ref) if ref and np.isfinite(ref) and ref > 0 else 1.0

    @functools.cached_property  # an expression's takes three quadratures
    def large_amplitude_gain(self) -> float | None:
        """lim N(S) as S -> infinity, where finite (freeplay: k; Coulomb, saturation: 0); for
        an expression law, N at 1e12 times its characteristic amplitude where N at 1e8, 1e10
        and 1e12 times it settles (a freeplay written with abs: its spring, which the time
        domain's step must resolve), else None."""
        limit = self.spec.limit(self._values)
        if limit is None and self.law == "expression":
            with np.errstate(all="ignore"):
                far = self.characteristic_amplitude * np.array([1e8, 1e10, 1e12])
                n1, n2, n3 = self.describing(far)
            if not np.all(np.isfinite([n1, n2, n3])):
                return None
            biggest = max(abs(n1), abs(n2), abs(n3))
            if abs(n3 - n2) <= 1e-12 * biggest or abs(n3 - n2) < 0.5 * abs(n2 - n1):
                return float(n3)
            return None
        return None if limit is None else self.gain * limit

    @property
    def scale(self) -> float | None:
        """An amplitude of s where the law changes character (a gap, s_reg, F / k)."""
        return self.spec.scale(self._values)

    def with_parameter(self, name: str, value: float) -> Element:
        """The same element with one parameter replaced."""
        return Element(
            self.name, self.law, {**self.parameters, name: value}, self.input, self.output,
            self.constants,
        )  # fmt: skip

    def describe(self) -> dict:
        """The element as plain data (for metadata, checkpoint keys and reports)."""
        return {
            "name": self.name,
            "law": self.law,
            "parameters": {k: v for k, v in self.parameters.items() if v is not None},
            "input": self.input.tolist(),
            "output": self.output.tolist(),
        }

    def _check_odd(self) -> None:
        s = np.geomspace(1e-6, 1e6, 61)
        f_pos, f_neg = self.force(s), self.force(-s)
        both = np.isfinite(f_pos) & np.isfinite(f_neg)
        key = f"elements.{self.name}.expression"
        text = str(self._values["expression"])
        shown = repr(text) if len(text) <= 60 else repr(text[:57] + "...")
        if not both[:31].any():
            raise ModelError(f"{shown} is not finite for |s| <= 1", key=key)
        if not (np.any(f_pos) or np.any(f_neg)):  # as a cubic of coefficient 0 is refused
            raise ModelError(f"{shown} is 0 for every s: no element; leave it out", key=key)
        with np.errstate(all="ignore"):
            scale = np.maximum(np.abs(f_pos), np.abs(f_neg))
            bad = both & (np.abs(f_pos + f_neg) > 1e-9 * scale + 1e-300)
        if bad.any():
            k = np.argmax(bad)
            at, pos, neg = float(s[k]), float(f_pos[k]), float(f_neg[k])
            raise ModelError(  # the sum too: six digits of each can look the same
                f"{shown} is not an odd law: f({at:.3g}) = {pos:.6g} but f({-at:.3g}) = "
                f"{neg:.6g} (their sum is {pos + neg:.3g}, not 0); every law must satisfy "
                "f(-s) = -f(s) (write it with s * abs(s), sign(s), odd powers...)",
                key=key,
            )
        zero = self.force(np.zeros(1))[0]
        if not zero == 0.0:
            raise ModelError(f"{shown} gives f(0) = {zero:.6g}; an odd law has f(0) = 0", key=key)


#: Where an expression's slope is sampled for jumps: 24 points a decade over s in
#: [1e-12, 1e12]; a jump is judged against the slope within a decade of it.
_JUMP_GRID = np.geomspace(1e-12, 1e12, 577)
_JUMP_WINDOW = 24


@functools.lru_cache(maxsize=256)
def expression_kinks(text: str, constants: tuple[tuple[str, float], ...] = ()) -> tuple[float, ...]:
    """|s| > 0 where an expression law's slope jumps: where, between neighbours of a grid
    10 % apart, f' changes by more than half its size there and more than 1e-3 of its
    largest size within a decade, refined by bisection (k (s - (|s + g| - |s - g|) / 2)
    gives g, beside s |s| or not; s |s| alone, 10 % a step, gives none). An odd law's slope
    is even, so s = 0 is never one. Only laws that use abs are scanned."""
    if "abs" not in functions_in(text):
        return ()
    slope = Formula(text, "s", dict(constants)).derivative
    with np.errstate(all="ignore"):
        d = np.abs(slope(_JUMP_GRID))
    d = np.where(np.isfinite(d), d, np.nan)
    step = np.abs(np.diff(d))
    local = np.fmax(d[1:], d[:-1])
    padded = np.pad(np.nan_to_num(d), _JUMP_WINDOW)
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * _JUMP_WINDOW + 1)
    near = windows.max(axis=-1)[:-1]  # the largest slope within a decade of each step
    kinks = []
    for i in np.flatnonzero((step > 0.5 * local) & (step > 1e-3 * near)):
        lo, hi = float(_JUMP_GRID[i]), float(_JUMP_GRID[i + 1])
        with np.errstate(all="ignore"):
            d_lo, d_hi = float(slope(np.array([lo]))[0]), float(slope(np.array([hi]))[0])
            for _ in range(60):  # the jump stays in the half whose ends differ more
                mid = 0.5 * (lo + hi)
                d_mid = float(slope(np.array([mid]))[0])
                if abs(d_mid - d_lo) >= abs(d_hi - d_mid):
                    hi, d_hi = mid, d_mid
                else:
                    lo, d_lo = mid, d_mid
        kinks.append(0.5 * (lo + hi))
    return tuple(kinks)
