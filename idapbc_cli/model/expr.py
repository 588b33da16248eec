"""Safe parser for the expression strings of system files.

Owns the expression language: expression text is untrusted (it arrives in pull
requests), so it never reaches ``eval``, ``sympify`` or ``parse_expr``.  The text
is parsed with :func:`ast.parse` and sympy objects are built from a whitelist of
node types (numbers, declared names, ``pi``, ``E``, ``+ - * / **``, unary signs
and calls of :data:`ALLOWED_FUNCTIONS`).  Size limits are checked before any
sympy object is built, and every power is checked before sympy evaluates it, so
inputs such as ``9**9**9**9`` are refused in milliseconds.  Errors are
:class:`~idapbc_cli.base.errors.ExpressionError` with ``col_offset`` set to the
0-based character offset of the offending construct inside the text.

It also owns the one route from expressions to generated code,
:func:`numeric_function` (every ``lambdify`` of the package goes through it): the
symbols are renamed to names of its own in the order of the arguments, so the
generated code neither depends on sympy's global ``Dummy`` counter nor meets a
declared name.
"""

from __future__ import annotations

import ast
import builtins
import difflib
import functools
import keyword
import math
import re
import warnings
from collections.abc import Callable, Mapping, Sequence
from fractions import Fraction
from typing import Any

import sympy

from idapbc_cli.base.errors import ExpressionError

MAX_LENGTH = 2000  #: characters of expression text
MAX_NODES = 500  #: expression nodes in the syntax tree
MAX_DEPTH = 50  #: nesting depth; chains such as ``a + b - c + ...`` count as one level
MAX_DIGITS = 30  #: significant digits of a number literal
MAX_EXPONENT = 64  #: largest absolute value of a numeric exponent
MAX_NUMBER_BITS = 8192  #: bits of any exact number built; floats stay within 2**(+-8192)
MAX_ROOT_BITS = 1024  #: bits of an exact number raised to a fractional power
#: sympy nodes of any value built, parameter values substituted (its tree, shared
#: subexpressions counted each time they occur)
MAX_TREE_NODES = 5000
#: sympy nodes of a value without symbols (a parameter's resolved value, a constant factor)
MAX_CONSTANT_NODES = 500
#: largest |real part| of a numeric argument of exp, sinh and cosh: the result then stays
#: within 2**(+-MAX_NUMBER_BITS)
MAX_EXP_ARGUMENT = int(MAX_NUMBER_BITS * math.log(2))

ALLOWED_FUNCTIONS: frozenset[str] = frozenset(
    "sin cos tan sec csc cot asin acos atan atan2 sinh cosh tanh asinh acosh atanh exp log sqrt abs"
    .split()
)  # fmt: skip
_FUNCTIONS: dict[str, Callable[..., sympy.Expr]] = {
    f: getattr(sympy, "Abs" if f == "abs" else f) for f in ALLOWED_FUNCTIONS
}
_ARITIES: dict[str, tuple[int, ...]] = {"atan2": (2,), "log": (1, 2)}
_CONSTANTS: dict[str, sympy.Expr] = {"pi": sympy.pi, "E": sympy.E}
_GROWING = frozenset({"exp", "sinh", "cosh"})

#: Names a file may not declare, with the reason: the functions and constants of the
#: language, names sympy treats specially (``I`` is sympy's imaginary unit,
#: ``S``/``N``/``O``/``Q`` are sympy objects), Python keywords, builtins and the modules
#: generated code refers to.  (``e``, which generated code prints for Euler's number, stays
#: allowed: :func:`numeric_function` renames every symbol before ``lambdify`` prints it.
#: The modules and builtins stay reserved for the exported controller code, which prints
#: the declared names.)
RESERVED: dict[str, str] = {
    **{n: "a Python builtin" for n in dir(builtins) if n[:1].isalpha()},
    **{n: "a Python keyword" for n in [*keyword.kwlist, *keyword.softkwlist] if n[:1].isalpha()},
    **{n: "a module of generated code" for n in "mpmath numpy math scipy sympy".split()},
    **{n: "a sympy object" for n in "I S N O Q oo zoo nan Abs sign re im ln".split()},
    **{n: "a function of the expression language" for n in ALLOWED_FUNCTIONS},
    "pi": "a constant of the expression language",
    "E": "a constant of the expression language",
}


