"""The source's "hanging mouse": a pendulum in Cartesian coordinates.

Mass ``m`` at ``(x, y)`` relative to the pivot, the y axis pointing down (gravity ``+m g``
in y), cable length ``l``, the cable tension ``R`` an unknown. The position constraint is
written ``phi = (x^2 + y^2 - l^2) / 2`` so that its Jacobian is ``G = [x, y]``, the
source's last matrix row; then ``M dv/dt = f + G^T lam`` says ``lam = -R / r``.
"""

import math

import numpy as np

from simulate.models.base import Model, Parameter

LENGTH, MASS, GRAVITY, V0 = range(4)


def initial_state(p):
    return np.array([0.0, p[LENGTH]]), np.array([p[V0], 0.0])


def mass_matrix(q, p):
    return np.array(((p[MASS], 0.0), (0.0, p[MASS])))


def forces(t, q, v, p):
    return np.array([0.0, p[MASS] * p[GRAVITY]])


def constraint_matrix(t, q, p):
    return np.array(((q[0], q[1]),))


def gamma(t, q, v, p):
    # d/dt (x vx + y vy) = x ax + y ay + vx^2 + vy^2 = 0
    return np.array([-(v[0] * v[0] + v[1] * v[1])])


def phi(q, p):
    return np.array([0.5 * (q[0] * q[0] + q[1] * q[1] - p[LENGTH] * p[LENGTH])])


def physical_reactions(t, q, v, lam, p):
    # m a = f + G^T lam = f + lam (x, y), and the tension pulls along -(x, y)/r: R = -lam r
    return np.array([-lam[0] * math.sqrt(q[0] * q[0] + q[1] * q[1])])


def residual_values(t, q, v, p):
    return np.array([q[0] * q[0] + q[1] * q[1] - p[LENGTH] * p[LENGTH], q[0] * v[0] + q[1] * v[1]])


def residual_scales(q, v, p):
    return np.array([p[LENGTH] ** 2, p[LENGTH] * math.hypot(v[0], v[1])])


def extra_values(t, q, v, p):
    m = p[MASS]
    return np.array([0.5 * m * (v[0] * v[0] + v[1] * v[1]) - m * p[GRAVITY] * q[1]])


PENDULUM = Model(
    name="pendulum",
    summary="mass on a cable in Cartesian coordinates (x, y), y down; the tension R is an unknown",
    parameters=(
        Parameter("length", 1.0, "cable length l [m]", positive=True),
        Parameter("mass", 1.0, "mass m [kg]", positive=True),
        Parameter("g", 9.81, "gravitational acceleration [m/s^2] (along +y, which points down)"),
        Parameter("v0", 1.0, "initial horizontal speed V0 at the bottom [m/s]"),
    ),
    coordinates=("x", "y"),
    velocities=("vx", "vy"),
    reactions=("R",),
    residuals=("position_residual", "velocity_residual"),
    extras=("energy",),
    default_rtol=1e-3,  # MATLAB ode45's defaults, as the source runs it
    default_atol=1e-6,
    default_duration=10.0,
    initial_state=initial_state,
    mass_matrix=mass_matrix,
    forces=forces,
    constraint_matrix=constraint_matrix,
    gamma=gamma,
    physical_reactions=physical_reactions,
    residual_values=residual_values,
    residual_scales=residual_scales,
    extra_values=extra_values,
    phi=phi,
    one_sided_reactions={"R": "the cable would go slack; this model holds the mass like a rigid rod"},
    description={
        "schema": "driftlab.model/1",
        "name": "pendulum",
        "summary": "mass on a cable in Cartesian coordinates (x, y), y down; the tension R is an unknown",
        "parameters": [
            {"name": "length", "default": 1.0, "unit": "m", "help": "cable length l", "positive": True},
            {"name": "mass", "default": 1.0, "unit": "kg", "help": "mass m", "positive": True},
            {"name": "g", "default": 9.81, "unit": "m/s^2", "help": "gravitational acceleration (along +y, down)"},
            {"name": "v0", "default": 1.0, "unit": "m/s", "help": "initial horizontal speed at the bottom"},
        ],
        "coordinates": ["x", "y"],
        "velocities": ["vx", "vy"],
        "units": {"x": "m", "y": "m", "vx": "m/s", "vy": "m/s", "R": "N", "position_residual": "m^2",
                  "velocity_residual": "m^2/s", "energy": "J"},
        "reactions": [{"name": "R", "help": "cable tension",
                       "one_sided": "the cable would go slack; this model holds the mass like a rigid rod"}],
        "residuals": [
            {"name": "position_residual", "expression": "x**2 + y**2 - length**2", "scale": "length**2",
             "level": "position"},
            {"name": "velocity_residual", "expression": "x*vx + y*vy", "scale": "length*sqrt(vx**2 + vy**2)",
             "level": "velocity"},
        ],
        "extras": [{"name": "energy", "expression": "mass*(vx**2 + vy**2)/2 - g*mass*y", "conserved": True}],
        "geometry": {
            "y_down": True,
            "size": "length",
            "points": {"pivot": ["0", "0"], "mass": ["x", "y"]},
            "links": [{"name": "cable", "from": "pivot", "to": "mass"}],
            "bodies": ["mass"],
            "arrows": [{"name": "tension", "at": "mass",
                        "vector": ["-R*x/sqrt(x**2 + y**2)", "-R*y/sqrt(x**2 + y**2)"]}],
            "trails": ["mass"],
        },
    },
)
