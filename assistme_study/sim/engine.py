r"""The vectorised trial runner: chair, sensors, driver and controller, many trials at once.

Every row of the state arrays is one trial (one participant driving one condition); all rows
step together, so one control period costs a fixed number of NumPy operations whatever the
number of participants. A row that has finished is frozen. Each row draws its random numbers
from its own generator (blocks of :data:`CHUNK` steps), so a row's trial does not depend on
which other rows run beside it: the vectorised run and a loop over participants give the same
numbers, bit for bit (tested).

One control period ``dt = 1 / rate_hz`` (default 10 Hz), in this order:

1. **Sensors.** Each front ultrasonic sensor (mounted on the front edge, axes at the
   :class:`~assistme_study.control.twod.SensorLayout` angles, 45° cones) returns the nearest
   obstacle along :data:`RAYS_PER_CONE` rays spread over its cone (exact ray/rectangle
   intersection, vectorised over rows x rays x rectangles). The true ranges go through
   :class:`~assistme_study.control.measurement.RangeSensor` (noise, 1 mm resolution, dropouts,
   bad echoes; no echo beyond 2.838 m); the chair keeps the last valid reading of each sensor,
   as the authors' node did. The speed goes through
   :class:`~assistme_study.control.measurement.SpeedSensor` (encoder noise, quantisation).
2. **Driver** (:func:`driver_demand`): pure pursuit along the route, own slowing, wobble,
   lapses, reaction delay; at a goal the driver stops and dwells; after a contact the driver
   backs off.
3. **Controller**: the condition's controller exactly as on the chair, through
   ``command_many(readings, v_measured, v_d, omega_d)`` of
   :class:`~assistme_study.control.twod.ASC2D` (which wraps ``am.NA()``, ``am.RB()`` or
   ``am.ASC(...)``) or, with ``distance="nearest"``, ``command_many(nearest_reading, ...)``
   of the controller itself.
4. **Latency**: the command reaches the power module ``latency_steps`` periods later.
5. **Vehicle**: unicycle kinematics of the axle centre,
   :math:`(x, y, \theta) \mathrel{+}= (v\cos\theta, v\sin\theta, \omega)\,dt`, then the
   model's first-order speed response
   :math:`v_{k+1} = \sigma_1 v_k + \sigma_2\,\mathrm{clip}(v_r, v_\text{min}, v_\text{max})`
   with :math:`\sigma_1, \sigma_2` re-derived for ``dt`` from the same
   :class:`~assistme_study.solver.params.WheelchairParams` (``ControlTiming.plant``), and the
   turn rate a first-order lag of the same kind,
   :math:`\omega_{k+1} = a\,\omega_k + (1 - a)\,\mathrm{clip}(\omega_r, \pm\omega_\text{max})`,
   :math:`a = e^{-dt/\tau_\omega}`, with :math:`\tau_\omega` the time constant of the wheels'
   differential mode under the same parameters (:func:`yaw_time_constant`, 0.365 s for the
   paper's chair; the common mode, the speed, has 1.095 s).

**Contact.** A collision is the chair's rectangular footprint touching an obstacle (separating
axis test against every rectangle, walls included). A move that would make the footprint
overlap is not made: the chair stays where it was and stops (``v = omega = 0``), a contact
episode begins and its impact speed (the speed just before) is recorded. The driver then backs
off at :data:`RECOVER_SPEED` (the only backward driving; the task is forward-only otherwise)
until the chair is :data:`RECOVER_M` from where it touched (at most :data:`RECOVER_MAX_S`
seconds), and resumes, slowing for what is ahead for :data:`CAREFUL_S` seconds
(:data:`CAREFUL_GAIN`); a bump ends a lapse of attention. The episode lasts from the blocked
move until the back-off is over and the footprint is :data:`CLEAR_M` clear of the obstacle it
touched (logged ``contact = 1`` throughout); blocked moves within it (the command still in the
latency queue pushing forward again, scraping along the obstacle, nudging it while turning
away) make the driver back off again but do not count again. It counts once, as the log reader
counts a run of contact samples once. The controllers never change backward demands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..control.measurement import ControlTiming, RangeSensor, SpeedSensor
from ..control.sensors import nearest_distance, valid_ranges
from ..control.twod import SensorLayout

__all__ = ["Chair", "DriveSpec", "run_trials", "CHUNK", "RAYS_PER_CONE", "LOG_COLUMNS",
           "yaw_time_constant", "TURN_TAU_S"]

#: Steps of random numbers drawn per row at a time.
CHUNK = 256
#: Finished rows are dropped from the arrays every this many steps (they cost nothing after).
DROP_EVERY = 16
#: Rays per sensor cone: its axis and its two edges (a 0.5 m box is always hit by one of them
#: within 1.2 m of the sensor; further away a box between two rays is missed, an
#: approximation of the echo of the nearest object in the cone).
RAYS_PER_CONE = 3
#: Back-off after a contact: the driver reverses at ``RECOVER_SPEED`` (m/s) until the chair is
#: ``RECOVER_M`` (m) from where it touched, for at most ``RECOVER_MAX_S`` (s). A fixed second
#: of reversing (the rule before) moved the chair 2 cm on average -- the speed's 1.1 s lag
#: barely lets it start -- so the chair stayed against the obstacle and touched it again.
#: 0.2 m is our choice: clear of the obstacle by more than the footprint's sweep in the first
#: tenth of a radian of a turn.
RECOVER_M = 0.2
RECOVER_MAX_S = 5.0
RECOVER_SPEED = -0.12
#: A contact episode ends when the chair is this far (m) clear of the obstacle it touched
#: (and the back-off is over): scraping along a box, or nudging it again while turning away,
#: is one collision, as an observer counts "obstacles hit". Counted as separate bumps, a
#: driver scraping along a box was 11 collisions in 44 s (at impact speeds down to 0.0 m/s).
#: 0.1 m is our choice: a hand's width.
CLEAR_M = 0.1
#: After a contact the driver slows for what is ahead with at least this gain (1/s), for this
#: long (s): having just bumped into something, everyone looks.
CAREFUL_GAIN, CAREFUL_S = 1.5, 5.0
#: Forward demand approaching a stop: at most ``_STOP_V0 + _STOP_GAIN * distance``.
_STOP_V0, _STOP_GAIN = 0.06, 0.8
#: A waypoint on the way is passed within this distance (or once the chair is level with it).
_PASS_R = 0.4
#: Heading error (rad) beyond which the driver turns on the spot instead of driving on.
_SPIN_ALPHA = math.radians(55.0)
_SPIN_EXIT = math.radians(15.0)


def yaw_time_constant(params=None) -> float:
    r"""Time constant (s) of the turn rate's response: the wheels' differential mode.

    The longitudinal model (spec §1-2) is the wheels' common mode,
    :math:`\dot v = -v/\tau_v + \ldots` with :math:`1/\tau_v = (c + k_p e)/(a + b)`
    (:math:`\sigma_1 = 1 - \Delta t/\tau_v`); the same two wheel equations give the
    differential mode (the turn rate) :math:`1/\tau_\omega = (c + k_p e)/(a - b)`, i.e.
    :math:`-(\xi_1 - \xi_2) + k_p(\xi_4 - \xi_5)`. For the paper's chair
    :math:`\tau_v` = 1.095 s and :math:`\tau_\omega` = 0.365 s: the chair's yaw follows a
    request three times faster than its speed.

    Examples
    --------
    >>> round(yaw_time_constant(), 4)
    0.3652
    """
    from ..control.twod import yaw_time_constant as _yaw  # the certified 2-D law's as well

    return _yaw(params)


#: The paper's chair's turn-rate time constant (:func:`yaw_time_constant`), s.
TURN_TAU_S = yaw_time_constant()
#: Per-sample log columns (after participant, condition, trial).
LOG_COLUMNS = ("t_s", "contact", "x_m", "y_m", "heading_rad", "v_mps", "omega_radps",
               "vd_mps", "omegad_radps", "vr_mps", "omegar_radps")


@dataclass(frozen=True)
class Chair:
    """The chair's footprint and sensor mounting, relative to the drive-axle centre.

    Defaults: a mid-size rear-wheel-drive power chair, 1.05 m long (0.30 m behind the axle,
    0.75 m in front, footrests included) and 0.65 m wide (0.55 m between the drive wheels plus
    the tyres); the three front sensors on the front edge, 0.25 m apart. ``sensor_y``
    (m, to the left) places the sensors across the front edge explicitly, one per sensor of
    ``layout`` (default: ``sensor_spacing`` times the axis angle / 45 degrees, clipped to one
    spacing).
    """

    rear: float = 0.30
    front: float = 0.75
    half_width: float = 0.325
    sensor_spacing: float = 0.25
    layout: SensorLayout = SensorLayout()
    sensor_y: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.sensor_y is not None:
            y = tuple(float(t) for t in self.sensor_y)
            if len(y) != self.layout.n_sensors or not all(
                    math.isfinite(t) and abs(t) <= self.half_width for t in y):
                from ..errors import ParameterError

                raise ParameterError(f"sensor_y must give one offset within the half width "
                                     f"{self.half_width} m per sensor "
                                     f"({self.layout.n_sensors}), got {self.sensor_y!r}")
            object.__setattr__(self, "sensor_y", y)

    def footprint(self):
        """The footprint and sensor mounting as the certified 2-D law takes them
        (:class:`~assistme_study.control.twod.Footprint`)."""
        from ..control.twod import Footprint

        pos, _ = self.sensor_mounts()
        return Footprint(front=self.front, rear=self.rear, half_width=self.half_width,
                         sensor_y=tuple(float(y) for y in pos[:, 1]),
                         sensor_x=float(pos[0, 0]))

    def sensor_mounts(self) -> tuple[np.ndarray, np.ndarray]:
        """Sensor positions ``(n, 2)`` in the chair frame and their axis angles (rad)."""
        a = np.deg2rad(np.asarray(self.layout.angles_deg))
        if self.sensor_y is not None:
            return np.column_stack([np.full(a.size, self.front), self.sensor_y]), a
        y = np.clip(np.asarray(self.layout.angles_deg) / 45.0, -1, 1) * self.sensor_spacing
        pos = np.column_stack([np.full(a.size, self.front), y])
        return pos, a


@dataclass(frozen=True)
class DriveSpec:
    """Everything a batch of trials shares: timing, sensors, plant, chair."""

    timing: ControlTiming
    range_sensor: RangeSensor
    speed_sensor: SpeedSensor
    chair: Chair
    sigma1: float
    sigma2: float
    v_min: float
    v_max: float
    omega_max: float
    max_time_s: float
    distance: str = "2d"
    turn_tau_s: float = TURN_TAU_S


class _Draws:
    """A ``Generator``-like view of one step's pre-drawn numbers, for the sensor models."""

    __slots__ = ("z", "u")

    def __init__(self, z: np.ndarray, u: np.ndarray):
        self.z, self.u = z, u

    def normal(self, loc=0.0, scale=1.0, size=None):
        if size is not None and tuple(np.atleast_1d(size)) != self.z.shape:
            raise ValueError(f"expected size {self.z.shape}, got {size}")
        return loc + scale * self.z

    def random(self, size=None):
        if size is not None and tuple(np.atleast_1d(size)) != self.u.shape:
            raise ValueError(f"expected size {self.u.shape}, got {size}")
        return self.u


