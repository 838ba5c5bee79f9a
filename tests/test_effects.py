"""Issue 9: tie resolution, notes per case, scale, exact paired tests, effect sizes, the
parametric alternative and alpha break points -- each against an independent computation
(scipy, pingouin, statsmodels, or a brute-force enumeration written here)."""

import itertools
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from clirun import run_cli
from frames import to_long
from scipy import stats as ss

import assistme_study as am
from assistme_study.errors import DataError, ParameterError
from assistme_study.stats import (
    _walsh_order_stats,
    conover_arrays,
    exact_friedman_pvalue,
    friedman_arrays,
    hodges_lehmann,
    resolve_ties,
    signed_rank_null,
)

DATA = Path(__file__).parents[1] / "data"


def frame(times, colls, conds=("NA", "RB", "ASC")):
    b, k = np.shape(times)
    return pd.DataFrame({
        "participant": np.repeat([f"p{i}" for i in range(b)], k),
        "condition": np.tile(list(conds), b),
        "time_s": np.ravel(times), "collisions": np.ravel(colls)})


# --------------------------------------------------------------------------- §4 ties
TIMES = np.array([[125.0, 125.0, 130.0], [110.0, 150.0, 140.0], [118.0, 142.0, 142.0],
                  [102.0, 145.0, 132.0], [120.0, 120.0, 121.0]])


def _write_log(path, times, starts):
    """A trial log: each trial sampled from its start time to start + duration."""
    lines = ["participant,condition,trial,t_s,contact"]
    conds = ["NA", "RB", "ASC"]
    for i, row in enumerate(times):
        for j, t in enumerate(row):
            t0, t = float(starts[i][j]), float(t)
            for ts in (t0, t0 + t / 2, t0 + t):
                lines.append(f"p{i},{conds[j]},1,{ts!r},0")
    path.write_text("\n".join(lines) + "\n")


def _typed(path, times):
    lines = ["participant,condition,time_s,collisions"]
    for i, row in enumerate(times):
        for j, t in enumerate(row):
            lines.append(f"p{i},{['NA', 'RB', 'ASC'][j]},{float(t)!r},0")
    path.write_text("\n".join(lines) + "\n")


def test_log_with_nonzero_start_gives_the_typed_tables_statistics(tmp_path):
    # a logger's clock does not start at 0; the durations are exact decimal differences of
    # the timestamps' text, so they are the typed numbers (float subtraction is not)
    starts = [[1000.1, 0.0, 2000.3], [17.7, 3.3, 0.9], [0.3, 1000.1, 2000.3],
              [5.5, 6.6, 7.7], [1000.1, 2000.3, 0.1]]
    _write_log(tmp_path / "log.csv", TIMES, starts)
    _typed(tmp_path / "typed.csv", TIMES)
    log = am.load_trials(tmp_path / "log.csv")
    typed = am.load_trials(tmp_path / "typed.csv")
    lw, tw = log.wide().to_numpy(), typed.wide().to_numpy()
    floats = np.array([[(float(s) + float(t)) - float(s) for s, t in zip(srow, trow, strict=True)]
                       for srow, trow in zip(starts, TIMES, strict=True)])
    assert not np.array_equal(floats, tw)      # float subtraction carries noise ...
    np.testing.assert_array_equal(lw, tw)      # ... the text's decimal difference does not
    a, b = am.analyse(log, metrics="time"), am.analyse(typed, metrics="time")
    fa, fb = a["time"].friedman, b["time"].friedman
    for key in ("statistic", "pvalue", "kendall_w", "f_statistic", "exact_pvalue"):
        assert getattr(fa, key) == getattr(fb, key), key
    pd.testing.assert_frame_equal(a["time"].posthoc.table, b["time"].posthoc.table)
    pd.testing.assert_frame_equal(a["time"].effects.table, b["time"].effects.table)
    assert fb.statistic == pytest.approx(ss.friedmanchisquare(*tw.T).statistic, rel=1e-12)