def reserved_reason(name: str) -> str | None:
    """Why ``name`` cannot be declared (coordinate, parameter, gain), or None when it can."""
    return RESERVED.get(name)
_ALLOWED_BINOPS = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow)
_OTHER_BINOPS: dict[type[ast.operator], str] = {
    ast.BitXor: "^", ast.Mod: "%", ast.FloorDiv: "//", ast.MatMult: "@", ast.LShift: "<<",
    ast.RShift: ">>", ast.BitOr: "|", ast.BitAnd: "&",
}  # fmt: skip
_GROUP: dict[type[ast.operator], str] = {ast.Add: "+", ast.Sub: "+", ast.Mult: "*", ast.Div: "*"}
_CONSTRUCTS: dict[type[ast.AST], str] = {
    ast.Attribute: "attribute access", ast.Subscript: "subscripting", ast.Slice: "slicing",
    ast.Lambda: "lambda", ast.Compare: "comparison", ast.BoolOp: "'and'/'or'",
    ast.IfExp: "conditional expression", ast.NamedExpr: "assignment expression ':='",
    ast.ListComp: "list comprehension", ast.SetComp: "set comprehension",
    ast.DictComp: "dict comprehension", ast.GeneratorExp: "generator expression",
    ast.JoinedStr: "f-string", ast.FormattedValue: "f-string", ast.List: "list display",
    ast.Tuple: "tuple", ast.Set: "set display", ast.Dict: "dict display",
    ast.Starred: "unpacking '*'", ast.Await: "await", ast.Yield: "yield",
    ast.YieldFrom: "yield",
}  # fmt: skip
_DECIMAL = re.compile(r"\d+|\d+\.\d*|\.\d+")


