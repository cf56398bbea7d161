"""Cost of one right-hand-side evaluation: driftlab's ``acceleration`` formulation against
the source's matrix code translated straight to numpy, timed side by side in one run."""

from __future__ import annotations

import timeit

import numpy as np

from benchmarks.source_translation import pendulum_eom, vehicle_eom
from simulate.formulations import Acceleration
from simulate.models import MODELS

STATES = {
    "pendulum": (0.7, np.array([0.6, 0.8, 1.2, -0.9]), pendulum_eom),
    "vehicle": (3.1, np.array([0.4, -0.3, 0.25, 0.9, -0.2, 0.15]), vehicle_eom),
}


def _per_call(fn, t, y, number: int, repeat: int) -> float:
    return min(timeit.repeat(lambda: fn(t, y), number=number, repeat=repeat)) / number


def run(quick: bool = False) -> list[dict]:
    number, repeat = (2_000, 3) if quick else (20_000, 7)
    results = []
    for name, (t, y, source) in STATES.items():
        model = MODELS[name]
        formulation = Acceleration(model, model.parameter_vector({}))
        np.testing.assert_allclose(formulation.rhs(t, y), source(t, y), rtol=1e-12, atol=1e-12)
        ours = _per_call(formulation.rhs, t, y, number, repeat)
        baseline = _per_call(source, t, y, number, repeat)
        results.append({"benchmark": f"rhs evaluation, {name}", "driftlab": ours * 1e6, "baseline": baseline * 1e6,
                        "unit": "us", "ratio": baseline / ours,
                        "against": "the source's eom translated line by line (np.linalg.solve)"})
    return results
