"""The slider-crank, the double pendulum and the knife edge (models-more.md): first their
independent references (tests/reference/) against truths of their own, then the models
against those references under every formulation that applies."""

import numpy as np
import pytest
from reference.double_pendulum import double_pendulum_reference
from reference.knife_edge import knife_edge_reference
from reference.slider_crank import SUNDIALS_TABLE, crank_kinematics, slider_crank_reference
from scipy.integrate import solve_ivp


def central_difference(function, t, h=1e-4):
    """d/dt of ``function(t)`` (a dict of arrays) by the fourth-order central difference."""
    f2, f1, b1, b2 = (function(t + d) for d in (2 * h, h, -h, -2 * h))
    return {name: (-f2[name] + 8 * f1[name] - 8 * b1[name] + b2[name]) / (12 * h) for name in f1}


# -- the references checked on their own ------------------------------------------------------

SLIDER_T = np.linspace(0.5, 9.5, 91)


def test_slider_crank_kinematics_derivatives_are_those_of_the_loop_closure():
    qc, h = np.linspace(-7.0, 7.0, 141), 1e-4
    kin = crank_kinematics(qc, 0.7)
    ahead, behind = crank_kinematics(qc + h, 0.7), crank_kinematics(qc - h, 0.7)
    assert np.allclose(kin["x"] - np.cos(kin["qr"]) - 0.7 * np.cos(qc), 0, atol=1e-15)
    assert np.allclose(-np.sin(kin["qr"]) - 0.7 * np.sin(qc), 0, atol=1e-15)
    for name, derivative in (("qr", "r1"), ("x", "x1"), ("r1", "r2"), ("x1", "x2")):
        assert np.allclose((ahead[name] - behind[name]) / (2 * h), kin[derivative], atol=1e-7), name


def test_slider_crank_reference_reproduces_the_sundials_table():
    """Within the table's rounding (half a unit of its fifth digit) plus the example's own
    integration error at rtol 1e-6 (allowed 5e-6)."""
    reference = slider_crank_reference(SUNDIALS_TABLE[:, 0])
    for column, name in enumerate(("crank_angle", "slider_x", "rod_angle"), start=1):
        printed = SUNDIALS_TABLE[:, column]
        half_unit = 0.5 * 10.0 ** (np.floor(np.log10(np.abs(printed))) - 4)
        assert np.all(np.abs(reference[name] - printed) <= half_unit + 5e-6), name


def test_slider_crank_reference_obeys_newton_and_the_energy_balance():
    """The crank row of Newton's equations, which the reactions were not computed from, and
    d/dt (T + k (l - l0)^2/2) = -c l'^2 + F (x' - sin(qr) qr') (the power of the damper and of
    the example's constant force)."""
    a, k, c, l0, F = 0.5, 1.0, 1.0, 1.0, 1.0
    ref = slider_crank_reference(SLIDER_T)
    s = k * (ref["spring_length"] - l0) + c * ref["slider_vx"] / 2
    crank_row = (1.0 * ref["qc_tt"] + s * a * np.sin(ref["crank_angle"]) / 2
                 - a * np.sin(ref["crank_angle"]) * ref["R_x"] + a * np.cos(ref["crank_angle"]) * ref["R_y"])
    assert np.max(np.abs(crank_row)) < 1e-12

    def energy(t):
        r = slider_crank_reference(t)
        return {"E": r["kinetic_energy"] + k * (r["spring_length"] - l0) ** 2 / 2}
    power = -c * (ref["slider_vx"] / 2) ** 2 + F * (ref["slider_vx"] - np.sin(ref["rod_angle"]) * ref["rod_rate"])
    assert np.max(np.abs(central_difference(energy, SLIDER_T)["E"] - power)) < 1e-8
    # the rates are the derivatives of the angles and the position
    rates = central_difference(lambda t: slider_crank_reference(t), SLIDER_T)
    for position, rate in (("crank_angle", "crank_rate"), ("slider_x", "slider_vx"), ("rod_angle", "rod_rate")):
        assert np.max(np.abs(rates[position] - ref[rate])) < 1e-8, rate
    assert np.max(np.abs(rates["slider_vx"] - ref["x_tt"])) < 1e-8


PENDULUM_T = np.linspace(0.0, 3.0, 301)
SWUNG = dict(length1=0.7, length2=1.3, mass1=2.0, mass2=0.5, g=3.7, th1_0=2.5, th2_0=-1.0, rate1_0=0.4,
             rate2_0=-2.0)


@pytest.mark.parametrize("settings", [{}, SWUNG], ids=["default", "swung"])
def test_double_pendulum_reference_keeps_its_links_and_energy(settings):
    ref = double_pendulum_reference(PENDULUM_T, **settings)
    l1, l2 = settings.get("length1", 1.0), settings.get("length2", 1.0)
    dx, dy = ref["x2"] - ref["x1"], ref["y2"] - ref["y1"]
    assert np.max(np.abs(np.hypot(ref["x1"], ref["y1"]) - l1)) < 1e-14
    assert np.max(np.abs(np.hypot(dx, dy) - l2)) < 1e-14
    assert np.max(np.abs(ref["energy"] - ref["energy"][0])) < 1e-10 * max(1.0, abs(ref["energy"][0]))


