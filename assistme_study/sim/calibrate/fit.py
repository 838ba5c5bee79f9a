"""The fit itself: :func:`calibrate_pool` in named steps (the search on response surfaces,
the bootstrap correction, the parameters' draws, the predictions, the tables)."""
from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ...errors import ParameterError
from .moments import MOMENTS, _mean_ci, _moments, _paired, _row, _study_intervals
from .params import PARAMETERS, _check_base, _from_fit, _int_param, _pool_with, _to_fit
from .result import CalibrationResult
from .runner import _Runner
from .surfaces import _ccd, _design_arrays, _linear_se, _point_stats, _Surface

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
    See :mod:`assistme_study.sim.calibrate` for the moments, the method and the uncertainty.
    A participant missing a calibration condition is left out of that condition's moments; an
    unfinished trial (``completed = 0``, stopped at the cap) enters with its capped time and is
    noted.
    """
    import pandas as pd

    from ..controllers import CONTROLLER_SETS

    seed = _int_param("seed", seed, 0)
    budget = _int_param("budget", budget, 1, 1000)
    simulated = _int_param("simulated", simulated, 4, 100_000)
    bootstrap = _int_param("bootstrap", bootstrap, 10, 100_000)
    if controller_set not in CONTROLLER_SETS:
        raise ParameterError(f"controller_set must be one of {', '.join(CONTROLLER_SETS)}, "
                             f"got {controller_set!r}")
    study, base, runner = _read_study(trials, conditions, circuit, controller_set, base_pool)
    conds, all_conds, n = study.conds, study.all_conds, study.n
    bounds = _Bounds.of(float(runner.spec.v_max))
    n_design = len(_ccd(len(PARAMETERS)))
    prog = _Progress(progress, min(budget, 3) * n_design * simulated * len(conds) + bootstrap
                     * n * (len(conds) + len(all_conds)) + simulated * len(all_conds))
    search = _search(runner, base, study, bounds, seed=seed, budget=budget,
                     simulated=simulated, prog=prog)
    corr = _correct(runner, base, study, bounds, search, seed=seed, bootstrap=bootstrap,
                    prog=prog)
    fit = _refit_draws(base, study, bounds, search, corr, v_max=float(runner.spec.v_max))
    at_fit, pred, frames = _predict(runner, base, study, fit, seed=seed, simulated=simulated,
                                    prog=prog)
    rows = _moment_rows(study, at_fit, pred, frames)
    params = _parameter_table(fit)
    notes = _notes(study, search, corr, fit, n_design=n_design, simulated=simulated,
                   budget=budget, bootstrap=bootstrap)
    sources = tuple(study.table.sources)
    cal = {
        "method": "simulated method of moments on quadratic response surfaces (common random "
                  "numbers; collision moment smoothed as an empirical log rate); uncertainty: "
                  "parametric bootstrap of the moments, refitted on the surfaces",
        "source": ", ".join(os.path.basename(s) for s in sources) or "<table>",
        "conditions": list(conds), "circuit": runner.circuit.name,
        "controller_set": runner.set_name, "seed": seed, "participants": n,
        "simulated": simulated, "bootstrap": bootstrap, "budget": budget,
        "rounds": search.rounds, "converged": search.converged,
        "corrections": corr.corrections,
        **_fit_tables(fit, params, bounds, base, rows),
    }
    desc = (f"Calibrated on {cal['source']} ({', '.join(conds)}; {n} participants) by "
            f"simulated moments; other traits from pool {base.name!r}")
    fitted = replace(fit.fitted, name=name, description=desc, calibration=cal,
                     source="<calibration>")
    settings = {"conditions": list(conds), "conditions_all": list(all_conds),
                "participants": n, "simulated": simulated, "bootstrap": bootstrap,
                "seed": seed, "budget": budget, "controller_set": runner.set_name,
                "circuit": runner.circuit.name, "sources": sources,
                "trials_simulated": runner.trials_run, "rounds": search.rounds,
                "widened": search.widened, "corrections": corr.corrections,
                "corrected": corr.corrected, "converged": search.converged,
                "search": search.history}
    return CalibrationResult(pool=fitted, moments=pd.DataFrame(rows), parameters=params,
                             draws=fit.draws, observed=study.observed.reset_index(drop=True),
                             predicted=pred, settings=settings, notes=tuple(notes))


# --------------------------------------------------------------------------------------------
# the steps
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Study:
    """The observed study as the fit reads it."""

    table: Any          # the TrialTable
    observed: Any       # DataFrame: participant, condition, time_s, collisions, completed
    conds: tuple        # the calibration conditions
    all_conds: tuple    # every condition of the study
    n: int              # participants (at least 2)
    m_obs: np.ndarray   # the observed moments of the calibration conditions
    scale: np.ndarray   # their standard errors: the residuals' unit


def _read_study(trials, conditions, circuit, controller_set, base_pool):
    """The study's trials and moments, the base pool and the runner of its conditions
    (validated): ``(study, base, runner)``."""
    from ...ingest import TrialTable, load_trials
    from ..pool import load_pool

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
    study = _Study(table, observed, conds, all_conds, n, _moments(observed, conds),
                   _moment_errors(observed, conds))
    return study, base, runner


def _moment_errors(observed, conds) -> np.ndarray:
    """The observed moments' standard errors: the residuals' scale."""
    scale = []
    for c in conds:
        g = observed[observed["condition"] == c]
        k = len(g)
        sd = max(float(g["time_s"].std(ddof=1)), 1.0)
        p = float(g["collisions"].mean())
        scale += [sd / math.sqrt(k), sd / math.sqrt(2 * (k - 1)), math.sqrt((p + 0.5 / k) / k)]
    return np.array(scale)


def _natural(z) -> list[float]:
    """The parameters ``z`` (fitting scale) on their natural scale."""
    return [_from_fit(p, v) for p, v in zip(PARAMETERS, z, strict=True)]


@dataclass(frozen=True)
class _Bounds:
    """The parameters' bounds on the fitting scale (the top speed capped at the chair's)."""

    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def of(cls, v_max: float) -> _Bounds:
        lo = np.array([_to_fit(p, p.lo) for p in PARAMETERS])
        hi = np.array([_to_fit(p, min(p.hi, v_max) if p.name == "v_pref_mean" else p.hi)
                       for p in PARAMETERS])
        return cls(lo, hi)

    def box(self, centre, width):
        """The design box around ``centre``, moved inside the bounds where it would cross
        them (the same width)."""
        lo, hi = self.lo, self.hi
        width = np.minimum(width, (hi - lo) / 2)
        c = np.clip(centre, lo + width, hi - width)
        return c, width


class _Progress:
    """``progress(done, total)`` in simulated trials: the runs finished so far (``done``)
    plus the running one's own count, against an estimate of the total."""

    def __init__(self, progress, total: int):
        self.progress, self.total, self.done = progress, total, 0

    def __call__(self, d, total):
        if self.progress is not None:
            self.progress(min(self.done + d, self.total), self.total)


