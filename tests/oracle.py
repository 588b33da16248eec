"""An independent plain-sympy reference for the figures idapbc computes at q_d.

Written from the method (docs/method.md), separately from idapbc_cli, and it must never import
it: the point is a second implementation to compare against.  It reads a system file
with ``yaml.safe_load`` and builds the expressions with ``sympy.sympify`` (the files
here are ours, so this is allowed in the tests and nowhere else), then computes, exactly
wherever the input is rational:

* alpha_i = grad z_i grad z_i^T at q_d, summed over the invariants that share a gain;
* Jg = d(G_perp grad V)/dq at q_d, with G_perp(q) differentiated;
* D = G_perp^T (G_perp G_perp^T)^-1 Jg, J = M M_d^-1 D, beta = (J + J^T)/2, S = (J - J^T)/2;
* feasibility (Finsler: beta > 0 on the common null space of the alpha_i);
* for one gain and n = 2: rho, the cases (14) and the bound (15), per case, with the
  terms whose alpha entry is zero dropped;
* one-gain bounds for any n by a second method: the largest real root of
  det(k alpha + beta) (the admissible set of k is an interval (k*, inf) and its end is
  a root of the determinant), restricted to the null space of the other alphas when
  there are several gains (the per-gain infimum);
* and the same bound by the null-space / Schur-complement formula, to cross-check;
* A_cl = [[0, M^-1], [-(M_d M^-1 H + D), -G Kv G^T M_d^-1]] at the probe gains, its exact
  characteristic polynomial, the roots at 50 digits and an exact Routh-Hurwitz test;
* the verdict of docs/method.md: pass when hurwitz, or marginal with eta exact; fail when no
  gain exists, the given gains violate (8) or the linearization is unstable;
  inconclusive when marginal with eta not exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp
import yaml

ZERO_RE = sp.Rational(1, 10**30)


def _value(raw: Any, ns: dict[str, sp.Symbol]) -> sp.Expr:
    """A YAML scalar as an exact sympy value (decimals become rationals)."""
    if isinstance(raw, bool):
        raise ValueError(f"boolean {raw!r} where a number belongs")
    if isinstance(raw, int):
        return sp.Integer(raw)
    if isinstance(raw, float):
        f = Fraction(str(raw))
        return sp.Rational(f.numerator, f.denominator)
    return sp.sympify(str(raw), locals=dict(ns), rational=True)


def _matrix(raw: list[list[Any]], ns: dict[str, sp.Symbol]) -> sp.Matrix:
    return sp.Matrix([[_value(e, ns) for e in row] for row in raw])


def _num(e: sp.Expr) -> sp.Expr:
    """Exact normal form of a number at q_d: rationals stay rationals."""
    e = sp.nsimplify(sp.simplify(e)) if not e.is_Rational else e
    return e


def _is_pd(A: sp.Matrix) -> bool:
    """Exact positive definiteness of a symmetric matrix by Sylvester's criterion."""
    if A.shape[0] == 0:
        return True
    return all(A[:i, :i].det() > 0 for i in range(1, A.shape[0] + 1))


def _null_basis(*mats: sp.Matrix, n: int) -> sp.Matrix:
    """A basis (columns) of the intersection of the null spaces, n x d (d may be 0)."""
    stacked = sp.Matrix.vstack(*mats) if mats else sp.zeros(0, n)
    vecs = stacked.nullspace() if stacked.shape[0] else [sp.eye(n)[:, i] for i in range(n)]
    return sp.Matrix.hstack(*vecs) if vecs else sp.zeros(n, 0)


def _largest_real_root(poly: sp.Poly) -> sp.Expr | None:
    """Largest real root: exact over the rationals, else at 50 digits (exp(1/4) entries)."""
    if poly.domain.is_QQ or poly.domain.is_ZZ:
        roots = sp.real_roots(poly)
        return max(roots) if roots else None
    reals = [sp.re(r) for r in poly.nroots(n=50, maxsteps=200) if abs(sp.im(r)) < sp.Rational(1, 10**30)]
    return max(reals) if reals else None


def largest_root_bound(A: sp.Matrix, B: sp.Matrix) -> sp.Expr | None:
    """inf {k : k A + B > 0} for A >= 0, or None when no k works; -oo when every k does.

    Feasible iff B is positive definite on null(A); then the end of the admissible
    interval is the largest real root of det(k A + B) (or there is none).
    """
    n = A.shape[0]
    if n == 0:
        return -sp.oo
    N = _null_basis(A, n=n)
    if not _is_pd(N.T * B * N):
        return None
    k = sp.Symbol("k")
    poly = sp.Poly(sp.expand((k * A + B).det()), k)
    if poly.degree() <= 0:
        return -sp.oo
    root = _largest_real_root(poly)
    return -sp.oo if root is None else root


