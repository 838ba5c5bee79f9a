"""The figures API: each function draws on an Axes and returns it, with labels, units and
alpha from the result; policies have a discrete legend; files are PNG at 200 dpi + SVG."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

import assistme_study as am
from assistme_study._plotstyle import new_figure, save_figure, theme

DATA = Path(__file__).parents[1] / "data"


@pytest.fixture(scope="module")
def res():
    return am.analyse(am.load_trials(DATA / "paper_trials_long.csv"), alpha=7.5)


@pytest.fixture(scope="module")
def costmap():
    return am.solve("naughty", penalty=False)


@pytest.fixture(scope="module")
def boundary():
    return am.asc_boundary(am.MapPair.from_solver("naughty"))


def _ax(projection=None):
    with theme():
        return new_figure().add_subplot(projection=projection)


@pytest.mark.parametrize(("metric", "unit"), [("score", "(s; alpha = 7.5 s per collision)"),
                                              ("time", "(s)"), ("collisions", "(count)")])
def test_plot_scores_returns_the_axes_with_units_and_alpha(res, metric, unit):
    ax = _ax()
    out = am.plot_scores(res, metric=metric, ax=ax)
    assert out is ax
    assert unit in ax.get_ylabel()
    assert [t.get_text() for t in ax.get_xticklabels()] == list(res.conditions)
    # one line per participant, through that participant's values
    lines = [ln for ln in ax.get_lines() if ln.get_label().startswith("participant")]
    assert len(lines) == len(res.participants)
    wide = res.scores.pivot(index="participant", columns="condition", values=metric)
    assert sorted(tuple(ln.get_ydata()) for ln in lines) == sorted(
        tuple(r) for r in wide[list(res.conditions)].to_numpy(dtype=float))


def test_plot_scores_rejects_a_metric_not_analysed(res):
    r = am.analyse(am.load_trials(DATA / "paper_trials_long.csv"), metrics="score")
    with pytest.raises(am.ParameterError, match="'time' was not analysed"):
        am.plot_scores(r, metric="time", ax=_ax())


def test_plot_policy_has_one_legend_entry_per_control(costmap):
    ax = am.plot_policy(costmap, ax=_ax())
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    controls = [lab for lab in labels if lab.startswith("u = ")]
    assert len(controls) == len(costmap.u) == 6
    counts = [int(lab.rsplit("(", 1)[1].rstrip(")")) for lab in controls]
    # every non-terminal solved state is counted under exactly one control
    assert sum(counts) == int(costmap.solved_mask.sum())
    for lab, u in zip(controls, costmap.u, strict=True):
        assert f"{u:+.2f} m/s" in lab
        assert int(lab.rsplit("(", 1)[1].rstrip(")")) == int(np.sum(
            np.isclose(costmap.policy, u) & ~costmap.terminal_mask))
    assert not ax.figure.axes[1:]  # no continuous colour bar


@pytest.mark.parametrize("kind", ["heatmap", "surface"])
def test_plot_cost_map_kinds(costmap, kind):
    ax = am.plot_cost_map(costmap, kind=kind, ax=_ax("3d" if kind == "surface" else None))
    assert ax.get_xlabel() == "position x (m)" and ax.get_ylabel() == "speed v (m/s)"
    assert "terminal state" in [t.get_text() for t in ax.get_legend().get_texts()][0]
    if kind == "surface":
        surf = ax.collections[0]
        assert surf.get_alpha() in (None, 1.0)  # opaque: no checkerboard of translucency
        assert ax.get_zlabel() == "J (s)"
    cbar = ax.figure.axes[-1]
    assert "(s)" in cbar.get_ylabel()


def test_plot_cost_map_surface_needs_3d_axes(costmap):
    with pytest.raises(am.ParameterError, match="3-D Axes"):
        am.plot_cost_map(costmap, kind="surface", ax=_ax())
    with pytest.raises(am.ParameterError, match="kind must be"):
        am.plot_cost_map(costmap, kind="contour", ax=_ax())


def test_safety_areas_legend_has_rear_strip_and_terminal_state(boundary):
    ax = am.plot_safety_areas(boundary.areas, ax=_ax())
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    counts = boundary.areas.counts()
    assert f"rear strip ({counts['rear']})" in labels
    assert f"terminal state ({counts['terminal']})" in labels
    assert counts["rear"] > 0 and counts["terminal"] > 0


def test_used_boundary_is_drawn_above_its_fit(boundary):
    fit = am.fit_power_boundary(boundary)
    ax = am.plot_boundary(boundary, fit, ax=_ax())
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    used = lines["from maps (used)"]
    fit_line = next(ln for k, ln in lines.items() if k.startswith("fit:"))
    # the used boundary is the widest line, the thinner dashed fit stays visible on it
    assert used.get_linewidth() > max(ln.get_linewidth() for ln in lines.values()
                                      if ln is not used)
    assert fit_line.get_linestyle() == "--"
    assert ax.get_ylabel().endswith("(m/s)") and ax.get_xlabel().endswith("(m)")


def test_functions_without_ax_make_their_own_figure(costmap):
    import matplotlib.pyplot as plt

    ax = am.plot_policy(costmap)
    try:
        assert ax.figure in [plt.figure(n) for n in plt.get_fignums()]
    finally:
        plt.close(ax.figure)


def test_files_are_png_at_200_dpi_and_svg_without_date(tmp_path, res):
    with theme():
        fig = new_figure(figsize=(4.0, 3.0))
        am.plot_scores(res, ax=fig.add_subplot())
        path = save_figure(fig, tmp_path / "f.png")
    head = path.read_bytes()[:24]
    width, height = struct.unpack(">II", head[16:24])
    assert (width, height) == (800, 600)  # 4 x 3 inches at 200 dpi
    svg = path.with_suffix(".svg").read_text()
    assert "<dc:date>" not in svg
    again = tmp_path / "g.png"
    with theme():
        fig = new_figure(figsize=(4.0, 3.0))
        am.plot_scores(res, ax=fig.add_subplot())
        save_figure(fig, again)
    assert again.with_suffix(".svg").read_bytes() == path.with_suffix(".svg").read_bytes()
    assert again.read_bytes() == path.read_bytes()