def _clip(a, lo, hi):
    """``np.clip`` for arrays, without its dispatch overhead (the same floats)."""
    return np.minimum(np.maximum(a, lo), hi)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _split_rects(rects: np.ndarray, size) -> tuple[np.ndarray, np.ndarray]:
    """The rectangles strictly inside the arena (the walls are handled in closed form)."""
    w, h = size
    inside = (rects[:, 0] >= 0) & (rects[:, 1] >= 0) & (rects[:, 2] <= w) & (rects[:, 3] <= h)
    return rects[inside], np.flatnonzero(inside)


def ray_cast(ox, oy, dx, dy, rects: np.ndarray, *, arena=None) -> np.ndarray:
    """Distance along each ray ``(o, d)`` (unit ``d``) to the nearest rectangle; inf if none.

    ``ox, oy, dx, dy`` broadcast to one shape ``(...)``; ``rects`` is ``(m, 4)`` (slab
    method). With ``arena = (width, height)`` the rays start inside that box and its walls
    count as well (the distance to the box's boundary, in closed form).
    """
    tiny = 1e-12
    dx = np.where(np.abs(dx) < tiny, tiny, dx)
    dy = np.where(np.abs(dy) < tiny, tiny, dy)
    ix = 1.0 / dx
    iy = 1.0 / dy
    out = None
    if arena is not None:
        tw = np.where(dx > 0, (arena[0] - ox) * ix, -ox * ix)
        th = np.where(dy > 0, (arena[1] - oy) * iy, -oy * iy)
        out = np.maximum(np.minimum(tw, th), 0.0)
    if rects.shape[0]:
        # in single precision (sub-micrometre here), the rectangles along the first axis:
        # NumPy's reductions over a short last axis cost ten times more than the arithmetic
        f = np.float32
        r = np.asarray(rects, dtype=f).T.reshape((4, -1) + (1,) * np.ndim(ix))
        ix = ix.astype(f)
        iy = iy.astype(f)
        ox = np.asarray(ox, dtype=f)
        oy = np.asarray(oy, dtype=f)
        tx1 = (r[0] - ox) * ix
        tx2 = (r[2] - ox) * ix
        ty1 = (r[1] - oy) * iy
        ty2 = (r[3] - oy) * iy
        t_in = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
        t_out = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
        t = np.where((t_out >= t_in) & (t_out > 0), np.maximum(t_in, 0.0), np.inf)
        t = t.min(axis=0).astype(float)
        out = t if out is None else np.minimum(out, t)
    return out if out is not None else np.full(np.shape(ox), np.inf)


