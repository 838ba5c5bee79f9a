"""Figures of the study analysis (matplotlib imported inside the functions)."""

from __future__ import annotations

import os
from pathlib import Path

from .._plotstyle import axes as _axes
from .._plotstyle import new_figure, save_figure, theme

__all__ = ["plot_scores", "write_scores", "new_figure", "save_figure", "metric_label",
           "box_method", "plot_trajectories", "write_trajectories", "contact_points",
           "MAX_COLOURED"]


def metric_label(metric: str, alpha: float) -> str:
    """Axis label of a metric, with its unit (and the penalty alpha for the score)."""
    return {"score": f"score s = t + {alpha:g}·c (s; alpha = {alpha:g} s per collision)",
            "time": "completion time t (s)",
            "collisions": "collisions c (count)"}.get(metric, metric)


#: Up to this many participants get a colour each (the colour-blind-safe palette has no
#: more distinct ones); above it their lines are grey and the medians are highlighted.
MAX_COLOURED = 8


def box_method(outlier_rule: str = "tukey", whisker: float = 1.5) -> str:
    """How :func:`plot_scores` draws its boxes, in words (the figure's caption)."""
    hinge = ("Tukey's hinges (medians of the lower and upper halves; for small n they can "
             "differ from the type-7 quartiles of the descriptives table)"
             if outlier_rule == "tukey" else
             "the type-7 quartiles of the descriptives table")
    return (f"box: median and {hinge}; whiskers to the furthest value within {whisker:g} box "
            f"lengths; diamonds beyond are the outliers of the normality table")


def _is_count(values) -> bool:
    import numpy as np

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return bool(v.size) and bool(np.all(v == np.round(v)))


