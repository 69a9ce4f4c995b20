"""Figures: amplitude against taxi velocity from a sweep table, and time histories.

:func:`plot_amplitudes` draws the paper's Fig. 4/5 from a table of :func:`~shimmy_cli.studies.sweep.run_sweep`
(one line style per method, one colour per C_d, unstable cycles dashed, the critical speeds
dotted); :func:`plot_history` draws a time history with its phase portrait. Both write PNG,
SVG or PDF (from the suffix) atomically: the figure goes to a temporary file in the
destination directory, which is then renamed over the destination, so a failed call leaves
nothing (or the previous file) at the path.

:func:`amplitude_figure` and :func:`history_figure` build the same figures without writing
them, to inspect or to save elsewhere. :func:`plot_chart` (and :func:`chart_figure`) draws a
stability chart of :func:`~shimmy_cli.studies.critical_speed.stability_chart`: the critical speeds
against one parameter, or the first shimmy speed over two.

matplotlib is imported only inside these functions, and only its object-oriented API with
the Agg canvas is used: no pyplot, so a call neither needs a display nor changes the
caller's pyplot backend or figures. It is an optional dependency (the ``plot`` extra):
without it every function here raises :class:`~shimmy_cli.errors.ConfigError` saying which
extra to install (:func:`require_matplotlib`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shimmy_cli.errors import ConfigError
from shimmy_cli.io.atomic import atomic_path
from shimmy_cli.io.config import METHODS, did_you_mean
from shimmy_cli.io.messages import shown_path
from shimmy_cli.io.table import check_destination
from shimmy_cli.io.units import (
    VELOCITY_UNITS,
    ModelUnits,
    model_units,
    velocity_column,
    velocity_factor,
    with_unit,
)

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from shimmy_cli.io.config import ShimmyConfig

__all__ = [
    "FIGURE_FORMATS",
    "amplitude_figure",
    "chart_figure",
    "history_figure",
    "plot_amplitudes",
    "plot_chart",
    "plot_history",
    "require_matplotlib",
]

#: What to install for figures (the distribution's ``plot`` extra).
PLOT_EXTRA = "pip install 'landing-gear-shimmy[plot]'"

#: Figure formats by (lower-case) suffix.
FIGURE_FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}
#: Columns every amplitude plot needs, besides ``amp_<state>``.
REQUIRED_COLUMNS = ("V", "Cd", "method", "status", "stability")
#: Statuses that are plotted: ``ok`` cycles, and ``no_cycle`` (rest, stable) at amplitude 0.
PLOTTED_STATUSES = ("ok", "no_cycle")
#: Most C_d values named one by one in the legend; more get a colour bar (the legend would
#: not fit the figure).
MAX_LEGEND_DAMPERS = 10
#: Resolution of PNG output, dots per inch.
PNG_DPI = 150

# How each method is drawn: the analytic ones as lines (solid stable, dashed unstable), the
# numerical ones as markers (filled stable, open unstable).
_METHOD_STYLE: dict[str, dict[str, Any]] = {
    "perturbation": {"kind": "line", "linewidth": 1.2, "alpha": 1.0, "zorder": 3},
    "harmonic_balance": {"kind": "line", "linewidth": 3.2, "alpha": 0.35, "zorder": 2},
    "time_domain": {"kind": "marker", "marker": "o", "markersize": 5.5, "edge": None, "zorder": 4},
    "shooting": {"kind": "marker", "marker": "s", "markersize": 4.0, "edge": "white", "zorder": 5},
}
# No timestamps in the files: the same figure gives the same bytes.
_FILE_METADATA: dict[str, dict[str, Any]] = {
    "png": {"Software": "shimmy (matplotlib)"},
    "svg": {"Date": None, "Creator": "shimmy (matplotlib)"},
    "pdf": {"CreationDate": None, "Creator": "shimmy (matplotlib)"},
}
_METHOD_LABEL = {
    "perturbation": "multiple scales (perturbation)",
    "harmonic_balance": "harmonic balance",
    "time_domain": "time domain",
    "shooting": "shooting",
}


#: The pictures a table can ask for, and the options each takes (``shimmy plot``'s flags and
#: :func:`shimmy_cli.api.plot`'s arguments): an option the picture has no use for is refused.
PICTURE_OPTIONS = {
    "a stability chart": ("x", "y", "crossings"),
    "a bifurcation diagram": ("state",),
    "a sweep table": ("state", "methods", "degrees"),
}


def picture_of(frame: pd.DataFrame, metadata: dict[str, Any] | None) -> str:
    """Which of PICTURE_OPTIONS a table draws: a stability chart (its metadata names the
    parameters and it has crossings), a diagram of ``shimmy continue``, or amplitude curves."""
    metadata = metadata or {}
    if metadata.get("parameters") and "crossing" in frame.columns:
        return "a stability chart"
    if metadata.get("table") == "continuation" or "kind" in frame.columns:
        return "a bifurcation diagram"  # a chart has a kind column too: told apart above
    return "a sweep table"


def unused_options(picture: str, given: dict[str, Any], prefix: str = "") -> str | None:
    """The message refusing the options in ``given`` (name -> value, None where not given)
    that ``picture`` does not take, named with ``prefix`` ('--' for flags); None if none."""
    takes = PICTURE_OPTIONS[picture]
    unused = [prefix + k for k, v in given.items() if v is not None and k not in takes]
    if not unused:
        return None
    return (
        f"{' and '.join(unused)} {'does' if len(unused) == 1 else 'do'} not apply to "
        f"{picture}, which takes {', '.join(prefix + k for k in takes)}"
    )


def require_matplotlib(what: str = "a figure") -> None:
    """Check that matplotlib can be imported.

    Parameters
    ----------
    what : str
        What needs it, for the message (``"shimmy plot"``, ``"--plot"``).

    Raises
    ------
    ConfigError
        matplotlib is not installed; the message names the ``plot`` extra to install.
    """
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ConfigError(
            f"{what} needs matplotlib, which is not installed: {PLOT_EXTRA} "
            '(or pip install -e ".[plot]" in a checkout)'
        ) from None


# --------------------------------------------------------------------------- amplitude plot


def plot_amplitudes(
    frame: pd.DataFrame,
    path: str | Path,
    *,
    metadata: dict[str, Any] | None = None,
    state: str | None = None,
    methods: list[str] | None = None,
    degrees: bool = False,
    length_unit: str | None = None,
) -> Path:
    """Plot the cycle amplitude of one state against taxi velocity and write the figure.

    Parameters
    ----------
    frame : pandas.DataFrame
        A sweep table (:func:`shimmy_cli.studies.sweep.run_sweep`, or one read back from Parquet or
        CSV) with at least the columns ``V``, ``Cd``, ``method``, ``status``, ``stability``
        and ``amp_<state>``.
    path : str or Path
        Output file; the format comes from the suffix: ``.png``, ``.svg`` or ``.pdf``. Its
        directory must exist. Written atomically.
    metadata : dict, optional
        The table's metadata (:func:`shimmy_cli.io.table.read_metadata`). Its ``config`` gives
        the default state, the title (the config's ``name``) and the critical speeds, which
        are marked as dotted vertical lines. Without it (or with an empty dict) neither is
        drawn.
    state : str, optional
        The state whose amplitude is plotted. Default: the model's output state (``theta``
        for a ``nose-gear`` model; ``output_state``, else ``damper_state``, for a
        ``state-space`` model); without metadata, the first ``amp_*`` column.
    methods : list of str, optional
        Methods to draw, each present in the table. Default: every method in the table.
    degrees : bool
        Multiply the amplitude by 180/pi and label the axis in degrees. Meant for an angle
        state (shimmy cannot tell which states are angles, so any state is accepted).
    length_unit : str, optional
        The model's length unit (e.g. ``"in"``): the velocity axis is then labelled in
        ``<length_unit>/s``. Default: the ``[units]`` of the metadata's config, which also
        give the amplitude's unit (its state's), C_d's and the V0 lines'; without either,
        "model units". A table whose sweep gave its velocities in another unit (a
        ``V_<unit>`` column, e.g. ``V_kn``) is drawn against that column, in that unit.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ConfigError
        A bad suffix or a missing output directory; no rows, missing columns, no known
        method or no finite velocity; an unknown state (with the closest one suggested);
        an unknown method or one not in the table; metadata whose config is not valid; or
        ``degrees`` for a state whose declared unit is not rad. A message about the table
        begins ``the table: ``, for which ``shimmy plot`` puts the table's path.
    ShimmyError
        The figure could not be written (e.g. the disk is full).

    See Also
    --------
    amplitude_figure : the same figure, returned instead of written.
    """
    target, fmt = _check_output(path)
    fig = amplitude_figure(
        frame,
        metadata=metadata,
        state=state,
        methods=methods,
        degrees=degrees,
        length_unit=length_unit,
    )
    return _save(fig, target, fmt)


def amplitude_figure(
    frame: pd.DataFrame,
    *,
    metadata: dict[str, Any] | None = None,
    state: str | None = None,
    methods: list[str] | None = None,
    degrees: bool = False,
    length_unit: str | None = None,
) -> Figure:
    """Build the figure of :func:`plot_amplitudes` without writing it.

    The figure has one axes (``fig.axes[0]``). Each curve is one method and C_d through the
    velocities, joining the k-th smallest cycle of one stability at each velocity: the
    table's ``branch`` ranks all cycles at a velocity together, so its index changes meaning
    where cycles appear or vanish (at a fold or at V0), and joining by it would draw a small
    unstable cycle into a large stable one. Only rows with status ``ok`` are drawn, and
    ``no_cycle`` rows (the gear at rest, which is stable) at amplitude 0 as part of the
    stable curve; ``diverged`` and ``not_converged`` rows leave a gap. Stable cycles are
    solid lines or filled markers, unstable ones dashed lines or open markers. Rows whose
    velocity is inf or NaN (an edited table) have no place on the axis and are left out.
    Critical speeds (Hopf points) within the table's velocity span are dotted vertical lines.

    Up to :data:`MAX_LEGEND_DAMPERS` C_d values each get a tab10 colour named in the
    legend. More (a fine damper sweep) would not fit beside the axes, so their colours run
    through viridis in the order of C_d and a colour bar below the axes is their key, with
    a few values labelled.

    Parameters
    ----------
    frame, metadata, state, methods, degrees, length_unit
        As for :func:`plot_amplitudes`.

    Returns
    -------
    matplotlib.figure.Figure
        On an Agg canvas; not registered with pyplot.

    Raises
    ------
    ConfigError
        As for :func:`plot_amplitudes`.
    """
    import pandas as pd

    require_matplotlib()
    if not isinstance(frame, pd.DataFrame):
        raise ConfigError(
            f"frame: expected a pandas DataFrame (a sweep table), got {type(frame).__name__}"
        )
    config = _config_from_metadata(metadata)
    name = _resolve_state(frame, state, config)
    column = f"amp_{name}"
    if frame.empty:
        raise ConfigError("the table: no rows; expected a sweep table with results")
    chosen = _resolve_methods(frame, methods)
    units = model_units(config) if config is not None else ModelUnits()
    if length_unit is not None:
        units = replace(units, length=length_unit, velocity=f"{length_unit}/s")
    state_unit = units.of_state(name)
    if degrees and state_unit not in (None, "rad"):
        raise ConfigError(
            f"degrees: the amplitude of {name} is in {state_unit}, not an angle in rad; "
            "leave --degrees out for this state"
        )
    x_column, x_unit = _velocity_axis(frame, units)
    data = _numeric(frame, ["V", "Cd", column, *([x_column] if x_column != "V" else [])])
    # model units per plotted unit: 1, or e.g. in/s per knot for a table swept in knots
    factor = _axis_factor(data, x_column, units)
    data["V"] = data[x_column]  # from here on, V is the plotted velocity
    data["method"] = _strings(frame["method"])
    data["status"] = _strings(frame["status"])
    data["unstable"] = (frame["stability"].astype(object) == "unstable").to_numpy()
    data = data[data["method"].isin(chosen)]
    placed = np.isfinite(data["V"].to_numpy())
    if not placed.any():
        raise ConfigError(
            f"the table: column {x_column}: no finite velocities (each is inf or NaN); "
            f"expected the taxi velocities of the sweep"
        )
    data = data[placed]  # a row without a velocity has no place on the axis

    scale = 180.0 / np.pi if degrees else 1.0
    cds = np.unique(data["Cd"].to_numpy())
    colours = _colours(cds.size)
    v_lo, v_hi = float(data["V"].min()), float(data["V"].max())

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig = Figure(figsize=(9.0, 5.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    any_unstable = False
    for method in chosen:
        style = _METHOD_STYLE[method]
        rows = data[data["method"] == method]
        for colour, cd in zip(colours, cds, strict=True):
            sub = rows[rows["Cd"] == cd]
            grid = np.unique(sub["V"].to_numpy())  # every velocity, to leave gaps
            for unstable, v, y in _tracks(sub, column, grid):
                any_unstable |= unstable
                y = y * scale
                if style["kind"] == "line":
                    ax.plot(
                        v, y,
                        color=colour,
                        linestyle="--" if unstable else "-",
                        linewidth=style["linewidth"],
                        alpha=style["alpha"],
                        zorder=style["zorder"],
                    )  # fmt: skip
                    alone = _isolated(y)
                    if alone.any():  # a line through one point would not show
                        ax.plot(
                            v[alone], y[alone],
                            color=colour,
                            linestyle="none",
                            marker="o",
                            markersize=style["linewidth"] + 2.0,
                            markerfacecolor="none" if unstable else colour,
                            alpha=max(style["alpha"], 0.5),
                            zorder=style["zorder"],
                        )  # fmt: skip
                else:
                    ax.plot(
                        v, y,
                        color=colour,
                        linestyle="none",
                        marker=style["marker"],
                        markersize=style["markersize"],
                        markerfacecolor="none" if unstable else colour,
                        markeredgecolor=colour if unstable else (style["edge"] or colour),
                        markeredgewidth=1.0 if unstable else 0.6,
                        zorder=style["zorder"],
                    )  # fmt: skip

    rest_drawn = _rest_state(ax, data, config, factor)

    handles: list[Any] = [_header("method")]
    headings = [0]
    for method in chosen:
        style = _METHOD_STYLE[method]
        if style["kind"] == "line":
            handle = Line2D(
                [], [], color="0.2", linewidth=style["linewidth"], alpha=max(style["alpha"], 0.5)
            )
        else:
            handle = Line2D(
                [], [], color="0.2", linestyle="none",
                marker=style["marker"], markersize=style["markersize"],
            )  # fmt: skip
        handle.set_label(_METHOD_LABEL[method])
        handles.append(handle)
    handles.append(
        Line2D([], [], color="0.2", marker="o", markersize=4, label="stable cycle (solid, filled)")
    )
    if any_unstable:
        handles.append(
            Line2D(
                [], [], color="0.2", linestyle="--", marker="o", markersize=4,
                markerfacecolor="none",
                label="unstable cycle (dashed, open)",
            )
        )  # fmt: skip
    if rest_drawn:
        handles.append(Line2D([], [], color="0.55", linewidth=3.0, label="rest, stable"))
        handles.append(
            Line2D([], [], color="0.55", linewidth=3.0, linestyle="--", label="rest, unstable")
        )

    if config is not None:
        from shimmy_cli.models.build import build_model
        from shimmy_cli.solvers.linear import critical_speeds

        crossings = critical_speeds(
            build_model(config.model),
            (
                float(config.critical_speed.velocity_range[0]),
                float(config.critical_speed.velocity_range[1]),
            ),
            config.critical_speed.grid_points,
        )
        for c in crossings:
            at = c.V0 / factor
            if c.kind == "hopf" and v_lo <= at <= v_hi:
                ax.axvline(at, color="0.35", linestyle=":", linewidth=1.3, zorder=1)
                handles.append(
                    Line2D(
                        [], [], color="0.35", linestyle=":", linewidth=1.3,
                        label=f"$V_0$ = {with_unit(f'{at:.4g}', _plain(x_unit or ''), 'space')} "
                        f"({c.direction})",
                    )
                )  # fmt: skip
        if config.name:
            ax.set_title(_plain(config.name))

    damper = with_unit("damper $C_d$", _plain(units.damper_coefficient or ""))
    if cds.size <= MAX_LEGEND_DAMPERS:
        headings.append(len(handles))
        handles.append(_header(damper))
        handles.extend(
            Patch(color=colour, label=f"$C_d$ = {cd:g}")
            for colour, cd in zip(colours, cds, strict=True)
        )
    else:
        _damper_bar(fig, ax, cds, colours, damper)
    legend = ax.legend(
        handles=handles,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        borderaxespad=0.0,
        frameon=False,
        handlelength=2.6,
    )
    for i in headings:
        legend.get_texts()[i].set_fontweight("bold")

    ax.set_xlabel(f"taxi velocity V ({_plain(x_unit) if x_unit else 'model units'})")
    y_unit = "deg" if degrees else state_unit
    ax.set_ylabel(with_unit(f"amplitude of {_plain(name)}", _plain(y_unit or "")))
    ax.grid(True, color="0.9", linewidth=0.6, zorder=0)
    return fig


def _damper_bar(fig: Figure, ax: Any, cds: np.ndarray, colours: list[Any], label: str) -> None:
    """A colour bar of the C_d values, one band per value in their order, a few labelled."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import BoundaryNorm, ListedColormap

    bands = BoundaryNorm(np.arange(cds.size + 1) - 0.5, cds.size)
    bar = fig.colorbar(
        ScalarMappable(norm=bands, cmap=ListedColormap(colours)), ax=ax, location="bottom",
        shrink=0.6, aspect=40, pad=0.02,
    )  # fmt: skip
    ticks = np.unique(np.linspace(0, cds.size - 1, 6).round().astype(int))
    bar.set_ticks(ticks, labels=[f"{cds[i]:g}" for i in ticks])
    bar.minorticks_off()  # one tick per band would blacken the bar
    bar.set_label(label)


