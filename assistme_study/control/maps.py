"""One driver's pair of cost maps, solved or read from the cache of grid-converged maps.

**Cache folder.** ``$ASSISTME_STUDY_CACHE`` if set, else ``$XDG_CACHE_HOME/assistme_study``,
else ``~/.cache/assistme_study``; maps live in its ``maps/`` sub-folder, one ``.npz`` per map
pair, written atomically. A file that cannot be read or whose key does not match is solved
again and replaced; a folder that cannot be written only means the maps are not kept.
Why the default controller uses grid-converged maps: :mod:`.converged`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from .profiles import PlantParams

__all__ = [
    "MapPair",
    "CONVERGED_REFINE",
    "CACHE_ENV",
    "cache_dir",
    "converged_maps",
]

#: Grid refinement of the default maps (x_A within 1 cm of r = 16 at the default threshold).
CONVERGED_REFINE = 8
#: Environment variable that overrides the cache folder.
CACHE_ENV = "ASSISTME_STUDY_CACHE"
#: Format of the cached files (part of the key).
_FORMAT = 1


@dataclass(frozen=True)
class MapPair:
    """One driver's cost maps without and with penalty on a common ``(v, x)`` grid.

    Parameters
    ----------
    x : ndarray, shape (n_x,)
        Increasing distance grid (m); the obstacle and the terminal state are at ``x[-1]``.
    v : ndarray, shape (n_v,)
        Increasing speed grid (m/s) containing 0.
    J_nopen, J_pen : ndarray, shape (n_v, n_x)
        Expected cost (s) without / with penalty; NaN where the solver excluded a state.
    beta : float
        The penalty factor of ``J_pen`` (the paper's beta, default 10).
    plant : PlantParams
        Model parameters (for ``dt``, ``v_max`` and the closed loop).
    driver : str
        Name of the driver model, for labels.
    """

    x: np.ndarray
    v: np.ndarray
    J_nopen: np.ndarray
    J_pen: np.ndarray
    beta: float
    plant: PlantParams
    driver: str = "custom"

    def __post_init__(self) -> None:
        x = np.asarray(self.x, dtype=float)
        v = np.asarray(self.v, dtype=float)
        j0 = np.asarray(self.J_nopen, dtype=float)
        j1 = np.asarray(self.J_pen, dtype=float)
        if x.ndim != 1 or x.size < 3 or np.any(np.diff(x) <= 0):
            raise ParameterError("x must be an increasing 1-D grid of at least 3 points")
        if v.ndim != 1 or v.size < 3 or np.any(np.diff(v) <= 0):
            raise ParameterError("v must be an increasing 1-D grid of at least 3 points")
        if not (v[0] < 0 < v[-1]) or np.min(np.abs(v)) > 1e-9 * np.ptp(v):
            raise ParameterError("v must contain 0 and speeds of both signs")
        for name, arr in (("J_nopen", j0), ("J_pen", j1)):
            if arr.shape != (v.size, x.size):
                raise ParameterError(
                    f"{name} must have shape (n_v, n_x) = {(v.size, x.size)}, got {arr.shape}"
                )
        if not math.isfinite(self.beta) or self.beta < 1:
            raise ParameterError(f"beta must be >= 1, got {self.beta!r}")
        for name, arr in (("x", x), ("v", v), ("J_nopen", j0), ("J_pen", j1)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def i_v0(self) -> int:
        """Row index of ``v = 0``."""
        return int(np.argmin(np.abs(self.v)))

    @classmethod
    def from_costmaps(cls, no_penalty: Any, penalty: Any, *, beta: float | None = None) -> MapPair:
        """Build from two solver ``CostMap`` objects of the same driver and grid.

        ``beta`` defaults to the penalty map's ``beta`` attribute (or 10 if it has none).
        """
        if not np.array_equal(no_penalty.x, penalty.x) or not np.array_equal(
            no_penalty.v, penalty.v
        ):
            raise ParameterError("the two cost maps must share the same x and v grids")
        if beta is None:
            beta = float(getattr(penalty, "beta", 10.0))
        drv = getattr(penalty, "driver", "custom")
        name = drv if isinstance(drv, str) else str(getattr(drv, "name", "custom"))
        return cls(
            x=np.asarray(no_penalty.x, dtype=float),
            v=np.asarray(no_penalty.v, dtype=float),
            J_nopen=np.asarray(no_penalty.J, dtype=float),
            J_pen=np.asarray(penalty.J, dtype=float),
            beta=float(beta),
            plant=PlantParams.from_costmap(no_penalty),
            driver=name,
        )

    @classmethod
    def from_solver(
        cls, driver: Any = "naughty", *, beta: float = 10.0, **solve_kw: Any
    ) -> MapPair:
        """Solve both maps of ``driver`` with :func:`assistme_study.solver.solve` and pair them."""
        from ..solver import solve

        j0 = solve(driver=driver, penalty=False, beta=beta, **solve_kw)
        j1 = solve(driver=driver, penalty=True, beta=beta, **solve_kw)
        return cls.from_costmaps(j0, j1, beta=beta)

    @classmethod
    def converged(cls, driver: Any = "naughty", **kw: Any) -> MapPair:
        """Grid-converged maps, solved once and cached
        (:func:`converged_maps`)."""
        return converged_maps(driver, **kw)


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
