"""``solve`` and ``controller``: the cost maps and the controller built from them."""

from __future__ import annotations

import sys

import click

from .guard import _handle_errors, _one_line, _visible_path
from .options import _Number


@click.command()
@click.option("--driver", type=click.Choice(["expert", "naughty", "blind", "all"]),
              default="all", show_default=True)
@click.option("--penalty/--no-penalty", "penalty", default=None,
              help="Solve with (or without) the boundary penalty; default both.")
@click.option("--both", is_flag=True, help="Solve with and without the penalty (default).")
@click.option("--beta", type=_Number(1e-6, 1e6), default=10.0, show_default=True,
              help="Penalty factor on the unsafe stage cost, in [1e-6, 1e6].")
@click.option("--refine", type=_Number(1, 100, integer=True), default=1, show_default=True,
              help="Grid refinement factor r (divides the control step), in [1, 100].")
@click.option("--method", type=click.Choice(["policy", "value"]), default="policy",
              show_default=True)
@click.option("--terminal", type=click.Choice(["cell", "physical"]), default="cell",
              show_default=True, help="Terminal set: the single grid cell (paper) or a set "
                                      "of fixed physical size (refined grids, same problem).")
@click.option("--refine-support", is_flag=True,
              help="Refine the drivers' demand distributions along with the grid.")
@click.option("--backend", type=click.Choice(["auto", "c", "numpy"]), default="auto",
              show_default=True, help="Compiled kernels (c), the NumPy reference, or c when "
                                      "installed (auto). Same maps.")
@click.option("--csv/--no-csv", "csv", default=True, show_default=True,
              help="Also write each map as CSV (the .npz holds the same values exactly).")
@click.option("--out", "out", type=click.Path(file_okay=False), required=True)
@_handle_errors
def solve(driver, penalty, both, beta, refine, method, terminal, refine_support, backend,
          csv, out) -> None:
    """Cost maps (expected time to a safe stop) and optimal policies by policy iteration.

    Writes one .npz (and .csv) per map and summary.csv into OUT, all or nothing; the run
    times are printed, not written, so the same command writes the same bytes.
    """
    from ..solver import write_maps
    from ..solver._fast import describe

    if both and penalty is not None:
        from ..errors import ParameterError

        raise ParameterError(f"--both and --{'' if penalty else 'no-'}penalty exclude each "
                             f"other")
    drivers = ["expert", "naughty", "blind"] if driver == "all" else [driver]
    penalties = [False, True] if (both or penalty is None) else [penalty]
    progress = bar = None
    if sys.stderr.isatty():  # a bar over the maps, with the map being solved as its label
        bar = click.progressbar(length=len(drivers) * len(penalties), label="solving",
                                file=sys.stderr, show_pos=True)
        bar.__enter__()

        def progress(msg: str) -> None:
            if " solving " in msg:
                bar.label = msg.split("] ", 1)[-1].rstrip(" .")
                bar.render_progress()
            else:
                bar.update(1)
    from ..solver.costmap import UnconvergedMapsError

    try:
        summary = write_maps(out, drivers=drivers, penalties=penalties, beta=beta,
                             refine=refine, method=method, progress=progress,
                             terminal=terminal, refine_support=refine_support,
                             backend=backend, csv=csv)
    except UnconvergedMapsError as exc:     # worded with the command's options
        raise UnconvergedMapsError(exc.maps, cli=True) from None
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    from ..report.tables import markdown_table

    click.echo(markdown_table(summary))
    kinds = ".npz and .csv" if csv else ".npz"
    click.echo(f"\nwrote {len(summary)} maps ({kinds}) and summary.csv to {_visible_path(out)} "
               f"(solver: {describe(backend)}; seconds: run time, not written)")


@click.command()
@click.option("--driver", type=click.Choice(["expert", "naughty", "blind"]),
              default="naughty", show_default=True)
@click.option("--threshold", type=_Number(0, open_lo=True, unit="s"), default=None,
              help="Threshold tau (s) on the driver's no-penalty map (default: toolkit: A "
                   "where a chair at top speed must start braking; paper: 7).")
@click.option("--beta", type=_Number(1, 1e6, open_lo=True), default=10.0, show_default=True,
              help="Penalty factor of the penalty map (safety areas), in (1, 1e6].")
@click.option("--delta", type=_Number(0, open_lo=True, unit="s"), default=None,
              help="Safety-area criterion (s above the plateau); default (beta-1)*dt/2.")
