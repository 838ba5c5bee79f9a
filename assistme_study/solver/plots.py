"""Figures and tables of the cost maps (matplotlib is imported inside the functions).

The ``plot_*`` functions draw one map (or one set of maps) on a matplotlib Axes and return it,
so they show inline in Jupyter and compose into larger figures; units and labels come from the
map itself. ``write_*`` functions draw the report's multi-panel figures into PNG + SVG files.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._plotstyle import axes as _axes
from .._plotstyle import driver_colour, new_figure, palette, save_figure, theme

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = [
    "plot_cost_map",
    "plot_policy",
    "plot_convergence",
    "plot_cost_maps",
    "plot_cost_heatmaps",
    "plot_policies",
    "write_convergence",
    "driver_ordering_table",
    "PAPER_ORDERING",
]

#: The ordering of mean J the paper states (fastest first).
PAPER_ORDERING = ("naughty", "expert", "blind")


def _maps(maps):
    from .costmap import _maps_list

    try:
        out = _maps_list(maps)
    except (TypeError, AttributeError):
        out = None
    if not out or not all(hasattr(m, "J") and hasattr(m, "trace") for m in out):
        from ..errors import ParameterError

        raise ParameterError(f"maps must be a CostMap or a collection of CostMaps (from "
                             f"am.solve / am.solve_all), got {type(maps).__name__}")
    return out


def _title(m) -> str:
    pen = f"with penalty (beta = {m.beta:g})" if m.penalty else "without penalty"
    ref = f", refine {m.refine}" if m.refine != 1 else ""
    return f"{m.driver.name}, {pen}{ref}"


def _costmap(costmap, func: str):
    """The argument itself when it is a CostMap, else one ParameterError naming it."""
    from .costmap import CostMap

    if not isinstance(costmap, CostMap):
        from ..errors import ParameterError

        raise ParameterError(f"{func}: costmap must be a CostMap (from am.solve), got "
                             f"{type(costmap).__name__}")
    return costmap


def plot_cost_map(costmap, kind: str = "heatmap", ax=None, *, colorbar: bool = True):
    """Draw J(x, v) of one :class:`CostMap` and return the Axes.

    Parameters
    ----------
    costmap : CostMap
    kind : {"heatmap", "surface"}
        A colour map over (x, v), or an opaque 3-D surface coloured by J (``ax`` must then
        be a 3-D Axes, or None).
    ax : matplotlib Axes, optional
        Drawn into; a new figure when None.
    colorbar : bool
        Add a colour bar labelled with J's unit.

    Returns
    -------
    matplotlib.axes.Axes
    """
    costmap = _costmap(costmap, "plot_cost_map")
    from ..errors import ParameterError

    if kind not in ("heatmap", "surface"):
        raise ParameterError(f"kind must be 'heatmap' or 'surface', got {kind!r}")
    m = costmap
    with theme():
        ax = _axes(ax, figsize=(6.0, 4.2), projection="3d" if kind == "surface" else None)
        J = np.ma.masked_invalid(m.J)
        if kind == "heatmap":
            im = ax.pcolormesh(m.x, m.v, J, shading="nearest", cmap="viridis",
                               rasterized=True)
            ax.grid(False)
        else:
            X, V = np.meshgrid(m.x, m.v)
            im = ax.plot_surface(X, V, np.where(np.isfinite(m.J), m.J, np.nan), cmap="viridis",
                                 linewidth=0, antialiased=False, rstride=1,
                                 cstride=max(1, m.x.size // 40), rasterized=True)
            ax.set_zlabel("J (s)")
            ax.view_init(elev=28, azim=-60)
        xt, vt = m.terminal_state
        kw = {"zs": 0.0} if kind == "surface" else {}
        ax.scatter([xt], [vt], color=palette()[3], s=40, marker="*", zorder=5,
                   label=f"terminal state ({xt:.2f} m, {vt:.2f} m/s)", **kw)
        if colorbar:
            ax.figure.colorbar(im, ax=ax, label="expected time to a safe stop J (s)",
                               shrink=0.7 if kind == "surface" else 1.0,
                               pad=0.12 if kind == "surface" else 0.03)
        ax.set_xlabel("position x (m)")
        ax.set_ylabel("speed v (m/s)")
        ax.set_title(_title(m))
        ax.legend(loc="upper left", fontsize="small")
    return ax


def _control_colours(u):
    """One colour per control value (diverging: braking blue ... accelerating red)."""
    import seaborn as sns

    return list(sns.color_palette("RdYlBu_r", len(u)))


def _policy_index(m):
    idx = np.full(m.policy.shape, np.nan)
    for k, uk in enumerate(np.asarray(m.u, dtype=float)):
        idx[np.isclose(m.policy, uk) & ~m.terminal_mask] = k
    return idx


def _policy_handles(m, idx=None):
    from matplotlib.patches import Patch

    u = np.asarray(m.u, dtype=float)
    cols = _control_colours(u)
    count = (lambda k: f" ({int(np.sum(idx == k))})") if idx is not None else (lambda k: "")
    handles = [Patch(fc=cols[k], ec="0.3", lw=0.4, label=f"u = {uk:+.2f} m/s{count(k)}")
               for k, uk in enumerate(u)]
    nt = f" ({int(m.terminal_mask.sum())})" if idx is not None else ""
    handles.append(Patch(fc="0.35", label=f"terminal set{nt}"))
    if m.excluded_states:
        handles.append(Patch(fc="white", ec="0.3", lw=0.4,
                             label=f"excluded ({m.excluded_states})"))
    return handles


def plot_policy(costmap, ax=None, *, legend: bool = True):
    """Draw the optimal supervisory control u(x, v) of one map with a discrete legend.

    Each of the map's controls gets its own colour and a legend entry naming its value and how
    many states choose it; excluded states are left blank, the terminal set is grey.

    Returns
    -------
    matplotlib.axes.Axes
    """
    costmap = _costmap(costmap, "plot_policy")
    from matplotlib.colors import BoundaryNorm, ListedColormap

    m = costmap
    u = np.asarray(m.u, dtype=float)
    with theme():
        ax = _axes(ax, figsize=(7.0, 4.2))
        cols = _control_colours(u)
        idx = _policy_index(m)
        cmap = ListedColormap(cols)
        norm = BoundaryNorm(np.arange(len(u) + 1) - 0.5, len(u))
        ax.pcolormesh(m.x, m.v, np.ma.masked_invalid(idx), shading="nearest", cmap=cmap,
                      norm=norm, rasterized=True)
        term = np.ma.masked_where(~m.terminal_mask, np.ones(m.policy.shape))
        ax.pcolormesh(m.x, m.v, term, shading="nearest", cmap=ListedColormap(["0.35"]),
                      rasterized=True)
        ax.grid(False)
        if legend:
            ax.legend(handles=_policy_handles(m, idx), title="control (states)",
                      fontsize="x-small", title_fontsize="x-small", loc="upper left",
                      bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        ax.set_xlabel("position x (m)")
        ax.set_ylabel("speed v (m/s)")
        ax.set_title(_title(m))
    return ax


def plot_convergence(maps, ax=None):
    """Mean J per policy-iteration step, one line per map; returns the Axes."""
    with theme():
        ax = _axes(ax, figsize=(6.0, 4.0))
        for m in _maps(maps):
            it = [t["iteration"] for t in m.trace]
            mj = [t["mean_J"] for t in m.trace]
            ax.plot(it, mj, marker="o" if m.penalty else "s", ms=4,
                    color=driver_colour(m.driver.name), ls="--" if m.penalty else "-",
                    label=f"{m.driver.name}{' (penalty)' if m.penalty else ''}")
        ax.set_xlabel("policy-iteration step")
        ax.set_ylabel("mean J over states (s)")
        ax.legend(fontsize="small", ncols=2)
    return ax


def _by_penalty(maps):
    rows = {False: [], True: []}
    for m in maps:
        rows[bool(m.penalty)].append(m)
    return [(pen, ms) for pen, ms in rows.items() if ms]


def _grid_figure(maps, path, draw, *, projection=None, width=4.6, height=3.6,
                 right=0.98, legend=None) -> Path:
    groups = _by_penalty(_maps(maps))
    ncol = max(len(ms) for _, ms in groups)
    with theme():
        fig = new_figure(figsize=(width * ncol, height * len(groups)))
        for r, (_, ms) in enumerate(groups):
            for c, m in enumerate(ms):
                ax = fig.add_subplot(len(groups), ncol, r * ncol + c + 1, projection=projection)
                draw(m, ax)
        if legend is not None:
            fig.legend(handles=legend, loc="center right", fontsize="small",
                       title="control", title_fontsize="small")
        fig.subplots_adjust(left=0.05, right=right, bottom=0.09 if projection is None else 0.03,
                            top=0.93 if projection is None else 0.95,
                            wspace=0.3 if projection is None else 0.1, hspace=0.42)
        return save_figure(fig, path, layout=False)


def plot_cost_maps(maps, path) -> Path:
    """The report's 3-D figure: one opaque surface per map (rows: penalty), PNG + SVG."""
    return _grid_figure(maps, path, lambda m, ax: plot_cost_map(m, "surface", ax),
                        projection="3d", width=5.2, height=4.4)


