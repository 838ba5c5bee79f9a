r"""Reachability over ``(s, v)`` and the pending commands: the bound behind
:func:`~assistme_study.control.certificate.certify`.

**The loop analysed** is the one :func:`~assistme_study.control.closedloop.simulate_chair`
runs: distance to go ``s >= 0`` (clipped at 0: contact), speed ``v``, the ``d`` pending
commands, :math:`s_{k+1} = \max(0, s_k - v_k\Delta t)`,
:math:`v_{k+1} = \mathrm{clip}(\sigma_1 v_k + \sigma_2 \mathrm{clip}(u_k, v_\text{lo},
v_\text{hi}), v_\text{lo}, v_\text{hi})`, ``u_k`` the command computed ``d`` periods earlier from a
measured speed within ``e_v`` of the true one and a held range reading (error at most
``e_r``, at most ``L`` periods old outside the blind zone ``s < r_min + e_r``).

**The abstraction, and why it is sound.** The ``(s, v)`` plane is cut into cells (column 0
is ``s = 0`` itself, column ``j >= 1`` is ``(s_{j-1}, s_j]``; the cells grow geometrically away
from ``s = 0`` and ``v = 0``, widths ``rel`` (1 %) of their distance from 0, so the
over-approximation of one period is a fraction of the speed that the chair's braking
outweighs, and the commands bounds are rounded up onto the speed edges).
For every cell the computation keeps an upper bound on each pending command of the states
that can be in it (``-inf``: no state can). A cell's successors are bounded by its corners,
because the plant is monotone (a larger speed or pending command gives a larger next speed and
a shorter next distance): ``s'`` in ``[max(0, s_lo - v_hi_cell dt), max(0, s_hi - v_lo_cell dt)]``
and ``v' <= sigma1 v_hi_cell + sigma2 q_1``. The commands a cell can issue are bounded by the
controller's command at full stick, at the largest distance reading and the smallest speed
reading consistent with the cell (``controllers must be monotone limiters``: the command never
exceeds the demand, does not decrease with the distance reading or the demand and does not
increase with the speed reading; checked on the grid, a controller that is not is refused).
Every speed below a reached one counts as reached too (the demand can be any lower value, and
the chair can have slowed anywhere), which only adds states. The largest reading consistent
with a cell uses the travel during the hold: with ``V`` the largest reachable speed at or below
a distance (made non-decreasing and ``0.5/dt``-Lipschitz), a reading at most ``L`` periods old
was taken at most ``g^L(s)`` away, ``g(y)`` the largest ``x`` with ``x - V(x) dt <= y``, and
one older than that (the blind zone) at most ``g^(L+1)(r_min + e_r)``. ``V`` comes from the
computed set itself: the computation is iterated until the speeds it reaches are within the
ones assumed (a post-fixed point; from below, or from a certified boundary's guess), at which
every trajectory of the real loop stays inside the computed set (induction over time: its
history is inside, so its readings are within the bounds used). A bound above the limit is
recomputed on grids 2 and 4 times finer (each is a bound; the smallest is reported, and the
margins are computed on the grid that gave it): on a coarse grid the over-approximation can
feed on itself (wider speeds, older readings held from farther, larger commands) to a bound
far above what a finer grid gives. The chair enters from beyond ``s_far`` (where any speed up
to ``v_hi`` and any pending command may be), or starts at rest anywhere.
The worst contact speed is the largest speed of a reached cell at ``s = 0`` or of one that can
reach ``s = 0`` within one period.

**A law that knows its pending commands** (the certified law as the node runs it,
``pending="known"``). Its command is a function of its own prediction of the state the command
takes effect in, and that prediction uses the very commands the chair will apply; so the
abstraction runs on the *predicted* state ``P_k = X_{k+d}`` (``X`` the true state), whose loop
has nothing pending: ``P_{k+1} = (max(0, s_P - v_P dt), sigma1 v_P + sigma2 u_k)``. The reached
predicted states are the reached true states, ``d`` periods on. The command of a predicted
cell is bounded by the law's cap (``cap_predicted``, monotone) at the largest distance bound and
the smallest speed bound the law can form there: with the certificate's bounds ``e_v``, and the
law's own ``e_v'``, the speed bound is at least ``v_P - sigma1^d max(0, e_v - e_v')``; the
distance bound at most ``s_P + max(0, max_x (s_hat(x) - x)) + dt max(0, e_v - e_v')
sum_{i<d} sigma1^i``, over the current distances ``x`` a chair ``d`` periods before ``P`` can
have (from ``d`` periods of reversing to ``g^d(s_P)``), ``s_hat(x)`` the law's distance bound at
the largest reading consistent with ``x`` (as above). At another latency than the law's own,
the law is run with its pending inputs at their least (``v_lo``: its command only grows as they
fall), which is sound and loose. The result is an upper bound (the abstraction only adds
behaviour); how tight it is shows in the agreement with the worst-case drivers of
:func:`~assistme_study.control.closedloop.evaluate_on_chair` (tested: the simulated contact
never exceeds it).

The steps, in the order :func:`worst_case_contact` takes them: the law as analysed
(:func:`_law_as_analysed`), the cells (:class:`_Grid`), the command bounds of a cell for an
assumed travel (:class:`_ReadingCaps`, :class:`_PredictedCaps`), the least fixed point of the
successor map for those bounds (:class:`_Worklist`), and the Kleene iteration on the travel
(:func:`_kleene`).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .certified import SensorBounds

__all__ = ["REL", "Reach", "worst_case_contact"]

#: Relative cell size of the reachability grid (see :func:`worst_case_contact`).
REL = 0.01


@dataclass(frozen=True)
class Reach:
    """Result of :func:`worst_case_contact` (the reachable set and its worst contact)."""

    worst_contact: float
    top_speed: np.ndarray      # per column: the largest reachable speed (-inf: none)
    s_edges: np.ndarray        # right ends of the columns (column 0 = 0)
    rounds: int
    sweeps: int
    n_cells: int
    complete: bool = True      # False: stopped at a contact above ``stop_above``


def _controller_cap(controller, s_m, v_m, v_d):
    """The controller's forward command at readings ``s_m``, ``v_m`` and demand ``v_d``."""
    out = controller.command_many(s_m, v_m, v_d, 0.0)
    return np.asarray(out[0], dtype=float)


