"""``make bench`` section for the statistics at scale (issue 9 §5).

Times :func:`assistme_study.analyse` on the paper's table and on generated studies of
10,000 participants x 3 conditions, 4 x 12 and 4 x 50 conditions, the exact paired tests at
n = 20 (all 2^20 sign flips) and the alpha break points; and, as a named baseline measured in
the same run, the Monte Carlo permutation p-value by permuting every block (the method used
before) against the multinomial draw of arrangement counts used now, at the same number of
resamples. Every run also records whether any warning escaped (target: none; notes instead).
"""

from __future__ import annotations

import statistics
import time
import warnings

__all__ = ["stats_section"]


def _study(b: int, k: int, seed: int = 0):
    import numpy as np
    import pandas as pd

    from ..ingest import trials_from_frame

    rng = np.random.default_rng(seed)
    conds = ["NA", "RB", "ASC"] if k == 3 else [f"c{j}" for j in range(k)]
    df = pd.DataFrame({
        "participant": np.repeat([f"p{i}" for i in range(b)], k),
        "condition": np.tile(conds, b),
        "time_s": np.round(rng.normal(120, 10, b * k) + np.tile(np.arange(k) * 2.0, b), 1),
        "collisions": rng.poisson(1.0, b * k)})
    return trials_from_frame(df)


def _timed(fn, repeats: int):
    times, out, caught = [], None, []
    for _ in range(repeats):
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            t0 = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t0)
        caught.extend(w)
    return statistics.median(times), out, caught


def _mc_per_block(values, n_resamples: int, seed: int) -> float:
    """Baseline: Monte Carlo by permuting every block's ranks (the previous method)."""
    import numpy as np

    from ..stats.ranks import _rank_rows

    r2 = _rank_rows(values)
    b, k = r2.shape
    obs = int((r2.sum(axis=0) ** 2).sum())
    rng = np.random.default_rng(seed)
    hits, done = 0, 0
    chunk = max(1, min(n_resamples, 2_000_000 // (b * k)))
    while done < n_resamples:
        m = min(chunk, n_resamples - done)
        order = np.argsort(rng.random((m, b, k)), axis=-1)
        sums = np.take_along_axis(np.broadcast_to(r2, (m, b, k)), order, axis=-1).sum(axis=1)
        hits += int(((sums**2).sum(axis=1) >= obs).sum())
        done += m
    return (1 + hits) / (1 + n_resamples)


def stats_section(ctx: dict) -> str:
    """Markdown section: the statistics at scale."""
    from pathlib import Path

    from .. import analysis as an
    from ..ingest import load_trials
    from ..stats import block_matrix, exact_friedman_pvalue

    quick = bool(ctx.get("quick"))
    reps = 1 if quick else min(3, int(ctx.get("repeats", 3)))
    lines = ["## Statistics at scale (issue 9 §5)", "",
             "`analyse` end to end on a loaded trial table (ingest not included), median of "
             f"{reps} run(s). Target: 10,000 x 3 under 5 s, no warning (notes instead).", "",
             "| study | call | seconds | exact-p method | warnings | notes |",
             "|---|---|---|---|---|---|"]
    paper = Path(__file__).parents[2] / "data" / "paper_trials_long.csv"
    cases = []
    if paper.exists():
        cases.append(("paper 4 x 3", load_trials(paper), {}))
        cases.append(("paper 4 x 3", load_trials(paper), {"sensitivity": "auto",
                                                           "posthoc": "wilcoxon-exact"}))
    cases += [("generated 10,000 x 3", _study(10_000, 3), {}),
              ("generated 4 x 12", _study(4, 12), {}),
              ("generated 4 x 50", _study(4, 50), {}),
              ("generated 20 x 3", _study(20, 3), {"posthoc": "sign-flip"})]
    if paper.exists():      # warm the imports (scipy.stats alone takes seconds) untimed
        an.analyse(load_trials(paper), posthoc="sign-flip", sensitivity="auto")
    big = None
    for label, trials, kw in cases:
        sec, res, caught = _timed(lambda t=trials, kw=kw: an.analyse(t, **kw), reps)
        f = res["score"].friedman
        call = "analyse(" + ", ".join(f"{k}={v!r}" for k, v in kw.items()) + ")"
        method = (f.exact_method or "—").split(";")[0]
        lines.append(f"| {label} | `{call}` | {sec:.3f} | {method} | {len(caught)} | "
                     f"{sum(len(m.notes) for m in res.metrics.values())} |")
        if label.startswith("generated 10,000"):
            big = trials
    if big is not None:
        scores = big.data.assign(score=big.data["time_s"] + 5 * big.data["collisions"])
        values = block_matrix(scores, dv="score")[0]
        n_mc = 2000 if quick else 20_000
        ours, _, _ = _timed(lambda: exact_friedman_pvalue(values, n_resamples=n_mc), reps)
        base, _, _ = _timed(lambda: _mc_per_block(values, n_mc, 0), 1)
        lines += ["", f"Monte Carlo permutation p of 10,000 x 3 ({n_mc} resamples): "
                  f"multinomial arrangement counts {ours:.3f} s vs per-block permutation "
                  f"(previous method, baseline) {base:.2f} s: **{base / ours:.0f}x**.", ""]
    return "\n".join([*lines, ""])
