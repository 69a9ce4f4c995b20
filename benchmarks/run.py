"""shimmy's benchmarks: speed against a hand-written baseline, accuracy against DOP853.

    python benchmarks/run.py            # the full run (a few minutes), table + benchmarks/results.json
    python benchmarks/run.py --quick    # a smoke run of every case on small grids (CI)

Every case runs in a fresh subprocess, so that its peak resident memory is its own and import
costs are not shared. Ratios are against the baseline measured in the same run: one
``scipy.integrate.solve_ivp`` call per grid point with a Python right-hand side, at the
loosest tolerance that still gives 0.1 % amplitudes (found in the run), what an engineer
writes by hand. Accuracy is the largest relative amplitude error, over a sample of points,
against ``solve_ivp`` with DOP853 at rtol 1e-10.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CD = 2268.0
KICK = np.array([0.0, 1e-3, 0.0])
V_RANGE = (250.0, 2000.0)


# --------------------------------------------------------------------------- helpers


def paper_model():
    from shimmy_cli.models.build import load_model

    return load_model(ROOT / "configs" / "nose_gear.toml")[1]


def velocities(n: int) -> np.ndarray:
    return np.linspace(*V_RANGE, n)


def peak_mb() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, kids) / 1024.0  # Linux reports KiB


def settle_amplitude(model, velocity: float, t_end: float, rtol: float, method: str, x0=KICK):
    """solve_ivp of the full equations to t_end; amplitudes over the last two periods."""
    from scipy.integrate import solve_ivp

    a = model.state_matrix(velocity)
    b = -model.damper_coefficient * model.mass_inverse @ model.damper_vector
    m = model.damper_state

    def rhs(_t, x):
        return a @ x + b * (np.sign(x[m]) * x[m] ** 2)

    sol = solve_ivp(
        rhs, (0.0, t_end), x0, method=method, rtol=rtol, atol=rtol * 1e-6, dense_output=True
    )
    window = 2 * 2 * np.pi / np.abs(np.linalg.eigvals(a).imag).max()
    x = sol.sol(np.linspace(t_end - window, t_end, 4001))
    return (x.max(axis=1) - x.min(axis=1)) / 2


def reference(model, v: np.ndarray, t_settle: np.ndarray) -> np.ndarray:
    """DOP853 at rtol 1e-10, run 1.5x longer than shimmy needed plus two seconds."""
    return np.array(
        [
            settle_amplitude(model, vi, 1.5 * ti + 2.0, 1e-10, "DOP853")
            for vi, ti in zip(v, t_settle, strict=True)
        ]
    )


def accuracy(
    model, v: np.ndarray, amplitude: np.ndarray, t_settle: np.ndarray, sample: int, cd: float = CD
) -> float:
    pick = np.unique(np.linspace(0, v.size - 1, sample).round().astype(int))
    ref = reference(model.with_damper_coefficient(cd), v[pick], t_settle[pick])
    return float(np.max(np.abs(amplitude[pick] / ref - 1)))


def sweep_plan(n_v: int, cds: list[float], methods: list[str], td: str = ""):
    from shimmy_cli.io.config import parse_config
    from shimmy_cli.models.build import build_model
    from shimmy_cli.studies.sweep import plan_sweep

    base = (ROOT / "configs" / "nose_gear.toml").read_text().split("[sweep]")[0]
    text = (
        base
        + f"[sweep]\nvelocity = {{ start = {V_RANGE[0]}, stop = {V_RANGE[1]}, num = {n_v} }}\n"
        + f"damper_coefficient = {cds}\nmethods = {methods}\n[time_domain]\n{td}\n"
    )
    cfg = parse_config(text, source="benchmark")
    model = build_model(cfg.model)
    return model, plan_sweep(cfg, model, source="benchmark")


# --------------------------------------------------------------------------- cases


def case_baseline(quick: bool) -> list[dict]:
    """One solve_ivp (RK45, Python RHS) per point, at the loosest tolerance giving 0.1 %."""
    from shimmy_cli.solvers.time_domain import integrate_to_cycle

    model = paper_model()
    n = 4 if quick else 24
    v = velocities(n)
    # each point runs as long as shimmy's own integration needed: generous to the baseline
    ours = integrate_to_cycle(model, v, np.full(n, CD), KICK)
    t_end = ours.simulated_time + 2 * (2 * np.pi / ours.omega)
    pick = np.unique(np.linspace(0, n - 1, 3).round().astype(int))
    ref = reference(model, v[pick], ours.simulated_time[pick])
    chosen = None
    for rtol in (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 1e-6):
        amp = np.array([settle_amplitude(model, v[i], t_end[i], rtol, "RK45") for i in pick])
        err = float(np.max(np.abs(amp / ref - 1)))
        if err <= 1e-3:
            chosen = (rtol, err)
            break
    if chosen is None:
        raise RuntimeError("no rtol down to 1e-6 gave the baseline 0.1 % amplitudes")
    rtol, err = chosen
    start = time.perf_counter()
    for vi, ti in zip(v, t_end, strict=True):
        settle_amplitude(model, vi, ti, rtol, "RK45")
    wall = time.perf_counter() - start
    periods = float(np.sum(t_end * ours.omega / (2 * np.pi)))
    return [
        dict(
            case="1 baseline", method=f"solve_ivp RK45 rtol={rtol:g} loop", points=n, workers=1,
            wall_s=wall, points_per_s=n / wall, accuracy=err,
            ns_per_period_point=wall / periods * 1e9, peak_mb=peak_mb(), rtol=rtol,
        )
    ]  # fmt: skip


def time_domain_case(
    label: str, n_v: int, cds: list[float], workers: int, quick: bool, td: str = "",
    engine: str = "numba",
):  # fmt: skip
    from shimmy_cli.studies.sweep import run_sweep

    os.environ["SHIMMY_KERNELS"] = engine  # read at each batch; forked workers inherit it
    model, plan = sweep_plan(n_v, cds, ["time_domain"], td)
    # one untimed run of the same plan: every kernel it takes is loaded (case 12 times the
    # loading; a 4-point warm-up had left the near-V0 polish's flow to load in the timed run)
    run_sweep(model, plan, workers=workers)
    start = time.perf_counter()
    frame = run_sweep(model, plan, workers=workers)
    wall = time.perf_counter() - start
    first = frame[frame.Cd == cds[0]]
    amp = first.filter(like="amp_").to_numpy()
    acc = accuracy(
        model, first.V.to_numpy(), amp, first.simulated_time.to_numpy(), 2 if quick else 4, cds[0]
    )
    # periods really integrated: with the 1/C_d scaling only the first C_d's rows were run
    periods = float((first if plan.damper_scaling else frame).periods.sum())
    return dict(
        case=label, method=f"time_domain ({engine})", points=plan.n_points, workers=workers,
        wall_s=wall,
        points_per_s=plan.n_points / wall, accuracy=acc,
        ns_per_period_point=wall * workers / periods * 1e9, peak_mb=peak_mb(),
        not_ok=int((frame.status != "ok").sum()),
    )  # fmt: skip


def loosest_rtol(n_v: int, quick: bool) -> float:
    """shimmy's loosest settling tolerance that still gives 0.1 % amplitudes: the footing the
    baseline is measured on. The reference runs as long as the default (tightest) run needed."""
    from shimmy_cli.studies.sweep import run_sweep

    model, plan = sweep_plan(n_v, [CD], ["time_domain"])
    first = run_sweep(model, plan)
    v, t_settle = first.V.to_numpy(), first.simulated_time.to_numpy()
    pick = np.unique(np.linspace(0, v.size - 1, 3 if quick else 8).round().astype(int))
    ref = reference(model, v[pick], t_settle[pick])
    for rtol in (1e-2, 3e-3, 1e-3, 3e-4):
        model, plan = sweep_plan(n_v, [CD], ["time_domain"], f"rtol = {rtol}")
        amp = run_sweep(model, plan).filter(like="amp_").to_numpy()[pick]
        if np.max(np.abs(amp / ref - 1)) <= 1e-3:
            return rtol
    return 1e-4  # the default


def case_td_1k(quick: bool) -> list[dict]:
    n = 200 if quick else 1000
    label = "2 time domain, distinct V"
    # the numpy steps (before the compiled kernels) and the kernels, in the same run
    rows = [time_domain_case(label, n, [CD], w, quick, engine=e) for e in ENGINES for w in (1, 2)]
    # at equal footing with the baseline: the loosest tolerance that still gives 0.1 %
    rtol = loosest_rtol(n, quick)
    for w in (1, 2):
        row = time_domain_case(label, n, [CD], w, quick, f"rtol = {rtol}")
        row["method"] = f"time_domain (numba), rtol={rtol:g} (loosest 0.1 %)"
        row["rtol"] = rtol
        rows.append(row)
    return rows


def case_td_10k(quick: bool) -> list[dict]:
    n = 1000 if quick else 10000
    label = "3 time domain, distinct V"
    return [time_domain_case(label, n, [CD], w, quick, engine=e) for e in ENGINES for w in (1, 2)]


def case_first_run(quick: bool) -> list[dict]:
    """What numba costs a process: compiling the kernels with an empty cache (the first run
    after an install), and loading them from the cache (every later process)."""
    import tempfile

    # each kernel a first run meets, in the order a user meets them: the time domain's window
    # (generic, then the one compiled for the paper's gear's shape), shooting's flow (8
    # orbits), continuation's corrector (a short branch)
    code = f"""
