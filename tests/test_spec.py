"""Tests of the system-file layer: idapbc_cli.model.spec (YAML -> located values) and the
interpretation of every key by idapbc_cli.model.system.build_system.

Expected positions are counted by hand on the text written in each test (line and
column are 1-based; a column inside a quoted expression is the opening quote's
column + 1 + the offset of the offending name in the text).  Expected values are
derived by hand from the text (e.g. ``c: "a + 1"`` with ``a: 2`` is 3).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import sympy as sp

from idapbc_cli.base.errors import IdapbcError, SpecError
from idapbc_cli.cli import exit_code
from idapbc_cli.model.spec import KEYS, SystemSpec, load_spec, parse_spec
from idapbc_cli.model.system import System, build_system

DATA = Path(__file__).parent / "data"

# Line numbers of BASE, used in the expected positions below:
#  1 name, 2 coordinates, 3 parameters, 4 g, 5 M, 6 V, 7 G, 8 Md, 9 invariants,
# 10 the invariant entry, 11 equilibrium.
BASE = """\
name: t
coordinates: [q1, q2]
parameters:
  g: 2
M: [[1, 0], [0, 1]]
V: "g*cos(q2)"
G: [[1], [0]]
Md: [[2, 1], [1, 3]]
invariants:
  - {expr: "3*q1 - q2", gain: k}
