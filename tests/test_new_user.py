"""What a new user meets first: the package's name and extras, the units on every number,
a CSV table's provenance, the command line's help and output, and the Python API."""

from __future__ import annotations

import importlib.metadata
import re
import sys
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from shimmy_cli import __version__
from shimmy_cli.cli import app
from tests.conftest import CONFIGS

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
BASE = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def requirement_name(spec: str) -> str:
    return re.split(r"[\[<>=!~; ]", spec, maxsplit=1)[0].lower()


# --------------------------------------------------------------------------- packaging


def test_distribution_name_is_not_the_other_projects():
    project = PYPROJECT["project"]
    # "shimmy" on the package index is an unrelated reinforcement-learning project
    assert project["name"] == "landing-gear-shimmy"
    assert project["scripts"] == {"shimmy": "shimmy_cli.cli:main"}
    assert importlib.metadata.version("landing-gear-shimmy") == __version__


def test_no_install_line_names_the_other_project():
    for path in [ROOT / "README.md", ROOT / ".ci" / "run", *ROOT.glob("docs/*.md")]:
        text = path.read_text(encoding="utf-8")
        assert "shimmy[" not in text.replace("landing-gear-shimmy[", ""), path
        assert "pip install shimmy" not in text, path


def test_license_authors_and_classifiers():
    project = PYPROJECT["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License") and "The shimmy developers" in text
    assert project["authors"] == [{"name": "The shimmy developers"}]
    assert "Programming Language :: Python :: 3.11" in project["classifiers"]
    assert "urls" not in project  # none that could be verified


def test_extras_plot_dev_and_test():
    project = PYPROJECT["project"]
    core = {requirement_name(r) for r in project["dependencies"]}
    extras = project["optional-dependencies"]
    assert "matplotlib" not in core and "numba" in core
    assert [requirement_name(r) for r in extras["plot"]] == ["matplotlib"]
    # the test extra holds what the tests import; the dev extra adds the linter and Dask
    assert {"pytest", "hypothesis"} <= {requirement_name(r) for r in extras["test"]}
    assert "landing-gear-shimmy[plot]" in extras["test"]
    assert "ruff" not in str(extras["test"]) and "dask" not in str(extras["test"])
    assert "ruff" in {requirement_name(r) for r in extras["dev"]}
    assert "landing-gear-shimmy[test,dask]" in extras["dev"]
    # README's command installs what .ci/run then runs (pytest, ruff, the Dask tests)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert 'pip install -e ".[dev]"' in readme and 'pip install -e ".[dev]"' in ci


def test_dependency_floors_are_met_by_what_is_tested():
    from packaging.requirements import Requirement  # matplotlib's dependency
    from packaging.version import Version

    extras = PYPROJECT["project"]["optional-dependencies"]
    specs = [*PYPROJECT["project"]["dependencies"], *extras["plot"], *extras["test"]]
    for spec in specs:
        req = Requirement(spec)
        if req.name == "landing-gear-shimmy":
            continue
        (floor,) = [s for s in req.specifier if s.operator == ">="]
        installed = Version(importlib.metadata.version(req.name))
        assert installed in req.specifier, (req.name, str(installed))
        # the floor is the tested release's major.minor, not an older untested one
        assert Version(floor.version).release[:2] == installed.release[:2], (req.name, installed)


def test_plot_without_matplotlib_says_which_extra(tmp_path, monkeypatch):
    table = tmp_path / "t.csv"
    table.write_text("V,Cd,method,status,stability,amp_theta\n1,1,time_domain,ok,stable,0.1\n")
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now fails
    r = invoke("plot", table, "-o", tmp_path / "a.png")
    assert r.exit_code == 2, r.output
    assert r.stderr == (
        "error: shimmy plot needs matplotlib, which is not installed: "
        "pip install 'landing-gear-shimmy[plot]' (or pip install -e \".[plot]\" in a checkout)\n"
    )
    # simulate refuses before it simulates
    r = invoke("simulate", CONFIGS / "nose_gear.toml", "--velocity", "600", "--plot", "h.png")
    assert r.exit_code == 2 and "--plot needs matplotlib" in r.stderr
    assert not (tmp_path / "a.png").exists()


# --------------------------------------------------------------------------- help and completion


def commands():
    import typer.main

    return typer.main.get_command(app).commands


@pytest.mark.parametrize("name", sorted(commands()))
def test_help_shows_every_help_text_as_written(name):
    r = runner.invoke(app, [name, "--help"], env={"COLUMNS": "200"}, terminal_width=200)
    assert r.exit_code == 0, r.output
    shown = " ".join(r.stdout.split())
    command = commands()[name]
    texts = [p.help for p in command.params if getattr(p, "help", None)]
    texts.append(" ".join(command.help.split("\n\n")[0].split()))
    for text in texts:
        for bracket in re.findall(r"\[[^\]]*\]", text):  # "[sweep.parameters]" is no markup
            assert bracket in shown, (name, bracket)
    assert "<bool>" not in shown  # a flag takes no value


def test_critical_speed_help_names_the_tables():
    r = runner.invoke(app, ["critical-speed", "--help"], terminal_width=200)
    assert "With [sweep.parameters] or [sweep.samples]: write the stability chart" in " ".join(
        r.stdout.split()
    )


def test_shell_completion_is_on():
    r = runner.invoke(app, ["--help"])
    assert "--install-completion" in r.stdout and "--show-completion" in r.stdout
    env = {"_SHIMMY_COMPLETE": "complete_bash", "COMP_WORDS": "shimmy cri", "COMP_CWORD": "1"}
    r = runner.invoke(app, [], env=env, prog_name="shimmy")
    assert r.stdout.split() == ["critical-speed"]


def test_version_starts_fast():
    """`shimmy --version` imports no numerical library nor the API's modules (checked in a
    fresh interpreter): its start-up does not grow with the package."""
    import subprocess

    code = (
        "import sys; sys.argv = ['shimmy', '--version']\n"
        "import shimmy_cli.cli as cli\n"
        "try:\n    cli.main()\nexcept SystemExit:\n    pass\n"
        "heavy = ('numpy', 'pandas', 'scipy', 'pydantic', 'matplotlib', 'numba', 'rich')\n"
        "print('heavy:' + ','.join(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.splitlines() == [f"shimmy {__version__}", "heavy:"], out.stdout
