"""Every Monte Carlo p-value of the package is (1 + hits) / (1 + resamples), never 0.

The references are computed in the test: the hit count from the same random draws (the
documented draw scheme of each function, re-implemented here with scipy's ranks), the
extreme statistics whose hit count is known without any draw (the largest statistic is
reached by k! of the (k!)^b arrangements, the smallest by every one), and brute-force
enumeration (``tests/brute.py``) for the exact value a Monte Carlo estimate must scatter
around. The Monte Carlo p-values are in ``stats.exact_friedman_pvalue`` (both draw
schemes), ``stats.sign_flip_pvalue`` (and ``paired_posthoc(method='sign-flip')`` above 20
pairs) and ``batch.exact_pvalues`` (the batched fallback).
"""

import itertools
import math

import numpy as np
import pytest
from brute import friedman_exact_p, sign_flip_exact_p
from frames import to_long
from scipy.stats import rankdata

from assistme_study.stats import batch, exact_friedman_pvalue, paired_posthoc, sign_flip_pvalue


def _centred_t(sums, b, k):
    """T = sum_j (R_j - b(k+1)/2)^2 of rank sums R (last axis) of b blocks."""
    return ((sums - b * (k + 1) / 2.0) ** 2).sum(axis=-1)


def _tied_blocks(b, k, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(b, k))
    x[0, 1] = x[0, 0]                     # a tie in the first block
    x[1, :] = 3.0                         # an all-tied block
    return x


# --------------------------------------------------------------------------------------------
# exact_friedman_pvalue, Monte Carlo path
# --------------------------------------------------------------------------------------------
def test_friedman_mc_permuting_blocks_one_by_one_counts_the_same_draws():
    # k = 7 > 6: every block's ranks are permuted by argsort(rng.random((n, b, k))); the
    # chunks draw that stream in order, so one draw of (n, b, k) reproduces it
    b, k, n, seed = 4, 7, 1999, 5
    x = _tied_blocks(b, k, 11)
    p, method = exact_friedman_pvalue(x, max_states=10, n_resamples=n, seed=seed)
    assert method.startswith(f"monte carlo (n_resamples={n}, seed={seed}")
    r = rankdata(x, axis=1)
    t_obs = _centred_t(r.sum(axis=0), b, k)
    order = np.argsort(np.random.default_rng(seed).random((n, b, k)), axis=-1)
    sums = np.take_along_axis(np.broadcast_to(r, (n, b, k)), order, axis=-1).sum(axis=1)
    hits = int((_centred_t(sums, b, k) >= t_obs - 1e-9).sum())
    assert 0 < hits < n                                   # a case where both +1s matter
    assert p == (1 + hits) / (1 + n)


def test_friedman_mc_multinomial_scheme_counts_the_same_draws():
    # k <= 6: the blocks sharing a tie pattern (sorted ranks) draw how many of them take
    # each of the k! arrangements as one multinomial, patterns in sorted order
    b, k, n, seed = 6, 4, 3000, 9
    x = _tied_blocks(b, k, 2)
    p, method = exact_friedman_pvalue(x, max_states=10, n_resamples=n, seed=seed)
    assert method.startswith(f"monte carlo (n_resamples={n}, seed={seed}")
    r = rankdata(x, axis=1)
    t_obs = _centred_t(r.sum(axis=0), b, k)
    perms = np.array(list(itertools.permutations(range(k))))
    patterns, counts = np.unique(np.sort(r, axis=1), axis=0, return_counts=True)
    rng = np.random.default_rng(seed)
    sums = np.zeros((n, k))
    for pat, c in zip(patterns, counts, strict=True):
        draws = rng.multinomial(int(c), np.full(len(perms), 1.0 / len(perms)), size=n)
        sums += draws @ pat[perms]
    hits = int((_centred_t(sums, b, k) >= t_obs - 1e-9).sum())
    assert 0 < hits < n
    assert p == (1 + hits) / (1 + n)


@pytest.mark.parametrize("k", [3, 7])        # both draw schemes
def test_friedman_mc_p_of_the_largest_statistic_is_one_over_n_plus_one(k):
    # every block ranks the conditions alike: T is the largest possible, reached by k! of
    # (k!)^b arrangements (1e-40 here), so no resample reaches it: p = 1/(1 + n), not 0
    b, n = 40, 500
    x = np.tile(np.arange(k, dtype=float), (b, 1))
    p, method = exact_friedman_pvalue(x, max_states=10, n_resamples=n, seed=0)
    assert method.startswith("monte carlo")
    assert p == 1 / (1 + n)


@pytest.mark.parametrize("k", [3, 7])
def test_friedman_mc_p_of_the_smallest_statistic_is_one(k):
    # a cyclic Latin square: every rank sum equal, T = 0, every resample reaches it
    b, n = 2 * k, 400
    x = np.array([[(i + j) % k for j in range(k)] for i in range(b)], dtype=float)
    p, _ = exact_friedman_pvalue(x, max_states=10, n_resamples=n, seed=0)
    assert p == 1.0


def test_friedman_mc_scatters_binomially_around_the_enumerated_p():
    # brute force over all 6^6 arrangements; the estimate (1 + hits)/(1 + n) has hits ~
    # Binomial(n, p_exact): within 4.5 standard deviations
    x = np.array([[1, 2, 3], [1, 3, 2], [2, 1, 3], [1, 2, 3], [3, 1, 2], [1, 2, 3.]])
    p0 = friedman_exact_p(x)
    exact, _ = exact_friedman_pvalue(x)
    assert exact == pytest.approx(p0, abs=1e-12)
    n = 20_000
    p, _ = exact_friedman_pvalue(x, max_states=10, n_resamples=n, seed=4)
    hits = p * (1 + n) - 1
    assert hits == pytest.approx(round(hits), abs=1e-6)          # a whole count
    assert abs(hits - n * p0) <= 4.5 * math.sqrt(n * p0 * (1 - p0))


