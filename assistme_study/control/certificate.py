r"""The certificate of a controller: worst-case contact speed over every demand sequence.

:func:`certify` computes, for a controller on a chair profile at a control timing with given
sensor bounds, an upper bound on the speed at which the chair can meet the obstacle, over
*every* sequence of joystick demands in ``[v_min, v_max]`` (changing at any control period)
and every sensor error within the bounds; not by sampling drivers but by a reachability
computation over the discretised closed loop. It also finds the margins at which the bound
exceeds the contact limit (latency, speed error, range-loss run; by bisection on the
certificate) and the price of the controller (extra time to cover the last 3 m at full
stick, against no assistance).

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ParameterError
from .certified import (
    DEFAULT_CONTACT_LIMIT,
    SensorBounds,
    _check_limit,
    chair_profile,
)

__all__ = ["Certificate", "certify", "worst_case_contact", "PRICE_DISTANCE", "PRICE_REACH"]

#: The price is the time to cover this many metres to the obstacle at full stick ...
PRICE_DISTANCE = 3.0
#: ... up to this distance from it (m), the evaluations' "at the obstacle".
PRICE_REACH = 0.3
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


def worst_case_contact(controller, plant, *, latency_steps: int, bounds: SensorBounds,
                       v_max: float, v_min: float, rel: float = REL, s_far: float | None = None,
                       max_rounds: int = 12, check_monotone: bool = True,
                       stop_above: float | None = None, pending: str = "unknown") -> Reach:
    """The reachability computation of the module docstring (see :func:`certify`).

    Parameters
    ----------
    controller : object with ``command_many(distance, v, v_d, omega_d)``
    plant : PlantParams
        The loop at the control period (:func:`~assistme_study.control.closedloop.chair_plant`).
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
        base = controller

        class _Least:
            name = getattr(base, "name", "controller")
            boundary = getattr(base, "boundary", None)

            def command_many(self, distance, v, v_d, omega_d=0.0):
                shape = np.broadcast_shapes(np.shape(distance), np.shape(v), np.shape(v_d))
                q = np.full(shape + (law_d,), float(plant.v_lo))
                return base.command_many(distance, v, v_d, omega_d, pending=q)

        controller = _Least()
    s1, s2, dt = float(plant.sigma1), float(plant.sigma2), float(plant.dt)
    v_lo, v_hi = float(plant.v_lo), float(plant.v_hi)
    e_v, e_r, L = bounds.speed_error, bounds.range_error, bounds.loss_run
    s_max = float(plant.x_hi - plant.x_lo)
    if s_far is None:
        depth = float(getattr(getattr(controller, "boundary", None), "delta_s", 1.0) or 1.0)
        if not math.isfinite(depth):
            depth = 1.0
        s_far = depth + e_r + (L + d + 2) * v_hi * dt + 0.3
    s_far = min(float(s_far), s_max)
    s_hi = _edges(s_far, 5e-4, 1.0 + rel, 0.01)          # right ends; column 0 is s = 0
    J = s_hi.size
    s_lo = np.r_[0.0, s_hi[:-1]]
    width = s_hi - s_lo
    vpos = _edges(v_hi, 5e-4, 1.0 + rel, 0.005)
    vneg = -_edges(-v_lo, 1e-3, 1.0 + 4 * rel, 0.02)[::-1]
    ve = np.r_[vneg[:-1], vpos]                            # speed cell edges, v_lo .. v_hi
    n_v = ve.size - 1
    c_rest = int(np.searchsorted(ve, 0.0, side="right") - 1)
    d_run = 0 if predictive else d     # predicted coordinates: nothing pending
    dq = max(d_run, 1)
    v_cell_lo, v_cell_hi = ve[:-1], ve[1:]

    def col_of(s):  # column containing distance s (>= 0); J = beyond s_far
        return np.searchsorted(s_hi, np.asarray(s, dtype=float) - 1e-12, side="left")

    def cell_of(v):  # speed cell containing v (v_hi into the last cell)
        return np.clip(np.searchsorted(ve, v, side="right") - 1, 0, n_v - 1)

    def hold_reach(vhat, s_from, periods):
        """Largest distance the chair can have been at ``periods`` periods ago, for current
        distances ``s_from``: ``g^periods(s)``, ``g(s)`` the largest ``r`` with
        ``r - Vhat(r) dt <= s`` (the inverse of the fastest descent; ``Vhat`` is
        ``0.5 / dt``-Lipschitz, so the fixed-point iteration ``r = s + Vhat(r) dt`` contracts)."""
        ext = np.r_[vhat, v_hi]
        s = np.array(s_from, dtype=float)
        for _ in range(int(periods)):
            r = s.copy()
            for _ in range(200):
                nxt = s + dt * ext[np.minimum(col_of(r), J)]
                if np.all(nxt <= r + 1e-12):
                    break
                r = np.maximum(r, nxt)
            s = r
        return s

    def envelope(top_speed):
        """``Vhat``: non-decreasing in s, at least every reachable speed at or below s, rising
        by at most ``0.5 / dt`` per metre (a step up is spread over the columns before it)."""
        vt = np.maximum.accumulate(np.maximum(top_speed, 0.0))
        w = vt.copy()
        nxt = v_hi  # the far region beyond
        for j in range(J - 1, -1, -1):
            w[j] = max(w[j], nxt - 0.5 * width[min(j + 1, J - 1)] / dt)
            nxt = w[j]
        return np.maximum(w, np.r_[w[1:], v_hi])

    def quantise_up(u):
        """Command bounds rounded up onto the speed edges (sound; few distinct values, so the
        fixed point is reached in few steps)."""
        return ve[np.clip(np.searchsorted(ve, u - 1e-12, side="left"), 0, n_v)]

    # a stale reading needs the chair in the blind zone within the last L + 1 periods; it may
    # have backed off since
    zone = bounds.r_min + e_r + L * abs(v_lo) * dt

    def caps(top_speed):
        """U[j, c]: the largest command a state in cell (j, c) can issue (unclipped)."""
        vh = envelope(top_speed)
        sm = np.minimum(bounds.r_max, hold_reach(vh, s_hi, L) + e_r)
        s_z = float(hold_reach(vh, np.array([bounds.r_min + e_r]), L + 1)[0]) + e_r
        sm = np.where(s_lo < zone, np.maximum(sm, min(s_z, bounds.r_max)), sm)
        # non-decreasing in s (a larger bound is only more conservative)
        sm = np.maximum.accumulate(np.maximum(sm, bounds.r_min))
        S = np.broadcast_to(sm[:, None], (J, n_v))
        Vm = np.broadcast_to(v_cell_lo[None, :] - e_v, (J, n_v))
        U = _controller_cap(controller, S, Vm, v_max)
        nan_cols = s_hi > bounds.r_max - e_r - (L + 1) * dt * v_hi
        if np.any(nan_cols):
            un = _controller_cap(controller, np.full(n_v, np.nan), v_cell_lo - e_v, v_max)
            U = np.where(nan_cols[:, None], np.maximum(U, un[None, :]), U)
        return U, S, Vm

    def readings(vh, right, left):
        """The largest reading consistent with a current distance in ``(left, right]``."""
        sm = np.minimum(bounds.r_max, hold_reach(vh, right, L) + e_r)
        s_z = float(hold_reach(vh, np.array([bounds.r_min + e_r]), L + 1)[0]) + e_r
        sm = np.where(left < zone, np.maximum(sm, min(s_z, bounds.r_max)), sm)
        return np.maximum.accumulate(np.maximum(sm, bounds.r_min))

    if predictive:
        # the law's bounds are cb.bounds; the certificate's may be wider (margins)
        dv = max(0.0, e_v - cb.bounds.speed_error)
        geo = sum(s1 ** i for i in range(d))
        # current distances beyond s_far as well: the chair is up to d periods behind P
        x_top = s_far + (d + L + 2) * v_hi * dt + 0.05
        x_hi = _edges(x_top, 5e-4, 1.0 + rel, 0.01)
        x_lo = np.r_[0.0, x_hi[:-1]]
        fb_cap = _controller_cap(controller, np.full(n_v, np.nan), v_cell_lo - e_v, v_max)

    def caps_predicted(top_speed):
        """U[j, c] in predicted coordinates: the law's command at the largest distance bound
        and the smallest speed bound it can form for a predicted state in cell (j, c)."""
        vh = envelope(top_speed)
        sm = readings(vh, x_hi, x_lo)
        gap = cb.distance_bound(sm) - x_lo        # largest s_hat - x over each x column
        # the current distance of a predicted state in column j: at most d periods of the
        # fastest approach before, at least d periods of reversing
        reach_hi = hold_reach(vh, s_hi, d) if d else s_hi
        ka = np.searchsorted(x_hi, np.maximum(s_lo - d * abs(v_lo) * dt, 0.0) - 1e-12)
        kb = np.minimum(np.searchsorted(x_hi, reach_hi - 1e-12), x_hi.size - 1)
        run_max = np.array([gap[a:b + 1].max() for a, b in zip(ka, kb, strict=True)])
        s_bound = s_hi + np.maximum(run_max, 0.0) + dv * dt * geo
        v_bound = v_cell_lo - s1 ** d * dv
        S = np.broadcast_to(s_bound[:, None], (J, n_v))
        Vb = np.broadcast_to(v_bound[None, :], (J, n_v))
        U = np.minimum(cb.cap_predicted(S, Vb), v_max)
        nan_cols = reach_hi > bounds.r_max - e_r - (L + 1) * dt * v_hi
        if np.any(nan_cols):
            U = np.where(nan_cols[:, None], np.maximum(U, fb_cap[None, :]), U)
        return U, S, Vb

    # successor columns of every cell, once: s' in [max(0, s_lo - v_hi dt), s_hi - v_lo dt]
    col_a = col_of(np.maximum(0.0, s_lo[:, None] - v_cell_hi[None, :] * dt))
    col_b = np.minimum(col_of(np.minimum(np.maximum(0.0, s_hi[:, None]
                                                    - v_cell_lo[None, :] * dt), s_max)), J)

    def run(U, stop_above=None):
        """Least fixed point of the abstract successor map for the command bounds ``U``: a
        worklist over columns, nearest-to-the-obstacle last (most successors lie closer).
        With ``stop_above``, stops (``aborted``) as soon as a contact faster than it is
        reached."""
        import heapq

        Q = np.full((J, n_v, dq), -np.inf)                # pending bounds (downward closed)
        A = np.full((J + 1, n_v, dq), -np.inf)            # contributions not yet merged
        flagged = np.zeros(J + 1, dtype=bool)

        def contribute(cols, tops, qs):
            """Point contributions (column, top cell, pending bounds); flag the columns whose
            set they enlarge."""
            keep = cols < J
            cols, tops, qs = cols[keep], tops[keep], qs[keep]
            if cols.size == 0:
                return []
            for k in range(dq):
                np.maximum.at(A[:, :, k], (cols, tops), qs[:, k])
            new = (qs > Q[cols, tops]).any(axis=1)
            fresh = np.unique(cols[new])
            fresh = fresh[~flagged[fresh]]
            flagged[fresh] = True
            return fresh.tolist()

        def expand(ca, cb, tops, qs):
            n = cb - ca + 1
            cols = np.repeat(ca, n) + (np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n))
            return cols, np.repeat(tops, n), np.repeat(qs, n, axis=0)

        def merge(j) -> bool:
            acc = np.maximum.accumulate(A[j][::-1], axis=0)[::-1]
            new = np.maximum(Q[j], acc)
            grew = bool(np.any(new > Q[j]))
            Q[j] = new
            A[j] = -np.inf
            flagged[j] = False
            return grew

        def successors(j, top):
            cells = np.arange(top + 1)
            q = Q[j, cells]
            if d_run == 0:
                hi = s1v[cells] + s2 * U[j, cells]
                qn = zeros1[cells]
            else:
                hi = s1v[cells] + s2 * q[:, 0]
                qn = np.concatenate([q[:, 1:], U[j, cells][:, None]], axis=1)
            tops = np.searchsorted(ve, np.minimum(hi, v_hi), side="right") - 1
            return col_a[j, cells], col_b[j, cells], np.clip(tops, 0, n_v - 1), qn

        s1v = s1 * v_cell_hi
        zeros1 = np.zeros((n_v, 1))
        # sources: the far region (every speed, any pending command), columns beyond s_far
        hi_far = cell_of(np.clip(s1 * v_cell_hi + s2 * v_hi, v_lo, v_hi))
        for sf in s_far + np.arange(1, int(math.ceil(v_hi * dt / 0.01)) + 3) * 0.01:
            ca = col_of(np.maximum(0.0, sf - 0.01 - v_cell_hi * dt))
            cb = np.minimum(col_of(np.maximum(0.0, sf - v_cell_lo * dt)), J)
            contribute(*expand(ca, cb, hi_far, np.full((n_v, dq), v_hi)))
        flagged[:] = False
        # at rest anywhere, nothing pending
        A[:J, c_rest, :] = np.maximum(A[:J, c_rest, :], 0.0)
        flagged[:J] = True
        heap = [-j for j in range(J)]
        heapq.heapify(heap)
        queued = np.zeros(J, dtype=bool)
        queued[:] = True
        steps = 0
        sweeps = 1
        later: set = set()
        while heap:
            j = -heapq.heappop(heap)
            queued[j] = False
            if not flagged[j]:
                continue
            steps += 1
            merge(j)
            # the column's own fixed point (slow states stay in it)
            for _ in range(10_000):
                top = int(np.isfinite(Q[j, :, 0]).sum()) - 1
                if top < 0:
                    break
                ca, cb, tops, qn = successors(j, top)
                own = (ca <= j) & (j <= cb)
                if not np.any(own):
                    break
                acc = np.full((n_v, dq), -np.inf)
                for k in range(dq):
                    np.maximum.at(acc[:, k], tops[own], qn[own, k])
                acc = np.maximum.accumulate(acc[::-1], axis=0)[::-1]
                new = np.maximum(Q[j], acc)
                if not np.any(new > Q[j]):
                    break
                Q[j] = new
            top = int(np.isfinite(Q[j, :, 0]).sum()) - 1
            if top < 0:
                continue
            if stop_above is not None and v_cell_hi[top] > stop_above and (
                    j == 0 or s_lo[j] <= v_cell_hi[top] * dt):
                reach_top = np.isfinite(Q[:, :, 0]).sum(axis=1) - 1
                return reach_top, Q, (steps, sweeps), True
            ca, cb, tops, qn = successors(j, top)
            cols, tt, qq = expand(ca, cb, tops, qn)
            other = cols != j
            for t in contribute(cols[other], tt[other], qq[other]):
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
        reach_top = np.isfinite(Q[:, :, 0]).sum(axis=1) - 1
        return reach_top, Q, (steps, sweeps), False

    def contact(reach_top) -> float:
        """Worst contact: reached at s = 0, or able to reach s = 0 within one period."""
        worst = 0.0
        if reach_top[0] >= 0:
            worst = max(worst, float(v_cell_hi[reach_top[0]]))
        for j in range(1, J):
            if reach_top[j] < 0:
                continue
            vt = v_cell_hi[: reach_top[j] + 1]
            arrive = vt[s_lo[j] <= vt * dt]
            if arrive.size:
                worst = max(worst, float(arrive.max()))
        return worst

    def round_(top_speed):
        nonlocal check_cols
        if predictive:
            U, S, Vm = caps_predicted(top_speed)
            if check_cols:
                _check_predictive(controller, cb, s_hi, v_cell_lo, v_max, v_lo, v_hi)
                check_cols = False
        else:
            U, S, Vm = caps(top_speed)
            if check_cols:
                _check_monotone(controller, U, S, Vm, v_max)
                check_cols = False
        return run(quantise_up(np.clip(U, v_lo, v_hi)), stop_above)

    def speeds(reach_top):
        return np.where(reach_top >= 0, v_cell_hi[np.maximum(reach_top, 0)], 0.0)

    # Kleene iteration on the travel bound (the speeds reachable near each column). A certified
    # boundary gives a first guess: if the set it gives has speeds within the guessed ones it
    # is a post-fixed point, hence contains the least one (sound); else the iteration starts
    # from below, where every round's set lies inside the least fixed point, so a contact
    # above ``stop_above`` in any round means the bound exceeds it.
    check_cols = check_monotone
    total_sweeps = 0
    rounds = 0
    complete = True
    done = False
    bnd = getattr(controller, "boundary", None)
    if getattr(bnd, "certified", False):
        guess = np.minimum(v_hi, 1.3 * bnd.speed(s_hi) + 0.01)
        reach_top, Q, sw, aborted = round_(guess)
        rounds += 1
        total_sweeps += sw[0]
        done = not aborted and bool(np.all(speeds(reach_top) <= guess))
    if not done:
        top_speed = np.zeros(J)
        while True:
            rounds += 1
            reach_top, Q, sw, aborted = round_(top_speed)
            total_sweeps += sw[0]
            if aborted:
                complete = False
                break
            new_speed = speeds(reach_top)
            if np.all(new_speed <= top_speed):
                break
            top_speed = np.maximum(top_speed, new_speed)
            if rounds >= max_rounds:
                # not converged: one last round with the largest travel (sound)
                U = quantise_up(np.clip((caps_predicted if predictive else caps)(
                    np.full(J, v_hi))[0], v_lo, v_hi))
                reach_top, Q, sw, aborted = run(U, stop_above)
                total_sweeps += sw[0]
                complete = not aborted
                break
    worst = contact(reach_top)
    top = np.where(reach_top >= 0, v_cell_hi[np.maximum(reach_top, 0)], -np.inf)
    return Reach(worst_contact=max(worst, 0.0), top_speed=top, s_edges=s_hi, rounds=rounds,
                 sweeps=total_sweeps, n_cells=int(J * n_v), complete=complete)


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


