"""Results as APA-style strings (American Psychological Association, 7th ed., §6.36-6.46).

``χ²(2, N = 10) = 15.20, p < .001, W = .76``: statistics with two decimals, p-values with
three and no leading zero (``p = .018``; ``p < .001`` below .001; ``p > .999`` above),
quantities bounded by 1 (W, r, η², ε) without a leading zero. The functions read the result
objects of :func:`assistme_study.analyse`; :func:`study_apa` gives the ``apa`` fields of the
JSON output and :func:`apa_lines` the lines of the text, Markdown and report output.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from ..analysis import StudyAnalysis

__all__ = ["p_apa", "bounded", "number", "friedman_apa", "pair_apa", "effect_apa",
           "rm_anova_apa", "paired_t_apa", "study_apa", "apa_lines", "ADJUST_NAMES"]

#: How a p_adjust method is named in a sentence.
ADJUST_NAMES = {"none": "unadjusted", "holm": "Holm-adjusted",
                "bonferroni": "Bonferroni-adjusted", "fdr_bh": "Benjamini-Hochberg-adjusted",
                "single-step": "single-step-adjusted"}

_MINUS = "\u2212"


def _sign(text: str) -> str:
    return text.replace("-", _MINUS) if text.startswith("-") else text


def number(x: float, places: int = 2) -> str:
    """``x`` with ``places`` decimals, halves rounded away from zero on the decimal value
    (:func:`.tables.fixed`: ``−35.25`` gives ``−35.3``); a minus sign for negatives, ``∞``
    for infinity."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    x = float(x)
    if math.isinf(x):
        return "\u221e" if x > 0 else _MINUS + "\u221e"
    from .._text import fixed

    return _sign(fixed(x, places))      # halves away from zero, never "-0.00"


def bounded(x: float, places: int = 2) -> str:
    """A quantity that cannot exceed 1 in magnitude, without the leading zero: ``.76``,
    ``−.60``, ``1.00``."""
    out = number(x, places)
    if out in ("n/a",):
        return out
    neg = out.startswith(_MINUS)
    body = out[1:] if neg else out
    if body.startswith("0."):
        body = body[1:]
    return (_MINUS if neg else "") + body


def p_apa(p: float, *, name: str = "p") -> str:
    """``p = .018``, ``p < .001``, ``p > .999``; ``name`` replaces ``p`` (``exact p``)."""
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return f"{name} n/a"
    p = float(p)
    if p < 0.001:
        return f"{name} < .001"
    if p > 0.999:
        return f"{name} > .999"
    return f"{name} = {bounded(p, 3)}"


def _df(x: float) -> str:
    """Degrees of freedom: whole numbers as such, fractional (corrected) with two decimals."""
    from .._text import fixed

    return str(int(x)) if float(x) == int(x) else fixed(x, 2)


def friedman_apa(f, *, exact: bool = False) -> str:
    """``χ²(2, N = 4) = 8.00, p = .018, W = 1.00`` (``exact``: the permutation p added)."""
    out = (f"\u03c7\u00b2({f.df}, N = {f.n}) = {number(f.statistic)}, {p_apa(f.pvalue)}, "
           f"W = {bounded(f.kendall_w)}")
    if exact and f.exact_pvalue is not None and math.isfinite(f.exact_pvalue):
        out += f", {p_apa(f.exact_pvalue, name='exact p')}"
    return out


def _p_pair(row: dict, p_adjust: str) -> str:
    if p_adjust in (None, "none"):
        return p_apa(row["pvalue"])
    return p_apa(row["p_adj"], name=f"{ADJUST_NAMES.get(p_adjust, p_adjust)} p")