class _Source:
    """Expression text that has passed every check not depending on declared names."""

    def __init__(self, text: str) -> None:
        if len(text) > MAX_LENGTH:
            raise ExpressionError(
                f"expression is too long ({len(text)} characters; the limit is {MAX_LENGTH})"
            )
        for i, ch in enumerate(text):
            if ch not in "\t\n\r" and not (" " <= ch <= "~") or ch in "#\\":
                raise ExpressionError(f"character {ch!r} is not allowed", col_offset=i)
        line = text.translate(str.maketrans("\t\n\r", "   "))  # same length: offsets stay valid
        self.body = line.strip()
        self.lead = len(line) - len(line.lstrip())
        if not self.body:
            raise ExpressionError("empty expression", col_offset=0)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                tree = ast.parse(self.body, mode="eval")
        except SyntaxError as exc:
            col = self.lead + min(max((exc.offset or 1) - 1, 0), len(self.body))
            msg = "invalid syntax" if exc.msg.startswith("invalid syntax") else exc.msg
            raise ExpressionError(
                f"syntax error at column {col + 1}: {msg}", col_offset=col
            ) from None
        except (RecursionError, MemoryError):
            raise ExpressionError("expression is nested too deeply", col_offset=self.lead) from None
        self.root = tree.body
        self._check_size()
        self.names = self._check_nodes()

    def error(self, message: str, node: ast.AST | int) -> ExpressionError:
        """An error located at ``node`` (or at a column of :attr:`body`)."""
        col = node if isinstance(node, int) else getattr(node, "col_offset", 0)
        return ExpressionError(message, col_offset=self.lead + col)

    def segment(self, node: ast.AST, limit: int = 40) -> str:
        """Source text of ``node``, shortened to ``limit`` characters."""
        start = getattr(node, "col_offset", 0)
        text = self.body[start : getattr(node, "end_col_offset", None) or len(self.body)]
        return text if len(text) <= limit else text[: limit - 3] + "..."

    def _check_size(self) -> None:
        count, stack = 0, [(self.root, 1)]
        while stack:
            node, depth = stack.pop()
            count += 1
            if count > MAX_NODES:
                raise self.error(f"expression is too large (more than {MAX_NODES} nodes)", 0)
            if depth > MAX_DEPTH:
                raise self.error(
                    f"expression is nested too deeply (more than {MAX_DEPTH} levels)", node
                )
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.expr):
                    flat = (
                        isinstance(node, ast.BinOp) and isinstance(child, ast.BinOp)
                        and child is node.left and _group(child) == _group(node) is not None
                    )  # fmt: skip
                    stack.append((child, depth if flat else depth + 1))

    def _check_nodes(self) -> set[str]:
        """Reject every construct outside the language, in source order; return the names."""
        names: set[str] = set()
        stack: list[ast.AST] = [self.root]
        while stack:
            node = stack.pop()
            if isinstance(node, ast.Constant):
                self.number_text(node)
            elif isinstance(node, ast.Name):
                names.add(node.id)
            elif isinstance(node, ast.BinOp):
                if not isinstance(node.op, _ALLOWED_BINOPS):
                    symbol = _OTHER_BINOPS.get(type(node.op), "?")
                    gap_start = getattr(node.left, "end_col_offset", node.col_offset)
                    col = self.body.find(symbol, gap_start, node.right.col_offset)
                    where = col if col >= 0 else node.col_offset
                    hint = ": use ** for powers" if symbol == "^" else " (operator not allowed)"
                    raise self.error(
                        f"unexpected '{symbol}' at column {self.lead + where + 1}{hint}", where
                    )
                stack += [node.right, node.left]
            elif isinstance(node, ast.UnaryOp):
                if not isinstance(node.op, ast.USub | ast.UAdd):
                    symbol = "not" if isinstance(node.op, ast.Not) else "~"
                    raise self.error(f"operator '{symbol}' is not allowed", node)
                stack.append(node.operand)
            elif isinstance(node, ast.Call):
                stack += reversed(self._check_call(node))
            else:
                what = _CONSTRUCTS.get(type(node), f"'{type(node).__name__}' syntax")
                raise self.error(f"{what} is not allowed", node)
        return names

    def _check_call(self, node: ast.Call) -> list[ast.expr]:
        if not isinstance(node.func, ast.Name):
            if type(node.func) in _CONSTRUCTS:
                what = _CONSTRUCTS[type(node.func)]
                raise self.error(f"{what} is not allowed", node.func)
            raise self.error("only the allowed functions can be called, by name", node)
        name = node.func.id
        if name not in _FUNCTIONS:
            allowed = ", ".join(sorted(ALLOWED_FUNCTIONS))
            raise self.error(f"unknown function {name!r}; allowed: {allowed}", node.func)
        if node.keywords:
            raise self.error(f"keyword arguments are not allowed in {name}()", node.keywords[0])
        starred = [a for a in node.args if isinstance(a, ast.Starred)]
        if starred:
            raise self.error(f"{_CONSTRUCTS[ast.Starred]} is not allowed", starred[0])
        arities = _ARITIES.get(name, (1,))
        if len(node.args) not in arities:
            want = " or ".join(map(str, arities))
            plural = "" if arities == (1,) else "s"
            raise self.error(
                f"{name}() takes {want} argument{plural} ({len(node.args)} given)", node
            )
        return node.args

    def number_text(self, node: ast.Constant) -> str:
        """Validated source text of a number literal."""
        value = node.value
        if isinstance(value, bool) or value is None or value is Ellipsis:
            raise self.error(f"'{value}' is not allowed", node)
        if isinstance(value, str | bytes):
            raise self.error(f"{type(value).__name__} literals are not allowed", node)
        if isinstance(value, complex):
            raise self.error(f"complex literal {self.segment(node)!r} is not allowed", node)
        text = self.segment(node, limit=MAX_LENGTH)
        if _DECIMAL.fullmatch(text):
            if len(text.replace(".", "").lstrip("0")) > MAX_DIGITS:
                raise self.error(
                    f"number {self.segment(node)!r} has more than {MAX_DIGITS} digits", node
                )
            return text
        if sci := re.fullmatch(r"[\d.]+[eE]([-+]?\d+)", text):
            small = abs(int(sci[1])) <= MAX_DIGITS  # no 10**999999999 for the hint
            raise self.error(
                f"scientific notation {self.segment(node)!r} is not allowed; write it as a "
                f"decimal or a fraction" + (f", e.g. {Fraction(text)}" if small else ""),
                node,
            )
        raise self.error(
            f"number {self.segment(node)!r} is not allowed; use plain decimal digits", node
        )


