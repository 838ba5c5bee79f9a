"""The decisions of a batch of studies (Monte Carlo chunks and enumerated compositions alike):
which tests reject, and which studies are degenerate (every block ranks the conditions alike)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def _columns(tests: Sequence[str], pairs: Sequence[tuple[int, int, str]]) -> list[tuple]:
    cols = []
    for t in tests:
        if t == "conover":
            cols += [("conover", label) for _, _, label in pairs]
        else:
            cols.append((t, ""))
    return cols


def _reject(p: np.ndarray, level: float) -> np.ndarray:
    # p <= level; the tolerance absorbs the rounding of exact p-values that equal the level
    return p <= level * (1 + 1e-9)


def _metric_values(blocks: np.ndarray, metric: str, alpha: float) -> np.ndarray:
    if metric == "time":
        return blocks[..., 0]
    if metric == "collisions":
        return blocks[..., 1]
    return blocks[..., 0] + alpha * blocks[..., 1]


def _perfect_pvalue(r2: np.ndarray) -> np.ndarray:
    """Exact permutation p of studies ``r2`` (S, n, k) in which every block has the same
    ranks (Kendall's W = 1): ``A^(1-n)``, ``A`` the distinct arrangements of that rank
    vector (``k!/prod m!`` over its ties; ``6^(1-n)`` for three untied conditions).

    Such a study is the most extreme one its blocks allow: the sum of ``n`` vectors of one
    norm is longest exactly when they are all the same arrangement, which happens with
    probability ``A * A^-n`` under H0."""
    from scipy.special import gammaln

    first = np.sort(r2[:, 0, :], axis=-1)
    n, k = r2.shape[1], r2.shape[2]
    new_run = np.ones(first.shape, dtype=bool)
    new_run[:, 1:] = first[:, 1:] != first[:, :-1]
    # multiplicities of each value: run lengths of the sorted row
    run_id = np.cumsum(new_run, axis=1) - 1
    mult = np.zeros(first.shape)
    np.add.at(mult, (np.repeat(np.arange(first.shape[0]), k), run_id.ravel()), 1.0)
    log_a = gammaln(k + 1.0) - gammaln(mult + 1.0).sum(axis=1)
    return np.exp((1.0 - n) * log_a)


def _decide(spec: dict, v: np.ndarray, r2: np.ndarray):
    """Per study of ``v`` (S, n, k) with doubled ranks ``r2``: ``(reject, degenerate,
    excluded, exact_method)`` — boolean (S, columns) arrays ``reject`` and ``degenerate``
    (every block ranks the conditions alike: zero rank variance, for the Iman-Davenport and
    Conover columns) and a boolean per column ``excluded``: whether the planning power leaves
    the degenerate studies out (Conover: its t is infinite from the zero variance, p = 0 not
    from evidence). Iman-Davenport's F is infinite there too, but W = 1 is the largest
    statistic the ranks allow: such a study is decided by its exact permutation p
    (:func:`_perfect_pvalue`), the top of the ordering F approximates, not by F's p = 0."""
    from ..stats import batch

    tests, level = spec["tests"], spec["level"]
    pair_i = np.array([i for i, _, _ in spec["pairs"]], dtype=np.int64)
    S = v.shape[0]
    rej, deg, excl = [], [], []
    method = ""
    f = batch.friedman_batch(v, r2=r2, exact="exact" in tests, seed=spec["seed"])
    perfect = f["perfect"].reshape(S)
    none = np.zeros(S, dtype=bool)
    for t in tests:
        if t == "chi2":
            rej.append(_reject(f["pvalue"], level))
            deg.append(none)
            excl.append(False)
        elif t == "exact":
            rej.append(_reject(f["exact_pvalue"], level))
            deg.append(none)
            excl.append(False)
            method = f["exact_method"]
        elif t == "iman-davenport":
            p = np.array(f["f_pvalue"], dtype=float).reshape(S)
            if perfect.any():
                p[perfect] = _perfect_pvalue(r2[perfect])
            rej.append(_reject(p, level))
            deg.append(perfect)
            excl.append(False)
        else:
            cv = batch.conover_batch(v, r2=r2, p_adjust=spec["p_adjust"])
            hit = _reject(cv["p_adj"], level)[:, pair_i]
            rej += [hit[:, j] for j in range(hit.shape[1])]
            deg += [perfect] * hit.shape[1]
            excl += [True] * hit.shape[1]
    return np.stack(rej, axis=1), np.stack(deg, axis=1), np.array(excl), method
