"""Dask as the engine: the same batches on a LocalCluster give the same table, and survive a
killed worker."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from shimmy_cli.cli import main as app
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS

distributed = pytest.importorskip("distributed")

BASE = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
GRID = (
    "[sweep]\nvelocity = { start = 220.0, stop = 2000.0, num = 1200 }\nmethods = ['time_domain']\n"
    "[time_domain]\nbatch_points = 20\n"
)


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None, silence_logs=50,
    ) as c:  # fmt: skip
        yield c


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("dask")
    config = root / "gear.toml"
    config.write_text(BASE + GRID)
    local = root / "local.parquet"
    cmd = [sys.executable, "-m", "shimmy_cli", "sweep", str(config), "-o", str(local), "-q"]
    subprocess.run(cmd, check=True, capture_output=True)
    return config, pd.read_parquet(local)


def run(config, out, address, *extra):
    cmd = [sys.executable, "-m", "shimmy_cli", "sweep", str(config), "-o", str(out), "-q"]
    return [*cmd, "--scheduler", address, *extra]


def test_dask_table_equals_the_local_pool(tmp_path, cluster, study):
    config, local = study
    out = tmp_path / "dask.parquet"
    r = subprocess.run(run(config, out, cluster.scheduler_address), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(pd.read_parquet(out), local)


def test_a_parameter_study_on_dask_equals_the_local_pool(tmp_path, cluster):
    """A study's shared batches mix combinations; on the cluster they give the same table."""
    config = tmp_path / "study.toml"
    config.write_text(
        BASE + "[sweep]\nvelocity = { start = 300.0, stop = 1500.0, num = 8 }\n"
        "methods = ['time_domain']\n[sweep.parameters]\nmechanical_trail = [2.0, 2.5, 3.0]\n"
        "[time_domain]\nbatch_points = 5\n"
    )
    local, remote = tmp_path / "local.parquet", tmp_path / "dask.parquet"
    cmd = [sys.executable, "-m", "shimmy_cli", "sweep", str(config), "-q", "--workers", "2"]
    subprocess.run([*cmd, "-o", str(local)], check=True, capture_output=True)
    r = subprocess.run(
        run(config, remote, cluster.scheduler_address), capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(pd.read_parquet(remote), pd.read_parquet(local))


def test_a_killed_dask_worker_is_survived(tmp_path, cluster, study):
    config, local = study
    out = tmp_path / "dask.parquet"
    partial = tmp_path / "dask.parquet.partial"
    proc = subprocess.Popen(
        run(config, out, cluster.scheduler_address), stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 60
    while len(list(partial.glob("batch_*.npz"))) < 2:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    with distributed.Client(cluster) as client:
        pids = list(client.run(os.getpid).values())
    os.kill(pids[0], signal.SIGKILL)  # the nanny restarts it; Dask reschedules its batch
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    pd.testing.assert_frame_equal(pd.read_parquet(out), local)


def test_executor_table_and_errors(tmp_path, monkeypatch):
    config = tmp_path / "g.toml"
    config.write_text(BASE + '[executor]\nkind = "dask"\n[sweep]\nvelocity = [300.0]\n')
    r = CliRunner().invoke(app, ["validate", str(config)])
    assert r.exit_code == 2 and 'kind = "dask" needs address = "tcp://host:8786"' in r.stderr
    config.write_text(BASE + "[sweep]\nvelocity = [300.0]\nmethods = ['time_domain']\n")
    r = CliRunner().invoke(
        app,
        [
            "sweep",
            str(config),
            "-o",
            str(tmp_path / "t.parquet"),
            "--scheduler",
            "tcp://127.0.0.1:9",
        ],
    )
    assert r.exit_code == 1 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in r.stderr
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed
    r = CliRunner().invoke(
        app,
        [
            "sweep",
            str(config),
            "-o",
            str(tmp_path / "t.parquet"),
            "--scheduler",
            "tcp://127.0.0.1:9",
        ],
    )
    assert r.exit_code == 2 and "pip install 'landing-gear-shimmy[dask]'" in r.stderr
    assert not (tmp_path / "t.parquet").exists()
