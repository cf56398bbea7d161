"""The slider-crank of the SUNDIALS example idasSlCrank_dns (models-more.md section 1).

A crank of length ``a`` turns about the origin O; a rod of length 1 joins its pin
``A = a (cos qc, sin qc)`` to the slider pin ``B = (x, 0)`` on the x axis, at the angle ``qr``
(``B - A = (cos qr, sin qr)``). A spring-damper joins the crank's midpoint to the rod's, and
a constant horizontal force drives it. This is the example's own simplified model (its mass
matrix, forces and parameters), kept as it is: not a textbook slider-crank.
"""

import sympy as sp

from simulate.models.builder import Mechanism

m = Mechanism("slider-crank", "the slider-crank of SUNDIALS idasSlCrank_dns: crank, rod of length 1, slider "
                              "on the x axis, a spring-damper and a constant force")
a = m.parameter("crank_length", 0.5, "distance from O to the crank pin A, in (0, 1) so that the crank turns "
                "fully", unit="m", positive=True, below=1)  # 1: the rod's length
J1 = m.parameter("crank_inertia", 1.0, "crank moment of inertia", unit="kg m^2", positive=True)
m2 = m.parameter("rod_mass", 1.0, "the mass the example attaches to the slider coordinate", unit="kg",
                 positive=True)
J2 = m.parameter("rod_inertia", 2.0, "rod moment of inertia", unit="kg m^2", positive=True)
k = m.parameter("stiffness", 1.0, "spring constant", unit="N/m")
c = m.parameter("damping", 1.0, "damper constant", unit="N s/m")
l0 = m.parameter("free_length", 1.0, "spring free length", unit="m")
F = m.parameter("force", 1.0, "the constant horizontal force", unit="N")
qc, wc = m.coordinate("crank_angle", "crank_rate", unit="rad")
x, vx = m.coordinate("slider_x", "slider_vx", unit="m")
qr, wr = m.coordinate("rod_angle", "rod_rate", unit="rad")
q, v = (qc, x, qr), (wc, vx, wr)

m.mass_matrix(sp.diag(J1, m2, J2))

# The spring-damper from the crank's midpoint C = A/2 to the rod's midpoint D = B - (cos qr,
# sin qr)/2, its length and gradient as the example writes them: off the constraint manifold,
# not simplified with the constraints (on the manifold the spring is horizontal, l = x/2).
spring = sp.Matrix([x - sp.cos(qr) / 2 - a / 2 * sp.cos(qc), -sp.sin(qr) / 2 - a / 2 * sp.sin(qc)])
length = sp.sqrt(spring.dot(spring))
gradient = sp.Matrix([a / 2 * (x * sp.sin(qc) + sp.sin(qr - qc) / 2) / length,
                      (x - sp.cos(qr) / 2 - a / 2 * sp.cos(qc)) / length,
                      (x * sp.sin(qr) - a / 2 * sp.sin(qr - qc)) / 2 / length])
tension = k * (length - l0) + c * gradient.dot(sp.Matrix(v))  # positive when stretched
m.forces(-tension * gradient + sp.Matrix([0, F, -F * sp.sin(qr)]))  # the last: the example's force term

# loop closure: B is the end of the chain O -> A -> A + (cos qr, sin qr); each closure is
# recorded as its residual phi and its rate G v, against the sizes they can have
loop = {"x": x - sp.cos(qr) - a * sp.cos(qc), "y": -sp.sin(qr) - a * sp.sin(qc)}
velocity_scale = a * sp.Abs(wc) + sp.Abs(vx) + sp.Abs(wr)
for axis, phi in loop.items():
    m.holonomic(f"loop_{axis}", phi, reaction=f"R_{axis}", residuals=False)
    m.residual(f"loop_{axis}_residual", phi, scale=1 + a, level="position", unit="m")
for axis, phi in loop.items():
    m.residual(f"loop_v{axis}_residual", sum(sp.diff(phi, qj) * vj for qj, vj in zip(q, v)), scale=velocity_scale,
               level="velocity", unit="m/s")
R_x = m.reaction("R_x", help="horizontal force of the rod end on the slider through the pin B", unit="N")
R_y = m.reaction("R_y", help="vertical force of the rod end on the slider (carried by the rail)", unit="N")

m.extra("kinetic_energy", (J1 * wc**2 + m2 * vx**2 + J2 * wr**2) / 2, unit="J")
m.extra("spring_length", length, unit="m")

# the example's start: crank vertical, at rest (it sets x = cos qr, the same to round-off)
rod_angle0 = sp.asin(-a)
m.initial_state(crank_angle=sp.pi / 2, slider_x=sp.cos(rod_angle0) + a * sp.cos(sp.pi / 2), rod_angle=rod_angle0,
                crank_rate=0, slider_vx=0, rod_rate=0)
m.run_defaults(duration=10.0, rtol=1e-6, atol=1e-7)  # the example's

crank_pin = (a * sp.cos(qc), a * sp.sin(qc))
m.draw(points={"O": (0, 0), "A": crank_pin, "B": (x, 0), "C": (crank_pin[0] / 2, crank_pin[1] / 2),
               "D": (x - sp.cos(qr) / 2, -sp.sin(qr) / 2)},
       links=[("crank", "O", "A"), ("rod", "A", "B"), ("spring", "C", "D")], bodies=["B"],
       arrows={"reaction": ("B", (R_x, R_y))}, trails=["A"], size=1 + a, y_down=False)
MODEL = m
