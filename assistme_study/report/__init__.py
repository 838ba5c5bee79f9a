"""Figures and tables from results; the only place numbers get rounded."""

from .build import (
    COMPARISONS,
    SECTIONS,
    ReportContext,
    build_report,
    paper_comparison,
    register_section,
)

__all__ = ["build_report", "paper_comparison", "register_section", "ReportContext", "SECTIONS",
           "COMPARISONS"]
