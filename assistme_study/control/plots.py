"""Report figures of the controller package (matplotlib imported inside each function).

Each function writes one small PNG atomically (temporary file + ``os.replace``) with the Agg
backend and returns its path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .boundary import AscBoundary, BoundaryFit, PowerBoundary
from .regions import LABEL_NAMES, SafetyAreas

__all__ = [
    "plot_safety_areas",
    "plot_threshold_plane",
    "plot_boundary_fits",
    "plot_joystick_scaling",
    "plot_boundary_variants",
    "plot_threshold_sweep",
]


def _figure(figsize=(5.0, 3.6)):
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(figsize=figsize, dpi=100)


def _save(plt, fig, path) -> Path:
    from .._io import save_png

    try:
        fig.tight_layout()
        save_png(fig, path)
    finally:
        plt.close(fig)
    return Path(path)


def plot_safety_areas(areas: SafetyAreas, path) -> Path:
    """The computed version of the paper's conceptual drawing (safety areas vs feasible)."""
    from matplotlib.colors import ListedColormap

    plt, fig, ax = _figure()
    m = areas.maps
    cmap = ListedColormap(["white", "tab:red", "tab:orange", "black", "lightgrey"])
    ax.pcolormesh(m.x, m.v, areas.label, cmap=cmap, vmin=-0.5, vmax=4.5, shading="nearest")
    counts = areas.counts()
    handles = [
        plt.Rectangle((0, 0), 1, 1, fc=c, ec="k", lw=0.3)
        for c in ("white", "tab:red", "tab:orange")
    ]
    labels = [f"{LABEL_NAMES[k]} ({counts[LABEL_NAMES[k]]})" for k in (0, 1, 2)]
    ax.legend(handles, labels, loc="lower left", fontsize=7)
    ax.set(xlabel="x (m)", ylabel="v (m/s)",
           title=f"{m.driver}: safety areas, delta = {areas.delta:g} s")
    return _save(plt, fig, path)


def plot_threshold_plane(boundary: AscBoundary, path) -> Path:
    """Level set J_nopen = tau over the no-penalty map, feasibility edge and boundary AC."""
    plt, fig, ax = _figure()
    m = boundary.areas.maps
    start = min(boundary.x_A, boundary.x_C - boundary.delta_s)
    lo = max(0, np.searchsorted(m.x, start - 0.2))
    pos = m.v > 0
    xs, vs, j = m.x[lo:], m.v[pos], m.J_nopen[pos][:, lo:]
    cs = ax.contourf(xs, vs, j, levels=15, cmap="Blues_r")
    fig.colorbar(cs, ax=ax, label="J no penalty (s)")
    ax.contour(xs, vs, j, levels=[boundary.threshold], colors="cyan", linewidths=1.2)
    ax.plot(boundary.edge_x[lo:], boundary.edge_v[lo:], "r--", lw=1, label="feasibility edge")
    xb = np.linspace(xs[0], boundary.x_C, 300)
    ax.plot(xb, boundary.edge_table.speed(boundary.x_C - xb), color="orange", lw=1.5,
            label="edge + threshold (paper's construction)")
    ax.plot(xb, boundary.speed_at_x(xb), "k", lw=2,
            label=f"boundary with stopping cap ({boundary.cap_slope:.3f}/s)"
            if np.isfinite(boundary.cap_slope) else "boundary AC")
    ax.plot([boundary.x_A], [boundary.v_top], "ko")
    ax.annotate("A", (boundary.x_A, boundary.v_top), xytext=(-10, -12), textcoords="offset points")
    ax.annotate("C", (boundary.x_C, 0), xytext=(-10, 4), textcoords="offset points")
    ax.plot([], [], color="cyan", label=f"J = tau = {boundary.threshold:g} s")
    ax.legend(loc="lower left", fontsize=7)
    ax.set(xlabel="x (m)", ylabel="v (m/s)", title=f"{m.driver}: threshold plane and AC")
    return _save(plt, fig, path)


