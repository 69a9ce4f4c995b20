"""Sweep orchestration: a V x C_d grid through every method, into one tidy table.

The pipeline is visible: :func:`plan_sweep` turns a config into a :class:`SweepPlan` (the
grid, the methods, the time-domain settings) and refuses bad or oversized grids;
:func:`run_sweep` runs each method over the grid and returns a pandas DataFrame with one
row per grid point, method and cycle branch. A point that fails is a row with its status,
never an exception that ends the sweep.

The time-domain method runs in fixed-size batches (the same batches whatever the worker
count, so results do not depend on it), in-process for one worker, one batch or little work
(:func:`pool_size`), otherwise in a process pool with an explicit start context: ``fork``
on Linux (the workers inherit the imported modules instead of importing numpy and scipy
again, which halves a 1,000-point sweep), ``spawn`` elsewhere.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from shimmy_cli.errors import ConfigError, ShimmyError, SolverError
from shimmy_cli.io.checkpoint import Checkpoint
from shimmy_cli.io.config import (
    MAX_VELOCITY,
    METHODS,
    ShimmyConfig,
    TimeDomainOptions,
    check_methods,
    did_you_mean,
)
from shimmy_cli.io.units import velocity_column, velocity_factor
from shimmy_cli.models.batch import ElementBatch
from shimmy_cli.models.system import ShimmyModel
from shimmy_cli.solvers.harmonic_balance import (
    HarmonicBalanceCycles,
    harmonic_balance,
    harmonic_balance_models,
)
from shimmy_cli.solvers.linear import (
    Crossing,
    critical_speeds,
    critical_speeds_batch,
    margin_of,
    neutral_counts,
    neutral_mode_count,
    neutral_mode_counts,
)
from shimmy_cli.solvers.perturbation import (
    limit_cycle_amplitude,
    limit_cycle_frequency,
    multiple_scales,
    perturbation_cycles,
)
from shimmy_cli.solvers.shooting import ShootingSettings, periodic_orbits
from shimmy_cli.solvers.time_domain import (
    KERNEL_BREAK_EVEN,
    KINK_REFINEMENT,
    LAST_POLISH_PERIODS,
    MAX_REFINED_WORK,
    ROUGH_LAW_WORK,
    SLOW_LAW_WORK,
    TimeDomainSettings,
    integrate_points,
    prepare_kernels,
    slow_law_count,
    spectrum_of,
    step_groups,
    step_plan,
    steps_for_accuracy,
    window_group,
)

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "SweepPlan",
    "default_workers",
    "estimate_run_time",
    "estimate_study_time",
    "initial_states",
    "plan_study",
    "plan_sweep",
    "pool_size",
    "resolve_initial_state",
    "run_sweep",
    "table_columns",
    "time_domain_settings",
]

#: Points per time-domain batch (the config's default): large enough to amortize numpy's
#: per-call cost.
BATCH_POINTS: int = TimeDomainOptions.model_fields["batch_points"].default
#: Fewest points a batch of the finest step groups holds.
MIN_BATCH_POINTS = 8
#: Default initial state: this much in the output state, the rest at rest.
DEFAULT_KICK = 1e-3
#: Bytes per table cell and per time-domain point, for the memory estimate.
_BYTES_PER_CELL = 24

ProgressCallback = Callable[[int, int], None]


@dataclass(frozen=True)
class SweepPlan:
    """What a sweep will compute.

    Attributes
    ----------
    velocities : (nV,) array
    damper_coefficients : (nC,) array
    methods : tuple of str
    time_domain : TimeDomainSettings
    shooting : ShootingSettings
    initial_state : (n,) array or "harmonic_balance"
    velocity_unit, velocity_factor : str or None, float
        The unit the config gave velocities in and model units per that unit; the table
        then has a column ``V_<unit>`` beside ``V`` (model units).
    damper_scaling : bool
        Time domain: integrate each V once at the model's C_d and scale (exact, Eq. 2).
    search_range : (float, float)
        Where the perturbation method looks for Hopf points, sampled at ``grid_points``.
    neutral_modes : int
        Eigenvalues that stay at 0 over the grid (free coordinates): left out of stability.
    """

    velocities: np.ndarray
    damper_coefficients: np.ndarray
    methods: tuple[str, ...]
    time_domain: TimeDomainSettings
    initial_state: np.ndarray | str
    velocity_unit: str | None = None
    velocity_factor: float = 1.0
    batch_points: int = BATCH_POINTS
    scheduler: str | None = None
    shooting: ShootingSettings = field(default_factory=ShootingSettings)
    damper_scaling: bool = True
    search_range: tuple[float, float] = (0.0, 1.0)
    grid_points: int = 2001
    neutral_modes: int = 0

    @property
    def n_points(self) -> int:
        return self.velocities.size * self.damper_coefficients.size


def start_method() -> str:
    """The pool's start context: ``fork`` on Linux (no re-import in the workers), else ``spawn``."""
    import multiprocessing

    return (
        "fork"
        if sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()
        else "spawn"
    )


def default_workers() -> int:
    """CPUs available to this process."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _available_memory() -> int:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 4 * 1024**3


def resolve_initial_state(
    config: ShimmyConfig, model: ShimmyModel, source: str = "<config>"
) -> np.ndarray | str:
    """``[time_domain] initial_state`` as a state vector, or ``"harmonic_balance"``."""
    init = config.time_domain.initial_state
    if init == "harmonic_balance":
        return "harmonic_balance"
    initial = np.zeros(model.n_states)
    values = init if init is not None else {model.states[model.output_state]: DEFAULT_KICK}
    for key, value in values.items():
        if key not in model.states:
            raise ConfigError(
                f"{source}: invalid configuration:\n  - time_domain.initial_state.{key}: "
                f"not a state of the model ({', '.join(model.states)})"
                f"{did_you_mean(key, model.states)}"
            )
        initial[model.states.index(key)] = value
    if not np.any(initial):
        raise ConfigError(
            f"{source}: invalid configuration:\n  - time_domain.initial_state: all zero; "
            "the gear would stay at rest"
        )
    return initial


def time_domain_settings(config: ShimmyConfig) -> TimeDomainSettings:
    """The integrator settings of a config's ``[time_domain]`` table."""
    td = config.time_domain
    return TimeDomainSettings(
        steps_per_period=td.steps_per_period,
        window_periods=td.window_periods,
        rtol=td.rtol,
        min_periods=td.min_periods,
        max_periods=td.max_periods,
    )


def shooting_settings(config: ShimmyConfig) -> ShootingSettings:
    """The shooting settings of a config's ``[shooting]`` table."""
    s = config.shooting
    return ShootingSettings(
        steps_per_period=s.steps_per_period, tol=s.tol, max_iterations=s.max_iterations,
        continuation_passes=s.continuation_passes,
    )  # fmt: skip


def _gib(n_bytes: float) -> str:
    gib = n_bytes / 1024**3
    return f"{gib:,.0f}" if gib >= 10 else f"{gib:.2g}"


