"""Findings of the new-user review of main (``reports/review_newuser.md``) that concern the
analysis text and the report: each test builds its own data with a known answer, and the
expected values come from outside the code (hand-written strings, SciPy, an independent
computation in the test)."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pandas as pd
import pytest
from clirun import run_cli

import assistme_study as am

CONDS = ("NA", "RB", "ASC")


def _long(times, colls, conds=CONDS, **extra):
    rows = []
    for i, (t, c) in enumerate(zip(times, colls, strict=True)):
        for j, cond in enumerate(conds):
            row = {"participant": f"P{i + 1}", "condition": cond, "time_s": float(t[j]),
                   "collisions": int(c[j])}
            for key, values in extra.items():
                row[key] = values[i][j]
            rows.append(row)
    return pd.DataFrame(rows)


def _write(tmp_path, frame, name="study.csv"):
    path = tmp_path / name
    frame.to_csv(path, index=False)
    return path


# --------------------------------------------------------------------------------------------
# finding 4: a break point at alpha = 0 from a tie in time is 0, never -0
# --------------------------------------------------------------------------------------------
# P1: NA and RB take 100 s, RB with one more collision: t_RB - t_NA = 0 over c_NA - c_RB = -1
# is -0.0 in IEEE arithmetic; RB and ASC cross at (110 - 100) / (1 - 0) = 10
TIE_AT_ZERO = _long([[100, 100, 110]] + [[100, 120, 110]] * 4,
                    [[0, 1, 0]] + [[0, 0, 0]] * 4)


def test_break_point_at_zero_is_positive_zero_in_every_output(tmp_path):
    bp = am.alpha_breakpoints(am.trials_from_frame(TIE_AT_ZERO))
    # by hand: the point 0, the interval (0, 10), the point 10, the interval (10, inf)
    assert bp[["alpha_from", "alpha_to"]].to_numpy().tolist() == [[0, 0], [0, 10], [10, 10],
                                                                  [10, math.inf]]
    for x in [*bp["alpha_from"], *bp["alpha_to"]]:
        assert math.copysign(1.0, x) == 1.0, bp
    path = _write(tmp_path, TIE_AT_ZERO)
    text = run_cli("analyse", path, "--sensitivity", "auto", "--metric", "score")
    assert text.returncode == 0, text.stderr
    assert "-0" not in text.stdout.replace("-0.", "")
    assert "for alpha in [0, " in text.stdout or "for every alpha" in text.stdout
    js = run_cli("analyse", path, "--sensitivity", "auto", "--format", "json")
    assert '"alpha_from": -0.0' not in js.stdout and '"alpha_to": -0.0' not in js.stdout
    assert json.loads(js.stdout)["sensitivity"][0]["alpha_from"] == 0.0
    out = tmp_path / "out"
    r = run_cli("analyse", path, "--sensitivity", "auto", "--out", out)
    assert r.returncode == 0, r.stderr
    assert (out / "alpha_sensitivity.csv").read_text().splitlines()[1].startswith("0.0,0.0,")


def test_jsonable_writes_negative_zero_as_zero():
    from assistme_study.analysis import jsonable

    assert json.dumps(jsonable({"x": -0.0, "y": np.float64(-0.0)})) == '{"x": 0.0, "y": 0.0}'


# --------------------------------------------------------------------------------------------
# finding 11: halves rounded away from zero on the decimal value, in APA strings and tables
# --------------------------------------------------------------------------------------------
M = "\u2212"


@pytest.mark.parametrize(("x", "places", "expected"), [
    (-35.25, 1, f"{M}35.3"), (-22.75, 1, f"{M}22.8"), (35.25, 1, "35.3"),
    (2.675, 2, "2.68"),      # the double is 2.67499999...: f"{2.675:.2f}" gives 2.67
    (0.125, 2, "0.13"), (-0.004, 2, "0.00"), (1.00005, 4, "1.0001"),
])
def test_apa_numbers_round_halves_away_from_zero(x, places, expected):
    from assistme_study.report.apa import number

    assert number(x, places) == expected


def test_apa_bounded_and_p_round_halves_away_from_zero():
    from assistme_study.report.apa import bounded, p_apa
    from assistme_study.report.tables import fmt

    assert bounded(0.125) == ".13" and bounded(-0.125) == f"{M}.13"
    assert p_apa(0.0185) == "p = .019" and p_apa(0.0125) == "p = .013"
    assert fmt(1.00005) == "1.0001" and fmt(0.04625, "pvalue") == "0.0463"
    assert fmt(-0.00004, digits=1) != "-0"


def test_effect_strings_round_the_table_values_away_from_zero():
    # NA - RB = -30, -35, -41: Walsh averages -41, -38, -35.5, -35, -32.5, -30, median
    # -35.25; NA - ASC = -20, -22, -27: median of -27, -24.5, -23.5, -22, -21, -20 = -22.75
    frame = _long([[100, 130, 120], [100, 135, 122], [100, 141, 127]], [[0, 0, 0]] * 3)
    for d, hl in (([-30, -35, -41], -35.25), ([-20, -22, -27], -22.75)):
        walsh = [(d[i] + d[j]) / 2 for i in range(3) for j in range(i, 3)]
        assert float(np.median(walsh)) == hl
    res = am.analyse(am.trials_from_frame(frame), metrics="time")
    eff = res["time"].effects.table.set_index(["a", "b"])
    assert eff.loc[("NA", "RB"), "hl_estimate"] == -35.25
    assert eff.loc[("NA", "ASC"), "hl_estimate"] == -22.75
    lines = dict(am.study_apa(res)["metrics"]["time"].items())["effects"]
    assert lines[0].startswith(f"HL = {M}35.3 s,") and lines[1].startswith(f"HL = {M}22.8 s,")


# --------------------------------------------------------------------------------------------
# finding 8: Kendall's W interval stays below 1 when some block disagrees
# --------------------------------------------------------------------------------------------
def _cap_by_hand(x, level=0.001):
    """d blocks off the most common rank vector (SciPy's rankdata), q* solving
    P(Bin(b, q*) >= d) = level with scipy.stats.binom, the bound 1 - 3 q*/(k(k^2 - 1))."""
    from scipy import optimize, stats

    b, k = x.shape
    rows = [tuple(r) for r in stats.rankdata(x, axis=1)]
    d = b - max(rows.count(r) for r in set(rows))
    if d == 0:
        return 1.0, 0
    q = optimize.brentq(lambda p: stats.binom.sf(d - 1, b, p) - level, 1e-15, 1 - 1e-15,
                        xtol=1e-15)
    return 1.0 - 3.0 * q / (k * (k * k - 1)), d


# the reviewer's two cases: time of a 4-condition study with W = .5147, and the bundled
# study's collisions, W = .375 (two of its four blocks tied)
REVIEW_TIME = np.array([[121, 150, 143, 161], [115, 131, 125, 119], [134, 156, 134, 146],
                        [125, 126, 133, 126], [127, 135, 137, 135], [104, 105, 113, 100],
                        [107, 134, 120, 113], [119, 122, 133, 124], [121, 133, 130, 143]],
                       dtype=float)
PAPER_COLLISIONS = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 1, 0]], dtype=float)


@pytest.mark.parametrize("x", [REVIEW_TIME, PAPER_COLLISIONS], ids=["time9x4", "collisions4x3"])
def test_w_upper_limit_is_below_one_when_a_block_disagrees(x):
    from frames import to_long
    from scipy import stats

    f = am.friedman(to_long(x), dv="y")
    cap, d = _cap_by_hand(x)
    assert d >= 1 and cap < 1
    assert f.kendall_w_ci_high == pytest.approx(cap, rel=1e-9)
    assert f.kendall_w_ci_high < 1.0
    assert f.kendall_w_ci_low <= f.kendall_w <= f.kendall_w_ci_high
    assert f.kendall_w == pytest.approx(stats.friedmanchisquare(*x.T).statistic
                                        / (x.shape[0] * (x.shape[1] - 1)), rel=1e-12)
    assert any(n.startswith("Kendall's W interval: upper limit") and f"{d} of {x.shape[0]} "
               "blocks" in n for n in f.notes)


def test_w_upper_limit_may_be_one_when_every_block_ranks_alike():
    from frames import to_long

    x = np.array([[1, 2, 3], [2, 5, 9], [0, 1, 4], [3, 4, 8]], dtype=float)   # W = 1
    f = am.friedman(to_long(x), dv="y")
    assert f.kendall_w == 1.0 and f.kendall_w_ci_high == 1.0
    assert not any("capped" in n for n in f.notes)
    assert am.stats.kendall_w_upper_bound(x) == (1.0, 0)


@pytest.mark.parametrize("q", [0.02, 0.1, 0.3])
def test_w_cap_holds_the_population_w_of_a_near_perfect_population(q):
    # the least favourable case of the bound: every block ranks 1 < 2 < 3 except, with
    # probability q, a block tying the first two (the rank vector nearest the identity);
    # the population's tie-corrected W, |mu - m|^2 / E|r - m|^2, by hand
    mu = np.array([1 + q / 2, 2 - q / 2, 3.0])
    w_pop = float(((mu - 2) ** 2).sum() / ((1 - q) * 2 + q * 1.5))
    rng = np.random.default_rng(11)
    misses = 0
    for _ in range(2000):
        tie = rng.random(10) < q
        x = np.where(tie[:, None], [0.0, 0.0, 2.0], [0.0, 1.0, 2.0])
        misses += am.stats.kendall_w_upper_bound(x)[0] < w_pop
    assert misses <= 2 + 0.001 * 2000     # the bound's level, with room for chance


# --------------------------------------------------------------------------------------------
# finding 7: r_rb with the number of non-zero differences it rests on, and a caution
# --------------------------------------------------------------------------------------------
def test_rank_biserial_from_one_non_zero_difference_is_counted_and_cautioned():
    import pingouin as pg

    from assistme_study.report.statements import study_statements

    # collisions: NA - RB is 1 for P1 and 0 for the other 8; ASC differs from both everywhere
    coll = [[1, 0, 3]] + [[0, 0, 2]] * 8
    times = [[100 + i, 100 + i, 130 + 2 * i] for i in range(9)]
    res = am.analyse(am.trials_from_frame(_long(times, coll)), metrics="collisions")
    eff = res["collisions"].effects.table.set_index(["a", "b"])
    na, rb = np.array([c[0] for c in coll], float), np.array([c[1] for c in coll], float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # scipy: exact p with zeros
        ref = pg.wilcoxon(na, rb)
    assert eff.loc[("NA", "RB"), "rank_biserial"] == pytest.approx(float(ref["RBC"].iloc[0]))
    assert eff.loc[("NA", "RB"), "rank_biserial"] == 1.0
    assert eff.loc[("NA", "RB"), "n_nonzero"] == int(np.count_nonzero(na - rb)) == 1
    assert eff.loc[("NA", "ASC"), "n_nonzero"] == 9
    apa = am.study_apa(res)["metrics"]["collisions"]["effects"]
    assert apa[0].endswith("r_rb = 1.00 (1 non-zero difference)")
    assert apa[1].endswith("(9 non-zero differences)")
    few = [s for s in study_statements(res) if s.rule == "effects-few-pairs"]
    assert [str(s) for s in few] == [
        "The rank-biserial r_rb of collisions rests on fewer than 5 non-zero paired differences "
        f"for NA {M} RB (r_rb = 1.00 on 1 difference of 9): with so few, r_rb = \u00b11 needs "
        "only that they share a sign, so its size does not measure how strong the effect is."]
    # nine non-zero differences everywhere: no caution
    res = am.analyse(am.trials_from_frame(_long(times, [[0, 0, 0]] * 9)), metrics="time")
    assert not [s for s in study_statements(res) if s.rule == "effects-few-pairs"]


# --------------------------------------------------------------------------------------------
# finding 6: normality and outlier sentences for every metric, consistent with the table
# --------------------------------------------------------------------------------------------
CONDS4 = ("NA", "RB", "ASC", "ASC2")
REVIEW_COLL = [[2, 0, 0, 0], [3, 1, 1, 1], [0, 0, 0, 0], [2, 0, 1, 1], [1, 0, 0, 0],
               [0, 1, 0, 0], [3, 1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0]]


def _review_study():
    return am.trials_from_frame(_long(REVIEW_TIME, REVIEW_COLL, conds=CONDS4))


def test_normality_sentences_for_every_metric_hand_written():
    from assistme_study.report.statements import study_statements

    said = {(s.rule, s.metric): str(s) for s in study_statements(am.analyse(_review_study()))}
    # scipy: Shapiro-Wilk p of score 0.0575 (NA), .960, .226, .998; G1 -1.58 (NA), -1.12
    # (ASC); Tukey's fences by hand: NA 104 and ASC 113 (score), RB 150, 156, 105 (time)
    assert said[("normality-not-rejected", "score")] == (
        "Shapiro-Wilk does not reject normality of score in any condition (smallest p = .057); "
        "with 9 values per condition the test has little power, so this is no evidence that "
        "the values are normal.")
    assert said[("skewed", "score")] == (
        "The skewness of score is beyond the normality table's limit |G1| \u2264 1 for NA "
        f"(G1 = {M}1.58, SE 0.72) and ASC (G1 = {M}1.12, SE 0.72); the table does not count "
        "these conditions as normal.")
    assert said[("outliers", "score")] == (
        "Outliers of score (Tukey's fences, 1.5 steps): NA: 104; ASC: 113; the normality table "
        "does not count these conditions as normal.")
    assert said[("outliers", "time")] == (
        "Outliers of time (Tukey's fences, 1.5 steps): RB: 150, 156, 105; the normality table "
        "does not count this condition as normal.")
    assert ("normality-not-rejected", "time") in said and ("skewed", "time") not in said
    assert said[("normality-rejected", "collisions")].startswith(
        "Shapiro-Wilk rejects normality of collisions for RB (p < .001), ASC (p < .001) and "
        "ASC2 (p < .001);")
    assert not any("evidence of normality" in s or "weak evidence" in s for s in said.values())


def _tukey(v):
    v = np.sort(np.asarray(v, dtype=float))
    half = (v.size + 1) // 2
    lo, hi = np.median(v[:half]), np.median(v[v.size - half:])
    return [x for x in v if x < lo - 1.5 * (hi - lo) or x > hi + 1.5 * (hi - lo)]


@pytest.mark.parametrize("metric", ["score", "time", "collisions"])
def test_every_not_normal_condition_is_named_with_its_reason(metric):
    from scipy import stats

    from assistme_study.report.statements import study_statements

    res = am.analyse(_review_study())
    text = {s.rule: str(s) for s in study_statements(res) if s.metric == metric}
    t = np.asarray(REVIEW_TIME, dtype=float)
    c = np.asarray(REVIEW_COLL, dtype=float)
    x = {"time": t, "collisions": c, "score": t + 5 * c}[metric]
    for j, cond in enumerate(CONDS4):
        v = x[:, j]
        p, g1, out = stats.shapiro(v).pvalue, stats.skew(v, bias=False), _tukey(v)
        normal = p >= 0.05 and abs(g1) <= 1 and not out
        row = res[metric].normality.table.iloc[j]
        assert row["normal"] == normal, cond
        named = {"normality-rejected": p < 0.05, "skewed": abs(g1) > 1, "outliers": bool(out)}
        for rule, holds in named.items():
            assert (f"{cond} (" in text.get(rule, "") or f"{cond}: " in text.get(rule, "")) \
                == holds, (rule, cond)


# --------------------------------------------------------------------------------------------
# finding 14: wording
# --------------------------------------------------------------------------------------------
# the reviewer's 5-participant file: collisions NA = RB for everyone, ASC differs for two
S3_TIME = [[100, 110, 120], [110, 100, 125], [105, 105, 130], [120, 120, 119], [90, 90, 140]]
S3_COLL = [[0, 0, 1], [1, 1, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]


def test_exact_floor_counts_non_zero_differences_pair_by_pair():
    from assistme_study.report.statements import study_statements

    res = am.analyse(am.trials_from_frame(_long(S3_TIME, S3_COLL)), posthoc="sign-flip",
                     metrics="collisions")
    x = np.asarray(S3_COLL)
    assert [int(np.count_nonzero(x[:, i] - x[:, j])) for i, j in ((0, 1), (0, 2), (1, 2))] \
        == [0, 2, 2]
    floor = [str(s) for s in study_statements(res) if s.rule == "exact-floor"]
    assert floor == [
        "With n non-zero paired differences the exact sign-flip permutation test cannot give p "
        f"below 2/2^n; for collisions, NA {M} ASC has 2 (p \u2265 2/2^2 = 0.5), RB {M} ASC has "
        f"2 (p \u2265 2/2^2 = 0.5) and NA {M} RB none (equal in every block): at this n no "
        "pair of collisions can reach p < 0.05."]
    note = [n for n in res["collisions"].notes if "per pair" in n]
    assert note == ["non-zero paired differences per pair: NA-RB 0; NA-ASC 2; RB-ASC 2; with n "
                    "of them the exact two-sided sign-flip permutation p-value cannot be below "
                    "2/2^n (here at least 2/2^2 = 0.5): at this n no pair can reach p < 0.05"]
    assert not any("whatever the data" in s for s in [*study_statements(res), *res.notes,
                                                        *res["collisions"].notes])


def test_sign_flip_mean_difference_carries_the_unit_and_t_minus_its_sign():
    # NA - RB = 10, 12, 9, 11, 13, 10, 12, 11 s: the mean 11 s, every sign positive
    d = [10, 12, 9, 11, 13, 10, 12, 11]
    times = [[120 + x, 120, 150 + 3 * i] for i, x in enumerate(d)]
    res = am.analyse(am.trials_from_frame(_long(times, [[0, 0, 0]] * 8)), metrics="time",
                     posthoc="sign-flip")
    apa = am.study_apa(res)["metrics"]["time"]["posthoc"][0]
    assert apa == "mean difference = 11.00 s, p = .008"    # 2/2^8 = .0078: all signs alike
    res = am.analyse(am.trials_from_frame(_long(times, [[0, 0, 0]] * 8)), metrics="time",
                     posthoc="wilcoxon-exact")
    from assistme_study.report.statements import study_statements

    text = " ".join(study_statements(res))
    assert f"lower: RB, T+ = 36 against T{M} = 0 for NA {M} RB" in text and "T- " not in text


def test_paper_comparison_marks_the_degenerate_conover_p(tmp_path):
    from scipy import stats

    t = am.load_trials("data/paper_trials_long.csv")
    s = (t.wide("time_s") + 5 * t.wide("collisions")).to_numpy()
    r = stats.rankdata(s, axis=1)
    assert (r == r[0]).all()       # every participant ranks the score alike: t is infinite
    out = tmp_path / "rep"
    done = run_cli("report", "data/paper_trials_long.csv", "--compare", "paper", "--out", out,
                   "-q")
    assert done.returncode == 0, done.stderr
    md = (out / "report.md").read_text()
    for pair in ("NA-RB", "NA-ASC", "RB-ASC"):
        assert f"| Durbin-Conover p, {pair} | < .001 | 0 (degenerate) | yes | yes | 5 |" in md
    assert "| outliers (Tukey hinges, 1.5 steps) | none | 0 | yes | no | 5 |" in md


# --------------------------------------------------------------------------------------------
# finding 5: the same notes in the text, the Markdown and the JSON
# --------------------------------------------------------------------------------------------
ORDER6 = [[1, 2, 3], [2, 3, 1], [3, 1, 2], [1, 3, 2], [1, 2, 3], [2, 1, 3]]
TIMES6 = [[120, 110, 100], [125, 118, 101], [130, 111, 109], [128, 117, 104],
          [121, 119, 103], [126, 112, 108]]
COLLS6 = [[1, 0, 0], [2, 1, 0], [0, 1, 1], [1, 0, 0], [3, 0, 1], [0, 0, 0]]


def _flat(text):
    return " ".join(text.split())


def _three_formats(tmp_path, frame, *extra):
    path = _write(tmp_path, frame)
    out = {}
    for fmt in ("text", "markdown", "json"):
        done = run_cli("analyse", path.name, "--format", fmt, *extra, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        out[fmt] = done.stdout
    return out["text"], out["markdown"], json.loads(out["json"])


def test_unfinished_trial_reason_is_in_every_format(tmp_path):
    completed = [[1, 1, 1]] * 5 + [[1, 0, 1]]        # P6's RB stopped before the goal
    frame = _long(TIMES6, COLLS6, completed=completed)
    text, md, js = _three_formats(tmp_path, frame)
    # by hand: header line 1, P6's RB is the 17th row (5 x 3 + 2), so line 18
    where = "study.csv:18 (participant P6, condition RB)"
    for shown in (_flat(text), md, " ".join(js["notes"])):
        assert "completed = 0" in shown and where in shown, shown[:400]
        assert "dropped listwise: P6 (no RB)" in shown
    # the rule's condition false: every trial finished, no such note anywhere
    text, md, js = _three_formats(tmp_path, _long(TIMES6, COLLS6, completed=[[1, 1, 1]] * 6))
    for shown in (text, md, json.dumps(js)):
        assert "completed = 0" not in shown and "dropped listwise" not in shown


def test_order_sentences_are_in_the_json_too(tmp_path):
    text, md, js = _three_formats(tmp_path, _long(TIMES6, COLLS6, order=ORDER6))
    # by hand from ORDER6: NA at positions 1,2,3,1,1,2; RB 2,3,1,3,2,1; ASC 3,1,2,2,3,3
    design = ("The presentation order was not counterbalanced (from the order column): times "
              "each condition was driven first/second/third: NA 3/2/1; RB 2/2/2; ASC 1/2/3; "
              "condition and position are partly confounded.")
    notes = js["order"]["notes"]
    assert notes[0] == design, notes
    # one sentence on Friedman's test of position per metric, in every format alike
    assert len(notes) == 4 and all("Friedman's test of position" in n for n in notes[1:])
    for n in notes:
        assert n in _flat(text) and n.replace("_", "\\_") in md, n
    # the rule's condition false: no order column, no order sentences
    text, md, js = _three_formats(tmp_path, _long(TIMES6, COLLS6))
    assert js["order"] is None
    assert "presentation order" not in text.lower() and "presentation order" not in md.lower()


def test_order_note_for_some_participants_reaches_every_format(tmp_path):
    order = [*ORDER6[:4], [1, 1, 3], ORDER6[5]]       # P5: NA and RB share position 1
    text, md, js = _three_formats(tmp_path, _long(TIMES6, COLLS6, order=order))
    note = "participant P5: two conditions share a position; left out of the order analysis"
    assert note in js["order"]["notes"] and note in _flat(text) and note in md
    from assistme_study.report.statements import order_statements

    res = am.analyse(am.trials_from_frame(_long(TIMES6, COLLS6, order=order)))
    said = [s for s in order_statements(res) if s.rule == "order-note"]
    assert [str(s) for s in said] == [f"Presentation order: {note}"]
    # the 5 others, by hand: NA at 1,2,3,1,2; RB 2,3,1,3,1; ASC 3,1,2,2,3
    assert "NA 2/2/1; RB 2/1/2; ASC 1/2/2" in js["order"]["notes"][1]
    # every participant's positions distinct: no such note
    res = am.analyse(am.trials_from_frame(_long(TIMES6, COLLS6, order=ORDER6)))
    assert not [s for s in order_statements(res) if s.rule == "order-note"]


def test_sensitivity_notes_in_the_json_with_the_text_ones():
    # the paper's times and collisions: the score's chi-square p crosses 0.05 at alpha = 17
    # (scipy on alpha 16 and 17 below), and the JSON says the range the text says
    from scipy import stats

    t = am.load_trials("data/paper_trials_long.csv")
    p = {a: stats.friedmanchisquare(*(t.wide("time_s") + a * t.wide("collisions")).to_numpy()
                                    .T).pvalue for a in (16, 17)}
    assert p[16] < 0.05 <= p[17]
    js = run_cli("analyse", "data/paper_trials_long.csv", "--sensitivity", "auto",
                 "--format", "json")
    text = run_cli("analyse", "data/paper_trials_long.csv", "--sensitivity", "auto")
    notes = json.loads(js.stdout)["sensitivity_notes"]
    assert "chi-square p < 0.05 for alpha in [0, 17) only" in notes[0]
    assert all(n in _flat(text.stdout) for n in notes)
    # without --sensitivity auto the JSON has neither the table nor its notes
    js = json.loads(run_cli("analyse", "data/paper_trials_long.csv", "--format", "json").stdout)
    assert "sensitivity" not in js and "sensitivity_notes" not in js


# --------------------------------------------------------------------------------------------
# adversarial finding 12: --compare paper at another alpha than the paper's 5 s
# --------------------------------------------------------------------------------------------
def test_compare_paper_at_alpha_10_compares_the_score_at_the_papers_alpha(tmp_path):
    # the paper's table by hand: NA times 111, 125, 102, 110 s with 0, 1, 0, 1 collisions
    mean_na = {5: (111 + 125 + 102 + 110) / 4 + 5 * 0.5, 10: 112 + 10 * 0.5}
    assert mean_na == {5: 114.5, 10: 117.0}        # the paper prints 115 (alpha = 5)
    out = tmp_path / "rep"
    done = run_cli("report", "data/paper_trials_long.csv", "--compare", "paper", "--alpha",
                   "10", "--out", out, "-q")
    assert done.returncode == 0, done.stderr
    md = (out / "report.md").read_text()
    comp = pd.read_csv(out / "tables" / "paper_comparison.csv", keep_default_na=False)
    row = comp.set_index("quantity").loc["mean score, NA"]
    assert float(row["toolkit"]) == mean_na[5] and float(row["alpha"]) == 5
    assert comp.set_index("quantity").loc["Friedman p, time", "alpha"] == ""
    desc = pd.read_csv(out / "tables" / "score_descriptives.csv",
                       keep_default_na=False).set_index("condition")
    assert desc.loc["NA", "mean"] == mean_na[10]     # the report's own score: alpha = 10
    assert ("The paper's score is t + 5 c (alpha = 5 s per collision); this report's analysis "
            "uses alpha = 10, so the comparison's 18 score numbers are computed at the "
            "paper's alpha = 5") in md
    assert "All 22 numbers the paper prints for its study are reproduced" in md
    # the rule's condition false: at the paper's alpha no such sentence
    done = run_cli("report", "data/paper_trials_long.csv", "--compare", "paper", "--alpha",
                   "5", "--out", tmp_path / "rep5", "-q")
    assert done.returncode == 0, done.stderr
    assert "The paper's score is t + 5 c" not in (tmp_path / "rep5" / "report.md").read_text()


def test_paper_comparison_without_trials_labels_score_rows_at_another_alpha():
    from assistme_study.report.build import _alpha_statement, paper_comparison

    t = am.load_trials("data/paper_trials_long.csv")
    res = am.analyse(t, alpha=10, metrics="score", effects=False, order=False)
    comp = paper_comparison(res).set_index("quantity")
    # by hand at alpha = 10: NA's mean score 117 is not the paper's 115 (alpha = 5)
    assert comp.loc["mean score, NA", "toolkit"] == 117 and not comp.loc["mean score, NA",
                                                                          "agrees"]
    assert set(comp["alpha"]) == {10}
    said = " ".join(_alpha_statement(comp.reset_index(), 10))
    assert "score numbers are at alpha = 10" in said and "a difference in them is expected" in said
    assert _alpha_statement(paper_comparison(am.analyse(t, metrics="score")), 5) == []


# --------------------------------------------------------------------------------------------
# finding 13: each note its own paragraph when rendered; headings in sentence case
# --------------------------------------------------------------------------------------------
def _rendered(md):
    """(headings, paragraphs inside block quotes) as a CommonMark renderer sees them."""
    from markdown_it import MarkdownIt

    tokens = MarkdownIt("commonmark").enable("table").parse(md)
    heads, quoted, depth = [], [], 0
    for i, tok in enumerate(tokens):
        if tok.type == "blockquote_open":
            depth += 1
        elif tok.type == "blockquote_close":
            depth -= 1
        elif tok.type == "heading_open":
            heads.append(tokens[i + 1].content)
        elif tok.type == "inline" and depth and tokens[i - 1].type == "paragraph_open":
            quoted.append(tok.content)
    return heads, quoted


def _sentence_case(heading):
    first = heading.lstrip("\\")[:1]
    return first.isupper() or not first.isalpha()


def test_markdown_notes_render_one_paragraph_each_and_headings_in_sentence_case(tmp_path):
    completed = [[1, 1, 1]] * 5 + [[1, 0, 1]]
    frame = _long(TIMES6, COLLS6, completed=completed, order=ORDER6)
    path = _write(tmp_path, frame)
    md = run_cli("analyse", path.name, "--format", "markdown", cwd=tmp_path).stdout
    js = json.loads(run_cli("analyse", path.name, "--format", "json", cwd=tmp_path).stdout)
    heads, quoted = _rendered(md)
    # every note of the JSON is one rendered paragraph, none merged with another
    notes = [*js["notes"], *(n for m in js["metrics"].values() for n in m["notes"]),
             *js["order"]["notes"]]
    assert sorted(" ".join(q.replace("\\", "").split()) for q in quoted) == sorted(notes)
    assert [h for h in heads if not _sentence_case(h)] == []
    assert "Score: descriptives" in heads and "Presentation order: APA" in heads
    # the report: notes of its tables separate too, headings in sentence case
    out = tmp_path / "rep"
    assert run_cli("report", path, "--out", out, "-q").returncode == 0
    heads, quoted = _rendered((out / "report.md").read_text())
    want = [n for m in js["metrics"].values() for n in m["notes"]]
    assert sorted(" ".join(q.replace("\\", "").split()) for q in quoted) == sorted(want)
    assert [h for h in heads if not _sentence_case(h)] == []
    assert "Results in APA style, score" in heads


# --------------------------------------------------------------------------------------------
# finding 9: what the README and --help say is what the program does
# --------------------------------------------------------------------------------------------
def test_strict_help_names_unfinished_trials_and_strict_refuses_them(tmp_path):
    import re

    helped = " ".join(run_cli("analyse", "--help").stdout.split())
    assert re.search(r"--strict Make incomplete blocks and unfinished trials \(completed = 0\) "
                     r"an error", helped), helped
    path = _write(tmp_path, _long(TIMES6, COLLS6, completed=[[1, 1, 1]] * 5 + [[1, 0, 1]]))
    done = run_cli("analyse", path.name, "--strict", cwd=tmp_path)
    assert done.returncode == 2 and "study.csv:18" in done.stderr and "unfinished" in done.stderr
    # the condition false: every trial finished, --strict runs
    path = _write(tmp_path, _long(TIMES6, COLLS6, completed=[[1, 1, 1]] * 6))
    assert run_cli("analyse", path.name, "--strict", cwd=tmp_path).returncode == 0


def test_readme_lists_every_report_option_once():
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    helped = run_cli("report", "--help").stdout
    options = set(re.findall(r"^\s+(?:-\w, )?(--[a-z-]+)", helped, flags=re.M)) - {"--help"}
    assert {"--posthoc", "--sections", "--compare", "--quiet"} <= options
    paras = [p for p in readme.split("\n\n") if p.startswith("`report FILES... --out DIR`")]
    assert len(paras) == 1, "report described in one paragraph"
    missing = [o for o in options if o not in paras[0] and o != "--out"]
    assert missing == [], missing


def test_readme_says_where_the_alpha_range_is_stated():
    text = run_cli("analyse", "data/paper_trials_long.csv").stdout
    auto = run_cli("analyse", "data/paper_trials_long.csv", "--sensitivity", "auto").stdout
    rng = "for alpha in [0, 17) only"
    assert rng not in text and rng in _flat(auto)     # as the README now says
    from pathlib import Path

    readme = " ".join((Path(__file__).resolve().parents[1] / "README.md").read_text().split())
    assert "With `--sensitivity auto` the text and Markdown output" in readme
    assert "The text output states the α range" not in readme


# --------------------------------------------------------------------------------------------
# finding 14 (rest): the power section names a simulated source in words
# --------------------------------------------------------------------------------------------
def test_power_section_names_the_simulated_pool_not_its_placeholder():
    from types import SimpleNamespace

    from assistme_study.planning.sources import _trials_source
    from assistme_study.report.power_section import _source_text
    from assistme_study.report.simulation_section import SEED

    # a simulated study's trial table is named "<simulation>" (sim/study.py), 5 participants
    sim = am.trials_from_frame(_long(TIMES6[:5], COLLS6[:5]), name="<simulation>")
    res = SimpleNamespace(source=_trials_source(sim).label)
    assert "<simulation>" in res.source                 # what power() itself says
    said = _source_text(res, "impaired", ("study", "simulation", "power"))
    assert said == ("resampled from the simulation section's impaired pool (5 simulated "
                    f"participants, seed {SEED})")
    # no simulation section in the report: the pool is not named after it
    assert _source_text(res, "impaired", ("power",)) == (
        f"resampled from a simulated impaired pool (5 simulated participants, seed {SEED})")
    # a real study's source (condition false): left as power() says it
    real = SimpleNamespace(source="resampled from data/paper_trials_long.csv (4 participants)")
    assert _source_text(real, "resampled") == real.source


# --------------------------------------------------------------------------------------------
# finding 12: the text fits COLUMNS, with hanging indents and whole APA expressions
# --------------------------------------------------------------------------------------------
def _blocks(text, first, rest):
    """Each item printed as a line starting ``first`` plus its continuation lines starting
    ``rest``, joined back into one string (a continuation at another indent fails)."""
    lines, out, i = text.splitlines(), [], 0
    while i < len(lines):
        if lines[i].startswith(first) and not lines[i].startswith(rest):
            item = [lines[i][len(first):]]
            while (i + 1 < len(lines) and lines[i + 1].startswith(rest)
                   and lines[i + 1][len(rest):][:1] not in ("", " ")):
                i += 1
                item.append(lines[i][len(rest):])
            out.append(item)
        i += 1
    return out


@pytest.mark.parametrize("columns", [40, 60, 100])
def test_text_layout_fits_columns_with_hanging_indents(tmp_path, columns):
    from rich.cells import cell_len

    completed = [[1, 1, 1]] * 5 + [[1, 0, 1]]
    path = _write(tmp_path, _long(TIMES6, COLLS6, completed=completed, order=ORDER6))
    env = {"COLUMNS": str(columns)}
    text = run_cli("analyse", path.name, cwd=tmp_path, env=env).stdout
    js = json.loads(run_cli("analyse", path.name, "--format", "json", cwd=tmp_path).stdout)
    assert max(cell_len(x) for x in text.splitlines()) <= columns
    # every note of the JSON: "note: " then continuation lines under its text
    notes = [" ".join(" ".join(b).split()) for b in
             [*_blocks(text, "note: ", "      "), *_blocks(text, "  note: ", "        ")]]
    want = [*js["notes"], *(n for m in js["metrics"].values() for n in m["notes"]),
            *js["order"]["notes"]]
    assert sorted(notes) == sorted(want)
    # every APA string: its lines under a 6-space hanging indent, never split inside
    # "p = .018", "t(8) = -2.41", "chi2(2, N = 5)" or "CI [a, b]"
    apa = [" ".join(b) for b in _blocks(text, "  ", "      ")]
    for m in js["metrics"].values():
        assert "Friedman: " + m["friedman"]["apa"] in apa
        for r in m["posthoc"]:
            assert any(x.endswith(": " + r["apa"]) for x in apa), r["apa"]
        for r in m["effects"]:
            assert any(x.endswith(": " + r["apa"]) for x in apa), r["apa"]
    for block in _blocks(text, "  ", "      "):
        for line in block:
            # a line ends between expressions (after a comma), never inside one
            assert not line.rstrip().endswith(("=", " p", "<", ">", "(", "[")), block
            assert not line.startswith(("= ", "< ", "> ", "N = ", ".")), block
    # a title on one line when the console is wide enough (it was wrapped at the table's
    # width before); wrapped under a 4-space indent when it is not
    title = "Score: paired effect sizes (a - b; Hodges-Lehmann with distribution-free interval)"
    lines = text.splitlines()
    if columns >= len(title):
        assert title in lines
    else:
        i = next(i for i, x in enumerate(lines) if x.startswith("Score: paired effect"))
        more = [x for x in lines[i + 1:i + 4] if x.startswith("    ")]
        assert more and " ".join([lines[i], *(x.strip() for x in more)]).startswith(title)


def test_paper_comparison_names_the_outlier_rule_that_counted():
    """The outlier row names the fences the analysis used (it said 'Tukey hinges' under
    --outliers quantile too); its count is recomputed here from the type-7 quartiles."""
    from assistme_study.report.build import paper_comparison

    t = am.load_trials("data/paper_trials_long.csv")
    res = am.analyse(t, outlier_rule="quantile", effects=False, order=False)
    comp = paper_comparison(res, t)
    row = comp.loc[comp["quantity"].str.startswith("outliers")].iloc[0]
    assert row["quantity"] == "outliers (type-7 quartiles, 1.5 steps)"
    s = t.wide("time_s") + 5 * t.wide("collisions")
    q1, q3 = s.quantile(0.25), s.quantile(0.75)      # pandas' default: type 7
    n_out = int(((s < q1 - 1.5 * (q3 - q1)) | (s > q3 + 1.5 * (q3 - q1))).sum().sum())
    assert row["toolkit"] == n_out
    tukey = paper_comparison(am.analyse(t, effects=False, order=False), t)
    assert "outliers (Tukey hinges, 1.5 steps)" in set(tukey["quantity"])
