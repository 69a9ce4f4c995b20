"""simulate, init, validate and velocity units, through the CLI."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest

from shimmy_cli.cli import main as app
from shimmy_cli.io.config import parse_config
from shimmy_cli.io.units import VELOCITY_UNITS, velocity_column, velocity_factor
from shimmy_cli.models.build import build_model
from shimmy_cli.studies.sweep import plan_sweep, run_sweep
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS

runner = CliRunner()
BASE = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]


def invoke(*args: str):
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    return result


@pytest.mark.parametrize("scaling", ["true", "false"])
def test_simulate_matches_the_sweep_time_domain(tmp_path, scaling):
    config = tmp_path / "gear.toml"
    config.write_text(
        BASE
        + "[sweep]\nvelocity = [400.0]\ndamper_coefficient = [1134.0]\nmethods = ['time_domain']\n"
        + f"[time_domain]\ndamper_scaling = {scaling}\n"
    )
    history = tmp_path / "h.parquet"
    r = invoke(
        "simulate", config, "--velocity", "400", "--cd", "1134", "--duration", "2", "-o", history
    )
    assert r.exit_code == 0, r.stderr
    cfg = parse_config(config.read_text(), source="x")
    model = build_model(cfg.model)
    table = run_sweep(model, plan_sweep(cfg, model))
    for state in model.states:
        expected = f"amplitude of {state}: {table[f'amp_{state}'].iloc[0]:.6g}"
        assert expected in r.stdout
    frame = pd.read_parquet(history)
    assert list(frame.columns) == ["t", *model.states]
    assert frame.t.iloc[0] == 0.0 and frame.t.iloc[-1] == pytest.approx(2.0)
    # the history starts from the configured kick and its late swing nears the settled cycle
    late = frame[frame.t > 1.8]
    swing = (late.theta.max() - late.theta.min()) / 2
    assert swing == pytest.approx(table.amp_theta.iloc[0], rel=0.02)


def test_simulate_bad_arguments(tmp_path):
    for args, message in (
        (["--velocity", "-1"], "--velocity: expected a finite velocity >= 0, got -1.0"),
        (["--velocity", "400", "--cd", "0"], "--cd: expected a damper coefficient > 0, got 0.0"),
        (["--velocity", "400", "--duration", "0"], "--duration: expected a simulated time > 0 s"),
        (
            ["--velocity", "400", "-o", tmp_path / "h.xlsx"],
            "cannot write a table with suffix '.xlsx'",
        ),
    ):
        r = invoke("simulate", CONFIGS / "nose_gear.toml", *args)
        assert r.exit_code == 2, (args, r.stderr)
        assert message in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_damper_so_small_its_cycle_overflows_is_no_result():
    # scaled as 1 / C_d from the model's C_d, the cycle at 1e-310 is past the largest double:
    # it had been 'ok' with inf amplitudes (null in --json); 1e-300 still fits
    r = invoke("simulate", CONFIGS / "nose_gear.toml", "--velocity", "600", "--cd", "1e-310",
               "--duration", "0.1", "--json")  # fmt: skip
    assert r.exit_code == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["status"] == "not_converged" and report["amplitude"] is None
    r = invoke("simulate", CONFIGS / "nose_gear.toml", "--velocity", "600", "--cd", "1e-300",
               "--duration", "0.1", "--json")  # fmt: skip
    fits = json.loads(r.stdout)
    assert fits["status"] == "ok"
    assert all(np.isfinite(a) and a > 1e300 for a in fits["amplitude"].values())


def test_a_state_named_t_is_refused_where_the_history_has_its_time_column(tmp_path):
    # the state's values had been written in place of the times (a header 't,x')
    text = (CONFIGS / "nose_gear_state_space.toml").read_text()
    assert text.count('"theta"') > 1
    config = tmp_path / "g.toml"
    config.write_text(re.sub(r"\btheta\b", "t", text))  # theta_dot stays
    r = invoke("simulate", config, "--velocity", "400", "-o", tmp_path / "h.csv")
    assert r.exit_code == 2, r.stderr
    assert "model.states: 't' is the time column of the history -o writes" in r.stderr
    assert invoke("simulate", config, "--velocity", "400", "--duration", "0.1").exit_code == 0


@pytest.mark.parametrize("kind", ["nose-gear", "state-space"])
def test_init_round_trips_through_validate_and_sweep(tmp_path, kind):
    path = tmp_path / "my_gear.toml"
    assert invoke("init", kind, "-o", path).exit_code == 0
    v = invoke("validate", path)
    assert v.exit_code == 0, v.stderr
    assert "valid" in v.stdout and "28 velocities" in v.stdout and "estimated" in v.stdout
    out = tmp_path / "t.parquet"
    s = invoke("sweep", path, "-o", out, "--methods", "harmonic_balance", "-q")
    assert s.exit_code == 0, s.stderr
    assert len(pd.read_parquet(out)) == 28 * 3
    # both starters are the paper's example: the same crossings
    j = invoke("critical-speed", path, "--json")
    ref = invoke("critical-speed", CONFIGS / "nose_gear.toml", "--json")
    import json

    got = [c["V0"] for c in json.loads(j.stdout)["crossings"]]
    want = [c["V0"] for c in json.loads(ref.stdout)["crossings"]]
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_init_refuses_to_overwrite_and_unknown_kinds(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text("keep me")
    r = invoke("init", "-o", path)
    assert r.exit_code == 2 and "exists already; give another -o or add --force" in r.stderr
    assert path.read_text() == "keep me"
    r = invoke("init", "nose_gear", "-o", tmp_path / "x.toml")
    assert r.exit_code == 2 and "did you mean 'nose-gear'?" in r.stderr
    assert invoke("init", "-o", path, "--force").exit_code == 0
    assert 'kind = "nose-gear"' in path.read_text()


def test_validate_without_sweep_table(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text(BASE)
    r = invoke("validate", path)
    assert r.exit_code == 0 and "no [sweep] table" in r.stdout and "K0 =" in r.stdout


@pytest.mark.parametrize(
    "unit, metres_per_second",
    [
        ("kn", 0.514444),
        ("mph", 0.44704),
        ("km/h", 0.277778),
        ("m/s", 1.0),
        ("ft/s", 0.3048),
        ("in/s", 0.0254),
    ],
)
def test_velocity_units_against_known_factors(unit, metres_per_second):
    assert VELOCITY_UNITS[unit] == pytest.approx(metres_per_second, rel=1e-5)
    assert velocity_factor(unit, "m") == pytest.approx(metres_per_second, rel=1e-5)
    assert velocity_factor(unit, "in") == pytest.approx(metres_per_second / 0.0254, rel=1e-5)
    assert velocity_factor(unit, "ft") == pytest.approx(metres_per_second / 0.3048, rel=1e-5)


def test_sweep_table_keeps_model_units_and_adds_the_column():
    cfg = parse_config(
        BASE
        + '[units]\nlength = "in"\n[sweep]\nvelocity = { start = 10.0, stop = 50.0, num = 3, unit = "kn" }\n'
        "methods = ['perturbation']\n",
        source="x",
    )
    model = build_model(cfg.model)
    frame = run_sweep(model, plan_sweep(cfg, model))
    np.testing.assert_allclose(frame.V, np.array([10.0, 30.0, 50.0]) * 1852 / 3600 / 0.0254)
    np.testing.assert_allclose(frame[velocity_column("kn")], [10.0, 30.0, 50.0])
    assert list(frame.columns[:2]) == ["V", "V_kn"]


def test_velocity_unit_without_length_unit_is_refused(tmp_path):
    config = tmp_path / "g.toml"
    config.write_text(
        BASE + '[sweep]\nvelocity = { start = 10.0, stop = 50.0, num = 3, unit = "kn" }\n'
    )
    r = invoke("sweep", config, "-o", tmp_path / "t.parquet")
    assert r.exit_code == 2
    assert "sweep.velocity.unit: 'kn' needs the model's length unit" in r.stderr
    assert not (tmp_path / "t.parquet").exists()


def test_unknown_units_are_refused(tmp_path):
    config = tmp_path / "g.toml"
    config.write_text(
        BASE
        + '[units]\nlength = "furlong"\n[sweep]\nvelocity = { start = 10.0, stop = 50.0, num = 3, unit = "knots" }\n'
    )
    r = invoke("validate", config)
    assert r.exit_code == 2
    assert "units.length: 'furlong' is not one of m, cm, mm, in, ft" in r.stderr
    assert "sweep.velocity.unit: 'knots' is not one of kn, mph, km/h, m/s, ft/s, in/s" in r.stderr


def test_plot_cli_writes_and_refuses_bad_tables(tmp_path):
    table = tmp_path / "t.parquet"
    config = tmp_path / "g.toml"
    config.write_text(BASE + "[sweep]\nvelocity = [150.0, 400.0, 900.0]\n")
    assert invoke("sweep", config, "-o", table, "-q").exit_code == 0
    png = tmp_path / "a.png"
    r = invoke("plot", table, "-o", png, "--state", "y")
    assert r.exit_code == 0 and png.read_bytes()[:4] == b"\x89PNG"
    r = invoke("plot", table, "-o", tmp_path / "b.png", "--state", "thetaa")
    assert r.exit_code == 2 and "did you mean 'theta'" in r.stderr
    broken = tmp_path / "broken.csv"
    pd.read_parquet(table).drop(columns=["status"]).to_csv(broken, index=False)
    r = invoke("plot", broken, "-o", tmp_path / "c.png")
    assert r.exit_code == 2 and "status" in r.stderr
    r = invoke("plot", tmp_path / "absent.parquet", "-o", tmp_path / "d.png")
    assert r.exit_code == 2 and "table not found" in r.stderr
    assert not (tmp_path / "b.png").exists() and not (tmp_path / "c.png").exists()
