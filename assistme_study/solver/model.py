"""Vectorised transition model of the stochastic shortest-path problem (spec §2, §5)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from ..errors import ParameterError
from .drivers import DriverModel
from .grid import Grid, TerminalSet

__all__ = ["MDPModel", "build_model"]


@dataclass(frozen=True, eq=False)
class MDPModel:
    """The separable transition model on a grid.

    The state (x, v) is stored as row ``j`` (speed) and column ``i`` (position) of an
    ``(n_v, n_x)`` map; the flat index is ``j·n_x + i``. The dynamics are separable:

    * ``X[j, i]`` — the next column, clip(i + j_lo + j): deterministic given (x, v), exact
      on the grid because Δx = Δv·Δt;
    * the requested speed c = clip(u + v_d, v_lo, v_hi) takes ``n_c`` distinct values
      ``c_values``; ``c_index[a, k]`` is the one reached by control ``a`` and demand ``k``;
    * ``V_next[j, m]`` — the next row, nearest grid point of σ1·v_j + σ2·c_m (clipped);
    * ``mix[a, m]`` — probability that control ``a`` requests ``c_m``.

    So ``J(x', v')`` averaged over v_d is ``mix @ H`` with the post-decision values
    ``H[m, j, i] = J[V_next[j, m], X[j, i]]``; no generic state-by-state matrix is needed.

    Attributes
    ----------
    grid, driver : Grid, DriverModel
    penalty : bool
    beta : float
    terminal : TerminalSet
    terminal_mask : ndarray of bool, shape (n_v, n_x)
    cost : ndarray, shape (n_v, n_x)
        Stage cost g (0 on terminal states).
    preference : ndarray of int
        Control indices sorted by (|u|, u): the tie-break order.
    """

    grid: Grid
    driver: DriverModel
    penalty: bool
    beta: float
    terminal: TerminalSet
    X: np.ndarray = field(repr=False)
    c_values: np.ndarray = field(repr=False)
    c_index: np.ndarray = field(repr=False)
    V_next: np.ndarray = field(repr=False)
    mix: np.ndarray = field(repr=False)
    terminal_mask: np.ndarray = field(repr=False)
    cost: np.ndarray = field(repr=False)
    preference: np.ndarray = field(repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        """``(n_v, n_x)``."""
        return self.grid.shape

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.grid.n_states

    # -- post-decision values -------------------------------------------------------------
    @cached_property
    def post_index(self) -> np.ndarray:
        """Flat successor index ``V_next[j, m]·n_x + X[j, i]``, shape (n_c, n_v·n_x)."""
        idx = self.V_next.T[:, :, None] * self.grid.n_x + self.X[None, :, :]
        idx = idx.reshape(self.c_values.size, -1)
        dtype = np.int32 if self.n_states < 2**31 - 1 else np.intp
        return idx.astype(dtype)

    def post_decision(self, J: np.ndarray) -> np.ndarray:
        """Return ``H[m, s] = J[V_next[j, m], X[j, i]]`` (s = j·n_x + i), shape (n_c, N)."""
        return np.asarray(J).ravel()[self.post_index]

    def q_values(self, J: np.ndarray) -> np.ndarray:
        """Return Q[a, j, i] = g(j, i) + E_w J(successor) for every control, (n_u, n_v, n_x)."""
        Q = (self.mix @ self.post_decision(J)).reshape((self.grid.n_u, *self.shape))
        Q += self.cost[None]
        return Q

    # -- sparse views -------------------------------------------------------------------
    def successors(self, policy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """COO triplets (rows, cols, probs) of the policy's successor distribution.

        ``policy`` holds control indices, shape (n_v, n_x). Terminal rows are included
        (the caller drops them); duplicates are not summed.
        """
        n_v, n_x = self.shape
        pol = np.asarray(policy, dtype=np.intp).reshape(self.shape)
        rows_j = np.broadcast_to(np.arange(n_v)[:, None], self.shape)
        rows = np.arange(n_v * n_x).reshape(self.shape)
        ks = np.flatnonzero(self.driver.probabilities > 0)
        r_list, c_list, p_list = [], [], []
        for k in ks:  # loop over the few demand values, vectorised over states
            m = self.c_index[pol, k]
            jn = self.V_next[rows_j, m]
            r_list.append(rows.ravel())
            c_list.append((jn * n_x + self.X).ravel())
            p_list.append(np.full(rows.size, self.driver.probabilities[k]))
        return np.concatenate(r_list), np.concatenate(c_list), np.concatenate(p_list)

    def policy_matrix(self, policy: np.ndarray) -> sp.csr_matrix:
        """Sparse N × N matrix of successor probabilities under ``policy`` (terminal absorbing)."""
        r, c, p = self.successors(policy)
        n = self.n_states
        term = self.terminal_mask.ravel()
        keep = ~term[r]
        t = np.flatnonzero(term)
        r = np.concatenate([r[keep], t])
        c = np.concatenate([c[keep], t])
        p = np.concatenate([p[keep], np.ones(t.size)])
        return sp.csr_matrix((p, (r, c)), shape=(n, n))

    def control_matrix(self, a: int) -> sp.csr_matrix:
        """Sparse N × N successor matrix of the constant control ``u[a]`` (terminal absorbing).

        Rows sum to 1; this is the form pymdptoolbox and other generic solvers take.
        """
        if not 0 <= a < self.grid.n_u:
            raise ParameterError(f"control index must be in [0, {self.grid.n_u}), got {a!r}")
        return self.policy_matrix(np.full(self.shape, a, dtype=np.intp))

    def control_matrices(self) -> list[sp.csr_matrix]:
        """One :meth:`control_matrix` per control."""
        return [self.control_matrix(a) for a in range(self.grid.n_u)]

#: Largest penalty factor beta: the penalised stage cost beta*dt and the costs to go stay far
#: inside the float range (a factor of 1e300 makes policy evaluation meaningless).
MAX_BETA = 1e6
#: Smallest penalty factor beta the solver honours. Below it the penalised stage cost
#: beta*dt comes near the tie tolerance of policy improvement (``TIE_RTOL`` = 1e-12 relative
#: on costs to go of about 10 s): improvement can no longer tell a loop on the penalised
#: states from progress, and the evaluation of the policy it picks is singular (seen from
#: beta = 1e-11 on the expert and naughty maps; 1e-9 still solves, so the bound keeps a
#: factor 1000 of margin).
MIN_BETA = 1e-6


def beta_error(beta) -> ParameterError:
    """The error for a beta outside [MIN_BETA, MAX_BETA] (0 makes the unsafe boundary states
    free, so staying there forever costs nothing and no policy is proper)."""
    why = (" (at 0 the penalised states cost nothing: no policy is proper)"
           if isinstance(beta, int | float) and beta == 0 else
           " (below it the penalised cost is within the solver's tie tolerance)"
           if isinstance(beta, int | float) and 0 < beta < MIN_BETA else "")
    return ParameterError(f"beta must be a number in [{MIN_BETA:g}, {MAX_BETA:g}], got "
                          f"{beta!r}{why}")


def build_model(
    grid: Grid,
    driver: DriverModel,
    *,
    penalty: bool = False,
    beta: float = 10.0,
    terminal: TerminalSet | None = None,
) -> MDPModel:
    """Build the vectorised transition model and stage costs.

    Parameters
    ----------
    grid : Grid
    driver : DriverModel
    penalty : bool, default False
        Use the penalised stage cost g = β·Δt on (x = x_hi, v > 0) and (x = x_lo, v < 0).
    beta : float, default 10
        Penalty factor, in [:data:`MIN_BETA`, :data:`MAX_BETA`] = [1e-6, 1e6].
    terminal : TerminalSet, optional
        Default: the paper's single cell (x_hi, 0).

    Returns
    -------
    MDPModel
    """
    terminal = TerminalSet() if terminal is None else terminal
    if not (np.isfinite(beta) and MIN_BETA <= beta <= MAX_BETA):
        raise beta_error(beta)
    p = grid.params
    n_v, n_x = grid.shape
    s = np.arange(n_v) + grid.j_lo  # signed speed index: x' = x + s·Δx
    X = np.clip(np.arange(n_x)[None, :] + s[:, None], 0, n_x - 1).astype(np.intp)
    req = np.clip(grid.u[:, None] + driver.values[None, :], grid.v_lo, grid.v_hi)
    # merge requests equal up to rounding noise (u + w lands on the same lattice point)
    key = np.round(req / grid.dv, 9)
    c_key, c_index = np.unique(key, return_inverse=True)
    c_index = c_index.reshape(req.shape)
    c_values = np.empty(c_key.size)
    c_values[c_index.ravel()] = req.ravel()
    vnext = p.sigma1 * grid.v[:, None] + p.sigma2 * c_values[None, :]
    V_next = np.clip(np.rint(vnext / grid.dv).astype(np.intp) - grid.j_lo, 0, n_v - 1)
    mix = np.zeros((grid.n_u, c_values.size))
    np.add.at(mix, (np.repeat(np.arange(grid.n_u), driver.values.size), c_index.ravel()),
              np.tile(driver.probabilities, grid.n_u))
    tmask = terminal.mask(grid)
    cost = np.full(grid.shape, p.dt)
    if penalty:
        cost[grid.v > 0, -1] = beta * p.dt
        cost[grid.v < 0, 0] = beta * p.dt
    cost[tmask] = 0.0
    preference = np.lexsort((grid.u, np.round(np.abs(grid.u), 12)))
    for arr in (X, c_values, c_index, V_next, mix, tmask, cost, preference):
        arr.setflags(write=False)
    return MDPModel(grid, driver, bool(penalty), float(beta), terminal, X, c_values, c_index,
                    V_next, mix, tmask, cost, preference)
