"""Pool files written from a pool (the small TOML subset pool files use), and pools drawn
from a calibration's uncertainty."""
from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from ...errors import ParameterError
from .params import _from_fit, _Param, _to_fit

if TYPE_CHECKING:  # pragma: no cover
    from ..pool import Pool


def _toml_value(v) -> str:
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        v = float(v)
        if not math.isfinite(v):
            raise ParameterError(f"cannot write a non-finite number {v!r} to a pool file")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=True)  # a TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise ParameterError(f"cannot write {type(v).__name__} to a pool file")


def pool_toml(pool: Pool, *, header: str = "") -> str:
    """A pool file (TOML) for ``pool``: :func:`~.pool.load_pool` reads it back to the same
    pool (tested by round trip through :mod:`tomllib`)."""
    lines = [f"# {ln}" if ln else "#" for ln in header.splitlines()]
    lines += [f"name = {_toml_value(pool.name)}",
              f"description = {_toml_value(pool.description)}",
              f"practice = {_toml_value(float(pool.practice))}", ""]
    for kname, weight, traits in pool.kinds:
        lines += ["[[kind]]", f"name = {_toml_value(kname)}",
                  f"weight = {_toml_value(float(weight))}"]
        for t, s in traits.items():
            lines.append(f"{t} = {_toml_value(s)}")
        lines.append("")
    cal = pool.calibration
    if cal:
        simple = {k: v for k, v in cal.items() if not isinstance(v, dict)}
        lines.append("[calibration]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in simple.items()]
        for k, v in cal.items():
            if isinstance(v, dict):
                for sub, tab in v.items():
                    lines.append("")
                    lines.append(f"[calibration.{k}.{sub}]")
                    lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in tab.items()]
        lines.append("")
    return "\n".join(lines)


def draw_pool(pool: Pool, rng: np.random.Generator) -> Pool:
    """A pool with its calibrated parameters drawn from the calibration's uncertainty.

    The parameters are drawn from a normal distribution with the fit's estimate and
    covariance on the fitting scale (log for the steering noise), kept within the fit's
    bounds; a pool without a calibration table (or without a covariance) is returned
    unchanged.

    Examples
    --------
    >>> import numpy as np
    >>> from assistme_study.sim import load_pool
    >>> p = load_pool("experienced")
    >>> q = draw_pool(p, np.random.default_rng(1))
    >>> q.kinds[0][2]["v_pref"]["mean"] != p.kinds[0][2]["v_pref"]["mean"]
    True
    """
    cal = pool.calibration or {}
    params = cal.get("parameters") or {}
    cov = cal.get("covariance")
    if not params or cov is None:
        return pool
    names = list(params)
    mean = np.array([_to_fit(_Param(k, "", "", params[k]["scale"], 0, 0, 0),
                             params[k]["estimate"]) for k in names])
    x = rng.multivariate_normal(mean, np.asarray(cov, dtype=float), method="cholesky") \
        if np.all(np.linalg.eigvalsh(np.asarray(cov, float)) > 0) else \
        mean + np.sqrt(np.clip(np.diag(np.asarray(cov, float)), 0, None)) * \
        rng.standard_normal(mean.size)
    kinds = []
    for kname, weight, traits in pool.kinds:
        traits = {t: (dict(s) if isinstance(s, dict) else s) for t, s in traits.items()}
        for k, xv in zip(names, x, strict=True):
            p = params[k]
            pp = _Param(k, p["trait"], p["field"], p["scale"], 0, 0, 0)
            val = min(max(_from_fit(pp, xv), p["bound_lo"]), p["bound_hi"])
            spec = traits[p["trait"]]
            spec[p["field"]] = val
            if p["field"] in ("mean", "median"):
                spec["low"], spec["high"] = min(spec["low"], val), max(spec["high"], val)
        kinds.append((kname, weight, traits))
    return replace(pool, kinds=tuple(kinds))
