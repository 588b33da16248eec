"""The one verdict rule of ``check`` and ``sweep``: facts in, verdict and reason code out.

This module owns the decision tree that turns the findings at a point (model
checks, feasibility of condition (8), the given gains, the linearization and
whether eta is exact) into a verdict and one reason code (docs/method.md,
"When Theorem 1 does not hold" and "Linearized closed loop").  It works on
arrays, so that ``sweep`` decides a whole chunk at once and ``check`` one point
(arrays of length 1).  The sentences users read are made from the codes by
:func:`idapbc_cli.output.render.reason_text`.

Rules, in order:

1. a failed model check: fail, ``model`` (shown as ``model:<id>``);
2. symbolic mode: ``undecided`` (inconclusive), ``symbolic-feasible``
   (inconclusive: free parameters) or ``infeasible`` (fail);
3. no gain satisfies (8): fail, ``infeasible``;
4. given gains that violate (8): fail, ``gains-violate``;
5. feasibility unknown (no verified LMI answer) and no given gains that satisfy
   (8): inconclusive, ``lmi-inconclusive``; given gains that satisfy (8) settle it;
6. ``theorem_only``: pass, ``theorem-only``; no linearization: ``theorem-1``
   (pass) when eta is exact, else ``not-sufficient`` (inconclusive);
7. the linearization: ``hurwitz`` (pass), ``marginal-exact`` (pass: eta exact
   and the kinetic PDE (4) shown to hold, so Theorem 1 applies),
   ``marginal-kinetic`` (inconclusive: eta exact but (4) not shown to hold, so
   Theorem 1's H_d + eta is not a Lyapunov function of this closed loop and the
   linearization alone cannot decide a marginal case), ``marginal``
   (inconclusive: eta not exact), ``unstable`` (fail).

Finally, a model check that stayed *undecided* never lets a point pass: the
verdict becomes inconclusive with ``model-undecided`` (as ``validate`` exits 3).

The corrected law (``check --correct``, ``sweep --correct``) goes through the
same rule with beta_C for beta and the skew part of J_C for that of J, and
``G C`` in A_cl.  Where no C makes J_C symmetric (n - m > 1 and
``Jg M^-1 M_d G_perp^T`` not symmetric) there is no corrected law: both keep
the paper's design, its figures and its verdict, and say that no C exists
(docs/method.md, "The exactness correction").
"""

from __future__ import annotations

from enum import IntEnum, StrEnum

import numpy as np

__all__ = ["LIN_CODES", "REASONS", "Outcome", "Reason", "decide"]


class Outcome(IntEnum):
    """Verdict codes of :func:`decide` (index into ``writers.VERDICTS``)."""

    PASS = 0
    FAIL = 1
    INCONCLUSIVE = 2


class Reason(StrEnum):
    """Reason codes; ``MODEL`` and ``MODEL_UNDECIDED`` are shown with the check id."""

    INFEASIBLE = "infeasible"
    LMI_INCONCLUSIVE = "lmi-inconclusive"
    GAINS_VIOLATE = "gains-violate"
    HURWITZ = "hurwitz"
    MARGINAL_EXACT = "marginal-exact"
    MARGINAL = "marginal"
    UNSTABLE = "unstable"
    THEOREM_1 = "theorem-1"
    NOT_SUFFICIENT = "not-sufficient"
    THEOREM_ONLY = "theorem-only"
    UNDECIDED = "undecided"
    SYMBOLIC_FEASIBLE = "symbolic-feasible"
    MODEL = "model"
    MODEL_UNDECIDED = "model-undecided"
    #: No longer given: the corrected law is judged by this same rule, so its reason is one
    #: of the others (docs/method.md, "The exactness correction").  Kept so that the other
    #: codes and the sweep's reason categories keep their indices.
    CORRECTED = "corrected"
    #: The deadline of the job ran out (:mod:`idapbc_cli.base.deadline`): nothing is decided.
    OUT_OF_TIME = "out-of-time"
    MARGINAL_KINETIC = "marginal-kinetic"


#: Every reason, in code order (the sweep's first nine keep their historical order).
REASONS: tuple[Reason, ...] = tuple(Reason)
#: Linearization codes accepted by :func:`decide`: -1 not run, then these.
LIN_CODES = ("hurwitz", "marginal", "unstable")

_R = {r: np.int16(k) for k, r in enumerate(REASONS)}


