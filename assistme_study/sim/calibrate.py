r"""Calibrating a participant pool to a real study: simulated moments on response surfaces.

:func:`calibrate_pool` fits three parameters of a one-kind pool to the per-participant times
and collisions of a study in the *calibration conditions* (default ``NA``: the unassisted
behaviour), and treats the other conditions as predictions to check.

**Moments** (per calibration condition, over participants): the mean completion time, the
between-participant standard deviation of the time (ddof 1) and the collision rate (mean
collisions per trial).

**Parameters and identifiability** (:data:`PARAMETERS`): the location and the spread of the
preferred speed (``v_pref`` mean and sd of its normal distribution) and the median of the
steering noise -- the trait that drives collisions: on the study circuit the simulated
collision rate rises steeply and monotonically with it (0.17, 0.75, 3.3 per trial at medians
0.04, 0.08, 0.16 rad/s, the shipped pool's other traits, 100 participants each), while the
driver's own slowing barely moves it (0.71 and 0.74 at ``caution`` 0.8 and 3 per second). With
one calibration condition these are three parameters for three moments: the mean time fixes
the speed's location, the spread of times its spread, the collision rate the steering noise
(the rate also depends on the speed, and the times on the collisions' back-offs: the fit is
joint). The other traits stay at the base pool's distributions (``fixed`` in ``pool.toml``):
dwell and turn speed shift the mean time as the speed does, and reaction time and lapses
raise the collision rate as the steering noise does, so times and collision counts cannot
tell them apart from the fitted three -- fitting them too would leave the moments' equations
underdetermined.

**Method.** Simulated method of moments on quadratic response surfaces (*metamodels*). A
face-centred central composite design of 15 candidates around a fixed start
(:data:`_START`; half-widths :data:`_HALF_WIDTH` on the fitting scale: m/s, m/s, log) is simulated
with ``simulated`` participants each, all candidates with the same participants' seeds
(*common random numbers*: only the distributions' location and scale move a participant's
draws), in one vectorised batch. Quadratic surfaces of the moments over the box are fitted by
least squares -- the mean time directly, the SD of times on the log scale, and the collision
moment *smoothed* as an empirical log rate (weighted least squares on
:math:`\log((C + \tfrac12)/m)` of each candidate's total count :math:`C` of :math:`m` trials):
the simulated count is a step function of the parameters (a contact appears or not), the
surface is smooth. :func:`scipy.optimize.least_squares` (``trf``, bounded, the surfaces'
exact Jacobian, residuals in units of the observed moments' standard errors) solves the
surfaces for the observed moments; a solution outside the middle of the box recentres the
box there (at most ``budget`` rounds; the search converges when the solution lies inside
the box, a quarter half-width from each side that is not a parameter bound).

**Correction and uncertainty.** ``bootstrap`` studies of the observed size, simulated on
their own seeds at the search's fit, give the sampling distribution of the moments. Their
mean also shows where the surfaces are off the model's expectation at the observed size --
the design participants' own chance deviation (shared by every candidate under common random
numbers) and the small-sample bias of the SD of a few times -- and that offset corrects the
fit, repeated at the corrected fit (at most :data:`_CORRECTIONS` rounds, the studies' seeds
kept) until the studies' mean moments are the observed ones: the model's expected moments at
the observed size then match the study, the surfaces serving only as the Jacobian (the
remaining gap, if any, is in the notes).
Each bootstrap study's moments, matched again on the corrected surfaces, give a draw of the
parameters (centred on the fit): their 2.5-97.5 % percentiles are the reported intervals,
their covariance (fitting scale: log for the steering noise) is stored for :func:`draw_pool`. When
the fit's linearised standard errors exceed what the search's box spans (a small study pins
little down) the search goes on in a box wide enough for the draws; a draw stopped at the
box's reach counts as reaching the parameter's bound (the interval extends to it; counted in
the notes). A study of four participants pins little down: the intervals say how little.

**Predictions.** Each draw of the parameters drives a simulated study of the observed size in
*every* condition; the 2.5-97.5 % range of its moments is the range a study like the
observed one should fall in. ``calibration.csv`` lists each moment with the observed value
and the study's own 95 % interval, the simulated value at the fit (``simulated``
participants on their own seeds) and that range; for the non-calibration conditions these
are out-of-sample predictions (``role = prediction``).

Why not ABC (pyabc's ABC-SMC, ELFI): the simulator advances all trials of a batch together,
so one study of four participants costs nearly what a batch of hundreds does (about 0.3 s on
two cores); ABC-SMC evaluates one candidate study at a time and needs 10^4-10^5 of them for
three parameters (hours), and a prior for four lab members' traits would be ours, not the
data's. The response surfaces need about 3,000 simulated trials in a few batches, are
deterministic under a seed, and need no new dependency (NumPy's least squares, SciPy's
optimiser).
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

#: Decimals a moment is printed with in sentences: times to 0.1 s, collisions per trial to
#: 0.01 (a moment not listed: 2).
_MOMENT_PLACES = {"time_mean_s": 1, "time_sd_s": 1, "time_mean_diff_s": 1,
                  "collision_rate": 2}


def moment_texts(moment: str, value: float, lo: float, hi: float) -> tuple[str, str, str]:
    """``value`` and the interval ``[lo, hi]`` as printed in a sentence: at the moment's
    decimals (:data:`_MOMENT_PLACES`), more where fewer would make a value outside the
    interval print equal to its end (so the printed numbers never contradict the verdict)."""
    from .._text import fixed

    places = _MOMENT_PLACES.get(moment, 2)
    inside = lo <= value <= hi
    while not inside and places < 6:
        v, a, b = (float(fixed(x, places)) for x in (value, lo, hi))
        if not (a <= v <= b):
            break
        places += 1
    return fixed(value, places), fixed(lo, places), fixed(hi, places)


@dataclass(frozen=True)
class _Param:
    name: str
    trait: str
    field: str
    scale: str      # "linear" or "log": the fitting scale
    lo: float
    hi: float
    step: float     # a typical step on the fitting scale (not used by the surfaces' fit)


#: The fitted parameters: (name, trait, distribution field, fitting scale, bounds, step). The
#: speed's spread is fitted on the linear scale: the spread of times grows as
#: sqrt(a + b sd^2), flat near sd = 0, which a quadratic in sd follows and one in log sd
#: does not (with log sd, estimates at the floor came with intervals that missed 0.05 m/s in
#: 2 of 4 recovery replications).
PARAMETERS = (
    _Param("v_pref_mean", "v_pref", "mean", "linear", 0.15, 0.715, 0.01),
    _Param("v_pref_sd", "v_pref", "sd", "linear", 0.0, 0.25, 0.01),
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
        """``studies``: list of (pool, seed, participants), ``seed`` an int or a tuple of
        ints (a :class:`numpy.random.SeedSequence` entropy). Returns one :class:`_Sim` per
        study."""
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
        study = np.array([m[0] for m in meta])
        part = np.array([m[1] for m in meta])
        cond = np.array([m[2] for m in meta])
        time_s = np.round(out.n_steps * dt, 3)
        sims = []
        for si in range(len(studies)):
            r = np.flatnonzero(study == si)
            sims.append(_Sim(part[r], cond[r], time_s[r], out.collisions[r].astype(float),
                             out.completed[r].astype(int)))
        return sims


@dataclass(frozen=True)
class _Sim:
    """One simulated study's trials as arrays, participant by participant (each with one
    trial per condition it ran, in the conditions' order)."""

    participant: np.ndarray
    condition: np.ndarray
    time_s: np.ndarray
    collisions: np.ndarray
    completed: np.ndarray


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
    """Within-participant differences of times, ``b - a``."""
    if isinstance(frame, _Sim):
        tb = frame.time_s[frame.condition == b]
        ta = frame.time_s[frame.condition == a]
        return tb - ta if tb.size == ta.size else np.array([])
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


