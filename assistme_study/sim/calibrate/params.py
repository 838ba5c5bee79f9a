"""The calibration's parameters: which traits it fits, their fitting scale and bounds."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ...errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from ..pool import Pool


@dataclass(frozen=True)
class _Param:
    name: str
    trait: str
    field: str
    scale: str      # "linear" or "log": the fitting scale
    lo: float
    hi: float
    step: float     # a typical step on the fitting scale (not used by the surfaces' fit)


#: The fitted parameters: (name, trait, distribution field, fitting scale, bounds, step). The
#: speed's spread is fitted on the linear scale: the spread of times grows as
#: sqrt(a + b sd^2), flat near sd = 0, which a quadratic in sd follows and one in log sd
#: does not (with log sd, estimates at the floor came with intervals that missed 0.05 m/s in
#: 2 of 4 recovery replications).
PARAMETERS = (
    _Param("v_pref_mean", "v_pref", "mean", "linear", 0.15, 0.715, 0.01),
    _Param("v_pref_sd", "v_pref", "sd", "linear", 0.0, 0.25, 0.01),
    _Param("steer_noise_median", "steer_noise", "median", "log", 0.005, 1.5, 0.15),
)
_REQUIRED_DIST = {"v_pref": "normal", "steer_noise": "lognormal"}


def _to_fit(p: _Param, value: float) -> float:
    return math.log(value) if p.scale == "log" else float(value)


def _from_fit(p: _Param, x: float) -> float:
    return math.exp(x) if p.scale == "log" else float(x)


def _pool_with(base: Pool, values: Sequence[float], *, v_max: float) -> Pool:
    """``base`` (one kind) with the parameters set to ``values`` (natural scale)."""
    kname, weight, traits = base.kinds[0]
    traits = {t: (dict(s) if isinstance(s, dict) else s) for t, s in traits.items()}
    for p, val in zip(PARAMETERS, values, strict=True):
        traits[p.trait][p.field] = float(val)
    vp = traits["v_pref"]
    vp["low"], vp["high"] = min(vp["low"], 0.15), max(v_max, vp["mean"])
    return replace(base, kinds=((kname, weight, traits),), calibration=None)


def _check_base(base: Pool) -> None:
    if len(base.kinds) != 1:
        raise ParameterError(f"pool {base.name!r}: calibration needs a pool of one driver kind, "
                             f"got {len(base.kinds)}")
    traits = base.kinds[0][2]
    for t, dist in _REQUIRED_DIST.items():
        s = traits[t]
        if not isinstance(s, dict) or s["dist"] != dist:
            raise ParameterError(f"pool {base.name!r}: calibration needs trait {t} as a {dist} "
                                 f"distribution, got {s!r}")



def _int_param(name, value, lo, hi=None):
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < lo \
            or (hi is not None and value > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ParameterError(f"{name} must be a whole number {rng}, got {value!r}")
    return int(value)
