"""The report's sentences about a study, each produced by a rule on the results.

Every function returns a list of sentences; a sentence is there only when its condition holds
on the data in hand, and it carries the numbers it rests on. Nothing here is fixed text about
one particular study: the same rules describe the reference study and the reader's own.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .._text import fixed, fmt

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from ..analysis import MetricAnalysis, StudyAnalysis

__all__ = ["LEVEL", "FEW_PAIRS", "RULES", "Sentence", "study_statements", "metric_statements",
           "sensitivity_statements", "order_statements", "significant"]

#: Significance level of the statements (the tests themselves report exact p-values).
LEVEL = 0.05

#: Below this many non-zero paired differences a rank-biserial r_rb gets a caution.
FEW_PAIRS = 5

#: Every rule that can put a sentence in the report: its id and the condition under which
#: the sentence appears (``tests/test_statement_rules.py`` holds, for each, data on which
#: it must appear and data on which it must not, under every post-hoc method and metric).
RULES: dict[str, str] = {
    "dropped-listwise": "some participants lack a condition and are left out listwise",
    "best-single": "exactly one condition has the lowest mean",
    "best-shared": "several conditions, not all, share the lowest mean",
    "best-all-equal": "every condition has the same mean",
    "all-tied": "every block is tied (all conditions equal within each participant)",
    "means-ranks-disagree": "the lowest mean and the lowest mean rank name different "
                            "(single) conditions",
    "omnibus-significant": "Friedman's p (the exact p where there is one) is below LEVEL",
    "omnibus-not-significant": "Friedman's p (the exact p where there is one) is not below "
                               "LEVEL, not every block tied",
    "chi2-exact-disagree": "the chi-square p and the exact p fall on different sides of LEVEL",
    "conover-degenerate": "Conover post-hoc tests and every participant ranks the conditions "
                          "identically (W = 1)",
    "pair-tied": "two conditions are equal in every block",
    "pairs-exploratory": "post-hoc tests after an omnibus test that is not significant",
    "pairs-significant": "a pair not tied everywhere has a (adjusted) p below LEVEL; not a "
                         "degenerate Conover test",
    "pairs-none": "no such pair; not a degenerate Conover test",
    "conover-floor": "Conover post-hoc tests, a pair below LEVEL whose differing participants "
                     "are too few for an exact paired test to reach LEVEL",
    "exact-floor": "exact paired post-hoc tests (Wilcoxon, sign-flip) where no pair has enough "
                   "non-zero differences to reach LEVEL",
    "effects": "paired effect sizes were computed (not every block tied)",
    "effects-few-pairs": "some pair's r_rb rests on 1 to FEW_PAIRS - 1 non-zero paired "
                         "differences",
    "parametric": "the parametric alternative was computed (its Shapiro-Wilk checks pass)",
    "friedman-floor": "an exact p and a smallest attainable exact p (k!)^(1-n) of at least "
                      "0.001 (first metric)",
    "normality-rejected": "Shapiro-Wilk rejects normality in some condition",
    "normality-not-rejected": "Shapiro-Wilk computable in some condition and rejecting in none",
    "normality-not-computable": "Shapiro-Wilk computable in no condition (fewer than 3 "
                                "values or no spread in each)",
    "skewed": "some condition's skewness G1 is beyond the normality table's limit (|G1| > 1)",
    "parametric-not-reported": "a check of the parametric alternative rejects normality",
    "parametric-not-computable": "a check of the parametric alternative is not computable "
                                 "(fewer than 3 values or no spread)",
    "parametric-reported": "every check of the parametric alternative passes",
    "outliers": "some condition has values outside its outlier fences",
    "alpha-same": "the score's Friedman result is on the same side of LEVEL for every alpha",
    "alpha-depends": "the score's Friedman result is below LEVEL for some alphas, not others",
    "alpha-best-changes": "the condition with the lowest mean score changes with alpha",
    "order-note": "the presentation order is present but unusable, for some participants "
                  "or all (a note says why)",
    "order-confounded": "every participant drove the conditions in the same order",
    "order-complete": "every one of the k! orders was used equally often",
    "order-balanced": "each condition equally often at each position, not every order used",
    "order-partial": "the orders used are neither complete, balanced nor one",
    "position-effect": "Friedman's test of position is significant",
    "position-no-effect": "Friedman's test of position is not significant (not every block "
                          "tied)",
}


class Sentence(str):
    """A sentence of the report: a ``str`` that also names the rule that produced it
    (``rule``, a key of :data:`RULES`) and the metric it is about (``metric``; None for a
    sentence about the study as a whole)."""

    rule: str
    metric: str | None

    def __new__(cls, text: str, rule: str, metric: str | None = None):
        obj = super().__new__(cls, text)
        obj.rule, obj.metric = rule, metric
        return obj

    def __reduce__(self):
        return (Sentence, (str(self), self.rule, self.metric))


def _say(rule: str, metric: str | None, text: str) -> Sentence:
    """The sentence of a registered rule (an unregistered id is a programming error)."""
    if rule not in RULES:
        raise KeyError(f"statement rule {rule!r} is not registered in RULES")
    return Sentence(text, rule, metric)


_UNITS = {"score": " s", "time": " s", "collisions": ""}
_NOUNS = {"score": "score", "time": "completion time", "collisions": "number of collisions"}


def _n(n: int, word: str) -> str:
    """``3 blocks``, ``1 block``."""
    return f"{n} {word}{'' if n == 1 else 's'}"


def _p(x, name: str = "p") -> str:
    """``p = .018`` / ``p < .001`` (APA style, :func:`.apa.p_apa`)."""
    from .apa import p_apa

    return p_apa(x, name=name)


def _mean_text(res: StudyAnalysis, metric: str, x: float) -> str:
    """A mean at two decimals beyond the data's resolution (integer seconds: 137.25;
    tenths: 138.68), trailing zeros dropped."""
    from ..analysis import _decimal_places

    d = _decimal_places(res.scores[metric]) if res.scores is not None else None
    if d is None or not math.isfinite(x):
        return fmt(x)
    out = fixed(x, min(d + 2, 6))
    return out.rstrip("0").rstrip(".") if "." in out else out


def _join(items: list[str]) -> str:
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def significant(f) -> tuple[bool, float, str]:
    """(significant at :data:`LEVEL`, the p-value decided on, its name).

    The exact permutation p-value decides when there is one (small designs, where the
    chi-square approximation is poor); otherwise the chi-square p-value.
    """
    if f.exact_pvalue is not None and math.isfinite(f.exact_pvalue):
        return f.exact_pvalue < LEVEL, f.exact_pvalue, "exact p"
    return bool(f.pvalue < LEVEL), f.pvalue, "p"


def _wide(res: StudyAnalysis, metric: str) -> pd.DataFrame:
    s = res.scores
    return s.pivot(index="participant", columns="condition", values=metric).reindex(
        columns=[c for c in res.conditions if (s["condition"] == c).any()])


def _means(m: MetricAnalysis) -> dict[str, float]:
    d = m.descriptives
    return dict(zip(d["condition"].astype(str), d["mean"].astype(float), strict=True))


def _friedman_text(f) -> str:
    from .apa import friedman_apa

    return friedman_apa(f, exact=True)


def _degenerate_pairs(res: StudyAnalysis, metric: str) -> tuple[bool, list[tuple[str, str]]]:
    """(every block ranks the conditions identically, pairs tied in every block)."""
    m = res[metric]
    wide = _wide(res, metric)
    tied = []
    cols = list(wide.columns)
    for i, a in enumerate(cols):
        for b in cols[i + 1:]:
            if len(wide) and bool((wide[a] == wide[b]).all()):
                tied.append((a, b))
    w = m.friedman.kendall_w
    same_ranks = w is not None and math.isfinite(w) and math.isclose(w, 1.0, abs_tol=1e-12)
    return same_ranks, tied


def _mean_ranks(res: StudyAnalysis, metric: str) -> dict[str, float]:
    """Mean within-participant rank of each condition (average ranks of the tie-resolved
    values, as Friedman's and Conover's tests rank them; 1 = lowest)."""
    import numpy as np

    from ..stats.ranks import _rank_rows

    wide = _wide(res, metric).dropna()
    if not len(wide):
        return {}
    r = _rank_rows(wide.to_numpy(dtype=float)) / 2.0
    return {str(c): float(v) for c, v in zip(wide.columns, np.mean(r, axis=0), strict=True)}


def _lowest(values: dict[str, float]) -> list[str]:
    lo = min(values.values())
    return [c for c, v in values.items() if math.isclose(v, lo, rel_tol=0, abs_tol=1e-12)]


def _disagreement(res: StudyAnalysis, metric: str, means: dict[str, float],
                  ranks: dict[str, float]) -> list[str]:
    """One sentence when the lowest mean and the lowest mean rank name different
    conditions (an outlier pulls a mean; the rank tests follow the ranks)."""
    if not means or not ranks:
        return []
    bm, br = _lowest(means), _lowest(ranks)
    if set(bm) & set(br) or len(bm) != 1 or len(br) != 1:
        return []
    a, b = bm[0], br[0]
    wide = _wide(res, metric).dropna()
    from ..stats import resolve_ties

    vals = resolve_ties(wide[[a, b]].to_numpy(dtype=float))
    n_b = int((vals[:, 1] < vals[:, 0]).sum())
    unit = _UNITS.get(metric, "")
    return [_say("means-ranks-disagree", metric,
                 f"For {metric} the means and the ranks disagree: {a} has the lowest mean "
                 f"({_mean_text(res, metric, means[a])}{unit} against {b}'s "
                 f"{_mean_text(res, metric, means[b])}{unit}) but {b} the lowest "
                 f"mean rank ({fixed(ranks[b], 2)} against {a}'s {fixed(ranks[a], 2)}; "
                 f"{n_b} of {len(wide)} "
                 f"participants had a lower {metric} under {b} than under {a}). The rank tests "
                 f"compare ranks, so their direction is the ranks', not the means'.")]


def _nonzero_pairs(res: StudyAnalysis, metric: str, a: str, b: str) -> int:
    """How many participants' values of a and b differ (what an exact paired test uses)."""
    from ..stats.paired import _diffs, _pairs

    wide = _wide(res, metric).dropna()
    vals = wide[[a, b]].to_numpy(dtype=float)
    for _, _, x, y, _ in _pairs(vals, [a, b]):
        return int((_diffs(x, y) != 0).sum())
    return 0