def _tracks(
    rows: pd.DataFrame, column: str, grid: np.ndarray
) -> list[tuple[bool, np.ndarray, np.ndarray]]:
    """Curves of one method and C_d: ``(unstable, V, amplitude)`` over ``grid``, NaN in gaps.

    A curve is the k-th smallest cycle of one stability at each velocity.
    """
    # cycles only: the rest state is drawn on its own (_rest_state), so that a track never
    # joins the rest state to a cycle across a fold
    keep = rows[rows["status"] == "ok"].copy()
    keep = keep.sort_values(["unstable", "V", column], kind="stable")
    keep["rank"] = keep.groupby(["unstable", "V"]).cumcount()
    out = []
    for (unstable, _rank), track in keep.groupby(["unstable", "rank"], sort=True):
        y = np.full(grid.size, np.nan)
        y[np.searchsorted(grid, track["V"].to_numpy())] = track[column].to_numpy()
        out.append((bool(unstable), grid, y))
    return out


def _velocity_axis(frame: pd.DataFrame, units: ModelUnits) -> tuple[str, str | None]:
    """The column the velocity axis shows and its unit: ``V_<unit>`` where the sweep gave
    its velocities in a unit of their own (the metadata says which, or the table has one
    such column), else ``V`` in the model's velocity unit (None if unknown)."""
    if units.sweep_velocity is not None:
        column = velocity_column(units.sweep_velocity)
        if column in frame.columns:
            return column, units.sweep_velocity
    given = [u for u in VELOCITY_UNITS if velocity_column(u) in frame.columns]
    if len(given) == 1 and units.sweep_velocity is None:
        return velocity_column(given[0]), given[0]
    return "V", units.velocity