def _edges(top: float, first: float, ratio: float, cap: float) -> np.ndarray:
    """Cell edges ``0 < first < ...`` up to ``top``: geometric (widths ``ratio`` times the
    distance from 0), widths at most ``cap``."""
    out = [0.0, first]
    while out[-1] < top:
        out.append(out[-1] + min(cap, max(first, (ratio - 1.0) * out[-1])))
    out[-1] = top
    return np.asarray(out)


def _column(s_hi: np.ndarray, s):
    """Column containing distance ``s`` (>= 0) for right ends ``s_hi``; ``s_hi.size``: beyond."""
    return np.searchsorted(s_hi, np.asarray(s, dtype=float) - 1e-12, side="left")


@dataclass(frozen=True)
class _Grid:
    """The cells of the ``(s, v)`` plane, the loop's constants and each cell's successor
    columns (``s'`` in ``[max(0, s_lo - v_hi dt), s_hi - v_lo dt]``)."""

    s1: float
    s2: float
    dt: float
    v_lo: float
    v_hi: float
    s_max: float
    s_far: float
    s_hi: np.ndarray           # right ends; column 0 is s = 0
    s_lo: np.ndarray
    width: np.ndarray
    ve: np.ndarray             # speed cell edges, v_lo .. v_hi
    v_cell_lo: np.ndarray
    v_cell_hi: np.ndarray
    J: int
    n_v: int
    c_rest: int                # the speed cell of rest
    col_a: np.ndarray          # [column, speed cell]: first successor column
    col_b: np.ndarray          # ... last successor column (J: beyond s_far)

    def col_of(self, s):
        """Column containing distance s (>= 0); J = beyond s_far."""
        return _column(self.s_hi, s)

    def cell_of(self, v):
        """Speed cell containing v (v_hi into the last cell)."""
        return np.clip(np.searchsorted(self.ve, v, side="right") - 1, 0, self.n_v - 1)

    def hold_reach(self, vhat, s_from, periods):
        """Largest distance the chair can have been at ``periods`` periods ago, for current
        distances ``s_from``: ``g^periods(s)``, ``g(s)`` the largest ``r`` with
        ``r - Vhat(r) dt <= s`` (the inverse of the fastest descent; ``Vhat`` is
        ``0.5 / dt``-Lipschitz, so the fixed-point iteration ``r = s + Vhat(r) dt`` contracts)."""
        ext = np.r_[vhat, self.v_hi]
        s = np.array(s_from, dtype=float)
        for _ in range(int(periods)):
            r = s.copy()
            for _ in range(200):
                nxt = s + self.dt * ext[np.minimum(self.col_of(r), self.J)]
                if np.all(nxt <= r + 1e-12):
                    break
                r = np.maximum(r, nxt)
            s = r
        return s

    def envelope(self, top_speed):
        """``Vhat``: non-decreasing in s, at least every reachable speed at or below s, rising
        by at most ``0.5 / dt`` per metre (a step up is spread over the columns before it)."""
        J = self.J
        vt = np.maximum.accumulate(np.maximum(top_speed, 0.0))
        w = vt.copy()
        nxt = self.v_hi  # the far region beyond
        for j in range(J - 1, -1, -1):
            w[j] = max(w[j], nxt - 0.5 * self.width[min(j + 1, J - 1)] / self.dt)
            nxt = w[j]
        return np.maximum(w, np.r_[w[1:], self.v_hi])

    def quantise_up(self, u):
        """Command bounds rounded up onto the speed edges (sound; few distinct values, so the
        fixed point is reached in few steps)."""
        return self.ve[np.clip(np.searchsorted(self.ve, u - 1e-12, side="left"), 0, self.n_v)]

    def speeds(self, reach_top):
        """The largest reached speed of every column (0 where none is reached)."""
        return np.where(reach_top >= 0, self.v_cell_hi[np.maximum(reach_top, 0)], 0.0)

    def contact(self, reach_top) -> float:
        """Worst contact: reached at s = 0, or able to reach s = 0 within one period."""
        worst = 0.0
        if reach_top[0] >= 0:
            worst = max(worst, float(self.v_cell_hi[reach_top[0]]))
        for j in range(1, self.J):
            if reach_top[j] < 0:
                continue
            vt = self.v_cell_hi[: reach_top[j] + 1]
            arrive = vt[self.s_lo[j] <= vt * self.dt]
            if arrive.size:
                worst = max(worst, float(arrive.max()))
        return worst


