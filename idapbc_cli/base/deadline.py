"""The deadline of a job: the one wall-clock limit of idapbc.

This module owns the hard deadline of a whole job (the analysis of one file by
``check``, ``validate``, ``table`` or ``report``; the whole work of
``controller``, ``simulate``, ``invariants``, ``sweep`` and ``merge``; one call
of the API) and the names of the steps a job goes through.  The job runs in a
worker process (``fork``: the child inherits the loaded modules, so it starts in
about 10 ms; the files of one command run in turn in one worker,
:func:`run_each`); its result, or the exception it raised, comes back
pickled and is returned, or raised, in the caller exactly as if the job had run
there.  The worker reports each step it enters (:func:`step`) through a pipe.
When the deadline passes, the worker is killed by its pid and the job ends with
:class:`DeadlineExpired`, which the CLI prints as
``FILE: inconclusive: the deadline of 60 s ran out during <step>`` with exit
code 3.  A deadline never turns into a different pass or fail: inside a job no
wall-clock limit chooses between answers (the costly symbolic steps are bounded
by size, :mod:`idapbc_cli.base.exact`), and no signal is used.

Where ``fork`` is not available, or inside a worker already (a job of a job),
or with no deadline (``None`` or ``0``), the job runs in the calling process.
"""

from __future__ import annotations

import os
import pickle
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from .errors import InternalError

T = TypeVar("T")

#: Seconds a job may take by default (the CLI's ``--deadline``, the API's ``deadline=``).
DEFAULT_DEADLINE = 60.0

#: In a worker: the pipe to the parent; None in the main process.
_CHANNEL: list[_Pipe | None] = [None]
#: The step the current process is in (the last name given to :func:`step`).
_STEP: list[str] = ["start"]
#: The facts given to :func:`note` in this process.
_NOTES: dict[str, Any] = {}


class DeadlineExpired(Exception):  # noqa: N818 - it is an outcome, like StopIteration
    """The deadline of a job ran out: the answer is inconclusive (the command line's exit code 3).

    Not an :class:`~idapbc_cli.base.errors.IdapbcError`: the input is not wrong, the
    job was too long for the time it was given.

    Attributes
    ----------
    seconds
        The deadline.
    step
        The step the job was in when it ran out.
    notes
        What the job told with :func:`note` before.
    """

    def __init__(self, seconds: float, step: str, notes: dict[str, Any] | None = None) -> None:
        self.seconds = seconds
        self.step = step
        self.notes = dict(notes or {})
        self.message = f"the deadline of {seconds:g} s ran out during {step}"
        super().__init__(self.message)


def step(name: str) -> None:
    """Enter the step ``name`` (reported as where the job was if its deadline runs out).

    Cheap: one small message on a pipe inside a worker, a list assignment otherwise.
    """
    _STEP[0] = name
    conn = _CHANNEL[0]
    if conn is not None:
        try:
            _send(conn, ("step", name))
        except (OSError, ValueError):  # the parent is gone: nothing to report to
            pass


def note(key: str, value: Any) -> None:
    """Tell the caller a small fact it needs if the deadline runs out (the system's name).

    The parent keeps the last value of each key in :attr:`DeadlineExpired.notes`.
    """
    _NOTES[key] = value
    conn = _CHANNEL[0]
    if conn is not None:
        try:
            _send(conn, ("note", key, value))
        except (OSError, ValueError):
            pass


def current_step() -> str:
    """The step this process is in."""
    return _STEP[0]


def in_worker() -> bool:
    """Whether this process is the worker of a job."""
    return _CHANNEL[0] is not None


def check_deadline(seconds: float | None, what: str = "deadline") -> float | None:
    """Validate a deadline: a positive finite number of seconds, or None / 0 for none.

    Raises
    ------
    UsageError
        Naming ``what`` (``--deadline``, ``deadline=``).
    """
    import math

    from .errors import UsageError

    if seconds is None:
        return None
    if isinstance(seconds, bool) or not isinstance(seconds, int | float) or not math.isfinite(seconds) or seconds < 0:
        raise UsageError(f"{what} {seconds!r}: expected a number of seconds > 0 (0 for no deadline)")
    return None if seconds == 0 else float(seconds)


