"""The report builder: a study's tables, figures and computed statements in one folder.

Sections are chosen by name (:data:`SECTIONS`): ``study`` (the analysis of the given trials,
the default), ``maps`` (cost maps by policy iteration), ``controller`` (the ASC built on
them), ``simulation`` and ``power``. Each is a function ``section(ctx) -> (markdown, html)``
in its own module, imported only when asked for. The output folder is written all or nothing
(:func:`assistme_study._io.output_dir`) and holds no timings or dates: the same inputs and
seed give the same bytes, on any machine: every float of its tables is written to
:data:`~assistme_study.report.tables.DIGITS` significant digits
(:func:`~assistme_study.report.tables.carried`), below the last bits that another BLAS or
summation order changes. Each figure is stored once, in ``figures/``; report.md and
report.html link it there.
"""

from __future__ import annotations

import hashlib
import html
import math
import os
import re
import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from .._io import write_csv, write_text
from .tables import (
    DIGITS,
    analysis_text_tables,
    carried_frame,
    fmt,
    html_table,
    json_text,
    markdown_table,
    md_inline,
    md_notes,
    visible,
)

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


def _h(text: object) -> str:
    """Text that may hold labels from the data, as HTML: its control and invisible characters
    shown (:func:`~assistme_study.report.tables.visible`, as in the Markdown), then escaped."""
    return html.escape(visible(text))


def _html_table(frame) -> str:
    """:func:`~assistme_study.report.tables.html_table` with labels (column names and text
    cells) shown by :func:`~assistme_study.report.tables.visible`."""
    shown = frame.rename(columns=lambda c: visible(c) if isinstance(c, str) else c)
    shown = shown.map(lambda v: visible(v) if isinstance(v, str) else v)
    return html_table(shown)

__all__ = ["build_report", "paper_comparison", "paper_design", "ReportContext",
           "SECTIONS",
           "COMPARISONS", "register_section", "study_section", "available_sections"]

#: Section name -> (module in this package, function). Modules that are not installed give
#: "section 'power' is not available".
SECTIONS: dict[str, tuple[str, str]] = {
    "study": ("build", "study_section"),
    "maps": ("solver_section", "solver_section"),
    "controller": ("control_section", "control_section"),
    "simulation": ("simulation_section", "simulation_section"),
    "power": ("power_section", "power_section"),
}
#: What ``compare`` may name.
COMPARISONS = ("paper",)

#: The numbers the reference paper prints for its study (section "Statistical analysis" and
#: "Discussion"), as (quantity, printed value, how to read ours, tolerance in printed digits).
PAPER_STUDY = [
    ("Shapiro-Wilk p, NA", 0.836, ("score", "normality", "NA", "pvalue"), 5e-4),
    ("Shapiro-Wilk p, RB", 0.003, ("score", "normality", "RB", "pvalue"), 5e-4),
    ("Shapiro-Wilk p, ASC", 0.125, ("score", "normality", "ASC", "pvalue"), 5e-4),
    ("skewness, NA", 0.724, ("score", "normality", "NA", "skewness"), 5e-4),
    ("skewness, RB", 2.0, ("score", "normality", "RB", "skewness"), 5e-3),
    ("skewness, ASC", 1.7, ("score", "normality", "ASC", "skewness"), 5e-2),
    ("mean score, NA", 115, ("score", "descriptives", "NA", "mean"), 0.5),
    ("mean score, RB", 151, ("score", "descriptives", "RB", "mean"), 0.5),
    ("mean score, ASC", 137, ("score", "descriptives", "ASC", "mean"), 0.5),
    ("sd score, NA", 11.7, ("score", "descriptives", "NA", "sd"), 0.05),
    ("sd score, RB", 17.3, ("score", "descriptives", "RB", "sd"), 0.05),
    ("sd score, ASC", 7.37, ("score", "descriptives", "ASC", "sd"), 0.005),
    ("Friedman chi2(2), score", 8.0, ("score", "friedman", None, "statistic"), 0.5),
    ("Friedman p, score", 0.018, ("score", "friedman", None, "pvalue"), 5e-4),
    ("Friedman chi2(2), time", 8.0, ("time", "friedman", None, "statistic"), 0.5),
    ("Friedman p, time", 0.018, ("time", "friedman", None, "pvalue"), 5e-4),
    ("Friedman chi2(2), collisions", 3.0, ("collisions", "friedman", None, "statistic"), 0.5),
    ("Friedman p, collisions", 0.223, ("collisions", "friedman", None, "pvalue"), 5e-4),
]


#: The paper's study (its Table): participant -> (time s, collisions) under NA, RB, ASC.
PAPER_TRIALS = {"1": ((111, 0), (143, 0), (132, 0)), "2": ((125, 1), (142, 0), (136, 0)),
                "3": ((102, 0), (142, 0), (133, 0)), "4": ((110, 1), (172, 1), (148, 0))}
