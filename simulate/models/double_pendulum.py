"""The double pendulum in Cartesian coordinates (models-more.md section 2).

Two point masses hang from the origin on massless rigid links, O to mass 1 and mass 1 to
mass 2, in a vertical plane with y pointing down (gravity ``+g`` in y), as for the
``pendulum``. Each link's constraint is written ``phi = (|link|^2 - l^2)/2``, so that its row
of ``G`` is the link vector; a link's tension is then ``-lam |link|``, the pendulum's
convention (positive when the link pulls its ends together; rigid rods may push, too).
"""

import sympy as sp

from simulate.models.builder import Mechanism

m = Mechanism("double-pendulum", "two point masses on rigid massless links in Cartesian coordinates, y down; "
                                 "the link tensions R1, R2 are unknowns")
l1 = m.parameter("length1", 1.0, "link 1, from O to mass 1", unit="m", positive=True)
l2 = m.parameter("length2", 1.0, "link 2, from mass 1 to mass 2", unit="m", positive=True)
m1 = m.parameter("mass1", 1.0, "mass 1", unit="kg", positive=True)
m2 = m.parameter("mass2", 1.0, "mass 2", unit="kg", positive=True)
g = m.parameter("g", 9.81, "gravitational acceleration, along +y (down)", unit="m/s^2")
(x1, vx1), (y1, vy1), (x2, vx2), (y2, vy2) = m.coordinates_in("m", ("x1", "vx1"), ("y1", "vy1"), ("x2", "vx2"),
                                                              ("y2", "vy2"))
dx, dy, dvx, dvy = x2 - x1, y2 - y1, vx2 - vx1, vy2 - vy1

m.mass_matrix(sp.diag(m1, m1, m2, m2))
m.forces([0, m1 * g, 0, m2 * g])

lam1 = m.holonomic("link1", (x1**2 + y1**2 - l1**2) / 2, reaction="R1", residuals=False)
lam2 = m.holonomic("link2", (dx**2 + dy**2 - l2**2) / 2, reaction="R2", residuals=False)
m.reaction("R1", -lam1 * sp.sqrt(x1**2 + y1**2), help="tension of link 1", unit="N")
m.reaction("R2", -lam2 * sp.sqrt(dx**2 + dy**2), help="tension of link 2", unit="N")
m.residual("link1_residual", x1**2 + y1**2 - l1**2, scale=l1**2, level="position", unit="m^2")
m.residual("link2_residual", dx**2 + dy**2 - l2**2, scale=l2**2, level="position", unit="m^2")
m.residual("link1_velocity_residual", x1 * vx1 + y1 * vy1, scale=l1 * sp.sqrt(vx1**2 + vy1**2), level="velocity",
           unit="m^2/s")
m.residual("link2_velocity_residual", dx * dvx + dy * dvy, scale=l2 * sp.sqrt(dvx**2 + dvy**2), level="velocity",
           unit="m^2/s")

m.extra("energy", m1 * (vx1**2 + vy1**2) / 2 + m2 * (vx2**2 + vy2**2) / 2 - g * (m1 * y1 + m2 * y2), unit="J",
        conserved=True)

# link 1 horizontal, link 2 hanging straight down, at rest: the motion is chaotic
m.initial_state(x1=l1, y1=0, x2=l1, y2=l2, vx1=0, vy1=0, vx2=0, vy2=0)
m.run_defaults(duration=10.0, rtol=1e-6, atol=1e-9)

# each link's pull on the mass at its outer end, lam (link vector), the tension along the link
m.draw(points={"pivot": (0, 0), "mass1": (x1, y1), "mass2": (x2, y2)},
       links=[("link1", "pivot", "mass1"), ("link2", "mass1", "mass2")], bodies=["mass1", "mass2"],
       arrows={"tension1": ("mass1", (lam1 * x1, lam1 * y1)), "tension2": ("mass2", (lam2 * dx, lam2 * dy))},
       trails=["mass2"], size=l1 + l2, y_down=True)
MODEL = m
