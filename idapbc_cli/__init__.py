"""idapbc: IDA-PBC gain synthesis with the homogeneous potential-energy PDE solution.

The Python API (``import idapbc_cli as ip``): :func:`ip.load <idapbc_cli.api.load>`,
:func:`ip.check <idapbc_cli.api.check>`, :func:`ip.sweep <idapbc_cli.api.sweep>`,
:func:`ip.controller <idapbc_cli.controller.controller>` and ``ip.System.from_sympy``.  They are imported on first use (module ``__getattr__``),
so that ``import idapbc_cli`` stays cheap for the command line.

``ip.check``, ``ip.sweep`` and ``ip.controller`` are the API functions although
:mod:`idapbc_cli.check`, :mod:`idapbc_cli.sweep` and :mod:`idapbc_cli.controller`
are also submodules:
importing a submodule sets the attribute of that name on its package, so the
package's class makes ``check`` and ``sweep`` properties that the import system
cannot overwrite.  Import those submodules by their full name
(``from idapbc_cli.sweep import run_sweep`` or
``importlib.import_module("idapbc_cli.sweep")``), never as
``from idapbc_cli import sweep``.
"""

from __future__ import annotations

import sys
import types
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

__all__ = [
    "CheckResult", "DeadlineExpired", "IdapbcError", "InternalError", "System", "check", "controller", "load", "sweep",
]

if TYPE_CHECKING:
    from .api import check, load, sweep
    from .check import CheckResult
    from .controller import controller
    from .deadline import DeadlineExpired
    from .errors import IdapbcError, InternalError
    from .model import System

_LAZY = {
    "load": ("api", "load"),
    "System": ("model", "System"),
    "CheckResult": ("check", "CheckResult"),
    "DeadlineExpired": ("deadline", "DeadlineExpired"),
    "IdapbcError": ("errors", "IdapbcError"),
    "InternalError": ("errors", "InternalError"),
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


class _Package(types.ModuleType):
    """The class of this package's module object: ``check`` is always the API function."""

    @property
    def check(self) -> Any:
        """:func:`idapbc_cli.api.check`."""
        from .api import check

        return check

    @check.setter
    def check(self, value: Any) -> None:
        # The import system records the submodule idapbc_cli.check here; it stays in
        # sys.modules, and the package attribute keeps naming the API function.
        pass

    @property
    def sweep(self) -> Any:
        """:func:`idapbc_cli.api.sweep`."""
        from .api import sweep

        return sweep

    @sweep.setter
    def sweep(self, value: Any) -> None:
        # As for check: the submodule idapbc_cli.sweep stays in sys.modules only.
        pass


    @property
    def controller(self) -> Any:
        """:func:`idapbc_cli.controller.controller`."""
        from .controller import controller

        return controller

    @controller.setter
    def controller(self, value: Any) -> None:
        # As for check: the submodule idapbc_cli.controller stays in sys.modules only.
        pass


sys.modules[__name__].__class__ = _Package