def schur_bound(A: sp.Matrix, B: sp.Matrix) -> sp.Expr | None:
    """The same bound by the formula of docs/method.md: lambda_max of -S0 relative to R^T A R.

    With R a basis of range(A) and N of null(A) (not necessarily orthonormal: the
    generalized eigenproblem -S0 v = k (R^T A R) v is basis-independent).
    """
    n = A.shape[0]
    N = _null_basis(A, n=n)
    Bnn = N.T * B * N
    if not _is_pd(Bnn):
        return None
    cols = A.columnspace()
    if not cols:
        return -sp.oo
    R = sp.Matrix.hstack(*cols)
    S0 = R.T * B * R
    if N.shape[1]:
        S0 = S0 - R.T * B * N * Bnn.inv() * N.T * B * R
    L = R.T * A * R
    k = sp.Symbol("k")
    root = _largest_real_root(sp.Poly(sp.expand((-S0 - k * L).det()), k))
    assert root is not None  # a symmetric generalized eigenproblem has real roots
    return root


@dataclass
class Cases2x2:
    rho: sp.Expr
    cases: list[str]
    bound15: dict[str, sp.Expr | None]  # per case; None: no gain by (15)


def cases_2x2(alpha: sp.Matrix, beta: sp.Matrix) -> Cases2x2:
    """(14) and (15) for one gain and n = 2, exactly as docs/method.md states them."""
    a1, a2, a3 = alpha[0, 0], alpha[0, 1], alpha[1, 1]
    b1, b2, b3 = beta[0, 0], beta[0, 1], beta[1, 1]
    det_b = b1 * b3 - b2**2
    rho = a1 * b3 + a3 * b1 - 2 * a2 * b2
    cases = []
    if b1 <= 0 and b3 <= 0 and det_b <= 0:
        cases.append("A1")
    if b1 >= 0 and b3 >= 0 and det_b <= 0:
        cases.append("A2")
    if b1 * b3 <= 0:
        cases.append("A3")
    if not cases:
        cases = ["PD"] if b1 > 0 else ["infeasible"]
    bounds: dict[str, sp.Expr | None] = {}
    for c in cases:
        if c in ("PD", "infeasible"):
            continue
        if rho <= 0:
            bounds[c] = None
            continue
        terms = [(b2**2 - b1 * b3) / rho]
        ok = True
        if c in ("A1", "A3"):
            for a, b in ((a1, b1), (a3, b3)):
                if a != 0:
                    terms.append(-b / a)
                elif b <= 0:
                    ok = False
        bounds[c] = max(terms) if ok else None
    return Cases2x2(rho, cases, bounds)


def hurwitz_exact(coeffs: list[sp.Expr]) -> bool:
    """Exact Hurwitz test of a monic polynomial (all leading Hurwitz minors positive)."""
    a = coeffs
    N = len(a) - 1
    H = sp.zeros(N, N)
    for i in range(N):
        for j in range(N):
            idx = 2 * j - i + 1
            if 0 <= idx <= N:
                H[i, j] = a[idx]
    return all(H[:r, :r].det() > 0 for r in range(1, N + 1))


@dataclass
class Classical:
    """The classical route with a particular solution Vdn of (5): Hess(Vdn) replaces beta."""

    gradient_zero: bool
    hessian: sp.Matrix
    feasible: bool
    bounds: dict[str, sp.Expr | None]


@dataclass
class Linear:
    gains: dict[str, sp.Expr]
    A: sp.Matrix
    roots: list[complex]
    max_re: float
    verdict: str  # hurwitz, marginal, unstable
    hurwitz_exact: bool


