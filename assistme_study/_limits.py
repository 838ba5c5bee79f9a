"""What one run may ask for: caps checked from the options, before anything is allocated.

A command whose options would need more memory than the machine has available, or more work
than a documented cap, is refused with one line naming the option, the estimate and the limit
(a :class:`~assistme_study.errors.ParameterError`; exit code 2 from the command line) -- never
a ``MemoryError`` after minutes, nor a run that has to be killed.

The estimates are upper bounds measured on the code as it is (peak resident memory of runs at
two sizes, the difference per unit, rounded up):

``simulate``
    every sample of every trial is kept (the per-sample logs), about 450 bytes per sample at
    the peak (state, log arrays, the CSV text); the estimate takes 600 bytes per sample and
    the worst case that every trial runs to ``max_time_s``, plus 40 kB per trial in flight;
    with ``logs=False`` no sample is kept and the estimate is the 40 kB per trial.
``controller --evaluate``
    about 2 kB per episode and controller (state arrays, sensor draws) plus the demands;
    the estimate takes 3 kB per episode and controller plus 1 kB per episode.
"""

from __future__ import annotations

import math
import os

from .errors import ParameterError

__all__ = ["MAX_SIM_PARTICIPANTS", "MIN_SIM_RATE_HZ", "MAX_EVALUATE_EPISODES",
           "MAX_REPORT_PARTICIPANTS", "memory_available", "check_simulation",
           "check_evaluation", "check_report"]

#: Most participants one simulated study may have (a within-subject study of more is not a
#: study this simulator is for; the memory check below usually binds first).
MAX_SIM_PARTICIPANTS = 100_000
#: Lowest control rate of a simulation (Hz): one step of a slower loop moves the chair more
#: than half a metre, farther than the walls are thick, so contacts would be missed.
MIN_SIM_RATE_HZ = 1.0
#: Most closed-loop episodes per driver of ``controller --evaluate`` (about 5 minutes per
#: driver and controller at 270 us per episode).
MAX_EVALUATE_EPISODES = 1_000_000
#: Most participants a report draws: its figures draw one line per participant and metric
#: (about 6 ms each to lay out and write as PNG and SVG: 10,000 participants take 3 minutes).
MAX_REPORT_PARTICIPANTS = 10_000
_SIM_BYTES_PER_SAMPLE = 600
_SIM_BYTES_PER_TRIAL = 40_000
_EVAL_BYTES_PER_EPISODE_CONTROLLER = 3_000
_EVAL_BYTES_PER_EPISODE = 1_000


def memory_available() -> int | None:
    """Memory available to this process (bytes): ``MemAvailable``, else physical memory;
    None where neither can be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):  # pragma: no cover - not POSIX
        return None


def _size(n: float) -> str:
    if n >= 2**40:
        return f"{n / 2**40:.3g} TiB"
    return f"{n / 2**30:.3g} GiB" if n >= 2**30 else f"{n / 2**20:.3g} MiB"


def simulation_memory(participants: int, n_conditions: int, rate_hz: float,
                      max_time_s: float, logs: bool = True) -> int:
    """Upper estimate (bytes) of a simulated study's peak memory (see the module notes);
    ``logs=False`` keeps no samples (the trials' state and results only)."""
    trials = participants * n_conditions
    samples = trials * (math.ceil(max_time_s * rate_hz) + 1) if logs else 0
    return int(samples * _SIM_BYTES_PER_SAMPLE + trials * _SIM_BYTES_PER_TRIAL)


def check_simulation(participants: int, n_conditions: int, rate_hz: float,
                     max_time_s: float, logs: bool = True) -> None:
    """Refuse a simulated study beyond :data:`MAX_SIM_PARTICIPANTS`, below
    :data:`MIN_SIM_RATE_HZ`, or whose worst-case memory exceeds what is available."""
    if participants > MAX_SIM_PARTICIPANTS:
        raise ParameterError(f"participants must be in [1, {MAX_SIM_PARTICIPANTS:,}], got "
                             f"{participants:,}")
    if rate_hz < MIN_SIM_RATE_HZ:
        raise ParameterError(f"rate_hz must be in [{MIN_SIM_RATE_HZ:g}, 1000] Hz for a "
                             f"simulation (a slower step moves the chair farther than a wall "
                             f"is thick), got {rate_hz!r}")
    need = simulation_memory(participants, n_conditions, rate_hz, max_time_s, logs)
    limit = memory_available()
    if limit is not None and need > limit and not logs:
        raise ParameterError(
            f"participants={participants:,}: {participants * n_conditions:,} trials need an "
            f"estimated {_size(need)} of memory, more than the {_size(limit)} available; "
            f"simulate fewer participants")
    if limit is not None and need > limit:
        raise ParameterError(
            f"participants={participants:,}: {participants * n_conditions:,} trials of up to "
            f"{math.ceil(max_time_s * rate_hz) + 1:,} samples need an estimated {_size(need)} "
            f"of memory (worst case: every trial runs to max_time_s = {max_time_s:g} s), more "
            f"than the {_size(limit)} available; simulate fewer participants")


def check_evaluation(n_episodes: int, n_controllers: int) -> None:
    """Refuse a closed-loop evaluation beyond :data:`MAX_EVALUATE_EPISODES` episodes per
    driver, or whose memory estimate exceeds what is available."""
    if n_episodes > MAX_EVALUATE_EPISODES:
        raise ParameterError(f"evaluate must be in [0, {MAX_EVALUATE_EPISODES:,}] episodes "
                             f"per driver, got {n_episodes:,}")
    need = n_episodes * (n_controllers * _EVAL_BYTES_PER_EPISODE_CONTROLLER
                         + _EVAL_BYTES_PER_EPISODE)
    limit = memory_available()
    if limit is not None and need > limit:
        raise ParameterError(f"evaluate={n_episodes:,}: {n_episodes:,} episodes x "
                             f"{n_controllers} controllers need an estimated {_size(need)} of "
                             f"memory, more than the {_size(limit)} available; evaluate fewer "
                             f"episodes")


def check_report(n_participants: int, where: str) -> None:
    """Refuse a report of more than :data:`MAX_REPORT_PARTICIPANTS` participants."""
    if n_participants > MAX_REPORT_PARTICIPANTS:
        from .errors import DataError

        raise DataError(f"{where}: {n_participants:,} participants; a report draws each "
                             f"one's line in every figure and takes at most "
                             f"{MAX_REPORT_PARTICIPANTS:,} (analyse takes any number)")
