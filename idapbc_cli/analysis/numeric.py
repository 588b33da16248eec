"""The numeric core: condition (8) and the linearized closed loop on stacks of matrices.

This module owns every float decision that ``idapbc check`` (N = 1, for inexact
input) and ``idapbc sweep`` (N = one chunk of points) make, on arrays of shape
``(N, n, n)``: positive definiteness, Finsler's test, the exact one-gain bound,
the per-gain infima, the 2x2 cases with rho and (15), the closed-loop matrix and
the screen of its eigenvalues, with the 50-digit fallback of
:func:`idapbc_cli.analysis.closed_loop.assess` where the float sign is not clear
(docs/method.md, "Feasibility before choosing gains", "Exact bound for one gain,
any n", "Formula (15) and the cases, exactly" and "Linearized closed loop").

Signs are decided within :data:`idapbc_cli.base.exact.REL_TOL` of the scale of the
data, as :mod:`idapbc_cli.base.exact` does for inexact numbers.  Exact (rational)
decisions stay in :mod:`idapbc_cli.analysis.classify`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ..base.exact import REL_TOL
from .acl import closed_loop_matrix

__all__ = [
    "AMBIGUOUS_RTOL",
    "LIN_VERDICTS",
    "closed_loop_matrix",
    "eigvalsh",
    "exact_bound",
    "finite_rows",
    "finsler",
    "matrix_rank",
    "max_abs",
    "per_gain_infimum",
    "positive_definite",
    "probe",
    "screen",
    "decide",
    "sign",
    "two_by_two",
]

FloatArray = np.ndarray

#: Largest real part of A_cl within this relative band of zero is re-decided at 50 digits.
AMBIGUOUS_RTOL = math.sqrt(float(np.finfo(float).eps))
#: Verdict codes of :func:`screen` (index into this tuple).
LIN_VERDICTS = ("hurwitz", "marginal", "unstable")


def sym(X: FloatArray) -> FloatArray:
    return (X + np.swapaxes(X, -1, -2)) / 2


def eigvalsh(X: FloatArray) -> FloatArray:
    """Ascending eigenvalues of the symmetric parts of a stack ``(N, n, n)``."""
    n = X.shape[-1]
    if n == 1:
        return X[:, :, 0].copy()
    if n == 2:
        a, d = X[:, 0, 0], X[:, 1, 1]
        b = (X[:, 0, 1] + X[:, 1, 0]) / 2
        mean = (a + d) / 2
        r = np.hypot((a - d) / 2, b)
        out = np.empty((X.shape[0], 2))
        np.subtract(mean, r, out=out[:, 0])
        np.add(mean, r, out=out[:, 1])
        return out
    Y = sym(X)
    bad = ~finite_rows(Y.reshape(Y.shape[0], -1))
    if bad.any():
        Y = Y.copy()
        Y[bad] = 0.0
    ev = np.linalg.eigvalsh(Y)
    ev[bad] = np.nan
    return ev


def positive_definite(X: FloatArray) -> FloatArray:
    """``exact.positive_definite`` on floats: ``lam_min > REL_TOL max|lam|``."""
    ev = eigvalsh(X)
    scale = max_abs_cols(ev)
    scale = np.where(scale > 0, scale, 1.0)
    with np.errstate(invalid="ignore"):
        return ev[:, 0] > REL_TOL * scale


def matrix_rank(X: FloatArray) -> FloatArray:
    bad = ~finite_rows(X.reshape(X.shape[0], -1))
    Y = np.where(bad[:, None, None], 0.0, X)
    r = np.linalg.matrix_rank(Y)
    return np.where(bad, -1, r)


def max_abs_cols(F: FloatArray) -> FloatArray:
    """Row-wise max |F| of an ``(N, k)`` array, one column at a time (fast for small k)."""
    out = np.abs(F[:, 0])
    for j in range(1, F.shape[1]):
        np.maximum(out, np.abs(F[:, j]), out=out)
    return out


def max_abs(X: FloatArray) -> FloatArray:
    """Max |entry| of each matrix of a stack ``(N, r, c)``."""
    N, r, c = X.shape
    out = np.abs(X[:, 0, 0])
    for i in range(r):
        for j in range(c):
            if i or j:
                np.maximum(out, np.abs(X[:, i, j]), out=out)
    return out


def finite_rows(F: FloatArray) -> FloatArray:
    """Rows of ``(N, k)`` with every entry finite (``x * 0`` is 0 only for finite x)."""
    with np.errstate(invalid="ignore"):
        return np.asarray((F * 0.0) @ np.ones(F.shape[1]) == 0.0)


def sumsq(X: FloatArray) -> FloatArray:
    return np.asarray(np.einsum("nij,nij->n", X, X))


def scale_of(X: FloatArray) -> FloatArray:
    """classify._scale: the largest entry in magnitude, or 1 when all are zero."""
    s = max_abs(X)
    return np.where(s > 0, s, 1.0)


def sign(x: FloatArray, scale: FloatArray | float) -> FloatArray:
    """exact.sign_of on floats: 0 within ``REL_TOL * scale``."""
    tol = REL_TOL * np.maximum(scale, 1e-300)
    return (x > tol).view(np.int8) - (x < -tol).view(np.int8)


def exact_bound(A: FloatArray, B: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The null-space / Schur-complement bound on a stack of pairs (docs/method.md, "Exact bound for one gain, any n").

    Returns ``(feasible, kstar)``: ``kA + B > 0`` iff ``k > kstar`` where feasible
    (``kstar`` is NaN where not).  Points are grouped by the numerical rank of A
    (tolerance of :func:`idapbc_cli.analysis.classify.exact_bound`).
    """
    N, n, _ = A.shape
    feas = np.zeros(N, dtype=bool)
    kstar = np.full(N, np.nan)
    ok = finite_rows(A.reshape(N, -1)) & finite_rows(B.reshape(N, -1))
    if not ok.any():
        return feas, kstar
    idx_ok = np.flatnonzero(ok)
    w, V = np.linalg.eigh(sym(A[idx_ok]))
    Bo = sym(B[idx_ok])
    sc = scale_of(Bo)
    tol = REL_TOL * np.maximum(1.0, np.max(np.abs(w), axis=1))
    rank = np.sum(w > tol[:, None], axis=1)
    for rr in sorted(set(rank.tolist())):  # not np.unique: it imports numpy.ma (cold start)
        sel = np.flatnonzero(rank == rr)
        if rr == 0:
            continue  # alpha = 0: the model check invariant_gradient has failed
        Vn, Vr, lam = V[sel][:, :, : n - rr], V[sel][:, :, n - rr :], w[sel][:, n - rr :]
        Bs = Bo[sel]
        BR = Bs @ Vr
        S0 = np.swapaxes(Vr, 1, 2) @ BR
        good = np.ones(len(sel), dtype=bool)
        if n - rr:
            BNN = np.swapaxes(Vn, 1, 2) @ Bs @ Vn
            ev = np.linalg.eigvalsh(BNN)
            good = ev[:, 0] > REL_TOL * sc[sel]
            if good.any():
                NBR = np.swapaxes(Vn[good], 1, 2) @ BR[good]
                S0[good] = S0[good] - np.swapaxes(NBR, 1, 2) @ np.linalg.solve(BNN[good], NBR)
        if not good.any():
            continue
        Li = lam[good] ** -0.5
        Mx = -Li[:, :, None] * S0[good] * Li[:, None, :]
        ks = np.linalg.eigvalsh(sym(Mx))[:, -1]
        # A bound within rounding of 0 is 0, as in classify.exact_bound (the probe is then 1).
        kscale = np.maximum(1.0, sc[sel[good]]) / np.min(lam[good], axis=1)
        ks = np.where(np.abs(ks) <= REL_TOL * kscale, 0.0, ks)
        tgt = idx_ok[sel[good]]
        feas[tgt] = True
        kstar[tgt] = ks
    return feas, kstar


