"""``velocity``: Newton's equations and the velocity constraint itself, solved as a DAE of
index 2 with the reactions as unknowns (SUNDIALS IDA):

    dq/dt = v,    M dv/dt = f + G^T lam,    G v = 0

What ``velocity-naive`` tried, done right: the reactions are unknowns of an implicit
system, so nothing has to determine them explicitly. ``G v = 0`` holds at every step to
the Newton tolerance; the position constraint is not part of the system, so for the
pendulum ``phi`` still drifts, slowly (its derivative is held at zero, not its value).
"""

from dataclasses import replace

from simulate.formulations.base import ACCELERATION_KERNELS
from simulate.formulations.dae import DaeFormulation


class Velocity(DaeFormulation):
    name = "velocity"
    summary = "index 2 DAE: Newton + G v = 0 with the reactions as unknowns (IDA); G v held, phi drifts"
    kernels = replace(ACCELERATION_KERNELS, residual="index-2")  # the recorded rows are acceleration's

    def residual(self, t, Y, Yp, res):
        n = self.n
        G = self.newton_residual(t, Y, Yp, res)
        res[2 * n:] = G @ Y[n:2 * n]
