"""The command line: parse arguments, call one core function, render its result.

Every error a user can cause is an :class:`~idapbc_cli.base.errors.IdapbcError`; it
is caught in one place (:func:`_guard`) and printed as ``FILE:LINE:COL: message``
lines on stderr with exit code 2.  Exit codes: 0 pass, 1 a check failed,
2 invalid input or usage, 3 inconclusive, 4 internal error (a bug: two methods
disagree, or an unexpected exception), printed as ``internal error: ... please
report``.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable, Generator, Iterator
from contextlib import closing, contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer

from . import __version__
from .base.errors import IdapbcError, InternalError, display_path
from .output.exit_codes import (
    FAIL,
    INTERNAL,
    INTERRUPTED,
    check_exit_code,
    exit_code,
    table_exit_code,
    worst,
)

if TYPE_CHECKING:
    from .output.junit import Invalid

T = TypeVar("T")

app = typer.Typer(
    name="idapbc",
    help=(
        "Gain synthesis for IDA-PBC potential-energy shaping with the homogeneous PDE solution"
        " (Harandi & Taghirad): condition (8), cases A1/A2/A3, bound (15), LMI gains, and the"
        " closed-loop check Theorem 1 leaves out.\n\nExit codes: 0 pass, 1 a check failed,"
        " 2 invalid input, 3 inconclusive."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

def _terminal_text(text: str) -> str:
    """``text`` with lone surrogates (file names that are not UTF-8) shown as ``\\xNN``,
    as :func:`~idapbc_cli.base.errors.display_path` shows them: any output encoding holds it."""
    return _SURROGATE.sub(lambda m: display_path(m[0]), text)


_SURROGATE = re.compile("[\ud800-\udfff]")


def _err(text: str) -> None:
    sys.stderr.write(_terminal_text(text.rstrip("\n")) + "\n")


def _color() -> bool:
    import os

    return sys.stdout.isatty() and "NO_COLOR" not in os.environ


def _out(text: str) -> None:
    text = _terminal_text(text)
    sys.stdout.write(text if text.endswith("\n") else text + "\n")


def report_error(exc: IdapbcError) -> None:
    """Print every located problem of an error as ``FILE:LINE:COL: message``."""
    for p in exc.problems:
        _err(p.format())


def internal_error_text(exc: BaseException) -> str:
    """The one line printed for a bug (exit code 4)."""
    what = exc.message if isinstance(exc, InternalError) else f"{type(exc).__name__}: {exc}"
    return f"idapbc: internal error: {what} (please report it; set IDAPBC_DEBUG=1 to see the traceback)"


@contextmanager
def _guard() -> Iterator[None]:
    try:
        yield
    except IdapbcError as exc:
        report_error(exc)
        raise typer.Exit(exit_code(exc)) from None
    except InternalError as exc:
        _internal(exc)
    except KeyboardInterrupt:
        _err("interrupted")
        raise typer.Exit(INTERRUPTED) from None


def _internal(exc: InternalError) -> None:
    import os

    if os.environ.get("IDAPBC_DEBUG"):
        raise exc
    _err(internal_error_text(exc))
    raise typer.Exit(exit_code(exc)) from None


def _attempt(fn: Callable[[], T]) -> T | IdapbcError:
    try:
        return fn()
    except IdapbcError as exc:
        return exc
    except InternalError as exc:
        _internal(exc)
        raise  # pragma: no cover - _internal always raises


def _version(value: bool) -> None:
    if value:
        _out(f"idapbc {__version__}")
        raise typer.Exit(0)


@app.callback()
def main_callback(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit."),
    ] = False,
) -> None:
    """IDA-PBC gain synthesis from system files."""


FilesArg = Annotated[list[Path], typer.Argument(help="System files (YAML).", show_default=False)]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON on stdout.")]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a parameter: NAME=VALUE (repeatable; VALUE is an expression or null)."),
]
GainOpt = Annotated[
    list[str] | None, typer.Option("--gain", help="Gain value to check: NAME=VALUE (repeatable).")
]
DeadlineOpt = Annotated[
    float,
    typer.Option(
        "--deadline",
        help="Seconds the job may take (check, validate, table: each file; report: each file's share;"
        " the other commands: the whole command). Past it the answer is inconclusive (exit 3), naming"
        " the step it was in. 0: no deadline.",
    ),
]
KvOpt = Annotated[
    str | None,
    typer.Option(
        "--kv",
        help="Damping gain Kv instead of the file's: a number (Kv = KV * I) or the rows of Kv, entries split"
        " by ',' and rows by ';' (e.g. '2,0;0,3'); symmetric positive definite.",
    ),
]
SlowOpt = Annotated[
    float,
    typer.Option(
        "--slow-decay-factor",
        help="Warn slow-decay when the time constant 1/sigma exceeds this many plant time scales"
        " (1/|fastest open-loop eigenvalue| at q_d).",
    ),
]
DampingOpt = Annotated[
    float, typer.Option("--min-damping", help="Warn low-damping when the smallest damping ratio zeta_min is below this.")
]
JunitOpt = Annotated[
    Path | None,
    typer.Option("--junit", help="Also write JUnit XML here (one test case per file; see docs/ci.md)."),
]


def _write_junit(path: Path | None, text: Callable[[], str]) -> None:
    """Write the JUnit XML ``text()`` to ``path`` (atomically) when ``--junit`` was given."""
    if path is None:
        return
    from .sweeps.writers import atomic_output

    with _guard(), atomic_output(path, option="--junit") as fh:
        fh.write(text())


def _stdout_for_worker() -> object:
    """Where a worker writes what goes to stdout: None (the inherited stdout itself) when it
    is a file descriptor, so that a large sweep streams; else a buffer the parent prints
    (a test's captured stdout lives in this process only)."""
    import io

    try:
        sys.stdout.fileno()
    except (OSError, ValueError, AttributeError):
        return io.StringIO()
    return None


def _seconds(deadline: float) -> float | None:
    """The ``--deadline`` value checked (None: no deadline).

    Every command that does work calls it after its imports, so it also ends the
    start-up (:func:`_imports_done`).
    """
    from .base.deadline import check_deadline

    _imports_done()
    with _guard():
        return check_deadline(deadline, "--deadline")


#: Whether :func:`main` turned the cyclic garbage collector off for the imports.
_STARTUP_GC: list[bool] = [False]


def _imports_done() -> None:
    """Turn the garbage collector back on, the imported modules out of its reach.

    :func:`main` turns it off for the start-up: importing sympy, numpy and the CLI
    stack builds some 10^5 objects and no garbage, and every collection walked them
    again (about a tenth of a cold one-gain check's time; issue 22, cold start).  They
    live as long as the process, so :func:`gc.freeze` moves them out of the collector's
    generations; what the command then allocates is collected as usual.
    """
    import gc

    if _STARTUP_GC[0]:
        _STARTUP_GC[0] = False
        gc.freeze()
        gc.enable()


def _job(job: Callable[[], T], deadline: float | None, label: object) -> T:
    """``job()`` under the deadline (:mod:`idapbc_cli.base.deadline`).

    When the deadline runs out: ``LABEL: inconclusive: the deadline of S s ran out during
    STEP`` on stderr and exit 3.  The job's exceptions are raised here as they were there.
    """
    from .base.deadline import DeadlineExpired, run

    try:
        return run(job, deadline)
    except DeadlineExpired as exc:
        _err(f"{label}: inconclusive: {exc.message}")
        raise typer.Exit(exit_code(exc)) from None


def _checked_files(paths: list[Path], opts: object, deadline: float | None) -> Generator[Callable[[], Any], None, None]:
    """``check`` of each file under its own deadline, in order (:func:`idapbc_cli.base.deadline.run_each`).

    Yields a function per file that returns its result or raises its input error; when
    the file's deadline ran out it prints ``FILE: inconclusive: ...`` and returns an
    inconclusive result (exit 3).
    """
    from .analysis.check import CheckOptions, check_system, identity_of, load_system, out_of_time
    from .base.deadline import DeadlineExpired, note, run_each

    assert isinstance(opts, CheckOptions)
    if not opts.theorem_only:
        # The result holds a Linearization: its module is imported here, before the worker
        # forks, so that the worker inherits it and this process does not import it a
        # second time to unpickle the result (issue 22, cold start).
        from .analysis import closed_loop  # noqa: F401

    def job(path: Path) -> object:
        system = load_system(path, opts.set)
        note("system", (system.spec.path, system.name, system.n, system.m, system.gain_names))
        return check_system(system, opts)

    def answer(path: Path, outcome: Any) -> Callable[[], Any]:
        def get() -> Any:
            try:
                return outcome.get()
            except DeadlineExpired as exc:
                _err(f"{path}: inconclusive: {exc.message}")
                where, name, n, m, gains = exc.notes.get("system") or identity_of(path)
                return out_of_time(where, name, n, m, gains, exc.message)

        return get

    jobs = [lambda p=p: job(p) for p in paths]
    for path, outcome in zip(paths, run_each(jobs, deadline), strict=True):
        yield answer(path, outcome)


@contextmanager
def _junit_on_error(path: Path | None, name: str, text: Callable[[Invalid], str]) -> Iterator[None]:
    """On invalid input in the body, write ``text(the problems)`` to ``--junit`` and re-raise."""
    try:
        yield
    except IdapbcError as exc:
        if path is not None:
            from .output.junit import invalid
            from .sweeps.writers import atomic_output

            with atomic_output(path, option="--junit") as fh:
                fh.write(text(invalid(name, exc)))
        raise


@app.command()
def validate(
    files: FilesArg, json_out: JsonOpt = False, set_: SetOpt = None, junit: JunitOpt = None, deadline: DeadlineOpt = 60.0
) -> None:
    """Run the model checks on system files.

    Checks: dimensions, symmetry, M_pd, Md_pd, Kv_pd, G_rank, G_perp, equilibrium, pde,
    invariant_gradient, pde_full (with Vdn), kinetic_pde and correction (with a correction: key).
    """
    from .analysis.check import load_system
    from .analysis.model_checks import Check, CheckStatus, run_checks
    from .base.deadline import DeadlineExpired, note, run_each
    from .model.gains import parse_assignments as parse_gain_args
    from .output.junit import Validated, invalid, validate_junit
    from .output.render import error_dict, to_json, validate_dict, validate_text

    seconds = _seconds(deadline)
    with _guard():
        overrides = parse_gain_args(set_ or [], "--set")
    codes: list[int] = []
    docs: list[dict[str, object]] = []
    found: list[Validated | Invalid] = []

    def job(f: Path) -> tuple[str, list[Check]]:
        system = load_system(f, overrides)
        note("name", system.name)
        return system.name, run_checks(system)

    outcomes = run_each([lambda f=f: job(f) for f in files], seconds)  # type: ignore[misc]
    for f, outcome in zip(files, outcomes, strict=True):
        try:
            res = _attempt(outcome.get)
        except DeadlineExpired as exc:
            _err(f"{f}: inconclusive: {exc.message}")
            res = (exc.notes.get("name", f.stem), [Check("deadline", CheckStatus.UNDECIDED, exc.message)])
        if isinstance(res, IdapbcError):
            report_error(res)
            found.append(invalid(str(f), res))
            docs.append(error_dict("idapbc.validate/1", str(f), res))
            codes.append(exit_code(res))
            continue
        name, checks = res
        found.append(Validated(name, str(f), tuple(checks)))
        codes.append(exit_code(checks))
        if json_out:
            docs.append(validate_dict(name, str(f), checks))
        else:
            _out(validate_text(name, str(f), checks, color=_color()))
    if json_out:
        _out(to_json(docs[0] if len(docs) == 1 else docs))
    _write_junit(junit, lambda: validate_junit(found))
    raise typer.Exit(worst(codes))


@app.command()
def check(
    files: FilesArg,
    json_out: JsonOpt = False,
    set_: SetOpt = None,
    gain: GainOpt = None,
    lmi: Annotated[bool, typer.Option("--lmi", help="Use the LMI route even for one gain (minimises the gain).")] = False,
    objective: Annotated[
        str, typer.Option("--objective", help="LMI objective: min-gain (least sum of gains), max-margin (needs --k-max) or feasible.")
    ] = "min-gain",
    k_max: Annotated[float | None, typer.Option("--k-max", help="Upper bound on every gain for --objective max-margin.")] = None,
    theorem_only: Annotated[
        bool, typer.Option("--theorem-only", help="Judge by condition (8) alone, as the paper does (no linearization).")
    ] = False,
    scan: Annotated[bool, typer.Option("--scan", help="One gain: scan k for the set where the linearization is hurwitz.")] = False,
    scan_range: Annotated[
        str | None, typer.Option("--scan-range", help="Range for --scan as LO:HI (default: bound/100 to bound*1e4).")
    ] = None,
    latex: Annotated[bool, typer.Option("--latex", help="Also print alpha and beta as LaTeX.")] = False,
    correct: Annotated[
        bool,
        typer.Option(
            "--correct",
            help="Judge the corrected law u - C (q - q_d), with the minimum-norm C that makes (8) sufficient"
            " (or the file's correction: C); its verdict is the exit code.",
        ),
    ] = False,
    perturb: PerturbOpt = None,
    actuator_gain: ActuatorOpt = None,
    samples: SamplesOpt = 1024,
    fragile_threshold: FragileOpt = "10%",
    require_robust: RequireRobustOpt = False,
    kv: KvOpt = None,
    slow_decay_factor: SlowOpt = 100.0,
    min_damping: DampingOpt = 0.05,
    junit: JunitOpt = None,
    deadline: DeadlineOpt = 60.0,
) -> None:
    """Decide whether V_dh alone can stabilise each system, and for which gains.

    Reports condition (8) of Theorem 1, the case A1/A2/A3, rho and the bound (15) or the
    LMI gains, and the linearized closed loop, which decides when eta is not exact.
    """
    from .analysis.check import CheckOptions, CheckResult
    from .analysis.performance import Thresholds
    from .analysis.robust import parse_threshold, uncertainty_box
    from .base.errors import UsageError
    from .model.gains import parse_assignments as parse_gain_args
    from .output.render import (
        check_dict,
        check_text,
        error_dict,
        latex_text,
        summary_table,
        to_json,
    )

    seconds = _seconds(deadline)
    with _guard():
        if objective not in ("min-gain", "max-margin", "feasible"):
            raise UsageError(f"--objective {objective!r}: expected min-gain, max-margin or feasible")
        rng = None
        if scan_range is not None:
            try:
                lo_s, hi_s = scan_range.split(":")
                rng = (float(lo_s), float(hi_s))
            except ValueError:
                raise UsageError(f"--scan-range {scan_range!r}: expected LO:HI, e.g. 1:1e6") from None
            if not 0 < rng[0] < rng[1]:
                raise UsageError(f"--scan-range {scan_range!r}: need 0 < LO < HI")
        opts = CheckOptions(
            set=parse_gain_args(set_ or [], "--set"),
            gains=parse_gain_args(gain or [], "--gain"),
            force_lmi=lmi,
            objective=objective,
            k_max=k_max,
            theorem_only=theorem_only,
            scan=scan,
            scan_range=rng,
            correct=correct,
            box=uncertainty_box(
                perturb or [], actuator_gain or [], samples,
                perturb_label="--perturb", actuator_label="--actuator-gain", samples_label="--samples",
            ),
            fragile_threshold=parse_threshold(fragile_threshold, "--fragile-threshold"),
            kv=kv,
            thresholds=Thresholds(slow_decay_factor, min_damping).validated(),
        )
    results: list[object] = []
    codes: list[int] = []
    found: list[CheckResult | Invalid] = []
    for f, get in zip(files, _checked_files(files, opts, seconds), strict=True):
        res = _attempt(get)
        if isinstance(res, IdapbcError):
            report_error(res)
            codes.append(exit_code(res))
            results.append((str(f), codes[-1], res.message))
            from .output.junit import (
                invalid,  # only on invalid input: xml.etree is not free at start-up
            )

            found.append(invalid(str(f), res))
            continue
        nominal_code = exit_code(res)
        code = check_exit_code(res, require_robust=require_robust)
        codes.append(code)
        results.append(res)
        found.append(res)  # type: ignore[arg-type]
        if not json_out:
            _out(check_text(res, color=_color(), hint_suffix=" (run with --correct)"))  # type: ignore[arg-type]
            if code != nominal_code:
                _out("exit 1: --require-robust and the robust verdict is fail")
            if latex and res.matrices is not None:  # type: ignore[attr-defined]
                _out(latex_text(res))  # type: ignore[arg-type]
    if json_out:
        docs = [
            check_dict(r, exit_code=code) if not isinstance(r, tuple) else error_dict("idapbc.check/1", r[0], r[2])  # type: ignore[arg-type]
            for r, code in zip(results, codes, strict=True)
        ]
        _out(to_json(docs[0] if len(files) == 1 else docs))
    elif len(files) > 1:
        _out(summary_table(results, codes=codes, color=_color()))  # type: ignore[arg-type]
    def check_xml() -> str:
        from .output.junit import check_junit

        return check_junit(found, codes=codes)

    _write_junit(junit, check_xml)
    raise typer.Exit(worst(codes))


PerturbOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--perturb",
        help="Perturb a plant parameter of M, V or G: NAME=-10%:+10% (relative), NAME=LO:HI (absolute) or"
        " NAME=+10% (one value); repeatable. The law stays nominal; derived parameters follow.",
    ),
]
ActuatorOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--actuator-gain",
        help="Actuator gain range LO:HI for all inputs (e.g. 0.8:1.2), or I=LO:HI for input I; repeatable.",
    ),
]
SamplesOpt = Annotated[
    int, typer.Option("--samples", help="Interior points of the box (scrambled Sobol, fixed seed), besides its vertices.")
]
FragileOpt = Annotated[
    str, typer.Option("--fragile-threshold", help="The fragile warning when a margin is below this (10% or 0.1).")
]
RequireRobustOpt = Annotated[
    bool, typer.Option("--require-robust", help="Exit 1 when the nominal verdict passes but the robust verdict fails.")
]


