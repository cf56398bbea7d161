"""KanesMethod reference of the rolling disc (the model ``rolling-disc``).

Independent of the project's builder: sympy.physics.mechanics' own rolling disc (its
documentation's example, in minimal coordinates), Kane's method with the three angles
``q1`` (yaw about N.z), ``q2`` (lean about the yawed x), ``q3`` (spin about the axle, the
leaned y) and the generalized speeds ``u`` = the disc's angular velocity in the leaned
frame L. The contact point C is at rest in the disc (``Dmc.v2pt_theory(C, N, R)``): rolling
is built into the velocities, no multiplier appears. The path ``(x, y)`` of the contact
point is the ignorable part: its rate is the centre's velocity less that of ``r L.z``.
Integrated by DOP853 at rtol 1e-12 and mapped to the model's fields (angle rates from the
kinematic differential equations).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import sympy as sp
from reference import tight_solution
from sympy.physics import mechanics as me

__all__ = ["rolling_disc_reference"]


@cache
def _equations():
    """Numeric functions: (state, params) -> d(state)/dt with state (q1, q2, q3, u1, u2, u3, x, y),
    and the angle rates and the energy from the state."""
    q1, q2, q3, u1, u2, u3 = me.dynamicsymbols("q1 q2 q3 u1 u2 u3")
    q1d, q2d, q3d = me.dynamicsymbols("q1 q2 q3", 1)
    r, m, g = sp.symbols("r m g", positive=True)
    N = me.ReferenceFrame("N")
    Y = N.orientnew("Y", "Axis", [q1, N.z])
    L = Y.orientnew("L", "Axis", [q2, Y.x])
    R = L.orientnew("R", "Axis", [q3, L.y])
    w_R_N_qd = R.ang_vel_in(N)
    R.set_ang_vel(N, u1 * L.x + u2 * L.y + u3 * L.z)
    C = me.Point("C")
    C.set_vel(N, 0)
    Dmc = C.locatenew("Dmc", r * L.z)
    Dmc.v2pt_theory(C, N, R)
    inertia = me.inertia(L, m / 4 * r**2, m / 2 * r**2, m / 4 * r**2)
    kd = [me.dot(R.ang_vel_in(N) - w_R_N_qd, uv) for uv in L]
    body = me.RigidBody("disc", Dmc, R, m, (inertia, Dmc))
    kane = me.KanesMethod(N, q_ind=[q1, q2, q3], u_ind=[u1, u2, u3], kd_eqs=kd)
    kane.kanes_equations([body], [(Dmc, -m * g * Y.z)])
    rhs = kane.rhs()  # (q', u') in terms of q, u
    qd_of_u = sp.solve(kd, [q1d, q2d, q3d], dict=True)[0]
    # the contact point's path: the centre's velocity less the rate of r L.z in N
    contact_rate = (Dmc.vel(N) - (r * L.z).dt(N)).subs(qd_of_u)
    path = [contact_rate.dot(N.x), contact_rate.dot(N.y)]
    energy = (body.kinetic_energy(N) + m * g * Dmc.pos_from(C).dot(N.z)).subs(qd_of_u)
    state, params = [q1, q2, q3, u1, u2, u3], [r, m, g]
    return (sp.lambdify([state, params], [*rhs, *path], "numpy"),
            sp.lambdify([state, params], [qd_of_u[q1d], qd_of_u[q2d], qd_of_u[q3d]], "numpy"),
            sp.lambdify([state, params], energy, "numpy"),
            sp.lambdify([[q1, q2, q3], [q1d, q2d, q3d]], [w_R_N_qd.dot(axis) for axis in (L.x, L.y, L.z)], "numpy"))


def rolling_disc_reference(t_eval, mass=1.0, radius=0.5, g=9.81, yaw0=0.0, lean0=0.1, spin0=0.0,
                           yaw_rate0=0.0, lean_rate0=0.0, spin_rate0=8.0, x0=0.0, y0=0.0,
                           rtol=1e-12, atol=1e-12) -> dict[str, np.ndarray]:
    """The disc at ``t_eval`` from the angles and angle rates given. Returns the model's
    fields 'x', 'y', 'yaw', 'lean', 'spin', 'vx', 'vy', 'yaw_rate', 'lean_rate', 'spin_rate' and
    'energy'."""
    rhs, rates, energy, speeds = _equations()
    params = [radius, mass, g]
    u0 = [float(w) for w in speeds([yaw0, lean0, spin0], [yaw_rate0, lean_rate0, spin_rate0])]
    start = [yaw0, lean0, spin0, *u0, x0, y0]
    q1, q2, q3, u1, u2, u3, x, y = tight_solution(lambda _, s: rhs(s[:6], params), start, t_eval, rtol, atol)
    state = [q1, q2, q3, u1, u2, u3]
    derivative = rhs(state, params)
    angle_rates = rates(state, params)
    def full(values):  # lambdify returns a scalar for a constant entry
        return np.broadcast_to(values, q1.shape).astype(float)

    return dict(x=x, y=y, yaw=q1, lean=q2, spin=q3, vx=full(derivative[6]), vy=full(derivative[7]),
                yaw_rate=full(angle_rates[0]), lean_rate=full(angle_rates[1]), spin_rate=full(angle_rates[2]),
                energy=full(energy(state, params)))