def common_null_stack(alphas: Sequence[FloatArray]) -> FloatArray:
    """The alphas of each point stacked row-wise, each scaled to max |entry| 1: shape (N, g n, n).

    The common null space of the alpha_i does not depend on their scales (a gain
    absorbs any factor), so each is normalised before the rank decision: an alpha
    of size 1e159 beside one of size 1 must not make the second look like zero
    (docs/method.md, "Feasibility before choosing gains").
    """
    scaled = []
    for a in alphas:
        s = max_abs(a)
        scaled.append(a / np.where(s > 0, s, 1.0)[:, None, None])
    return np.concatenate(scaled, axis=1)


def finsler(alphas: Sequence[FloatArray], B: FloatArray) -> FloatArray:
    """Finsler's test on a stack: beta positive definite on the common null space of the alphas."""
    N, n, _ = B.shape
    S = common_null_stack(alphas)
    feas = np.zeros(N, dtype=bool)
    ok = finite_rows(S.reshape(N, -1)) & finite_rows(B.reshape(N, -1))
    if not ok.any():
        return feas
    idx_ok = np.flatnonzero(ok)
    _, sv, vt = np.linalg.svd(S[idx_ok])
    Bo = sym(B[idx_ok])
    sc = scale_of(Bo)
    tol = REL_TOL * np.maximum(1.0, sv[:, 0]) * n
    rank = np.sum(sv > tol[:, None], axis=1)
    for rr in sorted(set(rank.tolist())):  # not np.unique: it imports numpy.ma (cold start)
        sel = np.flatnonzero(rank == rr)
        if rr >= n:
            feas[idx_ok[sel]] = True
            continue
        Nn = vt[sel][:, rr:, :]
        R = Nn @ Bo[sel] @ np.swapaxes(Nn, 1, 2)
        ev = np.linalg.eigvalsh(R)
        feas[idx_ok[sel]] = ev[:, 0] > REL_TOL * sc[sel]
    return feas


