"""One Monte Carlo chunk of studies (its seeded draws and counts) and the rounds that add
chunks until every interval is decided."""

from __future__ import annotations

import numpy as np

from .common import TARGETS, wilson_interval
from .decide import _decide, _metric_values


def _draw(spec: dict, data, n: int, chunk: int, m: int, k: int):
    """The chunk's studies: ``("idx", idx (m, n))`` indices into the source's blocks, or
    ``("values", blocks (m, n, k, 2))`` for an effect; plus the H0 arrangement or None.

    The stream ``SeedSequence(seed, spawn_key=(n, chunk, null))`` draws, in this order: for
    ``source_uncertainty="none"`` ``integers(0, B, (m, n))``; for ``"bayesian-bootstrap"``
    ``dirichlet(ones(B), m)`` then ``random((m, n))``, a participant being the first whose
    cumulative weight exceeds the uniform; for an effect ``standard_normal((m, n, k))`` (times,
    through the Cholesky factor of the covariance) then ``poisson(rates, (m, n, k))``; and
    under H0 ``argsort(random((m, n, k)))``, the arrangement of each block.
    """
    null = bool(spec["null"])
    rng = np.random.default_rng(np.random.SeedSequence(spec["seed"],
                                                       spawn_key=(n, chunk, int(null))))
    if spec["kind"] == "effect":
        e = data
        cov = e["sd"] ** 2 * ((1 - e["correlation"]) * np.eye(k) + e["correlation"])
        chol = np.linalg.cholesky(cov)
        z = rng.standard_normal((m, n, k))
        t = np.asarray(e["means"]) + z @ chol.T
        c = rng.poisson(np.asarray(e["collisions"]), size=(m, n, k)).astype(float)
        out = ("values", np.stack([t, c], axis=-1))
    else:
        B = data.shape[0]
        if spec["source_uncertainty"] == "bayesian-bootstrap":
            w = rng.dirichlet(np.ones(B), size=m)
            u = rng.random((m, n))
            cw = np.cumsum(w, axis=1)
            cw[:, -1] = np.inf                      # rounding: the last participant closes it
            idx = np.empty((m, n), dtype=np.int64)
            for s in range(m):                       # m searches of n sorted lookups
                idx[s] = np.searchsorted(cw[s], u[s], side="right")
        else:
            idx = rng.integers(0, B, size=(m, n))
        out = ("idx", idx)
    order = np.argsort(rng.random((m, n, k)), axis=-1) if null else None
    return out, order


def run_chunk(spec: dict, data, n: int, chunk: int, m: int) -> dict:
    """Counts of ``m`` studies of ``n`` participants (chunk ``chunk``).

    Returns ``{"counts": [[[rejections, rejections_not_degenerate, degenerate] per column]
    per metric], "exact_method": str}`` for the metrics ``spec["metrics"]``; ``data`` is the
    source's blocks (B, k, 2) or an effect's parameters. See :func:`_draw` for the streams.
    """
    from ..stats import batch

    if spec["kind"] == "effect":
        k = len(data["conditions"])
    else:
        k = data.shape[1]
    (what, drawn), order = _draw(spec, data, n, chunk, m, k)
    counts, methods = [], []
    for metric in spec["metrics"]:
        if what == "idx":
            pool = _metric_values(data, metric, spec["alpha"])
            # ranking is equivariant under permutations: rank each source block once
            v, r2 = pool[drawn], batch.ranks(pool)[drawn]              # (m, n, k)
        else:
            v = _metric_values(drawn, metric, spec["alpha"])
            r2 = batch.ranks(v)
        if order is not None:
            v = np.take_along_axis(v, order, axis=-1)
            r2 = np.take_along_axis(r2, order, axis=-1)
        rej, deg, excl, method = _decide(spec, v, r2)
        if method:
            methods.append(method)
        plan = rej & ~(deg & excl)
        counts.append([[int(rej[:, j].sum()), int(plan[:, j].sum()),
                        int(deg[:, j].sum())] for j in range(rej.shape[1])])
    method = next((m_ for m_ in methods if m_ != "exact"), "exact" if methods else "")
    return {"counts": counts, "exact_method": method}


def _round_targets(studies: int, max_studies: int, adaptive: bool) -> list[int]:
    if not adaptive:
        return [studies]
    out, t = [], studies
    while True:
        out.append(min(t, max_studies))
        if t >= max_studies:
            return out
        t *= 2


def _chunks_between(n: int, first_chunk: int, done: int, target: int, chunk_size: int):
    out, c = [], first_chunk
    while done < target:
        m = min(chunk_size, target - done)
        out.append((n, c, m))
        c, done = c + 1, done + m
    return out


def _decided(counts: np.ndarray, studies: int, targets=TARGETS) -> bool:
    """Every column's interval (rejections that are not degenerate) on one side of every
    target."""
    lo, hi = wilson_interval(counts[..., 1], studies)
    return all(bool(np.all((lo >= t) | (hi < t))) for t in targets)
