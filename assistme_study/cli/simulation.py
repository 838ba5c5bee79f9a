"""``simulate`` and ``calibrate``: simulated studies, and a pool fitted to a real one."""

from __future__ import annotations

import contextlib
import sys

import click

from .guard import _handle_errors, _one_line, _visible_path
from .options import _Number


@contextlib.contextmanager
def _terminal_bar(length: int, label: str):
    """A click progress bar on stderr when it is a terminal: yields ``progress(done, total)``
    for the work (None otherwise), and closes the bar however the work ends."""
    if not sys.stderr.isatty():
        yield None
        return
    with click.progressbar(length=length, label=label, file=sys.stderr) as bar:
        def progress(done, total):
            bar.length = total
            bar.update(done - bar.pos)

        yield progress


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--out", "out", type=click.Path(file_okay=False), required=True,
              help="Folder to write (all or nothing): pool.toml, calibration.csv, "
                   "calibration.png.")
@click.option("--conditions", default="NA", show_default=True,
              help="Calibration conditions, comma-separated; the others are predicted.")
@click.option("--circuit", default="study", show_default=True,
              help="study, corridor or a circuit file (TOML/JSON).")
@click.option("--controller-set", "controller_set", type=click.Choice(["paper", "toolkit"]),
              default="paper", show_default=True, help="What the assisted conditions drive.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--budget", type=click.IntRange(min=1, max=1000), default=4, show_default=True,
              help="Most rounds of the response-surface search (each simulates 15 "
                   "candidates x --simulated participants).")
@click.option("--simulated", type=click.IntRange(min=4, max=100000), default=40,
              show_default=True, help="Simulated participants per candidate.")
@click.option("--bootstrap", type=click.IntRange(min=10, max=100000), default=100,
              show_default=True, help="Parametric bootstrap studies.")
@_handle_errors
def calibrate(files, out, conditions, circuit, controller_set, seed, budget, simulated,
              bootstrap) -> None:
    """Fit a simulated pool to the study in trial FILES; predict the other conditions.

    Writes OUT/pool.toml (for simulate --pool), OUT/calibration.csv and OUT/calibration.png.
    """
    from ..ingest import load_trials
    from ..sim.calibrate import calibrate_pool

    conds = [c.strip() for c in conditions.split(",") if c.strip()]
    table = load_trials(list(files))
    with _terminal_bar(1, "calibrating") as progress:
        res = calibrate_pool(table, conditions=conds, circuit=circuit,
                             controller_set=controller_set, seed=seed, budget=budget,
                             simulated=simulated, bootstrap=bootstrap, progress=progress)
    files_w = res.write(out)
    click.echo(f"wrote {', '.join(files_w)} to {_visible_path(out)}")
    for r in res.parameters.itertuples(index=False):
        click.echo(f"{r.parameter} = {r.estimate:.4g} (95 % {r.lo:.4g} to {r.hi:.4g})")
    for line in res.statements():
        click.echo(line)
    for note in res.notes:
        click.echo(_one_line(f"note: {note}"), err=True)


@click.command()
@click.option("--participants", type=_Number(1, 100_000, integer=True), default=20,
              show_default=True)
@click.option("--seed", type=_Number(0, integer=True), default=0, show_default=True)
@click.option("--pool", default="experienced", show_default=True,
              help="experienced, impaired or a pool file (TOML/JSON).")
@click.option("--circuit", default="study", show_default=True,
              help="study, corridor or a circuit file (TOML/JSON).")
@click.option("--rate", "rate", type=_Number(1, 1000, unit="Hz"), default=10.0,
              show_default=True, help="Control rate (Hz), in [1, 1000].")
@click.option("--latency", "latency", type=_Number(0, 10, unit="s"), default=0.1,
              show_default=True, help="Command latency (s), in [0, 10].")
@click.option("--controller-set", "controller_set", type=click.Choice(["paper", "toolkit"]),
              default=None, help="paper: the authors' deployed node + RB (default for the "
                                 "experienced pool); toolkit: today's ASC2D set.")
@click.option("--workers", type=_Number(1, 256, integer=True), default=None,
              help="Run on a local Dask cluster of N worker processes (needs [dask]); more "
                   "than the machine's cores are capped, with a note.")
@click.option("--scheduler", default=None, help="Run on an existing Dask cluster "
                                                "(tcp://HOST:PORT).")
@click.option("--chunk-size", "chunk_size", type=_Number(1, 100_000, integer=True), default=250,
              show_default=True, help="Participants per Dask task (with --workers/--scheduler).")
@click.option("--out", "out", type=click.Path(file_okay=False), required=True)
@_handle_errors
def simulate(participants, seed, pool, circuit, rate, latency, controller_set, workers,
             scheduler, chunk_size, out) -> None:
    """Simulated study: PARTICIPANTS drive the circuit under NA, RB and ASC.

    Writes OUT/trials.csv (long format), OUT/logs/<participant>.csv (per-sample logs),
    OUT/pool.json (the traits drawn) and OUT/contacts.csv, all or nothing.
    """
    from ..sim import simulate_study

    with _terminal_bar(participants * 3, "simulating") as progress:
        res = simulate_study(participants, seed=seed, pool=pool, circuit=circuit,
                             rate_hz=rate, latency_s=latency, progress=progress,
                             controller_set=controller_set, workers=workers,
                             scheduler=scheduler, chunk_size=chunk_size)
    files = res.write(out)
    click.echo(f"wrote {len(files)} files to {_visible_path(out)}")
    for note in res.notes:
        click.echo(_one_line(f"note: {note}"), err=True)
