"""System files: reading YAML into located raw values.

This module owns the *syntax* of a system file: which keys exist, which are
required, what shape each value has (scalar, list, mapping, matrix), and the
position (file, line, column) of every value, so that every later error can
point at the text that caused it.  It deliberately does not interpret
expressions (that is :mod:`idapbc_cli.model.expr`) nor the mechanics (that is
:mod:`idapbc_cli.model.system`).

PyYAML implements YAML 1.1, whose implicit typing turns ``yes`` into ``True``,
``1:30`` into ``90`` and ``1e-6`` into a string.  We therefore compose the
document into nodes and resolve plain scalars ourselves: a plain scalar is
``null``, a decimal number, or expression text; booleans, sexagesimal, octal,
hexadecimal and scientific notation are errors, and so are duplicate keys.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..base.deadline import step
from ..base.errors import Position, Problem, SpecError, display_path
from .expr import reserved_reason

MAX_FILE_BYTES = 1_000_000

_DECIMAL = re.compile(r"^[-+]?(\d+(\.\d*)?|\.\d+)$")
_SCIENTIFIC = re.compile(r"^[-+]?(\d+(\.\d*)?|\.\d+)[eE][-+]?\d+$")
_BOOLEAN = re.compile(r"^(y|Y|yes|Yes|YES|n|N|no|No|NO|true|True|TRUE|false|False|FALSE|on|On|ON|off|Off|OFF)$")
_SEXAGESIMAL = re.compile(r"^[-+]?\d+(:[0-5]?\d)+(\.\d*)?$")
_OTHER_INT = re.compile(r"^[-+]?(0b[01_]+|0x[0-9a-fA-F_]+|0o?[0-7_]+|[0-9][0-9_]*_[0-9_]*)$")
_NULL = {"", "~", "null", "Null", "NULL"}
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")

#: Every key a system file may have, in the order the documentation gives them.
KEYS: tuple[str, ...] = (
    "name",
    "description",
    "source",
    "coordinates",
    "parameters",
    "M",
    "V",
    "G",
    "G_perp",
    "Md",
    "Md_inv",
    "invariants",
    "equilibrium",
    "gains",
    "Kv",
    "J2",
    "Vdn",
    "correction",
    "claim",
    "units",
)
REQUIRED: tuple[str, ...] = ("name", "coordinates", "M", "V", "G", "invariants", "equilibrium")
#: What a missing or empty ``invariants`` key adds to its error: the tool can derive them.
DERIVE_HINT = "`idapbc invariants FILE -o NEW.yaml` can derive them from (6)"
RESERVED_NAMES = frozenset({"pi", "E"})  # kept for callers; see expr.reserved_reason
#: Most coordinates (rows and columns of any matrix) a system file may have.
MAX_COORDINATES = 12
#: Most parameters a system file may declare.
MAX_PARAMETERS = 2000
# Tags the composer assigns to plain values; explicit tags such as !!python/... are refused.
_ALLOWED_TAGS = frozenset(
    "tag:yaml.org,2002:" + t
    for t in ("map", "seq", "str", "int", "float", "null", "bool", "timestamp")
)


@dataclass(frozen=True)
class Scalar:
    """One scalar value of the file with its position.

    ``value`` is ``None`` (YAML null), an ``int`` or a ``str`` holding decimal
    text or expression text; ``is_number`` tells the two string kinds apart.
    ``text_pos`` is where the characters of the value itself begin (after an
    opening quote; for a block scalar ``|`` or ``>``, at its first content
    line), so that a column inside an expression can be added to it.
    ``single_line`` is False when the value's text spans several lines of the
    file (a folded or multi-line scalar): columns inside it then do not map to
    ``text_pos`` plus an offset, and errors should point at ``pos`` instead.
    """

    value: str | None
    pos: Position
    text_pos: Position
    is_number: bool = False
    single_line: bool = True


Matrix = tuple[tuple[Scalar, ...], ...]


@dataclass(frozen=True)
class InvariantSpec:
    """One ``invariants`` entry: ``z_i(q)`` and the name of its gain."""

    expr: Scalar
    gain: str
    gain_pos: Position
    pos: Position


CLAIM_VERDICTS = ("pass", "fail")

#: The keys of ``units:``, in the order the documentation gives them.
UNIT_KEYS: tuple[str, ...] = ("coordinates", "time", "inputs", "note")
#: A unit: 1 to 32 characters of letters, digits, spaces and ``. * / ^ ( ) _ - %``.
_UNIT = re.compile(r"^[A-Za-z0-9 .*/^()_%-]{1,32}$")
#: Longest ``units.note``.
MAX_UNITS_NOTE = 400


@dataclass(frozen=True)
class Units:
    """``units:``: what the numbers of the file are measured in (docs/system-file.md, "Units").

    Attributes
    ----------
    coordinates : tuple of (str, str)
        Coordinate name and its unit, for the coordinates the file names (in file order).
    time : str or None
        The unit of time.
    inputs : tuple of str or None
        The unit of each input u_j (one per column of G).
    note : str or None
        Free text: the normalization, or why a unit is not stated (whitespace collapsed).
    """

    coordinates: tuple[tuple[str, str], ...] = ()
    time: str | None = None
    inputs: tuple[str, ...] | None = None
    note: str | None = None

    def coordinate(self, name: str) -> str | None:
        """The unit of coordinate ``name``, or None when the file does not state it."""
        return dict(self.coordinates).get(name)


@dataclass(frozen=True)
class Claim:
    """What the source (e.g. the paper) claims for this design, for comparison tables."""

    verdict: str
    case: str
    text: str


@dataclass(frozen=True)
class SystemSpec:
    """A system file as located raw values; nothing interpreted yet."""

    path: str
    name: str
    description: str
    source: str
    coordinates: tuple[tuple[str, Position], ...]
    parameters: tuple[tuple[str, Scalar, Position], ...]
    M: Matrix
    V: Scalar
    G: Matrix
    G_perp: Matrix | None
    Md: Matrix | None
    Md_inv: Matrix | None
    invariants: tuple[InvariantSpec, ...]
    equilibrium: tuple[tuple[str, Scalar, Position], ...]
    gains: tuple[tuple[str, Scalar, Position], ...] | None
    Kv: Matrix | None
    J2: Matrix | None
    Vdn: Scalar | None
    claim: Claim | None = None
    key_pos: dict[str, Position] = field(default_factory=dict)
    problems: tuple[Problem, ...] = ()
    #: ``correction:``: None (absent), ``"min-norm"``, or an explicit m x n matrix C.
    correction: Matrix | str | None = None
    #: Where the value of ``correction:`` begins (errors about C point here).
    correction_pos: Position | None = None
    #: ``units:`` (None: the file states no units).
    units: Units | None = None


def _pos(path: str, mark: yaml.Mark) -> Position:
    return Position(path, mark.line + 1, mark.column + 1)


def name_problem(value: object) -> str | None:
    """Why ``value`` cannot be a declared name (coordinate, parameter, gain), or None when it can.

    The one rule for every name that reaches generated code (the YAML reader,
    ``System.from_sympy`` and the exporter of ``idapbc controller`` apply it):
    a letter, then letters, digits or ``_``, and not reserved
    (:func:`idapbc_cli.model.expr.reserved_reason`).

    Parameters
    ----------
    value
        The candidate name (anything: a non-string is refused).

    Returns
    -------
    str or None
        The message (without the place), or None for a valid name.
    """
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        shown = value if isinstance(value, str) else "a collection"
        return f"expected a name (a letter, then letters, digits or _), found {shown!r}"
    why = reserved_reason(value)
    if why is None:
        return None
    if value in RESERVED_NAMES:
        return f"'{value}' is a reserved constant and cannot be redefined"
    return f"'{value}' is reserved ({why}) and cannot be declared"


@dataclass
class _Reader:
    """Walks composed YAML nodes, collecting every independent problem."""

    path: str
    problems: list[Problem] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)

    def error(self, node: yaml.Node | Position, message: str) -> None:
        pos = node if isinstance(node, Position) else _pos(self.path, node.start_mark)
        self.problems.append(Problem(message, pos))

    def pos(self, node: yaml.Node) -> Position:
        return _pos(self.path, node.start_mark)

    # -- scalars ---------------------------------------------------------
    def scalar(self, node: yaml.Node, what: str, *, allow_null: bool = False) -> Scalar | None:
        if not isinstance(node, yaml.ScalarNode):
            kind = "a list" if isinstance(node, yaml.SequenceNode) else "a mapping"
            self.error(node, f"{what}: expected a number or an expression, found {kind}")
            return None
        pos = self.pos(node)
        text = node.value
        if node.style in ("'", '"'):
            one_line = node.start_mark.line == node.end_mark.line
            return Scalar(text, pos, pos.shifted(1), is_number=False, single_line=one_line)
        if node.style in ("|", ">"):
            return self.block_scalar(node, pos)
        stripped = text.strip()
        if stripped in _NULL:
            if not allow_null:
                self.error(node, f"{what}: expected a number or an expression, found null")
                return None
            return Scalar(None, pos, pos)
        if _BOOLEAN.match(stripped):
            self.error(
                node,
                f"{what}: found boolean-like '{stripped}' where a number or expression belongs"
                " (YAML 1.1 reads it as a boolean); quote it if it is a name",
            )
            return None
        if _SCIENTIFIC.match(stripped):
            self.error(
                node,
                f"{what}: scientific notation '{stripped}' is not accepted"
                " (YAML 1.1 reads it inconsistently); write a decimal such as 0.000001"
                " or a fraction such as \"1/1000000\"",
            )
            return None
        if _SEXAGESIMAL.match(stripped):
            self.error(
                node, f"{what}: '{stripped}' is a YAML 1.1 base-60 number; quote it or write a decimal"
            )
            return None
        if _OTHER_INT.match(stripped):
            self.error(
                node,
                f"{what}: '{stripped}' is an octal, hexadecimal, binary or underscored number"
                " in YAML 1.1; write a plain decimal",
            )
            return None
        if stripped.lower() in (".inf", "+.inf", "-.inf", ".nan"):
            self.error(node, f"{what}: '{stripped}' is not a finite number")
            return None
        return Scalar(
            stripped,
            pos,
            pos,
            is_number=bool(_DECIMAL.match(stripped)),
            single_line=node.start_mark.line == node.end_mark.line,
        )

    def block_scalar(self, node: yaml.ScalarNode, pos: Position) -> Scalar:
        """A ``|`` or ``>`` scalar, its text located at its first content line."""
        text = str(node.value)
        first = node.start_mark.line + 1  # 0-based index of the line after the indicator
        last = node.end_mark.line if node.end_mark.column == 0 else node.end_mark.line + 1
        content = [i for i in range(first, min(last, len(self.lines))) if self.lines[i].strip()]
        if not content:
            return Scalar(text, pos, Position(pos.file, pos.line + 1, pos.col), single_line=False)
        src = self.lines[content[0]]
        # Leading spaces kept in the value (explicit indentation indicator) are not indentation.
        indent = len(src) - len(src.lstrip(" ")) - (len(text) - len(text.lstrip(" ")))
        start = Position(pos.file, content[0] + 1, indent + 1)
        # Leading blank lines stay in the value as newlines: offsets no longer map.
        one_line = len(content) == 1 and "\n" not in text.rstrip("\n")
        return Scalar(text, pos, start, single_line=one_line)

    def text(self, node: yaml.Node, what: str) -> str | None:
        if not isinstance(node, yaml.ScalarNode) or (
            node.style is None and node.value.strip() in _NULL
        ):
            self.error(node, f"{what}: expected text")
            return None
        return str(node.value)

    def name(self, node: yaml.Node, what: str) -> str | None:
        value = node.value if isinstance(node, yaml.ScalarNode) else None
        problem = name_problem(value)
        if problem is not None:
            self.error(node, f"{what}: {problem}")
            return None
        return str(value)

    # -- collections -----------------------------------------------------
    def mapping(self, node: yaml.Node, what: str) -> list[tuple[yaml.Node, yaml.Node]] | None:
        if not isinstance(node, yaml.MappingNode):
            self.error(node, f"{what}: expected a mapping (name: value)")
            return None
        seen: dict[str, yaml.Node] = {}
        out: list[tuple[yaml.Node, yaml.Node]] = []
        for k, v in node.value:
            key = k.value if isinstance(k, yaml.ScalarNode) else None
            if key is not None and key in seen:
                first = seen[key].start_mark
                self.error(
                    k, f"duplicate key '{key}' in {what} (first given at line {first.line + 1})"
                )
                continue
            if key is not None:
                seen[key] = k
            out.append((k, v))
        return out

    def sequence(self, node: yaml.Node, what: str) -> list[yaml.Node] | None:
        if not isinstance(node, yaml.SequenceNode):
            self.error(node, f"{what}: expected a list")
            return None
        return list(node.value)

    def matrix(self, node: yaml.Node, what: str) -> Matrix | None:
        """A list of rows; a bare list of scalars is read as one column vector."""
        rows = self.sequence(node, f"{what} (a list of rows)")
        if rows is None:
            return None
        if not rows:
            self.error(node, f"{what}: the matrix has no rows")
            return None
        if len(rows) > MAX_COORDINATES:
            self.error(node, f"{what}: {len(rows)} rows; the limit is {MAX_COORDINATES}")
            return None
        if all(isinstance(r, yaml.ScalarNode) for r in rows):
            # A flat list: a column vector [a, b] means [[a], [b]].
            col = [self.scalar(r, f"{what} entry") for r in rows]
            if any(c is None for c in col):
                return None
            return tuple((c,) for c in col if c is not None)
        out: list[tuple[Scalar, ...]] = []
        width: int | None = None
        ok = True
        for i, r in enumerate(rows):
            entries = self.sequence(r, f"{what} row {i + 1}")
            if entries is None:
                ok = False
                continue
            if len(entries) > MAX_COORDINATES:
                self.error(r, f"{what}: row {i + 1} has {len(entries)} entries; the limit is {MAX_COORDINATES}")
                return None
            if width is None:
                width = len(entries)
            elif len(entries) != width:
                self.error(
                    r, f"{what}: row {i + 1} has {len(entries)} entries, row 1 has {width}"
                )
                ok = False
                continue
            vals = [self.scalar(e, f"{what}[{i + 1},{j + 1}]") for j, e in enumerate(entries)]
            if any(v is None for v in vals):
                ok = False
                continue
            out.append(tuple(v for v in vals if v is not None))
        if not ok:
            return None
        if width == 0:
            self.error(node, f"{what}: rows are empty")
            return None
        return tuple(out)

    def claim(self, node: yaml.Node) -> Claim | None:
        items = self.mapping(node, "claim")
        if items is None:
            return None
        fields: dict[str, str] = {}
        for k, v in items:
            key = k.value if isinstance(k, yaml.ScalarNode) else ""
            if key not in ("verdict", "case", "text"):
                self.error(k, f"claim: unknown key '{key}' (valid keys: verdict, case, text)")
                continue
            t = self.text(v, f"claim.{key}")
            if t is not None:
                fields[key] = t
        verdict = fields.get("verdict", "")
        if verdict not in CLAIM_VERDICTS:
            self.error(node, f"claim.verdict: expected one of {', '.join(CLAIM_VERDICTS)}, found '{verdict}'")
            return None
        return Claim(verdict, fields.get("case", ""), fields.get("text", ""))

    def named_scalars(
        self, node: yaml.Node, what: str, *, allow_null: bool = False
    ) -> tuple[tuple[str, Scalar, Position], ...] | None:
        items = self.mapping(node, what)
        if items is None:
            return None
        out = []
        for k, v in items:
            name = self.name(k, f"{what} key")
            val = self.scalar(v, f"{what} '{k.value}'", allow_null=allow_null)
            if name is not None and val is None and allow_null:
                # Keep the name declared (as a free symbol): its problem is already reported,
                # and expressions that use it should not get a second "unknown name".
                val = Scalar(None, self.pos(v), self.pos(v))
            if name is not None and val is not None:
                out.append((name, val, self.pos(k)))
        return tuple(out)


def _closest(word: str, options: tuple[str, ...]) -> str:
    import difflib

    near = difflib.get_close_matches(word, options, n=1)
    return f"; did you mean '{near[0]}'?" if near else ""


def _correction(rd: _Reader, node: yaml.Node | None) -> tuple[Matrix | str | None, Position | None]:
    """``correction: min-norm`` or an explicit C (a list of rows); see docs/method.md, "The exactness correction"."""
    if node is None:
        return None, None
    pos = rd.pos(node)
    if isinstance(node, yaml.ScalarNode):
        if node.value.strip() == "min-norm":
            return "min-norm", pos
        rd.error(node, f"correction: expected 'min-norm' or a matrix C (a list of rows), found '{node.value.strip()}'")
        return None, pos
    return rd.matrix(node, "correction"), pos


_SURROGATE = re.compile("[\ud800-\udfff]")


def _unit(rd: _Reader, node: yaml.Node, what: str) -> str | None:
    if not isinstance(node, yaml.ScalarNode) or (node.style is None and node.value.strip() in _NULL):
        rd.error(node, f"{what}: expected a unit such as rad, m, s or N*m (text)")
        return None
    text = str(node.value)
    if not _UNIT.match(text) or text != text.strip():
        shown = text if len(text) <= 40 else text[:37] + "..."
        rd.error(
            node,
            f"{what}: {shown!r} is not a unit: expected 1 to 32 characters of letters, digits,"
            " spaces and . * / ^ ( ) _ - % (e.g. rad, m, s, N*m, 1 for dimensionless)",
        )
        return None
    return text


def _units(
    rd: _Reader, node: yaml.Node, coords: Sequence[tuple[str, Position]], m: int | None
) -> Units | None:
    """``units:`` read and validated: known keys, known coordinates, one unit per input."""
    items = rd.mapping(node, "units")
    if items is None:
        return None
    if not items:
        rd.error(node, f"units: the mapping is empty; give at least one of {', '.join(UNIT_KEYS)}")
        return None
    order = [c for c, _ in coords]
    out: dict[str, Any] = {}
    ok = True
    for k, v in items:
        key = k.value if isinstance(k, yaml.ScalarNode) else ""
        if key not in UNIT_KEYS:
            rd.error(k, f"units: unknown key '{key}'{_closest(key, UNIT_KEYS)} (valid keys: {', '.join(UNIT_KEYS)})")
            ok = False
        elif key == "coordinates":
            entries = rd.mapping(v, "units.coordinates")
            if entries is None:
                ok = False
                continue
            pairs = []
            for ck, cv in entries:
                cname = ck.value if isinstance(ck, yaml.ScalarNode) else ""
                if cname not in order:
                    rd.error(ck, f"units.coordinates: '{cname}' is not a coordinate (coordinates: {', '.join(order)})")
                    ok = False
                    continue
                unit = _unit(rd, cv, f"units.coordinates '{cname}'")
                if unit is None:
                    ok = False
                    continue
                pairs.append((cname, unit))
            out["coordinates"] = tuple(sorted(pairs, key=lambda kv: order.index(kv[0])))
        elif key == "time":
            unit = _unit(rd, v, "units.time")
            ok = ok and unit is not None
            out["time"] = unit
        elif key == "inputs":
            seq = rd.sequence(v, "units.inputs")
            if seq is None:
                ok = False
                continue
            found = [_unit(rd, e, f"units.inputs[{i + 1}]") for i, e in enumerate(seq)]
            if any(u is None for u in found):
                ok = False
                continue
            if m is not None and len(found) != m:
                rd.error(v, f"units.inputs: {len(found)} unit(s) for {m} input(s) (one per column of G)")
                ok = False
                continue
            out["inputs"] = tuple(str(u) for u in found)
        else:
            text = rd.text(v, "units.note")
            if text is None:
                ok = False
                continue
            note = " ".join(text.split())
            if not note or len(note) > MAX_UNITS_NOTE or not note.isprintable():
                rd.error(v, f"units.note: expected 1 to {MAX_UNITS_NOTE} printable characters, found {len(note)}")
                ok = False
                continue
            out["note"] = note
    return Units(**out) if ok else None


def _iter_nodes(node: yaml.Node) -> Iterator[yaml.Node]:
    """Every distinct node once, in document order.

    Iterative and visiting each node once, because aliases make the node graph
    a DAG (``&a [x, x]``, ``&b [*a, *a]``, ... grows exponentially when walked
    as a tree) or even cyclic (``&a [*a]``).
    """
    seen: set[int] = set()
    stack = [node]
    while stack:
        n = stack.pop()
        if id(n) in seen:
            continue
        seen.add(id(n))
        yield n
        if isinstance(n, yaml.SequenceNode):
            stack.extend(reversed(n.value))
        elif isinstance(n, yaml.MappingNode):
            for k, v in reversed(n.value):
                stack.extend((v, k))


def parse_spec(
    text: str, path: str = "<string>", *, partial: bool = False, require_invariants: bool = True
) -> SystemSpec:
    """Read system-file text into a :class:`SystemSpec`.

    Parameters
    ----------
    text
        The YAML text.
    path
        The file name used in positions.
    partial
        When true, problems that leave the required values readable are
        returned in ``SystemSpec.problems`` instead of raised, so that
        :func:`~idapbc_cli.model.system.build_system` reports them together with its own.
    require_invariants
        When false, ``invariants`` may be missing or empty (``idapbc invariants``
        derives them); when true, either is an error that says so.

    Returns
    -------
    SystemSpec
        Located raw values.

    Raises
    ------
    SpecError
        With every independent problem found, each located by line and column.
    """
    if len(text.encode("utf-8", "replace")) > MAX_FILE_BYTES:
        raise SpecError([Problem(f"file is larger than {MAX_FILE_BYTES} bytes", Position(path, 1, 1))])
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        pos = _pos(path, mark) if mark is not None else Position(path, 1, 1)
        raise SpecError([Problem(f"invalid YAML: {exc.problem or exc.context}", pos)]) from None
    except yaml.reader.ReaderError as exc:
        before = text[: exc.position]
        line, col = before.count("\n") + 1, exc.position - (before.rfind("\n") + 1) + 1
        what = f"character {chr(exc.character)!r}" if isinstance(exc.character, int) else "a byte"
        raise SpecError([Problem(f"invalid YAML: {what} is not allowed in YAML text", Position(path, line, col))]) from None
    except yaml.YAMLError as exc:
        raise SpecError([Problem(f"invalid YAML: {exc}", Position(path, 1, 1))]) from None
    except RecursionError:
        raise SpecError(
            [Problem("invalid YAML: lists or mappings are nested too deeply", Position(path, 1, 1))]
        ) from None
    if root is None:
        raise SpecError([Problem("the file is empty; expected a mapping of system keys", Position(path, 1, 1))])
    rd = _Reader(path, lines=text.splitlines())
    for n in _iter_nodes(root):
        if n.tag not in _ALLOWED_TAGS:
            rd.error(n, f"YAML tag '{n.tag}' is not allowed in a system file")
        if isinstance(n, yaml.ScalarNode) and _SURROGATE.search(n.value):
            # A "\ud800" escape: no UTF-8 output (terminal, report, JUnit) can hold it.
            ch = _SURROGATE.search(n.value).group()  # type: ignore[union-attr]
            rd.error(n, f"the text holds the lone surrogate {ch.encode('unicode_escape').decode()}, which is not a character")
    if "!" in text:  # explicit standard tags (!!str, !!int) are refused too
        for token in yaml.scan(text, Loader=yaml.SafeLoader):
            if isinstance(token, yaml.TagToken):
                handle, suffix = token.value
                shown = f"{handle or ''}{suffix}"
                full = "tag:yaml.org,2002:" + suffix if handle == "!!" else shown
                if full in _ALLOWED_TAGS:
                    rd.error(_pos(path, token.start_mark), f"explicit YAML tag '{shown}' is not allowed in a system file")
    items = rd.mapping(root, "the system file")
    if items is None:
        raise SpecError(rd.problems)
    nodes: dict[str, yaml.Node] = {}
    key_pos: dict[str, Position] = {}
    for k, v in items:
        key = k.value if isinstance(k, yaml.ScalarNode) else str(k)
        if key not in KEYS:
            rd.error(
                k,
                f"unknown key '{key}'{_closest(key, KEYS)} (valid keys: {', '.join(KEYS)})",
            )
            continue
        nodes[key] = v
        key_pos[key] = rd.pos(k)
    top = Position(path, root.start_mark.line + 1, root.start_mark.column + 1)
    for key in REQUIRED:
        if key == "invariants" and key not in nodes and require_invariants:
            rd.error(top, f"missing required key 'invariants'; {DERIVE_HINT}")
        elif key not in nodes and key != "invariants":
            rd.error(top, f"missing required key '{key}'")
    if "Md" in nodes and "Md_inv" in nodes:
        rd.error(key_pos["Md_inv"], "give exactly one of 'Md' and 'Md_inv', not both")
    elif "Md" not in nodes and "Md_inv" not in nodes:
        rd.error(top, "missing key: give exactly one of 'Md' (desired inertia) and 'Md_inv'")

    def opt_text(key: str) -> str:
        if key not in nodes:
            return ""
        return rd.text(nodes[key], key) or ""

    def opt_matrix(key: str) -> Matrix | None:
        return rd.matrix(nodes[key], key) if key in nodes else None

    name = rd.text(nodes["name"], "name") if "name" in nodes else None
    coords: list[tuple[str, Position]] = []
    if "coordinates" in nodes:
        seq = rd.sequence(nodes["coordinates"], "coordinates")
        if seq is not None and len(seq) > MAX_COORDINATES:
            rd.error(nodes["coordinates"], f"coordinates: {len(seq)} coordinates; the limit is {MAX_COORDINATES}")
            seq = None
        listed: set[str] = set()
        for c in seq or []:
            cname = rd.name(c, "coordinates")
            if cname is None:
                continue
            if cname in listed:
                rd.error(c, f"coordinate '{cname}' is listed twice")
                continue
            listed.add(cname)
            coords.append((cname, rd.pos(c)))
        if seq is not None and not seq:
            rd.error(nodes["coordinates"], "coordinates: the list is empty")
    params = (
        rd.named_scalars(nodes["parameters"], "parameters", allow_null=True)
        if "parameters" in nodes
        else ()
    )
    if params and len(params) > MAX_PARAMETERS:
        rd.error(nodes["parameters"], f"parameters: {len(params)} parameters; the limit is {MAX_PARAMETERS}")
        params = ()
    V = rd.scalar(nodes["V"], "V") if "V" in nodes else None
    M = opt_matrix("M")
    G = opt_matrix("G")
    invariants: list[InvariantSpec] = []
    if "invariants" in nodes:
        seq = rd.sequence(nodes["invariants"], "invariants")
        if seq is not None and not seq and require_invariants:
            rd.error(
                nodes["invariants"],
                f"invariants: the list is empty; give at least one z_i(q), or {DERIVE_HINT}",
            )
        if seq is not None and len(seq) > MAX_COORDINATES:
            rd.error(nodes["invariants"], f"invariants: {len(seq)} invariants; the limit is {MAX_COORDINATES}")
            seq = None
        for i, inode in enumerate(seq or []):
            what = f"invariants[{i + 1}]"
            if isinstance(inode, yaml.ScalarNode):
                expr = rd.scalar(inode, what)
                gain_name, gain_pos = "", rd.pos(inode)
            else:
                entries = rd.mapping(inode, what)
                if entries is None:
                    continue
                fields = {k.value: (k, v) for k, v in entries if isinstance(k, yaml.ScalarNode)}
                for fk, (knode, _) in fields.items():
                    if fk not in ("expr", "gain"):
                        rd.error(
                            knode,
                            f"{what}: unknown key '{fk}'{_closest(fk, ('expr', 'gain'))}"
                            " (valid keys: expr, gain)",
                        )
                if "expr" not in fields:
                    rd.error(inode, f"{what}: missing key 'expr'")
                    continue
                expr = rd.scalar(fields["expr"][1], f"{what}.expr")
                gain_name, gain_pos = "", rd.pos(inode)
                if "gain" in fields:
                    g = rd.name(fields["gain"][1], f"{what}.gain")
                    gain_name = g or ""
                    gain_pos = rd.pos(fields["gain"][1])
            if expr is not None:
                invariants.append(InvariantSpec(expr, gain_name, gain_pos, rd.pos(inode)))
    # Default gain names: k (one invariant) or k1, k2, ...
    if invariants:
        named = []
        for i, inv in enumerate(invariants):
            if inv.gain:
                named.append(inv)
            else:
                default = "k" if len(invariants) == 1 else f"k{i + 1}"
                named.append(InvariantSpec(inv.expr, default, inv.gain_pos, inv.pos))
        invariants = named
    equilibrium = (
        rd.named_scalars(nodes["equilibrium"], "equilibrium") if "equilibrium" in nodes else None
    )
    gains = rd.named_scalars(nodes["gains"], "gains") if "gains" in nodes else None
    Vdn = rd.scalar(nodes["Vdn"], "Vdn") if "Vdn" in nodes else None
    claim = rd.claim(nodes["claim"]) if "claim" in nodes else None
    correction, correction_pos = _correction(rd, nodes.get("correction"))
    units = _units(rd, nodes["units"], coords, len(G[0]) if G else None) if "units" in nodes else None
    spec_kwargs = dict(
        G_perp=opt_matrix("G_perp"),
        Md=opt_matrix("Md"),
        Md_inv=opt_matrix("Md_inv"),
        Kv=opt_matrix("Kv"),
        J2=opt_matrix("J2"),
    )
    description, source = opt_text("description"), opt_text("source")
    # Problems that leave the required values readable (an unknown key, a bad optional
    # value) are carried in the spec, so that the model layer reports its own
    # independent mistakes together with them.
    if rd.problems and (not partial or name is None or V is None or M is None or G is None or not coords):
        raise SpecError(rd.problems)
    assert name is not None and V is not None and M is not None and G is not None
    return SystemSpec(
        problems=tuple(rd.problems),
        path=path,
        name=name,
        description=description,
        source=source,
        coordinates=tuple(coords),
        parameters=params or (),
        M=M,
        V=V,
        G=G,
        invariants=tuple(invariants),
        equilibrium=equilibrium or (),
        gains=gains,
        Vdn=Vdn,
        claim=claim,
        key_pos=key_pos,
        correction=correction,
        correction_pos=correction_pos,
        units=units,
        **spec_kwargs,  # type: ignore[arg-type]
    )


def load_spec(
    path: str | Path, *, partial: bool = False, require_invariants: bool = True
) -> SystemSpec:
    """Read a system file from disk; see :func:`parse_spec`.

    Raises
    ------
    SpecError
        When the file cannot be read or is not a valid system description.
    """
    step("loading")
    p = Path(path)
    shown = display_path(path)  # positions, reports and JUnit name the file with this text
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SpecError([Problem(f"cannot read file: {exc.strerror}", Position(shown, 1, 1))]) from None
    if len(raw) > MAX_FILE_BYTES:
        raise SpecError([Problem(f"file is larger than {MAX_FILE_BYTES} bytes", Position(shown, 1, 1))])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError([Problem(f"file is not UTF-8 text (byte {exc.start})", Position(shown, 1, 1))]) from None
    return parse_spec(text, shown, partial=partial, require_invariants=require_invariants)


def override_scalar(name: str, text: str, label: str = "--set") -> Scalar:
    """A ``--set NAME=VALUE`` value as a located scalar.

    Positions refer to the option, ``<--set NAME>:1:COL`` with COL the 1-based
    column inside VALUE, so that an error in it does not point into the file
    (``label`` names the option: ``--set``, or ``set`` for ``ip.load``).
    ``null``, ``~`` or an empty value make the parameter symbolic (``value``
    None); a decimal is a number; anything else is expression text.
    """
    where = f"<{label} {name}>"
    stripped = text.strip()
    lead = len(text) - len(text.lstrip())
    pos = Position(where, 1, 1)
    if stripped in _NULL:
        return Scalar(None, pos, pos)
    return Scalar(
        stripped,
        pos,
        Position(where, 1, 1 + lead),
        is_number=bool(_DECIMAL.match(stripped)),
        single_line="\n" not in stripped,
    )


def parse_matrix_text(text: str, what: str) -> Matrix:
    """Read a matrix given on the command line, e.g. ``'[[1, 5/9], [5/9, 25/81]]'``.

    The text is read as a YAML flow sequence with the same scalar rules as a
    system file; positions refer to the option (``<--alpha>:1:COL``).
    """
    path = f"<{what}>"
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        raise SpecError([Problem(f"{what}: not a matrix such as [[1, 2], [2, 5]] ({exc})", Position(path, 1, 1))]) from None
    if node is None:
        raise SpecError([Problem(f"{what}: empty", Position(path, 1, 1))])
    rd = _Reader(path)
    m = rd.matrix(node, what)
    if rd.problems or m is None:
        raise SpecError(rd.problems or [Problem(f"{what}: not a matrix", Position(path, 1, 1))])
    return m
