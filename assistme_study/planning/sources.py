"""Sources of the generated studies: the blocks of a real study or of a simulated pool (each
participant's time and collisions per condition), or an assumed effect."""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass

import numpy as np

from ..errors import DataError, ParameterError
from .effect import Effect, _effect_doc


@dataclass(frozen=True)
class _Source:
    blocks: np.ndarray | None      # (B, k, 2): time_s, collisions; None for an effect
    conditions: tuple[str, ...]
    label: str
    kind: str = "resample"         # "resample" (trials / pool) or "effect"
    effect: dict | None = None     # Effect.resolved() for kind "effect"
    real: bool = True              # a real study (not a simulated pool)

    @property
    def fingerprint(self) -> str:
        h = hashlib.sha256()
        if self.blocks is not None:
            h.update(np.ascontiguousarray(self.blocks, dtype="<f8").tobytes())
        if self.effect is not None:
            h.update(json.dumps(_effect_doc(self.effect), sort_keys=True).encode())
        h.update(json.dumps(self.conditions).encode())
        return h.hexdigest()[:20]


def _blocks_from_frame(frame, where: str) -> tuple[np.ndarray, tuple[str, ...]]:
    from ..stats import block_matrix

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
    import pandas as pd

    from ..ingest import TrialTable, load_trials

    if isinstance(trials, pd.DataFrame):   # a long table in memory, validated as a file
        from ..ingest import trials_from_frame

        trials = trials_from_frame(trials)
    elif not isinstance(trials, TrialTable):
        if isinstance(trials, str | os.PathLike):
            paths = [trials]
        elif isinstance(trials, list | tuple) and trials and all(
                isinstance(t, str | os.PathLike) for t in trials):
            paths = list(trials)
        else:
            raise ParameterError(f"trials must be a TrialTable, a long DataFrame, a trial "
                                 f"file or a list of them, got {type(trials).__name__}")
        trials = load_trials(paths)
    where = ", ".join(trials.sources) or "trials"
    blocks, conds = _blocks_from_frame(trials.to_frame(), where)
    # a simulated study's trial table (sim/study.py names it "<simulation>") is no observation
    real = not trials.sources or any(s_ != "<simulation>" for s_ in trials.sources)
    return _Source(blocks, conds, f"resampled from {where} ({blocks.shape[0]} participants)",
                   real=real)


def _pool_source(pool, *, pool_size: int, seed: int) -> _Source:
    """Adapter to the simulated pool: one large pool simulated once, then resampled."""
    simulate_study = _sim("simulate_study")
    study = simulate_study(participants=pool_size, seed=seed, pool=pool)
    frame = study.trials.to_frame()
    name = _pool_name(pool)
    blocks, conds = _blocks_from_frame(frame, f"pool {name}")
    return _Source(blocks, conds, f"simulated pool {name} ({blocks.shape[0]} participants, "
                                  f"seed {seed}), resampled", real=False)


def _pool_name(pool) -> str:
    """A pool's name for messages: the name given, or a Pool's own name."""
    return str(pool) if isinstance(pool, str | os.PathLike) else str(getattr(pool, "name",
                                                                             pool))


def _check_score_range(src: _Source, alpha: float) -> None:
    """Refuse a score ``t + alpha c`` that overflows the float range (as analyse does),
    before anything is computed: for a source, at its largest values; for an effect, at 40
    SDs above its largest mean and 40 Poisson SDs above its largest rate."""
    if src.blocks is not None:
        t = src.blocks[..., 0].ravel()
        c = src.blocks[..., 1].ravel()
        with np.errstate(over="ignore", invalid="ignore"):
            bad = ~np.isfinite(t + alpha * c)
        if not bad.any():
            return
        i = int(np.flatnonzero(bad)[0])
        raise ParameterError(f"alpha: the score t + alpha x c overflows the float range: time "
                             f"{float(t[i]):g} + alpha {alpha:g} x collisions {float(c[i]):g} "
                             f"(lower alpha, or use the metrics time and collisions)")
    e = src.effect
    rate = float(np.max(e["collisions"]))
    t = float(np.max(np.abs(e["means"]))) + 40.0 * e["sd"]
    c = rate + 40.0 * math.sqrt(rate) + 40.0 if rate > 0 else 0.0
    if not math.isfinite(t + alpha * c) or t + alpha * c > 1e300:
        raise ParameterError(f"alpha: the score t + alpha x c of this effect can overflow "
                             f"the float range (alpha {alpha:g} x up to {c:g} collisions); "
                             f"lower alpha, or use the metrics time and collisions")


def _effect_source(effect) -> _Source:
    if isinstance(effect, str):
        effect = Effect.parse(effect)
    elif isinstance(effect, dict):
        try:
            effect = Effect(**effect)
        except TypeError as exc:
            raise ParameterError(f"effect: {exc}") from None
    elif not isinstance(effect, Effect):
        raise ParameterError(f"effect must be an Effect, a dict or a 'KEY=VALUE ...' text, "
                             f"got {effect!r}")
    e = effect.resolved()
    label = (f"assumed effect: times normal, means {', '.join(f'{m:.4g}' for m in e['means'])}"
             f" s, SD {e['sd']:g} s, within-participant correlation {e['correlation']:g} "
             f"(population Kendall's W of the times {e['kendall_w']:.3f}); collisions "
             f"Poisson, rates {', '.join(f'{r:g}' for r in e['collisions'])}")
    return _Source(None, e["conditions"], label, kind="effect", effect=e, real=False)


def _sim(name: str):
    """``assistme_study.sim.<name>``, or a ParameterError where the simulator is not installed
    (an ImportError from inside it is raised as it is)."""
    try:
        import importlib

        return getattr(importlib.import_module("assistme_study.sim"), name)
    except ImportError as exc:
        if getattr(exc, "name", None) is None or str(exc.name).startswith(
                "assistme_study.sim"):
            raise ParameterError(
                "pool: the simulated participant pool (assistme_study.sim) is not part of "
                "this installation; resample a real study instead (--from FILES / trials=)"
            ) from None
        raise


def _build_source(kind: str, trials, pool, effect, *, pool_size: int, seed: int) -> _Source:
    """The source the studies are generated from: the assumed effect, the real study, or
    the simulated pool (``pool_size`` participants, simulated once with ``seed``)."""
    if kind == "effect":
        return _effect_source(effect)
    if pool is None:
        return _trials_source(trials)
    return _pool_source(pool, pool_size=pool_size, seed=seed)
