"""Parameter studies: grid axes and Monte Carlo samples in sweeps and stability charts."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from shimmy_cli.cli import main as app
from shimmy_cli.errors import ConfigError
from tests.clirunner import CliRunner
from tests.conftest import CONFIGS, PAPER, paper_constants

BASE = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
runner = CliRunner()


def write(tmp_path, study: str, sweep: str = "velocity = [150.0, 400.0, 900.0]\n") -> str:
    path = tmp_path / "study.toml"
    path.write_text(BASE + "[sweep]\n" + sweep + study)
    return str(path)


def eq42_v0(trail: float) -> float:
    """The first root of the corrected Eq. (42) for a given mechanical trail."""
    p = {**PAPER, "mechanical_trail": trail}
    k = paper_constants(p)
    lam, ct, inertia = p["relaxation_length"], p["pivot_damping"], p["inertia"]
    roots = np.roots(
        [1.0, lam * ct / inertia + k["k3"] * k["k4"] * lam / ct, k["k1"] * lam**2 / inertia]
    )
    return float(np.sort(roots.real)[0])


def test_stability_chart_against_eq42(tmp_path):
    config = write(
        tmp_path, "[sweep.parameters]\nmechanical_trail = { start = 1.0, stop = 6.0, num = 6 }\n"
    )
    r = runner.invoke(app, ["critical-speed", config, "--json"])
    assert r.exit_code == 0, r.stderr
    chart = pd.DataFrame(json.loads(r.stdout)["chart"])
    first = chart[chart.crossing == 0]
    assert first.mechanical_trail.tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    np.testing.assert_allclose(first.V0, [eq42_v0(t) for t in first.mechanical_trail], rtol=1e-9)
    assert set(first.direction) == {"destabilizing"}


def test_a_chart_row_holds_its_crossing_s_full_record():
    """The chart leaves out the elements' parts and the first-order branches, which it does
    not keep: its columns are those of the crossing's full record, the same numbers."""
    from shimmy_cli.io.config import parse_config
    from shimmy_cli.solvers.linear import critical_speeds_batch
    from shimmy_cli.studies.critical_speed import CHART_COLUMNS, crossing_record, stability_chart
    from shimmy_cli.studies.parameters import models_for, parameter_sets

    text = BASE + "[sweep]\nvelocity = [300.0]\n[sweep.parameters]\n"
    cfg = parse_config(text + "mechanical_trail = [2.0, 3.0, 4.5]\n", source="t.toml")
    sets = parameter_sets(cfg)
    models = models_for(cfg, sets)
    chart = stability_chart(models, sets.names, sets.values, (1.0, 1e4), grid_points=201)
    every = critical_speeds_batch(models, (1.0, 1e4), 201)
    full = [crossing_record(m, c) for m, found in zip(models, every, strict=True) for c in found]
    assert len(full) == len(chart) and all(r["kind"] == "hopf" for r in full)
    for (_, row), record in zip(chart.iterrows(), full, strict=True):
        for column in CHART_COLUMNS[1:]:
            assert row[column] == record[column], column
        assert record["branches"] and record["elements"]  # what the chart leaves out
    lean = crossing_record(models[0], every[0][0], contributions=False)
    left_out = ("reference_amplitude", "elements", "branches", "folds")
    assert all(lean[k] is None for k in left_out)
    assert {k: v for k, v in lean.items() if k not in left_out} == {
        k: v for k, v in full[0].items() if k not in left_out
    }


def test_stability_chart_file(tmp_path):
    config = write(
        tmp_path,
        "[sweep.parameters]\npivot_stiffness = [2.0e6, 2.4741e6]\nmechanical_trail = [2.0, 3.0]\n",
    )
    out = tmp_path / "chart.parquet"
    r = runner.invoke(app, ["critical-speed", config, "-o", str(out)])
    assert r.exit_code == 0, r.stderr
    chart = pd.read_parquet(out)
    assert list(chart.columns[:3]) == ["pivot_stiffness", "mechanical_trail", "crossing"]
    assert len(chart.groupby(["pivot_stiffness", "mechanical_trail"])) == 4
    paper = chart[(chart.pivot_stiffness == 2.4741e6) & (chart.mechanical_trail == 3.0)]
    assert paper.V0.iloc[0] == pytest.approx(eq42_v0(3.0), rel=1e-9)


