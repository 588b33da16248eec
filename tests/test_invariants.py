"""Tests of ``idapbc invariants`` (idapbc_cli.design.invariants): the invariants of (6), derived.

Every bundled design is stripped of its invariants, and the command must find
invariants of the same function class.  They are compared as functions, not as
strings: at 50 seeded points near q_d the Jacobian of (z_given, z_derived) must
have rank m, computed here with sympy's diff and numpy's SVD.  ``idapbc check`` on
the written file must give the same Finsler verdict as the original; with one gain
the same k*·|grad z(q_d)|^2 (the bound scales with the parametrization of z), with
several gains gradients at q_d that span the same space.  The expected method of
each design comes from how systems/DERIVATIONS.md derived its invariant (linear
from a constant Gamma, log terms by reduction to one coordinate, the cable robot's
x and y^2 + z^2 by characteristics); the method-4 and Frobenius fixtures carry
their hand derivation in their headers.
"""

from __future__ import annotations

import difflib
import json
import os
import random
import stat
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from typer.testing import CliRunner, Result

from idapbc_cli.analysis.check import CheckOptions, load_system, run_check
from idapbc_cli.base.errors import IdapbcError
from idapbc_cli.cli import app
from idapbc_cli.design.invariants import (
    FunctionClass,
    _dependencies,
    bounded,
    fill_invariants,
    function_class,
)
from idapbc_cli.model.expr import parse_expression

ROOT = Path(__file__).parent.parent
SYSTEMS = sorted((ROOT / "systems").glob("*.yaml"))
DATA = Path(__file__).parent / "data"
HINT = "`idapbc invariants FILE -o NEW.yaml` can derive them from (6)"

#: How systems/DERIVATIONS.md derived each design's invariants, as the issue's methods.
EXPECTED_METHOD = {
    "acrobot": "constant",  # z = q1 - mu q2 with constant M_d (the example of method 1)
    "ball_beam": "constant",  # Gamma proportional to the constant row [1, kap]
    "inertia_wheel": "constant",  # constant M and M_d
    "pendubot": "one-coordinate",  # Gamma depends on q2 alone: log(sec q2 + tan q2)
    "cart_pole": "one-coordinate",  # Gamma depends on q1 alone
    "vtol": "one-coordinate",  # v(q3) = M_d G_perp^T depends on q3 alone
    "cable_robot": "characteristics",  # Gamma ~ (0, -z, y): x and y^2 + z^2
}


def invoke(*args: str | Path) -> Result:
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    return result


def strip_invariants(text: str) -> str:
    """The system file without its ``invariants`` block (the bundled files write it in flow style)."""
    lines = text.splitlines(keepends=True)
    out, skipping = [], False
    for line in lines:
        if line.startswith("invariants:"):
            skipping = True
            continue
        if skipping and line.startswith("  - {expr"):
            continue
        skipping = False
        out.append(line)
    assert len(out) < len(lines)
    return "".join(out)


def independent_class(z: sp.Expr, q: tuple[sp.Symbol, ...]) -> str:
    """Linear (zero Hessian), polynomial, or other: decided without the module under test."""
    if all(sp.expand(sp.diff(z, a, b)) == 0 for a in q for b in q):
        return "linear"
    return "polynomial" if z.is_polynomial(*q) else "other"


def gradients(exprs: list[sp.Expr], q: tuple[sp.Symbol, ...]) -> list[list[sp.Expr]]:
    return [[sp.diff(z, x) for x in q] for z in exprs]


def seeded_points(qd: list[float], count: int, seed: int = 13) -> list[list[float]]:
    rng = random.Random(seed)
    return [[x + rng.uniform(-0.25, 0.25) for x in qd] for _ in range(count)]


def numeric_rank(A: np.ndarray) -> int:
    sv = np.linalg.svd(A, compute_uv=False)
    return int(np.sum(sv > 1e-9 * max(1.0, sv[0])))


