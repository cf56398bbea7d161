"""SUNDIALS IDA with the DAE residual compiled by numba: ``--backend ida-numba``.

The same loop as ``backends.ida`` (the same IDA settings, evaluation count, progress
reports, interruption and failures); only the residual differs: ``ggl``'s or
``velocity``'s, compiled from the model's own functions (``simulate.compiled``), which
is where a run on ``ida`` spends most of its time. It is the same equations, so the runs
agree to within the tolerance, not bit for bit (numpy's matrix products there, loops
here). The recorded rows are compiled too: the index-1 reactions that the DAE
formulations record, computed by the kernel of ``acceleration``'s rows.
numba is imported on the first run, so choosing another backend costs nothing.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from simulate.backends import Outcome, ida, installed
from simulate.backends.ida import ATOL_RANGE, DEFAULT_METHOD, KIND, METHODS  # noqa: F401 (the backend's contract)
from simulate.errors import UsageError
from simulate.formulations.base import Formulation
from simulate.formulations.dae import DaeFormulation

FORMULATIONS = ("ggl", "velocity")  # simulate.compiled.DAE_FORMULATIONS, named without importing numba


def refuse(formulation_class: type[Formulation], method: str) -> None:
    """Raise ``UsageError`` for a formulation this backend cannot integrate."""
    if formulation_class.name not in FORMULATIONS:
        raise UsageError(f"backend 'ida-numba' has no compiled formulation {formulation_class.name!r} "
                         f"(it has: {', '.join(FORMULATIONS)}; use --backend ida)")
    if not installed("numba"):
        raise UsageError("backend 'ida-numba' needs numba: pip install 'driftlab[fast]' (or use --backend ida)")


def integrate(formulation: DaeFormulation, y0: np.ndarray, duration: float, **settings) -> Outcome:
    """``ida.integrate`` (the same keyword arguments) with the compiled residual."""
    refuse(type(formulation), settings.get("method"))
    from simulate.compiled import dae_residual_function

    return ida.integrate(formulation, y0, duration, residual=dae_residual_function(formulation), **settings)


def block_rows(formulation: Formulation) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``rows(t, y)``: the recorded columns of a block of samples, compiled (``simulate.compiled``)."""
    from simulate.compiled import sample_rows_function

    return sample_rows_function(formulation.model, formulation)
