"""``acceleration``: the source's formulation (index 1).

The velocity constraint ``G v = 0`` is differentiated once, ``G dv/dt = gamma``, and
solved with Newton's equations for ``[dv/dt, lam]`` at every evaluation. The constraint
itself is then only implied: the integrator's errors in ``q`` and ``v`` are never pulled
back, so ``phi`` and ``G v`` drift.
"""

from simulate.formulations.base import ACCELERATION_KERNELS, AugmentedFormulation


class Acceleration(AugmentedFormulation):
    name = "acceleration"
    summary = "index 1: Newton + the differentiated constraint G dv/dt = gamma (the source's); drifts"
    kernels = ACCELERATION_KERNELS
