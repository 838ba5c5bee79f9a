"""Figures of the study analysis (matplotlib imported inside the functions)."""

from __future__ import annotations

import os
from pathlib import Path

from .._plotstyle import axes as _axes
from .._plotstyle import new_figure, save_figure, theme

__all__ = ["plot_scores", "write_scores", "new_figure", "save_figure", "metric_label"]


def metric_label(metric: str, alpha: float) -> str:
    """Axis label of a metric, with its unit (and the penalty alpha for the score)."""
    return {"score": f"score s = t + {alpha:g}·c (s; alpha = {alpha:g} s per collision)",
            "time": "completion time t (s)",
            "collisions": "collisions c (count)"}.get(metric, metric)


def plot_scores(result, metric: str = "score", ax=None, *, whisker: float | None = None):
    """Box plot of one metric per condition, every participant's values joined by a line.

    Boxes span Tukey's hinges and whiskers reach the most extreme value within the fences
    of the analysis (its ``outlier_rule`` and whisker length): a point drawn beyond a whisker
    is exactly an outlier of the normality table.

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

    from ..errors import ParameterError
    from ..stats import tukey_hinges
    from .tables import visible  # labels are data: a tab or line break is shown, not drawn

    if not (hasattr(result, "metrics") and hasattr(result, "conditions")):
        raise ParameterError(f"plot_scores: result must be an analysis result (from "
                             f"am.analyse), got {type(result).__name__}")
    if metric not in result.metrics:
        raise ParameterError(f"metric {metric!r} was not analysed "
                             f"(have: {', '.join(result.metrics)})")
    w = result[metric].normality.whisker if whisker is None else whisker
    scores = result.scores
    conds = [c for c in result.conditions if (scores["condition"] == c).any()]
    stats = []
    for c in conds:
        x = np.sort(scores.loc[scores["condition"] == c, metric].to_numpy(dtype=float))
        lo, hi = tukey_hinges(x)
        step = w * (hi - lo)
        inside = x[(x >= lo - step) & (x <= hi + step)]
        stats.append({"med": float(np.median(x)), "q1": lo, "q3": hi,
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
        xs = np.arange(1, len(conds) + 1)
        for who, row in wide.iterrows():
            ax.plot(xs, row.to_numpy(dtype=float), marker="o", ms=4, lw=0.9, alpha=0.75,
                    label=f"participant {visible(who)}")
        ax.set_xlabel("condition")
        ax.set_ylabel(metric_label(metric, result.alpha))
        ax.set_title(f"{metric} per condition (lower is better; n = {len(wide)})")
        if len(wide) <= 12:
            ax.legend(fontsize="x-small", ncols=2, loc="best")
    return ax


def write_scores(result, path: str | os.PathLike, metric: str = "score") -> Path:
    """:func:`plot_scores` written as PNG (200 dpi) and SVG."""
    with theme():
        fig = new_figure(figsize=(6.5, 4.4))
        plot_scores(result, metric, fig.add_subplot())
        return save_figure(fig, path)