def grounded_invariants(path: Path) -> tuple[list[sp.Expr], tuple[sp.Symbol, ...], list[float], int]:
    s = load_system(path)
    zs = [inv.expr.xreplace(s.param_values) for inv in s.invariants]
    qd = [float(sp.N(v.xreplace(s.param_values), 30)) for v in s.qd]
    return zs, s.q, qd, s.m


@pytest.fixture(scope="module")
def derived(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, dict[str, object], str]]:
    """Each bundled design stripped of its invariants, then completed by the command."""
    out: dict[str, tuple[Path, dict[str, object], str]] = {}
    tmp = tmp_path_factory.mktemp("derived")
    for path in SYSTEMS:
        stripped = tmp / f"{path.stem}_stripped.yaml"
        stripped.write_text(strip_invariants(path.read_text()))
        new = tmp / f"{path.stem}_new.yaml"
        res = invoke("invariants", stripped, "-o", new, "--json")
        assert res.exit_code == 0, res.stdout + res.stderr
        out[path.stem] = (new, json.loads(res.stdout), stripped.read_text())
    return out


@pytest.mark.parametrize("path", SYSTEMS, ids=lambda p: p.stem)
def test_each_design_gets_invariants_of_the_same_class_by_the_expected_method(
    path: Path, derived: dict[str, tuple[Path, dict[str, object], str]]
) -> None:
    new, doc, _ = derived[path.stem]
    assert doc["status"] == "found"
    assert doc["method"] == EXPECTED_METHOD[path.stem]
    given, q, _, m = grounded_invariants(path)
    got, _, _, _ = grounded_invariants(new)
    assert len(got) == m
    assert sorted(independent_class(z, q) for z in got) == sorted(independent_class(z, q) for z in given)


@pytest.mark.parametrize("path", SYSTEMS, ids=lambda p: p.stem)
def test_derived_invariants_are_functions_of_the_given_ones(
    path: Path, derived: dict[str, tuple[Path, dict[str, object], str]]
) -> None:
    new, _, _ = derived[path.stem]
    given, q, qd, m = grounded_invariants(path)
    got, _, _, _ = grounded_invariants(new)
    both = sp.lambdify(q, gradients([*given, *got], q), modules="numpy")
    for pt in seeded_points(qd, 50):
        A = np.array(both(*pt), dtype=float)
        assert numeric_rank(A[:m]) == m  # the given ones are independent here
        assert numeric_rank(A[m:]) == m  # so are the derived ones
        assert numeric_rank(A) == m  # and together they span no more: the same functions


@pytest.mark.parametrize("path", SYSTEMS, ids=lambda p: p.stem)
def test_check_on_the_written_file_gives_the_same_finsler_verdict_and_bound(
    path: Path, derived: dict[str, tuple[Path, dict[str, object], str]]
) -> None:
    new, _, _ = derived[path.stem]
    before, after = run_check(path), run_check(new)
    assert before.finsler is not None and after.finsler is not None
    assert after.finsler.feasible == before.finsler.feasible
    given, q, qd, m = grounded_invariants(path)
    got, _, _, _ = grounded_invariants(new)
    at = dict(zip(q, [sp.nsimplify(x) for x in qd], strict=True))
    g_old = np.array([[float(sp.N(e.xreplace(at), 30)) for e in r] for r in gradients(given, q)])
    g_new = np.array([[float(sp.N(e.xreplace(at), 30)) for e in r] for r in gradients(got, q)])
    if m == 1:
        (k_old,) = before.bounds.values()
        (k_new,) = after.bounds.values()
        assert k_old.lower is not None and k_new.lower is not None
        lhs = k_old.lower * float(g_old[0] @ g_old[0])
        rhs = k_new.lower * float(g_new[0] @ g_new[0])
        assert lhs == pytest.approx(rhs, rel=1e-9, abs=1e-12)
    else:
        assert numeric_rank(g_old) == numeric_rank(g_new) == m
        assert numeric_rank(np.vstack([g_old, g_new])) == m