import time
import numpy as np
t = time.perf_counter()
from shimmy_cli.solvers import kernels
kernels.warm()
walls = [time.perf_counter() - t]
from shimmy_cli.models.build import load_model
from shimmy_cli.solvers.shooting import periodic_orbits
from shimmy_cli.studies.diagram import one_parameter_diagram
model = load_model({str(ROOT / "configs" / "nose_gear.toml")!r})[1]
if {not quick}:  # a smoke run compiles the window alone: the rest is a minute more of CI
    for run in (
        lambda: kernels.warm([(3, (kernels.LAW_CODES["quadratic_damper"],))]),
        lambda: periodic_orbits(model, np.linspace(300.0, 1000.0, 8)),
        lambda: one_parameter_diagram(model, (150.0, 300.0)),
    ):
        t = time.perf_counter()
        run()
        walls.append(time.perf_counter() - t)
print(*walls)
"""
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "SHIMMY_KERNELS": "numba"}
        for label in ("compile (empty cache)", "load (cached) and run"):
            out = subprocess.run(
                [sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True
            )
            walls = [float(w) for w in out.stdout.strip().splitlines()[-1].split()]
            parts = ("window", "shaped window", "shooting flow", "corrector")[: len(walls)]
            for part, wall in zip(parts, walls, strict=True):
                rows.append(
                    dict(
                        case="12 kernels, first run", method=f"{label}: {part}", points=1,
                        workers=1, wall_s=wall, accuracy=None, ns_per_period_point=None,
                        peak_mb=None,
                    )
                )  # fmt: skip
    return rows


def case_grid(quick: bool) -> list[dict]:
    n_v, n_c = (40, 4) if quick else (200, 10)
    cds = [float(c) for c in np.geomspace(1134.0, 9072.0, n_c)]
    rows = []
    for scaling in ("true", "false"):
        row = time_domain_case(
            f"4 V x C_d {n_v} x {n_c}", n_v, cds, 2, quick, f"damper_scaling = {scaling}"
        )
        row["method"] = f"time_domain, damper_scaling = {scaling}"
        rows.append(row)
    return rows


def case_analytic(quick: bool) -> list[dict]:
    from shimmy_cli.studies.sweep import run_sweep

    n = 10000 if quick else 100000
    rows = []
    for method in ("harmonic_balance", "perturbation"):
        model, plan = sweep_plan(n, [CD], [method])
        start = time.perf_counter()
        frame = run_sweep(model, plan)
        wall = time.perf_counter() - start
        sample = frame.iloc[np.linspace(0, len(frame) - 1, 2 if quick else 4).round().astype(int)]
        t_settle = np.full(len(sample), 8.0)
        acc = accuracy(
            model, sample.V.to_numpy(), sample.filter(like="amp_").to_numpy(), t_settle, len(sample)
        )
        rows.append(
            dict(
                case="5 analytic", method=method, points=n, workers=1, wall_s=wall,
                points_per_s=n / wall, accuracy=acc, ns_per_period_point=None, peak_mb=peak_mb(),
            )
        )  # fmt: skip
    return rows


def case_shooting(quick: bool) -> list[dict]:
    from shimmy_cli.studies.sweep import run_sweep

    rows = []
    for engine, n in [(e, n) for e in ENGINES for n in ((200, 1000) if quick else (1000, 10000))]:
        os.environ["SHIMMY_KERNELS"] = engine
        warm_model, warm_plan = sweep_plan(4, [CD], ["shooting"])
        run_sweep(warm_model, warm_plan)  # first calls, as in the time domain
        model, plan = sweep_plan(n, [CD], ["shooting"])
        start = time.perf_counter()
        frame = run_sweep(model, plan)
        wall = time.perf_counter() - start
        amp = frame.filter(like="amp_").to_numpy()
        t_settle = np.full(len(frame), 8.0)
        acc = accuracy(model, frame.V.to_numpy(), amp, t_settle, 2 if quick else 4)
        rows.append(
            dict(
                case="6 shooting", method=f"shooting ({engine})", points=n, workers=1,
                wall_s=wall,
                points_per_s=n / wall, accuracy=acc, ns_per_period_point=None, peak_mb=peak_mb(),
                not_ok=int((frame.status != "ok").sum()),
            )
        )  # fmt: skip
    return rows


def case_continuation(quick: bool) -> list[dict]:
    """The paper's gear, V0 to the second Hopf point by pseudo-arclength continuation, against
    the sweep's shooting over the same velocities (the same orbits, one by one)."""

    model = paper_model()
    out = []
    for engine in ENGINES:
        os.environ["SHIMMY_KERNELS"] = engine
        out += _continuation_rows(model, engine)
    return out