@dataclass(frozen=True)
class _Search:
    """The response-surface search's outcome: the last round's surfaces and solution."""

    surf: _Surface
    z: np.ndarray          # the solution (fitting scale)
    reach_lo: np.ndarray   # how far a solve may go on the last surfaces
    reach_hi: np.ndarray
    rounds: int
    converged: bool
    widened: bool
    history: list


def _search(runner, base, study, bounds, *, seed, budget, simulated, prog) -> _Search:
    """Simulate a design around the box, fit the surfaces, solve them for the observed
    moments, and recentre (or widen) the box until the solution lies inside it."""
    lo, hi = bounds.lo, bounds.hi
    conds, m_obs, scale = study.conds, study.m_obs, study.scale
    v_max = float(runner.spec.v_max)
    unit = _ccd(len(PARAMETERS))
    n_design = len(unit)
    # a fixed start (not the base pool's values, which may be an earlier calibration): the
    # same data, base traits and seed give the same fit, whatever pool file it started from
    start = np.array([_to_fit(p, v) for p, v in zip(PARAMETERS, _START, strict=True)])
    start = np.clip(start, lo, hi)
    crn = (seed, 0)  # the design's participants: the same seeds for every candidate
    centre, width = bounds.box(start, _HALF_WIDTH)
    rounds, converged, widened = 0, False, False
    history = []
    for _ in range(budget):
        rounds += 1
        z_design = centre + unit * width
        frames_d = runner.run([(_pool_with(base, _natural(z), v_max=v_max), crn, simulated)
                               for z in z_design], conds, progress=prog)
        prog.done += n_design * simulated * len(conds)
        arrays = _design_arrays(frames_d, conds)
        surf = _Surface.fit(z_design, _point_stats(arrays), centre, width)
        reach_lo = np.maximum(lo, centre - _REACH * width)
        reach_hi = np.minimum(hi, centre + _REACH * width)
        z_hat = surf.solve(m_obs, scale, centre, reach_lo, reach_hi)
        history.append(_natural(z_hat))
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
        centre, width = bounds.box(z_hat, np.maximum(width, need) if wider else width)
    return _Search(surf, z_hat, reach_lo, reach_hi, rounds, converged, widened, history)


