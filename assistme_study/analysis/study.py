"""The study pipeline: trial table -> scores -> per-metric statistics, and its re-runs over
alpha (:func:`alpha_sensitivity`, :func:`alpha_breakpoints`, which call :func:`analyse`
and which :func:`analyse` calls for ``sensitivity=``: one module, so no circle)."""

from __future__ import annotations

import math
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..errors import DataError, IncompleteBlocksWarning, ParameterError
from ..scoring import DEFAULT_ALPHA, check_alpha, score_table
from ..stats import (
    check_seed,
    describe,
    durbin_conover,
    friedman,
    normality,
    paired_effects,
    paired_posthoc,
    parametric_alternative,
    parametric_checks,
)
from ..stats.adjust import _check_p_adjust
from .checks import (
    _check_alphas,
    _check_finite_scores,
    _check_flag,
    _check_metrics,
    _check_posthoc,
    _check_trials,
    _complete,
)
from .order import order_effects
from .results import MetricAnalysis, StudyAnalysis
from .sensitivity import _decimal_places

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from ..ingest import TrialTable


def analyse(trials: TrialTable, *, alpha: float = DEFAULT_ALPHA,
            metrics: str | Sequence[str] = "all", p_adjust: str | None = "none",
            strict: bool = False, outlier_rule: str = "tukey", exact: bool = True,
            seed: int | None = 0, posthoc: str = "conover",
            sensitivity: str | Sequence[float] | None = None,
            effects: bool = True, order: bool = True) -> StudyAnalysis:
    """Analyse a within-subject study: descriptives, normality, Friedman, pairwise tests,
    effect sizes.

    Parameters
    ----------
    trials : TrialTable
        From :func:`assistme_study.load_trials`.
    alpha : float, default 5
        Seconds added per collision in the score ``s = t + alpha * c``.
    metrics : 'all' or sequence of {'score', 'time', 'collisions'}
    p_adjust : str, default 'none'
        Multiple-comparison method of the pairwise tests (see :data:`stats.P_ADJUST`).
    strict : bool, default False
        Make incomplete blocks and unfinished trials an error instead of dropping them with a
        warning.
    outlier_rule : {'tukey', 'quantile'}
    exact : bool, default True
        Compute the permutation p-value of Friedman's test.
    seed : int >= 0, optional
        Seed of every Monte Carlo step (permutation p-values of large designs, sign flips
        above n = 20). Validated once, whichever path
        runs.
    posthoc : {'conover', 'wilcoxon-exact', 'sign-flip'}, default 'conover'
        Pairwise test (:func:`stats.durbin_conover` or :func:`stats.paired_posthoc`).
    sensitivity : 'auto', sequence of alphas, or None
        Also compute the score's sensitivity to alpha: ``'auto'`` gives the exact break
        points (:func:`alpha_breakpoints`), a sequence a grid (:func:`alpha_sensitivity`);
        stored in ``.sensitivity``.
    effects : bool, default True
        Paired effect sizes per pair (:func:`stats.paired_effects`).
    order : bool, default True
        When the trials carry the presentation order (an ``order`` column, or trial logs),
        the order's design and Friedman's test of position (:func:`order_effects`), stored
        in ``.order``.

    Returns
    -------
    StudyAnalysis
        Per metric also ``effects`` and, when Shapiro-Wilk does not reject normality of the
        rm-ANOVA residuals or of any pair's differences (``parametric_checks``), the
        parametric alternative (``parametric``: rm-ANOVA with sphericity and paired t tests),
        reported beside the rank tests.

    Warns
    -----
    IncompleteBlocksWarning
        When participants lacking some condition are dropped (listed in the message and in
        ``dropped_participants``).
    UnfinishedTrialsWarning
        When trials marked ``completed = 0`` were left out (``trials.unfinished``; also a
        note). Such a trial was stopped before the goal, so its time is censored, not a
        completion time: it is never analysed as one. Its block is incomplete unless the
        participant has another, finished trial in that condition (with ``aggregate``).

    Examples
    --------
    >>> import assistme_study as am
    >>> res = am.analyse(am.load_trials("data/paper_trials_long.csv"), alpha=5)
    >>> f = res["score"].friedman
    >>> round(f.statistic, 3), round(f.pvalue, 4), round(f.exact_pvalue, 4)
    (8.0, 0.0183, 0.0046)
    >>> round(res["collisions"].friedman.kendall_w, 3)
    0.375
    """
    opts = _checked_options(trials, alpha=alpha, metrics=metrics, p_adjust=p_adjust,
                            strict=strict, seed=seed, posthoc=posthoc,
                            sensitivity=sensitivity)
    complete, dropped, scores = _complete_scores(opts.trials, opts.alpha, strict)
    results = {name: _analyse_metric(scores, name, len(complete.participants), opts,
                                     outlier_rule=outlier_rule, exact=exact, effects=effects)
               for name in opts.metrics}
    sens = _sensitivity(opts, sensitivity, strict=strict, posthoc=posthoc)
    order_res = (order_effects(complete, scores=scores, metrics=opts.metrics, alpha=opts.alpha,
                               seed=opts.seed)
                 if order else None)
    return StudyAnalysis(alpha=opts.alpha, conditions=complete.conditions,
                         participants=complete.participants, dropped_participants=dropped,
                         metrics=results, p_adjust=opts.p_adjust, notes=tuple(complete.notes),
                         scores=scores, posthoc_method=opts.posthoc, sensitivity=sens,
                         order=order_res)


