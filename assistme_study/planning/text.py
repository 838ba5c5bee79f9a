"""Text output of a power result: powers printed on the right side of every target, and the
plain-text tables of the CLI's ``--format text``."""

from __future__ import annotations

import math
from collections.abc import Sequence

from .common import TARGETS
from .notes import _mc_p_text, _mc_pvalue_sizes
from .result import PowerResult


def _what_ran(res: PowerResult) -> str:
    """How the rows were computed, as they were: exact enumeration, Monte Carlo, or both;
    enumerated exact-test rows whose p-values were Monte Carlo estimates are said."""
    exact = res.rows["method"] == "exact"
    mcp = _mc_pvalue_sizes(res.rows, res.exact_method)
    cap = (f", rounds up to {res.max_studies:,} studies" if res.max_studies > res.studies
           and not res.null else "")
    per = " and parameter draw" if res.pool_draws else ""
    mc = f"{res.studies:,} Monte Carlo studies per n{per}{cap}, engine {res.engine}"
    if exact.all():
        if mcp:
            return f"exact enumeration of every composition at every n; {_mc_p_text(mcp)}"
        return "exact enumeration of every composition at every n (no Monte Carlo)"
    if not exact.any():
        return mc
    where = ", ".join(str(n) for n in sorted(set(res.rows.loc[exact, "n"])))
    extra = f"; {_mc_p_text(mcp)}" if mcp else ""
    return f"exact enumeration at n = {where} (method exact){extra}; elsewhere {mc}"


def _side(x: float, t: float) -> int:
    """-1 / 0 / 1: ``x`` below, at (within 1e-12, the tolerance the smallest n uses) or
    above ``t``."""
    return 0 if abs(x - t) <= 1e-12 else (1 if x > t else -1)


def format_power(p: float, thresholds: Sequence[float] = TARGETS, digits: int = 3,
                 strip: bool = False) -> str:
    """A power (or size, interval end) printed so that it lies on the same side of every
    threshold as the value itself: ``digits`` decimals, more where rounding would reach or
    cross a threshold (0.8998 is ``0.8998``, never ``0.900`` beside a 90% target).

    ``strip``: trailing zeros dropped (``0.05``, ``1``). Within 1e-12 of a threshold a value
    counts as at it (as the smallest-n decision does).

    Examples
    --------
    >>> format_power(0.8998), format_power(0.61437), format_power(0.79951)
    ('0.8998', '0.614', '0.7995')
    >>> format_power(0.05004, thresholds=[0.05], digits=4, strip=True)
    '0.05004'
    """
    p = float(p)
    if not math.isfinite(p):
        return str(p)
    for d in range(digits, 13):
        text = f"{p:.{d}f}"
        if all(_side(float(text), t) == _side(p, t) for t in thresholds):
            break
    if strip and "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _wrap(line: str, width: int | None, indent: str = "  ") -> list[str]:
    """``line`` wrapped to ``width`` with a hanging indent (unwrapped without a width)."""
    if width is None or len(line) <= width:
        return [line]
    import textwrap

    return textwrap.wrap(line, width=width, subsequent_indent=indent,
                         break_long_words=True, break_on_hyphens=False) or [line]


def format_text(res: PowerResult, width: int | None = None) -> str:
    """Plain-text tables of a :class:`PowerResult` (the CLI's ``--format text``).

    ``width``: the line width to wrap the sentences to (the CLI gives ``COLUMNS`` or the
    terminal's); a table wider than it is printed one row per block instead. Labels from
    the data are shown with their control characters written out (``\\n``, ``\\t``).
    """
    from .._text import visible

    what = "size (rejection rate under H0)" if res.null else "power"
    out: list[str] = []
    out += _wrap(visible(f"Estimated {what}: {res.source}; conditions "
                         f"{', '.join(res.conditions)}"), width)
    out += _wrap(f"{_what_ran(res)}; level {res.level:g}; alpha {res.alpha:g} s per "
                 f"collision; p_adjust {res.p_adjust}; source uncertainty "
                 f"{res.source_uncertainty}"
                 + (f"; pool uncertainty calibration ({len(res.pool_draws)} draws)"
                    if res.pool_draws else "") + f"; seed {res.seed}", width)
    out.append("")
    spread = bool(res.pool_draws)
    word = what.split()[0]
    cells = []
    mcp = set(_mc_pvalue_sizes(res.rows, res.exact_method))
    marks = (res.level,) if res.null else TARGETS

    def pw_(x):
        return format_power(x, marks)

    for r in res.rows.itertuples(index=False):
        exact = r.method == "exact"
        enumerated = ("(enumerated; p by Monte Carlo)" if r.test == "exact" and r.n in mcp
                      else "(exact)")
        cells.append({
            "metric": r.metric, "test": r.test, "pair": visible(r.pair), "n": str(r.n),
            "method": r.method, "studies": "-" if exact else f"{int(r.studies):,}",
            word: pw_(r.power),
            "95% CI (Wilson)": enumerated if exact else f"[{pw_(r.ci_low)}, {pw_(r.ci_high)}]",
            "degenerate": (f"{r.degenerate_rate:.1%}" if r.test in ("iman-davenport",
                                                                    "conover") else "-"),
            "excl. deg.": (pw_(r.power_excluding_degenerate) if r.test == "conover"
                           else "-"),
            **({"sd(draws)": f"{r.power_draws_sd:.3f}"} if spread else {})})
    cols = list(cells[0]) if cells else []
    left = {"metric", "test", "pair", "method", "95% CI (Wilson)"}
    wid = {c: max(len(c), *(len(x[c]) for x in cells)) for c in cols}

    def fmt_row(d):
        return " ".join(d[c].ljust(wid[c]) if c in left else d[c].rjust(wid[c])
                        for c in cols).rstrip()

    head = fmt_row({c: c for c in cols})
    if width is None or len(head) <= width:
        out += [head, "-" * len(head), *(fmt_row(d) for d in cells)]
    else:  # too wide for the line: one block per row, never cut
        for d in cells:
            label = f"{d['metric']} {d['test']}" + (f" {d['pair']}" if d["pair"] else "")
            out += _wrap(f"{label}, n = {d['n']}: " + "; ".join(
                f"{c} {d[c]}" for c in cols if c not in ("metric", "test", "pair", "n")),
                width)
    if not res.null:
        conover = bool((res.min_n["test"] == "conover").any())
        out += [""] + _wrap("Smallest n reaching the target power" + (
            " (Conover: degenerate studies counted as no rejection):" if conover else ":"),
            width)
        for (metric, test, pair), g in res.min_n.groupby(["metric", "test", "pair"],
                                                         sort=False):
            parts = [f"{t:.0%}: {text}" for t, text in zip(g["target"], g["text"],
                                                           strict=True)]
            label = f"{metric} {test}" + (f" {visible(pair)}" if pair else "")
            out += _wrap(f"  {label}: " + "; ".join(parts), width, indent="    ")
    for note in res.notes:
        out += _wrap(f"note: {visible(note)}", width)
    return "\n".join(out)