@dataclass(frozen=True)
class Certificate:
    """What :func:`certify` proves about a controller (all speeds in m/s).

    Attributes
    ----------
    controller : str
    profile : dict
        The chair profile (:class:`~assistme_study.control.certified.ChairProfile`).
    rate_hz, latency_s : float
        The control timing; the latency is simulated as ``latency_steps`` whole periods.
    latency_steps : int
    bounds : SensorBounds
        The sensor bounds certified for.
    contact_limit : float
    worst_contact : float
        Upper bound on the contact speed over every demand sequence in ``demand_range`` and
        every sensor error within ``bounds`` (reachability, module docstring).
    safe : bool
        ``worst_contact <= contact_limit``.
    demand_range : (float, float)
        ``(v_min, v_max)`` of the profile; the demands may change at every control period.
    margins : dict
        ``latency_s``, ``speed_error_mps``, ``loss_run``: the largest value (others kept at the
        certified ones) for which the bound stays within the limit, and ``*_lost_at`` the
        smallest value tried at which it does not (None: not lost within the searched range,
        whose end is ``*_searched_to``). All None when the bound exceeds the limit already at
        the certified values. Empty when not computed.
    price : dict
        ``extra_time_s``: time to come from ``PRICE_DISTANCE`` to ``PRICE_REACH`` metres of the
        obstacle at full stick from rest, minus that time without assistance (nominal loop:
        perfect sensing, the certified latency); ``time_s``, ``na_time_s``, ``rest_gap_m`` (where
        the chair comes to rest at full stick). Empty when not computed.
    grid : dict
        Cell sizes, ``s_far``, cells, rounds and sweeps of the computation.
    notes : tuple of str
    """

    controller: str
    profile: dict
    rate_hz: float
    latency_s: float
    latency_steps: int
    bounds: SensorBounds
    contact_limit: float
    worst_contact: float
    safe: bool
    demand_range: tuple[float, float]
    margins: dict = field(default_factory=dict)
    price: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    law: str = ""

    @property
    def covers(self) -> str:
        """The demands the certificate covers, in words."""
        lo, hi = self.demand_range
        return (f"every sequence of joystick demands in [{lo:.3f}, {hi:.3f}] m/s, changing at "
                f"any control period")

    def to_dict(self) -> dict:
        """JSON-ready (floats as they are; no timings, so the same inputs give the same
        bytes)."""
        return {
            "format": "assistme_study.certificate", "version": 1,
            "controller": self.controller, "profile": self.profile,
            "timing": {"rate_hz": self.rate_hz, "latency_s": self.latency_s,
                       "latency_steps": self.latency_steps},
            "sensor_bounds": self.bounds.to_dict(),
            "contact_limit_mps": self.contact_limit,
            "worst_contact_mps": self.worst_contact,
            "safe": self.safe,
            "demands": {"v_min_mps": self.demand_range[0], "v_max_mps": self.demand_range[1],
                        "covers": self.covers},
            "margins": _finite(self.margins), "price": _finite(self.price),
            "grid": dict(self.grid), "notes": list(self.notes), "law": self.law,
        }

    def lines(self) -> list[str]:
        """The certificate in plain sentences (for the command line)."""
        verdict = "within" if self.safe else "ABOVE"
        out = [
            f"controller: {self.controller}; profile: {self.profile['name']} "
            f"(v_max {self.profile['v_max']:.4g} m/s); {self.rate_hz:g} Hz, latency "
            f"{self.latency_s:g} s ({self.latency_steps} period(s))",
            f"sensor bounds: speed error {self.bounds.speed_error:.4g} m/s, range error "
            f"{self.bounds.range_error:.4g} m, up to {self.bounds.loss_run} lost readings in a "
            f"row, blind below {self.bounds.r_min:g} m",
            f"worst-case contact speed: {self.worst_contact:.4g} m/s, {verdict} the limit "
            f"{self.contact_limit:g} m/s, over {self.covers}",
        ]
        if self.law:
            out.append(f"law analysed: {self.law}")
        m = self.margins
        if m:
            items = (("latency_s", "s latency", f"latency {self.latency_s:g} s"),
                     ("speed_error_mps", "m/s speed error",
                      f"speed error {self.bounds.speed_error:.4g} m/s"),
                     ("loss_run", "lost readings in a row",
                      f"{self.bounds.loss_run} lost readings in a row"))
            if all(m.get(key) is None for key, _, _ in items):
                out.append("margins: none (the bound exceeds the limit already at the "
                           "certified " + ", ".join(c for _, _, c in items[:-1])
                           + f" and {items[-1][2]})")
            else:
                out.append("margins (others at the certified values): " + "; ".join(
                    _margin_text(m, key, unit, certified) for key, unit, certified in items))
        p = self.price
        if p and math.isfinite(p["time_s"]):
            out.append(
                f"price: {p['extra_time_s']:.3g} s more than no assistance to come from "
                f"{p['from_m']:g} m to {p['to_m']:g} m of the obstacle at full stick "
                f"({p['time_s']:.3g} s against {p['na_time_s']:.3g} s); "
                + _rest_text(p["rest_gap_m"]))
        elif p:
            out.append(f"price: at full stick the chair never comes within {p['to_m']:g} m of "
                       f"the obstacle ({_rest_text(p['rest_gap_m'])})")
        out.extend(f"note: {n}" for n in self.notes)
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


