"""Figures of the controller package (matplotlib imported inside each function).

Each ``plot_*`` function draws on a matplotlib Axes and returns it (so it shows inline in
Jupyter and composes into larger figures). Given a ``path`` instead, it draws a figure of its
own, writes it as PNG (200 dpi) and SVG atomically and returns the PNG's path; the report uses
that form.
"""

from __future__ import annotations

import numpy as np

from .._plotstyle import axes as _axes
from .._plotstyle import new_figure, palette, save_figure, theme
from .boundary import AscBoundary, BoundaryFit, PowerBoundary
from .regions import EXCLUDED, FEASIBLE, LABEL_NAMES, OBSTACLE, REAR, TERMINAL, SafetyAreas

__all__ = [
    "plot_safety_areas",
    "plot_threshold_plane",
    "plot_boundary",
    "plot_boundary_fits",
    "plot_joystick_scaling",
    "plot_boundary_variants",
    "plot_threshold_sweep",
]


def _run(draw, path, ax, figsize):
    """Draw into ``ax`` (returned) or, with ``path``, into a new figure written to path."""
    with theme():
        if path is None:
            return draw(_axes(ax, figsize=figsize))
        fig = new_figure(figsize=figsize)
        draw(fig.add_subplot())
        return save_figure(fig, path)


def _area_colours() -> dict[int, object]:
    pal = palette()
    return {FEASIBLE: "white", OBSTACLE: pal[3], REAR: pal[1], TERMINAL: "black",
            EXCLUDED: "0.75"}


