"""Why the simulated RB and ASC collide more than NA (issue 20, point 2): counterfactuals.

Paired design: each of ``N`` participants of the shipped ``experienced`` pool drives NA, RB and
ASC of the deployed controller set (``controller_set="paper"``) on the study circuit with the
same traits and the same random streams; only the controller differs. Each contact is
classified from the logs: did the controller reduce a demand that was turning (|omega_d| >
0.3 rad/s) within the 2 s before it, which part of the footprint touched, did it come within
10 s of the trial's previous contact, was its impact speed below 0.1 m/s. Variants:

- ``base``: the simulator as shipped;
- ``unscaled``: the turn demand is not scaled by the speed reduction (counterfactual: the
  paper's law scales it);
- ``farmax``: "no echo" read as 2.838 m, so no reading is held stale (counterfactual: the
  node holds the last valid reading);

Run: ``.venv/bin/python examples/sim_contact_mechanism.py [N] [variants...]``
(default 100 participants, all three variants).
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pandas as pd

import assistme_study.sim.engine as E
from assistme_study.control.measurement import RangeSensor
from assistme_study.sim.study import _draw_rows, _setup


class _TurnNotScaled:
    """A controller that limits the speed as ``inner`` does but passes the turn demand."""

    def __init__(self, inner):
        self.inner = inner

    def command_many(self, s, v, vd, wd):
        a, _ = self.inner.command_many(s, v, vd, wd)
        return a, np.asarray(wd, float).copy()


class _FarIsMax(RangeSensor):
    """No echo (nothing within 2.838 m) read as 2.838 m: a valid reading, nothing held."""

    def measure(self, distance, rng):
        r = super().measure(distance, rng)
        d = np.asarray(distance, float)
        return np.where(~(d <= self.r_max) & (r == 0.0), self.r_max, r)


def run(n: int, variant: str, seed: int = 3):
    spec, circ, pool, conds, ctrls, _ = _setup(
        pool="experienced", circuit="study", rate_hz=10.0, latency_s=0.1, controllers=None,
        controller_set="paper", conditions=None, range_sensor=None, speed_sensor=None,
        chair=None, params=None, distance=None, max_time_s=900.0)
    if variant == "unscaled":
        ctrls = [ctrls[0]] + [_TurnNotScaled(c) for c in ctrls[1:]]
    if variant == "farmax":
        from dataclasses import replace

        spec = replace(spec, range_sensor=_FarIsMax(resolution=0.01))
    _, traits, seeds, meta = _draw_rows(pool, seed, range(n), conds, spec.v_max)
    na = [j for j, m in enumerate(meta) if m[1] == "NA"]  # each participant's NA streams
    tr = {t: np.repeat(np.asarray(v)[na], 3) for t, v in traits.items()}
    out = E.run_trials(spec, circ, tr, ctrls, [np.arange(c, 3 * n, 3) for c in range(3)],
                       [seeds[j] for j in na for _ in range(3)])
    return out, np.tile(np.array(conds), n), spec, circ


def classify(out, cond, spec, circ) -> pd.DataFrame:
    ch = spec.chair
    us = np.linspace(-ch.rear, ch.front, 43)
    vs = np.linspace(-ch.half_width, ch.half_width, 27)
    edge = np.array([(u, ch.half_width) for u in us] + [(u, -ch.half_width) for u in us]
                    + [(ch.front, q) for q in vs] + [(-ch.rear, q) for q in vs])
    rows, last = [], {}
    for row, k, x, y, imp, ri in out.contacts:
        lg = out.log[row]
        th, v = lg[k, 4], lg[k, 5]
        c, s = math.cos(th), math.sin(th)
        px = x + v * c * 0.1 + edge[:, 0] * c - edge[:, 1] * s
        py = y + v * s * 0.1 + edge[:, 0] * s + edge[:, 1] * c
        r = circ.rects[ri]
        gap = np.hypot(np.maximum(np.maximum(r[0] - px, 0), px - r[2]),
                       np.maximum(np.maximum(r[1] - py, 0), py - r[3]))
        p = edge[np.argmin(gap)]
        part = ("front" if p[0] >= ch.front - 1e-9 and abs(p[1]) < ch.half_width - 0.05 else
                "rear" if p[0] <= -ch.rear + 1e-9 else
                "front corner" if p[0] > ch.front - 0.1 else "side")
        w = slice(max(0, k - 20), k + 1)
        cut = (lg[w, 9] < lg[w, 7] - 1e-9) & (np.abs(lg[w, 8]) > 0.3)
        rows.append({"condition": cond[row], "part": part, "turn_cut_2s": bool(cut.any()),
                     "chain_10s": row in last and (k - last[row]) * 0.1 <= 10.0,
                     "creep": imp < 0.1})
        last[row] = k
    return pd.DataFrame(rows)


def table(n: int, variant: str) -> pd.DataFrame:
    out, cond, spec, circ = run(n, variant)
    d = classify(out, cond, spec, circ)
    res = {}
    for c in ("NA", "RB", "ASC"):
        g = d[d["condition"] == c]
        res[c] = {"collisions/trial": out.collisions[cond == c].mean(),
                  "time (s)": (out.n_steps[cond == c] * 0.1).mean(),
                  "after a turn cut": g["turn_cut_2s"].sum() / n,
                  "within 10 s of another": g["chain_10s"].sum() / n,
                  "below 0.1 m/s": g["creep"].sum() / n,
                  **{part: (g["part"] == part).sum() / n
                     for part in ("front", "front corner", "side", "rear")}}
    return pd.DataFrame(res).T


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    for variant in sys.argv[2:] or ["base", "unscaled", "farmax"]:
        print(f"--- {variant} ({n} participants; per trial)")
        print(table(n, variant).round(2).to_string())
