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
from dataclasses import dataclass

from .build import ReportContext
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
#: Grid refinements of the convergence table (x_A against r).
REFINES = (1, 2, 4, 8, 16)
#: Episodes per constant demand of the worst-case drivers (each with its own sensor noise).
N_WORST = 20
#: Compute the certificates' margins (a few dozen reachability runs per certified controller).
MARGINS = True
#: The drive profiles whose controllers are certified and run with the worst-case drivers.
PROFILES_SHOWN = ("paper", "deployed")
#: Thresholds of the x_A-against-tau table (s).
X_A_TAUS = (3.0, 4.0, 5.0, 6.0, 7.0, 7.05, 8.0, 9.0, 10.0)

#: In-process memo of the seeded closed-loop runs (pure functions of the keys: a second build
#: in the same process, e.g. the report's determinism check, reuses them).
_MEMO: dict = {}

NA_LABEL = "NA (no assistance)"
TOOLKIT_LABEL = "ASC: toolkit default (certified, converged maps)"
PAPER_LABEL = "ASC: paper variant (quadratic, tau 7, paper grid)"
TOOLKIT_DEP_LABEL = "ASC: toolkit default for the deployed profile (certified)"
NODE_CERT_LABEL = "ASC: authors' node made admissible (certified, deployed profile)"
RB_LABEL = "RB (linear, ours)"
AUTHORS_LABEL = "ASC: authors' N=2, 0.85 m (v_max 0.536)"
NODE_LABEL = "ASC: authors' node as deployed (v_max 0.715, exact law)"
NODE_TOL_LABEL = "ASC: authors' node as deployed, exact law with speed tolerance"
EXACT_LABEL = "ASC: paper variant, exact law"
EXACT_TOL_LABEL = "ASC: paper variant, exact law with speed tolerance"


def _pct(x: float) -> str:
    return fmt(x, digits=3)


def _rate_list(rows, controller: str, column: str) -> str:
    r = rows[rows["controller"] == controller]
    return ", ".join(f"{d} {_pct(v)}" for d, v in zip(r["driver"], r[column], strict=True))


def certificate_sentences(certs: dict, cert_tab, worst) -> list[str]:
    """The safety sentences, each computed from the certificates (``certs``: (profile, label)
    -> Certificate; ``cert_tab``: their table with the worst-case drivers' largest contact
    speed per controller; ``worst``: the worst-case drivers' rows). A controller is called
    certified only when its certificate is within the limit, and every sentence says which
    demands and sensor errors it covers."""
    text = []
    if not certs:
        return text
    b0 = next(iter(certs.values()))
    bounds = b0.bounds
    text.append(
        f"Certificates (table control_certificates) cover {b0.covers}, every speed-sensor error "
        f"up to {fmt(bounds.speed_error)} m/s, every range error up to "
        f"{fmt(bounds.range_error)} m with up to {bounds.loss_run} lost readings in a row and "
        f"the {fmt(bounds.r_min)} m blind zone, and commands applied {b0.latency_steps} "
        f"period(s) late at {fmt(b0.rate_hz)} Hz: the worst-case contact speed is an upper "
        f"bound from a reachability computation over the discretised loop, not a sample.")
    for (prof, label), c in certs.items():
        if not c.safe:
            continue
        s = (f"{label}, on the {prof} profile (v_max {fmt(c.profile['v_max'])} m/s), is "
             f"certified: "
             f"over those demands it meets the obstacle no faster than "
             f"{fmt(c.worst_contact)} m/s (limit {fmt(c.contact_limit)} m/s)")
        m = c.margins
        if m and m.get("latency_s") is not None:
            s += (f"; safety is kept up to {fmt(m['latency_s'])} s latency, "
                  f"{fmt(m['speed_error_mps'])} m/s speed error and {m['loss_run']} lost "
                  f"readings in a row (each with the others at the certified values)")
        p = c.price
        if p and math.isfinite(p["time_s"]):
            s += (f"; its price: {fmt(p['extra_time_s'])} s more than no assistance to come "
                  f"from {fmt(p['from_m'])} m to {fmt(p['to_m'])} m of the obstacle at full "
                  f"stick, " + ("reaching the obstacle" if p["rest_gap_m"] <= 1e-9 else
                                f"at rest {fmt(p['rest_gap_m'])} m from it"))
        elif p:
            s += (f"; at full stick it never comes within {fmt(p['to_m'])} m of the obstacle "
                  f"(at rest {fmt(p['rest_gap_m'])} m from it)")
        text.append(s + ".")
    unsafe = cert_tab[~cert_tab["certified"].astype(bool)]
    if len(unsafe):
        text.append(
            "Not certified (their worst case over the same demands exceeds the limit): "
            + "; ".join(f"{r['controller']}, {r['profile']} profile: bound "
                        f"{fmt(r['worst_contact_mps'])} m/s, worst-case drivers reach "
                        f"{fmt(r['sampled_worst_mps'])} m/s"
                        for _, r in unsafe.iterrows()) + ".")
    over = cert_tab["sampled_worst_mps"] > cert_tab["worst_contact_mps"] + 1e-12
    rep = worst.loc[worst["driver"].str.startswith("release"), "driver"]
    n_rep = rep.str.extract(r"worst of (\d+)")[0].astype(int).max() if len(rep) else 0
    if not over.any():
        text.append(
            f"Worst-case drivers (table control_worst_case: constant demands in 0.05 m/s steps "
            f"up to the profile's top speed, full stick, and releasing and re-pressing at "
            f"{n_rep} moments and durations; sensors that keep to the certified bounds): no run "
            f"exceeds its controller's certified bound.")
    else:
        text.append("A worst-case driver EXCEEDS the certified bound for: "
                    + ", ".join(cert_tab.loc[over, "controller"])
                    + " (a defect of the certificate).")
    return text


