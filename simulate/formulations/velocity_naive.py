"""``velocity-naive``: the source's failed first attempt, kept to show why it fails.

The velocity constraint ``G(q) dq/dt = 0`` takes the place of the acceleration constraint
as the last rows of the source's full linear system in ``[dq/dt, dv/dt, lam]``:

    [ I   0    0   ] [ dq/dt ]   [ v ]
    [ 0   M  -G^T  ] [ dv/dt ] = [ f ]
    [ G   0    0   ] [ lam   ]   [ 0 ]

Those rows involve only ``dq/dt``, which the kinematic rows ``dq/dt = v`` already fix:
the rows are linearly dependent and the ``lam`` columns are only in the Newton rows, so
nothing determines the reactions. The matrix is singular at every state. MATLAB and
Octave warn ("matrix singular to machine precision") and carry on with a meaningless
solution; driftlab stops with the explanation, or, with ``on_singular = lstsq``, carries
on with the least-squares solution so that the damage can be watched.
"""

import numpy as np

from simulate.errors import NumericalFailure
from simulate.formulations.base import Formulation, Kernels, Option


class VelocityNaive(Formulation):
    name = "velocity-naive"
    summary = "the source's failed attempt: G dq/dt = 0 as the last rows of the explicit system; singular"
    options = (Option("on_singular", "stop", "what to do with the singular system: stop with the diagnosis, "
                      "or carry on with a least-squares solve as MATLAB/Octave do", choices=("stop", "lstsq")),)
    kernels = Kernels("velocity-naive", system="least-squares")  # numpy's lstsq compiled by numba

    def _system(self, t, y):
        n, k, model, p = self.n, self.k, self.model, self.p
        q, v = self.split(y)
        G = model.constraint_matrix(t, q, p)
        A = np.zeros((2 * n + k, 2 * n + k))
        A[:n, :n] = np.eye(n)
        A[n:2 * n, n:2 * n] = model.mass_matrix(q, p)
        A[n:2 * n, 2 * n:] = -G.T
        A[2 * n:, :n] = G
        b = np.concatenate((v, model.forces(t, q, v, p), np.zeros(k)))
        return A, b

    def check_start(self, t, y):
        A, _ = self._system(t, y)
        size, rank = len(A), np.linalg.matrix_rank(A)
        if rank == size:
            return
        reactions = ", ".join(self.model.reactions)
        rows = "row, the velocity constraint G(q) dq/dt = 0, only involves" if self.k == 1 else \
            f"{self.k} rows, the velocity constraints G(q) dq/dt = 0, only involve"
        self.diagnosis = (
            f"the {size}x{size} system in [dq/dt, dv/dt, {reactions}] is singular "
            f"(rank {rank} of {size}, condition number {np.linalg.cond(A):.1e}): its last {rows} "
            f"dq/dt, which the kinematic rows dq/dt = v "
            f"already fix, so nothing determines {reactions}; "
            f"differentiate the constraint once more (--formulation acceleration) or solve it as a DAE "
            f"with the reactions as unknowns (--formulation velocity)")
        if self.settings["on_singular"] == "stop":
            raise NumericalFailure(f"velocity-naive: {self.diagnosis}")

    def _solution(self, t, y):
        A, b = self._system(t, y)
        return np.linalg.lstsq(A, b, rcond=None)[0]

    def rhs(self, t, y):
        return self._solution(t, y)[: 2 * self.n]

    def multipliers(self, t, y):
        return self._solution(t, y)[2 * self.n:]
