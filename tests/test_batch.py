"""Batched Friedman / Iman-Davenport / exact p / Durbin-Conover equal the single-study functions
of assistme_study.stats, study by study (property tests over random tied data)."""

import itertools
import math

import numpy as np
import pytest
from frames import to_long
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from assistme_study.stats import batch, durbin_conover, exact_friedman_pvalue, friedman


def close(a, b):
    a, b = float(a), float(b)
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= 1e-12 * max(1.0, abs(b))


@st.composite
def tied_batches(draw, max_b=7, max_k=4):
    b = draw(st.integers(2, max_b))
    k = draw(st.integers(2, max_k))
    s = draw(st.integers(1, 4))
    levels = draw(st.integers(1, 4))      # few distinct values: many ties, all-tied blocks
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    return rng.integers(0, levels, size=(s, b, k)).astype(float) * 2.5


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tied_batches())
def test_friedman_batch_equals_single_study(x):
    out = batch.friedman_batch(x)
    assert out["exact_method"] == "exact"
    for s in range(x.shape[0]):
        r = friedman(to_long(x[s]), dv="y", exact=False)
        assert close(out["statistic"][s], r.statistic)
        assert close(out["pvalue"][s], r.pvalue)
        assert close(out["kendall_w"][s], r.kendall_w)
        assert close(out["f_statistic"][s], r.f_statistic)
        assert close(out["f_pvalue"][s], r.f_pvalue)
        p, method = exact_friedman_pvalue(x[s])
        assert method.startswith("exact")
        assert close(out["exact_pvalue"][s], p)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tied_batches(max_b=9, max_k=5), st.sampled_from(["none", "holm", "bonferroni",
                                                       "fdr_bh", "single-step"]))
def test_conover_batch_equals_single_study(x, method):
    out = batch.conover_batch(x, p_adjust=method)
    for s in range(x.shape[0]):
        t = durbin_conover(to_long(x[s]), dv="y", p_adjust=method).table
        for col, key in (("statistic", "statistic"), ("pvalue", "pvalue"), ("p_adj", "p_adj")):
            for a, e in zip(out[key][s], t[col], strict=True):
                assert close(a, e), (col, a, e)


def test_continuous_batch_equals_single_study_with_leading_shape():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(2, 3, 6, 3))               # leading shape (2, 3)
    out = batch.friedman_batch(x)
    assert out["statistic"].shape == (2, 3)
    for i, j in itertools.product(range(2), range(3)):
        assert close(out["exact_pvalue"][i, j], exact_friedman_pvalue(x[i, j])[0])
        assert close(out["statistic"][i, j], friedman(to_long(x[i, j]), dv="y",
                                                      exact=False).statistic)


def test_exact_distribution_by_enumeration():
    # independent check: enumerate all (k!)^b arrangements of 3 blocks x 3 with ties
    blocks = np.array([[1.0, 1.0, 2.0], [1.0, 2.0, 3.0], [5.0, 5.0, 5.0]])
    r = batch.ranks(blocks) / 2.0
    obs = ((r.sum(0) - 3 * 2) ** 2).sum()
    count = total = 0
    for perm in itertools.product(itertools.permutations(range(3)), repeat=3):
        sums = sum(r[i][list(p)] for i, p in enumerate(perm))
        count += ((sums - 6) ** 2).sum() >= obs - 1e-9
        total += 1
    p = batch.exact_pvalues(blocks[None])[0][0]
    assert p == pytest.approx(count / total, abs=1e-14)


def test_exact_lookup_builds_one_distribution_per_pattern():
    batch._DISTS.clear()
    rng = np.random.default_rng(0)
    x = rng.normal(size=(500, 10, 3))              # continuous: one tie pattern
    batch.exact_pvalues(x)
    assert len(batch._DISTS) == 1