def plot_scores(result, metric: str = "score", ax=None, *, whisker: float | None = None):
    """Box plot of one metric per condition, every participant's values joined by a line.

    Boxes span the hinges of the analysis' outlier rule (Tukey's hinges by default, the
    type-7 quartiles with ``outlier_rule="quantile"``) and whiskers reach the most extreme
    value within the fences: a point drawn beyond a whisker is exactly an outlier of the
    normality table; :func:`box_method` says so in words (the report's caption).

    Up to :data:`MAX_COLOURED` participants each get a distinct colour; with more, their
    lines are grey and the condition medians are drawn in black. Integer-valued metrics
    (collisions) are dodged sideways per participant, so equal counts do not hide each
    other, and get integer ticks. The legend sits outside the data, right of the axes.

    Parameters
    ----------
    result : StudyAnalysis
        From :func:`assistme_study.analyse`; labels, units and alpha are taken from it.
    metric : {"score", "time", "collisions"}
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.axes.Axes
    """
    import numpy as np
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    from .._plotstyle import palette
    from ..errors import ParameterError
    from ..stats import tukey_hinges
    from ..stats._common import _unit
    from .tables import visible  # labels are data: a tab or line break is shown, not drawn

    if not (hasattr(result, "metrics") and hasattr(result, "conditions")):
        raise ParameterError(f"plot_scores: result must be an analysis result (from "
                             f"am.analyse), got {type(result).__name__}")
    if metric not in result.metrics:
        raise ParameterError(f"metric {metric!r} was not analysed "
                             f"(have: {', '.join(result.metrics)})")
    norm = result[metric].normality
    w = norm.whisker if whisker is None else whisker
    rule = getattr(norm, "outlier_rule", "tukey")
    scores = result.scores
    conds = [c for c in result.conditions if (scores["condition"] == c).any()]
    stats = []
    for c in conds:
        x = np.sort(scores.loc[scores["condition"] == c, metric].to_numpy(dtype=float))
        u, sc = _unit(x)    # statistics of x / s, s a power of two: no overflow near 1e308
        lo, hi = (tukey_hinges(x) if rule == "tukey" else
                  (float(sc * np.percentile(u, 25)), float(sc * np.percentile(u, 75))))
        step = w * (hi - lo)
        inside = x[(x >= lo - step) & (x <= hi + step)]
        stats.append({"med": float(sc * np.median(u)), "q1": lo, "q3": hi,
                      "whislo": float(inside.min()), "whishi": float(inside.max()),
                      "fliers": x[(x < lo - step) | (x > hi + step)], "label": visible(c)})
    with theme():
        ax = _axes(ax, figsize=(6.0, 4.2))
        ax.bxp(stats, showfliers=True, widths=0.5,
               medianprops={"color": "black", "lw": 1.5},
               boxprops={"facecolor": "0.92"}, patch_artist=True,
               flierprops={"marker": "D", "markerfacecolor": "none", "markersize": 8})
        wide = scores.pivot(index="participant", columns="condition", values=metric)
        wide = wide.reindex(columns=conds)
        n = len(wide)
        xs = np.arange(1, len(conds) + 1, dtype=float)
        count = _is_count(wide.to_numpy())
        # dodge integer counts: participant i sits at a fixed offset within +-0.2
        offsets = (np.linspace(-0.2, 0.2, n) if count and n > 1 else np.zeros(n))
        grey = n > MAX_COLOURED
        pal = palette(max(n, 1)) if not grey else []
        for i, (who, row) in enumerate(wide.iterrows()):
            colour = "0.55" if grey else pal[i]
            ax.plot(xs + offsets[i], row.to_numpy(dtype=float), marker="o",
                    ms=3 if grey else 4, lw=0.7 if grey else 0.9,
                    alpha=0.6 if grey else 0.85, color=colour,
                    label=f"participant {visible(who)}")
        handles = None
        if grey:
            med = [s_["med"] for s_ in stats]
            ax.plot(xs, med, color="black", lw=2.4, marker="D", ms=6, zorder=6,
                    label="median")
            handles = [Line2D([], [], color="0.55", marker="o", ms=3, lw=0.7,
                              label=f"participants (n = {n})"),
                       Line2D([], [], color="black", marker="D", ms=6, lw=2.4,
                              label="median per condition")]
        if count:
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xticks(xs, [visible(c) for c in conds])
        ax.set_xlabel("condition")
        ax.set_ylabel(metric_label(metric, result.alpha))
        ax.set_title(f"{metric} per condition (lower is better; n = {n})")
        ax.legend(handles=handles, fontsize="x-small", loc="upper left",
                  bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, frameon=False,
                  ncols=1 if grey or n <= 12 else 2)
    return ax


def write_scores(result, path: str | os.PathLike, metric: str = "score") -> Path:
    """:func:`plot_scores` written as PNG (200 dpi) and SVG."""
    with theme():
        fig = new_figure(figsize=(7.6, 4.4))
        plot_scores(result, metric, fig.add_subplot())
        return save_figure(fig, path)


