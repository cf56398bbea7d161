"""The planar four-bar of examples/four-bar.xml, declared for driftlab (docs/mujoco.md, "Side by side
with driftlab").

The same mechanism as the MJCF file, number for number: a crank O-A (1 m), a coupler A-B (3 m)
and a rocker C-B (2.5 m) on a ground O-C (2 m), uniform thin rods of 1 kg per metre (centre of
mass at the middle, moment of inertia m L^2 / 12 about it), gravity 9.81 m/s^2 along -y,
released at rest with the crank vertical. The coordinates are MuJoCo's joint angles: the
crank's and the rocker's world angles from +x and the coupler's angle relative to the crank
(the coupler hinge's qpos), named as the joints (``crank``, ``coupler``, ``rocker``), so a MuJoCo
run and a driftlab run of it compare coordinate for coordinate. The loop is closed at B as
MuJoCo's ``<connect>`` closes it: the coupler's tip minus the rocker's tip, ``loop_x_residual``
and ``loop_y_residual`` in metres, the same quantity as MuJoCo's connect residual (whose z
component is 0 in this plane); the reactions ``loop_fx``, ``loop_fy`` are its ``efc_force``.

    simulate model examples/four_bar.py --formulation projection --rtol 1e-8
    simulate study --side-by-side examples/four-bar.xml --models examples/four_bar.py
"""

import sympy as sp

from simulate.models.builder import Mechanism

m = Mechanism("four-bar-driftlab", "planar four-bar crank-rocker (crank 1 m, coupler 3 m, rocker 2.5 m, "
              "ground 2 m) in MuJoCo's joint angles, closed at B", mechanism="four-bar")
L1 = m.parameter("crank_length", 1.0, "crank O-A", unit="m", positive=True)
L2 = m.parameter("coupler_length", 3.0, "coupler A-B", unit="m", positive=True)
L3 = m.parameter("rocker_length", 2.5, "rocker C-B", unit="m", positive=True)
L0 = m.parameter("ground_length", 2.0, "ground O-C, along +x", unit="m", positive=True)
rho = m.parameter("density", 1.0, "mass per length of every link (uniform thin rods)", unit="kg/m", positive=True)
g = m.parameter("g", 9.81, "gravitational acceleration, along -y", unit="m/s^2")
# named as the MJCF file's joints and as the MuJoCo recording names their qpos and qvel
theta, w_theta = m.coordinate("crank", "crank_dot", unit="rad")  # world angle of O-A
alpha, w_alpha = m.coordinate("coupler", "coupler_dot", unit="rad")  # A-B relative to the crank
psi, w_psi = m.coordinate("rocker", "rocker_dot", unit="rad")  # world angle of C-B
q, v = sp.Matrix([theta, alpha, psi]), sp.Matrix([w_theta, w_alpha, w_psi])
phi = theta + alpha  # the coupler's world angle

m1, m2, m3 = rho * L1, rho * L2, rho * L3
A = sp.Matrix([L1 * sp.cos(theta), L1 * sp.sin(theta)])
coupler_tip = A + L2 * sp.Matrix([sp.cos(phi), sp.sin(phi)])
rocker_tip = sp.Matrix([L0 + L3 * sp.cos(psi), L3 * sp.sin(psi)])
centres = [A / 2, A + L2 / 2 * sp.Matrix([sp.cos(phi), sp.sin(phi)]), (sp.Matrix([L0, 0]) + rocker_tip) / 2]
masses, inertias = (m1, m2, m3), (m1 * L1**2 / 12, m2 * L2**2 / 12, m3 * L3**2 / 12)  # thin rods, about the centre
rates = (w_theta, w_theta + w_alpha, w_psi)  # the links' angular velocities

# Lagrange in the joint angles: T = sum of m |v_G|^2 / 2 + I w^2 / 2, V = sum of m g y_G; then
# M = d2T/dv2 and f = d(T - V)/dq - (d(M v)/dq) v (the Coriolis and centrifugal terms)
velocities = [c.jacobian(q) * v for c in centres]
T = sum((mass * vel.dot(vel) + inertia * rate**2) / 2 for mass, vel, inertia, rate in
        zip(masses, velocities, inertias, rates))
V = g * sum(mass * c[1] for mass, c in zip(masses, centres))
M = sp.hessian(T, v).applyfunc(sp.simplify)
f = (sp.Matrix([T - V]).jacobian(q).T - (M * v).jacobian(q) * v).applyfunc(sp.simplify)
m.mass_matrix(M)
m.forces(list(f))

# the loop closure at B, coupler tip minus rocker tip (MuJoCo's connect residual: site1 - site2);
# its multiplier is the force on the coupler at B (G^T lam is that force's generalized force)
gap = coupler_tip - rocker_tip
for axis, component in zip("xy", gap):
    m.holonomic(f"loop_{axis}", component, reaction=f"loop_f{axis}", residuals=False)
    m.residual(f"loop_{axis}_residual", component, scale=L1 + L2, level="position", unit="m")
velocity_scale = L1 * sp.Abs(w_theta) + L2 * sp.Abs(w_theta + w_alpha) + L3 * sp.Abs(w_psi)
for axis, component in zip("xy", gap):
    m.residual(f"loop_v{axis}_residual", (sp.Matrix([component]).jacobian(q) * v)[0], scale=velocity_scale,
               level="velocity", unit="m/s")
fx = m.reaction("loop_fx", help="force of the rocker on the coupler at B, x", unit="N")
fy = m.reaction("loop_fy", help="force of the rocker on the coupler at B, y", unit="N")
m.extra("energy", T + V, unit="J", conserved=True)  # MuJoCo's energy: the same zero of potential (y = 0)

# released at rest, crank vertical, B the upper intersection of |B - A| = L2 and |B - C| = L3
A0, C = sp.Matrix([0, L1]), sp.Matrix([L0, 0])
d = sp.sqrt((C - A0).dot(C - A0))
along = (L2**2 - L3**2 + d**2) / (2 * d)
B0 = A0 + along * (C - A0) / d + sp.sqrt(L2**2 - along**2) * sp.Matrix([A0[1] - C[1], C[0] - A0[0]]) / d
m.initial_state(crank=sp.pi / 2, coupler=sp.atan2(B0[1] - A0[1], B0[0] - A0[0]) - sp.pi / 2,
                rocker=sp.atan2(B0[1], B0[0] - L0))
m.run_defaults(duration=10.0, rtol=1e-6, atol=1e-9)
m.draw(points={"O": (0, 0), "A": tuple(A), "B": tuple(coupler_tip), "B_rocker": tuple(rocker_tip), "C": (L0, 0)},
       links=[("ground", "O", "C"), ("crank_link", "O", "A"), ("coupler_link", "A", "B"),
              ("rocker_link", "C", "B_rocker")],
       bodies=["A", "B"], arrows={"loop_force": ("B", (fx, fy))}, trails=["B"], size=L0 + L3, y_down=False)
MODEL = m
