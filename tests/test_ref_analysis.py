"""The analysis options end to end, against scipy, statsmodels, scikit-posthocs and numpy.

Each option of ``am.analyse`` / ``assistme-study analyse`` (``p_adjust``, ``outlier_rule``,
``conditions``, ``seed``, ``metrics``) is checked against a value computed here from the raw
trial table by a library or a few lines of numpy — not against the package's own output. The
study below is not the paper's: its Conover tests are not degenerate, so every adjustment
method gives different numbers.
"""

from __future__ import annotations

import json
import math
import warnings
from functools import cache
from io import StringIO
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from clirun import run_cli
from scipy import stats as ss

import assistme_study as am
from assistme_study.cli import cli

ROOT = Path(__file__).parents[1]
PAPER = ROOT / "data" / "paper_trials_long.csv"
CONDS = ["NA", "RB", "ASC"]
METHODS = ["none", "holm", "bonferroni", "fdr_bh", "single-step"]

# 8 participants x 3 conditions, drawn once (numpy default_rng(7)) and written out here
STUDY = """participant,condition,time_s,collisions
P1,NA,117.7,1
P1,RB,123.9,1
P1,ASC,134.1,0
P2,NA,114.4,0
P2,RB,124.0,0
P2,ASC,116.8,0
P3,NA,100.1,2
P3,RB,115.1,0
P3,ASC,113.7,0
P4,NA,90.9,2
P4,RB,112.7,0
P4,ASC,121.8,0
P5,NA,118.1,1
P5,RB,129.5,0
P5,ASC,114.5,1
P6,NA,105.9,1
P6,RB,125.9,0
P6,ASC,106.4,0
P7,NA,110.3,1
P7,RB,132.4,1
P7,ASC,134.1,0
P8,NA,111.4,1
P8,RB,111.9,0
P8,ASC,114.8,0
"""
RAW = pd.read_csv(StringIO(STUDY), keep_default_na=False)  # "NA" is a condition


@pytest.fixture(scope="module")
def study_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("study") / "study.csv"
    path.write_text(STUDY)
    return path


def wide(raw: pd.DataFrame, metric: str, alpha: float = 5.0, conds=CONDS) -> np.ndarray:
    """Blocks x conditions of one metric, computed from the raw table (s = t + alpha·c)."""
    df = raw.assign(score=raw["time_s"] + alpha * raw["collisions"], time=raw["time_s"])
    return df.pivot(index="participant", columns="condition", values=metric)[conds].to_numpy(
        float)


