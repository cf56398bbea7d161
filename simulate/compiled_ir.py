"""The former path of ``simulate.kernels.llvm``, which tests/ import: the same module."""

import sys

from simulate.kernels import llvm

sys.modules[__name__] = llvm