def test_sweep_with_a_parameter_axis_contains_the_plain_sweep(tmp_path):
    plain = tmp_path / "plain.toml"
    plain.write_text(
        BASE
        + "[sweep]\nvelocity = [150.0, 400.0, 900.0]\nmethods = ['harmonic_balance', 'time_domain']\n"
    )
    config = write(
        tmp_path,
        "[sweep.parameters]\nmechanical_trail = [2.0, 3.0]\n",
        "velocity = [150.0, 400.0, 900.0]\nmethods = ['harmonic_balance', 'time_domain']\n",
    )
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    assert runner.invoke(app, ["sweep", str(plain), "-o", str(a), "-q"]).exit_code == 0
    r = runner.invoke(app, ["sweep", config, "-o", str(b)])
    assert r.exit_code == 0 and "x 2 parameter combinations" in r.stderr
    study = pd.read_parquet(b)
    assert study.columns[0] == "mechanical_trail" and len(study) == 2 * len(pd.read_parquet(a))
    at_paper = (
        study[study.mechanical_trail == 3.0].drop(columns="mechanical_trail").reset_index(drop=True)
    )
    pd.testing.assert_frame_equal(at_paper, pd.read_parquet(a))
    other = study[study.mechanical_trail == 2.0]
    assert not np.allclose(other.amp_theta.to_numpy(), at_paper.amp_theta.to_numpy())


def test_monte_carlo_is_reproducible_by_seed(tmp_path):
    samples = (
        "[sweep.samples]\nn = 200\nseed = {seed}\n[sweep.samples.parameters]\n"
        'mechanical_trail = {{ distribution = "normal", mean = 3.0, std = 0.3 }}\n'
        'relaxation_length = {{ distribution = "lognormal", mean = 2.326, sigma = 0.05 }}\n'
        'pivot_stiffness = {{ distribution = "uniform", low = 2.0e6, high = 3.0e6 }}\n'
    )
    charts = []
    for seed in (1, 1, 2):
        config = write(tmp_path, samples.format(seed=seed))
        r = runner.invoke(app, ["critical-speed", config, "--json"])
        assert r.exit_code == 0, r.stderr
        charts.append(pd.DataFrame(json.loads(r.stdout)["chart"]))
    pd.testing.assert_frame_equal(charts[0], charts[1])
    assert not charts[0].equals(charts[2])
    first = charts[0][charts[0].crossing == 0]
    assert len(first) == 200
    assert first.mechanical_trail.mean() == pytest.approx(3.0, abs=0.1)
    assert first.pivot_stiffness.between(2.0e6, 3.0e6).all()
    assert (first.relaxation_length > 0).all()
    np.testing.assert_allclose(
        first.V0.iloc[:3], [eq42_v0_for(row) for _, row in first.head(3).iterrows()], rtol=1e-9
    )


def eq42_v0_for(row) -> float:
    p = {
        **PAPER,
        **{k: row[k] for k in ("mechanical_trail", "relaxation_length", "pivot_stiffness")},
    }
    k = paper_constants(p)
    lam, ct, inertia = p["relaxation_length"], p["pivot_damping"], p["inertia"]
    roots = np.roots(
        [1.0, lam * ct / inertia + k["k3"] * k["k4"] * lam / ct, k["k1"] * lam**2 / inertia]
    )
    return float(np.sort(roots.real)[0])


@pytest.mark.parametrize(
    "study, message",
    [
        ("[sweep.parameters]\nmechanical_trial = [2.0, 3.0]\n",
         "sweep.parameters.mechanical_trial: not a parameter a study of a nose-gear model can vary"),
        ("[sweep.parameters]\nmechanical_trial = [2.0, 3.0]\n", "did you mean 'mechanical_trail'?"),
        ("[sweep.parameters]\ninertia = [189.0, -1.0]\n",
         "combination 1 of the study (inertia = -1) gives an invalid model: Input should be greater than 0"),
        ("[sweep.parameters]\ninertia = [189.0]\n[sweep.samples]\nn = 2\n[sweep.samples.parameters]\n"
         'inertia = { distribution = "normal", mean = 189.0, std = 1.0 }\n',
         "give [sweep.parameters] (a grid) or [sweep.samples], not both"),
        ('[sweep.samples]\nn = 2\n[sweep.samples.parameters]\ninertia = { distribution = "normal", mean = 189.0 }\n',
         "sweep.samples.parameters.inertia: a normal distribution takes exactly mean and std"),
        ('[sweep.samples]\nn = 3\n[sweep.samples.parameters]\n'
         'mechanical_trail = { distribution = "uniform", low = -1e308, high = 1e308 }\n',
         "sweep.samples.parameters.mechanical_trail: expected high - low to be finite"),
    ],
)  # fmt: skip
def test_bad_studies(tmp_path, study, message):
    r = runner.invoke(app, ["critical-speed", write(tmp_path, study)])
    assert r.exit_code == 2, r.stderr
    assert message in r.stderr