# --------------------------------------------------------------------------------------------
# sign flips
# --------------------------------------------------------------------------------------------
def test_sign_flip_mc_counts_the_same_draws_per_tail():
    # the documented scheme: signs -1 where rng.random((n, m)) < 0.5 over the m non-zero
    # differences; p = min(1, 2 min((1 + #S* <= s), (1 + #S* >= s)) / (1 + n))
    d = np.array([3.5, -1.0, 2.0, 0.0, 2.0, 4.0, -0.5, 1.5, 0.0, 2.5, -2.0, 1.0])
    n, seed = 4999, 21
    p = sign_flip_pvalue(d, n_resamples=n, rng=seed)
    nz = d[d != 0]
    signs = np.where(np.random.default_rng(seed).random((n, nz.size)) < 0.5, -1.0, 1.0)
    s = signs @ nz
    obs, tol = nz.sum(), 1e-12 * np.abs(nz).sum()
    le = (1 + int((s <= obs + tol).sum())) / (1 + n)
    ge = (1 + int((s >= obs - tol).sum())) / (1 + n)
    assert 0 < (s >= obs - tol).sum() < n
    assert p == min(1.0, 2 * min(le, ge))


def test_sign_flip_mc_of_all_positive_differences_is_two_over_n_plus_one():
    # 30 positive differences: only the all-plus pattern (2^-30) reaches the observed sum
    d = np.linspace(1.0, 4.0, 30)
    n = 999
    assert sign_flip_pvalue(d, n_resamples=n, rng=0) == 2 / (1 + n)
    assert sign_flip_pvalue(-d, n_resamples=n, rng=0) == 2 / (1 + n)


def test_sign_flip_exact_equals_enumeration_and_mc_scatters_around_it():
    d = np.array([1.0, 2.0, -1.0, 3.0, 0.0, 2.0, 1.5, -0.5, 2.5, 1.0])
    p0 = sign_flip_exact_p(d)
    assert sign_flip_pvalue(d) == pytest.approx(p0, abs=1e-12)
    n = 20_000
    p = sign_flip_pvalue(d, n_resamples=n, rng=3)
    # each tail count ~ Binomial(n, P(tail)); p = 2 (1 + hits)/(1 + n) for the smaller tail
    q = p0 / 2
    hits = p / 2 * (1 + n) - 1
    assert abs(hits - n * q) <= 4.5 * math.sqrt(n * q * (1 - q))


def test_sign_flip_posthoc_above_twenty_pairs_is_monte_carlo_and_never_zero():
    # 25 participants, NA slower than RB for everyone: p = 2/(1 + n_resamples)
    b = 25
    x = np.column_stack([np.linspace(120, 150, b), np.linspace(100, 118, b),
                         np.linspace(100, 118, b) + np.where(np.arange(b) % 2, 1.0, -1.0)])
    n = 2999
    t = paired_posthoc(to_long(x), dv="y", method="sign-flip", n_resamples=n, seed=1).table
    row = t[(t["a"] == "c0") & (t["b"] == "c1")].iloc[0]
    assert row["pvalue"] == 2 / (1 + n)
    assert (t["pvalue"] > 0).all()


# --------------------------------------------------------------------------------------------
# the batched fallback
# --------------------------------------------------------------------------------------------
def test_batched_mc_extremes_and_counts():
    # studies of one tie pattern (continuous data) share one Monte Carlo distribution:
    # every p is (1 + count)/(1 + n) with a whole count in [0, n]; the largest T gets
    # 1/(1 + n), T = 0 gets 1, and a larger T never gets a larger p
    b, k, n = 12, 3, 1000
    rng = np.random.default_rng(8)
    x = rng.normal(size=(30, b, k))
    x[0] = np.arange(k) + 0.1 * rng.random((b, 1))                # every block alike
    latin = np.array([[(i + j) % k for j in range(k)] for i in range(b)], dtype=float)
    x[1] = latin + 0.01 * np.arange(b)[:, None]                   # equal rank sums
    p, method = batch.exact_pvalues(x, max_cells=10, n_resamples=n, seed=3)
    assert method.startswith(f"monte carlo (n_resamples={n}, seed=3)")
    counts = p * (1 + n) - 1
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert counts.min() >= 0 and counts.max() <= n
    assert p[0] == 1 / (1 + n)
    assert p[1] == 1.0
    t = _centred_t(rankdata(x, axis=2).sum(axis=1), b, k)
    order = np.argsort(t)
    assert np.all(np.diff(p[order]) <= 1e-15)


def test_batched_mc_scatters_binomially_around_the_enumerated_p():
    x = np.array([[[1, 2, 3], [1, 3, 2], [2, 1, 3], [1, 2, 3], [3, 1, 2], [1, 2, 3.]]])
    p0 = friedman_exact_p(x[0])
    n = 20_000
    p = float(batch.exact_pvalues(x, max_cells=10, n_resamples=n, seed=6)[0][0])
    hits = p * (1 + n) - 1
    assert abs(hits - n * p0) <= 4.5 * math.sqrt(n * p0 * (1 - p0))
