"""Report section: safety areas, the ASC boundary variants, the chair-like closed loop, the
threshold / driver sweep, grid convergence and the drivers' ordering.

Every sentence is produced by a rule from the section's own tables: numbers are read from
them, comparisons ("cuts", "wins", "moves") are evaluated on them, and a sentence appears only
when its condition holds.
"""

from __future__ import annotations

import html
import math
import os

from .build import ReportContext, register_section
from .tables import fmt, html_table, markdown_table

__all__ = ["control_section"]

#: Episodes per driver x controller in the main closed-loop table (seeded: same bytes each run).
N_EPISODES = 400
#: Episodes per (maps driver, tau, simulated driver) in the threshold sweep.
N_SWEEP = 150
#: Thresholds of the sweep (s).
SWEEP_TAUS = (5.0, 6.0, 7.0, 8.0, 10.0, 12.0)
#: Rest tolerance (m/s) of "time to stop" (the evaluation's default).
STOP_TOL = 0.02
#: Grid refinements of the convergence table.
REFINES = (1, 2, 4)

#: In-process memo of the seeded closed-loop runs (pure functions of the keys: a second build
#: in the same process, e.g. the report's determinism check, reuses them).
_MEMO: dict = {}

NA_LABEL = "NA (no assistance)"
RB_LABEL = "RB (linear, ours)"
AUTHORS_LABEL = "ASC: authors' N=2, 0.85 m (v_max 0.536)"
NODE_LABEL = "ASC: authors' node as deployed (v_max 0.715, exact law)"
NODE_TOL_LABEL = "ASC: authors' node as deployed, exact law with speed tolerance"
EXACT_LABEL = "ASC: default boundary, exact law"
EXACT_TOL_LABEL = "ASC: default boundary, exact law with speed tolerance"


def _pct(x: float) -> str:
    return fmt(x, digits=3)


def _rate_list(rows, controller: str, column: str) -> str:
    r = rows[rows["controller"] == controller]
    return ", ".join(f"{d} {_pct(v)}" for d, v in zip(r["driver"], r[column], strict=True))