def _certified_controllers() -> dict:
    """The controllers whose certificates the section shows, by profile then label: the
    toolkit default, the paper variant, RB, the authors' N=2 node and NA on the paper
    profile; the deployed profile's default and the authors' node (made admissible and as
    deployed)."""
    from ..control import (
        ASC,
        AUTHORS_V_MAX_DEPLOYED,
        NA,
        RB,
        LimiterParams,
        MapPair,
        PowerBoundary,
        SpeedSensor,
        asc_boundary,
        certify_boundary,
        chair_profile,
    )
    from ..control.maps import converged_maps

    tol = SpeedSensor().tolerance
    ramp = LimiterParams(speed_tol=tol)
    paper_maps = MapPair.from_solver("naughty")
    tk = asc_boundary(converged_maps("naughty"))
    paper_b = asc_boundary(paper_maps, variant="paper")
    ctrls = {
        "paper": {TOOLKIT_LABEL: ASC(tk), PAPER_LABEL: ASC(paper_b),
                  RB_LABEL: RB(params=ramp),
                  AUTHORS_LABEL: ASC(PowerBoundary(0.85, 2.0, paper_maps.plant.v_max), ramp),
                  NA_LABEL: NA()}}
    if "deployed" in PROFILES_SHOWN:
        dep = chair_profile("deployed")
        tk_dep = asc_boundary(converged_maps("naughty", params=dep.params), profile=dep)
        node = PowerBoundary(0.85, 2.0, AUTHORS_V_MAX_DEPLOYED)
        ctrls["deployed"] = {TOOLKIT_DEP_LABEL: ASC(tk_dep),
                             NODE_CERT_LABEL: ASC(certify_boundary(node, profile=dep)),
                             NODE_LABEL: ASC(node, LimiterParams(blend=0.0)), NA_LABEL: NA()}
    return ctrls


def _certificates(ctrls: dict) -> dict:
    """Each controller's certificate, (profile, label) -> Certificate, with margins and
    price only for a safe one (memoised)."""
    from ..control import certify

    key = ("certificates", MARGINS, PROFILES_SHOWN)
    if key not in _MEMO:
        certs = {}
        for prof, group in ctrls.items():
            for label, c in group.items():
                first = certify(c, profile=prof, margins=False, price=False, name=label)
                if first.safe:  # margins and price only mean something for a safe one
                    first = certify(c, profile=prof, margins=MARGINS, price=True, name=label)
                certs[(prof, label)] = first
        _MEMO[key] = certs
    return _MEMO[key]


def _worst_case_runs(ctx: ReportContext, ctrls: dict, bounds):
    """The worst-case drivers' rows on every profile, with sensors that keep to the
    certified ``bounds`` (memoised; a copy)."""
    import pandas as pd

    from ..control import RangeSensor, SpeedSensor, evaluate_on_chair

    ss = SpeedSensor(truncate=True)
    rs = RangeSensor(truncate=True, max_loss_run=bounds.loss_run)
    key = ("worst", ctx.seed, N_WORST, PROFILES_SHOWN)
    if key not in _MEMO:
        _MEMO[key] = pd.concat([
            evaluate_on_chair(group, drivers=("sweep", "full-stick", "re-press"), profile=prof,
                              n_episodes=N_WORST, speed_sensor=ss, range_sensor=rs,
                              seed=ctx.seed).assign(profile=prof)
            for prof, group in ctrls.items()], ignore_index=True)
    return _MEMO[key].copy()


