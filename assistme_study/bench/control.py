"""Timings of the controllers, for ``make bench`` (no assertions here)."""

from __future__ import annotations

import time

import numpy as np

from ..control.boundary import PowerBoundary
from ..control.controllers import ASC, NA, Observation

__all__ = ["controller_bench", "certified_bench", "certified_section", "controller_section"]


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
        from ..control.boundary import asc_boundary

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
    from ..control.closedloop import evaluate_on_chair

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


def certified_bench(n_samples: int = 1_000_000, repeat: int = 5) -> list[tuple[str, str]]:
    """Issue 19's targets: certifying a boundary from cached maps (<= 1 s) and the certified
    controller's ``command_many`` within 2x of the paper variant's (measured in the same run).

    The maps are solved once first (so "from cached maps" is timed), the cache being the
    user's (or ``$ASSISTME_STUDY_CACHE``).
    """
    from ..control.boundary import asc_boundary
    from ..control.certificate import certify
    from ..control.maps import MapPair, converged_maps

    converged_maps("naughty")  # solve and cache once (not timed)
    paper_maps = MapPair.from_solver("naughty")

    def build_and_certify():
        b = asc_boundary(converged_maps("naughty"))
        return certify(ASC(b), margins=False, price=False)

    t_build = _median_of(lambda: asc_boundary(converged_maps("naughty")), repeat=3, number=1)
    t_cert = _median_of(build_and_certify, repeat=3, number=1)
    cert = build_and_certify()
    t_full = _median_of(lambda: certify(ASC(asc_boundary(converged_maps("naughty")))),
                        repeat=1, number=1)
    certified = ASC(asc_boundary(converged_maps("naughty")))
    paper = ASC(asc_boundary(paper_maps, variant="paper"))
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 2.9, n_samples)
    v = rng.uniform(-0.35, 0.53, n_samples)
    vd = rng.uniform(-0.36, 0.54, n_samples)
    wd = rng.uniform(-1.3, 1.3, n_samples)
    t_paper = _median_of(lambda: paper.command_many(s, v, vd, wd), repeat=repeat, number=1)
    t_cert_many = _median_of(lambda: certified.command_many(s, v, vd, wd), repeat=repeat,
                             number=1)
    return [
        ("certified: build the boundary from cached converged maps (median of 3)",
         f"{t_build * 1e3:.0f} ms"),
        ("certified: build + certify (worst case over every demand; median of 3; target <= 1 s)",
         f"{t_cert:.2f} s (worst contact {cert.worst_contact:.4f} m/s, "
         f"{cert.grid['cells']:,} cells)"),
        ("certified: certify with margins and price (once)", f"{t_full:.1f} s"),
        (f"paper variant: ASC.command_many ({n_samples:,} samples; baseline, median of "
         f"{repeat})", f"{t_paper * 1e3:.1f} ms"),
        (f"certified: ASC.command_many ({n_samples:,} samples, median of {repeat})",
         f"{t_cert_many * 1e3:.1f} ms"),
        ("certified / paper variant command_many (target <= 2x)",
         f"{t_cert_many / t_paper:.2f}x"),
    ]


def certified_section(ctx: dict) -> str:
    """The ``certified`` section of BENCHMARKS.md (issue 19)."""
    n = 100_000 if ctx.get("quick") else 1_000_000
    rows = certified_bench(n_samples=n)
    lines = ["## Certified controller (issue 19)", "",
             "Targets: certifying a boundary from cached maps <= 1 s; the certified "
             "controller's `command_many` at 10^6 samples within 2x of the paper variant's "
             "(same run).", "", "| measurement | value |", "|---|---|"]
    lines += [f"| {label} | {value} |" for label, value in rows]
    return "\n".join([*lines, ""])


def controller_section(ctx: dict) -> str:
    """Cost of the controllers' control law (issue 4 §7)."""
    from ..control import MapPair

    n = 100_000 if ctx.get("quick") else 1_000_000
    rows = controller_bench(n_samples=n, maps=MapPair.from_solver("naughty"))
    lines = ["## Controller (issue 4 §7)", "",
             "The ASC of the naughty child's maps (boundary table of the default threshold). "
             "Targets: one `command` call well under 1 ms (the deployed node runs at sensor "
             "rate on a Raspberry Pi 3B+); vectorised form >= 1e6 samples/s.", "",
             "| measurement | value |", "|---|---|"]
    lines += [f"| {label} | {value} |" for label, value in rows]
    return "\n".join([*lines, ""])
