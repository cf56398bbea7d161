"""Closed-form reference of the knife edge on an inclined plane (models-more.md section 3).

Independent of the project's simulator and of the model's declaration: no multipliers, no
augmented system, no integration at all.

Derivation
----------
Newton, with the lateral reaction ``lam`` along the blade's normal ``n = (-sin th, cos th)``
and gravity's in-plane component ``gs = g sin(incline)`` along +x:

    m v' = m gs ex + lam n,    J omega' = 0    (the reaction acts at the contact point)

so ``omega = omega0`` and ``th = th0 + omega0 t``. The constraint ``v . n = 0`` says
``v = u e`` with ``e = (cos th, sin th)`` and ``u`` the speed along the blade. Since
``e' = omega n`` is normal to ``e``, ``u' = v' . e = gs cos th``: the reaction drops out.
Then ``v' = u' e + u omega n``, and the ``n`` component of Newton gives the reaction

    lam = m (u omega + gs sin th).

For ``omega0 != 0``, with ``u0 = u(0)`` and ``c = u0 - (gs/omega0) sin th0``:

    u = c + (gs/omega0) sin th
    x = x0 + c (sin th - sin th0)/omega0 + gs (sin^2 th - sin^2 th0) / (2 omega0^2)
    y = y0 + c (cos th0 - cos th)/omega0 + gs (t/2 - (sin 2th - sin 2th0)/(4 omega0)) / omega0

(from ``x' = u cos th``, ``y' = u sin th``, ``int cos th dt = (sin th - sin th0)/omega0``,
``int sin th cos th dt = (sin^2 th - sin^2 th0)/(2 omega0)``, ``int sin^2 th dt = t/2 -
(sin 2th - sin 2th0)/(4 omega0)``). From rest at the origin, heading 0: ``x = gs sin^2(omega0
t)/(2 omega0^2)`` stays bounded, ``y = gs (t - sin(2 omega0 t)/(2 omega0))/(2 omega0)`` drifts:
the spinning skate does not slide down the plane but sideways across it.

For ``omega0 = 0`` the heading is fixed and the skate accelerates along its blade at
``gs cos th0``: ``u = u0 + gs cos(th0) t``, ``(x, y) = (x0, y0) + (u0 t + gs cos(th0) t^2/2) e``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["knife_edge_reference"]


def knife_edge_reference(t, mass=1.0, g=9.81, incline=0.5, x0=0.0, y0=0.0, theta0=0.0, u0=0.0,
                         omega0=1.0) -> dict[str, np.ndarray]:
    """The knife edge at times ``t``, from ``(x0, y0)`` with heading ``theta0``, speed ``u0``
    along the blade and spin ``omega0``. Returns the recorded fields 'x', 'y', 'theta', 'vx',
    'vy', 'omega', the reaction 'R', the speed along the blade 'u' and 'speed'."""
    t = np.asarray(t, dtype=float)
    gs, w = g * np.sin(incline), float(omega0)
    theta = theta0 + w * t
    if w == 0.0:
        u = u0 + gs * np.cos(theta0) * t
        travelled = u0 * t + gs * np.cos(theta0) * t**2 / 2
        x, y = x0 + travelled * np.cos(theta0), y0 + travelled * np.sin(theta0)
    else:
        c = u0 - gs * np.sin(theta0) / w
        u = c + gs * np.sin(theta) / w
        x = x0 + c * (np.sin(theta) - np.sin(theta0)) / w + gs * (np.sin(theta) ** 2 - np.sin(theta0) ** 2) / (2 * w**2)
        y = (y0 + c * (np.cos(theta0) - np.cos(theta)) / w
             + gs * (t / 2 - (np.sin(2 * theta) - np.sin(2 * theta0)) / (4 * w)) / w)
    return dict(x=x, y=y, theta=theta, vx=u * np.cos(theta), vy=u * np.sin(theta), omega=np.full(t.shape, w),
                R=mass * (u * w + gs * np.sin(theta)), u=u, speed=np.abs(u))
