"""A catalogue of malformed, hostile and extreme inputs, each run through the real CLI.

Every case writes its files into a fresh directory, runs one ``shimmy`` command there (in
process through ``tests/clirunner.py``, or as a real ``python -m shimmy_cli`` process where the
process matters: FIFOs, devices, huge files, alias bombs, hangs) and checks what the README
promises for bad input (exit 2) and runtime failures (exit 1):

* the exit code;
* no traceback and no ``internal error`` anywhere, nothing on stdout;
* stderr names the file (or the option) and the offending key;
* nothing was written next to the inputs (no table, no temporary file, no picture);
* it finished quickly: 2 s wall in process, 5 s for a process (interpreter start included;
  a case that integrates runs once untimed first, as its first run compiles kernels);
* bounded memory: the peak RSS grew by less than 200 MB (in process: this process's peak,
  ``RUSAGE_SELF``; a process: its own peak from ``wait4``, against a process that only
  refuses a missing file);
* last, stderr is one message: a line starting ``error: ``, then only its indented detail
  (a config's ``  - key: ...`` line per problem); that check raises :class:`MessageShapeError`.

Cases that failed when the catalogue was written carry a ``mended`` mark saying what they
did; all pass now, and one that fails again is a plain test failure.
"""

from __future__ import annotations

import importlib
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from shimmy_cli.cli import main as app
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS

NOSE = (CONFIGS / "nose_gear.toml").read_text(encoding="utf-8")
NOSE_YAML = (CONFIGS / "nose_gear.yaml").read_text(encoding="utf-8")
SUB = (CONFIGS / "subcritical.toml").read_text(encoding="utf-8")
FREEPLAY = (CONFIGS / "pivot_freeplay.toml").read_text(encoding="utf-8")
TWO = (CONFIGS / "two_dampers.toml").read_text(encoding="utf-8")

IN_PROCESS_BUDGET = 2.0  # s
PROCESS_BUDGET = 5.0  # s, interpreter start included
MEMORY_BUDGET = 200 * 1024  # KiB (ru_maxrss is in KiB on Linux)
HARD_TIMEOUT = 60.0  # s: a process still running then is killed (and the case fails)

NOSE_VELOCITY = "velocity = { start = 150.0, stop = 1500.0, num = 28 }"
NOSE_METHODS = 'methods = ["perturbation", "harmonic_balance", "time_domain"]'
NOSE_DAMPERS = "damper_coefficient = [1134.0, 2268.0, 4536.0]"
SUB_VELOCITY = "velocity = { start = 1.3, stop = 2.4, num = 23 }"
SUB_MATRIX_ENTRY = "  [0.18, 0.0, 1.0, 0.0],"  # K0's first row of subcritical.toml
POWER_LAW = 'law = "power_damper"'
LEGACY_DAMPER_LINES = (  # two_dampers.toml's velocity-squared damper
    'damper_state = "q1_dot"             # the velocity-squared damper of subcritical.toml\n'
    "damper_vector = [1.0, 0.5, 0.0, 0.0]\ndamper_coefficient = 1.0\n"
)
POWER_PARAMETERS = "coefficient = 0.03\nexponent = 1.5"


class MessageShapeError(AssertionError):
    """stderr is not exactly one line starting ``error: ``."""


class LeakedWarningError(AssertionError):
    """A Python warning (numpy's RuntimeWarning with its source line) reached stderr."""


def known(reason: str, raises: type[BaseException] = AssertionError) -> pytest.MarkDecorator:
    """A case that failed when the catalogue was written, and what it did: all are mended, so
    the mark only records it (a case failing now is a test failure, not an expected one)."""
    return pytest.mark.mended(reason=reason)


#: The shapes shimmy's messages were first seen to break: all mended. A bad config's message
#: is "error: <file>: invalid configuration:" then one line per problem ("  - model.inertia:
#: ..."), which is one message, and the shape check accepts it.
TWO_LINES = USAGE_PANEL = RESUMING_LINE = NO_SECTION_LINE = pytest.mark.mended(
    reason="messages of several lines, usage panels: mended or accepted as one message"
)


# --------------------------------------------------------------------------- text helpers


def edit(base: str, *pairs: str) -> Callable[[], str]:
    """``base`` with each ``old`` replaced by ``new`` (pairs); every ``old`` must occur once.

    Lazy, so that a changed shipped config fails its own cases, not the whole module."""
    assert len(pairs) % 2 == 0

    def text() -> str:
        out = base
        for old, new in zip(pairs[::2], pairs[1::2], strict=True):
            assert out.count(old) == 1, f"{old!r} occurs {out.count(old)} times"
            out = out.replace(old, new)
        return out

    return text


def toml_string(text: str) -> str:
    """A TOML literal string for ``text`` (no escapes needed for what the cases hold)."""
    return "'" + text + "'" if "'" not in text else '"' + text.replace('"', '\\"') + '"'


def tiny_nose(methods: str = '["harmonic_balance"]', velocity: str = "[300.0]") -> str:
    """nose_gear.toml with a one-point sweep, so a wrongly accepted case still ends fast."""
    return edit(
        NOSE,
        NOSE_VELOCITY,
        f"velocity = {velocity}",
        NOSE_METHODS,
        f"methods = {methods}",
    )()


TINY = tiny_nose()
#: The [units] table of nose_gear.toml (labels; a case without a length unit drops it).
NOSE_UNITS = NOSE[NOSE.index("\n[units]") :]
TINY_TD = tiny_nose('["time_domain"]', "[300.0, 600.0]")
TINY_TD_ONE_DAMPER = edit(TINY_TD, NOSE_DAMPERS, "")()


def state_space_entry(expression: str, parameters: str = "") -> Callable[[], str]:
    """subcritical.toml with K0[0][0] written as ``expression`` (and [model.parameters])."""

    def text() -> str:
        out = edit(SUB, SUB_MATRIX_ENTRY, f"  [{toml_string(expression)}, 0.0, 1.0, 0.0],")()
        if parameters:
            out = edit(out, 'kind = "state-space"', f'kind = "state-space"\n{parameters}')()
        return out

    return text


def expression_law(expression: str, parameters: str = "") -> Callable[[], str]:
    """two_dampers.toml with the orifice damper's law written as an ``expression``."""

    def text() -> str:
        out = edit(
            TWO,
            POWER_LAW,
            'law = "expression"',
            POWER_PARAMETERS,
            f"expression = {toml_string(expression)}",
        )()
        if parameters:
            out = edit(out, 'kind = "state-space"', f'kind = "state-space"\n{parameters}')()
        return out

    return text


def yaml_alias_bomb(key_line: str, key: str) -> Callable[[], str]:
    """nose_gear.yaml with ``key`` holding a 9-level "billion laughs": 9^9 = 387 million
    strings through 9 x 9 aliases, in a file of a few hundred bytes."""
    parts = ["&x0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    parts += [f"&x{i} [" + ", ".join([f"*x{i - 1}"] * 9) + "]" for i in range(1, 9)]
    return edit(NOSE_YAML, key_line, f"{key}: [" + ", ".join(parts) + "]")


# --------------------------------------------------------------------------- running


@dataclass
class Setup:
    """What a case runs: the CLI arguments, the fragments stderr must hold, and checks after."""

    args: list[str]
    mentions: tuple[str, ...] = ()
    after: Callable[[Outcome, Path], None] | None = None


@dataclass
class Outcome:
    code: int
    stdout: str
    stderr: str
    seconds: float
    rss_growth: int  # KiB
    exception: BaseException | None = None
    timed_out: bool = False


@dataclass(frozen=True)
class Case:
    id: str
    build: Callable[[Path], Setup]
    code: int | tuple[int, ...] = 2
    process: bool = False  # a real process (FIFOs, devices, memory, hangs)
    budget: float | None = None
    max_chars: int | None = None  # bound on stderr's length (messages must not echo input)
    marks: tuple = field(default=())
    shape: bool = True  # the one-line "error: " check applies (not to --strict's summary)
    outputs: tuple[str, ...] = ()  # files a failing run may write (--strict writes its table)
    # a process run once untimed before: a first run compiles the kernels it meets into the
    # cache (13 s here into an empty one; benchmark case 12 measures that), the budget is after
    warm: bool = False

    def param(self) -> object:
        return pytest.param(self, id=self.id, marks=self.marks)


def snapshot(root: Path) -> set[str]:
    found = set()
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            found.add(os.path.relpath(os.path.join(folder, name), root))
    return found


def run_in_process(args: list[str], work: Path) -> Outcome:
    cwd = os.getcwd()
    os.chdir(work)
    try:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        start = time.perf_counter()
        result = CliRunner().invoke(app, args)
        seconds = time.perf_counter() - start
        growth = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak
    finally:
        os.chdir(cwd)
    exception = result.exception
    if isinstance(exception, SystemExit):
        exception = None
    return Outcome(result.exit_code, result.stdout, result.stderr, seconds, growth, exception)


def _run_process(args: list[str], work: Path, capture: Path) -> tuple[Outcome, int]:
    """``python -m shimmy_cli *args`` in ``work``; the outcome and the process's peak RSS."""
    out_path, err_path = capture / "stdout", capture / "stderr"
    with open(out_path, "wb") as out, open(err_path, "wb") as err:
        start = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "shimmy_cli", *args],
            cwd=work,
            stdout=out,
            stderr=err,
            stdin=subprocess.DEVNULL,
        )
        timed_out = False
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() - start > HARD_TIMEOUT:
                timed_out = True
                proc.kill()
                pid, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.005)
        seconds = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
    text = (out_path.read_text(errors="replace"), err_path.read_text(errors="replace"))
    outcome = Outcome(proc.returncode, *text, seconds, 0, timed_out=timed_out)
    return outcome, usage.ru_maxrss


@cache
def baseline_rss() -> int:
    """Peak RSS of a shimmy process that only refuses a missing config file."""
    with tempfile.TemporaryDirectory() as tmp:
        _, rss = _run_process(["critical-speed", "absent.toml"], Path(tmp), Path(tmp))
    return rss


def run_process(args: list[str], work: Path, capture: Path) -> Outcome:
    outcome, rss = _run_process(args, work, capture)
    outcome.rss_growth = rss - baseline_rss()
    return outcome


