"""The figures API: each function draws on an Axes and returns it, with labels, units and
alpha from the result; policies have a discrete legend; files are PNG at 200 dpi + SVG."""

from __future__ import annotations

import math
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


# --------------------------------------------------------------------------- issue 22 §7
def _study(n: int, seed: int = 0):
    """n participants, times and collision counts with many equal counts."""
    import pandas as pd

    rng = np.random.default_rng(seed)
    rows = [(f"P{p + 1:02d}", c, round(float(rng.normal(130 + 5 * j, 6)), 1),
             int(rng.integers(0, 3)))
            for p in range(n) for j, c in enumerate(("NA", "RB", "ASC"))]
    frame = pd.DataFrame(rows, columns=["participant", "condition", "time_s", "collisions"])
    return am.analyse(am.trials_from_frame(frame))


def _participant_lines(ax):
    return [ln for ln in ax.get_lines() if ln.get_label().startswith("participant ")]


def _outside(ax) -> bool:
    fig = ax.figure
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    return ax.get_legend().get_window_extent(r).x0 >= ax.get_window_extent(r).x1


@pytest.mark.parametrize("metric", ["score", "time", "collisions"])
def test_twelve_participants_are_grey_with_highlighted_medians(metric):
    from matplotlib.colors import to_rgba

    res = _study(12)
    ax = am.plot_scores(res, metric=metric, ax=_ax())
    lines = _participant_lines(ax)
    assert len(lines) == 12
    assert {to_rgba(ln.get_color()) for ln in lines} == {to_rgba("0.55")}   # grey scheme
    med = [ln for ln in ax.get_lines() if ln.get_label() == "median"]
    assert len(med) == 1
    wide = res.scores.pivot(index="participant", columns="condition", values=metric)
    assert list(med[0].get_ydata()) == [float(np.median(wide[c])) for c in res.conditions]
    assert _outside(ax)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["participants (n = 12)", "median per condition"]


def test_up_to_eight_participants_get_distinct_colours():
    from matplotlib.colors import to_rgba

    ax = am.plot_scores(_study(8), metric="time", ax=_ax())
    colours = [to_rgba(ln.get_color()) for ln in _participant_lines(ax)]
    assert len(colours) == 8 and len(set(colours)) == 8
    assert _outside(ax)


def test_counts_are_dodged_with_integer_ticks():
    res = _study(12)
    ax = am.plot_scores(res, metric="collisions", ax=_ax())
    lines = _participant_lines(ax)
    xs = np.array([ln.get_xdata() for ln in lines])
    for j in range(3):                              # no two participants at one x
        assert len(set(np.round(xs[:, j], 9))) == 12
        assert np.all(np.abs(xs[:, j] - (j + 1)) <= 0.2 + 1e-12)
    ticks = [t for t in ax.get_yticks() if ax.get_ylim()[0] <= t <= ax.get_ylim()[1]]
    assert ticks and all(float(t).is_integer() for t in ticks)
    # a continuous metric is not dodged
    ax = am.plot_scores(res, metric="time", ax=_ax())
    assert all(list(ln.get_xdata()) == [1.0, 2.0, 3.0] for ln in _participant_lines(ax))


def test_box_method_is_stated_and_follows_the_outlier_rule():
    from assistme_study.report.figures import box_method

    assert "Tukey's hinges" in box_method("tukey")
    assert "type-7 quartiles" in box_method("quantile")
    t = am.load_trials(DATA / "paper_trials_long.csv")
    res = am.analyse(t, outlier_rule="quantile")
    ax = am.plot_scores(res, metric="score", ax=_ax())
    box = ax.patches[1].get_path().get_extents()           # RB's box
    rb = res["score"].descriptives.set_index("condition").loc["RB"]
    assert (box.y0, box.y1) == pytest.approx((rb["q1"], rb["q3"]))


@pytest.fixture(scope="module")
def twelve_simulated(tmp_path_factory):
    from sim_fixtures import tiny_circuit

    circ = tiny_circuit(tmp_path_factory.mktemp("tiny"))
    return am.simulate_study(12, seed=0, pool="impaired", circuit=str(circ))


def test_trajectories_in_metres_grey_for_twelve_with_contacts_at_the_footprint(
        twelve_simulated):
    from matplotlib.colors import to_rgba

    from assistme_study.report.figures import contact_points, plot_trajectories

    sim = twelve_simulated
    ax = plot_trajectories(sim, "NA", ax=_ax())
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (m)", "y (m)")
    lines = _participant_lines(ax)
    assert len(lines) == 12
    assert {to_rgba(ln.get_color()) for ln in lines} == {to_rgba("0.5")}
    assert _outside(ax)
    # each marker touches its obstacle (within one control step of travel), while the
    # logged axle position stays at least the chair's half width away
    cx, cy = contact_points(sim)
    assert len(cx) == len(sim.contacts) > 0
    rects = np.asarray(sim.circuit.rects)
    names = list(sim.circuit.rect_names)

    def gap(x, y, ob):
        x0, y0, x1, y1 = rects[names.index(ob)]
        return math.hypot(max(x0 - x, 0, x - x1), max(y0 - y, 0, y - y1))

    marks = [gap(x, y, o) for x, y, o in zip(cx, cy, sim.contacts["obstacle"], strict=True)]
    axles = [gap(x, y, o) for x, y, o in zip(sim.contacts["x_m"], sim.contacts["y_m"],
                                             sim.contacts["obstacle"], strict=True)]
    assert max(marks) <= 0.1
    assert min(axles) >= 0.3
    na = (sim.contacts["condition"] == "NA").to_numpy()
    drawn = [ln for ln in ax.get_lines() if ln.get_label().startswith("contacts")][0]
    np.testing.assert_allclose(drawn.get_xdata(), cx[na])
