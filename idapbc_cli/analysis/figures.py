"""Performance figures of a linearized closed loop, from its eigenvalues.

This module owns the figures that say how *usable* a hurwitz linearization is,
as opposed to whether it is hurwitz (that is :mod:`idapbc_cli.analysis.verdict`'s
decision, left unchanged):

- the decay rate ``sigma = -max Re(lambda)``;
- the time constant ``1 / sigma`` and the 2% settling estimate ``4 / sigma``;
- the smallest damping ratio ``zeta_min = min(-Re(lambda) / |lambda|)`` over the
  modes, with the natural frequency ``|lambda|`` of that mode.

Every function works on a stack of spectra, shape ``(N, 2n)``, so that one check
(``N = 1``), a sweep and a population of tuning candidates share one rule
(docs/method.md, "Closed-loop figures").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SpectralFigures", "spectral_figures"]

# |lambda| below this (relative to the spectrum's largest modulus, or absolute 1e-300)
# is a zero eigenvalue: its damping ratio is 0 (an undamped, marginal mode).
_ZERO_REL = 1e-12


@dataclass(frozen=True)
class SpectralFigures:
    """Figures of a stack of spectra, each an array of shape ``(N,)``.

    Attributes
    ----------
    sigma
        Decay rate ``-max Re(lambda)``; negative where a mode grows.
    time_constant
        ``1 / sigma`` where ``sigma > 0``, else ``inf``.
    settling
        The 2% settling estimate ``4 / sigma`` where ``sigma > 0``, else ``inf``.
    zeta_min
        The smallest damping ratio ``-Re(lambda) / |lambda|`` over the modes
        (1 for a stable real mode, 0 for an undamped or zero mode, negative for
        a growing one).
    omega_at_zeta_min
        The natural frequency ``|lambda|`` of the mode that has ``zeta_min``
        (the first one in eigenvalue order where several tie).
    """

    sigma: np.ndarray
    time_constant: np.ndarray
    settling: np.ndarray
    zeta_min: np.ndarray
    omega_at_zeta_min: np.ndarray


def spectral_figures(eigenvalues: np.ndarray, max_re: np.ndarray | None = None) -> SpectralFigures:
    """Decay rate, time constant, settling estimate and smallest damping ratio.

    Parameters
    ----------
    eigenvalues : numpy.ndarray, complex, shape (N, k) or (k,)
        The spectra of N linearizations.
    max_re : numpy.ndarray, shape (N,), optional
        The largest real part where a more precise value is known (the
        50-digit re-decision of :func:`idapbc_cli.analysis.numeric.decide`); it replaces
        the float one for ``sigma``.

    Returns
    -------
    SpectralFigures
        Arrays of shape ``(N,)``.

    Examples
    --------
    >>> f = spectral_figures(np.array([[-1 + 10j, -1 - 10j, -4.0]]))
    >>> float(f.sigma[0]), round(float(f.zeta_min[0]), 6), round(float(f.omega_at_zeta_min[0]), 6)
    (1.0, 0.099504, 10.049876)
    """
    ev = np.atleast_2d(np.asarray(eigenvalues, dtype=complex))
    re = ev.real
    mod = np.abs(ev)
    scale = np.maximum(np.max(mod, axis=1, keepdims=True), 1e-300)
    zero = mod <= _ZERO_REL * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = np.where(zero, 0.0, -re / np.where(zero, 1.0, mod))
    idx = np.argmin(zeta, axis=1)
    rows = np.arange(ev.shape[0])
    zeta_min = zeta[rows, idx] + 0.0  # + 0.0: no -0.0 for an undamped mode
    omega = mod[rows, idx]
    mre = np.max(re, axis=1) if max_re is None else np.asarray(max_re, dtype=float).reshape(-1)
    sigma = -mre + 0.0  # a zero largest real part is a zero decay rate, not -0.0
    pos = sigma > 0
    with np.errstate(divide="ignore"):
        tau = np.where(pos, 1.0 / np.where(pos, sigma, 1.0), np.inf)
    return SpectralFigures(
        sigma=sigma,
        time_constant=tau,
        settling=4.0 * tau,
        zeta_min=zeta_min,
        omega_at_zeta_min=omega,
    )