@pytest.fixture(scope="module", autouse=True)
def warm_imports(tmp_path_factory):
    """Import what the commands import lazily, so that no case pays for the first import."""
    import matplotlib

    matplotlib.use("Agg")
    for module in (
        "shimmy_cli.plotting",
        "shimmy_cli.studies.critical_speed",
        "shimmy_cli.studies.sweep",
    ):
        importlib.import_module(module)

    work = tmp_path_factory.mktemp("warm")
    (work / "g.toml").write_text(TINY, encoding="utf-8")
    run_in_process(["critical-speed", "g.toml", "--json"], work)
    run_in_process(["sweep", "g.toml", "-o", "w.parquet", "-q"], work)
    run_in_process(["plot", "w.parquet", "-o", "w.png"], work)
    baseline_rss()


def check(case: Case, setup: Setup, outcome: Outcome, work: Path, before: set[str]) -> None:
    """Every property of the module docstring; the message's shape last."""
    codes = case.code if isinstance(case.code, tuple) else (case.code,)
    shown = f"exit {outcome.code}, {outcome.seconds:.2f} s\nstdout: {outcome.stdout[:2000]!r}\nstderr: {outcome.stderr[:2000]!r}"
    assert not outcome.timed_out, f"still running after {HARD_TIMEOUT:g} s\n{shown}"
    assert outcome.exception is None, f"{outcome.exception!r} escaped the command\n{shown}"
    assert outcome.code in codes, f"expected exit {case.code}\n{shown}"
    for stream in (outcome.stdout, outcome.stderr):
        assert "Traceback" not in stream, shown
        assert "internal error" not in stream, shown
    budget = case.budget or (PROCESS_BUDGET if case.process else IN_PROCESS_BUDGET)
    assert outcome.seconds < budget, f"took {outcome.seconds:.2f} s (budget {budget:g} s)\n{shown}"
    assert outcome.rss_growth < MEMORY_BUDGET, (
        f"peak RSS grew by {outcome.rss_growth / 1024:.0f} MB\n{shown}"
    )
    if case.max_chars is not None:
        assert len(outcome.stderr) < case.max_chars, f"{len(outcome.stderr)} characters\n{shown}"
    failed = outcome.code != 0
    if failed:
        assert outcome.stdout == "", shown
        for fragment in setup.mentions:
            assert fragment in outcome.stderr, (fragment, shown)
        created = snapshot(work) - before - set(case.outputs)
        assert created == set(), f"written despite the error: {sorted(created)}\n{shown}"
    if setup.after is not None:
        setup.after(outcome, work)
    if failed and case.shape:
        lines = outcome.stderr.splitlines()
        # one message: an "error: " line, then only its indented detail (one "  - key: ..."
        # line per problem of a config, or an example table)
        if not (
            lines and lines[0].startswith("error: ") and all(x.startswith("  ") for x in lines[1:])
        ):
            raise MessageShapeError(f"{len(lines)} lines on stderr\n{shown}")


# --------------------------------------------------------------------------- case builders


def write(work: Path, name: str, content: str | bytes | Callable[[], str]) -> Path:
    path = work / name
    if callable(content):
        content = content()
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


def config_case(
    id: str,
    content: str | bytes | Callable[[], str],
    *mentions: str,
    name: str = "gear.toml",
    command: str = "critical-speed",
    options: tuple[str, ...] = (),
    after: Callable[[Outcome, Path], None] | None = None,
    names_file: bool = True,
    **kwargs,
) -> Case:
    """A config file ``name`` holding ``content``, run as ``shimmy <command> <name> *options``;
    stderr must name the file (unless ``names_file`` is false) and every ``mentions``."""

    def build(work: Path) -> Setup:
        write(work, name, content)
        out = ("-o", "out.csv") if command == "sweep" and "-o" not in options else ()
        named = (name,) if names_file else ()
        return Setup([command, name, *out, *options], (*named, *mentions), after)

    return Case(id, build, **kwargs)


def custom(id: str, build: Callable[[Path], Setup], **kwargs) -> Case:
    return Case(id, build, **kwargs)


def unchanged(path: str, content: str) -> Callable[[Outcome, Path], None]:
    def after(outcome: Outcome, work: Path) -> None:
        assert (work / path).read_text(encoding="utf-8") == content, f"{path} was changed"

    return after


def no_python_warnings(outcome: Outcome, work: Path) -> None:
    if "Warning:" in outcome.stderr:
        raise LeakedWarningError(f"a Python warning reached stderr:\n{outcome.stderr[:1500]}")


# --------------------------------------------------------------------------- files


def _fifo(work: Path) -> Setup:
    os.mkfifo(work / "gear.toml")
    return Setup(["critical-speed", "gear.toml"], ("gear.toml", "not a regular file"))


def _link(target: str) -> Callable[[Path], Setup]:
    def build(work: Path) -> Setup:
        (work / "gear.toml").symlink_to(target)
        return Setup(["critical-speed", "gear.toml"], ("gear.toml",))

    return build


def _link_loop(work: Path) -> Setup:
    (work / "gear.toml").symlink_to(work / "gear.toml")
    return Setup(["critical-speed", "gear.toml"], ("gear.toml",))


def _directory(work: Path) -> Setup:
    (work / "gear.toml").mkdir()
    return Setup(["critical-speed", "gear.toml"], ("gear.toml", "not a regular file"))


def _unreadable(work: Path) -> Setup:
    path = write(work, "gear.toml", NOSE)
    path.chmod(0)
    return Setup(["critical-speed", "gear.toml"], ("gear.toml", "cannot read"))


def _bom_accepted(encoding: str, name: str, text: str) -> Callable[[Path], Setup]:
    def build(work: Path) -> Setup:
        (work / name).write_bytes(text.encode(encoding))
        return Setup(["critical-speed", name, "--json"], after=_json_with_crossings)

    return build


def _json_with_crossings(outcome: Outcome, work: Path) -> None:
    report = json.loads(outcome.stdout)
    assert [round(c["V0"], 1) for c in report["crossings"]] == [196.3, 5948.3]
    assert outcome.stderr == ""


ROOT = os.geteuid() == 0
rng = np.random.default_rng(20240601)
GARBAGE = b"\xff\xfe\x00\x9c" + rng.integers(0, 256, 4096, dtype=np.uint8).tobytes()
BIG_COMMENT = "#" + "x" * 20_000_000 + "\n" + NOSE  # 20 MB, valid TOML

FILE_CASES = [
    custom(
        "file-missing",
        lambda w: Setup(["critical-speed", "absent.toml"], ("absent.toml", "not found")),
    ),
    custom("file-is-a-directory", _directory),
    custom("file-fifo-must-not-block", _fifo, process=True),
    custom("file-symlink-to-dev-zero", _link("/dev/zero"), process=True),
    custom("file-symlink-to-dev-urandom", _link("/dev/urandom"), process=True),
    custom("file-dangling-symlink", _link("nowhere.toml")),
    custom("file-symlink-loop", _link_loop),
    config_case("file-20-MB", BIG_COMMENT, "bytes", process=True),
    config_case(
        "file-10-MiB-plus-one-byte",
        lambda: NOSE + "#" * (10 * 1024 * 1024 + 1 - len(NOSE.encode()) - 1) + "\n",
        "bytes",
        process=True,
    ),
    config_case("file-binary-garbage", GARBAGE, "cannot read"),
    config_case("file-binary-garbage-yaml", GARBAGE, "cannot read", name="gear.yaml"),
    config_case("file-nul-bytes-utf8", "\x00\x01\x02" * 100, "TOML syntax error"),
    config_case("file-utf16-toml", NOSE.encode("utf-16"), "cannot read", "utf-8"),
    config_case(
        "file-utf16-yaml", NOSE_YAML.encode("utf-16"), "cannot read", "utf-8", name="gear.yaml"
    ),
    config_case("file-utf32-toml", NOSE.encode("utf-32"), "cannot read"),
    config_case("file-latin1-toml", ("# Gräte\n" + NOSE).encode("latin-1"), "cannot read"),
    custom("file-utf8-bom-toml-accepted", _bom_accepted("utf-8-sig", "gear.toml", NOSE), code=0),
    custom(
        "file-utf8-bom-yaml-accepted", _bom_accepted("utf-8-sig", "gear.yaml", NOSE_YAML), code=0
    ),
    config_case("file-suffix-json", NOSE, "unsupported config file type '.json'", name="gear.json"),
    config_case("file-suffix-txt", NOSE, "unsupported config file type '.txt'", name="gear.txt"),
    config_case("file-no-suffix", NOSE, "unsupported config file type", name="gear"),
    config_case("file-suffix-toml-bak", NOSE, "'.bak'", name="gear.toml.bak"),
    config_case("file-empty-toml", "", "model", "missing required key", marks=()),
    config_case("file-empty-yaml", "", "model", "missing required key", name="gear.yaml", marks=()),
    config_case("yaml-top-level-list", "- model\n- sweep\n", "mapping", name="gear.yaml"),
    config_case("yaml-top-level-scalar", "189.0\n", "mapping", name="gear.yaml"),
    custom(
        "file-name-longer-than-name-max",
        lambda w: Setup(["critical-speed", "g" * 300 + ".toml"], ("cannot read",)),
    ),
]
if not ROOT:
    FILE_CASES.append(custom("file-unreadable", _unreadable))

# --------------------------------------------------------------------------- syntax

