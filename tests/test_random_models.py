"""Property tests over random state-space gears: every method, checked against the equations.

The models are second-order systems in first-order form, as ``configs/subcritical.toml`` is
built: m = 1..4 coordinates q with

    q'' + C q' + K q + V K_c q + (damper and other elements) = 0

written for x = (q', q[, z]) as ``M x' + (K0 + V K1) x + sum_j d_j f_j(c_j . x) = 0`` with
M = I, K0 = [[C, K], [-I, 0]], K1 = [[0, K_c], [0, 0]], and sometimes one more first-order
state z (a lag, as a tire's: z' + a z - q1' = 0, fed back into the q equations), so that
n = 2..8. C, K and K_c are random (K positive definite, indefinite or not symmetric), at a
random time and velocity scale, with degenerate families: repeated eigenvalues (C = c I,
K = k I), a free coordinate (a zero row and column of K and a zero column of K_c), K1 = 0,
a Hopf point exactly at the edge of the velocity range, and two Hopf points close together
(the last two by shifting every eigenvalue: K0 - sigma I with M = I). The swept damper is the
paper's velocity-squared damper on one rate; some models carry further elements of every law.

Properties (each runs its examples to the end and collects every violation, with the exact
model that broke it, instead of stopping at the first):

1. Every method (linear analysis, multiple scales and the first-order cycles, harmonic
   balance, the time domain with modest settings, shooting; and the whole sweep from a config
   text) returns results with statuses and raises nothing but shimmy's own errors.
2. Every converged shooting orbit is periodic: DOP853 (rtol 1e-10) from its initial state
   returns to it after one period to 1e-4 of the orbit's size (checked where the largest
   Floquet multiplier is below 1e5: beyond, the return gap measures DOP853's own error times
   the multiplier, not the orbit), the start is within 1e-4 of a true periodic orbit (one
   DOP853 Newton correction of x0 and T), and the trivial multiplier is within 1e-3 of 1, by
   shimmy's monodromy matrix and by DOP853's.
3. Every harmonic-balance cycle solves the one-harmonic equations
   [i W M + K0 + V K1 + sum_j N_j(|c_j . X|) d_j c_j^T] X = 0 to 1e-8 of their terms.
4. Close to a supercritical Hopf point (|V - V0| = 1e-4, 2e-3 and 5e-3 of V0) the stable orbit
   shooting finds on the branch born there has the first-order amplitude within 10 % and
   harmonic balance's within 5 %.

The inputs these found are kept at the end as plain tests (``test_found_examples``).
"""

from __future__ import annotations

import math
import os
import traceback
import warnings
from dataclasses import dataclass
from functools import partial

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context
from hypothesis.errors import HypothesisException
from scipy.integrate import solve_ivp

from shimmy_cli.errors import ShimmyError
from shimmy_cli.models.elements import Element
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.harmonic_balance import harmonic_balance
from shimmy_cli.solvers.linear import critical_speeds
from shimmy_cli.solvers.perturbation import multiple_scales, perturbation_cycles
from shimmy_cli.solvers.shooting import ShootingSettings, periodic_orbits
from shimmy_cli.solvers.time_domain import STATUSES, TimeDomainSettings, integrate_to_cycle

KINDS = ("generic", "repeated", "free", "no_k1", "edge", "close_pair")
SHOOTING = ShootingSettings(continuation_passes=12)
TIME_DOMAIN = TimeDomainSettings(max_periods=150.0)
#: Derandomized (as the repository's CI profile is; SHIMMY_RANDOM=1 with --hypothesis-seed=N
#: draws afresh) and no example database. The draws still depend on the constants hypothesis
#: collects from the modules loaded, so a property that only some examples break is marked
#: non-strict; its found examples (the end of the file) are strict.
PHASES = [Phase.explicit, Phase.generate]  # violations are collected, not shrunk
COMMON = dict(
    deadline=None,
    derandomize=not os.environ.get("SHIMMY_RANDOM"),  # SHIMMY_RANDOM=1: --hypothesis-seed
    database=None,
    phases=PHASES,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.filter_too_much,
    ],
)


@dataclass(frozen=True)
class Gear:
    """A random gear: the model, its velocity scale and what was asked of the generator."""

    model: ShimmyModel
    kind: str
    velocity_scale: float
    velocity_range: tuple[float, float]

    def reproduction(self) -> str:
        """Python that rebuilds this exact model (every float to the last bit)."""
        m = self.model

        def array(a: np.ndarray) -> str:
            return f"np.array({a.tolist()!r})"

        elements = ",\n        ".join(
            f"Element({e.name!r}, {e.law!r}, {dict(e.parameters)!r}, {array(e.input)}, "
            f"{array(e.output)})"
            for e in m.elements
        )
        return (
            f"# kind={self.kind}, velocity range {self.velocity_range}\n"
            f"ShimmyModel(\n    {array(m.mass)},\n    {array(m.stiffness)},\n"
            f"    {array(m.stiffness_velocity)},\n    (\n        {elements},\n    ),\n"
            f"    {m.states!r}, {m.output_state}, 'state-space', {m.swept_damper},\n)"
        )


# --------------------------------------------------------------------------- strategies


def _floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, allow_subnormal=False)


def _matrix(draw, rows: int, cols: int, lo: float, hi: float) -> np.ndarray:
    flat = draw(st.lists(_floats(lo, hi), min_size=rows * cols, max_size=rows * cols))
    return np.array(flat, dtype=float).reshape(rows, cols)


def _margin(k0: np.ndarray, k1: np.ndarray, velocities: np.ndarray) -> np.ndarray:
    """Largest real part of the eigenvalues of -(K0 + V K1) (M = I), numpy only."""
    return np.linalg.eigvals(-(k0[None] + velocities[:, None, None] * k1[None])).real.max(axis=1)


