r"""Closed-loop evaluation in 1-D: the spec §2 model driven by a stochastic driver model.

Each episode starts at rest at ``x = x_lo`` (the obstacle is at ``x_hi``, distance to go
``s = x_hi - x``) and runs for ``horizon_s`` seconds. Every step the driver draws ``v_d`` from
its distribution, the controller gives ``v_r`` from the exact state ``(s, v)`` (perfect
sensing: the sensor layer is tested separately) and the model moves on without grid snapping:

.. math::

    x_{k+1} = \operatorname{clip}(x_k + v_k \Delta t, x_\text{lo}, x_\text{hi}), \quad
    v_{k+1} = \operatorname{clip}(\sigma_1 v_k + \sigma_2
              \operatorname{clip}(v_{r,k}, v_\text{lo}, v_\text{hi}), v_\text{lo}, v_\text{hi}).

A *hit* is a state at the obstacle at speed, ``x = x_hi`` and ``v > v_tol``; *stopped* is the
first state with ``|v| <= v_tol`` within ``stop_distance`` of the obstacle. All controllers of
one driver see the same demand sequences (common random numbers, seeded per driver).
:func:`simulate_episodes` / :func:`closed_loop` are this MDP-step, perfect-sensing case.

The loop as the chair runs it (:func:`simulate_chair`, :func:`evaluate_on_chair`): the same
equations at the control period (default 10 Hz; sigma1, sigma2 re-derived for it by
:meth:`~assistme_study.control.measurement.ControlTiming.plant`), the driver's demand drawn
every model step (0.5 s) and held, the speed measured by a
:class:`~assistme_study.control.measurement.SpeedSensor` (noise, encoder quantisation), the
distance by a :class:`~assistme_study.control.measurement.RangeSensor` (noise, losses, bad
echoes) held at its last valid reading as on the node (so inside the sensors' 0.040 m blind
zone the controller sees the last valid reading), and each command applied after the
latency. Metrics per driver x controller: contact-speed distribution, hit rates at several
thresholds (:data:`HIT_THRESHOLDS`), time to stop, the distance and share of time the demand
is reduced.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .measurement import ControlTiming, RangeSensor, SpeedSensor
from .profiles import PlantParams, chair_plant, chair_profile
from .sensors import nearest_distance, valid_ranges

__all__ = [
    "ClosedLoopResult",
    "simulate_episodes",
    "closed_loop",
    "closed_loop_frame",
    "ChairEpisodes",
    "HIT_THRESHOLDS",
    "chair_plant",
    "simulate_chair",
    "simulate_chair_many",
    "evaluate_on_chair",
    "WORST_CASE_DRIVERS",
    "worst_case_demands",
]


@dataclass(frozen=True)
class ClosedLoopResult:
    """Per-episode outcomes of one driver x controller."""

    driver: str
    controller: str
    seed: int
    horizon_s: float
    hit: np.ndarray
    time_to_hit: np.ndarray
    stopped: np.ndarray
    time_to_stop: np.ndarray

    @property
    def n_episodes(self) -> int:
        return int(self.hit.size)

    @property
    def hit_rate(self) -> float:
        return float(np.mean(self.hit))

    def summary(self) -> dict:
        n = self.n_episodes
        p = self.hit_rate
        tts = self.time_to_stop[self.stopped]
        tth = self.time_to_hit[self.hit]
        return {
            "driver": self.driver,
            "controller": self.controller,
            "n_episodes": n,
            "seed": self.seed,
            "horizon_s": self.horizon_s,
            "hit_rate": p,
            "hit_rate_se": math.sqrt(p * (1 - p) / n),
            "mean_time_to_hit_s": float(np.mean(tth)) if tth.size else math.nan,
            "stop_rate": float(np.mean(self.stopped)),
            "mean_time_to_stop_s": float(np.mean(tts)) if tts.size else math.nan,
        }


def _driver_dist(driver):
    from ..solver.drivers import driver_model

    m = driver_model(driver)
    return m.name, np.asarray(m.values, dtype=float), np.asarray(m.probabilities, dtype=float)


def simulate_episodes(
    controller,
    demands: np.ndarray,
    plant: PlantParams,
    *,
    v_tol: float = 0.02,
    stop_distance: float = 0.3,
):
    """Run episodes for a matrix of demands ``(n_episodes, n_steps)``; return outcome arrays.

    Returns
    -------
    hit, time_to_hit, stopped, time_to_stop : ndarray (n_episodes,)
        Times in seconds (NaN where the event did not happen).
    """
    d = np.asarray(demands, dtype=float)
    if d.ndim != 2:
        raise ParameterError("demands must have shape (n_episodes, n_steps)")
    n, k_max = d.shape
    x = np.full(n, plant.x_lo)
    v = np.zeros(n)
    t_hit = np.full(n, np.nan)
    t_stop = np.full(n, np.nan)
    for k in range(k_max):
        v_r, _ = controller.command_many(plant.x_hi - x, v, d[:, k], 0.0)
        req = np.clip(v_r, plant.v_lo, plant.v_hi)
        x = np.clip(x + v * plant.dt, plant.x_lo, plant.x_hi)
        v = np.clip(plant.sigma1 * v + plant.sigma2 * req, plant.v_lo, plant.v_hi)
        t = (k + 1) * plant.dt
        hit = (x >= plant.x_hi) & (v > v_tol) & np.isnan(t_hit)
        t_hit[hit] = t
        stop = (np.abs(v) <= v_tol) & (plant.x_hi - x <= stop_distance) & np.isnan(t_stop)
        t_stop[stop] = t
    return ~np.isnan(t_hit), t_hit, ~np.isnan(t_stop), t_stop


def closed_loop(
    controllers: Mapping[str, object] | Sequence[object],
    drivers: Sequence = ("expert", "naughty", "blind"),
    *,
    plant: PlantParams,
    n_episodes: int = 1000,
    horizon_s: float = 60.0,
    seed: int = 0,
    v_tol: float = 0.02,
    stop_distance: float = 0.3,
) -> list[ClosedLoopResult]:
    """Evaluate controllers against driver models; one :class:`ClosedLoopResult` per pair.

    Parameters
    ----------
    controllers : mapping name -> controller, or sequence of controllers (named by ``.name``)
        A controller may also be a callable ``driver_name -> controller`` (e.g. an ASC built
        from that driver's own maps).
    drivers : sequence
        Driver names / models accepted by :func:`assistme_study.solver.drivers.driver_model`.
    plant : PlantParams
        Model parameters (take them from the solver: ``PlantParams.from_costmap``).
    n_episodes, horizon_s, seed : int, float, int
    v_tol, stop_distance : float
        Speed tolerance (m/s) for "at rest" and "at speed"; distance (m) for "at the obstacle".
    """
    if int(n_episodes) < 1:
        raise ParameterError(f"n_episodes must be >= 1, got {n_episodes!r}")
    if not (math.isfinite(horizon_s) and horizon_s >= plant.dt):
        raise ParameterError(f"horizon_s must be >= dt, got {horizon_s!r}")
    if not isinstance(controllers, Mapping):
        controllers = {c.name: c for c in controllers}
    n_steps = int(round(horizon_s / plant.dt))
    out = []
    for i, drv in enumerate(drivers):
        name, values, probs = _driver_dist(drv)
        rng = np.random.default_rng([int(seed), i])
        demands = rng.choice(values, size=(int(n_episodes), n_steps), p=probs)
        for cname, ctrl in controllers.items():
            c = ctrl(name) if callable(ctrl) and not hasattr(ctrl, "command_many") else ctrl
            hit, th, st, ts = simulate_episodes(
                c, demands, plant, v_tol=v_tol, stop_distance=stop_distance
            )
            out.append(ClosedLoopResult(name, cname, int(seed), float(horizon_s), hit, th, st, ts))
    return out


def closed_loop_frame(results: Sequence[ClosedLoopResult]):
    """Tidy table (one row per driver x controller) for the report."""
    import pandas as pd

    return pd.DataFrame([r.summary() for r in results])


# ------------------------------------------------------------------ the loop as on the chair

#: Contact-speed thresholds (m/s) of the hit rates the evaluation reports.
HIT_THRESHOLDS = (0.02, 0.05, 0.10)


@dataclass(frozen=True)
class ChairEpisodes:
    """Per-episode outcomes of one driver x controller in :func:`simulate_chair`.

    Attributes
    ----------
    impact_speed : ndarray
        The highest true speed (m/s) while the chair is at the obstacle (``x = x_hi``);
        0 for an episode that never touches it.
    time_to_contact : ndarray
        First time (s) at the obstacle (NaN if never).
    time_to_stop : ndarray
        First time (s) the true speed is within ``stop_tol`` of 0 within ``stop_distance`` of
        the obstacle (NaN if never).
    stop_gap : ndarray
        Distance to the obstacle (m) at that moment (NaN if never).
    reduced_distance : ndarray
        Distance travelled (m) during control periods whose command was below the
        driver's forward demand (the creep fallback out of sensor range included): the
        usability cost.
    reduced_share : ndarray
        Share of the control periods, up to the stop (or the horizon if the chair never
        stops), whose command was reduced.
    first_reduction : ndarray
        Distance to go (m) at the first reduction (NaN if never reduced).
    """

    impact_speed: np.ndarray
    time_to_contact: np.ndarray
    time_to_stop: np.ndarray
    stop_gap: np.ndarray
    reduced_distance: np.ndarray
    reduced_share: np.ndarray
    first_reduction: np.ndarray

    def hit_rate(self, threshold: float) -> float:
        """Share of episodes that touch the obstacle faster than ``threshold`` (m/s)."""
        return float(np.mean(self.impact_speed > threshold))


def simulate_chair(
    controller,
    demands: np.ndarray,
    plant: PlantParams,
    *,
    hold_steps: int = 1,
    latency_steps: int = 0,
    speed_sensor=None,
    range_sensor=None,
    rng: np.random.Generator | None = None,
    stop_tol: float = 0.02,
    stop_distance: float = 0.3,
) -> ChairEpisodes:
    r"""Run the closed loop as on the chair: sampled sensors, held demands, late commands.

    Parameters
    ----------
    controller : Controller
    demands : ndarray, shape (n_episodes, n_draws)
        The driver's demands, each held for ``hold_steps`` control periods (the driver model
        draws once per model step ``dt_model``; at a control period ``dt`` that is
        ``dt_model / dt`` periods).
    plant : PlantParams
        The model at the control period (:func:`chair_plant`).
    hold_steps : int
        Control periods per demand draw.
    latency_steps : int
        Control periods between the measurement a command is computed from and its
        application (commands before the first are 0).
    speed_sensor : SpeedSensor, optional
        Measured speed; ``None`` = the true speed.
    range_sensor : RangeSensor, optional
        Range reading of the distance to go, held at its last valid value (as the node does;
        NaN until the first valid reading, where the controller's fallback applies);
        ``None`` = the true distance.
    rng : numpy.random.Generator, optional
        For the sensors' noise (required when a sensor is given).
    stop_tol, stop_distance : float
        "At rest" is ``|v| <= stop_tol`` within ``stop_distance`` of the obstacle.

    Returns
    -------
    ChairEpisodes

    Notes
    -----
    With ``hold_steps = 1``, ``latency_steps = 0`` and no sensors this is the MDP-step loop of
    :func:`simulate_episodes` (the same states, step by step).
    """
    return simulate_chair_many([controller], demands, plant, hold_steps=hold_steps,
                               latency_steps=latency_steps, speed_sensor=speed_sensor,
                               range_sensor=range_sensor, rng=rng, stop_tol=stop_tol,
                               stop_distance=stop_distance)[0]


class _SharedDraws:
    """A generator proxy that draws for the last axis only and repeats the draws along the
    leading (controller) axis: every controller sees the noise a run of its own would see."""

    def __init__(self, rng: np.random.Generator):
        self._rng = rng

    def normal(self, loc=0.0, scale=1.0, size=None):
        return np.broadcast_to(self._rng.normal(loc, scale, size=size[-1]), size)

    def random(self, size=None):
        return np.broadcast_to(self._rng.random(size=size[-1]), size)


def simulate_chair_many(
    controllers: Sequence[object],
    demands: np.ndarray,
    plant: PlantParams,
    *,
    hold_steps: int = 1,
    latency_steps: int = 0,
    speed_sensor=None,
    range_sensor=None,
    rng: np.random.Generator | None = None,
    stop_tol: float = 0.02,
    stop_distance: float = 0.3,
    front_sensors: int = 1,
    pending: bool = True,
) -> list[ChairEpisodes]:
    """:func:`simulate_chair` for several controllers at once, on the same demands and the same
    sensor noise (common random numbers); one :class:`ChairEpisodes` per controller, equal to
    what :func:`simulate_chair` gives each with a generator in the same state.

    ``pending`` (default True): a controller that predicts with its own pending commands
    (``pending_steps > 0``, the certified law) gets the commands it sent in the last
    ``latency_steps`` periods, oldest first, as the chair's node does; False: it is called
    without them (it then takes them at the top speed).

    ``front_sensors`` range sensors read the distance independently (their own noise and
    losses); the controller gets the nearest of their held readings, as the authors' node did
    with its two front sensors. A range sensor with ``max_loss_run`` never loses more samples
    in a row: the next one is read without loss."""
    d = np.asarray(demands, dtype=float)
    if d.ndim != 2:
        raise ParameterError("demands must have shape (n_episodes, n_draws)")
    hold = int(hold_steps)
    lat = int(latency_steps)
    if hold < 1 or lat < 0:
        raise ParameterError(f"need hold_steps >= 1 and latency_steps >= 0, got {hold}, {lat}")
    if (speed_sensor is not None or range_sensor is not None) and rng is None:
        raise ParameterError("rng is required when a sensor model is given")
    shared = _SharedDraws(rng) if rng is not None else None
    n_c = len(controllers)
    n, n_draws = d.shape
    shape = (n_c, n)
    k_max = n_draws * hold
    dt = plant.dt
    k_s = int(front_sensors)
    if k_s < 1:
        raise ParameterError(f"front_sensors must be >= 1, got {front_sensors!r}")
    x = np.full(shape, plant.x_lo)
    v = np.zeros(shape)
    ranges = None if range_sensor is None else _HeldRanges(range_sensor, k_s, shape)
    queue = [np.zeros(shape) for _ in range(lat)]
    out = _Outcomes(shape, plant, stop_tol=stop_tol, stop_distance=stop_distance)
    v_r = np.empty(shape)
    wants = [bool(pending) and getattr(c, "pending_steps", 0) > 0 for c in controllers]
    for k in range(k_max):
        vd = d[:, k // hold]
        s_true = plant.x_hi - x
        s_meas = s_true if ranges is None else ranges.read(s_true, shared)
        v_meas = v if speed_sensor is None else speed_sensor.measure(v, shared)
        _command_all(controllers, wants, queue, s_meas, v_meas, vd, v_r)
        reduced = (vd > 0) & (v_r < vd - 1e-12)
        out.note_reduction(reduced, s_true)
        if lat:
            queue.append(v_r.copy())
            cmd = queue.pop(0)
        else:
            cmd = v_r
        req = np.clip(cmd, plant.v_lo, plant.v_hi)
        x_new = np.clip(x + v * dt, plant.x_lo, plant.x_hi)
        v_new = np.clip(plant.sigma1 * v + plant.sigma2 * req, plant.v_lo, plant.v_hi)
        out.note_step(reduced, x, x_new, v_new, (k + 1) * dt)
        x, v = x_new, v_new
    return out.episodes(k_max)


class _HeldRanges:
    """The front range sensors' readings, each held at its last valid value as the node does
    (NaN until the first); a sensor with ``max_loss_run`` never loses more samples in a row."""

    def __init__(self, sensor, n_sensors: int, shape: tuple[int, int]):
        self.sensor = sensor
        self.held = np.full((n_sensors, *shape), np.nan)
        self.run = np.zeros((n_sensors, *shape), dtype=np.int64)
        self.max_run = getattr(sensor, "max_loss_run", None)

    def read(self, s_true: np.ndarray, shared) -> np.ndarray:
        """Read every sensor once at the true distances ``s_true``; the nearest held reading."""
        rs, held, run, max_run = self.sensor, self.held, self.run, self.max_run
        for i in range(held.shape[0]):
            r, lost = rs.measure_parts(s_true, shared)
            if max_run is not None:
                lost = np.where(run[i] >= max_run, 0, lost)
                run[i] = np.where(lost > 0, run[i] + 1, 0)
            r = np.where(lost == 1, 0.0, np.where(lost == 2, np.nan, r))
            ok = valid_ranges(r, r_min=rs.r_min, r_max=rs.r_max)
            held[i] = np.where(ok, r, held[i])
        return held[0] if held.shape[0] == 1 else nearest_distance(held, axis=0)


def _command_all(controllers: Sequence[object], wants: list[bool], queue: list[np.ndarray],
                 s_meas: np.ndarray, v_meas: np.ndarray, vd: np.ndarray,
                 v_r: np.ndarray) -> None:
    """Each controller's forward command for its row of measurements, into ``v_r``; one that
    predicts with its pending commands gets the ``queue`` (oldest first)."""
    n = vd.shape[0]
    for c, ctrl in enumerate(controllers):
        if wants[c]:
            q = np.stack([p[c] for p in queue], axis=-1) if queue else np.zeros((n, 0))
            v_r[c] = ctrl.command_many(s_meas[c], v_meas[c], vd, 0.0, pending=q)[0]
        else:
            v_r[c] = ctrl.command_many(s_meas[c], v_meas[c], vd, 0.0)[0]


class _Outcomes:
    """What :func:`simulate_chair_many` records per controller x episode while it runs (the
    fields of :class:`ChairEpisodes` as they accumulate)."""

    def __init__(self, shape: tuple[int, int], plant: PlantParams, *, stop_tol: float,
                 stop_distance: float):
        self.plant, self.stop_tol, self.stop_distance = plant, stop_tol, stop_distance
        self.impact = np.zeros(shape)
        self.t_contact = np.full(shape, np.nan)
        self.t_stop = np.full(shape, np.nan)
        self.gap = np.full(shape, np.nan)
        self.red_dist = np.zeros(shape)
        self.red_steps = np.zeros(shape)
        self.first_red = np.full(shape, np.nan)

    def note_reduction(self, reduced: np.ndarray, s_true: np.ndarray) -> None:
        """Count a reduced period (before the stop) and the distance to go at the first."""
        self.red_steps += reduced & np.isnan(self.t_stop)
        first = reduced & np.isnan(self.first_red)
        self.first_red[first] = s_true[first]

    def note_step(self, reduced: np.ndarray, x: np.ndarray, x_new: np.ndarray,
                  v_new: np.ndarray, t: float) -> None:
        """The distance travelled under a reduced command, the impact speed, the first
        contact and the first stop of the step to ``(x_new, v_new)`` at time ``t``."""
        plant = self.plant
        self.red_dist += np.where(reduced, np.abs(x_new - x), 0.0)
        at = x_new >= plant.x_hi
        self.impact = np.where(at, np.maximum(self.impact, v_new), self.impact)
        new = at & np.isnan(self.t_contact)
        self.t_contact[new] = t
        stop = ((np.abs(v_new) <= self.stop_tol) & (plant.x_hi - x_new <= self.stop_distance)
                & np.isnan(self.t_stop))
        self.t_stop[stop] = t
        self.gap[stop] = (plant.x_hi - x_new)[stop]

    def episodes(self, k_max: int) -> list[ChairEpisodes]:
        """One :class:`ChairEpisodes` per controller (the reduced share up to the stop)."""
        t_stop = self.t_stop
        periods = np.where(np.isnan(t_stop), k_max, np.round(np.nan_to_num(t_stop)
                                                              / self.plant.dt))
        share = self.red_steps / periods
        return [ChairEpisodes(impact_speed=self.impact[c], time_to_contact=self.t_contact[c],
                              time_to_stop=t_stop[c], stop_gap=self.gap[c],
                              reduced_distance=self.red_dist[c], reduced_share=share[c],
                              first_reduction=self.first_red[c])
                for c in range(self.impact.shape[0])]


def _nanstat(fn, a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(fn(a)) if a.size else math.nan


def _episode_row(ep: ChairEpisodes, thresholds) -> dict:
    n = ep.impact_speed.size
    row = {"n_episodes": n}
    for th in thresholds:
        p = ep.hit_rate(th)
        row[f"hit_rate_{th:g}"] = p
        row[f"hit_rate_{th:g}_se"] = math.sqrt(p * (1 - p) / n)
    imp = ep.impact_speed
    row.update({
        "contact_rate": float(np.mean(np.isfinite(ep.time_to_contact))),
        "impact_median_mps": float(np.median(imp)),
        "impact_p90_mps": float(np.quantile(imp, 0.9)),
        "impact_max_mps": float(np.max(imp)),
        "stop_rate": float(np.mean(np.isfinite(ep.time_to_stop))),
        "mean_time_to_stop_s": _nanstat(np.mean, ep.time_to_stop),
        "median_stop_gap_m": _nanstat(np.median, ep.stop_gap),
        "mean_reduced_distance_m": float(np.mean(ep.reduced_distance)),
        "mean_reduced_share": float(np.mean(ep.reduced_share)),
        "median_first_reduction_m": _nanstat(np.median, ep.first_reduction),
    })
    return row


#: The worst-case drivers :func:`evaluate_on_chair` accepts by name.
WORST_CASE_DRIVERS = ("sweep", "full-stick", "re-press")
#: Step (m/s) of the constant-demand sweep.
SWEEP_STEP = 0.05
#: Release-and-re-press schedules: release every this many periods ...
REPRESS_EVERY = 2
#: ... held released for each of these numbers of periods ...
REPRESS_OFF = (1, 2, 3, 5, 8, 13, 21)
#: ... from the start to this time (s; at full stick the chair has met the obstacle or been
#: stopped well before).
REPRESS_UNTIL_S = 20.0


def worst_case_demands(kind: str, v_max: float, n_steps: int, *, step: float = SWEEP_STEP,
                       every: int = REPRESS_EVERY, offs: Sequence[int] = REPRESS_OFF,
                       until: int | None = None):
    """Deterministic demand sequences, one value per control period.

    Parameters
    ----------
    kind : {"sweep", "full-stick", "re-press"}
        ``"sweep"``: constant demands ``step, 2 step, ...`` up to ``v_max`` (and ``v_max``
        itself); ``"full-stick"``: ``v_max`` throughout; ``"re-press"``: full stick, released
        (demand 0) at period ``t`` for ``off`` periods, then full stick again, for every
        ``t = 0, every, 2 every, ...`` and every ``off`` in ``offs`` (one schedule per row: the
        worst moment is the row of the largest contact speed), ``t < until`` (default all).
    v_max : float
    n_steps : int

    Returns
    -------
    list of (label, ndarray (rows, n_steps), info)
        ``info`` per row: ``(release_period, off_periods)`` for re-press, else None.
    """
    if kind == "sweep":
        k = int(math.floor(v_max / step + 1e-9))
        levels = [round(step * (i + 1), 10) for i in range(k)]
        if not levels or levels[-1] < v_max - 1e-9:
            levels.append(float(v_max))
        return [(f"constant {v:.3g} m/s", np.full((1, n_steps), v), None) for v in levels]
    if kind == "full-stick":
        return [(f"full stick {v_max:.3g} m/s", np.full((1, n_steps), float(v_max)), None)]
    if kind == "re-press":
        rows, info = [], []
        for t0 in range(0, n_steps if until is None else min(n_steps, int(until)),
                        int(every)):
            for off in offs:
                d = np.full(n_steps, float(v_max))
                d[t0:t0 + int(off)] = 0.0
                rows.append(d)
                info.append((t0, int(off)))
        return [(f"release and re-press (worst of {len(rows)})", np.array(rows), info)]
    raise ParameterError(f"worst-case driver must be one of {WORST_CASE_DRIVERS}, got {kind!r}")


def evaluate_on_chair(
    controllers: Mapping[str, object] | Sequence[object],
    drivers: Sequence = ("expert", "naughty", "blind"),
    *,
    profile=None,
    params=None,
    timing=None,
    speed_sensor="default",
    range_sensor="default",
    n_episodes: int = 1000,
    horizon_s: float = 60.0,
    seed: int = 0,
    thresholds: Sequence[float] = HIT_THRESHOLDS,
    stop_tol: float = 0.02,
    stop_distance: float = 0.3,
    mdp_step: bool = False,
):
    """Evaluate controllers as the chair runs them; one tidy row per driver x controller.

    Parameters
    ----------
    controllers : mapping name -> controller (or ``driver_name -> controller`` callable)
    drivers : sequence of driver names / models, or worst-case drivers
        Stochastic driver models (:func:`~assistme_study.solver.drivers.driver_model`), and
        the names of :data:`WORST_CASE_DRIVERS` (:func:`worst_case_demands`: a constant-demand
        sweep in 0.05 m/s steps up to the profile's top speed, full stick, release and
        re-press at every moment; demands change at the control period).
    profile : "paper", "deployed", ChairProfile or WheelchairParams, optional
        The chair; sets ``params`` and the number of front sensors (the deployed node takes
        the nearest of two). Default: ``params``.
    params : WheelchairParams, optional
        The vehicle (default: the paper's).
    timing : ControlTiming, optional
        Control rate and latency; default :class:`ControlTiming` (10 Hz, 0.1 s).
    speed_sensor, range_sensor : sensor model, ``"default"`` or None
        ``"default"``: :class:`SpeedSensor` / :class:`RangeSensor` with their documented
        defaults; ``None``: perfect sensing.
    n_episodes, horizon_s, seed : int, float, int
    thresholds : sequence of float
        Contact speeds (m/s) for the hit rates.
    stop_tol, stop_distance : float
    mdp_step : bool
        ``True``: the MDP-step perfect-sensing loop (model ``dt``, no latency, true state),
        whatever ``timing`` and the sensors say.

    Returns
    -------
    pandas.DataFrame
        ``driver, controller, setting, demand`` (``"stochastic"`` or the worst-case kind),
        hit rates (and their binomial standard errors) per threshold, contact rate, impact
        speed median / 90th percentile / max, stop rate, mean time to stop, median rest gap,
        mean reduced-demand distance and share, median distance to go at the first
        reduction; for re-press rows the worst schedule (``worst_release_s``,
        ``worst_off_s``).

    Notes
    -----
    Demands: the driver model draws ``v_d`` once per model step ``params.dt`` (0.5 s) and
    holds it (the model's own definition); every control period sees the held demand. Common
    random numbers: for each driver every controller sees the same demands and the same
    sensor noise stream (seeds ``[seed, i_driver]`` and ``[seed, i_driver, 1]``).
    """
    import pandas as pd

    if int(n_episodes) < 1:
        raise ParameterError(f"n_episodes must be >= 1, got {n_episodes!r}")
    cs = _chair_setting(profile, params, timing, speed_sensor, range_sensor, horizon_s,
                        mdp_step, stop_tol=stop_tol, stop_distance=stop_distance)
    if not isinstance(controllers, Mapping):
        controllers = {c.name: c for c in controllers}
    n_draws = int(math.ceil(horizon_s / cs.params.dt - 1e-9))
    n_steps = n_draws * cs.hold
    rows = []
    for i, drv in enumerate(drivers):
        if isinstance(drv, str) and drv in WORST_CASE_DRIVERS:
            rows += _worst_case_rows(controllers, drv, i, cs, n_steps, n_episodes=n_episodes,
                                     seed=seed, thresholds=thresholds)
        else:
            rows += _stochastic_rows(controllers, drv, i, cs, n_draws, n_episodes=n_episodes,
                                     seed=seed, thresholds=thresholds)
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class _ChairSetting:
    """How :func:`evaluate_on_chair` runs the loop: the vehicle, its model at the control
    period, the periods per demand draw and of latency, the sensors (None: true values), the
    number of front range sensors, what counts as a stop, and the setting's label."""

    params: object
    plant: PlantParams
    hold: int
    latency: int
    speed_sensor: object
    range_sensor: object
    front_sensors: int
    stop_tol: float
    stop_distance: float
    label: str

    def run(self, built: list, demands: np.ndarray, hold_steps: int,
            rng: np.random.Generator) -> list[ChairEpisodes]:
        """:func:`simulate_chair_many` of ``built`` in this setting."""
        return simulate_chair_many(built, demands, self.plant, hold_steps=hold_steps,
                                   latency_steps=self.latency, speed_sensor=self.speed_sensor,
                                   range_sensor=self.range_sensor, rng=rng,
                                   stop_tol=self.stop_tol, stop_distance=self.stop_distance,
                                   front_sensors=self.front_sensors)


def _chair_setting(profile, params, timing, speed_sensor, range_sensor, horizon_s: float,
                   mdp_step: bool, *, stop_tol: float, stop_distance: float) -> _ChairSetting:
    """The loop of :func:`evaluate_on_chair`'s arguments (the MDP step, or the chair's timing
    and sensors), its parameters checked."""
    from ..solver.params import WheelchairParams

    n_front = 1
    if profile is not None:
        prof = chair_profile(profile)
        params, n_front = prof.params, int(prof.front_sensors)
    params = WheelchairParams() if params is None else params
    if not (math.isfinite(horizon_s) and horizon_s >= params.dt):
        raise ParameterError(f"horizon_s must be >= dt, got {horizon_s!r}")
    if mdp_step:
        plant = PlantParams.from_solver(params)
        hold, lat, ss, rs, setting = 1, 0, None, None, "MDP step, perfect sensing"
    else:
        timing = ControlTiming() if timing is None else timing
        plant = chair_plant(params, timing)
        ratio = params.dt / timing.dt
        hold = int(round(ratio))
        if hold < 1 or abs(hold - ratio) > 1e-9:
            raise ParameterError(
                f"the control period {timing.dt:g} s must divide the model step {params.dt:g} s")
        lat = timing.latency_steps
        ss = SpeedSensor() if speed_sensor == "default" else speed_sensor
        rs = RangeSensor(r_min=float(params.range_min), r_max=float(params.range_max)) \
            if range_sensor == "default" else range_sensor
        setting = (f"{timing.rate_hz:g} Hz, latency {timing.latency_s:g} s, "
                   f"{'sensor' if ss is not None else 'true'} speed, "
                   f"{'sensor' if rs is not None else 'true'} range")
    return _ChairSetting(params=params, plant=plant, hold=hold, latency=lat, speed_sensor=ss,
                         range_sensor=rs, front_sensors=n_front, stop_tol=stop_tol,
                         stop_distance=stop_distance, label=setting)


def _build(controllers: Mapping[str, object], driver: str) -> list:
    """The controllers for ``driver`` (a ``driver_name -> controller`` callable is called)."""
    return [c(driver) if callable(c) and not hasattr(c, "command_many") else c
            for c in controllers.values()]


def _worst_case_rows(controllers: Mapping[str, object], drv: str, i: int, cs: _ChairSetting,
                     n_steps: int, *, n_episodes: int, seed: int, thresholds) -> list[dict]:
    """Rows of the worst-case driver ``drv`` (the ``i``-th driver): one per demand case and
    controller; re-press rows name the worst schedule."""
    plant = cs.plant
    rows = []
    cases = worst_case_demands(drv, float(cs.params.v_max), n_steps, every=REPRESS_EVERY,
                               until=int(round(REPRESS_UNTIL_S / plant.dt)))
    for j, (label, dem, info) in enumerate(cases):
        built = _build(controllers, label)
        reps = 1 if drv == "re-press" else int(n_episodes)
        d = np.repeat(dem, reps, axis=0)
        rng = np.random.default_rng([int(seed), i, 1, j])
        eps = cs.run(built, d, 1, rng)
        for cname, ep in zip(list(controllers), eps, strict=True):
            row = {"driver": label, "controller": cname, "setting": cs.label,
                   "demand": drv, "seed": int(seed), **_episode_row(ep, thresholds)}
            if info is not None:
                w = int(np.argmax(ep.impact_speed))
                row["worst_release_s"] = info[w][0] * plant.dt
                row["worst_off_s"] = info[w][1] * plant.dt
            rows.append(row)
    return rows


def _stochastic_rows(controllers: Mapping[str, object], drv, i: int, cs: _ChairSetting,
                     n_draws: int, *, n_episodes: int, seed: int, thresholds) -> list[dict]:
    """Rows of the stochastic driver model ``drv`` (the ``i``-th driver), one per controller,
    on common demands and sensor noise."""
    name, values, probs = _driver_dist(drv)
    demands = np.random.default_rng([int(seed), i]).choice(
        values, size=(int(n_episodes), n_draws), p=probs)
    built = _build(controllers, name)
    rng = np.random.default_rng([int(seed), i, 1])
    eps = cs.run(built, demands, cs.hold, rng)
    return [{"driver": name, "controller": cname, "setting": cs.label,
             "demand": "stochastic", "seed": int(seed), **_episode_row(ep, thresholds)}
            for cname, ep in zip(list(controllers), eps, strict=True)]
