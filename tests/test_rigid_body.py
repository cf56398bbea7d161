"""The rigid-body helper (Mechanism.rigid_body): its rotation is a rotation and its angular
velocity is the one the rotation's rate says (R^T R' = [w]x), in Euler parameters and in
angles; the Euler parameters come with the unit-norm constraint and its recorded
residuals; and the mass matrix it gives is invertible on and off the unit sphere."""

import numpy as np
import pytest
import sympy as sp

from simulate.errors import UsageError
from simulate.models.builder import Mechanism, derive


def numeric(expression, symbols):
    return sp.lambdify(symbols, expression, "numpy")


def unskew(W):
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


def rate_check(m, body, q_values, v_values):
    """R orthonormal, det 1; R^T R' = [w_body]x and R w_body = w_world at (q, v)."""
    symbols = m.coordinates + m.velocities
    values = [*q_values, *v_values]
    R = np.array(numeric(body.rotation, symbols)(*values), dtype=float)
    R_rate = np.array(numeric(sum((body.rotation.diff(q) * v for q, v in zip(m.coordinates, m.velocities)),
                                  sp.zeros(3, 3)), symbols)(*values), dtype=float)
    w_body = np.ravel(numeric(body.body_angular_velocity, symbols)(*values))
    w_world = np.ravel(numeric(body.angular_velocity, symbols)(*values))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    W = R.T @ R_rate
    np.testing.assert_allclose(W, -W.T, atol=1e-13)
    np.testing.assert_allclose(unskew(W), w_body, atol=1e-13)
    np.testing.assert_allclose(R @ w_body, w_world, atol=1e-13)


def test_euler_parameters_rotation_and_angular_velocity():
    m = Mechanism("body", "a free rotor")
    body = m.rigid_body("b", 1, (1, 2, 3), orientation="euler-parameters")
    rng = np.random.default_rng(5)
    for _ in range(10):
        e = rng.normal(size=4)
        e /= np.linalg.norm(e)
        rate = rng.normal(size=4)
        rate -= e * (e @ rate)  # on the velocity constraint e . e' = 0
        rate_check(m, body, e, rate)
    names = [c.name for c in m.constraints]
    assert names == ["b_quaternion_norm"]
    assert [r.name for r in m.residuals] == ["b_quaternion_norm_residual", "b_quaternion_norm_velocity_residual"]
    assert sp.expand(m.constraints[0].expression - (sum(q**2 for q in m.coordinates) - 1)) == 0


@pytest.mark.parametrize("axes", ["zxz", "zxy", "xyz"])
def test_angles_rotation_and_angular_velocity(axes):
    m = Mechanism("body", "a rotor in angles")
    angles = [m.coordinate(name, f"{name}_rate")[0] for name in ("a", "b", "c")]
    body = m.rigid_body("r", 1, (1, 2, 3), orientation=angles, axes=axes)
    rng = np.random.default_rng(6)
    for _ in range(10):
        rate_check(m, body, rng.uniform(-3, 3, size=3), rng.normal(size=3))


def test_the_mass_matrix_of_euler_parameters_is_invertible_and_the_kinetic_energy_physical():
    """The spare inertia makes M regular in the direction of e, where T alone is blind; on
    e . e' = 0 the declared T is w^T J w / 2 plus the translation of the centre of mass."""
    m = Mechanism("top", "a top")
    mass, l = m.parameter("mass", 2.0, positive=True), m.parameter("l", 0.3, positive=True)
    body = m.rigid_body("b", mass, (0.1, 0.2, 0.3), centre=(0, 0, l))
    m.extra("T", body.kinetic_energy)
    M = numeric(derive(m).mass_matrix, m.coordinates + [mass, l])
    T = numeric(m._kinetic, m.coordinates + m.velocities + [mass, l])
    rng = np.random.default_rng(8)
    for _ in range(10):
        e = rng.normal(size=4)
        matrix = np.array(M(*e, 2.0, 0.3), dtype=float)
        assert np.min(np.linalg.eigvalsh(matrix)) > 1e-3 * np.dot(e, e)  # off the unit sphere too
        e /= np.linalg.norm(e)
        rate = rng.normal(size=4)
        rate -= e * (e @ rate)
        w = 2 * np.array([[-e[1], e[0], e[3], -e[2]], [-e[2], -e[3], e[0], e[1]], [-e[3], e[2], -e[1], e[0]]]) @ rate
        # the centre at R (0, 0, l) moves with w x (R c): its speed is |w_body x c|
        centre_speed = np.linalg.norm(np.cross(w, [0, 0, 0.3]))
        expected = 0.5 * (0.1 * w[0] ** 2 + 0.2 * w[1] ** 2 + 0.3 * w[2] ** 2) + 0.5 * 2.0 * centre_speed**2
        assert T(*e, *rate, 2.0, 0.3) == pytest.approx(expected, rel=1e-13)


def test_bad_bodies_are_refused_in_one_line():
    m = Mechanism("bad", "bad")
    with pytest.raises(UsageError, match="inertia must be three principal moments"):
        m.rigid_body("a", 1, (1, 2))
    with pytest.raises(UsageError, match="orientation must be 'euler-parameters' or three angle coordinates"):
        m.rigid_body("b", 1, (1, 2, 3), orientation="angles")
    x, _ = m.coordinate("x", "vx")
    with pytest.raises(UsageError, match="axes must be three of x, y, z"):
        m.rigid_body("c", 1, (1, 2, 3), orientation=(x, x, x), axes="zzx")
