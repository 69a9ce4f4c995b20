"""shimmy continue: branches through folds, special points located, the Hopf and fold curves
in two parameters; against a fine natural-parameter scan, the sweep's shooting, and Re gamma."""

from __future__ import annotations

import json
import signal

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shimmy_cli.cli import main as app
from shimmy_cli.io.table import read_metadata
from shimmy_cli.models.build import load_model
from shimmy_cli.solvers.shooting import periodic_orbits
from shimmy_cli.studies.diagram import one_parameter_diagram
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS
from tests.test_special_points import reference_subcritical_fold

runner = CliRunner()


@pytest.fixture(scope="module")
def subcritical():
    _, model = load_model(CONFIGS / "subcritical.toml")
    rows, special = one_parameter_diagram(model, (0.1, 5.0))
    return model, pd.DataFrame(rows), special


def test_the_subcritical_fold_is_located_against_a_fine_scan_and_the_turning(subcritical):
    model, frame, special = subcritical
    (lp,) = [s for s in special if s.get("label") == "LP"]
    v_lp = lp["V"]
    assert 1.45 < v_lp < 1.5  # where the sweep's grid brackets it
    # a fine natural-parameter scan by shooting: two orbits just above the fold, none below
    eps = 1e-6 * v_lp
    above, _ = periodic_orbits(model, np.array([v_lp + 2 * eps]))
    below, _ = periodic_orbits(model, np.array([v_lp - 2 * eps]))
    small = lambda o: np.sum(o.converged & (o.amplitude[:, 2] < 2.0))  # noqa: E731
    assert small(above) == 2  # the unstable and the stable cycle near the fold
    assert small(below) == 0
    # the turning of the branch: V along the branch never goes below the fold, and the
    # parabola through the three lowest branch points has its vertex at the fold
    cycle = frame[(frame["kind"] == "cycle") & (frame["label"] == "")].reset_index(drop=True)
    assert cycle["V"].min() >= v_lp - 1e-9
    i = int(cycle["V"].idxmin())
    a = cycle["amp_q1"].to_numpy()[i - 1 : i + 2]
    v = cycle["V"].to_numpy()[i - 1 : i + 2]
    c2, c1, _ = np.polyfit(a, v, 2)
    assert -c1 / (2 * c2) == pytest.approx(lp["amplitude"][2], rel=0.05)
    # the stable and the unstable part meet there
    stab = cycle["stability"].to_numpy()
    assert {"stable", "unstable"} <= set(stab[max(i - 3, 0) : i + 4])