def contact_points(sim) -> tuple:
    """Where each contact of a simulated study touched: the point of the chair's footprint
    nearest to the obstacle it hit (not the drive-axle position the simulator logs, up to
    0.75 m behind the front edge).

    ``sim`` is a :class:`~assistme_study.sim.SimulationResult`; returns ``(x, y)`` arrays in
    metres, one entry per row of ``sim.contacts``. The heading is the logged one at the
    contact's sample; the footprint is :class:`~assistme_study.sim.geometry.Chair`'s.
    """
    import numpy as np

    from ..sim.geometry import Chair

    c = sim.contacts
    if not len(c):
        return np.zeros(0), np.zeros(0)
    chair = Chair()
    rects = np.asarray(sim.circuit.rects, dtype=float)
    names = list(sim.circuit.rect_names)
    # the footprint's outline in the chair frame (x forward from the axle, y left)
    m = 25
    fx = np.concatenate([np.linspace(-chair.rear, chair.front, m), np.full(m, chair.front),
                         np.linspace(chair.front, -chair.rear, m), np.full(m, -chair.rear)])
    fy = np.concatenate([np.full(m, -chair.half_width),
                         np.linspace(-chair.half_width, chair.half_width, m),
                         np.full(m, chair.half_width),
                         np.linspace(chair.half_width, -chair.half_width, m)])
    logs = sim.logs
    xs, ys = np.empty(len(c)), np.empty(len(c))
    for i, row in enumerate(c.itertuples(index=False)):
        lg = logs[(logs["participant"] == row.participant) & (logs["condition"] == row.condition)]
        th = float(lg["heading_rad"].to_numpy()[np.argmin(np.abs(lg["t_s"].to_numpy()
                                                                  - row.t_s))])
        px = row.x_m + fx * np.cos(th) - fy * np.sin(th)
        py = row.y_m + fx * np.sin(th) + fy * np.cos(th)
        x0, y0, x1, y1 = rects[names.index(row.obstacle)]
        dx = np.maximum.reduce([x0 - px, np.zeros_like(px), px - x1])
        dy = np.maximum.reduce([y0 - py, np.zeros_like(py), py - y1])
        j = int(np.argmin(dx * dx + dy * dy))
        xs[i], ys[i] = px[j], py[j]
    return xs, ys


def plot_trajectories(sim, condition: str, ax=None):
    """One condition's paths over the circuit (axes in metres), obstacles filled, each
    contact marked where the footprint touched (:func:`contact_points`).

    Up to :data:`MAX_COLOURED` participants get a colour each, more are drawn in grey; the
    legend sits outside the arena, right of the axes. Returns the Axes.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    from .._plotstyle import palette

    with theme():
        ax = _axes(ax, figsize=(7.5, 3.2))
        for x0, y0, x1, y1 in sim.circuit.rects:
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="tab:orange", alpha=0.8,
                                   lw=0))
        lg = sim.logs[sim.logs["condition"] == condition]
        people = list(dict.fromkeys(lg["participant"]))
        grey = len(people) > MAX_COLOURED
        pal = palette(max(len(people), 1)) if not grey else []
        for i, p in enumerate(people):
            g = lg[lg["participant"] == p]
            ax.plot(g["x_m"], g["y_m"], lw=0.6, alpha=0.6 if grey else 0.8,
                    color="0.5" if grey else pal[i], label=f"participant {p}")
        cx, cy = contact_points(sim)
        sel = (sim.contacts["condition"] == condition).to_numpy()
        ax.plot(cx[sel], cy[sel], "kx", ms=6, mew=1.4,
                label=f"contacts ({int(sel.sum())}), at the footprint")
        w, h = sim.circuit.size
        ax.set_xlim(-0.25, w + 0.25)
        ax.set_ylim(-0.25, h + 0.25)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        illustrative = getattr(sim.pool_spec, "calibration", True) is None
        ax.set_title(f"{condition}: {sim.pool_spec.name} pool"
                     f"{' (illustrative)' if illustrative else ''}, {len(people)} participants",
                     fontsize=9)
        handles = None
        if grey:
            handles = [Line2D([], [], color="0.5", lw=0.8,
                              label=f"participants (n = {len(people)})"),
                       Line2D([], [], color="k", marker="x", ls="", ms=6, mew=1.4,
                              label=f"contacts ({int(sel.sum())}), at the footprint")]
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                  borderaxespad=0.0, fontsize=7, frameon=False)
    return ax


def write_trajectories(sim, path: str | os.PathLike) -> Path:
    """:func:`plot_trajectories` for every condition, one panel each (PNG + SVG)."""
    import numpy as np

    conds = sim.settings["conditions"]
    with theme():
        fig = new_figure(figsize=(8.5, 3.0 * len(conds)))
        axes = np.atleast_1d(fig.subplots(len(conds), 1))
        for ax, cond in zip(axes, conds, strict=True):
            plot_trajectories(sim, cond, ax)
        return save_figure(fig, path)
