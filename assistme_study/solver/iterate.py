"""Policy iteration and value iteration for the stochastic shortest-path problem.

Two implementations of the same algorithms: NumPy / SciPy (the reference, always
available) and compiled C kernels (``_kernels.c`` through :mod:`._fast`, built at install
when a C compiler is present). ``backend="auto"`` takes the kernels when they are
installed; both give the same reachability sets, initial policy, policies, iteration
counts and traces, and values to rounding (``tests/test_solver_kernels.py``).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from ..errors import ConvergenceWarning, SolverError
from . import _fast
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
#: Policy evaluation must leave a residual below this (seconds) on the non-terminal states,
#: scaled up with stage costs above the default's (:func:`eval_tolerance`).
EVAL_TOL = 1e-12
#: The penalty factor up to which :data:`EVAL_TOL` applies unscaled (the default beta).
_TOL_BETA = 10.0


def eval_tolerance(model) -> float:
    """The residual tolerance of policy evaluation on ``model``: :data:`EVAL_TOL` times
    beta / 10 on a penalised model whose beta exceeds the default 10, else :data:`EVAL_TOL`.

    Rounding leaves a residual of a few ulps of the costs to go, which grow with the
    penalised stage cost beta*dt: with beta = 1e6 an exact solve leaves about 1e-9 s where
    beta = 10 leaves 1e-14 s. A tolerance fixed in seconds would call the first policy
    improper; this one is the same 1e-12 s up to the default beta and relative to the costs
    above it (1e-7 s at 1e6).
    """
    beta = float(model.beta) if model.penalty else 0.0
    return EVAL_TOL * max(1.0, beta / _TOL_BETA) if math.isfinite(beta) else EVAL_TOL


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
        A proper initial policy (control indices): from a state at BFS layer ℓ it takes,
        among the safe controls with a successor in a layer < ℓ, one whose expected
        successor layer is smallest (ties: the tie rule of :func:`greedy`). Each step has
        a positive probability of lowering the layer, so the policy terminates with
        probability 1.
    layers : int
        Number of BFS layers.
    layer : ndarray of int, (n_v, n_x)
        BFS layer of each state (0 on the terminal set, -1 on excluded states): the
        fewest steps in which some policy can reach the terminal set.
    """

    active: np.ndarray
    excluded: np.ndarray
    safe: np.ndarray
    policy: np.ndarray
    layers: int
    layer: np.ndarray


def _combine(model: MDPModel, H: np.ndarray, ks: np.ndarray, op) -> np.ndarray:
    """Combine a boolean post-decision array (n_c, N) over each control's demands -> (n_u, N)."""
    out = H[model.c_index[:, ks[0]]]
    for k in ks[1:]:
        op(out, H[model.c_index[:, k]], out=out)
    return out


def reachability(model: MDPModel, *, backend: str = "auto") -> Reachability:
    """Find the states that can reach the terminal set almost surely, and a proper policy.

    Nested fixed point (almost-sure reachability in an MDP): with S the candidate set,
    keep the controls whose successors all stay in S, collect by backward breadth-first
    search the states that reach the terminal set with positive probability using only
    those controls; repeat with S replaced by that set until it no longer shrinks. The
    BFS is vectorised over states, one pass per layer (``backend="numpy"``), or runs in
    the compiled kernel over the predecessors of each layer (``"c"``; ``"auto"`` takes it
    when installed): both give the same sets, safe controls and policy.

    Raises
    ------
    SolverError
        If no non-terminal state can reach the terminal set almost surely (no proper
        policy exists).
    """
    if _fast.backend(backend) == "c":
        in_s, safe, policy, layer = _fast.Kernels(model).reach(TIE_RTOL)
        return _reach_result(model, in_s, safe, policy, layer)
    term = model.terminal_mask.ravel()
    n = term.size
    ks = np.flatnonzero(model.driver.probabilities > 0)
    pref = model.preference
    in_s = np.ones(n, dtype=bool)
    unreached = np.iinfo(np.int32).max
    while True:
        safe = ~_combine(model, ~model.post_decision(in_s), ks, np.logical_or)
        safe_pref = safe[pref]
        layer = np.where(term, 0, unreached).astype(np.int32)
        cand = np.flatnonzero(in_s & ~term)
        level = 0
        while cand.size:
            hit = layer[model.post_index[:, cand]] <= level  # (n_c, n_cand): reached
            good = hit[model.c_index[pref, ks[0]]]
            for k in ks[1:]:
                good |= hit[model.c_index[pref, k]]
            good &= safe_pref[:, cand]
            ok = good.any(axis=0)
            if not ok.any():
                break
            level += 1
            layer[cand[ok]] = level
            cand = cand[~ok]
        reached = layer != unreached
        if np.array_equal(reached, in_s):
            break
        in_s = reached
    policy = _initial_policy(model, layer, safe, ks)
    return _reach_result(model, in_s, safe, policy, np.where(in_s, layer, -1))


