"""The linear model of a checked design at ``(q_d, 0)``, in ``(q, qdot)`` coordinates, for python-control.

This module owns :class:`LinearModel`, what ``ip.linearize`` returns: the matrices
check's linearization is made of, in the state ``x = (q - q_d, qdot)`` (the
coordinates a control engineer measures), never computed a second way:

* ``A_cl`` is :func:`idapbc_cli.analysis.closed_loop.cm_linearize` (the one builder
  :func:`idapbc_cli.analysis.acl.assemble`), ``A_open`` is
  :func:`idapbc_cli.analysis.performance.open_loop_matrix` of
  :func:`~idapbc_cli.analysis.performance.plant_stiffness`, ``B = [0; G]`` and ``K``
  is the equivalent linear feedback of check's figures
  (:func:`~idapbc_cli.analysis.performance.feedback_matrix`), all at q_d in
  ``(q, p)`` coordinates (docs/method.md, "Linearized closed loop" and "Closed-loop figures");
* they are then written in ``(q, qdot)``: with ``p = M(q) qdot`` and ``qdot = 0`` at
  the equilibrium, ``dp = M(q_d) dqdot``, so ``T = blkdiag(I, M(q_d))`` maps
  ``(dq, dqdot)`` to ``(dq, dp)`` and ``A -> T^-1 A T``, ``B -> T^-1 B``, ``K -> K T``
  (``K T = [K_q, K_p M]``, :func:`~idapbc_cli.analysis.performance.qqdot_feedback`).
  ``A_cl = A_open - B K`` holds in both coordinates wherever the matching
  conditions hold; ``residual`` says how closely it does.

With the optional ``control`` package (``pip install 'idapbc[control]'``),
:attr:`LinearModel.closed_loop`, :attr:`~LinearModel.open_loop` and
:attr:`~LinearModel.loop` are ``control.StateSpace`` objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..base import present
from ..base.errors import IdapbcError, MissingPackageError
from ..base.reprs import short_repr

__all__ = ["STATE_ORDER", "LinearModel", "NotLinearizable", "linear_model", "to_qqdot"]

#: The state of every matrix of a :class:`LinearModel`.
STATE_ORDER = "(q - q_d, qdot)"


class NotLinearizable(IdapbcError):
    """The design has no linearization at q_d (check found none: a failed model check, no gain, free parameters)."""


def _frozen(X: Any) -> np.ndarray:
    A = np.array(X, dtype=float)
    A.setflags(write=False)
    return A


def to_qqdot(M: np.ndarray, A: np.ndarray, B: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(T^-1 A T, T^-1 B, K T)`` with ``T = blkdiag(I, M)``: ``(q, p)`` coordinates to ``(q, qdot)``."""
    n = M.shape[0]
    T = np.eye(2 * n)
    T[n:, n:] = M
    Tinv = np.eye(2 * n)
    Tinv[n:, n:] = np.linalg.inv(M)
    A_x = Tinv @ A @ T
    # q' = M^-1 p is qdot' s definition: the top block row is exactly [0, I] (M^-1 M would round)
    A_x[:n, :n], A_x[:n, n:] = A[:n, :n], np.eye(n)
    return A_x, Tinv @ B, K @ T


