"""The pendulum's and the vehicle's model functions and descriptions as they were written by
hand from the equations (``/work/shared/docs/models.md``), before the builder generated them:
the independent truth the generated ones are tested against (tests/test_builder.py)."""

import math

import numpy as np

LENGTH, MASS, GRAVITY, V0 = range(4)  # the pendulum's p
WHEELBASE, VEHICLE_MASS, DRAG, STEER_MEAN, STEER_AMPLITUDE, STEER_FREQUENCY, DRIVE_FORCE = range(7)  # the vehicle's


class Pendulum:
    """simulate/models/pendulum.py as it was: G = [x, y] from phi = (x^2 + y^2 - l^2) / 2."""

    @staticmethod
    def initial_state(p):
        return np.array([0.0, p[LENGTH]]), np.array([p[V0], 0.0])

    @staticmethod
    def mass_matrix(q, p):
        return np.array(((p[MASS], 0.0), (0.0, p[MASS])))

    @staticmethod
    def forces(t, q, v, p):
        return np.array([0.0, p[MASS] * p[GRAVITY]])

    @staticmethod
    def constraint_matrix(t, q, p):
        return np.array(((q[0], q[1]),))

    @staticmethod
    def gamma(t, q, v, p):
        # d/dt (x vx + y vy) = x ax + y ay + vx^2 + vy^2 = 0
        return np.array([-(v[0] * v[0] + v[1] * v[1])])

    @staticmethod
    def phi(q, p):
        return np.array([0.5 * (q[0] * q[0] + q[1] * q[1] - p[LENGTH] * p[LENGTH])])

    @staticmethod
    def physical_reactions(t, q, v, lam, p):
        # m a = f + G^T lam = f + lam (x, y), and the tension pulls along -(x, y)/r: R = -lam r
        return np.array([-lam[0] * math.sqrt(q[0] * q[0] + q[1] * q[1])])

    @staticmethod
    def residual_values(t, q, v, p):
        return np.array([q[0] * q[0] + q[1] * q[1] - p[LENGTH] * p[LENGTH], q[0] * v[0] + q[1] * v[1]])

    @staticmethod
    def residual_scales(q, v, p):
        return np.array([p[LENGTH] ** 2, p[LENGTH] * math.hypot(v[0], v[1])])

    @staticmethod
    def extra_values(t, q, v, p):
        m = p[MASS]
        return np.array([0.5 * m * (v[0] * v[0] + v[1] * v[1]) - m * p[GRAVITY] * q[1]])


PENDULUM_DESCRIPTION = {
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
}


class Vehicle:
    """simulate/models/vehicle.py as it was, gamma derived by hand (the source's sign corrected)."""

    @staticmethod
    def driver(t, p):
        """Steering angle, its rate and the drive force at time t."""
        w = p[STEER_FREQUENCY]
        alpha = p[STEER_MEAN] + p[STEER_AMPLITUDE] * math.sin(w * t)
        alpha_rate = p[STEER_AMPLITUDE] * w * math.cos(w * t)
        return alpha, alpha_rate, p[DRIVE_FORCE]

    @staticmethod
    def initial_state(p):
        return np.zeros(3), np.zeros(3)  # at rest at the origin, as the source starts

    @staticmethod
    def mass_matrix(q, p):
        m = p[VEHICLE_MASS]
        return np.array(((m, 0.0, 0.0), (0.0, m, 0.0), (0.0, 0.0, 0.0)))  # massless chassis

    @staticmethod
    def forces(t, q, v, p):
        _, _, drive = Vehicle.driver(t, p)
        c_speed = p[DRAG] * math.sqrt(v[0] * v[0] + v[1] * v[1])
        theta = q[2]
        return np.array([drive * math.cos(theta) - c_speed * v[0], -drive * math.sin(theta) - c_speed * v[1], 0.0])

    @staticmethod
    def constraint_matrix(t, q, p):
        alpha, _, _ = Vehicle.driver(t, p)
        theta, half = q[2], 0.5 * p[WHEELBASE]
        return np.array((
            (math.sin(theta), math.cos(theta), half),  # rear wheel
            (math.sin(theta + alpha), math.cos(theta + alpha), -half * math.cos(alpha)),  # front wheel
        ))

    @staticmethod
    def gamma(t, q, v, p):
        alpha, alpha_rate, _ = Vehicle.driver(t, p)
        theta, half = q[2], 0.5 * p[WHEELBASE]
        vx, vy, omega = v[0], v[1], v[2]
        front = theta + alpha
        return np.array([
            (-math.cos(theta) * vx + math.sin(theta) * vy) * omega,
            # the source's printed text lost the minus before the last term (models.md)
            (-math.cos(front) * vx + math.sin(front) * vy) * (omega + alpha_rate) - half * math.sin(alpha) * omega * alpha_rate,
        ])

    @staticmethod
    def physical_reactions(t, q, v, lam, p):
        return np.array([lam[0], lam[1]])

    @staticmethod
    def residual_values(t, q, v, p):
        return Vehicle.constraint_matrix(t, q, p) @ np.asarray(v)

    @staticmethod
    def residual_scales(q, v, p):
        size = math.hypot(v[0], v[1]) + p[WHEELBASE] * abs(v[2])
        return np.array([size, size])

    @staticmethod
    def extra_values(t, q, v, p):
        alpha, alpha_rate, drive = Vehicle.driver(t, p)
        return np.array([math.sqrt(v[0] * v[0] + v[1] * v[1]), alpha, alpha_rate, drive])


VEHICLE_DESCRIPTION = {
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
}
