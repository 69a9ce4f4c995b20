"""shimmy: landing-gear wheel shimmy by the asymptotic method of Gordon & Merchant.

The public Python API is the functions in ``__all__`` (documented in :mod:`shimmy_cli.api`):
load a config, build its model, find its critical speeds, run a sweep, a parameter study or
a stability chart to a pandas DataFrame, write, read and plot tables.

>>> import shimmy_cli as shimmy
>>> report = shimmy.critical_speeds("configs/nose_gear.toml")      # doctest: +SKIP
>>> [round(c["V0"], 2) for c in report["crossings"]]               # doctest: +SKIP
[196.26, 5948.28]
>>> table = shimmy.sweep("configs/nose_gear.toml", methods=["perturbation"])  # doctest: +SKIP
>>> shimmy.plot(table, "amplitude.png")                             # doctest: +SKIP

They are imported on first use (:mod:`shimmy_cli.api`, and numpy, pandas and scipy with it),
so ``import shimmy_cli`` and ``shimmy --version`` stay fast.
"""

from __future__ import annotations

from shimmy_cli.version import __version__

TYPE_CHECKING = False  # typing's own flag without importing typing: ~5 ms of `shimmy --version`

__all__ = [
    "__version__",
    "build_model",
    "critical_speeds",
    "load_config",
    "load_model",
    "plot",
    "read_table",
    "rest_stability",
    "stability_chart",
    "sweep",
    "units",
    "write_table",
]

if TYPE_CHECKING:  # for type checkers and editors; at run time see __getattr__
    from typing import Any

    from shimmy_cli.api import (
        build_model,
        critical_speeds,
        load_config,
        load_model,
        plot,
        read_table,
        rest_stability,
        stability_chart,
        sweep,
        units,
        write_table,
    )


def __getattr__(name: str) -> Any:
    """The API's functions, imported from :mod:`shimmy_cli.api` when first used."""
    if name in __all__ and name != "__version__":
        from shimmy_cli import api

        value = getattr(api, name)
        globals()[name] = value  # later look-ups skip this function
        return value
    raise AttributeError(f"module 'shimmy_cli' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