@pytest.mark.parametrize(
    "study",
    [
        "[sweep.parameters]\ndamper_coefficient = [1000.0, 2000.0]\n",
        "[sweep.samples]\nn = 2\n[sweep.samples.parameters]\n"
        'damper_coefficient = { distribution = "uniform", low = 1000.0, high = 2000.0 }\n',
    ],
    ids=["grid", "samples"],
)
def test_a_study_of_c_d_beside_the_swept_c_d_is_refused(tmp_path, study):
    # the sweep's C_d set every combination's: the rows of C_d = 1000 and 2000 were the same
    config = write(tmp_path, study, "velocity = [300.0]\ndamper_coefficient = [1134.0, 4536.0]\n")
    table = (
        "sweep.parameters" if study.startswith("[sweep.parameters]") else "sweep.samples.parameters"
    )
    for command in (["sweep", config, "-o", str(tmp_path / "t.csv")], ["critical-speed", config]):
        r = runner.invoke(app, command)
        assert r.exit_code == 2, r.stderr
        assert r.stderr.startswith("error: ") and "study.toml" in r.stderr
        assert f"{table}.damper_coefficient: C_d is swept by sweep.damper_coefficient" in r.stderr
    assert not (tmp_path / "t.csv").exists()
    # either one alone is a study
    alone = write(tmp_path, study, "velocity = [300.0]\n")
    assert runner.invoke(app, ["critical-speed", alone]).exit_code == 0


def test_chart_output_needs_a_study(tmp_path):
    r = runner.invoke(
        app, ["critical-speed", str(CONFIGS / "nose_gear.toml"), "-o", str(tmp_path / "c.csv")]
    )
    assert (
        r.exit_code == 2
        and "a stability chart needs [sweep.parameters] or [sweep.samples]" in r.stderr
    )


def test_state_space_studies_vary_the_damper_only(tmp_path):
    text = (CONFIGS / "nose_gear_state_space.toml").read_text()
    path = tmp_path / "ss.toml"
    path.write_text(
        text.replace("[time_domain]", "[sweep.parameters]\nmass = [1.0]\n\n[time_domain]")
    )
    r = runner.invoke(app, ["critical-speed", str(path)])
    assert r.exit_code == 2 and "(damper_coefficient)" in r.stderr


def test_batched_critical_speeds_equal_one_model_at_a_time():
    from shimmy_cli.io.config import parse_config
    from shimmy_cli.solvers.linear import critical_speeds, critical_speeds_batch
    from shimmy_cli.studies.parameters import models_for, parameter_sets

    text = BASE + (
        "[sweep]\nvelocity = [300.0]\n[sweep.samples]\nn = 60\nseed = 3\n[sweep.samples.parameters]\n"
        'mechanical_trail = { distribution = "uniform", low = -2.0, high = 8.0 }\n'
        'pivot_damping = { distribution = "uniform", low = 100.0, high = 20000.0 }\n'
    )
    cfg = parse_config(text, source="x")
    models = models_for(cfg, parameter_sets(cfg))
    batch = critical_speeds_batch(models, (1.0, 1e4), 301)
    for model, got in zip(models, batch, strict=True):
        want = critical_speeds(model, (1.0, 1e4), 301)
        assert [(c.kind, c.direction) for c in got] == [(c.kind, c.direction) for c in want]
        np.testing.assert_allclose([c.V0 for c in got], [c.V0 for c in want], rtol=1e-12)
        np.testing.assert_allclose([c.omega0 for c in got], [c.omega0 for c in want], rtol=1e-9)
    # the sample spans models with and without crossings
    assert sum(len(c) for c in batch) > 20 and len({len(c) for c in batch}) >= 2


