"""The chair: its drive profiles and its longitudinal model at a control period.

The bottom of the controller package: a :class:`ChairProfile` (the vehicle and its top speed,
``"paper"`` or the authors' ``"deployed"`` node), :class:`PlantParams` (the spec §2 model as the
controllers and the closed loops need it) and :func:`chair_plant` (that model at the control
period of a :class:`~assistme_study.control.measurement.ControlTiming`). Everything else in
:mod:`assistme_study.control` builds on these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import ParameterError
from .measurement import ControlTiming

__all__ = [
    "AUTHORS_V_MAX_DEPLOYED",
    "PlantParams",
    "ChairProfile",
    "PROFILES",
    "chair_profile",
    "chair_plant",
]

#: The forward speed of the profile the authors' node ran with in the study (spec §7), m/s.
AUTHORS_V_MAX_DEPLOYED = 0.715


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
class ChairProfile:
    """A drive profile of the chair: its physical parameters and top speed.

    Parameters
    ----------
    name : str
    params : WheelchairParams
        The vehicle (``v_max`` is the profile's forward speed).
    boundary_depth : float or None
        The depth ``d_max - x_A`` (m) of the boundary that profile deployed (0.85 m for the
        authors' node), or None.
    front_sensors : int
        Front range sensors whose nearest valid reading is the distance (1-D: every sensor sees
        the obstacle, so their error bounds are those of one; a loss needs all of them lost).
    notes : tuple of str

    Examples
    --------
    >>> round(chair_profile("deployed").v_max, 3), round(chair_profile("paper").v_max, 6)
    (0.715, 0.536448)
    """

    name: str
    params: object
    boundary_depth: float | None = None
    front_sensors: int = 1
    notes: tuple[str, ...] = ()

    @property
    def v_max(self) -> float:
        return float(self.params.v_max)

    @classmethod
    def paper(cls) -> ChairProfile:
        """The paper's grid: 1.2 mph = 0.536448 m/s forward, -0.8 mph backward."""
        from ..solver.params import WheelchairParams

        return cls(name="paper", params=WheelchairParams())

    @classmethod
    def deployed(cls) -> ChairProfile:
        """The authors' deployed node: 0.715 m/s (1.6 mph), boundary depth 0.85 m, range
        0.040-2.838 m, the nearest of the two front sensors."""
        from ..solver.params import WheelchairParams

        return cls(name="deployed", params=WheelchairParams(v_max=AUTHORS_V_MAX_DEPLOYED),
                   boundary_depth=0.85, front_sensors=2,
                   notes=("the authors' node took the nearest valid reading of front sensors "
                          "2 and 3; in 1-D both see the obstacle, so the error bounds are one "
                          "sensor's and a loss needs both lost",))

    def to_dict(self) -> dict:
        return {"name": self.name, "v_max": self.v_max, "v_min": float(self.params.v_min),
                "range_min": float(self.params.range_min),
                "range_max": float(self.params.range_max),
                "boundary_depth": self.boundary_depth, "front_sensors": self.front_sensors}


#: The named profiles.
PROFILES = ("paper", "deployed")


def chair_profile(profile=None) -> ChairProfile:
    """Resolve ``"paper"`` / ``"deployed"`` / a :class:`ChairProfile` / ``WheelchairParams``."""
    from ..solver.params import WheelchairParams

    if profile is None or profile == "paper":
        return ChairProfile.paper()
    if profile == "deployed":
        return ChairProfile.deployed()
    if isinstance(profile, ChairProfile):
        return profile
    if isinstance(profile, WheelchairParams):
        return ChairProfile(name=f"custom (v_max {profile.v_max:g} m/s)", params=profile)
    raise ParameterError(f"profile must be one of {PROFILES}, a ChairProfile or "
                         f"WheelchairParams, got {profile!r}")


def chair_plant(params=None, timing=None) -> PlantParams:
    """The spec §2 model at the control period of ``timing`` (σ1, σ2 re-derived, same track).

    The track (``x_lo``, ``x_hi``, speed limits) is the paper's grid at its own ``dt``; only
    σ1, σ2 and ``dt`` change with the control rate (:meth:`ControlTiming.plant`).
    """
    timing = ControlTiming() if timing is None else timing
    base = PlantParams.from_solver(params)
    p = timing.plant(params)
    return replace(base, sigma1=float(p.sigma1), sigma2=float(p.sigma2), dt=float(p.dt))
