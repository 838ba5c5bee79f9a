"""``make bench`` section: the simulated study, the calibration, and simulate on Dask.

Measured (``python -m assistme_study.bench --only simulation``):

- ``simulate_study(100, circuit="study")`` (100 participants x 3 conditions, the full circuit:
  four round trips) with all 300 trials stepped together, for the two controller sets
  (``paper``: the study's, the default for the experienced pool; ``toolkit``: the ASC2D set),
  median of several runs, wall-clock and CPU time (on a shared machine the CPU time is the
  steadier number); and the same code run one participant at a time (``vectorise=False``) on
  a subset (:data:`LOOP_SUBSET` participants), scaled, whose results are checked to be equal
  to the vectorised run's, bit for bit;
- ``calibrate_pool(data/paper_trials_long.csv, seed=0)`` with its defaults (target <= 60 s);
- ``simulate_study(10_000, workers=2, logs=False)``: 10,000 participants x 3 on a 2-worker
  local Dask cluster (the samples are not kept: 10,000 participants hold about 3 GB of them).
"""

from __future__ import annotations

import time

from .._timing import median_time as _timed

__all__ = ["simulation_section", "LOOP_SUBSET", "DASK_PARTICIPANTS"]

#: Participants timed in the per-participant loop (scaled to the full study).
LOOP_SUBSET = 5
#: Participants of the Dask run (x 3 conditions).
DASK_PARTICIPANTS = 10_000


def _cpu_timed(fn, repeats):
    """(median wall, median CPU, all walls, last result) over ``repeats`` runs."""
    import statistics

    walls, cpus, out = [], [], None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), walls, out


def simulation_section(ctx: dict) -> str:
    """Markdown for BENCHMARKS.md (``ctx``: ``quick``, ``repeats``)."""
    from ..sim.controllers import default_controllers
    from ..sim.study import simulate_study

    quick = bool(ctx.get("quick"))
    n = 20 if quick else 100
    sub = min(LOOP_SUBSET, n) if not quick else 4
    repeats = 1 if quick else max(3, min(5, int(ctx.get("repeats", 5))))
    ctrls = default_controllers()  # the solver's maps once, outside the timings
    simulate_study(2, seed=1, max_time_s=20)  # warm the imports

    w_paper, c_paper, all_paper, res = _cpu_timed(
        lambda: simulate_study(n, seed=1, controller_set="paper"), repeats)
    w_tool, c_tool, all_tool, _ = _cpu_timed(
        lambda: simulate_study(n, seed=1, controllers=ctrls), repeats)
    t_loop, all_loop, res_loop = _timed(
        lambda: simulate_study(sub, seed=1, controller_set="paper", vectorise=False), 1)
    per = t_loop / sub
    t_loop_full = per * n
    ids = [f"P{i + 1:03d}" for i in range(sub)]
    same = res_loop.summary.equals(res.summary[res.summary["participant"].isin(ids)]
                                   .reset_index(drop=True))
    steps = int(res.summary["time_s"].max() * res.settings["rate_hz"]) + 1
    lines = [
        "## Simulated study (issues 13 and 20)", "",
        f"`simulate_study({n}, circuit='study')`: {n} participants x 3 conditions x the full "
        f"`study` circuit (4 round trips), 10 Hz control, {len(res.logs):,} samples; the "
        f"longest trial is {steps:,} control periods. Target (issue 20): 100 x 3 in at most "
        "3 s. Medians of the runs; CPU time beside the wall-clock time (the machine may be "
        "shared).", "",
        "| measurement | wall (s) | CPU (s) |", "|---|---|---|",
        f"| controller set `paper` (the study's), all {3 * n} trials in one batch | "
        f"{w_paper:.2f} | {c_paper:.2f} |",
        f"| controller set `toolkit` (ASC2D), all {3 * n} trials in one batch | "
        f"{w_tool:.2f} | {c_tool:.2f} |",
        f"| per-participant loop (`paper`), {sub} participants, one run | {t_loop:.2f} | |",
        f"| per-participant loop scaled to {n} participants | {t_loop_full:.1f} | |",
        "",
        f"Speed-up of the batch over the loop: {t_loop_full / w_paper:.1f}x; the loop's {sub} "
        f"participants equal to the batch's: {'yes' if same else 'NO'}. All runs (wall, s): "
        f"paper {', '.join(f'{t:.2f}' for t in all_paper)}; toolkit "
        f"{', '.join(f'{t:.2f}' for t in all_tool)}.", "",
    ]
    if not quick:
        lines += _calibration_lines() + dask_lines()
    return "\n".join(lines)


def _calibration_lines() -> list[str]:
    """Calibration of the bundled study (issue 20 §7, target <= 60 s)."""
    import os

    from ..sim.calibrate import calibrate_pool

    here = os.path.join(os.path.dirname(__file__), "..", "..", "data", "paper_trials_long.csv")
    if not os.path.exists(here):
        return ["(calibration: data/paper_trials_long.csv not found; skipped)", ""]
    w, c, _, res = _cpu_timed(lambda: calibrate_pool(here, seed=0), 1)
    s = res.settings
    return [
        "## Calibration of a pool to a study (issue 20 §7)", "",
        "| measurement | wall (s) | CPU (s) |", "|---|---|---|",
        f"| `calibrate_pool(data/paper_trials_long.csv, seed=0)` (defaults: 40 simulated per "
        f"candidate, 100 bootstrap studies; {s['rounds']} search round(s), "
        f"{s['corrections']} correction round(s), {s['trials_simulated']:,} trials) | "
        f"{w:.1f} | {c:.1f} |", ""]


def dask_lines(participants: int = DASK_PARTICIPANTS, workers: int = 2) -> list[str]:
    """``simulate_study(participants, workers=2)`` on a local Dask cluster (issue 20 §6)."""
    from ..sim._dask import dask_available
    from ..sim.study import simulate_study

    if not dask_available():
        return ["(Dask not installed: the Dask run is skipped)", ""]
    w0 = time.perf_counter()
    res = simulate_study(participants, seed=1, workers=workers, logs=False, timeout=120)
    wall = time.perf_counter() - w0
    trials = len(res.summary)
    return [
        "## simulate on Dask (issue 20 §6)", "",
        "| measurement | value |", "|---|---|",
        f"| `simulate_study({participants:,}, workers={workers}, logs=False)`: {trials:,} "
        f"trials on a {workers}-worker LocalCluster (chunks of 250 participants), wall | "
        f"{wall:.1f} s ({trials / wall:.0f} trials/s) |",
        "| mean time NA / RB / ASC (s) | " + " / ".join(
            f"{res.summary.loc[res.summary['condition'] == c, 'time_s'].mean():.1f}"
            for c in res.settings["conditions"]) + " |", ""]