def pair_apa(row: dict, method: str, p_adjust: str = "none", unit: str = "") -> str:
    """One pairwise test: Conover ``t(6) = 2.45, p = .050``; Wilcoxon ``V = 45, p = .004,
    r = Z/√10 = .89`` (V = T+, r = Z/√N over the N non-zero pairs); sign-flip ``mean
    difference = 4.20 s, p = .031`` (``unit``: the metric's, ``" s"`` for times). An infinite
    Conover t (zero rank variance) is said to be degenerate."""
    p = _p_pair(row, p_adjust)
    if method == "conover":
        t = float(row["statistic"])
        if math.isinf(t):
            return (f"t({_df(row['df'])}) = \u221e, {p} (degenerate: zero rank variance, "
                    f"every participant ranks the conditions alike)")
        return f"t({_df(row['df'])}) = {number(t)}, {p}"
    if method == "wilcoxon-exact":
        v = float(row["statistic"])
        vtext = str(int(v)) if v == int(v) else number(v, 1)
        r = row.get("r")
        rtext = ("" if r is None or (isinstance(r, float) and math.isnan(r))
                 else f", r = Z/\u221a{int(row['n'])} = {bounded(r)}")
        return f"V = {vtext}, {p}{rtext}"
    return f"mean difference = {number(row['statistic'])}{unit}, {p}"


def effect_apa(row: dict, unit: str = "", places: int = 2) -> str:
    """``HL = −12.50 s, 95% CI [−25.00, −3.00], r_rb = −.60 (8 non-zero differences)``
    (differences a − b; the count is the non-zero differences r_rb rests on)."""
    lev = row.get("ci_level")
    ci = ""
    if lev is not None and not (isinstance(lev, float) and math.isnan(lev)):
        pct = number(100 * lev, 1).rstrip("0").rstrip(".")
        ci = (f", {pct}% CI [{number(row['ci_low'], places)}, "
              f"{number(row['ci_high'], places)}]")
    rb = row.get("rank_biserial")
    rbt = ("" if rb is None or (isinstance(rb, float) and math.isnan(rb))
           else f", r_rb = {bounded(rb)}")
    m = row.get("n_nonzero")
    if rbt and m is not None and not (isinstance(m, float) and math.isnan(m)):
        rbt += f" ({int(m)} non-zero difference{'' if int(m) == 1 else 's'})"
    return f"HL = {number(row['hl_estimate'], places)}{unit}{ci}{rbt}"


def rm_anova_apa(row: dict) -> str:
    """``F(2, 18) = 12.34, p < .001, η²G = .21, ε = .85``; with the Greenhouse-Geisser
    correction when Mauchly's test rejects sphericity (df multiplied by ε)."""
    F = float(row["F"])
    df1, df2, p = row["df1"], row["df2"], row["pvalue"]
    gg = row.get("sphericity") is False and math.isfinite(row.get("eps", math.nan))
    if gg:
        df1, df2, p = df1 * row["eps"], df2 * row["eps"], row["p_gg"]
    out = f"F({_df(df1)}, {_df(df2)}) = {number(F)}, {p_apa(p)}"
    if gg:
        out += " (Greenhouse-Geisser)"
    ng2 = row.get("ng2")
    if ng2 is not None and math.isfinite(ng2):
        out += f", \u03b7\u00b2G = {bounded(ng2)}"
    eps = row.get("eps")
    if eps is not None and math.isfinite(eps):
        out += f", \u03b5 = {bounded(eps)}"
    return out


def paired_t_apa(row: dict, p_adjust: str = "none") -> str:
    """``t(9) = 3.21, p = .011``."""
    t = float(row["statistic"])
    return f"t({_df(row['df'])}) = {number(t)}, {_p_pair(row, p_adjust)}"


def _places(values) -> int:
    """Decimals for effect sizes: one more than the data's resolution (an HL estimate is a
    mean of two values), at most 3."""
    from ..analysis import _decimal_places

    d = _decimal_places(values)
    return 2 if d is None else min(3, d + 1)


_UNITS = {"score": " s", "time": " s", "collisions": ""}