def per_gain_infimum(alphas: Sequence[FloatArray], B: FloatArray) -> list[float | None]:
    """The lower bound of each gain (>= 0) at one point, or None where it cannot act.

    The float counterpart of :func:`idapbc_cli.analysis.classify.per_gain_infimum`, with its
    tolerances for inexact input: each gain's infimum over every choice of the others
    is the exact one-gain bound restricted to the others' common null space.
    """
    n = B.shape[0]
    out: list[float | None] = []
    alpha_scale = max(float(np.max(np.abs(a))) for a in alphas) or 1.0
    for i, ai in enumerate(alphas):
        others = [a for j, a in enumerate(alphas) if j != i]
        if others:
            A = np.vstack(others)
            _, sv, vt = np.linalg.svd(A)
            rank = int((sv > REL_TOL * max(1.0, sv[0] if sv.size else 1.0) * n).sum())
            Nn = vt[rank:].T
        else:
            Nn = np.eye(n)
        if Nn.shape[1] == 0:
            out.append(0.0)
            continue
        a_r, b_r = Nn.T @ ai @ Nn, Nn.T @ B @ Nn
        if float(np.max(np.abs(a_r))) <= REL_TOL * alpha_scale * n:
            pd = bool(positive_definite(b_r[None])[0])
            out.append(0.0 if pd else None)
            continue
        feas, ks = exact_bound(a_r[None], b_r[None])
        out.append(max(float(ks[0]), 0.0) + 0.0 if feas[0] else None)  # + 0.0: no -0.0
    return out


