"""Two-angle reference of the double pendulum (models-more.md section 2).

Independent of the project's simulator and of the model's declaration: the two angles
``th1, th2`` of the links from the downward vertical (y points down), Lagrange's equations,
integrated tightly and mapped to the Cartesian coordinates; the link tensions from Newton's
equations afterwards. The motion is chaotic: compare over the first few seconds only.

Derivation
----------
Positions ``p1 = l1 (sin th1, cos th1)``, ``p2 = p1 + l2 (sin th2, cos th2)``. With
``d = th1 - th2``,

    T = (m1 + m2) l1^2 th1'^2 / 2 + m2 l2^2 th2'^2 / 2 + m2 l1 l2 cos(d) th1' th2'
    V = -g ((m1 + m2) l1 cos th1 + m2 l2 cos th2)

and Lagrange's equations read, as a 2x2 linear system in the angular accelerations,

    (m1 + m2) l1 th1'' + m2 l2 cos(d) th2'' = -m2 l2 sin(d) th2'^2 - (m1 + m2) g sin th1
    l1 cos(d) th1''    + l2 th2''           =  l1 sin(d) th1'^2 - g sin th2

Tensions. With the unit vectors ``u1 = p1 / l1``, ``u2 = (p2 - p1) / l2`` along the links, and
the tension ``R`` of a link positive when it pulls its ends together (so the force on mass 2 is
``-R2 u2``, on mass 1 ``-R1 u1 + R2 u2``), Newton gives

    R2 = -m2 (a2 - g ey) . u2,    R1 = (R2 u2 - m1 (a1 - g ey)) . u1

with ``ey = (0, 1)`` and the accelerations ``a`` of the masses from the angles.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["double_pendulum_reference"]


def double_pendulum_reference(
    t_eval,
    length1=1.0,
    length2=1.0,
    mass1=1.0,
    mass2=1.0,
    g=9.81,
    th1_0=np.pi / 2,
    th2_0=0.0,
    rate1_0=0.0,
    rate2_0=0.0,
    rtol=1e-13,
    atol=1e-13,
) -> dict[str, np.ndarray]:
    """The double pendulum at times ``t_eval`` (>= 0) from the angles ``th1_0, th2_0`` (the
    defaults are the model's default state: link 1 horizontal, link 2 hanging down) and their
    rates. Returns the recorded fields 'x1', 'y1', 'x2', 'y2', 'vx1', 'vy1', 'vx2', 'vy2', the
    tensions 'R1', 'R2', the 'energy' and the angles 'th1', 'th2'."""
    l1, l2, m1, m2, g = (float(value) for value in (length1, length2, mass1, mass2, g))

    def angular_accelerations(th1, th2, w1, w2):
        d = th1 - th2
        a11, a12 = (m1 + m2) * l1, m2 * l2 * np.cos(d)
        a21, a22 = l1 * np.cos(d), l2
        b1 = -m2 * l2 * np.sin(d) * w2**2 - (m1 + m2) * g * np.sin(th1)
        b2 = l1 * np.sin(d) * w1**2 - g * np.sin(th2)
        det = a11 * a22 - a12 * a21
        return (b1 * a22 - a12 * b2) / det, (a11 * b2 - a21 * b1) / det

    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.size and t_eval.min() < 0:
        raise ValueError("t_eval must be >= 0 (the motion starts at t = 0)")
    times, order = np.unique(t_eval, return_inverse=True)
    start = [th1_0, th2_0, rate1_0, rate2_0]
    if times[-1] == 0.0:
        th1, th2, w1, w2 = (np.full(times.shape, float(value)) for value in start)
    else:
        solution = solve_ivp(lambda _, s: [s[2], s[3], *angular_accelerations(*s)], (0.0, times[-1]), start,
                             method="DOP853", t_eval=times, rtol=rtol, atol=atol)
        if not solution.success:
            raise RuntimeError(f"solve_ivp failed: {solution.message}")
        th1, th2, w1, w2 = solution.y
    e1, e2 = np.array([np.sin(th1), np.cos(th1)]), np.array([np.sin(th2), np.cos(th2)])  # = u1, u2
    n1, n2 = np.array([np.cos(th1), -np.sin(th1)]), np.array([np.cos(th2), -np.sin(th2)])  # d(u)/d(th)
    alpha1, alpha2 = angular_accelerations(th1, th2, w1, w2)
    p1, p2 = l1 * e1, l1 * e1 + l2 * e2
    v1, v2 = l1 * w1 * n1, l1 * w1 * n1 + l2 * w2 * n2
    acc1 = l1 * (alpha1 * n1 - w1**2 * e1)
    acc2 = acc1 + l2 * (alpha2 * n2 - w2**2 * e2)
    down = np.array([0.0, 1.0])[:, None]
    R2 = -m2 * np.sum((acc2 - g * down) * e2, axis=0)
    R1 = np.sum((R2 * e2 - m1 * (acc1 - g * down)) * e1, axis=0)
    energy = m1 * np.sum(v1**2, axis=0) / 2 + m2 * np.sum(v2**2, axis=0) / 2 - g * (m1 * p1[1] + m2 * p2[1])
    out = dict(x1=p1[0], y1=p1[1], x2=p2[0], y2=p2[1], vx1=v1[0], vy1=v1[1], vx2=v2[0], vy2=v2[1],
               R1=R1, R2=R2, energy=energy, th1=th1, th2=th2)
    return {name: np.asarray(values)[order].reshape(t_eval.shape) for name, values in out.items()}
