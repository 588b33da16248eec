"""Evaluating a sweep: one chunk of points, vectorized, into output columns.

This module owns :func:`evaluate` and the column layout (:func:`column_names`).
The numbers come from the numeric core :mod:`idapbc_cli.analysis.numeric` and the
verdict from :func:`idapbc_cli.analysis.verdict.decide`, the same as ``idapbc check``.

Per point (numpy, vectorized over a chunk)
    * the model checks that depend on the swept numbers: ``M_pd``, ``Md_pd``,
      ``Kv_pd`` (batched eigenvalues), ``G_rank`` and ``G_perp`` (batched ranks),
      ``equilibrium`` (G_perp grad V at q_d) and ``invariant_gradient``; a check
      with no vectorized form (``pde``, ``kinetic_pde``, ...) runs with sympy at
      the *spot points* (first, middle, last; ``--spot-checks``) and is listed
      in the ``unchecked`` column of the other rows; structural checks
      (dimensions, symmetry) and checks whose inputs do not involve the swept
      names are decided once;
    * one gain, n = 2: the cases of (14), rho, (15) and the exact bound in
      closed form (rank-one alpha); one gain, any n: the null-space / Schur
      formula with batched eigen-decompositions; several gains: Finsler's test
      batched, then per point the cached Parameter LMI of :mod:`idapbc_cli.analysis.lmi`
      and the per-gain infima;
    * with ``--linearize``: A_cl batched, ``numpy.linalg.eigvals`` batched, and
      :func:`idapbc_cli.analysis.closed_loop.assess` (50 digits) only where the largest
      real part is within ``sqrt(eps) max(1, |A_cl|_F)`` of zero.

Decisions on floats use the tolerance of ``check`` for inexact numbers
(:data:`idapbc_cli.base.exact.REL_TOL`, relative to the scale of beta).  ``check``
decides exactly when every input is rational; the two agree except within
that tolerance of a boundary.

Verdict and ``reason`` codes (one per row)
    ``model:<id>`` a model check failed (``model:finite`` when a value is not a
    finite real number); ``infeasible`` no gain satisfies (8);
    ``lmi-inconclusive`` no verified LMI answer; ``gains-violate`` the given or
    swept gains violate (8); with ``--linearize``: ``hurwitz`` (pass),
    ``marginal-exact`` (pass: marginal and eta exact, Theorem 1 applies),
    ``marginal`` (inconclusive), ``unstable`` (fail); without it:
    ``theorem-1`` (pass: (8) holds and eta is exact) or ``not-sufficient``
    (inconclusive: (8) holds but eta is not exact, so only the linearization
    could decide).  These are the verdicts of ``check`` (which linearizes by
    default), except that without ``--linearize`` a sweep does not pass a point
    on condition (8) alone when Theorem 1 does not apply.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from ..analysis import numeric as num
from ..analysis.figures import spectral_figures
from ..analysis.model_checks import CheckStatus
from ..analysis.performance import feedback_matrix, qqdot_feedback, time_scale, warning_flags
from ..analysis.verdict import REASONS as ALL_REASONS
from ..analysis.verdict import Reason
from ..analysis.verdict import decide as decide_verdict
from ..base.deadline import step
from ..base.exact import REL_TOL
from .prepare import CheckPlan, CorrectionMode, Kind, SweepModel
from .writers import (
    STR_COLUMNS,
    VERDICTS,
    Column,
)

__all__ = ["LIN_VERDICTS", "REASONS", "column_names", "evaluate", "model_checks_pass"]

#: Largest real part of A_cl within this relative band of zero is re-decided at 50 digits.
AMBIGUOUS_RTOL = num.AMBIGUOUS_RTOL

FloatArray = np.ndarray


# ---------------------------------------------------------------------------
# Evaluation of one chunk
# ---------------------------------------------------------------------------

#: Reasons other than ``model:<id>`` and ``model-undecided:<id>`` (see the module docstring).
REASONS = tuple(r.value for r in Reason if r not in (Reason.MODEL, Reason.MODEL_UNDECIDED))
LIN_VERDICTS = num.LIN_VERDICTS
#: The closed-loop figures of each linearized point (docs/method.md, "Closed-loop figures"):
#: sigma = -max Re, 1/sigma, 4/sigma (empty where sigma <= 0), zeta_min and its mode's |lambda|.
#: Then the plant's time scale (analysis.performance.time_scale) and |K|, the largest singular value
#: of the equivalent linear feedback in (q, qdot) coordinates.
FIGURE_COLUMNS = (
    "sigma", "time_constant", "settling_2pct", "zeta_min", "omega_zeta_min", "plant_time_scale", "K_norm",
)
LMI_OUTCOMES = ("feasible", "infeasible", "inconclusive")
_CASE_NAMES = ("A1", "A2", "A3", "PD", "infeasible")  # bit k is _CASE_NAMES[k]
#: ``cases`` categories: code ``bits - 1`` for bits 1..31, every case that holds.
CASES_CATS = tuple(";".join(nm for k, nm in enumerate(_CASE_NAMES) if b >> k & 1) for b in range(1, 32))
#: ``case`` code (the first case that holds) by bits, -1 for none.
_FIRST_CASE = np.array([-1] + [min(k for k in range(5) if b >> k & 1) for b in range(1, 32)], dtype=np.int16)
_WARNING_NAMES = ("eta-not-exact", "alpha-diagonal-zero", "lmi-margin", "slow-decay", "low-damping")  # bit k
WARNING_CATS = tuple(
    ";".join(nm for k, nm in enumerate(_WARNING_NAMES) if b >> k & 1) for b in range(1, 2 ** len(_WARNING_NAMES))
)


def _kinetic_holds(
    model: SweepModel,
    spot: Mapping[int, Mapping[tuple[str, int], CheckStatus]],
    spot_at: Mapping[int, int],
    N: int,
) -> np.ndarray:
    """Where the kinetic PDE (4) is shown to hold: decided once, or passed at a spot point.

    Elsewhere (4) is not shown, so a marginal point with eta exact stays
    inconclusive: at least as strict as ``check`` (docs/method.md, "Verdict").
    """
    out = np.zeros(N, dtype=bool)
    from ..analysis.model_checks import kinetic_holds_trivially

    if kinetic_holds_trivially(model.system):
        # M and M_d constant in q: (4) holds with J2 = 0 whatever the swept values.
        out[:] = True
    for p in model.plans:
        if p.id != "kinetic_pde":
            continue
        if p.kind is Kind.CONST:
            out[:] = p.status is CheckStatus.PASS
        elif p.kind is Kind.SPOT:
            for ix, at in spot_at.items():
                status = spot[ix].get((p.id, p.occurrence))
                if status is not None:
                    out[at] = status is CheckStatus.PASS
    return out


def column_names(model: SweepModel) -> list[str]:
    """The header, in order (fixed for a sweep)."""
    cols = ["index"]
    fixed = set(_figure_columns(model))
    cols += [nm if nm not in fixed else f"sweep_{nm}" for nm in model.names]
    cols += _figure_columns(model)
    return cols


def _figure_columns(model: SweepModel) -> list[str]:
    cols = ["verdict", "reason", "feasible"]
    if model.two_by_two:
        cols += ["case", "cases", "rho"]
    cols += [f"bound_{g}" for g in model.gains]
    if model.two_by_two:
        cols.append("bound15")
    cols.append("eta_skew_norm")
    if model.corrected:
        cols += ["corrected", "skew_residual", *correction_columns(model)]
    if model.given:
        cols += ["min_eig", "gains_ok"]
    if not model.one_gain:
        cols += ["lmi", *[f"lmi_{g}" for g in model.gains]]
    if model.linearize:
        cols += [*[f"probe_{g}" for g in model.gains], "max_re", "linearization", *FIGURE_COLUMNS]
    cols += ["failed_check", "warnings"]
    if model.spot_ids:
        cols.append("unchecked")
    return cols


def correction_columns(model: SweepModel) -> list[str]:
    """``C_1_1, ..., C_m_n``: the entries of the correction C, row-major (1-based)."""
    return [f"C_{i + 1}_{j + 1}" for i in range(model.m) for j in range(model.n)]


def _categories(model: SweepModel) -> tuple[tuple[str, ...], tuple[str, ...], np.ndarray, np.ndarray]:
    """(failed_check cats, reason cats, failed code per plan, reason code per plan).

    The reason categories are :data:`REASONS`, then ``model:<id>`` for every check
    id, then ``model-undecided:<id>`` (reason code per plan + ``len(ids)``).
    """
    ids = tuple(dict.fromkeys([*(p.id for p in model.plans), "finite"]))
    reasons = (*REASONS, *(f"model:{i}" for i in ids), *(f"model-undecided:{i}" for i in ids))
    fail_code = np.array([ids.index(p.id) for p in model.plans] + [ids.index("finite")], dtype=np.int16)
    reason_code = np.array([len(REASONS) + int(c) for c in fail_code], dtype=np.int16)
    return ids, reasons, fail_code, reason_code


def evaluate(
    model: SweepModel,
    index: np.ndarray,
    values: Mapping[str, FloatArray],
    spot: Mapping[int, Mapping[tuple[str, int], CheckStatus]] | None = None,
) -> list[Column]:
    """Evaluate one chunk of points; returns the output columns in header order.

    Parameters
    ----------
    model
        From :func:`prepare`.
    index
        Global point indices (int64, ascending).
    values
        Swept name -> values at those points.
    spot
        Model-check statuses computed with sympy at some of the points (by index).
    """
    step("sweep: evaluation")
    N = len(index)
    E = model.entries(values, N)
    blk = model.blocks(E)
    gains = model.gains
    ids, reasons, plan_fail, plan_reason = _categories(model)
    spot = spot or {}
    spot_at = {ix: at for ix in spot if (at := _find(index, ix)) is not None}

    # -- model checks, in the order of run_checks ---------------------------------
    first_fail = np.full(N, -1, dtype=np.int64)
    first_undecided = np.full(N, -1, dtype=np.int64)
    for j, p in enumerate(model.plans):
        if p.kind is Kind.CONST:
            if p.status is CheckStatus.FAIL:
                first_fail[first_fail < 0] = j
            elif p.status is CheckStatus.UNDECIDED:
                first_undecided[first_undecided < 0] = j
            continue
        if p.kind is Kind.VECTOR:
            bad = ~_vector_check(p, blk)
        else:
            bad = np.zeros(N, dtype=bool)
            for ix, at in spot_at.items():
                status = spot[ix].get((p.id, p.occurrence))
                if status is CheckStatus.FAIL:
                    bad[at] = True
                elif status is CheckStatus.UNDECIDED and first_undecided[at] < 0:
                    first_undecided[at] = j
        first_fail[(first_fail < 0) & bad] = j
    model_ok = first_fail < 0
    finite = np.isfinite(E).all(axis=0)
    nonfinite = model_ok & ~finite
    first_fail[nonfinite] = len(model.plans)  # the 'finite' pseudo-check
    failed = np.where(first_fail >= 0, plan_fail[first_fail], -1).astype(np.int16)
    live = first_fail < 0

    cols: dict[str, Column] = {}

    def put(name: str, kind: str, vals: np.ndarray, cats: tuple[str, ...] = ()) -> None:
        cols[name] = Column(name, kind, vals, cats)

    feasible = np.full(N, -1, dtype=np.int8)
    bounds = {g: np.full(N, np.nan) for g in gains}
    warn = np.zeros(N, dtype=np.int16)

    gains_ok: np.ndarray | None = None
    lin: np.ndarray | None = None
    skew = np.zeros(N, dtype=bool)
    if model.all_fail is None:
        # Where no C exists the row keeps the uncorrected figures and verdict, as check does.
        gains_ok, lin, skew, _no_corr = _figures(model, blk, values, N, live, put, feasible, bounds, warn)
    verdict, why = decide_verdict(
        model_failed=~live, feasible=feasible, skew=skew, linearization=lin, gains_ok=gains_ok,
        model_undecided=first_undecided >= 0, kinetic=_kinetic_holds(model, spot, spot_at, N),
    )
    # decide_verdict's codes index verdict.REASONS; the columns name the model check.
    to_cat = np.array([REASONS.index(r.value) if r.value in REASONS else -1 for r in ALL_REASONS], dtype=np.int16)
    reason = to_cat[why]
    model_rows = why == ALL_REASONS.index(Reason.MODEL)
    reason[model_rows] = plan_reason[first_fail[model_rows]]
    undec_rows = why == ALL_REASONS.index(Reason.MODEL_UNDECIDED)
    reason[undec_rows] = plan_reason[first_undecided[undec_rows]] + len(ids)
    put("verdict", "cat", verdict, VERDICTS)
    put("reason", "cat", reason, reasons)
    put("feasible", "tri", feasible)
    for g, b in bounds.items():
        put(f"bound_{g}", "float", b)
    put("failed_check", "cat", failed, ids)
    put("warnings", "cat", (warn - 1).astype(np.int16), WARNING_CATS)
    if model.spot_ids:
        unchecked = np.zeros(N, dtype=np.int16)
        for at in spot_at.values():
            unchecked[at] = -1
        put("unchecked", "cat", unchecked, (";".join(model.spot_ids),))
    return _ordered(model, index, values, cols)


def _figures(
    model: SweepModel,
    blk: Mapping[str, FloatArray],
    values: Mapping[str, FloatArray],
    N: int,
    live: np.ndarray,
    put: Callable[..., None],
    feasible: np.ndarray,
    bounds: dict[str, FloatArray],
    warn: np.ndarray,
) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray, np.ndarray | None]:
    """Condition (8), the bounds, the given gains and the linearization.

    Fills ``feasible``, ``bounds`` and ``warn`` in place and returns what the
    verdict needs besides: ``gains_ok`` (None without given gains), the
    linearization codes (None without ``--linearize``), where eta is not exact,
    and (corrected sweeps only, else None) where no correction exists.

    With a correction (docs/method.md, "The exactness correction"), beta_C
    replaces beta in every decision where J_C is symmetric, eta counts as exact
    there, and the linearization has the stiffness ``Md M^-1 H + D + G C``;
    where no C exists, the figures are the uncorrected design's.
    """
    gains = model.gains
    alphas = [blk[f"alpha:{g}"] for g in gains]
    beta = blk["beta"]
    gain_vals: dict[str, FloatArray] = {}
    if model.given:
        from ..model.gains import check_positive

        for g in gains:
            gain_vals[g] = np.asarray(values[g], float) if g in model.swept_gains else blk[f"gain:{g}"][:, 0, 0]
            check_positive(g, gain_vals[g][live], f"{model.system.spec.path}")

    with np.errstate(all="ignore"):
        skew_norm = np.sqrt(num.sumsq(blk["skew"]))
        jscale = np.maximum(num.max_abs(blk["J"]), 1e-300)
    skew_nonzero = skew_norm > REL_TOL * jscale
    Ccorr: FloatArray | None = None
    no_corr: np.ndarray | None = None
    if model.corrected:
        beta, skew_nonzero, Ccorr, no_corr = _correction(model, blk, live, beta, skew_nonzero, put)
    warn |= (live & skew_nonzero).astype(np.int16)

    # -- feasibility and bounds ---------------------------------------------------
    lmi_code = np.full(N, -1, dtype=np.int16)
    lmi_gains = {g: np.full(N, np.nan) for g in gains}
    with np.errstate(all="ignore"):
        if model.one_gain:
            g = gains[0]
            A = alphas[0]
            if model.two_by_two:
                figs = num.two_by_two(A, beta, rank_one=model.single_invariant.get(g, False))
                bits = np.where(live, figs["cases"], 0)
                put("rho", "float", np.where(live, figs["rho"], np.nan))
                put("bound15", "float", np.where(live, figs["bound15"], np.nan))
                put("case", "cat", _FIRST_CASE[bits], _CASE_NAMES)
                put("cases", "cat", (bits - 1).astype(np.int16), CASES_CATS)
                feas, kstar = figs["feasible"], figs["kstar"]
                warn |= (2 * (live & figs["zero_diag"])).astype(np.int16)
            else:
                feas, kstar = num.exact_bound(A, beta)
            feasible[live] = feas[live]
            bounds[g][:] = np.where(live & feas, np.maximum(kstar, 0.0) + 0.0, np.nan)
        else:
            feas = num.finsler(alphas, beta)
            feasible[live] = feas[live]
            from ..analysis.lmi import LmiOutcome, Objective, solve_lmi

            for k in np.flatnonzero(live & feas).tolist():
                res = solve_lmi([a[k] for a in alphas], beta[k], Objective.MIN_GAIN, with_infimum=False)
                lmi_code[k] = LMI_OUTCOMES.index(res.outcome.value)
                if res.gains is not None:
                    for name, val in zip(gains, res.gains, strict=True):
                        lmi_gains[name][k] = val
                if res.outcome is LmiOutcome.FEASIBLE:
                    for name, lo in zip(gains, num.per_gain_infimum([a[k] for a in alphas], beta[k]), strict=True):
                        if lo is not None:
                            bounds[name][k] = lo
                elif res.outcome is LmiOutcome.INFEASIBLE:
                    # No gains reach the LMI's margin, but Finsler's test (run first) says
                    # gains exist: feasibility stays open, as in check (given gains settle it).
                    feasible[k] = -1
                    warn[k] |= 4  # lmi-margin
                else:
                    feasible[k] = -1

    ok8 = live & (feasible == 1)
    gains_ok_tri: np.ndarray | None = None

    # -- given gains -----------------------------------------------------------------
    if model.given:
        C = beta.copy()
        for g, a in zip(gains, alphas, strict=True):
            C = C + gain_vals[g][:, None, None] * a
        with np.errstate(all="ignore"):
            ev = num.eigvalsh(C)
        scale = num.max_abs_cols(ev)
        gains_ok = ev[:, 0] > REL_TOL * np.where(scale > 0, scale, 1.0)
        put("min_eig", "float", np.where(live, ev[:, 0], np.nan))
        gains_ok_tri = np.where(live, gains_ok, -1).astype(np.int8)
        put("gains_ok", "tri", gains_ok_tri)
        # Given gains that satisfy (8) settle feasibility, also without a verified LMI answer.
        ok8 = live & (feasible != 0) & gains_ok
        feasible[ok8 & (feasible < 0)] = 1

    # -- probe and linearization ------------------------------------------------------
    lin: np.ndarray | None = None
    if model.linearize:
        probe = num.probe(gains, bounds, lmi_gains=lmi_gains, given=gain_vals if model.given else None)
        lin = np.full(N, -1, dtype=np.int16)
        max_re = np.full(N, np.nan)
        figs = {c: np.full(N, np.nan) for c in FIGURE_COLUMNS}
        sel = np.flatnonzero(ok8)
        if sel.size:
            lv, mr, ev = linearize_spectra(model, blk, alphas, probe, sel, C=Ccorr)
            lin[sel] = lv
            max_re[sel] = mr
            f = spectral_figures(ev, max_re=mr)
            T, K_norm = _plant_and_feedback(model, blk, alphas, probe, sel, ev, Ccorr)
            slow, low = warning_flags(f.sigma, f.zeta_min, T, model.thresholds)
            warn[sel] |= (8 * slow + 16 * low).astype(np.int16)
            every = (f.sigma, f.time_constant, f.settling, f.zeta_min, f.omega_at_zeta_min, T, K_norm)
            with np.errstate(invalid="ignore"):
                for c, vals in zip(FIGURE_COLUMNS, every, strict=True):
                    figs[c][sel] = np.where(np.isfinite(vals), vals, np.nan)  # no decay: no time constant
        for g in gains:
            put(f"probe_{g}", "float", np.where(ok8, probe[g], np.nan))
        put("max_re", "float", max_re)
        put("linearization", "cat", lin, LIN_VERDICTS)
        for c, vals in figs.items():
            put(c, "float", vals)

    put("eta_skew_norm", "float", np.where(live, skew_norm, np.nan))
    if not model.one_gain:
        put("lmi", "cat", lmi_code, LMI_OUTCOMES)
        for g in gains:
            put(f"lmi_{g}", "float", lmi_gains[g])
    return gains_ok_tri, lin, skew_nonzero, no_corr


def _correction(
    model: SweepModel,
    blk: Mapping[str, FloatArray],
    live: np.ndarray,
    beta: FloatArray,
    skew_nonzero: np.ndarray,
    put: Callable[..., None],
) -> tuple[FloatArray, np.ndarray, FloatArray, np.ndarray]:
    """The correction at each point, and the beta, skew and C the decisions then use.

    The minimum-norm C comes from :func:`idapbc_cli.analysis.correction.batched_correction`
    (batched least-norm solve, no sympy); a C given by the file is taken as it is
    and judged by its residual.  Where ``J_C`` is symmetric (within
    :data:`idapbc_cli.analysis.correction.RESIDUAL_RTOL` of its scale), ``beta_C`` replaces
    beta and eta is exact; elsewhere nothing changes and the point is marked.

    Returns
    -------
    beta, skew_nonzero, C, no_correction
        beta_C or beta per point; where eta is still not exact; C per point
        (zero where no correction exists); live points where no correction exists.
    """
    from ..analysis.correction import batched_correction

    M, Md, G, Gp, Jg = (np.ascontiguousarray(blk[k]) for k in ("M", "Md", "G", "Gp", "Jg"))
    N, n, m = G.shape
    ok = live & num.finite_rows(
        np.concatenate([X.reshape(N, -1) for X in (M, Md, G, Gp, Jg)], axis=1)
    )
    C = np.zeros((N, m, n))
    JC = np.zeros((N, n, n))
    resid = np.full(N, np.nan)
    exists = np.zeros(N, dtype=bool)
    idx = np.flatnonzero(ok)
    if idx.size:
        with np.errstate(all="ignore"):
            if model.correction is CorrectionMode.GIVEN:
                Cg, Jc, r, ex = _given_correction(blk, idx)
                C[idx], JC[idx], resid[idx], exists[idx] = Cg, Jc, r, ex
            else:
                bc = batched_correction(M[idx], Md[idx], G[idx], Gp[idx], Jg[idx])
                C[idx], JC[idx], resid[idx], exists[idx] = bc.C, bc.J, bc.skew_residual, bc.exists
    exists &= num.finite_rows(C.reshape(N, -1))
    beta_c = np.where(exists[:, None, None], (JC + np.swapaxes(JC, 1, 2)) / 2, beta)
    C = np.where(exists[:, None, None], C, 0.0)
    put("corrected", "tri", np.where(live, exists, -1).astype(np.int8))
    put("skew_residual", "float", np.where(live, resid, np.nan))
    for name, (i, j) in zip(correction_columns(model), np.ndindex(m, n), strict=True):
        put(name, "float", np.where(live & exists, C[:, i, j], np.nan))
    return beta_c, skew_nonzero & ~exists, C, live & ~exists


def _given_correction(
    blk: Mapping[str, FloatArray], idx: np.ndarray
) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray]:
    """The file's C at the points ``idx``: C, ``J_C = J + M Md^-1 G C``, its skew residual, symmetric.

    Symmetric by the one rule :func:`idapbc_cli.analysis.correction.jc_symmetric`.
    """
    from ..analysis.correction import jc_symmetric

    M, Md, G = (np.ascontiguousarray(blk[k][idx]) for k in ("M", "Md", "G"))
    Cg, J0 = np.ascontiguousarray(blk["C"][idx]), blk["J"][idx]
    with np.errstate(all="ignore"):
        P = M @ np.linalg.solve(Md, G)
        Jc = J0 + P @ Cg
        r = np.linalg.norm((Jc - np.swapaxes(Jc, 1, 2)) / 2, axis=(1, 2))
        fro = np.linalg.norm
        symmetric = jc_symmetric(r, fro(J0, axis=(1, 2)), fro(P, axis=(1, 2)), fro(Cg, axis=(1, 2)))
    return Cg, Jc, r, symmetric


def _find(index: np.ndarray, ix: int) -> int | None:
    k = int(np.searchsorted(index, ix))
    return k if k < len(index) and int(index[k]) == ix else None


def _ordered(
    model: SweepModel, index: np.ndarray, values: Mapping[str, FloatArray], cols: Mapping[str, Column]
) -> list[Column]:
    out = [Column("index", "int", np.asarray(index, dtype=np.int64))]
    header = column_names(model)
    for nm, col in zip(model.names, header[1 : 1 + len(model.names)], strict=True):
        out.append(Column(col, "float", np.asarray(values[nm], dtype=float)))
    N = len(index)
    for nm in header[1 + len(model.names) :]:
        c = cols.get(nm)
        if c is None:  # a figure column not reached (every point failed a model check)
            if nm in ("gains_ok", "corrected"):
                c = Column(nm, "tri", np.full(N, -1, dtype=np.int8))
            elif nm in STR_COLUMNS:
                c = Column(nm, "cat", np.full(N, -1, dtype=np.int16), ())
            else:
                c = Column(nm, "float", np.full(N, np.nan))
        out.append(c)
    return out


def _vector_check(p: CheckPlan, blk: Mapping[str, FloatArray]) -> FloatArray:
    """True where the model check passes."""
    with np.errstate(all="ignore"):
        if p.id == "M_pd":
            return num.positive_definite(blk["M"])
        if p.id == "Md_pd":
            return num.positive_definite(blk["Md_any"])
        if p.id == "Kv_pd":
            return num.positive_definite(blk["Kv_sym"])
        if p.id == "G_rank":
            G = blk["G"]
            return num.matrix_rank(G) == G.shape[2]
        if p.id == "G_perp":
            Gp = blk["Gp"]
            return num.matrix_rank(Gp) == Gp.shape[1]
        if p.id == "equilibrium":
            scale = np.maximum(1.0, num.max_abs(blk["gradV"]))
            v = num.max_abs(blk["eqv"])
            return v <= REL_TOL * scale
        if p.id == "correction":
            # Only an explicit C can fail (check and simulate refuse it); where no minimum-norm
            # C exists the point keeps the paper's design (corrected false), not a failed check.
            N = blk["M"].shape[0] if "M" in blk else next(iter(blk.values())).shape[0]
            if "C" not in blk:
                return np.ones(N, dtype=bool)
            ok = np.zeros(N, dtype=bool)
            good = np.flatnonzero(num.finite_rows(np.concatenate(
                [blk[k].reshape(N, -1) for k in ("M", "Md", "G", "J", "C")], axis=1)))
            if good.size:
                ok[good] = _given_correction(blk, good)[3]
            return ok
        if p.id == "invariant_gradient":
            gz = blk[f"gradz:{p.occurrence}"]
            return (num.max_abs(gz) > REL_TOL) & num.finite_rows(gz[:, 0, :])
    raise AssertionError(p.id)  # pragma: no cover


def linearize_points(
    model: SweepModel,
    blk: Mapping[str, FloatArray],
    alphas: Sequence[FloatArray],
    probe: Mapping[str, FloatArray],
    sel: np.ndarray,
    *,
    C: FloatArray | None = None,
) -> tuple[np.ndarray, FloatArray]:
    """A_cl at the points ``sel`` and its verdict (:func:`idapbc_cli.analysis.numeric.decide`).

    ``C`` (shape (N, m, n), over the whole chunk) is the correction of each point
    (zero where none applies).  Returns the verdict codes (index into
    :data:`LIN_VERDICTS`) and the largest real parts.
    """
    codes, mre, _ = linearize_spectra(model, blk, alphas, probe, sel, C=C)
    return codes, mre


def _law_at(
    model: SweepModel,
    blk: Mapping[str, FloatArray],
    alphas: Sequence[FloatArray],
    probe: Mapping[str, FloatArray],
    sel: np.ndarray,
    C: FloatArray | None,
) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
    """At the points ``sel``: H = sum_i k_i alpha_i at the probe, J2 (None: none) and C (None: none)."""
    H = np.zeros_like(blk["M"][sel])
    for g, a in zip(model.gains, alphas, strict=True):
        H = H + probe[g][sel][:, None, None] * a[sel]
    J2 = np.ascontiguousarray(blk["J2"][sel]) if "J2" in blk else None
    return H, J2, None if C is None else np.ascontiguousarray(C[sel])


def _plant_and_feedback(
    model: SweepModel,
    blk: Mapping[str, FloatArray],
    alphas: Sequence[FloatArray],
    probe: Mapping[str, FloatArray],
    sel: np.ndarray,
    ev: np.ndarray,
    C: FloatArray | None,
) -> tuple[FloatArray, FloatArray]:
    """The plant's time scale and |K| at the points ``sel`` (:mod:`idapbc_cli.analysis.performance`)."""
    M, Md, G, P, Kv = (np.ascontiguousarray(blk[k][sel]) for k in ("M", "Md", "G", "P", "Kv"))
    H, J2, Cs = _law_at(model, blk, alphas, probe, sel, C)
    with np.errstate(all="ignore"):
        T, _ = time_scale(M, P, ev)
        K = qqdot_feedback(feedback_matrix(M, Md, G, H, P, Kv, J2=J2, C=Cs), M)
        K_norm = np.linalg.norm(K, ord=2, axis=(1, 2))
    return T, K_norm


