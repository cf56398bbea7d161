"""``projection``: the acceleration level, with the state put back on the constraint
manifold after every accepted step.

Positions first: Gauss-Newton on ``phi(q) = 0`` (where the model has a position
constraint), each step the smallest correction in the mass-weighted norm,

    [ M  G^T ] [ dq ]   [  0   ]
    [ G   0  ] [ mu ] = [ -phi ]

then velocities onto ``G v = 0`` the same way. Weighting by ``M`` makes the correction the
one of least kinetic energy, independent of units; it needs no inverse of ``M``, only the
augmented matrix the dynamics already requires, so it works for the vehicle's massless
chassis too (there the heading rate is fixed by the constraints alone). The integrator
then goes on from the corrected state (see ``backends.scipy_ivp``).
"""

from dataclasses import replace

import numpy as np

from analyze.text import number
from simulate.errors import NumericalFailure
from simulate.formulations.acceleration import Acceleration
from simulate.formulations.one_step import FixedPoint

MAX_ITERATIONS = 10


class Projection(Acceleration):
    name = "projection"
    summary = "acceleration level + projection onto phi = 0 and G v = 0 after every step; no drift"
    corrects_state = True
    kernels = replace(Acceleration.kernels, loop="projection")  # acceleration's rows, a compiled loop of its own

    def _least_change(self, t, q, rhs):
        """The correction ``d`` of least ``d^T M d`` with ``G d = rhs``, on the first
        ``len(rhs)`` rows of ``G`` (the holonomic ones, for a correction of ``phi``)."""
        model, p, n, k = self.model, self.p, self.n, len(rhs)
        G = model.constraint_matrix(t, q, p)[:k]
        A = np.zeros((n + k, n + k))
        A[:n, :n] = model.mass_matrix(q, p)
        A[:n, n:] = G.T
        A[n:, :n] = G
        try:
            return np.linalg.solve(A, np.concatenate((np.zeros(n), rhs)))[:n]
        except np.linalg.LinAlgError:  # G loses rank (the pendulum's mass at the pivot)
            raise NumericalFailure(f"the projection's linear system is singular at t={number(t)}") from None

    def project(self, t, y):
        model, p, n = self.model, self.p, self.n
        q, v = y[:n].copy(), y[n:].copy()
        if model.phi is not None:
            # Newton stops at round-off, or where its step stalls at the floor phi's own round-off
            # sets (links of a few metres: phi is known to ~1e-15 only, and the step never shrinks below)
            end = FixedPoint()
            for _ in range(MAX_ITERATIONS):
                position = model.phi(q, p)  # the holonomic rows of G; the velocity constraints' rows stay put
                step = self._least_change(t, q, np.concatenate((-position, np.zeros(self.k - len(position)))))
                q += step
                if end.done(step, q):
                    break
            else:
                raise NumericalFailure(f"projection onto phi = 0 did not converge at t={number(t)}")
        step = self._least_change(t, q, -(model.constraint_matrix(t, q, p) @ v))
        return np.concatenate((q, v + step))
