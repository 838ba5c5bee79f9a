"""Issue 22 §1-3 and §8: sentences that cannot contradict their test, the --compare paper
gate, APA strings (hand-written expectations, their numbers checked against scipy here) and
text output that is never cut.

The datasets are built here with known directions, ties and outliers; each expectation is
computed in the test (scipy's ranks and tests, brute-force enumeration), and the sentence
that would be wrong is checked to be absent.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from clirun import run_cli
from scipy import stats as ss

import assistme_study as am
from assistme_study.report.apa import bounded, p_apa, rm_anova_apa
from assistme_study.report.statements import study_statements

DATA = Path(__file__).parents[1] / "data"

# 10 participants; 9 of 10 faster with ASC2 than with NA or RB, one ASC2 trial stuck (320 s)
NA = [131, 128, 140, 125, 133, 138, 129, 135, 127, 136]
RB = [126, 130, 134, 127, 129, 133, 131, 130, 125, 131]
ASC2 = [118, 120, 126, 117, 122, 125, 119, 124, 116, 320]


def _frame(cols: dict[str, list[float]], collisions=None) -> pd.DataFrame:
    rows = []
    n = len(next(iter(cols.values())))
    for i in range(n):
        for c, v in cols.items():
            rows.append((f"P{i + 1:02d}", c, v[i], 0 if collisions is None else collisions[c][i]))
    return pd.DataFrame(rows, columns=["participant", "condition", "time_s", "collisions"])


def _stuck() -> pd.DataFrame:
    return _frame({"NA": NA, "RB": RB, "ASC2": ASC2})


def _says(frame, **kw) -> str:
    res = am.analyse(am.trials_from_frame(frame), metrics="time", **kw)
    return "\n".join(study_statements(res))


# --------------------------------------------------------------------------- §1 directions
def test_conover_direction_comes_from_the_ranks_not_the_means():
    md = _says(_stuck())
    ranks = ss.rankdata(np.column_stack([NA, RB, ASC2]), axis=1).mean(axis=0)
    assert ranks[2] < ranks[0]                         # ASC2 ranks lower than NA ...
    assert np.mean(ASC2) > np.mean(NA) > np.mean(RB)   # ... though its mean is the highest
    assert (f"NA vs ASC2 (t(18) = 4.29, p < .001; lower: ASC2, mean rank {ranks[2]:.2f} "
            f"against {ranks[0]:.2f})") in md
    assert "lower: NA" not in md
    # the disagreement is said once, with its numbers
    n_faster = sum(a < r for a, r in zip(ASC2, RB, strict=True))
    assert (f"RB has the lowest mean (129.6 s against ASC2's 140.7 s) but ASC2 the lowest "
            f"mean rank ({ranks[2]:.2f} against RB's {ranks[1]:.2f}; {n_faster} of 10 "
            f"participants had a lower time under ASC2 than under RB)") in md


def test_no_disagreement_sentence_when_means_and_ranks_agree():
    fixed = ASC2[:9] + [116]                             # the stuck trial re-run
    md = _says(_frame({"NA": NA, "RB": RB, "ASC2": fixed}))
    assert "means and the ranks disagree" not in md
    assert "ASC2 had the lowest mean completion time" in md


def test_wilcoxon_direction_is_t_plus_against_t_minus():
    md = _says(_stuck(), posthoc="wilcoxon-exact")
    d = np.array(NA) - np.array(RB)
    r = ss.rankdata(np.abs(d[d != 0]))
    tp, tm = r[d[d != 0] > 0].sum(), r[d[d != 0] < 0].sum()
    assert tp > tm                                       # NA - RB mostly positive: RB lower
    assert f"lower: RB, T+ = {tp:g} against T\u2212 = {tm:g} for NA \u2212 RB" in md
    assert "T- " not in md
    assert "lower: NA, T+" not in md


def test_sign_flip_direction_is_the_mean_difference():
    md = _says(_stuck(), posthoc="sign-flip")
    assert np.mean(np.array(NA) - np.array(RB)) > 0
    assert ("NA vs RB (mean difference = 2.60 s, p = .049; lower: RB (mean difference "
            "NA \u2212 RB > 0))") in md


# --------------------------------------------------------------------------- gating, floors
def _weak():
    # RB a little faster than NA for 9 of 10 participants; ASC spread widely around NA:
    # Friedman not significant (p = 0.15), the paired NA-RB comparison below 0.05
    na = [127, 129, 137, 133, 123, 130, 128, 131, 124, 131]
    rb = [124, 127, 133, 132, 121, 127, 123, 129, 125, 128]
    asc = [128, 138, 139, 136, 114, 144, 117, 138, 122, 126]
    return _frame({"NA": na, "RB": rb, "ASC": asc})


def test_pairs_after_a_non_significant_omnibus_are_exploratory_and_say_their_adjustment():
    frame = _weak()
    wide = frame.pivot(index="participant", columns="condition", values="time_s")
    omnibus = ss.friedmanchisquare(wide["NA"], wide["RB"], wide["ASC"]).pvalue
    res = am.analyse(am.trials_from_frame(frame), metrics="time", posthoc="wilcoxon-exact")
    exact = res["time"].friedman.exact_pvalue
    assert omnibus >= 0.05 and exact >= 0.05
    md = "\n".join(study_statements(res))
    assert ("The omnibus test of time was not significant (exact p = "
            f"{bounded(exact, 3)}); the pairwise results below are exploratory.") in md
    assert "Pairwise exact Wilcoxon signed-rank tests on time (unadjusted) below 0.05: NA vs RB" \
        in md
    holm = "\n".join(study_statements(am.analyse(am.trials_from_frame(frame), metrics="time",
                                                 posthoc="wilcoxon-exact", p_adjust="holm")))
    assert "(Holm-adjusted" in holm and "(unadjusted)" not in holm
    # a significant omnibus: no such label
    assert "exploratory" not in _says(_stuck())


def test_conover_floor_counts_the_pairs_that_differ_not_the_blocks():
    # 8 blocks; NA and RB tie in 4 of them and RB is lower in the other 4; ASC always last.
    # Conover's t gives p < 0.05 for NA-RB, but only 4 differences are non-zero: an exact
    # paired test cannot go below 2/2^4 = 0.125 (the old rule counted 8 blocks: 2/2^8)
    na = [120, 121, 122, 123, 124, 125, 126, 127]
    rb = [120, 121, 122, 123, 120, 121, 122, 123]
    asc = [140, 141, 142, 143, 144, 145, 146, 147]
    frame = _frame({"NA": na, "RB": rb, "ASC": asc})
    res = am.analyse(am.trials_from_frame(frame), metrics="time")
    row = res["time"].posthoc.table.iloc[0]
    assert (row["a"], row["b"]) == ("NA", "RB") and row["pvalue"] < 0.05
    md = "\n".join(study_statements(res))
    assert "claims (NA-RB) rest on 4 participants whose two values differ" in md
    assert "2/2^4 = 0.125" in md and "2/2^8" not in md
    # the exact test agrees: at n = 4 non-zero differences its p is 0.125
    w = am.analyse(am.trials_from_frame(frame), metrics="time", posthoc="wilcoxon-exact")
    assert w["time"].posthoc.table["pvalue"].iloc[0] == pytest.approx(0.125)


def test_no_floor_sentence_where_the_pairs_can_reach_the_level():
    md = _says(_stuck())
    assert "2/2^" not in md


# --------------------------------------------------------------------------- §2 compare gate
def test_compare_paper_is_refused_for_another_design(tmp_path):
    path = tmp_path / "stuck.csv"
    _stuck().to_csv(path, index=False)
    r = run_cli("report", path, "--compare", "paper", "--out", tmp_path / "rep")
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1
    assert "conditions NA, RB, ASC2 where the paper has NA, RB, ASC" in r.stderr
    assert "10 participants where the paper has 4" in r.stderr
    assert not (tmp_path / "rep").exists()


def test_compare_paper_on_other_data_of_the_same_design_says_what_it_compares(tmp_path):
    df = pd.read_csv(DATA / "paper_trials_long.csv", keep_default_na=False)
    df.loc[(df["participant"] == 2) & (df["condition"] == "NA"), "time_s"] = 126
    path = tmp_path / "other.csv"
    df.to_csv(path, index=False)
    am.build_report([str(path)], str(tmp_path / "rep"), compare=("paper",))
    md = (tmp_path / "rep" / "report.md").read_text(encoding="utf-8")
    assert "These data are not the paper's study (table checksum" in md
    assert "A difference here is a difference between the studies" in md
    assert "are reproduced at their printed precision" not in md
    am.build_report([str(DATA / "paper_trials_long.csv")], str(tmp_path / "paper"),
                    compare=("paper",))
    md = (tmp_path / "paper" / "report.md").read_text(encoding="utf-8")
    assert "numbers the paper prints for its study are reproduced" in md
    assert "not the paper's study" not in md


# --------------------------------------------------------------------------- §3 APA strings
@pytest.mark.parametrize(("p", "text"), [(0.0183, "p = .018"), (0.0004, "p < .001"),
                                         (0.05, "p = .050"), (0.9996, "p > .999"),
                                         (0.2231, "p = .223")])
def test_p_values_in_apa_style(p, text):
    assert p_apa(p) == text


def test_rm_anova_with_greenhouse_geisser():
    row = {"F": 5.0, "df1": 2, "df2": 18, "pvalue": 0.02, "sphericity": False, "eps": 0.6,
           "p_gg": 0.045, "ng2": 0.123}
    assert rm_anova_apa(row) == ("F(1.20, 10.80) = 5.00, p = .045 (Greenhouse-Geisser), "
                                 "\u03b7\u00b2G = .12, \u03b5 = .60")


def test_apa_strings_of_the_bundled_study():
    r = run_cli("analyse", DATA / "paper_trials_long.csv", "--format", "json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)["metrics"]
    # hand-written; the numbers checked against scipy below
    assert doc["score"]["friedman"]["apa"] == "χ²(2, N = 4) = 8.00, p = .018, W = 1.00, " \
                                             "exact p = .005"
    assert doc["collisions"]["friedman"]["apa"] == "χ²(2, N = 4) = 3.00, p = .223, W = .38, " \
                                                  "exact p = .667"
    assert doc["score"]["effects"][0]["apa"] == "HL = −36.5 s, 87.5% CI [−62.0, −12.0], " \
                                                "r_rb = −1.00 (4 non-zero differences)"
    assert doc["score"]["parametric"]["rm_anova"]["apa"] == \
        "F(2, 6) = 11.86, p = .008, η²G = .65, ε = .57"
    assert doc["score"]["parametric"]["paired_t"][0]["apa"] == "t(3) = −3.53, p = .039"
    assert doc["collisions"]["posthoc"][1]["apa"] == "t(6) = 1.90, p = .107"
    assert doc["score"]["posthoc"][0]["apa"].startswith("t(6) = ∞, p < .001 (degenerate")
    # independent numbers
    t = am.load_trials(DATA / "paper_trials_long.csv")
    s = (t.wide("time_s") + 5 * t.wide("collisions")).to_numpy()
    fr = ss.friedmanchisquare(*s.T)
    assert (round(fr.statistic, 2), round(fr.pvalue, 3)) == (8.0, 0.018)
    assert round(6.0 ** -3, 3) == 0.005                     # exact p: 6 / 6^4
    tt = ss.ttest_rel(s[:, 0], s[:, 1])
    assert (round(tt.statistic, 2), round(tt.pvalue, 3)) == (-3.53, 0.039)
    d = s[:, 0] - s[:, 1]
    walsh = sorted((d[i] + d[j]) / 2 for i in range(4) for j in range(i, 4))
    assert (np.median(walsh), walsh[0], walsh[-1]) == (-36.5, -62.0, -12.0)


def test_apa_strings_of_another_study(tmp_path):
    path = tmp_path / "stuck.csv"
    _stuck().to_csv(path, index=False)
    r = run_cli("analyse", path, "--format", "json", "--metric", "time")
    doc = json.loads(r.stdout)["metrics"]["time"]
    assert doc["friedman"]["apa"] == "χ²(2, N = 10) = 10.40, p = .006, W = .52, exact p = .003"
    assert doc["posthoc"][1]["apa"] == "t(18) = 4.29, p < .001"
    fr = ss.friedmanchisquare(NA, RB, ASC2)
    assert (round(fr.statistic, 2), round(fr.pvalue, 3)) == (10.4, 0.006)
    r = run_cli("analyse", path, "--format", "json", "--metric", "time", "--posthoc",
                "wilcoxon-exact")
    doc = json.loads(r.stdout)["metrics"]["time"]
    assert doc["posthoc"][0]["apa"] == "V = 47.5, p = .047, r = Z/√10 = .65"
    # independent: T+ and the exact conditional p by enumerating 2^10 sign patterns, Z by
    # scipy's normal approximation without continuity correction
    d = np.array(NA) - np.array(RB)
    rk = ss.rankdata(np.abs(d))
    tp = rk[d > 0].sum()
    sums = np.array([rk[list(c)].sum() for m in range(11)
                     for c in itertools.combinations(range(10), m)])
    p = min(1.0, 2 * min((sums <= tp + 1e-9).mean(), (sums >= tp - 1e-9).mean()))
    assert (tp, round(p, 3)) == (47.5, 0.047)
    z = ss.wilcoxon(NA, RB, method="approx", correction=False).zstatistic
    assert round(abs(z) / math.sqrt(10), 2) == 0.65


def test_apa_in_text_and_markdown_output():
    for fmt in ("text", "markdown"):
        r = run_cli("analyse", DATA / "paper_trials_long.csv", "--format", fmt, "--metric",
                    "score", env={"COLUMNS": ""})
        assert "Friedman: χ²(2, N = 4) = 8.00, p = .018, W = 1.00, exact p = .005" in r.stdout
        assert "NA − RB: HL = −36.5 s, 87.5% CI [−62.0, −12.0], r_rb = −1.00" in r.stdout


# --------------------------------------------------------------------------- §8 text output
def _width(text: str) -> int:
    return max(len(line.rstrip()) for line in text.splitlines())


def test_piped_text_output_keeps_every_column_name():
    r = run_cli("analyse", DATA / "paper_trials_long.csv", env={"COLUMNS": ""})
    assert r.returncode == 0, r.stderr
    assert "\u2026" not in r.stdout                       # nothing cut with an ellipsis
    for name in ("kendall_w_ci_high", "exact_method", "median_difference", "rank_biserial",
                 "exact (1,296 arrangements)"):
        assert name in r.stdout
    assert _width(r.stdout) <= 100


@pytest.mark.parametrize("columns", [60, 250])
def test_text_output_honours_columns(columns):
    r = run_cli("analyse", DATA / "paper_trials_long.csv", "--metric", "score",
                env={"COLUMNS": str(columns)})
    assert "\u2026" not in r.stdout
    assert _width(r.stdout) <= columns
    wide = any("kendall_w_ci_high" in ln and "exact_method" in ln
               for ln in r.stdout.splitlines())
    assert wide == (columns == 250)                       # one row, or one field a line


def test_breakpoints_print_at_the_data_resolution(tmp_path):
    df = pd.DataFrame({"participant": [1, 1, 1, 2, 2, 2], "condition": ["NA", "RB", "ASC"] * 2,
                       "time_s": [125.1, 125.9, 130.2, 110.3, 111.1, 120.0],
                       "collisions": [1, 0, 0, 2, 1, 0]})
    path = tmp_path / "bp.csv"
    df.to_csv(path, index=False)
    r = run_cli("analyse", path, "--sensitivity", "auto", "--format", "json",
                "--metric", "score")
    rows = json.loads(r.stdout)["sensitivity"]
    assert rows[0]["alpha_to"] == 0.8 and rows[1]["alpha_from"] == 0.8
    assert "0.7999" not in r.stdout and "0.8000000" not in r.stdout


# --------------------------------------------------------------------------- §9 README keys
def _keys(obj, prefix=""):
    out = set()
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.add(k)
            out |= _keys(v)
    elif isinstance(obj, list):
        for v in obj:
            out |= _keys(v)
    return out


def test_readme_lists_every_json_key(tmp_path):
    import re

    from test_order import ALL6, _study

    readme = (Path(__file__).parents[1] / "README.md").read_text(encoding="utf-8")
    para = readme.split("**JSON.**")[1].split("**Run times**")[0]
    listed = set(re.findall(r"`([A-Za-z_0-9.]+)`", para))
    listed |= {k.strip().strip("{}").strip() for m in re.findall(r"`([^`]*,[^`]*)`", para)
               for k in m.split(",")}
    path = tmp_path / "order.csv"
    _study(ALL6).to_csv(path, index=False)
    docs = []
    for args in ((DATA / "paper_trials_long.csv", "--sensitivity", "auto"),
                 (path, "--posthoc", "wilcoxon-exact")):
        r = run_cli("analyse", *args, "--format", "json")
        assert r.returncode == 0, r.stderr
        docs.append(json.loads(r.stdout))
    keys = set().union(*(_keys(d) for d in docs))
    conditions = {"NA", "RB", "ASC", "score", "time", "collisions"} | {
        f"P{i:02d}" for i in range(1, 7)}
    keys -= conditions
    keys = {re.sub(r"^(mean_)?position_\d+$", r"\1position_1..", k) for k in keys}
    assert keys <= listed, sorted(keys - listed)
    top = set(docs[0])
    assert {"posthoc", "sensitivity", "order", "metrics"} <= top
