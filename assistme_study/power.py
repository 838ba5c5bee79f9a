"""Power of the next study: how many participants, for which metric and test.

:func:`power` generates studies of each size ``n`` — by resampling the participants (whole
blocks) of a real study (``trials=``) or of a simulated participant pool (``pool=``), or from an
assumed effect without data (``effect=``) — runs Friedman's test (chi-square, exact,
Iman-Davenport F) and Conover's pairwise tests on each, and reports the rejection rate and the
smallest ``n`` that reaches 80% and 90% power, with how sure that answer is. With
``null=True`` the condition labels are permuted within each block, so H0 holds and the
rejection rate is the test's real size.

Exact where it can be
---------------------
A study resampled from a finite source is a draw of block types: with ``V`` distinct rank
vectors (under H0: every arrangement of the source's tie patterns) a study of ``n`` is a
composition of ``n`` into ``V`` counts, and there are ``C(n + V - 1, V - 1)`` of them. When
that is at most ``studies`` (the Monte Carlo run's first round; ``method="auto"``) every
composition is evaluated once and weighted by its exact probability (``method: "exact"`` in
the row); otherwise studies are drawn (``"monte-carlo"``). The probability of a composition
``d`` (cells ``v`` in groups ``g``: under H0 the arrangements of one tie pattern, each
equally likely; otherwise one cell per rank vector) over a source of ``B`` participants of
which ``M_g`` fall in group ``g``:

* ``source_uncertainty="none"``: multinomial, ``n!/prod d_v! prod (M_g / (B |g|))^d_v``;
* ``"bayesian-bootstrap"``: each study first draws Dirichlet(1, ..., 1) weights over the
  ``B`` participants (Rubin 1981), then ``n`` participants with those weights. Integrated over
  the weights this is the Dirichlet-multinomial (Polya) law, in closed form:
  ``n!/prod d_v! * Gamma(B)/Gamma(n + B) * prod_g Gamma(e_g + M_g)/Gamma(M_g) |g|^-e_g``
  with ``e_g`` the group's total.

Decided where it matters
------------------------
Monte Carlo studies run in chunks of ``chunk_size``; chunk ``c`` of size ``n`` draws from its
own stream ``SeedSequence(seed, spawn_key=(n, c, null))``. After the first ``studies`` studies
of a size, more are added in rounds (doubling, up to ``max_studies``) while some row's Wilson
95% interval still contains one of the targets (80%, 90%); a round depends only on the counts
of the rounds before it, so the numbers are the same in-process, on a local Dask cluster
(``workers=N``) or on an existing one (``scheduler=``), and adding a size to the sweep leaves
the other sizes' numbers unchanged. (The interval is checked after each round, at most
``log2(max_studies / studies) + 1`` times: a 95% interval per look, not for the sequence.)
Under ``null=True`` sizes are estimated from ``studies`` studies, without rounds.
``min_n`` then says how the answer is bounded: ``exact`` (the smallest size tried that surely
reaches the target, the size just below it tried and surely not), ``between`` (sizes between
the last one surely below and the first one surely above were not tried: "between 17 and
24"; power is taken to grow with n), ``at_most`` (the smallest size tried already does:
"<= 4"), ``not_reached`` (no size tried does) or ``undecided`` (the cap left an interval
around the target).

Degenerate studies
------------------
A study in which every participant ranks the conditions alike (Kendall's W = 1) has zero rank
variance: Conover's t and the Iman-Davenport F are infinite and p = 0, from the zero variance
rather than from evidence. Iman-Davenport decides such a study by its exact permutation p,
``A^(1-n)`` for ``A`` arrangements of the common rank vector (W = 1 is the most extreme
study the ranks allow). Conover's rows count those studies (``degenerate``) and give
``power_excluding_degenerate`` (such a study counted as no rejection); its ``min_n`` and the
rounds use the latter (and ``min_n`` states the answer counting them as rejections where it
differs). ``degenerate*`` is null for chi2 and exact, ``*_excluding_degenerate`` for every
test but Conover.

Caches
------
With ``cache=DIR`` every finished chunk is a small JSON file that records the hash of its
parameters and a checksum of its content; a chunk that does not verify (edited, truncated,
of other parameters, counts outside ``[0, studies]``, not whole numbers) is recomputed and
counted in the notes, never reused.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ._dask import check_scheduler, cores, dask_available, local_cluster
from .errors import DataError, ParameterError
from .scoring import check_alpha
from .stats import _check_p_adjust

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from .ingest import TrialTable

__all__ = ["power", "PowerResult", "Effect", "wilson_interval", "TESTS", "METRIC_NAMES",
           "DEFAULT_PARTICIPANTS", "TARGETS", "SOURCE_UNCERTAINTY", "METHODS",
           "MAX_PARTICIPANTS", "MAX_STUDIES", "MAX_WORK", "CHUNK_MEMORY", "MAX_POOL_SIZE",
           "MAX_COMPOSITIONS", "format_min_n", "POOL_UNCERTAINTY", "MAX_POOL_DRAWS",
           "format_power"]

DEFAULT_PARTICIPANTS = (4, 6, 8, 12, 16, 24, 32)
TESTS = ("chi2", "exact", "iman-davenport", "conover")
METRIC_NAMES = ("score", "time", "collisions")
TARGETS = (0.8, 0.9)
SOURCE_UNCERTAINTY = ("none", "bayesian-bootstrap")
METHODS = ("auto", "exact", "monte-carlo")
#: How a simulated pool's calibrated parameters enter: drawn from the calibration's
#: uncertainty (one sweep per draw) or fixed at their estimates.
POOL_UNCERTAINTY = ("calibration", "none")
#: Default and largest number of parameter draws of a calibrated pool.
DEFAULT_POOL_DRAWS = 10
MAX_POOL_DRAWS = 200
#: Default cap of Monte Carlo studies per size (the rounds stop there).
DEFAULT_MAX_STUDIES = 100_000
#: Documented caps, checked before anything is allocated or simulated.
MAX_PARTICIPANTS = 10_000          # participants per simulated study
MAX_STUDIES = 10_000_000           # studies / max_studies per size
MAX_WORK = 10_000_000_000          # participant x condition draws of the sweep (at the cap)
CHUNK_MEMORY = 2 * 1024**3         # bytes one chunk may need
MAX_POOL_SIZE = 10_000             # participants simulated once for pool=
MAX_COMPOSITIONS = 1_000_000       # compositions of method="exact"
#: z of a two-sided 95% interval, scipy.stats.norm.ppf(0.975)
Z95 = 1.959963984540054
#: Version of the chunk computation; part of every chunk's parameter hash.
_CACHE_VERSION = 3
_CHUNK_FORMAT = "assistme-study power chunk"
_CHUNK_MAX_BYTES = 1_000_000
#: Bytes per participant x condition of a chunk's working arrays (peak measured with
#: tracemalloc, every test and metric, n = 2000: at most 71; rounded up).
_BYTES_PER_CELL = 100


# --------------------------------------------------------------------------------------------
# result
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PowerResult:
    """Result of :func:`power`.

    ``rows``: one row per ``n, metric, test, pair`` with ``method`` (``exact`` or
    ``monte-carlo``), ``studies, rejections`` (Monte Carlo; null when exact), ``power`` and its
    Wilson 95% interval ``ci_low, ci_high`` (equal to ``power`` when exact), ``degenerate``
    (studies with an infinite statistic from zero rank variance; Iman-Davenport and Conover
    only), ``degenerate_rate``, ``power_excluding_degenerate`` with its interval
    ``ci_low_excluding_degenerate, ci_high_excluding_degenerate``; ``pair`` is ``"A-B"`` for
    Conover rows, empty otherwise. With ``pool_uncertainty="calibration"`` the rows are the
    means over the pool's parameter draws (``ci_low, ci_high``: the means of the draws'
    intervals; ``studies, rejections, degenerate``: summed over the draws) with
    ``power_draws_sd, power_draws_min, power_draws_max`` (their spread); ``pool_draws``
    lists each draw's parameters and ``draw_rows`` each draw's power. ``min_n``: ``metric,
    test, pair, target, n, bound, n_low, n_high, text`` (``n_low``–``n_high`` bracket the
    smallest n: ``n_high`` is the first size tried that surely reaches the target, for every
    bound but ``not_reached`` and an ``undecided`` one no larger size decides; see
    :func:`format_min_n`; Conover's from
    ``power_excluding_degenerate``, with ``n, bound, text_including_degenerate``) and
    ``n_including_degenerate, bound_including_degenerate, text_including_degenerate``. Under
    ``null=True`` ``power`` is the rejection rate under H0 (the size).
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
    source_uncertainty: str = "none"
    max_studies: int = DEFAULT_MAX_STUDIES
    effect: dict | None = None
    pool_uncertainty: str = "none"
    pool_draws: tuple[dict, ...] = ()
    draw_rows: pd.DataFrame | None = None

    def to_frame(self) -> pd.DataFrame:
        return self.rows.copy()

    def to_dict(self) -> dict:
        """JSON-ready: ``level, alpha, tests, metrics, rows, min_n, seed, engine,
        source_uncertainty`` and more (null where a value does not apply)."""
        import pandas as pd

        def clean(v):
            if v is None or (isinstance(v, float) and math.isnan(v)) or v is pd.NA:
                return None
            if isinstance(v, np.integer):
                return int(v)
            if isinstance(v, np.floating):
                return float(v)
            return v

        ints = ("n", "studies", "rejections", "degenerate", "n_low", "n_high",
                "n_including_degenerate")
        rows = []
        for r in self.rows.to_dict(orient="records"):
            d = {key: clean(v) for key, v in r.items()}
            for key in ints:
                if d.get(key) is not None:
                    d[key] = int(d[key])
            d["pair"] = d["pair"] or None
            rows.append(d)
        mins = []
        for r in self.min_n.to_dict(orient="records"):
            d = {key: clean(v) for key, v in r.items()}
            for key in ints:
                if d.get(key) is not None:
                    d[key] = int(d[key])
            d["pair"] = d["pair"] or None
            mins.append(d)
        return {"level": self.level, "alpha": self.alpha, "tests": list(self.tests),
                "metrics": list(self.metrics), "rows": rows, "min_n": mins, "seed": self.seed,
                "engine": self.engine, "null": self.null, "p_adjust": self.p_adjust,
                "studies": self.studies, "max_studies": self.max_studies,
                "participants": list(self.participants), "source": self.source,
                "source_uncertainty": self.source_uncertainty,
                "conditions": list(self.conditions), "effect": self.effect,
                "exact_method": {str(k): v for k, v in self.exact_method.items()},
                "pool_uncertainty": self.pool_uncertainty,
                "pool_draws": [dict(d) for d in self.pool_draws],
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
# an assumed effect (no data)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Effect:
    """An assumed effect from which :func:`power` generates studies without pilot data.

    A participant's completion times in the ``k`` conditions are normal with the condition
    means ``means``, a common SD ``sd`` and a within-participant correlation ``correlation``
    (compound symmetry); collisions are Poisson with one rate per condition
    (``collisions``), independent of the times. With ``kendall_w`` the means' differences are
    scaled so that the population Kendall's W of the times equals it:

    .. math:: W = \\frac{12 \\sum_j (\\rho_j - (k+1)/2)^2}{k(k^2-1)},\\qquad
              \\rho_j = 1 + \\sum_{l \\ne j}
              \\Phi\\left(\\frac{\\mu_j - \\mu_l}{\\sigma\\sqrt{2(1-r)}}\\right)

    (``rho_j``: condition ``j``'s expected rank within a participant; the limit of the sample
    W as n grows — at small n the sample W is larger on average). Without ``means`` the
    scaled shape is equally spaced (the first condition fastest).

    Attributes
    ----------
    means : sequence of float, optional
        Mean completion time per condition (s); the shape only, with ``kendall_w``.
    sd : float
        Common SD of a completion time (s), > 0.
    correlation : float
        Correlation of one participant's times between conditions, in (-1/(k-1), 1).
    kendall_w : float, optional
        Target population Kendall's W of the times, in (0, 1).
    collisions : sequence of float, optional
        Poisson collision rate per condition (>= 0); zeros when omitted.
    conditions : sequence of str, optional
        Condition labels (default ``c1, c2, ...``).
    k : int, optional
        Number of conditions when neither means, collisions nor conditions give it.
    """

    means: tuple[float, ...] | None = None
    sd: float = 10.0
    correlation: float = 0.0
    kendall_w: float | None = None
    collisions: tuple[float, ...] | None = None
    conditions: tuple[str, ...] | None = None
    k: int | None = None

    @classmethod
    def parse(cls, text: str, *, conditions=None) -> Effect:
        """From the command line: ``KEY=VALUE`` items separated by spaces or ``;``, e.g.
        ``"means=130,142,135 sd=12 correlation=0.5 collisions=0.6,0.4,0.2"`` or
        ``"kendall_w=0.3"``; lists are comma-separated."""
        keys = {"means", "sd", "correlation", "kendall_w", "w", "collisions", "k"}
        items: dict = {}
        for part in text.replace(";", " ").split():
            key, eq, value = part.partition("=")
            key = key.strip().lower().replace("-", "_")
            if not eq or key not in keys:
                raise ParameterError(f"effect: expected KEY=VALUE items with KEY among "
                                     f"{', '.join(sorted(keys - {'w'}))}, got {part!r}")
            key = "kendall_w" if key == "w" else key
            if key in items:
                raise ParameterError(f"effect: {key} given twice")
            items[key] = value
        if not items:
            raise ParameterError("effect: give at least one KEY=VALUE item (e.g. "
                                 "'kendall_w=0.3' or 'means=130,142,135 sd=12')")
        out: dict = {}
        for key, value in items.items():
            if key in ("means", "collisions"):
                parts = [v.strip() for v in value.split(",")]
                try:
                    out[key] = tuple(float(v) for v in parts)
                except ValueError:
                    raise ParameterError(f"effect: {key} must be comma-separated numbers, "
                                         f"got {value!r}") from None
            elif key == "k":
                try:
                    out[key] = int(value)
                except ValueError:
                    raise ParameterError(f"effect: k must be a whole number >= 2, got "
                                         f"{value!r}") from None
            else:
                try:
                    out[key] = float(value)
                except ValueError:
                    raise ParameterError(f"effect: {key} must be a number, got "
                                         f"{value!r}") from None
        if conditions:
            out["conditions"] = tuple(conditions)
        return cls(**out)

    def resolved(self) -> dict:
        """Validated parameters: ``conditions, means, sd, correlation, collisions, scale,
        kendall_w`` (the population W of the times); raises ParameterError naming the key."""
        def finite(v, key):
            try:
                x = float(v)
            except (TypeError, ValueError):
                raise ParameterError(f"effect: {key} must be a number, got {v!r}") from None
            if not math.isfinite(x):
                raise ParameterError(f"effect: {key} must be finite, got {v!r}")
            return x

        sizes = {}
        for key in ("means", "collisions", "conditions"):
            v = getattr(self, key)
            if v is not None:
                if isinstance(v, str | bytes) or not hasattr(v, "__len__"):
                    raise ParameterError(f"effect: {key} must be a list, got {v!r}")
                sizes[key] = len(v)
        if self.k is not None:
            if isinstance(self.k, bool) or not isinstance(self.k, int | np.integer):
                raise ParameterError(f"effect: k must be a whole number >= 2, got {self.k!r}")
            sizes["k"] = int(self.k)
        if len(set(sizes.values())) > 1:
            raise ParameterError("effect: " + ", ".join(f"{key} has {n}" for key, n in
                                                        sizes.items())
                                 + " entries; they must agree (one per condition)")
        if not sizes:
            raise ParameterError("effect: give the conditions' means, collision rates, "
                                 "conditions or k (how many conditions)")
        k = next(iter(sizes.values()))
        if k < 2:
            raise ParameterError(f"effect: need at least 2 conditions, got {k}")
        if k > 12:
            raise ParameterError(f"effect: at most 12 conditions, got {k}")
        conds = (tuple(_check_label(str(c), "effect: conditions") for c in self.conditions)
                 if self.conditions is not None else tuple(f"c{j + 1}" for j in range(k)))
        if len(set(conds)) != k or any(not c for c in conds):
            raise ParameterError(f"effect: conditions must be {k} distinct labels, got "
                                 f"{', '.join(conds)}")
        sd = finite(self.sd, "sd")
        if sd <= 0 or sd > 1e6:
            raise ParameterError(f"effect: sd must be in (0, 1e6] seconds, got {self.sd!r}")
        rho = finite(self.correlation, "correlation")
        if not -1.0 / (k - 1) < rho < 1:
            raise ParameterError(f"effect: correlation must be in ({-1.0 / (k - 1):.4g}, 1) "
                                 f"for {k} conditions, got {self.correlation!r}")
        means = (np.array([finite(m, "means") for m in self.means]) if self.means is not None
                 else None)
        if means is not None and np.abs(means).max() > 1e6:
            raise ParameterError("effect: means must be within +-1e6 seconds")
        rates = (np.array([finite(r, "collisions") for r in self.collisions])
                 if self.collisions is not None else np.zeros(k))
        if (rates < 0).any() or (rates > 1000).any():
            raise ParameterError(f"effect: collisions (Poisson rates per condition) must be "
                                 f"in [0, 1000], got {', '.join(f'{r:g}' for r in rates)}")
        scale = 1.0
        if self.kendall_w is not None:
            w = finite(self.kendall_w, "kendall_w")
            if not 0 < w < 1:
                raise ParameterError(f"effect: kendall_w must be in (0, 1), got "
                                     f"{self.kendall_w!r}")
            shape = (means - means.mean()) if means is not None else (
                np.arange(k, dtype=float) - (k - 1) / 2) * sd
            if not np.any(shape != 0):
                raise ParameterError("effect: kendall_w needs means that are not all equal "
                                     "(they give the effect's shape)")
            top = _population_w(shape * 1e9, sd, rho)
            if w >= top - 1e-9:
                raise ParameterError(f"effect: kendall_w {w:g} is not reachable with means "
                                     f"of this shape (at most {top:.4g}: equal means stay "
                                     f"tied)")
            from scipy.optimize import brentq

            hi = 1.0
            while _population_w(shape * hi, sd, rho) < w:
                hi *= 2.0
            scale = brentq(lambda f: _population_w(shape * f, sd, rho) - w, 0.0, hi,
                           xtol=1e-14, rtol=1e-14)
            centre = means.mean() if means is not None else 100.0
            means = centre + shape * scale
        elif means is None:
            means = np.full(k, 100.0)
        return {"conditions": conds, "means": means, "sd": sd, "correlation": rho,
                "collisions": rates, "scale": scale, "given_means": self.means is not None,
                "target_w": None if self.kendall_w is None else float(self.kendall_w),
                "kendall_w": _population_w(means - means.mean(), sd, rho)}


def _population_w(means, sd: float, rho: float) -> float:
    """Population Kendall's W of normal times (see :class:`Effect`)."""
    from scipy.special import ndtr

    means = np.asarray(means, dtype=float)
    k = means.size
    s = sd * math.sqrt(2.0 * (1.0 - rho))
    diff = (means[:, None] - means[None, :]) / s
    prob = ndtr(diff)
    np.fill_diagonal(prob, 0.0)
    rho_j = 1.0 + prob.sum(axis=1)
    return float(12.0 * ((rho_j - (k + 1) / 2.0) ** 2).sum() / (k * (k * k - 1)))


# --------------------------------------------------------------------------------------------
# sources: blocks of (time, collisions) per condition, or an effect
# --------------------------------------------------------------------------------------------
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


def _effect_doc(e: dict) -> dict:
    return {"conditions": list(e["conditions"]), "means": [float(x) for x in e["means"]],
            "sd": e["sd"], "correlation": e["correlation"],
            "collisions": [float(x) for x in e["collisions"]],
            "kendall_w": e["kendall_w"]}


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
    import pandas as pd

    from .ingest import TrialTable, load_trials

    if isinstance(trials, pd.DataFrame):   # a long table in memory, validated as a file
        from .ingest import trials_from_frame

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


def _check_label(label: str, where: str) -> str:
    """A condition label given on the command line or in code: at most 200 characters
    (as in a data file), without control characters (a line break, a tab), and not starting
    like a spreadsheet formula (``= + - @``, unless a plain number: ingestion's rule)."""
    from ._text import visible
    from .ingest import _FORMULA_START, _PLAIN_NUMBER, MAX_LABEL

    if len(label) > MAX_LABEL:
        raise ParameterError(f"{where}: a label of {len(label):,} characters; labels are "
                             f"limited to {MAX_LABEL} characters")
    if label and label[0] in _FORMULA_START and not _PLAIN_NUMBER.match(label):
        raise ParameterError(f"{where}: the label '{visible(label[:40])}' starts with "
                             f"'{visible(label[0])}', which a spreadsheet opening the tables "
                             f"this program writes would run as a formula; rename it")
    if any(not ch.isprintable() for ch in label):
        raise ParameterError(f"{where}: the label '{visible(label)}' holds a control or "
                             f"invisible character")
    return label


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


# --------------------------------------------------------------------------------------------
# the decisions of a batch of studies (Monte Carlo chunks and enumerated compositions alike)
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
    from . import batch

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


# --------------------------------------------------------------------------------------------
# one Monte Carlo chunk of studies
# --------------------------------------------------------------------------------------------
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
    from . import batch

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


# --------------------------------------------------------------------------------------------
# exact power: every composition of the study, weighted by its probability
# --------------------------------------------------------------------------------------------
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
    """log P(composition) for the rows of ``d`` (see the module notes)."""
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
    from . import batch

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
    from . import batch

    if blocks is None:
        return None
    r2 = batch.ranks(_metric_values(blocks, metric, spec["alpha"]))
    if spec["null"]:
        V = sum(_n_arrangements(p) for p in np.unique(np.sort(r2, axis=1), axis=0))
    else:
        V = np.unique(r2, axis=0).shape[0]
    return _n_compositions(n, V)


# --------------------------------------------------------------------------------------------
# engines: rounds of chunks, in this process or on Dask
# --------------------------------------------------------------------------------------------
class _Local:
    label = "local (in-process)"

    def run(self, tasks, done_cb):
        for spec, key in tasks:
            done_cb(key, run_chunk(spec, self.data, *key))

    def start(self, data):
        self.data = data

    def close(self):
        pass


class _Dask:
    def __init__(self, *, workers, scheduler, processes, timeout):
        self.workers, self.scheduler = workers, scheduler
        self.processes, self.timeout = processes, timeout
        self.client = self.cluster = self.data = None
        self.label = (f"dask ({scheduler})" if scheduler else
                      f"dask LocalCluster ({workers} worker{'s' if workers > 1 else ''})")

    def start(self, data):
        from distributed import Client

        if self.scheduler:
            try:
                self.client = Client(self.scheduler, timeout=self.timeout)
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise ParameterError(f"scheduler: cannot reach the Dask scheduler at "
                                     f"{self.scheduler} ({type(exc).__name__}: "
                                     f"{str(exc).splitlines()[0] if str(exc) else ''})"
                                     ) from None
        else:
            self.cluster = local_cluster(self.workers, processes=self.processes)
            self.client = Client(self.cluster)
        self.data = self.client.scatter(data, broadcast=True)

    def run(self, tasks, done_cb):
        from distributed import as_completed

        futs = {self.client.submit(run_chunk, spec, self.data, *key, pure=False): key
                for spec, key in tasks}
        for fut in as_completed(futs):
            done_cb(futs[fut], fut.result())

    def close(self):
        try:
            if self.client is not None:
                self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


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


# --------------------------------------------------------------------------------------------
# checks and refusals
# --------------------------------------------------------------------------------------------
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
# the public function
# --------------------------------------------------------------------------------------------
def power(trials: TrialTable | str | Sequence[str] | None = None, *, pool=None, effect=None,
          participants: Sequence[int] = DEFAULT_PARTICIPANTS, studies: int = 2000,
          max_studies: int | None = None, alpha: float = 5.0, metrics="all", tests="all",
          level: float = 0.05, seed: int = 1, null: bool = False,
          p_adjust: str | None = "none", pairs=None, source_uncertainty: str | None = None,
          method: str = "auto", workers: int | None = None, scheduler: str | None = None,
          processes: bool = True, cache: str | os.PathLike | None = None,
          chunk_size: int = 250, pool_size: int = 200, timeout: float = 10.0,
          progress: Callable[[int, int], None] | None = None,
          log: Callable[[str], None] | None = None, pool_uncertainty: str | None = None,
          pool_draws: int = DEFAULT_POOL_DRAWS) -> PowerResult:
    """Power (or, with ``null=True``, size) of Friedman's and Conover's tests.

    Parameters
    ----------
    trials : TrialTable, long DataFrame, path or list of paths, optional
        A real study to resample (a DataFrame is read by :func:`~assistme_study.ingest.
        trials_from_frame`): each simulated study of ``n`` participants draws ``n``
        whole blocks (participants, all conditions) with replacement.
    pool : str, path or Pool, optional
        Simulated participant pool (``experienced``, ``impaired``, a pool file or a
        :class:`~assistme_study.sim.Pool`): a pool of ``pool_size`` participants is
        simulated and resampled (once per parameter draw, see ``pool_uncertainty``).
    effect : Effect, dict or str, optional
        An assumed effect instead of data (see :class:`Effect`).
    participants : sequence of int
        Sample sizes (each in [2, :data:`MAX_PARTICIPANTS`]).
    studies : int
        Monte Carlo studies per size in the first round (and the budget that decides
        whether a size is enumerated exactly, ``method="auto"``).
    max_studies : int, optional
        Cap of the Monte Carlo rounds per size (default ``max(100000, studies)``; at most
        :data:`MAX_STUDIES`). ``max_studies=studies`` turns the rounds off.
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
    source_uncertainty : 'none' or 'bayesian-bootstrap', optional
        How a resampled source stands for the population: ``bayesian-bootstrap`` (the
        default for ``trials``) draws Dirichlet(1, ..., 1) weights over the source's
        participants for every study, ``none`` (the default for ``pool``) resamples them
        with equal weights. Not applicable to ``effect``.
    method : 'auto', 'exact' or 'monte-carlo'
        ``auto``: enumerate a size exactly when it has at most ``studies`` compositions;
        ``exact`` for every size (up to :data:`MAX_COMPOSITIONS` compositions), or Monte
        Carlo for every size.
    workers, scheduler, processes :
        ``workers=N`` runs the chunks on a local Dask cluster of N workers (separate
        processes unless ``processes=False``; more than the machine's cores are capped, with
        a note); ``scheduler`` on an existing cluster (``tcp://HOST:PORT``).
    cache : path, optional
        Folder of finished chunks: a sweep run again (or resumed) reuses the chunks that
        verify.
    chunk_size : int
        Studies per chunk. Part of the random streams: the same seed and chunk size give the
        same numbers.
    pool_size : int
        Participants simulated for ``pool`` (per parameter draw; at most
        :data:`MAX_POOL_SIZE`).
    pool_uncertainty : 'calibration' or 'none', optional
        For a calibrated pool (one whose ``[calibration]`` table has a covariance):
        ``calibration`` (the default for ``pool``) draws the calibrated parameters
        ``pool_draws`` times from the calibration's uncertainty
        (:func:`assistme_study.sim.calibrate.draw_pool`: normal on the fitting scale with
        the fit's estimate and covariance, within its bounds), simulates ``pool_size``
        participants under each draw with the same seed (common random numbers: the draws
        differ by their parameters only) and runs one sweep per draw; the power is the mean
        over the draws, so it integrates over what the calibration did not pin down.
        ``none`` keeps the parameters at their estimates (one pool). A pool without
        calibration uncertainty is used as it is (said in the notes). Only for ``pool``.
    pool_draws : int
        Parameter draws for ``pool_uncertainty="calibration"`` (1 to
        :data:`MAX_POOL_DRAWS`); each simulates its own pool, so the time grows with it.
    timeout : float
        Seconds to wait for the Dask scheduler.
    progress : callable(done, total), optional
        Called after each finished chunk (``total``: the chunks planned so far).
    log : callable(message), optional
        Called once per size when it is finished, with a one-line summary.

    Returns
    -------
    PowerResult

    Raises
    ------
    ParameterError
        A parameter out of its range, or a sweep above the documented caps
        (:data:`MAX_PARTICIPANTS`, :data:`MAX_STUDIES`, :data:`MAX_WORK`,
        :data:`CHUNK_MEMORY`), refused before anything is allocated.

    Notes
    -----
    The chi-square and Iman-Davenport p-values are their asymptotic approximations; the
    exact p-value comes from each tie pattern's null distribution, built once and looked up
    (:func:`assistme_study.batch.exact_pvalues`, which names any Monte Carlo fallback). The
    interval is Wilson's 95% score interval on the rejection count; it covers the Monte Carlo
    error only. ``source_uncertainty`` covers how much the source's participants could
    differ from the population's, under the assumption that they are a sample of it; neither
    covers participants unlike any in the source.

    References
    ----------
    Rubin, D. B. (1981). The Bayesian bootstrap. *The Annals of Statistics*, 9(1), 130-134.

    Examples
    --------
    >>> import assistme_study as am
    >>> r = am.power("data/paper_trials_long.csv", participants=[4, 8], metrics="collisions",
    ...              tests="exact", source_uncertainty="none")
    >>> r.rows[["n", "method", "power"]].round(4).to_numpy().tolist()
    [[4, 'exact', 0.0078], [8, 'exact', 0.3975]]
    """
    args = dict(locals())
    sizes = _check_sizes(participants)
    studies = _check_studies(studies, "studies", sizes)
    if max_studies is None:
        max_studies = max(DEFAULT_MAX_STUDIES, studies)
    max_studies = _check_studies(max_studies, "max_studies", sizes)
    if max_studies < studies:
        raise ParameterError(f"max_studies must be >= studies ({studies:,}), got "
                             f"{max_studies:,}")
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
    chunk_size = _check_count(chunk_size, "chunk_size", 1, MAX_STUDIES)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    if method not in METHODS:
        raise ParameterError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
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
    given = [name for name, v in (("trials", trials), ("pool", pool), ("effect", effect))
             if v is not None]
    if len(given) != 1:
        raise ParameterError("give one source: trials (a real study to resample, --from "
                             "FILES), pool (simulated participants, --pool) or effect (an "
                             "assumed effect, --effect), got "
                             + (", ".join(given) if given else "none"))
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
    adaptive = not null and max_studies > studies
    if pool is not None:  # the caps at the least k and B, before a pool is simulated
        _check_budget(sizes, 2, studies, max_studies, chunk_size, len(mets), 2, least=True)
    if pool is not None and pool_uncertainty == "calibration":
        pobj = _load_pool(pool)
        if _has_uncertainty(pobj):
            return _power_over_draws(args, pobj, pool_draws)
        notes.append(f"pool uncertainty: the pool {_pool_name(pool)} carries no calibration "
                     f"uncertainty (no [calibration] covariance, or a zero one); its "
                     f"parameters are used as they are")
        pool, pool_uncertainty = pobj, "none"

    if kind == "effect":
        src = _effect_source(effect)
    elif pool is None:
        src = _trials_source(trials)
    else:
        src = _pool_source(pool, pool_size=pool_size, seed=seed)
    k = len(src.conditions)
    B = src.blocks.shape[0] if src.blocks is not None else 0
    _check_budget(sizes, k, studies, max_studies, chunk_size, len(mets), B)
    if "score" in mets:
        _check_score_range(src, a)
    if padj != "none" and "conover" not in tsts:
        notes.append(f"p_adjust {padj} adjusts Conover's pairwise p-values; the tests run "
                     f"({', '.join(tsts)}) have none, so it changes nothing")
    pr = _check_pairs(pairs, src.conditions)
    spec = {"seed": seed, "null": bool(null), "level": lvl, "alpha": a, "metrics": list(mets),
            "tests": list(tsts), "p_adjust": padj, "pairs": [tuple(p) for p in pr],
            "kind": kind, "source_uncertainty": source_uncertainty}

    plan = _plan(spec, src, sizes, mets, studies, method)
    cache_dir, base_key = None, None
    if cache is not None:
        if not isinstance(cache, str | os.PathLike) or not os.fspath(cache):
            raise ParameterError(f"cache must be a folder path, got {cache!r}")
        cache_dir = os.fspath(cache)
        if os.path.lexists(cache_dir) and not os.path.isdir(cache_dir):
            raise ParameterError(f"cache: {cache_dir} exists and is not a folder")
        base_key = hashlib.sha256(json.dumps(
            {"v": _CACHE_VERSION, "source": src.fingerprint,
             **{key: v for key, v in spec.items() if key != "metrics"}},
            sort_keys=True, default=list).encode()).hexdigest()
    engine = (_Local() if workers is None and not scheduler else
              _Dask(workers=workers, scheduler=scheduler, processes=processes,
                    timeout=timeout))
    sweep = _Sweep(spec, src, plan, sizes, mets, len(_columns(tsts, pr)), engine=engine,
                   targets=_round_targets(studies, max_studies, adaptive),
                   max_studies=max_studies, chunk_size=chunk_size, adaptive=adaptive,
                   cache_dir=cache_dir, base_key=base_key, progress=progress, log=log)
    sweep.run()
    frame = sweep.rows(_columns(tsts, pr))
    min_frame = _min_n_frame(frame, sizes)
    notes += _notes(src, mets, a, sweep.exact_method, null, source_uncertainty, frame, plan,
                    sweep.undecided, max_studies, studies, adaptive)
    notes += sweep.cache_notes()
    return PowerResult(rows=frame, min_n=min_frame, level=lvl, alpha=a, tests=tsts,
                       metrics=mets, participants=sizes, studies=studies, seed=seed,
                       engine=engine.label if sweep.state else "exact enumeration (no Monte "
                                                               "Carlo)",
                       null=bool(null), p_adjust=padj, source=src.label,
                       conditions=src.conditions, exact_method=sweep.exact_method,
                       notes=tuple(notes), source_uncertainty=source_uncertainty,
                       max_studies=max_studies,
                       effect=_effect_doc(src.effect) if src.effect is not None else None,
                       pool_uncertainty=pool_uncertainty)


# --------------------------------------------------------------------------------------------
# a calibrated pool: power integrated over its parameters' uncertainty
# --------------------------------------------------------------------------------------------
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


def _load_pool(pool):
    return _sim("load_pool")(pool)


def _has_uncertainty(pool) -> bool:
    cal = getattr(pool, "calibration", None) or {}
    cov = cal.get("covariance")
    return bool(cal.get("parameters")) and cov is not None and bool(
        np.any(np.asarray(cov, dtype=float) != 0))


def _drawn_parameters(pool) -> dict:
    """The calibrated parameters' values in ``pool`` (its first kind: a calibration sets
    every kind alike)."""
    traits = pool.kinds[0][2]
    return {name: float(traits[p["trait"]][p["field"]])
            for name, p in pool.calibration["parameters"].items()}


def _power_over_draws(args: dict, pool, draws: int) -> PowerResult:
    """:func:`power` once per parameter draw of a calibrated ``pool`` (stream ``d``:
    ``SeedSequence(seed, spawn_key=(0, d))``; every draw simulates its pool and resamples
    its studies with ``seed``), combined: the mean over the draws."""
    import pandas as pd

    from .sim.calibrate import draw_pool

    seed, log, progress = int(args["seed"]), args["log"], args["progress"]
    results, params = [], []
    for d in range(draws):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, d)))
        q = draw_pool(pool, rng)
        params.append({"draw": d, "parameters": _drawn_parameters(q)})
        if log is not None:
            log(f"power: pool draw {d + 1} of {draws}: " + ", ".join(
                f"{k} {v:.4g}" for k, v in params[-1]["parameters"].items()))
        sub_log = None if log is None else (lambda m, d=d: log(f"draw {d + 1}/{draws}: {m}"))
        results.append(power(**{**args, "pool": q, "pool_uncertainty": "none",
                                "log": sub_log, "progress": progress}))
    r0 = results[0]
    frames = [r.rows for r in results]
    key = ["n", "metric", "test", "pair"]
    for f in frames[1:]:  # pragma: no cover - one sweep layout for every draw
        if not f[key].equals(frames[0][key]):
            raise RuntimeError("pool draws gave different sweep layouts")
    p = np.stack([f["power"].to_numpy(float) for f in frames])          # (D, rows)
    out = frames[0][key].copy()
    all_exact = np.all(np.stack([f["method"].to_numpy() == "exact" for f in frames]), axis=0)
    all_mc = np.all(np.stack([f["method"].to_numpy() != "exact" for f in frames]), axis=0)
    out["method"] = np.where(all_exact, "exact", "monte-carlo")

    def total(col, where):
        x = np.stack([f[col].astype("Float64").fillna(0).to_numpy(float) for f in frames])
        return pd.array([int(v) if ok else None for v, ok in zip(x.sum(axis=0), where,
                                                                  strict=True)],
                        dtype="Int64")

    out["studies"] = total("studies", ~all_exact)
    out["rejections"] = total("rejections", all_mc)
    out["power"] = p.mean(axis=0)
    out["ci_low"] = np.mean([f["ci_low"].to_numpy(float) for f in frames], axis=0)
    out["ci_high"] = np.mean([f["ci_high"].to_numpy(float) for f in frames], axis=0)
    out["degenerate"] = total("degenerate", all_mc & frames[0]["degenerate"].notna()
                              .to_numpy())
    for col in ("degenerate_rate", "power_excluding_degenerate",
                "ci_low_excluding_degenerate", "ci_high_excluding_degenerate"):
        out[col] = np.mean([f[col].to_numpy(float) for f in frames], axis=0)
    comps = np.stack([f["compositions"].astype("Float64").fillna(0).to_numpy(float)
                      for f in frames]).max(axis=0)
    out["compositions"] = pd.array([int(c) if ok else None for c, ok in
                                    zip(comps, all_exact, strict=True)], dtype="Int64")
    out["power_draws_sd"] = p.std(axis=0, ddof=1) if draws > 1 else np.zeros(p.shape[1])
    out["power_draws_min"] = p.min(axis=0)
    out["power_draws_max"] = p.max(axis=0)
    out = out.reset_index(drop=True)
    draw_rows = pd.concat([f[key].assign(draw=d, power=f["power"].to_numpy(float),
                                          method=f["method"].to_numpy())
                           for d, f in enumerate(frames)], ignore_index=True)
    exact_method: dict = {}
    for r in results:
        for n, m_ in r.exact_method.items():
            _merge_method(exact_method, n, m_)
    notes = _draw_notes(results, params, pool, args, out)
    name = _pool_name(args["pool"])
    source = (f"simulated pool {name} ({int(args['pool_size'])} participants per draw, seed "
              f"{seed}), its calibrated parameters drawn {draws} times from the "
              f"calibration's uncertainty, resampled")
    return PowerResult(rows=out, min_n=_min_n_frame(out, r0.participants), level=r0.level,
                       alpha=r0.alpha, tests=r0.tests, metrics=r0.metrics,
                       participants=r0.participants, studies=r0.studies, seed=r0.seed,
                       engine=next((r.engine for r in results if r.engine.startswith(
                           ("local", "dask"))), r0.engine),
                       null=r0.null, p_adjust=r0.p_adjust, source=source,
                       conditions=r0.conditions, exact_method=exact_method,
                       notes=tuple(notes), source_uncertainty=r0.source_uncertainty,
                       max_studies=r0.max_studies, pool_uncertainty="calibration",
                       pool_draws=tuple(params), draw_rows=draw_rows)


