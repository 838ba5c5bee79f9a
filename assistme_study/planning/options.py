"""Checks and refusals of :func:`~assistme_study.planning.power`'s parameters, before anything
is allocated or simulated."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._dask import check_scheduler, cores, dask_available
from ..errors import ParameterError
from ..scoring import check_alpha
from ..stats.adjust import _check_p_adjust
from .common import (
    _BYTES_PER_CELL,
    CHUNK_MEMORY,
    DEFAULT_MAX_STUDIES,
    MAX_PARTICIPANTS,
    MAX_POOL_DRAWS,
    MAX_POOL_SIZE,
    MAX_STUDIES,
    MAX_WORK,
    METHODS,
    METRIC_NAMES,
    POOL_UNCERTAINTY,
    SOURCE_UNCERTAINTY,
    TESTS,
)


def _parse_list(value, allowed: Sequence[str], name: str) -> tuple[str, ...]:
    if not isinstance(value, str) and not (hasattr(value, "__iter__")
                                           and not isinstance(value, bytes | dict)):
        raise ParameterError(f"{name} must be 'all' or some of {', '.join(allowed)} (a "
                             f"comma-separated text or a list), got {value!r}")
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
    if isinstance(participants, str | bytes) or not hasattr(participants, "__iter__"):
        raise ParameterError(f"participants must be a list of whole numbers from 2 to "
                             f"{MAX_PARTICIPANTS:,}, got "
                             f"{participants!r}")
    sizes = []
    for p in participants:
        v, ok = None, False
        if isinstance(p, bool):
            ok = False
        elif isinstance(p, int | np.integer):
            v, ok = int(p), True
        else:
            try:
                f = float(p)
                ok = math.isfinite(f) and f.is_integer()
                v = int(p) if isinstance(p, str) else int(f)
            except (TypeError, ValueError, OverflowError):
                ok = False
        if not ok or v < 2:
            raise ParameterError(f"participants must be whole numbers from 2 to "
                                 f"{MAX_PARTICIPANTS:,}, got {p!r}")
        if v > MAX_PARTICIPANTS:
            need = 250 * v * 2 * _BYTES_PER_CELL
            raise ParameterError(f"participants: {v:,} per study is above the cap of "
                                 f"{MAX_PARTICIPANTS:,} (one chunk of 250 such studies would "
                                 f"need at least {_bytes_text(need)} of memory)")
        sizes.append(v)
    if not sizes:
        raise ParameterError("participants: give at least one sample size")
    return tuple(sorted(set(sizes)))


def _check_count(value, name: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < lo:
        raise ParameterError(f"{name} must be a whole number >= {lo}, got {value!r}")
    if value > hi:
        raise ParameterError(f"{name}: {int(value):,} is above the cap of {hi:,}")
    return int(value)


def _check_studies(value, name: str, sizes) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ParameterError(f"{name} must be a whole number >= 1, got {value!r}")
    if value > MAX_STUDIES:
        raise ParameterError(f"{name}: {int(value):,} studies per size is above the cap of "
                             f"{MAX_STUDIES:,} (the sweep would simulate about "
                             f"{int(value) * sum(sizes):.2g} participants)")
    return int(value)


def _bytes_text(b: float) -> str:
    for unit, size in (("TiB", 1024**4), ("GiB", 1024**3), ("MiB", 1024**2)):
        if b >= size:
            return f"{b / size:.1f} {unit}"
    return f"{b / 1024:.1f} KiB"


def _check_budget(sizes, k: int, studies: int, max_studies: int, chunk_size: int,
                  n_metrics: int, B: int, least: bool = False) -> None:
    """Refuse, before anything is allocated, a sweep above the documented caps (``least``:
    ``k`` and ``B`` are lower bounds, the source is not built yet)."""
    n = max(sizes)
    about = "at least" if least else "about"
    conds = "conditions" if not least else "or more conditions"
    mem = min(chunk_size, max_studies) * (n * k * _BYTES_PER_CELL + 16 * B)
    if mem > CHUNK_MEMORY:
        raise ParameterError(
            f"chunk_size: a chunk of {min(chunk_size, max_studies):,} studies of {n:,} "
            f"participants x {k} {conds} needs {about} {_bytes_text(mem)} of memory; the "
            f"cap is {_bytes_text(CHUNK_MEMORY)} per chunk (lower the chunk size or the "
            f"participants)")
    work = max_studies * sum(sizes) * k * n_metrics
    if work > MAX_WORK:
        what = "studies" if max_studies == studies else "max_studies"
        raise ParameterError(
            f"{what}: up to {max_studies:,} studies per size would draw {about} {work:.2g} "
            f"participant x condition values ({len(sizes)} sizes, {n_metrics} metrics); the "
            f"cap is {MAX_WORK:.0e} (lower {what} or the sizes)")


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


# --------------------------------------------------------------------------------------------
# every parameter of power(), in the order they are refused
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Options:
    """The checked parameters of one :func:`~assistme_study.planning.power` call.

    ``notes``: what the checks changed and said (the workers capped at the cores);
    ``adaptive``: whether Monte Carlo rounds are added (not under H0, ``max_studies`` above
    ``studies``)."""

    sizes: tuple[int, ...]
    studies: int
    max_studies: int
    alpha: float
    level: float
    metrics: tuple[str, ...]
    tests: tuple[str, ...]
    p_adjust: str
    chunk_size: int
    seed: int
    method: str
    workers: int | None
    scheduler: str | None
    pool_size: int
    pool_uncertainty: str
    pool_draws: int
    kind: str
    source_uncertainty: str
    adaptive: bool
    notes: tuple[str, ...] = ()


def _check_options(args: dict) -> _Options:
    """Every parameter of :func:`~assistme_study.planning.power` (``args``: its arguments by
    name) checked in a fixed order, so that the first bad one is the one refused."""
    sizes, studies, max_studies = _check_study_counts(args["participants"], args["studies"],
                                                      args["max_studies"])
    a = check_alpha(args["alpha"])
    lvl = _check_level(args["level"])
    mets = _parse_list(args["metrics"], METRIC_NAMES, "metrics")
    tsts = _parse_list(args["tests"], TESTS, "tests")
    padj = _check_p_adjust(args["p_adjust"])
    chunk_size = _check_count(args["chunk_size"], "chunk_size", 1, MAX_STUDIES)
    seed = _check_seed(args["seed"])
    method = args["method"]
    if method not in METHODS:
        raise ParameterError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    workers, scheduler, notes = _check_engine(args["workers"], args["scheduler"],
                                              args["timeout"])
    trials, pool, effect = args["trials"], args["pool"], args["effect"]
    _check_one_source(trials, pool, effect)
    pool_size, pool_uncertainty, pool_draws = _check_pool_options(
        pool, args["pool_size"], args["pool_uncertainty"], args["pool_draws"])
    kind, source_uncertainty = _check_source_uncertainty(trials, effect,
                                                         args["source_uncertainty"], method)
    return _Options(sizes=sizes, studies=studies, max_studies=max_studies, alpha=a, level=lvl,
                    metrics=mets, tests=tsts, p_adjust=padj, chunk_size=chunk_size, seed=seed,
                    method=method, workers=workers, scheduler=scheduler, pool_size=pool_size,
                    pool_uncertainty=pool_uncertainty, pool_draws=pool_draws, kind=kind,
                    source_uncertainty=source_uncertainty,
                    adaptive=not args["null"] and max_studies > studies, notes=tuple(notes))


def _check_study_counts(participants, studies, max_studies) -> tuple[tuple[int, ...], int, int]:
    """The sizes, the first round's studies and the cap of the rounds (default
    ``max(DEFAULT_MAX_STUDIES, studies)``), checked."""
    sizes = _check_sizes(participants)
    studies = _check_studies(studies, "studies", sizes)
    if max_studies is None:
        max_studies = max(DEFAULT_MAX_STUDIES, studies)
    max_studies = _check_studies(max_studies, "max_studies", sizes)
    if max_studies < studies:
        raise ParameterError(f"max_studies must be >= studies ({studies:,}), got "
                             f"{max_studies:,}")
    return sizes, studies, max_studies


def _check_level(level) -> float:
    """The significance level, a number in (0, 1)."""
    try:
        lvl = float(level)
    except (TypeError, ValueError):
        raise ParameterError(f"level must be a number in (0, 1), got {level!r}") from None
    if not 0 < lvl < 1:
        raise ParameterError(f"level must be in (0, 1), got {level!r}")
    return lvl


def _check_seed(seed) -> int:
    """The seed, a non-negative integer."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _check_one_source(trials, pool, effect) -> None:
    """Exactly one of the sources: a real study, a simulated pool or an assumed effect."""
    given = [name for name, v in (("trials", trials), ("pool", pool), ("effect", effect))
             if v is not None]
    if len(given) != 1:
        raise ParameterError("give one source: trials (a real study to resample, --from "
                             "FILES), pool (simulated participants, --pool) or effect (an "
                             "assumed effect, --effect), got "
                             + (", ".join(given) if given else "none"))


