"""driftlab's simulator: constrained mechanical systems under several constraint
formulations, every run recorded to MCAP.

    >>> from simulate import Run, simulate
    >>> trajectory = simulate(Run(model="pendulum", rtol=1e-8, atol=1e-10))
    >>> trajectory.column("position_residual")   # x^2 + y^2 - l^2 at every step
"""

import importlib

# The names below are loaded when first used (PEP 562), so that importing the package is
# instant: the ``simulate`` command then takes Ctrl-C quietly while scipy loads (see cli.py).
_EXPORTS = {"Run": "simulate.run", "Trajectory": "simulate.run", "simulate": "simulate.run", "record": "simulate.run",
            "UsageError": "simulate.errors", "NumericalFailure": "simulate.errors"}

__all__ = ["Run", "Trajectory", "simulate", "record", "UsageError", "NumericalFailure"]


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'simulate' has no attribute {name!r}")