def plan_sweep(
    config: ShimmyConfig,
    model: ShimmyModel,
    methods: list[str] | None = None,
    source: str = "<config>",
    memory_limit: int | None = None,
    scheduler: str | None = None,
    neutral_modes: int | None = None,
) -> SweepPlan:
    """Check a config's ``[sweep]`` and ``[time_domain]`` tables against the model
    (``neutral_modes``: the model's count over the search range, if already known).

    Raises
    ------
    ConfigError
        No ``[sweep]`` table, an unknown method, an initial state naming an unknown state,
        or a grid whose table would not fit in memory (with the estimate and how to split).
    """
    if config.sweep is None:
        raise ConfigError(
            f"{source}: no [sweep] table; add one, e.g.\n"
            "  [sweep]\n  velocity = { start = 150.0, stop = 1500.0, num = 60 }"
        )
    sweep = config.sweep
    chosen = check_methods(sweep.methods if methods is None else methods, "methods")
    n_v = sweep.velocity.count()
    if model.swept_damper is None and sweep.damper_coefficient:
        raise ConfigError(
            f"{source}: invalid configuration:\n  - sweep.damper_coefficient: the model has no "
            "damper to sweep (no damper_coefficient, and no quadratic_damper element or "
            "[model] swept_damper)"
        )
    cds = sweep.damper_coefficient or [
        np.nan if model.damper_coefficient is None else model.damper_coefficient
    ]
    n_points = n_v * len(cds)
    rows = n_points * len(chosen)
    cells = rows * (model.n_states + 10)
    need = cells * _BYTES_PER_CELL
    limit = memory_limit if memory_limit is not None else _available_memory() // 2
    if need > limit:
        parts = int(np.ceil(need / limit))
        raise ConfigError(
            f"{source}: sweep.velocity: the grid has {n_points:,} points x {len(chosen)} "
            f"method{'s' if len(chosen) > 1 else ''}; its table would need about "
            f"{_gib(need)} GiB, more than the {_gib(limit)} GiB at hand. Split the velocity "
            f"range into {parts:,} or more configs and run them one by one."
        )
    velocities = sweep.velocity.velocities()
    if velocities.size == 0 or not np.all(np.isfinite(velocities)):
        raise ConfigError(f"{source}: sweep.velocity: the grid is empty or not finite")
    unit = sweep.velocity.unit
    if unit is not None:
        if config.units is None:
            raise ConfigError(
                f"{source}: invalid configuration:\n  - sweep.velocity.unit: {unit!r} needs the "
                'model\'s length unit to convert to; add [units] length = "in" (or m, cm, mm, ft)'
            )
        velocities = velocities * velocity_factor(unit, config.units.length)
        if velocities.max() > MAX_VELOCITY:  # the cap is the model's: V K1 must stay finite
            raise ConfigError(
                f"{source}: invalid configuration:\n  - sweep.velocity: {velocities.max():.6g} "
                f"{config.units.length}/s (from {unit}) is past the largest velocity, "
                f"{MAX_VELOCITY:g} {config.units.length}/s"
            )

    td = config.time_domain
    initial = resolve_initial_state(config, model, source)
    settings = time_domain_settings(config)
    shooting = shooting_settings(config)
    lo, hi = config.critical_speed.velocity_range
    search = (min(lo, float(velocities.min())), max(hi, float(velocities.max()) * 1.001 + 1e-9))
    return SweepPlan(
        velocities=velocities,
        damper_coefficients=np.array(cds, dtype=float),
        methods=tuple(chosen),
        time_domain=settings,
        initial_state=initial,
        velocity_unit=unit,
        batch_points=td.batch_points,
        scheduler=scheduler if scheduler is not None else config.executor.scheduler(),
        velocity_factor=velocity_factor(unit, config.units.length) if unit else 1.0,
        shooting=shooting,
        # x(t) C_d / C_d' solves Eq. (2) with C_d' only if the damper is the one nonlinearity
        damper_scaling=td.damper_scaling and model.only_swept_damper,
        search_range=search,
        grid_points=config.critical_speed.grid_points,
        neutral_modes=(
            neutral_mode_count(model, np.linspace(*search, 64))
            if neutral_modes is None
            else int(neutral_modes)
        ),
    )


def plan_study(
    config: ShimmyConfig,
    models: list[ShimmyModel],
    methods: list[str] | None = None,
    source: str = "<config>",
    scheduler: str | None = None,
) -> list[SweepPlan]:
    """:func:`plan_sweep` of each combination of a study: the neutral modes of all the models
    in one batched solve and the memory at hand read once, not once a combination each.

    Raises
    ------
    ConfigError
        As :func:`plan_sweep`, for the first combination it refuses.
    """
    limit = _available_memory() // 2
    first = plan_sweep(config, models[0], methods, source, limit, scheduler)
    counts = neutral_mode_counts(models, np.linspace(*first.search_range, 64))
    return [first] + [
        plan_sweep(config, m, methods, source, limit, scheduler, neutral_modes=c)
        for m, c in zip(models[1:], counts[1:], strict=True)
    ]


def pool_size(
    model: ShimmyModel, plan: SweepPlan, workers: int, batches: int | None = None,
    combinations: int = 1, spectra: np.ndarray | None = None,
) -> int:  # fmt: skip
    """Processes the time domain will really use: 1 (in-process) for one worker, one batch,
    or, for smooth laws, less work than POOL_BREAK_EVEN seconds (``combinations`` models
    like ``model``, a study's), where forking a pool costs more than it saves.

    ``batches`` is the number of batches left to run (all of the plan's by default);
    ``spectra``, the eigenvalues of A at the plan's velocities, if the caller has them."""
    if "time_domain" not in plan.methods or workers <= 1:
        return 1
    if batches is None:
        a = model.state_matrix(_time_domain_velocities(model, plan)[0])
        batches = len(time_domain_batches(a, model.phase_state, plan))
    if batches <= 1:
        return 1
    batch = ElementBatch.from_model(model, 1)
    # the estimate knows kinked and steep laws least (freeplay's cost varies 100x with the
    # orbit): those always take the pool
    smooth = not (batch.kinked or batch.steep)
    if smooth and combinations * _time_domain_seconds(model, plan, spectra) < POOL_BREAK_EVEN:
        return 1
    return min(workers, batches)


#: Seconds of time-domain work in one process below which the pool is not used (the
#: windows share the workers' cores as threads there): forking the workers and collecting
#: their batches costs ~0.1-0.2 s (the 1,000-point benchmark, 0.07 s of kernel work, took
#: 0.16 s on 2 workers and 0.07 s in-process, one thread).
POOL_BREAK_EVEN = 0.5


def _time_domain_seconds(
    model: ShimmyModel, plan: SweepPlan, spectra: np.ndarray | None = None
) -> float:
    """The time domain's work in one process at the benchmark rates: numpy's steps (their
    bulk and the slowest point's sequential steps), or the compiled kernels where numpy's
    would take longer than KERNEL_BREAK_EVEN, as compiled_kernels chooses."""
    repeat = 1 if plan.damper_scaling else plan.damper_coefficients.size
    work = np.repeat(_time_domain_work(model, plan, spectra), repeat)
    slow = slow_law_count(ElementBatch.from_model(model, 1))
    numpy_seconds = _numpy_time_domain_seconds(work, 1, slow)
    if numpy_seconds < KERNEL_BREAK_EVEN:
        return numpy_seconds
    return float(work.sum()) / KERNEL_PERIOD_RATE


def _numpy_time_domain_seconds(
    work: np.ndarray, processes: int, slow_laws: int = 0, weight: float = 1.0,
    groups: tuple[np.ndarray, np.ndarray] | None = None,
) -> float:  # fmt: skip
    """numpy's steps for time-domain ``work`` (base-step periods per point, each point
    standing for ``weight``): its bulk over the processes, and the batched steps that run
    in turn (~0.4 ms a base-step period): the slowest point's, or with ``groups`` (each
    point's window group and its windows' base-step periods, :func:`_time_domain_load`)
    each group's slowest, the groups one after the other over the processes; each of
    ``slow_laws`` laws off the paper damper's closed path adds SLOW_LAW_WORK times that (as
    :func:`~shimmy_cli.solvers.time_domain.numpy_seconds`)."""
    bulk = float(work.sum()) * weight / NUMPY_PERIOD_RATE / processes
    if groups is None:
        bulk += float(work.max()) * 4e-4
    else:
        group, windows = groups
        longest = [float(windows[group == g].max()) for g in np.unique(group)]
        bulk += max(max(longest), sum(longest) / processes) * 4e-4
    return bulk * (1 + SLOW_LAW_WORK * slow_laws)


