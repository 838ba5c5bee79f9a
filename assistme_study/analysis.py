"""The study pipeline: trial table -> scores -> per-metric statistics.

``analyse(trials, alpha=5)`` reproduces the reference study's analysis: descriptives and
normality checks per condition, Friedman's test (with Kendall's W, the Iman-Davenport F and an
exact permutation p-value) and Durbin-Conover pairwise comparisons, for the penalised score and
again for time and collisions separately.
"""

from __future__ import annotations

import math
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from .errors import DataError, IncompleteBlocksWarning, ParameterError
from .scoring import DEFAULT_ALPHA, METRICS, check_alpha, score_table
from .stats import (
    POSTHOC,
    EffectsResult,
    FriedmanResult,
    NormalityResult,
    ParametricResult,
    PosthocResult,
    _check_p_adjust,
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

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from .ingest import TrialTable

__all__ = ["analyse", "alpha_sensitivity", "alpha_breakpoints", "alpha_ranges",
           "sensitivity_notes", "order_effects", "OrderEffects",
           "MetricAnalysis", "StudyAnalysis", "jsonable"]


@dataclass(frozen=True)
class MetricAnalysis:
    """Everything computed for one metric (``score``, ``time`` or ``collisions``)."""

    metric: str
    descriptives: pd.DataFrame
    normality: NormalityResult
    friedman: FriedmanResult
    posthoc: PosthocResult | None
    notes: tuple[str, ...] = ()
    effects: EffectsResult | None = None
    parametric: ParametricResult | None = None
    parametric_checks: pd.DataFrame | None = None

    def to_frame(self) -> pd.DataFrame:
        """The Friedman row of this metric."""
        f = self.friedman.to_frame()
        f.insert(0, "metric", self.metric)
        return f.drop(columns="dv")

    def __repr__(self) -> str:
        f = self.friedman
        exact = "" if f.exact_pvalue is None else f", exact_p={f.exact_pvalue:.4g}"
        pairs = 0 if self.posthoc is None else len(self.posthoc.table)
        return (f"MetricAnalysis(metric={self.metric!r}, n={f.n}, k={f.k}, "
                f"chi2={f.statistic:.4g}, p={f.pvalue:.4g}{exact}, W={f.kendall_w:.4g}, "
                f"pairs={pairs}, notes={len(self.notes)})")

    def _repr_html_(self) -> str:
        """Friedman row, descriptives, pairwise tests and notes (Jupyter)."""
        import html

        def table(frame) -> str:
            return frame.to_html(index=False, float_format=lambda x: f"{x:.4g}",
                                 na_rep="—", border=0)

        parts = [f"<h4>{html.escape(self.metric)}: Friedman's test</h4>",
                 table(self.to_frame().drop(columns="metric")),
                 "<h5>Descriptives</h5>", table(self.descriptives)]
        if self.posthoc is not None:
            parts += [f"<h5>Pairwise Durbin-Conover (p_adjust = "
                      f"{html.escape(str(self.posthoc.p_adjust))})</h5>",
                      table(self.posthoc.table)]
        if self.notes:
            parts.append("<ul>" + "".join(f"<li><i>{html.escape(n)}</i></li>"
                                          for n in self.notes) + "</ul>")
        return "".join(parts)


@dataclass(frozen=True)
class StudyAnalysis:
    """Result of :func:`analyse`. Every table is a tidy DataFrame (see :meth:`tables`)."""

    alpha: float
    conditions: tuple[str, ...]
    participants: tuple[str, ...]
    dropped_participants: tuple[str, ...]
    metrics: Mapping[str, MetricAnalysis]
    p_adjust: str
    notes: tuple[str, ...] = field(default=())
    scores: pd.DataFrame | None = None
    posthoc_method: str = "conover"
    sensitivity: pd.DataFrame | None = None
    order: OrderEffects | None = None

    def __getitem__(self, metric: str) -> MetricAnalysis:
        return self.metrics[metric]

    def to_frame(self) -> pd.DataFrame:
        """One Friedman row per metric."""
        import pandas as pd

        return pd.concat([m.to_frame() for m in self.metrics.values()], ignore_index=True)

    def tables(self) -> dict[str, pd.DataFrame]:
        """All tables by name: ``friedman``, and ``<metric>_descriptives|normality|posthoc``."""
        out = {"friedman": self.to_frame()}
        for name, m in self.metrics.items():
            out[f"{name}_descriptives"] = m.descriptives
            norm = m.normality.table.copy()
            norm["outliers"] = norm["outliers"].map(lambda v: " ".join(f"{x:g}" for x in v))
            out[f"{name}_normality"] = norm
            if m.posthoc is not None:
                out[f"{name}_posthoc"] = m.posthoc.table
            if m.effects is not None:
                out[f"{name}_effects"] = m.effects.table
            if m.parametric_checks is not None:
                out[f"{name}_parametric_checks"] = m.parametric_checks
            if m.parametric is not None:
                out[f"{name}_rm_anova"] = m.parametric.anova
                out[f"{name}_paired_t"] = m.parametric.pairwise.table
        if self.sensitivity is not None:
            out["alpha_sensitivity"] = self.sensitivity
        if self.order is not None and self.order.friedman:
            out["order_position_counts"] = self.order.counts
            out["order_friedman"] = self.order.to_frame()
        return out

    def to_dict(self) -> dict[str, Any]:
        """A JSON-safe dict (see :func:`jsonable` for how inf and NaN are written)."""
        metrics = {}
        for name, m in self.metrics.items():
            f = m.friedman
            metrics[name] = {
                "descriptives": m.descriptives.to_dict(orient="records"),
                "normality": m.normality.table.to_dict(orient="records"),
                "friedman": {"statistic": f.statistic, "df": f.df, "pvalue": f.pvalue,
                             "kendall_w": f.kendall_w, "n": f.n, "k": f.k,
                             "f_statistic": f.f_statistic, "f_df1": f.f_df1,
                             "f_df2": f.f_df2, "f_pvalue": f.f_pvalue,
                             "exact_pvalue": f.exact_pvalue, "exact_method": f.exact_method,
                             "kendall_w_ci_low": f.kendall_w_ci_low,
                             "kendall_w_ci_high": f.kendall_w_ci_high,
                             "kendall_w_ci_level": f.kendall_w_ci_level,
                             "kendall_w_ci_method": f.kendall_w_ci_method},
                "posthoc": ([] if m.posthoc is None
                            else m.posthoc.table.to_dict(orient="records")),
                "posthoc_method": None if m.posthoc is None else m.posthoc.method,
                "effects": ([] if m.effects is None
                            else m.effects.table.to_dict(orient="records")),
                "parametric": (None if m.parametric is None else {
                    "rm_anova": m.parametric.anova.to_dict(orient="records")[0],
                    "paired_t": m.parametric.pairwise.table.to_dict(orient="records"),
                    "notes": list(m.parametric.notes)}),
                "parametric_checks": (None if m.parametric_checks is None else
                                      m.parametric_checks.to_dict(orient="records")),
                "notes": list(m.notes),
            }
        out = {
            "alpha": self.alpha, "conditions": list(self.conditions),
            "participants": list(self.participants),
            "dropped_participants": list(self.dropped_participants),
            "p_adjust": self.p_adjust, "posthoc": self.posthoc_method,
            "notes": list(self.notes), "metrics": metrics,
        }
        if self.sensitivity is not None:
            out["sensitivity"] = self.sensitivity.to_dict(orient="records")
        out["order"] = None if self.order is None else self.order.to_dict()
        return jsonable(out)

    def _repr_html_(self) -> str:  # pragma: no cover - notebook display
        parts = [f"<h4>Study analysis (alpha = {self.alpha:g} s per collision)</h4>",
                 self.to_frame().to_html(index=False)]
        for n in self.notes:
            parts.append(f"<p><i>{n}</i></p>")
        return "".join(parts)


def jsonable(obj: Any) -> Any:
    """Convert to strict-JSON values: numpy scalars to Python, NaN to ``null``, +-inf to
    the strings ``"inf"`` / ``"-inf"`` (strict JSON has no infinity token), -0.0 to 0.0."""
    import numpy as np

    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [jsonable(v) for v in obj.tolist()]
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        x = float(obj)
        if math.isnan(x):
            return None
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x + 0.0   # a negative zero is written as 0.0
    return obj


def _complete(trials: TrialTable, strict: bool) -> tuple[TrialTable, tuple[str, ...]]:
    from .ingest import TrialTable

    unfinished = getattr(trials, "unfinished", ())
    if strict and unfinished:
        more = f" (and {len(unfinished) - 1} more)" if len(unfinished) > 1 else ""
        raise DataError(f"{unfinished[0]}: an unfinished trial{more} (completed = 0: "
                        f"stopped before the goal, so its time is not a completion time) "
                        f"(--strict)")
    data = trials.data
    have = data.groupby("participant", sort=False)["condition"].nunique()
    k = len(trials.conditions)
    missing = [p for p in trials.participants if have.get(p, 0) < k]
    if not missing:
        return trials, ()
    lacks = []
    for p in missing:
        got = set(data.loc[data["participant"] == p, "condition"].astype(str))
        lacks.append(f"{p} (no {', '.join(c for c in trials.conditions if c not in got)})")
    msg = ("incomplete blocks: Friedman's test needs every participant in every condition; "
           f"dropped listwise: {'; '.join(lacks)}")
    if strict:
        where = ", ".join(trials.sources) or "data"
        raise DataError(f"{where}: {msg.replace('dropped listwise', 'missing')} (--strict)")
    warnings.warn(msg, IncompleteBlocksWarning, stacklevel=3)
    keep = data[~data["participant"].isin(missing)].reset_index(drop=True)
    parts = tuple(p for p in trials.participants if p not in missing)
    return TrialTable(data=keep, trials=trials.trials, conditions=trials.conditions,
                      participants=parts, sources=trials.sources, formats=trials.formats,
                      aggregate=trials.aggregate, notes=(*trials.notes, msg),
                      unfinished=unfinished), tuple(missing)


def _check_metrics(metrics) -> tuple[str, ...]:
    if isinstance(metrics, str):
        metrics = tuple(METRICS) if metrics == "all" else (metrics,)
    out = tuple(metrics)
    for m in out:
        if m not in METRICS:
            raise ParameterError(f"metric must be one of {', '.join(METRICS)} or all, got {m!r}")
    if not out:
        raise ParameterError("metric: none given")
    return out


def _check_trials(trials, func: str = "analyse"):
    """A TrialTable (from load_trials), or a DataFrame read into one by load_trials."""
    from .ingest import TrialTable

    if isinstance(trials, TrialTable):
        return trials
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover
        pd = None
    if pd is not None and isinstance(trials, pd.DataFrame):
        from .ingest import load_trials

        return load_trials(trials)  # a DataFrame: read with the CSV path's rules
    raise ParameterError(f"{func}: trials must be a TrialTable (from load_trials) or a long "
                         f"DataFrame, got {type(trials).__name__}")


def _check_posthoc(posthoc) -> str:
    method = str(posthoc).lower() if isinstance(posthoc, str) else posthoc
    if method not in POSTHOC:
        raise ParameterError(f"posthoc must be one of {', '.join(POSTHOC)}, got {posthoc!r}")
    return method


#: Most alphas one sensitivity analysis takes (each is a whole analysis: 3,001 took over a
#: minute); ``0,1,...,100`` fits.
MAX_SENSITIVITY_ALPHAS = 101


def _check_flag(value, name: str) -> None:
    import numpy as np

    if not isinstance(value, bool | np.bool_):
        raise ParameterError(f"{name} must be True or False, got {value!r}")


def _check_alphas(alphas, name: str) -> list[float]:
    """The alphas of a sensitivity analysis (any iterable of finite numbers >= 0, not text),
    at most :data:`MAX_SENSITIVITY_ALPHAS` of them."""
    import itertools

    try:
        if isinstance(alphas, str | bytes | Mapping):
            raise TypeError
        values = list(itertools.islice(iter(alphas), MAX_SENSITIVITY_ALPHAS + 1))
    except TypeError:
        raise ParameterError(f"{name} must be a sequence of alphas (numbers >= 0), got "
                             f"{alphas!r}" + (" (text: give a list, e.g. [0, 5, 10])"
                                              if isinstance(alphas, str) else "")) from None
    if len(values) > MAX_SENSITIVITY_ALPHAS:
        more = f"{len(alphas):,}" if hasattr(alphas, "__len__") else "more"
        raise ParameterError(f"{name}: at most {MAX_SENSITIVITY_ALPHAS} alphas (each is a "
                             f"whole analysis), got {more}")
    return [check_alpha(v) for v in values]


def _check_finite_scores(scores, alpha: float) -> None:
    """A score that overflows the float range is an error naming the values."""
    import numpy as np

    s = scores["score"].to_numpy(dtype=float)
    bad = ~np.isfinite(s)
    if bad.any():
        row = scores.loc[bad].iloc[0]
        raise DataError(f"score overflows the float range: time {float(row['time_s'])!r} + "
                        f"alpha {float(alpha)!r} x collisions {float(row['collisions'])!r} "
                        f"for participant {str(row['participant'])!r}, condition "
                        f"{str(row['condition'])!r}")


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
    complete, dropped = _complete(trials, strict)
    if complete.unfinished:
        from .errors import UnfinishedTrialsWarning

        warnings.warn(next(n for n in complete.notes if "unfinished trial" in n),
                      UnfinishedTrialsWarning, stacklevel=2)
    if len(complete.participants) < 1:
        where = ", ".join(trials.sources) or "data"
        raise DataError(f"{where}: no complete block: every participant misses some condition "
                        f"({', '.join(trials.conditions)})")
    scores = score_table(complete, a)
    _check_finite_scores(scores, a)
    scores = scores.rename(columns={"time_s": "time"})
    notes = list(complete.notes)
    results = {}
    for name in names:
        mnotes = []
        desc = describe(scores, dv=name)
        norm = normality(scores, dv=name, outlier_rule=outlier_rule)
        fr = friedman(scores, dv=name, exact=exact, seed=seed)
        ph = None
        if ph_method != "conover":
            ph = paired_posthoc(scores, dv=name, method=ph_method, p_adjust=method, seed=seed)
        elif len(complete.participants) >= 2:
            ph = durbin_conover(scores, dv=name, p_adjust=method)
        else:
            mnotes.append("pairwise comparisons need at least 2 complete blocks")
        eff = paired_effects(scores, dv=name) if effects else None
        par = checks = None
        if len(complete.participants) >= 3:
            checks = parametric_checks(scores, dv=name)
            if bool((checks["normal"] == True).all()):  # noqa: E712 - may hold strings
                par = parametric_alternative(scores, dv=name, p_adjust=method)
                mnotes.append("Shapiro-Wilk does not reject normality of the rm-ANOVA "
                              "residuals or of any pair's differences (each p >= 0.05): the "
                              "repeated-measures ANOVA and paired t tests are reported as the "
                              "parametric alternative, beside the rank tests")
        mnotes.extend(norm.notes)
        mnotes.extend(fr.notes)
        if ph is not None:
            mnotes.extend(n for n in ph.notes if n not in mnotes)
        if eff is not None:
            mnotes.extend(n for n in eff.notes if n not in mnotes)
        if par is not None:
            mnotes.extend(n for n in par.notes[1:] if n not in mnotes)
        if (fr.n < 6 and fr.exact_pvalue is not None and fr.exact_method.startswith("exact")
                and fr.n > 1 and abs(fr.exact_pvalue - fr.pvalue) > 1e-12):
            mnotes.append(f"n = {fr.n} blocks: the chi-square p-value ({fr.pvalue:.4g}) is an "
                          f"approximation; the exact permutation p-value is "
                          f"{fr.exact_pvalue:.4g}")
        results[name] = MetricAnalysis(metric=name, descriptives=desc, normality=norm,
                                       friedman=fr, posthoc=ph, notes=tuple(mnotes),
                                       effects=eff, parametric=par,
                                       parametric_checks=checks)
    sens = None
    if sensitivity is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", IncompleteBlocksWarning)  # warned above
            if isinstance(sensitivity, str):
                sens = alpha_breakpoints(trials, strict=strict, seed=seed)
            else:
                sens = alpha_sensitivity(trials, list(sensitivity), p_adjust=method,
                                         strict=strict, seed=seed, posthoc=posthoc)
    order_res = (order_effects(complete, scores=scores, metrics=names, alpha=a, seed=seed)
                 if order else None)
    return StudyAnalysis(alpha=a, conditions=complete.conditions,
                         participants=complete.participants, dropped_participants=dropped,
                         metrics=results, p_adjust=method, notes=tuple(notes), scores=scores,
                         posthoc_method=ph_method, sensitivity=sens, order=order_res)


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

    from .stats import (
        _rank_rows,
        block_matrix,
        exact_friedman_pvalue,
        friedman_arrays,
        resolve_ties,
    )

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
    from .stats import _exact_plan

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


def _decimal_places(values, max_places: int = 9) -> int | None:
    """The fewest decimal places at which every value is a whole number of units (times
    typed as 125.1 or logged at 0.1 s: 1), or None when there is no such number up to
    ``max_places`` or the scaled values would not be exact integers (beyond 2**52)."""
    import numpy as np

    x = np.asarray(values, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return 0
    for d in range(max_places + 1):
        y = x * 10.0**d
        if float(np.max(np.abs(y))) >= 2.0**52:
            return None
        if np.all(np.abs(y - np.rint(y)) <= 1e-6 * np.maximum(1.0, np.abs(y)) * 1e-3):
            return d
    return None


def alpha_ranges(sensitivity: pd.DataFrame, *, level: float = 0.05,
                 column: str = "pvalue") -> list[tuple[float, float, bool, bool]]:
    """The alpha ranges over which ``column < level``, from :func:`alpha_breakpoints`.

    Returns merged ``(alpha_from, alpha_to, from_closed, to_closed)`` tuples.
    """
    out: list[list] = []
    for r in sensitivity.to_dict(orient="records"):
        p = r[column]
        if p is None or not p < level:
            continue
        lo, hi = float(r["alpha_from"]), float(r["alpha_to"])
        point = lo == hi
        lo_closed = point or lo == 0.0
        if out and out[-1][1] == lo:
            out[-1][1] = hi
            out[-1][3] = point
        else:
            out.append([lo, hi, lo_closed, point])
    return [tuple(x) for x in out]


def sensitivity_notes(sensitivity: pd.DataFrame, *, level: float = 0.05) -> list[str]:
    """Sentences stating, from the break-point table, the alpha range over which Friedman's
    test of the score is significant at ``level`` (chi-square p and exact p)."""
    def show(x: float) -> str:
        return "inf" if math.isinf(x) else f"{x + 0.0:.6g}"   # + 0.0: never "-0"

    out = []
    for column, label in (("pvalue", "chi-square p"), ("exact_pvalue", "exact p")):
        if column not in sensitivity.columns or sensitivity[column].isna().all():
            continue
        ranges = alpha_ranges(sensitivity, level=level, column=column)
        if not ranges:
            out.append(f"Friedman's test of the score: {label} >= {level:g} for every "
                       f"alpha >= 0.")
            continue
        if len(ranges) == 1 and ranges[0][0] == 0.0 and math.isinf(ranges[0][1]):
            out.append(f"Friedman's test of the score: {label} < {level:g} for every "
                       f"alpha >= 0.")
            continue
        parts = []
        for lo, hi, lc, hc in ranges:
            if lo == hi:
                parts.append(f"alpha = {show(lo)}")
            else:
                parts.append(f"{'[' if lc else '('}{show(lo)}, {show(hi)}"
                             f"{']' if hc and not math.isinf(hi) else ')'}")
        out.append(f"Friedman's test of the score: {label} < {level:g} for alpha in "
                   f"{' and '.join(parts)} only.")
    return out


# --------------------------------------------------------------------------------------------
# presentation order (issue 22 §6)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class OrderEffects:
    """Presentation order of the conditions and its effect (:func:`order_effects`).

    Attributes
    ----------
    source : str
        Where the order came from (``"order column"`` or ``"logs"``: the trials' order in
        each participant's log file).
    sequences : dict
        Participant -> the conditions in the order driven.
    design : str
        ``"complete"`` (every one of the k! orders used equally often), ``"balanced"`` (each
        condition equally often in each position, not every order), ``"confounded"`` (every
        participant drove the same order: condition and position coincide) or ``"partial"``.
    counts : DataFrame
        Condition x position counts (``condition, position_1 .. position_k``).
    friedman : dict
        Metric -> :class:`~assistme_study.stats.FriedmanResult` of the *position* (1st,
        2nd, ... drive) as the within factor, participants as blocks.
    position_means : dict
        Metric -> mean per position.
    notes : tuple of str
    """

    source: str
    sequences: Mapping[str, tuple[str, ...]]
    design: str
    counts: pd.DataFrame
    friedman: Mapping[str, FriedmanResult]
    position_means: Mapping[str, tuple[float, ...]]
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        """One row per metric: Friedman's test of position."""
        import pandas as pd

        rows = []
        for metric, f in self.friedman.items():
            row = {"metric": metric, "statistic": f.statistic, "df": f.df, "pvalue": f.pvalue,
                   "exact_pvalue": f.exact_pvalue, "kendall_w": f.kendall_w, "n": f.n}
            for i, m in enumerate(self.position_means[metric], start=1):
                row[f"mean_position_{i}"] = m
            rows.append(row)
        return pd.DataFrame(rows)

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "design": self.design,
                "sequences": {p: list(s) for p, s in self.sequences.items()},
                "position_counts": self.counts.to_dict(orient="records"),
                "friedman": self.to_frame().to_dict(orient="records"),
                "notes": list(self.notes)}


def _positions_from_column(trials: TrialTable) -> tuple[dict, str | None]:
    """participant -> {condition: position} from the ``order`` column, or a reason why not.

    A value is either the trial's position (a number: 1, 2, 3 or session numbers, ranked
    within the participant) or the participant's whole sequence of conditions
    (``"NA ASC RB"``, separated by spaces, commas, semicolons, '>' or '-')."""
    import re

    t = trials.trials
    if "order" not in t.columns or t["order"].isna().all():
        return {}, None
    canon = {c.casefold(): c for c in trials.conditions}
    pos: dict[str, dict[str, float]] = {}
    for p, c, o in zip(t["participant"], t["condition"].astype(str), t["order"], strict=True):
        if o is None or (isinstance(o, float) and math.isnan(o)) or str(o) in ("", "<NA>"):
            return {}, f"participant {p}, condition {c} has no order value"
        text = str(o).strip()
        try:
            value = float(text)
        except ValueError:
            seq = [canon.get(x.casefold()) for x in re.split(r"[\s,;>\-]+", text) if x]
            if c not in seq or None in seq:
                return {}, (f"participant {p}: order {text!r} is neither a position nor a "
                            f"sequence of the conditions")
            value = float(seq.index(c) + 1)
        if c in pos.setdefault(str(p), {}):
            return {}, (f"participant {p} has several trials of {c}: the order effect needs "
                        f"one trial per participant and condition")
        pos[str(p)][c] = value
    return pos, "order column"


def _positions_from_logs(trials: TrialTable) -> tuple[dict, str | None]:
    """participant -> {condition: position}: the order of the trials in the participant's log
    file (only when each participant's trials are all in one log file)."""
    t = trials.trials
    logs = {src for src, fmt in zip(trials.sources, trials.formats, strict=False)
            if fmt == "log"}
    if not logs or len(logs) != len(trials.sources):
        return {}, None
    pos: dict[str, dict[str, float]] = {}
    files: dict[str, set] = {}
    for p, c, src in zip(t["participant"], t["condition"].astype(str), t["source"],
                         strict=True):
        files.setdefault(str(p), set()).add(str(src).rsplit(":", 1)[0])
        d = pos.setdefault(str(p), {})
        if c in d:
            return {}, (f"participant {p} has several trials of {c}: the order effect needs "
                        f"one trial per participant and condition")
        d[c] = float(len(d) + 1)
    if any(len(f) > 1 for f in files.values()):
        return {}, ("a participant's trials are spread over several log files, whose order "
                    "is not the order of driving")
    return pos, "logs"


def order_effects(trials: TrialTable, *, scores: pd.DataFrame | None = None,
                  metrics: Sequence[str] = METRICS, alpha: float = DEFAULT_ALPHA,
                  participants: Sequence[str] | None = None, seed: int | None = 0,
                  ) -> OrderEffects | None:
    """The presentation order's design and Friedman's test of position, per metric.

    The order comes from the trials' ``order`` column (a position per trial, or each
    participant's sequence of conditions) or, for trial logs, from the order of the trials
    in each participant's log file. Returns None when the data carry no order, and an
    :class:`OrderEffects` whose ``notes`` say why no test ran when the order is unusable
    (several trials per cell, a participant's positions not a permutation).

    The *design* is computed from the sequences: ``complete`` counterbalancing (every one
    of the k! orders used equally often), ``balanced`` (each condition equally often at
    each position), ``confounded`` (one order for everyone: a learning or fatigue effect
    and a condition effect cannot be told apart) or ``partial``. Friedman's test of
    position treats the k positions as the within factor and the participants as blocks:
    a small p says the drives differ by when they were driven.
    """
    import numpy as np
    import pandas as pd

    trials = _check_trials(trials, "order_effects")
    pos, source = _positions_from_column(trials)
    if source is None and not pos:
        pos, source = _positions_from_logs(trials)
    if source is None:
        return None
    conds = list(trials.conditions)
    k = len(conds)
    keep = list(participants) if participants is not None else list(trials.participants)
    notes: list[str] = []
    if not pos:         # order present but unusable: source holds the reason
        return OrderEffects(source="order column", sequences={}, design="unknown",
                            counts=pd.DataFrame(), friedman={}, position_means={},
                            notes=(f"presentation order not used: {source}",))
    seqs: dict[str, tuple[str, ...]] = {}
    for p in keep:
        d = pos.get(str(p), {})
        if set(d) != set(conds):
            continue
        vals = list(d.values())
        if len(set(vals)) != k:
            notes.append(f"participant {p}: two conditions share a position; left out of "
                         f"the order analysis")
            continue
        seqs[str(p)] = tuple(sorted(d, key=d.get))
    if not seqs:
        return OrderEffects(source=source, sequences={}, design="unknown",
                            counts=pd.DataFrame(), friedman={}, position_means={},
                            notes=(*notes, "no participant has a usable order of all "
                                           "conditions"))
    n = len(seqs)
    counts = np.zeros((k, k), dtype=int)
    for s in seqs.values():
        for i, c in enumerate(s):
            counts[conds.index(c), i] += 1
    used = pd.Series([" ".join(s) for s in seqs.values()]).value_counts()
    if len(used) == 1:
        design = "confounded"
    elif len(used) == math.factorial(k) and used.min() == used.max():
        design = "complete"
    elif (counts == counts[0, 0]).all():
        design = "balanced"
    else:
        design = "partial"
    table = pd.DataFrame(counts, columns=[f"position_{i + 1}" for i in range(k)])
    table.insert(0, "condition", conds)
    if scores is None:
        from .scoring import score_table

        scores = score_table(trials, alpha).rename(columns={"time_s": "time"})
    tests, means = {}, {}
    rows = []
    for p, s in seqs.items():
        for i, c in enumerate(s):
            rows.append((p, c, i + 1))
    posframe = pd.DataFrame(rows, columns=["participant", "condition", "position"])
    sc = scores.assign(participant=scores["participant"].astype(str),
                       condition=scores["condition"].astype(str))
    merged = posframe.merge(sc, on=["participant", "condition"], how="left")
    merged["position"] = pd.Categorical(merged["position"], categories=list(range(1, k + 1)),
                                        ordered=True)
    for metric in metrics:
        if metric not in merged.columns or n < 1:
            continue
        sub = merged[["participant", "position", metric]]
        tests[metric] = friedman(sub, dv=metric, within="position", seed=seed)
        means[metric] = tuple(float(v) for v in sub.groupby("position", observed=False)[metric]
                              .mean().to_numpy())
    return OrderEffects(source=source, sequences=seqs, design=design, counts=table,
                        friedman=tests, position_means=means, notes=tuple(notes))