@pytest.mark.parametrize("path", SYSTEMS, ids=lambda p: p.stem)
def test_the_written_file_only_adds_the_invariants_lines(
    path: Path, derived: dict[str, tuple[Path, dict[str, object], str]]
) -> None:
    new, doc, stripped = derived[path.stem]
    ops = difflib.SequenceMatcher(None, stripped.splitlines(), new.read_text().splitlines()).get_opcodes()
    changed = [op for op in ops if op[0] != "equal"]
    assert [op[0] for op in changed] == ["insert"]
    added = new.read_text().splitlines()[changed[0][3] : changed[0][4]]
    assert added[0] == "invariants:"
    invs = doc["invariants"]
    assert isinstance(invs, list)
    assert added[1:] == [f'  - {{expr: {json.dumps(i["expr"])}, gain: {i["gain"]}}}' for i in invs]
    # right after the Md / Md_inv value, as in the documented key order
    assert new.read_text().index("invariants:") > new.read_text().index("\nMd")


def test_a_file_that_keeps_its_invariants_gets_only_those_lines_replaced(tmp_path: Path) -> None:
    src = ROOT / "systems" / "pendubot.yaml"
    new = tmp_path / "p.yaml"
    res = invoke("invariants", src, "-o", new)
    assert res.exit_code == 0, res.stdout
    old_lines, new_lines = src.read_text().splitlines(), new.read_text().splitlines()
    diff = [op for op in difflib.SequenceMatcher(None, old_lines, new_lines).get_opcodes() if op[0] != "equal"]
    assert len(diff) == 1 and diff[0][0] == "replace"
    assert old_lines[diff[0][1]].startswith("  - {expr")
    assert new_lines[diff[0][3]].startswith("  - {expr")
    assert "the file's invariants and these are functions of each other" in res.stdout


def test_the_pendubot_invariant_has_the_papers_gradient() -> None:
    # DERIVATIONS.md: grad z(0) = (1, c2 (c1 - c3)/(c3 (c1 - c2))) = (1, 5/9) for the paper's numbers,
    # up to the scale of z; the tool's z has coefficient 1 on q1.
    res = invoke("invariants", ROOT / "systems" / "pendubot.yaml", "--json")
    doc = json.loads(res.stdout)
    (inv,) = doc["invariants"]
    assert inv["grad_at_qd"] == pytest.approx([1.0, 5 / 9], rel=1e-12)
    assert inv["gain"] == "k"
    assert [c["status"] for c in inv["checks"]] == ["pass", "pass"]
    assert [c["id"] for c in inv["checks"]] == ["pde", "invariant_gradient"]


def test_free_parameters_stay_symbols() -> None:
    # VTOL (DERIVATIONS.md): z2 = q2 + (m22/m13) log(...), so with m22 free the derived
    # invariant is linear in m22 and its q3-derivative is proportional to m22.
    res = invoke("invariants", ROOT / "systems" / "vtol.yaml", "--set", "m22=null", "--json")
    assert res.exit_code == 0, res.stdout
    doc = json.loads(res.stdout)
    texts = [i["expr"] for i in doc["invariants"]]
    assert "m22" not in texts[0] and "m22" in texts[1]
    assert doc["status"] == "found"
    # As functions: z2 is linear in m22 (its q3-term is (m22/m13) log(...)), and with the
    # file's m22 put back it is a function of the file's own z2 (rank 1 at seeded points).
    s = load_system(ROOT / "systems" / "vtol.yaml")
    m22 = sp.Symbol("m22", real=True)
    z2 = parse_expression(texts[1], {**{str(x): x for x in s.q}, "m22": m22})
    assert sp.diff(z2, m22, 2) == 0 and sp.diff(z2, m22) != 0
    value = {m22: s.param_values[next(k for k in s.param_values if str(k) == "m22")]}
    given, q, qd, _ = grounded_invariants(ROOT / "systems" / "vtol.yaml")
    both = sp.lambdify(q, gradients([given[1], z2.xreplace(value)], q), modules="numpy")
    for pt in seeded_points(qd, 20):
        assert numeric_rank(np.array(both(*pt), dtype=float)) == 1


