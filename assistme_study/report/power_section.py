"""Report section: how many participants the next study needs (power).

For the resampled reference study (and the simulated ``impaired`` pool when
``assistme_study.sim`` is installed): power curves with Wilson intervals, one line per metric
and test; the table of the smallest n reaching 80% / 90% power (with how it is bounded) and
each test's size under H0 beside it. Sizes with few compositions are enumerated exactly, the
others simulated in seeded rounds until decided (see :mod:`assistme_study.planning`). Every
sentence is computed from the results and printed only when it holds.
"""

from __future__ import annotations

import html
import os

from .tables import fmt, html_table, markdown_table, md_inline

__all__ = ["power_section", "STUDIES", "SIZES", "POOL_N", "MAX_STUDIES"]

#: Monte Carlo studies per sample size in the first round (seeded: same bytes each run).
STUDIES = 2000
#: Cap of the rounds per size (the library's default).
MAX_STUDIES = 100_000
SIZES = (4, 6, 8, 12, 16, 24, 32)
OMNIBUS = ("chi2", "exact", "iman-davenport")
#: Simulated impaired participants whose blocks the pool's studies are resampled from: the
#: simulation section's own pool (simulated once per report); 0 leaves the pool out.
POOL_N = 12


def _sources(ctx):
    """(label, slug, kwargs for power()) of the sources available to this installation."""
    if ctx.trials is not None:
        source = ctx.trials
    else:  # a context without a loaded study: its long files
        source = [p for p in ctx.data if "wide" not in os.path.basename(p)]
    out = [("resampled study", "resampled", {"trials": source})]
    import importlib.util

    if POOL_N and importlib.util.find_spec("assistme_study.sim") is not None:
        from ..sim.pool import load_pool
        from ..sim.study import default_controller_set
        from .simulation_section import SEED

        # the simulation section's own call: the same pool (one simulation per report)
        pool = ctx.simulated("impaired", POOL_N, seed=SEED,
                             controller_set=default_controller_set(load_pool("impaired")))
        out.append((f"simulated impaired pool ({POOL_N} participants, resampled)", "impaired",
                    {"trials": pool.trials}))
    return out


def _source_text(res, slug: str, sections=()) -> str:
    """``res.source`` in words: a simulated study's trial table is named ``<simulation>``;
    for the impaired pool it is the simulation section's pool, named so only when that
    section is in the report (``sections``), else a simulated impaired pool."""
    import re

    if slug != "impaired":
        return res.source
    from .simulation_section import SEED

    whose = ("the simulation section's impaired pool" if "simulation" in sections
             else "a simulated impaired pool")
    return re.sub(r"<simulation> \((\d+) participants\)",
                  rf"{whose} (\1 simulated participants, seed {SEED})", res.source)


def _above_level(rows, level: float):
    """Rows whose size is surely above the level: the exact value, or the Wilson interval's
    lower end."""
    exact = rows["method"] == "exact"
    return (exact & (rows["power"] > level + 1e-12)) | (~exact & (rows["ci_low"] > level))


def _min_n_table(res, size):
    """min n per (metric, test, pair) — ``n_80`` / ``n_90`` in words with their ``bound``
    (exact, at_most, not_reached, undecided) — with the size under H0 beside it."""
    import pandas as pd

    rows = []
    for (metric, test, pair), g in res.min_n.groupby(["metric", "test", "pair"], sort=False):
        s = size.rows[(size.rows.metric == metric) & (size.rows.test == test)
                      & (size.rows.pair == pair)].sort_values("n")

        def pick(target, col, g=g):
            return g.loc[g.target == target, col].iloc[0]

        rows.append({
            "metric": metric, "test": test, "pair": pair,
            "n_80": pick(0.8, "text"), "bound_80": pick(0.8, "bound"),
            "n_90": pick(0.9, "text"), "bound_90": pick(0.9, "bound"),
            "size_at_smallest_n": float(s["power"].iloc[0]),
            "size_max": float(s["power"].max()),
            "n_size_above_level": ", ".join(
                str(n) for n in s.loc[_above_level(s, size.level), "n"]),
        })
    return pd.DataFrame(rows)


