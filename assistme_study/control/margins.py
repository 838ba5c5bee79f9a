"""What a certificate adds to its bound: the margins (bisection on the certificate, one sensor
or timing tolerance at a time) and the price of the controller (extra time to cover the last
metres at full stick, against no assistance).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .profiles import chair_profile
from .reachability import worst_case_contact

__all__ = ["PRICE_DISTANCE", "PRICE_REACH", "price_of"]

#: The price is the time to cover this many metres to the obstacle at full stick ...
PRICE_DISTANCE = 3.0
#: ... up to this distance from it (m), the evaluations' "at the obstacle".
PRICE_REACH = 0.3


def _margins(controller, prof, timing, bounds, limit, kw, safe_now) -> dict:
    """Bisection on the certificate, one tolerance at a time (others at the certified ones)."""
    from .measurement import ControlTiming
    from .profiles import chair_plant

    def safe_with(latency_steps=None, speed_error=None, loss_run=None) -> bool:
        d = timing.latency_steps if latency_steps is None else latency_steps
        t = ControlTiming(rate_hz=timing.rate_hz, latency_s=d / timing.rate_hz)
        b = replace(bounds, **({} if speed_error is None else {"speed_error": speed_error}),
                    **({} if loss_run is None else {"loss_run": loss_run}))
        plant = chair_plant(prof.params, t)
        r = worst_case_contact(controller, plant, latency_steps=d, bounds=b,
                               check_monotone=False, stop_above=limit, **kw)
        return r.complete and r.worst_contact <= limit

    out: dict = {}
    if not safe_now:
        for key in ("latency_s", "speed_error_mps", "loss_run"):
            out[key] = None
            out[f"{key}_lost_at"] = None
        return out
    # latency: whole periods, up to 2 s
    d0, d_cap = timing.latency_steps, max(timing.latency_steps, int(round(2.0 * timing.rate_hz)))
    ok, lost = _int_search(lambda k: safe_with(latency_steps=k), d0, d_cap)
    out["latency_s"] = ok / timing.rate_hz
    out["latency_s_lost_at"] = None if lost is None else lost / timing.rate_hz
    out["latency_s_searched_to"] = d_cap / timing.rate_hz
    # speed error: continuous, to 0.5 mm/s, up to 0.3 m/s (upward steps doubling, then
    # bisection)
    e0, e_cap = bounds.speed_error, 0.3
    lo, hi, step = e0, None, 1e-3
    while hi is None and lo < e_cap:
        e = min(e_cap, lo + step)
        if safe_with(speed_error=e):
            lo, step = e, step * 2
        else:
            hi = e
    while hi is not None and hi - lo > 5e-4:
        mid = 0.5 * (lo + hi)
        if safe_with(speed_error=mid):
            lo = mid
        else:
            hi = mid
    out["speed_error_mps"], out["speed_error_mps_lost_at"] = lo, hi
    out["speed_error_mps_searched_to"] = e_cap
    # loss run: whole samples, up to 5 s of losses
    l0, l_cap = bounds.loss_run, max(bounds.loss_run, int(round(5.0 * timing.rate_hz)))
    ok, lost = _int_search(lambda k: safe_with(loss_run=k), l0, l_cap)
    out["loss_run"], out["loss_run_lost_at"] = ok, lost
    out["loss_run_searched_to"] = l_cap
    return out


def _int_search(safe, start: int, cap: int):
    """Largest k in [start, cap] with safe(k) (safe(start) known True): upward steps doubling,
    then bisection; (k, first unsafe k or None)."""
    lo, step, hi = start, 1, None
    while hi is None and lo < cap:
        k = min(cap, lo + step)
        if safe(k):
            lo, step = k, step * 2
        else:
            hi = k
    while hi is not None and hi - lo > 1:
        mid = (lo + hi) // 2
        if safe(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def price_of(controller, profile=None, timing=None, *, distance: float = PRICE_DISTANCE,
             reach: float = PRICE_REACH, horizon_s: float = 120.0) -> dict:
    """Time at full stick from rest ``distance`` m before the obstacle until within ``reach``
    m of it, with ``controller`` and without assistance (perfect sensing, the timing's latency);
    and where the chair comes to rest."""
    from .controllers import NA
    from .measurement import ControlTiming
    from .profiles import chair_plant

    prof = chair_profile(profile)
    timing = ControlTiming() if timing is None else timing
    plant = chair_plant(prof.params, timing)
    track = replace(plant, x_lo=plant.x_hi - float(distance))
    n = int(round(horizon_s * timing.rate_hz))
    dem = np.full((1, n), float(prof.params.v_max))
    times = {}
    gap = math.nan
    for key, ctrl in (("ctrl", controller), ("na", NA())):
        x = _trajectory(ctrl, dem[0], track, timing.latency_steps)
        s = track.x_hi - x
        hit = np.flatnonzero(s <= reach)
        times[key] = float(hit[0]) / timing.rate_hz if hit.size else math.inf
        if key == "ctrl":
            gap = float(s[-1])
    return {"from_m": float(distance), "to_m": float(reach), "time_s": times["ctrl"],
            "na_time_s": times["na"], "extra_time_s": times["ctrl"] - times["na"],
            "rest_gap_m": gap}


def _trajectory(controller, demands, plant, latency_steps: int) -> np.ndarray:
    """Positions of the 1-D loop (perfect sensing) for one demand sequence."""
    x, v = plant.x_lo, 0.0
    queue = [0.0] * latency_steps
    xs = [x]
    wants = getattr(controller, "pending_steps", 0) > 0
    for vd in demands:
        if wants:  # the commands it sent, not yet applied (oldest first)
            u = float(controller.command_many(plant.x_hi - x, v, vd, 0.0,
                                              pending=np.array(queue))[0])
        else:
            u = float(controller.command_many(plant.x_hi - x, v, vd, 0.0)[0])
        if latency_steps:
            queue.append(u)
            u = queue.pop(0)
        x = min(max(x + v * plant.dt, plant.x_lo), plant.x_hi)
        v = min(max(plant.sigma1 * v + plant.sigma2 * min(max(u, plant.v_lo), plant.v_hi),
                    plant.v_lo), plant.v_hi)
        xs.append(x)
    return np.asarray(xs)
