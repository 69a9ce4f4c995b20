"""The ``shimmy`` command line. Thin: it parses, calls the library and prints.

Data (tables, ``--json``) go to stdout, messages to stderr. Exit codes: 0 success, 1 runtime
failure, 2 bad argument or config. ``--debug`` shows the traceback that is otherwise hidden.
Heavy modules are imported inside the commands so that ``shimmy --version`` starts fast.
"""

from __future__ import annotations

import codecs
import contextlib
import errno
import io
import json
import math
import os
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any, TypeVar

from shimmy_cli.command_line import (
    COMMANDS,
    PROGRAM,
    Argument,
    Option,
    UsageError,
    answer_completion,
    command,
    completion_script,
    echo,
    install_completion,
    parse,
    parse_root,
    root_help,
)
from shimmy_cli.errors import ShimmyError
from shimmy_cli.io.messages import one_line, shown_path
from shimmy_cli.version import __version__

T = TypeVar("T")
DebugOpt = Annotated[bool, Option("--debug", help="Show tracebacks of errors.")]
ConfigArg = Annotated[Path, Argument(help="Gear config file (.toml, .yaml or .yml).")]
_state = {"debug": False}


# Values completion offers, from the modules that own them; read when a command's
# annotations are (it runs, shows its help or completes), not at start-up.
def _formats() -> tuple[str, ...]:
    from shimmy_cli.io.table import FORMATS

    return tuple(FORMATS.values())


def _starter_kinds() -> tuple[str, ...]:
    from shimmy_cli.io.starter import STARTERS

    return tuple(STARTERS)


class _Exit(Exception):
    """End the command with ``code`` (its message, if any, is printed already)."""

    def __init__(self, code: int = 0) -> None:
        super().__init__(code)
        self.exit_code = code


