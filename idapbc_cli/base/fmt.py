"""Text formatting: numbers for people, and the one escaper of the markdown outputs.

Numbers: :func:`fmt_num` (exact rationals as ``p/q``, others to significant
figures), :func:`num` (integers as such) and :func:`fmt_compact` (short
exponents) serve the text, markdown and JSON renderers and the golden files;
:func:`fmt_short` names a value of any magnitude (``1e+999``) in a message.

Markdown: this module owns how a file's own text (its ``name``, ``description`` and
``source``, a file name, an error message) is put into ``report``, ``report
--github``, ``sweep --format md`` and the Jupyter markdown of a result.  That text
is untrusted (it arrives in pull requests), so it must stay text: no new
heading, list, code fence or table row from a newline, no raw HTML
(``</details>``, ``<script>``, ``<!--``) and no link.  Text without markdown
structure is returned unchanged, so reports of ordinary files keep their bytes.
"""

from __future__ import annotations

import decimal
import math
import os
import re
from urllib.parse import quote

import sympy as sp

__all__ = ["cell", "exact_and_float", "fmt_compact", "fmt_num", "fmt_short", "matrix_text", "md_cell", "md_code", "md_fence", "md_inline", "md_link", "md_text", "num"]

_LINE_BREAKS = re.compile(r"\r\n|[\r\n\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029]")
#: A line that begins like a block: heading, list item, fence, rule, table row, quote, link definition.
_BLOCK_START = re.compile(r"^(?:[#=+\-*_~`|\[>]|\d{1,9}[.)])")
_ENTITY = re.compile(r"&(?=[A-Za-z#])")
#: ``<`` that opens an HTML tag, comment, declaration or processing instruction (CommonMark);
#: ``k < 1`` stays as it is.
_TAG = re.compile(r"<(?=[A-Za-z/!?])")


def _line(text: str) -> str:
    text = _ENTITY.sub("&amp;", text.strip())
    # A backtick could open a code span that a later one (a file name's code span on the
    # same line) closes, leaving that file name outside it: every backtick is escaped.
    text = _TAG.sub("&lt;", text).replace("](", "]\\(").replace("`", "\\`")
    m = _BLOCK_START.match(text)
    if m is None:
        return text
    if m.group()[-1] in ".)":  # "1." and "1)" start a list: escape the punctuation
        k = m.end() - 1
        return text[:k] + "\\" + text[k:]
    return "\\" + text


def md_text(text: str) -> str:
    """Untrusted text as markdown paragraph text, its lines kept.

    Each line is stripped; ``<`` before a letter, ``/``, ``!`` or ``?`` and ``&``
    before a name become entities (no HTML tag, comment or entity), ``](`` is escaped (no inline link), and a line that
    would begin a block (``#``, ``-``, ``+``, ``=``, ``*``, ``_``, ``~``, a backtick,
    ``|``, ``[``, ``>``, ``1.``) gets a backslash.

    Parameters
    ----------
    text
        The text, possibly of several lines.

    Returns
    -------
    str
    """
    return "\n".join(_line(ln) for ln in _LINE_BREAKS.split(text.strip()))


def md_inline(text: str) -> str:
    """Untrusted text for one line: a heading, a title (as :func:`md_text`, its lines
    joined with spaces)."""
    return " ".join(ln for ln in (_line(x) for x in _LINE_BREAKS.split(text.strip())) if ln)


def md_cell(text: str) -> str:
    """Untrusted text for a table cell: :func:`md_inline` with ``|`` escaped."""
    return md_inline(text).replace("|", "\\|")


def md_code(text: str) -> str:
    """Untrusted text as an inline code span (a file name): one line, a fence of
    backticks longer than any run inside it, ``|`` escaped for table cells."""
    one = " ".join(_LINE_BREAKS.split(text)).replace("|", "\\|")
    runs = [len(r) for r in re.findall(r"`+", one)]
    fence = "`" * (max(runs, default=0) + 1)
    pad = " " if one.startswith("`") or one.endswith("`") else ""
    return f"{fence}{pad}{one}{pad}{fence}"


def md_fence(text: str) -> list[str]:
    """Untrusted text as a fenced code block (lines): the fence is longer than any run
    of backticks inside it, so the text cannot close it."""
    runs = [len(r) for r in re.findall(r"`{3,}", text)]
    fence = "`" * max(3, max(runs, default=0) + 1)
    return [fence, *_LINE_BREAKS.split(text), fence]


def md_link(target: str) -> str:
    """A relative file name as a link target: its bytes percent-encoded (spaces,
    parentheses, bytes that are not UTF-8), so the link reaches the file and cannot
    end early.  ``report-1-pendubot-min-eig.png`` stays as it is."""
    return quote(os.fsencode(target), safe="/")