def linearize_spectra(
    model: SweepModel,
    blk: Mapping[str, FloatArray],
    alphas: Sequence[FloatArray],
    probe: Mapping[str, FloatArray],
    sel: np.ndarray,
    *,
    C: FloatArray | None = None,
) -> tuple[np.ndarray, FloatArray, np.ndarray]:
    """:func:`linearize_points` and the eigenvalues, shape ``(len(sel), 2n)``, its verdict came from."""
    M, Md, G, Gp, Jg, Kv = (np.ascontiguousarray(blk[k][sel]) for k in ("M", "Md", "G", "Gp", "Jg", "Kv"))
    H, J2, Cs = _law_at(model, blk, alphas, probe, sel, C)
    A = num.closed_loop_matrix(M, Md, G, Gp, Jg, H, Kv, J2=J2, C=Cs)
    return num.decide_spectra(A, {g: probe[g][sel] for g in model.gains}, Kv)


def model_checks_pass(model: SweepModel, blk: Mapping[str, FloatArray]) -> np.ndarray:
    """Where every model check with a per-point or a fixed outcome passes (spot checks left out).

    The same per-point tests as :func:`evaluate` (``idapbc tune --free`` screens its
    candidates with them; the tuned design is then checked in full).
    """
    N = next(iter(blk.values())).shape[0]
    ok = np.ones(N, dtype=bool)
    for p in model.plans:
        if p.kind is Kind.CONST:
            if p.status is CheckStatus.FAIL:
                ok[:] = False
        elif p.kind is Kind.VECTOR:
            ok &= _vector_check(p, blk)
    return ok