@st.composite
def gears(
    draw, extra_elements: bool = False, kinds: tuple[str, ...] = KINDS, min_coordinates: int = 1
) -> Gear:
    m = draw(st.integers(min_coordinates, 4))
    r = draw(st.integers(0, 1)) if 2 * m < 8 else 0
    n = 2 * m + r
    kind = draw(st.sampled_from(kinds))
    time_scale = draw(st.sampled_from([1.0, 1.0, 0.05, 20.0]))  # frequencies scale with it
    velocity_scale = draw(st.sampled_from([1.0, 1.0, 0.01, 100.0]))

    damping = np.diag(draw(st.lists(_floats(0.02, 0.4), min_size=m, max_size=m)))
    damping = damping + 0.1 * _matrix(draw, m, m, -1.0, 1.0)
    form = draw(st.sampled_from(["definite", "indefinite", "general"]))
    b = _matrix(draw, m, m, -1.5, 1.5)
    if form == "definite":
        stiffness = b @ b.T + np.diag(draw(st.lists(_floats(0.2, 3.0), min_size=m, max_size=m)))
    elif form == "indefinite":
        stiffness = b + b.T
    else:
        stiffness = b
    circulatory = _matrix(draw, m, m, -1.0, 1.0)
    if kind == "repeated":
        damping = draw(_floats(0.02, 0.3)) * np.eye(m)
        stiffness = draw(_floats(0.5, 3.0)) * np.eye(m)
    elif kind == "free":
        j = draw(st.integers(0, m - 1))
        stiffness[j, :] = stiffness[:, j] = 0.0
        circulatory[:, j] = 0.0
    elif kind == "no_k1":
        circulatory[:] = 0.0

    k0 = np.zeros((n, n))
    k1 = np.zeros((n, n))
    k0[:m, :m] = damping * time_scale
    k0[:m, m : 2 * m] = stiffness * time_scale**2
    k0[m : 2 * m, :m] = -np.eye(m)
    k1[:m, m : 2 * m] = circulatory * time_scale**2 / velocity_scale
    if r:
        k0[2 * m, 2 * m] = draw(_floats(0.3, 3.0)) * time_scale
        k0[2 * m, 0] = -time_scale
        k0[:m, 2 * m] = np.array(draw(st.lists(_floats(-0.5, 0.5), min_size=m, max_size=m)))
        k0[:m, 2 * m] *= time_scale**2

    high = 10.0 * velocity_scale
    velocity_range = (0.0, high)
    if kind in ("edge", "close_pair"):
        grid = np.linspace(0.0, high, 801)
        margin = _margin(k0, k1, grid)
        if kind == "edge":  # a crossing exactly at the range's end
            sigma = -margin[-1]
        else:  # lift the highest interior maximum of the margin just above 0
            peak = int(np.argmax(margin[1:-1])) + 1
            radius = np.abs(np.linalg.eigvals(k0 + grid[peak] * k1)).max()
            sigma = 1e-5 * radius - margin[peak]
        k0 = k0 - sigma * np.eye(n)

    j = draw(st.integers(0, m - 1))
    d = np.zeros(n)
    d[:m] = draw(st.lists(_floats(-1.0, 1.0), min_size=m, max_size=m))
    d[j] = draw(st.sampled_from([1.0, -1.0, 0.5]))
    c_d = 10.0 ** draw(_floats(-2.0, 2.0))
    states = tuple(
        [f"q{i}_dot" for i in range(m)] + [f"q{i}" for i in range(m)] + (["z"] if r else [])
    )
    output = m + j  # the coordinate whose rate carries the damper
    damper = Element("damper", "quadratic_damper", {"coefficient": c_d}, np.eye(n)[j], d)
    elements = [damper]
    if extra_elements:
        for k in range(draw(st.integers(1, 2))):
            elements.append(draw(_element(f"e{k}", n, m, time_scale)))
    swept = 0 if draw(st.booleans()) or not extra_elements else None
    model = ShimmyModel(np.eye(n), k0, k1, tuple(elements), states, output, "state-space", swept)
    return Gear(model, kind, velocity_scale, velocity_range)


@st.composite
def _element(draw, name: str, n: int, m: int, time_scale: float) -> Element:
    law = draw(
        st.sampled_from(
            ["cubic", "freeplay", "power_damper", "saturation", "coulomb", "expression"]
        )
    )
    if draw(st.booleans()):
        row = np.eye(n)[draw(st.integers(0, n - 1))]
    else:
        row = np.array(draw(st.lists(_floats(-1.0, 1.0), min_size=n, max_size=n)))
        row[draw(st.integers(0, n - 1))] = 1.0
    column = np.zeros(n)
    column[:m] = draw(st.lists(_floats(-1.0, 1.0), min_size=m, max_size=m))
    column[draw(st.integers(0, m - 1))] = 1.0
    ts2 = time_scale**2
    if law == "cubic":
        params = {"coefficient": draw(st.sampled_from([1.0, -1.0])) * 10 ** draw(_floats(-2, 1))}
        params["coefficient"] *= ts2
    elif law == "freeplay":
        params = {"stiffness": draw(_floats(0.1, 2.0)) * ts2, "gap": draw(_floats(0.0, 0.05))}
    elif law == "power_damper":
        params = {"coefficient": draw(_floats(0.01, 1.0)), "exponent": draw(_floats(1.0, 3.0))}
    elif law == "saturation":
        params = {
            "force": draw(_floats(0.01, 1.0)) * ts2,
            "stiffness": draw(_floats(0.1, 2.0)) * ts2,
        }
    elif law == "coulomb":
        params = {"force": draw(_floats(0.001, 0.1)), "regularization": draw(_floats(0.01, 0.5))}
    else:
        params = {
            "expression": draw(
                st.sampled_from(["0.1 * s * abs(s)", "0.05 * s**3 + 0.01 * s", "0.1 * tanh(3 * s)"])
            )
        }
    return Element(name, law, params, row, column)


# --------------------------------------------------------------------------- helpers


def require(condition: bool) -> None:
    """hypothesis's assume in a property; in a plain test, a skip."""
    if currently_in_test_context():
        assume(condition)
    elif not condition:
        pytest.skip("the example no longer has what the check needs")


def hopf_points(gear: Gear) -> list:
    return [c for c in critical_speeds(gear.model, gear.velocity_range, 801) if c.kind == "hopf"]


def probe_velocities(gear: Gear, crossings: list) -> np.ndarray:
    """Velocities where the methods run: near every crossing (both sides) and a spread."""
    lo, hi = gear.velocity_range
    v = [0.25 * hi, 0.7 * hi]
    for c in crossings[:2]:
        v += [c.V0 * (1 - 3e-3), c.V0 * (1 + 3e-3), c.V0 * 1.2]
    v = np.unique(np.clip(np.array(v), lo, hi))
    return v[v > 0]


def vector_field(model: ShimmyModel, velocity: float):
    a = model.raw_state_matrix(velocity)
    minv = model.mass_inverse

    def f(_t: float, x: np.ndarray) -> np.ndarray:
        return a @ x - minv @ model.element_forces(x)

    return f


