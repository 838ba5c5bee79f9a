"""``make bench`` section: batched Friedman + Conover, and the default power sweep (issue 14 §2).

* 100,000 studies of 20 participants x 3 conditions through :func:`batch.friedman_batch`
  (chi-square, Iman-Davenport F, exact p) and :func:`batch.conover_batch`, against a loop
  over ``pingouin.friedman`` + ``scikit_posthocs.posthoc_conover_friedman`` timed on a subset
  and scaled up (median seconds per study x 100,000), with the agreement on that subset.
* The whole default ``power`` sweep (7 sizes x 3 metrics, every test) in resampling mode
  on the bundled study (exact enumeration), and the same sizes simulated in-process and on
  a 2-worker local Dask cluster.
* Issue 21: the exact test with k = 4 and ties (a 10 x 4 study with integer collisions,
  n = 8, 12, 16, 2000 studies) against the chi-square run, and the exact enumeration.
"""

from __future__ import annotations

import os
import statistics
import time
import warnings
from pathlib import Path

import numpy as np

from .._timing import median_time as _median

__all__ = ["power_bench_section"]

DATA = Path(__file__).resolve().parents[2] / "data" / "paper_trials_long.csv"


def _baseline_one(v: np.ndarray):
    import pandas as pd
    import pingouin as pg
    import scikit_posthocs as sp

    b, k = v.shape
    df = pd.DataFrame({"s": np.repeat(np.arange(b), k),
                       "c": np.tile([f"c{j}" for j in range(k)], b), "y": v.ravel()})
    f = pg.friedman(df, dv="y", within="c", subject="s")
    m = sp.posthoc_conover_friedman(df, y_col="y", group_col="c", block_col="s",
                                    block_id_col="s", melted=True)
    return float(f["Q"].iloc[0]), m


def power_bench_section(ctx: dict) -> str:
    """Markdown section (see the module docstring)."""
    quick = ctx.get("quick", False)
    repeats = 1 if quick else max(3, min(ctx.get("repeats", 5), 5))
    lines = ["## Power analysis (issue 14 §2)", "", *_batched_lines(quick, repeats),
             *_sweep_lines(quick, repeats),
             f"| CPUs visible | {os.cpu_count()} |", "", *_exact_ties_lines(repeats)]
    return "\n".join([*lines, ""])


def _batched_lines(quick: bool, repeats: int) -> list[str]:
    """The batched statistics of many simulated studies against a loop over pingouin and
    scikit-posthocs (the same numbers, checked on a subset)."""
    from ..stats import batch

    S = 10_000 if quick else 100_000
    subset = 20 if quick else 200
    rng = np.random.default_rng(14)
    x = rng.normal(size=(S, 20, 3))

    def ours():   # rank once (as the power engine does), then every statistic
        r2 = batch.ranks(x)
        return batch.friedman_batch(x, r2=r2), batch.conover_batch(x, r2=r2)

    batch.friedman_batch(x[:10])                           # warm scipy's distributions
    batch.conover_batch(x[:10])
    batch._DISTS.clear()                                   # the null distribution is timed
    t_ours, ours_times, (f, c) = _median(ours, repeats)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _baseline_one(x[0])                                   # warm the imports
        per = []
        diff_q = diff_p = 0.0
        for s in range(subset):
            t0 = time.perf_counter()
            q, m = _baseline_one(x[s])
            per.append(time.perf_counter() - t0)
            diff_q = max(diff_q, abs(q - float(f["statistic"][s])))
            i, j = np.triu_indices(3, 1)
            diff_p = max(diff_p, float(np.max(np.abs(m.to_numpy()[i, j] - c["pvalue"][s]))))
    t_base = statistics.median(per) * S
    ratio = t_base / t_ours
    return [
        f"Batched statistics: {S:,} simulated studies of 20 participants x 3 conditions "
        f"(standard normal, seed 14) through `batch.friedman_batch` (chi-square, "
        f"Iman-Davenport F, exact p by one null distribution per tie pattern) and "
        f"`batch.conover_batch`, median of {repeats}. Baseline: a loop over "
        f"`pingouin.friedman` + `scikit_posthocs.posthoc_conover_friedman` on the first "
        f"{subset} studies, median seconds per study x {S:,} (the exact p-value is not in "
        f"the baseline). Target: >= 100x.", "",
        "| measurement | value |", "|---|---|",
        f"| batched, {S:,} studies (s, median; runs) | {t_ours:.2f} "
        f"({', '.join(f'{t:.2f}' for t in ours_times)}) |",
        f"| loop pingouin + scikit-posthocs, per study (ms, median of {subset}) | "
        f"{1e3 * statistics.median(per):.1f} |",
        f"| loop, scaled to {S:,} studies (s) | {t_base:.0f} |",
        f"| speed-up | {ratio:.0f}x ({'meets' if ratio >= 100 else 'MISSES'} the 100x "
        f"target) |",
        f"| max abs difference on the subset: chi-square / Conover p | {diff_q:.1e} / "
        f"{diff_p:.1e} |", ""]


