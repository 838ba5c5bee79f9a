"""Kendall's W interval: its limits recomputed with scipy.stats.ncx2, its labelled level,
and its coverage at a known population W (W = 0 included) in simulations of 400 studies.

The limits are recomputed here from the definition in ``stats.kendall_w_interval``'s
docstring, with SciPy only: Friedman's chi-square from ``scipy.stats.friedmanchisquare``,
the continuity correction of half a lattice step (``4(k - 1)/D``, D the doubled-rank
denominator, ``12/(bk(k+1))`` without ties), and each limit the noncentrality at which the
noncentral chi-square on k - 1 df puts the observed statistic at the tail quantile
(``scipy.stats.ncx2`` and ``scipy.optimize.brentq``), divided by (b - 1)(k - 1).
"""

import itertools
import math

import numpy as np
import pytest
from frames import to_long
from scipy import optimize
from scipy import stats as ss

import assistme_study as am
from assistme_study.stats import kendall_w_interval


def _limit(x: float, df: int, q: float) -> float:
    """The noncentrality lam >= 0 with P(X > x) = q for X ~ ncx2(df, lam); 0 when even the
    central chi-square has P(X > x) >= q."""
    x = max(x, 0.0)
    if ss.chi2.sf(x, df) >= q:
        return 0.0
    return optimize.brentq(lambda lam: ss.ncx2.sf(x, df, lam) - q, 1e-12, 10 * x + 100,
                           xtol=1e-12)


def reference_cap(values, level=0.001):
    """The cap of the docstring (``stats.kendall_w_upper_bound``), from SciPy alone: d blocks
    whose rank vector differs from the most common one; q* with P(Bin(b, q*) >= d) = level
    (``scipy.stats.binom`` and brentq); the bound 1 - 3 q* / (k (k^2 - 1))."""
    x = np.asarray(values, dtype=float)
    b, k = x.shape
    rows = [tuple(r) for r in ss.rankdata(x, axis=1)]
    d = b - max(rows.count(r) for r in set(rows))
    if d == 0:
        return 1.0
    q = optimize.brentq(lambda p: ss.binom.sf(d - 1, b, p) - level, 1e-15, 1 - 1e-15,
                        xtol=1e-15)
    return 1.0 - 3.0 * q / (k * (k * k - 1))


def reference_interval(values, level):
    """The interval of the docstring, from SciPy alone (the test inversion, its upper limit
    capped by :func:`reference_cap`)."""
    x = np.asarray(values, dtype=float)
    b, k = x.shape
    chi2 = ss.friedmanchisquare(*x.T).statistic
    r = ss.rankdata(x, axis=1)
    D = 4.0 * (r**2).sum() - b * k * (k + 1) ** 2              # doubled-rank denominator
    half = 4.0 * (k - 1) / D
    a = (1 - level) / 2
    s = (b - 1) * (k - 1)
    lo = _limit(chi2 - half, k - 1, a) / s
    hi = min(_limit(chi2 + half, k - 1, 1 - a) / s, 1.0, reference_cap(x))
    return min(lo, hi), hi, chi2, half


STUDIES = {
    "null-ish, b=10": np.random.default_rng(3).normal(size=(10, 3)),
    "clear effect, b=20": np.random.default_rng(4).normal(size=(20, 3)) + [0, 1.5, 3],
    "k=4, b=8": np.random.default_rng(5).normal(size=(8, 4)) + [0, 0.5, 1.0, 0.2],
    "ties, b=9": np.array([[1, 2, 2], [1, 1, 3], [2, 1, 3], [1, 2, 3], [1, 3, 3], [2, 2, 1],
                           [1, 2, 3], [3, 1, 2], [1, 2, 2]], dtype=float),
}


@pytest.mark.parametrize("name", sorted(STUDIES))
@pytest.mark.parametrize("level", [0.8, 0.9, 0.95, 0.99])
def test_limits_are_the_noncentral_chi_square_quantiles(name, level):
    x = STUDIES[name]
    ref_lo, ref_hi, chi2, half = reference_interval(x, level)
    lo, hi, lev, method, note = kendall_w_interval(x, level=level)
    assert lev == level
    assert lo == pytest.approx(ref_lo, rel=1e-7, abs=1e-9)
    assert hi == pytest.approx(ref_hi, rel=1e-7, abs=1e-9)
    b, k = x.shape
    s = (b - 1) * (k - 1)
    a = (1 - level) / 2
    # the defining tail probabilities at the reported limits
    if lo > 0:
        assert ss.ncx2.sf(chi2 - half, k - 1, lo * s) == pytest.approx(a, abs=1e-7)
    else:
        assert ss.chi2.sf(chi2 - half, k - 1) >= a
    capped = hi == pytest.approx(reference_cap(x), rel=1e-12)
    if 0 < hi < 1 and not capped:
        assert ss.ncx2.sf(chi2 + half, k - 1, hi * s) == pytest.approx(1 - a, abs=1e-7)
    elif capped:    # the cap is below the test inversion's limit, and a note says so
        assert ss.ncx2.sf(chi2 + half, k - 1, hi * s) < 1 - a
    elif hi == 0:   # even W = 0 puts the statistic in the upper (1 - a) tail: [0, 0]
        assert ss.chi2.sf(chi2 + half, k - 1) >= 1 - a
    assert "noncentral chi-square" in method
    assert (note != "") == capped and (not capped or "capped at" in note)