def variational_field(model: ShimmyModel, velocity: float):
    """x' = f(x) with Phi' = J(x) Phi, for the DOP853 monodromy matrix."""
    a = model.raw_state_matrix(velocity)
    minv = model.mass_inverse
    n = model.n_states

    def f(_t: float, y: np.ndarray) -> np.ndarray:
        x, phi = y[:n], y[n:].reshape(n, n)
        jac = a.copy()
        for e in model.elements:
            slope = float(e.slope(np.array([e.input @ x]))[0])
            jac -= slope * np.outer(minv @ e.output, e.input)
        return np.concatenate([a @ x - minv @ model.element_forces(x), (jac @ phi).ravel()])

    return f


def hb_residual(model: ShimmyModel, cycles, k: int) -> float:
    """|Z X| / (sum of the terms' sizes) for cycle k of the one-harmonic equations, the
    gains N_j at the cycle's own amplitudes and the norms taken of X / max |X| (a cycle of
    amplitude 1e-300 would underflow them)."""
    x = cycles.mode_shape[k]
    w, v = cycles.omega[k], cycles.velocity[k]
    z = 1j * w * model.mass + model.stiffness + v * model.stiffness_velocity
    unit = x / np.abs(x).max()
    size = np.linalg.norm(1j * w * model.mass @ unit) + np.linalg.norm(
        (model.stiffness + v * model.stiffness_velocity) @ unit
    )
    for e in model.elements:
        s = complex(e.input @ x)
        gain = float(e.describing(np.array(max(abs(s), 1e-250))))
        z = z + gain * np.outer(e.output, e.input)
        size += abs(gain * complex(e.input @ unit)) * np.linalg.norm(e.output)
    return float(np.linalg.norm(z @ unit) / size)


def kick(model: ShimmyModel) -> np.ndarray:
    return 1e-3 * np.eye(model.n_states)[model.output_state]


# --------------------------------------------------------------------------- the harness


class PropertyViolations(AssertionError):
    """Examples broke a property (several kinds at once)."""


class StrayError(PropertyViolations):
    """A method raised something other than shimmy's own errors."""


class NotPeriodic(PropertyViolations):
    """A converged shooting orbit does not return to its start, or its trivial multiplier is
    not 1."""


class OffHarmonicBalance(PropertyViolations):
    """A harmonic-balance cycle does not solve the one-harmonic equations."""


class AmplitudeDisagreement(PropertyViolations):
    """Near a supercritical Hopf point a method's amplitude is off shooting's."""


#: Examples run and violations found by each property (shown with ``pytest -rP``, or appended
#: to the file SHIMMY_TALLY names).
TALLY: dict[str, dict[str, int]] = {}


