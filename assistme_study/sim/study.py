r"""A simulated study: a pool of participants drives a circuit under NA, RB and ASC.

:func:`simulate_study` draws the participants, randomises each one's order of the conditions,
runs every trial with the vectorised runner of :mod:`.engine` and returns a frozen
:class:`SimulationResult`: ``.trials`` is the validated :class:`~assistme_study.ingest.
TrialTable` that :func:`assistme_study.analyse` takes; :meth:`SimulationResult.write` writes
the files ``assistme-study simulate`` writes.

Seeding: participant ``i`` (0-based) owns the :class:`numpy.random.SeedSequence` with
``spawn_key=(i,)`` under the study's seed -- the ``i``-th child ``SeedSequence(seed).spawn``
would give -- and its children: ``(i, 0)`` for the traits and the order of conditions,
``(i, 1 + c)`` for the trial in condition ``c`` (by the position of the condition in
``conditions``, not by when it is driven). A participant's trials therefore do not change
when the pool grows, nor when the runner batches them differently.
"""

from __future__ import annotations

import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from .circuit import Circuit, load_circuit
from .controllers import default_controllers
from .engine import LOG_COLUMNS, DriveSpec, run_trials, yaw_time_constant
from .geometry import Chair
from .pool import TRAITS, Pool, draw_participant, load_pool

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from ..ingest import TrialTable

__all__ = ["simulate_study", "SimulationResult", "default_controllers", "CONDITIONS"]

CONDITIONS = ("NA", "RB", "ASC")