def study_apa(res: StudyAnalysis) -> dict[str, Any]:
    """The ``apa`` strings of every result, keyed like the JSON output
    (``metrics -> metric -> friedman | posthoc[i] | effects[i] | rm_anova | paired_t[i]``,
    and ``order -> friedman[i]``)."""
    out: dict[str, Any] = {"metrics": {}}
    for name, m in res.metrics.items():
        unit = _UNITS.get(name, "")
        places = _places(res.scores[name]) if res.scores is not None else 2
        d: dict[str, Any] = {"friedman": friedman_apa(m.friedman, exact=True)}
        if m.posthoc is not None:
            d["posthoc"] = [pair_apa(r, m.posthoc.method, m.posthoc.p_adjust, unit)
                            for r in m.posthoc.table.to_dict(orient="records")]
        if m.effects is not None:
            d["effects"] = [effect_apa(r, unit, places)
                            for r in m.effects.table.to_dict(orient="records")]
        if m.parametric is not None:
            d["rm_anova"] = rm_anova_apa(m.parametric.anova.to_dict(orient="records")[0])
            d["paired_t"] = [paired_t_apa(r, m.parametric.pairwise.p_adjust)
                             for r in m.parametric.pairwise.table.to_dict(orient="records")]
        out["metrics"][name] = d
    if res.order is not None and res.order.friedman:
        out["order"] = {"friedman": [friedman_apa(f, exact=True)
                                     for f in res.order.friedman.values()]}
    return out


def add_apa(doc: dict, res: StudyAnalysis) -> dict:
    """Put the strings of :func:`study_apa` into ``res.to_dict()``'s ``doc`` as ``apa``
    fields beside the numbers they state."""
    apa = study_apa(res)
    for name, d in apa["metrics"].items():
        m = doc["metrics"][name]
        m["friedman"]["apa"] = d["friedman"]
        for key in ("posthoc", "effects"):
            for rec, text in zip(m.get(key) or [], d.get(key, []), strict=False):
                rec["apa"] = text
        if m.get("parametric") and "rm_anova" in d:
            m["parametric"]["rm_anova"]["apa"] = d["rm_anova"]
            for rec, text in zip(m["parametric"]["paired_t"], d["paired_t"], strict=True):
                rec["apa"] = text
    if doc.get("order") and "order" in apa:
        for rec, text in zip(doc["order"]["friedman"], apa["order"]["friedman"], strict=True):
            rec["apa"] = text
    return doc


def apa_lines(res: StudyAnalysis) -> list[tuple[str, list[str]]]:
    """(title, lines) per metric, in reading order: the omnibus test, the pairs (with
    their adjustment), the effect sizes and the parametric alternative. Titles are in
    sentence case, like every heading (``"Score: APA"``, ``"Presentation order: APA"``)."""
    apa = study_apa(res)
    titles = {"conover": "Conover", "wilcoxon-exact": "Wilcoxon signed-rank",
              "sign-flip": "sign-flip"}
    out = []
    for name, m in res.metrics.items():
        d = apa["metrics"][name]
        lines = [f"Friedman: {d['friedman']}"]
        if m.posthoc is not None:
            for r, text in zip(m.posthoc.table.to_dict(orient="records"), d["posthoc"],
                               strict=True):
                lines.append(f"{r['a']} vs {r['b']} ({titles.get(m.posthoc.method, '')}, "
                             f"{ADJUST_NAMES.get(m.posthoc.p_adjust, m.posthoc.p_adjust)}): "
                             f"{text}")
        if m.effects is not None:
            for r, text in zip(m.effects.table.to_dict(orient="records"), d["effects"],
                               strict=True):
                lines.append(f"{r['a']} \u2212 {r['b']}: {text}")
        if "rm_anova" in d:
            lines.append(f"rm-ANOVA (parametric alternative): {d['rm_anova']}")
            for r, text in zip(m.parametric.pairwise.table.to_dict(orient="records"),
                               d["paired_t"], strict=True):
                lines.append(f"{r['a']} vs {r['b']} (paired t): {text}")
        out.append((f"{name.capitalize()}: APA", lines))
    if "order" in apa:
        out.append(("Presentation order: APA", [
            f"position ({metric}): {text}" for metric, text in
            zip(res.order.friedman, apa["order"]["friedman"], strict=True)]))
    return out