def _initial_policy(model, layer: np.ndarray, safe: np.ndarray, ks: np.ndarray) -> np.ndarray:
    """Proper policy from the BFS layers: a lower layer is possible, the expected one least."""
    pref = model.preference
    succ_layer = layer[model.post_index].astype(float)  # (n_c, N)
    down = np.zeros(safe.shape, dtype=bool)
    expected = np.zeros(safe.shape)
    for k, pk in zip(ks, model.driver.probabilities[ks], strict=True):
        lk = succ_layer[model.c_index[:, k]]
        down |= lk < layer
        expected += pk * lk
    expected[~(down & safe)] = np.inf
    policy = greedy(expected, pref)
    policy[~np.isfinite(expected.min(axis=0))] = pref[0]  # terminal or unreached
    return policy


def _reach_result(model, in_s, safe, policy, layer) -> Reachability:
    term = model.terminal_mask.ravel()
    shape = model.shape
    active = (in_s & ~term).reshape(shape)
    if not active.any():
        raise SolverError(
            "no state can reach the terminal state with probability 1: no proper policy "
            "exists for this driver and grid"
        )
    excluded = (~in_s).reshape(shape)
    layer = layer.reshape(shape)
    return Reachability(active, excluded, safe.reshape((-1, *shape)), policy.reshape(shape),
                        int(layer.max()), layer)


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
    max|J − g − P_π J| is below ``tol``. With ``method="auto"`` the system is ordered
    by the strongly connected components of the policy graph (topologically), which
    makes it block lower triangular: a sparse triangular substitution, plus an exact
    sparse / dense solve of each non-trivial component (see :class:`_TopoSolver`). If
    that does not reach ``tol``, a BiCGSTAB on a gather-based operator (warm-started
    from ``x0``) and then a sparse LU with iterative refinement are tried;
    ``method="lu"`` goes straight to the LU.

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
    return _evaluate(model, policy, active, tol, x0, method, None)


