"""assistme_study: analyse, model and plan assist-as-needed wheelchair-control studies.

The public names below are imported lazily (on first use), so that ``import assistme_study``
and the command line's ``--help`` stay fast; pandas, scipy and friends load only when a
function that needs them is called.

>>> import assistme_study as am
>>> res = am.analyse(am.load_trials("data/paper_trials_long.csv"), alpha=5)
>>> round(res["score"].friedman.pvalue, 4)
0.0183
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from ._version import __version__

#: public name -> the module or sub-package it is imported from (explicit re-exports, resolved
#: on first access)
_EXPORTS = {
    # errors
    "AssistmeError": "errors", "DataError": "errors", "ParameterError": "errors",
    "SolverError": "errors", "OutputError": "errors", "AssistmeWarning": "errors",
    "IncompleteBlocksWarning": "errors", "ConvergenceWarning": "errors",
    "UnfinishedTrialsWarning": "errors",
    # ingestion
    "TrialTable": "ingest", "load_trials": "ingest", "trials_from_frame": "ingest",
    # scoring
    "penalised_score": "scoring", "score_table": "scoring",
    # statistics
    "describe": "stats", "normality": "stats", "friedman": "stats",
    "durbin_conover": "stats", "friedman_arrays": "stats", "conover_arrays": "stats",
    "exact_friedman_pvalue": "stats", "FriedmanResult": "stats", "NormalityResult": "stats",
    "PosthocResult": "stats",
    # analysis
    "analyse": "analysis", "alpha_sensitivity": "analysis", "StudyAnalysis": "analysis",
    "MetricAnalysis": "analysis",
    # effect sizes, exact paired tests, alpha break points, tie resolution (issue 9)
    "paired_effects": "stats", "paired_posthoc": "stats", "parametric_alternative": "stats",
    "hodges_lehmann": "stats", "resolve_ties": "stats", "alpha_breakpoints": "analysis",
    # solver
    "solve": "solver", "solve_all": "solver", "CostMap": "solver", "write_maps": "solver",
    "WheelchairParams": "solver", "DriverModel": "solver", "driver_model": "solver",
    "refinement_study": "solver",
    # controllers
    "NA": "control", "RB": "control", "ASC": "control", "ASC2D": "control",
    "LimiterParams": "control", "MapPair": "control", "safety_areas": "control",
    "asc_boundary": "control", "fit_power_boundary": "control", "closed_loop": "control",
    "write_controller": "control",
    "evaluate_on_chair": "control",
    # certified controller, certificate, converged maps (issue 19)
    "certify": "control", "Certificate": "control", "certify_boundary": "control",
    "CertifiedBoundary": "control", "SensorBounds": "control", "ChairProfile": "control",
    "converged_maps": "control",
    # simulation
    "simulate_study": "sim", "SimulationResult": "sim", "load_circuit": "sim",
    "load_pool": "sim",
    # study planning
    "power": "planning", "PowerResult": "planning", "Effect": "planning",
    # report
    "build_report": "report",
    # figures: each draws on a matplotlib Axes and returns it
    "plot_scores": "report.figures", "plot_cost_map": "solver.plots",
    "plot_policy": "solver.plots", "plot_convergence": "solver.plots",
    "plot_safety_areas": "control.plots", "plot_threshold_plane": "control.plots",
    "plot_boundary": "control.plots",
    # issue 22: order effects, the parametric gate, APA strings, trajectories
    "order_effects": "analysis", "OrderEffects": "analysis", "parametric_checks": "stats",
    "study_apa": "report.apa", "plot_trajectories": "report.figures",
}

__all__ = ["__version__", *_EXPORTS]


#: Sub-packages reachable as attributes (``am.solver.backend_status()``), imported on first use.
_SUBPACKAGES = ("stats", "analysis", "solver", "control", "sim", "planning", "report")


def __getattr__(name: str):
    if name in _SUBPACKAGES:
        return importlib.import_module(f".{name}", __name__)
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'assistme_study' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)


if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs
    from .analysis import (
        MetricAnalysis,
        OrderEffects,
        StudyAnalysis,
        alpha_breakpoints,
        alpha_sensitivity,
        analyse,
        order_effects,
    )
    from .control import (
        ASC,
        ASC2D,
        NA,
        RB,
        Certificate,
        CertifiedBoundary,
        ChairProfile,
        LimiterParams,
        MapPair,
        SensorBounds,
        asc_boundary,
        certify,
        certify_boundary,
        closed_loop,
        converged_maps,
        evaluate_on_chair,
        fit_power_boundary,
        safety_areas,
        write_controller,
    )
    from .control.plots import plot_boundary, plot_safety_areas, plot_threshold_plane
    from .errors import (
        AssistmeError,
        AssistmeWarning,
        ConvergenceWarning,
        DataError,
        IncompleteBlocksWarning,
        OutputError,
        ParameterError,
        SolverError,
        UnfinishedTrialsWarning,
    )
    from .ingest import TrialTable, load_trials, trials_from_frame
    from .planning import Effect, PowerResult, power
    from .report import build_report
    from .report.apa import study_apa
    from .report.figures import plot_scores, plot_trajectories
    from .scoring import penalised_score, score_table
    from .sim import SimulationResult, load_circuit, load_pool, simulate_study
    from .solver import (
        CostMap,
        DriverModel,
        WheelchairParams,
        driver_model,
        refinement_study,
        solve,
        solve_all,
        write_maps,
    )
    from .solver.plots import plot_convergence, plot_cost_map, plot_policy
    from .stats import (
        FriedmanResult,
        NormalityResult,
        PosthocResult,
        conover_arrays,
        describe,
        durbin_conover,
        exact_friedman_pvalue,
        friedman,
        friedman_arrays,
        hodges_lehmann,
        normality,
        paired_effects,
        paired_posthoc,
        parametric_alternative,
        parametric_checks,
        resolve_ties,
    )
