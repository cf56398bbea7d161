"""Minimal-coordinate reference model of the non-holonomic vehicle (models.md section 2).

Independent of the project's simulator: no Lagrange multipliers, no augmented system.
One independent speed ``u``; both wheel constraints hold by construction; the lateral
reactions are recovered afterwards from Newton's equations.

Conventions (models.md): chassis direction ``e = (cos th, -sin th)``, rear axle
``n = (sin th, cos th)``, front axle ``n_F = (sin(th+a), cos(th+a)) = cos(a) n + sin(a) e``,
rear wheel at ``r - (L/2) e``, front wheel at ``r + (L/2) e``, ``omega = dth/dt``.
Kinematics of the frame: ``de/dt = -omega n``, ``dn/dt = omega e``.

Derivation
----------
Wheel velocities: ``v_R = v + (L/2) omega n``, ``v_F = v - (L/2) omega n``.

* Rear constraint ``v_R . n = 0`` (= ``sin th vx + cos th vy + (L/2) omega``), so
  ``v_R = u e`` with ``u = v . e`` the rear wheel's speed along the chassis.
* Then ``v_F = u e - L omega n``, and the front constraint ``v_F . n_F = 0``
  (= ``sin(th+a) vx + cos(th+a) vy - (L/2) cos(a) omega``) gives
  ``u sin a - L omega cos a = 0``, i.e.  **omega = u tan(a) / L**  (plus sign: with these
  conventions th and a turn in the same sense, so the car turns towards the wheel).
* Particle velocity: ``v = v_R - (L/2) omega n = u w``, ``w = e - (tan(a)/2) n``,
  ``|w|^2 = 1 + tan(a)^2/4 =: k``.

Equation for u (Kane / virtual power, generalized speed u). Partial velocities:
particle ``w``, rear wheel ``e``, front wheel ``e - tan(a) n``. Reaction powers vanish:
``R_R n . e = 0`` and ``R_F n_F . (e - tan a n) = R_F (sin a - tan a cos a) = 0``.
The massless chassis contributes no inertia, so ``m a . w = P (e . e) - c |v| v . w``.
Differentiating ``v = u w`` with ``da/dt = a'``:

    a_e := a . e = u' - u^2 tan(a)^2 / (2L)
    a_n := a . n = -u^2 tan(a)/L - u' tan(a)/2 - u sec(a)^2 a'/2
    a . w = a_e - (tan a / 2) a_n = k u' + u tan(a) sec(a)^2 a' / 4

hence

    m (k u' + u tan(a) sec(a)^2 a'/4) = P - c |u| u k^(3/2)           (|v| = |u| sqrt(k))

(equivalently d/dt(m k u^2/2) = P u - c |v|^3: the reactions do no work).
Minimal ODE for (x, y, th, u): x' = u w_x, y' = u w_y, th' = u tan(a)/L, u' as above.

Reactions. With the moment balance R_R = R_F cos a, the reaction resultant is
``R_R n + R_F n_F = R_F (2 cos(a) n + sin(a) e)``. Projecting Newton
``m a = P e - c|v| v + R_R n + R_F n_F`` onto n (the e projection is the u equation
once the reactions are known, and is checked in the tests):

    R_F = (m a_n + c |v| v_n) / (2 cos a),   v_n = v . n = -u tan(a)/2,   R_R = R_F cos a.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["vehicle_reference"]


def vehicle_reference(
    t_eval,
    wheelbase=1.0,
    mass=1.0,
    drag=0.1,
    steer_mean=0.1,
    steer_amplitude=0.2,
    steer_frequency=1.0,
    drive_force=0.2,
    rtol=1e-12,
    atol=1e-12,
) -> dict[str, np.ndarray]:
    """Reference solution at times ``t_eval`` (>= 0), from rest at the origin, theta = 0.

    Returns a dict with 'x', 'y', 'theta', 'vx', 'vy', 'omega', 'R_R', 'R_F', 'u'.
    """
    L, m, c, P = float(wheelbase), float(mass), float(drag), float(drive_force)
    a0, a1, wf = float(steer_mean), float(steer_amplitude), float(steer_frequency)

    t_eval = np.asarray(t_eval, dtype=float)
    shape = t_eval.shape
    t_flat = t_eval.ravel()
    if t_flat.size and t_flat.min() < 0:
        raise ValueError("t_eval must be >= 0 (the motion starts at t = 0)")

    def driver(t):
        alpha = a0 + a1 * np.sin(wf * t)
        dalpha = a1 * wf * np.cos(wf * t)
        return alpha, dalpha

    def du_dt(t, u):
        alpha, dalpha = driver(t)
        ta = np.tan(alpha)
        k = 1.0 + 0.25 * ta * ta
        sec2 = 1.0 + ta * ta
        return (P - c * np.abs(u) * u * k**1.5) / (m * k) - u * ta * sec2 * dalpha / (4.0 * k)

    def rhs(t, s):
        _, _, th, u = s
        alpha, _ = driver(t)
        ta = np.tan(alpha)
        ex, ey = np.cos(th), -np.sin(th)
        nx, ny = np.sin(th), np.cos(th)
        return [
            u * (ex - 0.5 * ta * nx),
            u * (ey - 0.5 * ta * ny),
            u * ta / L,
            du_dt(t, u),
        ]

    tu, inv = np.unique(t_flat, return_inverse=True)
    s0 = np.zeros(4)
    if tu.size == 0:
        states = np.zeros((4, 0))
    elif tu[-1] == 0.0:
        states = np.repeat(s0[:, None], tu.size, axis=1)
    else:
        sol = solve_ivp(rhs, (0.0, tu[-1]), s0, method="DOP853", t_eval=tu,
                        rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        states = sol.y
    x, y, th, u = states

    alpha, dalpha = driver(tu)
    ta = np.tan(alpha)
    ex, ey = np.cos(th), -np.sin(th)
    nx, ny = np.sin(th), np.cos(th)
    vx = u * (ex - 0.5 * ta * nx)
    vy = u * (ey - 0.5 * ta * ny)
    omega = u * ta / L

    up = du_dt(tu, u)
    a_n = -u * u * ta / L - 0.5 * up * ta - 0.5 * u * (1.0 + ta * ta) * dalpha
    speed = np.hypot(vx, vy)
    v_n = -0.5 * u * ta
    R_F = (m * a_n + c * speed * v_n) / (2.0 * np.cos(alpha))
    R_R = R_F * np.cos(alpha)

    out = dict(x=x, y=y, theta=th, vx=vx, vy=vy, omega=omega, R_R=R_R, R_F=R_F, u=u)
    return {k: np.asarray(v)[inv].reshape(shape) for k, v in out.items()}
