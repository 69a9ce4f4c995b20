"""Figures: amplitude against V from real sweep tables, time histories, and bad input."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from shimmy_cli.errors import ConfigError
from shimmy_cli.io.config import ShimmyConfig, load_config, parse_config
from shimmy_cli.io.table import read_metadata, write_table
from shimmy_cli.models.build import build_model
from shimmy_cli.plotting import (
    amplitude_figure,
    history_figure,
    plot_amplitudes,
    plot_history,
)
from shimmy_cli.solvers.linear import critical_speeds
from shimmy_cli.studies.sweep import plan_sweep, run_sweep
from tests.conftest import CONFIGS

BASE = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
NOSE_SWEEP = """
velocity = [150.0, 180.0, 220.0, 300.0, 500.0, 800.0]
damper_coefficient = [1134.0, 2268.0]
methods = ["perturbation", "harmonic_balance", "time_domain"]
"""
MAGIC = {".png": b"\x89PNG", ".pdf": b"%PDF"}


def _table(cfg, tmp_path, name: str) -> tuple[pd.DataFrame, dict]:
    """Sweep ``cfg``, write it as Parquet and read its metadata back."""
    model = build_model(cfg.model)
    plan = plan_sweep(cfg, model, source=f"{name}.toml")
    frame = run_sweep(model, plan)
    meta = {"config": cfg.model_dump(mode="json"), "methods": list(plan.methods)}
    path = write_table(frame, tmp_path / f"{name}.parquet", "parquet", meta)
    return frame, read_metadata(path)


@pytest.fixture(scope="module")
def nose(tmp_path_factory) -> tuple[pd.DataFrame, dict]:
    cfg = parse_config(BASE + "[sweep]\n" + NOSE_SWEEP, source="t.toml")
    return _table(cfg, tmp_path_factory.mktemp("nose"), "nose")


@pytest.fixture(scope="module")
def subcritical(tmp_path_factory) -> tuple[pd.DataFrame, dict]:
    cfg = load_config(CONFIGS / "subcritical.toml")
    return _table(cfg, tmp_path_factory.mktemp("sub"), "subcritical")


def v0s(meta: dict) -> list[float]:
    cfg = ShimmyConfig.model_validate(meta["config"])
    crossings = critical_speeds(
        build_model(cfg.model),
        tuple(cfg.critical_speed.velocity_range),
        cfg.critical_speed.grid_points,
    )
    return [c.V0 for c in crossings if c.kind == "hopf"]


def vertical_lines(ax) -> list[float]:
    """x of every vertical dotted line on ``ax``."""
    out = []
    for line in ax.lines:
        x = np.asarray(line.get_xdata(), dtype=float)
        if line.get_linestyle() == ":" and x.size == 2 and x[0] == x[1]:
            out.append(float(x[0]))
    return out


def check_file(path, suffix: str) -> None:
    assert path.exists() and path.stat().st_size > 0
    data = path.read_bytes()
    if suffix == ".svg":
        assert b"<svg" in data
    else:
        assert data.startswith(MAGIC[suffix])


def only_file(directory) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


# --------------------------------------------------------------------------- amplitude plots


@pytest.mark.parametrize("suffix", [".png", ".svg", ".pdf", ".PNG"])
def test_each_format_is_written(nose, tmp_path, suffix):
    frame, meta = nose
    out = plot_amplitudes(frame, tmp_path / f"fig{suffix}", metadata=meta)
    assert out == tmp_path / f"fig{suffix}"
    check_file(out, suffix.lower())
    assert only_file(tmp_path) == [f"fig{suffix}"]  # no temporary file left behind


def test_path_may_be_a_string_and_overwrites(nose, tmp_path):
    frame, meta = nose
    target = tmp_path / "fig.png"
    target.write_bytes(b"old")
    out = plot_amplitudes(frame, str(target), metadata=meta)
    check_file(out, ".png")


METHOD_SETS = [
    list(c)
    for r in (1, 2, 3)
    for c in itertools.combinations(["perturbation", "harmonic_balance", "time_domain"], r)
]


@pytest.mark.parametrize("methods", METHOD_SETS, ids=["+".join(m) for m in METHOD_SETS])
def test_every_method_combination(nose, tmp_path, methods):
    frame, meta = nose
    fig = amplitude_figure(frame, metadata=meta, methods=methods)
    ax = fig.axes[0]
    curves = _curves(ax)
    assert curves
    analytic = {"perturbation", "harmonic_balance"} & set(methods)
    has_lines = any(line.get_linestyle() == "-" for line in curves)
    has_markers = any(line.get_marker() not in (None, "None", "none", "") for line in curves)
    assert has_lines == bool(analytic)
    assert has_markers == ("time_domain" in methods)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert ("time domain" in labels) == ("time_domain" in methods)
    assert ("harmonic balance" in labels) == ("harmonic_balance" in methods)
    out = plot_amplitudes(frame, tmp_path / "m.svg", metadata=meta, methods=methods)
    check_file(out, ".svg")


def _vlines(ax) -> list:
    return [line for line in ax.lines if line.get_linestyle() == ":"]


def _curves(ax) -> list:
    """The cycle curves: not the V0 lines, not the rest state (drawn on its own)."""
    return [l for l in ax.lines if l.get_linestyle() != ":" and l.get_gid() != "rest"]  # noqa: E741


def test_one_colour_per_damper_and_legend_shows_both(nose):
    frame, meta = nose
    fig = amplitude_figure(frame, metadata=meta)
    ax = fig.axes[0]
    colours = {line.get_color() for line in _curves(ax)}
    assert len(colours) == frame.Cd.nunique() == 2
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "$C_d$ = 1134" in labels and "$C_d$ = 2268" in labels
    assert "multiple scales (perturbation)" in labels


def test_default_state_labels_title_and_v0(nose):
    frame, meta = nose
    fig = amplitude_figure(frame, metadata=meta)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "amplitude of theta"
    assert ax.get_xlabel() == "taxi velocity V (model units)"
    assert ax.get_title() == "gordon-merchant-nose-gear"
    # only the Hopf point inside the table's span (196.26); 5948 is beyond the sweep
    hopf = v0s(meta)
    assert len(hopf) == 2
    np.testing.assert_allclose(vertical_lines(ax), [hopf[0]], rtol=1e-12)
    fig = amplitude_figure(frame, metadata=meta, length_unit="in", state="y")
    assert fig.axes[0].get_xlabel() == "taxi velocity V (in/s)"
    assert fig.axes[0].get_ylabel() == "amplitude of y"


def test_curves_follow_the_table(nose):
    frame, meta = nose
    fig = amplitude_figure(frame, metadata=meta, methods=["time_domain"])
    curves = _curves(fig.axes[0])
    td = frame[frame.method == "time_domain"]
    for line, (_cd, rows) in zip(curves, td.groupby("Cd"), strict=True):
        np.testing.assert_array_equal(line.get_xdata(), rows.V.to_numpy())
        expected = np.where(rows.status == "no_cycle", np.nan, rows.amp_theta.to_numpy())
        np.testing.assert_allclose(line.get_ydata(), expected)
    # below V0 the gear is at rest: the rest state is drawn on its own, solid where stable
    assert (td[td.V < 196].status == "no_cycle").all()
    solid, dashed = [l for l in fig.axes[0].lines if l.get_gid() == "rest"]  # noqa: E741
    v = np.asarray(solid.get_xdata(), float)
    stable = np.isfinite(np.asarray(solid.get_ydata(), float))
    assert stable[v < 196].all() and not stable[v > 197].any()
    assert np.isfinite(np.asarray(dashed.get_ydata(), float))[v > 197].all()


def test_without_metadata(nose, tmp_path):
    frame, _ = nose
    fig = amplitude_figure(frame)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "amplitude of theta_dot"  # the first amp_* column
    assert vertical_lines(ax) == []
    assert ax.get_title() == ""
    check_file(plot_amplitudes(frame, tmp_path / "f.pdf", metadata={}), ".pdf")


def test_degrees_scale_by_180_over_pi(nose):
    frame, meta = nose
    rad = amplitude_figure(frame, metadata=meta)
    deg = amplitude_figure(frame, metadata=meta, degrees=True)
    assert deg.axes[0].get_ylabel() == "amplitude of theta (deg)"
    pairs = list(zip(rad.axes[0].lines, deg.axes[0].lines, strict=True))
    assert len(pairs) > 2
    for a, b in pairs:
        if a.get_linestyle() == ":":
            np.testing.assert_array_equal(a.get_ydata(), b.get_ydata())  # V0 lines: axes units
            continue
        np.testing.assert_allclose(
            np.asarray(b.get_ydata(), float), np.asarray(a.get_ydata(), float) * 180 / np.pi
        )


def test_table_read_back_from_parquet_and_csv(nose, tmp_path):
    frame, meta = nose
    pq_path = write_table(frame, tmp_path / "t.parquet", "parquet", {"config": meta["config"]})
    csv_path = write_table(frame, tmp_path / "t.csv", "csv", {})
    for table in (pd.read_parquet(pq_path), pd.read_csv(csv_path)):
        fig = amplitude_figure(table, metadata=read_metadata(pq_path))
        ref = amplitude_figure(frame, metadata=meta)
        for a, b in zip(fig.axes[0].lines, ref.axes[0].lines, strict=True):
            np.testing.assert_allclose(
                np.asarray(a.get_ydata(), float), np.asarray(b.get_ydata(), float)
            )


def test_subcritical_unstable_branches_are_dashed(subcritical, tmp_path):
    frame, meta = subcritical
    assert (frame.stability == "unstable").any()
    assert set(frame.method) >= {"shooting", "time_domain"}
    fig = amplitude_figure(frame, metadata=meta)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "amplitude of q1"  # the config's output_state
    assert any(line.get_linestyle() == "--" for line in ax.lines)
    (hopf,) = v0s(meta)
    np.testing.assert_allclose(vertical_lines(ax), [hopf], rtol=1e-12)
    # shooting's unstable cycles: open markers, and exactly the unstable rows
    open_markers = [line for line in ax.lines if line.get_markerfacecolor() == "none"]
    assert len(open_markers) == 1
    rows = frame[(frame.method == "shooting") & (frame.stability == "unstable")]
    y = np.asarray(open_markers[0].get_ydata(), float)
    np.testing.assert_allclose(np.sort(y[np.isfinite(y)]), np.sort(rows.amp_q1.to_numpy()))
    # the large stable cycle is one unbroken curve through V0 (branch 1 below, 0 above), and
    # no line joins it to the rest state across the fold
    hb = [
        line
        for line in _curves(ax)
        if line.get_linestyle() == "-" and line.get_linewidth() > 2  # harmonic balance
    ]
    assert len(hb) == 1
    rows = frame[(frame.method == "harmonic_balance") & (frame.stability == "stable")]
    y = np.asarray(hb[0].get_ydata(), float)
    np.testing.assert_array_equal(np.isfinite(y), np.isin(hb[0].get_xdata(), rows.V))
    assert np.all(y[np.isfinite(y)] > 0.5)  # the large cycle only: never down to rest
    for methods in (["shooting"], ["perturbation", "shooting"], None):
        out = plot_amplitudes(frame, tmp_path / "s.png", metadata=meta, methods=methods)
        check_file(out, ".png")


def test_diverged_rows_leave_a_gap(subcritical):
    frame, meta = subcritical
    fig = amplitude_figure(frame, metadata=meta, methods=["perturbation"])
    (line,) = [line for line in _curves(fig.axes[0]) if line.get_linestyle() == "--"]
    y = np.asarray(line.get_ydata(), float)
    diverged = frame[(frame.method == "perturbation") & (frame.status == "diverged")].V
    assert diverged.size > 0
    assert np.all(np.isnan(y[np.isin(line.get_xdata(), diverged)]))


# --------------------------------------------------------------------------- bad input


def assert_nothing_written(directory) -> None:
    assert only_file(directory) == []


@pytest.mark.parametrize(
    ("drop", "named"),
    [
        (["V"], "V"),
        (["stability", "status"], "status, stability"),
        (["amp_theta"], "amp_theta"),
        (["amp_theta_dot", "amp_theta", "amp_y"], "amp_theta"),
    ],
)
def test_missing_columns(nose, tmp_path, drop, named):
    frame, meta = nose
    with pytest.raises(ConfigError, match=r"missing columns? .*" + named):
        plot_amplitudes(frame.drop(columns=drop), tmp_path / "f.png", metadata=meta)
    assert_nothing_written(tmp_path)


def test_missing_amplitude_without_metadata(nose, tmp_path):
    frame, _ = nose
    bare = frame.drop(columns=[c for c in frame.columns if c.startswith("amp_")])
    with pytest.raises(ConfigError, match=r"missing column amp_<state>"):
        plot_amplitudes(bare, tmp_path / "f.png")
    assert_nothing_written(tmp_path)


def test_unknown_state_suggests(nose, tmp_path):
    frame, meta = nose
    with pytest.raises(ConfigError, match=r"unknown state 'thetta'.*did you mean 'theta'\?"):
        plot_amplitudes(frame, tmp_path / "f.png", metadata=meta, state="thetta")
    assert_nothing_written(tmp_path)


@pytest.mark.parametrize(
    ("methods", "message"),
    [
        (
            ["harmonic_balanse"],
            r"unknown method 'harmonic_balanse'.*did you mean 'harmonic_balance'",
        ),
        (["shooting"], r"method 'shooting' is not in the table; it has perturbation"),
        ([], r"at least one method"),
        ("time_domain", r"expected a list of method names"),
    ],
)
def test_bad_methods(nose, tmp_path, methods, message):
    frame, meta = nose
    with pytest.raises(ConfigError, match=message):
        plot_amplitudes(frame, tmp_path / "f.png", metadata=meta, methods=methods)
    assert_nothing_written(tmp_path)


@pytest.mark.parametrize("name", ["f.jpg", "f", "f.png.tmp"])
def test_bad_suffix(nose, tmp_path, name):
    frame, meta = nose
    with pytest.raises(ConfigError, match=r"suffix .*use \.png, \.svg or \.pdf"):
        plot_amplitudes(frame, tmp_path / name, metadata=meta)
    assert_nothing_written(tmp_path)


def test_bad_output_location(nose, tmp_path):
    frame, meta = nose
    with pytest.raises(ConfigError, match="does not exist"):
        plot_amplitudes(frame, tmp_path / "nope" / "f.png", metadata=meta)
    (tmp_path / "d.png").mkdir()
    with pytest.raises(ConfigError, match="is a directory"):
        plot_amplitudes(frame, tmp_path / "d.png", metadata=meta)


def test_existing_file_kept_after_an_error(nose, tmp_path):
    frame, meta = nose
    target = tmp_path / "f.png"
    target.write_bytes(b"previous")
    with pytest.raises(ConfigError):
        plot_amplitudes(frame, target, metadata=meta, state="nope")
    assert target.read_bytes() == b"previous"
    assert only_file(tmp_path) == ["f.png"]


def test_bad_metadata_and_frame(nose, tmp_path):
    frame, meta = nose
    with pytest.raises(ConfigError, match=r"metadata has no 'config' key"):
        plot_amplitudes(frame, tmp_path / "f.png", metadata={"methods": []})
    broken = {"config": {**meta["config"], "model": {"kind": "nose-gear"}}}
    with pytest.raises(ConfigError, match=r"metadata\['config'\] is not a valid shimmy config"):
        plot_amplitudes(frame, tmp_path / "f.png", metadata=broken)
    with pytest.raises(ConfigError, match="expected a pandas DataFrame"):
        plot_amplitudes(frame.to_dict(), tmp_path / "f.png")
    with pytest.raises(ConfigError, match="no rows"):
        plot_amplitudes(frame.iloc[:0], tmp_path / "f.png")
    assert_nothing_written(tmp_path)


def test_a_failed_write_leaves_nothing(nose, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from shimmy_cli.errors import ShimmyError

    frame, meta = nose

    def fail(self, fname, **kwargs):
        with open(fname, "wb") as fh:
            fh.write(b"\x89PNG half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", fail)
    with pytest.raises(ShimmyError, match=r"could not write the figure \(No space left"):
        plot_amplitudes(frame, tmp_path / "f.png", metadata=meta)
    assert_nothing_written(tmp_path)


def test_no_pyplot_and_no_matplotlib_at_import():
    code = (
        "import sys, numpy as np\n"
        "import shimmy_cli.plotting as p\n"
        "assert 'matplotlib' not in sys.modules\n"
        "t = np.linspace(0, 1, 50)\n"
        "p.history_figure(t, np.c_[np.sin(t), np.cos(t)], ['a', 'b']).savefig"
        "(__import__('io').BytesIO(), format='png')\n"
        "assert 'matplotlib' in sys.modules and 'matplotlib.pyplot' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------- time histories


def sine(n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 4 * np.pi, n)
    return t, np.column_stack([np.cos(t), np.sin(t), 0.5 * np.sin(2 * t)])


NAMES = ["theta_dot", "theta", "y"]


@pytest.mark.parametrize("suffix", [".png", ".svg", ".pdf"])
def test_history_each_format(tmp_path, suffix):
    t, x = sine()
    out = plot_history(t, x, NAMES, tmp_path / f"h{suffix}", title="a sine")
    check_file(out, suffix)
    assert only_file(tmp_path) == [f"h{suffix}"]


def test_history_figure_content():
    t, x = sine()
    fig = history_figure(t, x, NAMES, title="run")
    *series, portrait = fig.axes
    assert len(series) == 3
    for ax, column, name in zip(series, x.T, NAMES, strict=True):
        (line,) = ax.lines
        np.testing.assert_array_equal(line.get_xdata(), t)
        np.testing.assert_array_equal(line.get_ydata(), column)
        assert ax.get_ylabel() == name
    assert series[0].get_shared_x_axes().joined(series[0], series[2])
    assert series[-1].get_xlabel() == "time t (s)"  # shimmy's time is always in seconds
    orbit = portrait.lines[0]
    np.testing.assert_array_equal(orbit.get_xdata(), x[:, 0])
    np.testing.assert_array_equal(orbit.get_ydata(), x[:, 1])
    assert (portrait.get_xlabel(), portrait.get_ylabel()) == ("theta_dot", "theta")
    assert fig.get_suptitle() == "run"


def test_history_phase_choice_and_layout():
    t, x = sine()
    fig = history_figure(t, x.T, NAMES, phase=("theta", "y"))  # states as rows works too
    orbit = fig.axes[-1].lines[0]
    np.testing.assert_array_equal(orbit.get_xdata(), x[:, 1])
    np.testing.assert_array_equal(orbit.get_ydata(), x[:, 2])
    fig = history_figure(t, x, NAMES, phase=(2, 0))
    assert (fig.axes[-1].get_xlabel(), fig.axes[-1].get_ylabel()) == ("y", "theta_dot")
    assert len(history_figure(t, x, NAMES, phase=None).axes) == 3
    single = history_figure(t, x[:, 0], ["q"], phase=None)
    assert len(single.axes) == 1


def test_history_of_a_real_run(tmp_path, paper_model):
    from shimmy_cli.solvers.time_domain import time_history

    x0 = np.zeros(paper_model.n_states)
    x0[paper_model.output_state] = 1e-2
    t, x = time_history(paper_model, 400.0, 2268.0, x0, duration=0.3)
    out = plot_history(
        t,
        x,
        list(paper_model.states),
        tmp_path / "run.png",
        phase=(paper_model.output_state, paper_model.damper_state),
    )
    check_file(out, ".png")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"names": ["a", "b"]}, r"states: expected shape \(400, 2\)"),
        ({"names": ["a", "a", "b"]}, "repeated: a"),
        ({"names": "abc"}, "expected a list of non-empty state names"),
        ({"t": np.zeros(400)}, "strictly increasing"),
        ({"t": np.linspace(0, 1, 399)}, r"expected shape \(399, 3\)"),
        ({"phase": (0, 3)}, r"state index 3 out of range for 3 states"),
        ({"phase": (1, 1)}, "two different states, got 'theta' twice"),
        ({"phase": ("theta", "yy")}, r"unknown state 'yy'.*did you mean 'y'\?"),
        ({"phase": (True, 0)}, "out of range"),
    ],
)
def test_history_bad_input(tmp_path, kwargs, message):
    t, x = sine()
    args = {"t": t, "states": x, "names": NAMES, **kwargs}
    with pytest.raises(ConfigError, match=message):
        plot_history(args["t"], args["states"], args["names"], tmp_path / "h.png",
                     phase=args.get("phase", (0, 1)))  # fmt: skip
    assert_nothing_written(tmp_path)


def test_history_single_state_needs_phase_none(tmp_path):
    t, x = sine()
    with pytest.raises(ConfigError, match="pass phase=None for a single state"):
        plot_history(t, x[:, :1], ["q"], tmp_path / "h.png")
    with pytest.raises(ConfigError, match=r"use \.png, \.svg or \.pdf"):
        plot_history(t, x, NAMES, tmp_path / "h.jpg")
    assert_nothing_written(tmp_path)


def test_isolated_points_of_a_line_still_show(nose):
    frame, meta = nose
    one_v = frame[frame.V == 800.0]
    fig = amplitude_figure(one_v, metadata=meta, methods=["harmonic_balance"])
    shown = [
        line
        for line in fig.axes[0].lines
        if line.get_marker() == "o" and np.isfinite(np.asarray(line.get_ydata(), float)).any()
    ]
    assert len(shown) == one_v.Cd.nunique()
    expected = one_v[one_v.method == "harmonic_balance"].amp_theta.to_numpy()
    np.testing.assert_allclose(
        sorted(float(line.get_ydata()[0]) for line in shown), sorted(expected)
    )


@pytest.mark.parametrize("suffix", [".png", ".svg", ".pdf"])
def test_same_figure_same_bytes(nose, tmp_path, suffix):
    frame, meta = nose
    a = plot_amplitudes(frame, tmp_path / f"a{suffix}", metadata=meta).read_bytes()
    b = plot_amplitudes(frame, tmp_path / f"b{suffix}", metadata=meta).read_bytes()
    assert a == b  # no timestamps or random ids: regenerated docs figures do not churn


@pytest.mark.parametrize("after_the_save", [True, False], ids=["after", "before"])
def test_ctrl_c_during_plot_says_whether_the_picture_is_there(
    nose, tmp_path, monkeypatch, after_the_save
):
    """A stop right after the picture's rename had been told "nothing was written" beside a
    whole picture (found by an adversarial helper): the message says what is on disk."""
    import shimmy_cli.plotting as plotting
    from shimmy_cli.cli import main as app
    from tests.clirunner import CliRunner

    frame, meta = nose
    table = write_table(frame, tmp_path / "t.parquet", "parquet", meta)
    real = plotting.plot_amplitudes

    def stopped(*args, **kwargs):
        if after_the_save:
            real(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(plotting, "plot_amplitudes", stopped)
    out = tmp_path / "f.png"
    r = CliRunner().invoke(app, ["plot", str(table), "-o", str(out)])
    assert r.exit_code == 130
    if after_the_save:
        assert r.stderr == f"error: interrupted; the picture was complete: wrote {out}\n"
        assert out.read_bytes().startswith(MAGIC[".png"])
    else:
        assert r.stderr == "error: interrupted; nothing was written\n"
        assert not out.exists()


# --------------------------------------------------------------------------- edited tables


def plot_cli(table, out):
    """``shimmy plot TABLE -o OUT`` in-process, and the warnings it raised."""
    import warnings

    from shimmy_cli.cli import main as app
    from tests.clirunner import CliRunner

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = CliRunner().invoke(app, ["plot", str(table), "-o", str(out)])
    return result, [str(w.message) for w in caught]


def with_shimmy_key(path, value: bytes):
    """Rewrite the Parquet table at ``path`` with its ``shimmy`` metadata key set to ``value``."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    pq.write_table(table.replace_schema_metadata({**table.schema.metadata, b"shimmy": value}), path)
    return path