def _draw_notes(results, params, pool, args, rows) -> list[str]:
    draws = len(results)
    names = list(params[0]["parameters"])
    spans = []
    for k in names:
        vals = [pp["parameters"][k] for pp in params]
        spans.append(f"{k} {min(vals):.4g}–{max(vals):.4g}")
    i = int(np.argmax(rows["power_draws_sd"].to_numpy(float)))
    r = rows.iloc[i]
    what = "size" if args["null"] else "power"
    out = [f"pool uncertainty (calibration): the pool's calibrated parameters were drawn "
           f"{draws} times from the calibration's normal approximation (estimate and "
           f"covariance on the fitting scale, within the fit's bounds): "
           + "; ".join(spans) + f". Each draw simulates {int(args['pool_size'])} participants "
           f"with the same seed and runs its own sweep; the {what} is the mean over the "
           f"draws and power_draws_sd/min/max its spread, which includes each draw's Monte "
           f"Carlo error (largest sd "
           f"{float(r['power_draws_sd']):.3f}: {r['metric']} {r['test']}"
           + (f" {r['pair']}" if r["pair"] else "") + f" at n = {int(r['n'])}); the interval "
           f"is the mean of the draws' intervals (Monte Carlo error only). It covers the "
           f"calibrated parameters' uncertainty, not the traits the calibration held fixed"]
    common = [n for n in results[0].notes if all(n in r.notes for r in results)]
    out += [n for n in common if not n.startswith("source uncertainty: none")]
    # the others, grouped by their opening (the same sentence with other numbers): the first
    # draw's wording, with how many draws said something of the kind
    groups: dict[str, list[tuple[int, str]]] = {}
    for d, res in enumerate(results):
        for n in res.notes:
            if n not in common:
                groups.setdefault(n[:40], []).append((d, n))
    for items in groups.values():
        m = len({d for d, _ in items})
        d0, n0 = items[0]
        if len({n for _, n in items}) == 1:
            out.append(f"in {m} of the {draws} draws: {n0}")
        else:
            out.append(f"in {m} of the {draws} draws (with other numbers; draw {d0 + 1}'s "
                       f"shown): {n0}")
    if any(n.startswith("source uncertainty: none") for n in common):
        out.append("source uncertainty: none within a draw; studies resample each draw's "
                   f"{int(args['pool_size'])} simulated participants with equal weights")
    return out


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