def test_branch_amplitudes_equal_the_sweeps_shooting():
    _, model = load_model(CONFIGS / "nose_gear.toml")
    rows, _ = one_parameter_diagram(model, (1.0, 10000.0))
    frame = pd.DataFrame(rows)
    cycle = frame[(frame["kind"] == "cycle") & (frame["label"] == "")]
    assert cycle["V"].min() < 200 and cycle["V"].max() > 5000  # from one Hopf point to the other
    sample = cycle.iloc[[3, len(cycle) // 3, len(cycle) // 2, 2 * len(cycle) // 3]]
    orbits, _ = periodic_orbits(model, np.sort(sample["V"].to_numpy()))
    got = sample.sort_values("V")[[f"amp_{s}" for s in model.states]].to_numpy()
    np.testing.assert_allclose(got, orbits.amplitude, rtol=1e-6)
    # one branch joins the two Hopf points: the table says so with an HB row at each end
    labels = frame[frame["kind"] == "cycle"]["label"].tolist()
    assert labels[0] == "HB" and labels[-1] == "HB" and frame["branch"].max() == 1


def test_the_gh_point_is_where_re_gamma_crosses_zero(tmp_path):
    out = tmp_path / "bautin.parquet"
    r = runner.invoke(app, ["continue", str(CONFIGS / "bautin.toml"), "-o", str(out)])
    assert r.exit_code == 0, r.stderr
    table = pd.read_parquet(out)
    meta = read_metadata(out)
    assert meta["table"] == "continuation" and meta["second"] == "d2"
    (gh,) = [s for s in meta["special_points"] if s["label"] == "GH"]
    # gamma is linear in d2 (the damper's first harmonic is): its zero from two critical-speed runs
    gammas = []
    for d2 in (0.0, 1.0):
        text = (CONFIGS / "bautin.toml").read_text().replace("d2 = -1.0\n", f"d2 = {d2}\n")
        text = text.replace("[sweep.parameters]\nd2 = { start = -2.0, stop = 0.0, num = 21 }\n", "")
        config = tmp_path / f"b{d2}.toml"
        config.write_text(text)
        report = json.loads(runner.invoke(app, ["critical-speed", str(config), "--json"]).stdout)
        gammas.append(report["crossings"][0]["gamma"][0])
    zero = -gammas[0] / (gammas[1] - gammas[0])
    assert gh["d2"] == pytest.approx(zero, rel=1e-8)
    # the fold curve leaves the GH point tangent to the Hopf line: V0 - V_LP ~ (d2 - d2_GH)^2
    fold = table[(table["kind"] == "fold") & (table["label"] == "LP")].sort_values("d2")
    v0 = table[(table["kind"] == "hopf") & (table["label"] == "")]["V"].iloc[0]
    dp = fold["d2"].to_numpy()[:3] - gh["d2"]
    dv = v0 - fold["V"].to_numpy()[:3]
    slope = np.polyfit(np.log(dp), np.log(dv), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.15)
    assert np.all(fold["V"] < v0)  # a large disturbance starts shimmy below V0 there


def test_plot_draws_both_kinds_of_diagram(tmp_path):
    for config in ("subcritical.toml", "bautin.toml"):
        out = tmp_path / f"{config}.parquet"
        assert (
            runner.invoke(app, ["continue", str(CONFIGS / config), "-o", str(out), "-q"]).exit_code
            == 0
        )
        picture = tmp_path / f"{config}.png"
        r = runner.invoke(app, ["plot", str(out), "-o", str(picture)])
        assert r.exit_code == 0, r.stderr
        assert picture.stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--second", "pivot_dampng"], "did you mean 'pivot_damping'?"),
        (["--second-range", "3,1"], "--second-range"),
        (["--second", "pivot_damping", "--second-range", "-inf,1"], "expected finite low,high"),
        (["--second", "pivot_damping", "--second-range", "-1e400,0"], "expected finite low,high"),
        (["--second", "pivot_damping", "--second-range", "-1e308,1e308"], "expected finite"),
    ],
)
def test_bad_continue_arguments(tmp_path, args, expected):
    r = runner.invoke(
        app, ["continue", str(CONFIGS / "nose_gear.toml"), "-o", str(tmp_path / "d.csv"), *args]
    )
    assert r.exit_code == 2
    assert expected in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "d.csv").exists()


def test_a_second_range_whose_span_overflows_is_refused_by_name(tmp_path):
    config = tmp_path / "g.toml"
    config.write_text(
        (CONFIGS / "bautin.toml")
        .read_text()
        .replace("[continuation]\n", "[continuation]\nsecond_range = [-1e308, 1e308]\n")
    )
    r = runner.invoke(app, ["continue", str(config), "-o", str(tmp_path / "d.csv")])
    assert r.exit_code == 2, r.stderr
    assert "continuation.second_range" in r.stderr and "finite" in r.stderr
    assert "not a parameter" not in r.stderr


def test_a_second_range_from_a_one_value_grid_says_where_it_came_from(tmp_path):
    config = tmp_path / "g.toml"
    text = (CONFIGS / "bautin.toml").read_text()
    assert "d2 = { start = -2.0, stop = 0.0, num = 21 }" in text
    config.write_text(text.replace("d2 = { start = -2.0, stop = 0.0, num = 21 }", "d2 = [-1.0]"))
    r = runner.invoke(app, ["continue", str(config), "-o", str(tmp_path / "d.csv")])
    assert r.exit_code == 2, r.stderr
    assert "the range of 'd2' from the study's grid sweep.parameters.d2: expected" in r.stderr