equilibrium: {q1: 0, q2: 0}
"""

#: The keys in the order issue 2 lists them; later issues may append keys.
ISSUE_KEYS = (
    "name, description, source, coordinates, parameters, M, V, G, G_perp, Md, Md_inv,"
    " invariants, equilibrium, gains, Kv, J2, Vdn"
)
VALID_KEYS = ", ".join(KEYS)

q1, q2 = sp.symbols("q1 q2", real=True)


def variant(old: str, new: str, base: str = BASE) -> str:
    assert old in base, old
    return base.replace(old, new, 1)


def spec_problems(text: str) -> list[str]:
    """The formatted problems parse_spec reports for ``text`` (file name f.yaml)."""
    with pytest.raises(SpecError) as info:
        parse_spec(text, "f.yaml")
    return [p.format() for p in info.value.problems]


def problems(text: str, overrides: dict[str, str] | None = None) -> list[str]:
    """The formatted problems of reading and building ``text``, whichever layer finds them."""
    with pytest.raises(SpecError) as info:
        build_system(parse_spec(text, "f.yaml"), overrides)
    return [p.format() for p in info.value.problems]


def build(text: str, overrides: dict[str, str] | None = None) -> System:
    return build_system(parse_spec(text, "f.yaml"), overrides)


def value(system: System, name: str) -> sp.Expr:
    return system.param_values[sp.Symbol(name, real=True)]


# ----------------------------------------------------------------------------- the base file


def test_base_file_reads_and_builds() -> None:
    spec = parse_spec(BASE, "f.yaml")
    assert isinstance(spec, SystemSpec)
    assert spec.name == "t"
    assert [c for c, _ in spec.coordinates] == ["q1", "q2"]
    s = build_system(spec)
    assert s.q == (q1, q2)
    assert s.M == sp.eye(2)
    assert sp.expand(s.ground(s.V, at_qd=False) - 2 * sp.cos(q2)) == 0
    assert s.G == sp.Matrix([[1], [0]])
    assert s.Md == sp.Matrix([[2, 1], [1, 3]])
    assert s.Md_inv is None and s.G_perp is None and s.Kv is None and s.J2 is None
    assert [inv.gain for inv in s.invariants] == ["k"]
    assert sp.expand(s.invariants[0].expr - (3 * q1 - q2)) == 0
    assert s.qd == (0, 0)


def test_spec_error_is_a_user_error_with_exit_code_2() -> None:
    with pytest.raises(SpecError) as info:
        parse_spec("name: t\n", "f.yaml")
    assert isinstance(info.value, IdapbcError)
    assert exit_code(info.value) == 2  # the CLI's mapping


def test_every_key_of_the_full_fixture_is_interpreted() -> None:
    s = build_system(load_spec(DATA / "toy_full.yaml"))
    p1, p2 = sp.symbols("p1 p2", real=True)
    g = sp.Rational(981, 100)  # 9.81, kept exact
    assert s.name == "toy_full"
    assert s.spec.description.startswith("The toy design written with Md_inv")
    assert s.spec.source == "tests/data (hand derivation)"
    assert value(s, "g") == g
    assert value(s, "kv") == sp.Rational(3, 2)
    assert s.G_perp == sp.Matrix([[0, 2]]) and s.G_perp_given
    assert s.Md is None
    assert s.Md_inv == sp.Matrix([[3, -1], [-1, 2]]) / 5
    assert s.inertia_desired_at_qd() == sp.Matrix([[2, 1], [1, 3]])
    assert [inv.gain for inv in s.invariants] == ["k"]  # one invariant: default name k
    assert s.gains == {"k": 5}
    assert s.Kv is not None and s.ground(s.Kv) == sp.Matrix([[sp.Rational(3, 2)]])
    assert s.J2 is not None
    assert sp.expand(s.J2[0, 1] - (p1 * q2 - p2)) == 0
    assert sp.expand(s.J2[1, 0] + s.J2[0, 1]) == 0
    assert s.Vdn is not None
    assert sp.expand(s.ground(s.Vdn, at_qd=False) - g * sp.cos(q2) / 3) == 0


# ----------------------------------------------------------------------------- keys


def test_the_valid_keys_begin_with_the_keys_of_issue_2() -> None:
    assert VALID_KEYS.startswith(ISSUE_KEYS)
    assert len(set(KEYS)) == len(KEYS)


@pytest.mark.parametrize(
    ("old", "wrong", "right", "line"),
    [
        ("invariants", "invariant", "invariants", 9),
        ("Md", "Md_inverse", "Md_inv", 8),
        ("coordinates", "coordinate", "coordinates", 2),
        ("equilibrium", "equilibrum", "equilibrium", 11),
    ],
)
def test_unknown_key_is_named_with_a_suggestion_and_the_valid_keys(
    old: str, wrong: str, right: str, line: int
) -> None:
    text = variant(f"\n{old}:", f"\n{wrong}:")
    found = spec_problems(text)
    suggestion = f"did you mean '{right}'?"
    expected = f"f.yaml:{line}:1: unknown key '{wrong}'; {suggestion} (valid keys: {VALID_KEYS})"
    assert expected in found


def test_unknown_key_without_a_near_valid_one_lists_the_valid_keys() -> None:
    text = BASE + "colour: red\n"
    assert spec_problems(text) == [f"f.yaml:12:1: unknown key 'colour' (valid keys: {VALID_KEYS})"]


@pytest.mark.parametrize("key", ["name", "coordinates", "M", "V", "G", "invariants", "equilibrium"])
def test_each_required_key_is_required(key: str) -> None:
    lines = BASE.splitlines(keepends=True)
    kept = [
        x
        for i, x in enumerate(lines)
        if not x.startswith(f"{key}:") and not (key == "invariants" and i == 9)
    ]
    assert len(kept) < len(lines)
    hint = "; `idapbc invariants FILE -o NEW.yaml` can derive them from (6)" if key == "invariants" else ""
    assert spec_problems("".join(kept)) == [f"f.yaml:1:1: missing required key '{key}'{hint}"]


def test_missing_key_is_located_at_the_first_key_after_comments() -> None:
    text = "# a comment\n\n" + variant("name: t\n", "")
    assert spec_problems(text) == ["f.yaml:3:1: missing required key 'name'"]


def test_md_and_md_inv_together_is_an_error_at_md_inv() -> None:
    text = variant("Md: [[2, 1], [1, 3]]\n", "Md: [[2, 1], [1, 3]]\nMd_inv: [[1, 0], [0, 1]]\n")
    assert spec_problems(text) == ["f.yaml:9:1: give exactly one of 'Md' and 'Md_inv', not both"]


def test_neither_md_nor_md_inv_is_an_error() -> None:
    text = variant("Md: [[2, 1], [1, 3]]\n", "")
    assert spec_problems(text) == [
        "f.yaml:1:1: missing key: give exactly one of 'Md' (desired inertia) and 'Md_inv'"
    ]


def test_md_inv_alone_is_accepted_and_inverted() -> None:
    s = build(variant("Md: [[2, 1], [1, 3]]", 'Md_inv: [["3/5", "-1/5"], ["-1/5", "2/5"]]'))
    assert s.Md is None
    assert s.inertia_desired() == sp.Matrix([[2, 1], [1, 3]])


def test_name_must_be_text_and_free_text_keys_are_kept() -> None:
    assert spec_problems(variant("name: t", "name: [t]")) == ["f.yaml:1:7: name: expected text"]
    text = variant("name: t", "name: t\ndescription: null")
    assert spec_problems(text) == ["f.yaml:2:14: description: expected text"]
    s = parse_spec(variant("name: t", "name: t\ndescription: a b\nsource: Sec. IV"), "f.yaml")
    assert (s.description, s.source) == ("a b", "Sec. IV")


def test_top_level_must_be_a_mapping() -> None:
    assert spec_problems("- name\n- t\n") == [
        "f.yaml:1:1: the system file: expected a mapping (name: value)"
    ]


# ----------------------------------------------------------------------------- coordinates


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("coordinates: [q1, q2, q1]", "f.yaml:2:23: coordinate 'q1' is listed twice"),
        ("coordinates: []", "f.yaml:2:14: coordinates: the list is empty"),
        ("coordinates: q1", "f.yaml:2:14: coordinates: expected a list"),
        (
            "coordinates: [1q, q2]",
            "f.yaml:2:15: coordinates: expected a name (a letter, then letters, digits or _),"
            " found '1q'",
        ),
        (
            "coordinates: [q1, pi]",
            "f.yaml:2:19: coordinates: 'pi' is a reserved constant and cannot be redefined",
        ),
    ],
)
def test_coordinates_errors(line: str, expected: str) -> None:
    assert expected in spec_problems(variant("coordinates: [q1, q2]", line))


def test_a_coordinate_may_not_take_a_momentum_name() -> None:
    text = variant("coordinates: [q1, q2]", "coordinates: [q1, p2]")
    assert "f.yaml:2:19: 'p2' is reserved for the momentum of coordinate 2" in problems(text)


# ----------------------------------------------------------------------------- parameters

PARAMS = """\
  g: 2
  r: "3/2"
  d: 9.81
  e: "-(r + g)/g*d"
  later: "x*2"
  x: 3
  n: null
  f: "2*n"
