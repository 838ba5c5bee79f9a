"""The penalised task-completion score ``s = t + alpha * c``."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from .ingest import TrialTable

__all__ = ["penalised_score", "score_table", "check_alpha", "DEFAULT_ALPHA", "METRICS"]

#: Seconds added per collision in the reference study (inspired by circuit racing).
DEFAULT_ALPHA = 5.0

#: The metrics the analysis runs on, and the trial-table column each comes from.
METRICS = {"score": None, "time": "time_s", "collisions": "collisions"}


def check_alpha(alpha: float) -> float:
    """Validate the collision penalty: a finite number >= 0 (seconds per collision); text
    and booleans are refused (``"5"``, ``True`` are not numbers of seconds)."""
    import numbers

    if isinstance(alpha, bool | str | bytes) or not isinstance(alpha, numbers.Real):
        raise ParameterError(f"alpha must be a number >= 0, got {alpha!r} "
                             f"({type(alpha).__name__})")
    try:
        value = float(alpha)
    except (TypeError, ValueError):
        raise ParameterError(f"alpha must be a number >= 0, got {alpha!r}") from None
    if not math.isfinite(value) or value < 0:
        raise ParameterError(f"alpha must be a finite number >= 0, got {alpha!r}")
    return value


def penalised_score(time_s, collisions, alpha: float = DEFAULT_ALPHA):
    r"""Penalised completion time.

    .. math:: s = t + \alpha\, c

    Parameters
    ----------
    time_s, collisions : float or array_like
        Completion time in seconds and number of collisions.
    alpha : float, default 5
        Seconds added per collision (>= 0).

    Examples
    --------
    >>> penalised_score(125.0, 1, alpha=5)
    130.0
    """
    a = check_alpha(alpha)
    return time_s + a * collisions


def score_table(trials: TrialTable, alpha: float = DEFAULT_ALPHA) -> pd.DataFrame:
    """The trial table with a ``score`` column added (a copy).

    Examples
    --------
    >>> import assistme_study as am
    >>> t = am.load_trials("data/paper_trials_long.csv")
    >>> am.score_table(t, alpha=5).groupby("condition", observed=True)["score"].mean().tolist()
    [114.5, 151.0, 137.25]
    """
    df = trials.data.copy()
    df["score"] = penalised_score(df["time_s"], df["collisions"], alpha)
    return df
