"""The heavy symmetric top (Lagrange's top) on a fixed point, oriented by Euler parameters.

A body of mass ``m`` turns about its vertex, fixed at the origin, z up; its centre of mass
is on its symmetry axis (the body's z) at ``length`` from the vertex. It is declared by its
energies (``rigid_body``): the coordinates are the four Euler parameters ``top_e0..e3`` of
its orientation, held to the unit sphere by the holonomic constraint ``|e|^2 - 1 = 0``,
whose residual ``top_quaternion_norm_residual`` is the drift the model is here to show.
Energy and the angular momenta about the vertical and about the symmetry axis are exact
invariants.

The default start: the axis tilted by ``tilt`` from the vertical (a turn about the world's
x), spinning at ``spin`` about its axis, without precession or nutation rate: the axis
nods between ``tilt`` and a lower point while it precesses (cusps of the apex's path).
"""

import sympy as sp

from simulate.models.builder import Mechanism

m = Mechanism("heavy-top", "a heavy symmetric top on a fixed point, oriented by Euler parameters (a unit "
                           "quaternion held by |e|^2 - 1 = 0), z up")
mass = m.parameter("mass", 1.0, "mass m", unit="kg", positive=True)
length = m.parameter("length", 0.1, "distance from the vertex to the centre of mass, along the axis", unit="m",
                     positive=True)
A = m.parameter("transverse_inertia", 0.04, "moment of inertia about a transverse axis through the centre of "
                "mass", unit="kg m^2", positive=True)
C = m.parameter("axial_inertia", 0.05, "moment of inertia about the symmetry axis", unit="kg m^2", positive=True)
g = m.parameter("g", 9.81, "gravitational acceleration, along -z", unit="m/s^2")
tilt = m.parameter("tilt", 0.5, "initial angle of the axis from the vertical", unit="rad")
spin = m.parameter("spin", 10.0, "initial spin about the axis", unit="rad/s")

top = m.rigid_body("top", mass, (A, A, C), centre=(0, 0, length), orientation="euler-parameters",
                   gravity=(0, 0, -g))
e0, e1, e2, e3 = m.coordinates
m.extra("energy", top.kinetic_energy + top.potential_energy, unit="J", conserved=True)
momentum = top.angular_momentum()  # about the vertex
m.extra("momentum_vertical", momentum[2], unit="kg m^2/s", conserved=True)
m.extra("momentum_axial", momentum.dot(sp.Matrix(top.axis(2))), unit="kg m^2/s", conserved=True)

# e = a turn by tilt about x; e' = L(e)^T w / 2 with the body's w = (0, 0, spin)
half = tilt / 2
m.initial_state(top_e0=sp.cos(half), top_e1=sp.sin(half), top_e2=0, top_e3=0,
                top_e0_rate=0, top_e1_rate=0, top_e2_rate=-spin * sp.sin(half) / 2, top_e3_rate=spin * sp.cos(half) / 2)
m.run_defaults(duration=10.0, rtol=1e-6, atol=1e-9)

radius = sp.sqrt(2 * C / mass)  # the drawn disc's: a thin disc's C = m r^2 / 2
apex, centre = top.point((0, 0, 2 * length)), top.point((0, 0, length))
rim = {f"rim{i}": top.point((radius * sp.cos(i * sp.pi / 2), radius * sp.sin(i * sp.pi / 2), length)) for i in range(4)}
m.draw(points={"vertex": (0, 0, 0), "centre": centre, "apex": apex, **rim},
       links=[("axis", "vertex", "apex"), ("rim_a", "rim0", "rim2"), ("rim_b", "rim1", "rim3")]
       + [(f"rim_{i}", f"rim{i}", f"rim{(i + 1) % 4}") for i in range(4)],
       bodies=["centre"], trails=["apex"], size=2 * length + radius)  # in 3D, z up
MODEL = m
