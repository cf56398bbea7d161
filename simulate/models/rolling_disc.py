"""A thin disc rolling without slipping on a horizontal plane (non-holonomic), z up.

The classic example of sympy.physics.mechanics and PyDy, declared by its energies with
``rigid_body``: coordinates the contact point ``(x, y)`` on the plane and three angles,
``yaw`` about the vertical, ``lean`` about the new x (the disc's horizontal diameter) and
``spin`` about the axle (the body's y); the orientation ``Rz(yaw) Rx(lean) Ry(spin)``. The
centre is ``r`` above the contact point along the leaning disc's plane, so the contact stays
on the plane by construction; rolling is the material point at the contact having no
horizontal velocity: two velocity constraints that no ``phi(q) = 0`` integrates. The angles'
singularity is the disc lying flat (``lean = +-pi/2``).

The default start: leaning by 0.1 rad, rolling at 8 rad/s, not turning: the disc turns into
its lean and wobbles as it rolls on.
"""

import sympy as sp

from simulate.models.builder import Mechanism

m = Mechanism("rolling-disc", "a thin disc rolling without slipping on a horizontal plane (non-holonomic), "
                              "z up; the rolling reactions are unknowns")
mass = m.parameter("mass", 1.0, "mass m", unit="kg", positive=True)
r = m.parameter("radius", 0.5, "radius r", unit="m", positive=True)
g = m.parameter("g", 9.81, "gravitational acceleration, along -z", unit="m/s^2")
(x, vx), (y, vy) = m.coordinates_in("m", ("x", "vx"), ("y", "vy"))  # the contact point
(yaw, yaw_rate), (lean, lean_rate), (spin, spin_rate) = m.coordinates_in(
    "rad", ("yaw", "yaw_rate"), ("lean", "lean_rate"), ("spin", "spin_rate"))

# the centre: r along the leaning disc's plane, up from the contact
centre = (x + r * sp.sin(yaw) * sp.sin(lean), y - r * sp.cos(yaw) * sp.sin(lean), r * sp.cos(lean))
disc = m.rigid_body("disc", mass, (mass * r**2 / 4, mass * r**2 / 2, mass * r**2 / 4), position=centre,
                    orientation=(yaw, lean, spin), axes="zxy", gravity=(0, 0, -g))
slip = disc.velocity((x, y, 0))  # of the disc's material point at the contact
m.nonholonomic("roll_x", slip[0], reaction="R_x", unit="m/s")
m.nonholonomic("roll_y", slip[1], reaction="R_y", unit="m/s")
R_x = m.reaction("R_x", help="the plane's force on the disc along x (friction)", unit="N")
R_y = m.reaction("R_y", help="the plane's force on the disc along y (friction)", unit="N")
m.extra("energy", disc.kinetic_energy + disc.potential_energy, unit="J", conserved=True)

# leaning, rolling, not turning; the contact's velocity is what rolling makes of it
start = {lean: sp.Rational(1, 10), yaw_rate: 0, lean_rate: 0, spin_rate: 8, yaw: 0, spin: 0, x: 0, y: 0}
rolling = sp.solve([slip[0].subs(start), slip[1].subs(start)], [vx, vy], dict=True)[0]
m.initial_state(lean=start[lean], spin_rate=start[spin_rate], vx=rolling[vx], vy=rolling[vy])
m.run_defaults(duration=10.0, rtol=1e-6, atol=1e-9)

rim = {f"rim{i}": disc.point((r * sp.cos(i * sp.pi / 4), 0, r * sp.sin(i * sp.pi / 4))) for i in range(8)}
m.draw(points={"contact": (x, y, 0), "centre": centre, **rim},
       links=[(f"rim_{i}", f"rim{i}", f"rim{(i + 1) % 8}") for i in range(8)] + [("spoke", "centre", "rim0")],
       bodies=["centre"], arrows={"friction": ("contact", (R_x, R_y, 0))}, trails=["contact"],
       size=2 * r)  # in 3D, z up
MODEL = m