def _finite(value: Any) -> Any:
    """JSON-ready: a number that is not finite (an overflowed slope) becomes null."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _fail(message: str, code: int) -> _Exit:
    echo(f"error: {message}", err=True)
    return _Exit(code)


def _guarded(debug: bool, work: Callable[[], T], interrupts: bool = True) -> T:
    """Run ``work``, turning shimmy's errors into a message and exit code (2 bad input, 1 runtime).

    Ctrl-C becomes exit 130 with a one-line message; ``interrupts=False`` lets the caller
    handle it (the sweep, which keeps its finished batches)."""
    debug = debug or _state["debug"]
    try:
        if debug:
            return work()
        with warnings.catch_warnings():
            # overflow in a diverging point or a degenerate input: the statuses and messages
            # say what it means; numpy's own warnings would only add noise on stderr
            warnings.simplefilter("ignore", RuntimeWarning)
            return work()
    except ShimmyError as exc:
        if debug:
            raise
        raise _fail(str(exc), exc.exit_code) from None
    except KeyboardInterrupt:
        if debug or not interrupts:
            raise
        raise _fail("interrupted; nothing was written", 130) from None
    except _Exit:
        raise
    except Exception as exc:
        if debug:
            raise
        interrupt = _interrupt_behind(exc)
        if interrupt is not None:  # a library's clean-up failed while Ctrl-C unwound through it
            if not interrupts:
                raise interrupt from None
            raise _fail("interrupted; nothing was written", 130) from None
        raise _fail(
            f"internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)", 1
        ) from None


@command("critical-speed")
def critical_speed(
    config: ConfigArg,
    as_json: Annotated[
        bool, Option("--json", help="Print one JSON object to stdout instead of tables.")
    ] = False,
    verify: Annotated[
        bool,
        Option("--verify", help="Check each criticality by shooting just on the cycle side of V0."),
    ] = False,
    output: Annotated[
        Path | None,
        Option(
            "-o",
            "--output",
            help="With [sweep.parameters] or [sweep.samples]: write the stability chart (.parquet/.csv).",
        ),
    ] = None,
    debug: DebugOpt = False,
) -> None:
    """Find every speed where the gear loses or regains stability, with its limit-cycle data.

    With parameter axes or samples in the config: a stability chart, V0 and criticality for
    every combination and crossing."""

    def work() -> Any:
        from shimmy_cli.api import chart_metadata, critical_speed_report
        from shimmy_cli.errors import ConfigError
        from shimmy_cli.io.units import model_units
        from shimmy_cli.models.build import load_model
        from shimmy_cli.studies.critical_speed import stability_chart
        from shimmy_cli.studies.parameters import models_for, parameter_sets

        cfg, model = load_model(config)
        settings = cfg.critical_speed
        vrange = tuple(settings.velocity_range)
        source = shown_path(config)  # the messages' name for it
        sets = parameter_sets(cfg, source, sweep_table=False)
        if sets is None:
            if output is not None:
                raise ConfigError(
                    "-o: a stability chart needs [sweep.parameters] or [sweep.samples]; "
                    "without them use --json"
                )
            return critical_speed_report(
                cfg, model, str(config), vrange, settings.grid_points, verify
            )
        target = None
        if output is not None:  # only then the table writer (hashlib, the atomic writes)
            from shimmy_cli.io.table import resolve_output

            target = resolve_output(output)
        models = models_for(cfg, sets, source)
        chart = stability_chart(models, sets.names, sets.values, vrange, settings.grid_points)
        if target is not None:
            from shimmy_cli.io.table import write_table

            write_table(chart, target[0], target[1], chart_metadata(cfg, sets, chart.columns))
        return chart, sets, target, model_units(cfg)

    result = _guarded(debug, work)
    if isinstance(result, dict):
        if as_json:
            sys.stdout.write(json.dumps(_finite(result), allow_nan=False) + "\n")
            return
        _print_crossings(result)
        return
    chart, sets, target, units = result
    if as_json:
        records = json.loads(chart.to_json(orient="records", double_precision=15))
        out = {"config": str(config), "parameters": list(sets.names), "chart": records,
               "units": units.as_dict()}  # fmt: skip
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        _print_chart(chart, sets, units)
    if target is not None:
        echo(f"wrote {len(chart)} rows to {target[0]}", err=True)


def _table_units(cfg: Any, columns: Any) -> dict[str, Any] | None:
    from shimmy_cli.api import table_units

    return table_units(cfg, columns)


def _print_chart(chart: Any, sets: Any, units: Any, limit: int = 40) -> None:
    from rich.table import Table

    from shimmy_cli.io.units import with_unit

    kind = "samples" if sets.sampled else "combinations"
    table = Table(title=f"Stability chart: {len(sets)} parameter {kind}", title_justify="left")
    columns = [*sets.names, "crossing", "V0", "frequency_hz", "kind", "direction", "criticality"]
    headers = {"V0": with_unit("V0", units.velocity), "frequency_hz": "frequency (Hz)"}
    for c in columns:
        table.add_column(headers.get(c, c), justify="right", overflow="fold")
    for _, row in chart.head(limit).iterrows():
        table.add_row(
            *(
                "-"
                if row[c] is None or row[c] != row[c]
                else f"{row[c]:.6g}"
                if isinstance(row[c], float)
                else str(row[c])
                for c in columns
            )
        )
    out = _console()
    out.print(table)
    if len(chart) > limit:
        out.print(f"... {len(chart) - limit} more rows: use -o chart.parquet or --json for all")


@command("sweep")
def sweep(
    config: ConfigArg,
    output: Annotated[
        Path | None,
        Option(
            "-o",
            "--output",
            help="Table to write (.parquet or .csv); default ./<config stem>.parquet.",
        ),
    ] = None,
    fmt: Annotated[
        str | None,
        Option("--format", choices=_formats(), help="parquet or csv (default: from the suffix)."),
    ] = None,
    workers: Annotated[
        int | None,
        Option(
            "--workers",
            min=1,
            help="Workers for the time domain: processes, or threads where it runs in one "
            "process (default: CPUs available).",
        ),
    ] = None,
    methods: Annotated[
        str | None,
        Option(
            "--methods",
            help="Comma-separated: perturbation,harmonic_balance,time_domain,shooting.",
        ),
    ] = None,
    resume: Annotated[
        bool,
        Option("--resume", help="Reuse the finished batches of an interrupted run."),
    ] = False,
    scheduler: Annotated[
        str | None,
        Option(
            "--scheduler", help="Run the time-domain batches on a Dask cluster (tcp://host:8786)."
        ),
    ] = None,
    strict: Annotated[
        bool,
        Option("--strict", help="Exit 1 if any point ends not_converged or diverged."),
    ] = False,
    quiet: Annotated[bool, Option("--quiet", "-q", help="No progress and no summary.")] = False,
    debug: DebugOpt = False,
) -> None:
    """Sweep the config's V x C_d grid with every method and write an amplitude-vs-V table."""
    import time

    source = shown_path(config)  # the messages' name for it

    def work() -> tuple[Any, ...]:
        from shimmy_cli.io.config import check_methods
        from shimmy_cli.io.table import resolve_output
        from shimmy_cli.models.build import load_model
        from shimmy_cli.studies.sweep import default_workers, plan_sweep

        cfg, model = load_model(config)
        out, out_fmt = resolve_output(output or Path(config.stem + ".parquet"), fmt)
        _refuse_overwriting_input(out, config)
        chosen = (
            check_methods((m.strip() for m in methods.split(",") if m.strip()), "--methods")
            if methods is not None
            else None
        )
        from shimmy_cli.studies.parameters import models_for, parameter_sets

        sets = parameter_sets(cfg, source)
        models = models_for(cfg, sets, source) if sets is not None else [model]
        plan = plan_sweep(cfg, models[0], chosen, source=source, scheduler=scheduler)
        if scheduler is not None and "time_domain" not in plan.methods:
            from shimmy_cli.studies.sweep import check_scheduler_address

            check_scheduler_address(scheduler)  # a bad address is refused even if unused
        if plan.scheduler is not None and "time_domain" in plan.methods:
            from shimmy_cli.studies.sweep import dask_client

            dask_client(plan.scheduler).close()  # reachable, and dask installed: say so now
        return cfg, models, sets, chosen, plan, out, out_fmt, workers or default_workers()

    cfg, models, sets, chosen, plan, out, out_fmt, n_workers = _guarded(debug, work)
    model = models[0]

    def open_checkpoints() -> Any:
        from shimmy_cli.io.checkpoint import Checkpoint, partial_directory, sweep_key
        from shimmy_cli.solvers.time_domain import STATUSES

        partial = partial_directory(out)
        key = sweep_key(models, plan)
        return partial, Checkpoint(partial, key, resume, models[0].n_states, STATUSES)

    partial, checkpoint = (
        _guarded(debug, open_checkpoints) if "time_domain" in plan.methods else (None, None)
    )
    reused = len(list(partial.rglob("batch_*.npz"))) if partial is not None and resume else 0
    if resume and not quiet:
        if reused:
            echo(f"resuming: {reused} finished batches in {partial}", err=True)
        elif partial is None:  # only the time domain keeps batches
            echo("--resume: nothing to resume (only the time domain keeps batches)", err=True)
        else:
            echo(f"--resume: no finished batches in {partial}; starting from the first", err=True)
    start = time.perf_counter()
    with _signals_stop_the_run():  # until the table is written, SIGTERM is Ctrl-C
        try:
            points = plan.n_points * len(models)
            with _ProgressReporter(quiet, points, len(plan.methods)) as progress:

                def run() -> Any:
                    from shimmy_cli.studies.sweep import run_study, run_sweep

                    if sets is None:
                        return run_sweep(model, plan, n_workers, progress, checkpoint)
                    return run_study(
                        cfg, models, sets.names, sets.values, n_workers, chosen, source,
                        progress, checkpoint, plan.scheduler,
                    )  # fmt: skip

                frame = _guarded(debug, run, interrupts=False)
        except KeyboardInterrupt as exc:
            code, name = _signal_code(exc)
            kept = (
                f"{len(list(partial.rglob('batch_*.npz')))} finished batches are kept in {partial}; "
                if partial is not None and partial.exists()
                else ""
            )
            import shlex

            args = shlex.join(
                sys.argv[1:] if "--resume" in sys.argv else [*sys.argv[1:], "--resume"]
            )
            echo(
                f"interrupted ({name}): {kept}nothing was written to {out}. Resume with: shimmy {args}",
                err=True,
            )
            raise _Exit(code) from None
        wall = time.perf_counter() - start

        def save() -> Path:
            from shimmy_cli.api import sweep_metadata
            from shimmy_cli.io.table import write_table

            metadata = sweep_metadata(cfg, model, plan, frame, str(config), n_workers)
            return write_table(frame, out, out_fmt, metadata)

        # the checkpoints go only once the table is whole
        written = _written_whole(
            debug, save, len(frame), out, checkpoint.remove if checkpoint is not None else None
        )
    failed = int(frame.status.isin(["not_converged", "diverged"]).sum())
    from shimmy_cli.io.units import model_units

    velocity = model_units(cfg).velocity
    if not quiet:
        used = frame.attrs.get("processes", 1)
        where = f"{used} worker processes" if used > 1 else "in-process"
        if plan.scheduler is not None and "time_domain" in plan.methods:
            where = f"time domain on the Dask cluster at {plan.scheduler}"
        counts = frame.groupby(["method", "status"]).size()
        lines = [
            f"  {meth:<17} " + ", ".join(f"{st} {n}" for st, n in counts[meth].items())
            for meth in plan.methods
        ]
        study = (
            f" x {len(sets)} parameter {'samples' if sets.sampled else 'combinations'}"
            if sets
            else ""
        )
        echo(
            f"swept {plan.velocities.size} velocities x {plan.damper_coefficients.size} C_d"
            f"{study} = {plan.n_points * len(models)} points with {', '.join(plan.methods)} "
            f"({plan.n_points * len(models) * len(plan.methods)} runs) in {wall:.2f} s "
            f"({where}); table rows by status:\n"
            + "\n".join(lines)
            + "".join(f"\nfold: {_fold_text(f, velocity)}" for f in frame.attrs.get("folds", []))
            + f"\nwrote {len(frame)} rows to {written}",
            err=True,
        )
    if strict and failed:
        echo(f"--strict: {failed} rows are not_converged or diverged", err=True)
        raise _Exit(1)


