"""``make report``: regenerate every table and figure from the bundled data.

Sections are functions ``section(ctx) -> (markdown, html)``; the study section is always
there, and the solver / controller sections are added when their packages are present.
"""

from __future__ import annotations

import argparse
import html
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from .._io import write_csv, write_text
from .tables import analysis_markdown, fmt, html_table, markdown_table

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["build_report", "paper_comparison", "main", "ReportContext", "SECTIONS"]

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


@dataclass
class ReportContext:
    """What the sections share: output folders, the data and the collected artefacts."""

    out: str
    data: Sequence[str]
    alpha: float = 5.0
    alphas: Sequence[float] = (0, 5, 10)
    seed: int = 0
    tables: dict = field(default_factory=dict)
    figures: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)

    @property
    def tables_dir(self) -> str:
        return os.path.join(self.out, "tables")

    @property
    def figures_dir(self) -> str:
        return os.path.join(self.out, "figures")

    def table(self, name: str, frame) -> None:
        self.tables[name] = frame
        write_csv(os.path.join(self.tables_dir, f"{name}.csv"), frame)

    def figure(self, name: str) -> str:
        path = os.path.join(self.figures_dir, name)
        self.figures.append(path)
        return path


def paper_comparison(res) -> pd.DataFrame:
    """Each number the paper prints next to ours, and whether they agree at its precision."""
    import pandas as pd

    rows = []
    for label, printed, (metric, part, cond, col), tol in PAPER_STUDY:
        m = res[metric]
        if part == "friedman":
            ours = getattr(m.friedman, col)
        else:
            table = m.descriptives if part == "descriptives" else m.normality.table
            ours = float(table.loc[table["condition"] == cond, col].iloc[0])
        rows.append({"quantity": label, "paper": printed, "toolkit": ours,
                     "agrees": abs(ours - printed) <= tol})
    ph = res["score"].posthoc
    for a, b, p in zip(ph.table["a"], ph.table["b"], ph.table["pvalue"], strict=True):
        rows.append({"quantity": f"Durbin-Conover p, {a}-{b}", "paper": "< .001",
                     "toolkit": p, "agrees": bool(p < 0.001)})
    outl = sum(len(v) for v in res["score"].normality.table["outliers"])
    rows.append({"quantity": "outliers (Tukey hinges, 1.5 steps)", "paper": "none",
                 "toolkit": outl, "agrees": outl == 0})
    return pd.DataFrame(rows)


def _caveats(res) -> list[str]:
    """Plain statements of what the data do and do not support."""
    f = res["score"].friedman
    n = f.n
    sc = res["score"]
    means = dict(zip(sc.descriptives["condition"], sc.descriptives["mean"], strict=True))
    out = [
        f"The Durbin-Conover 'p < .001' for every pair is degenerate: all {n} participants "
        f"rank the conditions identically (Kendall's W = {fmt(f.kendall_w)}), the rank "
        f"variance in the test's denominator is zero and the statistic is infinite. It "
        f"reflects no spread in the ranks, not strong evidence.",
        f"With {n} participants the exact permutation p-value of Friedman's test is "
        f"{fmt(f.exact_pvalue, 'pvalue')} ({f.exact_method}); the chi-square approximation "
        f"gives {fmt(f.pvalue, 'pvalue')}. With {f.k} conditions the smallest attainable "
        f"exact p is {f.k}!/({f.k}!)^{n} (every participant ranking alike).",
        f"'ASC is superior to RB' rests on {n} paired observations: an exact two-sided paired "
        f"test (sign-flip or Wilcoxon signed-rank) on {n} pairs cannot reach p below "
        f"2/2^{n} = {2 / 2 ** n:.4g}, so that pairwise claim is not established at 0.05 by "
        f"an exact test — the Conover p-values are what make it look significant.",
        f"No assistance scored best (mean {fmt(means.get('NA'))} s vs RB "
        f"{fmt(means.get('RB'))} s and ASC {fmt(means.get('ASC'))} s): both assistants slowed "
        f"these experienced drivers down.",
        f"Collisions alone: chi2(2) = {fmt(res['collisions'].friedman.statistic)}, p = "
        f"{fmt(res['collisions'].friedman.pvalue, 'pvalue')}, exact p = "
        f"{fmt(res['collisions'].friedman.exact_pvalue, 'pvalue')} — no evidence that ASC "
        f"reduces collisions, as the paper itself says.",
    ]
    return out


