r"""The controllers: NA (pass-through), RB (linear limiter) and ASC (map-derived boundary).

All three share one protocol (:class:`Controller`): ``command(obs) -> (v_r, omega_r)`` for one
sample and ``command_many(distance, v, v_d, omega_d)`` over arrays.

The control law (issue 4 §2) for a sample with distance to go ``s`` (nearest valid front
range), measured speed ``v`` and joystick demand ``(v_d, omega_d)``, boundary ``v_bnd``:

.. math::

    \text{if } s < \Delta s,\; v > v_\text{bnd}(s),\; v_d > v_\text{bnd}(s):\quad
    v_r = v_\text{bnd}(s),\; \omega_r = \omega_d\, v_r / v_d;
    \qquad\text{otherwise } (v_r, \omega_r) = (v_d, \omega_d).

Backward demands (``v_d <= 0``) are never changed. With ``blend = w > 0`` the switch on ``v`` is
replaced by a ramp: the reduction ``v_d - v_bnd`` is applied with weight
``clip((v - v_bnd)/w + 1, 0, 1)``, i.e. fully for ``v >= v_bnd`` (as the exact law) and
partially in the band ``v_bnd - w < v < v_bnd`` just below the boundary (earlier than the exact
law, never later). The exact law (``blend = 0``, as the authors' node) jumps by ``v_d - v``
where ``v`` or ``s`` crosses the boundary; any ``blend > 0`` makes ``v_r`` Lipschitz-continuous
in ``s`` and ``v``. The default is ``blend = 0.05`` m/s (about 1.4 speed-grid steps): a
command that jumps when the measured speed crosses the boundary by a hair is what users feel
as "bumpy", and with a measured (noisy, quantised) speed the exact law passes the full demand
whenever a reading falls just below the boundary. ``speed_tol`` (tie it to the sensor:
:attr:`~assistme_study.control.measurement.SpeedSensor.tolerance`) makes the decision
"speed above the boundary" allow for the sensor's resolution. How each law fares on the
chair-like loop is measured in :func:`~assistme_study.control.closedloop.evaluate_on_chair`
and reported, not stated here.

``gate="demand"`` (limit the demand whatever the measured speed) is offered as well.

When no distance is known (NaN, i.e. no sensor ever gave a valid reading) the fallback applies:
``"creep"`` (default) caps forward demands at ``creep_speed`` with the same joystick scaling;
``"passthrough"`` passes the demand unchanged (the authors' node). Why creep: without a reading
the obstacle may be anywhere, including inside the sensor's blind zone (< 0.040 m); at the
default 0.15 m/s (the smallest non-zero demand of the driver models) the chair comes to rest
within ``v dt / (1 - sigma1)`` ~ 0.16 m after a zero command, and a reading as soon as one
becomes valid brings the normal boundary back.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from .._io import write_text
from ..errors import DataError, ParameterError
from .boundary import PowerBoundary, TableBoundary
from .certified import CertifiedBoundary, certified_command

__all__ = [
    "Observation",
    "Controller",
    "LimiterParams",
    "NA",
    "RB",
    "ASC",
    "limit_command",
    "save_controller",
    "load_controller",
    "FALLBACKS",
    "GATES",
    "AUTHORS_DELTA_S",
]

FALLBACKS = ("creep", "passthrough")
GATES = ("state", "demand")
#: Depth of the assist region in the authors' node, d_max - x_A (m).
AUTHORS_DELTA_S = 0.85
#: Profile maximum forward speed, 1.2 mph (spec §1), the default top of a boundary.
_V_MAX_DEFAULT = 1.2 * 0.44704


@dataclass(frozen=True)
class Observation:
    """One sample: distance to go (m; NaN = unknown), measured speed, joystick demand."""

    distance: float
    v: float
    v_d: float
    omega_d: float = 0.0


@runtime_checkable
class Controller(Protocol):
    """What NA, RB and ASC offer."""

    name: str

    def command(self, obs: Observation) -> tuple[float, float]:
        """``(v_r, omega_r)`` for one sample."""
        ...

    def command_many(self, distance, v, v_d, omega_d=0.0) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised :meth:`command` over broadcastable arrays."""
        ...


