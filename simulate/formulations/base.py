"""The formulation contract, in the spirit of scipy's ``OdeSolver``: one small base class,
one module per formulation.

A formulation turns a model (``simulate.models.base.Model``) into something an integrator
can step. The explicit ones here give ``dy/dt = rhs(t, y)`` for the state ``y = [q, v]``;
they use the model's functions only, so any model works with any formulation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from analyze.text import number
from simulate.errors import NumericalFailure, UsageError, positive_number
from simulate.formulations.elimination import solve_in_place
from simulate.models.base import Model


@dataclass(frozen=True)
class Option:
    """A formulation's setting: a finite number > 0 within ``limits``, or one of ``choices``."""

    name: str
    default: float | str
    help: str
    choices: tuple[str, ...] = ()
    # as for the models' parameters: far beyond these, a gain only overflows (omega^2 = inf
    # makes every derivative NaN) or stalls the integrator
    limits: tuple[float, float] = (1e-6, 1e6)

    def parse(self, value) -> float | str:
        if self.choices:
            if value not in self.choices:
                raise UsageError(f"{self.name} must be one of {', '.join(self.choices)}, got {value!r}")
            return value
        return positive_number(self.name, value, self.limits)


@dataclass(frozen=True)
class Kernels:
    """What a formulation's compiled code is made of, declared beside its Python (the
    compiled backends read it: which formulations they take, and how to build them).
    Formulations that declare the same ``name`` share their compiled code (projection and
    the DAEs record acceleration's rows)."""

    name: str  # the compiled code's (and its cache files') name
    system: str = "augmented"  # the right-hand side's: "augmented" [M -G^T; G 0], or "least-squares" (singular)
    options: tuple[str, ...] = ()  # the settings the kernels read after p, in this order
    feedback: bool = False  # Baumgarte's feedback on the constraint rows
    translated: bool = False  # by llvmlite (simulate.kernels.llvm) where the model translates; else by numba
    loop: str | None = None  # an integration loop of its own (projection's, simulate.kernels.projection)
    residual: str | None = None  # a DAE's residual: "index-2" or "stabilized" (ggl's mu and phi rows)
    step: str | None = None  # a fixed-step map's template (simulate.kernels.steps.TEMPLATES)
    failures: tuple[str, ...] = ()  # the step kernel's failure codes 1, 2, ... as messages


ACCELERATION_KERNELS = Kernels("acceleration", translated=True)


