"""The source's vehicle: a particle on a massless two-wheeled chassis that may not skid.

State ``q = (x, y, theta)``, ``v = (vx, vy, omega)``; chassis direction
``(cos theta, -sin theta)`` (the source's sign convention), wheelbase ``L``. The two
velocity constraints (each wheel moves perpendicular to its axle) are not integrable:
there is no ``phi``. The multipliers are the lateral wheel reactions themselves,
``lam = (R_R, R_F)``, and the third Newton row, with no inertia, is the chassis' moment
balance ``(L/2)(R_F cos(alpha) - R_R) = 0``.

The driver is part of the parameters: steering ``alpha(t) = a0 + a1 sin(w t)`` and a
constant drive force ``P``; the defaults are the source's "drunk driver".
"""

import math

import numpy as np

from simulate.models.base import Model, Parameter

WHEELBASE, MASS, DRAG, STEER_MEAN, STEER_AMPLITUDE, STEER_FREQUENCY, DRIVE_FORCE = range(7)


def driver(t, p):
    """Steering angle, its rate and the drive force at time t."""
    w = p[STEER_FREQUENCY]
    alpha = p[STEER_MEAN] + p[STEER_AMPLITUDE] * math.sin(w * t)
    alpha_rate = p[STEER_AMPLITUDE] * w * math.cos(w * t)
    return alpha, alpha_rate, p[DRIVE_FORCE]


def initial_state(p):
    return np.zeros(3), np.zeros(3)  # at rest at the origin, as the source starts


def mass_matrix(q, p):
    m = p[MASS]
    return np.array(((m, 0.0, 0.0), (0.0, m, 0.0), (0.0, 0.0, 0.0)))  # massless chassis


def forces(t, q, v, p):
    _, _, drive = driver(t, p)
    c_speed = p[DRAG] * math.sqrt(v[0] * v[0] + v[1] * v[1])
    theta = q[2]
    return np.array([drive * math.cos(theta) - c_speed * v[0], -drive * math.sin(theta) - c_speed * v[1], 0.0])


def constraint_matrix(t, q, p):
    alpha, _, _ = driver(t, p)
    theta, half = q[2], 0.5 * p[WHEELBASE]
    return np.array((
        (math.sin(theta), math.cos(theta), half),  # rear wheel
        (math.sin(theta + alpha), math.cos(theta + alpha), -half * math.cos(alpha)),  # front wheel
    ))


def gamma(t, q, v, p):
    alpha, alpha_rate, _ = driver(t, p)
    theta, half = q[2], 0.5 * p[WHEELBASE]
    vx, vy, omega = v[0], v[1], v[2]
    front = theta + alpha
    return np.array([
        (-math.cos(theta) * vx + math.sin(theta) * vy) * omega,
        # the source's printed text lost the minus before the last term (models.md)
        (-math.cos(front) * vx + math.sin(front) * vy) * (omega + alpha_rate) - half * math.sin(alpha) * omega * alpha_rate,
    ])


def physical_reactions(t, q, v, lam, p):
    return np.array([lam[0], lam[1]])


def residual_values(t, q, v, p):
    return constraint_matrix(t, q, p) @ np.asarray(v)


def residual_scales(q, v, p):
    size = math.hypot(v[0], v[1]) + p[WHEELBASE] * abs(v[2])
    return np.array([size, size])


def extra_values(t, q, v, p):
    alpha, alpha_rate, drive = driver(t, p)
    return np.array([math.sqrt(v[0] * v[0] + v[1] * v[1]), alpha, alpha_rate, drive])


