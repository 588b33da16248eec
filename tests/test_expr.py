"""Tests of the safe expression parser (idapbc_cli.model.expr)."""

from __future__ import annotations

import ast
from fractions import Fraction
from pathlib import Path

import pytest
import sympy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import idapbc_cli.model.expr as expr_module
from idapbc_cli.base.errors import ExpressionError, IdapbcError
from idapbc_cli.model.expr import ALLOWED_FUNCTIONS, free_names, parse_expression

q1, q2, k = sympy.symbols("q1 q2 k")
NAMES: dict[str, sympy.Expr] = {"q1": q1, "q2": q2, "k": k}


def parse(text: str, **kw: bool) -> sympy.Expr:
    return parse_expression(text, NAMES, **kw)


def error_of(text: str, names: dict[str, sympy.Expr] | None = None) -> ExpressionError:
    with pytest.raises(ExpressionError) as info:
        parse_expression(text, NAMES if names is None else names)
    assert info.value.position is None
    assert "\n" not in info.value.message
    return info.value


# --- the language --------------------------------------------------------------------------

HAND_BUILT = {
    "sin": sympy.sin(q1), "cos": sympy.cos(q1), "tan": sympy.tan(q1), "sec": sympy.sec(q1),
    "csc": sympy.csc(q1), "cot": sympy.cot(q1), "asin": sympy.asin(q1), "acos": sympy.acos(q1),
    "atan": sympy.atan(q1), "sinh": sympy.sinh(q1), "cosh": sympy.cosh(q1),
    "tanh": sympy.tanh(q1), "asinh": sympy.asinh(q1), "acosh": sympy.acosh(q1),
    "atanh": sympy.atanh(q1), "exp": sympy.exp(q1), "log": sympy.log(q1),
    "sqrt": sympy.sqrt(q1), "abs": sympy.Abs(q1),
}  # fmt: skip


def test_allowed_functions_are_exactly_the_documented_ones() -> None:
    documented = set(
        "sin cos tan sec csc cot asin acos atan atan2 sinh cosh tanh asinh acosh atanh "
        "exp log sqrt abs".split()
    )
    assert ALLOWED_FUNCTIONS == documented
    assert isinstance(ALLOWED_FUNCTIONS, frozenset)


@pytest.mark.parametrize("name", sorted(HAND_BUILT))
def test_each_function_builds_the_sympy_function(name: str) -> None:
    assert parse(f"{name}(q1)") == HAND_BUILT[name]


def test_two_argument_functions() -> None:
    assert parse("atan2(q1, q2)") == sympy.atan2(q1, q2)
    assert parse("log(q1, 2)") == sympy.log(q1) / sympy.log(2)
    assert parse("exp(log(q1))") == q1


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("sin(q1, q2)", "sin() takes 1 argument (2 given)"),
        ("sqrt()", "sqrt() takes 1 argument (0 given)"),
        ("atan2(q1)", "atan2() takes 2 arguments (1 given)"),
        ("log(q1, q2, k)", "log() takes 1 or 2 arguments (3 given)"),
    ],
)
def test_function_arity(text: str, message: str) -> None:
    assert error_of(text).message == message


def test_integer_division_is_exact() -> None:
    value = parse("5/9")
    assert value == sympy.Rational(5, 9) and isinstance(value, sympy.Rational)
    assert parse("1/3 + 1/6") == sympy.Rational(1, 2)
    assert parse("-(4 + 6)/4*q1") == -sympy.Rational(5, 2) * q1
    assert parse("123456789012345678901234567890") == 123456789012345678901234567890


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("-q1**2", -(q1**2)),
        ("-2**2", sympy.Integer(-4)),
        ("2**3**2", sympy.Integer(512)),  # ** is right associative: 2**9
        ("q1 - q2 - q1", -q2),
        ("q1/q2/k", q1 / (q2 * k)),
        ("q1 + q2*k", q1 + q2 * k),
        ("(q1 + q2)*k", (q1 + q2) * k),
        ("2*q1**-1", 2 / q1),
        ("+q1 - -q2", q1 + q2),
        ("q1**k", q1**k),
    ],
)
def test_operator_precedence(text: str, expected: sympy.Expr) -> None:
    assert sympy.expand(parse(text) - expected) == 0


def test_decimals_are_30_digit_floats_or_exact() -> None:
    value = parse("9.81")
    assert value.is_Float
    assert abs(value - sympy.Rational(981, 100)) < sympy.Rational(1, 10**28)
    assert abs(parse("0.1") - sympy.Rational(1, 10)) < sympy.Rational(1, 10**29)
    assert parse("9.81*q1", exact_decimals=True) == sympy.Rational(981, 100) * q1
    assert parse(".5", exact_decimals=True) == sympy.Rational(1, 2)
    assert parse("2.", exact_decimals=True) == 2


