"""The report's sentences about a study, each produced by a rule on the results.

Every function returns a list of sentences; a sentence is there only when its condition holds
on the data in hand, and it carries the numbers it rests on. Nothing here is fixed text about
one particular study: the same rules describe the reference study and the reader's own.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .tables import fmt

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from ..analysis import MetricAnalysis, StudyAnalysis

__all__ = ["LEVEL", "study_statements", "metric_statements", "sensitivity_statements",
           "significant"]

#: Significance level of the statements (the tests themselves report exact p-values).
LEVEL = 0.05

_UNITS = {"score": " s", "time": " s", "collisions": ""}
_NOUNS = {"score": "score", "time": "completion time", "collisions": "number of collisions"}


def _n(n: int, word: str) -> str:
    """``3 blocks``, ``1 block``."""
    return f"{n} {word}{'' if n == 1 else 's'}"


def _p(x) -> str:
    return fmt(x, "pvalue")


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
    exact = (f", exact p = {_p(f.exact_pvalue)}" if f.exact_pvalue is not None
             and math.isfinite(f.exact_pvalue) else "")
    return (f"Friedman chi2({f.df}) = {fmt(f.statistic)}, p = {_p(f.pvalue)}{exact}, "
            f"Kendall's W = {fmt(f.kendall_w)}")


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


def metric_statements(res: StudyAnalysis, metric: str) -> list[str]:
    """Sentences about one metric: best condition, omnibus test, pairs, degeneracy."""
    m = res[metric]
    f = m.friedman
    unit = _UNITS.get(metric, "")
    noun = _NOUNS.get(metric, metric)
    out: list[str] = []
    means = _means(m)
    if means:
        lo = min(means.values())
        best = [c for c, v in means.items() if math.isclose(v, lo, rel_tol=0, abs_tol=1e-12)]
        others = ", ".join(f"{c} {fmt(v)}" for c, v in means.items() if c not in best)
        if len(best) == 1:
            out.append(f"{best[0]} had the lowest mean {noun} ({fmt(lo)}{unit}; "
                       f"{others}).")
        elif len(best) < len(means):
            out.append(f"{_join(best)} share the lowest mean {noun} ({fmt(lo)}{unit}; "
                       f"{others}).")
        else:
            out.append(f"All conditions have the same mean {noun} ({fmt(lo)}{unit}).")
    sig, p, pname = significant(f)
    wide = _wide(res, metric)
    if len(wide) and bool((wide.max(axis=1) == wide.min(axis=1)).all()):  # 0/0: every block tied
        out.append(f"Friedman's test on {metric} is not computable: every block is tied "
                   f"(all conditions equal within each participant).")
        return out
    if sig:
        out.append(f"The conditions differ in {metric}: {_friedman_text(f)}.")
    else:
        out.append(f"No evidence at the {LEVEL:g} level that the conditions differ in "
                   f"{metric}: {_friedman_text(f)}.")
    if f.exact_pvalue is not None and math.isfinite(f.exact_pvalue) and (
            (f.pvalue < LEVEL) != (f.exact_pvalue < LEVEL)):
        out.append(f"For {metric} the chi-square approximation (p = {_p(f.pvalue)}) and the "
                   f"exact permutation p-value ({_p(f.exact_pvalue)}) fall on different "
                   f"sides of {LEVEL:g}; with {_n(f.n, 'block')} the exact value is the one to "
                   f"report.")
    same_ranks, tied = _degenerate_pairs(res, metric)
    ph = m.posthoc
    if ph is not None and len(ph.table):
        method = getattr(ph, "method", "conover")
        test = {"conover": "Durbin-Conover", "wilcoxon-exact": "exact Wilcoxon signed-rank",
                "sign-flip": "exact sign-flip permutation"}.get(method, method)
        # the zero rank variance makes Conover's statistic infinite; exact tests are not
        # degenerate when every block ranks alike (they sit at their smallest p instead)
        same_ranks = same_ranks and method == "conover"
        tab = ph.table
        col = "p_adj" if "p_adj" in tab.columns else "pvalue"
        adj = "" if ph.p_adjust in (None, "none") else f", {ph.p_adjust}-adjusted"
        if same_ranks:
            out.append(f"The pairwise Durbin-Conover p-values for {metric} are degenerate: all "
                       f"{f.n} participants rank the conditions identically (Kendall's W = "
                       f"{fmt(f.kendall_w)}), the rank variance in the test's denominator is "
                       f"zero and the statistic is infinite. They reflect no spread in the "
                       f"ranks, not strong evidence.")
        for a, b in tied:
            out.append(f"{a} and {b} have equal {metric} in every block: their pairwise "
                       f"comparison is degenerate and carries no information.")
        if not same_ranks:
            hits = []
            for row in tab.to_dict(orient="records"):
                if row[col] < LEVEL and (row["a"], row["b"]) not in tied:
                    a, b = str(row["a"]), str(row["b"])
                    lower = a if means.get(a, 0) < means.get(b, 0) else b
                    hits.append(f"{a} vs {b} (p = {_p(row[col])}, lower: {lower})")
            if hits:
                out.append(f"Pairwise {test} tests on {metric}{adj} below "
                           f"{LEVEL:g}: {'; '.join(hits)}.")
            else:
                out.append(f"No pair of conditions differs in {metric} at the {LEVEL:g} level "
                           f"in the pairwise {test} tests{adj} (smallest p = "
                           f"{_p(float(tab[col].min()))}).")
        n = f.n
        floor = 2 / 2 ** n if n > 0 else 1.0
        small = [f"{r['a']}-{r['b']}" for r in tab.to_dict(orient="records")
                 if r[col] < LEVEL and (r["a"], r["b"]) not in tied]
        if small and floor >= LEVEL:
            out.append(f"The pairwise {metric} claims ({', '.join(small)}) rest on {n} paired "
                       f"observations: an exact two-sided paired test (sign-flip or Wilcoxon "
                       f"signed-rank) on {n} pairs cannot reach p below 2/2^{n} = "
                       f"{floor:.4g}, so they are not established at {LEVEL:g} by an exact "
                       f"test.")
    return out


def _exact_floor(res: StudyAnalysis, metric: str) -> list[str]:
    f = res[metric].friedman
    wide = _wide(res, metric)
    if f.exact_pvalue is None or f.n < 1 or bool((wide.max(axis=1) == wide.min(axis=1)).all()):
        return []
    floor = math.factorial(f.k) ** (1 - f.n)
    if floor < 1e-3:
        return []
    return [f"With {_n(f.n, 'block')} and {f.k} conditions the smallest exact p-value Friedman's "
            f"test can give is ({f.k}!)^(1-{f.n}) = {floor:.4g} (every participant ranking "
            f"the conditions alike); the chi-square p-value is an approximation at this "
            f"size."]


def _normality(res: StudyAnalysis, metric: str) -> list[str]:
    t = res[metric].normality.table
    level = res[metric].normality.alpha
    rows = [r for r in t.to_dict(orient="records")
            if isinstance(r["pvalue"], float) and math.isfinite(r["pvalue"])]
    out = []
    bad = [r for r in rows if r["pvalue"] < level]
    if bad:
        out.append(f"Shapiro-Wilk rejects normality of {metric} for "
                   + _join([f"{r['condition']} (p = {_p(r['pvalue'])})" for r in bad])
                   + ": a rank-based test such as Friedman's is the appropriate choice.")
    elif rows:
        out.append(f"Shapiro-Wilk does not reject normality of {metric} in any condition "
                   f"(smallest p = {_p(min(r['pvalue'] for r in rows))}); with "
                   f"{min(int(r['n']) for r in rows)} values per condition that is weak "
                   f"evidence of normality.")
    outl = [(r["condition"], r["outliers"]) for r in t.to_dict(orient="records")
            if len(r["outliers"])]
    if outl:
        rule = res[metric].normality.outlier_rule
        out.append(f"Outliers of {metric} ({rule} fences): "
                   + "; ".join(f"{c}: {', '.join(fmt(v) for v in vals)}" for c, vals in outl)
                   + ".")
    return out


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
    span = f"{name} = {_p(lo)}" if lo == hi else f"{name} from {_p(lo)} to {_p(hi)}"
    if sig.all() or (~sig).all():
        verdict = "below" if sig.all() else "not below"
        out.append(f"The score's Friedman result is the same for every alpha tried ({alphas} "
                   f"s per collision): {verdict} {LEVEL:g}, {span}.")
    else:
        yes = ", ".join(fmt(a) for a in sens.loc[sig, "alpha"])
        no = ", ".join(fmt(a) for a in sens.loc[~sig, "alpha"])
        out.append(f"The score's Friedman result depends on alpha: below {LEVEL:g} for alpha "
                   f"= {yes}, not for alpha = {no} (s per collision).")
    mean_cols = [c for c in sens.columns if c.startswith("mean_")]
    if mean_cols:
        best = sens[mean_cols].idxmin(axis=1).str.removeprefix("mean_")
        if bool((best != best.iloc[0]).any()):
            out.append("The condition with the lowest mean score changes with alpha: "
                       + "; ".join(f"alpha = {fmt(a)}: {b}" for a, b in
                                   zip(sens["alpha"], best, strict=True)) + ".")
    return out


def study_statements(res: StudyAnalysis, sens: pd.DataFrame | None = None) -> list[str]:
    """All the study's sentences, in reading order."""
    out = []
    if res.dropped_participants:
        d = res.dropped_participants
        out.append(f"{_n(len(d), 'participant')} ({', '.join(map(str, d))}) "
                   f"{'lacks' if len(d) == 1 else 'lack'} a condition and "
                   f"{'was' if len(d) == 1 else 'were'} left out listwise; the tests use the "
                   f"{_n(len(res.participants), 'complete block')}.")
    first = "score" if "score" in res.metrics else next(iter(res.metrics))
    for metric in res.metrics:
        out += metric_statements(res, metric)
        if metric == first:
            out += _exact_floor(res, metric)
            out += _normality(res, metric)
    if "score" in res.metrics:
        out += sensitivity_statements(sens)
    return out
