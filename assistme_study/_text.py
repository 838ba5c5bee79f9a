"""Cell- and label-level text formatting every layer uses: rounding (:func:`fixed`, :func:`fmt`)
and labels from the data shown as what they are (:func:`visible`, :func:`md_inline`).

It sits at the bottom of the package (it imports nothing of it), so the simulator, the power
planner and the command line format numbers and labels exactly as the report's tables do;
:mod:`assistme_study.report.tables` re-exports these names.
"""

from __future__ import annotations

import math
import re
from typing import Any

__all__ = ["FIXED_MAX", "fixed", "fmt", "md_inline", "visible"]

_P_COLUMNS = {"pvalue", "p_adj", "f_pvalue", "exact_pvalue", "posthoc_min_p"}


#: p-value column -> the statistic column whose infinity makes a p of 0 "degenerate"
_P_STAT = {"pvalue": "statistic", "p_adj": "statistic", "f_pvalue": "f_statistic",
           "posthoc_min_p": "posthoc_degenerate"}


#: From this magnitude on :func:`fixed` writes scientific notation: a double's units digit is
#: no longer exact above 2**53 (about 9.0e15), and 1e308 in fixed point is 309 digits.
FIXED_MAX = 1e15


def fixed(x: float, places: int) -> str:
    """``x`` with ``places`` decimals, a half rounded away from zero on the decimal value
    (the APA convention, and what a reader rounding the printed table by hand gets):
    ``fixed(-35.25, 1) == '-35.3'``, ``fixed(2.675, 2) == '2.68'`` (``f"{2.675:.2f}"`` gives
    ``'2.67'``: the binary double below 2.675 and round-half-even). The decimal value is the
    shortest text that reads back as the same double (``repr``). Every fixed-point number of
    the report, the text output and the APA strings goes through here; never ``-0``.
    Magnitudes of :data:`FIXED_MAX` and above are written in scientific notation with
    ``places`` decimals in the mantissa (the same rounding), not as hundreds of digits.
    Below that, ``x`` is first read at 10 significant digits (what the report's tables carry),
    so a half that only the last bits of one machine's arithmetic moved (``-25.249999999999996``
    for ``-25.25``) rounds the same on every machine.

    >>> fixed(-25.249999999999996, 1), fixed(-25.25, 1), fixed(0.3049999999, 2)
    ('-25.3', '-25.3', '0.30')
    >>> fixed(-35.25, 1), fixed(-22.75, 1), fixed(0.125, 2), fixed(-0.04, 1)
    ('-35.3', '-22.8', '0.13', '0.0')
    >>> fixed(5e307, 2), fixed(-1.25e20, 1), fixed(999999999999999.0, 0)
    ('5.00e+307', '-1.3e+20', '999999999999999')
    """
    from decimal import ROUND_HALF_UP, Context, Decimal

    x = float(x)
    if not math.isfinite(x):
        return f"{x:.{places}f}"
    if abs(x) >= FIXED_MAX:
        from decimal import localcontext

        with localcontext(Context(prec=400, rounding=ROUND_HALF_UP)):
            return f"{Decimal(repr(x)):.{places}e}"
    if abs(x) < 10.0 ** (9 - places) and x != int(x):
        x = float(f"{x:.9e}")  # a half made by the last bits: decided at 10 digits
    q = Decimal(repr(x)).quantize(Decimal(1).scaleb(-places), rounding=ROUND_HALF_UP,
                                  context=Context(prec=400))
    if q == 0:
        q = abs(q)
    return f"{q:.{places}f}"


def fmt(value: Any, column: str = "", digits: int = 4, row: dict | None = None) -> str:
    """Format one cell for display.

    A p-value of exactly 0 prints as ``0 (degenerate)`` when its statistic in the same
    ``row`` is infinite (a zero-variance test), and as ``< 1e-300`` otherwise (underflow).
    """
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, list | tuple):
        return ", ".join(fmt(v, "", digits) for v in value) if value else "none"
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    try:
        x = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(x):
        return "—"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if column == "toolkit" and x == 0 and (row or {}).get("degenerate") in (True,):
        return "0 (degenerate)"   # the paper comparison's p of a degenerate Conover test
    if column in _P_COLUMNS:
        if x == 0:
            stat = (row or {}).get(_P_STAT.get(column, ""))
            degenerate = stat is True or (isinstance(stat, int | float)
                                          and not isinstance(stat, bool) and math.isinf(stat))
            return "0 (degenerate)" if degenerate else "< 1e-300"
        return f"{x:.3g}" if x < 0.001 else fixed(x, 4)
    if x == int(x) and abs(x) < 1e12:
        return str(int(x))
    if abs(x) < 1e-3 or abs(x) >= 1e5:
        return f"{x:.{digits}g}"
    out = fixed(x, digits).rstrip("0").rstrip(".")
    return "0" if out == "-0" else out