SYNTAX_CASES = [
    config_case(
        "toml-double-equals",
        edit(NOSE, "inertia = 189.0", "inertia = = 189.0"),
        "TOML syntax error",
        "line ",
    ),
    config_case(
        "toml-unclosed-array",
        edit(NOSE, "inertia = 189.0", "inertia = [189.0"),
        "TOML syntax error",
        "line",
    ),
    config_case(
        "toml-duplicate-key",
        edit(NOSE, "inertia = 189.0", "inertia = 189.0\ninertia = 190.0"),
        "TOML syntax error",
        "line ",
    ),
    config_case(
        "toml-duplicate-table",
        lambda: NOSE + "\n[model]\nkind = 'nose-gear'\n",
        "TOML syntax error",
        "line",
    ),
    config_case(
        "toml-deep-arrays-5000",
        edit(NOSE, "inertia = 189.0", "inertia = " + "[" * 5000 + "]" * 5000),
        "nested too deeply",
    ),
    config_case(
        "toml-deep-inline-tables-3000",
        edit(NOSE, "inertia = 189.0", "inertia = " + "{a = " * 3000 + "1" + "}" * 3000),
        "nested too deeply",
    ),
    config_case(
        "toml-unterminated-string",
        edit(NOSE, 'name = "gordon-merchant-nose-gear"', 'name = "gordon'),
        "TOML syntax error",
        "line ",
    ),
    config_case(
        "yaml-mapping-in-value",
        edit(NOSE_YAML, "inertia: 189.0", "inertia: 189.0: 1"),
        "YAML syntax error",
        "line 6",
        name="gear.yaml",
    ),
    config_case(
        "yaml-tab-indentation",
        edit(NOSE_YAML, "  inertia: 189.0", "\tinertia: 189.0"),
        "YAML syntax error",
        "line 6",
        name="gear.yaml",
    ),
    config_case(
        "yaml-deep-nesting-5000",
        edit(NOSE_YAML, "inertia: 189.0", "inertia: " + "[" * 5000 + "]" * 5000),
        "nested too deeply",
        name="gear.yaml",
    ),
    config_case(
        "yaml-billion-laughs-in-name",
        yaml_alias_bomb("name: gordon-merchant-nose-gear", "name"),
        "aliases expand",
        "line 3",
        name="gear.yaml",
        process=True,
    ),
    config_case(
        "yaml-billion-laughs-in-inertia",
        yaml_alias_bomb("  inertia: 189.0", "  inertia"),
        "aliases expand",
        "line 6",
        name="gear.yaml",
        process=True,
    ),
    config_case(
        "yaml-recursive-alias",
        edit(NOSE_YAML, "name: gordon-merchant-nose-gear", "name: &a [1, *a]"),
        "name",
        name="gear.yaml",
        marks=(),
    ),
    config_case(
        "yaml-duplicate-key",
        edit(NOSE_YAML, "  inertia: 189.0", "  inertia: 189.0\n  inertia: 190.0"),
        "duplicate key 'inertia'",
        "line 7",
        name="gear.yaml",
    ),
    config_case(
        "yaml-duplicate-top-level-key",
        lambda: NOSE_YAML + "name: again\n",
        "duplicate key 'name'",
        name="gear.yaml",
    ),
    config_case(
        "yaml-base-60-is-not-189",
        edit(NOSE_YAML, "inertia: 189.0", "inertia: 3:09"),
        "model.inertia",
        "valid number",
        "'3:09'",
        name="gear.yaml",
        marks=(),
    ),
    config_case(
        "yaml-leading-zero-is-not-octal-10",
        edit(NOSE_YAML, "inertia: 189.0", "inertia: 012"),
        "model.inertia",
        "valid number",
        "'012'",
        name="gear.yaml",
        marks=(),
    ),
    config_case(
        "yaml-python-object-tag",
        edit(NOSE_YAML, "inertia: 189.0", "inertia: !!python/object/apply:os.system ['true']"),
        "YAML syntax error",
        "python/object",
        "line 6",
        name="gear.yaml",
    ),
    config_case(
        "yaml-python-name-tag",
        edit(NOSE_YAML, "inertia: 189.0", "inertia: !!python/name:os.system"),
        "YAML syntax error",
        "line 6",
        name="gear.yaml",
    ),
    config_case(
        "yaml-custom-tag",
        edit(NOSE_YAML, "inertia: 189.0", "inertia: !shimmy 189.0"),
        "YAML syntax error",
        "line 6",
        name="gear.yaml",
    ),
    config_case(
        "yaml-binary-tag-for-number",
        edit(NOSE_YAML, "inertia: 189.0", "inertia: !!binary aGVsbG8="),
        "model.inertia",
        "valid number",
        name="gear.yaml",
        marks=(),
    ),
    config_case(
        "yaml-two-documents",
        lambda: NOSE_YAML + "---\n" + NOSE_YAML,
        "YAML syntax error",
        "another document",
        name="gear.yaml",
    ),
    config_case(
        "yaml-impossible-date",
        edit(NOSE_YAML, "name: gordon-merchant-nose-gear", "name: 2024-02-30"),
        "YAML syntax error",
        "line 3",
        name="gear.yaml",
    ),
    config_case(
        "yaml-unhashable-key",
        edit(NOSE_YAML, "  inertia: 189.0", "  inertia: 189.0\n  [1, 2]: 3"),
        "YAML syntax error",
        "line 7",
        name="gear.yaml",
    ),
    config_case(
        "yaml-null-for-number",
        edit(NOSE_YAML, "inertia: 189.0", "inertia: ~"),
        "model.inertia",
        "valid number",
        name="gear.yaml",
        marks=(),
    ),
    config_case(
        "yaml-nan",
        edit(NOSE_YAML, "inertia: 189.0", "inertia: .nan"),
        "model.inertia",
        "finite number",
        name="gear.yaml",
        marks=(),
    ),
]

# --------------------------------------------------------------------------- values

