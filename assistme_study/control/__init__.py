"""Assist-as-needed controllers: safety areas, ASC boundary, NA / RB / ASC, 2-D extension.

Importing this package does not import matplotlib (figures live in :mod:`.plots`) nor solve
any map (use :meth:`MapPair.from_solver`).
"""

from .boundary import (
    DEFAULT_FOOT,
    DEFAULT_THRESHOLD,
    FEET,
    VARIANTS,
    AscBoundary,
    BoundaryFit,
    PowerBoundary,
    TableBoundary,
    asc_boundary,
    fit_power_boundary,
    map_boundary,
)
from .certificate import Certificate, certify, price_of
from .certified import DEFAULT_CONTACT_LIMIT, CertifiedBoundary, SensorBounds, certify_boundary
from .closedloop import (
    HIT_THRESHOLDS,
    WORST_CASE_DRIVERS,
    ChairEpisodes,
    ClosedLoopResult,
    closed_loop,
    closed_loop_frame,
    evaluate_on_chair,
    simulate_chair,
    simulate_chair_many,
    simulate_episodes,
    worst_case_demands,
)
from .controllers import (
    ASC,
    NA,
    RB,
    Controller,
    LimiterParams,
    Observation,
    limit_command,
    load_controller,
    save_controller,
)
from .converged import continuous_x_A, default_threshold
from .evaluation import (
    boundary_variants,
    choose_default,
    compare_variants,
    grid_convergence,
    threshold_sweep,
    x_A_against_tau,
)
from .export import build_controller_boundary, write_controller
from .maps import CONVERGED_REFINE, MapPair, converged_maps
from .measurement import ControlTiming, RangeSensor, SpeedSensor, quantise
from .profiles import (
    AUTHORS_V_MAX_DEPLOYED,
    PROFILES,
    ChairProfile,
    PlantParams,
    chair_plant,
    chair_profile,
)
from .regions import SafetyAreas, safety_areas
from .sensors import RANGE_MAX, RANGE_MIN, RangeHold, hold_last_valid, valid_ranges
from .twod import ASC2D, SensorLayout, distance_to_go, parabola_arc_length

__all__ = [
    "CONVERGED_REFINE",
    "DEFAULT_CONTACT_LIMIT",
    "PROFILES",
    "VARIANTS",
    "Certificate",
    "CertifiedBoundary",
    "ChairProfile",
    "SensorBounds",
    "certify",
    "certify_boundary",
    "chair_profile",
    "continuous_x_A",
    "converged_maps",
    "default_threshold",
    "map_boundary",
    "price_of",
    "AUTHORS_V_MAX_DEPLOYED",
    "DEFAULT_FOOT",
    "FEET",
    "HIT_THRESHOLDS",
    "ChairEpisodes",
    "boundary_variants",
    "build_controller_boundary",
    "chair_plant",
    "choose_default",
    "compare_variants",
    "evaluate_on_chair",
    "grid_convergence",
    "simulate_chair",
    "simulate_chair_many",
    "threshold_sweep",
    "x_A_against_tau",
    "WORST_CASE_DRIVERS",
    "worst_case_demands",
    "ASC",
    "ASC2D",
    "DEFAULT_THRESHOLD",
    "NA",
    "RANGE_MAX",
    "RANGE_MIN",
    "RB",
    "AscBoundary",
    "BoundaryFit",
    "ClosedLoopResult",
    "ControlTiming",
    "Controller",
    "LimiterParams",
    "MapPair",
    "Observation",
    "PlantParams",
    "PowerBoundary",
    "RangeHold",
    "RangeSensor",
    "SafetyAreas",
    "SensorLayout",
    "SpeedSensor",
    "TableBoundary",
    "asc_boundary",
    "closed_loop",
    "closed_loop_frame",
    "distance_to_go",
    "fit_power_boundary",
    "hold_last_valid",
    "limit_command",
    "load_controller",
    "parabola_arc_length",
    "quantise",
    "safety_areas",
    "save_controller",
    "simulate_episodes",
    "valid_ranges",
    "write_controller",
]
