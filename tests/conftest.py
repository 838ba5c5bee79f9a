"""Shared fixtures."""

import gc

import pytest


@pytest.fixture
def statsmodels_without_gc(monkeypatch):
    """statsmodels' ``multipletests(method='holm')`` runs ``import gc; gc.collect()`` on every
    call (0.1-0.3 s each in a test process full of objects). A collection changes no value,
    so while a test compares with it, ``gc.collect`` is a no-op (restored afterwards)."""
    monkeypatch.setattr(gc, "collect", lambda *args, **kwargs: 0)


@pytest.fixture
def small_figures(monkeypatch):
    """PNGs at 60 dpi, for tests about what is written and where; the 200 dpi default itself
    is checked in ``test_figures.py``."""
    from assistme_study import _plotstyle

    monkeypatch.setattr(_plotstyle, "PNG_DPI", 60)
