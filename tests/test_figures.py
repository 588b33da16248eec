"""Closed-loop figures from spectra (idapbc_cli.analysis.figures), against hand-derived values.

A second-order mode s^2 + 2 zeta w s + w^2 has roots -zeta w +- i w sqrt(1 - zeta^2):
their damping ratio is zeta and their modulus w, whatever zeta and w are.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from idapbc_cli.analysis.figures import spectral_figures


def _pair(zeta: float, w: float) -> list[complex]:
    re, im = -zeta * w, w * math.sqrt(1 - zeta * zeta)
    return [complex(re, im), complex(re, -im)]


@pytest.mark.parametrize("zeta,w", [(0.03, 2.0), (0.5, 0.1), (0.999, 40.0)])
def test_second_order_mode_gives_its_zeta_and_w(zeta: float, w: float) -> None:
    f = spectral_figures(np.array([_pair(zeta, w) + [-50.0, -60.0]]))
    assert f.zeta_min[0] == pytest.approx(zeta, rel=1e-12)
    assert f.omega_at_zeta_min[0] == pytest.approx(w, rel=1e-12)
    assert f.sigma[0] == pytest.approx(zeta * w, rel=1e-12)
    assert f.time_constant[0] == pytest.approx(1 / (zeta * w), rel=1e-12)
    assert f.settling[0] == pytest.approx(4 / (zeta * w), rel=1e-12)


def test_stack_rows_are_independent() -> None:
    ev = np.array([_pair(0.2, 1.0) + [-3.0, -3.0], [-1.0, -2.0, -3.0, -4.0], _pair(0.0, 3.13) + [-1.0, -1.0]])
    f = spectral_figures(ev)
    assert f.zeta_min.tolist() == pytest.approx([0.2, 1.0, 0.0])
    assert f.sigma.tolist() == pytest.approx([0.2, 1.0, 0.0], abs=1e-15)
    # An undamped pair: no decay, infinite time constant, frequency of the swing.
    assert math.isinf(f.time_constant[2]) and f.omega_at_zeta_min[2] == pytest.approx(3.13)


def test_growing_and_zero_modes() -> None:
    f = spectral_figures(np.array([[0.5, -1.0], [0.0, -2.0]]))
    assert f.sigma.tolist() == [-0.5, 0.0]
    assert f.zeta_min.tolist() == [-1.0, 0.0]  # real growing mode: zeta = -1; zero mode: 0
    assert math.isinf(f.settling[0]) and math.isinf(f.settling[1])


def test_precise_max_re_replaces_the_float_one() -> None:
    f = spectral_figures(np.array([[-1e-20 + 1j, -1e-20 - 1j]]), max_re=np.array([2.5e-40]))
    assert f.sigma[0] == -2.5e-40