def plot_safety_areas(areas: SafetyAreas, path=None, *, ax=None):
    """The safety areas of a map pair: feasible, obstacle area, rear strip, terminal state.

    Every label present gets a legend entry with its number of states; the terminal state and
    the rear strip are drawn over the grid with markers so that they stay visible however
    few cells they hold.

    Returns
    -------
    matplotlib.axes.Axes, or the PNG's Path when ``path`` is given
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    def draw(ax):
        m = areas.maps
        cols = _area_colours()
        cmap = ListedColormap([cols[k] for k in range(5)])
        ax.pcolormesh(m.x, m.v, areas.label, cmap=cmap, vmin=-0.5, vmax=4.5,
                      shading="nearest", rasterized=True)
        ax.grid(False)
        counts = areas.counts()
        handles = []
        for k in (FEASIBLE, OBSTACLE, REAR, TERMINAL, EXCLUDED):
            n = counts[LABEL_NAMES[k]]
            if n == 0 and k in (EXCLUDED, REAR):
                continue
            name = {REAR: "rear strip", TERMINAL: "terminal state"}.get(k, LABEL_NAMES[k])
            handles.append(Patch(fc=cols[k], ec="0.3", lw=0.4, label=f"{name} ({n})"))
        vv, xx = np.nonzero(areas.label == REAR)
        if vv.size:
            ax.scatter(m.x[xx], m.v[vv], s=6, marker="s", color=cols[REAR], ec="0.2",
                       lw=0.3, zorder=4, rasterized=True)
        tv, tx = np.nonzero(areas.label == TERMINAL)
        if tv.size:
            ax.scatter(m.x[tx], m.v[tv], s=60, marker="*", color="black", zorder=5)
            handles[[h.get_label().startswith("terminal") for h in handles].index(True)] = \
                Line2D([], [], ls="", marker="*", ms=9, color="black",
                       label=f"terminal state ({tv.size})")
        ax.legend(handles=handles, loc="lower left", fontsize="x-small")
        ax.set(xlabel="position x (m)", ylabel="speed v (m/s)",
               title=f"{m.driver}: safety areas, delta = {areas.delta:g} s")
        return ax

    return _run(draw, path, ax, (6.0, 4.2))


def plot_threshold_plane(boundary: AscBoundary, path=None, *, ax=None):
    """Level set J_nopen = tau over the no-penalty map, feasibility edge and boundary AC."""

    def draw(ax):
        pal = palette()
        m = boundary.areas.maps
        start = min(boundary.x_A, boundary.x_C - boundary.delta_s)
        lo = max(0, np.searchsorted(m.x, start - 0.2))
        pos = m.v > 0
        xs, vs, j = m.x[lo:], m.v[pos], m.J_nopen[pos][:, lo:]
        cs = ax.contourf(xs, vs, j, levels=15, cmap="Blues_r")
        cs.set_rasterized(True)
        ax.figure.colorbar(cs, ax=ax, label="J without penalty (s)")
        ax.contour(xs, vs, j, levels=[boundary.threshold], colors=[pal[2]], linewidths=1.4)
        ax.plot(boundary.edge_x[lo:], boundary.edge_v[lo:], ls="--", color=pal[3], lw=1.2,
                label="feasibility edge")
        xb = np.linspace(xs[0], boundary.x_C, 300)
        ax.plot(xb, boundary.edge_table.speed(boundary.x_C - xb), color=pal[1], lw=1.5,
                label="edge + threshold (paper's construction)")
        ax.plot(xb, boundary.speed_at_x(xb), color="black", lw=2.2, zorder=5,
                label=f"used boundary, stopping cap {boundary.cap_slope:.3f} 1/s"
                if np.isfinite(boundary.cap_slope) else "used boundary AC")
        ax.plot([boundary.x_A], [boundary.v_top], "ko", zorder=6)
        ax.annotate("A", (boundary.x_A, boundary.v_top), xytext=(-10, -12),
                    textcoords="offset points")
        ax.annotate("C", (boundary.x_C, 0), xytext=(-10, 4), textcoords="offset points")
        ax.plot([], [], color=pal[2], label=f"J = tau = {boundary.threshold:g} s")
        ax.grid(False)
        ax.legend(loc="lower left", fontsize="x-small")
        ax.set(xlabel="position x (m)", ylabel="speed v (m/s)",
               title=f"{m.driver}: threshold plane and boundary AC")
        return ax

    return _run(draw, path, ax, (6.0, 4.2))


def plot_boundary(boundary, fit: BoundaryFit | None = None, ax=None, *,
                  edge_fit: BoundaryFit | None = None):
    """Speed boundary v_bnd(s) over the distance to go, with its fits; returns the Axes.

    The used boundary is drawn last and widest, so it stays visible above its fit; the
    authors' quadratic (N = 2, 0.85 m) and the linear RB rule are drawn for comparison.
    """
    pal = palette()
    with theme():
        ax = _axes(ax, figsize=(6.0, 4.2))
        delta = getattr(boundary, "delta_s", 0.85)
        s = np.linspace(0, 1.1 * max(delta, 0.85), 400)
        v_top = boundary.v_top
        if edge_fit is not None and hasattr(boundary, "edge_table"):
            ax.plot(s, boundary.edge_table.speed(s), color=pal[1], lw=1.5,
                    label="edge + threshold only")
            ax.plot(s, edge_fit.boundary.speed(s), color=pal[1], ls="--", lw=1,
                    label=f"its fit: N = {edge_fit.exponent:.2f}, delta_s = "
                          f"{edge_fit.delta_s:.2f} m (RMSE {edge_fit.rmse:.3f} m/s)")
        ax.plot(s, PowerBoundary(0.85, 2.0, v_top).speed(s), color=pal[4], ls=":", lw=1.5,
                label="authors: N = 2, delta_s = 0.85 m")
        ax.plot(s, PowerBoundary(0.85, 1.0, v_top).speed(s), color=pal[2], ls="-.", lw=1.2,
                label="RB (linear)")
        ax.plot(s, boundary.speed(s), color="black", lw=3.0, zorder=4,
                label="from maps (used)")
        if fit is not None:
            ax.plot(s, fit.boundary.speed(s), color=pal[0], ls="--", lw=1.4, zorder=5,
                    label=f"fit: N = {fit.exponent:.2f}, delta_s = {fit.delta_s:.2f} m "
                          f"(RMSE {fit.rmse:.3f} m/s)")
        ax.set(xlabel="distance to go s (m)", ylabel="boundary speed v_bnd (m/s)",
               title="speed boundaries")
        ax.legend(fontsize="x-small")
    return ax


def plot_boundary_fits(boundary: AscBoundary, fit: BoundaryFit, path=None, *,
                       edge_fit: BoundaryFit | None = None, ax=None):
    """:func:`plot_boundary` with the fit (the report's form: with ``path``, writes it)."""
    return _run(lambda a: plot_boundary(boundary, fit, a, edge_fit=edge_fit), path, ax,
                (6.0, 4.2))


def plot_joystick_scaling(path=None, *, v_d: float = 0.45, omega_d: float = 0.8,
                          v_bnd: float = 0.2, ax=None):
    """The joystick plane: a demand reduced along its ray from the centre to v_r = v_bnd."""

    def draw(ax):
        pal = palette()
        ratio = min(1.0, v_bnd / v_d) if v_d > 0 else 1.0
        ax.plot([0, omega_d], [0, v_d], ls="--", color=pal[3], lw=1)
        ax.plot(omega_d, v_d, "o", color=pal[3], ms=9,
                label=f"demand ({omega_d:g} rad/s, {v_d:g} m/s)")
        ax.plot(omega_d * ratio, v_d * ratio, "o", color=pal[2], ms=9,
                label=f"command, ratio {ratio:.2f}")
        ax.axhline(v_bnd, color="k", lw=0.8, ls=":", label=f"v_bnd = {v_bnd:g} m/s")
        ax.axhline(0, color="grey", lw=0.5)
        ax.axvline(0, color="grey", lw=0.5)
        ax.set(xlabel="turn rate omega (rad/s)", ylabel="speed v (m/s)",
               title="joystick-plane scaling")
        ax.legend(fontsize="x-small", loc="lower right")
        return ax

    return _run(draw, path, ax, (4.6, 4.0))


def plot_boundary_variants(boundaries: dict, path=None, *, s_max: float = 1.5, ax=None):
    """Speed boundaries against distance to go, one line per labelled boundary object.

    Returns
    -------
    matplotlib.axes.Axes, or the PNG's Path when ``path`` is given
    """
    def draw(ax):
        s = np.linspace(0.0, s_max, 500)
        pal = palette(10)
        for i, (label, b) in enumerate(boundaries.items()):
            ax.plot(s, np.minimum(b.speed(s), b.v_top), color=pal[i % 10],
                    lw=1.8 if i == 0 else 1.1, ls=("-", "--", "-.", ":")[i % 4], label=label)
        ax.set(xlabel="distance to go s (m)", ylabel="boundary speed v_bnd (m/s)",
               title="boundary variants")
        ax.legend(fontsize="x-small", loc="lower right")
        return ax

    return _run(draw, path, ax, (6.0, 4.0))


def plot_threshold_sweep(sweep, boundaries: dict, path=None, *,
                         metric: str = "hit_rate_0.05", cost: str = "mean_reduced_distance_m",
                         axes=None):
    """Left: the boundaries of one driver's maps for several tau; right: safety and usability
    cost against tau per driver whose maps built the ASC (mean over simulated drivers).

    Returns
    -------
    the two Axes, or the PNG's Path when ``path`` is given
    """
    def draw(a1, a2):
        import matplotlib as mpl

        s = np.linspace(0.0, 3.0, 400)
        cmap = mpl.colormaps["viridis"]
        for i, (label, b) in enumerate(boundaries.items()):
            a1.plot(s, b.speed(s), color=cmap(i / max(len(boundaries) - 1, 1)), label=label)
        a1.set(xlabel="distance to go s (m)", ylabel="boundary speed v_bnd (m/s)",
               title="boundary vs tau")
        a1.legend(fontsize="x-small")
        g = sweep.groupby(["maps_driver", "tau_s"], sort=False)[[metric, cost]].mean()
        g = g.reset_index()
        a3 = a2.twinx()
        pal = palette()
        for i, (drv, d) in enumerate(g.groupby("maps_driver", sort=False)):
            a2.plot(d["tau_s"], d[metric], color=pal[i], marker="o",
                    label=f"{drv} maps: {metric}")
            a3.plot(d["tau_s"], d[cost], color=pal[i], ls="--", marker="x",
                    label=f"{drv} maps: {cost}")
        a2.set(xlabel="threshold tau (s)", ylabel=f"{metric} (solid)")
        a3.set_ylabel(f"{cost} (dashed, m)")
        a3.grid(False)
        a2.legend(fontsize="x-small", loc="upper center")
        a2.set_title("chair loop, mean over simulated drivers")
        return a1, a2

    with theme():
        if path is None:
            if axes is None:
                import matplotlib.pyplot as plt

                _, axes = plt.subplots(1, 2, figsize=(10.0, 4.0))
            return draw(*axes)
        fig = new_figure(figsize=(10.0, 4.0))
        draw(*fig.subplots(1, 2))
        return save_figure(fig, path)

