"""The reference study's numbers (paper, sections "Statistical analysis" and "Discussion")."""

import json
import math
import warnings
from pathlib import Path

import pytest

import assistme_study as am
from assistme_study.errors import ParameterError

DATA = Path(__file__).parents[1] / "data"


@pytest.fixture(scope="module")
def res():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return am.analyse(am.load_trials(DATA / "paper_trials_long.csv"), alpha=5)


def norm(res, metric="score"):
    return res[metric].normality.table.set_index("condition")


def desc(res, metric="score"):
    return res[metric].descriptives.set_index("condition")


@pytest.mark.parametrize(("cond", "p"), [("NA", 0.836), ("RB", 0.003), ("ASC", 0.125)])
def test_shapiro_wilk_p(res, cond, p):
    # paper: "Shapiro-Wilk p=0.836 ... p=0.003 ... p=0.125"
    assert round(norm(res).loc[cond, "pvalue"], 3) == p


@pytest.mark.parametrize(("cond", "g1", "digits"), [("NA", 0.724, 3), ("RB", 2.0, 2),
                                                    ("ASC", 1.70, 2)])
def test_skewness(res, cond, g1, digits):
    # paper: "skewness rho=0.724 ... rho=2 ... rho=1.7"
    assert round(norm(res).loc[cond, "skewness"], digits) == g1


def test_no_outliers(res):
    # paper: "no outliers" for all three groups (Tukey's hinges, 1.5 steps)
    assert all(v == [] for v in norm(res)["outliers"])


def test_parametric_verdicts(res):
    # paper: only NA meets the parametric assumption
    assert norm(res)["normal"].tolist() == [True, False, False]


@pytest.mark.parametrize(("cond", "mean", "sd"), [("NA", 114.5, 11.68), ("RB", 151.0, 17.34),
                                                   ("ASC", 137.25, 7.37)])
def test_means_and_sd(res, cond, mean, sd):
    # paper: NA mean=115 sigma=11.7; RB 151, 17.3; ASC 137, 7.37
    assert desc(res).loc[cond, "mean"] == pytest.approx(mean)
    assert round(desc(res).loc[cond, "sd"], 2) == sd


def test_friedman_score(res):
    # paper: chi2(2) = 8, p = 0.018
    f = res["score"].friedman
    assert (f.statistic, f.df) == (pytest.approx(8.0), 2)
    assert round(f.pvalue, 4) == 0.0183
    assert f.kendall_w == pytest.approx(1.0)
    assert f.exact_pvalue == pytest.approx(6 / 1296)  # exact within-block permutation


def test_durbin_conover_degenerate(res):
    # paper: "p < .001" for all three pairs -- from a zero rank variance (every participant
    # ranks NA < ASC < RB), so the statistic is infinite
    ph = res["score"].posthoc
    assert [(a, b) for a, b in zip(ph.table["a"], ph.table["b"], strict=True)] == [
        ("NA", "RB"), ("NA", "ASC"), ("RB", "ASC")]
    assert all(math.isinf(t) for t in ph.table["statistic"])
    assert (ph.table["pvalue"] < 0.001).all()
    assert any("degenerate" in n for n in res["score"].notes)


def test_time_only(res):
    # paper, Discussion: time chi2(2) = 8, p = 0.018
    f = res["time"].friedman
    assert f.statistic == pytest.approx(8.0)
    assert round(f.pvalue, 4) == 0.0183


def test_collisions_only(res):
    # paper, Discussion: collisions chi2(2) = 3, p = 0.223; Kendall's W 0.375
    f = res["collisions"].friedman
    assert f.statistic == pytest.approx(3.0)
    assert round(f.pvalue, 3) == 0.223
    assert f.kendall_w == pytest.approx(0.375)


def test_alpha_sensitivity_default_alphas():
    t = am.load_trials(DATA / "paper_trials_long.csv")
    s = am.alpha_sensitivity(t)
    assert s["alpha"].tolist() == [0.0, 5.0, 10.0]
    assert s["mean_NA"].tolist() == [112.0, 114.5, 117.0]
    # participant 2's NA score overtakes ASC only from alpha = 12 on: ranks unchanged up to 10
    assert s["statistic"].tolist() == pytest.approx([8.0, 8.0, 8.0])
    s12 = am.alpha_sensitivity(t, [12])
    assert s12["statistic"].iloc[0] == pytest.approx(6.5)