class _Sweep:
    """The work of one :func:`power` call: the exact enumerations, then the Monte Carlo
    rounds of each size (chunks from the cache where they verify, the others on the engine).
    A size's rounds depend only on its own earlier counts, so the numbers do not depend on
    the engine or on the order in which chunks finish; in-process the sizes run one after
    the other (a log line as each is finished), on Dask every open size's round at once."""

    def __init__(self, spec, src, plan, sizes, mets, n_cols, *, engine, targets,
                 max_studies, chunk_size, adaptive, cache_dir, base_key, progress, log):
        self.spec, self.src, self.plan, self.sizes, self.mets = spec, src, plan, sizes, mets
        self.n_cols, self.engine, self.targets = n_cols, engine, targets
        self.max_studies, self.chunk_size, self.adaptive = max_studies, chunk_size, adaptive
        self.cache_dir, self.base_key = cache_dir, base_key
        self.progress, self.log = progress, log
        self.data = src.effect if src.kind == "effect" else src.blocks
        self.exact: dict[tuple[int, str], dict] = {}
        self.counts: dict[int, np.ndarray] = {}
        self.done: dict[int, int] = {}
        self.exact_method: dict[int, str] = {}
        self.undecided: dict[int, bool] = {}
        self.bad = self.unstored = 0
        self.chunks_done = self.chunks_total = 0
        self.started = False
        # Monte Carlo sizes: the next round and the next chunk index
        self.state = {n: [0, 0] for n in sizes if self.mc_metrics(n)}

    def mc_metrics(self, n: int) -> list[str]:
        return [m for m in self.mets if self.plan[(n, m)][0] == "monte-carlo"]

    def chunk_spec(self, n: int) -> dict:
        return {**self.spec, "metrics": self.mc_metrics(n)}

    def run(self) -> None:
        try:
            if isinstance(self.engine, _Local):
                for n in self.sizes:
                    self._exact(n)
                    if n in self.state:
                        self._rounds([n])
                    else:
                        self._log(n)
            else:
                for n in self.sizes:
                    self._exact(n)
                    if n not in self.state:
                        self._log(n)
                self._rounds([n for n in self.sizes if n in self.state])
        finally:
            if self.started:
                self.engine.close()

    def _exact(self, n: int) -> None:
        for metric in self.mets:
            if self.plan[(n, metric)][0] == "exact":
                res = _exact_counts(self.spec, self.src.blocks, n, metric)
                self.exact[(n, metric)] = res
                if res["exact_method"]:
                    _merge_method(self.exact_method, n, res["exact_method"])

    def _plan_round(self, n: int) -> list[tuple[int, int, int]]:
        st = self.state[n]
        chunks = _chunks_between(n, st[1], self.done.get(n, 0), self.targets[st[0]],
                                 self.chunk_size)
        st[0] += 1
        st[1] += len(chunks)
        self.chunks_total += len(chunks)
        return chunks

    def _record(self, ch, res) -> None:
        n, _, m = ch
        arr = np.asarray(res["counts"], dtype=np.int64)
        self.counts[n] = arr if n not in self.counts else self.counts[n] + arr
        self.done[n] = self.done.get(n, 0) + m
        if res["exact_method"]:
            _merge_method(self.exact_method, n, res["exact_method"])
        self.chunks_done += 1
        if self.progress is not None:
            self.progress(self.chunks_done, self.chunks_total)

    def _finished(self, ch, res) -> None:
        if self.cache_dir is not None and not _cache_write(
                self.cache_dir, self.base_key, *ch, self.mc_metrics(ch[0]), res):
            self.unstored += 1
        self._record(ch, res)

    def _rounds(self, open_sizes: list[int]) -> None:
        while open_sizes:
            planned = [ch for n in open_sizes for ch in self._plan_round(n)]
            tasks = []
            for ch in planned:
                got = None
                if self.cache_dir is not None:
                    got, status = _cache_read(self.cache_dir, self.base_key, *ch,
                                              self.mc_metrics(ch[0]), self.n_cols)
                    self.bad += status == "bad"
                if got is not None:
                    self._record(ch, got)
                else:
                    tasks.append((self.chunk_spec(ch[0]), ch))
            if tasks:
                if not self.started:
                    self.engine.start(self.data)
                    self.started = True
                self.engine.run(tasks, self._finished)
            still = []
            for n in open_sizes:
                decided = _decided(self.counts[n], self.done[n])
                if self.state[n][0] < len(self.targets) and not decided:
                    still.append(n)
                else:
                    self.undecided[n] = self.adaptive and not decided
                    self._log(n)
            open_sizes = still

    def _log(self, n: int) -> None:
        if self.log is None:
            return
        parts = []
        ex = [m for m in self.mets if self.plan[(n, m)][0] == "exact"]
        if ex:
            comps = ", ".join(f"{self.plan[(n, m)][1]:,}" for m in ex)
            parts.append(f"exact for {', '.join(ex)} ({comps} compositions)")
        mc = self.mc_metrics(n)
        if mc:
            state = " (undecided at the cap)" if self.undecided.get(n) else ""
            parts.append(f"{self.done[n]:,} Monte Carlo studies for {', '.join(mc)}{state}")
        self.log(f"power: n = {n}: " + "; ".join(parts))

    def rows(self, cols) -> pd.DataFrame:
        import pandas as pd

        rows = []
        for n in self.sizes:
            mc = self.mc_metrics(n)
            for metric in self.mets:
                kind, comps = self.plan[(n, metric)]
                for ci, (test, pair) in enumerate(cols):
                    base = {"n": n, "metric": metric, "test": test, "pair": pair,
                            "method": kind}
                    # degenerate studies: counted for Iman-Davenport (decided by their exact
                    # p) and Conover (left out of the planning power); neither elsewhere
                    has_deg = test in ("iman-davenport", "conover")
                    has_excl = test == "conover"
                    if kind == "exact":
                        p, pe, dr = (float(x) for x in self.exact[(n, metric)]["probs"][ci])
                        pe = pe if has_excl else None
                        rows.append({**base, "studies": None, "rejections": None, "power": p,
                                     "ci_low": p, "ci_high": p, "degenerate": None,
                                     "degenerate_rate": dr if has_deg else None,
                                     "power_excluding_degenerate": pe,
                                     "ci_low_excluding_degenerate": pe,
                                     "ci_high_excluding_degenerate": pe,
                                     "compositions": comps})
                        continue
                    rej, rej_nd, deg = (int(x) for x in self.counts[n][mc.index(metric), ci])
                    N = self.done[n]
                    lo, hi = wilson_interval(rej, N)
                    lo2, hi2 = wilson_interval(rej_nd, N)
                    rows.append({**base, "studies": N, "rejections": rej, "power": rej / N,
                                 "ci_low": float(lo), "ci_high": float(hi),
                                 "degenerate": deg if has_deg else None,
                                 "degenerate_rate": deg / N if has_deg else None,
                                 "power_excluding_degenerate": rej_nd / N if has_excl else None,
                                 "ci_low_excluding_degenerate": float(lo2) if has_excl else None,
                                 "ci_high_excluding_degenerate": (float(hi2) if has_excl
                                                                  else None),
                                 "compositions": None})
        frame = pd.DataFrame(rows)
        for col in ("studies", "rejections", "degenerate", "compositions"):
            frame[col] = frame[col].astype("Int64")
        for col in ("degenerate_rate", "power_excluding_degenerate",
                    "ci_low_excluding_degenerate", "ci_high_excluding_degenerate"):
            frame[col] = frame[col].astype(float)
        return frame

    def cache_notes(self) -> list[str]:
        out = []
        if self.bad:
            many = self.bad != 1
            out.append(f"cache: {self.bad} chunk{'s' * many} in {self.cache_dir} did not "
                       f"verify (edited, corrupt or of other parameters) and "
                       f"{'were' if many else 'was'} recomputed")
        if self.unstored:
            out.append(f"cache: {self.unstored} chunk{'s' * (self.unstored != 1)} could not "
                       f"be stored in {self.cache_dir} (not writable there); the results "
                       f"are complete")
        return out


