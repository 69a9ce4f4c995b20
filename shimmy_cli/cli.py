"""The ``shimmy`` command line. Thin: it parses, calls the library and prints.

Data (tables, ``--json``) go to stdout, messages to stderr. Exit codes: 0 success, 1 runtime
failure, 2 bad argument or config. ``--debug`` shows the traceback that is otherwise hidden.
Heavy modules are imported inside the commands so that ``shimmy --version`` starts fast.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from shimmy_cli import __version__
from shimmy_cli.errors import ShimmyError

app = typer.Typer(
    name="shimmy",
    help="Predict landing-gear wheel shimmy: critical speeds and limit-cycle amplitudes.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

T = TypeVar("T")
_state = {"debug": False}

ConfigArg = Annotated[
    Path, typer.Argument(help="Gear config file (.toml, .yaml or .yml).", show_default=False)
]
DebugOpt = Annotated[bool, typer.Option("--debug", help="Show tracebacks of errors.")]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"shimmy {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
    debug: DebugOpt = False,
) -> None:
    _state["debug"] = debug


def _fail(message: str, code: int) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


def _guarded(debug: bool, work: Callable[[], T]) -> T:
    """Run ``work``, turning shimmy's errors into a message and exit code (2 bad input, 1 runtime)."""
    debug = debug or _state["debug"]
    try:
        return work()
    except ShimmyError as exc:
        if debug:
            raise
        raise _fail(str(exc), exc.exit_code) from None
    except (typer.Exit, typer.Abort, KeyboardInterrupt):
        raise
    except Exception as exc:
        if debug:
            raise
        raise _fail(
            f"internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)", 1
        ) from None


@app.command("critical-speed")
def critical_speed(
    config: ConfigArg,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print one JSON object to stdout instead of tables.")
    ] = False,
    debug: DebugOpt = False,
) -> None:
    """Find every speed where the gear loses or regains stability, with its limit-cycle data."""

    def work() -> dict[str, Any]:
        from shimmy_cli.config import load_config
        from shimmy_cli.critical_speed import critical_speed_report
        from shimmy_cli.model import build_model

        cfg = load_config(config)
        settings = cfg.critical_speed
        report = critical_speed_report(
            build_model(cfg.model), tuple(settings.velocity_range), settings.grid_points
        )
        return {"config": str(config), "name": cfg.name, "model": cfg.model.kind, **report}

    report = _guarded(debug, work)
    if as_json:
        sys.stdout.write(json.dumps(report) + "\n")
        return
    _print_crossings(report)


def _print_crossings(report: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    out = Console()
    lo, hi = report["velocity_range"]
    title = f"{report['name'] or report['config']} ({report['model']}), V in [{lo:g}, {hi:g}]"
    crossings = report["crossings"]
    if not crossings:
        out.print(f"{title}: no crossing of the stability boundary in this range.")
        return
    table = Table(title=f"Stability-boundary crossings: {title}", title_justify="left")
    table.add_column("quantity")
    for i in range(len(crossings)):
        table.add_column(f"#{i + 1}", justify="right")

    def z(pair: list[float] | None) -> str:
        return "-" if pair is None else f"{pair[0]:.5g}{'+-'[pair[1] < 0]}{abs(pair[1]):.5g}i"

    def num(x: float | None, fmt: str = ".6g") -> str:
        return "-" if x is None else format(x, fmt)

    rows: list[tuple[str, Callable[[dict[str, Any]], str]]] = [
        ("V0", lambda c: num(c["V0"], ".8g")),
        ("Omega0 (rad/s)", lambda c: num(c["omega0"])),
        ("frequency (Hz)", lambda c: num(c["frequency_hz"])),
        ("kind", lambda c: c["kind"]),
        ("direction", lambda c: c["direction"]),
        ("criticality", lambda c: c["criticality"] or "-"),
        ("cycle side of V0", lambda c: c["cycle_side"] or "-"),
        ("alpha (Eq. 23)", lambda c: z(c["alpha"])),
        ("beta/V1 (Eq. 21)", lambda c: z(c["beta_per_velocity"])),
        ("gamma (Eq. 22)", lambda c: z(c["gamma"])),
        ("dOmega/dV (Eq. 33)", lambda c: num(c["frequency_slope"])),
    ]
    for state in report["states"]:
        rows.append(
            (
                f"d|{state}|/d|V-V0|",
                lambda c, s=state: (
                    "-" if c["amplitude_slope"] is None else num(c["amplitude_slope"][s])
                ),
            )
        )
    for label, cell in rows:
        table.add_row(label, *(cell(c) for c in crossings))
    out.print(table)
    out.print(
        f"C_d = {report['damper_coefficient']:g}; amplitudes are half of peak-to-peak and scale as "
        "1/C_d; alpha and gamma use u scaled to 1 in the output state and v to 1 in its first entry."
    )


def main() -> None:
    """Console-script entry point."""
    app()
