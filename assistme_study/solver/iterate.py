"""Policy iteration and value iteration for the stochastic shortest-path problem."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ConvergenceWarning, SolverError
from .model import MDPModel

__all__ = [
    "TIE_RTOL",
    "EVAL_TOL",
    "Reachability",
    "reachability",
    "greedy",
    "evaluate_policy",
    "policy_iteration",
    "value_iteration",
    "IterationResult",
]

#: Q-values within this relative distance of the minimum are ties.
TIE_RTOL = 1e-12
#: Policy evaluation must leave a residual below this (seconds) on the non-terminal states.
EVAL_TOL = 1e-12


@dataclass(frozen=True, eq=False)
class Reachability:
    """Almost-sure reachability of the terminal set.

    Attributes
    ----------
    active : ndarray of bool, (n_v, n_x)
        Non-terminal states from which some policy reaches the terminal set with
        probability 1 (the states that are solved).
    excluded : ndarray of bool, (n_v, n_x)
        Non-terminal states from which no policy does (NaN in the maps).
    safe : ndarray of bool, (n_u, n_v, n_x)
        Controls whose every successor stays in the solvable set.
    policy : ndarray of int, (n_v, n_x)
        A proper initial policy (control indices): from a state first reached at BFS
        layer ℓ it takes a safe control with a successor in a layer < ℓ.
    layers : int
        Number of BFS layers.
    """

    active: np.ndarray
    excluded: np.ndarray
    safe: np.ndarray
    policy: np.ndarray
    layers: int


def _combine(model: MDPModel, H: np.ndarray, ks: np.ndarray, op) -> np.ndarray:
    """Combine a boolean post-decision array (n_c, N) over each control's demands -> (n_u, N)."""
    out = H[model.c_index[:, ks[0]]]
    for k in ks[1:]:
        op(out, H[model.c_index[:, k]], out=out)
    return out


def reachability(model: MDPModel) -> Reachability:
    """Find the states that can reach the terminal set almost surely, and a proper policy.

    Nested fixed point (almost-sure reachability in an MDP): with S the candidate set,
    keep the controls whose successors all stay in S, collect by backward breadth-first
    search the states that reach the terminal set with positive probability using only
    those controls; repeat with S replaced by that set until it no longer shrinks. The
    BFS is vectorised over states, one pass per layer.

    Raises
    ------
    SolverError
        If no non-terminal state can reach the terminal set almost surely (no proper
        policy exists).
    """
    term = model.terminal_mask.ravel()
    n = term.size
    ks = np.flatnonzero(model.driver.probabilities > 0)
    pref = model.preference
    in_s = np.ones(n, dtype=bool)
    while True:
        safe = ~_combine(model, ~model.post_decision(in_s), ks, np.logical_or)
        safe_pref = safe[pref]
        reached = term.copy()
        policy = np.full(n, pref[0], dtype=np.intp)
        layers = 0
        cand = np.flatnonzero(in_s & ~term)
        while cand.size:
            hit = reached[model.post_index[:, cand]]  # (n_c, n_cand)
            good = hit[model.c_index[pref, ks[0]]]
            for k in ks[1:]:
                good |= hit[model.c_index[pref, k]]
            good &= safe_pref[:, cand]
            ok = good.any(axis=0)
            if not ok.any():
                break
            layers += 1
            new = cand[ok]
            policy[new] = pref[np.argmax(good[:, ok], axis=0)]
            reached[new] = True
            cand = cand[~ok]
        if np.array_equal(reached, in_s):
            break
        in_s = reached
    shape = model.shape
    active = (in_s & ~term).reshape(shape)
    if not active.any():
        raise SolverError(
            "no state can reach the terminal state with probability 1: no proper policy "
            "exists for this driver and grid"
        )
    excluded = (~in_s).reshape(shape)
    return Reachability(active, excluded, safe.reshape((-1, *shape)), policy.reshape(shape),
                        layers)


