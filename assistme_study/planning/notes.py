"""Notes of a power result: sentences that hold for these inputs (each printed only when its
condition does)."""

from __future__ import annotations

import numpy as np

from .common import _pct
from .decide import _metric_values
from .sources import _Source


def _notes(src: _Source, metrics, alpha, exact_method, null, uncertainty, frame, plan,
           undecided, max_studies, studies, adaptive) -> list[str]:
    """The notes of a finished sweep, in this order: how the source ranks the conditions,
    what the source stands for, the degenerate studies, the exact enumerations, the Monte
    Carlo rounds, and the exact test's Monte Carlo fallbacks."""
    mc = sorted({n for (n, m_), (kind, _) in plan.items() if kind == "monte-carlo"})
    out = _ranking_notes(src, metrics, alpha, null)
    out += _source_notes(src, uncertainty)
    out += _degenerate_notes(frame, null)
    out += _enumeration_notes(plan, metrics, frame, exact_method, mc)
    if adaptive and mc:
        out += _rounds_notes(frame, mc, undecided, max_studies, studies)
    mcx = {n: m_ for n, m_ in exact_method.items() if m_ != "exact"}
    if mcx:
        out.append("exact test: " + "; ".join(f"n = {n}: {m_}" for n, m_ in mcx.items()))
    return out


def _ranking_notes(src: _Source, metrics, alpha, null) -> list[str]:
    """A metric whose every source participant ranks the conditions alike (or ties them
    all): the resampled studies can do no other."""
    from ..stats import batch

    out = []
    if src.blocks is not None and not null:
        for metric in metrics:
            v = _metric_values(src.blocks, metric, alpha)
            f = batch.friedman_batch(v[None], exact=False)
            if bool(f["perfect"][0]):
                out.append(f"{metric}: every participant of the source ranks the conditions "
                           f"identically, so every resampled study does too; the power "
                           f"describes a population in which nobody ranks them otherwise")
            elif bool(f["all_tied"][0]):
                out.append(f"{metric}: every source block is tied; no test can reject")
    return out


def _source_notes(src: _Source, uncertainty) -> list[str]:
    """What the studies are drawn from: the assumed effect's population W, or how the
    source's participants stand for the population (``source_uncertainty``)."""
    out = []
    if src.kind == "effect":
        e = src.effect
        if e["given_means"] and e["target_w"] is not None:
            shape = f"the given means' differences scaled by {e['scale']:.4g} so that "
        elif e["target_w"] is not None:
            step = float(np.diff(e["means"])[0])
            shape = f"equally spaced means ({step:.4g} s apart) so that "
        else:
            shape = ""
        out.append(f"effect: {shape}the population Kendall's W of the times is "
                   f"{e['kendall_w']:.3f} (expected ranks within a participant; the sample "
                   f"W of a small study is larger on average); collisions are independent of "
                   f"the times")
    elif uncertainty == "bayesian-bootstrap":
        B = src.blocks.shape[0]
        out.append(f"source uncertainty (Bayesian bootstrap): every simulated study first "
                   f"draws random Dirichlet(1, ..., 1) weights over the source's {B} "
                   f"participants, so the power averages over populations these {B} could "
                   f"have come from; this treats the {B} "
                   f"{'observed' if src.real else 'simulated'} participants as a sample "
                   f"of the population and does not cover participants unlike them")
    else:
        B = src.blocks.shape[0]
        what = "real" if src.real else "simulated"
        out.append(f"source uncertainty: none; studies resample the {B} {what} participants "
                   f"with equal weights, as if they were the population, so the intervals "
                   f"cover Monte Carlo error only")
    return out