@dataclass(frozen=True)
class _Options:
    """:func:`analyse`'s options, validated once."""

    trials: TrialTable
    alpha: float
    metrics: tuple[str, ...]
    p_adjust: str
    seed: int | None
    posthoc: str


def _checked_options(trials, *, alpha, metrics, p_adjust, strict, seed, posthoc,
                     sensitivity) -> _Options:
    """Every option checked before any work: one clear error naming the parameter."""
    trials = _check_trials(trials)
    a = check_alpha(alpha)
    _check_flag(strict, "strict")
    names = _check_metrics(metrics)
    method = _check_p_adjust(p_adjust)
    seed = check_seed(seed)
    ph_method = _check_posthoc(posthoc)
    if ph_method != "conover" and method == "single-step":
        raise ParameterError("p_adjust='single-step' applies to Conover's t only; use holm, "
                             f"bonferroni or fdr_bh with posthoc={ph_method!r}")
    if sensitivity is not None and not (isinstance(sensitivity, str) and
                                        sensitivity == "auto"):
        if isinstance(sensitivity, str) or not isinstance(sensitivity, Sequence):
            raise ParameterError(f"sensitivity must be 'auto', a sequence of alphas or None, "
                                 f"got {sensitivity!r}")
        _check_alphas(sensitivity, "sensitivity")
    return _Options(trials=trials, alpha=a, metrics=names, p_adjust=method, seed=seed,
                    posthoc=ph_method)


def _complete_scores(trials: TrialTable, a: float, strict: bool):
    """The complete blocks (unfinished trials and incomplete blocks left out, with a warning)
    and their scores, with ``time_s`` named ``time``."""
    complete, dropped = _complete(trials, strict)
    if complete.unfinished:
        from ..errors import UnfinishedTrialsWarning

        warnings.warn(next(n for n in complete.notes if "unfinished trial" in n),
                      UnfinishedTrialsWarning, stacklevel=3)
    if len(complete.participants) < 1:
        where = ", ".join(trials.sources) or "data"
        raise DataError(f"{where}: no complete block: every participant misses some condition "
                        f"({', '.join(trials.conditions)})")
    scores = score_table(complete, a)
    _check_finite_scores(scores, a)
    return complete, dropped, scores.rename(columns={"time_s": "time"})


def _analyse_metric(scores: pd.DataFrame, name: str, n_blocks: int, opts: _Options, *,
                    outlier_rule: str, exact: bool, effects: bool) -> MetricAnalysis:
    """One metric: descriptives, normality, Friedman, the pairwise test, effects and, when
    normality is not rejected, the parametric alternative; their notes in one list."""
    mnotes = []
    desc = describe(scores, dv=name)
    norm = normality(scores, dv=name, outlier_rule=outlier_rule)
    fr = friedman(scores, dv=name, exact=exact, seed=opts.seed)
    ph = None
    if opts.posthoc != "conover":
        ph = paired_posthoc(scores, dv=name, method=opts.posthoc, p_adjust=opts.p_adjust,
                            seed=opts.seed)
    elif n_blocks >= 2:
        ph = durbin_conover(scores, dv=name, p_adjust=opts.p_adjust)
    else:
        mnotes.append("pairwise comparisons need at least 2 complete blocks")
    eff = paired_effects(scores, dv=name) if effects else None
    par = checks = None
    if n_blocks >= 3:
        checks = parametric_checks(scores, dv=name)
        if bool((checks["normal"] == True).all()):  # noqa: E712 - may hold strings
            par = parametric_alternative(scores, dv=name, p_adjust=opts.p_adjust)
            mnotes.append("Shapiro-Wilk does not reject normality of the rm-ANOVA "
                          "residuals or of any pair's differences (each p >= 0.05): the "
                          "repeated-measures ANOVA and paired t tests are reported as the "
                          "parametric alternative, beside the rank tests")
    mnotes.extend(norm.notes)
    mnotes.extend(fr.notes)
    for extra in (ph.notes if ph is not None else (), eff.notes if eff is not None else (),
                  par.notes[1:] if par is not None else ()):
        mnotes.extend(n for n in extra if n not in mnotes)
    if (fr.n < 6 and fr.exact_pvalue is not None and fr.exact_method.startswith("exact")
            and fr.n > 1 and abs(fr.exact_pvalue - fr.pvalue) > 1e-12):
        mnotes.append(f"n = {fr.n} blocks: the chi-square p-value ({fr.pvalue:.4g}) is an "
                      f"approximation; the exact permutation p-value is "
                      f"{fr.exact_pvalue:.4g}")
    return MetricAnalysis(metric=name, descriptives=desc, normality=norm, friedman=fr,
                          posthoc=ph, notes=tuple(mnotes), effects=eff, parametric=par,
                          parametric_checks=checks)


