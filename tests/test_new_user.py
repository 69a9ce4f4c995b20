"""What a new user meets first: the package's name and extras, the units on every number,
a CSV table's provenance, the command line's help and output, and the Python API."""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from shimmy_cli import __version__, command_line
from shimmy_cli.cli import main as app
from tests.clirunner import CliRunner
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
    assert project["scripts"] == {"shimmy": "shimmy_cli.__main__:main"}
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


@pytest.mark.parametrize("name", sorted(command_line.COMMANDS))
def test_help_shows_every_help_text_as_written(name):
    r = runner.invoke(app, [name, "--help"], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    shown = " ".join(r.stdout.split())
    texts = [
        " ".join(p.spec.help.split()) for p in command_line.parameters(command_line.COMMANDS[name])
    ]
    texts.append(" ".join(command_line.COMMANDS[name].__doc__.split("\n\n")[0].split()))
    for text in texts:
        assert text in shown, (name, text)
    for p in command_line.parameters(command_line.COMMANDS[name]):
        if p.kind is bool:  # a flag takes no value
            assert re.search(rf"{re.escape(p.label)}\s{{2,}}", r.stdout), (name, p.name)


def test_help_lists_every_command_with_its_summary():
    r = runner.invoke(app, ["--help"])
    assert r.exit_code == 0, r.output
    for name, fn in command_line.COMMANDS.items():
        first = " ".join(fn.__doc__.split()).split(". ")[0].rstrip(".")
        assert re.search(rf"^  {name}\s", r.stdout, re.M), name
        assert first in " ".join(r.stdout.split()), name


def test_short_options_bundle_and_take_attached_values(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, ["init", "-ogear.toml"])  # -o gear.toml
    assert r.exit_code == 0 and (tmp_path / "gear.toml").is_file(), r.stderr
    r = runner.invoke(app, ["sweep", "gear.toml", "--methods", "perturbation", "-qo", "t.csv"])
    assert r.exit_code == 0 and r.stderr == "" and (tmp_path / "t.csv").is_file(), r.stderr
    r = runner.invoke(app, ["sweep", "gear.toml", "-bogus"])  # no bundle: named whole
    assert r.exit_code == 2 and r.stderr.startswith("error: No such option: -bogus"), r.stderr


@pytest.mark.parametrize(("value", "code"), [("2", 0), ("2.0", 0), ("2.5", 2), ("two", 2)])
def test_an_integer_option_takes_an_integral_number(value, code):
    r = runner.invoke(app, ["validate", CONFIGS / "nose_gear.toml", "--workers", value])
    assert r.exit_code == code, r.stderr
    if code:
        assert f"Invalid value for '--workers': '{value}' is not a valid integer" in r.stderr


def test_help_comes_first_and_no_command_shows_it():
    r = runner.invoke(app, ["validate", "missing.toml", "--workers", "0", "--help"])
    assert r.exit_code == 0 and r.stdout.startswith("Usage: shimmy validate"), r.output
    r = runner.invoke(app, [])
    assert r.exit_code == 2 and r.stdout == ""
    assert r.stderr.startswith("Usage: shimmy [OPTIONS] COMMAND")
    assert r.stderr.rstrip().splitlines()[-1].startswith("error: Missing command")


def test_critical_speed_help_names_the_tables():
    r = runner.invoke(app, ["critical-speed", "--help"], env={"COLUMNS": "200"})
    assert "With [sweep.parameters] or [sweep.samples]: write the stability chart" in " ".join(
        r.stdout.split()
    )


def test_shell_completion_is_on():
    r = runner.invoke(app, ["--help"])
    assert "--install-completion" in r.stdout and "--show-completion" in r.stdout
    env = {"_SHIMMY_COMPLETE": "complete_bash", "COMP_WORDS": "shimmy cri", "COMP_CWORD": "1"}
    r = runner.invoke(app, [], env=env)
    assert r.stdout.split() == ["critical-speed"]


@pytest.mark.parametrize(
    ("words", "index", "expected"),
    [
        ("shimmy", 1, list(command_line.COMMANDS)),
        ("shimmy s", 1, ["sweep", "simulate"]),
        ("shimmy --ver", 1, ["--version"]),
        ("shimmy sweep gear.toml --wo", 3, ["--workers"]),
        ("shimmy sweep gear.toml --format", 4, ["parquet", "csv"]),
        ("shimmy sweep gear.toml --format c", 4, ["csv"]),
        ("shimmy init s", 2, ["state-space"]),
        ("shimmy sweep", 2, []),  # a file name: the shell offers files
        ("shimmy plot t.csv --crossings", 4, ["first", "all"]),
        ("shimmy nonsense --", 2, []),
        ("shimmy --debug sw", 2, ["sweep"]),  # the command after the root options
        ("shimmy init -o", 3, []),  # a file name, not a kind
        ("shimmy init state-space", 2, ["state-space"]),
        ("shimmy init nose-gear x", 3, []),  # the kind is given
        ("shimmy plot t.csv --crossings", 99, ["first", "all"]),  # past the words: the next
        ("shimmy s", -5, []),  # before the words: the program's own name
    ],
)
def test_completion_offers_what_the_parser_takes(words, index, expected):
    assert command_line.completions(words.split(), index) == expected
    for word in expected:  # every option offered is one the command parses
        if word.startswith("--") and index > 1:
            flags = [f for p in command_line.parameters(command_line.COMMANDS[words.split()[1]])
                     if isinstance(p.spec, command_line.Option) for f in p.spec.flags]  # fmt: skip
            assert word in flags


def test_completion_reads_the_words_one_a_line_as_the_scripts_send_them():
    # a word with a space (a quoted file name) stays one word
    words = "\n".join(["shimmy", "sweep", "my gear.toml", "--format", ""])
    env = {"_SHIMMY_COMPLETE": "complete_bash", "COMP_WORDS": words, "COMP_CWORD": "4"}
    assert runner.invoke(app, [], env=env).stdout.split() == ["parquet", "csv"]


def _shimmy(*args: str, stderr=subprocess.PIPE, env=None, code="", shell=""):
    """The console script as a process, its own ``code`` run before main(), and ``shell``'s
    redirections (``>&-``: a stdout closed before Python starts)."""
    program = (
        f"import sys\n{code}\nsys.argv[0] = 'shimmy'\nfrom shimmy_cli.__main__ import main\nmain()"
    )
    command = [sys.executable, "-c", program, *args]
    if shell:
        command = ["sh", "-c", f'exec "$0" "$@" {shell}', *command]
    env = {**os.environ, **(env or {})}
    return subprocess.run(command, stdout=subprocess.PIPE, stderr=stderr, env=env, timeout=120)


def test_a_closed_stdout_is_one_error_line_not_a_traceback():
    gear = str(CONFIGS / "nose_gear.toml")
    for command in (
        ["critical-speed", gear, "--json"],
        ["critical-speed", gear],
        ["validate", gear],
    ):
        r = _shimmy(*command, shell=">&-")
        assert r.returncode == 1, r.stderr
        assert r.stderr == b"error: standard output is closed; nothing could be printed\n"


def test_a_closed_or_full_stderr_keeps_the_exit_code():
    missing = str(CONFIGS / "no_such_gear.toml")
    assert _shimmy("critical-speed", missing, code="import os; os.close(2)").returncode == 2
    with open("/dev/full", "w") as full:
        assert _shimmy("critical-speed", missing, stderr=full).returncode == 2


def test_a_name_stdout_cannot_encode_is_escaped(tmp_path):
    config = tmp_path / "g.toml"
    config.write_text(
        (CONFIGS / "nose_gear.toml").read_text(encoding="utf-8").replace(
            'name = "gordon-merchant-nose-gear"', 'name = "Bugrad-Fahrwerk-\u03a9"'),
        encoding="utf-8",
    )  # fmt: skip
    for env in (
        {"PYTHONIOENCODING": "ascii"},
        {"LC_ALL": "C", "PYTHONCOERCECLOCALE": "0", "PYTHONUTF8": "0"},
    ):
        r = _shimmy("critical-speed", str(config), env=env)
        assert r.returncode == 0, r.stderr.decode()
        assert b"Stability-boundary crossings: Bugrad-Fahrwerk-\\u03a9 (nose-gear)" in r.stdout


def test_ctrl_c_among_the_imports_is_the_one_line_message():
    # the interrupt arrives while the command line's modules load (the first ~50 ms)
    hook = (
        "class Stop:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'shimmy_cli.cli':\n"
        "            raise KeyboardInterrupt\n"
        "sys.meta_path.insert(0, Stop())"
    )
    r = _shimmy("critical-speed", str(CONFIGS / "nose_gear.toml"), code=hook)
    assert r.returncode == 130
    assert r.stderr.decode() == "error: interrupted; nothing was written\n"


def test_an_unwritable_home_is_one_error_line(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "missing"))
    r = runner.invoke(app, ["--install-completion", "bash"])
    assert r.exit_code == 1 and r.stderr.startswith("error: ") and r.stderr.count("\n") == 1


