"""The undamped modes of a marginal linearization, named: frequency, coordinates, reach of Kv.

This module owns (docs/method.md, "Marginal modes"): for each eigenvalue of A_cl
on the imaginary axis (``|Re| <= zero_tol``, the tolerance of
:func:`idapbc_cli.analysis.closed_loop.assess`; one of each conjugate pair, Im >= 0),

* its **frequency** ``omega = Im(lambda)`` (rad/s; 0 for a zero eigenvalue);
* its **shape**: the q-part ``v_q`` of the eigenvector ``v = (v_q, v_p)`` of A_cl in
  ``(q, p)`` coordinates, turned so that its largest component is real and
  positive and divided by it (each entry in [-1, 1]), and the **coordinates** it
  moves: those with ``|shape| >= DOMINANT`` (largest first);
* whether the damping injection **reaches** it.  Kv enters A_cl only as
  ``-[0; G] Kv [0, G^T M_d^-1]`` (the lower-right block), so a change dKv changes
  A_cl by ``-B_p dKv C_y`` with ``C_y = [0, G^T M_d^-1]``, the passive output
  ``y = G^T M_d^-1 p`` that the damping feeds back.  When ``C_y v = 0`` the
  eigenvector stays an eigenvector, with the same eigenvalue, for *every* Kv: no
  damping gain can move the mode.  ``coupling = |G^T M_d^-1 v_p| / (|G^T M_d^-1|_2 |v_p|)``
  (in [0, 1]; 0 when ``v_p = 0``, a static mode, and below 64 eps, the rounding of
  the float eigenvector) measures it, and the mode is reached when ``coupling > REACH_TOL``.

The eigenvector is the right singular vector of the smallest singular value of
``A_cl - lambda I`` (float A_cl, the 50-digit lambda), so a repeated eigenvalue
gives one of its vectors (``multiplicity`` says how many times lambda occurs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.reprs import short_repr

__all__ = ["DOMINANT", "REACH_TOL", "MarginalMode", "marginal_modes"]

#: A coordinate is moved by a mode when its normalised shape entry is at least this.
DOMINANT = 0.1
#: The mode is reached by Kv when the coupling of its eigenvector is above this.
REACH_TOL = 1e-8
#: A coupling below this is the rounding of the float eigenvector (64 eps) and is reported as 0.
_NOISE = 64 * float(np.finfo(float).eps)


@dataclass(frozen=True)
class MarginalMode:
    """One undamped mode of a marginal linearization (see the module docstring).

    Attributes
    ----------
    eigenvalue
        ``lambda`` (its real part inside the zero band; Im >= 0).
    frequency
        ``Im(lambda)``, rad/s.
    multiplicity
        How many eigenvalues of A_cl equal lambda within the zero band.
    names
        Every coordinate, in the order of q.
    shape
        The normalised q-part of the eigenvector, one entry per coordinate of ``names``.
    coordinates
        The coordinates with ``|shape| >= DOMINANT``, largest first.
    coupling
        ``|G^T M_d^-1 v_p| / (|G^T M_d^-1|_2 |v_p|)``.
    reached
        ``coupling > REACH_TOL``: the damping injection acts on the mode.
    """

    eigenvalue: complex
    frequency: float
    multiplicity: int
    names: tuple[str, ...]
    shape: tuple[float, ...]
    coordinates: tuple[str, ...]
    coupling: float
    reached: bool

    def __repr__(self) -> str:
        return short_repr("MarginalMode", [
            ("frequency", self.frequency), ("coordinates", list(self.coordinates)), ("reached", self.reached),
        ])

    def describe(self) -> str:
        """``0 +- 3.132i (3.132 rad/s), moves z; Kv cannot reach it (G^T M_d^-1 v_p = 0)``."""
        from ..base.fmt import num

        w = num(self.frequency, 4)
        ev = "0" if self.frequency == 0 else f"0 +- {w}i"
        rep = f" (x{self.multiplicity})" if self.multiplicity > 1 else ""
        moves = ", ".join(
            f"{c} ({num(self.shape_of(c), 3)})" if len(self.coordinates) > 1 else c for c in self.coordinates
        )
        reach = (
            f"Kv reaches it (coupling {num(self.coupling, 3)})" if self.reached
            else "Kv cannot reach it (G^T M_d^-1 v_p = 0: no damping gain moves it)"
        )
        return f"{ev}{rep} ({w} rad/s), moves {moves}; {reach}"

    def shape_of(self, coordinate: str) -> float:
        """The shape entry of ``coordinate``."""
        return self.shape[self.names.index(coordinate)]

    def as_dict(self) -> dict[str, Any]:
        """JSON form ``{eigenvalue: [re, im], frequency, multiplicity, shape, coordinates, coupling, reached}``."""
        return {
            "eigenvalue": [self.eigenvalue.real, self.eigenvalue.imag],
            "frequency": self.frequency,
            "multiplicity": self.multiplicity,
            "shape": list(self.shape),
            "coordinates": list(self.coordinates),
            "coupling": self.coupling,
            "reached": self.reached,
        }


def marginal_modes(
    A_cl: np.ndarray,
    eigenvalues: Sequence[complex],
    zero_tol: float,
    Md: np.ndarray,
    G: np.ndarray,
    coordinates: Sequence[str],
) -> tuple[MarginalMode, ...]:
    """The modes of ``A_cl`` (``(q, p)`` coordinates) whose eigenvalues lie on the imaginary axis.

    Parameters
    ----------
    A_cl : numpy.ndarray, shape (2n, 2n)
        The float linearization (:func:`idapbc_cli.analysis.closed_loop.cm_linearize`).
    eigenvalues
        Its (50-digit) spectrum.
    zero_tol
        ``|Re| <= zero_tol`` counts as zero (the tolerance of the verdict).
    Md : numpy.ndarray, shape (n, n)
    G : numpy.ndarray, shape (n, m)
        At q_d.
    coordinates
        The names of q.

    Returns
    -------
    tuple of MarginalMode
        In order of increasing frequency (empty when no eigenvalue is on the axis).
    """
    A = np.asarray(A_cl, dtype=float)
    n = A.shape[0] // 2
    on_axis = [complex(z) for z in eigenvalues if abs(complex(z).real) <= zero_tol]
    scale = max(1.0, float(np.linalg.norm(A)))
    distinct: list[tuple[complex, int]] = []
    for z in sorted(on_axis, key=lambda z: (abs(z.imag), -z.imag)):
        if z.imag < -zero_tol:
            continue  # the conjugate of one kept
        w = complex(0.0, abs(z.imag)) if abs(z.imag) > zero_tol else 0j
        for i, (u, k) in enumerate(distinct):
            if abs(u - w) <= 1e-9 * scale:
                distinct[i] = (u, k + 1)
                break
        else:
            distinct.append((w, 1))
    Y = np.asarray(G, dtype=float).T @ np.linalg.inv(np.asarray(Md, dtype=float))
    ynorm = float(np.linalg.norm(Y, 2))
    out = []
    for lam, mult in distinct:
        _, _, Vh = np.linalg.svd(A - lam * np.eye(2 * n))
        v = Vh[-1].conj()
        vq, vp = v[:n], v[n:]
        big = int(np.argmax(np.abs(vq)))
        shape = (vq / vq[big]).real if abs(vq[big]) > 0 else np.zeros(n)
        shape = np.clip(np.where(np.abs(shape) < 1e-12, 0.0, shape), -1.0, 1.0) + 0.0
        order = sorted(range(n), key=lambda i: (-abs(shape[i]), i))
        named = tuple(coordinates[i] for i in order if abs(shape[i]) >= DOMINANT)
        pnorm = float(np.linalg.norm(vp))
        coupling = 0.0
        if pnorm > 1e-12 * float(np.linalg.norm(v)) and ynorm > 0:
            coupling = float(np.linalg.norm(Y @ vp)) / (ynorm * pnorm)
        coupling = min(1.0, coupling) if math.isfinite(coupling) else 0.0
        if coupling < _NOISE:  # the rounding of the eigenvector, not a coupling
            coupling = 0.0
        out.append(MarginalMode(
            eigenvalue=lam, frequency=float(lam.imag), multiplicity=mult, names=tuple(coordinates),
            shape=tuple(float(x) for x in shape), coordinates=named, coupling=coupling,
            reached=coupling > REACH_TOL,
        ))  # fmt: skip
    return tuple(out)
