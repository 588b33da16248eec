"""One file's design run in time: the set-up of ``simulate`` and ``region``, shared by the CLI and the API.

This module owns the defaults both the command line and ``ip.simulate`` /
``ip.region`` apply before integrating the nonlinear closed loop:

* the gains: the given ones, else the file's ``gains:``, else check's probe
  (:func:`idapbc_cli.design.controller.default_gains`), with the correction's
  probe when the law is corrected (``correct``, or the file's ``correction:``);
* the start of a simulation: :func:`idapbc_cli.analysis.simulate.initial_state`
  (the named coordinates of ``q0`` set, the others at q_d, or q_d + START_OFFSET in
  each coordinate when ``q0`` names none; momenta ``p0`` by name, 0 for the others);
* the compiled field (:func:`idapbc_cli.analysis.simulate.compile_field`) at the
  system's Kv (``with_damping`` has replaced it when ``--kv`` / ``kv=`` was given).

:class:`Simulation` is what ``ip.simulate`` returns; the region map is
:class:`idapbc_cli.analysis.region.RegionResult`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

from ..analysis.simulate import ClosedLoopField, SimulationResult, compile_field, initial_state
from ..base import present
from ..base.errors import UsageError
from ..base.naming import CLI, Naming
from ..base.reprs import short_repr
from ..model.system import System
from .controller import default_gains, file_correction

__all__ = ["Simulation", "SimulationSetup", "prepare_simulation", "region_of", "run_simulation"]

@dataclass(frozen=True)
class SimulationSetup:
    """A simulation ready to run: the names, the gains, the correction, the start and the field."""

    names: tuple[str, ...]
    gains: dict[str, float]
    correction: Any
    q0: tuple[float, ...]
    p0: tuple[float, ...]
    field: ClosedLoopField


def _named(values: Mapping[str, float], names: Sequence[str], label: str) -> dict[str, float]:
    for k in values:
        if k not in names:
            raise UsageError(f"{label} {k}: unknown name '{k}' (valid: {', '.join(names)})")
    out = {k: float(v) for k, v in values.items()}
    for k, v in out.items():
        if not math.isfinite(v):
            raise UsageError(f"{label} {k}: expected a finite number, found {v!r}")
    return out


def prepare_simulation(
    system: System,
    given: Mapping[str, Any],
    *,
    correct: bool = False,
    q0: Mapping[str, float] | None = None,
    p0: Mapping[str, float] | None = None,
    q0_label: str = "--q0",
    p0_label: str = "--p0",
    naming: Naming = CLI,
) -> SimulationSetup:
    """The gains, correction, start and field of a simulation of ``system`` (see the module docstring).

    Parameters
    ----------
    system
        A built system (its Kv already the one to use).
    given
        Gain name -> value (expression text or number); empty for the defaults.
    correct
        Integrate the corrected law (the file's C, else the minimum-norm C).
    q0, p0
        Initial coordinates and momenta by coordinate name.
    q0_label, p0_label
        Where they came from, for messages.
    naming
        How messages name the gains and the overrides (``--gain``, ``--set``; the API's
        ``gains``, ``ip.load(..., set=...)``; :mod:`idapbc_cli.base.naming`).
    """
    names = tuple(str(c) for c in system.q)
    corr = file_correction(system, force=correct, naming=naming)
    gains = default_gains(system, given, correction=corr, purpose="simulate", naming=naming)
    q0v, p0v = initial_state(names, system.qd_floats(), _named(q0 or {}, names, q0_label), _named(p0 or {}, names, p0_label))
    field = compile_field(system, gains, correction=None if corr is None else corr.C_float())
    return SimulationSetup(names, gains, corr, tuple(q0v), tuple(p0v), field)


@dataclass(frozen=True, eq=False)
class Simulation:
    """What ``ip.simulate`` returns: the summary of ``idapbc simulate`` and the samples.

    Attributes
    ----------
    system
        The system's name.
    coordinates
        The names of q.
    result
        The summary (:class:`idapbc_cli.analysis.simulate.SimulationResult`; ``as_dict()``
        is ``idapbc simulate --json``'s document without the correction).
    correction
        The corrected law's :class:`idapbc_cli.analysis.correction.Correction`, or None
        (``as_dict()`` writes it as ``{source, C, C_exact}``, as ``idapbc simulate --json`` does).
    t, x, u
        Read-only arrays: sample times (N,), states ``(q, p)`` (N, 2n) and inputs (N, m).
    """

    system: str
    coordinates: tuple[str, ...]
    result: SimulationResult
    correction: Any
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray

    @property
    def q(self) -> np.ndarray:
        """The coordinates, (N, n)."""
        return self.x[:, : len(self.coordinates)]

    @property
    def p(self) -> np.ndarray:
        """The momenta, (N, n)."""
        return self.x[:, len(self.coordinates) :]

    def as_dict(self) -> dict[str, Any]:
        """``idapbc.simulate/1``: the summary, with ``correction`` when the law is corrected."""
        doc: dict[str, Any] = self.result.as_dict()
        corr = self.correction
        if corr is not None:
            doc["correction"] = {"source": corr.source.value, "C": corr.as_dict()["C"], "C_exact": corr.C_text()}
        return doc

    def __repr__(self) -> str:
        r = self.result
        return short_repr("Simulation", [
            ("stop", r.stop_reason), ("t_end", r.t_end), ("final_distance", r.final_distance),
            ("max_abs_u", r.max_abs_u), ("Hd_decreased", r.Hd_decreased), ("samples", r.samples),
        ], lead=self.system)

    def __str__(self) -> str:
        return present.text(self)

    def _repr_markdown_(self) -> str:
        return present.markdown(self)


def _frozen(X: Any) -> np.ndarray:
    A = np.array(X, dtype=float)
    A.setflags(write=False)
    return A


def run_simulation(
    system: System,
    setup: SimulationSetup,
    t_final: float,
    *,
    samples: int = 2001,
    csv_file: IO[str] | None = None,
    progress: Callable[[float], None] | None = None,
) -> tuple[Simulation, np.ndarray, np.ndarray, np.ndarray]:
    """Integrate a prepared simulation (:func:`idapbc_cli.analysis.simulate.simulate`).

    Returns
    -------
    (Simulation, t, X, U)
    """
    from ..analysis.simulate import simulate

    result, T, X, U = simulate(
        setup.field, list(setup.q0), list(setup.p0), t_final, samples=samples, csv_file=csv_file,
        names=list(setup.names), progress=progress, gains=setup.gains,
    )  # fmt: skip
    sim = Simulation(system.name, setup.names, result, setup.correction, _frozen(T), _frozen(X), _frozen(U))
    return sim, T, X, U


def region_of(
    system: System,
    given: Mapping[str, Any],
    *,
    file: str,
    correct: bool = False,
    axes: Sequence[tuple[str, Sequence[float]]] | None = None,
    p0: Mapping[str, float] | None = None,
    horizon: float | None = None,
    u_max: float | None = None,
    p0_label: str = "--p0",
    grid_label: str = "--grid",
    naming: Naming = CLI,
) -> Any:
    """The region map of ``system``'s design (:func:`idapbc_cli.analysis.region.region_map`).

    The gains and correction as for a simulation (``naming`` as for
    :func:`prepare_simulation`); the linearization of the (corrected) law at the
    system's Kv gives the default horizon and the Lyapunov estimate.
    """
    from ..analysis.domain import law_domain
    from ..analysis.region import check_axes, linearization, region_map

    names = [str(c) for c in system.q]
    p0v = dict.fromkeys(names, 0.0)
    p0v.update(_named(p0 or {}, names, p0_label))
    axes_t = None
    if axes is not None:
        axes_t = [(a, tuple(float(x) for x in v)) for a, v in axes]
        check_axes(names, axes_t, grid_label)
    corr = file_correction(system, force=correct, naming=naming)
    gains = default_gains(system, given, correction=corr, purpose="map", naming=naming)
    field = compile_field(system, gains, correction=None if corr is None else corr.C_float())
    A = linearization(system, gains, None, corr)
    return region_map(
        field, A, file=file, system=system.name, coordinates=names, gains=gains,
        axes=axes_t, p0=[p0v[c] for c in names], horizon=horizon, u_max=u_max,
        domain=law_domain(system),  # a start that leaves it has diverged (the corrected law has the same)
    )  # fmt: skip