def _direction(res: StudyAnalysis, metric: str, method: str, row: dict,
               ranks: dict[str, float], effects: dict) -> str:
    """The direction of one pair, from the statistic the test used, with its numbers."""
    a, b = str(row["a"]), str(row["b"])
    if method == "conover":          # Conover's t compares the rank sums
        if ranks.get(a) == ranks.get(b):
            return "equal mean ranks"
        low = a if ranks[a] < ranks[b] else b
        return (f"lower: {low}, mean rank {fixed(ranks[low], 2)} against "
                f"{fixed(ranks[b if low == a else a], 2)}")
    if method == "wilcoxon-exact":   # T+ of a - b against T- = n(n+1)/2 - T+
        n = int(row["n"])
        tp = float(row["statistic"])
        tm = n * (n + 1) / 2.0 - tp
        if tp == tm:
            return f"T+ = T\u2212 = {fmt(tp)}"
        low = b if tp > tm else a
        return f"lower: {low}, T+ = {fmt(tp)} against T\u2212 = {fmt(tm)} for {a} \u2212 {b}"
    diff = float(row["statistic"])   # sign-flip: the mean difference a - b
    if diff == 0:
        return "mean difference 0"
    return (f"lower: {b if diff > 0 else a} (mean difference {a} \u2212 {b} "
            f"{'>' if diff > 0 else '<'} 0)")