def _sensitivity(opts: _Options, sensitivity, *, strict: bool, posthoc: str):
    """The score's sensitivity to alpha (``sensitivity=``): break points or a grid."""
    if sensitivity is None:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IncompleteBlocksWarning)  # warned above
        if isinstance(sensitivity, str):
            return alpha_breakpoints(opts.trials, strict=strict, seed=opts.seed)
        return alpha_sensitivity(opts.trials, list(sensitivity), p_adjust=opts.p_adjust,
                                 strict=strict, seed=opts.seed, posthoc=posthoc)


def alpha_sensitivity(trials: TrialTable, alphas: Sequence[float] = (0, 5, 10), *,
                      p_adjust: str | None = "none", strict: bool = False,
                      seed: int | None = 0, posthoc: str = "conover") -> pd.DataFrame:
    """Re-run the score analysis for each alpha; one tidy row per alpha.

    Columns: ``alpha, statistic, df, pvalue, kendall_w, f_statistic, f_pvalue, exact_pvalue``,
    ``mean_<condition>`` for each condition, ``posthoc`` (the pairwise test that ran, as
    :func:`analyse`'s ``posthoc``), ``posthoc_min_p`` (its smallest pairwise p, adjusted as
    ``p_adjust``) and ``posthoc_degenerate`` (that test's statistic is degenerate: Conover's
    with every participant ranking alike).

    Examples
    --------
    >>> import assistme_study as am
    >>> t = am.load_trials("data/paper_trials_long.csv")
    >>> am.alpha_sensitivity(t, [0, 5, 10])[["alpha", "statistic"]].to_numpy().tolist()
    [[0.0, 8.0], [5.0, 8.0], [10.0, 8.0]]
    """
    import pandas as pd

    trials = _check_trials(trials, "alpha_sensitivity")
    if isinstance(alphas, int | float) and not isinstance(alphas, bool):
        alphas = [alphas]
    alphas = _check_alphas(alphas, "alphas")
    rows = []
    with warnings.catch_warnings():
        # the same incomplete-block warning would repeat once per alpha; warn once below
        warnings.simplefilter("ignore", IncompleteBlocksWarning)
        for a in alphas:
            res = analyse(trials, alpha=a, metrics=("score",), p_adjust=p_adjust,
                          strict=strict, seed=seed, effects=False, order=False,
                          posthoc=posthoc)
            f = res["score"].friedman
            row = {"alpha": res.alpha, "statistic": f.statistic, "df": f.df,
                   "pvalue": f.pvalue, "kendall_w": f.kendall_w,
                   "f_statistic": f.f_statistic, "f_pvalue": f.f_pvalue,
                   "exact_pvalue": f.exact_pvalue}
            for c, m in zip(res["score"].descriptives["condition"],
                            res["score"].descriptives["mean"], strict=True):
                row[f"mean_{c}"] = m
            ph = res["score"].posthoc
            row["posthoc"] = res.posthoc_method
            row["posthoc_min_p"] = float(ph.table["p_adj"].min()) if ph is not None else None
            row["posthoc_degenerate"] = bool(ph is not None and any(
                "degenerate" in n for n in ph.notes))
            rows.append(row)
    if rows and res.dropped_participants:
        warnings.warn(f"alpha sensitivity: dropped incomplete blocks "
                      f"{', '.join(res.dropped_participants)}", IncompleteBlocksWarning,
                      stacklevel=2)
    return pd.DataFrame(rows)