def _group(node: ast.BinOp) -> str | None:
    return _GROUP.get(type(node.op))


class _Builder:
    """Builds the sympy object of a checked :class:`_Source`, guarding every evaluation."""

    def __init__(self, src: _Source, names: Mapping[str, sympy.Expr], exact: bool) -> None:
        self.src, self.names, self.exact = src, names, exact

    def fail(self, template: str, node: ast.AST) -> ExpressionError:
        """An error at ``node`` whose message quotes the node's source for ``{}``."""
        return self.src.error(template.format(repr(self.src.segment(node))), node)

    def build(self, node: ast.expr) -> sympy.Expr:
        if isinstance(node, ast.Constant):
            text = self.src.number_text(node)
            if self.exact or "." not in text:
                frac = Fraction(text)
                return sympy.Rational(frac.numerator, frac.denominator)
            return sympy.Float(text, MAX_DIGITS)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.UnaryOp):
            value = self.build(node.operand)
            return self.checked(lambda: -value if isinstance(node.op, ast.USub) else value, node)
        if isinstance(node, ast.BinOp):
            spine = [node]  # the left spine (long sums, products) is built without recursion
            while isinstance(left := spine[-1].left, ast.BinOp):
                spine.append(left)
            acc = self.build(spine[-1].left)
            for op in reversed(spine):
                acc = self.binop(op, acc, self.build(op.right))
            return acc
        assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)  # by _Source
        args = [self.build(a) for a in node.args]
        if node.func.id == "sqrt":
            return self.power(args[0], sympy.Rational(1, 2), node, node)
        func = _FUNCTIONS[node.func.id]
        if node.func.id in _GROWING and not args[0].free_symbols:
            self.bounded_argument(args[0], node)
        return self.checked(lambda: func(*args), node)

    def bounded_argument(self, arg: sympy.Expr, node: ast.Call) -> None:
        """Refuse ``exp(x)`` (sinh, cosh) of a number whose value would leave the limits."""
        try:
            size = abs(complex(sympy.N(arg, 15)).real)
        except (ArithmeticError, ValueError, TypeError):
            size = math.inf
        if not size <= MAX_EXP_ARGUMENT:
            raise self.fail(
                f"number out of range in {{}}: the argument exceeds {MAX_EXP_ARGUMENT}"
                " in absolute value",
                node,
            )

    def name(self, node: ast.Name) -> sympy.Expr:
        name, declared = node.id, list(self.names)
        if name in self.names:
            return self.names[name]
        if name in _CONSTANTS:
            return _CONSTANTS[name]
        if name in _FUNCTIONS:
            raise self.src.error(f"{name!r} is a function; call it as {name}(...)", node)
        close = difflib.get_close_matches(name, declared + list(_CONSTANTS), n=1, cutoff=0.5)
        if close:
            hint = f"did you mean {close[0]!r}?"
        elif declared:
            hint = "declared names: " + ", ".join(declared[:8] + ["..."] * (len(declared) > 8))
        else:
            hint = "no names are declared"
        raise self.src.error(f"unknown name {name!r}; {hint}", node)

    def binop(self, node: ast.BinOp, left: sympy.Expr, right: sympy.Expr) -> sympy.Expr:
        if isinstance(node.op, ast.Pow):
            return self.power(left, right, node, node.right)
        if isinstance(node.op, ast.Div) and right.is_zero:
            exc = self.fail("division by zero in {}", node)
            exc.undefined = True
            raise exc
        ops: dict[type[ast.operator], Callable[[], sympy.Expr]] = {
            ast.Add: lambda: left + right,
            ast.Sub: lambda: left - right,
            ast.Mult: lambda: left * right,
            ast.Div: lambda: left / right,
        }
        return self.checked(ops[type(node.op)], node)

    def power(
        self, base: sympy.Expr, exp: sympy.Expr, node: ast.AST, exp_node: ast.AST
    ) -> sympy.Expr:
        """``base**exp``, refused *before* sympy evaluates it when the result could be huge."""
        if exp.is_Number:
            if abs(exp) > MAX_EXPONENT:
                shown = str(exp) if len(str(exp)) <= 20 else f"{float(exp):.3g}"
                raise self.src.error(
                    f"exponent {shown} is too large (the limit is {MAX_EXPONENT} in absolute value)",
                    exp_node,
                )
            bits = max((_bits(r) for r in base.atoms(sympy.Rational)), default=0)
            if exp.is_Integer and bits * abs(int(exp)) > MAX_NUMBER_BITS:
                raise self.fail("number out of range in {}", node)
            if exp.is_Rational and not exp.is_Integer and bits > MAX_ROOT_BITS:
                raise self.fail("number too large for a root in {}", node)
        return self.checked(lambda: base**exp, node)

    def checked(self, compute: Callable[[], sympy.Expr], node: ast.AST) -> sympy.Expr:
        """Run one sympy operation; refuse undefined values and out-of-range numbers."""
        try:
            result = compute()
        except (ArithmeticError, ValueError, TypeError, RecursionError) as exc:
            raise self.fail(f"cannot evaluate {{}}: {exc}", node) from None
        if (
            not result.free_symbols
            and tree_size(result, MAX_CONSTANT_NODES) > MAX_CONSTANT_NODES
        ):
            # sympy evaluates functions of numbers eagerly; on deep constants that costs
            # time doubling with every level (sin(a)*cos(a) with a of the same form)
            raise self.fail(
                f"the constant {{}} is too large once parameter values are substituted (more"
                f" than {MAX_CONSTANT_NODES} nodes); give its value as a number",
                node,
            )
        if tree_size(result, MAX_TREE_NODES) > MAX_TREE_NODES:
            raise self.fail(
                f"{{}} is too large once parameter values are substituted (more than"
                f" {MAX_TREE_NODES} nodes)",
                node,
            )
        for number in result.atoms(sympy.Number, type(sympy.zoo)):
            if number.is_infinite or number is sympy.nan:
                undefined = self.fail("{} is undefined", node)
                undefined.undefined = True
                raise undefined
            if (number.is_Rational and _bits(number) > MAX_NUMBER_BITS) or (
                number.is_Float and not number.is_zero and not _TINY < abs(number) < _HUGE
            ):
                raise self.fail("number out of range in {}", node)
        return result


