"""Load the controller's exports in tests: the Python module imported, the C file compiled.

One place for the compiler flags and for how an export is loaded, shared by
tests/test_controller.py, tests/test_controller_qdot.py and tests/test_domain.py.
"""

from __future__ import annotations

import ctypes
import importlib.util
import shutil
import subprocess
from pathlib import Path
from types import ModuleType

from idapbc_cli.design.controller import ControllerCode

#: The C compiler, or None (the C tests skip then).
CC = shutil.which("cc") or shutil.which("gcc")
#: Strict C99: an export that warns fails the tests.
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror"]


def import_python(code: ControllerCode, tmp: Path, stem: str) -> ModuleType:
    """Write the Python export to ``tmp/stem.py`` and import it."""
    path = tmp / f"{stem}.py"
    path.write_text(code.source)
    spec = importlib.util.spec_from_file_location(stem, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def build_c(code: ControllerCode, tmp: Path) -> ctypes.CDLL:
    """Compile the C export (and its header) into a shared library and load it.

    The header's declarations are also checked against the definitions, in one
    translation unit that includes both.
    """
    assert CC is not None and code.header is not None
    src = tmp / f"{code.name}.c"
    src.write_text(code.source)
    (tmp / f"{code.name}.h").write_text(code.header)
    lib = tmp / f"lib{code.name}.so"
    res = subprocess.run([CC, *CFLAGS, "-O2", "-shared", "-fPIC", "-o", str(lib), str(src), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    driver = tmp / "driver.c"
    driver.write_text(f'#include "{code.name}.h"\n#include "{code.name}.c"\nint main(void) {{ return 0; }}\n')
    res = subprocess.run([CC, *CFLAGS, "-fsyntax-only", str(driver)], capture_output=True, text=True, cwd=tmp)
    assert res.returncode == 0, res.stderr
    return ctypes.CDLL(str(lib))
