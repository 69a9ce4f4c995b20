"""Bad input to ``shimmy sweep``: one clear message on stderr, exit code 2, nothing written.

Every case starts from ``configs/nose_gear.toml``, shrinks its sweep to one velocity and one
method (so that a case the CLI wrongly accepted would still finish fast), mutates the text,
writes it into ``tmp_path`` and runs the CLI with the output in ``tmp_path/out``. Each bad
case checks the exit code, that stderr names the file (or the option) and the key and says
what is expected, that stdout is empty, that no traceback is shown, and that no file at all
(no table, no temporary file) appeared anywhere under ``tmp_path``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from shimmy_cli.cli import main as app
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS

NOSE_TOML = (CONFIGS / "nose_gear.toml").read_text(encoding="utf-8")

VELOCITY = "velocity = { start = 150.0, stop = 1500.0, num = 28 }"
METHODS = 'methods = ["perturbation", "harmonic_balance", "time_domain"]'
DAMPERS = "damper_coefficient = [1134.0, 2268.0, 4536.0]"
INITIAL = "initial_state = { theta = 1e-3 }"
EXPECTED_METHODS = "expected any of perturbation, harmonic_balance, time_domain, shooting"


def mutate(text: str, old: str, new: str) -> str:
    """Replace the single occurrence of ``old`` (so the test fails loudly if a config changes)."""
    assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times in the config"
    return text.replace(old, new)


#: The shipped config with a one-point, one-method sweep.
TINY = mutate(
    mutate(NOSE_TOML, VELOCITY, "velocity = [300.0]"), METHODS, 'methods = ["harmonic_balance"]'
)


def tiny(old: str, new: str) -> str:
    return mutate(TINY, old, new)


def snapshot(root: Path) -> set[str]:
    """Every file and directory under ``root``, hidden ones included."""
    found = set()
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            found.add(os.path.relpath(os.path.join(folder, name), root))
    return found


@dataclass
class Run:
    exit_code: int
    stdout: str
    stderr: str
    created: set[str]  # paths under tmp_path that appeared during the run
    exception: BaseException | None  # what escaped the command: only SystemExit may
    config: Path
    output: Path | None


def run(tmp_path: Path, text: str, *options: str, output: str | None = "table.parquet") -> Run:
    """``shimmy sweep tmp_path/gear.toml -o tmp_path/out/<output> *options`` from tmp_path."""
    config = tmp_path / "gear.toml"
    config.write_text(text, encoding="utf-8")
    out_dir = tmp_path / "out"
    out_dir.mkdir(exist_ok=True)
    out = None if output is None else out_dir / output
    args = ["sweep", str(config), *([] if out is None else ["-o", str(out)]), *options]
    before = snapshot(tmp_path)
    cwd = os.getcwd()
    os.chdir(tmp_path)  # a default ./gear.parquet would land here and be caught
    try:
        result = CliRunner().invoke(app, args)
    finally:
        os.chdir(cwd)
    created = snapshot(tmp_path) - before
    return Run(
        result.exit_code, result.stdout, result.stderr, created, result.exception, config, out
    )


def flat(text: str) -> str:
    """stderr without rich's panel borders and line wrapping."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


def assert_rejected(r: Run, prefix: str, *expected: str) -> None:
    """Exit 2, stderr starts with ``error: <prefix>: `` and holds ``expected``; nothing else."""
    assert r.exit_code == 2, (r.exit_code, r.stdout, r.stderr)
    assert r.stdout == ""
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert "Traceback" not in r.stderr
    assert r.stderr.startswith(f"error: {prefix}: "), r.stderr
    for fragment in expected:
        assert fragment in r.stderr, (fragment, r.stderr)
    assert r.created == set(), f"written despite the error: {sorted(r.created)}"


def assert_config_rejected(r: Run, *expected: str) -> None:
    assert_rejected(r, str(r.config), *expected)


# --------------------------------------------------------------------------- [sweep]


def test_no_sweep_table(tmp_path):
    text, n = re.subn(r"^\[sweep\].*?\n\n", "", NOSE_TOML, flags=re.S | re.M)
    assert n == 1 and "[sweep]" not in text and "methods" not in text
    assert_config_rejected(
        run(tmp_path, text),
        "no [sweep] table; add one, e.g.\n  [sweep]\n"
        "  velocity = { start = 150.0, stop = 1500.0, num = 60 }",
    )