def _bars_text(res) -> str:
    """What the figure's error bars are, by what ran: Wilson 95% intervals of the Monte
    Carlo sizes; enumerated sizes are exact and drawn without a bar."""
    from ..planning import _mc_pvalue_sizes

    rows = res.rows
    exact = rows["method"] == "exact"
    mcp = _mc_pvalue_sizes(rows, res.exact_method)
    extra = (f"; the exact test's p by Monte Carlo at n = {', '.join(map(str, mcp))}"
             if mcp else "")
    if exact.all():
        return "every size enumerated exactly: no interval bars" + extra
    if not exact.any():
        return "bars: Wilson 95%"
    per = {m: tuple(sorted({int(n) for n in rows.loc[exact & (rows.metric == m), "n"]}))
           for m in rows["metric"].unique()}
    sizes = set(per.values())
    where = (f"n = {', '.join(map(str, sizes.pop()))}" if len(sizes) == 1
             else "the sizes")
    return f"bars: Wilson 95%; {where} enumerated exactly, no bar" + extra


def _plot(res, path, title):
    from .._plotstyle import theme

    with theme():  # labels from the data drawn literally ('$x^2$' is no mathtext)
        _draw_plot(res, path, title)


def _draw_plot(res, path, title):
    from ..planning import _planning_power
    from .figures import new_figure, save_figure
    from .tables import visible

    metrics = list(res.metrics)
    fig = new_figure(figsize=(4.0 * len(metrics), 3.6))
    for i, metric in enumerate(metrics):
        ax = fig.add_subplot(1, len(metrics), i + 1)
        sub = res.rows[res.rows.metric == metric]
        for (test, pair), g in sub.groupby(["test", "pair"], sort=False):
            g = g.sort_values("n")
            label = test + (f" {visible(pair)}" if pair else "")   # a tab shown as \t
            # the power the text uses (Conover: degenerate studies counted as no
            # rejection); exact sizes have no interval
            pp = _planning_power(g)
            p = pp["power"]
            err = [(p - pp["ci_low"]).clip(lower=0),
                   (pp["ci_high"] - p).clip(lower=0)]  # rounding at 0, 1
            ax.errorbar(g["n"], p, yerr=err,
                        marker="o", ms=3, lw=1, capsize=2, label=label,
                        ls="-" if not pair else "--")
        for target in (0.8, 0.9):
            ax.axhline(target, color="grey", lw=0.6, ls=":")
        ax.set_xscale("log", base=2)
        ax.set_xticks(list(res.participants), [str(n) for n in res.participants])
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("participants n")
        ax.set_title(metric, fontsize=10)
        if i == 0:
            ax.set_ylabel(f"power at level {res.level:g}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, frameon=False, loc="lower right")
    fig.suptitle(visible(title) + f" ({_bars_text(res)})", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)


class _Shown(str):
    """A cell already formatted: the tables' ``fmt`` keeps it as written (it reads any text
    that parses as a number as that number, and would round 0.05004 to 0.05 again)."""

    def __float__(self):
        raise TypeError("a formatted cell")


def _size_text(x, level) -> str:
    """A size beside the level: 4 significant decimals like the other tables, more where
    rounding would read a size above (or below) the level as the level itself."""
    from ..planning import format_power

    return format_power(x, thresholds=(level,), digits=4, strip=True)


def _display(table, level):
    """The minimum-n table as shown (Markdown, HTML): the sizes as :func:`_size_text`; the
    CSV keeps the numbers."""
    out = table.copy()
    for col in ("size_at_smallest_n", "size_max"):
        if col in out:
            out[col] = [_Shown(_size_text(x, level)) for x in out[col]]
    return out


def _sentences(res, table):
    out = []
    for metric in res.metrics:
        parts = []
        for test in OMNIBUS:
            row = table[(table.metric == metric) & (table.test == test)]
            if row.empty:
                continue
            parts.append(f"{test} {row['n_80'].iloc[0]}")
        con = table[(table.metric == metric) & (table.test == "conover")]
        if not con.empty:
            parts += [f"Conover {r.pair} {r.n_80}" for r in con.itertuples()]
        if parts:
            out.append(f"{metric}: smallest n for 80% power: " + "; ".join(parts) + ".")
    und = table[(table.bound_80 == "undecided") | (table.bound_90 == "undecided")]
    if not und.empty:
        out.append(f"Undecided at the cap of {res.max_studies:,} Monte Carlo studies (the "
                   f"interval still contains the target): "
                   + "; ".join(f"{r.metric} {r.test}{' ' + r.pair if r.pair else ''}"
                               for r in und.itertuples()) + ".")
    liberal = table[table.n_size_above_level != ""]
    for (test, pair), g in liberal.groupby(["test", "pair"], sort=False):
        where = "; ".join(f"{r.metric} at n = {r.n_size_above_level}" for r in g.itertuples())
        out.append(f"{test}{' ' + pair if pair else ''} rejects a true H0 more often than "
                   f"the level {res.level:g} (exactly, or with the Wilson interval above it): "
                   f"{where}; largest size {_size_text(g.size_max.max(), res.level)}.")
    exact = table[table.test == "exact"]
    if not exact.empty and (exact.n_size_above_level == "").all():
        out.append(f"The exact test's size is never significantly above the level at the "
                   f"sizes tried (largest {_size_text(exact.size_max.max(), res.level)}).")
    out += [f"{n[0].upper()}{n[1:]}." for n in res.notes]
    return out


def power_section(ctx) -> tuple[str, str]:
    """Power curves and minimum sample sizes; returns (markdown, html)."""
    from ..errors import AssistmeError
    from ..planning import power

    md = ["## Planning the next study: power", ""]
    htm = ["<h2>Planning the next study: power</h2>"]
    intro = (f"Sample sizes n in {', '.join(map(str, SIZES))}, level 0.05, alpha "
             f"{fmt(ctx.alpha)} s per collision, seed {ctx.seed}; a study rejects when "
             f"p <= 0.05. A size whose studies have at most {STUDIES} compositions (of the "
             f"source's rank patterns) is enumerated exactly; otherwise {STUDIES} Monte Carlo "
             f"studies are drawn and more are added in seeded rounds, up to {MAX_STUDIES:,}, "
             f"until every interval lies on one side of 80% and 90%. The size is the "
             f"rejection rate when the condition labels are permuted within each participant "
             f"(H0 true), from {STUDIES} studies or exactly.")
    md += [md_inline(intro), ""]
    htm.append(f"<p>{html.escape(intro)}</p>")
    for label, slug, kw in _sources(ctx):
        try:
            ctx.say(f"power: {label}")
            res = power(participants=SIZES, studies=STUDIES, max_studies=MAX_STUDIES,
                        alpha=ctx.alpha, seed=ctx.seed, log=ctx.say, **kw)
            ctx.say(f"power: {label}, size under H0")
            size = power(participants=SIZES, studies=STUDIES, alpha=ctx.alpha,
                         seed=ctx.seed, null=True, log=ctx.say, **kw)
        except AssistmeError as exc:
            text = f"{label}: not computed ({exc})."
            md += [f"- {md_inline(text)}", ""]
            htm.append(f"<p>{html.escape(text)}</p>")
            continue
        ctx.table(f"power_{slug}", res.rows)
        ctx.table(f"power_size_{slug}", size.rows)
        table = _min_n_table(res, size)
        ctx.table(f"power_min_n_{slug}", table)
        fig = ctx.figure(f"power_{slug}.png")
        source = _source_text(res, slug, getattr(ctx, "sections", ()))
        _plot(res, fig, f"Power, {source}")
        rel = os.path.relpath(fig, ctx.out)
        text = _sentences(res, table)
        md += [f"### {label[0].upper()}{label[1:]}", "", md_inline(f"Source: {source}."),
               "", *[f"- {md_inline(t)}" for t in text], "",
               f"![power curves, {md_inline(label, brackets=True)}]({rel})", "",
               markdown_table(_display(table, size.level)), ""]
        htm += [f"<h3>{html.escape(label)}</h3>", f"<p>Source: {html.escape(source)}.</p>",
                "<ul>", *[f"<li>{html.escape(t)}</li>" for t in text], "</ul>",
                f'<img src="{html.escape(rel)}" width="720">',
                html_table(_display(table, size.level))]
    return "\n".join(md), "\n".join(htm)