@register_section
def control_section(ctx: ReportContext) -> tuple[str, str]:
    """The controller built on the naughty child's maps, judged as the chair would run it."""
    import pandas as pd

    from ..control import (
        ASC,
        AUTHORS_V_MAX_DEPLOYED,
        DEFAULT_FOOT,
        FEET,
        HIT_THRESHOLDS,
        NA,
        RB,
        LimiterParams,
        MapPair,
        PowerBoundary,
        RangeSensor,
        SpeedSensor,
        asc_boundary,
        boundary_variants,
        chair_plant,
        choose_default,
        compare_variants,
        evaluate_on_chair,
        fit_power_boundary,
        grid_convergence,
        plots,
        threshold_sweep,
    )
    from ..solver.params import WheelchairParams
    from ..solver.sweeps import demand_mix_sweep, snap_mechanism

    maps = MapPair.from_solver("naughty")
    b = asc_boundary(maps)  # the library default foot
    areas = b.areas
    counts = areas.counts()
    edge_top_x = areas.obstacle_edge()[-1][1]
    ctx.table("control_safety_areas", pd.DataFrame([{
        "driver": maps.driver, "plateau_s": areas.plateau, "delta_s": areas.delta, **counts,
        "obstacle_edge_x_at_v_top_m": edge_top_x}]))
    ctx.table("control_obstacle_edge", pd.DataFrame(areas.obstacle_edge(),
                                                    columns=["v_mps", "x_min_m"]))
    ctx.table("control_boundary", pd.DataFrame(
        {"s_m": b.table.s, "x_m": b.x_C - b.table.s, "v_bnd_mps": b.table.v}))

    # ---------------------------------------------------------------- boundary variants
    v_top = maps.plant.v_max
    feet = {f: asc_boundary(maps, foot=f) for f in FEET}
    s_grid = [i * 0.005 for i in range(1, int(b.x_C / 0.005))]
    var_rows = []
    for f, bf in feet.items():
        fit = fit_power_boundary(bf)
        on_edge = sum(abs(float(bf.speed(s)) - float(bf.edge_table.speed(s))) < 1e-9
                      for s in s_grid if s < bf.delta_s)
        inside = sum(1 for s in s_grid if s < bf.delta_s)
        var_rows.append({"foot": f, "x_A_m": bf.x_A, "assist_depth_m": bf.delta_s,
                         "share_on_map_edge": on_edge / inside if inside else math.nan,
                         "v_bnd_at_0.1m": float(bf.speed(0.1)),
                         "v_bnd_at_0.3m": float(bf.speed(0.3)), "fit_N": fit.exponent,
                         "fit_x_A_m": fit.x_A, "fit_rmse_mps": fit.rmse})
    variants = pd.DataFrame(var_rows)
    ctx.table("control_boundary_variants", variants)
    fit = fit_power_boundary(b)
    edge_fit = fit_power_boundary(b.edge_table)
    ctx.table("control_boundary_fits", pd.DataFrame([
        {"boundary": f"default (foot = {b.foot})", "x_A_m": fit.x_A, "delta_s_m": fit.delta_s,
         "N": fit.exponent, "rmse_mps": fit.rmse, "max_abs_error_mps": fit.max_abs_error,
         "authors_N2_rmse_mps": fit.authors_rmse},
        {"boundary": "edge + threshold (paper's construction)", "x_A_m": edge_fit.x_A,
         "delta_s_m": edge_fit.delta_s, "N": edge_fit.exponent, "rmse_mps": edge_fit.rmse,
         "max_abs_error_mps": edge_fit.max_abs_error,
         "authors_N2_rmse_mps": edge_fit.authors_rmse}]))

    # ---------------------------------------------------------------- chair-like closed loop
    tol = SpeedSensor().tolerance
    exact = LimiterParams(blend=0.0)
    exact_tol = LimiterParams(blend=0.0, speed_tol=tol)
    authors = PowerBoundary(0.85, 2.0, v_top)
    node = PowerBoundary(0.85, 2.0, AUTHORS_V_MAX_DEPLOYED)
    ramp = LimiterParams(speed_tol=tol)  # the default law with the sensor tolerance, as exported
    candidates = boundary_variants(maps, params=ramp)
    default_label = next(k for k, c in candidates.items() if c.boundary.foot == DEFAULT_FOOT)
    ctrls = {NA_LABEL: NA(), RB_LABEL: RB(params=ramp), **candidates,
             AUTHORS_LABEL: ASC(authors, ramp),
             EXACT_LABEL: ASC(b, exact), EXACT_TOL_LABEL: ASC(b, exact_tol),
             NODE_LABEL: ASC(node, exact), NODE_TOL_LABEL: ASC(node, exact_tol)}
    key = ("loop", ctx.seed, N_EPISODES)
    if key not in _MEMO:
        _MEMO[key] = (*compare_variants(ctrls, n_episodes=N_EPISODES, seed=ctx.seed),
                      evaluate_on_chair({NA_LABEL: NA(), default_label: candidates[default_label],
                                         NODE_LABEL: ASC(node, exact)},
                                        n_episodes=N_EPISODES, seed=ctx.seed, mdp_step=True))
    rows, summary, mdp = (f.copy() for f in _MEMO[key])
    loop = pd.concat([rows, mdp], ignore_index=True)
    ctx.table("control_closed_loop", loop)
    ctx.table("control_variant_summary", summary)
    pick = choose_default(summary, [*candidates, AUTHORS_LABEL])
    hit_cols = [f"hit_rate_{t:g}" for t in HIT_THRESHOLDS]
    short = loop[["driver", "controller", "setting", *hit_cols, "impact_median_mps",
                  "impact_p90_mps", "impact_max_mps", "mean_time_to_stop_s",
                  "mean_reduced_distance_m", "mean_reduced_share"]]
    setting = rows["setting"].iloc[0]

    # ---------------------------------------------------------------- tau / driver sweep
    all_maps = {d: MapPair.from_solver(d) for d in ("expert", "naughty", "blind")}
    key = ("sweep", ctx.seed, N_SWEEP, SWEEP_TAUS)
    if key not in _MEMO:
        _MEMO[key] = threshold_sweep(all_maps, SWEEP_TAUS, n_episodes=N_SWEEP, seed=ctx.seed,
                                     own_driver_only=True)
    sweep = _MEMO[key].copy()
    ctx.table("control_threshold_sweep", sweep)
    sweep_bnd = {f"tau = {t:g} s": asc_boundary(maps, threshold=t) for t in SWEEP_TAUS}

    # ---------------------------------------------------------------- grid convergence
    conv = grid_convergence("naughty", REFINES)
    ctx.table("control_grid_convergence", conv)

    # ---------------------------------------------------------------- drivers' ordering
    mix = demand_mix_sweep()
    ctx.table("control_driver_ordering", mix)
    snap = snap_mechanism()

    figs = [
        plots.plot_safety_areas(areas, ctx.figure("control_safety_areas.png")),
        plots.plot_threshold_plane(b, ctx.figure("control_threshold_plane.png")),
        plots.plot_boundary_variants(
            {**{f"foot: {f}": bf for f, bf in feet.items()},
             "authors N=2, 0.85 m": authors, "RB linear": RB().boundary},
            ctx.figure("control_boundary_variants.png")),
        plots.plot_threshold_sweep(sweep, sweep_bnd, ctx.figure("control_threshold_sweep.png")),
        plots.plot_boundary_fits(b, fit, ctx.figure("control_boundary_fits.png"),
                                 edge_fit=edge_fit),
        plots.plot_joystick_scaling(ctx.figure("control_joystick_scaling.png")),
    ]
    rel = [os.path.relpath(p, ctx.out) for p in figs]

    # ---------------------------------------------------------------- computed sentences
    text = []
    counts_txt = ", ".join(f"{k} {v}" for k, v in counts.items())
    text.append(
        f"Safety areas from the naughty child's two maps: D = J_penalty - J_no-penalty sits on "
        f"a plateau of {fmt(areas.plateau)} s; a state is unsafe where D exceeds it by more "
        f"than delta = {fmt(areas.delta)} s. States: {counts_txt}. The obstacle area's edge at "
        f"the top speed row is at x = {fmt(edge_top_x)} m.")
    vt = variants.set_index("foot")
    lin = vt.loc["linear"]
    text.append(
        f"Boundary variants (table control_boundary_variants), all from the naughty maps at "
        f"tau = {fmt(b.threshold)} s (A by the level set at x = {fmt(b.x_A)} m; tau places A "
        f"for {fmt(b.threshold_range[0])} <= tau <= {fmt(b.threshold_range[1])} s): "
        + "; ".join(f"{f}: assistance over {fmt(r['assist_depth_m'])} m, "
                    f"{_pct(r['share_on_map_edge'])} of it on the map edge"
                    for f, r in vt.iterrows()) + ".")
    if lin["assist_depth_m"] > vt.loc["none", "assist_depth_m"] + 1e-9:
        text.append(
            f"The linear cap kappa_c s (kappa_c = {fmt(feet['linear'].cap_slope)} 1/s) lies "
            f"below the map boundary on {_pct(1 - lin['share_on_map_edge'])} of its depth and "
            f"starts assistance {fmt(lin['assist_depth_m'])} m before C instead of "
            f"{fmt(vt.loc['none', 'assist_depth_m'])} m: with it, tau does not decide where "
            f"assistance starts.")
    q = vt.loc["quadratic"]
    text.append(
        f"The quadratic foot is v_top (s / delta_s)^2 through the threshold's A, capped by the "
        f"map edge: it follows the map edge on {_pct(q['share_on_map_edge'])} of its depth "
        f"and its least-squares closed form has N = {fmt(q['fit_N'])}, x_A = "
        f"{fmt(q['fit_x_A_m'])} m; the maps shape it through A (tau on J_nopen) and the edge.")
    text.append(
        f"Closed loop as on the chair ({setting}; the driver model draws v_d every "
        f"0.5 s; {N_EPISODES} seeded episodes per driver x controller; hit = touching the "
        f"obstacle faster than the threshold; RB and the ramped ASCs use the default law, a "
        f"0.05 m/s ramp, with the speed sensor's tolerance {fmt(tol)} m/s, as "
        f"`assistme-study controller` exports them; the MDP-step perfect-sensing case is kept "
        f"as separate rows). Hit rate at 0.05 m/s, NA: "
        f"{_rate_list(rows, NA_LABEL, 'hit_rate_0.05')}"
        f"; RB: {_rate_list(rows, RB_LABEL, 'hit_rate_0.05')}; default ASC: "
        f"{_rate_list(rows, default_label, 'hit_rate_0.05')}.")
    srt = summary.set_index("controller")
    cand = srt.loc[[*candidates, AUTHORS_LABEL]]
    text.append(
        "Default by the rule safety first (mean over the thresholds "
        + ", ".join(f"{t:g}" for t in HIT_THRESHOLDS)
        + " m/s of the worst driver's hit rate, the risk score, lower is safer; within two "
        "standard errors of the best), then "
        "the usability cost (mean distance driven with a reduced demand). Compared: "
        + "; ".join(f"{k} (risk {_pct(r['safety'])}, cost {fmt(r['usability_cost_m'])} m)"
                    for k, r in cand.iterrows())
        + f". As safe as the best: {', '.join(pick['as_safe'])}. Winner: {pick['winner']}.")
    if pick["winner"] == default_label:
        text.append(f"The library's default boundary (foot = {DEFAULT_FOOT}) is this winner.")
    else:
        text.append(
            f"The library's default boundary (foot = {DEFAULT_FOOT}) is NOT the winner on "
            f"this run; the default should be revisited.")
    ex, ext = srt.loc[EXACT_LABEL], srt.loc[EXACT_TOL_LABEL]
    nd, ndt = srt.loc[NODE_LABEL], srt.loc[NODE_TOL_LABEL]
    verb = "lowers" if ext["safety"] < ex["safety"] else "does not lower"  # risk: lower=safer
    text.append(
        f"Exact switching law with measured (noisy, quantised) speed: a speed tolerance of "
        f"{fmt(tol)} m/s (half an encoder count step plus two noise sd) {verb} the risk score "
        f"of the default boundary from {_pct(ex['safety'])} to {_pct(ext['safety'])}, and of "
        f"the authors' node as deployed from {_pct(nd['safety'])} to {_pct(ndt['safety'])} "
        f"(worst-driver hit rate at 0.05 m/s: {_pct(nd['worst_hit_rate_0.05'])} -> "
        f"{_pct(ndt['worst_hit_rate_0.05'])}).")
    text.append(
        f"The authors' node as deployed (v_max {AUTHORS_V_MAX_DEPLOYED} m/s, delta_x 0.85 m, "
        f"N = 2, exact law, control rate) hits at 0.02 / 0.05 / 0.10 m/s with worst-driver "
        f"rates {_pct(nd['worst_hit_rate_0.02'])} / {_pct(nd['worst_hit_rate_0.05'])} / "
        f"{_pct(nd['worst_hit_rate_0.1'])}.")
    # blind zone: inside 0.040 m the node holds the last valid reading, so the limit stays at
    # v_bnd(r_min) there; a limiter whose v_bnd(r_min) exceeds the rest tolerance keeps pushing
    r_min = RangeSensor().r_min
    lim = {RB_LABEL: RB().boundary, default_label: b, AUTHORS_LABEL: authors}
    pushing = [(k, float(bb.speed(r_min))) for k, bb in lim.items()
               if float(bb.speed(r_min)) > STOP_TOL]
    resting = [(k, float(bb.speed(r_min))) for k, bb in lim.items()
               if float(bb.speed(r_min)) <= STOP_TOL]
    if pushing:
        text.append(
            f"Sensor blind zone: readings below {fmt(r_min)} m are invalid and the last valid "
            f"one is held, so at the wall the limit stays at v_bnd({fmt(r_min)} m): "
            + ", ".join(f"{k} {fmt(v)} m/s (stop rate {_rate_list(rows, k, 'stop_rate')})"
                        for k, v in pushing)
            + f", above the {fmt(STOP_TOL)} m/s rest tolerance: a chair there keeps pushing "
            f"against the obstacle until the driver lets go; "
            + ", ".join(f"{k} {fmt(v)} m/s" for k, v in resting) + " rest.")
    p_model, p_ctl = WheelchairParams(), chair_plant()
    k_steps = round(p_model.dt / p_ctl.dt)
    if not math.isclose(p_ctl.sigma1 ** k_steps, p_model.sigma1, rel_tol=1e-3):
        text.append(
            f"The re-derived speed loop is not the model's loop sampled more often: "
            f"sigma1({fmt(p_ctl.dt)} s)^{k_steps} = {fmt(p_ctl.sigma1 ** k_steps)} against "
            f"sigma1({fmt(p_model.dt)} s) = {fmt(p_model.sigma1)} (the derivation is not an "
            f"exact discretisation), so the chair rows differ from the MDP-step rows by the "
            f"vehicle's response as well as by sensing and timing.")
    # sweep sentences
    own = sweep[sweep["maps_driver"] == sweep["driver"]]
    placed = own[own["tau_places_A"]]
    for mdrv, g in placed.groupby("maps_driver", sort=False):
        safe = g[g["hit_rate_0.05"] == 0]
        if len(g) >= 2:
            lo, hi = g.iloc[0], g.iloc[-1]
            text.append(
                f"{mdrv}'s maps, own driver: from tau = {fmt(lo['tau_s'])} to "
                f"{fmt(hi['tau_s'])} s A moves from x = {fmt(lo['x_A_m'])} to "
                f"{fmt(hi['x_A_m'])} m and the reduced-demand distance from "
                f"{fmt(lo['mean_reduced_distance_m'])} to {fmt(hi['mean_reduced_distance_m'])} "
                f"m; no hit at 0.05 m/s for tau in {{"
                + ", ".join(fmt(t) for t in safe["tau_s"]) + "} s.")
    c1 = conv.set_index("refine")
    text.append(
        f"Grid convergence (naughty, tau = {fmt(b.threshold)} s): the feasibility edge leaves "
        f"v_top at x_F = " + ", ".join(f"{fmt(r['x_F_m'])}" for _, r in c1.iterrows())
        + f" m for r = {', '.join(str(r) for r in c1.index)} (spread "
        f"{fmt(c1['x_F_m'].max() - c1['x_F_m'].min())} m), while mean J_nopen goes "
        + ", ".join(f"{fmt(v)}" for v in c1["mean_J_nopen_s"]) + " s and A moves "
        + ", ".join(f"{fmt(v)}" for v in c1["x_A_m"]) + " m. The default builds the ASC "
        "from the paper's grid (r = 1), where tau was chosen; a tau means a different A on "
        "each grid because J is not grid-converged (--refine builds from refined maps).")
    proper = mix[mix["proper"]]
    improper = mix[~mix["proper"]]
    text.append(
        f"Drivers' ordering: with nearest-grid snapping the smallest speed step "
        f"{fmt(snap['dv'])} m/s maps to itself under a zero request "
        f"(sigma1 = {fmt(snap['sigma1'])} > 1/2: {fmt(snap['dv_is_fixed_point_at_zero_request'])}"
        f"); the smallest request a forward driver allows is "
        + ", ".join(f"{fmt(r)} m/s with its {w:g} draw"
                    for w, r in snap["smallest_request"].items())
        + ". Mean J of the two-point driver P(v_d = 0.30) = p, P(0.15) = 1 - p: "
        + ", ".join(f"p = {fmt(r['p_high'])}: {fmt(r['mean_J_s'])} s"
                    for _, r in proper.iterrows())
        + (("; no proper policy for p = " + ", ".join(fmt(p) for p in improper["p_high"]))
           if len(improper) else "") + ".")
    if proper["mean_J_s"].is_monotonic_increasing and len(proper) > 1:
        text.append(
            "Mean J rises with the share of 0.30 m/s draws: on this grid a driver that "
            "pushes harder is slower to stop because it stops only on its 0.15 draws, which "
            "orders the drivers by that share"
            + ("; the paper's ordering of the drivers (naughty child fastest) cannot be "
               "reproduced from its published definitions." if "paper" in ctx.compare
               else "."))

    md = ["## Assist-as-needed controller (ASC)", "", *[f"- {t}" for t in text], "",
          *[f"![{os.path.basename(r)}]({r})" for r in rel], "",
          "### Safety areas", "", markdown_table(ctx.tables["control_safety_areas"]), "",
          "### Boundary variants", "", markdown_table(variants), "",
          "### Closed loop as on the chair (and MDP-step rows)", "", markdown_table(short), "",
          "### Variant summary (the default rule's inputs)", "", markdown_table(summary), "",
          "### Threshold / driver sweep (own driver)", "",
          markdown_table(own[["maps_driver", "tau_s", "tau_places_A", "x_A_m", "delta_s_m",
                              *hit_cols, "mean_time_to_stop_s", "mean_reduced_distance_m",
                              "mean_reduced_share"]]), "",
          "### Grid convergence of the boundary", "", markdown_table(conv), "",
          "### Drivers' ordering: two-point driver sweep", "", markdown_table(mix), ""]
    htm = ["<h2>Assist-as-needed controller (ASC)</h2><ul>",
           *[f"<li>{html.escape(t)}</li>" for t in text], "</ul>",
           *[f'<img src="{html.escape(r)}" width="420">' for r in rel],
           "<h3>Safety areas</h3>", html_table(ctx.tables["control_safety_areas"]),
           "<h3>Boundary variants</h3>", html_table(variants),
           "<h3>Closed loop</h3>", html_table(short),
           "<h3>Variant summary</h3>", html_table(summary),
           "<h3>Threshold / driver sweep</h3>", html_table(own),
           "<h3>Grid convergence</h3>", html_table(conv),
           "<h3>Drivers' ordering</h3>", html_table(mix)]
    return "\n".join(md), "\n".join(htm)