#: Where the search starts (natural scale: m/s, m/s, rad/s).
_START = (0.55, 0.05, 0.08)
#: Half-widths (fitting scale: m/s, m/s, log) of the first design box around the start.
_HALF_WIDTH = np.array([0.08, 0.04, 0.5])
#: A round's solution inside its design box, at least this fraction of the half-width from
#: each side that is not a bound of the parameter, ends the search: the surfaces are then
#: interpolated, not extrapolated, at the fit.
_MARGIN = 0.25
#: How far (in half-widths from the centre) a solve may leave the design box.
_REACH = 1.5
#: Most rounds of the bootstrap correction (see :func:`calibrate_pool`).
_CORRECTIONS = 4


def _ccd(k: int) -> np.ndarray:
    """Face-centred central composite design on ``[-1, 1]^k``: the centre, the ``2k`` face
    centres and the ``2^k`` corners (15 points for ``k = 3``), enough for a full quadratic."""
    pts = [np.zeros(k)]
    for i in range(k):
        for sgn in (-1.0, 1.0):
            e = np.zeros(k)
            e[i] = sgn
            pts.append(e)
    grid = np.array(np.meshgrid(*[[-1.0, 1.0]] * k, indexing="ij")).reshape(k, -1).T
    return np.vstack([np.array(pts), grid])


