"""Checks of the parametric assumption per condition: Shapiro-Wilk, skewness, outliers."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterError
from ._common import _check_frame, _check_str, _unit
from .blocks import _groups
from .descriptives import tukey_hinges

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


#: Largest n for which scipy's Shapiro-Wilk p-value approximation (Royston 1995) is validated.
SHAPIRO_MAX_N = 5000


@dataclass(frozen=True)
class NormalityResult:
    """Per-condition checks of the parametric assumption.

    ``table`` has one row per condition: ``condition, n, W, pvalue, skewness, skewness_se,
    outliers`` (list of outlying values, empty when none), ``normal`` (True/False, or the
    string ``"not computable"`` when n < 3 or the values have no spread).
    """

    table: pd.DataFrame
    alpha: float
    skew_limit: float
    outlier_rule: str
    whisker: float
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        return self.table.copy()

    @property
    def holds(self) -> bool:
        """Whether every condition meets the parametric assumption."""
        return bool((self.table["normal"] == True).all())  # noqa: E712 - may hold strings

    def _repr_html_(self) -> str:  # pragma: no cover
        return self.table.to_html(index=False)


def normality(data: pd.DataFrame, *, dv: str, within: str = "condition", alpha: float = 0.05,
              skew_limit: float = 1.0, outlier_rule: str = "tukey",
              whisker: float = 1.5) -> NormalityResult:
    r"""Shapiro-Wilk, skewness and boxplot outliers per condition.

    Parameters
    ----------
    alpha : float, default 0.05
        Shapiro-Wilk level: normality is rejected when p < alpha.
    skew_limit : float, default 1
        Rule of thumb: the assumption is violated when ``|G1| > skew_limit``.
    outlier_rule : {'tukey', 'quantile'}
        Fences ``whisker`` steps beyond Tukey's hinges (default; reproduces the reference
        study's "no outliers") or beyond the type-7 quartiles (jamovi's box plot).
    whisker : float, default 1.5
        Fence distance in interquartile ranges.

    Notes
    -----
    The skewness is the bias-corrected sample skewness

    .. math:: G_1 = \frac{\sqrt{n(n-1)}}{n-2}\,\frac{m_3}{m_2^{3/2}},\qquad
              SE(G_1) = \sqrt{\frac{6n(n-1)}{(n-2)(n+1)(n+3)}}

    A condition meets the parametric assumption when Shapiro-Wilk's p >= ``alpha``,
    ``|G1| <= skew_limit`` and it has no outlier. With the reference study's scores this gives
    NA normal, RB (p = 0.003) and ASC (G1 = 1.70) not, as the paper reports.
    """
    import pandas as pd
    from scipy import stats

    if outlier_rule not in ("tukey", "quantile"):
        raise ParameterError(f"outlier_rule must be 'tukey' or 'quantile', got {outlier_rule!r}")
    if not 0 < alpha < 1:
        raise ParameterError(f"alpha (Shapiro-Wilk level) must be in (0, 1), got {alpha!r}")
    if not skew_limit > 0:
        raise ParameterError(f"skew_limit must be > 0, got {skew_limit!r}")
    if not whisker >= 0:
        raise ParameterError(f"whisker must be >= 0, got {whisker!r}")
    _check_frame(data, "normality")
    _check_str(dv, "dv")
    _check_str(within, "within")
    rows, notes = [], []
    for cond, x in _groups(data, dv, within):
        n = x.size
        spread = n > 0 and bool(x.max() > x.min())
        u = _unit(x)[0]        # every check is scale invariant: work on x / max|x|
        W = p = g1 = se = math.nan
        if n >= 3 and spread:
            with warnings.catch_warnings():
                # scipy warns above n = 5000; said in the notes instead
                warnings.filterwarnings("ignore", message=".*N > 5000.*")
                res = stats.shapiro(u)
            W, p = float(res.statistic), float(res.pvalue)
            g1 = float(stats.skew(u, bias=False))
            se = math.sqrt(6.0 * n * (n - 1) / ((n - 2) * (n + 1) * (n + 3)))
            if n > SHAPIRO_MAX_N:
                notes.append(f"{cond}: n = {n} > {SHAPIRO_MAX_N}: Shapiro-Wilk's p-value "
                             f"approximation is validated only up to n = {SHAPIRO_MAX_N}, and "
                             f"at this n it rejects departures too small to matter; read the "
                             f"skewness (G1 = {g1:.3g}) instead")
        elif n < 3:
            notes.append(f"{cond}: n = {n} < 3, Shapiro-Wilk and skewness are not computable")
        else:
            notes.append(f"{cond}: all {n} values equal ({x[0]:g}); Shapiro-Wilk and skewness "
                         f"are not computable")
        if n:
            lo, hi = tukey_hinges(u) if outlier_rule == "tukey" else (
                float(np.percentile(u, 25)), float(np.percentile(u, 75)))
            step = whisker * (hi - lo)
            out = [float(v) for v, w in zip(x, u, strict=True)
                   if w < lo - step or w > hi + step]
        else:
            out = []
        if math.isnan(p):
            verdict: bool | str = "not computable"
        else:
            verdict = bool(p >= alpha and abs(g1) <= skew_limit and not out)
        rows.append({"condition": cond, "n": n, "W": W, "pvalue": p, "skewness": g1,
                     "skewness_se": se, "outliers": out, "normal": verdict})
    table = pd.DataFrame(rows, columns=["condition", "n", "W", "pvalue", "skewness",
                                        "skewness_se", "outliers", "normal"])
    return NormalityResult(table=table, alpha=alpha, skew_limit=skew_limit,
                           outlier_rule=outlier_rule, whisker=whisker, notes=tuple(notes))
