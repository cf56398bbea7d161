"""What the compiled right-hand sides of ``--backend cyrk`` read, whichever compiler made
them (``simulate.kernels.llvm``, else numba's ``simulate.kernels.templates``): no compiler here, so
a run imports only the one it uses.

A right-hand side is a C callback of the signature CyRK's C++ solvers call,
``void(double* dy, double t, double* y, double* args)``. ``args`` carries ``p``, then the
formulation's options, then the address of the backend's control block, three doubles
that the callback reads and writes while CyRK runs: ``[stop, t, evaluations]``. It counts
its evaluations there (CyRK reports steps, not evaluations), notes the latest ``t`` (for a
progress bar), and when ``stop`` is set answers NaN, which ends the integration: that is
how a run on another thread is interrupted. (CyRK copies ``args``, so the block itself
cannot be in them.)
"""

from __future__ import annotations

import numpy as np

from simulate.formulations import get_formulation
from simulate.formulations.base import Kernels


def kernels_of(formulation: str) -> Kernels:
    """The compiled version that formulation ``formulation`` declares (``Formulation.kernels``)."""
    kernels = get_formulation(formulation).kernels
    if kernels is None:
        raise ValueError(f"formulation {formulation!r} declares no compiled version")
    return kernels


def control_block() -> np.ndarray:
    """A fresh ``[stop, t, evaluations]`` for one run."""
    return np.zeros(3)


def kernel_args(formulation, control: np.ndarray) -> np.ndarray:
    """The ``args`` vector for a formulation object: ``p``, its options, the address of
    ``control`` (bit for bit in a double). ``control`` must outlive the integration."""
    options = [formulation.settings[name] for name in formulation.kernels.options]
    address = np.array([control.ctypes.data], dtype=np.int64).view(np.float64)[0]
    return np.array([*formulation.p, *options, address], dtype=np.float64)
