"""The text layout of ``analyse``: tables fitted to the terminal, notes and APA strings wrapped
with a hanging indent, never cut."""

from __future__ import annotations

import sys

from .guard import _PipeClosed


def _sensitivity_notes(sens) -> list[str]:
    if sens is None or "alpha_from" not in sens.columns:
        return []
    from ..analysis import sensitivity_notes  # what analysis_notes says, JSON's too

    return sensitivity_notes(sens)


def _order_tables(res) -> list:
    """(title, table, notes) of the presentation order, when the data carry it."""
    o = getattr(res, "order", None)
    if o is None:
        return []
    from ..report.tables import analysis_notes, order_titles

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

    from ..report.apa import apa_lines
    from ..report.tables import analysis_notes, analysis_text_tables, fmt, visible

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
