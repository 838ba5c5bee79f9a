"""The solver section of BENCHMARKS.md: policy iteration against pymdptoolbox, peak memory,
the backends."""

from __future__ import annotations

import contextlib
import io
import math
import statistics
import sys
import time
import warnings

import numpy as np

from .._timing import median_time as _median_time

__all__ = ["solver_section"]


_RSS_PROBE = """
import json, time
import assistme_study.solver as am

def status():
    with open("/proc/self/status") as fh:
        f = dict(line.split(":", 1) for line in fh)
    return int(f["VmRSS"].split()[0]), int(f["VmHWM"].split()[0])

am.solve("expert", penalty=False, refine=1, backend={backend!r})  # warm the imports
with open("/proc/self/clear_refs", "w") as fh:  # reset the high-water mark to VmRSS
    fh.write("5")
rss0, _ = status()
t0 = time.perf_counter()
m = am.solve({driver!r}, penalty={penalty!r}, refine={r}, backend={backend!r})
sec = time.perf_counter() - t0
_, hwm = status()
print(json.dumps({{"rss0_kib": rss0, "hwm_kib": hwm, "seconds": sec}}))
"""


def _peak_rss(driver: str, penalty: bool, r: int, backend: str = "auto") -> dict | None:
    """Solve one map in a fresh interpreter and read its peak resident set size (MiB).

    The high-water mark is reset (``/proc/self/clear_refs``) after the imports and a
    warm-up solve; ``peak`` is the process's mark after the solve (interpreter and
    imports included), ``growth`` its rise above the resident size at the reset: the
    memory the solve itself needed, the compiled kernels' allocations included (which
    tracemalloc would not see). ``None`` where /proc does not provide this (not Linux).
    """
    import json
    import subprocess

    code = _RSS_PROBE.format(r=r, driver=driver, penalty=penalty, backend=backend)
    try:
        out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                             text=True).stdout
    except (subprocess.CalledProcessError, OSError):
        return None
    row = json.loads(out.strip().splitlines()[-1])
    return {"peak": row["hwm_kib"] / 1024,
            "growth": max(0, row["hwm_kib"] - row["rss0_kib"]) / 1024,
            "seconds": row["seconds"]}


def _pymdptoolbox_vi(driver: str, penalty: bool, refine: int, epsilon: float = 1e-12,
                     max_iter: int = 1_000_000):
    """pymdptoolbox ValueIteration on the identical MDP, end to end like ``solve()``: from
    the problem (grid, driver, costs) to J. Returns (seconds, J, iterations, model)."""
    import mdptoolbox.mdp as mdp
    import mdptoolbox.util as util

    from assistme_study import solver as am

    t0 = time.perf_counter()
    model = am.build_model(am.make_grid(refine=refine), am.DRIVERS[driver], penalty=penalty)
    P = model.control_matrices()
    R = -np.repeat(model.cost.ravel()[:, None], len(P), axis=1)
    check, util.check = util.check, (lambda *a, **k: None)  # == skip_check=True (newer API)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            vi = mdp.ValueIteration(P, R, 1.0, epsilon=epsilon, max_iter=max_iter)
            vi.run()
    finally:
        util.check = check
    sec = time.perf_counter() - t0
    return sec, -np.asarray(vi.V).reshape(model.shape), vi.iter, model


def solver_section(ctx: dict) -> str:
    """Benchmarks of the dynamic-programming solver (issue 3 §4)."""
    from assistme_study import solver as am
    from assistme_study.solver import _fast

    quick = ctx.get("quick", False)
    repeats = ctx.get("repeats", 7)
    compiled = _fast.available()
    lines = ["## Solver (issue 3 §4)", "",
             f"Backend of `solve()` (`backend=\"auto\"`): {_fast.describe('auto')}. "
             "The compiled kernels (`assistme_study/solver/_kernels.c`, built by "
             "`pip install` where a C compiler exists) and the NumPy/SciPy reference "
             "(`backend=\"numpy\"`) give the same maps, policies and iteration counts "
             "(tests/test_solver_kernels.py); both are timed below.", ""]
    lines += _paper_maps(am, repeats)
    lines += _refinement_rows(am, quick)
    lines += _side_by_side(am, quick, compiled)
    lines += _refinement_study(am, quick)
    return "\n".join(lines)


