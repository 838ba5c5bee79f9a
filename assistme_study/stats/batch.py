"""Friedman and Durbin-Conover for a whole batch of studies at once.

Every function here takes a ``(studies, participants, conditions)`` array (any leading shape
``(..., b, k)`` works) and returns, per study, exactly what the single-study functions of
:mod:`assistme_study.stats` return for that study's ``(b, k)`` block matrix:

* :func:`friedman_batch` — the tie-corrected chi-square and its p-value, Kendall's W, the
  Iman-Davenport F and its p-value (as :func:`~assistme_study.stats.friedman_arrays`) and the
  exact permutation p-value (as :func:`~assistme_study.stats.exact_friedman_pvalue`);
* :func:`conover_batch` — Conover's pairwise t statistics, their two-sided p-values and the
  adjusted p-values of every ``p_adjust`` method (as
  :func:`~assistme_study.stats.durbin_conover`).

The blocks are ranked once, with the ranking of :mod:`assistme_study.stats` itself
(``stats.ranks._rank_rows``: doubled average ranks, so a change of its tie rule carries over
here).

The exact test at scale
-----------------------
Under H0 every block's ranks are exchangeable, so the null distribution of Friedman's statistic
depends only on ``(b, k)`` and the multiset of the blocks' rank patterns (which blocks have
which ties), not on the data. :func:`exact_pvalues` groups the studies of a batch by that
pattern, builds each pattern's null distribution once and looks every study's p-value up in
it. Blocks whose observations are all tied contribute nothing and drop out. Distributions are
kept in a process-wide cache, so a sweep builds each one once.

A distribution is built over the orbits of the (centred, doubled) rank-sum vector under
relabelling of the conditions (:class:`_StateSpace`): the law is invariant under that
relabelling, so one sorted representative per orbit carries the orbit's mass, about ``k!``
times fewer states than the dense grid of rank sums, and adding one block is one sparse
matrix-vector product (a matrix per block type, built once; after ``j`` blocks only the
states whose partial sums ``j`` blocks can reach take part). Patterns share their partial
products: a pattern's distribution is one block away from that of the pattern with one block
less, which is kept while memory allows (:data:`_VECTOR_BYTES`). For 10 participants x 4
conditions with integer collisions (n = 8, 12, 16; 2000 studies each, 1522 tie patterns) this
took 2.5 s in-process on a loaded 2-core machine, against 88 s with the dense grid it
replaces (see ``make bench``).

Where the state space for ``n`` blocks would exceed ``max_cells`` transition entries
(states x ``k!``; e.g. k = 4 beyond 33 blocks, k = 5 beyond 6) the pattern's null
distribution is approximated by ``n_resamples`` seeded Monte Carlo permutations, and
p = (1 + #{T* >= T}) / (1 + n_resamples), the estimator that
:func:`~assistme_study.stats.exact_friedman_pvalue` falls back to. The method used is
returned with the p-values.
"""

from __future__ import annotations

import collections
import itertools
import math
import threading

import numpy as np

from ._common import _unique_apply
from .adjust import _check_p_adjust, adjust_batch
from .ranks import _rank_rows

__all__ = ["ranks", "friedman_batch", "conover_batch", "adjust_batch", "exact_pvalues",
           "null_distribution", "MAX_CELLS", "N_RESAMPLES"]

#: Largest transition matrix (states x k! entries) of an exact null distribution: about
#: 12 bytes an entry, so at most 60 MB per block type (k = 4: up to 7 tied and untied types).
MAX_CELLS = 5_000_000
#: Monte Carlo permutations per tie pattern where the exact grid is too large.
N_RESAMPLES = 20_000


def ranks(values: np.ndarray) -> np.ndarray:
    """Doubled average ranks within each block (exact integers), as :mod:`.ranks` ranks."""
    return _rank_rows(np.asarray(values, dtype=float))