def footprint_overlap(x, y, th, chair: Chair, rects: np.ndarray) -> np.ndarray:
    """Boolean ``(n, m)``: does the footprint at axle pose ``(x, y, th)`` overlap rectangle j.

    A separating-axis test of two rectangles (the footprint and the obstacle): they overlap
    unless one of the four axes (the obstacle's two, the footprint's two) separates them.
    """
    th = np.asarray(th, dtype=float)
    return _overlap_t(np.asarray(x, dtype=float), np.asarray(y, dtype=float), th, chair,
                      _rect_columns(rects)).T


def _rect_columns(rects: np.ndarray) -> tuple[np.ndarray, ...]:
    """Half sizes and centres of ``rects`` as ``(m, 1)`` columns (for :func:`_overlap_t`)."""
    rects = np.asarray(rects, dtype=float)
    return (0.5 * (rects[:, 2] - rects[:, 0])[:, None], 0.5 * (rects[:, 3] - rects[:, 1])[:, None],
            0.5 * (rects[:, 0] + rects[:, 2])[:, None], 0.5 * (rects[:, 1] + rects[:, 3])[:, None])


def _overlap_t(x, y, th, chair: Chair, cols) -> np.ndarray:
    """:func:`footprint_overlap` transposed, ``(m, n)``, the rectangles as :func:`_rect_columns`
    (the same separating-axis test; rectangles first, so that reductions over them are fast)."""
    c, s = np.cos(th), np.sin(th)
    hl = 0.5 * (chair.front + chair.rear)
    off = 0.5 * (chair.front - chair.rear)
    hw = chair.half_width
    bx, by, mx, my = cols
    dx = mx - (x + off * c)
    dy = my - (y + off * s)
    ac, as_ = np.abs(c), np.abs(s)
    sep = (np.abs(dx) >= bx + (hl * ac + hw * as_))
    sep |= (np.abs(dy) >= by + (hl * as_ + hw * ac))
    sep |= (np.abs(dx * c + dy * s) >= hl + bx * ac + by * as_)
    sep |= (np.abs(-dx * s + dy * c) >= hw + bx * as_ + by * ac)
    return ~sep