def _continuation_rows(model, engine: str) -> list[dict]:
    import pandas as pd

    from shimmy_cli.solvers.continuation import ContinuationSettings
    from shimmy_cli.solvers.shooting import periodic_orbits
    from shimmy_cli.studies.diagram import DiagramSettings, one_parameter_diagram

    one_parameter_diagram(model, (1.0, 2000.0))  # warm up
    start = time.perf_counter()
    rows, _ = one_parameter_diagram(model, (1.0, 10000.0))
    wall = time.perf_counter() - start
    frame = pd.DataFrame(rows)
    cycle = frame[(frame["kind"] == "cycle") & (frame["label"] == "")]
    v = np.sort(cycle["V"].to_numpy())
    start = time.perf_counter()
    orbits, _ = periodic_orbits(model, v)
    shoot_wall = time.perf_counter() - start
    got = cycle.sort_values("V")[[f"amp_{s}" for s in model.states]].to_numpy()
    same = (
        orbits.amplitude[: len(v)] if len(orbits.amplitude) == len(v) else np.full_like(got, np.nan)
    )
    err = float(np.nanmax(np.abs(got - same) / np.abs(same))) if np.isfinite(same).any() else None
    # the issue's yardstick: V0 to 1,000 in/s in about 100 points (the whole diagram, the rest
    # state's branch and its crossings included)
    dense = DiagramSettings(continuation=ContinuationSettings(max_step=0.1))
    one_parameter_diagram(model, (1.0, 1000.0), dense)
    walls = []
    for _ in range(5):
        start = time.perf_counter()
        rows, _ = one_parameter_diagram(model, (1.0, 1000.0), dense)
        walls.append(time.perf_counter() - start)
    n_dense = sum(r["kind"] == "cycle" and r["label"] == "" for r in rows)
    yardstick = _auto_rows(model, n_dense, dense) if engine == "numba" else []
    return [
        dict(case="11 continuation", method=f"continuation, branch points ({engine})", points=len(v),
             workers=1, wall_s=wall, points_per_s=len(v) / wall, accuracy=err,
             ns_per_period_point=None, peak_mb=peak_mb()),
        dict(case="11 continuation", method=f"shooting sweep at those V ({engine})", points=len(v),
             workers=1, wall_s=shoot_wall, points_per_s=len(v) / shoot_wall, accuracy=None,
             ns_per_period_point=None, peak_mb=peak_mb()),
        dict(case="11 continuation", method=f"V0 to 1,000 in/s, max_step 0.1, median of 5 ({engine})",
             points=n_dense, workers=1, wall_s=float(np.median(walls)),
             points_per_s=n_dense / float(np.median(walls)), accuracy=None,
             ns_per_period_point=None, peak_mb=peak_mb()),
        *yardstick,
    ]  # fmt: skip