def _quad(x, centre, width) -> np.ndarray:
    """Quadratic design matrix (1, z, z_i z_j) of points ``x`` scaled to the design box."""
    z = (np.atleast_2d(x) - centre) / width
    cols = [np.ones(len(z))] + [z[:, i] for i in range(z.shape[1])]
    cols += [z[:, i] * z[:, j] for i in range(z.shape[1]) for j in range(i, z.shape[1])]
    return np.column_stack(cols)


def _design_arrays(sims, conds) -> tuple[np.ndarray, np.ndarray]:
    """Times and collision counts ``(points, conditions, participants)`` of the design."""
    t = np.array([[f.time_s[f.condition == c] for c in conds] for f in sims])
    k = np.array([[f.collisions[f.condition == c] for c in conds] for f in sims])
    return t, k


def _point_stats(arrays, index=None) -> np.ndarray:
    """Per design point and condition: mean time, SD of times (ddof 1), total collisions
    and the number of trials; ``index`` resamples the participants (the same ones at every
    point: common random numbers)."""
    t, k = arrays
    if index is not None:
        t, k = t[:, :, index], k[:, :, index]
    m = np.full(t.shape[:2], float(t.shape[2]))
    return np.stack([t.mean(axis=2), t.std(axis=2, ddof=1), k.sum(axis=2), m], axis=2)


def _features(z, centre, width) -> tuple[np.ndarray, np.ndarray]:
    """The quadratic features of one point (as :func:`_quad`) and their Jacobian ``(10, k)``."""
    u = (np.asarray(z, float) - centre) / width
    k = u.size
    f = [1.0, *u]
    jac = [np.zeros(k)] + [np.eye(k)[i] / width for i in range(k)]
    for i in range(k):
        for j in range(i, k):
            f.append(u[i] * u[j])
            d = np.zeros(k)
            d[i] += u[j] / width[i]
            d[j] += u[i] / width[j]
            jac.append(d)
    return np.array(f), np.array(jac)


@dataclass(frozen=True)
class _Surface:
    """Quadratic response surfaces of the moments over a design box (fitting scale).

    Mean time: least squares on the points' mean times. SD of times: on their logarithm.
    Collision rate: weighted least squares on the empirical log rate
    ``log((C + 1/2) / m)`` of the points' total counts ``C`` over ``m`` trials, weights
    ``C + 1/2`` (the inverse of its delta-method variance; the half keeps a point without
    contacts finite): a smoothed collision moment, so that the solve sees a smooth function
    where the simulated count is a step function of the parameters.
    """

    centre: np.ndarray
    width: np.ndarray
    coef: np.ndarray  # (10, 3 * conditions): mean, log sd, log rate per condition
    logged: np.ndarray  # which outputs are exponentiated

    @classmethod
    def fit(cls, z, stats, centre, width):
        x = _quad(z, centre, width)
        cols = []
        for ci in range(stats.shape[1]):
            mean, sd, cnt, m = (stats[:, ci, j] for j in range(4))
            cols.append(np.linalg.lstsq(x, mean, rcond=None)[0])
            cols.append(np.linalg.lstsq(x, np.log(np.maximum(sd, 1e-3)), rcond=None)[0])
            w = np.sqrt(cnt + 0.5)
            cols.append(np.linalg.lstsq(x * w[:, None], np.log((cnt + 0.5) / m) * w,
                                        rcond=None)[0])
        logged = np.tile([False, True, True], stats.shape[1])
        return cls(np.asarray(centre, float), np.asarray(width, float),
                   np.column_stack(cols), logged)

    def predict(self, z) -> np.ndarray:
        f, _ = _features(z, self.centre, self.width)
        y = f @ self.coef
        y[self.logged] = np.exp(np.minimum(y[self.logged], 50.0))
        return y

    def jacobian(self, z) -> np.ndarray:
        """Derivatives of the predicted moments with respect to the parameters at ``z``."""
        f, df = _features(z, self.centre, self.width)
        y = f @ self.coef
        j = self.coef.T @ df
        j[self.logged] *= np.exp(np.minimum(y[self.logged], 50.0))[:, None]
        return j

    def solve(self, target, scale, z0, lo, hi):
        """The parameters whose predicted moments are nearest ``target`` (in ``scale`` units),
        within ``[lo, hi]`` (bounded least squares with the surfaces' exact Jacobian)."""
        from scipy.optimize import least_squares

        z0 = np.clip(z0, lo + 1e-12, hi - 1e-12)
        return least_squares(lambda z: (self.predict(z) - target) / scale, z0,
                             jac=lambda z: self.jacobian(z) / scale[:, None], bounds=(lo, hi),
                             method="trf", xtol=1e-9, ftol=1e-10, gtol=1e-10).x


