"""Rounding and rendering of result tables (text, Markdown, HTML, and the files written).

Results keep full precision; numbers are rounded only when shown, here and by the cell
formatting of :mod:`assistme_study._text` (``fixed``, ``fmt``) it re-exports. Infinite
statistics print as ``inf``; missing values as ``—``; p-values of exactly zero from a
degenerate test print as ``0 (degenerate)`` so a reader does not take them for
"p < .001" evidence.

A float written to a file (CSV, JSON) or shown in a table goes first through :func:`carried`:
:data:`DIGITS` significant digits, the precision a computed number carries. Its last bits
depend on the machine (BLAS, numpy's summation order); rounded, the same report gives the
same bytes everywhere. Table headers show :data:`COLUMN_LABELS` (readable names); the files
keep the raw column names.
"""

from __future__ import annotations

import html
import json
import math
import numbers
import re
from typing import TYPE_CHECKING, Any

from .._text import (  # noqa: F401 - re-exported: the report's cell formatting
    fixed,
    fmt,
    md_inline,
    visible,
)

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from ..analysis import StudyAnalysis

__all__ = ["fmt", "fixed", "md_inline", "visible", "markdown_table", "html_table",
           "DIGITS", "carried", "carried_frame", "json_text", "COLUMN_LABELS", "label",
           "analysis_markdown", "analysis_text_tables", "analysis_notes", "add_notes",
           "md_notes"]


#: Significant digits of a float written to a report file: far below any measured resolution
#: of a study (a time in ms of a 1,000 s trial has 7), far above a double's machine-dependent
#: last bits (a double holds 15-17).
DIGITS = 10


def carried(value: Any) -> Any:
    """``value`` at the precision it carries: a float rounded to :data:`DIGITS` significant
    digits (an integral float below 2**53 kept exact, NaN and infinities as they are); lists,
    tuples and dicts element by element; anything else unchanged.

    The one rounding of every float the report writes (:func:`carried_frame` for the CSV
    tables, :func:`json_text`, the cells of :func:`markdown_table` and :func:`html_table`),
    so a result whose last bits differ on another machine gives the same bytes.

    >>> carried(0.4502331615011634), carried(0.45023316150116320), carried(137.24999999999997)
    (0.4502331615, 0.4502331615, 137.25)
    >>> carried([1e-20 / 3, 2.0, "x"]), carried(float("inf")), carried(True)
    ([3.333333333e-21, 2.0, 'x'], inf, True)
    """
    if isinstance(value, numbers.Real) and not isinstance(value, numbers.Integral):
        x = float(value)   # a Python or numpy float (bools and ints are Integral)
        if not math.isfinite(x) or (x == int(x) and abs(x) < 2**53):
            return x
        return float(f"{x:.{DIGITS - 1}e}")
    if isinstance(value, list | tuple):
        return type(value)(carried(v) for v in value)
    if isinstance(value, dict):
        return {k: carried(v) for k, v in value.items()}
    return value