def _degenerate_notes(frame, null) -> list[str]:
    """Per metric, the share of studies in which every participant ranks the conditions
    alike (Kendall's W = 1), and how Iman-Davenport and Conover decide them."""
    out = []
    deg = frame[(frame["degenerate_rate"] > 0) & frame["test"].isin(["iman-davenport",
                                                                      "conover"])]
    for metric, g in deg.groupby("metric", sort=False):
        by_n = g.groupby("n", sort=True)["degenerate_rate"].max()
        if by_n.min() == by_n.max() and len(by_n) == len(frame["n"].unique()) > 1:
            where = f"{_pct(by_n.iloc[0])} at every n"
        else:
            where = ", ".join(f"{_pct(r)} at n = {n}" for n, r in by_n.items() if r > 0)
        said = []
        if (g["test"] == "iman-davenport").any():
            said.append("the Iman-Davenport F is infinite there, but W = 1 is the largest "
                        "statistic the ranks allow: such a study is decided by its exact "
                        "permutation p, A^(1-n) for A arrangements of its ranks (6^(1-n) "
                        "for three untied conditions)")
        if (g["test"] == "conover").any():
            said.append("Conover's t is infinite there (p = 0 from the zero variance, not "
                        "from evidence): power_excluding_degenerate counts them as no "
                        "rejection" + ("" if null else " and is what the smallest n uses; "
                                       "where counting them as rejections gives another "
                                       "answer, both are stated"))
        out.append(f"{metric}: the share of studies in which every participant ranks the "
                   f"conditions alike (Kendall's W = 1, zero rank variance) is {where}; "
                   + "; ".join(said))
    return out


def _enumeration_notes(plan, metrics, frame, exact_method, mc) -> list[str]:
    """Where the power is an exact enumeration of every composition (and whether the exact
    test's p-values there are Monte Carlo estimates)."""
    out = []
    ex = {metric: [n for (n, m_), (kind, _) in sorted(plan.items())
                   if m_ == metric and kind == "exact"] for metric in metrics}
    if any(ex.values()):
        every = all(len(v) == len({n for n, _ in plan}) for v in ex.values())
        where = ("every size and metric" if every else
                 "; ".join(f"{metric} at n = {', '.join(map(str, v))}"
                           for metric, v in ex.items() if v))
        mcp = _mc_pvalue_sizes(frame, exact_method)
        if mcp:
            out.append(f"exact enumeration of every composition of the study: {where}"
                       + ("; Monte Carlo studies elsewhere" if mc else "")
                       + "; the compositions carry no Monte Carlo error, but "
                       + _mc_p_text(mcp))
        else:
            out.append(f"exact enumeration of every composition of the study (no Monte Carlo "
                       f"error): {where}" + ("; Monte Carlo studies elsewhere" if mc else ""))
    return out


def _rounds_notes(frame, mc, undecided, max_studies, studies) -> list[str]:
    """The sizes at which Monte Carlo rounds were added, and those still undecided at the
    cap."""
    out = []
    grown = sorted(n for n in mc if frame.loc[(frame.n == n) & (frame.method ==
                                              "monte-carlo"), "studies"].max() > studies)
    if grown:
        out.append(f"Monte Carlo studies were added (in seeded rounds, up to "
                   f"{max_studies:,}) until every interval lay on one side of 80% and "
                   f"90%, at n = {', '.join(map(str, grown))}")
    und = sorted(n for n, u in undecided.items() if u)
    if und:
        out.append(f"at n = {', '.join(map(str, und))} some interval still contains a "
                   f"target after {max_studies:,} studies (undecided)")
    return out


def _mc_pvalue_sizes(rows, exact_method) -> list[int]:
    """The sizes at which an enumerated exact-test row's p-values came from Monte Carlo
    permutations (``exact_method`` not ``exact``): its power is not free of Monte Carlo
    error."""
    mc = {int(n) for n, m_ in exact_method.items() if m_ != "exact"}
    sel = (rows["method"] == "exact") & (rows["test"] == "exact")
    return sorted(n for n in {int(x) for x in rows.loc[sel, "n"]} if n in mc)


def _mc_p_text(sizes) -> str:
    return (f"the exact test's p-values are Monte Carlo permutation estimates at n = "
            f"{', '.join(map(str, sizes))}, so its power there carries their Monte Carlo "
            f"error")
