"""Solver-side sweeps: how the drivers' maps depend on their demand distributions.

:func:`demand_mix_sweep` solves the map of a two-point forward driver
``P(v_d = high) = p, P(v_d = low) = 1 - p`` for several ``p``; :func:`snap_mechanism` states
the grid fact that explains the result (nearest-grid snapping keeps the smallest non-zero
speed alive under a zero request, so the chair reaches the terminal state only through a
negative request, which a forward-only driver allows only with its low draw).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import SolverError
from .drivers import DriverModel
from .grid import make_grid
from .params import WheelchairParams

__all__ = ["demand_mix_sweep", "snap_mechanism"]


def snap_mechanism(params: WheelchairParams | None = None, refine: int = 1, *,
                   demands: Sequence[float] = (0.15, 0.30)) -> dict:
    r"""Where the snapped speed update leaves the smallest non-zero speed ``v = dv``.

    The model's update is ``v' = snap(sigma1 v + sigma2 (u + v_d))`` (nearest grid speed).
    With a zero request the speed ``dv`` maps to ``snap(sigma1 dv)``, which is ``dv`` itself
    whenever ``sigma1 > 1/2``. The returned dict gives ``dv``, ``sigma1``, whether ``dv`` is a
    fixed point under a zero request, and for each demand the smallest request the controls
    allow (``u_min + v_d``) and the speed index it leads to from ``dv``.

    Examples
    --------
    >>> m = snap_mechanism()
    >>> m["dv_is_fixed_point_at_zero_request"], m["next_index_from_dv"]
    (True, {0.15: -1, 0.3: 1})
    """
    p = WheelchairParams() if params is None else params
    g = make_grid(p, refine)
    dv = float(g.dv)
    out = {"dv": dv, "sigma1": float(p.sigma1), "sigma2": float(p.sigma2),
           "u_min": float(g.u[0]),
           "dv_is_fixed_point_at_zero_request": bool(np.rint(p.sigma1 * dv / dv) == 1),
           "smallest_request": {}, "next_index_from_dv": {}}
    for w in demands:
        req = max(float(g.u[0]) + w, float(g.v[0]))
        out["smallest_request"][float(w)] = round(req, 12)
        out["next_index_from_dv"][float(w)] = int(np.rint((p.sigma1 * dv + p.sigma2 * req) / dv))
    return out


def demand_mix_sweep(p_high: Sequence[float] = (0.0, 0.2, 0.5, 0.8, 0.95, 1.0), *,
                     low: float = 0.15, high: float = 0.30, penalty: bool = False,
                     beta: float = 10.0, refine: int = 1, terminal: str = "cell",
                     params: WheelchairParams | None = None):
    """Mean J of the two-point driver ``P(high) = p, P(low) = 1 - p`` for each ``p``.

    At the paper's grid the expert is uniform on {0.15, 0.30} (p = 0.5) and the naughty
    child is p = 0.8; the sweep puts both on one axis.

    Returns
    -------
    pandas.DataFrame
        ``p_high, mean_J_s, J00_s, excluded_states, proper, note``: ``proper`` is False where
        no policy reaches the terminal state with probability 1 (the solver's
        :class:`~assistme_study.errors.SolverError`, whose message is the ``note``).
    """
    import pandas as pd

    from .costmap import solve

    rows = []
    for p in p_high:
        p = float(p)
        drv = DriverModel(f"p_high={p:g}", [low, high], [1.0 - p, p])
        try:
            m = solve(drv, penalty=penalty, beta=beta, refine=refine, terminal=terminal,
                      params=params)
        except SolverError as exc:
            rows.append({"p_high": p, "mean_J_s": math.nan, "J00_s": math.nan,
                         "excluded_states": math.nan, "proper": False, "note": str(exc)})
            continue
        note = f"{m.excluded_states} states excluded" if m.excluded_states else ""
        rows.append({"p_high": p, "mean_J_s": float(m.mean_J), "J00_s": float(m.J00),
                     "excluded_states": int(m.excluded_states),
                     "proper": m.excluded_states < m.J.size - 1, "note": note})
    return pd.DataFrame(rows)
