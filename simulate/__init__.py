"""driftlab's simulator: constrained mechanical systems under several constraint
formulations, every run recorded to MCAP.

    >>> from simulate import Run, simulate
    >>> trajectory = simulate(Run(model="pendulum", rtol=1e-8, atol=1e-10))
    >>> trajectory.column("position_residual")   # x^2 + y^2 - l^2 at every step
"""

from simulate.errors import NumericalFailure, UsageError
from simulate.run import Run, Trajectory, record, simulate

__all__ = ["Run", "Trajectory", "simulate", "record", "UsageError", "NumericalFailure"]
