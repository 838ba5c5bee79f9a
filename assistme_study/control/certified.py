r"""A speed boundary that is safe by construction, and the control law that keeps it.

The paper's law commands the boundary speed ``v_bnd(s)`` on the assumption that the chair's
speed is at its request (steady state). On the sampled chair it is not: the speed loop
:math:`v_{k+1} = \sigma_1 v_k + \sigma_2 u_k` lags by about ``dt / (1 - sigma1)`` (1.1 s at
10 Hz), so a chair held at full stick overshoots any boundary steeper than it can brake. This
module replaces the steady-state assumption by the model itself.

**The law** (:func:`certified_command`). From the measurements ``(s_m, v_m)`` it forms a
distance that is certainly not larger than the true one, ``s_lo``, and a speed that is certainly
not smaller, ``v_up`` (the sensors' error bounds, the last-valid hold of the range reading and
the sensors' blind zone, see :class:`SensorBounds`), predicts both over the ``d`` periods of
latency with the commands it sent in those periods, which the chair has not applied yet (the
node issued them, so it knows them: ``pending``; a caller that does not pass them gets each
taken at the chair's top speed ``v_hi``, which is safe and slower), and commands the largest
speed that keeps the chair on or under the boundary ``B`` one period after the command takes
effect:

.. math::

    u^* = \frac{B\bigl(\max(0,\, \hat s - \hat v\,\Delta t)\bigr) - \sigma_1 \hat v}{\sigma_2},
    \qquad v_r = \min\bigl(v_d,\, \max(u^*, 0)\bigr) \ \ (v_d > 0),

with :math:`(\hat s, \hat v)` the predicted bounds; the turn demand is scaled by ``v_r / v_d``
(the joystick ray of the paper), backward demands pass unchanged, and without any valid reading
the fallback of :class:`~assistme_study.control.controllers.LimiterParams` applies.

**The boundary** (:func:`certify_boundary`). ``B`` is *admissible* when it is non-decreasing,
``B(0) = b_0 > 0`` and

.. math::

    \text{(BE)}\quad \sigma_1 B(s) \le B\bigl(\max(0,\, s - B(s)\,\Delta t)\bigr)
    \quad\text{for every } s \ge 0,

i.e. a chair on the boundary given a zero command is still on or under it one period later
(the braking envelope of the sampled chair), and ``B(s) <= limit`` wherever ``s <= B(s) dt``
(a state that reaches the obstacle in one period is no faster than the contact limit). The
largest admissible boundary under a given one (the map-derived boundary) is computed by a
recursion outward from the obstacle on an ``s``-grid: ``B_i`` is the largest value allowed by
the upper boundary and by (BE) checked at the *right ends* of the cell ``[s_{i-1}, s_i]``
(``sigma1 B_i <= B(s_{i-1} - B_i dt)``), which implies (BE) for every ``s`` in the cell because
``B`` is non-decreasing. Admissible boundaries are closed under the pointwise maximum, so the
largest one exists and the recursion (which takes the largest value at every knot) finds it up
to the knot spacing.

**Why the law keeps the boundary (the certificate's theorem).** Let ``P_k`` be the state the
chair will be in when the command computed at ``k`` takes effect (the state after the pending
commands, the *predicted* state; with no latency the state itself). If ``P_k`` is on or under
``B`` then so is ``P_{k+1}``, for every demand in ``[v_min, v_max]`` and every sensor error within
the bounds: the command is at most ``max(u^*, 0)`` with ``u^*`` computed at bounds
``s_hat <= s_P`` and ``v_hat >= v_P`` (the plant is monotone: a larger speed, a larger pending
command or a shorter distance is never better, and ``B`` is non-decreasing; the prediction uses
each pending command as sent, or ``v_hi`` which is at least it, so its bounds hold either way:
the theorem covers both laws, over the same demands), so for ``u^* >= 0``
``v' = sigma1 v_P + sigma2 u <= B(s_hat - v_hat dt) <= B(s_P - v_P dt)``, and for a zero or
backward command ``v' <= sigma1 v_P <= B(s')`` by (BE). The chair starts beyond the boundary's
depth (or at rest with nothing pending), so every state it is in is on or under ``B`` and it
meets the obstacle no faster than ``max(b_0, max{B(s) : s <= B(s) dt}) <= limit``.

The distance bound needs the range reading's age: a reading is at most ``L`` periods old
(:attr:`SensorBounds.loss_run` lost samples in a row) unless the chair was inside the blind
zone (a true distance below ``r_min + e_r`` gives invalid readings however long it stays
there). Between the reading and now the chair stayed on or under ``B`` (the theorem, by
induction), so each period it came at most ``B(s) dt`` closer: with
``f(s) = max(0, s - B(s) dt)`` (increasing, as ``B' dt < 1``) the distance now is at least
``f^L(s_m - e_r) >= r - L dt B(r)``, ``r = s_m - e_r`` (a period spent backing off only
moves it further, ``s_{k+1} >= f(s_k)`` whatever the speed's sign; the descent stays below
``r``). A reading older than ``L`` periods was taken at most ``L + 1``
periods before the chair was in the blind zone, so it is below ``s_z``, the smallest ``r``
with ``f^(L+1)(r - e_r) >= r_min + e_r``; for such readings the law takes ``s_hat = 0``. (The
law uses ``TRAVEL_SLACK B + limit`` in ``f``, more than the theorem needs.)
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ParameterError
from .measurement import ControlTiming, RangeSensor, SpeedSensor
from .profiles import PROFILES, ChairProfile, chair_plant, chair_profile


def interp_lists(xs: list, vs: list, s: float) -> float:
    """``numpy.interp(s, xs, vs)`` for one float strictly inside ``xs``, without array
    overhead (the same operation order, so the same float)."""
    j = bisect.bisect_right(xs, s)
    x0, x1, v0, v1 = xs[j - 1], xs[j], vs[j - 1], vs[j]
    return (v1 - v0) / (x1 - x0) * (s - x0) + v0

__all__ = [
    "ChairProfile",
    "PROFILES",
    "chair_profile",
    "SensorBounds",
    "CertifiedBoundary",
    "certify_boundary",
    "certified_command",
    "DEFAULT_CONTACT_LIMIT",
    "DEFAULT_LOSS_RUN",
    "BOUND_SD",
]

#: Contact-speed limit (m/s): the chair may touch the obstacle no faster than this.
DEFAULT_CONTACT_LIMIT = 0.02
#: Longest run of lost range readings (dropouts and bad echoes) certified by default. With the
#: default sensor's 3 % independent losses a longer run (4 or more) occurs with probability
#: 0.03**4 = 8.1e-7 per sample, about once in 34 hours at 10 Hz.
DEFAULT_LOSS_RUN = 3
#: Gaussian sensor noise is bounded at this many standard deviations for the certificate
#: (exceeded with probability 6.3e-5 per sample; a sensor built with ``truncate=True`` never
#: exceeds it).
BOUND_SD = 4.0
#: The law's bound on the distance travelled while a reading is held takes speeds up to this
#: factor times ``B``, plus the contact limit (at most ``v_hi``): ``B`` is what the theorem
#: needs, the rest is slack for the certificate's grid, whose reachable speeds exceed ``B`` by a
#: small fraction (more, relatively, near the obstacle where ``B`` is small).
TRAVEL_SLACK = 1.5
#: Knot spacing (m) of the certified boundary table.
_KNOT = 0.002


# ----------------------------------------------------------------------------- sensor bounds


def _bound(name: str, value, *, integer: bool = False):
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ParameterError(f"{name} must be a number >= 0, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
    if integer:
        if int(value) != value:
            raise ParameterError(f"{name} must be a whole number >= 0, got {value!r}")
        return int(value)
    return float(value)


@dataclass(frozen=True)
class SensorBounds:
    """What the certificate assumes about the sensors (hard bounds, not distributions).

    Parameters
    ----------
    speed_error : float
        Largest ``|v_measured - v|`` (m/s): noise bound plus half the quantisation step.
    range_error : float
        Largest ``|reading - s|`` of a valid range reading (m).
    loss_run : int
        Longest run of lost readings (dropouts, bad echoes) outside the blind zone; the node
        holds the last valid reading meanwhile.
    r_min, r_max : float
        Valid range (m); readings below ``r_min`` (the blind zone) are invalid however long
        the chair stays there.

    Examples
    --------
    >>> from assistme_study.control import SpeedSensor, RangeSensor
    >>> b = SensorBounds.from_sensors(SpeedSensor(), RangeSensor())
    >>> round(b.speed_error, 5), round(b.range_error, 4), b.loss_run
    (0.02127, 0.0405, 3)
    """

    speed_error: float = 0.0
    range_error: float = 0.0
    loss_run: int = 0
    r_min: float = 0.040
    r_max: float = 2.838

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed_error", _bound("speed_error", self.speed_error))
        object.__setattr__(self, "range_error", _bound("range_error", self.range_error))
        object.__setattr__(self, "loss_run", _bound("loss_run", self.loss_run, integer=True))
        object.__setattr__(self, "r_min", _bound("r_min", self.r_min))
        object.__setattr__(self, "r_max", _bound("r_max", self.r_max))
        if self.r_min >= self.r_max:
            raise ParameterError(f"need r_min < r_max, got {self.r_min!r}, {self.r_max!r}")

    @classmethod
    def from_sensors(cls, speed_sensor=None, range_sensor=None, *,
                     loss_run: int | None = None) -> SensorBounds:
        """The bounds of a :class:`SpeedSensor` / :class:`RangeSensor` (None = perfect).

        ``loss_run`` defaults to the range sensor's ``max_loss_run`` if it has one, else
        :data:`DEFAULT_LOSS_RUN` for a sensor that loses samples and 0 for one that does not.
        """
        ev = 0.0 if speed_sensor is None else speed_sensor.error_bound
        rs = RangeSensor.ideal() if range_sensor is None else range_sensor
        if loss_run is None:
            lr = getattr(rs, "max_loss_run", None)
            if lr is None:
                lr = DEFAULT_LOSS_RUN if (rs.dropout > 0 or rs.invalid > 0) else 0
            loss_run = lr
        return cls(speed_error=ev, range_error=rs.error_bound, loss_run=loss_run,
                   r_min=rs.r_min, r_max=rs.r_max)

    def to_dict(self) -> dict:
        return {"speed_error_mps": self.speed_error, "range_error_m": self.range_error,
                "loss_run": self.loss_run, "r_min_m": self.r_min, "r_max_m": self.r_max}


# ----------------------------------------------------------------------------- the boundary


@dataclass(frozen=True)
class CertifiedBoundary:
    """An admissible boundary ``B(s)`` and the constants of the law that keeps it.

    Attributes
    ----------
    s, v : ndarray
        Knots of the piecewise-linear ``B`` (``v[0] = b_0 > 0``, non-decreasing, ending at
        ``v_top``); beyond ``s[-1]`` the boundary is ``v_top``.
    v_top : float
        Top of the boundary: the chair's top speed ``v_hi`` (the plant's speed limit), so that
        every state beyond the boundary's depth is on or under it.
    sigma1, sigma2, dt, v_lo, v_hi : float
        The chair's speed loop at the control period.
    latency_steps : int
        ``d``, periods between measurement and command.
    bounds : SensorBounds
        The sensor bounds the law allows for.
    contact_limit : float
        The contact-speed limit the boundary was built for.
    s_stale : float
        ``s_z``: readings below it may be older than ``loss_run`` periods; the law then takes
        the distance as 0.
    upper : object or None
        The boundary it was built under (e.g. the map-derived one), for reference.
    cut : ndarray
        Boolean per knot: the upper boundary was cut there (by (BE) or the contact limit).
    profile : ChairProfile
    notes : tuple of str
    """

    s: np.ndarray
    v: np.ndarray
    v_top: float
    sigma1: float
    sigma2: float
    dt: float
    v_lo: float
    v_hi: float
    latency_steps: int
    bounds: SensorBounds
    contact_limit: float
    s_stale: float
    profile: ChairProfile = field(default_factory=ChairProfile.paper)
    upper: object = None
    cut: np.ndarray | None = None
    rate_hz: float = 10.0
    latency_s: float = 0.1
    notes: tuple[str, ...] = ()
    certified: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        s = np.array(self.s, dtype=float)
        v = np.array(self.v, dtype=float)
        if s.ndim != 1 or s.shape != v.shape or s.size < 2:
            raise ParameterError("s and v must be 1-D arrays of the same length >= 2")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(v))):
            raise ParameterError("the boundary table must be finite")
        if s[0] != 0.0 or np.any(np.diff(s) <= 0):
            raise ParameterError("s must start at 0 and increase strictly")
        if v[0] <= 0 or np.any(np.diff(v) < 0):
            raise ParameterError("v must start above 0 and never decrease with s")
        for arr in (s, v):
            arr.setflags(write=False)
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "v", v)
        if self.cut is not None:
            c = np.array(self.cut, dtype=bool)
            c.setflags(write=False)
            object.__setattr__(self, "cut", c)
        for name in ("sigma1", "sigma2", "dt", "v_top", "contact_limit"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a number > 0, got {value!r}")
            object.__setattr__(self, name, value)
        if not self.sigma1 < 1:
            raise ParameterError(f"sigma1 must be < 1 (a stable speed loop), got {self.sigma1}")
        object.__setattr__(self, "latency_steps",
                           _bound("latency_steps", self.latency_steps, integer=True))

    # -- the boundary as a function ------------------------------------------------------
    @property
    def delta_s(self) -> float:
        """Depth of the region where the law can act (m): where ``B`` reaches ``v_top``."""
        return float(self.s[-1])

    @property
    def b0(self) -> float:
        return float(self.v[0])

    def speed(self, s):
        """``B(s)``: ``v[0]`` at and below 0, ``v_top`` beyond the table; piecewise linear.

        Knots on a uniform grid (as :func:`certify_boundary` makes them) are found by
        indexing instead of a binary search (the same segment, and the value to rounding)."""
        s = np.asarray(s, dtype=float)
        h = self.__dict__.get("_uniform")
        if h is None:
            d = np.diff(self.s)
            h = float(d[0]) if np.allclose(d, d[0], rtol=1e-9, atol=0) else 0.0
            object.__setattr__(self, "_uniform", h)
        if h == 0.0 or s.size < 64:
            return np.interp(s, self.s, self.v, left=self.v[0], right=self.v_top)
        xs, vs = self.s, self.v
        n = xs.size
        inside = np.clip(s, 0.0, xs[-1])
        j = np.minimum((inside * (1.0 / h)).astype(np.intp), n - 2)
        j -= inside < xs[j]                      # rounding: step back into the segment
        j += inside >= xs[np.minimum(j + 1, n - 1)]
        j = np.clip(j, 0, n - 2)
        x0 = xs[j]
        v0 = vs[j]
        out = v0 + (vs[j + 1] - v0) / (xs[j + 1] - x0) * (inside - x0)
        out = np.where(s >= xs[-1], self.v_top, out)
        return np.where(s <= 0.0, vs[0], out)

    __call__ = speed

    def limit(self, s):
        """``B`` inside the region, inf outside (for plots; the law is :meth:`command_cap`)."""
        s = np.asarray(s, dtype=float)
        out = np.where(s < self.delta_s, self.speed(s), np.inf)
        return np.where(np.isnan(s), np.nan, out)

    def speed_scalar(self, s: float) -> float:
        if s >= self.delta_s:
            return self.v_top
        if s <= 0:
            return float(self.v[0])
        return interp_lists(*self._lists(), s)

    def _lists(self):
        cache = self.__dict__.get("_cache")
        if cache is None:
            cache = (self.s.tolist(), self.v.tolist())
            object.__setattr__(self, "_cache", cache)
        return cache

    # -- the law -----------------------------------------------------------------------
    def travel_speed(self, s):
        """The speed the law allows for while a reading is held, at distances up to ``s``:
        ``min(v_hi, TRAVEL_SLACK B(s) + contact_limit)`` (``B(s)`` is what the theorem needs;
        the rest is slack for the certificate's grid)."""
        return np.minimum(self.v_hi, TRAVEL_SLACK * self.speed(s) + self.contact_limit)

    @property
    def max_slope(self) -> float:
        """Largest slope of ``B`` (1/s)."""
        return float(np.max(np.diff(self.v) / np.diff(self.s)))

    @property
    def s_free(self) -> float:
        """Readings at or beyond this distance give a target distance past :attr:`delta_s` for
        every speed bound up to ``v_hi``: ``s_hat(s) - (d + 1) v_hi dt >= delta_s``."""
        cache = self.__dict__.get("_s_free")
        if cache is None:
            b = self.bounds
            need = self.delta_s + (self.latency_steps + 1) * self.v_hi * self.dt

            def far(r):
                return float(self.distance_bound(r)) >= need

            lo, hi = 0.0, need + b.range_error + (b.loss_run + 1) * self.v_hi * self.dt + 1.0
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if far(mid):
                    hi = mid
                else:
                    lo = mid
            cache = max(hi, self.s_stale)
            object.__setattr__(self, "_s_free", cache)
        return cache

    def descent(self, s, periods: int):
        """``f^periods(s)`` with ``f(s) = max(0, s - travel_speed(s) dt)``: the closest the
        chair can come in ``periods`` periods from distance ``s`` while on or under ``B``
        (``f`` increases, so this bounds every trajectory from any distance >= s)."""
        s = np.asarray(s, dtype=float)
        for _ in range(int(periods)):
            s = np.maximum(s - self.travel_speed(s) * self.dt, 0.0)
        return s

    def distance_bound(self, s_m):
        """``s_hat``: a distance certainly not larger than the true one, from a held reading:
        ``r - L dt travel_speed(r)`` with ``r = s_m - e_r`` (a lower bound of ``f^L(r)``: the
        descent passes only distances below ``r``, where the travel speed is no larger), or 0
        for a reading below :attr:`s_stale`."""
        b = self.bounds
        r = np.maximum(np.asarray(s_m, dtype=float) - b.range_error, 0.0)
        if self.stepwise:
            lo = self.descent(r, b.loss_run)
        else:
            lo = np.maximum(r - b.loss_run * self.dt * self.travel_speed(r), 0.0)
        return np.where(s_m < self.s_stale, 0.0, lo)

    @property
    def stepwise(self) -> bool:
        """True where ``r - L dt travel_speed(r)`` would not increase with ``r`` (a steep
        boundary, many losses, a slow rate): the distance bound is then the descent
        ``f^L(r)`` itself, period by period."""
        return bool(TRAVEL_SLACK * self.max_slope * self.dt * self.bounds.loss_run >= 1.0)

    def pending_columns(self, pending):
        """The ``d`` pending forward commands the law predicts with, oldest first, as a list
        of arrays (None: not known, taken at the top speed ``v_hi``).

        ``pending`` has the commands along its last axis, oldest first (the commands sent in
        the last periods, not yet applied). More than ``d`` columns: the last ``d`` are used
        (the law's own latency); fewer: the missing older ones are taken at ``v_hi``; NaN
        entries (unknown) at ``v_hi`` as well. Taking a command at ``v_hi`` can only lower
        the law's command (the prediction is monotone), so it is always safe."""
        d = self.latency_steps
        if d == 0 or pending is None:
            return None
        q = np.asarray(pending, dtype=float)
        if q.ndim == 0:
            raise ParameterError("pending must have the commands along its last axis")
        m = q.shape[-1]
        if m > d:
            q = q[..., m - d:]
        elif m < d:
            pad = np.full(q.shape[:-1] + (d - m,), self.v_hi)
            q = np.concatenate([pad, q], axis=-1)
        q = np.where(np.isnan(q), self.v_hi, q)
        return [q[..., i] for i in range(d)]

    def predict(self, s_hat, v_hat, pending=None):
        """The bounds ``(s_P, v_P)`` of the state the next command takes effect in: ``d``
        periods of the chair's model from the bounds ``(s_hat, v_hat)`` with the pending
        commands (:meth:`pending_columns`; None: each at the top speed ``v_hi``)."""
        s_hat = np.asarray(s_hat, dtype=float)
        v_hat = np.asarray(v_hat, dtype=float)
        cols = self.pending_columns(pending)
        for i in range(self.latency_steps):
            q = self.v_hi if cols is None else np.clip(cols[i], self.v_lo, self.v_hi)
            s_hat = np.maximum(s_hat - v_hat * self.dt, 0.0)
            v_hat = np.clip(self.sigma1 * v_hat + self.sigma2 * q, self.v_lo, self.v_hi)
        return s_hat, v_hat

    def cap_predicted(self, s_hat, v_hat):
        """``max(u*, 0)`` at predicted bounds: the largest command that keeps a chair at
        distance at least ``s_hat`` and speed at most ``v_hat`` on or under ``B`` one period
        after it takes effect (non-decreasing in ``s_hat``, non-increasing in ``v_hat``)."""
        s_hat = np.asarray(s_hat, dtype=float)
        v_hat = np.asarray(v_hat, dtype=float)
        target = np.maximum(s_hat - v_hat * self.dt, 0.0)
        u = (self.speed(target) - self.sigma1 * v_hat) / self.sigma2
        return np.maximum(u, 0.0)

    def command_cap(self, s_m, v_m, pending=None):
        """The largest command ``max(u*, 0)`` of the law for measurements ``(s_m, v_m)`` and
        the pending commands (None: taken at the top speed)."""
        s_hat, v_hat = self.predict(self.distance_bound(s_m),
                                    np.asarray(v_m, dtype=float) + self.bounds.speed_error,
                                    pending)
        return self.cap_predicted(s_hat, v_hat)

    def to_dict(self) -> dict:
        return {
            "kind": "certified",
            "s": self.s.tolist(), "v": self.v.tolist(), "v_top": self.v_top,
            "sigma1": self.sigma1, "sigma2": self.sigma2, "dt": self.dt,
            "v_lo": self.v_lo, "v_hi": self.v_hi, "latency_steps": self.latency_steps,
            "rate_hz": self.rate_hz, "latency_s": self.latency_s,
            "contact_limit": self.contact_limit, "s_stale": self.s_stale,
            "bounds": self.bounds.to_dict(), "profile": self.profile.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> CertifiedBoundary:
        from ..solver.params import WheelchairParams

        b = d["bounds"]
        p = d.get("profile", {})
        params = WheelchairParams(v_max=p.get("v_max", WheelchairParams().v_max))
        prof = ChairProfile(name=p.get("name", "custom"), params=params,
                            boundary_depth=p.get("boundary_depth"),
                            front_sensors=int(p.get("front_sensors", 1)))
        return cls(s=d["s"], v=d["v"], v_top=d["v_top"], sigma1=d["sigma1"],
                   sigma2=d["sigma2"], dt=d["dt"], v_lo=d["v_lo"], v_hi=d["v_hi"],
                   latency_steps=d["latency_steps"],
                   bounds=SensorBounds(speed_error=b["speed_error_mps"],
                                       range_error=b["range_error_m"],
                                       loss_run=b["loss_run"], r_min=b["r_min_m"],
                                       r_max=b["r_max_m"]),
                   contact_limit=d["contact_limit"], s_stale=d["s_stale"], profile=prof,
                   rate_hz=d.get("rate_hz", 1.0 / d["dt"]), latency_s=d.get("latency_s", 0.0))

    # -- checks ------------------------------------------------------------------------
    def admissibility_violation(self, refine: int = 1) -> float:
        """Largest violation (m/s) of (BE) and of the contact condition, checked exactly on the
        knot grid refined ``refine`` times (0 or less = admissible).

        For each cell ``[a, b]`` of the grid the check uses its right ends:
        ``sigma1 B(b) - B(max(0, a - B(b) dt))`` (by monotonicity of ``B`` this bounds the
        violation of (BE) over the whole cell) and ``B(b) - limit`` for cells with
        ``a <= B(b) dt``.
        """
        r = int(refine)
        if r < 1:
            raise ParameterError(f"refine must be >= 1, got {refine!r}")
        knots = np.unique(np.r_[np.linspace(0.0, self.delta_s,
                                            (self.s.size - 1) * r + 1), self.s])
        a, b = knots[:-1], knots[1:]
        vb = self.speed(b)
        be = self.sigma1 * vb - self.speed(np.maximum(a - vb * self.dt, 0.0))
        reach = a <= vb * self.dt
        contact = np.where(reach, vb - self.contact_limit, -np.inf)
        beyond = self.sigma1 * self.v_top - self.speed(
            np.maximum(self.delta_s - self.v_top * self.dt, 0.0))
        return float(max(be.max(), contact.max(), beyond, self.b0 - self.contact_limit))


def _stale_threshold(cb: CertifiedBoundary) -> float:
    """Smallest reading ``r`` with ``f^(L+1)(r - e_r) >= r_min + e_r``: a valid reading at or
    above it is at most ``L`` periods old (module docstring)."""
    b = cb.bounds
    k = b.loss_run + 1
    z = b.r_min + b.range_error

    def fresh(r):
        return float(cb.descent(max(r - b.range_error, 0.0), k)) >= z

    lo, hi = b.r_min, b.r_max + b.range_error
    if fresh(lo):
        return lo
    if not fresh(hi):  # pragma: no cover - the chair cannot cross the range in L + 1 periods
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if fresh(mid):
            hi = mid
        else:
            lo = mid
    return hi


def certify_boundary(upper=None, *, profile=None, timing=None, speed_sensor="default",
                     range_sensor="default", bounds: SensorBounds | None = None,
                     contact_limit: float = DEFAULT_CONTACT_LIMIT, b0: float | None = None,
                     knot: float = _KNOT) -> CertifiedBoundary:
    r"""The largest admissible boundary under ``upper`` for a chair, its timing and sensors.

    Parameters
    ----------
    upper : boundary object or None
        Any boundary with ``speed(s)`` and ``delta_s`` (the map-derived
        :class:`~assistme_study.control.boundary.AscBoundary`, a ``PowerBoundary``, ...);
        beyond its ``delta_s`` it does not limit. None: the braking envelope alone.
    profile : "paper", "deployed", ChairProfile or WheelchairParams, optional
        The chair (default: the paper's).
    timing : ControlTiming, optional
        Control rate and latency (default :class:`ControlTiming`: 10 Hz, 0.1 s).
    speed_sensor, range_sensor : sensor model, "default" or None
        The sensors whose bounds (:meth:`SensorBounds.from_sensors`) the law allows for;
        ``None`` = perfect. Ignored when ``bounds`` is given.
    bounds : SensorBounds, optional
    contact_limit : float
        The contact-speed limit (m/s), default 0.02.
    b0 : float, optional
        ``B(0)``, default ``contact_limit / 2`` (the other half is left to the grid of the
        certificate, :func:`~assistme_study.control.certificate.certify`).
    knot : float
        Knot spacing (m) of the table.

    Returns
    -------
    CertifiedBoundary

    Notes
    -----
    The recursion (module docstring): ``B_0 = min(b_0, ...)``, and for ``s_i = i h``

    .. math::

        B_i = \min\Bigl(\max(U(s_i), b_0),\; \sup\{b : \sigma_1 b \le
              B(\max(0, s_{i-1} - b\,\Delta t))\},\; \ell(s_i)\Bigr),

    with ``U`` the upper boundary and ``l(s) = limit`` while ``s_{i-1} <= B_i dt``. The supremum
    is found by bisection (the left side increases in ``b``, the right side does not). It stops
    where ``B`` reaches ``v_top = v_hi``.

    Examples
    --------
    >>> cb = certify_boundary(speed_sensor=None, range_sensor=None)
    >>> cb.admissibility_violation() <= 0, round(cb.delta_s, 2)
    (True, 0.66)
    """
    prof = chair_profile(profile)
    timing = ControlTiming() if timing is None else timing
    if bounds is None:
        bounds = _default_bounds(prof, speed_sensor, range_sensor)
    limit = _check_limit(contact_limit)
    b0 = 0.5 * limit if b0 is None else float(b0)
    if not (math.isfinite(b0) and 0 < b0 <= limit):
        raise ParameterError(f"b0 must be in (0, contact_limit = {limit:g}], got {b0!r}")
    knot = float(knot)
    if not (math.isfinite(knot) and 0 < knot <= 0.05):
        raise ParameterError(f"knot must be in (0, 0.05] m, got {knot!r}")
    plant = chair_plant(prof.params, timing)
    s1, dt, v_hi = plant.sigma1, plant.dt, plant.v_hi
    v_top = v_hi
    if upper is not None and not (hasattr(upper, "speed") and hasattr(upper, "delta_s")):
        raise ParameterError("upper must be a boundary with speed(s) and delta_s")
    xs, vs, cut = _largest_admissible(upper, b0=b0, limit=limit, knot=knot, sigma1=s1, dt=dt,
                                      v_top=v_top)
    v_arr = np.asarray(vs)
    v_arr[-1] = v_top
    s_arr = np.asarray(xs)
    tmp = CertifiedBoundary(s=s_arr, v=v_arr, v_top=v_top, sigma1=s1, sigma2=plant.sigma2,
                            dt=dt, v_lo=plant.v_lo, v_hi=v_hi,
                            latency_steps=timing.latency_steps, bounds=bounds,
                            contact_limit=limit, s_stale=0.0, profile=prof)
    # the hold bounds need f(s) = s - travel(s) dt increasing (a monotone limiter)
    if TRAVEL_SLACK * tmp.max_slope * dt >= 1.0:  # pragma: no cover - B is far flatter
        raise ParameterError(
            f"the boundary is too steep for the hold bound at dt = {dt:g} s (slope "
            f"{tmp.max_slope:.3g} 1/s)")
    s_z = _stale_threshold(tmp)
    notes = []
    if s_arr[-1] > bounds.r_max - bounds.range_error:
        notes.append(f"the certified boundary's depth {s_arr[-1]:.3f} m exceeds the sensor's "
                     f"range {bounds.r_max:g} m minus its error; the certificate assumes a "
                     f"valid reading from before the assist region")
    return replace(tmp, s_stale=float(s_z), upper=upper, cut=np.asarray(cut),
                   rate_hz=timing.rate_hz, latency_s=timing.latency_s, notes=tuple(notes))


def _default_bounds(prof: ChairProfile, speed_sensor, range_sensor) -> SensorBounds:
    """The bounds of the given sensors (``"default"``: the documented models; the range
    sensor's valid range set to the profile's)."""
    ss = SpeedSensor() if speed_sensor == "default" else speed_sensor
    rs = RangeSensor() if range_sensor == "default" else range_sensor
    if rs is not None:
        rs = replace(rs, r_min=float(prof.params.range_min), r_max=float(prof.params.range_max))
    return SensorBounds.from_sensors(ss, rs)


def _largest_admissible(upper, *, b0: float, limit: float, knot: float, sigma1: float,
                        dt: float, v_top: float) -> tuple[list, list, list]:
    """The recursion of :func:`certify_boundary`'s Notes: knots ``(s, B, cut)`` of the largest
    admissible boundary under ``upper`` (``cut``: (BE) or the contact limit lowered it)."""
    s1 = sigma1
    up_depth = math.inf if upper is None else float(upper.delta_s)

    def upper_at(s: float) -> float:
        if upper is None or s >= up_depth:
            return math.inf
        return float(upper.speed(s))

    xs, vs, cut = [0.0], [b0], [b0 < min(upper_at(0.0), v_top) - 1e-12]

    def B(s: float) -> float:
        if s <= 0:
            return vs[0]
        j = bisect.bisect_right(xs, s)
        if j >= len(xs):
            return vs[-1]
        x0, x1, v0, v1 = xs[j - 1], xs[j], vs[j - 1], vs[j]
        return v0 + (v1 - v0) * (s - x0) / (x1 - x0)

    i = 0
    max_knots = int(math.ceil(50.0 / knot))
    while vs[-1] < v_top:
        i += 1
        if i > max_knots:  # pragma: no cover - B grows at least geometrically
            raise ParameterError("the certified boundary does not reach the top speed")
        s_prev, s_i = xs[-1], i * knot
        cap = min(max(upper_at(s_i), b0), v_top)
        # sup{b : s1 * b <= B(max(0, s_prev - b dt))}, bracketed in [vs[-1], cap]
        lo = vs[-1]
        hi = cap

        def ok(b, s_prev=s_prev):  # with a hair of slack against rounding in the check
            return s1 * b <= B(max(0.0, s_prev - b * dt)) - 1e-12

        if ok(hi):
            b = hi
        else:
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                if ok(mid):
                    lo = mid
                else:
                    hi = mid
            b = lo
        if s_prev <= b * dt and b > limit:
            b = max(limit, vs[-1]) if ok(max(limit, vs[-1])) else vs[-1]
        b = max(b, vs[-1])
        cut.append(b < min(upper_at(s_i), v_top) - 1e-12)
        xs.append(s_i)
        vs.append(min(b, v_top))
    return xs, vs, cut


def _check_limit(value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"contact_limit must be a number > 0 (m/s), got {value!r}") from None
    if not (math.isfinite(v) and 0 < v < 1.0):
        raise ParameterError(f"contact_limit must be in (0, 1) m/s, got {value!r}")
    return v


def certified_command(distance, v, v_d, omega_d, boundary: CertifiedBoundary, params,
                      pending=None):
    """The law of the module docstring, vectorised (``params``: a ``LimiterParams``, for the
    fallback without any valid reading).

    ``pending``: the forward commands this law sent in the last periods and the chair has not
    yet applied, oldest first, along the last axis (shape ``(..., d)``, broadcastable with
    the samples); None: each taken at the top speed (a caller that does not keep them). See
    :meth:`CertifiedBoundary.pending_columns`.

    Only forward demands that the law can reduce are evaluated: a reading at or beyond
    :attr:`CertifiedBoundary.s_free` with a speed bound ``v_m + e_v`` of at most ``v_hi`` puts
    the target past the boundary's depth (``B = v_top``), where the cap is at least
    ``v_hi (1 - sigma1) / sigma2`` (for any pending commands: the predicted speed stays at or
    below ``v_hi``) and a demand below that passes unchanged."""
    s, vm, vd, wd = (np.asarray(a, dtype=float) for a in (distance, v, v_d, omega_d))
    shape = np.broadcast_shapes(s.shape, vm.shape, vd.shape, wd.shape)

    def flat(a):
        return (a if a.shape == shape else np.broadcast_to(a, shape)).reshape(-1)

    q = None
    if pending is not None and boundary.latency_steps > 0:
        q = np.asarray(pending, dtype=float)
        if q.ndim == 0:
            raise ParameterError("pending must have the commands along its last axis")
        if q.shape[-1] == 0:  # a loop without latency (mdp_step, latency 0) has none in
            q = None          # flight: the law without pending commands, which is safe for any
        else:
            q = np.broadcast_to(q, shape + q.shape[-1:]).reshape(-1, q.shape[-1])

    v_r = np.array(flat(vd), dtype=float)
    w_r = np.array(flat(wd), dtype=float)
    b = boundary
    e_v = b.bounds.speed_error
    fs, fv = flat(s), flat(vm)
    c_min = b.v_hi * (1.0 - b.sigma1) / b.sigma2
    free = (fs >= b.s_free) & (v_r <= c_min) & (fv + e_v <= b.v_hi)
    idx = np.flatnonzero((v_r > 0) & ~free)   # NaN distances are candidates (not >= s_free)
    if idx.size == 0:
        return v_r.reshape(shape), w_r.reshape(shape)
    sc, vc = fs[idx], fv[idx]
    unknown = np.isnan(sc)
    cap = b.command_cap(np.where(unknown, b.s_free, sc), vc, None if q is None else q[idx])
    if unknown.any():
        cap[unknown] = params.creep_speed if params.fallback == "creep" else np.inf
    vdc = v_r[idx]
    new = np.minimum(vdc, cap)
    changed = new < vdc
    v_r[idx] = new
    w_r[idx] = w_r[idx] * np.where(changed, new / vdc, 1.0)
    return v_r.reshape(shape), w_r.reshape(shape)
