"""Imported by a local sweep's forkserver before it forks the first worker (``sweep._pool``):
the integrators, the recorder and the compiled kernels of the sweep's runs are loaded here,
once, and every worker is forked with them, rather than each worker importing and loading
its own copies (about 2 s of CPU time a worker for the default study). The runs come in
``$DRIFTLAB_SWEEP_PRELOAD`` (JSON: one per kind of run, ``sweep.preload_runs``), each run
here on a short horizon. Nothing here may fail the forkserver: a run that cannot be done
is left to its worker, which reports it."""

from __future__ import annotations

import json
import os
import warnings

ENVIRONMENT = "DRIFTLAB_SWEEP_PRELOAD"
HORIZON = 0.01  # s: a few steps load every kernel a run uses (a fixed-step formulation's step is shorter)


def _preload() -> None:
    try:
        runs = json.loads(os.environ.get(ENVIRONMENT) or "[]")
    except ValueError:
        return
    if not runs:
        return
    import numpy as np

    import simulate.recording  # noqa: F401 -- mcap and protobuf, which every worker's recording needs
    from simulate.run import Run, simulate

    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        for settings in runs:
            try:
                simulate(Run(**settings, duration=HORIZON))
            except Exception:  # noqa: BLE001 -- the worker's own run will say what is wrong
                pass


_preload()