PAPER_CONDITIONS = ("NA", "RB", "ASC")
#: The collision penalty of the paper's score s = t + alpha c (its section "Study": 5 s, from
#: circuit racing); its score numbers (Shapiro-Wilk, skewness, means, sd, Friedman, Conover,
#: outliers) are of that score.
PAPER_ALPHA = 5.0


def _table_checksum(rows) -> str:
    """sha256 (first 16 hex digits) of a study's values, independent of the participants'
    labels and order: each participant's (time, collisions) per condition, rows sorted."""
    text = "\n".join(sorted(",".join(f"{float(t)!r}:{float(c)!r}" for t, c in r) for r in rows))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def paper_design(trials) -> dict[str, Any]:
    """Whether ``trials`` have the paper's design, and whether they are its data.

    Returns ``{"same_design": bool, "same_data": bool, "differs": [...], "checksum": ...,
    "paper_checksum": ...}``; ``differs`` names what is not the paper's (conditions,
    participant count, checksum), in a phrase each.
    """
    conds = tuple(trials.conditions)
    parts = tuple(trials.participants)
    paper_sum = _table_checksum(PAPER_TRIALS.values())
    differs = []
    if {c.casefold() for c in conds} != {c.casefold() for c in PAPER_CONDITIONS}:
        differs.append(f"conditions {', '.join(conds)} where the paper has "
                       f"{', '.join(PAPER_CONDITIONS)}")
    if len(parts) != len(PAPER_TRIALS):
        differs.append(f"{len(parts)} participants where the paper has {len(PAPER_TRIALS)}")
    checksum = None
    if not differs:
        canon = {c.casefold(): c for c in conds}
        t = trials.wide("time_s")
        k = trials.wide("collisions")
        rows = [tuple((t.loc[p, canon[c.casefold()]], k.loc[p, canon[c.casefold()]])
                      for c in PAPER_CONDITIONS) for p in t.index]
        checksum = _table_checksum(rows)
        if checksum != paper_sum:
            differs.append(f"table checksum {checksum} where the paper's table has "
                           f"{paper_sum}")
    same_design = not any(d.startswith(("conditions", f"{len(parts)} participants"))
                          for d in differs)
    return {"same_design": same_design, "same_data": not differs, "differs": differs,
            "checksum": checksum, "paper_checksum": paper_sum}


@dataclass
class ReportContext:
    """What the sections share.

    Attributes
    ----------
    out : str
        The folder being written (a staging folder until the report is complete).
    data : list of str
        The input files.
    trials, analysis, sensitivity
        The trial table, :class:`~assistme_study.StudyAnalysis` and the alpha-sensitivity
        table of the study (None when no trials were given).
    options : dict
        The analysis options (alpha, metrics, p_adjust, ...), as recorded in the report.
    compare : tuple of str
        Comparisons asked for (``"paper"``: the reference paper's printed numbers).
    notes : list of str
        Notes a section adds; printed in report.md and report.html.
    progress : callable, optional
        ``progress(message)`` for long work (a line on stderr from the command line).
    """

    out: str
    data: Sequence[str] = ()
    alpha: float = 5.0
    alphas: Sequence[float] = (0, 5, 10)
    seed: int = 0
    trials: Any = None
    analysis: Any = None
    sensitivity: Any = None
    breakpoints: Any = None
    options: dict = field(default_factory=dict)
    compare: tuple = ()
    notes: list = field(default_factory=list)
    progress: Callable[[str], None] | None = None
    tables: dict = field(default_factory=dict)
    figures: list = field(default_factory=list)
    alt: dict = field(default_factory=dict)
    cache: dict = field(default_factory=dict)
    #: The sections of this report, in order (a section names another only when it is here).
    sections: tuple = ()

    @property
    def tables_dir(self) -> str:
        return os.path.join(self.out, "tables")

    @property
    def figures_dir(self) -> str:
        return os.path.join(self.out, "figures")

    def table(self, name: str, frame) -> None:
        """Keep ``frame`` as ``tables/<name>.csv``, each float at the precision it carries
        (:func:`~assistme_study.report.tables.carried_frame`); ``tables[name]`` keeps it
        whole."""
        self.tables[name] = frame
        write_csv(os.path.join(self.tables_dir, f"{name}.csv"), carried_frame(frame))

    def figure(self, name: str, alt: str | None = None) -> str:
        """The path to write figure ``name`` to (``.png``; an ``.svg`` may go beside it),
        with its alternative text for the HTML report."""
        path = os.path.join(self.figures_dir, name)
        self.figures.append(path)
        self.alt[os.path.relpath(path, self.out).replace(os.sep, "/")] = (
            alt or _humanise(os.path.splitext(name)[0]))
        return path

    def simulated(self, pool: str, participants: int, *, seed: int = 0, circuit="study",
                  controller_set: str | None = None):
        """``am.simulate_study`` of one pool, computed once per report and shared by the
        sections that use it (the simulation and power sections); ``controller_set`` given:
        that set (``"paper"``, ``"toolkit"``), else the toolkit's default controllers."""
        key = ("simulate", pool, int(participants), int(seed), str(circuit), controller_set)
        if key not in self.cache:
            from ..sim import default_controllers, simulate_study

            ctrl = ({"controller_set": controller_set} if controller_set is not None
                    else {"controllers": default_controllers()})
            self.cache[key] = simulate_study(participants, seed=seed, pool=pool,
                                             circuit=circuit, **ctrl)
        return self.cache[key]

    def say(self, message: str) -> None:
        """Report progress (nothing when no callback was given)."""
        if self.progress is not None:
            self.progress(message)