def two_by_two(A: FloatArray, B: FloatArray, *, rank_one: bool) -> dict[str, FloatArray]:
    """The cases (14), rho, (15) and the exact bound on a stack of 2x2 pairs.

    The float counterpart of :func:`idapbc_cli.analysis.classify.classify_2x2` (docs/method.md,
    "Formula (15) and the cases, exactly"): signs are decided within ``REL_TOL``
    of the scale of beta (of alpha for a1 = 0 / a3 = 0).

    Parameters
    ----------
    A, B : numpy.ndarray, shape (N, 2, 2)
        alpha (positive semidefinite, rank one) and beta.
    rank_one
        alpha is known to be ``g g^T`` (one invariant): closed-form bound.

    Returns
    -------
    dict
        ``rho``, ``cases`` (bit k for case k of A1, A2, A3, PD, infeasible),
        ``bound15`` (NaN where no gain exists), ``feasible``, ``kstar`` (the exact
        bound, NaN where infeasible) and ``zero_diag`` (a1 or a3 is zero).
    """
    a1, a2, a3 = A[:, 0, 0], A[:, 0, 1], A[:, 1, 1]
    b1, b2, b3 = B[:, 0, 0], B[:, 0, 1], B[:, 1, 1]
    rho = a1 * b3 + a3 * b1 - 2 * a2 * b2
    det = b1 * b3 - b2 * b2
    sc = scale_of(B)
    sa = scale_of(A)
    s_b1, s_b3 = sign(b1, sc), sign(b3, sc)
    s_det, s_prod = sign(det, sc * sc), sign(b1 * b3, sc * sc)
    s_rho = sign(rho, sc * sa)
    pd = (s_det > 0) & (s_b1 > 0)
    nd = (s_det > 0) & (s_b1 < 0)
    rest = ~pd & ~nd
    c1 = rest & (s_b1 <= 0) & (s_b3 <= 0) & (s_det <= 0)
    c2 = rest & (s_b1 >= 0) & (s_b3 >= 0) & (s_det <= 0)
    c3 = rest & (s_prod <= 0)
    cases = c1 * 1 + c2 * 2 + c3 * 4 + pd * 8 + nd * 16
    det_term = (b2 * b2 - b1 * b3) / rho
    use13 = c1 | c3
    # a1 = 0 / a3 = 0 relative to alpha's scale, as classify.classify_2x2 decides it.
    a1_zero, a3_zero = sign(a1, sa) == 0, sign(a3, sa) == 0
    t1 = np.where(use13 & ~a1_zero, -b1 / a1, -np.inf)
    t3 = np.where(use13 & ~a3_zero, -b3 / a3, -np.inf)
    b15 = np.maximum(np.maximum(t1, t3), det_term)
    b15 = np.where(pd, 0.0, b15)
    b15 = np.where((s_rho > 0) & ~nd, np.maximum(b15, 0.0) + 0.0, np.nan)
    if rank_one:
        # alpha = g g^T, w = (g2, -g1) spans null(alpha): rho = w^T beta w, |w|^2 = tr alpha.
        tr = a1 + a3
        feasible = rho / tr > REL_TOL * sc
        tab = a1 * b1 + 2 * a2 * b2 + a3 * b3  # g^T beta g
        gbw = a2 * b1 + (a3 - a1) * b2 - a2 * b3  # g^T beta w
        S0 = tab / tr - gbw * gbw / (tr * rho)
        kstar = np.where(feasible, -S0 / tr, np.nan)
        # Within rounding of 0 it is 0, as the exact route says (the probe is then 1).
        kstar = np.where(np.abs(kstar) <= REL_TOL * np.maximum(1.0, sc) / tr, 0.0, kstar)
    else:
        feasible, kstar = exact_bound(A, B)
    return {
        "rho": rho, "cases": cases, "bound15": b15, "feasible": feasible, "kstar": kstar,
        "zero_diag": a1_zero | a3_zero,
    }


def probe(
    gains: Sequence[str],
    bounds: Mapping[str, FloatArray],
    *,
    lmi_gains: Mapping[str, FloatArray] | None = None,
    given: Mapping[str, FloatArray] | None = None,
) -> dict[str, FloatArray]:
    """The gains the linearization is judged at, per point.

    The given gains; else, for several gains, twice the LMI's least-effort gains
    (1 where one is ~0); else twice each lower bound (1 where the bound is 0 or
    missing).
    """
    if given is not None:
        return {g: np.asarray(given[g], float) for g in gains}
    if len(gains) > 1 and lmi_gains is not None:
        return {g: np.where(lmi_gains[g] > 1e-9, 2 * lmi_gains[g], 1.0) for g in gains}
    out = {}
    for g in gains:
        lo = np.nan_to_num(np.asarray(bounds[g], float), nan=0.0)
        out[g] = np.where(lo > 0, 2 * lo, 1.0)
    return out


