"""``power``: how many participants the next study needs."""

from __future__ import annotations

import json
import sys

import click

from .guard import _handle_errors
from .options import _P_ADJUST, _parse_study
from .text import _text_width


@click.command()
@click.argument("files", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--participants", default="4,6,8,12,16,24,32", show_default=True,
              help="Sample sizes to try, comma-separated.")
@click.option("--studies", type=int, default=2000, show_default=True,
              help="Monte Carlo studies per sample size in the first round (sizes with at "
                   "most this many compositions are enumerated exactly).")
@click.option("--max-studies", "max_studies", type=int, default=None,
              help="Cap of the Monte Carlo rounds per size (default 100000): studies are "
                   "added until every interval is on one side of 80% and 90%.")
@click.option("--alpha", default="5", show_default=True,
              help="Seconds added per collision in s = t + alpha*c.")
@click.option("--metric", default="all", show_default=True,
              help="score, time, collisions (comma-separated) or all.")
@click.option("--test", "test", default="all", show_default=True,
              help="chi2, exact, iman-davenport, conover (comma-separated) or all.")
@click.option("--level", type=float, default=0.05, show_default=True,
              help="Significance level: a study rejects when p <= level.")
@click.option("--seed", type=int, default=1, show_default=True)
@click.option("--pool", default=None, help="Simulated pool: experienced, impaired or FILE.")
@click.option("--effect", default=None,
              help="An assumed effect instead of data: 'means=130,142,135 sd=12 "
                   "correlation=0.5 collisions=0.6,0.4,0.2' or 'kendall_w=0.3' (KEY=VALUE "
                   "items; see am.Effect).")
@click.option("--aggregate", default=None,
              help="Combine several trials per participant x condition of --from files "
                   "(as in analyse).")
@click.option("--conditions", default=None,
              help="Comma-separated condition order, e.g. NA,RB,ASC (default: order seen); "
                   "the labels of an --effect.")
@click.option("--pool-size", type=int, default=None,
              help="Participants simulated for --pool (per parameter draw; default 200); "
                   "studies resample them.")
@click.option("--pool-uncertainty", "pool_uncertainty",
              type=click.Choice(["calibration", "none"]), default=None,
              help="calibration (default for a calibrated --pool): draw the pool's "
                   "calibrated parameters --pool-draws times from the calibration's "
                   "uncertainty, one sweep per draw, power averaged over the draws; none: "
                   "keep them at their estimates.")
@click.option("--pool-draws", "pool_draws", type=int, default=None,
              help="Parameter draws of a calibrated --pool (default 10; each simulates "
                   "--pool-size participants).")
@click.option("--from", "from_", multiple=True, type=click.Path(dir_okay=False),
              help="Real study to resample (long, wide or log CSV); more files may follow "
                   "as arguments (--from data/*.csv).")
@click.option("--source-uncertainty", "source_uncertainty",
              type=click.Choice(["none", "bayesian-bootstrap"]), default=None,
              help="bayesian-bootstrap (default for --from): each study first draws random "
                   "weights over the source's participants; none: resample them as if they "
                   "were the population (default for --pool).")
@click.option("--method", "method", type=click.Choice(["auto", "exact", "monte-carlo"]),
              default="auto", show_default=True,
              help="Enumerate the compositions of a study exactly (auto: where cheaper than "
                   "the Monte Carlo run) or simulate.")
@click.option("--null", "null", is_flag=True,
              help="Make H0 true (labels permuted within blocks): report each test's size.")
@click.option("--p-adjust", "p_adjust", type=click.Choice(_P_ADJUST), default="none",
              show_default=True, help="Adjustment of the Conover pairwise p-values.")
@click.option("--pairs", default=None, help="Conover pairs, e.g. RB-ASC,NA-ASC (default all).")
@click.option("--format", "fmt", type=click.Choice(["text", "json"]), default="text",
              show_default=True)
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="Also write power.csv, min_n.csv and power.json into this folder "
                   "(and power_draws.csv for a calibrated --pool).")