@dataclass(frozen=True)
class SimulationResult:
    """The outcome of :func:`simulate_study`.

    Attributes
    ----------
    trials : TrialTable
        One row per participant x condition (``time_s``, ``collisions``), with ``trial`` and
        ``order`` in ``trials.trials``: what :func:`assistme_study.analyse` takes.
    logs : pandas.DataFrame
        Every sample of every trial (the trial-log format of :func:`assistme_study.
        load_trials`, plus ``vr_mps, omegar_radps``: the controller's command).
    pool : pandas.DataFrame
        One row per participant: kind, drawn traits, order of conditions.
    contacts : pandas.DataFrame
        One row per contact episode: where, when, which obstacle, impact speed, and its
        ``kind`` (:func:`~assistme_study.sim.contacts.classify_contact`).
    summary : pandas.DataFrame
        One row per trial: time, collisions, completed, share of samples with the demand
        reduced, impact speeds.
    circuit : Circuit
    pool_spec : Pool
    seed : int
    settings : dict
    notes : tuple of str
    """

    trials: TrialTable
    logs: pd.DataFrame
    pool: pd.DataFrame
    contacts: pd.DataFrame
    summary: pd.DataFrame
    circuit: Circuit
    pool_spec: Pool
    seed: int
    settings: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        """One row per trial (a copy of :attr:`summary`)."""
        return self.summary.copy()

    def controller_table(self) -> pd.DataFrame:
        """Per controller: collisions per trial, impact speed (median, 90th percentile),
        completion time (mean, median), share of time with the demand reduced (mean).

        Impact speeds are over all contact episodes of the condition (NaN where there is none).
        """
        import pandas as pd

        rows = []
        for cond in self.settings["conditions"]:
            s = self.summary[self.summary["condition"] == cond]
            imp = self.contacts.loc[self.contacts["condition"] == cond, "impact_speed_mps"]
            rows.append({
                "condition": cond,
                "trials": len(s),
                "collisions_per_trial": float(s["collisions"].mean()),
                "share_trials_with_collision": float((s["collisions"] > 0).mean()),
                "impact_speed_median_mps": float(imp.median()) if len(imp) else math.nan,
                "impact_speed_p90_mps": float(imp.quantile(0.9)) if len(imp) else math.nan,
                "time_mean_s": float(s["time_s"].mean()),
                "time_median_s": float(s["time_s"].median()),
                "reduced_share": float(s["reduced_share"].mean()),
                "completed": int(s["completed"].sum()),
            })
        return pd.DataFrame(rows)

    # ----------------------------------------------------------------------------------
    def trials_csv(self) -> str:
        """``trials.csv``: long format, one row per participant x condition x trial."""
        cols = ["participant", "condition", "trial", "order", "time_s", "collisions",
                "completed"]
        s = self.summary
        lines = [",".join(cols)]
        for r in s.itertuples(index=False):
            lines.append(f"{r.participant},{r.condition},{r.trial},{r.order},"
                         f"{r.time_s:.3f},{r.collisions},{int(r.completed)}")
        return "\n".join(lines) + "\n"

    def log_csvs(self) -> dict[str, str]:
        """``logs/<participant>.csv`` texts, one file per participant, samples in time order."""
        out = {}
        fmt_tail = ",".join(["%.3f", "%d"] + ["%.4f"] * (len(LOG_COLUMNS) - 2))
        header = ",".join(("participant", "condition", "trial", *LOG_COLUMNS))
        arr = self.logs[list(LOG_COLUMNS)].to_numpy()
        keys = self.logs[["participant", "condition", "trial"]].to_numpy()
        order = self.summary.sort_values(["participant", "order"])
        bounds = self.settings["_log_bounds"]
        for p, grp in order.groupby("participant", sort=False):
            buf = io.StringIO()
            buf.write(header + "\n")
            for r in grp.itertuples(index=False):
                a, b = bounds[(r.participant, r.condition)]
                k = keys[a]
                np.savetxt(buf, arr[a:b], fmt=f"{k[0]},{k[1]},{k[2]}," + fmt_tail)
            out[str(p)] = buf.getvalue()
        return out

    def pool_json(self) -> str:
        """``pool.json``: the pool's definition, the seed and each participant's draws."""
        doc = {
            "format": "assistme_study.simulated_pool", "version": 1, "seed": self.seed,
            "pool": self.pool_spec.to_dict(), "circuit": self.circuit.to_dict(),
            "settings": {k: v for k, v in self.settings.items() if not k.startswith("_")},
            "participants": [
                {k: (v if not isinstance(v, np.generic) else v.item()) for k, v in r.items()}
                for r in self.pool.to_dict(orient="records")
            ],
        }
        return json.dumps(doc, indent=2) + "\n"

    def write(self, out, *, contacts: bool = True) -> list[str]:
        """Write ``trials.csv``, ``logs/*.csv``, ``pool.json`` (and ``contacts.csv``) into
        ``out``, all or nothing (:func:`assistme_study._io.output_dir`)."""
        from .._io import output_dir

        if not self.settings.get("logs", True):
            raise ParameterError("this study was simulated with logs=False: it has no samples "
                                 "to write")
        written = []
        sources = [s for s in (self.pool_spec.source, self.circuit.source) if os.path.isfile(s)]
        with output_dir(out, kind="simulate", inputs=sources) as stage:  # never over its inputs
            (stage / "trials.csv").write_text(self.trials_csv(), encoding="utf-8")
            (stage / "logs").mkdir()
            for p, text in self.log_csvs().items():
                (stage / "logs" / f"{p}.csv").write_text(text, encoding="utf-8")
                written.append(os.path.join("logs", f"{p}.csv"))
            (stage / "pool.json").write_text(self.pool_json(), encoding="utf-8")
            if contacts:
                (stage / "contacts.csv").write_text(
                    self.contacts.to_csv(index=False, lineterminator="\n", float_format="%.4f"),
                    encoding="utf-8")
        return ["trials.csv", *written, "pool.json"] + (["contacts.csv"] if contacts else [])

    def _repr_html_(self) -> str:  # pragma: no cover - notebook display
        return (f"<p><b>SimulationResult</b>: {self.trials.participants.__len__()} "
                f"participants ({self.pool_spec.name}) on {self.circuit.name}, seed "
                f"{self.seed}</p>" + self.controller_table().to_html(index=False))


