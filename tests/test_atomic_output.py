"""writers.atomic_output, the one writer of output files (-o, --junit, invariants -o).

The cases are the ones a user meets: a new file's permission bits, a device or
a pipe such as /dev/stdout (written into, never renamed over), and an error that
names the option the user gave.  A symbolic link (its target replaced, its mode
kept) is tested through ``invariants -o`` in test_invariants.py.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from idapbc_cli.base.errors import UsageError
from idapbc_cli.sweeps.writers import atomic_output


def test_a_new_file_gets_the_umask_mode(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        with atomic_output(tmp_path / "new.txt") as fh:
            fh.write("x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "new.txt").stat().st_mode) == 0o640


def test_a_device_is_written_into_not_replaced() -> None:
    with atomic_output(Path("/dev/null")) as fh:
        fh.write("discarded")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_dev_stdout_on_a_pipe_reaches_the_pipe() -> None:
    # /dev/stdout resolves to /proc/self/fd/1 -> 'pipe:[N]', which is no path: the
    # stream must be opened through the link, not through its resolved name.
    code = (
        "from pathlib import Path\n"
        "from idapbc_cli.sweeps.writers import atomic_output\n"
        "with atomic_output(Path('/dev/stdout')) as fh:\n"
        "    fh.write('through the pipe\\n')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    assert res.stdout == "through the pipe\n"


def test_errors_name_the_option(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"^--junit .*/nope/j.xml: cannot write in .*/nope: No such file or directory$"):
        with atomic_output(tmp_path / "nope" / "j.xml", option="--junit") as fh:
            fh.write("x")
    with pytest.raises(UsageError, match=r"^-o .*: cannot write: Is a directory$"):
        with atomic_output(tmp_path) as fh:
            fh.write("x")