def _certificate_table(certs: dict, worst):
    """One row per certificate: its bound and limit, the worst-case drivers' largest contact
    speed, its margins and its price."""
    import pandas as pd

    cert_rows = []
    for (prof, label), c in certs.items():
        sim = worst[(worst["profile"] == prof) & (worst["controller"] == label)]
        m, p = c.margins, c.price
        cert_rows.append({
            "profile": prof, "controller": label, "worst_contact_mps": c.worst_contact,
            "contact_limit_mps": c.contact_limit, "certified": c.safe,
            "sampled_worst_mps": float(sim["impact_max_mps"].max()),
            "margin_latency_s": m.get("latency_s"),
            "margin_speed_error_mps": m.get("speed_error_mps"),
            "margin_loss_run": m.get("loss_run"),
            "price_extra_s": p.get("extra_time_s"), "rest_gap_m": p.get("rest_gap_m")})
    return pd.DataFrame(cert_rows)


def _paper_failure_sentences(worst, paper_b) -> list[str]:
    """The paper variant's failure modes on the worst-case drivers, and their cause when its
    quadratic foot is steeper at A than the chair can brake."""
    from ..control import chair_plant

    text = []
    pv = worst[(worst["profile"] == "paper") & (worst["controller"] == PAPER_LABEL)]
    const = pv[pv["driver"].str.startswith("constant")].copy()
    const["v_d"] = [float(d.split()[1]) for d in const["driver"]]
    hits = const[const["hit_rate_0.05"] > 0.5]
    if len(hits):
        full = pv[pv["driver"].str.startswith("full stick")].iloc[0]
        rep = pv[pv["driver"].str.startswith("release")].iloc[0]
        text.append(
            f"The paper variant's failure modes: a constant demand of {fmt(hits['v_d'].min())} "
            f"m/s or more meets the obstacle faster than 0.05 m/s in most runs (the sampled "
            f"drivers demand at most {fmt(_max_demand())} m/s); full stick reaches "
            f"{fmt(full['impact_max_mps'])} m/s and releasing and re-pressing at the worst "
            f"moment {fmt(rep['impact_max_mps'])} m/s.")
    p10 = chair_plant()
    slope_a = 2 * paper_b.v_top / paper_b.delta_s
    brake = (1 - p10.sigma1) / p10.dt
    if slope_a > brake:
        text.append(
            f"Cause: its quadratic foot is steeper at A ({fmt(slope_a)} 1/s) than the chair can "
            f"brake at {fmt(1 / p10.dt)} Hz ((1 - sigma1)/dt = {fmt(brake)} 1/s) and its law "
            f"commands v_bnd(s) as if the speed were at its request (steady state), so the "
            f"chair lags its boundary; the certified law uses the speed loop itself.")
    return text


def _certified_part(ctx: ReportContext):
    """The certified default and its certificate, the comparison controllers' certificates,
    the worst-case drivers on both profiles and the paper variant's failure modes.

    Returns (sentences, {table name: frame}, controllers by label)."""
    ctrls = _certified_controllers()
    certs = _certificates(ctrls)
    worst = _worst_case_runs(ctx, ctrls, next(iter(certs.values())).bounds)
    cert_tab = _certificate_table(certs, worst)
    text = certificate_sentences(certs, cert_tab, worst)
    text += _paper_failure_sentences(worst, ctrls["paper"][PAPER_LABEL].boundary)
    return text, {"control_certificates": cert_tab, "control_worst_case": worst}, ctrls


def _max_demand() -> float:
    from ..solver.drivers import driver_model

    return float(max(max(driver_model(d).values) for d in ("expert", "naughty", "blind")))


@dataclass(frozen=True)
class _Areas:
    """The naughty child's maps, the paper variant's boundary on them and its safety areas."""

    maps: object
    b: object
    areas: object
    counts: dict
    edge_top_x: float


def _safety_areas(ctx: ReportContext) -> _Areas:
    """The paper variant on the naughty maps and its safety areas (tables
    control_safety_areas, control_obstacle_edge, control_boundary)."""
    import pandas as pd

    from ..control import MapPair, asc_boundary

    maps = MapPair.from_solver("naughty")
    b = asc_boundary(maps, variant="paper")  # the paper variant (its construction's analysis)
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
    return _Areas(maps, b, areas, counts, edge_top_x)


