"""The formulations side by side: which constraint each keeps, and that each computes the
right motion (against the exact pendulum and the vehicle reference)."""

import numpy as np
import pytest
from reference.vehicle_minimal import vehicle_reference
from scipy.integrate import solve_ivp

import analyze
from analyze.exact import exact_pendulum
from simulate import Run, UsageError, record, simulate
from simulate.formulations import get_formulation

EXPLICIT = ("acceleration", "baumgarte", "projection")
DAE = ("velocity", "ggl")


# -- velocity-naive: the source's failed attempt -------------------------------------------

@pytest.mark.parametrize("model, size, rank", [("pendulum", 5, 4), ("vehicle", 8, 6)])
def test_velocity_naive_is_diagnosed_as_singular(model, size, rank, cli, tmp_path):
    out = tmp_path / "naive.mcap"
    result = cli("simulate", model, "--formulation", "velocity-naive", "--out", str(out))
    assert result.returncode == 3, result.stderr
    assert "Traceback" not in result.stderr
    recording = analyze.load(out)  # the failed run is still recorded, with its reason
    assert recording.status == "failed"
    reason = recording.reason
    assert f"{size}x{size}" in reason and f"rank {rank} of {size}" in reason
    assert "only involve" in reason and "nothing determines" in reason
    assert "--formulation acceleration" in reason and "--formulation velocity" in reason
    assert reason in result.stderr


def test_velocity_naive_with_lstsq_leaves_the_circle_as_in_octave():
    """Octave, on the source's code, warns at every step and ends with radius ~1.83 after
    1 s; the least-squares solution is as meaningless, and visibly so."""
    run = simulate(Run(model="pendulum", formulation="velocity-naive", formulation_options={"on_singular": "lstsq"},
                       duration=1.0))
    assert run.status == "ok"
    radius = np.hypot(run.column("x"), run.column("y"))
    assert radius[-1] > 1.5
    assert np.all(np.diff(radius) > 0)  # it keeps moving outwards


def test_velocity_naive_lstsq_is_recorded_with_its_diagnosis(tmp_path):
    out = tmp_path / "naive.mcap"
    record(Run(model="vehicle", formulation="velocity-naive", formulation_options={"on_singular": "lstsq"},
               duration=5.0), out)
    recording = analyze.load(out)
    assert recording.status == "ok" and recording.metadata["option.on_singular"] == "lstsq"
    assert "singular" in recording.metadata["diagnosis"]
    assert np.max(np.abs(recording.data["rear_axle_residual"])) > 1e-2  # the wheels skid


# -- which constraint each formulation keeps: the bounds file, tests/bounds.toml, run by
# tests/test_residual_bounds.py through the pytest plugin ------------------------------

def test_projection_on_a_sampling_grid_projects_every_sample():
    run = simulate(Run(model="pendulum", formulation="projection", sample_dt=0.01, duration=10.0))
    assert np.max(np.abs(run.column("position_residual"))) < 1e-12
    assert np.max(np.abs(run.column("velocity_residual"))) < 1e-12


# -- the DAE formulations (IDA) ---------------------------------------------------------------

def test_ggl_needs_a_position_constraint():
    with pytest.raises(UsageError, match="non-holonomic"):
        simulate(Run(model="vehicle", formulation="ggl"))


def test_multipliers_kept_out_of_the_error_test_save_most_of_the_work(monkeypatch):
    """The ODASSL device (formulations.dae): with the multipliers in IDA's error test the
    index-2 system costs an order of magnitude more evaluations for the same tolerance."""
    import simulate.formulations.dae as dae

    run = Run(model="pendulum", formulation="velocity", rtol=1e-6, atol=1e-8, duration=10.0)
    unchecked = simulate(run).stats["nfev"]
    monkeypatch.setattr(dae, "UNCHECKED_ATOL", 1e-8)
    checked = simulate(run).stats["nfev"]
    assert checked > 10 * unchecked


@pytest.mark.parametrize("formulation", DAE)
def test_dae_reactions_match_the_exact_tension(formulation):
    run = simulate(Run(model="pendulum", formulation=formulation, rtol=1e-10, atol=1e-13, duration=10.0))
    exact = exact_pendulum(run.column("t"), 1.0, 1.0, 9.81, 1.0)
    assert np.max(np.abs(run.column("R") / exact["R"] - 1)) < 1e-6


def test_dae_formulations_refuse_scipy_methods():
    with pytest.raises(UsageError, match="IDA"):
        simulate(Run(model="pendulum", formulation="velocity", method="RK45"))


# -- every formulation computes the right motion --------------------------------------------
# A tolerance-controlled integrator keeps each step's local error below ~rtol |y|; on these
# non-chaotic systems the errors add up at most linearly in time, so the global error is
# bounded by K * rtol * T * |y|max. Measured with scipy's Runge-Kutta methods: up to
# ~10 /s (the acceleration level, whose drift feeds the phase error); K = 50 /s leaves room
# for the noise of step-size control. IDA's variable-order BDF is looser for the same
# rtol (larger error constants, and the Newton iteration's own tolerance): measured up to
# ~170 /s on the rotating pendulum, so K = 500 /s for the DAE formulations.

ERROR_PER_RTOL_SECOND = {"ode": 50.0, "dae": 500.0}