def _sweep_lines(quick: bool, repeats: int) -> list[str]:
    """The default sweep of ``power --from`` and the same sizes simulated, in-process and
    (unless quick) on a 2-worker Dask cluster."""
    from ..planning import power
    from ..stats import batch

    def sweep():   # the default sweep, its null distributions built anew each run
        batch._DISTS.clear()
        return power(str(DATA))

    def mc_sweep():   # the same sizes, every one simulated (one round of 2000 studies)
        batch._DISTS.clear()
        return power(str(DATA), method="monte-carlo", max_studies=2000)

    t_sweep, sweep_times, res = _median(sweep, repeats)
    t_mc, mc_times, mc = _median(mc_sweep, repeats)
    methods = ", ".join(f"{m}: {c}" for m, c in res.rows["method"].value_counts().items())
    lines = [
        f"Default sweep: `assistme-study power --from {DATA.relative_to(DATA.parents[1])}` "
        f"({len(res.participants)} sizes x {len(res.metrics)} metrics, tests "
        f"{', '.join(res.tests)}; rows by method: {methods}; engine {res.engine}), and the "
        f"same sizes simulated (`--method monte-carlo --max-studies 2000`: {mc.studies} "
        f"studies per size, one round), median of {repeats}. Target: under 20 s on 2 cores.",
        "",
        "| measurement | value |", "|---|---|",
        f"| default sweep, in-process (s, median; runs) | {t_sweep:.2f} "
        f"({', '.join(f'{t:.2f}' for t in sweep_times)}) — "
        f"{'meets' if t_sweep < 20 else 'MISSES'} the 20 s target |",
        f"| Monte Carlo sweep, in-process (s, median; runs) | {t_mc:.2f} "
        f"({', '.join(f'{t:.2f}' for t in mc_times)}) — "
        f"{'meets' if t_mc < 20 else 'MISSES'} the 20 s target |",
    ]
    if quick:
        return lines
    try:
        import distributed  # noqa: F401
    except ImportError:
        return [*lines, "| Monte Carlo sweep, Dask LocalCluster of 2 workers | (dask not "
                "installed) |"]
    t0 = time.perf_counter()
    r2 = power(str(DATA), workers=2, method="monte-carlo", max_studies=2000)
    t_dask = time.perf_counter() - t0
    same = r2.rows.equals(mc.rows)
    return [*lines, f"| Monte Carlo sweep, Dask LocalCluster of 2 worker processes, "
            f"cluster start included (s, one run) | {t_dask:.2f}; same numbers "
            f"as in-process: {'yes' if same else 'NO'} |"]


def integer_study(participants: int = 10, conditions: int = 4, seed: int = 21):
    """A study of ``participants`` x ``conditions`` with integer collisions (Poisson, rates
    falling from 1.5 to 0.4 across the conditions; seeded) and normal times: the tie-heavy
    case of issue 21."""
    import pandas as pd

    from ..ingest import trials_from_frame

    rng = np.random.default_rng(seed)
    lam = np.linspace(1.5, 0.4, conditions)
    rows = [{"participant": f"P{i:02d}", "condition": f"C{j + 1}",
             "time_s": float(np.round(120 + 10 * rng.normal() + 5 * j)),
             "collisions": int(rng.poisson(lam[j]))}
            for i in range(participants) for j in range(conditions)]
    return trials_from_frame(pd.DataFrame(rows))


