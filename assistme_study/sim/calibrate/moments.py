"""The moments a calibration matches, the study's own intervals of them, and their rows."""
from __future__ import annotations

import math

import numpy as np

from .runner import _Sim

#: Moments per calibration condition.
MOMENTS = ("time_mean_s", "time_sd_s", "collision_rate")
_MOMENT_WORDS = {"time_mean_s": "mean time (s)", "time_sd_s": "SD of time between participants (s)",
                 "collision_rate": "collisions per trial",
                 "time_mean_diff_s": "mean within-participant time difference (s)"}

#: Decimals a moment is printed with in sentences: times to 0.1 s, collisions per trial to
#: 0.01 (a moment not listed: 2).
_MOMENT_PLACES = {"time_mean_s": 1, "time_sd_s": 1, "time_mean_diff_s": 1,
                  "collision_rate": 2}


def moment_texts(moment: str, value: float, lo: float, hi: float) -> tuple[str, str, str]:
    """``value`` and the interval ``[lo, hi]`` as printed in a sentence: at the moment's
    decimals (:data:`_MOMENT_PLACES`), more where fewer would make a value outside the
    interval print equal to its end (so the printed numbers never contradict the verdict)."""
    from ..._text import fixed

    places = _MOMENT_PLACES.get(moment, 2)
    inside = lo <= value <= hi
    while not inside and places < 6:
        v, a, b = (float(fixed(x, places)) for x in (value, lo, hi))
        if not (a <= v <= b):
            break
        places += 1
    return fixed(value, places), fixed(lo, places), fixed(hi, places)


def _mean_ci(x) -> tuple[float, float]:
    from scipy import stats

    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return (math.nan, math.nan)
    sd = float(x.std(ddof=1))
    h = float(stats.t.ppf(0.975, x.size - 1)) * sd / math.sqrt(x.size)
    return (float(x.mean()) - h, float(x.mean()) + h)


def _study_intervals(g) -> list[tuple[float, float]]:
    """The study's own 95 % intervals of its moments: t for the mean time, chi-square for the
    SD, exact Poisson (Garwood) for the collision rate."""
    from scipy import stats

    t = g["time_s"].to_numpy(dtype=float)
    k = t.size
    if k < 2:
        return [(math.nan, math.nan)] * 3
    sd = float(t.std(ddof=1))
    sd_ci = (sd * math.sqrt((k - 1) / stats.chi2.ppf(0.975, k - 1)),
             sd * math.sqrt((k - 1) / stats.chi2.ppf(0.025, k - 1)))
    c = float(g["collisions"].to_numpy(dtype=float).sum())
    c_lo = 0.0 if c == 0 else stats.chi2.ppf(0.025, 2 * c) / 2
    c_hi = stats.chi2.ppf(0.975, 2 * c + 2) / 2
    return [_mean_ci(t), sd_ci, (float(c_lo) / k, float(c_hi) / k)]


def _paired(frame, b, a) -> np.ndarray:
    """Within-participant differences of times, ``b - a``."""
    if isinstance(frame, _Sim):
        tb = frame.time_s[frame.condition == b]
        ta = frame.time_s[frame.condition == a]
        return tb - ta if tb.size == ta.size else np.array([])
    w = frame.pivot_table(index="participant", columns="condition", values="time_s")
    if a not in w or b not in w:
        return np.array([])
    return (w[b] - w[a]).dropna().to_numpy(dtype=float)


def _row(cond, moment, role, obs, sim, lo, hi, study_ci, n) -> dict:
    fin = bool(np.isfinite(obs))
    return {"condition": cond, "moment": moment, "role": role, "observed": float(obs),
            "study_lo": float(study_ci[0]), "study_hi": float(study_ci[1]),
            "simulated": float(sim), "lo": float(lo), "hi": float(hi),
            "observed_in_simulated_range": bool(lo <= obs <= hi) if fin else None,
            "simulated_in_study_interval": (bool(study_ci[0] <= sim <= study_ci[1])
                                            if np.isfinite(study_ci[0]) else None),
            "participants": int(n)}


def _moments(frame, conditions) -> np.ndarray:
    """Per condition: mean time, SD of times between participants (ddof 1), collisions per
    trial."""
    out = []
    for c in conditions:
        if isinstance(frame, _Sim):
            m = frame.condition == c
            t, k = frame.time_s[m], frame.collisions[m]
        else:
            g = frame[frame["condition"] == c]
            t = g["time_s"].to_numpy(dtype=float)
            k = g["collisions"].to_numpy(dtype=float)
        out += [float(t.mean()), float(t.std(ddof=1)) if t.size > 1 else 0.0,
                float(k.mean())]
    return np.array(out)