def _setup(*, pool, circuit, rate_hz, latency_s, controllers, controller_set, conditions,
           range_sensor, speed_sensor, chair, params, distance, max_time_s):
    """Validate and resolve everything a batch of trials shares (see :func:`simulate_study`).

    Returns ``(spec, circuit, pool, conditions, run_controllers, controller_set_name)``.
    """
    from ..control import ASC2D, ControlTiming, RangeSensor, SpeedSensor
    from ..solver.params import WheelchairParams

    timing = ControlTiming(rate_hz=rate_hz, latency_s=latency_s)
    circ = load_circuit(circuit)
    pl = load_pool(pool)
    set_name = None
    omega_max = None
    if controllers is not None:
        if controller_set is not None:
            raise ParameterError("give controllers or controller_set, not both")
        ctrls = dict(controllers)
        distance = distance or "2d"
    else:
        from .controllers import controller_set as _set

        if distance is not None:
            raise ParameterError("distance applies to explicit controllers only (a "
                                 "controller set says what its controllers see)")
        set_name = controller_set or default_controller_set(pl)
        cs = _set(set_name)
        ctrls = dict(cs.controllers)
        distance = cs.distance
        if chair is None:
            chair = cs.chair
        if params is None and cs.v_max is not None:
            from ..solver.params import WheelchairParams as _WP

            params = _WP(v_max=cs.v_max, v_min=cs.v_min)
            omega_max = cs.omega_max
        if range_sensor is None and cs.range_resolution is not None:
            range_sensor = RangeSensor(resolution=cs.range_resolution)
    plant = timing.plant(params or WheelchairParams())
    conds = tuple(conditions) if conditions is not None else tuple(ctrls)
    missing = [c for c in conds if c not in ctrls]
    if missing or not conds or len(set(conds)) != len(conds):
        raise ParameterError(f"conditions {list(conds)} must be distinct names of controllers "
                             f"{list(ctrls)}")
    chair = chair or Chair()
    spec = DriveSpec(timing=timing, range_sensor=range_sensor or RangeSensor(),
                     speed_sensor=speed_sensor or SpeedSensor(), chair=chair,
                     sigma1=float(plant.sigma1), sigma2=float(plant.sigma2),
                     v_min=float(plant.v_min), v_max=float(plant.v_max),
                     omega_max=float(omega_max if omega_max is not None else plant.omega_max),
                     max_time_s=float(max_time_s), distance=distance,
                     turn_tau_s=yaw_time_constant(plant))
    # "2d": each controller on the chair's sensors; a certified law gets the footprint too
    # (its corridor distance and turn rule, ASC2D), the others the paper's parabolic paths
    fp = chair.footprint() if distance == "2d" else None
    run_ctrls = [ASC2D(ctrls[c], chair.layout, footprint=fp) if distance == "2d" else ctrls[c]
                 for c in conds]
    return spec, circ, pl, conds, run_ctrls, set_name


def _draw_rows(pl: Pool, seed: int, indices, conds: Sequence[str], v_max: float):
    """Participants ``indices`` (0-based) of a study seeded ``seed``: their draws and one row
    per condition (traits adjusted for practice, the trial's seed, (label, condition, order)).
    A participant's rows depend on ``seed``, its index and ``conds`` only."""
    n_c = len(conds)
    # draw participants: traits, kind, order of conditions
    people = []
    row_traits = {t: [] for t in TRAITS}
    row_seeds = []
    row_meta = []  # (participant, condition, order)
    for i in indices:
        label = f"P{i + 1:03d}"
        ss = _participant_seed(seed, i).spawn(1 + n_c)
        g = np.random.default_rng(ss[0])
        drawn = draw_participant(pl, g)
        order = g.permutation(n_c)  # order[k] = index of the condition driven k-th
        position = np.empty(n_c, dtype=int)
        position[order] = np.arange(n_c)
        people.append({"participant": label, **drawn,
                       "order": " ".join(conds[k] for k in order)})
        for c in range(n_c):
            f = (1.0 + pl.practice) ** position[c]
            for t in TRAITS:
                val = drawn[t]
                if t == "v_pref":
                    val = min(val * f, v_max)
                elif t in ("steer_noise", "speed_noise"):
                    val = val / f
                row_traits[t].append(val)
            row_seeds.append(ss[1 + c])
            row_meta.append((label, conds[c], int(position[c]) + 1))
    return people, row_traits, row_seeds, row_meta