def test_signed_zero_and_declared_zero() -> None:
    assert parse("-(0.000)").is_zero and parse("-0.0 + q1") == q1  # sympy: -0.0 != 0
    names = {"q1": q1, "c": sympy.Integer(0)}
    assert error_of("q1/c", names).message == "division by zero in 'q1/c'"


def test_constants_and_declared_names() -> None:
    assert parse("pi/2 + E") == sympy.pi / 2 + sympy.E
    assert parse_expression("E*pi", {"E": k, "pi": q1}) == k * q1
    assert parse_expression("c1/8", {"c1": sympy.Integer(4)}) == sympy.Rational(1, 2)


def test_whitespace_and_line_breaks() -> None:
    assert parse("  q1 + 1\n") == q1 + 1
    assert parse("\tq1 +\n  q2") == q1 + q2
    assert error_of("  q1 ^ 2").col_offset == 5


@pytest.mark.parametrize("text", ["", "   ", "\n\t"])
def test_empty_expression(text: str) -> None:
    err = error_of(text)
    assert err.message == "empty expression"
    assert isinstance(err, IdapbcError)


# --- refusing everything else ----------------------------------------------------------------


def injections(target: Path) -> list[str]:
    t = str(target)
    return [
        f"__import__('os').system('touch {t}')",
        f"open('{t}', 'w')",
        f"eval(\"open('{t}', 'w')\")",
        f"exec(\"open('{t}', 'w')\")",
        f"(lambda: open('{t}', 'w'))()",
        f'f\'{{open("{t}", "w")}}\'',
        f"[open('{t}', 'w') for x in (1,)]",
        f"sin(open('{t}', 'w'))",
        f"q1 if open('{t}', 'w') else q2",
        f"(x := open('{t}', 'w'))",
        "().__class__.__bases__[0].__subclasses__()",
        "q1.__class__",
        "sin.__globals__",
        "lambda: 1",
        "[x for x in ()]",
        "open('f')",
        "eval('1')",
        "f'{q1}'",
        "globals()",
        "getattr(q1, 'free_symbols')",
        "Symbol('x')",
        "Integer(5)",
        "__builtins__",
        "q1[0]",
        "(q1, q2)",
        "{q1: 1}",
        "q1 < q2",
        "q1 and q2",
        "sin(x=q1)",
        "sin(*q1)",
        "(q1 + q2)(3)",
    ]


def test_injections_are_refused_and_nothing_runs(tmp_path: Path) -> None:
    target = tmp_path / "pwned"
    for text in injections(target):
        with pytest.raises(ExpressionError):
            parse(text)
        if text != "__builtins__":  # a plain (undeclared) name is fine for free_names
            with pytest.raises(ExpressionError):
                free_names(text)
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("q1.__class__", "attribute access is not allowed"),
        ("lambda: 1", "lambda is not allowed"),
        ("[x for x in ()]", "list comprehension is not allowed"),
        ("f'{q1}'", "f-string is not allowed"),
        ("q1 % 2", "unexpected '%' at column 4 (operator not allowed)"),
        ("not q1", "operator 'not' is not allowed"),
        ("open('f')", "unknown function 'open'; allowed: " + ", ".join(sorted(ALLOWED_FUNCTIONS))),
        ("sin + 1", "'sin' is a function; call it as sin(...)"),
    ],
)
def test_refusal_messages_name_the_construct(text: str, message: str) -> None:
    assert error_of(text).message == message


def test_module_never_calls_eval_like_functions() -> None:
    tree = ast.parse(Path(expr_module.__file__).read_text())
    calls = [node.func for node in ast.walk(tree) if isinstance(node, ast.Call)]
    bare = {f.id for f in calls if isinstance(f, ast.Name)}
    methods = {f.attr for f in calls if isinstance(f, ast.Attribute)}
    assert bare.isdisjoint({"eval", "exec", "compile", "__import__", "sympify", "parse_expr"})
    assert methods.isdisjoint({"sympify", "parse_expr", "S", "eval", "exec"})
    assert "parse" in methods and "ExpressionError" in bare  # the scan does see calls


def test_caret_gets_the_power_hint() -> None:
    err = error_of("q1 ^ 2")
    assert err.message == "unexpected '^' at column 4: use ** for powers"
    assert err.col_offset == 3
    assert error_of("(q1+1)^2").col_offset == 6


@pytest.mark.parametrize("text", ["1e-6", "1E6", "2.5e3", "q1 + 1e-6"])
def test_scientific_notation_is_refused(text: str) -> None:
    err = error_of(text)
    assert "scientific notation" in err.message and "decimal or a fraction" in err.message