def bad_config(meta: dict) -> bytes:
    import json

    return json.dumps(
        {**meta, "config": {**meta["config"], "model": {"kind": "nose-gear"}}}
    ).encode()


def huge_row_csv(tmp_path, frame):
    (tmp_path / "t.csv").write_text(",".join(frame.columns) + "\n" + "9" * 400 + "\n")
    return tmp_path / "t.csv"


EDITED_TABLES = {
    # name: (write the edited table into tmp_path, the message shimmy plot prints)
    "V-inf-parquet": (
        lambda d, f, m: write_table(f.assign(V=np.inf), d / "t.parquet", "parquet", m),
        "column V: no finite velocities",
    ),
    "V-nan-parquet": (
        lambda d, f, m: write_table(f.assign(V=np.nan), d / "t.parquet", "parquet", m),
        "column V: no finite velocities",
    ),
    "V-inf-csv": (
        lambda d, f, m: write_table(f.assign(V=np.inf), d / "t.csv", "csv", {}),
        "column V: no finite velocities",
    ),
    "method-null-parquet": (
        lambda d, f, m: write_table(f.assign(method=None), d / "t.parquet", "parquet", m),
        "column method: no known method (found only empty values); expected any of",
    ),
    "method-null-csv": (
        lambda d, f, m: write_table(f.assign(method=None), d / "t.csv", "csv", {}),
        "column method: no known method (found only empty values); expected any of",
    ),
    "one-huge-number-csv": (
        lambda d, f, m: huge_row_csv(d, f),
        "column method: no known method",
    ),
    "method-unknown": (
        lambda d, f, m: write_table(f.assign(method="foo"), d / "t.parquet", "parquet", m),
        "column method: no known method (found foo)",
    ),
    "no-rows-parquet": (
        lambda d, f, m: write_table(f.iloc[:0], d / "t.parquet", "parquet", m),
        "no rows; expected a sweep table",
    ),
    "header-only-csv": (
        lambda d, f, m: write_table(f.iloc[:0], d / "t.csv", "csv", {}),
        "no rows; expected a sweep table",
    ),
    "config-invalid": (
        lambda d, f, m: with_shimmy_key(
            write_table(f, d / "t.parquet", "parquet", m), bad_config(m)
        ),
        "metadata['config'] is not a valid shimmy config: model.nose-gear.",
    ),
    "metadata-without-config": (
        lambda d, f, m: with_shimmy_key(write_table(f, d / "t.parquet", "parquet", m), b'{"a": 1}'),
        "metadata has no 'config' key",
    ),
}