def decide(
    *,
    model_failed: np.ndarray,
    feasible: np.ndarray,
    skew: np.ndarray,
    linearization: np.ndarray | None = None,
    gains_ok: np.ndarray | None = None,
    model_undecided: np.ndarray | None = None,
    kinetic: np.ndarray | None = None,
    theorem_only: bool = False,
    symbolic: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Verdict and reason code of each point.

    Parameters
    ----------
    model_failed : bool array, shape (N,)
        A model check failed (or a value is not finite).
    feasible : int array, shape (N,)
        Some gains satisfy (8): 1 yes, 0 no, -1 unknown (no verified answer;
        in symbolic mode: undecided signs).
    skew : bool array, shape (N,)
        The skew part of J is not zero (eta is not exact).
    linearization : int array, shape (N,), optional
        -1 not run, else the index into :data:`LIN_CODES`; None: never run.
    gains_ok : int array, shape (N,), optional
        Given gains: 1 they satisfy (8), 0 they violate it, -1 undecided; None
        when no gains are given.
    model_undecided : bool array, shape (N,), optional
        Some model check is undecided (never a pass).
    kinetic : bool array, shape (N,), optional
        The kinetic PDE (4) is shown to hold (check ``kinetic_pde`` passed);
        None: shown nowhere.  A marginal linearization passes by Theorem 1 only
        where it holds (docs/method.md, "Verdict").
    theorem_only
        Judge by condition (8) alone, as the paper does.
    symbolic
        Free parameters are left as symbols (no linearization).

    Returns
    -------
    verdict : numpy.ndarray of int8
        :class:`Outcome` codes.
    reason : numpy.ndarray of int16
        Index into :data:`REASONS`.
    """
    failed = np.asarray(model_failed, dtype=bool)
    N = failed.shape[0]
    feas = np.asarray(feasible)
    verdict = np.full(N, -1, dtype=np.int8)
    reason = np.full(N, -1, dtype=np.int16)
    open_ = np.ones(N, dtype=bool)

    def put(mask: np.ndarray, v: Outcome, r: Reason) -> None:
        sel = open_ & mask
        verdict[sel] = v
        reason[sel] = _R[r]
        open_[sel] = False

    put(failed, Outcome.FAIL, Reason.MODEL)
    if symbolic:
        put(feas < 0, Outcome.INCONCLUSIVE, Reason.UNDECIDED)
        put(feas > 0, Outcome.INCONCLUSIVE, Reason.SYMBOLIC_FEASIBLE)
        put(np.ones(N, dtype=bool), Outcome.FAIL, Reason.INFEASIBLE)
        return verdict, reason
    put(feas == 0, Outcome.FAIL, Reason.INFEASIBLE)
    ok = np.zeros(N, dtype=bool) if gains_ok is None else np.asarray(gains_ok) == 1
    if gains_ok is not None:
        put(np.asarray(gains_ok) == 0, Outcome.FAIL, Reason.GAINS_VIOLATE)
    put((feas < 0) & ~ok, Outcome.INCONCLUSIVE, Reason.LMI_INCONCLUSIVE)
    sk = np.asarray(skew, dtype=bool)
    if theorem_only:
        put(np.ones(N, dtype=bool), Outcome.PASS, Reason.THEOREM_ONLY)
    else:
        lin = np.full(N, -1) if linearization is None else np.asarray(linearization)
        none = lin < 0
        put(none & ~sk, Outcome.PASS, Reason.THEOREM_1)
        put(none & sk, Outcome.INCONCLUSIVE, Reason.NOT_SUFFICIENT)
        put(lin == 0, Outcome.PASS, Reason.HURWITZ)
        put(lin == 2, Outcome.FAIL, Reason.UNSTABLE)
        kin = np.zeros(N, dtype=bool) if kinetic is None else np.asarray(kinetic, dtype=bool)
        put((lin == 1) & ~sk & kin, Outcome.PASS, Reason.MARGINAL_EXACT)
        put((lin == 1) & ~sk, Outcome.INCONCLUSIVE, Reason.MARGINAL_KINETIC)
        put((lin == 1) & sk, Outcome.INCONCLUSIVE, Reason.MARGINAL)
    if model_undecided is not None:
        demote = (verdict == Outcome.PASS) & np.asarray(model_undecided, dtype=bool)
        verdict[demote] = Outcome.INCONCLUSIVE
        reason[demote] = _R[Reason.MODEL_UNDECIDED]
    return verdict, reason
