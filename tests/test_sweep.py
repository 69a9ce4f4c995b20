"""Sweep orchestration: the three methods side by side, the pool, the table files."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from shimmy_cli.io.config import parse_config
from shimmy_cli.io.table import read_metadata, write_table
from shimmy_cli.models.build import build_model
from shimmy_cli.solvers.linear import critical_speeds
from shimmy_cli.studies import sweep as sweep_module
from shimmy_cli.studies.sweep import plan_sweep, run_sweep
from tests.conftest import CONFIGS

BASE = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]


def make(sweep: str, time_domain: str = "") -> tuple:
    cfg = parse_config(
        BASE + "[sweep]\n" + sweep + "\n[time_domain]\n" + time_domain, source="t.toml"
    )
    model = build_model(cfg.model)
    return cfg, model, plan_sweep(cfg, model, source="t.toml")


def amp(frame: pd.DataFrame, method: str, state: str = "theta") -> np.ndarray:
    return frame[frame.method == method][f"amp_{state}"].to_numpy()


@pytest.fixture(scope="module")
def v0(paper_model):
    return critical_speeds(paper_model, (1.0, 1e4))[0].V0


def test_all_methods_agree_as_v_approaches_v0(v0):
    deltas = np.array([2.5, 5.0, 10.0, 20.0])
    values = ", ".join(repr(float(v)) for v in v0 + deltas)
    _, model, plan = make(f"velocity = [{values}]", 'initial_state = "harmonic_balance"')
    frame = run_sweep(model, plan)
    assert (frame.status == "ok").all()
    td, hb, ms = (amp(frame, m) for m in ("time_domain", "harmonic_balance", "perturbation"))
    # harmonic balance tracks the integration closely; the first-order result converges to it
    np.testing.assert_allclose(hb, td, rtol=2e-3)
    err = np.abs(ms / td - 1)
    assert err[0] < 0.01
    assert np.all(np.diff(err) > 0)
    np.testing.assert_allclose(err[1:] / err[:-1], 2.0, rtol=0.3)


def test_harmonic_balance_tracks_time_domain_far_from_v0():
    _, model, plan = make(
        "velocity = [400.0, 900.0, 1500.0, 3000.0]\ndamper_coefficient = [1134.0, 4536.0]"
    )
    frame = run_sweep(model, plan)
    for state in ("theta_dot", "theta", "y"):
        np.testing.assert_allclose(
            amp(frame, "harmonic_balance", state), amp(frame, "time_domain", state), rtol=0.01
        )
    hb_w = frame[frame.method == "harmonic_balance"].omega.to_numpy()
    td_w = frame[frame.method == "time_domain"].omega.to_numpy()
    np.testing.assert_allclose(hb_w, td_w, rtol=0.01)


def test_amplitude_inverse_in_damper_coefficient_by_separate_integrations():
    cds = [1134.0, 2268.0, 4536.0]
    _, model, plan = make(
        f"velocity = [230.0, 700.0]\ndamper_coefficient = {cds}\nmethods = ['time_domain']",
        "damper_scaling = false",
    )
    frame = run_sweep(model, plan)
    assert (frame.status == "ok").all()
    product = (frame.amp_theta * frame.Cd).to_numpy().reshape(3, 2)
    np.testing.assert_allclose(product, np.broadcast_to(product[1], product.shape), rtol=3e-4)
    # and the fast path (one run per V, scaled) gives the same table
    _, _, scaled = make(
        f"velocity = [230.0, 700.0]\ndamper_coefficient = {cds}\nmethods = ['time_domain']"
    )
    fast = run_sweep(model, scaled)
    np.testing.assert_allclose(fast.amp_theta, frame.amp_theta, rtol=3e-4)


def test_below_v0_every_method_says_no_cycle():
    _, model, plan = make("velocity = [50.0, 120.0, 180.0]")
    frame = run_sweep(model, plan)
    assert (frame.status == "no_cycle").all()
    assert (frame.filter(like="amp_") == 0).all().all()
    assert frame.stability.isna().all()


def test_table_is_tidy(paper_model):
    _, model, plan = make(
        "velocity = { start = 150.0, stop = 450.0, step = 100.0 }\ndamper_coefficient = [1134.0, 2268.0]"
    )
    frame = run_sweep(model, plan)
    assert len(frame) == 4 * 2 * 3
    assert list(frame.columns[:4]) == ["V", "Cd", "method", "branch"]
    assert frame.groupby(["method", "Cd"]).size().eq(4).all()
    ok = frame.status == "ok"
    assert set(frame.stability[ok]) == {"stable"}
    np.testing.assert_allclose(frame.frequency_hz, frame.omega / (2 * np.pi))
    td = frame[frame.method == "time_domain"]
    assert (td.simulated_time > 0).all() and (td.periods[td.status == "ok"] > 8).all()


def test_workers_do_not_change_the_table(monkeypatch):
    _, model, plan = make(
        "velocity = { start = 300.0, stop = 1500.0, num = 24 }\nmethods = ['time_domain']",
        "batch_points = 5",  # 5 batches, so the pool is used
    )
    assert sweep_module.pool_size(model, plan, 2) == 1  # too little work for a pool
    monkeypatch.setattr(sweep_module, "POOL_BREAK_EVEN", 0.0)
    assert sweep_module.pool_size(model, plan, 2) == 2
    one = run_sweep(model, plan, workers=1)
    two = run_sweep(model, plan, workers=2)
    pd.testing.assert_frame_equal(one, two)


def test_batches_hold_one_step_group_each_and_the_pool_counts_them(monkeypatch):
    """Near V0 the step is refined (a higher group); such points get batches of their own,
    run first, and two batches mean two processes even when the points would fit in one."""
    from shimmy_cli.solvers.time_domain import step_groups
    from shimmy_cli.studies.sweep import time_domain_batches

    _, model, plan = make(
        "velocity = { start = 200.0, stop = 1500.0, num = 30 }\nmethods = ['time_domain']"
    )
    a = model.state_matrix(plan.velocities)
    groups = step_groups(a, model.damper_state, plan.time_domain)
    assert groups.max() > groups.min()  # V = 200 is 4 in/s above V0: finer steps there
    batches = time_domain_batches(a, model.damper_state, plan)
    assert sorted(np.concatenate(batches).tolist()) == list(range(30))
    assert [len(set(groups[b])) for b in batches] == [1] * len(batches)
    assert groups[batches[0][0]] == groups.max()
    monkeypatch.setattr(sweep_module, "POOL_BREAK_EVEN", 0.0)  # whatever the work
    assert (
        sweep_module.pool_size(model, plan, 2) == 2 and sweep_module.pool_size(model, plan, 1) == 1
    )


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_a_small_run_s_batches_run_as_one_to_the_same_rows(monkeypatch, tmp_path, engine):
    """In-process and small, the batches of one step group run together (the last points of
    a batch cost a window what all its points do); each batch is still saved on its own."""
    from shimmy_cli.io.checkpoint import Checkpoint

    monkeypatch.setenv("SHIMMY_KERNELS", engine)

    _, model, plan = make(
        "velocity = { start = 200.0, stop = 1500.0, num = 120 }\nmethods = ['time_domain']",
        "batch_points = 16",
    )
    batches = len(sweep_module.time_domain_batches(model.state_matrix(plan.velocities),
                                                   model.damper_state, plan))  # fmt: skip
    runs, saved = [], []
    integrate = sweep_module._time_domain_batch
    monkeypatch.setattr(sweep_module, "_time_domain_batch", lambda job: runs.append(1) or
                        integrate(job))  # fmt: skip
    monkeypatch.setattr(Checkpoint, "save", lambda self, k, points, out: saved.append(k))
    together = run_sweep(model, plan, checkpoint=Checkpoint(tmp_path / "a", "a"))
    assert len(runs) < batches and sorted(saved) == list(range(batches))
    runs.clear()
    monkeypatch.setattr(sweep_module, "_small_in_process", lambda *args: False)
    apart = run_sweep(model, plan)
    assert len(runs) == batches
    pd.testing.assert_frame_equal(together, apart, check_exact=True)


def test_parquet_and_csv_round_trip(tmp_path):
    _, model, plan = make("velocity = [150.0, 400.0, 800.0]")
    frame = run_sweep(model, plan)
    meta = {"shimmy_version": "x", "config": {"a": 1}, "time_domain": plan.time_domain.as_dict()}
    pq_path = write_table(frame, tmp_path / "t.parquet", "parquet", meta)
    csv_path = write_table(frame, tmp_path / "t.csv", "csv", meta)
    back_pq, back_csv = pd.read_parquet(pq_path), pd.read_csv(csv_path)
    assert list(back_pq.columns) == list(frame.columns) == list(back_csv.columns)
    for col in frame.columns:
        if frame[col].dtype.kind == "f":
            np.testing.assert_allclose(back_pq[col], frame[col], rtol=0, equal_nan=True)
            np.testing.assert_allclose(back_csv[col], frame[col], rtol=1e-15, equal_nan=True)
        else:

            def text(series: pd.Series) -> list[str]:
                return ["" if pd.isna(x) else str(x) for x in series]

            assert text(back_pq[col]) == text(frame[col]), col
            assert text(back_csv[col]) == text(frame[col]), col
    assert read_metadata(pq_path) == meta
    assert read_metadata(csv_path) == meta  # from the CSV's sidecar
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "t.csv",
        "t.csv.json",
        "t.parquet",
    ]  # no temp files left


def test_cli_sweep_writes_provenance(tmp_path):
    from shimmy_cli import __version__
    from shimmy_cli.cli import main as app
    from tests.clirunner import CliRunner

    config = tmp_path / "gear.toml"
    config.write_text(BASE + "[sweep]\nvelocity = [150.0, 500.0]\ndamper_coefficient = [2268.0]\n")
    out = tmp_path / "gear.parquet"
    result = CliRunner().invoke(app, ["sweep", str(config), "-o", str(out), "--workers", "1"])
    assert result.exit_code == 0, result.stderr
    assert "no_cycle 1, ok 1" in result.stderr and str(out) in result.stderr
    meta = read_metadata(out)
    assert meta["shimmy_version"] == __version__
    assert meta["numpy_version"] == np.__version__
    import scipy

    assert meta["scipy_version"] == scipy.__version__
    assert meta["config"] == parse_config(config.read_text(), source="x").model_dump(mode="json")
    assert meta["time_domain"]["rtol"] == 1e-4 and meta["time_domain"]["damper_scaling"] is True
    frame = pd.read_parquet(out)
    assert len(frame) == 6 and set(frame.method) == {
        "perturbation",
        "harmonic_balance",
        "time_domain",
    }


def test_a_kinked_law_takes_the_pool_however_little_work_is_estimated():
    # freeplay's time domain varies 100x with the orbit: its estimate is not trusted to keep
    # a sweep in-process (2,000 pivot_freeplay points once ran 90 s in one process, 47 s on two)
    from tests.conftest import CONFIGS

    text = (CONFIGS / "pivot_freeplay.toml").read_text().split("[sweep]")[0]
    cfg = parse_config(
        text + "[sweep]\nvelocity = { start = 300.0, stop = 900.0, num = 24 }\n"
        "methods = ['time_domain']\n[time_domain]\nbatch_points = 5\n",
        source="t.toml",
    )
    model = build_model(cfg.model)
    plan = plan_sweep(cfg, model, source="t.toml")
    assert sweep_module._time_domain_seconds(model, plan) < sweep_module.POOL_BREAK_EVEN
    assert sweep_module.pool_size(model, plan, 2) == 2


def test_the_estimate_counts_each_window_groups_steps_in_turn(monkeypatch):
    # numpy's steps run each window group as its own batches, one after the other: the
    # estimate's batched steps are each group's slowest summed (subcritical.toml's near-V0
    # points run windows of 2x; its slowest point alone had been half of the steps run)
    from dataclasses import replace

    from shimmy_cli.solvers import time_domain

    cfg = parse_config((CONFIGS / "subcritical.toml").read_text(), source="s.toml")
    model = build_model(cfg.model)
    plan = plan_sweep(cfg, model, source="s.toml")
    plan = replace(plan, methods=("time_domain",))
    steps, run = [], time_domain._rk4_steps

    def counted(coef, buf, slopes, elements):
        steps.append(buf.shape[0] - 1)
        return run(coef, buf, slopes, elements)

    monkeypatch.setenv("SHIMMY_KERNELS", "numpy")
    monkeypatch.setattr(time_domain, "_rk4_steps", counted)
    run_sweep(model, plan)
    _, group, windows = sweep_module._time_domain_load(model, plan)
    longest = [windows[group == g].max() for g in np.unique(group)]
    estimated = sum(longest) * plan.time_domain.steps_per_period
    assert len(longest) > 1 and 0.8 < estimated / sum(steps) < 1.25, (estimated, sum(steps))


_ONE_STATE = """
[model]
kind = "state-space"
states = ["x"]
mass = [[1.0]]
stiffness = [[-1.0]]
stiffness_velocity = [[0.5]]
damper_state = "x"
damper_vector = [1.0]
damper_coefficient = 1.0
output_state = "x"
[critical_speed]
velocity_range = [0.1, 5.0]
[sweep]
velocity = [1.0, 3.0]
methods = ["perturbation", "harmonic_balance", "shooting"]
"""


def test_a_static_divergence_says_why_no_cycle_was_found():
    """x' = (1 - V / 2) x - x |x|: below V = 2 rest's one eigenvalue 1 - V / 2 is real and
    positive, and the damper holds x at 1 - V / 2, a deflected equilibrium, not a cycle. The
    cycle methods' diverged rows had no reason; they now say it is a static divergence."""
    cfg = parse_config(_ONE_STATE, source="one")
    model = build_model(cfg.model)
    frame = run_sweep(model, plan_sweep(cfg, model), workers=1)
    below, above = frame[frame.V == 1.0], frame[frame.V == 3.0]
    assert (below.status == "diverged").all() and len(below) == 3
    assert all("real eigenvalue only" in str(r) for r in below.reason)
    assert (above.status == "no_cycle").all() and above.reason.isna().all()


def test_an_oscillatory_divergence_says_no_cycle_bounds_it():
    # the paper's gear with the damper force reversed feeds the shimmy mode (a complex pair)
    text = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
    text += '[sweep]\nvelocity = [600.0]\nmethods = ["harmonic_balance"]\n'
    cfg = parse_config(text, source="gear")
    model = build_model(cfg.model)
    from tests.test_time_domain import reversed_damper

    flipped = reversed_damper(model)
    frame = run_sweep(flipped, plan_sweep(cfg, flipped), workers=1)
    assert frame.status.tolist() == ["diverged"]
    assert "no cycle that bounds the growth" in frame.reason.iloc[0]
