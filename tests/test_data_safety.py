"""Nothing lost, nothing mixed: outputs that are inputs, checkpoint directories shimmy did not
make, two runs on one output, batches of another run, and signals while the table is written."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from shimmy_cli.cli import main as app
from shimmy_cli.errors import ConfigError
from shimmy_cli.io.checkpoint import MARKER, Checkpoint
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS

runner = CliRunner()
BASE = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
SMALL = BASE + "[sweep]\nvelocity = [300.0, 600.0]\nmethods = ['time_domain']\n"
LONG = (
    BASE + "[sweep]\nvelocity = { start = 220.0, stop = 2000.0, num = 2000 }\n"
    "methods = ['time_domain']\n[time_domain]\nbatch_points = 20\n"
)


def one_error(r, *parts: str) -> None:
    assert r.exit_code == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for part in parts:
        assert part in lines[0]
    assert "Traceback" not in r.stderr


def test_output_that_is_the_config_is_refused(tmp_path):
    config = tmp_path / "g2.toml"
    config.write_text(SMALL)
    before = config.read_bytes()
    r = runner.invoke(app, ["sweep", str(config), "-o", str(config), "--format", "csv"])
    one_error(r, "g2.toml", "is the input")
    assert config.read_bytes() == before
    # the same file by another name: a symlink
    link = tmp_path / "link.csv"
    link.symlink_to(config)
    r = runner.invoke(app, ["sweep", str(config), "-o", str(link)])
    one_error(r, "is the input")
    assert config.read_bytes() == before


def test_format_disagreeing_with_the_suffix_is_refused(tmp_path):
    config = tmp_path / "g.toml"
    config.write_text(SMALL)
    r = runner.invoke(
        app, ["sweep", str(config), "-o", str(tmp_path / "m.parquet"), "--format", "csv"]
    )
    one_error(r, "m.parquet", "--format csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.toml"]


@pytest.mark.parametrize("kind", ["foreign directory", "file", "symlink"])
def test_a_partial_path_shimmy_did_not_make_is_left_alone(tmp_path, kind):
    config = tmp_path / "g.toml"
    config.write_text(SMALL)
    out = tmp_path / "E.parquet"
    partial = tmp_path / "E.parquet.partial"
    if kind == "foreign directory":
        partial.mkdir()
        (partial / "thesis.txt").write_text("x")
    elif kind == "file":
        partial.write_text("x")
    else:
        target = tmp_path / "elsewhere"
        target.mkdir()
        (target / "keep.txt").write_text("x")
        partial.symlink_to(target)
    for extra in ([], ["--resume"]):
        r = runner.invoke(app, ["sweep", str(config), "-o", str(out), *extra])
        one_error(r, "E.parquet.partial")
    assert not out.exists()
    if kind == "foreign directory":
        assert (partial / "thesis.txt").read_text() == "x"
    elif kind == "file":
        assert partial.read_text() == "x"
    else:
        assert (tmp_path / "elsewhere" / "keep.txt").read_text() == "x"


def test_an_empty_directory_is_taken_and_shimmy_removes_only_its_own(tmp_path):
    config = tmp_path / "g.toml"
    config.write_text(SMALL)
    out = tmp_path / "E.parquet"
    (tmp_path / "E.parquet.partial").mkdir()
    r = runner.invoke(app, ["sweep", str(config), "-o", str(out), "-q"])
    assert r.exit_code == 0, r.stderr
    assert out.exists() and not (tmp_path / "E.parquet.partial").exists()


def test_a_batch_of_another_run_is_refused(tmp_path):
    directory = tmp_path / "t.parquet.partial"
    points = np.array([[0.0, 300.0, 2268.0]])
    arrays = (np.ones((1, 3)), np.ones(1), np.array(["ok"], dtype=object), np.ones(1), np.ones(1))
    first = Checkpoint(directory, "key-of-run-A")
    first.save(0, points, arrays)
    first._release_lock()
    # run B, resuming into A's directory with its own key file swapped in, must not use A's batch
    (directory / "key").write_text("key-of-run-B")
    with pytest.raises(ConfigError, match="belongs to another run"):
        Checkpoint(directory, "key-of-run-B", resume=True)  # refused before any batch is used


def sweep_cmd(config: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "shimmy_cli", "sweep", str(config), "-o", str(out),
            "--workers", "1", "-q", *extra]  # fmt: skip


def test_two_live_runs_on_one_output_do_not_both_proceed(tmp_path):
    config_a, config_b = tmp_path / "a.toml", tmp_path / "b.toml"
    config_a.write_text(LONG)
    config_b.write_text(LONG.replace("num = 2000", "num = 1999"))
    out = tmp_path / "M.parquet"
    partial = tmp_path / "M.parquet.partial"
    first = subprocess.Popen(sweep_cmd(config_a, out), stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list(partial.glob("batch_*.npz")):
            assert first.poll() is None and time.monotonic() < deadline
        for extra in ([], ["--resume"]):
            second = subprocess.run(
                sweep_cmd(config_b, out, *extra), capture_output=True, text=True, timeout=60
            )
            assert second.returncode == 2, second.stderr
            assert "another sweep is writing this output" in second.stderr
        assert first.poll() is None  # the first run was not disturbed
    finally:
        first.kill()
        first.wait(timeout=30)
    # a killed run leaves no stuck lock: the next run takes the directory over
    r = subprocess.run(sweep_cmd(config_b, out), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert out.exists() and not partial.exists()


@pytest.mark.parametrize("command", ["sweep", "continue"])
@pytest.mark.parametrize(
    "sig, code, name", [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "SIGTERM")]
)
def test_a_signal_while_the_table_is_written_finishes_it_and_says_so(
    tmp_path, monkeypatch, command, sig, code, name
):
    import pandas as pd

    config = tmp_path / "g.toml"
    config.write_text(SMALL if command == "sweep" else (CONFIGS / "subcritical.toml").read_text())
    out = tmp_path / "big.csv"
    out.write_text("the previous table\n")
    real = pd.DataFrame.to_csv

    def interrupted(self, *args, **kwargs):
        os.kill(os.getpid(), sig)  # arrives mid-write
        return real(self, *args, **kwargs)

    monkeypatch.setattr(pd.DataFrame, "to_csv", interrupted)
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    r = runner.invoke(app, [command, str(config), "-o", str(out), "-q"])
    assert r.exit_code == code, r.stderr
    rows = pd.read_csv(out).shape[0]  # the new table, whole: the same choice for both
    assert rows == 2 if command == "sweep" else rows > 10
    assert r.stderr.strip() == (
        f"interrupted ({name}) while writing the table; the table was complete: wrote {rows} "
        f"rows to {out}"
    )
    assert not (tmp_path / "big.csv.partial").exists()
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_the_marker_is_what_makes_a_directory_shimmys(tmp_path):
    directory = tmp_path / "x.parquet.partial"
    Checkpoint(directory, "k").remove()
    assert not directory.exists()
    directory.mkdir()
    (directory / "batch_000000.npz").write_text("not ours")
    with pytest.raises(ConfigError, match="not made by shimmy"):
        Checkpoint(directory, "k")
    (directory / MARKER).write_text("")
    Checkpoint(directory, "k").remove()  # now it is shimmy's: cleared and removed
    assert not directory.exists()


def test_a_study_too_large_for_memory_is_refused_before_any_model_is_built(tmp_path):
    base = (CONFIGS / "nose_gear.toml").read_text()
    samples = (
        "\n[sweep.samples]\nn = 10000000\n[sweep.samples.parameters]\n"
        "inertia = { distribution = 'normal', mean = 189.0, std = 5.0 }\n"
    )
    config = tmp_path / "mc.toml"
    config.write_text(base + samples)
    start = time.perf_counter()
    for command in (["sweep", str(config), "-o", str(tmp_path / "t.parquet")],
                    ["critical-speed", str(config), "--json"]):  # fmt: skip
        r = runner.invoke(app, command)
        one_error(r, "mc.toml", "sweep.samples.parameters", "10,000,000 samples", "split the study")
    assert time.perf_counter() - start < 5  # refused up front: no sample drawn, no model built