@dataclass
class Oracle:
    name: str
    n: int
    m: int
    q: tuple[sp.Symbol, ...]
    gains: tuple[str, ...]
    M: sp.Matrix
    Md: sp.Matrix
    Md_inv: sp.Matrix
    G: sp.Matrix
    G_perp: sp.Matrix
    Kv: sp.Matrix
    Jg: sp.Matrix
    D: sp.Matrix
    J: sp.Matrix
    beta: sp.Matrix
    skew: sp.Matrix
    alpha: dict[str, sp.Matrix]
    grad_z: list[sp.Matrix]
    finsler: bool
    finsler_eigs: list[float]
    bounds: dict[str, sp.Expr | None]  # max(k*, 0) per gain; None: infeasible
    schur: dict[str, sp.Expr | None]
    two_by_two: Cases2x2 | None
    file_gains: dict[str, sp.Expr] | None
    G_perp_given: bool
    classical: Classical | None = None

    @property
    def eta_exact(self) -> bool:
        return all(e == 0 for e in self.skew)

    @property
    def skew_norm(self) -> float:
        return float(sp.sqrt(sum(e**2 for e in self.skew)))

    def condition(self, gains: dict[str, sp.Expr]) -> sp.Matrix:
        C = self.beta
        for g in self.gains:
            C = C + gains[g] * self.alpha[g]
        return C

    def probe(self) -> dict[str, sp.Expr]:
        """The file's gains, else twice each lower bound (1 where it is 0)."""
        if self.file_gains is not None:
            return dict(self.file_gains)
        out = {}
        for g in self.gains:
            b = self.bounds[g]
            if b is None:
                raise ValueError("no admissible gain: no probe")
            out[g] = 2 * b if b > 0 else sp.Integer(1)
        return out

    def A_cl(self, gains: dict[str, sp.Expr], C: sp.Matrix | None = None) -> sp.Matrix:
        """A_cl of docs/method.md; with a correction C the stiffness gains G C."""
        H = sp.zeros(self.n, self.n)
        for g in self.gains:
            H = H + gains[g] * self.alpha[g]
        Minv = self.M.inv()
        stiff = self.Md * Minv * H + self.D + (self.G * C if C is not None else sp.zeros(self.n))
        top = sp.Matrix.hstack(sp.zeros(self.n), Minv)
        bottom = sp.Matrix.hstack(-stiff, -self.G * self.Kv * self.G.T * self.Md_inv)
        return sp.Matrix.vstack(top, bottom)

    def linearize(self, gains: dict[str, sp.Expr] | None = None, C: sp.Matrix | None = None) -> Linear:
        gains = self.probe() if gains is None else gains
        A = self.A_cl(gains, C)
        s = sp.Symbol("s")
        poly = sp.Poly(A.charpoly(s).as_expr(), s)
        coeffs = poly.all_coeffs()
        # Roots factor by factor (exact factorization over QQ first): tiny gains make the
        # full polynomial too ill-conditioned for one nroots call.
        exact_roots = []
        if poly.domain.is_QQ or poly.domain.is_ZZ:
            for fac, mult in poly.factor_list()[1]:
                exact_roots += list(fac.nroots(n=50, maxsteps=500)) * mult
        else:
            exact_roots = list(poly.nroots(n=50, maxsteps=500))
        roots = [complex(r) for r in exact_roots]
        mre = max(sp.re(r) for r in exact_roots)
        scale = max(1, max(abs(float(e)) for e in A))
        if abs(mre) <= ZERO_RE * scale:
            verdict, mre_f = "marginal", 0.0
        else:
            verdict, mre_f = ("unstable" if mre > 0 else "hurwitz"), float(mre)
        return Linear(gains, A, roots, mre_f, verdict, hurwitz_exact(coeffs))

    def verdict(self) -> str:
        if not self.finsler:
            return "fail"
        if self.file_gains is not None and not _is_pd(self.condition(self.file_gains)):
            return "fail"
        v = self.linearize().verdict
        if v == "hurwitz":
            return "pass"
        if v == "unstable":
            return "fail"
        return "pass" if self.eta_exact else "inconclusive"


def _gain_bounds(
    alpha: dict[str, sp.Matrix], gains: list[str] | tuple[str, ...], beta: sp.Matrix, n: int, fin: bool
) -> tuple[dict[str, sp.Expr | None], dict[str, sp.Expr | None]]:
    """Per-gain infima max(k*, 0), by the largest root and by the Schur formula (None: no gain)."""
    bounds: dict[str, sp.Expr | None] = {}
    schur: dict[str, sp.Expr | None] = {}
    for g in gains:
        others = [alpha[h] for h in gains if h != g]
        Nn = _null_basis(*others, n=n)
        A_r, B_r = Nn.T * alpha[g] * Nn, Nn.T * beta * Nn
        b = largest_root_bound(A_r, B_r) if fin else None
        bounds[g] = None if b is None else sp.Max(b, 0)
        s_b = schur_bound(A_r, B_r) if fin else None
        schur[g] = None if s_b is None else sp.Max(s_b, 0)
    return bounds, schur


def _load(
    path: str | Path, overrides: dict[str, Any] | None
) -> tuple[dict[str, Any], dict[str, sp.Symbol], tuple[sp.Symbol, ...], dict[sp.Symbol, sp.Expr]]:
    """The YAML document, its name space, the coordinates and the parameter values."""
    doc = yaml.safe_load(Path(path).read_text())
    coords = [str(c) for c in doc["coordinates"]]
    params_raw = dict(doc.get("parameters") or {})
    params_raw.update(overrides or {})
    ns = {c: sp.Symbol(c) for c in coords}
    ns.update({p: sp.Symbol(p) for p in params_raw})
    q = tuple(ns[c] for c in coords)

    # Parameters in dependency order.
    texts = {ns[p]: _value(v, ns) for p, v in params_raw.items()}
    values: dict[sp.Symbol, sp.Expr] = {}
    while len(values) < len(texts):
        progress = False
        for sym, e in texts.items():
            if sym in values:
                continue
            if all(d in values for d in e.free_symbols if d in texts):
                values[sym] = sp.nsimplify(e.xreplace(values)) if e.free_symbols else e
                progress = True
        if not progress:
            raise ValueError("cyclic parameters")
    return doc, ns, q, values


