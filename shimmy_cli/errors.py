"""Exceptions raised by shimmy. The CLI maps them to messages and exit codes."""


class ShimmyError(Exception):
    """Base class of every error shimmy raises on purpose."""

    exit_code = 1


class ConfigError(ShimmyError, ValueError):
    """A configuration file is missing, malformed or holds a bad value (exit code 2)."""

    exit_code = 2


class ModelError(ShimmyError, ValueError):
    """Model matrices are inconsistent or non-physical, e.g. a singular mass matrix (exit code 2).

    ``key`` names the offending model entry (``"mass"``, ``"damper_vector"``...) when known.
    """

    exit_code = 2

    def __init__(self, message: str, key: str | None = None) -> None:
        super().__init__(message)
        self.key = key


class SolverError(ShimmyError, RuntimeError):
    """A solver failed at run time on valid input (exit code 1)."""

    exit_code = 1