def _axis_factor(data: pd.DataFrame, column: str, units: ModelUnits) -> float:
    """Model velocity units per unit of the plotted ``column`` (1 for ``V``)."""
    if column == "V":
        return 1.0
    unit = column  # V_<unit> -> unit, through the known names
    for u in VELOCITY_UNITS:
        if velocity_column(u) == column:
            unit = u
    if units.length is not None:
        return velocity_factor(unit, units.length)
    ratio = (data["V"] / data[column]).to_numpy(dtype=float)
    ratio = ratio[np.isfinite(ratio) & (ratio > 0)]
    return float(np.median(ratio)) if ratio.size else 1.0


def _rest_state(
    ax: Any, data: pd.DataFrame, config: ShimmyConfig | None, factor: float = 1.0
) -> bool:
    """The rest state at amplitude 0, solid where the linearization is stable, dashed where
    not: from the config's model where the table carries it, else from ``no_cycle`` rows.
    ``data["V"]`` is the plotted velocity, ``factor`` model units per plotted unit."""
    v = np.unique(data["V"].to_numpy(dtype=float))
    if v.size == 0:
        return False
    if config is not None:
        from shimmy_cli.models.build import build_model
        from shimmy_cli.solvers.linear import neutral_mode_count, stability_margin

        try:
            model = build_model(config.model)
        except Exception:  # a table's config that no longer builds: fall back on its rows
            model = None
        if model is not None:
            dense = np.linspace(v.min(), v.max(), max(4 * v.size, 200))
            at = dense * factor  # model units
            stable = stability_margin(model, at, neutral_mode_count(model, at)) < 0
            kw = {"color": "0.55", "lw": 3.0, "zorder": 1, "gid": "rest"}
            ax.plot(dense, np.where(stable, 0.0, np.nan), "-", **kw)
            ax.plot(dense, np.where(~stable, 0.0, np.nan), "--", **kw)
            return True
    rest = np.isin(v, data.loc[data["status"] == "no_cycle", "V"].to_numpy(dtype=float))
    if not rest.any():
        return False
    ax.plot(v, np.where(rest, 0.0, np.nan), "-", color="0.55", lw=3.0, zorder=1, gid="rest")
    return True


def _isolated(y: np.ndarray) -> np.ndarray:
    """Finite points with no finite neighbour (a line segment cannot show them)."""
    finite = np.isfinite(y)
    padded = np.concatenate([[False], finite, [False]])
    return finite & ~padded[:-2] & ~padded[2:]


def _header(text: str) -> Any:
    """An invisible legend handle: its label is a section heading (made bold)."""
    from matplotlib.lines import Line2D

    return Line2D([], [], linestyle="none", label=text)


