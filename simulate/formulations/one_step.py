"""The contract of the fixed-step formulations (``backends.fixed_step``): a one-step map
``(t, q, v) -> (t + h, q', v')`` that is itself the integrator, as structure-preserving
methods are (RATTLE keeps the constraints and the symplectic structure exactly, which no
general-purpose integrator wrapped around a formulation can).

The step ``h`` is the formulation's option ``step`` (``--step``); tolerances do not apply.
The recorded reactions are the index-1 system's at each recorded state, as for the DAE
formulations: the multipliers of the step itself belong to its half steps.
"""

from __future__ import annotations

import numpy as np

from analyze.text import number
from simulate.errors import NumericalFailure
from simulate.formulations.base import IndexOneMultipliers, Option

STEP = Option("step", 0.01, "fixed step h [s] of a fixed-step formulation (rattle)")
NEWTON_ITERATIONS = 50  # a step that needs more has left the region where the constraint is solvable


class OneStepFormulation(IndexOneMultipliers):
    kind = "step"
    options = (STEP,)

    def __init__(self, model, p, **options):
        super().__init__(model, p, **options)
        self.force_evaluations = 0  # the backend reports them as nfev
        self._carried = None  # (t, q, v, f): the last force of a step, the first of the next (as Verlet reuses it)

    def _forces(self, t, q, v):
        """The applied force at (t, q, v), reusing the previous step's last evaluation where it
        was made at this very state."""
        if self._carried is not None:
            t_c, q_c, v_c, f = self._carried
            if t_c == t and np.array_equal(q_c, q) and np.array_equal(v_c, v):
                return f
        self.force_evaluations += 1
        return self.model.forces(t, q.tolist(), v.tolist(), self.p)

    @property
    def step_size(self) -> float:
        return self.settings["step"]

    def step(self, t: float, t_next: float, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state at ``t_next`` from the state at ``t`` (the times are given, not the step,
        so that the end of one step is the start of the next to the bit)."""
        raise NotImplementedError

    def solve(self, A: np.ndarray, b: np.ndarray, what: str, t: float) -> np.ndarray:
        try:
            return np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            raise NumericalFailure(f"{what} is singular at t={number(t)}") from None


EPS = np.finfo(float).eps


def fixed_point_done(change, size, previous: float) -> tuple[bool, float]:
    """The end of a fixed-point iteration: a change at round-off, or one that stopped
    shrinking within a thousand round-offs of it (the iteration has reached the floor that
    the round-off of its own linear solves sets, where it can only wander). Returns (done,
    the largest change: ``previous`` next time). Plain loops, so that numba compiles this
    very function for the kernels (``simulate.kernels.steps``); a NaN is the largest, as
    for ``np.max``, so that a step gone non-finite never counts as converged."""
    largest, scale = 0.0, 0.0
    for i in range(len(change)):
        value, magnitude = abs(change[i]), abs(size[i])
        if value > largest or value != value:
            largest = value
        if magnitude > scale or magnitude != magnitude:
            scale = magnitude
    floor = 4 * EPS * (scale if scale > 1.0 else 1.0)
    return largest <= floor or (largest >= previous and largest <= 1e3 * floor), largest


class FixedPoint:
    """``fixed_point_done`` that keeps its ``previous`` change itself."""

    def __init__(self):
        self.previous = np.inf

    def done(self, change: np.ndarray, size: np.ndarray) -> bool:
        done, self.previous = fixed_point_done(change, size, self.previous)
        return done