def _auto_rows(model, n_dense: int, dense) -> list[dict]:
    """The issue's yardstick in the same run: AUTO-07p (bifpy's native path) on the same
    branch, the paper's gear from its Hopf point to 1,000 in/s in about 100 points, against
    shimmy's branch alone (the rest state's branch left out, as AUTO's restart leaves it).
    Nothing where bifpy (it needs gfortran) is not installed."""
    try:
        from bifpy import auto
    except ImportError:
        return []
    from shimmy_cli.models.batch import ElementBatch
    from shimmy_cli.solvers.linear import eigenvalue_crossings
    from shimmy_cli.studies.diagram import _branch_from_hopf

    elements = ElementBatch.from_model(model, 1)
    if elements.laws != ("quadratic_damper",):
        return []
    n = model.n_states
    a0 = (-model.mass_inverse @ model.stiffness).tolist()
    a1 = (-model.mass_inverse @ model.stiffness_velocity).tolist()
    d, c = elements.directions[0, 0].tolist(), elements.inputs[0].tolist()

    def field(state, parameters):  # x' = A(V) x + d s|s|, s = c . x: the paper's Eq. 3
        s = sum(c[k] * state[k] for k in range(n))
        return [
            sum((a0[i][k] + parameters[0] * a1[i][k]) * state[k] for k in range(n))
            + d[i] * s * abs(s)
            for i in range(n)
        ]

    def start(state, parameters, t):
        for k in range(n):
            state[k] = 0.0
        parameters[0] = 100.0

    common = dict(ndim=n, npar=1, ilp=1, a0=-1e300, a1=1e300, epsl=1e-8, epsu=1e-8, epss=1e-6,
                  jac=0, iid=0, iplt=0, rl0=1.0, rl1=1000.0)  # fmt: skip
    rest = auto.run(field, start, dict(common, ips=auto.IPS_EQUILIBRIUM, nmx=200, isp=1, ds=1.0,
                    dsmin=1e-3, dsmax=50.0), icu=[1], transpile=True)  # fmt: skip
    hopf = next(p for b in rest.branches for p in b.points
                if p.point_type == auto.PointType.HOPF_BIFURCATION)  # fmt: skip
    orbits = dict(common, ips=auto.IPS_PERIODIC_ORBIT, nmx=150, ntst=20, ncol=4, iad=3, isp=2,
                  mxbf=10, iads=1, itmx=9, itnw=5, nwtn=3, ds=1.0, dsmin=1e-4, dsmax=20.0)  # fmt: skip

    def branch(settings: dict):
        return auto.restart(field, settings, hopf, icu=[1, auto.PERIOD_INDEX], transpile=True,
                            isw=auto.ISW_HOPF_TO_PERIODIC_ORBIT)  # fmt: skip

    branch(orbits)  # the native executable built once
    crossing = next(c for c in eigenvalue_crossings(model, (1.0, 1000.0), 2001) if c.kind == "hopf")
    ours, theirs, fixed = [], [], []
    for _ in range(5):  # in turn: the machine's load changes alike for both
        start_t = time.perf_counter()
        _branch_from_hopf(model, crossing, (1.0, 1000.0), dense)
        ours.append(time.perf_counter() - start_t)
        start_t = time.perf_counter()
        result = branch(orbits)
        theirs.append(time.perf_counter() - start_t)
        start_t = time.perf_counter()
        branch(dict(orbits, nmx=2))  # the call's own cost: its process, files and parsing
        fixed.append(time.perf_counter() - start_t)
    n_auto = sum(len(b.points) for b in result.branches)
    row = dict(case="11 continuation", workers=1, accuracy=None, ns_per_period_point=None,
               peak_mb=peak_mb())  # fmt: skip
    return [
        dict(row, method="V0 to 1,000 in/s, max_step 0.1, the branch alone, median of 5 (numba)",
             points=n_dense, wall_s=float(np.median(ours)),
             points_per_s=n_dense / float(np.median(ours))),
        dict(row, method="AUTO-07p (bifpy, native), the same branch, NTST 20, median of 5",
             points=n_auto, wall_s=float(np.median(theirs)),
             points_per_s=n_auto / float(np.median(theirs))),
        dict(row, method="AUTO-07p, a 2-point run (the call's fixed cost), median of 5",
             points=2, wall_s=float(np.median(fixed)), points_per_s=2 / float(np.median(fixed))),
    ]  # fmt: skip


