"""Report section ``maps``: the six cost maps, policies, convergence and the drivers' ordering.

Every sentence is computed from the maps; the comparison with the paper's statements and the
reference values of its setting appears only with ``compare=("paper",)``.
"""

from __future__ import annotations

import html
import os

from .build import ReportContext
from .tables import fmt, html_table, markdown_table

__all__ = ["solver_section", "solver_statements", "REFERENCE_MAPS"]

#: Mean J over the 4,315 non-terminal states and J(0, 0) of the paper's setting (seconds), as
#: computed by an independent implementation of the model; compared with ``--compare paper``.
REFERENCE_MAPS = {
    ("expert", False): (6.291, 9.250), ("blind", False): (8.570, 12.484),
    ("naughty", False): (9.083, 12.125), ("expert", True): (18.558, 21.489),
    ("blind", True): (26.852, 30.639), ("naughty", True): (50.033, 52.807),
}
#: What the paper says about convergence: "flat after about four iterations".
PAPER_FLAT_STEPS = 4


def _steps_to_flat(trace, rel: float = 0.01) -> int:
    """First policy-iteration step whose mean J is within ``rel`` of the final one."""
    final = trace[-1]["mean_J"]
    return next(t["iteration"] for t in trace if abs(t["mean_J"] - final) <= rel * abs(final))


def _refinement_statements(refine) -> list[str]:
    out = []
    for term, g in refine.groupby("terminal", sort=False):
        g = g.sort_values("refine")
        js = g["mean_J"].to_numpy(dtype=float)
        rs = ", ".join(str(int(r)) for r in g["refine"])
        vals = ", ".join(fmt(j) for j in js)
        what = ("a single-cell terminal state" if term == "cell"
                else "a terminal set of fixed physical size")
        if len(js) < 2:
            continue
        if (js[1:] > js[:-1]).all():
            trend = "grows with the refinement"
        elif (js[1:] < js[:-1]).all():
            trend = "falls with the refinement"
        else:
            trend = "is not monotonic in the refinement"
        spread = (js.max() - js.min()) / abs(js[-1]) if js[-1] else float("inf")
        out.append(f"Refinement with {what}: mean J {trend} ({vals} s for r = {rs}; spread "
                   f"{100 * spread:.1f}% of the finest value; table solver_refinement_blind).")
    return out


def solver_statements(maps, summary, order, refine, *, paper: bool) -> list[str]:
    """The section's sentences, each conditional on the maps it describes."""
    ms = list(maps.values())
    out = []
    shape = {m.shape for m in ms}
    nu = {len(m.u) for m in ms}
    grid = (f"{next(iter(shape))[1]} x {next(iter(shape))[0]} states (x by v), "
            f"{next(iter(nu))} controls" if len(shape) == 1 and len(nu) == 1 else "")
    backends = sorted({m.backend for m in ms})
    out.append(f"{len(ms)} maps solved by policy iteration{' on ' + grid if grid else ''} "
               f"(backend: {', '.join(backends)}).")
    excl = {m.label: m.excluded_states for m in ms if m.excluded_states}
    if not excl:
        out.append("No state is excluded: from every state some policy reaches the terminal "
                   "state with probability 1.")
    else:
        out.append("Excluded states (no policy reaches the terminal state with probability "
                   "1): " + ", ".join(f"{k} {v}" for k, v in excl.items()) + ".")
    bad = [m.label for m in ms if not m.converged]
    res = max(m.residual for m in ms)
    if bad:
        out.append(f"Not converged: {', '.join(bad)} (largest residual {res:.3g} s).")
    else:
        out.append(f"Every map converged (largest Bellman residual {res:.3g} s).")
    lo = min(m.iterations for m in ms)
    hi = max(m.iterations for m in ms)
    flat = max(_steps_to_flat(m.trace) for m in ms)
    its = f"{lo}" if lo == hi else f"{lo}-{hi}"
    conv = (f"Convergence: policy iteration stops after {its} evaluations; the mean of J is "
            f"within 1% of its final value after at most {flat} steps (table "
            f"solver_convergence).")
    if paper:
        conv += (f" The paper reports flat after about {PAPER_FLAT_STEPS}: "
                 + ("consistent." if flat <= PAPER_FLAT_STEPS
                    else f"this model needs {flat}."))
    out.append(conv)
    for pen, g in order.groupby("penalty", sort=True):
        model = g["model_ordering"].iloc[0]
        slowest = g.sort_values("mean_J")["driver"].iloc[-1]
        fastest = g.sort_values("mean_J")["driver"].iloc[0]
        setting = "with penalty" if pen else "without penalty"
        text = (f"Ordering of the drivers by mean expected time to a safe stop, {setting}: "
                f"{model} (fastest first).")
        if paper:
            stated = g["paper_ordering"].iloc[0]
            if bool(g["agrees"].all()):
                text += f" This is the ordering the paper states ({stated})."
            else:
                first = stated.split(" < ")[0]
                text += (f" The paper states {stated}; with the published driver definitions "
                         f"the paper's ordering does not follow from the model")
                text += (f": {first} is the slowest to bring to a safe stop, not the fastest."
                         if first == slowest else f" (the model's fastest is {fastest}).")
        out.append(text)
    if paper and "agrees_to_1e-3" in summary:
        if bool(summary["agrees_to_1e-3"].all()):
            out.append("Mean J and J(0, 0) of all six maps agree with the reference values "
                       "of the paper's setting to 1e-3 s (table solver_maps).")
        else:
            off = ", ".join(f"{d}{' (penalty)' if p else ''}" for d, p in zip(
                summary.loc[~summary["agrees_to_1e-3"], "driver"],
                summary.loc[~summary["agrees_to_1e-3"], "penalty"], strict=True))
            out.append(f"These maps differ from the reference values of the paper's setting "
                       f"by more than 1e-3 s: {off} (table solver_maps).")
    out += _refinement_statements(refine)
    return out


