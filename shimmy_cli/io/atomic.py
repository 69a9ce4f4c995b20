"""Atomic file output: write a temporary file beside the destination, then rename it over.

Every file shimmy writes (tables, checkpoints, figures, starter configs) goes through
:func:`atomic_path`, so a reader never sees a half-written file and an interrupted run leaves
the previous file (or none) in place. Ctrl-C and SIGTERM that arrive while a file is being
written are held until it is complete (or removed), then take effect as usual.
"""

from __future__ import annotations

import contextlib
import os
import signal
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

from shimmy_cli.errors import ConfigError, ShimmyError
from shimmy_cli.io.messages import shown_path

__all__ = ["atomic_path", "is_special", "signals_deferred"]

_DEFERRED = tuple(s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None)) if s is not None)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the duration of the block, then deliver them.

    Python runs signal handlers in the main thread between bytecodes, so a KeyboardInterrupt
    could otherwise land inside a library's half-finished write; outside the main thread
    (where handlers cannot be changed) the block runs unguarded.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    # a handler installed outside Python reads as None and could not be put back: leave it
    previous = {s: h for s in _DEFERRED if (h := signal.getsignal(s)) is not None}
    for s in previous:
        signal.signal(s, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for signum in dict.fromkeys(caught):
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)


@contextlib.contextmanager
def atomic_path(path: str | Path, what: str = "file", mode: int | None = None) -> Iterator[Path]:
    """A temporary path to write ``path``'s content to; renamed over ``path`` on success.

    Parameters
    ----------
    path : str or Path
        The destination; its directory must exist.
    what : str
        What the file is, for the error message (``"table"``, ``"figure"``).
    mode : int, optional
        File mode; default: the replaced file's, or for a new file 0o666 less the umask, as
        ``open`` would give.

    Raises
    ------
    ConfigError
        ``path`` is a device, FIFO, socket or directory, which a rename would replace.
    ShimmyError
        The file could not be written (full disk, permissions, ...); nothing is left behind.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "out.txt"
    >>> with atomic_path(target, "note") as tmp:
    ...     _ = tmp.write_text("hello")
    >>> target.read_text()
    'hello'
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if is_special(path):  # a rename over /dev/null or a FIFO would put a file in its place
        raise ConfigError(
            f"{shown_path(path)}: not a regular file (a device, FIFO, socket or directory), "
            f"which the {what} would replace; give a file name"
        )
    with signals_deferred():
        try:
            fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
        except OSError as exc:
            raise ShimmyError(
                f"{shown_path(path)}: could not write the {what} ({exc.strerror or exc})"
            ) from None
        os.close(fd)
        tmp = Path(name)
        try:
            if mode is None and path.is_file():  # an overwrite keeps the file's permissions
                mode = stat.S_IMODE(path.stat().st_mode)
            if mode is None:
                umask = os.umask(0)
                os.umask(umask)
                mode = 0o666 & ~umask
            yield tmp  # written at mkstemp's 0600: a kept 0444 would refuse the writer
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            os.chmod(tmp, mode)
            os.replace(tmp, path)
            _fsync_directory(parent)
        except OSError as exc:
            raise ShimmyError(
                f"{shown_path(path)}: could not write the {what} ({exc.strerror or exc})"
            ) from None
        finally:
            if tmp.exists():
                tmp.unlink()


def is_special(path: str | Path) -> bool:
    """Whether something other than a regular file is at ``path`` (links followed): a
    device, FIFO, socket or directory, which a rename into place would replace."""
    try:
        return not stat.S_ISREG(os.stat(path).st_mode)
    except OSError:  # nothing there (or a dangling link): the rename makes the file
        return False


def _fsync_directory(directory: Path) -> None:
    """Make the rename itself durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