@pytest.mark.parametrize("shell", ["bash", "zsh", "fish"])
def test_completion_scripts_install_and_name_the_protocol(shell, tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    r = runner.invoke(app, ["--show-completion", shell])
    assert r.exit_code == 0 and "_SHIMMY_COMPLETE=complete_" in r.stdout
    for _ in range(2):  # installing twice adds one line, not two
        r = runner.invoke(app, ["--install-completion", shell])
        assert r.exit_code == 0, r.stderr
    if shell == "fish":
        script = tmp_path / ".config/fish/completions/shimmy.fish"
    else:
        rc = (tmp_path / (".bashrc" if shell == "bash" else ".zshrc")).read_text()
        assert rc.count("source ") == 1, rc
        script = Path(rc.split("source ")[1].strip())
    assert script.read_text() == runner.invoke(app, ["--show-completion", shell]).stdout
    r = runner.invoke(app, ["--show-completion", "tcsh"])
    assert r.exit_code == 2 and "expected one of bash, zsh, fish" in r.stderr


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


# --------------------------------------------------------------------------- units

KNOT_IN_INCHES_PER_SECOND = 1852.0 / 3600.0 / 0.0254  # exact by definition
PAPER_V0 = 196.26  # in/s, Gordon & Merchant's critical speed (README, the paper)


def critical_json(path):
    r = invoke("critical-speed", path, "--json")
    assert r.exit_code == 0, r.stderr
    return json.loads(r.stdout)


def test_json_and_table_carry_the_units():
    report = critical_json(CONFIGS / "nose_gear.toml")
    assert report["units"] == {
        "length": "in",
        "velocity": "in/s",
        "time": "s",
        "angular_frequency": "rad/s",
        "frequency": "Hz",
        "states": {"theta_dot": "rad/s", "theta": "rad", "y": "in"},
        "damper_coefficient": "lbf in s^2/rad^2",
    }
    # the matrices twin declares the same units state by state
    twin = critical_json(CONFIGS / "nose_gear_state_space.toml")
    assert twin["units"] == report["units"]
    text = invoke("critical-speed", CONFIGS / "nose_gear.toml").stdout
    for label in (
        "V in [1, 10000] in/s",
        "V0 (in/s)",
        "d|theta|/d|V-V0| (rad per in/s)",
        "d|y|/d|V-V0| (in per in/s)",
        "dOmega/dV (Eq. 33) (rad/s per in/s)",
        "C_d = 2268 lbf in s^2/rad^2;",
    ):
        assert label in text, label


def test_without_units_nothing_is_labelled(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text(BASE)
    assert critical_json(path)["units"] is None
    text = invoke("critical-speed", path).stdout
    assert "V0 " in text and "in/s" not in text and "V in [1, 10000]:" not in text


def test_units_of_an_unknown_state_are_refused(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text(BASE + '[units]\nlength = "in"\nstates = { thetaa = "rad" }\n')
    r = invoke("validate", path)
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {path}: invalid configuration:\n  - units: states: 'thetaa' is not one of the "
        "states ['theta_dot', 'theta', 'y']; did you mean 'theta'?\n"
    )


def test_simulate_prints_and_plots_units(tmp_path):
    png = tmp_path / "h.png"
    args = ("simulate", CONFIGS / "nose_gear.toml", "--velocity", "600", "--duration", "0.2")
    r = invoke(*args, "--plot", png)
    assert r.exit_code == 0, r.stderr
    first = r.stdout.splitlines()[0]
    assert first.startswith("V = 600 in/s, C_d = 2268 lbf in s^2/rad^2: ")
    from shimmy_cli.io.config import load_config
    from shimmy_cli.io.units import model_units
    from shimmy_cli.plotting import history_figure

    units = model_units(load_config(CONFIGS / "nose_gear.toml")).states
    t = np.linspace(0.0, 1.0, 5)
    fig = history_figure(t, np.zeros((5, 3)), ["theta_dot", "theta", "y"], units=units)
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels == ["theta_dot (rad/s)", "theta (rad)", "y (in)", "theta (rad)"]
    assert fig.axes[2].get_xlabel() == "time t (s)"
    assert fig.axes[3].get_xlabel() == "theta_dot (rad/s)"  # the phase portrait


def test_simulate_amplitudes_carry_their_states_units():
    r = invoke("simulate", CONFIGS / "nose_gear.toml", "--velocity", "600", "--duration", "0.2")
    assert r.exit_code == 0, r.stderr
    lines = r.stdout.splitlines()
    for state, unit in (("theta_dot", "rad/s"), ("theta", "rad"), ("y", "in")):
        (line,) = [x for x in lines if x.startswith(f"  amplitude of {state}: ")]
        assert line.endswith(f" {unit}"), line


@pytest.fixture(scope="module")
def knots_table(tmp_path_factory):
    """A sweep given in knots: the table has V (in/s) and V_kn."""
    work = tmp_path_factory.mktemp("knots")
    config = work / "kn.toml"
    config.write_text(
        BASE + '[sweep]\nvelocity = { start = 5.0, stop = 60.0, num = 12, unit = "kn" }\n'
        "methods = ['perturbation']\n"
        '[units]\nlength = "in"\nforce = "lbf"\n'
    )
    table = work / "kn.parquet"
    r = invoke("sweep", config, "-o", table, "-q")
    assert r.exit_code == 0, r.stderr
    return table


def test_sweep_metadata_says_each_columns_unit(knots_table):
    from shimmy_cli.io.table import read_metadata

    units = read_metadata(knots_table)["units"]
    assert units["velocity"] == "in/s" and units["sweep_velocity"] == "kn"
    columns = units["columns"]
    assert columns["V"] == "in/s" and columns["V_kn"] == "kn"
    assert columns["amp_theta"] == "rad" and columns["amp_y"] == "in"
    assert columns["Cd"] == "lbf in s^2/rad^2" and columns["frequency_hz"] == "Hz"


def test_a_sweep_in_knots_is_plotted_in_knots(knots_table):
    import pandas as pd

    from shimmy_cli.io.table import read_metadata
    from shimmy_cli.plotting import amplitude_figure

    frame = pd.read_parquet(knots_table)
    fig = amplitude_figure(frame, metadata=read_metadata(knots_table), degrees=True)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "taxi velocity V (kn)"
    assert ax.get_ylabel() == "amplitude of theta (deg)"
    curve = max(ax.get_lines(), key=lambda line: len(line.get_xdata()))
    assert max(curve.get_xdata()) == pytest.approx(60.0)  # knots, not 1215 in/s
    (v0,) = [line for line in ax.get_lines() if line.get_linestyle() == ":"]
    assert v0.get_xdata()[0] == pytest.approx(PAPER_V0 / KNOT_IN_INCHES_PER_SECOND, rel=1e-4)
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(t.startswith("$V_0$ = 9.69 kn") for t in legend), legend
    assert "damper $C_d$ (lbf in s^2/rad^2)" in legend


def test_degrees_only_for_an_angle(knots_table, tmp_path):
    r = invoke("plot", knots_table, "-o", tmp_path / "a.png", "--state", "y", "--degrees")
    assert r.exit_code == 2
    assert "the amplitude of y is in in, not an angle in rad" in r.stderr


def test_the_bundled_config_plots_in_inches_per_second(tmp_path):
    """README's own commands: sweep the bundled nose gear, plot it; the axis says in/s."""
    import pandas as pd

    from shimmy_cli.plotting import amplitude_figure

    cfg_text = (CONFIGS / "nose_gear.toml").read_text()
    config = tmp_path / "g.toml"
    config.write_text(
        cfg_text.replace(
            "velocity = { start = 150.0, stop = 1500.0, num = 28 }", "velocity = [300.0, 600.0]"
        ).replace(
            'methods = ["perturbation", "harmonic_balance", "time_domain"]',
            "methods = ['perturbation']",
        )
    )
    table = tmp_path / "t.parquet"
    assert invoke("sweep", config, "-o", table, "-q").exit_code == 0
    from shimmy_cli.io.table import read_metadata

    fig = amplitude_figure(pd.read_parquet(table), metadata=read_metadata(table))
    assert fig.axes[0].get_xlabel() == "taxi velocity V (in/s)"
    assert fig.axes[0].get_ylabel() == "amplitude of theta (rad)"


CHART_GRID = (
    "[sweep]\nvelocity = [300.0]\n[sweep.parameters]\n"
    "mechanical_trail = [1.0, 3.0, 6.0]\npivot_damping = [500.0, 2268.0]\n"
    "[critical_speed]\ngrid_points = 201\n"
)


@pytest.fixture(scope="module")
def chart_table(tmp_path_factory):
    """A stability chart of the bundled nose gear (with its [units]) over two parameters."""
    work = tmp_path_factory.mktemp("chart")
    text = (CONFIGS / "nose_gear.toml").read_text()
    body, units = text.split("[sweep]")[0], text[text.index("\n[units]") :]
    config = work / "c.toml"
    config.write_text(
        body.replace("[critical_speed]\n", "[old_critical_speed]\n").split("[old_critical_speed]")[
            0
        ]
        + CHART_GRID
        + units
    )
    table = work / "chart.parquet"
    r = invoke("critical-speed", config, "-o", table)
    assert r.exit_code == 0, r.stderr
    return config, table, r.stdout


def test_the_chart_says_the_velocity_unit(chart_table, tmp_path):
    import pandas as pd

    from shimmy_cli.io.table import read_metadata
    from shimmy_cli.plotting import chart_figure

    config, table, printed = chart_table
    assert "V0 (in/s)" in printed
    chart, meta = pd.read_parquet(table), read_metadata(table)
    assert meta["units"]["columns"]["V0"] == "in/s"
    fig = chart_figure(chart, parameters=meta["parameters"], velocity_unit="in/s")
    assert fig.axes[1].get_ylabel() == "first shimmy speed V0 (in/s)"  # the colour bar
    fig = chart_figure(chart, parameters=meta["parameters"], x="mechanical_trail",
                       velocity_unit="in/s")  # fmt: skip
    assert fig.axes[0].get_ylabel() == "critical speed V0 (in/s)"
    r = invoke("plot", table, "-o", tmp_path / "c.png")
    assert r.exit_code == 0, r.stderr
    r = invoke("critical-speed", config, "--json")
    assert json.loads(r.stdout)["units"]["velocity"] == "in/s"


def test_tables_into_a_pipe_are_never_cut(tmp_path):
    """CliRunner's stdout is no terminal: every cell whole, however wide the table."""
    long_names = "\n".join(
        f"{name} = [{v}]"
        for name, v in (("mechanical_trail", 3.0), ("pivot_damping", 2268.0),
                        ("pivot_stiffness", 2.4741e6), ("tire_lateral_stiffness", 6861.4),
                        ("relaxation_length", 10.24), ("contact_half_length", 6.72))
    )  # fmt: skip
    config = tmp_path / "wide.toml"
    config.write_text(
        BASE.replace("[critical_speed]", "[old]").split("[old]")[0]
        + "[sweep]\nvelocity = [300.0]\n[sweep.parameters]\n"
        + long_names
        + "\n[critical_speed]\ngrid_points = 201\n"
    )
    r = invoke("critical-speed", config)
    assert r.exit_code == 0, r.stderr
    assert "…" not in r.stdout
    header = next(line for line in r.stdout.splitlines() if "tire_lateral_stiffness" in line)
    assert len(header) > 80  # wider than a terminal's default: not squeezed
    for word in ("contact_half_length", "criticality", "destabilizing", "supercritical"):
        assert word in r.stdout


# --------------------------------------------------------------------------- CSV provenance


@pytest.fixture(scope="module")
def csv_sweep(tmp_path_factory):
    """The bundled nose gear swept to CSV at three speeds (perturbation and harmonic balance)."""
    work = tmp_path_factory.mktemp("csv")
    text = (CONFIGS / "nose_gear.toml").read_text()
    config = work / "g.toml"
    config.write_text(
        text.replace(
            "velocity = { start = 150.0, stop = 1500.0, num = 28 }",
            "velocity = [150.0, 300.0, 600.0]",
        ).replace(
            'methods = ["perturbation", "harmonic_balance", "time_domain"]',
            'methods = ["perturbation", "harmonic_balance"]',
        )
    )
    table = work / "results.csv"
    r = invoke("sweep", config, "-o", table, "-q")
    assert r.exit_code == 0, r.stderr
    return config, table


def test_csv_has_a_sidecar_with_the_parquets_metadata(csv_sweep, tmp_path):
    import hashlib

    from shimmy_cli.io.table import read_metadata, sidecar_path

    config, table = csv_sweep
    side = sidecar_path(table)
    assert side == table.with_name("results.csv.json") and side.is_file()
    raw = json.loads(side.read_text())
    assert raw["table"] == "results.csv"
    assert raw["table_sha256"] == hashlib.sha256(table.read_bytes()).hexdigest()
    meta = read_metadata(table)
    assert meta == raw["metadata"]
    # the same keys as the Parquet of the same sweep
    parquet = tmp_path / "results.parquet"
    assert invoke("sweep", config, "-o", parquet, "-q").exit_code == 0
    pq_meta = read_metadata(parquet)
    assert set(meta) == set(pq_meta)
    for key in ("config", "methods", "units", "config_file", "shimmy_version"):
        assert meta[key] == pq_meta[key], key
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.parquet"]  # no sidecar


def test_plot_of_a_csv_uses_its_sidecar(csv_sweep):
    import pandas as pd

    from shimmy_cli.io.table import read_metadata
    from shimmy_cli.plotting import amplitude_figure

    _, table = csv_sweep
    fig = amplitude_figure(pd.read_csv(table), metadata=read_metadata(table))
    ax = fig.axes[0]
    assert ax.get_ylabel() == "amplitude of theta (rad)"  # the output state, not theta_dot
    assert ax.get_title() == "gordon-merchant-nose-gear"
    (v0,) = [line for line in ax.get_lines() if line.get_linestyle() == ":"]
    assert v0.get_xdata()[0] == pytest.approx(PAPER_V0, rel=1e-4)
    r = invoke("plot", table, "-o", table.with_name("a.png"))
    assert r.exit_code == 0, r.stderr


def test_a_changed_csv_or_a_foreign_sidecar_is_refused(csv_sweep, tmp_path):
    import shutil

    from shimmy_cli.io.table import sidecar_path

    config, table = csv_sweep
    copy = tmp_path / "results.csv"
    shutil.copy(table, copy)
    shutil.copy(sidecar_path(table), sidecar_path(copy))
    with copy.open("a") as fh:
        fh.write("\n")  # edited after shimmy wrote it
    r = invoke("plot", copy, "-o", tmp_path / "a.png")
    assert r.exit_code == 2
    assert "results.csv.json: describes another version of results.csv" in r.stderr
    # a file of the user's own where the sidecar would go is never overwritten
    mine = tmp_path / "mine.csv"
    sidecar_path(mine).write_text('{"my": "notes"}')
    r = invoke("sweep", config, "-o", mine, "-q")
    assert r.exit_code == 2
    assert "mine.csv.json, which exists and was not made by shimmy" in r.stderr
    assert sidecar_path(mine).read_text() == '{"my": "notes"}' and not mine.exists()
    # without a sidecar a CSV still plots, with what the table alone says
    bare = tmp_path / "bare.csv"
    shutil.copy(table, bare)
    r = invoke("plot", bare, "-o", tmp_path / "b.png")
    assert r.exit_code == 0, r.stderr


# --------------------------------------------------------------------------- critical-speed


ONE_MODE = """
[model]
kind = "state-space"
states = ["v", "x"]
mass = [[1.0, 0.0], [0.0, 1.0]]
stiffness = [[{c}, 1.0], [-1.0, 0.0]]     # v' + c v + x = 0, x' = v
stiffness_velocity = [[0.0, 0.0], [0.0, 0.0]]
damper_state = "v"
damper_vector = [1.0, 0.0]
damper_coefficient = 1.0
[critical_speed]
velocity_range = [1.0, 100.0]
grid_points = 50
"""


@pytest.mark.parametrize("damping, verdict", [(0.1, "stable"), (-0.1, "unstable")])
def test_no_crossing_says_whether_rest_is_stable(tmp_path, damping, verdict):
    """x'' + c x' + x = 0 for every V: eigenvalues -c/2 +- i sqrt(1 - c^2/4)."""
    path = tmp_path / "one.toml"
    path.write_text(ONE_MODE.format(c=damping))
    report = critical_json(path)
    assert report["crossings"] == []
    assert report["rest"] == [{"from": 1.0, "to": 100.0, "stability": verdict}]
    r = invoke("critical-speed", path)
    assert r.stdout.strip().endswith(
        f"no crossing of the stability boundary in this range; rest is {verdict} throughout."
    )


def test_rest_between_crossings():
    # README, after the paper: stable below V0 = 196.26 in/s, unstable up to 5948.3, stable
    # again; with +/- 0.0005 rad of pivot freeplay unstable at every speed below 6177.8
    rest = critical_json(CONFIGS / "nose_gear.toml")["rest"]
    assert [r["stability"] for r in rest] == ["stable", "unstable", "stable"]
    assert rest[0]["to"] == pytest.approx(PAPER_V0, rel=1e-4)
    assert rest[1]["to"] == pytest.approx(5948.3, rel=1e-4)
    freeplay = critical_json(CONFIGS / "pivot_freeplay.toml")["rest"]
    assert [r["stability"] for r in freeplay] == ["unstable", "stable"]
    assert freeplay[0]["to"] == pytest.approx(6177.8, rel=1e-4)
    text = invoke("critical-speed", CONFIGS / "pivot_freeplay.toml").stdout
    assert "Rest (linearization): unstable on [1, 6177.76" in text


# --------------------------------------------------------------------------- simulate


def test_simulate_writes_messages_to_stderr_and_has_json(tmp_path):
    history = tmp_path / "h.csv"
    args = ("simulate", CONFIGS / "nose_gear.toml", "--velocity", "600", "--duration", "0.2")
    text = invoke(*args, "-o", history)
    assert text.exit_code == 0, text.stderr
    assert "wrote" not in text.stdout
    assert text.stderr == f"wrote {len(pd_read_csv(history))} samples of 0.2 s to {history}\n"
    r = invoke(*args, "--json", "-o", history)
    assert r.exit_code == 0, r.stderr
    (line,) = r.stdout.splitlines()  # exactly one JSON object
    out = json.loads(line)
    assert out["status"] == "ok" and out["velocity"] == 600.0
    assert out["damper_coefficient"] == 2268.0 and out["history"] == str(history)
    assert out["frequency_hz"] == pytest.approx(out["omega"] / (2 * np.pi))
    # README, from the paper's gear: at 600 in/s theta settles to 0.01282 rad at 17.93 Hz
    assert out["amplitude"]["theta"] == pytest.approx(0.01282, rel=1e-3)
    assert out["frequency_hz"] == pytest.approx(17.93, rel=1e-3)
    assert out["units"]["velocity"] == "in/s" and out["units"]["states"]["theta"] == "rad"
    assert r.stderr.startswith("wrote ")
    # the text gives the same numbers
    assert f"  amplitude of theta: {out['amplitude']['theta']:.6g} rad" in text.stdout


def test_simulate_json_below_v0_has_no_cycle():
    # 100 in/s is below the paper's V0 = 196.26 in/s: the gear returns to rest
    r = invoke("simulate", CONFIGS / "nose_gear.toml", "--velocity", "100", "--duration", "0.1",
               "--json")  # fmt: skip
    out = json.loads(r.stdout)
    assert out["status"] == "no_cycle" and out["omega"] is None
    assert out["amplitude"] == {"theta_dot": 0.0, "theta": 0.0, "y": 0.0}
    assert r.stderr == ""


def pd_read_csv(path):
    import pandas as pd

    return pd.read_csv(path)


# --------------------------------------------------------------------------- sweep wording


@pytest.mark.parametrize(
    "study, points", [("", 6), ("[sweep.parameters]\nmechanical_trail = [2.5, 3.5]\n", 12)]
)
def test_progress_counts_runs_and_the_summary_points(tmp_path, study, points):
    config = tmp_path / "g.toml"
    config.write_text(
        BASE + "[sweep]\nvelocity = [300.0, 600.0]\ndamper_coefficient = [1134.0, 2268.0, 4536.0]\n"
        "methods = ['perturbation', 'harmonic_balance']\n" + study
    )
    r = invoke("sweep", config, "-o", tmp_path / "t.parquet")
    assert r.exit_code == 0, r.stderr
    lines = r.stderr.splitlines()
    progress = [line for line in lines if line.startswith("progress: ")]
    assert progress[-1].startswith(
        f"progress: {2 * points}/{2 * points} runs ({points} points x 2 methods; "
    )
    (summary,) = [line for line in lines if line.startswith("swept ")]
    assert (
        f"= {points} points with perturbation, harmonic_balance ({2 * points} runs) in " in summary
    )
    assert summary.endswith("table rows by status:")


# --------------------------------------------------------------------------- stability chart


@pytest.fixture(scope="module")
def trail_chart(tmp_path_factory):
    """V0 against the mechanical trail: each trail has two crossings (near 200 and 6000 in/s
    for the paper's trail), so drawing both squashes the first."""
    work = tmp_path_factory.mktemp("trail")
    config = work / "t.toml"
    config.write_text(
        BASE.split("[critical_speed]")[0]
        + "[sweep]\nvelocity = [300.0]\n[sweep.parameters]\nmechanical_trail = [2.0, 3.0, 4.0]\n"
        + "[critical_speed]\ngrid_points = 201\n"
    )
    table = work / "chart.csv"
    r = invoke("critical-speed", config, "-o", table)
    assert r.exit_code == 0, r.stderr
    return table


def chart_lines(table, **kwargs):
    from shimmy_cli.plotting import chart_figure

    frame = pd_read_csv(table)
    fig = chart_figure(frame, parameters=["mechanical_trail"], **kwargs)
    return {ln.get_label() for ln in fig.axes[0].get_lines() if not ln.get_label().startswith("_")}


def test_chart_draws_the_first_crossing_unless_asked(trail_chart, tmp_path):
    frame = pd_read_csv(trail_chart)
    assert set(frame["crossing"]) == {0, 1}
    assert chart_lines(trail_chart) == {"crossing 0"}
    assert chart_lines(trail_chart, crossings="all") == {"crossing 0", "crossing 1"}
    assert chart_lines(trail_chart, crossings=[1]) == {"crossing 1"}
    for option in ("first", "all", "0,1", "1"):
        r = invoke("plot", trail_chart, "-o", tmp_path / "c.png", "--crossings", option)
        assert r.exit_code == 0, (option, r.stderr)
    r = invoke("plot", trail_chart, "-o", tmp_path / "d.png", "--crossings", "5")
    assert r.exit_code == 2
    assert "crossings: the chart has no crossing 5; its crossings are 0, 1" in r.stderr
    r = invoke("plot", trail_chart, "-o", tmp_path / "d.png", "--crossings", "second")
    assert r.exit_code == 2 and "expected first, all, or crossing indices" in r.stderr
    assert not (tmp_path / "d.png").exists()


# --------------------------------------------------------------------------- Python API


def test_readme_api_example_runs(tmp_path, monkeypatch, capsys):
    """README's "Python API" block, run as written from a directory with the configs."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"## Python API\n.*?```python\n(.*?)```", text, re.S).group(1)
    (tmp_path / "configs").symlink_to(CONFIGS, target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "V0 = 196.26 in/s (supercritical)"  # the paper's V0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "amplitude.png", "configs", "nose_gear.csv", "nose_gear.csv.json",
    ]  # fmt: skip
    table, report = namespace["table"], namespace["report"]
    at = table[table.V == 600.0].set_index(["method", "Cd"])["amp_theta"]
    # first order (Eq. 32): amplitude = d|theta|/dV (V - V0), the report's slope
    first = report["crossings"][0]
    slope = first["amplitude_slope"]["theta"]
    assert at["perturbation", 2268.0] == pytest.approx(slope * (600.0 - first["V0"]), rel=1e-9)
    # exact 1/C_d scaling (Eq. 2), and harmonic balance below the first-order line far from V0
    for method in ("perturbation", "harmonic_balance"):
        assert at[method, 1134.0] == pytest.approx(2 * at[method, 2268.0], rel=1e-9)
    assert at["harmonic_balance", 2268.0] < at["perturbation", 2268.0]
    assert "theta" in namespace["at_600"].to_string()


def test_public_names_and_a_cheap_import():
    import subprocess

    import shimmy_cli

    assert set(shimmy_cli.__all__) >= {
        "load_config", "load_model", "build_model", "critical_speeds", "sweep",
        "stability_chart", "plot", "read_table", "write_table", "units", "rest_stability",
    }  # fmt: skip
    for name in shimmy_cli.__all__:
        assert getattr(shimmy_cli, name) is not None, name
        assert name in dir(shimmy_cli)
    with pytest.raises(AttributeError):
        shimmy_cli.run_everything  # noqa: B018
    code = (
        "import sys, shimmy_cli\n"
        "print(sorted(m for m in ('numpy', 'pandas', 'shimmy_cli.api') if m in sys.modules))\n"
        "shimmy_cli.load_config\n"
        "print('shimmy_cli.api' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:2] == ["[]", "True"]


def test_api_raises_shimmys_errors(tmp_path):
    import shimmy_cli as shimmy
    from shimmy_cli.errors import ConfigError

    with pytest.raises(ConfigError, match="config file not found"):
        shimmy.critical_speeds(tmp_path / "absent.toml")
    with pytest.raises(ConfigError, match=r"critical_speed.velocity_range: .*low < high"):
        shimmy.critical_speeds(CONFIGS / "nose_gear.toml", velocity_range=(50.0, 1.0))
    with pytest.raises(ConfigError, match="workers: expected a whole number >= 1"):
        shimmy.sweep(CONFIGS / "nose_gear.toml", workers=0)
    with pytest.raises(ConfigError, match=r"needs \[sweep.parameters\] or \[sweep.samples\]"):
        shimmy.stability_chart(CONFIGS / "nose_gear.toml")
    with pytest.raises(ConfigError, match="unknown method 'harmonic'"):
        shimmy.sweep(CONFIGS / "nose_gear.toml", methods=["harmonic"])
    with pytest.raises(ConfigError, match="expected a config file path or a ShimmyConfig"):
        shimmy.build_model({"model": {}})


def test_api_tables_round_trip_with_their_metadata(tmp_path):
    import shimmy_cli as shimmy

    config = tmp_path / "g.toml"
    config.write_text(BASE + "[sweep]\nvelocity = [300.0]\nmethods = ['perturbation']\n")
    table = shimmy.sweep(config)
    assert table.attrs["shimmy"]["config_file"] == str(config)
    for name in ("t.parquet", "t.csv"):
        back = shimmy.read_table(shimmy.write_table(table, tmp_path / name))
        assert back.attrs["shimmy"]["methods"] == ["perturbation"]
        assert list(back.columns) == list(table.columns)
    model = shimmy.build_model(config)
    assert list(model.states) == ["theta_dot", "theta", "y"]
    assert shimmy.units(config).velocity is None  # BASE has no [units]
    assert shimmy.units(CONFIGS / "nose_gear.toml").states["y"] == "in"
    rest = shimmy.rest_stability(model, (1.0, 50.0))
    assert rest == [{"from": 1.0, "to": 50.0, "stability": "stable"}]  # below V0


@pytest.mark.parametrize("velocity_range", [(1.0, 1e4, 3.0), (2.0, 1.0), "ab", (1.0, np.inf), None])
def test_rest_stability_refuses_a_range_it_cannot_read(velocity_range):
    # a third value had been ignored, and a reversed range a plain ValueError
    import shimmy_cli as shimmy
    from shimmy_cli.errors import ConfigError

    model = shimmy.build_model(CONFIGS / "nose_gear.toml")
    with pytest.raises(ConfigError, match="velocity_range: expected \\(low, high\\)"):
        shimmy.rest_stability(model, velocity_range)
    with pytest.raises(ConfigError, match="model: expected a ShimmyModel"):
        shimmy.rest_stability(CONFIGS / "nose_gear.toml", (1.0, 2.0))


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda s, frame: s.load_config(None), "path: expected a config file path, got NoneType"),
        (lambda s, frame: s.load_config(b"x.toml"), "path: expected a config file path, got bytes"),
        (lambda s, frame: s.load_config({}), "path: expected a config file path, got dict"),
        (lambda s, frame: s.units(None), "config: expected a config file path or a ShimmyConfig"),
        (lambda s, frame: s.write_table(None, "t.csv"), "frame: expected a pandas DataFrame"),
        (lambda s, frame: s.write_table(frame, None), "path: expected a .parquet or .csv path"),
        (lambda s, frame: s.read_table(None), "path: expected the path of a table"),
        (lambda s, frame: s.plot(None, "a.png"), "table: expected a DataFrame or the path"),
        (lambda s, frame: s.plot(frame, 3), "path: expected a .png, .svg or .pdf path, got int"),
        (lambda s, frame: s.write_table(frame, "t.csv", metadata=5), "metadata: expected a dict"),
        (
            lambda s, frame: s.critical_speeds(CONFIGS / "nose_gear.toml", velocity_range=5),
            "velocity_range: expected \\(low, high\\), got int",
        ),
        (lambda s, frame: s.sweep(CONFIGS / "nose_gear.toml", methods=5), "got int"),
        (
            lambda s, frame: s.critical_speeds(CONFIGS / "nose_gear.toml", verify="no"),
            "verify: expected True or False, got 'no'",
        ),
        (lambda s, frame: s.plot(frame, "a.png", degrees="yes"), "degrees: expected True or"),
        (
            lambda s, frame: s.sweep(CONFIGS / "nose_gear.toml", methods="perturbation"),
            "methods: expected a list of method names, e.g. \\['perturbation'\\], got str",
        ),
    ],
)
def test_the_api_names_an_argument_of_the_wrong_type(call, message):
    # each had raised a bare TypeError or AttributeError from deep inside (round-2 F12), or
    # read a string of methods letter by letter ("unknown method 'p'")
    import pandas as pd

    import shimmy_cli as shimmy
    from shimmy_cli.errors import ConfigError

    pytest.importorskip("matplotlib")
    with pytest.raises(ConfigError, match=message):
        call(shimmy, pd.DataFrame({"V": [1.0]}))


@pytest.mark.parametrize(
    ("name", "value"),
    [("SHIMMY_KERNELS", "foo"), ("SHIMMY_KERNELS", "numbа"), ("SHIMMY_SHAPED_WINDOWS", "false")],
)
def test_an_environment_variable_shimmy_cannot_read_is_one_message(name, value):
    # a typo had silently been the default
    r = runner.invoke(app, ["critical-speed", str(CONFIGS / "nose_gear.toml")], env={name: value})
    assert r.exit_code == 2 and r.stdout == ""
    assert r.stderr.startswith(f"error: {name}=") and "expected one of" in r.stderr
    # empty is unset (the default), and tab completion never fails on it
    r = runner.invoke(
        app, ["critical-speed", str(CONFIGS / "nose_gear.toml"), "--json"], env={name: ""}
    )
    assert r.exit_code == 0, r.stderr
    words = {"_SHIMMY_COMPLETE": "complete_bash", "COMP_WORDS": "shimmy cri", "COMP_CWORD": "1"}
    assert runner.invoke(app, [], env={name: value, **words}).stdout.split() == ["critical-speed"]


def _words() -> object:
    """Words a command line is made of: every command's flags, values, junk and a missing
    config file (so that no command gets as far as real work)."""
    from hypothesis import strategies as st

    flags = sorted({f for fn in command_line.COMMANDS.values()
                    for p in command_line.parameters(fn) if isinstance(p.spec, command_line.Option)
                    for f in p.spec.flags})  # fmt: skip
    junk = ["--", "-", "-x", "--bogus", "--workers=", "-qo", "-3", "1e999", "nan", "2.0", "=",
            "--json=1", "'", "\x00", "é", "missing.toml", "missing.yaml", "t.csv", "-h"]  # fmt: skip
    return st.lists(st.sampled_from(flags + junk) | st.text(max_size=4), max_size=6)


def test_any_command_line_ends_in_a_message_and_a_code(tmp_path, monkeypatch):
    """No command line crashes the parser: help (0) or one error line (2), never a
    traceback, for any words after any command or none (none reaching real work)."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from shimmy_cli.errors import ShimmyError

    work, home = tmp_path / "work", tmp_path / "home"
    work.mkdir(), home.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("HOME", str(home))
    names = [*sorted(command_line.COMMANDS), "", "--debug", "bogus"]

    @settings(max_examples=400, deadline=None)
    @given(name=st.sampled_from(names), words=_words())
    def check(name, words):
        args = [name, *words] if name else list(words)
        if "init" in args or "--install-completion" in args:
            return  # they write files: their own tests cover them
        r = runner.invoke(app, args)
        if "--debug" in args and isinstance(r.exception, ShimmyError):
            return  # --debug shows the error's traceback: what it is for
        assert r.exception is None or isinstance(r.exception, SystemExit), (args, r.exception)
        assert r.exit_code in (0, 2), (args, r.exit_code, r.stderr)
        if r.exit_code == 2:
            last = r.stderr.rstrip("\n").splitlines()[-1]
            assert last.startswith("error: ") and "Traceback" not in r.stderr, (args, r.stderr)
        assert not any(work.iterdir()), args  # nothing written

    check()


def test_a_message_writes_no_control_character_raw(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, ["validate", "gear\r\x1b[2Kfake.toml"])
    assert r.exit_code == 2
    assert r.stderr == ("error: gear\\x0d\\x1b[2Kfake.toml: config file not found\n"), r.stderr


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["validate", "a\nb.toml"], "error: a\\x0ab.toml: config file not found\n"),
        (["continue", "\n"], "error: \\x0a: unsupported config file type ''; expected "),
        (["continue", "-3", "\t\n"], "error: Got unexpected extra arguments (\\x09\\x0a) "),
        (["plot", "\n"], "error: \\x0a: table not found\n"),
    ],
)
def test_a_file_name_or_word_with_a_newline_stays_one_line(tmp_path, monkeypatch, args, expected):
    # a newline in a name would read as two messages: found by the command-line property test
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, args)
    assert r.exit_code == 2
    assert r.stderr.count("\n") == 1 and r.stderr.startswith(expected), r.stderr