def test_velocity_range_without_num_or_step(tmp_path):
    text = tiny("velocity = [300.0]", "velocity = { start = 150.0, stop = 1500.0 }")
    assert_config_rejected(
        run(tmp_path, text),
        "invalid configuration:\n  - sweep.velocity: give exactly one of num "
        "(how many values) and step (their spacing)",
    )


def test_velocity_range_with_num_and_step(tmp_path):
    text = tiny(
        "velocity = [300.0]", "velocity = { start = 150.0, stop = 1500.0, num = 3, step = 10.0 }"
    )
    assert_config_rejected(
        run(tmp_path, text),
        "  - sweep.velocity: give exactly one of num (how many values) and step (their spacing)",
    )


def test_velocity_num_zero(tmp_path):
    text = tiny("velocity = [300.0]", "velocity = { start = 150.0, stop = 1500.0, num = 0 }")
    assert_config_rejected(
        run(tmp_path, text),
        "  - sweep.velocity.num: Input should be greater than or equal to 1, got 0",
    )


@pytest.mark.parametrize(
    ("step", "shown"), [("-10.0", "-10"), ("0.0", "0")], ids=["wrong-sign", "zero"]
)
def test_velocity_bad_step(tmp_path, step, shown):
    text = tiny(
        "velocity = [300.0]", f"velocity = {{ start = 150.0, stop = 1500.0, step = {step} }}"
    )
    assert_config_rejected(
        run(tmp_path, text),
        f"  - sweep.velocity: step = {shown} cannot go from start = 150 to stop = 1500; "
        "it must be nonzero with the sign of stop - start",
    )


def test_velocity_empty_list(tmp_path):
    assert_config_rejected(
        run(tmp_path, tiny("velocity = [300.0]", "velocity = []")),
        "  - sweep.velocity: List should have at least 1 item after validation, not 0, got []",
    )


@pytest.mark.parametrize(
    ("velocity", "key", "shown"),
    [
        ("[300.0, nan]", "1", "nan"),
        ("[inf, 300.0]", "0", "inf"),
        ("{ start = 150.0, stop = inf, num = 3 }", "stop", "inf"),
    ],
    ids=["nan-in-list", "inf-in-list", "inf-stop"],
)
def test_velocity_not_finite(tmp_path, velocity, key, shown):
    assert_config_rejected(
        run(tmp_path, tiny("velocity = [300.0]", f"velocity = {velocity}")),
        f"  - sweep.velocity.{key}: Input should be a finite number, got {shown}",
    )


@pytest.mark.parametrize(
    ("velocity", "key", "shown"),
    [
        ("[300.0, -5.0]", "1", "-5.0"),
        ("{ start = -150.0, stop = 1500.0, num = 3 }", "start", "-150.0"),
    ],
    ids=["in-list", "start"],
)
def test_velocity_negative(tmp_path, velocity, key, shown):
    assert_config_rejected(
        run(tmp_path, tiny("velocity = [300.0]", f"velocity = {velocity}")),
        f"  - sweep.velocity.{key}: Input should be greater than or equal to 0, got {shown}",
    )


def test_velocity_unknown_key_suggests(tmp_path):
    text = tiny("velocity = [300.0]", "velocity = { start = 150.0, stp = 1500.0, num = 3 }")
    assert_config_rejected(
        run(tmp_path, text), "  - sweep.velocity.stp: unknown key; did you mean 'stop'?"
    )


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("0.0", "sweep.damper_coefficient: Input should be greater than 0, got 0.0"),
        ("-1.0", "sweep.damper_coefficient: Input should be greater than 0, got -1.0"),
        (
            "[1134.0, -2.0]",
            "sweep.damper_coefficient.1: Input should be greater than 0, got -2.0",
        ),
        (
            "[]",
            "sweep.damper_coefficient: List should have at least 1 item after validation, "
            "not 0, got []",
        ),
    ],
    ids=["zero", "negative", "negative-in-list", "empty-list"],
)
def test_bad_damper_coefficient(tmp_path, value, expected):
    text = tiny(DAMPERS, f"damper_coefficient = {value}")
    assert_config_rejected(run(tmp_path, text), f"  - {expected}")


def test_unknown_method_in_config_suggests(tmp_path):
    text = tiny('methods = ["harmonic_balance"]', 'methods = ["harmonic"]')
    assert_config_rejected(
        run(tmp_path, text),
        "  - sweep.methods.0: 'harmonic' is not one of perturbation, harmonic_balance, "
        "time_domain, shooting; did you mean 'harmonic_balance'?",
    )