def test_folds_not_found_have_no_amplitude_and_say_where(tmp_path):
    # just past the Bautin point (d2 = -1.22019) the branches show no fold within the range
    config = tmp_path / "g.toml"
    config.write_text(
        (CONFIGS / "bautin.toml")
        .read_text()
        .replace("[continuation]\n", "[continuation]\nsecond_range = [-1.2202, -1.2201]\n")
    )
    out = tmp_path / "d.csv"
    r = runner.invoke(app, ["continue", str(config), "-o", str(out)])
    assert r.exit_code == 0, r.stderr
    table = pd.read_csv(out)
    lost = table[(table["kind"] == "fold") & (table["status"] == "not_converged")]
    assert len(lost) > 0
    amplitudes = lost[[c for c in table.columns if c.startswith("amp_")]].to_numpy()
    assert np.isnan(amplitudes).all() and lost["V"].isna().all()  # as a sweep's failed rows
    for d2 in lost["d2"]:
        assert f"no fold at d2 = {d2:.6g}: the cycle branch showed no fold" in r.stderr
    assert "stops at V = nan" not in r.stderr


def test_a_range_without_a_hopf_point_is_refused(tmp_path):
    config = tmp_path / "g.toml"
    config.write_text(
        (CONFIGS / "nose_gear.toml").read_text()
        + "\n[continuation]\nvelocity_range = [1.0, 150.0]\n"
    )
    r = runner.invoke(app, ["continue", str(config), "-o", str(tmp_path / "d.csv")])
    assert r.exit_code == 2
    assert "no Hopf point in V = [1, 150]" in r.stderr
    assert not (tmp_path / "d.csv").exists()


def test_a_branch_without_its_hopf_point_starts_from_a_given_cycle(tmp_path):
    # the range leaves out V0 = 1.978: the branch is found from the cycles shooting finds at
    # V = 1.8, both of which lie on it (the unstable and the stable one, joined by the fold)
    text = (
        (CONFIGS / "subcritical.toml")
        .read_text()
        .replace(
            "[critical_speed]",
            "[continuation]\nvelocity_range = [0.1, 1.9]\nstart_velocities = [1.8]\n\n[critical_speed]",
        )
    )
    config = tmp_path / "iso.toml"
    config.write_text(text)
    out = tmp_path / "iso.parquet"
    r = runner.invoke(app, ["continue", str(config), "-o", str(out)])
    assert r.exit_code == 0, r.stderr
    table = pd.read_parquet(out)
    cycle = table[table["kind"] == "cycle"]
    assert cycle["branch"].nunique() == 1  # one branch, not one per cycle found at 1.8
    (lp,) = cycle[cycle["label"] == "LP"]["V"]
    assert lp == pytest.approx(reference_subcritical_fold(), rel=1e-6)  # DOP853's fold
    assert cycle["V"].max() <= 1.9 + 1e-9 and set(cycle["stability"].dropna()) == {
        "stable",
        "unstable",
    }


def test_a_start_velocity_outside_the_range_is_refused_by_name(tmp_path):
    text = (
        (CONFIGS / "subcritical.toml")
        .read_text()
        .replace(
            "[critical_speed]",
            "[continuation]\nvelocity_range = [0.1, 1.9]\nstart_velocities = [1.8, 2.5]\n\n[critical_speed]",
        )
    )
    config = tmp_path / "iso.toml"
    config.write_text(text)
    r = runner.invoke(app, ["continue", str(config), "-o", str(tmp_path / "d.csv")])
    assert r.exit_code == 2, r.stderr
    assert "continuation.start_velocities: 2.5 outside V = [0.1, 1.9]" in r.stderr
    assert not (tmp_path / "d.csv").exists()