def test_study_is_each_combination_swept_alone_and_resumes(tmp_path):
    """The combinations share time-domain batches and one batch of critical speeds; each still
    gets its own model's answer, and an interrupted study resumes to the same table."""
    from shimmy_cli.io.checkpoint import Checkpoint, sweep_key
    from shimmy_cli.studies.sweep import plan_sweep, run_study

    text = (
        BASE
        + "[sweep]\nvelocity = [300.0, 600.0, 1200.0]\nmethods = ['perturbation', 'time_domain']\n"
        "damper_coefficient = [2268.0, 4536.0]\n"
        "[sweep.parameters]\nmechanical_trail = [2.0, 2.5, 3.0, 3.5]\n"
        "[time_domain]\nbatch_points = 4\n"
    )
    cfg, models, sets, study = _each_combination_as_swept_alone(text)

    plan = plan_sweep(cfg, models[0])
    directory = tmp_path / "partial"
    seen = []

    def stop_after_two_batches(done, total):
        seen.append(done)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(cfg, models, sets.names, sets.values, progress=stop_after_two_batches,
                  checkpoint=Checkpoint(directory, sweep_key(models, plan)))  # fmt: skip
    kept = Checkpoint(directory, sweep_key(models, plan), resume=True)
    assert kept.resumed == 2
    resumed = run_study(cfg, models, sets.names, sets.values, checkpoint=kept)
    pd.testing.assert_frame_equal(resumed, study)
    with pytest.raises(ConfigError, match="another config or other settings"):
        Checkpoint(directory, sweep_key(models[:3], plan), resume=True)


def test_a_study_of_freeplay_gaps_gives_each_gap_its_own_sweep(monkeypatch):
    """Gaps of 0 and 1 mrad share the freeplay law, yet only the second has a kink (and
    finer steps): a gapless point near V0, in the same step group, shares no batch with
    them (a batch's kink flag is each of its points'), and each gap's rows equal its sweep
    alone."""
    from shimmy_cli.studies import sweep as sweep_module

    batch = sweep_module._time_domain_batch
    gaps = []  # per batch, the gaps of its points
    monkeypatch.setattr(
        sweep_module, "_time_domain_batch",
        lambda job: gaps.append(set(job[1].parameters[1]["gap"] > 0)) or batch(job),
    )  # fmt: skip

    text = BASE + (
        '[[model.elements]]\nname = "collar"\nlaw = "freeplay"\ninput = "theta"\n'
        "stiffness = 1.0\ngap = 0.001\n"
        "[sweep]\nvelocity = [196.262, 196.265, 196.27, 196.28, 600.0]\nmethods = ['time_domain']\n"
        '[sweep.parameters]\n"collar.gap" = [0.0, 0.001]\n'
    )
    _each_combination_as_swept_alone(text)
    assert {True} in gaps and {False} in gaps and all(len(g) == 1 for g in gaps), gaps


def _each_combination_as_swept_alone(text: str) -> tuple:
    """The study of a config with one parameter axis, each combination's rows checked equal
    to its own sweep's; returns the config, models, parameter sets and the study."""
    from shimmy_cli.io.config import parse_config
    from shimmy_cli.studies.parameters import models_for, parameter_sets
    from shimmy_cli.studies.sweep import plan_sweep, run_study, run_sweep

    cfg = parse_config(text, source="study.toml")
    sets = parameter_sets(cfg)
    models = models_for(cfg, sets)
    study = run_study(cfg, models, sets.names, sets.values)
    name = sets.names[0]
    for model, value in zip(models, sets.values[:, 0], strict=True):
        alone = run_sweep(model, plan_sweep(cfg, model))
        mine = study[study[name] == value].drop(columns=name)
        pd.testing.assert_frame_equal(mine.reset_index(drop=True), alone, rtol=1e-10)
    return cfg, models, sets, study