@dataclass(frozen=True)
class LimiterParams:
    """Options shared by the limiting controllers (RB, ASC).

    Parameters
    ----------
    fallback : {"creep", "passthrough"}
        What to do when the distance is unknown (NaN).
    creep_speed : float
        Forward speed cap (m/s) under the ``"creep"`` fallback, >= 0.
    blend : float
        Width (m/s) of the ramp below the boundary (default 0.05, continuous law);
        0 = the exact switching law of the authors' node.
    gate : {"state", "demand"}
        ``"state"`` (default, the paper's law): reduce only when the measured speed is above
        the boundary too. ``"demand"``: reduce whenever the demand is above the boundary,
        whatever the measured speed (a pure speed limiter; see the Notes of the module).
    speed_tol : float
        Tolerance (m/s) of the decision "measured speed above the boundary": the law acts
        as if the speed were ``v + speed_tol``, i.e. a speed within the tolerance of the
        boundary counts as on it. Tie it to the speed sensor
        (:attr:`~assistme_study.control.measurement.SpeedSensor.tolerance`: half a
        quantisation step plus two noise standard deviations); with ``speed_tol >=
        resolution / 2`` a noise-free quantised speed never hides a true speed above the
        boundary. 0 (default) = the law on the measured value as it is.
    """

    fallback: str = "creep"
    creep_speed: float = 0.15
    blend: float = 0.05
    gate: str = "state"
    speed_tol: float = 0.0

    def __post_init__(self) -> None:
        if self.fallback not in FALLBACKS:
            raise ParameterError(f"fallback must be one of {FALLBACKS}, got {self.fallback!r}")
        if self.gate not in GATES:
            raise ParameterError(f"gate must be one of {GATES}, got {self.gate!r}")
        for name in ("creep_speed", "blend", "speed_tol"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ParameterError(f"{name} must be a number >= 0, got {value!r}")
        object.__setattr__(self, "creep_speed", float(self.creep_speed))
        object.__setattr__(self, "blend", float(self.blend))
        object.__setattr__(self, "speed_tol", float(self.speed_tol))


def limit_command(distance, v, v_d, omega_d, boundary, params: LimiterParams, pending=None):
    """The vectorised control law of the module docstring.

    Parameters
    ----------
    distance, v, v_d, omega_d : array_like
        Broadcastable samples (m, m/s, m/s, rad/s).
    boundary : object with ``limit(s)``
        :class:`~assistme_study.control.boundary.TableBoundary`, ``PowerBoundary`` or
        ``AscBoundary``.
    params : LimiterParams
    pending : array_like, optional
        The forward commands sent and not yet applied (oldest first, last axis), for a
        certified boundary's law (:func:`~assistme_study.control.certified.
        certified_command`); the other laws do not use them.

    Returns
    -------
    v_r, omega_r : ndarray
    """
    if getattr(boundary, "certified", False):
        cb = getattr(boundary, "certified_boundary", None) or boundary
        return certified_command(distance, v, v_d, omega_d, cb, params, pending)
    if hasattr(boundary, "delta_s") and hasattr(boundary, "speed"):
        return _limit_fast(distance, v, v_d, omega_d, boundary, params)
    return _limit_general(distance, v, v_d, omega_d, boundary, params)


def _limit_fast(distance, v, v_d, omega_d, boundary, params: LimiterParams):
    """:func:`limit_command` for boundaries with ``delta_s`` and ``speed``: the same law,
    evaluated only on the samples it can change (forward demand, inside the region or with
    no distance). Called once per control period by the chair loops, so it avoids NumPy's
    slower helpers (``broadcast_to`` when the shapes already agree, ``nan_to_num``,
    ``errstate``) where a cheaper call gives the same floats."""
    s, v, vd, wd = (np.asarray(a, dtype=float) for a in (distance, v, v_d, omega_d))
    shapes = {a.shape for a in (s, v, vd, wd) if a.ndim}
    shape = (shapes.pop() if shapes else ()) if len(shapes) <= 1 else \
        np.broadcast_shapes(s.shape, v.shape, vd.shape, wd.shape)

    def fresh(a):  # a C-contiguous copy of ``a`` at the common shape
        if a.shape == shape:
            return a.copy()
        # ndarray.copy() is C-ordered; np.array() of a broadcast view keeps its strides,
        # and a non-contiguous result's reshape(-1) would be a copy that drops the writes
        return np.full(shape, float(a)) if a.ndim == 0 else np.broadcast_to(a, shape).copy()

    v_r, w_r = fresh(vd), fresh(wd)
    if s.shape != shape:
        s = np.broadcast_to(s, shape)
    s = s.reshape(-1)
    flat_v = v_r.reshape(-1)
    cand = (flat_v > 0) & ~(s >= boundary.delta_s)  # NaN distances are candidates
    idx = np.flatnonzero(cand)
    if idx.size == 0:
        return v_r, w_r
    sc = s[idx]
    vdc = flat_v[idx]
    unknown = np.isnan(sc)
    any_unknown = bool(unknown.any())
    vb = np.asarray(boundary.speed(np.where(unknown, 0.0, sc) if any_unknown else sc),
                    dtype=float)
    if params.gate == "demand":
        v_eff = np.full(idx.size, np.inf)
    else:
        vv = v if v.shape == shape else np.broadcast_to(v, shape)
        v_eff = vv.reshape(-1)[idx] + params.speed_tol
    if any_unknown:
        if params.fallback == "creep":
            vb = np.where(unknown, params.creep_speed, vb)
            v_eff = np.where(unknown, np.inf, v_eff)
        else:
            vb = np.where(unknown, np.inf, vb)
    excess = np.maximum(vdc - vb, 0.0)
    if params.blend > 0:
        # clip to [0, 1] with NaN (inf - inf) as 0: fmax/fmin skip NaN, so this equals
        # nan_to_num(clip(x, 0, 1), nan=0)
        with np.errstate(invalid="ignore"):
            x = (v_eff - vb) / params.blend + 1.0
        weight = np.fmin(np.fmax(x, 0.0), 1.0)
    else:
        weight = (v_eff > vb).astype(float)
    red = weight * excess
    new = vdc - red
    changed = red > 0
    flat_v[idx] = new
    flat_w = w_r.reshape(-1)
    flat_w[idx] = flat_w[idx] * np.where(changed, new / vdc, 1.0)
    return flat_v.reshape(shape), flat_w.reshape(shape)


def _limit_general(distance, v, v_d, omega_d, boundary, params: LimiterParams):
    """The law for any object with ``limit(s)`` (inf outside its region)."""
    s, v, vd, wd = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (distance, v, v_d, omega_d))
    )
    unknown = np.isnan(s)
    vb = boundary.limit(np.where(unknown, np.inf, s))
    if params.fallback == "creep":
        vb = np.where(unknown, params.creep_speed, vb)
        v_eff = np.where(unknown, np.inf, v)  # without information, cap regardless of v
    else:
        vb = np.where(unknown, np.inf, vb)
        v_eff = v
    if params.gate == "demand":
        v_eff = np.full_like(v_eff, np.inf)
    elif params.speed_tol:
        v_eff = v_eff + params.speed_tol
    forward = vd > 0
    excess = np.where(forward, np.maximum(vd - vb, 0.0), 0.0)  # 0 where vb = inf
    excess = np.nan_to_num(excess, nan=0.0, posinf=0.0)
    if params.blend > 0:
        with np.errstate(invalid="ignore"):
            weight = np.clip((v_eff - vb) / params.blend + 1.0, 0.0, 1.0)
        weight = np.nan_to_num(weight, nan=0.0)
    else:
        weight = (v_eff > vb).astype(float)
    v_r = vd - weight * excess
    changed = weight * excess > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(changed, v_r / np.where(forward, vd, 1.0), 1.0)
    return v_r, wd * ratio


