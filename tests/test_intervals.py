"""Issue 22 §5: intervals with known coverage (Kendall's W by test inversion, checked by
simulation; the Hodges-Lehmann interval with ties from the exact conditional distribution,
checked by brute-force enumeration) and the parametric gate on residuals / differences."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from frames import to_long
from scipy import stats as ss

import assistme_study as am
from assistme_study.stats import (
    _w_interval_from_statistic,
    friedman_arrays,
    hodges_lehmann,
    parametric_checks,
)


# --------------------------------------------------------------------------- Kendall's W
def _population_w(theta) -> float:
    """W of the normal shift model x_ij = theta_j + e_ij: from the expected ranks
    mu_j = 1 + sum_i P(x_j > x_i) = 1 + sum_i Phi((theta_j - theta_i)/sqrt(2))."""
    th = np.asarray(theta, float)
    k = th.size
    mu = np.array([1 + sum(ss.norm.cdf((th[j] - th[i]) / math.sqrt(2)) for i in range(k)
                           if i != j) for j in range(k)])
    return float(12 * np.sum((mu - (k + 1) / 2) ** 2) / (k * (k * k - 1)))


def _coverage(x: np.ndarray, w0: float) -> float:
    """Share of the simulated studies (R, b, k) whose W interval holds w0."""
    R, b, k = x.shape
    chi2 = np.round(friedman_arrays(x)["statistic"], 9)
    step = 24.0 / (b * k * (k + 1))                    # untied lattice step of chi-square
    hits = 0
    for value, count in zip(*np.unique(chi2, return_counts=True), strict=True):
        lo, hi = _w_interval_from_statistic(float(value), b, k, step, 0.95)
        hits += count * (lo - 1e-12 <= w0 <= hi + 1e-12)
    return hits / R


@pytest.mark.parametrize("b", [6, 10, 20])
@pytest.mark.parametrize("theta", [(0, 0, 0), (0, 0.25, 0.5), (0, 0.5, 1.0), (0, 1, 2)])
def test_kendall_w_interval_covers_the_population_w(b, theta):
    rng = np.random.default_rng([b, int(10 * theta[-1])])
    R = 1000
    x = rng.normal(size=(R, b, 3)) + np.asarray(theta, float)
    cov = _coverage(x, _population_w(theta))
    # nominal 95 %, less 2.5 Monte Carlo standard errors
    assert cov >= 0.95 - 2.5 * math.sqrt(0.95 * 0.05 / R), (b, theta, cov)


@pytest.mark.parametrize("b", [6, 10, 20])
def test_kendall_w_interval_covers_zero_under_opposite_orderings(b):
    # half the participants rank NA < RB < ASC, half the reverse: every mean rank is 2, W = 0
    rng = np.random.default_rng(b)
    R = 1000
    sign = rng.choice([-1.0, 1.0], size=(R, b, 1))
    x = rng.normal(size=(R, b, 3)) + sign * np.array([0.0, 2.0, 4.0])
    assert _coverage(x, 0.0) >= 0.95 - 2.5 * math.sqrt(0.95 * 0.05 / R)


def test_kendall_w_interval_holds_zero_when_friedman_does_not_reject():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(10, 3))
    f = am.friedman(to_long(x), dv="y")
    assert f.pvalue >= 0.025
    assert f.kendall_w_ci_low == 0.0 <= f.kendall_w < f.kendall_w_ci_high <= 1.0
    assert "inversion" in f.kendall_w_ci_method


def test_kendall_w_interval_excludes_zero_for_a_clear_effect():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(20, 3)) + [0, 1.5, 3]
    f = am.friedman(to_long(x), dv="y")
    assert f.pvalue < 0.001
    assert 0 < f.kendall_w_ci_low < f.kendall_w < f.kendall_w_ci_high


def test_percentile_bootstrap_would_fail_the_same_coverage_check():
    # the check above is sharp enough to catch the bootstrap this interval replaced
    rng = np.random.default_rng(0)
    R, b = 200, 10
    x = rng.normal(size=(R, b, 3))
    miss = 0
    for study in x:
        boot = study[rng.integers(0, b, size=(300, b))]
        w = friedman_arrays(boot)["kendall_w"]
        miss += np.quantile(w, 0.025) > 0           # cannot contain W = 0
    assert miss / R > 0.5


# --------------------------------------------------------------------------- Hodges-Lehmann
def _walsh(d):
    d = np.asarray(d, float)
    return np.sort([(d[i] + d[j]) / 2 for i in range(d.size) for j in range(i, d.size)])


def _brute_conditional(d, level=0.95):
    """C and the attained level by enumerating every sign pattern of |d| (a zero as a tiny
    magnitude below every other: the configuration beside a shift of 0): the share of
    patterns whose Walsh averages put the shift 0 below w_(C) or above w_(M+1-C)."""
    a = np.abs(np.asarray(d, float))
    a = np.where(a == 0, 1e-6 * a[a > 0].min() if (a > 0).any() else 1.0, a)
    n = a.size
    M = n * (n + 1) // 2
    out = np.zeros(M + 1)                 # out[c] = P(0 < w_(c)) = P(#{w <= 0} <= c - 1)
    for signs in itertools.product([1.0, -1.0], repeat=n):
        w = _walsh(a * np.array(signs))
        le = int((w <= 0).sum())
        out[le + 1:] += 1
    out /= 2 ** n
    best = None
    for c in range(1, (M + 1) // 2 + 1):
        if out[c] <= (1 - level) / 2 + 1e-12:
            best = c
    c = best or 1
    return c, 1 - 2 * out[c]


@pytest.mark.parametrize("d", [
    [3, 3, 5, -1, 7, 8, 8, 2, 4, 6],                 # ties among |d|, no zeros
    [2, -2, 4, 4, 5, 1, 6, 9, 9, 3],                 # a tie of opposite signs
    [0, 0, 3, 5, -2, 4, 6, 6, 1],                    # zeros and ties
    [1, 1, 1, 2, 2, 2, 3, 3, -1, 4, 4, 5],           # integer seconds, many ties
])
def test_hodges_lehmann_with_ties_uses_the_exact_conditional_distribution(d):
    hl = hodges_lehmann(np.asarray(d, float))
    C, level = _brute_conditional(d)
    w = _walsh(d)
    assert hl["ci_method"].startswith("exact conditional")
    assert hl["ci_level"] == pytest.approx(level, abs=1e-12)
    assert (hl["ci_low"], hl["ci_high"]) == (w[C - 1], w[w.size - C])
    assert hl["ci_level"] >= 0.95
    assert hl["hl_estimate"] == pytest.approx(np.median(w))


def test_hodges_lehmann_without_ties_is_unchanged_and_the_level_is_reported():
    d = np.array([0.4, 1.3, -0.6, 2.2, 3.1, 1.7, 0.9, -1.1, 2.8, 1.9])
    hl = hodges_lehmann(d)
    C, level = _brute_conditional(d)          # without ties the same as the exact law
    assert hl["ci_method"] == "exact"
    assert hl["ci_level"] == pytest.approx(level)
    w = _walsh(d)
    assert (hl["ci_low"], hl["ci_high"]) == (w[C - 1], w[w.size - C])


def test_hodges_lehmann_above_fifty_pairs_with_ties_is_the_normal_approximation():
    d = np.tile([1.0, 2.0, -1.0, 3.0, 2.0], 11)            # 55 values, ties
    assert hodges_lehmann(d)["ci_method"].startswith("normal approximation")


# --------------------------------------------------------------------------- parametric gate
def test_gate_reads_residuals_not_raw_conditions():
    # participants differ a lot (bimodal levels: raw conditions far from normal) while the
    # condition effect and its noise are normal: the rm-ANOVA's assumption holds
    rng = np.random.default_rng(12)
    level = np.repeat([100.0, 200.0], 8)[:, None]
    x = level + [0, 3, 6] + rng.normal(0, 1, size=(16, 3))
    long = to_long(x)
    raw = am.normality(long, dv="y")
    assert not raw.holds                                     # the old gate said no
    checks = parametric_checks(long, dv="y")
    assert list(checks["check"]) == ["rm-ANOVA residuals", "c0 - c1", "c0 - c2", "c1 - c2"]
    resid = x - x.mean(axis=1, keepdims=True) - x.mean(axis=0) + x.mean()
    assert checks["pvalue"].iloc[0] == pytest.approx(ss.shapiro(resid.ravel()).pvalue)
    assert checks["pvalue"].iloc[1] == pytest.approx(ss.shapiro(x[:, 0] - x[:, 1]).pvalue)
    assert (checks["normal"] == True).all()  # noqa: E712
    t = am.trials_from_frame(long.rename(columns={"y": "time_s"}).assign(collisions=0))
    res = am.analyse(t, metrics="time")
    assert res["time"].parametric is not None
    assert res.to_dict()["metrics"]["time"]["parametric_checks"][0]["check"] == \
        "rm-ANOVA residuals"


def test_gate_fails_on_an_outlying_difference():
    rng = np.random.default_rng(13)
    x = rng.normal(100, 1, size=(14, 3)) + [0, 3, 6]
    x[0, 2] += 40.0                                    # one participant's ASC run went wrong
    long = to_long(x)
    checks = parametric_checks(long, dv="y")
    assert not bool((checks["normal"] == True).all())  # noqa: E712
    t = am.trials_from_frame(long.rename(columns={"y": "time_s"}).assign(collisions=0))
    assert am.analyse(t, metrics="time")["time"].parametric is None


def test_rm_anova_reports_generalized_and_partial_eta_squared():
    import pingouin as pg

    rng = np.random.default_rng(8)
    x = rng.normal(10, 1, size=(12, 3)) + [0, 0.8, 0.3] + rng.normal(0, 2, (12, 1))
    long = to_long(x)
    row = am.parametric_alternative(long, dv="y").anova.iloc[0]
    # by hand: eta^2_G = SS_c / (SS_c + SS_subjects + SS_error), partial SS_c/(SS_c + SS_e)
    g = x.mean()
    ss_c = 12 * ((x.mean(axis=0) - g) ** 2).sum()
    ss_s = 3 * ((x.mean(axis=1) - g) ** 2).sum()
    ss_e = ((x - g) ** 2).sum() - ss_c - ss_s
    assert row["ng2"] == pytest.approx(ss_c / (ss_c + ss_s + ss_e), rel=1e-9)
    assert row["np2"] == pytest.approx(ss_c / (ss_c + ss_e), rel=1e-9)
    ref = pg.rm_anova(data=long, dv="y", within="condition", subject="participant",
                      effsize="np2")
    assert row["np2"] == pytest.approx(float(ref["np2"].iloc[0]), rel=1e-9)
    assert row["eps"] == pytest.approx(float(pg.epsilon(long, dv="y", within="condition",
                                                         subject="participant")), rel=1e-9)