def test_monte_carlo_fallback_is_named_and_close():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(3, 6, 4))
    exact = batch.exact_pvalues(x)[0]
    p, method = batch.exact_pvalues(x, max_cells=10, n_resamples=20_000, seed=2)
    assert method.startswith("monte carlo (n_resamples=20000, seed=2)")
    # 20,000 resamples: standard error <= 0.0036
    assert np.all(np.abs(p - exact) < 0.02)


def test_degenerate_cases_emit_no_warning():
    x = np.array([[[1.0, 1, 1], [2, 2, 2]], [[1, 2, 3], [1, 2, 3]]])
    out = batch.friedman_batch(x)
    c = batch.conover_batch(x)
    assert out["all_tied"].tolist() == [True, False]
    assert out["perfect"].tolist() == [False, True]
    assert out["pvalue"][0] == 1.0 and out["exact_pvalue"][0] == 1.0
    assert np.isinf(out["f_statistic"][1]) and out["f_pvalue"][1] == 0.0
    assert c["pvalue"][0].tolist() == [1.0, 1.0, 1.0]
    assert np.isinf(c["statistic"][1]).all()


@pytest.mark.parametrize("method", ["holm", "fdr_bh", "bonferroni"])
def test_adjust_batch_matches_statsmodels(method, statsmodels_without_gc):
    from statsmodels.stats.multitest import multipletests

    rng = np.random.default_rng(5)
    p = rng.uniform(size=(60, 6)) ** 3
    p[:5, :2] = p[:5, 2:4]                             # ties
    out = batch.adjust_batch(p, method)
    for row, adj in zip(p, out, strict=True):
        np.testing.assert_array_equal(adj, multipletests(row, method=method)[1])  # same floats


@pytest.mark.parametrize("method", ["holm", "fdr_bh", "bonferroni"])
def test_adjust_pvalues_edge_cases_are_statsmodels_floats(method, statsmodels_without_gc):
    # p-values on the step-up line p_i = 0.05 i / m (where p_adj lands on the level), ties,
    # 0 and 1, NaN, a family of one: the same floats as statsmodels, so "p_adj <= 0.05" is
    # decided identically
    from statsmodels.stats.multitest import multipletests

    from assistme_study.stats import adjust_pvalues

    families = [np.array([0.05 * i / m for i in range(1, m + 1)]) for m in range(2, 30)]
    families += [np.array([0.0, 1.0, 0.5, 0.5]), np.array([0.01, np.nan, 0.02]),
                 np.array([0.3]), np.array([1e-310, 1e-300, 0.04])]
    for p in families:
        np.testing.assert_array_equal(adjust_pvalues(p, method), multipletests(p, method=method)[1])
    assert adjust_pvalues(0.2, method).shape == ()
    assert float(adjust_pvalues(0.2, method)) == 0.2
    assert adjust_pvalues(np.empty(0), method).shape == (0,)


@pytest.mark.parametrize(("b", "k", "levels", "seed"), [(10, 4, 3, 0), (14, 4, 2, 1),
                                                         (5, 5, 3, 2), (2, 6, 3, 3)])
def test_exact_on_sorted_states_equals_the_single_study_enumeration(b, k, levels, seed):
    # the orbit (sorted-state) distributions against stats.exact_friedman_pvalue, which
    # enumerates the rank-sum convolution its own way; many ties, several patterns, studies
    # built in one batch (partial products shared) and alone (fresh caches) agree
    rng = np.random.default_rng(seed)
    x = rng.integers(0, levels, size=(4, b, k)).astype(float)
    batch._DISTS.clear()
    batch._SPACES.clear()
    together, method = batch.exact_pvalues(x)
    assert method == "exact"
    for s in range(x.shape[0]):
        ref, how = exact_friedman_pvalue(x[s], max_states=50_000_000)
        assert how.startswith("exact")
        batch._DISTS.clear()
        batch._SPACES.clear()
        alone = batch.exact_pvalues(x[s][None])[0][0]
        assert close(together[s], ref) and close(alone, ref), (s, together[s], alone, ref)
