"""Figures, tables and computed sentences from results: the report (`build_report`).

Numbers are rounded for display here and in :mod:`assistme_study._text`, never in the results."""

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