@app.command()
def classify(
    alpha: Annotated[str, typer.Option("--alpha", help="alpha as [[a1, a2], [a2, a3]] (rank one, PSD).")],
    beta: Annotated[str, typer.Option("--beta", help="beta as [[b1, b2], [b2, b3]] (symmetric).")],
    json_out: JsonOpt = False,
    deadline: DeadlineOpt = 60.0,
) -> None:
    """Classify raw 2x2 matrices of (13) as A1/A2/A3/PD/infeasible and give rho and the bound (15)."""
    from .analysis.classify import classify_raw
    from .output.render import classify_dict, classify_text, to_json

    seconds = _seconds(deadline)
    with _guard():
        res = _job(lambda: classify_raw(alpha, beta), seconds, "classify")
    _out(to_json(classify_dict(res)) if json_out else classify_text(res, color=_color()))
    raise typer.Exit(exit_code(res))


@app.command()
def schema(
    name: Annotated[
        str,
        typer.Argument(
            help="check, validate, sweep, invariants, tune, region or sweep-meta (or the full id, e.g. idapbc.check/1).",
            show_default=False,
        ),
    ],
) -> None:
    """Print the JSON Schema of a JSON output: idapbc.check/1, idapbc.validate/1, idapbc.sweep/1, idapbc.invariants/1, idapbc.tune/1, idapbc.region/1, or idapbc.sweep-meta/1 (the sidecar OUT.meta.json of a CSV sweep)."""
    from .output.schema import schema_text

    with _guard():
        text = schema_text(name)
    _out(text)
    raise typer.Exit(0)