def _linear_se(surf: _Surface, z, scale) -> np.ndarray:
    """Linearised standard errors of the parameters at ``z`` (fitting scale) from the
    surfaces' Jacobian, the moments' standard errors ``scale`` as unit; inf where the
    moments do not determine a parameter."""
    js = surf.jacobian(z) / scale[:, None]
    info = js.T @ js
    if not np.all(np.isfinite(info)) or np.linalg.matrix_rank(info) < info.shape[0]:
        return np.full(info.shape[0], np.inf)
    return np.sqrt(np.clip(np.diag(np.linalg.inv(info)), 0.0, np.inf))


def _moments(frame, conditions) -> np.ndarray:
    """Per condition: mean time, SD of times between participants (ddof 1), collisions per
    trial."""
    out = []
    for c in conditions:
        if isinstance(frame, _Sim):
            m = frame.condition == c
            t, k = frame.time_s[m], frame.collisions[m]
        else:
            g = frame[frame["condition"] == c]
            t = g["time_s"].to_numpy(dtype=float)
            k = g["collisions"].to_numpy(dtype=float)
        out += [float(t.mean()), float(t.std(ddof=1)) if t.size > 1 else 0.0,
                float(k.mean())]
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
            from .._text import fixed

            what = _MOMENT_WORDS.get(r.moment, r.moment)
            verdict = "inside" if r.simulated_in_study_interval else "outside"
            sim, lo, hi = moment_texts(r.moment, r.simulated, r.study_lo, r.study_hi)
            places = len(sim.partition(".")[2])
            out.append(f"{r.condition} {what}: the simulator predicts {sim}, "
                       f"{verdict} the study's 95% interval [{lo}, {hi}] (observed "
                       f"{fixed(r.observed, places)}; simulated studies of "
                       f"{r.participants}: {fixed(r.lo, places)} to {fixed(r.hi, places)}).")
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
                          f"{self.settings['participants']} (bars: 95% of study means)",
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
                   base_pool="experienced", seed: int = 0, budget: int = 4,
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
        Most rounds of the response-surface search (each simulates a design of 15
        candidates x ``simulated`` participants in the calibration conditions).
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
    # the observed moments' standard errors: the residuals' scale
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
    # a fixed start (not the base pool's values, which may be an earlier calibration): the
    # same data, base traits and seed give the same fit, whatever pool file it started from
    start = np.array([_to_fit(p, v) for p, v in zip(PARAMETERS, _START, strict=True)])
    start = np.clip(start, lo, hi)
    k_par = len(PARAMETERS)
    unit = _ccd(k_par)
    n_design = len(unit)

    total_est = (min(budget, 3) * n_design * simulated * len(conds) + bootstrap * n * (
        len(conds) + len(all_conds)) + simulated * len(all_conds))
    done = [0]

    def prog(d, total):
        if progress is not None:
            progress(min(done[0] + d, total_est), total_est)

    def nat(z):
        return [_from_fit(p, v) for p, v in zip(PARAMETERS, z, strict=True)]

    def box(centre, width):
        """The design box around ``centre``, moved inside the bounds where it would cross
        them (the same width)."""
        width = np.minimum(width, (hi - lo) / 2)
        c = np.clip(centre, lo + width, hi - width)
        return c, width

    crn = (seed, 0)  # the design's participants: the same seeds for every candidate
    centre, width = box(start, _HALF_WIDTH)
    rounds, converged, widened = 0, False, False
    history = []
    for _ in range(budget):
        rounds += 1
        z_design = centre + unit * width
        frames_d = runner.run([(_pool_with(base, nat(z), v_max=v_max), crn, simulated)
                               for z in z_design], conds, progress=prog)
        done[0] += n_design * simulated * len(conds)
        arrays = _design_arrays(frames_d, conds)
        surf = _Surface.fit(z_design, _point_stats(arrays), centre, width)
        reach_lo = np.maximum(lo, centre - _REACH * width)
        reach_hi = np.minimum(hi, centre + _REACH * width)
        z_hat = surf.solve(m_obs, scale, centre, reach_lo, reach_hi)
        history.append(nat(z_hat))
        # the fit's linearised standard errors (the moments' errors as unit): where a small
        # study pins the parameters down less than the box spans, the next box is wider, so
        # that the bootstrap refits (below) stay within its reach (about three of them)
        need = np.minimum(3.0 * _linear_se(surf, z_hat, scale) / _REACH, (hi - lo) / 2)
        wider = bool(np.any(need > 1.25 * width))
        b_lo, b_hi = centre - width, centre + width
        m_lo = np.where(b_lo <= lo + 1e-9, 0.0, _MARGIN * width)
        m_hi = np.where(b_hi >= hi - 1e-9, 0.0, _MARGIN * width)
        if not wider and np.all((z_hat >= b_lo + m_lo - 1e-12)
                                & (z_hat <= b_hi - m_hi + 1e-12)):
            converged = True
            break
        widened |= wider
        centre, width = box(z_hat, np.maximum(width, need) if wider else width)
    z_search = z_hat

    # parametric bootstrap: studies of the observed size, on their own seeds, simulated at the
    # fit. Their mean moments show where the surfaces (fitted to the design's `simulated`
    # participants) are off the model's expectation at the observed size -- the design
    # participants' own chance deviation and the small-sample bias of an SD of n times --
    # and that offset corrects the fit; repeated at the corrected fit (the same studies'
    # seeds) until the studies' mean moments are the observed ones within a fifth of the
    # observed moments' standard errors (or the mean's own noise, 2 / sqrt(B) of them): a
    # fixed point where the model's expected moments at the observed size are the observed
    # ones, the surfaces serving as the Jacobian. Each study's moments, matched again on the
    # corrected surfaces, give a draw of the parameters.
    z_at = z_search
    corrections = 0
    tol = max(0.2, 2.0 / math.sqrt(bootstrap))
    tried = []
    for corrections in range(1, _CORRECTIONS + 1):
        boot = runner.run([(_pool_with(base, nat(z_at), v_max=v_max), (seed, 1, b), n)
                           for b in range(bootstrap)], conds, progress=prog)
        done[0] += bootstrap * n * len(conds)
        mb = np.array([_moments(f, conds) for f in boot])
        gap = np.abs(mb.mean(axis=0) - m_obs) / scale
        offset = mb.mean(axis=0) - surf.predict(z_at)
        z_hat = surf.solve(m_obs - offset, scale, z_at, reach_lo, reach_hi)
        tried.append((float(np.sum(gap**2)), z_at, mb, gap, offset))
        if np.all(gap <= tol) or corrections == _CORRECTIONS:
            break
        # the first step in full, then halved: the surfaces' slopes are those of the design's
        # participants, and a full step can overshoot back and forth
        z_at = z_at + (1.0 if corrections == 1 else 0.5) * (z_hat - z_at)
    corrected = bool(np.all(gap <= tol))
    if not corrected:
        # no fixed point within the rounds (the model may not reach the observed moments):
        # the fit is the evaluated point whose simulated studies came nearest the study
        _, z_at, mb, gap, offset = min(tried, key=lambda t: t[0])
        z_hat = z_at
    # a fit within rounding of a bound is on it (a spread of 2e-19 m/s is a spread of 0)
    eps = 1e-9 * (hi - lo)
    z_hat = np.where(z_hat - lo < eps, lo, np.where(hi - z_hat < eps, hi, z_hat))
    theta = nat(z_hat)
    fitted = _pool_with(base, theta, v_max=v_max)
    zb = np.array([surf.solve(mb[b] - offset, scale, z_at, reach_lo, reach_hi)
                   for b in range(bootstrap)])
    # centred on the corrected fit; sqrt(1 + 1/B): the offset's own error (B studies)
    zb_c = np.clip(z_hat + math.sqrt(1.0 + 1.0 / bootstrap) * (zb - z_at), lo, hi)
    # a refit stopped at the reach of the design box (not at a bound of the parameter) is not
    # bounded by the surfaces there: it stands for everything out to the parameter's bound
    at_lo = (np.abs(zb - reach_lo) < 1e-7) & (reach_lo > lo + 1e-9)
    at_hi = (np.abs(zb - reach_hi) < 1e-7) & (reach_hi < hi - 1e-9)
    at_edge = int(np.any(at_lo | at_hi, axis=1).sum())
    zb = np.where(at_lo, lo, np.where(at_hi, hi, zb_c))
    draws = np.array([nat(r) for r in zb])
    cov = np.cov(zb, rowvar=False)
    resid = (surf.predict(z_hat) + offset - m_obs) / scale

    # predictions: each draw drives a study of the observed size in every condition; the
    # fit itself with `simulated` participants of their own seeds gives the "simulated"
    # column
    studies = [(_pool_with(base, list(d), v_max=v_max), (seed, 2, b), n)
               for b, d in enumerate(draws)]
    studies.append((fitted, (seed, 3), simulated))
    frames = runner.run(studies, all_conds, progress=prog)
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
    if converged:
        notes.append(f"the response-surface search converged in {rounds} round(s) of "
                     f"{n_design} candidates x {simulated} simulated participants")
    else:
        notes.append(f"the response-surface search did not converge within its budget of "
                     f"{budget} round(s): the fit lies outside the middle of the last design "
                     f"box; the estimate is an extrapolation")
    if not corrected:
        notes.append(f"after {corrections} round(s) of the bootstrap correction the simulated "
                     f"studies' mean moments are still off the observed by more than {tol:.2g} "
                     f"standard errors; the fit is the evaluated point nearest the study (off "
                     f"by " + ", ".join(f"{g:.2f}" for g in gap) + "): the model does not "
                     "reproduce these moments together")
    if widened:
        notes.append("the design box was widened around the fit: the study pins the "
                     "parameters down less than the first box spans")
    if at_edge:
        notes.append(f"{at_edge} of {bootstrap} bootstrap refits reached the edge of the design "
                     f"box's reach: they count as reaching the parameter's bound (the "
                     f"intervals extend to it)")
    notes.append("fitted moments (surfaces, corrected) off the observed by " + ", ".join(
        f"{r:+.2f}" for r in resid) + " standard errors (" + ", ".join(
        f"{c}:{m}" for c in conds for m in MOMENTS) + ")")
    sources = tuple(table.sources)
    cal = {
        "method": "simulated method of moments on quadratic response surfaces (common random "
                  "numbers; collision moment smoothed as an empirical log rate); uncertainty: "
                  "parametric bootstrap of the moments, refitted on the surfaces",
        "source": ", ".join(os.path.basename(s) for s in sources) or "<table>",
        "conditions": list(conds), "circuit": runner.circuit.name,
        "controller_set": runner.set_name, "seed": seed, "participants": n,
        "simulated": simulated, "bootstrap": bootstrap, "budget": budget,
        "rounds": rounds, "converged": converged, "corrections": corrections,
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
                "trials_simulated": runner.trials_run, "rounds": rounds, "widened": widened,
                "corrections": corrections, "corrected": corrected,
                "converged": converged, "search": history}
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


def draw_pool(pool: Pool, rng: np.random.Generator) -> Pool:
    """A pool with its calibrated parameters drawn from the calibration's uncertainty.

    The parameters are drawn from a normal distribution with the fit's estimate and
    covariance on the fitting scale (log for the steering noise), kept within the fit's
    bounds; a pool without a calibration table (or without a covariance) is returned
    unchanged.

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
