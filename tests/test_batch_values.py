"""Property tests of the batched kernels' values against outside references.

Each test names its reference in its docstring: SciPy (``friedmanchisquare``, the F and t
distributions), scikit-posthocs (``posthoc_conover_friedman``), statsmodels
(``multipletests``) or brute-force enumeration of every within-block arrangement
(``tests/brute.py``). The data are small integers, so ties (and all-tied blocks) are common.
"""

import math
import warnings

import numpy as np
import pytest
import scikit_posthocs as sp
from brute import friedman_exact_p
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats

from assistme_study.stats import batch, conover_arrays, exact_friedman_pvalue, friedman_arrays

SETTINGS = settings(max_examples=30, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def studies(draw, min_b=2, max_b=8, min_k=3, max_k=5, max_s=4):
    """A (s, b, k) batch of integer-valued studies with 1-5 distinct values per block."""
    b = draw(st.integers(min_b, max_b))
    k = draw(st.integers(min_k, max_k))
    s = draw(st.integers(1, max_s))
    levels = draw(st.integers(2, 5))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    return rng.integers(0, levels, size=(s, b, k)).astype(float) * 1.5 + 10


def _informative(x) -> bool:
    """Not every block tied (SciPy's tie correction divides by zero there)."""
    return bool(np.any(x != x[:, :1]))


@SETTINGS
@given(studies())
def test_friedman_kernels_equal_scipy(x):
    """Reference: ``scipy.stats.friedmanchisquare`` (tie-corrected chi-square and its p);
    W = chi2 / (b (k - 1)); the Iman-Davenport F = (b - 1) chi2 / (b (k - 1) - chi2) with
    ``scipy.stats.f.sf`` on (k - 1, (b - 1)(k - 1)) df."""
    s, b, k = x.shape
    kern, bat = friedman_arrays(x), batch.friedman_batch(x, exact=False)
    for i in range(s):
        if not _informative(x[i]):
            for out in (kern, bat):
                assert out["statistic"][i] == 0.0 and out["pvalue"][i] == 1.0
                assert bool(out["all_tied"][i])
            continue
        ref = stats.friedmanchisquare(*x[i].T)
        chi2 = float(ref.statistic)
        w = chi2 / (b * (k - 1))
        df2 = (b - 1) * (k - 1)
        for out in (kern, bat):
            assert out["statistic"][i] == pytest.approx(chi2, rel=1e-10, abs=1e-12)
            assert out["pvalue"][i] == pytest.approx(ref.pvalue, rel=1e-9, abs=1e-15)
            assert out["kendall_w"][i] == pytest.approx(w, rel=1e-10, abs=1e-12)
            if math.isclose(w, 1.0, rel_tol=1e-12):
                assert math.isinf(out["f_statistic"][i]) and out["f_pvalue"][i] == 0.0
            else:
                f = (b - 1) * chi2 / (b * (k - 1) - chi2)
                assert out["f_statistic"][i] == pytest.approx(f, rel=1e-9, abs=1e-12)
                assert out["f_pvalue"][i] == pytest.approx(stats.f.sf(f, k - 1, df2),
                                                           rel=1e-8, abs=1e-15)


def _skp(x, method):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return sp.posthoc_conover_friedman(x, p_adjust=None if method == "none"
                                           else method).to_numpy()


@SETTINGS
@given(studies(max_k=4), st.sampled_from(["none", "holm", "bonferroni", "fdr_bh",
                                          "single-step"]))
def test_conover_kernels_equal_scikit_posthocs(x, method):
    """Reference: ``scikit_posthocs.posthoc_conover_friedman`` (p-values, and p-values
    adjusted with each method, single-step by the studentized range); the statistic
    checked through SciPy's t distribution, 2 t.sf(t, (b - 1)(k - 1)) = p."""
    s, b, k = x.shape
    kern = conover_arrays(x)
    bat = batch.conover_batch(x, p_adjust=method)
    i, j = np.triu_indices(k, 1)
    for n in range(s):
        if kern["degenerate"][n]:      # zero rank variance: scikit-posthocs gives 0/0
            assert np.all((kern["pvalue"][n] == 0) | (kern["pvalue"][n] == 1))
            continue
        p_none = _skp(x[n], "none")[i, j]
        np.testing.assert_allclose(kern["pvalue"][n], p_none, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(bat["pvalue"][n], p_none, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(2 * stats.t.sf(bat["statistic"][n], (b - 1) * (k - 1)),
                                   p_none, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(bat["p_adj"][n], _skp(x[n], method)[i, j], rtol=1e-6,
                                   atol=1e-9 if method == "single-step" else 1e-14)


p_values = st.lists(st.sampled_from([0.0, 1e-300, 0.001, 0.01, 0.0125, 0.02, 0.025, 0.04,
                                     0.05, 0.2, 0.5, 0.99, 1.0]) | st.floats(0, 1),
                    min_size=1, max_size=8)


@settings(max_examples=60, deadline=None)
@given(st.lists(p_values, min_size=1, max_size=4), st.sampled_from(["holm", "bonferroni",
                                                                     "fdr_bh", "none"]))
def test_adjust_batch_equals_statsmodels_row_by_row(families, method):
    """Reference: ``statsmodels.stats.multitest.multipletests`` (the same floats, so a p_adj
    on the level is decided identically); one family per row of the batch."""
    import gc

    from statsmodels.stats.multitest import multipletests

    m = max(len(f) for f in families)
    rows = [f + f[:1] * (m - len(f)) for f in families]       # equal length, repeats = ties
    p = np.array(rows)
    out = batch.adjust_batch(p, method)
    collect, gc.collect = gc.collect, lambda *a, **k: 0        # a collection changes no value
    try:
        for row, adj in zip(p, out, strict=True):
            ref = row if method == "none" else multipletests(row, method=method)[1]
            np.testing.assert_array_equal(adj, ref)
    finally:
        gc.collect = collect


@st.composite
def small_designs(draw):
    """Designs small enough to enumerate: k = 3 with b <= 6 (<= 46,656 arrangements) or
    k = 4 with b <= 3 (<= 13,824)."""
    k = draw(st.sampled_from([3, 4]))
    b = draw(st.integers(2, 6 if k == 3 else 3))
    s = draw(st.integers(1, 3))
    levels = draw(st.integers(2, 6))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    return rng.integers(0, levels, size=(s, b, k)).astype(float)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_designs())
def test_exact_p_lookup_equals_brute_force_enumeration(x):
    """Reference: the share of all (k!)^b within-block arrangements of the (average) ranks
    whose statistic reaches the observed one (``brute.friedman_exact_p``)."""
    p, method = batch.exact_pvalues(x)
    assert method == "exact"
    for n in range(x.shape[0]):
        ref = friedman_exact_p(x[n])
        assert p[n] == pytest.approx(ref, abs=1e-12)
        single, how = exact_friedman_pvalue(x[n])
        assert how.startswith("exact") and single == pytest.approx(ref, abs=1e-12)
