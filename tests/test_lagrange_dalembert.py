"""The discrete Lagrange-d'Alembert integrator against the knife edge's closed form and the
vehicle's minimal-coordinate model: the velocity constraints at round-off at every recorded
state, second order, an energy error that stays bounded over 10^4 s; the compiled kernel
takes the Python steps."""

import numpy as np
import pytest
from reference.knife_edge import knife_edge_reference
from reference.vehicle_minimal import vehicle_reference

import analyze
from simulate import Run, UsageError, simulate
from simulate.run import _Prepared


def dla_run(model, step, duration, backend="python", sample_dt=None):
    return Run(model=model, formulation="lagrange-dalembert", formulation_options={"step": step},
               duration=duration, backend=backend, sample_dt=sample_dt)


def blade_residual(data):  # by hand, from models-more.md: the velocity across the blade
    return -np.sin(data["theta"]) * data["vx"] + np.cos(data["theta"]) * data["vy"]


def knife_energy(data, mass=1.0, inertia=1.0, g=9.81, incline=0.5):
    return (mass * (data["vx"] ** 2 + data["vy"] ** 2) / 2 + inertia * data["omega"] ** 2 / 2
            - mass * g * np.sin(incline) * data["x"])


def test_knife_edge_second_order_against_the_closed_form():
    errors = {}
    for step in (0.02, 0.01):
        run = simulate(dla_run("knife-edge", step, 20.0))
        assert run.status == "ok"
        exact = knife_edge_reference(run.column("t"))
        errors[step] = max(np.max(np.abs(run.column(c) - exact[c])) for c in ("x", "y", "vx", "vy"))
        assert np.max(np.abs(run.column("R") - exact["R"])) < 1e-3
        assert np.max(np.abs(run.column("theta") - exact["theta"])) < 1e-12  # no torque: theta exact
    assert 3.2 <= errors[0.02] / errors[0.01] <= 4.8, errors


@pytest.fixture(scope="module")
def knife_long(long_study):
    """The long study's Lagrange-d'Alembert run of the knife edge: 10^4 s at its default
    step (0.01 s), a sample a second (the one shared run of the claims that need 10^4 s)."""
    _, _, runs = long_study
    recording = analyze.load(runs["knife-edge"]["lagrange-dalembert"])
    assert float(recording.metadata["option.step"]) == 0.01
    return recording.data


@pytest.mark.slow
def test_knife_edge_blade_at_round_off_and_energy_bounded_over_ten_thousand_seconds(knife_long):
    data = knife_long
    assert data["t"].iloc[-1] == 1e4
    assert np.max(np.abs(blade_residual(data))) <= 1e-12
    error = np.abs(knife_energy(data) - knife_energy(data).iloc[0]).to_numpy()
    tenth = len(error) // 10
    assert error[-tenth:].max() <= 1.5 * error[:tenth].max()
    exact = knife_edge_reference(data["t"].to_numpy())
    # x oscillates, locked to the exactly integrated heading: its error stays O(h^2) for ever;
    # y drifts across the plane at gs/(2 omega0) = 2.35 m/s, and the discrete drift speed is
    # off by O(h^2) (relatively 1.7e-5 at h = 0.01), so its error grows only linearly
    assert np.max(np.abs(data["x"] - exact["x"])) < 1e-4
    assert np.max(np.abs(data["y"] - exact["y"])) < 1e-4 * exact["y"][-1]


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_vehicle_second_order_against_the_minimal_model_with_the_axles_at_round_off():
    errors = {}
    for step in (0.02, 0.01):
        run = simulate(dla_run("vehicle", step, 60.0))
        assert run.status == "ok"
        for name in ("rear_axle_residual", "front_axle_residual"):
            assert np.max(np.abs(run.column(name))) < 1e-14
        reference = vehicle_reference(run.column("t"))
        errors[step] = max(np.max(np.abs(run.column(c) - reference[c])) for c in ("x", "y", "theta"))
    assert 3.2 <= errors[0.02] / errors[0.01] <= 4.8, errors


@pytest.mark.parametrize("model", ["knife-edge", "vehicle"])
def test_compiled_kernel_takes_the_python_steps(model):
    python, compiled = (simulate(dla_run(model, 0.01, 20.0, backend=backend)) for backend in ("python", "numba"))
    assert python.stats == compiled.stats
    np.testing.assert_allclose(compiled.rows, python.rows, rtol=0, atol=1e-12)


@pytest.mark.parametrize("model, message", [("pendulum", "use rattle"), ("knife-edge", "no option 'omega'")])
def test_refused(model, message):
    options = {"omega": 2.0} if model == "knife-edge" else {}
    with pytest.raises(UsageError, match=message):
        _Prepared(Run(model=model, formulation="lagrange-dalembert", formulation_options=options))


def test_rattle_refuses_velocity_constraints():
    with pytest.raises(UsageError, match="needs a position constraint"):
        _Prepared(Run(model="knife-edge", formulation="rattle"))
