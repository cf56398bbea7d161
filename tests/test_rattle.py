"""RATTLE against the properties that make it worth having: the constraints at round-off
at every recorded state, an energy error that stays bounded and is second order in the
step, a phase error against the exact elliptic pendulum that is second order too; the
compiled kernel takes the same steps as the Python one; and the settings it refuses."""

import numpy as np
import pandas as pd
import pytest
from analyze.exact import exact_pendulum

import analyze
from simulate import Run, UsageError, simulate
from simulate.run import _Prepared

LONG = 1e4  # s: about 5,000 periods of the default pendulum


def pendulum_run(step, duration=LONG, backend="numba", sample_dt=0.1, **parameters):
    return Run(model="pendulum", formulation="rattle", formulation_options={"step": step}, backend=backend,
               duration=duration, sample_dt=sample_dt, parameters=parameters)


def energy_error(data, mass=1.0, g=9.81):
    energy = 0.5 * mass * (data["vx"] ** 2 + data["vy"] ** 2) - mass * g * data["y"]  # by hand: y points down
    return np.abs(energy - energy.iloc[0]).to_numpy()


@pytest.fixture(scope="module")
def long_run(long_study):
    """The long study's RATTLE run of the pendulum: 10^4 s at its default step (0.01 s),
    a sample a second (the one shared run of the claims that need 10^4 s)."""
    _, _, runs = long_study
    recording = analyze.load(runs["pendulum"]["rattle"])
    assert float(recording.metadata["option.step"]) == 0.01
    return recording.data


@pytest.mark.slow
def test_constraints_at_round_off_over_ten_thousand_seconds(long_run):
    data = long_run
    assert data["t"].iloc[-1] == LONG and len(data) == 10_001
    x, y, vx, vy = (data[c].to_numpy() for c in ("x", "y", "vx", "vy"))
    assert np.max(np.abs(x**2 + y**2 - 1.0)) <= 1e-12
    assert np.max(np.abs(x * vx + y * vy)) <= 1e-12


@pytest.mark.slow
def test_energy_error_bounded_over_ten_thousand_seconds(long_run):
    error = energy_error(long_run)
    tenth = len(error) // 10
    assert error[-tenth:].max() <= 1.5 * error[:tenth].max()  # no growth over 5,000 periods


def test_energy_error_is_second_order():
    """The bounded energy error quarters when the step is halved (its size is reached in the
    first periods: 200 s, 100 periods, show it; measured ratio 4.003, as over 10^4 s)."""
    errors = {}
    for step in (0.02, 0.01):
        run = simulate(pendulum_run(step, duration=200.0, sample_dt=0.1))
        errors[step] = energy_error(pd.DataFrame(run.rows, columns=run.fields)).max()
    ratio = errors[0.02] / errors[0.01]
    assert 4 * 0.8 <= ratio <= 4 * 1.2, ratio


def test_phase_error_against_the_exact_pendulum_is_second_order():
    """Verlet's frequency error is O(h^2): the position error grows linearly in time (a
    phase drift, not an amplitude one) and quarters when the step is halved."""
    errors = {}
    for step in (0.02, 0.01):
        run = simulate(pendulum_run(step, duration=100.0, sample_dt=0.02))
        t = run.column("t")
        exact = exact_pendulum(t, length=1.0, mass=1.0, g=9.81, v0=1.0)
        errors[step] = np.abs(run.column("x") - exact["x"])
        assert np.max(np.abs(run.column("y") - exact["y"])) < 0.1
    ratio = errors[0.02].max() / errors[0.01].max()
    assert 4 * 0.8 <= ratio <= 4 * 1.2, ratio
    half = len(errors[0.01]) // 2
    growth = errors[0.01][half:].max() / errors[0.01][:half].max()
    assert 1.6 <= growth <= 2.4, growth  # linear in t: twice the time, twice the phase error


@pytest.mark.parametrize("parameters", [{}, {"length": 2.0, "mass": 0.5, "v0": 8.0, "g": 3.0}])
def test_compiled_kernel_takes_the_python_steps(parameters):
    runs = [simulate(pendulum_run(0.01, duration=20.0, backend=backend, sample_dt=None, **parameters))
            for backend in ("python", "numba")]
    python, compiled = runs
    assert python.status == compiled.status == "ok"
    assert python.stats == compiled.stats  # steps and force evaluations
    assert python.rows.shape == compiled.rows.shape
    # the same arithmetic but for the order of a few sums: round-off apart, growing ~linearly
    # over the 2,000 steps as a symplectic map's errors do (they are never damped)
    np.testing.assert_allclose(compiled.rows[:100], python.rows[:100], rtol=0, atol=1e-13)
    np.testing.assert_allclose(compiled.rows, python.rows, rtol=0, atol=1e-10)


def test_reactions_recorded_like_the_others():
    """The recorded tension is the index-1 system's at each recorded state, so on the
    exact trajectory's circle it matches the exact tension to the step's error."""
    run = simulate(pendulum_run(0.001, duration=2.0, backend="python", sample_dt=0.01))
    exact = exact_pendulum(run.column("t"), length=1.0, mass=1.0, g=9.81, v0=1.0)
    assert np.max(np.abs(run.column("R") - exact["R"])) < 1e-4


def test_last_step_ends_at_the_duration():
    run = simulate(pendulum_run(0.3, duration=1.0, backend="python", sample_dt=None))
    assert run.column("t").tolist() == [0.0, 0.3, 2 * 0.3, 3 * 0.3, 1.0]  # k h, not a running sum
    assert run.stats["steps"] == 4


@pytest.mark.parametrize("run, message", [
    (Run(model="pendulum", formulation="rattle", rtol=1e-6), "takes a fixed --step, not --rtol"),
    (Run(model="pendulum", formulation="rattle", atol=1e-9), "takes a fixed --step, not --atol"),
    (Run(model="pendulum", formulation="acceleration", formulation_options={"step": 0.01}), "has no option 'step'"),
    (Run(model="pendulum", formulation="rattle", formulation_options={"step": -1.0}), "step must be"),
    (Run(model="pendulum", formulation="rattle", formulation_options={"step": 20.0}), "at most the duration"),
    (Run(model="pendulum", formulation="rattle", formulation_options={"step": 1e-6}, duration=1e4), "more than"),
    (Run(model="pendulum", formulation="rattle", formulation_options={"step": 1e-12}), "step must be within"),
    (Run(model="vehicle", formulation="rattle"), "needs a position constraint"),
    (Run(model="pendulum", formulation="rattle", backend="scipy"), "which backend 'scipy' does not integrate"),
    (Run(model="pendulum", formulation="rattle", method="RK45"), "unknown method 'RK45'"),
])
def test_refused_settings(run, message):
    with pytest.raises(UsageError, match=message):
        _Prepared(run)


def test_cli_refuses_step_for_adaptive_formulations(cli, tmp_path):
    done = cli("simulate", "pendulum", "--step", "0.01", "--out", str(tmp_path / "x.mcap"))
    assert done.returncode == 2 and "has no option 'step'" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "x.mcap").exists()
