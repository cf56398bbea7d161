"""SUNDIALS IDA with the DAE residual compiled by numba: ``--backend ida-numba``.

The same loop as ``backends.ida`` (the same IDA settings, evaluation count, progress
reports, interruption and failures); only the residual differs: ``ggl``'s or
``velocity``'s, compiled from the model's own functions (``simulate.kernels.templates``), which
is where a run on ``ida`` spends most of its time. It is the same equations, so the runs
agree to within the tolerance, not bit for bit (numpy's matrix products there, loops
here). The recorded rows are compiled too: the index-1 reactions that the DAE
formulations record, computed by the kernel of ``acceleration``'s rows.
numba is imported on the first run, so choosing another backend costs nothing.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from simulate.backends.base import NumbaVariant
from simulate.backends.ida import Ida
from simulate.formulations.base import Formulation
from simulate.formulations.dae import DaeFormulation


class IdaNumba(NumbaVariant, Ida):
    name = "ida-numba"
    summary = "IDA with the DAEs' residual compiled with numba: several times faster"
    kernel = "residual"  # the DAEs whose kernels declare a compiled residual (simulate.kernels.templates._dae_residual)

    def residual(self, formulation: DaeFormulation) -> Callable[[float, np.ndarray, np.ndarray, np.ndarray], bool]:
        from simulate.kernels.templates import dae_residual_function

        return dae_residual_function(formulation)

    def block_rows(self, formulation: Formulation) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """The recorded columns of a block of samples, compiled (``simulate.kernels.templates``)."""
        from simulate.kernels.templates import sample_rows_function

        return sample_rows_function(formulation.model, formulation)


BACKEND = IdaNumba()
FORMULATIONS = BACKEND.formulations  # the built-in ones
integrate, refuse = BACKEND.integrate, BACKEND.refuse  # the module's entry points, for callers that hold the module
