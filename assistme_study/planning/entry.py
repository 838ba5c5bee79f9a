"""The public entry of study planning: :func:`power`, its steps from the checked parameters
to a :class:`~assistme_study.planning.result.PowerResult`."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from .cache import _cache_key
from .common import DEFAULT_PARTICIPANTS, DEFAULT_POOL_DRAWS
from .decide import _columns
from .draws import _has_uncertainty, _load_pool, _power_over_draws
from .effect import _effect_doc
from .engines import _make_engine
from .exact import _plan
from .minimum import _min_n_frame
from .montecarlo import _round_targets
from .notes import _notes
from .options import _check_budget, _check_options, _check_pairs, _Options
from .result import PowerResult
from .sources import _build_source, _check_score_range, _pool_name, _Source
from .sweep import _Sweep

if TYPE_CHECKING:  # pragma: no cover
    from ..ingest import TrialTable


def power(trials: TrialTable | str | Sequence[str] | None = None, *, pool=None, effect=None,
          participants: Sequence[int] = DEFAULT_PARTICIPANTS, studies: int = 2000,
          max_studies: int | None = None, alpha: float = 5.0, metrics="all", tests="all",
          level: float = 0.05, seed: int = 1, null: bool = False,
          p_adjust: str | None = "none", pairs=None, source_uncertainty: str | None = None,
          method: str = "auto", workers: int | None = None, scheduler: str | None = None,
          processes: bool = True, cache: str | os.PathLike | None = None,
          chunk_size: int = 250, pool_size: int = 200, timeout: float = 10.0,
          progress: Callable[[int, int], None] | None = None,
          log: Callable[[str], None] | None = None, pool_uncertainty: str | None = None,
          pool_draws: int = DEFAULT_POOL_DRAWS) -> PowerResult:
    """Power (or, with ``null=True``, size) of Friedman's and Conover's tests.

    Parameters
    ----------
    trials : TrialTable, long DataFrame, path or list of paths, optional
        A real study to resample (a DataFrame is read by :func:`~assistme_study.ingest.
        trials_from_frame`): each simulated study of ``n`` participants draws ``n``
        whole blocks (participants, all conditions) with replacement.
    pool : str, path or Pool, optional
        Simulated participant pool (``experienced``, ``impaired``, a pool file or a
        :class:`~assistme_study.sim.Pool`): a pool of ``pool_size`` participants is
        simulated and resampled (once per parameter draw, see ``pool_uncertainty``).
    effect : Effect, dict or str, optional
        An assumed effect instead of data (see :class:`Effect`).
    participants : sequence of int
        Sample sizes (each in [2, :data:`MAX_PARTICIPANTS`]).
    studies : int
        Monte Carlo studies per size in the first round (and the budget that decides
        whether a size is enumerated exactly, ``method="auto"``).
    max_studies : int, optional
        Cap of the Monte Carlo rounds per size (default ``max(100000, studies)``; at most
        :data:`MAX_STUDIES`). ``max_studies=studies`` turns the rounds off.
    alpha : float
        Seconds per collision in the score ``s = t + alpha c``.
    metrics : 'all' or some of 'score', 'time', 'collisions'
    tests : 'all' or some of 'chi2', 'exact', 'iman-davenport', 'conover'
        ``conover`` gives one row per pair: the probability that the pair is declared
        different (adjusted p <= level) after ``p_adjust``, without an omnibus gate.
    level : float
        Significance level in (0, 1); a study rejects when p <= level.
    seed : int
        Seed of every random stream (see the notes of :mod:`assistme_study.planning`).
    null : bool
        Permute the condition labels within each block: H0 holds, the rate is the size.
    p_adjust : str
        Adjustment of Conover's p-values (``none, holm, bonferroni, fdr_bh, single-step``).
    pairs : sequence of 'A-B' or (A, B), optional
        Conover pairs to report (default every pair).
    source_uncertainty : 'none' or 'bayesian-bootstrap', optional
        How a resampled source stands for the population: ``bayesian-bootstrap`` (the
        default for ``trials``) draws Dirichlet(1, ..., 1) weights over the source's
        participants for every study, ``none`` (the default for ``pool``) resamples them
        with equal weights. Not applicable to ``effect``.
    method : 'auto', 'exact' or 'monte-carlo'
        ``auto``: enumerate a size exactly when it has at most ``studies`` compositions;
        ``exact`` for every size (up to :data:`MAX_COMPOSITIONS` compositions), or Monte
        Carlo for every size.
    workers, scheduler, processes :
        ``workers=N`` runs the chunks on a local Dask cluster of N workers (separate
        processes unless ``processes=False``; more than the machine's cores are capped, with
        a note); ``scheduler`` on an existing cluster (``tcp://HOST:PORT``).
    cache : path, optional
        Folder of finished chunks: a sweep run again (or resumed) reuses the chunks that
        verify.
    chunk_size : int
        Studies per chunk. Part of the random streams: the same seed and chunk size give the
        same numbers.
    pool_size : int
        Participants simulated for ``pool`` (per parameter draw; at most
        :data:`MAX_POOL_SIZE`).
    pool_uncertainty : 'calibration' or 'none', optional
        For a calibrated pool (one whose ``[calibration]`` table has a covariance):
        ``calibration`` (the default for ``pool``) draws the calibrated parameters
        ``pool_draws`` times from the calibration's uncertainty
        (:func:`assistme_study.sim.calibrate.draw_pool`: normal on the fitting scale with
        the fit's estimate and covariance, within its bounds), simulates ``pool_size``
        participants under each draw with the same seed (common random numbers: the draws
        differ by their parameters only) and runs one sweep per draw; the power is the mean
        over the draws, so it integrates over what the calibration did not pin down.
        ``none`` keeps the parameters at their estimates (one pool). A pool without
        calibration uncertainty is used as it is (said in the notes). Only for ``pool``.
    pool_draws : int
        Parameter draws for ``pool_uncertainty="calibration"`` (1 to
        :data:`MAX_POOL_DRAWS`); each simulates its own pool, so the time grows with it.
    timeout : float
        Seconds to wait for the Dask scheduler.
    progress : callable(done, total), optional
        Called after each finished chunk (``total``: the chunks planned so far).
    log : callable(message), optional
        Called once per size when it is finished, with a one-line summary.

    Returns
    -------
    PowerResult

    Raises
    ------
    ParameterError
        A parameter out of its range, or a sweep above the documented caps
        (:data:`MAX_PARTICIPANTS`, :data:`MAX_STUDIES`, :data:`MAX_WORK`,
        :data:`CHUNK_MEMORY`), refused before anything is allocated.

    Notes
    -----
    The chi-square and Iman-Davenport p-values are their asymptotic approximations; the
    exact p-value comes from each tie pattern's null distribution, built once and looked up
    (:func:`assistme_study.stats.batch.exact_pvalues`, which names any Monte Carlo fallback). The
    interval is Wilson's 95% score interval on the rejection count; it covers the Monte Carlo
    error only. ``source_uncertainty`` covers how much the source's participants could
    differ from the population's, under the assumption that they are a sample of it; neither
    covers participants unlike any in the source.

    References
    ----------
    Rubin, D. B. (1981). The Bayesian bootstrap. *The Annals of Statistics*, 9(1), 130-134.

    Examples
    --------
    >>> import assistme_study as am
    >>> r = am.power("data/paper_trials_long.csv", participants=[4, 8], metrics="collisions",
    ...              tests="exact", source_uncertainty="none")
    >>> r.rows[["n", "method", "power"]].round(4).to_numpy().tolist()
    [[4, 'exact', 0.0078], [8, 'exact', 0.3975]]
    """
    args = dict(locals())
    opt = _check_options(args)
    notes = list(opt.notes)
    pool_uncertainty = opt.pool_uncertainty
    if pool is not None:  # the caps at the least k and B, before a pool is simulated
        _check_budget(opt.sizes, 2, opt.studies, opt.max_studies, opt.chunk_size,
                      len(opt.metrics), 2, least=True)
    if pool is not None and pool_uncertainty == "calibration":
        pobj = _load_pool(pool)
        if _has_uncertainty(pobj):
            return _power_over_draws(args, pobj, opt.pool_draws, power)
        notes.append(f"pool uncertainty: the pool {_pool_name(pool)} carries no calibration "
                     f"uncertainty (no [calibration] covariance, or a zero one); its "
                     f"parameters are used as they are")
        pool, pool_uncertainty = pobj, "none"

    src = _build_source(opt.kind, trials, pool, effect, pool_size=opt.pool_size,
                        seed=opt.seed)
    _check_source_fits(src, opt)
    if opt.p_adjust != "none" and "conover" not in opt.tests:
        notes.append(f"p_adjust {opt.p_adjust} adjusts Conover's pairwise p-values; the tests "
                     f"run ({', '.join(opt.tests)}) have none, so it changes nothing")
    pr = _check_pairs(pairs, src.conditions)
    spec = _chunk_spec(opt, null, pr)
    plan = _plan(spec, src, opt.sizes, opt.metrics, opt.studies, opt.method)
    cache_dir, base_key = _cache_key(cache, src, spec)
    engine = _make_engine(opt.workers, opt.scheduler, processes, timeout)
    sweep = _Sweep(spec, src, plan, opt.sizes, opt.metrics, len(_columns(opt.tests, pr)),
                   engine=engine,
                   targets=_round_targets(opt.studies, opt.max_studies, opt.adaptive),
                   max_studies=opt.max_studies, chunk_size=opt.chunk_size,
                   adaptive=opt.adaptive, cache_dir=cache_dir, base_key=base_key,
                   progress=progress, log=log)
    sweep.run()
    frame = sweep.rows(_columns(opt.tests, pr))
    notes += _notes(src, opt.metrics, opt.alpha, sweep.exact_method, null,
                    opt.source_uncertainty, frame, plan, sweep.undecided, opt.max_studies,
                    opt.studies, opt.adaptive)
    notes += sweep.cache_notes()
    return _result(opt, src, sweep, frame, null=null, notes=notes,
                   pool_uncertainty=pool_uncertainty)


def _check_source_fits(src: _Source, opt: _Options) -> None:
    """Refuse, now that the source's conditions ``k`` and participants ``B`` are known, a
    sweep above the caps, and a score that overflows the float range."""
    k = len(src.conditions)
    B = src.blocks.shape[0] if src.blocks is not None else 0
    _check_budget(opt.sizes, k, opt.studies, opt.max_studies, opt.chunk_size,
                  len(opt.metrics), B)
    if "score" in opt.metrics:
        _check_score_range(src, opt.alpha)


def _chunk_spec(opt: _Options, null: bool, pairs: list[tuple[int, int, str]]) -> dict:
    """What every chunk's and every enumeration's counts depend on (JSON-ready; hashed into
    the cache's key): the seed, H0, the tests and their level, the metrics, the pairs."""
    return {"seed": opt.seed, "null": bool(null), "level": opt.level, "alpha": opt.alpha,
            "metrics": list(opt.metrics), "tests": list(opt.tests), "p_adjust": opt.p_adjust,
            "pairs": [tuple(p) for p in pairs], "kind": opt.kind,
            "source_uncertainty": opt.source_uncertainty}


def _result(opt: _Options, src: _Source, sweep: _Sweep, frame, *, null: bool, notes: list[str],
            pool_uncertainty: str) -> PowerResult:
    """The :class:`PowerResult` of a finished sweep: its rows, their smallest n, the notes."""
    return PowerResult(rows=frame, min_n=_min_n_frame(frame, opt.sizes), level=opt.level,
                       alpha=opt.alpha, tests=opt.tests, metrics=opt.metrics,
                       participants=opt.sizes, studies=opt.studies, seed=opt.seed,
                       engine=sweep.engine.label if sweep.state else "exact enumeration (no "
                                                                     "Monte Carlo)",
                       null=bool(null), p_adjust=opt.p_adjust, source=src.label,
                       conditions=src.conditions, exact_method=sweep.exact_method,
                       notes=tuple(notes), source_uncertainty=opt.source_uncertainty,
                       max_studies=opt.max_studies,
                       effect=_effect_doc(src.effect) if src.effect is not None else None,
                       pool_uncertainty=pool_uncertainty)
