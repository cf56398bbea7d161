"""Checks of the minimal-coordinate vehicle reference against independent truths.

The reference (tests/reference/vehicle_minimal.py) integrates one independent speed u;
here it is checked only through the model statement of models.md section 2: the wheel
constraints, the Newton equations and moment balance, the power balance, and two
special cases with closed forms.
"""

import numpy as np
import pytest
from scipy.integrate import simpson

try:
    from reference.vehicle_minimal import vehicle_reference
except ImportError:  # pragma: no cover - run with /work/main on sys.path
    from tests.reference.vehicle_minimal import vehicle_reference

L, M, C, P = 1.0, 1.0, 0.1, 0.2
A0, A1, W = 0.1, 0.2, 1.0
DT = 2e-3
T_FINE = np.linspace(0.0, 120.0, int(round(120.0 / DT)) + 1)


@pytest.fixture(scope="module")
def fine():
    return vehicle_reference(T_FINE)


def _driver(t):
    return A0 + A1 * np.sin(W * t)


def _centered(f, dt):
    return (f[2:] - f[:-2]) / (2.0 * dt)


def test_trajectory_moves(fine):
    # the drunk driver actually goes somewhere and turns
    assert np.hypot(fine["x"][-1], fine["y"][-1]) > 5.0
    assert np.ptp(fine["theta"]) > 1.0
    for v in fine.values():
        assert v.shape == T_FINE.shape and np.all(np.isfinite(v))


def test_wheel_constraints_hold(fine):
    th, a, vx, vy, om = fine["theta"], _driver(T_FINE), fine["vx"], fine["vy"], fine["omega"]
    rear = np.sin(th) * vx + np.cos(th) * vy + 0.5 * L * om
    front = np.sin(th + a) * vx + np.cos(th + a) * vy - 0.5 * L * np.cos(a) * om
    assert np.max(np.abs(rear)) < 1e-12
    assert np.max(np.abs(front)) < 1e-12


def test_kinematics_consistent(fine):
    # the returned velocities are the time derivatives of the returned positions
    for q, v in (("x", "vx"), ("y", "vy"), ("theta", "omega")):
        err = _centered(fine[q], DT) - fine[v][1:-1]
        assert np.max(np.abs(err)) < 1e-5, q


def test_newton_and_moment_balance(fine):
    t, th, a = T_FINE, fine["theta"], _driver(T_FINE)
    vx, vy, RR, RF = fine["vx"], fine["vy"], fine["R_R"], fine["R_F"]
    speed = np.hypot(vx, vy)
    fx = P * np.cos(th) - C * speed * vx + RF * np.sin(th + a) + RR * np.sin(th)
    fy = -P * np.sin(th) - C * speed * vy + RF * np.cos(th + a) + RR * np.cos(th)
    ax, ay = _centered(vx, DT), _centered(vy, DT)
    assert np.max(np.abs(M * ax - fx[1:-1])) < 1e-5
    assert np.max(np.abs(M * ay - fy[1:-1])) < 1e-5
    assert np.max(np.abs(RF * np.cos(a) - RR)) < 1e-14
    # the reactions are not trivially zero here
    assert np.max(np.abs(RF)) > 1e-2
    assert t[0] == 0.0


def test_power_balance(fine):
    th, a = fine["theta"], _driver(T_FINE)
    vx, vy, om, RR, RF = fine["vx"], fine["vy"], fine["omega"], fine["R_R"], fine["R_F"]
    speed = np.hypot(vx, vy)
    ex, ey = np.cos(th), -np.sin(th)
    nx, ny = np.sin(th), np.cos(th)
    vRx, vRy = vx + 0.5 * L * om * nx, vy + 0.5 * L * om * ny  # rear wheel velocity
    vFx, vFy = vx - 0.5 * L * om * nx, vy - 0.5 * L * om * ny  # front wheel velocity
    p_drive = P * (ex * vRx + ey * vRy)
    p_drag = -C * speed**3
    p_react = RR * (nx * vRx + ny * vRy) + RF * (np.sin(th + a) * vFx + np.cos(th + a) * vFy)
    assert np.max(np.abs(p_react)) < 1e-12
    ke = 0.5 * M * speed**2
    assert np.max(np.abs(_centered(ke, DT) - (p_drive + p_drag)[1:-1])) < 1e-5
    # integrated form, no differencing: KE(T) - KE(0) = int (P_drive + P_drag) dt
    work = simpson(p_drive + p_drag, x=T_FINE)
    assert abs((ke[-1] - ke[0]) - work) < 1e-8 * max(1.0, abs(work))


