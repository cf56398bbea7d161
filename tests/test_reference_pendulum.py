"""Checks of the closed-form pendulum reference against independent truths."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.special import ellipk

from analyze.exact import exact_pendulum

G, L, M = 9.81, 1.0, 1.0
# libration, large-amplitude libration, rotation over the top, separatrix
V0S = [1.0, 6.0, 8.0, -6.0, 2.0 * np.sqrt(G * L)]
T = np.linspace(0.0, 20.0, 4001)


def speed2(s):
    return s["vx"] ** 2 + s["vy"] ** 2


@pytest.mark.parametrize("v0", V0S)
def test_energy_conserved(v0):
    s = exact_pendulum(np.linspace(0.0, 300.0, 30001), L, M, G, v0)
    E = M * speed2(s) / 2 - M * G * s["y"]
    E0 = M * v0**2 / 2 - M * G * L
    assert np.max(np.abs(E - E0)) <= 1e-12 * max(abs(E0), M * G * L)


@pytest.mark.parametrize("v0", V0S)
def test_constraints(v0):
    s = exact_pendulum(np.linspace(0.0, 300.0, 30001), L, M, G, v0)
    assert np.max(np.abs(s["x"] ** 2 + s["y"] ** 2 - L**2)) < 1e-13
    assert np.max(np.abs(s["x"] * s["vx"] + s["y"] * s["vy"])) < 1e-13 * max(abs(v0), 1.0)


@pytest.mark.parametrize("v0", [1.0, 6.0, 8.0])
def test_matches_tight_ode(v0):
    sol = solve_ivp(lambda t, z: [z[1], -(G / L) * np.sin(z[0])], (0.0, T[-1]),
                    [0.0, v0 / L], method="DOP853", rtol=1e-13, atol=1e-13, t_eval=T)
    th, thdot = sol.y
    s = exact_pendulum(T, L, M, G, v0)
    assert np.max(np.abs(s["theta"] - th)) < 1e-9
    assert np.max(np.abs(s["x"] - L * np.sin(th))) < 1e-9
    assert np.max(np.abs(s["y"] - L * np.cos(th))) < 1e-9
    assert np.max(np.abs(s["vx"] - L * np.cos(th) * thdot)) < 1e-9 * v0
    assert np.max(np.abs(s["vy"] + L * np.sin(th) * thdot)) < 1e-9 * v0
    if v0 == 8.0:
        assert np.all(np.diff(s["theta"]) > 0) and s["theta"][-1] > 2 * np.pi


def test_small_amplitude_period_and_bottom_tension():
    v0 = 0.1
    k = v0 / (2 * np.sqrt(G * L))
    w0 = np.sqrt(G / L)
    period = 4 * ellipk(k**2) / w0
    series = 2 * np.pi * np.sqrt(L / G) * (1 + k**2 / 4 + 9 * k**4 / 64)
    assert period == pytest.approx(series, rel=1e-11)
    s = exact_pendulum([0.0, period / 4, period / 2, period], L, M, G, v0)
    assert s["x"][0] == 0.0 and s["vx"][0] == v0
    assert s["R"][0] == pytest.approx(M * (v0**2 / L + G), rel=1e-15)
    assert abs(s["vx"][1]) < 1e-15 and s["x"][1] > 0          # turning point
    assert abs(s["x"][2]) < 1e-15 and s["vx"][2] == pytest.approx(-v0, rel=1e-14)
    assert abs(s["x"][3]) < 1e-15 and s["vx"][3] == pytest.approx(v0, rel=1e-14)


@pytest.mark.parametrize("v0", V0S)
def test_tension_and_newton(v0):
    t = np.linspace(0.1, 20.0, 400)
    h = 1e-4
    s, sp, sm = (exact_pendulum(t + d, L, M, G, v0) for d in (0.0, h, -h))
    c = s["y"] / L
    assert np.allclose(s["R"], M * (speed2(s) / L + G * c), rtol=1e-13, atol=1e-12)
    ax = (sp["vx"] - sm["vx"]) / (2 * h)       # centered FD of the analytic velocity
    ay = (sp["vy"] - sm["vy"]) / (2 * h)
    scale = M * (v0**2 / L + G)
    # full Newton equations, hence also their radial component along the cable
    assert np.max(np.abs(M * ax + s["R"] * s["x"] / L)) < 1e-5 * scale
    assert np.max(np.abs(M * ay + s["R"] * s["y"] / L - M * G)) < 1e-5 * scale
    radial = -M * (ax * s["x"] + ay * s["y"]) / L + M * G * c
    assert np.max(np.abs(radial - s["R"])) < 1e-5 * scale
    # and the velocities are the derivatives of the positions
    assert np.max(np.abs((sp["x"] - sm["x"]) / (2 * h) - s["vx"])) < 1e-6 * scale


def test_sign_symmetry_and_bad_input():
    a, b = exact_pendulum(T, L, M, G, 3.0), exact_pendulum(T, L, M, G, -3.0)
    for key, sgn in [("theta", -1), ("x", -1), ("vx", -1), ("y", 1), ("vy", 1), ("R", 1)]:
        assert np.array_equal(b[key], sgn * a[key])
    with pytest.raises(ValueError):
        exact_pendulum([-1.0], L, M, G, 1.0)
    with pytest.raises(ValueError):
        exact_pendulum([0.0], 0.0, M, G, 1.0)
