"""Range-sensor handling (safety-critical): validity, last-valid hold, nearest distance.

Readings outside ``[range_min, range_max]`` (0.040 m and 2.838 m for the wheelchair's
ultrasonic sensors; from :class:`assistme_study.solver.params.WheelchairParams`), and
non-finite readings, are invalid. An invalid reading is replaced by the last valid reading of
the same sensor (as in the authors' node). A sensor that has never been valid is unknown
(NaN); when every sensor is unknown the controller's fallback applies (see
:mod:`assistme_study.control.controllers`).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from ..solver.params import WheelchairParams

__all__ = [
    "RANGE_MIN",
    "RANGE_MAX",
    "valid_ranges",
    "hold_last_valid",
    "nearest_distance",
    "RangeHold",
]

_P = WheelchairParams()
#: Minimum valid range reading (m).
RANGE_MIN = float(_P.range_min)
#: Maximum valid range reading (m).
RANGE_MAX = float(_P.range_max)


def _check_limits(r_min: float, r_max: float) -> None:
    if not (math.isfinite(r_min) and math.isfinite(r_max) and 0 <= r_min < r_max):
        raise ParameterError(f"need 0 <= r_min < r_max, got r_min={r_min!r}, r_max={r_max!r}")


def valid_ranges(readings, *, r_min: float = RANGE_MIN, r_max: float = RANGE_MAX) -> np.ndarray:
    """Boolean mask of valid readings (finite and within ``[r_min, r_max]``).

    Examples
    --------
    >>> valid_ranges([0.01, 0.04, 1.0, 2.838, 3.0, float("nan")]).tolist()
    [False, True, True, True, False, False]
    """
    _check_limits(r_min, r_max)
    r = np.asarray(readings, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.isfinite(r) & (r >= r_min) & (r <= r_max)


def hold_last_valid(
    readings, *, r_min: float = RANGE_MIN, r_max: float = RANGE_MAX, initial=None
) -> np.ndarray:
    """Replace invalid readings by the last valid one of the same sensor (vectorised).

    Parameters
    ----------
    readings : array_like, shape (n_steps,) or (n_steps, n_sensors)
        Time along axis 0.
    initial : array_like, optional
        Last valid readings before the first step (NaN = none).

    Returns
    -------
    ndarray of the same shape; NaN where a sensor has not yet had a valid reading.

    Examples
    --------
    >>> hold_last_valid([5.0, 1.0, 0.0, 3.0, 0.5]).tolist()
    [nan, 1.0, 1.0, 1.0, 0.5]
    """
    r = np.asarray(readings, dtype=float)
    squeeze = r.ndim == 1
    r2 = r.reshape(r.shape[0], -1)
    ok = valid_ranges(r2, r_min=r_min, r_max=r_max)
    n_steps, n_s = r2.shape
    if initial is None:
        init = np.full(n_s, np.nan)
    else:
        init = np.broadcast_to(np.asarray(initial, dtype=float), (n_s,))
    stacked = np.vstack([init[None, :], np.where(ok, r2, np.nan)])
    okx = np.vstack([np.isfinite(init)[None, :], ok])
    idx = np.where(okx, np.arange(n_steps + 1)[:, None], 0)
    np.maximum.accumulate(idx, axis=0, out=idx)
    out = stacked[idx, np.arange(n_s)[None, :]][1:]
    return out.reshape(n_steps) if squeeze else out


def nearest_distance(held, axis: int = -1) -> np.ndarray:
    """Smallest known reading along ``axis`` (NaN where no sensor is known), warning-free."""
    h = np.asarray(held, dtype=float)
    known = np.isfinite(h)
    m = np.min(np.where(known, h, np.inf), axis=axis)
    return np.where(np.any(known, axis=axis), m, np.nan)


class RangeHold:
    """Stateful last-valid hold for ``n_sensors`` sensors, one sample at a time.

    This is the only mutable object of the controller package: it holds the sensors' memory.

    Examples
    --------
    >>> h = RangeHold(2)
    >>> h.update([1.0, 9.0]).tolist(), h.update([0.0, 2.0]).tolist()
    ([1.0, nan], [1.0, 2.0])
    """

    def __init__(self, n_sensors: int, *, r_min: float = RANGE_MIN, r_max: float = RANGE_MAX):
        if int(n_sensors) < 1:
            raise ParameterError(f"n_sensors must be >= 1, got {n_sensors!r}")
        _check_limits(r_min, r_max)
        self.r_min, self.r_max = float(r_min), float(r_max)
        self._held = np.full(int(n_sensors), np.nan)

    def reset(self) -> None:
        """Forget every reading."""
        self._held[:] = np.nan

    def update(self, readings) -> np.ndarray:
        """Take one sample of readings, return the held readings (a copy)."""
        r = np.asarray(readings, dtype=float).reshape(-1)
        if r.size != self._held.size:
            raise ParameterError(f"expected {self._held.size} readings, got {r.size}")
        ok = valid_ranges(r, r_min=self.r_min, r_max=self.r_max)
        self._held[ok] = r[ok]
        return self._held.copy()

    def nearest(self) -> float:
        """Nearest held reading (NaN if none known)."""
        return float(nearest_distance(self._held))
