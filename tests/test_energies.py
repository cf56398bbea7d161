"""The declaration by energies: every planar built-in model, its kinetic and potential energy
and its non-conservative forces written here afresh, derives (Lagrange's equations in
simulate.models.builder) the mass matrix and forces of its Newton declaration, to round-off
at random states; a double pendulum in its two angles, whose mass matrix depends on the
state, derives the velocity-quadratic terms of the textbook equations; and what is not a
quadratic form in the velocities, or both forms at once, is refused in one line."""

import numpy as np
import pytest
import sympy as sp

from simulate.errors import UsageError
from simulate.models import MODELS
from simulate.models.builder import Mechanism, derive

SAMPLES = 20


def declared(name, parameters, coordinates):
    """A Mechanism with the built-in's parameters and coordinates (names and order)."""
    model = MODELS[name]
    m = Mechanism(name, "by energies")
    symbols = {p.name: m.parameter(p.name, p.default, positive=p.positive) for p in model.parameters}
    pairs = [m.coordinate(q, v) for q, v in zip(model.coordinates, model.velocities)]
    assert list(symbols) == parameters and [q.name for q, _ in pairs] == coordinates
    return m, symbols, [q for q, _ in pairs], [v for _, v in pairs]


def pendulum():
    m, p, (x, y), (vx, vy) = declared("pendulum", ["length", "mass", "g", "v0"], ["x", "y"])
    m.kinetic_energy(p["mass"] * (vx**2 + vy**2) / 2)
    m.potential_energy(-p["mass"] * p["g"] * y)  # y points down
    return m


def vehicle():
    m, p, (x, y, theta), (vx, vy, omega) = declared(
        "vehicle", ["wheelbase", "mass", "drag", "steer_mean", "steer_amplitude", "steer_frequency", "drive_force"],
        ["x", "y", "theta"])
    m.kinetic_energy(p["mass"] * (vx**2 + vy**2) / 2)  # the chassis has no inertia
    speed, P = sp.sqrt(vx**2 + vy**2), p["drive_force"]
    m.generalized_forces([P * sp.cos(theta) - p["drag"] * speed * vx, -P * sp.sin(theta) - p["drag"] * speed * vy, 0])
    return m


def slider_crank():
    m, p, (qc, x, qr), v = declared(
        "slider-crank", ["crank_length", "crank_inertia", "rod_mass", "rod_inertia", "stiffness", "damping",
                         "free_length", "force"], ["crank_angle", "slider_x", "rod_angle"])
    a = p["crank_length"]
    m.kinetic_energy((p["crank_inertia"] * v[0] ** 2 + p["rod_mass"] * v[1] ** 2 + p["rod_inertia"] * v[2] ** 2) / 2)
    # the spring from the crank's midpoint to the rod's, its gradient by sympy, not the example's formulas
    spring = sp.Matrix([x - sp.cos(qr) / 2 - a * sp.cos(qc) / 2, -sp.sin(qr) / 2 - a * sp.sin(qc) / 2])
    length = sp.sqrt(spring.dot(spring))
    m.potential_energy(p["stiffness"] * (length - p["free_length"]) ** 2 / 2)
    gradient = [sp.diff(length, c) for c in (qc, x, qr)]
    rate = sum(g * w for g, w in zip(gradient, v))
    F = p["force"]
    m.generalized_forces([-p["damping"] * rate * g for g in gradient])
    m.generalized_forces([0, F, -F * sp.sin(qr)])  # the example's constant force, as it writes it
    return m


def double_pendulum():
    m, p, (x1, y1, x2, y2), (vx1, vy1, vx2, vy2) = declared(
        "double-pendulum", ["length1", "length2", "mass1", "mass2", "g"], ["x1", "y1", "x2", "y2"])
    m.kinetic_energy(p["mass1"] * (vx1**2 + vy1**2) / 2 + p["mass2"] * (vx2**2 + vy2**2) / 2)
    m.potential_energy(-p["g"] * (p["mass1"] * y1 + p["mass2"] * y2))
    return m


def knife_edge():
    m, p, (x, y, theta), (vx, vy, omega) = declared("knife-edge", ["mass", "inertia", "g", "incline"],
                                                    ["x", "y", "theta"])
    m.kinetic_energy(p["mass"] * (vx**2 + vy**2) / 2 + p["inertia"] * omega**2 / 2)
    m.potential_energy(-p["mass"] * p["g"] * sp.sin(p["incline"]) * x)  # x points downhill
    return m


