"""The knife edge on an inclined plane (models-more.md section 3): the classic non-holonomic
example.

A skate slides on a plane inclined at ``incline``; ``(x, y)`` is its contact point (where the
mass is taken to be), x along the line of steepest descent pointing downhill, y horizontal;
``theta`` is the blade's heading from +x towards +y. It may move along its blade
``e = (cos theta, sin theta)`` and turn, but not move along the normal
``n = (-sin theta, cos theta)``: a velocity constraint that no ``phi(q) = 0`` integrates.
"""

import sympy as sp

from simulate.models.builder import Mechanism

BLADE = sp.Rational(1, 2)  # m: the drawn blade's length (a drawing only, not a parameter of the motion)

m = Mechanism("knife-edge", "a skate (knife edge) on an inclined plane: it cannot move across its blade "
                            "(non-holonomic); the lateral reaction R is an unknown")
mass = m.parameter("mass", 1.0, "mass m", unit="kg", positive=True)
J = m.parameter("inertia", 1.0, "moment of inertia about the plane's normal through the contact point",
                unit="kg m^2", positive=True)
g = m.parameter("g", 9.81, "gravitational acceleration", unit="m/s^2")
incline = m.parameter("incline", 0.5, "the plane's angle to the horizontal; gravity's component in the plane "
                      "is g sin(incline) along +x", unit="rad")
x, vx = m.coordinate("x", "vx", unit="m")
y, vy = m.coordinate("y", "vy", unit="m")
theta, omega = m.coordinate("theta", "omega", unit="rad")

m.mass_matrix(sp.diag(mass, mass, J))
m.forces([mass * g * sp.sin(incline), 0, 0])

m.nonholonomic("blade", [-sp.sin(theta), sp.cos(theta), 0], reaction="R", residuals=False)
R = m.reaction("R", help="the plane's lateral force on the blade, along n = (-sin theta, cos theta)", unit="N")
m.residual("blade_residual", -sp.sin(theta) * vx + sp.cos(theta) * vy, scale=sp.sqrt(vx**2 + vy**2),
           level="velocity", unit="m/s")

m.extra("energy", mass * (vx**2 + vy**2) / 2 + J * omega**2 / 2 - mass * g * sp.sin(incline) * x, unit="J",
        conserved=True)
m.extra("speed", sp.sqrt(vx**2 + vy**2), unit="m/s")

# at rest at the origin, heading downhill, spinning: the initial spin is the state omega
# (--omega0), not a parameter, whose option would collide with the state's
m.initial_state(x=0, y=0, theta=0, vx=0, vy=0, omega=1)
m.run_defaults(duration=10.0, rtol=1e-6, atol=1e-9)

half_blade = (BLADE / 2 * sp.cos(theta), BLADE / 2 * sp.sin(theta))
m.draw(points={"contact": (x, y), "heel": (x - half_blade[0], y - half_blade[1]),
               "toe": (x + half_blade[0], y + half_blade[1])},
       links=[("blade", "heel", "toe")], bodies=["contact"],
       arrows={"reaction": ("contact", (-R * sp.sin(theta), R * sp.cos(theta)))}, trails=["contact"],
       size=BLADE, y_down=False)
MODEL = m
