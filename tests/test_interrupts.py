"""Nothing lost, nothing silent: interrupted and killed sweeps resume to the same table."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from shimmy_cli.cli import main as app
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS

BASE = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
GRID = (
    "[sweep]\nvelocity = { start = 220.0, stop = 2000.0, num = 2000 }\nmethods = ['time_domain']\n"
    "[time_domain]\nbatch_points = 20\n"
)


def sweep_cmd(config: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "shimmy_cli",
        "sweep",
        str(config),
        "-o",
        str(out),
        "--workers",
        "2",
        "-q",
        *extra,
    ]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    config = root / "gear.toml"
    config.write_text(BASE + GRID)
    reference = root / "reference.parquet"
    subprocess.run(sweep_cmd(config, reference), check=True, capture_output=True)
    return config, pd.read_parquet(reference)


def start_and_stop(config: Path, out: Path, sig: int) -> subprocess.CompletedProcess:
    """Start a sweep, wait until two batches are saved, then send ``sig``."""
    partial = out.with_name(out.name + ".partial")
    proc = subprocess.Popen(sweep_cmd(config, out), stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while len(list(partial.glob("batch_*.npz"))) < 2:
        assert proc.poll() is None, "the sweep ended before it could be interrupted"
        assert time.monotonic() < deadline
        time.sleep(0.02)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(proc.args, proc.returncode, "", err)


@pytest.mark.parametrize(
    "sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGKILL, -9)]
)
def test_stopped_sweep_resumes_to_the_same_table(tmp_path, study, sig, code):
    config, reference = study
    out = tmp_path / "table.parquet"
    stopped = start_and_stop(config, out, sig)
    assert stopped.returncode == code, stopped.stderr
    assert not out.exists()  # never a half-written table
    partial = tmp_path / "table.parquet.partial"
    kept = len(list(partial.glob("batch_*.npz")))
    assert kept >= 2
    if sig != signal.SIGKILL:
        assert f"{kept} finished batches are kept in {partial}" in stopped.stderr
        assert "--resume" in stopped.stderr
    saved = {p.name: p.stat().st_mtime_ns for p in partial.glob("batch_*.npz")}
    cmd = [c for c in sweep_cmd(config, out, "--resume") if c != "-q"]
    resumed = subprocess.run(cmd, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    # the kept batches were reused, not recomputed
    assert f"resuming: {len(saved)} finished batches" in resumed.stderr
    pd.testing.assert_frame_equal(pd.read_parquet(out), reference)
    assert not partial.exists()


def test_changed_config_refuses_to_resume(tmp_path, study):
    config, _ = study
    out = tmp_path / "table.parquet"
    assert start_and_stop(config, out, signal.SIGINT).returncode == 130
    changed = tmp_path / "changed.toml"
    changed.write_text(config.read_text().replace("num = 2000", "num = 1999"))
    r = subprocess.run(sweep_cmd(changed, out, "--resume"), capture_output=True, text=True)
    assert r.returncode == 2
    assert "made with another config or other settings, so they cannot be resumed" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_a_dead_worker_fails_the_batch_clearly(tmp_path, study):
    config, _ = study
    out = tmp_path / "table.parquet"
    partial = tmp_path / "table.parquet.partial"
    proc = subprocess.Popen(sweep_cmd(config, out), stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (len(list(partial.glob("batch_*.npz"))) >= 1 and children(proc.pid)):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    os.kill(children(proc.pid)[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "a worker process died (killed, or out of memory)" in err
    assert "--resume" in err and "Traceback" not in err and not out.exists()


def test_full_disk_leaves_no_table(tmp_path, monkeypatch):
    import shimmy_cli.io.table as table

    config = tmp_path / "gear.toml"
    config.write_text(BASE + "[sweep]\nvelocity = [150.0, 600.0]\nmethods = ['harmonic_balance']\n")
    out = tmp_path / "out.parquet"

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(table.os, "replace", full)
    r = CliRunner().invoke(app, ["sweep", str(config), "-o", str(out)])
    assert r.exit_code == 1
    assert f"{out}: could not write the table (No space left on device)" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gear.toml"]


def test_unwritable_directory_is_refused_before_work(tmp_path, monkeypatch):
    import shimmy_cli.io.table as table

    config = tmp_path / "gear.toml"
    config.write_text(BASE + "[sweep]\nvelocity = [150.0, 600.0]\n")
    real = os.access
    # as root every directory is writable: make this one read-only for the check alone
    monkeypatch.setattr(
        table.os, "access", lambda path, mode, **kw: Path(path) != tmp_path and real(path, mode)
    )
    r = CliRunner().invoke(app, ["sweep", str(config), "-o", str(tmp_path / "out.parquet")])
    assert r.exit_code == 2
    assert "is not writable" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gear.toml"]


def test_strict_fails_on_diverged_points(tmp_path):
    out = tmp_path / "t.parquet"
    args = ["sweep", str(CONFIGS / "subcritical.toml"), "-o", str(out), "--methods", "perturbation"]
    lenient = CliRunner().invoke(app, args)
    assert lenient.exit_code == 0 and "diverged 9" in lenient.stderr
    strict = CliRunner().invoke(app, [*args, "--strict"])
    assert strict.exit_code == 1
    assert "--strict: 9 rows are not_converged or diverged" in strict.stderr
    assert out.exists()  # the table is still written, with its statuses


def test_ctrl_c_while_loading_exits_130(monkeypatch):
    import shimmy_cli.models.build as build_module

    def interrupted(path):
        raise KeyboardInterrupt

    monkeypatch.setattr(build_module, "load_config", interrupted)
    r = CliRunner().invoke(app, ["critical-speed", str(CONFIGS / "nose_gear.toml")])
    assert r.exit_code == 130
    assert r.stderr == "error: interrupted; nothing was written\n"


def test_ctrl_c_out_of_an_exec_string_still_exits_130(tmp_path):
    # CPython marks the process to die by SIGINT once a KeyboardInterrupt leaves exec'd code
    # (seen on CI: -2 after the message); python -m is the entry where the mark is kept
    (tmp_path / "interrupted_cli").mkdir()
    (tmp_path / "interrupted_cli" / "__main__.py").write_text(
        "import shimmy_cli.models.build as build\n"
        "from shimmy_cli.cli import main\n"
        "def interrupted(path):\n"
        "    exec('raise KeyboardInterrupt')\n"
        "build.load_config = interrupted\n"
        f"main(['critical-speed', {str(CONFIGS / 'nose_gear.toml')!r}])\n"
    )
    cmd = [sys.executable, "-m", "interrupted_cli"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert (r.returncode, r.stderr) == (130, "error: interrupted; nothing was written\n")


def test_an_error_raised_while_ctrl_c_unwinds_is_still_an_interrupt():
    from shimmy_cli.cli import _Exit, _guarded

    def work():
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise ValueError("seek of closed file") from None  # a library's failed clean-up

    with pytest.raises(_Exit) as caught:
        _guarded(False, work)
    assert caught.value.exit_code == 130
    with pytest.raises(KeyboardInterrupt):
        _guarded(False, work, interrupts=False)


def _catches_sigterm(status: Path) -> bool:
    """Whether the process of /proc/<pid>/status has a handler for SIGTERM."""
    for line in status.read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    return False


@pytest.mark.parametrize(
    "sig, code, name", [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "SIGTERM")]
)
def test_interrupted_continue_leaves_nothing_at_the_output(tmp_path, sig, code, name):
    # a branch of 100,000 points (pivot_freeplay's, past its fold) runs for many minutes
    config = tmp_path / "long.toml"
    config.write_text(
        (CONFIGS / "pivot_freeplay.toml").read_text() + "\n[continuation]\nmax_points = 100000\n"
    )
    out = tmp_path / "diagram.parquet"
    cmd = [sys.executable, "-m", "shimmy_cli", "continue", str(config), "-o", str(out)]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    # inside the run once it catches SIGTERM (its handler is set as the diagram starts)
    status, deadline = Path(f"/proc/{proc.pid}/status"), time.monotonic() + 60
    while status.exists() and not _catches_sigterm(status):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(0.5 if status.exists() else 6.0)  # without /proc: past the imports
    assert proc.poll() is None, "the diagram ended before it could be interrupted"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert f"interrupted ({name}): nothing was written to {out}" in err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.toml"]
