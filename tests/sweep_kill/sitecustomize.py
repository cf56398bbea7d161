"""Test hook of tests/test_sweep.py, on ``PYTHONPATH`` for the sweeps it starts (and its Dask
workers): a worker about to compute the point whose file name is ``$DRIFTLAB_TEST_KILL_POINT`` kills its
own process (SIGKILL), as an out-of-memory killer or a lost node would. With
``$DRIFTLAB_TEST_KILL_POINT_ONCE`` naming a marker file, it does so only while that file does not exist
(and creates it first). ``simulate.sweep`` knows nothing of it: the hook wraps its
``record_point`` (which a worker looks up by name) as the module is imported."""

import functools
import importlib.abc
import importlib.util
import os
import signal
import sys
from pathlib import Path

POINT, ONCE = "DRIFTLAB_TEST_KILL_POINT", "DRIFTLAB_TEST_KILL_POINT_ONCE"


def _kill_at(record_point):
    @functools.wraps(record_point)  # the same module and name: pickled by reference as before
    def killing(run, file):
        marker = os.environ.get(ONCE)
        if file == os.environ.get(POINT) and not (marker and os.path.exists(marker)):
            if marker:
                Path(marker).touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return record_point(run, file)

    return killing


class _WrapTheSweep(importlib.abc.MetaPathFinder):
    """Finds ``simulate.sweep`` as usual, and wraps its ``record_point`` once executed."""

    def find_spec(self, name, path, target=None):
        if name != "simulate.sweep":
            return None
        sys.meta_path.remove(self)  # the real finders from here on
        spec = importlib.util.find_spec(name)
        execute = spec.loader.exec_module

        def exec_module(module):
            execute(module)
            module.record_point = _kill_at(module.record_point)

        spec.loader.exec_module = exec_module
        return spec


if os.environ.get(POINT):
    sys.meta_path.insert(0, _WrapTheSweep())
