"""Shared fixtures."""

import gc
import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _map_cache(tmp_path_factory):
    """Converged maps are cached in a folder of this test session (shared by the xdist
    workers, written atomically), never in the user's cache folder; child processes inherit
    it through the environment."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent
    os.environ["ASSISTME_STUDY_CACHE"] = str(root / "assistme-cache")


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