def _evaluate(model, policy, active, tol, x0, method, topo):
    """:func:`evaluate_policy` with an optional prebuilt :class:`_TopoSolver`."""
    n = model.n_states
    act = active.ravel()
    x = None
    res = np.inf
    if method == "auto":
        topo = _TopoSolver(model, active) if topo is None else topo
        x, res = topo.solve(policy)  # raises SolverError on an improper policy
    if not res < tol:
        op = _PolicyOperator(model, policy, active)
        raw = model.post_index[model.c_index[np.asarray(policy).ravel()[act][None, :],
                                             np.flatnonzero(model.driver.probabilities > 0)
                                             [:, None]],
                               np.flatnonzero(act)[None, :]]
        if np.any(~act[raw] & ~model.terminal_mask.ravel()[raw]):
            raise SolverError("the policy leaves the solvable set: it is improper")
        b = np.zeros(n + 1)
        b[:n][act] = model.cost.ravel()[act]
        if method == "auto":
            xs = np.zeros(n + 1)
            if x is not None and np.all(np.isfinite(x)):
                xs[:n][act] = x[act]
            elif x0 is not None:
                xs[:n][act] = np.nan_to_num(np.asarray(x0, dtype=float).ravel()[act])
            xs, res = _bicgstab(op, b, xs, tol)
            x = xs[:n]
        if not res < tol:  # direct fallback (or the requested method)
            xa, res = _lu_solve(op.matrix(active), b[:n][act], tol)
            x = np.zeros(n)
            x[act] = xa
    xa = x[act]
    if not (np.all(np.isfinite(xa)) and np.all(xa > 0)) or not np.isfinite(res):
        raise SolverError("policy evaluation gave non-finite or non-positive costs: the "
                          "policy is improper or the system is singular")
    if not res < tol:
        raise SolverError(f"policy evaluation left a residual of {res:.3g} (tolerance "
                          f"{tol:.3g}): the system is singular or too ill-conditioned; the "
                          "policy is improper")
    J = np.full(n, np.nan)
    J[act] = xa
    J[model.terminal_mask.ravel()] = 0.0
    return J.reshape(model.shape), res


try:  # the triangular kernel behind scipy.sparse.linalg.spsolve_triangular, minus its set-up
    from scipy.sparse.linalg._dsolve._superlu import gstrs as _gstrs
except ImportError:  # pragma: no cover - other scipy layouts
    _gstrs = None

#: Components up to this size are solved densely, larger ones by a sparse LU.
_DENSE_BLOCK = 96
#: More non-trivial components than this, or one with more back edges than
#: ``_MAX_UPPER``: leave the system to the iterative solver.
_MAX_BLOCKS = 16
_MAX_UPPER = 4096