"""


def test_parameter_kinds_number_rational_decimal_expression_null() -> None:
    s = build(variant("  g: 2\n", PARAMS))
    assert value(s, "g") == 2
    assert value(s, "r") == sp.Rational(3, 2)
    assert value(s, "d") == sp.Rational(981, 100)  # exact, not a float
    # -(3/2 + 2)/2 * 981/100 = -7/4 * 981/100
    assert value(s, "e") == sp.Rational(-7, 4) * sp.Rational(981, 100)
    # defined before the parameter it depends on: resolved in dependency order
    assert value(s, "later") == 6
    n = sp.Symbol("n", real=True)
    assert value(s, "n") == n
    assert value(s, "f") == 2 * n
    assert s.free == (n,)


@pytest.mark.parametrize(
    ("params", "expected"),
    [
        ('  a: "b + 1"\n  b: "2*a"\n', "f.yaml:5:3: parameters form a cycle: a -> b -> a"),
        (
            '  a: "b"\n  b: "c"\n  c: "a"\n',
            "f.yaml:5:3: parameters form a cycle: a -> b -> c -> a",
        ),
        ('  a: "a + 1"\n', "f.yaml:5:3: parameters form a cycle: a -> a"),
        # x depends on the cycle but is not part of it
        ('  x: "y"\n  y: "z"\n  z: "y"\n', "f.yaml:6:3: parameters form a cycle: y -> z -> y"),
    ],
)
def test_parameter_cycle_is_named(params: str, expected: str) -> None:
    assert problems(variant("  g: 2\n", "  g: 2\n" + params)) == [expected]


def test_parameter_may_not_use_a_coordinate() -> None:
    found = problems(variant("  g: 2\n", '  g: 2\n  a: "q1 + 1"\n'))
    assert "f.yaml:5:6: parameter 'a' uses coordinate 'q1'; parameters must be constants" in found


@pytest.mark.parametrize(
    ("params", "expected"),
    [
        ("  q1: 1\n", "f.yaml:4:3: parameter 'q1' has the same name as a coordinate"),
        ("  p1: 1\n", "f.yaml:4:3: 'p1' is reserved for the momentum of coordinate 1"),
        (
            "  pi: 1\n",
            "f.yaml:4:3: parameters key: 'pi' is a reserved constant and cannot be redefined",
        ),
    ],
)
def test_parameter_names_that_clash(params: str, expected: str) -> None:
    text = variant("  g: 2\n", params).replace('"g*cos(q2)"', '"cos(q2)"')
    assert expected in problems(text)


def test_parameters_must_be_a_mapping() -> None:
    text = variant("parameters:\n  g: 2", "parameters: [g]").replace('"g*cos(q2)"', '"cos(q2)"')
    assert spec_problems(text) == ["f.yaml:3:13: parameters: expected a mapping (name: value)"]


def test_parameter_expression_error_points_inside_the_expression() -> None:
    # '  g: "2*(1 + hh)"': the quote is column 6, hh is at offset 7 of the text -> column 14
    found = problems(variant("  g: 2", '  g: "2*(1 + hh)"'))
    assert len(found) == 1
    assert found[0].startswith("f.yaml:4:14: parameter 'g': unknown name 'hh'")


# ----------------------------------------------------------------------------- --set overrides


def test_override_replaces_a_value_and_propagates_to_dependents() -> None:
    text = variant("  g: 2\n", '  g: 2\n  a: 2\n  c: "a + 1"\n')
    assert value(build(text), "c") == 3
    s = build(text, {"a": "5"})
    assert value(s, "a") == 5 and value(s, "c") == 6
    assert s.overrides == {"a": "5"}
    s = build(text, {"a": "1/3"})
    assert value(s, "c") == sp.Rational(4, 3)


def test_override_to_null_makes_a_free_symbol() -> None:
    text = variant("  g: 2\n", '  g: 2\n  a: 2\n  c: "a + 1"\n')
    s = build(text, {"a": "null"})
    a = sp.Symbol("a", real=True)
    assert value(s, "a") == a and value(s, "c") == a + 1
    assert s.free == (a,)


def test_override_of_an_unknown_parameter_lists_the_parameters() -> None:
    text = variant("  g: 2\n", "  g: 2\n  a: 2\n")
    assert problems(text, {"zz": "1"}) == ["--set zz: unknown parameter 'zz' (parameters: g, a)"]


def test_override_value_is_parsed_safely() -> None:
    found = problems(BASE, {"g": "__import__('os').system('true')"})
    assert len(found) == 1 and "is not allowed" in found[0]
    assert found[0].startswith("<--set g>:1:")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        # positions are <--set NAME>:1:COL, COL the 1-based column inside the value
        ("yes", "<--set g>:1:1: parameter 'g': unknown name 'yes'"),
        ("2 + foo", "<--set g>:1:5: parameter 'g': unknown name 'foo'"),
        ("  2 + foo", "<--set g>:1:7: parameter 'g': unknown name 'foo'"),  # blanks count
        ("2 +", "<--set g>:1:"),
        ("q1 + 1", "<--set g>:1:1: parameter 'g' uses coordinate 'q1'"),
    ],
)
def test_error_in_an_override_names_the_option(text: str, expected: str) -> None:
    found = problems(BASE, {"g": text})
    assert len(found) == 1, found
    assert found[0].startswith(expected), found


# ----------------------------------------------------------------------------- finite values

FINITE = """\
  a1: 1
  a2: -2
  gam1: "1/(a1 + a2)"
  h: "2*gam1"
