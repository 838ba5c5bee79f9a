"""Argument checks and exact power-of-two scaling shared by the statistics modules.

At the bottom of :mod:`assistme_study.stats` with :mod:`.ranks`: every other module of the
package may import from here; this module imports nothing of the package.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError


def check_seed(seed) -> int | None:
    """Validate a seed once, for the exact and the Monte Carlo paths alike.

    ``None`` (fresh entropy) or an integer >= 0; anything else is a :class:`ParameterError`
    naming ``seed``.
    """
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ParameterError(f"seed must be a non-negative integer or None, got {seed!r}")
    if seed < 0:
        raise ParameterError(f"seed must be a non-negative integer or None, got {seed!r}")
    return int(seed)


def _check_frame(data, func: str):
    """The public functions take a long pandas DataFrame; say so when given anything else."""
    import pandas as pd

    if not isinstance(data, pd.DataFrame):
        raise ParameterError(f"{func}: data must be a long pandas DataFrame (one row per "
                             f"subject x condition), got {type(data).__name__}")
    return data


def _check_str(value, name: str) -> str:
    if not isinstance(value, str):
        raise ParameterError(f"{name} must be a column name (str), got {value!r}")
    return value


def _check_positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ParameterError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _pow2(maxabs: float) -> float:
    """A power of two near ``maxabs`` (1 for 0 or non-finite): dividing by it is exact, so
    scaled statistics round exactly as unscaled ones, without overflow near 1e308."""
    if not (maxabs > 0 and math.isfinite(maxabs)):
        return 1.0
    return math.ldexp(1.0, math.frexp(maxabs)[1] - 1)     # maxabs / s in [1, 2)


def _unit(x: np.ndarray) -> tuple[np.ndarray, float]:
    """``(x / s, s)`` with ``s`` the power of two at or below max|x| (see :func:`_pow2`)."""
    sc = _pow2(float(np.max(np.abs(x)))) if x.size else 1.0
    return x / sc, sc


def _unique_apply(fn, x: np.ndarray) -> np.ndarray:
    """``fn`` evaluated once per distinct value of ``x`` (rank statistics repeat a lot)."""
    x = np.asarray(x, dtype=float)
    if x.size < 64:
        return np.asarray(fn(x), dtype=float)
    u, inv = np.unique(x, return_inverse=True)
    return np.asarray(fn(u), dtype=float)[inv.reshape(x.shape)]