def _far_edge(controller, plant, bounds: SensorBounds, d: int, s_far: float | None) -> float:
    """``s_far`` (beyond it every state is reachable): given, or the controller's region depth
    plus the sensor and latency margins plus 0.3 m; at most the track."""
    s_max = float(plant.x_hi - plant.x_lo)
    if s_far is None:
        depth = float(getattr(getattr(controller, "boundary", None), "delta_s", 1.0) or 1.0)
        if not math.isfinite(depth):
            depth = 1.0
        s_far = (depth + bounds.range_error + (bounds.loss_run + d + 2) * float(plant.v_hi)
                 * float(plant.dt) + 0.3)
    return min(float(s_far), s_max)


def _grid(plant, s_far: float, rel: float) -> _Grid:
    """The cells up to ``s_far``: widths ``rel`` of the distance from 0 (at least 0.5 mm,
    0.5 mm/s; at most 1 cm, 5 mm/s; 1 cm/s backwards, 4 ``rel``), and their successors."""
    dt, v_lo, v_hi = float(plant.dt), float(plant.v_lo), float(plant.v_hi)
    s_max = float(plant.x_hi - plant.x_lo)
    s_hi = _edges(s_far, 5e-4, 1.0 + rel, 0.01)          # right ends; column 0 is s = 0
    J = s_hi.size
    s_lo = np.r_[0.0, s_hi[:-1]]
    vpos = _edges(v_hi, 5e-4, 1.0 + rel, 0.005)
    vneg = -_edges(-v_lo, 1e-3, 1.0 + 4 * rel, 0.02)[::-1]
    ve = np.r_[vneg[:-1], vpos]                            # speed cell edges, v_lo .. v_hi
    v_cell_lo, v_cell_hi = ve[:-1], ve[1:]
    # successor columns of every cell, once: s' in [max(0, s_lo - v_hi dt), s_hi - v_lo dt]
    col_a = _column(s_hi, np.maximum(0.0, s_lo[:, None] - v_cell_hi[None, :] * dt))
    col_b = np.minimum(_column(s_hi, np.minimum(np.maximum(0.0, s_hi[:, None]
                                                          - v_cell_lo[None, :] * dt), s_max)), J)
    return _Grid(s1=float(plant.sigma1), s2=float(plant.sigma2), dt=dt, v_lo=v_lo, v_hi=v_hi,
                 s_max=s_max, s_far=s_far, s_hi=s_hi, s_lo=s_lo, width=s_hi - s_lo, ve=ve,
                 v_cell_lo=v_cell_lo, v_cell_hi=v_cell_hi, J=J, n_v=ve.size - 1,
                 c_rest=int(np.searchsorted(ve, 0.0, side="right") - 1), col_a=col_a,
                 col_b=col_b)