def test_method_4_gives_exit_3_and_the_characteristic_system() -> None:
    res = invoke("invariants", DATA / "no_closed_form.yaml")
    assert res.exit_code == 3, res.stdout
    lines = [line.strip() for line in res.stdout.splitlines()]
    assert "dq1/ds = sin(q1*q2) + 2" in lines
    assert "dq2/ds = 1" in lines
    assert "i.e. dq1/dq2 = sin(q1*q2) + 2" in lines
    assert lines[-1] == "result: no closed form found: the characteristic system below is left to solve"
    doc = json.loads(invoke("invariants", DATA / "no_closed_form.yaml", "--json").stdout)
    assert doc["status"] == "not-found" and doc["method"] == "none" and doc["invariants"] == []
    assert doc["frobenius"]["involutive"] is True
    assert [a["method"] for a in doc["attempts"]] == ["constant", "one-coordinate", "characteristics"]


def test_method_4_is_not_written(tmp_path: Path) -> None:
    out = tmp_path / "out.yaml"
    res = invoke("invariants", DATA / "no_closed_form.yaml", "-o", out)
    assert res.exit_code == 3
    assert not out.exists()
    assert f"{out} not written: the characteristic system below is left to solve" in res.stdout
    assert os.listdir(tmp_path) == []


def test_a_distribution_that_is_not_involutive_fails() -> None:
    # Header of tests/data/not_involutive.yaml: [X1, X2] = (0, 0, -2) is not in span(X1, X2) at 0.
    res = invoke("invariants", DATA / "not_involutive.yaml", "--json")
    assert res.exit_code == 1
    doc = json.loads(res.stdout)
    assert doc["status"] == "not-integrable"
    assert doc["frobenius"]["involutive"] is False
    assert doc["frobenius"]["rank"] == 3


def test_check_without_invariants_points_at_the_command(tmp_path: Path) -> None:
    f = tmp_path / "p.yaml"
    f.write_text(strip_invariants((ROOT / "systems" / "pendubot.yaml").read_text()))
    for cmd in ("check", "validate"):
        res = invoke(cmd, f)
        assert res.exit_code == 2
        assert res.stderr.strip().splitlines() == [f"{f}:1:1: missing required key 'invariants'; {HINT}"]


def test_invalid_input_is_a_located_error() -> None:
    res = invoke("invariants", "nope.yaml")
    assert res.exit_code == 2
    assert res.stderr.strip() == "nope.yaml:1:1: cannot read file: No such file or directory"
    res = invoke("invariants", DATA / "toy.yaml", "--deadline", "-1")
    assert res.exit_code == 2
    assert res.stderr.strip() == "--deadline -1.0: expected a number of seconds > 0 (0 for no deadline)"


def test_output_onto_a_device_is_written_into_it_not_replaced() -> None:
    res = invoke("invariants", DATA / "toy.yaml", "-o", "/dev/null")
    assert res.exit_code == 0
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_output_through_a_symlink_replaces_the_target(tmp_path: Path) -> None:
    target = tmp_path / "real.yaml"
    target.write_text("old\n")
    target.chmod(0o640)
    link = tmp_path / "link.yaml"
    link.symlink_to(target)
    res = invoke("invariants", DATA / "toy.yaml", "-o", link)
    assert res.exit_code == 0, res.stdout
    assert link.is_symlink()
    assert "invariants:" in target.read_text()
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    assert sorted(os.listdir(tmp_path)) == ["link.yaml", "real.yaml"]


