"""``acceleration``: the source's formulation (index 1).

The velocity constraint ``G v = 0`` is differentiated once, ``G dv/dt = gamma``, and
solved with Newton's equations for ``[dv/dt, lam]`` at every evaluation. The constraint
itself is then only implied: the integrator's errors in ``q`` and ``v`` are never pulled
back, so ``phi`` and ``G v`` drift.
"""

import numpy as np

from simulate.formulations.base import Formulation


class Acceleration(Formulation):
    name = "acceleration"
    summary = "index 1: Newton + the differentiated constraint G dv/dt = gamma (the source's); drifts"

    def _solution(self, t, y):
        q, v = self.split(y)
        return self.solve_augmented(t, q, v, self.model.gamma(t, q, v, self.p))

    def rhs(self, t, y):
        return np.concatenate((y[self.n:], self._solution(t, y)[: self.n]))

    def multipliers(self, t, y):
        return self._solution(t, y)[self.n:]