VALUE_CASES = [
    config_case(
        "string-for-number",
        edit(NOSE, "inertia = 189.0", 'inertia = "189.0"'),
        "model.inertia",
        "valid number",
        marks=(),
    ),
    config_case(
        "bool-for-number",
        edit(NOSE, "damper_coefficient = 2268.0 ", "damper_coefficient = true "),
        "model.damper_coefficient",
        "valid number",
        marks=(),
    ),
    config_case(
        "bool-for-signed-number",
        edit(NOSE, "mechanical_trail = 3.0", "mechanical_trail = false"),
        "model.mechanical_trail",
        "valid number",
        marks=(),
    ),
    config_case(
        "date-for-number",
        edit(NOSE, "inertia = 189.0", "inertia = 1979-05-27"),
        "model.inertia",
        "valid number",
        marks=(),
    ),
    config_case(
        "array-for-number",
        edit(NOSE, "inertia = 189.0", "inertia = [189.0]"),
        "model.inertia",
        marks=(),
    ),
    config_case(
        "table-for-model",
        edit(NOSE, "[model]\n", 'model = "nose-gear"\n[not_a_model]\n'),
        "model",
        marks=(),
    ),
    config_case(
        "nan-stiffness",
        edit(NOSE, "pivot_stiffness = 2.4741e6", "pivot_stiffness = nan"),
        "model.pivot_stiffness",
        "finite number",
        marks=(),
    ),
    config_case(
        "inf-stiffness",
        edit(NOSE, "pivot_stiffness = 2.4741e6", "pivot_stiffness = inf"),
        "model.pivot_stiffness",
        "finite number",
        marks=(),
    ),
    config_case(
        "minus-inf-trail",
        edit(NOSE, "mechanical_trail = 3.0", "mechanical_trail = -inf"),
        "model.mechanical_trail",
        "finite number",
        marks=(),
    ),
    config_case(
        "1e400-is-inf",
        edit(NOSE, "inertia = 189.0", "inertia = 1e400"),
        "model.inertia",
        "finite number",
        marks=(),
    ),
    config_case(
        "400-digit-integer",
        edit(NOSE, "inertia = 189.0", "inertia = " + "9" * 400),
        "model.inertia",
        max_chars=300,
        marks=(),
    ),
    config_case(
        "negative-inertia",
        edit(NOSE, "inertia = 189.0", "inertia = -189.0"),
        "model.inertia",
        "greater than 0",
        marks=(),
    ),
    config_case(
        "zero-inertia",
        edit(NOSE, "inertia = 189.0", "inertia = 0.0"),
        "model.inertia",
        "greater than 0",
        marks=(),
    ),
    config_case(
        "zero-relaxation-length",
        edit(NOSE, "relaxation_length = 10.24", "relaxation_length = 0"),
        "model.relaxation_length",
        "greater than 0",
        marks=(),
    ),
    config_case(
        "negative-contact-half-length",
        edit(NOSE, "contact_half_length = 6.72", "contact_half_length = -6.72"),
        "model.contact_half_length",
        marks=(),
    ),
    config_case(
        "zero-damper-coefficient",
        edit(NOSE, "damper_coefficient = 2268.0 ", "damper_coefficient = 0.0 "),
        "model.damper_coefficient",
        "greater than 0",
        marks=(),
    ),
    config_case(
        "tiny-inertia-singular-mass",
        edit(NOSE, "inertia = 189.0", "inertia = 1e-20"),
        "model",
        "singular",
        marks=(),
    ),
    config_case(
        "unknown-key-did-you-mean",
        edit(NOSE, "inertia = 189.0", "inertai = 189.0"),
        "model.inertai",
        "did you mean 'inertia'?",
        marks=(),
    ),
    config_case(
        "unknown-model-kind",
        edit(NOSE, 'kind = "nose-gear"', 'kind = "nose-gaer"'),
        "model.kind",
        "did you mean 'nose-gear'?",
        marks=(),
    ),
    config_case(
        "velocity-range-reversed",
        edit(NOSE, "velocity_range = [1.0, 10000.0]", "velocity_range = [100.0, 5.0]"),
        "critical_speed.velocity_range",
        "low < high",
        marks=(),
    ),
    config_case(
        "velocity-range-0-to-1e308",
        edit(NOSE, "velocity_range = [1.0, 10000.0]", "velocity_range = [0.0, 1e308]"),
        "critical_speed.velocity_range",
        marks=(),
    ),
    config_case(
        "velocity-range-nan",
        edit(NOSE, "velocity_range = [1.0, 10000.0]", "velocity_range = [nan, 10000.0]"),
        "critical_speed.velocity_range.0",
        "finite number",
        marks=(),
    ),
    config_case(
        "velocity-range-negative",
        edit(NOSE, "velocity_range = [1.0, 10000.0]", "velocity_range = [-1.0, 5.0]"),
        "critical_speed.velocity_range",
        ">= 0",
        marks=(),
    ),
    config_case(
        "grid-points-one-million",
        edit(NOSE, "[critical_speed]", "[critical_speed]\ngrid_points = 1000000"),
        "critical_speed.grid_points",
        "100000",
        marks=(),
    ),
    config_case(
        "grid-points-30-digits",
        edit(NOSE, "[critical_speed]", "[critical_speed]\ngrid_points = " + "9" * 30),
        "critical_speed.grid_points",
        marks=(),
    ),
    config_case(
        "grid-points-float",
        edit(NOSE, "[critical_speed]", "[critical_speed]\ngrid_points = 2001.0"),
        "critical_speed.grid_points",
        "valid integer",
        marks=(),
    ),
    # ------------------------------------------------------------------ the sweep's grid
    config_case(
        "sweep-velocity-1e308",
        edit(TINY, "velocity = [300.0]", "velocity = [300.0, 1e308]"),
        "sweep.velocity.1",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-step-5e-324",
        edit(
            TINY,
            "velocity = [300.0]",
            "velocity = { start = 150.0, stop = 1500.0, step = 5e-324 }",
        ),
        "sweep.velocity",
        "larger step",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-step-1e-9-memory",
        edit(
            TINY, "velocity = [300.0]", "velocity = { start = 150.0, stop = 1500.0, step = 1e-9 }"
        ),
        "sweep.velocity",
        "GiB",
        "Split",
        command="sweep",
    ),
    config_case(
        "sweep-velocity-num-0",
        edit(TINY, "velocity = [300.0]", "velocity = { start = 150.0, stop = 1500.0, num = 0 }"),
        "sweep.velocity.num",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-num-huge-memory-estimate",
        edit(
            TINY, "velocity = [300.0]", "velocity = { start = 1.0, stop = 2.0, num = 100000000000 }"
        ),
        "sweep.velocity",
        "300,000,000,000 points",
        "GiB",
        "Split",
        command="sweep",
    ),
    config_case(
        "sweep-velocity-num-30-digits",
        edit(
            TINY,
            "velocity = [300.0]",
            "velocity = { start = 1.0, stop = 2.0, num = " + "9" * 30 + " }",
        ),
        "sweep.velocity",
        "at most",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-num-negative",
        edit(TINY, "velocity = [300.0]", "velocity = { start = 1.0, stop = 2.0, num = -5 }"),
        "sweep.velocity.num",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-num-and-step",
        edit(
            TINY,
            "velocity = [300.0]",
            "velocity = { start = 1.0, stop = 2.0, num = 3, step = 0.5 }",
        ),
        "sweep.velocity",
        "exactly one of num",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-wrong-sign-step",
        edit(TINY, "velocity = [300.0]", "velocity = { start = 1.0, stop = 2.0, step = -0.5 }"),
        "sweep.velocity",
        "sign of stop - start",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-empty-list",
        edit(TINY, "velocity = [300.0]", "velocity = []"),
        "sweep.velocity",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-nan",
        edit(TINY, "velocity = [300.0]", "velocity = [300.0, nan]"),
        "sweep.velocity.1",
        "finite number",
        command="sweep",
        marks=(),
    ),
    config_case(  # the grid had silently been [300.0] alone
        "sweep-velocity-step-past-the-span",
        edit(
            TINY, "velocity = [300.0]", "velocity = { start = 300.0, stop = 600.0, step = 1000.0 }"
        ),
        "sweep.velocity",
        "would be [300] alone",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-num-1-between-two-values",
        edit(TINY, "velocity = [300.0]", "velocity = { start = 300.0, stop = 600.0, num = 1 }"),
        "sweep.velocity",
        "would give [300] alone",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-negative",
        edit(TINY, "velocity = [300.0]", "velocity = [-300.0]"),
        "sweep.velocity.0",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-unit-without-length",
        edit(
            TINY,
            NOSE_UNITS,
            "",
            "velocity = [300.0]",
            'velocity = { start = 10.0, stop = 20.0, num = 2, unit = "kn" }',
        ),
        "sweep.velocity.unit",
        "length",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-unknown-unit",
        edit(
            TINY,
            "velocity = [300.0]",
            'velocity = { start = 10.0, stop = 20.0, num = 2, unit = "furlong/fortnight" }',
        ),
        "sweep.velocity.unit",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-velocity-in-knots-past-the-cap",  # 1e12 kn is 2e13 in/s: the cap is the model's
        edit(TINY, "velocity = [300.0]", 'velocity = { values = [1e12], unit = "kn" }'),
        "sweep.velocity",
        "past the largest velocity",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-damper-coefficient-negative",
        edit(TINY, NOSE_DAMPERS, "damper_coefficient = [1134.0, -2.0]"),
        "sweep.damper_coefficient.1",
        "greater than 0",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-damper-coefficient-string",
        edit(TINY, NOSE_DAMPERS, 'damper_coefficient = "2268"'),
        "sweep.damper_coefficient",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-unknown-method",
        edit(TINY, 'methods = ["harmonic_balance"]', 'methods = ["harmonic"]'),
        "sweep.methods.0",
        "did you mean 'harmonic_balance'?",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-no-methods",
        edit(TINY, 'methods = ["harmonic_balance"]', "methods = []"),
        "sweep.methods",
        command="sweep",
        marks=(),
    ),
    config_case(
        "sweep-no-sweep-table",
        lambda: NOSE.split("[sweep]")[0],
        "no [sweep] table",
        command="sweep",
        marks=(),
    ),
    config_case(
        "time-domain-rtol-zero",
        edit(
            TINY, "initial_state = { theta = 1e-3 }", "initial_state = { theta = 1e-3 }\nrtol = 0.0"
        ),
        "time_domain.rtol",
        command="sweep",
        marks=(),
    ),
    config_case(
        "time-domain-min-above-max-periods",
        edit(
            TINY,
            "initial_state = { theta = 1e-3 }",
            "initial_state = { theta = 1e-3 }\nmin_periods = 10.0\nmax_periods = 5.0",
        ),
        "time_domain",
        "min_periods",
        command="sweep",
        marks=(),
    ),
    config_case(
        "time-domain-max-periods-1e8",
        edit(
            TINY,
            "initial_state = { theta = 1e-3 }",
            "initial_state = { theta = 1e-3 }\nmax_periods = 1e8",
        ),
        "time_domain.max_periods",
        command="sweep",
        marks=(),
    ),
    config_case(
        "time-domain-batch-points-zero",
        edit(
            TINY,
            "initial_state = { theta = 1e-3 }",
            "initial_state = { theta = 1e-3 }\nbatch_points = 0",
        ),
        "time_domain.batch_points",
        command="sweep",
        marks=(),
    ),
    config_case(
        "time-domain-initial-state-unknown-state",
        edit(TINY, "initial_state = { theta = 1e-3 }", "initial_state = { thetta = 1e-3 }"),
        "time_domain.initial_state.thetta",
        "did you mean 'theta'?",
        command="sweep",
        marks=(),
    ),
    config_case(
        "time-domain-initial-state-all-zero",
        edit(TINY, "initial_state = { theta = 1e-3 }", "initial_state = { theta = 0.0 }"),
        "time_domain.initial_state",
        "all zero",
        command="sweep",
        marks=(),
    ),
    config_case(
        "time-domain-initial-state-nan",
        edit(TINY, "initial_state = { theta = 1e-3 }", "initial_state = { theta = nan }"),
        "time_domain.initial_state",
        command="sweep",
        marks=(),
    ),
    config_case(
        "shooting-odd-steps",
        lambda: TINY + "\n[shooting]\nsteps_per_period = 65\n",
        "shooting.steps_per_period",
        command="sweep",
        marks=(),
    ),
    config_case(
        "executor-dask-without-address",
        lambda: TINY + '\n[executor]\nkind = "dask"\n',
        "executor",
        "address",
        command="sweep",
        marks=(),
    ),
    config_case(
        "samples-n-zero",
        lambda: (
            TINY
            + "\n[sweep.samples]\nn = 0\n[sweep.samples.parameters]\n"
            + 'inertia = { distribution = "normal", mean = 189.0, std = 1.0 }\n'
        ),
        "sweep.samples.n",
        command="sweep",
        marks=(),
    ),
    config_case(
        "samples-uniform-low-above-high",
        lambda: (
            TINY
            + "\n[sweep.samples]\nn = 3\n[sweep.samples.parameters]\n"
            + 'inertia = { distribution = "uniform", low = 200.0, high = 100.0 }\n'
        ),
        "sweep.samples.parameters.inertia",
        "low < high",
        command="sweep",
        marks=(),
    ),
    config_case(
        "samples-negative-inertia-sampled",
        lambda: (
            TINY
            + "\n[sweep.samples]\nn = 20\nseed = 1\n[sweep.samples.parameters]\n"
            + 'inertia = { distribution = "normal", mean = 0.0, std = 100.0 }\n'
        ),
        "inertia",
        command="sweep",
    ),
    config_case(
        "parameter-axis-unknown-parameter",
        lambda: TINY + "\n[sweep.parameters]\ninertai = [180.0, 190.0]\n",
        "inertai",
        "did you mean 'inertia'?",
        command="sweep",
        marks=(),
    ),
]


# ------------------------------------------------------------- runtime: a vanishing damper


def _not_integrated(outcome: Outcome, work: Path) -> None:
    table = pd.read_csv(work / "out.csv")
    assert (table["status"] == "not_converged").all()
    assert table["reason"].str.contains("not integrated").all()


def _no_ok_rows_with_inf(outcome: Outcome, work: Path) -> None:
    frame = pd.read_csv(work / "out.csv")
    amplitudes = frame[[c for c in frame.columns if c.startswith("amp_")]].to_numpy()
    bad = (frame["status"] == "ok").to_numpy() & ~np.isfinite(amplitudes).all(axis=1)
    assert not bad.any(), frame[bad]
    # and a row without a result has empty amplitudes, as the README's table says (had inf)
    failed = frame["status"].isin(["not_converged", "diverged"]).to_numpy()
    assert np.isnan(amplitudes[failed]).all(), frame[failed]
    no_python_warnings(outcome, work)
    lines = outcome.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("--strict: "), outcome.stderr


