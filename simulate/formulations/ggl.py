"""``ggl``: the Gear-Gupta-Leimkuhler stabilized index-2 form (SUNDIALS IDA), for models
with a position constraint:

    dq/dt = v + G^T mu,    M dv/dt = f + G^T lam,    G v = 0,    phi(q) = 0

Both constraints are equations of the system; the extra multiplier ``mu`` makes room for
the position constraint (on the exact solution ``mu = 0``: it only absorbs the
integrator's errors, pushing ``q`` back onto ``phi = 0``).
"""

from dataclasses import replace

from simulate.formulations.base import ACCELERATION_KERNELS
from simulate.formulations.dae import DaeFormulation


class GGL(DaeFormulation):
    name = "ggl"
    summary = "stabilized index 2 DAE (Gear-Gupta-Leimkuhler): G v = 0 and phi = 0 both held (IDA)"
    needs_position_constraint = True
    multiplier_sets = 2
    kernels = replace(ACCELERATION_KERNELS, residual="stabilized")  # the recorded rows are acceleration's

    def residual(self, t, Y, Yp, res):
        n, k = self.n, self.k
        G = self.newton_residual(t, Y, Yp, res)
        res[:n] -= G.T @ Y[2 * n + k:]
        res[2 * n:2 * n + k] = G @ Y[n:2 * n]
        phi = self.model.phi(Y[:n].tolist(), self.p)  # the holonomic constraints are G's first rows
        res[2 * n + k:2 * n + k + len(phi)] = phi
        res[2 * n + k + len(phi):] = Y[2 * n + k + len(phi):]  # no position constraint: mu = 0