def carried_frame(frame: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``frame`` with every float cell :func:`carried` (float columns and floats in
    object columns); other columns, the index and the column names as they are."""
    out = frame.copy()
    for i in range(out.shape[1]):
        if out.dtypes.iloc[i].kind in ("f", "O"):
            out.isetitem(i, out.iloc[:, i].map(carried))
    return out


def json_text(doc: Any) -> str:
    """``doc`` as the report's JSON text: floats :func:`carried`, keys sorted, one space of
    indent, a final newline (values JSON cannot hold written as ``str``)."""
    return json.dumps(carried(doc), indent=1, sort_keys=True, default=str) + "\n"


#: Column name -> the header a reader sees in Markdown and HTML tables; a name not here is
#: shown as it is. The CSV and JSON files keep the raw names (code reads them).
COLUMN_LABELS: dict[str, str] = {
    # descriptives and normality
    "sd": "SD", "q1": "Q1", "q3": "Q3", "W": "Shapiro-Wilk W", "pvalue": "p",
    "skewness_se": "skewness SE",
    # Friedman's test
    "kendall_w": "Kendall's W",
    "kendall_w_ci_low": "W CI, low", "kendall_w_ci_high": "W CI, high",
    "kendall_w_ci_level": "W CI level", "f_statistic": "F (Iman-Davenport)",
    "f_df1": "F df1", "f_df2": "F df2", "f_pvalue": "F p", "exact_pvalue": "exact p",
    "exact_method": "exact p method", "posthoc_min_p": "smallest post-hoc p",
    "posthoc_degenerate": "post-hoc degenerate", "posthoc": "pairwise test",
    # pairwise comparisons and effect sizes
    "p_adj": "p (adjusted)", "median_difference": "median difference",
    "hl_estimate": "Hodges-Lehmann estimate", "ci_low": "CI, low", "ci_high": "CI, high",
    "ci_level": "CI level", "ci_method": "CI method", "rank_biserial": "rank-biserial r",
    "n_nonzero": "non-zero differences", "cles": "CLES",
    # repeated-measures ANOVA
    "eps": "Greenhouse-Geisser epsilon", "W_spher": "Mauchly's W",
    "p_spher": "sphericity p", "p_gg": "p (Greenhouse-Geisser)", "ng2": "generalised eta²",
    "np2": "partial eta²",
    # the paper comparison
    "agrees_to_1e-3": "agrees to 1e-3",
    # simulated trials, controllers and maps (units after the name)
    "time_mean_s": "mean time (s)", "time_median_s": "median time (s)",
    "collisions_per_trial": "collisions per trial",
    "share_trials_with_collision": "share of trials with a collision",
    "impact_speed_median_mps": "median impact speed (m/s)",
    "impact_speed_p90_mps": "90th percentile impact speed (m/s)",
    "impact_median_mps": "median impact speed (m/s)",
    "impact_p90_mps": "90th percentile impact speed (m/s)",
    "impact_max_mps": "largest impact speed (m/s)",
    "worst_contact_mps": "certified worst contact speed (m/s)",
    "sampled_worst_mps": "largest sampled impact speed (m/s)",
    "contact_limit_mps": "contact speed limit (m/s)",
    "mean_time_to_stop_s": "mean time to stop (s)", "median_stop_gap_m": "median stop gap (m)",
    "rest_gap_m": "gap at rest (m)", "mean_reduced_share": "mean reduced share",
    "mean_reduced_distance_m": "mean reduced distance (m)", "reduced_share": "reduced share",
    "mean_J_s": "mean J (s)", "mean_J": "mean J (s)", "J00": "J(0, 0) (s)",
    "residual_s": "residual (s)", "hit_rate_se": "contact share SE",
    "n_states": "states", "excluded_states": "excluded states",
    "x_A_m": "x_A (m)", "tau_s": "tau (s)", "delta_s_m": "delta_s (m)",
    "assist_depth_m": "assist depth (m)", "usability_cost_m": "usability cost (m)",
    "safety_se": "safety SE", "price_extra_s": "extra time (s)",
    "margin_latency_s": "latency margin (s)", "margin_speed_error_mps": "speed error margin (m/s)",
    # power
    "n_80": "n for 80 % power", "n_90": "n for 90 % power",
    "size_at_smallest_n": "size at the smallest n", "size_max": "largest size",
    "n_size_above_level": "n with size above the level",
}


#: ``hit_rate_0.02``: the closed loop's share of episodes that meet the obstacle faster than
#: that speed (m/s)
_HIT_RATE = re.compile(r"hit_rate_(\d+(?:\.\d+)?)")


def label(column: object, labels: dict[str, str] | None = None) -> str:
    """The header of ``column``: its entry in ``labels`` (:data:`COLUMN_LABELS` when None),
    else the name as it is (as text)."""
    table = COLUMN_LABELS if labels is None else labels
    if not isinstance(column, str):
        return str(column)
    if column in table:
        return table[column]
    hit = _HIT_RATE.fullmatch(column) if labels is None else None
    return f"share with contact above {hit.group(1)} m/s" if hit else column


def _md_cell(text: object) -> str:
    return md_inline(text)


def _cells(df: pd.DataFrame) -> list[list[str]]:
    """Each row's cells as shown: each value :func:`carried`, then :func:`fmt` by column."""
    cols = list(df.columns)
    rows = []
    for row in df.to_dict(orient="records"):
        row = {c: carried(v) for c, v in row.items()}
        rows.append([fmt(row[c], c, row=row) for c in cols])
    return rows


def markdown_table(df: pd.DataFrame, labels: dict[str, str] | None = None) -> str:
    """A GitHub-flavoured Markdown table (no extra dependency); headers from ``labels``
    (:data:`COLUMN_LABELS` by default, :func:`label`); labels in the header and the cells
    are escaped (:func:`md_inline`, which writes ``|`` as ``\\|``)."""
    cols = list(df.columns)
    lines = ["| " + " | ".join(_md_cell(label(c, labels)) for c in cols) + " |",
             "|" + "|".join("---" for _ in cols) + "|"]
    for cells in _cells(df):
        lines.append("| " + " | ".join(_md_cell(x) for x in cells) + " |")
    return "\n".join(lines)


def html_table(df: pd.DataFrame, labels: dict[str, str] | None = None) -> str:
    """An HTML table; headers from ``labels`` (:data:`COLUMN_LABELS` by default,
    :func:`label`), headers and cells escaped."""
    cols = list(df.columns)
    head = "".join(f"<th>{html.escape(label(c, labels))}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(x)}</td>" for x in cells) + "</tr>"
                   for cells in _cells(df))
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _adjusted(p_adjust: str | None) -> str:
    """``p-values unadjusted``, ``p-values Holm-adjusted`` (a table title's words)."""
    from .apa import ADJUST_NAMES

    key = "none" if p_adjust is None else p_adjust
    return f"p-values {ADJUST_NAMES.get(key, key)}"