@click.option("--workers", type=int, default=None,
              help="Run on a local Dask cluster of N worker processes (needs [dask]; at "
                   "most the machine's cores).")
@click.option("--scheduler", default=None, help="Run on an existing Dask cluster "
                                                "(tcp://HOST:PORT).")
@click.option("--cache", type=click.Path(file_okay=False), default=None,
              help="Folder of finished chunks: an interrupted sweep resumes (chunks that do "
                   "not verify are recomputed).")
@click.option("--chunk-size", type=int, default=250, show_default=True,
              help="Studies per chunk (part of the random streams).")
@click.option("--timeout", type=float, default=10.0, show_default=True,
              help="Seconds to wait for the Dask scheduler.")
@click.option("--quiet", "-q", is_flag=True, help="No progress on stderr.")
@_handle_errors
def power(files, participants, studies, max_studies, alpha, metric, test, level, seed, pool,
          effect, aggregate, conditions, pool_size, pool_uncertainty, pool_draws, from_,
          source_uncertainty, method, null, p_adjust, pairs, fmt, out, workers, scheduler,
          cache, chunk_size, timeout, quiet) -> None:
    """Power (or size, with --null): how many participants the next study needs."""
    from ..planning import power as run

    sizes = _sample_sizes(participants)
    a, agg, conds, _ = _parse_study(alpha, aggregate, conditions, "0")
    paths = [*from_, *files]
    _check_source(files, from_, paths, pool, effect, aggregate, conditions,
                  {"--pool-size": pool_size, "--pool-draws": pool_draws,
                   "--pool-uncertainty": pool_uncertainty})
    pool_size = 200 if pool_size is None else pool_size
    pool_draws = 10 if pool_draws is None else pool_draws
    if workers is not None or scheduler:
        _check_dask()
    if out and cache:
        _separate_folders(cache, out)
    pair_list = [p.strip() for p in pairs.split(",") if p.strip()] if pairs else None
    tty = sys.stderr.isatty()
    bar = _progress_bar() if tty and not quiet else None
    log = None if quiet or tty else (lambda m: click.echo(m, err=True))
    try:
        source, eff = _load_source(paths, effect, agg, conds)
        res = run(source, pool=pool, effect=eff, pool_size=pool_size, participants=sizes,
                  studies=studies, max_studies=max_studies, alpha=a, metrics=metric,
                  tests=test, level=level, seed=seed, null=null, p_adjust=p_adjust,
                  pairs=pair_list, source_uncertainty=source_uncertainty, method=method,
                  workers=workers, scheduler=scheduler, cache=cache, chunk_size=chunk_size,
                  timeout=timeout, progress=bar, log=log, pool_uncertainty=pool_uncertainty,
                  pool_draws=pool_draws)
    finally:
        if bar is not None:
            bar.close()
    doc = res.to_dict()
    if fmt == "json":  # rendered before anything is written: a failure writes nothing
        text = json.dumps(doc, indent=2, allow_nan=False)
    else:
        from ..planning import format_text

        text = format_text(res, width=_text_width())
    if out:
        _write_power(out, res, doc, paths, pool, cache)
    click.echo(text)


def _sample_sizes(participants: str) -> list[int]:
    """``--participants``: the comma-separated sample sizes, as whole numbers."""
    from ..errors import ParameterError

    sizes = []
    for part in participants.split(","):
        part = part.strip()
        try:
            sizes.append(int(part))
        except ValueError:
            raise ParameterError(f"participants must be comma-separated whole numbers from 2 "
                                 f"to 10,000, "
                                 f"got {participants!r}") from None
    return sizes