def _finite_json(outcome: Outcome, work: Path) -> None:
    if outcome.code == 0:

        def refuse(token: str) -> float:
            raise AssertionError(f"{token} in the JSON output")

        json.loads(outcome.stdout, parse_constant=refuse)
    no_python_warnings(outcome, work)


LEAKS_WARNINGS = known(
    "numpy RuntimeWarnings ('overflow encountered in divide' with their source lines) reach stderr",
    LeakedWarningError,
)

RUNTIME_CASES = [
    config_case(
        "cd-5e-324-sweep-strict-no-ok-inf-rows",
        edit(
            tiny_nose('["perturbation", "harmonic_balance", "time_domain"]', "[300.0, 600.0]"),
            NOSE_DAMPERS,
            "damper_coefficient = [5e-324]",
        ),
        "--strict",
        command="sweep",
        options=("-o", "out.csv", "--strict", "-q", "--workers", "1"),
        after=_no_ok_rows_with_inf,
        code=1,
        budget=10.0,
        warm=True,
        process=True,
        names_file=False,
        shape=False,
        outputs=("out.csv", "out.csv.json"),  # the table and its metadata sidecar
        marks=(LEAKS_WARNINGS,),
    ),
    config_case(
        "cd-5e-324-model-sweep-strict-no-ok-inf-rows",
        edit(
            tiny_nose('["perturbation", "harmonic_balance", "time_domain"]', "[300.0, 600.0]"),
            NOSE_DAMPERS,
            "",
            "damper_coefficient = 2268.0 ",
            "damper_coefficient = 5e-324 ",
        ),
        "--strict",
        command="sweep",
        options=("-o", "out.csv", "--strict", "-q", "--workers", "1"),
        after=_no_ok_rows_with_inf,
        code=1,
        budget=10.0,
        warm=True,
        process=True,
        names_file=False,
        shape=False,
        outputs=("out.csv", "out.csv.json"),  # the table and its metadata sidecar
        marks=(LEAKS_WARNINGS,),
    ),
    config_case(
        "cd-5e-324-critical-speed-json",
        edit(NOSE, "damper_coefficient = 2268.0 ", "damper_coefficient = 5e-324 "),
        "damper_coefficient",
        options=("--json",),
        after=_finite_json,
        code=(0, 2),
        process=True,
        marks=(
            known(
                "exit 1 with a Traceback: json.dumps(allow_nan=False) raises 'Out of range "
                "float values are not JSON compliant' on the infinite amplitude slope, outside "
                "the CLI's error guard"
            ),
        ),
    ),
    config_case(
        "cd-5e-324-critical-speed-table",
        edit(NOSE, "damper_coefficient = 2268.0 ", "damper_coefficient = 5e-324 "),
        "damper_coefficient",
        after=no_python_warnings,
        code=(0, 2),
        process=True,
        marks=(LEAKS_WARNINGS,),
    ),
    config_case(
        "sweep-time-domain-at-the-velocity-cap-1e12",
        edit(TINY_TD, "velocity = [300.0, 600.0]", "velocity = [1e12]"),
        "velocity",
        command="sweep",
        options=("-o", "out.csv", "-q", "--workers", "1"),
        # a failed grid point is data: the row says not_converged and why, in bounded time
        # (it was 'internal error: MemoryError: Unable to allocate 576. GiB')
        code=0,
        process=True,
        after=_not_integrated,
        outputs=("out.csv", "out.csv.json"),  # the table and its metadata sidecar
    ),
]

# --------------------------------------------------------------------------- expressions

HOSTILE_EXPRESSIONS = [
    # (id, expression, parameters, fragments stderr must hold)
    ("cube-root-of-negative", "(-8)**(1/3)", "", ("not", "finite")),
    ("negative-parameter-to-half", "neg**0.5", "parameters = { neg = -2.0 }", ("finite",)),
    ("sum-of-1500-terms", "+".join(["1"] * 1500), "", ("2,000",)),
    ("990-unary-minus", "-" * 990 + "1", "", ("nested",)),
    ("power-chain-9-50", "**".join(["9"] * 50), "", ()),
    ("dunder-import", "__import__('os')", "", ("only numbers",)),
    ("attribute-access", "k.real", "parameters = { k = 1.0 }", ("only numbers",)),
    ("lambda", "(lambda: 1)()", "", ("only numbers",)),
    ("unknown-name", "kk + 1", "parameters = { k = 1.0 }", ("'kk'",)),
    ("subscript", "k[0]", "parameters = { k = 1.0 }", ("only numbers",)),
    ("comparison", "1 < 2", "", ("only numbers",)),
    ("walrus", "(x := 1)", "", ("only numbers",)),
    ("f-string", 'f"{1}"', "", ("only numbers",)),
    ("keyword-call", "sqrt(x=4)", "", ("only numbers",)),
    ("two-argument-call", "sqrt(1, 2)", "", ("only numbers",)),
    ("complex-literal", "1j", "", ("only numbers",)),
    ("boolean-literal", "True", "", ("only numbers",)),
    ("empty", "", "", ("not an arithmetic expression",)),
    ("division-by-zero", "1/0", "", ()),
    ("log-of-zero", "log(0)", "", ()),
    ("exp-overflow", "exp(1000)", "", ()),
    ("400-digit-integer", "9" * 400, "", ()),
    ("61-nested-calls", "sqrt(" * 61 + "4" + ")" * 61, "", ("nested",)),
]


def expression_cases() -> list[Case]:
    cases = []
    for id, expression, parameters, fragments in HOSTILE_EXPRESSIONS:
        cases.append(
            config_case(
                f"matrix-entry-{id}",
                state_space_entry(expression, parameters),
                "model.stiffness",
                "[0][0]",
                *fragments,
                max_chars=400,
                marks=(),
            )
        )
        law_expression = expression
        law_parameters = parameters
        if id == "negative-parameter-to-half":
            law_expression = "neg**0.5 * s"
        cases.append(
            config_case(
                f"expression-law-{id}",
                expression_law(law_expression, law_parameters),
                "model.elements.0.expression",
                *(f for f in fragments if f not in ("'kk'",)),
                max_chars=400,
                marks=(
                    (
                        known(
                            "exit 1, 'internal error: OverflowError: int too large to convert "
                            "to float': Formula's _const(float(value)) is not guarded, unlike "
                            "evaluate() for matrix entries"
                        ),
                    )
                    if id == "400-digit-integer"
                    else (TWO_LINES,)
                ),
            )
        )
    big = "1 + " * 2500 + "1"  # 10 KB
    long_minus = "-" * 200_000 + "1"
    cases += [
        config_case(
            "matrix-entry-10-KB-not-echoed",
            state_space_entry(big),
            "model.stiffness",
            "10,001 characters",
            max_chars=300,
            marks=(),
        ),
        config_case(
            "expression-law-10-KB-not-echoed",
            expression_law(big.replace("1 + 1", "s + s", 1)),
            "model.elements.0.expression",
            max_chars=300,
            marks=(),
        ),
        config_case(
            "matrix-entry-200000-unary-minus",
            state_space_entry(long_minus),
            "model.stiffness",
            max_chars=300,
            process=True,
            marks=(),
        ),
        config_case(
            "expression-law-200000-unary-minus",
            expression_law("-" * 200_000 + "s"),
            "model.elements.0.expression",
            max_chars=300,
            process=True,
            marks=(),
        ),
        config_case(
            "expression-law-unknown-parameter-c",
            expression_law("c * s * abs(s)", "parameters = { k = 1.0 }"),
            "model.elements.0.expression",
            "'c'",
            marks=(),
        ),
        config_case(
            "expression-law-not-odd-square",
            expression_law("s**2"),
            "model.elements.0.expression",
            "not an odd law",
            marks=(),
        ),
        config_case(
            "expression-law-not-odd-offset",
            expression_law("s + 1"),
            "model.elements.0.expression",
            "not an odd law",
            marks=(),
        ),
        config_case(
            "expression-law-infinite-at-zero",
            expression_law("s**-1"),
            "model.elements.0.expression",
            "f(0)",
            marks=(),
        ),
        config_case(
            "expression-law-sqrt-of-s",
            expression_law("sqrt(s)"),
            "model.elements.0.expression",
            marks=(),
        ),
        config_case(
            "expression-law-infinite-slope-at-rest",
            expression_law("s * log(abs(s))"),
            "model.elements.0",
            marks=(),
        ),
        config_case(
            "expression-law-vanishingly-small",
            expression_law("s * 1e-320"),
            "model.elements.0",
            code=(0, 2),
        ),
        config_case(
            "matrix-entry-parameter-not-a-number",
            state_space_entry("k", 'parameters = { k = "1.0" }'),
            "model.parameters.k",
            marks=(),
        ),
        config_case(
            "matrix-entry-parameter-bad-name",
            state_space_entry("1.0", 'parameters = { "k-t" = 1.0 }'),
            "model.parameters",
            marks=(),
        ),
    ]
    return cases


EXPRESSION_CASES = expression_cases()

# --------------------------------------------------------------------------- state space

