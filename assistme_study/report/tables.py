"""Rounding and rendering of result tables (text, Markdown, HTML).

This is the only place numbers get rounded: results keep full precision, the renderers format
them. Infinite statistics print as ``inf``; missing values as ``—``; p-values of exactly zero
from a degenerate test print as ``0 (degenerate)`` so a reader does not take them for
"p < .001" evidence.
"""

from __future__ import annotations

import html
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
           "analysis_markdown", "analysis_text_tables", "analysis_notes", "add_notes",
           "md_notes"]


def _md_cell(text: object) -> str:
    return md_inline(text)


def markdown_table(df: pd.DataFrame) -> str:
    """A GitHub-flavoured Markdown table (no extra dependency); labels in the header and the
    cells are escaped (:func:`md_inline`, which writes ``|`` as ``\\|``)."""
    cols = list(df.columns)
    lines = ["| " + " | ".join(_md_cell(c) for c in cols) + " |",
             "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.to_dict(orient="records"):
        lines.append("| " + " | ".join(_md_cell(fmt(row[c], c, row=row)) for c in cols) + " |")
    return "\n".join(lines)


def html_table(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in cols)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(fmt(row[c], c, row=row))}</td>" for c in cols)
        + "</tr>"
        for row in df.to_dict(orient="records"))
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