@dataclass(frozen=True)
class _ReadingCaps:
    """Command bounds of a controller called with its readings (and no pending commands):
    ``U[j, c]`` at the largest distance reading and the smallest speed reading of cell
    ``(j, c)``, at full stick."""

    controller: object
    grid: _Grid
    bounds: SensorBounds
    v_max: float

    @property
    def zone(self) -> float:
        """A stale reading needs the chair in the blind zone within the last L + 1 periods;
        it may have backed off since."""
        b, g = self.bounds, self.grid
        return b.r_min + b.range_error + b.loss_run * abs(g.v_lo) * g.dt

    def readings(self, vh, right, left):
        """The largest reading consistent with a current distance in ``(left, right]``."""
        b, g, L, e_r = self.bounds, self.grid, self.bounds.loss_run, self.bounds.range_error
        sm = np.minimum(b.r_max, g.hold_reach(vh, right, L) + e_r)
        s_z = float(g.hold_reach(vh, np.array([b.r_min + e_r]), L + 1)[0]) + e_r
        sm = np.where(left < self.zone, np.maximum(sm, min(s_z, b.r_max)), sm)
        # non-decreasing in s (a larger bound is only more conservative)
        return np.maximum.accumulate(np.maximum(sm, b.r_min))

    def of(self, top_speed):
        """U[j, c]: the largest command a state in cell (j, c) can issue (unclipped)."""
        b, g, e_v = self.bounds, self.grid, self.bounds.speed_error
        sm = self.readings(g.envelope(top_speed), g.s_hi, g.s_lo)
        S = np.broadcast_to(sm[:, None], (g.J, g.n_v))
        Vm = np.broadcast_to(g.v_cell_lo[None, :] - e_v, (g.J, g.n_v))
        U = _controller_cap(self.controller, S, Vm, self.v_max)
        nan_cols = g.s_hi > b.r_max - b.range_error - (b.loss_run + 1) * g.dt * g.v_hi
        if np.any(nan_cols):
            un = _controller_cap(self.controller, np.full(g.n_v, np.nan), g.v_cell_lo - e_v,
                                 self.v_max)
            U = np.where(nan_cols[:, None], np.maximum(U, un[None, :]), U)
        return U, S, Vm

    def check(self, U, S, Vm) -> None:
        """Refuse a controller that is not a monotone limiter on the grid."""
        _check_monotone(self.controller, U, S, Vm, self.v_max)


@dataclass(frozen=True)
class _PredictedCaps:
    """Command bounds of the certified law in predicted coordinates (module docstring): the
    law's cap at the largest distance bound and the smallest speed bound it can form."""

    readings: _ReadingCaps
    cb: object                 # the certified boundary whose law the controller runs
    d: int
    dv: float                  # the certificate's speed error beyond the law's own
    geo: float                 # sum_{i<d} sigma1^i
    x_hi: np.ndarray           # current-distance columns, beyond s_far as well
    x_lo: np.ndarray
    fb_cap: np.ndarray         # the command without a valid reading, per speed cell

    @classmethod
    def build(cls, readings: _ReadingCaps, cb, d: int, rel: float) -> _PredictedCaps:
        """The law's bounds are cb.bounds; the certificate's may be wider (margins)."""
        g, b = readings.grid, readings.bounds
        dv = max(0.0, b.speed_error - cb.bounds.speed_error)
        geo = sum(g.s1 ** i for i in range(d))
        # current distances beyond s_far as well: the chair is up to d periods behind P
        x_top = g.s_far + (d + b.loss_run + 2) * g.v_hi * g.dt + 0.05
        x_hi = _edges(x_top, 5e-4, 1.0 + rel, 0.01)
        x_lo = np.r_[0.0, x_hi[:-1]]
        fb_cap = _controller_cap(readings.controller, np.full(g.n_v, np.nan),
                                 g.v_cell_lo - b.speed_error, readings.v_max)
        return cls(readings=readings, cb=cb, d=d, dv=dv, geo=geo, x_hi=x_hi, x_lo=x_lo,
                   fb_cap=fb_cap)

    def of(self, top_speed):
        """U[j, c] in predicted coordinates: the law's command at the largest distance bound
        and the smallest speed bound it can form for a predicted state in cell (j, c)."""
        g, b, d, cb = self.readings.grid, self.readings.bounds, self.d, self.cb
        x_hi, x_lo = self.x_hi, self.x_lo
        vh = g.envelope(top_speed)
        sm = self.readings.readings(vh, x_hi, x_lo)
        gap = cb.distance_bound(sm) - x_lo        # largest s_hat - x over each x column
        # the current distance of a predicted state in column j: at most d periods of the
        # fastest approach before, at least d periods of reversing
        reach_hi = g.hold_reach(vh, g.s_hi, d) if d else g.s_hi
        ka = np.searchsorted(x_hi, np.maximum(g.s_lo - d * abs(g.v_lo) * g.dt, 0.0) - 1e-12)
        kb = np.minimum(np.searchsorted(x_hi, reach_hi - 1e-12), x_hi.size - 1)
        run_max = np.array([gap[a:b + 1].max() for a, b in zip(ka, kb, strict=True)])
        s_bound = g.s_hi + np.maximum(run_max, 0.0) + self.dv * g.dt * self.geo
        v_bound = g.v_cell_lo - g.s1 ** d * self.dv
        S = np.broadcast_to(s_bound[:, None], (g.J, g.n_v))
        Vb = np.broadcast_to(v_bound[None, :], (g.J, g.n_v))
        U = np.minimum(cb.cap_predicted(S, Vb), self.readings.v_max)
        nan_cols = reach_hi > b.r_max - b.range_error - (b.loss_run + 1) * g.dt * g.v_hi
        if np.any(nan_cols):
            U = np.where(nan_cols[:, None], np.maximum(U, self.fb_cap[None, :]), U)
        return U, S, Vb

    def check(self, U, S, Vb) -> None:
        """Refuse a controller that is not the certified law, or whose cap is not monotone."""
        r, g = self.readings, self.readings.grid
        _check_predictive(r.controller, self.cb, g.s_hi, g.v_cell_lo, r.v_max, g.v_lo, g.v_hi)


