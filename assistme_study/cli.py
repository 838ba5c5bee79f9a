"""Command line: ``assistme-study analyse|solve|controller|simulate|report``.

A thin front end over the functions a notebook calls. Heavy libraries are imported inside the
commands, so ``assistme-study --help`` starts instantly. Bad input (a malformed file, an
impossible parameter) prints one ``error: ...`` line to stderr and exits with code 2, without
a traceback and without writing anything.
"""

from __future__ import annotations

import functools
import json
import math
import signal
import sys
import warnings

import click

from ._version import __version__
from .errors import AssistmeError

__all__ = ["main", "cli"]

_P_ADJUST = ("none", "holm", "bonferroni", "fdr_bh", "single-step")


class _PipeClosed(Exception):
    """stdout's reader went away (``assistme-study analyse ... | head``): not an error."""


class _StdoutFailed(Exception):
    """Writing the standard output failed (a full disk behind ``> file``, a closed stdout):
    not an OSError, so it is never taken for a failure to write the output folder."""

    def __init__(self, exc: OSError):
        super().__init__(exc.strerror or str(exc))
        self.strerror = exc.strerror or str(exc)


class _GuardedStdout:
    """``sys.stdout`` as the command line sees it: a failure to write it (other than a closed
    pipe, which ends the program quietly) is a :class:`_StdoutFailed`."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise _StdoutFailed(exc) from None

    def flush(self):
        try:
            return self._stream.flush()
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise _StdoutFailed(exc) from None

    def __getattr__(self, name):
        return getattr(self._stream, name)


class _ClosedStream:
    """Stands in for a standard stream the program was started without (``>&-``): not a
    terminal; writing to it fails as writing to a closed descriptor does."""

    encoding = "utf-8"
    errors = "strict"

    def isatty(self) -> bool:
        return False

    def write(self, text):
        if not isinstance(text, str):
            raise TypeError("write() argument must be str")
        if text:
            import errno

            raise OSError(errno.EBADF, "Bad file descriptor (it was closed)")
        return 0

    def flush(self) -> None:
        pass

    def fileno(self) -> int:
        import io

        raise io.UnsupportedOperation("fileno")


class _DiscardStream(_ClosedStream):
    """Stands in for a closed stderr: what is written there is lost (the exit code stays)."""

    def write(self, text):
        return len(text)


def _one_line(text: str) -> str:
    """A message as one line: a newline or a control character in it (a file name, a label)
    written out as ``visible`` does."""
    from ._text import visible

    return visible(text)


class _Signalled(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised where the program is, so that every clean-up that runs for
    Ctrl-C runs for them too (an output folder's staging is removed, the folder left as it
    was); the program then exits with 128 + the signal's number."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum
        self.line = {signal.SIGTERM: "error: terminated (SIGTERM)",
                     signal.SIGHUP: "error: hung up (SIGHUP)"}.get(signum, "error: interrupted")


def _raise_signalled(signum, frame) -> None:
    for sig in (signal.SIGTERM, signal.SIGHUP):  # once: a second one must not cut clean-up
        signal.signal(sig, signal.SIG_IGN)
    raise _Signalled(signum)


#: ``_io.commit_mark()`` when this command started (set by :func:`_main`).
_MARK = [0]


def _exit_interrupted(exc: BaseException) -> None:
    """Exit 128 + the signal's number when no output folder changed; exit 0 with one warning
    line when the signal came once an output folder's commit had passed its commit point (the
    folder holds the run's complete output: the exit code tells whether DIR changed)."""
    from . import _io

    line = exc.line if isinstance(exc, _Signalled) else "error: interrupted"
    done = _io.committed_since(_MARK[0])
    if done:
        what = line.removeprefix("error: ")
        click.echo(f"warning: {what} after {_visible_path(done[-1])} was written in full; it "
                   f"holds this run's complete output (what was left to print was not)",
                   err=True)
        sys.exit(0)
    click.echo(line, err=True)
    sys.exit(128 + exc.signum if isinstance(exc, _Signalled) else 130)


def _visible_path(path) -> str:
    """A path as one line of text (a newline or a control character in it shown escaped)."""
    from ._text import visible

    return visible(str(path))


