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
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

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
    "POSTHOC",
    "TIE_RTOL",
    "resolve_ties",
    "check_seed",
    "kendall_w_interval",
    "kendall_w_upper_bound",
    "hodges_lehmann",
    "signed_rank_null",
    "sign_flip_pvalue",
    "paired_effects",
    "paired_posthoc",
    "parametric_alternative",
    "parametric_checks",
    "EffectsResult",
    "ParametricResult",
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

    _check_frame(data, "block_matrix")
    for col, role in ((dv, "dv"), (within, "within"), (subject, "subject")):
        _check_str(col, role)
    for col in (dv, within, subject):
        if col not in data.columns:
            raise DataError(f"data: missing column '{col}'")
    col = data[within]
    if isinstance(col.dtype, pd.CategoricalDtype):
        conds = [c for c in col.cat.categories if (col == c).any()]
    else:
        conds = list(pd.unique(col))
    subjects = data[subject].drop_duplicates().tolist()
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
    _check_frame(data, test)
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


#: Relative tolerance at which two values of a block count as tied (see :func:`resolve_ties`).
TIE_RTOL = 1e-9


def resolve_ties(values, *, rtol: float = TIE_RTOL, atol: float = 0.0) -> np.ndarray:
    r"""Values with near-ties snapped together, block by block (along the last axis).

    Scores with a fractional alpha (``100.1 + 0.1 * 1 = 100.19999999999999`` beside
    ``100.2``) and values computed in floating point elsewhere carry rounding noise (log
    durations do not: the reader subtracts the timestamps' decimal text exactly). Ranked as
    they are, such values break what is a tie in the data and change chi-square, W, the exact p and
    the Conover p. Every rank test of this module (and the batched kernels
    :func:`friedman_arrays`, :func:`conover_arrays`) therefore ranks ``resolve_ties(values)``.

    Two neighbouring values of a block (in sorted order) are tied when

    .. math:: |x_{(i+1)} - x_{(i)}| \le \max(\mathrm{rtol}\cdot\max(|x_{(i)}|, |x_{(i+1)}|),
              \mathrm{atol})

    and a run of such neighbours forms one tie group; each member is replaced by the group's
    smallest value. The default ``rtol = 1e-9`` (:data:`TIE_RTOL`) is far above the float
    noise of sums and differences of a few terms (a few 1e-16 relative) and far below any
    resolution a measurement has (1e-9 s per 1000 s). Values are compared after dividing by
    the block's largest magnitude, so values near the float range do not overflow.

    Parameters
    ----------
    values : array_like, shape (..., k)
    rtol, atol : float
        Relative and absolute tolerance.

    Returns
    -------
    ndarray of float, the same shape.

    Examples
    --------
    >>> resolve_ties([125.0, 124.99999999999999, 130.0]).tolist()
    [124.99999999999999, 124.99999999999999, 130.0]
    """
    x = np.asarray(values, dtype=float)
    if x.ndim == 0 or x.shape[-1] < 2 or x.size == 0:
        return x.copy()
    order = np.argsort(x, axis=-1, kind="stable")
    srt = np.take_along_axis(x, order, axis=-1)
    with np.errstate(invalid="ignore"):
        scale = np.max(np.abs(np.where(np.isfinite(srt), srt, 0.0)), axis=-1, keepdims=True)
    scale = np.where(scale > 0, np.ldexp(1.0, np.frexp(scale)[1] - 1), 1.0)  # power of two
    u = srt / scale                                   # in [-2, 2]: no overflow below
    with np.errstate(invalid="ignore"):
        gap = np.diff(u, axis=-1)
        mag = np.maximum(np.abs(u[..., 1:]), np.abs(u[..., :-1]))
        tied = gap <= np.maximum(rtol * mag, atol / scale)
    tied &= np.isfinite(gap)
    k = x.shape[-1]
    idx = np.broadcast_to(np.arange(k), x.shape)
    start = np.concatenate([np.ones(x.shape[:-1] + (1,), bool), ~tied], axis=-1)
    first = np.maximum.accumulate(np.where(start, idx, 0), axis=-1)
    rep = np.take_along_axis(srt, first, axis=-1)
    out = np.empty_like(x)
    np.put_along_axis(out, order, rep, axis=-1)
    return out


def _rank_rows(values: np.ndarray) -> np.ndarray:
    """Average ranks of :func:`resolve_ties` ``(values)`` within each block, times two
    (exact integers even with ties). Batched callers rank through this function so that they
    inherit the tie resolution."""
    from scipy.stats import rankdata

    return np.rint(2.0 * rankdata(resolve_ties(values), axis=-1)).astype(np.int64)


def check_seed(seed) -> int | None:
    """Validate a seed once, for the exact and the Monte Carlo paths alike.

    ``None`` (fresh entropy) or an integer >= 0; anything else is a :class:`ParameterError`
    naming ``seed``.
    """
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ParameterError(f"seed must be a non-negative integer or None, got {seed!r}")
    if seed < 0:
        raise ParameterError(f"seed must be a non-negative integer or None, got {seed!r}")
    return int(seed)


def _check_frame(data, func: str):
    """The public functions take a long pandas DataFrame; say so when given anything else."""
    import pandas as pd

    if not isinstance(data, pd.DataFrame):
        raise ParameterError(f"{func}: data must be a long pandas DataFrame (one row per "
                             f"subject x condition), got {type(data).__name__}")
    return data


def _check_str(value, name: str) -> str:
    if not isinstance(value, str):
        raise ParameterError(f"{name} must be a column name (str), got {value!r}")
    return value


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


def _pow2(maxabs: float) -> float:
    """A power of two near ``maxabs`` (1 for 0 or non-finite): dividing by it is exact, so
    scaled statistics round exactly as unscaled ones, without overflow near 1e308."""
    if not (maxabs > 0 and math.isfinite(maxabs)):
        return 1.0
    return math.ldexp(1.0, math.frexp(maxabs)[1] - 1)     # maxabs / s in [1, 2)


def _unit(x: np.ndarray) -> tuple[np.ndarray, float]:
    """``(x / s, s)`` with ``s`` the power of two at or below max|x| (see :func:`_pow2`)."""
    sc = _pow2(float(np.max(np.abs(x)))) if x.size else 1.0
    return x / sc, sc


#: Largest n for which scipy's Shapiro-Wilk p-value approximation (Royston 1995) is validated.
SHAPIRO_MAX_N = 5000


def _groups(data, dv, within):
    import pandas as pd

    col = data[within]
    if isinstance(col.dtype, pd.CategoricalDtype):
        conds = [c for c in col.cat.categories if (col == c).any()]
    else:
        conds = list(pd.unique(col))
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


def _exact_plan(b: int, k: int, max_states: int) -> tuple[bool, str]:
    """Decide exact enumeration vs Monte Carlo from the enumeration's size, before building
    anything. Returns (exact, reason)."""
    if k > 9:
        return False, f"{k}! = {math.factorial(k):,} arrangements per block"
    fk = math.factorial(k)
    base = 2 * b * k + 1
    if k * math.log(base) >= math.log(2**62):
        return False, "rank-sum states do not fit the 64-bit encoding"
    work = 0
    for i in range(1, b + 1):
        # distinct sorted rank-sum vectors after i blocks: at most (k!)^i, and at most the
        # multisets of k - 1 doubled rank sums from 2i(k - 1) + 1 values (the last follows)
        states = min(fk ** min(i, 40), math.comb(2 * i * (k - 1) + k - 1, k - 1))
        work += states * fk
        if work > max_states * 8 or states * fk > max_states:
            return False, (f"the enumeration would exceed {max_states:,} rank-sum states "
                           f"(n = {b}, k = {k})")
    return True, f"{fk}!^{b} arrangements enumerated by rank-sum convolution"