def _refuse_overwriting_input(out: Path, *inputs: Path) -> None:
    """An output path that is one of the command's inputs would destroy it: refuse."""
    from shimmy_cli.errors import ConfigError

    for source in inputs:
        try:
            same = out.exists() and source.exists() and out.samefile(source)
        except OSError:
            same = False
        if same or out.resolve() == source.resolve():
            raise ConfigError(
                f"-o {out}: is the input {source} itself; writing there would replace it. "
                "Give another output path"
            )


def _fold_text(fold: Any, velocity: str | None = None) -> str:
    """A fold of the summary: (lo, hi), or for a study {"parameters": ..., "between": (lo, hi)};
    ``velocity`` is the velocity unit, if known."""
    unit = f" {velocity}" if velocity else ""
    if isinstance(fold, dict):
        where = ", ".join(f"{k} = {v:g}" for k, v in fold["parameters"].items())
        lo, hi = fold["between"]
        return f"a stable and an unstable cycle meet between V = {lo:g} and {hi:g}{unit} at {where}"
    lo, hi = fold
    return f"a stable and an unstable cycle meet between V = {lo:g} and {hi:g}{unit}"


def _diagram_written(
    debug: bool, run: Callable[[], tuple[Any, ...]], cfg: Any, out: Path, out_fmt: str,
    config: Path, start: float,
) -> tuple[Any, ...]:  # fmt: skip
    """``shimmy continue``'s diagram computed and written, a signal meanwhile ending it with
    the sweep's codes and nothing at ``out`` unless the table is whole."""
    import time

    try:
        frame, special, used = _guarded(debug, run, interrupts=False)
    except KeyboardInterrupt as exc:
        code, name = _signal_code(exc)
        echo(f"interrupted ({name}): nothing was written to {out}", err=True)
        raise _Exit(code) from None
    wall = time.perf_counter() - start

    def save() -> Path:
        import numpy
        import scipy

        from shimmy_cli.io.table import write_table

        metadata = {
            "table": "continuation",
            "shimmy_version": __version__,
            "numpy_version": numpy.__version__,
            "scipy_version": scipy.__version__,
            "config_file": str(config),
            "config": cfg.model_dump(mode="json"),
            **used,
            "special_points": special,
            "units": _table_units(cfg, frame.columns),
        }
        return write_table(frame, out, out_fmt, metadata)

    return frame, special, used, wall, _written_whole(debug, save, len(frame), out)


@contextlib.contextmanager
def _signals_stop_the_run() -> Iterator[None]:
    """Within the block SIGTERM and SIGINT raise (``_Terminated``, KeyboardInterrupt), the
    last one remembered for the exit code, and again until taken (SIGALRM times it);
    outside the main thread, where handlers cannot be set, the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _last_signal.clear()
    # a handler installed outside Python reads as None and could not be put back: leave it
    ours = {signal.SIGTERM: _interrupt, signal.SIGINT: _interrupt}
    if _RETRIES:
        ours[signal.SIGALRM] = _stop_again
    previous = {sig: handler for sig in ours if (handler := signal.getsignal(sig)) is not None}
    for sig in previous:
        signal.signal(sig, ours[sig])
    hook = sys.unraisablehook
    sys.unraisablehook = _stops_dropped_quietly(hook)
    try:
        yield
    finally:
        if _RETRIES:
            signal.setitimer(signal.ITIMER_REAL, 0)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        sys.unraisablehook = hook


def _stops_dropped_quietly(hook: Callable[[Any], None]) -> Callable[[Any], None]:
    """``hook`` but for a stop (KeyboardInterrupt) that Python drops where it cannot be raised,
    an import's module lock say: it is raised again (_STOP_RETRY), so its "Exception ignored"
    traceback would only break the one-message rule (seen on CI, 2026-12-18)."""

    def quiet(unraisable: Any) -> None:
        if not isinstance(unraisable.exc_value, KeyboardInterrupt):
            hook(unraisable)

    return quiet


def _written_whole(
    debug: bool, save: Callable[[], Path], rows: int, out: Path,
    then: Callable[[], None] | None = None,
) -> Path:  # fmt: skip
    """``save()`` (and ``then()``) with SIGINT and SIGTERM held until the table is whole: a
    signal meanwhile finishes it, then exits with the signal's code, saying so."""
    from shimmy_cli.io.atomic import signals_deferred

    finished: list[Path] = []
    try:
        with signals_deferred():
            finished.append(_guarded(debug, save))
            if then is not None:
                then()
    except KeyboardInterrupt as exc:
        code, name = _signal_code(exc)
        done = (
            f"the table was complete: wrote {rows} rows to {finished[0]}"
            if finished
            else f"nothing was written to {out}"
        )
        echo(f"interrupted ({name}) while writing the table; {done}", err=True)
        raise _Exit(code) from None
    return finished[0]


