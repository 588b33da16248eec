"""Tests of the model checks of ``idapbc validate`` (idapbc_cli.analysis.model_checks.run_checks).

Each check id has a passing fixture and a failing one under tests/data/ (the header
of each file gives the hand derivation).  Expected eigenvalues come from numpy on the
hand-written matrices, residuals and gradients from the hand derivations, and the
annihilator from sympy's null space, never from the code under test.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from idapbc_cli.analysis.check import load_system
from idapbc_cli.analysis.model_checks import Check, CheckStatus, run_checks
from idapbc_cli.model.spec import parse_spec
from idapbc_cli.model.system import build_system, with_annihilator

DATA = Path(__file__).parent / "data"
CHECKS = DATA / "checks"

#: The ids issue 2 names, in its order (pde and invariant_gradient once per invariant).
ISSUE_IDS = (
    "dimensions", "symmetry", "M_pd", "Md_pd", "G_rank", "G_perp", "equilibrium", "pde",
    "invariant_gradient",
)  # fmt: skip
#: Ids of the checks this file is about (later issues may add others).
OURS = {*ISSUE_IDS, "Kv_pd"}

q1, q2 = sp.symbols("q1 q2", real=True)


def run(path: Path) -> list[Check]:
    return [c for c in run_checks(load_system(path)) if c.id in OURS]


def run_text(text: str) -> list[Check]:
    return [c for c in run_checks(build_system(parse_spec(text, "f.yaml"))) if c.id in OURS]


def by_id(checks: list[Check], cid: str) -> list[Check]:
    found = [c for c in checks if c.id == cid]
    assert found, f"no {cid} check in {[c.id for c in checks]}"
    return found


def one(checks: list[Check], cid: str) -> Check:
    found = by_id(checks, cid)
    assert len(found) == 1
    return found[0]


def failing(checks: list[Check]) -> set[str]:
    return {c.id for c in checks if c.status is CheckStatus.FAIL}


def numbers_after(detail: str, word: str) -> list[float]:
    """The numbers listed after ``word`` in a detail line."""
    tail = detail.split(word, 1)[1]
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?", tail)]


def eigs(rows: list[list[float]]) -> list[float]:
    return sorted(float(x) for x in np.linalg.eigvalsh(np.array(rows, dtype=float)))


def assert_eigenvalues(detail: str, rows: list[list[float]]) -> None:
    found = numbers_after(detail, "eigenvalues")
    expected = eigs(rows)
    assert len(found) == len(expected)
    for f, e in zip(found, expected, strict=True):
        assert f == pytest.approx(e, rel=1e-3, abs=1e-9), (found, expected)


TOY = (DATA / "toy.yaml").read_text()


def toy_variant(old: str, new: str) -> str:
    assert old in TOY, old
    return TOY.replace(old, new, 1)


# ----------------------------------------------------------------------------- the passing toy


def test_toy_passes_every_check_in_the_documented_order() -> None:
    checks = run(DATA / "toy.yaml")
    assert [c.id for c in checks] == list(ISSUE_IDS)
    assert all(c.status is CheckStatus.PASS and c.ok is True for c in checks), checks
    assert all(c.detail and "\n" not in c.detail for c in checks)


def test_toy_pass_details() -> None:
    checks = run(DATA / "toy.yaml")
    assert "n = 2, m = 1" in one(checks, "dimensions").detail
    assert_eigenvalues(one(checks, "M_pd").detail, [[1, 0], [0, 1]])
    md = one(checks, "Md_pd").detail
    assert md.startswith("M_d is positive definite at q_d: eigenvalues")
    assert_eigenvalues(md, [[2, 1], [1, 3]])  # (5 -+ sqrt 5)/2
    assert "rank 1" in one(checks, "G_rank").detail
    assert "(computed)" in one(checks, "G_perp").detail
    assert "invariant 1 (k: 3*q1 - q2)" in one(checks, "pde").detail
    grad = one(checks, "invariant_gradient").detail
    assert "invariant 1 (k: 3*q1 - q2)" in grad
    assert numbers_after(grad, "grad z(q_d) =") == [3, -1]


def test_computed_annihilator_is_a_left_null_basis() -> None:
    s = with_annihilator(load_system(DATA / "toy.yaml"))
    assert s.G_perp is not None and s.G_perp.shape == (1, 2)
    assert s.G_perp * s.G == sp.zeros(1, 1)
    # sympy's null space of G^T is spanned by [0, 1]: G_perp must be a nonzero multiple.
    (basis,) = s.G.T.nullspace()
    assert sp.Matrix.hstack(s.G_perp.T, basis).rank() == 1
    assert s.G_perp.rank() == 1


def test_check_as_dict_has_id_ok_detail() -> None:
    c = one(run(DATA / "toy.yaml"), "M_pd")
    d = c.as_dict()
    assert d["id"] == "M_pd" and d["ok"] is True and d["detail"] == c.detail


# ----------------------------------------------------------------------------- dimensions


def test_dimensions_fail_names_the_matrix_and_skips_the_rest() -> None:
    checks = run(CHECKS / "dimensions_bad.yaml")
    dim = one(checks, "dimensions")
    assert dim.status is CheckStatus.FAIL and dim.ok is False
    assert dim.detail == "M is 3x3, expected 2x2"
    rest = [c for c in checks if c.id != "dimensions"]
    assert {c.id for c in rest} == {"symmetry", "M_pd", "Md_pd", "G_rank", "G_perp", "equilibrium"}
    assert all(c.status is CheckStatus.SKIP and c.ok is None for c in rest)


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("G: [[1], [0]]", "G: [[1, 0], [0, 1]]", "G is 2x2: the system is fully actuated"),
        ("G: [[1], [0]]", "G: [[1], [0], [0]]", "G has 3 rows, expected 2"),
        ("G: [[1], [0]]", "G: [[1], [0]]\nG_perp: [[0, 1, 0]]", "G_perp is 1x3, expected 1x2"),
        ("G: [[1], [0]]", "G: [[1], [0]]\nKv: [[1, 0], [0, 1]]", "Kv is 2x2, expected 1x1"),
        ("G: [[1], [0]]", "G: [[1], [0]]\nJ2: [[0]]", "J2 is 1x1, expected 2x2"),
        ('Md: [["a", 1], [1, "c"]]', "Md: [[1]]", "Md is 1x1, expected 2x2"),
    ],
)
def test_dimensions_fail_for_each_matrix(old: str, new: str, expected: str) -> None:
    dim = one(run_text(toy_variant(old, new)), "dimensions")
    assert dim.status is CheckStatus.FAIL
    assert expected in dim.detail


# ----------------------------------------------------------------------------- symmetry


def test_symmetry_fail_names_the_entries() -> None:
    checks = run(CHECKS / "symmetry_bad.yaml")
    sym = one(checks, "symmetry")
    assert sym.ok is False
    assert sym.detail == "Md[1,2] = q2 + 1 but Md[2,1] = 1"
    assert failing(checks) == {"symmetry"}


def test_j2_must_be_skew_symmetric() -> None:
    text = (DATA / "toy_full.yaml").read_text()
    good = one(run_text(text), "symmetry")
    assert good.ok is True
    bad = text.replace('J2: [[0, "p1*q2 - p2"], ["p2 - p1*q2", 0]]', 'J2: [[0, "p1"], ["p1", 0]]')
    assert bad != text
    sym = one(run_text(bad), "symmetry")
    assert sym.ok is False and sym.detail == "J2 is not skew-symmetric"


# ----------------------------------------------------------------------------- M_pd, Md_pd, Kv_pd


def test_M_pd_fail_reports_the_eigenvalues() -> None:
    checks = run(CHECKS / "M_pd_bad.yaml")
    c = one(checks, "M_pd")
    assert c.ok is False
    assert c.detail.startswith("M is not positive definite at q_d: eigenvalues ")
    assert_eigenvalues(c.detail, [[-1, 0], [0, 1]])
    assert failing(checks) == {"M_pd"}


def test_Md_pd_fail_reports_the_eigenvalues() -> None:
    checks = run(CHECKS / "Md_pd_bad.yaml")
    c = one(checks, "Md_pd")
    assert c.ok is False
    assert c.detail.startswith("M_d is not positive definite at q_d: eigenvalues ")
    # trace 13/4, det -1/4: (13/4 -+ sqrt(169/16 + 1))/2
    lo = (13 / 4 - math.sqrt(169 / 16 + 1)) / 2
    assert numbers_after(c.detail, "eigenvalues")[0] == pytest.approx(lo, rel=1e-3)
    assert_eigenvalues(c.detail, [[0.25, 1], [1, 3]])
    assert failing(checks) == {"Md_pd"}


def test_Md_pd_of_md_inv_is_about_the_inverse() -> None:
    c = one(run(DATA / "toy_full.yaml"), "Md_pd")
    assert c.ok is True
    assert c.detail.startswith("M_d^-1 is positive definite at q_d: eigenvalues ")
    assert_eigenvalues(c.detail, [[0.6, -0.2], [-0.2, 0.4]])


def test_Md_pd_depends_on_the_matrix_at_q_d() -> None:
    # Md[1,1] = 2*cos(q1) is 2 at q1 = 0 but -2 at q1 = pi.
    text = toy_variant('Md: [["a", 1], [1, "c"]]', 'Md: [["a*cos(q1)", 1], [1, "c"]]')
    assert one(run_text(text), "Md_pd").ok is True
    text = text.replace("equilibrium: {q1: 0, q2: 0}", 'equilibrium: {q1: "pi", q2: 0}')
    c = one(run_text(text), "Md_pd")
    assert c.ok is False
    assert_eigenvalues(c.detail, [[-2, 1], [1, 3]])


def test_Kv_pd_pass_and_fail_and_absent_without_kv() -> None:
    good = one(run(DATA / "toy_full.yaml"), "Kv_pd")
    assert good.ok is True and numbers_after(good.detail, "eigenvalues") == [1.5]
    checks = run(CHECKS / "Kv_pd_bad.yaml")
    bad = one(checks, "Kv_pd")
    assert bad.ok is False
    assert bad.detail == "Kv is not positive definite at q_d: eigenvalues -2"
    assert failing(checks) == {"Kv_pd"}
    assert not [c for c in run(DATA / "toy.yaml") if c.id == "Kv_pd"]


def test_free_parameter_leaves_positive_definiteness_undecided() -> None:
    text = toy_variant("  a: 2\n", "  a: null\n")
    c = one(run_text(text), "Md_pd")
    assert c.status is CheckStatus.UNDECIDED and c.ok is None
    assert "free parameters" in c.detail


def test_positive_definite_with_free_parameters_is_described_without_eigenvalues() -> None:
    # a free: leading minors a^2 + 1 and a^2 + 1, positive for every real a
    text = toy_variant("  a: 2\n", "  a: null\n").replace(
        'Md: [["a", 1], [1, "c"]]', 'Md: [["a**2 + 1", 0], [0, 1]]'
    )
    c = one(run_text(text), "Md_pd")
    assert c.status is CheckStatus.PASS
    assert c.detail == "M_d is positive definite at q_d: leading principal minors are positive"
    # -a^2 - 1 < 0 for every a
    text = text.replace('"a**2 + 1"', '"-a**2 - 1"')
    c = one(run_text(text), "Md_pd")
    assert c.status is CheckStatus.FAIL
    assert c.detail == "M_d is not positive definite at q_d: its [1,1] entry -a**2 - 1 is not positive"


@pytest.mark.parametrize("override", [{"L": "null"}, {"kap": "null"}])
def test_ball_beam_with_a_free_parameter_runs_every_check(override: dict[str, str]) -> None:
    system = load_system(DATA.parent.parent / "systems" / "ball_beam.yaml", override)
    checks = run_checks(system)
    assert not failing(checks)
    md = one(checks, "Md_pd")
    assert md.ok is not False and "eigenvalues" not in md.detail


# ----------------------------------------------------------------------------- G_rank, G_perp


def test_G_rank_fail() -> None:
    checks = run(CHECKS / "G_rank_bad.yaml")
    c = one(checks, "G_rank")
    assert c.ok is False and c.detail == "G has rank 0 at q_d, expected 1"
    # the computed annihilator [0, -q2] vanishes there too
    assert "rank 0 at q_d" in one(checks, "G_perp").detail
    assert failing(checks) == {"G_rank", "G_perp"}


def test_given_wrong_G_perp_fails() -> None:
    checks = run(CHECKS / "G_perp_bad.yaml")
    c = one(checks, "G_perp")
    assert c.ok is False
    assert c.detail == "G_perp G is not zero: entry [1,1] = 1"


def test_given_rank_deficient_G_perp_fails() -> None:
    checks = run(CHECKS / "G_perp_rank_bad.yaml")
    c = one(checks, "G_perp")
    assert c.ok is False
    assert c.detail == "G_perp (given) has rank 0 at q_d, expected 1"
    assert failing(checks) == {"G_perp"}


def test_given_right_G_perp_passes() -> None:
    c = one(run(DATA / "toy_full.yaml"), "G_perp")
    assert c.ok is True and "(given)" in c.detail and "[[0, 2]]" in c.detail


def test_computed_G_perp_passes_for_a_configuration_dependent_G() -> None:
    # G = [cos(q2), sin(q2)]^T: every left annihilator is a multiple of [sin(q2), -cos(q2)].
    text = toy_variant("G: [[1], [0]]", 'G: [["cos(q2)"], ["sin(q2)"]]')
    checks = run_text(text)
    c = one(checks, "G_perp")
    assert c.ok is True and "(computed)" in c.detail
    s = with_annihilator(build_system(parse_spec(text, "f.yaml")))
    assert s.G_perp is not None
    assert sp.simplify((s.G_perp * s.G)[0]) == 0
    # proportional to [sin(q2), -cos(q2)]: the 2x2 determinant with it vanishes
    assert sp.simplify(s.G_perp[0] * -sp.cos(q2) - s.G_perp[1] * sp.sin(q2)) == 0


def test_G_perp_is_decided_numerically_not_by_expansion() -> None:
    # G = [cos q2, sin q2]^T and G_perp = [sin q2 (sin^2 q2 + cos^2 q2), -cos q2]:
    # G_perp G = sin q2 cos q2 (sin^2 q2 + cos^2 q2 - 1) = 0, but not after sympy.expand.
    text = toy_variant(
        "G: [[1], [0]]",
        'G: [["cos(q2)"], ["sin(q2)"]]\nG_perp: [["sin(q2)*(sin(q2)**2 + cos(q2)**2)", "-cos(q2)"]]',
    )
    s = build_system(parse_spec(text, "f.yaml"))
    assert sp.expand((s.G_perp * s.G)[0]) != 0  # type: ignore[operator]
    c = one(run_checks(s), "G_perp")
    assert c.ok is True and "annihilates G numerically" in c.detail, c.detail


def test_G_perp_that_annihilates_G_only_at_q_d_fails_near_it() -> None:
    # G = e1, G_perp = [sin q1, 1]: G_perp G = sin q1, zero at q_d = 0 only
    text = toy_variant("G: [[1], [0]]", 'G: [[1], [0]]\nG_perp: [["sin(q1)", 1]]')
    c = one(run_text(text), "G_perp")
    assert c.ok is False
    m = re.search(r"entry \[1,1\] = sin\(q1\) \(relative residual ([-\d.e+]+) at q = \(([-\d.e+]+), ([-\d.e+]+)\)\)", c.detail)
    assert m, c.detail
    value, x1, _ = (float(v) for v in m.groups())
    assert abs(x1) <= 0.3 + 1e-9
    # |sin x1| / (|[sin x1, 1]| |e1|) at the reported point (given to 3 digits)
    assert value == pytest.approx(abs(math.sin(x1)) / math.hypot(math.sin(x1), 1), rel=0.02)


def test_G_perp_with_free_parameters_is_decided_symbolically() -> None:
    text = toy_variant("  a: 2\n", "  a: 2\n  b: null\n").replace(
        "G: [[1], [0]]",
        'G: [["cos(q2)"], ["sin(q2)"]]\nG_perp: [["b*sin(q2)*(sin(q2)**2 + cos(q2)**2)", "-b*cos(q2)"]]',
    )
    c = one(run_checks(build_system(parse_spec(text, "f.yaml"))), "G_perp")
    assert c.ok is True and "numerically" not in c.detail


# ----------------------------------------------------------------------------- equilibrium


def test_equilibrium_fail_reports_the_unmatched_gravity() -> None:
    checks = run(CHECKS / "equilibrium_bad.yaml")
    c = one(checks, "equilibrium")
    assert c.ok is False
    g = sp.Rational(981, 100)
    expected = -g * sp.sin(sp.pi / 2)  # d/dq2 of g*cos(q2) at pi/2, times G_perp = [0, 1]
    assert c.detail == (
        f"q_d is not an assignable equilibrium: G_perp grad V = ({expected}) at q_d, expected 0"
    )
    assert failing(checks) == {"equilibrium"}


def test_equilibrium_pass_at_another_assignable_point() -> None:
    # sin(pi) = 0 exactly: q2 = pi is assignable too
    text = toy_variant("equilibrium: {q1: 0, q2: 0}", 'equilibrium: {q1: 1, q2: "pi"}')
    assert one(run_text(text), "equilibrium").ok is True


# ----------------------------------------------------------------------------- pde (6)


def test_pde_one_entry_per_invariant_naming_it() -> None:
    checks = run(CHECKS / "pde_bad.yaml")
    pdes = by_id(checks, "pde")
    assert len(pdes) == 2
    assert pdes[0].ok is True and "invariant 1 (k1: 3*q1 - q2)" in pdes[0].detail
    assert pdes[1].ok is False and "invariant 2 (k2: q1)" in pdes[1].detail
    grads = by_id(checks, "invariant_gradient")
    assert [g.ok for g in grads] == [True, True]
    assert numbers_after(grads[0].detail, "grad z(q_d) =") == [3, -1]
    assert numbers_after(grads[1].detail, "grad z(q_d) =") == [1, 0]
    # the order: pde and invariant_gradient per invariant, after the other checks
    ids = [c.id for c in checks]
    assert ids[-4:] == ["pde", "invariant_gradient", "pde", "invariant_gradient"]
    assert failing(checks) == {"pde"}


def test_wrong_invariant_reports_its_residual() -> None:
    bad = by_id(run(CHECKS / "pde_bad.yaml"), "pde")[1]
    assert "does not solve (6)" in bad.detail
    # residual G_perp M_d M^-1 grad z = [1, 3].[1, 0] = 1, relative to |[1, 3]| |[1, 0]|
    (value, *_) = numbers_after(bad.detail, "grad z| =")
    assert value == pytest.approx(1 / math.sqrt(10), rel=5e-3)


def test_wrong_invariant_in_a_curved_design_fails_near_q_d() -> None:
    # With M = diag(1 + q2^2, 1), z = 3*q1 - q2 leaves the residual
    # [1/(1 + q2^2), 3].[3, -1] = 3/(1 + q2^2) - 3, zero at q_d but not near it.
    text = (CHECKS / "pde_curved.yaml").read_text().replace('"3*q1 - atan(q2)"', '"3*q1 - q2"')
    c = one(run_text(text), "pde")
    assert c.ok is False
    m = re.search(r"= ([-\d.e+]+) at q = \(([-\d.e+]+), ([-\d.e+]+)\)", c.detail)
    assert m, c.detail
    value, x1, x2 = (float(v) for v in m.groups())
    assert value > 0
    assert abs(x1) <= 0.3 + 1e-9 and abs(x2) <= 0.3 + 1e-9  # near q_d = (0, 0)
    # recompute the relative residual at the reported point (given to 3 digits):
    # adj(M) = diag(1, 1 + q2^2), left = [1, 3] adj(M) = [1, 3 (1 + q2^2)], grad z = [3, -1]
    left = np.array([1.0, 3 * (1 + x2**2)])
    grad = np.array([3.0, -1.0])
    expected = abs(left @ grad) / (np.linalg.norm(left) * np.linalg.norm(grad))
    assert value == pytest.approx(expected, rel=0.05)


def test_right_invariant_in_a_curved_design_passes() -> None:
    text = (CHECKS / "pde_curved.yaml").read_text()
    # the fixture's claim, checked by sympy: G_perp M_d M^-1 grad z = 0
    M = sp.Matrix([[1 + q2**2, 0], [0, 1]])
    z = 3 * q1 - sp.atan(q2)
    grad = sp.Matrix([sp.diff(z, x) for x in (q1, q2)])
    assert sp.simplify((sp.Matrix([[0, 1]]) * sp.Matrix([[2, 1], [1, 3]]) * M.inv() * grad)[0]) == 0
    checks = run_text(text)
    assert one(checks, "pde").ok is True
    assert failing(checks) == set()


def test_pde_residual_that_needs_trigonometric_simplification_passes() -> None:
    # 3*(sin(q1)^2 + cos(q1)^2) is 3, but not after sympy.expand.
    text = toy_variant(
        'Md: [["a", 1], [1, "c"]]', 'Md: [["a", 1], [1, "c*(sin(q1)**2 + cos(q1)**2)"]]'
    )
    c = one(run_text(text), "pde")
    assert c.ok is True, c.detail


def test_pde_with_md_inv() -> None:
    c = one(run(DATA / "toy_full.yaml"), "pde")
    assert c.ok is True
    text = (DATA / "toy_full.yaml").read_text().replace('"3*q1 - q2"', '"q1 + q2"')
    c = one(run_text(text), "pde")
    # row 2 of M_d = [1, 3]; [1, 3].[1, 1] = 4, relative to |[1, 3]| |[1, 1]| = sqrt(20)
    assert c.ok is False
    assert numbers_after(c.detail, "grad z| =")[0] == pytest.approx(4 / math.sqrt(20), rel=5e-3)


def test_pde_with_a_free_parameter_is_undecided_when_it_matters() -> None:
    # c free: [1, c].[3, -1] = 3 - c is zero only for c = 3
    text = toy_variant('  c: "a + 1"\n', "  c: null\n")
    c = one(run_text(text), "pde")
    assert c.status is CheckStatus.UNDECIDED and c.ok is None


def with_unused_free_parameter(text: str) -> str:
    assert "coordinates: [q1, q2]" in text
    return text.replace("coordinates: [q1, q2]", "coordinates: [q1, q2]\nparameters: {unused: null}")


def test_unused_free_parameter_does_not_hide_a_wrong_invariant() -> None:
    text = with_unused_free_parameter((CHECKS / "pde_bad.yaml").read_text())
    pdes = by_id(run_text(text), "pde")
    # invariant 2: residual [1, 3].[1, 0] = 1 whatever 'unused' is
    assert pdes[1].ok is False
    assert numbers_after(pdes[1].detail, "grad z| =")[0] == pytest.approx(1 / math.sqrt(10), rel=5e-3)
    assert pdes[0].ok is True


def test_unused_free_parameter_does_not_hide_the_kinetic_and_full_pde() -> None:
    # toy_full's J2 = [[0, j], [-j, 0]], j = p1*q2 - p2, with constant M = I and
    # M_d: (4) reduces to G_perp 2 J2 M_d^-1 p = 0, which fails for p != 0; Vdn solves (5).
    text = (DATA / "toy_full.yaml").read_text()
    base = {c.id: c for c in run_checks(build_system(parse_spec(text, "f.yaml")))}
    free = text.replace("parameters:\n", "parameters:\n  unused: null\n", 1)
    assert free != text
    got = {c.id: c for c in run_checks(build_system(parse_spec(free, "f.yaml")))}
    assert base["kinetic_pde"].ok is False and got["kinetic_pde"].ok is False
    assert base["pde_full"].ok is True and got["pde_full"].ok is True


def test_free_parameter_that_matters_leaves_the_kinetic_pde_unchecked() -> None:
    # M[2,2] = 1 + a*q1**2 with a free: (4) depends on a
    text = toy_variant("  a: 2\n", "  a: 2\n  b: null\n")
    text = text.replace("M: [[1, 0], [0, 1]]", 'M: [[1, 0], [0, "1 + b*q1**2"]]')
    (kin,) = [c for c in run_checks(build_system(parse_spec(text, "f.yaml"))) if c.id == "kinetic_pde"]
    assert kin.status is CheckStatus.SKIP and "free parameters" in kin.detail


# ----------------------------------------------------------------------------- invariant_gradient


def test_invariant_gradient_fail() -> None:
    checks = run(CHECKS / "invariant_gradient_bad.yaml")
    c = one(checks, "invariant_gradient")
    assert c.ok is False
    assert "invariant 1 (k: (3*q1 - q2)**2)" in c.detail
    assert "grad z is zero at q_d" in c.detail
    assert one(checks, "pde").ok is True  # it does solve (6)
    assert failing(checks) == {"invariant_gradient"}


# ----------------------------------------------------------------------------- singular points


SINGULAR = [
    pytest.param("M: [[1, 0], [0, 1]]", 'M: [["1/q1", 0], [0, 1]]', id="M-infinite-at-q_d"),
    pytest.param('V: "g*cos(q2)"', 'V: "sqrt(q2 - 1)"', id="V-complex-at-q_d"),
    pytest.param('"3*q1 - q2"', '"log(q1)"', id="invariant-gradient-infinite-at-q_d"),
]


@pytest.mark.parametrize(("old", "new"), SINGULAR)
def test_value_undefined_at_q_d_is_a_failed_check_not_a_crash(old: str, new: str) -> None:
    checks = run_text(toy_variant(old, new))
    assert any(c.status in (CheckStatus.FAIL, CheckStatus.UNDECIDED) for c in checks)


@pytest.mark.parametrize(
    ("old", "new", "cid", "detail"),
    [
        # 1/q1 at q1 = 0
        ("M: [[1, 0], [0, 1]]", 'M: [["1/q1", 0], [0, 1]]', "M_pd", "M[1,1] is not defined at q_d (division by zero)"),
        # cot(0) is infinite
        ("M: [[1, 0], [0, 1]]", 'M: [[1, 0], [0, "1 + cot(q2)"]]', "M_pd", "M[2,2] is not defined at q_d (cot(0) is infinite)"),
        # sqrt(0 - 1)
        ('V: "g*cos(q2)"', 'V: "sqrt(q2 - 1)"', "equilibrium", "V is not real at q_d (square root of a negative number)"),
        # V = q2*log(q2) is 0*log(0)
        ('V: "g*cos(q2)"', 'V: "q2*log(q2)"', "equilibrium", "V is not defined at q_d (log(0))"),
        # log(0)
        ('"3*q1 - q2"', '"log(q1)"', "invariant_gradient", "invariant 1 (k: log(q1)): z is not defined at q_d (log(0))"),
        # d/dq1 asin(q1 + 1) = 1/sqrt(1 - (q1 + 1)^2) = 1/0 at q1 = 0 (asin(1) itself is pi/2)
        (
            '"3*q1 - q2"', '"asin(q1 + 1)"', "invariant_gradient",
            "invariant 1 (k: asin(q1 + 1)): dz/dq1 is not defined at q_d (division by zero)",
        ),
        # Md[2,2] = c + 1/q2
        ('Md: [["a", 1], [1, "c"]]', 'Md: [["a", 1], [1, "c + 1/q2"]]', "Md_pd", "Md[2,2] is not defined at q_d (division by zero)"),
        ("G: [[1], [0]]", 'G: [["1/q1"], [0]]', "G_rank", "G[1,1] is not defined at q_d (division by zero)"),
        ("G: [[1], [0]]", 'G: [[1], [0]]\nG_perp: [[0, "1/q1"]]', "G_perp", "G_perp[1,2] is not defined at q_d (division by zero)"),
        # Kv = sqrt(a - 3) = sqrt(-1)
        ("G: [[1], [0]]", 'G: [[1], [0]]\nKv: [["sqrt(a - 3)"]]', "Kv_pd", "Kv[1,1] is not real at q_d (square root of a negative number)"),
    ],
)
def test_value_undefined_at_q_d_names_the_entry(old: str, new: str, cid: str, detail: str) -> None:
    checks = run_checks(build_system(parse_spec(toy_variant(old, new), "f.yaml")))
    found = [c for c in checks if c.id == cid]
    assert found and found[0].status is CheckStatus.FAIL and found[0].detail == detail, found


FULL = (DATA / "toy_full.yaml").read_text()


@pytest.mark.parametrize(
    ("old", "new", "cid", "detail"),
    [
        ('Vdn: "g*cos(q2)/3"', 'Vdn: "log(q1)"', "pde_full", "Vdn is not defined at q_d (log(0))"),
        (
            'Vdn: "g*cos(q2)/3"', 'Vdn: "sqrt(q1 - 1)"', "pde_full",
            "Vdn is not real at q_d (square root of a negative number)",
        ),
        (
            'J2: [[0, "p1*q2 - p2"], ["p2 - p1*q2", 0]]', 'J2: [[0, "p1/q1"], ["-p1/q1", 0]]',
            "kinetic_pde", "J2[1,2] is not defined at q_d (division by zero)",
        ),
    ],
)
def test_vdn_and_j2_undefined_at_q_d(old: str, new: str, cid: str, detail: str) -> None:
    assert old in FULL
    checks = run_checks(build_system(parse_spec(FULL.replace(old, new), "f.yaml")))
    c = one(checks, cid)
    assert c.status is CheckStatus.FAIL and c.detail == detail


@pytest.mark.parametrize(
    ("old", "new", "cid"),
    [
        ("M: [[1, 0], [0, 1]]", 'M: [["1/q1", 0], [0, "log(q2)"]]', "M_pd"),
        ("M: [[1, 0], [0, 1]]", "M: [[1, 1], [1, 1]]", "M_pd"),  # singular everywhere
        ("M: [[1, 0], [0, 1]]", 'M: [["q1", "q1"], ["q1", "q1"]]', "M_pd"),  # singular, with q
        ("M: [[1, 0], [0, 1]]", 'M: [[1, 0], [0, "sqrt(q2 - 1)"]]', "M_pd"),  # complex near q_d
        ("M: [[1, 0], [0, 1]]", 'M: [[1, 0], [0, "1 + tan(q2 + pi/2)"]]', "M_pd"),
        ('Md_inv: [["3/5", "-1/5"], ["-1/5", "2/5"]]', 'Md_inv: [["3/5", "-1/5"], ["-1/5", "2/5 + 1/q2"]]', "Md_pd"),
        ('Md_inv: [["3/5", "-1/5"], ["-1/5", "2/5"]]', "Md_inv: [[1, 1], [1, 1]]", "Md_pd"),
        ('Md_inv: [["3/5", "-1/5"], ["-1/5", "2/5"]]', 'Md: [[2, 1], [1, "3 + 1/q2"]]', "Md_pd"),
        ('Md_inv: [["3/5", "-1/5"], ["-1/5", "2/5"]]', "Md: [[1, 1], [1, 1]]", "Md_pd"),
        ("G_perp: [[0, 2]]", 'G_perp: [[0, "1/q1"]]', "G_perp"),
        ("G_perp: [[0, 2]]", 'G_perp: [[0, "sqrt(q1 - 1)"]]', "G_perp"),
        ("G: [[1], [0]]", 'G: [["1/q1"], ["log(q2)"]]', "G_rank"),
        ('V: "g*cos(q2)"', 'V: "sqrt(q2 - 1)"', "equilibrium"),
        ('V: "g*cos(q2)"', 'V: "log(q2)"', "equilibrium"),
        ('Vdn: "g*cos(q2)/3"', 'Vdn: "log(q1)"', "pde_full"),
        ('Vdn: "g*cos(q2)/3"', 'Vdn: "sqrt(q1 - 1)"', "pde_full"),
        ('J2: [[0, "p1*q2 - p2"], ["p2 - p1*q2", 0]]', 'J2: [[0, "p1/q1"], ["-p1/q1", 0]]', "kinetic_pde"),
        ('J2: [[0, "p1*q2 - p2"], ["p2 - p1*q2", 0]]', 'J2: [[0, "sqrt(q1 - 1)"], ["-sqrt(q1 - 1)", 0]]', "kinetic_pde"),
        ('"3*q1 - q2"', '"asin(q1 + 1)"', "invariant_gradient"),
        ('"3*q1 - q2"', '"1/q1"', "invariant_gradient"),
        ('Kv: [["kv"]]', 'Kv: [["1/(kv - 3/2)"]]', "Kv_pd"),
    ],
)
def test_run_checks_never_raises_on_singular_models(old: str, new: str, cid: str) -> None:
    """Every check runs (no exception) and the one about the broken input is not a pass."""
    assert old in FULL, old
    text = FULL.replace(old, new, 1)
    free = text.replace("parameters:\n", "parameters:\n  unused: null\n", 1)
    for variant in (text, free):
        checks = run_checks(build_system(parse_spec(variant, "f.yaml")))
        assert all(c.detail and "\n" not in c.detail for c in checks)
        assert {"dimensions", "M_pd", "Md_pd", "G_rank", "G_perp", "equilibrium", "pde",
                "invariant_gradient", "pde_full", "kinetic_pde"} <= {c.id for c in checks}
        found = [c for c in checks if c.id == cid]
        assert found and found[0].status in (CheckStatus.FAIL, CheckStatus.UNDECIDED), found


# ----------------------------------------------------------------------------- per-gain infimum
# (classify.per_gain_infimum, fixed alongside the model checks; float-noise regression)


def test_per_gain_infimum_with_float_noise_in_the_restricted_alpha() -> None:
    from idapbc_cli.analysis.classify import per_gain_infimum

    # Both gains act along v = [1, sqrt 2] (irrational: the float path).  On
    # null(alpha_j) = span([sqrt 2, -1]) the other alpha vanishes (up to float noise)
    # and beta restricted there is (2*(-1) + 3)/3 = 1/3 > 0: any k_i works.
    v = sp.Matrix([1, sp.sqrt(2)])
    alpha = v * v.T
    beta = sp.Matrix([[-1, 0], [0, 3]])
    out = per_gain_infimum([alpha, alpha], beta)
    assert [b.feasible for b in out] == [True, True]
    assert all(b.bound == sp.S.NegativeInfinity for b in out)
    # with beta negative there, (2*(-1) - 3)/3 < 0: no gain helps
    out = per_gain_infimum([alpha, alpha], sp.Matrix([[-1, 0], [0, -3]]))
    assert [b.feasible for b in out] == [False, False]
    # a genuinely acting second gain e1 e1^T: on null(e1 e1^T) = e2, k*2 + 3 > 0 iff k > -3/2;
    # on null(v v^T) = [sqrt 2, -1]/sqrt 3, k*2/3 + 1/3 > 0 iff k > -1/2
    out = per_gain_infimum([alpha, sp.Matrix([[1, 0], [0, 0]])], beta)
    assert [float(b.bound) for b in out] == pytest.approx([-1.5, -0.5])
