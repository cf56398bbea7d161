"""Integrators. A backend steps a formulation and hands the samples to a sink; what every
backend shares is here: the ``Outcome`` of an integration and the sampling grid (so that a
backend imports no other backend, and the compiled one no scipy)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from simulate.errors import UsageError

# scipy's integrators that backends.scipy_ivp steps, by name (here, so that the command
# line can list them without importing scipy)
SCIPY_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
GRID_BLOCK = 4096  # grid points evaluated from one step's dense output at a time (bounded memory)


@dataclass
class Outcome:
    status: str  # "ok", "failed" or "interrupted"
    reason: str = ""
    stats: dict[str, int] = field(default_factory=dict)
    diagnosis: str = ""  # what the formulation found (e.g. a singular system it carried on with)
    warnings: list[str] = field(default_factory=list)  # e.g. a cable that would have gone slack
    sign_intervals: dict[str, list] = field(default_factory=dict)  # [[t0, t1], ...] per one-sided reaction
    path: Path | None = None  # where the recording went, if one was written


def installed(module: str) -> bool:
    """Whether ``module`` can be imported, found without importing it. A package that is
    missing (or hidden from the import system) is absent, never an error: every backend
    that needs one refuses with a line naming the extra, and the default rule passes it by."""
    import importlib.util

    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def require_tested_version(package: str, tested: tuple[tuple[int, int], tuple[int, int]], needed_for: str) -> None:
    """Raise ``UsageError`` unless ``package``'s installed version is within ``tested``
    (``[low, high)`` as (major, minor)): for the few places that rely on a package's
    internals, which may change in any release."""
    import importlib.metadata  # here, not on import: the command line's help does without it

    installed = importlib.metadata.version(package)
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
