"""Figures and tables of the cost maps (matplotlib is imported inside the functions)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = [
    "plot_cost_maps",
    "plot_cost_heatmaps",
    "plot_policies",
    "plot_convergence",
    "driver_ordering_table",
    "PAPER_ORDERING",
]

#: The ordering of mean J the paper states (fastest first).
PAPER_ORDERING = ("naughty", "expert", "blind")
_COLORS = {"expert": "tab:green", "naughty": "tab:blue", "blind": "tab:gray"}
_DPI = 100


def _maps(maps):
    from .costmap import _maps_list

    out = _maps_list(maps)
    if not out:
        from ..errors import ParameterError

        raise ParameterError("maps must contain at least one CostMap")
    return out


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    plt = _pyplot()
    from .._io import save_png

    try:
        save_png(fig, path, dpi=_DPI)
    finally:
        plt.close(fig)
    return Path(path)


def _by_penalty(maps):
    rows = {False: [], True: []}
    for m in maps:
        rows[bool(m.penalty)].append(m)
    return [(pen, ms) for pen, ms in rows.items() if ms]


def plot_cost_maps(maps, path) -> Path:
    """3-D surfaces of J(x, v), one panel per penalty setting, drivers overlaid (PNG).

    The paper's figure "Results of running the policy iteration algorithm with or without
    additional penalty": expert green, naughty child blue, blind driver grey, the
    terminal state in red.
    """
    plt = _pyplot()
    groups = _by_penalty(_maps(maps))
    fig = plt.figure(figsize=(6 * len(groups), 5))
    for n, (pen, ms) in enumerate(groups, start=1):
        ax = fig.add_subplot(1, len(groups), n, projection="3d")
        for m in ms:
            X, V = np.meshgrid(m.x, m.v)
            ax.plot_surface(X, V, m.J, color=_COLORS.get(m.driver.name, "tab:orange"),
                            alpha=0.55, linewidth=0, rstride=1, cstride=4,
                            label=m.driver.name)
        xt, vt = ms[0].terminal_state
        ax.scatter([xt], [vt], [0.0], color="red", s=30)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("v (m/s)")
        ax.set_zlabel("J (s)")
        ax.set_title("with penalty" if pen else "without penalty")
        ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _panels(maps, path, field: str, cmap: str, label: str, *, fixed_range: bool) -> Path:
    """One pcolormesh panel per map: rows = penalty setting, columns = drivers."""
    plt = _pyplot()
    groups = _by_penalty(_maps(maps))
    ncol = max(len(ms) for _, ms in groups)
    fig, axes = plt.subplots(len(groups), ncol, figsize=(4 * ncol, 3 * len(groups)),
                             squeeze=False)
    for r, (pen, ms) in enumerate(groups):
        for c, m in enumerate(ms):
            ax = axes[r, c]
            lim = {"vmin": m.u.min(), "vmax": m.u.max()} if fixed_range else {}
            im = ax.pcolormesh(m.x, m.v, getattr(m, field), shading="nearest", cmap=cmap, **lim)
            fig.colorbar(im, ax=ax, label=label)
            ax.set_title(f"{m.driver.name}, {'penalty' if pen else 'no penalty'}", fontsize=9)
            ax.set_xlabel("x (m)")
            ax.set_ylabel("v (m/s)")
        for c in range(len(ms), ncol):
            axes[r, c].set_visible(False)
    fig.tight_layout()
    return _save(fig, path)


def plot_cost_heatmaps(maps, path) -> Path:
    """Heat maps of J(x, v): rows = penalty setting, columns = drivers (PNG)."""
    return _panels(maps, path, "J", "viridis", "J (s)", fixed_range=False)


def plot_policies(maps, path) -> Path:
    """Optimal supervisory control u(x, v) per map (PNG)."""
    return _panels(maps, path, "policy", "coolwarm", "u (m/s)", fixed_range=True)


def plot_convergence(maps, path) -> Path:
    """Mean J per policy-iteration step, one line per driver and penalty (PNG)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for m in _maps(maps):
        it = [t["iteration"] for t in m.trace]
        mj = [t["mean_J"] for t in m.trace]
        ax.plot(it, mj, marker="o", ms=3, color=_COLORS.get(m.driver.name, "tab:orange"),
                ls="--" if m.penalty else "-",
                label=f"{m.driver.name}{' (penalty)' if m.penalty else ''}")
    ax.set_xlabel("policy-iteration step")
    ax.set_ylabel("mean J over states (s)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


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