def register_section(fn):
    """Returns ``fn`` unchanged (kept for code that decorated its section with it): a section
    is chosen by name in :data:`SECTIONS`, which is what makes it one."""
    return fn


_HEADINGS = {"descriptives": "descriptive statistics", "normality": "normality and outliers",
             "posthoc": "pairwise comparisons (Durbin-Conover)", "friedman": "Friedman tests"}


def _humanise(key: str) -> str:
    """A heading from a table or figure key: ``score_posthoc`` -> ``Score: pairwise ...``."""
    if key in _HEADINGS:
        return _HEADINGS[key].capitalize()
    head, _, rest = key.partition("_")
    if head in ("score", "time", "collisions") and rest:
        return f"{head.capitalize()}: {_HEADINGS.get(rest, rest.replace('_', ' '))}"
    return key.replace("_", " ").capitalize()


def paper_comparison(res, trials=None) -> pd.DataFrame:
    """Each number the paper prints next to ours, and whether they agree at its precision.

    The paper's score numbers are of its score at alpha = :data:`PAPER_ALPHA`: when the
    analysis used another alpha and ``trials`` are given, the score rows are computed from
    ``trials`` at the paper's alpha (like is compared with like); without ``trials`` they
    are the analysis' own. Column ``alpha`` says at which alpha each score row's toolkit
    value was computed (empty for time and collisions, which do not depend on it).
    The paper's pairwise p-values are Durbin-Conover's: when the analysis ran another
    post-hoc test, Conover's test is computed here from ``trials`` for the comparison (and
    the rows are left out when no trials are given). ``degenerate`` marks a p of a
    degenerate test (Conover's t infinite: every participant ranks the conditions alike),
    shown as ``0 (degenerate)``.
    """
    import pandas as pd

    score_res, score_alpha = res, res.alpha
    if "score" in res.metrics and res.alpha != PAPER_ALPHA and trials is not None:
        from ..analysis import analyse

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # the analysis itself has said them
            score_res = analyse(trials, alpha=PAPER_ALPHA, metrics="score",
                                p_adjust=res.p_adjust,
                                outlier_rule=res["score"].normality.outlier_rule,
                                effects=False, order=False)
        score_alpha = PAPER_ALPHA
    rows = []
    for label, printed, (metric, part, cond, col), tol in PAPER_STUDY:
        if metric not in res.metrics:
            continue
        m = score_res[metric] if metric == "score" else res[metric]
        if part == "friedman":
            ours = getattr(m.friedman, col)
        else:
            table = m.descriptives if part == "descriptives" else m.normality.table
            sel = table.loc[table["condition"] == cond, col]
            ours = float(sel.iloc[0]) if len(sel) else None
        rows.append({"quantity": label, "paper": printed, "toolkit": ours,
                     "agrees": ours is not None and abs(ours - printed) <= tol,
                     "degenerate": False,
                     "alpha": score_alpha if metric == "score" else None})
    if "score" in res.metrics and res["score"].posthoc is not None:
        ph = score_res["score"].posthoc
        if getattr(ph, "method", "conover") != "conover":
            ph = None
            if trials is not None:
                from ..scoring import score_table
                from ..stats import durbin_conover

                complete = score_table(trials, alpha=score_alpha)
                complete = complete[complete["participant"].isin(res.participants)]
                ph = durbin_conover(complete, dv="score")
        pairs = ([] if ph is None else
                 zip(ph.table["a"], ph.table["b"], ph.table["pvalue"], ph.table["statistic"],
                     strict=True))
        for a, b, p, t in pairs:   # an infinite t: every participant ranks alike (W = 1)
            rows.append({"quantity": f"Durbin-Conover p, {a}-{b}", "paper": "< .001",
                         "toolkit": p, "agrees": bool(p < 0.001),
                         "degenerate": bool(math.isinf(t)), "alpha": score_alpha})
        norm = score_res["score"].normality
        outl = sum(len(v) for v in norm.table["outliers"])
        fences = {"tukey": "Tukey hinges", "quantile": "type-7 quartiles"}[norm.outlier_rule]
        rows.append({"quantity": f"outliers ({fences}, {fmt(norm.whisker)} steps)",
                     "paper": "none",
                     "toolkit": outl, "agrees": outl == 0, "degenerate": False,
                     "alpha": score_alpha})
    return pd.DataFrame(rows)