@dataclass(frozen=True, eq=False)
class LinearModel:
    """A design linearized at ``(q_d, 0)``: ``x' = A_cl x`` with ``x = (q - q_d, qdot)``.

    Attributes
    ----------
    system, path
        The system's name and file.
    coordinates
        The names of q; ``states`` names the entries of x (``q`` then ``q_dot``).
    gains, Kv, corrected
        Where it was linearized: the gains (given, the file's, or check's probe),
        the damping gain, and whether the law is the corrected ``u - C (q - q_d)``.
    A_cl, A_open, B, K
        numpy arrays (read-only), state order :data:`STATE_ORDER`: the closed loop
        (2n x 2n), the open loop (2n x 2n), the input matrix (2n x m) and the
        equivalent feedback ``u ~ u* - K x`` (m x 2n).
    u_star
        The equilibrium input.
    eigenvalues, verdict, max_real_part
        check's (50-digit) spectrum and verdict of the linearization.
    modes
        The named undamped modes when it is marginal (:mod:`idapbc_cli.analysis.modes`).
    residual
        ``|A_cl - (A_open - B K)|_F / max(1, |A_cl|_F)``: near 1e-16 when the matching
        conditions hold.
    """

    system: str
    path: str
    coordinates: tuple[str, ...]
    gains: dict[str, float]
    Kv: tuple[tuple[float, ...], ...]
    corrected: bool
    A_cl: np.ndarray
    A_open: np.ndarray
    B: np.ndarray
    K: np.ndarray
    u_star: tuple[float, ...]
    eigenvalues: tuple[complex, ...]
    verdict: str
    max_real_part: float
    modes: tuple[Any, ...] = ()
    residual: float = 0.0
    state_order: str = field(default=STATE_ORDER)

    @property
    def states(self) -> tuple[str, ...]:
        """The names of the state's entries: the coordinates, then ``<coordinate>_dot``."""
        return (*self.coordinates, *(f"{c}_dot" for c in self.coordinates))

    @property
    def inputs(self) -> tuple[str, ...]:
        """``u1``, ..., ``um``."""
        return tuple(f"u{i + 1}" for i in range(self.B.shape[1]))

    def __repr__(self) -> str:
        return short_repr("LinearModel", [
            ("verdict", self.verdict), ("max_re", self.max_real_part), ("n_states", self.A_cl.shape[0]),
            ("m", self.B.shape[1]), ("corrected", self.corrected or None), ("gains", self.gains),
            ("state", self.state_order),
        ], lead=self.system)

    def __str__(self) -> str:
        return present.text(self)

    def _repr_markdown_(self) -> str:
        return present.markdown(self)

    def _state_space(self, A: np.ndarray, C: np.ndarray, outputs: tuple[str, ...]) -> Any:
        try:
            import control
        except ImportError:
            raise MissingPackageError(
                "the StateSpace objects of ip.linearize need the python-control package, which is not"
                " installed: pip install 'idapbc[control]' (or pip install control)"
            ) from None
        D = np.zeros((C.shape[0], self.B.shape[1]))
        return control.ss(
            np.array(A), np.array(self.B), C, D, states=list(self.states), inputs=list(self.inputs),
            outputs=list(outputs), name=self.system,
        )

    @property
    def closed_loop(self) -> Any:
        """``control.StateSpace(A_cl, B, I, 0)``: the closed loop with an input added to u, the state as output."""
        return self._state_space(self.A_cl, np.eye(self.A_cl.shape[0]), self.states)

    @property
    def open_loop(self) -> Any:
        """``control.StateSpace(A_open, B, I, 0)``: the plant at q_d (for ``control.lqr(A_open, B, Q, R)``, ...)."""
        return self._state_space(self.A_open, np.eye(self.A_open.shape[0]), self.states)

    @property
    def loop(self) -> Any:
        """``control.StateSpace(A_open, B, K, 0)``: the loop broken at the plant input, ``L(s) = K (sI - A_open)^-1 B``.

        Its gain and phase margins (``control.margin(model.loop)``, m = 1) are those of
        the equivalent linear feedback at q_d.
        """
        return self._state_space(self.A_open, np.array(self.K), tuple(f"Kx{i + 1}" for i in range(self.K.shape[0])))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (matrices as nested lists)."""
        return {
            "system": self.system, "file": self.path, "state_order": self.state_order, "states": list(self.states),
            "gains": dict(self.gains), "Kv": [list(r) for r in self.Kv], "corrected": self.corrected,
            "A_cl": self.A_cl.tolist(), "A_open": self.A_open.tolist(), "B": self.B.tolist(), "K": self.K.tolist(),
            "u_star": list(self.u_star), "eigenvalues": [[z.real, z.imag] for z in self.eigenvalues],
            "verdict": self.verdict, "max_real_part": self.max_real_part,
            "marginal_modes": [m.as_dict() for m in self.modes], "residual": self.residual,
        }  # fmt: skip


def linear_model(system: Any, result: Any) -> LinearModel:
    """The :class:`LinearModel` of a check result's judged design.

    Parameters
    ----------
    system
        The built system the check ran on (with the Kv it judged).
    result
        Its :class:`~idapbc_cli.analysis.check.CheckResult`; the judged design is the
        corrected one when a correction was judged, else the paper's.

    Raises
    ------
    NotLinearizable
        When the judged design has no linearization or no figures (they need G^T G
        invertible at q_d), with check's reason.
    """
    from ..base.exact import to_numpy
    from .closed_loop import cm_linearize
    from .performance import open_loop_matrix, plant_stiffness

    judged = result.correction.result if result.correction is not None and result.correction.result is not None else result
    lin = judged.linearization
    cm = judged.matrices
    if lin is None or lin.performance is None or cm is None:
        raise NotLinearizable(f"{result.path}: no linearization at q_d to return: {result.reason}")
    Kv = np.array(lin.Kv, dtype=float)
    A_qp = cm_linearize(cm, lin.gains, Kv)
    M = to_numpy(cm.M)
    n, m = M.shape[0], to_numpy(cm.G).shape[1]
    P = np.asarray(to_numpy(plant_stiffness(system)), dtype=float)
    A_open_qp = open_loop_matrix(M[None], P[None])[0]
    B_qp = np.vstack([np.zeros((n, m)), to_numpy(cm.G)])
    K_qp = np.array(lin.performance.feedback.K_qp, dtype=float)
    A_cl, B, K = to_qqdot(M, A_qp, B_qp, K_qp)
    A_open = to_qqdot(M, A_open_qp, B_qp, K_qp)[0]
    residual = float(np.linalg.norm(A_cl - (A_open - B @ K)) / max(1.0, float(np.linalg.norm(A_cl))))
    return LinearModel(
        system=result.system, path=result.path, coordinates=tuple(str(c) for c in system.q), gains=dict(lin.gains),
        Kv=tuple(tuple(float(x) for x in r) for r in lin.Kv), corrected=cm.C is not None,
        A_cl=_frozen(A_cl), A_open=_frozen(A_open), B=_frozen(B), K=_frozen(K),
        u_star=tuple(lin.performance.feedback.u_star), eigenvalues=tuple(lin.eigenvalues),
        verdict=lin.verdict.value, max_real_part=lin.max_real_part, modes=tuple(lin.modes), residual=residual,
    )  # fmt: skip