def _check_source(files, from_, paths, pool, effect, aggregate, conditions,
                  pool_options: dict) -> None:
    """Exactly one source of studies (``--from FILES``, ``--pool`` or ``--effect``), and no
    option of another source given with it (refused, not ignored)."""
    from ..errors import ParameterError

    if files and not from_:
        raise ParameterError("study files given without --from (write --from FILES)")
    given = [name for name, v in (("--from FILES", paths), ("--pool", pool),
                                  ("--effect", effect)) if v]
    if len(given) > 1:
        raise ParameterError(f"give one of --from FILES, --pool or --effect, not "
                             f"{' and '.join(given)}")
    if not given:
        raise ParameterError("give --from FILES (resample a real study), --pool NAME|FILE "
                             "(simulated participants) or --effect 'KEY=VALUE ...' (an "
                             "assumed effect)")
    # options of one source given with another are refused, not ignored
    if aggregate is not None and not paths:
        raise ParameterError(f"--aggregate combines the trials of --from FILES; "
                             f"{given[0].split()[0]} has none")
    if conditions is not None and pool:
        raise ParameterError("--conditions orders the conditions of --from FILES or names "
                             "those of --effect; a --pool's conditions are its controllers'")
    for opt, v in pool_options.items():
        if v is not None and not pool:
            raise ParameterError(f"{opt} applies to --pool (simulated participants); "
                                 f"{given[0].split()[0]} simulates none")


def _check_dask() -> None:
    """``--workers``/``--scheduler`` refused where Dask is not installed."""
    from .._dask import dask_available
    from ..errors import ParameterError

    if not dask_available():
        raise ParameterError("--workers/--scheduler need Dask, which is not installed: "
                             "pip install 'assistme_study[dask]'")


def _load_source(paths, effect, agg, conds):
    """(the trial table of ``--from FILES`` or None, the parsed ``--effect`` or None)."""
    source = eff = None
    if paths:
        from ..ingest import load_trials

        source = load_trials(paths, aggregate=agg, conditions=conds)
    elif effect:
        from ..planning import Effect

        eff = Effect.parse(effect, conditions=conds)
    return source, eff


def _write_power(out, res, doc, paths, pool, cache) -> None:
    """OUT/power.csv, min_n.csv, power.json (and power_draws.csv for a calibrated pool), all
    or nothing; every input protected: trial files, a pool file, the chunk cache (a folder)."""
    import os

    from .._io import output_dir, write_csv, write_text

    inputs = [*paths, *[p for p in (pool, cache) if p and os.path.exists(p)]]
    with output_dir(out, kind="power", inputs=inputs) as stage:
        write_csv(stage / "power.csv", res.rows)
        write_csv(stage / "min_n.csv", res.min_n)
        if res.draw_rows is not None:   # a calibrated pool: each draw's power
            write_csv(stage / "power_draws.csv", res.draw_rows)
        write_text(stage / "power.json", json.dumps(doc, indent=2, allow_nan=False) + "\n")


def _separate_folders(cache, out) -> None:
    """Refuse a chunk cache that is the output folder, inside it or around it, before any
    work (whether or not the cache exists yet: an exact run writes no chunk, a later Monte
    Carlo run would write chunks into a folder whose files the output manifest manages)."""
    import os

    from ..errors import ParameterError

    c, o = os.path.realpath(cache), os.path.realpath(out)
    if c == o or any(a.startswith(b.rstrip(os.sep) + os.sep) for a, b in ((c, o), (o, c))):
        raise ParameterError(f"--cache {cache}: an input folder of this run, and the output "
                             f"folder {out} {'is' if c == o else 'overlaps'} it; give the "
                             f"cache and --out separate folders")


class _progress_bar:  # noqa: N801 - used like a function
    """A one-line progress bar on stderr (only when stderr is a terminal)."""

    def __init__(self) -> None:
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        width = 30
        filled = width * done // max(total, 1)
        click.echo(f"\r  chunks [{'#' * filled}{'.' * (width - filled)}] {done}/{total}",
                   err=True, nl=False)
        self.shown = True

    def close(self) -> None:
        if self.shown:
            click.echo("", err=True)