@app.command()
def invariants(
    file: Annotated[Path, typer.Argument(help="System file (YAML); it may omit `invariants:`.", show_default=False)],
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="Write the complete file with the invariants filled in (atomically)."),
    ] = None,
    json_out: JsonOpt = False,
    set_: SetOpt = None,
    deadline: DeadlineOpt = 60.0,
) -> None:
    """Derive the invariants z_i of the homogeneous PDE (6) for a design.

    Methods, in order: Gamma = G_perp M_d M^-1 constant up to a factor (linear invariants);
    Gamma_i/Gamma_j depending on q_j alone (z_i = q_i - integral); n - m = 1 in general
    (first integrals of dq/ds = Gamma^T by dsolve); otherwise a Frobenius report and the
    characteristic system (exit 3). Every invariant passes the pde and invariant_gradient
    checks before it is shown. Symbolic steps are bounded by the size of their input; what
    still takes too long ends at the deadline (exit 3).
    """
    from .design.invariants import invariants_dict, invariants_text, run_invariants
    from .model.gains import parse_assignments as parse_gain_args
    from .output.render import to_json

    seconds = _seconds(deadline)
    with _guard():
        overrides = parse_gain_args(set_ or [], "--set")
        res = _job(lambda: run_invariants(file, overrides=overrides, output=output), seconds, file)
    _out(to_json(invariants_dict(res, exit_code=exit_code(res))) if json_out else invariants_text(res))
    raise typer.Exit(exit_code(res))