def test_toy_invariant_matches_the_hand_derivation(tmp_path: Path) -> None:
    # tests/data/toy.yaml: Gamma ~ [1, c] with c = 3 constant, so z = 3*q1 - q2 up to scale.
    doc = json.loads(invoke("invariants", DATA / "toy.yaml", "--json").stdout)
    assert doc["method"] == "constant"
    (inv,) = doc["invariants"]
    g = inv["grad_at_qd"]
    assert g[0] * -1 == pytest.approx(3 * g[1])
    assert inv["class"] == "linear"


def test_fill_invariants_keeps_comments_and_block_style_entries() -> None:
    text = (
        "name: t  # a name\n"
        "coordinates: [q1, q2]\n"
        "Md: [[1, 0], [0, 1]]\n"
        "invariants:\n"
        "    - expr: q1\n"
        "      gain: k\n"
        "# a comment after the invariants\n"
        "equilibrium: {q1: 0, q2: 0}\n"
    )
    new = fill_invariants(text, [("q1 + 2*q2", "k")])
    assert new == (
        "name: t  # a name\n"
        "coordinates: [q1, q2]\n"
        "Md: [[1, 0], [0, 1]]\n"
        "invariants:\n"
        '    - {expr: "q1 + 2*q2", gain: k}\n'
        "# a comment after the invariants\n"
        "equilibrium: {q1: 0, q2: 0}\n"
    )


def test_fill_invariants_refuses_a_flow_mapping_file() -> None:
    with pytest.raises(IdapbcError, match="not a block mapping"):
        fill_invariants("{name: t, Md: [[1]]}\n", [("q1", "k")])


def test_function_classes() -> None:
    x, y = sp.symbols("x y", real=True)
    assert function_class(3 * x - y / 2, (x, y)) is FunctionClass.LINEAR
    assert function_class(y**2 + x**2, (x, y)) is FunctionClass.POLYNOMIAL
    assert function_class(x / (1 + y**2), (x, y)) is FunctionClass.RATIONAL
    assert function_class(x + sp.log(sp.cos(y)), (x, y)) is FunctionClass.TRANSCENDENTAL


def test_dependencies_name_the_relation() -> None:
    grads = sp.Matrix([[1, 2, 0], [2, 4, 0]])
    (rel,) = _dependencies(grads, ["z1", "z2"])
    assert rel == "-2*grad z1 + 1*grad z2 = 0 at q_d"


def test_a_step_on_a_large_input_is_not_run() -> None:
    # The size is counted before the call: 1 + x + ... + x**40 has 1 (Add) + 1 (One)
    # + 1 (x) + 39 * 3 (Pow, x, exponent) = 120 nodes, so a limit of 119 refuses it.
    x = sp.Symbol("x")
    e = sum((x**k for k in range(41)), sp.S.Zero)
    calls: list[int] = []

    def step() -> int:
        calls.append(1)
        return 1

    assert sum(1 for _ in sp.preorder_traversal(e)) == 120
    res = bounded(step, [e], limit=119)
    assert not res.ok and res.why == "not tried: the input has more than 119 nodes" and calls == []
    res = bounded(step, [e], limit=120)
    assert res.ok and res.value == 1 and calls == [1]


def test_bounded_reports_what_sympy_raised() -> None:
    def fails() -> None:
        raise NotImplementedError("cannot solve")

    res = bounded(fails, [])
    assert not res.ok
    assert res.why == "sympy gave up (NotImplementedError: cannot solve)"


def test_the_files_gain_names_are_kept(tmp_path: Path) -> None:
    text = strip_invariants((DATA / "toy.yaml").read_text()).replace("gains: {k: 5}", "gains: {ka: 5}")
    src = tmp_path / "toy.yaml"
    src.write_text(text)
    out = tmp_path / "new.yaml"
    assert invoke("invariants", src, "-o", out).exit_code == 0
    assert 'gain: ka}' in out.read_text()
    res = invoke("check", out, "--json")
    assert res.exit_code in (0, 1), res.stderr
    assert json.loads(res.stdout)["given_gains"] == {"ka": 5.0}