@pytest.mark.parametrize("edit", list(EDITED_TABLES))
def test_an_edited_table_gets_one_message_naming_the_file(nose, tmp_path, edit):
    """Each of these was an internal error (exit 1) or named 'frame' instead of the file."""
    frame, meta = nose
    write, message = EDITED_TABLES[edit]
    table = write(tmp_path, frame, meta)
    result, warned = plot_cli(table, tmp_path / "f.png")
    assert result.exit_code == 2, result.stderr
    assert result.stderr.startswith(f"error: {table}: {message}"), result.stderr
    assert result.stderr.count("\n") == 1 and warned == []
    assert not (tmp_path / "f.png").exists()


def test_rows_without_a_finite_velocity_are_left_out(nose, tmp_path):
    """With the config in the metadata, one inf velocity made the rest state's eigenvalues fail."""
    frame, meta = nose
    edited = frame.assign(V=frame.V.where(frame.V < 800.0, np.inf))
    result, warned = plot_cli(write_table(edited, tmp_path / "t.parquet", "parquet", meta),
                              tmp_path / "f.png")  # fmt: skip
    assert result.exit_code == 0 and warned == [], result.stderr
    ax = amplitude_figure(edited, metadata=meta).axes[0]
    shown = np.concatenate([np.asarray(line.get_xdata(), float) for line in ax.lines])
    assert np.isfinite(shown).all() and shown.max() == 500.0