@app.command()
def tune(
    file: Annotated[Path, typer.Argument(help="System file (YAML).", show_default=False)],
    correct: Annotated[
        bool, typer.Option("--correct", help="Tune the corrected law u - C (q - q_d) (minimum-norm C, or the file's).")
    ] = False,
    free_correction: Annotated[
        bool,
        typer.Option("--free-correction", help="Also search the C's that keep J_C symmetric (implies --correct)."),
    ] = False,
    kv_form: Annotated[str, typer.Option("--kv-form", help="Kv: scalar (c I), diagonal, or full (SPD, L L^T).")] = "scalar",
    free: Annotated[
        list[str] | None,
        typer.Option("--free", help="Search a parameter of the file: NAME=LO:HI (repeatable; linear)."),
    ] = None,
    k_max: Annotated[
        float | None, typer.Option("--k-max", help="Largest gain (default: 100 times the largest starting gain).")
    ] = None,
    k_min: Annotated[
        float | None,
        typer.Option("--k-min", help="Smallest gain where (8) gives no positive bound (default: 1e-6 --k-max)."),
    ] = None,
    kv_min: Annotated[float, typer.Option("--kv-min", help="Smallest eigenvalue of Kv.")] = 0.01,
    kv_max: Annotated[float, typer.Option("--kv-max", help="Largest eigenvalue of Kv.")] = 100.0,
    c_max: Annotated[
        float | None, typer.Option("--c-max", help="Largest |z_j| of the free correction directions (unit norm).")
    ] = None,
    margin: Annotated[
        float, typer.Option("--margin", help="The gains satisfy (8) at k / (1 + MARGIN): one gain, k >= (1 + MARGIN) k*.")
    ] = 1e-3,
    objective: Annotated[
        str, typer.Option("--objective", help="decay (largest sigma = -max Re) or damping (largest zeta_min).")
    ] = "decay",
    sigma_min: Annotated[
        float | None,
        typer.Option("--sigma-min", help="damping: the floor on sigma (default: the starting design's sigma)."),
    ] = None,
    effort_max: Annotated[
        float | None,
        typer.Option(
            "--effort-max",
            help="Bound on the effort: the peak |u - u*| per unit initial offset of the linearized loop (check's"
            " effort figure, largest over inputs and coordinates, in the file's units); a constraint of the search.",
        ),
    ] = None,
    perturb: PerturbOpt = None,
    actuator_gain: ActuatorOpt = None,
    samples: Annotated[
        int,
        typer.Option(
            "--samples",
            help="Interior points of the box (scrambled Sobol, fixed seed, check's sequence), besides its vertices;"
            " fewer than check's 1024 by default, for speed.",
        ),
    ] = 64,
    popsize: Annotated[int, typer.Option("--popsize", help="Differential evolution: population per variable.")] = 20,
    maxiter: Annotated[int, typer.Option("--maxiter", help="Differential evolution: generations.")] = 120,
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="Write a copy of the file with the tuned gains, Kv, correction, parameters."),
    ] = None,
    json_out: JsonOpt = False,
    set_: SetOpt = None,
    deadline: DeadlineOpt = 60.0,
) -> None:
    """Tune gains and Kv for the largest decay rate of the linearized closed loop, verified by check.

    Searches log k_i inside the admissible set of (8) (with a margin), Kv (scalar, diagonal,
    or full SPD), optionally the correction C and named parameters; differential evolution
    (fixed seed) then Nelder-Mead: a local optimum of a nonsmooth function, the same for the
    same input. The best design is rounded to short decimals and checked (exactly where the
    numbers are rational); a design check does not pass is never reported. Exit 0 when
    tuned, 1 when no candidate passes, 2 invalid input, 3 when the deadline ran out.
    """
    from .analysis.robust import uncertainty_box
    from .base.errors import UsageError
    from .design.tune import KvForm, TuneObjective, TuneOptions, parse_free, tune_system
    from .model.gains import parse_assignments
    from .output import render_tune  # noqa: F401 - registers str() of the result
    from .output.render import to_json

    seconds = _seconds(deadline)
    with _guard():
        try:
            form = KvForm(kv_form)
        except ValueError:
            raise UsageError(f"--kv-form {kv_form}: expected scalar, diagonal or full") from None
        try:
            obj = TuneObjective(objective)
        except ValueError:
            raise UsageError(f"--objective {objective}: expected decay or damping") from None
        overrides = parse_assignments(set_ or [], "--set")
        opts = TuneOptions(
            correct=correct, free_correction=free_correction, kv_form=form, free=parse_free(free or []),
            k_max=k_max, k_min=k_min, kv_min=kv_min, kv_max=kv_max, c_max=c_max, margin=margin, objective=obj,
            sigma_min=sigma_min, popsize=popsize, maxiter=maxiter, set=overrides, effort_max=effort_max,
            box=uncertainty_box(
                perturb or [], actuator_gain or [], samples,
                perturb_label="--perturb", actuator_label="--actuator-gain", samples_label="--samples",
            ),
        )

        def work() -> Any:
            from .analysis.check import load_system

            return tune_system(load_system(file, overrides), opts)

        res = _job(work, seconds, file)
        if output is not None and res.yaml is not None:
            from .sweeps.writers import atomic_output

            with atomic_output(output) as fh:
                fh.write(res.yaml)
        elif output is not None:
            _err(f"{output} not written: {res.message}")
    _out(to_json(res.as_dict()) if json_out else str(res))
    raise typer.Exit(exit_code(res))