def _alpha_statement(comp, alpha: float) -> list[str]:
    """What the comparison's score rows are of, when the analysis' alpha is not the paper's:
    computed at the paper's alpha (said), or at another one (expected to differ, said)."""
    if alpha == PAPER_ALPHA or "alpha" not in comp.columns:
        return []
    at = comp["alpha"].dropna()
    if not len(at):
        return []
    head = (f"The paper's score is t + {fmt(PAPER_ALPHA)} c (alpha = {fmt(PAPER_ALPHA)} s per "
            f"collision); this report's analysis uses alpha = {fmt(alpha)}")
    if bool((at == PAPER_ALPHA).all()):
        return [f"{head}, so the comparison's {len(at)} score numbers are computed at the "
                f"paper's alpha = {fmt(PAPER_ALPHA)} from the same trials (column alpha of "
                f"table paper_comparison); at alpha = {fmt(alpha)} the score is another "
                f"quantity than the paper's and is not compared."]
    return [f"{head}, and the comparison's {len(at)} score numbers are at alpha = "
            f"{fmt(alpha)} (column alpha of table paper_comparison): they are of another "
            f"quantity than the paper's, so a difference in them is expected and says nothing "
            f"about the reproduction."]


def _paper_statements(comp, design: dict | None = None) -> list[str]:
    n, ok = len(comp), int(comp["agrees"].sum())
    if design is not None and not design["same_data"]:
        off = ", ".join(comp.loc[~comp["agrees"], "quantity"]) or "none"
        return [f"These data are not the paper's study ({design['differs'][0]}) but share "
                f"its design (conditions {', '.join(PAPER_CONDITIONS)}, "
                f"{len(PAPER_TRIALS)} participants): the comparison sets each of the {n} "
                f"numbers the paper prints for its study (Shapiro-Wilk, skewness, means and "
                f"sd of the score, Friedman's chi2(2) and p of score, time and collisions, "
                f"the Durbin-Conover p-values and the outlier count) beside this study's "
                f"same quantity, to show how far another study of this design lands from "
                f"the published one. {ok} of {n} agree at the printed precision; these "
                f"differ: {off} (table paper_comparison). A difference here is a "
                f"difference between the studies, not an error of either analysis."]
    if ok == n:
        return [f"All {n} numbers the paper prints for its study are reproduced at their "
                f"printed precision (table paper_comparison)."]
    off = ", ".join(comp.loc[~comp["agrees"], "quantity"])
    return [f"{ok} of the {n} numbers the paper prints for its study are reproduced at their "
            f"printed precision; these differ: {off} (table paper_comparison)."]


def _extra_tables(res) -> list[tuple[str, pd.DataFrame]]:
    """Tables of ``res.tables()`` beyond the ones :func:`analysis_text_tables` renders."""
    basic = {"friedman"} | {f"{m}_{p}" for m in res.metrics
                            for p in ("descriptives", "normality", "posthoc", "effects",
                                      "rm_anova", "paired_t")}
    return [(k, v) for k, v in res.tables().items() if k not in basic]


def _keep_study_tables(ctx: ReportContext) -> None:
    """Keep the analysis' tables, its alpha sensitivity and (when apart) its break-points."""
    res, sens = ctx.analysis, ctx.sensitivity
    for name, frame in res.tables().items():
        ctx.table(name, frame)
    ctx.table("alpha_sensitivity", sens)
    bps = ctx.breakpoints
    if bps is not None and bps is not sens:
        ctx.table("alpha_breakpoints", bps)


def _study_findings(ctx: ReportContext) -> tuple[list[str], pd.DataFrame | None, str]:
    """The computed statements of the study, with the paper comparison (kept as a table) and
    its title when ``compare`` names the paper."""
    from ..analysis import sensitivity_notes
    from .statements import study_statements

    res, sens, bps = ctx.analysis, ctx.sensitivity, ctx.breakpoints
    statements = study_statements(res, None if "alpha_from" in sens.columns else sens)
    if bps is not None and len(bps):
        statements += sensitivity_notes(bps)
    comp = None
    comp_title = "Reproduction of the paper's numbers"
    if "paper" in ctx.compare:
        comp = paper_comparison(res, ctx.trials)
        ctx.table("paper_comparison", comp)
        design = paper_design(ctx.trials) if ctx.trials is not None else None
        statements += _alpha_statement(comp, res.alpha)
        statements += _paper_statements(comp, design)
        if design is not None and not design["same_data"]:
            comp_title = "The paper's numbers beside this study's (same design, other data)"
    return statements, comp, comp_title