class _Worklist:
    """Least fixed point of the abstract successor map for the command bounds ``U``: a
    worklist over columns, nearest-to-the-obstacle last (most successors lie closer).

    ``Q[j, c]`` holds the pending bounds of the states in cell ``(j, c)`` (downward closed in
    the speed), ``A`` the contributions not yet merged, ``flagged`` the columns they enlarge.
    ``d_run`` pending commands are tracked (0: predicted coordinates, the cell's own command
    is applied at once)."""

    def __init__(self, grid: _Grid, U: np.ndarray, d_run: int):
        J, n_v = grid.J, grid.n_v
        self.grid, self.U, self.d_run = grid, U, d_run
        self.dq = dq = max(d_run, 1)
        self.Q = np.full((J, n_v, dq), -np.inf)           # pending bounds (downward closed)
        self.A = np.full((J + 1, n_v, dq), -np.inf)       # contributions not yet merged
        self.flagged = np.zeros(J + 1, dtype=bool)
        self.s1v = grid.s1 * grid.v_cell_hi
        self.zeros1 = np.zeros((n_v, 1))

    def contribute(self, cols, tops, qs):
        """Point contributions (column, top cell, pending bounds); flag the columns whose
        set they enlarge."""
        A, Q, flagged = self.A, self.Q, self.flagged
        keep = cols < self.grid.J
        cols, tops, qs = cols[keep], tops[keep], qs[keep]
        if cols.size == 0:
            return []
        for k in range(self.dq):
            np.maximum.at(A[:, :, k], (cols, tops), qs[:, k])
        new = (qs > Q[cols, tops]).any(axis=1)
        fresh = np.unique(cols[new])
        fresh = fresh[~flagged[fresh]]
        flagged[fresh] = True
        return fresh.tolist()

    @staticmethod
    def expand(ca, cb, tops, qs):
        """One point contribution per column of each range ``[ca, cb]``."""
        n = cb - ca + 1
        cols = np.repeat(ca, n) + (np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n))
        return cols, np.repeat(tops, n), np.repeat(qs, n, axis=0)

    def merge(self, j) -> bool:
        """Fold column ``j``'s pending contributions into its set (downward closed)."""
        A, Q = self.A, self.Q
        acc = np.maximum.accumulate(A[j][::-1], axis=0)[::-1]
        new = np.maximum(Q[j], acc)
        grew = bool(np.any(new > Q[j]))
        Q[j] = new
        A[j] = -np.inf
        self.flagged[j] = False
        return grew

    def successors(self, j, top):
        """Successor ranges of the cells of column ``j`` up to speed cell ``top``: first and
        last column, top speed cell, pending bounds."""
        g, U = self.grid, self.U
        cells = np.arange(top + 1)
        q = self.Q[j, cells]
        if self.d_run == 0:
            hi = self.s1v[cells] + g.s2 * U[j, cells]
            qn = self.zeros1[cells]
        else:
            hi = self.s1v[cells] + g.s2 * q[:, 0]
            qn = np.concatenate([q[:, 1:], U[j, cells][:, None]], axis=1)
        tops = np.searchsorted(g.ve, np.minimum(hi, g.v_hi), side="right") - 1
        return g.col_a[j, cells], g.col_b[j, cells], np.clip(tops, 0, g.n_v - 1), qn

    def seed(self) -> None:
        """The sources: the far region (every speed, any pending command) entering from the
        columns beyond s_far, and rest anywhere with nothing pending."""
        g, A = self.grid, self.A
        hi_far = g.cell_of(np.clip(g.s1 * g.v_cell_hi + g.s2 * g.v_hi, g.v_lo, g.v_hi))
        for sf in g.s_far + np.arange(1, int(math.ceil(g.v_hi * g.dt / 0.01)) + 3) * 0.01:
            ca = g.col_of(np.maximum(0.0, sf - 0.01 - g.v_cell_hi * g.dt))
            cb = np.minimum(g.col_of(np.maximum(0.0, sf - g.v_cell_lo * g.dt)), g.J)
            self.contribute(*self.expand(ca, cb, hi_far, np.full((g.n_v, self.dq), g.v_hi)))
        self.flagged[:] = False
        # at rest anywhere, nothing pending
        A[:g.J, g.c_rest, :] = np.maximum(A[:g.J, g.c_rest, :], 0.0)
        self.flagged[:g.J] = True

    def top(self, j) -> int:
        """The largest reached speed cell of column ``j`` (-1: none)."""
        return int(np.isfinite(self.Q[j, :, 0]).sum()) - 1

    def settle(self, j) -> int:
        """The column's own fixed point (slow states stay in it); its top speed cell."""
        Q = self.Q
        for _ in range(10_000):
            top = self.top(j)
            if top < 0:
                break
            ca, cb, tops, qn = self.successors(j, top)
            own = (ca <= j) & (j <= cb)
            if not np.any(own):
                break
            acc = np.full((self.grid.n_v, self.dq), -np.inf)
            for k in range(self.dq):
                np.maximum.at(acc[:, k], tops[own], qn[own, k])
            acc = np.maximum.accumulate(acc[::-1], axis=0)[::-1]
            new = np.maximum(Q[j], acc)
            if not np.any(new > Q[j]):
                break
            Q[j] = new
        return self.top(j)

    def spread(self, j, top) -> list:
        """Contribute column ``j``'s successors to the other columns; those they enlarge."""
        ca, cb, tops, qn = self.successors(j, top)
        cols, tt, qq = self.expand(ca, cb, tops, qn)
        other = cols != j
        return self.contribute(cols[other], tt[other], qq[other])

    def reached_tops(self):
        """The largest reached speed cell of every column (-1: none)."""
        return np.isfinite(self.Q[:, :, 0]).sum(axis=1) - 1

    def run(self, stop_above=None):
        """``(reach_top, (steps, sweeps), aborted)``; with ``stop_above``, stops (``aborted``)
        as soon as a contact faster than it is reached."""
        g = self.grid
        self.seed()
        heap = [-j for j in range(g.J)]
        heapq.heapify(heap)
        queued = np.zeros(g.J, dtype=bool)
        queued[:] = True
        steps = 0
        sweeps = 1
        later: set = set()
        while heap:
            j = -heapq.heappop(heap)
            queued[j] = False
            if not self.flagged[j]:
                continue
            steps += 1
            self.merge(j)
            top = self.settle(j)
            if top < 0:
                continue
            if stop_above is not None and g.v_cell_hi[top] > stop_above and (
                    j == 0 or g.s_lo[j] <= g.v_cell_hi[top] * g.dt):
                return self.reached_tops(), (steps, sweeps), True
            for t in self.spread(j, top):
                if not queued[t]:
                    if t > j:
                        later.add(t)
                    else:
                        queued[t] = True
                        heapq.heappush(heap, -t)
            if not heap and later:
                for t in later:
                    queued[t] = True
                    heapq.heappush(heap, -t)
                later.clear()
                sweeps += 1
        return self.reached_tops(), (steps, sweeps), False