def default_controller_set(pool: Pool) -> str:
    """The controller set a pool is simulated with by default: the one its calibration used,
    else ``"paper"`` for the ``experienced`` pool (the study's participants drove the
    authors' node) and ``"toolkit"`` otherwise."""
    cal = getattr(pool, "calibration", None) or {}
    if cal.get("controller_set"):
        return str(cal["controller_set"])
    return "paper" if pool.name == "experienced" else "toolkit"


def _participant_seed(seed: int, i: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=(i,))


def simulate_study(participants: int = 4, *, seed: int = 0,
                   pool: str | os.PathLike | Pool = "experienced",
                   circuit: str | os.PathLike | Circuit = "study",
                   rate_hz: float = 10.0, latency_s: float = 0.1,
                   controllers: Mapping[str, Any] | None = None,
                   conditions: Sequence[str] | None = None,
                   range_sensor=None, speed_sensor=None, chair: Chair | None = None,
                   params=None, distance: str | None = None, max_time_s: float = 900.0,
                   vectorise: bool = True, progress=None, controller_set: str | None = None,
                   record_inputs: bool = False, workers: int | None = None,
                   scheduler: str | None = None, chunk_size: int = 250,
                   timeout: float = 10.0, processes: bool = True,
                   logs: bool = True) -> SimulationResult:
    """Simulate a within-subject study on a circuit.

    Parameters
    ----------
    participants : int
        Number of participants (>= 1).
    seed : int
        Root seed (>= 0). Same seed, same results (and the same bytes on disk).
    pool : str, path or Pool
        ``"experienced"``, ``"impaired"`` or a pool file (see :mod:`.pool`).
    circuit : str, path or Circuit
        ``"study"``, ``"corridor"`` or a circuit file (see :mod:`.circuit`).
    rate_hz, latency_s : float
        Control rate and command latency (:class:`~assistme_study.control.measurement.
        ControlTiming`); the simulation steps at the control rate.
    controllers : mapping name -> controller, optional
        Explicit controllers (any object with the controllers' ``command_many(distance, v,
        v_d, omega_d)``), driven with ``distance``, ``chair`` and ``params`` as given (default
        "2d", :class:`Chair`, the model's profile). Without them ``controller_set`` applies.
    controller_set : {"paper", "toolkit"}, optional
        Used when ``controllers`` is not given (see :mod:`.controllers`): ``"paper"`` -- the
        authors' deployed node + RB on the study's chair and profile; ``"toolkit"`` -- the
        three :func:`default_controllers` through :class:`~assistme_study.control.ASC2D`.
        Default: the pool's calibration set if it has one, else ``"paper"`` for the
        ``experienced`` pool and ``"toolkit"`` otherwise. ``chair``, ``params`` and
        ``range_sensor`` given explicitly replace the set's.
    conditions : sequence of str, optional
        Which of ``controllers`` to run, in analysis order (default: all, in their order).
    range_sensor, speed_sensor : optional
        :class:`~assistme_study.control.measurement.RangeSensor` / ``SpeedSensor``
        (default: their defaults).
    chair : Chair, optional
        Footprint and sensor mounting.
    params : WheelchairParams, optional
        The vehicle (default: the paper's); sigma1, sigma2 are re-derived for ``1/rate_hz``.
    distance : {"2d", "nearest"}, optional
        What explicit ``controllers`` see: ``"2d"`` (default) wraps them in
        :class:`~assistme_study.control.ASC2D` (readings -> distance to go along a parabolic
        path, the paper's 2-D extension); ``"nearest"``: the nearest held reading (the
        authors' node). Only with ``controllers``.
    max_time_s : float
        A trial not finished by then stops there (``completed = 0``; noted).
    vectorise : bool
        True: all trials in one batch. False: one batch per participant (the benchmark's
        baseline; same results).
    progress : callable, optional
        ``progress(done, total)`` in trials.
    workers, scheduler : optional
        Run on a local Dask cluster of ``workers`` processes, or on the existing cluster at
        ``scheduler`` (``tcp://HOST:PORT``; needs the ``[dask]`` extra): participants in chunks
        of ``chunk_size``, each participant with its own seeds, so the result is the same,
        byte for byte, as in-process. ``timeout``: seconds to wait for the scheduler;
        ``processes=False``: the local cluster's workers are threads of this process.
    logs : bool
        Keep every sample (default). False: the trials, contacts and summary only (``logs``
        empty; :meth:`SimulationResult.write` refuses), for studies whose samples would not
        fit in memory (10,000 participants hold about 3 GB of samples); the same outcomes.
    record_inputs : bool
        Keep what the controllers were given (raw readings, measured speed) per sample in
        ``settings["_inputs"][(participant, condition)]`` (for checking a controller's law).

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> import assistme_study as am
    >>> res = am.simulate_study(2, seed=1, circuit="corridor", max_time_s=20)
    >>> res.trials.conditions, len(res.trials), float(res.summary["time_s"].max())
    (('NA', 'RB', 'ASC'), 6, 20.0)
    >>> res.notes[0][:42]
    '6 trial(s) did not finish within 20 s and '
    """
    import pandas as pd

    from ..ingest import trials_from_frame

    workers, scheduler, capped = _check_options(participants, seed, workers, scheduler,
                                                chunk_size, distance, max_time_s)
    spec, circ, pl, conds, run_ctrls, set_name = _setup(
        pool=pool, circuit=circuit, rate_hz=rate_hz, latency_s=latency_s,
        controllers=controllers, controller_set=controller_set, conditions=conditions,
        range_sensor=range_sensor, speed_sensor=speed_sensor, chair=chair, params=params,
        distance=distance, max_time_s=max_time_s)
    from .._limits import check_simulation
    from .circuit import check_fits

    check_simulation(int(participants), len(conds), spec.timing.rate_hz, float(max_time_s),
                     logs=bool(logs))
    check_fits(circ, rear=spec.chair.rear, front=spec.chair.front,
               half_width=spec.chair.half_width)
    n_c = len(conds)
    people, row_traits, row_seeds, row_meta = _draw_rows(pl, seed, range(participants), conds,
                                                         spec.v_max)
    n = len(row_seeds)
    cond_idx = np.array([conds.index(m[1]) for m in row_meta])
    traits = {t: np.array(v) for t, v in row_traits.items()}

    dask = workers is not None or scheduler is not None
    batches = _batches(participants, n_c, n, chunk_size=chunk_size, dask=dask,
                       vectorise=vectorise)
    jobs = _jobs(batches, traits, cond_idx, row_seeds, n_c)
    if dask:
        from ._dask import run_batches

        per = int(chunk_size)
        outs = run_batches(spec, circ, run_ctrls, jobs, record_inputs=record_inputs,
                           workers=workers, scheduler=scheduler, timeout=timeout,
                           processes=processes, keep_log=logs,
                           progress=(None if progress is None else
                                     lambda d: progress(min(d * per * n_c, n), n)))
    else:
        outs = _run_in_process(spec, circ, run_ctrls, jobs, batches, n=n, progress=progress,
                               record_inputs=record_inputs, logs=logs)
    results = {}
    for out, rows in zip(outs, batches, strict=True):
        for local, r in enumerate(rows):
            results[int(r)] = (out, local)
    logs_df, summary, contacts, bounds = _assemble(results, row_meta, people, n_c=n_c,
                                                   dt=spec.timing.dt, circ=circ,
                                                   chair=spec.chair, logs=logs)
    notes = _study_notes(capped, pl, summary, max_time_s)
    table = trials_from_frame(summary, conditions=conds, name="<simulation>")
    if notes:
        table = replace(table, notes=tuple(table.notes) + tuple(notes))
    settings = {"participants": participants, "conditions": list(conds), "rate_hz": rate_hz,
                "latency_s": latency_s, "distance": distance, "max_time_s": max_time_s,
                "circuit": circ.name, "pool": pl.name, "controller_set": set_name,
                "logs": bool(logs), "_log_bounds": bounds}
    if record_inputs:
        settings["_inputs"] = {(row_meta[r][0], row_meta[r][1]):
                               results[r][0].inputs[results[r][1]] for r in range(n)}
    return SimulationResult(trials=table, logs=logs_df, pool=pd.DataFrame(people),
                            contacts=contacts, summary=summary, circuit=circ, pool_spec=pl,
                            seed=int(seed), settings=settings, notes=tuple(notes))


