"""An assumed effect without pilot data: :class:`Effect`, its validation and its population W."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError


@dataclass(frozen=True)
class Effect:
    """An assumed effect from which :func:`power` generates studies without pilot data.

    A participant's completion times in the ``k`` conditions are normal with the condition
    means ``means``, a common SD ``sd`` and a within-participant correlation ``correlation``
    (compound symmetry); collisions are Poisson with one rate per condition
    (``collisions``), independent of the times. With ``kendall_w`` the means' differences are
    scaled so that the population Kendall's W of the times equals it:

    .. math:: W = \\frac{12 \\sum_j (\\rho_j - (k+1)/2)^2}{k(k^2-1)},\\qquad
              \\rho_j = 1 + \\sum_{l \\ne j}
              \\Phi\\left(\\frac{\\mu_j - \\mu_l}{\\sigma\\sqrt{2(1-r)}}\\right)

    (``rho_j``: condition ``j``'s expected rank within a participant; the limit of the sample
    W as n grows — at small n the sample W is larger on average). Without ``means`` the
    scaled shape is equally spaced (the first condition fastest).

    Attributes
    ----------
    means : sequence of float, optional
        Mean completion time per condition (s); the shape only, with ``kendall_w``.
    sd : float
        Common SD of a completion time (s), > 0.
    correlation : float
        Correlation of one participant's times between conditions, in (-1/(k-1), 1).
    kendall_w : float, optional
        Target population Kendall's W of the times, in (0, 1).
    collisions : sequence of float, optional
        Poisson collision rate per condition (>= 0); zeros when omitted.
    conditions : sequence of str, optional
        Condition labels (default ``c1, c2, ...``).
    k : int, optional
        Number of conditions when neither means, collisions nor conditions give it.
    """

    means: tuple[float, ...] | None = None
    sd: float = 10.0
    correlation: float = 0.0
    kendall_w: float | None = None
    collisions: tuple[float, ...] | None = None
    conditions: tuple[str, ...] | None = None
    k: int | None = None

    @classmethod
    def parse(cls, text: str, *, conditions=None) -> Effect:
        """From the command line: ``KEY=VALUE`` items separated by spaces or ``;``, e.g.
        ``"means=130,142,135 sd=12 correlation=0.5 collisions=0.6,0.4,0.2"`` or
        ``"kendall_w=0.3"``; lists are comma-separated."""
        keys = {"means", "sd", "correlation", "kendall_w", "w", "collisions", "k"}
        items: dict = {}
        for part in text.replace(";", " ").split():
            key, eq, value = part.partition("=")
            key = key.strip().lower().replace("-", "_")
            if not eq or key not in keys:
                raise ParameterError(f"effect: expected KEY=VALUE items with KEY among "
                                     f"{', '.join(sorted(keys - {'w'}))}, got {part!r}")
            key = "kendall_w" if key == "w" else key
            if key in items:
                raise ParameterError(f"effect: {key} given twice")
            items[key] = value
        if not items:
            raise ParameterError("effect: give at least one KEY=VALUE item (e.g. "
                                 "'kendall_w=0.3' or 'means=130,142,135 sd=12')")
        out: dict = {}
        for key, value in items.items():
            if key in ("means", "collisions"):
                parts = [v.strip() for v in value.split(",")]
                try:
                    out[key] = tuple(float(v) for v in parts)
                except ValueError:
                    raise ParameterError(f"effect: {key} must be comma-separated numbers, "
                                         f"got {value!r}") from None
            elif key == "k":
                try:
                    out[key] = int(value)
                except ValueError:
                    raise ParameterError(f"effect: k must be a whole number >= 2, got "
                                         f"{value!r}") from None
            else:
                try:
                    out[key] = float(value)
                except ValueError:
                    raise ParameterError(f"effect: {key} must be a number, got "
                                         f"{value!r}") from None
        if conditions:
            out["conditions"] = tuple(conditions)
        return cls(**out)

    def resolved(self) -> dict:
        """Validated parameters: ``conditions, means, sd, correlation, collisions, scale,
        kendall_w`` (the population W of the times); raises ParameterError naming the key."""
        k = self._n_conditions()
        conds = self._conditions(k)
        sd = _finite(self.sd, "sd")
        if sd <= 0 or sd > 1e6:
            raise ParameterError(f"effect: sd must be in (0, 1e6] seconds, got {self.sd!r}")
        rho = _finite(self.correlation, "correlation")
        if not -1.0 / (k - 1) < rho < 1:
            raise ParameterError(f"effect: correlation must be in ({-1.0 / (k - 1):.4g}, 1) "
                                 f"for {k} conditions, got {self.correlation!r}")
        means = (np.array([_finite(m, "means") for m in self.means]) if self.means is not None
                 else None)
        if means is not None and np.abs(means).max() > 1e6:
            raise ParameterError("effect: means must be within +-1e6 seconds")
        rates = (np.array([_finite(r, "collisions") for r in self.collisions])
                 if self.collisions is not None else np.zeros(k))
        if (rates < 0).any() or (rates > 1000).any():
            raise ParameterError(f"effect: collisions (Poisson rates per condition) must be "
                                 f"in [0, 1000], got {', '.join(f'{r:g}' for r in rates)}")
        scale = 1.0
        if self.kendall_w is not None:
            means, scale = _scaled_means(self.kendall_w, means, sd, rho, k)
        elif means is None:
            means = np.full(k, 100.0)
        return {"conditions": conds, "means": means, "sd": sd, "correlation": rho,
                "collisions": rates, "scale": scale, "given_means": self.means is not None,
                "target_w": None if self.kendall_w is None else float(self.kendall_w),
                "kendall_w": _population_w(means - means.mean(), sd, rho)}

    def _n_conditions(self) -> int:
        """How many conditions the effect has: the agreed length of ``means``,
        ``collisions``, ``conditions`` and ``k`` (2 to 12)."""
        sizes = {}
        for key in ("means", "collisions", "conditions"):
            v = getattr(self, key)
            if v is not None:
                if isinstance(v, str | bytes) or not hasattr(v, "__len__"):
                    raise ParameterError(f"effect: {key} must be a list, got {v!r}")
                sizes[key] = len(v)
        if self.k is not None:
            if isinstance(self.k, bool) or not isinstance(self.k, int | np.integer):
                raise ParameterError(f"effect: k must be a whole number >= 2, got {self.k!r}")
            sizes["k"] = int(self.k)
        if len(set(sizes.values())) > 1:
            raise ParameterError("effect: " + ", ".join(f"{key} has {n}" for key, n in
                                                        sizes.items())
                                 + " entries; they must agree (one per condition)")
        if not sizes:
            raise ParameterError("effect: give the conditions' means, collision rates, "
                                 "conditions or k (how many conditions)")
        k = next(iter(sizes.values()))
        if k < 2:
            raise ParameterError(f"effect: need at least 2 conditions, got {k}")
        if k > 12:
            raise ParameterError(f"effect: at most 12 conditions, got {k}")
        return k

    def _conditions(self, k: int) -> tuple[str, ...]:
        """The condition labels, checked (default ``c1, c2, ...``)."""
        conds = (tuple(_check_label(str(c), "effect: conditions") for c in self.conditions)
                 if self.conditions is not None else tuple(f"c{j + 1}" for j in range(k)))
        if len(set(conds)) != k or any(not c for c in conds):
            raise ParameterError(f"effect: conditions must be {k} distinct labels, got "
                                 f"{', '.join(conds)}")
        return conds


def _finite(v, key: str) -> float:
    """``v`` as a finite float; a ParameterError naming the effect's ``key`` otherwise."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"effect: {key} must be a number, got {v!r}") from None
    if not math.isfinite(x):
        raise ParameterError(f"effect: {key} must be finite, got {v!r}")
    return x


