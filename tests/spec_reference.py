"""An independent implementation of the longitudinal model, written from the spec.

Every formula here is transcribed from ``/work/shared/spec/model.md`` (§1 parameters, §2
dynamics, §3 grids, §4 drivers, §5 costs and tie rule); nothing is taken from the package's
transition model (no ``MDPModel``, ``make_grid`` or ``greedy``). The reference tests
(``tests/test_ref_*.py``) compare the package against these functions, so a bug that changes
the package's matrices and its outputs consistently (a reversed tie rule, an ignored β, a
wrong grid) still shows.

Only the vehicle's *inputs* are read from :class:`WheelchairParams` (masses, gains, Δt, ...);
σ1, σ2, the grids, the successors and the costs are recomputed here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: spec §5: Q-values within this relative distance of the minimum are ties.
TIE_RTOL = 1e-12


def sigmas(p) -> tuple[float, float]:
    """σ1, σ2 from the wheel-body dynamics (spec §1, "Derived")."""
    I_w = 0.5 * p.m_w * p.r**2
    I_zz = p.m_b / 12 * (0.45**2 + 0.25**2)
    J_m = p.J_a + p.J_g
    B_m = p.B_a + p.B_g
    a = (p.m_w + p.m_b / 4 + I_zz / p.l_w**2) * p.r**2 + I_w + p.eta_G * J_m * p.r_G**2
    b = (p.m_b / 4) * p.r**2 - I_zz * (p.r / p.l_w) ** 2
    c = p.eta_G * B_m * p.r_G**2
    e = p.eta_G * p.r_G
    xi0 = b**2 - a**2
    xi1, xi2, xi4, xi5 = a * c / xi0, -b * c / xi0, -a * e / xi0, b * e / xi0
    s1 = 1 + p.dt * (xi1 + xi2 - p.k_p * (xi4 + xi5))
    s2 = p.dt * p.k_p * (xi4 + xi5)
    return s1, s2


def _fl(q: float) -> int:  # floor of a ratio that may be an integer up to rounding
    return math.floor(q + 1e-9)


def _ce(q: float) -> int:
    return math.ceil(q - 1e-9)


@dataclass(frozen=True)
class RefGrid:
    """The paper-resolution grids of spec §3 (refinement 1)."""

    s1: float
    s2: float
    dt: float
    du: float
    dv: float
    dx: float
    x: np.ndarray
    v: np.ndarray
    u: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return (self.v.size, self.x.size)

    @property
    def j_zero(self) -> int:
        return int(np.argmin(np.abs(self.v)))


def grid(p, du: float | None = None) -> RefGrid:
    """Spec §3: Δv = σ1·Δu·σ2, Δx = Δv·Δt, bumpers, inward-snapped speed limits, controls."""
    s1, s2 = sigmas(p)
    du = p.du if du is None else du
    dv = s1 * du * s2
    dx = dv * p.dt
    i_lo, i_hi = _ce(p.bumper_lo / dx), _fl((p.range_max + p.bumper_margin) / dx)
    x = np.arange(i_lo, i_hi + 1) * dx
    span = (x[-1] - x[0]) / p.dt
    j_lo = max(_ce(p.v_min / dv), _ce(-span / dv))
    j_hi = min(_fl(p.v_max / dv), _fl(span / dv))
    v = np.arange(j_lo, j_hi + 1) * dv
    u = np.arange(_ce(p.v_min / du), _fl(p.v_max / du) + 1) * du
    return RefGrid(s1, s2, p.dt, du, dv, dx, x, v, u)


def step(g: RefGrid, x: float, v: float, request: float) -> tuple[float, float]:
    """One step of spec §2 (no snapping): request = v_d + v_u before the power module."""
    x_next = min(max(x + v * g.dt, g.x[0]), g.x[-1])
    c = min(max(request, g.v[0]), g.v[-1])
    v_next = min(max(g.s1 * v + g.s2 * c, g.v[0]), g.v[-1])
    return x_next, v_next


def successors(g: RefGrid, values: np.ndarray) -> np.ndarray:
    """Flat successor index of every (control a, demand k, state s): shape (n_u, n_w, N).

    The state s = j·n_x + i is (x_i, v_j); §2 then snapping to the nearest grid point on
    each axis (§3).
    """
    V, X = np.meshgrid(g.v, g.x, indexing="ij")
    x_next = np.clip(X + V * g.dt, g.x[0], g.x[-1])
    i_next = np.rint((x_next - g.x[0]) / g.dx).astype(int)
    out = np.empty((g.u.size, len(values), V.size), dtype=int)
    for a, u in enumerate(g.u):
        for k, w in enumerate(values):
            c = np.clip(u + w, g.v[0], g.v[-1])
            v_next = np.clip(g.s1 * V + g.s2 * c, g.v[0], g.v[-1])
            j_next = np.rint((v_next - g.v[0]) / g.dv).astype(int)
            out[a, k] = (j_next * g.x.size + i_next).ravel()
    return out


def terminal_mask(g: RefGrid) -> np.ndarray:
    """Spec §5: the single state at rest at the obstacle, (x_hi, 0)."""
    m = np.zeros(g.shape, dtype=bool)
    m[g.j_zero, -1] = True
    return m


def stage_cost(g: RefGrid, penalty: bool, beta: float) -> np.ndarray:
    """Spec §5: Δt, or β·Δt pushing into the obstacle / reversing out of range; 0 terminal."""
    cost = np.full(g.shape, g.dt)
    if penalty:
        cost[g.v > 0, -1] = beta * g.dt
        cost[g.v < 0, 0] = beta * g.dt
    cost[terminal_mask(g)] = 0.0
    return cost


def q_values(g, succ, probs, cost, J) -> np.ndarray:
    """Q[a, s] = g(s) + Σ_w p(w)·J(successor(s, u_a, w)), shape (n_u, N)."""
    Jf = np.asarray(J, dtype=float).ravel()
    Q = np.zeros(succ.shape[::2])
    for k, pk in enumerate(probs):
        Q += pk * Jf[succ[:, k]]
    return Q + cost.ravel()[None, :]


def preference(u: np.ndarray) -> list[int]:
    """Spec §5 tie order: smallest |u| first, then the lowest u."""
    return sorted(range(len(u)), key=lambda a: (round(abs(float(u[a])), 12), float(u[a])))


def greedy(Q: np.ndarray, u: np.ndarray, rtol: float = TIE_RTOL) -> np.ndarray:
    """Index of the minimising control per column with the spec's tie rule."""
    qmin = Q.min(axis=0)
    tie = Q <= qmin + rtol * np.abs(qmin)
    best = np.full(Q.shape[1], -1)
    for a in reversed(preference(u)):  # the first preferred control among the ties wins
        best = np.where(tie[a], a, best)
    return best