BY_ENERGIES = {"pendulum": pendulum, "vehicle": vehicle, "slider-crank": slider_crank,
               "double-pendulum": double_pendulum, "knife-edge": knife_edge}


def numeric(m, eq):
    arguments = [m.t, m.coordinates, m.velocities, [m._symbols[p.name] for p in m.parameters]]
    return (sp.lambdify(arguments[1:2] + arguments[3:], eq.mass_matrix, "numpy"),
            sp.lambdify(arguments, eq.forces, "numpy"))


def test_every_planar_built_in_model_is_covered():
    assert set(BY_ENERGIES) == set(MODELS) - {"heavy-top", "rolling-disc"}


@pytest.mark.parametrize("name", BY_ENERGIES)
def test_energies_derive_the_newton_declaration(name):
    m = BY_ENERGIES[name]()
    m.holonomic("anything", m.coordinates[0])  # derive needs a constraint; M and f do not depend on it
    mass_matrix, forces = numeric(m, derive(m))
    model, rng = MODELS[name], np.random.default_rng(7)
    for _ in range(SAMPLES):
        n = len(model.coordinates)
        t, q, v = rng.uniform(0, 10), rng.normal(size=n) * 2, rng.normal(size=n) * 2
        p = tuple(prm.default * rng.uniform(0.5, 2.0) if prm.positive else prm.default + rng.normal()
                  for prm in model.parameters)
        if name == "slider-crank":
            p = (rng.uniform(0.1, 0.9),) + p[1:]  # a crank shorter than its rod
        M, f = model.mass_matrix(list(q), p), model.forces(t, list(q), list(v), p)
        scale = max(1.0, np.max(np.abs(M)), np.max(np.abs(f)))
        np.testing.assert_allclose(mass_matrix(q, p), M, rtol=0, atol=1e-13 * scale)
        np.testing.assert_allclose(np.ravel(forces(t, q, v, p)), f, rtol=0, atol=1e-13 * scale)


def test_a_state_dependent_mass_matrix_gives_the_velocity_quadratic_terms():
    """The double pendulum in the angles th1, th2 of its links from the downward vertical:
    T = (m1 + m2) l1^2 w1^2/2 + m2 l2^2 w2^2/2 + m2 l1 l2 cos(th1 - th2) w1 w2; Lagrange's
    equations written out (the textbook's, d = th1 - th2):
        (m1 + m2) l1^2 w1' + m2 l1 l2 cos(d) w2' = -m2 l1 l2 sin(d) w2^2 - (m1 + m2) g l1 sin th1
        m2 l1 l2 cos(d) w1' + m2 l2^2 w2'        =  m2 l1 l2 sin(d) w1^2 - m2 g l2 sin th2"""
    m = Mechanism("angles", "double pendulum in angles")
    l1, l2, m1, m2, g = (m.parameter(name, 1.0, positive=True) for name in ("l1", "l2", "m1", "m2", "g"))
    th1, w1 = m.coordinate("th1", "w1")
    th2, w2 = m.coordinate("th2", "w2")
    m.kinetic_energy((m1 + m2) * l1**2 * w1**2 / 2 + m2 * l2**2 * w2**2 / 2 + m2 * l1 * l2 * sp.cos(th1 - th2) * w1 * w2)
    m.potential_energy(-g * ((m1 + m2) * l1 * sp.cos(th1) + m2 * l2 * sp.cos(th2)))
    m.holonomic("anything", th1)
    mass_matrix, forces = numeric(m, derive(m))
    rng = np.random.default_rng(3)
    for _ in range(SAMPLES):
        q, v, p = rng.normal(size=2) * 2, rng.normal(size=2) * 3, tuple(rng.uniform(0.5, 2.0, size=5))
        L1, L2, M1, M2, G = p
        d = q[0] - q[1]
        M = [[(M1 + M2) * L1**2, M2 * L1 * L2 * np.cos(d)], [M2 * L1 * L2 * np.cos(d), M2 * L2**2]]
        f = [-M2 * L1 * L2 * np.sin(d) * v[1] ** 2 - (M1 + M2) * G * L1 * np.sin(q[0]),
             M2 * L1 * L2 * np.sin(d) * v[0] ** 2 - M2 * G * L2 * np.sin(q[1])]
        np.testing.assert_allclose(mass_matrix(q, p), M, rtol=0, atol=1e-13 * np.max(np.abs(M)))
        np.testing.assert_allclose(np.ravel(forces(0.0, q, v, p)), f, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(f))))