#: ``<`` that would open raw HTML in CommonMark (a tag, a closing tag, a comment, ``<?``)
_RAW_HTML = re.compile(r"<(?=[A-Za-z/!?])")
#: ``&`` that would start a character reference (``&lt;``, ``&#60;``, ``&#x3c;``)
_ENTITY = re.compile(r"&(?=#?[0-9A-Za-z]+;)")
#: characters that are markup wherever they stand (code, emphasis, strikethrough, maths,
#: table cells); ``\`` first, so escapes stay single
_ALWAYS = re.compile(r"([\\`*~$|])")
#: ``]`` that would close a link, an image, a reference or its definition: before ``(``, ``[``
#: or ``:`` ("[0, 17]" stays as written; a ``[x]`` alone is a link only with a definition,
#: and no definition can come out of a label)
_CLOSE = re.compile(r"\](?=[(\[:])")
#: ``_`` that could open or close emphasis: not between two letters or digits
_UNDERSCORE = re.compile(r"(?<![^\W_])_|_(?![^\W_])")
#: what opens a block at the start of a line: a heading, a quote, a list item (bullet or
#: ordered), a rule or setext underline (a line of ``-``/``=``)
_BLOCK_START = re.compile(r"^(?:#{1,6}(?=[ \t]|$)|>|[-+](?=[ \t]|$)|\d{1,9}(?=[.)](?:[ \t]|$))"
                          r"|[-=][-= \t]*$)")
#: control and invisible format characters (line breaks, tabs, bidi overrides, zero widths)
_INVISIBLE = re.compile("[\x00-\x1f\x7f-\x9f\u00ad\u061c\u180e\u200b-\u200f\u2028-\u202e"
                        "\u2060-\u206f\ufeff\ufff9-\ufffb]")
_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def visible(text: object) -> str:
    r"""``text`` with its control and invisible characters written out: a line break as
    ``\n``, a tab as ``\t``, others as ``\xNN`` or ``\uNNNN``.

    Used wherever a label from the data is shown (text tables, Markdown, figures), so a label
    is one line and reads as what it is: ``'two\nlines'`` is not ``'two lines'``.

    >>> print(visible("two\nlines\tand a tab"))
    two\nlines\tand a tab
    """
    s = str(text)
    if not _INVISIBLE.search(s):
        return s

    def one(m: re.Match) -> str:
        ch = m.group(0)
        if ch in _NAMED:
            return _NAMED[ch]
        return f"\\x{ord(ch):02x}" if ord(ch) < 0x100 else f"\\u{ord(ch):04x}"

    return _INVISIBLE.sub(one, s)


def md_inline(text: object, *, brackets: bool = False) -> str:
    """``text`` (a label, a file name, a sentence holding them) as literal inline Markdown.

    Whatever the text holds renders as that text in CommonMark and GitHub-flavoured Markdown,
    in a paragraph, a list item, a quote or a table cell: no link, image, emphasis, code,
    strikethrough, maths, raw HTML, character reference, heading, quote, list or table column
    comes out of it. Control characters are shown (:func:`visible`), so a line break cannot end
    a list item or a table row. Characters are escaped only where they would be markup, so
    "p < 0.05", "p_adj", "[0, 17)" and "CI [1, 2]" read as written in the file too;
    ``brackets`` escapes every ``[`` and ``]`` (inside an image's alt text).
    """
    s = visible(text).lstrip(" ")
    s = _ALWAYS.sub(r"\\\1", s)
    s = s.replace("]", "\\]") if brackets else _CLOSE.sub(r"\\]", s)
    s = _UNDERSCORE.sub(r"\\_", s)
    s = _ENTITY.sub("&amp;", s)
    s = _RAW_HTML.sub("&lt;", s)
    if brackets:
        s = s.replace("[", "\\[")
    m = _BLOCK_START.match(s)
    if m:  # a backslash before the marker (after the digits of '1.') keeps the line inline
        cut = m.end() if s[:1].isdigit() else 0
        s = f"{s[:cut]}\\{s[cut:]}"
    return s
