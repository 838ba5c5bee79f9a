"""Paired post-hoc tests: exact signed-rank and sign-flip tests on tie-resolved differences."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterError
from ._common import _check_positive_int, _pow2, check_seed
from .adjust import _check_p_adjust, adjust_pvalues
from .blocks import _complete_blocks
from .posthoc import PosthocResult
from .ranks import TIE_RTOL, resolve_ties

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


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
