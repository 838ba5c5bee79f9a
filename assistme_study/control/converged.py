r"""Grid-converged maps (solved once, cached), a continuous A, and the default threshold.

**Why.** On the paper's grid (r = 1) the map-derived A is a property of the grid, not of the
chair: at tau = 7 s, x_A is 2.17 / 0.88 / 0.28 / 0.21 m at r = 1 / 2 / 4 / 8, while the
feasibility edge x_F converges (about 2.5 m). The default ASC is therefore built from maps
solved at :data:`CONVERGED_REFINE` (about 2 s for both maps of one driver), solved once and
kept in the user's cache folder, keyed by every parameter that changes them.

**Cache folder**: :mod:`.maps` (:func:`converged_maps` and :func:`cache_dir` live there and
are importable from here as well).

**A continuous in tau** (:func:`continuous_x_A`). The top speed row of J is a staircase on any
grid (successors snap to grid points: on the paper's grid J drops 0.28 s every ~15 cells), so
the first column where the row falls below tau jumps when tau passes a step. Instead, the
row (feasible states only, at the profile's top speed: bilinear in ``v``, held at the top grid
row above it) is replaced by its non-increasing envelope ``E(x) = max_{x' >= x} J(x')``, each
plateau of ``E`` by one knot at its centre, and A is where the piecewise-linear curve through
these knots equals tau: strictly monotone and continuous in tau.

**The default threshold** (:func:`default_threshold`): tau is the value of that curve at the
depth where the chair's braking envelope reaches its top speed (the largest admissible boundary
with no upper limit, :func:`~assistme_study.control.certified.certify_boundary`), i.e. A is put
where a chair at top speed has to start braking. A larger tau assists earlier than the chair
needs; a smaller one puts A where the chair can no longer brake, and the certified boundary then
follows the braking envelope, not the maps.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from .certified import certify_boundary
from .maps import CACHE_ENV, CONVERGED_REFINE, MapPair, cache_dir, converged_maps
from .regions import FEASIBLE, safety_areas

__all__ = [
    "CONVERGED_REFINE",
    "CACHE_ENV",
    "cache_dir",
    "converged_maps",
    "continuous_x_A",
    "top_row_curve",
    "default_threshold",
]

# ----------------------------------------------------------------------------- continuous A


def top_row_curve(maps: MapPair, areas=None) -> tuple[np.ndarray, np.ndarray]:
    """Knots ``(x, J)`` of the continuous top-speed curve of the module docstring
    (``x`` increasing, ``J`` strictly decreasing)."""
    areas = safety_areas(maps) if areas is None else areas
    v = maps.v
    v_top = min(float(maps.plant.v_max), float(v[-1]))
    j0 = np.where(areas.label == FEASIBLE, maps.J_nopen, np.nan)
    # bilinear in v between the two rows around v_top (held at the top row above it)
    i = int(np.clip(np.searchsorted(v, v_top) - 1, 0, v.size - 2))
    w = (v_top - v[i]) / (v[i + 1] - v[i])
    row = (1 - w) * j0[i] + w * j0[i + 1] if w < 1 else j0[i + 1]
    ok = np.isfinite(row)
    x, r = maps.x[ok], row[ok]
    if x.size == 0:
        return np.array([]), np.array([])
    env = np.maximum.accumulate(r[::-1])[::-1]  # non-increasing envelope
    # one knot per plateau, at its centre
    starts = np.r_[0, np.flatnonzero(np.diff(env) != 0) + 1]
    ends = np.r_[starts[1:] - 1, env.size - 1]
    kx = 0.5 * (x[starts] + x[ends])
    kj = env[starts]
    return kx, kj


def continuous_x_A(maps: MapPair, tau: float, areas=None) -> float:
    """Where the continuous top-speed curve equals ``tau`` (NaN if tau is outside its range).

    Examples
    --------
    >>> from assistme_study.control import MapPair
    >>> m = MapPair.from_solver("naughty")
    >>> round(continuous_x_A(m, 7.0), 3), round(continuous_x_A(m, 7.05), 3)
    (2.158, 2.024)
    """
    kx, kj = top_row_curve(maps, areas)
    tau = float(tau)
    if kx.size == 0 or not (kj[-1] <= tau <= kj[0]):
        return math.nan
    if kx.size == 1:
        return float(kx[0])
    # kj decreasing: interpolate x against J on the reversed arrays
    return float(np.interp(tau, kj[::-1], kx[::-1]))


def default_threshold(maps: MapPair, *, profile=None, timing=None, areas=None) -> tuple[float,
                                                                                        float]:
    """``(tau, s_brake)``: the threshold of the module docstring's rule and the braking depth.

    ``tau`` is clipped to the curve's range (A at its ends) when the braking depth lies beyond
    it.
    """
    brake = certify_boundary(None, profile=profile, timing=timing, speed_sensor=None,
                             range_sensor=None)
    s_b = brake.delta_s
    kx, kj = top_row_curve(maps, areas)
    if kx.size == 0:
        raise ParameterError("the maps have no feasible state on the top speed row")
    x_C = float(maps.x[-1])
    tau = float(np.interp(x_C - s_b, kx, kj))
    return tau, float(s_b)