def _config_from_metadata(metadata: dict[str, Any] | None) -> ShimmyConfig | None:
    """The validated config stored in a table's metadata, or None without metadata."""
    if metadata is None or (isinstance(metadata, dict) and not metadata):
        return None
    if not isinstance(metadata, dict):
        raise ConfigError(
            f"metadata: expected a dict (from shimmy_cli.io.table.read_metadata), "
            f"got {type(metadata).__name__}"
        )
    if "config" not in metadata:
        raise ConfigError(
            "the table: metadata has no 'config' key; expected the metadata of a shimmy sweep "
            "table (shimmy_cli.io.table.read_metadata), or metadata=None"
        )
    from shimmy_cli.io.config import ShimmyConfig
    from shimmy_cli.io.schema import ValidationError

    try:
        return ShimmyConfig.model_validate(metadata["config"])
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first.get("loc", ())) or "(top level)"
        raise ConfigError(
            f"the table: metadata['config'] is not a valid shimmy config: {where}: "
            f"{first.get('msg')}"
        ) from None


def _model_output_state(config: ShimmyConfig) -> str:
    model = config.model
    if model.kind == "nose-gear":
        return "theta"
    return model.output_state or model.damper_state


def _resolve_state(frame: pd.DataFrame, state: str | None, config: ShimmyConfig | None) -> str:
    """The state to plot; raises for missing columns or an unknown state."""
    missing = [c for c in REQUIRED_COLUMNS if c not in frame.columns]
    states = [str(c)[4:] for c in frame.columns if str(c).startswith("amp_")]
    explicit = state is not None
    if state is None:
        if config is not None:
            state = _model_output_state(config)
        elif states:
            state = states[0]
    if state is not None and not isinstance(state, str):
        raise ConfigError(f"state: expected a state name (a string), got {state!r}")
    if explicit and state not in states and states and not missing:
        raise ConfigError(
            f"state: unknown state {state!r}; the table has amplitudes of "
            f"{', '.join(states)}{did_you_mean(state, states)}"
        )
    if state is None or state not in states:
        missing.append(f"amp_{state if state is not None else '<state>'}")
    if missing:
        raise ConfigError(
            f"the table: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
            f"expected a sweep table with {', '.join(REQUIRED_COLUMNS)} and amp_<state>"
        )
    return state


def _resolve_methods(frame: pd.DataFrame, methods: Sequence[str] | None) -> list[str]:
    """Methods to draw, in the canonical order; each must be known and in the table."""
    given = set(_strings(frame["method"])) - {""}
    present = [m for m in METHODS if m in given]
    if methods is None:
        if not present:
            found = ", ".join(sorted(given)) or "only empty values"
            raise ConfigError(
                f"the table: column method: no known method (found {found}); "
                f"expected any of {', '.join(METHODS)}"
            )
        return present
    if isinstance(methods, str) or not all(isinstance(m, str) for m in methods):
        raise ConfigError(
            f"methods: expected a list of method names, e.g. ['time_domain'], got {methods!r}"
        )
    if not methods:
        raise ConfigError(
            f"methods: give at least one method; expected any of {', '.join(present)}"
        )
    for m in methods:
        if m not in METHODS:
            raise ConfigError(
                f"methods: unknown method {m!r}; expected any of {', '.join(METHODS)}"
                f"{did_you_mean(m, METHODS)}"
            )
        if m not in present:
            raise ConfigError(
                f"methods: method {m!r} is not in the table; it has {', '.join(present) or 'none'}"
            )
    return [m for m in METHODS if m in methods]


def _strings(column: pd.Series) -> np.ndarray:
    """A text column as ``str`` values, a missing one as ``""``.

    pandas 3 keeps NaN through ``astype(str)``, so an edited column of nulls stays floats.
    """
    return column.astype(object).where(column.notna(), "").astype(str).to_numpy(dtype=object)


def _numeric(frame: pd.DataFrame, columns: list[str]) -> pd.DataFrame:
    import pandas as pd

    out = {}
    for c in columns:
        try:
            out[c] = pd.to_numeric(frame[c], errors="raise").astype(float).to_numpy()
        except (TypeError, ValueError):
            raise ConfigError(f"the table: column {c} must hold numbers") from None
    return pd.DataFrame(out, index=frame.index)


def _colours(n: int) -> list[Any]:
    """One colour per C_d: the tab10 cycle, or viridis for more than ten."""
    if n <= 10:
        return [f"C{i}" for i in range(n)]
    from matplotlib import colormaps

    return [colormaps["viridis"](x) for x in np.linspace(0.0, 0.9, n)]


# --------------------------------------------------------------------------- time history


def plot_history(
    t: np.ndarray,
    states: np.ndarray,
    names: list[str],
    path: str | Path,
    *,
    title: str | None = None,
    phase: tuple[int | str, int | str] | None = (0, 1),
    units: Mapping[str, str] | None = None,
) -> Path:
    """Plot a time history (each state against time) with a phase portrait, and write it.

    Parameters
    ----------
    t : (k,) array
        Times, increasing, at least two.
    states : (k, n) or (n, k) array
        The states at each time: one column per state, as
        :func:`shimmy_cli.solvers.time_domain.time_history` returns them, or one row per state.
    names : list of str
        The n state names, unique.
    path : str or Path
        Output file; ``.png``, ``.svg`` or ``.pdf``. Its directory must exist. Written
        atomically.
    title : str, optional
        Figure title.
    phase : (int or str, int or str) or None
        The states of the phase portrait, by index or name: the first on the horizontal
        axis. Default: the first state against the second. ``None`` leaves it out (needed
        for a single state). E.g. ``(model.damper_state, model.output_state)``.
    units : mapping of str to str, optional
        The unit of each state (e.g. ``{"theta": "rad"}``,
        :attr:`shimmy_cli.io.units.ModelUnits.states`), shown on its axes; time is in s.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ConfigError
        A bad suffix or a missing output directory; arrays whose shapes do not match
        ``names``; times that are not finite and increasing; bad names; or a phase portrait
        naming an unknown state or the same state twice.
    ShimmyError
        The figure could not be written.

    See Also
    --------
    history_figure : the same figure, returned instead of written.
    """
    target, fmt = _check_output(path)
    fig = history_figure(t, states, names, title=title, phase=phase, units=units)
    return _save(fig, target, fmt)


