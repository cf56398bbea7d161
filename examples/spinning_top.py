"""A solid cone spinning on its tip (fixed at the origin, z up), oriented by Euler parameters."""
import sympy as sp

from simulate.models.builder import Mechanism

m = Mechanism("spinning-top", "a solid cone spinning on its fixed tip, z up")
mass = m.parameter("mass", 0.5, "mass", unit="kg", positive=True)
h = m.parameter("height", 0.08, "height of the cone", unit="m", positive=True)
a = m.parameter("radius", 0.04, "radius of its base", unit="m", positive=True)
g = m.parameter("g", 9.81, "gravitational acceleration, along -z", unit="m/s^2")
spin = m.parameter("spin", 60.0, "initial spin about its axis", unit="rad/s")
# a solid cone's inertia about its centre of mass, which is 3h/4 from the tip on its axis
transverse, axial = 3 * mass * (4 * a**2 + h**2) / 80, 3 * mass * a**2 / 10
top = m.rigid_body("cone", mass, (transverse, transverse, axial), centre=(0, 0, 3 * h / 4), gravity=(0, 0, -g))
m.extra("energy", top.kinetic_energy + top.potential_energy, unit="J", conserved=True)
m.extra("momentum_vertical", top.angular_momentum()[2], unit="kg m^2/s", conserved=True)
c, s = sp.cos(sp.Rational(1, 8)), sp.sin(sp.Rational(1, 8))  # tilted by 1/4 rad about x, spinning about its axis
m.initial_state(cone_e0=c, cone_e1=s, cone_e2_rate=-spin * s / 2, cone_e3_rate=spin * c / 2)
m.run_defaults(duration=2.0, rtol=1e-8, atol=1e-10)
tip, apex, base = (0, 0, 0), top.point((0, 0, h)), [top.point((a * sp.cos(k), a * sp.sin(k), h)) for k in (0, sp.pi)]
points = {"tip": tip, "centre": top.point((0, 0, 3 * h / 4)), "apex": apex, "rim0": base[0], "rim1": base[1]}
m.draw(points=points, links=[("side0", "tip", "rim0"), ("side1", "tip", "rim1"), ("base", "rim0", "rim1")],
       bodies=["centre"], trails=["apex"], size=h + a)  # in 3D, z up
MODEL = m