def test_fractional_alpha_scores_tie_as_the_exact_scores_do():
    # 100.1 + 0.1 * 1 = 100.19999999999999 in floating point, beside 100.2
    times = np.array([[100.1, 100.2, 130.0], [100.0, 140.0, 120.0], [90.0, 100.0, 95.0]])
    colls = np.array([[1, 0, 0], [0, 1, 2], [1, 0, 0]])
    s = times + 0.1 * colls
    assert s[0, 0] != s[0, 1]
    res = am.analyse(am.trials_from_frame(frame(times, colls)), alpha=0.1, metrics="score")
    exact = np.array([[100.2, 100.2, 130.0], [100.0, 140.1, 120.2], [90.1, 100.0, 95.0]])
    ref = ss.friedmanchisquare(*np.round(exact, 6).T)
    assert res["score"].friedman.statistic == pytest.approx(ref.statistic, rel=1e-12)


def test_batched_kernels_inherit_the_tie_resolution():
    rng = np.random.default_rng(3)
    x = rng.integers(0, 4, size=(40, 6, 3)).astype(float) * 1.1 + 100
    noisy = x * (1 + rng.choice([-1, 0, 1], size=x.shape) * 2e-16)
    assert not np.array_equal(noisy, x)
    a, b = friedman_arrays(x), friedman_arrays(noisy)
    for key in ("statistic", "kendall_w", "pvalue"):
        np.testing.assert_array_equal(a[key], b[key])
    np.testing.assert_array_equal(conover_arrays(x)["pvalue"], conover_arrays(noisy)["pvalue"])


def test_resolve_ties_groups_by_relative_tolerance():
    out = resolve_ties([[125.0, 124.99999999999989, 125.001, 0.0]])
    assert out[0, 0] == out[0, 1] != out[0, 2]
    assert out[0, 3] == 0.0
    big = resolve_ties([1e308, 1.7e308, -1.7e308])       # no overflow near the float range
    assert big.tolist() == [1e308, 1.7e308, -1.7e308]


# --------------------------------------------------------------------------- §6 notes
def test_all_tied_study_says_chi2_zero_not_w_one():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = am.analyse(am.trials_from_frame(frame(np.full((4, 3), 100.0),
                                                    np.zeros((4, 3)))), metrics="time")
    m = res["time"]
    assert (m.friedman.statistic, m.friedman.pvalue, m.friedman.exact_pvalue) == (0, 1, 1)
    text = " ".join(m.notes)
    assert "chi2 = 0, p = 1" in text
    assert "W = 1" not in text and "inf" not in text
    assert (m.posthoc.table["pvalue"] == 1).all()


def test_one_participant_f_is_null_and_the_note_says_so():
    res = am.analyse(am.trials_from_frame(frame([[100.0, 120.0, 110.0]], [[0, 1, 0]])),
                     metrics="time")
    f = res["time"].friedman
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert d["metrics"]["time"]["friedman"]["f_statistic"] is None
    assert f.exact_pvalue == 1.0                      # exactly 1, not 0.9999999999999999
    text = " ".join(res["time"].notes)
    assert "null" in text and "Kendall's W = 1" not in text


# --------------------------------------------------------------------------- §5 scale
def test_twelve_and_fifty_conditions_go_to_monte_carlo_without_building_k_factorial():
    rng = np.random.default_rng(0)
    for k in (12, 50):
        x = rng.normal(size=(3, k))
        p, method = exact_friedman_pvalue(x, n_resamples=200)
        assert method.startswith("monte carlo") and f"{k}!" in method
        assert 0 < p <= 1
    r = am.friedman(to_long(rng.normal(size=(3, 12))), dv="y", n_resamples=200)
    assert any("Monte Carlo" in n for n in r.notes)


def test_large_k_small_n_exact_where_feasible_matches_brute_force():
    x = np.array([[1.0, 2, 3, 4], [2, 1, 4, 3]])
    p, method = exact_friedman_pvalue(x)
    assert method.startswith("exact")
    perms = list(itertools.permutations(range(4)))
    r = ss.rankdata(x, axis=1)
    obs = (r.sum(0) ** 2).sum()
    hits = sum(((r[0][list(a)] + r[1][list(b)]) ** 2).sum() >= obs - 1e-9
               for a in perms for b in perms)
    assert p == pytest.approx(hits / 576)