def test_scientific_notation_suggests_the_fraction() -> None:
    assert error_of("1e-6").message.endswith("e.g. 1/1000000")
    # The refusal must not build 10**999999999 first (timed in bench/bench_limits.py).
    assert error_of("1e999999999").message.endswith("write it as a decimal or a fraction")


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("True", "'True' is not allowed"),
        ("False + q1", "'False' is not allowed"),
        ("None", "'None' is not allowed"),
        ("...", "'Ellipsis' is not allowed"),
        ("'q1'", "str literals are not allowed"),
        ("b'q1'", "bytes literals are not allowed"),
        ("1j", "complex literal '1j' is not allowed"),
        ("0x10", "number '0x10' is not allowed"),
        ("1_000", "number '1_000' is not allowed"),
        ("1234567890123456789012345678901", "more than 30 digits"),
    ],
)
def test_non_numbers_and_odd_literals_are_refused(text: str, fragment: str) -> None:
    assert fragment in error_of(text).message


@pytest.mark.parametrize("text", ["q1 # comment", "q1 + \\\n q2", "θ + 1", "q1\x00"])
def test_odd_characters_are_refused(text: str) -> None:
    err = error_of(text)
    assert err.message.startswith("character ") and err.col_offset == min(
        i for i, ch in enumerate(text) if ch in "#\\θ\x00"
    )


@pytest.mark.parametrize(
    ("text", "names"),
    [
        ("9**9**9**9", {}),
        ("2**100000", {}),
        ("q1**65", {}),
        ("q1**-65", {}),
        ("q1**64.5", {}),
        ("((2**64)**64)**64", {}),
        ("c**c**c**c", {"c": sympy.Integer(9)}),
        ("exp(exp(exp(100.0)))", {}),
        ("sqrt(" + "*".join(["123456789012345678901234567890"] * 40) + ")", {}),
        ("(" + "*".join(["123456789012345678901234567890"] * 90) + ")**2", {}),
    ],
)
def test_huge_numbers_are_refused(text: str, names: dict[str, sympy.Expr]) -> None:
    # How fast the refusal comes is measured in bench/bench_limits.py, not asserted here.
    with pytest.raises(ExpressionError):
        parse_expression(text, names)


def test_exponent_limit_is_inclusive_and_towers_report_the_exponent() -> None:
    assert parse("q1**64 * q2**-64") == q1**64 / q2**64
    assert parse("(2**64)**64") == 2**4096
    err = error_of("9**9**9**9")
    assert err.col_offset == 6  # the exponent 9**9 of the middle power
    assert err.message == "exponent 387420489 is too large (the limit is 64 in absolute value)"
    assert free_names("q1**k") == {"q1", "k"}
    with pytest.raises(ExpressionError):
        free_names("9**9**9**9")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1/0", "division by zero in '1/0'"),
        ("q1/(q2 - q2)", "division by zero in 'q1/(q2 - q2)'"),
        ("log(0)", "'log(0)' is undefined"),
        ("0**-1", "'0**-1' is undefined"),
        ("cot(0)*q1", "'cot(0)' is undefined"),
    ],
)
def test_undefined_values_are_refused(text: str, message: str) -> None:
    assert error_of(text).message == message


# --- limits ----------------------------------------------------------------------------------


def test_length_limit() -> None:
    padded = " " * (2000 - len("q1 + q2")) + "q1 + q2"
    assert parse(padded) == q1 + q2
    err = error_of(padded + " ")
    assert err.message == "expression is too long (2001 characters; the limit is 2000)"


def test_node_limit() -> None:
    assert parse("+".join(["q1"] * 250)) == 250 * q1  # 250 names + 249 additions = 499 nodes
    err = error_of("+".join(["q1"] * 251))  # 501 nodes
    assert err.message == "expression is too large (more than 500 nodes)"


def test_depth_limit() -> None:
    assert parse("-" * 49 + "q1") == -q1  # 50 levels
    assert "nested too deeply" in error_of("-" * 50 + "q1").message
    assert parse("sin(" * 49 + "q1" + ")" * 49).func == sympy.sin
    err = error_of("sin(" * 50 + "q1" + ")" * 50)
    assert err.message == "expression is nested too deeply (more than 50 levels)"
    assert err.col_offset == 4 * 50  # the q1 at level 51
    assert "nested" in error_of("-" * 1999 + "1").message  # beyond the Python parser's comfort
    assert "nested" in error_of("(" * 300 + "q1" + ")" * 300).message


def test_flat_chains_do_not_count_as_nesting() -> None:
    terms = [f"{i}*q1**{i % 5}*q2" for i in range(1, 61)]  # 60 terms, 479 nodes
    expected = sum(i * q1 ** (i % 5) * q2 for i in range(1, 61))
    assert parse(" + ".join(terms)) == expected
    assert parse("/".join(["q1"] * 200)) == q1**-198


# --- error messages and positions ------------------------------------------------------------


