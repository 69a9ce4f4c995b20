"""Run the command line in-process with its output captured, for the tests.

``CliRunner().invoke(main, ["sweep", "gear.toml"])`` calls :func:`shimmy_cli.cli.main` with
stdout and stderr replaced, ``env`` set for the call, and returns the exit code, both streams,
the two interleaved as written (``output``) and any exception that escaped.
"""

from __future__ import annotations

import io
import os
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any


@dataclass
class Result:
    exit_code: int
    stdout: str
    stderr: str
    output: str
    exception: BaseException | None


class _Stream(io.StringIO):
    """One of stdout and stderr; every write also goes to the interleaved ``output``."""

    def __init__(self, both: io.StringIO) -> None:
        super().__init__()
        self.both = both

    def write(self, text: str) -> int:
        self.both.write(text)
        return super().write(text)

    def isatty(self) -> bool:
        return False


class CliRunner:
    def invoke(
        self, main: Callable[[list[str]], None], args: Iterable[Any] = (),
        env: Mapping[str, str | None] | None = None,
    ) -> Result:  # fmt: skip
        both = io.StringIO()
        out, err = _Stream(both), _Stream(both)
        saved_env = {k: os.environ.get(k) for k in (env or {})}
        saved_streams = sys.stdout, sys.stderr
        for k, v in (env or {}).items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        sys.stdout, sys.stderr = out, err
        exception: BaseException | None = None
        try:
            main([str(a) for a in args])
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            exception = exc if code != 0 else None
        except Exception as exc:  # an exception that escaped the command: a defect to show
            code, exception = 1, exc
        finally:
            sys.stdout, sys.stderr = saved_streams
            for k, v in saved_env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        return Result(code, out.getvalue(), err.getvalue(), both.getvalue(), exception)
