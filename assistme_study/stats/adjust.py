"""Multiple-comparison adjustment of p-values, for one family or a batch of families."""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ._common import _unique_apply

#: Accepted ``p_adjust`` methods. ``single-step`` uses the studentized range distribution
#: with infinite df on sqrt(2)*t (PMCMRplus' default, scikit-posthocs' ``single-step``).
P_ADJUST = ("none", "holm", "bonferroni", "fdr_bh", "single-step")


def adjust_pvalues(p: np.ndarray, method: str, *, statistic=None, k: int | None = None):
    """Adjust two-sided Conover p-values (``none, holm, bonferroni, fdr_bh, single-step``).

    All of ``p`` is one family (a scalar is a family of one; the result has ``p``'s shape).
    The closed forms of :func:`adjust_batch` (Holm's step-down
    maximum, Benjamini-Hochberg's step-up minimum, both capped at 1) give the same floats as
    ``statsmodels``' ``multipletests`` (tested bit for bit) without its ``gc.collect()`` on
    every Holm call (~85 ms each).
    """
    p = np.asarray(p, dtype=float)
    stat = None if statistic is None else np.asarray(statistic, dtype=float).reshape(-1)
    return adjust_batch(p.reshape(-1), method, statistic=stat, k=k).reshape(p.shape)


def _check_p_adjust(p_adjust: str | None) -> str:
    method = "none" if p_adjust is None else str(p_adjust).lower().replace("_", "-")
    method = {"fdr-bh": "fdr_bh", "singlestep": "single-step", "bh": "fdr_bh"}.get(method,
                                                                                   method)
    if method not in P_ADJUST:
        raise ParameterError(f"p_adjust must be one of {', '.join(P_ADJUST)}, got {p_adjust!r}")
    return method


def adjust_batch(p: np.ndarray, method: str, *, statistic=None, k: int | None = None):
    """Adjust the last axis of ``p`` (one family of comparisons per row), as
    :func:`adjust_pvalues` does for one family."""
    from scipy import stats

    method = _check_p_adjust(method)
    p = np.asarray(p, dtype=float)
    m = p.shape[-1]
    if method == "none":
        return p.copy()
    if method == "bonferroni":
        return np.minimum(p * m, 1.0)
    if method == "single-step":
        q = np.sqrt(2.0) * np.asarray(statistic, dtype=float)
        inf = np.isinf(q)
        return np.where(inf, 0.0, _unique_apply(
            lambda x: stats.studentized_range.sf(x, k, np.inf), np.where(inf, 0.0, q)))
    order = np.argsort(p, axis=-1, kind="stable")
    ps = np.take_along_axis(p, order, axis=-1)
    if method == "holm":
        adj = np.maximum.accumulate(ps * np.arange(m, 0, -1), axis=-1)
    else:  # fdr_bh
        # p / (i / m), the order of operations of statsmodels' fdrcorrection: bit-identical,
        # so that a p_adj landing on the level is decided as statsmodels decides it
        adj = np.minimum.accumulate((ps / (np.arange(1, m + 1) / m))[..., ::-1],
                                    axis=-1)[..., ::-1]
    adj = np.minimum(adj, 1.0)
    out = np.empty_like(adj)
    np.put_along_axis(out, order, adj, axis=-1)
    return out