_TESTS = {"conover": "Durbin-Conover", "wilcoxon-exact": "exact Wilcoxon signed-rank",
          "sign-flip": "exact sign-flip permutation"}


def _pairwise(res: StudyAnalysis, metric: str, sig: bool, p_omni: float, pname: str,
              tied: list[tuple[str, str]], same_ranks: bool) -> list[str]:
    from .apa import ADJUST_NAMES, p_apa, pair_apa

    m = res[metric]
    ph = m.posthoc
    out: list[str] = []
    method = getattr(ph, "method", "conover")
    test = _TESTS.get(method, method)
    adj = ADJUST_NAMES.get(ph.p_adjust, ph.p_adjust)
    col = "p_adj" if "p_adj" in ph.table.columns else "pvalue"
    rows = ph.table.to_dict(orient="records")
    if not sig:
        out.append(_say("pairs-exploratory", metric,
                        f"The omnibus test of {metric} was not significant "
                        f"({p_apa(p_omni, name=pname)}); the pairwise results below are "
                        f"exploratory."))
    ranks = _mean_ranks(res, metric)
    effects = {}
    if m.effects is not None:
        effects = {(str(r["a"]), str(r["b"])): r for r in m.effects.table.to_dict("records")}
    if not same_ranks:
        hits = []
        for row in rows:
            if row[col] < LEVEL and (row["a"], row["b"]) not in tied:
                apa = pair_apa(row, method, ph.p_adjust, unit=_UNITS.get(metric, ""))
                hits.append(f"{row['a']} vs {row['b']} ({apa}; "
                            f"{_direction(res, metric, method, row, ranks, effects)})")
        if hits:
            out.append(_say("pairs-significant", metric,
                            f"Pairwise {test} tests on {metric} ({adj}) below {LEVEL:g}: "
                            f"{'; '.join(hits)}."))
        else:
            out.append(_say("pairs-none", metric,
                            f"No pair of conditions differs in {metric} at the {LEVEL:g} level in "
                            f"the pairwise {test} tests ({adj}; smallest "
                            f"{_p(min(r[col] for r in rows))})."))
    # what limits an exact paired claim: the participants whose two values differ
    floors = {}
    for row in rows:
        pair = (str(row["a"]), str(row["b"]))
        if pair in tied:
            continue
        n_nz = (int(row["n"]) if method == "wilcoxon-exact"      # the test's own count
                else _nonzero_pairs(res, metric, *pair))
        floors[pair] = (n_nz, math.ldexp(2.0, -n_nz) if n_nz else 1.0, row[col])  # 2/2^n
    if method == "conover":
        small = [(f"{a}-{b}", n, fl) for (a, b), (n, fl, p) in floors.items()
                 if p < LEVEL and fl >= LEVEL]
        if small:
            ns = sorted({n for _, n, _ in small})
            out.append(_say("conover-floor", metric,
                            f"The pairwise {metric} claims ({', '.join(x for x, _, _ in small)}) "
                            f"rest on {_join([str(n) for n in ns])} participants whose two values "
                            f"differ: Conover's t is a large-sample approximation on "
                            f"{int(rows[0]['df'])} df and has no floor, but an exact paired test "
                            f"(sign-flip or Wilcoxon signed-rank) on that many pairs cannot give p "
                            f"below " + _join([f"2/2^{n} = {2 / 2**n:.4g}" for n in ns])
                            + f", so they are not established at {LEVEL:g} by an exact test."))
    elif floors and all(fl >= LEVEL for _, fl, _ in floors.values()):
        per = [f"{a} \u2212 {b} has {n} (p \u2265 2/2^{n} = {fl:.4g})"
               for (a, b), (n, fl, _) in floors.items()]
        per += [f"{a} \u2212 {b} none (equal in every block)" for a, b in tied]
        out.append(_say("exact-floor", metric,
                        f"With n non-zero paired differences the {test} test cannot give p "
                        f"below 2/2^n; for {metric}, " + _join(per)
                        + f": at this n no pair of {metric} can reach p < {LEVEL:g}."))
    return out


