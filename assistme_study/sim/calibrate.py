r"""Calibrating a participant pool to a real study: simulated moments, common random numbers.

:func:`calibrate_pool` fits three parameters of a one-kind pool to the per-participant times
and collisions of a study in the *calibration conditions* (default ``NA``: the unassisted
behaviour), and treats the other conditions as predictions to check.

**Moments** (per calibration condition, over participants): the mean completion time, the
between-participant standard deviation of the time (ddof 1) and the collision rate (mean
collisions per trial).

**Parameters** (:data:`PARAMETERS`): the location and the spread of the preferred speed
(``v_pref`` mean and sd of its normal distribution) and the median of the steering noise (what
makes the simulated drivers touch obstacles). With one calibration condition these are three
parameters for three moments (exactly identified); the other traits (dwell, caution,
lookahead, reaction, lapses, ...) are not identified by times and collision counts of a few
participants and keep the base pool's distributions (listed as ``fixed`` in ``pool.toml``).

**Method.** Simulated method of moments: the moments of ``simulated`` participants drawn with
the candidate parameters are matched to the observed ones by
:func:`scipy.optimize.least_squares` (``trf``, bounded), residuals scaled by the observed
moments' standard errors. The simulated participants always come from the same seeds
(*common random numbers*: a participant's standard-normal draws are the same for every
candidate, only the distribution's location and scale move them), so the objective is a
deterministic, nearly smooth function of the parameters and the same seed gives the same
bytes. The Jacobian is a forward difference on the same seeds, all candidates of one step
simulated in one vectorised batch.

**Uncertainty.** A parametric bootstrap of the moments: ``bootstrap`` studies of the observed
size simulated from the fitted pool give the sampling distribution of the moments (spread by
:math:`\sqrt{1 + n/M}` for the simulation noise of the fit's ``M`` participants). Each
bootstrap study is fitted again -- on a quadratic response surface of the moments, fitted to a
3 x 3 x 3 design of candidates around the fit (:data:`_HALF_WIDTH`, common random numbers),
within that design box -- which gives draws of the parameters, their 95 % percentile
intervals and covariance (on the fitting scale: log for the spreads). A bootstrap study whose
moments no parameter in the box reproduces (say a spread of times below what the fixed traits
already give) lands on the box's edge. A study of four participants pins little down: the
intervals say how little.

**Predictions.** Each bootstrap draw of the parameters drives a simulated study of the
observed size in *every* condition; the 2.5-97.5 % range of its moments is the prediction
interval a study like the observed one should fall in. ``calibration.csv`` lists each moment
with the observed value, the simulated value at the fit (``simulated`` participants) and that
interval; for the non-calibration conditions these are out-of-sample predictions
(``role = prediction``), and ``inside`` says whether the observed value falls in the interval.

Why not ABC (pyabc, ELFI): with three summary statistics, a prior we could not defend for
four lab members, and a simulator of about 30 ms per trial on two cores, an ABC-SMC
posterior needs 10^4-10^5 simulated studies (minutes to hours) for what the moment fit and
its bootstrap give in under a minute; the method of simulated moments needs no new
dependency (SciPy's optimiser) and is deterministic under a seed.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from .pool import Pool

__all__ = ["calibrate_pool", "CalibrationResult", "PARAMETERS", "MOMENTS", "pool_toml",
           "draw_pool", "check_calibration_table"]

#: Moments per calibration condition.
MOMENTS = ("time_mean_s", "time_sd_s", "collision_rate")
_MOMENT_WORDS = {"time_mean_s": "mean time (s)", "time_sd_s": "SD of time between participants (s)",
                 "collision_rate": "collisions per trial",
                 "time_mean_diff_s": "mean within-participant time difference (s)"}


@dataclass(frozen=True)
class _Param:
    name: str
    trait: str
    field: str
    scale: str      # "linear" or "log": the fitting scale
    lo: float
    hi: float
    step: float     # forward-difference step on the fitting scale


#: The fitted parameters: (name, trait, distribution field, fitting scale, bounds, step).
PARAMETERS = (
    _Param("v_pref_mean", "v_pref", "mean", "linear", 0.15, 0.715, 0.01),
    _Param("v_pref_sd", "v_pref", "sd", "log", 0.002, 0.25, 0.15),
    _Param("steer_noise_median", "steer_noise", "median", "log", 0.005, 1.5, 0.15),
)
_REQUIRED_DIST = {"v_pref": "normal", "steer_noise": "lognormal"}


def _to_fit(p: _Param, value: float) -> float:
    return math.log(value) if p.scale == "log" else float(value)


def _from_fit(p: _Param, x: float) -> float:
    return math.exp(x) if p.scale == "log" else float(x)


def _pool_with(base: Pool, values: Sequence[float], *, v_max: float) -> Pool:
    """``base`` (one kind) with the parameters set to ``values`` (natural scale)."""
    kname, weight, traits = base.kinds[0]
    traits = {t: (dict(s) if isinstance(s, dict) else s) for t, s in traits.items()}
    for p, val in zip(PARAMETERS, values, strict=True):
        traits[p.trait][p.field] = float(val)
    vp = traits["v_pref"]
    vp["low"], vp["high"] = min(vp["low"], 0.15), max(v_max, vp["mean"])
    return replace(base, kinds=((kname, weight, traits),), calibration=None)


def _check_base(base: Pool) -> None:
    if len(base.kinds) != 1:
        raise ParameterError(f"pool {base.name!r}: calibration needs a pool of one driver kind, "
                             f"got {len(base.kinds)}")
    traits = base.kinds[0][2]
    for t, dist in _REQUIRED_DIST.items():
        s = traits[t]
        if not isinstance(s, dict) or s["dist"] != dist:
            raise ParameterError(f"pool {base.name!r}: calibration needs trait {t} as a {dist} "
                                 f"distribution, got {s!r}")


# --------------------------------------------------------------------------------------------
# simulating many candidate pools in one batch
# --------------------------------------------------------------------------------------------
class _Runner:
    """Simulates studies of given pools (participants seeded per study) in one batch."""

    def __init__(self, *, circuit, controller_set, conditions, rate_hz=10.0, latency_s=0.1,
                 max_time_s=900.0):
        from .study import _setup

        self.conditions = tuple(conditions)
        (self.spec, self.circuit, _, self.conds, self.ctrls, self.set_name) = _setup(
            pool="experienced", circuit=circuit, rate_hz=rate_hz, latency_s=latency_s,
            controllers=None, controller_set=controller_set, conditions=conditions,
            range_sensor=None, speed_sensor=None, chair=None, params=None, distance=None,
            max_time_s=max_time_s)
        self.trials_run = 0

    def run(self, studies, run_conditions, progress=None):
        """``studies``: list of (pool, seed, participants). Returns one per-trial frame per
        study (participant, condition, time_s, collisions, completed)."""
        import pandas as pd

        from .engine import run_trials
        from .study import _draw_rows

        keep = [c for c in self.conds if c in run_conditions]
        cidx = {c: i for i, c in enumerate(keep)}
        traits: dict[str, list] = {}
        seeds, meta = [], []
        for si, (pool, seed, n) in enumerate(studies):
            _, rt, rs, rm = _draw_rows(pool, seed, range(n), self.conds, self.spec.v_max)
            for j, m in enumerate(rm):
                if m[1] not in cidx:
                    continue
                for t, vals in rt.items():
                    traits.setdefault(t, []).append(vals[j])
                seeds.append(rs[j])
                meta.append((si, m[0], m[1]))
        tr = {t: np.array(v) for t, v in traits.items()}
        cond_of = np.array([cidx[m[2]] for m in meta])
        rows_of = [np.flatnonzero(cond_of == i) for i in range(len(keep))]
        ctrls = [self.ctrls[self.conds.index(c)] for c in keep]
        out = run_trials(self.spec, self.circuit, tr, ctrls, rows_of, seeds,
                         progress=progress)
        self.trials_run += len(seeds)
        dt = self.spec.timing.dt
        frame = pd.DataFrame({
            "study": [m[0] for m in meta], "participant": [m[1] for m in meta],
            "condition": [m[2] for m in meta],
            "time_s": np.round(out.n_steps * dt, 3), "collisions": out.collisions,
            "completed": out.completed.astype(int)})
        return [frame[frame["study"] == si].drop(columns="study") for si in range(len(studies))]


def _mean_ci(x) -> tuple[float, float]:
    from scipy import stats

    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return (math.nan, math.nan)
    sd = float(x.std(ddof=1))
    h = float(stats.t.ppf(0.975, x.size - 1)) * sd / math.sqrt(x.size)
    return (float(x.mean()) - h, float(x.mean()) + h)


def _study_intervals(g) -> list[tuple[float, float]]:
    """The study's own 95 % intervals of its moments: t for the mean time, chi-square for the
    SD, exact Poisson (Garwood) for the collision rate."""
    from scipy import stats

    t = g["time_s"].to_numpy(dtype=float)
    k = t.size
    if k < 2:
        return [(math.nan, math.nan)] * 3
    sd = float(t.std(ddof=1))
    sd_ci = (sd * math.sqrt((k - 1) / stats.chi2.ppf(0.975, k - 1)),
             sd * math.sqrt((k - 1) / stats.chi2.ppf(0.025, k - 1)))
    c = float(g["collisions"].to_numpy(dtype=float).sum())
    c_lo = 0.0 if c == 0 else stats.chi2.ppf(0.025, 2 * c) / 2
    c_hi = stats.chi2.ppf(0.975, 2 * c + 2) / 2
    return [_mean_ci(t), sd_ci, (float(c_lo) / k, float(c_hi) / k)]


def _paired(frame, b, a) -> np.ndarray:
    w = frame.pivot_table(index="participant", columns="condition", values="time_s")
    if a not in w or b not in w:
        return np.array([])
    return (w[b] - w[a]).dropna().to_numpy(dtype=float)


def _row(cond, moment, role, obs, sim, lo, hi, study_ci, n) -> dict:
    fin = bool(np.isfinite(obs))
    return {"condition": cond, "moment": moment, "role": role, "observed": float(obs),
            "study_lo": float(study_ci[0]), "study_hi": float(study_ci[1]),
            "simulated": float(sim), "lo": float(lo), "hi": float(hi),
            "observed_in_simulated_range": bool(lo <= obs <= hi) if fin else None,
            "simulated_in_study_interval": (bool(study_ci[0] <= sim <= study_ci[1])
                                            if np.isfinite(study_ci[0]) else None),
            "participants": int(n)}


#: Half-widths (fitting scale) of the design box around the fit for the response surface.
_HALF_WIDTH = np.array([0.08, 1.0, 0.8])


def _quad(x, centre, width) -> np.ndarray:
    """Quadratic design matrix (1, z, z_i z_j) of points ``x`` scaled to the design box."""
    z = (np.atleast_2d(x) - centre) / width
    cols = [np.ones(len(z))] + [z[:, i] for i in range(z.shape[1])]
    cols += [z[:, i] * z[:, j] for i in range(z.shape[1]) for j in range(i, z.shape[1])]
    return np.column_stack(cols)


def _moments(frame, conditions) -> np.ndarray:
    out = []
    for c in conditions:
        g = frame[frame["condition"] == c]
        t = g["time_s"].to_numpy(dtype=float)
        out += [float(t.mean()), float(t.std(ddof=1)) if t.size > 1 else 0.0,
                float(g["collisions"].to_numpy(dtype=float).mean())]
    return np.array(out)


# --------------------------------------------------------------------------------------------
# the result
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CalibrationResult:
    """The outcome of :func:`calibrate_pool`.

    Attributes
    ----------
    pool : Pool
        The fitted pool (its ``calibration`` table holds the fit and its uncertainty).
    moments : pandas.DataFrame
        One row per condition x moment (and per within-participant difference of mean times,
        ``A-B``): ``role`` (calibration or prediction), ``observed`` with the study's own 95 %
        interval ``study_lo, study_hi`` (t, chi-square for the SD, exact Poisson for the
        collision rate), ``simulated`` (at the fit, ``simulated`` participants), ``lo, hi``
        (95 % range of the simulated studies of the observed size, over the fit's
        uncertainty), ``observed_in_simulated_range`` and ``simulated_in_study_interval``.
    parameters : pandas.DataFrame
        One row per fitted parameter: estimate, bootstrap sd (fitting scale), 95 % interval.
    draws : numpy.ndarray
        ``(bootstrap, 3)`` parameter draws (natural scale).
    observed : pandas.DataFrame
        The study's trials used (participant, condition, time_s, collisions, completed).
    predicted : dict
        Condition -> ``(bootstrap, 3)`` moments of the simulated studies (for the figure).
    settings : dict
    notes : tuple of str
    """

    pool: Any
    moments: pd.DataFrame
    parameters: pd.DataFrame
    draws: np.ndarray = field(repr=False)
    observed: pd.DataFrame = field(repr=False)
    predicted: dict = field(repr=False)
    settings: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        """The moments table (a copy)."""
        return self.moments.copy()

    def statements(self) -> list[str]:
        """Sentences about the validation, each computed from :attr:`moments` by a rule:
        for every predicted row, whether the simulated value falls inside the study's own
        95 % interval, and whether the study's value falls inside the simulated range."""
        out = []
        m = self.moments
        for r in m[m["role"] == "prediction"].itertuples(index=False):
            if r.simulated_in_study_interval is None:
                continue
            what = _MOMENT_WORDS.get(r.moment, r.moment)
            verdict = "inside" if r.simulated_in_study_interval else "outside"
            out.append(f"{r.condition} {what}: the simulator predicts {r.simulated:.4g}, "
                       f"{verdict} the study's 95 % interval [{r.study_lo:.4g}, "
                       f"{r.study_hi:.4g}] (observed {r.observed:.4g}; simulated studies of "
                       f"{r.participants}: {r.lo:.4g} to {r.hi:.4g}).")
        return out

    def calibration_csv(self) -> str:
        return self.moments.to_csv(index=False, lineterminator="\n", float_format="%.6g")

    def pool_toml(self) -> str:
        return pool_toml(self.pool)

    def figure(self):
        """Observed per-participant values against the simulated studies' 95 % ranges."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        conds = self.settings["conditions_all"]
        fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
        for ax, col, k, label in ((axes[0], "time_s", 0, "completion time (s)"),
                                  (axes[1], "collisions", 2, "collisions per trial")):
            for i, c in enumerate(conds):
                pred = self.predicted[c][:, k]
                lo, hi = np.percentile(pred, [2.5, 97.5])
                role = "calibration" if c in self.settings["conditions"] else "prediction"
                ax.plot([i, i], [lo, hi], color="0.55" if role == "prediction" else "0.2",
                        lw=6, alpha=0.5, solid_capstyle="butt")
                obs = self.observed.loc[self.observed["condition"] == c, col].to_numpy(float)
                ax.scatter(np.full(obs.size, i) + np.linspace(-0.12, 0.12, obs.size), obs,
                           s=18, color="C0", zorder=3)
                ax.scatter([i], [obs.mean()], marker="_", s=300, color="C3", zorder=4)
            fitted = self.settings["conditions"]
            ax.set_xticks(range(len(conds)),
                          [f"{c}\n({'fit' if c in fitted else 'predicted'})" for c in conds])
            ax.set_ylabel(label)
        axes[0].set_title("study (dots: participants, red: mean) vs\nsimulated studies of "
                          f"{self.settings['participants']} (bars: 95 % of study means)",
                          fontsize=9)
        fig.tight_layout()
        return fig

    def write(self, out) -> list[str]:
        """Write ``pool.toml``, ``calibration.csv`` and ``calibration.png`` into ``out``, all
        or nothing (:func:`assistme_study._io.output_dir`)."""
        import matplotlib.pyplot as plt

        from .._io import output_dir

        toml_text = self.pool_toml()
        csv_text = self.calibration_csv()
        fig = self.figure()
        try:
            with output_dir(out, kind="calibrate",
                            inputs=list(self.settings.get("sources", ()))) as stage:
                (stage / "pool.toml").write_text(toml_text, encoding="utf-8")
                (stage / "calibration.csv").write_text(csv_text, encoding="utf-8")
                fig.savefig(stage / "calibration.png", dpi=110,
                            metadata={"Software": None})
        finally:
            plt.close(fig)
        return ["pool.toml", "calibration.csv", "calibration.png"]


# --------------------------------------------------------------------------------------------
# the public function
# --------------------------------------------------------------------------------------------
def _int_param(name, value, lo, hi=None):
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < lo \
            or (hi is not None and value > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ParameterError(f"{name} must be a whole number {rng}, got {value!r}")
    return int(value)


def calibrate_pool(trials, *, conditions: Sequence[str] = ("NA",),
                   circuit="study", controller_set: str = "paper",
                   base_pool="experienced", seed: int = 0, budget: int = 8,
                   simulated: int = 40, bootstrap: int = 100, name: str = "calibrated",
                   progress=None) -> CalibrationResult:
    """Fit a pool's preferred speed (location, spread) and steering noise to a study.

    Parameters
    ----------
    trials : TrialTable, path or list of paths
        The study (as :func:`assistme_study.load_trials` reads it).
    conditions : sequence of str
        Calibration conditions (default ``("NA",)``); the study's other conditions are
        predicted and checked.
    circuit : str or path
        The circuit the study drove (default the shipped ``study``).
    controller_set : {"paper", "toolkit"}
        What the simulated participants drive in the assisted conditions.
    base_pool : str, path or Pool
        One-kind pool whose other traits are kept (default ``experienced``).
    seed : int
        Root seed: the fit's simulated participants, the bootstrap and the predictions.
    budget : int
        Most optimiser steps (each simulates ``4 x simulated`` trials).
    simulated : int
        Simulated participants per candidate (M).
    bootstrap : int
        Parametric bootstrap studies (B).
    name : str
        Name of the fitted pool.
    progress : callable, optional
        ``progress(done, total)`` in simulated trials (an estimate of the total).

    Returns
    -------
    CalibrationResult

    Notes
    -----
    See the module docstring for the moments, the method and the uncertainty. A participant
    missing a calibration condition is left out of that condition's moments; an unfinished
    trial (``completed = 0``, stopped at the cap) enters with its capped time and is noted.
    """
    import pandas as pd
    from scipy.optimize import least_squares

    from ..ingest import TrialTable, load_trials
    from .controllers import CONTROLLER_SETS
    from .pool import load_pool

    seed = _int_param("seed", seed, 0)
    budget = _int_param("budget", budget, 1, 1000)
    simulated = _int_param("simulated", simulated, 4, 100_000)
    bootstrap = _int_param("bootstrap", bootstrap, 10, 100_000)
    if controller_set not in CONTROLLER_SETS:
        raise ParameterError(f"controller_set must be one of {', '.join(CONTROLLER_SETS)}, "
                             f"got {controller_set!r}")
    table = trials if isinstance(trials, TrialTable) else load_trials(trials)
    conds = tuple(str(c) for c in conditions)
    if not conds or len(set(conds)) != len(conds):
        raise ParameterError(f"conditions must be distinct condition names, got {list(conds)}")
    data = table.data.copy()
    data["condition"] = data["condition"].astype(str)
    all_conds = tuple(str(c) for c in table.conditions)
    missing = [c for c in conds if c not in all_conds]
    if missing:
        raise ParameterError(f"conditions: {', '.join(missing)} not in the study's conditions "
                             f"{', '.join(all_conds)}")
    base = load_pool(base_pool)
    _check_base(base)
    runner = _Runner(circuit=circuit, controller_set=controller_set, conditions=all_conds)
    extra = [c for c in all_conds if c not in runner.conds]
    if extra:
        raise ParameterError(f"the study's conditions {', '.join(extra)} are not in controller "
                             f"set {controller_set!r} ({', '.join(runner.conds)})")
    if "completed" not in data.columns:
        data["completed"] = 1
    observed = data[["participant", "condition", "time_s", "collisions", "completed"]]
    n_obs = {c: int((observed["condition"] == c).sum()) for c in conds}
    if min(n_obs.values()) < 2:
        raise ParameterError(f"calibration needs at least 2 participants per calibration "
                             f"condition, got {n_obs}")
    n = max(int(observed["participant"].nunique()), 2)
    m_obs = _moments(observed, conds)
    scale = []
    for c in conds:
        g = observed[observed["condition"] == c]
        k = len(g)
        sd = max(float(g["time_s"].std(ddof=1)), 1.0)
        p = float(g["collisions"].mean())
        scale += [sd / math.sqrt(k), sd / math.sqrt(2 * (k - 1)), math.sqrt((p + 0.5 / k) / k)]
    scale = np.array(scale)
    v_max = float(runner.spec.v_max)
    lo = np.array([_to_fit(p, p.lo) for p in PARAMETERS])
    hi = np.array([_to_fit(p, min(p.hi, v_max) if p.name == "v_pref_mean" else p.hi)
                   for p in PARAMETERS])
    b_traits = base.kinds[0][2]
    x0 = np.array([_to_fit(p, b_traits[p.trait][p.field]) for p in PARAMETERS])
    x0[1] = max(x0[1], math.log(0.03))  # start the spread off the floor
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    steps = np.array([p.step for p in PARAMETERS])

    total_est = (budget + 1 + 7) * 4 * simulated * len(conds) + bootstrap * n * (
        len(conds) + len(all_conds)) + simulated * len(all_conds)
    done = [0]

    def prog(d, total):
        if progress is not None:
            progress(min(done[0] + d, total_est), total_est)

    def nat(x):
        return [_from_fit(p, v) for p, v in zip(PARAMETERS, x, strict=True)]

    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def batch(x):
        key = np.asarray(x, dtype=float).tobytes()
        if key in cache:
            return cache[key]
        cands = [np.asarray(x, float)]
        for j in range(len(PARAMETERS)):
            xj = np.array(x, float)
            xj[j] = xj[j] + steps[j] if xj[j] + steps[j] <= hi[j] else xj[j] - steps[j]
            cands.append(xj)
        studies = [(_pool_with(base, nat(c), v_max=v_max), seed, simulated) for c in cands]
        frames = runner.run(studies, conds, progress=lambda d, t: prog(d, t))
        done[0] += len(cands) * simulated * len(conds)
        ms = [_moments(f, conds) for f in frames]
        r0 = (ms[0] - m_obs) / scale
        jac = np.column_stack([(ms[j + 1] - ms[0]) / (cands[j + 1][j] - cands[0][j])
                               for j in range(len(PARAMETERS))]) / scale[:, None]
        cache[key] = (r0, jac)
        return r0, jac

    fit = least_squares(lambda x: batch(x)[0], x0, jac=lambda x: batch(x)[1],
                        bounds=(lo, hi), method="trf", max_nfev=budget, x_scale="jac")
    x_hat = fit.x
    theta = nat(x_hat)
    fitted = _pool_with(base, theta, v_max=v_max)

    # parametric bootstrap of the moments at the fit -> parameter draws: each bootstrap
    # study's moments are matched again, on a quadratic response surface of the moments
    # fitted to a 3 x 3 x 3 design around the fit (common random numbers, like the fit)
    boot = runner.run([(fitted, seed + 1 + b, n) for b in range(bootstrap)], conds,
                      progress=lambda d, t: prog(d, t))
    done[0] += bootstrap * n * len(conds)
    mb = np.array([_moments(f, conds) for f in boot])
    box_lo = np.maximum(x_hat - _HALF_WIDTH, lo)
    box_hi = np.minimum(x_hat + _HALF_WIDTH, hi)
    grid = np.array(np.meshgrid(*[np.linspace(a, b, 3) for a, b in zip(box_lo, box_hi,
                                                                         strict=True)],
                                indexing="ij")).reshape(len(PARAMETERS), -1).T
    frames_d = runner.run([(_pool_with(base, nat(g), v_max=v_max), seed, simulated)
                           for g in grid], conds, progress=lambda d, t: prog(d, t))
    done[0] += len(grid) * simulated * len(conds)
    md = np.array([_moments(f, conds) for f in frames_d])
    coef = np.linalg.lstsq(_quad(grid, x_hat, _HALF_WIDTH), md, rcond=None)[0]
    infl = math.sqrt(1.0 + n / simulated)  # the fit's own simulation noise (M participants)

    def inverse(target):
        return least_squares(
            lambda x: (_quad(x[None, :], x_hat, _HALF_WIDTH) @ coef - target)[0] / scale,
            x_hat, bounds=(box_lo, box_hi), method="trf").x

    # centred on the fit: the surrogate's own error at the fit cancels (first order)
    centre = inverse(mb.mean(axis=0))
    xb = np.array([x_hat + inverse(mb.mean(axis=0) + infl * (mb[b] - mb.mean(axis=0)))
                   - centre for b in range(bootstrap)])
    xb = np.clip(xb, box_lo, box_hi)
    draws = np.array([nat(r) for r in xb])
    cov = np.cov(xb, rowvar=False)

    # predictions: each draw drives a study of the observed size in every condition; the
    # fit itself with `simulated` participants gives the "simulated" column
    studies = [(_pool_with(base, list(d), v_max=v_max), seed + 100_003 + b, n)
               for b, d in enumerate(draws)]
    studies.append((fitted, seed, simulated))
    frames = runner.run(studies, all_conds, progress=lambda d, t: prog(d, t))
    done[0] = total_est
    prog(0, total_est)
    at_fit = _moments(frames[-1], all_conds).reshape(len(all_conds), 3)
    pred = {c: np.array([_moments(f, (c,)) for f in frames[:-1]]) for c in all_conds}

    rows = []
    for ci, c in enumerate(all_conds):
        role = "calibration" if c in conds else "prediction"
        g = observed[observed["condition"] == c]
        obs = _moments(g, (c,)) if len(g) >= 2 else np.full(3, np.nan)
        ci_obs = _study_intervals(g)
        for k, mname in enumerate(MOMENTS):
            lo_k, hi_k = np.percentile(pred[c][:, k], [2.5, 97.5])
            rows.append(_row(c, mname, role, obs[k], at_fit[ci, k], lo_k, hi_k, ci_obs[k],
                             len(g)))
    # within-participant differences: each assisted condition against the first calibration
    # condition, and every pair of the others (the paper's ASC vs RB)
    ref = conds[0]
    others = [c for c in all_conds if c != ref]
    pairs = [(c, ref) for c in others] + [(b, a) for i, a in enumerate(others)
                                          for b in others[i + 1:]]
    for b_, a_ in pairs:
        d_obs = _paired(observed, b_, a_)
        d_sim = [_paired(f, b_, a_).mean() for f in frames[:-1]]
        lo_k, hi_k = np.percentile(d_sim, [2.5, 97.5])
        rows.append(_row(f"{b_}-{a_}", "time_mean_diff_s", "prediction",
                         d_obs.mean() if d_obs.size else np.nan,
                         _paired(frames[-1], b_, a_).mean(), lo_k, hi_k,
                         _mean_ci(d_obs), int(d_obs.size)))
    moments = pd.DataFrame(rows)
    prows = []
    for j, p in enumerate(PARAMETERS):
        q = np.percentile(draws[:, j], [2.5, 97.5])
        prows.append({"parameter": p.name, "trait": p.trait, "field": p.field,
                      "estimate": float(theta[j]), "lo": float(q[0]), "hi": float(q[1]),
                      "scale": p.scale, "sd_fit_scale": float(math.sqrt(max(cov[j, j], 0)))})
    params = pd.DataFrame(prows)
    notes = []
    unfinished = observed[observed["completed"] == 0]
    if len(unfinished):
        notes.append(f"{len(unfinished)} unfinished trial(s) (completed = 0) enter with their "
                     f"capped time: " + ", ".join(f"{p}/{c}" for p, c in zip(
                         unfinished["participant"], unfinished["condition"], strict=True)))
    if not fit.success or fit.status == 0:
        notes.append(f"the optimiser stopped after its budget of {budget} step(s) "
                     f"({fit.message}); the fit may not be converged")
    resid = (at_fit[[all_conds.index(c) for c in conds]].ravel() - m_obs) / scale
    notes.append("fitted moments off the observed by " + ", ".join(
        f"{r:+.2f}" for r in resid) + " standard errors (" + ", ".join(
        f"{c}:{m}" for c in conds for m in MOMENTS) + ")")
    sources = tuple(table.sources)
    cal = {
        "method": "simulated method of moments (scipy.optimize.least_squares, common random "
                  "numbers); uncertainty: parametric bootstrap of the moments, refitted on a "
                  "quadratic response surface",
        "source": ", ".join(os.path.basename(s) for s in sources) or "<table>",
        "conditions": list(conds), "circuit": runner.circuit.name,
        "controller_set": runner.set_name, "seed": seed, "participants": n,
        "simulated": simulated, "bootstrap": bootstrap, "budget": budget,
        "parameters": {p.name: {"trait": p.trait, "field": p.field, "scale": p.scale,
                                "estimate": float(theta[j]), "lo": float(params["lo"][j]),
                                "hi": float(params["hi"][j]),
                                "bound_lo": float(_from_fit(p, lo[j])),
                                "bound_hi": float(_from_fit(p, hi[j]))}
                       for j, p in enumerate(PARAMETERS)},
        "covariance": [[float(v) for v in row] for row in np.atleast_2d(cov)],
        "fixed": [t for t in b_traits if t not in {p.trait for p in PARAMETERS}],
        # the validation rows (finite ones), for reports that use the pool without refitting
        "validation": {f"{r['condition']}__{r['moment']}": {
            k: r[k] for k in ("observed", "study_lo", "study_hi", "simulated", "lo", "hi")}
            for r in rows if all(math.isfinite(r[k]) for k in
                                 ("observed", "study_lo", "study_hi", "simulated", "lo", "hi"))},
    }
    desc = (f"Calibrated on {cal['source']} ({', '.join(conds)}; {n} participants) by "
            f"simulated moments; other traits from pool {base.name!r}")
    fitted = replace(fitted, name=name, description=desc, calibration=cal,
                     source="<calibration>")
    settings = {"conditions": list(conds), "conditions_all": list(all_conds),
                "participants": n, "simulated": simulated, "bootstrap": bootstrap,
                "seed": seed, "budget": budget, "controller_set": runner.set_name,
                "circuit": runner.circuit.name, "sources": sources,
                "trials_simulated": runner.trials_run, "optimizer_steps": int(fit.nfev)}
    return CalibrationResult(pool=fitted, moments=moments, parameters=params, draws=draws,
                             observed=observed.reset_index(drop=True), predicted=pred,
                             settings=settings, notes=tuple(notes))


# --------------------------------------------------------------------------------------------
# pool files: writing (the small TOML subset pool files use) and the calibration table
# --------------------------------------------------------------------------------------------
def _toml_value(v) -> str:
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        v = float(v)
        if not math.isfinite(v):
            raise ParameterError(f"cannot write a non-finite number {v!r} to a pool file")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=True)  # a TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise ParameterError(f"cannot write {type(v).__name__} to a pool file")


def pool_toml(pool: Pool, *, header: str = "") -> str:
    """A pool file (TOML) for ``pool``: :func:`~.pool.load_pool` reads it back to the same
    pool (tested by round trip through :mod:`tomllib`)."""
    lines = [f"# {ln}" if ln else "#" for ln in header.splitlines()]
    lines += [f"name = {_toml_value(pool.name)}",
              f"description = {_toml_value(pool.description)}",
              f"practice = {_toml_value(float(pool.practice))}", ""]
    for kname, weight, traits in pool.kinds:
        lines += ["[[kind]]", f"name = {_toml_value(kname)}",
                  f"weight = {_toml_value(float(weight))}"]
        for t, s in traits.items():
            lines.append(f"{t} = {_toml_value(s)}")
        lines.append("")
    cal = pool.calibration
    if cal:
        simple = {k: v for k, v in cal.items() if not isinstance(v, dict)}
        lines.append("[calibration]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in simple.items()]
        for k, v in cal.items():
            if isinstance(v, dict):
                for sub, tab in v.items():
                    lines.append("")
                    lines.append(f"[calibration.{k}.{sub}]")
                    lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in tab.items()]
        lines.append("")
    return "\n".join(lines)


def check_calibration_table(doc, where, kinds) -> dict:
    """Validate a pool file's ``[calibration]`` table (used by :func:`~.pool.pool_from_dict`)."""
    from .pool import TRAITS

    if not isinstance(doc, dict):
        raise where.error("calibration", f"expected a table, got {doc!r}")
    params = doc.get("parameters", {})
    if not isinstance(params, dict):
        raise where.error("calibration", "parameters must be a table")
    for pname, p in params.items():
        if not isinstance(p, dict) or p.get("trait") not in TRAITS \
                or p.get("scale") not in ("linear", "log"):
            raise where.error("calibration", f"parameter {pname!r} must give a trait, a field "
                                             f"and a scale (linear or log)")
        for k in ("estimate", "lo", "hi", "bound_lo", "bound_hi"):
            v = p.get(k)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise where.error("calibration", f"parameter {pname!r}: {k} must be a number, "
                                                 f"got {v!r}")
        if p["scale"] == "log" and min(p["estimate"], p["bound_lo"]) <= 0:
            raise where.error("calibration", f"parameter {pname!r}: a log-scale parameter "
                                             f"must be > 0")
        for _, _, traits in kinds:
            spec = traits.get(p["trait"])
            if not isinstance(spec, dict) or p.get("field") not in spec:
                raise where.error("calibration", f"parameter {pname!r}: trait {p['trait']} has "
                                                 f"no field {p.get('field')!r} to vary")
    cov = doc.get("covariance")
    if cov is not None:
        a = np.asarray(cov, dtype=float) if isinstance(cov, list) else None
        if a is None or a.shape != (len(params), len(params)) or not np.all(np.isfinite(a)):
            raise where.error("calibration", f"covariance must be a {len(params)} x "
                                             f"{len(params)} matrix of numbers")
    return doc