"""


def test_parameter_that_is_not_finite_is_located_at_the_parameter() -> None:
    text = variant("  g: 2\n", "  g: 2\n" + FINITE)
    assert value(build(text), "h") == -2
    # with a2 = -1, a1 + a2 = 0: gam1 is reported (line 7, value at column 9), h is not
    assert problems(text, {"a2": "-1"}) == [
        "f.yaml:7:9: parameter 'gam1' is not finite: division by zero (with --set a2=-1)"
    ]
    # written in the file, there is no --set to mention
    assert problems(variant("  a2: -2", "  a2: -1", text)) == [
        "f.yaml:7:9: parameter 'gam1' is not finite: division by zero"
    ]


@pytest.mark.parametrize(
    ("params", "expected"),
    [
        ('  a: -1\n  b: "sqrt(a)"\n', "f.yaml:6:6: parameter 'b' is not real: square root of a negative number"),
        ('  a: 0\n  b: "log(a)"\n', "f.yaml:6:6: parameter 'b' is not finite: log(0)"),
        ('  a: 2\n  b: "asin(a)"\n', "f.yaml:6:6: parameter 'b' is not real: asin(2) is not real"),
        ('  a: "pi/2"\n  b: "tan(a)"\n', "f.yaml:6:6: parameter 'b' is not finite: tan(pi/2) is infinite"),
    ],
)
def test_parameter_values_must_be_finite_and_real(params: str, expected: str) -> None:
    assert problems(variant("  g: 2\n", "  g: 2\n" + params)) == [expected]


def test_free_parameter_in_a_denominator_is_not_an_error() -> None:
    s = build(variant("  g: 2\n", '  g: 2\n  a: null\n  b: "1/a"\n'))
    assert value(s, "b") == 1 / sp.Symbol("a", real=True)


def test_inertia_wheel_with_a_zero_denominator_is_an_error_at_gam1() -> None:
    path = Path(__file__).parent.parent / "systems" / "inertia_wheel.yaml"
    lines = path.read_text().splitlines()
    row = next(i for i, line in enumerate(lines) if line.startswith("  gam1:"))
    col = lines[row].index('"') + 1
    with pytest.raises(SpecError) as info:
        build_system(load_spec(path), {"a2": "-1"})  # a1 = 1: a1 + a2 = 0
    assert [p.format() for p in info.value.problems] == [
        f"{path}:{row + 1}:{col}: parameter 'gam1' is not finite: division by zero"
        " (with --set a2=-1)"
    ]


# ----------------------------------------------------------------------------- invariants


def test_default_gain_names_k_for_one_and_k1_k2_for_several() -> None:
    one = build(variant('  - {expr: "3*q1 - q2", gain: k}', '  - {expr: "3*q1 - q2"}'))
    assert [i.gain for i in one.invariants] == ["k"]
    two = variant('  - {expr: "3*q1 - q2", gain: k}', '  - "3*q1 - q2"\n  - {expr: "q1"}')
    assert [i.gain for i in build(two).invariants] == ["k1", "k2"]
    mixed = variant('  - {expr: "3*q1 - q2", gain: k}', '  - {expr: "3*q1 - q2", gain: kz}\n  - q1')
    s = build(mixed)
    assert [i.gain for i in s.invariants] == ["kz", "k2"]
    assert s.gain_names == ("kz", "k2")
    assert sp.expand(s.invariants[1].expr - q1) == 0


def test_invariants_sharing_a_gain_have_one_gain_name() -> None:
    text = variant(
        '  - {expr: "3*q1 - q2", gain: k}', '  - {expr: "3*q1", gain: k}\n  - {expr: "q2", gain: k}'
    )
    assert build(text).gain_names == ("k",)


@pytest.mark.parametrize(
    ("entry", "expected"),
    [
        (
            '  - {expr: "3*q1 - q2", gian: k}',
            "f.yaml:10:25: invariants[1]: unknown key 'gian'; did you mean 'gain'?"
            " (valid keys: expr, gain)",
        ),
        ("  - {gain: k}", "f.yaml:10:5: invariants[1]: missing key 'expr'"),
        (
            '  - {expr: "3*q1 - q2", gain: 1k}',
            "f.yaml:10:31: invariants[1].gain: expected a name (a letter, then letters, digits"
            " or _), found '1k'",
        ),
        ("  - [q1]", "f.yaml:10:5: invariants[1]: expected a mapping (name: value)"),
    ],
)
def test_invariant_entry_errors(entry: str, expected: str) -> None:
    assert spec_problems(variant('  - {expr: "3*q1 - q2", gain: k}', entry)) == [expected]


def test_empty_invariants_list() -> None:
    text = variant('invariants:\n  - {expr: "3*q1 - q2", gain: k}', "invariants: []")
    assert spec_problems(text) == [
        "f.yaml:9:13: invariants: the list is empty; give at least one z_i(q),"
        " or `idapbc invariants FILE -o NEW.yaml` can derive them from (6)"
    ]


def test_gain_may_not_reuse_a_parameter_name() -> None:
    text = variant("gain: k}", "gain: g}")
    assert problems(text) == ["f.yaml:10:31: gain 'g' has the same name as a parameter"]


def test_invariant_expression_error_points_at_the_name() -> None:
    # '  - {expr: "3*q1 - w2", ...': quote at column 12, w2 at offset 7 -> column 20
    found = problems(variant('"3*q1 - q2"', '"3*q1 - w2"'))
    assert found == ["f.yaml:10:20: invariants[1].expr: unknown name 'w2'; did you mean 'q2'?"]


# ----------------------------------------------------------------------------- equilibrium


def test_equilibrium_values_may_use_parameters() -> None:
    text = variant("  g: 2\n", '  g: 2\n  x_d: "1/2"\n').replace(
        "equilibrium: {q1: 0, q2: 0}", 'equilibrium: {q1: "2*x_d", q2: 0}'
    )
    assert build(text).ground(sp.Matrix(build(text).qd), at_qd=False) == sp.Matrix([1, 0])


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        (
            "equilibrium: {q1: 0, q3: 0}",
            "f.yaml:11:22: equilibrium: 'q3' is not a coordinate (coordinates: q1, q2)",
        ),
        ("equilibrium: {q1: 0}", "f.yaml:11:1: equilibrium: no value for q2"),
        ("equilibrium: [0, 0]", "f.yaml:11:14: equilibrium: expected a mapping (name: value)"),
        (
            "equilibrium: {q1: 0, q2: 0, q1: 1}",
            "f.yaml:11:29: duplicate key 'q1' in equilibrium (first given at line 11)",
        ),
    ],
)
def test_equilibrium_errors(line: str, expected: str) -> None:
    assert problems(variant("equilibrium: {q1: 0, q2: 0}", line)) == [expected]


def test_equilibrium_value_may_not_use_a_coordinate() -> None:
    found = problems(variant("equilibrium: {q1: 0, q2: 0}", "equilibrium: {q1: 0, q2: q1}"))
    assert len(found) == 1
    assert found[0].startswith("f.yaml:11:26: equilibrium 'q2': unknown name 'q1'")


def test_missing_equilibrium_coordinate_is_reported_with_other_mistakes() -> None:
    text = variant("equilibrium: {q1: 0, q2: 0}", "equilibrium: {q1: 0}")
    found = problems(variant('V: "g*cos(q2)"', 'V: "g*cos(q2) + foo"', text))
    assert "f.yaml:11:1: equilibrium: no value for q2" in found
    assert len(found) == 2  # and foo in V (6:17)


def test_missing_equilibrium_coordinate_is_reported_when_its_value_is_wrong_too() -> None:
    # q1's value is wrong (one mistake) and q2 has none (another): both are reported once.
    found = problems(variant("equilibrium: {q1: 0, q2: 0}", 'equilibrium: {q1: "hh"}'))
    assert found == [  # in file order
        "f.yaml:11:1: equilibrium: no value for q2",
        "f.yaml:11:20: equilibrium 'q1': unknown name 'hh'; declared names: g",
    ]


def test_a_name_that_is_not_a_coordinate_stands_for_the_missing_one() -> None:
    # {q1: 0, q3: 0}: most likely q2 misspelled, one mistake, reported once
    found = problems(variant("equilibrium: {q1: 0, q2: 0}", "equilibrium: {q1: 0, q3: 0}"))
    assert found == ["f.yaml:11:22: equilibrium: 'q3' is not a coordinate (coordinates: q1, q2)"]


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ('"1/(g - 2)"', "is not finite: division by zero"),  # g = 2
        ('"sqrt(-g)"', "is not real: square root of a negative number"),
        ('"log(g - 2)"', "is not finite: log(0)"),
    ],
)
def test_equilibrium_value_must_be_finite_and_real(value: str, expected: str) -> None:
    found = problems(variant("{q1: 0, q2: 0}", "{q1: 0, q2: " + value + "}"))
    # the value begins at column 26 ('equilibrium: {q1: 0, q2: ' is 25 characters)
    assert found == [f"f.yaml:11:26: equilibrium 'q2' {expected}"]


# ----------------------------------------------------------------------------- gains, Kv


def test_gains_are_parsed_with_parameters() -> None:
    s = build(BASE + 'gains: {k: "2*g"}\n')
    assert s.gains is not None and s.ground(s.gains["k"]) == 4


def test_gain_value_must_be_finite() -> None:
    # 'gains: {k: "1/(g - 2)"}' on line 12: the value's quote at column 12; g = 2
    assert problems(BASE + 'gains: {k: "1/(g - 2)"}\n') == [
        "f.yaml:12:12: gains 'k' is not finite: division by zero"
    ]
    assert problems(BASE + 'gains: {k: "1/(g - 3)"}\n', {"g": "3"}) == [
        "f.yaml:12:12: gains 'k' is not finite: division by zero (with --set g=3)"
    ]


def test_unknown_gain_name_lists_the_gains() -> None:
    text = BASE + 'gains: {k: "2*g", kk: 1}\n'
    assert problems(text) == [
        "f.yaml:12:19: gains: 'kk' is not the gain of any invariant (gains: k)"
    ]


def test_kv_may_use_parameters_but_not_coordinates() -> None:
    s = build(BASE + 'Kv: [["g/4"]]\n')
    assert s.Kv is not None and s.ground(s.Kv) == sp.Matrix([[sp.Rational(1, 2)]])
    found = problems(BASE + 'Kv: [["q1"]]\n')
    assert len(found) == 1 and found[0].startswith("f.yaml:12:8: Kv[1,1]: unknown name 'q1'")


# ----------------------------------------------------------------------------- J2 and momenta


def test_momenta_are_allowed_in_j2() -> None:
    s = build(BASE + 'J2: [[0, "p1*q2 + p2"], ["-p1*q2 - p2", 0]]\n')
    p1, p2 = sp.symbols("p1 p2", real=True)
    assert s.J2 is not None and sp.expand(s.J2[0, 1] - (p1 * q2 + p2)) == 0


@pytest.mark.parametrize(
    ("old", "new", "expected_prefix"),
    [
        ('V: "g*cos(q2)"', 'V: "g*cos(q2) + p1"', "f.yaml:6:17: V: unknown name 'p1'"),
        ('"3*q1 - q2"', '"3*q1 - p2"', "f.yaml:10:20: invariants[1].expr: unknown name 'p2'"),
        ("M: [[1, 0], [0, 1]]", 'M: [[1, 0], [0, "p2"]]', "f.yaml:5:18: M[2,2]: unknown name 'p2'"),
        ('V: "g*cos(q2)"', 'V: "g*cos(q2)"\nVdn: "p1"', "f.yaml:7:7: Vdn: unknown name 'p1'"),
    ],
)
def test_momenta_are_not_allowed_outside_j2(old: str, new: str, expected_prefix: str) -> None:
    found = problems(variant(old, new))
    assert len(found) == 1 and found[0].startswith(expected_prefix)


def test_j2_knows_only_the_momenta_of_the_coordinates() -> None:
    # n = 2: p3 does not exist. 'J2: [[0, "p3"], ["-p3", 0]]': p3 at columns 11 and 20.
    found = problems(BASE + 'J2: [[0, "p3"], ["-p3", 0]]\n')
    assert [f.split(": unknown name")[0] for f in found] == [
        "f.yaml:12:11: J2[1,2]",
        "f.yaml:12:20: J2[2,1]",
    ]


# ----------------------------------------------------------------------------- Vdn


def test_vdn_is_parsed_and_located() -> None:
    s = build(BASE + 'Vdn: "g*q2**2/2"\n')
    assert s.Vdn is not None and sp.expand(s.ground(s.Vdn, at_qd=False) - q2**2) == 0
    found = problems(BASE + 'Vdn: "g*q2**2/2 + zz"\n')
    assert len(found) == 1 and found[0].startswith("f.yaml:12:19: Vdn: unknown name 'zz'")


# ----------------------------------------------------------------------------- matrices


def test_a_flat_list_is_a_column() -> None:
    s = build(variant("G: [[1], [0]]", "G: [1, 0]"))
    assert s.G == sp.Matrix([[1], [0]])


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("M: [[1, 0], [0]]", "f.yaml:5:13: M: row 2 has 1 entries, row 1 has 2"),
        ("M: []", "f.yaml:5:4: M: the matrix has no rows"),
        ("M: [[], []]", "f.yaml:5:4: M: rows are empty"),
        ("M: 5", "f.yaml:5:4: M (a list of rows): expected a list"),
        (
            "M: [[{a: 1}, 0], [0, 1]]",
            "f.yaml:5:6: M[1,1]: expected a number or an expression, found a mapping",
        ),
        (
            "M: [[1, 0], [0, null]]",
            "f.yaml:5:17: M[2,2]: expected a number or an expression, found null",
        ),
    ],
)
def test_matrix_shape_errors(line: str, expected: str) -> None:
    assert spec_problems(variant("M: [[1, 0], [0, 1]]", line)) == [expected]


def test_anchors_and_aliases_are_ordinary_values() -> None:
    text = variant("M: [[1, 0], [0, 1]]", "M: &unit [[1, 0], [0, 1]]").replace(
        "Md: [[2, 1], [1, 3]]", "Md: *unit"
    )
    s = build(text)
    assert s.Md == s.M == sp.eye(2)


# ----------------------------------------------------------------------------- YAML 1.1 quirks

BOOLEANS = ["yes", "no", "on", "off", "true", "False", "y", "N", "YES"]
SCIENTIFIC = ["1e-6", "1E6", "2.5e+3", "-3e2"]
SEXAGESIMAL = ["1:30", "190:20:30"]
OTHER_INTS = ["017", "0o17", "0x1F", "0b101", "1_000"]
NOT_FINITE = [".inf", "-.inf", ".nan"]


@pytest.mark.parametrize("text", BOOLEANS)
def test_boolean_where_a_number_belongs(text: str) -> None:
    found = spec_problems(variant("  g: 2", f"  g: {text}"))
    assert found == [
        f"f.yaml:4:6: parameters 'g': found boolean-like '{text}' where a number or expression"
        " belongs (YAML 1.1 reads it as a boolean); quote it if it is a name"
    ]


@pytest.mark.parametrize("text", SCIENTIFIC)
def test_scientific_notation_is_refused(text: str) -> None:
    found = spec_problems(variant("  g: 2", f"  g: {text}"))
    assert found == [
        f"f.yaml:4:6: parameters 'g': scientific notation '{text}' is not accepted"
        " (YAML 1.1 reads it inconsistently); write a decimal such as 0.000001"
        ' or a fraction such as "1/1000000"'
    ]


@pytest.mark.parametrize("text", SEXAGESIMAL)
def test_base_60_is_refused(text: str) -> None:
    found = spec_problems(variant("  g: 2", f"  g: {text}"))
    assert found == [
        f"f.yaml:4:6: parameters 'g': '{text}' is a YAML 1.1 base-60 number;"
        " quote it or write a decimal"
    ]


@pytest.mark.parametrize("text", OTHER_INTS)
def test_octal_hex_binary_and_underscores_are_refused(text: str) -> None:
    found = spec_problems(variant("  g: 2", f"  g: {text}"))
    assert found == [
        f"f.yaml:4:6: parameters 'g': '{text}' is an octal, hexadecimal, binary or underscored"
        " number in YAML 1.1; write a plain decimal"
    ]


@pytest.mark.parametrize("text", NOT_FINITE)
def test_infinity_and_nan_are_refused(text: str) -> None:
    found = spec_problems(variant("  g: 2", f"  g: {text}"))
    assert found == [f"f.yaml:4:6: parameters 'g': '{text}' is not a finite number"]


@pytest.mark.parametrize(
    ("old", "new", "expected_prefix"),
    [
        # 'M: [[yes, 0], ...': the entry starts at column 6
        ("M: [[1, 0], [0, 1]]", "M: [[yes, 0], [0, 1]]", "f.yaml:5:6: M[1,1]: found boolean-like"),
        ('V: "g*cos(q2)"', "V: on", "f.yaml:6:4: V: found boolean-like 'on'"),
        ("{q1: 0, q2: 0}", "{q1: 0, q2: 1e-6}", "f.yaml:11:26: equilibrium 'q2': scientific"),
        ("G: [[1], [0]]", "G: [[0x1], [0]]", "f.yaml:7:6: G[1,1]: '0x1' is an octal"),
    ],
)
def test_quirks_are_refused_in_every_number_position(
    old: str, new: str, expected_prefix: str
) -> None:
    found = spec_problems(variant(old, new))
    assert len(found) == 1 and found[0].startswith(expected_prefix), found


@pytest.mark.parametrize(
    ("text", "expected"),
    [("0.000001", sp.Rational(1, 1000000)), (".5", sp.Rational(1, 2)), ("-2", -2),
     ("+3", 3), ("5.", 5), ("0", 0), ("2.50", sp.Rational(5, 2))],
)  # fmt: skip
def test_plain_decimals_are_exact_numbers(text: str, expected: sp.Expr) -> None:
    assert value(build(variant("  g: 2", f"  g: {text}")), "g") == expected


def test_quoted_yes_is_expression_text_and_an_unknown_name() -> None:
    # The quote is at column 4, so the text (and the name) starts at column 5.
    found = problems(variant('V: "g*cos(q2)"', 'V: "yes"'))
    assert found == ["f.yaml:6:5: V: unknown name 'yes'; declared names: g, q1, q2"]
    found = problems(variant('V: "g*cos(q2)"', "V: 'on'"))
    assert found == ["f.yaml:6:5: V: unknown name 'on'; declared names: g, q1, q2"]


def test_quoted_scientific_notation_is_refused_by_the_parser() -> None:
    found = problems(variant('V: "g*cos(q2)"', 'V: "1e-6*q2"'))
    assert len(found) == 1
    assert found[0].startswith("f.yaml:6:5: V: scientific notation '1e-6'")


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ('V: "g*cos(q2)"', 'V: "g*cos(q2)"\nV: "q1"',
         "f.yaml:7:1: duplicate key 'V' in the system file (first given at line 6)"),
        ("  g: 2", "  g: 2\n  g: 3",
         "f.yaml:5:3: duplicate key 'g' in parameters (first given at line 4)"),
        ("gain: k}", "expr: q1}",
         "f.yaml:10:25: duplicate key 'expr' in invariants[1] (first given at line 10)"),
    ],
)  # fmt: skip
def test_duplicate_keys_are_errors(old: str, new: str, expected: str) -> None:
    assert spec_problems(variant(old, new)) == [expected]


@pytest.mark.parametrize(
    ("value", "tag"),
    [
        ('!!python/object/apply:os.system ["true"]',
         "tag:yaml.org,2002:python/object/apply:os.system"),
        ("!!python/object:os.system {}", "tag:yaml.org,2002:python/object:os.system"),
        ('!!python/name:os.system ""', "tag:yaml.org,2002:python/name:os.system"),
        ('!!binary "AAAA"', "tag:yaml.org,2002:binary"),
        ('!custom "x"', "!custom"),
    ],
)  # fmt: skip
def test_explicit_tags_are_refused(value: str, tag: str) -> None:
    found = spec_problems(variant('V: "g*cos(q2)"', f"V: {value}"))
    assert f"f.yaml:6:4: YAML tag '{tag}' is not allowed in a system file" in found


def test_yaml_syntax_error_is_located() -> None:
    # a tab cannot start a token: line 2, column 1
    assert spec_problems("name: t\n\tV: 1\n") == [
        "f.yaml:2:1: invalid YAML: found character '\\t' that cannot start any token"
    ]


def test_alias_bomb_is_fast() -> None:
    # 9**8 visits of one list if the node graph were walked as a tree (about 30 s).
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 8)]
    # Timed in bench/bench_limits.py; here only the answer is checked.
    found = spec_problems(BASE + "\n".join(lines) + "\n")
    assert found[0].startswith("f.yaml:12:1: unknown key 'a0'")


def test_recursive_alias_is_an_error_not_a_crash() -> None:
    found = spec_problems(variant("M: [[1, 0], [0, 1]]", "M: &m [*m]"))
    # M's only row is M itself, whose only entry is M again: a list where a number belongs
    assert found == ["f.yaml:5:4: M[1,1]: expected a number or an expression, found a list"]


def test_deep_nesting_is_an_error_not_a_crash() -> None:
    found = spec_problems(BASE + "x: " + "[" * 800 + "]" * 800 + "\n")
    assert found == ["f.yaml:1:1: invalid YAML: lists or mappings are nested too deeply"]


# ----------------------------------------------------------------- positions inside expressions


@pytest.mark.parametrize(
    ("line", "col"),
    [
        ('V: "g*cos(q2) + foo"', 17),  # quote at 4: text from 5, foo at offset 12
        ("V: 'g*cos(q2) + foo'", 17),  # single quotes alike
        ("V: g*cos(q2) + foo", 16),  # plain: text from 4
        ('V: "  g + foo"', 11),  # leading blanks inside the quotes count
        ('V: "g*cos(q2) + foo"   # a comment', 17),
    ],
)
def test_column_inside_an_expression_points_at_the_name(line: str, col: int) -> None:
    found = problems(variant('V: "g*cos(q2)"', line))
    assert found == [f"f.yaml:6:{col}: V: unknown name 'foo'; declared names: g, q1, q2"]


@pytest.mark.parametrize(
    ("block", "line", "col"),
    [
        (">-\n  g*cos(q2) + foo", 7, 15),  # content indented 2: text from column 3
        ("|-\n    g*cos(q2) + foo", 7, 17),  # indented 4
        # A leading blank line stays in the value as a newline: located at the scalar.
        (">-\n\n  g*cos(q2) + foo", 6, 4),
        ("|2-\n     g*cos(q2) + foo", 7, 18),  # indicator 2: 3 blanks belong to the text
    ],
)
def test_column_inside_a_block_scalar(block: str, line: int, col: int) -> None:
    found = problems(variant('V: "g*cos(q2)"', f"V: {block}"))
    assert found == [f"f.yaml:{line}:{col}: V: unknown name 'foo'; declared names: g, q1, q2"]


def test_column_inside_a_matrix_entry() -> None:
    # 'M: [[1, 0], [0, "1 + g*bar"]]': quote at 17, bar at offset 6 -> 24
    found = problems(variant("M: [[1, 0], [0, 1]]", 'M: [[1, 0], [0, "1 + g*bar"]]'))
    assert found == ["f.yaml:5:24: M[2,2]: unknown name 'bar'; declared names: g, q1, q2"]


def test_column_inside_an_equilibrium_value() -> None:
    # '{q1: 0, q2: "g/hh"}': quote at 26, hh at offset 2 -> 29
    found = problems(variant("{q1: 0, q2: 0}", '{q1: 0, q2: "g/hh"}'))
    assert found == ["f.yaml:11:29: equilibrium 'q2': unknown name 'hh'; declared names: g"]


def test_multi_line_scalars_are_flagged() -> None:
    spec = parse_spec(variant('V: "g*cos(q2)"', 'V: "g*cos(q2)\n   + q1"'), "f.yaml")
    assert not spec.V.single_line
    assert parse_spec(BASE, "f.yaml").V.single_line


@pytest.mark.parametrize(
    "new",
    [
        'V: "g*cos(q2)\n   + foo"',  # double-quoted, folded
        "V: 'g*cos(q2)\n   + foo'",  # single-quoted
        "V: g*cos(q2)\n   + foo",  # plain
    ],
)
def test_error_in_a_multi_line_scalar_is_not_placed_past_the_line_end(new: str) -> None:
    # The folded value is 'g*cos(q2) + foo'; foo is on line 7, so 6:17 (past the end of
    # line 6, which has 13 characters) is wrong. The scalar's start 6:4 is honest.
    found = problems(variant('V: "g*cos(q2)"', new))
    assert found == ["f.yaml:6:4: V: unknown name 'foo'; declared names: g, q1, q2"]


def test_error_in_a_multi_line_parameter_is_placed_at_its_start() -> None:
    # '  g: "2 +\n    3 + )"': the quote is at 4:6; the ')' is on line 5
    found = problems(variant("  g: 2", '  g: "2 +\n    3 + )"'))
    assert len(found) == 1 and found[0].startswith("f.yaml:4:6: parameter 'g': ")


def test_a_parameter_syntax_error_is_reported_once() -> None:
    found = problems(variant("  g: 2", '  g: "2 +"'))
    assert len(found) == 1


def test_a_parameter_using_a_coordinate_is_reported_once() -> None:
    found = problems(variant("  g: 2\n", '  g: 2\n  a: "q1 + 1"\n'))
    assert found == ["f.yaml:5:6: parameter 'a' uses coordinate 'q1'; parameters must be constants"]


def test_dependents_of_a_wrong_parameter_are_not_reported_again() -> None:
    found = problems(variant("  g: 2\n", '  g: 2\n  a: "q1 + 1"\n  b: "2*a"\n  c: "1/(b - 2)"\n'))
    assert found == ["f.yaml:5:6: parameter 'a' uses coordinate 'q1'; parameters must be constants"]


# ----------------------------------------------------------------------------- files


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert [p.format() for p in info.value.problems] == [
        f"{path}:1:1: cannot read file: No such file or directory"
    ]


def test_file_that_is_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.yaml"
    path.write_bytes(b"name: caf\xe9\n")
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert [p.format() for p in info.value.problems] == [
        f"{path}:1:1: file is not UTF-8 text (byte 9)"
    ]


def test_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.yaml"
    path.write_text("# nothing\n")
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert [p.format() for p in info.value.problems] == [
        f"{path}:1:1: the file is empty; expected a mapping of system keys"
    ]


def test_oversized_file(tmp_path: Path) -> None:
    path = tmp_path / "big.yaml"
    path.write_text(BASE + "# " + "x" * 1_000_001 + "\n")
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert "larger than 1000000 bytes" in info.value.problems[0].message


def test_several_independent_mistakes_are_all_reported() -> None:
    with pytest.raises(SpecError) as info:
        load_spec(DATA / "several_mistakes.yaml")
    assert len(info.value.problems) == 7
    assert {p.position.line for p in info.value.problems if p.position} == {2, 4, 5, 6, 11, 13, 15}


# ----------------------------------------------------------------------------- units


def test_units_are_read_in_coordinate_order() -> None:
    text = BASE + 'units:\n  coordinates: {q2: m, q1: rad}\n  time: s\n  inputs: ["N*m"]\n  note: >\n    normalised\n    model\n'
    u = parse_spec(text, "f.yaml").units
    assert u is not None
    assert u.coordinates == (("q1", "rad"), ("q2", "m"))  # the file's coordinate order, not the key order
    assert (u.time, u.inputs, u.note) == ("s", ("N*m",), "normalised model")
    assert u.coordinate("q2") == "m" and u.coordinate("q3") is None
    assert parse_spec(BASE, "f.yaml").units is None  # the key is optional


@pytest.mark.parametrize(
    ("block", "expected"),
    [
        # positions counted on BASE (11 lines) + the block from line 12
        ("units: {}\n", "f.yaml:12:8: units: the mapping is empty; give at least one of coordinates, time, inputs, note"),
        ("units: rad\n", "f.yaml:12:8: units: expected a mapping (name: value)"),
        ("units:\n  tme: s\n", "f.yaml:13:3: units: unknown key 'tme'; did you mean 'time'? (valid keys: coordinates, time, inputs, note)"),
        ("units:\n  coordinates: {q3: rad}\n", "f.yaml:13:17: units.coordinates: 'q3' is not a coordinate (coordinates: q1, q2)"),
        ("units:\n  time: \"s; rm\"\n", "f.yaml:13:9: units.time: 's; rm' is not a unit: expected 1 to 32 characters of letters,"
         " digits, spaces and . * / ^ ( ) _ - % (e.g. rad, m, s, N*m, 1 for dimensionless)"),
        ("units:\n  time:\n", "f.yaml:13:8: units.time: expected a unit such as rad, m, s or N*m (text)"),
        ("units:\n  inputs: [N, N]\n", "f.yaml:13:11: units.inputs: 2 unit(s) for 1 input(s) (one per column of G)"),
        ("units:\n  inputs: N\n", "f.yaml:13:11: units.inputs: expected a list"),
        ("units:\n  coordinates: {q1: [rad]}\n", "f.yaml:13:21: units.coordinates 'q1': expected a unit such as rad, m, s or N*m (text)"),
    ],
)
def test_bad_units_are_located(block: str, expected: str) -> None:
    assert spec_problems(BASE + block) == [expected]


def test_bad_units_exit_2_with_position(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from idapbc_cli.cli import app

    f = tmp_path / "u.yaml"
    f.write_text(BASE + "units:\n  coordinates: {q1: \"rad\\n\"}\n")
    res = CliRunner().invoke(app, ["check", str(f)])
    assert res.exit_code == 2
    # the newline is refused (not stripped silently), at the value
    assert f"{f}:13:21: units.coordinates 'q1': 'rad\\n' is not a unit" in res.output
    assert "Traceback" not in res.output
