"""Exceptions and warnings of assistme_study.

Every error caused by the user's input (a file, a parameter) is an :class:`AssistmeError`; the
CLI prints its one-line message to stderr and exits with code 2. Warnings that are part of the
interface (dropped participants, iteration limits, degenerate tests) are :class:`AssistmeWarning`
subclasses so that callers can filter them precisely.
"""

from __future__ import annotations

__all__ = [
    "AssistmeError",
    "DataError",
    "ParameterError",
    "SolverError",
    "OutputError",
    "AssistmeWarning",
    "IncompleteBlocksWarning",
    "UnfinishedTrialsWarning",
    "ConvergenceWarning",
]


class AssistmeError(ValueError):
    """Base class of the errors raised for bad input (files or parameters)."""


class DataError(AssistmeError):
    """A data file cannot be read or fails validation (message names file, line, column)."""


class ParameterError(AssistmeError):
    """An impossible parameter value (message names the parameter and the value)."""


class SolverError(AssistmeError):
    """The dynamic-programming problem is ill-posed (improper policy, singular system)."""


class OutputError(AssistmeError):
    """An output cannot be written where asked (a file where a folder should be, ...)."""


class AssistmeWarning(UserWarning):
    """Base class of the warnings of assistme_study."""


class IncompleteBlocksWarning(AssistmeWarning):
    """Participants without a value for every condition were dropped listwise."""


class UnfinishedTrialsWarning(IncompleteBlocksWarning):
    """Trials marked unfinished (``completed = 0``) were left out of the analysis: their time
    is where the trial was stopped, not a completion time. (A kind of incomplete data: a
    filter on :class:`IncompleteBlocksWarning` covers it too.)"""


class ConvergenceWarning(AssistmeWarning):
    """An iterative method stopped at its iteration limit before converging."""