def _finite(d: dict) -> dict:
    """JSON-safe copy: non-finite numbers (an infinite price: never within reach) as None."""
    out = {}
    for k, v in d.items():
        if isinstance(v, float | np.floating):
            v = float(v) if math.isfinite(v) else None
        elif isinstance(v, np.integer):
            v = int(v)
        out[k] = v
    return out


def _margin_text(m: dict, key: str, unit: str, certified: str) -> str:
    ok, lost, to = m.get(key), m.get(f"{key}_lost_at"), m.get(f"{key}_searched_to")
    if ok is None:  # the bound exceeds the limit at the certified value (not proof of a contact)
        return f"none: the bound exceeds the limit already at the certified {certified}"
    text = f"safe up to {ok:.4g} {unit}"
    text += f" (lost at {lost:.4g})" if lost is not None else f" (not lost up to {to:.4g})"
    return text


def certify(controller, *, profile=None, timing=None, speed_sensor="default",
            range_sensor="default", bounds: SensorBounds | None = None,
            contact_limit: float = DEFAULT_CONTACT_LIMIT, margins: bool = True,
            price: bool = True, rel: float = REL,
            name: str | None = None, pending: str | None = None) -> Certificate:
    """Certify ``controller``: worst-case contact speed over every demand sequence, margins,
    price (see the module docstring for what is computed and why it is a bound).

    Parameters
    ----------
    controller : NA, RB, ASC (any boundary, the certified one included)
        A monotone limiter (see the module docstring); others are refused.
    profile : "paper", "deployed", ChairProfile or WheelchairParams, optional
    timing : ControlTiming, optional
        Default :class:`ControlTiming` (10 Hz, latency 0.1 s = 1 period).
    speed_sensor, range_sensor : sensor model, "default" or None
        Their :attr:`error_bound` and loss run give the bounds
        (:meth:`SensorBounds.from_sensors`); ignored when ``bounds`` is given.
    bounds : SensorBounds, optional
    contact_limit : float
        Default 0.02 m/s.
    margins, price : bool
        Also compute the margins (a few dozen further reachability runs) and the price.
    rel : float
        Relative cell size of the reachability grid (see :func:`worst_case_contact`).
    name : str, optional
        Label of the controller (default its ``name``).
    pending : {"known", "unknown"}, optional
        Whether the controller is given the commands it sent that are still pending in the
        latency (:func:`worst_case_contact`). Default: ``"known"`` for a controller that
        predicts with them (``pending_steps > 0``: the certified law, as the chair's node and
        the simulators run it), ``"unknown"`` otherwise (NA, RB, the paper variant: they do
        not use them).

    Returns
    -------
    Certificate

    Examples
    --------
    >>> import assistme_study as am
    >>> c = am.certify(am.NA(), margins=False, price=False)
    >>> c.safe, round(c.worst_contact, 2)
    (False, 0.53)
    """
    from .closedloop import chair_plant
    from .measurement import ControlTiming, RangeSensor, SpeedSensor

    prof = chair_profile(profile)
    timing = ControlTiming() if timing is None else timing
    limit = _check_limit(contact_limit)
    if bounds is None:
        ss = SpeedSensor() if speed_sensor == "default" else speed_sensor
        rs = RangeSensor() if range_sensor == "default" else range_sensor
        if rs is not None:
            rs = replace(rs, r_min=float(prof.params.range_min),
                         r_max=float(prof.params.range_max))
        bounds = SensorBounds.from_sensors(ss, rs)
    if not (isinstance(rel, int | float) and math.isfinite(rel) and 1e-3 <= rel <= 0.2):
        raise ParameterError(f"rel must be in [0.001, 0.2], got {rel!r}")
    if not hasattr(controller, "command_many"):
        raise ParameterError("controller must offer command_many (NA, RB, ASC)")
    if hasattr(controller, "layout") and hasattr(controller, "controller"):
        raise ParameterError("certify the 1-D controller inside ASC2D (controller.controller); "
                             "ASC2D's docstring states when its certificate carries over")
    plant = chair_plant(prof.params, timing)
    v_max, v_min = float(prof.params.v_max), float(prof.params.v_min)
    d = timing.latency_steps
    law_d = int(getattr(controller, "pending_steps", 0) or 0)
    if pending is None:
        pending = "known" if law_d > 0 else "unknown"
    if pending not in ("known", "unknown"):
        raise ParameterError(f"pending must be 'known' or 'unknown', got {pending!r}")
    kw = {"v_max": v_max, "v_min": v_min, "rel": rel, "pending": pending}
    kw_used = rel
    res = worst_case_contact(controller, plant, latency_steps=d, bounds=bounds, **kw)
    # a bound above the limit is retried on finer grids (every grid gives a sound bound, so
    # the smallest is one too). A coarse grid's over-approximation can feed on itself (the
    # travel during a hold widens the readings, which widen the commands, which widen the
    # speeds) to a bound far above the limit that a finer grid does not reach: so every bound
    # above the limit is retried, unless one run of the loop (full stick, exact readings)
    # already meets the obstacle faster than the limit (then no bound is within it); one far
    # above the limit (3 times) only until the finer grid is known to exceed it too
    sampled = (_full_stick_contact(controller, plant, d, bounds, v_max, pending)
               if res.worst_contact > limit else 0.0)
    for finer in (2, 4):
        if res.worst_contact <= limit or sampled > limit:
            break
        far = res.worst_contact > 3 * limit
        again = worst_case_contact(controller, plant, latency_steps=d, bounds=bounds,
                                   check_monotone=False, stop_above=limit if far else None,
                                   **{**kw, "rel": rel / finer})
        if again.complete and again.worst_contact < res.worst_contact:
            res = again
            kw_used = rel / finer
    kw = {**kw, "rel": kw_used}   # the margins on the grid that gave the bound
    worst = res.worst_contact
    safe = worst <= limit
    notes = []
    if getattr(getattr(controller, "boundary", None), "certified", False):
        cb = getattr(controller.boundary, "certified_boundary", None) or controller.boundary
        if (cb.latency_steps, round(cb.dt, 12)) != (d, round(plant.dt, 12)):
            notes.append(f"the controller's boundary was built for {cb.rate_hz:g} Hz and "
                         f"{cb.latency_steps} period(s) of latency; certified here at "
                         f"{timing.rate_hz:g} Hz and {d}")
        if cb.profile.name != prof.name:
            notes.append(f"the controller's boundary was built for the {cb.profile.name} "
                         f"profile; certified here on {prof.name}")
    if bounds.speed_error > 0 or bounds.range_error > 0:
        notes.append("Gaussian sensor noise is covered up to the bound (4 sd by default); a "
                     "larger error is outside the certificate")
    if law_d == 0:
        law = "the controller's command from the readings and the measured speed alone"
    elif pending == "known":
        law = (f"the certified law predicting with the {law_d} command(s) it sent that are "
               f"still pending in the latency (known to the node)")
        if law_d != d:
            notes.append(f"the law predicts {law_d} period(s) ahead, the chair applies its "
                         f"commands {d} period(s) late: its pending inputs are bounded by "
                         f"the least command (a loose bound)")
    else:
        law = ("the certified law called without its pending commands (each taken at the "
               "top speed)")
    mg: dict = {}
    if margins:
        mg = _margins(controller, prof, timing, bounds, limit, kw, safe)
    pr: dict = {}
    if price:
        pr = price_of(controller, prof, timing)
    grid = {"relative_cell": kw_used, "s_far_m": float(res.s_edges[-1]),
            "cells": res.n_cells, "rounds": res.rounds, "sweeps": res.sweeps}
    return Certificate(
        controller=name or str(getattr(controller, "name", type(controller).__name__)),
        profile=prof.to_dict(), rate_hz=timing.rate_hz, latency_s=timing.latency_s,
        latency_steps=d, bounds=bounds, contact_limit=limit, worst_contact=float(worst),
        safe=bool(safe), demand_range=(v_min, v_max), margins=mg, price=pr, grid=grid,
        notes=tuple(notes), law=law)


