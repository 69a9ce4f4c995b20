"""Every bundled config runs, and the configs written before nonlinear elements existed keep
the tables shimmy 0.2.0 wrote (tests/data/legacy_tables, to 1e-12)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from shimmy_cli.cli import main as app
from shimmy_cli.models.build import load_model
from shimmy_cli.solvers.time_domain import POLISH_PERIODS
from shimmy_cli.studies.sweep import plan_sweep, run_sweep
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS

LEGACY = Path(__file__).parent / "data" / "legacy_tables"
runner = CliRunner()


def assert_same_table(today: pd.DataFrame, before: pd.DataFrame) -> None:
    assert list(today.columns) == list(before.columns)
    assert len(today) == len(before)
    # time-domain points still settling after POLISH_PERIODS are solved by Newton's method
    # since (0.2.0 ran them to 1,235 periods): those rows hold to the method's 1e-3, the
    # periods simulated only drop, and every other row and column is unchanged to 1e-12
    polished = (before["method"] == "time_domain") & (before["periods"] > POLISH_PERIODS)
    # and since round 5 a time-domain point settles only once its drift's ratio is measured,
    # with steps that resolve its cycle's own slopes: where the table has a stable shooting
    # orbit at that (V, C_d) the row is held to it, to the method's 1e-3 (0.2.0's were up to
    # 3.9e-3 off: subcritical.toml's large cycles at 32 steps a period)
    orbit = _stable_shooting_rows(before)
    checked = (before["method"] == "time_domain").to_numpy() & (orbit >= 0)
    for col in before.columns:
        old, new = before[col], today[col]
        if pd.api.types.is_numeric_dtype(old) and pd.api.types.is_numeric_dtype(new):
            a, b = old.to_numpy(dtype=float), new.to_numpy(dtype=float)
            np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=col)
            # |mu_trivial - 1| is a difference of numbers near 1: rounding, held absolutely
            atol = 1e-12 if col == "floquet_trivial_error" else 0.0
            same = ~polished.to_numpy() & ~checked
            np.testing.assert_allclose(b[same], a[same], rtol=1e-12, atol=atol, err_msg=col)
            loose = ~same & ~checked
            if col in ("simulated_time", "periods"):
                assert np.all(b[loose] <= a[loose]), col
            else:
                np.testing.assert_allclose(b[loose], a[loose], rtol=1e-3, err_msg=col)
                if col.startswith("amp_") or col == "omega":
                    ref = a[orbit[checked]]
                    np.testing.assert_allclose(b[checked], ref, rtol=1e-3, err_msg=col)
        elif col == "reason":  # diverged rows now say why (0.2.0 left them empty)
            said = old.isna() & new.notna()
            assert (today["status"][said] == "diverged").all()
            assert (
                old[~said].astype(object).fillna("").tolist()
                == new[~said].astype(object).fillna("").tolist()
            ), col
        else:
            assert old.fillna("").astype(str).tolist() == new.fillna("").astype(str).tolist(), col


def _stable_shooting_rows(table: pd.DataFrame) -> np.ndarray:
    """Per row, the row of the table's one stable shooting orbit at its (V, C_d), else -1."""
    out = np.full(len(table), -1)
    stable = table[(table["method"] == "shooting") & (table["stability"] == "stable")]
    for i, (v, cd) in enumerate(zip(table["V"], table["Cd"], strict=True)):
        at = np.flatnonzero((stable["V"] == v).to_numpy() & (stable["Cd"] == cd).to_numpy())
        if at.size == 1:
            out[i] = table.index.get_loc(stable.index[at[0]])
    return out


@pytest.mark.parametrize(
    "config, table, methods",
    [
        ("nose_gear.toml", "nose_gear.csv", None),
        ("nose_gear.yaml", "nose_gear.csv", None),
        ("nose_gear_state_space.toml", "nose_gear.csv", None),
        ("subcritical.toml", "subcritical.csv", None),
        ("nose_gear.toml", "nose_gear_shooting.csv", ["shooting"]),
    ],
)
def test_tables_of_configs_before_elements_are_unchanged(config, table, methods):
    cfg, model = load_model(CONFIGS / config)
    assert [e.law for e in model.elements] == ["quadratic_damper"]
    frame = run_sweep(model, plan_sweep(cfg, model, methods), workers=1)
    # through CSV as the reference went, so both sides carry the same rounding to text
    today = pd.read_csv(pd.io.common.StringIO(frame.to_csv(index=False)))
    assert_same_table(today, pd.read_csv(LEGACY / table))


@pytest.mark.parametrize("config", ["nose_gear", "subcritical"])
def test_critical_speeds_of_configs_before_elements_are_unchanged(config):
    before = json.loads((LEGACY / f"{config}_critical_speed.json").read_text())
    r = runner.invoke(app, ["critical-speed", str(CONFIGS / f"{config}.toml"), "--json"])
    assert r.exit_code == 0, r.stderr
    today = json.loads(r.stdout)
    assert len(today["crossings"]) == len(before["crossings"])
    for new, old in zip(today["crossings"], before["crossings"], strict=True):
        for key, value in old.items():
            if isinstance(value, float):
                assert new[key] == pytest.approx(value, rel=1e-12), key
            elif isinstance(value, list):
                np.testing.assert_allclose(new[key], value, rtol=1e-12, err_msg=key)
            elif isinstance(value, dict):
                for k, v in value.items():
                    assert new[key][k] == (
                        pytest.approx(v, rel=1e-12) if isinstance(v, float) else v
                    )
            else:
                assert new[key] == value, key


ALL_CONFIGS = sorted(p.name for p in CONFIGS.iterdir() if p.suffix in (".toml", ".yaml"))


@pytest.mark.parametrize("config", ALL_CONFIGS)
def test_every_bundled_config_runs(config, tmp_path):
    r = runner.invoke(app, ["critical-speed", str(CONFIGS / config), "--json"])
    assert r.exit_code == 0, r.stderr
    out = tmp_path / "table.csv"
    r = runner.invoke(app, ["sweep", str(CONFIGS / config), "-o", str(out), "--workers", "1"])
    assert r.exit_code == 0, r.stderr
    table = pd.read_csv(out)
    assert set(table["status"]) <= {"ok", "no_cycle", "diverged", "not_converged"}
    assert (table["status"] == "ok").any()
