"""The simulation's memory estimate counts the samples only where they are kept."""

import math

import pytest

from assistme_study import _limits
from assistme_study.errors import ParameterError


def test_samples_count_only_with_logs():
    # 10,000 participants x 3 conditions at 10 Hz for up to 900 s: 9,001 samples per trial
    trials, samples = 30_000, math.ceil(900 * 10.0) + 1
    with_logs = _limits.simulation_memory(10_000, 3, 10.0, 900.0)
    assert with_logs == samples * trials * _limits._SIM_BYTES_PER_SAMPLE + trials * 40_000
    without = _limits.simulation_memory(10_000, 3, 10.0, 900.0, logs=False)
    assert without == trials * _limits._SIM_BYTES_PER_TRIAL


def test_a_study_without_logs_is_not_refused_for_samples_it_does_not_keep(monkeypatch):
    monkeypatch.setattr(_limits, "memory_available", lambda: 8 * 2**30)     # 8 GiB
    _limits.check_simulation(10_000, 3, 10.0, 900.0, logs=False)            # 1.2 GB: runs
    with pytest.raises(ParameterError, match="participants=10,000: 30,000 trials of up to "
                                             "9,001 samples"):
        _limits.check_simulation(10_000, 3, 10.0, 900.0)
    monkeypatch.setattr(_limits, "memory_available", lambda: 2**30)         # 1 GiB
    with pytest.raises(ParameterError, match="30,000 trials need an estimated"):
        _limits.check_simulation(10_000, 3, 10.0, 900.0, logs=False)
