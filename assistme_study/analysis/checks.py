"""Validation of :func:`~assistme_study.analysis.analyse`'s inputs and options, shared by the
sensitivity and order analyses: one clear error naming the parameter."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import TYPE_CHECKING

from ..errors import DataError, IncompleteBlocksWarning, ParameterError
from ..scoring import METRICS, check_alpha
from ..stats import (
    POSTHOC,
)

if TYPE_CHECKING:  # pragma: no cover

    from ..ingest import TrialTable


def _complete(trials: TrialTable, strict: bool) -> tuple[TrialTable, tuple[str, ...]]:
    from ..ingest import TrialTable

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
    from ..ingest import TrialTable

    if isinstance(trials, TrialTable):
        return trials
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover
        pd = None
    if pd is not None and isinstance(trials, pd.DataFrame):
        from ..ingest import load_trials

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