def shimmy_command() -> list[str]:
    """The installed console script beside this interpreter, or ``python -m shimmy_cli``."""
    script = Path(sys.executable).with_name("shimmy")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "shimmy_cli"]


def case_startup(quick: bool) -> list[dict]:
    """Whole-process wall time of two commands through the installed console script (the one
    beside this interpreter; ``python -m shimmy_cli`` without one), and of the bare
    interpreter (``python -c pass``), the yardstick, run in turn with them."""
    exe = shimmy_command()
    config = str(ROOT / "configs" / "nose_gear.toml")
    commands = {
        "python -c pass (the yardstick)": [sys.executable, "-c", "pass"],
        "shimmy --version": [*exe, "--version"],
        "shimmy critical-speed configs/nose_gear.toml": [*exe, "critical-speed", config],
    }
    times: dict[str, list[float]] = {label: [] for label in commands}
    for _ in range(3 if quick else 9):
        for label, cmd in commands.items():  # in turn: the machine's drift moves all three
            start = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            times[label].append(time.perf_counter() - start)
    return [
        dict(
            case="7 start-up", method=label, points=1, workers=1, wall_s=float(np.median(t)),
            points_per_s=None, accuracy=None, ns_per_period_point=None, peak_mb=None,
        )
        for label, t in times.items()
    ]  # fmt: skip


def case_flops(quick: bool) -> list[dict]:
    """Peak double-precision rate of one core (large matrix product, one BLAS thread)."""
    n = 1000 if quick else 2000
    a, b = np.random.default_rng(0).random((2, n, n))
    a @ b
    start = time.perf_counter()
    reps = 3
    for _ in range(reps):
        a @ b
    wall = (time.perf_counter() - start) / reps
    return [dict(case="peak", method="dgemm, 1 thread", gflops=2 * n**3 / wall / 1e9)]


