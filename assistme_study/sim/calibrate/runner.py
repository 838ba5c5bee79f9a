"""Simulating many candidate pools in one batch (studies seeded per study)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class _Runner:
    """Simulates studies of given pools (participants seeded per study) in one batch."""

    def __init__(self, *, circuit, controller_set, conditions, rate_hz=10.0, latency_s=0.1,
                 max_time_s=900.0):
        from ..study import _setup

        self.conditions = tuple(conditions)
        (self.spec, self.circuit, _, self.conds, self.ctrls, self.set_name) = _setup(
            pool="experienced", circuit=circuit, rate_hz=rate_hz, latency_s=latency_s,
            controllers=None, controller_set=controller_set, conditions=conditions,
            range_sensor=None, speed_sensor=None, chair=None, params=None, distance=None,
            max_time_s=max_time_s)
        self.trials_run = 0

    def run(self, studies, run_conditions, progress=None):
        """``studies``: list of (pool, seed, participants), ``seed`` an int or a tuple of
        ints (a :class:`numpy.random.SeedSequence` entropy). Returns one :class:`_Sim` per
        study."""
        from ..engine import run_trials
        from ..study import _draw_rows

        keep = [c for c in self.conds if c in run_conditions]
        cidx = {c: i for i, c in enumerate(keep)}
        traits: dict[str, list] = {}
        seeds, meta = [], []
        for si, (pool, seed, n) in enumerate(studies):
            _, rt, rs, rm = _draw_rows(pool, seed, range(n), self.conds, self.spec.v_max)
            for j, m in enumerate(rm):
                if m[1] not in cidx:
                    continue
                for t, vals in rt.items():
                    traits.setdefault(t, []).append(vals[j])
                seeds.append(rs[j])
                meta.append((si, m[0], m[1]))
        tr = {t: np.array(v) for t, v in traits.items()}
        cond_of = np.array([cidx[m[2]] for m in meta])
        rows_of = [np.flatnonzero(cond_of == i) for i in range(len(keep))]
        ctrls = [self.ctrls[self.conds.index(c)] for c in keep]
        out = run_trials(self.spec, self.circuit, tr, ctrls, rows_of, seeds,
                         progress=progress)
        self.trials_run += len(seeds)
        dt = self.spec.timing.dt
        study = np.array([m[0] for m in meta])
        part = np.array([m[1] for m in meta])
        cond = np.array([m[2] for m in meta])
        time_s = np.round(out.n_steps * dt, 3)
        sims = []
        for si in range(len(studies)):
            r = np.flatnonzero(study == si)
            sims.append(_Sim(part[r], cond[r], time_s[r], out.collisions[r].astype(float),
                             out.completed[r].astype(int)))
        return sims


@dataclass(frozen=True)
class _Sim:
    """One simulated study's trials as arrays, participant by participant (each with one
    trial per condition it ran, in the conditions' order)."""

    participant: np.ndarray
    condition: np.ndarray
    time_s: np.ndarray
    collisions: np.ndarray
    completed: np.ndarray
