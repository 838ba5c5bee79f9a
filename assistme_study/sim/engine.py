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
2. **Driver** (:func:`_steer`, :func:`_demand`, :func:`_lapse_and_react`,
   :func:`_back_off`): pure pursuit along the route, own slowing, wobble,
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
from .geometry import (  # noqa: F401 (footprint_overlap: imported from here)
    Chair,
    _overlap_t,
    _rect_columns,
    _split_rects,
    footprint_overlap,
    ray_cast,
)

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
    gens = [np.random.default_rng(s) for s in seeds]
    rays = _sensor_rays(spec.chair)
    route = _route_tables(circuit)
    scene = _scene(circuit, spec.chair)
    plan = _controller_plan(controllers, spec.distance)
    st = _Rows(spec, circuit, traits, gens, rows_of, rays.n_s)
    out = _Outcome(n)
    log = _Log(keep_log)
    nz, nu = rays.n_s + 3, rays.n_s + 1
    turn_a = math.exp(-dt / spec.turn_tau_s)
    max_steps = int(math.ceil(spec.max_time_s / dt))
    zbuf = ubuf = None
    for k in range(max_steps + 1):
        j = k % CHUNK
        if (j == 0 or k % DROP_EVERY == 0) and st.done.any():
            # drop the finished rows: every array is per active row
            keep = ~st.done
            st.drop(keep, len(controllers))
            if j != 0:  # the rest of this block: the kept rows' numbers, a new log segment
                zbuf, ubuf = zbuf[keep], ubuf[keep]
                log.split(st.ids, st.n, j, k)
        if j == 0:
            zbuf = np.stack([g.standard_normal((CHUNK, nz)) for g in st.gens])
            ubuf = np.stack([g.random((CHUNK, nu)) for g in st.gens])
            log.block(st.ids, st.n, k)
        z = zbuf[:, j]
        u = ubuf[:, j]
        c, s = np.cos(st.th), np.sin(st.th)
        # 1. sensors ------------------------------------------------------------------
        r, v_meas, free_ahead = _sense(spec, rays, scene, st, c, s, z, u)
        if record_inputs:
            out.rec_in.append((st.ids, np.column_stack([r, v_meas])))
        # 2. driver -------------------------------------------------------------------
        alpha, l_c, d_q, is_stop = _steer(route, st)
        vd, wd = _demand(spec, st, alpha, l_c, d_q, is_stop, free_ahead, z[:, rays.n_s + 1:])
        vd, wd = _lapse_and_react(st, vd, wd, u[:, rays.n_s], k, dt)
        vd, wd = _back_off(st, vd, wd, dt)
        # 3. controller ---------------------------------------------------------------
        vr, wr = _control(spec, plan, controllers, st, v_meas, vd, wd, k)
        # 4. latency ------------------------------------------------------------------
        va, wa = _latency(spec, st, vr, wr, k)
        # log this sample (state at time k, the demand and command computed from it)
        live = ~st.done
        # 5. vehicle ------------------------------------------------------------------
        nx = st.x + st.v * c * dt
        ny = st.y + st.v * s * dt
        nth = st.th + st.w * dt
        contact_now, episode = _contact(spec, scene, st, out, nx, ny, nth, live, k)
        if log.keep:
            log.sample(k, dt, episode, (st.x, st.y, st.th, st.v, st.w, vd, wd, vr, wr))
        out.reduced[st.ids] += live & (vd > 0) & (vr < vd - 1e-9)
        _advance(spec, st, nx, ny, nth, va, wa, contact_now, live, turn_a)
        _dwell_and_finish(st, out, live, k, max_steps, route.n_wp, dt)
        if progress is not None and (j == CHUNK - 1 or st.done.all()):
            progress(n - st.n + int(st.done.sum()), n)
        if st.done.all():
            break
    return out.trials(log, record_inputs)


@dataclass(frozen=True)
class _Rays:
    """The sensors' rays, along the first axis (``R = n_s * RAYS_PER_CONE`` rays, then the
    rows): origins and directions in the chair frame as ``(R, 1)`` columns."""

    n_s: int            # sensors
    mx: np.ndarray      # origin, forward (m)
    my: np.ndarray      # origin, to the left (m)
    ca: np.ndarray      # cos of the ray's angle to the chair's axis
    sa: np.ndarray      # its sin
    eye: np.ndarray     # the rays within the cone ahead: the driver's own view


