"""Friedman, Kendall's W, Iman-Davenport, exact p and Durbin-Conover against published oracles
and against scipy / pingouin / scikit-posthocs on random data."""

import itertools
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from frames import to_long
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy import stats as ss

import assistme_study as am
from assistme_study.errors import DataError, ParameterError
from assistme_study.stats import (
    exact_friedman_pvalue,
    friedman_arrays,
    tukey_hinges,
)

ORACLES = Path(__file__).parent / "reference" / "oracles"
EXPECTED = json.loads((ORACLES / "expected_values.json").read_text())
DATASETS = ["sachs_6x6", "realstat_10x3", "skp_df_bn_3x7", "pingouin_wine_12x3"]


def load(name):
    wide = pd.read_csv(ORACLES / EXPECTED[name]["csv"], dtype={"block": str})
    conds = [c for c in wide.columns if c != "block"]
    long = wide.melt(id_vars="block", var_name="condition", value_name="y")
    long["condition"] = pd.Categorical(long["condition"], categories=conds, ordered=True)
    return wide[conds].to_numpy(float), long, conds


# --------------------------------------------------------------------------- published oracles
@pytest.mark.parametrize("name", DATASETS)
def test_friedman_matches_r(name):
    # R: friedman.test(); values in expected_values.json "friedman_R"
    _, long, _ = load(name)
    ref = EXPECTED[name]["computed"]["friedman_R"]
    r = am.friedman(long, dv="y", subject="block")
    assert r.statistic == pytest.approx(ref["chi2"], rel=1e-12)
    assert r.df == ref["df"]
    assert r.pvalue == pytest.approx(ref["p"], rel=1e-10)


@pytest.mark.parametrize("name", DATASETS)
def test_kendall_w_is_tie_corrected(name):
    # pingouin.friedman W; DescTools::KendallW(t(x), correct=TRUE)
    _, long, _ = load(name)
    ref = EXPECTED[name]["computed"]["kendall_W_tiecorr"]
    assert am.friedman(long, dv="y", subject="block").kendall_w == pytest.approx(ref, rel=1e-12)


def test_pingouin_wine_published_values():
    # pingouin tests/test_nonparametric.py::test_friedman: Q = 2, p = 0.3678794, W = 0.08333333
    _, long, _ = load("pingouin_wine_12x3")
    r = am.friedman(long, dv="y", subject="block")
    assert r.statistic == pytest.approx(2.0)
    assert r.pvalue == pytest.approx(0.3678794, abs=1e-7)
    assert r.kendall_w == pytest.approx(0.08333333, abs=1e-8)


@pytest.mark.parametrize("name", DATASETS)
def test_iman_davenport_integer_df(name):
    # PMCMRplus::friedmanTest(dist = "FDist"): F on (k-1, (b-1)(k-1)) df, not pingouin's
    _, long, _ = load(name)
    ref = EXPECTED[name]["computed"]["iman_davenport_F(PMCMRplus friedmanTest dist=FDist)"]
    r = am.friedman(long, dv="y", subject="block")
    assert r.f_statistic == pytest.approx(ref["F"], rel=1e-12)
    assert (r.f_df1, r.f_df2) == (ref["df1"], ref["df2"])
    assert r.f_pvalue == pytest.approx(ref["p"], rel=1e-10)