#: Points per second per process of each method on the bundled example, from
#: benchmarks/README.md (2 cores, 2026-12): the basis of :func:`estimate_run_time`.
RATES = {"perturbation": 5e5, "harmonic_balance": 8e4, "time_domain": 6e3, "shooting": 2.5e4}
#: Time-domain point-periods (at the base step) per second and process: numpy's steps and
#: the compiled kernels; and what loading the kernels costs a process (s: benchmark case 12,
#: the window loaded from the cache and run, 0.61 s; 0.7-0.9 s in whole `shimmy sweep`s).
NUMPY_PERIOD_RATE, KERNEL_PERIOD_RATE, KERNEL_LOAD_SECONDS = 3e5, 1e6, 0.8
#: A whole `shimmy sweep`'s own cost: its imports, the critical speeds and the table (s;
#: `--methods perturbation` on the bundled configs took 0.54-0.61 s, 2026-12-18).
SWEEP_FIXED_SECONDS = 0.55
#: Each further combination of a study: its model, plan and rows (s; 0.4 s for the
#: 1,000-sample near-V0 study, which took 2.4 s as a whole process).
COMBINATION_SECONDS = 5e-4
#: A study's crossing search per combination (s): a fixed part (its bisection, 0.2 ms for
#: the paper's two crossings) and one per grid velocity, by the model's size: the Hurwitz
#: test up to 4 states (0.15 / 0.4 us; 0.59 s and 1.13 s for 1,000 combinations of 3 and 4
#: states at the default 2,001 grid points), eigenvalues beyond.
CROSSING_SECONDS = 2e-4
CROSSING_GRID_SECONDS = {1: 1.5e-7, 2: 1.5e-7, 3: 1.5e-7, 4: 4e-7}
CROSSING_EIGEN_SECONDS = 4.3e-6
#: A study's further combination's own multiple-scales rows and harmonic-balance rows (s;
#: the near-V0 study of 200 and 1,000 samples, 2026-12-18: 1.6 and 0.85 ms a combination in
#: all, less its model, plan and crossings; its one-element models' cycles in one batch).
PERTURBATION_MODEL_SECONDS, HARMONIC_BALANCE_MODEL_SECONDS = 4.5e-4, 3.5e-4
#: Shooting's seeds, Newton passes and continuation per model (s; the bundled configs: 0.07 s
#: a model over bautin's 21, 0.15 s for subcritical alone), times 8 for a steep law and
#: KINK_REFINEMENT for a kinked one.
SHOOTING_MODEL_SECONDS = 0.1


def _time_domain_work(
    model: ShimmyModel, plan: SweepPlan, spectra: np.ndarray | None = None
) -> np.ndarray:
    """Per velocity, the periods the time domain should take, in base-step periods
    (:func:`_time_domain_load`)."""
    return _time_domain_load(model, plan, spectra)[0]