def greedy(Q: np.ndarray, preference: np.ndarray, rtol: float = TIE_RTOL) -> np.ndarray:
    """Minimising control index per state with the tie rule.

    Controls whose Q is within ``rtol``·|min Q| of the minimum are ties; the first of
    ``preference`` (smallest |u|, then lowest u) among them wins. ``inf`` marks
    forbidden controls.
    """
    qmin = Q.min(axis=0)
    ties = Q <= qmin + rtol * np.abs(qmin)
    first = np.argmax(ties[preference], axis=0)
    return preference[first]


class _PolicyOperator:
    """x ↦ (I − P_π) x on the N states plus a zero sink (index N) by gathers.

    Successors outside the active set (terminal or excluded) point to the sink, whose
    value stays exactly 0; rows outside the active set have no successors, so the system
    reads x = b = 0 there.
    """

    def __init__(self, model: MDPModel, policy: np.ndarray, active: np.ndarray) -> None:
        n = model.n_states
        act = np.append(active.ravel(), False)
        pol = np.asarray(policy).ravel()
        ks = np.flatnonzero(model.driver.probabilities > 0)
        self.probs = model.driver.probabilities[ks]
        rows = np.arange(n)
        succ = np.empty((ks.size, n + 1), dtype=np.intp)
        for row, k in enumerate(ks):  # a handful of demand values; vectorised over states
            sk = model.post_index[model.c_index[pol, k], rows]
            succ[row, :n] = np.where(act[sk], sk, n)
        succ[:, :n][:, ~act[:n]] = n
        succ[:, n] = n
        self.succ = succ
        self.n = n
        nk = ks.size
        data = np.broadcast_to(self.probs[:, None], succ.shape).T.ravel()
        indptr = np.arange(0, nk * (n + 1) + 1, nk)
        self._P = sp.csr_matrix((data, succ.T.ravel(), indptr), shape=(n + 1, n + 1))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return x - self._P @ x

    def matrix(self, active: np.ndarray) -> sp.csr_matrix:
        """I − P_π restricted to the active states, as CSR."""
        act = active.ravel()
        m = int(act.sum())
        idx = np.full(self.n + 1, -1, dtype=np.intp)
        idx[np.flatnonzero(act)] = np.arange(m)
        cols = idx[self.succ[:, : self.n][:, act]]  # (nk, m)
        rows = np.broadcast_to(np.arange(m), cols.shape)
        vals = np.broadcast_to(self.probs[:, None], cols.shape)
        keep = cols >= 0
        P = sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(m, m))
        return sp.identity(m, format="csr") - P