@pytest.mark.parametrize("alpha", [-5, float("nan"), float("inf"), "x"])
def test_bad_alpha_is_named(alpha):
    t = am.load_trials(DATA / "paper_trials_long.csv")
    with pytest.raises(ParameterError, match="alpha must be"):
        am.analyse(t, alpha=alpha)


def test_json_is_strict_and_writes_inf_as_string(res):
    d = res.to_dict()
    text = json.dumps(d, allow_nan=False)
    back = json.loads(text)
    assert back["metrics"]["score"]["posthoc"][0]["statistic"] == "inf"
    assert back["metrics"]["score"]["friedman"]["f_statistic"] == "inf"
    assert set(back) >= {"alpha", "conditions", "participants", "dropped_participants",
                         "notes", "metrics"}
    assert set(back["metrics"]) == {"score", "time", "collisions"}


def test_metric_selection():
    t = am.load_trials(DATA / "paper_trials_long.csv")
    assert list(am.analyse(t, metrics="time").metrics) == ["time"]
    with pytest.raises(ParameterError, match="metric must be one of"):
        am.analyse(t, metrics="speed")


def test_result_is_frozen(res):
    with pytest.raises(AttributeError):
        res.alpha = 3


def _c5_frame():
    """5 participants who all rank NA > RB > ASC in collisions (and in time)."""
    import pandas as pd

    rows = [{"participant": f"P{i + 1}", "condition": c, "time_s": 120.0 + 5 * v + i,
             "collisions": v + i % 2}
            for i in range(5) for c, v in (("NA", 3), ("RB", 1), ("ASC", 0))]
    return pd.DataFrame(rows)


@pytest.mark.parametrize("posthoc", ["wilcoxon-exact", "sign-flip"])
def test_sensitivity_posthoc_column_is_the_test_that_ran(tmp_path, posthoc):
    # every participant ranks alike: Conover's statistic is degenerate (p 0), but the exact
    # paired tests on 5 differences of one sign give 2 / 2**5 = 0.0625 for every pair
    import pandas as pd
    from clirun import run_cli
    from scipy import stats

    frame = _c5_frame()
    t = am.trials_from_frame(frame)
    w = frame.pivot(index="participant", columns="condition", values="time_s")
    expected = min(float(stats.wilcoxon(w[a] - w[b], method="exact").pvalue)
                   for a, b in (("NA", "RB"), ("NA", "ASC"), ("RB", "ASC")))
    assert expected == 2 / 2 ** 5
    sens = am.alpha_sensitivity(t, [0, 5, 10], posthoc=posthoc)
    assert list(sens["posthoc"]) == [posthoc] * 3
    assert sens["posthoc_min_p"].tolist() == pytest.approx([expected] * 3, abs=1e-12)
    assert not sens["posthoc_degenerate"].any()
    conover = am.alpha_sensitivity(t, [0, 5, 10])
    assert list(conover["posthoc"]) == ["conover"] * 3
    assert conover["posthoc_min_p"].tolist() == [0.0] * 3 and conover["posthoc_degenerate"].all()
    # the command line's table is the same one
    frame.to_csv(tmp_path / "c5.csv", index=False)
    r = run_cli("analyse", str(tmp_path / "c5.csv"), "--metric", "collisions", "--posthoc",
                posthoc, "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert "0 (degenerate)" not in r.stdout.split("posthoc_min_p", 1)[1].split("\n")[0]
    csv = pd.read_csv(tmp_path / "out" / "alpha_sensitivity.csv")
    assert list(csv["posthoc"]) == [posthoc] * 3
    assert csv["posthoc_min_p"].tolist() == pytest.approx([expected] * 3, abs=1e-12)
    if posthoc == "wilcoxon-exact":     # and the report's (one run: a report costs seconds)
        r = run_cli("report", str(tmp_path / "c5.csv"), "--metric", "score", "--posthoc",
                    posthoc, "--out", str(tmp_path / "rep"))
        assert r.returncode == 0, r.stderr
        csv = pd.read_csv(tmp_path / "rep" / "tables" / "alpha_sensitivity.csv")
        assert list(csv["posthoc"]) == [posthoc] * 3
        assert csv["posthoc_min_p"].tolist() == pytest.approx([expected] * 3, abs=1e-12)
