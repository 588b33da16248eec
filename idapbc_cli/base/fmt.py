"""Text of a system file inside markdown: the one escaper of the markdown outputs.

This module owns how a file's own text (its ``name``, ``description`` and
``source``, a file name, an error message) is put into ``report``, ``report
--github``, ``sweep --format md`` and the Jupyter markdown of a result.  That text
is untrusted (it arrives in pull requests), so it must stay text: no new
heading, list, code fence or table row from a newline, no raw HTML
(``</details>``, ``<script>``, ``<!--``) and no link.  Text without markdown
structure is returned unchanged, so reports of ordinary files keep their bytes.
"""

from __future__ import annotations

import os
import re
from urllib.parse import quote

__all__ = ["md_cell", "md_code", "md_fence", "md_inline", "md_link", "md_text"]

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