def _limit_scalar(s: float, v: float, vd: float, wd: float, boundary, params: LimiterParams):
    """Scalar fast path of :func:`limit_command` (same law, no array overhead)."""
    if vd <= 0:
        return vd, wd
    if getattr(boundary, "certified", False):
        cb = getattr(boundary, "certified_boundary", None) or boundary
        a, b = certified_command(s, v, vd, wd, cb, params)
        return float(a), float(b)
    if math.isnan(s):
        if params.fallback == "passthrough":
            return vd, wd
        vb, v_eff = params.creep_speed, math.inf
    else:
        if s >= boundary.delta_s:
            return vd, wd
        fast = getattr(boundary, "speed_scalar", None)
        vb = fast(s) if fast is not None else float(boundary.speed(s))
        v_eff = math.inf if params.gate == "demand" else v + params.speed_tol
    excess = vd - vb
    if excess <= 0:
        return vd, wd
    if params.blend > 0:
        weight = 1.0 if v_eff == math.inf else min(max((v_eff - vb) / params.blend + 1.0, 0.0), 1.0)
    else:
        weight = 1.0 if v_eff > vb else 0.0
    if weight == 0.0:
        return vd, wd
    v_r = vd - weight * excess
    return v_r, wd * (v_r / vd)


@dataclass(frozen=True)
class NA:
    """No assistance: the joystick demand passes through unchanged."""

    name: str = "NA"

    def command(self, obs: Observation) -> tuple[float, float]:
        return float(obs.v_d), float(obs.omega_d)

    def command_many(self, distance, v, v_d, omega_d=0.0):
        _, _, vd, wd = np.broadcast_arrays(
            *(np.asarray(a, dtype=float) for a in (distance, v, v_d, omega_d))
        )
        return vd.copy(), wd.copy()

    def to_dict(self) -> dict:
        return {"controller": "NA"}


