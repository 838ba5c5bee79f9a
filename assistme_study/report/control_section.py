"""Report section: safety areas, the ASC boundary, its fits and the 1-D closed loop."""

from __future__ import annotations

import html
import os

from .build import ReportContext, register_section
from .tables import fmt, html_table, markdown_table

__all__ = ["control_section"]

#: Episodes per driver x controller in the report's closed loop (seeded: same bytes each run).
N_EPISODES = 1000
NA_LABEL = "NA (no assistance)"
PAPER_LABEL = "ASC: edge + threshold only (paper's construction)"
DEFAULT_LABEL = "ASC: map boundary (default)"
AUTHORS_NODE_LABEL = "ASC: authors' N=2, exact switching law (their node)"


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
    edge_top_x = areas.obstacle_edge()[-1][1]  # (v, x_min) of the top speed row
    ctx.table("control_safety_areas", pd.DataFrame([{
        "driver": maps.driver, "plateau_s": areas.plateau, "delta_s": areas.delta, **counts,
        "obstacle_edge_x_at_v_top_m": edge_top_x}]))
    ctx.table("control_obstacle_edge", pd.DataFrame(areas.obstacle_edge(),
                                                    columns=["v_mps", "x_min_m"]))
    bnd = pd.DataFrame({"s_m": b.table.s, "x_m": b.x_C - b.table.s, "v_bnd_mps": b.table.v})
    ctx.table("control_boundary", bnd)
    fits = pd.DataFrame([
        {"boundary": "with stopping cap (used)", "x_A_m": fit.x_A, "delta_s_m": fit.delta_s,
         "N": fit.exponent, "rmse_mps": fit.rmse, "max_abs_error_mps": fit.max_abs_error,
         "authors_N2_rmse_mps": fit.authors_rmse},
        {"boundary": "edge + threshold (paper's construction)",
         "x_A_m": b.x_C - edge_fit.delta_s,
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
    exact = LimiterParams(blend=0.0)  # the authors' switching law, no ramp
    ctrls = {
        NA_LABEL: NA(),
        "RB (linear, ours)": RB(),
        PAPER_LABEL: ASC(b_paper),
        DEFAULT_LABEL: ASC(b),
        "ASC: map boundary, exact switching law": ASC(b, exact),
        "ASC: closed-form fit of the map boundary": ASC(fit.boundary),
        "ASC: authors' N=2": ASC(authors),
        AUTHORS_NODE_LABEL: ASC(authors, exact),
        "ASC: authors' N=2, demand gate": ASC(authors, LimiterParams(gate="demand")),
    }
    loop = closed_loop_frame(closed_loop(ctrls, plant=maps.plant, n_episodes=N_EPISODES,
                                         seed=ctx.seed))
    ctx.table("control_closed_loop", loop)
    short = loop[["driver", "controller", "hit_rate", "hit_rate_se", "stop_rate",
                  "mean_time_to_stop_s"]]
    rates = loop.pivot(index="driver", columns="controller", values="hit_rate")
    fwd = ["expert", "naughty"]

    def verdict(label: str) -> str:
        r = rates[label]
        if (r < rates[NA_LABEL]).all():
            return ("cuts the hit rate against NA for every driver ("
                    + ", ".join(f"{d} {fmt(r[d])}" for d in rates.index) + ")")
        worse = [d for d in rates.index if not r[d] < rates[NA_LABEL][d]]
        return (f"does NOT cut it for {', '.join(worse)} ("
                + ", ".join(f"{d} {fmt(r[d])}" for d in rates.index) + ")")
    rel = [os.path.relpath(p, ctx.out) for p in (f1, f2, f3, f4)]
    counts_txt = ", ".join(f"{k} {v}" for k, v in counts.items())
    na_fwd = ", ".join(f"{d} {fmt(rates[NA_LABEL][d])}" for d in fwd)
    text = [
        f"Safety areas from the naughty child's two maps: D = J_penalty - J_no-penalty sits "
        f"on a plateau of {fmt(areas.plateau)} s; a state is unsafe where D exceeds it by "
        f"more than delta = {fmt(areas.delta)} s (half the extra cost of one penalised "
        f"step). States: {counts_txt}. The obstacle area's edge at the top speed row is at "
        f"x = {fmt(edge_top_x)} m (the issue expected about 2.45 m; table "
        f"control_obstacle_edge).",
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
        f"{fmt(b.x_C - edge_fit.delta_s)} m (RMSE {fmt(edge_fit.rmse)} m/s; the authors' "
        f"N = 2, 0.85 m is {fmt(edge_fit.authors_rmse)} m/s away); to the capped boundary N = "
        f"{fmt(fit.exponent)}, x_A = {fmt(fit.x_A)} m (RMSE {fmt(fit.rmse)} m/s).",
        f"Closed loop (spec section 2 model, {N_EPISODES} seeded episodes per driver, start "
        f"at rest at x = 0, hit = reaching the obstacle with v > 0.02 m/s; NA hits in "
        f"every episode of the forward-only drivers: {na_fwd}). The default ASC "
        f"{verdict(DEFAULT_LABEL)}. The paper's construction alone (no stopping cap) "
        f"{verdict(PAPER_LABEL)}. The authors' deployed quadratic with their exact switching "
        f"law {verdict(AUTHORS_NODE_LABEL)}; our linear RB {verdict('RB (linear, ours)')}.",
        "Why: next to the obstacle a boundary steeper than kappa_c makes the sampled loop "
        "overshoot (RB's slope is v_max/0.85 m = 0.63 1/s); and with the exact law a chair "
        "at rest just below the boundary gets the full demand for one 0.5 s sample. The "
        "default 0.05 m/s ramp (blend) and the demand gate both remove that leak.",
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