@dataclass(frozen=True)
class _Variants:
    """The boundary of each foot, their table, and the paper variant's power fits."""

    feet: dict
    table: object
    fit: object
    edge_fit: object


def _boundary_variants(ctx: ReportContext, a: _Areas) -> _Variants:
    """Each foot's boundary on the naughty maps (depth, share on the map edge, power fit) and
    the power fits of the paper variant and of its edge (tables control_boundary_variants,
    control_boundary_fits)."""
    import pandas as pd

    from ..control import FEET, asc_boundary, fit_power_boundary

    maps, b = a.maps, a.b
    feet = {f: asc_boundary(maps, foot=f, variant="paper") for f in FEET}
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
        {"boundary": f"paper variant (foot = {b.foot})", "x_A_m": fit.x_A,
         "delta_s_m": fit.delta_s,
         "N": fit.exponent, "rmse_mps": fit.rmse, "max_abs_error_mps": fit.max_abs_error,
         "authors_N2_rmse_mps": fit.authors_rmse},
        {"boundary": "edge + threshold (paper's construction)", "x_A_m": edge_fit.x_A,
         "delta_s_m": edge_fit.delta_s, "N": edge_fit.exponent, "rmse_mps": edge_fit.rmse,
         "max_abs_error_mps": edge_fit.max_abs_error,
         "authors_N2_rmse_mps": edge_fit.authors_rmse}]))
    return _Variants(feet, variants, fit, edge_fit)


@dataclass(frozen=True)
class _Loop:
    """The sampled drivers' closed loop: its rows, the variants' summary and the feet rule's
    pick, with what the sentences and figures need of its set-up."""

    rows: object
    summary: object
    loop: object
    short: object
    pick: dict
    candidates: dict
    default_label: str
    hit_cols: list
    setting: str
    authors: object
    tol: float


