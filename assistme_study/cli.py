"""Command line: ``assistme-study analyse|solve|controller|report``.

A thin front end over the functions a notebook calls. Heavy libraries are imported inside the
commands, so ``assistme-study --help`` starts instantly. Bad input (a malformed file, an
impossible parameter) prints one ``error: ...`` line to stderr and exits with code 2, without
a traceback and without writing anything.
"""

from __future__ import annotations

import functools
import json
import math
import sys
import warnings

import click

from . import __version__
from .errors import AssistmeError

__all__ = ["main", "cli"]

_P_ADJUST = ("none", "holm", "bonferroni", "fdr_bh", "single-step")


class _PipeClosed(Exception):
    """stdout's reader went away (``assistme-study analyse ... | head``): not an error."""


def _handle_errors(fn):
    """Turn AssistmeError into one stderr line and exit 2; print our warnings as one line."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from .errors import AssistmeWarning

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", AssistmeWarning)
            try:
                result = fn(*args, **kwargs)
            except BrokenPipeError:  # the reader went away (``| head``): quiet, in main();
                raise _PipeClosed from None  # not an OSError, which Click turns into exit 1
            except KeyboardInterrupt:  # before Click's handler, which prints a blank line
                click.echo("error: interrupted", err=True)
                sys.exit(130)
            except AssistmeError as exc:  # one line: the run's warnings are moot
                click.echo(f"error: {exc}", err=True)
                sys.exit(2)
            except OSError as exc:  # an output folder that cannot be written
                where = exc.filename or kwargs.get("out") or "output"
                click.echo(f"error: cannot write {where}: {exc.strerror or exc}", err=True)
                sys.exit(2)
        _flush_warnings(caught)
        return result

    return wrapper


def _flush_warnings(caught) -> None:
    for w in caught:
        click.echo(f"warning: {w.message}", err=True)


def _floats(text: str, name: str) -> list[float]:
    from .errors import ParameterError

    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ParameterError(f"{name} must be comma-separated numbers, got {text!r}") from None


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="assistme-study")
def cli() -> None:
    """Analyse, model and plan assist-as-needed wheelchair-control studies.

    \b
    assistme-study analyse data/paper_trials_long.csv --alpha 5
    assistme-study solve --driver all --both --out maps/
    assistme-study controller --driver naughty --threshold 4 --out ctl/
    """


#: The options that describe a study's analysis; ``analyse`` and ``report`` share them.
_STUDY_OPTIONS = [
    click.option("--alpha", default="5", show_default=True,
                 help="Seconds added per collision in s = t + alpha*c."),
    click.option("--metric", type=click.Choice(["score", "time", "collisions", "all"]),
                 default="all", show_default=True),
    click.option("--p-adjust", "p_adjust", type=click.Choice(_P_ADJUST), default="none",
                 show_default=True, help="Multiple-comparison adjustment of the pairwise tests."),
    click.option("--strict", is_flag=True, help="Make incomplete blocks an error."),
    click.option("--aggregate", default=None,
                 help="Combine several trials per participant x condition: mean, median, sum, "
                      "min, max, first, last; or time=mean,collisions=sum."),
    click.option("--conditions", default=None,
                 help="Comma-separated condition order, e.g. NA,RB,ASC (default: order seen)."),
    click.option("--outliers", "outlier_rule", type=click.Choice(["tukey", "quantile"]),
                 default="tukey", show_default=True, help="Boxplot fences for outliers."),
    click.option("--sensitivity", default="0,5,10", show_default=True,
                 help="Alphas of the sensitivity table (text/markdown output and --out)."),
    click.option("--seed", type=int, default=0, show_default=True,
                 help="Seed of Monte Carlo permutation p-values (large designs only)."),
]


def study_options(fn):
    """Add the study options (``_STUDY_OPTIONS``) to a command."""
    for option in reversed(_STUDY_OPTIONS):
        fn = option(fn)
    return fn


def _parse_study(alpha: str, aggregate: str | None, conditions: str | None,
                 sensitivity: str) -> tuple[float, object, list[str] | None, list[float]]:
    """Turn the study options' text into (alpha, aggregate, conditions, sensitivity alphas)."""
    from .errors import ParameterError

    try:
        a = float(alpha)
    except ValueError:
        raise ParameterError(f"alpha must be a number >= 0, got {alpha!r}") from None
    agg = aggregate
    if aggregate and "=" in aggregate:
        agg = {}
        for part in aggregate.split(","):
            key, _, how = part.partition("=")
            key = {"time": "time_s"}.get(key.strip(), key.strip())
            agg[key] = how.strip()
    conds = [c.strip() for c in conditions.split(",")] if conditions else None
    alphas = _floats(sensitivity, "--sensitivity")
    if not alphas:
        raise ParameterError(f"--sensitivity needs at least one alpha, got {sensitivity!r}")
    for x in alphas:
        if not (math.isfinite(x) and x >= 0):
            raise ParameterError(f"--sensitivity: values must be finite numbers >= 0, "
                                 f"got {x:g} in {sensitivity!r}")
    return a, agg, conds, alphas