def evaluate_policy(
    model: MDPModel,
    policy: np.ndarray,
    active: np.ndarray,
    *,
    tol: float = EVAL_TOL,
    x0: np.ndarray | None = None,
    method: str = "auto",
) -> tuple[np.ndarray, float]:
    """Exact cost of a stationary policy on the ``active`` states (0 on terminal states).

    Solves (I − P_π) J = g over the active states until the residual
    max|J − g − P_π J| is below ``tol``: by BiCGSTAB on a gather-based operator
    (warm-started from ``x0``, stopped on the recomputed sup-norm residual) when
    ``method="auto"``, falling back to a sparse LU with iterative refinement when the
    Krylov solve does not reach ``tol``; ``method="lu"`` goes straight to the LU.

    Returns
    -------
    J : ndarray (n_v, n_x)
        Cost-to-go; NaN outside ``active`` and the terminal set.
    residual : float

    Raises
    ------
    SolverError
        If the system is singular (the policy is improper: it never terminates from
        some state), the policy leaves the solvable set, or the solution is not finite
        and positive.
    """
    if method not in ("auto", "lu"):
        raise ValueError(f"method must be 'auto' or 'lu', got {method!r}")
    n = model.n_states
    act = active.ravel()
    op = _PolicyOperator(model, policy, active)
    raw = model.post_index[model.c_index[np.asarray(policy).ravel()[act][None, :],
                                         np.flatnonzero(model.driver.probabilities > 0)[:, None]],
                           np.flatnonzero(act)[None, :]]
    if np.any(~act[raw] & ~model.terminal_mask.ravel()[raw]):
        raise SolverError("the policy leaves the solvable set: it is improper")
    b = np.zeros(n + 1)
    b[:n][act] = model.cost.ravel()[act]
    x = np.zeros(n + 1)
    if x0 is not None:
        x[:n][act] = np.nan_to_num(np.asarray(x0, dtype=float).ravel()[act])
    res = np.inf
    if method == "auto":
        x, res = _bicgstab(op, b, x, tol)
    if not res < tol:  # direct fallback (or the requested method)
        xa, res = _lu_solve(op.matrix(active), b[:n][act], tol)
        x = np.zeros(n + 1)
        x[:n][act] = xa
    xa = x[:n][act]
    if not (np.all(np.isfinite(xa)) and np.all(xa > 0)) or not np.isfinite(res):
        raise SolverError("policy evaluation gave non-finite or non-positive costs: the "
                          "policy is improper or the system is singular")
    J = np.full(n, np.nan)
    J[act] = xa
    J[model.terminal_mask.ravel()] = 0.0
    return J.reshape(model.shape), res


def _lu_solve(A: sp.csr_matrix, b: np.ndarray, tol: float) -> tuple[np.ndarray, float]:
    try:
        lu = spla.splu(A.tocsc(), permc_spec="COLAMD")
    except RuntimeError as exc:
        raise SolverError(f"singular policy-evaluation system (improper policy): {exc}") from exc
    x = lu.solve(b)
    res = np.inf
    for _ in range(5):
        resid = b - A @ x
        res = float(np.max(np.abs(resid))) if b.size else 0.0
        if not np.isfinite(res) or res < tol:
            break
        x = x + lu.solve(resid)
    return x, res


def _bicgstab(op, b: np.ndarray, x0: np.ndarray, tol: float, maxiter: int = 500):
    """Unpreconditioned BiCGSTAB stopped on the recomputed sup-norm residual < tol/2."""
    x = x0.copy()
    r = b - op(x)
    target = 0.5 * tol
    res = float(np.max(np.abs(r)))
    if res < target:
        return x, res
    r_hat = r.copy()
    rho = alpha = omega = 1.0
    v = np.zeros_like(b)
    p = np.zeros_like(b)
    for _ in range(maxiter):
        rho_new = float(r_hat @ r)
        if rho_new == 0.0 or omega == 0.0:
            break
        beta = (rho_new / rho) * (alpha / omega)
        rho = rho_new
        p -= omega * v
        p *= beta
        p += r
        v = op(p)
        denom = float(r_hat @ v)
        if denom == 0.0:
            break
        alpha = rho / denom
        r -= alpha * v  # r is now s
        t = op(r)
        tt = float(t @ t)
        omega = float(t @ r) / tt if tt > 0 else 0.0
        x += alpha * p
        x += omega * r
        r -= omega * t
        if float(np.max(np.abs(r))) < target:
            r = b - op(x)  # confirm on the true residual
            res = float(np.max(np.abs(r)))
            if res < target:
                return x, res
            r_hat = r.copy()  # restart from the true residual
            rho = alpha = omega = 1.0
            v[:] = 0.0
            p[:] = 0.0
    r = b - op(x)
    return x, float(np.max(np.abs(r)))


@dataclass(frozen=True, eq=False)
class IterationResult:
    """Raw output of :func:`policy_iteration` / :func:`value_iteration`."""

    J: np.ndarray
    policy: np.ndarray
    trace: list[dict]
    iterations: int
    converged: bool
    reach: Reachability
    residual: float