STATE_SPACE_CASES = [
    config_case(
        "state-space-singular-mass",
        edit(
            SUB,
            "  [0.0, 0.0, 0.0, 1.0],\n]\nstiffness = [",
            "  [0.0, 0.0, 1.0, 0.0],\n]\nstiffness = [",
        ),
        "model.mass",
        "singular",
        marks=(),
    ),
    config_case(
        "state-space-ragged-matrix",
        edit(SUB, SUB_MATRIX_ENTRY, "  [0.18, 0.0, 1.0],"),
        "model.stiffness",
        "4 x 4",
        marks=(),
    ),
    config_case(
        "state-space-damper-vector-length",
        edit(SUB, "damper_vector = [1.0, 0.5, 0.0, 0.0]", "damper_vector = [1.0, 0.5]"),
        "model.damper_vector",
        "expected 4 entries",
        marks=(),
    ),
    config_case(
        "state-space-damper-state-did-you-mean",
        edit(SUB, 'damper_state = "q1_dot"', 'damper_state = "q1_dto"'),
        "model.damper_state",
        "did you mean 'q1_dot'?",
        marks=(),
    ),
    config_case(
        "state-space-output-state-unknown",
        edit(SUB, 'output_state = "q1"', 'output_state = "psi"'),
        "model.output_state",
        "'psi'",
        marks=(),
    ),
    config_case(
        "state-space-duplicate-states",
        edit(
            SUB,
            'states = ["q1_dot", "q2_dot", "q1", "q2"]',
            'states = ["q1_dot", "q2_dot", "q1", "q1"]',
        ),
        "model.states",
        "repeated: q1",
        marks=(),
    ),
    config_case(
        "state-space-empty-state-name",
        edit(
            SUB,
            'states = ["q1_dot", "q2_dot", "q1", "q2"]',
            'states = ["q1_dot", "q2_dot", "q1", " "]',
        ),
        "model.states",
        marks=(),
    ),
    config_case(
        "state-space-incomplete-damper",
        edit(SUB, "damper_vector = [1.0, 0.5, 0.0, 0.0]\n", ""),
        "damper_vector",
        marks=(),
    ),
    config_case(
        "state-space-nan-in-matrix",
        edit(SUB, SUB_MATRIX_ENTRY, "  [nan, 0.0, 1.0, 0.0],"),
        "model.stiffness",
        marks=(),
    ),
    config_case(
        "state-space-1e308-in-matrix",
        edit(SUB, SUB_MATRIX_ENTRY, "  [1e308, 0.0, 1e308, 0.0],"),
        "model",
        code=(0, 2),
    ),
]

# --------------------------------------------------------------------------- elements


def _nose_with(element: str) -> Callable[[], str]:
    """The nose gear with one more element (TOML lines of its table)."""
    return edit(NOSE, "[sweep]", f'[[model.elements]]\nname = "e1"\n{element}\n\n[sweep]')


_FREEPLAY_E1 = 'law = "freeplay"\ninput = "theta"\noutput = [1.0, 0.0, 0.0]\nstiffness = 2.4741e6'
_POWER_E1 = (
    'law = "power_damper"\ninput = "theta_dot"\noutput = [1.0, 0.0, 0.0]\ncoefficient = 100.0'
)

ELEMENT_CASES = [
    # found by an adversarial helper (2026-12-18): internal errors on values that passed
    config_case(
        "element-power-exponent-past-its-bound",
        _nose_with(_POWER_E1 + "\nexponent = 345.0"),
        "model.elements.0.exponent",
        "less than or equal to 100",
    ),
    config_case("element-freeplay-gap-1e308", _nose_with(_FREEPLAY_E1 + "\ngap = 1e308"), code=0),
    config_case("element-freeplay-gap-1e-200", _nose_with(_FREEPLAY_E1 + "\ngap = 1e-200"), code=0),
    # its scale underflowed to 0 in the first order's amplitude scan: ZeroDivisionError
    config_case("element-freeplay-gap-5e-324", _nose_with(_FREEPLAY_E1 + "\ngap = 5e-324"), code=0),
    # the first order's scan spanned both gaps: log10(hi / lo) overflowed, an OverflowError
    config_case(
        "element-freeplay-gaps-1e-200-and-1e300",
        _nose_with(
            f'{_FREEPLAY_E1}\ngap = 1e-200\n\n[[model.elements]]\nname = "e2"\n{_FREEPLAY_E1}'
            "\ngap = 1e300"
        ),
        code=0,
    ),
    config_case(
        "element-power-regularization-1e308",
        _nose_with(_POWER_E1 + "\nexponent = 1.5\nregularization = 1e308"),
        code=0,
    ),
    config_case(
        "element-huge-damper-coefficient-1e13",
        edit(NOSE, "damper_coefficient = 2268.0 ", "damper_coefficient = 1e13 "),
        code=0,
    ),
    config_case(
        "element-unknown-law",
        edit(TWO, POWER_LAW, 'law = "viscous"'),
        "model.elements.0.law",
        "'viscous'",
        marks=(),
    ),
    config_case(
        "element-misspelt-law-did-you-mean",
        edit(TWO, POWER_LAW, 'law = "power_dampr"'),
        "model.elements.0.law",
        "did you mean 'power_damper'?",
        marks=(),
    ),
    config_case(
        "element-misspelt-parameter-did-you-mean",
        edit(TWO, "exponent = 1.5", "exponnet = 1.5"),
        "model.elements.0.exponnet",
        "did you mean 'exponent'?",
        marks=(),
    ),
    config_case(
        "element-parameter-of-another-law",
        edit(TWO, "exponent = 1.5", "exponent = 1.5\ngap = 0.1"),
        "model.elements.0",
        "gap",
        marks=(),
    ),
    config_case(
        "element-missing-parameter",
        edit(TWO, "exponent = 1.5\n", ""),
        "model.elements.0",
        "exponent",
        marks=(),
    ),
    config_case(
        "element-negative-gap",
        edit(TWO, POWER_LAW, 'law = "freeplay"', POWER_PARAMETERS, "stiffness = 1.0\ngap = -0.1"),
        "model.elements.0.gap",
        marks=(),
    ),
    config_case(
        "pivot-freeplay-negative",
        edit(FREEPLAY, "pivot_freeplay = 0.0005", "pivot_freeplay = -0.0005"),
        "model.pivot_freeplay",
        marks=(),
    ),
    config_case(
        "pivot-freeplay-string",
        edit(FREEPLAY, "pivot_freeplay = 0.0005", 'pivot_freeplay = "0.0005"'),
        "model.pivot_freeplay",
        "valid number",
        marks=(),
    ),
    config_case(
        "pivot-freeplay-unknown-key",
        edit(FREEPLAY, "pivot_freeplay = 0.0005", "pivot_freeplai = 0.0005"),
        "model.pivot_freeplai",
        "did you mean 'pivot_freeplay'?",
        marks=(),
    ),
    config_case(
        "element-input-wrong-length",
        edit(TWO, 'input = "q2_dot"', "input = [0.0, 1.0]"),
        "model.elements.0.input",
        "expected 4",
        marks=(),
    ),
    config_case(
        "element-output-wrong-length",
        edit(TWO, "output = [0.0, 1.0, 0.0, 0.0]", "output = [0.0, 1.0, 0.0]"),
        "model.elements.0.output",
        "expected 4",
        marks=(),
    ),
    config_case(
        "element-unknown-input-state",
        edit(TWO, 'input = "q2_dot"', 'input = "q2_dto"'),
        "model.elements.0.input",
        "did you mean 'q2_dot'?",
        marks=(),
    ),
    config_case(
        "element-output-all-zero",
        edit(TWO, "output = [0.0, 1.0, 0.0, 0.0]", "output = [0.0, 0.0, 0.0, 0.0]"),
        "model.elements.0.output",
        marks=(),
    ),
    config_case(
        "element-output-missing",
        edit(TWO, "output = [0.0, 1.0, 0.0, 0.0]       # the force enters the q2 equation\n", ""),
        "model.elements.0.output",
        "missing",
        marks=(),
    ),
    config_case(
        "element-duplicate-name-of-legacy-damper",
        edit(TWO, 'name = "orifice_damper"', 'name = "damper"'),
        "model.elements",
        "'damper'",
        marks=(),
    ),
    config_case(
        "element-duplicate-names",
        lambda: (
            TWO
            + '\n[[model.elements]]\nname = "orifice_damper"\nlaw = "cubic"\ninput = "q1"\n'
            + "output = [1.0, 0.0, 0.0, 0.0]\ncoefficient = 1.0\n"
        ),
        "model.elements",
        "orifice_damper",
        marks=(),
    ),
    config_case(
        "element-name-not-an-identifier",
        edit(TWO, 'name = "orifice_damper"', 'name = "orifice damper"'),
        "model.elements.0.name",
        marks=(),
    ),
    config_case(
        "element-sub-linear-power-without-regularization",
        edit(TWO, "exponent = 1.5", "exponent = 0.5"),
        "model.elements.0",
        "regularization",
        marks=(),
    ),
    config_case(
        "element-zero-damper-coefficient",
        edit(TWO, "coefficient = 0.03", "coefficient = 0.0"),
        "model.elements.0",
        marks=(),
    ),
    config_case(
        "element-cubic-zero-coefficient",
        edit(TWO, POWER_LAW, 'law = "cubic"', POWER_PARAMETERS, "coefficient = 0.0"),
        "model.elements.0",
        marks=(),
    ),
    config_case(
        "element-swept-damper-names-nothing",
        edit(TWO, 'output_state = "q1"', 'output_state = "q1"\nswept_damper = "nothing"'),
        "model.swept_damper",
        "'nothing'",
        marks=(),
    ),
    config_case(
        "element-swept-damper-is-not-a-damper",
        edit(
            TWO,
            'output_state = "q1"',
            'output_state = "q1"\nswept_damper = "orifice_damper"',
            POWER_LAW,
            'law = "cubic"',
            "exponent = 1.5\n",
            "",
        ),
        "model.swept_damper",
        "cubic",
        marks=(),
    ),
    config_case(
        "no-elements-and-no-damper",
        lambda: (
            edit(TWO.split("[[model.elements]]")[0], LEGACY_DAMPER_LINES, "")()
            + "[critical_speed]\nvelocity_range = [0.1, 5.0]\n"
        ),
        "model",
        "no nonlinear element",
        marks=(),
    ),
    config_case(
        "elements-not-a-list",
        lambda: edit(
            TWO.split("[[model.elements]]")[0],
            'output_state = "q1"',
            'output_state = "q1"\nelements = "orifice"',
        )(),
        "model.elements",
        marks=(),
    ),
    config_case(
        "swivel-friction-negative-force",
        edit(
            NOSE,
            "damper_coefficient = 2268.0 ",
            "swivel_friction = { force = -200.0, regularization = 0.001 }\ndamper_coefficient = 2268.0 ",
        ),
        "model.swivel_friction.force",
        marks=(),
    ),
]

# --------------------------------------------------------------------------- command line


def _sweep_with(
    text: str, *options: str, output: str | None = "out.csv", mentions=()
) -> Callable[[Path], Setup]:
    def build(work: Path) -> Setup:
        write(work, "gear.toml", text)
        out = ["-o", output] if output is not None else []
        return Setup(["sweep", "gear.toml", *out, *options], tuple(mentions))

    return build