# --------------------------------------------------------------------------------------------
# Friedman
# --------------------------------------------------------------------------------------------
def friedman_batch(values: np.ndarray, *, exact: bool = True, r2: np.ndarray | None = None,
                   max_cells: int = MAX_CELLS, n_resamples: int = N_RESAMPLES,
                   seed: int = 0) -> dict[str, np.ndarray]:
    r"""Friedman's test for every study of a ``(..., b, k)`` batch.

    Returns a dict of arrays of shape ``...``: ``statistic`` (tie-corrected chi-square on
    k - 1 df), ``pvalue``, ``kendall_w``, ``f_statistic`` and ``f_pvalue`` (Iman-Davenport
    F on (k - 1, (b - 1)(k - 1)) df), ``all_tied``, ``perfect`` and, with ``exact=True``,
    ``exact_pvalue`` plus ``exact_method`` (a str: the method of the least exact pattern).
    The degenerate cases follow :func:`~assistme_study.stats.friedman_arrays`: all tied
    gives statistic 0 and p 1; Kendall's W = 1 gives F = inf and F's p = 0.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.array([[[1., 2, 3], [1, 3, 2], [2, 1, 3], [1, 2, 3]]])
    >>> out = friedman_batch(x)
    >>> float(out["statistic"][0]), round(float(out["exact_pvalue"][0]), 4)
    (4.5, 0.125)
    """
    from scipy import stats

    values = np.asarray(values, dtype=float)
    b, k = values.shape[-2:]
    if r2 is None:
        r2 = ranks(values)
    R2 = r2.sum(axis=-2)
    sq = (r2**2).sum(axis=(-2, -1))
    num = ((R2 - b * (k + 1)) ** 2).sum(axis=-1).astype(float)
    den = sq - b * k * (k + 1) ** 2
    all_tied = den == 0
    chi2 = np.where(all_tied, 0.0, (k - 1) * num / np.where(all_tied, 1, den))
    p = np.where(all_tied, 1.0, _unique_apply(lambda x: stats.chi2.sf(x, k - 1), chi2))
    w = chi2 / (b * (k - 1))
    perfect = (b * sq - (R2**2).sum(axis=-1) == 0) & ~all_tied
    denom_f = b * (k - 1) - chi2
    f = np.where(perfect, np.inf, (b - 1) * chi2 / np.where(perfect, 1.0, denom_f))
    f_p = np.where(perfect, 0.0, _unique_apply(
        lambda x: stats.f.sf(x, k - 1, (b - 1) * (k - 1)), np.where(perfect, 0.0, f)))
    if b < 2:
        f = np.full_like(chi2, np.nan)
        f_p = np.full_like(chi2, np.nan)
    out = {"statistic": chi2, "pvalue": p, "kendall_w": w, "f_statistic": f,
           "f_pvalue": f_p, "all_tied": all_tied, "perfect": perfect}
    if exact:
        out["exact_pvalue"], out["exact_method"] = exact_pvalues(
            values, r2=r2, max_cells=max_cells, n_resamples=n_resamples, seed=seed)
    return out