def _time_domain_load(
    model: ShimmyModel, plan: SweepPlan, spectra: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per velocity, the periods the time domain should take, in base-step periods: about
    nine time constants 1 / |growth| (ln 1e4), at least ~24, at most max_periods (or, with
    elements, the last polish's periods: Newton's method solves a slow approach there),
    times the step's refinement near V0 (``steps_for_accuracy``); its window group g
    (ceil log2 of that refinement, as step_plan's but for its radius cap and a kink's finer
    steps) and its windows' batched steps in base-step periods (its periods times 2^g, as
    its group's windows take them); ``spectra``: A's eigenvalues at the plan's velocities,
    if known."""
    s = np.linalg.eigvals(model.state_matrix(plan.velocities)) if spectra is None else spectra
    lead = s[np.arange(s.shape[0]), s.real.argmax(axis=1)]
    cycles = np.abs(lead.imag) / (2 * np.pi) / np.maximum(np.abs(lead.real), 1e-12)
    td = plan.time_domain
    periods = np.minimum(24 + 9 * cycles, td.max_periods)
    if model.elements:
        periods = np.minimum(periods, LAST_POLISH_PERIODS)
    refine = steps_for_accuracy(np.abs(lead.imag), lead.real, td.steps_per_period, td.rtol)
    work = periods * refine / td.steps_per_period
    group = window_group(refine / td.steps_per_period)
    # past MAX_REFINED_WORK times the base step a point gets proportionally fewer periods
    capped = np.minimum(work, td.max_periods * MAX_REFINED_WORK)
    return capped, group, periods * (capped / work) * 2.0**group


def estimate_study_time(
    models: list[ShimmyModel],
    plans: list[SweepPlan],
    workers: int = 1,
    combinations: int | None = None,
) -> float:
    """A rough wall-time estimate, in seconds, of the sweeps of ``models`` run as one study
    (their time-domain points share batches and the pool, their crossings are found
    together, their one-element models' harmonic balance is one batch), from the benchmark
    rates. With ``combinations`` past len(models), the models are a spread part of a study
    of that many (:meth:`~shimmy_cli.studies.parameters.ParameterSets.spread`), each one
    standing for combinations / len(models) of them.

    The time domain costs the cheaper of numpy's steps and the compiled kernels with their
    load, as :func:`~shimmy_cli.solvers.time_domain.compiled_kernels` chooses: its bulk at
    the rates above over the processes, and for numpy the batched steps that run in turn
    (each window group's slowest point, the groups one after the other: their per-step
    cost), times ROUGH_LAW_WORK for a kinked or steep law (as the time domain's own
    forecast). The kernels' load is counted once, whether the time domain or shooting
    (a steep law's, or more than KERNEL_BREAK_EVEN seconds of it) takes them first.
    """
    count = max(combinations or len(models), len(models))
    weight = count / len(models)  # combinations each model stands for
    fixed = SWEEP_FIXED_SECONDS + COMBINATION_SECONDS * (count - 1)
    total = 0.0  # the models' own costs, each once
    works, groups, windows_all = [], [], []
    slow = 0
    rough = 1.0  # numpy's forecast of a kinked or steep law runs under, as the time domain's
    shooting = 0.0
    shooting_loads = False  # whether shooting takes the kernels (a steep law's always does)
    for model, plan in zip(models, plans, strict=True):
        batch = ElementBatch.from_model(model, 1)
        # kinked laws take KINK_REFINEMENT times the steps
        refine = KINK_REFINEMENT if batch.kinked else 1
        for method in plan.methods:
            if method == "perturbation":
                total += plan.n_points / RATES[method]
                if count > 1:  # a study's crossings; one model's are in the fixed cost
                    grid = CROSSING_GRID_SECONDS.get(model.n_states, CROSSING_EIGEN_SECONDS)
                    total += CROSSING_SECONDS + grid * plan.grid_points
                    total += PERTURBATION_MODEL_SECONDS
            elif method == "time_domain":
                repeat = 1 if plan.damper_scaling else plan.damper_coefficients.size
                work, group, windows = _time_domain_load(model, plan)
                works.append(np.repeat(refine * work, repeat))
                groups.append(np.repeat(group, repeat))
                windows_all.append(np.repeat(refine * windows, repeat))
                slow = max(slow, slow_law_count(batch))
                if batch.kinked or batch.steep:
                    rough = ROUGH_LAW_WORK
            elif method == "shooting":
                steep = 8 if batch.steep else refine
                shooting += steep * (SHOOTING_MODEL_SECONDS + plan.velocities.size / RATES[method])
                shooting_loads |= batch.steep
            else:  # harmonic balance; several elements take its continuation (~0.2 s)
                total += plan.velocities.size / RATES[method]
                total += 0.0 if model.only_swept_damper else 0.2
                total += HARMONIC_BALANCE_MODEL_SECONDS if count > 1 else 0.0
    # shooting's flows take the kernels once their numpy work passes the break-even
    shooting_loads |= shooting * weight > KERNEL_BREAK_EVEN
    total = fixed + (total + shooting) * weight
    kernels_loaded = False
    if works:
        work = np.concatenate(works)
        procs = pool_size(models[0], plans[0], workers) if count == 1 else max(workers, 1)
        batched = (np.concatenate(groups), np.concatenate(windows_all))
        numpy_seconds = _numpy_time_domain_seconds(work, procs, slow, weight, batched) * rough
        kernel_seconds = work.sum() * weight / KERNEL_PERIOD_RATE / procs
        kernels_loaded = kernel_seconds + KERNEL_LOAD_SECONDS < numpy_seconds
        total += kernel_seconds if kernels_loaded else numpy_seconds
    # loaded once, for whichever method takes the kernels first
    return total + (KERNEL_LOAD_SECONDS if kernels_loaded or shooting_loads else 0.0)


def estimate_run_time(model: ShimmyModel, plan: SweepPlan, workers: int = 1) -> float:
    """A rough wall-time estimate of a sweep, in seconds (:func:`estimate_study_time`)."""
    return estimate_study_time([model], [plan], workers)


def table_columns(model: ShimmyModel) -> list[str]:
    """Columns of the sweep table, in order."""
    amps = [f"amp_{s}" for s in model.states]
    return [
        "V", "Cd", "method", "branch", *amps, "omega", "frequency_hz", "stability", "status",
        "simulated_time", "periods", "floquet_max", "floquet_trivial_error",
        "newton_iterations", "reason",
    ]  # fmt: skip


def run_sweep(
    model: ShimmyModel,
    plan: SweepPlan,
    workers: int = 1,
    progress: ProgressCallback | None = None,
    checkpoint: Checkpoint | None = None,
) -> pd.DataFrame:
    """Run every method of ``plan`` over its grid; returns a pandas DataFrame.

    ``progress(done, total)`` is called as grid points finish (time domain) or as a whole
    method finishes (the analytic methods). With a ``checkpoint``, finished time-domain
    batches are saved as they come and batches saved by an earlier run are reused.
    """
    results, processes = _run_models([model], [plan], workers, progress, checkpoint)
    columns, folds = results[0]
    frame = _sweep_frame(model, plan, columns, folds)
    frame.attrs["processes"] = processes
    return frame


def _run_models(
    models: list[ShimmyModel],
    plans: list[SweepPlan],
    workers: int,
    progress: ProgressCallback | None,
    checkpoint: Checkpoint | None,
) -> tuple[list[tuple[dict[str, np.ndarray], list[Any]]], int]:
    """Every method over every model's grid: each model's row columns and folds, and the
    processes the time domain used. The time-domain points of all models are integrated
    together, and a study's crossings are found in one batched search."""
    total = sum(p.n_points * len(p.methods) for p in plans)
    done = 0

    def advance(n: int) -> None:
        nonlocal done
        done += n
        if progress is not None:
            progress(done, total)

    methods = plans[0].methods
    time_domain, processes = (
        _time_domain_study(models, plans, workers, advance, checkpoint)
        if "time_domain" in methods
        else ([None] * len(models), 1)
    )
    crossings = (
        critical_speeds_batch(models, plans[0].search_range, plans[0].grid_points)
        if "perturbation" in methods and len(models) > 1
        else [None] * len(models)
    )
    cycles = (
        _harmonic_balance_study(models, plans)
        if "harmonic_balance" in methods and len(models) > 1
        else [None] * len(models)
    )
    results = [
        _sweep_rows(model, plan, advance, td, cr, hb)
        for model, plan, td, cr, hb in zip(
            models, plans, time_domain, crossings, cycles, strict=True
        )
    ]
    return results, processes


def _harmonic_balance_study(
    models: list[ShimmyModel], plans: list[SweepPlan]
) -> list[HarmonicBalanceCycles | None]:
    """A study's harmonic-balance cycles in batches of models that share their element
    (``harmonic_balance_models``), for the models whose C_d only scales the amplitudes and
    whose velocities are the first plan's; None for the others (solved model by model)."""
    velocities = plans[0].velocities
    batched = [
        i
        for i, (model, plan) in enumerate(zip(models, plans, strict=True))
        if model.only_swept_damper and np.array_equal(plan.velocities, velocities)
    ]
    out: list[HarmonicBalanceCycles | None] = [None] * len(models)
    found = harmonic_balance_models([models[i] for i in batched], velocities)
    for i, hb in zip(batched, found, strict=True):
        out[i] = hb
    return out


def _sweep_rows(
    model: ShimmyModel,
    plan: SweepPlan,
    advance: Callable[[int], None],
    time_domain: dict[str, Any] | None = None,
    crossings: list[Crossing] | None = None,
    cycles: HarmonicBalanceCycles | None = None,
) -> tuple[dict[str, np.ndarray], list[tuple[float, float]]]:
    """Every method's rows, as one dict of columns, and the folds shooting found.

    ``time_domain``: the time-domain rows, already integrated; ``crossings``: the model's
    stability crossings and ``cycles`` its harmonic-balance cycles, if already found.
    ``advance(n)`` is told of each method's points."""
    parts = []
    folds: list[tuple[float, float]] = []
    for method in plan.methods:
        if method == "perturbation":
            parts.append(_perturbation_rows(model, plan, crossings))
        elif method == "harmonic_balance":
            parts.append(_harmonic_balance_rows(model, plan, cycles))
        elif method == "shooting":
            rows, folds = _shooting_rows(model, plan)
            parts.append(rows)
        else:
            parts.append(time_domain)
            continue  # its points were counted as its batches finished
        advance(plan.n_points)
    return _concat_columns(parts), (folds if "shooting" in plan.methods else [])


def _concat_columns(parts: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Row dicts with the same columns, one after the other."""
    return {key: np.concatenate([np.asarray(p[key]) for p in parts]) for key in parts[0]}


def _sweep_frame(
    model: ShimmyModel,
    plan: SweepPlan,
    rows: dict[str, np.ndarray],
    folds: list[Any],
    leading: tuple[str, ...] = (),
) -> pd.DataFrame:
    """The table from row columns: sorted by ``leading`` columns (a study's parameters, in
    the order of its combinations, as ``_combination``), then method, C_d, V and branch."""
    import pandas as pd

    rank = {name: k for k, name in enumerate(METHODS)}
    keys = [rows["branch"], rows["V"], rows["Cd"], [rank.get(x, len(rank)) for x in rows["method"]]]
    order = np.lexsort([*keys, rows["_combination"]] if leading else keys)  # stable, as pandas'
    columns = {}
    for col in (*leading, *table_columns(model)):
        values = np.asarray(rows[col])[order]
        if col in ("stability", "reason"):  # object: None where there is none, not NaN
            values = values.astype(object)
            values[pd.isna(values)] = None
            values = pd.Series(values, dtype=object)
        elif col == "newton_iterations":
            values = pd.array(values, dtype="Int64")
        columns[col] = values
    frame = pd.DataFrame(columns)
    if plan.velocity_unit is not None:
        at = len(leading) + 1
        frame.insert(at, velocity_column(plan.velocity_unit), frame["V"] / plan.velocity_factor)
    frame.attrs["folds"] = folds
    return frame


def _grid(plan: SweepPlan) -> tuple[np.ndarray, np.ndarray]:
    """(V, C_d) of every point, C_d slowest."""
    cd, v = np.meshgrid(plan.damper_coefficients, plan.velocities, indexing="ij")
    return v.ravel(), cd.ravel()


def _rows(
    model: ShimmyModel,
    method: str,
    v: np.ndarray,
    cd: np.ndarray,
    amplitude: np.ndarray,
    omega: np.ndarray,
    stability: np.ndarray,
    status: np.ndarray,
    branch: np.ndarray | None = None,
    simulated_time: np.ndarray | None = None,
    periods: np.ndarray | None = None,
    extra: dict[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    k = v.size
    nan = np.full(k, np.nan)
    rows: dict[str, Any] = {
        "V": v,
        "Cd": cd,
        "method": np.full(k, method, dtype=object),
        "branch": np.zeros(k, dtype=np.int64) if branch is None else branch.astype(np.int64),
    }
    for i, name in enumerate(model.states):
        rows[f"amp_{name}"] = amplitude[:, i]
    rows["omega"] = omega
    rows["frequency_hz"] = omega / (2 * np.pi)
    rows["stability"] = stability
    rows["status"] = status
    rows["simulated_time"] = nan if simulated_time is None else simulated_time
    rows["periods"] = nan if periods is None else periods
    extra = extra or {}
    rows["floquet_max"] = extra.get("floquet_max", nan)
    rows["floquet_trivial_error"] = extra.get("floquet_trivial_error", nan)
    rows["newton_iterations"] = extra.get("newton_iterations", np.full(k, np.nan))
    rows["reason"] = extra.get("reason", np.full(k, None, dtype=object))
    # a number that is not finite is no result (a C_d of 5e-324 gives inf): never "ok"
    bad = (np.asarray(status) == "ok") & ~(
        np.all(np.isfinite(amplitude), axis=1) & (np.isfinite(omega) | (amplitude.max(axis=1) == 0))
    )
    if bad.any():
        rows["status"] = np.where(bad, "not_converged", np.asarray(status, dtype=object))
        reason = np.array(rows["reason"], dtype=object)
        reason[bad] = "the amplitude or frequency is not a finite number"
        rows["reason"] = reason
        for name in model.states:  # no result: empty, as every not_converged row's
            rows[f"amp_{name}"] = np.where(bad, np.nan, rows[f"amp_{name}"])
        rows["stability"] = np.where(bad, None, np.asarray(stability, dtype=object))
    return rows


#: A growth rate within this fraction of the spectral radius is V0 itself, to rounding.
_BOUNDARY = 1e-13


def _without_cycle(
    model: ShimmyModel, v: np.ndarray, neutral: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Status, amplitude and reason where a method finds no cycle: ``no_cycle`` (amplitude
    0) if the gear is linearly stable, else ``diverged`` (no cycle bounds the growth;
    amplitude NaN), with why. At V0 to rounding the cycle has shrunk to amplitude 0:
    ``no_cycle`` too."""
    spectra = np.linalg.eigvals(model.state_matrix(v))
    size = np.abs(spectra).max(axis=-1, initial=0.0)
    stable = margin_of(spectra, neutral) <= _BOUNDARY * size
    status = np.where(stable, "no_cycle", "diverged").astype(object)
    amplitude = np.where(stable[:, None], 0.0, np.full((v.size, model.n_states), np.nan))
    # a real eigenvalue alone past the axis is a static divergence: nothing oscillates
    growing = spectra.real > _BOUNDARY * size[:, None]
    swinging = np.abs(spectra.imag) > 1e-9 * np.maximum(np.abs(spectra), 1e-300)
    static = ~stable & ~(growing & swinging).any(axis=-1)
    reason = np.where(
        static, _STATIC_DIVERGENCE, np.where(stable, None, _NO_BOUNDING_CYCLE)
    ).astype(object)
    return status, amplitude, reason


_NO_BOUNDING_CYCLE = (
    "rest is unstable and the method found no cycle that bounds the growth; it finds "
    "symmetric periodic cycles only, so a bounded motion that is not one (asymmetric, "
    "irregular, or a deflected rest) is not ruled out: the time domain would show it"
)
_STATIC_DIVERGENCE = (
    "rest is unstable through a real eigenvalue only (a static divergence): no cycle grows "
    "from it, and a deflected equilibrium the elements may hold the gear at is not looked for"
)


def _perturbation_rows(
    model: ShimmyModel, plan: SweepPlan, crossings: list[Crossing] | None = None
) -> dict[str, Any]:
    """Multiple-scales rows; ``crossings``: the model's, if already found (a study finds
    every combination's together)."""
    if not model.only_swept_damper:
        return _per_damper_coefficient(model, plan, "perturbation", crossings)
    v, cd = _grid(plan)
    status, amplitude, reason = _without_cycle(model, v, plan.neutral_modes)
    omega = np.full(v.size, np.nan)
    stability = np.full(v.size, None, dtype=object)
    if crossings is None:
        crossings = critical_speeds(model, plan.search_range, plan.grid_points)
    hopf = [c for c in crossings if c.kind == "hopf"]
    if hopf:
        # each point takes the multiple-scales result of the nearest Hopf point
        nearest = np.abs(v[:, None] - np.array([c.V0 for c in hopf])[None, :]).argmin(axis=1)
        for j, crossing in enumerate(hopf):
            sel = np.flatnonzero(nearest == j)
            try:
                r = multiple_scales(model, crossing)
            except SolverError:  # a degenerate Hopf point fails its own points, not the sweep
                status[sel], amplitude[sel] = "not_converged", np.nan
                continue
            amp = limit_cycle_amplitude(r, v[sel], cd[sel])
            has = amp.max(axis=1) > 0
            idx = sel[has]
            amplitude[idx] = amp[has]
            omega[idx] = limit_cycle_frequency(r, v[idx])
            stability[idx] = "stable" if r.criticality == "supercritical" else "unstable"
            status[idx] = "ok"
    reason[status != "diverged"] = None  # a cycle found, or a degenerate Hopf point
    return _rows(
        model, "perturbation", v, cd, amplitude, omega, stability, status,
        extra={"reason": reason},
    )  # fmt: skip


def _per_damper_coefficient(
    model: ShimmyModel, plan: SweepPlan, method: str, crossings: list[Crossing] | None = None
) -> dict[str, Any]:
    """Rows of a model whose amplitudes do not scale as 1 / C_d (more elements than the
    damper): the method runs again at every C_d of the grid."""
    parts = []
    for cd in plan.damper_coefficients:
        at = model if np.isnan(cd) else model.with_damper_coefficient(float(cd))
        one = replace(plan, damper_coefficients=np.array([cd]))
        if method == "perturbation":
            parts.append(_cycle_rows(at, one, method, _perturbation_cycles(at, one, crossings)))
        elif method == "harmonic_balance":
            parts.append(_cycle_rows(at, one, method, harmonic_balance(at, one.velocities)))
        else:
            parts.append(_shooting_rows(at, one))
    if method == "shooting":
        return _concat_columns([r for r, _ in parts]), [f for _, fs in parts for f in fs]
    return _concat_columns(parts)


def _perturbation_cycles(
    model: ShimmyModel, plan: SweepPlan, crossings: list[Crossing] | None
) -> Any:
    """Every first-order cycle at the plan's velocities, each velocity from its nearest
    Hopf point; a degenerate Hopf point's velocities get a ``not_converged`` entry."""
    from types import SimpleNamespace

    v = plan.velocities
    if crossings is None:
        crossings = critical_speeds(model, plan.search_range, plan.grid_points)
    hopf = [c for c in crossings if c.kind == "hopf"]
    parts = []
    if hopf:
        nearest = np.abs(v[:, None] - np.array([c.V0 for c in hopf])[None, :]).argmin(axis=1)
        for j, crossing in enumerate(hopf):
            sel = np.flatnonzero(nearest == j)
            try:
                cycles = perturbation_cycles(multiple_scales(model, crossing), v[sel])
            except SolverError:  # a degenerate Hopf point fails its own points, not the sweep
                k = sel.size
                parts.append((sel, np.full((k, model.n_states), np.nan), np.full(k, np.nan),
                              np.zeros(k, dtype=bool), np.zeros(k, dtype=bool)))  # fmt: skip
                continue
            parts.append((sel[cycles.velocity_index], cycles.amplitude, cycles.omega,
                          cycles.stable, cycles.converged))  # fmt: skip
    if not parts:
        parts = [(np.zeros(0, dtype=int), np.zeros((0, model.n_states)), np.zeros(0),
                  np.zeros(0, dtype=bool), np.zeros(0, dtype=bool))]  # fmt: skip
    index, amplitude, omega, stable, converged = (
        np.concatenate(x) for x in zip(*parts, strict=True)
    )
    order = np.lexsort((amplitude[:, model.phase_state], index))
    return SimpleNamespace(
        velocity_index=index[order], velocity=v[index[order]], amplitude=amplitude[order],
        omega=omega[order], stable=stable[order], converged=converged[order],
        damper_coefficient=model.damper_coefficient,
    )  # fmt: skip


def _cycle_rows(
    model: ShimmyModel,
    plan: SweepPlan,
    method: str,
    cycles: Any,
    extra: dict[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Rows of a method that finds cycles at the model's C_d (harmonic balance, shooting).

    ``cycles`` has per-cycle ``velocity_index`` (sorted), ``velocity``, ``amplitude``,
    ``omega``, ``stable``, ``converged`` and ``damper_coefficient``; a velocity with no cycle
    gets one row from :func:`_without_cycle`. The block is then scaled to every C_d (amplitudes
    exactly as 1 / C_d, Eq. 2).
    """
    ok = cycles.converged
    listed = np.zeros(plan.velocities.size, dtype=bool)
    listed[cycles.velocity_index] = True
    empty_v = plan.velocities[~listed]
    n_e = empty_v.size
    empty_status, empty_amplitude, empty_reason = _without_cycle(model, empty_v, plan.neutral_modes)
    first = np.searchsorted(cycles.velocity_index, cycles.velocity_index, side="left")
    block = {
        "omega": np.concatenate([np.where(ok, cycles.omega, np.nan), np.full(n_e, np.nan)]),
        "stability": np.concatenate([
            np.where(ok, np.where(cycles.stable, "stable", "unstable"), None).astype(object),
            np.full(n_e, None, dtype=object),
        ]),
        "status": np.concatenate([np.where(ok, "ok", "not_converged").astype(object), empty_status]),
        "branch": np.concatenate([np.where(ok, np.arange(ok.size) - first, 0), np.zeros(n_e, dtype=int)]),
    }  # fmt: skip
    extra = {"reason": np.full(ok.size, None, dtype=object), **(extra or {})}
    for key, values in extra.items():
        pad = empty_reason if key == "reason" else np.full(n_e, np.nan, dtype=values.dtype)
        block[key] = np.concatenate([values, pad])
    v = np.concatenate([cycles.velocity, empty_v])
    amplitude = np.concatenate([np.where(ok[:, None], cycles.amplitude, np.nan), empty_amplitude])
    n_c, k = plan.damper_coefficients.size, v.size
    # exactly 1 / C_d (Eq. 2) for the damper alone; else the plan holds the model's C_d only
    scale = (
        np.repeat(cycles.damper_coefficient / plan.damper_coefficients, k)
        if n_c > 1 or not np.isnan(plan.damper_coefficients[0])
        else np.ones(k)
    )
    tiled = {key: np.tile(values, n_c) for key, values in block.items()}
    base = ("omega", "stability", "status", "branch")
    return _rows(
        model, method, np.tile(v, n_c), np.repeat(plan.damper_coefficients, k),
        np.tile(amplitude, (n_c, 1)) * scale[:, None],
        tiled["omega"], tiled["stability"], tiled["status"], branch=tiled["branch"],
        extra={key: values for key, values in tiled.items() if key not in base},
    )  # fmt: skip


def _harmonic_balance_rows(
    model: ShimmyModel, plan: SweepPlan, cycles: HarmonicBalanceCycles | None = None
) -> dict[str, Any]:
    """Harmonic-balance rows; ``cycles``: the model's at its C_d, if already found."""
    if not model.only_swept_damper:
        return _per_damper_coefficient(model, plan, "harmonic_balance")
    if cycles is None:  # C_d only scales the amplitudes
        cycles = harmonic_balance(model, plan.velocities)
    return _cycle_rows(model, plan, "harmonic_balance", cycles)


def _shooting_rows(model: ShimmyModel, plan: SweepPlan) -> tuple[dict[str, Any], list]:
    """Periodic orbits by shooting at the model's C_d, scaled exactly to every C_d."""
    if not model.only_swept_damper and plan.damper_coefficients.size > 1:
        return _per_damper_coefficient(model, plan, "shooting")
    orbits, folds = periodic_orbits(model, plan.velocities, settings=plan.shooting)
    extra = {
        "floquet_max": orbits.floquet_max,
        "floquet_trivial_error": orbits.trivial_error,
        "newton_iterations": orbits.newton_iterations.astype(float),
        "reason": orbits.reason,
    }
    return _cycle_rows(model, plan, "shooting", orbits, extra), folds


def initial_states(
    model: ShimmyModel, initial_state: np.ndarray | str, v: np.ndarray, cd: np.ndarray
) -> np.ndarray:
    """x(0) of every point (V, C_d): the configured state, or for ``"harmonic_balance"`` the
    largest stable harmonic-balance cycle (the default kick where there is none)."""
    if not isinstance(initial_state, str):
        return np.broadcast_to(initial_state, (v.size, model.n_states)).copy()
    x0 = np.zeros((v.size, model.n_states))
    x0[:, model.output_state] = DEFAULT_KICK
    if not model.only_swept_damper:  # no exact scaling in C_d: harmonic balance at each C_d
        for c in np.unique(cd[~np.isnan(cd)]) if np.any(~np.isnan(cd)) else [np.nan]:
            sel = np.flatnonzero(cd == c) if not np.isnan(c) else np.arange(v.size)
            at = model if np.isnan(c) else model.with_damper_coefficient(float(c))
            x0[sel] = _harmonic_balance_starts(at, v[sel], x0[sel])
        return x0
    return _harmonic_balance_starts(model, v, x0, cd)


def _harmonic_balance_starts(
    model: ShimmyModel, v: np.ndarray, x0: np.ndarray, cd: np.ndarray | None = None
) -> np.ndarray:
    """``x0`` with each point on its largest stable harmonic-balance cycle where there is one,
    scaled to the point's C_d ``cd`` exactly (Eq. 2, the damper alone) if given."""
    x0 = x0.copy()
    unique_v, where = np.unique(v, return_inverse=True)
    hb = harmonic_balance(model, unique_v)
    start = {}
    for k in range(hb.velocity_index.size):  # by amplitude within a velocity: the last wins
        if hb.stable[k] and hb.converged[k]:
            start[int(hb.velocity_index[k])] = hb.mode_shape[k].real
    for k, i in enumerate(where):
        if int(i) in start:
            x0[k] = start[int(i)] if cd is None else start[int(i)] * hb.damper_coefficient / cd[k]
    return x0


#: Seconds to reach a Dask scheduler and hear from it, whatever it does (accept and stay
#: silent, answer garbage): past that the sweep stops with a message.
DASK_TIMEOUT = 10.0
_DASK_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://[^\s/]+(:\d+)?/?$")


def dask_client(address: str) -> Any:
    """A ``dask.distributed`` client of the cluster at ``address`` (e.g. tcp://host:8786).

    Raises
    ------
    ConfigError
        dask.distributed missing, or an address that is no scheduler address.
    ShimmyError
        The scheduler cannot be reached, or does not answer as one within DASK_TIMEOUT.
    """
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError(
            "a Dask scheduler needs dask.distributed: pip install 'landing-gear-shimmy[dask]'"
        ) from None
    check_scheduler_address(address)
    _quiet_dask_logs()
    import threading

    result: dict[str, Any] = {}

    def connect() -> None:  # in a thread: a listener that never answers must not hang us
        try:
            result["client"] = Client(address, timeout=f"{DASK_TIMEOUT}s", set_as_default=False)
        except BaseException as exc:  # everything it can raise becomes the message below
            result["error"] = exc

    thread = threading.Thread(target=connect, daemon=True)
    thread.start()
    thread.join(DASK_TIMEOUT + 1)
    if "client" in result:
        return result["client"]
    exc = result.get("error")
    why = (
        "it did not answer as a Dask scheduler in time"
        if exc is None
        else f"{type(exc).__name__}: {str(exc)[:200]}"
    )
    raise ShimmyError(f"cannot reach the Dask scheduler at {address}: {why}")


def check_scheduler_address(address: str) -> None:
    """Refuse what is no Dask scheduler address (``foo``, ``http://...``, ``tcp://[::1``).

    Raises
    ------
    ConfigError
        The address, and what one looks like.
    """
    bad = not isinstance(address, str) or not _DASK_ADDRESS.match(address)
    if not bad:
        try:
            from distributed.comm.addressing import parse_address, parse_host_port
        except ImportError:  # without dask only the form is checked
            return
        try:  # before any client exists: a half-made one complains at exit
            host, _ = parse_host_port(parse_address(address)[1])
            host.strip("[]").encode("idna")  # a label over 63 characters, say
        except (ValueError, TypeError, UnicodeError):
            bad = True
    if bad:
        raise ConfigError(
            f"--scheduler {str(address)[:80]!r}: not a Dask scheduler address; expected e.g. "
            "tcp://host:8786"
        )


def _quiet_dask_logs() -> None:
    """distributed logs its own tracebacks on a failed connection: the message says it all."""
    import logging

    for name in ("distributed", "distributed.client", "distributed.comm", "distributed.core"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _run_dask(jobs: dict[int, tuple[Any, ...]], address: str, store: Callable[..., None]) -> None:
    """Send the same batches the local pool runs to a Dask cluster; a batch whose worker dies
    is retried (Dask reschedules it), and results stream back as they finish. A scheduler that
    goes away mid-run stops the sweep with a message; finished batches are kept."""
    from distributed import as_completed as dask_completed

    client = dask_client(address)
    futures: list[Any] = []
    try:
        keys = list(jobs)
        futures = client.map(_time_domain_batch, [jobs[k] for k in keys], pure=False, retries=3)
        index = {f.key: k for f, k in zip(futures, keys, strict=True)}
        for fut in dask_completed(futures, loop=client.loop):
            store(index[fut.key], fut.result())
    except (KeyboardInterrupt, ShimmyError):
        with contextlib.suppress(Exception):
            client.cancel(futures)  # on an interrupt the cluster stops the rest too
        raise
    except Exception as exc:
        with contextlib.suppress(Exception):
            client.cancel(futures)
        raise SolverError(
            f"the Dask cluster at {address} failed mid-run ({type(exc).__name__}: "
            f"{str(exc)[:200]}); the batches finished before it are kept: rerun with --resume"
        ) from None
    finally:
        with contextlib.suppress(Exception):
            client.close(timeout=5)


def _run_pool(jobs: dict[int, tuple[Any, ...]], processes: int, store: Callable[..., None]) -> None:
    """Run batches in a process pool; on an interrupt stop the workers at once (finished
    batches are already stored), and turn a dead worker into a clear error."""
    import multiprocessing

    shapes = {(job[0].shape[1], tuple(job[1].laws)) for job in jobs.values()}
    prepare_kernels(sum(job[0].shape[0] for job in jobs.values()), shapes)  # before the fork
    ctx = multiprocessing.get_context(start_method())
    pool = ProcessPoolExecutor(max_workers=processes, mp_context=ctx, initializer=_worker_init)
    try:
        # the workers start as batches are submitted: a signal during a fork would be lost in
        # the fork handlers (or leave a worker unknown to the stop), so it waits until all run
        with _signals_blocked():
            futures = {pool.submit(_time_domain_batch, job): k for k, job in jobs.items()}
        for fut in as_completed(futures):
            store(futures[fut], fut.result())
    except BrokenProcessPool:
        _stop(pool)
        raise SolverError(
            "a worker process died (killed, or out of memory) while integrating a batch; "
            "the batches finished before it are kept: rerun with --resume to compute the rest"
        ) from None
    except BaseException:
        _stop(pool)
        raise
    pool.shutdown(wait=True)


def _stop(pool: ProcessPoolExecutor) -> None:
    # shutdown(cancel_futures) drops the queue but waits for running batches: end them too
    processes = list(getattr(pool, "_processes", {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.kill()  # SIGKILL: a worker told to stop mid-batch has nothing worth saying
    for process in processes:
        process.join(timeout=5)
    if manager is not None:
        # its clean-up closes a pipe that the interpreter's exit hook may write to: let it
        # finish first (CPython 3.11 races there and prints a traceback)
        manager.join(timeout=5)


_BLOCKED = ("SIGINT", "SIGTERM")


@contextlib.contextmanager
def _signals_blocked() -> Any:
    """Hold SIGINT and SIGTERM at the process level (delivered when the block ends)."""
    import signal

    mask = {getattr(signal, s) for s in _BLOCKED if hasattr(signal, s)}
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, mask)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _worker_init() -> None:
    """Workers leave Ctrl-C to the parent, which stops them and keeps what is finished; on
    Linux they also die with the parent (a kill -9 of the sweep leaves no orphans)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler, copied by fork
    if hasattr(signal, "pthread_sigmask"):  # forked while the parent held them: let them in
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            return
        if os.getppid() == 1:  # the parent died before prctl took effect
            os._exit(1)


def _time_domain_study(
    models: list[ShimmyModel],
    plans: list[SweepPlan],
    workers: int,
    tick: Callable[[int], None],
    checkpoint: Checkpoint | None = None,
) -> tuple[list[dict[str, Any]], int]:
    """Time-domain rows of every model (a study's combinations, or one sweep's model), their
    points integrated together in shared batches (a combination of ten velocities alone
    would leave a batch nearly empty, and a batch costs per step whatever it holds), and
    the processes that ran them."""
    plan = plans[0]  # one config: the settings, grid kind and scaling are the same for all
    pairs = list(zip(models, plans, strict=True))
    parts = [_time_domain_velocities(mo, pl) for mo, pl in pairs]
    sizes = [vv.size for vv, _ in parts]
    owner = np.repeat(np.arange(len(models)), sizes)
    v = np.concatenate([vv for vv, _ in parts])
    cd = np.concatenate([cc for _, cc in parts])
    x0 = np.concatenate(
        [
            initial_states(mo, pl.initial_state, vv, cc)
            for (mo, pl), (vv, cc) in zip(pairs, parts, strict=True)
        ]
    )
    a = np.concatenate([mo.state_matrix(vv) for (mo, _), (vv, _) in zip(pairs, parts, strict=True)])
    raw = np.concatenate(
        [mo.raw_state_matrix(vv) for (mo, _), (vv, _) in zip(pairs, parts, strict=True)]
    )
    larges = [
        mo.large_amplitude_state_matrix(vv) for mo, (vv, _) in zip(models, parts, strict=True)
    ]
    large = (
        None
        if all(x is None for x in larges)
        else np.concatenate(
            [
                mo.state_matrix(vv) if x is None else x
                for mo, (vv, _), x in zip(models, parts, larges, strict=True)
            ]
        )
    )
    element_parts = [
        ElementBatch.from_model(mo, vv.size, None if mo.swept_damper is None else cc)
        for mo, (vv, cc) in zip(models, parts, strict=True)
    ]
    # points integrate together when their laws, input rows and expressions are the same
    signatures = [e.signature() for e in element_parts]
    kinds = {s: k for k, s in enumerate(dict.fromkeys(signatures))}
    kind = np.repeat([kinds[s] for s in signatures], sizes)
    families = {
        k: ElementBatch.concatenate([e for e, s in zip(element_parts, signatures, strict=True)
                                     if kinds[s] == k])
        for k in kinds.values()
    }  # fmt: skip
    # each point's row in its family's batch
    row_in_family = np.zeros(v.size, dtype=int)
    for k in kinds.values():
        row_in_family[kind == k] = np.arange(int((kind == k).sum()))
    # one sweep's eigenvalues: its neutral modes, the step plan and the pool's estimate share them
    spectrum = spectra = None
    if len(models) == 1:
        spectrum = spectrum_of(a)
        spectra = spectrum[0]
        counts = [int(neutral_counts(spectra))]
    elif all(np.array_equal(vv, parts[0][0]) for vv, _ in parts):  # one batched solve
        counts = neutral_mode_counts(models, parts[0][0])
    else:
        counts = [neutral_mode_count(mo, vv) for mo, (vv, _) in zip(models, parts, strict=True)]
    neutral = np.repeat(counts, sizes)
    m, n = models[0].phase_state, models[0].n_states
    # grid points a time-domain point stands for (all C_d of its velocity, with the scaling)
    weight = np.repeat(
        [pl.damper_coefficients.size if pl.damper_scaling else 1 for pl in plans], sizes
    )
    amplitude = np.full((v.size, n), np.nan)
    omega, sim_time, periods = (np.full(v.size, np.nan) for _ in range(3))
    status = np.full(v.size, "not_converged", dtype=object)
    kinked = np.concatenate(
        [np.full(vv.size, e.kinked) for e, (vv, _) in zip(element_parts, parts, strict=True)]
    )
    # every point's step plan once: the batching's groups, and each batch's plan
    raw_differs = not np.array_equal(raw, a)
    plans = step_plan(
        a, m, plan.time_domain, neutral, raw if raw_differs else None, large, kinked, spectrum
    )
    # a batch's points share their laws and whether one has a kink (a study's freeplay gaps of
    # 0 and 0.5 mrad share laws): its steps, and so every point's result, are the point's own
    batches = time_domain_batches(a, m, plan, neutral, raw, 2 * kind + kinked, large, kinked,
                                  plans[2])  # fmt: skip

    def points(k: int) -> np.ndarray:
        return np.stack([owner[batches[k]], v[batches[k]], cd[batches[k]]], axis=1)

    def store(k: int, out: tuple[np.ndarray, ...], fresh: bool = True) -> None:
        i = batches[k]
        amplitude[i], omega[i], status[i], sim_time[i], periods[i] = out
        if fresh and checkpoint is not None:
            checkpoint.save(k, points(k), out)
        tick(int(weight[i].sum()))

    todo = []
    for k in range(len(batches)):
        saved = checkpoint.load(k, points(k)) if checkpoint is not None else None
        if saved is None:
            todo.append(k)
        else:
            store(k, saved, fresh=False)

    # the first C_d's points are the plan's velocities, in order (_grid: C_d slowest)
    at_plan = None if spectra is None else spectra[: plan.velocities.size]
    processes = pool_size(models[0], plan, workers, len(todo), len(models), at_plan)
    # a batch run in this process shares its windows among the workers' cores as threads
    threads = workers if processes == 1 and plan.scheduler is None else 1

    def job(i: np.ndarray) -> tuple[Any, ...]:
        elements = families[int(kind[i[0]])].take(row_in_family[i])
        return (
            a[i], elements, m, x0[i], plan.time_domain, neutral[i], raw[i],
            None if large is None else large[i], threads,
            ({key: value[..., i] for key, value in plans[0].items()}, plans[1][i], plans[2][i]),
        )  # fmt: skip

    if plan.scheduler is None and processes == 1:
        # a small run's batches of one step group and family run as one: windows of a
        # batch's last few points cost what full ones do (the numbers: each point's own)
        small = bool(todo) and _small_in_process(models, plan, element_parts, at_plan)
        family = 2 * kind + kinked
        for run in _merged(todo, batches, plans[2], family) if small else [[k] for k in todo]:
            out = _time_domain_batch(job(np.concatenate([batches[k] for k in run])))
            start = 0
            for k in run:
                stop = start + batches[k].size
                store(k, tuple(x[start:stop] for x in out))
                start = stop
    elif todo:
        jobs = {k: job(batches[k]) for k in todo}
        if plan.scheduler is not None:
            _run_dask(jobs, plan.scheduler, store)
        else:
            _run_pool(jobs, processes, store)
    results = (amplitude, omega, status, sim_time, periods)
    tables = [
        _time_domain_table(mo, pl, *(x[owner == j] for x in results))
        for j, (mo, pl) in enumerate(pairs)
    ]
    return tables, processes


def _small_in_process(
    models: list[ShimmyModel],
    plan: SweepPlan,
    elements: list[ElementBatch],
    spectra: np.ndarray | None,
) -> bool:
    """Whether an in-process time domain is estimated to take under POOL_BREAK_EVEN
    seconds, every model's laws (``elements``) smooth (the estimate knows kinked and steep
    ones least): an interrupt then loses little if its batches run as one."""
    if any(e.kinked or e.steep for e in elements):
        return False
    return len(models) * _time_domain_seconds(models[0], plan, spectra) < POOL_BREAK_EVEN


def _merged(
    todo: list[int], batches: list[np.ndarray], groups: np.ndarray, family: np.ndarray
) -> list[list[int]]:
    """The batches ``todo`` in runs of consecutive batches of one step group and family."""
    runs: list[list[int]] = []
    last = None
    for k in todo:
        key = (groups[batches[k][0]], family[batches[k][0]])
        if runs and key == last:
            runs[-1].append(k)
        else:
            runs.append([k])
        last = key
    return runs


def _time_domain_velocities(model: ShimmyModel, plan: SweepPlan) -> tuple[np.ndarray, np.ndarray]:
    """(V, C_d) of the points the time domain integrates."""
    if plan.damper_scaling:
        # x(t) solves the equations with C_d iff x(t) C_d / C_d' solves them with C_d': one run per V
        return plan.velocities, np.full(plan.velocities.size, model.damper_coefficient)
    return _grid(plan)


def _time_domain_table(
    model: ShimmyModel,
    plan: SweepPlan,
    amplitude: np.ndarray,
    omega: np.ndarray,
    status: np.ndarray,
    sim_time: np.ndarray,
    periods: np.ndarray,
) -> dict[str, Any]:
    """One model's time-domain rows from its integrated points."""
    v_all, cd_all = _grid(plan)
    if plan.damper_scaling:
        # expand the per-V results to the grid, C_d slowest
        n_c = plan.damper_coefficients.size
        scale = np.repeat(model.damper_coefficient / plan.damper_coefficients, plan.velocities.size)
        amplitude = np.tile(amplitude, (n_c, 1)) * scale[:, None]
        omega, sim_time, periods, status = (
            np.tile(x, n_c) for x in (omega, sim_time, periods, status)
        )
    stability = np.where(status == "ok", "stable", None).astype(object)
    most = plan.time_domain.max_periods
    reasons = {
        "diverged": "the state grew past the divergence limit or overflowed",
        "not_converged": f"did not settle within max_periods = {most:g}",
    }
    reason = np.array([reasons.get(x) for x in status], dtype=object)
    # a step refined past 8x (near V0, or a steep law) gets proportionally fewer periods
    for i in np.flatnonzero((status == "not_converged") & (periods < 0.99 * most)):
        reason[i] = (
            f"did not settle within the {periods[i]:.0f} periods its step allows (max_periods "
            f"= {most:g}, proportionally fewer where the step refines past 8x)"
        )
    unintegrated = (status == "not_converged") & (sim_time == 0)
    reason[unintegrated] = (
        "not integrated: its fastest mode needs a step over 4096 times finer than its shimmy "
        "period allows"
    )
    return _rows(
        model, "time_domain", v_all, cd_all, amplitude, omega, stability, status,
        simulated_time=sim_time, periods=periods, extra={"reason": reason},
    )  # fmt: skip


def time_domain_batches(
    state_matrices: np.ndarray,
    phase_state: int,
    plan: SweepPlan,
    neutral: int | np.ndarray = 0,
    raw_matrices: np.ndarray | None = None,
    family: np.ndarray | None = None,
    large_matrices: np.ndarray | None = None,
    kinked: np.ndarray | None = None,
    groups: np.ndarray | None = None,
) -> list[np.ndarray]:
    """Point indices of each time-domain batch: at most ``batch_points`` points of one step
    group (:func:`~shimmy_cli.solvers.time_domain.step_groups`), the finest-stepped groups first,
    and of one ``family`` (points whose elements share laws and input rows).

    A batch runs as long as its slowest point, and groups within a batch run one after the
    other; batching by group lets the pool run them side by side, longest first.
    ``groups``: the points' groups, where their step plan is known already.
    """
    if groups is None:
        groups = step_groups(
            state_matrices, phase_state, plan.time_domain, neutral, raw_matrices,
            large_matrices, False if kinked is None else kinked,
        )  # fmt: skip
    family = np.zeros(groups.size, dtype=int) if family is None else family
    batches = []
    for g in np.unique(groups)[::-1]:
        # a group-g point takes 2^g times the steps a window: fewer of them a batch, so that
        # a batch (what an interrupt can lose) costs about the same in every group
        size = max(MIN_BATCH_POINTS, plan.batch_points >> int(g))
        for f in np.unique(family):
            members = np.flatnonzero((groups == g) & (family == f))
            batches += [members[i : i + size] for i in range(0, members.size, size)]
    return batches


def _time_domain_batch(job: tuple[Any, ...]) -> tuple[np.ndarray, ...]:
    """Worker: integrate one batch (top level, so a spawned worker can unpickle it too)."""
    r = integrate_points(*job)
    return r.amplitude, r.omega, r.status.astype(object), r.simulated_time, r.periods


def run_study(
    config: ShimmyConfig,
    models: list[ShimmyModel],
    names: tuple[str, ...],
    values: np.ndarray,
    workers: int = 1,
    methods: list[str] | None = None,
    source: str = "<config>",
    progress: ProgressCallback | None = None,
    checkpoint: Checkpoint | None = None,
    scheduler: str | None = None,
) -> pd.DataFrame:
    """The sweep of every parameter combination, in one table with a column per parameter.

    The time-domain points of all combinations are integrated together, in shared batches
    (``checkpoint`` keeps those, keyed by :func:`~shimmy_cli.io.checkpoint.sweep_key` of all
    the models); the other methods run combination by combination, each vectorized over
    its grid.
    """
    plans = plan_study(config, models, methods, source, scheduler)
    results, processes = _run_models(models, plans, workers, progress, checkpoint)
    parts, folds = [], []
    for i, (row, (columns, found)) in enumerate(zip(values, results, strict=True)):
        k = columns["V"].size
        params = dict(zip(names, map(float, row), strict=True))
        parts.append(
            {
                "_combination": np.full(k, i),
                **{n: np.full(k, x) for n, x in params.items()},
                **columns,
            }
        )
        folds += [{"parameters": params, "between": list(f)} for f in found]
    frame = _sweep_frame(models[0], plans[0], _concat_columns(parts), folds, tuple(names))
    frame.attrs["processes"] = processes
    return frame
