"""Stability-chart figures: critical speeds against one parameter, first shimmy speed over two."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from shimmy_cli.errors import ConfigError
from shimmy_cli.io.config import parse_config
from shimmy_cli.plotting import chart_figure, plot_chart
from shimmy_cli.studies.critical_speed import stability_chart
from shimmy_cli.studies.parameters import models_for, parameter_sets
from tests.conftest import CONFIGS

BASE = (CONFIGS / "nose_gear.toml").read_text().split("[sweep]")[0]
MAGIC = {".png": b"\x89PNG\r\n\x1a\n", ".svg": b"<?xml", ".pdf": b"%PDF-"}


def make_chart(parameters: str) -> tuple[pd.DataFrame, list[str]]:
    config = parse_config(BASE + "[sweep]\nvelocity = [300.0]\n[sweep.parameters]\n" + parameters)
    sets = parameter_sets(config)
    chart = stability_chart(
        models_for(config, sets),
        sets.names,
        sets.values,
        tuple(config.critical_speed.velocity_range),
        config.critical_speed.grid_points,
    )
    return chart, list(sets.names)


@pytest.fixture(scope="module")
def one_axis():
    return make_chart("mechanical_trail = { start = 1.0, stop = 6.0, num = 5 }\n")


@pytest.fixture(scope="module")
def two_axes():
    # pivot_damping = 20000 damps every crossing out: "no shimmy in range".
    return make_chart(
        "mechanical_trail = [1.0, 2.5, 4.0, 6.0]\npivot_damping = [500.0, 2268.0, 20000.0]\n"
    )


@pytest.mark.parametrize("suffix", [".png", ".svg", ".pdf"])
def test_formats(tmp_path, one_axis, two_axes, suffix):
    for name, (chart, names) in {"one": one_axis, "two": two_axes}.items():
        out = tmp_path / f"{name}{suffix}"
        assert plot_chart(chart, out, parameters=names) == out
        assert out.read_bytes().startswith(MAGIC[suffix])
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"one{suffix}", f"two{suffix}"]


def test_one_axis_plots_every_crossing(one_axis):
    chart, names = one_axis
    fig = chart_figure(chart, parameters=names, crossings="all")
    ax = fig.axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    first = chart[chart.crossing == 0].sort_values("mechanical_trail")
    np.testing.assert_array_equal(lines["crossing 0"].get_xdata(), first.mechanical_trail)
    np.testing.assert_array_equal(lines["crossing 0"].get_ydata(), first.V0)
    second = chart[chart.crossing == 1].sort_values("mechanical_trail")
    np.testing.assert_array_equal(lines["crossing 1"].get_ydata(), second.V0)
    assert ax.get_xlabel() == "mechanical_trail"
    assert ax.get_ylabel() == "critical speed V0"
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "crossing 0" in legend and "supercritical (filled)" in legend
    assert len(fig.axes) == 1


def test_one_axis_groups_the_other_parameter(two_axes):
    chart, names = two_axes
    fig = chart_figure(chart, parameters=names, x="mechanical_trail", crossings="all")
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    assert "crossing 0, pivot_damping = 500" in labels
    assert "crossing 1, pivot_damping = 2268" in labels
    line = dict(zip(labels, fig.axes[0].get_lines(), strict=True))[
        "crossing 0, pivot_damping = 500"
    ]
    want = chart[(chart.crossing == 0) & (chart.pivot_damping == 500.0)]
    np.testing.assert_array_equal(line.get_ydata(), want.sort_values("mechanical_trail").V0)
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "no crossing in range" in legend


def test_two_axes_has_a_colorbar(two_axes):
    chart, names = two_axes
    fig = chart_figure(chart, parameters=names)
    ax, bar = fig.axes
    assert bar.get_ylabel() == "first shimmy speed V0"
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("mechanical_trail", "pivot_damping")
    mesh = ax.collections[0]
    values = np.ma.getdata(mesh.get_array()).reshape(3, 4)  # rows: pivot_damping
    mask = np.ma.getmaskarray(mesh.get_array()).reshape(3, 4)
    assert mask[2].all() and not mask[:2].any()  # 20000: no shimmy
    first = chart[(chart.pivot_damping == 500.0) & (chart.crossing == 0)]
    np.testing.assert_array_equal(values[0], first.sort_values("mechanical_trail").V0)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["no shimmy in range"]
    # swapped axes
    fig = chart_figure(chart, parameters=names, x="pivot_damping", y="mechanical_trail")
    assert fig.axes[0].get_xlabel() == "pivot_damping" and len(fig.axes) == 2


def test_sampled_chart_is_a_scatter(two_axes):
    chart, names = two_axes
    fig = chart_figure(chart, parameters=names, x="mechanical_trail", sampled=True)
    line = next(ln for ln in fig.axes[0].get_lines() if ln.get_label() == "crossing 0")
    assert line.get_linestyle() == "None"
    assert len(line.get_ydata()) == int(((chart.crossing == 0) & (chart.kind == "hopf")).sum())
    fig = chart_figure(chart, parameters=names, sampled=True)
    assert len(fig.axes) == 2  # points coloured by a colour bar


@pytest.mark.parametrize(
    ("change", "kwargs", "message"),
    [
        (lambda c: c.drop(columns="V0"), {}, "missing column V0"),
        (lambda c: c.drop(columns="direction"), {}, "missing column direction"),
        (lambda c: c.iloc[:0], {}, "no rows"),
        (lambda c: c, {"x": "mechanical_trial"}, "did you mean 'mechanical_trail'"),
        (lambda c: c, {"y": "pivot_damping"}, "give x as well"),
        (lambda c: c, {"x": "pivot_damping", "y": "pivot_damping"}, "two different"),
        (lambda c: c.assign(inertia=189.0), {"parameters": ["inertia", "pivot_damping", "mechanical_trail"]}, "choose the one"),
        (lambda c: c, {"parameters": ["mechanical_trail", "pivot_dampin"]}, "missing column pivot_dampin"),
        (lambda c: c, {"parameters": []}, "at least one"),
        (lambda c: c.assign(inertia=c.index.astype(float)), {"parameters": ["mechanical_trail", "pivot_damping", "inertia"], "x": "mechanical_trail", "y": "pivot_damping"}, "inertia varies too"),
        (lambda c: c.assign(V0="fast"), {}, "the table: column V0 must hold numbers"),
    ],
)  # fmt: skip
def test_bad_input(tmp_path, two_axes, change, kwargs, message):
    chart, names = two_axes
    kwargs = {"parameters": names, **kwargs}
    out = tmp_path / "chart.png"
    with pytest.raises(ConfigError, match=message):
        plot_chart(change(chart), out, **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_too_many_series(tmp_path):
    chart, names = make_chart(
        "mechanical_trail = [2.0, 3.0]\npivot_damping = { start = 1000.0, stop = 3000.0, num = 11 }\n"
    )
    with pytest.raises(ConfigError, match="11 combinations of pivot_damping besides"):
        plot_chart(chart, tmp_path / "c.png", parameters=names, x="mechanical_trail")
    assert list(tmp_path.iterdir()) == []
    assert len(chart_figure(chart, parameters=names).axes) == 2  # over two it is fine


@pytest.mark.parametrize("path", ["chart.txt", "missing/chart.png"])
def test_bad_output(tmp_path, one_axis, path):
    chart, names = one_axis
    with pytest.raises(ConfigError):
        plot_chart(chart, tmp_path / path, parameters=names)
    assert list(tmp_path.iterdir()) == []


def test_does_not_change_the_chart(one_axis):
    chart, names = one_axis
    before = chart.copy()
    chart_figure(chart, parameters=names)
    pd.testing.assert_frame_equal(chart, before)
