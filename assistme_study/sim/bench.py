"""``make bench`` section: the simulated study, vectorised against a per-participant loop.

Measured: ``simulate_study(100, pool="experienced", circuit="study")`` (100 participants x 3
conditions, the full circuit: four round trips) with all 300 trials stepped together, and the
same code run one participant at a time (``vectorise=False``: a batch of that participant's
three trials). Each participant's trials are independent of the others' (their own seeds), so
the loop's cost is linear in the number of participants: it is timed on a subset
(:data:`LOOP_SUBSET` participants) and scaled; the subset's results are checked to be equal
to the vectorised run's, bit for bit.
"""

from __future__ import annotations

from .._timing import median_time as _timed

__all__ = ["simulation_section", "LOOP_SUBSET"]

#: Participants timed in the per-participant loop (scaled to the full study).
LOOP_SUBSET = 5


def simulation_section(ctx: dict) -> str:
    """Markdown for BENCHMARKS.md (``ctx``: ``quick``, ``repeats``)."""
    from .study import default_controllers, simulate_study

    quick = bool(ctx.get("quick"))
    n = 20 if quick else 100
    sub = min(LOOP_SUBSET, n) if not quick else 4
    repeats = 1 if quick else max(1, min(3, int(ctx.get("repeats", 3))))
    ctrls = default_controllers()  # the solver's maps once, outside the timings

    def vec():
        return simulate_study(n, seed=1, controllers=ctrls)

    def loop():
        return simulate_study(sub, seed=1, controllers=ctrls, vectorise=False)

    t_vec, all_vec, res = _timed(vec, repeats)
    t_loop, all_loop, res_loop = _timed(loop, 1)  # ~20x the vectorised time: once
    per = t_loop / sub
    t_loop_full = per * n
    ids = [f"P{i + 1:03d}" for i in range(sub)]
    same = res_loop.summary.equals(res.summary[res.summary["participant"].isin(ids)]
                                   .reset_index(drop=True))
    steps = int(res.summary["time_s"].max() * res.settings["rate_hz"]) + 1
    samples = len(res.logs)
    lines = [
        "## Simulated study (issue 13 §6)", "",
        f"`simulate_study({n}, pool='experienced', circuit='study')`: {n} participants x 3 "
        f"conditions x the full `study` circuit (4 round trips), 10 Hz control, "
        f"{samples:,} samples; the longest trial is {steps:,} control periods. Target: under "
        "10 s on 2 cores and at least 10x faster than a per-participant loop of the same code.",
        "",
        "| measurement | value |", "|---|---|",
        f"| vectorised, all {3 * n} trials in one batch (median of {repeats}) | {t_vec:.2f} s |",
        f"| per-participant loop, {sub} participants (one run) | {t_loop:.2f} s "
        f"({per:.2f} s per participant) |",
        f"| per-participant loop scaled to {n} participants | {t_loop_full:.1f} s |",
        f"| speed-up (loop / vectorised) | {t_loop_full / t_vec:.1f}x |",
        f"| loop's {sub} participants equal to the vectorised run's | "
        f"{'yes' if same else 'NO'} |",
        f"| all runs (s): vectorised | {', '.join(f'{t:.2f}' for t in all_vec)} |",
        f"| all runs (s): loop | {', '.join(f'{t:.2f}' for t in all_loop)} |",
        "",
    ]
    if not quick:
        lines += _calibration_lines()
    return "\n".join(lines)


def _calibration_lines() -> list[str]:
    """Calibration of the bundled study (issue 20 §7, target <= 60 s), and the paper set."""
    import os

    from .calibrate import calibrate_pool
    from .study import simulate_study

    here = os.path.join(os.path.dirname(__file__), "..", "..", "data", "paper_trials_long.csv")
    if not os.path.exists(here):
        return ["(calibration: data/paper_trials_long.csv not found; skipped)", ""]
    t_cal, _, res = _timed(lambda: calibrate_pool(here, seed=0), 1)
    t_paper, _, _ = _timed(lambda: simulate_study(100, seed=1, controller_set="paper"), 1)
    return [
        "## Calibration of a pool to a study (issue 20 §7)", "",
        "| measurement | value |", "|---|---|",
        f"| `calibrate_pool(data/paper_trials_long.csv, seed=0)` (defaults: budget 8, 40 "
        f"simulated, 100 bootstrap; {res.settings['trials_simulated']:,} trials) | "
        f"{t_cal:.1f} s |",
        f"| `simulate_study(100, controller_set='paper')` on the study circuit | "
        f"{t_paper:.2f} s |", ""]
