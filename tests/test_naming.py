"""Messages name what the user gave: the API's keyword for ``ip.*``, the option for ``idapbc``.

The analysis is shared by the command line and the Python API (base/naming.py).  Each
case below makes the same mistake both ways: the API's message names the keyword or
the grid entry (and no ``--option``, which a notebook user never typed), and the
command's stderr line is the one it always printed, option included.  Before, the
API's messages named the command line's options (``ip.load(set=...)`` said ``--set``,
a grid text said ``--grid``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

import idapbc_cli as ip
from idapbc_cli.base.errors import IdapbcError
from idapbc_cli.base.naming import API, CLI
from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
P = str(ROOT / "systems" / "pendubot.yaml")
#: The parameters of pendubot.yaml, in the file's order (read off the file).
PARAMS = "c1, c2, c3, c4, c5, g, a1, b1, X0, lam, s, eu, em, ep, delta1, delta2, delta4"
SORTED = ", ".join(sorted(PARAMS.split(", ")))

CASES: list[tuple[str, Callable[[], Any], list[str], str, str]] = [
    (
        "load: unknown override",
        lambda: ip.load(P, set={"zz": 1}),
        ["check", P, "--set", "zz=1"],
        f"set zz: unknown parameter 'zz' (parameters: {PARAMS})",
        f"--set zz: unknown parameter 'zz' (parameters: {PARAMS})",
    ),
    (
        "load: override not a number",
        lambda: ip.load(P, set={"X0": "nan"}),
        ["check", P, "--set", "X0=nan"],
        "<set X0>:1:1: parameter 'X0': unknown name 'nan'; declared names: c1, c2, c3, c4, c5, g, a1, b1, ...",
        "<--set X0>:1:1: parameter 'X0': unknown name 'nan'; declared names: c1, c2, c3, c4, c5, g, a1, b1, ...",
    ),
    (
        "sweep: malformed grid entry",
        lambda: ip.sweep(P, ["k=1:2"]),
        ["sweep", P, "--grid", "k=1:2"],
        "grid 'k=1:2': expected NAME=START:STOP:NUM or NAME=START:STOP:NUM:log",
        "--grid 'k=1:2': expected NAME=START:STOP:NUM or NAME=START:STOP:NUM:log",
    ),
    (
        "sweep: swept and fixed",
        lambda: ip.sweep(ip.load(P, set={"X0": 27}), {"X0": [1.0, 2.0]}),
        ["sweep", P, "--set", "X0=27", "--grid", "X0=1:2:2"],
        "grid X0: 'X0' is both swept and fixed by set",
        "--grid X0: 'X0' is both swept and fixed by --set",
    ),
    (
        "sweep: Kv without the linearization",
        lambda: ip.sweep(P, {"Kv": [1.0, 2.0]}),
        ["sweep", P, "--grid", "Kv=1:2:2"],
        "grid Kv: Kv enters only the linearized closed loop: add linearize=True",
        "--grid Kv: Kv enters only the linearized closed loop: add --linearize (linearize=True)",
    ),
    (
        "sweep: a parameter swept under a box",
        lambda: ip.sweep(P, {"X0": [27.0]}, perturb=["c1=-10%:+10%"]),
        ["sweep", P, "--grid", "X0=27:27:1", "--perturb", "c1=-10%:+10%"],
        "perturb/actuator_gain: only gains may be swept (X0 is a parameter; the law is compiled once from the file's values)",
        "sweep --perturb/--actuator-gain: only gains may be swept (X0 is a parameter; the law is compiled once from the file's values)",
    ),
    (
        "sweep: an input the system lacks",
        lambda: ip.sweep(P, {"k": [1000.0]}, actuator_gain={3: (0.8, 1.2)}),
        ["sweep", P, "--grid", "k=1000:1000:1", "--actuator-gain", "3=0.8:1.2"],
        "actuator_gain: input 3 does not exist (the system has 1)",
        "--actuator-gain: input 3 does not exist (the system has 1)",
    ),
    (
        # 20000 x 10000 = 2e8 points > 1e8 (sweeps/points.py MAX_POINTS); ip.sweep raised a MemoryError making the mesh
        "sweep: a grid product too large (grid texts)",
        lambda: ip.sweep(P, ["k=1:2:20000", "X0=1:2:10000"]),
        ["sweep", P, "--grid", "k=1:2:20000", "--grid", "X0=1:2:10000"],
        "grid k (20000 values), X0 (10000 values): the product has 2e+08 points; at most 1e+08 are accepted",
        "--grid k=...:20000 --grid X0=...:10000: the product has 2e+08 points; at most 1e+08 are accepted",
    ),
    (
        "sweep: a grid product too large (a mapping)",
        lambda: ip.sweep(P, {"k": [1.0] * 20000, "X0": [27.0] * 10000}),
        ["sweep", P, "--grid", "k=1:2:20000", "--grid", "X0=1:2:10000"],
        "grid k (20000 values), X0 (10000 values): the product has 2e+08 points; at most 1e+08 are accepted",
        "--grid k=...:20000 --grid X0=...:10000: the product has 2e+08 points; at most 1e+08 are accepted",
    ),
    (
        "check: unknown override",
        lambda: ip.check(P, set={"zz": 1}),
        ["check", P, "--set", "zz=1"],
        f"set zz: unknown parameter 'zz' (parameters: {PARAMS})",
        f"--set zz: unknown parameter 'zz' (parameters: {PARAMS})",
    ),
    (
        "linearize: unknown override",
        lambda: ip.linearize(P, set={"zz": 1}),
        ["check", P, "--set", "zz=1"],
        f"set zz: unknown parameter 'zz' (parameters: {PARAMS})",
        f"--set zz: unknown parameter 'zz' (parameters: {PARAMS})",
    ),
    (
        "simulate: free parameters",
        lambda: ip.simulate(ip.load(P, set={"a1": None})),
        ["simulate", P, "--set", "a1=null"],
        f"{P}: cannot simulate with free parameters a1: give values with ip.load(..., set=...)",
        f"{P}: cannot simulate with free parameters a1: give values with --set",
    ),
    (
        "simulate: an unknown gain",
        lambda: ip.simulate(P, gains={"zz": 1}),
        ["simulate", P, "--gain", "zz=1"],
        "gains zz: unknown gain 'zz' (gains of pendubot: k)",
        "--gain zz: unknown gain 'zz' (gains of pendubot: k)",
    ),
    (
        "region: free parameters",
        lambda: ip.region(ip.load(P, set={"a1": None})),
        ["region", P, "--set", "a1=null"],
        f"{P}: cannot map with free parameters a1: give values with ip.load(..., set=...)",
        f"{P}: cannot map with free parameters a1: give values with --set",
    ),
    (
        "region: an unknown gain",
        lambda: ip.region(P, gains={"zz": 1}),
        ["region", P, "--gain", "zz=1"],
        "gains zz: unknown gain 'zz' (gains of pendubot: k)",
        "--gain zz: unknown gain 'zz' (gains of pendubot: k)",
    ),
    (
        "check: a box without the linearization",
        lambda: ip.check(P, theorem_only=True, perturb=["c1=-10%:+10%"]),
        ["check", P, "--theorem-only", "--perturb", "c1=-10%:+10%"],
        "perturb/actuator_gain judge the linearized closed loop: not with theorem_only or linearize=False",
        "--perturb/--actuator-gain judge the linearized closed loop: not with --theorem-only",
    ),
    (
        "check: an input the system lacks",
        lambda: ip.check(P, actuator_gain={3: (0.8, 1.2)}),
        ["check", P, "--actuator-gain", "3=0.8:1.2"],
        "actuator_gain: input 3 does not exist (the system has 1)",
        "--actuator-gain: input 3 does not exist (the system has 1)",
    ),
    (
        "check: an unknown parameter in the box",
        lambda: ip.check(P, perturb=["zz=-10%:+10%"]),
        ["check", P, "--perturb", "zz=-10%:+10%"],
        f"perturb zz: unknown parameter 'zz' (parameters: {SORTED})",
        f"--perturb zz: unknown parameter 'zz' (parameters: {SORTED})",
    ),
    (
        "check: a parameter given twice in the box",
        lambda: ip.check(P, perturb=["c1=-10%:+10%", "c1=-5%:+5%"]),
        ["check", P, "--perturb", "c1=-10%:+10%", "--perturb", "c1=-5%:+5%"],
        "perturb c1: given twice",
        "--perturb c1: given twice",
    ),
    (
        "tune: margin out of range",
        lambda: ip.tune(P, margin=100.0),
        ["tune", P, "--margin", "100"],
        "margin=100.0: expected a number in [0, 10]",
        "--margin 100.0: expected a number in [0, 10]",
    ),
    (
        "tune: Kv range upside down",
        lambda: ip.tune(P, kv_min=10.0, kv_max=1.0),
        ["tune", P, "--kv-min", "10", "--kv-max", "1"],
        "kv_min=10.0 must be below kv_max=1.0",
        "--kv-min 10.0 must be below --kv-max 1.0",
    ),
    (
        "tune: a box with the damping objective",
        lambda: ip.tune(P, perturb=["c1=-10%:+10%"], objective="damping"),
        ["tune", P, "--perturb", "c1=-10%:+10%", "--objective", "damping"],
        "perturb / actuator_gain tune the worst-case decay rate: use objective=decay",
        "--perturb / --actuator-gain tune the worst-case decay rate: use --objective decay",
    ),
    (
        "tune: searched and fixed",
        lambda: ip.tune(ip.load(P, set={"X0": 27}), free={"X0": (1.0, 2.0)}),
        ["tune", P, "--set", "X0=27", "--free", "X0=1:2"],
        "free X0: 'X0' is also fixed by set",
        "--free X0: 'X0' is also fixed by --set",
    ),
    (
        "controller: free parameters",
        lambda: ip.controller(ip.load(P, set={"a1": None})),
        ["controller", P, "--set", "a1=null"],
        f"{P}: cannot export with free parameters a1: give values with ip.load(..., set=...)",
        f"{P}: cannot export with free parameters a1: give values with --set",
    ),
    (
        "controller: a name that is no identifier",
        lambda: ip.controller(ip.load(P), name="1x"),
        ["controller", P, "--name", "1x"],
        "name='1x': expected an identifier such as pendubot (letters, digits, _)",
        "--name '1x': expected an identifier such as pendubot (letters, digits, _)",
    ),
]


@pytest.mark.parametrize(("call", "args", "api_message", "cli_line"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_the_api_names_its_keyword_and_the_cli_its_option(
    call: Callable[[], Any], args: list[str], api_message: str, cli_line: str
) -> None:
    with pytest.raises(IdapbcError) as exc:
        call()
    text = "\n".join(p.format() for p in exc.value.problems)
    assert text == api_message
    assert "--" not in text
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output
    assert result.stderr.splitlines() == [cli_line]


def test_the_naming_rule() -> None:
    """An option is ``--`` and the keyword with ``-`` for ``_`` (``gains`` is ``--gain``)."""
    assert [CLI(k) for k in ("k_max", "set", "gains", "actuator_gain")] == ["--k-max", "--set", "--gain", "--actuator-gain"]
    assert [API(k) for k in ("k_max", "set", "gains")] == ["k_max", "set", "gains"]
    assert (CLI.value("k_max", 2), API.value("k_max", 2)) == ("--k-max 2", "k_max=2")