def _closed_loop(ctx: ReportContext, a: _Areas, cert_ctrls: dict) -> _Loop:
    """The sampled stochastic drivers against every controller as on the chair, plus the
    MDP-step rows, and the feet rule's pick (memoised; tables control_closed_loop,
    control_variant_summary)."""
    import pandas as pd

    from ..control import (
        ASC,
        AUTHORS_V_MAX_DEPLOYED,
        DEFAULT_FOOT,
        HIT_THRESHOLDS,
        NA,
        RB,
        LimiterParams,
        PowerBoundary,
        SpeedSensor,
        boundary_variants,
        choose_default,
        compare_variants,
        evaluate_on_chair,
    )

    maps, b = a.maps, a.b
    v_top = maps.plant.v_max
    tol = SpeedSensor().tolerance
    exact = LimiterParams(blend=0.0)
    exact_tol = LimiterParams(blend=0.0, speed_tol=tol)
    authors = PowerBoundary(0.85, 2.0, v_top)
    node = PowerBoundary(0.85, 2.0, AUTHORS_V_MAX_DEPLOYED)
    ramp = LimiterParams(speed_tol=tol)  # the default law with the sensor tolerance, as exported
    candidates = boundary_variants(maps, params=ramp)
    default_label = next(k for k, c in candidates.items() if c.boundary.foot == DEFAULT_FOOT)
    ctrls = {NA_LABEL: NA(), TOOLKIT_LABEL: cert_ctrls["paper"][TOOLKIT_LABEL],
             RB_LABEL: RB(params=ramp), **candidates,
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
    return _Loop(rows, summary, loop, short, pick, candidates, default_label, hit_cols,
                 setting, authors, tol)


def _threshold_sweep(ctx: ReportContext, maps) -> tuple:
    """The tau / driver sweep on every driver's maps, own driver only (memoised; table
    control_threshold_sweep), and the paper variant's boundary at each swept tau."""
    from ..control import MapPair, asc_boundary, threshold_sweep

    all_maps = {d: MapPair.from_solver(d) for d in ("expert", "naughty", "blind")}
    key = ("sweep", ctx.seed, N_SWEEP, SWEEP_TAUS)
    if key not in _MEMO:
        _MEMO[key] = threshold_sweep(all_maps, SWEEP_TAUS, n_episodes=N_SWEEP, seed=ctx.seed,
                                     own_driver_only=True)
    sweep = _MEMO[key].copy()
    ctx.table("control_threshold_sweep", sweep)
    sweep_bnd = {f"tau = {t:g} s": asc_boundary(maps, threshold=t, variant="paper")
                 for t in SWEEP_TAUS}
    return sweep, sweep_bnd


def _grid_convergence(ctx: ReportContext) -> tuple:
    """x_A of both variants against the grid refinement r, and against tau on the coarsest
    and the finest grid (tables control_grid_convergence, control_x_A_against_tau)."""
    import pandas as pd

    from ..control import grid_convergence, x_A_against_tau
    from ..control.maps import converged_maps

    by_r = {int(r): converged_maps("naughty", refine=int(r)) for r in REFINES}
    conv = pd.concat([grid_convergence("naughty", REFINES, maps_by_refine=by_r),
                      grid_convergence("naughty", REFINES, maps_by_refine=by_r,
                                       variant="toolkit", threshold=None)],
                     ignore_index=True)
    ctx.table("control_grid_convergence", conv)
    x_tau = pd.concat([x_A_against_tau(by_r[r], X_A_TAUS).assign(refine=r)
                       for r in (min(REFINES), max(REFINES))], ignore_index=True)
    ctx.table("control_x_A_against_tau", x_tau)
    return conv, x_tau


def _figures(ctx: ReportContext, a: _Areas, v: _Variants, lp: _Loop, sweep,
             sweep_bnd: dict) -> list[str]:
    """The section's figures, as paths relative to the report folder."""
    from ..control import RB, plots

    b = a.b
    figs = [
        plots.plot_safety_areas(a.areas, ctx.figure("control_safety_areas.png")),
        plots.plot_threshold_plane(b, ctx.figure("control_threshold_plane.png")),
        plots.plot_boundary_variants(
            {**{f"foot: {f}": bf for f, bf in v.feet.items()},
             "authors N=2, 0.85 m": lp.authors, "RB linear": RB().boundary},
            ctx.figure("control_boundary_variants.png")),
        plots.plot_threshold_sweep(sweep, sweep_bnd, ctx.figure("control_threshold_sweep.png")),
        plots.plot_boundary_fits(b, v.fit, ctx.figure("control_boundary_fits.png"),
                                 edge_fit=v.edge_fit),
        plots.plot_joystick_scaling(ctx.figure("control_joystick_scaling.png")),
    ]
    return [os.path.relpath(p, ctx.out) for p in figs]


def _areas_sentence(a: _Areas) -> str:
    """The safety areas' plateau, delta, state counts and the obstacle edge at top speed."""
    areas = a.areas
    counts_txt = ", ".join(f"{k} {v}" for k, v in a.counts.items())
    return (
        f"Safety areas from the naughty child's two maps: D = J_penalty - J_no-penalty sits on "
        f"a plateau of {fmt(areas.plateau)} s; a state is unsafe where D exceeds it by more "
        f"than delta = {fmt(areas.delta)} s. States: {counts_txt}. The obstacle area's edge at "
        f"the top speed row is at x = {fmt(a.edge_top_x)} m.")


#: When ASC2D keeps the 1-D certificate (the conditions of its construction).
_ASC2D_CONDITIONS = (
    "ASC2D (the 2-D chair) keeps the 1-D certificate for a frontal obstacle when: it lies "
    "in a sensor's cone within its valid range from before the assist region on (sensed), "
    "and is the object that sensor's echo comes from, with the reading's errors within the "
    "certified bounds; the chair drives straight at it (omega = 0 over the approach, so the "
    "distance it travels is the 1-D travel); and the footprint's front edge is where it "
    "meets it. The certified ASC (the toolkit controller set's) is given the corridor "
    "distance: how far the footprint can drive along its heading, and along the headings "
    "its yaw turns through before it can stop, before it can touch any place the echoes can "
    "come from, which is never more than the front edge's true distance; its turn is "
    "limited only where the turned footprint would lack room to stop before an echo, never "
    "below a creep at which the front corners move at the contact limit. The paper's "
    "parabolic distance to go (RB, the paper variant) holds the first condition for a face "
    "perpendicular to the heading across the front edge, because the axis sensor's point "
    "lies on the heading. Contacts outside these conditions (lateral, outside every sensor "
    "cone, at a corner) are classified in the simulated studies' contacts.csv.")


def _variant_sentences(a: _Areas, v: _Variants) -> list[str]:
    """Each foot's assistance depth and share on the map edge; what the linear cap and the
    quadratic foot do."""
    b, feet = a.b, v.feet
    text = []
    vt = v.table.set_index("foot")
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
    return text


def _closed_loop_sentences(lp: _Loop, max_demand: float) -> list[str]:
    """The sampled drivers' hit rates, the feet rule's comparison and winner, the speed
    tolerance's effect on the exact law and the authors' node as deployed."""
    from ..control import AUTHORS_V_MAX_DEPLOYED, DEFAULT_FOOT, HIT_THRESHOLDS

    rows, tol, pick, default_label = lp.rows, lp.tol, lp.pick, lp.default_label
    text = []
    text.append(
        f"Sampled stochastic drivers, closed loop as on the chair ({lp.setting}; the driver "
        f"model draws v_d every 0.5 s; {N_EPISODES} seeded episodes per driver x controller; "
        f"hit = touching the obstacle faster than the threshold; RB and the ramped ASCs of the "
        f"paper's construction use its law, a 0.05 m/s ramp, with the speed sensor's tolerance "
        f"{fmt(tol)} m/s; the MDP-step perfect-sensing case is kept as separate rows). These "
        f"drivers demand at most {fmt(max_demand)} m/s, so their hit rates say nothing about "
        f"faster demands; the safety statements are the certificates'. Hit rate at 0.05 m/s, "
        f"NA: {_rate_list(rows, NA_LABEL, 'hit_rate_0.05')}"
        f"; RB: {_rate_list(rows, RB_LABEL, 'hit_rate_0.05')}; paper variant: "
        f"{_rate_list(rows, default_label, 'hit_rate_0.05')}; toolkit default: "
        f"{_rate_list(rows, TOOLKIT_LABEL, 'hit_rate_0.05')}.")
    srt = lp.summary.set_index("controller")
    cand = srt.loc[[*lp.candidates, AUTHORS_LABEL]]
    text.append(
        "Among the feet of the paper's construction, by the rule safety first on the sampled "
        "drivers (mean over the thresholds "
        + ", ".join(f"{t:g}" for t in HIT_THRESHOLDS)
        + " m/s of the worst driver's hit rate, the risk score, lower is safer; within two "
        "standard errors of the best), then "
        "the usability cost (mean distance driven with a reduced demand). Compared: "
        + "; ".join(f"{k} (risk {_pct(r['safety'])}, cost {fmt(r['usability_cost_m'])} m)"
                    for k, r in cand.iterrows())
        + f". As safe as the best: {', '.join(pick['as_safe'])}. Winner: {pick['winner']}.")
    if pick["winner"] == default_label:
        text.append(f"The paper variant's foot ({DEFAULT_FOOT}) is this winner.")
    else:
        text.append(f"The paper variant's foot ({DEFAULT_FOOT}) is not the winner on this run.")
    ex, ext = srt.loc[EXACT_LABEL], srt.loc[EXACT_TOL_LABEL]
    nd, ndt = srt.loc[NODE_LABEL], srt.loc[NODE_TOL_LABEL]
    verb = "lowers" if ext["safety"] < ex["safety"] else "does not lower"  # risk: lower=safer
    text.append(
        f"Exact switching law with measured (noisy, quantised) speed: a speed tolerance of "
        f"{fmt(tol)} m/s (half an encoder count step plus two noise sd) {verb} the risk score "
        f"of the paper variant from {_pct(ex['safety'])} to {_pct(ext['safety'])}, and of "
        f"the authors' node as deployed from {_pct(nd['safety'])} to {_pct(ndt['safety'])} "
        f"(worst-driver hit rate at 0.05 m/s: {_pct(nd['worst_hit_rate_0.05'])} -> "
        f"{_pct(ndt['worst_hit_rate_0.05'])}).")
    text.append(
        f"The authors' node as deployed (v_max {AUTHORS_V_MAX_DEPLOYED} m/s, delta_x 0.85 m, "
        f"N = 2, exact law, control rate) hits at 0.02 / 0.05 / 0.10 m/s with worst-driver "
        f"rates {_pct(nd['worst_hit_rate_0.02'])} / {_pct(nd['worst_hit_rate_0.05'])} / "
        f"{_pct(nd['worst_hit_rate_0.1'])}.")
    return text


def _blind_zone_sentence(b, lp: _Loop) -> list[str]:
    """Which limiters keep pushing against the obstacle in the sensor's blind zone (their
    v_bnd at r_min above the rest tolerance) and which rest."""
    from ..control import RB, RangeSensor

    rows = lp.rows
    # blind zone: inside 0.040 m the node holds the last valid reading, so the limit stays at
    # v_bnd(r_min) there; a limiter whose v_bnd(r_min) exceeds the rest tolerance keeps pushing
    r_min = RangeSensor().r_min
    lim = {RB_LABEL: RB().boundary, PAPER_LABEL: b, AUTHORS_LABEL: lp.authors}
    pushing = [(k, float(bb.speed(r_min))) for k, bb in lim.items()
               if float(bb.speed(r_min)) > STOP_TOL]
    resting = [(k, float(bb.speed(r_min))) for k, bb in lim.items()
               if float(bb.speed(r_min)) <= STOP_TOL]
    if not pushing:
        return []
    return [
        f"Sensor blind zone: readings below {fmt(r_min)} m are invalid and the last valid "
        f"one is held, so at the wall the limit stays at v_bnd({fmt(r_min)} m): "
        + ", ".join(f"{k} {fmt(v)} m/s (stop rate {_rate_list(rows, k, 'stop_rate')})"
                    for k, v in pushing)
        + f", above the {fmt(STOP_TOL)} m/s rest tolerance: a chair there keeps pushing "
        f"against the obstacle until the driver lets go; "
        + ", ".join(f"{k} {fmt(v)} m/s" for k, v in resting) + " rest."]


def _speed_loop_sentence() -> list[str]:
    """Whether the chair's re-derived speed loop is the model's loop sampled more often."""
    from ..control import chair_plant
    from ..solver.params import WheelchairParams

    p_model, p_ctl = WheelchairParams(), chair_plant()
    k_steps = round(p_model.dt / p_ctl.dt)
    if math.isclose(p_ctl.sigma1 ** k_steps, p_model.sigma1, rel_tol=1e-3):
        return []
    return [
        f"The re-derived speed loop is not the model's loop sampled more often: "
        f"sigma1({fmt(p_ctl.dt)} s)^{k_steps} = {fmt(p_ctl.sigma1 ** k_steps)} against "
        f"sigma1({fmt(p_model.dt)} s) = {fmt(p_model.sigma1)} (the derivation is not an "
        f"exact discretisation), so the chair rows differ from the MDP-step rows by the "
        f"vehicle's response as well as by sensing and timing."]


def _sweep_sentences(own) -> list[str]:
    """For each maps driver whose tau places A: how A and the reduced-demand distance move
    over the sweep, and the taus without a sampled hit (own driver)."""
    text = []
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
                f"m; no sampled hit at 0.05 m/s (own stochastic driver) for tau in {{"
                + ", ".join(fmt(t) for t in safe["tau_s"]) + "} s.")
    return text