def _study_figures(ctx: ReportContext) -> list[str]:
    """One box plot per metric, written; their paths relative to the report folder."""
    from .figures import MAX_COLOURED, box_method, write_scores

    res = ctx.analysis
    figs = []
    for metric in res.metrics:
        norm = res[metric].normality
        who = ("each participant's values joined by a line" if len(res.participants)
               <= MAX_COLOURED else "each participant's values joined by a grey line, the "
               "medians in black")
        alt = (f"Box plot of {metric} per condition ({', '.join(res.conditions)}) with {who}"
               f"; {box_method(norm.outlier_rule, norm.whisker)}")
        path = write_scores(res, ctx.figure(f"{metric}_boxplot.png", alt), metric)
        figs.append(os.path.relpath(path, ctx.out).replace(os.sep, "/"))
    return figs


def _study_head(ctx: ReportContext, statements: list[str],
                figs: list[str]) -> tuple[list[str], list[str]]:
    """The section's opening (Markdown and HTML lines): the data, what they show, figures."""
    res = ctx.analysis
    inputs = ", ".join(os.path.basename(p) for p in ctx.data)
    md = ["## Study analysis", "",
          md_inline(f"Data: {inputs}; conditions {', '.join(res.conditions)}; "
                    f"{len(res.participants)} complete blocks; alpha = {fmt(res.alpha)} s per "
                    f"collision."), "",
          "### What the data show", "", *[f"- {md_inline(s)}" for s in statements], "",
          *[f"![{md_inline(ctx.alt[f], brackets=True)}]({f})" for f in figs], ""]
    htm = ["<h2>Study analysis</h2>",
           f"<p>Data: {_h(inputs)}; conditions {_h(', '.join(res.conditions))}"
           f"; {len(res.participants)} complete blocks; alpha = {_h(fmt(res.alpha))} s "
           f"per collision.</p>",
           "<h3>What the data show</h3><ul>",
           *[f"<li>{_h(s)}</li>" for s in statements], "</ul>",
           *[f'<figure><img src="{html.escape(f)}" alt="{_h(ctx.alt[f])}" '
             f'style="width:100%;max-width:48em"><figcaption>{_h(ctx.alt[f])}'
             f'</figcaption></figure>' for f in figs]]
    return md, htm


def _study_apa(res) -> tuple[list[str], list[str]]:
    """The results in APA style, one list per metric (Markdown and HTML lines)."""
    from .apa import apa_lines

    md: list[str] = []
    htm: list[str] = []
    for title, lines in apa_lines(res):
        what = title.replace(": APA", "")
        head = f"Results in APA style, {what[:1].lower()}{what[1:]}"
        md += [f"### {md_inline(head)}", "", *[f"- {md_inline(x)}" for x in lines], ""]
        htm += [f"<h3>{_h(head)}</h3><ul>",
                *[f"<li>{_h(x)}</li>" for x in lines], "</ul>"]
    return md, htm


def _study_tables_text(res, sens, comp, comp_title: str) -> tuple[list[str], list[str]]:
    """The paper comparison, the alpha sensitivity and every test table with its notes
    (Markdown and HTML lines)."""
    from .tables import order_titles

    md: list[str] = []
    htm: list[str] = []
    if comp is not None:
        md += [f"### {comp_title}", "", markdown_table(comp), ""]
        htm += [f"<h3>{_h(comp_title)}</h3>", _html_table(comp)]
    md += ["### Sensitivity to the collision penalty alpha", "", markdown_table(sens), ""]
    htm += ["<h3>Sensitivity to the collision penalty alpha</h3>", _html_table(sens)]
    md.append(f"### Tests (alpha = {fmt(res.alpha)} s per collision)")
    md.append("")
    htm.append(f"<h3>Tests (alpha = {_h(fmt(res.alpha))} s per collision)</h3>")
    for title, table, notes in analysis_text_tables(res):
        md += [f"#### {md_inline(title)}", "", markdown_table(table), ""]
        md += md_notes(notes)   # each note its own paragraph: a renderer would join them
        htm += [f"<h4>{_h(title)}</h4>", _html_table(table)]
        htm += [f'<p class="note">Note: {_h(n)}</p>' for n in notes]
    titles = order_titles(res.order) if res.order is not None else {}
    for name, frame in _extra_tables(res):
        title = titles.get(name) or _humanise(name)
        md += [f"#### {md_inline(title)}", "", markdown_table(frame), ""]
        htm += [f"<h4>{_h(title)}</h4>", _html_table(frame)]
    return md, htm