@dataclass(frozen=True)
class _Correction:
    """The bootstrap correction's outcome at the point it settled on."""

    z_at: np.ndarray     # where the bootstrap studies were simulated
    z_hat: np.ndarray    # the corrected fit
    mb: np.ndarray       # the bootstrap studies' moments there
    gap: np.ndarray      # their mean's distance from the observed (standard errors)
    offset: np.ndarray   # their mean less the surfaces' prediction
    corrections: int
    corrected: bool
    tol: float


def _correct(runner, base, study, bounds, search, *, seed, bootstrap, prog) -> _Correction:
    """Bootstrap studies of the observed size at the fit, and the fit corrected by their
    mean's offset from the surfaces, repeated until their mean moments are the observed."""
    conds, n, m_obs, scale = study.conds, study.n, study.m_obs, study.scale
    surf, reach_lo, reach_hi = search.surf, search.reach_lo, search.reach_hi
    v_max = float(runner.spec.v_max)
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
    z_at = search.z
    corrections = 0
    tol = max(0.2, 2.0 / math.sqrt(bootstrap))
    tried = []
    for corrections in range(1, _CORRECTIONS + 1):
        boot = runner.run([(_pool_with(base, _natural(z_at), v_max=v_max), (seed, 1, b), n)
                           for b in range(bootstrap)], conds, progress=prog)
        prog.done += bootstrap * n * len(conds)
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
    lo, hi = bounds.lo, bounds.hi
    eps = 1e-9 * (hi - lo)
    z_hat = np.where(z_hat - lo < eps, lo, np.where(hi - z_hat < eps, hi, z_hat))
    return _Correction(z_at, z_hat, mb, gap, offset, corrections, corrected, tol)


@dataclass(frozen=True)
class _Fit:
    """The fitted parameters, their bootstrap draws and what the notes say of them."""

    z_hat: np.ndarray    # the fit (fitting scale)
    theta: list          # the fit (natural scale)
    fitted: Any          # the base pool with the fit
    draws: np.ndarray    # (bootstrap, 3) draws of the parameters (natural scale)
    cov: np.ndarray      # their covariance (fitting scale)
    at_edge: int         # refits stopped at the reach of the design box
    resid: np.ndarray    # the fitted moments off the observed (standard errors)


def _refit_draws(base, study, bounds, search, corr, *, v_max) -> _Fit:
    """Each bootstrap study's moments matched again on the corrected surfaces: draws of the
    parameters centred on the fit, their covariance, and the fit's residuals."""
    lo, hi = bounds.lo, bounds.hi
    surf, reach_lo, reach_hi = search.surf, search.reach_lo, search.reach_hi
    z_hat, z_at, mb, offset = corr.z_hat, corr.z_at, corr.mb, corr.offset
    scale, m_obs, bootstrap = study.scale, study.m_obs, len(corr.mb)
    theta = _natural(z_hat)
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
    draws = np.array([_natural(r) for r in zb])
    cov = np.cov(zb, rowvar=False)
    resid = (surf.predict(z_hat) + offset - m_obs) / scale
    return _Fit(z_hat, theta, fitted, draws, cov, at_edge, resid)


def _predict(runner, base, study, fit, *, seed, simulated, prog):
    """Each draw drives a study of the observed size in every condition, the fit itself
    ``simulated`` participants of their own seeds: ``(at_fit, pred, frames)``."""
    n, all_conds = study.n, study.all_conds
    v_max = float(runner.spec.v_max)
    # predictions: each draw drives a study of the observed size in every condition; the
    # fit itself with `simulated` participants of their own seeds gives the "simulated"
    # column
    studies = [(_pool_with(base, list(d), v_max=v_max), (seed, 2, b), n)
               for b, d in enumerate(fit.draws)]
    studies.append((fit.fitted, (seed, 3), simulated))
    frames = runner.run(studies, all_conds, progress=prog)
    prog.done = prog.total
    prog(0, prog.total)
    at_fit = _moments(frames[-1], all_conds).reshape(len(all_conds), 3)
    pred = {c: np.array([_moments(f, (c,)) for f in frames[:-1]]) for c in all_conds}
    return at_fit, pred, frames


