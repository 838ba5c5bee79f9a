"""The study pipeline: trial table -> scores -> per-metric statistics.

``analyse(trials, alpha=5)`` reproduces the reference study's analysis: descriptives and
normality checks per condition, Friedman's test (with Kendall's W, the Iman-Davenport F and an
exact permutation p-value) and Durbin-Conover pairwise comparisons, for the penalised score and
again for time and collisions separately.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from .errors import DataError, IncompleteBlocksWarning, ParameterError
from .scoring import DEFAULT_ALPHA, METRICS, check_alpha, score_table
from .stats import (
    FriedmanResult,
    NormalityResult,
    PosthocResult,
    _check_p_adjust,
    describe,
    durbin_conover,
    friedman,
    normality,
)

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from .ingest import TrialTable

__all__ = ["analyse", "alpha_sensitivity", "MetricAnalysis", "StudyAnalysis", "jsonable"]


@dataclass(frozen=True)
class MetricAnalysis:
    """Everything computed for one metric (``score``, ``time`` or ``collisions``)."""

    metric: str
    descriptives: pd.DataFrame
    normality: NormalityResult
    friedman: FriedmanResult
    posthoc: PosthocResult | None
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        """The Friedman row of this metric."""
        f = self.friedman.to_frame()
        f.insert(0, "metric", self.metric)
        return f.drop(columns="dv")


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
                             "exact_pvalue": f.exact_pvalue, "exact_method": f.exact_method},
                "posthoc": ([] if m.posthoc is None
                            else m.posthoc.table.to_dict(orient="records")),
                "notes": list(m.notes),
            }
        return jsonable({
            "alpha": self.alpha, "conditions": list(self.conditions),
            "participants": list(self.participants),
            "dropped_participants": list(self.dropped_participants),
            "p_adjust": self.p_adjust, "notes": list(self.notes), "metrics": metrics,
        })

    def _repr_html_(self) -> str:  # pragma: no cover - notebook display
        parts = [f"<h4>Study analysis (alpha = {self.alpha:g} s per collision)</h4>",
                 self.to_frame().to_html(index=False)]
        for n in self.notes:
            parts.append(f"<p><i>{n}</i></p>")
        return "".join(parts)


def jsonable(obj: Any) -> Any:
    """Convert to strict-JSON values: numpy scalars to Python, NaN to ``null``, +-inf to
    the strings ``"inf"`` / ``"-inf"`` (strict JSON has no infinity token)."""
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
        return x
    return obj


def _complete(trials: TrialTable, strict: bool) -> tuple[TrialTable, tuple[str, ...]]:
    from .ingest import TrialTable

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
                      aggregate=trials.aggregate, notes=(*trials.notes, msg)), tuple(missing)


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


def analyse(trials: TrialTable, *, alpha: float = DEFAULT_ALPHA,
            metrics: str | Sequence[str] = "all", p_adjust: str | None = "none",
            strict: bool = False, outlier_rule: str = "tukey", exact: bool = True,
            seed: int | None = 0) -> StudyAnalysis:
    """Analyse a within-subject study: descriptives, normality, Friedman, Durbin-Conover.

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
        Make incomplete blocks an error instead of dropping them with a warning.
    outlier_rule : {'tukey', 'quantile'}
    exact : bool, default True
        Compute the permutation p-value of Friedman's test.
    seed : int, optional
        Seed of the Monte Carlo permutation p-value (used only for large designs).

    Returns
    -------
    StudyAnalysis

    Warns
    -----
    IncompleteBlocksWarning
        When participants lacking some condition are dropped (listed in the message and in
        ``dropped_participants``).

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
    from .ingest import _is_frame, load_trials
    if _is_frame(trials):  # a DataFrame: read with the CSV path's rules
        trials = load_trials(trials)
    a = check_alpha(alpha)
    names = _check_metrics(metrics)
    method = _check_p_adjust(p_adjust)
    complete, dropped = _complete(trials, strict)
    if len(complete.participants) < 1:
        where = ", ".join(trials.sources) or "data"
        raise DataError(f"{where}: no complete block: every participant misses some condition "
                        f"({', '.join(trials.conditions)})")
    scores = score_table(complete, a)
    scores = scores.rename(columns={"time_s": "time"})
    notes = list(complete.notes)
    results = {}
    for name in names:
        mnotes = []
        desc = describe(scores, dv=name)
        norm = normality(scores, dv=name, outlier_rule=outlier_rule)
        fr = friedman(scores, dv=name, exact=exact, seed=seed)
        ph = None
        if len(complete.participants) >= 2:
            ph = durbin_conover(scores, dv=name, p_adjust=method)
        else:
            mnotes.append("pairwise comparisons need at least 2 complete blocks")
        mnotes.extend(norm.notes)
        mnotes.extend(fr.notes)
        if ph is not None:
            mnotes.extend(n for n in ph.notes if n not in mnotes)
        if fr.n < 6 and fr.exact_pvalue is not None:
            mnotes.append(f"n = {fr.n} blocks: the chi-square p-value ({fr.pvalue:.4g}) is an "
                          f"approximation; the exact permutation p-value is "
                          f"{fr.exact_pvalue:.4g}")
        results[name] = MetricAnalysis(metric=name, descriptives=desc, normality=norm,
                                       friedman=fr, posthoc=ph, notes=tuple(mnotes))
    return StudyAnalysis(alpha=a, conditions=complete.conditions,
                         participants=complete.participants, dropped_participants=dropped,
                         metrics=results, p_adjust=method, notes=tuple(notes), scores=scores)


