"""Constants, caps and small helpers every module of :mod:`assistme_study.planning` shares.

It imports nothing of the package, so each planning module can stand on it.
"""

from __future__ import annotations

import numpy as np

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
#: Bytes per participant x condition of a chunk's working arrays (peak measured with
#: tracemalloc, every test and metric, n = 2000: at most 71; rounded up).
_BYTES_PER_CELL = 100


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


def _pct(r: float) -> str:
    """A share as a percentage with two significant digits (``5.2%``, ``0.0031%``)."""
    if r >= 1.0:
        return "100%"
    return f"{100 * r:.2g}%" if r < 0.1 else f"{100 * r:.1f}%"


def _merge_method(store: dict, n: int, method: str) -> None:
    """Keep, per size, the exact test's method: ``exact`` unless some chunk fell back to Monte
    Carlo permutations (then the first such description in sorted order: independent of the
    order in which chunks finish)."""
    old = store.get(n)
    if old is None or old == "exact" or (method != "exact" and method < old):
        store[n] = method