def history_figure(
    t: np.ndarray,
    states: np.ndarray,
    names: list[str],
    *,
    title: str | None = None,
    phase: tuple[int | str, int | str] | None = (0, 1),
    units: Mapping[str, str] | None = None,
) -> Figure:
    """Build the figure of :func:`plot_history` without writing it.

    The first n axes are the states against time (shared time axis), the last the phase
    portrait (unless ``phase`` is None).

    Parameters
    ----------
    t, states, names, title, phase, units
        As for :func:`plot_history`.

    Returns
    -------
    matplotlib.figure.Figure
        On an Agg canvas; not registered with pyplot.

    Raises
    ------
    ConfigError
        As for :func:`plot_history`.
    """
    require_matplotlib()
    t, x, names = _check_history(t, states, names)
    pair = _resolve_phase(phase, names)
    if units is not None and not isinstance(units, Mapping):
        raise ConfigError(f"units: expected a mapping of state to unit, got {units!r}")
    units = dict(units or {})

    def label(name: str) -> str:
        return with_unit(_plain(name), _plain(str(units.get(name) or "")))

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = len(names)
    fig = Figure(figsize=(10.0 if pair else 7.0, max(3.0, 1.6 * n + 1.0)), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(n, 2 if pair else 1, width_ratios=[1.7, 1.0] if pair else None)
    first = None
    for i, name in enumerate(names):
        ax = fig.add_subplot(grid[i, 0], sharex=first)
        first = first or ax
        ax.plot(t, x[:, i], color=f"C{i % 10}", linewidth=0.9)
        ax.set_ylabel(label(name))
        ax.grid(True, color="0.9", linewidth=0.6)
        if i < n - 1:
            ax.tick_params(labelbottom=False)
    ax.set_xlabel("time t (s)")
    ax.set_xlim(float(t[0]), float(t[-1]))
    if pair:
        i, j = pair
        ax = fig.add_subplot(grid[:, 1])
        ax.plot(x[:, i], x[:, j], color="0.2", linewidth=0.7)
        ax.plot(x[0, i], x[0, j], "o", color="C3", markersize=5, label="start")
        ax.plot(x[-1, i], x[-1, j], "s", color="C0", markersize=5, label="end")
        ax.set_xlabel(label(names[i]))
        ax.set_ylabel(label(names[j]))
        ax.set_title("phase portrait", fontsize="medium")
        ax.legend(loc="best", fontsize="small")
        ax.grid(True, color="0.9", linewidth=0.6)
    if title:
        fig.suptitle(_plain(title))
    return fig


def _check_history(
    t: np.ndarray, states: np.ndarray, names: Sequence[str]
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Validated ``t`` (k,), ``x`` (k, n) and names."""
    if isinstance(names, str) or not all(isinstance(s, str) and s.strip() for s in names):
        raise ConfigError(f"names: expected a list of non-empty state names, got {names!r}")
    names = list(names)
    if not names:
        raise ConfigError("names: give at least one state name")
    dupes = sorted({s for s in names if names.count(s) > 1})
    if dupes:
        raise ConfigError(f"names: state names must be unique, repeated: {', '.join(dupes)}")
    try:
        t = np.asarray(t, dtype=float)
        x = np.asarray(states, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError("t, states: expected arrays of numbers") from None
    if t.ndim != 1 or t.size < 2:
        raise ConfigError(f"t: expected a 1-D array of at least 2 times, got shape {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ConfigError("t: times must be finite and strictly increasing")
    n, k = len(names), t.size
    if x.ndim == 1 and n == 1:
        x = x[:, None]
    if x.ndim == 2 and x.shape == (n, k) and x.shape != (k, n):
        x = x.T
    if x.ndim != 2 or x.shape != (k, n):
        raise ConfigError(
            f"states: expected shape ({k}, {n}) (one column per name, one row per time) "
            f"or ({n}, {k}), got {x.shape}"
        )
    return t, x, names


def _resolve_phase(
    phase: tuple[int | str, int | str] | None, names: list[str]
) -> tuple[int, int] | None:
    if phase is None:
        return None
    if isinstance(phase, str) or len(phase) != 2:
        raise ConfigError(f"phase: expected two states (indices or names), got {phase!r}")
    n = len(names)
    pair = []
    for p in phase:
        if isinstance(p, str):
            if p not in names:
                raise ConfigError(
                    f"phase: unknown state {p!r}; expected one of {', '.join(names)}"
                    f"{did_you_mean(p, names)}"
                )
            pair.append(names.index(p))
        elif isinstance(p, int | np.integer) and not isinstance(p, bool) and -n <= p < n:
            pair.append(int(p) % n)
        else:
            hint = "; pass phase=None for a single state" if n == 1 else ""
            raise ConfigError(
                f"phase: state index {p!r} out of range for {n} state"
                f"{'s' if n > 1 else ''} (0 to {n - 1}){hint}"
            )
    if pair[0] == pair[1]:
        raise ConfigError(
            f"phase: the portrait needs two different states, got {names[pair[0]]!r} twice"
        )
    return pair[0], pair[1]


# --------------------------------------------------------------------------- output


def _check_output(path: str | Path) -> tuple[Path, str]:
    """The figure format from the suffix, and an existing, writable directory."""
    require_matplotlib()
    path = Path(path)
    fmt = FIGURE_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ConfigError(
            f"{shown_path(path)}: cannot write a figure with suffix {path.suffix or '(none)'!r}; "
            "use .png, .svg or .pdf"
        )
    check_destination(path, "figure.png")
    return path, fmt


def _save(fig: Figure, path: Path, fmt: str) -> Path:
    """Write ``fig`` atomically: a temporary file in the same directory, then a rename."""
    import matplotlib

    with (
        atomic_path(path, "figure") as tmp,
        matplotlib.rc_context({"svg.hashsalt": "shimmy"}),  # stable SVG element ids
    ):
        fig.savefig(tmp, format=fmt, dpi=PNG_DPI, metadata=_FILE_METADATA[fmt], facecolor="white")
    return path


def _plain(text: str) -> str:
    """``text`` shown literally: a ``$`` would otherwise start matplotlib's mathtext."""
    return str(text).replace("$", r"\$")


# --------------------------------------------------------------------------- stability chart

#: Columns every stability chart has, besides its parameter columns.
CHART_REQUIRED_COLUMNS = ("crossing", "V0", "kind", "direction", "criticality")
#: Most series (combinations of the other parameters) one chart-against-a-parameter draws.
MAX_CHART_SERIES = 10
_CROSSING_STYLES = ("-", "--", ":", "-.")
_NO_SHIMMY_COLOUR = "0.78"


def plot_chart(
    chart: pd.DataFrame,
    path: str | Path,
    *,
    parameters: list[str],
    x: str | None = None,
    y: str | None = None,
    sampled: bool = False,
    crossings: str | Sequence[int] = "first",
    velocity_unit: str | None = None,
) -> Path:
    """Plot a stability chart (critical speeds over model parameters) and write the figure.

    Parameters
    ----------
    chart : pandas.DataFrame
        A chart of :func:`shimmy_cli.studies.critical_speed.stability_chart` (or one read back from
        Parquet or CSV): the parameter columns, then ``crossing``, ``V0``, ``kind``,
        ``direction``, ``criticality`` (and the others it has).
    path : str or Path
        Output file; ``.png``, ``.svg`` or ``.pdf``. Its directory must exist. Written
        atomically.
    parameters : list of str
        The chart's parameter columns (the metadata's ``parameters``,
        :func:`shimmy_cli.io.table.read_metadata`).
    x : str, optional
        The parameter on the horizontal axis. Default: the only parameter, or the first of
        two (then ``y`` is the second). Needed with more than two parameters.
    y : str, optional
        A second parameter, on the vertical axis: the figure then shows the first shimmy
        speed over the two parameters instead of the critical speeds against ``x``.
    sampled : bool
        The chart is of Monte Carlo samples (the metadata's ``sampled``): points are drawn
        as a scatter, not joined, and not grouped by the other parameters.
    crossings : "first", "all" or list of int
        Against one parameter: which crossings to draw, by the chart's ``crossing`` index
        (0 is each combination's lowest V0). Default ``"first"``: crossing 0 alone, so
        that a far second crossing (the restabilizing one, say) does not squash the first
        shimmy speed's scale. Over two parameters the first shimmy speed is drawn whatever
        this says.
    velocity_unit : str, optional
        The unit of V0 (e.g. ``"in/s"``, :attr:`shimmy_cli.io.units.ModelUnits.velocity`),
        for the axis and colour-bar labels.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ConfigError
        A bad suffix or a missing output directory; a chart that is not a DataFrame, is
        empty or lacks columns; an unknown parameter (with the closest one suggested); more
        than two parameters and no ``x``; too many combinations of the other parameters
        (more than :data:`MAX_CHART_SERIES` against one, or several over two on a grid);
        ``crossings`` that are not ``"first"``, ``"all"`` or indices the chart has.
    ShimmyError
        The figure could not be written.

    See Also
    --------
    chart_figure : the same figure, returned instead of written.
    """
    target, fmt = _check_output(path)
    fig = chart_figure(
        chart, parameters=parameters, x=x, y=y, sampled=sampled, crossings=crossings,
        velocity_unit=velocity_unit,
    )  # fmt: skip
    return _save(fig, target, fmt)


def chart_figure(
    chart: pd.DataFrame,
    *,
    parameters: list[str],
    x: str | None = None,
    y: str | None = None,
    sampled: bool = False,
    crossings: str | Sequence[int] = "first",
    velocity_unit: str | None = None,
) -> Figure:
    """Build the figure of :func:`plot_chart` without writing it.

    Against one parameter (``x`` alone, or a chart of one parameter), the figure's axes
    (``fig.axes[0]``) show V0 of the chosen Hopf crossings (``crossings``; by default
    crossing 0 alone): one line per crossing index (the
    chart's ``crossing``), labelled ``crossing <k>`` (with ``, <other> = <value>`` when
    other parameters vary: one colour per combination of them, one line style per crossing
    index), its points filled where the cycle born there is supercritical and open where
    subcritical; divergence crossings are ``x`` markers and combinations without any
    crossing grey ticks at the bottom. A sampled chart is the same as a scatter.

    Over two parameters (``x`` and ``y``, or a chart of two parameters), the axes show the
    first shimmy speed of each combination (the lowest V0 with direction
    ``destabilizing``), coloured by a colour bar (``fig.axes[1]``) labelled ``first shimmy
    speed V0`` (with ``velocity_unit``); a full grid is drawn as cells, anything else as
    points. Combinations with none are grey, "no shimmy in range".

    Parameters
    ----------
    chart, parameters, x, y, sampled, crossings, velocity_unit
        As for :func:`plot_chart`.

    Returns
    -------
    matplotlib.figure.Figure
        On an Agg canvas; not registered with pyplot.

    Raises
    ------
    ConfigError
        As for :func:`plot_chart`.
    """
    require_matplotlib()
    data, names = _check_chart(chart, parameters)
    if y is not None and x is None:
        raise ConfigError(f"y: give x as well (the horizontal axis) to plot over {y!r}")
    for label, value in (("x", x), ("y", y)):
        if value is not None and (not isinstance(value, str) or value not in names):
            raise ConfigError(
                f"{label}: unknown parameter {value!r}; the chart's parameters are "
                f"{', '.join(names)}{did_you_mean(str(value), names)}"
            )
    if x is not None and x == y:
        raise ConfigError(f"x, y: give two different parameters, got {x!r} twice")
    if x is None:
        if len(names) > 2:
            raise ConfigError(
                f"x: the chart has {len(names)} parameters ({', '.join(names)}); choose the "
                "one to plot against with x (and a second with y)"
            )
        x = names[0]
        y = names[1] if len(names) == 2 else None

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 5.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    unit = _plain(velocity_unit) if velocity_unit else None
    if y is None:
        _chart_against(fig, ax, _select_crossings(data, crossings), names, x, sampled)
        ax.set_ylabel(with_unit("critical speed V0", unit))
    else:
        _check_crossings(data, crossings)
        _chart_regions(fig, ax, data, names, x, y, sampled, unit)
    ax.grid(True, color="0.9", linewidth=0.6, zorder=0)
    return fig


def _check_crossings(data: pd.DataFrame, crossings: str | Sequence[int]) -> list[int] | None:
    """The crossing indices asked for; None for all of them."""
    present = sorted(int(k) for k in set(data.loc[data["kind"] != "none", "crossing"]))
    if isinstance(crossings, str):
        if crossings == "all":
            return None
        if crossings == "first":
            return [0]
        raise ConfigError(
            f"crossings: expected 'first', 'all' or crossing indices such as 0,1; got {crossings!r}"
        )
    try:
        wanted = [int(k) for k in crossings]
    except (TypeError, ValueError):
        raise ConfigError(
            f"crossings: expected 'first', 'all' or crossing indices such as [0, 1]; got "
            f"{crossings!r}"
        ) from None
    if not wanted or any(k != c for k, c in zip(wanted, crossings, strict=True)):
        raise ConfigError(f"crossings: expected whole crossing indices, got {crossings!r}")
    absent = [k for k in wanted if k not in present]
    if absent:
        raise ConfigError(
            f"crossings: the chart has no crossing {', '.join(map(str, absent))}; its crossings "
            f"are {', '.join(map(str, present)) or 'none'} (0 is each combination's lowest V0)"
        )
    return wanted


def _select_crossings(data: pd.DataFrame, crossings: str | Sequence[int]) -> pd.DataFrame:
    """The rows of the crossings asked for, and the combinations with none ("none" rows)."""
    wanted = _check_crossings(data, crossings)
    if wanted is None:
        return data
    return data[data["crossing"].isin(wanted) | (data["kind"] == "none")]


def _check_chart(chart: pd.DataFrame, parameters: Sequence[str]) -> tuple[pd.DataFrame, list[str]]:
    """The chart with numeric parameters and V0, and the validated parameter names."""
    import pandas as pd

    if not isinstance(chart, pd.DataFrame):
        raise ConfigError(
            f"chart: expected a pandas DataFrame (a stability chart), got {type(chart).__name__}"
        )
    if (
        isinstance(parameters, str)
        or not isinstance(parameters, Sequence)
        or not all(isinstance(p, str) and p for p in parameters)
    ):
        raise ConfigError(
            f"parameters: expected a list of parameter names, e.g. ['mechanical_trail'], "
            f"got {parameters!r}"
        )
    names = list(parameters)
    if not names:
        raise ConfigError("parameters: give at least one parameter (the chart's first columns)")
    dupes = sorted({p for p in names if names.count(p) > 1})
    if dupes:
        raise ConfigError(f"parameters: repeated: {', '.join(dupes)}")
    missing = [c for c in (*names, *CHART_REQUIRED_COLUMNS) if c not in chart.columns]
    if missing:
        raise ConfigError(
            f"the table: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
            f"expected a stability chart (shimmy critical-speed -o chart.parquet) with the "
            f"parameter columns and {', '.join(CHART_REQUIRED_COLUMNS)}"
        )
    if chart.empty:
        raise ConfigError("the table: no rows; expected a stability chart with results")
    data = _numeric(chart, [*names, "V0"])
    try:
        data["crossing"] = pd.to_numeric(chart["crossing"], errors="raise").astype(int).to_numpy()
    except (TypeError, ValueError):
        raise ConfigError("the table: column crossing must hold whole numbers") from None
    for c in ("kind", "direction", "criticality"):
        data[c] = chart[c].astype(object).where(chart[c].notna(), None).astype(str).to_numpy()
    if not np.all(np.isfinite(data[names].to_numpy())):
        raise ConfigError(f"chart: the parameter columns ({', '.join(names)}) must be finite")
    return data, names


def _value_label(names: Sequence[str], values: Sequence[float]) -> str:
    return ", ".join(f"{_plain(n)} = {v:g}" for n, v in zip(names, values, strict=True))


def _chart_against(
    fig: Figure, ax: Any, data: pd.DataFrame, names: list[str], x: str, sampled: bool
) -> None:
    """V0 of every crossing against parameter ``x``."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    others = [n for n in names if n != x]
    if sampled or not others:
        groups: list[tuple[tuple[float, ...], pd.DataFrame]] = [((), data)]
        shown: list[str] = []
    else:
        groups = [
            (tuple(float(v) for v in np.atleast_1d(key)), rows)
            for key, rows in data.groupby(others, sort=True)
        ]
        shown = [n for n in others if data[n].nunique() > 1]
        if not shown:  # the others are fixed: one series, no need to name them
            groups = [((), data)]
        if len(groups) > MAX_CHART_SERIES:
            raise ConfigError(
                f"chart: {len(groups)} combinations of {', '.join(shown)} besides {x}; at most "
                f"{MAX_CHART_SERIES} series are drawn against one parameter. Filter the chart "
                f"to fewer values of {', '.join(shown)}, or plot over two parameters "
                f"(x = {x!r}, y = {shown[0]!r})"
            )
    single = len(groups) == 1
    crossings = sorted(set(data.loc[data["kind"] == "hopf", "crossing"]))
    handles: list[Any] = []
    any_open = any_filled = any_unknown = any_divergence = any_none = False
    for i, (key, rows) in enumerate(groups):
        colour = f"C{i % 10}"
        label_rest = _value_label(shown, [key[others.index(n)] for n in shown]) if shown else ""
        for j, k in enumerate(crossings):
            sub = rows[(rows["kind"] == "hopf") & (rows["crossing"] == k)].sort_values(x)
            if sub.empty:
                continue
            c = f"C{j % 10}" if single else colour
            style = "none" if sampled else _CROSSING_STYLES[j % len(_CROSSING_STYLES)]
            if single:
                style = "none" if sampled else "-"
            xs, vs = sub[x].to_numpy(), sub["V0"].to_numpy()
            label = f"crossing {k}" + (f", {label_rest}" if label_rest else "")
            ax.plot(
                xs, vs, color=c, linestyle=style, linewidth=1.3, label=label, zorder=3,
                marker="o" if sampled else None, markersize=3.0, alpha=0.6 if sampled else 1.0,
                markerfacecolor=c, markeredgecolor=c,
            )  # fmt: skip
            if sampled:
                continue
            crit = sub["criticality"].to_numpy()
            for kind, mask, face in (
                ("super", crit == "supercritical", c),
                ("sub", crit == "subcritical", "white"),
                ("unknown", ~np.isin(crit, ["supercritical", "subcritical"]), "0.6"),
            ):
                if not mask.any():
                    continue
                any_filled |= kind == "super"
                any_open |= kind == "sub"
                any_unknown |= kind == "unknown"
                ax.plot(
                    xs[mask], vs[mask], color=c, linestyle="none", marker="o", markersize=5.5,
                    markerfacecolor=face, markeredgecolor=c, markeredgewidth=1.1,
                    label=f"_{label} {kind}", zorder=4,
                )  # fmt: skip
            if single:
                handles.append(Line2D([], [], color=c, marker="o", label=label))
        div = rows[rows["kind"] == "divergence"]
        if not div.empty:
            any_divergence = True
            ax.plot(
                div[x].to_numpy(), div["V0"].to_numpy(), color="0.2" if single else colour,
                linestyle="none", marker="x", markersize=6.5, markeredgewidth=1.4,
                label="_divergence", zorder=5,
            )  # fmt: skip
        none = rows[rows["kind"] == "none"]
        if not none.empty:
            any_none = True
            ax.plot(
                none[x].to_numpy(), np.zeros(len(none)), transform=ax.get_xaxis_transform(),
                color=_NO_SHIMMY_COLOUR if single else colour, linestyle="none", marker="|",
                markersize=12, markeredgewidth=2.0, label="_no crossing", zorder=5,
                clip_on=False,
            )  # fmt: skip
        if not single:
            handles.append(Patch(color=colour, label=label_rest))

    if not single:
        handles[:0] = [
            Line2D([], [], color="0.2", linestyle=_CROSSING_STYLES[j % 4], label=f"crossing {k}")
            for j, k in enumerate(crossings)
        ]
    if sampled:
        handles = [
            Line2D([], [], color=f"C{j % 10}", linestyle="none", marker="o", label=f"crossing {k}")
            for j, k in enumerate(crossings)
        ]
    if any_filled:
        handles.append(
            Line2D(
                [], [], color="0.2", linestyle="none", marker="o", label="supercritical (filled)"
            )
        )
    if any_open:
        handles.append(
            Line2D(
                [], [], color="0.2", linestyle="none", marker="o", markerfacecolor="white",
                label="subcritical (open)",
            )
        )  # fmt: skip
    if any_unknown:
        handles.append(
            Line2D(
                [], [], color="0.2", linestyle="none", marker="o", markerfacecolor="0.6",
                label="criticality unknown (degenerate)",
            )
        )  # fmt: skip
    if any_divergence:
        handles.append(
            Line2D(
                [], [], color="0.2", linestyle="none", marker="x", markeredgewidth=1.4,
                label="divergence",
            )
        )  # fmt: skip
    if any_none:
        handles.append(
            Line2D(
                [], [], color=_NO_SHIMMY_COLOUR, linestyle="none", marker="|", markersize=10,
                markeredgewidth=2.0, label="no crossing in range",
            )
        )  # fmt: skip
    if handles:
        ax.legend(
            handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
            frameon=False, fontsize="small",
        )  # fmt: skip
    ax.set_xlabel(_plain(x))


def _first_shimmy(data: pd.DataFrame, names: list[str]) -> pd.DataFrame:
    """One row per combination: its parameters and its lowest destabilizing V0 (NaN if none)."""
    first = data["V0"].where((data["direction"] == "destabilizing") & np.isfinite(data["V0"]))
    out = data[names].assign(first=first.to_numpy())
    return out.groupby(names, sort=True, as_index=False)["first"].min()


def _chart_regions(
    fig: Figure,
    ax: Any,
    data: pd.DataFrame,
    names: list[str],
    x: str,
    y: str,
    sampled: bool,
    unit: str | None = None,
) -> None:
    """The first shimmy speed over parameters ``x`` and ``y``."""
    from matplotlib import colormaps
    from matplotlib.patches import Patch

    others = [n for n in names if n not in (x, y)]
    varying = [n for n in others if data[n].nunique() > 1]
    if varying and not sampled:
        raise ConfigError(
            f"chart: {', '.join(varying)} {'varies' if len(varying) == 1 else 'vary'} too; over "
            f"{x} and {y} the chart must have one value of each other parameter. Filter the "
            f"chart, or plot against one parameter (x = {x!r} alone)"
        )
    first = _first_shimmy(data, names)
    xs, ys, vs = (first[c].to_numpy() for c in (x, y, "first"))
    shimmy = np.isfinite(vs)
    cmap = colormaps["viridis"].with_extremes(bad=_NO_SHIMMY_COLOUR)
    ux, uy = np.unique(xs), np.unique(ys)
    full_grid = not sampled and len(first) == ux.size * uy.size
    mappable = None
    if full_grid:
        grid = np.full((uy.size, ux.size), np.nan)
        grid[np.searchsorted(uy, ys), np.searchsorted(ux, xs)] = vs
        mesh = ax.pcolormesh(
            _cell_edges(ux), _cell_edges(uy), np.ma.masked_invalid(grid), cmap=cmap,
            shading="flat", edgecolors="white", linewidth=0.5,
        )  # fmt: skip
        if shimmy.any():
            mappable = mesh
    else:
        if (~shimmy).any():
            ax.scatter(
                xs[~shimmy], ys[~shimmy], color=_NO_SHIMMY_COLOUR, s=22, marker="o",
                edgecolors="0.5", linewidths=0.4, zorder=3,
            )  # fmt: skip
        if shimmy.any():
            mappable = ax.scatter(
                xs[shimmy], ys[shimmy], c=vs[shimmy], cmap=cmap, s=22, marker="o",
                edgecolors="none", zorder=4,
            )  # fmt: skip
    if mappable is not None:
        bar = fig.colorbar(mappable, ax=ax)
        bar.set_label(with_unit("first shimmy speed V0", unit))
    if (~shimmy).any():
        ax.legend(
            handles=[Patch(color=_NO_SHIMMY_COLOUR, label="no shimmy in range")],
            loc="lower left", bbox_to_anchor=(0.0, 1.01), borderaxespad=0.0, frameon=False,
            fontsize="small",
        )  # fmt: skip
    ax.set_xlabel(_plain(x))
    ax.set_ylabel(_plain(y))
    if varying:
        ax.set_title(f"{len(first)} samples", fontsize="medium")


def _cell_edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges around sorted, unique centres: midway between them, half a step outside."""
    if centres.size == 1:
        half = 0.5 * abs(centres[0]) or 0.5
        return np.array([centres[0] - half, centres[0] + half])
    mid = 0.5 * (centres[:-1] + centres[1:])
    return np.concatenate(
        [[centres[0] - (mid[0] - centres[0])], mid, [centres[-1] + (centres[-1] - mid[-1])]]
    )


# --------------------------------------------------------------------------- bifurcation diagram

#: Marker and meaning of each special point label of a diagram.
SPECIAL_POINTS = {
    "HB": ("o", "HB: Hopf point (a cycle is born)"),
    "LP": ("s", "LP: fold of cycles (stable meets unstable)"),
    "BP": ("D", "BP: symmetry breaking / divergence"),
    "PD": ("v", "PD: period doubling"),
    "NS": ("^", "NS: torus (Neimark-Sacker)"),
    "GH": ("*", "GH: generalized Hopf (super- turns subcritical)"),
}


def plot_diagram(
    frame: pd.DataFrame,
    path: str | Path,
    *,
    metadata: dict[str, Any] | None = None,
    state: str | None = None,
) -> Path:
    """Plot a bifurcation diagram from ``shimmy continue`` and write the figure.

    One parameter: the rest state on the V axis (solid where stable, dashed where not) and
    every cycle branch's amplitude of ``state`` (default: the output state) against V, solid
    where stable, dashed where not, special points marked and explained in the legend. Two
    parameters: the Hopf curve V0(p) (solid where supercritical, dashed where subcritical),
    the fold curves of cycles and the GH points, in the (p, V) plane.
    """
    target, fmt = _check_output(path)
    return _save(diagram_figure(frame, metadata=metadata, state=state), target, fmt)


def diagram_figure(
    frame: pd.DataFrame, *, metadata: dict[str, Any] | None = None, state: str | None = None
) -> Figure:
    """The figure of :func:`plot_diagram`, not written."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    require_matplotlib()
    missing = [c for c in ("branch", "kind", "V", "stability", "label") if c not in frame.columns]
    if missing:
        raise ConfigError(
            f"the table: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
            "expected a diagram table of shimmy continue"
        )
    config = _config_from_metadata(metadata)
    units = model_units(config) if config is not None else ModelUnits()
    velocity = _plain(units.velocity) if units.velocity else None
    second = (metadata or {}).get("second")
    fig = Figure(figsize=(9.0, 5.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    labels = frame["label"].fillna("").astype(str)
    handles: list[Any] = []
    if second:
        hopf = frame[(frame["kind"] == "hopf") & (labels == "")]
        for crit, style in (("supercritical", "-"), ("subcritical", "--")):
            part = hopf.assign(V=np.where(hopf["stability"] == crit, hopf["V"], np.nan))
            ax.plot(part[second], part["V"], style, color="C0", lw=1.8)
        handles += [Line2D([], [], color="C0", ls="-", label="Hopf curve V0, supercritical"),
                    Line2D([], [], color="C0", ls="--", label="Hopf curve V0, subcritical")]  # fmt: skip
        for _, fold in frame[frame["kind"] == "fold"].groupby("branch"):
            ok = fold[fold["status"] == "ok"].sort_values("point")
            ax.plot(ok[second], ok["V"], "-", color="C3", lw=1.5)
        if (frame["kind"] == "fold").any():
            handles.append(Line2D([], [], color="C3", label="fold of cycles (LP curve)"))
        points = frame[labels == "GH"]
        ax.set_xlabel(_plain(second))
        ax.set_ylabel(with_unit("taxi velocity V", velocity))
        xs, ys = points[second], points["V"]
    else:
        name = state or (_model_output_state(config) if config is not None else None)
        columns = [c for c in frame.columns if c.startswith("amp_")]
        if name is None:
            name = columns[0][4:]
        column = f"amp_{name}"
        if column not in frame.columns:
            states = [c[4:] for c in columns]
            raise ConfigError(
                f"--state {name!r}: not a state of the table{did_you_mean(name, states)}"
            )
        rest = frame[frame["kind"] == "equilibrium"].sort_values("V")
        for stab, style in (("stable", "-"), ("unstable", "--")):
            y = np.where(rest["stability"] == stab, 0.0, np.nan)
            ax.plot(rest["V"], y, style, color="0.3", lw=2.0)
        handles += [Line2D([], [], color="0.3", ls="-", lw=2, label="rest, stable"),
                    Line2D([], [], color="0.3", ls="--", lw=2, label="rest, unstable")]  # fmt: skip
        cycles = frame[(frame["kind"] == "cycle") & (labels == "")]
        for k, (b, branch) in enumerate(cycles.groupby("branch")):
            colour = f"C{k % 10}"
            for stab, style in (("stable", "-"), ("unstable", "--")):
                y = np.where(branch["stability"] == stab, branch[column], np.nan)
                ax.plot(branch["V"], y, style, color=colour, lw=1.6)
            handles.append(Line2D([], [], color=colour, label=f"cycle branch {b}"))
        handles += [Line2D([], [], color="k", ls="-", label="cycle, stable"),
                    Line2D([], [], color="k", ls="--", label="cycle, unstable")]  # fmt: skip
        points = frame[labels != ""]
        xs, ys = points["V"], points[column].where(points["kind"] != "equilibrium", 0.0)
        ax.set_xlabel(with_unit("taxi velocity V", velocity))
        amplitude = f"amplitude of {_plain(name)}"
        state_unit = units.of_state(name)
        ax.set_ylabel(
            f"{amplitude} ({_plain(state_unit)}, half of peak-to-peak)"
            if state_unit
            else f"{amplitude} (half of peak-to-peak)"
        )
    shown = set()
    for x, y, label in zip(xs, ys, labels[points.index], strict=True):
        marker, meaning = SPECIAL_POINTS.get(label, ("x", label))
        ax.plot([x], [y], marker, color="k", ms=8, mfc="white", zorder=5)
        ax.annotate(label, (x, y), textcoords="offset points", xytext=(6, 6), fontsize=9)
        if label not in shown:
            shown.add(label)
            handles.append(
                Line2D([], [], marker=marker, ls="", color="k", mfc="white", label=meaning)
            )
    title = config.name if config is not None and config.name else "bifurcation diagram"
    ax.set_title(_plain(title))
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles, fontsize=8, loc="best")
    return fig
