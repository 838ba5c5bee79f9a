"""Monte Carlo power of the next study: how many participants, for which metric and test.

:func:`power` generates many studies of each size ``n`` — by resampling the participants
(whole blocks, with replacement) of a real study (``trials=``), or from the simulated
participant pool (``pool=``) — runs Friedman's test (chi-square, exact, Iman-Davenport F) and
Conover's pairwise tests on each, and reports the rejection rate with a Wilson 95% interval
and the smallest ``n`` that reaches 80% and 90% power. With ``null=True`` the condition labels
are permuted within each block, so H0 holds and the rejection rate is the test's real size.

Engine
------
The studies of each size are cut into chunks of ``chunk_size`` (never a task per study).
Chunk ``c`` of size ``n`` draws from its own random stream, ``SeedSequence(seed,
spawn_key=(n, c, null))``, and returns integer rejection counts that are summed; the results
are therefore bit-identical whether the chunks run in this process, on a local Dask cluster
(``workers=N``) or on an existing one (``scheduler="tcp://HOST:PORT"``), and adding a size to
the sweep leaves the other sizes' numbers unchanged. With ``cache=DIR`` every finished chunk
is stored as a small JSON file keyed by everything it depends on, so an interrupted sweep
resumes where it stopped.

Pool mode
---------
``pool=`` simulates one large pool of ``pool_size`` participants once (seeded) with
``assistme_study.sim.simulate_study`` and then resamples studies from it exactly as for a real
study: with a pool of thousands this approximates fresh draws from the simulated population
and costs one simulation instead of one per study.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .errors import DataError, ParameterError
from .scoring import check_alpha
from .stats import _check_p_adjust

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from .ingest import TrialTable

__all__ = ["power", "PowerResult", "wilson_interval", "TESTS", "METRIC_NAMES",
           "DEFAULT_PARTICIPANTS", "TARGETS"]

DEFAULT_PARTICIPANTS = (4, 6, 8, 12, 16, 24, 32)
TESTS = ("chi2", "exact", "iman-davenport", "conover")
METRIC_NAMES = ("score", "time", "collisions")
TARGETS = (0.8, 0.9)
#: z of a two-sided 95% interval, scipy.stats.norm.ppf(0.975)
Z95 = 1.959963984540054
#: Version of the chunk computation; part of every cache key.
_CACHE_VERSION = 1


# --------------------------------------------------------------------------------------------
# result
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PowerResult:
    """Result of :func:`power`.

    ``rows``: one row per ``n, metric, test, pair`` with ``studies, rejections, power,
    ci_low, ci_high`` (Wilson 95%); ``pair`` is ``"A-B"`` for Conover rows, empty otherwise.
    ``min_n``: ``metric, test, pair, target, n`` (the smallest size tried whose estimated
    power reaches the target; None: not reached within the sizes tried) and ``n_confident``
    (the smallest whose Wilson interval lies at or above the target). Under ``null=True``
    ``power`` is the rejection rate under H0 (the size).
    """

    rows: pd.DataFrame
    min_n: pd.DataFrame
    level: float
    alpha: float
    tests: tuple[str, ...]
    metrics: tuple[str, ...]
    participants: tuple[int, ...]
    studies: int
    seed: int
    engine: str
    null: bool
    p_adjust: str
    source: str
    conditions: tuple[str, ...]
    exact_method: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        return self.rows.copy()

    def to_dict(self) -> dict:
        """JSON-ready: ``level, alpha, tests, metrics, rows, min_n, seed, engine`` and more."""
        rows = [{**r, "n": int(r["n"]), "studies": int(r["studies"]),
                 "rejections": int(r["rejections"]), "pair": r["pair"] or None}
                for r in self.rows.to_dict(orient="records")]
        import pandas as pd

        mins = [{**r, "n": None if pd.isna(r["n"]) else int(r["n"]),
                 "n_confident": None if pd.isna(r["n_confident"]) else int(r["n_confident"]),
                 "pair": r["pair"] or None}
                for r in self.min_n.to_dict(orient="records")]
        return {"level": self.level, "alpha": self.alpha, "tests": list(self.tests),
                "metrics": list(self.metrics), "rows": rows, "min_n": mins, "seed": self.seed,
                "engine": self.engine, "null": self.null, "p_adjust": self.p_adjust,
                "studies": self.studies, "participants": list(self.participants),
                "source": self.source, "conditions": list(self.conditions),
                "exact_method": {str(k): v for k, v in self.exact_method.items()},
                "notes": list(self.notes)}

    def _repr_html_(self) -> str:  # pragma: no cover
        return self.rows.to_html(index=False) + self.min_n.to_html(index=False)


def wilson_interval(successes, trials, z: float = Z95):
    r"""Wilson score interval for a binomial proportion (arrays work).

    .. math:: \frac{\hat p + z^2/2N \pm z\sqrt{\hat p(1-\hat p)/N + z^2/4N^2}}{1 + z^2/N}

    Examples
    --------
    >>> lo, hi = wilson_interval(8, 10)
    >>> round(float(lo), 4), round(float(hi), 4)
    (0.4902, 0.9433)
    """
    x = np.asarray(successes, dtype=float)
    n = np.asarray(trials, dtype=float)
    p = x / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * np.sqrt(np.maximum(p * (1 - p) / n + z * z / (4 * n * n), 0.0)) / denom
    return np.clip(centre - half, 0.0, 1.0), np.clip(centre + half, 0.0, 1.0)


# --------------------------------------------------------------------------------------------
# sources: blocks of (time, collisions) per condition
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Source:
    blocks: np.ndarray          # (B, k, 2): time_s, collisions
    conditions: tuple[str, ...]
    label: str

    @property
    def fingerprint(self) -> str:
        h = hashlib.sha256(np.ascontiguousarray(self.blocks, dtype="<f8").tobytes())
        h.update(json.dumps(self.conditions).encode())
        return h.hexdigest()[:20]


def _blocks_from_frame(frame, where: str) -> tuple[np.ndarray, tuple[str, ...]]:
    from .stats import block_matrix

    t, subj_t, conds, _ = block_matrix(frame, dv="time_s")
    c, subj_c, _, _ = block_matrix(frame, dv="collisions")
    keep = [s for s in subj_t if s in set(subj_c)]
    t = t[[subj_t.index(s) for s in keep]]
    c = c[[subj_c.index(s) for s in keep]]
    if len(keep) < 2:
        raise DataError(f"{where}: need at least 2 complete blocks (participants with every "
                        f"condition) to resample, got {len(keep)}")
    if len(conds) < 2:
        raise DataError(f"{where}: need at least 2 conditions, got {len(conds)}")
    return np.stack([t, c], axis=-1), tuple(str(x) for x in conds)


def _trials_source(trials) -> _Source:
    from .ingest import TrialTable, load_trials

    if not isinstance(trials, TrialTable):
        paths = [trials] if isinstance(trials, str | os.PathLike) else list(trials)
        trials = load_trials(paths)
    where = ", ".join(trials.sources) or "trials"
    blocks, conds = _blocks_from_frame(trials.to_frame(), where)
    return _Source(blocks, conds, f"resampled from {where} ({blocks.shape[0]} participants)")


def _pool_source(pool, *, pool_size: int, seed: int) -> _Source:
    """Adapter to the simulated pool: one large pool simulated once, then resampled."""
    try:
        from .sim import simulate_study
    except ImportError as exc:
        if getattr(exc, "name", None) is None or str(exc.name).startswith(
                "assistme_study.sim"):
            raise ParameterError(
                "pool: the simulated participant pool (assistme_study.sim) is not part of "
                "this installation; resample a real study instead (--from FILES / trials=)"
            ) from None
        raise
    study = simulate_study(participants=pool_size, seed=seed, pool=pool)
    frame = study.trials.to_frame()
    blocks, conds = _blocks_from_frame(frame, f"pool {pool}")
    return _Source(blocks, conds, f"simulated pool {pool!s} ({blocks.shape[0]} participants, "
                                  f"seed {seed}), resampled")


# --------------------------------------------------------------------------------------------
# one chunk of studies
# --------------------------------------------------------------------------------------------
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


def run_chunk(spec: dict, blocks: np.ndarray, n: int, chunk: int, m: int) -> dict:
    """Rejection counts of ``m`` studies of ``n`` participants (chunk ``chunk``).

    Returns ``{"counts": [[...] per metric], "exact_method": str}``; the studies come from
    the random stream ``SeedSequence(spec["seed"], spawn_key=(n, chunk, null))``.
    """
    from . import batch

    null = bool(spec["null"])
    rng = np.random.default_rng(np.random.SeedSequence(spec["seed"],
                                                       spawn_key=(n, chunk, int(null))))
    B, k = blocks.shape[:2]
    idx = rng.integers(0, B, size=(m, n))
    order = np.argsort(rng.random((m, n, k)), axis=-1) if null else None  # H0: labels
    level, tests = spec["level"], spec["tests"]                         # permuted in blocks
    pair_i = np.array([i for i, _, _ in spec["pairs"]], dtype=np.int64)
    counts, methods = [], []
    for metric in spec["metrics"]:
        if metric == "time":
            pool = blocks[..., 0]
        elif metric == "collisions":
            pool = blocks[..., 1]
        else:
            pool = blocks[..., 0] + spec["alpha"] * blocks[..., 1]
        # ranking is equivariant under permutations: rank each source block once
        v, r2 = pool[idx], batch.ranks(pool)[idx]                        # (m, n, k)
        if null:
            v = np.take_along_axis(v, order, axis=-1)
            r2 = np.take_along_axis(r2, order, axis=-1)
        row = []
        if any(t != "conover" for t in tests):
            f = batch.friedman_batch(v, r2=r2, exact="exact" in tests, seed=spec["seed"])
        if "conover" in tests:
            cv = batch.conover_batch(v, r2=r2, p_adjust=spec["p_adjust"])
            rej_pairs = _reject(cv["p_adj"], level)[:, pair_i].sum(axis=0)
        for t in tests:
            if t == "chi2":
                row.append(int(_reject(f["pvalue"], level).sum()))
            elif t == "exact":
                row.append(int(_reject(f["exact_pvalue"], level).sum()))
                methods.append(f["exact_method"])
            elif t == "iman-davenport":
                row.append(int(_reject(f["f_pvalue"], level).sum()))
            else:
                row += [int(c) for c in rej_pairs]
        counts.append(row)
    method = next((m_ for m_ in methods if m_ != "exact"), "exact" if methods else "")
    return {"counts": counts, "exact_method": method}


def _chunks(participants, studies, chunk_size):
    for n in participants:
        for c in range(math.ceil(studies / chunk_size)):
            yield n, c, min(chunk_size, studies - c * chunk_size)


# --------------------------------------------------------------------------------------------
# engines
# --------------------------------------------------------------------------------------------
def _dask_available() -> bool:
    import importlib.util

    return (importlib.util.find_spec("dask") is not None
            and importlib.util.find_spec("distributed") is not None)


def _run_local(todo, spec, blocks, done_cb):
    for n, c, m in todo:
        done_cb((n, c, m), run_chunk(spec, blocks, n, c, m))


def _run_dask(todo, spec, blocks, done_cb, *, workers, scheduler, processes, timeout):
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout=timeout)
            except (OSError, TimeoutError) as exc:
                raise ParameterError(f"scheduler: cannot reach the Dask scheduler at "
                                     f"{scheduler} ({type(exc).__name__}: {exc})") from None
        else:
            import logging

            # silence_logs: shutdown races (a last heartbeat) are logged as errors otherwise
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                   processes=processes, dashboard_address=None,
                                   silence_logs=logging.CRITICAL)
            client = Client(cluster)
        try:
            data = client.scatter(blocks, broadcast=True)
            futs = {client.submit(run_chunk, spec, data, n, c, m, pure=False): (n, c, m)
                    for n, c, m in todo}
            for fut in as_completed(futs):
                done_cb(futs[fut], fut.result())
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


# --------------------------------------------------------------------------------------------
# the public function
# --------------------------------------------------------------------------------------------
def _parse_list(value, allowed: Sequence[str], name: str) -> tuple[str, ...]:
    if isinstance(value, str):
        items = [v.strip().lower() for v in value.split(",") if v.strip()]
    else:
        items = [str(v).strip().lower() for v in value]
    if items == ["all"]:
        return tuple(allowed)
    if not items:
        raise ParameterError(f"{name} must name at least one of {', '.join(allowed)}")
    for it in items:
        if it not in allowed:
            raise ParameterError(f"{name} must be among {', '.join(allowed)} or 'all', "
                                 f"got {it!r}")
    return tuple(dict.fromkeys(items))


def _check_sizes(participants) -> tuple[int, ...]:
    sizes = []
    for p in participants:
        try:
            v = int(p)
            ok = v == float(p)
        except (TypeError, ValueError):
            ok = False
        if not ok or v < 2:
            raise ParameterError(f"participants must be whole numbers >= 2, got {p!r}")
        sizes.append(v)
    if not sizes:
        raise ParameterError("participants: give at least one sample size")
    return tuple(sorted(set(sizes)))


def _check_pairs(pairs, conditions) -> list[tuple[int, int, str]]:
    import itertools

    k = len(conditions)
    all_pairs = list(itertools.combinations(range(k), 2))
    labels = {(conditions[i], conditions[j]): idx for idx, (i, j) in enumerate(all_pairs)}
    if pairs is None:
        return [(idx, 0, f"{conditions[i]}-{conditions[j]}")
                for idx, (i, j) in enumerate(all_pairs)]
    out = []
    for p in pairs:
        if isinstance(p, str):   # labels may hold '-': try every split
            cands = [(p[:i], p[i + 1:]) for i, ch in enumerate(p) if ch == "-"]
        else:
            cands = [tuple(p)] if p is not None and len(p) == 2 else []
        cands += [(b, a) for a, b in cands]
        key = next((c for c in cands if c in labels), None)
        if key not in labels:
            raise ParameterError(f"pairs: {p!r} is not a pair of the conditions "
                                 f"{', '.join(conditions)} (write A-B)")
        out.append((labels[key], 0, f"{key[0]}-{key[1]}"))
    return list(dict.fromkeys(out))


def power(trials: TrialTable | str | Sequence[str] | None = None, *, pool=None,
          participants: Sequence[int] = DEFAULT_PARTICIPANTS, studies: int = 2000,
          alpha: float = 5.0, metrics="all", tests="all", level: float = 0.05, seed: int = 1,
          null: bool = False, p_adjust: str | None = "none", pairs=None,
          workers: int | None = None, scheduler: str | None = None, processes: bool = True,
          cache: str | os.PathLike | None = None, chunk_size: int = 250,
          pool_size: int = 200, timeout: float = 10.0,
          progress: Callable[[int, int], None] | None = None) -> PowerResult:
    """Monte Carlo power (or, with ``null=True``, size) of Friedman's and Conover's tests.

    Parameters
    ----------
    trials : TrialTable, path or list of paths, optional
        A real study to resample: each simulated study of ``n`` participants draws ``n``
        whole blocks (participants, all conditions) with replacement.
    pool : str or path, optional
        Simulated participant pool (``experienced``, ``impaired`` or a pool file) instead of
        ``trials``; see the module notes.
    participants : sequence of int
        Sample sizes (each >= 2).
    studies : int
        Studies simulated per sample size.
    alpha : float
        Seconds per collision in the score ``s = t + alpha c``.
    metrics : 'all' or some of 'score', 'time', 'collisions'
    tests : 'all' or some of 'chi2', 'exact', 'iman-davenport', 'conover'
        ``conover`` gives one row per pair: the probability that the pair is declared
        different (adjusted p <= level) after ``p_adjust``, without an omnibus gate.
    level : float
        Significance level in (0, 1); a study rejects when p <= level.
    seed : int
        Seed of every random stream (see the module notes).
    null : bool
        Permute the condition labels within each block: H0 holds, the rate is the size.
    p_adjust : str
        Adjustment of Conover's p-values (``none, holm, bonferroni, fdr_bh, single-step``).
    pairs : sequence of 'A-B' or (A, B), optional
        Conover pairs to report (default every pair).
    workers, scheduler, processes :
        ``workers=N`` runs the chunks on a local Dask cluster of N workers (separate
        processes unless ``processes=False``); ``scheduler`` on an existing cluster.
    cache : path, optional
        Folder of finished chunks: a sweep run again (or resumed) reuses them.
    chunk_size : int
        Studies per chunk. Part of the random streams: the same seed and chunk size give the
        same numbers.
    pool_size : int
        Participants simulated once for ``pool`` (studies resample them); 200 by default,
        about a minute of simulation for the ``experienced`` pool on 2 cores and several for
        ``impaired`` (its trials are long). Resampling a finite pool understates the spread
        between participants of the population when the pool is small.
    timeout : float
        Seconds to wait for the Dask scheduler.
    progress : callable(done, total), optional
        Called after each finished chunk.

    Returns
    -------
    PowerResult

    Notes
    -----
    The chi-square and Iman-Davenport p-values are their asymptotic approximations; the
    exact p-value comes from each tie pattern's null distribution, built once and looked up
    (:func:`assistme_study.batch.exact_pvalues`, which names any Monte Carlo fallback). The
    interval is Wilson's 95% score interval on the rejection count. The minimum n is the
    smallest size tried whose estimated power reaches the target (``n_confident``: whose
    interval's lower end does).

    Examples
    --------
    >>> import assistme_study as am
    >>> r = am.power("data/paper_trials_long.csv", participants=[4, 8], studies=200,
    ...              metrics="collisions", tests="exact", seed=1)
    >>> r.rows[["n", "test", "studies"]].to_numpy().tolist()
    [[4, 'exact', 200], [8, 'exact', 200]]
    """
    import pandas as pd

    sizes = _check_sizes(participants)
    if isinstance(studies, bool) or not isinstance(studies, int | np.integer) or studies < 1:
        raise ParameterError(f"studies must be a whole number >= 1, got {studies!r}")
    a = check_alpha(alpha)
    try:
        lvl = float(level)
    except (TypeError, ValueError):
        raise ParameterError(f"level must be a number in (0, 1), got {level!r}") from None
    if not 0 < lvl < 1:
        raise ParameterError(f"level must be in (0, 1), got {level!r}")
    mets = _parse_list(metrics, METRIC_NAMES, "metrics")
    tsts = _parse_list(tests, TESTS, "tests")
    padj = _check_p_adjust(p_adjust)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ParameterError(f"chunk_size must be a whole number >= 1, got {chunk_size!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ParameterError(f"workers must be a whole number >= 1, got {workers!r}")
    if (workers is not None or scheduler) and not _dask_available():
        raise ParameterError("workers/scheduler need Dask, which is not installed: "
                             "pip install 'assistme_study[dask]'")
    if workers is not None and scheduler:
        raise ParameterError("give workers (a local Dask cluster) or scheduler (an existing "
                             "one), not both")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    if scheduler is not None and not (isinstance(scheduler, str) and re.fullmatch(
            r"[a-z][a-z0-9+.-]*://\S+", scheduler)):
        raise ParameterError(f"scheduler must be an address such as tcp://HOST:PORT, got "
                             f"{scheduler!r}")
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) \
            or not math.isfinite(timeout) or timeout <= 0:
        raise ParameterError(f"timeout must be a number of seconds > 0, got {timeout!r}")
    if (trials is None) == (pool is None):
        raise ParameterError("give either trials (a real study to resample, --from FILES) or "
                             "pool (simulated participants, --pool), not both or neither")
    if isinstance(pool_size, bool) or not isinstance(pool_size, int) or pool_size < 2:
        raise ParameterError(f"pool_size must be a whole number >= 2, got {pool_size!r}")
    src = (_trials_source(trials) if pool is None
           else _pool_source(pool, pool_size=pool_size, seed=seed))
    pr = _check_pairs(pairs, src.conditions)
    spec = {"seed": seed, "null": bool(null), "level": lvl, "alpha": a, "metrics": list(mets),
            "tests": list(tsts), "p_adjust": padj, "pairs": [list(p) for p in pr]}
    spec["pairs"] = [tuple(p) for p in spec["pairs"]]

    all_chunks = list(_chunks(sizes, studies, chunk_size))
    results: dict[tuple, dict] = {}
    key = None
    if cache is not None:
        cache = os.fspath(cache)
        if os.path.exists(cache) and not os.path.isdir(cache):
            raise ParameterError(f"cache: {cache} exists and is not a folder")
        key = hashlib.sha256(json.dumps({"v": _CACHE_VERSION, "source": src.fingerprint,
                                         **spec}, sort_keys=True, default=list).encode()
                             ).hexdigest()[:16]
        for n, c, m in all_chunks:
            got = _cache_read(cache, key, n, c, m)
            if got is not None:
                results[(n, c, m)] = got
    todo = [ch for ch in all_chunks if ch not in results]
    total = len(all_chunks)

    def done_cb(ch, res):
        results[ch] = res
        if cache is not None:
            _cache_write(cache, key, *ch, res)
        if progress is not None:
            progress(len(results), total)

    if progress is not None and results:
        progress(len(results), total)
    if workers is None and not scheduler:
        engine = "local (in-process)"
        _run_local(todo, spec, src.blocks, done_cb)
    else:
        engine = (f"dask ({scheduler})" if scheduler else
                  f"dask LocalCluster ({workers} worker{'s' if workers > 1 else ''})")
        if todo:
            _run_dask(todo, spec, src.blocks, done_cb, workers=workers, scheduler=scheduler,
                      processes=processes, timeout=timeout)

    cols = _columns(tsts, pr)
    rows, exact_method = [], {}
    for n in sizes:
        mine = [results[ch] for ch in all_chunks if ch[0] == n]
        counts = np.sum([np.asarray(r["counts"], dtype=np.int64) for r in mine], axis=0)
        meths = {r["exact_method"] for r in mine if r["exact_method"]}
        if meths:
            exact_method[n] = "exact" if meths == {"exact"} else sorted(meths - {"exact"})[0]
        for mi, metric in enumerate(mets):
            for ci, (test, pair) in enumerate(cols):
                rows.append({"n": n, "metric": metric, "test": test, "pair": pair,
                             "studies": studies, "rejections": int(counts[mi, ci])})
    frame = pd.DataFrame(rows)
    lo, hi = wilson_interval(frame["rejections"].to_numpy(), frame["studies"].to_numpy())
    frame["power"] = frame["rejections"] / frame["studies"]
    frame["ci_low"], frame["ci_high"] = lo, hi
    mins = []
    for (metric, test, pair), g in frame.groupby(["metric", "test", "pair"], sort=False):
        g = g.sort_values("n")
        for target in TARGETS:
            hit = g.loc[g["power"] >= target, "n"]
            sure = g.loc[g["ci_low"] >= target, "n"]
            mins.append({"metric": metric, "test": test, "pair": pair, "target": target,
                         "n": int(hit.iloc[0]) if len(hit) else None,
                         "n_confident": int(sure.iloc[0]) if len(sure) else None})
    min_frame = pd.DataFrame(mins, columns=["metric", "test", "pair", "target", "n",
                                            "n_confident"])
    for col in ("n", "n_confident"):
        min_frame[col] = min_frame[col].astype("Int64")
    notes = _notes(src, mets, a, exact_method, null)
    return PowerResult(rows=frame, min_n=min_frame, level=lvl, alpha=a, tests=tsts,
                       metrics=mets, participants=sizes, studies=studies, seed=seed,
                       engine=engine, null=bool(null), p_adjust=padj, source=src.label,
                       conditions=src.conditions, exact_method=exact_method,
                       notes=tuple(notes))


def _notes(src: _Source, metrics, alpha, exact_method, null) -> list[str]:
    """Sentences that hold for these inputs (each printed only when its condition does)."""
    from . import batch

    out = []
    if not null:
        for metric in metrics:
            v = {"time": src.blocks[..., 0], "collisions": src.blocks[..., 1]}.get(
                metric, src.blocks[..., 0] + alpha * src.blocks[..., 1])
            f = batch.friedman_batch(v[None], exact=False)
            if bool(f["perfect"][0]):
                out.append(f"{metric}: every participant of the source ranks the conditions "
                           f"identically, so every resampled study does too; its power is "
                           f"that of a population without disagreement between participants "
                           f"(an optimistic bound)")
            elif bool(f["all_tied"][0]):
                out.append(f"{metric}: every source block is tied; no test can reject")
    mc = {n: m for n, m in exact_method.items() if m != "exact"}
    if mc:
        out.append("exact test: " + "; ".join(f"n = {n}: {m}" for n, m in mc.items()))
    if src.blocks.shape[0] < 10 and src.label.startswith("resampled"):
        out.append(f"the source has {src.blocks.shape[0]} participants: resampled studies "
                   f"repeat them, so the estimates describe a population of exactly these "
                   f"participants")
    return out


# --------------------------------------------------------------------------------------------
# chunk cache
# --------------------------------------------------------------------------------------------
def _cache_path(cache: str, key: str, n: int, c: int, m: int) -> str:
    return os.path.join(cache, f"power-{key}-n{n}-c{c}-m{m}.json")


def _cache_read(cache, key, n, c, m):
    try:
        with open(_cache_path(cache, key, n, c, m), encoding="utf-8") as fh:
            doc = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or "counts" not in doc or "exact_method" not in doc:
        return None
    return {"counts": doc["counts"], "exact_method": doc["exact_method"]}


def _cache_write(cache, key, n, c, m, res) -> None:
    from ._io import write_text

    write_text(_cache_path(cache, key, n, c, m), json.dumps(res) + "\n")


# --------------------------------------------------------------------------------------------
# text output
# --------------------------------------------------------------------------------------------
def format_text(res: PowerResult) -> str:
    """Plain-text tables of a :class:`PowerResult` (the CLI's ``--format text``)."""
    import pandas as pd

    what = "size (rejection rate under H0)" if res.null else "power"
    lines = [f"Monte Carlo {what}: {res.source}; conditions {', '.join(res.conditions)}",
             f"{res.studies} studies per n; level {res.level:g}; alpha {res.alpha:g} s per "
             f"collision; p_adjust {res.p_adjust}; seed {res.seed}; engine {res.engine}", ""]
    head = f"{'metric':<11} {'test':<15} {'pair':<10} {'n':>4} {'rejections':>10} " \
           f"{what.split()[0]:>6}  95% CI (Wilson)"
    lines += [head, "-" * len(head)]
    for r in res.rows.itertuples(index=False):
        lines.append(f"{r.metric:<11} {r.test:<15} {r.pair:<10} {r.n:>4} {r.rejections:>10} "
                     f"{r.power:>6.3f}  [{r.ci_low:.3f}, {r.ci_high:.3f}]")
    if not res.null:
        lines += ["", "Smallest n reaching the target power (point estimate):"]
        for (metric, test, pair), g in res.min_n.groupby(["metric", "test", "pair"],
                                                         sort=False):
            parts = []
            for t, n, sure in zip(g["target"], g["n"], g["n_confident"], strict=True):
                got = "not reached within the sizes tried" if pd.isna(n) else str(int(n))
                if not pd.isna(n) and (pd.isna(sure) or int(sure) != int(n)):
                    got += (" (interval above the target: not within the sizes tried)"
                            if pd.isna(sure) else f" (interval above the target: {int(sure)})")
                parts.append(f"{t:.0%}: {got}")
            label = f"{metric} {test}" + (f" {pair}" if pair else "")
            lines.append(f"  {label}: " + "; ".join(parts))
    for note in res.notes:
        lines.append(f"note: {note}")
    return "\n".join(lines)


# ``assistme_study.power`` is both this module and the function :func:`power` (``am.power(...)``).
# Importing the submodule makes the package attribute the module, so the module is callable
# too: whichever of the two ``am.power`` is, calling it runs :func:`power`.
class _CallableModule(__import__("types").ModuleType):
    def __call__(self, *args, **kwargs) -> PowerResult:
        return power(*args, **kwargs)


__import__("sys").modules[__name__].__class__ = _CallableModule
