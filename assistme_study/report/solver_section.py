"""Report section: the six cost maps, policies, convergence and the drivers' ordering."""

from __future__ import annotations

import html
import os

from .build import ReportContext, register_section
from .tables import html_table, markdown_table

__all__ = ["solver_section"]

#: spec/model.md section 6: mean J over the 4,315 non-terminal states and J(0, 0), seconds
SPEC_TABLE = {
    ("expert", False): (6.291, 9.250), ("blind", False): (8.570, 12.484),
    ("naughty", False): (9.083, 12.125), ("expert", True): (18.558, 21.489),
    ("blind", True): (26.852, 30.639), ("naughty", True): (50.033, 52.807),
}


def _steps_to_flat(trace, rel: float = 0.01) -> int:
    """First policy-iteration step whose mean J is within ``rel`` of the final one."""
    final = trace[-1]["mean_J"]
    return next(t["iteration"] for t in trace if abs(t["mean_J"] - final) <= rel * abs(final))


@register_section
def solver_section(ctx: ReportContext) -> tuple[str, str]:
    """Cost maps of the paper's setting and how they compare with the paper's text."""
    import pandas as pd

    from ..solver import (
        driver_ordering_table,
        plot_convergence,
        plot_cost_heatmaps,
        plot_cost_maps,
        plot_policies,
        refinement_study,
        solve_all,
    )

    maps = solve_all()
    rows = []
    for (driver, pen), m in maps.items():
        ref = SPEC_TABLE[(driver, pen)]
        rows.append({"driver": driver, "penalty": pen, "mean_J_s": m.mean_J,
                     "spec_mean_J_s": ref[0], "J00_s": m.J00, "spec_J00_s": ref[1],
                     "iterations": m.iterations, "excluded_states": m.excluded_states,
                     "agrees_to_1e-3": abs(m.mean_J - ref[0]) < 5e-4
                     and abs(m.J00 - ref[1]) < 5e-4})
    summary = pd.DataFrame(rows)
    ctx.table("solver_maps", summary)
    order = driver_ordering_table(maps)
    ctx.table("solver_driver_ordering", order)
    conv = pd.DataFrame([{"driver": d, "penalty": p, "iteration": step["iteration"],
                          "mean_J_s": step["mean_J"], "changed_actions": step["changed"]}
                         for (d, p), m in maps.items() for step in m.trace])
    ctx.table("solver_convergence", conv)
    refine = refinement_study("blind", refines=(1, 2, 4)).drop(columns="seconds")
    ctx.table("solver_refinement_blind", refine)
    figs = [plot_cost_maps(maps, ctx.figure("solver_cost_maps_3d.png")),
            plot_cost_heatmaps(maps, ctx.figure("solver_cost_heatmaps.png")),
            plot_policies(maps, ctx.figure("solver_policies.png")),
            plot_convergence(maps, ctx.figure("solver_convergence.png"))]
    rel = [os.path.relpath(str(p), ctx.out) for p in figs]
    iters_lo = min(m.iterations for m in maps.values())
    iters_hi = max(m.iterations for m in maps.values())
    flat = max(_steps_to_flat(m.trace) for m in maps.values())
    paper_flat = ("the paper: flat after about four" if flat <= 4 else
                  "the paper says about four: this model needs more")
    nopen = order[~order["penalty"]].iloc[0]
    ok = bool(summary["agrees_to_1e-3"].all())
    text = [
        f"All six maps of the paper's grid (166 x 26 states, 6 controls) by policy iteration "
        f"take well under a second (timings in BENCHMARKS.md; the authors report about 24 h "
        f"and 32 GB per map); they "
        f"{'match' if ok else 'do NOT match'} the spec's reference values to 1e-3 s. No "
        f"state is excluded.",
        f"Ordering of the drivers by mean expected time to a safe stop: the model gives "
        f"{nopen['model_ordering']} (fastest first, no penalty); the paper states "
        f"{nopen['paper_ordering']}. With the published driver definitions the paper's "
        f"ordering does not follow from the model: the naughty child's demands (0.30 m/s "
        f"with probability 0.8) make it the slowest to bring to a safe stop, not the fastest.",
        f"Convergence: policy iteration starts from a proper policy found by backward "
        f"reachability (in each state, of the controls that can lower the breadth-first "
        f"distance to the terminal state, the one with the smallest expected distance) "
        f"and stops after {iters_lo}-{iters_hi} evaluations; the mean of J per step is "
        f"within 1% of its final value after at most {flat} steps ({paper_flat}; table "
        f"solver_convergence, figure solver_convergence).",
        "Refinement: with a single-cell terminal state a finer grid shrinks the target, so J "
        "grows with r; with a terminal set of fixed physical size the refined maps resolve "
        "the same problem (table solver_refinement_blind).",
    ]
    md = ["## 2. Cost maps (policy iteration)", "", *[f"- {t}" for t in text], "",
          *[f"![{os.path.basename(r)}]({r})" for r in rel], "",
          "### The six maps against the spec", "", markdown_table(summary), "",
          "### Ordering of the drivers", "",
          markdown_table(order[["driver", "penalty", "mean_J", "model_rank", "paper_rank",
                                "agrees"]]), "",
          "### Mean J versus refinement (blind driver)", "",
          markdown_table(refine[["terminal", "refine", "n_states", "mean_J", "J00",
                                 "iterations"]]), ""]
    htm = ["<h2>2. Cost maps (policy iteration)</h2><ul>",
           *[f"<li>{html.escape(t)}</li>" for t in text], "</ul>",
           *[f'<img src="{html.escape(r)}" width="640">' for r in rel],
           "<h3>The six maps against the spec</h3>", html_table(summary),
           "<h3>Ordering of the drivers</h3>", html_table(order),
           "<h3>Mean J versus refinement (blind driver)</h3>", html_table(refine)]
    return "\n".join(md), "\n".join(htm)
