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
from typing import Any

import numpy as np

from ..errors import ParameterError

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
class PlantParams:
    """The longitudinal model of spec §2, as the controllers and the closed loop need it.

    Parameters
    ----------
    sigma1, sigma2 : float
        Discrete-time speed-loop coefficients (spec §1; derived by the solver, not typed here).
    dt : float
        Sampling time in seconds.
    x_lo, x_hi : float
        Ends of the circuit (m); the obstacle is at ``x_hi``.
    v_lo, v_hi : float
        Speed limits of the grid / power module (m/s).
    v_max : float
        Profile maximum forward speed (m/s), the top of every speed boundary.
    """

    sigma1: float
    sigma2: float
    dt: float
    x_lo: float
    x_hi: float
    v_lo: float
    v_hi: float
    v_max: float

    def __post_init__(self) -> None:
        for name in ("sigma1", "sigma2", "dt", "x_lo", "x_hi", "v_lo", "v_hi", "v_max"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ParameterError(f"{name} must be finite, got {value!r}")
        if self.dt <= 0:
            raise ParameterError(f"dt must be > 0, got {self.dt!r}")
        if not self.x_hi > self.x_lo:
            raise ParameterError(f"x_hi must be > x_lo, got {self.x_hi!r} <= {self.x_lo!r}")
        if not self.v_lo < 0 < self.v_hi:
            raise ParameterError(f"need v_lo < 0 < v_hi, got {self.v_lo!r}, {self.v_hi!r}")
        if self.v_max <= 0:
            raise ParameterError(f"v_max must be > 0, got {self.v_max!r}")

    @classmethod
    def from_solver(cls, params: Any = None, *, refine: int = 1) -> PlantParams:
        """From the solver's ``WheelchairParams`` (default: the paper's) and its grid."""
        from ..solver.grid import make_grid
        from ..solver.params import WheelchairParams

        p = WheelchairParams() if params is None else params
        g = make_grid(p, refine=refine)
        return cls(
            sigma1=float(p.sigma1),
            sigma2=float(p.sigma2),
            dt=float(p.dt),
            x_lo=float(g.x[0]),
            x_hi=float(g.x[-1]),
            v_lo=float(g.v[0]),
            v_hi=float(g.v[-1]),
            v_max=float(p.v_max),
        )

    @classmethod
    def from_costmap(cls, costmap: Any) -> PlantParams:
        """Take sigma1, sigma2, dt, v_max and the grid limits from a solver ``CostMap``."""
        p = costmap.params
        x = np.asarray(costmap.x, dtype=float)
        v = np.asarray(costmap.v, dtype=float)
        return cls(
            sigma1=float(p.sigma1),
            sigma2=float(p.sigma2),
            dt=float(p.dt),
            x_lo=float(x[0]),
            x_hi=float(x[-1]),
            v_lo=float(v[0]),
            v_hi=float(v[-1]),
            v_max=float(p.v_max),
        )


@dataclass(frozen=True)
class MapPair:
    """One driver's cost maps without and with penalty on a common ``(v, x)`` grid.

    Parameters
    ----------
    x : ndarray, shape (n_x,)
        Increasing distance grid (m); the obstacle and the terminal state are at ``x[-1]``.
    v : ndarray, shape (n_v,)
        Increasing speed grid (m/s) containing 0.
    J_nopen, J_pen : ndarray, shape (n_v, n_x)
        Expected cost (s) without / with penalty; NaN where the solver excluded a state.
    beta : float
        The penalty factor of ``J_pen`` (the paper's beta, default 10).
    plant : PlantParams
        Model parameters (for ``dt``, ``v_max`` and the closed loop).
    driver : str
        Name of the driver model, for labels.
    """

    x: np.ndarray
    v: np.ndarray
    J_nopen: np.ndarray
    J_pen: np.ndarray
    beta: float
    plant: PlantParams
    driver: str = "custom"

    def __post_init__(self) -> None:
        x = np.asarray(self.x, dtype=float)
        v = np.asarray(self.v, dtype=float)
        j0 = np.asarray(self.J_nopen, dtype=float)
        j1 = np.asarray(self.J_pen, dtype=float)
        if x.ndim != 1 or x.size < 3 or np.any(np.diff(x) <= 0):
            raise ParameterError("x must be an increasing 1-D grid of at least 3 points")
        if v.ndim != 1 or v.size < 3 or np.any(np.diff(v) <= 0):
            raise ParameterError("v must be an increasing 1-D grid of at least 3 points")
        if not (v[0] < 0 < v[-1]) or np.min(np.abs(v)) > 1e-9 * np.ptp(v):
            raise ParameterError("v must contain 0 and speeds of both signs")
        for name, arr in (("J_nopen", j0), ("J_pen", j1)):
            if arr.shape != (v.size, x.size):
                raise ParameterError(
                    f"{name} must have shape (n_v, n_x) = {(v.size, x.size)}, got {arr.shape}"
                )
        if not math.isfinite(self.beta) or self.beta < 1:
            raise ParameterError(f"beta must be >= 1, got {self.beta!r}")
        for name, arr in (("x", x), ("v", v), ("J_nopen", j0), ("J_pen", j1)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def i_v0(self) -> int:
        """Row index of ``v = 0``."""
        return int(np.argmin(np.abs(self.v)))

    @classmethod
    def from_costmaps(cls, no_penalty: Any, penalty: Any, *, beta: float | None = None) -> MapPair:
        """Build from two solver ``CostMap`` objects of the same driver and grid.

        ``beta`` defaults to the penalty map's ``beta`` attribute (or 10 if it has none).
        """
        if not np.array_equal(no_penalty.x, penalty.x) or not np.array_equal(
            no_penalty.v, penalty.v
        ):
            raise ParameterError("the two cost maps must share the same x and v grids")
        if beta is None:
            beta = float(getattr(penalty, "beta", 10.0))
        drv = getattr(penalty, "driver", "custom")
        name = drv if isinstance(drv, str) else str(getattr(drv, "name", "custom"))
        return cls(
            x=np.asarray(no_penalty.x, dtype=float),
            v=np.asarray(no_penalty.v, dtype=float),
            J_nopen=np.asarray(no_penalty.J, dtype=float),
            J_pen=np.asarray(penalty.J, dtype=float),
            beta=float(beta),
            plant=PlantParams.from_costmap(no_penalty),
            driver=name,
        )

    @classmethod
    def from_solver(
        cls, driver: Any = "naughty", *, beta: float = 10.0, **solve_kw: Any
    ) -> MapPair:
        """Solve both maps of ``driver`` with :func:`assistme_study.solver.solve` and pair them."""
        from ..solver import solve

        j0 = solve(driver=driver, penalty=False, beta=beta, **solve_kw)
        j1 = solve(driver=driver, penalty=True, beta=beta, **solve_kw)
        return cls.from_costmaps(j0, j1, beta=beta)

    @classmethod
    def converged(cls, driver: Any = "naughty", **kw: Any) -> MapPair:
        """Grid-converged maps, solved once and cached
        (:func:`~assistme_study.control.converged.converged_maps`)."""
        from .converged import converged_maps

        return converged_maps(driver, **kw)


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
