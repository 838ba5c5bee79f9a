"""Friedman's test: the vectorised kernel, the exact permutation p and Kendall's W interval."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterError
from ._common import _check_positive_int, check_seed
from .blocks import _complete_blocks
from .ranks import _rank_rows

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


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