@cli.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@study_options
@click.option("--format", "fmt", type=click.Choice(["text", "markdown", "json"]),
              default="text", show_default=True)
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="Also write one CSV per table into this folder.")
@_handle_errors
def analyse(files, alpha, metric, p_adjust, strict, aggregate, conditions, outlier_rule,
            sensitivity, seed, fmt, out) -> None:
    """Friedman + Durbin-Conover analysis of trial FILES (long, wide or log CSV)."""
    from .analysis import alpha_sensitivity
    from .analysis import analyse as run
    from .ingest import load_trials

    a, agg, conds, alphas = _parse_study(alpha, aggregate, conditions, sensitivity)
    trials = load_trials(list(files), aggregate=agg, conditions=conds)
    if len(trials.conditions) < 2:
        from .errors import DataError

        raise DataError(f"{', '.join(files)}: only one condition "
                        f"({', '.join(trials.conditions)}); the analysis compares at least 2")
    res = run(trials, alpha=a, metrics=metric, p_adjust=p_adjust, strict=strict,
              outlier_rule=outlier_rule, seed=seed)
    sens = None
    if fmt != "json" or out:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # already reported once by the main analysis
            sens = alpha_sensitivity(trials, alphas, p_adjust=p_adjust, strict=strict,
                                     seed=seed)
    # everything is computed: only now write
    if out:
        from ._io import output_dir, write_csv

        with output_dir(out) as stage:
            for name, frame in {**res.tables(), "alpha_sensitivity": sens}.items():
                write_csv(stage / f"{name}.csv", frame)
    if fmt == "json":
        click.echo(json.dumps(res.to_dict(), indent=2, allow_nan=False))
    elif fmt == "markdown":
        from .report.tables import analysis_markdown, markdown_table

        click.echo(analysis_markdown(res))
        click.echo("\n## Sensitivity to alpha\n\n" + markdown_table(sens))
    else:
        _print_text(res, sens)


def _print_text(res, sens) -> None:
    from rich.console import Console
    from rich.table import Table

    from .report.tables import analysis_text_tables, fmt

    class _Console(Console):
        def on_broken_pipe(self) -> None:  # rich exits with 1; a closed pipe is no error
            self.quiet = True
            raise _PipeClosed

    from rich.text import Text

    # labels and notes come from the data: printed literally (a label '[/x]' or '[bold]B'
    # is text, not console markup), so every string goes in as a Text
    console = _Console(width=None if sys.stdout.isatty() else 140, highlight=False,
                       soft_wrap=False)
    head = Text("Study analysis", style="bold")
    head.append(f": alpha = {fmt(res.alpha)} s per collision; conditions "
                f"{', '.join(res.conditions)}; {len(res.participants)} participants")
    console.print(head)
    if res.dropped_participants:
        console.print(Text(f"dropped (incomplete blocks): "
                           f"{', '.join(res.dropped_participants)}"))
    sections = [*analysis_text_tables(res), ("score: sensitivity to alpha", sens, [])]
    for title, frame, notes in sections:
        table = Table(title=Text(title), title_justify="left", show_edge=False,
                      pad_edge=False)
        for col in frame.columns:
            table.add_column(Text(str(col)), justify="left" if col in (
                "condition", "a", "b", "exact_method") else "right")
        for row in frame.to_dict(orient="records"):
            table.add_row(*[Text(fmt(row[c], c, row=row)) for c in frame.columns])
        console.print()
        console.print(table)
        for n in notes:
            console.print(Text(f"  note: {n}"))


@cli.command()
@click.option("--driver", type=click.Choice(["expert", "naughty", "blind", "all"]),
              default="all", show_default=True)