def _convergence_sentences(b, conv, x_tau) -> list[str]:
    """How x_F, the paper variant's A and the toolkit's tau move with the grid, and the jump
    of A between tau = 7.00 and 7.05 s on the coarsest grid."""
    from ..control.maps import CONVERGED_REFINE

    text = []
    cp = conv[conv["variant"] == "paper"].set_index("refine")
    ck = conv[conv["variant"] == "toolkit"].set_index("refine")
    r_lo = int(cp.index.min())
    text.append(
        "Grid convergence (naughty): the feasibility edge leaves v_top at x_F = "
        + ", ".join(f"{fmt(r['x_F_m'])}" for _, r in cp.iterrows())
        + f" m for r = {', '.join(str(r) for r in cp.index)} (spread "
        f"{fmt(cp['x_F_m'].max() - cp['x_F_m'].min())} m), while at the paper's tau = "
        f"{fmt(b.threshold)} s A moves " + ", ".join(f"{fmt(v)}" for v in cp["x_A_m"])
        + " m: the paper variant's A is a property of the grid. The toolkit's rule (A where a "
        "chair at top speed must start braking) needs tau = "
        + ", ".join(f"{fmt(v)}" for v in ck["tau_s"]) + " s on these grids (x_A = "
        + ", ".join(f"{fmt(v)}" for v in ck["x_A_m"]) + " m); the default is built from the "
        f"converged maps (r = {CONVERGED_REFINE}, cached).")
    xt = x_tau[x_tau["refine"] == r_lo].set_index("tau_s")
    if 7.0 in xt.index and 7.05 in xt.index:
        jr = abs(xt.loc[7.0, "x_A_row_m"] - xt.loc[7.05, "x_A_row_m"])
        jc = abs(xt.loc[7.0, "x_A_continuous_m"] - xt.loc[7.05, "x_A_continuous_m"])
        text.append(
            f"A against tau (r = {r_lo}, table control_x_A_against_tau): between tau = 7.00 and "
            f"7.05 s the top row's crossing jumps by {fmt(jr)} m (a step of the staircase J "
            f"has on the grid), the continuous A (plateau centres of J, linear between) moves "
            f"by {fmt(jc)} m.")
    return text


