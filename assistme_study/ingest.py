"""Read trial files into one validated long table.

Three formats are recognised from the header (see the README, "Data formats"):

``long``
    one row per trial: ``participant, condition, time_s, collisions`` (+ optional ``trial``,
    ``order``). Header names are case-insensitive and common aliases are accepted
    (``time``, ``completion_time_s``, ``n_collisions``, ``subject`` ...).
``wide``
    the table as printed in a paper: first column the participant, one column per condition,
    each cell ``TIME (COLLISIONS)``, e.g. ``111 (0)``. An empty cell is a missing value.
``log``
    a per-sample trial log (what a wheelchair logger or the simulator writes):
    ``participant, condition, trial, t_s, contact`` and optionally ``x_m, y_m, heading_rad,
    v_mps, omega_radps, vd_mps, omegad_radps``. The completion time of a trial is the last
    ``t_s`` minus the first; its collisions are the number of contact *episodes* (a contact
    lasting several samples counts once).

Condition labels are always strings: ``NA`` (no assistance) is never read as a missing value.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from .errors import DataError, ParameterError

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["TrialTable", "load_trials", "trials_from_frame", "AGGREGATIONS"]

#: Header aliases (lower case, spaces and dashes folded to ``_``) -> canonical column.
_ALIASES: dict[str, tuple[str, ...]] = {
    "participant": ("participant", "participant_id", "subject", "subject_id", "pid", "id",
                    "block", "user", "driver"),
    "condition": ("condition", "cond", "treatment", "mode", "assistance", "group"),
    "time_s": ("time_s", "time", "completion_time_s", "completion_time", "time_sec",
               "duration_s", "duration", "seconds", "t_complete_s"),
    "collisions": ("collisions", "collision", "n_collisions", "collisions_n", "hits",
                   "n_hits", "bumps", "contacts"),
    "trial": ("trial", "trial_id", "run", "repetition", "rep"),
    "order": ("order", "session_order", "position", "sequence"),
    "t_s": ("t_s", "t", "timestamp_s", "sample_time_s"),
    "contact": ("contact", "bump", "in_contact"),
    "completed": ("completed", "complete", "finished", "reached_goal"),
}
_LOG_OPTIONAL = ("x_m", "y_m", "heading_rad", "v_mps", "omega_radps", "vd_mps", "omegad_radps")

#: Accepted names of ``aggregate`` (applied to time and collisions alike), or a mapping
#: ``{"time_s": ..., "collisions": ...}`` for different rules per column.
AGGREGATIONS = ("mean", "median", "sum", "min", "max", "first", "last")

#: Longest label (participant, condition, trial) accepted: a label is a name, not a document
#: (a longer one is refused at ingestion, naming the file, line and column).
MAX_LABEL = 200

#: Largest trial file (bytes) and most data rows in one: a file is read whole, and a row costs
#: about 1 KB while it is read. The largest log ``simulate`` writes (3 conditions of 900 s at
#: 1000 Hz, about 2.7 million rows of 85 bytes) fits both.
#: Longest trial a log may show (s): a day. Times in milliseconds or nanoseconds since an
#: epoch, read as seconds, give far longer ones.
MAX_LOG_TRIAL_S = 86_400.0
MAX_FILE_BYTES = 512 * 2**20
MAX_ROWS = 3_000_000

_WIDE_CELL = re.compile(r"^(?P<t>[^()]*?)\s*\(\s*(?P<c>[^()]*?)\s*\)$")


def _fold(name: str) -> str:
    return re.sub(r"[\s\-]+", "_", name.strip().lower())


_LOOKUP = {alias: canon for canon, aliases in _ALIASES.items() for alias in aliases}


@dataclass(frozen=True)
class _Raw:
    """One trial as read, with where it came from."""

    participant: str
    condition: str
    trial: str | None
    time_s: float
    collisions: float
    order: str | None
    where: str  # "file:line"
    completed: bool = True  # False: the trial stopped before the goal (not a completion time)


@dataclass(frozen=True)
class TrialTable:
    """A validated long table of trials: one row per participant x condition.

    Attributes
    ----------
    data : pandas.DataFrame
        Columns ``participant`` (str), ``condition`` (ordered categorical), ``time_s`` (float),
        ``collisions`` (float; integer-valued unless averaged), ``n_trials`` (int).
    trials : pandas.DataFrame
        Every trial as read, before aggregation, with ``trial``, ``order`` and ``source``
        (``file:line`` of the row, or of the first sample of a logged trial).
    conditions : tuple of str
        Condition labels in analysis order (order first seen unless given).
    participants : tuple of str
        Participant labels in order first seen.
    sources : tuple of str
        The files read.
    formats : tuple of str
        The format detected for each file (``long``, ``wide`` or ``log``).
    aggregate : str or dict or None
        How several trials per participant x condition were combined (None: one each).
    notes : tuple of str
    unfinished : tuple of str
        The trials marked unfinished (``completed = 0``), as ``file:line (participant P,
        condition C, trial T)``: they are in ``trials`` (``completed`` False) but not in
        ``data``; a block left without a trial is incomplete (see :func:`analyse`).
    """

    data: pd.DataFrame
    trials: pd.DataFrame
    conditions: tuple[str, ...]
    participants: tuple[str, ...]
    sources: tuple[str, ...] = ()
    formats: tuple[str, ...] = ()
    aggregate: str | Mapping[str, str] | None = None
    notes: tuple[str, ...] = field(default=())
    unfinished: tuple[str, ...] = field(default=())

    def to_frame(self) -> pd.DataFrame:
        """The aggregated long table (a copy)."""
        return self.data.copy()

    def wide(self, column: str = "time_s") -> pd.DataFrame:
        """One row per participant, one column per condition (NaN where missing)."""
        w = self.data.pivot(index="participant", columns="condition", values=column)
        w = w.reindex(index=list(self.participants), columns=list(self.conditions))
        w.columns = w.columns.astype(str)
        w.columns.name = None
        return w

    def __len__(self) -> int:
        return len(self.data)

    def _repr_html_(self) -> str:  # pragma: no cover - notebook display
        head = (f"<p><b>TrialTable</b>: {len(self.participants)} participants x "
                f"{len(self.conditions)} conditions ({', '.join(self.conditions)})</p>")
        return head + self.data.to_html(index=False)


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------
def _read_rows(path: str) -> tuple[list[str], int, list[tuple[int, list[str]]]]:
    """Header, its line number and (line number, cells) of every non-blank data row.

    Trailing empty fields (a delimiter at the end of every line, as spreadsheets export) are
    dropped; a row with more non-empty fields than the header is an error, never truncated.
    """
    if not os.path.exists(path):
        raise DataError(f"{path}: no such file")
    if os.path.isdir(path):
        raise DataError(f"{path}: is a directory, not a data file")
    from ._io import read_input

    raw = read_input(path, MAX_FILE_BYTES, "trial file", advice="split it into several files")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise DataError(f"{path}:{line}: not UTF-8 text (byte {exc.start}); save the file "
                        f"as UTF-8") from None
    if not text.strip():
        raise DataError(f"{path}: file is empty")
    if "\0" in text:
        line = text[:text.index("\0")].count("\n") + 1
        raise DataError(f"{path}:{line}: a NUL byte: not a text file (or a damaged one)")
    first = text.lstrip("\r\n").splitlines()[0]
    delim = max((",", ";", "\t"), key=first.count)
    _check_memory(path, text.count("\n") + 1, first.count(delim) + 1, len(raw))
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delim, strict=True)
    header: list[str] | None = None
    header_line = 1
    rows: list[tuple[int, list[str]]] = []
    for line, cells in _csv_rows(path, reader):
        cells = [c.strip() for c in cells]
        if not any(cells):
            continue
        if len(rows) >= MAX_ROWS:
            raise DataError(f"{path}:{line}: more than {MAX_ROWS:,} data rows, the most a "
                            f"trial file may have; split it into several files")
        if header is None:
            while cells and not cells[-1]:
                cells.pop()
            header, header_line = cells, line
            continue
        if len(cells) > len(header):
            if any(cells[len(header):]):
                raise DataError(
                    f"{path}:{line}: {len(cells)} fields but the header (line {header_line}) "
                    f"has {len(header)}: '{delim.join(cells[len(header):])}' left over (a "
                    f"decimal comma or a missing quote?)")
            cells = cells[:len(header)]
        rows.append((line, cells))
    if header is None:  # pragma: no cover - caught by the strip() test above
        raise DataError(f"{path}: file is empty")
    if not rows:
        raise DataError(f"{path}: file is empty (a header but no data rows)")
    return header, header_line, rows


#: Peak memory of reading one row (bytes): measured about 1.0 kB for 4 columns and 1.4 kB for
#: the 14 of a simulated log (300,000 rows each, peak resident memory less the imports);
#: the estimate takes 800 bytes plus 60 per column, and 3 times the file for its text.
_ROW_BYTES, _CELL_BYTES = 800, 60


def _check_memory(path: str, lines: int, columns: int, size: int) -> None:
    """Refuse, before parsing, a file whose reading would need more memory than available."""
    from ._limits import memory_available

    need = lines * (_ROW_BYTES + _CELL_BYTES * columns) + 3 * size
    have = memory_available()
    if have is not None and need > have:
        raise DataError(f"{path}: reading its {lines:,} lines needs about {need / 2**30:.3g} "
                        f"GiB of memory, more than the {have / 2**30:.3g} GiB available; "
                        f"split it into several files")


def _csv_rows(path: str, reader) -> Iterator[tuple[int, list[str]]]:
    """(first line, cells) of each record; a malformed one is a DataError naming its line."""
    start = 1
    while True:
        try:
            cells = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            msg = str(exc)
            if "field larger than field limit" in msg:
                why = (f"a field longer than {csv.field_size_limit():,} characters (a quote "
                       f"that is never closed?)")
            elif "unexpected end of data" in msg or "EOF" in msg:
                why = "a quoted field starts here and is never closed (a stray '\"'?)"
            elif "expected after" in msg:
                why = (f"malformed quoting ({msg}): a quoted field must end with '\"' "
                       f"followed by the delimiter; write a literal quote as '\"\"'")
            else:
                why = f"malformed CSV ({msg})"
            raise DataError(f"{path}:{start}: {why}") from None
        yield start, cells
        start = reader.line_num + 1


def _number(path: str, line: int, col: str, text: str, *, what: str) -> float:
    try:  # ASCII only: Python's float() also reads '１２５' (full-width digits)
        value = float(text) if "_" not in text and text.isascii() else math.nan
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0:
        got = f"'{text}'" if text else "an empty cell"
        raise DataError(f"{path}:{line}: column '{col}': expected {what}, got {got}")
    return value


def _time(path: str, line: int, col: str, text: str) -> float:
    return _number(path, line, col, text, what="a non-negative number of seconds")


#: A count as written: digits, optionally ``.0`` (as spreadsheets export whole numbers).
_COUNT = re.compile(r"^[0-9]+(?:\.0*)?$")


def _count(path: str, line: int, col: str, text: str) -> float:
    value = _number(path, line, col, text, what="a non-negative integer")
    if not _COUNT.match(text.strip()) or value != int(value):
        raise DataError(f"{path}:{line}: column '{col}': expected a non-negative integer, "
                        f"got '{text}'")
    if value > 2**53:  # beyond it a float holds the count only roughly
        raise DataError(f"{path}:{line}: column '{col}': {text} is too large a count (at "
                        f"most {2**53:,})")
    return value


def _map_header(hloc: str, header: Sequence[str]) -> dict[str, int]:
    """Canonical column -> index; two header names for one column are an error."""
    found: dict[str, int] = {}
    for i, name in enumerate(header):
        canon = _LOOKUP.get(_fold(name))
        if canon is None:
            continue
        if canon in found:
            raise DataError(f"{hloc}: columns '{header[found[canon]]}' and '{name}' both read "
                            f"as '{canon}'; rename or remove one")
        found[canon] = i
    return found


def _require(hloc: str, header: Sequence[str], cols: dict[str, int], need: Iterable[str],
             fmt: str) -> None:
    missing = [c for c in need if c not in cols]
    if missing:
        names = ", ".join(f"'{m}'" for m in missing)
        raise DataError(f"{hloc}: missing required column {names} for the {fmt} format "
                        f"(header: {', '.join(header)})")


def _cell(path: str, line: int, cells: list[str], idx: int, header: Sequence[str]) -> str:
    if idx >= len(cells):
        raise DataError(f"{path}:{line}: column '{header[idx]}': missing value "
                        f"(row has {len(cells)} fields, header {len(header)})")
    return cells[idx]


def _label(path: str, line: int, col: str, text: str) -> str:
    if not text:
        raise DataError(f"{path}:{line}: column '{col}': expected a label, got an empty cell")
    if len(text) > MAX_LABEL:
        raise DataError(f"{path}:{line}: column '{col}': a label of {len(text):,} characters; "
                        f"labels are limited to {MAX_LABEL} characters")
    if text[0] in _FORMULA_START and not _PLAIN_NUMBER.match(text):
        raise DataError(f"{path}:{line}: column '{col}': the label {text[:40]!r} starts with "
                        f"{text[0]!r}, which a spreadsheet opening the tables this program "
                        f"writes would run as a formula; rename it")
    return text


#: First characters that make a spreadsheet read a CSV cell as a formula (CSV injection);
#: a label that is a plain number (``-1``, ``+2.5``) is harmless and kept.
_FORMULA_START = frozenset("=+-@\t\r")
_PLAIN_NUMBER = re.compile(r"^[+-]?[0-9]+(?:\.[0-9]+)?$")


_FLAGS = {"1": True, "0": False, "1.0": True, "0.0": False, "true": True, "false": False,
          "yes": True, "no": False}


def _flag(path: str, line: int, col: str, text: str) -> bool:
    """A ``completed`` cell: 1/0 (also true/false, yes/no)."""
    value = _FLAGS.get(text.strip().lower())
    if value is None:
        got = f"'{text}'" if text else "an empty cell"
        raise DataError(f"{path}:{line}: column '{col}': expected 1 (the trial reached the "
                        f"goal) or 0 (it was stopped before), also written true/false or "
                        f"yes/no, got {got}")
    return value


def _read_long(path, hloc, header, rows, cols) -> list[_Raw]:
    _require(hloc, header, cols, ("participant", "condition", "time_s", "collisions"), "long")
    out = []
    for line, cells in rows:
        def get(key, line=line, cells=cells):
            return _cell(path, line, cells, cols[key], header)

        out.append(_Raw(
            participant=_label(path, line, header[cols["participant"]], get("participant")),
            condition=_label(path, line, header[cols["condition"]], get("condition")),
            trial=get("trial") or None if "trial" in cols else None,
            time_s=_time(path, line, header[cols["time_s"]], get("time_s")),
            collisions=_count(path, line, header[cols["collisions"]], get("collisions")),
            order=get("order") or None if "order" in cols else None,
            where=f"{path}:{line}",
            completed=(_flag(path, line, header[cols["completed"]], get("completed"))
                       if "completed" in cols else True),
        ))
    return out


def _read_wide(path, hloc, header, rows) -> list[_Raw]:
    conds = header[1:]
    seen: dict[str, str] = {}
    for j, c in enumerate(conds):
        if not c:
            raise DataError(f"{hloc}: column {j + 2}: empty condition name in the header")
        if len(c) > MAX_LABEL:
            raise DataError(f"{hloc}: column {j + 2}: a condition name of {len(c):,} "
                            f"characters; labels are limited to {MAX_LABEL} characters")
        if c[0] in _FORMULA_START and not _PLAIN_NUMBER.match(c):
            raise DataError(f"{hloc}: column {j + 2}: the condition name {c[:40]!r} starts "
                            f"with {c[0]!r}, which a spreadsheet opening the tables this "
                            f"program writes would run as a formula; rename it")
        if c.casefold() in seen:
            raise DataError(f"{hloc}: conditions '{seen[c.casefold()]}' and '{c}' are the "
                            f"same (condition names are matched case-insensitively)")
        seen[c.casefold()] = c
    out = []
    for line, cells in rows:
        who = _label(path, line, header[0], cells[0])
        for j, cond in enumerate(conds, start=1):
            text = cells[j] if j < len(cells) else ""
            if not text:
                continue  # missing value: an incomplete block, handled by the analysis
            m = _WIDE_CELL.match(text)
            if m is None:
                raise DataError(f"{path}:{line}: column '{cond}': malformed cell '{text}', "
                                f"expected 'TIME (COLLISIONS)' such as '111 (0)'")
            out.append(_Raw(
                participant=who, condition=cond, trial=None,
                time_s=_time(path, line, cond, m["t"]),
                collisions=_count(path, line, cond, m["c"]),
                order=None, where=f"{path}:{line}",
            ))
    return out


def _read_log(path, hloc, header, rows, cols) -> list[_Raw]:
    _require(hloc, header, cols, ("participant", "condition", "trial", "t_s", "contact"), "log")
    opt = {_fold(h): i for i, h in enumerate(header) if _fold(h) in _LOG_OPTIONAL}
    trials: dict[tuple[str, str, str], dict[str, Any]] = {}
    for line, cells in rows:
        def get(key, line=line, cells=cells):
            return _cell(path, line, cells, cols[key], header)

        cond = _label(path, line, header[cols["condition"]], get("condition"))
        key = (_label(path, line, header[cols["participant"]], get("participant")),
               cond.casefold(),
               _label(path, line, header[cols["trial"]], get("trial")))
        t_col = header[cols["t_s"]]
        text = get("t_s")
        try:
            t = float(text)
        except ValueError:
            t = math.nan
        if not math.isfinite(t):
            raise DataError(f"{path}:{line}: column '{t_col}': expected a time in seconds, "
                            f"got '{text}'")
        c_text = get("contact")
        if c_text not in ("0", "1", "0.0", "1.0"):
            raise DataError(f"{path}:{line}: column '{header[cols['contact']]}': expected 0 "
                            f"or 1, got '{c_text}'")
        for i in opt.values():
            val = cells[i] if i < len(cells) else ""
            try:
                ok = val == "" or math.isfinite(float(val))
            except ValueError:
                ok = False
            if not ok:
                raise DataError(f"{path}:{line}: column '{header[i]}': expected a number, "
                                f"got '{val}'")
        contact = c_text.startswith("1")
        done = (_flag(path, line, header[cols["completed"]], get("completed"))
                if "completed" in cols else True)
        rec = trials.get(key)
        if rec is None:
            trials[key] = {"t0": t, "t1": t, "episodes": int(contact), "prev": contact,
                           "line": line, "n": 1, "cond": cond, "t0_text": text,
                           "done": done}
            continue
        rec["t1_text"] = text
        rec["done"] = done  # a trial's last sample says whether it reached the goal
        rec["n"] += 1
        if t < rec["t1"]:
            raise DataError(f"{path}:{line}: column '{t_col}': time goes backwards within "
                            f"trial {key[2]!r} of participant {key[0]!r}, condition "
                            f"{rec['cond']!r} ({t} after {rec['t1']})")
        rec["t1"] = t
        rec["episodes"] += int(contact and not rec["prev"])
        rec["prev"] = contact
    for (p, _, tr), rec in trials.items():
        if rec["n"] < 2:
            raise DataError(f"{path}:{rec['line']}: trial {tr!r} of participant {p!r}, "
                            f"condition {rec['cond']!r} has a single sample: its completion "
                            f"time (last t_s - first t_s) is undefined")
        if rec["t1"] - rec["t0"] > MAX_LOG_TRIAL_S:
            raise DataError(f"{path}:{rec['line']}: trial {tr!r} of participant {p!r}, "
                            f"condition {rec['cond']!r} lasts {rec['t1'] - rec['t0']:,.0f} s "
                            f"by column '{header[cols['t_s']]}', more than a day: are its "
                            f"times in seconds (milliseconds or nanoseconds read like this)?")
    return [
        _Raw(participant=p, condition=rec["cond"], trial=tr,
             time_s=_log_duration(rec["t0_text"], rec["t1_text"]),
             collisions=float(rec["episodes"]), order=None, where=f"{path}:{rec['line']}",
             completed=rec["done"])
        for (p, _, tr), rec in trials.items()
    ]


def _log_duration(first: str, last: str) -> float:
    """``last - first`` of two timestamps as written, at their own resolution.

    The difference is taken exactly on the decimal text (``decimal.Decimal``, 60 digits) and
    rounded once to the nearest float: ``1600000125.1 - 1600000000.0`` gives ``125.1``, the
    same float as ``125.1 - 0``, where float subtraction would carry the epoch's rounding
    (about 2.4e-7 s at 1.6e9 s). Nanosecond clock text (``1600000000.123456789``) keeps its
    nanoseconds, which a float of the timestamp cannot hold.
    """
    import decimal

    with decimal.localcontext() as ctx:
        ctx.prec = 60
        return float(decimal.Decimal(last.strip()) - decimal.Decimal(first.strip()))


def _read_file(path: str) -> tuple[str, list[_Raw], list[str]]:
    header, header_line, rows = _read_rows(path)
    return _parse(path, f"{path}:{header_line}", header, rows)


def _is_wide(header: Sequence[str], rows: list[tuple[Any, list[str]]]) -> bool:
    """A participant column, then conditions: no other known column name, or (when a
    condition is called like a column, ``T`` say) no condition column and 'T (C)' cells."""
    if len(header) < 2 or _fold(header[0]) not in _ALIASES["participant"]:
        return False
    names = [_LOOKUP.get(_fold(h)) for h in header[1:]]
    if not any(names):
        return True
    if "condition" in names:
        return False
    cells = [c for _, row in rows[:1] for c in row[1:] if c]
    return bool(cells) and all(_WIDE_CELL.match(c) for c in cells)


def _parse(path: str, hloc: str, header: Sequence[str],
           rows: list[tuple[Any, list[str]]]) -> tuple[str, list[_Raw], list[str]]:
    """Format, trials and the conditions in the order the source gives them."""
    if _is_wide(header, rows):
        raws = _read_wide(path, hloc, header, rows)
        present = {r.condition for r in raws}
        return "wide", raws, [c for c in header[1:] if c in present]
    cols = _map_header(hloc, header)
    if "condition" in cols or "t_s" in cols or "contact" in cols:
        if "t_s" in cols or "contact" in cols:
            raws = _read_log(path, hloc, header, rows, cols)
            return "log", raws, [r.condition for r in raws]
        raws = _read_long(path, hloc, header, rows, cols)
        return "long", raws, [r.condition for r in raws]
    if "time_s" in cols or "collisions" in cols:
        _require(hloc, header, cols, ("participant", "condition", "time_s", "collisions"),
                 "long")
    raise DataError(
        f"{hloc}: unknown format: header '{', '.join(header)}' matches none of long "
        f"(participant, condition, time_s, collisions), wide (participant, one column per "
        f"condition with 'TIME (COLLISIONS)' cells) or log (participant, condition, trial, "
        f"t_s, contact)")


def _is_frame(obj) -> bool:
    pd = sys.modules.get("pandas")
    return pd is not None and isinstance(obj, pd.DataFrame)


def _frame_cell(value) -> str:
    """A DataFrame cell as the text a CSV file would hold (a missing value: empty)."""
    if value is None:
        return ""
    if isinstance(value, float) and math.isnan(value):
        return ""
    try:
        import pandas as pd

        if value is pd.NA or value is pd.NaT:
            return ""
    except ImportError:  # pragma: no cover
        pass
    return str(value).strip()


_NA_HINT = ("pandas reads the label 'NA' (no assistance) as a missing value: read the file "
            "with pd.read_csv(path, keep_default_na=False), or pass its path to "
            "am.load_trials")


def _frame_rows(frame: pd.DataFrame, name: str, labels: Mapping[int, str] | None = None
                ) -> tuple[list[str], list[tuple[str, list[str]]]]:
    """Header and (\"row N\", cells) of a DataFrame, with the CSV path's cell rules.

    A missing value (NaN, None) in a label column (participant, condition, trial; the first
    column of a wide table) is an error naming the row, never the label ``'nan'``.
    """
    header = [str(c).strip() for c in frame.columns]
    if labels is None:  # label columns -> their role
        labels = {i: _LOOKUP.get(_fold(h)) for i, h in enumerate(header)
                  if i == 0 or _LOOKUP.get(_fold(h)) in ("participant", "condition", "trial")}
    rows: list[tuple[str, list[str]]] = []
    for i, rec in enumerate(frame.itertuples(index=False, name=None)):
        cells = [_frame_cell(v) for v in rec]
        if not any(cells):
            continue  # a blank row, skipped as in a file
        for j, role in labels.items():
            if not cells[j]:
                why = {"condition": f"; {_NA_HINT}",
                       "participant": ": a trial without a participant belongs to no block"}
                raise DataError(f"{name}:row {i}: column '{header[j]}': missing label "
                                f"({rec[j]!r}){why.get(role, '')}")
        rows.append((f"row {i}", cells))
    if not rows:
        raise DataError(f"{name}: no rows")
    return header, rows


def _frame_input(frame: pd.DataFrame) -> pd.DataFrame:
    if frame.index.name is not None or getattr(frame.index, "nlevels", 1) > 1:
        frame = frame.reset_index()  # a participant index becomes the first column
    if frame.columns.duplicated().any():
        dup = sorted({str(c) for c in frame.columns[frame.columns.duplicated()]})
        raise DataError(f"<frame>: duplicate column name(s) {', '.join(dup)}")
    return frame


# --------------------------------------------------------------------------------------------
# assembling
# --------------------------------------------------------------------------------------------
def _check_aggregate(aggregate) -> dict[str, str] | None:
    if aggregate is None:
        return None
    if isinstance(aggregate, str):
        rule = {"time_s": aggregate, "collisions": aggregate}
    elif isinstance(aggregate, Mapping):
        unknown = set(aggregate) - {"time_s", "collisions"}
        if unknown:
            raise ParameterError(f"aggregate: unknown column(s) {sorted(unknown)}, "
                                 f"expected 'time_s' and/or 'collisions'")
        rule = {"time_s": aggregate.get("time_s", "mean"),
                "collisions": aggregate.get("collisions", "mean")}
    else:
        raise ParameterError(f"aggregate must be None, a name or a mapping, got {aggregate!r}")
    for col, how in rule.items():
        if how not in AGGREGATIONS:
            raise ParameterError(f"aggregate[{col!r}] must be one of {', '.join(AGGREGATIONS)}, "
                                 f"got {how!r}")
    return rule


def _match_conditions(raws: list[_Raw], conditions: Sequence[str] | None,
                      order: Sequence[str] | None = None) -> tuple[str, ...]:
    """Canonical labels: given ones (matched case-insensitively) or the first spelling seen.

    ``order``: the labels in the order the sources give them (a wide table's header, a long
    table's rows); default the order of ``raws``.
    """
    if conditions is not None:
        if isinstance(conditions, str):
            conditions = [c.strip() for c in conditions.split(",")]
        canon = {}
        for c in conditions:
            if not isinstance(c, str) or not c:
                raise ParameterError(f"conditions must be non-empty strings, got {c!r}")
            if c.casefold() in canon:
                raise ParameterError(f"conditions: {c!r} is given twice")
            canon[c.casefold()] = c
        for r in raws:
            if r.condition.casefold() not in canon:
                raise DataError(f"{r.where}: condition '{r.condition}' is not one of the "
                                f"conditions given ({', '.join(conditions)})")
        return tuple(conditions)
    seen: dict[str, str] = {}
    for c in (order if order is not None else [r.condition for r in raws]):
        seen.setdefault(c.casefold(), c)
    return tuple(seen.values())


def _assemble(raws: list[_Raw], *, conditions, aggregate, sources, formats,
              notes=(), order=None) -> TrialTable:
    import pandas as pd

    conds = _match_conditions(raws, conditions, order)
    canon = {c.casefold(): c for c in conds}
    empty = set(canon) - {r.condition.casefold() for r in raws}
    if empty:
        seen = _match_conditions(raws, None, order)
        raise DataError(f"{', '.join(sources)}: condition(s) "
                        f"{', '.join(repr(canon[c]) for c in canon if c in empty)} given in "
                        f"conditions have no trials (the data hold {', '.join(seen)})")
    rule = _check_aggregate(aggregate)
    participants: dict[str, None] = {}
    cells: dict[tuple[str, str], list[_Raw]] = {}
    unfinished = []
    for r in raws:
        participants.setdefault(r.participant, None)
        if not r.completed:  # stopped before the goal: its time is not a completion time
            trial = f", trial {r.trial}" if r.trial is not None else ""
            unfinished.append(f"{r.where} (participant {r.participant}, condition "
                              f"{canon[r.condition.casefold()]}{trial})")
            continue
        cells.setdefault((r.participant, canon[r.condition.casefold()]), []).append(r)
    if unfinished:
        shown = "; ".join(unfinished[:10]) + (f"; and {len(unfinished) - 10} more"
                                               if len(unfinished) > 10 else "")
        notes = (*notes, f"{len(unfinished)} unfinished trial(s) (completed = 0: stopped before "
                         f"the goal, so the time is not a completion time) left out of the "
                         f"analysis: {shown}")
    if rule is None:
        for (p, c), rs in cells.items():
            if len(rs) > 1:
                where = ", ".join(x.where for x in rs[1:4])
                raise DataError(
                    f"{where}: duplicate rows for participant '{p}', condition '{c}' (first at "
                    f"{rs[0].where}); name how to combine several trials with aggregate= "
                    f"(--aggregate {'|'.join(AGGREGATIONS)})")
    trials = pd.DataFrame({
        "participant": [r.participant for r in raws],
        "condition": pd.Categorical([canon[r.condition.casefold()] for r in raws],
                                    categories=list(conds), ordered=True),
        "trial": pd.array([r.trial for r in raws], dtype="string"),
        "order": pd.array([r.order for r in raws], dtype="string"),
        "time_s": [r.time_s for r in raws],
        "collisions": [r.collisions for r in raws],
        "source": [r.where for r in raws],
        "completed": [r.completed for r in raws],
    })
    order = {p: i for i, p in enumerate(participants)}
    rows = []
    for (p, c), rs in cells.items():
        t = [x.time_s for x in rs]
        k = [x.collisions for x in rs]
        if rule is not None and len(rs) > 1:
            t_val, k_val = _agg(t, rule["time_s"]), _agg(k, rule["collisions"])
        else:
            t_val, k_val = t[0], k[0]
        rows.append((order[p], conds.index(c), p, c, t_val, k_val, len(rs)))
    rows.sort()
    data = pd.DataFrame({
        "participant": [r[2] for r in rows],
        "condition": pd.Categorical([r[3] for r in rows], categories=list(conds), ordered=True),
        "time_s": [float(r[4]) for r in rows],
        "collisions": [float(r[5]) for r in rows],
        "n_trials": [int(r[6]) for r in rows],
    })
    return TrialTable(data=data, trials=trials, conditions=conds,
                      participants=tuple(participants), sources=tuple(sources),
                      formats=tuple(formats), aggregate=aggregate, notes=tuple(notes),
                      unfinished=tuple(unfinished))


def _agg(values: list[float], how: str) -> float:
    import statistics

    if how == "mean":
        return math.fsum(values) / len(values)
    if how == "sum":
        return math.fsum(values)
    if how == "median":
        return float(statistics.median(values))
    if how == "min":
        return min(values)
    if how == "max":
        return max(values)
    if how == "first":
        return values[0]
    return values[-1]


def load_trials(paths: str | os.PathLike | Iterable[str | os.PathLike] | pd.DataFrame, *,
                aggregate: str | Mapping[str, str] | None = None,
                conditions: Sequence[str] | None = None) -> TrialTable:
    """Read one or several trial files into a validated :class:`TrialTable`.

    Parameters
    ----------
    paths : path, iterable of paths, or pandas.DataFrame
        CSV files in the long, wide or log format (detected per file from its header; the
        delimiter ``,``, ``;`` or tab is detected too). Several files are concatenated.
        A DataFrame is read with the same rules, its columns as the header (messages name
        ``<frame>:row N``, N the 0-based position); a missing value in a label column is an
        error naming the row, never the label ``'nan'``.
    aggregate : {'mean', 'median', 'sum', 'min', 'max', 'first', 'last'} or dict, optional
        How to combine several trials of one participant x condition, for time and collisions
        alike, or per column as ``{"time_s": "mean", "collisions": "sum"}``. ``None`` (default)
        makes several trials an error: averaging is never silent. ``"mean"`` gives the mean
        time and mean collisions, so the penalised score is the mean of the per-trial scores.
    conditions : sequence of str, optional
        Condition labels in the order to analyse them (matched case-insensitively; the given
        spelling is used). Default: the order the sources give (a wide table's header, a long
        table's rows), spelled as first seen.

    Returns
    -------
    TrialTable

    Raises
    ------
    DataError
        A missing, empty or unreadable file; malformed CSV (a quote never closed); an unknown
        format; a missing required column; a missing label; a non-numeric or negative time;
        negative or non-integer collisions; a malformed ``T (C)`` cell; duplicate participant
        x condition rows without ``aggregate``. The message names the file, the line and the
        column.
    ParameterError
        ``paths`` is neither a path, a list of paths nor a DataFrame.

    Notes
    -----
    Incomplete blocks (a participant without a value for some condition) are kept here; the
    analysis drops them listwise, with a warning (see :func:`assistme_study.analyse`).

    Examples
    --------
    >>> import assistme_study as am
    >>> trials = am.load_trials("data/paper_trials_long.csv")
    >>> trials.conditions
    ('NA', 'RB', 'ASC')
    >>> trials.wide("time_s").loc["4"].tolist()
    [110.0, 172.0, 148.0]
    """
    if _is_frame(paths):
        frame = _frame_input(paths)
        header, rows = _frame_rows(frame, "<frame>")
        fmt, raws, order = _parse("<frame>", "<frame>:columns", header, rows)
        return _assemble(raws, conditions=conditions, aggregate=aggregate,
                         sources=("<frame>",), formats=(fmt,), order=order)
    if isinstance(paths, str | os.PathLike):
        paths = [paths]
    elif isinstance(paths, bytes) or not isinstance(paths, Iterable):
        raise ParameterError(f"paths must be a path, a list of paths or a pandas DataFrame, "
                             f"got {_short(paths)}")
    paths = list(paths)
    for p in paths:
        if not isinstance(p, str | os.PathLike):
            raise ParameterError(f"paths: expected file paths, got {_short(p)}")
    paths = [os.fspath(p) for p in paths]
    if not paths:
        raise ParameterError("paths: no file given")
    seen: dict[str, str] = {}
    for p in paths:  # one file twice would read as duplicate rows of itself
        key = os.path.realpath(p)
        if key in seen:
            raise ParameterError(f"{p}: given twice" + (f" (also as {seen[key]})"
                                                        if seen[key] != p else ""))
        seen[key] = p
    raws: list[_Raw] = []
    formats = []
    order: list[str] = []
    for p in paths:
        fmt, rs, conds = _read_file(p)
        formats.append(fmt)
        raws.extend(rs)
        order.extend(conds)
    return _assemble(raws, conditions=conditions, aggregate=aggregate, sources=paths,
                     formats=formats, order=order)


def _short(value) -> str:
    """``None``, or the value's repr (shortened) and type: ``3 (int)``."""
    if value is None:
        return "None"
    text = repr(value)
    text = text if len(text) <= 60 else text[:57] + "..."
    return f"{text} ({type(value).__name__})"


def trials_from_frame(frame: pd.DataFrame, *, participant: str = "participant",
                      condition: str = "condition", time: str = "time_s",
                      collisions: str = "collisions", aggregate=None,
                      conditions: Sequence[str] | None = None,
                      name: str = "<frame>", order: str | None = "order") -> TrialTable:
    """Build a :class:`TrialTable` from an in-memory long DataFrame (same validation).

    The four named columns are read with the rules of a long CSV file. Row numbers in
    messages are 0-based DataFrame positions, shown as ``<frame>:row N``. A missing
    participant or condition (NaN, None) is an error naming the row: pandas reads the label
    ``NA`` as NaN unless told ``keep_default_na=False``. For any of the three file formats
    in a DataFrame, see :func:`load_trials`. ``order`` names the column of the presentation
    order (a position, or the participant's sequence of conditions), used when present.
    """
    if not _is_frame(frame):
        raise ParameterError(f"frame must be a pandas DataFrame, got {_short(frame)}")
    names = {"participant": participant, "condition": condition, "time_s": time,
             "collisions": collisions}
    for col in names.values():
        if col not in frame.columns:
            raise DataError(f"{name}: missing required column '{col}'")
    if order is not None and order in frame.columns:
        names["order"] = order
    sub = frame.loc[:, list(names.values())]
    header, rows = _frame_rows(sub, name, labels={0: "participant", 1: "condition"})
    raws = _read_long(name, f"{name}:columns", header, rows,
                      {canon: i for i, canon in enumerate(names)})
    return _assemble(raws, conditions=conditions, aggregate=aggregate, sources=(name,),
                     formats=("frame",))