def test_a_g_perp_of_the_wrong_shape_is_a_located_error(tmp_path: Path) -> None:
    text = (DATA / "toy.yaml").read_text().replace("G: [[1], [0]]\n", "G: [[1], [0]]\nG_perp: [[0, 1, 0]]\n")
    line = text.splitlines().index("G_perp: [[0, 1, 0]]") + 1
    f = tmp_path / "t.yaml"
    f.write_text(text)
    res = invoke("invariants", f)
    assert res.exit_code == 2
    assert res.stderr.strip() == f"{f}:{line}:1: G_perp is 1x3, expected 1x2"


def test_method_2_with_two_pivot_coordinates() -> None:
    # tests/data/two_pivots.yaml: z = q3 + cos(q1)/2 - q2^2/4, grad z = (-sin(q1)/2, -q2/2, 1).
    doc = json.loads(invoke("invariants", DATA / "two_pivots.yaml", "--json").stdout)
    assert doc["status"] == "found" and doc["method"] == "one-coordinate"
    q = sp.symbols("q1 q2 q3", real=True)
    (inv,) = doc["invariants"]
    z = parse_expression(inv["expr"], {str(x): x for x in q})
    hand = [-sp.sin(q[0]) / 2, -q[1] / 2, sp.S.One]
    both = sp.lambdify(q, [[sp.diff(z, x) for x in q], hand], modules="numpy")
    for pt in seeded_points([0.0, 0.0, 0.0], 50):
        assert numeric_rank(np.array(both(*pt), dtype=float)) == 1


def test_the_pendubot_invariant_follows_a_free_c3() -> None:
    # DERIVATIONS.md: grad z(0) = (1, c2 (c1 - c3)/(c3 (c1 - c2))); with c1 = 4, c2 = 1 the
    # second entry is (4 - c3)/(3 c3).  The first entry, 1, shows grad z(q_d) != 0 whatever c3 is.
    res = invoke("invariants", ROOT / "systems" / "pendubot.yaml", "--set", "c3=null", "--json")
    assert res.exit_code == 0, res.stdout
    doc = json.loads(res.stdout)
    (inv,) = doc["invariants"]
    c3 = sp.Symbol("c3", real=True)
    assert "c3" in inv["expr"]
    first, second = inv["grad_at_qd"]
    assert first == 1.0
    assert sp.simplify(parse_expression(second, {"c3": c3}) - (4 - c3) / (3 * c3)) == 0
    assert [c["status"] for c in inv["checks"]] == ["pass", "pass"]


def test_an_invariant_written_with_a_free_parameter_follows_its_value(tmp_path: Path) -> None:
    src = ROOT / "systems" / "pendubot.yaml"
    out = tmp_path / "p.yaml"
    assert invoke("invariants", src, "--set", "c3=null", "-o", out).exit_code == 0
    for c3 in ("3/2", "9/5"):  # the file's value, and another one with c2 < c3 < sqrt(c1 c2)
        opts = CheckOptions(set={"c3": c3})
        before, after = run_check(src, opts), run_check(out, opts)
        assert after.bounds["k"].exact == before.bounds["k"].exact is not None


def test_method_3_with_two_coordinates_solves_the_characteristic_ode() -> None:
    # tests/data/separable.yaml: z = q2 exp(-q1^2/4), grad z = exp(-q1^2/4) (-q1 q2/2, 1).
    doc = json.loads(invoke("invariants", DATA / "separable.yaml", "--json").stdout)
    assert doc["status"] == "found" and doc["method"] == "characteristics"
    q = sp.symbols("q1 q2", real=True)
    (inv,) = doc["invariants"]
    z = parse_expression(inv["expr"], {str(x): x for x in q})
    hand = [-q[0] * q[1] / 2, sp.S.One]
    both = sp.lambdify(q, [[sp.diff(z, x) for x in q], hand], modules="numpy")
    for pt in seeded_points([0.0, 0.0], 50):
        assert numeric_rank(np.array(both(*pt), dtype=float)) == 1