def test_a_config_or_output_name_with_a_newline_stays_one_line(tmp_path, monkeypatch):
    # the commands' own messages about a file (found in review): a sweep without [sweep], init
    monkeypatch.chdir(tmp_path)
    text = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
    (tmp_path / "a\nb.toml").write_text(text)
    r = runner.invoke(app, ["sweep", "a\nb.toml", "-o", "t.csv"])
    assert r.exit_code == 2, r.stderr  # the message's own lines: an example [sweep] table
    assert r.stderr.splitlines()[0] == "error: a\\x0ab.toml: no [sweep] table; add one, e.g."
    r = runner.invoke(app, ["init", "-o", "x\ny.txt"])
    assert r.exit_code == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith("error: x\\x0ay.txt: the starter config is TOML"), r.stderr


def test_json_keeps_a_config_name_with_a_newline_as_it_is(tmp_path, monkeypatch):
    # messages escape the name; a report's data keeps it (JSON holds any string)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a\nb.toml").write_text((CONFIGS / "nose_gear.toml").read_text())
    r = runner.invoke(app, ["critical-speed", "a\nb.toml", "--json"])
    assert r.exit_code == 0, r.stderr
    assert json.loads(r.stdout)["config"] == "a\nb.toml"


@pytest.mark.slow
def test_the_api_plot_refuses_an_option_its_picture_does_not_take(tmp_path):
    # as shimmy plot does: a chart's x and crossings had been taken, unread, for a sweep table
    # (round 4 F8), and a sweep's degrees for a chart
    import shimmy_cli as shimmy
    from shimmy_cli.errors import ConfigError
    from tests.test_plot_chart import make_chart

    pytest.importorskip("matplotlib")
    table = shimmy.sweep(CONFIGS / "nose_gear.toml", methods=["perturbation"])
    for options, named in (({"x": "V"}, "x"), ({"crossings": "all"}, "crossings")):
        with pytest.raises(ConfigError, match=f"plot: {named} does not apply to a sweep table"):
            shimmy.plot(table, tmp_path / "sweep.png", **options)
    chart, names = make_chart("mechanical_trail = { start = 1.0, stop = 6.0, num = 3 }\n")
    chart.attrs["shimmy"] = {"parameters": names}
    with pytest.raises(ConfigError, match="degrees does not apply to a stability chart"):
        shimmy.plot(chart, tmp_path / "chart.png", degrees=True)
    assert not list(tmp_path.iterdir())
    assert shimmy.plot(chart, tmp_path / "chart.png") == tmp_path / "chart.png"
    assert shimmy.plot(table, tmp_path / "sweep.png", degrees=True).is_file()
