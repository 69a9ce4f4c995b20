"""The environment variables the solvers read, and the values each takes.

``SHIMMY_KERNELS``: ``auto`` (the default: compiled kernels where the work pays for loading
them), ``numba`` or ``numpy``. ``SHIMMY_SHAPED_WINDOWS``: ``1`` (the default) or ``0`` (the
generic time-domain window for every model). Unset or empty is the default; any other value
is refused, since a typo would otherwise silently be the default.
"""

from __future__ import annotations

import os

from shimmy_cli.errors import ConfigError

__all__ = ["CHOICES", "environment_problem", "setting"]

#: Each variable and the values it takes, its default first.
CHOICES = {"SHIMMY_KERNELS": ("auto", "numba", "numpy"), "SHIMMY_SHAPED_WINDOWS": ("1", "0")}


def setting(name: str) -> str:
    """The value of the variable ``name`` (one of :data:`CHOICES`), lower-cased.

    Raises
    ------
    ConfigError
        A value the variable does not take.
    """
    value = os.environ.get(name, "").strip().lower() or CHOICES[name][0]
    if value not in CHOICES[name]:
        raise ConfigError(
            f"{name}={os.environ[name]!r}: expected one of {', '.join(CHOICES[name])}"
        )
    return value


def environment_problem() -> str | None:
    """The message for the first variable with a value it does not take, or None."""
    for name in CHOICES:
        try:
            setting(name)
        except ConfigError as exc:
            return str(exc)
    return None