def examine(gear: Gear, check) -> list:
    """``check(gear)``'s violations; shimmy's own errors are allowed (a method may refuse a
    model), any other exception is a violation, named with where in shimmy it was raised."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return check(gear)
    except HypothesisException:
        raise
    except ShimmyError:
        return []
    except Exception as exc:
        frames = [f for f in traceback.extract_tb(exc.__traceback__) if "shimmy_cli" in f.filename]
        where = (
            f" at shimmy_cli{frames[-1].filename.split('shimmy_cli')[-1]}:{frames[-1].lineno}"
            if frames
            else ""
        )
        return [(StrayError, f"{type(exc).__name__}: {exc}{where}")]


def explore(name: str, strategy: st.SearchStrategy, check, max_examples: int) -> None:
    """Run ``check(gear) -> [(kind, message)]`` over ``max_examples`` generated gears and
    collect every violation (and every exception that is not shimmy's) instead of stopping at
    the first, then fail once with all of them, each with its reproduction."""
    tally = TALLY[name] = {"examples": 0, "invalid": 0, "violations": 0}
    found: list[tuple[type[PropertyViolations], str]] = []

    @settings(max_examples=max_examples, **COMMON)
    @given(strategy)
    def run(gear: Gear) -> None:
        try:
            problems = examine(gear, check)
        except HypothesisException:
            tally["invalid"] += 1
            raise
        tally["examples"] += 1
        if problems:
            tally["violations"] += len(problems)
            listed = "\n".join(f"  - {message}" for _, message in problems[:3])
            more = f"\n  - ... and {len(problems) - 3} more" if len(problems) > 3 else ""
            kinds = {kind for kind, _ in problems}
            kind = kinds.pop() if len(kinds) == 1 else PropertyViolations
            found.append((kind, f"{listed}{more}\n{gear.reproduction()}"))

    run()
    tally["failing examples"] = len(found)
    print(f"{name}: {tally}")
    if os.environ.get("SHIMMY_TALLY"):  # a file to append the counts to, for reports
        with open(os.environ["SHIMMY_TALLY"], "a", encoding="utf-8") as fh:
            fh.write(f"{name}: {tally}\n")
    if found:
        kinds = {kind for kind, _ in found}
        kind = kinds.pop() if len(kinds) == 1 else PropertyViolations
        shown = "\n\n".join(message for _, message in found[:6])
        raise kind(
            f"{tally['violations']} violations in {len(found)} of {tally['examples']} "
            f"examples:\n\n{shown}"
        )


# --------------------------------------------------------------------------- 1. no stray errors


def run_every_method(gear: Gear) -> list:
    """Every solver on the gear. shimmy's own errors are allowed where a method may refuse;
    anything else escapes to the harness. Returns the violations of the result contracts."""
    model = gear.model
    problems = []

    def expect(condition: bool, what: str) -> None:
        if not condition:
            problems.append((StrayError, what))

    crossings = critical_speeds(model, gear.velocity_range, 801)
    lo, hi = gear.velocity_range
    for c in crossings:
        expect(c.kind in ("hopf", "divergence"), f"crossing kind {c.kind!r}")
        expect(lo <= c.V0 <= hi and math.isfinite(c.omega0), f"crossing {c}")
    velocities = probe_velocities(gear, crossings)
    for c in crossings:
        if c.kind != "hopf":
            continue
        try:
            ms = multiple_scales(model, c)
        except ShimmyError:
            continue
        expect(ms.criticality in ("supercritical", "subcritical"), ms.criticality)
        cycles = perturbation_cycles(ms, velocities)
        expect(
            bool(np.all(np.isfinite(cycles.amplitude)) and np.all(np.isfinite(cycles.omega))),
            f"first-order cycles not finite at V0 = {c.V0!r}: {cycles.amplitude}",
        )
    try:
        hb = harmonic_balance(model, velocities)
    except ShimmyError:
        hb = None
    if hb is not None:
        ok = hb.converged
        bad = ok & ~(np.isfinite(hb.amplitude).all(axis=1) & (hb.omega > 0))
        expect(
            not bad.any(),
            f"harmonic balance: converged cycles not finite or omega <= 0: V = "
            f"{hb.velocity[bad].tolist()}, omega = {hb.omega[bad].tolist()}, amplitudes "
            f"{hb.amplitude[bad].tolist()}",
        )
    try:
        orbits, folds = periodic_orbits(model, velocities, None, SHOOTING)
    except ShimmyError:
        orbits, folds = None, []
    if orbits is not None:
        ok = orbits.converged
        expect(
            bool(np.all(np.isfinite(orbits.amplitude[ok])) and np.all(orbits.period[ok] > 0)),
            "shooting: converged orbits not finite",
        )
        expect(all(isinstance(r, str) and r for r in orbits.reason[~ok]), "shooting: no reason")
        expect(all(lo_v <= hi_v for lo_v, hi_v in folds), f"shooting: folds {folds}")
    try:
        td = integrate_to_cycle(model, velocities, None, kick(model), TIME_DOMAIN)
    except ShimmyError:
        td = None
    if td is not None:
        expect(set(td.status.tolist()) <= set(STATUSES), f"time domain statuses {td.status}")
        ok = td.status == "ok"
        expect(
            bool(np.all(np.isfinite(td.amplitude[ok])) and np.all(td.omega[ok] > 0)),
            "time domain: ok rows not finite",
        )
        failed = np.isin(td.status, ["diverged", "not_converged"])
        expect(
            bool(np.all(np.isnan(td.amplitude[failed]))), "time domain: failed rows with numbers"
        )
    return problems


def test_every_method_on_paper_form_models() -> None:
    explore("paper form", gears(), run_every_method, 30)


def test_every_method_on_models_with_elements() -> None:
    explore("with elements", gears(extra_elements=True), run_every_method, 10)


def config_text(gear: Gear, velocities: np.ndarray) -> str:
    """The gear as a state-space config, with a small sweep of every method."""
    model = gear.model

    def row(values) -> str:
        return "[" + ", ".join(repr(float(x)) for x in values) + "]"

    def matrix(a: np.ndarray) -> str:
        return "[" + ", ".join(row(r) for r in a) + "]"

    damper = model.elements[0]
    lines = [
        "[model]",
        'kind = "state-space"',
        "states = [" + ", ".join(f'"{s}"' for s in model.states) + "]",
        f"mass = {matrix(model.mass)}",
        f"stiffness = {matrix(model.stiffness)}",
        f"stiffness_velocity = {matrix(model.stiffness_velocity)}",
        f'output_state = "{model.states[model.output_state]}"',
        f'damper_state = "{model.states[int(np.argmax(damper.input))]}"',
        f"damper_vector = {row(damper.output)}",
        f"damper_coefficient = {float(damper.gain)!r}",
    ]
    for e in model.elements[1:]:
        lines += ["", "[[model.elements]]", f'name = "{e.name}"', f'law = "{e.law}"']
        lines += [f"input = {row(e.input)}", f"output = {row(e.output)}"]
        for key, value in e.parameters.items():
            lines.append(f'{key} = "{value}"' if isinstance(value, str) else f"{key} = {value!r}")
    lines += [
        "",
        "[critical_speed]",
        f"velocity_range = [{gear.velocity_range[0]!r}, {gear.velocity_range[1]!r}]",
        "grid_points = 201",
        "",
        "[sweep]",
        f"velocity = {row(velocities)}",
        'methods = ["perturbation", "harmonic_balance", "time_domain", "shooting"]',
        "",
        "[time_domain]",
        "max_periods = 150.0",
        "",
        "[shooting]",
        "continuation_passes = 12",
    ]
    return "\n".join(lines) + "\n"


def sweep_of_config_text(gear: Gear) -> list:
    from shimmy_cli.io.config import parse_config
    from shimmy_cli.models.build import check_builds
    from shimmy_cli.studies.sweep import plan_sweep, run_sweep

    crossings = critical_speeds(gear.model, gear.velocity_range, 801)
    velocities = probe_velocities(gear, crossings)[:4]
    require(velocities.size > 0)
    text = config_text(gear, velocities)
    cfg = parse_config(text, source="random.toml")
    model = check_builds(cfg, "random.toml")
    plan = plan_sweep(cfg, model, source="random.toml")
    frame = run_sweep(model, plan, workers=1)
    problems = []
    if not set(frame["status"]) <= set(STATUSES):
        problems.append((StrayError, f"statuses {set(frame['status'])}"))
    amplitudes = frame[[c for c in frame.columns if c.startswith("amp_")]].to_numpy()
    ok = (frame["status"] == "ok").to_numpy()
    if not np.all(np.isfinite(amplitudes[ok])):
        problems.append((StrayError, f"ok rows without finite amplitudes:\n{frame[ok]}"))
    if not set(frame.loc[ok, "stability"].dropna()) <= {"stable", "unstable"}:
        problems.append((StrayError, f"stabilities {set(frame['stability'])}"))
    return problems


def test_the_sweep_of_a_config_text() -> None:
    explore("sweep of a config", gears() | gears(extra_elements=True), sweep_of_config_text, 8)


# --------------------------------------------------------------------------- 2. orbits


def check_orbits(gear: Gear, velocities: tuple[float, ...] | None = None) -> list:
    model = gear.model
    if velocities is None:
        velocities = probe_velocities(gear, critical_speeds(model, gear.velocity_range, 801))
    velocities = np.asarray(velocities, dtype=float)
    orbits, _ = periodic_orbits(model, velocities, None, SHOOTING)
    problems = []
    n, m = model.n_states, model.phase_state
    for k in np.flatnonzero(orbits.converged):
        x0, period, v = orbits.initial_state[k], float(orbits.period[k]), float(orbits.velocity[k])
        size = float(np.abs(orbits.amplitude[k]).max())
        atol = 1e-13 * size
        y0 = np.concatenate([x0, np.eye(n).ravel()])
        sol = solve_ivp(
            variational_field(model, v), (0.0, period), y0, method="DOP853", rtol=1e-10,
            atol=np.concatenate([np.full(n, atol), np.full(n * n, 1e-13)]),
        )  # fmt: skip
        assert sol.success, sol.message
        x_end, phi = sol.y[:n, -1], sol.y[n:, -1].reshape(n, n)
        gap = float(np.abs(x_end - x0).max()) / size
        mu = np.linalg.eigvals(phi)
        largest = float(np.abs(mu).max())
        # the correction of (x0, T) that closes the orbit under DOP853 (one Newton step, the
        # phase x_m(0) = 0 kept): how far the start is from a true periodic orbit
        jac = np.column_stack([phi - np.eye(n), vector_field(model, v)(0.0, x_end)])
        free = [j for j in range(n + 1) if j != m]
        delta = np.linalg.lstsq(jac[:, free], x0 - x_end, rcond=None)[0]
        distance = max(float(np.abs(delta[:-1]).max()) / size, abs(float(delta[-1])) / period)
        dop_trivial = float(np.abs(mu - 1).min())
        trivial = float(abs(orbits.multipliers[k, 0] - 1))
        what = (
            f"orbit at V = {v!r} (T = {period:.6g}, size {size:.3g}, floquet_max "
            f"{orbits.floquet_max[k]:.4g}, DOP853 largest |mu| {largest:.4g}, DOP853 start "
            f"{distance:.2g} from a periodic orbit)"
        )
        # the return gap is the start's error times up to |mu|: it measures the orbit while
        # |mu| * DOP853's own 1e-10 stays far below 1e-4; the distance is checked always
        if largest <= 1e5 and gap >= 1e-4:
            problems.append((NotPeriodic, f"{what}: |x(T) - x(0)| = {gap:.3g} of its size"))
        if distance >= 1e-4:
            problems.append((NotPeriodic, f"{what}: the start is {distance:.3g} off the orbit"))
        if trivial >= 1e-3 or dop_trivial >= 1e-3:
            problems.append(
                (
                    NotPeriodic,
                    f"{what}: trivial multiplier {trivial:.3g} from 1 (shimmy), "
                    f"{dop_trivial:.3g} (DOP853)",
                )
            )
    return problems


@pytest.mark.xfail(
    strict=False,
    raises=NotPeriodic,
    reason="at the default 64 RK4 steps per period some converged orbits are not periodic to "
    "1e-4: a cycle of size 673 with a Floquet multiplier of 1000 misses its start by 4.5e-2 "
    "under DOP853 (its start 7.8e-3 off a true orbit), one of size 21 by 2.3e-3 with the "
    "trivial multiplier 5.3e-3 from 1, freeplay and free-coordinate orbits 1-2.5 % from 1; "
    "1 to 6 of 25-35 examples, so not strict: the found examples are",
)
def test_converged_orbits_are_periodic() -> None:
    explore(
        "periodic orbits",
        gears(kinds=("generic", "repeated", "free", "close_pair")) | gears(extra_elements=True),
        check_orbits,
        18,
    )


# --------------------------------------------------------------------------- 3. harmonic balance


def check_harmonic_balance(gear: Gear, velocities: tuple[float, ...] | None = None) -> list:
    if velocities is None:
        velocities = probe_velocities(gear, critical_speeds(gear.model, gear.velocity_range, 801))
    cycles = harmonic_balance(gear.model, np.asarray(velocities, dtype=float))
    problems = []
    for k in np.flatnonzero(cycles.converged):
        residual = hb_residual(gear.model, cycles, k)
        if not residual < 1e-8:
            problems.append(
                (
                    OffHarmonicBalance,
                    f"cycle at V = {cycles.velocity[k]!r}, omega = {cycles.omega[k]!r}: "
                    f"residual {residual:.3g} of the terms",
                )
            )
    return problems


def test_harmonic_balance_cycles_solve_the_one_harmonic_equations() -> None:
    explore("harmonic balance", gears() | gears(extra_elements=True), check_harmonic_balance, 50)


# --------------------------------------------------------------------------- 4. near V0

#: |V - V0| / V0 of the checks; the first anchors the branch born at V0.
NEAR = (1e-4, 2e-3, 5e-3)


def hopf_branch(orbits, positions: list[int], out: int, offsets: np.ndarray) -> list[int | None]:
    """The orbit at each velocity on the branch born at V0: the smallest converged orbit at
    the first, then the one nearest the previous amplitude scaled linearly in V - V0 (within a
    factor 3); None where the branch is lost (a fold) or its orbit is not stable."""
    chosen: list[int | None] = []
    previous = None
    for step, i in enumerate(positions):
        sel = np.flatnonzero(orbits.converged & (orbits.velocity_index == i))
        k = None
        if sel.size and (step == 0 or previous is not None):
            amps = orbits.amplitude[sel, out]
            if step == 0:
                k = int(sel[np.argmin(amps)])
            else:
                target = previous * offsets[step] / offsets[step - 1]
                best = int(np.argmin(np.abs(np.log(amps / target))))
                if abs(math.log(amps[best] / target)) < math.log(3.0):
                    k = int(sel[best])
        previous = None if k is None else float(orbits.amplitude[k, out])
        chosen.append(k if k is not None and orbits.stable[k] else None)
    return chosen


def check_near_hopf(gear: Gear) -> list:
    model = gear.model
    out = model.output_state
    hopf = hopf_points(gear)
    require(hopf)
    crossing = hopf[0]
    try:
        ms = multiple_scales(model, crossing)
    except ShimmyError:
        ms = None
    require(ms is not None)
    if ms.criticality == "subcritical":  # the damper's sign decides it: turn it round
        damper = model.elements[0]
        model = model.with_elements(
            (Element("damper", damper.law, dict(damper.parameters), damper.input, -damper.output),)
        )
        ms = multiple_scales(model, crossing)
        require(ms.criticality == "supercritical")
    side = 1.0 if ms.cycle_side == "above" else -1.0
    offsets = np.array(NEAR)
    velocities = crossing.V0 * (1 + side * offsets)
    order = np.argsort(velocities)
    position = {int(o): i for i, o in enumerate(order)}  # sorted position of each offset
    orbits, _ = periodic_orbits(model, velocities[order], None, SHOOTING)
    first = perturbation_cycles(ms, velocities[order])
    cycles = harmonic_balance(model, velocities[order])
    chosen = hopf_branch(orbits, [position[s] for s in range(len(NEAR))], out, offsets)
    problems = []
    for step, k in enumerate(chosen):
        if k is None:
            continue
        i = position[step]
        a = float(orbits.amplitude[k, out])
        pert = first.amplitude[first.velocity_index == i][:, out]
        hb = cycles.amplitude[(cycles.velocity_index == i) & cycles.converged][:, out]
        pert_err = float(np.min(np.abs(pert / a - 1))) if pert.size else math.inf
        hb_err = float(np.min(np.abs(hb / a - 1))) if hb.size else math.inf
        if pert_err > 0.10 or hb_err > 0.05:
            problems.append(
                (
                    AmplitudeDisagreement,
                    f"V0 = {crossing.V0!r}, |V - V0| = {offsets[step]:.0e} V0: shooting "
                    f"{a:.6g}, first order {pert} ({pert_err:.1%} off), harmonic balance "
                    f"{hb} ({hb_err:.1%} off)",
                )
            )
    return problems


@pytest.mark.xfail(
    strict=True,
    raises=AmplitudeDisagreement,
    reason="the first-order amplitude's error, growing in proportion to V - V0, passes 10 % "
    "before 1 % of V0 where the branch bends early (harmonic balance up to 19 % off there, on "
    "cycles of order 1), and harmonic balance misses a cycle where the roots of its frequency "
    "polynomial cluster (repeated eigenvalues); 0 to 8 of 30 examples over five seeds, see "
    "the found examples",
)
def test_near_a_supercritical_hopf_point_the_methods_agree() -> None:
    explore(
        "near a Hopf point",
        gears(kinds=("generic", "repeated", "close_pair"), min_coordinates=2),
        check_near_hopf,
        30,
    )


@pytest.mark.parametrize("kind", KINDS)
def test_the_generator_makes_every_kind(kind):
    """Each degenerate family builds (a guard on the strategies themselves)."""
    from hypothesis import find

    gear = find(gears(kinds=(kind,)), lambda g: True, settings=settings(max_examples=5, **COMMON))
    assert gear.kind == kind
    if kind == "free":
        assert np.any(np.abs(np.linalg.eigvals(gear.model.state_matrix(1.0))) < 1e-9)
    if kind == "no_k1":
        assert not gear.model.stiffness_velocity.any()


# --------------------------------------------------------------------------- found examples
# Inputs the properties above found (exact to the last bit), kept as plain tests: a marked one
# fails today as its reason says (a fix turns it into an XPASS, to be unmarked); an unmarked
# one was fixed after it was found and guards the fix.


def _paper_form(k0, k1, d, state: int, c_d: float, output: int) -> Gear:
    n = len(k0)
    names = tuple(f"x{i}" for i in range(n))
    model = ShimmyModel.from_damper(
        np.eye(n), np.array(k0, dtype=float), np.array(k1, dtype=float), np.array(d, dtype=float),
        state, c_d, names, output,
    )  # fmt: skip
    return Gear(model, "found", 1.0, (0.0, 10.0))


def _with_elements(k0, k1, elements, output: int, swept: int | None) -> Gear:
    n = len(k0)
    names = tuple(f"x{i}" for i in range(n))
    model = ShimmyModel(
        np.eye(n), np.array(k0, dtype=float), np.array(k1, dtype=float), tuple(elements), names,
        output, "state-space", swept,
    )  # fmt: skip
    return Gear(model, "found", 1.0, (0.0, 10.0))


def _second_order(c, k, kc, lag: tuple[float, list[float]] | None = None):
    """K0 and K1 of q'' + C q' + K q + V K_c q = 0 (and a lag z' + a z - q0' = 0 fed back
    with weights e into the q equations)."""
    c, k, kc = (np.array(a, dtype=float) for a in (c, k, kc))
    m = c.shape[0]
    n = 2 * m + (lag is not None)
    k0, k1 = np.zeros((n, n)), np.zeros((n, n))
    k0[:m, :m], k0[:m, m : 2 * m], k0[m : 2 * m, :m] = c, k, -np.eye(m)
    k1[:m, m : 2 * m] = kc
    if lag is not None:
        k0[2 * m, 2 * m], k0[2 * m, 0] = lag[0], -1.0
        k0[:m, 2 * m] = lag[1]
    return k0, k1


def _unit(n: int, i: int) -> np.ndarray:
    return np.eye(n)[i]


def _repeated_eigenvalues() -> Gear:
    # four identical modes (C = 0.25 I, K = I), two of them coupled by V K_c
    kc = np.zeros((4, 4))
    kc[0, 2], kc[2, 0] = -1.0, 1.0
    k0, k1 = _second_order(0.25 * np.eye(4), np.eye(4), kc)
    return _paper_form(k0, k1, _unit(8, 0), 0, 1.0, 4)


SEED_59_K0 = [
    [
        0.2269725910056398,
        -0.004737334505490898,
        -0.054466047544278084,
        0.10826257074723789,
        6.012674016891944,
        -2.187977259892308,
        0.8991490948126781,
        -0.12298114813476825,
    ],
    [
        0.01261563730331663,
        0.1300283057713602,
        0.02750143794073346,
        0.05511091347491966,
        -2.187977259892308,
        6.304807272500822,
        -1.560892010448906,
        -2.635189322721086,
    ],
    [
        0.0020641877609732513,
        -0.034397567002328835,
        0.21024462648470132,
        -0.025948982686904057,
        0.8991490948126781,
        -1.560892010448906,
        5.187818099219706,
        2.263431399561579,
    ],
    [
        -0.04335319270387239,
        0.05353218069943993,
        -0.04794498244964817,
        0.0420130735056565,
        -0.12298114813476825,
        -2.635189322721086,
        2.263431399561579,
        4.269428460594162,
    ],
    [-1.0, -0.0, -0.0, -0.0, 0.0, 0.0, 0.0, 0.0],
    [-0.0, -1.0, -0.0, -0.0, 0.0, 0.0, 0.0, 0.0],
    [-0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 0.0, 0.0],
    [-0.0, -0.0, -0.0, -1.0, 0.0, 0.0, 0.0, 0.0],
]
SEED_59_K1 = [
    [
        0.0,
        0.0,
        0.0,
        0.0,
        -0.3931377963267557,
        -0.5255155899222359,
        -0.9926941927634054,
        -0.5322620101157205,
    ],
    [
        0.0,
        0.0,
        0.0,
        0.0,
        0.24089408154715564,
        0.4436404233813138,
        0.5222962678523706,
        -0.12939069681649684,
    ],
    [
        0.0,
        0.0,
        0.0,
        0.0,
        -0.806783290549278,
        -0.34538207546061694,
        -0.5594940873570065,
        0.103966741146861,
    ],
    [
        0.0,
        0.0,
        0.0,
        0.0,
        -0.27010508594559823,
        -0.1593009061382511,
        0.05425865765495819,
        0.4926673176993439,
    ],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
]


def _clustered_roots() -> Gear:
    # four equal modes (C = 0.4 I, K = 1172 I) coupled by V K_c, the damper on q2'
    kc = [
        [-4.768371584e-05, -0.004, 136.92571645804367, 2.1400301387567158e-278],
        [240.62946507620177, 195.84815791983496, -2.384185791015625e-05, 215.09873349026324],
        [-326.4989518740453, -308.5534914158206, 85.32019590052657, 5.714302696710858e-87],
        [119.41034051518899, -6.691233588141796e-38, -219.91675616648075, -322.60344580156686],
    ]
    k0, k1 = _second_order(0.4 * np.eye(4), 1172.3577781157298 * np.eye(4), kc)
    d = [0.10943455931807367, 0.8994237856646006, -1.0, 1e-12, 0.0, 0.0, 0.0, 0.0]
    return _paper_form(k0, k1, d, 2, 1.0, 6)


def _early_bend() -> Gear:
    d = [-0.42840766328508373, -0.8805938251866157, 1.0, 0.5541597546342547, 0, 0, 0, 0]
    return _paper_form(SEED_59_K0, SEED_59_K1, d, 2, 0.1926449578235611, 6)


def _freeplay_orbit() -> Gear:
    kc = np.zeros((3, 3))
    kc[0, 1], kc[1, 2] = -1.0, 1.0
    k0, k1 = _second_order(0.25 * np.eye(3), np.eye(3), kc, lag=(1.0, [0.0, 0.0, 0.0]))
    elements = [
        Element("damper", "quadratic_damper", {"coefficient": 1.0}, _unit(7, 0), _unit(7, 0)),
        Element("e0", "freeplay", {"stiffness": 1.0, "gap": 0.03125}, _unit(7, 0), _unit(7, 2)),
    ]
    return _with_elements(k0, k1, elements, 3, None)


def _strongly_unstable_orbit() -> Gear:
    kc = np.zeros((3, 3))
    kc[0, 1] = 1.0
    k0, k1 = _second_order(0.25 * np.eye(3), [[2, 0, 0], [0, 0, 1], [0, 1, 0]], kc)
    elements = [
        Element("damper", "quadratic_damper", {"coefficient": 1.0}, _unit(6, 0), _unit(6, 0)),
        Element("e0", "cubic", {"coefficient": 1.0}, _unit(6, 0), _unit(6, 1)),
    ]
    return _with_elements(k0, k1, elements, 3, None)


def _free_coordinate_with_cubic() -> Gear:
    kc = np.zeros((2, 2))
    kc[0, 0], kc[1, 0] = 1.0, -1.0
    k0, k1 = _second_order(0.25 * np.eye(2), np.zeros((2, 2)), kc, lag=(1.0, [0.0, 0.0]))
    elements = [
        Element("damper", "quadratic_damper", {"coefficient": 10.0}, _unit(5, 0), _unit(5, 0)),
        Element("e0", "cubic", {"coefficient": 1.0}, _unit(5, 3), _unit(5, 0)),
    ]
    return _with_elements(k0, k1, elements, 2, None)


def _spurious_tiny_cycles() -> Gear:
    k0 = [
        [0.12219203422435694, 0.0, 7.609799241264679e-108, 0.0, 0.0, 0.0],
        [3.256933801211716e-21, 0.07702030090163056, 0.047158044999336936, 0.0,
         1.044831060387344, 0.38157389952615894],
        [-0.04864922375225968, 0.028225119875069305, 0.33013596829705755, 0.0,
         0.38157389952615894, 0.5791591532486153],
        [-1.0, -0.0, -0.0, 0.0, 0.0, 0.0],
        [-0.0, -1.0, -0.0, 0.0, 0.0, 0.0],
        [-0.0, -0.0, -1.0, 0.0, 0.0, 0.0],
    ]  # fmt: skip
    k1 = np.zeros((6, 6))
    k1[1, 4], k1[2, 5] = 0.3250506488900884, -0.7112146368717374
    damper_out = [1.0, -3.2117330551871647e-292, 0.6734102120021719, 0.0, 0.0, 0.0]
    cubic_in = [1.0, 6.05882399941332e-93, -0.3634863661492814, -0.7042285336040748,
                0.38807306914009687, -0.0]  # fmt: skip
    elements = [
        Element("damper", "quadratic_damper", {"coefficient": 1.0}, _unit(6, 0), damper_out),
        Element("e0", "cubic", {"coefficient": 1.0}, cubic_in, [1.0, 1e-13, 0, 0, 0, 0]),
    ]
    return _with_elements(k0, k1, elements, 3, None)


def _three_elements() -> Gear:
    """A quadratic damper, a power damper and a saturating spring (found by the harmonic
    balance property with SHIMMY_RANDOM=1)."""
    model = ShimmyModel(
        np.array([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]),
        np.array([[1.9082179638918653, 0.0, 0.0, 714.2126633096518, 0.0, 0.0, 200.0], [0.0, 1.9082179638918653, 0.0, 0.0, 714.2126633096518, 0.0, 9.536832457647108e-255], [0.0, 0.0, 1.9082179638918653, 0.0, 0.0, 714.2126633096518, 20.313025107437042], [-1.0, -0.0, -0.0, 0.0, 0.0, 0.0, 0.0], [-0.0, -1.0, -0.0, 0.0, 0.0, 0.0, 0.0], [-0.0, -0.0, -1.0, 0.0, 0.0, 0.0, 0.0], [-20.0, 0.0, 0.0, 0.0, 0.0, 0.0, 29.90232478263264]]),
        np.array([[0.0, 0.0, 0.0, 14252.596235785253, 32000.0, -18637.40018238358, 0.0], [0.0, 0.0, 0.0, -18140.859256810392, 3144.8966883366134, -7.881351585364527e-212, 0.0], [0.0, 0.0, 0.0, 27762.038412985054, -21733.82507852849, 40000.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]),
        (
            Element('damper', 'quadratic_damper', {'coefficient': 0.3280129141216057}, np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]), np.array([0.09330064083170186, -1.0, 0.2507789247257157, 0.0, 0.0, 0.0, 0.0])),
            Element('e0', 'power_damper', {'coefficient': 0.99, 'exponent': 2.833132393345034}, np.array([0.8920107065444558, 0.3882977306742428, 1.0, -2.3844870690722793e-279, -0.4707062816215929, 0.039317446148412705, 2.220446049250313e-16]), np.array([1.0, -0.462508463169358, 0.6927465066287954, 0.0, 0.0, 0.0, 0.0])),
            Element('e1', 'saturation', {'force': 399.99600000000004, 'stiffness': 155.8091741903291}, np.array([0.6432991784483431, -0.9999999999999999, -0.3247069666380641, -2.684881205471563e-130, -0.2583912133691978, -9.395162957238033e-296, 1.0]), np.array([1.0, -0.8398391017971854, -0.8600299506048983, 0.0, 0.0, 0.0, 0.0])),
        ),
        ('q0_dot', 'q1_dot', 'q2_dot', 'q0', 'q1', 'q2', 'z'), 4, 'state-space', None,
    )  # fmt: skip
    return Gear(model, "found", 0.01, (0.0, 0.1))


def check_cycle_contract(gear: Gear, velocities: tuple[float, ...]) -> list:
    """Harmonic balance's converged cycles have a frequency > 0 and finite amplitudes."""
    cycles = harmonic_balance(gear.model, np.asarray(velocities, dtype=float))
    bad = cycles.converged & ~(np.isfinite(cycles.amplitude).all(axis=1) & (cycles.omega > 0))
    return [
        (StrayError, f"harmonic balance: a converged cycle at V = {v!r} with omega = {w!r}, "
                     f"amplitudes {a.tolist()}")
        for v, w, a in zip(cycles.velocity[bad], cycles.omega[bad], cycles.amplitude[bad], strict=True)
    ]  # fmt: skip


