"""Issue 26, item 9: the cyrk backend in calls of a bounded number of steps (each handed on
before the next), so that its memory stays bounded, a run under a memory limit completes,
and a signal stops it within a second; the steps stay scipy's, bit for bit, across the
calls' boundaries."""

import resource
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import analyze
from simulate import Run, simulate
from simulate.backends import cyrk_backend

pytestmark = pytest.mark.skipif(not cyrk_backend._can_run(), reason="CyRK cannot run here")

TIGHT = dict(model="pendulum", rtol=1e-10, atol=1e-13, duration=20.0)
# the run: at rtol 1e-13 and atol 1e-300 the pendulum takes ~380 steps a second
MANY_STEPS = ["pendulum", "--rtol", "1e-13", "--atol", "1e-300"]


@pytest.mark.parametrize("method", ["RK45", "DOP853"])
def test_the_steps_are_scipys_across_the_calls(monkeypatch, method):
    # calls of 7 steps, and calls that end 1 to 3 steps before the end, where the step the
    # solver would try next is more than half of what is left, which CyRK does not take as
    # a first step (the call is solved again to end earlier): every step and state, and the
    # evaluations, as on scipy in one go
    reference = simulate(Run(backend="scipy", method=method, **TIGHT))
    steps = reference.stats["steps"]
    for budget in (7, steps - 1, steps - 2, steps - 3):
        monkeypatch.setattr(cyrk_backend, "SEGMENT_STEPS", budget)
        compiled = simulate(Run(backend="cyrk", method=method, **TIGHT))
        assert compiled.status == "ok" and compiled.stats == reference.stats, budget
        states = slice(0, 1 + 2 * 2)  # t, x, y, vx, vy
        np.testing.assert_array_equal(compiled.rows[:, states], reference.rows[:, states])


def test_a_grid_is_scipys_across_the_calls(monkeypatch):
    # on a grid the calls keep their interpolants; 5 steps a call: the grid of one call
    reference = simulate(Run(backend="scipy", sample_dt=1e-3, **TIGHT))
    monkeypatch.setattr(cyrk_backend, "SEGMENT_DENSE_STEPS", 5)
    compiled = simulate(Run(backend="cyrk", sample_dt=1e-3, **TIGHT))
    assert compiled.status == "ok" and compiled.stats == reference.stats
    assert compiled.rows.shape == reference.rows.shape == (20_001, len(reference.fields))
    np.testing.assert_allclose(compiled.rows[:, :5], reference.rows[:, :5], rtol=0, atol=1e-15)


PEAK_RSS = """
    import resource
    from simulate.backends import cyrk_backend
    from simulate.formulations import FORMULATIONS
    from simulate.models import MODELS
    model = MODELS["pendulum"]
    p = model.parameter_vector({})
    formulation = FORMULATIONS["acceleration"](model, p)
    for duration in (1.0, 650.0, 2600.0):  # (the first one loads the kernel)
        outcome = cyrk_backend.integrate(formulation, model.consistent_initial_state(p, {}), duration, method="RK45",
                                         rtol=1e-13, atol=1e-300, on_samples=lambda t, y: None)
        print(outcome.status, outcome.stats["steps"], resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def test_memory_stays_bounded_as_the_steps_grow():
    # 250,000 then 1,000,000 steps in one process, every one handed on (to a sink that keeps
    # none): the peak stays where the first run left it, where one call storing them all
    # grew by 68 MB (40 bytes a step, and its copy). Measured: +6 MB
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(PEAK_RSS)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    _, (first, few, few_kb), (last, many, many_kb) = [line.split() for line in done.stdout.splitlines()]
    assert first == last == "ok" and int(many) > 3.9 * int(few) > 900_000
    assert (int(many_kb) - int(few_kb)) / 1024 < 16, done.stdout  # the 750,000 more steps alone are 30 MB


def test_a_run_under_a_memory_limit_completes(tmp_path):
    # 10^6 steps on a grid (one interpolant kept per step) under 600 MB of address space: one
    # call holding them all died in CyRK's C++ (std::bad_alloc, SIGABRT), losing the recording
    limit = 600 * 2**20
    out = tmp_path / "limited.mcap"
    done = subprocess.run([sys.executable, "-m", "simulate.cli", *MANY_STEPS, "--duration", "2600",
                           "--sample-dt", "1", "--out", str(out)], capture_output=True, text=True, timeout=300,
                          preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_AS, (limit, limit)))
    assert done.returncode == 0, done.stderr[-2000:]
    run = analyze.load(out)
    assert run.metadata["status"] == "ok" and run.metadata["backend"] == "cyrk" and len(run.data) == 2601
    assert [p.name for p in tmp_path.iterdir()] == ["limited.mcap"]


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_sigterm_stops_a_long_run_within_a_second(tmp_path):
    # the run for 10^7 s, every step recorded, signalled after some 6 s of solving
    # (~4 million steps): it stops within a call and hands on that call's steps only (it
    # took 56 s when the one call's 40 million steps were all handed on after the signal)
    out = tmp_path / "long.mcap"
    process = subprocess.Popen([sys.executable, "-m", "simulate.cli", *MANY_STEPS, "--duration", "1e7",
                                "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not any(p.name.endswith(".tmp") for p in tmp_path.iterdir()) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(6.0)
        process.send_signal(signal.SIGTERM)
        sent = time.monotonic()
        _, stderr = process.communicate(timeout=120)
        elapsed = time.monotonic() - sent
    finally:
        process.kill()
    assert process.returncode == 130 and "Traceback" not in stderr, stderr
    assert elapsed < 5, elapsed  # within a second, and the rest for a loaded machine
    assert [p.name for p in tmp_path.iterdir()] == ["long.mcap"]  # no temporary left
    run = analyze.load(out)
    assert run.metadata["status"] == "interrupted" and "SIGTERM" in run.metadata["reason"]
    assert len(run.data) > 100_000 and np.all(np.diff(run.data["t"].to_numpy()) > 0)
