"""Cost maps: the solver's results, their I/O, and the study-level drivers of the solver."""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterError, SolverError
from . import _fast
from .drivers import DriverModel, driver_model
from .grid import TerminalSet, make_grid
from .iterate import policy_iteration, reachability, value_iteration
from .model import MDPModel, build_model
from .params import WheelchairParams

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = [
    "CostMap",
    "solve",
    "solve_model",
    "solve_all",
    "write_maps",
    "UnconvergedMapsError",
    "refinement_study",
    "map_key",
    "PAPER_DRIVERS",
]

#: The three generic drivers of the paper, in its figure's order.
PAPER_DRIVERS = ("expert", "blind", "naughty")
_FORMAT = "assistme_study.CostMap/1"
#: Columns of ``summary.csv``: :meth:`CostMap.summary` without the run time (``seconds``),
#: so that the same command writes the same bytes.
SUMMARY_FILE_COLUMNS = ("driver", "penalty", "beta", "refine", "mean_J", "J00", "iterations",
                        "excluded_states", "terminal", "method", "n_states")


@dataclass(frozen=True, eq=False)
class CostMap:
    """Minimum expected time to a safe stop J(x, v) and the optimal supervisory control.

    Attributes
    ----------
    J : ndarray, shape (n_v, n_x)
        Cost-to-go (s); 0 on terminal states, NaN on excluded states (those from which
        no policy reaches the terminal set with probability 1).
    policy : ndarray, shape (n_v, n_x)
        Optimal control u (m/s); NaN on excluded states, 0 on terminal states.
    x, v, u : ndarray
        Position (m), speed (m/s) and control (m/s) grids.
    terminal_mask : ndarray of bool, shape (n_v, n_x)
        The terminal set.
    terminal : TerminalSet
        Its definition ("cell" or "physical" with tolerances).
    params : WheelchairParams
    driver : DriverModel
        The driver model actually used (its support refined if asked).
    penalty : bool
    beta : float
    refine : int
    method : {"policy", "value"}
    trace : tuple of dict
        Per iteration: ``iteration``, ``mean_J`` (over solved non-terminal states),
        ``changed`` (controls changed by the improvement; -1 on VI's first step).
    timings : dict
        Seconds spent building the model, in reachability, iterating, and in total.
    excluded_states : int
    iterations : int
    converged : bool
    residual : float
        Bellman / evaluation residual max|J − g − P J| on the solved states (s).
    refine_support : bool
        Whether the driver's support was refined with the grid.
    backend : {"c", "numpy"}
        Which implementation solved it (the same maps; see ``solve(backend=...)``).
    """

    J: np.ndarray = field(repr=False)
    policy: np.ndarray = field(repr=False)
    x: np.ndarray = field(repr=False)
    v: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    terminal_mask: np.ndarray = field(repr=False)
    terminal: TerminalSet
    params: WheelchairParams = field(repr=False)
    driver: DriverModel
    penalty: bool
    beta: float
    refine: int
    method: str
    trace: tuple = field(repr=False)
    timings: dict = field(repr=False)
    excluded_states: int
    iterations: int
    converged: bool
    residual: float
    refine_support: bool = False
    backend: str = "numpy"

    # -- summaries ------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(n_v, n_x)``."""
        return self.J.shape

    @property
    def terminal_state(self) -> tuple[float, float]:
        """The paper's terminal state (x_hi, 0)."""
        return (float(self.x[-1]), 0.0)

    @property
    def solved_mask(self) -> np.ndarray:
        """Non-terminal, non-excluded states."""
        return ~self.terminal_mask & np.isfinite(self.J)

    @property
    def mean_J(self) -> float:
        """Mean of J over the non-terminal, non-excluded states (s)."""
        return float(self.J[self.solved_mask].mean())

    @property
    def J00(self) -> float:
        """J at (x, v) = (x_lo, 0) — (0, 0) at the paper's setting (s)."""
        return float(self.J[int(np.argmin(np.abs(self.v))), 0])

    @property
    def label(self) -> str:
        """File-name stem, e.g. ``expert_penalty_r1``."""
        return map_key(self.driver.name, self.penalty, self.refine)

    def __repr__(self) -> str:
        return (
            f"CostMap(driver={self.driver.name!r}, penalty={self.penalty}, beta={self.beta:g}, "
            f"refine={self.refine}, shape={self.shape}, mean_J={self.mean_J:.6f}, "
            f"J00={self.J00:.6f}, iterations={self.iterations}, "
            f"excluded_states={self.excluded_states})"
        )

    # -- interpolation ------------------------------------------------------------------
    def J_at(self, x, v) -> np.ndarray | float:
        """Bilinear interpolation of J at (x, v), vectorised, clipped to the grid.

        Exact at grid nodes. Cells touching an excluded state give NaN.

        Parameters
        ----------
        x, v : float or array_like
            Position (m) and speed (m/s); broadcast together.

        Returns
        -------
        float or ndarray
        """
        xa, va = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(v, dtype=float))
        out = _bilinear(self.x, self.v, self.J, xa, va)
        return float(out) if out.ndim == 0 else out

    # -- tables and files -----------------------------------------------------------------
    def to_frame(self) -> pd.DataFrame:
        """Tidy table: one row per state with columns x, v, J, u, terminal."""
        import pandas as pd

        X, V = np.meshgrid(self.x, self.v)
        return pd.DataFrame(
            {
                "x": X.ravel(),
                "v": V.ravel(),
                "J": self.J.ravel(),
                "u": self.policy.ravel(),
                "terminal": self.terminal_mask.ravel(),
            }
        )

    def summary(self) -> dict:
        """One row of the summary table."""
        return {
            "driver": self.driver.name,
            "penalty": self.penalty,
            "beta": self.beta,
            "refine": self.refine,
            "terminal": self.terminal.kind,
            "method": self.method,
            "n_states": int(self.J.size),
            "mean_J": self.mean_J,
            "J00": self.J00,
            "iterations": self.iterations,
            "excluded_states": self.excluded_states,
            "seconds": self.timings.get("total", math.nan),
        }

    def metadata(self) -> dict:
        """JSON-serialisable description (everything except the arrays and the run time,
        :attr:`timings`, so that a saved map is the same bytes for the same problem)."""
        return {
            "format": _FORMAT,
            "terminal": asdict(self.terminal),
            "params": asdict(self.params),
            "driver": self.driver.to_dict(),
            "penalty": self.penalty,
            "beta": self.beta,
            "refine": self.refine,
            "method": self.method,
            "trace": list(self.trace),
            "excluded_states": self.excluded_states,
            "iterations": self.iterations,
            "converged": self.converged,
            "residual": self.residual,
            "refine_support": self.refine_support,
            "backend": self.backend,
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the map to ``path`` (npz with a JSON metadata entry), atomically."""
        path = Path(path)
        arrays = {
            "J": self.J,
            "policy": self.policy,
            "x": self.x,
            "v": self.v,
            "u": self.u,
            "terminal_mask": self.terminal_mask,
            "metadata": np.array(json.dumps(self.metadata())),
        }
        _atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays), binary=True)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> CostMap:
        """Read a map written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["metadata"]))
            if meta.get("format") != _FORMAT:
                raise ParameterError(f"{path}: not a CostMap file (format {meta.get('format')!r})")
            arrays = {k: np.array(z[k]) for k in ("J", "policy", "x", "v", "u", "terminal_mask")}
        return cls(
            **arrays,
            terminal=TerminalSet(**meta["terminal"]),
            params=WheelchairParams(**meta["params"]),
            driver=DriverModel.from_dict(meta["driver"]),
            penalty=bool(meta["penalty"]),
            beta=float(meta["beta"]),
            refine=int(meta["refine"]),
            method=meta["method"],
            trace=tuple(meta["trace"]),
            timings=dict(meta.get("timings", {})),  # not saved since format 1.1
            excluded_states=int(meta["excluded_states"]),
            iterations=int(meta["iterations"]),
            converged=bool(meta["converged"]),
            residual=float(meta["residual"]),
            refine_support=bool(meta["refine_support"]),
            backend=str(meta.get("backend", "numpy")),
        )

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_frame` as CSV, atomically.

        Floats are written as the shortest text that reads back to the same double (Python's
        ``repr``, as pandas writes them), so the file is exact and no longer than it needs to
        be; NaN (excluded states) is an empty cell. The same bytes as
        ``to_frame().to_csv(index=False)``, a few times faster.
        """
        path = Path(path)
        text = self._csv_text()
        _atomic_write(path, lambda fh: fh.write(text))
        return path

    # -- notebook display -----------------------------------------------------------------
    def _repr_html_(self) -> str:
        """A small table of what the map is and how it was solved (Jupyter)."""
        import html

        rows = [("driver", self.driver.name),
                ("penalty", f"yes (beta = {self.beta:g})" if self.penalty else "no"),
                ("grid (v x x)", f"{self.shape[0]} x {self.shape[1]}, refine {self.refine}"),
                ("controls (m/s)", ", ".join(f"{u:+.2f}" for u in self.u)),
                ("mean J (s)", f"{self.mean_J:.4f}"), ("J(0, 0) (s)", f"{self.J00:.4f}"),
                ("method", f"{self.method}, {self.iterations} iterations, "
                           f"{'converged' if self.converged else 'NOT converged'}"),
                ("residual (s)", f"{self.residual:.3g}"),
                ("excluded states", str(self.excluded_states)),
                ("backend", self.backend)]
        body = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th>"
                       f"<td>{html.escape(v)}</td></tr>" for k, v in rows)
        return f"<table><caption>CostMap {html.escape(self.label)}</caption>{body}</table>"

    def _csv_text(self) -> str:
        def cells(a: np.ndarray) -> list[str]:
            return ["" if c == "nan" else c for c in map(repr, np.asarray(a, float).tolist())]

        xs, vs = cells(self.x), cells(self.v)
        J, u = cells(self.J.ravel()), cells(self.policy.ravel())
        term = ["True" if t else "False" for t in self.terminal_mask.ravel().tolist()]
        n_x = len(xs)
        lines = ["x,v,J,u,terminal"]
        lines.extend(f"{xs[k % n_x]},{vs[k // n_x]},{J[k]},{u[k]},{term[k]}"
                     for k in range(len(J)))
        lines.append("")
        return "\n".join(lines)


def map_key(driver: str, penalty: bool, refine: int = 1) -> str:
    """File-name stem of a map: ``{driver}_{penalty|nopenalty}_r{refine}``."""
    return f"{driver}_{'penalty' if penalty else 'nopenalty'}_r{refine}"


def _atomic_write(path: Path, write: Callable, *, binary: bool = False) -> None:
    from .._io import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb" if binary else "w",
                                        **({} if binary else {"newline": ""})) as fh:
        write(fh)


#: Peak memory of one solve, bytes per state, as measured (``resource`` max RSS of
#: ``solve("blind", penalty=True, refine=r)`` for r = 4, 8, 12): about 110 + n_u bytes with
#: the compiled kernels, about 45·n_c (n_c ≈ n_u + 2 post-decision speeds) with NumPy's
#: (n_c, N) successor tables. The estimate below rounds both up.
def memory_estimate(grid, backend: str) -> int:
    """Estimated peak memory (bytes) of solving one map on ``grid`` with ``backend``."""
    n, n_u = grid.n_states, grid.n_u
    per_state = 128 + 2 * n_u if backend == "c" else 48 * (n_u + 2)
    return int(n * per_state)


def _memory_limit() -> int | None:
    """Memory available to this process (bytes): :func:`assistme_study._limits.memory_available`."""
    from .._limits import memory_available

    return memory_available()


def _check_memory(grid, backend: str) -> None:
    """Refuse, before allocating, a problem whose estimate exceeds the available memory."""
    need = memory_estimate(grid, backend)
    limit = _memory_limit()
    if limit is not None and need > limit:
        raise ParameterError(
            f"refine={grid.refine}: {grid.n_states:,} states x {grid.n_u} controls need an "
            f"estimated {_gib(need)} of memory ({backend} backend), more than the "
            f"{_gib(limit)} available; use a smaller refine")


def _gib(n: int) -> str:
    return f"{n / 2**30:.3g} GiB" if n >= 2**30 else f"{n / 2**20:.3g} MiB"


def _check_solve(*, penalty=True, beta=10.0, max_iter=None, refine_support=False) -> None:
    """Types and ranges of the solver's scalar options (before any work)."""
    import numbers

    from .model import MAX_BETA, MIN_BETA, beta_error

    for name, value in (("penalty", penalty), ("refine_support", refine_support)):
        if not isinstance(value, bool | np.bool_):
            raise ParameterError(f"{name} must be True or False, got {value!r}")
    if (isinstance(beta, bool | np.bool_) or not isinstance(beta, numbers.Real)
            or not (math.isfinite(beta) and MIN_BETA <= beta <= MAX_BETA)):
        raise beta_error(beta)
    if max_iter is not None and (isinstance(max_iter, bool | np.bool_)
                                 or not isinstance(max_iter, numbers.Integral)
                                 or max_iter < 1):
        raise ParameterError(f"max_iter must be a positive integer or None, got {max_iter!r}")


def _bilinear(xg, vg, Z, x, v) -> np.ndarray:
    x = np.clip(x, xg[0], xg[-1])
    v = np.clip(v, vg[0], vg[-1])
    dx = (xg[-1] - xg[0]) / (xg.size - 1)
    dv = (vg[-1] - vg[0]) / (vg.size - 1)
    fx = _snap((x - xg[0]) / dx)
    fv = _snap((v - vg[0]) / dv)
    i0 = np.clip(np.floor(fx).astype(np.intp), 0, xg.size - 2)
    j0 = np.clip(np.floor(fv).astype(np.intp), 0, vg.size - 2)
    tx = np.clip(fx - i0, 0.0, 1.0)
    tv = np.clip(fv - j0, 0.0, 1.0)
    # exact on nodes: weights of exactly 0 or 1 must not pull in NaN neighbours
    z00, z01 = Z[j0, i0], Z[j0, i0 + 1]
    z10, z11 = Z[j0 + 1, i0], Z[j0 + 1, i0 + 1]
    a = np.where(tx == 0, z00, np.where(tx == 1, z01, (1 - tx) * z00 + tx * z01))
    b = np.where(tx == 0, z10, np.where(tx == 1, z11, (1 - tx) * z10 + tx * z11))
    return np.where(tv == 0, a, np.where(tv == 1, b, (1 - tv) * a + tv * b))


def _snap(f: np.ndarray) -> np.ndarray:
    """Round fractional grid coordinates within 1e-9 of a node onto the node."""
    r = np.rint(f)
    return np.where(np.abs(f - r) < 1e-9, r, f)


def _as_terminal(terminal) -> TerminalSet:
    if isinstance(terminal, TerminalSet):
        return terminal
    if isinstance(terminal, str):
        return TerminalSet(terminal)
    raise ParameterError(f"terminal must be 'cell', 'physical' or a TerminalSet, got {terminal!r}")


def solve_model(model: MDPModel, *, method: str = "policy", max_iter: int | None = None,
                build_seconds: float = 0.0, refine_support: bool = False,
                reach=None, backend: str = "auto") -> CostMap:
    """Solve a prebuilt :class:`MDPModel` and wrap the result as a :class:`CostMap`.

    ``reach`` may pass the :func:`~assistme_study.solver.reachability` of a model with the same
    grid, driver and terminal set: it depends on the transitions only, not on the stage cost,
    so the maps with and without penalty share it. ``backend``: see :func:`solve`.
    """
    if method not in ("policy", "value"):
        raise ParameterError(f"method must be 'policy' or 'value', got {method!r}")
    _check_solve(max_iter=max_iter)
    backend = _fast.backend(backend)
    if max_iter is None:
        max_iter = 100 if method == "policy" else 100_000
    t0 = time.perf_counter()
    if reach is None:
        reach = reachability(model, backend=backend)
    t1 = time.perf_counter()
    if method == "policy":
        res = policy_iteration(model, reach=reach, max_iter=max_iter, backend=backend)
    else:
        res = value_iteration(model, reach=reach, max_iter=max_iter, backend=backend)
    t2 = time.perf_counter()
    grid = model.grid
    J = np.where(reach.excluded, np.nan, res.J)
    pol_idx = np.where(model.terminal_mask, model.preference[0], res.policy)
    policy = np.where(reach.excluded, np.nan, grid.u[np.clip(pol_idx, 0, None)])
    for arr in (J, policy):
        arr.setflags(write=False)
    timings = {
        "build": build_seconds,
        "reachability": t1 - t0,
        "iterate": t2 - t1,
        "total": build_seconds + (t2 - t0),
    }
    return CostMap(
        J=J, policy=policy, x=np.array(grid.x), v=np.array(grid.v), u=np.array(grid.u),
        terminal_mask=np.array(model.terminal_mask), terminal=model.terminal,
        params=grid.params, driver=model.driver, penalty=model.penalty, beta=model.beta,
        refine=grid.refine, method=method, trace=tuple(res.trace), timings=timings,
        excluded_states=int(reach.excluded.sum()), iterations=res.iterations,
        converged=res.converged, residual=res.residual, refine_support=refine_support,
        backend=backend,
    )


def _model(grid, driver, penalty: bool, beta: float, terminal: TerminalSet,
           refine_support: bool) -> MDPModel:
    """The MDP of one driver on ``grid`` (its support refined with the grid if asked)."""
    drv = driver_model(driver)
    if refine_support:
        drv = drv.refined(grid)
    return build_model(grid, drv, penalty=penalty, beta=beta, terminal=terminal)


def solve(
    driver: str | DriverModel | tuple = "expert",
    *,
    penalty: bool = True,
    beta: float = 10.0,
    refine: int = 1,
    method: str = "policy",
    params: WheelchairParams | None = None,
    terminal: str | TerminalSet = "cell",
    refine_support: bool = False,
    max_iter: int | None = None,
    backend: str = "auto",
) -> CostMap:
    """Solve the stochastic shortest-path problem for one driver.

    Parameters
    ----------
    driver : str or DriverModel or (values, probabilities), default "expert"
        ``"expert"``, ``"blind"``, ``"naughty"`` or a user-supplied distribution of v_d.
    penalty : bool, default True
        Penalised stage cost β·Δt in the unsafe areas (spec §5).
    beta : float, default 10
    refine : int, default 1
        Grid refinement factor r (Δu, Δv, Δx divided by r).
    method : {"policy", "value"}, default "policy"
    params : WheelchairParams, optional
    terminal : {"cell", "physical"} or TerminalSet, default "cell"
        The paper's single cell (x_hi, 0), or a set of fixed physical size.
    refine_support : bool, default False
        Refine the driver's support with the grid (see :meth:`DriverModel.refined`).
    max_iter : int, optional
        Iteration limit (default 100 for PI, 100 000 for VI); reaching it warns
        :class:`~assistme_study.errors.ConvergenceWarning`.
    backend : {"auto", "c", "numpy"}, default "auto"
        ``"c"``: the compiled kernels (built at install when a C compiler is present;
        :func:`assistme_study.solver.backend_status` says whether they are);
        ``"numpy"``: the pure NumPy / SciPy implementation, the reference the kernels
        are tested against (same maps to rounding, same policies and iteration counts);
        ``"auto"``: compiled when available. ``ASSISTME_SOLVER_BACKEND=numpy`` in the
        environment makes ``"auto"`` pick NumPy.

    Returns
    -------
    CostMap

    Raises
    ------
    ParameterError
        Invalid driver, grid or option.
    SolverError
        No proper policy exists, or a policy evaluation is singular.

    Notes
    -----
    Bellman's equation of the stochastic shortest path (Bertsekas 2005, §7.2):

    .. math::

        J(x, v) = \\min_u \\Big[ g(x, v) + \\sum_w p(w)\\, J\\big(x', v'(v, u + w)\\big) \\Big],
        \\quad J(\\text{terminal}) = 0.

    Ties: Q-values within a relative 1e-12 of the minimum are equal; the smallest |u|,
    then the lowest u, wins.

    Examples
    --------
    >>> m = solve("expert", penalty=False)
    >>> round(m.mean_J, 3), round(m.J00, 3), m.excluded_states
    (6.291, 9.25, 0)
    """
    _check_solve(penalty=penalty, beta=beta, max_iter=max_iter, refine_support=refine_support)
    if method not in ("policy", "value"):
        raise ParameterError(f"method must be 'policy' or 'value', got {method!r}")
    t0 = time.perf_counter()
    grid = make_grid(params, refine)
    _check_memory(grid, _fast.backend(backend))
    model = _model(grid, driver, penalty, beta, _as_terminal(terminal), refine_support)
    build = time.perf_counter() - t0
    return solve_model(model, method=method, max_iter=max_iter, build_seconds=build,
                       refine_support=refine_support, backend=backend)


def solve_all(
    *,
    drivers: Iterable = PAPER_DRIVERS,
    penalties: Iterable[bool] = (False, True),
    beta: float = 10.0,
    refine: int = 1,
    method: str = "policy",
    params: WheelchairParams | None = None,
    terminal: str | TerminalSet = "cell",
    refine_support: bool = False,
    max_iter: int | None = None,
    backend: str = "auto",
) -> dict[tuple[str, bool], CostMap]:
    """Solve every (driver, penalty) pair — by default the paper's six maps.

    The same maps as :func:`solve` one by one; the grid is built once and each driver's
    reachability analysis (independent of the stage cost) is shared by its penalty settings
    (its time is counted in the first map's ``timings["build"]``).

    Returns
    -------
    dict
        ``{(driver_name, penalty): CostMap}`` in driver-major order.
    """
    out: dict[tuple[str, bool], CostMap] = {}
    penalties = tuple(penalties)
    for pen in penalties:
        _check_solve(penalty=pen)
    _check_solve(beta=beta, max_iter=max_iter, refine_support=refine_support)
    backend = _fast.backend(backend)
    t0 = time.perf_counter()
    grid = make_grid(params, refine)
    _check_memory(grid, backend)
    term = _as_terminal(terminal)
    grid_seconds = time.perf_counter() - t0
    for d in drivers:
        reach = None
        for pen in penalties:
            t0 = time.perf_counter()
            model = _model(grid, d, pen, beta, term, refine_support)
            if reach is None:
                reach = reachability(model, backend=backend)
            build = time.perf_counter() - t0 + grid_seconds
            m = solve_model(model, method=method, max_iter=max_iter, build_seconds=build,
                            refine_support=refine_support, reach=reach, backend=backend)
            out[(m.driver.name, bool(pen))] = m
    return out


def write_maps(
    out_dir: str | os.PathLike,
    drivers: Iterable = PAPER_DRIVERS,
    penalties: Iterable[bool] = (False, True),
    beta: float = 10.0,
    refine: int = 1,
    method: str = "policy",
    progress: Callable[[str], None] | None = None,
    csv: bool = True,
    **kwargs,
) -> pd.DataFrame:
    """Solve and write one ``.npz`` (and one ``.csv``) per map plus ``summary.csv``.

    All or nothing: every map is solved, then every file is staged in a temporary folder
    beside ``out_dir`` and moved in only when all are written
    (:func:`assistme_study._io.output_dir`); bad parameters, an ill-posed map, a full disk or
    an interrupt leave ``out_dir`` as it was. Files of an earlier run that this run does not
    write (another refine, say) are removed; files this program did not write are kept.

    Parameters
    ----------
    out_dir : path
        Created if missing. Files: ``{driver}_{penalty|nopenalty}_r{refine}.npz/.csv``.
    drivers, penalties, beta, refine, method
        As :func:`solve`.
    progress : callable(str), optional
        Called with a one-line message before and after each map.
    csv : bool, default True
        Also write each map as CSV (:meth:`CostMap.to_csv`); the ``.npz`` holds the same
        values exactly.
    **kwargs
        Passed to :func:`solve` (``terminal``, ``refine_support``, ``params``, ...).

    Returns
    -------
    pandas.DataFrame
        The summary: driver, penalty, beta, refine, mean_J, J00, iterations,
        excluded_states, seconds (and terminal, method, n_states). ``summary.csv`` holds the
        same table without ``seconds``: the files are the same bytes for the same command.
    """
    import pandas as pd

    from .._io import output_dir

    if not isinstance(csv, bool | np.bool_):
        raise ParameterError(f"csv must be True or False, got {csv!r}")
    drivers, penalties = list(drivers), list(penalties)
    for pen in penalties:
        _check_solve(penalty=pen)
    rows = []
    maps = []
    jobs = [(d, bool(p)) for d in drivers for p in penalties]
    # solve everything first: a bad parameter or an ill-posed map writes nothing
    for n, (d, pen) in enumerate(jobs, start=1):
        name = d if isinstance(d, str) else driver_model(d).name
        if progress is not None:
            progress(f"[{n}/{len(jobs)}] solving {map_key(name, pen, refine)} ...")
        m = solve(d, penalty=pen, beta=beta, refine=refine, method=method, **kwargs)
        maps.append(m)
        rows.append(m.summary())
        if progress is not None:
            progress(
                f"[{n}/{len(jobs)}] {m.label}: mean J {m.mean_J:.3f} s, "
                f"{m.iterations} iterations, {m.excluded_states} excluded, "
                f"{m.timings['total']:.2f} s"
            )
    cols = ["driver", "penalty", "beta", "refine", "mean_J", "J00", "iterations",
            "excluded_states", "seconds", "terminal", "method", "n_states"]
    summary = pd.DataFrame(rows, columns=cols)
    labels = [m.label for m in maps]
    if len(set(labels)) != len(labels):
        dup = sorted({x for x in labels if labels.count(x) > 1})
        raise ParameterError(f"drivers: two maps would be written as {', '.join(dup)}")
    unconverged = [m for m in maps if not m.converged]
    if unconverged:     # an iterate stopped at max_iter is no cost map: never written as one
        raise UnconvergedMapsError(unconverged)
    with output_dir(out_dir, kind="solve") as stage:
        for m in maps:
            m.save(stage / f"{m.label}.npz")
            if csv:
                m.to_csv(stage / f"{m.label}.csv")
        text = summary.loc[:, list(SUMMARY_FILE_COLUMNS)].to_csv(index=False,
                                                                 lineterminator="\n")
        (stage / "summary.csv").write_text(text, encoding="utf-8")
    return summary


class UnconvergedMapsError(SolverError):
    """:func:`write_maps` refuses maps whose iteration stopped at ``max_iter`` before
    converging: their J is an iterate, not the cost map, and a file of it would read as one
    (value iteration from J = 0 approaches J from below: at beta = 1e6 the naughty child's
    J(0, 0) is 5.0e4 s after 100 000 iterations, 4.5e6 s by policy iteration).
    ``maps`` are the unconverged :class:`CostMap` objects; :meth:`message` words the refusal
    for a notebook (``method='value'``) or the command line (``--method value``)."""

    def __init__(self, maps: list[CostMap], *, cli: bool = False):
        self.maps = list(maps)
        self.cli = cli
        super().__init__(self.message(cli=cli))

    def message(self, *, cli: bool = False) -> str:
        m = self.maps[0]
        labels = ", ".join(x.label for x in self.maps)
        opt = (lambda v: f"--method {v}") if cli else (lambda v: f"method={v!r}")
        if m.method == "value":
            kind, still = "value iteration", f"J still changes by {m.residual:.3g} s per step"
        else:
            changed = m.trace[-1]["changed"] if m.trace else "some"
            kind, still = "policy iteration", f"{changed} controls changed in the last step"
        why = (f"{opt(m.method)}: {kind} stopped at max_iter={m.iterations} before converging "
               f"on {labels} (beta={m.beta:g}; {still}): an unconverged J is not a cost map, "
               f"so nothing was written; ")
        if m.method == "value":
            return why + (f"use policy iteration ({opt('policy')}, the default), which "
                          f"evaluates each policy exactly and stops when the policy is stable")
        return why + "raise max_iter"


def refinement_study(
    driver: str | DriverModel = "blind",
    *,
    refines: Iterable[int] = (1, 2, 4),
    penalty: bool = False,
    terminals: Iterable = ("cell", "physical"),
    refine_support: bool = True,
    **kwargs,
) -> pd.DataFrame:
    """Mean J versus the refinement factor for each terminal-set definition.

    With the single-cell terminal the target shrinks as the grid is refined, so J grows
    with r (the problem changes); with the physical terminal set the refined grids
    resolve the same problem and J settles.

    Returns
    -------
    pandas.DataFrame
        Columns driver, penalty, terminal, refine, n_states, n_terminal, n_controls,
        n_demands, mean_J, J00, iterations, excluded_states, seconds.
    """
    import pandas as pd

    rows = []
    for term in terminals:
        for r in refines:
            m = solve(driver, penalty=penalty, refine=r, terminal=term,
                      refine_support=refine_support, **kwargs)
            rows.append({
                "driver": m.driver.name,
                "penalty": penalty,
                "terminal": m.terminal.kind,
                "refine": r,
                "n_states": int(m.J.size),
                "n_terminal": int(m.terminal_mask.sum()),
                "n_controls": int(m.u.size),
                "n_demands": int(m.driver.values.size),
                "mean_J": m.mean_J,
                "J00": m.J00,
                "iterations": m.iterations,
                "excluded_states": m.excluded_states,
                "seconds": m.timings["total"],
            })
    return pd.DataFrame(rows)


def _maps_list(maps) -> list[CostMap]:
    if isinstance(maps, CostMap):
        return [maps]
    if isinstance(maps, Mapping):
        return list(maps.values())
    return list(maps)