def _sensor_rays(chair: Chair) -> _Rays:
    """The rays of every sensor's cone (its axis and its two edges) on ``chair``."""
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
    return _Rays(n_s, ray_mx, ray_my, ray_ca, ray_sa, eye)


@dataclass(frozen=True)
class _Route:
    """The route's waypoints and, per waypoint index ``wp``, its segment from ``P`` (the
    previous waypoint, or the start) to ``Q = pts[wp]`` and the next one on to ``pts[wp + 1]``
    (the same arithmetic as per row, done once)."""

    pts: np.ndarray      # (n_wp, 2) waypoints
    kind: np.ndarray     # > 0: a stop (goal or home)
    n_wp: int
    stop_r: np.ndarray   # the stop's radius per waypoint
    P: np.ndarray        # the segment's start
    seg_len: np.ndarray  # its length
    u: np.ndarray        # its unit direction
    nlen: np.ndarray     # the next segment's length
    nu: np.ndarray       # its unit direction


def _route_tables(circuit) -> _Route:
    """The per-waypoint tables of ``circuit``'s route."""
    pts, kind = circuit.route()
    n_wp = len(pts)
    stop_r = np.where(kind == 1, circuit.goal_radius, circuit.home_radius)
    # the route's segments, per waypoint index: from P (the previous waypoint, or the start)
    # to Q = pts[wp], and on to R = pts[wp + 1] (the same arithmetic as per row, done once)
    tab_P = np.vstack([np.array(circuit.start[:2])[None, :], pts[:-1]])
    seg = pts - tab_P
    tab_len = np.hypot(seg[:, 0], seg[:, 1])
    tab_u = seg / np.maximum(tab_len, 1e-9)[:, None]
    nseg = pts[np.minimum(np.arange(n_wp) + 1, n_wp - 1)] - pts
    tab_nlen = np.hypot(nseg[:, 0], nseg[:, 1])
    tab_nu = nseg / np.maximum(tab_nlen, 1e-9)[:, None]
    return _Route(pts, kind, n_wp, stop_r, tab_P, tab_len, tab_u, tab_nlen, tab_nu)


@dataclass(frozen=True)
class _Scene:
    """The obstacles as the sensors and the contact test take them."""

    rect_cols: tuple     # every rectangle (walls included) as :func:`_rect_columns`
    grown: Chair         # the footprint grown by CLEAR_M: the end of a contact episode
    inner: np.ndarray    # the rectangles strictly inside the arena, single precision
    arena: tuple         # the arena's size (its walls in closed form)


def _scene(circuit, chair: Chair) -> _Scene:
    """The obstacles of ``circuit`` for ``chair``."""
    rects = circuit.rects
    rect_cols = _rect_columns(rects)
    grown = Chair(rear=chair.rear + CLEAR_M, front=chair.front + CLEAR_M,
                  half_width=chair.half_width + CLEAR_M)
    inner, inner_r = _split_rects(rects, circuit.size)
    inner = inner.astype(np.float32)  # ray_cast works in single precision: convert once
    return _Scene(rect_cols, grown, inner, circuit.size)


#: The per-row arrays of :class:`_Rows` (kept for the active rows only).
_ROW_ARRAYS = ("x", "y", "th", "v", "w", "held", "wp", "dwell", "at_stop", "spinning",
               "recover", "rec_x", "rec_y", "careful", "lapse", "lapse_vd", "lapse_wd", "ou_v",
               "ou_w", "hist", "cmdq", "ep_rect", "done", "react", "ou_a", "ou_b", "w_turn",
               "spin_gain", "p_lapse", "coast_s", "cond_of", "ids")


