"""Timings of the controllers, for ``make bench`` (no assertions here)."""

from __future__ import annotations

import time

import numpy as np

from .boundary import PowerBoundary
from .controllers import ASC, NA, Observation

__all__ = ["controller_bench"]


def _median_of(fn, repeat: int, number: int) -> float:
    """Median over ``repeat`` runs of the mean time of ``number`` calls."""
    import statistics

    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def controller_bench(n_samples: int = 1_000_000, maps=None) -> list[tuple[str, str]]:
    """Measure one ``command`` call and the vectorised ``command_many`` throughput.

    Parameters
    ----------
    n_samples : int
        Samples per vectorised call.
    maps : MapPair, optional
        If given, the map-derived ASC boundary of these maps is timed; otherwise a 25-point
        table of the same shape (timing depends only on the table size).

    Returns
    -------
    list of (label, value) rows, values formatted with units.
    """
    if maps is not None:
        from .boundary import asc_boundary

        boundary = asc_boundary(maps).table
    else:
        boundary = PowerBoundary(delta_s=0.85, exponent=2.0, v_top=0.536448).table(25)
    ctrl = ASC(boundary)
    obs = Observation(distance=0.3, v=0.4, v_d=0.3, omega_d=0.2)
    t_one = _median_of(lambda: ctrl.command(obs), repeat=7, number=2000)
    na = NA()
    t_na = _median_of(lambda: na.command(obs), repeat=7, number=2000)
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 2.9, n_samples)
    v = rng.uniform(-0.35, 0.53, n_samples)
    vd = rng.uniform(-0.36, 0.54, n_samples)
    wd = rng.uniform(-1.3, 1.3, n_samples)
    t_many = _median_of(lambda: ctrl.command_many(s, v, vd, wd), repeat=5, number=1)
    # the closed loop: chair-like (10 Hz, sensors, latency) against the MDP-step baseline,
    # both 200 episodes x 60 s of the naughty child with the same controller
    from .closedloop import evaluate_on_chair

    loop_kw = {"n_episodes": 200, "horizon_s": 60.0}
    t_mdp = _median_of(lambda: evaluate_on_chair({"ASC": ctrl}, ["naughty"], mdp_step=True,
                                                 **loop_kw), repeat=3, number=1)
    t_chair = _median_of(lambda: evaluate_on_chair({"ASC": ctrl}, ["naughty"], **loop_kw),
                         repeat=3, number=1)
    steps = 200 * 600
    return [
        ("control: one ASC.command call (median of 7 x 2,000)", f"{t_one * 1e6:.1f} us"),
        ("control: one NA.command call (baseline: pass-through)", f"{t_na * 1e6:.2f} us"),
        ("control: ASC / NA per call", f"{t_one / t_na:.1f}x"),
        (f"control: ASC.command_many ({n_samples:,} samples)", f"{t_many * 1e3:.1f} ms"),
        ("control: vectorised throughput", f"{n_samples / t_many:.3g} samples/s"),
        ("control: MDP-step loop, 200 episodes x 60 s (baseline, median of 3)",
         f"{t_mdp * 1e3:.0f} ms"),
        ("control: chair loop 10 Hz + sensors + latency, 200 episodes x 60 s (median of 3)",
         f"{t_chair * 1e3:.0f} ms ({steps / t_chair:.3g} episode-steps/s)"),
        ("control: chair / MDP-step loop", f"{t_chair / t_mdp:.1f}x (5x the steps)"),
    ]
