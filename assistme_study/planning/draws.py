"""A calibrated pool: power integrated over its parameters' uncertainty, one sweep per
parameter draw."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .common import _merge_method
from .minimum import _min_n_frame
from .result import PowerResult
from .sources import _pool_name, _sim


def _load_pool(pool):
    return _sim("load_pool")(pool)


def _has_uncertainty(pool) -> bool:
    cal = getattr(pool, "calibration", None) or {}
    cov = cal.get("covariance")
    return bool(cal.get("parameters")) and cov is not None and bool(
        np.any(np.asarray(cov, dtype=float) != 0))


def _drawn_parameters(pool) -> dict:
    """The calibrated parameters' values in ``pool`` (its first kind: a calibration sets
    every kind alike)."""
    traits = pool.kinds[0][2]
    return {name: float(traits[p["trait"]][p["field"]])
            for name, p in pool.calibration["parameters"].items()}


def _power_over_draws(args: dict, pool, draws: int,
                      run: Callable[..., PowerResult]) -> PowerResult:
    """:func:`~assistme_study.planning.power` (``run``, with the arguments ``args``) once per
    parameter draw of a calibrated ``pool`` (stream ``d``: ``SeedSequence(seed,
    spawn_key=(0, d))``; every draw simulates its pool and resamples its studies with
    ``seed``), combined: the mean over the draws."""
    import pandas as pd

    from ..sim.calibrate import draw_pool

    seed, log, progress = int(args["seed"]), args["log"], args["progress"]
    results, params = [], []
    for d in range(draws):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, d)))
        q = draw_pool(pool, rng)
        params.append({"draw": d, "parameters": _drawn_parameters(q)})
        if log is not None:
            log(f"power: pool draw {d + 1} of {draws}: " + ", ".join(
                f"{k} {v:.4g}" for k, v in params[-1]["parameters"].items()))
        sub_log = None if log is None else (lambda m, d=d: log(f"draw {d + 1}/{draws}: {m}"))
        results.append(run(**{**args, "pool": q, "pool_uncertainty": "none",
                              "log": sub_log, "progress": progress}))
    r0 = results[0]
    frames = [r.rows for r in results]
    key = ["n", "metric", "test", "pair"]
    for f in frames[1:]:  # pragma: no cover - one sweep layout for every draw
        if not f[key].equals(frames[0][key]):
            raise RuntimeError("pool draws gave different sweep layouts")
    out = _mean_rows(frames, key, draws)
    draw_rows = pd.concat([f[key].assign(draw=d, power=f["power"].to_numpy(float),
                                          method=f["method"].to_numpy())
                           for d, f in enumerate(frames)], ignore_index=True)
    exact_method: dict = {}
    for r in results:
        for n, m_ in r.exact_method.items():
            _merge_method(exact_method, n, m_)
    notes = _draw_notes(results, params, pool, args, out)
    name = _pool_name(args["pool"])
    source = (f"simulated pool {name} ({int(args['pool_size'])} participants per draw, seed "
              f"{seed}), its calibrated parameters drawn {draws} times from the "
              f"calibration's uncertainty, resampled")
    return PowerResult(rows=out, min_n=_min_n_frame(out, r0.participants), level=r0.level,
                       alpha=r0.alpha, tests=r0.tests, metrics=r0.metrics,
                       participants=r0.participants, studies=r0.studies, seed=r0.seed,
                       engine=next((r.engine for r in results if r.engine.startswith(
                           ("local", "dask"))), r0.engine),
                       null=r0.null, p_adjust=r0.p_adjust, source=source,
                       conditions=r0.conditions, exact_method=exact_method,
                       notes=tuple(notes), source_uncertainty=r0.source_uncertainty,
                       max_studies=r0.max_studies, pool_uncertainty="calibration",
                       pool_draws=tuple(params), draw_rows=draw_rows)


def _mean_rows(frames: list, key: list[str], draws: int):
    """The rows of the draws' sweeps (``frames``, one layout ``key``) combined: powers and
    intervals averaged, counts summed, with the spread of the draws' powers."""
    import pandas as pd

    p = np.stack([f["power"].to_numpy(float) for f in frames])          # (D, rows)
    out = frames[0][key].copy()
    all_exact = np.all(np.stack([f["method"].to_numpy() == "exact" for f in frames]), axis=0)
    all_mc = np.all(np.stack([f["method"].to_numpy() != "exact" for f in frames]), axis=0)
    out["method"] = np.where(all_exact, "exact", "monte-carlo")

    def total(col, where):
        x = np.stack([f[col].astype("Float64").fillna(0).to_numpy(float) for f in frames])
        return pd.array([int(v) if ok else None for v, ok in zip(x.sum(axis=0), where,
                                                                  strict=True)],
                        dtype="Int64")

    out["studies"] = total("studies", ~all_exact)
    out["rejections"] = total("rejections", all_mc)
    out["power"] = p.mean(axis=0)
    out["ci_low"] = np.mean([f["ci_low"].to_numpy(float) for f in frames], axis=0)
    out["ci_high"] = np.mean([f["ci_high"].to_numpy(float) for f in frames], axis=0)
    out["degenerate"] = total("degenerate", all_mc & frames[0]["degenerate"].notna()
                              .to_numpy())
    for col in ("degenerate_rate", "power_excluding_degenerate",
                "ci_low_excluding_degenerate", "ci_high_excluding_degenerate"):
        out[col] = np.mean([f[col].to_numpy(float) for f in frames], axis=0)
    comps = np.stack([f["compositions"].astype("Float64").fillna(0).to_numpy(float)
                      for f in frames]).max(axis=0)
    out["compositions"] = pd.array([int(c) if ok else None for c, ok in
                                    zip(comps, all_exact, strict=True)], dtype="Int64")
    out["power_draws_sd"] = p.std(axis=0, ddof=1) if draws > 1 else np.zeros(p.shape[1])
    out["power_draws_min"] = p.min(axis=0)
    out["power_draws_max"] = p.max(axis=0)
    out = out.reset_index(drop=True)
    return out