def test_straight_line_closed_form():
    t = np.linspace(0.0, 60.0, 601)
    r = vehicle_reference(t, steer_mean=0.0, steer_amplitude=0.0)
    s = np.sqrt(P * C) * t / M
    u = np.sqrt(P / C) * np.tanh(s)
    x = (M / C) * np.log(np.cosh(s))
    np.testing.assert_allclose(r["u"], u, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r["vx"], u, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r["x"], x, rtol=1e-10, atol=1e-10)
    for k in ("y", "theta", "vy", "omega", "R_R", "R_F"):
        assert np.max(np.abs(r[k])) == 0.0, k


@pytest.mark.parametrize("alpha", [0.3, -0.2])
def test_constant_steering_circle(alpha):
    t = np.linspace(0.0, 200.0, 4001)
    r = vehicle_reference(t, steer_mean=alpha, steer_amplitude=0.0)
    th = r["theta"]
    ex, ey = np.cos(th), -np.sin(th)
    nx, ny = np.sin(th), np.cos(th)
    xr, yr = r["x"] - 0.5 * L * ex, r["y"] - 0.5 * L * ey  # rear wheel
    rad = L / np.tan(alpha)
    # centre fixed at rear - (L/tan a) n_R; it starts at (-L/2, -L/tan a)
    cx, cy = xr - rad * nx, yr - rad * ny
    assert np.max(np.abs(cx + 0.5 * L)) < 1e-9
    assert np.max(np.abs(cy + rad)) < 1e-9
    assert np.max(np.abs(np.hypot(xr - cx[0], yr - cy[0]) - abs(rad))) < 1e-9
    # the car goes round more than once, turning towards the steered wheel
    assert abs(th[-1]) > 4 * np.pi and np.sign(th[-1]) == np.sign(alpha)

    # steady state: drive power = drag power, |v| = u sqrt(1 + tan^2/4)
    k = 1.0 + 0.25 * np.tan(alpha) ** 2
    u_ss = np.sqrt(P / (C * k**1.5))
    late = t > 150.0
    np.testing.assert_allclose(r["u"][late], u_ss, rtol=1e-9)
    # steady circular motion of the particle about the centre: a = -omega^2 (r - centre)
    om = r["omega"][late]
    ax = -om**2 * (r["x"][late] - cx[0])
    ay = -om**2 * (r["y"][late] - cy[0])
    vx, vy, RR, RF, thl = r["vx"][late], r["vy"][late], r["R_R"][late], r["R_F"][late], th[late]
    speed = np.hypot(vx, vy)
    fx = P * np.cos(thl) - C * speed * vx + RF * np.sin(thl + alpha) + RR * np.sin(thl)
    fy = -P * np.sin(thl) - C * speed * vy + RF * np.cos(thl + alpha) + RR * np.cos(thl)
    np.testing.assert_allclose(M * ax, fx, rtol=0, atol=1e-9)
    np.testing.assert_allclose(M * ay, fy, rtol=0, atol=1e-9)


def test_scalar_and_unsorted_times():
    t = np.array([3.0, 0.0, 1.5, 3.0])
    r = vehicle_reference(t)
    ref = vehicle_reference(np.array([0.0, 1.5, 3.0]))
    np.testing.assert_array_equal(r["x"], ref["x"][[2, 0, 1, 2]])
    assert np.all([r[k][1] == 0.0 for k in ("x", "y", "theta", "u", "vx", "vy", "omega")])
    assert vehicle_reference(0.0)["x"].shape == ()