def _full_stick_contact(controller, plant, latency_steps: int, bounds: SensorBounds,
                        v_max: float, pending: str, horizon_s: float = 60.0) -> float:
    """Contact speed of one run of the loop the certificate covers: at rest where the range
    sensor first reads, full stick, exact readings held below ``r_min`` (a lower bound of the
    worst case: this run is one of those it covers)."""
    d = int(latency_steps)
    s = min(float(plant.x_hi - plant.x_lo), bounds.r_max)
    v, held, worst = 0.0, math.nan, 0.0
    queue = [0.0] * d
    wants = pending == "known" and getattr(controller, "pending_steps", 0) > 0
    for _ in range(int(round(horizon_s / plant.dt))):
        if bounds.r_min <= s <= bounds.r_max:
            held = s
        if wants:
            u = float(controller.command_many(held, v, v_max, 0.0, pending=np.array(queue))[0])
        else:
            u = float(controller.command_many(held, v, v_max, 0.0)[0])
        if d:
            queue.append(u)
            u = queue.pop(0)
        s = max(s - v * plant.dt, 0.0)
        v = min(max(plant.sigma1 * v + plant.sigma2 * min(max(u, plant.v_lo), plant.v_hi),
                    plant.v_lo), plant.v_hi)
        if s <= 0.0:
            worst = max(worst, v)
    return worst


