"""The source's "hanging mouse": a pendulum in Cartesian coordinates.

Mass ``m`` at ``(x, y)`` relative to the pivot, the y axis pointing down (gravity ``+m g``
in y), cable length ``l``, the cable tension ``R`` an unknown. The position constraint is
written ``phi = (x^2 + y^2 - l^2) / 2`` so that its Jacobian is ``G = [x, y]``, the
source's last matrix row; then ``M dv/dt = f + G^T lam`` says ``lam = -R / r``.
"""

import sympy as sp

from simulate.models.builder import Mechanism

m = Mechanism("pendulum", "mass on a cable in Cartesian coordinates (x, y), y down; the tension R is an unknown")
length = m.parameter("length", 1.0, "cable length l", unit="m", positive=True)
mass = m.parameter("mass", 1.0, "mass m", unit="kg", positive=True)
g = m.parameter("g", 9.81, "gravitational acceleration (along +y, which points down)", unit="m/s^2")
v0 = m.parameter("v0", 1.0, "initial horizontal speed V0 at the bottom", unit="m/s")
x, vx = m.coordinate("x", "vx", unit="m")
y, vy = m.coordinate("y", "vy", unit="m")
m.mass_matrix(sp.diag(mass, mass))
m.forces([0, mass * g])
lam = m.holonomic("cable", (x**2 + y**2 - length**2) / 2, reaction="R", residuals=False)
# m a = f + G^T lam = f + lam (x, y), and the tension pulls along -(x, y)/r: R = -lam r
m.reaction("R", -lam * sp.sqrt(x**2 + y**2), help="cable tension", unit="N",
           one_sided="the cable would go slack; this model holds the mass like a rigid rod")
# the source's residuals: |r|^2 - l^2 rather than phi, and G v
m.residual("position_residual", x**2 + y**2 - length**2, scale=length**2, level="position", unit="m^2")
m.residual("velocity_residual", x * vx + y * vy, scale=length * sp.sqrt(vx**2 + vy**2), level="velocity",
           unit="m^2/s")
m.extra("energy", mass * (vx**2 + vy**2) / 2 - mass * g * y, unit="J", conserved=True)
# the tension against the closed form (analyze/exact.py), in every run started at the bottom
m.reference("tension_error", "R", "planar_pendulum")
m.initial_state(x=0, y=length, vx=v0, vy=0)  # at the bottom, moving sideways
m.run_defaults(duration=10.0, rtol=1e-3, atol=1e-6)  # MATLAB ode45's defaults, as the source runs it
m.draw(points={"pivot": (0, 0), "mass": (x, y)}, links=[("cable", "pivot", "mass")], bodies=["mass"],
       arrows={"tension": ("mass", (lam * x, lam * y))}, trails=["mass"], size=length, y_down=True)
MODEL = m