class _Rows:
    """The state of the active rows (one per trial not yet finished), and each row's own
    driver constants and random generator."""

    def __init__(self, spec: DriveSpec, circuit, traits, gens, rows_of, n_s: int):
        n = len(gens)
        dt = spec.timing.dt
        tr = {k: np.asarray(v, dtype=float) for k, v in traits.items()}
        self.tr, self.gens, self.n = tr, gens, n
        self.react = np.rint(tr["reaction_s"] / dt).astype(int)
        self.hist_len = int(self.react.max()) + 1
        self.lat = lat = spec.timing.latency_steps
        self.ou_a = np.exp(-dt / tr["noise_tau_s"])
        self.ou_b = np.sqrt(1 - self.ou_a**2)
        self.w_turn = tr["turn_speed"] * spec.omega_max
        self.spin_gain = 1.5 / (1.0 + 2.0 * tr["reaction_s"])
        self.p_lapse = tr["lapse_per_min"] / 60.0 * dt
        # the driver lets go when the chair would coast to the point: the lag's coasting
        # distance per unit speed, plus the reaction time and the command latency
        self.coast_s = dt * spec.sigma1 / (1.0 - spec.sigma1) + tr["reaction_s"] + lat * dt
        self.x = np.full(n, circuit.start[0])
        self.y = np.full(n, circuit.start[1])
        self.th = np.full(n, circuit.start[2])
        self.v = np.zeros(n)
        self.w = np.zeros(n)
        self.held = np.full((n, n_s), np.nan)
        self.wp = np.zeros(n, dtype=int)
        self.dwell = np.zeros(n)            # remaining dwell (s); > 0 while at a stop
        self.at_stop = np.zeros(n, dtype=bool)
        self.spinning = np.zeros(n, dtype=bool)
        self.recover = np.zeros(n)          # remaining back-off time (s); > 0 while backing off
        self.rec_x = np.zeros(n)            # where the back-off started
        self.rec_y = np.zeros(n)
        self.careful = np.zeros(n)
        self.lapse = np.zeros(n)
        self.lapse_vd = np.zeros(n)
        self.lapse_wd = np.zeros(n)
        self.ou_v = np.zeros(n)
        self.ou_w = np.zeros(n)
        self.hist = np.zeros((n, self.hist_len, 2))
        self.cmdq = np.zeros((n, lat + 1, 2))
        self.ep_rect = np.full(n, -1)            # the obstacle of the current contact episode
        self.done = np.zeros(n, dtype=bool)
        self.rows = np.arange(n)
        self.ids = np.arange(n)                    # original row of each active row
        self.cond_of = np.zeros(n, dtype=int)
        for ci, idx in enumerate(rows_of):
            self.cond_of[idx] = ci
        self.rows_of = rows_of

    def drop(self, keep: np.ndarray, n_controllers: int) -> None:
        """Keep the rows ``keep`` only (the finished ones cost nothing after)."""
        for name in _ROW_ARRAYS:
            setattr(self, name, getattr(self, name)[keep])
        self.tr = {t: a[keep] for t, a in self.tr.items()}
        self.gens = [g for g, kp in zip(self.gens, keep, strict=True) if kp]
        self.n = int(keep.sum())
        self.rows = np.arange(self.n)
        self.rows_of = [np.flatnonzero(self.cond_of == ci) for ci in range(n_controllers)]


class _Outcome:
    """What the trials leave, per original row, and the contacts and inputs on the way."""

    def __init__(self, n: int):
        self.n = n
        self.completed = np.zeros(n, dtype=bool)
        self.n_steps = np.zeros(n, dtype=int)
        self.collisions = np.zeros(n, dtype=int)
        self.reduced = np.zeros(n, dtype=int)
        self.contacts: list = []
        self.rec_in: list = []

    def trials(self, log: _Log, record_inputs: bool) -> Trials:
        """The outcome as :class:`Trials`: each row's log segments joined, cut at its end."""
        n_all, n_steps = self.n, self.n_steps
        pieces: list[list[np.ndarray]] = [[] for _ in range(n_all)]
        for cid, cbuf, used in log.chunks:
            for local, i in enumerate(cid):
                pieces[i].append(cbuf[local, :used])
        rows = []
        for i in range(n_all if log.keep else 0):
            m = n_steps[i] + 1
            rows.append(np.concatenate(pieces[i])[:m].copy())
        inputs = None
        if record_inputs:
            per: list[list[np.ndarray]] = [[] for _ in range(n_all)]
            for cid, arr in self.rec_in:
                for local, i in enumerate(cid):
                    per[i].append(arr[local])
            inputs = [np.array(per[i][: n_steps[i] + 1]) for i in range(n_all)]
        share = self.reduced / (n_steps + 1)
        return Trials(n_steps=n_steps, completed=self.completed, collisions=self.collisions,
                      reduced_share=share, contacts=self.contacts, log=rows, inputs=inputs)