def test_higher_level_gives_a_wider_interval():
    x = STUDIES["clear effect, b=20"]
    ivs = [kendall_w_interval(x, level=lv)[:2] for lv in (0.8, 0.9, 0.95, 0.99)]
    for (lo1, hi1), (lo2, hi2) in itertools.pairwise(ivs):
        assert lo2 < lo1 and hi2 >= hi1
    assert ivs[0][1] < ivs[-1][1]


@pytest.mark.parametrize("name", sorted(STUDIES))
def test_friedman_reports_the_95_percent_interval_and_says_so(name):
    x = STUDIES[name]
    f = am.friedman(to_long(x), dv="y")
    lo, hi, _, _ = reference_interval(x, 0.95)
    assert f.kendall_w_ci_level == 0.95
    assert f.kendall_w_ci_low == pytest.approx(lo, rel=1e-7, abs=1e-9)
    assert f.kendall_w_ci_high == pytest.approx(hi, rel=1e-7, abs=1e-9)
    assert f.kendall_w_ci_low <= f.kendall_w <= f.kendall_w_ci_high


# --------------------------------------------------------------------------- coverage
def _population_w(theta) -> float:
    """W of x_ij = theta_j + N(0, 1): 12 sum_j (mu_j - (k+1)/2)^2 / (k(k^2-1)) with the
    expected ranks mu_j = 1 + sum_{l != j} Phi((theta_j - theta_l)/sqrt(2))."""
    th = np.asarray(theta, float)
    k = th.size
    mu = np.array([1 + sum(ss.norm.cdf((th[j] - th[i]) / math.sqrt(2)) for i in range(k)
                           if i != j) for j in range(k)])
    return float(12 * np.sum((mu - (k + 1) / 2) ** 2) / (k * (k * k - 1)))


def _misses(x, w0):
    """(below, above): how many of the studies' intervals lie wholly above / below w0,
    each distinct study statistic evaluated once with the public function."""
    chi2 = np.round([ss.friedmanchisquare(*s.T).statistic for s in x], 9)
    below = above = 0
    _, first, counts = np.unique(chi2, return_index=True, return_counts=True)
    for i, c in zip(first, counts, strict=True):
        lo, hi = kendall_w_interval(x[i])[:2]
        below += c * (w0 < lo - 1e-12)
        above += c * (w0 > hi + 1e-12)
    return int(below), int(above)


R = 400
SE = math.sqrt(0.95 * 0.05 / R)                  # standard error of a 95 % coverage
SE_TAIL = math.sqrt(0.025 * 0.975 / R)


@pytest.mark.parametrize("b", [8, 12])
@pytest.mark.parametrize("theta", [(0, 0, 0), (0, 0.5, 1.0), (0, 1, 2)])
def test_coverage_at_a_known_w_in_400_studies(b, theta):
    w0 = _population_w(theta)
    x = np.random.default_rng([b, int(10 * theta[-1])]).normal(size=(R, b, 3)) + theta
    below, above = _misses(x, w0)
    assert 1 - (below + above) / R >= 0.95 - 2.5 * SE
    # an equal-tailed interval: neither side misses more than its 2.5 %
    assert below / R <= 0.025 + 2.5 * SE_TAIL and above / R <= 0.025 + 2.5 * SE_TAIL


def test_miss_rate_at_w_zero_equals_its_enumerated_probability():
    # at W = 0 (exchangeable conditions, b = 6, k = 3) the interval misses 0 exactly when
    # its lower limit is positive, i.e. chi2.sf(T - half step) < 0.025: over the 6^6
    # equally likely rank arrangements that probability is computed exactly, and the
    # simulated miss rate of the public function must match it (binomial, 400 studies)
    b, k = 6, 3
    perms = np.array(list(itertools.permutations(range(1, k + 1))), dtype=float)
    sums = np.zeros((1, k))
    for _ in range(b):
        sums = (sums[:, None, :] + perms[None, :, :]).reshape(-1, k)
    chi2 = 12.0 / (b * k * (k + 1)) * (sums**2).sum(axis=1) - 3 * b * (k + 1)
    half = 12.0 / (b * k * (k + 1))
    p_miss = float(np.mean(ss.chi2.sf(chi2 - half, k - 1) < 0.025))
    assert 0 < p_miss <= 0.025                              # the nominal tail, at most
    x = np.random.default_rng(17).normal(size=(R, b, k))
    below, above = _misses(x, 0.0)
    assert above == 0
    assert abs(below - R * p_miss) <= 3.5 * math.sqrt(R * p_miss * (1 - p_miss))