def test_unknown_name_suggests_the_nearest_declared_name() -> None:
    err = error_of("q1 + q3", {"q1": q1, "q2": q2})
    assert err.message == "unknown name 'q3'; did you mean 'q2'?"
    assert err.col_offset == 5
    assert error_of("kk*q1").message == "unknown name 'kk'; did you mean 'k'?"


def test_unknown_name_lists_declared_names_when_nothing_is_close() -> None:
    names = {f"c{i}": sympy.Symbol(f"c{i}") for i in range(10)}
    assert error_of("zeta", names).message == (
        "unknown name 'zeta'; declared names: c0, c1, c2, c3, c4, c5, c6, c7, ..."
    )
    assert error_of("zeta", {"q1": q1}).message == "unknown name 'zeta'; declared names: q1"
    assert error_of("zeta", {}).message == "unknown name 'zeta'; no names are declared"


@pytest.mark.parametrize(
    ("text", "col"),
    [
        ("q1 + foo", 5),
        ("sin(q1) + q1.real", 10),
        ("q1 + 1e-6", 5),
        ("q1*(q2 + True)", 9),
        ("cos(q1) + bar(q2)", 10),
        ("(q1", 0),
        ("q1 q2", 3),
        ("sin(q1, x=1)", 8),
        ("   lambda: 1", 3),
    ],
)
def test_col_offset(text: str, col: int) -> None:
    assert error_of(text).col_offset == col


def test_syntax_errors_are_single_line_with_column() -> None:
    err = error_of("q1 q2")
    assert err.message == "syntax error at column 4: invalid syntax"
    assert error_of("(q1").message == "syntax error at column 1: '(' was never closed"


def test_free_names() -> None:
    assert free_names(" c1*pi + sin(q2)/c3 - atan2(c1, E) ") == {"c1", "pi", "q2", "c3", "E"}
    assert free_names("3/2") == set()
    assert free_names("sin + cos(1)") == {"sin"}  # a declared 'sin' would be legal
    with pytest.raises(ExpressionError):
        free_names("q1 ^ 2")
    with pytest.raises(ExpressionError):
        free_names("1/0")


# --- properties ------------------------------------------------------------------------------

LEAVES = st.one_of(
    st.sampled_from(["q1", "q2", "k", "pi", "E", "zz"]),
    st.integers(min_value=0, max_value=10**32).map(str),
    st.decimals(min_value=0, max_value=10**6, places=3, allow_nan=False).map(str),
)


def _extend(children: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    binary = st.tuples(children, st.sampled_from(["+", "-", "*", "/", "**"]), children).map(
        lambda t: f"({t[0]}){t[1]}({t[2]})"
    )
    unary = st.tuples(st.sampled_from(["-", "+"]), children).map(lambda t: f"{t[0]}({t[1]})")
    arities = [(f, 1) for f in sorted(ALLOWED_FUNCTIONS - {"atan2"})]
    arities += [("atan2", 2), ("log", 2), ("sin", 2), ("atan2", 1)]  # the last two are wrong
    call = st.sampled_from(arities).flatmap(
        lambda fa: st.lists(children, min_size=fa[1], max_size=fa[1]).map(
            lambda args: f"{fa[0]}({', '.join(args)})"
        )
    )
    return binary | unary | call


EXPRESSIONS = st.recursive(LEAVES, _extend, max_leaves=12)


NUMERIC_NAMES = {"q1": sympy.Integer(7), "q2": sympy.Float("0.5", 30), "k": sympy.Rational(3, 2)}


@pytest.mark.parametrize("names", [NAMES, NUMERIC_NAMES], ids=["symbols", "numbers"])
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=EXPRESSIONS)
def test_well_formed_trees_parse_or_raise_expression_error(
    names: dict[str, sympy.Expr], text: str
) -> None:
    try:
        value = parse_expression(text, names)
    except ExpressionError as err:
        assert 0 <= err.col_offset < len(text)
    else:
        assert isinstance(value, sympy.Expr)
        assert value.free_symbols <= {q1, q2, k}


MONOMIALS = st.tuples(
    st.fractions(min_value=-1000, max_value=1000, max_denominator=50),
    st.integers(min_value=0, max_value=4),
    st.integers(min_value=0, max_value=4),
)


@settings(max_examples=100, deadline=None)
@given(st.lists(MONOMIALS, min_size=1, max_size=6))
def test_sympy_str_round_trips(terms: list[tuple[Fraction, int, int]]) -> None:
    poly = sum(
        (sympy.Rational(c.numerator, c.denominator) * q1**a * q2**b for c, a, b in terms),
        sympy.Integer(0),
    )
    assert parse(str(poly)) == poly
    assert parse(str(sympy.sin(poly) + sympy.sqrt(poly**2 + 1))) == sympy.sin(poly) + sympy.sqrt(
        poly**2 + 1
    )