def screen(A: FloatArray) -> tuple[np.ndarray, FloatArray, np.ndarray]:
    """Float eigenvalues of a stack of A_cl and the verdicts that are clear in float64.

    Returns
    -------
    codes : numpy.ndarray of int16, shape (N,)
        Index into :data:`LIN_VERDICTS`: 2 (unstable) where the largest real part is
        above ``AMBIGUOUS_RTOL * max(1, |A|_F)``, else 0 (hurwitz).
    max_re : numpy.ndarray, shape (N,)
        The largest real part of each matrix (float64).
    ambiguous : numpy.ndarray of bool, shape (N,)
        Where ``|max_re|`` is within that band: only 50 digits decide
        (:func:`decide`).
    """
    N = A.shape[0]
    ev = np.linalg.eigvals(A)
    mre = np.max(ev.real, axis=1)
    band = AMBIGUOUS_RTOL * np.maximum(1.0, np.linalg.norm(A.reshape(N, -1), axis=1))
    codes = np.where(mre > band, 2, 0).astype(np.int16)
    return codes, mre, np.abs(mre) <= band


def decide(
    A: FloatArray,
    gains: Mapping[str, FloatArray],
    Kv: FloatArray,
) -> tuple[np.ndarray, FloatArray]:
    """The verdict of each A_cl: the float screen, and ``marginal`` where it is not clear.

    A largest real part within ``AMBIGUOUS_RTOL * max(1, |A|_F)`` of zero is
    below what float64 data can resolve: an exactly marginal design rounds to
    either side of the axis.  Such a point is re-decided at 50 digits and is
    ``unstable`` when that says so, else ``marginal`` (never ``hurwitz``); its
    largest real part is the 50-digit one (docs/method.md, "Linearized closed loop").

    Parameters
    ----------
    A : numpy.ndarray, shape (N, 2n, 2n)
        From :func:`closed_loop_matrix`.
    gains
        Gain name -> values, shape (N,) (recorded by the 50-digit assessment).
    Kv : numpy.ndarray, shape (N, m, m)

    Returns
    -------
    codes : numpy.ndarray of int16
        Index into :data:`LIN_VERDICTS`.
    max_re : numpy.ndarray
        The largest real part (50 digits where re-decided).
    """
    codes, mre, _ = decide_spectra(A, gains, Kv)
    return codes, mre


def decide_spectra(
    A: FloatArray,
    gains: Mapping[str, FloatArray],
    Kv: FloatArray,
) -> tuple[np.ndarray, FloatArray, np.ndarray]:
    """:func:`decide` and the float eigenvalues it screened, shape ``(N, 2n)``.

    The eigenvalues feed :func:`idapbc_cli.analysis.figures.spectral_figures` (with the
    returned largest real parts, 50 digits where re-decided), so that a sweep's figures
    come from the one eigen-decomposition its verdict used.
    """
    from .closed_loop import assess

    N = A.shape[0]
    ev = np.linalg.eigvals(A)
    mre = np.max(ev.real, axis=1)
    band = AMBIGUOUS_RTOL * np.maximum(1.0, np.linalg.norm(A.reshape(N, -1), axis=1))
    codes = np.where(mre > band, 2, 0).astype(np.int16)
    ambiguous = np.abs(mre) <= band
    for k in np.flatnonzero(ambiguous).tolist():
        lin = assess(A[k], {g: float(v[k]) for g, v in gains.items()}, Kv[k])
        # Never hurwitz inside the band (a pass needs more than these floats resolve);
        # an unstable 50-digit verdict stands (a fail is never a wrong pass).
        codes[k] = LIN_VERDICTS.index("unstable" if lin.verdict.value == "unstable" else "marginal")
        mre[k] = lin.max_real_part
    return codes, mre, ev