def test_a_failed_rename_leaves_the_target_as_it_was(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "out.yaml"
    target.write_text("keep me\n")

    def refuse(src: str, dst: str) -> None:
        raise OSError(13, "Permission denied")

    monkeypatch.setattr(os, "replace", refuse)
    res = invoke("invariants", DATA / "toy.yaml", "-o", target)
    assert res.exit_code == 2
    assert res.stderr.strip() == f"-o {target}: cannot replace it: Permission denied"
    assert target.read_text() == "keep me\n"
    assert os.listdir(tmp_path) == ["out.yaml"]


def test_output_into_a_directory_is_a_usage_error(tmp_path: Path) -> None:
    res = invoke("invariants", DATA / "toy.yaml", "-o", tmp_path)
    assert res.exit_code == 2
    assert res.stderr.strip() == f"-o {tmp_path}: cannot write: Is a directory"


def _toy_with_md22(tmp_path: Path, md22: str) -> Path:
    """tests/data/toy.yaml without invariants and with M_d[2,2] = ``md22``.

    M = I and G = e1, so Gamma = [0, 1] M_d = [1, md22(q2)] and method 2 must integrate
    Gamma_1/Gamma_2 = 1/md22 over q2 (the toy's header derives (6) by hand).
    """
    text = strip_invariants((DATA / "toy.yaml").read_text())
    text = text.replace('Md: [["a", 1], [1, "c"]]', f'Md: [["a", 1], [1, "{md22}"]]')
    assert md22 in text
    f = tmp_path / "toy_md22.yaml"
    f.write_text(text)
    return f


def test_a_rootsum_antiderivative_is_no_closed_form(tmp_path: Path) -> None:
    # integral of 1/(q2^5 + q2 + 3) dq2 is a RootSum over the roots of a quintic with no
    # radicals; before, its derivative (in the pde check) ran for more than 200 s.  It is
    # refused before it is differentiated: no closed form, exit 3.
    f = _toy_with_md22(tmp_path, "q2**5 + q2 + 3")
    res = invoke("invariants", f)
    assert res.exit_code == 3, res.output
    assert "no closed form for the integral of -1/(q2**5 + q2 + 3) dq2: it contains RootSum" in res.stdout
    assert res.stdout.rstrip().endswith("result: no closed form found: the characteristic system below is left to solve")
    assert "i.e. dq1/dq2 = 1/(q2**5 + q2 + 3)" in res.stdout


def test_an_integral_sympy_cannot_evaluate_back_is_no_closed_form(tmp_path: Path) -> None:
    # 1/(exp(q2) (cos(q2) + 2)) has no elementary antiderivative; dsolve returned an
    # unevaluated Integral, and solving it for the constant raised "Invalid limits given"
    # (exit 4 before).  An Integral in a first integral is no closed form: exit 3.
    f = _toy_with_md22(tmp_path, "exp(q2)*(2 + cos(q2))")
    res = invoke("invariants", f)
    assert res.exit_code == 3, res.output
    assert "internal error" not in res.output
    assert "no closed form: it contains Integral" in res.stdout
    assert "i.e. dq1/dq2 = exp(-q2)/(cos(q2) + 2)" in res.stdout


def test_an_ode_of_no_closed_form_class_is_not_handed_to_dsolve() -> None:
    # tests/data/no_closed_form.yaml: dq1/dq2 = sin(q1 q2) + 2 is of no class but power
    # series and Lie groups (sympy's classify_ode); dsolve on it ran until the deadline.
    res = invoke("invariants", DATA / "no_closed_form.yaml", "--json")
    assert res.exit_code == 3
    doc = json.loads(res.stdout)
    (char,) = [a for a in doc["attempts"] if a["method"] == "characteristics"]
    assert "no closed-form method applies (1st_power_series, lie_group)" in char["detail"], char