def _oscillator_with_parameter(name: str, study: str) -> str:
    """A two-state model whose stiffness entry is the parameter ``name``, studied by ``study``."""
    return f"""
[model]
kind = "state-space"
states = ["v", "x"]
mass = [[1.0, 0.0], [0.0, 1.0]]
stiffness = [[0.1, "{name}"], [-1.0, 0.0]]
stiffness_velocity = [[-0.1, 0.0], [0.0, 0.0]]
damper_state = "v"
damper_vector = [1.0, 0.0]
damper_coefficient = 1.0
output_state = "x"
[model.parameters]
{name} = 1.0
[critical_speed]
velocity_range = [0.1, 5.0]
[sweep]
velocity = [1.0, 2.0, 3.0]
methods = ["perturbation", "harmonic_balance"]
{study}
"""


@pytest.mark.parametrize(
    ("name", "unit"),
    [
        ("V", None),
        ("Cd", None),
        ("status", None),
        ("omega", None),
        ("amp_x", None),
        ("V_kn", "kn"),
        ("V0", None),
        ("kind", None),
        ("crossing", None),
    ],
)
@pytest.mark.parametrize("command", ["sweep", "critical-speed"])
def test_a_study_parameter_named_like_a_column_is_refused(tmp_path, name, unit, command):
    # its values had overwritten the sweep's V column (the rows of V = 1 and 2 alike), and a
    # chart's V0 had been written twice, then a traceback
    study = f"[sweep.parameters]\n{name} = [1.0, 2.0]"
    text = _oscillator_with_parameter(name, study)
    if unit is not None:  # the sweep's velocities in knots: a V_kn column
        text = text.replace(
            "velocity = [1.0, 2.0, 3.0]", f'velocity = {{ values = [1.0, 2.0], unit = "{unit}" }}'
        )
        text += '[units]\nlength = "m"\n'
    config = tmp_path / "g.toml"
    config.write_text(text)
    r = runner.invoke(app, [command, str(config), "-o", str(tmp_path / "t.csv")])
    assert r.exit_code == 2, r.stderr
    assert f"sweep.parameters.{name}: the tables of a study have a column of this name" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.toml"]


def test_a_second_parameter_named_like_a_diagram_column_is_refused(tmp_path):
    config = tmp_path / "g.toml"
    config.write_text(_oscillator_with_parameter("point", ""))
    r = runner.invoke(
        app, ["continue", str(config), "-o", str(tmp_path / "d.csv"), "--second", "point"]
    )
    assert r.exit_code == 2, r.stderr
    assert "--second 'point': the diagram table has a column 'point'" in r.stderr


@pytest.mark.parametrize("name", ["Vk", "V_ref", "amp_gain", "label", "point"])
def test_a_parameter_whose_name_only_looks_like_a_column_is_studied(tmp_path, name):
    # no V_ref column without a velocity unit, no amp_gain without a state gain, and a
    # sweep's table has no diagram's label or point
    config = tmp_path / "g.toml"
    config.write_text(_oscillator_with_parameter(name, f"[sweep.parameters]\n{name} = [1.0, 2.0]"))
    r = runner.invoke(app, ["sweep", str(config), "-o", str(tmp_path / "t.csv")])
    assert r.exit_code == 0, r.stderr
    table = pd.read_csv(tmp_path / "t.csv")
    assert sorted(set(table[name])) == [1.0, 2.0] and sorted(set(table["V"])) == [1.0, 2.0, 3.0]


def test_a_study_of_a_parameter_no_entry_uses_is_refused(tmp_path):
    # its column had been written beside rows it changed nothing in
    text = _oscillator_with_parameter("k", "[sweep.parameters]\nkk = [1.0, 2.0]").replace(
        "k = 1.0", "k = 1.0\nkk = 1.0"
    )
    config = tmp_path / "g.toml"
    config.write_text(text)
    r = runner.invoke(app, ["sweep", str(config), "-o", str(tmp_path / "t.csv")])
    assert r.exit_code == 2, r.stderr
    assert "sweep.parameters.kk: no matrix entry or law uses this parameter" in r.stderr
    used = text.replace("kk = [1.0, 2.0]", "k = [1.0, 2.0]")
    config.write_text(used)
    assert runner.invoke(app, ["sweep", str(config), "-o", str(tmp_path / "t.csv")]).exit_code == 0