def study_section(ctx: ReportContext) -> tuple[str, str]:
    """The analysis of the given trials: computed statements, figures, every table."""
    _keep_study_tables(ctx)
    statements, comp, comp_title = _study_findings(ctx)
    md, htm = _study_head(ctx, statements, _study_figures(ctx))
    apa_md, apa_htm = _study_apa(ctx.analysis)
    rest_md, rest_htm = _study_tables_text(ctx.analysis, ctx.sensitivity, comp, comp_title)
    return "\n".join(md + apa_md + rest_md), "\n".join(htm + apa_htm + rest_htm)


def _section_functions(names: Sequence[str]) -> list[tuple[str, Callable]]:
    import importlib

    from ..errors import ParameterError

    out = []
    for name in names:
        if name not in SECTIONS:
            raise ParameterError(f"unknown section {name!r} (choose from "
                                 f"{', '.join(SECTIONS)})")
        mod, fn = SECTIONS[name]
        if mod == "build":
            out.append((name, globals()[fn]))
            continue
        full = f"assistme_study.report.{mod}"
        try:
            module = importlib.import_module(full)
        except ModuleNotFoundError as exc:
            if exc.name not in (full, "assistme_study.report"):
                raise
            raise ParameterError(f"section {name!r} is not available") from None
        if not hasattr(module, fn):
            raise ParameterError(f"section {name!r} is not available")
        out.append((name, getattr(module, fn)))
    return out


def available_sections() -> list[str]:
    """The names of :data:`SECTIONS` whose module is installed, in report order."""
    import importlib.util

    out = []
    for name, (mod, _) in SECTIONS.items():
        if mod == "build" or importlib.util.find_spec(f"assistme_study.report.{mod}"):
            out.append(name)
    return out


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()


def _about(ctx: ReportContext, sections: Sequence[str]) -> tuple[list[str], list[str], dict]:
    """The record of what made this report: inputs (with checksums), options, versions."""
    from .._version import __version__
    from ..solver._fast import describe

    inputs = [{"file": os.path.basename(p), "sha256": _sha256(p)} for p in ctx.data
              if os.path.isfile(p)]
    record = {"package": "assistme_study", "version": __version__,
              "solver_backend": describe("auto"), "sections": list(sections),
              "compare": list(ctx.compare), "options": ctx.options, "inputs": inputs}
    opts = ", ".join(f"{k} = {v}" for k, v in ctx.options.items())
    lines = [f"assistme_study {__version__}; solver: {record['solver_backend']}; "
             f"sections: {', '.join(sections)}"
             + (f"; compared with: {', '.join(ctx.compare)}" if ctx.compare else "") + ".",
             f"Options: {opts}." if opts else "Options: defaults.",
             *[f"Input {i['file']} (sha256 {i['sha256'][:16]})" for i in inputs]]
    return lines, [_h(x) for x in lines], record


_STYLE = ("body{font-family:system-ui,sans-serif;max-width:64em;margin:auto;padding:0 1em;"
          "line-height:1.45;color:#222}h1,h2,h3,h4{line-height:1.2}"
          "h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}"
          "table{border-collapse:collapse;margin:.5em 0;display:block;overflow-x:auto}"
          "td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%;text-align:right}"
          "th{background:#f3f3f3}img{max-width:100%;height:auto}"
          "figure{margin:1em 0}figcaption{font-size:90%;color:#555}"
          "figure.wide{width:min(96vw,100em);margin-left:50%;transform:translateX(-50%)}"
          ".note{font-size:90%;color:#444;border-left:3px solid #ccc;padding-left:.6em}")

#: What the page heads say about precision (the tables' cells are rounded for reading).
_PRECISION_MD = (f"Numbers are rounded here only; `tables/*.csv` hold each number to "
                 f"{DIGITS} significant digits.")
_PRECISION_HTML = (f"Numbers are rounded here only; the CSV tables hold each number to "
                   f"{DIGITS} significant digits.")

_IMG = re.compile(r'<img\b([^>]*?)\bsrc="([^"]+)"([^>]*)>')


def _images(htm: str, stage: str, alt: dict) -> str:
    """Give each image its alt text and the page's width; a local image stays a link to its
    file in the report folder (``figures/*.png``), so each PNG is stored once."""

    def repl(m: re.Match) -> str:
        before, src, after = m.group(1), html.unescape(m.group(2)), m.group(3)
        attrs = before + after
        if "alt=" not in attrs:
            text = alt.get(src) or _humanise(os.path.splitext(os.path.basename(src))[0])
            attrs += f' alt="{_h(text)}"'
        attrs = re.sub(r'\swidth="\d+"', ' style="width:100%;max-width:48em"', attrs)
        return f'<img src="{html.escape(src)}"{attrs}>'

    return _IMG.sub(repl, htm)