def test_large_orbits_of_the_subcritical_branch_are_orbits_under_dop853():
    # Along the large branch the damper's slope 2 C |s| stiffens the flow far past the
    # linear scales: with steps from those, orbits past V = 4 missed their start by ~3 % under
    # DOP853 and a symmetry-breaking point (BP) was reported at V = 4.2431 that is not there.
    from scipy.integrate import solve_ivp

    from shimmy_cli.solvers.continuation import ContinuationSettings
    from shimmy_cli.solvers.linear import critical_speeds
    from shimmy_cli.studies.diagram import DiagramSettings, _branch_from_hopf

    _, model = load_model(CONFIGS / "subcritical.toml")
    hopf = next(c for c in critical_speeds(model, (1.0, 6.0)) if c.kind == "hopf")
    settings = DiagramSettings(continuation=ContinuationSettings(max_points=2000))
    branch, _ = _branch_from_hopf(model, hopf, (1.0, 6.0), settings)
    assert branch is not None and max(branch.V) > 4.0
    assert not any(s.label == "BP" for s in branch.special)
    a = -model.mass_inverse @ model.stiffness
    a1 = -model.mass_inverse @ model.stiffness_velocity
    e = model.elements[0]
    b = -e.gain * model.mass_inverse @ e.output

    def rhs(_t, x, v):
        s = e.input @ x
        return (a + v * a1) @ x + b * s * abs(s)

    v = np.array(branch.V)
    for i in [int(np.argmin(np.abs(v - x))) for x in (3.0, 3.8, v.max())]:
        x0, period = branch.x0[i], branch.period[i]
        sol = solve_ivp(
            rhs, (0, period / 2), x0, args=(v[i],), method="DOP853", rtol=1e-11, atol=1e-13
        )
        # the symmetric orbit: x(T/2) = -x(0)
        assert np.abs(sol.y[:, -1] + x0).max() <= 1e-5 * np.abs(x0).max(), v[i]


def test_a_branch_stopped_short_says_where_and_why_and_the_table_is_written(tmp_path):
    config = tmp_path / "short.toml"
    config.write_text(
        (CONFIGS / "pivot_freeplay.toml").read_text() + "\n[continuation]\nmax_points = 10\n"
    )
    out = tmp_path / "short.csv"
    r = runner.invoke(app, ["continue", str(config), "-o", str(out)])
    assert r.exit_code == 0, r.stderr
    table = pd.read_csv(out)
    cycle = table[table["kind"] == "cycle"]
    assert (cycle["label"].isna()).sum() == 10  # the ten points it has, written
    last = cycle.iloc[-1]
    assert last["status"] == "not_converged" and "max_points" in last["reason"]
    assert f"branch 1 stops at V = {last['V']:.6g}" in r.stderr
    assert (cycle.iloc[:-1]["status"] == "ok").all()


def test_a_branch_whose_newton_fails_is_a_row_with_its_reason():
    from shimmy_cli.solvers.continuation import ContinuationSettings
    from shimmy_cli.studies.diagram import DiagramSettings

    _, model = load_model(CONFIGS / "nose_gear.toml")
    impossible = DiagramSettings(continuation=ContinuationSettings(tol=1e-300))  # below rounding
    rows, special = one_parameter_diagram(model, (1.0, 1000.0), impossible)
    cycle = [r for r in rows if r["kind"] == "cycle"]
    assert cycle[-1]["status"] == "not_converged"
    assert cycle[-1]["reason"] == "Newton failed at the start"
    assert [(s["label"], s["branch"]) for s in special] == [("HB", 0)]
    assert {r["status"] for r in rows if r["kind"] == "equilibrium"} == {"ok"}