@dataclass(frozen=True)
class _Plan:
    """How the runner evaluates the controllers each period (the same numbers, less work).

    ``passthrough[j]``: controller ``j`` is NA (its command is the demand). ``shared``: every
    other controller sees the same distance (all :class:`~assistme_study.control.twod.ASC2D`
    with one layout, or all fed the nearest held reading), so it is computed once for all rows
    by ``distance`` and each row's 1-D controller ``inner[j]`` runs on its share.
    """

    passthrough: tuple
    shared: bool
    inner: tuple
    distance: object
    pending: tuple = ()   # per controller: does it predict with its pending commands
    omega: tuple = ()     # per controller: does it take the measured turn rate


def _controller_plan(controllers, distance: str) -> _Plan:
    from ..control.controllers import NA
    from ..control.twod import ASC2D, distance_to_go

    def is_na(c):
        inner = c.controller if isinstance(c, ASC2D) else c
        return type(inner) is NA

    passthrough = tuple(is_na(c) for c in controllers)
    pending = tuple(getattr(c, "pending_steps", 0) > 0 for c in controllers)
    omega = tuple(bool(getattr(c, "wants_omega", False)) for c in controllers)
    rest = [c for c, p in zip(controllers, passthrough, strict=True) if not p]
    if distance == "2d":
        layouts = {c.layout for c in rest if isinstance(c, ASC2D)}
        if (all(isinstance(c, ASC2D) and c.distance == "parabola" for c in rest)
                and len(layouts) <= 1):
            lay = layouts.pop() if layouts else None
            inner = tuple(c.controller if isinstance(c, ASC2D) else c for c in controllers)
            return _Plan(passthrough, bool(rest),
                         inner, lambda h, lay=lay: distance_to_go(h, lay), pending, omega)
        return _Plan(passthrough, False, tuple(controllers), None, pending, omega)
    return _Plan(passthrough, bool(rest), tuple(controllers), nearest_distance, pending, omega)


@dataclass
class Trials:
    """Outcome of :func:`run_trials` for ``n`` rows (plain arrays, the runner's raw output)."""

    n_steps: np.ndarray        # samples - 1 per row (time = n_steps * dt)
    completed: np.ndarray      # bool
    collisions: np.ndarray     # int
    reduced_share: np.ndarray  # share of samples with v_r < v_d
    contacts: list             # (row, step, x, y, impact speed, rect index)
    log: list                  # per row: ndarray (n_samples, len(LOG_COLUMNS))
    inputs: list | None = None  # per row, with record_inputs: (n_samples, n_sensors + 1),
    #                             the raw range readings and the measured speed per sample