VEHICLE = Model(
    name="vehicle",
    summary="particle on a massless chassis with two wheels that may not slip sideways (non-holonomic)",
    parameters=(
        Parameter("wheelbase", 1.0, "wheelbase L [m]", positive=True),
        Parameter("mass", 1.0, "mass m [kg]", positive=True),
        Parameter("drag", 0.1, "drag coefficient c: drag force -c |v| v [kg/m]"),
        Parameter("steer_mean", 0.1, "steering alpha(t) = steer_mean + steer_amplitude sin(steer_frequency t) [rad]"),
        Parameter("steer_amplitude", 0.2, "amplitude of the steering oscillation [rad]"),
        Parameter("steer_frequency", 1.0, "angular frequency of the steering oscillation [rad/s]"),
        Parameter("drive_force", 0.2, "constant drive force P on the rear wheel [N]"),
    ),
    coordinates=("x", "y", "theta"),
    velocities=("vx", "vy", "omega"),
    reactions=("R_R", "R_F"),
    residuals=("rear_axle_residual", "front_axle_residual"),
    extras=("speed", "alpha", "alpha_rate", "P"),
    default_rtol=1e-5,  # the source's RelTol
    default_atol=1e-8,  # the source's AbsTol, heading corrected from the printed 10^(8)
    default_duration=120.0,
    initial_state=initial_state,
    mass_matrix=mass_matrix,
    forces=forces,
    constraint_matrix=constraint_matrix,
    gamma=gamma,
    physical_reactions=physical_reactions,
    residual_values=residual_values,
    residual_scales=residual_scales,
    extra_values=extra_values,
    description={
        "schema": "driftlab.model/1",
        "name": "vehicle",
        "summary": "particle on a massless chassis with two wheels that may not slip sideways (non-holonomic)",
        "parameters": [
            {"name": "wheelbase", "default": 1.0, "unit": "m", "help": "wheelbase L", "positive": True},
            {"name": "mass", "default": 1.0, "unit": "kg", "help": "mass m", "positive": True},
            {"name": "drag", "default": 0.1, "unit": "kg/m", "help": "drag coefficient c: drag force -c |v| v"},
            {"name": "steer_mean", "default": 0.1, "unit": "rad", "help": "mean steering angle"},
            {"name": "steer_amplitude", "default": 0.2, "unit": "rad", "help": "amplitude of the steering oscillation"},
            {"name": "steer_frequency", "default": 1.0, "unit": "rad/s", "help": "angular frequency of the steering"},
            {"name": "drive_force", "default": 0.2, "unit": "N", "help": "constant drive force P on the rear wheel"},
        ],
        "coordinates": ["x", "y", "theta"],
        "velocities": ["vx", "vy", "omega"],
        "units": {"x": "m", "y": "m", "theta": "rad", "vx": "m/s", "vy": "m/s", "omega": "rad/s", "R_R": "N",
                  "R_F": "N", "rear_axle_residual": "m/s", "front_axle_residual": "m/s", "speed": "m/s",
                  "alpha": "rad", "alpha_rate": "rad/s", "P": "N"},
        "reactions": [{"name": "R_R", "help": "lateral reaction of the rear wheel"},
                      {"name": "R_F", "help": "lateral reaction of the front wheel"}],
        "residuals": [
            {"name": "rear_axle_residual", "expression": "sin(theta)*vx + cos(theta)*vy + wheelbase*omega/2",
             "scale": "sqrt(vx**2 + vy**2) + wheelbase*abs(omega)", "level": "velocity"},
            {"name": "front_axle_residual",
             "expression": "sin(theta + (steer_mean + steer_amplitude*sin(steer_frequency*t)))*vx + cos(theta + (steer_mean + steer_amplitude*sin(steer_frequency*t)))*vy - wheelbase*cos((steer_mean + steer_amplitude*sin(steer_frequency*t)))*omega/2",
             "scale": "sqrt(vx**2 + vy**2) + wheelbase*abs(omega)", "level": "velocity"},
        ],
        "extras": [
            {"name": "speed", "expression": "sqrt(vx**2 + vy**2)"},
            {"name": "alpha", "expression": "(steer_mean + steer_amplitude*sin(steer_frequency*t))"},
            {"name": "alpha_rate", "expression": "steer_amplitude*steer_frequency*cos(steer_frequency*t)"},
            {"name": "P", "expression": "drive_force"},
        ],
        "geometry": {  # the chassis points along (cos theta, -sin theta), the front wheel along theta + alpha
            "y_down": False,
            "size": "wheelbase",
            "points": {
                "rear": ["x - wheelbase*cos(theta)/2", "y + wheelbase*sin(theta)/2"],
                "front": ["x + wheelbase*cos(theta)/2", "y - wheelbase*sin(theta)/2"],
                "rear_wheel_back": ["x - 0.675*wheelbase*cos(theta)", "y + 0.675*wheelbase*sin(theta)"],
                "rear_wheel_front": ["x - 0.325*wheelbase*cos(theta)", "y + 0.325*wheelbase*sin(theta)"],
                "front_wheel_back": ["x + wheelbase*cos(theta)/2 - 0.175*wheelbase*cos(theta + alpha)",
                                     "y - wheelbase*sin(theta)/2 + 0.175*wheelbase*sin(theta + alpha)"],
                "front_wheel_front": ["x + wheelbase*cos(theta)/2 + 0.175*wheelbase*cos(theta + alpha)",
                                      "y - wheelbase*sin(theta)/2 - 0.175*wheelbase*sin(theta + alpha)"],
                "centre": ["x", "y"],
            },
            "links": [{"name": "chassis", "from": "rear", "to": "front"},
                      {"name": "rear_wheel", "from": "rear_wheel_back", "to": "rear_wheel_front"},
                      {"name": "front_wheel", "from": "front_wheel_back", "to": "front_wheel_front"}],
            "bodies": ["centre"],
            "arrows": [{"name": "rear_reaction", "at": "rear", "vector": ["R_R*sin(theta)", "R_R*cos(theta)"]},
                       {"name": "front_reaction", "at": "front",
                        "vector": ["R_F*sin(theta + alpha)", "R_F*cos(theta + alpha)"]},
                       {"name": "drive", "at": "rear", "vector": ["P*cos(theta)", "-P*sin(theta)"]}],
            "trails": ["centre"],
        },
    },
)