def _handle_errors(fn):
    """Turn AssistmeError into one stderr line and exit 2; print our warnings as one line."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from .errors import AssistmeWarning

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", AssistmeWarning)
            try:
                if kwargs.get("out") == "":  # '--out ""' would write nowhere, silently
                    from .errors import ParameterError

                    raise ParameterError("--out must name a folder, got ''")
                result = fn(*args, **kwargs)
            except BrokenPipeError:  # the reader went away (``| head``): quiet, in main();
                raise _PipeClosed from None  # not an OSError, which Click turns into exit 1
            except KeyboardInterrupt as exc:  # before Click's, which prints a blank line
                _exit_interrupted(exc)
            except AssistmeError as exc:  # one line: the run's warnings are moot
                click.echo(_one_line(f"error: {exc}"), err=True)
                sys.exit(2)
            except _StdoutFailed as exc:
                _exit_stdout_failed(exc)
            except OSError as exc:  # an output folder that cannot be written
                where = exc.filename or kwargs.get("out") or "output"
                click.echo(_one_line(f"error: cannot write {where}: {exc.strerror or exc}"),
                           err=True)
                sys.exit(2)
        _flush_warnings(caught)
        try:
            sys.stdout.flush()  # what is left in the buffer: a failure here is stdout's
        except BrokenPipeError:
            raise _PipeClosed from None
        except _StdoutFailed as exc:
            _exit_stdout_failed(exc)
        return result

    return wrapper


def _exit_stdout_failed(exc: _StdoutFailed) -> None:
    """Exit 1 with one line naming the standard output, and whether an output folder was
    written all the same (it was complete before anything was printed)."""
    from . import _io

    done = _io.committed_since(_MARK[0])
    also = f"; {done[-1]} was written in full" if done else ""
    click.echo(_one_line(f"error: cannot write the standard output: {exc.strerror}{also}"),
               err=True)
    _quiet_stdout()
    sys.exit(1)


class _OutOfRange(click.BadParameter):
    """``--rate must be a number in [1, 1000] (Hz), got inf``: the option and its real range."""

    def format_message(self) -> str:
        name = self.param.opts[0] if self.param is not None and self.param.opts else "value"
        return f"{name} {self.message}"


class _Number(click.ParamType):
    """A number in a stated interval (finite always); the error names the interval.

    ``lo``/``hi`` are the bounds (None: unbounded), ``open_lo``/``open_hi`` exclude them;
    ``integer`` takes whole numbers only. The interval is the library's own for the option.
    """

    def __init__(self, lo=None, hi=None, *, open_lo=False, open_hi=False, integer=False,
                 unit=""):
        self.lo, self.hi, self.open_lo, self.open_hi = lo, hi, open_lo, open_hi
        self.integer, self.unit = integer, unit
        self.name = "integer" if integer else "float"

    def range(self) -> str:
        def show(x):
            return str(x) if isinstance(x, int) else f"{x:g}"

        what = "a whole number" if self.integer else "a number"
        if self.lo is not None and self.hi is not None:
            text = (f"{what} in {'(' if self.open_lo else '['}{show(self.lo)}, "
                    f"{show(self.hi)}{')' if self.open_hi else ']'}")
        elif self.lo is not None:
            text = f"{'a finite ' + what[2:] if not self.integer else what} " \
                   f"{'>' if self.open_lo else '>='} {show(self.lo)}"
        else:
            text = f"a finite {what[2:]}"
        return f"{text}{f' ({self.unit})' if self.unit else ''}"

    def convert(self, value, param, ctx):
        if isinstance(value, int | float) and not isinstance(value, bool):
            x = value
        else:
            text = str(value).strip()
            try:
                x = int(text) if self.integer else float(text)
            except ValueError:
                x = None
        ok = x is not None and math.isfinite(x)
        if ok and self.lo is not None:
            ok = x > self.lo if self.open_lo else x >= self.lo
        if ok and self.hi is not None:
            ok = x < self.hi if self.open_hi else x <= self.hi
        if not ok:
            raise _OutOfRange(f"must be {self.range()}, got {value}", ctx=ctx, param=param)
        return x


def _flush_warnings(caught) -> None:
    for w in caught:
        click.echo(_one_line(f"warning: {w.message}"), err=True)


def _floats(text: str, name: str) -> list[float]:
    from .errors import ParameterError

    parts = text.split(",")
    if len(parts) > 1 and any(not x.strip() for x in parts):
        raise ParameterError(f"{name} must be comma-separated numbers, got {text!r} (an empty "
                             f"item)")
    try:
        return [float(x) for x in parts if x.strip()]
    except ValueError:
        raise ParameterError(f"{name} must be comma-separated numbers, got {text!r}") from None


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="assistme-study")
def cli() -> None:
    """Analyse, model and plan assist-as-needed wheelchair-control studies.

    \b
    assistme-study analyse data/paper_trials_long.csv --alpha 5
    assistme-study solve --driver all --both --out maps/
    assistme-study controller --driver naughty --threshold 7 --out ctl/
    """


#: The options that describe a study's analysis; ``analyse`` and ``report`` share them.
_STUDY_OPTIONS = [
    click.option("--alpha", default="5", show_default=True,
                 help="Seconds added per collision in s = t + alpha*c."),
    click.option("--metric", type=click.Choice(["score", "time", "collisions", "all"]),
                 default="all", show_default=True),
    click.option("--p-adjust", "p_adjust", type=click.Choice(_P_ADJUST), default="none",
                 show_default=True, help="Multiple-comparison adjustment of the pairwise tests."),
    click.option("--strict", is_flag=True,
                 help="Make incomplete blocks and unfinished trials (completed = 0) an "
                      "error instead of dropping them with a note."),
    click.option("--aggregate", default=None,
                 help="Combine several trials per participant x condition: mean, median, sum, "
                      "min, max, first, last; or time=mean,collisions=sum."),
    click.option("--conditions", default=None,
                 help="Comma-separated condition order, e.g. NA,RB,ASC (default: order seen)."),
    click.option("--outliers", "outlier_rule", type=click.Choice(["tukey", "quantile"]),
                 default="tukey", show_default=True, help="Boxplot fences for outliers."),
    click.option("--sensitivity", default="0,5,10", show_default=True,
                 help="Alphas of the sensitivity table (text/markdown output and --out), or "
                      "'auto': every interval of alpha between the exact break points where "
                      "some participant's ranking changes (also in --format json)."),
    click.option("--seed", default="0", show_default=True,
                 help="Seed (integer >= 0) of Monte Carlo steps: permutation p-values of "
                      "large designs, sign flips above n = 20."),
    click.option("--posthoc", type=click.Choice(["conover", "wilcoxon-exact", "sign-flip"]),
                 default="conover", show_default=True,
                 help="Pairwise test: Conover's t on Friedman ranks, the exact Wilcoxon "
                      "signed-rank test, or the exact paired sign-flip permutation test."),
]


def study_options(fn):
    """Add the study options (``_STUDY_OPTIONS``) to a command."""
    for option in reversed(_STUDY_OPTIONS):
        fn = option(fn)
    return fn


def _parse_study(alpha: str, aggregate: str | None, conditions: str | None,
                 sensitivity: str) -> tuple[float, object, list[str] | None, list[float] | str]:
    """Turn the study options' text into (alpha, aggregate, conditions, sensitivity alphas);
    the last is the string ``"auto"`` for ``--sensitivity auto``."""
    from .errors import ParameterError

    try:
        a = float(alpha)
    except ValueError:
        raise ParameterError(f"alpha must be a number >= 0, got {alpha!r}") from None
    if not (math.isfinite(a) and a >= 0):  # the text as given: 1e400 is not "inf"
        raise ParameterError(f"alpha must be a finite number >= 0, got {str(alpha).strip()}")
    agg = aggregate
    if aggregate and "=" in aggregate:
        agg = {}
        for part in aggregate.split(","):
            key, _, how = part.partition("=")
            key = {"time": "time_s"}.get(key.strip(), key.strip())
            if key in agg:
                raise ParameterError(f"--aggregate gives {key} twice ({aggregate!r}); give "
                                     f"one rule per column")
            agg[key] = how.strip()
    conds = [c.strip() for c in conditions.split(",")] if conditions else None
    if sensitivity.strip().lower() == "auto":
        return a, agg, conds, "auto"
    from .analysis import MAX_SENSITIVITY_ALPHAS

    if sensitivity.count(",") >= MAX_SENSITIVITY_ALPHAS:
        raise ParameterError(f"--sensitivity: at most {MAX_SENSITIVITY_ALPHAS} alphas (each "
                             f"is a whole analysis), got {sensitivity.count(',') + 1:,}")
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
    from .ingest import load_trials
    from .sim.calibrate import calibrate_pool

    conds = [c.strip() for c in conditions.split(",") if c.strip()]
    table = load_trials(list(files))
    bar = None
    progress = None
    if sys.stderr.isatty():
        bar = click.progressbar(length=1, label="calibrating", file=sys.stderr)
        bar.__enter__()

        def progress(done, total, bar=bar):
            bar.length = total
            bar.update(done - bar.pos)
    try:
        res = calibrate_pool(table, conditions=conds, circuit=circuit,
                             controller_set=controller_set, seed=seed, budget=budget,
                             simulated=simulated, bootstrap=bootstrap)
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    files_w = res.write(out)
    click.echo(f"wrote {', '.join(files_w)} to {_visible_path(out)}")
    for r in res.parameters.itertuples(index=False):
        click.echo(f"{r.parameter} = {r.estimate:.4g} (95 % {r.lo:.4g} to {r.hi:.4g})")
    for line in res.statements():
        click.echo(line)
    for note in res.notes:
        click.echo(_one_line(f"note: {note}"), err=True)


@cli.command()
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
    from .analysis import alpha_sensitivity
    from .analysis import analyse as run
    from .ingest import load_trials

    a, agg, conds, alphas = _parse_study(alpha, aggregate, conditions, sensitivity)
    seed = _parse_seed(seed)
    trials = load_trials(list(files), aggregate=agg, conditions=conds)
    if len(trials.conditions) < 2:
        from .errors import DataError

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
        from ._io import output_dir, write_csv

        with output_dir(out, kind="analyse", inputs=files) as stage:
            for name, frame in {**res.tables(), "alpha_sensitivity": sens}.items():
                write_csv(stage / f"{name}.csv", frame)
    if fmt == "json":
        from .report.apa import add_apa
        from .report.tables import add_notes

        click.echo(json.dumps(add_notes(add_apa(res.to_dict(), res), res), indent=2,
                              allow_nan=False))
    elif fmt == "markdown":
        from .report.apa import apa_lines
        from .report.tables import analysis_markdown, markdown_table, md_inline, md_notes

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


def _parse_seed(text) -> int:
    """``--seed``: an integer >= 0 (validated once, whichever path uses it)."""
    from .errors import ParameterError

    try:
        value = int(str(text).strip())
    except ValueError:
        raise ParameterError(f"seed must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {text!r}")
    return value


def _sensitivity_notes(sens) -> list[str]:
    if sens is None or "alpha_from" not in sens.columns:
        return []
    from .analysis import sensitivity_notes  # what analysis_notes says, JSON's too

    return sensitivity_notes(sens)


def _order_tables(res) -> list:
    """(title, table, notes) of the presentation order, when the data carry it."""
    o = getattr(res, "order", None)
    if o is None:
        return []
    from .report.tables import analysis_notes, order_titles

    notes = analysis_notes(res)["order"]
    if not o.friedman:
        return [("Presentation order", o.counts, notes)]
    titles = order_titles(o)
    return [(titles["order_position_counts"], o.counts, []),
            (titles["order_friedman"], o.to_frame(), notes)]


def _text_width() -> int:
    """Width of the text output: ``COLUMNS`` when set (as a shell exports it), else the
    terminal's, else 100 (a file or a pipe; tables too wide for it are printed vertically,
    never cut)."""
    import os
    import shutil

    text = os.environ.get("COLUMNS", "").strip()
    if text.isdigit() and int(text) >= 20:
        return int(text)
    if sys.stdout.isatty():
        return max(20, shutil.get_terminal_size((100, 24)).columns)
    return 100


#: a space that does not break a line while wrapping (a private-use character, one cell
#: wide, put back as a space when printed)
_GLUE = "\ue000"
#: the longest bracketed group kept on one line (a longer one is prose: it may break)
_GROUP = 30


def _glued(text: str, brackets: bool) -> str:
    """``text`` with the spaces that must not break a line glued: around a relation
    (``p = .018``, ``p < .001``, ``t(24) = 2.78``), between a number and its unit
    (``131.3 s``, ``95 %``), inside a short argument list (``χ²(3, N = 9)``) and, with
    ``brackets``, inside any short parentheses or brackets (``CI [−0.5, 0.5]``): an APA
    expression is not split; a longer bracketed phrase breaks between its words."""
    import re

    text = re.sub(r" ?(?:>=|<=|[=<>\u2264\u2265]) ?",
                  lambda m: m.group(0).replace(" ", _GLUE), text)
    text = re.sub(r"(?<=\d) (?=(?:s|%)(?:\W|$))", _GLUE, text)   # a number and its unit
    text = text.replace("exact p" + _GLUE, "exact" + _GLUE + "p" + _GLUE)
    out, stack = list(text), []     # the open brackets' positions
    for i, ch in enumerate(text):
        if ch in "([":
            stack.append(i)
        elif ch in ")]" and stack:
            j = stack.pop()     # an argument list (χ²(3, N = 9)) or, with brackets, any
            call = j > 0 and not text[j - 1].isspace()   # short group (CI [−0.5, 0.5])
            if (call or brackets) and i - j <= _GROUP:
                out[j:i] = [_GLUE if c == " " else c for c in out[j:i]]
    return "".join(out)


def _hanging(console, text, first: str, rest: str, *, apa: bool = False) -> None:
    """Print ``text`` wrapped to the console's width with a hanging indent: the first line
    after ``first``, the others after ``rest`` (so a note's or an APA string's continuation
    lines stand under its text, never at column 0). Lines break between expressions, not
    inside one (:func:`_glued`; ``apa``: nor inside parentheses); a word wider than the line
    is folded onto the next, nothing is cut."""
    from rich.cells import cell_len
    from rich.text import Text

    body = Text(_glued(text, apa)) if isinstance(text, str) else text
    room = max(10, console.width - max(cell_len(first), cell_len(rest)))
    for i, line in enumerate(body.wrap(console, room, overflow="fold")):
        line.rstrip()
        out = Text(first if i == 0 else rest) + line
        out.plain = out.plain.replace(_GLUE, " ")
        console.print(out, soft_wrap=True)


def _print_text(res, sens) -> None:
    from rich.console import Console
    from rich.table import Table

    from .report.apa import apa_lines
    from .report.tables import analysis_notes, analysis_text_tables, fmt, visible

    class _Console(Console):
        def on_broken_pipe(self) -> None:  # rich exits with 1; a closed pipe is no error
            self.quiet = True
            raise _PipeClosed

    from rich.text import Text

    # labels and notes come from the data: printed literally (a label '[/x]' or '[bold]B'
    # is text, not console markup), so every string goes in as a Text
    width = _text_width()
    console = _Console(width=width, highlight=False, soft_wrap=False)
    head = Text("Study analysis", style="bold")
    head.append(f": alpha = {fmt(res.alpha)} s per collision; conditions "
                f"{visible(', '.join(res.conditions))}; {len(res.participants)} participants")
    _hanging(console, head, "", "  ")
    if res.dropped_participants:  # a line break or tab in a label is shown as \n, \t
        _hanging(console, f"dropped (incomplete blocks): "
                          f"{visible(', '.join(res.dropped_participants))}", "", "  ")
    notes = analysis_notes(res, sens)   # the notes JSON and Markdown carry too
    for n in notes["study"]:            # the study's (unfinished trials, dropped blocks)
        _hanging(console, visible(n), "note: ", "      ")
    sections = [*analysis_text_tables(res),
                ("Score: sensitivity to alpha", sens, notes["sensitivity"]),
                *_order_tables(res)]
    left = ("condition", "a", "b", "exact_method", "ci_method", "check", "metric")
    for title, frame, notes in sections:
        # the title is printed on its own, wrapped to the console (not to the table's width)
        table = Table(show_edge=False, pad_edge=False)
        for col in frame.columns:
            table.add_column(Text(visible(col)), justify="left" if col in left else "right",
                             no_wrap=True)
        rows = frame.to_dict(orient="records")
        for row in rows:
            table.add_row(*[Text(visible(fmt(row[c], c, row=row))) for c in frame.columns])
        console.print()
        _hanging(console, title, "", "    ")
        natural = console.measure(table, options=console.options.update(max_width=10**6))
        if natural.maximum <= width:
            console.print(table)
        else:   # too wide: one small table per row, full column names, nothing cut
            for i, row in enumerate(rows, start=1):
                key = visible(" vs ".join(str(row[c]) for c in ("a", "b") if c in row) or str(
                    row.get("condition", row.get("metric", f"row {i}"))))
                if len(rows) > 1:
                    _hanging(console, key, "  ", "    ")
                sub = Table(show_edge=False, pad_edge=False, show_header=False)
                sub.add_column(no_wrap=True)
                sub.add_column(justify="left", overflow="fold")
                for c in frame.columns:
                    sub.add_row(Text(f"  {visible(c)}"), Text(visible(fmt(row[c], c, row=row))))
                console.print(sub)
        for n in notes:
            _hanging(console, visible(n), "  note: ", "        ")
    for title, lines in apa_lines(res):
        console.print()
        _hanging(console, title, "", "  ")
        for line in lines:
            _hanging(console, visible(line), "  ", "      ", apa=True)


@cli.command()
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
    from .solver import write_maps
    from .solver._fast import describe

    if both and penalty is not None:
        from .errors import ParameterError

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
    from .solver.costmap import UnconvergedMapsError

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
    from .report.tables import markdown_table

    click.echo(markdown_table(summary))
    kinds = ".npz and .csv" if csv else ".npz"
    click.echo(f"\nwrote {len(summary)} maps ({kinds}) and summary.csv to {_visible_path(out)} "
               f"(solver: {describe(backend)}; seconds: run time, not written)")


@cli.command()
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
    from .control import ControlTiming, LimiterParams, SpeedSensor, write_controller

    tol = SpeedSensor().tolerance if speed_tol is None else speed_tol
    params = LimiterParams(gate=gate, fallback=fallback, speed_tol=tol)
    from .errors import ParameterError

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
        from .report.tables import markdown_table

        ev = written["evaluation"]
        click.echo(markdown_table(ev[["driver", "controller", "hit_rate_0.02", "hit_rate_0.05",
                                      "hit_rate_0.1", "impact_p90_mps", "mean_time_to_stop_s",
                                      "mean_reduced_distance_m", "mean_reduced_share"]]))
    summary = written["summary"]
    click.echo(", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                         for k, v in summary.items()))


@cli.command()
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
    from .sim import simulate_study

    bar = None
    progress = None
    if sys.stderr.isatty():
        bar = click.progressbar(length=participants * 3, label="simulating", file=sys.stderr)
        bar.__enter__()

        def progress(done, total, bar=bar):
            bar.length = total
            bar.update(done - bar.pos)
    try:
        res = simulate_study(participants, seed=seed, pool=pool, circuit=circuit,
                             rate_hz=rate, latency_s=latency, progress=progress,
                             controller_set=controller_set, workers=workers,
                             scheduler=scheduler, chunk_size=chunk_size)
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    files = res.write(out)
    click.echo(f"wrote {len(files)} files to {_visible_path(out)}")
    for note in res.notes:
        click.echo(_one_line(f"note: {note}"), err=True)


@cli.command()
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
    from .report.build import build_report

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


@cli.command()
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
    from .errors import ParameterError
    from .power import power as run

    sizes = []
    for part in participants.split(","):
        part = part.strip()
        try:
            sizes.append(int(part))
        except ValueError:
            raise ParameterError(f"participants must be comma-separated whole numbers from 2 "
                                 f"to 10,000, "
                                 f"got {participants!r}") from None
    a, agg, conds, _ = _parse_study(alpha, aggregate, conditions, "0")
    paths = [*from_, *files]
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
    for opt, v in (("--pool-size", pool_size), ("--pool-draws", pool_draws),
                   ("--pool-uncertainty", pool_uncertainty)):
        if v is not None and not pool:
            raise ParameterError(f"{opt} applies to --pool (simulated participants); "
                                 f"{given[0].split()[0]} simulates none")
    pool_size = 200 if pool_size is None else pool_size
    pool_draws = 10 if pool_draws is None else pool_draws
    if workers is not None or scheduler:
        from ._dask import dask_available

        if not dask_available():
            raise ParameterError("--workers/--scheduler need Dask, which is not installed: "
                                 "pip install 'assistme_study[dask]'")
    if out and cache:
        _separate_folders(cache, out)
    pair_list = [p.strip() for p in pairs.split(",") if p.strip()] if pairs else None
    tty = sys.stderr.isatty()
    bar = _progress_bar() if tty and not quiet else None
    log = None if quiet or tty else (lambda m: click.echo(m, err=True))
    try:
        source = eff = None
        if paths:
            from .ingest import load_trials

            source = load_trials(paths, aggregate=agg, conditions=conds)
        elif effect:
            from .power import Effect

            eff = Effect.parse(effect, conditions=conds)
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
        from .power import format_text

        text = format_text(res, width=_text_width())
    if out:
        import os

        from ._io import output_dir, write_csv, write_text

        # every input is protected: trial files, a pool file, the chunk cache (a folder)
        inputs = [*paths, *[p for p in (pool, cache) if p and os.path.exists(p)]]
        with output_dir(out, kind="power", inputs=inputs) as stage:
            write_csv(stage / "power.csv", res.rows)
            write_csv(stage / "min_n.csv", res.min_n)
            if res.draw_rows is not None:   # a calibrated pool: each draw's power
                write_csv(stage / "power_draws.csv", res.draw_rows)
            write_text(stage / "power.json", json.dumps(doc, indent=2, allow_nan=False) + "\n")
    click.echo(text)


def _separate_folders(cache, out) -> None:
    """Refuse a chunk cache that is the output folder, inside it or around it, before any
    work (whether or not the cache exists yet: an exact run writes no chunk, a later Monte
    Carlo run would write chunks into a folder whose files the output manifest manages)."""
    import os

    from .errors import ParameterError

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


def main(argv=None) -> None:
    """Console-script entry point.

    Every error is one ``error: ...`` line on stderr with exit code 2, Click's own usage
    errors included; ``--help`` and ``--version`` print as usual. A closed pipe
    (``assistme-study analyse ... | head``) ends the program quietly.
    """
    import threading

    saved = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGHUP):  # handled like Ctrl-C (exit 143, 129)
            saved[sig] = signal.signal(sig, _raise_signalled)
    streams = sys.stdout, sys.stderr
    _hold_closed_descriptors()
    sys.stdout = _GuardedStdout(_ClosedStream() if sys.stdout is None else sys.stdout)
    if sys.stderr is None:  # started with 2>&-: errors cannot be shown, the exit code says
        sys.stderr = _DiscardStream()
    try:
        _main(argv)
    finally:
        for sig, old in saved.items():
            signal.signal(sig, old)
        if argv is None and saved:  # the program, on its way out: its exit code is settled
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # (a signal in the
                signal.signal(sig, signal.SIG_IGN)  # interpreter's teardown would say 143)
        if sys.stdout is not streams[0] and isinstance(sys.stdout, _GuardedStdout):
            sys.stdout = streams[0]
        if streams[1] is None:
            sys.stderr = None


def _hold_closed_descriptors() -> None:
    """Put /dev/null on descriptors 1 and 2 when the program was started with them closed, so
    that no file it opens later gets one of them (and C code printing there cannot write into
    an output)."""
    import errno
    import os

    for fd in (1, 2):
        try:
            os.fstat(fd)
        except OSError as exc:
            if exc.errno != errno.EBADF:
                continue
            try:
                new = os.open(os.devnull, os.O_WRONLY)
            except OSError:
                continue
            if new != fd:
                os.dup2(new, fd)
                os.close(new)


def _main(argv) -> None:
    from . import _io

    _MARK[0] = _io.commit_mark()
    try:
        code = cli.main(args=argv, prog_name="assistme-study", standalone_mode=False)
    except click.UsageError as exc:
        where = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
        click.echo(_one_line(f"error: {exc.format_message()}{where}"), err=True)
        sys.exit(2)
    except click.ClickException as exc:
        click.echo(_one_line(f"error: {exc.format_message()}"), err=True)
        sys.exit(2)
    except _StdoutFailed as exc:  # --help or --version into a full disk
        _exit_stdout_failed(exc)
    except click.Abort as exc:
        _exit_interrupted(exc.__cause__ or exc.__context__ or exc)
    except KeyboardInterrupt as exc:  # a signal outside a command (while Click parses)
        _exit_interrupted(exc)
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