def _moment_rows(study, at_fit, pred, frames) -> list[dict]:
    """The moments table's rows: each condition's moments, then the within-participant
    differences of mean times."""
    observed, conds, all_conds = study.observed, study.conds, study.all_conds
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
    return rows


def _parameter_table(fit):
    """One row per fitted parameter: estimate, 95 % interval of the draws, bootstrap sd."""
    import pandas as pd

    prows = []
    for j, p in enumerate(PARAMETERS):
        q = np.percentile(fit.draws[:, j], [2.5, 97.5])
        prows.append({"parameter": p.name, "trait": p.trait, "field": p.field,
                      "estimate": float(fit.theta[j]), "lo": float(q[0]), "hi": float(q[1]),
                      "scale": p.scale,
                      "sd_fit_scale": float(math.sqrt(max(fit.cov[j, j], 0)))})
    return pd.DataFrame(prows)


def _notes(study, search, corr, fit, *, n_design, simulated, budget, bootstrap) -> list[str]:
    """What the result's notes say: unfinished trials, the search, the correction, the
    box, the refits at its edge and the fitted moments' residuals."""
    observed, conds = study.observed, study.conds
    notes = []
    unfinished = observed[observed["completed"] == 0]
    if len(unfinished):
        notes.append(f"{len(unfinished)} unfinished trial(s) (completed = 0) enter with their "
                     f"capped time: " + ", ".join(f"{p}/{c}" for p, c in zip(
                         unfinished["participant"], unfinished["condition"], strict=True)))
    if search.converged:
        notes.append(f"the response-surface search converged in {search.rounds} round(s) of "
                     f"{n_design} candidates x {simulated} simulated participants")
    else:
        notes.append(f"the response-surface search did not converge within its budget of "
                     f"{budget} round(s): the fit lies outside the middle of the last design "
                     f"box; the estimate is an extrapolation")
    if not corr.corrected:
        notes.append(f"after {corr.corrections} round(s) of the bootstrap correction the "
                     f"simulated studies' mean moments are still off the observed by more than "
                     f"{corr.tol:.2g} standard errors; the fit is the evaluated point nearest "
                     f"the study (off by " + ", ".join(f"{g:.2f}" for g in corr.gap) + "): the "
                     "model does not reproduce these moments together")
    if search.widened:
        notes.append("the design box was widened around the fit: the study pins the "
                     "parameters down less than the first box spans")
    if fit.at_edge:
        notes.append(f"{fit.at_edge} of {bootstrap} bootstrap refits reached the edge of the "
                     f"design box's reach: they count as reaching the parameter's bound (the "
                     f"intervals extend to it)")
    notes.append("fitted moments (surfaces, corrected) off the observed by " + ", ".join(
        f"{r:+.2f}" for r in fit.resid) + " standard errors (" + ", ".join(
        f"{c}:{m}" for c in conds for m in MOMENTS) + ")")
    return notes


def _fit_tables(fit, params, bounds, base, rows) -> dict:
    """The calibration table's parameters, covariance, fixed traits and validation rows."""
    b_traits = base.kinds[0][2]
    return {
        "parameters": {p.name: {"trait": p.trait, "field": p.field, "scale": p.scale,
                                "estimate": float(fit.theta[j]), "lo": float(params["lo"][j]),
                                "hi": float(params["hi"][j]),
                                "bound_lo": float(_from_fit(p, bounds.lo[j])),
                                "bound_hi": float(_from_fit(p, bounds.hi[j]))}
                       for j, p in enumerate(PARAMETERS)},
        "covariance": [[float(v) for v in row] for row in np.atleast_2d(fit.cov)],
        "fixed": [t for t in b_traits if t not in {p.trait for p in PARAMETERS}],
        # the validation rows (finite ones), for reports that use the pool without refitting
        "validation": {f"{r['condition']}__{r['moment']}": {
            k: r[k] for k in ("observed", "study_lo", "study_hi", "simulated", "lo", "hi")}
            for r in rows if all(math.isfinite(r[k]) for k in
                                 ("observed", "study_lo", "study_hi", "simulated", "lo", "hi"))},
    }