def _check_options(participants, seed, workers, scheduler, chunk_size, distance, max_time_s):
    """Refuse impossible run options; the workers capped at the machine's cores:
    ``(workers, scheduler, notes)``."""
    if isinstance(participants, bool) or not isinstance(participants, int | np.integer) \
            or participants < 1:
        raise ParameterError(f"participants must be an integer >= 1, got {participants!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ParameterError(f"seed must be an integer >= 0, got {seed!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or not 1 <= workers <= 256):
        raise ParameterError(f"workers must be a whole number in [1, 256], got {workers!r}")
    if workers is not None and scheduler is not None:
        raise ParameterError("give workers (a local Dask cluster) or scheduler (an existing "
                             "one), not both")
    from .._dask import check_scheduler, cores

    if scheduler is not None:
        scheduler = check_scheduler(scheduler)
    capped = []
    if workers is not None and workers > cores():
        capped.append(f"workers: {workers:,} asked for, capped at this machine's {cores()} "
                      f"cores (more worker processes than cores only wait)")
        workers = cores()
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ParameterError(f"chunk_size must be a whole number >= 1, got {chunk_size!r}")
    if distance is not None and distance not in ("2d", "nearest"):
        raise ParameterError(f"distance must be '2d' or 'nearest', got {distance!r}")
    if not (isinstance(max_time_s, int | float) and math.isfinite(max_time_s)
            and max_time_s > 0):
        raise ParameterError(f"max_time_s must be a number > 0, got {max_time_s!r}")
    return workers, scheduler, capped


def _batches(participants, n_c, n, *, chunk_size, dask, vectorise) -> list[np.ndarray]:
    """The rows (participant-major, ``n_c`` per participant) of each batch the runner
    advances together."""
    if dask:  # participants in chunks (each keeps its own seeds: the same trials)
        per = int(chunk_size)
        return [np.arange(i * n_c, min(i + per, participants) * n_c)
                for i in range(0, participants, per)]
    if vectorise:
        return [np.arange(n)]
    return [np.arange(i * n_c, (i + 1) * n_c) for i in range(participants)]


def _jobs(batches, traits, cond_idx, row_seeds, n_c) -> list[tuple]:
    """Each batch's traits, rows per condition and seeds, as the runner takes them."""
    jobs = []
    for rows in batches:
        sub_tr = {t: v[rows] for t, v in traits.items()}
        rows_of = [np.flatnonzero(cond_idx[rows] == c) for c in range(n_c)]
        jobs.append((sub_tr, rows_of, [row_seeds[r] for r in rows]))
    return jobs


def _run_in_process(spec, circ, run_ctrls, jobs, batches, *, n, progress, record_inputs,
                    logs) -> list:
    """Run the batches one after the other in this process (progress over all of them)."""
    outs = []
    done_so_far = 0
    for (sub_tr, rows_of, seeds_b), rows in zip(jobs, batches, strict=True):
        def prog(d, total, base=done_so_far):
            if progress is not None:
                progress(base + d, n)

        outs.append(run_trials(spec, circ, sub_tr, run_ctrls, rows_of, seeds_b,
                               progress=prog, record_inputs=record_inputs,
                               keep_log=logs))
        done_so_far += rows.size
    return outs


def _assemble(results, row_meta, people, *, n_c, dt, circ, chair, logs):
    """The runner's rows as tables: ``(logs, summary, contacts, log_bounds)``, the contacts
    classified where the samples are kept."""
    import pandas as pd

    n = len(row_meta)
    summary_rows, log_parts, contact_rows = [], [], []
    bounds = {}
    pos = 0
    names = circ.rect_names
    for r in range(n):
        out, local = results[r]
        label, cond, order = row_meta[r]
        if logs:
            lg = out.log[local]
            # round time exactly as it is written, so files and tables agree
            lg[:, 0] = np.round(np.arange(lg.shape[0]) * dt, 3)
            bounds[(label, cond)] = (pos, pos + lg.shape[0])
            pos += lg.shape[0]
            log_parts.append(lg)
        imps = [cr[4] for cr in out.contacts if cr[0] == local]
        summary_rows.append({
            "participant": label, "condition": cond, "trial": 1, "order": order,
            "time_s": float(np.round(int(out.n_steps[local]) * dt, 3)),
            "collisions": int(out.collisions[local]),
            "completed": bool(out.completed[local]),
            "reduced_share": float(out.reduced_share[local]),
            "impact_speed_max_mps": float(max(imps)) if imps else math.nan,
            "kind": people[r // n_c]["kind"],
        })
        for cr in out.contacts:
            if cr[0] == local:
                contact_rows.append({"participant": label, "condition": cond,
                                     "t_s": round(cr[1] * dt, 3), "x_m": cr[2], "y_m": cr[3],
                                     "impact_speed_mps": cr[4], "obstacle": names[cr[5]]})
    keep = logs
    logs = pd.DataFrame(np.concatenate(log_parts) if keep else np.empty((0, len(LOG_COLUMNS))),
                        columns=list(LOG_COLUMNS))
    logs["contact"] = logs["contact"].astype(int)
    reps = [b - a for a, b in bounds.values()]
    logs.insert(0, "trial", 1)
    logs.insert(0, "condition", np.repeat([m[1] for m in row_meta], reps) if keep else [])
    logs.insert(0, "participant", np.repeat([m[0] for m in row_meta], reps) if keep else [])
    summary = pd.DataFrame(summary_rows)
    contacts = pd.DataFrame(contact_rows, columns=["participant", "condition", "t_s", "x_m",
                                                   "y_m", "impact_speed_mps", "obstacle"])
    from .contacts import classify_contacts  # which part met what, sensed or not (issue 19)

    if keep:
        contacts = classify_contacts(contacts, logs, circ, chair, dt)
    else:  # the poses are in the samples, which logs=False does not keep
        contacts["kind"] = "not classified (logs=False)"
    return logs, summary, contacts, bounds


def _study_notes(capped, pl, summary, max_time_s) -> list[str]:
    """The study's notes: capped workers, an illustrative pool, unfinished trials."""
    notes = list(capped)
    if pl.calibration is None:
        notes.append(f"pool {pl.name!r} is illustrative: it is not calibrated to any data")
    unfinished = summary.loc[~summary["completed"]]
    if len(unfinished):
        notes.append(f"{len(unfinished)} trial(s) did not finish within {max_time_s:g} s and "
                     f"were stopped there: " + ", ".join(
                         f"{p}/{c}" for p, c in zip(unfinished["participant"],
                                                    unfinished["condition"], strict=True)))
    return notes