def test_parameter_sets_spread_keeps_the_ends_and_corners():
    from shimmy_cli.studies.parameters import ParameterSets

    a, b, c = np.linspace(0, 1, 50), np.linspace(2, 3, 40), np.linspace(-1, 1, 30)
    grid = np.array(np.meshgrid(a, b, c, indexing="ij")).reshape(3, -1).T  # product order
    sets = ParameterSets(("a", "b", "c"), grid)
    picked = sets.spread(100)
    assert picked[0] == 0 and picked[-1] == len(sets) - 1
    assert np.all(np.diff(picked) > 0) and picked.size <= 100 + (50 + 40 + 30) + 8
    part = sets.take(picked).values
    ends = [(col[0], col[-1]) for col in (a, b, c)]
    corners = {tuple(r) for r in part if all(v in e for v, e in zip(r, ends, strict=True))}
    assert len(corners) == 8  # every parameter at one of its ends
    for j, col in enumerate((a, b, c)):  # every value of every axis, none aliased away
        np.testing.assert_array_equal(np.unique(part[:, j]), col)
    np.testing.assert_array_equal(sets.spread(len(sets)), np.arange(len(sets)))


def test_a_spread_meets_a_grid_value_its_stride_aliases_away():
    # 2,047 x 4 combinations, strided by just under 4: only m's first and last values had
    # been met, and a study invalid at m = 1.5 (a quarter of it) was called valid
    from shimmy_cli.studies.parameters import ParameterSets

    grid = np.array(np.meshgrid(np.arange(2047.0), [2.0, 1.5, 1.0, 2.5], indexing="ij"))
    sets = ParameterSets(("a", "m"), grid.reshape(2, -1).T)
    assert set(sets.take(sets.spread(2048)).values[:, 1]) == {2.0, 1.5, 1.0, 2.5}


@pytest.mark.slow  # 6.4 s
def test_validate_checks_a_spread_of_a_large_study(tmp_path, monkeypatch):
    """A 1,000 x 1,000 grid (the cap) had validate build every model: ten minutes. It builds
    a spread of them, still finds a bad combination at a parameter's end (and names its
    number in the whole study), and says how many it checked."""
    import shimmy_cli.studies.parameters as parameters

    built = []
    real = parameters.build_model
    monkeypatch.setattr(parameters, "build_model", lambda p: built.append(1) or real(p))
    grid = (
        "[sweep.parameters]\nmechanical_trail = { start = 1.0, stop = 6.0, num = 1000 }\n"
        "pivot_stiffness = { start = 2.0e6, stop = 2.5e6, num = 1000 }\n"
    )
    r = runner.invoke(app, ["validate", write(tmp_path, grid)])
    assert r.exit_code == 0, r.output
    first = r.stdout.splitlines()[0]
    assert first.endswith(f"valid (nose-gear model, states theta_dot, theta, y); {len(built):,} "
                          "of its 1,000,000 combinations checked")  # fmt: skip
    assert f"checked {len(built):,} of the 1,000,000 combinations" in r.stdout
    assert len(built) <= parameters.VALIDATE_COMBINATIONS + 2 * 1000 + 4
    bad = grid.replace("start = 2.0e6", "start = -1.0")  # the first pivot stiffness is < 0
    r = runner.invoke(app, ["validate", write(tmp_path, bad)])
    assert r.exit_code == 2 and "combination 0 of the study" in r.output, r.output
    last = grid.replace("stop = 2.5e6", "stop = -1.0")  # only the last stiffness is < 0
    r = runner.invoke(app, ["validate", write(tmp_path, last)])
    assert r.exit_code == 2 and "combination 999 of the study" in r.output, r.output


def test_a_studys_estimate_from_a_spread_of_it_is_the_whole_ones():
    from shimmy_cli.models.build import load_model
    from shimmy_cli.studies.parameters import models_for, parameter_sets
    from shimmy_cli.studies.sweep import estimate_study_time, plan_study

    cfg, _ = load_model(CONFIGS / "bautin.toml")
    sets = parameter_sets(cfg)
    models = models_for(cfg, sets)
    plans = plan_study(cfg, models)
    whole = estimate_study_time(models, plans, 2)
    part = sets.spread(12)
    guess = estimate_study_time(
        [models[i] for i in part], [plans[i] for i in part], 2, combinations=len(sets)
    )
    assert guess == pytest.approx(whole, rel=0.02)