def _effects_sentence(res: StudyAnalysis, metric: str) -> list[str]:
    from .apa import _places, effect_apa

    m = res[metric]
    if m.effects is None or not len(m.effects.table):
        return []
    unit = _UNITS.get(metric, "")
    places = _places(res.scores[metric]) if res.scores is not None else 2
    parts = [f"{r['a']} \u2212 {r['b']}: {effect_apa(r, unit, places)}"
             for r in m.effects.table.to_dict(orient="records")]
    out = [_say("effects", metric,
                f"Effect sizes for {metric} (Hodges-Lehmann shift of the paired differences "
                f"a \u2212 b with its distribution-free interval, matched-pairs rank-biserial "
                f"r_rb): " + "; ".join(parts) + ".")]
    from .apa import bounded

    few = [r for r in m.effects.table.to_dict(orient="records")
           if 0 < int(r["n_nonzero"]) < FEW_PAIRS]
    if few:
        out.append(_say("effects-few-pairs", metric,
                        f"The rank-biserial r_rb of {metric} rests on fewer than {FEW_PAIRS} "
                        f"non-zero paired differences for "
                        + _join([f"{r['a']} \u2212 {r['b']} (r_rb = "
                                 f"{bounded(r['rank_biserial'])} on "
                                 f"{_n(int(r['n_nonzero']), 'difference')} of {int(r['n'])})"
                                 for r in few])
                        + ": with so few, r_rb = \u00b11 needs only that they share a sign, so "
                          "its size does not measure how strong the effect is."))
    return out


def _parametric_sentence(res: StudyAnalysis, metric: str) -> list[str]:
    from .apa import paired_t_apa, rm_anova_apa

    m = res[metric]
    if m.parametric is None:
        return []
    chk = m.parametric_checks
    n_res = int(chk["n"].iloc[0]) if chk is not None and len(chk) else 0
    row = m.parametric.anova.to_dict(orient="records")[0]
    pairs = "; ".join(f"{r['a']} vs {r['b']} {paired_t_apa(r, m.parametric.pairwise.p_adjust)}"
                      for r in m.parametric.pairwise.table.to_dict(orient="records"))
    return [_say("parametric", metric,
                 f"Parametric alternative for {metric} (beside the rank tests, not instead; "
                 f"checked on {n_res} rm-ANOVA residuals): repeated-measures ANOVA "
                 f"{rm_anova_apa(row)}; paired t: {pairs}.")]