def test_ten_thousand_blocks_use_monte_carlo_from_the_plan():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(10_000, 3)) + [0, 0.02, 0.04]
    p, method = exact_friedman_pvalue(x, n_resamples=2000, seed=4)
    assert method.startswith("monte carlo")
    # the chi-square approximation is excellent at this n: the MC p agrees within its SE
    chi = ss.friedmanchisquare(*x.T).pvalue
    assert abs(p - chi) < 4 * math.sqrt(chi * (1 - chi) / 2000) + 2e-3


def test_shapiro_above_5000_is_a_note_not_a_warning():
    rng = np.random.default_rng(2)
    x = rng.normal(100, 5, size=(5001, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = am.normality(to_long(x), dv="y")
    assert any("5000" in n for n in r.notes)


def test_values_near_the_float_range_analyse_without_overflow():
    times = np.array([[1e308, 1.5e308, 1.2e308], [1.1e308, 1.6e308, 1.3e308],
                      [0.9e308, 1.7e308, 1.0e308]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = am.analyse(am.trials_from_frame(frame(times, np.zeros((3, 3)))), alpha=0)
    d = res["time"].descriptives.set_index("condition")
    assert d.loc["RB", "mean"] == pytest.approx(1.6e308)
    assert np.isfinite(res["time"].effects.table[["hl_estimate", "ci_low"]].to_numpy()).all()


def test_score_overflow_is_one_error_naming_the_values():
    # counts are whole numbers up to 2**53 at ingestion: 10**15 collisions x alpha 1e308
    t = am.trials_from_frame(frame([[100.0, 120.0], [110.0, 130.0]], [[10**15, 0], [0, 0]],
                                   conds=("NA", "RB")))
    with pytest.raises(DataError, match=r"overflows.*1e\+308 x collisions 1000000000000000"):
        am.analyse(t, alpha=1e308)


# --------------------------------------------------------------------------- seeds and types
@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_bad_seed_is_named_on_exact_and_monte_carlo_paths(seed):
    x = np.random.default_rng(0).normal(size=(4, 3))
    for kwargs in ({}, {"max_states": 1}):
        with pytest.raises(ParameterError, match="seed"):
            exact_friedman_pvalue(x, seed=seed, **kwargs)
    t = am.load_trials(DATA / "paper_trials_long.csv")
    with pytest.raises(ParameterError, match="seed"):
        am.analyse(t, seed=seed)


@pytest.mark.parametrize(("call", "match"), [
    (lambda: am.analyse(None), "trials must be"),
    (lambda: am.friedman([1, 2, 3]), "DataFrame"),
    (lambda: am.durbin_conover("x"), "DataFrame"),
    (lambda: am.describe(None, dv="y"), "DataFrame"),
    (lambda: am.normality({"y": [1]}, dv="y"), "DataFrame"),
    (lambda: am.paired_effects(np.ones((3, 2))), "DataFrame"),
    (lambda: am.friedman(to_long(np.ones((3, 3))), dv=3), "dv must be"),
    (lambda: am.analyse(am.load_trials(DATA / "paper_trials_long.csv"), posthoc="dunn"),
     "posthoc must be"),
])
def test_wrong_types_raise_a_parameter_error_naming_the_argument(call, match):
    with pytest.raises(ParameterError, match=match):
        call()


def test_cli_rejects_negative_seed_in_one_line():
    r = run_cli("analyse", DATA / "paper_trials_long.csv", "--seed", "-1")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "seed" in r.stderr


# --------------------------------------------------------------------------- §1 effect sizes
def _walsh(d):
    d = np.asarray(d, float)
    return np.sort([(d[i] + d[j]) / 2 for i in range(d.size) for j in range(i, d.size)])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_hodges_lehmann_and_exact_interval_invert_scipys_wilcoxon(seed):
    rng = np.random.default_rng(seed)
    n = [7, 10, 15, 20][seed]
    d = np.round(rng.normal(1.0, 2.0, n), 3)
    d = d[np.unique(np.abs(d), return_index=True)[1]]        # distinct |d|, no zeros
    hl = hodges_lehmann(d)
    assert hl["hl_estimate"] == pytest.approx(np.median(_walsh(d)))
    assert hl["ci_method"] == "exact"
    # the exact interval is the set of shifts theta the exact signed-rank test does not
    # reject at 1 - level (Hollander & Wolfe 3.3): just inside accepted, just outside not
    alpha = 1 - hl["ci_level"]
    eps = 1e-7
    for theta, inside in ((hl["ci_low"] + eps, True), (hl["ci_high"] - eps, True),
                          (hl["ci_low"] - eps, False), (hl["ci_high"] + eps, False)):
        p = ss.wilcoxon(d - theta, method="exact").pvalue
        assert (p > alpha + 1e-12) == inside, (theta, p, alpha)
    assert 0.95 <= hl["ci_level"] < 0.97


def test_interval_level_at_four_pairs_is_the_attainable_one():
    hl = hodges_lehmann([1.0, 2.5, 4.0, 7.0])
    assert hl["ci_level"] == pytest.approx(1 - 2 / 2**4)
    assert (hl["ci_low"], hl["ci_high"]) == (1.0, 7.0)


@pytest.mark.parametrize("rounding", [None, 1])
def test_walsh_order_statistics_of_large_n_match_the_full_sort(rounding):
    rng = np.random.default_rng(7)
    u = rng.normal(size=2500)
    if rounding is not None:
        u = np.round(u, rounding)           # few distinct values: the weighted path
    i, j = np.triu_indices(u.size)
    w = np.sort(u[i] / 2 + u[j] / 2)
    ks = [1, 17, w.size // 2, w.size // 2 + 1, w.size - 3, w.size]
    assert _walsh_order_stats(u, ks) == [float(w[k - 1]) for k in ks]


def test_rank_biserial_and_cles_agree_with_pingouin():
    import pingouin as pg

    rng = np.random.default_rng(11)
    x = np.round(rng.normal(size=(12, 3)) + [0, 0.8, 0.3], 2)
    eff = am.paired_effects(to_long(x), dv="y").table
    for row, (i, j) in zip(eff.to_dict(orient="records"), itertools.combinations(range(3), 2),
                           strict=True):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = pg.wilcoxon(x[:, i], x[:, j])
        assert row["rank_biserial"] == pytest.approx(float(ref["RBC"].iloc[0]), abs=1e-12)
        assert row["cles"] == pytest.approx(float(ref["CLES"].iloc[0]), abs=1e-12)
        assert row["median_difference"] == pytest.approx(np.median(x[:, i] - x[:, j]))
        assert row["hl_estimate"] == pytest.approx(np.median(_walsh(x[:, i] - x[:, j])))


def test_effects_json_keys():
    res = am.analyse(am.load_trials(DATA / "paper_trials_long.csv"))
    eff = res.to_dict()["metrics"]["score"]["effects"]
    assert set(eff[0]) >= {"a", "b", "hl_estimate", "ci_low", "ci_high", "ci_level",
                           "rank_biserial", "cles", "n"}
    # paper data: every participant is faster under NA than RB
    assert eff[0]["a"] == "NA" and eff[0]["rank_biserial"] == -1.0
    assert any("1 - 2/2^4 = 0.875" in n for n in res["score"].notes)


# --------------------------------------------------------------------------- §2 exact tests
def _brute_signed_rank_p(d):
    d = d[d != 0]
    r = ss.rankdata(np.abs(d))
    obs = r[d > 0].sum()
    sums = [sum(r[list(s)]) for m in range(d.size + 1)
            for s in itertools.combinations(range(d.size), m)]
    sums = np.array(sums)
    le, ge = (sums <= obs + 1e-9).mean(), (sums >= obs - 1e-9).mean()
    return min(1.0, 2 * min(le, ge))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_wilcoxon_exact_matches_scipy_without_ties_and_enumeration_with_ties(seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(9, 3)) + [0, 0.9, 0.4]
    ph = am.paired_posthoc(to_long(x), dv="y", method="wilcoxon-exact")
    for row, (i, j) in zip(ph.table.to_dict(orient="records"),
                           itertools.combinations(range(3), 2), strict=True):
        ref = ss.wilcoxon(x[:, i], x[:, j], method="exact")
        assert row["pvalue"] == pytest.approx(ref.pvalue, rel=1e-12)
    xt = rng.integers(0, 4, size=(10, 2)).astype(float)      # ties and zeros
    ph = am.paired_posthoc(to_long(xt), dv="y", method="wilcoxon-exact")
    assert ph.table["pvalue"].iloc[0] == pytest.approx(_brute_signed_rank_p(xt[:, 0] - xt[:, 1]))


def test_signed_rank_null_is_the_subset_sum_distribution():
    r = np.array([2, 3, 3, 8])
    dist = signed_rank_null(r)
    counts = np.zeros(r.sum() + 1)
    for m in range(5):
        for s in itertools.combinations(r, m):
            counts[sum(s)] += 1
    np.testing.assert_allclose(dist, counts / 16)


def test_sign_flip_enumerates_all_flips_and_is_seeded_above_twenty():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(8, 2)) + [0, 0.7]
    d = x[:, 0] - x[:, 1]
    flips = np.array(list(itertools.product([1, -1], repeat=8)))
    means = (flips * d).mean(axis=1)
    ref = min(1.0, 2 * min((means <= d.mean() + 1e-12).mean(), (means >= d.mean() - 1e-12).mean()))
    ph = am.paired_posthoc(to_long(x), dv="y", method="sign-flip")
    assert ph.table["pvalue"].iloc[0] == pytest.approx(ref)
    sp = ss.permutation_test((x[:, 0], x[:, 1]), lambda a, b, axis: np.mean(a - b, axis=axis),
                             permutation_type="samples", n_resamples=np.inf, vectorized=True)
    assert ph.table["pvalue"].iloc[0] == pytest.approx(sp.pvalue, rel=1e-12)
    big = rng.normal(size=(25, 2))
    p1 = am.paired_posthoc(to_long(big), dv="y", method="sign-flip", seed=3, n_resamples=999)
    p2 = am.paired_posthoc(to_long(big), dv="y", method="sign-flip", seed=3, n_resamples=999)
    assert p1.table["pvalue"].tolist() == p2.table["pvalue"].tolist()
    assert any("Monte Carlo" in n for n in p1.notes)


def test_exact_tests_say_when_the_level_is_unreachable():
    t = am.load_trials(DATA / "paper_trials_long.csv")
    for method in ("wilcoxon-exact", "sign-flip"):
        res = am.analyse(t, posthoc=method, metrics="score")
        assert res["score"].posthoc.method == method
        assert (res["score"].posthoc.table["pvalue"] == 0.125).all()
        assert any("2/2^4 = 0.125" in n and "per pair: NA-RB 4; NA-ASC 4; RB-ASC 4;" in n
                   and "at this n no pair can reach p < 0.05" in n and "whatever" not in n
                   for n in res["score"].notes)
    with pytest.raises(ParameterError, match="single-step"):
        am.analyse(t, posthoc="sign-flip", p_adjust="single-step")


def test_parametric_alternative_matches_statsmodels_and_scipy():
    from statsmodels.stats.anova import AnovaRM

    rng = np.random.default_rng(8)
    x = rng.normal(10, 1, size=(12, 3)) + [0, 0.8, 0.3] + rng.normal(0, 2, (12, 1))
    long = to_long(x)
    r = am.parametric_alternative(long, dv="y")
    ref = AnovaRM(long.astype({"condition": str}), "y", "participant", ["condition"]).fit()
    row = ref.anova_table.iloc[0]
    assert r.anova["F"].iloc[0] == pytest.approx(row["F Value"], rel=1e-9)
    assert r.anova["pvalue"].iloc[0] == pytest.approx(row["Pr > F"], rel=1e-9)
    t = ss.ttest_rel(x[:, 0], x[:, 1])
    assert r.pairwise.table["statistic"].iloc[0] == pytest.approx(t.statistic, rel=1e-12)
    assert r.pairwise.table["pvalue"].iloc[0] == pytest.approx(t.pvalue, rel=1e-12)


def test_parametric_alternative_only_when_residuals_and_differences_are_normal():
    rng = np.random.default_rng(9)
    x = np.round(rng.normal(100, 5, size=(15, 3)) + [0, 3, 6], 1)
    t = am.trials_from_frame(frame(x, np.zeros((15, 3))))
    res = am.analyse(t, metrics="time")
    assert (res["time"].parametric_checks["normal"] == True).all()  # noqa: E712
    assert res["time"].parametric is not None
    assert res.to_dict()["metrics"]["time"]["parametric"]["rm_anova"]["df1"] == 2
    # the paper's collisions: 0/1 differences, Shapiro-Wilk rejects (scipy, here)
    paper = am.analyse(am.load_trials(DATA / "paper_trials_long.csv"), metrics="collisions")
    c = am.load_trials(DATA / "paper_trials_long.csv").wide("collisions").to_numpy()
    assert ss.shapiro(c[:, 0] - c[:, 1]).pvalue < 0.05
    assert paper["collisions"].parametric is None


# --------------------------------------------------------------------------- §3 break points
def test_alpha_breakpoints_match_a_fine_grid():
    t = am.load_trials(DATA / "paper_trials_long.csv")
    bp = am.alpha_breakpoints(t)
    # crossing points computed here from the raw table: t_i + a c_i = t_j + a c_j
    T, C = t.wide("time_s").to_numpy(), t.wide("collisions").to_numpy()
    cross = set()
    for row_t, row_c in zip(T, C, strict=True):
        for i, j in itertools.combinations(range(3), 2):
            if row_c[i] != row_c[j]:
                a = (row_t[j] - row_t[i]) / (row_c[i] - row_c[j])
                if a >= 0:
                    cross.add(round(a, 9))
    points = bp.loc[bp["alpha_from"] == bp["alpha_to"], "alpha_from"].round(9).tolist()
    assert points == sorted(cross)
    for a in np.linspace(0, 60, 241):
        s = T + a * C
        ref = ss.friedmanchisquare(*np.round(s, 9).T).statistic
        hit = bp[((bp["alpha_from"] < a) & (a < bp["alpha_to"]))
                 | ((bp["alpha_from"] == a) & (bp["alpha_to"] == a))
                 | ((bp["alpha_from"] == 0) & (a == 0))]
        assert len(hit) >= 1
        assert hit["statistic"].iloc[0] == pytest.approx(ref, rel=1e-9), a


def test_sensitivity_auto_in_json_and_the_range_sentence():
    r = run_cli("analyse", DATA / "paper_trials_long.csv", "--sensitivity", "auto",
                "--format", "json", "--metric", "score")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    rows = d["sensitivity"]
    assert set(rows[0]) == {"alpha_from", "alpha_to", "statistic", "pvalue", "exact_pvalue",
                            "kendall_w"}
    assert rows[-1]["alpha_to"] == "inf"
    from assistme_study.analysis import sensitivity_notes

    notes = sensitivity_notes(am.alpha_breakpoints(am.load_trials(DATA / "paper_trials_long.csv")))
    assert any("chi-square p < 0.05 for alpha in [0, 17) only" in n for n in notes)


def test_unattainable_level_with_ties_is_not_reported_as_95_percent():
    # a zero among 3 differences: the widest interval, at the level of 3 untied pairs
    hl = hodges_lehmann([-1.0, -2.0, 0.0])
    assert hl["ci_method"] == "exact conditional (ties or zeros)"
    assert (hl["ci_low"], hl["ci_high"]) == (-2.0, 0.0)
    assert hl["ci_level"] == pytest.approx(1 - 2 / 2**3)
    hl = hodges_lehmann([-1.0, -2.0, -2.0])          # ties: 0 is outside in 2 of 8 patterns
    assert hl["ci_level"] == pytest.approx(1 - 2 / 8)


def test_all_zero_differences_get_their_own_note():
    x = np.full((4, 2), 7.0)
    ph = am.paired_posthoc(to_long(x), dv="y", method="wilcoxon-exact")
    assert (ph.table["pvalue"] == 1).all()
    assert any("every paired difference is zero" in n for n in ph.notes)
    assert not any("cannot be below" in n for n in ph.notes)


def test_cli_text_labels_the_exact_test_the_effects_and_the_alpha_range():
    r = run_cli("analyse", DATA / "paper_trials_long.csv", "--posthoc", "wilcoxon-exact",
                "--sensitivity", "auto", "--metric", "score")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "exact Wilcoxon signed-rank pairwise" in out
    assert "paired effect sizes" in out
    assert "2/2^4 = 0.125" in out
    assert "for alpha in [0, 17) only" in out
    assert r.stderr == ""