class _TopoSolver:
    """Exact policy evaluation by topological (strongly-connected-component) ordering.

    The graph of a policy is almost acyclic. SciPy numbers the strongly connected
    components in reverse topological order (checked on every call: any edge that
    breaks it sends the system to the iterative fallback), so ordering the states by
    component makes (I − P_π) block lower triangular with unit diagonal once each row
    is divided by 1 − p_self (self-loops). The strictly-upper entries E lie inside the
    non-trivial components; writing the ordered matrix as L − E:

    1. solve L y = b by sparse substitution (exact on every state upstream of the first
       non-trivial component);
    2. for each non-trivial component S in topological order, its exact values solve
       the small system (I − P)_SS x_S = b_S + P_{S,up} x_up with the upstream values
       already exact; its E entries then move to the right-hand side, and a new
       substitution makes the values exact up to the next component;
    3. a last substitution with all E entries on the right-hand side gives x.

    Every step is a direct solve, so x is exact up to rounding; the residual is checked
    by the caller's criterion. The graph and operator layouts (fixed ``n_k`` entries
    per row, a dummy node per demand for duplicate / inactive entries) do not change
    between policies and are built once.
    """

    def __init__(self, model: MDPModel, active: np.ndarray) -> None:
        n = model.n_states
        act = active.ravel()
        a = np.flatnonzero(act)
        m = a.size
        ks = np.flatnonzero(model.driver.probabilities > 0)
        nk = ks.size
        self.n, self.m, self.nk, self.nt = n, m, nk, m + nk
        self.a = a
        self.p = model.driver.probabilities[ks]
        self.g = model.cost.ravel()[a]
        # successors of the active states as compact indices: terminal -1, excluded -2
        idx = np.where(model.terminal_mask.ravel(), -1, -2).astype(np.int32)
        idx[a] = np.arange(m, dtype=np.int32)
        self.post = idx[model.post_index[:, a]].ravel()  # (n_c · m)
        self.offsets = [model.c_index[:, k].astype(np.intp) * m for k in ks]  # per demand
        self.ar = np.arange(m, dtype=np.int32)
        self.sinks = np.arange(m, m + nk, dtype=np.int32)  # one sink node per demand
        nt = self.nt
        self.g_indptr = np.concatenate([np.arange(0, m * nk + 1, nk),
                                        np.full(nk, m * nk)]).astype(np.int32)
        self.g_data = np.ones(m * nk)
        self.indptr = np.arange(0, nt * nk + 1, nk, dtype=np.intc)
        self.eye = (np.ones(nt), np.arange(nt, dtype=np.intc),
                    np.arange(nt + 1, dtype=np.intc))
        self.rowpos = np.arange(nt, dtype=np.intc)[:, None]
        self.vals0 = np.broadcast_to(-self.p, (nt, nk)).copy()

    def _tri(self, data: np.ndarray, cols: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Solve (I + D) x = b, D strictly lower (CSR: ``nk`` entries a row)."""
        nt = self.nt
        if _gstrs is not None:
            x, info = _gstrs("T", nt, nt, *self.eye, nt, data.size, data.ravel(),
                             cols.ravel(), self.indptr, b)
            if info:  # pragma: no cover - unit diagonal: cannot be singular
                raise SolverError("singular policy-evaluation system (improper policy)")
            return x
        A = sp.csr_matrix((data.ravel(), cols.ravel(), self.indptr),  # pragma: no cover
                          shape=(nt, nt))
        A.eliminate_zeros()  # pragma: no cover
        return spla.spsolve_triangular(A, b, lower=True, unit_diagonal=True)  # pragma: no cover

    def solve(self, policy: np.ndarray) -> tuple[np.ndarray | None, float]:
        """Return (J on the N states, residual), or (None, inf) when not applicable."""
        m, nk, nt = self.m, self.nk, self.nt
        pol_a = np.asarray(policy).ravel()[self.a]
        succ = np.empty((nk, m), dtype=np.int32)
        for k in range(nk):
            sk = self.post[self.offsets[k][pol_a] + self.ar]
            if m and sk.min() < -1:
                raise SolverError("the policy leaves the solvable set: it is improper")
            succ[k] = np.where(sk < 0, m + k, sk)
        selfm = succ == self.ar
        loops = np.flatnonzero(selfm.any(axis=0))
        g = self.g
        if loops.size:
            sl = selfm[:, loops]
            if np.any(sl.all(axis=0)):
                raise SolverError("singular policy-evaluation system (improper policy): a "
                                  "state's only successor is itself")
            scale = 1.0 / (1.0 - self.p @ sl)
            g = g.copy()
            g[loops] *= scale
        # graph without duplicate edges: SciPy's strong-component search does not
        # terminate on a CSR with duplicate entries (seen with SciPy 1.17)
        gind = np.empty((m, nk), dtype=np.int32)
        for k in range(nk):
            dup = np.zeros(m, dtype=bool)
            for j in range(k):
                dup |= succ[k] == succ[j]
            gind[:, k] = np.where(dup, m + k, succ[k]) if k else succ[k]
        graph = sp.csr_matrix((self.g_data, gind.ravel(), self.g_indptr), shape=(nt, nt))
        ncomp, lab = connected_components(graph, directed=True, connection="strong")
        if ncomp == nt:  # all singletons: the label is the position
            inv = lab.astype(np.intc, copy=False)
        else:
            perm = np.argsort(lab, kind="stable")
            inv = np.empty(nt, dtype=np.intc)
            inv[perm] = np.arange(nt, dtype=np.intc)
        rows = inv[:m]
        colp = np.zeros((nt, nk), dtype=np.intc)
        for k in range(nk):
            colp[rows, k] = inv[succ[k]]
        datap = self.vals0.copy()
        datap[inv[m:]] = 0.0
        if loops.size:
            datap[rows[loops]] = np.where(sl, 0.0, -self.p[:, None]).T * scale[:, None]
        bp = np.zeros(nt)
        bp[rows] = g
        upper = colp > self.rowpos
        if upper.any():
            ur, uc = np.nonzero(upper & (datap != 0.0))
            lab_p = np.empty(nt, dtype=lab.dtype)
            lab_p[inv] = lab
            if np.any(lab_p[ur] != lab_p[colp[ur, uc]]):
                return None, np.inf  # not block triangular: leave it to the iterative solver
            blocks, counts = np.unique(lab_p[ur], return_counts=True)
            if blocks.size > _MAX_BLOCKS or (counts.size and counts.max() > _MAX_UPPER):
                return None, np.inf  # many or large cycles: leave it to the iterative solver
            x = self._blocks(datap, colp, bp, ur, uc, lab_p, blocks)
        else:
            x = self._tri(datap, colp, bp)
        xa = x[rows]
        J = np.zeros(self.n)
        J[self.a] = xa
        return J, self.residual(xa, succ)

    def _blocks(self, datap, colp, bp, ur, uc, lab_p, blocks):
        starts = np.searchsorted(lab_p, blocks)
        ends = np.searchsorted(lab_p, blocks, side="right")
        ucol = colp[ur, uc]
        ev = datap[ur, uc]
        dlow = datap.copy()
        dlow[ur, uc] = 0.0
        rhs = bp.copy()
        x = None
        for s0, s1 in zip(starts, ends, strict=True):
            x = self._tri(dlow, colp, rhs)  # exact up to this component
            c = colp[s0:s1]
            d = datap[s0:s1]
            inside = (c >= s0) & (c < s1)
            if not np.any(~inside & (d != 0.0)):  # no edge leaves it: never terminates
                raise SolverError("singular policy-evaluation system (improper policy): a "
                                  "set of states never reaches the terminal state")
            up = np.where(inside, 0.0, d)
            r = bp[s0:s1] - (up * x[np.where(inside, 0, c)]).sum(axis=1)
            xs = _block_solve(d, c - s0, inside)(r)
            sel = (ur >= s0) & (ur < s1)
            np.add.at(rhs, ur[sel], -ev[sel] * xs[ucol[sel] - s0])
        return self._tri(dlow, colp, rhs)

    def residual(self, xa: np.ndarray, succ: np.ndarray) -> float:
        """max |g + P x − x| over the active states (sinks hold 0)."""
        if not self.m:
            return 0.0
        ext = np.concatenate([xa, np.zeros(self.nk)])
        ex = self.g - xa
        for k in range(self.nk):
            ex += self.p[k] * ext[succ[k]]
        return float(np.max(np.abs(ex)))


def _block_solve(d: np.ndarray, c: np.ndarray, inside: np.ndarray):
    """Solver of (I + D) x = r on one component (D: entries ``d`` at local columns ``c``)."""
    size = d.shape[0]
    rows = np.broadcast_to(np.arange(size)[:, None], d.shape)[inside]
    cols, vals = c[inside], d[inside]
    if size <= _DENSE_BLOCK:
        M = np.eye(size)
        np.add.at(M, (rows, cols), vals)

        def dense(r: np.ndarray) -> np.ndarray:
            try:
                return np.linalg.solve(M, r)
            except np.linalg.LinAlgError as exc:
                raise SolverError(f"singular policy-evaluation system (improper policy): "
                                  f"{exc}") from exc

        return dense
    M = sp.csc_matrix((np.concatenate([np.ones(size), vals]),
                       (np.concatenate([np.arange(size), rows]),
                        np.concatenate([np.arange(size), cols]))), shape=(size, size))
    try:
        lu = spla.splu(M, permc_spec="COLAMD")
    except RuntimeError as exc:
        raise SolverError(f"singular policy-evaluation system (improper policy): {exc}") from exc
    return lu.solve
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


class _Improver:
    """Fused masked Q-values + :func:`greedy`, computed in the tie-break order.

    The rows of Q are formed directly in ``model.preference`` order (``mix[pref] @ H``),
    so the first tie along axis 0 is the preferred control without reordering Q; the
    unsafe controls are masked with one ``copyto``. Same values and decisions as
    ``greedy(_q_masked(...), preference)``.
    """

    def __init__(self, model: MDPModel, reach: Reachability) -> None:
        pref = model.preference
        self.model = model
        self.pref = pref
        self.mix = np.ascontiguousarray(model.mix[pref])
        self.unsafe = ~reach.safe[pref].reshape(pref.size, -1)
        self.cost = model.cost.ravel()

    def __call__(self, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (greedy policy, min_u Q) as (n_v, n_x) arrays."""
        H = self.model.post_decision(np.where(np.isnan(J), 0.0, J))
        Q = self.mix @ H
        Q += self.cost
        np.copyto(Q, np.inf, where=self.unsafe)
        qmin = Q.min(axis=0)
        ties = Q <= qmin + TIE_RTOL * np.abs(qmin)
        pol = self.pref[np.argmax(ties, axis=0)]
        shape = self.model.shape
        return pol.reshape(shape), qmin.reshape(shape)


class _CImprover:
    """:class:`_Improver` on the compiled greedy kernel (values on the active states)."""

    def __init__(self, model: MDPModel, reach: Reachability) -> None:
        self.shape = model.shape
        self.kern = _fast.Kernels(model)
        self.kern.bind(reach.active, reach.safe)
        self.base = np.full(model.n_states, model.preference[0], dtype=np.int32)
        self.qmin = np.zeros(model.n_states)

    def __call__(self, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (greedy policy, min_u Q); outside the active set: pref[0] and 0."""
        pol = self.base.copy()
        self.kern.improve(J, pol, self.qmin, TIE_RTOL)
        return pol.reshape(self.shape).astype(np.intp), self.qmin.reshape(self.shape).copy()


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
    backend: str = "auto",
) -> IterationResult:
    """Policy iteration from the proper BFS policy, with exact evaluation.

    Each step evaluates the current policy exactly (:func:`evaluate_policy`), records
    the mean of J over the solved states and the number of controls the improvement
    changes, and improves with :func:`greedy`. Stops when the improvement changes
    nothing.

    ``backend="c"`` runs evaluation and improvement in the compiled kernels (the same
    algorithm: strongly connected components solved in topological order, Gauss-Seidel
    on a component too large for a dense solve; the same tie rule); an evaluation they
    cannot bring below the residual tolerance falls back to the NumPy path.
    ``"auto"`` takes them when installed; ``eval_method="lu"`` always runs the NumPy path.

    Warns
    -----
    ConvergenceWarning
        If ``max_iter`` evaluations pass without a stable policy.
    """
    if eval_method not in ("auto", "lu"):
        raise ValueError(f"method must be 'auto' or 'lu', got {eval_method!r}")
    use_c = _fast.backend(backend) == "c" and eval_method == "auto"
    reach = reachability(model, backend=backend) if reach is None else reach
    act = reach.active
    policy = reach.policy.copy()
    trace: list[dict] = []
    converged = False
    if use_c:
        J, policy, trace, converged, res = _pi_compiled(model, reach, max_iter, eval_method)
    else:
        topo = _TopoSolver(model, act) if eval_method == "auto" else None
        improve = _Improver(model, reach)
        tol = eval_tolerance(model)
        J = res = None
        for it in range(1, max_iter + 1):
            J, res = _evaluate(model, policy, act, tol, J, eval_method, topo)
            new, _ = improve(J)
            changed = int(np.count_nonzero((new != policy) & act))
            trace.append({"iteration": it, "mean_J": float(J[act].mean()),
                          "changed": changed})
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


#: Work budget of the compiled Gauss-Seidel, in state updates per state of the model.
_GS_WORK_PER_STATE = 2000
#: The kernel's error statuses (``_kernels.c``) as the NumPy path words them.
_KERNEL_ERRORS = {
    1: "the policy leaves the solvable set: it is improper",
    2: "singular policy-evaluation system (improper policy): a set of states never "
       "reaches the terminal state",
    5: "policy evaluation gave non-finite or non-positive costs: the policy is improper or "
       "the system is singular",
}


def _pi_compiled(model: MDPModel, reach: Reachability, max_iter: int, eval_method: str):
    """The loop of :func:`policy_iteration` in the compiled kernel.

    Same steps and records as the NumPy loop, run in one call; the working arrays stay
    flat (int32 policy, float values with 0 outside the solvable set). An evaluation the
    kernel cannot bring below :data:`EVAL_TOL` (its Gauss-Seidel budget on a very large
    cyclic component) is redone by the NumPy path, and the kernel carries on from there.
    """
    act = reach.active
    act_flat = act.ravel()
    n_act = int(act_flat.sum())
    kern = _fast.Kernels(model)
    kern.bind(act, reach.safe)
    max_work = _GS_WORK_PER_STATE * model.n_states
    tol = eval_tolerance(model)
    policy = np.ascontiguousarray(reach.policy.ravel(), dtype=np.int32)
    x = np.zeros(model.n_states)
    trace: list[dict] = []
    topo = None
    res = np.inf
    while True:
        left = max_iter - len(trace)
        status, rows, res, _ = kern.policy_iteration(policy, x, tol, TIE_RTOL, max_work, left)
        trace += rows
        if status in (0, 4):
            break
        if status in _KERNEL_ERRORS:
            raise SolverError(_KERNEL_ERRORS[status])
        # status 3: this evaluation by the NumPy path, then one improvement here
        if topo is None:
            topo = _TopoSolver(model, act)
        J, res = _evaluate(model, policy.reshape(model.shape).astype(np.intp), act, tol,
                           x.reshape(model.shape), eval_method, topo)
        x = np.ascontiguousarray(np.where(act, J, 0.0).ravel())
        changed = kern.improve(x, policy, np.empty(model.n_states), TIE_RTOL)
        trace.append({"mean_J": float(x[act_flat].sum()) / n_act, "changed": changed})
        if changed == 0 or len(trace) >= max_iter:
            status = 0 if changed == 0 else 4
            break
    trace = [{"iteration": i, **row} for i, row in enumerate(trace, start=1)]
    J = x.reshape(model.shape).copy()
    J[reach.excluded] = np.nan
    return J, policy.reshape(model.shape).astype(np.intp), trace, status == 0, res


def value_iteration(
    model: MDPModel,
    *,
    tol: float = 1e-12,
    max_iter: int = 100_000,
    reach: Reachability | None = None,
    backend: str = "auto",
) -> IterationResult:
    """Value iteration J ← min_u (g + E J) from J = 0, on the solvable states.

    Stops when the estimated distance to the fixed point, δ_n·ρ/(1 − ρ) with δ_n the
    sup-norm change and ρ the observed contraction δ_n/δ_{n−1}, and δ_n itself are
    below ``tol``. The policy is greedy (tie rule) on the final J. The trace records
    the mean of J every iteration and the number of greedy controls that changed.
    ``backend`` picks the Bellman operator: NumPy, or the compiled greedy kernel of
    policy iteration (``"auto"``: compiled when installed).

    Warns
    -----
    ConvergenceWarning
        If ``max_iter`` iterations pass first.
    """
    reach = reachability(model, backend=backend) if reach is None else reach
    act = reach.active
    J = np.where(reach.excluded, np.nan, 0.0)
    prev_delta = np.inf
    prev_pol = None
    trace: list[dict] = []
    converged = False
    if _fast.backend(backend) == "c":
        improve = _CImprover(model, reach)
    else:
        improve = _Improver(model, reach)
    for it in range(1, max_iter + 1):
        pol, qmin = improve(J)
        Jn = np.where(act, qmin, J)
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
    policy, _ = improve(J)
    policy = np.where(act, policy, -1)
    res = _bellman_residual(model, J, reach)
    return IterationResult(J, policy, trace, len(trace), converged, reach, res)