def main() -> None:
    """Console-script entry point; an unexpected exception is reported in one line."""
    import gc
    import os

    if gc.isenabled():  # until the command's imports are done (_imports_done)
        gc.disable()
        _STARTUP_GC[0] = True
    try:
        app()
    except Exception as exc:  # noqa: BLE001 - the last line of defence against tracebacks
        if os.environ.get("IDAPBC_DEBUG"):
            raise
        _err(internal_error_text(exc))
        sys.exit(INTERNAL)
    finally:
        if _STARTUP_GC[0]:  # a command that did no work (--help, a usage error)
            _STARTUP_GC[0] = False
            gc.enable()


@app.command()
def table(
    files: FilesArg,
    update: Annotated[
        Path | None, typer.Option("--update", help="Replace the table between the idapbc table markers in this markdown file.")
    ] = None,
    deadline: DeadlineOpt = 60.0,
) -> None:
    """Print the markdown summary table of several designs (systems/README.md is made with it)."""
    from .analysis.check import CheckOptions
    from .output.render import splice_table, systems_table

    seconds = _seconds(deadline)
    with _guard():
        # Closed here, not left to the interpreter's shutdown when a file's error ends the
        # loop: the worker's pipe is closed while it is still open.
        with closing(_checked_files(files, CheckOptions(correct=True), seconds)) as checked:
            results = [get() for get in checked]
        text = systems_table(results)
        code = table_exit_code(results)
        if update is None:
            _out(text)
            raise typer.Exit(code)
        from .sweeps.writers import atomic_output, read_text_as_is

        doc = splice_table(read_text_as_is(update, option="--update") if update.exists() else "", text, update)
        with atomic_output(update, option="--update") as fh:
            fh.write(doc)
        _out(f"updated {update}")
    raise typer.Exit(code)


@app.command()
def simulate(
    file: Annotated[Path, typer.Argument(help="System file (YAML).", show_default=False)],
    t: Annotated[float, typer.Option("--t", help="Simulated time in seconds.")] = 10.0,
    q0: Annotated[list[str] | None, typer.Option("--q0", help="Initial coordinates NAME=VALUE; the others start at q_d (default: q_d + 0.02 in each).")] = None,
    p0: Annotated[list[str] | None, typer.Option("--p0", help="Initial momenta by coordinate name, NAME=VALUE (default 0).")] = None,
    gain: Annotated[
        list[str] | None,
        typer.Option("--gain", help="Gain to export: NAME=VALUE (repeatable; default: the file's gains:, else check's probe)."),
    ] = None,
    set_: SetOpt = None,
    kv: KvOpt = None,
    samples: Annotated[int, typer.Option("--samples", help="Number of output samples.")] = 2001,
    csv_path: Annotated[Path | None, typer.Option("--csv", help="Write t, q, p, u, H_d to this CSV file.")] = None,
    plot_path: Annotated[Path | None, typer.Option("--plot", help="Save a PNG of q(t) and u(t) (needs idapbc[plot]).")] = None,
    json_out: JsonOpt = False,
    correct: Annotated[
        bool,
        typer.Option("--correct", help="Integrate the corrected law u - C (q - q_d): the file's correction C, else the minimum-norm C."),
    ] = False,
    deadline: DeadlineOpt = 60.0,
) -> None:
    """Integrate the plant (1) under the control law (3) with V_d = V_dh.

    LSODA with rtol 1e-8 and atol 1e-10. Gains default to the file's, else the probe of
    `check` (twice the bound). With --correct (or a `correction:` key in the file) the law
    is u - C (q - q_d), and the default gains are the corrected design's probe.
    """

    from .analysis.check import load_system
    from .analysis.simulate import plot as plot_png
    from .base.errors import UsageError
    from .design.runs import prepare_simulation, run_simulation
    from .model.gains import parse_assignments as parse_gain_args
    from .model.gains import parse_numbers, with_damping
    from .output.notes import gains_at
    from .output.render import to_json
    from .output.render_interop import simulation_text

    with _guard():
        if not t > 0:
            raise UsageError(f"--t {t}: expected a positive time")
        if samples < 2:
            raise UsageError(f"--samples {samples}: expected at least 2")
        if plot_path is not None:
            try:
                import matplotlib  # noqa: F401
            except ImportError:
                raise UsageError("--plot needs matplotlib: pip install 'idapbc[plot]'") from None

        def work() -> Any:
            system = with_damping(load_system(file, parse_gain_args(set_ or [], "--set")), kv)
            names = [str(c) for c in system.q]
            # --q0 sets the named coordinates and leaves the rest at q_d; without it, q_d + 0.02
            setup = prepare_simulation(
                system, parse_gain_args(gain or [], "--gain"), correct=correct,
                q0=parse_numbers(q0 or [], names, "--q0", system), p0=parse_numbers(p0 or [], names, "--p0", system),
            )  # fmt: skip
            gains = setup.gains
            if plot_path is not None and not (plot_path.parent if str(plot_path.parent) else Path(".")).is_dir():
                raise UsageError(f"--plot {plot_path}: the directory {plot_path.parent} does not exist")
            from contextlib import nullcontext

            from rich.progress import Progress

            from .sweeps.writers import atomic_output

            # an interrupted run returns normally (exit 130), so its partial CSV is still written
            with (
                atomic_output(csv_path, option="--csv") if csv_path is not None else nullcontext(None)
            ) as handle, Progress(
                transient=True, console=__import__("rich.console").console.Console(stderr=True), disable=json_out or t < 50
            ) as bar:
                task = bar.add_task("simulating", total=t)
                sim, T, X, U = run_simulation(
                    system, setup, t, samples=samples, csv_file=handle,
                    progress=lambda now: bar.update(task, completed=now),
                )
            if plot_path is not None:
                plot_png(plot_path, names, T, X, U, f"{system.name}: " + gains_at(gains))
            return sim

        sim = _job(work, _seconds(deadline), file)
    if json_out:
        _out(to_json(sim.as_dict()))
    else:
        _out(simulation_text(sim, csv_path, plot_path))
    raise typer.Exit(INTERRUPTED if sim.result.interrupted else 0)