def _margins(controller, prof, timing, bounds, limit, kw, safe_now) -> dict:
    """Bisection on the certificate, one tolerance at a time (others at the certified ones)."""
    from .closedloop import chair_plant
    from .measurement import ControlTiming

    def safe_with(latency_steps=None, speed_error=None, loss_run=None) -> bool:
        d = timing.latency_steps if latency_steps is None else latency_steps
        t = ControlTiming(rate_hz=timing.rate_hz, latency_s=d / timing.rate_hz)
        b = replace(bounds, **({} if speed_error is None else {"speed_error": speed_error}),
                    **({} if loss_run is None else {"loss_run": loss_run}))
        plant = chair_plant(prof.params, t)
        r = worst_case_contact(controller, plant, latency_steps=d, bounds=b,
                               check_monotone=False, stop_above=limit, **kw)
        return r.complete and r.worst_contact <= limit

    out: dict = {}
    if not safe_now:
        for key in ("latency_s", "speed_error_mps", "loss_run"):
            out[key] = None
            out[f"{key}_lost_at"] = None
        return out
    # latency: whole periods, up to 2 s
    d0, d_cap = timing.latency_steps, max(timing.latency_steps, int(round(2.0 * timing.rate_hz)))
    ok, lost = _int_search(lambda k: safe_with(latency_steps=k), d0, d_cap)
    out["latency_s"] = ok / timing.rate_hz
    out["latency_s_lost_at"] = None if lost is None else lost / timing.rate_hz
    out["latency_s_searched_to"] = d_cap / timing.rate_hz
    # speed error: continuous, to 0.5 mm/s, up to 0.3 m/s (upward steps doubling, then
    # bisection)
    e0, e_cap = bounds.speed_error, 0.3
    lo, hi, step = e0, None, 1e-3
    while hi is None and lo < e_cap:
        e = min(e_cap, lo + step)
        if safe_with(speed_error=e):
            lo, step = e, step * 2
        else:
            hi = e
    while hi is not None and hi - lo > 5e-4:
        mid = 0.5 * (lo + hi)
        if safe_with(speed_error=mid):
            lo = mid
        else:
            hi = mid
    out["speed_error_mps"], out["speed_error_mps_lost_at"] = lo, hi
    out["speed_error_mps_searched_to"] = e_cap
    # loss run: whole samples, up to 5 s of losses
    l0, l_cap = bounds.loss_run, max(bounds.loss_run, int(round(5.0 * timing.rate_hz)))
    ok, lost = _int_search(lambda k: safe_with(loss_run=k), l0, l_cap)
    out["loss_run"], out["loss_run_lost_at"] = ok, lost
    out["loss_run_searched_to"] = l_cap
    return out


