r"""Grid-converged maps (solved once, cached), a continuous A, and the default threshold.

**Why.** On the paper's grid (r = 1) the map-derived A is a property of the grid, not of the
chair: at tau = 7 s, x_A is 2.17 / 0.88 / 0.28 / 0.21 m at r = 1 / 2 / 4 / 8, while the
feasibility edge x_F converges (about 2.5 m). The default ASC is therefore built from maps
solved at :data:`CONVERGED_REFINE` (about 2 s for both maps of one driver), solved once and
kept in the user's cache folder, keyed by every parameter that changes them.

**Cache folder.** ``$ASSISTME_STUDY_CACHE`` if set, else ``$XDG_CACHE_HOME/assistme_study``,
else ``~/.cache/assistme_study``; maps live in its ``maps/`` sub-folder, one ``.npz`` per map
pair, written atomically. A file that cannot be read or whose key does not match is solved
again and replaced; a folder that cannot be written only means the maps are not kept.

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

import hashlib
import json
import math
import os
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from .regions import FEASIBLE, MapPair, PlantParams

__all__ = [
    "CONVERGED_REFINE",
    "CACHE_ENV",
    "cache_dir",
    "converged_maps",
    "continuous_x_A",
    "top_row_curve",
    "default_threshold",
]

#: Grid refinement of the default maps (x_A within 1 cm of r = 16 at the default threshold).
CONVERGED_REFINE = 8
#: Environment variable that overrides the cache folder.
CACHE_ENV = "ASSISTME_STUDY_CACHE"
#: Format of the cached files (part of the key).
_FORMAT = 1


def cache_dir() -> Path:
    """The cache folder (see the module docstring); not created here."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "assistme_study"


def _key(driver, params, beta: float, refine: int, terminal: str) -> tuple[str, str]:
    from ..solver.drivers import driver_model

    m = driver_model(driver)
    doc = {"format": _FORMAT, "driver": m.name,
           "values": [float(v) for v in m.values],
           "probabilities": [float(p) for p in m.probabilities],
           "params": asdict(params), "beta": float(beta), "refine": int(refine),
           "terminal": str(terminal)}
    text = json.dumps(doc, sort_keys=True)
    return m.name, hashlib.sha256(text.encode()).hexdigest()


def converged_maps(driver="naughty", *, refine: int = CONVERGED_REFINE, params=None,
                   beta: float = 10.0, terminal: str = "cell", cache: bool = True) -> MapPair:
    """Both maps of ``driver`` at grid refinement ``refine``, from the cache when solved before.

    Parameters
    ----------
    driver : str or DriverModel
    refine : int
        Grid refinement (default :data:`CONVERGED_REFINE`).
    params : WheelchairParams, optional
        The vehicle (default: the paper's).
    beta : float
        Penalty factor.
    terminal : str
        Terminal set of the solver.
    cache : bool
        Read and write the cache folder (False: always solve).

    Returns
    -------
    MapPair
    """
    from ..solver.params import WheelchairParams

    if isinstance(refine, bool) or not isinstance(refine, int | np.integer) or refine < 1:
        raise ParameterError(f"refine must be an integer >= 1, got {refine!r}")
    params = WheelchairParams() if params is None else params
    name, key = _key(driver, params, beta, int(refine), terminal)
    path = cache_dir() / "maps" / f"{_safe(name)}-r{int(refine)}-{key[:20]}.npz"
    if cache:
        got = _read(path, key)
        if got is not None:
            return got
    maps = MapPair.from_solver(driver, beta=beta, refine=int(refine), params=params,
                               terminal=terminal)
    if cache:
        _write(path, key, maps)
    return maps


def _safe(name: str) -> str:
    keep = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
    return keep[:40] or "driver"


def _read(path: Path, key: str) -> MapPair | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return None
            plant = PlantParams(**{k: float(z[f"plant_{k}"]) for k in (
                "sigma1", "sigma2", "dt", "x_lo", "x_hi", "v_lo", "v_hi", "v_max")})
            return MapPair(x=z["x"], v=z["v"], J_nopen=z["J_nopen"], J_pen=z["J_pen"],
                           beta=float(z["beta"]), plant=plant, driver=str(z["driver"]))
    except (OSError, KeyError, ValueError, TypeError):
        return None


def _write(path: Path, key: str, maps: MapPair) -> None:
    from .._io import atomic_path

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, key=np.array(key), x=maps.x, v=maps.v, J_nopen=maps.J_nopen,
                     J_pen=maps.J_pen, beta=np.array(maps.beta), driver=np.array(maps.driver),
                     **{f"plant_{k}": np.array(getattr(maps.plant, k)) for k in (
                         "sigma1", "sigma2", "dt", "x_lo", "x_hi", "v_lo", "v_hi", "v_max")})
    except OSError:
        pass  # a cache that cannot be written only means solving again next time


# ----------------------------------------------------------------------------- continuous A


def top_row_curve(maps: MapPair, areas=None) -> tuple[np.ndarray, np.ndarray]:
    """Knots ``(x, J)`` of the continuous top-speed curve of the module docstring
    (``x`` increasing, ``J`` strictly decreasing)."""
    from .regions import safety_areas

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
    from .certified import certify_boundary

    brake = certify_boundary(None, profile=profile, timing=timing, speed_sensor=None,
                             range_sensor=None)
    s_b = brake.delta_s
    kx, kj = top_row_curve(maps, areas)
    if kx.size == 0:
        raise ParameterError("the maps have no feasible state on the top speed row")
    x_C = float(maps.x[-1])
    tau = float(np.interp(x_C - s_b, kx, kj))
    return tau, float(s_b)