def test_continue_and_sweep_run_outside_the_main_thread(tmp_path):
    # a thread cannot set signal handlers: the commands run there without them
    import threading

    sweep = tmp_path / "small.toml"
    sweep.write_text(
        (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
        + "[sweep]\nvelocity = { start = 300.0, stop = 400.0, num = 2 }\nmethods = ['shooting']\n"
    )
    commands = {
        "continue": ["continue", str(CONFIGS / "subcritical.toml"), "-o", str(tmp_path / "d.csv")],
        "sweep": ["sweep", str(sweep), "-o", str(tmp_path / "s.csv")],
    }
    results = {}

    def run(name: str) -> None:
        results[name] = runner.invoke(app, [*commands[name], "-q"])

    for name in commands:
        worker = threading.Thread(target=run, args=(name,))
        worker.start()
        worker.join(timeout=300)
        assert results[name].exit_code == 0, (name, results[name].stderr)
    assert (tmp_path / "d.csv").exists() and (tmp_path / "s.csv").exists()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_stop_dropped_inside_a_callback_is_raised_again(monkeypatch):
    # a KeyboardInterrupt raised in a weakref callback (an import's module lock) is dropped:
    # an interrupted continue ran on (CI, 2026-12-17); the stop is raised again until taken,
    # and Python's "Exception ignored" traceback for it is not printed (CI, 2026-12-18)
    import sys
    import time
    import weakref

    from shimmy_cli import cli

    class Owner:
        pass

    def fails(_: object) -> None:
        raise ValueError("not a stop")

    reported: list[BaseException] = []  # what reaches the hook before the run's (it prints)
    monkeypatch.setattr(sys, "unraisablehook", lambda u: reported.append(u.exc_value))
    hook = sys.unraisablehook
    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt), cli._signals_stop_the_run():
        owner, other = Owner(), Owner()
        ref = weakref.ref(owner, lambda _: cli._interrupt(2, None))  # noqa: F841
        ref_other = weakref.ref(other, fails)  # noqa: F841
        del other  # any other exception dropped there is still reported
        del owner  # the callback's KeyboardInterrupt is dropped ("Exception ignored in")
        while time.monotonic() - started < 5.0:
            time.sleep(0.01)
    assert time.monotonic() - started < 2.0  # raised again, not run to the end
    assert signal.getsignal(signal.SIGALRM) is signal.SIG_DFL
    assert sys.unraisablehook is hook
    assert [type(e) for e in reported] == [ValueError]


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 7), st.floats(1e-4, 0.5), st.floats(1e-4, 0.5), st.integers(0, 2**32 - 1))
def test_newtons_start_is_the_parabola_on_the_correctors_plane(k, h, step, seed):
    """Newton's start is the parabola through u along t and through the point before, at
    the step, on the plane t . (start - pred) / scale = 0: on a branch that is a parabola in
    the scaled variables it lies on the branch."""
    from shimmy_cli.solvers.continuation import _start

    rng = np.random.default_rng(seed)
    scale = 10.0 ** rng.uniform(-3, 3, size=k)
    u, t, c = (rng.normal(size=k) for _ in range(3))
    t /= np.linalg.norm(t)
    c -= t * (t @ c)  # the curve q(s) = u + s t + s^2 c in scaled variables, |q'(0)| = 1
    before = u - h * t + h * h * c
    start = _start(before * scale, u * scale, t, scale, step) / scale
    rounding = 1e-13 * (1 + np.abs(u).max() + np.abs(c).max()) * max(1.0, (step / h) ** 2)
    assert abs(t @ (start - u - step * t)) <= rounding
    np.testing.assert_allclose(start, u + step * t + step * step * c, rtol=0, atol=rounding)
    # the point before lies ahead of u (no parabola): the tangent line's point
    ahead = _start((u + h * t) * scale, u * scale, t, scale, step) / scale
    np.testing.assert_allclose(ahead, u + step * t, rtol=0, atol=rounding)


@pytest.mark.parametrize("max_step", [None, 0.1])
def test_newton_started_on_the_parabola_takes_fewer_flows_to_the_same_branch(monkeypatch, max_step):
    """From the parabola through the last two points Newton starts nearer the branch than
    from the tangent line: fewer flows for the paper's gear (its bundled range at the
    default steps, and V0 to 1,000 in/s at max_step 0.1), no more rejected steps, and the
    same points to Newton's tolerance."""
    from shimmy_cli.solvers import continuation
    from shimmy_cli.solvers.linear import eigenvalue_crossings
    from shimmy_cli.studies.diagram import DiagramSettings, _branch_from_hopf

    cfg, model = load_model(CONFIGS / "nose_gear.toml")
    if max_step is None:
        velocity_range, settings = cfg.critical_speed.velocity_range, DiagramSettings()
    else:
        velocity_range = (1.0, 1000.0)
        settings = DiagramSettings(continuation=continuation.ContinuationSettings(max_step=0.1))
    hopf = next(c for c in eigenvalue_crossings(model, velocity_range, 2001) if c.kind == "hopf")
    newton = continuation._arclength_newton
    runs = []
    for bent in (True, False):
        flows = []

        def counting(*args, flows=flows, **kwargs):
            result = newton(*args, **kwargs)
            flows.append(result[3])
            return result

        monkeypatch.setattr(continuation, "_arclength_newton", counting)
        if not bent:  # the tangent line's point: the corrector as it was before the parabola
            monkeypatch.setattr(
                continuation, "_start", lambda before, u, t, scale, step: u + step * scale * t
            )
        branch, _ = _branch_from_hopf(model, hopf, velocity_range, settings)
        runs.append((branch, sum(flows), len(flows) - len(branch.V)))
    (bent, bent_flows, bent_rejected), (line, line_flows, line_rejected) = runs
    assert len(bent.V) == len(line.V) > 40 and bent_rejected <= line_rejected
    assert bent_flows < line_flows
    np.testing.assert_allclose(bent.V, line.V, rtol=1e-7)
    np.testing.assert_allclose(np.array(bent.amplitude), np.array(line.amplitude), rtol=1e-7)


