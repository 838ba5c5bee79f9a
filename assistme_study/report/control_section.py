"""Report section: safety areas, the ASC boundary, its fits and the 1-D closed loop."""

from __future__ import annotations

import html
import os

from .build import ReportContext, register_section
from .tables import fmt, html_table, markdown_table

__all__ = ["control_section"]

#: Episodes per driver x controller in the report's closed loop (seeded: same bytes each run).
N_EPISODES = 1000


@register_section
def control_section(ctx: ReportContext) -> tuple[str, str]:
    """The controller built on the naughty child's maps, and what it does in closed loop."""
    import pandas as pd

    from ..control import (
        ASC,
        NA,
        RB,
        LimiterParams,
        MapPair,
        PowerBoundary,
        asc_boundary,
        closed_loop,
        closed_loop_frame,
        fit_power_boundary,
        plots,
    )

    maps = MapPair.from_solver("naughty")
    b = asc_boundary(maps)
    b_paper = asc_boundary(maps, stop_cap=False)
    fit = fit_power_boundary(b)
    edge_fit = fit_power_boundary(b.edge_table)
    areas = b.areas
    counts = areas.counts()
    ctx.table("control_safety_areas", pd.DataFrame([{
        "driver": maps.driver, "plateau_s": areas.plateau, "delta_s": areas.delta, **counts,
        "obstacle_edge_x_at_v_top_m": areas.obstacle_edge()}]))
    bnd = pd.DataFrame({"s_m": b.table.s, "x_m": b.x_C - b.table.s, "v_bnd_mps": b.table.v})
    ctx.table("control_boundary", bnd)
    fits = pd.DataFrame([
        {"boundary": "with stopping cap (used)", "x_A_m": fit.x_A, "delta_s_m": fit.delta_s,
         "N": fit.exponent, "rmse_mps": fit.rmse, "max_abs_error_mps": fit.max_abs_error,
         "authors_N2_rmse_mps": fit.authors_rmse},
        {"boundary": "edge + threshold (paper's construction)", "x_A_m": edge_fit.x_A,
         "delta_s_m": edge_fit.delta_s, "N": edge_fit.exponent, "rmse_mps": edge_fit.rmse,
         "max_abs_error_mps": edge_fit.max_abs_error,
         "authors_N2_rmse_mps": edge_fit.authors_rmse},
    ])
    ctx.table("control_boundary_fits", fits)
    f1 = plots.plot_safety_areas(areas, ctx.figure("control_safety_areas.png"))
    f2 = plots.plot_threshold_plane(b, ctx.figure("control_threshold_plane.png"))
    f3 = plots.plot_boundary_fits(b, fit, ctx.figure("control_boundary_fits.png"),
                                  edge_fit=edge_fit)
    f4 = plots.plot_joystick_scaling(ctx.figure("control_joystick_scaling.png"))
    v_top = maps.plant.v_max
    authors = PowerBoundary(0.85, 2.0, v_top)
    ctrls = {
        "NA (no assistance)": NA(),
        "RB (linear, ours)": RB(),
        "ASC: edge + threshold only": ASC(b_paper),
        "ASC: map boundary (default)": ASC(b),
        "ASC: closed-form fit": ASC(fit.boundary),
        "ASC: authors' N=2": ASC(authors),
        "ASC: authors' N=2, demand gate": ASC(authors, LimiterParams(gate="demand")),
    }
    loop = closed_loop_frame(closed_loop(ctrls, plant=maps.plant, n_episodes=N_EPISODES,
                                         seed=ctx.seed))
    ctx.table("control_closed_loop", loop)
    short = loop[["driver", "controller", "hit_rate", "hit_rate_se", "stop_rate",
                  "mean_time_to_stop_s"]]
    rates = loop.pivot(index="driver", columns="controller", values="hit_rate")
    cut = bool((rates["ASC: map boundary (default)"] < rates["NA (no assistance)"]).all())
    paper_cut = bool((rates["ASC: edge + threshold only"] < rates["NA (no assistance)"]).all())
    rel = [os.path.relpath(p, ctx.out) for p in (f1, f2, f3, f4)]
    counts_txt = ", ".join(f"{k} {v}" for k, v in counts.items())
    paper_txt = ("also cuts it" if paper_cut else
                 "does not: the expert and the naughty child hit the obstacle in every "
                 "episode, as without assistance")
    text = [
        f"Safety areas from the naughty child's two maps: D = J_penalty - J_no-penalty sits "
        f"on a plateau of {fmt(areas.plateau)} s; a state is unsafe where D exceeds it by "
        f"more than delta = {fmt(areas.delta)} s (half the extra cost of one penalised "
        f"step). States: {counts_txt}. The obstacle area's edge leaves v_top at x = "
        f"{fmt(areas.obstacle_edge())} m (the issue expected about 2.45 m).",
        f"Boundary: the feasibility edge (shape, end at C, safety) placed by the threshold "
        f"tau = {fmt(b.threshold)} s on the no-penalty map (A at x = {fmt(b.x_A)} m; the level "
        f"set alone is a near-vertical brake line that reaches v = 0 short of C). Near C that "
        f"curve is steeper than the sampled speed loop can follow without overshoot, kappa_c "
        f"= (1 - sigma1)^2 / (4 sigma2 dt) = {fmt(b.cap_slope)} 1/s, so the used boundary is "
        f"capped at kappa_c * s. The cap is derived from the model, not fitted to an outcome; "
        f"it makes assistance start {fmt(b.delta_s)} m before C, so tau no longer decides "
        f"where it starts.",
        f"Closed form v_max((x - d_max)/(x_A - d_max))^N fitted by least squares: "
        f"to the paper's construction N = {fmt(edge_fit.exponent)}, x_A = "
        f"{fmt(edge_fit.x_A)} m (RMSE {fmt(edge_fit.rmse)} m/s; the authors' N = 2, 0.85 m "
        f"is {fmt(edge_fit.authors_rmse)} m/s away); to the capped boundary N = "
        f"{fmt(fit.exponent)}, x_A = {fmt(fit.x_A)} m (RMSE {fmt(fit.rmse)} m/s).",
        f"Closed loop (spec section 2 model, {N_EPISODES} seeded episodes per driver, start "
        f"at rest at x = 0, hit = reaching the obstacle with v > 0.02 m/s): the default ASC "
        f"{'cuts' if cut else 'does NOT cut'} the hit rate against NA for every driver. "
        f"The paper's construction alone (no stopping cap) "
        f"{paper_txt}; "
        f"so does the authors' deployed quadratic with the paper's state gate, whose one-"
        f"sample leak at rest below the boundary the demand gate removes.",
        "The ASC's 1-D boundary is built on the naughty child's maps and applied to all three "
        "simulated drivers; the blind driver's random reversals keep its hit rate above 0.",
    ]
    md = ["## 3. Assist-as-needed controller (ASC)", "", *[f"- {t}" for t in text], "",
          *[f"![{os.path.basename(r)}]({r})" for r in rel], "",
          "### Safety areas", "", markdown_table(ctx.tables["control_safety_areas"]), "",
          "### Boundary fits", "", markdown_table(fits), "",
          "### Closed loop, hit rate per driver and controller", "", markdown_table(short), ""]
    htm = ["<h2>3. Assist-as-needed controller (ASC)</h2><ul>",
           *[f"<li>{html.escape(t)}</li>" for t in text], "</ul>",
           *[f'<img src="{html.escape(r)}" width="420">' for r in rel],
           "<h3>Safety areas</h3>", html_table(ctx.tables["control_safety_areas"]),
           "<h3>Boundary fits</h3>", html_table(fits),
           "<h3>Closed loop</h3>", html_table(short)]
    return "\n".join(md), "\n".join(htm)