def run_trials(spec: DriveSpec, circuit, traits: dict[str, np.ndarray], controllers,
               rows_of: list[np.ndarray], seeds: list, progress=None,
               record_inputs: bool = False, keep_log: bool = True) -> Trials:
    """Run ``n`` trials together.

    Parameters
    ----------
    spec : DriveSpec
    circuit : Circuit
    traits : dict of ndarray (n,)
        Per-row driver traits (see :mod:`.pool`), already adjusted for practice.
    controllers : sequence
        The controllers; ``rows_of[j]`` are the rows driven with ``controllers[j]``.
    seeds : list of numpy.random.SeedSequence, one per row
    progress : callable, optional
        Called as ``progress(rows_done, n)`` every :data:`CHUNK` steps.
    record_inputs : bool
        Also return what the controllers were given: per row and sample the raw range readings
        (before the hold) and the measured speed (:attr:`Trials.inputs`).
    keep_log : bool
        Keep every sample (:attr:`Trials.log`); False: the outcomes only (``log`` empty), for
        studies too large to hold their samples in memory. The outcomes are the same.
    """
    n = len(seeds)
    dt = spec.timing.dt
    rects = circuit.rects
    pts, kind = circuit.route()
    n_wp = len(pts)
    stop_r = np.where(kind == 1, circuit.goal_radius, circuit.home_radius)
    gens = [np.random.default_rng(s) for s in seeds]
    chair = spec.chair
    mount, axis = chair.sensor_mounts()
    n_s = axis.size
    half = math.radians(chair.layout.beam_deg) / 2
    ray_off = np.linspace(-half, half, RAYS_PER_CONE)
    ray_ang = (axis[:, None] + ray_off[None, :]).ravel()        # (n_s * K,)
    # rays along the first axis (R = n_s * K rays, then the rows): per-ray columns
    ray_mx = np.repeat(mount[:, 0], RAYS_PER_CONE)[:, None]
    ray_my = np.repeat(mount[:, 1], RAYS_PER_CONE)[:, None]
    ray_ca = np.cos(ray_ang)[:, None]
    ray_sa = np.sin(ray_ang)[:, None]
    eye = np.flatnonzero(np.abs(ray_ang) <= half + 1e-9)          # the driver's own view
    nz, nu = n_s + 3, n_s + 1

    tr = {k: np.asarray(v, dtype=float) for k, v in traits.items()}
    react = np.rint(tr["reaction_s"] / dt).astype(int)
    hist_len = int(react.max()) + 1
    lat = spec.timing.latency_steps
    ou_a = np.exp(-dt / tr["noise_tau_s"])
    ou_b = np.sqrt(1 - ou_a**2)
    w_turn = tr["turn_speed"] * spec.omega_max
    spin_gain = 1.5 / (1.0 + 2.0 * tr["reaction_s"])
    p_lapse = tr["lapse_per_min"] / 60.0 * dt
    turn_a = math.exp(-dt / spec.turn_tau_s)
    # the driver lets go when the chair would coast to the point: the lag's coasting
    # distance per unit speed, plus the reaction time and the command latency
    coast_s = dt * spec.sigma1 / (1.0 - spec.sigma1) + tr["reaction_s"] + lat * dt

    x = np.full(n, circuit.start[0])
    y = np.full(n, circuit.start[1])
    th = np.full(n, circuit.start[2])
    v = np.zeros(n)
    w = np.zeros(n)
    held = np.full((n, n_s), np.nan)
    wp = np.zeros(n, dtype=int)
    dwell = np.zeros(n)            # remaining dwell (s); > 0 while at a stop
    at_stop = np.zeros(n, dtype=bool)
    spinning = np.zeros(n, dtype=bool)
    recover = np.zeros(n)          # remaining back-off time (s); > 0 while backing off
    rec_x = np.zeros(n)            # where the back-off started
    rec_y = np.zeros(n)
    careful = np.zeros(n)
    lapse = np.zeros(n)
    lapse_vd = np.zeros(n)
    lapse_wd = np.zeros(n)
    ou_v = np.zeros(n)
    ou_w = np.zeros(n)
    hist = np.zeros((n, hist_len, 2))
    cmdq = np.zeros((n, lat + 1, 2))
    ep_rect = np.full(n, -1)            # the obstacle of the current contact episode
    done = np.zeros(n, dtype=bool)
    completed = np.zeros(n, dtype=bool)
    n_steps = np.zeros(n, dtype=int)
    collisions = np.zeros(n, dtype=int)
    reduced = np.zeros(n, dtype=int)
    contacts: list = []
    n_all = n
    rows = np.arange(n)
    ids = np.arange(n)                    # original row of each active row
    cond_of = np.zeros(n, dtype=int)
    for ci, idx in enumerate(rows_of):
        cond_of[idx] = ci
    max_steps = int(math.ceil(spec.max_time_s / dt))
    chunks: list[list] = []  # [row ids, log segment, steps it holds]
    rec_in: list = []
    buf = None
    seg0 = 0
    zbuf = ubuf = None
    rect_cols = _rect_columns(rects)
    grown = Chair(rear=chair.rear + CLEAR_M, front=chair.front + CLEAR_M,
                  half_width=chair.half_width + CLEAR_M)
    inner, inner_r = _split_rects(rects, circuit.size)
    inner = inner.astype(np.float32)  # ray_cast works in single precision: convert once
    arena = circuit.size
    plan = _controller_plan(controllers, spec.distance)
    # the route's segments, per waypoint index: from P (the previous waypoint, or the start)
    # to Q = pts[wp], and on to R = pts[wp + 1] (the same arithmetic as per row, done once)
    tab_P = np.vstack([np.array(circuit.start[:2])[None, :], pts[:-1]])
    seg = pts - tab_P
    tab_len = np.hypot(seg[:, 0], seg[:, 1])
    tab_u = seg / np.maximum(tab_len, 1e-9)[:, None]
    nseg = pts[np.minimum(np.arange(n_wp) + 1, n_wp - 1)] - pts
    tab_nlen = np.hypot(nseg[:, 0], nseg[:, 1])
    tab_nu = nseg / np.maximum(tab_nlen, 1e-9)[:, None]

    for k in range(max_steps + 1):
        j = k % CHUNK
        if (j == 0 or k % DROP_EVERY == 0) and done.any():
            # drop the finished rows: every array is per active row
            keep = ~done
            (x, y, th, v, w, held, wp, dwell, at_stop, spinning, recover, rec_x, rec_y,
             careful, lapse, lapse_vd, lapse_wd, ou_v, ou_w, hist, cmdq, ep_rect, done,
             react, ou_a, ou_b, w_turn, spin_gain, p_lapse, coast_s, cond_of, ids) = (
                a[keep] for a in (
                    x, y, th, v, w, held, wp, dwell, at_stop, spinning, recover, rec_x, rec_y,
                    careful, lapse, lapse_vd, lapse_wd, ou_v, ou_w, hist, cmdq, ep_rect,
                    done, react, ou_a, ou_b, w_turn, spin_gain, p_lapse, coast_s, cond_of, ids))
            tr = {t: a[keep] for t, a in tr.items()}
            gens = [g for g, kp in zip(gens, keep, strict=True) if kp]
            n = int(keep.sum())
            rows = np.arange(n)
            rows_of = [np.flatnonzero(cond_of == ci) for ci in range(len(controllers))]
            if j != 0:  # the rest of this block: the kept rows' numbers, a new log segment
                zbuf, ubuf = zbuf[keep], ubuf[keep]
                if keep_log:
                    buf = np.full((n, CHUNK - j, len(LOG_COLUMNS)), np.nan)
                    chunks[-1][2] = k - seg0  # the old segment holds steps seg0 .. k - 1
                    seg0 = k
                    chunks.append([ids, buf, CHUNK - j])
        if j == 0:
            zbuf = np.stack([g.standard_normal((CHUNK, nz)) for g in gens])
            ubuf = np.stack([g.random((CHUNK, nu)) for g in gens])
            if keep_log:
                buf = np.full((n, CHUNK, len(LOG_COLUMNS)), np.nan)
                seg0 = k
                chunks.append([ids, buf, CHUNK])
        z = zbuf[:, j]
        u = ubuf[:, j]
        c, s = np.cos(th), np.sin(th)
        # 1. sensors ------------------------------------------------------------------
        ox = x + ray_mx * c - ray_my * s                              # (R, n)
        oy = y + ray_mx * s + ray_my * c
        # the rays' directions cos(th + a), sin(th + a) by the angle-sum formulas
        dist = ray_cast(ox, oy, ray_ca * c - ray_sa * s, ray_sa * c + ray_ca * s, inner,
                        arena=arena)                                  # (R, n)
        true_r = dist.reshape(n_s, RAYS_PER_CONE, n).min(axis=1).T    # (n, n_s)
        free_ahead = dist[eye].min(axis=0)
        r = spec.range_sensor.measure(true_r, _Draws(z[:, :n_s], u[:, :n_s]))
        ok = valid_ranges(r, r_min=spec.range_sensor.r_min, r_max=spec.range_sensor.r_max)
        held = np.where(ok, r, held)
        v_meas = spec.speed_sensor.measure(v, _Draws(z[:, n_s], u[:, 0]))
        if record_inputs:
            rec_in.append((ids, np.column_stack([r, v_meas])))
        # 2. driver -------------------------------------------------------------------
        P = tab_P[wp]
        Q = pts[wp]
        seg_len = tab_len[wp]
        useg = tab_u[wp]
        proj = _clip((x - P[:, 0]) * useg[:, 0] + (y - P[:, 1]) * useg[:, 1], 0.0, seg_len)
        d_q = np.hypot(Q[:, 0] - x, Q[:, 1] - y)
        is_stop = kind[wp] > 0
        # arrival at a stop: dwell
        # (the driver releases the joystick when the chair would coast to the point)
        arrive = ~done & ~at_stop & is_stop & (d_q <= np.maximum(stop_r[wp],
                                                                  np.abs(v) * coast_s))
        at_stop |= arrive
        dwell = np.where(arrive, tr["dwell_s"], dwell)
        # passing a waypoint
        passed = ~done & ~is_stop & ((d_q < _PASS_R) | (proj >= seg_len - 1e-9))
        # the carrot: lookahead along the route, spilling into the next segment (not past a
        # stop)
        ahead = proj + tr["lookahead_m"]
        beyond = ahead >= seg_len
        nlen = tab_nlen[wp]
        spill = np.where(is_stop, 0.0, np.minimum(ahead - seg_len, nlen))
        nu_ = tab_nu[wp]
        cx = np.where(beyond, Q[:, 0] + spill * nu_[:, 0], P[:, 0] + ahead * useg[:, 0])
        cy = np.where(beyond, Q[:, 1] + spill * nu_[:, 1], P[:, 1] + ahead * useg[:, 1])
        alpha = _wrap(np.arctan2(cy - y, cx - x) - th)
        l_c = np.maximum(np.hypot(cx - x, cy - y), 0.75 * tr["lookahead_m"])
        # a row that has just passed a waypoint steers for the next one from the next period
        wp = np.where(passed, np.minimum(wp + 1, n_wp - 1), wp)
        # turn on the spot beyond _SPIN_ALPHA, until the heading error is below _SPIN_EXIT
        spinning = np.where(spinning, np.abs(alpha) > _SPIN_EXIT, np.abs(alpha) > _SPIN_ALPHA)
        spin = spinning
        vd = tr["v_pref"] * _clip(np.cos(alpha), 0.0, 1.0) ** 2
        # own slowing; for CAREFUL_S after a contact everyone slows as a cautious driver
        gain = np.where(careful > 0, np.maximum(tr["caution"], CAREFUL_GAIN), tr["caution"])
        vd = np.minimum(vd, gain * np.maximum(free_ahead - 0.05, 0.0)
                        + np.where(gain > 0, 0.0, np.inf))
        vd = np.where(is_stop, np.minimum(vd, _STOP_V0 + _STOP_GAIN * d_q), vd)
        wd = _clip(2.0 * tr["v_pref"] * np.sin(alpha) / l_c, -w_turn, w_turn)
        vd = np.where(spin, 0.0, vd)
        # on the spot: proportional to the heading error, with a gain a driver with this
        # reaction time can hold without overshooting (1.5 / (1 + 2 * reaction) per second)
        wd = np.where(spin, np.sign(alpha) * np.minimum(w_turn, np.abs(alpha) * spin_gain), wd)
        ou_v = ou_a * ou_v + ou_b * tr["speed_noise"] * z[:, n_s + 1]
        ou_w = ou_a * ou_w + ou_b * tr["steer_noise"] * z[:, n_s + 2]
        vd = _clip(vd * (1.0 + ou_v), 0.0, spec.v_max)
        wd = _clip(wd + ou_w, -spec.omega_max, spec.omega_max)
        vd = np.where(at_stop, 0.0, vd)
        wd = np.where(at_stop, 0.0, wd)
        # lapses: the demand of the lapse's first sample is held
        start_lapse = (lapse <= 0) & (u[:, n_s] < p_lapse) & ~at_stop
        lapse_vd = np.where(start_lapse, vd, lapse_vd)
        lapse_wd = np.where(start_lapse, wd, lapse_wd)
        lapse = np.where(start_lapse, tr["lapse_s"], lapse)
        in_lapse = lapse > 0
        vd = np.where(in_lapse, lapse_vd, vd)
        wd = np.where(in_lapse, lapse_wd, wd)
        lapse = np.maximum(lapse - dt, 0.0)
        # reaction delay
        hist[:, k % hist_len, 0] = vd
        hist[:, k % hist_len, 1] = wd
        slot = (k - np.minimum(react, k)) % hist_len
        vd = hist[rows, slot, 0]
        wd = hist[rows, slot, 1]
        # back-off after a contact (a reflex, not delayed): until RECOVER_M from the contact
        rec = recover > 0
        if rec.any():
            rec &= np.hypot(x - rec_x, y - rec_y) < RECOVER_M
        vd = np.where(rec, RECOVER_SPEED, vd)
        wd = np.where(rec, 0.0, wd)
        recover = np.where(rec, np.maximum(recover - dt, 0.0), 0.0)
        # 3. controller ---------------------------------------------------------------
        vr = np.empty(n)
        wr = np.empty(n)
        s_all = plan.distance(held) if plan.shared else None
        # the commands sent in the last `lat` periods, not yet applied, oldest first
        # (n, lat, 2): for a law that predicts with them, as the chair's node can
        pend_slots = [(k - lat + i) % (lat + 1) for i in range(lat)]
        for ci, (ctrl, idx) in enumerate(zip(controllers, rows_of, strict=True)):
            if idx.size == 0:
                continue
            if plan.passthrough[ci]:  # NA: the demand unchanged (what NA.command_many gives)
                vr[idx] = vd[idx]
                wr[idx] = wd[idx]
                continue
            kw = {}
            if plan.pending[ci]:  # ASC2D takes (speed, turn) pairs, a 1-D law the speeds
                q = cmdq[idx][:, pend_slots, :]
                kw = {"pending": q if spec.distance == "2d" and s_all is None else q[..., 0]}
            if plan.omega[ci]:  # the chair's turn rate (odometry; exact here, the law allows
                kw["omega"] = w[idx]  # for the wheels' speed error itself)
            if s_all is not None:
                a, b = plan.inner[ci].command_many(s_all[idx], v_meas[idx], vd[idx], wd[idx],
                                                   **kw)
            elif spec.distance == "2d":
                a, b = ctrl.command_many(held[idx], v_meas[idx], vd[idx], wd[idx], **kw)
            else:
                a, b = ctrl.command_many(nearest_distance(held[idx]), v_meas[idx], vd[idx],
                                         wd[idx], **kw)
            vr[idx] = a
            wr[idx] = b
        # 4. latency ------------------------------------------------------------------
        cmdq[:, k % (lat + 1), 0] = vr
        cmdq[:, k % (lat + 1), 1] = wr
        qs = (k - min(lat, k)) % (lat + 1) if k >= lat else None
        va = cmdq[:, qs, 0] if qs is not None else np.zeros(n)
        wa = cmdq[:, qs, 1] if qs is not None else np.zeros(n)
        # log this sample (state at time k, the demand and command computed from it)
        live = ~done
        contact_now = np.zeros(n, dtype=bool)
        # 5. vehicle ------------------------------------------------------------------
        nx = x + v * c * dt
        ny = y + v * s * dt
        nth = th + w * dt
        moving = live & ((v != 0) | (w != 0))
        if moving.any():
            ov = _overlap_t(nx, ny, nth, chair, rect_cols) & moving   # (m, n)
            contact_now = ov.any(axis=0)
        # one episode: from the first blocked move until the chair has backed off and is
        # CLEAR_M clear of that obstacle; touching it (or another) again before is the same
        # collision, but every blocked move makes the driver back off again
        in_ep = ep_rect >= 0
        near = np.zeros(n, dtype=bool)
        if in_ep.any():
            ie = np.flatnonzero(in_ep)
            cols = tuple(col[ep_rect[ie], 0][None, :] for col in rect_cols)
            near[ie] = _overlap_t(x[ie], y[ie], th[ie], grown, cols)[0]
        new_ep = contact_now & ~in_ep
        if new_ep.any():
            hit_rect = np.argmax(ov, axis=0)
            for i in np.flatnonzero(new_ep):
                contacts.append((int(ids[i]), k, float(x[i]), float(y[i]), float(abs(v[i])),
                                 int(hit_rect[i])))
            ep_rect = np.where(new_ep, hit_rect, ep_rect)
        collisions[ids] += new_ep
        rearm = contact_now & ~(recover > 0)
        recover = np.where(rearm, RECOVER_MAX_S, recover)
        rec_x = np.where(rearm, x, rec_x)
        rec_y = np.where(rearm, y, rec_y)
        careful = np.where(contact_now, CAREFUL_S, np.maximum(careful - dt, 0.0))
        lapse = np.where(contact_now, 0.0, lapse)  # a bump ends a lapse
        episode = contact_now | (recover > 0) | near
        ep_rect = np.where(live & ~episode, -1, ep_rect)
        if keep_log:
            bj = buf[:, k - seg0]
            bj[:, 0] = k * dt
            bj[:, 1] = episode
            for col, val in enumerate((x, y, th, v, w, vd, wd, vr, wr), start=2):
                bj[:, col] = val
        reduced[ids] += live & (vd > 0) & (vr < vd - 1e-9)
        step = live & ~contact_now
        x = np.where(step, nx, x)
        y = np.where(step, ny, y)
        th = np.where(step, nth, th)
        v_next = spec.sigma1 * v + spec.sigma2 * _clip(va, spec.v_min, spec.v_max)
        w_next = turn_a * w + (1.0 - turn_a) * _clip(wa, -spec.omega_max, spec.omega_max)
        v = np.where(live, np.where(contact_now, 0.0, v_next), v)
        w = np.where(live, np.where(contact_now, 0.0, w_next), w)
        # dwell and the end of the task
        dwell = np.where(live & at_stop, dwell - dt, dwell)
        leave = live & at_stop & (dwell <= 1e-9)
        finished = leave & (wp == n_wp - 1)
        at_stop &= ~leave
        wp = np.where(leave & ~finished, wp + 1, wp)
        completed[ids[finished]] = True
        newly_done = finished | (live & (k == max_steps))
        n_steps[ids[newly_done]] = k
        done |= newly_done
        if progress is not None and (j == CHUNK - 1 or done.all()):
            progress(n_all - n + int(done.sum()), n_all)
        if done.all():
            break
    pieces: list[list[np.ndarray]] = [[] for _ in range(n_all)]
    for cid, cbuf, used in chunks:
        for local, i in enumerate(cid):
            pieces[i].append(cbuf[local, :used])
    log = []
    for i in range(n_all if keep_log else 0):
        m = n_steps[i] + 1
        log.append(np.concatenate(pieces[i])[:m].copy())
    inputs = None
    if record_inputs:
        per: list[list[np.ndarray]] = [[] for _ in range(n_all)]
        for cid, arr in rec_in:
            for local, i in enumerate(cid):
                per[i].append(arr[local])
        inputs = [np.array(per[i][: n_steps[i] + 1]) for i in range(n_all)]
    share = reduced / (n_steps + 1)
    return Trials(n_steps=n_steps, completed=completed, collisions=collisions,
                  reduced_share=share, contacts=contacts, log=log, inputs=inputs)