class _Limiter:
    boundary: object
    params: LimiterParams
    name: str

    def command(self, obs: Observation) -> tuple[float, float]:
        v_r, w_r = _limit_scalar(
            float(obs.distance), float(obs.v), float(obs.v_d), float(obs.omega_d),
            self.boundary, self.params,
        )
        return float(v_r), float(w_r)

    def command_many(self, distance, v, v_d, omega_d=0.0, pending=None):
        """Vectorised command. ``pending``: the forward commands this controller sent in the
        last :attr:`pending_steps` periods, not yet applied (oldest first, last axis); only
        the certified law uses them (None: it takes them at the top speed)."""
        return limit_command(distance, v, v_d, omega_d, self.boundary, self.params, pending)

    @property
    def pending_steps(self) -> int:
        """How many pending commands the law predicts with (the certified law: its latency in
        periods; the others: 0, they do not use them)."""
        b = self.boundary
        if not getattr(b, "certified", False):
            return 0
        cb = getattr(b, "certified_boundary", None) or b
        return int(cb.latency_steps)

    def to_dict(self) -> dict:
        return {
            "controller": self.name,
            "params": {
                "fallback": self.params.fallback,
                "creep_speed": self.params.creep_speed,
                "blend": self.params.blend,
                "gate": self.params.gate,
                "speed_tol": self.params.speed_tol,
            },
            "boundary": self.boundary.to_dict(),
        }


@dataclass(frozen=True)
class RB(_Limiter):
    r"""Our rule-based speed limiter (the paper only cites the authors' earlier one).

    A linear boundary from A ``(x_A, v_top)`` to ``(d_max, 0)``,
    :math:`v_\text{bnd}(s) = v_\text{top}\, s / \Delta s`, with the same joystick scaling and
    fallback as ASC. Default ``delta_s`` = 0.85 m (the authors' ``d_max - x_A``).
    """

    delta_s: float = AUTHORS_DELTA_S
    v_top: float = _V_MAX_DEFAULT
    params: LimiterParams = field(default_factory=LimiterParams)
    name: str = "RB"
    boundary: PowerBoundary = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "boundary", PowerBoundary(delta_s=self.delta_s, exponent=1.0, v_top=self.v_top)
        )


@dataclass(frozen=True)
class ASC(_Limiter):
    """Assist-as-needed controller with any speed boundary (map table or closed form).

    Parameters
    ----------
    boundary : TableBoundary, PowerBoundary, AscBoundary or CertifiedBoundary
        A certified boundary (:func:`~assistme_study.control.certified.certify_boundary`, or
        an ``AscBoundary`` that carries one) runs the certified law
        (:func:`~assistme_study.control.certified.certified_command`), which allows for the
        sensor bounds it was built for; ``params.blend``, ``gate`` and ``speed_tol`` do not
        apply to it, ``params.fallback`` and ``creep_speed`` do.
    params : LimiterParams

    See Also
    --------
    assistme_study.control.boundary.asc_boundary
    assistme_study.control.boundary.fit_power_boundary
    """

    boundary: object
    params: LimiterParams = field(default_factory=LimiterParams)
    name: str = "ASC"

    def __post_init__(self) -> None:
        if not hasattr(self.boundary, "limit"):
            raise ParameterError("boundary must provide limit(s) (a boundary object)")


def save_controller(controller, path) -> Path:
    """Write a controller as JSON (parameters and the boundary table or closed form).

    The file is written atomically (temporary file + :func:`os.replace`).
    """
    doc = {"format": "assistme_study.controller", "version": 1, **controller.to_dict()}
    path = Path(path)
    write_text(path, json.dumps(doc, indent=2) + "\n")
    return path


def _boundary_from_dict(d: dict):
    kind = d.get("kind")
    if kind == "certified":
        return CertifiedBoundary.from_dict(d)
    if kind == "table":
        return TableBoundary(s=d["s"], v=d["v"], v_top=d["v_top"])
    if kind == "power":
        return PowerBoundary(delta_s=d["delta_s"], exponent=d["exponent"], v_top=d["v_top"])
    raise DataError(f"unknown boundary kind {kind!r}")


def load_controller(path):
    """Read a controller written by :func:`save_controller`."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise DataError(f"{path}: cannot read controller JSON: {exc}") from None
    if doc.get("format") != "assistme_study.controller":
        raise DataError(f"{path}: not an assistme_study controller file")
    kind = doc.get("controller")
    try:
        if kind == "NA":
            return NA()
        params = LimiterParams(**doc["params"])
        b = _boundary_from_dict(doc["boundary"])
        if kind == "RB":
            return RB(delta_s=b.delta_s, v_top=b.v_top, params=params)
        if kind == "ASC":
            return ASC(boundary=b, params=params)
    except (KeyError, TypeError) as exc:
        raise DataError(f"{path}: malformed controller file ({exc})") from None
    raise DataError(f"{path}: unknown controller {kind!r}")