def metric_statements(res: StudyAnalysis, metric: str) -> list[str]:
    """Sentences about one metric: best condition, omnibus test, pairs, effect sizes."""
    m = res[metric]
    f = m.friedman
    unit = _UNITS.get(metric, "")
    noun = _NOUNS.get(metric, metric)
    out: list[str] = []
    means = _means(m)
    if means:
        lo = min(means.values())
        best = [c for c, v in means.items() if math.isclose(v, lo, rel_tol=0, abs_tol=1e-12)]
        show = {c: _mean_text(res, metric, v) for c, v in means.items()}
        others = ", ".join(f"{c} {show[c]}" for c in means if c not in best)
        if len(best) == 1:
            out.append(_say("best-single", metric,
                            f"{best[0]} had the lowest mean {noun} ({show[best[0]]}{unit}; "
                            f"{others})."))
        elif len(best) < len(means):
            out.append(_say("best-shared", metric,
                            f"{_join(best)} share the lowest mean {noun} ({show[best[0]]}{unit}; "
                            f"{others})."))
        else:
            out.append(_say("best-all-equal", metric,
                            f"All conditions have the same mean {noun} ({show[best[0]]}{unit})."))
    sig, p, pname = significant(f)
    wide = _wide(res, metric)
    if len(wide) and bool((wide.max(axis=1) == wide.min(axis=1)).all()):  # 0/0: every block tied
        out.append(_say("all-tied", metric,
                        f"Friedman's test on {metric} is not computable: every block is tied "
                        f"(all conditions equal within each participant)."))
        return out
    out += _disagreement(res, metric, means, _mean_ranks(res, metric))
    if sig:
        out.append(_say("omnibus-significant", metric,
                        f"The conditions differ in {metric}: {_friedman_text(f)}."))
    else:
        out.append(_say("omnibus-not-significant", metric,
                        f"No evidence at the {LEVEL:g} level that the conditions differ in "
                        f"{metric}: {_friedman_text(f)}."))
    if f.exact_pvalue is not None and math.isfinite(f.exact_pvalue) and (
            (f.pvalue < LEVEL) != (f.exact_pvalue < LEVEL)):
        out.append(_say("chi2-exact-disagree", metric,
                        f"For {metric} the chi-square approximation ({_p(f.pvalue)}) and the "
                        f"exact permutation p-value ({_p(f.exact_pvalue, 'exact p')}) fall on "
                        f"different sides of {LEVEL:g}; with {_n(f.n, 'block')} the exact "
                        f"value is the one to report."))
    same_ranks, tied = _degenerate_pairs(res, metric)
    ph = m.posthoc
    if ph is not None and len(ph.table):
        method = getattr(ph, "method", "conover")
        # the zero rank variance makes Conover's statistic infinite; exact tests are not
        # degenerate when every block ranks alike (they sit at their smallest p instead)
        same_ranks = same_ranks and method == "conover"
        if same_ranks:
            out.append(_say("conover-degenerate", metric,
                            f"The pairwise Durbin-Conover p-values for {metric} are "
                            f"degenerate: all {f.n} participants rank the conditions "
                            f"identically (Kendall's W = {fmt(f.kendall_w)}), the rank variance "
                            f"in the test's denominator is zero and the statistic is infinite. "
                            f"They reflect no spread in the ranks, not strong evidence."))
        for a, b in tied:
            out.append(_say("pair-tied", metric,
                            f"{a} and {b} have equal {metric} in every block: their pairwise "
                            f"comparison is degenerate and carries no information."))
        out += _pairwise(res, metric, sig, p, pname, tied, same_ranks)
    out += _effects_sentence(res, metric)
    out += _parametric_sentence(res, metric)
    return out


def _exact_floor(res: StudyAnalysis, metric: str) -> list[str]:
    f = res[metric].friedman
    wide = _wide(res, metric)
    if f.exact_pvalue is None or f.n < 1 or bool((wide.max(axis=1) == wide.min(axis=1)).all()):
        return []
    floor = math.factorial(f.k) ** (1 - f.n)
    if floor < 1e-3:
        return []
    return [_say("friedman-floor", metric,
                 f"With {_n(f.n, 'block')} and {f.k} conditions the smallest exact p-value "
                 f"Friedman's test can give is ({f.k}!)^(1-{f.n}) = {floor:.4g} (every "
                 f"participant ranking the conditions alike); the chi-square p-value is an "
                 f"approximation at this size.")]


def _check_name(check: str) -> str:
    """``the rm-ANOVA residuals``, ``the NA − RB differences`` (a parametric check's row)."""
    if check == "rm-ANOVA residuals":
        return "the rm-ANOVA residuals"
    pair = check.replace(" - ", " \u2212 ")
    return f"the {pair} differences"