@click.option("--gate", type=click.Choice(["state", "demand"]), default="state",
              show_default=True, help="Reduce when speed and demand exceed the boundary "
                                      "(state, the paper's law) or when the demand does.")
@click.option("--fallback", type=click.Choice(["creep", "passthrough"]), default="creep",
              show_default=True, help="Without any valid range reading.")
@click.option("--foot", type=click.Choice(["quadratic", "linear", "braking", "none"]),
              default=None, help="Cap of the map boundary near the obstacle "
                                 "(default: the evidence-based default, quadratic).")
@click.option("--refine", type=_Number(1, 100, integer=True), default=None,
              help="Build the ASC from maps solved on a grid refined r times (default: "
                   "toolkit 8, the converged maps, cached; paper 1).")
@click.option("--variant", type=click.Choice(["toolkit", "paper"]), default="toolkit",
              show_default=True, help="toolkit: certified boundary and law; paper: the "
                                      "paper's construction (tau 7, quadratic foot).")
@click.option("--certify", "certify_", is_flag=True,
              help="Compute the certificate (worst case over every demand, margins, price), "
                   "print it and write certificate.json.")
@click.option("--profile", type=click.Choice(["paper", "deployed"]), default="paper",
              show_default=True, help="Drive profile: the paper's 0.536 m/s or the authors' "
                                      "deployed 0.715 m/s.")
@click.option("--rate", "rate", type=_Number(0, 1000, open_lo=True, unit="Hz"), default=10.0,
              show_default=True, help="Control rate (Hz) the boundary is certified for.")
@click.option("--latency", "latency", type=_Number(0, 10, unit="s"), default=0.1,
              show_default=True, help="Command latency (s) the boundary is certified for.")
@click.option("--contact-limit", "contact_limit", type=_Number(0, 1, open_lo=True,
              open_hi=True, unit="m/s"), default=0.02, show_default=True,
              help="Contact-speed limit (m/s).")
@click.option("--speed-tol", "speed_tol", type=_Number(0, unit="m/s"), default=None,
              help="Tolerance (m/s) of 'speed above the boundary'; default: the default "
                   "speed sensor's (half a count step + 2 noise sd).")
@click.option("--evaluate", type=_Number(0, 1_000_000, integer=True), default=0,
              show_default=True,
              help="Episodes per driver of the chair-like closed loop (10 Hz, sensors, "
                   "latency) to run on the exported ASC; writes evaluation.csv. 0 = off.")
@click.option("--seed", type=_Number(0, integer=True), default=0, show_default=True,
              help="Seed of --evaluate (a whole number >= 0).")
@click.option("--out", "out", type=click.Path(file_okay=False), required=True)
@_handle_errors
def controller(driver, threshold, beta, delta, gate, fallback, foot, refine, variant, certify_,
               profile, rate, latency, contact_limit, speed_tol, evaluate, seed, out) -> None:
    """ASC boundary lookup table (CSV), C header and controller JSON for an embedded node."""
    from ..control import ControlTiming, LimiterParams, SpeedSensor, write_controller

    tol = SpeedSensor().tolerance if speed_tol is None else speed_tol
    params = LimiterParams(gate=gate, fallback=fallback, speed_tol=tol)
    from ..errors import ParameterError

    if evaluate < 0:
        raise ParameterError(f"--evaluate must be >= 0 episodes, got {evaluate}")
    if refine is not None and refine < 1:
        raise ParameterError(f"--refine must be an integer >= 1, got {refine}")
    timing = ControlTiming(rate_hz=rate, latency_s=latency)
    written = write_controller(out, driver=driver, threshold=threshold, beta=beta,
                               delta=delta, params=params, foot=foot, refine=refine,
                               evaluate=evaluate, seed=seed, variant=variant,
                               profile=profile, timing=timing, contact_limit=contact_limit,
                               certify=certify_)
    for note in written["notes"]:
        click.echo(_one_line(f"note: {note}"), err=True)
    if "certified" in written:
        for line in written["certified"].lines():
            click.echo(line)
    for key in ("csv", "header", "json", "certificate", "evaluation_csv"):
        if key in written:
            click.echo(f"wrote {_visible_path(written[key])}")
    if "evaluation" in written:
        from ..report.tables import markdown_table

        ev = written["evaluation"]
        click.echo(markdown_table(ev[["driver", "controller", "hit_rate_0.02", "hit_rate_0.05",
                                      "hit_rate_0.1", "impact_p90_mps", "mean_time_to_stop_s",
                                      "mean_reduced_distance_m", "mean_reduced_share"]]))
    summary = written["summary"]
    click.echo(", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                         for k, v in summary.items()))