def case_dask(quick: bool) -> list[dict]:
    """Case 3's time domain through a local Dask cluster (2 worker processes) against the pool."""
    import dataclasses

    from distributed import LocalCluster

    from shimmy_cli.studies.sweep import run_sweep

    n = 1000 if quick else 10000
    model, plan = sweep_plan(n, [CD], ["time_domain"])
    rows = []
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None, silence_logs=50,
    ) as cluster:  # fmt: skip
        for label, p, workers in (
            ("local pool", plan, 2),
            (
                "dask LocalCluster",
                dataclasses.replace(plan, scheduler=cluster.scheduler_address),
                2,
            ),
        ):
            start = time.perf_counter()
            frame = run_sweep(model, p, workers=workers)
            wall = time.perf_counter() - start
            rows.append(
                dict(
                    case="8 engines", method=f"time_domain, {label}", points=n, workers=workers,
                    wall_s=wall, points_per_s=n / wall, accuracy=None, ns_per_period_point=None,
                    peak_mb=peak_mb(), not_ok=int((frame.status != "ok").sum()),
                )
            )  # fmt: skip
    rows[1]["overhead_vs_pool"] = rows[1]["wall_s"] / rows[0]["wall_s"]
    return rows


def case_monte_carlo(quick: bool) -> list[dict]:
    """Critical speeds of Monte Carlo samples (stability chart), per sample."""
    from shimmy_cli.io.config import parse_config
    from shimmy_cli.studies.critical_speed import stability_chart
    from shimmy_cli.studies.parameters import models_for, parameter_sets

    n = 1000 if quick else 100000
    base = (ROOT / "configs" / "nose_gear.toml").read_text().split("[sweep]")[0]
    text = base + (
        "[sweep]\nvelocity = [300.0]\n[sweep.samples]\n"
        f"n = {n}\nseed = 1\n[sweep.samples.parameters]\n"
        'mechanical_trail = { distribution = "normal", mean = 3.0, std = 0.2 }\n'
        'pivot_stiffness = { distribution = "uniform", low = 2.2e6, high = 2.8e6 }\n'
    )
    cfg = parse_config(text, source="benchmark")
    sets = parameter_sets(cfg)
    start = time.perf_counter()
    models = models_for(cfg, sets)
    # 201 + 201 bracketing velocities (critical_speed.grid_points = 201): the chart's cost is
    # the batched eigen-solves of every sample on that grid
    chart = stability_chart(models, sets.names, sets.values, (1.0, 1e4), grid_points=201)
    wall = time.perf_counter() - start
    return [
        dict(
            case="9 Monte Carlo", method="critical speeds of samples", points=n, workers=1,
            wall_s=wall, points_per_s=n / wall, accuracy=None, ns_per_period_point=None,
            peak_mb=peak_mb(), crossings=len(chart),
        )
    ]  # fmt: skip


def case_study_time_domain(quick: bool) -> list[dict]:
    """Time domain of a Monte Carlo study: all combinations in shared batches (run_study)
    against one sweep per combination, the same work measured in the same run."""
    from shimmy_cli.io.config import parse_config
    from shimmy_cli.studies.parameters import models_for, parameter_sets
    from shimmy_cli.studies.sweep import plan_sweep, run_study, run_sweep

    n = 50 if quick else 1000
    base = (ROOT / "configs" / "nose_gear.toml").read_text().split("[sweep]")[0]
    text = base + (
        "[sweep]\nvelocity = { start = 300.0, stop = 1500.0, num = 10 }\n"
        "methods = ['time_domain']\n"
        f"[sweep.samples]\nn = {n}\nseed = 1\n[sweep.samples.parameters]\n"
        'mechanical_trail = { distribution = "normal", mean = 3.0, std = 0.2 }\n'
    )
    cfg = parse_config(text, source="benchmark")
    sets = parameter_sets(cfg)
    models = models_for(cfg, sets)
    points = n * 10
    rows = []
    start = time.perf_counter()
    for model in models:  # what a study did before its points shared batches
        run_sweep(model, plan_sweep(cfg, model))
    alone = time.perf_counter() - start
    for workers in (1, 2):
        start = time.perf_counter()
        run_study(cfg, models, sets.names, sets.values, workers=workers)
        wall = time.perf_counter() - start
        rows.append(
            dict(
                case=f"10 study, {n} x 10 V", method="time_domain, shared batches",
                points=points, workers=workers, wall_s=wall, points_per_s=points / wall,
                accuracy=None, ns_per_period_point=None, peak_mb=peak_mb(),
                one_sweep_per_sample_s=alone,
            )
        )  # fmt: skip
    rows.insert(
        0,
        dict(
            case=f"10 study, {n} x 10 V", method="time_domain, one sweep per sample",
            points=points, workers=1, wall_s=alone, points_per_s=points / alone,
            accuracy=None, ns_per_period_point=None, peak_mb=peak_mb(),
        ),
    )  # fmt: skip
    return rows