@app.command()
def region(
    file: Annotated[Path, typer.Argument(help="System file (YAML).", show_default=False)],
    grid: Annotated[
        list[str] | None,
        typer.Option(
            "--grid",
            help="Initial coordinate NAME=START:STOP:NUM (one or two; default: the first two coordinates over"
            " q_d +- 1 with 41 points each). The other coordinates start at q_d.",
        ),
    ] = None,
    p0: Annotated[list[str] | None, typer.Option("--p0", help="Initial momenta by coordinate name, NAME=VALUE (default 0).")] = None,
    gain: Annotated[
        list[str] | None,
        typer.Option("--gain", help="Gain of the law: NAME=VALUE (repeatable; default: the file's gains:, else check's probe)."),
    ] = None,
    set_: SetOpt = None,
    kv: KvOpt = None,
    correct: Annotated[
        bool,
        typer.Option("--correct", help="Map the corrected law u - C (q - q_d): the file's correction C, else the minimum-norm C."),
    ] = False,
    horizon: Annotated[
        float | None,
        typer.Option("--horizon", help="Seconds per start (default: 10 time constants of the linearization, at most 300 s)."),
    ] = None,
    u_max: Annotated[float | None, typer.Option("--u-max", help="Saturate each input to [-U, U].")] = None,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Save the PNG map here (needs idapbc[plot]).")] = None,
    json_out: JsonOpt = False,
    csv_path: Annotated[Path | None, typer.Option("--csv", help="Write one row per start to this CSV file.")] = None,
    deadline: DeadlineOpt = 120.0,
) -> None:
    """Map where the nonlinear closed loop converges, from a grid of initial coordinates.

    Every start is integrated at once (Dormand-Prince 5(4), an error control per start)
    and is converged (|x - x_d| < 1e-3 before the horizon), diverged (non-finite, beyond
    |q - q_d|_inf <= 2 pi, |p| <= 1e6 or |u| <= 1e9, a collapsed step size, or outside the box of
    the law's domain, as check prints it) or not settled. Also a
    sampled Lyapunov estimate {V <= c} of the linearization's P: a sampled estimate, not
    a proof. Exit 0 when the map was made.
    """
    from .analysis.check import load_system
    from .base.errors import UsageError
    from .design.runs import region_of
    from .model.gains import parse_assignments as parse_gain_args
    from .model.gains import parse_numbers, with_damping
    from .output.render import to_json
    from .output.render_region import (
        region_csv,
        region_dict,
        region_png,
        region_text,
        require_matplotlib,
    )
    from .sweeps.points import parse_grid
    from .sweeps.writers import atomic_output

    with _guard():
        grids = [parse_grid(g) for g in grid or []]
        if horizon is not None and not (horizon > 0 and horizon < float("inf")):
            raise UsageError(f"--horizon {horizon}: expected a positive time")
        if u_max is not None and not (u_max > 0 and u_max < float("inf")):
            raise UsageError(f"--u-max {u_max}: expected a positive finite number")
        if output is not None:
            require_matplotlib()
            if not (output.parent if str(output.parent) else Path(".")).is_dir():
                raise UsageError(f"-o {output}: the directory {output.parent} does not exist")
        overrides, given = parse_gain_args(set_ or [], "--set"), parse_gain_args(gain or [], "--gain")

        def work() -> Any:
            system = with_damping(load_system(file, overrides), kv)
            names = [str(c) for c in system.q]
            axes = [(g.name, tuple(float(x) for x in g.values())) for g in grids] if grids else None
            return region_of(
                system, given, file=display_path(file), correct=correct, axes=axes,
                p0=parse_numbers(p0 or [], names, "--p0", system), horizon=horizon, u_max=u_max,
            )  # fmt: skip

        res = _job(work, _seconds(deadline), file)
        if csv_path is not None:
            with atomic_output(csv_path, option="--csv") as fh:
                region_csv(res, fh)
        if output is not None:
            region_png(res, output)
    _out(to_json(region_dict(res)) if json_out else region_text(res))
    if output is not None:
        _err(f"wrote {display_path(output)}")
    raise typer.Exit(0)


# ---------------------------------------------------------------------------
# sweep, merge, report (batch runs for CI)
# ---------------------------------------------------------------------------


def _stderr_console() -> object:
    from rich.console import Console

    return Console(stderr=True)


