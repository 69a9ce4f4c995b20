"""Symmetric periodic orbits and their Floquet multipliers, independently of shimmy's solvers.

A reference for ``tests/test_special_points.py``: the model is read from the config text
itself (``tomllib``; a nose gear from Eq. (35)-(41) as ``tests/conftest.py`` builds it), the
force laws are written out here piece by piece, and orbits are found by Newton's method on
the half-period shooting residual ``x(T/2; x0, V) + x0 = 0`` with the variational equations
(the monodromy matrix Phi = dx(T/2)/dx0 and dx(T/2)/dV) integrated by scipy's DOP853
alongside.

The laws with a kink (the square-law damper's slope at s = 0, freeplay at s = +-gap, a power
law at 0) are integrated kink by kink: every kink of every element is a terminal event, and
between events each law is the one smooth piece of its region, so DOP853 keeps its order on
every segment. The vector field is continuous across a kink (every supported law is), so the
variational solution passes through an event unchanged (the saltation matrix is I).

The half-period multipliers kappa are the eigenvalues of -Phi (one of them the trivial +1);
the full-period Floquet multipliers are kappa^2.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, minimize_scalar

RTOL = 1e-11
NEWTON_TOL = 1e-11  # |G| relative to max |x0|


# --------------------------------------------------------------------------- force laws


def _pieces(law: str, p: dict) -> tuple[tuple[float, ...], list]:
    """The kinks of a law (ascending) and one smooth (f, f') per region between them."""
    if law == "quadratic_damper":
        c = p["coefficient"]
        return (0.0,), [
            (lambda s: -c * s * s, lambda s: -2 * c * s),
            (lambda s: c * s * s, lambda s: 2 * c * s),
        ]
    if law == "power_damper":
        c, q = p["coefficient"], p["exponent"]
        if p.get("regularization"):
            raise NotImplementedError("a regularized power law")
        return (0.0,), [
            (lambda s: -c * (-s) ** q, lambda s: c * q * (-s) ** (q - 1)),
            (lambda s: c * s**q, lambda s: c * q * s ** (q - 1)),
        ]
    if law == "freeplay":
        k, g = p["stiffness"], p["gap"]
        return (-g, g), [
            (lambda s: k * (s + g), lambda s: k + 0 * s),
            (lambda s: 0 * s, lambda s: 0 * s),
            (lambda s: k * (s - g), lambda s: k + 0 * s),
        ]
    if law == "cubic":
        c = p["coefficient"]
        return (), [(lambda s: c * s**3, lambda s: 3 * c * s * s)]
    if law == "saturation":
        f, k = p["force"], p["stiffness"]
        return (), [(lambda s: f * math.tanh(k * s / f), lambda s: k / math.cosh(k * s / f) ** 2)]
    raise NotImplementedError(law)


@dataclass
class Law:
    """One element: s = c . x, force d f(s) in the equations M x' + ... + d f(s) = 0."""

    c: np.ndarray
    d: np.ndarray
    kinks: tuple[float, ...]
    pieces: list

    def region(self, s: float, rate: float) -> int:
        """The region of s; on a kink, the one the motion enters (by the sign of s')."""
        r = sum(1 for k in self.kinks if s > k)
        for i, k in enumerate(self.kinks):
            if abs(s - k) <= 1e-13 * max(1.0, abs(k)):
                r = i + 1 if rate > 0 else i
        return r


class Reference:
    """x' = A0 x + V A1 x - M^-1 sum_j d_j f_j(c_j . x), orbits by DOP853 shooting."""

    def __init__(self, mass, k0, k1, laws: list[Law], phase: int) -> None:
        minv = np.linalg.inv(np.asarray(mass, dtype=float))
        self.a0 = -minv @ np.asarray(k0, dtype=float)
        self.a1 = -minv @ np.asarray(k1, dtype=float)
        self.laws = laws
        self.b = [minv @ law.d for law in laws]
        self.n = self.a0.shape[0]
        self.phase = phase

    # ------------------------------------------------------------------ building
    @classmethod
    def from_config(cls, path: str | Path) -> Reference:
        """The model of a config file: a state-space config with numeric matrices, or a
        nose gear (Eq. 35-41, with ``pivot_freeplay``); its damper and elements."""
        model = tomllib.loads(Path(path).read_text())["model"]
        laws = []
        if model["kind"] == "nose-gear":
            from tests.conftest import paper_constants, paper_matrices

            p = {k: model[k] for k in paper_constants.__defaults__[0]}
            mass, k0, k1, _ = paper_matrices(p)
            states = ["theta_dot", "theta", "y"]
            torque = np.array([1.0, 0.0, 0.0])
            laws.append(_law("quadratic_damper", {"coefficient": p["damper_coefficient"]},
                             np.eye(3)[0], torque))  # fmt: skip
            if "pivot_freeplay" in model:  # k_t leaves K0 and acts outside the band
                k0[0, 1] -= p["pivot_stiffness"]
                laws.append(_law("freeplay", {"stiffness": p["pivot_stiffness"],
                                 "gap": model["pivot_freeplay"]}, np.eye(3)[1], torque))  # fmt: skip
            phase = 0
        else:
            states = list(model["states"])
            n = len(states)
            mass, k0, k1 = (np.array(model[k], dtype=float) for k in
                            ("mass", "stiffness", "stiffness_velocity"))  # fmt: skip
            phase = None
            if "damper_coefficient" in model:
                j = states.index(model["damper_state"])
                laws.append(_law("quadratic_damper", {"coefficient": model["damper_coefficient"]},
                                 np.eye(n)[j], np.array(model["damper_vector"], dtype=float)))  # fmt: skip
                phase = j
            for e in model.get("elements", []):
                c = (np.eye(n)[states.index(e["input"])] if isinstance(e["input"], str)
                     else np.array(e["input"], dtype=float))  # fmt: skip
                params = {k: v for k, v in e.items() if k not in ("name", "law", "input", "output")}
                laws.append(_law(e["law"], params, c, np.array(e["output"], dtype=float)))
            if phase is None:
                phase = states.index(model.get("output_state", states[0]))
        return cls(mass, k0, k1, laws, phase)

    # ------------------------------------------------------------------ the flow
    def _rhs(self, regions: list[int], v: float, variational: bool):
        a = self.a0 + v * self.a1
        n = self.n
        fs = [law.pieces[r] for law, r in zip(self.laws, regions, strict=True)]

        def f(_t, y):
            x = y[:n]
            dx = a @ x
            if variational:
                jac = a.copy()
            for law, b, (force, slope) in zip(self.laws, self.b, fs, strict=True):
                s = float(law.c @ x)
                dx = dx - b * force(s)
                if variational:
                    jac -= slope(s) * np.outer(b, law.c)
            if not variational:
                return dx
            phi = y[n : n + n * n].reshape(n, n)
            w = y[n + n * n :]
            return np.concatenate([dx, (jac @ phi).ravel(), jac @ w + self.a1 @ x])

        return f

    def field(self, x: np.ndarray, v: float) -> np.ndarray:
        """x' (any region's piece: the laws are continuous)."""
        regions = [law.region(float(law.c @ x), 0.0) for law in self.laws]
        return self._rhs(regions, v, False)(0.0, x)

    def _regions(self, x: np.ndarray, v: float) -> list[int]:
        rate = self.field(x, v)
        return [law.region(float(law.c @ x), float(law.c @ rate)) for law in self.laws]

    def flow(self, x0: np.ndarray, t_end: float, v: float, variational: bool = True,
             rtol: float | None = None, dense: bool = False):  # fmt: skip
        """x(t_end) (and Phi, dx/dV), integrated from kink to kink. With ``dense``, the list
        of segments' dense outputs too."""
        n = self.n
        rtol = RTOL if rtol is None else rtol
        y = np.asarray(x0, dtype=float)
        if variational:
            y = np.concatenate([y, np.eye(n).ravel(), np.zeros(n)])
        scale = max(float(np.abs(x0).max()), 1e-300)
        atol = np.full(y.size, 1e-3 * rtol * scale)
        if variational:
            atol[n:] = 1e-3 * rtol
        t = 0.0
        regions = self._regions(np.asarray(x0, dtype=float), v)
        segments = []
        muted: set[int] = set()  # elements at a kink to rounding (a zero input stays zero)
        for _ in range(10000):
            if t_end - t <= 1e-13 * t_end:
                break
            events, moves = [], []
            for j, law in enumerate(self.laws):
                if j in muted:
                    continue
                r = regions[j]
                if r > 0:
                    events.append(_event(law.c, law.kinks[r - 1], -1.0, n))
                    moves.append((j, -1))
                if r < len(law.kinks):
                    events.append(_event(law.c, law.kinks[r], +1.0, n))
                    moves.append((j, +1))
            sol = solve_ivp(self._rhs(regions, v, variational), (t, t_end), y, method="DOP853",
                            rtol=rtol, atol=atol, events=events or None,
                            dense_output=dense)  # fmt: skip
            if not sol.success:
                raise RuntimeError(sol.message)
            if dense:
                segments.append(sol.sol)
            if sol.status == 1:
                hits = [(te[0], k) for k, te in enumerate(sol.t_events) if te.size]
                te, k = min(hits)
                y = sol.y_events[k][0]
                t = te
                j, step = moves[k]
                regions = list(regions)
                regions[j] += step
                # an input that crosses its kink at a rate at rounding level (q2 = 0 on a
                # decoupled mode's orbit) would chatter: it keeps its region from here on
                rate = self.field(y[:n], v)
                if abs(float(self.laws[j].c @ rate)) <= 1e-12 * np.abs(rate).max():
                    muted.add(j)
            else:
                y = sol.y[:, -1]
                t = t_end
        else:
            raise RuntimeError("too many kinks")
        out = (y[:n],)
        if variational:
            out += (y[n : n + n * n].reshape(n, n), y[n + n * n :])
        return (*out, segments) if dense else out

    # ------------------------------------------------------------------ orbits
    def shoot(self, v: float, x0: np.ndarray, period: float, fixed: int | str | None = None,
              iterations: int = 25) -> Orbit:  # fmt: skip
        """The symmetric orbit near (x0, T) at V = v, x_phase(0) = 0; or, with ``fixed`` a
        state index, x_fixed(0) held at x0[fixed] and V free; with ``fixed = "period"``, T
        held and V free."""
        n, m = self.n, self.phase
        x = np.array(x0, dtype=float)
        x[m] = 0.0
        t, vel = float(period), float(v)
        free = [k for k in range(n) if k != m and k != fixed]
        for _ in range(iterations):
            x_end, phi, w = self.flow(x, t / 2, vel)
            g = x_end + x
            # the orbit's size: x(0), and the rates' through x'(0) (x_phase(0) = 0)
            size = max(float(np.abs(x).max()), float(np.abs(x_end).max()),
                       float(np.abs(self.field(x, vel)).max()) * t / (2 * np.pi))  # fmt: skip
            jac = [(phi + np.eye(n))[:, free]]
            if fixed != "period":
                jac.append(0.5 * self.field(x_end, vel)[:, None])
            if fixed is not None:
                jac.append(w[:, None])
            delta = np.linalg.solve(np.hstack(jac), -g)
            if np.abs(delta[: len(free)]).max() > 10 * size:  # no orbit near: Newton leaves
                raise RuntimeError(f"no orbit near V = {v}: Newton diverges")
            x[free] += delta[: len(free)]
            if fixed != "period":
                t += delta[len(free)]
            if fixed is not None:
                vel += delta[-1]
            small = np.abs(delta[: len(free)]).max() <= 1e-9 * size
            if np.abs(g).max() <= NEWTON_TOL * size and small:
                break
            # the integration's own noise floor: steps at rounding, the residual tiny
            steps = max(np.abs(delta[: len(free)]).max() / size,
                        abs(delta[-1]) / max(abs(vel), abs(t)))  # fmt: skip
            if steps <= 1e-11 and np.abs(g).max() <= 1e-8 * size:
                break
        else:
            raise RuntimeError(f"no orbit near V = {v}: |G| = {np.abs(g).max():.3g}")
        x_end, phi, _ = self.flow(x, t / 2, vel)
        return Orbit(vel, t, x, np.linalg.eigvals(-phi), float(np.abs(x_end + x).max() / size))

    def amplitude(self, orbit: Orbit) -> np.ndarray:
        """Half of peak-to-peak of every state (the max of |x| over half a symmetric orbit)."""
        _, segs = self.flow(orbit.x0, orbit.period / 2, orbit.V, variational=False, dense=True)
        best = np.zeros(self.n)
        for s in segs:
            tt = np.linspace(s.t_min, s.t_max, 4001)
            best = np.maximum(best, np.abs(s(tt)).max(axis=1))
        return best


@dataclass
class Orbit:
    V: float
    period: float
    x0: np.ndarray
    kappa: np.ndarray  # eigenvalues of the half-period map -Phi
    residual: float

    @property
    def nontrivial(self) -> np.ndarray:
        return np.delete(self.kappa, int(np.argmin(np.abs(self.kappa - 1.0))))


def _law(name: str, params: dict, c: np.ndarray, d: np.ndarray) -> Law:
    kinks, pieces = _pieces(name, params)
    return Law(np.asarray(c, dtype=float), np.asarray(d, dtype=float), kinks, pieces)


def _event(c: np.ndarray, kink: float, direction: float, n: int):
    def g(_t, y):
        return float(c @ y[:n]) - kink

    g.terminal = True
    g.direction = direction
    return g


# --------------------------------------------------------------------------- test functions


def ns_test(orbit: Orbit) -> float:
    """|kappa| - 1 of the complex nontrivial kappa nearest the unit circle."""
    k = orbit.nontrivial
    k = k[np.abs(k.imag) > 1e-9 * np.abs(k)]
    return float(np.abs(k)[np.argmin(np.abs(np.abs(k) - 1))] - 1) if k.size else np.nan


def bp_test(orbit: Orbit) -> float:
    """kappa + 1 of the real negative kappa nearest -1."""
    k = orbit.nontrivial
    k = k[(np.abs(k.imag) <= 1e-9 * np.abs(k)) & (k.real < 0)].real
    return float(k[np.argmin(np.abs(k + 1))] + 1) if k.size else np.nan


class Tracker:
    """Orbits at fixed V along one branch, each Newton started from the nearest one found."""

    def __init__(self, ref: Reference, orbit: Orbit) -> None:
        self.ref = ref
        self.known = [orbit]

    def at(self, v: float) -> Orbit:
        near = min(self.known, key=lambda o: abs(o.V - v))
        orbit = self.ref.shoot(v, near.x0, near.period)
        self.known.append(orbit)
        return orbit

    def crossing(self, test, lo: float, hi: float, xtol: float = 1e-13) -> tuple[float, Orbit]:
        """V in [lo, hi] where ``test`` of the orbit changes sign (Brent)."""
        v = brentq(lambda v: test(self.at(v)), lo, hi, xtol=xtol * max(abs(lo), 1), rtol=1e-15)
        return v, self.at(v)


def fold(ref: Reference, orbit: Orbit, parameter: int | str, bounds: tuple[float, float],
         kind: str = "min", xatol: float = 1e-9) -> tuple[float, float, Orbit]:  # fmt: skip
    """The fold of cycles near ``orbit``: the extremum of V along the branch parametrized by
    a = x_parameter(0) (a state index) or a = T (``parameter = "period"``) over a in
    ``bounds``; returns (V at the fold, a, the orbit there)."""
    known = [orbit]
    sign = 1.0 if kind == "min" else -1.0

    def coordinate(o: Orbit) -> float:
        return o.period if parameter == "period" else float(o.x0[parameter])

    def v_of(a: float) -> float:
        near = min(known, key=lambda o: abs(coordinate(o) - a))
        x, period = near.x0.copy(), near.period
        if parameter == "period":
            period = a
        else:
            x[parameter] = a
        o = ref.shoot(near.V, x, period, fixed=parameter)
        known.append(o)
        return sign * o.V

    lo, hi = sorted(bounds)
    res = minimize_scalar(v_of, bounds=(lo, hi), method="bounded",
                          options={"xatol": xatol * max(abs(lo), abs(hi))})  # fmt: skip
    a = float(res.x)
    if min(a - lo, hi - a) <= 1e-3 * (hi - lo):
        raise RuntimeError(f"the extremum of V is at the end of {bounds}: no fold inside")
    best = min(known, key=lambda o: abs(coordinate(o) - a))
    return sign * float(res.fun), a, best