def error_bound(rtol, duration, reference, names, formulation="acceleration"):
    scale = max(1.0, max(np.max(np.abs(reference[name])) for name in names))
    return ERROR_PER_RTOL_SECOND[get_formulation(formulation).kind] * rtol * duration * scale


@pytest.mark.parametrize("formulation", EXPLICIT + DAE)
@pytest.mark.parametrize("rtol", [1e-4, 1e-7, 1e-10])
def test_pendulum_agrees_with_the_exact_solution_within_its_tolerance(formulation, rtol):
    T = 20.0
    run = simulate(Run(model="pendulum", formulation=formulation, rtol=rtol, atol=rtol * 1e-3, duration=T))
    exact = exact_pendulum(run.column("t"), 1.0, 1.0, 9.81, 1.0)
    error = max(np.max(np.abs(run.column(c) - exact[c])) for c in ("x", "y"))
    assert error < error_bound(rtol, T, exact, ("x", "y", "vx", "vy"), formulation)


@pytest.mark.parametrize("formulation", EXPLICIT + ("velocity",))
@pytest.mark.parametrize("rtol", [1e-4, 1e-7, 1e-10])
def test_vehicle_agrees_with_the_reference_within_its_tolerance(formulation, rtol):
    T = 120.0
    run = simulate(Run(model="vehicle", formulation=formulation, rtol=rtol, atol=rtol * 1e-3, duration=T))
    reference = vehicle_reference(run.column("t"))
    error = max(np.max(np.abs(run.column(c) - reference[c])) for c in ("x", "y"))
    assert error < error_bound(rtol, T, reference, ("x", "y", "vx", "vy"), formulation)


@pytest.mark.parametrize("formulation", EXPLICIT + DAE + ("velocity-naive",))
def test_pendulum_energy_is_recorded_for_every_formulation(formulation, tmp_path):
    out = tmp_path / "run.mcap"
    record(Run(model="pendulum", formulation=formulation, formulation_options=(
        {"on_singular": "lstsq"} if formulation == "velocity-naive" else {}), duration=5.0), out)
    data = analyze.load(out).data
    recomputed = analyze.recomputed_residuals(analyze.load(out))["energy"]
    np.testing.assert_allclose(data["energy"], recomputed, rtol=0, atol=1e-12)
    assert data["energy"].iloc[0] == pytest.approx(0.5 * 1.0 - 9.81 * 1.0)


# -- any pendulum configuration -------------------------------------------------------------

def theta_reference(t, theta0, rate0, g, length):
    """The pendulum in its one generalized coordinate, integrated very tightly."""
    solution = solve_ivp(lambda _, s: [s[1], -(g / length) * np.sin(s[0])], (0, t[-1]), [theta0, rate0],
                         method="DOP853", rtol=1e-13, atol=1e-13, t_eval=t)
    theta = solution.y[0]
    return length * np.sin(theta), length * np.cos(theta)


@pytest.mark.parametrize("method", ["RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA"])
@pytest.mark.parametrize("formulation", EXPLICIT)
def test_every_scipy_method_works(method, formulation):
    if formulation == "projection" and method == "LSODA":
        with pytest.raises(UsageError, match="LSODA"):
            simulate(Run(model="pendulum", formulation=formulation, method=method))
        return
    rtol = 1e-7
    run = simulate(Run(model="pendulum", formulation=formulation, method=method, rtol=rtol, atol=1e-10,
                       duration=5.0))
    assert run.status == "ok"
    exact = exact_pendulum(run.column("t"), 1.0, 1.0, 9.81, 1.0)
    assert np.max(np.abs(run.column("x") - exact["x"])) < error_bound(rtol, 5.0, exact, ("x", "y", "vx", "vy"), formulation)


@pytest.mark.parametrize("formulation", EXPLICIT + DAE)
def test_rotating_pendulum_goes_over_the_top(formulation):
    run = simulate(Run(model="pendulum", formulation=formulation, parameters={"v0": 8.0}, rtol=1e-9,
                       atol=1e-12, duration=10.0))
    exact = exact_pendulum(run.column("t"), 1.0, 1.0, 9.81, 8.0)
    assert np.min(run.column("y")) < -0.99  # it passes the top (y points down)
    assert np.max(np.abs(run.column("x") - exact["x"])) < error_bound(1e-9, 10.0, exact, ("x", "y", "vx", "vy"),
                                                                      formulation)
    assert np.max(np.abs(run.column("R") - exact["R"])) < 1e-4 * np.max(np.abs(exact["R"]))


@pytest.mark.parametrize("formulation", EXPLICIT + DAE)
def test_any_initial_state_and_gravity(formulation):
    length, g = 1.5, 3.7
    theta0, rate0 = 2.0, -1.1  # released high up, moving backwards
    x0, y0 = length * np.sin(theta0), length * np.cos(theta0)
    vx0, vy0 = length * np.cos(theta0) * rate0, -length * np.sin(theta0) * rate0
    run = simulate(Run(model="pendulum", formulation=formulation, parameters={"length": length, "g": g},
                       initial_state={"x": x0, "y": y0, "vx": vx0, "vy": vy0}, rtol=1e-9, atol=1e-12,
                       duration=15.0))
    x, y = theta_reference(run.column("t"), theta0, rate0, g, length)
    error = np.max(np.hypot(run.column("x") - x, run.column("y") - y))
    assert error < error_bound(1e-9, 15.0, {"x": x, "y": y, "v": run.column("vx")}, ("x", "y", "v"), formulation)
