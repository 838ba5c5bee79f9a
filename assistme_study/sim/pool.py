r"""Participant pools: who drives, described by distributions of driver traits.

A pool file (TOML or JSON) names a mixture of driver *kinds* and, for each trait, the
distribution a participant's value is drawn from. Pool-level ``[traits]`` give the defaults;
each ``[[kind]]`` may override any of them.

.. code-block:: toml

    name = "experienced"
    practice = 0.03                  # see "Practice effect" below
    [traits]
    v_pref = {dist = "normal", mean = 0.50, sd = 0.02, low = 0.30, high = 0.536}
    reaction_s = {dist = "uniform", low = 0.2, high = 0.4}
    steer_noise = {dist = "lognormal", median = 0.05, sigma = 0.3}
    dwell_s = 2.0                    # a plain number: the same for everyone
    [[kind]]
    name = "expert"
    weight = 1.0

Distributions: ``normal`` (``mean``, ``sd``), ``uniform`` (``low``, ``high``), ``lognormal``
(``median``, ``sigma`` of the log), each optionally clipped to ``[low, high]``; or a number.

Traits (:data:`TRAITS`), what the driver model of :mod:`.engine` does with them:

``v_pref`` (m/s)
    cruise speed demand on a straight (the profile caps requests at 0.536 m/s).
``turn_speed`` (fraction of the profile's turn rate)
    turn rate demanded when turning on the spot at a goal or when far off the route.
``lookahead_m`` (m)
    pure-pursuit look-ahead distance along the route.
``caution`` (1/s)
    the driver's own slowing for what is ahead: forward demand at most ``caution`` times the
    free distance in front of the chair (seen by the driver, exactly); 0 = no slowing.
``steer_noise`` (rad/s), ``speed_noise`` (fraction of the demand)
    standard deviations of the joystick's wobble, each an Ornstein-Uhlenbeck process with
    correlation time ``noise_tau_s``.
``noise_tau_s`` (s)
    correlation time of both wobbles.
``reaction_s`` (s)
    delay between what the driver sees and the demand reaching the chair.
``lapse_per_min`` (1/min), ``lapse_s`` (s)
    lapses of attention: at this rate the driver stops updating the demand (the last one is
    held) for ``lapse_s`` seconds.
``dwell_s`` (s)
    time to pick a sticker at the goal, and to place it at home.

Driver kinds, named after the paper's driver models (the simulator's drivers produce continuous
demands, so a kind is a set of trait distributions, not the paper's discrete demand law):
``expert`` (cautious, steady), ``naughty`` (fast, does not slow for obstacles), ``blind``
(slowing late or not at all, long lapses). Mixtures are weights over kinds.

Practice effect: the ``k``-th condition a participant drives (``k = 0, 1, 2``) is driven with
``v_pref`` multiplied by ``(1 + practice)**k`` (capped at the profile's speed) and the two
noise levels divided by it.

Shipped pools: ``experienced`` (like the paper's four lab members) and ``impaired`` (the users
the paper says assistance is for); see their files in ``assistme_study/sim/data/``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from ..errors import DataError
from .circuit import MAX_NAME, _brief, _name_and_description, _read_doc, _Where

__all__ = ["Pool", "load_pool", "TRAITS", "SHIPPED_POOLS", "draw_participant"]

SHIPPED_POOLS = ("experienced", "impaired")
#: Trait names in the order they are drawn.
TRAITS = ("v_pref", "turn_speed", "lookahead_m", "caution", "steer_noise", "speed_noise",
          "noise_tau_s", "reaction_s", "lapse_per_min", "lapse_s", "dwell_s")
#: Hard limits of each trait (values outside are a pool-file error or are clipped when drawn).
_LIMITS = {
    "v_pref": (0.0, 1.0), "turn_speed": (0.05, 1.0), "lookahead_m": (0.2, 3.0),
    "caution": (0.0, 100.0), "steer_noise": (0.0, 5.0), "speed_noise": (0.0, 1.0),
    "noise_tau_s": (0.05, 30.0), "reaction_s": (0.0, 3.0), "lapse_per_min": (0.0, 60.0),
    "lapse_s": (0.0, 30.0), "dwell_s": (0.0, 60.0),
}
_DIST_KEYS = {"normal": {"mean", "sd"}, "uniform": {"low", "high"},
              "lognormal": {"median", "sigma"}}
#: Largest weight of a kind: weights are relative, and their sum must stay a finite number.
MAX_WEIGHT = 1e6
#: Largest ``sigma`` of a lognormal trait: a factor of e**10 (22,000) per standard deviation
#: already spreads any trait over its whole range; beyond, exp() overflows.
MAX_SIGMA = 10.0
#: Largest ``sd`` of a normal trait (every trait's range is at most 100 wide).
MAX_SD = 1e3


@dataclass(frozen=True)
class Pool:
    """A validated participant pool.

    Attributes
    ----------
    name, description : str
    kinds : tuple of (name, weight, {trait: spec})
        Each spec is a float (fixed) or a dict with ``dist`` and its parameters.
    practice : float
        Practice effect (fraction per condition already driven).
    source : str
    calibration : dict or None
        A calibrated pool's ``[calibration]`` table (:mod:`.calibrate`): what it was fitted
        to, the fitted parameters with their intervals and covariance.
    """

    name: str
    description: str
    kinds: tuple[tuple[str, float, dict], ...]
    practice: float
    source: str = "<memory>"
    calibration: dict | None = None

    @property
    def weights(self) -> np.ndarray:
        w = np.array([k[1] for k in self.kinds], dtype=float)
        return w / w.sum()

    def to_dict(self) -> dict:
        out = {"name": self.name, "description": self.description,
               "practice": self.practice,
               "kinds": [{"name": n, "weight": w, "traits": t} for n, w, t in self.kinds]}
        if self.calibration is not None:
            out["calibration"] = self.calibration
        return out


def _spec(w: _Where, key: str, value):
    trait = key.rsplit(".", 1)[-1]
    lo, hi = _LIMITS[trait]
    if isinstance(value, bool):
        raise w.error(key, f"expected a number or a distribution table, got {_brief(value)}")
    if isinstance(value, int | float):
        if not (math.isfinite(value) and lo <= value <= hi):
            raise w.error(key, f"expected a number in [{lo}, {hi}], got {_brief(value)}")
        return float(value)
    if not isinstance(value, dict):
        raise w.error(key, f"expected a number or a distribution table, got {_brief(value)}")
    dist = value.get("dist")
    if dist not in _DIST_KEYS:
        raise w.error(key, f"dist must be one of {', '.join(_DIST_KEYS)}, got {_brief(dist)}")
    need = _DIST_KEYS[dist]
    allowed = need | {"dist", "low", "high"}
    extra = sorted(set(value) - allowed)
    if extra:
        raise w.error(key, f"unknown parameter {extra[0]!r} for a {dist} distribution")
    missing = sorted(need - set(value))
    if missing:
        raise w.error(key, f"a {dist} distribution needs {', '.join(sorted(need))}")
    out = {"dist": dist}
    for k, v in value.items():
        if k == "dist":
            continue
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise w.error(key, f"parameter {k!r} must be a number, got {_brief(v)}")
        out[k] = float(v)
    if dist == "normal" and not 0 <= out["sd"] <= MAX_SD:
        raise w.error(key, f"sd must be in [0, {MAX_SD:g}], got {out['sd']:g}")
    if dist == "lognormal" and (out["median"] <= 0 or not 0 <= out["sigma"] <= MAX_SIGMA):
        raise w.error(key, f"lognormal needs median > 0 and sigma in [0, {MAX_SIGMA:g}], got "
                           f"median {out['median']:g}, sigma {out['sigma']:g}")
    if "low" in out and "high" in out and out["low"] > out["high"]:
        raise w.error(key, f"low must be <= high, got {out['low']} > {out['high']}")
    out["low"] = max(out.get("low", lo), lo)
    out["high"] = min(out.get("high", hi), hi)
    if out["low"] > out["high"]:
        raise w.error(key, f"the range [{out['low']}, {out['high']}] lies outside the trait's "
                           f"limits [{lo}, {hi}]")
    centre = {"normal": "mean", "lognormal": "median"}.get(dist)
    if centre is not None and not (out["low"] <= out[centre] <= out["high"]):
        # every draw would be clipped to one end of the range: not the distribution asked for
        raise w.error(key, f"{centre} {out[centre]:g} lies outside the range "
                           f"[{out['low']:g}, {out['high']:g}] its draws are kept in")
    return out


def check_calibration_table(doc, where, kinds) -> dict:
    """Validate a pool file's ``[calibration]`` table (used by :func:`pool_from_dict`)."""
    if not isinstance(doc, dict):
        raise where.error("calibration", f"expected a table, got {doc!r}")
    params = doc.get("parameters", {})
    if not isinstance(params, dict):
        raise where.error("calibration", "parameters must be a table")
    for pname, p in params.items():
        if not isinstance(p, dict) or p.get("trait") not in TRAITS \
                or p.get("scale") not in ("linear", "log"):
            raise where.error("calibration", f"parameter {pname!r} must give a trait, a field "
                                             f"and a scale (linear or log)")
        for k in ("estimate", "lo", "hi", "bound_lo", "bound_hi"):
            v = p.get(k)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise where.error("calibration", f"parameter {pname!r}: {k} must be a number, "
                                                 f"got {v!r}")
        if p["scale"] == "log" and min(p["estimate"], p["bound_lo"]) <= 0:
            raise where.error("calibration", f"parameter {pname!r}: a log-scale parameter "
                                             f"must be > 0")
        for _, _, traits in kinds:
            spec = traits.get(p["trait"])
            if not isinstance(spec, dict) or p.get("field") not in spec:
                raise where.error("calibration", f"parameter {pname!r}: trait {p['trait']} has "
                                                 f"no field {p.get('field')!r} to vary")
    cov = doc.get("covariance")
    if cov is not None:
        a = np.asarray(cov, dtype=float) if isinstance(cov, list) else None
        if a is None or a.shape != (len(params), len(params)) or not np.all(np.isfinite(a)):
            raise where.error("calibration", f"covariance must be a {len(params)} x "
                                             f"{len(params)} matrix of numbers")
    return doc


