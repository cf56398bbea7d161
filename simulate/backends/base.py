"""The backend contract, in the spirit of scipy's ``OdeSolver`` (and of Drake's declared
capabilities): one small base class whose attributes say what a backend runs, and one
subclass per backend module.

A backend integrates a formulation of one ``kind`` ("ode", "dae" or "step") by one of its
``methods``, handing the samples to a sink as it computes them. What it can and cannot
run is declared here, so that the run's validation (``refuse``), the command line's
``--backend`` choices and help, the default-backend rule and the studies' choice
are all read from the same place (``simulate.backends.BACKENDS``). A backend module
imports its integrator (scipy, SUNDIALS, a compiler) only inside ``solve``: the
declarations are read by ``simulate --help``, which loads no integrator.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from analyze.text import number
from simulate.errors import Interrupted, NumericalFailure, UsageError

ATOL_RANGE = (1e-300, 1e3)  # the absolute tolerances a backend takes unless it declares a narrower range
KIND_NAMES = {"dae": "a DAE", "ode": "an explicit ODE", "step": "a fixed-step method"}
INSTALL = "pip install 'driftlab[fast]'"


@dataclass
class Outcome:
    status: str  # "ok", "failed" or "interrupted"
    reason: str = ""
    stats: dict[str, int] = field(default_factory=dict)
    diagnosis: str = ""  # what the formulation found (e.g. a singular system it carried on with)
    warnings: list[str] = field(default_factory=list)  # e.g. a cable that would have gone slack
    sign_intervals: dict[str, list] = field(default_factory=dict)  # [[t0, t1], ...] per one-sided reaction
    path: Path | None = None  # where the recording went, if one was written


@dataclass
class Integration:
    """One integration as ``Backend.solve`` sees it: the request, and what the backend
    keeps up to date while it runs (``t`` reached, its statistics), from which the
    ``Outcome`` is made whichever way the run ends."""

    formulation: Any
    y0: np.ndarray
    duration: float
    method: str
    rtol: float | None
    atol: float | None
    on_samples: Callable[[np.ndarray, np.ndarray], None]
    sample_dt: float | None = None
    on_progress: Callable[[float], None] | None = None
    t: float = 0.0  # the time reached: an interruption is reported there
    stats: Any = field(default_factory=dict)  # what Backend.statistics turns into the Outcome's stats
    solver: Any = None  # the backend's solver object, where its statistics need it

    def progress(self, t: float) -> None:
        """``on_progress(t)``, if there is one: a safe point, which may raise ``Interrupted``."""
        if self.on_progress is not None:
            self.on_progress(t)


class Backend:
    """What every backend declares, and the one place where a run's end becomes an ``Outcome``."""

    name: ClassVar[str]
    summary: ClassVar[str]  # a phrase for --backend's help
    kind: ClassVar[str]  # the formulations' kind it integrates: "ode", "dae" or "step"
    methods: ClassVar[tuple[str, ...]]
    default_method: ClassVar[str]  # the first of methods unless declared
    # the formulations it runs (None: every one of its kind); a compiled backend reads them
    # from the formulations' declared kernels (formulations.base.Kernels), as a property
    formulations: ClassVar[tuple[str, ...] | None] = None
    compiled: ClassVar[bool] = False  # compiled kernels: the studies' choice where one takes the formulation
    reference: ClassVar[bool] = False  # the default for its kind (one per kind)
    packages: ClassVar[tuple[str, ...]] = ()  # the packages (import names) it needs, checked without importing them
    atol_range: ClassVar[tuple[float, float]] = ATOL_RANGE

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if not hasattr(cls, "default_method") and hasattr(cls, "methods"):
            cls.default_method = cls.methods[0]

    def refuse(self, formulation_class, method: str) -> None:
        """Raise ``UsageError`` (one line, naming the value) if this backend cannot integrate
        ``formulation_class`` by ``method``: its kind, its methods, its formulations, the
        packages it needs; a subclass adds what only it knows."""
        from simulate.backends import reference_backend

        kind, name = formulation_class.kind, formulation_class.name
        if kind != self.kind:
            raise UsageError(f"formulation {name!r} is {KIND_NAMES[kind]}, which backend {self.name!r} does not "
                             f"integrate (use {reference_backend(kind)!r})")
        if method not in self.methods:
            raise UsageError(f"unknown method {method!r} for formulation {name!r} (known: {', '.join(self.methods)})")
        if self.formulations is not None and name not in self.formulations:
            raise UsageError(f"backend {self.name!r} has no {'compiled ' if self.compiled else ''}formulation {name!r} "
                             f"(it has: {', '.join(self.formulations)}; use --backend {reference_backend(kind)})")
        needed = self.needs(formulation_class)
        self.require(needed, "" if needed == self.packages else f" for formulation {name!r}")

    def needs(self, formulation_class) -> tuple[str, ...]:
        """The packages a run of ``formulation_class`` needs: ``packages``, unless a backend knows better."""
        return self.packages

    def require(self, packages: tuple[str, ...], what: str) -> None:
        """Raise ``UsageError`` unless every one of ``packages`` is installed (``what``: for
        what it is needed, e.g. " for formulation 'projection'")."""
        from simulate.backends import installed, reference_backend

        if not all(installed(package) for package in packages):
            alternative = f" (or use --backend {reference_backend(self.kind)})" if self.compiled else ""
            raise UsageError(f"backend {self.name!r} needs {' and '.join(packages)}{what}: {INSTALL}{alternative}")

    def load(self) -> None:
        """Import the integrator: called when a run is prepared, before its recording is
        opened (an import is no safe point: a stop during a long one would lose the file)."""

    def runs_by_default(self, model, formulation_name: str, method: str | None) -> bool:
        """Whether a run that names no backend gets this one rather than its kind's
        reference (``run.default_backend``)."""
        return False

    def worth_compiling(self, formulation_class, model=None) -> bool:
        """Whether the studies run ``formulation_class`` here, where this (compiled) backend
        takes it: its kernels load at a cost the study's runs of it recoup (``model``: the
        study's model, where one is known)."""
        return True

    def check_plan(self, formulation, duration: float, sample_dt: float | None) -> None:
        """Raise ``UsageError`` for settings of a valid combination that this backend cannot
        carry out (a fixed step longer than the run, say); called before any work."""

    def block_rows(self, formulation) -> Callable[[np.ndarray, np.ndarray], np.ndarray] | None:
        """``rows(t, y)``: the recorded columns of a block of samples, compiled without the
        GIL, or None (then the run computes them from the formulation)."""
        return None

    def integrate(self, formulation, y0: np.ndarray, duration: float, *, method: str, rtol: float | None,
                  atol: float | None, on_samples: Callable[[np.ndarray, np.ndarray], None],
                  sample_dt: float | None = None, on_progress: Callable[[float], None] | None = None) -> Outcome:
        """Integrate from t = 0 to ``duration``. ``on_samples(t, y)`` receives the initial
        state, then every accepted step (or, with ``sample_dt``, the points of the uniform
        grid). ``on_progress(t)`` is called at safe points: it may raise ``Interrupted`` to
        end the run there. A ``NumericalFailure`` ends it as failed, with the samples so far."""
        if self.compiled:  # its kernels exist only for what it declares: checked also without a Run
            self.refuse(type(formulation), method)
        run = Integration(formulation, y0, duration, method, rtol, atol, on_samples, sample_dt, on_progress)
        try:
            self.solve(run)
        except NumericalFailure as failure:
            return Outcome("failed", str(failure), self.statistics(run))
        except Interrupted as stop:
            return Outcome("interrupted", f"interrupted by {stop} at t={number(run.t)}", self.statistics(run))
        return Outcome("ok", stats=self.statistics(run))

    def solve(self, run: Integration) -> None:
        """The integration itself: samples to ``run.on_samples``, ``run.t`` and
        ``run.stats`` kept up to date; raises ``NumericalFailure`` or ``Interrupted``."""
        raise NotImplementedError

    def statistics(self, run: Integration) -> dict:
        """The Outcome's ``stats`` from what ``solve`` kept in ``run``."""
        return dict(run.stats)


class NumbaVariant:
    """A reference backend's loop with its formulations' numerics compiled by numba (a mixin
    before that backend: ``class IdaNumba(NumbaVariant, Ida)``). It runs the formulations of
    its kind whose kernels declare ``kernel`` (a field of ``formulations.base.Kernels``)."""

    kernel: ClassVar[str]
    compiled = True
    reference = False
    packages = ("numba",)

    @property
    def formulations(self) -> tuple[str, ...]:
        from simulate.formulations import compiled_formulations

        return compiled_formulations(lambda cls: cls.kind == self.kind and getattr(cls.kernels, self.kernel) is not None)