def test_a_branch_whose_orbit_leaves_the_phase_state_at_rest_says_so():
    """The decoupled model's second Hopf point (V = 2) starts the q2 mode's cycle with q1 at
    rest: x_q1' = 0 all along fixes no phase, so the branch is refused with that reason
    instead of continued on a singular Newton system (it had turned at once, or failed)."""
    from tests.test_special_points import DECOUPLED

    _, model = load_model(DECOUPLED)
    rows, special = one_parameter_diagram(model, (0.1, 4.0))
    second = [r for r in rows if r["kind"] == "cycle" and r["branch"] == 2]
    assert second[0]["label"] == "HB" and second[0]["V"] == pytest.approx(2.0, rel=1e-9)
    assert second[-1]["status"] == "not_converged"
    assert "leaves the phase state q1_dot at rest" in second[-1]["reason"]
    assert not [s for s in special if s["branch"] == 2]  # (its HB is the rest state's, branch 0)
    first = [r for r in rows if r["kind"] == "cycle" and r["branch"] == 1]
    assert len(first) > 20 and first[-1]["status"] == "ok"


def test_a_start_that_collapses_onto_the_rest_state_is_refused():
    """x0 = 0 solves the shooting residual at every T and V: below the paper's V0, where
    no cycle exists, Newton at fixed V takes a small guess onto the rest state (its x0
    comes out ~1e-23). The branch is refused at its start instead of continued along it."""
    from shimmy_cli.solvers import continuation

    _, model = load_model(CONFIGS / "nose_gear.toml")
    x0 = np.array([0.0, 1e-3, 1e-3])  # theta_dot, the phase state, at 0
    orb = continuation._Orbits(model, continuation.ShootingSettings())
    u = np.concatenate([x0[orb.free], [0.02, 150.0]])
    settings = continuation.ContinuationSettings(tol=1e-9)
    collapsed, ok, _ = continuation._correct_fixed_v(orb, u, 1.5e-5, settings, 1e-3)
    assert ok and orb.size(collapsed) < 1e-15  # converged, onto x0 = 0
    branch = continuation.continue_orbits(model, x0, 0.02, 150.0, (1.0, 1000.0), 1.0)
    assert branch.V == [] and branch.status == "not_converged"
    assert branch.reason == continuation.START_FAILED


_SCALED_FREEPLAY = """
[model]
kind = "state-space"
states = ["theta_dot", "theta", "y"]
mass = [[1.89, 2268.0, 0.0], [0.0, 0.0, 1024.0], [0.0, 1.0, 0.0]]
stiffness = [[0.0, -369904.5065624998, -9943669.53125], [0.0, 0.0, 0.0], [-0.01, 0.0, 0.0]]
stiffness_velocity = [[0.0, 0.0, 0.0], [0.0, 13.96, 100.0], [0.0, 0.0, 0.0]]
output_state = "theta"
[[model.elements]]
name = "damper"
law = "quadratic_damper"
input = [0.01, 0.0, 0.0]
output = [1.0, 0.0, 0.0]
coefficient = 2268.0
[[model.elements]]
name = "fp"
law = "freeplay"
input = [0.0, 1.0, 0.0]
output = [1.0, 0.0, 0.0]
stiffness = 2474100.0
gap = 0.0005
"""


