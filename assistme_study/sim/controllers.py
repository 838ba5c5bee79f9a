r"""Controller sets for the simulator: the study's controllers as deployed, or the toolkit's.

``"paper"`` -- what the participants of the paper's study drove (the authors' public ROS node,
``shared_control_policy_iter_PMspeed5_node.cpp``, and the spec's section 7):

- **sensing**: only the two front-facing ultrasonic sensors (2 and 3 of the chair's 12), each
  reading held at its last valid value (valid in ``[0.040, 2.838]`` m), readings reported in
  whole centimetres (the node divides an ``Int16`` by 100); the distance to go is the nearer
  held reading, the other one if only one sensor has ever been valid, and with neither the
  demand passes unchanged (``fallback="passthrough"``);
- **ASC**: the quadratic boundary :math:`v_\text{bnd}(s) = v_\text{max}\,(s/\Delta s)^2` for
  :math:`s < \Delta s = 0.85` m with :math:`v_\text{max}` = 1.6 mph = 0.715 m/s (the profile
  ``ADAPT, speed 5`` of the study's chair), applied by the exact switching law (``blend = 0``,
  ``gate = "state"``): if :math:`s < \Delta s`, :math:`v > v_\text{bnd}` and
  :math:`v_d > v_\text{bnd}` then :math:`v_r = v_\text{bnd}`,
  :math:`\omega_r = \omega_d v_r / v_d`;
- **RB**: the paper only cites the authors' earlier rule-based limiter; we take the linear
  boundary the same node carries as its first variant, :math:`v_\text{max}\,s/\Delta s`, with
  the same sensing, depth, law and fallback (so the two assisted conditions differ only in the
  boundary's shape);
- **the chair**: the profile's forward speed 0.715 m/s, backward 0.32 m/s and turn rate
  1.0 rad/s (the node's ``Profile_*`` constants, "experimentally identified"); the two
  sensors on the front edge, 0.20 m apart, both facing ahead (the node does not give their
  mounting: our choice).

``"toolkit"`` -- today's default set (:func:`default_controllers`):
NA, RB, and ASC with the certified boundary on the naughty child's converged maps, each
wrapped in :class:`~assistme_study.control.twod.ASC2D` over the three front sensors (-45, 0, 45
degrees), on the model's profile (0.536 m/s). RB sees the paper's parabolic distance to go;
the certified ASC runs the certified 2-D law (the footprint's corridor distance, the commands
it sent that are still pending, the chair's turn rate; the turn limited only where the turned
footprint would lack room to stop), which keeps its 1-D certificate for frontal obstacles.

Why the difference matters: with the toolkit's three sensors the side sensors cause almost all
of RB's demand reductions (the chair slows for what is beside it; the certified ASC's corridor
ignores an echo that cannot lie in the footprint's path), while the deployed node sees only
what is ahead.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..errors import ParameterError
from .geometry import Chair

__all__ = ["CONTROLLER_SETS", "ControllerSet", "controller_set", "paper_controllers",
           "default_controllers",
           "NODE_DELTA_S", "NODE_V_MAX", "NODE_OMEGA_MAX", "NODE_V_MIN", "PAPER_CHAIR"]

CONTROLLER_SETS = ("paper", "toolkit")
#: The node's depth of the assist region, ``deltax`` (m).
NODE_DELTA_S = 0.85
#: The study's profile: forward 1.6 mph (m/s), backward 0.32 m/s, turn rate 1.0 rad/s.
NODE_V_MAX = 1.6 * 0.44704
NODE_V_MIN = -0.32
NODE_OMEGA_MAX = 1.0
#: Resolution of the node's range readings (whole centimetres), m.
NODE_RANGE_RESOLUTION = 0.01


def _paper_chair() -> Chair:
    from ..control.twod import SensorLayout

    return Chair(layout=SensorLayout(angles_deg=(0.0, 0.0)), sensor_y=(-0.10, 0.10))


#: The study's chair as the simulator mounts it: two front sensors facing ahead.
PAPER_CHAIR = _paper_chair()


def node_params():
    """:class:`~assistme_study.control.LimiterParams` of the authors' node: the exact law on
    the measured speed, no reading -> the demand unchanged."""
    from ..control import LimiterParams

    return LimiterParams(fallback="passthrough", blend=0.0, gate="state", speed_tol=0.0)


def paper_controllers() -> dict[str, Any]:
    """NA, RB (linear) and ASC (quadratic) of the authors' node, as 1-D controllers of the
    nearest front reading (see the module docstring)."""
    from ..control import ASC, NA, RB, PowerBoundary

    p = node_params()
    return {"NA": NA(), "RB": RB(delta_s=NODE_DELTA_S, v_top=NODE_V_MAX, params=p),
            "ASC": ASC(PowerBoundary(delta_s=NODE_DELTA_S, exponent=2.0, v_top=NODE_V_MAX),
                       params=p)}


def default_controllers() -> dict[str, Any]:
    """The three controllers of the study, built through the public API as on the chair.

    NA: ``am.NA()``; RB: ``am.RB()`` (linear limiter, 0.85 m); ASC: ``am.ASC`` with the
    toolkit's certified boundary of :func:`~assistme_study.control.boundary.asc_boundary` on
    the naughty child's grid-converged maps (:func:`~assistme_study.control.converged.
    converged_maps`, solved once and cached: the toolkit's default controller, as
    ``assistme-study controller`` builds it). On the simulated chair (``distance="2d"``) the
    certified ASC runs the certified 2-D law of :class:`~assistme_study.control.ASC2D`
    (corridor distance, the pending commands it sent, the turn left to the driver except where
    it could sweep the footprint into an echo); RB the paper's parabolic distance to go.
    """
    from ..control import ASC, NA, RB, asc_boundary, converged_maps

    return {"NA": NA(), "RB": RB(), "ASC": ASC(asc_boundary(converged_maps("naughty")))}


@dataclass(frozen=True)
class ControllerSet:
    """What a simulated study drives: controllers, what they see, the chair and its profile.

    Attributes
    ----------
    name : str
    controllers : dict
        Condition name -> controller.
    distance : {"2d", "nearest"}
        ``"nearest"``: each controller gets the nearest held reading (the node);
        ``"2d"``: wrapped in :class:`~assistme_study.control.twod.ASC2D`.
    chair : Chair
    v_max, v_min, omega_max : float or None
        The profile's limits (None: the model's :class:`~assistme_study.solver.params.
        WheelchairParams`).
    range_resolution : float or None
        Resolution of the range readings (None: the sensor model's default).
    notes : tuple of str
    """

    name: str
    controllers: dict = field(repr=False)
    distance: str
    chair: Chair
    v_max: float | None = None
    v_min: float | None = None
    omega_max: float | None = None
    range_resolution: float | None = None
    notes: tuple[str, ...] = ()


def controller_set(name: str) -> ControllerSet:
    """The controller set ``"paper"`` or ``"toolkit"`` (see the module docstring).

    Examples
    --------
    >>> cs = controller_set("paper")
    >>> sorted(cs.controllers), cs.distance, round(cs.v_max, 3), cs.chair.layout.angles_deg
    (['ASC', 'NA', 'RB'], 'nearest', 0.715, (0.0, 0.0))
    """
    if name == "paper":
        return ControllerSet(
            name="paper", controllers=paper_controllers(), distance="nearest",
            chair=PAPER_CHAIR, v_max=NODE_V_MAX, v_min=NODE_V_MIN, omega_max=NODE_OMEGA_MAX,
            range_resolution=NODE_RANGE_RESOLUTION,
            notes=("controller set 'paper': the authors' deployed node (two front sensors, "
                   "nearest held reading, quadratic ASC boundary of depth 0.85 m, v_max 0.715 "
                   "m/s, exact law, no reading -> demand unchanged) and RB as its linear "
                   "variant; chair profile 0.715 m/s, 1.0 rad/s",))
    if name == "toolkit":
        return ControllerSet(name="toolkit", controllers=default_controllers(), distance="2d",
                             chair=Chair())
    raise ParameterError(f"controller_set must be one of {', '.join(CONTROLLER_SETS)}, got "
                         f"{name!r}")