def _interrupt_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt an exception was raised while handling, if any."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__context__
    return None


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that a sweep stops as on Ctrl-C (exit 143)."""


#: The signals a sweep received, in order: the last one names the exit code and message.
_last_signal: list[int] = []


#: Seconds after which a stop is raised again until the run has taken it: a KeyboardInterrupt
#: raised inside a weakref callback or a finalizer (an import's module lock) is dropped.
_STOP_RETRY = 0.5
_RETRIES = hasattr(signal, "setitimer")


def _stop(signum: int) -> None:
    """Raise the stop of signal ``signum``, and again every _STOP_RETRY s until it is taken
    (:func:`_signal_code` says it is)."""
    if _RETRIES:
        signal.setitimer(signal.ITIMER_REAL, _STOP_RETRY)
    raise _Terminated() if signum == signal.SIGTERM else KeyboardInterrupt


def _interrupt(signum: int, frame: object) -> None:  # SIGINT and SIGTERM, the last remembered
    _last_signal.append(signum)
    _stop(signum)


def _stop_again(signum: int, frame: object) -> None:  # SIGALRM: the stop not taken yet
    if _last_signal:
        _stop(_last_signal[-1])


def _signal_code(exc: BaseException) -> tuple[int, str]:
    """Exit code and name of the signal that stopped a sweep: the last one received (SIGINT
    then SIGTERM exits 143 and says SIGTERM). The stop is taken: it is not raised again."""
    if _RETRIES:
        signal.setitimer(signal.ITIMER_REAL, 0)
    last = _last_signal[-1] if _last_signal else None
    if last is None:
        last = signal.SIGTERM if isinstance(exc, _Terminated) else signal.SIGINT
    return (143, "SIGTERM") if last == signal.SIGTERM else (130, "SIGINT")


class _ProgressReporter:
    """Progress on stderr: a rich bar on a terminal, plain lines otherwise, nothing if quiet.

    It counts runs, one method at one grid point (``points`` x ``methods`` of them), as the
    summary counts points (grid points) and rows (table rows): one word, one meaning."""

    def __init__(self, quiet: bool, points: int, methods: int) -> None:
        self.quiet, self.points, self.methods = quiet, points, methods
        self.total = points * methods
        self.bar: Any = None
        self.started = self.last_line = 0.0

    def __enter__(self) -> Callable[[int, int], None] | None:
        import time

        if self.quiet:
            return None
        if sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TaskProgressColumn,
                TimeRemainingColumn,
            )

            self.bar = Progress(
                "[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                TaskProgressColumn(), TimeRemainingColumn(), console=Console(stderr=True),
            )  # fmt: skip
            self.bar.start()
            what = f"sweep: {self.points} points x {self.methods} methods, runs"
            task = self.bar.add_task(what, total=self.total)
            return lambda done, total: self.bar.update(task, completed=done, total=total)
        self.started = time.monotonic()

        def plain(done: int, total: int) -> None:
            now = time.monotonic()
            if done == total or now - self.last_line >= 5.0:
                self.last_line = now
                rate = done / max(now - self.started, 1e-9)
                echo(
                    f"progress: {done}/{total} runs ({self.points} points x {self.methods} "
                    f"methods; {rate:.0f} runs/s)",
                    err=True,
                )

        return plain

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.stop()


@command("continue")
def continue_branches(
    config: ConfigArg,
    output: Annotated[
        Path | None,
        Option(
            "-o",
            "--output",
            help="Table to write (.parquet or .csv); default: <config>_diagram.parquet.",
        ),
    ] = None,
    second: Annotated[
        str | None,
        Option("--second", help="A model parameter: the Hopf and fold curves in (p, V)."),
    ] = None,
    second_range: Annotated[
        str | None, Option("--second-range", help="low,high of the second parameter.")
    ] = None,
    fmt: Annotated[
        str | None,
        Option("--format", choices=_formats(), help="parquet or csv (default: from the suffix)."),
    ] = None,
    quiet: Annotated[bool, Option("--quiet", "-q", help="No summary.")] = False,
    debug: DebugOpt = False,
) -> None:
    """Bifurcation diagram: the rest state, the cycle branches from every Hopf point traced
    through their folds, special points (HB, LP, BP, NS, PD) located; with --second, the Hopf
    curve, its GH points and the fold curve in (p, V)."""
    import time

    def work() -> tuple[Any, ...]:
        from shimmy_cli.errors import ConfigError
        from shimmy_cli.io.table import resolve_output
        from shimmy_cli.models.build import load_model

        cfg, model = load_model(config)
        out, out_fmt = resolve_output(output or Path(config.stem + "_diagram.parquet"), fmt)
        _refuse_overwriting_input(out, config)
        pair = None
        if second_range is not None:
            try:
                pair = tuple(float(x) for x in second_range.split(","))
            except ValueError:
                pair = ()
            if len(pair) != 2 or not pair[0] < pair[1] or not math.isfinite(pair[1] - pair[0]):
                raise ConfigError(
                    f"--second-range {second_range!r}: expected finite low,high with low < high"
                )
        return cfg, model, out, out_fmt, pair

    cfg, model, out, out_fmt, pair = _guarded(debug, work)
    start = time.perf_counter()

    def run() -> tuple[Any, ...]:
        from shimmy_cli.studies.diagram import diagram_table

        return diagram_table(cfg, model, shown_path(config), second, pair)

    with _signals_stop_the_run():  # as for sweeps: SIGTERM stops it as Ctrl-C does
        frame, special, used, wall, written = _diagram_written(
            debug, run, cfg, out, out_fmt, config, start
        )
    if not quiet:
        from shimmy_cli.io.units import model_units

        unit = f" {model_units(cfg).velocity}" if model_units(cfg).velocity else ""
        lines = [f"{len(frame)} points on {frame['branch'].nunique()} branches in {wall:.2f} s"]
        for s in special:
            at = f"{used['second']} = {s[used['second']]:.8g}, " if used.get("second") else ""
            why = f" ({s['reason']})" if s.get("reason") else ""
            lines.append(f"  {s['label']:<3} branch {s['branch']}: {at}V = {s['V']:.8g}{unit}{why}")
        # a special point's own row is told above: a fold bracketed but not located
        failed = frame[
            (frame["status"] != "ok") & ~(frame["label"].isin(["LP"]) & (frame["kind"] == "cycle"))
        ]
        for _, r in failed.iterrows():
            if math.isnan(r["V"]) and used.get("second"):  # a Hopf or fold point not found
                at = f"{r['kind']} at {used['second']} = {r[used['second']]:.6g}"
                lines.append(f"  branch {r['branch']}: no {at}: {r['reason']}")
            else:
                lines.append(
                    f"  branch {r['branch']} stops at V = {r['V']:.6g}{unit}: {r['reason']}"
                )
        lines.append(f"wrote {len(frame)} rows to {written}")
        echo("\n".join(lines), err=True)


@command("simulate")
def simulate(
    config: ConfigArg,
    velocity: Annotated[
        float,
        Option(
            "--velocity", help="Taxi velocity V in model units (in/s for [units] length = 'in')."
        ),
    ],
    cd: Annotated[
        float | None, Option("--cd", help="Damper coefficient C_d (default: the model's).")
    ] = None,
    duration: Annotated[
        float, Option("--duration", help="Simulated time of the history, s.")
    ] = 5.0,
    output: Annotated[
        Path | None,
        Option("-o", "--output", help="History table (.parquet or .csv): t and every state."),
    ] = None,
    plot: Annotated[
        Path | None,
        Option("--plot", help="Picture of the states and a phase portrait (.png/.svg/.pdf)."),
    ] = None,
    as_json: Annotated[
        bool, Option("--json", help="Print one JSON object to stdout instead of text.")
    ] = False,
    debug: DebugOpt = False,
) -> None:
    """One time history at one velocity, with its settled amplitude and frequency."""

    def work() -> tuple[Any, ...]:
        import numpy as np

        from shimmy_cli.errors import ConfigError
        from shimmy_cli.io.table import check_destination, resolve_output
        from shimmy_cli.models.build import load_model
        from shimmy_cli.solvers.time_domain import integrate_to_cycle, time_history
        from shimmy_cli.studies.sweep import (
            initial_states,
            resolve_initial_state,
            time_domain_settings,
        )

        cfg, model = load_model(config)
        if cd is not None and model.swept_damper is None:
            raise ConfigError("--cd: the model has no damper whose coefficient C_d could be set")
        c_d = model.damper_coefficient if cd is None else cd
        from shimmy_cli.io.config import MAX_VELOCITY

        if not (np.isfinite(velocity) and velocity >= 0):
            raise ConfigError(f"--velocity: expected a finite velocity >= 0, got {velocity}")
        if velocity > MAX_VELOCITY:
            raise ConfigError(f"--velocity: at most {MAX_VELOCITY:g}, got {velocity:.6g}")
        if c_d is not None and not (np.isfinite(c_d) and c_d > 0):
            raise ConfigError(f"--cd: expected a damper coefficient > 0, got {c_d}")
        if not (np.isfinite(duration) and duration > 0):
            raise ConfigError(f"--duration: expected a simulated time > 0 s, got {duration}")
        out = resolve_output(output) if output is not None else None
        if out is not None and "t" in model.states:  # the history's first column is t
            raise ConfigError(
                f"{shown_path(config)}: model.states: 't' is the time column of the history "
                "-o writes; rename the state"
            )
        if plot is not None:
            from shimmy_cli.plotting import require_matplotlib

            require_matplotlib("--plot")  # before the simulation, not after it
            if plot.suffix.lower() not in {".png", ".svg", ".pdf"}:
                raise ConfigError(f"--plot {plot}: expected a .png, .svg or .pdf file")
            check_destination(plot, "history.png")
        spec = resolve_initial_state(cfg, model, shown_path(config))
        x0 = initial_states(
            model, spec, np.array([velocity]), np.array([np.nan if c_d is None else c_d])
        )[0]
        t, x = time_history(model, velocity, c_d, x0, duration)  # refuses a huge duration first
        # the settled cycle exactly as the sweep's time domain finds it at this point: with
        # damper_scaling it integrates at the model's C_d and scales by C_d_model / C_d
        scaling = cfg.time_domain.damper_scaling and model.only_swept_damper
        ref_cd = model.damper_coefficient if scaling else c_d
        cds = np.array([np.nan if ref_cd is None else ref_cd])
        ref_x0 = initial_states(model, spec, np.array([velocity]), cds)[0]
        settled = integrate_to_cycle(
            model, np.array([velocity]), None if ref_cd is None else cds, ref_x0,
            time_domain_settings(cfg),
        )  # fmt: skip
        overflowed = False
        if scaling:
            with np.errstate(over="ignore"):
                settled.amplitude[:] *= ref_cd / c_d
            overflowed = settled.status[0] == "ok" and not np.isfinite(settled.amplitude).all()
            if overflowed:  # past the largest double (C_d = 1e-310): no result, as in a sweep
                settled.status[:] = "not_converged"
                settled.amplitude[:] = np.nan
        return cfg, model, c_d, out, settled, t, x, overflowed

    cfg, model, c_d, out, settled, t, x, overflowed = _guarded(debug, work)
    from shimmy_cli.io.units import model_units, with_unit

    units = model_units(cfg)
    at = f"V = {with_unit(f'{velocity:g}', units.velocity, 'space')}" + (
        "" if c_d is None else f", C_d = {with_unit(f'{c_d:g}', units.damper_coefficient, 'space')}"
    )

    def save() -> None:
        import pandas as pd

        from shimmy_cli.io.table import write_table

        if out is not None:
            frame = pd.DataFrame({"t": t, **{s: x[:, i] for i, s in enumerate(model.states)}})
            meta = {"shimmy_version": __version__, "config": cfg.model_dump(mode="json"),
                    "velocity": velocity, "damper_coefficient": c_d,
                    "units": _table_units(cfg, frame.columns)}  # fmt: skip
            write_table(frame, out[0], out[1], meta)
        if plot is not None:
            from shimmy_cli.plotting import plot_history

            title = f"{cfg.name or config.stem}: {at}"
            phase = (model.output_state, model.damper_state)
            if phase[0] == phase[1]:
                phase = (model.damper_state, (model.damper_state + 1) % model.n_states)
            plot_history(
                t, x, list(model.states), plot, title=title, phase=phase, units=units.states
            )

    _guarded(debug, save)
    status = str(settled.status[0])
    omega = float(settled.omega[0])
    if as_json:
        ok = status == "ok"
        result = {
            "config": str(config),
            "name": cfg.name,
            "model": cfg.model.kind,
            "velocity": float(velocity),
            "damper_coefficient": None if c_d is None else float(c_d),
            "status": status,
            "reason": _OVERFLOW if overflowed else None,
            "simulated_time": float(settled.simulated_time[0]),
            "periods": float(settled.periods[0]),
            "omega": omega if ok else None,
            "frequency_hz": omega / (2 * math.pi) if ok else None,
            "amplitude": dict(zip(model.states, map(float, settled.amplitude[0]), strict=True))
            if ok or status == "no_cycle"
            else None,
            "duration": float(duration),
            "history": None if out is None else str(out[0]),
            "plot": None if plot is None else str(plot),
            "units": units.as_dict(),
        }
        sys.stdout.write(json.dumps(_finite(result), allow_nan=False) + "\n")
    else:
        lines = [f"{at}: {status} after {settled.simulated_time[0]:.3g} s"]
        if overflowed:
            lines.append(f"  {_OVERFLOW}")
        if status == "ok":
            lines.append(f"  frequency {omega:.6g} rad/s ({omega / (2 * math.pi):.6g} Hz)")
            lines += [
                f"  amplitude of {s}: {with_unit(f'{a:.6g}', units.of_state(s), 'space')}"
                for s, a in zip(model.states, settled.amplitude[0], strict=True)
            ]
        echo("\n".join(lines))
    # messages, as every other command's, on stderr
    if out is not None:
        echo(f"wrote {len(t)} samples of {duration:g} s to {out[0]}", err=True)
    if plot is not None:
        echo(f"wrote {plot}", err=True)


#: Why simulate has no result where the cycle's 1 / C_d scaling overflows.
_OVERFLOW = "its amplitude, scaled as 1 / C_d from the model's C_d, is past the largest double"


@command("init")
def init(
    kind: Annotated[
        str, Argument(help="nose-gear or state-space.", choices=_starter_kinds())
    ] = "nose-gear",
    output: Annotated[
        Path, Option("-o", "--output", help="Where to write the starter config.")
    ] = Path("gear.toml"),
    force: Annotated[bool, Option("--force", help="Overwrite an existing file.")] = False,
    debug: DebugOpt = False,
) -> None:
    """Write a commented starter config (the paper's example) that `shimmy sweep` runs as is."""

    def work() -> Path:
        from shimmy_cli.errors import ConfigError
        from shimmy_cli.io.config import did_you_mean
        from shimmy_cli.io.starter import STARTERS

        if kind not in STARTERS:
            raise ConfigError(
                f"unknown starter {kind!r}; expected nose-gear or state-space"
                f"{did_you_mean(kind, STARTERS)}"
            )
        if output.suffix.lower() != ".toml":
            raise ConfigError(
                f"{shown_path(output)}: the starter config is TOML; give a .toml file name"
            )
        from shimmy_cli.io.table import check_destination

        check_destination(output, "my_gear.toml")
        if output.exists() and not force:
            raise ConfigError(
                f"{shown_path(output)}: exists already; give another -o or add --force"
            )
        from shimmy_cli.io.atomic import atomic_path

        with atomic_path(output, "starter config") as tmp:
            tmp.write_text(STARTERS[kind], encoding="utf-8")
        return output

    written = _guarded(debug, work)
    echo(f"wrote {written}; try: shimmy validate {written} && shimmy sweep {written}", err=True)


@command("validate")
def validate(
    config: ConfigArg,
    workers: Annotated[
        int | None, Option("--workers", min=1, help="Workers the estimate assumes.")
    ] = None,
    debug: DebugOpt = False,
) -> None:
    """Check a config; print the model's matrices, the grid and a run-time estimate."""

    def work() -> tuple[Any, ...]:
        from shimmy_cli.models.build import load_model
        from shimmy_cli.studies.parameters import (
            VALIDATE_COMBINATIONS,
            models_for,
            parameter_sets,
        )
        from shimmy_cli.studies.sweep import (
            default_workers,
            estimate_study_time,
            plan_study,
            plan_sweep,
        )

        cfg, model = load_model(config)
        source = shown_path(config)  # the messages' name for it
        sets = parameter_sets(cfg, source)
        models = [model]
        checked = 0
        if sets is not None:  # a spread of the combinations must give valid models
            numbers = sets.spread(VALIDATE_COMBINATIONS)
            models = models_for(cfg, sets.take(numbers), source, numbers)
            checked = numbers.size
        plan = plan_sweep(cfg, model, source=source) if cfg.sweep is not None else None
        n_workers = workers or default_workers()
        estimate = None
        if plan is not None:  # a study's combinations share the time domain's batches
            plans = plan_study(cfg, models, source=source)
            whole = len(sets) if sets is not None else None
            estimate = estimate_study_time(models, plans, n_workers, whole)
        return cfg, model, plan, n_workers, estimate, sets, checked

    cfg, model, plan, n_workers, estimate, sets, checked = _guarded(debug, work)
    import numpy as np

    partial = sets is not None and checked < len(sets)  # a spread of the study was built
    kind = "" if sets is None else "samples" if sets.sampled else "combinations"

    with np.printoptions(precision=6, suppress=False, linewidth=100):
        lines = [
            f"{config}: valid ({cfg.model.kind} model, states {', '.join(model.states)})"
            + (f"; {checked:,} of its {len(sets):,} {kind} checked" if partial else ""),
            f"M =\n{model.mass}",
            f"K0 =\n{model.stiffness}",
            f"K1 =\n{model.stiffness_velocity}",
            *(_element_line(model, j) for j in range(len(model.elements))),
            f"output state {model.states[model.output_state]}"
            + (
                f"; the sweep's C_d is {model.elements[model.swept_damper].name}'s coefficient"
                if model.swept_damper is not None
                else "; no damper to sweep (no C_d axis)"
            ),
        ]
    if plan is None:
        lines.append("no [sweep] table: `shimmy critical-speed` runs, `shimmy sweep` needs one")
    else:
        from shimmy_cli.io.units import model_units

        units = model_units(cfg)
        v = plan.velocities
        span = f"[{v.min():g}, {v.max():g}]" + (f" {units.velocity}" if units.velocity else "")
        if plan.velocity_unit is not None:
            given = v / plan.velocity_factor
            span += f" ([{given.min():g}, {given.max():g}] {plan.velocity_unit})"
        study = ""
        if sets is not None:
            study = f" x {len(sets)} {kind} of {', '.join(sets.names)}"
        lines.append(
            f"sweep: {v.size} velocities in {span} x "
            f"{plan.damper_coefficients.size} C_d{study} = {plan.n_points * (len(sets) if sets else 1)} points; methods "
            f"{', '.join(plan.methods)}; estimated {estimate:.2g} s with {n_workers} worker"
            f"{'s' if n_workers > 1 else ''} (a rough guide)"
        )
    if partial:
        spread = (
            "each parameter's smallest and largest value"
            if sets.sampled
            else "every value of each parameter and the grid's corners"
        )
        lines.append(
            f"checked {checked:,} of the {len(sets):,} {kind} (evenly spread, with {spread}); "
            "`shimmy sweep` checks every one"
        )
    echo("\n".join(lines))


@command("plot")
def plot_table(
    table: Annotated[Path, Argument(help="A table from `shimmy sweep` (.parquet or .csv).")],
    output: Annotated[
        Path, Option("-o", "--output", help="Picture to write: .png, .svg or .pdf.")
    ] = Path("amplitude.png"),
    state: Annotated[
        str | None, Option("--state", help="State to plot (default: the output state).")
    ] = None,
    methods: Annotated[
        str | None, Option("--methods", help="Comma-separated methods (default: all).")
    ] = None,
    degrees: Annotated[bool, Option("--degrees", help="Amplitudes in degrees.")] = False,
    x: Annotated[
        str | None, Option("--x", help="Stability charts: the parameter on the x axis.")
    ] = None,
    y: Annotated[
        str | None,
        Option("--y", help="Stability charts: a second parameter (regions over two)."),
    ] = None,
    crossings: Annotated[
        str | None,
        Option(
            "--crossings",
            choices=CROSSINGS,
            help="Stability charts against one parameter: the crossings to draw, 'first' "
            "(crossing 0, each combination's lowest V0; the default), 'all', or indices such "
            "as 0,1.",
        ),
    ] = None,
    debug: DebugOpt = False,
) -> None:
    """Plot a sweep table (amplitude against V for every method and C_d) or a stability chart
    from `shimmy critical-speed -o` (V0 against a parameter, or regions over two)."""

    def work() -> Path:
        import pandas as pd

        from shimmy_cli.errors import ConfigError
        from shimmy_cli.io.table import read_metadata
        from shimmy_cli.plotting import require_matplotlib

        require_matplotlib("shimmy plot")
        source = shown_path(table)  # the messages' name for it
        if not table.is_file():
            raise ConfigError(f"{source}: table not found")
        suffix = table.suffix.lower()
        try:
            if suffix == ".parquet":
                frame, metadata = pd.read_parquet(table), read_metadata(table)
            elif suffix == ".csv":  # its provenance is in the sidecar <table>.json
                frame, metadata = pd.read_csv(table), read_metadata(table)
            else:
                raise ConfigError(f"{source}: expected a .parquet or .csv table from shimmy sweep")
        except ConfigError:
            raise
        except Exception as exc:
            raise ConfigError(
                f"{source}: cannot read the table ({type(exc).__name__}: {exc})"
            ) from None
        try:
            return _plot_frame(frame, metadata, output, state, methods, degrees, x, y, crossings)
        except ConfigError as exc:  # name the table the user gave
            text = str(exc)
            if text.startswith("the table: "):
                raise ConfigError(f"{source}: {text.removeprefix('the table: ')}") from None
            raise

    before = _file_identity(output)
    try:
        written = _guarded(debug, work, interrupts=False)
    except KeyboardInterrupt:
        if debug or _state["debug"]:
            raise
        # a picture is renamed into place whole: one that changed is this run's, complete
        changed = _file_identity(output) not in (before, None)
        done = f"the picture was complete: wrote {output}" if changed else "nothing was written"
        raise _fail(f"interrupted; {done}", 130) from None
    echo(f"wrote {written}", err=True)


def _plot_frame(
    frame: Any, metadata: dict, output: Path, state: str | None, methods: str | None,
    degrees: bool, x: str | None, y: str | None, crossings: str | None,
) -> Any:  # fmt: skip
    """The picture a table asks for: a stability chart, a diagram, or amplitude curves; an
    option the picture has no use for is refused, not ignored."""
    from shimmy_cli.errors import ConfigError
    from shimmy_cli.plotting import picture_of, plot_amplitudes, unused_options

    parameters, units = metadata.get("parameters"), metadata.get("units")
    if parameters is not None and not (
        isinstance(parameters, list) and all(isinstance(p, str) for p in parameters)
    ):
        raise ConfigError("the table: metadata 'parameters' is not a list of parameter names")
    if units is not None and not isinstance(units, dict):
        raise ConfigError("the table: metadata 'units' is not a mapping of quantity to unit")
    given = {"state": state, "methods": methods, "degrees": degrees or None, "x": x, "y": y,
             "crossings": crossings}  # fmt: skip
    kind = picture_of(frame, metadata)
    unused = unused_options(kind, given, "--")
    if unused:
        raise ConfigError(f"the table: {unused}")
    if kind == "a stability chart":
        from shimmy_cli.plotting import plot_chart

        return plot_chart(
            frame, output, parameters=list(parameters), x=x, y=y,
            sampled=bool(metadata.get("sampled")), velocity_unit=(units or {}).get("velocity"),
            crossings=_crossings_option("first" if crossings is None else crossings),
        )  # fmt: skip
    if kind == "a bifurcation diagram":
        from shimmy_cli.plotting import plot_diagram

        return plot_diagram(frame, output, metadata=metadata, state=state)
    chosen = None
    if methods is not None:
        chosen = [m.strip() for m in methods.split(",") if m.strip()]
        if not chosen:  # as sweep's --methods: an empty list is not "all"
            raise ConfigError(
                f"--methods {methods!r}: expected one or more methods, comma-separated"
            )
    return plot_amplitudes(
        frame, output, metadata=metadata or None, state=state, methods=chosen, degrees=degrees
    )


def _file_identity(path: Path) -> tuple[int, int, int] | None:
    """Which file is at ``path`` (inode, modification time, size), or None."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_ino, st.st_mtime_ns, st.st_size


#: What ``plot --crossings`` takes besides crossing indices.
CROSSINGS = ("first", "all")


def _crossings_option(text: str) -> str | list[int]:
    """``--crossings``: first, all, or comma-separated crossing indices."""
    from shimmy_cli.errors import ConfigError

    text = text.strip()
    if text in CROSSINGS:
        return text
    parts = [k.strip() for k in text.split(",")]
    if not all(k.isdigit() for k in parts):
        raise ConfigError(
            f"--crossings {text!r}: expected first, all, or crossing indices such as 0,1"
        )
    return [int(k) for k in parts]


def _element_line(model: Any, j: int) -> str:
    """One element of a model, as ``shimmy validate`` shows it."""
    e = model.elements[j]
    nz = [k for k in range(model.n_states) if e.input[k]]
    if len(nz) == 1 and e.input[nz[0]] == 1.0:
        s = model.states[nz[0]]
    else:
        s = " + ".join(f"{e.input[k]:g} {model.states[k]}" for k in nz)
    params = ", ".join(f"{k} = {v:g}" if not isinstance(v, str) else f"{k} = {v!r}"
                       for k, v in e.describe()["parameters"].items())  # fmt: skip
    return f"element {e.name}: {e.law} of s = {s} ({params}), d = {e.output}"


def _console() -> Any:
    """Where tables go: stdout, markup off (a config's name is shown as written). On a
    terminal rich fits the table to its width, folding cells that do not fit (never cutting
    them); into a pipe or file every line is as long as its content needs."""
    from rich.console import Console

    if sys.stdout.isatty():
        return Console(markup=False)
    return Console(markup=False, width=_PIPE_WIDTH, highlight=False)


#: Console width into a pipe or file: wide enough that no table is ever squeezed.
_PIPE_WIDTH = 100_000


def _print_crossings(report: dict[str, Any]) -> None:
    from rich.table import Table

    from shimmy_cli.io.units import with_unit

    units = report.get("units") or {}
    velocity = units.get("velocity")
    states = units.get("states") or {}

    def per_velocity(unit: str | None) -> str | None:
        return f"{unit} per {velocity}" if unit and velocity else None

    out = _console()
    lo, hi = report["velocity_range"]
    span = with_unit(f"[{lo:g}, {hi:g}]", velocity, "space")
    title = f"{report['name'] or report['config']} ({report['model']}), V in {span}"
    crossings = report["crossings"]
    rest = report.get("rest") or []
    if not crossings:
        verdict = rest[0]["stability"] if rest else "of unknown stability"
        out.print(
            f"{title}: no crossing of the stability boundary in this range; "
            f"rest is {verdict} throughout."
        )
        return
    out.print(f"Stability-boundary crossings: {title}")  # a line of its own: never wrapped
    table = Table()
    table.add_column("quantity", overflow="fold")
    for i in range(len(crossings)):
        table.add_column(f"#{i + 1}", justify="right", overflow="fold")

    def z(pair: list[float] | None) -> str:
        return "-" if pair is None else f"{pair[0]:.5g}{'+-'[pair[1] < 0]}{abs(pair[1]):.5g}i"

    def num(x: float | None, fmt: str = ".6g") -> str:
        return "-" if x is None else format(x, fmt)

    rows: list[tuple[str, Callable[[dict[str, Any]], str]]] = [
        (with_unit("V0", velocity), lambda c: num(c["V0"], ".8g")),
        ("Omega0 (rad/s)", lambda c: num(c["omega0"])),
        ("frequency (Hz)", lambda c: num(c["frequency_hz"])),
        ("kind", lambda c: c["kind"]),
        ("direction", lambda c: c["direction"]),
        ("criticality", lambda c: c["criticality"] or "-"),
        ("cycle side of V0", lambda c: c["cycle_side"] or "-"),
        ("alpha (Eq. 23)", lambda c: z(c["alpha"])),
        ("beta/V1 (Eq. 21)", lambda c: z(c["beta_per_velocity"])),
        ("gamma (Eq. 22)", lambda c: z(c["gamma"])),
        (
            with_unit("dOmega/dV (Eq. 33)", per_velocity("rad/s")),
            lambda c: num(c["frequency_slope"]),
        ),
    ]
    for state in report["states"]:
        rows.append(
            (
                with_unit(f"d|{state}|/d|V-V0|", per_velocity(states.get(state))),
                lambda c, s=state: (
                    "-" if c["amplitude_slope"] is None else num(c["amplitude_slope"][s])
                ),
            )
        )
    several = len(report.get("elements", [])) > 1 or not report.get("inverse_damper_scaling", True)
    if several:
        for k, element in enumerate(report["elements"]):
            rows.append(
                (
                    f"gamma of {element['name']} ({element['law']})",
                    lambda c, k=k: "-" if c["elements"] is None else z(c["elements"][k]["gamma"]),
                )
            )
        rows.append(
            ("folds (V)", lambda c: ", ".join(f"{f['V']:.6g}" for f in c["folds"] or []) or "-")
        )
    if any("verification" in c for c in crossings):

        def check(c: dict[str, Any], key: str) -> str:
            ver = c.get("verification")
            if ver is None:
                return "-"
            if key == "velocity":
                return num(ver["velocity"])
            if key == "result":
                if ver["stability"] is None:
                    return "not found"
                return f"{ver['stability']} ({'agrees' if ver['agrees'] else 'DISAGREES'})"
            return num(ver[key])

        rows += [
            (with_unit("shooting at V", velocity), lambda c: check(c, "velocity")),
            ("shooting: cycle", lambda c: check(c, "result")),
            ("shooting: Floquet max", lambda c: check(c, "floquet_max")),
        ]
    for label, cell in rows:
        table.add_row(label, *(cell(c) for c in crossings))
    out.print(table)
    scalings = {
        f"u to 1 in {c['eigenvector_scaling']['u']} and v to 1 in {c['eigenvector_scaling']['v']}"
        for c in crossings
        if c["eigenvector_scaling"]
    }
    cd = report["damper_coefficient"]
    cd_text = None if cd is None else with_unit(f"{cd:g}", units.get("damper_coefficient"), "space")
    notes = [
        f"C_d = {cd_text}; amplitudes are half of peak-to-peak and scale as 1/C_d."
        if report.get("inverse_damper_scaling", True)
        else (f"C_d = {cd_text}; " if cd is not None else "")
        + "each element's gamma is its part of Gamma(a) / a at the reference cycle (output "
        "amplitude "
        + ", ".join(
            f"{c['reference_amplitude']:.3g}" for c in crossings if c["reference_amplitude"]
        )
        + "); amplitudes are half of peak-to-peak."
    ]
    if scalings:
        notes.append(f"alpha and gamma use {'; '.join(sorted(scalings))}.")
    if rest:
        spans = ", ".join(f"{r['stability']} on [{r['from']:.8g}, {r['to']:.8g}]" for r in rest)
        out.print(f"Rest (linearization): {spans}" + (f" {velocity}." if velocity else "."))
    notes += [f"#{i + 1}: {c['error']}" for i, c in enumerate(crossings) if c.get("error")]
    out.print(" ".join(notes[:2]), *notes[2:], sep="\n")


# --------------------------------------------------------------------------- entry point


def run(args: list[str]) -> int:
    """Run the command line ``args`` (without the program's name); the exit code."""
    _state["debug"] = False  # until the root's --debug says otherwise, run by run
    try:
        if "_SHIMMY_COMPLETE" in os.environ:
            answer_completion()
            return 0
        from shimmy_cli.solvers.environment import environment_problem

        problem = environment_problem()  # before any work: a typo would be the default
        if problem is not None:
            echo(f"error: {problem}", err=True)
            return 2
        root = parse_root(args)
        _state["debug"] = root.debug
        if root.version:
            echo(f"{PROGRAM} {__version__}")
        elif root.help:
            echo(root_help())
        elif root.completion is not None:
            action, shell = root.completion
            if action == "show":
                sys.stdout.write(completion_script(shell)[1])
            else:
                written = install_completion(shell)
                echo(f"completion installed in {written}; it takes effect in a new shell", err=True)
        else:
            values = parse(root.command, root.words)
            if values is not None:
                COMMANDS[root.command](**values)
    except UsageError as exc:
        if exc.show_help:
            echo(root_help(), err=True)
        where = f"{PROGRAM} {exc.command}" if exc.command else PROGRAM
        echo(f"error: {one_line(str(exc))} (see {where} --help)", err=True)
        return 2
    except OSError as exc:  # stdout closed or full, the completion script's files
        where = f": {exc.filename}" if exc.filename else ""
        echo(f"error: {exc.strerror or exc}{where}", err=True)
        return 1
    except _Exit as exc:
        return exc.exit_code
    except KeyboardInterrupt:
        echo("error: interrupted; nothing was written", err=True)
        return 130
    return 0


class _ClosedOutput(io.TextIOBase):
    """Standard output of a process started with it closed (``>&-``, ``sys.stdout`` None): a
    write fails as a write to a closed descriptor does, into the usual message and exit 1."""

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        raise OSError(errno.EBADF, "standard output is closed; nothing could be printed")


def _usable_streams() -> None:
    """Streams every command can write to: a closed stdout fails its writes with a message, a
    closed stderr (messages nobody can read) is the null device, and text stdout's encoding
    cannot show (a name's Omega under LC_ALL=C) is escaped, as Python escapes it on stderr."""
    if sys.stdout is None:
        sys.stdout = _ClosedOutput()
    if sys.stderr is None:
        sys.stderr = open(os.devnull, "w", encoding="utf-8")  # noqa: SIM115 (the process's own)
    if isinstance(sys.stdout, io.TextIOWrapper) and sys.stdout.errors in _UNESCAPED:
        codecs.register_error("shimmy.escape", _escape)
        sys.stdout.reconfigure(errors="shimmy.escape")


#: stdout's error handlers that fail on a character the encoding lacks (the C locale's too)
_UNESCAPED = ("strict", "surrogateescape")


def _escape(exc: UnicodeEncodeError) -> tuple[str | bytes, int]:
    """Characters the encoding lacks as backslash escapes; bytes a file name could not
    decode (surrogateescape's) as those bytes again."""
    chunk = exc.object[exc.start : exc.end]
    if all(0xDC80 <= ord(c) <= 0xDCFF for c in chunk):
        return bytes(ord(c) - 0xDC00 for c in chunk), exc.end
    return codecs.backslashreplace_errors(exc)


def main(args: list[str] | None = None) -> None:
    """The console script's entry (:mod:`shimmy_cli.__main__` answers ``--version`` alone
    before it): run ``args`` (default ``sys.argv[1:]``) and exit with the command's code."""
    _usable_streams()
    try:
        code = run(sys.argv[1:] if args is None else [str(a) for a in args])
        sys.stdout.flush()
    except BrokenPipeError:  # the reader went away (| head): no traceback, exit 1
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        code = 1
    # under python -m, CPython dies by SIGINT at exit (not 130) once a KeyboardInterrupt has
    # left an exec'd string (a dataclass's, numba's), caught or not; a string run whole clears it
    exec("pass")
    sys.exit(code)