def _merge_method(store: dict, n: int, method: str) -> None:
    """Keep, per size, the exact test's method: ``exact`` unless some chunk fell back to Monte
    Carlo permutations (then the first such description in sorted order: independent of the
    order in which chunks finish)."""
    old = store.get(n)
    if old is None or old == "exact" or (method != "exact" and method < old):
        store[n] = method


# --------------------------------------------------------------------------------------------
# the smallest n, and how sure it is
# --------------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------------
# notes: sentences that hold for these inputs (each printed only when its condition does)
# --------------------------------------------------------------------------------------------
def _notes(src: _Source, metrics, alpha, exact_method, null, uncertainty, frame, plan,
           undecided, max_studies, studies, adaptive) -> list[str]:
    from . import batch

    out = []
    if src.blocks is not None and not null:
        for metric in metrics:
            v = _metric_values(src.blocks, metric, alpha)
            f = batch.friedman_batch(v[None], exact=False)
            if bool(f["perfect"][0]):
                out.append(f"{metric}: every participant of the source ranks the conditions "
                           f"identically, so every resampled study does too; the power "
                           f"describes a population in which nobody ranks them otherwise")
            elif bool(f["all_tied"][0]):
                out.append(f"{metric}: every source block is tied; no test can reject")
    if src.kind == "effect":
        e = src.effect
        if e["given_means"] and e["target_w"] is not None:
            shape = f"the given means' differences scaled by {e['scale']:.4g} so that "
        elif e["target_w"] is not None:
            step = float(np.diff(e["means"])[0])
            shape = f"equally spaced means ({step:.4g} s apart) so that "
        else:
            shape = ""
        out.append(f"effect: {shape}the population Kendall's W of the times is "
                   f"{e['kendall_w']:.3f} (expected ranks within a participant; the sample "
                   f"W of a small study is larger on average); collisions are independent of "
                   f"the times")
    elif uncertainty == "bayesian-bootstrap":
        B = src.blocks.shape[0]
        out.append(f"source uncertainty (Bayesian bootstrap): every simulated study first "
                   f"draws random Dirichlet(1, ..., 1) weights over the source's {B} "
                   f"participants, so the power averages over populations these {B} could "
                   f"have come from; this treats the {B} "
                   f"{'observed' if src.real else 'simulated'} participants as a sample "
                   f"of the population and does not cover participants unlike them")
    else:
        B = src.blocks.shape[0]
        what = "real" if src.real else "simulated"
        out.append(f"source uncertainty: none; studies resample the {B} {what} participants "
                   f"with equal weights, as if they were the population, so the intervals "
                   f"cover Monte Carlo error only")
    deg = frame[(frame["degenerate_rate"] > 0) & frame["test"].isin(["iman-davenport",
                                                                      "conover"])]
    for metric, g in deg.groupby("metric", sort=False):
        by_n = g.groupby("n", sort=True)["degenerate_rate"].max()
        if by_n.min() == by_n.max() and len(by_n) == len(frame["n"].unique()) > 1:
            where = f"{_pct(by_n.iloc[0])} at every n"
        else:
            where = ", ".join(f"{_pct(r)} at n = {n}" for n, r in by_n.items() if r > 0)
        said = []
        if (g["test"] == "iman-davenport").any():
            said.append("the Iman-Davenport F is infinite there, but W = 1 is the largest "
                        "statistic the ranks allow: such a study is decided by its exact "
                        "permutation p, A^(1-n) for A arrangements of its ranks (6^(1-n) "
                        "for three untied conditions)")
        if (g["test"] == "conover").any():
            said.append("Conover's t is infinite there (p = 0 from the zero variance, not "
                        "from evidence): power_excluding_degenerate counts them as no "
                        "rejection" + ("" if null else " and is what the smallest n uses; "
                                       "where counting them as rejections gives another "
                                       "answer, both are stated"))
        out.append(f"{metric}: the share of studies in which every participant ranks the "
                   f"conditions alike (Kendall's W = 1, zero rank variance) is {where}; "
                   + "; ".join(said))
    mc = sorted({n for (n, m_), (kind, _) in plan.items() if kind == "monte-carlo"})
    ex = {metric: [n for (n, m_), (kind, _) in sorted(plan.items())
                   if m_ == metric and kind == "exact"] for metric in metrics}
    if any(ex.values()):
        every = all(len(v) == len({n for n, _ in plan}) for v in ex.values())
        where = ("every size and metric" if every else
                 "; ".join(f"{metric} at n = {', '.join(map(str, v))}"
                           for metric, v in ex.items() if v))
        mcp = _mc_pvalue_sizes(frame, exact_method)
        if mcp:
            out.append(f"exact enumeration of every composition of the study: {where}"
                       + ("; Monte Carlo studies elsewhere" if mc else "")
                       + "; the compositions carry no Monte Carlo error, but "
                       + _mc_p_text(mcp))
        else:
            out.append(f"exact enumeration of every composition of the study (no Monte Carlo "
                       f"error): {where}" + ("; Monte Carlo studies elsewhere" if mc else ""))
    if adaptive and mc:
        grown = sorted(n for n in mc if frame.loc[(frame.n == n) & (frame.method ==
                                                  "monte-carlo"), "studies"].max() > studies)
        if grown:
            out.append(f"Monte Carlo studies were added (in seeded rounds, up to "
                       f"{max_studies:,}) until every interval lay on one side of 80% and "
                       f"90%, at n = {', '.join(map(str, grown))}")
        und = sorted(n for n, u in undecided.items() if u)
        if und:
            out.append(f"at n = {', '.join(map(str, und))} some interval still contains a "
                       f"target after {max_studies:,} studies (undecided)")
    mcx = {n: m_ for n, m_ in exact_method.items() if m_ != "exact"}
    if mcx:
        out.append("exact test: " + "; ".join(f"n = {n}: {m_}" for n, m_ in mcx.items()))
    return out


