r"""The certificate of a controller: worst-case contact speed over every demand sequence.

:func:`certify` computes, for a controller on a chair profile at a control timing with given
sensor bounds, an upper bound on the speed at which the chair can meet the obstacle, over
*every* sequence of joystick demands in ``[v_min, v_max]`` (changing at any control period)
and every sensor error within the bounds; not by sampling drivers but by a reachability
computation over the discretised closed loop. It also finds the margins at which the bound
exceeds the contact limit (latency, speed error, range-loss run; by bisection on the
certificate) and the price of the controller (extra time to cover the last 3 m at full
stick, against no assistance).

The loop analysed, the abstraction and why it is sound (for a law that knows its pending
commands too) are in :mod:`assistme_study.control.reachability`
(:func:`~assistme_study.control.reachability.worst_case_contact`); the margins and the price
in :mod:`assistme_study.control.margins`. This module holds the result
(:class:`Certificate`) and :func:`certify`, which puts them together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ParameterError
from .certified import (
    DEFAULT_CONTACT_LIMIT,
    SensorBounds,
    _check_limit,
)
from .margins import PRICE_DISTANCE, PRICE_REACH, _margins, price_of
from .profiles import chair_profile
from .reachability import REL, Reach, worst_case_contact  # noqa: F401  (Reach: re-exported)

__all__ = ["Certificate", "certify", "worst_case_contact", "PRICE_DISTANCE", "PRICE_REACH"]


@dataclass(frozen=True)
class Certificate:
    """What :func:`certify` proves about a controller (all speeds in m/s).

    Attributes
    ----------
    controller : str
    profile : dict
        The chair profile (:class:`~assistme_study.control.profiles.ChairProfile`).
    rate_hz, latency_s : float
        The control timing; the latency is simulated as ``latency_steps`` whole periods.
    latency_steps : int
    bounds : SensorBounds
        The sensor bounds certified for.
    contact_limit : float
    worst_contact : float
        Upper bound on the contact speed over every demand sequence in ``demand_range`` and
        every sensor error within ``bounds`` (:mod:`~assistme_study.control.reachability`).
    safe : bool
        ``worst_contact <= contact_limit``.
    demand_range : (float, float)
        ``(v_min, v_max)`` of the profile; the demands may change at every control period.
    margins : dict
        ``latency_s``, ``speed_error_mps``, ``loss_run``: the largest value (others kept at the
        certified ones) for which the bound stays within the limit, and ``*_lost_at`` the
        smallest value tried at which it does not (None: not lost within the searched range,
        whose end is ``*_searched_to``). All None when the bound exceeds the limit already at
        the certified values. Empty when not computed.
    price : dict
        ``extra_time_s``: time to come from ``PRICE_DISTANCE`` to ``PRICE_REACH`` metres of the
        obstacle at full stick from rest, minus that time without assistance (nominal loop:
        perfect sensing, the certified latency); ``time_s``, ``na_time_s``, ``rest_gap_m`` (where
        the chair comes to rest at full stick). Empty when not computed.
    grid : dict
        Cell sizes, ``s_far``, cells, rounds and sweeps of the computation.
    notes : tuple of str
    """

    controller: str
    profile: dict
    rate_hz: float
    latency_s: float
    latency_steps: int
    bounds: SensorBounds
    contact_limit: float
    worst_contact: float
    safe: bool
    demand_range: tuple[float, float]
    margins: dict = field(default_factory=dict)
    price: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    law: str = ""

    @property
    def covers(self) -> str:
        """The demands the certificate covers, in words."""
        lo, hi = self.demand_range
        return (f"every sequence of joystick demands in [{lo:.3f}, {hi:.3f}] m/s, changing at "
                f"any control period")

    def to_dict(self) -> dict:
        """JSON-ready (floats as they are; no timings, so the same inputs give the same
        bytes)."""
        return {
            "format": "assistme_study.certificate", "version": 1,
            "controller": self.controller, "profile": self.profile,
            "timing": {"rate_hz": self.rate_hz, "latency_s": self.latency_s,
                       "latency_steps": self.latency_steps},
            "sensor_bounds": self.bounds.to_dict(),
            "contact_limit_mps": self.contact_limit,
            "worst_contact_mps": self.worst_contact,
            "safe": self.safe,
            "demands": {"v_min_mps": self.demand_range[0], "v_max_mps": self.demand_range[1],
                        "covers": self.covers},
            "margins": _finite(self.margins), "price": _finite(self.price),
            "grid": dict(self.grid), "notes": list(self.notes), "law": self.law,
        }

    def lines(self) -> list[str]:
        """The certificate in plain sentences (for the command line)."""
        verdict = "within" if self.safe else "ABOVE"
        out = [
            f"controller: {self.controller}; profile: {self.profile['name']} "
            f"(v_max {self.profile['v_max']:.4g} m/s); {self.rate_hz:g} Hz, latency "
            f"{self.latency_s:g} s ({self.latency_steps} period(s))",
            f"sensor bounds: speed error {self.bounds.speed_error:.4g} m/s, range error "
            f"{self.bounds.range_error:.4g} m, up to {self.bounds.loss_run} lost readings in a "
            f"row, blind below {self.bounds.r_min:g} m",
            f"worst-case contact speed: {self.worst_contact:.4g} m/s, {verdict} the limit "
            f"{self.contact_limit:g} m/s, over {self.covers}",
        ]
        if self.law:
            out.append(f"law analysed: {self.law}")
        m = self.margins
        if m:
            items = (("latency_s", "s latency", f"latency {self.latency_s:g} s"),
                     ("speed_error_mps", "m/s speed error",
                      f"speed error {self.bounds.speed_error:.4g} m/s"),
                     ("loss_run", "lost readings in a row",
                      f"{self.bounds.loss_run} lost readings in a row"))
            if all(m.get(key) is None for key, _, _ in items):
                out.append("margins: none (the bound exceeds the limit already at the "
                           "certified " + ", ".join(c for _, _, c in items[:-1])
                           + f" and {items[-1][2]})")
            else:
                out.append("margins (others at the certified values): " + "; ".join(
                    _margin_text(m, key, unit, certified) for key, unit, certified in items))
        p = self.price
        if p and math.isfinite(p["time_s"]):
            out.append(
                f"price: {p['extra_time_s']:.3g} s more than no assistance to come from "
                f"{p['from_m']:g} m to {p['to_m']:g} m of the obstacle at full stick "
                f"({p['time_s']:.3g} s against {p['na_time_s']:.3g} s); "
                + _rest_text(p["rest_gap_m"]))
        elif p:
            out.append(f"price: at full stick the chair never comes within {p['to_m']:g} m of "
                       f"the obstacle ({_rest_text(p['rest_gap_m'])})")
        out.extend(f"note: {n}" for n in self.notes)
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


def _finite(d: dict) -> dict:
    """JSON-safe copy: non-finite numbers (an infinite price: never within reach) as None."""
    out = {}
    for k, v in d.items():
        if isinstance(v, float | np.floating):
            v = float(v) if math.isfinite(v) else None
        elif isinstance(v, np.integer):
            v = int(v)
        out[k] = v
    return out


def _margin_text(m: dict, key: str, unit: str, certified: str) -> str:
    ok, lost, to = m.get(key), m.get(f"{key}_lost_at"), m.get(f"{key}_searched_to")
    if ok is None:  # the bound exceeds the limit at the certified value (not proof of a contact)
        return f"none: the bound exceeds the limit already at the certified {certified}"
    text = f"safe up to {ok:.4g} {unit}"
    text += f" (lost at {lost:.4g})" if lost is not None else f" (not lost up to {to:.4g})"
    return text
def _rest_text(gap: float) -> str:
    """Where the full-stick run of the price ends: at rest short of the obstacle, or at it
    (a gap of 0 is a chair pressed against the obstacle, not one at rest before it)."""
    if gap <= 1e-9:
        return "at full stick it reaches the obstacle"
    return f"at rest {gap:.3g} m from it"


def certify(controller, *, profile=None, timing=None, speed_sensor="default",
            range_sensor="default", bounds: SensorBounds | None = None,
            contact_limit: float = DEFAULT_CONTACT_LIMIT, margins: bool = True,
            price: bool = True, rel: float = REL,
            name: str | None = None, pending: str | None = None) -> Certificate:
    """Certify ``controller``: worst-case contact speed over every demand sequence, margins,
    price (see :mod:`~assistme_study.control.reachability` for what is computed and why it is a
    bound).

    Parameters
    ----------
    controller : NA, RB, ASC (any boundary, the certified one included)
        A monotone limiter (see :mod:`~assistme_study.control.reachability`); others are refused.
    profile : "paper", "deployed", ChairProfile or WheelchairParams, optional
    timing : ControlTiming, optional
        Default :class:`ControlTiming` (10 Hz, latency 0.1 s = 1 period).
    speed_sensor, range_sensor : sensor model, "default" or None
        Their :attr:`error_bound` and loss run give the bounds
        (:meth:`SensorBounds.from_sensors`); ignored when ``bounds`` is given.
    bounds : SensorBounds, optional
    contact_limit : float
        Default 0.02 m/s.
    margins, price : bool
        Also compute the margins (a few dozen further reachability runs) and the price.
    rel : float
        Relative cell size of the reachability grid (see :func:`worst_case_contact`).
    name : str, optional
        Label of the controller (default its ``name``).
    pending : {"known", "unknown"}, optional
        Whether the controller is given the commands it sent that are still pending in the
        latency (:func:`worst_case_contact`). Default: ``"known"`` for a controller that
        predicts with them (``pending_steps > 0``: the certified law, as the chair's node and
        the simulators run it), ``"unknown"`` otherwise (NA, RB, the paper variant: they do
        not use them).

    Returns
    -------
    Certificate

    Examples
    --------
    >>> import assistme_study as am
    >>> c = am.certify(am.NA(), margins=False, price=False)
    >>> c.safe, round(c.worst_contact, 2)
    (False, 0.53)
    """
    from .measurement import ControlTiming
    from .profiles import chair_plant

    prof = chair_profile(profile)
    timing = ControlTiming() if timing is None else timing
    limit = _check_limit(contact_limit)
    if bounds is None:
        bounds = _sensor_bounds(prof, speed_sensor, range_sensor)
    _check_certifiable(controller, rel)
    plant = chair_plant(prof.params, timing)
    v_max, v_min = float(prof.params.v_max), float(prof.params.v_min)
    d = timing.latency_steps
    law_d = int(getattr(controller, "pending_steps", 0) or 0)
    if pending is None:
        pending = "known" if law_d > 0 else "unknown"
    if pending not in ("known", "unknown"):
        raise ParameterError(f"pending must be 'known' or 'unknown', got {pending!r}")
    kw = {"v_max": v_max, "v_min": v_min, "rel": rel, "pending": pending}
    res, kw_used = _tightest_bound(controller, plant, d, bounds, limit, kw)
    kw = {**kw, "rel": kw_used}   # the margins on the grid that gave the bound
    worst = res.worst_contact
    safe = worst <= limit
    law, law_notes = _law_analysed(law_d, d, pending)
    notes = [*_boundary_notes(controller, prof, timing, plant.dt), *_sensor_notes(bounds),
             *law_notes]
    mg: dict = {}
    if margins:
        mg = _margins(controller, prof, timing, bounds, limit, kw, safe)
    pr: dict = {}
    if price:
        pr = price_of(controller, prof, timing)
    grid = {"relative_cell": kw_used, "s_far_m": float(res.s_edges[-1]),
            "cells": res.n_cells, "rounds": res.rounds, "sweeps": res.sweeps}
    return Certificate(
        controller=name or str(getattr(controller, "name", type(controller).__name__)),
        profile=prof.to_dict(), rate_hz=timing.rate_hz, latency_s=timing.latency_s,
        latency_steps=d, bounds=bounds, contact_limit=limit, worst_contact=float(worst),
        safe=bool(safe), demand_range=(v_min, v_max), margins=mg, price=pr, grid=grid,
        notes=tuple(notes), law=law)


def _sensor_bounds(prof, speed_sensor, range_sensor) -> SensorBounds:
    """The bounds of the sensor models ("default": the toolkit's; the range sensor's valid
    range is the profile's)."""
    from .measurement import RangeSensor, SpeedSensor

    ss = SpeedSensor() if speed_sensor == "default" else speed_sensor
    rs = RangeSensor() if range_sensor == "default" else range_sensor
    if rs is not None:
        rs = replace(rs, r_min=float(prof.params.range_min),
                     r_max=float(prof.params.range_max))
    return SensorBounds.from_sensors(ss, rs)


def _check_certifiable(controller, rel) -> None:
    """Refuse a cell size outside [0.001, 0.2] and a controller the computation cannot take."""
    if not (isinstance(rel, int | float) and math.isfinite(rel) and 1e-3 <= rel <= 0.2):
        raise ParameterError(f"rel must be in [0.001, 0.2], got {rel!r}")
    if not hasattr(controller, "command_many"):
        raise ParameterError("controller must offer command_many (NA, RB, ASC)")
    if hasattr(controller, "layout") and hasattr(controller, "controller"):
        raise ParameterError("certify the 1-D controller inside ASC2D (controller.controller); "
                             "ASC2D's docstring states when its certificate carries over")


def _tightest_bound(controller, plant, d: int, bounds: SensorBounds, limit: float, kw: dict):
    """The bound on the grid of ``kw["rel"]``, retried on finer grids while above the limit:
    ``(Reach, the relative cell size of the grid that gave it)``."""
    rel = kw["rel"]
    kw_used = rel
    res = worst_case_contact(controller, plant, latency_steps=d, bounds=bounds, **kw)
    # a bound above the limit is retried on finer grids (every grid gives a sound bound, so
    # the smallest is one too). A coarse grid's over-approximation can feed on itself (the
    # travel during a hold widens the readings, which widen the commands, which widen the
    # speeds) to a bound far above the limit that a finer grid does not reach: so every bound
    # above the limit is retried, unless one run of the loop (full stick, exact readings)
    # already meets the obstacle faster than the limit (then no bound is within it); one far
    # above the limit (3 times) only until the finer grid is known to exceed it too
    sampled = (_full_stick_contact(controller, plant, d, bounds, kw["v_max"], kw["pending"])
               if res.worst_contact > limit else 0.0)
    for finer in (2, 4):
        if res.worst_contact <= limit or sampled > limit:
            break
        far = res.worst_contact > 3 * limit
        again = worst_case_contact(controller, plant, latency_steps=d, bounds=bounds,
                                   check_monotone=False, stop_above=limit if far else None,
                                   **{**kw, "rel": rel / finer})
        if again.complete and again.worst_contact < res.worst_contact:
            res = again
            kw_used = rel / finer
    return res, kw_used


def _boundary_notes(controller, prof, timing, dt: float) -> list[str]:
    """Where a certified boundary was built for another timing or profile than certified."""
    notes = []
    d = timing.latency_steps
    if getattr(getattr(controller, "boundary", None), "certified", False):
        cb = getattr(controller.boundary, "certified_boundary", None) or controller.boundary
        if (cb.latency_steps, round(cb.dt, 12)) != (d, round(dt, 12)):
            notes.append(f"the controller's boundary was built for {cb.rate_hz:g} Hz and "
                         f"{cb.latency_steps} period(s) of latency; certified here at "
                         f"{timing.rate_hz:g} Hz and {d}")
        if cb.profile.name != prof.name:
            notes.append(f"the controller's boundary was built for the {cb.profile.name} "
                         f"profile; certified here on {prof.name}")
    return notes


def _sensor_notes(bounds: SensorBounds) -> list[str]:
    """What a noisy sensor's bound leaves out."""
    if bounds.speed_error > 0 or bounds.range_error > 0:
        return ["Gaussian sensor noise is covered up to the bound (4 sd by default); a "
                "larger error is outside the certificate"]
    return []


def _law_analysed(law_d: int, d: int, pending: str) -> tuple[str, list[str]]:
    """The law the certificate covers, in words, and its note (a law predicting another
    latency than the chair's)."""
    notes = []
    if law_d == 0:
        law = "the controller's command from the readings and the measured speed alone"
    elif pending == "known":
        law = (f"the certified law predicting with the {law_d} command(s) it sent that are "
               f"still pending in the latency (known to the node)")
        if law_d != d:
            notes.append(f"the law predicts {law_d} period(s) ahead, the chair applies its "
                         f"commands {d} period(s) late: its pending inputs are bounded by "
                         f"the least command (a loose bound)")
    else:
        law = ("the certified law called without its pending commands (each taken at the "
               "top speed)")
    return law, notes


def _full_stick_contact(controller, plant, latency_steps: int, bounds: SensorBounds,
                        v_max: float, pending: str, horizon_s: float = 60.0) -> float:
    """Contact speed of one run of the loop the certificate covers: at rest where the range
    sensor first reads, full stick, exact readings held below ``r_min`` (a lower bound of the
    worst case: this run is one of those it covers)."""
    d = int(latency_steps)
    s = min(float(plant.x_hi - plant.x_lo), bounds.r_max)
    v, held, worst = 0.0, math.nan, 0.0
    queue = [0.0] * d
    wants = pending == "known" and getattr(controller, "pending_steps", 0) > 0
    for _ in range(int(round(horizon_s / plant.dt))):
        if bounds.r_min <= s <= bounds.r_max:
            held = s
        if wants:
            u = float(controller.command_many(held, v, v_max, 0.0, pending=np.array(queue))[0])
        else:
            u = float(controller.command_many(held, v, v_max, 0.0)[0])
        if d:
            queue.append(u)
            u = queue.pop(0)
        s = max(s - v * plant.dt, 0.0)
        v = min(max(plant.sigma1 * v + plant.sigma2 * min(max(u, plant.v_lo), plant.v_hi),
                    plant.v_lo), plant.v_hi)
        if s <= 0.0:
            worst = max(worst, v)
    return worst