def _paper_maps(am, repeats: int) -> list[str]:
    """The six paper maps (r = 1) on both backends, model building included."""
    lines: list[str] = []
    am.solve_all()  # warm-up (imports, caches)
    med, times, maps = _median_time(am.solve_all, repeats)
    am.solve_all(backend="numpy")
    med_np, times_np, _ = _median_time(lambda: am.solve_all(backend="numpy"), repeats)
    lines += [
        "### Six paper maps (r = 1, policy iteration, model building included)",
        "",
        f"`solve_all()`, median of {repeats} runs: **{med * 1e3:.1f} ms** total for all six "
        f"maps (target <= 250 ms; runs: {', '.join(f'{t * 1e3:.1f}' for t in times)} ms). "
        f"NumPy reference backend in the same run: {med_np * 1e3:.1f} ms "
        f"(compiled / NumPy = {med / med_np:.3f}, {med_np / med:.1f}× faster).",
        "",
        "| driver | penalty | mean J (s) | J(0,0) (s) | PI evaluations | excluded |",
        "|---|---|---|---|---|---|",
    ]
    for (d, pen), m in maps.items():
        lines.append(f"| {d} | {pen} | {m.mean_J:.9f} | {m.J00:.9f} | {m.iterations} | "
                     f"{m.excluded_states} |")
    lines.append("")
    return lines


