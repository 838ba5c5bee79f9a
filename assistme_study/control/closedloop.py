r"""Closed-loop evaluation in 1-D: the spec §2 model driven by a stochastic driver model.

Each episode starts at rest at ``x = x_lo`` (the obstacle is at ``x_hi``, distance to go
``s = x_hi - x``) and runs for ``horizon_s`` seconds. Every step the driver draws ``v_d`` from
its distribution, the controller gives ``v_r`` from the exact state ``(s, v)`` (perfect
sensing: the sensor layer is tested separately) and the model moves on without grid snapping:

.. math::

    x_{k+1} = \operatorname{clip}(x_k + v_k \Delta t, x_\text{lo}, x_\text{hi}), \quad
    v_{k+1} = \operatorname{clip}(\sigma_1 v_k + \sigma_2
              \operatorname{clip}(v_{r,k}, v_\text{lo}, v_\text{hi}), v_\text{lo}, v_\text{hi}).

A *hit* is a state at the obstacle at speed, ``x = x_hi`` and ``v > v_tol``; *stopped* is the
first state with ``|v| <= v_tol`` within ``stop_distance`` of the obstacle. All controllers of
one driver see the same demand sequences (common random numbers, seeded per driver).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .regions import PlantParams

__all__ = ["ClosedLoopResult", "simulate_episodes", "closed_loop", "closed_loop_frame"]


@dataclass(frozen=True)
class ClosedLoopResult:
    """Per-episode outcomes of one driver x controller."""

    driver: str
    controller: str
    seed: int
    horizon_s: float
    hit: np.ndarray
    time_to_hit: np.ndarray
    stopped: np.ndarray
    time_to_stop: np.ndarray

    @property
    def n_episodes(self) -> int:
        return int(self.hit.size)

    @property
    def hit_rate(self) -> float:
        return float(np.mean(self.hit))

    def summary(self) -> dict:
        n = self.n_episodes
        p = self.hit_rate
        tts = self.time_to_stop[self.stopped]
        tth = self.time_to_hit[self.hit]
        return {
            "driver": self.driver,
            "controller": self.controller,
            "n_episodes": n,
            "seed": self.seed,
            "horizon_s": self.horizon_s,
            "hit_rate": p,
            "hit_rate_se": math.sqrt(p * (1 - p) / n),
            "mean_time_to_hit_s": float(np.mean(tth)) if tth.size else math.nan,
            "stop_rate": float(np.mean(self.stopped)),
            "mean_time_to_stop_s": float(np.mean(tts)) if tts.size else math.nan,
        }


def _driver_dist(driver):
    from ..solver.drivers import driver_model

    m = driver_model(driver)
    return m.name, np.asarray(m.values, dtype=float), np.asarray(m.probabilities, dtype=float)


def simulate_episodes(
    controller,
    demands: np.ndarray,
    plant: PlantParams,
    *,
    v_tol: float = 0.02,
    stop_distance: float = 0.3,
):
    """Run episodes for a matrix of demands ``(n_episodes, n_steps)``; return outcome arrays.

    Returns
    -------
    hit, time_to_hit, stopped, time_to_stop : ndarray (n_episodes,)
        Times in seconds (NaN where the event did not happen).
    """
    d = np.asarray(demands, dtype=float)
    if d.ndim != 2:
        raise ParameterError("demands must have shape (n_episodes, n_steps)")
    n, k_max = d.shape
    x = np.full(n, plant.x_lo)
    v = np.zeros(n)
    t_hit = np.full(n, np.nan)
    t_stop = np.full(n, np.nan)
    for k in range(k_max):
        v_r, _ = controller.command_many(plant.x_hi - x, v, d[:, k], 0.0)
        req = np.clip(v_r, plant.v_lo, plant.v_hi)
        x = np.clip(x + v * plant.dt, plant.x_lo, plant.x_hi)
        v = np.clip(plant.sigma1 * v + plant.sigma2 * req, plant.v_lo, plant.v_hi)
        t = (k + 1) * plant.dt
        hit = (x >= plant.x_hi) & (v > v_tol) & np.isnan(t_hit)
        t_hit[hit] = t
        stop = (np.abs(v) <= v_tol) & (plant.x_hi - x <= stop_distance) & np.isnan(t_stop)
        t_stop[stop] = t
    return ~np.isnan(t_hit), t_hit, ~np.isnan(t_stop), t_stop


def closed_loop(
    controllers: Mapping[str, object] | Sequence[object],
    drivers: Sequence = ("expert", "naughty", "blind"),
    *,
    plant: PlantParams,
    n_episodes: int = 1000,
    horizon_s: float = 60.0,
    seed: int = 0,
    v_tol: float = 0.02,
    stop_distance: float = 0.3,
) -> list[ClosedLoopResult]:
    """Evaluate controllers against driver models; one :class:`ClosedLoopResult` per pair.

    Parameters
    ----------
    controllers : mapping name -> controller, or sequence of controllers (named by ``.name``)
        A controller may also be a callable ``driver_name -> controller`` (e.g. an ASC built
        from that driver's own maps).
    drivers : sequence
        Driver names / models accepted by :func:`assistme_study.solver.drivers.driver_model`.
    plant : PlantParams
        Model parameters (take them from the solver: ``PlantParams.from_costmap``).
    n_episodes, horizon_s, seed : int, float, int
    v_tol, stop_distance : float
        Speed tolerance (m/s) for "at rest" and "at speed"; distance (m) for "at the obstacle".
    """
    if int(n_episodes) < 1:
        raise ParameterError(f"n_episodes must be >= 1, got {n_episodes!r}")
    if not (math.isfinite(horizon_s) and horizon_s >= plant.dt):
        raise ParameterError(f"horizon_s must be >= dt, got {horizon_s!r}")
    if not isinstance(controllers, Mapping):
        controllers = {c.name: c for c in controllers}
    n_steps = int(round(horizon_s / plant.dt))
    out = []
    for i, drv in enumerate(drivers):
        name, values, probs = _driver_dist(drv)
        rng = np.random.default_rng([int(seed), i])
        demands = rng.choice(values, size=(int(n_episodes), n_steps), p=probs)
        for cname, ctrl in controllers.items():
            c = ctrl(name) if callable(ctrl) and not hasattr(ctrl, "command_many") else ctrl
            hit, th, st, ts = simulate_episodes(
                c, demands, plant, v_tol=v_tol, stop_distance=stop_distance
            )
            out.append(ClosedLoopResult(name, cname, int(seed), float(horizon_s), hit, th, st, ts))
    return out


def closed_loop_frame(results: Sequence[ClosedLoopResult]):
    """Tidy table (one row per driver x controller) for the report."""
    import pandas as pd

    return pd.DataFrame([r.summary() for r in results])