def _q_masked(model: MDPModel, J: np.ndarray, reach: Reachability) -> np.ndarray:
    Q = model.q_values(np.where(np.isnan(J), 0.0, J))
    Q[~reach.safe] = np.inf
    return Q


def _bellman_residual(model, J, reach) -> float:
    Q = _q_masked(model, J, reach)
    res = np.abs(Q.min(axis=0) - J)[reach.active]
    return float(res.max()) if res.size else 0.0


def policy_iteration(
    model: MDPModel,
    *,
    max_iter: int = 100,
    reach: Reachability | None = None,
    eval_method: str = "auto",
) -> IterationResult:
    """Policy iteration from the proper BFS policy, with exact evaluation.

    Each step evaluates the current policy exactly (:func:`evaluate_policy`), records
    the mean of J over the solved states and the number of controls the improvement
    changes, and improves with :func:`greedy`. Stops when the improvement changes
    nothing.

    Warns
    -----
    ConvergenceWarning
        If ``max_iter`` evaluations pass without a stable policy.
    """
    reach = reachability(model) if reach is None else reach
    act = reach.active
    policy = reach.policy.copy()
    trace: list[dict] = []
    converged = False
    J = res = None
    for it in range(1, max_iter + 1):
        J, res = evaluate_policy(model, policy, act, x0=J, method=eval_method)
        new = greedy(_q_masked(model, J, reach), model.preference)
        changed = int(np.count_nonzero((new != policy) & act))
        trace.append({"iteration": it, "mean_J": float(J[act].mean()), "changed": changed})
        if changed == 0:
            converged = True
            break
        policy = np.where(act, new, policy)
    if not converged:
        warnings.warn(
            f"policy iteration stopped at max_iter={max_iter} before the policy was stable",
            ConvergenceWarning,
            stacklevel=3,
        )
    policy = np.where(act, policy, -1)
    return IterationResult(J, policy, trace, len(trace), converged, reach, res)


def value_iteration(
    model: MDPModel,
    *,
    tol: float = 1e-12,
    max_iter: int = 100_000,
    reach: Reachability | None = None,
) -> IterationResult:
    """Value iteration J ← min_u (g + E J) from J = 0, on the solvable states.

    Stops when the estimated distance to the fixed point, δ_n·ρ/(1 − ρ) with δ_n the
    sup-norm change and ρ the observed contraction δ_n/δ_{n−1}, and δ_n itself are
    below ``tol``. The policy is greedy (tie rule) on the final J. The trace records
    the mean of J every iteration and the number of greedy controls that changed.

    Warns
    -----
    ConvergenceWarning
        If ``max_iter`` iterations pass first.
    """
    reach = reachability(model) if reach is None else reach
    act = reach.active
    J = np.where(reach.excluded, np.nan, 0.0)
    prev_delta = np.inf
    prev_pol = None
    trace: list[dict] = []
    converged = False
    for it in range(1, max_iter + 1):
        Q = _q_masked(model, J, reach)
        pol = greedy(Q, model.preference)
        Jn = np.where(act, Q.min(axis=0), J)
        delta = float(np.max(np.abs(Jn - J)[act]))
        changed = -1 if prev_pol is None else int(np.count_nonzero((pol != prev_pol) & act))
        J, prev_pol = Jn, pol
        trace.append({"iteration": it, "mean_J": float(J[act].mean()), "changed": changed})
        rho = min(delta / prev_delta, 0.999999) if prev_delta > 0 else 0.0
        prev_delta = delta
        if delta <= tol and delta * rho / (1 - rho) <= tol:
            converged = True
            break
    if not converged:
        warnings.warn(
            f"value iteration stopped at max_iter={max_iter} before converging",
            ConvergenceWarning,
            stacklevel=3,
        )
    policy = greedy(_q_masked(model, J, reach), model.preference)
    policy = np.where(act, policy, -1)
    res = _bellman_residual(model, J, reach)
    return IterationResult(J, policy, trace, len(trace), converged, reach, res)
