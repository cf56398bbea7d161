"""Integrators. A backend steps a formulation and hands the samples to a sink
(``base.Backend``, the contract); what every backend shares is here: the registry, the
sampling grid and the package checks (so that a backend imports no other backend, and
the compiled one no scipy)."""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from functools import cache

import numpy as np

from simulate.backends.base import Backend, Outcome
from simulate.errors import UsageError

GRID_BLOCK = 4096  # grid points evaluated from one step's dense output at a time (bounded memory)


class Registry(Mapping):
    """name -> backend (a ``base.Backend`` instance), each module imported when first looked
    up: the declarations are light, and the integrators load inside ``solve``."""

    def __init__(self, entries: dict[str, str]):
        self._entries: dict[str, str | type[Backend]] = dict(entries)  # name -> "module:Class", or the class
        self._loaded: dict[str, Backend] = {}

    def register(self, name: str, where: str | type[Backend]) -> None:
        """Add a backend: ``where`` is ``"package.module:ClassName"`` (imported when first
        looked up) or the class itself."""
        self._entries[name] = where
        self._loaded.pop(name, None)

    def unregister(self, name: str) -> None:
        del self._entries[name]
        self._loaded.pop(name, None)

    def __getitem__(self, name: str) -> Backend:
        if name not in self._loaded:
            where = self._entries[name]
            if isinstance(where, str):
                module, cls = where.split(":")
                where = getattr(importlib.import_module(module), cls)
            backend = where()
            if backend.name != name:
                raise ValueError(f"{where.__name__} declares the name {backend.name!r}, registered as {name!r}")
            self._loaded[name] = backend
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def of_kind(self, kind: str) -> list[Backend]:
        return [backend for backend in self.values() if backend.kind == kind]


BACKENDS = Registry({
    "scipy": "simulate.backends.scipy_ivp:Scipy",
    "ida": "simulate.backends.ida:Ida",
    "cyrk": "simulate.backends.cyrk_backend:Cyrk",
    "python": "simulate.backends.fixed_step:FixedStep",
    "numba": "simulate.backends.fixed_step_numba:NumbaFixedStep",
    "ida-numba": "simulate.backends.ida_numba:IdaNumba",
})


def get_backend(name: str) -> Backend:
    if name not in BACKENDS:
        raise UsageError(f"unknown backend {name!r} (known: {', '.join(BACKENDS)})")
    return BACKENDS[name]


def reference_backend(kind: str) -> str:
    """The reference backend of a formulation kind: the default where no faster one runs."""
    return next(backend.name for backend in BACKENDS.of_kind(kind) if backend.reference)


class _References(Mapping):
    """kind -> the reference backend's name, read from the registry when asked."""

    KINDS = ("ode", "dae", "step")

    def __getitem__(self, kind: str) -> str:
        if kind not in self.KINDS:
            raise KeyError(kind)
        return reference_backend(kind)

    def __iter__(self) -> Iterator[str]:
        return iter(self.KINDS)

    def __len__(self) -> int:
        return len(self.KINDS)


REFERENCE = _References()


def default_backend(model, formulation_class, method: str | None) -> str:
    """The backend of a run that names none: the first of its kind that says it runs it by
    default (``Backend.runs_by_default``: cyrk, where it compiles the run with llvmlite),
    otherwise the kind's reference."""
    for backend in BACKENDS.of_kind(formulation_class.kind):
        if not backend.reference and backend.runs_by_default(model, formulation_class.name, method):
            return backend.name
    return reference_backend(formulation_class.kind)


def fastest_backend(formulation_class, model=None) -> str:
    """The studies' choice (``simulate study`` and ``--long``, one rule): the first compiled
    backend of the formulation's kind that takes it by its default method (installed, and
    running it: its reference steps, docs/benchmarks.md) and finds it worth compiling
    (``Backend.worth_compiling``), otherwise the default rule's for ``model`` (without one,
    the reference)."""
    for backend in BACKENDS.of_kind(formulation_class.kind):
        if backend.compiled:
            try:
                backend.refuse(formulation_class, backend.default_method)
            except UsageError:
                continue
            if backend.worth_compiling(formulation_class, model):
                return backend.name
    if model is None:
        return reference_backend(formulation_class.kind)
    return default_backend(model, formulation_class, None)


def module_spec(module: str):
    """``module``'s import spec, found without importing it, or None. A package that is
    missing (or hidden from the import system) is absent, never an error: every backend
    that needs one refuses with a line naming the extra, and the default rule passes it by."""
    import importlib.util

    try:
        return importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None


def installed(module: str) -> bool:
    """Whether ``module`` can be imported (``module_spec``)."""
    return module_spec(module) is not None


@cache
def installed_version(package: str) -> str:
    """``package``'s installed version, read once per process: reading a package's metadata
    scans the installed packages (a millisecond), and a compiled run checks one every run."""
    import importlib.metadata  # here, not on import: the command line's help does without it

    return importlib.metadata.version(package)


def require_tested_version(package: str, tested: tuple[tuple[int, int], tuple[int, int]], needed_for: str) -> None:
    """Raise ``UsageError`` unless ``package``'s installed version is within ``tested``
    (``[low, high)`` as (major, minor)): for the few places that rely on a package's
    internals, which may change in any release."""
    installed = installed_version(package)
    major_minor = tuple(int(part) for part in installed.split(".")[:2])
    (low, high) = tested
    if not low <= major_minor < high:
        raise UsageError(f"{needed_for} relies on {package}'s internals, tested with {package} "
                         f"{'.'.join(map(str, low))} up to (not including) {'.'.join(map(str, high))}; "
                         f"this is {package} {installed}")


def grid_blocks(first_index: int, dt: float, t_new: float, finished: bool):
    """The grid times ``k * dt`` from ``first_index`` on that the step to ``t_new`` covered
    (on the last step, with room for rounding, so that the end of the run is not lost), in
    blocks of at most ``GRID_BLOCK``: one step of a run at rest can span the whole grid."""
    stop = t_new + (1e-9 * dt if finished else 0.0)
    last = int(stop / dt) + 1
    while last >= first_index and last * dt > stop:
        last -= 1
    for start in range(first_index, last + 1, GRID_BLOCK):
        yield np.arange(start, min(start + GRID_BLOCK, last + 1)) * dt


def grid_points(first_index: int, dt: float, t_new: float, finished: bool) -> np.ndarray:
    """The grid times of ``grid_blocks`` in one array."""
    blocks = list(grid_blocks(first_index, dt, t_new, finished))
    return np.concatenate(blocks) if blocks else np.empty(0)
