"""A DAE run that records every step and reports no progress (a study's or a sweep's point)
runs its whole horizon in one scikit-sundae call (``backends.ida._every_step_at_once``):
the same steps, counts and samples, bit for bit, as IDA one step a call, which a run with
progress reports keeps, and to which a run at once falls back past its memory limit."""

import numpy as np
import pytest

from simulate.backends import ida
from simulate.run import Run, simulate


def one_step_a_call(run, monkeypatch):
    with monkeypatch.context() as patch:
        patch.setattr(ida, "AT_ONCE_CALLS", 0)  # over the limit at the first call: the loop from the start
        return simulate(run)


@pytest.mark.parametrize("model, formulation, rtol, backend", [
    ("pendulum", "ggl", 1e-9, "ida"), ("vehicle", "velocity", 1e-8, "ida"),
    ("double-pendulum", "ggl", 1e-7, "ida-numba"), ("slider-crank", "velocity", 1e-6, "ida-numba")])
def test_a_run_at_once_takes_the_steps_of_one_step_a_call(model, formulation, rtol, backend, monkeypatch):
    if backend == "ida-numba":
        pytest.importorskip("numba")
    run = Run(model=model, formulation=formulation, rtol=rtol, duration=5.0, backend=backend)
    at_once, loop = simulate(run), one_step_a_call(run, monkeypatch)
    assert at_once.status == loop.status == "ok"
    assert at_once.stats == loop.stats and at_once.stats["steps"] > 100
    assert np.array_equal(at_once.rows, loop.rows)


def test_a_run_at_once_is_what_the_command_line_records(tmp_path, monkeypatch):
    """The command line reports progress, so it runs one step a call; a sweep's point (no
    progress) runs at once: the two recordings hold the same samples."""
    import analyze
    from simulate import record

    at_once_calls, progress = [], []
    original = ida._every_step_at_once
    monkeypatch.setattr(ida, "_every_step_at_once", lambda *a, **k: at_once_calls.append(1) or original(*a, **k))
    run = Run(model="pendulum", formulation="velocity", rtol=1e-6, duration=5.0, backend="ida")
    record(run, tmp_path / "at_once.mcap")
    assert at_once_calls == [1]
    record(run, tmp_path / "stepped.mcap", on_progress=progress.append)
    assert at_once_calls == [1] and progress[-1] == pytest.approx(5.0)  # the loop, one step a call
    at_once, stepped = (analyze.load(tmp_path / name).data for name in ("at_once.mcap", "stepped.mcap"))
    assert at_once.equals(stepped) and len(at_once) > 100