def _check_pool_options(pool, pool_size, pool_uncertainty, pool_draws) -> tuple[int, str, int]:
    """``pool_size``, ``pool_uncertainty`` (default ``calibration`` for a pool, else
    ``none``) and ``pool_draws``, checked."""
    pool_size = _check_count(pool_size, "pool_size", 2, MAX_POOL_SIZE)
    if pool_uncertainty is None:
        pool_uncertainty = "calibration" if pool is not None else "none"
    if pool_uncertainty not in POOL_UNCERTAINTY:
        raise ParameterError(f"pool_uncertainty must be one of {', '.join(POOL_UNCERTAINTY)}, "
                             f"got {pool_uncertainty!r}")
    if pool is None and pool_uncertainty != "none":
        raise ParameterError("pool_uncertainty: calibration draws a simulated pool's "
                             "parameters; it applies to pool= (--pool) only")
    pool_draws = _check_count(pool_draws, "pool_draws", 1, MAX_POOL_DRAWS)
    return pool_size, pool_uncertainty, pool_draws


def _check_source_uncertainty(trials, effect, source_uncertainty, method) -> tuple[str, str]:
    """The source's kind (``effect`` or ``resample``) and its ``source_uncertainty``
    (default ``bayesian-bootstrap`` for trials, else ``none``), checked against it."""
    kind = "effect" if effect is not None else "resample"
    if source_uncertainty is None:
        source_uncertainty = "bayesian-bootstrap" if trials is not None else "none"
    if source_uncertainty not in SOURCE_UNCERTAINTY:
        raise ParameterError(f"source_uncertainty must be one of "
                             f"{', '.join(SOURCE_UNCERTAINTY)}, got {source_uncertainty!r}")
    if kind == "effect" and source_uncertainty != "none":
        raise ParameterError("source_uncertainty: an assumed effect has no source sample to "
                             "be uncertain about (give none)")
    if kind == "effect" and method == "exact":
        raise ParameterError("method: exact enumerates the compositions of a finite source "
                             "(trials or pool); an assumed effect is simulated (auto or "
                             "monte-carlo)")
    return kind, source_uncertainty


def _check_engine(workers, scheduler, timeout) -> tuple[int | None, str | None, list[str]]:
    """``workers`` (capped at this machine's cores, with a note), ``scheduler`` and
    ``timeout``, checked: Dask is there when asked for, and not both of a local and an
    existing cluster."""
    notes: list[str] = []
    if workers is not None:
        workers = _check_count(workers, "workers", 1, 10**6)
    if scheduler is not None:
        scheduler = check_scheduler(scheduler)
    if workers is not None and scheduler:
        raise ParameterError("give workers (a local Dask cluster) or scheduler (an existing "
                             "one), not both")
    if (workers is not None or scheduler) and not dask_available():
        raise ParameterError("workers/scheduler need Dask, which is not installed: "
                             "pip install 'assistme_study[dask]'")
    if workers is not None and workers > cores():
        notes.append(f"workers: {workers:,} asked for, capped at this machine's "
                     f"{cores()} cores (more worker processes than cores only wait)")
        workers = cores()
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) \
            or not math.isfinite(timeout) or not 0 < timeout <= 3600:
        raise ParameterError(f"timeout must be a number of seconds in (0, 3600], got "
                             f"{timeout!r}")
    return workers, scheduler, notes