# --------------------------------------------------------------------------- --methods


def test_unknown_method_on_command_line_suggests(tmp_path):
    r = run(tmp_path, TINY, "--methods", "perturbation,harmonic")
    assert_rejected(
        r,
        "--methods",
        f"unknown method 'harmonic'; {EXPECTED_METHODS}; did you mean 'harmonic_balance'?",
    )


@pytest.mark.parametrize("value", ["", " , "], ids=["empty", "only-commas"])
def test_empty_methods_option(tmp_path, value):
    assert_rejected(
        run(tmp_path, TINY, "--methods", value),
        "--methods",
        f"give at least one method; {EXPECTED_METHODS}",
    )


# --------------------------------------------------------------------------- [time_domain]


def test_unknown_time_domain_key_suggests(tmp_path):
    text = tiny(INITIAL, f"{INITIAL}\nsteps_per_perod = 64")
    assert_config_rejected(
        run(tmp_path, text),
        "  - time_domain.steps_per_perod: unknown key; did you mean 'steps_per_period'?",
    )


def test_initial_state_unknown_state_suggests(tmp_path):
    text = tiny(INITIAL, "initial_state = { thetta = 1e-3 }")
    assert_config_rejected(
        run(tmp_path, text),
        "invalid configuration:\n  - time_domain.initial_state.thetta: not a state of the "
        "model (theta_dot, theta, y); did you mean 'theta'?",
    )


@pytest.mark.parametrize(
    "state", ["{ theta = 0.0 }", "{ theta_dot = 0.0, theta = 0.0, y = 0.0 }"], ids=["one", "all"]
)
def test_initial_state_all_zero(tmp_path, state):
    text = tiny(INITIAL, f"initial_state = {state}")
    assert_config_rejected(
        run(tmp_path, text),
        "  - time_domain.initial_state: all zero; the gear would stay at rest",
    )


def test_initial_state_unknown_string(tmp_path):
    text = tiny(INITIAL, 'initial_state = "harmonic"')
    assert_config_rejected(
        run(tmp_path, text),
        "  - time_domain.initial_state: expected a table of state values such as "
        "{ theta = 1e-3 } or \"harmonic_balance\", got 'harmonic'",
    )


@pytest.mark.parametrize(
    ("value", "expected"),
    [("0.0", "greater than 0, got 0.0"), ("1.0", "less than 0.1, got 1.0")],
    ids=["zero", "one"],
)
def test_bad_rtol(tmp_path, value, expected):
    text = tiny(INITIAL, f"{INITIAL}\nrtol = {value}")
    assert_config_rejected(run(tmp_path, text), f"  - time_domain.rtol: Input should be {expected}")


def test_steps_per_period_too_small(tmp_path):
    text = tiny(INITIAL, f"{INITIAL}\nsteps_per_period = 8")
    assert_config_rejected(
        run(tmp_path, text),
        "  - time_domain.steps_per_period: Input should be greater than or equal to 16, got 8",
    )


# --------------------------------------------------------------------------- output


@pytest.mark.parametrize(
    ("name", "shown"), [("out.xlsx", "'.xlsx'"), ("out", "'(none)'")], ids=["xlsx", "no-suffix"]
)
def test_output_suffix_not_writable(tmp_path, name, shown):
    r = run(tmp_path, TINY, output=name)
    assert_rejected(
        r,
        str(r.output),
        f"cannot write a table with suffix {shown}; use .parquet or .csv, "
        "or give --format parquet|csv",
    )


def test_unknown_format_option(tmp_path):
    assert_rejected(
        run(tmp_path, TINY, "--format", "json"),
        "--format",
        "unknown table format 'json'; expected parquet or csv",
    )


def test_output_directory_missing(tmp_path):
    r = run(tmp_path, TINY, output="missing/table.parquet")
    assert_rejected(
        r, str(r.output), f"output directory {str(tmp_path / 'out' / 'missing')!r} does not exist"
    )
    assert not (tmp_path / "out" / "missing").exists()


@pytest.mark.parametrize(
    ("name", "options"), [("table.parquet", ()), ("results", ("--format", "csv"))]
)
def test_output_is_a_directory(tmp_path, name, options):
    (tmp_path / "out" / name).mkdir(parents=True)
    r = run(tmp_path, TINY, *options, output=name)
    assert_rejected(r, str(r.output), "is a directory; give a file name such as results.parquet")
    assert list((tmp_path / "out" / name).iterdir()) == []