def _refinement_rows(am, quick: bool) -> list[str]:
    """Time and peak memory per map at r = 2, 4, 8, and the time's scaling in the states."""
    lines: list[str] = []
    refines = (2, 4) if quick else (2, 4, 8)
    lines += [
        "### Refinement: time and peak memory per map",
        "",
        "Driver supports unrefined (the drivers' values kept), single-cell terminal. Time: "
        "`solve()` end to end (model, reachability, PI), median of 3 runs (1 at r = 8). "
        "Memory: the same map solved once more in a fresh interpreter whose resident-set "
        "high-water mark is reset after the imports and a warm-up solve; `peak RSS` is "
        "the mark after the solve (interpreter and numpy/scipy included), `growth` its "
        "rise during the solve (the compiled kernels' allocations included, which "
        "tracemalloc would not see). Target: expert, r = 8 in <= 30 s and <= 4 GB.",
        "",
        "| r | driver | penalty | states | controls | seconds | peak RSS MiB | growth MiB "
        "| PI evaluations | mean J (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    scaling: dict[int, float] = {}
    state_counts: dict[int, int] = {}
    for r in (1, *refines):
        for d in am.PAPER_DRIVERS:
            for pen in (False, True):
                if (quick and r > 2 and d != "expert") or (r == 1 and not (d == "expert"
                                                                           and pen)):
                    continue

                def run(d=d, pen=pen, r=r):
                    return am.solve(d, penalty=pen, refine=r)

                sec, _, m = _median_time(run, 3 if r < 8 else 1)
                if d == "expert" and pen:
                    scaling[r] = sec
                    state_counts[r] = m.J.size
                if r == 1:
                    continue
                mem = _peak_rss(d, pen, r) or {"peak": math.nan, "growth": math.nan}
                lines.append(f"| {r} | {d} | {pen} | {m.J.size} | {m.u.size} | {sec:.3f} | "
                             f"{mem['peak']:.0f} | {mem['growth']:.1f} | {m.iterations} | "
                             f"{m.mean_J:.4f} |")
    lines.append("")
    rs = sorted(scaling)
    if len(rs) >= 2:
        xs = np.log([state_counts[r] for r in rs])
        ys = np.log([scaling[r] for r in rs])
        slope = float(np.polyfit(xs, ys, 1)[0])
        slope_hi = float(np.polyfit(xs[1:], ys[1:], 1)[0]) if len(rs) > 2 else math.nan
        lines += [
            f"Scaling (expert, penalty, median `solve()` time versus states, "
            f"r = {', '.join(map(str, rs))}: "
            f"{', '.join(f'{scaling[r] * 1e3:.1f} ms' for r in rs)}): time ∝ "
            f"states^{slope:.2f} (fit over r >= 2: states^{slope_hi:.2f}).",
            "",
        ]
    return lines


def _side_by_side(am, quick: bool, compiled: bool) -> list[str]:
    """Our solver against pymdptoolbox on the identical MDP (skipped when it is absent)."""
    lines = ["### Side by side with pymdptoolbox (identical MDP)", ""]
    try:
        import mdptoolbox  # noqa: F401
    except ImportError:
        return [*lines, "pymdptoolbox is not installed (`pip install -e '.[bench]'`); "
                "skipped.", ""]
    lines += [
        "pymdptoolbox 4.0b3 (the PyPI release) has no `skip_check` argument; the "
        "equivalent is used: `mdptoolbox.util.check` is replaced by a no-op for the "
        "call. It maximises reward, so R = −g; the terminal state is absorbing with "
        "reward 0 (P[u][T, T] = 1). Discount 1 is accepted (it prints a convergence "
        "warning, silenced); with discount 1 its stopping rule is span(V_n − V_{n−1}) "
        "< ε, used with ε = 1e-12. P is the list of per-control scipy.sparse matrices "
        "from `MDPModel.control_matrices()`. Both sides are timed end to end from the "
        "same problem description (grid, driver, costs) to J: theirs builds the grid "
        "and the model (`build_model`), then P and R, then runs; ours is `solve()` "
        "(grid, model, reachability, PI). Ours with the NumPy backend: median of 3. "
        "Then interleaved rounds, each three runs of ours (compiled, their median) and "
        "one of pymdptoolbox: 5 rounds (3 where one pymdptoolbox run takes over 2 s, 1 "
        "over 20 s), so that drift of this shared machine's speed, which moves single "
        "timings by up to 2× from minute to minute, hits both sides alike. Speed-up = "
        "median pymdptoolbox / median ours (compiled), with the range of the per-round "
        "ratios. Target >= 10× at r = 1, 2, 4; same J to 1e-8.",
        "",
        "| r | driver | penalty | states | ours (ms) | ours, NumPy (ms) "
        "| pymdptoolbox VI (ms) | VI iterations | speed-up (per-round range) "
        "| max abs ΔJ |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    speedups = []
    for r in ((1, 2) if quick else (1, 2, 4)):
        for d, pen in (("expert", True), ("blind", False), ("naughty", True)):
            row, speedup = _compare(am, d, pen, r)
            lines.append(row)
            speedups.append(speedup)
    lines += ["", f"Smallest speed-up in this run: {min(speedups):.1f}× "
              f"({'target met' if min(speedups) >= 10 else 'TARGET MISSED'}"
              f"{'' if compiled else '; the compiled kernels are not installed'}).", ""]
    return lines


def _compare(am, d: str, pen: bool, r: int) -> tuple[str, float]:
    """One map timed against pymdptoolbox's value iteration in interleaved rounds: the table
    row and the speed-up (median theirs / median ours)."""

    def ours_run(d=d, pen=pen, r=r):
        return am.solve(d, penalty=pen, refine=r)

    ours_np, _, _ = _median_time(
        lambda d=d, pen=pen, r=r: am.solve(d, penalty=pen, refine=r,
                                           backend="numpy"), 3)
    # interleaved rounds (ours x3, theirs x1), so that drift of the machine's
    # speed hits both sides alike
    mine, theirs_t, ratios = [], [], []
    rounds, first = 5, None
    for i in range(rounds):
        t_ours, _, m = _median_time(ours_run, 3)
        t_theirs, J_theirs, iters, _ = _pymdptoolbox_vi(d, pen, r)
        mine.append(t_ours)
        theirs_t.append(t_theirs)
        ratios.append(t_theirs / t_ours)
        first = t_theirs if first is None else first
        if i == 0 and first > 2:
            rounds = 3 if first < 20 else 1
        if i + 1 >= rounds:
            break
    ours = statistics.median(mine)
    theirs = statistics.median(theirs_t)
    dj = float(np.nanmax(np.abs(J_theirs - m.J)))
    row = (f"| {r} | {d} | {pen} | {m.J.size} | {ours * 1e3:.1f} | "
           f"{ours_np * 1e3:.1f} | {theirs * 1e3:.1f} | {iters} | "
           f"**{theirs / ours:.1f}×** ({min(ratios):.1f}–{max(ratios):.1f}, "
           f"{len(ratios)} rounds) | {dj:.1e} |")
    return row, theirs / ours


def _refinement_study(am, quick: bool) -> list[str]:
    """Mean J versus refinement, both terminal definitions."""
    lines: list[str] = []
    lines += [
        "### Mean J versus refinement (blind driver, support refined, no penalty)",
        "",
        "`cell`: the single grid cell (x_hi, 0) — it shrinks with r, so the problem "
        "changes. `physical`: the closed set x_hi − x <= Δx₁/2, |v| <= Δv₁/2 (the "
        "paper-grid cell), the same physical target at every r.",
        "",
    ]
    t0 = time.perf_counter()
    study = am.refinement_study("blind", refines=(1, 2) if quick else (1, 2, 4))
    lines.append(study[["terminal", "refine", "n_states", "n_terminal", "n_controls",
                        "n_demands", "mean_J", "J00", "iterations", "seconds"]]
                 .to_markdown(index=False, floatfmt=".4f")
                 if _has_tabulate() else "```\n" + study.to_string(index=False) + "\n```")
    lines += ["", f"(study time {time.perf_counter() - t0:.1f} s)", ""]
    return lines


def _has_tabulate() -> bool:
    try:
        import tabulate  # noqa: F401
    except ImportError:
        return False
    return True