def _mc_budget_ok(b: int, k: int, n_resamples: int) -> bool:
    return k <= 6 or n_resamples * b * k <= 400_000_000


def exact_friedman_pvalue(values: np.ndarray, *, max_states: int = 1_000_000,
                          n_resamples: int = 20_000, seed: int | None = 0,
                          ) -> tuple[float | None, str]:
    """Permutation p-value of Friedman's statistic under within-block exchangeability.

    Every block's ranks are permuted independently (``k!`` equally likely arrangements per
    block, ``(k!)^b`` in all). Whether the exact distribution is feasible is decided from the
    size of the enumeration *before* anything is built (:func:`_exact_plan`): the number of
    distinct rank-sum states after each block is bounded by ``(k!)^i`` and by the number of
    sorted rank-sum vectors. When exact, the distribution of the rank sums is built by
    convolving the blocks one at a time with integer multiplicities (so a p-value of 1 is
    exactly 1). Otherwise ``n_resamples`` seeded Monte Carlo permutations give
    p = (1 + #{T* >= T}) / (1 + n): for k <= 6 the arrangement counts of blocks sharing a
    tie pattern are drawn as one multinomial (the same distribution as permuting each block,
    at a cost independent of n); for larger k blocks are permuted one by one, and when that
    would cost more than 4e8 draws no permutation p-value is computed (``None``).

    Ties are decided by :func:`resolve_ties`.

    Returns
    -------
    pvalue : float or None
    method : str
        ``"exact (N arrangements)"`` or ``"monte carlo (n_resamples=..., seed=...)"`` or
        ``"not computed (...)"``, with the reason.
    """
    seed = check_seed(seed)
    values = np.asarray(values, dtype=float)
    if values.ndim != 2:
        raise ParameterError(f"values must be a (blocks x conditions) array, got shape "
                             f"{values.shape}")
    b, k = values.shape
    r2 = _rank_rows(values)
    obs = int((r2.sum(axis=0) ** 2).sum())  # chi2 is increasing in sum R^2 given the ranks
    exact, reason = _exact_plan(b, k, max_states)
    if exact:
        fk = math.factorial(k)
        perms = np.array(list(itertools.permutations(range(k))))
        # Each block's set of arrangements is invariant under any relabelling of the
        # conditions, so the distribution of the rank-sum vector is too: states are kept
        # sorted (one representative per orbit) and encoded as one integer for a fast unique.
        base = 2 * b * k + 1
        weights = base ** np.arange(k, dtype=np.int64)
        states = np.zeros((1, k), dtype=np.int64)
        count = np.ones(1)                  # multiplicities: integers, exact below 2**53
        for i in range(b):
            rows = np.unique(r2[i][perms], axis=0)    # distinct arrangements of this block
            mult = fk // rows.shape[0]                # permutations per distinct arrangement
            new = np.sort((states[:, None, :] + rows[None, :, :]).reshape(-1, k), axis=1)
            newc = np.repeat(count * mult, rows.shape[0])
            keys, first, inv = np.unique(new @ weights, return_index=True,
                                         return_inverse=True)
            states = new[first]
            count = np.bincount(inv.ravel(), weights=newc, minlength=keys.size)
        stat = (states**2).sum(axis=1)
        ge = stat >= obs
        total = float(fk) ** b
        p = 1.0 if ge.all() else min(1.0, float(count[ge].sum()) / total)
        n_arr = fk ** b
        label = f"{n_arr:,}" if n_arr < 10**12 else f"{k}!^{b}"
        return p, f"exact ({label} arrangements)"
    if not _mc_budget_ok(b, k, n_resamples):
        return None, (f"not computed ({reason}; Monte Carlo would need "
                      f"{n_resamples * b * k:.2g} draws)")
    rng = np.random.default_rng(seed)
    hits = 0
    if k <= 6:
        perms = np.array(list(itertools.permutations(range(k))))
        fk = perms.shape[0]
        patterns, counts = np.unique(np.sort(r2, axis=1), axis=0, return_counts=True)
        chunk = max(1, min(n_resamples, 5_000_000 // fk))
        done = 0
        while done < n_resamples:
            m = min(chunk, n_resamples - done)
            sums = np.zeros((m, k), dtype=np.int64)
            for pat, n_g in zip(patterns, counts, strict=True):
                arr = pat[perms]                                  # (k!, k)
                draws = rng.multinomial(int(n_g), np.full(fk, 1.0 / fk), size=m)
                sums += draws @ arr
            hits += int(((sums**2).sum(axis=1) >= obs).sum())
            done += m
    else:
        chunk = max(1, min(n_resamples, 2_000_000 // max(1, b * k)))
        done = 0
        while done < n_resamples:
            m = min(chunk, n_resamples - done)
            order = np.argsort(rng.random((m, b, k)), axis=-1)
            sums = np.take_along_axis(np.broadcast_to(r2, (m, b, k)), order,
                                      axis=-1).sum(axis=1)
            hits += int(((sums**2).sum(axis=1) >= obs).sum())
            done += m
    return (1 + hits) / (1 + n_resamples), (f"monte carlo (n_resamples={n_resamples}, "
                                            f"seed={seed}; {reason})")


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
    kendall_w_ci_low: float = math.nan
    kendall_w_ci_high: float = math.nan
    kendall_w_ci_level: float = math.nan
    kendall_w_ci_method: str | None = None

    def to_frame(self) -> pd.DataFrame:
        """One tidy row."""
        import pandas as pd

        return pd.DataFrame([{
            "dv": self.dv, "statistic": self.statistic, "df": self.df, "pvalue": self.pvalue,
            "kendall_w": self.kendall_w, "n": self.n, "k": self.k,
            "f_statistic": self.f_statistic, "f_df1": self.f_df1, "f_df2": self.f_df2,
            "f_pvalue": self.f_pvalue, "exact_pvalue": self.exact_pvalue,
            "exact_method": self.exact_method, "kendall_w_ci_low": self.kendall_w_ci_low,
            "kendall_w_ci_high": self.kendall_w_ci_high,
            "kendall_w_ci_level": self.kendall_w_ci_level,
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
    seed = check_seed(seed)
    _check_positive_int(n_resamples, "n_resamples")
    values, conds, notes = _complete_blocks(data, dv, within, subject, "friedman", 1)
    b, k = values.shape
    out = friedman_arrays(values)
    chi2, p = float(out["statistic"]), float(out["pvalue"])
    all_tied, perfect = bool(out["all_tied"]), bool(out["perfect"])
    if all_tied:
        notes.append("every block's observations are tied: the statistic is 0/0 and is "
                     "reported as chi2 = 0, p = 1, W = 0 (no evidence of a difference)")
    elif b < 2:
        notes.append("one block only: the Iman-Davenport F has (n - 1)(k - 1) = 0 denominator "
                     "df and is null (not computable); every arrangement of a single block is "
                     "equally extreme, so the exact p-value is 1")
    elif perfect:
        notes.append(f"every participant ranks the conditions identically (Kendall's W = 1): "
                     f"the Iman-Davenport F has a zero denominator and is reported as inf "
                     f"with p = 0; with n = {b} blocks that reflects the zero rank variance, "
                     f"not strong evidence: the exact p-value is the informative one")
    ep = method = None
    if exact:
        ep, method = exact_friedman_pvalue(values, seed=seed, n_resamples=n_resamples)
        if method.startswith("monte carlo"):
            notes.append(f"exact p-value by Monte Carlo ({n_resamples} seeded permutations, "
                         f"seed {seed}): {method.split('; ', 1)[-1].rstrip(')')}")
        elif method.startswith("not computed"):
            notes.append(f"no permutation p-value: {method[len('not computed ('):-1]}; the "
                         f"chi-square approximation is used (n = {b} blocks)")
    lo, hi, level, wmethod, wnote = kendall_w_interval(values, seed=seed)
    if wnote:
        notes.append(wnote)
    return FriedmanResult(statistic=chi2, df=k - 1, pvalue=p,
                          kendall_w=float(out["kendall_w"]), n=b, k=k,
                          f_statistic=float(out["f_statistic"]), f_df1=k - 1,
                          f_df2=(b - 1) * (k - 1), f_pvalue=float(out["f_pvalue"]),
                          exact_pvalue=ep, exact_method=method, dv=dv, notes=tuple(notes),
                          kendall_w_ci_low=lo, kendall_w_ci_high=hi, kendall_w_ci_level=level,
                          kendall_w_ci_method=wmethod)


def _check_positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ParameterError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _ncx2_lambda(x: float, df: int, q: float) -> float:
    """The noncentrality ``lam >= 0`` with ``P(X > x) = q`` for X ~ chi2'(df, lam)
    (0 where even ``lam = 0`` gives ``P(X > x) >= q``); ``P(X > x)`` increases with lam."""
    from scipy import optimize, stats

    x = max(float(x), 0.0)

    def f(lam: float) -> float:
        sf = stats.chi2.sf(x, df) if lam <= 0 else stats.ncx2.sf(x, df, lam)
        return float(sf) - q

    if f(0.0) >= 0:
        return 0.0
    hi = max(1.0, 2.0 * x)
    while f(hi) < 0:
        hi *= 2.0
    return float(optimize.brentq(f, 0.0, hi, xtol=1e-10, rtol=1e-12))


def _w_interval_from_statistic(chi2: float, b: int, k: int, step: float,
                               level: float) -> tuple[float, float]:
    """Test-inversion interval of the population W from Friedman's chi-square (see
    :func:`kendall_w_interval`)."""
    a = (1.0 - level) / 2.0
    lo = _ncx2_lambda(chi2 - step / 2.0, k - 1, a)
    hi = _ncx2_lambda(chi2 + step / 2.0, k - 1, 1.0 - a)
    s = (b - 1) * (k - 1)
    return min(lo / s, 1.0), min(hi / s, 1.0)


def kendall_w_interval(values: np.ndarray, *, level: float = 0.95, seed: int | None = 0,
                       ) -> tuple[float, float, float, str | None, str]:
    r"""Confidence interval of the population Kendall's W by test inversion.

    The population W is the limit of the sample W as the number of blocks grows:
    :math:`W = 12\sum_j(\mu_j - (k+1)/2)^2/(k(k^2-1))` with :math:`\mu_j` the expected
    within-block rank of condition j (W = 0: every condition has the same mean rank).
    Friedman's statistic has mean :math:`(k-1) + (b-1)(k-1)W` (exactly, for continuous
    data), so it is referred to a noncentral chi-square on k - 1 df with noncentrality
    :math:`\lambda = (b-1)(k-1)W`. The interval is the set of W whose noncentral
    distribution does not put the observed statistic in either tail beyond
    :math:`(1 - \text{level})/2`, with a continuity correction of half a lattice step of
    the statistic (:math:`\pm 4(k-1)/D`, D the doubled-rank denominator of
    :func:`friedman_arrays`; 12/(bk(k+1)) without ties); it contains 0 whenever the
    chi-square p-value is at least (1 - level)/2, and is capped at 1.

    Its coverage was checked by simulation (``tests/test_stats.py``): at least the nominal
    95 % at b = 6, 10 and 20 blocks, k = 3 and 4, for W = 0 (exchangeable conditions and a
    mixture of opposite orderings) up to W = 0.85; it is conservative for large W, where
    the ranks vary less than the noncentral approximation assumes. The percentile bootstrap
    it replaces cannot contain 0 and covered 0.003-0.94.

    The approximation knows nothing of W's ceiling: it can give an upper limit of 1 where the
    data exclude W = 1 (some block ranks the conditions differently from another). The
    upper limit is then capped by :func:`kendall_w_upper_bound` (a bound valid for every
    population at level :data:`W_CAP_LEVEL`, costing at most that much coverage), and a note
    says so; whenever some block disagrees with the most common ranking, the upper limit is
    below 1.

    Returns ``(low, high, level, method, note)``; NaN with fewer than 2 blocks. ``seed`` is
    accepted for compatibility and unused (the interval is deterministic).
    """
    check_seed(seed)
    values = np.asarray(values, dtype=float)
    b, k = values.shape
    if b < 2:
        return math.nan, math.nan, math.nan, None, ""
    r2 = _rank_rows(values)
    R2 = r2.sum(axis=0)
    num = float(((R2 - b * (k + 1)) ** 2).sum())
    den = float((r2.astype(float) ** 2).sum() - b * k * (k + 1) ** 2)
    method = ("test inversion of the noncentral chi-square approximation of Friedman's "
              "statistic (continuity-corrected)")
    if den <= 0:      # every block tied: no information on W
        return 0.0, 1.0, level, method, ("Kendall's W interval is [0, 1]: every block is "
                                          "tied, so the data say nothing about W")
    chi2 = (k - 1) * num / den
    step = 8.0 * (k - 1) / den
    lo, hi = _w_interval_from_statistic(chi2, b, k, step, level)
    cap, d = kendall_w_upper_bound(values)
    note = ""
    if cap < hi:
        note = (f"Kendall's W interval: upper limit {hi:.4g} of the test inversion capped at "
                f"{cap:.4g}: {d} of {b} blocks rank the conditions differently from the most "
                f"common ranking, which excludes W = 1 (every block ranking alike); a "
                f"population W leaves at most a share k(k^2 - 1)/3 x (1 - W) of its blocks off "
                f"its most common ranking, and above {cap:.4g} so many would have probability "
                f"below {W_CAP_LEVEL:g}")
        hi = cap
        lo = min(lo, hi)
    return lo, hi, level, method, note


#: Level of the bound that caps Kendall's W interval below 1 (:func:`kendall_w_upper_bound`):
#: it costs the interval at most this much coverage.
W_CAP_LEVEL = 0.001


def kendall_w_upper_bound(values: np.ndarray, *, level: float = W_CAP_LEVEL,
                          ) -> tuple[float, int]:
    r"""The largest population W consistent, at ``level``, with the blocks that disagree
    with the most common ranking; ``(bound, d)`` with d the number of such blocks.

    Let q be the probability that a block's (mid-)rank vector differs from the population's
    most probable one. Two different mid-rank vectors are at squared distance at least 1/2
    (their entries are multiples of 1/2 with equal sums), so the rank vectors' variance about
    their mean :math:`\mu` is :math:`E|r - \mu|^2 = E|r - r'|^2/2 \ge P(r \ne r')/4 \ge q/4`,
    while :math:`E|r - m|^2 \le S = k(k^2 - 1)/12`. Hence for the population W (untied,
    :math:`|\mu - m|^2/S`, or tie-corrected, :math:`|\mu - m|^2/E|r - m|^2`)

    .. math:: 1 - W \ge \frac{q}{4S} = \frac{3q}{k(k^2 - 1)}.

    (:math:`P(r \ne r') = 1 - \sum_v p_v^2 \ge 1 - \max_v p_v = q`, r and r' independent
    blocks). The d observed blocks off the sample's most common ranking are at most as many
    as those off the population's most probable one, a Binomial(b, q) count, so
    :math:`P(D \ge d) \le P(\mathrm{Bin}(b, q) \ge d)`: a population W above the bound
    :math:`1 - 3q^*/(k(k^2-1))`, with :math:`q^*` the one-sided Clopper-Pearson lower limit
    of q (:math:`P(\mathrm{Bin}(b, q^*) \ge d) = \text{level}`), makes d or more disagreeing
    blocks less probable than ``level``. With d = 0 (every block ranks the conditions
    identically) the bound is 1; with d >= 1 it is below 1, and never below the sample W
    (the same inequality holds for the blocks in hand, with q = d/b > q*).
    """
    from scipy import stats

    values = np.asarray(values, dtype=float)
    b, k = values.shape
    if b < 1 or k < 2:
        return 1.0, 0
    r2 = _rank_rows(values)
    counts = np.unique(r2, axis=0, return_counts=True)[1]
    d = int(b - counts.max())
    if d == 0:
        return 1.0, 0
    q = float(stats.beta.ppf(level, d, b - d + 1))
    return 1.0 - 3.0 * q / (k * (k * k - 1)), d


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


def _conover_degenerate_notes(t: np.ndarray) -> list[str]:
    """Notes for a zero Conover denominator, from the case that occurred."""
    t = np.asarray(t, dtype=float)
    if not np.isinf(t).any():
        return ["every block's observations are tied: the rank variance is zero and every "
                "pairwise statistic is reported as 0 with p = 1 (no evidence of a difference)"]
    tied = "; pairs tied in every block: 0 and p = 1" if (t == 0).any() else ""
    return ["degenerate: every participant ranks the conditions identically, so the rank "
            "variance in the denominator is zero; the statistic is reported as inf and p = 0"
            f"{tied}. Such a 'p < .001' follows from the zero variance, not from the amount "
            "of data"]


@dataclass(frozen=True)
class PosthocResult:
    """Pairwise comparisons as a tidy table ``a, b, statistic, df, pvalue, p_adj, p_adjust``."""

    table: pd.DataFrame
    p_adjust: str
    dv: str = "score"
    notes: tuple[str, ...] = ()
    method: str = "conover"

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
    """Adjust two-sided Conover p-values (``none, holm, bonferroni, fdr_bh, single-step``).

    All of ``p`` is one family (a scalar is a family of one; the result has ``p``'s shape).
    The closed forms of :func:`~assistme_study.batch.adjust_batch` (Holm's step-down
    maximum, Benjamini-Hochberg's step-up minimum, both capped at 1) give the same floats as
    ``statsmodels``' ``multipletests`` (tested bit for bit) without its ``gc.collect()`` on
    every Holm call (~85 ms each).
    """
    from .batch import adjust_batch

    p = np.asarray(p, dtype=float)
    stat = None if statistic is None else np.asarray(statistic, dtype=float).reshape(-1)
    return adjust_batch(p.reshape(-1), method, statistic=stat, k=k).reshape(p.shape)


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
        'none' as jamovi. Step-wise methods as ``statsmodels.stats.multitest.multipletests``;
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
        notes.extend(_conover_degenerate_notes(t))
    p_adj = adjust_pvalues(p, method, statistic=t, k=k)
    i, j = np.triu_indices(k, 1)
    table = pd.DataFrame({
        "a": [conds[x] for x in i], "b": [conds[y] for y in j],
        "statistic": t.astype(float), "df": int(out["df"]), "pvalue": p.astype(float),
        "p_adj": np.asarray(p_adj, dtype=float), "p_adjust": method,
    })
    return PosthocResult(table=table, p_adjust=method, dv=dv, notes=tuple(notes))


# --------------------------------------------------------------------------------------------
# paired comparisons: effect sizes, exact signed-rank and sign-flip tests, parametric
# --------------------------------------------------------------------------------------------
#: Pairwise tests offered after Friedman's test.
POSTHOC = ("conover", "wilcoxon-exact", "sign-flip")

#: Largest n for which the sign-flip test enumerates all 2^n flips.
SIGN_FLIP_EXACT_MAX_N = 20

#: Work limit (n x sum of doubled ranks) of the exact signed-rank distribution.
_SIGNED_RANK_WORK = 100_000_000


def _pairs(values: np.ndarray, conds: list):
    """(a, b, x, y, scale) per pair, in ``itertools.combinations`` order; x, y tie-resolved
    within each block and divided by the pair's largest magnitude (no overflow)."""
    res = resolve_ties(values)
    for i, j in zip(*np.triu_indices(len(conds), 1), strict=True):
        x, y = res[:, i], res[:, j]
        sc = _pow2(float(max(np.max(np.abs(x)), np.max(np.abs(y)))))
        yield conds[i], conds[j], x / sc, y / sc, sc


def _diffs(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Paired differences with near-ties among them resolved (|d| and d).

    ``x`` and ``y`` are tie-resolved within their blocks, so a difference is 0 or exceeds
    ``TIE_RTOL`` times its own values' magnitude ``max(|x_i|, |y_i|)``. Two neighbouring
    |d| (in sorted order) are tied when their gap is at most ``TIE_RTOL`` times the largest
    of their magnitudes and of the values each non-zero one was computed from (the
    resolution of a difference of values near 1e6 is 1e-3, that of values near 1e-7 is
    1e-16); a run of such neighbours takes its smallest |d|. An exact zero carries no such
    scale, so a non-zero difference is never tied with it.
    """
    d = np.where(x == y, 0.0, x - y)
    mag = np.abs(d)
    if mag.size < 2:
        return d
    scale = np.where(mag > 0, np.maximum(np.abs(x), np.abs(y)), 0.0)
    order = np.argsort(mag, kind="stable")
    m, s = mag[order], np.maximum(scale[order], mag[order])
    tied = np.diff(m) <= TIE_RTOL * np.maximum(s[1:], s[:-1])
    start = np.concatenate([[True], ~tied])
    first = np.maximum.accumulate(np.where(start, np.arange(m.size), 0))
    out = np.empty_like(m)
    out[order] = m[first]
    return np.sign(d) * out


def signed_rank_null(ranks) -> np.ndarray:
    """Exact null distribution of the signed-rank sum for given integer ``ranks``.

    Each rank enters the sum with probability 1/2 independently (the conditional
    permutation distribution of Wilcoxon's T+, exact with ties when the ranks are the doubled
    mid-ranks). Returns ``P(T = t)`` for ``t = 0 .. sum(ranks)``.
    """
    r = np.asarray(ranks, dtype=np.int64)
    dist = np.zeros(int(r.sum()) + 1)
    dist[0] = 1.0
    top = 0
    for v in r:
        v = int(v)
        shifted = dist[:top + 1].copy()
        dist[v:v + top + 1] += shifted
        dist[:top + v + 1] *= 0.5
        top += v
    return dist


def sign_flip_pvalue(d, *, n_resamples: int | None = None, rng=None) -> float:
    """Two-sided p-value of the paired sign-flip permutation test of the mean difference.

    ``n_resamples=None``: exact, from all 2^m sign patterns of the m non-zero differences
    (zeros do not change under a flip), built by doubling the list of sums one difference at
    a time. Otherwise ``n_resamples`` random sign patterns from ``rng``, with
    p = (1 + hits)/(1 + n) per tail. p = min(1, 2 min(P(S <= s), P(S >= s))), comparisons
    with a relative tolerance of 1e-12 of sum|d| (as scipy's ``permutation_test`` does).
    """
    d = np.asarray(d, dtype=float)
    d = d[d != 0]
    if d.size == 0:
        return 1.0
    d = d / _pow2(float(np.max(np.abs(d))))
    obs = float(d.sum())
    tol = 1e-12 * float(np.abs(d).sum())
    if n_resamples is None:
        sums = np.zeros(1)
        for v in d:
            sums = np.concatenate([sums + v, sums - v])
        le = float(np.count_nonzero(sums <= obs + tol)) / sums.size
        ge = float(np.count_nonzero(sums >= obs - tol)) / sums.size
    else:
        rng = np.random.default_rng(rng)
        le_hits = ge_hits = 0
        step = max(1, 4_000_000 // d.size)
        for s0 in range(0, n_resamples, step):
            m = min(step, n_resamples - s0)
            sums = np.where(rng.random((m, d.size)) < 0.5, -1.0, 1.0) @ d
            le_hits += int(np.count_nonzero(sums <= obs + tol))
            ge_hits += int(np.count_nonzero(sums >= obs - tol))
        le = (1 + le_hits) / (1 + n_resamples)
        ge = (1 + ge_hits) / (1 + n_resamples)
    return float(min(1.0, 2.0 * min(le, ge)))


def _signed_rank_z(d: np.ndarray) -> float:
    """Standardised T+ of the non-zero differences: (T+ - E T+) / sd with the tie-corrected
    variance sum(r^2)/4 (no continuity correction); 0 when every difference is zero."""
    from scipy.stats import rankdata

    dn = d[d != 0]
    if dn.size == 0:
        return 0.0
    r = rankdata(np.abs(dn))
    return float((r[dn > 0].sum() - r.sum() / 2.0) / math.sqrt(float((r**2).sum()) / 4.0))


def _wilcoxon(d: np.ndarray) -> tuple[float, float, int, str]:
    """Two-sided Wilcoxon signed-rank test on resolved differences (zeros dropped, as
    scipy's ``zero_method='wilcox'``). Returns (T+, p, n non-zero, method)."""
    from scipy.stats import norm, rankdata

    dn = d[d != 0]
    n = dn.size
    if n == 0:
        return 0.0, 1.0, 0, "exact"
    r2 = np.rint(2.0 * rankdata(np.abs(dn))).astype(np.int64)
    t2 = int(r2[dn > 0].sum())
    if n * int(r2.sum()) <= _SIGNED_RANK_WORK:
        dist = signed_rank_null(r2)
        le, ge = float(dist[:t2 + 1].sum()), float(dist[t2:].sum())
        p = 1.0 if min(le, ge) >= 0.5 else min(1.0, 2.0 * min(le, ge))
        return t2 / 2.0, p, n, "exact"
    mean = r2.sum() / 2.0
    sd = math.sqrt(float((r2.astype(float) ** 2).sum()) / 4.0)
    z = (t2 - mean) / sd
    return t2 / 2.0, float(min(1.0, 2.0 * norm.sf(abs(z)))), n, "normal approximation"


def _walsh_order_stats(u: np.ndarray, ks: Sequence[int]) -> list[float]:
    """Order statistics ``w_(k)`` (1-based) of the Walsh averages (u_i + u_j)/2, i <= j.

    All averages are formed when n <= 1500, or when the distinct values are few (each
    average of distinct values weighted by its multiplicity); otherwise each order statistic
    is found by bisection on the value, counting the averages below it in O(n log n).
    """
    u = np.sort(u)
    n = u.size
    ks = np.asarray(ks, dtype=np.int64)
    if n <= 1500:
        i, j = np.triu_indices(n)
        w = np.sort(u[i] / 2 + u[j] / 2)
        return [float(w[k - 1]) for k in ks]
    vals, cnt = np.unique(u, return_counts=True)
    if vals.size <= 2000:
        i, j = np.triu_indices(vals.size)
        w = vals[i] / 2 + vals[j] / 2
        c = cnt.astype(np.int64)
        mult = np.where(i == j, c[i] * (c[i] + 1) // 2, c[i] * c[j])
        order = np.argsort(w, kind="stable")
        w, cum = w[order], np.cumsum(mult[order])
        return [float(w[np.searchsorted(cum, k)]) for k in ks]
    idx = np.arange(n)
    lo = np.full(ks.size, float(u[0]) - 1e-300)
    hi = np.full(ks.size, float(u[-1]))
    for _ in range(80):             # bisection on the value, all order statistics at once
        mid = lo / 2 + hi / 2
        pos = np.searchsorted(u, 2 * mid[:, None] - u[None, ::-1], side="right")[:, ::-1]
        count = np.maximum(pos - idx, 0).sum(axis=1)
        up = count >= ks
        hi = np.where(up, mid, hi)
        lo = np.where(up, lo, mid)
    out = []
    for h in hi:                    # the largest Walsh average <= hi
        pos = np.searchsorted(u, 2 * h - u, side="right") - 1
        ok = pos >= idx
        out.append(float(np.max(u[ok] / 2 + u[pos[ok]] / 2)))
    return out


#: Largest n for which the Hodges-Lehmann interval with ties or zeros uses the exact
#: conditional signed-rank distribution (above: the normal approximation).
HL_EXACT_TIES_MAX_N = 50


def _walsh_positive_null(d: np.ndarray) -> np.ndarray:
    """Exact conditional null distribution of ``G = #{Walsh averages > 0}`` given |d|.

    Under sign exchangeability (the signed-rank test's null) each difference is positive or
    negative with probability 1/2, independently. For a group of ``g`` equal |d| with ``j``
    positive members and ``m`` differences of smaller |d| below it, the Walsh averages with
    the group's larger |d| that are positive number ``j (j + 1) / 2 + j m`` (pairs within
    the group of opposite signs average to exactly 0). ``G`` is the sum of these independent
    contributions, so its distribution is the convolution of the groups' (binomial ``j``)
    distributions. Zeros count as the smallest |d|, tied with each other: the configuration
    just beside a shift of 0 (a zero is a zero only at that one shift). Returns ``P(G = s)``
    for ``s = 0 .. n(n+1)/2``; without ties or zeros ``G = T+``.
    """
    a = np.abs(np.asarray(d, dtype=float))
    n = a.size
    M = n * (n + 1) // 2
    dist = np.zeros(M + 1)
    dist[0] = 1.0
    _, counts = np.unique(a, return_counts=True)
    below = 0
    for g in counts.tolist():
        j = np.arange(g + 1)
        contrib = j * (j + 1) // 2 + j * below
        prob = np.array([math.comb(g, int(x)) for x in j], dtype=float) / 2.0**g
        new = np.zeros(M + 1)
        for c, q in zip(contrib.tolist(), prob.tolist(), strict=True):
            new[c:] += q * dist[:M + 1 - c]
        dist = new
        below += g
    return dist


def hodges_lehmann(d, *, ci_level: float = 0.95) -> dict[str, Any]:
    r"""Hodges-Lehmann estimate of the paired shift and its distribution-free interval.

    The estimate is the median of the :math:`M = n(n+1)/2` Walsh averages
    :math:`(d_i + d_j)/2,\ i \le j`; the interval is :math:`[w_{(C)}, w_{(M+1-C)}]` with
    :math:`C` the largest integer such that :math:`P(T^+ < C) \le (1 - \text{level})/2`
    under the null distribution of Wilcoxon's signed-rank statistic (Hollander & Wolfe
    1999, §3.3; what R's ``wilcox.test(conf.int=TRUE)`` computes without ties). The level
    reported is the attained one, :math:`1 - 2P(T^+ < C)`.

    * no ties and no zeros, n <= 400: the exact distribution (``ci_method = "exact"``);
    * ties or zeros among the differences, n <= :data:`HL_EXACT_TIES_MAX_N`: the exact
      *conditional* distribution given the observed |d| (each difference's sign equally
      likely +/-, zeros as the smallest |d|; :func:`_walsh_positive_null`). :math:`C` is
      the largest with :math:`P(G \ge M - C + 1) \le (1 - \text{level})/2`, ``G`` the
      number of positive Walsh averages (``G = T^+`` without ties), and the attained level
      :math:`1 - 2P(G \ge M - C + 1)` is the conditional probability that the interval
      holds the true shift, given the tie pattern of the differences (``"exact conditional
      (ties or zeros)"``); usually above the requested level (0.955-0.973 where the normal
      approximation claimed 0.95);
    * otherwise the normal approximation (``"normal approximation (...)"``).

    When the requested level cannot be attained (n = 4: at most 1 - 2/2^4 = 0.875), the
    widest interval is returned with its attained level.

    Returns a dict ``hl_estimate, ci_low, ci_high, ci_level, ci_method, n``.
    """
    from scipy.stats import norm

    d = np.asarray(d, dtype=float)
    n = d.size
    if n == 0:
        return {"hl_estimate": math.nan, "ci_low": math.nan, "ci_high": math.nan,
                "ci_level": math.nan, "ci_method": None, "n": 0}
    sc = _pow2(float(np.max(np.abs(d))))
    u = d / sc
    M = n * (n + 1) // 2
    mid = [(M + 1) // 2] if M % 2 else [M // 2, M // 2 + 1]
    a = (1.0 - ci_level) / 2.0
    ties = bool((d == 0).any() or np.unique(np.abs(d)).size < n)
    if not ties and n <= 400:
        cum = np.cumsum(signed_rank_null(np.arange(1, n + 1)))
        ok = np.nonzero(cum <= a + 1e-12)[0]        # P(T <= c) <= (1 - level)/2
        C = min(int(ok[-1]) + 1, (M + 1) // 2) if ok.size else 1
        level = float(1.0 - 2.0 * cum[C - 1])
        method = "exact"
    elif ties and n <= HL_EXACT_TIES_MAX_N:
        # 0 < w_(C)  <=>  #{w <= 0} <= C - 1  <=>  G >= M - C + 1 (and symmetrically above)
        tail = np.cumsum(_walsh_positive_null(u)[::-1])[::-1]        # P(G >= s)
        ok = [c for c in range(1, (M + 1) // 2 + 1) if tail[M - c + 1] <= a + 1e-12]
        C = ok[-1] if ok else 1
        level = float(1.0 - 2.0 * tail[M - C + 1])
        method = "exact conditional (ties or zeros)"
    else:
        z = norm.ppf(1 - a)
        C = int(math.floor(M / 2 - z * math.sqrt(n * (n + 1) * (2 * n + 1) / 24)))
        level = ci_level
        if C < 1:     # not attainable: the widest interval, at the untied exact level
            C, level = 1, float(1.0 - 2.0 / 2.0**n)
        method = ("normal approximation (ties or zeros among the differences, n > "
                  f"{HL_EXACT_TIES_MAX_N})" if ties else "normal approximation (n > 400)")
    w = _walsh_order_stats(u, [*mid, C, M + 1 - C])
    est = sum(w[:len(mid)]) / len(mid)
    lo, hi = w[len(mid)], w[len(mid) + 1]
    if not level > 0:
        lo = hi = level = math.nan
    return {"hl_estimate": sc * est, "ci_low": sc * lo, "ci_high": sc * hi,
            "ci_level": level, "ci_method": method, "n": n}


def _cles(x: np.ndarray, y: np.ndarray) -> float:
    """McGraw & Wong's common-language effect size P(X > Y) + P(X = Y)/2 over all n x n
    (x, y) combinations (pingouin's ``CLES``), from pooled mid-ranks in O(n log n)."""
    from scipy.stats import rankdata

    n, m = x.size, y.size
    r = rankdata(resolve_ties(np.concatenate([x, y])))
    u = float(r[:n].sum()) - n * (n + 1) / 2.0
    return u / (n * m)


@dataclass(frozen=True)
class EffectsResult:
    """Paired effect sizes per pair of conditions: a tidy ``table`` with ``a, b, n,
    median_difference, hl_estimate, ci_low, ci_high, ci_level, ci_method, rank_biserial,
    n_nonzero, cles``; differences are ``a - b``."""

    table: pd.DataFrame
    ci_level: float
    dv: str = "score"
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        return self.table.copy()

    def _repr_html_(self) -> str:  # pragma: no cover
        return self.table.to_html(index=False)


def paired_effects(data: pd.DataFrame, *, dv: str = "score", within: str = "condition",
                   subject: str = "participant", ci_level: float = 0.95) -> EffectsResult:
    r"""Effect sizes for every pair of conditions (complete blocks, differences ``a - b``).

    * ``median_difference``: the median of the paired differences;
    * ``hl_estimate``, ``ci_low``, ``ci_high``, ``ci_level``: :func:`hodges_lehmann`;
    * ``rank_biserial``: the matched-pairs rank-biserial correlation
      :math:`r = (T^+ - T^-)/(T^+ + T^-)` on the ranks of the non-zero |d| (King & Minium;
      pingouin's ``RBC``); null when every difference is zero; ``n_nonzero``, the number
      of non-zero differences it rests on (with few, ±1 only says they share a sign);
    * ``cles``: the common-language effect size P(a > b) + P(a = b)/2 over all combinations
      of an a-value and a b-value (McGraw & Wong 1992; pingouin's ``CLES``).

    Ties are decided by :func:`resolve_ties` (within blocks, and among the |d|).
    """
    import pandas as pd
    from scipy.stats import rankdata

    if not (isinstance(ci_level, float | int) and 0 < ci_level < 1):
        raise ParameterError(f"ci_level must be in (0, 1), got {ci_level!r}")
    values, conds, notes = _complete_blocks(data, dv, within, subject, "paired_effects", 1)
    rows = []
    short = set()
    for a, b, x, y, sc in _pairs(values, conds):
        d = _diffs(x, y)
        hl = hodges_lehmann(d, ci_level=ci_level)
        nz = d[d != 0]
        if nz.size:
            r = rankdata(np.abs(nz))
            rbc = float((r[nz > 0].sum() - r[nz < 0].sum()) / r.sum())
        else:
            rbc = math.nan
        if not hl["ci_level"] >= ci_level - 1e-12:
            short.add((d.size, hl["ci_level"]))
        rows.append({"a": a, "b": b, "n": int(d.size),
                     "median_difference": sc * float(np.median(d)),
                     "hl_estimate": sc * hl["hl_estimate"], "ci_low": sc * hl["ci_low"],
                     "ci_high": sc * hl["ci_high"], "ci_level": hl["ci_level"],
                     "ci_method": hl["ci_method"], "rank_biserial": rbc,
                     "n_nonzero": int(nz.size), "cles": _cles(x, y)})
    for n, lev in sorted(short, key=lambda t: t[0]):
        if math.isnan(lev):
            notes.append(f"n = {n} pair: no distribution-free interval of the shift exists "
                         f"(the Hodges-Lehmann estimate is the difference itself)")
        else:
            notes.append(f"with n = {n} pairs a distribution-free interval cannot reach "
                         f"{ci_level:.0%} coverage: the widest one (from the smallest to the "
                         f"largest Walsh average) has level 1 - 2/2^{n} = {lev:.4g}, and is "
                         f"reported at that level")
    if any(math.isnan(r["rank_biserial"]) for r in rows):
        notes.append("pairs whose differences are all zero have no rank-biserial "
                      "correlation (0/0): reported as null")
    table = pd.DataFrame(rows, columns=["a", "b", "n", "median_difference", "hl_estimate",
                                        "ci_low", "ci_high", "ci_level", "ci_method",
                                        "rank_biserial", "n_nonzero", "cles"])
    return EffectsResult(table=table, ci_level=float(ci_level), dv=dv, notes=tuple(notes))


def paired_posthoc(data: pd.DataFrame, *, dv: str = "score", within: str = "condition",
                   subject: str = "participant", method: str = "wilcoxon-exact",
                   p_adjust: str | None = "none", seed: int | None = 0,
                   n_resamples: int = 9999, level: float = 0.05) -> PosthocResult:
    """Exact paired tests for every pair of conditions, the small-n alternative to Conover.

    ``method='wilcoxon-exact'``: Wilcoxon's signed-rank test, statistic T+ (R's V), zeros
    dropped, with ``z`` (T+ standardised with the tie-corrected variance) and the effect size
    ``r = z / sqrt(n)`` (n the non-zero pairs; rstatix's ``wilcox_effsize``); its two-sided
    p from the exact conditional distribution of T+ given the (mid-)ranks
    (:func:`signed_rank_null`; scipy's exact p where there are no ties), the normal
    approximation only where that distribution would be too large to build.
    ``method='sign-flip'``: the paired permutation test of the mean difference
    (:func:`sign_flip_pvalue`; what ``scipy.stats.permutation_test`` with
    ``permutation_type='samples'`` computes, about 1000x faster at n = 20): all 2^n sign
    flips of the non-zero differences when there are at most 20, ``n_resamples`` seeded
    Monte Carlo flips above. The table is the same
    as Durbin-Conover's (``a, b, statistic, df, pvalue, p_adj, p_adjust``; ``df`` is null,
    ``n`` the pairs used); ``p_adjust`` as there, except ``single-step`` (Conover's t only).
    The notes say, with numbers, when no pair can reach ``level`` at this n.
    """
    import pandas as pd

    if method not in POSTHOC[1:]:
        raise ParameterError(f"method must be one of {', '.join(POSTHOC[1:])}, got {method!r}")
    padj = _check_p_adjust(p_adjust)
    if padj == "single-step":
        raise ParameterError("p_adjust='single-step' (studentized range) applies to Conover's "
                             "t only; use holm, bonferroni or fdr_bh with " + method)
    seed = check_seed(seed)
    _check_positive_int(n_resamples, "n_resamples")
    values, conds, notes = _complete_blocks(data, dv, within, subject, method, 1)
    rows, minp, mc = [], [], False
    rng = np.random.default_rng(seed)
    for a, b, x, y, sc in _pairs(values, conds):
        d = _diffs(x, y)
        n_nz = int((d != 0).sum())
        z = math.nan
        if method == "wilcoxon-exact":
            stat, p, n_used, how = _wilcoxon(d)
            z = _signed_rank_z(d)
            if how != "exact":
                mc = True
        else:
            n_used = d.size
            if n_nz == 0:
                stat, p = 0.0, 1.0
            else:
                exact = n_nz <= SIGN_FLIP_EXACT_MAX_N
                mc = mc or not exact
                stat = float(sc * np.mean(d))
                p = sign_flip_pvalue(d, n_resamples=None if exact else n_resamples, rng=rng)
        minp.append(min(1.0, math.ldexp(2.0, -n_nz)) if n_nz else 1.0)  # 2/2^n, no overflow
        rows.append({"a": a, "b": b, "statistic": float(stat), "df": math.nan,
                     "pvalue": float(p), "n": int(n_used), "z": z, "n_nz": n_nz})
    p = np.array([r["pvalue"] for r in rows])
    p_adj = adjust_pvalues(p, padj)
    table = pd.DataFrame({
        "a": [r["a"] for r in rows], "b": [r["b"] for r in rows],
        "statistic": [r["statistic"] for r in rows], "df": math.nan, "pvalue": p,
        "p_adj": np.asarray(p_adj, dtype=float), "p_adjust": padj,
        "n": [r["n"] for r in rows]})
    if method == "wilcoxon-exact":   # r = Z / sqrt(N), N the non-zero pairs the test used
        table["z"] = [r["z"] for r in rows]
        table["r"] = [r["z"] / math.sqrt(r["n"]) if r["n"] else math.nan for r in rows]
    name = "Wilcoxon signed-rank" if method == "wilcoxon-exact" else "sign-flip permutation"
    m = len(rows)
    floor = min(minp) if minp else 1.0
    if minp and all(v == 1.0 for v in minp) and not any(r["n"] and r["pvalue"] < 1
                                                        for r in rows):
        notes.append("every paired difference is zero (tied within every block): p = 1 for "
                     "every pair")
    elif floor >= level:
        per = "; ".join(f"{r['a']}-{r['b']} {r['n_nz']}" for r in rows)
        nmax = max(r["n_nz"] for r in rows)
        notes.append(f"non-zero paired differences per pair: {per}; with n of them the exact "
                     f"two-sided {name} p-value cannot be below 2/2^n (here at least "
                     f"2/2^{nmax} = {floor:.4g}): at this n no pair can reach p < {level:g}")
    elif padj in ("bonferroni", "holm") and m > 1 and min(1.0, m * floor) >= level:
        notes.append(f"after {padj} over {m} pairs the smallest attainable adjusted p is "
                     f"{m} x {floor:.4g} = {min(1.0, m * floor):.4g}: no pair can reach "
                     f"p < {level:g}")
    if mc and method == "sign-flip":
        notes.append(f"sign-flip p-values above n = {SIGN_FLIP_EXACT_MAX_N}: {n_resamples} "
                     f"seeded Monte Carlo flips (seed {seed}), p = (1 + hits)/(1 + n)")
    if mc and method == "wilcoxon-exact":
        notes.append("signed-rank p-values by the normal approximation with tie correction: "
                     "the exact distribution is too large at this n")
    return PosthocResult(table=table, p_adjust=padj, dv=dv, notes=tuple(notes), method=method)


@dataclass(frozen=True)
class ParametricResult:
    """The parametric alternative: repeated-measures ANOVA (one row ``anova``: ``F, df1, df2,
    pvalue, eps, sphericity, W_spher, p_spher, p_gg, ng2, np2``; ``ng2`` the generalized eta
    squared, ``np2`` the partial eta squared) and paired t tests (``pairwise``)."""

    anova: pd.DataFrame
    pairwise: PosthocResult
    dv: str = "score"
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        return self.anova.copy()


def parametric_alternative(data: pd.DataFrame, *, dv: str = "score",
                           within: str = "condition", subject: str = "participant",
                           p_adjust: str | None = "none") -> ParametricResult:
    """Repeated-measures ANOVA (pingouin ``rm_anova``, Mauchly's sphericity and the
    Greenhouse-Geisser correction) and paired t tests (scipy ``ttest_rel``), labelled as the
    parametric alternative to Friedman and the rank post-hoc tests, never instead of them.

    Values are divided by their largest magnitude first (F, t and p are scale invariant), so
    data near the float range do not overflow. A zero residual variance (every participant
    differs from the others by a constant) makes F infinite: reported as inf with p = 0 and a
    note; a pair with constant differences likewise.
    """
    import pandas as pd
    import pingouin as pg
    from scipy import stats

    padj = _check_p_adjust(p_adjust)
    values, conds, notes = _complete_blocks(data, dv, within, subject,
                                            "parametric_alternative", 2)
    b, k = values.shape
    u = values / _pow2(float(np.max(np.abs(values))))
    resid = u - u.mean(axis=1, keepdims=True) - u.mean(axis=0, keepdims=True) + u.mean()
    df1, df2 = k - 1, (b - 1) * (k - 1)
    row = {"F": math.nan, "df1": df1, "df2": df2, "pvalue": math.nan, "eps": math.nan,
           "sphericity": None, "W_spher": math.nan, "p_spher": math.nan, "p_gg": math.nan,
           "ng2": math.nan, "np2": math.nan}
    if float(np.abs(resid).max()) <= 1e-12:
        effect = float(np.abs(u.mean(axis=0) - u.mean()).max()) > 1e-12
        row.update(F=math.inf if effect else 0.0, pvalue=0.0 if effect else 1.0)
        if effect:   # SS_error = 0: eta^2_G = SS_c / (SS_c + SS_subjects), partial = 1
            ss_c = b * float(((u.mean(axis=0) - u.mean()) ** 2).sum())
            ss_s = k * float(((u.mean(axis=1) - u.mean()) ** 2).sum())
            row.update(ng2=ss_c / (ss_c + ss_s), np2=1.0)
        notes.append("zero residual variance: the repeated-measures F is "
                     + ("inf with p = 0" if effect else "0/0, reported as 0 with p = 1"))
    else:
        long = pd.DataFrame({"s": np.repeat(np.arange(b), k), "c": np.tile(np.arange(k), b),
                             "y": u.ravel()})
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            aov = pg.rm_anova(data=long, dv="y", within="c", subject="s", correction=True,
                              detailed=False)
        r0 = aov.iloc[0].rename(lambda c: str(c).replace("-", "_"))  # pingouin < 0.6: '-'
        row.update(F=float(r0["F"]), pvalue=float(r0["p_unc"]),
                   eps=float(r0.get("eps", math.nan)), ng2=float(r0.get("ng2", math.nan)))
        # partial eta squared SS_c / (SS_c + SS_error) = F df1 / (F df1 + df2) (one factor)
        row["np2"] = row["F"] * df1 / (row["F"] * df1 + df2)
        if "sphericity" in r0.index:
            row.update(sphericity=bool(r0["sphericity"]), W_spher=float(r0["W_spher"]),
                       p_spher=float(r0["p_spher"]), p_gg=float(r0["p_GG_corr"]))
        elif k == 2:
            row.update(sphericity=True, W_spher=1.0, p_spher=1.0, p_gg=row["pvalue"])
        if row["sphericity"] is False:
            notes.append(f"Mauchly's test rejects sphericity (p = {row['p_spher']:.3g}): use "
                         f"the Greenhouse-Geisser p = {row['p_gg']:.3g} (eps = "
                         f"{row['eps']:.3g})")
    rows = []
    for i, j in zip(*np.triu_indices(k, 1), strict=True):
        d = u[:, i] - u[:, j]
        if float(np.ptp(d)) <= 1e-12 * max(float(np.abs(u).max()), 1e-300):
            t, p = (math.inf if abs(d.mean()) > 0 else 0.0), (0.0 if abs(d.mean()) > 0
                                                                 else 1.0)
            notes.append(f"{conds[i]} - {conds[j]}: constant differences, paired t reported "
                         f"as {'inf, p = 0' if p == 0 else '0, p = 1'}")
        else:
            res = stats.ttest_rel(u[:, i], u[:, j])
            t, p = float(res.statistic), float(res.pvalue)
        rows.append((conds[i], conds[j], t, p))
    p = np.array([r[3] for r in rows])
    tstat = np.array([r[2] for r in rows], dtype=float)
    if padj == "single-step":
        # Tukey's single-step idea on the paired t statistics: studentized range on n - 1 df
        q = np.sqrt(2.0) * np.abs(tstat)
        p_adj = np.where(np.isinf(q), 0.0, stats.studentized_range.sf(
            np.where(np.isinf(q), 0.0, q), k, b - 1)) if b > 1 else np.ones_like(p)
        notes.append(f"single-step for the paired t tests: studentized range with k = {k} "
                     f"on {b - 1} df (each pair keeps its own variance, so this is an "
                     f"approximation)")
    else:
        p_adj = np.asarray(adjust_pvalues(p, padj), dtype=float)
    table = pd.DataFrame({"a": [r[0] for r in rows], "b": [r[1] for r in rows],
                          "statistic": tstat, "df": b - 1, "pvalue": p,
                          "p_adj": np.minimum(p_adj, 1.0), "p_adjust": padj})
    notes.insert(0, "parametric alternative: reported beside the rank tests, not instead of "
                    "them")
    pair = PosthocResult(table=table, p_adjust=padj, dv=dv, notes=(), method="paired-t")
    return ParametricResult(anova=pd.DataFrame([row]), pairwise=pair, dv=dv,
                            notes=tuple(notes))


def parametric_checks(data: pd.DataFrame, *, dv: str = "score", within: str = "condition",
                      subject: str = "participant", alpha: float = 0.05) -> pd.DataFrame:
    r"""Shapiro-Wilk checks of what the parametric alternative assumes normal.

    The repeated-measures ANOVA assumes normal residuals
    :math:`e_{ij} = x_{ij} - \bar x_{i\cdot} - \bar x_{\cdot j} + \bar x_{\cdot\cdot}`, a paired
    t test normal paired differences; the raw values of a condition may be far from normal
    (participants differ) while these are not, and the other way round. Returns one row per
    check, ``check`` (``"rm-ANOVA residuals"`` or ``"a - b"``), ``n, W, pvalue, normal``
    (``True``/``False``, ``"not computable"`` with fewer than 3 values or no spread). The
    parametric alternative is reported when every check is ``True``
    (:func:`assistme_study.analyse`).
    """
    import pandas as pd
    from scipy import stats

    values, conds, _ = _complete_blocks(data, dv, within, subject, "parametric_checks", 1)
    b, k = values.shape
    u = values / _pow2(float(np.max(np.abs(values)))) if values.size else values
    resid = u - u.mean(axis=1, keepdims=True) - u.mean(axis=0, keepdims=True) + u.mean()
    items = [("rm-ANOVA residuals", resid.ravel())]
    for i, j in zip(*np.triu_indices(k, 1), strict=True):
        items.append((f"{conds[i]} - {conds[j]}", u[:, i] - u[:, j]))
    rows = []
    for name, x in items:
        spread = x.size > 0 and float(np.ptp(x)) > 1e-12 * max(float(np.abs(u).max()), 1e-300)
        W = p = math.nan
        if x.size >= 3 and spread:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=".*N > 5000.*")
                res = stats.shapiro(x)
            W, p = float(res.statistic), float(res.pvalue)
        verdict: bool | str = "not computable" if math.isnan(p) else bool(p >= alpha)
        rows.append({"check": name, "n": int(x.size), "W": W, "pvalue": p, "normal": verdict})
    return pd.DataFrame(rows, columns=["check", "n", "W", "pvalue", "normal"])
