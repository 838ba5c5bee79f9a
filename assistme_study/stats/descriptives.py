"""Descriptive statistics per condition and Tukey's hinges."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ._common import _check_frame, _check_str, _unit
from .blocks import _groups

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


def describe(data: pd.DataFrame, *, dv: str, within: str = "condition") -> pd.DataFrame:
    """Descriptive statistics per condition.

    Returns a tidy frame with ``condition, n, mean, sd, median, q1, q3, min, max``; ``sd`` uses
    ``ddof=1`` and the quartiles the linear interpolation of R's type 7 (numpy's default).
    A condition with one value has ``sd`` NaN (undefined), stated in the column's meaning.

    Examples
    --------
    >>> import assistme_study as am
    >>> s = am.score_table(am.load_trials("data/paper_trials_long.csv"), alpha=5)
    >>> am.describe(s, dv="score")[["condition", "mean", "sd"]].round(2).to_numpy().tolist()
    [['NA', 114.5, 11.68], ['RB', 151.0, 17.34], ['ASC', 137.25, 7.37]]
    """
    import pandas as pd

    _check_frame(data, "describe")
    _check_str(dv, "dv")
    _check_str(within, "within")
    rows = []
    for cond, x in _groups(data, dv, within):
        n = x.size
        u, sc = _unit(x)       # statistics of x / max|x|, scaled back: no overflow near 1e308
        rows.append({
            "condition": cond, "n": n,
            "mean": float(sc * u.mean()) if n else math.nan,
            "sd": float(sc * u.std(ddof=1)) if n > 1 else math.nan,
            "median": float(sc * np.median(u)) if n else math.nan,
            "q1": float(sc * np.percentile(u, 25)) if n else math.nan,
            "q3": float(sc * np.percentile(u, 75)) if n else math.nan,
            "min": float(x.min()) if n else math.nan,
            "max": float(x.max()) if n else math.nan,
        })
    return pd.DataFrame(rows, columns=["condition", "n", "mean", "sd", "median", "q1", "q3",
                                       "min", "max"])


def tukey_hinges(x: Sequence[float]) -> tuple[float, float]:
    """Tukey's lower and upper hinges: medians of the lower and upper halves.

    With an odd count the median belongs to both halves (Tukey 1977, the boxplot rule of
    jamovi/SPSS "Tukey's hinges").

    Examples
    --------
    >>> tukey_hinges([142, 142, 143, 177])
    (142.0, 160.0)

    Values near the float range do not overflow (the medians of x / s, s a power of two):

    >>> tukey_hinges([1e308, 1.5e308, 1.7e308, 1.7e308])
    (1.25e+308, 1.7e+308)
    """
    s = np.sort(np.asarray(x, dtype=float))
    n = s.size
    if n == 0:
        return math.nan, math.nan
    half = (n + 1) // 2
    u, sc = _unit(s)        # the mean of two middle values: no overflow near 1e308
    return float(sc * np.median(u[:half])), float(sc * np.median(u[n - half:]))