def test_a_fold_is_located_in_states_whose_units_are_far_apart(tmp_path):
    """configs/pivot_freeplay.toml with theta_dot in units 100 times larger and y in units
    100 times smaller (x = S x', S = diag(1e-2, 1, 1e2)): the branch crossed its fold, but
    the planes normal to the tangent the fold was located on missed the sharply turning
    branch, and no LP was reported. It is now located on planes normal to the chord: at the
    unscaled model's fold, with the scaled branch nowhere below it."""
    from shimmy_cli.solvers.continuation import ContinuationSettings
    from shimmy_cli.studies.diagram import DiagramSettings

    config = tmp_path / "scaled.toml"
    config.write_text(_SCALED_FREEPLAY)
    _, model = load_model(config)
    settings = DiagramSettings(continuation=ContinuationSettings(max_points=150))
    rows, special = one_parameter_diagram(model, (1.0, 10000.0), settings)
    (lp,) = [s for s in special if s.get("label") == "LP"]
    _, plain = load_model(CONFIGS / "pivot_freeplay.toml")
    _, plain_special = one_parameter_diagram(plain, (1.0, 10000.0), settings)
    (plain_lp,) = [s for s in plain_special if s.get("label") == "LP"]
    assert lp["V"] == pytest.approx(plain_lp["V"], rel=1e-7)
    # theta is in the same units in both, so the fold's theta amplitude is the same too
    assert lp["amplitude"][1] == pytest.approx(plain_lp["amplitude"][1], rel=1e-4)
    frame = pd.DataFrame(rows)
    cycle = frame[(frame["kind"] == "cycle") & (frame["label"] == "")]
    assert cycle["V"].min() >= lp["V"] - 1e-9 * lp["V"]


_SCALED_FREEPLAY_4 = """
[model]
kind = "state-space"
states = ["theta_dot", "theta", "y"]
mass = [[0.0189, 226800.0, 0.0], [0.0, 0.0, 102400.0], [0.0, 100.0, 0.0]]
stiffness = [[0.0, -36990450.65624998, -994366953.125], [0.0, 0.0, 0.0], [-0.0001, 0.0, 0.0]]
stiffness_velocity = [[0.0, 0.0, 0.0], [0.0, 1396.0, 10000.0], [0.0, 0.0, 0.0]]
output_state = "theta"
[[model.elements]]
name = "damper"
law = "quadratic_damper"
input = [0.0001, 0.0, 0.0]
output = [1.0, 0.0, 0.0]
coefficient = 2268.0
[[model.elements]]
name = "fp"
law = "freeplay"
input = [0.0, 100.0, 0.0]
output = [1.0, 0.0, 0.0]
stiffness = 2.4741e6
gap = 0.0005
[critical_speed]
velocity_range = [1.0, 10000.0]
"""


def test_a_fold_the_corrector_cannot_locate_is_still_reported(tmp_path, monkeypatch):
    """configs/pivot_freeplay.toml in states x = S z, S = diag(1e-4, 1e2, 1e4): the branch
    turns between two points (V falls, then rises) but the corrector failed between them, and
    the fold had been dropped without a word. Whether it fails there turns on the last bit
    of a matrix entry (an ulp of K0 off, the fold is located), so the failure is made certain
    here: the fold is a row of its own, not_converged, its V interpolated inside the
    bracket, and the summary gives it with the reason."""
    from shimmy_cli.solvers import continuation

    located = continuation._locate
    monkeypatch.setattr(
        continuation, "_locate",
        lambda orb, label, *a, **k: None if label == "LP" else located(orb, label, *a, **k),
    )  # fmt: skip
    config = tmp_path / "scaled4.toml"
    config.write_text(_SCALED_FREEPLAY_4)
    r = runner.invoke(app, ["continue", str(config), "-o", str(tmp_path / "d.csv")])
    assert r.exit_code == 0, r.stderr
    frame = pd.read_csv(tmp_path / "d.csv")
    (fold,) = frame[frame.label == "LP"].itertuples()
    cycle = frame[(frame.kind == "cycle") & frame.label.isna()]
    assert fold.status == "not_converged" and "not located" in fold.reason
    # inside the bracket of the two points where V turns, and at the DOP853 reference's
    # fold of the unscaled gear (tests/test_special_points.py: 16.99607 in/s)
    low = cycle.V.min()
    assert low <= fold.V <= low * (1 + 1e-5)
    assert fold.V == pytest.approx(16.99607, rel=1e-6)
    assert f"LP  branch 1: V = {fold.V:.8g}" in r.stderr and "not located" in r.stderr