@dataclass(frozen=True)
class RefMap:
    J: np.ndarray
    policy: np.ndarray  # u (m/s); 0 on the terminal state
    iterations: int
    delta: float


def greedy_policy(g, values, probs, penalty, beta, J) -> np.ndarray:
    """The spec's greedy control u (m/s) on J, shape (n_v, n_x); 0 on the terminal state."""
    succ = successors(g, values)
    cost = stage_cost(g, penalty, beta)
    Q = q_values(g, succ, probs, cost, np.nan_to_num(J))
    pol = g.u[greedy(Q, g.u)].reshape(g.shape)
    pol[terminal_mask(g)] = 0.0
    return pol


def value_iteration(g, values, probs, *, penalty: bool, beta: float = 10.0,
                    tol: float = 1e-13, max_iter: int = 50_000) -> RefMap:
    """J ← min_u (g + E J) from J = 0 (spec §5, Bellman's equation of the SSP).

    Stops when the sup-norm change, scaled by the observed contraction ρ/(1-ρ), is below
    ``tol``; then J is the fixed point to about ``tol`` on every state.
    """
    succ = successors(g, values)
    cost = stage_cost(g, penalty, beta)
    term = terminal_mask(g).ravel()
    J = np.zeros(term.size)
    prev = math.inf
    delta = math.inf
    iterations = 0
    for _ in range(max_iter):
        iterations += 1
        Jn = q_values(g, succ, probs, cost, J).min(axis=0)
        Jn[term] = 0.0
        delta = float(np.max(np.abs(Jn - J)))
        J = Jn
        rho = min(delta / prev, 0.999999) if prev > 0 else 0.0
        prev = delta
        if delta <= tol and delta * rho / (1 - rho) <= tol:
            break
    else:
        raise AssertionError(f"reference value iteration did not converge (delta {delta})")
    Jm = J.reshape(g.shape)
    return RefMap(Jm, greedy_policy(g, values, probs, penalty, beta, Jm), iterations, delta)
