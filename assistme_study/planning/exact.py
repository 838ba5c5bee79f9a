"""Exact power: every composition of the study, weighted by its probability (see the
package notes), and the plan of which sizes and metrics are enumerated."""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from .common import MAX_COMPOSITIONS
from .decide import _decide, _metric_values


def _arrangements(pattern) -> np.ndarray:
    """The distinct orderings of a multiset (rows, lexicographic)."""
    vals, cnt = np.unique(np.asarray(pattern), return_counts=True)
    out: list = []

    def rec(prefix, cnt):
        if not cnt.any():
            out.append(prefix)
            return
        for i in np.flatnonzero(cnt):
            cnt[i] -= 1
            rec([*prefix, vals[i]], cnt)
            cnt[i] += 1

    rec([], cnt.copy())
    return np.array(out, dtype=np.int64)


def _n_arrangements(pattern) -> int:
    _, cnt = np.unique(np.asarray(pattern), return_counts=True)
    return math.factorial(int(cnt.sum())) // math.prod(math.factorial(int(c)) for c in cnt)


def _cells(r2: np.ndarray, null: bool):
    """Cells (distinct rank vectors a study can hold) of one metric's source ranks ``r2``
    (B, k): ``(cells (V, k), group of each cell, M (source blocks per group), size of each
    group)``. Under H0 a group is one tie pattern's arrangements (equally likely); otherwise
    each rank vector is its own group."""
    rows, mult = np.unique(r2, axis=0, return_counts=True)
    if not null:
        return rows, np.arange(rows.shape[0]), mult.astype(float), np.ones(rows.shape[0])
    pats, pinv = np.unique(np.sort(r2, axis=1), axis=0, return_inverse=True)
    M = np.bincount(pinv.ravel(), minlength=pats.shape[0]).astype(float)
    cells, group, size = [], [], []
    for g, pat in enumerate(pats):
        arr = _arrangements(pat)
        cells.append(arr)
        group += [g] * arr.shape[0]
        size.append(arr.shape[0])
    return np.concatenate(cells), np.array(group), M, np.array(size, dtype=float)


def _n_compositions(n: int, V: int) -> int:
    return math.comb(n + V - 1, V - 1)


def _compositions(n: int, V: int) -> np.ndarray:
    """Every composition of ``n`` into ``V`` non-negative counts, (C(n+V-1, V-1), V)."""
    parts = np.zeros((1, 0), dtype=np.int64)
    left = np.array([n], dtype=np.int64)
    for _ in range(V - 1):
        cnt = left + 1
        rep = np.repeat(np.arange(parts.shape[0]), cnt)
        start = np.cumsum(cnt) - cnt
        x = np.arange(rep.size) - start[rep]
        parts = np.column_stack([parts[rep], x])
        left = left[rep] - x
    return np.column_stack([parts, left])


def _log_probabilities(d: np.ndarray, group: np.ndarray, M: np.ndarray, size: np.ndarray,
                       uncertainty: str) -> np.ndarray:
    """log P(composition) for the rows of ``d`` (see :mod:`assistme_study.planning`)."""
    from scipy.special import gammaln

    n = int(d[0].sum())
    B = float(M.sum())
    base = gammaln(n + 1.0) - gammaln(d + 1.0).sum(axis=1)
    if uncertainty == "none":
        logp = np.log(M[group] / (B * size[group]))
        return base + d @ logp
    e = np.zeros((d.shape[0], M.size))
    np.add.at(e.T, group, d.T)                      # group totals
    return (base + gammaln(B) - gammaln(n + B)
            + (gammaln(e + M) - gammaln(M) - e * np.log(size)).sum(axis=1))


def _exact_counts(spec: dict, blocks: np.ndarray, n: int, metric: str) -> dict:
    """Exact ``[power, power_excluding_degenerate, degenerate_rate]`` per column of one metric
    at size ``n``, by enumerating compositions."""
    from ..stats import batch

    v = _metric_values(blocks, metric, spec["alpha"])
    r2 = batch.ranks(v)
    cells, group, M, size = _cells(r2, bool(spec["null"]))
    V = cells.shape[0]
    d_all = _compositions(n, V)
    logp = _log_probabilities(d_all, group, M, size, spec["source_uncertainty"])
    prob = np.exp(logp)
    total = float(prob.sum())
    if not abs(total - 1.0) < 1e-9:  # pragma: no cover - a wrong probability formula
        raise RuntimeError(f"composition probabilities sum to {total!r}")
    acc = None
    methods = []
    step = max(1, 2_000_000 // max(1, n * cells.shape[1]))
    for lo in range(0, d_all.shape[0], step):
        d = d_all[lo:lo + step]
        idx = np.repeat(np.tile(np.arange(V), d.shape[0]), d.ravel()).reshape(d.shape[0], n)
        x = cells[idx]                                               # (S, n, k) ranks
        rej, deg, excl, method = _decide(spec, x.astype(float), x)
        if method:
            methods.append(method)
        w = prob[lo:lo + step, None]
        part = np.stack([(w * rej).sum(axis=0), (w * (rej & ~(deg & excl))).sum(axis=0),
                         (w * deg).sum(axis=0)], axis=1)
        acc = part if acc is None else acc + part
    method = next((m_ for m_ in methods if m_ != "exact"), "exact" if methods else "")
    return {"probs": np.minimum(acc, 1.0), "compositions": int(d_all.shape[0]),
            "exact_method": method}


def _plan_exact(spec: dict, blocks, n: int, metric: str) -> int | None:
    """Compositions of the exact enumeration of (n, metric), or None when there is no finite
    source."""
    from ..stats import batch

    if blocks is None:
        return None
    r2 = batch.ranks(_metric_values(blocks, metric, spec["alpha"]))
    if spec["null"]:
        V = sum(_n_arrangements(p) for p in np.unique(np.sort(r2, axis=1), axis=0))
    else:
        V = np.unique(r2, axis=0).shape[0]
    return _n_compositions(n, V)


def _plan(spec, src, sizes, mets, studies: int, method: str) -> dict:
    """``(n, metric) -> (method, compositions)``: which sizes and metrics are enumerated."""
    plan: dict[tuple[int, str], tuple[str, int | None]] = {}
    for n in sizes:
        for metric in mets:
            comps = _plan_exact(spec, src.blocks, n, metric)
            if comps is None or method == "monte-carlo":
                plan[(n, metric)] = ("monte-carlo", comps)
            elif method == "exact":
                if comps > MAX_COMPOSITIONS:
                    raise ParameterError(
                        f"method: exact at n = {n} ({metric}) has {comps:,} compositions, "
                        f"above the cap of {MAX_COMPOSITIONS:,} (use auto or monte-carlo)")
                plan[(n, metric)] = ("exact", comps)
            else:
                plan[(n, metric)] = ("exact" if comps <= studies else "monte-carlo", comps)
    return plan