def test_many_dampers_get_a_colour_bar_not_a_legend_entry_each(nose, tmp_path):
    """40 C_d values made a legend taller than the figure: constrained layout gave up, warning."""
    frame, meta = nose
    one = frame[(frame.Cd == 2268.0) & (frame.method == "perturbation")]
    many = pd.concat([one.assign(Cd=1000.0 + 10.0 * k) for k in range(40)], ignore_index=True)
    result, warned = plot_cli(write_table(many, tmp_path / "t.parquet", "parquet", meta),
                              tmp_path / "f.png")  # fmt: skip
    assert result.exit_code == 0 and warned == [], result.stderr
    assert result.stderr == f"wrote {tmp_path / 'f.png'}\n"
    fig = amplitude_figure(many, metadata=meta)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert not any(label.startswith("$C_d$") for label in labels)
    (bar,) = fig.axes[1:]
    ticks = [t.get_text() for t in bar.get_xticklabels()]
    assert ticks[0] == "1000" and ticks[-1] == "1390" and len(ticks) == 6
    assert bar.get_xlabel() == "damper $C_d$"


def test_metadata_that_is_json_but_not_an_object(nose, tmp_path):
    frame, meta = nose
    table = with_shimmy_key(write_table(frame, tmp_path / "t.parquet", "parquet", meta), b"[1,2]")
    result, _ = plot_cli(table, tmp_path / "f.png")
    assert result.exit_code == 2 and result.stderr.startswith(f"error: {table}: "), result.stderr


