"""Start-up: what `shimmy --version` and `shimmy critical-speed` import (issue #14).

No timings (the machine's load would make them flaky): each command runs in a fresh
interpreter under ``-X importtime`` and the modules it imported are checked by name.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

from shimmy_cli import __version__

ROOT = Path(__file__).resolve().parents[1]
#: Never needed by `--version`: the command line and everything numerical.
NOT_FOR_VERSION = ("typer", "pydantic", "pydantic_core", "numpy", "rich", "yaml", "shimmy_cli.cli")
#: Never needed by `critical-speed` on a TOML config without -o.
NOT_FOR_CRITICAL_SPEED = (
    "pandas", "scipy", "pyarrow", "numba", "matplotlib", "dask", "distributed", "yaml",
    "shimmy_cli.io.table", "shimmy_cli.io.yaml_reader", "shimmy_cli.studies.sweep", "numpy.ma",
    "typer", "click", "pydantic", "pydantic_core", "argparse",
)  # fmt: skip


def imported(cmd: list[str]) -> tuple[subprocess.CompletedProcess, set[str]]:
    """Run ``cmd`` with import timing on; its result and every module it imported."""
    env = {**os.environ, "PYTHONPROFILEIMPORTTIME": "1"}
    env = {k: v for k, v in env.items() if not k.endswith("_COMPLETE")}
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    names = {
        line.rsplit("|", 1)[1].strip()
        for line in r.stderr.splitlines()
        if line.startswith("import time:") and "|" in line
    }
    assert "shimmy_cli" in names, r.stderr[-2000:]  # the timing was on
    return r, names


def console_script() -> str:
    """The installed `shimmy` itself (on PATH a pyenv shim may be a bash script)."""
    real = Path(sys.executable).parent / "shimmy"
    script = str(real) if real.is_file() else shutil.which("shimmy")
    assert script is not None, "the console script is not installed (pip install -e .)"
    return script


def test_version_imports_nothing_but_the_version():
    for cmd in ([sys.executable, "-m", "shimmy_cli", "--version"], [console_script(), "--version"]):
        r, names = imported(cmd)
        assert r.returncode == 0 and r.stdout == f"shimmy {__version__}\n", (cmd, r.stdout)
        assert names.isdisjoint(NOT_FOR_VERSION), (cmd, names & set(NOT_FOR_VERSION))


def test_version_with_more_goes_to_the_command_line():
    """Only `shimmy --version` itself is answered early; the command line answers anything
    more, and a shell-completion request even with --version."""
    r = subprocess.run(
        [sys.executable, "-m", "shimmy_cli", "--version", "--debug"], capture_output=True, text=True
    )
    assert (r.returncode, r.stdout) == (0, f"shimmy {__version__}\n")
    env = {**os.environ, "_SHIMMY_COMPLETE": "complete_bash", "COMP_WORDS": "shimmy cri"}
    r = subprocess.run(
        [console_script(), "--version"], capture_output=True, text=True,
        env={**env, "COMP_CWORD": "1"},
    )  # fmt: skip
    assert (r.returncode, r.stdout.split()) == (0, ["critical-speed"])


def test_critical_speed_imports_no_table_or_plotting_library():
    r, names = imported(
        [sys.executable, "-m", "shimmy_cli", "critical-speed", "configs/nose_gear.toml"]
    )
    assert r.returncode == 0 and "Stability-boundary crossings" in r.stdout, r.stderr[-2000:]
    assert names.isdisjoint(NOT_FOR_CRITICAL_SPEED), names & set(NOT_FOR_CRITICAL_SPEED)


def test_a_command_reads_its_own_parameters_alone(monkeypatch, capsys):
    """`shimmy critical-speed ...` reads that command's parameters only, and `main()` on
    ``sys.argv`` gives the output and exit of the same arguments passed in."""
    from shimmy_cli import cli, command_line
    from tests.clirunner import CliRunner

    monkeypatch.chdir(ROOT)
    read = []
    parameters = command_line.parameters
    monkeypatch.setattr(command_line, "parameters", lambda fn: read.append(fn) or parameters(fn))
    for args in (["critical-speed", "configs/nose_gear.toml", "--json"], ["validate", "--bogus"]):
        passed = CliRunner().invoke(cli.main, args)
        monkeypatch.setattr(sys, "argv", ["shimmy", *args])
        read.clear()
        try:
            cli.main()
            code = 0
        except SystemExit as exc:
            code = exc.code
        out = capsys.readouterr()
        assert code == passed.exit_code, (args, out)
        assert (out.out, out.err) == (passed.stdout, passed.stderr), args
        assert read == [command_line.COMMANDS[args[0]]]  # alone