@pytest.mark.parametrize("name", DATASETS)
@pytest.mark.parametrize(("method", "key"), [
    ("none", "conover_p_none"),
    ("holm", "conover_p_holm"),
    ("bonferroni", "conover_p_bonferroni"),
    ("single-step", "conover_p_singlestep_ptukey_dfInf(PMCMRplus default)"),
])
def test_conover_matches_pmcmrplus(name, method, key):
    # jamovi calcDurbin == PMCMRplus::frdAllPairsConoverTest / durbinAllPairsTest
    _, long, conds = load(name)
    comp = EXPECTED[name]["computed"]
    res = am.durbin_conover(long, dv="y", subject="block", p_adjust=method)
    t = res.table
    pairs = [f"{a}-{b}" for a, b in zip(t["a"], t["b"], strict=True)]
    assert pairs == comp["conover_pairs_order"]
    assert t["df"].unique().tolist() == [comp["conover_df"]]
    np.testing.assert_allclose(
        t["statistic"], comp["conover_t_none(jmv calcDurbin = PMCMRplus durbinAllPairs/"
                             "frdAllPairsConover)"], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(t["pvalue"], comp["conover_p_none"], rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(t["p_adj"], comp[key], rtol=1e-8, atol=1e-15)


def test_conover_sachs_published_jamovi_values():
    # jamovi/jmv tests/testthat/testanovarmnp.R @cf04eb0, printed to 7 digits
    _, long, _ = load("sachs_6x6")
    pub = EXPECTED["sachs_6x6"]["published"]
    t = am.durbin_conover(long, dv="y", subject="block").table
    np.testing.assert_allclose(t["statistic"], pub["t"], rtol=0, atol=5e-7)
    np.testing.assert_allclose(t["pvalue"], pub["p_none"], rtol=1e-5)
    holm = am.durbin_conover(long, dv="y", subject="block", p_adjust="holm").table
    np.testing.assert_allclose(holm["p_adj"], pub["p_holm"], rtol=1e-5)


def test_conover_realstat_published_jamovi_values():
    # jamovi/jmv tests/testthat/testanovarmnp.R: t = 2.5, 0.5, 2.0; p = .0223, .6231, .0608
    _, long, _ = load("realstat_10x3")
    t = am.durbin_conover(long, dv="y", subject="block").table
    np.testing.assert_allclose(t["statistic"], [2.5, 0.5, 2.0], rtol=1e-12)
    np.testing.assert_allclose(t["pvalue"], [0.02230802, 0.62313246, 0.06082147], atol=5e-9)


def test_conover_skp_df_bn_published_values():
    # scikit-posthocs tests/test_posthocs.py::test_posthoc_conover_friedman (df_bn, 3 x 7)
    _, long, conds = load("skp_df_bn_3x7")
    pub = EXPECTED["skp_df_bn_3x7"]["published"]
    m = am.durbin_conover(long, dv="y", subject="block").matrix("pvalue")
    ss_m = am.durbin_conover(long, dv="y", subject="block",
                             p_adjust="single-step").matrix("p_adj")
    for i, row in enumerate(pub["conover_p_none_lower_triangle_rows"], start=1):
        for j, v in enumerate(row):
            assert m.iloc[i, j] == pytest.approx(v, abs=5e-7)
    for i, row in enumerate(pub["conover_single_step_lower_triangle_rows"], start=1):
        for j, v in enumerate(row):
            assert ss_m.iloc[i, j] == pytest.approx(v, abs=5e-7)


# --------------------------------------------------------------------------- cross-implementation
blocks = st.integers(2, 9).flatmap(
    lambda b: st.integers(2, 6).flatmap(
        lambda k: st.lists(st.lists(st.integers(0, 4), min_size=k, max_size=k),
                           min_size=b, max_size=b)))


def _informative(x):
    """Neither 0/0 (every block tied) nor W = 1: the cases where the references agree."""
    out = friedman_arrays(x)
    return not bool(out["all_tied"]) and not bool(out["perfect"])


# scipy's Friedman test needs k >= 3
blocks3 = st.integers(2, 9).flatmap(
    lambda b: st.integers(3, 6).flatmap(
        lambda k: st.lists(st.lists(st.integers(0, 4), min_size=k, max_size=k),
                           min_size=b, max_size=b)))


def _run_counting(check, strategy, max_examples):
    """Run the property ``check`` under hypothesis; return (examples tried, examples that
    reached the final assertion). Degenerate examples are rejected with ``assume`` (they
    do not count towards ``max_examples``), never by an early ``return``."""
    seen = {"tried": 0, "checked": 0}

    @settings(max_examples=max_examples, deadline=None, database=None,
              suppress_health_check=[HealthCheck.filter_too_much])
    @given(strategy)
    def run(rows):
        seen["tried"] += 1
        check(np.array(rows, dtype=float))
        seen["checked"] += 1

    run()
    return seen["tried"], seen["checked"]


def test_friedman_agrees_with_scipy_and_pingouin():
    # random small integers: many ties, within and across blocks
    import pingouin as pg

    def check(x):
        assume(_informative(x))  # degenerate cases are tested separately below
        r = am.friedman(to_long(x), dv="y", exact=False)
        sp = ss.friedmanchisquare(*x.T)
        assert r.statistic == pytest.approx(sp.statistic, rel=1e-10, abs=1e-10)
        assert r.pvalue == pytest.approx(sp.pvalue, rel=1e-10, abs=1e-12)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pingouin's own deprecation chatter
            pgr = pg.friedman(to_long(x), dv="y", within="condition", subject="participant")
        assert r.statistic == pytest.approx(float(pgr["Q"].iloc[0]), rel=1e-10, abs=1e-10)
        assert r.kendall_w == pytest.approx(float(pgr["W"].iloc[0]), rel=1e-10, abs=1e-10)

    tried, checked = _run_counting(check, blocks3, 60)
    assert checked == 60 and checked >= 0.7 * tried  # most examples reach the comparison


def test_conover_agrees_with_scikit_posthocs(statsmodels_without_gc):
    import scikit_posthocs as sp

    def check(x):
        assume(_informative(x))
        res = am.durbin_conover(to_long(x), dv="y")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = sp.posthoc_conover_friedman(x)  # columns 0..k-1 in order
        mine = res.matrix("pvalue").to_numpy()
        np.testing.assert_allclose(mine, ref.to_numpy(), rtol=1e-10, atol=1e-12)
        holm = am.durbin_conover(to_long(x), dv="y", p_adjust="holm").matrix("p_adj")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref_h = sp.posthoc_conover_friedman(x, p_adjust="holm").to_numpy()
        np.testing.assert_allclose(holm.to_numpy(), ref_h, rtol=1e-10, atol=1e-12)

    tried, checked = _run_counting(check, blocks, 60)
    assert checked == 60 and checked >= 0.7 * tried


@settings(max_examples=30, deadline=None)
@given(blocks, st.randoms(use_true_random=False))
def test_relabelling_conditions_leaves_friedman_unchanged(rows, rnd):
    x = np.array(rows, dtype=float)
    perm = list(range(x.shape[1]))
    rnd.shuffle(perm)
    a = friedman_arrays(x)
    b = friedman_arrays(x[:, perm])
    assert float(a["statistic"]) == pytest.approx(float(b["statistic"]), abs=1e-12)


def test_batch_kernel_matches_single_calls():
    rng = np.random.default_rng(1)
    x = rng.integers(0, 5, size=(50, 6, 3)).astype(float)
    batch = friedman_arrays(x)["statistic"]
    single = [friedman_arrays(v)["statistic"] for v in x]
    np.testing.assert_allclose(batch, single)


# --------------------------------------------------------------------------- exact p-value
def _brute_force_p(x):
    b, k = x.shape
    r = ss.rankdata(x, axis=1)
    obs = (r.sum(0) ** 2).sum()
    perms = list(itertools.permutations(range(k)))
    hits = 0
    total = 0
    for choice in itertools.product(perms, repeat=b):
        s = sum(r[i][list(p)] for i, p in enumerate(choice))
        hits += (s**2).sum() >= obs - 1e-9
        total += 1
    return hits / total


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exact_pvalue_equals_brute_force_enumeration(seed):
    x = np.random.default_rng(seed).integers(0, 3, size=(4, 3)).astype(float)  # with ties
    p, method = exact_friedman_pvalue(x)
    assert method.startswith("exact")
    assert p == pytest.approx(_brute_force_p(x), abs=1e-12)


def test_exact_pvalue_perfect_agreement_is_k_factorial_over_total():
    # all 4 blocks rank 3 conditions alike: 3! of the (3!)^4 arrangements are as extreme
    x = np.array([[1, 3, 2]] * 4, dtype=float)
    p, _ = exact_friedman_pvalue(x)
    assert p == pytest.approx(6 / 1296)


def test_monte_carlo_pvalue_is_seeded_and_close():
    # Monte Carlo forced (max_states=10) on a design small enough to enumerate by brute
    # force (3!^5 = 7,776 arrangements): the estimate is compared with the exact value
    x = np.random.default_rng(5).normal(size=(5, 3)) + np.arange(3) * 0.4
    p1, m1 = exact_friedman_pvalue(x, max_states=10, n_resamples=4000, seed=3)
    p2, _ = exact_friedman_pvalue(x, max_states=10, n_resamples=4000, seed=3)
    assert m1.startswith("monte carlo")
    assert p1 == p2
    p_exact = _brute_force_p(x)
    assert 0.05 < p_exact < 0.95  # not a p-value every estimate gets right
    p_enum, m = exact_friedman_pvalue(x)
    assert m.startswith("exact") and p_enum == pytest.approx(p_exact, abs=1e-12)
    se = math.sqrt(p_exact * (1 - p_exact) / 4000)
    assert abs(p1 - p_exact) < 4 * se


# --------------------------------------------------------------------------- degenerate cases
def test_perfect_agreement_is_reported_as_inf_without_warning():
    x = np.array([[1, 3, 2], [2, 9, 4], [0, 5, 1], [1, 7, 3]], dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = am.friedman(to_long(x), dv="y")
        ph = am.durbin_conover(to_long(x), dv="y", p_adjust="holm")
    assert f.kendall_w == 1.0
    assert math.isinf(f.f_statistic)
    assert f.f_pvalue == 0.0
    assert any("Kendall's W = 1" in n for n in f.notes)
    assert np.isinf(ph.table["statistic"]).all()
    assert (ph.table["pvalue"] == 0).all()
    assert any("degenerate" in n for n in ph.notes)


def test_perfect_agreement_with_pair_tied_everywhere():
    # conditions 0 and 1 tied in every block; the third always larger
    x = np.array([[1, 1, 5], [2, 2, 3], [0, 0, 4]], dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t = am.durbin_conover(to_long(x), dv="y").table
    assert t["statistic"].tolist() == [0.0, math.inf, math.inf]
    assert t["pvalue"].tolist() == [1.0, 0.0, 0.0]


def test_all_tied_blocks_give_zero_statistic_and_unit_p():
    x = np.ones((4, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = am.friedman(to_long(x), dv="y")
    assert (f.statistic, f.pvalue, f.kendall_w) == (0.0, 1.0, 0.0)
    assert f.exact_pvalue == pytest.approx(1.0)
    assert any("tied" in n for n in f.notes)


def test_single_step_of_infinite_statistic_is_zero():
    x = np.array([[1, 3, 2]] * 4, dtype=float)
    t = am.durbin_conover(to_long(x), dv="y", p_adjust="single-step").table
    assert (t["p_adj"] == 0).all()


def test_incomplete_blocks_are_dropped_and_named():
    long = to_long(np.arange(12, dtype=float).reshape(4, 3))
    long = long.drop(index=4)  # participant 1 misses c1
    f = am.friedman(long, dv="y")
    assert f.n == 3
    assert any("dropped listwise: 1" in n for n in f.notes)


# --------------------------------------------------------------------------- normality
def test_normality_not_computable_for_n_below_three():
    df = to_long(np.array([[1.0, 2.0], [2.0, 4.0]]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = am.normality(df, dv="y")
    assert res.table["normal"].tolist() == ["not computable"] * 2
    assert any("n = 2 < 3" in n for n in res.notes)


def test_normality_not_computable_for_constant_values():
    df = to_long(np.array([[1.0, 2.0], [1.0, 4.0], [1.0, 5.0]]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = am.normality(df, dv="y")
    assert res.table["normal"].iloc[0] == "not computable"
    assert any("all 3 values equal" in n for n in res.notes)


def test_tukey_hinges_differ_from_type7_quartiles():
    # RB scores of the paper: hinges 142 / 160 (no outlier), type-7 quartiles 142 / 151.5
    assert tukey_hinges([143, 142, 142, 177]) == (142.0, 160.0)
    assert tukey_hinges([1, 2, 3, 4, 5]) == (2.0, 4.0)


def test_quantile_fences_flag_the_rb_value():
    df = pd.DataFrame({"condition": ["RB"] * 4, "y": [143.0, 142, 142, 177]})
    assert am.normality(df, dv="y").table["outliers"].iloc[0] == []
    assert am.normality(df, dv="y", outlier_rule="quantile").table["outliers"].iloc[0] == [177.0]


def test_skewness_and_standard_error():
    x = np.array([111.0, 130, 102, 115])
    df = pd.DataFrame({"condition": ["NA"] * 4, "y": x})
    row = am.normality(df, dv="y").table.iloc[0]
    assert row["skewness"] == pytest.approx(ss.skew(x, bias=False))
    assert row["skewness_se"] == pytest.approx(math.sqrt(6 * 4 * 3 / (2 * 5 * 7)))


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"outlier_rule": "iqr"}, "outlier_rule"),
    ({"alpha": 1.5}, "alpha"),
    ({"skew_limit": 0}, "skew_limit"),
])
def test_normality_rejects_bad_parameters(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        am.normality(to_long(np.ones((3, 3))), dv="y", **kwargs)


def test_bad_p_adjust_is_named():
    with pytest.raises(ParameterError, match="p_adjust"):
        am.durbin_conover(to_long(np.eye(3)), dv="y", p_adjust="tukey")


def test_posthoc_needs_two_blocks():
    with pytest.raises(DataError, match="at least 2 complete blocks"):
        am.durbin_conover(to_long(np.array([[1.0, 2.0, 3.0]])), dv="y")


def test_underflowing_p_is_not_called_degenerate():
    from assistme_study.report.tables import markdown_table

    x = np.tile([1.0, 2.0, 3.0], (800, 1))
    x[0] = [3.0, 2.0, 1.0]  # one block disagrees: W < 1, the test is not degenerate
    f = am.friedman(to_long(x), dv="y", exact=False)
    assert f.pvalue == 0.0 and math.isfinite(f.f_statistic)
    text = markdown_table(f.to_frame())
    assert "< 1e-300" in text and "degenerate" not in text