def _round(caps, grid: _Grid, d_run: int, travel, check: bool, stop_above):
    """One round: the command bounds for the travel bound ``travel`` (refused if not a
    monotone limiter, with ``check``), clipped and rounded up, and their least fixed point:
    ``(reach_top, (steps, sweeps), aborted)``."""
    U, S, V = caps.of(travel)
    if check:
        caps.check(U, S, V)
    U = grid.quantise_up(np.clip(U, grid.v_lo, grid.v_hi))
    return _Worklist(grid, U, d_run).run(stop_above)


def _kleene(caps, grid: _Grid, d_run: int, *, guess, check: bool, stop_above,
            max_rounds: int):
    """Kleene iteration on the travel bound (the speeds reachable near each column):
    ``(reach_top, rounds, steps, complete)``.

    A certified boundary gives a first guess: if the set it gives has speeds within the
    guessed ones it is a post-fixed point, hence contains the least one (sound); else the
    iteration starts from below, where every round's set lies inside the least fixed point, so
    a contact above ``stop_above`` in any round means the bound exceeds it. The command bounds
    are checked (``check``) in the first round only."""
    total_sweeps = 0
    rounds = 0
    complete = True
    done = False
    if guess is not None:
        reach_top, sw, aborted = _round(caps, grid, d_run, guess, check, stop_above)
        check = False
        rounds += 1
        total_sweeps += sw[0]
        done = not aborted and bool(np.all(grid.speeds(reach_top) <= guess))
    if not done:
        top_speed = np.zeros(grid.J)
        while True:
            rounds += 1
            reach_top, sw, aborted = _round(caps, grid, d_run, top_speed, check, stop_above)
            check = False
            total_sweeps += sw[0]
            if aborted:
                complete = False
                break
            new_speed = grid.speeds(reach_top)
            if np.all(new_speed <= top_speed):
                break
            top_speed = np.maximum(top_speed, new_speed)
            if rounds >= max_rounds:
                # not converged: one last round with the largest travel (sound)
                reach_top, sw, aborted = _round(caps, grid, d_run, np.full(grid.J, grid.v_hi),
                                                False, stop_above)
                total_sweeps += sw[0]
                complete = not aborted
                break
    return reach_top, rounds, total_sweeps, complete