def _exact_ties_lines(repeats: int) -> list[str]:
    """Issue 21 §6: the exact test with k = 4 and ties against the chi-square run."""
    from ..planning import power
    from ..stats import batch

    trials = integer_study()
    kw = dict(participants=[8, 12, 16], studies=2000, metrics="collisions", seed=1)
    out = ["Exact p for k >= 4 with ties (issue 21 §6): `power` on a 10 x 4 study with integer "
           "collisions (`bench.power.integer_study()`, seeded), n = 8, 12, 16, 2000 Monte "
           "Carlo studies each (`max_studies=2000`: one round, as the issue measured), metric "
           "collisions; the exact test's null distributions (and their state spaces) built "
           f"anew in every run; median of {repeats}. Measured as the issue did (the command "
           "`python -m assistme_study power --from STUDY.csv ... --test chi2|exact`, start-up "
           "included) and in-process (the `power()` call alone, the study loaded). Baseline: "
           "the chi-square run, measured the same way in the same bench run. Target: the "
           "exact command <= 10x the chi-square command. (Before this change: 88 s for the "
           "exact run in-process on this machine, 1742 tie patterns on a dense grid of rank "
           "sums; the issue measured 318 s.)", "",
           "| source uncertainty | command, chi-square (s) | command, exact (s) | ratio | "
           "in-process, chi-square (s) | in-process, exact (s) | ratio | tie patterns |",
           "|---|---|---|---|---|---|---|---|"]
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        csv = os.path.join(tmp, "study.csv")
        trials.to_frame().to_csv(csv, index=False)
        cmd = [sys.executable, "-m", "assistme_study", "power", "--from", csv,
               "--participants", "8,12,16", "--studies", "2000", "--max-studies", "2000",
               "--metric", "collisions", "--method", "monte-carlo", "--seed", "1", "-q"]
        cli = {}
        for unc in ("none", "bayesian-bootstrap"):
            for test in ("chi2", "exact"):
                def call(test=test, unc=unc):
                    subprocess.run([*cmd, "--test", test, "--source-uncertainty", unc],
                                   check=True, capture_output=True, timeout=1200)

                cli[(unc, test)] = _median(call, repeats)[0]
    for unc in ("none", "bayesian-bootstrap"):
        def run(tests, unc=unc):
            batch._DISTS.clear()
            batch._SPACES.clear()
            return power(trials, tests=tests, max_studies=2000, source_uncertainty=unc,
                         method="monte-carlo", **kw)

        t_chi, _, _ = _median(lambda: run("chi2"), repeats)
        t_ex, _, _ = _median(lambda: run("exact"), repeats)
        patterns = len(batch._DISTS)
        ratio = t_ex / t_chi
        c_chi, c_ex = cli[(unc, "chi2")], cli[(unc, "exact")]
        out.append(f"| {unc} | {c_chi:.2f} | {c_ex:.2f} | {c_ex / c_chi:.1f}x "
                   f"({'meets' if c_ex <= 10 * c_chi else 'MISSES'} the 10x target) | "
                   f"{t_chi:.2f} | {t_ex:.2f} | {ratio:.1f}x | {patterns} |")
    batch._DISTS.clear()
    batch._SPACES.clear()
    t0 = time.perf_counter()
    res = power(trials, tests="chi2,exact", **kw)
    t_def = time.perf_counter() - t0
    studies = res.rows.groupby("n")["studies"].max().to_dict()
    out += ["", f"The same with the defaults (Bayesian bootstrap, rounds up to "
                f"{res.max_studies:,} studies until decided, chi2 and exact): {t_def:.2f} s, "
                f"one run; studies per size {studies}.", ""]
    batch._DISTS.clear()
    t0 = time.perf_counter()
    ex = power(str(DATA), metrics="collisions", tests="all")
    t_enum = time.perf_counter() - t0
    methods = sorted(set(ex.rows["method"]))
    out.append(f"Exact enumeration: the bundled study's collisions at n = "
               f"{', '.join(map(str, ex.participants))}, every test, Bayesian bootstrap "
               f"(methods {', '.join(methods)}): {t_enum:.2f} s, one run.")
    return out