def _static_divergence() -> Gear:
    """K1 = 0 and a real eigenvalue of +24 at every V (found by the paper-form property)."""
    k0 = [
        [3.000836500071679, -1.8451900834230566, 1.80637619964482e-199, 345.6904205015183,
         1.7621316629559142e-180],
        [9.341279591679098e-284, 4.845813661184412, 345.6904205015183, -538.5091324655106,
         -2.046879078915742],
        [-1.0, -0.0, 0.0, 0.0, 0.0],
        [-0.0, -1.0, 0.0, 0.0, 0.0],
        [-20.0, 0.0, 0.0, 0.0, 32.282894323384525],
    ]  # fmt: skip
    d = [7.105623850939039e-125, 0.5, 0.0, 0.0, 0.0]
    gear = _paper_form(k0, np.zeros((5, 5)), d, 1, 14.732739989348383, 3)
    return Gear(gear.model, "found", 100.0, (0.0, 1000.0))


FOUND = [
    # found, and fixed since: harmonic balance found no cycle at V = V0 (1 + 1e-4) = 0.250025,
    # where shooting (5.89075e-05) and the first order (5.89049e-05) agree (its polynomial is
    # now built in s / rho): a regression test now
    pytest.param(
        _repeated_eigenvalues, check_near_hopf, AmplitudeDisagreement,
        id="harmonic-balance-misses-the-cycle-next-to-V0-repeated-eigenvalues",
    ),
    pytest.param(
        _clustered_roots, check_near_hopf, AmplitudeDisagreement,
        marks=pytest.mark.xfail(strict=True, raises=AmplitudeDisagreement, reason=(
            "seven roots of the frequency polynomial lie within 3 % of Omega0^2 (eight states, "
            "four equal modes), which its companion matrix gives only to ~1e-2, as complex "
            "pairs: harmonic balance finds no cycle at V = V0 (1 + 2e-3) = 0.0902816, where "
            "shooting (5.08155e-05) and the first order (5.06949e-05) agree; at 1e-4, 5e-3 and "
            "1e-2 V0 it agrees with shooting to 1e-5")),
        id="harmonic-balance-misses-a-cycle-where-its-polynomial-roots-cluster",
    ),
    pytest.param(
        _early_bend, check_near_hopf, AmplitudeDisagreement,
        marks=pytest.mark.xfail(strict=True, raises=AmplitudeDisagreement, reason=(
            "the branch bends within 1 % of V0 = 2.02196: the first order is 15 % low at "
            "2e-3 V0 and 41 % at 5e-3, harmonic balance 15 % low at 5e-3")),
        id="near-V0-the-branch-bends-first-order-and-harmonic-balance-off",
    ),
    # freeplay: of the two orbits at V = 7 one had its trivial multiplier 1.8e-2 from 1 and
    # missed its start by 1.8e-4 under DOP853 until RK4 steps were split at the kinks
    pytest.param(
        _freeplay_orbit, partial(check_orbits, velocities=(7.0,)), NotPeriodic,
        id="freeplay-orbit-trivial-multiplier-1-percent-off",
    ),
    pytest.param(
        _strongly_unstable_orbit, check_orbits, NotPeriodic,
        marks=pytest.mark.xfail(strict=True, raises=NotPeriodic, reason=(
            "an orbit with a Floquet multiplier of 996 (V = 2.5) misses its start by 1.8e-4 "
            "of its size under DOP853 (1.2e-5 at 128 steps per period)")),
        id="strongly-unstable-orbit-misses-its-start",
    ),
    pytest.param(
        _free_coordinate_with_cubic, check_orbits, NotPeriodic,
        marks=pytest.mark.xfail(strict=True, raises=NotPeriodic, reason=(
            "a free coordinate held by a cubic spring: the orbit at V = 7 misses its start by "
            "2.7e-4 and its trivial multiplier is 0.975 (DOP853: 1.004)")),
        id="free-coordinate-cubic-orbit-trivial-multiplier-0.975",
    ),
    # found, and fixed since (a6a9b95): a regression test now
    pytest.param(
        _spurious_tiny_cycles, partial(check_harmonic_balance, velocities=(2.5,)),
        OffHarmonicBalance,
id="harmonic-balance-spurious-converged-cycles-of-amplitude-1e-304",
    ),
    # found, and fixed since (a6a9b95): a regression test now
    pytest.param(
        _three_elements, partial(check_harmonic_balance, velocities=(0.018724381727637865,)),
        OffHarmonicBalance,
id="harmonic-balance-converged-cycles-off-its-equations-three-elements",
    ),
    # found, and fixed since: harmonic balance kept Omega = 0 (a root of every odd frequency
    # polynomial) as a converged cycle of amplitude 2e60 on a statically divergent gear
    pytest.param(
        _static_divergence, partial(check_cycle_contract, velocities=(1.0, 250.0, 700.0)),
        StrayError,
        id="harmonic-balance-cycle-of-frequency-0-amplitude-2e60",
    ),
]  # fmt: skip


@pytest.mark.parametrize(("build", "check", "kind"), FOUND)
def test_found_examples(build, check, kind) -> None:
    gear = build()
    problems = examine(gear, check)
    if problems:
        kinds = {k for k, _ in problems}
        more = f"\n... and {len(problems) - 5} more" if len(problems) > 5 else ""
        raise (kinds.pop() if len(kinds) == 1 else PropertyViolations)(
            "\n".join(message for _, message in problems[:5]) + more
        )