@dataclass
class Plant:
    """The file's mechanical model as functions of q, parameters substituted (no design terms)."""

    q: tuple[sp.Symbol, ...]
    M: sp.Matrix
    V: sp.Expr
    G: sp.Matrix
    qd: dict[sp.Symbol, sp.Expr]


def plant(path: str | Path, overrides: dict[str, Any] | None = None) -> Plant:
    """M(q), V(q), G(q) and q_d of a system file, read with ``yaml.safe_load`` only."""
    doc, ns, q, values = _load(path, overrides)
    M = _matrix(doc["M"], ns).xreplace(values)
    V = _value(doc["V"], ns).xreplace(values)
    G = _matrix(doc["G"], ns).xreplace(values)
    qd = {x: _num(_value(doc["equilibrium"][str(x)], ns).xreplace(values)) for x in q}
    return Plant(q, M, V, G, qd)


def build(path: str | Path, overrides: dict[str, Any] | None = None) -> Oracle:
    """Everything above for one system file (numeric parameters only)."""
    doc, ns, q, values = _load(path, overrides)

    def sub(e: Any) -> Any:
        return e.xreplace(values)

    M = sub(_matrix(doc["M"], ns))
    V = sub(_value(doc["V"], ns))
    G = sub(_matrix(doc["G"], ns))
    n, m = len(q), G.shape[1]
    if "G_perp" in doc:
        Gp = sub(_matrix(doc["G_perp"], ns))
    else:
        Gp = sp.Matrix.hstack(*sp.simplify(G.T).nullspace()).T
    qd = {x: _num(sub(_value(doc["equilibrium"][str(x)], ns))) for x in q}

    def at(e: sp.Matrix) -> sp.Matrix:
        return e.xreplace(qd).applyfunc(_num)

    if "Md" in doc:
        Md = at(sub(_matrix(doc["Md"], ns)))
        Md_inv = Md.inv()
    else:
        Md_inv = at(sub(_matrix(doc["Md_inv"], ns)))
        Md = Md_inv.inv()
    Kv = sub(_matrix(doc["Kv"], ns)) if "Kv" in doc else sp.eye(m)

    gradV = sp.Matrix([sp.diff(V, x) for x in q])
    unmatched = Gp * gradV
    if any(_num(e) != 0 for e in unmatched.xreplace(qd)):
        raise ValueError("q_d is not an assignable equilibrium")
    Jg = at(unmatched.jacobian(list(q)))
    Gp0, M0, G0 = at(Gp), at(M), at(G)
    D = Gp0.T * (Gp0 * Gp0.T).inv() * Jg
    J = M0 * Md_inv * D
    beta = (J + J.T) / 2
    skew = (J - J.T) / 2

    alpha: dict[str, sp.Matrix] = {}
    grads = []
    gains: list[str] = []
    invs = doc["invariants"]
    for i, inv in enumerate(invs):
        z = sub(_value(inv["expr"], ns))
        gz = at(sp.Matrix([sp.diff(z, x) for x in q]))
        grads.append(gz)
        g = str(inv.get("gain") or ("k" if len(invs) == 1 else f"k{i + 1}"))
        if g not in alpha:
            gains.append(g)
            alpha[g] = sp.zeros(n, n)
        alpha[g] = alpha[g] + gz * gz.T

    # Finsler on the common null space (eigenvalues with an orthonormal basis, as reported).
    N = _null_basis(*alpha.values(), n=n)
    fin = _is_pd(N.T * beta * N)
    if N.shape[1]:
        Q = sp.Matrix.hstack(*sp.GramSchmidt([N[:, i] for i in range(N.shape[1])], orthonormal=True))
        fin_eigs = sorted(float(v) for v in np.linalg.eigvalsh(np.array((Q.T * beta * Q).evalf(30).tolist(), float)))
    else:
        fin_eigs = []

    bounds, schur = _gain_bounds(alpha, gains, beta, n, fin)

    tbt = cases_2x2(alpha[gains[0]], beta) if n == 2 and len(gains) == 1 else None
    classical = None
    if "Vdn" in doc:
        Vdn = sub(_value(doc["Vdn"], ns))
        hess = at(sp.hessian(Vdn, q))
        gzero = all(e == 0 for e in at(sp.Matrix([sp.diff(Vdn, x) for x in q])))
        c_fin = _is_pd(N.T * hess * N)
        c_bounds: dict[str, sp.Expr | None] = {}
        for g in gains:
            Nn = _null_basis(*[alpha[h] for h in gains if h != g], n=n)
            b = largest_root_bound(Nn.T * alpha[g] * Nn, Nn.T * hess * Nn) if c_fin else None
            c_bounds[g] = None if b is None else sp.Max(b, 0)
        classical = Classical(gzero, hess, c_fin, c_bounds)
    fg = doc.get("gains")
    file_gains = {str(k): _value(v, ns) for k, v in fg.items()} if fg else None
    return Oracle(
        name=str(doc["name"]), n=n, m=m, q=q, gains=tuple(gains), M=M0, Md=Md, Md_inv=Md_inv,
        G=G0, G_perp=Gp0, Kv=Kv, Jg=Jg, D=D, J=J, beta=beta, skew=skew, alpha=alpha,
        grad_z=grads, finsler=fin, finsler_eigs=fin_eigs, bounds=bounds, schur=schur,
        two_by_two=tbt, file_gains=file_gains, G_perp_given="G_perp" in doc, classical=classical,
    )