def _int_search(safe, start: int, cap: int):
    """Largest k in [start, cap] with safe(k) (safe(start) known True): upward steps doubling,
    then bisection; (k, first unsafe k or None)."""
    lo, step, hi = start, 1, None
    while hi is None and lo < cap:
        k = min(cap, lo + step)
        if safe(k):
            lo, step = k, step * 2
        else:
            hi = k
    while hi is not None and hi - lo > 1:
        mid = (lo + hi) // 2
        if safe(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def _rest_text(gap: float) -> str:
    """Where the full-stick run of the price ends: at rest short of the obstacle, or at it
    (a gap of 0 is a chair pressed against the obstacle, not one at rest before it)."""
    if gap <= 1e-9:
        return "at full stick it reaches the obstacle"
    return f"at rest {gap:.3g} m from it"


def price_of(controller, profile=None, timing=None, *, distance: float = PRICE_DISTANCE,
             reach: float = PRICE_REACH, horizon_s: float = 120.0) -> dict:
    """Time at full stick from rest ``distance`` m before the obstacle until within ``reach``
    m of it, with ``controller`` and without assistance (perfect sensing, the timing's latency);
    and where the chair comes to rest."""
    from .closedloop import chair_plant
    from .controllers import NA
    from .measurement import ControlTiming

    prof = chair_profile(profile)
    timing = ControlTiming() if timing is None else timing
    plant = chair_plant(prof.params, timing)
    track = replace(plant, x_lo=plant.x_hi - float(distance))
    n = int(round(horizon_s * timing.rate_hz))
    dem = np.full((1, n), float(prof.params.v_max))
    times = {}
    gap = math.nan
    for key, ctrl in (("ctrl", controller), ("na", NA())):
        x = _trajectory(ctrl, dem[0], track, timing.latency_steps)
        s = track.x_hi - x
        hit = np.flatnonzero(s <= reach)
        times[key] = float(hit[0]) / timing.rate_hz if hit.size else math.inf
        if key == "ctrl":
            gap = float(s[-1])
    return {"from_m": float(distance), "to_m": float(reach), "time_s": times["ctrl"],
            "na_time_s": times["na"], "extra_time_s": times["ctrl"] - times["na"],
            "rest_gap_m": gap}


def _trajectory(controller, demands, plant, latency_steps: int) -> np.ndarray:
    """Positions of the 1-D loop (perfect sensing) for one demand sequence."""
    x, v = plant.x_lo, 0.0
    queue = [0.0] * latency_steps
    xs = [x]
    wants = getattr(controller, "pending_steps", 0) > 0
    for vd in demands:
        if wants:  # the commands it sent, not yet applied (oldest first)
            u = float(controller.command_many(plant.x_hi - x, v, vd, 0.0,
                                              pending=np.array(queue))[0])
        else:
            u = float(controller.command_many(plant.x_hi - x, v, vd, 0.0)[0])
        if latency_steps:
            queue.append(u)
            u = queue.pop(0)
        x = min(max(x + v * plant.dt, plant.x_lo), plant.x_hi)
        v = min(max(plant.sigma1 * v + plant.sigma2 * min(max(u, plant.v_lo), plant.v_hi),
                    plant.v_lo), plant.v_hi)
        xs.append(x)
    return np.asarray(xs)