def tree_size(e: sympy.Basic, limit: int) -> int:
    """Nodes of ``e`` as a tree (shared subexpressions counted each time), stopping past ``limit``."""
    count, stack = 0, [e]
    while stack:
        count += 1
        if count > limit:
            return count
        stack.extend(stack.pop().args)
    return count


_HUGE = sympy.Integer(2) ** MAX_NUMBER_BITS
_TINY = 1 / _HUGE


def _bits(r: sympy.Rational) -> int:
    return max(int(r.p).bit_length(), int(r.q).bit_length())


@functools.lru_cache(maxsize=256)
def _source(text: str) -> _Source:
    """:class:`_Source` of ``text``, once per text: a file's expressions are parsed with
    symbols, with the parameter values and at q_d, and the checks of the text itself do
    not depend on the names (an error is raised again each time: it is not cached)."""
    return _Source(text)


def parse_expression(
    text: str, names: Mapping[str, sympy.Expr], *, exact_decimals: bool = False
) -> sympy.Expr:
    """Parse untrusted expression text into a sympy expression.

    Parameters
    ----------
    text : str
        Expression in the idapbc expression language (surrounding whitespace is ignored).
    names : Mapping[str, sympy.Expr]
        The declared names (coordinates, parameters, gains, momenta) and their values;
        ``pi`` and ``E`` are available unless declared here.
    exact_decimals : bool, optional
        Turn decimal literals into exact rationals (``9.81`` -> ``981/100``) instead of
        30-digit floats.

    Returns
    -------
    sympy.Expr
        The expression; integer division stays exact (``5/9`` -> ``Rational(5, 9)``).

    Raises
    ------
    ExpressionError
        For malformed, oversized, undefined or disallowed input; ``col_offset`` is the
        0-based offset of the offending construct in ``text``.
    """
    src = _source(text)
    return _Builder(src, names, exact_decimals).build(src.root)