def reference_p_adj(x: np.ndarray, method: str) -> np.ndarray:
    """Adjusted Conover p-values of the pairs (0,1), (0,2), (1,2), ... from scikit-posthocs
    (the unadjusted p and single-step) and statsmodels ``multipletests`` (the others)."""
    import scikit_posthocs as sp
    from statsmodels.stats.multitest import multipletests

    i, j = np.triu_indices(x.shape[1], 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scikit-posthocs' own deprecation chatter
        raw = sp.posthoc_conover_friedman(x).to_numpy()[i, j]
        if method == "none":
            return raw
        if method == "single-step":
            return sp.posthoc_conover_friedman(x, p_adjust="single-step").to_numpy()[i, j]
        via_sp = sp.posthoc_conover_friedman(x, p_adjust=method).to_numpy()[i, j]
    via_sm = multipletests(raw, method=method)[1]
    np.testing.assert_allclose(via_sp, via_sm, rtol=1e-12)  # the two references agree
    return via_sm


@cache
def reference(metric: str, method: str, conds: tuple = tuple(CONDS)) -> np.ndarray:
    """:func:`reference_p_adj` of one metric of ``STUDY`` (cached)."""
    return reference_p_adj(wide(RAW, metric, conds=list(conds)), method)


def test_study_is_informative_for_every_method():
    # the adjustments differ from each other on this study (a test that ignored p_adjust
    # would not pass the comparisons below)
    refs = {m: reference("score", m) for m in METHODS}
    for a in METHODS:
        for b in METHODS:
            if a < b:
                assert not np.allclose(refs[a], refs[b]), (a, b)


@pytest.mark.parametrize("method", METHODS)
def test_p_adjust_through_analyse(study_csv, method):
    res = am.analyse(am.load_trials(study_csv), p_adjust=method)
    assert res.p_adjust == method
    for metric in ("score", "time", "collisions"):
        t = res[metric].posthoc.table
        assert list(zip(t["a"], t["b"], strict=True)) == [("NA", "RB"), ("NA", "ASC"),
                                                           ("RB", "ASC")]
        np.testing.assert_allclose(t["pvalue"], reference(metric, "none"), rtol=1e-10)
        np.testing.assert_allclose(t["p_adj"], reference(metric, method), rtol=1e-8,
                                   atol=1e-15)
        assert set(t["p_adjust"]) == {method}


@pytest.mark.parametrize("method", METHODS)
def test_p_adjust_through_the_cli(study_csv, method):
    r = CliRunner().invoke(cli, ["analyse", str(study_csv), "--p-adjust", method,
                                 "--format", "json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    for metric in ("score", "time", "collisions"):
        got = [row["p_adj"] for row in d["metrics"][metric]["posthoc"]]
        np.testing.assert_allclose(got, reference(metric, method), rtol=1e-8, atol=1e-15)


def test_cli_entry_point_p_adjust_fdr_bh(study_csv):
    # through main(), the console script's entry point (test_cli checks that the installed
    # program gives what main() gives)
    r = run_cli("analyse", study_csv, "--p-adjust", "fdr_bh", "--metric", "time",
                "--format", "json")
    assert r.returncode == 0, r.stderr
    got = [row["p_adj"] for row in json.loads(r.stdout)["metrics"]["time"]["posthoc"]]
    np.testing.assert_allclose(got, reference("time", "fdr_bh"), rtol=1e-8)


# -- normality and descriptives of every metric -------------------------------------------
@pytest.mark.parametrize("metric", ["score", "time", "collisions"])
@pytest.mark.parametrize("source", ["study", "paper"])
def test_normality_of_each_metric_against_scipy(study_csv, metric, source):
    path = study_csv if source == "study" else PAPER
    raw = RAW if source == "study" else pd.read_csv(PAPER, keep_default_na=False)
    raw = raw.assign(participant=raw["participant"].astype(str))
    tab = am.analyse(am.load_trials(path))[metric].normality.table.set_index("condition")
    x = wide(raw, metric)
    for c, col in zip(CONDS, x.T, strict=True):
        if np.ptp(col) == 0:
            assert tab.loc[c, "normal"] == "not computable"
            continue
        sw = ss.shapiro(col)
        assert tab.loc[c, "W"] == pytest.approx(sw.statistic, rel=1e-12)
        assert tab.loc[c, "pvalue"] == pytest.approx(sw.pvalue, rel=1e-10)
        assert tab.loc[c, "skewness"] == pytest.approx(ss.skew(col, bias=False), rel=1e-10)


def test_normality_metrics_differ_on_this_study(study_csv):
    # teeth for the test above: score, time and collisions give different W here
    res = am.analyse(am.load_trials(study_csv))
    w = {m: res[m].normality.table["W"].to_numpy() for m in ("score", "time", "collisions")}
    assert not np.allclose(w["score"], w["time"])
    assert not np.allclose(w["score"], w["collisions"])


@pytest.mark.parametrize("metric", ["score", "time", "collisions"])
@pytest.mark.parametrize("source", ["study", "paper"])
def test_describe_against_numpy_and_pandas(study_csv, metric, source):
    path = study_csv if source == "study" else PAPER
    raw = RAW if source == "study" else pd.read_csv(PAPER, keep_default_na=False)
    desc = am.analyse(am.load_trials(path))[metric].descriptives.set_index("condition")
    x = wide(raw.assign(participant=raw["participant"].astype(str)), metric)
    for c, col in zip(CONDS, x.T, strict=True):
        row = desc.loc[c]
        s = pd.Series(col)
        assert row["n"] == col.size
        assert row["mean"] == pytest.approx(col.mean(), rel=1e-14)
        assert row["sd"] == pytest.approx(np.std(col, ddof=1), rel=1e-12)
        assert row["sd"] == pytest.approx(s.std(), rel=1e-12)  # pandas: ddof=1
        # R's type 7 = numpy's "linear" = pandas' default interpolation
        assert row["median"] == pytest.approx(np.median(col), rel=1e-14)
        assert row["q1"] == pytest.approx(np.percentile(col, 25, method="linear"), rel=1e-14)
        assert row["q3"] == pytest.approx(np.percentile(col, 75, method="linear"), rel=1e-14)
        assert (row["q1"], row["q3"]) == (pytest.approx(s.quantile(0.25)),
                                          pytest.approx(s.quantile(0.75)))
        assert (row["min"], row["max"]) == (col.min(), col.max())


def test_describe_paper_rb_by_hand():
    # paper's RB scores (alpha = 5): 143, 142, 142, 177. Sorted 142, 142, 143, 177:
    # type 7 quartile positions 1 + 0.25·3 = 1.75 and 1 + 0.75·3 = 3.25 give
    # q1 = 142 + 0.75·0 = 142, q3 = 143 + 0.25·34 = 151.5; median (142 + 143)/2 = 142.5;
    # mean 151, sd = sqrt(((-8)² + (-9)² + (-9)² + 26²)/3) = sqrt(902/3)
    desc = am.analyse(am.load_trials(PAPER))["score"].descriptives.set_index("condition")
    rb = desc.loc["RB"]
    assert (rb["q1"], rb["median"], rb["q3"]) == (142.0, 142.5, 151.5)
    assert rb["mean"] == 151.0
    assert rb["sd"] == pytest.approx(math.sqrt(902 / 3), rel=1e-14)


# -- --outliers, --conditions, --metric, --seed ---------------------------------------------
def _fences(col, lo, hi, whisker=1.5):
    step = whisker * (hi - lo)
    return sorted(float(v) for v in col if v < lo - step or v > hi + step)


def _hinges(col):
    s = np.sort(col)
    half = (s.size + 1) // 2  # Tukey: with an odd n the median is in both halves
    return np.median(s[:half]), np.median(s[s.size - half:])


@pytest.mark.parametrize("rule", ["tukey", "quantile"])
def test_outlier_rule_through_analyse_and_cli(rule):
    x = wide(pd.read_csv(PAPER, keep_default_na=False).astype({"participant": str}), "score")
    expected = {}
    for c, col in zip(CONDS, x.T, strict=True):
        lo, hi = _hinges(col) if rule == "tukey" else np.percentile(col, [25, 75])
        expected[c] = _fences(col, lo, hi)
    # the paper's RB score 177 is outside the type-7 fences only (151.5 + 1.5·9.5 = 165.75;
    # Tukey's hinges 142 / 160 put the fence at 187)
    assert expected["RB"] == ([177.0] if rule == "quantile" else [])
    tab = am.analyse(am.load_trials(PAPER), outlier_rule=rule)["score"].normality.table
    assert dict(zip(tab["condition"], tab["outliers"], strict=True)) == expected
    r = CliRunner().invoke(cli, ["analyse", str(PAPER), "--outliers", rule, "--format", "json"])
    assert r.exit_code == 0, r.output
    rows = json.loads(r.output)["metrics"]["score"]["normality"]
    assert {row["condition"]: row["outliers"] for row in rows} == expected


def test_conditions_option_sets_the_order(study_csv):
    order = ["RB", "ASC", "NA"]
    r = CliRunner().invoke(cli, ["analyse", str(study_csv), "--conditions", ",".join(order),
                                 "--p-adjust", "holm", "--format", "json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["conditions"] == order
    for metric in ("score", "time", "collisions"):
        m = d["metrics"][metric]
        assert [row["condition"] for row in m["descriptives"]] == order
        assert [row["condition"] for row in m["normality"]] == order
        assert [(row["a"], row["b"]) for row in m["posthoc"]] == [("RB", "ASC"), ("RB", "NA"),
                                                                  ("ASC", "NA")]
        x = wide(RAW, metric, conds=order)
        np.testing.assert_allclose([row["p_adj"] for row in m["posthoc"]],
                                   reference(metric, "holm", tuple(order)), rtol=1e-8)
        assert m["friedman"]["statistic"] == pytest.approx(ss.friedmanchisquare(*x.T)[0],
                                                           rel=1e-12)
        np.testing.assert_allclose([row["mean"] for row in m["descriptives"]], x.mean(axis=0),
                                   rtol=1e-14)


@pytest.mark.parametrize("metric", ["time", "collisions"])
def test_metric_option_analyses_that_metric(study_csv, metric):
    r = CliRunner().invoke(cli, ["analyse", str(study_csv), "--metric", metric,
                                 "--format", "json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert list(d["metrics"]) == [metric]
    x = wide(RAW, metric)
    sp = ss.friedmanchisquare(*x.T)
    f = d["metrics"][metric]["friedman"]
    assert f["statistic"] == pytest.approx(sp.statistic, rel=1e-12)
    assert f["pvalue"] == pytest.approx(sp.pvalue, rel=1e-10)
    # the score's statistic differs on this study: a --metric ignored would show
    assert not math.isclose(sp.statistic, ss.friedmanchisquare(*wide(RAW, "score").T)[0])


# A design whose exact enumeration is out of reach (8 conditions x 14 participants: the
# rank-sum states overflow the 62-bit code), so the permutation p-value is Monte Carlo.
def _large_design(tmp_path) -> tuple[Path, np.ndarray]:
    rng = np.random.default_rng(2)
    conds = [f"C{j}" for j in range(8)]
    x = rng.normal(size=(14, 8)) + np.linspace(0, 0.2, 8)
    rows = [(f"P{i}", c, round(100 + 10 * x[i, j], 2), 0)
            for i in range(14) for j, c in enumerate(conds)]
    path = tmp_path / "large.csv"
    pd.DataFrame(rows, columns=["participant", "condition", "time_s", "collisions"]).to_csv(
        path, index=False)
    return path, np.round(100 + 10 * x, 2)


def _independent_permutation_p(x: np.ndarray, n: int, seed: int) -> float:
    """Within-block permutation p of Friedman's statistic by plain Monte Carlo (no ties in
    ``x``, so the statistic is increasing in the sum of squared rank sums)."""
    r = ss.rankdata(x, axis=1)
    obs = (r.sum(axis=0) ** 2).sum()
    perm = np.random.default_rng(seed).permuted(np.broadcast_to(r, (n, *r.shape)), axis=2)
    hits = int(((perm.sum(axis=1) ** 2).sum(axis=1) >= obs).sum())
    return (1 + hits) / (1 + n)


def test_seed_option_on_the_monte_carlo_path(tmp_path):
    path, x = _large_design(tmp_path)

    def p_of(seed):
        r = CliRunner().invoke(cli, ["analyse", str(path), "--metric", "time", "--seed",
                                     str(seed), "--format", "json"])
        assert r.exit_code == 0, r.output
        f = json.loads(r.output)["metrics"]["time"]["friedman"]
        assert f["exact_method"].startswith("monte carlo") and f"seed={seed}" in f[
            "exact_method"]
        return f["exact_pvalue"]

    p3, p3b, p4 = p_of(3), p_of(3), p_of(4)
    assert p3 == p3b  # the same seed gives the same number
    assert p3 != p4  # the seed reaches the resampling
    api = am.analyse(am.load_trials(path), metrics="time", seed=3)["time"].friedman
    assert api.exact_pvalue == p3
    assert all(np.unique(row).size == row.size for row in x)  # no ties within a block
    ref = _independent_permutation_p(x, 20000, seed=99)
    se = math.sqrt(2 * ref * (1 - ref) / 20000)
    assert 0.01 < ref < 0.99  # a p-value where the resamples disagree between seeds
    assert abs(p3 - ref) < 5 * se and abs(p4 - ref) < 5 * se