class _LeastPending:
    """A pending-aware law at another latency than its own: its pending inputs at their
    least, ``v_lo`` (its command only grows as they fall: sound and loose)."""

    def __init__(self, base, law_d: int, v_lo: float):
        self.base, self.law_d, self.v_lo = base, law_d, v_lo
        self.name = getattr(base, "name", "controller")
        self.boundary = getattr(base, "boundary", None)

    def command_many(self, distance, v, v_d, omega_d=0.0):
        """The base law's command with every pending input at ``v_lo``."""
        shape = np.broadcast_shapes(np.shape(distance), np.shape(v), np.shape(v_d))
        q = np.full(shape + (self.law_d,), self.v_lo)
        return self.base.command_many(distance, v, v_d, omega_d, pending=q)


def _law_as_analysed(controller, plant, d: int, pending: str):
    """The law the abstraction bounds: ``(controller, certified boundary or None,
    predictive)``; predictive: the law knows its pending commands at its own latency."""
    law_d = int(getattr(controller, "pending_steps", 0) or 0) if pending == "known" else 0
    cb = None
    if law_d > 0:
        b_ = getattr(controller, "boundary", None)
        cb = getattr(b_, "certified_boundary", None) or b_
        if not getattr(cb, "certified", False) or int(cb.latency_steps) != law_d:
            raise ParameterError("pending='known' needs a controller whose pending commands "
                                 "feed the certified law (an ASC with a certified boundary)")
    predictive = law_d > 0 and law_d == d
    if law_d > 0 and not predictive:  # the law's pending inputs at their least (sound)
        controller = _LeastPending(controller, law_d, float(plant.v_lo))
    return controller, cb, predictive


def _first_guess(controller, grid: _Grid):
    """The travel bound a certified boundary suggests (None for another boundary)."""
    bnd = getattr(controller, "boundary", None)
    if getattr(bnd, "certified", False):
        return np.minimum(grid.v_hi, 1.3 * bnd.speed(grid.s_hi) + 0.01)
    return None