# --------------------------------------------------------------------------------------------
# the exact test: one null distribution per (k, tie pattern)
# --------------------------------------------------------------------------------------------
def exact_pvalues(values: np.ndarray, *, r2: np.ndarray | None = None,
                  max_cells: int = MAX_CELLS, n_resamples: int = N_RESAMPLES,
                  seed: int = 0) -> tuple[np.ndarray, str]:
    """Permutation p-values of Friedman's statistic for every study of a batch.

    Returns ``(pvalues, method)``; ``pvalues`` has shape ``values.shape[:-2]`` and ``method``
    is ``"exact"`` when every pattern's distribution was built exactly, else
    ``"monte carlo (n_resamples=N, seed=S) for P of Q tie patterns"``.
    """
    values = np.asarray(values, dtype=float)
    b, k = values.shape[-2:]
    lead = values.shape[:-2]
    if r2 is None:
        r2 = ranks(values)
    r2 = r2.reshape(-1, b, k)
    S = r2.shape[0]
    if S == 0:
        return np.zeros(lead), "exact"
    T = ((r2.sum(axis=1) - b * (k + 1)) ** 2).sum(axis=-1)   # chi2 increases with T
    types, tinv, reps = _block_types(r2.reshape(-1, k))
    cent = np.sort(reps, axis=-1) - (k + 1)                   # sorted centred doubled ranks
    tcode = _type_codes(cent, k)
    live = np.flatnonzero(np.any(cent != 0, axis=-1))         # all-tied blocks drop out
    counts = np.bincount(np.repeat(np.arange(S), b) * len(types) + tinv,
                         minlength=S * len(types)).reshape(S, len(types))[:, live]
    if live.size == 0:
        return np.ones(lead), "exact"
    if live.size * math.log(b + 1) < math.log(2**62):
        pkey = counts @ ((b + 1) ** np.arange(live.size, dtype=np.int64))
        _, first, inv = np.unique(pkey, return_index=True, return_inverse=True)
        pats = counts[first]
    else:
        pats, inv = np.unique(counts, axis=0, return_inverse=True)
    inv = inv.ravel()
    order = np.argsort(inv, kind="stable")
    bounds = np.searchsorted(inv[order], np.arange(len(pats) + 1))
    keys = [tuple(sorted((int(tcode[t]), int(cnt)) for t, cnt in zip(live, row, strict=True)
                         if cnt)) for row in pats]
    opts = (max_cells, n_resamples, seed)
    with _LOCK:   # the caches are shared by the threads of a process (Dask's threaded workers)
        got = {key: _DISTS[(k, key, *opts)] for key in keys if (k, key, *opts) in _DISTS}
        missing = [i for i, key in enumerate(keys) if key not in got]
        if missing:
            got.update(_build_many(k, [cent[t] for t in live], pats[missing],
                                   [keys[i] for i in missing], b, *opts))
    p = np.empty(S)
    n_mc = 0
    for i, key in enumerate(keys):
        dist = got[key]
        n_mc += dist.method != "exact"
        sel = order[bounds[i]:bounds[i + 1]]
        p[sel] = dist.pvalue(T[sel])
    method = "exact" if n_mc == 0 else (
        f"monte carlo (n_resamples={n_resamples}, seed={seed}) for {n_mc} of {len(pats)} "
        f"tie patterns")
    return p.reshape(lead), method


def _type_codes(cent: np.ndarray, k: int) -> list[int]:
    """Codes of block types (rows of sorted centred doubled ranks, entries in [1-k, k-1]):
    the digits ``cent + k - 1`` in base ``2k - 1``, as exact Python integers (from k = 14 the
    codes pass 2**63: in int64 they would wrap to negative or colliding numbers)."""
    base = 2 * k - 1
    if base**k < 2**62:
        return [int(c) for c in (cent + (k - 1)) @ (base ** np.arange(k, dtype=np.int64))]
    weights = [base**j for j in range(k)]
    return [sum(int(d) * w for d, w in zip(row, weights, strict=True))
            for row in (cent + (k - 1)).tolist()]


def _block_types(flat: np.ndarray):
    """Distinct rank multisets of the blocks ``flat`` (m, k): (keys, inverse, representatives).

    The multiset is keyed by its power sums (sum r^p, p = 2..k, Newton's identities) where
    they fit in 64 bits, else by the sorted ranks."""
    m, k = flat.shape
    span = [k * (2 * k) ** q + 1 for q in range(2, k + 1)]
    if (2 * k + 1) ** k >= 2**62:   # no 64-bit key: the sorted rows themselves (k >= 13)
        _, first, inv = np.unique(np.sort(flat, axis=-1), axis=0, return_index=True,
                                  return_inverse=True)
        return first, inv.ravel(), flat[first]
    if k <= 2 or math.prod(span) >= 2**62:
        key = np.sort(flat, axis=-1) @ ((2 * k + 1) ** np.arange(k, dtype=np.int64))
    else:
        key = np.zeros(m, dtype=np.int64)
        mult, pw = 1, flat.copy()
        for q in range(2, k + 1):
            pw = pw * flat
            key += pw.sum(axis=-1) * mult
            mult *= span[q - 2]
    types, first, inv = np.unique(key, return_index=True, return_inverse=True)
    return types, inv.ravel(), flat[first]