def _values_why(x, unit: str, what: str = "value") -> str:
    """Why Shapiro-Wilk cannot be computed on the values ``x``: too few, or all equal."""
    import numpy as np

    from .apa import _sign

    x = np.asarray(x, dtype=float)
    if x.size < 3:
        return f"only {_n(int(x.size), what)}; Shapiro-Wilk needs 3"
    return f"all {x.size} {what}s are {_sign(fmt(float(np.median(x))))}{unit}: no spread"


def _not_computable_why(res: StudyAnalysis, metric: str, row: dict) -> str:
    """Why a parametric check (one row of ``parametric_checks``) cannot be computed,
    from the complete blocks of the metric."""
    unit = _UNITS.get(metric, "")
    n = int(row["n"])
    if n < 3:
        return f"only {_n(n, 'value')}; Shapiro-Wilk needs 3"
    w = _wide(res, metric).dropna()
    if row["check"] == "rm-ANOVA residuals":
        return ("all residuals are 0: every participant's values are the condition means "
                "shifted by an amount of the participant's own")
    a, b = str(row["check"]).split(" - ", 1)
    return _values_why((w[a] - w[b]).to_numpy(), unit, "difference")


def _shapiro_sentence(res: StudyAnalysis, metric: str, records: list[dict],
                      rows: list[dict]) -> list[str]:
    """What Shapiro-Wilk says of each condition's values (rejects, does not reject, or cannot
    be computed, and why), never evidence *for* normality."""
    nres = res[metric].normality
    level = nres.alpha
    off = [str(r["condition"]) for r in records if r["normal"] == "not computable"]
    w = _wide(res, metric)
    unit = _UNITS.get(metric, "")
    off_why = _join([f"{c} ({_values_why(w[c].dropna().to_numpy(), unit)})" for c in off])
    off_text = f" (not computable for {off_why})" if off else ""
    out = []
    bad = [r for r in rows if r["pvalue"] < level]
    if bad:
        out.append(_say("normality-rejected", metric,
                        f"Shapiro-Wilk rejects normality of {metric} for "
                        + _join([f"{r['condition']} ({_p(r['pvalue'])})" for r in bad])
                        + "; these are the raw values of a condition, which also carry the "
                          f"differences between participants{off_text}."))
    elif rows:
        out.append(_say("normality-not-rejected", metric,
                        f"Shapiro-Wilk does not reject normality of {metric} in any condition"
                        f"{' where it is computable' if off else ''} (smallest "
                        f"{_p(min(r['pvalue'] for r in rows))}){off_text}; with "
                        f"{min(int(r['n']) for r in rows)} values per condition the test has "
                        f"little power, so this is no evidence that the values are normal."))
    elif off:
        out.append(_say("normality-not-computable", metric,
                        f"Shapiro-Wilk cannot be computed for {metric} in any condition: "
                        f"{off_why}."))
    return out


def _skew_sentence(res: StudyAnalysis, metric: str, rows: list[dict]) -> list[str]:
    """The conditions whose skewness is beyond the normality table's limit."""
    from .apa import number

    limit = res[metric].normality.skew_limit
    skewed = [r for r in rows if math.isfinite(r["skewness"]) and abs(r["skewness"]) > limit]
    if not skewed:
        return []
    return [_say("skewed", metric,
                 f"The skewness of {metric} is beyond the normality table's limit "
                 f"|G1| \u2264 {fmt(limit)} for "
                 + _join([f"{r['condition']} (G1 = {number(r['skewness'])}, "
                          f"SE {number(r['skewness_se'])})" for r in skewed])
                 + "; the table does not count "
                 + ("this condition" if len(skewed) == 1 else "these conditions")
                 + " as normal.")]


def _outlier_sentence(res: StudyAnalysis, metric: str, records: list[dict]) -> list[str]:
    """The conditions with outliers beyond the boxplot fences, and their values."""
    nres = res[metric].normality
    outl = [(r["condition"], r["outliers"]) for r in records if len(r["outliers"])]
    if not outl:
        return []
    rule = {"tukey": "Tukey's", "quantile": "type-7 quartile"}.get(nres.outlier_rule,
                                                                nres.outlier_rule)
    return [_say("outliers", metric,
                 f"Outliers of {metric} ({rule} fences, {fmt(nres.whisker)} steps): "
                 + "; ".join(f"{c}: {', '.join(fmt(v) for v in vals)}" for c, vals in outl)
                 + ("; the normality table does not count "
                    + ("this condition" if len(outl) == 1 else "these conditions")
                    + " as normal."))]


