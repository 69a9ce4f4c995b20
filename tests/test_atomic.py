"""Atomic output: a signal that arrives mid-write is held until the file is whole."""

from __future__ import annotations

import os
import signal
import stat

import numpy as np
import pytest

from shimmy_cli.errors import ShimmyError
from shimmy_cli.io.atomic import atomic_path, signals_deferred


def test_sigint_during_a_write_lands_after_the_file_is_complete(tmp_path):
    target = tmp_path / "batch.npz"
    data = np.arange(200_000.0)
    with (
        pytest.raises(KeyboardInterrupt),
        atomic_path(target, "checkpoint") as tmp,
        open(tmp, "wb") as fh,
    ):
        os.kill(os.getpid(), signal.SIGINT)  # delivered while np.savez is running
        np.savez(fh, data=data)
    with np.load(target) as saved:
        np.testing.assert_array_equal(saved["data"], data)
    assert [p.name for p in tmp_path.iterdir()] == ["batch.npz"]


def test_sigterm_goes_to_the_handler_that_was_installed(tmp_path):
    seen = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    try:
        with signals_deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            assert seen == []  # held
        assert seen == [signal.SIGTERM]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_a_failed_write_leaves_nothing_and_names_the_file(tmp_path):
    target = tmp_path / "table.csv"
    target.write_text("old")
    no_space = r"table\.csv: could not write the table \(No space"
    with pytest.raises(ShimmyError, match=no_space), atomic_path(target, "table") as tmp:
        tmp.write_text("partial")
        raise OSError(28, "No space left on device")
    assert target.read_text() == "old"  # the previous file is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["table.csv"]


def test_files_get_the_usual_mode(tmp_path):
    umask = os.umask(0o022)
    try:
        with atomic_path(tmp_path / "a.txt") as tmp:
            tmp.write_text("x")
    finally:
        os.umask(umask)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644


@pytest.mark.parametrize("mode", [0o444, 0o600, 0o755])
def test_an_overwrite_keeps_the_files_permissions(tmp_path, mode):
    """As an editor's save: the content is replaced, the permissions stay (init --force on a
    read-only config had left it 0644)."""
    target = tmp_path / "a.txt"
    target.write_text("old")
    target.chmod(mode)
    with atomic_path(target) as tmp:
        # writable by its owner while written (a non-root writer of a 0444 mode is refused)
        assert stat.S_IMODE(tmp.stat().st_mode) & stat.S_IWUSR
        tmp.write_text("new")
    assert target.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == mode


def _special_outputs(tmp_path):
    """A FIFO and a link to /dev/null: files no output may replace."""
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    null = tmp_path / "null.csv"
    null.symlink_to("/dev/null")
    return {"fifo": fifo, "null": null}


def _untouched(paths):
    assert stat.S_ISFIFO(os.lstat(paths["fifo"]).st_mode)
    assert os.readlink(paths["null"]) == "/dev/null"
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)  # /dev/null itself is still the device


@pytest.mark.parametrize("kind", ["fifo", "null"])
def test_atomic_writes_never_replace_a_device_or_fifo(tmp_path, kind):
    paths = _special_outputs(tmp_path)
    with pytest.raises(ShimmyError, match="not a regular file"), atomic_path(paths[kind]) as tmp:
        tmp.write_text("x")
    _untouched(paths)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null.csv", "pipe.csv"]


@pytest.mark.parametrize("kind", ["fifo", "null"])
@pytest.mark.parametrize(
    "command",
    [
        ["sweep", "configs/nose_gear.toml", "-o", "{out}", "--format", "csv"],
        ["simulate", "configs/nose_gear.toml", "--velocity", "600", "-o", "{out}"],
        ["continue", "configs/subcritical.toml", "-o", "{out}"],
        ["simulate", "configs/nose_gear.toml", "--velocity", "600", "--plot", "{out}.png"],
        ["init", "-o", "{out}.toml", "--force"],
    ],
    ids=["sweep", "simulate", "continue", "simulate-plot", "init"],
)
def test_no_command_writes_over_a_device_or_fifo(tmp_path, kind, command):
    from shimmy_cli.cli import main as app
    from tests.clirunner import CliRunner
    from tests.conftest import CONFIGS

    paths = _special_outputs(tmp_path)
    for suffix in (".png", ".toml"):
        os.mkfifo(tmp_path / f"pipe.csv{suffix}")
        (tmp_path / f"null.csv{suffix}").symlink_to("/dev/null")
    root = CONFIGS.parent
    args = [a.format(out=paths[kind]).replace("configs/", f"{root}/configs/") for a in command]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2, r.stderr
    assert "not a regular file" in r.stderr and "Traceback" not in r.stderr
    _untouched(paths)
    assert len(list(tmp_path.iterdir())) == 6  # nothing written beside them


@pytest.mark.parametrize(
    "command",
    [
        ["sweep", "configs/nose_gear.toml", "-o", "{long}.csv"],
        ["sweep", "configs/nose_gear.toml", "-o", "{long}/x.csv"],
        ["init", "-o", "{long}.toml"],
        ["simulate", "configs/nose_gear.toml", "--velocity", "600", "--plot", "{long}.png"],
    ],
)
def test_a_name_past_the_file_system_limit_is_one_message(tmp_path, command):
    from shimmy_cli.cli import main as app
    from tests.clirunner import CliRunner
    from tests.conftest import CONFIGS

    long = str(tmp_path / ("a" * 300))
    args = [a.format(long=long).replace("configs/", f"{CONFIGS}/") for a in command]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2, r.stderr
    assert "255" in r.stderr and "internal error" not in r.stderr
    assert list(tmp_path.iterdir()) == []