def pool_from_dict(doc: dict, *, source: str = "<dict>", text: str | None = None) -> Pool:
    """Validate a parsed pool document (see the module docstring)."""
    w = _Where(source, text)
    allowed = {"name", "description", "practice", "traits", "kind", "calibration"}
    extra = sorted(set(doc) - allowed)
    if extra:
        raise w.error(extra[0], f"unknown key (expected one of {', '.join(sorted(allowed))})")
    name, desc = _name_and_description(w, doc, os.path.splitext(os.path.basename(source))[0])
    practice = doc.get("practice", 0.0)
    if isinstance(practice, bool) or not isinstance(practice, int | float) \
            or not (0 <= practice < 1):
        raise w.error("practice", f"expected a number in [0, 1), got {_brief(practice)}")
    base_t = doc.get("traits", {})
    if not isinstance(base_t, dict):
        raise w.error("traits", f"expected a table, got {_brief(base_t)}")
    base = {}
    for k, v in base_t.items():
        if k not in TRAITS:
            raise w.error(f"traits.{k}", f"unknown trait (expected one of {', '.join(TRAITS)})")
        base[k] = _spec(w, f"traits.{k}", v)
    kinds_doc = doc.get("kind")
    if not isinstance(kinds_doc, list) or not kinds_doc:
        raise w.error("kind", "expected at least one [[kind]] table")
    kinds = []
    for i, kd in enumerate(kinds_doc):
        key = f"kind[{i}]"
        if not isinstance(kd, dict):
            raise w.error(key, f"expected a table, got {_brief(kd)}")
        kname = kd.get("name")
        if not isinstance(kname, str) or not kname or len(kname) > MAX_NAME:
            raise w.error(f"{key}.name", f"expected a non-empty string of at most {MAX_NAME} "
                                         f"characters, got {_brief(kname)}")
        weight = kd.get("weight", 1.0)
        if isinstance(weight, bool) or not isinstance(weight, int | float) \
                or not (math.isfinite(weight) and 0 < weight <= MAX_WEIGHT):
            raise w.error(f"{key}.weight", f"expected a number in (0, {MAX_WEIGHT:g}] (weights "
                                           f"are relative), got {_brief(weight)}")
        traits = dict(base)
        for k, v in kd.items():
            if k in ("name", "weight"):
                continue
            if k not in TRAITS:
                raise w.error(f"{key}.{k}", f"unknown trait (expected one of {', '.join(TRAITS)})")
            traits[k] = _spec(w, f"{key}.{k}", v)
        missing = [t for t in TRAITS if t not in traits]
        if missing:
            raise w.error(key, f"kind {kname!r} has no value for trait(s) {', '.join(missing)} "
                               f"(give them in [traits] or in the kind)")
        kinds.append((kname, float(weight), traits))
    names = [k[0] for k in kinds]
    if len(set(names)) != len(names):
        raise w.error("kind", f"duplicate kind names {names}")
    calibration = None
    if "calibration" in doc:
        calibration = check_calibration_table(doc["calibration"], w, kinds)
    return Pool(name=name, description=desc, kinds=tuple(kinds), practice=float(practice),
                source=source, calibration=calibration)


