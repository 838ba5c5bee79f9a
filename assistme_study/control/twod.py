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

__all__ = ["SensorLayout", "obstacle_points", "parabola_arc_length", "distance_to_go", "ASC2D",
           "Footprint", "corridor_distances", "corridor_distance"]

#: Heading offsets (rad) at which the certified 2-D law looks at the corridor of a turn:
#: every 2.5 degrees up to 90 degrees.
FAN_STEP = math.radians(2.5)
FAN = FAN_STEP * np.arange(1, 37)


def yaw_time_constant(params=None) -> float:
    """Time constant (s) of the chair's turn-rate response, the wheels' differential mode of
    the spec's model. The simulator's :func:`assistme_study.sim.engine.yaw_time_constant`
    calls this one; its docstring derives the formula from the spec's two wheel equations.

    Examples
    --------
    >>> round(yaw_time_constant(), 4)
    0.3652
    """
    from ..solver.params import WheelchairParams

    p = params or WheelchairParams()
    xi1, xi2, xi4, xi5 = p._xi()
    return float(1.0 / (-(xi1 - xi2) + p.k_p * (xi4 - xi5)))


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
class Footprint:
    """The chair's rectangular footprint about the drive-axle centre, and where the front
    range sensors sit on it (what the certified 2-D law needs of the chair's geometry).

    Parameters
    ----------
    front, rear : float
        Extent (m) ahead of and behind the axle.
    half_width : float
        Half the width (m).
    sensor_y : tuple of float
        Lateral mounting (m, to the left) of each front sensor, in the layout's order; each
        within the half width.
    sensor_x : float, optional
        Longitudinal mounting (m ahead of the axle), default ``front`` (on the front edge).

    Examples
    --------
    >>> round(Footprint().sweep_radius, 4)
    0.8174
    """

    front: float = 0.75
    rear: float = 0.30
    half_width: float = 0.325
    sensor_y: tuple[float, ...] = (-0.25, 0.0, 0.25)
    sensor_x: float | None = None

    def __post_init__(self) -> None:
        for name in ("front", "rear", "half_width"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a number > 0 (m), got {value!r}")
        y = tuple(float(v) for v in self.sensor_y)
        if not y or not all(math.isfinite(v) and abs(v) <= self.half_width for v in y):
            raise ParameterError(f"sensor_y must give offsets within the half width "
                                 f"{self.half_width} m, got {self.sensor_y!r}")
        object.__setattr__(self, "sensor_y", y)
        if self.sensor_x is not None and not (math.isfinite(self.sensor_x)
                                              and -self.rear <= self.sensor_x <= self.front):
            raise ParameterError(f"sensor_x must lie on the footprint, got {self.sensor_x!r}")

    @property
    def mount_x(self) -> float:
        return float(self.front if self.sensor_x is None else self.sensor_x)

    @property
    def sweep_radius(self) -> float:
        """Distance (m) of the front corners from the axle: turning in place, the footprint
        stays inside this disc."""
        return math.hypot(self.front, self.half_width)


def _cone_limits(layout: SensorLayout, ahead: bool = True):
    """Each cone's edges (rad); ``ahead``: the part within 90 degrees of the heading (the
    rest lies behind the sensor, where driving forward never meets anything)."""
    a = np.deg2rad(np.asarray(layout.angles_deg))
    half = np.deg2rad(layout.beam_deg) / 2
    if not ahead:
        return a - half, a + half
    return np.maximum(a - half, -np.pi / 2), np.minimum(a + half, np.pi / 2)


def corridor_distances(readings, layout: SensorLayout, footprint: Footprint,
                       range_error: float = 0.0, heading=None) -> np.ndarray:
    r"""Per sensor: how far the footprint can drive straight along its heading before its
    front edge can touch the echo the sensor reports (m; inf: the echo cannot lie in the
    footprint's swept corridor; NaN: no valid reading).

    An ultrasonic reading ``r`` says that the nearest object in the sensor's cone is at range
    ``r`` (within the range error ``e_r``), somewhere across the cone. Driving straight, the
    footprint sweeps the corridor ``|y| <= w`` ahead of its front edge ``x = front``. The
    distance is the least ``x - front`` over the region where the echo's object, or any other
    object of the cone not nearer than it, can be: the cone's points at ranges
    ``rho >= rho_0 = max(r - e_r, 0)`` (nearer ones are free), within the corridor. Its least
    ``x`` lies on the region's boundary: on the inner arc ``rho = rho_0`` (where the arc is in
    the corridor, at the direction farthest from the heading) or on a cone edge (at the
    nearest range in the corridor); a strip edge is a straight line, so its least ``x`` is at
    one of those. For a sensor inside the corridor on the front edge (``heading = 0``):

    .. math::

        c = \rho_0 \cos\bigl(\max(|\phi_\text{lo}|, |\phi_\text{hi}|)\bigr), \qquad
        [\phi_\text{lo}, \phi_\text{hi}] = \text{cone} \cap
        [-\arcsin\tfrac{w + y_s}{\rho_0}, \arcsin\tfrac{w - y_s}{\rho_0}]

    (arcsin of more than 1 is 90 degrees), inf where the intersection is empty: a side
    sensor's echo from a box beside the path.

    Parameters
    ----------
    readings : array_like, shape (..., n_sensors)
        Held range readings (invalid ones give NaN).
    layout, footprint : SensorLayout, Footprint
    range_error : float
        ``e_r`` (m).
    heading : array_like, optional
        Heading offsets (rad, to the left), shape ``(..., k)``: the corridor of the chair
        turned in place by each offset (the echoes stay where they are). The result then has
        shape ``(..., k, n_sensors)``.

    Examples
    --------
    >>> lay, fp = SensorLayout(), Footprint()
    >>> c = corridor_distances([[0.5, 0.5, 0.15]], lay, fp)[0]
    >>> [round(float(x), 4) for x in c]
    [inf, 0.4619, 0.1299]
    """
    r = np.asarray(readings, dtype=float)
    if r.shape[-1] != layout.n_sensors or len(footprint.sensor_y) != layout.n_sensors:
        raise ParameterError(f"expected {layout.n_sensors} readings and sensor mounts per "
                             f"sample, got {r.shape[-1]} and {len(footprint.sensor_y)}")
    ok = valid_ranges(r, r_min=layout.r_min, r_max=layout.r_max)
    rho = np.maximum(np.where(ok, r, 1.0) - float(range_error), 0.0)
    w = footprint.half_width
    mx = footprint.mount_x
    my = np.asarray(footprint.sensor_y)
    lo_c, hi_c = _cone_limits(layout, ahead=False)
    if heading is None:
        dl = 0.0
        x_m, y_m = mx, my
    else:
        dl = np.asarray(heading, dtype=float)[..., None]         # (..., k, 1)
        rho = rho[..., None, :]
        ok = ok[..., None, :]
        c_, s_ = np.cos(dl), np.sin(dl)
        x_m, y_m = mx * c_ + my * s_, -mx * s_ + my * c_          # the mounts, turned frame
    lo = np.maximum(lo_c - dl, -np.pi / 2)                          # cones ahead, turned frame
    hi = np.minimum(hi_c - dl, np.pi / 2)
    best = np.full(np.broadcast_shapes(np.shape(rho), np.shape(lo), np.shape(y_m)), np.inf)
    # (a) the inner arc within the corridor: sin(phi) in [(-w - y)/rho0, (w - y)/rho0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_lo = np.where(rho > 0, (-w - y_m) / rho, np.where(np.abs(y_m) <= w, -1.0, 2.0))
        s_hi = np.where(rho > 0, (w - y_m) / rho, np.where(np.abs(y_m) <= w, 1.0, -2.0))
    a_lo = np.maximum(lo, np.arcsin(np.clip(s_lo, -1.0, 1.0)))
    a_hi = np.minimum(hi, np.arcsin(np.clip(s_hi, -1.0, 1.0)))
    arc = (s_lo <= 1.0) & (s_hi >= -1.0) & (a_lo <= a_hi)
    x_arc = x_m + rho * np.cos(np.maximum(np.abs(a_lo), np.abs(a_hi)))
    best = np.where(arc & (lo <= hi), np.minimum(best, x_arc), best)
    # (b) the cone's edges beyond rho0: the nearest range within the corridor
    for phi in (lo, hi):
        sp, cp = np.sin(phi), np.cos(phi)
        with np.errstate(divide="ignore", invalid="ignore"):
            ra = np.where(sp > 0, (-w - y_m) / sp, (w - y_m) / sp)
            rb = np.where(sp > 0, (w - y_m) / sp, (-w - y_m) / sp)
        flat = np.abs(sp) < 1e-12
        ra = np.where(flat, np.where(np.abs(y_m) <= w, -np.inf, np.inf), ra)
        rb = np.where(flat, np.where(np.abs(y_m) <= w, np.inf, -np.inf), rb)
        r_at = np.maximum(rho, ra)
        edge = (r_at <= rb) & (lo <= hi)
        best = np.where(edge, np.minimum(best, x_m + r_at * cp), best)
    c = np.where(np.isfinite(best), np.maximum(best - footprint.front, 0.0), np.inf)
    return np.where(ok, c, np.nan)


def corridor_distance(readings, layout: SensorLayout, footprint: Footprint,
                      range_error: float = 0.0) -> np.ndarray:
    """The nearest :func:`corridor_distances` over the sensors, per sample (NaN if no sensor
    has a valid reading, inf if none can see into the corridor)."""
    c = corridor_distances(readings, layout, footprint, range_error)
    return nearest_distance(c)


DISTANCES = ("parabola", "corridor")


def _certified_of(controller):
    """The certified boundary of a 1-D controller's law, or None."""
    b = getattr(controller, "boundary", None)
    if not getattr(b, "certified", False):
        return None
    return getattr(b, "certified_boundary", None) or b


@dataclass(frozen=True)
class ASC2D:
    r"""A 1-D limiting controller on the 2-D chair: several front range sensors.

    Parameters
    ----------
    controller : NA, RB or ASC
        The 1-D controller (its boundary, fallback and scaling are used as they are).
    layout : SensorLayout
    footprint : Footprint, optional
        The chair's footprint and sensor mounting (needed by ``distance="corridor"``).
    distance : {"parabola", "corridor"}, optional
        What the 1-D law is given. ``"parabola"``: the paper's 2-D extension, the nearest
        path length along the parabolas to the sensors' obstacle points (module docstring),
        the turn scaled as the 1-D law scales it. ``"corridor"``: the certified 2-D law (for a
        controller with a certified boundary): the distance the footprint can drive along
        its heading before it can touch an echo (:func:`corridor_distance`), the turn passed
        unchanged except where a turn could sweep the footprint into an echo (below).
        Default: ``"corridor"`` for a certified controller given a footprint, else
        ``"parabola"``.

    Notes
    -----
    Readings passed in should already be held (:class:`~.sensors.RangeHold`); invalid values
    left in are ignored, and with no known reading the controller's fallback applies.

    **The certified 2-D law** (``distance="corridor"``). Forward: the 1-D certified law of the
    corridor distance (:func:`corridor_distances`, with the range error taken inside: each
    sensor's distance is what the footprint can travel before meeting any place the echo can
    come from, ranges down to ``r - e_r``; the law is handed it plus ``e_r``, so it does not
    take the error off twice; a reading below the law's stale threshold is handed over as it
    is, so the law takes the distance as 0, for the object may be in that sensor's blind zone,
    which lies in front of the footprint); an echo that cannot lie in the corridor (a box
    beside the path seen by a side sensor) does not limit the speed. With ``pending`` (the
    commands the node sent, not yet applied) the law predicts with them. The corridor is the
    nearest over the current heading and the headings the chair turns through before its yaw
    can stop if no further turn is commanded (:meth:`turn_reach`: the measured turn rate
    ``omega`` within the wheels' speed error, the pending turn commands, the yaw's lag; without
    ``omega`` anything up to the top turn rate).

    Turn: a reduced forward speed does not reduce the turn demand. The turn is limited by the
    corridors of the headings it turns toward (:data:`FAN`, every 2.5 degrees up to 90): the
    chair may turn toward a heading at ``gap / turn_time`` (:meth:`turn_time`, a rate that
    settles through the yaw lag) where ``gap`` is the angle over which every heading of the
    fan leaves the footprint, turned there, room to stop before its corridor's echo
    (:meth:`stopping_distance`) plus the front corners' travel between two fan headings
    (``sweep_radius * 2.5 deg``, 0.036 m); the echo regions lie ahead of the front edge, so a
    region the turned footprint would overlap first shows in the corridor of the fan heading
    before it (tested by sampling the regions and the turned footprints). The turn command is
    never limited below ``contact_limit / sweep_radius`` (0.024 rad/s: the front corners then
    move no faster than the contact limit), so the driver can always turn, however slowly, and
    not at all where the whole fan leaves room (the yaw's reach from the top turn rate,
    :meth:`turn_reach`, is about 40 degrees, well within the fan's 90). The
    limit acts on the command; the yaw follows with its lag. Contacts while turning are at a
    corner or lateral, outside the 1-D guarantee, and are counted as such. Backward demands
    pass unchanged.

    **When the 1-D certificate carries over** (a certified ``ASC``, see
    :func:`~assistme_study.control.certificate.certify`), for ``"corridor"``: the guarantee
    holds for an obstacle when (1) it lies in a sensor's cone, within the valid range, and is
    the object that sensor's echo comes from (the nearest in the cone), from before the assist
    region on, with the readings within the certified bounds (noise, losses, blind zone);
    (2) the chair drives straight (``omega = 0`` over the approach: the corridor distance of a
    fixed point then falls exactly by the travel, as the 1-D ``s`` does, so the law's hold
    bound applies); (3) the footprint's front edge is where it meets the obstacle. Then the
    corridor distance is at most the true distance the front edge can travel (tested against
    an independent computation), which is all the 1-D law needs. Not covered: obstacles in
    the gaps between the cones near the front edge, contacts by a side or a corner (turning
    or drifting into what no cone holds), the rear. For ``"parabola"`` the same holds for a
    face perpendicular to the heading across the front edge (the axis sensor's point lies on
    the heading, so the path length is at most its reading). :mod:`assistme_study.sim.
    contacts` classifies the contacts of simulated studies by these conditions.
    """

    controller: object
    layout: SensorLayout = SensorLayout()
    name: str = "ASC2D"
    footprint: Footprint | None = None
    distance: str | None = None

    def __post_init__(self) -> None:
        d = self.distance
        if d is None:
            d = "corridor" if (self.footprint is not None
                               and _certified_of(self.controller) is not None) else "parabola"
        if d not in DISTANCES:
            raise ParameterError(f"distance must be one of {DISTANCES}, got {self.distance!r}")
        if d == "corridor":
            if self.footprint is None:
                raise ParameterError("distance='corridor' needs the chair's footprint")
            if len(self.footprint.sensor_y) != self.layout.n_sensors:
                raise ParameterError(f"the footprint mounts {len(self.footprint.sensor_y)} "
                                     f"sensors, the layout has {self.layout.n_sensors}")
        object.__setattr__(self, "distance", d)

    @property
    def pending_steps(self) -> int:
        """The pending commands the 1-D law predicts with (0: it does not use them)."""
        return int(getattr(self.controller, "pending_steps", 0) or 0)

    def distance_to_go(self, readings, turn=None) -> np.ndarray:
        """What the 1-D law is given, per sample (see ``distance``); ``turn`` (rad, per sample,
        signed): for ``"corridor"``, the nearest corridor over the headings up to that turn
        as well (the turn's fan, :data:`FAN`)."""
        if self.distance == "parabola":
            return distance_to_go(readings, self.layout)
        r = np.asarray(readings, dtype=float)
        cb = _certified_of(self.controller)
        e_r = 0.0 if cb is None else cb.bounds.range_error
        c = nearest_distance(corridor_distances(r, self.layout, self.footprint, e_r))
        if turn is not None:
            fan = self._fan(r, turn, e_r)
            reach = FAN[None, :] <= np.abs(np.asarray(turn, dtype=float))[..., None] + 1e-12
            c = np.fmin(c, np.where(reach, fan, np.inf).min(axis=-1))
        if cb is None:
            return c
        return self._law_distance(r, c, cb)

    def _fan(self, r, turn, e_r) -> np.ndarray:
        """Nearest corridor distance (over the sensors) at each heading of :data:`FAN` in the
        direction of ``turn``, ``(..., len(FAN))`` (inf where no echo can lie in it)."""
        sign = np.sign(np.asarray(turn, dtype=float))[..., None]
        c = corridor_distances(r, self.layout, self.footprint, e_r, heading=sign * FAN)
        return np.where(np.isnan(c), np.inf, c).min(axis=-1)

    @property
    def wants_omega(self) -> bool:
        """True for the certified 2-D law: it takes the chair's measured turn rate."""
        return self.distance == "corridor" and _certified_of(self.controller) is not None

    def command_many(self, readings, v, v_d, omega_d=0.0, pending=None, omega=None):
        """Vectorised command; ``readings`` has shape ``(..., n_sensors)``.

        ``pending``: the commands sent and not yet applied, oldest first, shape ``(..., d, 2)``
        (forward speed, turn rate) or ``(..., d)`` (forward speeds), for a law that predicts
        with them. ``omega``: the chair's measured turn rate (rad/s; wheel odometry), for the
        certified 2-D law (None: anything up to the chair's top turn rate)."""
        pv = pw = None
        if pending is not None and self.pending_steps > 0:
            pv = np.asarray(pending, dtype=float)
            if pv.ndim >= 2 and pv.shape[-1] == 2 and pv.ndim == np.ndim(readings) + 1:
                pv, pw = pv[..., 0], pv[..., 1]
        kw = {} if pv is None else {"pending": pv}
        cb = _certified_of(self.controller)
        if self.distance == "parabola" or cb is None:
            s = self.distance_to_go(readings)
            return self.controller.command_many(s, v, v_d, omega_d, **kw)
        r = np.asarray(readings, dtype=float)
        shape = np.broadcast_shapes(r.shape[:-1], np.shape(v), np.shape(v_d), np.shape(omega_d))
        r = np.broadcast_to(r, shape + r.shape[-1:])
        vm = np.broadcast_to(np.asarray(v, dtype=float), shape)
        vd = np.broadcast_to(np.asarray(v_d, dtype=float), shape)
        wd = np.broadcast_to(np.asarray(omega_d, dtype=float), shape)
        fp = self.footprint
        e_r = cb.bounds.range_error
        t_turn = self.turn_time(cb)
        # the turn: toward a heading only as far as every heading on the way leaves the chair
        # room to stop before its corridor's echo, were it facing it now
        # (plus the front corners' travel between two headings of the fan)
        stop = self.stopping_distance(cb, vm, pv)
        base, fan_l, fan_r = self._corridors(r, e_r)
        fan = np.where((wd >= 0)[..., None], fan_l, fan_r)
        room = fan >= stop[..., None] + fp.sweep_radius * FAN_STEP
        free = np.cumprod(room, axis=-1).sum(axis=-1) * FAN_STEP
        # never below w_c (the front corners then move at the contact limit): the driver can
        # always turn, however slowly
        w_c = cb.contact_limit / fp.sweep_radius
        w_r = np.sign(wd) * np.minimum(np.abs(wd), np.maximum(free / t_turn, w_c))
        # the whole fan free: the demand as it is (the yaw stops well within 90 degrees)
        w_r = np.where(free >= FAN[-1] - 1e-12, wd, w_r)
        w_r = np.where(vd >= 0, w_r, wd)  # backward demands pass unchanged
        # forward: the corridor ahead and those of the headings the chair turns through before
        # its yaw can stop (the turn under way, the pending turn commands, the yaw's lag)
        left, right = self.turn_reach(cb, omega, pw, shape)
        tol = 1e-12
        c = np.fmin(base, np.where(FAN <= left[..., None] + tol, fan_l, np.inf).min(axis=-1))
        c = np.fmin(c, np.where(FAN <= right[..., None] + tol, fan_r, np.inf).min(axis=-1))
        s = self._law_distance(r, c, cb)
        v_r, _ = self.controller.command_many(s, vm, vd, 0.0, **kw)
        return np.asarray(v_r, dtype=float), w_r

    def _corridors(self, r, e_r):
        """The nearest corridor distance (over the sensors) at the current heading and at
        each heading of :data:`FAN` to the left and to the right, in one evaluation:
        ``(base (...,), left (..., len(FAN)), right (..., len(FAN)))``, inf where no echo
        can lie in it, NaN (base only) without a valid reading."""
        k = len(FAN)
        heads = np.concatenate([[0.0], FAN, -FAN])
        c = corridor_distances(r, self.layout, self.footprint, e_r, heading=heads)
        base = nearest_distance(c[..., 0, :])
        c = np.where(np.isnan(c[..., 1:, :]), np.inf, c[..., 1:, :]).min(axis=-1)
        return base, c[..., :k], c[..., k:]

    def _law_distance(self, r, c, cb):
        """The corridor distance ``c`` as the certified 1-D law takes it: plus the range error
        (the law takes it off itself); the nearest reading below the law's stale threshold
        handed over as it is (the object may be in that sensor's blind zone, which holds the
        sensor's own place on the front edge: the law takes 0)."""
        c = c + cb.bounds.range_error
        ok = valid_ranges(r, r_min=self.layout.r_min, r_max=self.layout.r_max)
        stale = np.where(ok & (r < cb.s_stale), r, np.inf).min(axis=-1)
        return np.where(np.isfinite(stale), np.fmin(stale, c), c)

    def turn_reach(self, cb, omega, pending_turn, shape):
        """The headings (rad, to the left and to the right, both >= 0) the chair turns through
        before its yaw can stop, if every turn command from now on is 0: the measured turn
        rate within its error (``2 e_v / l_w``, the wheels' speed errors over the track;
        None: up to the top turn rate), through the latency with the pending turn commands
        (None: up to the top turn rate), then the yaw's first-order decay."""
        params = cb.profile.params
        w_max = float(params.omega_max)
        e_w = 2.0 * cb.bounds.speed_error / float(params.l_w)
        if omega is None:
            hi = np.full(shape, w_max)
            lo = -hi
        else:
            w = np.broadcast_to(np.asarray(omega, dtype=float), shape)
            hi, lo = w + e_w, w - e_w
        a = math.exp(-cb.dt / yaw_time_constant(params))
        ang_hi = np.zeros(shape)
        ang_lo = np.zeros(shape)
        for i in range(cb.latency_steps):
            ang_hi = ang_hi + hi * cb.dt
            ang_lo = ang_lo + lo * cb.dt
            if pending_turn is None:
                q_hi, q_lo = w_max, -w_max
            else:
                q_hi = q_lo = np.clip(np.asarray(pending_turn)[..., i], -w_max, w_max)
            hi = a * hi + (1 - a) * q_hi
            lo = a * lo + (1 - a) * q_lo
        tail = cb.dt / (1.0 - a)
        return np.maximum(ang_hi + hi * tail, 0.0), np.maximum(-(ang_lo + lo * tail), 0.0)

    def turn_time(self, cb=None) -> float:
        """Seconds of turn the law looks ahead: four yaw time constants (a heading approached
        at ``gap / turn_time`` settles without overshoot through the yaw lag) plus the
        latency."""
        cb = cb or _certified_of(self.controller)
        tau = yaw_time_constant(cb.profile.params)
        return 4.0 * tau + cb.latency_steps * cb.dt

    @staticmethod
    def stopping_distance(cb, v_m, pending=None):
        """How far the chair travels, at most, if every command from now on is 0: through the
        latency with the pending commands (None: at top speed), then the speed's decay."""
        v = np.maximum(np.asarray(v_m, dtype=float) + cb.bounds.speed_error, 0.0)
        cols = cb.pending_columns(pending)
        dist = np.zeros_like(v)
        for i in range(cb.latency_steps):
            dist = dist + v * cb.dt
            q = cb.v_hi if cols is None else np.clip(cols[i], cb.v_lo, cb.v_hi)
            v = np.clip(cb.sigma1 * v + cb.sigma2 * q, 0.0, cb.v_hi)
        return dist + v * cb.dt / (1.0 - cb.sigma1)

    def command(self, readings, v: float, v_d: float, omega_d: float = 0.0, pending=None):
        """``(v_r, omega_r)`` for one sample of readings."""
        r = np.asarray(readings, dtype=float)[None, :]
        if self.distance == "corridor" or pending is not None:
            q = None if pending is None else np.asarray(pending, dtype=float)[None, ...]
            a, b = self.command_many(r, np.array([v]), np.array([v_d]), np.array([omega_d]),
                                     pending=q)
            return float(a[0]), float(b[0])
        s = float(distance_to_go(r, self.layout)[0])
        return self.controller.command(Observation(s, v, v_d, omega_d))
