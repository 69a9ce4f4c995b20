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