def _pct(r: float) -> str:
    """A share as a percentage with two significant digits (``5.2%``, ``0.0031%``)."""
    if r >= 1.0:
        return "100%"
    return f"{100 * r:.2g}%" if r < 0.1 else f"{100 * r:.1f}%"


# --------------------------------------------------------------------------------------------
# chunk cache: every chunk records the hash of its parameters and a checksum of its content
# --------------------------------------------------------------------------------------------
def _chunk_params(base_key: str, n: int, c: int, m: int, metrics) -> str:
    return hashlib.sha256(json.dumps({"base": base_key, "n": n, "chunk": c, "m": m,
                                      "metrics": list(metrics)}, sort_keys=True).encode()
                          ).hexdigest()


def _checksum(params: str, counts, method: str) -> str:
    body = json.dumps({"params": params, "counts": counts, "exact_method": method},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(body.encode()).hexdigest()


def _cache_path(cache: str, key: str, n: int, c: int, m: int) -> str:
    return os.path.join(cache, f"power-{key[:16]}-n{n}-c{c}-m{m}.json")


def _valid_counts(counts, n_metrics: int, n_cols: int, m: int) -> bool:
    if not isinstance(counts, list) or len(counts) != n_metrics:
        return False
    for row in counts:
        if not isinstance(row, list) or len(row) != n_cols:
            return False
        for cell in row:
            if not isinstance(cell, list) or len(cell) != 3:
                return False
            if any(type(x) is not int or not 0 <= x <= m for x in cell):
                return False
            rej, rej_nd, deg = cell
            if rej_nd > rej or rej - rej_nd > deg:
                return False
    return True


def _no_constants(name):
    raise ValueError(f"{name} is not a count")


def _cache_read(cache, key, n, c, m, metrics, n_cols):
    """``(result, status)``: status ``missing`` (no file), ``ok`` or ``bad`` (present but it
    does not verify; never raises)."""
    path = _cache_path(cache, key, n, c, m)
    try:
        flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0)
        fd = os.open(path, flags)
    except FileNotFoundError:
        return None, "missing"
    except OSError:
        return None, "bad"
    try:
        with os.fdopen(fd, "rb") as fh:
            import stat

            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                return None, "bad"
            raw = fh.read(_CHUNK_MAX_BYTES + 1)
        if len(raw) > _CHUNK_MAX_BYTES:
            return None, "bad"
        doc = json.loads(raw.decode("utf-8"), parse_constant=_no_constants)
    except (OSError, ValueError, RecursionError, UnicodeDecodeError):
        return None, "bad"
    params = _chunk_params(key, n, c, m, metrics)
    if (not isinstance(doc, dict) or doc.get("format") != _CHUNK_FORMAT
            or doc.get("params") != params or not isinstance(doc.get("exact_method"), str)
            or len(doc["exact_method"]) > 500
            or not _valid_counts(doc.get("counts"), len(metrics), n_cols, m)
            or doc.get("checksum") != _checksum(params, doc["counts"], doc["exact_method"])):
        return None, "bad"
    return {"counts": doc["counts"], "exact_method": doc["exact_method"]}, "ok"


