"""Figures of the study analysis (matplotlib imported inside the functions)."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from .._io import save_png

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["scores_boxplot", "new_figure", "save_figure"]


def new_figure(**kwargs):
    """A figure on the non-interactive Agg canvas (no display needed, no global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path: str | os.PathLike, dpi: int = 100) -> None:
    """Save a PNG atomically, without a creation date (same data -> same bytes)."""
    save_png(fig, path, dpi)


def scores_boxplot(scores: pd.DataFrame, path: str | os.PathLike, *, dv: str = "score",
                   alpha: float = 5.0, whisker: float = 1.5) -> None:
    """Box plot of the scores per condition, with every participant's value and lines.

    Boxes span Tukey's hinges and whiskers reach the most extreme value within ``whisker``
    hinge-spreads: the same rule as the outlier column of the normality table, so a point
    drawn beyond a whisker is exactly a reported outlier.
    """
    import numpy as np

    from ..stats import tukey_hinges

    conds = [c for c in scores["condition"].cat.categories
             if (scores["condition"] == c).any()]
    stats = []
    for c in conds:
        x = np.sort(scores.loc[scores["condition"] == c, dv].to_numpy(dtype=float))
        lo, hi = tukey_hinges(x)
        step = whisker * (hi - lo)
        inside = x[(x >= lo - step) & (x <= hi + step)]
        stats.append({"med": float(np.median(x)), "q1": lo, "q3": hi,
                      "whislo": float(inside.min()), "whishi": float(inside.max()),
                      "fliers": x[(x < lo - step) | (x > hi + step)], "label": c})
    fig = new_figure(figsize=(5.5, 4.0))
    ax = fig.add_subplot()
    ax.bxp(stats, showfliers=True, widths=0.5)
    wide = scores.pivot(index="participant", columns="condition", values=dv)
    wide = wide.reindex(columns=conds)
    xs = np.arange(1, len(conds) + 1)
    for who, row in wide.iterrows():
        ax.plot(xs, row.to_numpy(dtype=float), marker="o", ms=4, lw=0.8, alpha=0.6,
                label=f"P{who}")
    ax.set_ylabel(f"score s = t + {alpha:g}·c  (s)" if dv == "score" else dv)
    ax.set_title("Penalised completion time per condition (lower is better)", fontsize=10)
    ax.legend(fontsize=7, ncols=2, loc="upper right", frameon=False)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)
