"""The source's vehicle: a particle on a massless two-wheeled chassis that may not skid.

State ``q = (x, y, theta)``, ``v = (vx, vy, omega)``; chassis direction
``(cos theta, -sin theta)`` (the source's sign convention), wheelbase ``L``. The two
velocity constraints (each wheel moves perpendicular to its axle) are not integrable:
there is no ``phi``. The multipliers are the lateral wheel reactions themselves,
``lam = (R_R, R_F)``, and the third Newton row, with no inertia, is the chassis' moment
balance ``(L/2)(R_F cos(alpha) - R_R) = 0``.

The driver is part of the parameters: steering ``alpha(t) = a0 + a1 sin(w t)`` and a
constant drive force ``P``; the defaults are the source's "drunk driver". The builder
derives gamma from the constraint rows, the steering's explicit time dependence included:
the source's printed text lost the minus before the last term of the front wheel's.
"""

import sympy as sp

from simulate.models.builder import Mechanism

m = Mechanism("vehicle", "particle on a massless chassis with two wheels that may not slip sideways (non-holonomic)")
wheelbase = m.parameter("wheelbase", 1.0, "wheelbase L", unit="m", positive=True)
mass = m.parameter("mass", 1.0, "mass m", unit="kg", positive=True)
drag = m.parameter("drag", 0.1, "drag coefficient c: drag force -c |v| v", unit="kg/m")
steer_mean = m.parameter("steer_mean", 0.1, "steering alpha(t) = steer_mean + steer_amplitude sin(steer_frequency t)",
                         unit="rad")
steer_amplitude = m.parameter("steer_amplitude", 0.2, "amplitude of the steering oscillation", unit="rad")
steer_frequency = m.parameter("steer_frequency", 1.0, "angular frequency of the steering oscillation", unit="rad/s")
drive_force = m.parameter("drive_force", 0.2, "constant drive force P on the rear wheel", unit="N")
(x, vx), (y, vy) = m.coordinates_in("m", ("x", "vx"), ("y", "vy"))
theta, omega = m.coordinate("theta", "omega", unit="rad")

speed = m.extra("speed", sp.sqrt(vx**2 + vy**2), unit="m/s")
alpha = m.extra("alpha", steer_mean + steer_amplitude * sp.sin(steer_frequency * m.t), unit="rad")
m.extra("alpha_rate", steer_amplitude * steer_frequency * sp.cos(steer_frequency * m.t), unit="rad/s")
P = m.extra("P", drive_force, unit="N")

m.mass_matrix(sp.diag(mass, mass, 0))  # massless chassis
m.forces([P * sp.cos(theta) - drag * speed * vx, -P * sp.sin(theta) - drag * speed * vy, 0])
half, size = wheelbase / 2, speed + wheelbase * sp.Abs(omega)
m.nonholonomic("rear_axle", [sp.sin(theta), sp.cos(theta), half], reaction="R_R", scale=size, unit="m/s")
m.nonholonomic("front_axle", [sp.sin(theta + alpha), sp.cos(theta + alpha), -half * sp.cos(alpha)],
               reaction="R_F", scale=size, unit="m/s")
R_R = m.reaction("R_R", help="lateral reaction of the rear wheel", unit="N")
R_F = m.reaction("R_F", help="lateral reaction of the front wheel", unit="N")

m.initial_state()  # at rest at the origin, as the source starts
m.run_defaults(duration=120.0, rtol=1e-5, atol=1e-8)  # the source's; the heading's AbsTol corrected from 10^(8)


def along_chassis(distance):  # the point at ``distance`` ahead of the centre; the chassis points along theta
    return (x + distance * wheelbase * sp.cos(theta), y - distance * wheelbase * sp.sin(theta))


def along_front_wheel(distance):  # the front wheel is turned by alpha
    front_x, front_y = along_chassis(sp.Rational(1, 2))
    return (front_x + distance * wheelbase * sp.cos(theta + alpha), front_y - distance * wheelbase * sp.sin(theta + alpha))


m.draw(points={"rear": along_chassis(-sp.Rational(1, 2)), "front": along_chassis(sp.Rational(1, 2)),
               "rear_wheel_back": along_chassis(-0.675), "rear_wheel_front": along_chassis(-0.325),
               "front_wheel_back": along_front_wheel(-0.175), "front_wheel_front": along_front_wheel(0.175),
               "centre": (x, y)},
       links=[("chassis", "rear", "front"), ("rear_wheel", "rear_wheel_back", "rear_wheel_front"),
              ("front_wheel", "front_wheel_back", "front_wheel_front")],
       bodies=["centre"],
       arrows={"rear_reaction": ("rear", (R_R * sp.sin(theta), R_R * sp.cos(theta))),
               "front_reaction": ("front", (R_F * sp.sin(theta + alpha), R_F * sp.cos(theta + alpha))),
               "drive": ("rear", (P * sp.cos(theta), -P * sp.sin(theta)))},
       trails=["centre"], size=wheelbase, y_down=False)
MODEL = m