def test_grid_too_large_for_memory(tmp_path, monkeypatch):
    import shimmy_cli.studies.sweep
    from shimmy_cli.io.config import VelocityGrid

    def never(self):
        raise AssertionError("the grid was built")

    # 16 GiB available: the limit is half of it; the grid must never be materialized
    monkeypatch.setattr(shimmy_cli.studies.sweep, "_available_memory", lambda: 16 * 1024**3)
    monkeypatch.setattr(VelocityGrid, "velocities", never)
    text = tiny("velocity = [300.0]", "velocity = { start = 1.0, stop = 2.0, num = 10000000000 }")
    r = run(tmp_path, text)
    # 1e10 V x 3 C_d x 1 method rows of 3 + 10 cells of 24 bytes = 8717 GiB
    assert_config_rejected(
        r,
        "sweep.velocity: the grid has 30,000,000,000 points x 1 method; its table would need "
        "about 8,717 GiB, more than the 8 GiB at hand. Split the velocity range into 1,090 "
        "or more configs and run them one by one.",
    )


@pytest.mark.parametrize("value", ["0", "-3"])
def test_workers_not_positive(tmp_path, value):
    r = run(tmp_path, TINY, "--workers", value)
    assert r.exit_code == 2, (r.exit_code, r.stdout, r.stderr)
    assert r.stdout == ""
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert "Traceback" not in r.stderr
    assert "Invalid value for '--workers': Input should be greater than or equal to 1" in flat(
        r.stderr
    ), r.stderr
    assert r.created == set()


# --------------------------------------------------------------------------- valid sweeps

VALID = mutate(NOSE_TOML, VELOCITY, "velocity = [150.0, 600.0]")


def test_tiny_valid_sweep(tmp_path):
    r = run(tmp_path, VALID)
    assert r.exit_code == 0, r.stderr
    assert r.stdout == ""
    assert r.created == {os.path.join("out", "table.parquet")}
    table = pq.read_table(r.output).to_pandas()
    assert len(table) == 2 * 3 * 3  # V x C_d x methods
    assert sorted(set(table["method"])) == ["harmonic_balance", "perturbation", "time_domain"]
    assert "swept 2 velocities x 3 C_d = 6 points with perturbation, harmonic_balance, " in r.stderr
    assert r.stderr.endswith(f"\nwrote 18 rows to {r.output}\n"), r.stderr


def test_quiet_prints_nothing(tmp_path):
    r = run(tmp_path, VALID, "--quiet")
    assert r.exit_code == 0, r.stderr
    assert r.stdout == ""
    assert r.stderr == ""
    assert r.created == {os.path.join("out", "table.parquet")}


def test_csv_output(tmp_path):
    import pandas as pd

    r = run(tmp_path, VALID, "-q", output="x.csv")
    assert r.exit_code == 0, r.stderr
    # the table and its metadata sidecar
    assert r.created == {os.path.join("out", "x.csv"), os.path.join("out", "x.csv.json")}
    assert r.output.read_text(encoding="utf-8").startswith("V,Cd,method,branch,amp_")
    assert len(pd.read_csv(r.output)) == 18


def test_default_output_is_config_stem_in_current_directory(tmp_path, monkeypatch):
    config_dir = tmp_path / "configs"
    config_dir.mkdir()
    config = config_dir / "my_gear.toml"
    config.write_text(VALID, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    result = CliRunner().invoke(app, ["sweep", str(config)])
    assert result.exit_code == 0, result.stderr
    assert snapshot(tmp_path) - before == {"my_gear.parquet"}
    assert result.stderr.endswith("\nwrote 18 rows to my_gear.parquet\n"), result.stderr
    assert len(pq.read_table(tmp_path / "my_gear.parquet")) == 18


def test_library_callers_get_the_same_method_check():
    from shimmy_cli.errors import ConfigError
    from shimmy_cli.io.config import parse_config
    from shimmy_cli.models.build import build_model
    from shimmy_cli.studies.sweep import plan_sweep

    cfg = parse_config(NOSE_TOML, source="nose_gear.toml")
    with pytest.raises(ConfigError, match=r"^methods: unknown method 'shoting'; .*'shooting'\?$"):
        plan_sweep(cfg, build_model(cfg.model), ["perturbation", "shoting"])
    with pytest.raises(ConfigError, match=r"^methods: give at least one method"):
        plan_sweep(cfg, build_model(cfg.model), [])