def alpha_sensitivity(trials: TrialTable, alphas: Sequence[float] = (0, 5, 10), *,
                      p_adjust: str | None = "none", strict: bool = False,
                      seed: int | None = 0) -> pd.DataFrame:
    """Re-run the score analysis for each alpha; one tidy row per alpha.

    Columns: ``alpha, statistic, df, pvalue, kendall_w, f_statistic, f_pvalue, exact_pvalue``,
    ``mean_<condition>`` for each condition, and ``posthoc_min_p`` (smallest pairwise p).

    Examples
    --------
    >>> import assistme_study as am
    >>> t = am.load_trials("data/paper_trials_long.csv")
    >>> am.alpha_sensitivity(t, [0, 5, 10])[["alpha", "statistic"]].to_numpy().tolist()
    [[0.0, 8.0], [5.0, 8.0], [10.0, 8.0]]
    """
    import pandas as pd

    if isinstance(alphas, int | float):
        alphas = [alphas]
    rows = []
    with warnings.catch_warnings():
        # the same incomplete-block warning would repeat once per alpha; warn once below
        warnings.simplefilter("ignore", IncompleteBlocksWarning)
        for a in alphas:
            res = analyse(trials, alpha=a, metrics=("score",), p_adjust=p_adjust,
                          strict=strict, seed=seed)
            f = res["score"].friedman
            row = {"alpha": res.alpha, "statistic": f.statistic, "df": f.df,
                   "pvalue": f.pvalue, "kendall_w": f.kendall_w,
                   "f_statistic": f.f_statistic, "f_pvalue": f.f_pvalue,
                   "exact_pvalue": f.exact_pvalue}
            for c, m in zip(res["score"].descriptives["condition"],
                            res["score"].descriptives["mean"], strict=True):
                row[f"mean_{c}"] = m
            ph = res["score"].posthoc
            row["posthoc_min_p"] = float(ph.table["p_adj"].min()) if ph is not None else None
            row["posthoc_degenerate"] = bool(ph is not None and any(
                "degenerate" in n for n in ph.notes))
            rows.append(row)
    if rows and res.dropped_participants:
        warnings.warn(f"alpha sensitivity: dropped incomplete blocks "
                      f"{', '.join(res.dropped_participants)}", IncompleteBlocksWarning,
                      stacklevel=2)
    return pd.DataFrame(rows)
