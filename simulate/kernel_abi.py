"""The former path of ``simulate.kernels.abi``, which tests/ import: the same module."""

import sys

from simulate.kernels import abi

sys.modules[__name__] = abi