@dataclass
class Correction:
    """The exactness correction of docs/method.md, computed here from the Oracle's matrices.

    ``X = Jg M^-1 M_d G_perp^T`` decides existence; ``C`` is the minimum Frobenius-norm
    solution of the linear equations skew(J_C) = 0 with J_C = M M_d^-1 (D + G C), by the
    exact pseudo-inverse of the equations' matrix (least squares on the skew part).
    """

    X: sp.Matrix
    exists: bool
    C: sp.Matrix | None
    J_C: sp.Matrix | None  # symmetric when C exists: beta_C
    finsler: bool | None
    bounds: dict[str, sp.Expr | None]
    schur: dict[str, sp.Expr | None]
    two_by_two: Cases2x2 | None

    def probe(self, o: Oracle) -> dict[str, sp.Expr]:
        """The file's gains, else twice each corrected lower bound (1 where it is 0)."""
        if o.file_gains is not None:
            return dict(o.file_gains)
        out = {}
        for g in o.gains:
            b = self.bounds[g]
            if b is None:
                raise ValueError("no admissible gain: no probe")
            out[g] = 2 * b if b > 0 else sp.Integer(1)
        return out


def correction(o: Oracle) -> Correction:
    """Minimum-norm C, beta_C = J_C, Finsler's test, bounds and (14)/(15) with beta_C."""
    n, m = o.n, o.m
    X = o.Jg * o.M.inv() * o.Md * o.G_perp.T
    c = sp.Matrix(m, n, lambda i, j: sp.Symbol(f"c_{i}_{j}"))
    J_C = o.M * o.Md_inv * (o.D + o.G * c)
    eqs = [J_C[i, j] - J_C[j, i] for i in range(n) for j in range(i + 1, n)]
    A, b = sp.linear_eq_to_matrix(eqs, list(c))
    x = A.pinv() * b
    exists = (A * x - b).applyfunc(sp.simplify) == sp.zeros(*b.shape)
    assert exists == (X == X.T), "existence of C must be the symmetry of X (docs/method.md)"
    if not exists:
        return Correction(X, False, None, None, None, {}, {}, None)
    C = sp.Matrix(m, n, list(x)).applyfunc(_num)
    beta_C = (o.M * o.Md_inv * (o.D + o.G * C)).applyfunc(_num)
    assert beta_C == beta_C.T
    N = _null_basis(*o.alpha.values(), n=n)
    fin = _is_pd(N.T * beta_C * N)
    bounds, schur = _gain_bounds(o.alpha, o.gains, beta_C, n, fin)
    tbt = cases_2x2(o.alpha[o.gains[0]], beta_C) if n == 2 and len(o.gains) == 1 else None
    return Correction(X, True, C, beta_C, fin, bounds, schur, tbt)