def _assoc(cls: Any, args: tuple[Any, ...]) -> Any:
    """An ``Add`` or ``Mul`` from its arguments as they were (no re-evaluation)."""
    return cls._from_args(args)


def _power(base: Any, exp: Any) -> Any:
    import sympy as sp

    return sp.Pow(base, exp, evaluate=False)


class _Pickler(pickle.Pickler):
    """Pickles sympy sums, products and powers as they are.

    sympy's own pickling rebuilds them with evaluation, which can change their form
    (``-280*(25*a1 - 27)/81`` comes back as ``280/3 - 7000*a1/81``): the caller must
    get the very expression the job computed, so that the output does not depend on
    whether the job ran in a worker.
    """

    def reducer_override(self, obj: Any) -> Any:
        import sys

        sp = sys.modules.get("sympy")
        if sp is not None:
            if isinstance(obj, sp.Add | sp.Mul):
                return _assoc, (type(obj), obj.args)
            if isinstance(obj, sp.Pow):
                return _power, obj.args
        return NotImplemented


def _dumps(obj: Any) -> bytes:
    import io

    buf = io.BytesIO()
    _Pickler(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(obj)
    return buf.getvalue()


class _Pipe:
    """One end of an ``os.pipe``, carrying whole messages (a 4-byte length, then the bytes).

    What the worker needs of ``multiprocessing.connection.Connection``, without importing
    multiprocessing and its sockets at the start of every command (issue 22, cold start).
    """

    def __init__(self, fd: int) -> None:
        self.fd: int | None = fd

    def _fileno(self) -> int:
        if self.fd is None:
            raise ValueError("the pipe is closed")
        return self.fd

    def send_bytes(self, data: bytes) -> None:
        """Write one message (all of it: a pipe may take fewer bytes per write)."""
        fd = self._fileno()
        view = memoryview(len(data).to_bytes(4, "big") + data)
        while view:
            view = view[os.write(fd, view) :]

    def _read(self, size: int) -> bytes:
        fd = self._fileno()
        parts: list[bytes] = []
        while size:
            chunk = os.read(fd, min(size, 1 << 20))
            if not chunk:
                raise EOFError
            parts.append(chunk)
            size -= len(chunk)
        return b"".join(parts)

    def recv_bytes(self) -> bytes:
        """Read one message; EOFError when the other end is closed."""
        return self._read(int.from_bytes(self._read(4), "big"))

    def poll(self, timeout: float) -> bool:
        """Whether something (a message, or the end of the pipe) can be read within ``timeout`` s."""
        import select

        return bool(select.select([self._fileno()], [], [], max(timeout, 0.0))[0])

    def close(self) -> None:
        """Close this end (again: nothing)."""
        if self.fd is not None:
            fd, self.fd = self.fd, None
            os.close(fd)


class _Worker:
    """A forked child running ``target(*args)``, then ``os._exit`` (0, or 1 after an exception).

    What the job runner needs of ``multiprocessing.Process`` with the ``fork`` start method.
    As there, the child reads nothing from the terminal (stdin is ``/dev/null``), flushes
    its output before it ends, and runs no ``atexit`` handler of the parent.
    """

    def __init__(self, target: Callable[..., None], args: tuple[Any, ...]) -> None:
        self.target, self.args = target, args
        self.pid: int | None = None
        self.exitcode: int | None = None

    def start(self) -> None:
        """Fork; the child runs the target and never returns from here."""
        import sys

        pid = os.fork()
        if pid:
            self.pid = pid
            return
        code = 1
        try:
            if sys.stdin is not None:
                try:
                    sys.stdin.close()
                    sys.stdin = open(os.devnull)  # noqa: SIM115 - the child's stdin for its lifetime
                except (OSError, ValueError):
                    pass
            self.target(*self.args)
            code = 0
        except BaseException:  # noqa: BLE001 - the child must end here, whatever happened
            traceback.print_exc()
        finally:
            for stream in (sys.stdout, sys.stderr):
                try:
                    stream.flush()
                except (OSError, ValueError):
                    pass
            os._exit(code)

    def _reap(self, flags: int) -> None:
        if self.pid is None or self.exitcode is not None:
            return
        pid, status = os.waitpid(self.pid, flags)
        if pid:
            self.exitcode = os.waitstatus_to_exitcode(status)

    def is_alive(self) -> bool:
        """Whether the child is still running."""
        self._reap(os.WNOHANG)
        return self.pid is not None and self.exitcode is None

    def kill(self) -> None:
        """SIGKILL, by the child's pid."""
        import signal

        if self.is_alive():
            assert self.pid is not None
            os.kill(self.pid, signal.SIGKILL)

    def join(self) -> None:
        """Wait for the child to end."""
        self._reap(0)


def _send(conn: _Pipe, msg: tuple[Any, ...]) -> None:
    conn.send_bytes(_dumps(msg))


def _rebuild(cls: type[BaseException], args: tuple[Any, ...], state: dict[str, Any], tb: str) -> BaseException:
    """The exception of the worker, rebuilt in the parent without calling its ``__init__``."""
    exc = cls.__new__(cls)
    exc.args = args
    exc.__dict__.update(state)
    exc.__dict__.setdefault("worker_traceback", tb)
    return exc


def _portable(exc: BaseException) -> tuple[Any, ...]:
    """What the parent needs to raise ``exc`` again: class, args, attributes, traceback text."""
    tb = "".join(traceback.format_exception(exc))
    payload = (type(exc), exc.args, dict(exc.__dict__), tb)
    try:
        _dumps(payload)
    except Exception:  # noqa: BLE001 - an attribute that does not pickle: keep the text
        from .errors import IdapbcError

        if isinstance(exc, IdapbcError):
            state = {"message": exc.message, "position": getattr(exc, "position", None)}
            if hasattr(exc, "_problems"):
                state["_problems"] = list(exc.problems)
            return (type(exc), (exc.message,), state, tb)
        return (InternalError, (f"{type(exc).__name__}: {exc}",), {"message": f"{type(exc).__name__}: {exc}"}, tb)
    return payload


def _work(jobs: Sequence[Callable[[], Any]], start: int, conn: _Pipe) -> None:
    """The body of the worker: run the jobs from ``start`` on, send each result or exception."""
    _CHANNEL[0] = conn
    for i in range(start, len(jobs)):
        _NOTES.clear()
        _STEP[0] = "start"
        _send(conn, ("begin", i))
        try:
            msg: tuple[Any, ...] = ("ok", jobs[i]())
        except BaseException as exc:  # noqa: BLE001 - every outcome goes back to the parent
            msg = ("error", *_portable(exc))
        try:
            data = _dumps(msg)
        except Exception as exc:  # noqa: BLE001 - a result that does not pickle is a bug
            data = _dumps(("error", *_portable(InternalError(f"the result of the job could not be sent back: {exc}"))))
        conn.send_bytes(data)
    conn.close()


def _fork_available() -> bool:
    return hasattr(os, "fork")


@dataclass(frozen=True)
class Outcome(Generic[T]):
    """What one job of :func:`run_each` gave: a value, an exception, or the deadline's end."""

    value: T | None = None
    error: BaseException | None = None

    def get(self) -> T:
        """The value, or raise what the job raised (:class:`DeadlineExpired` at the deadline)."""
        if self.error is not None:
            raise self.error
        return self.value  # type: ignore[return-value]


def run(job: Callable[[], T], deadline: float | None = DEFAULT_DEADLINE) -> T:
    """Run ``job()`` under a hard ``deadline`` (seconds; None or 0: no deadline).

    Parameters
    ----------
    job
        The work, without arguments; its result must pickle.
    deadline
        Seconds of wall-clock time for the whole job.

    Returns
    -------
    The job's result.

    Raises
    ------
    DeadlineExpired
        When the deadline ran out (the worker was killed), naming the step.
    BaseException
        Whatever the job raised, rebuilt in the caller (same class, message,
        position and exit code).
    """
    (outcome,) = run_each([job], deadline)
    return outcome.get()


def run_each(jobs: Sequence[Callable[[], T]], deadline: float | None = DEFAULT_DEADLINE) -> Iterator[Outcome[T]]:
    """Run the ``jobs`` one after the other, each under its own ``deadline``; their outcomes in order.

    One worker runs them all (the modules it imports and the caches it fills serve
    the next job: checking seven files costs one import of cvxpy, not seven).  When
    a job's deadline passes the worker is killed, that job's outcome is
    :class:`DeadlineExpired`, and a new worker goes on with the next job.  An
    exception that is not an ``Exception`` (``KeyboardInterrupt``) is raised here at once.
    """
    if not deadline or in_worker() or not _fork_available():
        for job in jobs:
            _NOTES.clear()
            try:
                value = job()
            except Exception as exc:  # noqa: BLE001 - handed to the caller as the outcome
                yield Outcome(error=exc)
            else:
                yield Outcome(value=value)
        return
    start = 0
    while start < len(jobs):
        for i, outcome in _one_worker(jobs, start, deadline):
            start = i + 1
            yield outcome


def _one_worker(jobs: Sequence[Callable[[], T]], start: int, deadline: float) -> Iterator[tuple[int, Outcome[T]]]:
    """The outcomes of one worker running ``jobs[start:]``, until one runs out of time."""
    import gc
    import sys

    for stream in (sys.stdout, sys.stderr):  # nothing buffered may be written twice
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    r, w = os.pipe()
    receive, send = _Pipe(r), _Pipe(w)
    worker = _Worker(_work, (jobs, start, send))
    # The objects of this process go to the permanent generation for the fork, so that
    # the worker's collector does not visit (and so copy) every page it inherited.
    gc.freeze()
    try:
        worker.start()
    finally:
        gc.unfreeze()
    send.close()
    current, where = start, "start"
    notes: dict[str, Any] = {}
    end = time.monotonic() + deadline
    interrupted = False
    try:
        while True:
            left = end - time.monotonic()
            try:
                if left <= 0 or not receive.poll(left):
                    break
                msg = pickle.loads(receive.recv_bytes())
            except EOFError:
                worker.join()
                if current >= len(jobs):
                    return
                raise InternalError(
                    f"the worker process of the job ended (exit code {worker.exitcode}) without an answer"
                    f" during {where}"
                ) from None
            except KeyboardInterrupt:
                # Ctrl-C reaches the worker too: it ends its job (simulate returns what it has).
                if interrupted:
                    raise
                interrupted = True
                continue
            kind = msg[0]
            if kind == "begin":
                current, where, notes = msg[1], "start", {}
                end = time.monotonic() + deadline
            elif kind == "step":
                where = msg[1]
            elif kind == "note":
                notes[msg[1]] = msg[2]
            elif kind == "ok":
                yield current, Outcome(value=msg[1])
                current += 1
            else:
                exc = _rebuild(*msg[1:])
                if not isinstance(exc, Exception):
                    raise exc
                yield current, Outcome(error=exc)
                current += 1
            if current >= len(jobs):
                # Every job has its outcome: nothing more is waited for.  (Waiting for the
                # worker's end of the pipe under the deadline made a job that had answered
                # a moment before the deadline get a second, expired outcome.)
                return
    finally:
        receive.close()
        if worker.is_alive():
            worker.kill()  # by its pid (SIGKILL); it holds no resource another process needs
        worker.join()
    yield current, Outcome(error=DeadlineExpired(deadline, where, notes))
