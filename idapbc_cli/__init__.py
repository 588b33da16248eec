"""idapbc: IDA-PBC gain synthesis with the homogeneous potential-energy PDE solution.

The Python API (``import idapbc_cli as ip``): :func:`ip.load <idapbc_cli.api.load>`,
:func:`ip.check <idapbc_cli.api.check>`, :func:`ip.sweep <idapbc_cli.api.sweep>`,
:func:`ip.tune <idapbc_cli.api.tune>`, :func:`ip.linearize <idapbc_cli.api.linearize>`,
:func:`ip.simulate <idapbc_cli.api.simulate>`, :func:`ip.region <idapbc_cli.api.region>`,
:func:`ip.controller <idapbc_cli.design.controller.controller>` and ``ip.System.from_sympy``;
the types of their results (``ip.CheckResult``, ``ip.SweepResult``, ``ip.TuneResult``,
``ip.LinearModel``, ``ip.Simulation``, ``ip.RegionResult``, ``ip.ControllerCode``) and
errors (``ip.IdapbcError``, ``ip.UsageError``, ``ip.NotLinearizable``, ...) for ``isinstance``.
They are imported on first use (module ``__getattr__``), so that ``import idapbc_cli``
stays cheap for the command line.

The package is layered; each folder is a layer and imports only go down
(``make test`` checks it, see ``[tool.importlinter]`` in pyproject.toml)::

    cli, api      the command line and the Python API
    output        renderers (text, markdown, JSON, JUnit), the report, the schemas
    design        the controller export, the invariants, the tuner
    sweeps        grids, preparation, vectorized evaluation, writers, merge
    analysis      condition (8), cases, LMI, the float core, the verdict, the correction,
                  the model checks, the closed loop, check, simulation
    model         the system file, expressions, the System, gains, from_sympy
    base          errors, the deadline, exact-arithmetic primitives, formatting

No module of the package shares its name with an API function, so
``import idapbc_cli.analysis.check`` gives the module and ``ip.check`` the function.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

__all__ = [
    "CheckResult", "ControllerCode", "DeadlineExpired", "IdapbcError", "InternalError", "LinearModel",
    "NotLinearizable", "RegionResult", "Simulation", "SweepResult", "System", "TuneResult", "UsageError",
    "check", "controller", "linearize", "load", "region", "simulate", "sweep", "tune",
]

if TYPE_CHECKING:
    from .analysis.check import CheckResult
    from .analysis.linear import LinearModel, NotLinearizable
    from .analysis.region import RegionResult
    from .api import check, linearize, load, region, simulate, sweep, tune
    from .base.deadline import DeadlineExpired
    from .base.errors import IdapbcError, InternalError, UsageError
    from .design.controller import ControllerCode, controller
    from .design.runs import Simulation
    from .design.tune import TuneResult
    from .model.system import System
    from .sweeps.result import SweepResult

_LAZY = {
    "load": ("api", "load"),
    "check": ("api", "check"),
    "sweep": ("api", "sweep"),
    "tune": ("api", "tune"),
    "linearize": ("api", "linearize"),
    "simulate": ("api", "simulate"),
    "region": ("api", "region"),
    "TuneResult": ("design.tune", "TuneResult"),
    "controller": ("design.controller", "controller"),
    "System": ("model.system", "System"),
    "CheckResult": ("analysis.check", "CheckResult"),
    "LinearModel": ("analysis.linear", "LinearModel"),
    "NotLinearizable": ("analysis.linear", "NotLinearizable"),
    "RegionResult": ("analysis.region", "RegionResult"),
    "Simulation": ("design.runs", "Simulation"),
    "ControllerCode": ("design.controller", "ControllerCode"),
    "DeadlineExpired": ("base.deadline", "DeadlineExpired"),
    "IdapbcError": ("base.errors", "IdapbcError"),
    "InternalError": ("base.errors", "InternalError"),
    "UsageError": ("base.errors", "UsageError"),
    "SweepResult": ("sweeps.result", "SweepResult"),
}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'idapbc_cli' has no attribute {name!r}")
    from importlib import import_module

    module, attr = _LAZY[name]
    value = getattr(import_module(f".{module}", __name__), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