class NullDistribution:
    """Null distribution of ``T = sum_j (R2_j - b(k+1))^2`` for one tie pattern.

    ``values`` (sorted distinct T) and ``tail`` (P(T >= values[i]), or the Monte Carlo
    estimate (1 + #{T* >= t}) / (1 + n)).
    """

    __slots__ = ("values", "tail", "method", "_mc", "_n")

    def __init__(self, values, tail, method, mc=None, n=0):
        self.values, self.tail, self.method, self._mc, self._n = values, tail, method, mc, n

    def pvalue(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t)
        if self._mc is not None:   # sorted resampled T*: count of T* >= t
            ge = self._n - np.searchsorted(self._mc, t, side="left")
            return (1.0 + ge) / (1.0 + self._n)
        idx = np.searchsorted(self.values, t, side="left")
        out = np.zeros(t.shape)
        ok = idx < self.values.size
        out[ok] = self.tail[idx[ok]]
        return np.minimum(out, 1.0)


def _decode(code: int, k: int) -> np.ndarray:
    base = 2 * k - 1
    digits = [(code // base**j) % base for j in range(k)]
    return np.array(digits, dtype=np.int64) - (k - 1)


#: Guards the process-wide caches below (and the state spaces' kept vectors).
_LOCK = threading.RLock()
#: Process-wide cache of null distributions: (k, pattern, max_cells, n_resamples, seed) ->
#: NullDistribution. Bounded: cleared when it exceeds _MAX_CACHED entries.
_DISTS: dict = {}
_MAX_CACHED = 20_000


def _store(key, dist) -> None:
    if len(_DISTS) >= _MAX_CACHED:
        _DISTS.clear()
    _DISTS[key] = dist


def null_distribution(k: int, pattern: tuple[tuple[int, int], ...], *,
                      max_cells: int = MAX_CELLS, n_resamples: int = N_RESAMPLES,
                      seed: int = 0) -> NullDistribution:
    """Null distribution for ``k`` conditions and the blocks ``pattern``: sorted pairs
    ``(code, count)``, code = the sorted centred doubled ranks of a block type in base 2k-1
    (all-tied blocks left out); cached."""
    key = (k, tuple(pattern), max_cells, n_resamples, seed)
    with _LOCK:
        if key in _DISTS:
            return _DISTS[key]
        vecs = [_decode(c, k) for c, _ in pattern]
        counts = np.array([[cnt for _, cnt in pattern]], dtype=np.int64)
        b = int(counts.sum())
        return _build_many(k, vecs, counts, [tuple(pattern)], b, max_cells, n_resamples,
                           seed)[tuple(pattern)]


# ---- the exact null distribution on sorted rank-sum states ---------------------------------
def _sorted_states(k: int, N: int) -> np.ndarray:
    """Sorted (descending) integer vectors ``s`` of length ``k`` with sum 0 whose top-``j``
    partial sums are at most ``N`` times the untied block's (``k-1, k-3, ..., 1-k``), in
    increasing order of their encoding (see :class:`_StateSpace`)."""
    v = 2 * np.arange(k, 0, -1, dtype=np.int64) - (k + 1)
    bound = N * np.cumsum(v)
    L = int(bound[0])
    rows = np.arange(0, L + 1, dtype=np.int64)[:, None]        # the largest entry is >= 0
    for j in range(1, k - 1):
        P = rows.sum(axis=1)
        rest = k - j                                             # entries still to come
        lo = np.maximum(-(P // rest), -L)                        # ceil(-P / rest)
        hi = np.minimum.reduce([rows[:, -1], bound[j] - P, (rest - 1) * L - P])
        cnt = np.maximum(hi - lo + 1, 0)
        rep = np.repeat(np.arange(rows.shape[0]), cnt)
        start = np.cumsum(cnt) - cnt
        x = lo[rep] + (np.arange(rep.size) - start[rep])
        rows = np.column_stack([rows[rep], x])
    last = -rows.sum(axis=1)
    ok = (last <= rows[:, -1]) & (last >= -L)
    states = np.column_stack([rows[ok], last[ok]]) if k > 1 else rows
    return states


class _StateSpace:
    """Null distributions of Friedman's rank sums for up to ``N`` blocks of ``k`` conditions,
    one sorted representative per orbit.

    Every block's arrangements are equally likely and closed under relabelling the
    conditions, so the law of the (centred, doubled) rank-sum vector is invariant under
    permutations of its coordinates; one sorted representative per orbit carries the orbit's
    mass, and a block whose sorted ranks are ``v`` moves the orbit of ``s`` to the orbit of
    ``sort(s + a)`` for each distinct arrangement ``a`` of ``v`` (probability
    1/#arrangements each) — from the representative alone, because the arrangements of ``v``
    are equally likely from every member of the orbit. This holds about ``k!`` times fewer
    states than the dense grid of rank sums, and one block is one sparse matrix-vector
    product.

    The states are the sorted vectors with sum 0 whose top-``i`` partial sums are at most
    ``N`` times those of the untied block (every tied block is majorised by it). A state's
    *level* is the least ``j`` with partial sums within ``j`` times the untied block's: ``j``
    blocks reach only levels <= ``j``, and one block raises the level by at most one. States
    are ordered by level, so after ``j`` blocks the distribution is a vector over the first
    ``bounds[j]`` states and the next block takes the first ``bounds[j+1]`` rows of the
    transition matrix (a view on its arrays).
    """

    __slots__ = ("k", "N", "states", "keys", "pos", "L", "base", "t_vals", "t_inv",
                 "bounds", "_depth", "_mats", "_corners", "_kept", "_bytes")

    def __init__(self, k: int, N: int):
        self.k, self.N = k, N
        self.L = int(N * (k - 1))
        self.base = 2 * self.L + 1
        states = _sorted_states(k, N)
        untied = np.cumsum(2 * np.arange(k, 0, -1, dtype=np.int64) - (k + 1))[:-1]
        part = np.cumsum(states, axis=1)[:, :-1]
        level = (-(-part // untied)).max(axis=1) if k > 1 else np.zeros(len(states), int)
        keys = self._encode(states)
        order = np.lexsort((keys, level))
        self.states, level, keys = states[order], level[order], keys[order]
        self.bounds = np.searchsorted(level, np.arange(N + 1), side="right")
        self._depth = {int(b): j for j, b in enumerate(self.bounds)}
        by_key = np.argsort(keys, kind="stable")
        self.keys, self.pos = keys[by_key], by_key          # lookup: key -> position
        self.t_vals, t_inv = np.unique((self.states**2).sum(axis=1), return_inverse=True)
        self.t_inv = t_inv.ravel()
        self._mats: dict = {}
        self._corners: dict = {}
        self._kept: collections.OrderedDict = collections.OrderedDict()
        self._bytes = 0

    @property
    def size(self) -> int:
        return int(self.states.shape[0])

    def _encode(self, s: np.ndarray) -> np.ndarray:
        w = self.base ** np.arange(self.k - 1, -1, -1, dtype=np.int64)
        return (s + self.L) @ w

    def origin(self) -> np.ndarray:
        return np.ones(1)                         # level 0: the zero vector alone

    def matrix(self, v):
        """Sparse ``(S + 1, S)`` transition of one block whose ranks are ``v`` (row S: the
        sink, reached only from level ``N``); built once per block type."""
        from scipy import sparse

        key = tuple(sorted((int(x) for x in v), reverse=True))
        mat = self._mats.get(key)
        if mat is None:
            arr = np.unique(np.array(list(itertools.permutations(key)), dtype=np.int64),
                            axis=0)
            S, a = self.size, arr.shape[0]
            rows = np.empty((S, a), dtype=np.int64)
            step = max(1, 1_000_000 // (a * self.k))
            for lo in range(0, S, step):
                new = -np.sort(-(self.states[lo:lo + step, None, :] + arr[None]), axis=-1)
                code = self._encode(new.reshape(-1, self.k))
                at = np.minimum(np.searchsorted(self.keys, code), S - 1)
                rows[lo:lo + step] = np.where(self.keys[at] == code, self.pos[at],
                                              S).reshape(-1, a)
            cols = np.repeat(np.arange(S, dtype=np.int64), a)
            mat = sparse.csr_matrix((np.full(rows.size, 1.0 / a), (rows.ravel(), cols)),
                                    shape=(S + 1, S))
            mat.sum_duplicates()
            self._mats[key] = mat
        return mat

    def step(self, P: np.ndarray, v) -> np.ndarray:
        """The distribution after one more block of ranks ``v`` (``P`` over the states of
        level <= j, the result over those of level <= j + 1)."""
        j = self._depth[P.size]
        if j >= self.N:  # pragma: no cover - the caller keeps to N blocks
            raise RuntimeError("exact Friedman distribution: more blocks than the states hold")
        key = (tuple(sorted((int(x) for x in v), reverse=True)), j)
        rows = self._corners.get(key)
        if rows is None:
            # the first bounds[j + 1] rows of the matrix, sharing its arrays (no copy)
            from scipy import sparse

            full = self.matrix(v)
            r = int(self.bounds[j + 1])
            rows = sparse.csr_matrix((full.data, full.indices, full.indptr[:r + 1]),
                                     shape=(r, self.size), copy=False)
            self._corners[key] = rows
        x = np.zeros(self.size)
        x[:P.size] = P                      # states of higher level: no mass yet
        return rows @ x

    def vector(self, pattern: tuple) -> np.ndarray:
        """The distribution over the states after the blocks ``pattern`` (sorted pairs
        ``(sorted ranks, count)``): one block added to a pattern with one block less, taken
        from the kept vectors where one is there (the blocks' order does not matter: the sum
        of independent blocks commutes), else built the same way; every vector made is kept
        (least recently used first out, within :data:`_VECTOR_BYTES`)."""
        kept = self._kept
        got = kept.get(pattern)
        if got is not None:
            kept.move_to_end(pattern)
            return got
        if not pattern:
            return self.origin()
        subs = [(tuple((v, c - (v == t)) for v, c in pattern if c - (v == t)), t)
                for t, _ in pattern]
        base, t = next(((q, t) for q, t in subs if q in kept), subs[-1])
        out = self.step(self.vector(base), t)
        kept[pattern] = out
        self._bytes += out.nbytes
        while self._bytes > _VECTOR_BYTES and len(kept) > 1:
            _, old = kept.popitem(last=False)
            self._bytes -= old.nbytes
        return out

    def distribution(self, P: np.ndarray) -> NullDistribution:
        mass = np.bincount(self.t_inv[:P.size], weights=P, minlength=self.t_vals.size)
        keep = mass > 0
        vals, mass = self.t_vals[keep], mass[keep]
        tail = np.cumsum(mass[::-1])[::-1]
        return NullDistribution(vals, tail, "exact")


#: Bytes of partial distributions a state space keeps for the patterns that follow.
_VECTOR_BYTES = 64 * 1024**2
#: State spaces by (k, N), at most _MAX_SPACES kept (they hold the transition matrices).
_SPACES: dict = {}
_MAX_SPACES = 2
#: Largest N per (k, max_cells) whose state space fits max_cells.
_N_FIT: dict = {}


def _space_cells_upper(k: int, N: int) -> int:
    """A quick upper bound of a state space's transition entries: the dense grid's cells."""
    return (2 * N * (k - 1) + 1) ** max(k - 1, 1)


def _fits(k: int, N: int, max_cells: int) -> bool:
    if N < 1 or k < 2 or math.factorial(k) > max_cells:
        return False
    if _space_cells_upper(k, N) <= max_cells:
        return True
    if _space_cells_upper(k, N) > 4 * max_cells:  # about twice the sorted states' count
        return False
    return _sorted_states(k, N).shape[0] * math.factorial(k) <= max_cells


def _largest_n(k: int, b: int, max_cells: int) -> int:
    """Largest N <= b whose state space fits ``max_cells`` (0: none)."""
    if _fits(k, b, max_cells):
        return b
    key = (k, max_cells)
    if key not in _N_FIT:
        N = 0
        while _fits(k, N + 1, max_cells):
            N += 1
        _N_FIT[key] = N
    return min(_N_FIT[key], b)


def _space(k: int, N: int) -> _StateSpace:
    sp = _SPACES.get((k, N))
    if sp is None:
        if len(_SPACES) >= _MAX_SPACES:
            _SPACES.pop(next(iter(_SPACES)))
        sp = _SPACES[(k, N)] = _StateSpace(k, N)
    return sp


def _build_many(k, vecs, counts, keys, b, max_cells, n_resamples, seed) -> dict:
    """Build the null distributions of several patterns (rows of ``counts`` over the block
    types ``vecs``), cache them and return them by key. Exact ones share their partial
    products: a pattern's rank-sum distribution is one block (one sparse product) away from
    that of a pattern with one block less, which the state space keeps
    (:meth:`_StateSpace.vector`); patterns are visited from the fewest blocks up."""
    counts = np.asarray(counts, dtype=np.int64)
    built: dict = {}
    N = _largest_n(k, b, max_cells)
    live = counts.sum(axis=1)
    feasible = []
    for i, row in enumerate(counts):
        if k == 1 or live[i] > N or not row.any():
            blocks = [vecs[t] for t, c in enumerate(row) for _ in range(int(c))]
            dist = (_mc_distribution(k, blocks, n_resamples, seed, keys[i]) if row.any()
                    else NullDistribution(np.zeros(1, dtype=np.int64), np.ones(1), "exact"))
            built[keys[i]] = dist
            _store((k, keys[i], max_cells, n_resamples, seed), dist)
        else:
            feasible.append(i)
    if not feasible:
        return built
    sp = _space(k, N)
    codes = [tuple(sorted((int(x) for x in v), reverse=True)) for v in vecs]
    # patterns with fewer blocks first: their distributions are the larger ones' steps
    for idx in np.argsort(counts[feasible].sum(axis=1), kind="stable"):
        row = counts[feasible[idx]]
        key = tuple(sorted((codes[t], int(c)) for t, c in enumerate(row) if c))
        dist = built[keys[feasible[idx]]] = sp.distribution(sp.vector(key))
        _store((k, keys[feasible[idx]], max_cells, n_resamples, seed), dist)
    return built


def _mc_distribution(k, blocks, n_resamples, seed, pattern) -> NullDistribution:
    """Seeded Monte Carlo null distribution (one stream per pattern and seed)."""
    c = np.stack(blocks)                                        # (m, k)
    key = [int(x) for pair in pattern for x in pair]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(k, len(key), *key)))
    out = np.empty(n_resamples, dtype=np.int64)
    chunk = max(1, 2_000_000 // c.size)
    done = 0
    while done < n_resamples:
        m = min(chunk, n_resamples - done)
        order = np.argsort(rng.random((m, *c.shape)), axis=-1)
        sums = np.take_along_axis(np.broadcast_to(c, (m, *c.shape)), order, axis=-1).sum(1)
        out[done:done + m] = (sums**2).sum(axis=-1)
        done += m
    out.sort()
    return NullDistribution(None, None, "monte carlo", mc=out, n=n_resamples)


# --------------------------------------------------------------------------------------------
# Durbin-Conover
# --------------------------------------------------------------------------------------------
def conover_batch(values: np.ndarray, *, p_adjust: str | None = "none",
                  r2: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Conover's all-pairs t tests for every study of a ``(..., b, k)`` batch.

    Returns ``statistic``, ``pvalue`` and ``p_adj`` of shape ``(..., k(k-1)/2)`` (pairs in
    ``itertools.combinations`` order), ``df`` and ``degenerate`` — the numbers of
    :func:`~assistme_study.stats.durbin_conover` for each study.
    """
    from scipy import stats

    method = _check_p_adjust(p_adjust)
    values = np.asarray(values, dtype=float)
    b, k = values.shape[-2:]
    if r2 is None:
        r2 = ranks(values)
    R2 = r2.sum(axis=-2).astype(float)
    den4 = (b * (r2**2).sum(axis=(-2, -1)) - (R2**2).sum(axis=-1)).astype(float)
    df = (b - 1) * (k - 1)
    i, j = np.triu_indices(k, 1)
    diff = np.abs(R2[..., i] - R2[..., j]) / 2.0
    degenerate = den4 == 0
    scale = np.sqrt(2.0 * (den4 / 4.0) / max(df, 1))
    safe = np.where(degenerate, 1.0, scale)[..., None]
    t = np.where(degenerate[..., None], np.where(diff > 0, np.inf, 0.0), diff / safe)
    fin = np.where(np.isinf(t), 0.0, t)
    p = np.where(np.isinf(t), 0.0, _unique_apply(lambda x: 2.0 * stats.t.sf(x, max(df, 1)),
                                                 fin))
    return {"statistic": t, "pvalue": p, "p_adj": adjust_batch(p, method, statistic=t, k=k),
            "df": df, "degenerate": degenerate}


def _n_pairs(k: int) -> int:
    return math.comb(k, 2)
