"""The compiled code of the compiled backends, from the model's own functions and the
formulations' declarations (``formulations.base.Kernels``):

- ``abi``: what every compiled right-hand side reads (its ``args`` and control block);
  no compiler, so a run imports only the one it uses;
- ``llvm``: the right-hand side and rows as LLVM IR translated from the model's
  functions, compiled by llvmlite (no numba to load);
- ``templates``: numba kernels composed from the model's functions, and the one template
  mechanism (``instantiate``) that ``steps`` (the fixed-step maps) and ``projection``
  (projection's RK45 loop) use too;
- ``dormand_prince`` (RK45's tableau) and ``step_control`` (the step-size controller), for
  the compiled loop and ``backends.explicit_rk`` alike.

Nothing here imports a backend: the backends (``simulate.backends``) call into this layer.
"""
