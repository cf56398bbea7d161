"""Every formulation against the documented bounds on its residuals (tests/residual_bounds.py,
the one table that docs/formulations.md shows too)."""

import functools
from pathlib import Path

import numpy as np
import pytest
from residual_bounds import BOUNDS, HORIZON, markdown_table

from simulate import Run, simulate

FORMULATIONS_PAGE = Path(__file__).resolve().parents[1] / "docs" / "formulations.md"


@functools.lru_cache(maxsize=None)
def long_run(model, formulation, rtol):
    return simulate(Run(model=model, formulation=formulation, rtol=rtol, atol=rtol * 1e-3, duration=HORIZON[model]))


def residual(run, name):
    if name == "energy_drift":
        energy = run.column("energy")
        return energy - energy[0]
    return run.column(name)


def quarter_maxima(t, r):
    T = t[-1]
    return [np.max(np.abs(r[(t >= i * T / 4) & (t <= (i + 1) * T / 4)])) for i in range(4)]


CASES = sorted({(b.model, b.formulation, rtol) for b in BOUNDS for rtol in b.rtols})


@pytest.mark.parametrize("model, formulation, rtol", CASES, ids=[f"{m}-{f}-{r:g}" for m, f, r in CASES])
def test_residuals_within_their_documented_bounds(model, formulation, rtol):
    run = long_run(model, formulation, rtol)
    assert run.status == "ok"
    t = run.column("t")
    assert t[-1] == HORIZON[model]
    for bound in (b for b in BOUNDS if (b.model, b.formulation) == (model, formulation) and rtol in b.rtols):
        r = residual(run, bound.residual)
        assert np.max(np.abs(r)) < bound.limit(rtol), (bound.residual, np.max(np.abs(r)), bound.below)
        first, *later = quarter_maxima(t, r)
        if bound.growth == "grows":
            assert later[-1] > 1.5 * first, (bound.residual, first, later)
            assert later[-1] > 10 * rtol * 1e-3, bound.residual  # far above the round-off floor
        elif bound.growth == "bounded":
            assert max(later) <= 1.5 * first, (bound.residual, first, later)


def test_the_formulations_page_shows_the_bounds_table():
    assert markdown_table() in FORMULATIONS_PAGE.read_text(), \
        "docs/formulations.md's bounds table differs from tests/residual_bounds.py"


def test_every_bound_names_a_recorded_residual():
    for bound in BOUNDS:
        assert bound.residual in {"position_residual", "velocity_residual", "energy_drift", "rear_axle_residual",
                                  "front_axle_residual"}
        assert bound.limit(1e-6) > 0 and bound.growth in ("grows", "bounded", "")
