"""shimmy's Python API: what the ``shimmy`` commands do, as functions.

Load a config, build its model, find its critical speeds, run its sweep (or parameter study)
or its stability chart to a pandas DataFrame, write and read tables, draw them:

>>> import shimmy_cli as shimmy
>>> report = shimmy.critical_speeds("configs/nose_gear.toml")       # doctest: +SKIP
>>> [round(c["V0"], 2) for c in report["crossings"]], report["units"]["velocity"]  # doctest: +SKIP
([196.26, 5948.28], 'in/s')
>>> table = shimmy.sweep("configs/nose_gear.toml", methods=["perturbation"])  # doctest: +SKIP
>>> shimmy.plot(table, "amplitude.png", degrees=True)               # doctest: +SKIP

Every function is importable from :mod:`shimmy_cli` itself (``shimmy_cli.sweep``), which
imports this module only when one of them is first used, so ``import shimmy_cli`` stays
cheap. These names are the stable surface; the submodules (``shimmy_cli.solvers``,
``shimmy_cli.studies``...) may change between releases.

Units are the config's: shimmy never converts the model. Velocities are in model units
(length per second: in/s for ``[units] length = "in"``), time in s, angular frequencies in
rad/s, frequencies in Hz, amplitudes (half of peak-to-peak) in each state's unit;
:func:`units` says which, from the config's ``[units]``.

Like the rest of the library these functions never print or exit: a bad input raises
:class:`~shimmy_cli.errors.ConfigError`, a failure at run time
:class:`~shimmy_cli.errors.ShimmyError`.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

    from shimmy_cli.io.config import ShimmyConfig
    from shimmy_cli.io.units import ModelUnits
    from shimmy_cli.models.system import ShimmyModel
    from shimmy_cli.studies.sweep import SweepPlan

__all__ = [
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

#: Where a DataFrame of this module keeps its provenance (the metadata tables are written with).
METADATA_ATTR = "shimmy"


def load_config(path: str | Path) -> ShimmyConfig:
    """Read and validate a config file (TOML or YAML).

    Parameters
    ----------
    path : str or Path
        A ``.toml``, ``.yaml`` or ``.yml`` file.

    Returns
    -------
    ShimmyConfig
        The validated config (a frozen :class:`~shimmy_cli.io.schema.Record`;
        ``config.model_dump()`` gives it as a dict).

    Raises
    ------
    ConfigError
        A missing or unreadable file, a syntax error, or an invalid key or value; the
        message names the file, the key and what is expected.
    """
    from shimmy_cli.io.config import load_config as _load

    return _load(_path(path, "path", "a config file path"))


def build_model(config: str | Path | ShimmyConfig) -> ShimmyModel:
    """The model of a config: the matrices M, K0, K1 of Eq. (2)-(3) and its elements.

    Parameters
    ----------
    config : str, Path or ShimmyConfig
        A config file or a validated config.

    Returns
    -------
    ShimmyModel
        ``model.states`` names the states; ``model.mass``, ``model.stiffness`` and
        ``model.stiffness_velocity`` are M, K0 and K1 (model units).

    Raises
    ------
    ConfigError
        The config is invalid, or its model does not build (a singular mass matrix, say).
    """
    return _resolve(config)[1]


def load_model(path: str | Path) -> tuple[ShimmyConfig, ShimmyModel]:
    """Read a config file and build its model: ``(config, model)``.

    Raises
    ------
    ConfigError
        As :func:`load_config` and :func:`build_model`.
    """
    cfg, model, _ = _resolve(path)
    return cfg, model


def units(config: str | Path | ShimmyConfig) -> ModelUnits:
    """What a config's ``[units]`` say of its quantities (all None without ``[units]``).

    Returns
    -------
    shimmy_cli.io.units.ModelUnits
        ``velocity`` (e.g. ``"in/s"``), ``states`` (state -> unit), ``damper_coefficient``.
    """
    from shimmy_cli.io.config import ShimmyConfig
    from shimmy_cli.io.units import model_units

    if isinstance(config, ShimmyConfig):
        return model_units(config)
    return model_units(load_config(_path(config, "config", _CONFIG_EXPECTED)))


def critical_speeds(
    config: str | Path | ShimmyConfig,
    *,
    verify: bool = False,
    velocity_range: tuple[float, float] | None = None,
    grid_points: int | None = None,
) -> dict[str, Any]:
    """Every speed in the range where the gear loses or regains stability, with its data.

    The same report as ``shimmy critical-speed --json``.

    Parameters
    ----------
    config : str, Path or ShimmyConfig
        A config file or a validated config.
    verify : bool
        Check each Hopf crossing's criticality by shooting 0.5 % from V0 on the cycle's side
        (adds ``verification`` to each crossing).
    velocity_range : (float, float), optional
        ``(low, high)``, model velocity units; default the config's
        ``[critical_speed] velocity_range``.
    grid_points : int, optional
        Velocities sampled to bracket crossings; default the config's.

    Returns
    -------
    dict
        JSON-ready: ``crossings`` (each with ``V0`` in model velocity units, ``omega0`` in
        rad/s, ``frequency_hz``, ``kind``, ``direction``, ``criticality``, the
        multiple-scales coefficients and ``amplitude_slope`` in each state's unit per
        velocity unit), ``rest`` (:func:`rest_stability`), ``velocity_range``, ``states``,
        ``damper_coefficient`` and ``units`` (:func:`units` as a dict; None without
        ``[units]``).

    Raises
    ------
    ConfigError
        An invalid config or range.
    """
    from shimmy_cli.errors import ConfigError

    cfg, model, _ = _resolve(config)
    settings = cfg.critical_speed
    if velocity_range is not None and (
        isinstance(velocity_range, str | bytes) or not hasattr(velocity_range, "__len__")
    ):
        raise ConfigError(
            f"velocity_range: expected (low, high), got {type(velocity_range).__name__}"
        )
    vrange = tuple(velocity_range if velocity_range is not None else settings.velocity_range)
    points = grid_points if grid_points is not None else settings.grid_points
    if velocity_range is not None or grid_points is not None:
        from shimmy_cli.io.config import CriticalSpeedSettings

        _validated(
            CriticalSpeedSettings,
            velocity_range=list(vrange),
            grid_points=points,
            key="critical_speed",
        )
    _flag(verify, "verify")
    return critical_speed_report(cfg, model, _name(config), vrange, points, verify)


def critical_speed_report(
    cfg: ShimmyConfig,
    model: ShimmyModel,
    source: str,
    velocity_range: tuple[float, float],
    grid_points: int,
    verify: bool = False,
) -> dict[str, Any]:
    """The report of :func:`critical_speeds` for a config and model at hand (the CLI's)."""
    from shimmy_cli.io.units import model_units
    from shimmy_cli.studies.critical_speed import critical_speed_report as report_of

    report = report_of(model, velocity_range, grid_points, verify)
    return {
        "config": source,
        "name": cfg.name,
        "model": cfg.model.kind,
        **report,
        "rest": rest_stability(model, velocity_range, report["crossings"], grid_points),
        "units": model_units(cfg).as_dict(),
    }


def rest_stability(
    model: ShimmyModel,
    velocity_range: tuple[float, float],
    crossings: list[dict[str, Any]] | None = None,
    grid_points: int = 2001,
) -> list[dict[str, Any]]:
    """Whether the rest state is stable between the crossings of the stability boundary.

    Parameters
    ----------
    model : ShimmyModel
    velocity_range : (float, float)
        ``(low, high)``, model velocity units.
    crossings : list of dict, optional
        The crossings in the range (``critical_speeds(...)["crossings"]``, each with
        ``V0``); found here when not given.
    grid_points : int
        Velocities sampled to find the crossings and the modes that stay neutral.

    Returns
    -------
    list of dict
        One interval per stretch between crossings, in increasing V: ``{"from": V_a,
        "to": V_b, "stability": s}`` (model velocity units), where ``s`` is ``"stable"``
        (every eigenvalue of the linearization at rest has a negative real part, modes
        neutral over the whole range left out), ``"unstable"``, or ``"neutral"`` (the
        largest real part is 0 to rounding). Without crossings: one interval, the range.
        The linearization says nothing of large disturbances: a subcritical gear stable at
        rest may still shimmy after a large one.
    """
    import numpy as np

    from shimmy_cli.errors import ConfigError
    from shimmy_cli.models.system import ShimmyModel
    from shimmy_cli.solvers.linear import (
        critical_speeds as _crossings,
    )
    from shimmy_cli.solvers.linear import neutral_mode_count, stability_margin

    if not isinstance(model, ShimmyModel):
        raise ConfigError(
            f"model: expected a ShimmyModel (from load_model or build_model), got "
            f"{type(model).__name__}"
        )
    try:
        lo, hi = (float(v) for v in velocity_range)
    except (TypeError, ValueError):
        lo = hi = math.nan
    if not (0.0 <= lo < hi < math.inf):
        raise ConfigError(
            f"velocity_range: expected (low, high) with 0 <= low < high, finite, got "
            f"{velocity_range!r}"
        )
    if crossings is None:
        found = [c.V0 for c in _crossings(model, (lo, hi), grid_points)]
    else:
        found = [float(c["V0"]) for c in crossings]
    edges = [lo, *sorted(v for v in found if lo < v < hi), hi]
    middles = np.array([0.5 * (a + b) for a, b in itertools.pairwise(edges)])
    neutral = neutral_mode_count(model, np.linspace(lo, hi, max(int(grid_points), 2)))
    margin = np.atleast_1d(stability_margin(model, middles, neutral))
    scale = np.max(np.abs(np.linalg.eigvals(model.state_matrix(middles))), axis=-1)
    out = []
    for (a, b), m, s in zip(itertools.pairwise(edges), margin, scale, strict=True):
        # relative to the spectrum: a gear in slow units has tiny eigenvalues, not 0 ones
        neutral_here = abs(m) <= 1e-12 * float(s)
        verdict = "neutral" if neutral_here else ("unstable" if m > 0 else "stable")
        out.append({"from": float(a), "to": float(b), "stability": verdict})
    return out


def sweep(
    config: str | Path | ShimmyConfig,
    *,
    methods: list[str] | None = None,
    workers: int = 1,
) -> pd.DataFrame:
    """Run a config's sweep (or its parameter study) with every method: the sweep table.

    The same table as ``shimmy sweep`` writes: one row per grid point (V, C_d, and the
    study's parameters), method and cycle branch; see README, "The sweep table".

    Parameters
    ----------
    config : str, Path or ShimmyConfig
        A config with a ``[sweep]`` table (with ``[sweep.parameters]`` or
        ``[sweep.samples]``: a parameter study, one column per parameter).
    methods : list of str, optional
        Any of ``perturbation``, ``harmonic_balance``, ``time_domain``, ``shooting``;
        default the config's.
    workers : int
        Processes for the time domain (1: in-process).

    Returns
    -------
    pandas.DataFrame
        ``V`` (model velocity units), ``Cd``, ``method``, ``branch``, ``amp_<state>`` (each
        state's unit), ``omega`` (rad/s), ``frequency_hz``, ``stability``, ``status``, ...
        Its ``attrs["shimmy"]`` is the metadata a written table carries (the config,
        versions, settings, folds, units), which :func:`write_table` and :func:`plot` use.

    Raises
    ------
    ConfigError
        An invalid config, no ``[sweep]`` table, an unknown method, or a grid too large for
        memory.
    ShimmyError
        A worker process failed.
    """
    from shimmy_cli.errors import ConfigError
    from shimmy_cli.io.config import check_methods
    from shimmy_cli.studies.parameters import models_for, parameter_sets
    from shimmy_cli.studies.sweep import plan_sweep, run_study
    from shimmy_cli.studies.sweep import run_sweep as _run

    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ConfigError(f"workers: expected a whole number >= 1, got {workers!r}")
    cfg, model, source = _resolve(config)
    if isinstance(methods, str):  # a string would be read letter by letter
        raise ConfigError(f"methods: expected a list of method names, e.g. [{methods!r}], got str")
    if methods is not None and not hasattr(methods, "__iter__"):
        raise ConfigError(f"methods: expected a list of method names, got {type(methods).__name__}")
    chosen = check_methods(list(methods), "methods") if methods is not None else None
    sets = parameter_sets(cfg, source)
    models = models_for(cfg, sets, source) if sets is not None else [model]
    plan = plan_sweep(cfg, models[0], chosen, source=source)
    if sets is None:
        frame = _run(model, plan, workers)
    else:
        frame = run_study(
            cfg, models, sets.names, sets.values, workers, chosen, source,
            scheduler=plan.scheduler,
        )  # fmt: skip
    frame.attrs[METADATA_ATTR] = sweep_metadata(cfg, models[0], plan, frame, _name(config), workers)
    return frame


def sweep_metadata(
    cfg: ShimmyConfig,
    model: ShimmyModel,
    plan: SweepPlan,
    frame: pd.DataFrame,
    source: str,
    workers: int,
) -> dict[str, Any]:
    """The provenance of a sweep table (Parquet metadata, CSV sidecar), JSON-ready."""
    from dataclasses import asdict

    import numpy
    import scipy

    from shimmy_cli.version import __version__

    initial = plan.initial_state
    return {
        "shimmy_version": __version__,
        "numpy_version": numpy.__version__,
        "scipy_version": scipy.__version__,
        "config_file": source,
        "config": cfg.model_dump(mode="json"),
        "methods": list(plan.methods),
        "time_domain": {
            **plan.time_domain.as_dict(),
            "initial_state": initial
            if isinstance(initial, str)
            else dict(zip(model.states, map(float, initial), strict=True)),
            "damper_scaling": plan.damper_scaling,
        },
        "shooting": asdict(plan.shooting),
        "folds": frame.attrs.get("folds", []),
        "units": table_units(cfg, frame.columns),
        "workers": workers,
    }


def table_units(cfg: ShimmyConfig, columns: Any) -> dict[str, Any] | None:
    """The ``units`` of a table's metadata: the config's units and each column's, or None."""
    from shimmy_cli.io.units import model_units

    described = model_units(cfg)
    as_dict = described.as_dict()
    if as_dict is None:
        return None
    return {**as_dict, "columns": described.columns(map(str, columns))}


def stability_chart(config: str | Path | ShimmyConfig) -> pd.DataFrame:
    """The critical speeds of every parameter combination of a study: a stability chart.

    The same chart as ``shimmy critical-speed -o chart.parquet`` on a config with
    ``[sweep.parameters]`` or ``[sweep.samples]``.

    Returns
    -------
    pandas.DataFrame
        The parameter columns, then ``crossing`` (0, 1, ... by V0 within a combination),
        ``V0`` (model velocity units; empty with ``kind = "none"`` where a combination has
        no crossing), ``omega0`` (rad/s), ``frequency_hz``, ``kind``, ``direction``,
        ``criticality``, ``cycle_side``; ``attrs["shimmy"]`` holds its metadata.

    Raises
    ------
    ConfigError
        An invalid config, or one without ``[sweep.parameters]`` or ``[sweep.samples]``.
    """
    from shimmy_cli.errors import ConfigError
    from shimmy_cli.studies.critical_speed import stability_chart as chart_of
    from shimmy_cli.studies.parameters import models_for, parameter_sets

    cfg, _, source = _resolve(config)
    sets = parameter_sets(cfg, source, sweep_table=False)
    if sets is None:
        raise ConfigError(
            f"{source}: a stability chart needs [sweep.parameters] or [sweep.samples]; "
            "use critical_speeds for one gear"
        )
    settings = cfg.critical_speed
    models = models_for(cfg, sets, source)
    chart = chart_of(
        models, sets.names, sets.values, tuple(settings.velocity_range), settings.grid_points
    )
    chart.attrs[METADATA_ATTR] = chart_metadata(cfg, sets, chart.columns)
    return chart


def chart_metadata(cfg: ShimmyConfig, sets: Any, columns: Any) -> dict[str, Any]:
    """The provenance of a stability chart of the study ``sets`` (Parquet metadata, CSV
    sidecar), JSON-ready."""
    from shimmy_cli.version import __version__

    return {
        "shimmy_version": __version__,
        "config": cfg.model_dump(mode="json"),
        "parameters": list(sets.names),
        "sampled": sets.sampled,
        "units": table_units(cfg, columns),
    }


def write_table(
    frame: pd.DataFrame, path: str | Path, metadata: dict[str, Any] | None = None
) -> Path:
    """Write a table of this module (or any DataFrame) atomically, with its metadata.

    Parameters
    ----------
    frame : pandas.DataFrame
        A sweep table or stability chart (its ``attrs["shimmy"]`` is the metadata).
    path : str or Path
        ``.parquet`` or ``.csv`` (a CSV gets its metadata in the sidecar
        ``<path>.json``); the directory must exist.
    metadata : dict, optional
        Default: ``frame.attrs["shimmy"]``, else none.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ConfigError
        A bad suffix or destination.
    ShimmyError
        The table could not be written.
    """
    import pandas as pd

    from shimmy_cli.errors import ConfigError
    from shimmy_cli.io.table import resolve_output
    from shimmy_cli.io.table import write_table as _write

    if not isinstance(frame, pd.DataFrame):
        raise ConfigError(f"frame: expected a pandas DataFrame, got {type(frame).__name__}")
    if metadata is not None and not isinstance(metadata, dict):
        raise ConfigError(f"metadata: expected a dict (or None), got {type(metadata).__name__}")
    target, fmt = resolve_output(_path(path, "path", "a .parquet or .csv path"))
    meta = metadata if metadata is not None else frame.attrs.get(METADATA_ATTR, {})
    return _write(frame, target, fmt, meta)


def read_table(path: str | Path) -> pd.DataFrame:
    """Read a table shimmy wrote (Parquet or CSV), its metadata in ``attrs["shimmy"]``.

    Raises
    ------
    ConfigError
        No such file, an unknown suffix, an unreadable table, or a CSV sidecar that does
        not match its table.
    """
    import pandas as pd

    from shimmy_cli.errors import ConfigError
    from shimmy_cli.io.messages import shown_path
    from shimmy_cli.io.table import read_metadata

    path = Path(_path(path, "path", "the path of a table shimmy wrote"))
    if not path.is_file():
        raise ConfigError(f"{shown_path(path)}: table not found")
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise ConfigError(f"{shown_path(path)}: expected a .parquet or .csv table from shimmy")
    try:
        frame = pd.read_parquet(path) if suffix == ".parquet" else pd.read_csv(path)
        metadata = read_metadata(path)
    except ConfigError:
        raise
    except Exception as exc:
        raise ConfigError(
            f"{shown_path(path)}: cannot read the table ({type(exc).__name__}: {exc})"
        ) from None
    frame.attrs[METADATA_ATTR] = metadata
    return frame


def plot(
    table: pd.DataFrame | str | Path,
    path: str | Path,
    *,
    state: str | None = None,
    methods: list[str] | None = None,
    degrees: bool = False,
    x: str | None = None,
    y: str | None = None,
    crossings: str | list[int] | None = None,
) -> Path:
    """Draw a table as ``shimmy plot`` does and write the figure (needs the ``plot`` extra).

    A sweep table: the amplitude of ``state`` against V for every method and C_d
    (:func:`shimmy_cli.plotting.plot_amplitudes`). A stability chart: V0 against a
    parameter, or the first shimmy speed over two (:func:`shimmy_cli.plotting.plot_chart`).
    A diagram of ``shimmy continue``: :func:`shimmy_cli.plotting.plot_diagram`.

    Parameters
    ----------
    table : pandas.DataFrame, str or Path
        A table of :func:`sweep` or :func:`stability_chart` (its ``attrs["shimmy"]``
        metadata gives the output state, the V0 lines, the title and the units), or the
        path of a table shimmy wrote.
    path : str or Path
        ``.png``, ``.svg`` or ``.pdf``; written atomically.
    state, methods, degrees
        Sweep tables: the state (default: the output state), the methods (default: all)
        and whether to show angles in degrees.
    x, y, crossings
        Stability charts: the parameter(s) on the axes, and which crossings to draw
        against one parameter (``"first"``, the default, ``"all"`` or indices).

    An option the table's picture does not take (``x`` for a sweep table) is refused.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ConfigError
        A bad table, option or destination; matplotlib not installed.
    ShimmyError
        The figure could not be written.
    """
    import pandas as pd

    import shimmy_cli.plotting as plotting
    from shimmy_cli.errors import ConfigError

    plotting.require_matplotlib("plot")
    path = _path(path, "path", "a .png, .svg or .pdf path")
    _flag(degrees, "degrees")
    if not isinstance(table, pd.DataFrame):
        table = read_table(_path(table, "table", "a DataFrame or the path of a table shimmy wrote"))
    frame = table
    metadata = frame.attrs.get(METADATA_ATTR) or None
    if not isinstance(metadata, dict | None):
        raise ConfigError("table.attrs['shimmy']: expected the table's metadata (a dict)")
    picture = plotting.picture_of(frame, metadata)
    given = {"state": state, "methods": methods, "degrees": degrees or None, "x": x, "y": y,
             "crossings": crossings}  # fmt: skip
    unused = plotting.unused_options(picture, given)
    if unused:
        raise ConfigError(f"plot: {unused}")
    if picture == "a stability chart":
        velocity = (metadata.get("units") or {}).get("velocity")
        return plotting.plot_chart(
            frame, path, parameters=list(metadata["parameters"]), x=x, y=y,
            sampled=bool(metadata.get("sampled")), velocity_unit=velocity,
            crossings="first" if crossings is None else crossings,
        )  # fmt: skip
    if picture == "a bifurcation diagram":
        return plotting.plot_diagram(frame, path, metadata=metadata, state=state)
    return plotting.plot_amplitudes(
        frame, path, metadata=metadata, state=state, methods=methods, degrees=degrees
    )


# --------------------------------------------------------------------------- helpers


def _name(config: str | Path | ShimmyConfig) -> str:
    """The config's name as reports and tables' metadata keep it: the path as given."""
    return str(config) if isinstance(config, str | Path) else "<config>"


def _resolve(config: str | Path | ShimmyConfig) -> tuple[ShimmyConfig, ShimmyModel, str]:
    """``(config, model, source)`` from a path or a validated config; ``source`` names it in
    messages, on one line."""
    from shimmy_cli.errors import ConfigError
    from shimmy_cli.io.config import ShimmyConfig
    from shimmy_cli.io.messages import shown_path
    from shimmy_cli.models.build import check_builds

    if isinstance(config, str | Path):
        cfg, source = load_config(config), shown_path(config)  # for messages: one line
    elif isinstance(config, ShimmyConfig):
        cfg, source = config, "<config>"
    else:
        raise ConfigError(f"config: expected {_CONFIG_EXPECTED}, got {type(config).__name__}")
    return cfg, check_builds(cfg, source), source


_CONFIG_EXPECTED = "a config file path or a ShimmyConfig (load_config)"


def _flag(value: Any, key: str) -> None:
    """A ConfigError naming ``key`` unless ``value`` is True or False ('no' would be true)."""
    from shimmy_cli.errors import ConfigError

    if not isinstance(value, bool):
        raise ConfigError(f"{key}: expected True or False, got {value!r}")


def _path(value: Any, key: str, expected: str) -> str | Path:
    """``value`` if it is a path (str or os.PathLike of str), else a ConfigError naming ``key``."""
    import os

    from shimmy_cli.errors import ConfigError

    if isinstance(value, str | Path) or (
        isinstance(value, os.PathLike) and isinstance(os.fspath(value), str)
    ):
        return value
    raise ConfigError(f"{key}: expected {expected}, got {type(value).__name__}")


def _validated(cls: type, key: str, **values: Any) -> Any:
    """``cls(**values)``, a config record, its first error as one ConfigError naming ``key``."""
    from shimmy_cli.errors import ConfigError
    from shimmy_cli.io.schema import ValidationError

    try:
        return cls.model_validate(values)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join([key, *map(str, first.get("loc", ()))])
        raise ConfigError(f"{where}: {first.get('msg', 'invalid value')}") from None
