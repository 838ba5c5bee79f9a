"""The result of a power sweep: :class:`PowerResult`, its rows and smallest n, JSON-ready."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .common import DEFAULT_MAX_STUDIES

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


@dataclass(frozen=True)
class PowerResult:
    """Result of :func:`power`.

    ``rows``: one row per ``n, metric, test, pair`` with ``method`` (``exact`` or
    ``monte-carlo``), ``studies, rejections`` (Monte Carlo; null when exact), ``power`` and its
    Wilson 95% interval ``ci_low, ci_high`` (equal to ``power`` when exact), ``degenerate``
    (studies with an infinite statistic from zero rank variance; Iman-Davenport and Conover
    only), ``degenerate_rate``, ``power_excluding_degenerate`` with its interval
    ``ci_low_excluding_degenerate, ci_high_excluding_degenerate``; ``pair`` is ``"A-B"`` for
    Conover rows, empty otherwise. With ``pool_uncertainty="calibration"`` the rows are the
    means over the pool's parameter draws (``ci_low, ci_high``: the means of the draws'
    intervals; ``studies, rejections, degenerate``: summed over the draws) with
    ``power_draws_sd, power_draws_min, power_draws_max`` (their spread); ``pool_draws``
    lists each draw's parameters and ``draw_rows`` each draw's power. ``min_n``: ``metric,
    test, pair, target, n, bound, n_low, n_high, text`` (``n_low``–``n_high`` bracket the
    smallest n: ``n_high`` is the first size tried that surely reaches the target, for every
    bound but ``not_reached`` and an ``undecided`` one no larger size decides; see
    :func:`format_min_n`; Conover's from
    ``power_excluding_degenerate``, with ``n, bound, text_including_degenerate``) and
    ``n_including_degenerate, bound_including_degenerate, text_including_degenerate``. Under
    ``null=True`` ``power`` is the rejection rate under H0 (the size).
    """

    rows: pd.DataFrame
    min_n: pd.DataFrame
    level: float
    alpha: float
    tests: tuple[str, ...]
    metrics: tuple[str, ...]
    participants: tuple[int, ...]
    studies: int
    seed: int
    engine: str
    null: bool
    p_adjust: str
    source: str
    conditions: tuple[str, ...]
    exact_method: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    source_uncertainty: str = "none"
    max_studies: int = DEFAULT_MAX_STUDIES
    effect: dict | None = None
    pool_uncertainty: str = "none"
    pool_draws: tuple[dict, ...] = ()
    draw_rows: pd.DataFrame | None = None

    def to_frame(self) -> pd.DataFrame:
        return self.rows.copy()

    def to_dict(self) -> dict:
        """JSON-ready: ``level, alpha, tests, metrics, rows, min_n, seed, engine,
        source_uncertainty`` and more (null where a value does not apply)."""
        import pandas as pd

        def clean(v):
            if v is None or (isinstance(v, float) and math.isnan(v)) or v is pd.NA:
                return None
            if isinstance(v, np.integer):
                return int(v)
            if isinstance(v, np.floating):
                return float(v)
            return v

        ints = ("n", "studies", "rejections", "degenerate", "n_low", "n_high",
                "n_including_degenerate")
        rows = []
        for r in self.rows.to_dict(orient="records"):
            d = {key: clean(v) for key, v in r.items()}
            for key in ints:
                if d.get(key) is not None:
                    d[key] = int(d[key])
            d["pair"] = d["pair"] or None
            rows.append(d)
        mins = []
        for r in self.min_n.to_dict(orient="records"):
            d = {key: clean(v) for key, v in r.items()}
            for key in ints:
                if d.get(key) is not None:
                    d[key] = int(d[key])
            d["pair"] = d["pair"] or None
            mins.append(d)
        return {"level": self.level, "alpha": self.alpha, "tests": list(self.tests),
                "metrics": list(self.metrics), "rows": rows, "min_n": mins, "seed": self.seed,
                "engine": self.engine, "null": self.null, "p_adjust": self.p_adjust,
                "studies": self.studies, "max_studies": self.max_studies,
                "participants": list(self.participants), "source": self.source,
                "source_uncertainty": self.source_uncertainty,
                "conditions": list(self.conditions), "effect": self.effect,
                "exact_method": {str(k): v for k, v in self.exact_method.items()},
                "pool_uncertainty": self.pool_uncertainty,
                "pool_draws": [dict(d) for d in self.pool_draws],
                "notes": list(self.notes)}

    def _repr_html_(self) -> str:  # pragma: no cover
        return self.rows.to_html(index=False) + self.min_n.to_html(index=False)
