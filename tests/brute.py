"""Brute-force references written independently of the package (tests import them).

Each function enumerates what the package computes by a faster route: every within-block
arrangement of the ranks, every sign pattern, every crossing of two score lines.
"""

import itertools
from fractions import Fraction

import numpy as np
from scipy.stats import rankdata


def arrangement_rank_sums(values) -> tuple[np.ndarray, np.ndarray]:
    """(observed rank sums, rank sums of all (k!)^b within-block arrangements) of a
    ``(b, k)`` block matrix, ranks by :func:`scipy.stats.rankdata` (average ranks of exact
    ties). The arrangement array has one row per arrangement, (k!)^b rows."""
    x = np.asarray(values, dtype=float)
    b, k = x.shape
    r = rankdata(x, axis=1)
    perms = [list(p) for p in itertools.permutations(range(k))]
    sums = np.zeros((1, k))
    for i in range(b):
        block = r[i][perms]                                   # (k!, k): every arrangement
        sums = (sums[:, None, :] + block[None, :, :]).reshape(-1, k)
    return r.sum(axis=0), sums


def friedman_exact_p(values) -> float:
    """P(T* >= T) over all (k!)^b equally likely within-block arrangements, with
    T = sum_j (R_j - b(k+1)/2)^2 (Friedman's statistic is increasing in T given the ties)."""
    x = np.asarray(values, dtype=float)
    b, k = x.shape
    obs, sums = arrangement_rank_sums(x)
    m = b * (k + 1) / 2.0
    t_obs = ((obs - m) ** 2).sum()
    t = ((sums - m) ** 2).sum(axis=1)
    return float(np.mean(t >= t_obs - 1e-9))


def sign_flip_exact_p(d) -> float:
    """Two-sided p of the paired sign-flip test of the mean from all 2^m sign patterns of
    the non-zero differences: 2 min(P(S <= s), P(S >= s)), capped at 1. The sums are exact
    (rational arithmetic on the floats given), so no comparison tolerance is involved."""
    d = [Fraction(float(v)) for v in d if v != 0]
    if not d:
        return 1.0
    obs = sum(d)
    sums = [sum(s * v for s, v in zip(signs, d, strict=True))
            for signs in itertools.product([1, -1], repeat=len(d))]
    le = sum(1 for s in sums if s <= obs) / len(sums)
    ge = sum(1 for s in sums if s >= obs) / len(sums)
    return float(min(1.0, 2 * min(le, ge)))