class _Log:
    """The samples, in segments of the active rows (a new one per block of random numbers
    and wherever finished rows are dropped): ``[row ids, segment, steps it holds]``."""

    def __init__(self, keep: bool):
        self.keep = keep
        self.chunks: list[list] = []
        self.buf = None
        self.seg0 = 0

    def block(self, ids, n: int, k: int) -> None:
        """A new segment for a block of ``CHUNK`` steps from step ``k``."""
        if self.keep:
            self.buf = np.full((n, CHUNK, len(LOG_COLUMNS)), np.nan)
            self.seg0 = k
            self.chunks.append([ids, self.buf, CHUNK])

    def split(self, ids, n: int, j: int, k: int) -> None:
        """Close the segment at step ``k`` (rows were dropped) and open one for the rest of
        the block (``CHUNK - j`` steps)."""
        if self.keep:
            self.buf = np.full((n, CHUNK - j, len(LOG_COLUMNS)), np.nan)
            self.chunks[-1][2] = k - self.seg0  # the old segment holds steps seg0 .. k - 1
            self.seg0 = k
            self.chunks.append([ids, self.buf, CHUNK - j])

    def sample(self, k: int, dt: float, episode, values) -> None:
        """Step ``k``'s sample: time, contact episode, pose, speeds, demand, command."""
        bj = self.buf[:, k - self.seg0]
        bj[:, 0] = k * dt
        bj[:, 1] = episode
        for col, val in enumerate(values, start=2):
            bj[:, col] = val


def _sense(spec, rays: _Rays, scene: _Scene, st: _Rows, c, s, z, u):
    """The sensors at the rows' poses (heading ``cos, sin = c, s``): the raw range readings
    (each sensor's valid ones held), the measured speed and the driver's free distance
    ahead."""
    x, y, n, n_s = st.x, st.y, st.n, rays.n_s
    ox = x + rays.mx * c - rays.my * s                              # (R, n)
    oy = y + rays.mx * s + rays.my * c
    # the rays' directions cos(th + a), sin(th + a) by the angle-sum formulas
    dist = ray_cast(ox, oy, rays.ca * c - rays.sa * s, rays.sa * c + rays.ca * s, scene.inner,
                    arena=scene.arena)                              # (R, n)
    true_r = dist.reshape(n_s, RAYS_PER_CONE, n).min(axis=1).T    # (n, n_s)
    free_ahead = dist[rays.eye].min(axis=0)
    r = spec.range_sensor.measure(true_r, _Draws(z[:, :n_s], u[:, :n_s]))
    ok = valid_ranges(r, r_min=spec.range_sensor.r_min, r_max=spec.range_sensor.r_max)
    st.held = np.where(ok, r, st.held)
    v_meas = spec.speed_sensor.measure(st.v, _Draws(z[:, n_s], u[:, 0]))
    return r, v_meas, free_ahead


def _steer(route: _Route, st: _Rows):
    """Pure pursuit along the route: arrival at a stop (dwell), passing a waypoint, the
    carrot ahead; ``(alpha, l_c, d_q, is_stop)`` -- the heading error, the distance to the
    carrot, the distance to the waypoint, whether it is a stop."""
    x, y, th, wp, tr = st.x, st.y, st.th, st.wp, st.tr
    done, at_stop = st.done, st.at_stop
    P = route.P[wp]
    Q = route.pts[wp]
    seg_len = route.seg_len[wp]
    useg = route.u[wp]
    proj = _clip((x - P[:, 0]) * useg[:, 0] + (y - P[:, 1]) * useg[:, 1], 0.0, seg_len)
    d_q = np.hypot(Q[:, 0] - x, Q[:, 1] - y)
    is_stop = route.kind[wp] > 0
    # arrival at a stop: dwell
    # (the driver releases the joystick when the chair would coast to the point)
    arrive = ~done & ~at_stop & is_stop & (d_q <= np.maximum(route.stop_r[wp],
                                                              np.abs(st.v) * st.coast_s))
    at_stop |= arrive
    st.dwell = np.where(arrive, tr["dwell_s"], st.dwell)
    # passing a waypoint
    passed = ~done & ~is_stop & ((d_q < _PASS_R) | (proj >= seg_len - 1e-9))
    # the carrot: lookahead along the route, spilling into the next segment (not past a
    # stop)
    ahead = proj + tr["lookahead_m"]
    beyond = ahead >= seg_len
    nlen = route.nlen[wp]
    spill = np.where(is_stop, 0.0, np.minimum(ahead - seg_len, nlen))
    nu_ = route.nu[wp]
    cx = np.where(beyond, Q[:, 0] + spill * nu_[:, 0], P[:, 0] + ahead * useg[:, 0])
    cy = np.where(beyond, Q[:, 1] + spill * nu_[:, 1], P[:, 1] + ahead * useg[:, 1])
    alpha = _wrap(np.arctan2(cy - y, cx - x) - th)
    l_c = np.maximum(np.hypot(cx - x, cy - y), 0.75 * tr["lookahead_m"])
    # a row that has just passed a waypoint steers for the next one from the next period
    st.wp = np.where(passed, np.minimum(wp + 1, route.n_wp - 1), wp)
    # turn on the spot beyond _SPIN_ALPHA, until the heading error is below _SPIN_EXIT
    st.spinning = np.where(st.spinning, np.abs(alpha) > _SPIN_EXIT, np.abs(alpha) > _SPIN_ALPHA)
    return alpha, l_c, d_q, is_stop