@pytest.mark.parametrize("T, message", [
    ("m * v**3", "not quadratic in the velocities"),
    ("m * v + m * v**2", "not a quadratic form"),
    ("m * x", "not a quadratic form"),
    ("m * t * v**2", "uses t"),
])
def test_what_is_not_a_kinetic_energy_is_refused(T, message):
    m = Mechanism("bad", "bad")
    mass = m.parameter("m", 1.0, positive=True)
    x, v = m.coordinate("x", "v")
    with pytest.raises(UsageError, match=message):
        m.kinetic_energy(sp.sympify(T, locals={"m": mass, "x": x, "v": v, "t": m.t}))


def test_one_form_or_the_other():
    m = Mechanism("both", "both")
    x, v = m.coordinate("x", "v")
    m.mass_matrix([[1]])
    with pytest.raises(UsageError, match="already declared by mass_matrix/forces"):
        m.kinetic_energy(v**2 / 2)
    m = Mechanism("both", "both")
    x, v = m.coordinate("x", "v")
    m.potential_energy(x**2)
    with pytest.raises(UsageError, match="already declared by its energies"):
        m.forces([0])
    m.holonomic("c", x)
    with pytest.raises(UsageError, match="kinetic_energy"):
        derive(m)


def test_the_rolling_disc_by_energies_equals_sympy_mechanics_lagrange():
    """The built-in rolling disc's M and f (its energies through rigid_body and the builder)
    against sympy.physics.mechanics' own: the disc as a mechanics RigidBody in the same five
    coordinates (contact x, y; yaw, lean, spin as Rz Rx Ry), its Lagrangian, LagrangesMethod's
    mass matrix and forcing, without the rolling constraints (which enter as G^T lam)."""
    from sympy.physics import mechanics as me

    model = MODELS["rolling-disc"]
    q = me.dynamicsymbols("x y yaw lean spin")
    qd = [c.diff() for c in q]
    mass, radius, g = sp.symbols("mass radius g", positive=True)
    N = me.ReferenceFrame("N")
    Y = N.orientnew("Y", "Axis", [q[2], N.z])
    L = Y.orientnew("L", "Axis", [q[3], Y.x])
    R = L.orientnew("R", "Axis", [q[4], L.y])
    origin = me.Point("O")
    origin.set_vel(N, 0)
    centre = origin.locatenew("D", q[0] * N.x + q[1] * N.y + radius * L.z)
    centre.set_vel(N, centre.pos_from(origin).dt(N))
    disc = me.RigidBody("disc", centre, R, mass, (me.inertia(R, mass * radius**2 / 4, mass * radius**2 / 2,
                                                               mass * radius**2 / 4), centre))
    disc.potential_energy = mass * g * centre.pos_from(origin).dot(N.z)
    lagrange = me.LagrangesMethod(me.Lagrangian(N, disc), q)
    lagrange.form_lagranges_equations()
    speeds = sp.symbols("v0:5")
    plain = {**dict(zip(qd, speeds)), **{c: sp.Symbol(f"q{i}") for i, c in enumerate(q)}}
    positions = [plain[c] for c in q]
    M = sp.lambdify([positions, (mass, radius, g)], lagrange.mass_matrix.subs(plain), "numpy")
    f = sp.lambdify([positions, speeds, (mass, radius, g)], lagrange.forcing.subs(plain), "numpy")
    rng = np.random.default_rng(11)
    assert [p.name for p in model.parameters] == ["mass", "radius", "g"]
    for _ in range(SAMPLES):
        state, rates = rng.uniform(-1.2, 1.2, size=5), rng.normal(size=5) * 2
        p = (rng.uniform(0.5, 2), rng.uniform(0.2, 1), rng.uniform(5, 15))
        expected_M, expected_f = np.array(M(state, p), dtype=float), np.ravel(np.array(f(state, rates, p), dtype=float))
        scale = max(1.0, np.max(np.abs(expected_f)))
        np.testing.assert_allclose(model.mass_matrix(list(state), p), expected_M, rtol=0, atol=1e-13 * np.max(np.abs(expected_M)))
        np.testing.assert_allclose(model.forces(0.0, list(state), list(rates), p), expected_f, rtol=0, atol=1e-12 * scale)
