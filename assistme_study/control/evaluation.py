"""Which boundary to deploy: variants, the threshold / driver sweep, the evidence-based default.

Everything here runs :func:`~assistme_study.control.closedloop.evaluate_on_chair` (the loop as
the chair runs it) and turns its rows into the tables the report prints. The rule that picks
the default boundary (:func:`choose_default`) is stated in its docstring and applied to the
table, so the report's sentence about the winner is computed, not written.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import ParameterError
from .boundary import DEFAULT_THRESHOLD, FEET, _row_crossing, asc_boundary
from .closedloop import HIT_THRESHOLDS, evaluate_on_chair
from .controllers import ASC, LimiterParams
from .converged import continuous_x_A
from .maps import MapPair
from .profiles import AUTHORS_V_MAX_DEPLOYED
from .regions import FEASIBLE, safety_areas

__all__ = [
    "AUTHORS_V_MAX_DEPLOYED",
    "boundary_variants",
    "compare_variants",
    "choose_default",
    "threshold_sweep",
    "grid_convergence",
    "x_A_against_tau",
]

_FOOT_LABEL = {
    "none": "edge + threshold (paper's construction)",
    "linear": "map boundary, linear cap everywhere (kappa_c s)",
    "braking": "map boundary, braking-line cap",
    "quadratic": "map boundary, quadratic foot through A",
}


def boundary_variants(maps: MapPair, *, threshold: float = DEFAULT_THRESHOLD,
                      params: LimiterParams | None = None) -> dict[str, ASC]:
    """One ASC per foot of :data:`~assistme_study.control.boundary.FEET` (label -> ASC)."""
    params = LimiterParams() if params is None else params
    return {f"ASC: {_FOOT_LABEL[f]}": ASC(asc_boundary(maps, threshold=threshold, foot=f,
                                                       variant="paper"), params) for f in FEET}


def compare_variants(controllers: Mapping[str, object], **evaluate_kw):
    """:func:`evaluate_on_chair` of ``controllers`` plus the rule's columns per controller.

    Returns
    -------
    (rows, summary) : pandas.DataFrame, pandas.DataFrame
        The per driver x controller rows, and one row per controller: the worst driver's hit
        rate per threshold, their mean (``safety``), its binomial standard error, and the
        mean reduced-demand distance over drivers (``usability_cost_m``).
    """
    import pandas as pd

    rows = evaluate_on_chair(controllers, **evaluate_kw)
    out = []
    for name, g in rows.groupby("controller", sort=False):
        n = int(g["n_episodes"].iloc[0])
        worst = {f"worst_hit_rate_{t:g}": float(g[f"hit_rate_{t:g}"].max())
                 for t in HIT_THRESHOLDS}
        safety = float(np.mean(list(worst.values())))
        out.append({"controller": name, **worst, "safety": safety,
                    "safety_se": math.sqrt(max(safety * (1 - safety), 0.0) / n),
                    "usability_cost_m": float(g["mean_reduced_distance_m"].mean()),
                    "mean_time_to_stop_s": float(g["mean_time_to_stop_s"].mean())})
    return rows, pd.DataFrame(out)


def choose_default(summary, candidates: Sequence[str] | None = None) -> dict:
    """Apply the rule "safety first, then the usability cost" to :func:`compare_variants`.

    Rule: among ``candidates`` (default: every row), keep those whose ``safety`` (mean over
    the hit thresholds of the worst driver's hit rate) is within two standard errors of the
    best (``|safety - best| <= 2 sqrt(se^2 + se_best^2)``, 0 when both are 0); of these the
    smallest ``usability_cost_m`` (mean reduced-demand distance) wins.

    Returns
    -------
    dict
        ``winner``, ``best_safety``, ``as_safe`` (the candidates kept) and ``ranked`` (the kept
        ones by usability cost).
    """
    df = summary if candidates is None else summary[summary["controller"].isin(candidates)]
    if df.empty:
        raise ParameterError("no candidate controllers to choose from")
    best = df.loc[df["safety"].idxmin()]
    margin = 2.0 * np.sqrt(df["safety_se"] ** 2 + best["safety_se"] ** 2)
    keep = df[(df["safety"] - best["safety"]) <= margin]
    ranked = keep.sort_values(["usability_cost_m", "controller"], kind="stable")
    return {"winner": str(ranked["controller"].iloc[0]), "best_safety": float(best["safety"]),
            "as_safe": list(keep["controller"]), "ranked": list(ranked["controller"])}


def threshold_sweep(maps_by_driver: Mapping[str, MapPair], thresholds: Sequence[float] = (
        5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0), *, foot: str | None = None,
        params: LimiterParams | None = None, own_driver_only: bool = False,
        variant: str = "paper", **evaluate_kw):
    """How A, the boundary and the closed-loop metrics move with tau and the maps' driver.

    ``variant`` (default ``"paper"``, the construction the sweep studies) is passed to
    :func:`~assistme_study.control.boundary.asc_boundary`.

    For every driver whose maps build the ASC and every tau: the boundary's ``x_A``, depth
    ``delta_s``, whether tau lies in the range that places A, the boundary speed at 0.1, 0.3
    and 0.5 m to go, and the chair-loop metrics against each simulated driver
    (``own_driver_only``: only against the driver whose maps built the ASC).

    Returns
    -------
    pandas.DataFrame
        One row per (maps driver, tau, simulated driver).
    """
    import pandas as pd

    params = LimiterParams() if params is None else params
    rows = []
    for mdrv, maps in maps_by_driver.items():
        ctrls, info = {}, {}
        for tau in thresholds:
            b = asc_boundary(maps, threshold=tau, foot=foot, variant=variant)
            lo, hi = b.threshold_range
            key = f"{mdrv}|{tau:g}"
            ctrls[key] = ASC(b, params)
            info[key] = {"maps_driver": mdrv, "tau_s": float(tau),
                         "tau_places_A": bool(lo <= tau <= hi), "x_A_m": b.x_A,
                         "delta_s_m": b.delta_s,
                         **{f"v_bnd_at_{s:g}m": float(b.speed(s)) for s in (0.1, 0.3, 0.5)}}
        kw = dict(evaluate_kw)
        if own_driver_only:
            kw["drivers"] = [mdrv]
        res = evaluate_on_chair(ctrls, **kw)
        for _, r in res.iterrows():
            rows.append({**info[r["controller"]], "driver": r["driver"],
                         **{k: r[k] for k in r.index
                            if k.startswith(("hit_rate_0", "impact_", "mean_", "stop_rate"))
                            and not k.endswith("_se")}})
    return pd.DataFrame(rows)


def grid_convergence(driver="naughty", refines: Sequence[int] = (1, 2, 4), *,
                     threshold: float | None = DEFAULT_THRESHOLD, foot: str | None = None,
                     terminal: str = "cell", variant: str = "paper", maps_by_refine=None):
    """The feasibility edge, A and the boundary at refinements ``r`` of the solver grid.

    ``variant="paper"`` (default) at ``threshold`` (default 7 s) shows how the paper's
    construction moves with the grid; ``variant="toolkit"`` with ``threshold=None`` applies the
    default rule on each grid (A where a chair at top speed must start braking), so the rows
    show the threshold that rule needs on each grid. ``maps_by_refine`` may pass solved maps
    (e.g. cached :func:`~assistme_study.control.maps.converged_maps`).

    Returns
    -------
    pandas.DataFrame
        One row per ``r``: grid size, mean J of both maps, ``x_F`` (where the feasibility edge
        leaves v_top), the edge speed at 0.1 / 0.3 m to go, tau, ``x_A``, ``delta_s`` and the
        boundary speed at 0.1, 0.3, 0.5 m to go.
    """
    import pandas as pd

    rows = []
    for r in refines:
        if maps_by_refine is not None and int(r) in maps_by_refine:
            maps = maps_by_refine[int(r)]
        else:
            maps = MapPair.from_solver(driver, refine=int(r), terminal=terminal)
        b = asc_boundary(maps, threshold=threshold, foot=foot, variant=variant)
        ok = np.isfinite(maps.J_nopen)
        rows.append({
            "refine": int(r), "n_x": int(maps.x.size), "n_v": int(maps.v.size),
            "variant": variant,
            "mean_J_nopen_s": float(np.mean(maps.J_nopen[ok])),
            "mean_J_pen_s": float(np.nanmean(maps.J_pen)),
            "tau_s": float(b.threshold),
            "x_F_m": b.x_F, "x_A_m": b.x_A, "delta_s_m": b.delta_s,
            "tau_range_lo_s": b.threshold_range[0], "tau_range_hi_s": b.threshold_range[1],
            **{f"edge_at_{s:g}m": float(b.edge_table.speed(s)) for s in (0.1, 0.3)},
            **{f"v_bnd_at_{s:g}m": float(b.speed(s)) for s in (0.1, 0.3, 0.5)},
        })
    return pd.DataFrame(rows)


def x_A_against_tau(maps: MapPair, taus: Sequence[float]):
    """A against tau on one map pair, by the paper variant's row crossing and by the
    continuous rule (:func:`~assistme_study.control.converged.continuous_x_A`).

    Returns
    -------
    pandas.DataFrame
        ``tau_s, x_A_row_m, x_A_continuous_m`` (NaN where tau does not place A).
    """
    import pandas as pd

    areas = safety_areas(maps)
    j0 = np.where(areas.label == FEASIBLE, maps.J_nopen, np.nan)
    return pd.DataFrame({
        "tau_s": [float(t) for t in taus],
        "x_A_row_m": [_row_crossing(maps.x, j0[-1], float(t)) for t in taus],
        "x_A_continuous_m": [continuous_x_A(maps, float(t), areas) for t in taus],
    })
