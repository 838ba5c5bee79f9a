"""Paired effect sizes: Hodges-Lehmann shift and interval, rank-biserial, CLES."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from ._common import _pow2
from .blocks import _complete_blocks
from .paired import _diffs, _pairs, signed_rank_null
from .ranks import resolve_ties

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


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