def _scaled_means(kendall_w, means, sd: float, rho: float, k: int):
    """``(means, scale)``: the means whose differences (the given means' shape, or equally
    spaced ones) are scaled so that the population Kendall's W of the times is ``kendall_w``."""
    w = _finite(kendall_w, "kendall_w")
    if not 0 < w < 1:
        raise ParameterError(f"effect: kendall_w must be in (0, 1), got "
                             f"{kendall_w!r}")
    shape = (means - means.mean()) if means is not None else (
        np.arange(k, dtype=float) - (k - 1) / 2) * sd
    if not np.any(shape != 0):
        raise ParameterError("effect: kendall_w needs means that are not all equal "
                             "(they give the effect's shape)")
    top = _population_w(shape * 1e9, sd, rho)
    if w >= top - 1e-9:
        raise ParameterError(f"effect: kendall_w {w:g} is not reachable with means "
                             f"of this shape (at most {top:.4g}: equal means stay "
                             f"tied)")
    from scipy.optimize import brentq

    hi = 1.0
    while _population_w(shape * hi, sd, rho) < w:
        hi *= 2.0
    scale = brentq(lambda f: _population_w(shape * f, sd, rho) - w, 0.0, hi,
                   xtol=1e-14, rtol=1e-14)
    centre = means.mean() if means is not None else 100.0
    return centre + shape * scale, scale


def _population_w(means, sd: float, rho: float) -> float:
    """Population Kendall's W of normal times (see :class:`Effect`)."""
    from scipy.special import ndtr

    means = np.asarray(means, dtype=float)
    k = means.size
    s = sd * math.sqrt(2.0 * (1.0 - rho))
    diff = (means[:, None] - means[None, :]) / s
    prob = ndtr(diff)
    np.fill_diagonal(prob, 0.0)
    rho_j = 1.0 + prob.sum(axis=1)
    return float(12.0 * ((rho_j - (k + 1) / 2.0) ** 2).sum() / (k * (k * k - 1)))


def _check_label(label: str, where: str) -> str:
    """A condition label given on the command line or in code: at most 200 characters
    (as in a data file), without control characters (a line break, a tab), and not starting
    like a spreadsheet formula (``= + - @``, unless a plain number: ingestion's rule)."""
    from .._text import visible
    from ..ingest import _FORMULA_START, _PLAIN_NUMBER, MAX_LABEL

    if len(label) > MAX_LABEL:
        raise ParameterError(f"{where}: a label of {len(label):,} characters; labels are "
                             f"limited to {MAX_LABEL} characters")
    if label and label[0] in _FORMULA_START and not _PLAIN_NUMBER.match(label):
        raise ParameterError(f"{where}: the label '{visible(label[:40])}' starts with "
                             f"'{visible(label[0])}', which a spreadsheet opening the tables "
                             f"this program writes would run as a formula; rename it")
    if any(not ch.isprintable() for ch in label):
        raise ParameterError(f"{where}: the label '{visible(label)}' holds a control or "
                             f"invisible character")
    return label


def _effect_doc(e: dict) -> dict:
    return {"conditions": list(e["conditions"]), "means": [float(x) for x in e["means"]],
            "sd": e["sd"], "correlation": e["correlation"],
            "collisions": [float(x) for x in e["collisions"]],
            "kendall_w": e["kendall_w"]}
