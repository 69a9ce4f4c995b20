"""Special points of ``shimmy continue`` (issue #13: "located, not bracketed: ... each with V
to 1e-6 relative") against an independent reference: DOP853 shooting on the variational
equations of the full nonlinear model, read from the config text (tests/reference_orbits.py),
each point located by its own root-finder (Brent's method in V on |kappa| - 1 for NS and PD,
the extremum of V along the branch for LP). Expected values come from that computation or a
closed form, never from shimmy's output; shimmy's solvers only supply a starting guess.

On the branch's RK4 map (64 steps per period) the located V was off the ODE's by 1.0e-6 (the
subcritical fold) and 1.2e-5 to 1.7e-5 (the NS and PD points): RK4's own damping of the
crossing mode. Points are now located on 8 times the steps (continuation.LOCATE_REFINEMENT)
and meet 1e-6, as does configs/pivot_freeplay.toml's fold near 17 in/s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shimmy_cli.models.build import load_model
from shimmy_cli.solvers.shooting import ShootingSettings, periodic_orbits
from shimmy_cli.studies.diagram import DiagramSettings, one_parameter_diagram
from tests.conftest import CONFIGS
from tests.reference_orbits import Reference, Tracker, bp_test, fold, ns_test

DATA = Path(__file__).resolve().parent / "data"
DECOUPLED = DATA / "decoupled_flutter_modes.toml"
COUPLED = DATA / "two_flutter_modes.toml"
PERIOD_DOUBLING = DATA / "period_doubling.toml"
SUBCRITICAL = CONFIGS / "subcritical.toml"
FREEPLAY = CONFIGS / "pivot_freeplay.toml"
RANGES = {DECOUPLED: (0.1, 4.0), COUPLED: (0.1, 4.0), PERIOD_DOUBLING: (0.1, 4.0)}
RANGES[SUBCRITICAL] = (0.1, 5.0)
RANGES[FREEPLAY] = (1.0, 10000.0)

_diagrams: dict = {}


def shimmy_points(path: Path, steps_per_period: int | None = None) -> list[dict]:
    """shimmy's special points on the cycle branches (not the rest state's HB/BP)."""
    key = (path, steps_per_period)
    if key not in _diagrams:
        _, model = load_model(path)
        settings = DiagramSettings()
        if steps_per_period:
            settings = DiagramSettings(shooting=ShootingSettings(steps_per_period=steps_per_period))
        rows, special = one_parameter_diagram(model, RANGES[path], settings)
        _diagrams[key] = [s for s in special if s["branch"] > 0 and s["label"] != "HB"]
        _diagrams[key, "rows"] = rows
    return _diagrams[key]


def first_mode_orbit(path: Path, v: float, state: int = 2):
    """The reference's orbit at V = v on the branch whose ``state`` amplitude is largest
    (shooting's orbits there as the guess)."""
    ref = Reference.from_config(path)
    _, model = load_model(path)
    orbits, _ = periodic_orbits(model, np.array([v]))
    k = int(np.nanargmax(np.where(orbits.converged, orbits.amplitude[:, state], -1.0)))
    return ref, ref.shoot(v, orbits.initial_state[k], float(orbits.period[k]))


_references: dict = {}


def reference_crossing(path: Path, test, lo: float, hi: float, start: float):
    if (path, test) not in _references:
        ref, orbit = first_mode_orbit(path, start)
        _references[path, test] = (ref, *Tracker(ref, orbit).crossing(test, lo, hi))
    return _references[path, test]


def reference_subcritical_fold() -> float:
    if SUBCRITICAL not in _references:
        ref, _ = first_mode_orbit(SUBCRITICAL, 1.5, state=0)
        _, model = load_model(SUBCRITICAL)
        orbits, _ = periodic_orbits(model, np.array([1.5]))
        big = [ref.shoot(1.5, x, t) for x, t, ok in
               zip(orbits.initial_state, orbits.period, orbits.converged, strict=True) if ok]  # fmt: skip
        a = sorted(o.x0[2] for o in big)  # q1(0) of the two: the fold lies between them
        assert len(a) == 2
        _references[SUBCRITICAL] = fold(ref, big[0], 2, (a[0], a[1]))[0]
    return _references[SUBCRITICAL]


# --------------------------------------------------------------------------- the reference


def test_the_reference_finds_the_closed_form_torus_point():
    # decoupled modes: the second mode's multipliers are -exp(lambda T / 2) on the first
    # mode's cycle, on the unit circle where its damping 0.2 - 0.1 V vanishes: V = 2
    _, v, orbit = reference_crossing(DECOUPLED, ns_test, 1.5, 3.0, 1.8)
    assert v == pytest.approx(2.0, rel=1e-9)
    sigma = -(0.2 - 0.1 * v) / 2
    omega = np.sqrt(3.0 - sigma**2)
    expected = -np.exp((sigma + 1j * omega) * orbit.period / 2)
    k = orbit.nontrivial
    assert np.min(np.abs(k - expected)) <= 1e-8
    assert orbit.residual <= 1e-9


def test_the_reference_fold_is_a_fold_by_a_scan():
    # natural-parameter shooting 1e-7 either side: two orbits above, none below
    v_lp = reference_subcritical_fold()
    ref, orbit = first_mode_orbit(SUBCRITICAL, 1.5, state=0)
    tracker = Tracker(ref, orbit)
    for v in (1.48, 1.473, v_lp * (1 + 1e-5), v_lp * (1 + 1e-7)):
        above = tracker.at(v)
    with pytest.raises(RuntimeError):
        tracker.at(v_lp * (1 - 1e-7))
    assert above.V == pytest.approx(v_lp, rel=2e-7)


# --------------------------------------------------------------------------- the labels


@pytest.mark.parametrize(
    "path, labels", [(DECOUPLED, ["NS"]), (COUPLED, ["NS"]), (PERIOD_DOUBLING, ["PD"])]
)
def test_shimmy_labels_the_torus_and_period_doubling_points(path, labels):
    assert [s["label"] for s in shimmy_points(path)] == labels


def test_the_period_doubling_pair_is_at_plus_minus_i():
    # what makes the point of period_doubling.toml a PD: the crossing pair of half-period
    # multipliers at +-i (full-period multipliers -1), by the reference, where it crosses
    *_, orbit = reference_crossing(PERIOD_DOUBLING, ns_test, 2.0, 3.0, 2.2)
    k = orbit.nontrivial
    k = k[np.abs(k.imag) > 1e-9]
    assert np.abs(np.abs(k) - 1).max() <= 1e-9
    assert np.abs(np.abs(np.angle(k)) - np.pi / 2).max() <= 1e-6
    assert np.abs(k**2 + 1).max() <= 1e-6


def test_the_coupled_torus_point_is_not_a_resonance():
    *_, orbit = reference_crossing(COUPLED, ns_test, 2.0, 2.4, 2.1)
    k = orbit.nontrivial
    k = k[np.abs(k.imag) > 1e-9]
    assert k.size == 2 and 0.5 < abs(np.angle(k[0])) - np.pi / 2 < 1.0  # 2.37 rad
    assert abs(bp_test(orbit)) > 0.1 or np.isnan(bp_test(orbit))


# --------------------------------------------------------------------------- V to 1e-6


def test_ns_at_its_closed_form_to_1e_6():
    (ns,) = shimmy_points(DECOUPLED)
    assert ns["V"] == pytest.approx(2.0, rel=1e-6)


def test_coupled_ns_against_dop853_to_1e_6():
    _, v, _ = reference_crossing(COUPLED, ns_test, 2.0, 2.4, 2.1)
    (ns,) = shimmy_points(COUPLED)
    assert ns["V"] == pytest.approx(v, rel=1e-6)


def test_pd_against_dop853_to_1e_6():
    _, v, _ = reference_crossing(PERIOD_DOUBLING, ns_test, 2.0, 3.0, 2.2)
    (pd,) = shimmy_points(PERIOD_DOUBLING)
    assert pd["V"] == pytest.approx(v, rel=1e-6)


def test_subcritical_fold_against_dop853_to_1e_6():
    (lp,) = shimmy_points(SUBCRITICAL)
    assert lp["label"] == "LP"
    assert lp["V"] == pytest.approx(reference_subcritical_fold(), rel=1e-6)


@pytest.mark.parametrize("path", [DECOUPLED, SUBCRITICAL])
def test_with_256_steps_per_period_the_points_are_within_1e_6(path):
    # the locator itself is fine: on a finer RK4 map the points meet the 1e-6
    (point,) = shimmy_points(path, steps_per_period=256)
    expected = 2.0 if path == DECOUPLED else reference_subcritical_fold()
    assert point["V"] == pytest.approx(expected, rel=1e-6)


# --------------------------------------------------------------------------- pivot freeplay


_freeplay: dict = {}


def freeplay_branch() -> dict:
    """The reference's branch of configs/pivot_freeplay.toml below 200 in/s, parametrized by
    its period (monotone there, where V folds), and its fold."""
    if not _freeplay:
        ref, orbit = first_mode_orbit(FREEPLAY, 200.0, state=1)
        out = [orbit]
        for t in np.arange(0.068, 0.4101, 0.004):
            a, b = out[-2:] if len(out) > 1 else (out[-1], out[-1])
            r = (t - b.period) / (b.period - a.period) if b is not a else 0.0
            out.append(ref.shoot(b.V + r * (b.V - a.V), b.x0 + r * (b.x0 - a.x0), t, "period"))
        i = int(np.argmin([o.V for o in out]))
        v_lp, _, at_lp = fold(ref, out[i], "period", (out[i - 1].period, out[i + 1].period))
        _freeplay.update(ref=ref, orbits=out, fold=v_lp, at_fold=at_lp)
    return _freeplay


def test_freeplay_reference_branch_has_one_fold_and_no_symmetry_breaking():
    branch = freeplay_branch()
    orbits = branch["orbits"]
    v = np.array([o.V for o in orbits])
    i = int(np.argmin(v))
    # V falls monotonically from 200 in/s to one fold near 17.0 in/s, then turns
    assert np.all(np.diff(v[: i + 1]) < 0) and np.all(np.diff(v[i:]) > 0) and i < len(v) - 2
    assert 16.9 < branch["fold"] < 17.1
    assert branch["fold"] <= v.min()
    # stable all the way down (the largest nontrivial |kappa| < 1), no multiplier near -1
    assert max(np.abs(o.nontrivial).max() for o in orbits[:i]) < 1.0
    assert min(o.nontrivial.real.min() for o in orbits) > -0.95
    # at the fold the nontrivial real multiplier is at +1
    assert np.abs(branch["at_fold"].nontrivial - 1).min() <= 2e-3


def test_freeplay_reference_branch_above_200_has_no_special_point():
    # from 200 in/s towards the restabilizing Hopf point (6177.8 in/s), by natural parameter
    ref, orbit = first_mode_orbit(FREEPLAY, 200.0, state=1)
    tracker = Tracker(ref, orbit)
    for v in np.geomspace(200.0, 5000.0, 50)[1:]:
        o = tracker.at(v)
        k = o.nontrivial
        assert np.abs(k).max() < 1.0, v  # stable: no LP, BP, PD or NS crossed
    assert np.abs(k).max() > 0.8  # and nearly neutral towards the Hopf point


def test_freeplay_special_points_against_dop853():
    # the DOP853 reference (kinks as events) has one LP at 16.99607 in/s and no BP; RK4 steps
    # split at the kinks give the same orbits. dG/dV's difference step is relative to the
    # point's own V (a step fixed at the branch's start, 6,178 in/s, was 36 ppm of V near the
    # fold: Newton converged linearly there, crawled, and the branch ended before the fold)
    branch = freeplay_branch()
    points = shimmy_points(FREEPLAY)
    assert [s["label"] for s in points] == ["LP"]
    assert points[0]["V"] == pytest.approx(branch["fold"], rel=1e-6)
    # traced through it: stable down to the fold, unstable past it, with V rising again
    cycle = [r for r in _diagrams[(FREEPLAY, None), "rows"] if r["branch"] == 1 and not r["label"]]
    rising = [i for i in range(2, len(cycle)) if cycle[i]["V"] > cycle[i - 1]["V"]]
    assert rising, "V never rises again: the branch does not pass the fold"
    at = rising[0] - 1
    assert {r["stability"] for r in cycle[: at - 1]} == {"stable"}
    assert {r["stability"] for r in cycle[at + 1 :]} == {"unstable"}
    assert len(cycle) - at > 10 and cycle[-1]["V"] > points[0]["V"] * (1 + 1e-3)


def test_a_hopf_point_of_a_rest_state_already_unstable_starts_its_own_branch():
    # the second mode's pair crosses near V = 1.99 while the first is unstable: the stability
    # margin does not change sign there, the count of unstable eigenvalues does (2 -> 4)
    from scipy.optimize import brentq

    _, model = load_model(COUPLED)
    rows, special = one_parameter_diagram(model, RANGES[COUPLED])
    hb = sorted(s["V"] for s in special if s["label"] == "HB" and s["branch"] == 0)

    def real_part(v: float, k: int) -> float:  # the k-th largest, from the matrices alone
        a = -np.linalg.solve(model.mass, model.stiffness + v * model.stiffness_velocity)
        return float(np.sort(np.linalg.eigvals(a).real)[::-1][k])

    expected = [brentq(real_part, 0.5, 1.5, args=(0,), xtol=1e-14),
                brentq(real_part, 1.5, 2.5, args=(2,), xtol=1e-14)]  # fmt: skip
    assert hb == pytest.approx(expected, rel=1e-10)
    second = [r for r in rows if r["kind"] == "cycle" and r["branch"] == 2 and r["label"] == ""]
    assert len(second) > 5 and min(r["V"] for r in second) > expected[1]
    assert {r["stability"] for r in second} == {"unstable"}  # born on an unstable rest state


@pytest.mark.parametrize("v", [60.0, 200.0, 1000.0, 5000.0])
def test_orbits_and_multipliers_of_freeplay_against_dop853(v):
    # RK4 steps that straddle freeplay's kinks are split where the input crosses them, each
    # part with the law held on its side: a straddled step had put the largest multiplier
    # up to 27 % off (0.789 for 0.622 at V = 100) and the amplitudes 3e-4
    _, model = load_model(FREEPLAY)
    ref = Reference.from_config(FREEPLAY)
    orbits, _ = periodic_orbits(model, np.array([v]))
    k = int(np.flatnonzero(orbits.converged)[0])
    orbit = ref.shoot(v, orbits.initial_state[k], float(orbits.period[k]))
    assert orbits.floquet_max[k] == pytest.approx(np.abs(orbit.nontrivial).max() ** 2, rel=1e-5)
    np.testing.assert_allclose(orbits.amplitude[k], ref.amplitude(orbit), rtol=1e-6)
