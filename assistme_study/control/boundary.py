r"""Speed boundaries ``v_bnd(s)`` for the assist-as-needed controller.

Every boundary here is a function of the *distance to go* ``s`` (m) to the obstacle: in the 1-D
model ``s = x_hi - x``; on the wheelchair ``s`` is the nearest valid front range reading
(the authors' node used ``x = d_max - reading``, i.e. the same quantity). A boundary is 0 at
the obstacle, increases with ``s`` and reaches the profile speed ``v_top`` at ``s = delta_s``,
the depth of the assist region (the paper's ``d_max - x_A``). Outside the assist region
(``s >= delta_s``) there is no limit.

Three families:

- :class:`TableBoundary` -- piecewise linear through a table, e.g. the map-derived
  boundary of :func:`asc_boundary`;
- :class:`PowerBoundary` -- the closed form the authors deployed,
  :math:`v_\text{bnd} = v_\text{top}\,(s/\Delta s)^N` (N = 2, Delta s = 0.85 m in their node);
  with N = 1 it is our rule-based (RB) linear limiter;
- :func:`fit_power_boundary` -- least-squares fit of the closed form to a table boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ParameterError
from .certified import DEFAULT_CONTACT_LIMIT, certify_boundary, interp_lists
from .converged import continuous_x_A, default_threshold
from .maps import MapPair
from .profiles import ChairProfile, chair_profile
from .regions import FEASIBLE, SafetyAreas, safety_areas

__all__ = [
    "TableBoundary",
    "PowerBoundary",
    "AscBoundary",
    "BoundaryFit",
    "asc_boundary",
    "map_boundary",
    "VARIANTS",
    "fit_power_boundary",
    "DEFAULT_THRESHOLD",
    "DEFAULT_FOOT",
    "FEET",
]

#: Threshold tau (s) of the paper variant. On the naughty child's map of the paper's grid it
#: puts A at x_A ~ 2.17 m (an assist region ~0.76 m deep, close to the authors' deployed
#: 0.85 m); on refined grids the same tau puts A elsewhere (see :mod:`.converged`).
DEFAULT_THRESHOLD = 7.0
#: The caps ("feet") :func:`map_boundary` offers near the obstacle.
FEET = ("braking", "linear", "quadratic", "none")
#: The foot of the paper variant (the toolkit variant uses "none" and the certificate).
DEFAULT_FOOT = "quadratic"


def _check_positive(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number > 0, got {value!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise ParameterError(f"{name} must be a number > 0, got {value!r}")
    return value


class _BoundaryMixin:
    """Shared evaluation: ``speed`` (finite everywhere) and ``limit`` (inf outside)."""

    delta_s: float
    v_top: float

    def _shape(self, s: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def speed(self, s):
        """Boundary speed at distance to go ``s`` (v_top beyond ``delta_s``, 0 for s <= 0)."""
        s = np.asarray(s, dtype=float)
        inside = np.clip(s, 0.0, self.delta_s)
        return np.where(s >= self.delta_s, self.v_top, self._shape(inside))

    def limit(self, s):
        """Speed limit the controller applies: :meth:`speed` inside the assist region, inf out.

        A NaN distance (no information) gives NaN; the controller handles it by its fallback.
        """
        s = np.asarray(s, dtype=float)
        out = np.where(s < self.delta_s, self.speed(s), np.inf)
        return np.where(np.isnan(s), np.nan, out)

    def __call__(self, s):
        return self.speed(s)


@dataclass(frozen=True)
class PowerBoundary(_BoundaryMixin):
    r"""Closed-form boundary :math:`v_\text{top}\,(s/\Delta s)^N` for ``0 <= s < delta_s``.

    In the authors' coordinates (``x = d_max - s``, ``x_A = d_max - delta_s``) this is
    :math:`v_\text{max}\,((x - d_\text{max})/(x_A - d_\text{max}))^N`.

    Parameters
    ----------
    delta_s : float
        Depth of the assist region, ``d_max - x_A`` (m), > 0.
    exponent : float
        N > 0 (2 in the authors' node; 1 for the linear RB limiter).
    v_top : float
        Speed at ``s = delta_s`` (m/s), the profile's maximum forward speed.

    Examples
    --------
    >>> b = PowerBoundary(delta_s=0.85, exponent=2.0, v_top=0.536448)
    >>> [round(float(b(s)), 4) for s in (0.0, 0.425, 0.85, 2.0)]
    [0.0, 0.1341, 0.5364, 0.5364]
    """

    delta_s: float
    exponent: float
    v_top: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "delta_s", _check_positive("delta_s", self.delta_s))
        object.__setattr__(self, "exponent", _check_positive("exponent", self.exponent))
        object.__setattr__(self, "v_top", _check_positive("v_top", self.v_top))

    def _shape(self, s: np.ndarray) -> np.ndarray:
        return self.v_top * (s / self.delta_s) ** self.exponent

    def speed_scalar(self, s: float) -> float:
        """:meth:`speed` for one finite float, without array overhead."""
        if s >= self.delta_s:
            return self.v_top
        return self.v_top * (max(s, 0.0) / self.delta_s) ** self.exponent

    def table(self, n: int = 101) -> TableBoundary:
        """Sample into a :class:`TableBoundary` of ``n`` points (for export)."""
        s = np.linspace(0.0, self.delta_s, int(n))
        return TableBoundary(s=s, v=self.speed(s), v_top=self.v_top)

    def to_dict(self) -> dict:
        return {
            "kind": "power",
            "delta_s": self.delta_s,
            "exponent": self.exponent,
            "v_top": self.v_top,
        }


@dataclass(frozen=True)
class TableBoundary(_BoundaryMixin):
    """Piecewise-linear boundary through ``(s[i], v[i])``.

    Parameters
    ----------
    s : array_like
        Increasing distances to go, starting at 0 (m).
    v : array_like
        Boundary speeds, non-decreasing, ``v[0] == 0``, ``v[-1] == v_top``.
    v_top : float
        Speed beyond the table; ``delta_s`` is ``s[-1]``.

    Examples
    --------
    >>> b = TableBoundary(s=[0.0, 0.5, 1.0], v=[0.0, 0.1, 0.5], v_top=0.5)
    >>> round(float(b(0.75)), 6), float(b.limit(2.0))
    (0.3, inf)
    """

    s: np.ndarray
    v: np.ndarray
    v_top: float
    delta_s: float = field(init=False)

    def __post_init__(self) -> None:
        s = np.array(self.s, dtype=float)
        v = np.array(self.v, dtype=float)
        v_top = _check_positive("v_top", self.v_top)
        if s.ndim != 1 or s.shape != v.shape or s.size < 2:
            raise ParameterError("s and v must be 1-D arrays of the same length >= 2")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(v))):
            raise ParameterError("the boundary table must be finite")
        if s[0] != 0.0 or np.any(np.diff(s) <= 0):
            raise ParameterError("s must start at 0 and increase strictly")
        if v[0] != 0.0 or np.any(np.diff(v) < 0):
            raise ParameterError("v must start at 0 and never decrease with s")
        if not math.isclose(v[-1], v_top, rel_tol=0, abs_tol=1e-12):
            raise ParameterError(f"the table must end at v_top = {v_top!r}, got {v[-1]!r}")
        for arr in (s, v):
            arr.setflags(write=False)
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "v", v)
        object.__setattr__(self, "v_top", v_top)
        object.__setattr__(self, "delta_s", float(s[-1]))

    def _shape(self, s: np.ndarray) -> np.ndarray:
        return np.interp(s, self.s, self.v)

    def speed_scalar(self, s: float) -> float:
        """:meth:`speed` for one finite float, without array overhead (same interpolation)."""
        if s >= self.delta_s:
            return self.v_top
        if s <= 0.0:
            return float(self.v[0])
        return interp_lists(*self._lists(), s)

    def _lists(self):
        cache = self.__dict__.get("_cache")
        if cache is None:
            cache = (self.s.tolist(), self.v.tolist())
            object.__setattr__(self, "_cache", cache)
        return cache

    def table(self, n: int | None = None) -> TableBoundary:
        """The table itself (or resampled to ``n`` points)."""
        if n is None:
            return self
        s = np.linspace(0.0, self.delta_s, int(n))
        return TableBoundary(s=s, v=self.speed(s), v_top=self.v_top)

    def to_dict(self) -> dict:
        return {"kind": "table", "s": self.s.tolist(), "v": self.v.tolist(), "v_top": self.v_top}


@dataclass(frozen=True)
class AscBoundary(_BoundaryMixin):
    """The map-derived ASC boundary and the ingredients it was built from.

    Attributes
    ----------
    table : TableBoundary
        The boundary the controller uses, from A ``(x_A, v_top)`` to C ``(x_C, 0)``.
    threshold : float
        tau (s) on the no-penalty map.
    x_A, x_C : float
        Start of the assist region and the terminal state's distance (map coordinates).
    x_A_level : float
        Where the level set ``J_nopen = tau`` (feasible states only) crosses the top speed row;
        NaN if it does not.
    x_F : float
        Where the upper edge of the feasibility region leaves ``v_top``.
    edge_x, edge_v : ndarray
        The monotone upper edge of the feasibility region per grid column.
    level_v, level_x : ndarray
        The level set ``J_nopen = tau`` inside the feasibility region, per positive speed row
        (NaN where the row has no crossing).
    areas : SafetyAreas
        The classification used.
    edge_table : TableBoundary
        The boundary from ingredients 1 and 2 only (before the stopping cap).
    cap_slope : float
        Slope of the linear or braking cap in 1/s (``inf`` for the other feet).
    foot : str
        Which cap was applied (see :func:`asc_boundary`).
    threshold_range : (float, float)
        The taus (s) for which the level set places A (between x_F and the first column).
    """

    table: TableBoundary
    edge_table: TableBoundary
    cap_slope: float
    threshold: float
    x_A: float
    x_C: float
    x_A_level: float
    x_F: float
    edge_x: np.ndarray
    edge_v: np.ndarray
    level_v: np.ndarray
    level_x: np.ndarray
    areas: SafetyAreas
    notes: tuple[str, ...] = ()
    foot: str = "linear"
    threshold_range: tuple[float, float] = (math.nan, math.nan)
    variant: str = "paper"
    certified_boundary: object = None

    @property
    def certified(self) -> bool:
        """True when the certified boundary (and law) is attached."""
        return self.certified_boundary is not None

    @property
    def delta_s(self) -> float:  # type: ignore[override]
        if self.certified_boundary is not None:
            return self.certified_boundary.delta_s
        return self.table.delta_s

    @property
    def v_top(self) -> float:  # type: ignore[override]
        if self.certified_boundary is not None:
            return self.certified_boundary.v_top
        return self.table.v_top

    def _shape(self, s: np.ndarray) -> np.ndarray:
        return self.table._shape(s)

    def speed(self, s):
        """The boundary the controller keeps: the certified one when attached."""
        if self.certified_boundary is not None:
            return self.certified_boundary.speed(s)
        return super().speed(s)

    def limit(self, s):
        if self.certified_boundary is not None:
            return self.certified_boundary.limit(s)
        return super().limit(s)

    def __call__(self, s):
        return self.speed(s)

    def speed_scalar(self, s: float) -> float:
        """:meth:`speed` for one finite float."""
        if self.certified_boundary is not None:
            return self.certified_boundary.speed_scalar(s)
        return self.table.speed_scalar(s)

    def speed_at_x(self, x):
        """Boundary speed in map coordinates ``x`` (``s = x_C - x``)."""
        return self.speed(self.x_C - np.asarray(x, dtype=float))

    def to_dict(self) -> dict:
        if self.certified_boundary is not None:
            return self.certified_boundary.to_dict()
        return self.table.to_dict()


def _row_crossing(x: np.ndarray, row: np.ndarray, tau: float) -> float:
    """Smallest x from which the finite values of ``row`` stay <= tau (linear interpolation)."""
    finite = np.isfinite(row)
    if not np.any(finite & (row <= tau)):
        return math.nan
    above = np.flatnonzero(finite & (row > tau))
    if above.size == 0:
        return float(x[np.flatnonzero(finite)[0]])
    k = int(above[-1])  # last column still above tau; crossing lies after it
    nxt = np.flatnonzero(finite[k + 1 :])
    if nxt.size == 0:
        return math.nan
    j = k + 1 + int(nxt[0])
    frac = (row[k] - tau) / (row[k] - row[j])
    return float(x[k] + frac * (x[j] - x[k]))


VARIANTS = ("toolkit", "paper")


def asc_boundary(
    maps: MapPair,
    *,
    threshold: float | None = None,
    variant: str = "toolkit",
    certify: bool | None = None,
    delta: float | None = None,
    areas: SafetyAreas | None = None,
    stop_cap: bool = True,
    foot: str | None = None,
    latency_steps: int = 0,
    profile=None,
    timing=None,
    speed_sensor="default",
    range_sensor="default",
    contact_limit: float | None = None,
) -> AscBoundary:
    r"""The ASC boundary of one driver's maps: certified (default) or the paper's construction.

    Parameters
    ----------
    maps : MapPair
        The driver's maps without and with penalty. The toolkit's default controller uses
        grid-converged maps (:func:`~assistme_study.control.maps.converged_maps`).
    threshold : float, optional
        tau (s) on the no-penalty map. Default: ``variant="paper"``: 7 s
        (:data:`DEFAULT_THRESHOLD`); ``"toolkit"``: the rule of
        :func:`~assistme_study.control.converged.default_threshold` (A where a chair at top
        speed must start braking).
    variant : {"toolkit", "paper"}
        ``"paper"``: the construction the paper's results were reproduced with (quadratic
        foot, tau = 7 s, A at the top grid row's crossing, not certified), kept for
        reproduction; its failure modes are computed in the report. ``"toolkit"``: the map
        boundary from the feasibility edge and tau (foot ``"none"``), A continuous in tau
        (:func:`~assistme_study.control.converged.continuous_x_A`), certified.
    certify : bool, optional
        Make the boundary admissible for the chair loop
        (:func:`~assistme_study.control.certified.certify_boundary`: the largest admissible
        boundary under the map-derived one, kept by the certified law). Default True for
        ``"toolkit"``, False for ``"paper"``.
    delta, areas, stop_cap, foot, latency_steps
        The map construction (:func:`map_boundary`).
    profile, timing, speed_sensor, range_sensor, contact_limit
        What the certified boundary is built for (:func:`~assistme_study.control.certified.
        certify_boundary`); the profile defaults to the maps' own top speed.

    Returns
    -------
    AscBoundary
        With :attr:`AscBoundary.certified_boundary` set when certified; an :class:`ASC` built
        on it then runs the certified law.

    See Also
    --------
    assistme_study.control.certificate.certify : the worst-case certificate of any controller.
    """
    if variant not in VARIANTS:
        raise ParameterError(f"variant must be one of {VARIANTS}, got {variant!r}")
    paper = variant == "paper"
    if certify is None:
        certify = not paper
    notes = []
    if threshold is None:
        if paper:
            threshold = DEFAULT_THRESHOLD
        else:
            if areas is None:
                areas = safety_areas(maps, delta=delta)
            threshold, _ = default_threshold(maps, profile=_profile_of(maps, profile),
                                             timing=timing, areas=areas)
    if foot is None and not paper:
        foot = "none"
    b = map_boundary(maps, threshold=threshold, delta=delta, areas=areas, stop_cap=stop_cap,
                     foot=foot, latency_steps=latency_steps,
                     x_A_rule="row" if paper else "continuous")
    b = replace(b, variant=variant, notes=tuple(notes) + b.notes)
    if not certify:
        return b
    cb = certify_boundary(b, profile=_profile_of(maps, profile), timing=timing,
                          speed_sensor=speed_sensor, range_sensor=range_sensor,
                          contact_limit=DEFAULT_CONTACT_LIMIT if contact_limit is None
                          else contact_limit)
    return replace(b, certified_boundary=cb, notes=b.notes + cb.notes)


def _profile_of(maps: MapPair, profile):
    """The profile a boundary of ``maps`` is certified for: given, or the maps' top speed."""
    if profile is not None:
        prof = chair_profile(profile)
        if not math.isclose(prof.v_max, maps.plant.v_max, rel_tol=1e-9, abs_tol=1e-12):
            raise ParameterError(
                f"profile: the maps were solved for a top speed of {maps.plant.v_max:g} m/s, "
                f"the profile's is {prof.v_max:g} m/s; a boundary is built from maps of its "
                f"own chair: solve them with that profile's parameters (e.g. "
                f"converged_maps(driver, params=chair_profile(...).params))")
        return prof
    paper = ChairProfile.paper()
    if math.isclose(maps.plant.v_max, paper.v_max, rel_tol=0, abs_tol=1e-12):
        return paper
    from dataclasses import replace as _r

    return chair_profile(_r(paper.params, v_max=float(maps.plant.v_max)))


def map_boundary(
    maps: MapPair,
    *,
    threshold: float = DEFAULT_THRESHOLD,
    delta: float | None = None,
    areas: SafetyAreas | None = None,
    stop_cap: bool = True,
    foot: str | None = None,
    latency_steps: int = 0,
    x_A_rule: str = "row",
) -> AscBoundary:
    r"""The map-derived boundary AC of one driver, from the threshold tau and the safety areas.

    Parameters
    ----------
    maps : MapPair
        The driver's maps without and with penalty.
    threshold : float, default :data:`DEFAULT_THRESHOLD`
        tau in seconds on the no-penalty map (expected time to a safe stop).
    delta : float, optional
        Safety-area threshold passed to :func:`safety_areas` (ignored if ``areas`` is given).
    areas : SafetyAreas, optional
        A precomputed classification of ``maps``.
    stop_cap : bool, default True
        Apply a foot (ingredient 3 below). ``False`` gives the boundary of ingredients 1 and
        2 alone (``foot="none"``), kept as :attr:`AscBoundary.edge_table` either way.
    foot : {"braking", "linear", "quadratic", "none"}, optional
        Which cap ingredient 3 applies (default :data:`DEFAULT_FOOT` when ``stop_cap``):
        ``"linear"``: ``kappa_c s`` (critical damping of the sampled loop), ``"braking"``:
        the zero-command stopping line ``s / (dt/(1 - sigma1) + L dt)``, ``"quadratic"``:
        ``v_top (s / delta_s)^2`` through A (slope 0 at C, as the authors' form, but placed
        by tau), ``"none"``: no cap.
    latency_steps : int, default 0
        Command latency L (model steps) in the braking line.
    x_A_rule : {"row", "continuous"}
        ``"row"``: A where the top grid row's finite values stay at or below tau (linear
        between columns; a staircase in tau on coarse grids, the paper variant);
        ``"continuous"``: :func:`~assistme_study.control.converged.continuous_x_A`.

    Returns
    -------
    AscBoundary

    Notes
    -----
    What the paper's construction alone gives: near the obstacle the no-penalty map is almost
    flat in ``v`` (bumping is free without the penalty), so the level set
    :math:`J_\text{nopen} = \tau` runs nearly vertically and reaches ``v = 0`` well short of the
    terminal state (:attr:`AscBoundary.level_x`); used as a boundary it is a brake wall.
    The boundary is therefore built from two ingredients:

    1. **Feasibility edge (from the penalty map).** For each column ``x`` the highest grid
       speed ``v_F(x)`` below which every state with ``v > 0`` is feasible
       (:func:`safety_areas`), made non-increasing in ``x`` by a running minimum and forced to
       0 at the terminal column. It supplies the *shape* of the boundary, its end at C
       ``(x_C, 0)``, and the safety guarantee: the boundary never enters a safety area.
    2. **Threshold (from the no-penalty map).** A is where the level set
       :math:`J_\text{nopen} = \tau`, restricted to feasible states, crosses the top speed row:
       ``x_A = min(x_A_level, x_F)``, where ``x_F`` is where the feasibility edge leaves
       ``v_top``. It supplies *how early* assistance starts (a larger tau, an earlier A). If the
       level set misses the top row, or crosses it inside the unsafe area, A falls back to
       ``x_F`` (recorded in ``notes``).

    The boundary is the feasibility edge stretched affinely from ``[x_F, x_C]`` onto
    ``[x_A, x_C]``:

    .. math::

        v_\text{bnd}(x) = v_F\!\left(x_F + (x - x_A)\,\frac{x_C - x_F}{x_C - x_A}\right),
        \quad x_A \le x \le x_C,

    which is continuous (piecewise linear), non-increasing to 0 at C, and never above the
    feasibility edge because ``x_A <= x_F``.

    3. **A foot (from the vehicle model).** The result is ``min(v_edge(s), cap(s))`` for one
       of the caps of ``foot``. The braking line is the largest speed from which a zero
       command brings the chair to rest within ``s`` (``sum_k sigma1^k v dt = v dt /
       (1 - sigma1)``, plus ``L`` periods at speed for the latency): it cuts the map boundary
       only where the map is steeper than the chair can brake, and leaves the rest to
       the maps and tau. The linear cap below is the stricter critical-damping slope; the
       quadratic is the authors' shape placed at the threshold's A.

       Linear cap: near C the speed loop is sampled every
       ``dt``: with the limiter active, ``s_{k+1} = s_k - v_k dt`` and
       ``v_{k+1} = sigma1 v_k + sigma2 kappa s_k`` on a boundary of slope ``kappa``. This
       linear loop approaches the wall without overshoot only while its eigenvalues are real,
       i.e. for

       .. math:: \kappa \le \kappa_c = \frac{(1-\sigma_1)^2}{4\,\sigma_2\,\Delta t}
                 \approx 0.239\ \mathrm{s^{-1}}\ \text{(paper's setting)}.

       The feasibility edge is steeper than that next to C, so on its own the closed loop
       overshoots into the obstacle (measured: hit rate 100 % for the expert and the naughty
       child, as without assistance). The boundary is therefore ``min(v_edge(s),
       kappa_c s)``. The cap is derived from sigma1, sigma2 and dt, not fitted to any outcome.
       At the paper's setting it lies below the map boundary almost everywhere (tau then no
       longer sets where assistance starts), which is why it is not the default; which foot
       the closed-loop evidence supports is computed in the report.

    :attr:`AscBoundary.threshold_range` is the range of tau that places A by the level set
    (outside it A falls back, recorded in ``notes``).
    """
    tau = _check_positive("threshold", threshold)
    if foot is None:
        foot = DEFAULT_FOOT if stop_cap else "none"
    if foot not in FEET:
        raise ParameterError(f"foot must be one of {FEET}, got {foot!r}")
    if areas is None:
        areas = safety_areas(maps, delta=delta)
    elif areas.maps is not maps:
        raise ParameterError("areas must be computed from the same maps")
    x, v = maps.x, maps.v
    v_top = float(maps.plant.v_max)
    pos = np.flatnonzero(v > 0)
    notes = []
    edge = _feasibility_edge(maps, areas, pos, v_top, notes)
    x_F, knots_x, knots_v = _edge_knots(x, edge, v_top, notes)
    x_C = float(x[-1])
    j0 = np.where(areas.label == FEASIBLE, maps.J_nopen, np.nan)
    tau_lo, tau_hi = _threshold_range(x, j0[-1], x_F)
    level_x = np.array([_row_crossing(x, j0[i], tau) for i in pos])
    x_A_level, x_A = _place_A(maps, areas, j0, tau, x_F, x_A_rule, notes)
    edge_table = _stretched_edge(knots_x, knots_v, x_A, x_C, v_top)
    table, kappa = _apply_foot(edge_table, foot, maps.plant, latency_steps, v_top, x_C, x_A,
                               notes)
    return AscBoundary(
        table=table,
        edge_table=edge_table,
        cap_slope=float(kappa) if foot in ("linear", "braking") else math.inf,
        foot=foot,
        threshold_range=(tau_lo, tau_hi),
        threshold=tau,
        x_A=float(x_A),
        x_C=x_C,
        x_A_level=float(x_A_level),
        x_F=x_F,
        edge_x=x.copy(),
        edge_v=edge,
        level_v=v[pos].copy(),
        level_x=level_x,
        areas=areas,
        notes=tuple(notes),
    )


def _feasibility_edge(maps: MapPair, areas: SafetyAreas, pos: np.ndarray, v_top: float,
                      notes: list) -> np.ndarray:
    """Ingredient 1: per column the highest positive grid speed below which every state is
    feasible, 0 at the terminal column, made non-increasing in ``x`` by a running minimum."""
    x, v = maps.x, maps.v
    feas = areas.label[pos] == FEASIBLE  # rows: increasing positive speeds
    edge = np.empty(x.size)
    for j in range(x.size):
        bad = np.flatnonzero(~feas[:, j])
        if bad.size == 0:
            edge[j] = v_top
        elif bad[0] == 0:
            edge[j] = 0.0
        else:
            edge[j] = v[pos[bad[0] - 1]]
    if edge[-1] != 0.0:
        notes.append("the terminal column had feasible positive speeds; its edge set to 0")
        edge[-1] = 0.0
    return np.minimum.accumulate(edge)


def _edge_knots(x: np.ndarray, edge: np.ndarray, v_top: float,
                notes: list) -> tuple[float, np.ndarray, np.ndarray]:
    """``(x_F, knots_x, knots_v)``: where the edge leaves ``v_top`` and the edge from there
    to C (from ``x_lo`` at ``v_top`` when the edge is below it everywhere)."""
    top = np.flatnonzero(edge >= v_top)
    if top.size == 0:
        notes.append("the feasibility edge is below v_top in every column; x_F = x_lo")
        x_F = float(x[0])
        knots_x = np.r_[x[0], x]
        knots_v = np.r_[v_top, edge]
    else:
        jf = int(top[-1])
        x_F = float(x[jf])
        knots_x = x[jf:]
        knots_v = edge[jf:]
    return x_F, knots_x, knots_v


def _threshold_range(x: np.ndarray, top_row: np.ndarray, x_F: float) -> tuple[float, float]:
    """The taus for which the top row's level set places A (``threshold_range``)."""
    fin = np.isfinite(top_row) & (x <= x_F + 1e-12)
    if np.any(fin):
        # tau places A by the level set iff the top row stays <= tau from some x <= x_F on:
        # the smallest such tau is the top row's largest value at or after x_F ...
        after = np.isfinite(top_row) & (x >= x_F - 1e-12)
        tau_lo = float(np.nanmax(top_row[after])) if np.any(after) else math.nan
        # ... and above the row's largest feasible value A stops moving (x_A = first column)
        tau_hi = float(np.nanmax(top_row[np.isfinite(top_row)]))
    else:
        tau_lo = tau_hi = math.nan
    return tau_lo, tau_hi


def _place_A(maps: MapPair, areas: SafetyAreas, j0: np.ndarray, tau: float, x_F: float,
             x_A_rule: str, notes: list) -> tuple[float, float]:
    """Ingredient 2: ``(x_A_level, x_A)``, the level set's crossing of the top speed row by
    ``x_A_rule`` and A itself (``x_F`` when the crossing is missing or beyond it)."""
    x = maps.x
    if x_A_rule == "row":
        x_A_level = _row_crossing(x, j0[-1], tau)
    elif x_A_rule == "continuous":
        x_A_level = continuous_x_A(maps, tau, areas)
    else:
        raise ParameterError(f"x_A_rule must be 'row' or 'continuous', got {x_A_rule!r}")
    if math.isnan(x_A_level):
        notes.append(f"the level set J_nopen = {tau:g} s misses the top speed row; x_A = x_F")
        x_A = x_F
    elif x_A_level > x_F:
        notes.append(
            f"the level set J_nopen = {tau:g} s meets the top row at x = {x_A_level:.4f} m, "
            f"beyond the feasibility edge; x_A = x_F = {x_F:.4f} m"
        )
        x_A = x_F
    else:
        x_A = x_A_level
    return x_A_level, x_A


def _stretched_edge(knots_x: np.ndarray, knots_v: np.ndarray, x_A: float, x_C: float,
                    v_top: float) -> TableBoundary:
    """The edge stretched affinely from ``[x_F, x_C]`` onto ``[x_A, x_C]``, as a table in
    the distance to go (the boundary of ingredients 1 and 2)."""
    # pre-images of the edge knots under the affine stretch [x_A, x_C] -> [x_F, x_C]
    if x_C - knots_x[0] <= 0:
        raise ParameterError("degenerate feasibility edge (no room before the terminal state)")
    pre = x_A + (knots_x - knots_x[0]) * (x_C - x_A) / (x_C - knots_x[0])
    s_tab = (x_C - pre)[::-1]
    v_tab = knots_v[::-1].astype(float)
    s_tab[0] = 0.0
    keep = np.r_[True, np.diff(s_tab) > 1e-12]
    return TableBoundary(s=s_tab[keep], v=v_tab[keep], v_top=v_top)


def _apply_foot(edge_table: TableBoundary, foot: str, plant, latency_steps: int, v_top: float,
                x_C: float, x_A: float, notes: list) -> tuple[TableBoundary, float]:
    """Ingredient 3: ``(table, kappa)``, the edge boundary capped by ``foot`` near C and the
    slope of the linear or braking cap (the critical-damping slope for the other feet)."""
    kappa = (1.0 - plant.sigma1) ** 2 / (4.0 * plant.sigma2 * plant.dt)
    table = edge_table
    if foot == "braking":
        kappa = 1.0 / (plant.dt / (1.0 - plant.sigma1) + int(latency_steps) * plant.dt)
    if foot == "quadratic":
        es = edge_table.s
        grid = np.unique(np.r_[es, np.linspace(0.0, es[-1], 201)])
        capped = np.minimum(edge_table.speed(grid), v_top * (grid / es[-1]) ** 2)
        capped[0], capped[-1] = 0.0, v_top
        capped = np.maximum.accumulate(capped)
        table = TableBoundary(s=grid, v=capped, v_top=v_top)
    elif foot in ("linear", "braking"):
        # min of two piecewise-linear functions, on the edge's knots, a fine grid and the
        # crossings of the cap line with each edge segment (so the table is exact)
        es, ev = edge_table.s, edge_table.v
        ds, dv = np.diff(es), np.diff(ev)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ev[:-1] - kappa * es[:-1]) / (kappa * ds - dv)
        cross = es[:-1] + ds * np.where((t > 0) & (t < 1), t, np.nan)
        s_top = max(es[-1], v_top / kappa)   # where the capped boundary reaches v_top
        grid = np.unique(np.r_[es, cross[np.isfinite(cross)], s_top])
        grid = grid[grid <= s_top]
        capped = np.minimum(edge_table.speed(grid), kappa * grid)
        capped[-1] = v_top
        table = TableBoundary(s=grid, v=capped, v_top=v_top)
        if s_top > es[-1] + 1e-12:
            notes.append(
                f"{foot} cap {kappa:.4f} 1/s: the boundary reaches v_top only "
                f"{s_top:.3f} m before C (x = {x_C - s_top:.3f} m), earlier than the "
                f"threshold's A at x = {x_A:.3f} m; tau no longer sets where assistance starts")
    return table, kappa


