"""The former path of ``simulate.kernels.templates``, which tests/ import: the same module."""

import sys

from simulate.kernels import templates

sys.modules[__name__] = templates