def test_an_empty_methods_list_is_refused_as_sweep_refuses_it(nose, tmp_path):
    frame, meta = nose
    table = write_table(frame, tmp_path / "t.parquet", "parquet", meta)
    from shimmy_cli.cli import main as app
    from tests.clirunner import CliRunner

    r = CliRunner().invoke(
        app, ["plot", str(table), "-o", str(tmp_path / "f.png"), "--methods", " ,"]
    )
    assert r.exit_code == 2 and "--methods ' ,': expected one or more methods" in r.stderr
    assert not (tmp_path / "f.png").exists()


def test_diagram_and_chart_tables_are_named_by_their_file(nose, tmp_path):
    frame, meta = nose
    diagram = frame.assign(kind="cycle", branch=1, label="")  # told apart by its kind column
    broken = with_shimmy_key(
        write_table(diagram, tmp_path / "d.parquet", "parquet", meta), bad_config(meta)
    )
    lacking = write_table(frame.assign(kind="cycle"), tmp_path / "e.parquet", "parquet", meta)
    chart = write_table(
        pd.DataFrame({"Cd": [1.0], "crossing": [0], "V0": [1.0]}).iloc[:0],
        tmp_path / "c.parquet", "parquet", {**meta, "parameters": ["Cd"]},
    )  # fmt: skip
    for table, says in (
        (broken, "metadata['config'] is not a valid shimmy config"),
        (lacking, "missing column label; expected a diagram table"),
        (chart, "missing column"),
    ):
        result, _ = plot_cli(table, tmp_path / "f.png")
        assert result.exit_code == 2, result.stderr
        assert result.stderr.startswith(f"error: {table}: {says}"), result.stderr