class Formulation:
    name: ClassVar[str]
    summary: ClassVar[str]
    options: ClassVar[tuple[Option, ...]] = ()
    kind: ClassVar[str] = "ode"  # "ode": rhs(t, y) for scipy's solvers; "dae": see formulations.dae
    needs_position_constraint: ClassVar[bool] = False
    corrects_state: ClassVar[bool] = False  # True where ``project`` changes the state
    kernels: ClassVar[Kernels | None] = None  # its compiled version, if it has one

    @classmethod
    def refusal(cls, model: Model) -> str | None:
        """Why this formulation cannot take ``model``, or None if it can."""
        if cls.needs_position_constraint and model.phi is None:
            return (f"formulation {cls.name!r} needs a position constraint phi(q) = 0, "
                    f"which the {model.name} (non-holonomic) does not have")
        return None

    def __init__(self, model: Model, p: tuple[float, ...], **options):
        refused = self.refusal(model)
        if refused:
            raise UsageError(refused)
        known = {opt.name: opt for opt in self.options}
        for name in options:
            if name not in known:
                raise UsageError(f"formulation {self.name!r} has no option {name!r}"
                                 f" (it has: {', '.join(known) or 'none'})")
        self.model = model
        self.p = p
        self.diagnosis = ""  # what the formulation found out about the model, recorded with the run
        self.n = len(model.coordinates)
        self.k = len(model.reactions)
        self.settings = {opt.name: opt.parse(options.get(opt.name, opt.default)) for opt in self.options}

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt at (t, y)."""
        raise NotImplementedError

    def multipliers(self, t: float, y: np.ndarray) -> np.ndarray:
        """The constraint multipliers ``lam`` at (t, y), for recording the reactions."""
        raise NotImplementedError

    def batch_multipliers(self, batch, t: np.ndarray, Q: np.ndarray, V: np.ndarray) -> np.ndarray | None:
        """``lam`` of N samples at once, ``(N, k)``, from the model's batch functions
        (``model.batch``); None where this formulation has no block-wise form (then the
        samples are taken one by one with ``multipliers``)."""
        return None

    def check_start(self, t: float, y: np.ndarray) -> None:
        """Called once before integrating; raises ``NumericalFailure`` if the formulation
        cannot work at all for this model."""

    def project(self, t: float, y: np.ndarray) -> np.ndarray | None:
        """Called after every accepted step: a corrected state, or None to keep ``y``."""
        return None

    def split(self, y: np.ndarray) -> tuple[list[float], list[float]]:
        """``q`` and ``v`` of a state, as the plain floats model functions are cheapest on."""
        state = y.tolist()
        return state[:self.n], state[self.n:]

    def solve_augmented(self, t: float, q, v, gamma) -> np.ndarray:
        """Solve ``[M -G^T; G 0] [dv/dt; lam] = [f; gamma]`` (the source's linear system,
        without its trivial rows ``dq/dt = v``) and return ``[dv/dt, lam]``."""
        return np.array(self._augmented_solution(t, q, v, gamma))

    def _augmented_solution(self, t: float, q, v, gamma) -> list[float]:
        """``solve_augmented``'s solution as a list."""
        model, p, k = self.model, self.p, self.k
        G = model.constraint_matrix(t, q, p).tolist()
        # the system as the compiled kernels build it, solved by the same elimination, so that
        # both backends' right-hand sides are equal bit for bit (docs/compiled.md)
        A = [row + [-G[i][j] for i in range(k)] for j, row in enumerate(model.mass_matrix(q, p).tolist())]
        A += [row + [0.0] * k for row in G]
        b = model.forces(t, q, v, p).tolist() + (gamma if isinstance(gamma, list) else gamma.tolist())
        if not solve_in_place(A, b):
            raise NumericalFailure(f"the augmented system [M -G^T; G 0] is singular at t={number(t)}")
        return b

    def batch_solve_augmented(self, batch, t, Q, V, C) -> np.ndarray:
        """``solve_augmented`` for N samples at once (``C``: the constraint rows' right-hand
        sides, ``(N, k)``): ``[dv/dt, lam]``, ``(N, n + k)``, by one stacked
        ``np.linalg.solve``, which raises ``LinAlgError`` if any system is singular."""
        n, p = self.n, self.p
        G = batch.constraint_matrix(t, Q, p)
        A = np.zeros((len(t), n + self.k, n + self.k))
        A[:, :n, :n] = batch.mass_matrix(Q, p)
        A[:, :n, n:] = -np.swapaxes(G, 1, 2)
        A[:, n:, :n] = G
        b = np.concatenate((batch.forces(t, Q, V, p), C), axis=1)
        return np.linalg.solve(A, b[:, :, None])[:, :, 0]


class IndexOneMultipliers(Formulation):
    """Formulations whose own multipliers are not the recorded reactions (a DAE's are only
    as good as its Newton iteration leaves them, a one-step map's belong to its half
    steps): they record the index-1 system's, ``[M -G^T; G 0] [dv/dt; lam] = [f; gamma]``
    at each recorded state, and block-wise from the model's batch functions."""

    def multipliers(self, t, y):
        q, v = self.split(y)
        return self.solve_augmented(t, q, v, self.model.gamma(t, q, v, self.p))[self.n:]

    def batch_multipliers(self, batch, t, Q, V):
        return self.batch_solve_augmented(batch, t, Q, V, batch.gamma(t, Q, V, self.p))[:, self.n:]


class AugmentedFormulation(Formulation):
    """Explicit formulations that solve the augmented system at every evaluation; they
    differ only in the right-hand side of its constraint rows."""

    def constraint_rhs(self, t, q, v) -> np.ndarray:
        """The right-hand side of ``G dv/dt = ...``."""
        return self.model.gamma(t, q, v, self.p)

    def _solution(self, t, y):
        q, v = self.split(y)
        return self.solve_augmented(t, q, v, self.constraint_rhs(t, q, v))

    def rhs(self, t, y):
        q, v = self.split(y)
        return np.array(v + self._augmented_solution(t, q, v, self.constraint_rhs(t, q, v))[:self.n])

    def multipliers(self, t, y):
        return self._solution(t, y)[self.n:]

    def batch_constraint_rhs(self, batch, t, Q, V) -> np.ndarray:
        """``constraint_rhs`` of N samples at once, ``(N, k)``."""
        return batch.gamma(t, Q, V, self.p)

    def batch_multipliers(self, batch, t, Q, V):
        return self.batch_solve_augmented(batch, t, Q, V, self.batch_constraint_rhs(batch, t, Q, V))[:, self.n:]