def _output_is_config(work: Path) -> Setup:
    write(work, "gear.toml", TINY)
    return Setup(
        ["sweep", "gear.toml", "-o", "gear.toml", "--format", "csv"],
        ("gear.toml", "is the input"),
        unchanged("gear.toml", TINY),
    )


def _output_is_config_by_link(work: Path) -> Setup:
    write(work, "gear.toml", TINY)
    (work / "link.csv").symlink_to("gear.toml")
    return Setup(
        ["sweep", "gear.toml", "-o", "link.csv"],
        ("link.csv", "is the input"),
        unchanged("gear.toml", TINY),
    )


def _output_is_directory(work: Path) -> Setup:
    write(work, "gear.toml", TINY)
    (work / "out.parquet").mkdir()
    return Setup(["sweep", "gear.toml", "-o", "out.parquet"], ("out.parquet", "is a directory"))


def _simulate(
    *options: str, mentions=(), text: str | Callable[[], str] = TINY
) -> Callable[[Path], Setup]:
    def build(work: Path) -> Setup:
        write(work, "gear.toml", text)
        return Setup(["simulate", "gear.toml", *options], tuple(mentions))

    return build


def _sweep_table(work: Path, name: str = "table.parquet") -> None:
    write(work, "table.toml", TINY)
    result = CliRunner().invoke(
        app, ["sweep", str(work / "table.toml"), "-o", str(work / name), "-q"]
    )
    assert result.exit_code == 0, result.stderr
    (work / "table.toml").unlink()


def _plot(
    *options: str, mentions=(), table: str | None = "table.parquet", content=None
) -> Callable[[Path], Setup]:
    def build(work: Path) -> Setup:
        if content is not None:
            write(work, table, content)
        elif table == "table.parquet":
            _sweep_table(work)
        return Setup(["plot", table or "absent.parquet", *options], tuple(mentions))

    return build


def _init_existing(work: Path) -> Setup:
    write(work, "gear.toml", "# mine\n")
    return Setup(
        ["init", "nose-gear", "-o", "gear.toml"],
        ("gear.toml", "exists already", "--force"),
        unchanged("gear.toml", "# mine\n"),
    )


def _init(*options: str, mentions=()) -> Callable[[Path], Setup]:
    return lambda work: Setup(["init", *options], tuple(mentions))


def _init_onto_directory(work: Path) -> Setup:
    (work / "gear.toml").mkdir()
    return Setup(["init", "nose-gear", "-o", "gear.toml"], ("gear.toml", "directory"))


CLI_CASES = [
    custom(
        "workers-0",
        _sweep_with(TINY, "--workers", "0", mentions=("--workers",)),
        marks=(),
    ),
    custom(
        "workers-minus-1",
        _sweep_with(TINY, "--workers", "-1", mentions=("--workers",)),
        marks=(),
    ),
    custom(
        "workers-not-a-number",
        _sweep_with(TINY, "--workers", "two", mentions=("--workers",)),
        marks=(),
    ),
    custom(
        "validate-workers-0",
        lambda w: Setup(
            ["validate", write(w, "gear.toml", TINY).name, "--workers", "0"], ("--workers",)
        ),
        marks=(),
    ),
    custom(
        "methods-empty", _sweep_with(TINY, "--methods", "", mentions=("--methods", "at least one"))
    ),
    custom("methods-only-commas", _sweep_with(TINY, "--methods", " , ", mentions=("--methods",))),
    custom(
        "methods-unknown-did-you-mean",
        _sweep_with(
            TINY,
            "--methods",
            "perturbation,pertubation",
            mentions=("--methods", "'pertubation'", "did you mean 'perturbation'?"),
        ),
    ),
    custom("format-json", _sweep_with(TINY, "--format", "json", mentions=("--format", "'json'"))),
    custom("format-empty", _sweep_with(TINY, "--format", "", mentions=("--format",))),
    custom(
        "output-suffix-xlsx",
        _sweep_with(TINY, output="out.xlsx", mentions=("out.xlsx", "'.xlsx'")),
    ),
    custom("output-no-suffix", _sweep_with(TINY, output="out", mentions=("out", "suffix"))),
    custom("output-is-the-config", _output_is_config),
    custom("output-is-the-config-by-symlink", _output_is_config_by_link),
    custom(
        "output-parquet-with-format-csv",
        _sweep_with(
            TINY, "--format", "csv", output="m.parquet", mentions=("m.parquet", "--format csv")
        ),
    ),
    custom(
        "output-name-250-characters",
        _sweep_with(TINY, output="a" * 242 + ".parquet", mentions=("250 characters",)),
    ),
    custom(
        "output-into-missing-directory",
        _sweep_with(
            TINY,
            output="missing/out.parquet",
            mentions=("missing/out.parquet", "does not exist"),
        ),
    ),
    custom("output-is-a-directory", _output_is_directory),
    *[
        custom(
            f"scheduler-{label}",
            _sweep_with(TINY_TD_ONE_DAMPER, "--scheduler", address, mentions=("--scheduler",)),
        )
        for label, address in [
            ("foo", "foo"),
            ("empty", ""),
            ("http", "http://x"),
            ("unclosed-ipv6-bracket", "tcp://[::1"),
            ("port-not-a-number", "tcp://host:port"),
        ]
    ],
    custom(
        "scheduler-foo-ignored-without-time-domain",
        _sweep_with(TINY, "--scheduler", "foo", mentions=("--scheduler",)),
        marks=(
            known(
                "exit 0: a malformed --scheduler is silently ignored (and the table written) "
                "when the methods do not include time_domain"
            ),
        ),
    ),
    custom(
        "scheduler-host-label-too-long",
        _sweep_with(
            TINY_TD_ONE_DAMPER,
            "--scheduler",
            "tcp://" + "a" * 300 + ":8786",
            mentions=("--scheduler",),
        ),
        process=True,
        code=(1, 2),
        marks=(
            known(
                "exit 1 after ~21 s: the message 'cannot reach ... (UnicodeError: label too "
                "long)' comes at once, then the process hangs 20 s in distributed's "
                "Client.__del__ and prints 'Exception ignored in ... Traceback ... TimeoutError'"
            ),
        ),
    ),
    custom("simulate-velocity-negative", _simulate("--velocity", "-1", mentions=("--velocity",))),
    custom("simulate-velocity-nan", _simulate("--velocity", "nan", mentions=("--velocity",))),
    custom("simulate-velocity-inf", _simulate("--velocity", "inf", mentions=("--velocity",))),
    custom("simulate-velocity-1e308", _simulate("--velocity", "1e308", mentions=("--velocity",))),
    custom(
        "simulate-velocity-not-a-number",
        _simulate("--velocity", "fast", mentions=("--velocity",)),
        marks=(),
    ),
    custom("simulate-velocity-missing", _simulate(mentions=("--velocity",)), marks=()),
    custom(
        "simulate-duration-0",
        _simulate("--velocity", "300", "--duration", "0", mentions=("--duration",)),
    ),
    custom(
        "simulate-duration-1e12",
        _simulate("--velocity", "300", "--duration", "1e12", mentions=("--duration", "steps")),
    ),
    custom(
        "simulate-duration-negative",
        _simulate("--velocity", "300", "--duration", "-1", mentions=("--duration",)),
    ),
    custom(
        "simulate-duration-nan",
        _simulate("--velocity", "300", "--duration", "nan", mentions=("--duration",)),
    ),
    custom("simulate-cd-zero", _simulate("--velocity", "300", "--cd", "0", mentions=("--cd",))),
    custom("simulate-cd-nan", _simulate("--velocity", "300", "--cd", "nan", mentions=("--cd",))),
    custom(
        "simulate-cd-without-damper",
        _simulate(
            "--velocity",
            "1.5",
            "--cd",
            "1.0",
            mentions=("--cd",),
            text=edit(TWO, LEGACY_DAMPER_LINES, ""),
        ),
    ),
    custom(
        "simulate-plot-gif",
        _simulate("--velocity", "300", "--plot", "h.gif", mentions=("h.gif",)),
    ),
    custom(
        "simulate-plot-missing-directory",
        _simulate("--velocity", "300", "--plot", "missing/h.png", mentions=("missing",)),
    ),
    custom(
        "simulate-output-xlsx",
        _simulate("--velocity", "300", "-o", "h.xlsx", mentions=("h.xlsx",)),
    ),
    custom(
        "plot-missing-table",
        _plot("-o", "p.png", table=None, mentions=("absent.parquet", "not found")),
    ),
    custom(
        "plot-table-without-columns",
        _plot(
            "-o",
            "p.png",
            table="t.csv",
            content="a,b\n1,2\n",
            mentions=("t.csv", "missing columns"),
        ),
        marks=(
            known(
                "the message names 'frame', not the table: 'error: frame: missing columns V, Cd, ...'"
            ),
        ),
    ),
    custom(
        "plot-garbage-parquet",
        _plot(
            "-o",
            "p.png",
            table="t.parquet",
            content=GARBAGE,
            mentions=("t.parquet", "cannot read"),
        ),
    ),
    custom("plot-empty-csv", _plot("-o", "p.png", table="t.csv", content=b"", mentions=("t.csv",))),
    custom(
        "plot-table-suffix-txt",
        _plot("-o", "p.png", table="t.txt", content="V,Cd\n", mentions=("t.txt",)),
    ),
    custom(
        "plot-unknown-state-did-you-mean",
        _plot("-o", "p.png", "--state", "thetta", mentions=("thetta", "did you mean 'theta'?")),
    ),
    custom(
        "plot-unknown-method",
        _plot("-o", "p.png", "--methods", "shoting", mentions=("shoting",)),
    ),
    custom("plot-picture-suffix-gif", _plot("-o", "p.gif", mentions=("p.gif",))),
    custom("init-onto-existing-file", _init_existing),
    custom("init-onto-directory", _init_onto_directory),
    custom(
        "init-unknown-starter",
        _init("nose-gaer", "-o", "g.toml", mentions=("'nose-gaer'", "did you mean 'nose-gear'?")),
    ),
    custom("init-yaml-name", _init("nose-gear", "-o", "g.yaml", mentions=("g.yaml",))),
    custom(
        "init-into-missing-directory",
        _init("nose-gear", "-o", "missing/g.toml", mentions=("missing",)),
    ),
    custom(
        "critical-speed-chart-output-without-study",
        lambda w: Setup(
            ["critical-speed", write(w, "gear.toml", TINY).name, "-o", "c.parquet"], ("-o",)
        ),
    ),
    custom("unknown-command", lambda w: Setup(["shimmer"], ("shimmer",)), marks=()),
    custom(
        "unknown-option",
        _sweep_with(TINY, "--fast", mentions=("--fast",)),
        marks=(),
    ),
]


