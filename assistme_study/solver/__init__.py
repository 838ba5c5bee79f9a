"""Dynamic-programming solver of the AssistMe longitudinal model.

Vehicle parameters, grids, stochastic driver models, the separable transition model,
policy / value iteration for the stochastic shortest path, and the resulting cost maps.
Importing this package imports numpy and scipy only (pandas and matplotlib are imported
by the functions that need them).

Examples
--------
>>> from assistme_study import solver
>>> m = solver.solve("naughty", penalty=True)
>>> round(m.mean_J, 3), round(m.J00, 3)
(50.033, 52.807)
"""

from ._fast import status as backend_status
from .costmap import (
    PAPER_DRIVERS,
    CostMap,
    map_key,
    refinement_study,
    solve,
    solve_all,
    solve_model,
    write_maps,
)
from .drivers import DRIVERS, DriverModel, driver_model
from .grid import Grid, TerminalSet, make_grid
from .iterate import evaluate_policy, policy_iteration, reachability, value_iteration
from .model import MDPModel, build_model
from .params import WheelchairParams
from .plots import (
    driver_ordering_table,
    plot_convergence,
    plot_cost_heatmaps,
    plot_cost_map,
    plot_cost_maps,
    plot_policies,
    plot_policy,
    write_convergence,
)

__all__ = [
    "backend_status",
    "WheelchairParams",
    "Grid",
    "make_grid",
    "TerminalSet",
    "DriverModel",
    "DRIVERS",
    "driver_model",
    "MDPModel",
    "build_model",
    "reachability",
    "evaluate_policy",
    "policy_iteration",
    "value_iteration",
    "CostMap",
    "solve",
    "solve_model",
    "solve_all",
    "write_maps",
    "refinement_study",
    "map_key",
    "PAPER_DRIVERS",
    "plot_cost_maps",
    "plot_cost_heatmaps",
    "plot_policies",
    "plot_convergence",
    "plot_cost_map",
    "plot_policy",
    "write_convergence",
    "driver_ordering_table",
]
