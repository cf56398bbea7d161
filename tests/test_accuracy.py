"""The acceleration-level formulation against independent truths: the closed-form
pendulum (Jacobi elliptic functions) and a minimal-coordinate vehicle model."""

import numpy as np
import pytest
from analyze.exact import exact_pendulum
from reference.vehicle_minimal import vehicle_reference

from simulate import Run, simulate


@pytest.mark.parametrize("method", ["RK45", "DOP853"])
def test_pendulum_matches_the_exact_solution(method):
    run = simulate(Run(model="pendulum", parameters={"length": 1.0, "mass": 1.0, "v0": 1.0},
                       method=method, rtol=1e-10, atol=1e-12, duration=10.0))
    assert run.status == "ok"
    t = run.column("t")
    assert t[-1] == 10.0
    exact = exact_pendulum(t, length=1.0, mass=1.0, g=9.81, v0=1.0)
    assert np.max(np.abs(run.column("x") - exact["x"])) < 1e-7
    assert np.max(np.abs(run.column("y") - exact["y"])) < 1e-7
    assert np.max(np.abs(run.column("R") / exact["R"] - 1)) < 1e-6


def test_pendulum_with_other_parameters_matches_the_exact_solution():
    prm = {"length": 2.5, "mass": 0.3, "g": 3.7, "v0": 2.0}
    run = simulate(Run(model="pendulum", parameters=prm, rtol=1e-10, atol=1e-12, duration=12.0))
    exact = exact_pendulum(run.column("t"), length=2.5, mass=0.3, g=3.7, v0=2.0)
    assert np.max(np.abs(run.column("x") - exact["x"])) < 1e-7 * 2.5
    assert np.max(np.abs(run.column("R") / exact["R"] - 1)) < 1e-6


def test_source_default_tolerances_drift_visibly():
    """ode45's defaults (rtol 1e-3) leave a drift a student can see: this is the problem."""
    run = simulate(Run(model="pendulum"))
    drift = np.abs(run.column("position_residual"))
    assert 1e-4 < drift.max() < 1.0
    assert drift[-1] > drift[len(drift) // 10]  # it grows


def test_vehicle_matches_the_minimal_coordinate_model():
    run = simulate(Run(model="vehicle", rtol=1e-10, atol=1e-12))
    assert run.status == "ok"
    t = run.column("t")
    assert t[-1] == 120.0
    reference = vehicle_reference(t)
    for name in ("x", "y", "theta", "vx", "vy", "omega", "R_R", "R_F"):
        assert np.max(np.abs(run.column(name) - reference[name])) < 1e-6, name
    assert np.max(np.abs(reference["R_F"])) > 0.1  # the reactions are exercised, not trivially zero


def test_vehicle_with_another_driver_matches_the_minimal_coordinate_model():
    driver = {"steer_mean": -0.2, "steer_amplitude": 0.3, "steer_frequency": 0.5, "drive_force": 0.5}
    run = simulate(Run(model="vehicle", parameters={"wheelbase": 2.0, "mass": 3.0, "drag": 0.2, **driver},
                       rtol=1e-10, atol=1e-12, duration=40.0))
    reference = vehicle_reference(run.column("t"), wheelbase=2.0, mass=3.0, drag=0.2, **driver)
    for name in ("x", "y", "theta", "R_R", "R_F"):
        assert np.max(np.abs(run.column(name) - reference[name])) < 1e-6, name