def study_section(ctx: ReportContext) -> tuple[str, str]:
    """Analysis of the bundled study data: tables, box plot, reproduction and caveats."""
    import warnings

    import assistme_study as am

    from ..analysis import alpha_sensitivity, analyse
    from .figures import scores_boxplot

    long_files = [p for p in ctx.data if "wide" not in os.path.basename(p)]
    trials = am.load_trials(long_files)
    res = analyse(trials, alpha=ctx.alpha, seed=ctx.seed)
    for name, frame in res.tables().items():
        ctx.table(name, frame)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sens = alpha_sensitivity(trials, ctx.alphas, seed=ctx.seed)
    ctx.table("alpha_sensitivity", sens)
    comp = paper_comparison(res)
    ctx.table("paper_comparison", comp)
    # the wide table as printed must give the same numbers
    wide_files = [p for p in ctx.data if "wide" in os.path.basename(p)]
    same = None
    if wide_files:
        res_w = analyse(am.load_trials(wide_files), alpha=ctx.alpha, seed=ctx.seed)
        same = res_w.to_dict() == res.to_dict()
    fig = ctx.figure("scores_boxplot.png")
    scores_boxplot(res.scores, fig, alpha=ctx.alpha)
    rel = os.path.relpath(fig, ctx.out)
    caveats = _caveats(res)
    md = ["## 1. The reference study", "",
          f"Data: {', '.join(os.path.basename(p) for p in long_files)}"
          + (f" (the wide table as printed, {', '.join(map(os.path.basename, wide_files))}, "
             f"gives {'identical' if same else 'DIFFERENT'} results)." if wide_files else "."),
          "", f"![Scores per condition]({rel})", "",
          "### What the data support", "", *[f"- {c}" for c in caveats], "",
          "### Reproduction of the paper's numbers", "", markdown_table(comp), "",
          "### Sensitivity to the collision penalty alpha", "", markdown_table(sens), "",
          analysis_markdown(res, heading="###")]
    htm = ["<h2>1. The reference study</h2>", f'<img src="{html.escape(rel)}" width="480">',
           "<h3>What the data support</h3><ul>",
           *[f"<li>{html.escape(c)}</li>" for c in caveats], "</ul>",
           "<h3>Reproduction of the paper's numbers</h3>", html_table(comp),
           "<h3>Sensitivity to alpha</h3>", html_table(sens)]
    for name, frame in res.tables().items():
        htm += [f"<h4>{html.escape(name)}</h4>", html_table(frame)]
    return "\n".join(md), "\n".join(htm)


#: Report sections in order. Other packages append theirs via :func:`register_section`.
SECTIONS: list[Callable[[ReportContext], tuple[str, str]]] = [study_section]


def register_section(fn: Callable[[ReportContext], tuple[str, str]]):
    if fn not in SECTIONS:
        SECTIONS.append(fn)
    return fn


def _optional_sections() -> None:
    import importlib

    for mod in ("assistme_study.report.solver_section",
                "assistme_study.report.control_section"):
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise


def build_report(data: Sequence[str], out: str = "reports", *, alpha: float = 5.0,
                 alphas: Sequence[float] = (0, 5, 10), seed: int = 0) -> ReportContext:
    """Write ``out/tables/*.csv``, ``out/figures/*.png``, ``out/report.md`` and ``.html``."""
    _optional_sections()
    ctx = ReportContext(out=out, data=list(data), alpha=alpha, alphas=alphas, seed=seed)
    md_parts = ["# assistme_study report", "",
                "Regenerated by `make report` from the files in `data/`. Numbers are rounded "
                "here only; `tables/*.csv` hold full precision.", ""]
    html_parts = ["<!doctype html><html><head><meta charset='utf-8'>"
                  "<title>assistme_study report</title><style>"
                  "body{font-family:sans-serif;max-width:60em;margin:auto}"
                  "table{border-collapse:collapse;margin:.5em 0}"
                  "td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}</style></head>"
                  "<body><h1>assistme_study report</h1>"]
    for section in SECTIONS:
        t0 = time.perf_counter()
        md, htm = section(ctx)
        ctx.timings[section.__name__] = time.perf_counter() - t0
        md_parts += [md, ""]
        html_parts.append(htm)
    html_parts.append("</body></html>")
    write_text(os.path.join(out, "report.md"), "\n".join(md_parts).rstrip() + "\n")
    write_text(os.path.join(out, "report.html"), "\n".join(html_parts) + "\n")
    return ctx


def main(argv: Sequence[str] | None = None) -> int:
    import glob

    from ..errors import AssistmeError

    ap = argparse.ArgumentParser(prog="python -m assistme_study.report",
                                 description="Regenerate reports/ from data/.")
    ap.add_argument("--data", default="data", help="folder with the study CSV files")
    ap.add_argument("--out", default="reports")
    ap.add_argument("--alpha", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    files = sorted(glob.glob(os.path.join(args.data, "*.csv")))
    try:
        if not files:
            raise AssistmeError(f"{args.data}: no CSV files")
        ctx = build_report(files, args.out, alpha=args.alpha, seed=args.seed)
    except AssistmeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {len(ctx.tables)} tables, {len(ctx.figures)} figures, "
          f"{os.path.join(args.out, 'report.md')} and report.html "
          f"({', '.join(f'{k} {v:.1f}s' for k, v in ctx.timings.items())})")
    return 0
