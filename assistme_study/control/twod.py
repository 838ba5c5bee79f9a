r"""ASC in the plane: several front range sensors, parabolic paths, distance to go.

Approximations (paper, "Extension of ASC to the 2D Cartesian case"):

- the time-optimal path from the vehicle to an obstacle point is approximated by the
  second-order polynomial :math:`y = a x^2` in the vehicle frame (``x`` along the heading,
  ``y`` to the left), tangent to the heading at the vehicle, through the point
  (:math:`a = p_y / p_x^2`); its arc length is the distance to go;
- motion along that path is the 1-D longitudinal model: weak coupling between longitudinal
  and lateral dynamics, so the 1-D boundary applies to the arc length;
- steady state: the speed reached is the request, ``v = v_d + v_u`` (and ``omega = omega_d``),
  so scaling ``(v_d, omega_d)`` by one ratio keeps the command on the joystick's ray;
- each valid reading gives one obstacle point; only points ahead (``p_x > 0``) count, and the
  1-D rule runs with the smallest distance to go. With ``beam_point="conservative"`` (default)
  the point is placed at the reading's range on the beam direction closest to the heading
  (the obstacle may be anywhere in the beam, and this choice gives the shortest path); with
  ``"axis"`` on the beam's axis. Sensor mounting offsets from the vehicle centre are ignored.

Arc length of :math:`y = a x^2` from 0 to :math:`p_x` (:math:`u = 2 a p_x`):

.. math:: L = \frac{u \sqrt{1 + u^2} + \operatorname{asinh} u}{4 a}, \quad L \to p_x \ (a \to 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .controllers import Observation
from .sensors import RANGE_MAX, RANGE_MIN, nearest_distance, valid_ranges

__all__ = ["SensorLayout", "obstacle_points", "parabola_arc_length", "distance_to_go", "ASC2D"]


@dataclass(frozen=True)
class SensorLayout:
    """Front range sensors: mounting angles and beam width.

    Parameters
    ----------
    angles_deg : tuple of float
        Beam axes relative to the heading (degrees, positive to the left).
        Default three sensors at -45, 0, 45 degrees.
    beam_deg : float
        Field of view alpha_b of each sensor (degrees), default 45.
    beam_point : {"conservative", "axis"}
    r_min, r_max : float
        Valid range (m).
    """

    angles_deg: tuple[float, ...] = (-45.0, 0.0, 45.0)
    beam_deg: float = 45.0
    beam_point: str = "conservative"
    r_min: float = RANGE_MIN
    r_max: float = RANGE_MAX

    def __post_init__(self) -> None:
        a = tuple(float(t) for t in self.angles_deg)
        if not a or not all(math.isfinite(t) and -180 < t <= 180 for t in a):
            raise ParameterError(f"angles_deg must be in (-180, 180], got {self.angles_deg!r}")
        object.__setattr__(self, "angles_deg", a)
        if not (math.isfinite(self.beam_deg) and 0 <= self.beam_deg < 180):
            raise ParameterError(f"beam_deg must be in [0, 180), got {self.beam_deg!r}")
        if self.beam_point not in ("conservative", "axis"):
            raise ParameterError(
                f"beam_point must be 'conservative' or 'axis', got {self.beam_point!r}"
            )

    @property
    def n_sensors(self) -> int:
        return len(self.angles_deg)

    def point_angles(self) -> np.ndarray:
        """Angle (rad) at which each sensor's obstacle point is placed."""
        a = np.deg2rad(np.asarray(self.angles_deg))
        if self.beam_point == "axis":
            return a
        half = np.deg2rad(self.beam_deg) / 2
        return np.sign(a) * np.maximum(np.abs(a) - half, 0.0)


