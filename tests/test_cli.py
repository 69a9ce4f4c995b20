"""The command line end to end: critical-speed output, JSON, version, entry points."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from shimmy_cli import __version__
from shimmy_cli.cli import main as app
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS

runner = CliRunner()


def run_json(path) -> dict:
    result = runner.invoke(app, ["critical-speed", str(path), "--json"])
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    return json.loads(result.stdout)  # exactly one JSON object


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.stdout.strip() == f"shimmy {__version__}"


def test_json_report_fields():
    report = run_json(CONFIGS / "nose_gear.toml")
    assert report["model"] == "nose-gear"
    assert report["velocity_range"] == [1.0, 10000.0]
    first, second = report["crossings"]
    assert first["kind"] == "hopf" and first["direction"] == "destabilizing"
    assert second["direction"] == "restabilizing"
    assert first["criticality"] == "supercritical" and first["cycle_side"] == "above"
    assert first["frequency_hz"] == pytest.approx(first["omega0"] / (2 * np.pi))
    assert set(first["amplitude_slope"]) == {"theta_dot", "theta", "y"}
    for key in ("alpha", "beta_per_velocity", "gamma"):
        assert len(first[key]) == 2


def numbers(report: dict) -> list[float]:
    out = []
    for c in report["crossings"]:
        out += [c["V0"], c["omega0"], c["frequency_slope"], *c["alpha"], *c["beta_per_velocity"]]
        out += [*c["gamma"], *c["amplitude_slope"].values()]
    return out


def test_toml_yaml_and_state_space_twin_agree():
    toml = run_json(CONFIGS / "nose_gear.toml")
    yaml = run_json(CONFIGS / "nose_gear.yaml")
    twin = run_json(CONFIGS / "nose_gear_state_space.toml")
    assert yaml["crossings"] == toml["crossings"]
    np.testing.assert_allclose(numbers(twin), numbers(toml), rtol=1e-12)
    assert [c["criticality"] for c in twin["crossings"]] == [
        c["criticality"] for c in toml["crossings"]
    ]


def test_human_table():
    result = runner.invoke(app, ["critical-speed", str(CONFIGS / "nose_gear.toml")])
    assert result.exit_code == 0
    report = run_json(CONFIGS / "nose_gear.toml")
    assert f"{report['crossings'][0]['V0']:.8g}" in result.stdout
    for word in ("destabilizing", "restabilizing", "supercritical", "gamma"):
        assert word in result.stdout


def test_module_entry_point_and_console_script():
    script = shutil.which("shimmy")
    assert script is not None, "the console script is not installed (pip install -e .)"
    for cmd in ([sys.executable, "-m", "shimmy_cli", "--version"], [script, "--version"]):
        out = subprocess.run(cmd, capture_output=True, text=True, check=True)
        assert out.stdout.strip() == f"shimmy {__version__}"


def test_divergence_crossing_has_null_cycle_fields(tmp_path):
    path = tmp_path / "div.toml"
    path.write_text(
        """
[model]
kind = "state-space"
states = ["x", "y"]
mass = [[1.0, 0.0], [0.0, 1.0]]
stiffness = [[1.0, 0.0], [0.0, 2.0]]
stiffness_velocity = [[-0.01, 0.0], [0.0, 0.0]]
damper_state = "x"
damper_vector = [1.0, 0.0]
damper_coefficient = 1.0
[critical_speed]
velocity_range = [1.0, 1000.0]
"""
    )
    (c,) = run_json(path)["crossings"]
    assert c["kind"] == "divergence" and c["V0"] == pytest.approx(100.0)
    assert c["criticality"] is None and c["gamma"] is None and c["amplitude_slope"] is None


def test_critical_speed_branches_of_a_huge_damper_scale_as_one_over_c_d(tmp_path):
    """C_d = 1e13 puts the first-order branch below the default amplitude scan (it crashed,
    and a truncated branch was reported before that): the scan moves to it. Amplitudes go as
    1 / C_d at each V (the square-law damper's first order is linear in V - V0), so the
    branch's d amp / dV over its whole range is the paper's C_d's times 2268 / 1e13."""
    text = (CONFIGS / "nose_gear.toml").read_text()
    huge = tmp_path / "huge.toml"
    huge.write_text(text.replace("damper_coefficient = 2268.0 ", "damper_coefficient = 1e13 ", 1))
    records = []
    for path in (CONFIGS / "nose_gear.toml", huge):
        r = CliRunner().invoke(app, ["critical-speed", str(path), "--json"])
        assert r.exit_code == 0, r.stderr
        records.append(json.loads(r.stdout)["crossings"])
    for paper, big in zip(*records, strict=True):
        assert big["V0"] == pytest.approx(paper["V0"], rel=1e-12)
        (bp,), (bb,) = paper["branches"], big["branches"]

        def slope(branch):
            (v0, v1), (a0, a1) = branch["velocity"], branch["amplitude"]
            return (a1 - a0) / (v1 - v0)

        assert abs(slope(bb)) == pytest.approx(abs(slope(bp)) * 2268.0 / 1e13, rel=1e-6)
        # the branch spans V0 to V0 of V0 (its local theory's reach) to the scan's 10 % steps in
        # amplitude, not a piece of it (the truncated one spanned 9 % of V0)
        lo, hi = sorted(bb["velocity"])
        assert 0.85 * big["V0"] < hi - lo <= big["V0"] * (1 + 1e-9)


@pytest.mark.parametrize(
    ("methods", "said"),
    [
        ("time_domain", "no finished batches in"),
        ("perturbation", "nothing to resume (only the time domain keeps batches)"),
    ],
)
def test_resume_with_nothing_to_resume_says_so(tmp_path, methods, said):
    """--resume where no run was interrupted starts from the first batch, and says so."""
    config = tmp_path / "g.toml"
    base = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
    config.write_text(base + f"[sweep]\nvelocity = [300.0, 600.0]\nmethods = ['{methods}']\n")
    out = tmp_path / "t.csv"
    result = runner.invoke(app, ["sweep", str(config), "-o", str(out), "--resume"])
    assert result.exit_code == 0, result.stderr
    assert said in result.stderr
    assert out.exists()