def _ordering_sentences(ctx: ReportContext, mix, snap: dict) -> list[str]:
    """The snapping mechanism and the two-point driver's mean J against its share of fast
    draws, and whether that orders the drivers."""
    text = []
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
    return text


def _render(ctx: ReportContext, text: list[str], rel: list[str], cert_tables: dict,
            v: _Variants, lp: _Loop, own, conv, x_tau, mix) -> tuple[str, str]:
    """The section's Markdown and HTML: its sentences, figures and tables."""
    cert_tab = cert_tables["control_certificates"]
    wc = cert_tables["control_worst_case"]
    wc_short = wc[["profile", "driver", "controller", "hit_rate_0.02", "hit_rate_0.05",
                   "impact_max_mps", "median_stop_gap_m", "mean_time_to_stop_s"]]
    variants, short, summary = v.table, lp.short, lp.summary
    md = ["## Assist-as-needed controller (ASC)", "", *[f"- {t}" for t in text], "",
          *[f"![{os.path.basename(r)}]({r})" for r in rel], "",
          "### Certificates (worst case over every demand sequence)", "",
          markdown_table(cert_tab), "",
          "### Worst-case drivers on both profiles", "", markdown_table(wc_short), "",
          "### x_A against the grid (r) and against tau", "", markdown_table(conv), "",
          markdown_table(x_tau), "",
          "### Safety areas", "", markdown_table(ctx.tables["control_safety_areas"]), "",
          "### Boundary variants", "", markdown_table(variants), "",
          "### Closed loop as on the chair (and MDP-step rows)", "", markdown_table(short), "",
          "### Variant summary (the feet rule's inputs)", "", markdown_table(summary), "",
          "### Threshold / driver sweep (own driver)", "",
          markdown_table(own[["maps_driver", "tau_s", "tau_places_A", "x_A_m", "delta_s_m",
                              *lp.hit_cols, "mean_time_to_stop_s", "mean_reduced_distance_m",
                              "mean_reduced_share"]]), "",
          "### Drivers' ordering: two-point driver sweep", "", markdown_table(mix), ""]
    htm = ["<h2>Assist-as-needed controller (ASC)</h2><ul>",
           *[f"<li>{html.escape(t)}</li>" for t in text], "</ul>",
           *[f'<img src="{html.escape(r)}" width="420">' for r in rel],
           "<h3>Certificates</h3>", html_table(cert_tab),
           "<h3>Worst-case drivers</h3>", html_table(wc_short),
           "<h3>x_A against r and tau</h3>", html_table(conv), html_table(x_tau),
           "<h3>Safety areas</h3>", html_table(ctx.tables["control_safety_areas"]),
           "<h3>Boundary variants</h3>", html_table(variants),
           "<h3>Closed loop</h3>", html_table(short),
           "<h3>Variant summary</h3>", html_table(summary),
           "<h3>Threshold / driver sweep</h3>", html_table(own),
           "<h3>Drivers' ordering</h3>", html_table(mix)]
    return "\n".join(md), "\n".join(htm)