def obstacle_points(readings, layout: SensorLayout):
    """Obstacle points ``(p_x, p_y)`` (vehicle frame) per reading; NaN where invalid/unknown."""
    r = np.asarray(readings, dtype=float)
    if r.shape[-1] != layout.n_sensors:
        raise ParameterError(f"expected {layout.n_sensors} readings per sample, got {r.shape[-1]}")
    r = np.where(valid_ranges(r, r_min=layout.r_min, r_max=layout.r_max), r, np.nan)
    phi = layout.point_angles()
    return r * np.cos(phi), r * np.sin(phi)


def parabola_arc_length(px, py) -> np.ndarray:
    """Arc length of ``y = a x^2`` (a = py/px^2) from the origin to ``(px, py)``; NaN if px<=0.

    Examples
    --------
    >>> [round(float(parabola_arc_length(1.0, y)), 4) for y in (0.0, 1.0)]
    [1.0, 1.4789]
    """
    px = np.asarray(px, dtype=float)
    py = np.asarray(py, dtype=float)
    px, py = np.broadcast_arrays(px, py)
    ahead = np.isfinite(px) & np.isfinite(py) & (px > 0)
    pxs = np.where(ahead, px, 1.0)
    pys = np.where(ahead, py, 0.0)
    a = np.abs(pys) / pxs**2
    u = 2 * a * pxs
    small = a * pxs < 1e-8
    a_safe = np.where(small, 1.0, a)
    length = (u * np.sqrt(1 + u**2) + np.arcsinh(u)) / (4 * a_safe)
    length = np.where(small, pxs * (1 + (2 * a * pxs) ** 2 / 6), length)
    return np.where(ahead, length, np.nan)


def distance_to_go(readings, layout: SensorLayout) -> np.ndarray:
    """Smallest path length to the obstacle points ahead (NaN if none), per sample."""
    px, py = obstacle_points(readings, layout)
    return nearest_distance(parabola_arc_length(px, py))


@dataclass(frozen=True)
class ASC2D:
    """The 1-D rule of any limiting controller applied to the 2-D distance to go.

    Parameters
    ----------
    controller : NA, RB or ASC
        The 1-D controller (its boundary, fallback and scaling are used as they are).
    layout : SensorLayout

    Notes
    -----
    Readings passed in should already be held (:class:`~.sensors.RangeHold`); invalid values
    left in are ignored, and with no known reading the controller's fallback applies.

    **When the 1-D certificate carries over** (a certified ``ASC``, see
    :func:`~assistme_study.control.certificate.certify`). The 1-D law sees the distance to go;
    its guarantee holds for an obstacle when (1) the obstacle's face is perpendicular to the
    heading across the footprint's front edge, so the front edge meets it everywhere at once
    and the distance the chair travels before contact is the 1-D ``s``; (2) it lies in a
    sensor's cone, within the valid range, from before the assist region on, and that
    sensor's readings keep to the certified bounds (noise, losses, blind zone); (3) the chair
    drives straight at it (``|omega|`` small: the distance travelled along the path is the
    1-D travel); and (4) the distance given to the law is never larger than that sensor's
    reading, which holds here because the axis sensor's point lies on the heading (its path
    length is its reading) and the distance is the smallest over the sensors (tested). A
    contact met sideways, by a corner of the footprint, or by an obstacle outside every cone
    is not covered; :mod:`assistme_study.sim.contacts` classifies the contacts of simulated
    studies by these conditions.
    """

    controller: object
    layout: SensorLayout = SensorLayout()
    name: str = "ASC2D"

    def command_many(self, readings, v, v_d, omega_d=0.0):
        """Vectorised command; ``readings`` has shape ``(..., n_sensors)``."""
        s = distance_to_go(readings, self.layout)
        return self.controller.command_many(s, v, v_d, omega_d)

    def command(self, readings, v: float, v_d: float, omega_d: float = 0.0):
        """``(v_r, omega_r)`` for one sample of readings."""
        s = float(distance_to_go(np.asarray(readings, dtype=float)[None, :], self.layout)[0])
        return self.controller.command(Observation(s, v, v_d, omega_d))