@app.command()
def sweep(
    file: Annotated[Path, typer.Argument(help="System file (YAML).", show_default=False)],
    grid: Annotated[
        list[str] | None,
        typer.Option(
            "--grid",
            help="Sweep NAME over START:STOP:NUM (linear) or START:STOP:NUM:log; repeatable,"
            " Cartesian product, the last grid varying fastest. NAME is a parameter, a gain, Kv (Kv = x I)"
            " or an entry Kv[i,j] (1-based; sets (i, j) and (j, i); needs --linearize).",
        ),
    ] = None,
    points: Annotated[
        Path | None, typer.Option("--points", help="CSV file: a header of names, one point per row.")
    ] = None,
    set_: SetOpt = None,
    gain: GainOpt = None,
    linearize: Annotated[
        bool, typer.Option("--linearize", help="Also decide the linearized closed loop at each point.")
    ] = False,
    fmt: Annotated[
        str,
        typer.Option(
            "--format",
            help="Output format: csv (with -o, the sweep's identity goes to the sidecar FILE.meta.json), json, md"
            " or parquet (needs -o and pyarrow: pip install 'idapbc[parquet]').",
        ),
    ] = "csv",
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="Write here (via a temporary file renamed at the end); default stdout."),
    ] = None,
    shard: Annotated[
        str | None, typer.Option("--shard", help="I/N: evaluate the points with index % N == I (0-based).")
    ] = None,
    require: Annotated[
        str | None,
        typer.Option("--require", help="feasible or pass: exit 1 when any point falls short (printed on stderr)."),
    ] = None,
    correct: Annotated[
        bool,
        typer.Option(
            "--correct",
            help="Judge the corrected law u - C (q - q_d): the file's correction C, else the minimum-norm C per point.",
        ),
    ] = False,
    chunk: Annotated[int, typer.Option("--chunk", help="Points evaluated at a time.")] = 65536,
    slow_decay_factor: SlowOpt = 100.0,
    min_damping: DampingOpt = 0.05,
    spot: Annotated[
        int,
        typer.Option("--spot-checks", help="Points (first, ..., last) where checks with no vectorized form run with sympy."),
    ] = 3,
    perturb: PerturbOpt = None,
    actuator_gain: ActuatorOpt = None,
    samples: SamplesOpt = 1024,
    junit: Annotated[
        Path | None,
        typer.Option(
            "--junit",
            help="Also write JUnit XML here: a test case per point short of --require (the first 20), then a summary case.",
        ),
    ] = None,
    deadline: DeadlineOpt = 60.0,
) -> None:
    """Sweep parameters and gains: condition (8), case, rho and bounds per point, vectorized.

    With --linearize also the linearized closed loop. Points come from --grid (Cartesian
    product) or --points CSV.
    """
    from .analysis.performance import Thresholds
    from .analysis.robust import uncertainty_box
    from .base.errors import UsageError
    from .model.gains import parse_assignments as parse_gain_args
    from .output.junit import sweep_junit
    from .output.notes import require_lines
    from .sweeps.points import parse_grid, parse_shard
    from .sweeps.run import SweepRequest, render_outcome, run_sweep
    from .sweeps.writers import Format, Require

    on_error = _junit_on_error(junit, str(file), lambda inv: sweep_junit(str(file), None, require, error=inv))
    with _guard(), on_error:
        if fmt not in {f.value for f in Format}:
            raise UsageError(f"--format {fmt!r}: expected csv, json, md or parquet")
        if require is not None and require not in {r.value for r in Require}:
            raise UsageError(f"--require {require!r}: expected feasible or pass")
        if spot < 0:
            raise UsageError(f"--spot-checks {spot}: expected a number >= 0")
        box = uncertainty_box(
            perturb or [], actuator_gain or [], samples,
            perturb_label="--perturb", actuator_label="--actuator-gain", samples_label="--samples",
        )
        req = SweepRequest(
            path=file,
            grids=tuple(parse_grid(g) for g in grid or []),
            points=points,
            set_=parse_gain_args(set_ or [], "--set"),
            gains=parse_gain_args(gain or [], "--gain"),
            linearize=linearize or box is not None,
            fmt=Format(fmt),
            output=output,
            shard=parse_shard(shard) if shard is not None else (0, 1),
            require=Require(require) if require is not None else None,
            chunk=chunk,
            spot=spot,
            correct=correct,
            box=box,
            thresholds=Thresholds(slow_decay_factor, min_damping).validated(),
        )
        import io

        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeRemainingColumn,
        )

        tty = sys.stderr.isatty()

        def work() -> tuple[Any, str]:
            # In the worker: the bar draws on the inherited stderr; stdout is written there
            # too, or into a buffer that comes back (see _stdout_for_worker).
            buffer = _stdout_for_worker()
            with Progress(
                TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                console=_stderr_console(), transient=True, disable=not tty,  # type: ignore[arg-type]
            ) as bar:
                task = bar.add_task("sweep", total=None)
                done = run_sweep(
                    req, progress=lambda done, total: bar.update(task, completed=done, total=total),
                    stdout=buffer,  # type: ignore[arg-type]
                )
            return done, buffer.getvalue() if isinstance(buffer, io.StringIO) else ""

        outcome, text = _job(work, _seconds(deadline), file)
        sys.stdout.write(text)
    _err(render_outcome(outcome, req.shard))
    for line in require_lines(req.require.value, outcome.failure_count, outcome.failures) if req.require else []:
        _err(line)
    _write_junit(junit, lambda: sweep_junit(str(file), outcome, require))
    raise typer.Exit(exit_code(outcome))


@app.command()
def merge(
    files: Annotated[
        list[Path], typer.Argument(help="Shard outputs of one sweep (csv, json or parquet).", show_default=False)
    ],
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="Write here (a CSV also gets its sidecar FILE.meta.json); default stdout."),
    ] = None,
    require: Annotated[
        str | None, typer.Option("--require", help="feasible or pass: exit 1 when any merged point falls short.")
    ] = None,
    allow_missing_meta: Annotated[
        bool,
        typer.Option(
            "--allow-missing-meta",
            help="Join CSV files that lack their sidecar FILE.meta.json (e.g. written to stdout): their identity,"
            " row counts and digests are then not checked, and the output gets no sidecar.",
        ),
    ] = False,
    deadline: DeadlineOpt = 60.0,
) -> None:
    """Join the outputs of `sweep --shard I/N` into the output of one run (rows in index order)."""
    from .base.errors import UsageError
    from .output.notes import merge_lines
    from .sweeps.merge import merge as merge_files
    from .sweeps.writers import Require

    with _guard():
        if require is not None and require not in {r.value for r in Require}:
            raise UsageError(f"--require {require!r}: expected feasible or pass")
        import io

        need = Require(require) if require is not None else None

        def work() -> tuple[Any, str]:
            buffer = _stdout_for_worker()
            done = merge_files(
                files, output, require=need, stdout=buffer, allow_missing_meta=allow_missing_meta  # type: ignore[arg-type]
            )
            return done, buffer.getvalue() if isinstance(buffer, io.StringIO) else ""

        outcome, text = _job(work, _seconds(deadline), files[0] if len(files) == 1 else "merge")
        sys.stdout.write(text)
    for line in merge_lines(outcome, output, require):
        _err(line)
    raise typer.Exit(exit_code(outcome))