def order_titles(order) -> dict[str, str]:
    """Titles of the presentation-order tables (keys of ``StudyAnalysis.tables()``), one
    wording for the text output and the report."""
    return {"order_position_counts": f"Presentation order ({order.design}): condition x "
                                     f"position counts",
            "order_friedman": "Presentation order: Friedman's test of position"}


def analysis_text_tables(res: StudyAnalysis) -> list[tuple[str, pd.DataFrame, list[str]]]:
    """(title, table, notes) triples in reading order, shared by text, Markdown and HTML."""
    titles = {"conover": "Durbin-Conover pairwise",
              "wilcoxon-exact": "exact Wilcoxon signed-rank pairwise",
              "sign-flip": "exact paired sign-flip pairwise"}
    out = []
    for key, m in res.metrics.items():
        name = key.capitalize()    # headings in sentence case: "Score: descriptives"
        out.append((f"{name}: descriptives", m.descriptives, []))
        out.append((f"{name}: normality", m.normality.table, []))
        out.append((f"{name}: Friedman", m.to_frame().drop(columns="metric"), []))
        if m.posthoc is not None:
            method = getattr(m.posthoc, "method", "conover")
            table = m.posthoc.table.drop(columns="p_adjust")
            if method != "conover":
                table = table.drop(columns="df")
            out.append((f"{name}: {titles.get(method, method)} "
                        f"({_adjusted(m.posthoc.p_adjust)})", table, []))
        effects = getattr(m, "effects", None)
        if effects is not None:
            out.append((f"{name}: paired effect sizes (a - b; Hodges-Lehmann with "
                        f"distribution-free interval)", effects.table, []))
        par = getattr(m, "parametric", None)
        if par is not None:
            out.append((f"{name}: parametric alternative, repeated-measures ANOVA (beside the "
                        f"rank tests, not instead)", par.anova, []))
            out.append((f"{name}: parametric alternative, paired t "
                        f"({_adjusted(par.pairwise.p_adjust)})",
                        par.pairwise.table.drop(columns="p_adjust"), []))
        if m.notes:
            out[-1] = (out[-1][0], out[-1][1], list(m.notes))
    return out


def analysis_notes(res: StudyAnalysis, sens: pd.DataFrame | None = None) -> dict[str, Any]:
    """Every note of an analysis, from one place, so that the text, Markdown and JSON
    outputs carry the same facts: ``study`` (the study's notes: unfinished trials, dropped
    blocks), ``metrics`` (metric -> its notes), ``order`` (the presentation order's notes and
    the computed sentences on its design and Friedman's test of position) and ``sensitivity``
    (the alpha ranges of :func:`~assistme_study.analysis.sensitivity_notes`, when ``sens``,
    or the analysis' own sensitivity, is the break-point table)."""
    from ..analysis import sensitivity_notes
    from .statements import order_statements

    if sens is None:
        sens = getattr(res, "sensitivity", None)
    order: list[str] = []
    if getattr(res, "order", None) is not None:
        order = [*res.order.notes,
                 *[str(x) for x in order_statements(res) if x.rule != "order-note"]]
    return {"study": list(res.notes),
            "metrics": {name: list(m.notes) for name, m in res.metrics.items()},
            "order": order,
            "sensitivity": (sensitivity_notes(sens) if sens is not None
                            and "alpha_from" in sens.columns else [])}


def add_notes(doc: dict, res: StudyAnalysis) -> dict:
    """Put :func:`analysis_notes` into ``res.to_dict()``'s ``doc``: ``order.notes`` with the
    order's sentences, ``sensitivity_notes`` beside a break-point ``sensitivity``."""
    notes = analysis_notes(res)
    if doc.get("order"):
        doc["order"]["notes"] = notes["order"]
    if "sensitivity" in doc:
        doc["sensitivity_notes"] = notes["sensitivity"]
    return doc


def md_notes(notes) -> list[str]:
    """Notes as Markdown lines: each its own quoted paragraph (a blank line between, so that
    a renderer does not join them), labels escaped."""
    out: list[str] = []
    for n in notes:
        out += [f"> {md_inline(n)}", ""]
    return out


def analysis_markdown(res: StudyAnalysis, *, heading: str = "##") -> str:
    """The whole analysis as Markdown sections."""
    parts = [f"{heading} Study analysis (alpha = {fmt(res.alpha)} s per collision)", "",
             md_inline(f"Conditions: {', '.join(res.conditions)}; participants: "
                       f"{', '.join(res.participants)}.")]
    if res.dropped_participants:
        parts.append(md_inline("Dropped (incomplete blocks): "
                               f"{', '.join(res.dropped_participants)}."))
    parts.append("")
    parts += md_notes(res.notes)
    for title, table, notes in analysis_text_tables(res):
        parts += [f"{heading}# {md_inline(title)}", "", markdown_table(table), ""]
        parts += md_notes(notes)
    return "\n".join(parts)
