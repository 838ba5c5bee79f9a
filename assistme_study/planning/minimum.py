"""The smallest n that reaches each target power, and how sure it is (how the sizes tried
bound it), in numbers and in words."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .common import TARGETS, _pct

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


def _planning_columns(test: str, including: bool = False) -> tuple[str, str, str]:
    """The power a row's smallest n is read from, with its interval: Conover's without the
    degenerate studies (``including``: with them, as rejections); every other test's own
    (Iman-Davenport decides its W = 1 studies by their exact p)."""
    if test == "conover" and not including:
        return ("power_excluding_degenerate", "ci_low_excluding_degenerate",
                "ci_high_excluding_degenerate")
    return ("power", "ci_low", "ci_high")


def _planning_power(rows: pd.DataFrame) -> pd.DataFrame:
    """``power, ci_low, ci_high`` of each row as the smallest n reads them (Conover without
    its degenerate studies, every other test as it is)."""
    import pandas as pd

    con = (rows["test"] == "conover").to_numpy()
    out = pd.DataFrame(index=rows.index)
    for name, col in zip(("power", "ci_low", "ci_high"), _planning_columns("conover"),
                         strict=True):
        out[name] = np.where(con, rows[col].astype(float), rows[name].astype(float))
    return out


def _state(row, target: float, cols=("power", "ci_low", "ci_high")) -> str:
    """``above`` / ``below`` / ``undecided``: where the power (columns ``cols``) lies
    relative to ``target``."""
    p, lo, hi = (row[c] for c in cols)
    if row["method"] == "exact":
        return "above" if p >= target - 1e-12 else "below"
    if lo >= target:
        return "above"
    if hi < target:
        return "below"
    return "undecided"


def _bound(recs: list[dict], target: float, cols) -> dict:
    """How the smallest n reaching ``target`` is bounded by the sizes tried (``recs``, sorted
    by n). Sizes not tried between two tried ones are assumed not to reach the target before
    the last tried size below it does not (power grows with n, up to the exact test's small
    steps): the answer lies after the last size surely below the target."""
    states = [_state(r, target, cols) for r in recs]
    i = next((j for j, s_ in enumerate(states) if s_ != "below"), None)
    if i is None:
        return {"n": None, "bound": "not_reached", "n_low": None, "n_high": None,
                "studies": None}
    n = int(recs[i]["n"])
    # the smallest the answer can be: one above the last size surely below (2 is the least
    # design; nothing tried below: unknown)
    low = int(recs[i - 1]["n"]) + 1 if i > 0 else (2 if n == 2 else None)
    if states[i] == "above":
        bound = "exact" if low == n else ("at_most" if low is None else "between")
        # the answer is bracketed by [low, n]: n reaches the target
        return {"n": n, "bound": bound, "n_low": low, "n_high": n, "studies": None}
    j = next((j for j in range(i + 1, len(states)) if states[j] == "above"), None)
    return {"n": n, "bound": "undecided", "n_low": low,
            "n_high": int(recs[j]["n"]) if j is not None else None,
            "studies": int(recs[i]["studies"])}


def _share_text(rates) -> str:
    rates = [float(r) for r in rates if r is not None and not math.isnan(r)]
    lo, hi = min(rates), max(rates)
    return _pct(lo) if _pct(lo) == _pct(hi) else f"{_pct(lo)}–{_pct(hi)}"


def _min_n_frame(frame, sizes) -> pd.DataFrame:
    import pandas as pd

    mins = []
    for (metric, test, pair), g in frame.groupby(["metric", "test", "pair"], sort=False):
        recs = g.sort_values("n").to_dict(orient="records")
        for target in TARGETS:
            b = _bound(recs, target, _planning_columns(test))
            entry = {"metric": metric, "test": test, "pair": pair, "target": target,
                     "n": b["n"], "bound": b["bound"], "n_low": b["n_low"],
                     "n_high": b["n_high"]}
            text = format_min_n(b, sizes, b["studies"])
            entry.update({"n_including_degenerate": None, "bound_including_degenerate": None,
                          "text_including_degenerate": None})
            if test == "conover":
                inc = _bound(recs, target, _planning_columns(test, including=True))
                inc_text = format_min_n(inc, sizes, inc["studies"])
                entry.update({"n_including_degenerate": inc["n"],
                              "bound_including_degenerate": inc["bound"],
                              "text_including_degenerate": inc_text})
                if inc_text != text:
                    share = _share_text(g["degenerate_rate"])
                    text = (f"{text} with the degenerate studies as no rejection; {inc_text} "
                            f"counting them as rejections (degenerate: {share} of studies)")
            entry["text"] = text
            mins.append(entry)
    out = pd.DataFrame(mins, columns=["metric", "test", "pair", "target", "n", "bound",
                                      "n_low", "n_high", "text", "n_including_degenerate",
                                      "bound_including_degenerate",
                                      "text_including_degenerate"])
    for col in ("n", "n_low", "n_high", "n_including_degenerate"):
        out[col] = out[col].astype("Int64")
    return out


_SUP = str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹")


def _studies_text(n: int) -> str:
    """``10⁵`` for a power of ten (from 1000), else ``12,000``."""
    e = round(math.log10(n)) if n > 0 else 0
    if n >= 1000 and 10**e == n:
        return "10" + str(e).translate(_SUP)
    return f"{n:,}"


def _int_or_none(v):
    if v is None or v is getattr(__import__("pandas"), "NA", None):
        return None
    if isinstance(v, float) and math.isnan(v):
        return None
    return int(v)


def format_min_n(entry: dict, sizes: Sequence[int], studies: int | None = None) -> str:
    """The smallest n of one ``min_n`` entry in words.

    ``exact``: ``"12"`` (the size below it was tried and does not reach the target);
    ``at_most``: ``"≤ 4"`` (reached at the smallest size tried); ``between``: ``"between 17
    and 24"`` (24 reaches it, 16 does not, 17-23 were not tried); ``not_reached``: ``"not
    reached within 4–32"``; ``undecided``: ``"between 12 and 16 (undecided at 10⁵
    studies)"``, with ``"at n = 12"`` when the lower end was not tried, or ``"12 or more
    (undecided at 10⁵ studies; not surely reached within 4–32)"`` when no larger size surely
    reaches it.

    Examples
    --------
    >>> format_min_n({"bound": "at_most", "n": 4}, [4, 8])
    '≤ 4'
    >>> format_min_n({"bound": "between", "n": 24, "n_low": 17}, [4, 16, 24])
    'between 17 and 24'
    >>> format_min_n({"bound": "undecided", "n": 12, "n_low": 12, "n_high": 16},
    ...              [4, 11, 12, 16], 100000)
    'between 12 and 16 (undecided at 10⁵ studies)'
    >>> format_min_n({"bound": "undecided", "n": 12, "n_low": 9, "n_high": 16},
    ...              [4, 8, 12, 16], 100000)
    'between 9 and 16 (undecided at 10⁵ studies at n = 12)'
    """
    span = f"within {min(sizes)}–{max(sizes)}" if len(sizes) > 1 else f"at n = {sizes[0]}"
    bound = entry["bound"]
    n = _int_or_none(entry.get("n"))
    if bound == "exact":
        return str(n)
    if bound == "at_most":
        return f"≤ {n}"
    if bound == "between":
        return f"between {_int_or_none(entry.get('n_low'))} and {n}"
    if bound == "not_reached":
        return f"not reached {span}"
    low, high = _int_or_none(entry.get("n_low")), _int_or_none(entry.get("n_high"))
    at = f"undecided at {_studies_text(studies)} studies" if studies else "undecided"
    if low != n:
        at += f" at n = {n}"
    if high is not None:
        return f"between {low} and {high} ({at})" if low is not None else f"≤ {high} ({at})"
    if low is not None:
        return f"{low} or more ({at}; not surely reached {span})"
    return f"not surely reached {span} ({at})"