def solver_section(ctx: ReportContext) -> tuple[str, str]:
    """Cost maps of the paper's setting, with statements computed from them."""
    import pandas as pd

    from ..solver import driver_ordering_table, refinement_study, solve_all
    from ..solver.plots import plot_cost_heatmaps, plot_cost_maps, plot_policies, write_convergence

    paper = "paper" in ctx.compare
    ctx.say("report: maps: solving six cost maps")
    maps = solve_all()
    rows = []
    for (driver, pen), m in maps.items():
        row = {"driver": driver, "penalty": pen, "mean_J_s": m.mean_J, "J00_s": m.J00,
               "iterations": m.iterations, "excluded_states": m.excluded_states,
               "converged": m.converged, "residual_s": m.residual}
        ref = REFERENCE_MAPS.get((driver, pen))
        if paper and ref is not None:
            row.update({"reference_mean_J_s": ref[0], "reference_J00_s": ref[1],
                        "agrees_to_1e-3": abs(m.mean_J - ref[0]) < 5e-4
                        and abs(m.J00 - ref[1]) < 5e-4})
        rows.append(row)
    summary = pd.DataFrame(rows)
    ctx.table("solver_maps", summary)
    order = driver_ordering_table(maps)
    if not paper:
        order = order.drop(columns=["paper_rank", "paper_ordering", "agrees"])
    ctx.table("solver_driver_ordering", order)
    conv = pd.DataFrame([{"driver": d, "penalty": p, "iteration": step["iteration"],
                          "mean_J_s": step["mean_J"], "changed_actions": step["changed"]}
                         for (d, p), m in maps.items() for step in m.trace])
    ctx.table("solver_convergence", conv)
    ctx.say("report: maps: refinement study (blind driver, r = 1, 2, 4)")
    refine = refinement_study("blind", refines=(1, 2, 4)).drop(columns="seconds")
    ctx.table("solver_refinement_blind", refine)
    ctx.say("report: maps: figures")
    figs = [
        plot_cost_maps(maps, ctx.figure("solver_cost_maps_3d.png",
                                        "3-D surfaces of the expected time to a safe stop J "
                                        "over position and speed, one panel per map")),
        plot_cost_heatmaps(maps, ctx.figure("solver_cost_heatmaps.png",
                                            "Heat maps of J over position and speed, rows: "
                                            "without and with penalty, columns: drivers")),
        plot_policies(maps, ctx.figure("solver_policies.png",
                                       "Optimal control per state, one colour per control "
                                       "value, per driver and penalty setting")),
        write_convergence(maps, ctx.figure("solver_convergence.png",
                                           "Mean J per policy-iteration step, one line per "
                                           "map")),
    ]
    rel = [os.path.relpath(str(p), ctx.out).replace(os.sep, "/") for p in figs]
    text = solver_statements(maps, summary, order, refine, paper=paper)
    ord_cols = [c for c in ("driver", "penalty", "mean_J", "model_rank", "paper_rank",
                            "agrees") if c in order.columns]
    md = ["## Cost maps (policy iteration)", "", *[f"- {t}" for t in text], "",
          *[f"![{ctx.alt[r]}]({r})" for r in rel], "",
          "### The six maps", "", markdown_table(summary), "",
          "### Ordering of the drivers", "", markdown_table(order[ord_cols]), "",
          "### Mean J versus refinement (blind driver)", "",
          markdown_table(refine[["terminal", "refine", "n_states", "mean_J", "J00",
                                 "iterations"]]), ""]
    htm = ["<h2>Cost maps (policy iteration)</h2><ul>",
           *[f"<li>{html.escape(t)}</li>" for t in text], "</ul>",
           *[f'<figure class="{"figure" if "convergence" in r else "wide"}">'
             f'<img src="{html.escape(r)}" alt="{html.escape(ctx.alt[r])}" '
             f'style="width:100%"><figcaption>{html.escape(ctx.alt[r])}</figcaption>'
             f'</figure>' for r in rel],
           "<h3>The six maps</h3>", html_table(summary),
           "<h3>Ordering of the drivers</h3>", html_table(order[ord_cols]),
           "<h3>Mean J versus refinement (blind driver)</h3>", html_table(refine)]
    return "\n".join(md), "\n".join(htm)