def alpha_breakpoints(trials: TrialTable, *, strict: bool = False, seed: int | None = 0,
                      exact: bool = True) -> pd.DataFrame:
    r"""Friedman's test of the score on every interval of alpha where no ranking changes.

    A participant's ranking of conditions i and j changes where their scores cross,

    .. math:: t_i + \alpha c_i = t_j + \alpha c_j \iff \alpha^* = \frac{t_j - t_i}{c_i - c_j}
              \quad (c_i \ne c_j,\ \alpha^* \ge 0).

    Between consecutive break points every block's ranks, hence chi-square, p, the exact p
    and W, are constant. ``exact_pvalue`` is null when it would need a Monte Carlo run for
    each of more than 50 intervals (large studies: use the chi-square p there).
    Returns one row per open interval and one per break point (where the
    two scores are tied): ``alpha_from, alpha_to, statistic, pvalue, exact_pvalue,
    kendall_w``; the last interval ends at ``inf``. Break points closer than the tie
    resolution (:func:`stats.resolve_ties`) are merged.

    Examples
    --------
    >>> import assistme_study as am
    >>> t = am.load_trials("data/paper_trials_long.csv")
    >>> am.alpha_breakpoints(t)[["alpha_from", "alpha_to", "statistic"]].to_numpy().tolist()[:3]
    [[0.0, 11.0, 8.0], [11.0, 11.0, 7.6], [11.0, 17.0, 6.5]]
    """
    import numpy as np
    import pandas as pd

    from ..stats import block_matrix, exact_friedman_pvalue, friedman_arrays, resolve_ties
    from ..stats.ranks import _rank_rows

    trials = _check_trials(trials, "alpha_breakpoints")
    seed = check_seed(seed)
    complete, _ = _complete(trials, strict)
    data = complete.data
    T = block_matrix(data, dv="time_s")[0]
    C = block_matrix(data, dv="collisions")[0]
    b, k = T.shape
    i, j = np.triu_indices(k, 1)
    dc = C[:, i] - C[:, j]
    dt = T[:, j] - T[:, i]
    ok = dc != 0
    places = _decimal_places(T)
    if places is not None:   # exact: integer differences in units of the data's resolution
        unit = 10.0 ** places
        dt = np.rint(T[:, j] * unit) - np.rint(T[:, i] * unit)
        dc = dc * unit
    with np.errstate(all="ignore"):
        cand = np.where(ok, dt / np.where(ok, dc, 1.0), -1.0)
    pts = np.sort(cand[ok & np.isfinite(cand) & (cand >= 0)].ravel())
    if pts.size:
        # + 0.0 turns a negative zero (a tie in time with c_i > c_j: -0 / dc) into 0, so
        # no table, sentence or JSON field ever shows "-0"
        pts = np.unique(resolve_ties(pts)) + 0.0
    # representative alphas: each break point and a point inside each open interval
    rows_ab, alphas = [], []
    if pts.size == 0 or pts[0] > 0:
        first_to = float(pts[0]) if pts.size else math.inf
        rows_ab.append((0.0, first_to))
        alphas.append(first_to / 2 if pts.size else 1.0)
    for n_, a_ in enumerate(pts.tolist()):
        rows_ab.append((a_, a_))
        alphas.append(a_)
        nxt = pts[n_ + 1] if n_ + 1 < pts.size else math.inf
        rows_ab.append((a_, float(nxt)))
        alphas.append(a_ / 2 + nxt / 2 if math.isfinite(nxt)
                      else min(max(2 * a_, a_ + 1.0), sys.float_info.max))
    m = len(alphas)
    # exact p per interval only where it is cheap: the exact enumeration is feasible, or
    # there are few intervals (each Monte Carlo p costs n_resamples draws)
    from ..stats.friedman_test import _exact_plan

    do_exact = exact and (_exact_plan(b, k, 1_000_000)[0] or m <= 50)
    rows = []
    cache: dict[bytes, float | None] = {}
    step = max(1, 2_000_000 // max(1, b * k))
    for c0 in range(0, m, step):                    # chunks: (m, b, k) can be large
        vals = np.stack([T + a_ * C for a_ in alphas[c0:c0 + step]])
        if not np.isfinite(vals).all():
            raise DataError("alpha break points: a score t + alpha*c overflows the float "
                            "range")
        out = friedman_arrays(vals)
        for q in range(vals.shape[0]):
            lo, hi = rows_ab[c0 + q]
            ep = None
            if do_exact:   # the exact p depends only on the multiset of ranked blocks
                key = np.sort(_rank_rows(vals[q]), axis=0).tobytes()
                if key not in cache:
                    cache[key] = exact_friedman_pvalue(vals[q], seed=seed)[0]
                ep = cache[key]
            rows.append({"alpha_from": lo, "alpha_to": hi,
                         "statistic": float(out["statistic"][q]),
                         "pvalue": float(out["pvalue"][q]), "exact_pvalue": ep,
                         "kendall_w": float(out["kendall_w"][q])})
    return pd.DataFrame(rows, columns=["alpha_from", "alpha_to", "statistic", "pvalue",
                                       "exact_pvalue", "kendall_w"])