@pytest.mark.parametrize(
    ("options", "says"),
    [
        (["--x", "mechanical_trail"], "--x does not apply to a sweep table"),
        (["--crossings", "all"], "--crossings does not apply to a sweep table"),
        (["--x", "Cd", "--y", "V"], "--x and --y do not apply to a sweep table"),
    ],
)
def test_an_option_the_picture_has_no_use_for_is_refused(nose, tmp_path, options, says):
    frame, meta = nose
    table = write_table(frame, tmp_path / "t.parquet", "parquet", meta)
    from shimmy_cli.cli import main as app
    from tests.clirunner import CliRunner

    r = CliRunner().invoke(app, ["plot", str(table), "-o", str(tmp_path / "f.png"), *options])
    assert r.exit_code == 2 and r.stderr.startswith(f"error: {table}: {says}"), r.stderr
    assert "which takes --state, --methods, --degrees" in r.stderr
    assert not (tmp_path / "f.png").exists()


@pytest.mark.parametrize(
    ("edit", "says"),
    [
        ({"parameters": 3}, "metadata 'parameters' is not a list"),
        ({"parameters": [1, 2]}, "metadata 'parameters' is not a list"),
        ({"units": ["in"]}, "metadata 'units' is not a mapping"),
    ],
)
def test_edited_metadata_of_the_wrong_type_is_one_message(nose, tmp_path, edit, says):
    import json

    frame, meta = nose
    table = write_table(frame, tmp_path / "t.parquet", "parquet", meta)
    with_shimmy_key(table, json.dumps({**meta, **edit}).encode())
    result, _ = plot_cli(table, tmp_path / "f.png")
    assert result.exit_code == 2 and result.stderr.startswith(f"error: {table}: {says}"), (
        result.stderr
    )


