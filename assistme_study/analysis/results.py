"""What an analysis returns: one :class:`MetricAnalysis` per metric inside a
:class:`StudyAnalysis`, and :func:`jsonable` for their JSON form."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ..stats import (
    EffectsResult,
    FriedmanResult,
    NormalityResult,
    ParametricResult,
    PosthocResult,
)

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from .order import OrderEffects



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
