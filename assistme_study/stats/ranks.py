"""Ranking within blocks and the tie rule every rank test of the package inherits.

At the bottom of :mod:`assistme_study.stats`: :func:`resolve_ties` decides which values of a
block are tied, and :func:`_rank_rows` ranks them (doubled average ranks, exact integers).
The single-study tests and the batched kernels (:mod:`.batch`) rank through these two, so a
change of the tie rule carries over to every one of them.
"""

from __future__ import annotations

import numpy as np

#: Relative tolerance at which two values of a block count as tied (see :func:`resolve_ties`).
TIE_RTOL = 1e-9


def resolve_ties(values, *, rtol: float = TIE_RTOL, atol: float = 0.0) -> np.ndarray:
    r"""Values with near-ties snapped together, block by block (along the last axis).

    Scores with a fractional alpha (``100.1 + 0.1 * 1 = 100.19999999999999`` beside
    ``100.2``) and values computed in floating point elsewhere carry rounding noise (log
    durations do not: the reader subtracts the timestamps' decimal text exactly). Ranked as
    they are, such values break what is a tie in the data and change chi-square, W, the exact p and
    the Conover p. Every rank test of this package (and the batched kernels
    :func:`friedman_arrays`, :func:`conover_arrays`) therefore ranks ``resolve_ties(values)``.

    Two neighbouring values of a block (in sorted order) are tied when

    .. math:: |x_{(i+1)} - x_{(i)}| \le \max(\mathrm{rtol}\cdot\max(|x_{(i)}|, |x_{(i+1)}|),
              \mathrm{atol})

    and a run of such neighbours forms one tie group; each member is replaced by the group's
    smallest value. The default ``rtol = 1e-9`` (:data:`TIE_RTOL`) is far above the float
    noise of sums and differences of a few terms (a few 1e-16 relative) and far below any
    resolution a measurement has (1e-9 s per 1000 s). Values are compared after dividing by
    the block's largest magnitude, so values near the float range do not overflow.

    Parameters
    ----------
    values : array_like, shape (..., k)
    rtol, atol : float
        Relative and absolute tolerance.

    Returns
    -------
    ndarray of float, the same shape.

    Examples
    --------
    >>> resolve_ties([125.0, 124.99999999999999, 130.0]).tolist()
    [124.99999999999999, 124.99999999999999, 130.0]
    """
    x = np.asarray(values, dtype=float)
    if x.ndim == 0 or x.shape[-1] < 2 or x.size == 0:
        return x.copy()
    order = np.argsort(x, axis=-1, kind="stable")
    srt = np.take_along_axis(x, order, axis=-1)
    with np.errstate(invalid="ignore"):
        scale = np.max(np.abs(np.where(np.isfinite(srt), srt, 0.0)), axis=-1, keepdims=True)
    scale = np.where(scale > 0, np.ldexp(1.0, np.frexp(scale)[1] - 1), 1.0)  # power of two
    u = srt / scale                                   # in [-2, 2]: no overflow below
    with np.errstate(invalid="ignore"):
        gap = np.diff(u, axis=-1)
        mag = np.maximum(np.abs(u[..., 1:]), np.abs(u[..., :-1]))
        tied = gap <= np.maximum(rtol * mag, atol / scale)
    tied &= np.isfinite(gap)
    k = x.shape[-1]
    idx = np.broadcast_to(np.arange(k), x.shape)
    start = np.concatenate([np.ones(x.shape[:-1] + (1,), bool), ~tied], axis=-1)
    first = np.maximum.accumulate(np.where(start, idx, 0), axis=-1)
    rep = np.take_along_axis(srt, first, axis=-1)
    out = np.empty_like(x)
    np.put_along_axis(out, order, rep, axis=-1)
    return out


def _rank_rows(values: np.ndarray) -> np.ndarray:
    """Average ranks of :func:`resolve_ties` ``(values)`` within each block, times two
    (exact integers even with ties). Batched callers rank through this function so that they
    inherit the tie resolution."""
    from scipy.stats import rankdata

    return np.rint(2.0 * rankdata(resolve_ties(values), axis=-1)).astype(np.int64)