def _stderr_progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def build_report(data: Sequence[str] | Any, out: str, *, sections: Sequence[str] = ("study",),
                 compare: Sequence[str] = (), alpha: float = 5.0,
                 alphas: Sequence[float] = (0, 5, 10), metrics: str | Sequence[str] = "all",
                 p_adjust: str = "none", strict: bool = False, aggregate=None,
                 conditions: Sequence[str] | None = None, outlier_rule: str = "tukey",
                 seed: int = 0, posthoc: str = "conover",
                 progress: Callable[[str], None] | None = None,
                 ) -> ReportContext:
    """Write a report of the study in ``data`` to the folder ``out``, all or nothing.

    Parameters
    ----------
    data : sequence of str, or TrialTable
        Trial files (long, wide or log CSV, read by :func:`assistme_study.load_trials`), or
        a trial table already loaded.
    out : str
        Output folder: ``report.md``, ``report.html`` (both link the figures in
        ``figures/``: keep the folder together), ``report.json`` (the record of inputs and
        options), ``tables/*.csv`` (each float to :data:`~assistme_study.report.tables.DIGITS`
        significant digits) and ``figures/*.png|svg``.
    sections : sequence of str
        Names from :data:`SECTIONS`; ``("study",)`` by default; ``"all"``: every section
        installed (:func:`available_sections`).
    compare : sequence of str
        ``("paper",)`` adds the comparison with the reference paper's printed numbers.
    alpha, alphas, metrics, p_adjust, strict, aggregate, conditions, outlier_rule, seed, posthoc
        As for :func:`assistme_study.analyse` and :func:`assistme_study.alpha_sensitivity`;
        ``alphas="auto"`` makes the sensitivity table the exact break-point table of
        :func:`assistme_study.alpha_breakpoints` (which the report computes in any case, to
        state the alpha range over which the score's result holds).
    progress : callable, optional
        Called with one line per section (the command line prints them on stderr).

    Returns
    -------
    ReportContext
        With the tables and the paths of the figures written.

    Raises
    ------
    ParameterError, DataError
        Bad options or input; nothing is written then.
    """
    sections = _resolve_sections(sections)
    compare = _check_compare(compare)
    chosen = _section_functions(sections)
    trials, files = _load(data, aggregate, conditions)
    if "paper" in compare:
        _check_paper_design(trials)
    from .._limits import check_report

    check_report(len(trials.participants), ", ".join(files) or "data")
    auto = isinstance(alphas, str) and alphas == "auto"
    res, sens, breakpoints = _analyse(trials, alpha=alpha, alphas=alphas, auto=auto,
                                      metrics=metrics, p_adjust=p_adjust, strict=strict,
                                      outlier_rule=outlier_rule, seed=seed, posthoc=posthoc)
    options = _options(res, posthoc=posthoc, aggregate=aggregate, strict=strict,
                       outlier_rule=outlier_rule, alphas=alphas, auto=auto, seed=seed)
    target = os.fspath(out)
    ctx = ReportContext(out=target, data=files, alpha=res.alpha,
                        alphas=("auto",) if auto else tuple(alphas),
                        seed=seed, trials=trials, analysis=res, sensitivity=sens,
                        options=options, compare=compare, progress=progress,
                        notes=list(res.notes), breakpoints=breakpoints,
                        sections=tuple(name for name, _ in chosen))
    _write_report(ctx, chosen, sections, files)
    return ctx


def _resolve_sections(sections: Sequence[str]) -> list[str]:
    """The section names asked for, once each and in order; ``"all"``: every one installed."""
    from ..errors import ParameterError

    sections = list(dict.fromkeys(sections))
    if "all" in sections:
        sections = available_sections()
    if not sections:
        raise ParameterError("sections: none given")
    return sections


def _check_compare(compare: Sequence[str]) -> tuple:
    """``compare`` as a tuple, each name one of :data:`COMPARISONS`."""
    from ..errors import ParameterError

    compare = tuple(compare)
    for c in compare:
        if c not in COMPARISONS:
            raise ParameterError(f"compare must be one of {', '.join(COMPARISONS)}, got {c!r}")
    return compare


def _load(data, aggregate, conditions) -> tuple[Any, list[str]]:
    """The trial table of ``data`` (a table already loaded, or files read) and the files."""
    from ..errors import DataError, ParameterError
    from ..ingest import TrialTable, load_trials

    if isinstance(data, TrialTable):
        return data, []
    files = [os.fspath(p) for p in ([data] if isinstance(data, str | os.PathLike) else data)]
    if not files:
        raise ParameterError("no input files")
    trials = load_trials(files, aggregate=aggregate,
                         conditions=list(conditions) if conditions else None)
    if len(trials.conditions) < 2:
        raise DataError(f"{', '.join(files)}: only one condition "
                        f"({', '.join(trials.conditions)}); the analysis compares at "
                        f"least 2")
    return trials, files


