"""driftlab's simulator: constrained mechanical systems under several constraint
formulations, every run recorded to MCAP.

    >>> from simulate import Run, simulate
    >>> trajectory = simulate(Run(model="pendulum", rtol=1e-8, atol=1e-10))
    >>> trajectory.column("position_residual")   # x^2 + y^2 - l^2 at every step
"""

from simulate.errors import NumericalFailure, UsageError

_FROM_RUN = ("Run", "Trajectory", "record", "simulate")
_FROM_LOG = ("Description", "Simulator", "open_recording")  # the logging API (docs/logging.md)


def __getattr__(name: str):
    """``Run``, ``simulate`` etc. from ``simulate.run``, imported on first use: a command
    line that only asks for help (``simulate --help``) never loads the integrators."""
    if name in _FROM_RUN:
        from simulate import run

        return getattr(run, name)
    if name in _FROM_LOG:
        from simulate import log

        return getattr(log, name)
    raise AttributeError(f"module 'simulate' has no attribute {name!r}")


__all__ = ["Run", "Trajectory", "simulate", "record", "UsageError", "NumericalFailure", *_FROM_LOG]