def free_names(text: str) -> set[str]:
    """Names used in ``text`` other than function names (``pi`` and ``E`` included).

    The text passes the same checks as in :func:`parse_expression` (every name standing
    for an unknown symbol), so a text accepted here fails later only because of the
    declared names or their values.

    Parameters
    ----------
    text : str
        Expression text.

    Returns
    -------
    set[str]
        The identifiers used as values.

    Raises
    ------
    ExpressionError
        As for :func:`parse_expression`.
    """
    src = _source(text)
    dummies = {n: sympy.Symbol(n) for n in src.names if n not in _CONSTANTS}
    _Builder(src, dummies, exact=False).build(src.root)
    return set(src.names)  # a copy: the parsed text is shared (:func:`_source`)


def _renamed(obj: Any, names: Mapping[sympy.Basic, sympy.Basic]) -> Any:
    """``obj`` (an expression, a matrix, or nested lists and tuples of them) with ``names`` replaced."""
    if isinstance(obj, list | tuple):
        return type(obj)(_renamed(o, names) for o in obj)
    if isinstance(obj, sympy.Basic | sympy.MatrixBase):
        return obj.xreplace(names)
    return obj


def _free(obj: Any) -> set[sympy.Basic]:
    if isinstance(obj, list | tuple):
        return set().union(*(_free(o) for o in obj))
    if isinstance(obj, sympy.Basic | sympy.MatrixBase):
        return set(obj.free_symbols)
    return set()


def numeric_function(
    args: Sequence[sympy.Basic], exprs: Any, *, modules: str, cse: bool = False
) -> Callable[..., Any]:
    """``sympy.lambdify(args, exprs)`` with names the package controls.

    The i-th argument is renamed ``_x{i}`` (a symbol without assumptions, as the
    dummies of ``dummify=True`` were, so the expressions rebuild as they did under it;
    the order of the names is that of the dummies unless the counter crossed a power
    of ten) and any other free symbol ``_u{j}`` in sympy's
    sort order, which stays unbound (calling the function raises ``NameError``, as an
    undeclared name did before).  The code is printed with ``dummify=False``: no name
    from sympy's global ``Dummy`` counter, whose text order (``_Dummy_100`` before
    ``_Dummy_99``) used to set the order of the printed terms and so the last bits of
    30-digit values, and no declared name (a coordinate ``mpf`` or ``sin``) beside the
    printer's unqualified module names.

    Parameters
    ----------
    args : sequence of sympy.Basic
        The arguments of the function, in order (symbols or function applications).
    exprs : sympy expression, matrix, or nested lists or tuples of them
        What the function returns, in that shape.
    modules : str
        ``"mpmath"`` or ``"numpy"``, as for ``sympy.lambdify``.
    cse : bool
        Common-subexpression elimination, as for ``sympy.lambdify``.

    Returns
    -------
    Callable
        The generated function.
    """
    args = list(args)
    names: dict[sympy.Basic, sympy.Basic] = {}
    for i, a in enumerate(args):
        names[a] = sympy.Symbol(f"_x{i}")
    rest = sorted(_free(exprs) - set(args), key=sympy.default_sort_key)
    names.update({s: sympy.Symbol(f"_u{j}") for j, s in enumerate(rest)})
    new_args = [names[a] for a in args]
    return sympy.lambdify(new_args, _renamed(exprs, names), modules=_namespaces(modules), dummify=False, cse=cse)


def _namespaces(modules: str) -> Any:
    """What ``lambdify`` is given for ``modules``: numpy as its module objects, not its name.

    Given the name, sympy builds its numpy namespace once per process by ``from numpy
    import *``, which under numpy 2 imports every submodule in ``numpy.__all__``
    (``f2py``, ``testing``, ``random``, ``polynomial``, ``ma``, ...): 0.08 s of the
    first check of a cold process.  Given the modules, it reads their ``__dict__``; the
    printer (``NumPyPrinter``, chosen by the module's ``__name__``) and so the printed
    code are the same.
    """
    if modules == "numpy":
        import numpy
        import numpy.linalg

        return [numpy, numpy.linalg]
    return modules