def _near_v0_text(n: int, method: str | None) -> str:
    """The near-V0 study's config (case 13): n sampled trails x 10 V in [200, 1100] in/s,
    by ``method`` (None: the default methods)."""
    base = (ROOT / "configs" / "nose_gear.toml").read_text().split("[sweep]")[0]
    methods = "" if method is None else f"methods = ['{method}']\n"
    return base + (
        "[sweep]\nvelocity = { start = 200.0, stop = 1100.0, num = 10 }\n"
        f"{methods}[sweep.samples]\nn = {n}\nseed = 1\n"
        '[sweep.samples.parameters]\nmechanical_trail = { distribution = "normal", '
        "mean = 3.0, std = 0.2 }\n"
    )


def case_near_v0(quick: bool) -> list[dict]:
    """The near-V0 study: 1,000 sampled trails x 10 V in [200, 1100] in/s (V0 195-200 in/s),
    time domain on 2 workers; the periods its slowest point took, its not_converged points,
    and its amplitudes against shooting's on the first 100 samples (an independent method)."""
    import pandas as pd

    from shimmy_cli.io.config import parse_config
    from shimmy_cli.studies.parameters import models_for, parameter_sets
    from shimmy_cli.studies.sweep import run_study

    def study(n: int, method: str) -> tuple[pd.DataFrame, float]:
        cfg = parse_config(_near_v0_text(n, method), source="benchmark")
        sets = parameter_sets(cfg)
        models = models_for(cfg, sets)
        start = time.perf_counter()
        out = run_study(cfg, models, sets.names, sets.values, workers=2)
        frame = out[0] if isinstance(out, tuple) else out
        return pd.DataFrame(frame), time.perf_counter() - start

    n = 50 if quick else 1000
    td, wall = study(n, "time_domain")
    sh, _ = study(10 if quick else 100, "shooting")
    both = td.merge(sh, on=["mechanical_trail", "V"], suffixes=("", "_shooting"))
    ok = (both.status == "ok") & (both.status_shooting == "ok")
    amps = [c for c in td.columns if c.startswith("amp_")]
    err = max(float((both[a] / both[a + "_shooting"] - 1).abs()[ok].max()) for a in amps)
    return [
        dict(case=f"13 near V0, {n} x 10 V", method="time_domain, 2 workers", points=len(td),
             workers=2, wall_s=wall, points_per_s=len(td) / wall, accuracy=err,
             ns_per_period_point=None, peak_mb=peak_mb(),
             not_ok=int((td.status == "not_converged").sum()),
             max_periods=float(td.periods.max()),
             statuses_equal_shooting=bool((both.status == both.status_shooting).all())),
    ]  # fmt: skip


def case_validate(quick: bool) -> list[dict]:
    """`shimmy validate`'s run-time estimate (2 workers) against the whole `shimmy sweep`
    process it estimates (median of 3, through the console script as case 7), for every
    bundled config and the near-V0 study, by the time domain and by the default methods."""
    import tempfile

    from shimmy_cli.models.build import load_model
    from shimmy_cli.studies.parameters import models_for, parameter_sets
    from shimmy_cli.studies.sweep import estimate_study_time, plan_sweep

    exe = shimmy_command()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        study = Path(tmp) / "near_v0_study.toml"
        study.write_text(_near_v0_text(100 if quick else 1000, "time_domain"))
        every = Path(tmp) / "near_v0_study_default_methods.toml"
        every.write_text(_near_v0_text(100 if quick else 1000, None))
        configs = sorted((ROOT / "configs").glob("*.toml"))
        for path in (configs[:2] if quick else configs) + [study, every]:
            cfg, model = load_model(path)
            if cfg.sweep is None:
                continue
            sets = parameter_sets(cfg, str(path))
            models = models_for(cfg, sets, str(path)) if sets is not None else [model]
            plans = [plan_sweep(cfg, m, source=str(path)) for m in models]
            estimate = estimate_study_time(models, plans, 2)
            walls = []
            for _ in range(1 if quick else 3):
                cmd = [*exe, "sweep", str(path), "--workers", "2", "-q", "-o",
                       str(Path(tmp) / "table.parquet")]  # fmt: skip
                start = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True)
                walls.append(time.perf_counter() - start)
            wall = float(np.median(walls))
            rows.append(
                dict(case="14 validate", method=f"{path.stem}: estimate {estimate:.2f} s",
                     points=sum(p.n_points * len(p.methods) for p in plans), workers=2,
                     wall_s=wall, points_per_s=None, accuracy=None, ns_per_period_point=None,
                     peak_mb=None, estimate_s=estimate, estimate_over_measured=estimate / wall)
            )  # fmt: skip
    return rows


