"""A spherical pendulum: a mass on a rod of length l, free to swing in 3D, z up."""
import sympy as sp

from simulate.models.builder import Mechanism

m = Mechanism("spherical-pendulum", "mass on a rigid rod, free to swing in 3D (z up)")
l = m.parameter("length", 1.0, "rod length", unit="m", positive=True)
mass = m.parameter("mass", 1.0, "mass", unit="kg", positive=True)
g = m.parameter("g", 9.81, "gravitational acceleration, along -z", unit="m/s^2")
x, vx = m.coordinate("x", "vx", unit="m")
y, vy = m.coordinate("y", "vy", unit="m")
z, vz = m.coordinate("z", "vz", unit="m")
m.kinetic_energy(mass * (vx**2 + vy**2 + vz**2) / 2)  # the builder derives M and f (Lagrange)
m.potential_energy(mass * g * z)
lam = m.holonomic("rod", (x**2 + y**2 + z**2 - l**2) / 2, reaction="tension", scale=l**2, unit="m^2")
m.reaction("tension", -lam * l, help="pull of the rod on the mass", unit="N")  # force on the mass: lam (x, y, z)
m.extra("energy", mass * (vx**2 + vy**2 + vz**2) / 2 + mass * g * z, unit="J", conserved=True)
m.initial_state(x=l, y=0, z=0, vx=0, vy=1, vz=0)  # numbers or formulas of the parameters
m.run_defaults(duration=10.0, rtol=1e-6, atol=1e-9)
m.draw(points={"pivot": (0, 0, 0), "bob": (x, y, z)}, links=[("rod", "pivot", "bob")], bodies=["bob"],
       arrows={"tension": ("bob", (lam * x, lam * y, lam * z))}, trails=["bob"], size=l)  # in 3D, z up
MODEL = m
