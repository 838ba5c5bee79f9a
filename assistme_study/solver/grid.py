"""State and control grids (spec §3) and the terminal set (spec §5)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from .params import WheelchairParams

__all__ = ["Grid", "make_grid", "TerminalSet"]

_SNAP = 1e-9  # relative slack for floor/ceil of ratios that are integers in exact arithmetic


def _floor(q: float) -> int:
    return math.floor(q + _SNAP * max(1.0, abs(q)))


def _ceil(q: float) -> int:
    return math.ceil(q - _SNAP * max(1.0, abs(q)))


@dataclass(frozen=True, eq=False)
class Grid:
    """The (x, v) state grid and the control grid u at refinement ``refine``.

    Attributes
    ----------
    params : WheelchairParams
        Parameters the grid was built from.
    refine : int
        Refinement factor r (Δu, Δv and Δx are the paper's steps divided by r).
    du, dv, dx : float
        Control, speed and position steps.
    x : ndarray, shape (n_x,)
        Positions ``i·dx``, i = i_lo..i_hi.
    v : ndarray, shape (n_v,)
        Speeds ``j·dv``, j = j_lo..j_hi (contains 0 exactly).
    u : ndarray, shape (n_u,)
        Supervisory controls ``k·du``.
    j_lo : int
        Integer index of ``v[0]`` on the Δv lattice (``v = (j_lo + row)·dv``).
    i_lo : int
        Integer index of ``x[0]`` on the Δx lattice.
    """

    params: WheelchairParams
    refine: int
    du: float
    dv: float
    dx: float
    x: np.ndarray = field(repr=False)
    v: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    j_lo: int
    i_lo: int

    @property
    def n_x(self) -> int:
        """Number of positions."""
        return self.x.size

    @property
    def n_v(self) -> int:
        """Number of speeds."""
        return self.v.size

    @property
    def n_u(self) -> int:
        """Number of controls."""
        return self.u.size

    @property
    def n_states(self) -> int:
        """Number of grid states n_v·n_x (terminal included)."""
        return self.n_x * self.n_v

    @property
    def shape(self) -> tuple[int, int]:
        """Shape ``(n_v, n_x)`` of a cost map."""
        return (self.n_v, self.n_x)

    @property
    def x_lo(self) -> float:
        """Smallest position (m)."""
        return float(self.x[0])

    @property
    def x_hi(self) -> float:
        """Largest position, the obstacle (m)."""
        return float(self.x[-1])

    @property
    def v_lo(self) -> float:
        """Smallest speed on the grid (m/s)."""
        return float(self.v[0])

    @property
    def v_hi(self) -> float:
        """Largest speed on the grid (m/s)."""
        return float(self.v[-1])

    @property
    def j_zero(self) -> int:
        """Row of ``v = 0``."""
        return -self.j_lo

    def __repr__(self) -> str:
        return (
            f"Grid(refine={self.refine}, n_x={self.n_x}, n_v={self.n_v}, n_u={self.n_u}, "
            f"dx={self.dx:.6g}, dv={self.dv:.6g}, du={self.du:.6g})"
        )


#: Largest grid refinement: r multiplies the states by r^2 and the controls by r (4,316 x 6
#: at r = 1); at r = 100 one map needs about 57 GiB (``solver.costmap.memory_estimate``), and
#: the memory check refuses a refinement the machine cannot hold long before this bound.
MAX_REFINE = 100


def make_grid(params: WheelchairParams | None = None, refine: int = 1) -> Grid:
    """Build the grids of the paper's setting, optionally refined.

    Parameters
    ----------
    params : WheelchairParams, optional
        Vehicle parameters (default: the paper's).
    refine : int, default 1
        Refinement factor r >= 1: Δu = params.du / r, Δv = σ1·Δu·σ2, Δx = Δv·Δt.

    Returns
    -------
    Grid

    Raises
    ------
    ParameterError
        If ``refine`` is not a positive integer or the parameters give an empty grid.

    Notes
    -----
    x_lo = ceil(bumper_lo/Δx)·Δx, x_hi = floor((range_max + bumper_margin)/Δx)·Δx;
    v_lo = ceil(v_min/Δv)·Δv, v_hi = floor(v_max/Δv)·Δv, both also bounded by
    ±(x_hi − x_lo)/Δt; u from ceil(v_min/Δu)·Δu to floor(v_max/Δu)·Δu. Because
    Δx = Δv·Δt, x + v·Δt is always a grid position (before clipping).

    Examples
    --------
    >>> g = make_grid()
    >>> g.n_x, g.n_v, g.n_u, g.n_states
    (166, 26, 6, 4316)
    """
    params = WheelchairParams() if params is None else params
    if not isinstance(params, WheelchairParams):
        raise ParameterError(f"params must be a WheelchairParams or None, got {params!r}")
    if isinstance(refine, bool) or not isinstance(refine, int | np.integer) or not (
            1 <= refine <= MAX_REFINE):
        raise ParameterError(f"refine must be a whole number in [1, {MAX_REFINE}], got "
                             f"{refine!r}")
    refine = int(refine)
    s1, s2 = params.sigma1, params.sigma2
    if not (s2 > 0 and s1 > 0):
        raise ParameterError(
            f"the parameters give sigma1={s1!r}, sigma2={s2!r}; both must be > 0 for a grid"
        )
    du = params.du / refine
    dv = s1 * du * s2
    dx = dv * params.dt
    i_lo = _ceil(params.bumper_lo / dx)
    i_hi = _floor(params.x_bumper_hi / dx)
    if i_hi <= i_lo:
        raise ParameterError("the position grid is empty (check bumper_lo, range_max)")
    span_v = (i_hi - i_lo) * dx / params.dt
    j_lo = max(_ceil(params.v_min / dv), _ceil(-span_v / dv))
    j_hi = min(_floor(params.v_max / dv), _floor(span_v / dv))
    if not (j_lo <= 0 <= j_hi):
        raise ParameterError("the speed grid must contain v = 0 (check v_min, v_max)")
    k_lo, k_hi = _ceil(params.v_min / du), _floor(params.v_max / du)
    if k_hi < k_lo:
        raise ParameterError("the control grid is empty (check du, v_min, v_max)")
    x = np.arange(i_lo, i_hi + 1) * dx
    v = np.arange(j_lo, j_hi + 1) * dv
    u = np.arange(k_lo, k_hi + 1) * du
    for arr in (x, v, u):
        arr.setflags(write=False)
    return Grid(params, refine, du, dv, dx, x, v, u, int(j_lo), int(i_lo))


@dataclass(frozen=True)
class TerminalSet:
    """Definition of the terminal set "at rest at the obstacle".

    Parameters
    ----------
    kind : {"cell", "physical"}
        ``"cell"`` (the paper's): the single grid cell (x_hi, 0) at whatever refinement.
        ``"physical"``: every grid state with x_hi − x <= ``x_tol`` and |v| <= ``v_tol``
        (closed set), so refined grids resolve the same physical target.
    x_tol, v_tol : float, optional
        Tolerances (m, m/s) of the physical set; default half the paper-grid cell
        (Δx₁/2, Δv₁/2), i.e. the states that snap to (x_hi, 0) on the paper grid.
        At refinement 1 the physical set is the single cell.
    """

    kind: str = "cell"
    x_tol: float | None = None
    v_tol: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("cell", "physical"):
            raise ParameterError(f"terminal must be 'cell' or 'physical', got {self.kind!r}")
        for name in ("x_tol", "v_tol"):
            val = getattr(self, name)
            if val is not None and not (math.isfinite(val) and val >= 0):
                raise ParameterError(f"{name} must be a finite number >= 0, got {val!r}")

    def tolerances(self, grid: Grid) -> tuple[float, float]:
        """Return the (x_tol, v_tol) in use on ``grid``."""
        base = make_grid(grid.params, 1)
        x_tol = base.dx / 2 if self.x_tol is None else self.x_tol
        v_tol = base.dv / 2 if self.v_tol is None else self.v_tol
        return float(x_tol), float(v_tol)

    def mask(self, grid: Grid) -> np.ndarray:
        """Boolean mask, shape ``(n_v, n_x)``, of the terminal states on ``grid``."""
        m = np.zeros(grid.shape, dtype=bool)
        if self.kind == "cell":
            m[grid.j_zero, -1] = True
            return m
        x_tol, v_tol = self.tolerances(grid)
        slack = 1e-9
        near_x = grid.x_hi - grid.x <= x_tol * (1 + slack) + slack * grid.dx
        slow = np.abs(grid.v) <= v_tol * (1 + slack) + slack * grid.dv
        m[np.ix_(slow, near_x)] = True
        m[grid.j_zero, -1] = True
        return m