def draw_pool(pool: Pool, rng: np.random.Generator) -> Pool:
    """A pool with its calibrated parameters drawn from the calibration's uncertainty.

    The parameters are drawn from a normal distribution with the fit's estimate and
    covariance on the fitting scale (log for spreads), kept within the fit's bounds; a pool
    without a calibration table (or without a covariance) is returned unchanged.

    Examples
    --------
    >>> import numpy as np
    >>> from assistme_study.sim import load_pool
    >>> p = load_pool("experienced")
    >>> q = draw_pool(p, np.random.default_rng(1))
    >>> q.kinds[0][2]["v_pref"]["mean"] != p.kinds[0][2]["v_pref"]["mean"]
    True
    """
    cal = pool.calibration or {}
    params = cal.get("parameters") or {}
    cov = cal.get("covariance")
    if not params or cov is None:
        return pool
    names = list(params)
    mean = np.array([_to_fit(_Param(k, "", "", params[k]["scale"], 0, 0, 0),
                             params[k]["estimate"]) for k in names])
    x = rng.multivariate_normal(mean, np.asarray(cov, dtype=float), method="cholesky") \
        if np.all(np.linalg.eigvalsh(np.asarray(cov, float)) > 0) else \
        mean + np.sqrt(np.clip(np.diag(np.asarray(cov, float)), 0, None)) * \
        rng.standard_normal(mean.size)
    kinds = []
    for kname, weight, traits in pool.kinds:
        traits = {t: (dict(s) if isinstance(s, dict) else s) for t, s in traits.items()}
        for k, xv in zip(names, x, strict=True):
            p = params[k]
            pp = _Param(k, p["trait"], p["field"], p["scale"], 0, 0, 0)
            val = min(max(_from_fit(pp, xv), p["bound_lo"]), p["bound_hi"])
            spec = traits[p["trait"]]
            spec[p["field"]] = val
            if p["field"] in ("mean", "median"):
                spec["low"], spec["high"] = min(spec["low"], val), max(spec["high"], val)
        kinds.append((kname, weight, traits))
    return replace(pool, kinds=tuple(kinds))
