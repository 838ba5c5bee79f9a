"""ctypes bindings of the compiled solver kernels (``_kernels.c``), with availability checks.

The kernels are an optional accelerator: ``pip install`` compiles them when a C compiler
is present (setuptools ``optional=True`` extension); without them the solver runs its
NumPy implementation, which gives the same maps. ``ASSISTME_SOLVER_BACKEND=numpy`` in the
environment forces the NumPy path.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.util
import os
from functools import lru_cache
from pathlib import Path

import numpy as np

__all__ = ["available", "backend", "status", "describe", "Kernels"]

_I32 = np.int32
_PTR = ctypes.c_void_p
_I32C = ctypes.c_int32
_I64C = ctypes.c_int64
_DBL = ctypes.c_double

#: Largest strongly connected component solved densely; larger ones by Gauss-Seidel.
DENSE_MAX = 128


@lru_cache(maxsize=1)
def _load() -> tuple[ctypes.CDLL | None, str]:
    """Load the shared object; return (library or None, a one-line status)."""
    spec = importlib.util.find_spec("assistme_study.solver._kernels")
    if spec is None or not spec.origin:
        return None, "not built (no C compiler at install time?): NumPy backend"
    try:
        lib = ctypes.CDLL(spec.origin)
    except OSError as exc:  # pragma: no cover - a broken build
        return None, f"cannot load {spec.origin}: {exc}"
    try:
        lib.amk_source_sha256.restype = ctypes.c_char_p
        built = lib.amk_source_sha256().decode()
    except AttributeError:
        built = "unknown"
    source = Path(__file__).with_name("_kernels.c")
    if source.exists():  # a source checkout: the build must match the source
        digest = hashlib.sha256(source.read_bytes()).hexdigest()
        if built != digest:
            return None, (f"{spec.origin} is stale (built from another _kernels.c; "
                          "reinstall, e.g. `make install`): NumPy backend")
    lib.amk_reach.restype = ctypes.c_int
    lib.amk_reach.argtypes = [_I32C] * 5 + [_PTR] * 6 + [_DBL] + [_PTR] * 4
    lib.amk_evaluate.restype = ctypes.c_int
    lib.amk_evaluate.argtypes = ([_I32C] * 4 + [_PTR] * 9
                                 + [_I32C, _DBL, _I64C, _PTR, _PTR])
    lib.amk_improve.restype = ctypes.c_int64
    lib.amk_improve.argtypes = ([_I32C] * 5 + [_PTR] * 7 + [_I32C] + [_PTR] * 2
                                + [_DBL, _PTR, _PTR])
    lib.amk_policy_iteration.restype = ctypes.c_int
    lib.amk_policy_iteration.argtypes = ([_I32C] * 5 + [_PTR] * 8 + [_I32C, _PTR, _I32C, _DBL,
                                          _DBL, _I64C, _I32C] + [_PTR] * 7)
    return lib, f"compiled kernels ({spec.origin})"


def _lib() -> ctypes.CDLL | None:
    return _load()[0]


def status() -> str:
    """One line: which solver backend ``"auto"`` runs, and why."""
    if os.environ.get("ASSISTME_SOLVER_BACKEND", "auto").lower() == "numpy":
        return "NumPy backend (ASSISTME_SOLVER_BACKEND=numpy)"
    return _load()[1]


def available() -> bool:
    """Whether the compiled kernels are installed (and not disabled by the environment)."""
    return os.environ.get("ASSISTME_SOLVER_BACKEND", "auto").lower() != "numpy" and (
        _lib() is not None)


def backend(requested: str = "auto") -> str:
    """Resolve ``"auto"`` / ``"c"`` / ``"numpy"`` to the backend that will run.

    Raises
    ------
    ParameterError
        Unknown name, or ``"c"`` when the kernels are not installed.
    """
    from ..errors import ParameterError

    if requested not in ("auto", "c", "numpy"):
        raise ParameterError(f"backend must be 'auto', 'c' or 'numpy', got {requested!r}")
    if requested == "numpy":
        return "numpy"
    if requested == "c":
        if _lib() is None:
            raise ParameterError("backend='c' needs the compiled kernels, which are not "
                                 "installed (reinstall with a C compiler present)")
        return "c"
    return "c" if available() else "numpy"


def describe(requested: str = "auto") -> str:
    """Short description of the backend that ``requested`` runs (for messages)."""
    if backend(requested) == "c":
        return "compiled kernels"
    if requested == "numpy":
        return "NumPy reference (requested)"
    return status()


def _p(a: np.ndarray) -> int:
    return a.ctypes.data


def _arg(a: np.ndarray, dtype, n: int, name: str, write: bool = True) -> np.ndarray:
    """``a`` itself if C may read (and, with ``write``, write) it as a C-contiguous
    ``dtype`` array of ``n`` entries; ValueError otherwise (C would not check)."""
    if not (isinstance(a, np.ndarray) and a.dtype == dtype and a.size == n
            and a.flags.c_contiguous and (a.flags.writeable or not write)):
        raise ValueError(f"{name} must be a{' writeable' if write else ''} C-contiguous "
                         f"{np.dtype(dtype).name} array of {n} entries")
    return a


class Kernels:
    """The kernels bound to one model: its arrays converted once, in the layouts C reads."""

    def __init__(self, model) -> None:
        lib = _lib()
        if lib is None:  # pragma: no cover - guarded by backend()
            raise RuntimeError("compiled kernels are not available")
        self.lib = lib
        ks = np.flatnonzero(model.driver.probabilities > 0)
        self.N = int(model.n_states)
        self.n_x = int(model.grid.n_x)
        self.n_u = int(model.grid.n_u)
        self.nk = int(ks.size)
        self.n_c = int(model.c_values.size)
        self.X = np.ascontiguousarray(model.X.ravel(), dtype=_I32)
        self.vnext = np.ascontiguousarray(model.V_next, dtype=_I32)
        self.cidx = np.ascontiguousarray(model.c_index[:, ks], dtype=_I32)
        self.prob = np.ascontiguousarray(model.driver.probabilities[ks], dtype=float)
        self.pref = np.ascontiguousarray(model.preference, dtype=_I32)
        self.cost = np.ascontiguousarray(model.cost.ravel(), dtype=float)
        self.term = np.ascontiguousarray(model.terminal_mask.ravel(), dtype=np.uint8)

    def _policy(self, policy: np.ndarray) -> np.ndarray:
        """Check a policy before C indexes with it: int32, N entries, controls in range
        on the active states (elsewhere it is not read)."""
        _arg(policy, _I32, self.N, "policy")
        on = policy[self.active.view(bool)]
        if on.size and (on.min() < 0 or on.max() >= self.n_u):
            raise ValueError(f"policy: control indices must be in [0, {self.n_u}) on the "
                             "solvable states")
        return policy

    def reach(self, rtol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return (in_s bool [N], safe bool [n_u, N] (a view of a state-major array),
        policy intp [N], layer int32 [N])."""
        N, n_u = self.N, self.n_u
        in_s = np.empty(N, dtype=np.uint8)
        safe = np.empty((N, n_u), dtype=np.uint8)
        pol = np.empty(N, dtype=_I32)
        layer = np.empty(N, dtype=_I32)
        rc = self.lib.amk_reach(N, self.n_x, self.n_c, n_u, self.nk, _p(self.X),
                                _p(self.vnext), _p(self.cidx), _p(self.prob), _p(self.pref),
                                _p(self.term), float(rtol), _p(in_s), _p(safe), _p(pol),
                                _p(layer))
        if rc:
            raise MemoryError("reachability kernel: out of memory")
        return in_s.view(bool), safe.view(bool).T, pol.astype(np.intp), layer

    def bind(self, active: np.ndarray, safe: np.ndarray) -> None:
        """Fix the solvable set and the safe controls for :meth:`evaluate` / :meth:`improve`."""
        self.active = np.ascontiguousarray(active.ravel(), dtype=np.uint8)
        sm = np.moveaxis(safe.reshape(self.n_u, -1), 0, -1)  # state-major (N, n_u)
        self.safe = np.ascontiguousarray(sm).view(np.uint8)
        self.all_safe = int(bool(self.safe.all()))

    def evaluate(self, policy: np.ndarray, x: np.ndarray, tol: float,
                 max_work: int) -> tuple[int, float, float, np.ndarray]:
        """Evaluate ``policy`` (int32 [N]) into ``x`` (float [N], in place; read as the
        warm start of large components, 0 outside the active set on return).

        Returns (status, residual, sum of x over the active states, stats [4]); status 0
        ok, 1 improper (leaves the solvable set), 2 singular (a closed class), 3 the
        Gauss-Seidel budget ran out. stats[3] = 1 flags a value that is not finite and
        positive.
        """
        policy = self._policy(policy)
        _arg(x, np.float64, self.N, "x")
        out = np.full(2, np.nan)
        stats = np.zeros(4, dtype=np.int64)
        rc = self.lib.amk_evaluate(self.N, self.n_x, self.n_c, self.nk, _p(self.X),
                                   _p(self.vnext), _p(self.cidx), _p(self.prob),
                                   _p(self.cost), _p(self.active), _p(self.term), _p(policy),
                                   _p(x), DENSE_MAX, float(tol), int(max_work), _p(out),
                                   _p(stats))
        if rc < 0:
            raise MemoryError("policy-evaluation kernel: out of memory")
        return rc, float(out[0]), float(out[1]), stats

    def policy_iteration(self, policy: np.ndarray, x: np.ndarray, tol: float, rtol: float,
                         max_work: int, max_iter: int) -> tuple[int, list[dict], float, int]:
        """Run policy iteration from ``policy`` (int32 [N], in place) with values ``x``
        (float [N], in place). Returns (status, trace rows, residual, sum of x): status
        0 stable, 4 max_iter reached, 3 an evaluation for the caller to redo, 1 / 2 / 5
        improper (see ``_kernels.c``)."""
        policy = self._policy(policy)
        _arg(x, np.float64, self.N, "x")
        means = np.empty(max(max_iter, 1))
        changed = np.empty(max(max_iter, 1), dtype=np.int64)
        iters = _I32C(0)
        out = np.zeros(2)
        stats = np.zeros(4, dtype=np.int64)
        rc = self.lib.amk_policy_iteration(
            self.N, self.n_x, self.n_c, self.n_u, self.nk, _p(self.X), _p(self.vnext),
            _p(self.cidx), _p(self.prob), _p(self.cost), _p(self.active), _p(self.term),
            _p(self.safe), self.all_safe, _p(self.pref), DENSE_MAX, float(tol), float(rtol),
            int(max_work), int(max_iter), _p(policy), _p(x), _p(means), _p(changed),
            ctypes.byref(iters), _p(out), _p(stats))
        if rc < 0:
            raise MemoryError("policy-iteration kernel: out of memory")
        n = iters.value
        trace = [{"mean_J": float(means[i]), "changed": int(changed[i])} for i in range(n)]
        return rc, trace, float(out[0]), float(out[1])

    def improve(self, J: np.ndarray, policy: np.ndarray, qmin: np.ndarray,
                rtol: float) -> int:
        """Greedy step on ``J`` (float [N], NaN read as 0): writes the new controls into
        ``policy`` (int32 [N]) and min_u Q into ``qmin`` on the active states, in place.
        Returns the number of active states whose control changed."""
        J = np.ascontiguousarray(J, dtype=np.float64).ravel()
        _arg(J, np.float64, self.N, "J", write=False)
        _arg(policy, _I32, self.N, "policy")
        _arg(qmin, np.float64, self.N, "qmin")
        changed = self.lib.amk_improve(self.N, self.n_x, self.n_c, self.n_u, self.nk,
                                       _p(self.X), _p(self.vnext), _p(self.cidx),
                                       _p(self.prob), _p(self.cost), _p(self.active),
                                       _p(self.safe), self.all_safe, _p(self.pref), _p(J),
                                       float(rtol), _p(policy), _p(qmin))
        if changed < 0:  # pragma: no cover
            raise MemoryError("improvement kernel: out of memory")
        return int(changed)