def _check_paper_design(trials) -> None:
    """Refuse ``--compare paper`` for data of another design than the paper's."""
    from ..errors import ParameterError

    design = paper_design(trials)
    if not design["same_design"]:
        raise ParameterError(
            f"--compare paper: the paper's numbers describe its own design (conditions "
            f"{', '.join(PAPER_CONDITIONS)}, {len(PAPER_TRIALS)} participants); these data "
            f"differ: {'; '.join(design['differs'])}")


def _analyse(trials, *, alpha, alphas, auto: bool, metrics, p_adjust, strict, outlier_rule,
             seed, posthoc):
    """The analysis, its alpha-sensitivity table and the exact break-point table (None
    without the score)."""
    from ..analysis import alpha_breakpoints, alpha_sensitivity, analyse
    from ..errors import IncompleteBlocksWarning

    res = analyse(trials, alpha=alpha, metrics=metrics, p_adjust=p_adjust, strict=strict,
                  outlier_rule=outlier_rule, seed=seed, posthoc=posthoc,
                  sensitivity="auto" if auto else None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IncompleteBlocksWarning)  # already said once
        breakpoints = (res.sensitivity if auto else
                       alpha_breakpoints(trials, strict=strict, seed=seed)
                       if "score" in res.metrics else None)
        sens = breakpoints if auto else alpha_sensitivity(trials, alphas, p_adjust=p_adjust,
                                                          strict=strict, seed=seed,
                                                          posthoc=posthoc)
    return res, sens, breakpoints


def _options(res, *, posthoc, aggregate, strict, outlier_rule, alphas, auto: bool,
             seed) -> dict:
    """The analysis options as the report records them (those not given left out)."""
    options = {"alpha": res.alpha, "metrics": ",".join(res.metrics), "p_adjust": res.p_adjust,
               "posthoc": posthoc, "conditions": ",".join(res.conditions),
               "aggregate": aggregate, "strict": strict, "outliers": outlier_rule,
               "sensitivity": "auto" if auto else ",".join(fmt(a) for a in alphas),
               "seed": seed}
    return {k: v for k, v in options.items() if v is not None}


def _write_report(ctx: ReportContext, chosen, sections: Sequence[str],
                  files: list[str]) -> None:
    """Run the sections into a staging folder and write report.md, report.html and
    report.json beside their tables and figures; ``ctx`` then points at the final folder."""
    from .._io import output_dir

    target = ctx.out
    with output_dir(target, kind="report", inputs=files) as stage:
        ctx.out = str(stage)
        md_parts, html_parts = [], []
        for n, (name, fn) in enumerate(chosen, start=1):
            ctx.say(f"report: section {n}/{len(chosen)}: {name}")
            md, htm = fn(ctx)
            md_parts += [md, ""]
            html_parts.append(htm)
        about_md, about_html, record = _about(ctx, sections)
        notes = list(dict.fromkeys(ctx.notes))
        write_text(os.path.join(stage, "report.md"), _page_markdown(md_parts, notes, about_md))
        write_text(os.path.join(stage, "report.html"),
                   _page_html(ctx, html_parts, notes, about_html))
        write_text(os.path.join(stage, "report.json"), json_text(record))
    stage_dir = ctx.out
    ctx.out = target
    ctx.figures = [os.path.join(target, os.path.relpath(p, stage_dir)) for p in ctx.figures]


def _page_markdown(parts: list[str], notes: list[str], about: list[str]) -> str:
    """report.md: the heading, the notes, the sections and the record of what made it."""
    head = ["# Study report", "", _PRECISION_MD, ""]
    if notes:
        head += ["## Notes", "", *[f"- {md_inline(x)}" for x in notes], ""]
    tail = ["## About this report", "", *[f"- {md_inline(x)}" for x in about], ""]
    return "\n".join(head + parts + tail).rstrip() + "\n"


def _page_html(ctx: ReportContext, parts: list[str], notes: list[str],
               about: list[str]) -> str:
    """report.html: the same page as report.md, its figures linked from ``figures/``."""
    page = ["<!doctype html><html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>Study report</title><style>{_STYLE}</style></head><body>",
            "<h1>Study report</h1>", f"<p>{_PRECISION_HTML}</p>"]
    if notes:
        page += ["<h2>Notes</h2><ul>", *[f"<li>{_h(x)}</li>" for x in notes], "</ul>"]
    page += [_images("\n".join(parts), ctx.out, ctx.alt), "<h2>About this report</h2><ul>",
             *[f"<li>{x}</li>" for x in about], "</ul></body></html>"]
    return "\n".join(page) + "\n"