def control_section(ctx: ReportContext) -> tuple[str, str]:
    """The controller built on the naughty child's maps, judged as the chair would run it."""
    from ..solver.sweeps import demand_mix_sweep, snap_mechanism

    cert_text, cert_tables, cert_ctrls = _certified_part(ctx)
    for name, frame in cert_tables.items():
        ctx.table(name, frame)
    max_demand = _max_demand()
    a = _safety_areas(ctx)
    v = _boundary_variants(ctx, a)
    lp = _closed_loop(ctx, a, cert_ctrls)
    sweep, sweep_bnd = _threshold_sweep(ctx, a.maps)
    conv, x_tau = _grid_convergence(ctx)
    mix = demand_mix_sweep()  # the drivers' ordering
    ctx.table("control_driver_ordering", mix)
    snap = snap_mechanism()
    rel = _figures(ctx, a, v, lp, sweep, sweep_bnd)
    own = sweep[sweep["maps_driver"] == sweep["driver"]]
    text = [_areas_sentence(a), *cert_text, _ASC2D_CONDITIONS,
            *_variant_sentences(a, v), *_closed_loop_sentences(lp, max_demand),
            *_blind_zone_sentence(a.b, lp), *_speed_loop_sentence(), *_sweep_sentences(own),
            *_convergence_sentences(a.b, conv, x_tau), *_ordering_sentences(ctx, mix, snap)]
    return _render(ctx, text, rel, cert_tables, v, lp, own, conv, x_tau, mix)
