"""Stochastic driver models: discrete distributions of the driver's demand v_d (spec §4)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError

__all__ = ["DriverModel", "DRIVERS", "driver_model"]

_PROB_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class DriverModel:
    """A discrete distribution of the driver's speed demand v_d (m/s).

    Parameters
    ----------
    name : str
        Label used in file names and tables.
    values : sequence of float
        Support of v_d (finite, m/s). Duplicates are merged.
    probabilities : sequence of float
        Probabilities (>= 0, summing to 1 within 1e-9; renormalised exactly).
    spans_controls : bool, default False
        True for a driver defined as "uniform over the whole control grid" (the blind
        driver): when its support is refined it becomes uniform over the refined
        control grid.

    Raises
    ------
    ParameterError
        Naming ``values`` or ``probabilities`` when they are empty, of different
        lengths, not finite, negative or not summing to 1.

    Examples
    --------
    >>> d = DriverModel("cautious", [0.0, 0.15], [0.7, 0.3])
    >>> d.mean
    0.045
    """

    name: str
    values: np.ndarray = field()
    probabilities: np.ndarray = field()
    spans_controls: bool = False

    def __post_init__(self) -> None:
        vals = _as_vector(self.values, "values")
        probs = _as_vector(self.probabilities, "probabilities")
        if vals.size != probs.size:
            raise ParameterError(
                f"values and probabilities must have the same length, got {vals.size} "
                f"and {probs.size}"
            )
        if np.any(probs < 0):
            raise ParameterError(f"probabilities must be >= 0, got {probs.tolist()}")
        total = float(probs.sum())
        if abs(total - 1.0) > _PROB_TOL:
            raise ParameterError(f"probabilities must sum to 1, got sum {total!r}")
        keep = probs > 0
        vals, probs = vals[keep], probs[keep]
        order = np.argsort(vals, kind="stable")
        vals, probs = vals[order], probs[order]
        uniq, inv = np.unique(vals, return_inverse=True)
        merged = np.bincount(inv, weights=probs)
        merged = merged / merged.sum()
        uniq.setflags(write=False)
        merged.setflags(write=False)
        object.__setattr__(self, "values", uniq)
        object.__setattr__(self, "probabilities", merged)
        if not isinstance(self.name, str) or not self.name:
            raise ParameterError(f"name must be a non-empty string, got {self.name!r}")

    @property
    def mean(self) -> float:
        """Expected demand E[v_d] (m/s)."""
        return float(np.round(self.values @ self.probabilities, 15))

    def refined(self, grid) -> DriverModel:
        """Return the driver with its support refined onto ``grid``'s demand step Δw = Δu.

        A control-spanning driver (blind) becomes uniform over ``grid.u``. Any other
        driver's probability mass function is interpolated piecewise-linearly between its
        support points onto the lattice ``k·Δu`` inside [min(values), max(values)] (plus
        the original support points) and renormalised: the uniform expert becomes uniform
        on the finer points of [0.15, 0.30]; the naughty child's 0.2 → 0.8 becomes a ramp.
        A one-point driver is unchanged. At refinement 1 the named drivers are unchanged.
        """
        if self.spans_controls:
            n = grid.u.size
            return DriverModel(self.name, np.array(grid.u), np.full(n, 1.0 / n), True)
        if self.values.size == 1:
            return self
        du = grid.du
        lo, hi = float(self.values[0]), float(self.values[-1])
        k = np.arange(math.ceil(lo / du - 1e-9), math.floor(hi / du + 1e-9) + 1)
        pts = np.concatenate([k * du, self.values])
        pts = pts[(pts >= lo - 1e-12) & (pts <= hi + 1e-12)]
        pts = np.unique(np.round(pts, 12))
        pmf = np.interp(pts, self.values, self.probabilities)
        return DriverModel(self.name, pts, pmf / pmf.sum(), False)

    def __repr__(self) -> str:
        pairs = ", ".join(
            f"{v:g}: {p:.4g}" for v, p in zip(self.values, self.probabilities, strict=True)
        )
        return f"DriverModel({self.name!r}, {{{pairs}}})"

    def to_dict(self) -> dict:
        """JSON-serialisable description."""
        return {
            "name": self.name,
            "values": self.values.tolist(),
            "probabilities": self.probabilities.tolist(),
            "spans_controls": self.spans_controls,
        }

    @classmethod
    def from_dict(cls, d: dict) -> DriverModel:
        """Inverse of :meth:`to_dict`."""
        return cls(d["name"], d["values"], d["probabilities"], bool(d.get("spans_controls")))


def _as_vector(x, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a sequence of numbers, got {x!r}") from exc
    if arr.size == 0:
        raise ParameterError(f"{name} must not be empty")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {arr.tolist()}")
    return arr


#: The paper's three generic drivers (spec §4).
DRIVERS: dict[str, DriverModel] = {
    "expert": DriverModel("expert", [0.15, 0.30], [0.5, 0.5]),
    "blind": DriverModel(
        "blind", [-0.30, -0.15, 0.0, 0.15, 0.30, 0.45], [1 / 6] * 6, spans_controls=True
    ),
    "naughty": DriverModel("naughty", [0.15, 0.30], [0.2, 0.8]),
}

_ALIASES = {"naughty child": "naughty", "naughty_child": "naughty", "child": "naughty"}


def driver_model(
    driver: str | DriverModel | tuple[Sequence[float], Sequence[float]],
) -> DriverModel:
    """Return a :class:`DriverModel` from a name, a model, or a (values, probabilities) pair.

    Parameters
    ----------
    driver : str or DriverModel or (values, probabilities)
        ``"expert"``, ``"blind"``, ``"naughty"`` (also ``"naughty child"``), a model, or a
        user-supplied distribution.

    Raises
    ------
    ParameterError
        Unknown name or invalid distribution.
    """
    if isinstance(driver, DriverModel):
        return driver
    if isinstance(driver, str):
        key = _ALIASES.get(driver.lower(), driver.lower())
        if key not in DRIVERS:
            raise ParameterError(
                f"driver must be one of {sorted(DRIVERS)} or a distribution, got {driver!r}"
            )
        return DRIVERS[key]
    if isinstance(driver, tuple | list) and len(driver) == 2:
        return DriverModel("custom", driver[0], driver[1])
    raise ParameterError(f"driver must be a name, a DriverModel or (values, probabilities), "
                         f"got {driver!r}")
