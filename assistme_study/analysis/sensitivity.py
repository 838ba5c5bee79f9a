"""Reading a sensitivity table: the alpha ranges over which the verdict holds and the notes
that say so."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd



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