@dataclass
class PlantField:
    """The plant (1), q' = M^-1 p, p' = -grad_q H + G u, as numeric callables."""

    n: int
    m: int
    qd: np.ndarray
    f: Any  # (q, p) -> (q', p' without G u), arrays of length n
    G: Any  # q -> G(q), n x m

    def rhs(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        q, p = x[: self.n], x[self.n :]
        dq, dp = self.f(q, p)
        return np.concatenate([np.asarray(dq, float), np.asarray(dp, float) + np.asarray(self.G(q), float) @ u])


def plant_field(path: str | Path, overrides: dict[str, Any] | None = None) -> PlantField:
    """The Hamiltonian plant of a file's M(q), V(q), G(q), differentiated here with sympy."""
    pl = plant(path, overrides)
    n, m = len(pl.q), pl.G.shape[1]
    p = sp.Matrix(sp.symbols(f"p_0:{n}"))
    Minv = pl.M.inv()
    H = (p.T * Minv * p)[0, 0] / 2 + pl.V
    dq = list(Minv * p)
    dp = [-sp.diff(H, x) for x in pl.q]
    f = sp.lambdify([list(pl.q), list(p)], [dq, dp], "numpy")
    Gf = sp.lambdify([list(pl.q)], pl.G, "numpy")
    qd = np.array([float(pl.qd[x]) for x in pl.q])
    return PlantField(n, m, qd, f, Gf)


def _law_pieces(
    path: str | Path, gains: dict[str, Any], C: Any, Kv: Any, overrides: dict[str, Any] | None
) -> tuple[Any, ...]:
    """q, p, M, M^-1, G, M_d^-1, J2, Kv, C, q_d, grad_q H and grad_q H_d of the law (3), from the file."""
    doc, ns, q, values = _load(path, overrides)
    n = len(q)
    p = sp.Matrix(sp.symbols(f"p1:{n + 1}"))
    ns = dict(ns)
    ns.update({str(s): s for s in p})

    def sub(e: Any) -> Any:
        return e.xreplace(values)

    M = sub(_matrix(doc["M"], ns))
    V = sub(_value(doc["V"], ns))
    G = sub(_matrix(doc["G"], ns))
    Md_inv = sub(_matrix(doc["Md_inv"], ns)) if "Md_inv" in doc else sub(_matrix(doc["Md"], ns)).inv()
    J2 = sub(_matrix(doc["J2"], ns)) if "J2" in doc else sp.zeros(n, n)
    m = G.shape[1]
    Kv = (sub(_matrix(doc["Kv"], ns)) if "Kv" in doc else sp.eye(m)) if Kv is None else Kv
    C = sp.zeros(m, n) if C is None else C
    qd = {x: _num(sub(_value(doc["equilibrium"][str(x)], ns))) for x in q}
    invs = doc["invariants"]
    Vdh = sp.Integer(0)
    for i, inv in enumerate(invs):
        z = sub(_value(inv["expr"], ns))
        g = str(inv.get("gain") or ("k" if len(invs) == 1 else f"k{i + 1}"))
        Vdh += sp.nsimplify(gains[g]) / 2 * (z - z.xreplace(qd)) ** 2
    Minv = M.inv()
    H = (p.T * Minv * p)[0, 0] / 2 + V
    Hd = (p.T * Md_inv * p)[0, 0] / 2 + Vdh
    dH = sp.Matrix([sp.diff(H, x) for x in q])
    dHd = sp.Matrix([sp.diff(Hd, x) for x in q])
    return q, p, M, Minv, G, Md_inv, J2, Kv, C, qd, dH, dHd


def law(
    path: str | Path,
    gains: dict[str, Any],
    C: sp.Matrix | None = None,
    Kv: sp.Matrix | None = None,
    overrides: dict[str, Any] | None = None,
) -> Any:
    """The control law (3) with V_d = V_dh, minus C (q - q_d), written from the file with sympy.

    u = (G^T G)^-1 G^T (grad_q H - M_d M^-1 grad_q H_d + J2 M_d^-1 p) - Kv G^T M_d^-1 p - C (q - q_d),
    H = 1/2 p^T M^-1 p + V, H_d = 1/2 p^T M_d^-1 p + sum_i k_i/2 (z_i - z_i*)^2, with J2's
    momenta named p1..pn. Returns a numpy function (q, p) -> u.
    """
    q, p, M, Minv, G, Md_inv, J2, Kv, C, qd, dH, dHd = _law_pieces(path, gains, C, Kv, overrides)
    n, m = G.shape
    parts = sp.lambdify([list(q), list(p)], [M, Md_inv, G, J2, dH, dHd], "numpy")
    qd_f = np.array([float(qd[x]) for x in q])
    Kv_f = np.array(Kv.evalf(30).tolist(), dtype=float)
    C_f = np.array(C.evalf(30).tolist(), dtype=float)

    def u(qq: np.ndarray, pp: np.ndarray) -> np.ndarray:
        Mq, Mdi, Gq, J2q, dHq, dHdq = (np.array(a, dtype=float) for a in parts(list(qq), list(pp)))
        Gq, dHq, dHdq = Gq.reshape(n, m), dHq.reshape(n), dHdq.reshape(n)
        pp = np.asarray(pp, dtype=float)
        # M_d M^-1 grad H_d, with M_d = (M_d^-1)^-1: two solves, no inverse.
        inner = dHq - np.linalg.solve(Mdi, np.linalg.solve(Mq, dHdq)) + J2q @ Mdi @ pp
        return np.linalg.solve(Gq.T @ Gq, Gq.T @ inner) - Kv_f @ Gq.T @ Mdi @ pp - C_f @ (np.asarray(qq) - qd_f)

    return u


@dataclass
class SymbolicLaw:
    """The law (3) minus C (q - q_d) as a sympy column u(q, p), with the nominal M(q) it uses."""

    q: tuple[sp.Symbol, ...]
    p: tuple[sp.Symbol, ...]
    u: sp.Matrix
    M: sp.Matrix
    qd: dict[sp.Symbol, sp.Expr]


def law_symbolic(
    path: str | Path,
    gains: dict[str, Any],
    C: sp.Matrix | None = None,
    Kv: sp.Matrix | None = None,
) -> SymbolicLaw:
    """The control law of :func:`law` as sympy expressions, built from the file's nominal values.

    u = (G^T G)^-1 G^T (grad_q H - M_d M^-1 grad_q H_d + J2 M_d^-1 p) - Kv G^T M_d^-1 p - C (q - q_d).
    """
    q, p, M, Minv, G, Md_inv, J2, Kv, C, qd, dH, dHd = _law_pieces(path, gains, C, Kv, None)
    dq = sp.Matrix([x - qd[x] for x in q])
    u = (G.T * G).inv() * G.T * (dH - Md_inv.inv() * Minv * dHd + J2 * Md_inv * p) - Kv * G.T * Md_inv * p - C * dq
    return SymbolicLaw(q, tuple(p), u, M, qd)


@dataclass
class PerturbedLoop:
    """The perturbed plant under the nominal law, linearized at its equilibrium (q*, p_true = 0)."""

    q_star: list[sp.Expr]
    A: sp.Matrix  # in x = (q, p_true), 50 digits
    roots: list[complex]
    max_re: float


def perturbed_family(
    path: str | Path,
    gains: dict[str, Any],
    C: sp.Matrix | None = None,
    names: tuple[str, ...] = (),
) -> Any:
    """The file's plant, parameters ``names`` left free, under the nominal law; a function of their values.

    Plant (1) in its own momentum p_t = M_t(q) qdot: q' = M_t^-1 p_t,
    p_t' = -d/dq (1/2 p_t^T M_t^-1 p_t + V_t) + G_t diag(lam) u(q, p), and the law is
    fed the momentum it would compute from the measured q, qdot: p = M_nom(q) M_t(q)^-1 p_t.
    The plant's derived parameters are re-derived from the free ones (they are left as
    symbols in the file's parameter list).  The Jacobian of the whole field is taken once
    in sympy; the returned function ``(values, lam) -> PerturbedLoop`` finds the equilibrium
    (grad V_t(q) = G_t(q) diag(lam) u(q, 0); nsolve from q_d when q_d does not solve it) and
    evaluates the Jacobian there at 50 digits.
    """
    lw = law_symbolic(path, gains, C)
    free = {nm: sp.Symbol(f"PERT_{nm}") for nm in names}
    pl = plant(path, {nm: f"PERT_{nm}" for nm in names})
    q = lw.q
    n = len(q)
    m = pl.G.shape[1]
    pt = sp.Matrix(sp.symbols(f"pt1:{n + 1}"))
    lam_s = sp.symbols(f"LAM1:{m + 1}")
    Mt_inv = pl.M.inv()
    p_law = lw.M * Mt_inv * pt
    u = lw.u.xreplace(dict(zip(lw.p, p_law, strict=True)))
    Ht = (pt.T * Mt_inv * pt)[0, 0] / 2 + pl.V
    f = sp.Matrix.vstack(Mt_inv * pt, -sp.Matrix([sp.diff(Ht, x) for x in q]) + pl.G * sp.diag(*lam_s) * u)
    x = list(q) + list(pt)
    rest = {s: 0 for s in pt}
    static = f[n:, 0].xreplace(rest)
    J = f.jacobian(x).xreplace(rest)
    start = [lw.qd[x_] for x_ in q]

    def at(values: dict[str, Any] | None = None, actuator: list[Any] | None = None) -> PerturbedLoop:
        import mpmath

        vals = {free[k]: sp.nsimplify(v) for k, v in (values or {}).items()}
        for nm in names:
            vals.setdefault(free[nm], sp.nsimplify(_load(path, None)[3][sp.Symbol(nm)]))
        lam = list(actuator) if actuator is not None else [1] * m
        vals.update({s: sp.nsimplify(a) for s, a in zip(lam_s, lam, strict=True)})
        st = static.xreplace(vals)
        at_qd = st.xreplace(dict(zip(q, start, strict=True)))
        if all(abs(sp.N(e, 50)) < sp.Rational(1, 10**40) for e in at_qd):
            q_star = start
        else:
            q_star = list(sp.nsolve(list(st), list(q), [float(v) for v in start], prec=50))
        A = J.xreplace(vals).xreplace(dict(zip(q, q_star, strict=True))).evalf(50)
        with mpmath.workdps(50):
            rows = [[mpmath.mpf(str(e)) for e in A.row(i)] for i in range(A.shape[0])]
            ev = mpmath.eig(mpmath.matrix(rows), left=False, right=False)
            roots = [complex(r) for r in ev]
            mre = float(max(mpmath.re(r) for r in ev))
        return PerturbedLoop(q_star, A, roots, mre)

    return at


def perturbed_loop(
    path: str | Path,
    gains: dict[str, Any],
    C: sp.Matrix | None = None,
    plant_overrides: dict[str, Any] | None = None,
    actuator: list[Any] | None = None,
) -> PerturbedLoop:
    """One point of :func:`perturbed_family`: the plant with ``plant_overrides``, the actuator ``actuator``."""
    ov = plant_overrides or {}
    return perturbed_family(path, gains, C, tuple(ov))(ov, actuator)


def _floats(X: sp.Matrix) -> np.ndarray:
    return np.array(X.evalf(30).tolist(), dtype=float)


def decay_rates(
    o: Oracle, gains: dict[str, np.ndarray], kv: np.ndarray, C: sp.Matrix | None = None,
    *, with_spectra: bool = False,
) -> Any:
    """-max Re of A_cl (Kv = kv I) and whether (8) holds, at N designs, in plain numpy.

    A_cl = [[0, M^-1], [-(M_d M^-1 H + D + G C), -G Kv G^T M_d^-1]] with H = sum_i k_i alpha_i,
    and (8) with beta_C = sym(M M_d^-1 (D + G C)) (beta when C is None): k alpha + beta_C > 0.
    ``gains`` and ``kv`` are arrays of one shape (N,); written here from the Oracle's exact
    matrices, independently of idapbc_cli.  ``with_spectra``: also the eigenvalues (N, 2n).
    """
    n = o.n
    Minv, Md, Mdinv, G, D = (_floats(X) for X in (o.M.inv(), o.Md, o.Md_inv, o.G, o.D))
    Cf = np.zeros((o.m, n)) if C is None else _floats(C)
    kv = np.asarray(kv, dtype=float).ravel()
    N = kv.size
    H = np.zeros((N, n, n))
    for g in o.gains:
        H += np.asarray(gains[g], dtype=float).ravel()[:, None, None] * _floats(o.alpha[g])[None]
    JC = _floats(o.M) @ Mdinv @ (D + G @ Cf)
    beta = (JC + JC.T) / 2
    ev8 = np.linalg.eigvalsh(H + beta[None])
    admissible = ev8[:, 0] > 1e-9 * np.max(np.abs(ev8), axis=1)
    A = np.zeros((N, 2 * n, 2 * n))
    A[:, :n, n:] = Minv
    A[:, n:, :n] = -(Md @ Minv @ H + (D + G @ Cf)[None])
    A[:, n:, n:] = -kv[:, None, None] * (G @ G.T @ Mdinv)[None]
    ev = np.linalg.eigvals(A)
    sigma = -np.max(ev.real, axis=1)
    return (sigma, admissible, ev) if with_spectra else (sigma, admissible)


def decay_grid(
    o: Oracle, C: sp.Matrix | None, k_ranges: dict[str, tuple[float, float]], kv_range: tuple[float, float], num: int
) -> tuple[float, dict[str, float], float]:
    """The largest decay rate over a log grid of num points per gain and for Kv = kv I.

    Returns ``(sigma, gains, kv)`` at the best admissible grid point (condition (8) with beta_C).
    """
    axes = [np.geomspace(*k_ranges[g], num) for g in o.gains] + [np.geomspace(*kv_range, num)]
    mesh = [a.ravel() for a in np.meshgrid(*axes, indexing="ij")]
    best = (-np.inf, {}, 0.0)
    step = 200_000
    for s in range(0, mesh[0].size, step):
        part = [a[s : s + step] for a in mesh]
        sig, ok = decay_rates(o, dict(zip(o.gains, part[:-1], strict=True)), part[-1], C)
        sig = np.where(ok, sig, -np.inf)
        j = int(np.argmax(sig))
        if sig[j] > best[0]:
            best = (float(sig[j]), {g: float(part[i][j]) for i, g in enumerate(o.gains)}, float(part[-1][j]))
    return best