def _cache_write(cache, key, n, c, m, metrics, res) -> bool:
    """Store a finished chunk (atomically; a link of its name is replaced, not followed);
    False when it cannot be stored (the run goes on: the cache is an optimisation)."""
    from ._io import write_text

    params = _chunk_params(key, n, c, m, metrics)
    doc = {"format": _CHUNK_FORMAT, "params": params, "n": n, "chunk": c, "studies": m,
           "metrics": list(metrics), "counts": res["counts"],
           "exact_method": res["exact_method"],
           "checksum": _checksum(params, res["counts"], res["exact_method"])}
    try:
        os.makedirs(cache, exist_ok=True)
        write_text(_cache_path(cache, key, n, c, m), json.dumps(doc) + "\n")
    except OSError:
        return False
    return True


# --------------------------------------------------------------------------------------------
# text output
# --------------------------------------------------------------------------------------------
def _mc_pvalue_sizes(rows, exact_method) -> list[int]:
    """The sizes at which an enumerated exact-test row's p-values came from Monte Carlo
    permutations (``exact_method`` not ``exact``): its power is not free of Monte Carlo
    error."""
    mc = {int(n) for n, m_ in exact_method.items() if m_ != "exact"}
    sel = (rows["method"] == "exact") & (rows["test"] == "exact")
    return sorted(n for n in {int(x) for x in rows.loc[sel, "n"]} if n in mc)


