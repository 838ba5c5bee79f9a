"""``analyse`` and ``report``: a study's analysis, printed or written as a report."""

from __future__ import annotations

import json
import warnings

import click

from .guard import _handle_errors, _visible_path
from .options import _parse_seed, _parse_study, study_options
from .text import _order_tables, _print_text, _sensitivity_notes


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@study_options
@click.option("--format", "fmt", type=click.Choice(["text", "markdown", "json"]),
              default="text", show_default=True)
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="Also write one CSV per table into this folder.")
@_handle_errors
def analyse(files, alpha, metric, p_adjust, strict, aggregate, conditions, outlier_rule,
            sensitivity, seed, posthoc, fmt, out) -> None:
    """Friedman + pairwise analysis of trial FILES (long, wide or log CSV)."""
    from ..analysis import alpha_sensitivity
    from ..analysis import analyse as run
    from ..ingest import load_trials

    a, agg, conds, alphas = _parse_study(alpha, aggregate, conditions, sensitivity)
    seed = _parse_seed(seed)
    trials = load_trials(list(files), aggregate=agg, conditions=conds)
    if len(trials.conditions) < 2:
        from ..errors import DataError

        raise DataError(f"{', '.join(files)}: only one condition "
                        f"({', '.join(trials.conditions)}); the analysis compares at least 2")
    res = run(trials, alpha=a, metrics=metric, p_adjust=p_adjust, strict=strict,
              outlier_rule=outlier_rule, seed=seed, posthoc=posthoc,
              sensitivity="auto" if alphas == "auto" else None)
    sens = res.sensitivity
    if sens is None and (fmt != "json" or out):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # already reported once by the main analysis
            sens = alpha_sensitivity(trials, alphas, p_adjust=p_adjust, strict=strict,
                                     seed=seed, posthoc=posthoc)
    # everything is computed: only now write
    if out:
        from .._io import output_dir, write_csv

        with output_dir(out, kind="analyse", inputs=files) as stage:
            for name, frame in {**res.tables(), "alpha_sensitivity": sens}.items():
                write_csv(stage / f"{name}.csv", frame)
    if fmt == "json":
        from ..report.apa import add_apa
        from ..report.tables import add_notes

        click.echo(json.dumps(add_notes(add_apa(res.to_dict(), res), res), indent=2,
                              allow_nan=False))
    elif fmt == "markdown":
        from ..report.apa import apa_lines
        from ..report.tables import analysis_markdown, markdown_table, md_inline, md_notes

        click.echo(analysis_markdown(res))
        click.echo("\n".join(["", "## Sensitivity to alpha", "", markdown_table(sens), "",
                              *md_notes(_sensitivity_notes(sens))]).rstrip("\n"))
        for title, table, notes in _order_tables(res):
            click.echo("\n".join(["", f"## {md_inline(title)}", "", markdown_table(table), "",
                                  *md_notes(notes)]).rstrip("\n"))
        for title, lines in apa_lines(res):
            click.echo(f"\n## {md_inline(title)}\n\n"
                       + "\n".join(f"- {md_inline(x)}" for x in lines))
    else:
        _print_text(res, sens)


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@study_options
@click.option("--out", "out", type=click.Path(file_okay=False), required=True,
              help="Folder to write (all or nothing): report.md, report.html, report.json, "
                   "tables/, figures/.")
@click.option("--sections", default="study", show_default=True,
              help="Comma-separated sections: study, maps, controller, simulation, power; "
                   "or all (every installed section).")
@click.option("--compare", "compare", type=click.Choice(["paper"]), multiple=True,
              help="Also compare with the reference paper's printed numbers.")
@click.option("--quiet", "-q", is_flag=True, help="No progress lines on stderr.")
@_handle_errors
def report(files, alpha, metric, p_adjust, strict, aggregate, conditions, outlier_rule,
           sensitivity, seed, posthoc, out, sections, compare, quiet) -> None:
    """Report of the study in trial FILES: computed statements, tables, figures (md + html)."""
    from ..report.build import build_report

    a, agg, conds, alphas = _parse_study(alpha, aggregate, conditions, sensitivity)
    seed = _parse_seed(seed)
    names = [x.strip() for x in sections.split(",") if x.strip()]
    ctx = build_report(list(files), out, sections=names, compare=compare, alpha=a,
                       alphas=alphas, metrics=metric, p_adjust=p_adjust, strict=strict,
                       aggregate=agg, conditions=conds, outlier_rule=outlier_rule, seed=seed,
                       posthoc=posthoc,
                       progress=None if quiet else lambda m: click.echo(m, err=True))
    nt, nf = len(ctx.tables), len(ctx.figures)
    click.echo(f"wrote {nt} table{'s' * (nt != 1)}, {nf} figure{'s' * (nf != 1)}, report.md, "
               f"report.html and report.json to {_visible_path(out)}")