# ---------------------------------------------------------------------------- numbers

_NOT_FINITE = (sp.zoo, sp.oo, sp.S.NegativeInfinity, sp.nan)


def fmt_num(x: sp.Expr | float, digits: int = 6) -> str:
    """Short text for a number: exact rationals as ``p/q``, others to ``digits`` s.f.

    Values that are not finite print as sympy writes them (``zoo``, ``nan``),
    complex ones as ``a+bi``.
    """
    if isinstance(x, sp.Basic):
        if x.is_Integer:
            return str(x)
        if x.is_Rational and len(str(x)) <= 12:
            return str(x)
        if x.free_symbols or x.has(*_NOT_FINITE):
            return str(x)
        try:
            v = complex(sp.N(x, 20))
        except (TypeError, ValueError):
            return str(x)
        if v.imag != 0:
            return f"{v.real:.{digits}g}{v.imag:+.{digits}g}i"
        x = v.real
    return f"{float(x):.{digits}g}"


#: Exact rationals whose text is at most this long print as they are in :func:`fmt_short`.
_SHORT_EXACT = 15


def fmt_short(x: sp.Expr | float, digits: int = 12) -> str:
    """A number of any magnitude in at most ``digits`` significant figures, for messages.

    Exact rationals of at most 15 characters print as they are (``1000000000001``,
    ``1/3``); other exact rationals are divided out in decimal arithmetic, so a
    value beyond a double prints as ``1e+999`` or ``-1.23456789012e+1007``, never
    as its digits (a 5000-digit integer cannot even be turned into text) nor as
    ``inf``; other real numbers (``exp(1000)``) are evaluated to ``digits`` figures
    first.  Floats print as ``f"{x:.{digits}g}"``; anything else (complex, not finite,
    symbolic) as :func:`fmt_num`.

    Parameters
    ----------
    x
        A sympy number or a float.
    digits
        Significant figures (at most).

    Returns
    -------
    str
        One short line.
    """
    if isinstance(x, sp.Basic):
        with decimal.localcontext() as ctx:
            ctx.prec, ctx.Emax, ctx.Emin = digits, decimal.MAX_EMAX, decimal.MIN_EMIN
            if x.is_Rational:
                p, q = int(x.p), int(x.q)
                if abs(p) < 10**_SHORT_EXACT and q < 10**_SHORT_EXACT and len(str(x)) <= _SHORT_EXACT:
                    return str(x)
                return format((decimal.Decimal(p) / decimal.Decimal(q)).normalize(), "g")
            v = sp.N(x, digits) if x.is_number and not x.has(*_NOT_FINITE) else None
            if isinstance(v, sp.Float):  # a real number of any magnitude, such as exp(1000)
                return format((+decimal.Decimal(str(v))).normalize(), "g")
        return fmt_num(x, digits)
    return f"{float(x):.{digits}g}"


def fmt_compact(x: float, digits: int = 6) -> str:
    """``digits`` significant figures with a compact exponent (``1e6``, not ``1e+06``)."""
    s = f"{x:.{digits}g}"
    if "e" in s:
        mant, exp = s.split("e")
        s = f"{mant}e{int(exp)}"
    return s


def num(x: sp.Expr | float, digits: int = 6) -> str:
    """A number for people: integers as such, floats to ``digits`` significant figures."""
    if isinstance(x, sp.Basic):
        if x.free_symbols:
            return sp.sstr(x)
        if x.is_Integer:
            return str(x)
        x = float(sp.N(x, 30))
    if math.isfinite(x) and x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return f"{x:.{digits}g}"


def exact_and_float(x: sp.Expr, digits: int = 6) -> str:
    """``560/81 ≈ 6.9136``-style text for exact non-integers, else :func:`num`."""
    if isinstance(x, sp.Basic) and not x.free_symbols and not x.is_Integer and x.is_Rational:
        return f"{x} ≈ {num(x, digits)}"
    return num(x, digits)


def cell(x: sp.Expr, digits: int = 6) -> str:
    """A matrix entry: short exact rationals as ``p/q``, else :func:`num`."""
    if isinstance(x, sp.Basic) and x.is_Rational and len(str(x)) <= 9:
        return str(x)
    return num(x, digits)


def matrix_text(Mx: sp.Matrix, digits: int = 6) -> list[str]:
    """Rows of a matrix aligned in columns."""
    cells = [[cell(e, digits) for e in Mx.row(i)] for i in range(Mx.shape[0])]
    widths = [max(len(r[j]) for r in cells) for j in range(Mx.shape[1])]
    return ["[" + "  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) + "]" for r in cells]