def worst_case_contact(controller, plant, *, latency_steps: int, bounds: SensorBounds,
                       v_max: float, v_min: float, rel: float = REL, s_far: float | None = None,
                       max_rounds: int = 12, check_monotone: bool = True,
                       stop_above: float | None = None, pending: str = "unknown") -> Reach:
    """The reachability computation of the module docstring (see
    :func:`~assistme_study.control.certificate.certify`).

    Parameters
    ----------
    controller : object with ``command_many(distance, v, v_d, omega_d)``
    plant : PlantParams
        The loop at the control period (:func:`~assistme_study.control.profiles.chair_plant`).
    latency_steps : int
    bounds : SensorBounds
    v_max, v_min : float
        The demand range (m/s).
    rel : float
        Relative cell size: cells grow geometrically away from ``s = 0`` and ``v = 0`` with
        widths ``rel`` times their distance from 0 (at least 0.5 mm, 0.5 mm/s; at most 1 cm,
        5 mm/s; 1 cm/s for backward speeds). The over-approximation of one period is then a
        fixed fraction of the speed, which the chair's braking (``1 - sigma1`` of it per period)
        outweighs.
    s_far : float, optional
        Beyond it every state is taken as reachable; default: the controller's region depth
        (``boundary.delta_s``, or 1 m) plus the sensor and latency margins plus 0.3 m.
    stop_above : float, optional
        Stop as soon as the bound is known to exceed this contact speed (``complete`` False;
        ``worst_contact`` is then a speed the bound exceeds, not the bound).
    pending : {"unknown", "known"}
        What the controller is told of the commands pending in the latency. ``"unknown"``: it
        is called without them (the certified law then takes them at the top speed).
        ``"known"``: a controller that predicts with its own pending commands
        (``pending_steps > 0``, the certified law) gets them, as the chair's node does: at
        the law's own latency the abstraction runs on the predicted state (module
        docstring); at another latency the law's pending inputs are taken at their least,
        ``v_lo`` (a released or reversed stick), which bounds its command from above.
    """
    if pending not in ("unknown", "known"):
        raise ParameterError(f"pending must be 'unknown' or 'known', got {pending!r}")
    d = int(latency_steps)
    controller, cb, predictive = _law_as_analysed(controller, plant, d, pending)
    grid = _grid(plant, _far_edge(controller, plant, bounds, d, s_far), rel)
    caps = _ReadingCaps(controller, grid, bounds, v_max)
    if predictive:
        caps = _PredictedCaps.build(caps, cb, d, rel)
    d_run = 0 if predictive else d     # predicted coordinates: nothing pending
    reach_top, rounds, steps, complete = _kleene(
        caps, grid, d_run, guess=_first_guess(controller, grid), check=check_monotone,
        stop_above=stop_above, max_rounds=max_rounds)
    worst = grid.contact(reach_top)
    top = np.where(reach_top >= 0, grid.v_cell_hi[np.maximum(reach_top, 0)], -np.inf)
    return Reach(worst_contact=max(worst, 0.0), top_speed=top, s_edges=grid.s_hi,
                 rounds=rounds, sweeps=steps, n_cells=int(grid.J * grid.n_v),
                 complete=complete)


def _check_predictive(controller, cb, s_grid, v_grid, v_max, v_lo, v_hi) -> None:
    """Refuse a pending-aware controller whose command is not the certified law's
    ``min(v_d, cap_predicted(predict(...)))`` (on random inputs), or whose cap is not
    monotone in the predicted bounds on the grid (the abstraction bounds a cell by the
    cap at its corner)."""
    tol = 1e-9
    name = getattr(controller, "name", controller)
    U = cb.cap_predicted(np.asarray(s_grid)[:, None], np.asarray(v_grid)[None, :])
    if np.any(np.diff(U, axis=0) < -tol) or np.any(np.diff(U, axis=1) > tol):
        raise ParameterError(f"certify needs a monotone limiter: {name!r}'s cap is not "
                             f"monotone in the predicted state")
    rng = np.random.default_rng(0)
    n, d = 512, int(cb.latency_steps)
    s = rng.uniform(0.0, cb.delta_s + 1.0, n)
    v = rng.uniform(v_lo, v_hi, n)
    vd = rng.uniform(0.01, v_max, n)
    q = rng.uniform(v_lo, v_hi, (n, d))
    got = np.asarray(controller.command_many(s, v, vd, 0.0, pending=q)[0], dtype=float)
    sp, vp = cb.predict(cb.distance_bound(s), v + cb.bounds.speed_error, q)
    want = np.minimum(vd, cb.cap_predicted(sp, vp))
    if not np.allclose(got, want, rtol=0, atol=1e-12):
        raise ParameterError(f"certify with pending='known' needs the certified law: "
                             f"{name!r} commands something else")


def _check_monotone(controller, U, S, Vm, v_max) -> None:
    """Refuse a controller whose command is not a monotone limiter on the grid."""
    tol = 1e-9
    if np.any(np.diff(U, axis=0) < -tol):
        raise ParameterError(
            f"certify needs a monotone limiter: {getattr(controller, 'name', controller)!r}'s "
            f"command decreases with the distance reading somewhere")
    if np.any(np.diff(U, axis=1) > tol):
        raise ParameterError(
            f"certify needs a monotone limiter: {getattr(controller, 'name', controller)!r}'s "
            f"command increases with the speed reading somewhere")
    for frac in (0.5,):  # the cap at full stick is U itself
        low = _controller_cap(controller, S, Vm, v_max * frac)
        if np.any(low > U + tol) or np.any(low > v_max * frac + tol) or np.any(
                U > v_max + tol):
            raise ParameterError(
                f"certify needs a monotone limiter: {getattr(controller, 'name', controller)!r}"
                f" commands more than the demand, or more at a lower demand")