@app.command()
def report(
    files: FilesArg,
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="Markdown file to write (PNGs are saved beside it); default stdout.")
    ] = None,
    set_: SetOpt = None,
    gain: GainOpt = None,
    plots: Annotated[
        bool, typer.Option("--plots/--no-plots", help="Save PNG plots beside the report (needs matplotlib and -o).")
    ] = True,
    t: Annotated[
        float | None,
        typer.Option(
            "--t",
            help="Simulated time of the simulation plots, in seconds (default: 10 time constants of the"
            " linearization, at most 300 s; stated in the report).",
        ),
    ] = None,
    github: Annotated[
        bool,
        typer.Option(
            "--github",
            help="Append the report to the job summary file named by GITHUB_STEP_SUMMARY (GitHub Actions);"
            " then stdout stays empty unless -o is given. Without that variable: as if not given, with a note.",
        ),
    ] = False,
    kv: KvOpt = None,
    slow_decay_factor: SlowOpt = 100.0,
    min_damping: DampingOpt = 0.05,
    deadline: DeadlineOpt = 60.0,
) -> None:
    """Write a markdown report for a pull request, with plots.

    The system in LaTeX, the model checks, condition (8), case and bounds, the LMI, the
    linearization and the verdict.
    """
    from .analysis.performance import Thresholds
    from .base.errors import UsageError
    from .model.gains import parse_assignments as parse_gain_args
    from .output.report import (
        ReportOptions,
        append_step_summary,
        make_report,
        render_report,
        step_summary_path,
    )
    from .sweeps.writers import atomic_output

    with _guard():
        if t is not None and not t > 0:
            raise UsageError(f"--t {t}: expected a positive time")
        opts = ReportOptions(
            set=parse_gain_args(set_ or [], "--set"),
            gains=parse_gain_args(gain or [], "--gain"),
            plots=plots and output is not None,
            t_sim=t,
            kv=kv,
            thresholds=Thresholds(slow_decay_factor, min_damping).validated(),
        )
        seconds = _seconds(deadline)
        built = _job(
            lambda: make_report(files, output, opts, exit_code=exit_code), None if seconds is None else seconds * len(files),
            files[0] if len(files) == 1 else "report",
        )
        summary = step_summary_path() if github else None
        if github and summary is None:
            _err("--github: GITHUB_STEP_SUMMARY is not set (not in GitHub Actions?); writing the report as without --github")
        if summary is not None:
            # images are linked relative to -o, which the summary page cannot reach: none there
            note = append_step_summary(summary, render_report(built.entries, images={}))
            if note:
                _err(note)
        if output is not None or summary is None:
            with atomic_output(output) as fh:
                fh.write(built.text)
    for entry in built.entries:
        if entry.error is not None:
            _err(entry.error)
    if output is not None:
        _err(f"wrote {display_path(output)}" + (f" and {len(built.images)} image(s)" if built.images else ""))
    if summary is not None:
        _err(f"appended the report to the job summary ({display_path(summary)})")
    raise typer.Exit(worst([e.exit_code for e in built.entries if e.exit_code is not None]))


@app.command()
def controller(
    file: Annotated[Path, typer.Argument(help="System file (YAML).", show_default=False)],
    lang: Annotated[str, typer.Option("--lang", help="Output language: python (numpy module), c (C99 file + header) or latex.")] = "python",
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="Write here (default stdout). With --lang c, OUT.c also gets OUT.h beside it."),
    ] = None,
    gain: Annotated[
        list[str] | None,
        typer.Option("--gain", help="Gain to export: NAME=VALUE (repeatable; default: the file's gains:, else check's probe)."),
    ] = None,
    set_: SetOpt = None,
    kv: KvOpt = None,
    name: Annotated[str | None, typer.Option("--name", help="Prefix of the C symbols, NAME_u (default: the system name).")] = None,
    allow_fail: Annotated[
        bool, typer.Option("--allow-fail", help="Export even when check's verdict at these gains is fail.")
    ] = False,
    correct: Annotated[
        bool,
        typer.Option("--correct", help="Export the corrected law u - C (q - q_d): the file's correction C, else the minimum-norm C."),
    ] = False,
    deadline: DeadlineOpt = 60.0,
) -> None:
    """Export the control law u(q, p) that `simulate` integrates, as Python, C99 or LaTeX.

    Gains, parameters, Kv and q_d are folded in as constants; the output opens with a
    comment giving the system, the sha256 of its file, the gains, Kv, whether the law is
    corrected, and check's verdict at exactly these gains. A law whose verdict is fail is
    refused (exit 1) unless --allow-fail. Gains default to the file's, else the probe of
    `check`. With --correct (or a `correction:` key in the file) the law is u - C (q - q_d),
    the default gains are the corrected design's probe, and the corrected design's verdict
    decides --allow-fail. Exit 0 when the code was written.
    """

    from .analysis.check import load_system
    from .base.errors import UsageError
    from .design.controller import (
        Lang,
        default_gains,
        file_correction,
        generate_controller,
        header_path,
    )
    from .model.gains import parse_assignments as parse_gain_args
    from .model.gains import with_damping
    from .output.notes import export_refusal_lines
    from .sweeps.writers import atomic_output

    with _guard():
        if lang not in {x.value for x in Lang}:
            raise UsageError(f"--lang {lang!r}: expected python, c or latex")
        hpath = header_path(output, [file]) if output is not None and lang == Lang.C.value else None
        overrides, given = parse_gain_args(set_ or [], "--set"), parse_gain_args(gain or [], "--gain")

        def work() -> Any:
            system = with_damping(load_system(file, overrides), kv)
            corr = file_correction(system, force=correct)
            gains = default_gains(system, given, correction=corr)
            return generate_controller(system, gains, correction=corr, lang=Lang(lang), name=name)

        code = _job(work, _seconds(deadline), file)
        if not code.exportable:
            for line in export_refusal_lines(file, code.gains, code.verdict.summary, allow_fail=allow_fail):
                _err(line)
            if not allow_fail:
                raise typer.Exit(FAIL)
        from contextlib import nullcontext

        # both files complete before either replaces anything (a failure leaves neither)
        with atomic_output(output) as fh, (
            atomic_output(hpath) if hpath is not None else nullcontext(None)
        ) as hh:
            fh.write(code.source)
            if hh is not None and code.header is not None:
                hh.write(code.header)
    if output is not None:
        _err(f"wrote {output}" + (f" and {hpath}" if hpath is not None else ""))
    raise typer.Exit(0)