def _demand(spec, st: _Rows, alpha, l_c, d_q, is_stop, free_ahead, z_noise):
    """The driver's demand ``(v_d, omega_d)`` towards the carrot: own slowing for what is
    ahead, slowing into a stop, turning on the spot, the speed and steering noise."""
    tr, spin, careful = st.tr, st.spinning, st.careful
    w_turn = st.w_turn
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
    wd = np.where(spin, np.sign(alpha) * np.minimum(w_turn, np.abs(alpha) * st.spin_gain), wd)
    st.ou_v = st.ou_a * st.ou_v + st.ou_b * tr["speed_noise"] * z_noise[:, 0]
    st.ou_w = st.ou_a * st.ou_w + st.ou_b * tr["steer_noise"] * z_noise[:, 1]
    vd = _clip(vd * (1.0 + st.ou_v), 0.0, spec.v_max)
    wd = _clip(wd + st.ou_w, -spec.omega_max, spec.omega_max)
    vd = np.where(st.at_stop, 0.0, vd)
    wd = np.where(st.at_stop, 0.0, wd)
    return vd, wd


def _lapse_and_react(st: _Rows, vd, wd, u_lapse, k: int, dt: float):
    """Lapses of attention (the demand of the lapse's first sample held) and the reaction
    delay: the demand the driver's hand gives now."""
    lapse = st.lapse
    # lapses: the demand of the lapse's first sample is held
    start_lapse = (lapse <= 0) & (u_lapse < st.p_lapse) & ~st.at_stop
    st.lapse_vd = np.where(start_lapse, vd, st.lapse_vd)
    st.lapse_wd = np.where(start_lapse, wd, st.lapse_wd)
    lapse = np.where(start_lapse, st.tr["lapse_s"], lapse)
    in_lapse = lapse > 0
    vd = np.where(in_lapse, st.lapse_vd, vd)
    wd = np.where(in_lapse, st.lapse_wd, wd)
    st.lapse = np.maximum(lapse - dt, 0.0)
    # reaction delay
    hist, hist_len = st.hist, st.hist_len
    hist[:, k % hist_len, 0] = vd
    hist[:, k % hist_len, 1] = wd
    slot = (k - np.minimum(st.react, k)) % hist_len
    vd = hist[st.rows, slot, 0]
    wd = hist[st.rows, slot, 1]
    return vd, wd


def _back_off(st: _Rows, vd, wd, dt: float):
    """The back-off after a contact (a reflex, not delayed): reverse until RECOVER_M from
    the contact."""
    rec = st.recover > 0
    if rec.any():
        rec &= np.hypot(st.x - st.rec_x, st.y - st.rec_y) < RECOVER_M
    vd = np.where(rec, RECOVER_SPEED, vd)
    wd = np.where(rec, 0.0, wd)
    st.recover = np.where(rec, np.maximum(st.recover - dt, 0.0), 0.0)
    return vd, wd


def _control(spec, plan: _Plan, controllers, st: _Rows, v_meas, vd, wd, k: int):
    """Each row's controller on what it sees: the command ``(v_r, omega_r)``."""
    held, cmdq, lat, n = st.held, st.cmdq, st.lat, st.n
    vr = np.empty(n)
    wr = np.empty(n)
    s_all = plan.distance(held) if plan.shared else None
    # the commands sent in the last `lat` periods, not yet applied, oldest first
    # (n, lat, 2): for a law that predicts with them, as the chair's node can
    pend_slots = [(k - lat + i) % (lat + 1) for i in range(lat)]
    for ci, (ctrl, idx) in enumerate(zip(controllers, st.rows_of, strict=True)):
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
            kw["omega"] = st.w[idx]  # for the wheels' speed error itself)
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
    return vr, wr