def plot_cost_heatmaps(maps, path) -> Path:
    """Heat maps of J(x, v): rows = penalty setting, columns = drivers (PNG + SVG)."""
    return _grid_figure(maps, path, lambda m, ax: plot_cost_map(m, "heatmap", ax))


def plot_policies(maps, path) -> Path:
    """Optimal supervisory control u(x, v) per map, one discrete legend (PNG + SVG)."""
    ms = _maps(maps)
    return _grid_figure(ms, path, lambda m, ax: plot_policy(m, ax, legend=False),
                        right=0.88, legend=_policy_handles(ms[0]))


def write_convergence(maps, path) -> Path:
    """:func:`plot_convergence` written to PNG + SVG."""
    with theme():
        fig = new_figure(figsize=(6.5, 4.2))
        plot_convergence(maps, fig.add_subplot())
        return save_figure(fig, path)


def driver_ordering_table(maps) -> pd.DataFrame:
    """Mean J per driver and penalty setting, with the model's and the paper's ordering.

    Returns
    -------
    pandas.DataFrame
        One row per map: driver, penalty, mean_J, J00, model_rank (1 = fastest),
        paper_rank, model_ordering, paper_ordering, agrees.

    Notes
    -----
    The paper states naughty child < expert < blind (fastest first). With the published
    driver definitions the model gives expert < blind < naughty child without penalty —
    the toolkit reports this discrepancy as it is.
    """
    import pandas as pd

    rows = [{"driver": m.driver.name, "penalty": bool(m.penalty), "mean_J": m.mean_J,
             "J00": m.J00} for m in _maps(maps)]
    df = pd.DataFrame(rows)
    df["model_rank"] = df.groupby("penalty")["mean_J"].rank(method="min").astype(int)
    paper = {d: n for n, d in enumerate(PAPER_ORDERING, start=1)}
    df["paper_rank"] = df["driver"].map(paper).astype("Int64")
    order = {pen: " < ".join(g.sort_values("mean_J")["driver"]) for pen, g in
             df.groupby("penalty")}
    df["model_ordering"] = df["penalty"].map(order)
    df["paper_ordering"] = " < ".join(PAPER_ORDERING)
    df["agrees"] = df["model_ordering"] == df["paper_ordering"]
    return df
