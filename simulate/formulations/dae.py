"""The contract of the formulations that SUNDIALS IDA solves (``backends.ida``): a residual
``F(t, Y, dY/dt) = 0`` in the unknowns ``Y = [q, v, lam, ...]``, with the reactions as
algebraic unknowns instead of being eliminated through the differentiated constraint.

IDA's error test would also apply to the multipliers, which, in an index-2 system, it
cannot estimate reliably (their errors are of the order of the step, not of the
tolerance). SUNDIALS has ``IDASetSuppressAlg`` for this, which scikit-sundae does not
expose; as ODASSL does, the multipliers get an absolute tolerance so large that the test
never sees them. Their values are then only as good as the Newton iteration leaves them,
so the recorded reactions are recomputed from the state by the index-1 system.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from simulate.formulations.base import IndexOneMultipliers

UNCHECKED_ATOL = 1e10  # absolute tolerance that keeps a multiplier out of IDA's error test


class DaeFormulation(IndexOneMultipliers):
    kind = "dae"
    multiplier_sets: ClassVar[int] = 1  # how many multiplier vectors (lam; lam and mu) follow [q, v]

    @property
    def size(self) -> int:
        return 2 * self.n + self.multiplier_sets * self.k

    @property
    def algebraic_indices(self) -> list[int]:
        return list(range(2 * self.n, self.size))

    def absolute_tolerances(self, atol: float) -> np.ndarray:
        return np.concatenate((np.full(2 * self.n, atol), np.full(self.size - 2 * self.n, UNCHECKED_ATOL)))

    def consistent_start(self, t: float, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Y`` and ``dY/dt`` at the start: the accelerations and the reactions from the
        index-1 system (the state itself already satisfies the constraints)."""
        q, v = self.split(y)
        solution = self.solve_augmented(t, q, v, self.model.gamma(t, q, v, self.p))
        n, k = self.n, self.k
        Y = np.concatenate((y, solution[n:], np.zeros(self.size - 2 * n - k)))
        Yp = np.concatenate((y[n:], solution[:n], np.zeros(self.size - 2 * n)))
        return Y, Yp

    def newton_residual(self, t, Y, Yp, res) -> np.ndarray:
        """Fill the rows common to every form: ``dq/dt - v`` and Newton's
        ``M dv/dt - f - G^T lam``. Returns ``G`` for the constraint rows."""
        model, p, n, k = self.model, self.p, self.n, self.k
        q, v = Y[:n].tolist(), Y[n:2 * n].tolist()
        G = model.constraint_matrix(t, q, p)
        res[:n] = Yp[:n] - Y[n:2 * n]
        res[n:2 * n] = model.mass_matrix(q, p) @ Yp[n:2 * n] - model.forces(t, q, v, p) - G.T @ Y[2 * n:2 * n + k]
        return G

    def residual(self, t, Y, Yp, res) -> None:
        """Fill ``res`` with ``F(t, Y, dY/dt)`` in place, as IDA calls it."""
        raise NotImplementedError

