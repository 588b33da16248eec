"""Tests of ``idapbc tune --effort-max`` / ``ip.tune(effort_max=...)``: a bound on the effort.

The effort is the peak |u - u*| per unit initial offset of the linearized closed loop
(idapbc_cli/analysis/effort.py, the figure check prints).  The tuned design's figure is
recomputed here by a second route that uses no package code: the written file is read by
tests/oracle.py, which writes the law (3) minus C (q - q_d) and the plant (1) with sympy;
A_cl is the central-difference Jacobian of the closed plant at (q_d, 0), K minus that of
the law, and the response e^{A_cl t} x_i from each unit offset is sampled with scipy's expm
on a grid eight times finer than the package's, over 10 time constants.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import oracle
import pytest
import sympy as sp
import yaml
from scipy.linalg import expm
from typer.testing import CliRunner

from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
WHEEL = SYSTEMS / "inertia_wheel.yaml"
FAST = ("--maxiter", "40")  # the same small search for every run compared here


def run(*args: object) -> tuple[int, str, str]:
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r.exit_code, r.stdout, r.stderr


def _independent_effort(path: Path) -> tuple[float, float]:
    """(peak |u - u*| per unit offset, largest over inputs and coordinates; sigma) of the file's
    corrected linearized loop, by the oracle's law and plant and scipy's expm."""
    doc = yaml.safe_load(path.read_text())
    gains = {str(k): sp.Rational(str(v)) for k, v in doc["gains"].items()}
    Kv = sp.Matrix([[sp.Rational(str(x)) for x in row] for row in doc["Kv"]])
    C = oracle.correction(oracle.build(path)).C  # the file says correction: min-norm
    u = oracle.law(path, gains, C, Kv)
    pf = oracle.plant_field(path)
    n = pf.n
    xd = np.concatenate([pf.qd, np.zeros(n)])
    h = 1e-6

    def closed(x: np.ndarray) -> np.ndarray:
        return pf.rhs(x, np.asarray(u(x[:n], x[n:]), float).ravel())

    A = np.zeros((2 * n, 2 * n))
    K = np.zeros((pf.m, 2 * n))
    for j in range(2 * n):
        e = np.zeros(2 * n)
        e[j] = h
        A[:, j] = (closed(xd + e) - closed(xd - e)) / (2 * h)
        K[:, j] = -(np.asarray(u((xd + e)[:n], (xd + e)[n:]), float).ravel()
                    - np.asarray(u((xd - e)[:n], (xd - e)[n:]), float).ravel()) / (2 * h)
    ev = np.linalg.eigvals(A)
    sigma = float(-ev.real.max())
    assert sigma > 0
    T = 10.0 / sigma
    dt = min(T / 2048, 1.0 / (128 * float(np.abs(ev).max())))
    step = expm(A * dt)
    X = np.zeros((2 * n, n))
    X[:n, :] = np.eye(n)  # starts (e_i, 0): an offset of coordinate i, at rest
    peak = np.abs(K @ X).max()
    for _ in range(int(np.ceil(T / dt))):
        X = step @ X
        peak = max(peak, float(np.abs(K @ X).max()))
    return peak, sigma


def test_a_bound_below_the_unconstrained_effort_is_held_at_a_lower_decay_rate(tmp_path: Path) -> None:
    free = tmp_path / "free.yaml"
    code, text, err = run("tune", WHEEL, "--correct", *FAST, "-o", free, "--json")
    assert code == 0, err
    unconstrained = json.loads(text)
    e_free, s_free = _independent_effort(free)
    assert unconstrained["tuned"]["effort"] == pytest.approx(e_free, rel=1e-3)
    assert unconstrained["effort_max"] is None and unconstrained["verification"]["effort_within"] is None
    bound = 25.0
    assert bound < e_free  # the bound is active: the unconstrained design breaks it
    out = tmp_path / "bounded.yaml"
    code, text, err = run("tune", WHEEL, "--correct", *FAST, "--effort-max", bound, "-o", out, "--json")
    assert code == 0, err
    doc = json.loads(text)
    assert doc["status"] == "tuned" and doc["effort_max"] == bound
    effort, sigma = _independent_effort(out)
    assert effort <= bound * (1 + 1e-6)  # held, by the second route (finite differences ~1e-9)
    assert doc["verification"]["effort"] == pytest.approx(effort, rel=1e-3)
    assert doc["verification"]["effort_within"] is True
    assert doc["tuned"]["effort"] == doc["verification"]["effort"]
    assert sigma == pytest.approx(doc["tuned"]["sigma"], rel=1e-6)
    assert sigma < s_free * (1 - 1e-3)  # the bound costs decay rate
    assert doc["start"]["effort"] > bound  # the starting design breaks it too
    code, text, err = run("tune", WHEEL, "--correct", *FAST, "--effort-max", bound)
    assert "bounds: k in" in text and "; effort <= 25" in text
    assert ": bound held" in text and "peak |u - u*|/offset" in text


def test_an_unreachable_bound_is_an_honest_not_found(tmp_path: Path) -> None:
    """No law can hold the wheel's pendulum with a peak input below m3 = 10 per rad of q1.

    By hand, from the file (M = diag(I1, I2), V = m3 (cos q1 - 1), G = [-1, 1]^T): the
    pendulum's row of the linearized plant is I1 q1'' = m3 q1 - u, free of q2.  Started at
    q1 = a > 0 at rest, a law with |u(t)| <= c m3 a for all t, c < 1, gives
    q1'' >= m3 (q1 - c a) / I1 > 0 as long as q1 >= a, so q1 grows and never returns: every
    decaying loop has a peak |u| of at least m3 a, an effort of at least 10 per rad.
    """
    out = tmp_path / "never.yaml"
    code, text, err = run("tune", WHEEL, "--correct", *FAST, "--effort-max", "9", "-o", out, "--json")
    assert code == 1
    doc = json.loads(text)
    assert doc["status"] == "not-found" and doc["tuned"] is None and doc["effort_max"] == 9
    assert doc["message"].startswith("no candidate within the bounds meets --effort-max 9: the best found needs")
    least = float(doc["message"].split("peak |u - u*| of ")[1].split()[0])
    assert least >= 10 * (1 - 5e-4)  # the hand bound, less the figure's sampling error
    assert "not written" in err and not out.exists()
    assert doc["verification"]["effort_within"] is None


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf"])
def test_effort_max_must_be_a_positive_finite_number(value: str) -> None:
    code, out, err = run("tune", WHEEL, "--correct", f"--effort-max={value}")
    assert code == 2 and out == ""
    assert err.strip().splitlines()[-1] == f"--effort-max {float(value)}: expected a positive finite number"


def test_api_names_its_keyword() -> None:
    import idapbc_cli as ip

    with pytest.raises(ip.IdapbcError, match=r"^effort_max=-1: expected a positive finite number$"):
        ip.tune(str(WHEEL), correct=True, effort_max=-1)
    with pytest.raises(ip.IdapbcError, match=r"^effort_max=x: expected a positive finite number$"):
        ip.tune(str(WHEEL), correct=True, effort_max="x")  # type: ignore[arg-type]


def test_the_same_call_gives_the_same_bytes(tmp_path: Path) -> None:
    outs, docs = [], []
    for i in range(2):
        out = tmp_path / f"run{i}.yaml"
        code, text, err = run("tune", WHEEL, "--correct", *FAST, "--effort-max", "26", "-o", out, "--json")
        assert code == 0, err
        outs.append(out.read_bytes())
        doc = json.loads(text)
        doc.pop("seconds")  # the one value that is wall-clock time (reported, never used)
        docs.append(json.dumps(doc, sort_keys=True))
    assert outs[0] == outs[1]
    assert docs[0] == docs[1]
