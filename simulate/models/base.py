"""The model contract: a constrained mechanical system as plain data and plain functions.

Every model is written in the same form (``docs/models.md``; models are declared with
``simulate.models.builder``, which generates these functions): coordinates ``q``,
velocities ``v = dq/dt``, constraint multipliers ``lam`` and

    M(q) dv/dt = f(t, q, v) + G(t, q)^T lam        (Newton)
    G(t, q) v = 0                                   (velocity constraint)
    G(t, q) dv/dt = gamma(t, q, v)                  (its time derivative)
    phi(q) = 0                                      (position constraint, if holonomic)

with ``G = dphi/dq`` where ``phi`` exists. A model knows physics only: nothing of
integrators, formulations or files. Its functions take floats and float arrays and the
parameter vector ``p`` last (floats in the order of ``Model.parameters``), so that they
can be compiled with numba unchanged: no Python objects in the hot path. In Python they
receive tuples and lists of floats (indexing those is several times cheaper than
indexing numpy arrays, which matters at a few microseconds per evaluation); compiled,
they receive float arrays. Matrices are built from nested tuples, ``np.array(((a, b),
(c, d)))``: from nested lists numba builds every list first, ten times slower (~150 ns
for a 3x3 matrix, most of a compiled evaluation).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from simulate.errors import UsageError


@dataclass(frozen=True)
class Parameter:
    name: str
    default: float
    help: str
    positive: bool = False  # must be > 0 (lengths, masses); otherwise any finite value
    # magnitudes beyond this are refused: far outside any mechanism, they only drive the
    # integrator into denormal step sizes or overflow
    limit: float = 1e6
    below: float = math.inf  # an exclusive upper bound of its own (a crank shorter than its rod)


@dataclass(frozen=True)
class BatchFunctions:
    """A model's functions evaluated over N samples at once: ``t`` has shape (N,), ``Q``,
    ``V`` (N, n), ``LAM`` (N, k); ``p`` is the parameter vector, as for the scalar ones."""

    mass_matrix: Callable  # (Q, p) -> (N, n, n)
    forces: Callable  # (t, Q, V, p) -> (N, n)
    constraint_matrix: Callable  # (t, Q, p) -> (N, k, n)
    gamma: Callable  # (t, Q, V, p) -> (N, k)
    physical_reactions: Callable  # (t, Q, V, LAM, p) -> (N, k)
    residual_values: Callable  # (t, Q, V, p) -> (N, r)
    extra_values: Callable  # (t, Q, V, p) -> (N, e)


STATE_LIMIT = 1e6  # the same for initial positions and velocities: v0 = 1e300 only overflows
@dataclass(frozen=True)
class Model:
    name: str
    summary: str
    parameters: tuple[Parameter, ...]
    coordinates: tuple[str, ...]  # names of q
    velocities: tuple[str, ...]  # names of v, same order
    reactions: tuple[str, ...]  # names of the physical reaction forces, one per constraint
    residuals: tuple[str, ...]  # names of the recorded constraint residuals
    extras: tuple[str, ...]  # other recorded quantities (energy, speed, driver inputs)
    default_rtol: float
    default_atol: float
    default_duration: float

    initial_state: Callable  # (p) -> (q0, v0): the default initial state
    mass_matrix: Callable  # (q, p) -> M, shape (n, n); may be singular (massless parts)
    forces: Callable  # (t, q, v, p) -> f, shape (n,)
    constraint_matrix: Callable  # (t, q, p) -> G, shape (k, n)
    gamma: Callable  # (t, q, v, p) -> gamma, shape (k,)
    physical_reactions: Callable  # (t, q, v, lam, p) -> reactions, shape (k,)
    residual_values: Callable  # (t, q, v, p) -> residuals
    residual_scales: Callable  # (q, v, p) -> the size a residual is measured against
    extra_values: Callable  # (t, q, v, p) -> extras
    phi: Callable | None = None  # (q, p) -> phi, shape (k,); None for non-holonomic models
    # reactions that a real device can only apply one way (a cable pulls, never pushes), with
    # what a negative value means; the model itself stays bilateral, the run flags the intervals
    one_sided_reactions: Mapping[str, str] = field(default_factory=dict)
    # what a recording says of the model (docs/model-description.md): the fields' roles, the
    # residuals and extras as formulas, the geometry to draw; JSON-ready
    description: Mapping | None = None
    batch: BatchFunctions | None = None  # the same functions over N samples at once (numpy)

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.coordinates + self.velocities

    @property
    def fields(self) -> tuple[str, ...]:
        """The recorded columns of one sample, in order."""
        return ("t",) + self.state_names + self.reactions + self.residuals + self.extras

    def parameter_vector(self, values: Mapping[str, float]) -> tuple[float, ...]:
        """Validated parameters as the float vector ``p`` the model functions take."""
        known = {prm.name for prm in self.parameters}
        for name in values:
            if name not in known:
                raise UsageError(f"unknown {self.name} parameter {name!r} (known: {', '.join(sorted(known))})")
        vector = []
        for prm in self.parameters:
            value = _finite(prm.name, values.get(prm.name, prm.default))
            if prm.positive and value <= 0:
                raise UsageError(f"{prm.name} must be > 0, got {value!r}")
            if abs(value) > prm.limit or (prm.positive and value < 1 / prm.limit):
                allowed = f"within [{1 / prm.limit:g}, {prm.limit:g}]" if prm.positive else f"at most {prm.limit:g} in size"
                raise UsageError(f"{prm.name} must be {allowed}, got {value!r}")
            if not value < prm.below:
                raise UsageError(f"{prm.name} must be < {prm.below:g}, got {value!r}")
            vector.append(value)
        return tuple(vector)

    def consistent_initial_state(self, p: tuple[float, ...], overrides: Mapping[str, float], t0: float = 0.0,
                                 tolerance: float = 1e-9) -> np.ndarray:
        """The initial state ``[q0, v0]``: the default with ``overrides`` applied, refused
        unless it satisfies every constraint (a state off the constraint manifold is not a
        state of this system)."""
        q0, v0 = self.initial_state(p)
        y0 = np.concatenate([q0, v0]).astype(float)
        for name, value in overrides.items():
            if name not in self.state_names:
                raise UsageError(f"unknown {self.name} state {name!r} (known: {', '.join(self.state_names)})")
            y0[self.state_names.index(name)] = _within(f"{name}0", _finite(f"{name}0", value), STATE_LIMIT)
        n = len(self.coordinates)
        q, v = y0[:n], y0[n:]
        residuals = self.residual_values(t0, q, v, p)
        scales = self.residual_scales(q, v, p)
        for name, value, scale in zip(self.residuals, residuals, scales):
            if abs(value) > tolerance * max(1.0, scale):
                state = ", ".join(f"{s}0={float(y):g}" for s, y in zip(self.state_names, y0))
                raise UsageError(f"inconsistent initial state ({state}): {name} = {value:.3g}, must be 0")
        return y0


def _within(name: str, value: float, limit: float) -> float:
    if abs(value) > limit:
        raise UsageError(f"{name} must be at most {limit:g} in size, got {value!r}")
    return value


def _finite(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise UsageError(f"{name} must be finite, got {value!r}")
    return value