@click.option("--penalty/--no-penalty", "penalty", default=None,
              help="Solve with (or without) the boundary penalty; default both.")
@click.option("--both", is_flag=True, help="Solve with and without the penalty (default).")
@click.option("--beta", type=float, default=10.0, show_default=True,
              help="Penalty factor on the unsafe stage cost.")
@click.option("--refine", type=int, default=1, show_default=True,
              help="Grid refinement factor r (divides the control step).")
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
    from .solver import write_maps
    from .solver._fast import describe

    if both and penalty is not None:
        from .errors import ParameterError

        raise ParameterError(f"--both and --{'' if penalty else 'no-'}penalty exclude each "
                             f"other")
    drivers = ["expert", "naughty", "blind"] if driver == "all" else [driver]
    penalties = [False, True] if (both or penalty is None) else [penalty]
    progress = None
    if sys.stderr.isatty():
        def progress(msg: str) -> None:
            click.echo(f"  {msg}", err=True)
    summary = write_maps(out, drivers=drivers, penalties=penalties, beta=beta, refine=refine,
                         method=method, progress=progress, terminal=terminal,
                         refine_support=refine_support, backend=backend, csv=csv)
    from .report.tables import markdown_table

    click.echo(markdown_table(summary))
    kinds = ".npz and .csv" if csv else ".npz"
    click.echo(f"\nwrote {len(summary)} maps ({kinds}) and summary.csv to {out} "
               f"(solver: {describe(backend)}; seconds: run time, not written)")


@cli.command()
@click.option("--driver", type=click.Choice(["expert", "naughty", "blind"]),
              default="naughty", show_default=True)
@click.option("--threshold", type=float, default=7.0, show_default=True,
              help="Threshold tau (s) on the driver's no-penalty map.")
@click.option("--beta", type=float, default=10.0, show_default=True,
              help="Penalty factor of the penalty map (safety areas).")
@click.option("--delta", type=float, default=None,
              help="Safety-area criterion (s above the plateau); default (beta-1)*dt/2.")
@click.option("--gate", type=click.Choice(["state", "demand"]), default="state",
              show_default=True, help="Reduce when speed and demand exceed the boundary "
                                      "(state, the paper's law) or when the demand does.")
@click.option("--fallback", type=click.Choice(["creep", "passthrough"]), default="creep",
              show_default=True, help="Without any valid range reading.")
@click.option("--out", "out", type=click.Path(file_okay=False), required=True)
@_handle_errors
def controller(driver, threshold, beta, delta, gate, fallback, out) -> None:
    """ASC boundary lookup table (CSV), C header and controller JSON for an embedded node."""
    from .control import LimiterParams, write_controller

    params = LimiterParams(gate=gate, fallback=fallback)
    written = write_controller(out, driver=driver, threshold=threshold, beta=beta,
                               delta=delta, params=params)
    for key in ("csv", "header", "json"):
        click.echo(f"wrote {written[key]}")
    summary = written["summary"]
    click.echo(", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                         for k, v in summary.items()))


@cli.command()
@click.option("--data", default="data", show_default=True, type=click.Path(file_okay=False))
@click.option("--out", default="reports", show_default=True, type=click.Path(file_okay=False))
@click.option("--alpha", type=float, default=5.0, show_default=True)
def report(data, out, alpha) -> None:
    """Regenerate the report (tables, figures, report.md/.html) from DATA."""
    from .report.build import main as build_main

    sys.exit(build_main(["--data", data, "--out", out, "--alpha", str(alpha)]))


def main(argv=None) -> None:
    """Console-script entry point.

    Every error is one ``error: ...`` line on stderr with exit code 2, Click's own usage
    errors included; ``--help`` and ``--version`` print as usual. A closed pipe
    (``assistme-study analyse ... | head``) ends the program quietly.
    """
    try:
        code = cli.main(args=argv, prog_name="assistme-study", standalone_mode=False)
    except click.UsageError as exc:
        where = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
        click.echo(f"error: {exc.format_message()}{where}", err=True)
        sys.exit(2)
    except click.ClickException as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(2)
    except click.Abort:
        click.echo("error: interrupted", err=True)
        sys.exit(130)
    except (_PipeClosed, BrokenPipeError):
        _quiet_stdout()
        sys.exit(0)
    if isinstance(code, int) and code:
        sys.exit(code)


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush does not fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":  # pragma: no cover
    main()