def _mc_p_text(sizes) -> str:
    return (f"the exact test's p-values are Monte Carlo permutation estimates at n = "
            f"{', '.join(map(str, sizes))}, so its power there carries their Monte Carlo "
            f"error")


def _what_ran(res: PowerResult) -> str:
    """How the rows were computed, as they were: exact enumeration, Monte Carlo, or both;
    enumerated exact-test rows whose p-values were Monte Carlo estimates are said."""
    exact = res.rows["method"] == "exact"
    mcp = _mc_pvalue_sizes(res.rows, res.exact_method)
    cap = (f", rounds up to {res.max_studies:,} studies" if res.max_studies > res.studies
           and not res.null else "")
    per = " and parameter draw" if res.pool_draws else ""
    mc = f"{res.studies:,} Monte Carlo studies per n{per}{cap}, engine {res.engine}"
    if exact.all():
        if mcp:
            return f"exact enumeration of every composition at every n; {_mc_p_text(mcp)}"
        return "exact enumeration of every composition at every n (no Monte Carlo)"
    if not exact.any():
        return mc
    where = ", ".join(str(n) for n in sorted(set(res.rows.loc[exact, "n"])))
    extra = f"; {_mc_p_text(mcp)}" if mcp else ""
    return f"exact enumeration at n = {where} (method exact){extra}; elsewhere {mc}"