def _parametric_check_sentences(res: StudyAnalysis, metric: str,
                                rows: list[dict]) -> list[str]:
    """Whether the parametric alternative is reported: Shapiro-Wilk on the rm-ANOVA
    residuals and the pairs' differences (rejected, not computable and why, or passed)."""
    chk = res[metric].parametric_checks
    if chk is None or not len(chk):
        return []
    out = []
    recs = chk.to_dict(orient="records")
    rejected = [r for r in recs if r["normal"] is False]
    blank = [r for r in recs if r["normal"] is not True and r["normal"] is not False]
    if rejected:
        out.append(_say("parametric-not-reported", metric,
                        "The parametric alternative is not reported for "
                        f"{metric}: Shapiro-Wilk's check of what the repeated-measures "
                        "ANOVA and the paired t tests assume normal rejects normality of "
                        + _join([f"{_check_name(r['check'])} ({_p(r['pvalue'])})"
                                 for r in rejected])
                        + "; read the rank tests."))
    if blank:
        why = _join([f"{_check_name(r['check'])} ({_not_computable_why(res, metric, r)})"
                     for r in blank])
        out.append(_say("parametric-not-computable", metric,
                        (f"Shapiro-Wilk's check cannot be computed for {why}."
                         if rejected else
                         "The parametric alternative is not reported for "
                         f"{metric}: Shapiro-Wilk's check of what the repeated-measures "
                         "ANOVA and the paired t tests assume normal cannot be computed "
                         f"for {why}; read the rank tests.")
                        + (" This is a check of the paired differences and residuals, "
                           "not of each condition's values above."
                           if rows else "")))
    if not rejected and not blank:
        n = int(chk["n"].iloc[1]) if len(chk) > 1 else int(chk["n"].iloc[0])
        out.append(_say("parametric-reported", metric,
                        f"Shapiro-Wilk does not reject normality of the rm-ANOVA residuals or "
                        f"of any pair's differences of {metric} (smallest "
                        f"{_p(float(chk['pvalue'].min()))}); with {n} differences per pair "
                        f"the check has little power: the parametric alternative is reported "
                        f"beside the rank tests, not instead of them."))
    return out


def _normality(res: StudyAnalysis, metric: str) -> list[str]:
    """Normality and outliers of one metric, from its normality table: what Shapiro-Wilk
    says (never evidence *for* normality from a test that does not reject), which conditions
    are skewed beyond the table's limit and which have outliers: together exactly the
    reasons the table's verdict is "no"; then the checks of the parametric alternative."""
    records = res[metric].normality.table.to_dict(orient="records")
    rows = [r for r in records if isinstance(r["pvalue"], float) and math.isfinite(r["pvalue"])]
    return (_shapiro_sentence(res, metric, records, rows)
            + _skew_sentence(res, metric, rows)
            + _outlier_sentence(res, metric, records)
            + _parametric_check_sentences(res, metric, rows))


def sensitivity_statements(sens: pd.DataFrame | None) -> list[str]:
    """Whether the score's conclusion and best condition change with alpha."""
    if sens is None or len(sens) < 2:
        return []
    out = []
    pcol = "exact_pvalue" if sens["exact_pvalue"].notna().all() else "pvalue"
    sig = sens[pcol] < LEVEL
    alphas = ", ".join(fmt(a) for a in sens["alpha"])
    name = "exact p" if pcol == "exact_pvalue" else "p"
    lo, hi = float(sens[pcol].min()), float(sens[pcol].max())
    span = (_p(lo, name) if lo == hi else
            f"{name} from {_p(lo, '').strip()} to {_p(hi, '').strip()}")
    if sig.all() or (~sig).all():
        verdict = "below" if sig.all() else "not below"
        out.append(_say("alpha-same", "score",
                        f"The score's Friedman result is the same for every alpha tried ({alphas} "
                        f"s per collision): {verdict} {LEVEL:g}, {span}."))
    else:
        yes = ", ".join(fmt(a) for a in sens.loc[sig, "alpha"])
        no = ", ".join(fmt(a) for a in sens.loc[~sig, "alpha"])
        out.append(_say("alpha-depends", "score",
                        f"The score's Friedman result depends on alpha: below {LEVEL:g} for alpha "
                        f"= {yes}, not for alpha = {no} (s per collision)."))
    mean_cols = [c for c in sens.columns if c.startswith("mean_")]
    if mean_cols:
        best = sens[mean_cols].idxmin(axis=1).str.removeprefix("mean_")
        if bool((best != best.iloc[0]).any()):
            out.append(_say("alpha-best-changes", "score",
                            "The condition with the lowest mean score changes with alpha: "
                            + "; ".join(f"alpha = {fmt(a)}: {b}" for a, b in
                                        zip(sens["alpha"], best, strict=True)) + "."))
    return out


