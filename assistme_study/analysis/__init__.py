"""The study pipeline: trial table -> scores -> per-metric statistics.

``analyse(trials, alpha=5)`` reproduces the reference study's analysis: descriptives and
normality checks per condition, Friedman's test (with Kendall's W, the Iman-Davenport F and an
exact permutation p-value) and Durbin-Conover pairwise comparisons, for the penalised score and
again for time and collisions separately.

Modules, bottom up: :mod:`.results` (what an analysis returns), :mod:`.checks` (its inputs and
options), :mod:`.order` (order effects), :mod:`.sensitivity` (reading a sensitivity table),
:mod:`.study` (:func:`analyse` and its re-runs over alpha).
"""

from __future__ import annotations

from .checks import MAX_SENSITIVITY_ALPHAS
from .order import OrderEffects, order_effects
from .results import MetricAnalysis, StudyAnalysis, jsonable
from .sensitivity import (
           _decimal_places,  # noqa: F401 - the report rounds as the notes do
           alpha_ranges,
           sensitivity_notes,
)
from .study import alpha_breakpoints, alpha_sensitivity, analyse

__all__ = ["analyse", "alpha_sensitivity", "alpha_breakpoints", "alpha_ranges",
           "sensitivity_notes", "order_effects", "OrderEffects",
           "MetricAnalysis", "StudyAnalysis", "jsonable", "MAX_SENSITIVITY_ALPHAS"]