ENGINES = ("numpy", "numba")

CASES = {
    "baseline": case_baseline,
    "td_1k": case_td_1k,
    "td_10k": case_td_10k,
    "grid": case_grid,
    "analytic": case_analytic,
    "shooting": case_shooting,
    "startup": case_startup,
    "dask": case_dask,
    "monte_carlo": case_monte_carlo,
    "study_td": case_study_time_domain,
    "continuation": case_continuation,
    "flops": case_flops,
    "first_run": case_first_run,
    "near_v0": case_near_v0,
    "validate": case_validate,
}


# --------------------------------------------------------------------------- driver

#: flops of one RK4 step of x' = A x + b sgn(x_m) x_m^2 for n = 3 as shimmy folds it
#: (time_domain._rk4_coefficients): the four stage rows times x, 4 x 3 products and 4 x 2 sums;
#: the four g(s) = s |s|, one product each; the earlier stages' g in s_2..s_4, 1 + 2 + 3
#: products and as many sums; x+ = [P(hA) | W] [x; g], 3 x 7 products and 3 x 6 sums.
#: (The textbook step, four full right-hand sides and stage updates, needs 122.)
FLOPS_PER_STEP = (12 + 8) + 4 + 2 * (1 + 2 + 3) + (21 + 18)


def run_child(name: str, quick: bool) -> None:
    rows = CASES[name](quick)
    sys.stdout.write(json.dumps(rows) + "\n")


def fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def table_lines(rows: list[dict]) -> tuple[list[str], float]:
    """The printed table of ``rows`` (ratios to the baseline filled in) and the arithmetic
    limit in ns per simulated period per point."""
    base = next(r for r in rows if r["case"] == "1 baseline")
    peak = next(r for r in rows if r["case"] == "peak")["gflops"]
    for r in rows:
        if r.get("points_per_s") and r is not base:
            r["ratio_to_baseline"] = r["points_per_s"] / base["points_per_s"]
    limit_ns = 32 * FLOPS_PER_STEP / peak  # 32 steps per period at the peak rate
    header = f"{'case':<26} {'method':<40} {'points':>7} {'w':>2} {'wall s':>8} {'pts/s':>10} {'accuracy':>9} {'x base':>8} {'ns/per/pt':>10} {'peak MB':>8}"
    lines = [header, "-" * len(header)]
    for r in rows:
        if r["case"] == "peak":
            continue
        lines.append(
            f"{r['case']:<26} {r['method'][:40]:<40} {r['points']:>7} {r['workers']:>2} "
            f"{fmt(r['wall_s'], '8.3f')} {fmt(r.get('points_per_s'), '10.1f')} "
            f"{fmt(r.get('accuracy'), '9.1e')} {fmt(r.get('ratio_to_baseline'), '8.1f')} "
            f"{fmt(r.get('ns_per_period_point'), '10.0f')} {fmt(r.get('peak_mb'), '8.0f')}"
        )
    lines.append(
        f"\npeak {peak:.2f} GFLOP/s on one core (dgemm); RK4 needs {FLOPS_PER_STEP} flops per step, "
        f"32 steps per period: arithmetic limit {limit_ns:.0f} ns per simulated period per point"
    )
    return lines, limit_ns


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small grids, for a smoke run")
    parser.add_argument("--case", choices=list(CASES), help=argparse.SUPPRESS)
    parser.add_argument("--json", type=Path, default=None, help="where to write the rows")
    args = parser.parse_args()
    if args.case:
        run_child(args.case, args.quick)
        return
    out = args.json or (
        ROOT / "benchmarks" / ("results-quick.json" if args.quick else "results.json")
    )
    rows: list[dict] = []
    for name in CASES:
        env = dict(os.environ)
        if name == "flops":
            env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        cmd = [sys.executable, __file__, "--case", name] + (["--quick"] if args.quick else [])
        done = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env, cwd=ROOT)
        rows += json.loads(done.stdout.strip().splitlines()[-1])
        print(f"ran {name}", file=sys.stderr)
    lines, limit_ns = table_lines(rows)
    print("\n".join(lines))
    meta = dict(
        date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), quick=args.quick,
        machine=platform.processor() or platform.machine(), cpus=os.cpu_count(),
        python=platform.python_version(), numpy=np.__version__,
        flops_per_rk4_step=FLOPS_PER_STEP, limit_ns_per_period_point=limit_ns,
    )  # fmt: skip
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
    print(f"wrote {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