# --------------------------------------------------------------------------- checkpoints

CHECKPOINT_TEXT = TINY_TD


def _checkpoints(
    work: Path, text: str = CHECKPOINT_TEXT, output: str = "t.parquet", saved: bool = False
) -> Path:
    """A checkpoint directory as an interrupted sweep of ``text`` leaves it: with no batch, or
    with every batch of the run ``saved``."""
    from shimmy_cli.io.checkpoint import Checkpoint, partial_directory, sweep_key
    from shimmy_cli.models.build import load_model
    from shimmy_cli.studies.sweep import plan_sweep, run_sweep

    config = write(work, "gear.toml", text)
    cfg, model = load_model(config)
    plan = plan_sweep(cfg, model, source=str(config))
    directory = partial_directory(work / output)
    checkpoint = Checkpoint(directory, sweep_key([model], plan))
    if saved:
        run_sweep(model, plan, checkpoint=checkpoint)
    checkpoint._release_lock()
    return directory


def _kept(path: Path, content: bytes) -> Callable[[Outcome, Path], None]:
    def after(outcome: Outcome, work: Path) -> None:
        assert path.read_bytes() == content, f"{path} was changed or removed"

    return after


def _foreign_file(resume: bool) -> Callable[[Path], Setup]:
    def build(work: Path) -> Setup:
        write(work, "gear.toml", CHECKPOINT_TEXT)
        partial = work / "t.parquet.partial"
        partial.mkdir()
        (partial / "thesis.txt").write_text("years of work")
        return Setup(
            ["sweep", "gear.toml", "-o", "t.parquet", *(["--resume"] if resume else [])],
            ("t.parquet.partial", "not made by shimmy"),
            _kept(partial / "thesis.txt", b"years of work"),
        )

    return build


def _partial_is_file(work: Path) -> Setup:
    write(work, "gear.toml", CHECKPOINT_TEXT)
    (work / "t.parquet.partial").write_text("notes")
    return Setup(
        ["sweep", "gear.toml", "-o", "t.parquet"],
        ("t.parquet.partial", "not a checkpoint directory"),
        _kept(work / "t.parquet.partial", b"notes"),
    )


def _partial_is_link(work: Path) -> Setup:
    write(work, "gear.toml", CHECKPOINT_TEXT)
    (work / "elsewhere").mkdir()
    (work / "elsewhere" / "keep.txt").write_text("keep")
    (work / "t.parquet.partial").symlink_to("elsewhere")
    return Setup(
        ["sweep", "gear.toml", "-o", "t.parquet"],
        ("t.parquet.partial", "not a checkpoint directory"),
        _kept(work / "elsewhere" / "keep.txt", b"keep"),
    )


def _resume_after_edit(work: Path) -> Setup:
    _checkpoints(work)
    write(work, "gear.toml", edit(CHECKPOINT_TEXT, "[300.0, 600.0]", "[300.0, 650.0]"))
    return Setup(
        ["sweep", "gear.toml", "-o", "t.parquet", "--resume"],
        ("t.parquet.partial", "another config"),
    )


def _tampered_batch(content: bytes) -> Callable[[Path], Setup]:
    def build(work: Path) -> Setup:
        directory = _checkpoints(work)
        batch = directory / "batch_000000.npz"
        batch.write_bytes(content)
        return Setup(
            ["sweep", "gear.toml", "-o", "t.parquet", "--resume"],
            ("batch_000000.npz", "run without --resume"),
            _kept(batch, content),
        )

    return build


def _foreign_batch(work: Path) -> Setup:
    directory = _checkpoints(work)
    batch = directory / "batch_000000.npz"
    with open(batch, "wb") as fh:
        np.savez(fh, key=np.array("another run"), points=np.zeros((1, 3)))
    return Setup(
        ["sweep", "gear.toml", "-o", "t.parquet", "--resume"],
        ("batch_000000.npz", "another run"),
    )


def _no_key(work: Path) -> Setup:
    directory = _checkpoints(work)
    (directory / "key").unlink()
    return Setup(
        ["sweep", "gear.toml", "-o", "t.parquet", "--resume"], ("t.parquet.partial", "no key")
    )


def _checkpoint_file(
    name: str, make: Callable[[Path, Path], None], resume: bool = True
) -> Callable[[Path], Setup]:
    """The directory's ``name`` (key, lock) replaced by what ``make(path, work)`` puts there."""

    def build(work: Path) -> Setup:
        path = _checkpoints(work) / name
        path.unlink()
        make(path, work)
        return Setup(
            ["sweep", "gear.toml", "-o", "t.parquet", *(["--resume"] if resume else [])],
            (name, "not a regular file" if name == "lock" else "run without --resume"),
            lambda outcome, work: _nothing_outside(work),
        )

    return build


def _nothing_outside(work: Path) -> None:
    assert not (work / "outside").exists(), "written through a link out of the checkpoints"


def _saved_batch(change: Callable[[dict], None]) -> Callable[[Path], Setup]:
    """A batch a real sweep saved, its arrays edited by ``change`` and saved under its key."""

    def build(work: Path) -> Setup:
        batch = _checkpoints(work, saved=True) / "batch_000000.npz"
        with np.load(batch) as data:
            arrays = dict(data)
        change(arrays)
        with open(batch, "wb") as fh:
            np.savez(fh, **arrays)
        return Setup(
            ["sweep", "gear.toml", "-o", "t.parquet", "--resume"],
            ("batch_000000.npz", "run without --resume"),
        )

    return build


def _batch_is_a_fifo(work: Path) -> Setup:
    os.mkfifo(_checkpoints(work) / "batch_000000.npz")
    return Setup(
        ["sweep", "gear.toml", "-o", "t.parquet", "--resume"],
        ("batch_000000.npz", "run without --resume"),
    )


def _one_array() -> bytes:
    """A plain .npy file's bytes (np.save), not an archive."""
    import io

    out = io.BytesIO()
    np.save(out, np.zeros(3))
    return out.getvalue()


def _more_columns(arrays: dict) -> None:
    arrays["amplitude"] = np.zeros((arrays["amplitude"].shape[0], 7))


def _status(value: object) -> Callable[[dict], None]:
    def change(arrays: dict) -> None:
        arrays["status"] = np.full(arrays["status"].shape, value)

    return change


CHECKPOINT_CASES = [
    # found by an adversarial helper (2026-12-18): internal errors, a hang, a write out of the
    # directory, and statuses taken as they were
    custom("checkpoint-key-is-a-directory", _checkpoint_file("key", lambda p, w: p.mkdir())),
    custom(
        "checkpoint-key-is-binary",
        _checkpoint_file("key", lambda p, w: p.write_bytes(b"\xff\xfe\x00garbage")),
    ),
    custom("checkpoint-lock-is-a-directory", _checkpoint_file("lock", lambda p, w: p.mkdir())),
    custom(
        "checkpoint-lock-links-out",
        _checkpoint_file("lock", lambda p, w: p.symlink_to(w / "outside")),
    ),
    custom(
        "checkpoint-lock-links-out-fresh-run",
        _checkpoint_file("lock", lambda p, w: p.symlink_to(w / "outside"), resume=False),
    ),
    custom(
        "checkpoint-batch-is-a-fifo",
        _batch_is_a_fifo,
        process=True,  # a read of it would block: the hard timeout ends a regression
    ),
    custom("checkpoint-batch-is-one-array", _tampered_batch(_one_array())),
    custom("checkpoint-batch-of-more-states", _saved_batch(_more_columns)),
    custom("checkpoint-batch-status-numbers", _saved_batch(_status(1))),
    custom("checkpoint-batch-status-unknown", _saved_batch(_status("bogus"))),
    custom("partial-directory-with-foreign-file", _foreign_file(resume=False)),
    custom("partial-directory-with-foreign-file-resume", _foreign_file(resume=True)),
    custom("partial-path-is-a-regular-file", _partial_is_file),
    custom("partial-path-is-a-symlink", _partial_is_link),
    custom("resume-after-editing-the-config", _resume_after_edit),
    custom("tampered-batch-garbage-bytes", _tampered_batch(GARBAGE), marks=()),
    custom("tampered-batch-empty-file", _tampered_batch(b""), marks=()),
    custom(
        "tampered-batch-zip-header-only",
        _tampered_batch(b"PK\x03\x04" + b"\x00" * 60),
        marks=(),
    ),
    custom("batch-of-another-run", _foreign_batch, marks=()),
    custom("checkpoint-directory-without-key", _no_key),
]

CASES = (
    FILE_CASES
    + SYNTAX_CASES
    + VALUE_CASES
    + RUNTIME_CASES
    + EXPRESSION_CASES
    + STATE_SPACE_CASES
    + ELEMENT_CASES
    + CLI_CASES
    + CHECKPOINT_CASES
)


def test_case_ids_are_unique():
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids)), sorted({i for i in ids if ids.count(i) > 1})
    assert len(CASES) >= 120


@pytest.mark.parametrize("case", [c.param() for c in CASES])
def test_input(case: Case, tmp_path: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    setup = case.build(work)
    before = snapshot(work)
    previous = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        if case.process:
            if case.warm:
                first = tmp_path / "first"
                first.mkdir()
                _run_process(case.build(first).args, first, first)
            capture = tmp_path / "capture"
            capture.mkdir()
            outcome = run_process(setup.args, work, capture)
        else:
            outcome = run_in_process(setup.args, work)
    finally:
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])
        for path in work.rglob("*"):  # let pytest remove what a case made unreadable
            if not path.is_symlink():
                path.chmod(0o755)
    check(case, setup, outcome, work, before)