def load_pool(pool: str | os.PathLike | Pool = "experienced") -> Pool:
    """A shipped pool by name (``"experienced"``, ``"impaired"``) or a pool file.

    Examples
    --------
    >>> p = load_pool("impaired")
    >>> [k[0] for k in p.kinds]
    ['expert', 'naughty', 'blind']
    """
    if isinstance(pool, Pool):
        return pool
    if not isinstance(pool, str | os.PathLike):
        from ..errors import ParameterError

        raise ParameterError(f"pool must be a pool name ({', '.join(SHIPPED_POOLS)}), a pool "
                             f"file or a Pool, got {type(pool).__name__}")
    from importlib import resources

    path = os.fspath(pool)
    if path in SHIPPED_POOLS:
        path = str(resources.files("assistme_study.sim").joinpath("data", f"{path}.toml"))
    elif not os.path.exists(path):
        raise DataError(f"{path}: no such pool file (shipped pools: {', '.join(SHIPPED_POOLS)})")
    doc, text = _read_doc(path, "pool")
    return pool_from_dict(doc, source=path, text=text)


def _draw(spec, rng: np.random.Generator) -> float:
    if isinstance(spec, float):
        return spec
    d = spec["dist"]
    if d == "normal":
        x = rng.normal(spec["mean"], spec["sd"])
    elif d == "uniform":
        x = rng.uniform(spec["low"], spec["high"])
    else:
        x = spec["median"] * math.exp(rng.normal(0.0, spec["sigma"]))
    return float(min(max(x, spec["low"]), spec["high"]))


def draw_participant(pool: Pool, rng: np.random.Generator) -> dict:
    """One participant's kind and traits, drawn from ``rng`` in a fixed order."""
    k = int(rng.choice(len(pool.kinds), p=pool.weights))
    name, _, specs = pool.kinds[k]
    out = {"kind": name}
    for t in TRAITS:
        out[t] = _draw(specs[t], rng)
    return out