@pytest.mark.parametrize("settings", [{}, SWUNG], ids=["default", "swung"])
def test_double_pendulum_reference_obeys_newton_with_its_tensions(settings):
    """Newton's Cartesian equations for each mass, the accelerations by differences in time."""
    t = PENDULUM_T[1:-1]
    ref = double_pendulum_reference(t, **settings)
    acc = central_difference(lambda s: double_pendulum_reference(s, **settings), t)
    m1, m2, g = settings.get("mass1", 1.0), settings.get("mass2", 1.0), settings.get("g", 9.81)
    l1, l2 = settings.get("length1", 1.0), settings.get("length2", 1.0)
    u1 = np.array([ref["x1"], ref["y1"]]) / l1
    u2 = np.array([ref["x2"] - ref["x1"], ref["y2"] - ref["y1"]]) / l2
    gravity = np.array([0.0, g])[:, None]
    a1, a2 = np.array([acc["vx1"], acc["vy1"]]), np.array([acc["vx2"], acc["vy2"]])
    scale = (m1 + m2) * g + np.max(np.abs(ref["R1"]))
    assert np.max(np.abs(m2 * a2 - m2 * gravity + ref["R2"] * u2)) < 1e-6 * scale
    assert np.max(np.abs(m1 * a1 - m1 * gravity + ref["R1"] * u1 - ref["R2"] * u2)) < 1e-6 * scale
    for position, velocity in (("x1", "vx1"), ("y1", "vy1"), ("x2", "vx2"), ("y2", "vy2")):
        assert np.max(np.abs(acc[position] - ref[velocity])) < 1e-8, velocity


KNIFE_T = np.linspace(0.0, 10.0, 501)
SKATES = [dict(), dict(mass=2.0, g=3.0, incline=1.1, x0=1.0, y0=-2.0, theta0=0.7, u0=1.5, omega0=-2.3),
          dict(theta0=0.4, u0=-0.5, omega0=0.0), dict(omega0=0.0)]


def skate_by_integration(t, mass=1.0, g=9.81, incline=0.5, x0=0.0, y0=0.0, theta0=0.0, u0=0.0, omega0=1.0):
    """The reduced equations x' = u cos th, y' = u sin th, th' = omega0, u' = g sin(incline) cos th."""
    solution = solve_ivp(lambda _, s: [s[3] * np.cos(s[2]), s[3] * np.sin(s[2]), omega0,
                                       g * np.sin(incline) * np.cos(s[2])],
                         (0.0, t[-1]), [x0, y0, theta0, u0], method="DOP853", t_eval=t, rtol=1e-13, atol=1e-13)
    return dict(zip(("x", "y", "theta", "u"), solution.y))


@pytest.mark.parametrize("skate", SKATES)
def test_knife_edge_closed_form_agrees_with_a_direct_integration(skate):
    closed, integrated = knife_edge_reference(KNIFE_T, **skate), skate_by_integration(KNIFE_T, **skate)
    for name in ("x", "y", "theta", "u"):
        assert np.max(np.abs(closed[name] - integrated[name])) < 1e-9 * max(1.0, np.max(np.abs(closed[name]))), name


@pytest.mark.parametrize("skate", SKATES)
def test_knife_edge_closed_form_obeys_newton_and_keeps_its_energy(skate):
    t = KNIFE_T[1:-1]
    ref = knife_edge_reference(t, **skate)
    acc = central_difference(lambda s: knife_edge_reference(s, **skate), t)
    m, g, incline = skate.get("mass", 1.0), skate.get("g", 9.81), skate.get("incline", 0.5)
    gs = g * np.sin(incline)
    normal = np.array([-np.sin(ref["theta"]), np.cos(ref["theta"])])
    scale = m * gs + np.max(np.abs(ref["R"]))
    assert np.max(np.abs(m * acc["vx"] - m * gs - ref["R"] * normal[0])) < 1e-7 * scale
    assert np.max(np.abs(m * acc["vy"] - ref["R"] * normal[1])) < 1e-7 * scale
    assert np.max(np.abs(acc["x"] - ref["vx"])) < 1e-8 * max(1.0, np.max(np.abs(ref["vx"])))
    assert np.max(np.abs(-np.sin(ref["theta"]) * ref["vx"] + np.cos(ref["theta"]) * ref["vy"])) < 1e-13 * scale
    energy = m * (ref["vx"] ** 2 + ref["vy"] ** 2) / 2 - m * gs * ref["x"]
    assert np.max(np.abs(energy - energy[0])) < 1e-10 * max(1.0, np.max(np.abs(energy)))