@pytest.mark.parametrize(
    ("kind", "options", "says"),
    [
        ("chart", ["--methods", "shooting"], "--methods does not apply to a stability chart"),
        ("chart", ["--state", "theta"], "--state does not apply to a stability chart"),
        ("diagram", ["--x", "Cd"], "--x does not apply to a bifurcation diagram"),
        ("diagram", ["--degrees"], "--degrees does not apply to a bifurcation diagram"),
    ],
)
def test_an_option_a_chart_or_diagram_has_no_use_for_is_refused(
    nose, tmp_path, kind, options, says
):
    from shimmy_cli.cli import main as app
    from tests.clirunner import CliRunner

    frame, meta = nose
    if kind == "chart":
        table = write_table(
            pd.DataFrame({"Cd": [1.0], "crossing": [0], "V0": [1.0]}), tmp_path / "c.parquet",
            "parquet", {**meta, "parameters": ["Cd"]},
        )  # fmt: skip
    else:
        table = write_table(frame.assign(kind="cycle"), tmp_path / "d.parquet", "parquet", meta)
    r = CliRunner().invoke(app, ["plot", str(table), "-o", str(tmp_path / "f.png"), *options])
    assert r.exit_code == 2 and r.stderr.startswith(f"error: {table}: {says}"), r.stderr