def _latency(spec, st: _Rows, vr, wr, k: int):
    """The command queue: the command that reaches the power module now (``lat`` periods
    old; nothing before the first arrives)."""
    cmdq, lat, n = st.cmdq, st.lat, st.n
    cmdq[:, k % (lat + 1), 0] = vr
    cmdq[:, k % (lat + 1), 1] = wr
    qs = (k - min(lat, k)) % (lat + 1) if k >= lat else None
    va = cmdq[:, qs, 0] if qs is not None else np.zeros(n)
    wa = cmdq[:, qs, 1] if qs is not None else np.zeros(n)
    return va, wa


def _contact(spec, scene: _Scene, st: _Rows, out: _Outcome, nx, ny, nth, live, k: int):
    """Blocked moves and contact episodes: ``(contact_now, episode)`` -- a move that would
    overlap an obstacle, and whether the row is within an episode (counted once)."""
    x, y, th, v, w, ids, n = st.x, st.y, st.th, st.v, st.w, st.ids, st.n
    contact_now = np.zeros(n, dtype=bool)
    moving = live & ((v != 0) | (w != 0))
    if moving.any():
        ov = _overlap_t(nx, ny, nth, spec.chair, scene.rect_cols) & moving   # (m, n)
        contact_now = ov.any(axis=0)
    # one episode: from the first blocked move until the chair has backed off and is
    # CLEAR_M clear of that obstacle; touching it (or another) again before is the same
    # collision, but every blocked move makes the driver back off again
    ep_rect = st.ep_rect
    in_ep = ep_rect >= 0
    near = np.zeros(n, dtype=bool)
    if in_ep.any():
        ie = np.flatnonzero(in_ep)
        cols = tuple(col[ep_rect[ie], 0][None, :] for col in scene.rect_cols)
        near[ie] = _overlap_t(x[ie], y[ie], th[ie], scene.grown, cols)[0]
    new_ep = contact_now & ~in_ep
    if new_ep.any():
        hit_rect = np.argmax(ov, axis=0)
        for i in np.flatnonzero(new_ep):
            out.contacts.append((int(ids[i]), k, float(x[i]), float(y[i]), float(abs(v[i])),
                                 int(hit_rect[i])))
        ep_rect = np.where(new_ep, hit_rect, ep_rect)
    out.collisions[ids] += new_ep
    rearm = contact_now & ~(st.recover > 0)
    st.recover = np.where(rearm, RECOVER_MAX_S, st.recover)
    st.rec_x = np.where(rearm, x, st.rec_x)
    st.rec_y = np.where(rearm, y, st.rec_y)
    dt = spec.timing.dt
    st.careful = np.where(contact_now, CAREFUL_S, np.maximum(st.careful - dt, 0.0))
    st.lapse = np.where(contact_now, 0.0, st.lapse)  # a bump ends a lapse
    episode = contact_now | (st.recover > 0) | near
    st.ep_rect = np.where(live & ~episode, -1, ep_rect)
    return contact_now, episode


def _advance(spec, st: _Rows, nx, ny, nth, va, wa, contact_now, live, turn_a: float) -> None:
    """The move (not made where it was blocked: the chair stops there) and the speeds'
    first-order responses to the applied command."""
    step = live & ~contact_now
    st.x = np.where(step, nx, st.x)
    st.y = np.where(step, ny, st.y)
    st.th = np.where(step, nth, st.th)
    v, w = st.v, st.w
    v_next = spec.sigma1 * v + spec.sigma2 * _clip(va, spec.v_min, spec.v_max)
    w_next = turn_a * w + (1.0 - turn_a) * _clip(wa, -spec.omega_max, spec.omega_max)
    st.v = np.where(live, np.where(contact_now, 0.0, v_next), v)
    st.w = np.where(live, np.where(contact_now, 0.0, w_next), w)


def _dwell_and_finish(st: _Rows, out: _Outcome, live, k: int, max_steps: int, n_wp: int,
                      dt: float) -> None:
    """The dwell at a stop, leaving it for the next waypoint, and the end of the task (the
    last stop left, or the time cap)."""
    at_stop, wp = st.at_stop, st.wp
    st.dwell = np.where(live & at_stop, st.dwell - dt, st.dwell)
    leave = live & at_stop & (st.dwell <= 1e-9)
    finished = leave & (wp == n_wp - 1)
    at_stop &= ~leave
    st.wp = np.where(leave & ~finished, wp + 1, wp)
    out.completed[st.ids[finished]] = True
    newly_done = finished | (live & (k == max_steps))
    out.n_steps[st.ids[newly_done]] = k
    st.done |= newly_done