@dataclass(frozen=True)
class BoundaryFit:
    """Least-squares fit of :class:`PowerBoundary` to a table boundary.

    Attributes
    ----------
    boundary : PowerBoundary
        The fitted closed form.
    x_A : float
        ``x_C - delta_s`` in map coordinates (NaN if the target had no ``x_C``).
    rmse, max_abs_error : float
        Errors (m/s) over the evaluation grid ``s in [0, span]``.
    authors_rmse : float
        RMSE of the authors' deployed form (delta_s = 0.85 m, N = 2) on the same grid.
    """

    boundary: PowerBoundary
    x_A: float
    rmse: float
    max_abs_error: float
    authors_rmse: float
    span: float
    n_points: int

    @property
    def exponent(self) -> float:
        return self.boundary.exponent

    @property
    def delta_s(self) -> float:
        return self.boundary.delta_s


def fit_power_boundary(
    target: TableBoundary | AscBoundary, *, span: float | None = None, n_points: int = 400
) -> BoundaryFit:
    r"""Fit :math:`v_\text{top}(s/\Delta s)^N` to ``target`` by least squares over Delta s, N.

    Parameters
    ----------
    target : TableBoundary or AscBoundary
        The map-derived boundary.
    span : float, optional
        Residuals are taken on ``n_points`` equally spaced ``s`` in ``[0, span]``;
        default ``1.5 * target.delta_s`` (so that a too-shallow region is penalised too).
    n_points : int, default 400

    Returns
    -------
    BoundaryFit

    Notes
    -----
    Solved with :func:`scipy.optimize.least_squares` (trust-region reflective, bounds
    ``0.01 <= delta_s <= 10 * target.delta_s``, ``0.1 <= N <= 10``), started from
    ``(target.delta_s, 2)``.
    """
    from scipy.optimize import least_squares

    if span is None:
        span = 1.5 * target.delta_s
    span = _check_positive("span", span)
    if int(n_points) < 3:
        raise ParameterError(f"n_points must be >= 3, got {n_points!r}")
    s = np.linspace(0.0, span, int(n_points))
    y = target.speed(s)
    v_top = target.v_top

    def resid(p):
        return PowerBoundary(delta_s=p[0], exponent=p[1], v_top=v_top).speed(s) - y

    d0 = target.delta_s
    res = least_squares(
        resid, x0=[d0, 2.0], bounds=([0.01, 0.1], [10 * d0, 10.0]), method="trf", x_scale=[d0, 1]
    )
    best = PowerBoundary(delta_s=float(res.x[0]), exponent=float(res.x[1]), v_top=v_top)
    err = best.speed(s) - y
    authors = PowerBoundary(delta_s=0.85, exponent=2.0, v_top=v_top).speed(s) - y
    x_C = getattr(target, "x_C", math.nan)
    return BoundaryFit(
        boundary=best,
        x_A=float(x_C - best.delta_s),
        rmse=float(np.sqrt(np.mean(err**2))),
        max_abs_error=float(np.max(np.abs(err))),
        authors_rmse=float(np.sqrt(np.mean(authors**2))),
        span=span,
        n_points=int(n_points),
    )