def _draw_notes(results, params, pool, args, rows) -> list[str]:
    draws = len(results)
    names = list(params[0]["parameters"])
    spans = []
    for k in names:
        vals = [pp["parameters"][k] for pp in params]
        spans.append(f"{k} {min(vals):.4g}–{max(vals):.4g}")
    i = int(np.argmax(rows["power_draws_sd"].to_numpy(float)))
    r = rows.iloc[i]
    what = "size" if args["null"] else "power"
    out = [f"pool uncertainty (calibration): the pool's calibrated parameters were drawn "
           f"{draws} times from the calibration's normal approximation (estimate and "
           f"covariance on the fitting scale, within the fit's bounds): "
           + "; ".join(spans) + f". Each draw simulates {int(args['pool_size'])} participants "
           f"with the same seed and runs its own sweep; the {what} is the mean over the "
           f"draws and power_draws_sd/min/max its spread, which includes each draw's Monte "
           f"Carlo error (largest sd "
           f"{float(r['power_draws_sd']):.3f}: {r['metric']} {r['test']}"
           + (f" {r['pair']}" if r["pair"] else "") + f" at n = {int(r['n'])}); the interval "
           f"is the mean of the draws' intervals (Monte Carlo error only). It covers the "
           f"calibrated parameters' uncertainty, not the traits the calibration held fixed"]
    common = [n for n in results[0].notes if all(n in r.notes for r in results)]
    out += [n for n in common if not n.startswith("source uncertainty: none")]
    # the others, grouped by their opening (the same sentence with other numbers): the first
    # draw's wording, with how many draws said something of the kind
    groups: dict[str, list[tuple[int, str]]] = {}
    for d, res in enumerate(results):
        for n in res.notes:
            if n not in common:
                groups.setdefault(n[:40], []).append((d, n))
    for items in groups.values():
        m = len({d for d, _ in items})
        d0, n0 = items[0]
        if len({n for _, n in items}) == 1:
            out.append(f"in {m} of the {draws} draws: {n0}")
        else:
            out.append(f"in {m} of the {draws} draws (with other numbers; draw {d0 + 1}'s "
                       f"shown): {n0}")
    if any(n.startswith("source uncertainty: none") for n in common):
        out.append("source uncertainty: none within a draw; studies resample each draw's "
                   f"{int(args['pool_size'])} simulated participants with equal weights")
    return out
