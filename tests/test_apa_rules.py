"""The rule table of the APA strings (``report/apa.py``): every conditional clause of every
public formatting function, with an input on which it must appear and one on which it must
not. The expected strings are written by hand from the APA 7th edition rules the module
states (two decimals; p with three and no leading zero, ``< .001``, ``> .999``; no leading
zero for quantities bounded by 1; a minus sign U+2212; df whole or with two decimals).

``test_every_public_function_has_rows`` fails when a formatting function is added to
``apa.__all__`` without rows.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import pandas as pd
import pytest

import assistme_study as am
from assistme_study.report import apa

NAN = math.nan
M = "\u2212"                         # the minus sign


def _friedman(**kw):
    base = {"df": 2, "n": 10, "statistic": 15.2, "pvalue": 0.0005, "kendall_w": 0.76,
            "exact_pvalue": None}
    return SimpleNamespace(**{**base, **kw})


def _anova(**kw):
    base = {"F": 12.345, "df1": 2, "df2": 18, "pvalue": 0.0004, "sphericity": True,
            "eps": NAN, "p_gg": NAN, "ng2": NAN}
    return {**base, **kw}


# (function, clause): (call on which the clause shows, its text, call on which it does not,
#                      its text)
ROWS = {
    ("p_apa", "below .001"): (lambda: apa.p_apa(0.0004), "p < .001",
                              lambda: apa.p_apa(0.001), "p = .001"),
    ("p_apa", "above .999"): (lambda: apa.p_apa(0.9996), "p > .999",
                              lambda: apa.p_apa(0.999), "p = .999"),
    ("p_apa", "not available"): (lambda: apa.p_apa(NAN), "p n/a",
                                 lambda: apa.p_apa(0.5), "p = .500"),
    ("p_apa", "another name"): (lambda: apa.p_apa(0.018, name="exact p"), "exact p = .018",
                                lambda: apa.p_apa(0.018), "p = .018"),
    ("bounded", "leading zero dropped"): (lambda: apa.bounded(-0.6), f"{M}.60",
                                          lambda: apa.bounded(1.0), "1.00"),
    ("bounded", "not available"): (lambda: apa.bounded(NAN), "n/a",
                                   lambda: apa.bounded(0.76), ".76"),
    ("number", "minus sign"): (lambda: apa.number(-2.5), f"{M}2.50",
                               lambda: apa.number(2.5), "2.50"),
    ("number", "no negative zero"): (lambda: apa.number(-0.001), "0.00",
                                     lambda: apa.number(-0.01), f"{M}0.01"),
    ("number", "infinity"): (lambda: apa.number(-math.inf), f"{M}\u221e",
                             lambda: apa.number(1e6), "1000000.00"),
    ("number", "not available"): (lambda: apa.number(None), "n/a",
                                  lambda: apa.number(0, places=3), "0.000"),
    ("friedman_apa", "exact p appended"): (
        lambda: apa.friedman_apa(_friedman(exact_pvalue=0.0046), exact=True),
        "\u03c7\u00b2(2, N = 10) = 15.20, p < .001, W = .76, exact p = .005",
        lambda: apa.friedman_apa(_friedman(exact_pvalue=None), exact=True),
        "\u03c7\u00b2(2, N = 10) = 15.20, p < .001, W = .76"),
    ("friedman_apa", "exact p only when asked"): (
        lambda: apa.friedman_apa(_friedman(exact_pvalue=0.2), exact=True),
        "\u03c7\u00b2(2, N = 10) = 15.20, p < .001, W = .76, exact p = .200",
        lambda: apa.friedman_apa(_friedman(exact_pvalue=0.2)),
        "\u03c7\u00b2(2, N = 10) = 15.20, p < .001, W = .76"),
    ("pair_apa", "conover degenerate"): (
        lambda: apa.pair_apa({"statistic": math.inf, "df": 6, "pvalue": 0.0}, "conover"),
        "t(6) = \u221e, p < .001 (degenerate: zero rank variance, every participant ranks "
        "the conditions alike)",
        lambda: apa.pair_apa({"statistic": 2.449, "df": 6, "pvalue": 0.0498}, "conover"),
        "t(6) = 2.45, p = .050"),
    ("pair_apa", "adjusted p named"): (
        lambda: apa.pair_apa({"statistic": 2.449, "df": 6, "pvalue": 0.0498, "p_adj": 0.1},
                             "conover", "holm"),
        "t(6) = 2.45, Holm-adjusted p = .100",
        lambda: apa.pair_apa({"statistic": 2.449, "df": 6, "pvalue": 0.0498, "p_adj": 0.1},
                             "conover", "none"),
        "t(6) = 2.45, p = .050"),
    ("pair_apa", "wilcoxon effect size r"): (
        lambda: apa.pair_apa({"statistic": 45.0, "pvalue": 0.0039, "n": 10, "r": 0.886},
                             "wilcoxon-exact"),
        "V = 45, p = .004, r = Z/\u221a10 = .89",
        lambda: apa.pair_apa({"statistic": 45.0, "pvalue": 0.0039, "n": 10, "r": NAN},
                             "wilcoxon-exact"),
        "V = 45, p = .004"),
    ("pair_apa", "wilcoxon half-integer V"): (
        lambda: apa.pair_apa({"statistic": 47.5, "pvalue": 0.047, "n": 10},
                             "wilcoxon-exact"),
        "V = 47.5, p = .047",
        lambda: apa.pair_apa({"statistic": 47.0, "pvalue": 0.047, "n": 10},
                             "wilcoxon-exact"),
        "V = 47, p = .047"),
    ("pair_apa", "sign-flip mean difference"): (
        lambda: apa.pair_apa({"statistic": -4.2, "pvalue": 0.031}, "sign-flip"),
        f"mean difference = {M}4.20, p = .031",
        lambda: apa.pair_apa({"statistic": -4.2, "df": 6, "pvalue": 0.031}, "conover"),
        f"t(6) = {M}4.20, p = .031"),
    ("effect_apa", "interval at its attained level"): (
        lambda: apa.effect_apa({"hl_estimate": -12.5, "ci_low": -25.0, "ci_high": -3.0,
                                "ci_level": 0.96875, "rank_biserial": NAN}, " s"),
        f"HL = {M}12.50 s, 96.9% CI [{M}25.00, {M}3.00]",
        lambda: apa.effect_apa({"hl_estimate": -12.5, "ci_low": NAN, "ci_high": NAN,
                                "ci_level": NAN, "rank_biserial": NAN}, " s"),
        f"HL = {M}12.50 s"),
    ("effect_apa", "rank-biserial"): (
        lambda: apa.effect_apa({"hl_estimate": 1.0, "ci_level": None,
                                "rank_biserial": -0.6}, "", 1),
        f"HL = 1.0, r_rb = {M}.60",
        lambda: apa.effect_apa({"hl_estimate": 1.0, "ci_level": None,
                                "rank_biserial": None}, "", 1),
        "HL = 1.0"),
    ("rm_anova_apa", "Greenhouse-Geisser"): (
        lambda: apa.rm_anova_apa(_anova(sphericity=False, eps=0.6, p_gg=0.045, pvalue=0.02)),
        "F(1.20, 10.80) = 12.35, p = .045 (Greenhouse-Geisser), \u03b5 = .60",
        lambda: apa.rm_anova_apa(_anova(sphericity=True, eps=0.6, p_gg=0.045, pvalue=0.02)),
        "F(2, 18) = 12.35, p = .020, \u03b5 = .60"),
    ("rm_anova_apa", "generalized eta squared"): (
        lambda: apa.rm_anova_apa(_anova(ng2=0.214)),
        "F(2, 18) = 12.35, p < .001, \u03b7\u00b2G = .21",
        lambda: apa.rm_anova_apa(_anova()), "F(2, 18) = 12.35, p < .001"),
    ("paired_t_apa", "adjusted p named"): (
        lambda: apa.paired_t_apa({"statistic": 3.21, "df": 9, "pvalue": 0.011,
                                  "p_adj": 0.033}, "bonferroni"),
        "t(9) = 3.21, Bonferroni-adjusted p = .033",
        lambda: apa.paired_t_apa({"statistic": 3.21, "df": 9, "pvalue": 0.011,
                                  "p_adj": 0.033}),
        "t(9) = 3.21, p = .011"),
}


def _frame(V, order=None):
    rows = []
    for i, v in enumerate(V):
        for j, c in enumerate(("NA", "RB", "ASC")):
            r = {"participant": f"P{i}", "condition": c, "time_s": 100.0 + 2 * v[j],
                 "collisions": int(v[j])}
            if order is not None:
                r["order"] = order[i][j]
            rows.append(r)
    return am.trials_from_frame(pd.DataFrame(rows))


@pytest.fixture(scope="module")
def studies():
    # normal-looking data (the parametric alternative is computed) with a balanced order;
    # skewed data (it is not) without an order
    normal = [[5, 5, 3], [4, 5, 5], [4, 4, 3], [8, 4, 4], [3, 2, 0], [7, 5, 4], [5, 4, 1],
              [10, 6, 4]]
    order = [(1, 2, 3), (2, 3, 1), (3, 1, 2)] * 2 + [(1, 2, 3), (2, 3, 1)]
    skewed = [[0, 1, 2], [0, 2, 3], [0, 1, 3], [1, 2, 3], [0, 2, 4], [20, 1, 2]]
    return {"normal": am.analyse(_frame(normal, order), alpha=5),
            "skewed": am.analyse(_frame(skewed), alpha=5)}


def _keys(d, name="score"):
    return set(d["metrics"][name])


AGGREGATE_ROWS = {
    ("study_apa", "parametric alternative"): (
        lambda s: "rm_anova" in _keys(apa.study_apa(s["normal"]))
        and "paired_t" in _keys(apa.study_apa(s["normal"])),
        lambda s: "rm_anova" not in _keys(apa.study_apa(s["skewed"]))),
    ("study_apa", "order"): (lambda s: "order" in apa.study_apa(s["normal"]),
                             lambda s: "order" not in apa.study_apa(s["skewed"])),
    ("apa_lines", "order block"): (
        lambda s: "Presentation order: APA" in dict(apa.apa_lines(s["normal"])),
        lambda s: "Presentation order: APA" not in dict(apa.apa_lines(s["skewed"]))),
    ("apa_lines", "rm-ANOVA line"): (
        lambda s: any(x.startswith("rm-ANOVA") for x in dict(apa.apa_lines(s["normal"]))[
            "Score: APA"]),
        lambda s: not any(x.startswith("rm-ANOVA") for x in dict(apa.apa_lines(s["skewed"]))[
            "Score: APA"])),
}


def test_every_public_function_has_rows():
    funcs = {n for n in apa.__all__ if callable(getattr(apa, n)) and not isinstance(
        getattr(apa, n), dict)}
    covered = {f for f, _ in ROWS} | {f for f, _ in AGGREGATE_ROWS}
    assert funcs == covered, (funcs - covered, covered - funcs)


@pytest.mark.parametrize("key", sorted(ROWS), ids=lambda k: f"{k[0]}: {k[1]}")
def test_clause_shows_where_it_must_and_not_elsewhere(key):
    present, text, absent, other = ROWS[key]
    assert present() == text
    assert absent() == other
    assert text != other


@pytest.mark.parametrize("key", sorted(AGGREGATE_ROWS), ids=lambda k: f"{k[0]}: {k[1]}")
def test_aggregate_parts_follow_the_results(key, studies):
    present, absent = AGGREGATE_ROWS[key]
    assert present(studies)
    assert absent(studies)