def _side(x: float, t: float) -> int:
    """-1 / 0 / 1: ``x`` below, at (within 1e-12, the tolerance the smallest n uses) or
    above ``t``."""
    return 0 if abs(x - t) <= 1e-12 else (1 if x > t else -1)


def format_power(p: float, thresholds: Sequence[float] = TARGETS, digits: int = 3,
                 strip: bool = False) -> str:
    """A power (or size, interval end) printed so that it lies on the same side of every
    threshold as the value itself: ``digits`` decimals, more where rounding would reach or
    cross a threshold (0.8998 is ``0.8998``, never ``0.900`` beside a 90% target).

    ``strip``: trailing zeros dropped (``0.05``, ``1``). Within 1e-12 of a threshold a value
    counts as at it (as the smallest-n decision does).

    Examples
    --------
    >>> format_power(0.8998), format_power(0.61437), format_power(0.79951)
    ('0.8998', '0.614', '0.7995')
    >>> format_power(0.05004, thresholds=[0.05], digits=4, strip=True)
    '0.05004'
    """
    p = float(p)
    if not math.isfinite(p):
        return str(p)
    for d in range(digits, 13):
        text = f"{p:.{d}f}"
        if all(_side(float(text), t) == _side(p, t) for t in thresholds):
            break
    if strip and "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _wrap(line: str, width: int | None, indent: str = "  ") -> list[str]:
    """``line`` wrapped to ``width`` with a hanging indent (unwrapped without a width)."""
    if width is None or len(line) <= width:
        return [line]
    import textwrap

    return textwrap.wrap(line, width=width, subsequent_indent=indent,
                         break_long_words=True, break_on_hyphens=False) or [line]


def format_text(res: PowerResult, width: int | None = None) -> str:
    """Plain-text tables of a :class:`PowerResult` (the CLI's ``--format text``).

    ``width``: the line width to wrap the sentences to (the CLI gives ``COLUMNS`` or the
    terminal's); a table wider than it is printed one row per block instead. Labels from
    the data are shown with their control characters written out (``\\n``, ``\\t``).
    """
    from ._text import visible

    what = "size (rejection rate under H0)" if res.null else "power"
    out: list[str] = []
    out += _wrap(visible(f"Estimated {what}: {res.source}; conditions "
                         f"{', '.join(res.conditions)}"), width)
    out += _wrap(f"{_what_ran(res)}; level {res.level:g}; alpha {res.alpha:g} s per "
                 f"collision; p_adjust {res.p_adjust}; source uncertainty "
                 f"{res.source_uncertainty}"
                 + (f"; pool uncertainty calibration ({len(res.pool_draws)} draws)"
                    if res.pool_draws else "") + f"; seed {res.seed}", width)
    out.append("")
    spread = bool(res.pool_draws)
    word = what.split()[0]
    cells = []
    mcp = set(_mc_pvalue_sizes(res.rows, res.exact_method))
    marks = (res.level,) if res.null else TARGETS

    def pw_(x):
        return format_power(x, marks)

    for r in res.rows.itertuples(index=False):
        exact = r.method == "exact"
        enumerated = ("(enumerated; p by Monte Carlo)" if r.test == "exact" and r.n in mcp
                      else "(exact)")
        cells.append({
            "metric": r.metric, "test": r.test, "pair": visible(r.pair), "n": str(r.n),
            "method": r.method, "studies": "-" if exact else f"{int(r.studies):,}",
            word: pw_(r.power),
            "95% CI (Wilson)": enumerated if exact else f"[{pw_(r.ci_low)}, {pw_(r.ci_high)}]",
            "degenerate": (f"{r.degenerate_rate:.1%}" if r.test in ("iman-davenport",
                                                                    "conover") else "-"),
            "excl. deg.": (pw_(r.power_excluding_degenerate) if r.test == "conover"
                           else "-"),
            **({"sd(draws)": f"{r.power_draws_sd:.3f}"} if spread else {})})
    cols = list(cells[0]) if cells else []
    left = {"metric", "test", "pair", "method", "95% CI (Wilson)"}
    wid = {c: max(len(c), *(len(x[c]) for x in cells)) for c in cols}

    def fmt_row(d):
        return " ".join(d[c].ljust(wid[c]) if c in left else d[c].rjust(wid[c])
                        for c in cols).rstrip()

    head = fmt_row({c: c for c in cols})
    if width is None or len(head) <= width:
        out += [head, "-" * len(head), *(fmt_row(d) for d in cells)]
    else:  # too wide for the line: one block per row, never cut
        for d in cells:
            label = f"{d['metric']} {d['test']}" + (f" {d['pair']}" if d["pair"] else "")
            out += _wrap(f"{label}, n = {d['n']}: " + "; ".join(
                f"{c} {d[c]}" for c in cols if c not in ("metric", "test", "pair", "n")),
                width)
    if not res.null:
        conover = bool((res.min_n["test"] == "conover").any())
        out += [""] + _wrap("Smallest n reaching the target power" + (
            " (Conover: degenerate studies counted as no rejection):" if conover else ":"),
            width)
        for (metric, test, pair), g in res.min_n.groupby(["metric", "test", "pair"],
                                                         sort=False):
            parts = [f"{t:.0%}: {text}" for t, text in zip(g["target"], g["text"],
                                                           strict=True)]
            label = f"{metric} {test}" + (f" {visible(pair)}" if pair else "")
            out += _wrap(f"  {label}: " + "; ".join(parts), width, indent="    ")
    for note in res.notes:
        out += _wrap(f"note: {visible(note)}", width)
    return "\n".join(out)


# ``assistme_study.power`` is both this module and the function :func:`power` (``am.power(...)``).
# Importing the submodule makes the package attribute the module, so the module is callable
# too: whichever of the two ``am.power`` is, calling it runs :func:`power`.
class _CallableModule(__import__("types").ModuleType):
    def __call__(self, *args, **kwargs) -> PowerResult:
        return power(*args, **kwargs)


__import__("sys").modules[__name__].__class__ = _CallableModule