_ORDINALS = ("first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth")


def _ordinal(i: int) -> str:
    return _ORDINALS[i] if i < len(_ORDINALS) else f"{i + 1}th"


def order_statements(res: StudyAnalysis) -> list[str]:
    """The presentation order: counterbalancing or confounding (from the sequences) and
    Friedman's test of position (from :attr:`StudyAnalysis.order`)."""
    o = getattr(res, "order", None)
    if o is None:
        return []
    out = [_say("order-note", None, f"Presentation order: {n}") for n in o.notes]
    if not o.sequences:
        return out
    k = len(res.conditions)
    n = len(o.sequences)
    used = {}
    for seq in o.sequences.values():
        used[seq] = used.get(seq, 0) + 1
    src = ("from the order column" if o.source == "order column"
           else "from the order of the trials in each participant's log")
    counts = o.counts.set_index("condition")
    if o.design == "confounded":
        seq = next(iter(used))
        out.append(_say("order-confounded", None,
                        f"Condition and presentation order are confounded ({src}): all {n} "
                        f"participants drove {', '.join(seq)} in that order, so a learning or "
                        f"fatigue effect cannot be told apart from a condition effect."))
    elif o.design == "complete":
        m = next(iter(used.values()))
        out.append(_say("order-complete", None,
                        f"The presentation order was completely counterbalanced ({src}): each of "
                        f"the {k}! = {math.factorial(k)} orders was driven by "
                        f"{_n(m, 'participant')}, so an effect of position does not favour "
                        f"any condition."))
    else:
        per = []
        for c in res.conditions:
            row = counts.loc[c].tolist()
            per.append(f"{c} " + "/".join(str(int(v)) for v in row))
        pos = "/".join(_ordinal(i) for i in range(k))
        if o.design == "balanced":
            out.append(_say("order-balanced", None,
                            f"The presentation order was balanced ({src}): each condition was "
                            f"driven {pos} equally often ({'; '.join(per)}), though only "
                            f"{len(used)} of the {math.factorial(k)} orders were used."))
        else:
            out.append(_say("order-partial", None,
                            f"The presentation order was not counterbalanced ({src}): times each "
                            f"condition was driven {pos}: {'; '.join(per)}; condition and position "
                            f"are partly confounded."))
    from .apa import friedman_apa

    for metric, f in o.friedman.items():
        if any("every block's observations are tied" in x for x in f.notes):
            continue   # nothing varies (as the metric's own test says)
        sig, _, _ = significant(f)
        means = o.position_means.get(metric, ())
        unit = _UNITS.get(metric, "")
        mtext = ", ".join(f"{_ordinal(i)} {_mean_text(res, metric, v)}{unit}"
                          for i, v in enumerate(means))
        noun = _NOUNS.get(metric, metric)
        if sig:
            out.append(_say("position-effect", metric,
                            f"The {noun} differs by position ({_ordinal(0)} to "
                            f"{_ordinal(k - 1)} drive; Friedman's test of position: "
                            f"{friedman_apa(f, exact=True)}; means {mtext}): a learning or fatigue "
                            f"effect."
                            + (" With this confounded order it is the condition effect itself."
                               if o.design == "confounded" else "")))
        else:
            out.append(_say("position-no-effect", metric,
                            f"No evidence at the {LEVEL:g} level that the {noun} depends on the "
                            f"position of the drive (Friedman's test of position: "
                            f"{friedman_apa(f, exact=True)}; means {mtext})."))
    return out


def study_statements(res: StudyAnalysis, sens: pd.DataFrame | None = None) -> list[str]:
    """All the study's sentences, in reading order."""
    out = []
    if res.dropped_participants:
        d = res.dropped_participants
        out.append(_say("dropped-listwise", None,
                        f"{_n(len(d), 'participant')} ({', '.join(map(str, d))}) "
                        f"{'lacks' if len(d) == 1 else 'lack'} a condition and "
                        f"{'was' if len(d) == 1 else 'were'} left out listwise; the tests use the "
                        f"{_n(len(res.participants), 'complete block')}."))
    first = "score" if "score" in res.metrics else next(iter(res.metrics))
    for metric in res.metrics:
        out += metric_statements(res, metric)
        if metric == first:
            out += _exact_floor(res, metric)
        out += _normality(res, metric)
    out += order_statements(res)
    if "score" in res.metrics:
        out += sensitivity_statements(sens)
    return out
