"""Descriptives, normality checks, Friedman's test and Durbin-Conover pairwise comparisons.

All functions take long (tidy) data with keyword-only role names, as pingouin does::

    friedman(data, dv="score", within="condition", subject="participant")

Only complete blocks enter the rank tests (a participant without a value for some condition is
dropped listwise and named in ``notes``). Ties get average ranks, and every statistic is the
tie-corrected one. The degenerate cases are handled explicitly and explained in ``notes``
rather than leaking ``NaN`` or a ``RuntimeWarning``:

* every block ranks the conditions identically (Kendall's W = 1): the Iman-Davenport F and
  the Conover statistics have a zero denominator; they are reported as ``inf`` with p = 0;
* every observation of a block tied: Friedman's chi-square is 0/0; it is reported as 0 with
  p = 1 (no evidence of any difference);
* Shapiro-Wilk with n < 3 or zero range, skewness with n < 3 or zero variance: "not computable".

The kernels :func:`friedman_arrays` and :func:`conover_arrays` work on ``(..., b, k)`` arrays so
that Monte Carlo power analysis can run thousands of simulated studies in one call.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .errors import DataError, ParameterError

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = [
    "describe",
    "normality",
    "friedman",
    "durbin_conover",
    "friedman_arrays",
    "conover_arrays",
    "exact_friedman_pvalue",
    "tukey_hinges",
    "block_matrix",
    "FriedmanResult",
    "NormalityResult",
    "PosthocResult",
    "P_ADJUST",
]

#: Accepted ``p_adjust`` methods. ``single-step`` uses the studentized range distribution
#: with infinite df on sqrt(2)*t (PMCMRplus' default, scikit-posthocs' ``single-step``).
P_ADJUST = ("none", "holm", "bonferroni", "fdr_bh", "single-step")


# --------------------------------------------------------------------------------------------
# data shaping
# --------------------------------------------------------------------------------------------
def block_matrix(data: pd.DataFrame, *, dv: str, within: str = "condition",
                 subject: str = "participant") -> tuple[np.ndarray, list, list, list]:
    """Complete blocks as a ``(b, k)`` array.

    Returns
    -------
    values : ndarray, shape (b, k)
    subjects : list
        Block labels kept, in order of first appearance.
    conditions : list
        Condition labels, in categorical order if ``within`` is categorical, else order seen.
    dropped : list
        Subjects dropped because some condition had no (finite) value.
    """
    import pandas as pd

    for col in (dv, within, subject):
        if col not in data.columns:
            raise DataError(f"data: missing column '{col}'")
    col = data[within]
    if isinstance(col.dtype, pd.CategoricalDtype):
        conds = [c for c in col.cat.categories if (col == c).any()]
    else:
        conds = list(dict.fromkeys(col))
    subjects = list(dict.fromkeys(data[subject]))
    if data.duplicated([subject, within]).any():
        dup = data.loc[data.duplicated([subject, within], keep=False), [subject, within]]
        first = dup.iloc[0]
        raise DataError(f"data: several rows for {subject} {first[subject]!r}, {within} "
                        f"{first[within]!r}; aggregate the trials first")
    wide = data.pivot(index=subject, columns=within, values=dv)
    wide = wide.reindex(index=subjects, columns=conds)
    values = wide.to_numpy(dtype=float)
    ok = np.isfinite(values).all(axis=1)
    dropped = [s for s, keep in zip(subjects, ok, strict=True) if not keep]
    kept = [s for s, keep in zip(subjects, ok, strict=True) if keep]
    return values[ok], kept, conds, dropped


def _complete_blocks(data, dv, within, subject, test: str, min_blocks: int):
    """Complete blocks for a rank test: (values, conditions, notes); errors name the test."""
    values, _, conds, dropped = block_matrix(data, dv=dv, within=within, subject=subject)
    b, k = values.shape
    notes = []
    if dropped:
        notes.append(f"incomplete blocks dropped listwise: {', '.join(map(str, dropped))}")
    if k < 2:
        raise DataError(f"{test}: need at least 2 conditions, got {k}")
    if b < min_blocks:
        raise DataError(f"{test}: need at least {min_blocks} complete block"
                        f"{'s' if min_blocks > 1 else ''}, got {b}")
    return values, conds, notes


def _rank_rows(values: np.ndarray) -> np.ndarray:
    """Average ranks within each block, times two (exact integers even with ties)."""
    from scipy.stats import rankdata

    return np.rint(2.0 * rankdata(values, axis=-1)).astype(np.int64)


# --------------------------------------------------------------------------------------------
# descriptives and normality
# --------------------------------------------------------------------------------------------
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

    rows = []
    for cond, x in _groups(data, dv, within):
        n = x.size
        rows.append({
            "condition": cond, "n": n,
            "mean": float(x.mean()) if n else math.nan,
            "sd": float(x.std(ddof=1)) if n > 1 else math.nan,
            "median": float(np.median(x)) if n else math.nan,
            "q1": float(np.percentile(x, 25)) if n else math.nan,
            "q3": float(np.percentile(x, 75)) if n else math.nan,
            "min": float(x.min()) if n else math.nan,
            "max": float(x.max()) if n else math.nan,
        })
    return pd.DataFrame(rows, columns=["condition", "n", "mean", "sd", "median", "q1", "q3",
                                       "min", "max"])


def _groups(data, dv, within):
    import pandas as pd

    col = data[within]
    if isinstance(col.dtype, pd.CategoricalDtype):
        conds = [c for c in col.cat.categories if (col == c).any()]
    else:
        conds = list(dict.fromkeys(col))
    for c in conds:
        x = data.loc[col == c, dv].to_numpy(dtype=float)
        yield c, x[np.isfinite(x)]


def tukey_hinges(x: Sequence[float]) -> tuple[float, float]:
    """Tukey's lower and upper hinges: medians of the lower and upper halves.

    With an odd count the median belongs to both halves (Tukey 1977, the boxplot rule of
    jamovi/SPSS "Tukey's hinges").

    Examples
    --------
    >>> tukey_hinges([142, 142, 143, 177])
    (142.0, 160.0)
    """
    s = np.sort(np.asarray(x, dtype=float))
    n = s.size
    if n == 0:
        return math.nan, math.nan
    half = (n + 1) // 2
    return float(np.median(s[:half])), float(np.median(s[n - half:]))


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
    rows, notes = [], []
    for cond, x in _groups(data, dv, within):
        n = x.size
        spread = n > 0 and float(x.max() - x.min()) > 0
        W = p = g1 = se = math.nan
        if n >= 3 and spread:
            res = stats.shapiro(x)
            W, p = float(res.statistic), float(res.pvalue)
            g1 = float(stats.skew(x, bias=False))
            se = math.sqrt(6.0 * n * (n - 1) / ((n - 2) * (n + 1) * (n + 3)))
        elif n < 3:
            notes.append(f"{cond}: n = {n} < 3, Shapiro-Wilk and skewness are not computable")
        else:
            notes.append(f"{cond}: all {n} values equal ({x[0]:g}); Shapiro-Wilk and skewness "
                         f"are not computable")
        if n:
            lo, hi = tukey_hinges(x) if outlier_rule == "tukey" else (
                float(np.percentile(x, 25)), float(np.percentile(x, 75)))
            step = whisker * (hi - lo)
            out = [float(v) for v in x if v < lo - step or v > hi + step]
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


# --------------------------------------------------------------------------------------------
# Friedman
# --------------------------------------------------------------------------------------------
def friedman_arrays(values: np.ndarray) -> dict[str, np.ndarray]:
    r"""Vectorised Friedman test on ``(..., b, k)`` blocks (tie-corrected).

    .. math::
        \chi^2_F = \frac{(k-1)\sum_j (R_j - b(k+1)/2)^2}{\sum_{ij} r_{ij}^2 - bk(k+1)^2/4},
        \qquad W = \frac{\chi^2_F}{b(k-1)},\qquad
        F = \frac{(b-1)\chi^2_F}{b(k-1) - \chi^2_F}

    Returns a dict of arrays (shape ``...``): ``statistic, pvalue, kendall_w, f_statistic,
    f_pvalue, all_tied, perfect``. ``all_tied`` marks 0/0 (statistic 0, p 1); ``perfect``
    marks W = 1 (F infinite, F's p 0). No warning is emitted in either case.
    """
    from scipy import stats

    values = np.asarray(values, dtype=float)
    b, k = values.shape[-2:]
    r2 = _rank_rows(values)                      # doubled ranks, exact integers
    R2 = r2.sum(axis=-2)                          # doubled rank sums
    num = ((R2 - b * (k + 1)) ** 2).sum(axis=-1).astype(float)      # 4 * sum (R - m)^2
    den = (r2**2).sum(axis=(-2, -1)) - b * k * (k + 1) ** 2         # 4 * (A1 - C1)
    all_tied = den == 0
    chi2 = np.where(all_tied, 0.0, (k - 1) * num / np.where(all_tied, 1, den))
    p = np.where(all_tied, 1.0, stats.chi2.sf(chi2, k - 1))
    w = chi2 / (b * (k - 1))
    # perfect agreement <=> b*A1 == sum R^2 (Cauchy-Schwarz), exactly in doubled integers
    perfect = (b * (r2**2).sum(axis=(-2, -1)) - (R2**2).sum(axis=-1) == 0) & ~all_tied
    denom_f = b * (k - 1) - chi2
    f = np.where(perfect, np.inf, (b - 1) * chi2 / np.where(perfect, 1.0, denom_f))
    f_p = np.where(perfect, 0.0, stats.f.sf(np.where(perfect, 0.0, f), k - 1, (b - 1) * (k - 1)))
    if b < 2:
        f = np.full_like(chi2, np.nan)
        f_p = np.full_like(chi2, np.nan)
    return {"statistic": chi2, "pvalue": p, "kendall_w": w, "f_statistic": f,
            "f_pvalue": f_p, "all_tied": all_tied, "perfect": perfect}


def exact_friedman_pvalue(values: np.ndarray, *, max_states: int = 1_000_000,
                          n_resamples: int = 20_000, seed: int | None = 0) -> tuple[float, str]:
    """Permutation p-value of Friedman's statistic under within-block exchangeability.

    Every block's ranks are permuted independently (``k!`` equally likely arrangements per
    block, ``(k!)^b`` in all). The distribution of the rank sums is built exactly by
    convolving the blocks one at a time (an enumeration of all ``(k!)^b`` arrangements,
    grouped by their rank sums); when that would exceed ``max_states`` rows it falls back to
    ``n_resamples`` seeded Monte Carlo permutations with p = (1 + #{T* >= T}) / (1 + n).

    Returns
    -------
    pvalue : float
    method : str
        ``"exact (N arrangements)"`` (N = (k!)^b) or
        ``"monte carlo (n_resamples=..., seed=...)"``.
    """
    values = np.asarray(values, dtype=float)
    b, k = values.shape
    r2 = _rank_rows(values)
    obs = int((r2.sum(axis=0) ** 2).sum())  # chi2 is increasing in sum R^2 given the ranks
    perms = np.array(list(itertools.permutations(range(k))))
    # Each block's set of arrangements is invariant under any relabelling of the conditions,
    # so the distribution of the rank-sum vector is too: states are kept sorted (one
    # representative per orbit) and encoded as one integer in base 2bk + 1 for a fast unique.
    base = 2 * b * k + 1
    weights = base ** np.arange(k, dtype=np.int64)
    exact = k * math.log(base) < math.log(2**62)
    states = np.zeros((1, k), dtype=np.int64)
    prob = np.ones(1)
    for i in range(b if exact else 0):
        rows = np.unique(r2[i][perms], axis=0)    # distinct arrangements of this block
        # every distinct arrangement stands for the same number of the k! permutations
        if states.shape[0] * rows.shape[0] > max_states:
            exact = False
            break
        new = np.sort((states[:, None, :] + rows[None, :, :]).reshape(-1, k), axis=1)
        newp = np.repeat(prob / rows.shape[0], rows.shape[0])
        keys, first, inv = np.unique(new @ weights, return_index=True, return_inverse=True)
        states = new[first]
        prob = np.bincount(inv.ravel(), weights=newp, minlength=keys.size)
    if exact:
        stat = (states**2).sum(axis=1)
        p = float(prob[stat >= obs].sum())
        total = math.factorial(k) ** b
        count = f"{total:,}" if total < 10**12 else f"{k}!^{b}"
        return min(1.0, p), f"exact ({count} arrangements)"
    rng = np.random.default_rng(seed)
    count = 0
    chunk = max(1, min(n_resamples, 2_000_000 // max(1, b * k)))
    done = 0
    while done < n_resamples:
        m = min(chunk, n_resamples - done)
        order = np.argsort(rng.random((m, b, k)), axis=-1)
        sums = np.take_along_axis(np.broadcast_to(r2, (m, b, k)), order, axis=-1).sum(axis=1)
        count += int(((sums**2).sum(axis=1) >= obs).sum())
        done += m
    return (1 + count) / (1 + n_resamples), (f"monte carlo (n_resamples={n_resamples}, "
                                             f"seed={seed})")


@dataclass(frozen=True)
class FriedmanResult:
    """Friedman's test with Kendall's W, the Iman-Davenport F and an exact p-value."""

    statistic: float
    df: int
    pvalue: float
    kendall_w: float
    n: int
    k: int
    f_statistic: float
    f_df1: int
    f_df2: int
    f_pvalue: float
    exact_pvalue: float | None
    exact_method: str | None
    dv: str = "score"
    notes: tuple[str, ...] = field(default=())

    def to_frame(self) -> pd.DataFrame:
        """One tidy row."""
        import pandas as pd

        return pd.DataFrame([{
            "dv": self.dv, "statistic": self.statistic, "df": self.df, "pvalue": self.pvalue,
            "kendall_w": self.kendall_w, "n": self.n, "k": self.k,
            "f_statistic": self.f_statistic, "f_df1": self.f_df1, "f_df2": self.f_df2,
            "f_pvalue": self.f_pvalue, "exact_pvalue": self.exact_pvalue,
            "exact_method": self.exact_method,
        }])

    def _repr_html_(self) -> str:  # pragma: no cover
        notes = "".join(f"<li>{n}</li>" for n in self.notes)
        return self.to_frame().to_html(index=False) + (f"<ul>{notes}</ul>" if notes else "")


def friedman(data: pd.DataFrame, *, dv: str = "score", within: str = "condition",
             subject: str = "participant", exact: bool = True, seed: int | None = 0,
             n_resamples: int = 20_000) -> FriedmanResult:
    """Friedman's rank test for a complete-block (repeated-measures) design.

    Parameters
    ----------
    data : DataFrame
        Long data, one row per subject x condition.
    dv, within, subject : str
        Column names of the dependent variable, the condition and the block.
    exact : bool, default True
        Also compute the permutation p-value (:func:`exact_friedman_pvalue`): with few
        participants the chi-square approximation is poor.
    seed, n_resamples :
        Used only when the exact enumeration is too large and Monte Carlo is used instead.

    Returns
    -------
    FriedmanResult
        ``statistic`` (tie-corrected chi-square) on ``df = k - 1``, ``pvalue``, Kendall's W
        (tie-corrected, = chi2 / (n (k - 1)), pingouin's W), the Iman-Davenport F on
        ``(k - 1, (n - 1)(k - 1))`` df (PMCMRplus' ``dist="FDist"``; not pingouin's
        fractional df) and ``exact_pvalue``.

    Notes
    -----
    Incomplete blocks are dropped listwise and named in ``notes``. Ties get average ranks.
    W = 1 (every block ranks the conditions identically) makes F infinite: it is reported as
    ``inf`` with p = 0 and a note. All observations tied in every block: statistic 0, p = 1.

    References
    ----------
    Conover, W. J. (1999). Practical Nonparametric Statistics, 3rd ed., §5.8.
    Iman, R. L., Davenport, J. M. (1980). Commun. Stat. Theory Methods 9(6), 571-595.

    Examples
    --------
    >>> import assistme_study as am
    >>> s = am.score_table(am.load_trials("data/paper_trials_long.csv"), alpha=5)
    >>> r = am.friedman(s, dv="score")
    >>> round(r.statistic, 3), r.df, round(r.pvalue, 4), r.kendall_w
    (8.0, 2, 0.0183, 1.0)
    """
    values, conds, notes = _complete_blocks(data, dv, within, subject, "friedman", 1)
    b, k = values.shape
    out = friedman_arrays(values)
    chi2, p = float(out["statistic"]), float(out["pvalue"])
    if bool(out["all_tied"]):
        notes.append("every block's observations are tied: the statistic is 0/0; reported as "
                     "0 with p = 1 (no evidence of a difference)")
    if bool(out["perfect"]):
        notes.append("every participant ranks the conditions identically (Kendall's W = 1): "
                     "the Iman-Davenport F has a zero denominator and is reported as inf with "
                     "p = 0; with so few blocks only the chi-square and exact p-values "
                     "are informative")
    if b < 2:
        notes.append("one block only: the Iman-Davenport F is not computable")
    ep = method = None
    if exact:
        ep, method = exact_friedman_pvalue(values, seed=seed, n_resamples=n_resamples)
    return FriedmanResult(statistic=chi2, df=k - 1, pvalue=p,
                          kendall_w=float(out["kendall_w"]), n=b, k=k,
                          f_statistic=float(out["f_statistic"]), f_df1=k - 1,
                          f_df2=(b - 1) * (k - 1), f_pvalue=float(out["f_pvalue"]),
                          exact_pvalue=ep, exact_method=method, dv=dv, notes=tuple(notes))


# --------------------------------------------------------------------------------------------
# Durbin-Conover
# --------------------------------------------------------------------------------------------
def conover_arrays(values: np.ndarray) -> dict[str, np.ndarray]:
    r"""Vectorised Conover pairwise statistics on ``(..., b, k)`` complete blocks.

    .. math::
        t_{ij} = \frac{|R_i - R_j|}{\sqrt{2\,(b\sum\sum r^2 - \sum_j R_j^2)/((b-1)(k-1))}},
        \qquad df = (b-1)(k-1)

    Returns ``statistic`` and two-sided ``pvalue`` (shape ``(..., k(k-1)/2)``, pairs in
    ``itertools.combinations`` order), ``df`` and ``degenerate`` (zero denominator: every
    block ranks identically). Degenerate pairs whose rank sums differ get ``inf`` / p 0;
    pairs tied in every block get 0 / p 1. No warning is emitted.
    """
    from scipy import stats

    values = np.asarray(values, dtype=float)
    b, k = values.shape[-2:]
    r2 = _rank_rows(values)
    R2 = r2.sum(axis=-2).astype(float)
    den4 = (b * (r2**2).sum(axis=(-2, -1)) - (R2**2).sum(axis=-1)).astype(float)  # 16/4 x
    df = (b - 1) * (k - 1)
    i, j = np.triu_indices(k, 1)
    diff = np.abs(R2[..., i] - R2[..., j]) / 2.0                      # |R_i - R_j|
    degenerate = den4 == 0
    scale = np.sqrt(2.0 * (den4 / 4.0) / max(df, 1))                   # undoubled A1, R
    safe = np.where(degenerate, 1.0, scale)[..., None]
    t = np.where(degenerate[..., None], np.where(diff > 0, np.inf, 0.0), diff / safe)
    p = np.where(np.isinf(t), 0.0, 2.0 * stats.t.sf(np.where(np.isinf(t), 0.0, t), max(df, 1)))
    return {"statistic": t, "pvalue": p, "df": df, "degenerate": degenerate}


@dataclass(frozen=True)
class PosthocResult:
    """Pairwise comparisons as a tidy table ``a, b, statistic, df, pvalue, p_adj, p_adjust``."""

    table: pd.DataFrame
    p_adjust: str
    dv: str = "score"
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        return self.table.copy()

    def matrix(self, column: str = "p_adj") -> pd.DataFrame:
        """Square symmetric view of one column (diagonal: 1 for p-values, 0 otherwise)."""
        import pandas as pd

        labels = list(dict.fromkeys([*self.table["a"], *self.table["b"]]))
        diag = 1.0 if column in ("pvalue", "p_adj") else 0.0
        m = pd.DataFrame(diag, index=labels, columns=labels, dtype=float)
        for a, b, v in zip(self.table["a"], self.table["b"], self.table[column], strict=True):
            m.loc[a, b] = m.loc[b, a] = v
        return m

    def _repr_html_(self) -> str:  # pragma: no cover
        notes = "".join(f"<li>{n}</li>" for n in self.notes)
        return self.table.to_html(index=False) + (f"<ul>{notes}</ul>" if notes else "")


def adjust_pvalues(p: np.ndarray, method: str, *, statistic=None, k: int | None = None):
    """Adjust two-sided Conover p-values (``none, holm, bonferroni, fdr_bh, single-step``)."""
    from scipy import stats

    p = np.asarray(p, dtype=float)
    if method == "none":
        return p.copy()
    if method == "single-step":
        q = np.sqrt(2.0) * np.asarray(statistic, dtype=float)
        return np.where(np.isinf(q), 0.0,
                        stats.studentized_range.sf(np.where(np.isinf(q), 0.0, q), k, np.inf))
    from statsmodels.stats.multitest import multipletests

    return multipletests(p, method=method)[1]


def _check_p_adjust(p_adjust: str | None) -> str:
    method = "none" if p_adjust is None else str(p_adjust).lower().replace("_", "-")
    method = {"fdr-bh": "fdr_bh", "singlestep": "single-step", "bh": "fdr_bh"}.get(method,
                                                                                   method)
    if method not in P_ADJUST:
        raise ParameterError(f"p_adjust must be one of {', '.join(P_ADJUST)}, got {p_adjust!r}")
    return method


def durbin_conover(data: pd.DataFrame, *, dv: str = "score", within: str = "condition",
                   subject: str = "participant", p_adjust: str | None = "none") -> PosthocResult:
    """Durbin-Conover all-pairs comparisons after Friedman's test (complete blocks).

    The Conover (1999) t test on Friedman rank sums — what jamovi's "Durbin-Conover"
    pairwise comparisons, PMCMRplus' ``frdAllPairsConoverTest``/``durbinAllPairsTest`` and
    scikit-posthocs' ``posthoc_conover_friedman`` compute for complete blocks.

    Parameters
    ----------
    p_adjust : {'none', 'holm', 'bonferroni', 'fdr_bh', 'single-step'}, default 'none'
        'none' as jamovi. Step-wise methods via ``statsmodels.stats.multitest.multipletests``;
        'single-step' with the studentized range (infinite df) on sqrt(2)*t.

    Notes
    -----
    When every participant ranks the conditions identically the denominator is zero. The
    statistic is then reported as ``inf`` with p = 0 and the result's notes say that the
    test is degenerate: its "p < .001" reflects a zero rank variance, not the strength of
    evidence. With 4 participants and 3 conditions the exact permutation p-value of the
    omnibus test is 6/1296 = 0.0046 at best.

    Examples
    --------
    >>> import assistme_study as am
    >>> s = am.score_table(am.load_trials("data/paper_trials_long.csv"), alpha=5)
    >>> am.durbin_conover(s, dv="score").table[["a", "b", "statistic", "pvalue"]].to_numpy()
    array([['NA', 'RB', inf, 0.0],
           ['NA', 'ASC', inf, 0.0],
           ['RB', 'ASC', inf, 0.0]], dtype=object)
    """
    import pandas as pd

    method = _check_p_adjust(p_adjust)
    values, conds, notes = _complete_blocks(data, dv, within, subject, "durbin_conover", 2)
    b, k = values.shape
    out = conover_arrays(values)
    t, p = out["statistic"], out["pvalue"]
    if bool(out["degenerate"]):
        notes.append(
            "degenerate: every participant ranks the conditions identically, so the rank "
            "variance in the denominator is zero; the statistic is reported as inf and "
            "p = 0 (pairs tied in every block: 0 and p = 1). Such a 'p < .001' follows from "
            "the zero variance, not from the amount of data")
    p_adj = adjust_pvalues(p, method, statistic=t, k=k)
    i, j = np.triu_indices(k, 1)
    table = pd.DataFrame({
        "a": [conds[x] for x in i], "b": [conds[y] for y in j],
        "statistic": t.astype(float), "df": int(out["df"]), "pvalue": p.astype(float),
        "p_adj": np.asarray(p_adj, dtype=float), "p_adjust": method,
    })
    return PosthocResult(table=table, p_adjust=method, dv=dv, notes=tuple(notes))