def plot_boundary_fits(boundary: AscBoundary, fit: BoundaryFit, path, *,
                       edge_fit: BoundaryFit | None = None) -> Path:
    """Map-derived boundary, its closed-form fit, the authors' N = 2 and our linear RB.

    With ``edge_fit`` (a fit of ``boundary.edge_table``), the boundary of the paper's
    construction alone and its fit are drawn too.
    """
    plt, fig, ax = _figure()
    s = np.linspace(0, 1.1 * max(boundary.delta_s, 0.85), 400)
    ax.plot(s, boundary.speed(s), "k", lw=2, label="from maps (used)")
    if edge_fit is not None:
        ax.plot(s, boundary.edge_table.speed(s), color="orange", lw=1.5,
                label="edge + threshold only")
        ax.plot(s, edge_fit.boundary.speed(s), color="orange", ls="--", lw=1,
                label=f"its fit: N = {edge_fit.exponent:.2f}, delta_s = "
                      f"{edge_fit.delta_s:.2f} m (RMSE {edge_fit.rmse:.3f})")
    ax.plot(s, fit.boundary.speed(s), "C0--",
            label=f"fit: N = {fit.exponent:.2f}, delta_s = {fit.delta_s:.2f} m "
                  f"(RMSE {fit.rmse:.3f})")
    auth = PowerBoundary(0.85, 2.0, boundary.v_top)
    ax.plot(s, auth.speed(s), "C1:", label="authors: N = 2, delta_s = 0.85 m")
    ax.plot(s, PowerBoundary(0.85, 1.0, boundary.v_top).speed(s), "C2-.", label="RB (linear)")
    ax.set(xlabel="distance to go s (m)", ylabel="v_bnd (m/s)", title="speed boundaries")
    ax.legend(fontsize=7)
    return _save(plt, fig, path)


def plot_joystick_scaling(path, *, v_d: float = 0.45, omega_d: float = 0.8,
                          v_bnd: float = 0.2) -> Path:
    """The joystick plane: a demand reduced along its ray from the centre to v_r = v_bnd."""
    plt, fig, ax = _figure((4.0, 3.6))
    ratio = min(1.0, v_bnd / v_d) if v_d > 0 else 1.0
    ax.plot([0, omega_d], [0, v_d], "r--", lw=1)
    ax.plot(omega_d, v_d, "ro", ms=9, label=f"demand ({omega_d:g}, {v_d:g})")
    ax.plot(omega_d * ratio, v_d * ratio, "go", ms=9, label=f"command, ratio {ratio:.2f}")
    ax.axhline(v_bnd, color="k", lw=0.8, ls=":", label="v_bnd")
    ax.axhline(0, color="grey", lw=0.5)
    ax.axvline(0, color="grey", lw=0.5)
    ax.set(xlabel="omega (rad/s)", ylabel="v (m/s)", title="joystick-plane scaling")
    ax.legend(fontsize=7, loc="lower right")
    return _save(plt, fig, path)


def plot_boundary_variants(boundaries: dict, path, *, s_max: float = 1.5) -> Path:
    """Speed boundaries against distance to go, one line per labelled boundary object."""
    plt, fig, ax = _figure((5.6, 3.8))
    s = np.linspace(0.0, s_max, 500)
    for i, (label, b) in enumerate(boundaries.items()):
        ax.plot(s, np.minimum(b.speed(s), b.v_top), color=f"C{i % 10}", lw=1.6 if i == 0 else 1,
                ls=("-", "--", "-.", ":")[i % 4], label=label)
    ax.set(xlabel="distance to go s (m)", ylabel="v_bnd (m/s)", title="boundary variants")
    ax.legend(fontsize=6, loc="lower right")
    return _save(plt, fig, path)


def plot_threshold_sweep(sweep, boundaries: dict, path, *, metric: str = "hit_rate_0.05",
                         cost: str = "mean_reduced_distance_m") -> Path:
    """Left: the boundaries of one driver's maps for several tau; right: safety and usability
    cost against tau per driver whose maps built the ASC (mean over simulated drivers)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.0, 3.6), dpi=100)
    s = np.linspace(0.0, 3.0, 400)
    for i, (label, b) in enumerate(boundaries.items()):
        a1.plot(s, b.speed(s), color=plt.cm.viridis(i / max(len(boundaries) - 1, 1)),
                label=label)
    a1.set(xlabel="distance to go s (m)", ylabel="v_bnd (m/s)", title="boundary vs tau")
    a1.legend(fontsize=6)
    g = sweep.groupby(["maps_driver", "tau_s"], sort=False)[[metric, cost]].mean().reset_index()
    a3 = a2.twinx()
    for i, (drv, d) in enumerate(g.groupby("maps_driver", sort=False)):
        a2.plot(d["tau_s"], d[metric], color=f"C{i}", marker="o", label=f"{drv} maps: {metric}")
        a3.plot(d["tau_s"], d[cost], color=f"C{i}", ls="--", marker="x",
                label=f"{drv} maps: {cost}")
    a2.set(xlabel="threshold tau (s)", ylabel=f"{metric} (solid)")
    a3.set_ylabel(f"{cost} (dashed)")
    a2.legend(fontsize=6, loc="upper center")
    a2.set_title("chair loop, mean over simulated drivers")
    return _save(plt, fig, path)
