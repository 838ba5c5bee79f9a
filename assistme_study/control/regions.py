"""Safety areas and the feasibility region, computed from a driver's pair of cost maps.

A *map pair* is one driver's expected-time maps without and with the penalty of the paper's
eq. (penalised stage cost). The penalty only charges the two unsafe boundary situations
(pushing into the obstacle at ``x = x_hi`` with ``v > 0``; reversing out of sensor range at
``x = x_lo`` with ``v < 0``), so the difference ``D = J_pen - J_nopen`` is the extra cost of the
penalised steps a state can expect. Over most of the state space ``D`` is nearly constant (its
*plateau*); it rises by multiples of one penalised step, ``(beta - 1) * dt``, where the vehicle is
committed to a penalised situation. Those are the safety areas of the paper's conceptual drawing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from .maps import MapPair
from .profiles import PlantParams

__all__ = [
    "PlantParams",
    "MapPair",
    "SafetyAreas",
    "safety_areas",
    "FEASIBLE",
    "OBSTACLE",
    "REAR",
    "TERMINAL",
    "EXCLUDED",
    "LABEL_NAMES",
]

#: Labels of :attr:`SafetyAreas.label`.
FEASIBLE, OBSTACLE, REAR, TERMINAL, EXCLUDED = 0, 1, 2, 3, 4
LABEL_NAMES = {
    FEASIBLE: "feasible",
    OBSTACLE: "obstacle",
    REAR: "rear",
    TERMINAL: "terminal",
    EXCLUDED: "excluded",
}


@dataclass(frozen=True)
class SafetyAreas:
    """Classification of the states of a map pair (see :func:`safety_areas`).

    Attributes
    ----------
    label : ndarray of int, shape (n_v, n_x)
        ``FEASIBLE`` (0), ``OBSTACLE`` (1), ``REAR`` (2), ``TERMINAL`` (3), ``EXCLUDED`` (4).
    excess : ndarray, shape (n_v, n_x)
        ``D - plateau`` in seconds (NaN where excluded).
    plateau, delta : float
        The plateau of ``D = J_pen - J_nopen`` (its median) and the threshold used.
    """

    maps: MapPair
    delta: float
    plateau: float
    excess: np.ndarray
    label: np.ndarray
    notes: tuple[str, ...] = field(default=())

    @property
    def feasible(self) -> np.ndarray:
        """Boolean mask of the feasibility region (where ASC may act)."""
        return self.label == FEASIBLE

    @property
    def unsafe(self) -> np.ndarray:
        """Boolean mask of both safety areas."""
        return (self.label == OBSTACLE) | (self.label == REAR)

    def counts(self) -> dict[str, int]:
        """Number of states per label name."""
        return {name: int(np.sum(self.label == k)) for k, name in LABEL_NAMES.items()}

    def obstacle_edge(self) -> list[tuple[float, float]]:
        """``(v, x_min)`` per positive speed row: the smallest x of the obstacle area."""
        out = []
        for i, vi in enumerate(self.maps.v):
            if vi > 0:
                idx = np.flatnonzero(self.label[i] == OBSTACLE)
                if idx.size:
                    out.append((float(vi), float(self.maps.x[idx.min()])))
        return out

    def to_frame(self):
        """Tidy table: one row per state with ``x, v, D, excess, label``."""
        import pandas as pd

        vv, xx = np.meshgrid(self.maps.v, self.maps.x, indexing="ij")
        names = np.array([LABEL_NAMES[k] for k in range(5)])
        return pd.DataFrame(
            {
                "x": xx.ravel(),
                "v": vv.ravel(),
                "D": (self.maps.J_pen - self.maps.J_nopen).ravel(),
                "excess": self.excess.ravel(),
                "label": names[self.label.ravel()],
            }
        )


def default_delta(maps: MapPair) -> float:
    """Default threshold: half of the extra cost of one penalised step, ``(beta-1)*dt/2``."""
    return 0.5 * (maps.beta - 1.0) * maps.plant.dt


def safety_areas(maps: MapPair, *, delta: float | None = None) -> SafetyAreas:
    r"""Classify every state as feasible, obstacle area, rear area, terminal or excluded.

    Parameters
    ----------
    maps : MapPair
        One driver's maps without and with penalty.
    delta : float, optional
        Threshold in seconds on the excess of ``D = J_pen - J_nopen`` over its plateau.
        Default ``(beta - 1) * dt / 2`` (2.25 s at the paper's setting): half of the extra
        cost one penalised stage adds.

    Returns
    -------
    SafetyAreas

    Notes
    -----
    .. math::

        D(x, v) = J_\text{pen}(x, v) - J_\text{nopen}(x, v), \qquad
        p = \operatorname{median}_{(x, v) \ne C} D, \qquad
        \text{unsafe} \iff D(x, v) - p > \delta .

    Each penalised stage adds :math:`(\beta - 1)\Delta t` (4.5 s at the paper's setting) to
    ``D``, so ``excess > delta`` means the state expects at least about half a penalised step
    more than a typical state. At the paper's setting the excess is within about +-1 s of 0 on
    the plateau and at least 3.5 s on the surge (naughty child: no state lies in (1.5, 3.5) s),
    so any delta in that gap gives the same areas; the default sits in the middle.

    Unsafe states are split into the two areas by the side of the circuit they lie on:
    the *obstacle* area when ``x`` is in the upper half of the grid, the *rear* area
    otherwise (at the paper's setting these are the surge near ``(x_hi, v > 0)`` and the column
    ``x = x_lo, v < 0``). The terminal state (``D = 0``) is labelled separately; excluded
    (NaN) states stay excluded. Everything else is the feasibility region.

    Examples
    --------
    >>> import numpy as np
    >>> from assistme_study.control.regions import _toy_pair
    >>> sa = safety_areas(_toy_pair())
    >>> sa.counts()["obstacle"] > 0 and sa.counts()["rear"] > 0
    True
    """
    if delta is None:
        delta = default_delta(maps)
    delta = float(delta)
    if not math.isfinite(delta) or delta <= 0:
        raise ParameterError(f"delta must be a number > 0 (seconds), got {delta!r}")
    d = maps.J_pen - maps.J_nopen
    label = np.full(d.shape, FEASIBLE, dtype=np.int8)
    excluded = ~np.isfinite(d)
    terminal = np.zeros(d.shape, dtype=bool)
    terminal[maps.i_v0, -1] = True
    ok = ~excluded & ~terminal
    if not np.any(ok):
        raise ParameterError("the maps have no finite non-terminal state")
    plateau = float(np.median(d[ok]))
    excess = np.where(excluded, np.nan, d - plateau)
    unsafe = ok & (np.nan_to_num(excess, nan=0.0) > delta)
    x_mid = 0.5 * (maps.x[0] + maps.x[-1])
    front = np.broadcast_to(maps.x[None, :] >= x_mid, d.shape)
    label[unsafe & front] = OBSTACLE
    label[unsafe & ~front] = REAR
    label[terminal] = TERMINAL
    label[excluded] = EXCLUDED
    notes = []
    if np.sum(excluded):
        notes.append(f"{int(np.sum(excluded))} excluded (NaN) states")
    vcol = maps.v[:, None]
    wrong_sign = (unsafe & front & (vcol < 0)) | (unsafe & ~front & (vcol > 0))
    if np.any(wrong_sign):
        notes.append(
            f"{int(np.sum(wrong_sign))} unsafe states with a speed sign unlike their area"
        )
    label.setflags(write=False)
    excess.setflags(write=False)
    return SafetyAreas(
        maps=maps, delta=delta, plateau=plateau, excess=excess, label=label, notes=tuple(notes)
    )


def _toy_pair() -> MapPair:
    """A small synthetic map pair with a triangular obstacle surge (for docs and tests)."""
    x = np.linspace(0.0, 2.0, 21)
    v = np.round(np.linspace(-0.3, 0.5, 9), 12)
    vv, xx = np.meshgrid(v, x, indexing="ij")
    j0 = 2.0 + 3.0 * (x[-1] - xx) + 0.5 * np.abs(vv)
    j0[np.argmin(np.abs(v)), -1] = 0.0
    surge = (vv > 0) & (xx > x[-1] - 1.5 * vv)
    rear = (xx == x[0]) & (vv < 0)
    j1 = j0 + 10.0 + 9.0 * surge + 4.5 * rear
    j1[np.argmin(np.abs(v)), -1] = 0.0
    plant = PlantParams(
        sigma1=0.5, sigma2=0.45, dt=0.5, x_lo=0.0, x_hi=2.0, v_lo=-0.3, v_hi=0.5, v_max=0.5
    )
    return MapPair(x=x, v=v, J_nopen=j0, J_pen=j1, beta=10.0, plant=plant, driver="toy")
