"""Shared fixtures: the paper's example, built here from Eq. (35)-(41) independently of shimmy."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

from shimmy_cli.models.nose_gear import nose_gear_model
from shimmy_cli.models.system import ShimmyModel

# One BLAS thread a process: the suite runs on as many pytest processes as there are cores,
# and each process's OpenBLAS kept a second thread busy on the other's core (a DOP853 test
# took 3.9 s beside the other process, 2.2 s alone): 88 s on 2 processes where one took 94 s;
# 54 s with this. The worker processes start after this file is read and inherit it.
for _blas in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_blas, "1")

# CI replays the same examples every run (a red CI must be reproducible); locally they vary.
settings.register_profile("ci", derandomize=True, database=None)
if os.environ.get("CI"):
    settings.load_profile("ci")

CONFIGS = Path(__file__).resolve().parent.parent / "configs"

# Gordon & Merchant's numerical example (inches, pounds, seconds).
PAPER = dict(
    inertia=189.0,
    pivot_damping=2268.0,
    pivot_stiffness=2.4741e6,
    tire_lateral_stiffness=6861.4,
    relaxation_length=10.24,
    mechanical_trail=3.0,
    pneumatic_trail=5.75,
    contact_half_length=6.72,
    damper_coefficient=2268.0,
)


def paper_constants(p: dict[str, float] = PAPER) -> dict[str, float]:
    """k_1..k_4 of Eq. (37)-(41), with Eq. (37) read as k_1 = k_t + k_2."""
    lam, h, lm = p["relaxation_length"], p["contact_half_length"], p["mechanical_trail"]
    l_bar = lm + p["pneumatic_trail"]
    k2 = p["tire_lateral_stiffness"] * l_bar * (1 + h / lam) * (lm - h)
    k3 = -p["tire_lateral_stiffness"] * l_bar * (1 + h / lam)
    return dict(k1=p["pivot_stiffness"] + k2, k2=k2, k3=k3, k4=-lm + lam + h)


def paper_matrices(p: dict[str, float] = PAPER) -> tuple[np.ndarray, ...]:
    """M, K0, K1 and d (with C_d) of Eq. (35)."""
    k = paper_constants(p)
    mass = np.array(
        [[p["inertia"], p["pivot_damping"], 0], [0, 0, p["relaxation_length"]], [0, 1, 0]]
    )
    k0 = np.array([[0, k["k1"], k["k3"]], [0, 0, 0], [-1, 0, 0]], dtype=float)
    k1 = np.array([[0, 0, 0], [0, k["k4"], 1], [0, 0, 0]], dtype=float)
    d = np.array([p["damper_coefficient"], 0, 0])
    return mass, k0, k1, d


@pytest.fixture(scope="session")
def paper_model() -> ShimmyModel:
    return nose_gear_model(**PAPER)


def reference_amplitude(
    mass: np.ndarray,
    k0: np.ndarray,
    k1: np.ndarray,
    d: np.ndarray,
    velocity: float,
    x0: np.ndarray,
    t_settle: float,
    t_window: float = 2.0,
    m: int = 0,
) -> tuple[np.ndarray, float]:
    """Settled cycle amplitude (half peak-to-peak per state) and frequency from a tight
    DOP853 run (rtol 1e-10) of the full nonlinear equations, Eq. (2)."""
    from scipy.integrate import solve_ivp

    minv = np.linalg.inv(mass)
    a = -minv @ (k0 + velocity * k1)
    b = -minv @ d

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        return a @ x + b * (np.sign(x[m]) * x[m] ** 2)

    t_end = t_settle + 2 * t_window
    sol = solve_ivp(rhs, (0, t_end), x0, method="DOP853", rtol=1e-10, atol=1e-14, dense_output=True)
    assert sol.success

    def window(t0: float) -> np.ndarray:
        x = sol.sol(np.linspace(t0, t0 + t_window, 40001))
        return (x.max(axis=1) - x.min(axis=1)) / 2

    first, last = window(t_settle), window(t_settle + t_window)
    # the run must have settled: the two windows agree to far better than the tested tolerance
    np.testing.assert_allclose(first, last, rtol=2e-5)
    # frequency from upward zero crossings of the damper state in the last window
    t = np.linspace(t_settle + t_window, t_end, 200001)
    xm = sol.sol(t)[m]
    up = np.flatnonzero((xm[:-1] < 0) & (xm[1:] >= 0))
    tc = t[up] - xm[up] * (t[up + 1] - t[up]) / (xm[up + 1] - xm[up])
    omega = 2 * np.pi * (len(tc) - 1) / (tc[-1] - tc[0])
    return last, omega


# Tests that take seconds each (real processes and signals, Dask clusters, hypothesis over
# random models, tight DOP853 references far from V0): marked ``slow``, left out of the
# default run and run by CI on their own (``python -m pytest -m slow``). A module path
# marks every test in it; a node id prefix marks its cases.
SLOW = (
    "tests/test_dask.py",
    "tests/test_interrupts.py",
    "tests/test_data_safety.py",
    "tests/test_random_models.py",
    "tests/test_continuation.py::test_plot_draws_both_kinds_of_diagram",
    "tests/test_continuation.py::test_the_gh_point_is_where_re_gamma_crosses_zero",
    "tests/test_continuation.py::test_the_subcritical_fold_is_located",
    "tests/test_continuation.py::test_a_fold_is_located_in_states_whose_units_are_far_apart",
    "tests/test_continuation.py::test_a_fold_the_corrector_cannot_locate_is_still_reported",
    "tests/test_element_methods.py::test_shooting_against_a_dop853_transient",
    "tests/test_element_methods.py::test_time_domain_against_a_dop853_transient",
    "tests/test_element_methods.py::test_study_over_element_parameters_equals_plain_sweeps",
    "tests/test_time_domain.py::test_amplitude_against_dop853[5800.0",
    "tests/test_time_domain.py::test_amplitude_against_dop853[206.0",
    "tests/test_time_domain.py::test_amplitude_against_dop853[5000.0",
    "tests/test_time_domain.py::test_amplitude_against_dop853[300.0",
    "tests/test_time_domain.py::test_amplitude_against_dop853[1500.0",
    "tests/test_time_domain.py::test_other_damper_coefficients_against_dop853[1500.0",
    "tests/test_harmonic_balance.py::test_far_from_v0_against_solve_ivp[300.0",
    "tests/test_harmonic_balance.py::test_far_from_v0_against_solve_ivp[1500.0",
    "tests/test_harmonic_balance.py::test_far_from_v0_against_solve_ivp[5000.0",
    "tests/test_study.py::test_monte_carlo_is_reproducible_by_seed",
    "tests/test_config_properties.py::test_random_text_as_yaml_raises_only_config_error",
    "tests/test_bundled_configs.py::test_every_bundled_config_runs[bautin.toml]",
    "tests/test_shooting.py::test_no_orbit_of_nonzero_amplitude_exactly_at_v0",
    "tests/test_special_points.py::test_freeplay",
    # shapes no other test compiles a window for (a few seconds each, into an empty cache)
    "tests/test_kernels.py::test_the_shaped_window_is_the_generic_window_bit_for_bit[five_state]",
    "tests/test_kernels.py::test_the_shaped_window_is_the_generic_window_bit_for_bit[two_laws]",
    "tests/test_kernels.py::test_the_shaped_window_is_the_generic_window_bit_for_bit[cubic]",
    "tests/test_time_domain.py::test_model_without_oscillation_decays_to_rest",
    "tests/test_time_domain.py::test_near_v0_the_oscillator_cycle_against_its_closed_form",
    "tests/test_input_catalogue.py::test_input[cd-5e-324-model-sweep-strict-no-ok-inf-rows]",
    # it compiles its window twice by design (in memory where nothing is writable)
    "tests/test_kernels.py::test_a_shaped_window_is_written_once_and_compiles_in_memory",
    # model sizes no other fast test compiles the few-point flow for (2 and 5 states: 8 s each)
    "tests/test_five_state.py",
    "tests/test_shooting.py::test_a_nearly_neutral_orbit_is_accepted_only_with_its_right_amplitude",
    # a fresh interpreter that loads the kernels
    "tests/test_kernels.py::test_numpy_polishes_count_toward_loading_the_kernels",
    # 800 periods to divergence and a 300 s DOP853 reference
    "tests/test_time_domain.py::test_a_cycle_that_repels_along_a_divergence_is_not_called_stable",
    "tests/test_time_domain.py::test_a_divergence_a_cubic_bounds_settles_on_its_offset_cycle",
)


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        if item.nodeid.startswith(SLOW):
            item.add_marker(pytest.mark.slow)
