"""Checkpoints of a sweep: finished time-domain batches kept in ``<output>.partial/``.

A sweep's expensive part, the time-domain batches, is saved batch by batch as each one
finishes (each file written atomically). An interrupted run leaves the directory behind;
``shimmy sweep --resume`` reuses every batch whose run had the same key (a hash of the model
matrices, the grid, the methods and every setting) and computes only the rest, so the table
is identical to an uninterrupted run's. The directory is removed once the table is written.

The directory carries a marker (``.shimmy-checkpoints``): shimmy clears or removes only a
directory with that marker, never one it did not make. Every batch file carries the run's
key, so a batch of another run is never mixed in, and a running sweep holds a lock on the
directory (``flock`` on its ``lock`` file, released by the kernel when the process ends, so a
killed run leaves nothing stuck): a second sweep on the same output refuses while it runs.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import stat
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_cli.errors import ConfigError
from shimmy_cli.io.atomic import atomic_path
from shimmy_cli.io.messages import shown_path
from shimmy_cli.version import __version__

__all__ = ["Checkpoint", "partial_directory", "sweep_key"]

_FIELDS = ("amplitude", "omega", "status", "simulated_time", "periods")
#: The file that says a directory is shimmy's own checkpoint directory.
MARKER = ".shimmy-checkpoints"
_DAMAGED = "not a readable checkpoint ({}); it was damaged or replaced: run without --resume to start again"
#: Checkpoint locks this process holds: real path of the directory -> file descriptor.
_HELD: dict[str, int] = {}


def partial_directory(output: str | Path) -> Path:
    """Where the checkpoints of a sweep writing ``output`` live."""
    output = Path(output)
    return output.with_name(output.name + ".partial")


def sweep_key(model: Any, plan: Any) -> str:
    """A hash of everything a sweep's result depends on; ``model`` may be a list of models
    (a study's combinations, integrated together)."""
    models = list(model) if isinstance(model, (list, tuple)) else [model]
    h = hashlib.sha256()
    arrays = [plan.velocities, plan.damper_coefficients]
    for mo in models:
        arrays += [mo.mass, mo.stiffness, mo.stiffness_velocity]
    for array in arrays:
        data = np.ascontiguousarray(array, dtype=float)
        h.update(repr(data.shape).encode())  # so that [1, 2] + [3] differs from [1] + [2, 3]
        h.update(data.tobytes())
    initial = plan.initial_state
    settings = {
        "version": __version__,
        "states": list(models[0].states),
        "elements": [[mo.describe(), mo.phase_state] for mo in models],
        "methods": list(plan.methods),
        "time_domain": plan.time_domain.as_dict(),
        "initial_state": initial if isinstance(initial, str) else [float(x) for x in initial],
        "damper_scaling": plan.damper_scaling,
        "batch_points": plan.batch_points,
    }
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()


class Checkpoint:
    """Finished batches of one sweep in a directory.

    Parameters
    ----------
    directory : Path
    key : str
        From :func:`sweep_key`.
    resume : bool
        Reuse the batches of an earlier run with the same key; without it, an existing
        directory is cleared.
    columns, statuses : int and tuple of str, optional
        The states of a batch's amplitudes and the statuses it may hold: a batch saved with
        others is damaged.

    Raises
    ------
    ConfigError
        ``resume`` with a directory made by a run with another key (changed config or
        settings): it refuses, and says what to do.
    """

    def __init__(
        self, directory: str | Path, key: str, resume: bool = False, columns: int | None = None,
        statuses: tuple[str, ...] | None = None,
    ) -> None:  # fmt: skip
        self.directory = Path(directory)
        self.key = key
        self.columns, self.statuses = columns, statuses
        self.resumed = 0
        self._lock: int | None = None
        key_file = self.directory / "key"
        _check_ours(self.directory)
        if self.directory.exists():
            self._take_lock()
        if self.directory.exists() and resume:
            if not os.path.lexists(key_file):
                raise ConfigError(
                    f"{self.directory}: this checkpoint directory has no key (its run stopped "
                    "while creating it); run without --resume to start again"
                )
            if _read_key(key_file) != key:
                raise ConfigError(
                    f"{self.directory}: these checkpoints were made with another config or other "
                    "settings, so they cannot be resumed; run without --resume to start again "
                    "(the directory is then replaced)"
                )
            for path in sorted(self.directory.glob("batch_*.npz")):
                self._verified(path)  # every batch readable and of this run, before any is used
            self.resumed = self.count()
            return
        if self.directory.exists():
            self._release_lock()
            shutil.rmtree(self.directory)
        self.directory.mkdir(parents=True)
        (self.directory / MARKER).write_text(
            "made by shimmy sweep; removed when the table is written\n"
        )
        self._take_lock()
        self._write(key_file, lambda fh: fh.write(key.encode()))

    def _take_lock(self) -> None:
        """Hold the directory's lock, or refuse: another live sweep writes this output. The
        lock guards against other processes; within one process it is handed on."""
        import fcntl

        where = os.path.realpath(self.directory)
        if where in _HELD:
            self._lock = _HELD[where]
            return
        lock = self.directory / "lock"
        if os.path.lexists(lock) and not _is_regular(lock):
            raise ConfigError(  # a link would create or lock a file elsewhere
                f"{shown_path(lock)}: not a regular file (the checkpoints' lock); remove "
                f"{shown_path(self.directory)} or give another -o"
            )
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise ConfigError(
                f"{self.directory}: another sweep is writing this output right now; wait for it "
                "to finish, or give another -o"
            ) from None
        self._lock = _HELD[where] = fd

    def _release_lock(self) -> None:
        if self._lock is not None:
            for where, fd in list(_HELD.items()):
                if fd == self._lock:
                    del _HELD[where]
            with contextlib.suppress(OSError):
                os.close(self._lock)
            self._lock = None

    def load(self, index: int, points: np.ndarray) -> tuple[np.ndarray, ...] | None:
        """The saved arrays of batch ``index``, or None; ``points`` (its (V, C_d) rows) must
        match what was saved with it."""
        path = self.directory / f"batch_{index:06d}.npz"
        if not os.path.lexists(path):
            return None
        data = self._verified(path)
        if not np.array_equal(data["points"], points, equal_nan=True):
            raise ConfigError(
                f"{shown_path(path)}: this batch was computed for other grid points; run without "
                "--resume to start again"
            )
        out = tuple(data[f] for f in _FIELDS)
        if any(a.shape[0] != points.shape[0] for a in out):
            raise ConfigError(f"{shown_path(path)}: {_DAMAGED.format('arrays of the wrong shape')}")
        return out[0], out[1], out[2].astype(object), out[3], out[4]

    def _verified(self, path: Path) -> dict[str, np.ndarray]:
        """The arrays of a saved batch of this run; a damaged one, or one of another run, is
        a ConfigError naming the file."""
        _regular(path)  # a FIFO would block the read
        try:
            loaded = np.load(path, allow_pickle=False)
            if not isinstance(loaded, np.lib.npyio.NpzFile):
                raise ValueError("not an archive of arrays")
            with loaded as data:
                if "key" not in data or str(data["key"]) != self.key:
                    raise ConfigError(
                        f"{shown_path(path)}: this batch belongs to another run (another config or "
                        "settings); run without --resume to start again"
                    )
                arrays = {f: data[f] for f in (*_FIELDS, "points")}
        except ConfigError:
            raise
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise ConfigError(
                f"{shown_path(path)}: {_DAMAGED.format(type(exc).__name__)}"
            ) from None
        problem = self._content_problem(arrays)
        if problem:
            raise ConfigError(f"{shown_path(path)}: {_DAMAGED.format(problem)}")
        return arrays

    def _content_problem(self, arrays: dict[str, np.ndarray]) -> str | None:
        """What is wrong with a batch's arrays, if anything: their dimensions and types,
        the amplitudes' states and the statuses, where the run gave them."""
        out = [arrays[f] for f in _FIELDS]
        rows = out[0].shape[0] if out[0].ndim == 2 else -1
        if any(a.ndim != 1 or a.shape[0] != rows for a in out[1:]) or (
            self.columns is not None and out[0].shape[1] != self.columns
        ):
            return "arrays of the wrong shape"
        if any(out[k].dtype.kind != "f" for k in (0, 1, 3, 4)) or out[2].dtype.kind != "U":
            return "arrays of the wrong type"
        if self.statuses is not None and not np.isin(out[2], self.statuses).all():
            return "an unknown status"
        return None

    def save(self, index: int, points: np.ndarray, arrays: tuple[np.ndarray, ...]) -> None:
        """Save batch ``index`` (computed at ``points``) atomically."""
        packed = dict(zip(_FIELDS, arrays, strict=True))
        packed["status"] = np.asarray(packed["status"]).astype(str)
        packed["points"] = points
        packed["key"] = np.array(self.key)
        self._write(self.directory / f"batch_{index:06d}.npz", lambda fh: np.savez(fh, **packed))

    def count(self) -> int:
        """Batches saved so far."""
        return len(list(self.directory.glob("batch_*.npz")))

    def remove(self) -> None:
        """Remove the directory (the table is written) and let go of its lock."""
        if (self.directory / MARKER).exists():
            shutil.rmtree(self.directory, ignore_errors=True)
        self._release_lock()

    @staticmethod
    def _write(path: Path, write: Any) -> None:
        """Atomically: ``write(file)`` into a temporary file, then rename it to ``path``."""
        with atomic_path(path, "checkpoint") as tmp, open(tmp, "wb") as fh:
            write(fh)


def _is_regular(path: Path) -> bool:
    """Whether ``path`` itself is a regular file (not a link, a FIFO or a folder)."""
    return stat.S_ISREG(os.lstat(path).st_mode)


def _regular(path: Path) -> None:
    """Refuse a checkpoint file that is not a regular file."""
    if not _is_regular(path):
        raise ConfigError(f"{shown_path(path)}: {_DAMAGED.format('not a regular file')}")


def _read_key(path: Path) -> str:
    """The key a checkpoint directory was made with."""
    _regular(path)
    with open(path, "rb") as fh:
        head = fh.read(1000)  # a key is 64 characters: a huge file is not read whole
    try:
        return head.decode("ascii").strip()
    except UnicodeDecodeError:
        raise ConfigError(f"{shown_path(path)}: {_DAMAGED.format('not a key')}") from None


def _check_ours(directory: Path) -> None:
    """Refuse a checkpoint path that is not shimmy's: a file, a symlink, or a directory with
    content and no marker."""
    if directory.is_symlink() or (directory.exists() and not directory.is_dir()):
        raise ConfigError(
            f"{directory}: exists and is not a checkpoint directory (a file or a link); shimmy "
            "keeps its checkpoints there: move it away or give another -o"
        )
    if directory.is_dir() and not (directory / MARKER).exists() and any(directory.iterdir()):
        raise ConfigError(
            f"{directory}: exists and was not made by shimmy (no {MARKER} marker); shimmy keeps "
            "its checkpoints there and will not touch it: move it away or give another -o"
        )
