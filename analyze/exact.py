"""Closed-form reference solution of the planar pendulum (models.md section 1).

Written from the physics only; no ODE is integrated here.

Setup: y points down, x = l sin(theta), y = l cos(theta), theta(0) = 0,
theta'(0) = V0/l.  With omega0 = sqrt(g/l) and k = V0 / (2 sqrt(g l)):

Energy (E = m v^2/2 - m g y conserved, v = l theta'):
    theta'^2 = (V0/l)^2 - 2 omega0^2 (1 - cos theta)
             = 4 omega0^2 (k^2 - sin^2(theta/2)).

Libration, k < 1.  Substitute sin(theta/2) = k s:
    s'^2 = omega0^2 (1 - s^2)(1 - k^2 s^2)  =>  s = sn(u | m),  u = omega0 t,  m = k^2
    (scipy's ellipj(u, m) takes the PARAMETER m = k^2), hence
    sin(theta/2) = k sn,   cos(theta/2) = dn,   theta' = 2 k omega0 cn.

Rotation, k > 1.  With phi = theta/2 and kappa = 1/k:
    phi' = k omega0 sqrt(1 - kappa^2 sin^2 phi)  =>  phi = am(u | kappa^2),  u = k omega0 t = V0 t / (2 l)
    sin(theta/2) = sn,   cos(theta/2) = cn,   theta' = 2 k omega0 dn  (> 0, theta grows).

Separatrix, k = 1 exactly (the m -> 1 limit, sn -> tanh, cn = dn -> sech):
    sin(theta/2) = tanh(omega0 t),  cos(theta/2) = sech(omega0 t),  theta' = 2 omega0 sech(omega0 t).

Then, with S = sin(theta/2), C = cos(theta/2):
    x = 2 l S C,  y = l (C^2 - S^2),  vx = y theta',  vy = -x theta',
    R = m (l theta'^2 + g cos theta)      (radial Newton equation, v^2/l = l theta'^2).

V0 < 0 follows by symmetry x -> -x: theta, x, vx change sign; y, vy, R do not.
"""

import numpy as np
from scipy.special import ellipj, ellipk

from analyze import references


def _ellipj_reduced(u, m):
    """ellipj with u reduced to [-2K, 2K] first (sn, cn have period 4K).

    scipy's dn drifts from sqrt(1 - m sn^2) by ~1e-12 for u ~ 1e3 without this;
    the returned amplitude is unwrapped again: am(u + 4K n) = am(u) + 2 pi n.
    """
    quarter = ellipk(m)
    n = np.round(u / (4.0 * quarter))
    sn, cn, dn, ph = ellipj(u - 4.0 * quarter * n, m)
    return sn, cn, dn, ph + 2.0 * np.pi * n


def exact_pendulum(t, length, mass, g, v0):
    """Exact pendulum state at times ``t`` (array-like, t >= 0).

    Returns a dict of arrays 'theta', 'x', 'y', 'vx', 'vy', 'R'.
    """
    t = np.asarray(t, dtype=float)
    if length <= 0 or g <= 0 or mass <= 0:
        raise ValueError("length, mass and g must be positive")
    if np.any(t < 0):
        raise ValueError("t must be >= 0")
    sign = -1.0 if v0 < 0 else 1.0
    v0 = abs(float(v0))
    w0 = np.sqrt(g / length)
    k = v0 / (2.0 * np.sqrt(g * length))

    if k < 1.0:  # libration
        sn, cn, dn, _ = _ellipj_reduced(w0 * t, k * k)
        S, C, c = k * sn, dn, cn
        theta = 2.0 * np.arctan2(S, C)
    elif k > 1.0:  # rotation over the top
        sn, cn, dn, ph = _ellipj_reduced(k * w0 * t, 1.0 / (k * k))
        S, C, c = sn, cn, dn
        theta = 2.0 * ph  # unwrapped amplitude: monotone
    else:  # separatrix: creeps towards the top as t -> infinity
        e = np.exp(-w0 * t)
        S, C = np.tanh(w0 * t), 2.0 * e / (1.0 + e * e)
        c = C
        theta = 2.0 * np.arctan2(S, C)
    thdot = (v0 / length) * c  # 2 k omega0 = V0 / l in every regime

    x = 2.0 * length * S * C
    y = length * (C * C - S * S)
    vx = y * thdot
    vy = -x * thdot
    R = mass * (length * thdot**2 + g * y / length)
    return {"theta": sign * theta, "x": sign * x, "y": y,
            "vx": sign * vx, "vy": vy, "R": R}


# -- the closed form as a reference (analyze.references) ---------------------------------
# A description names it (``"closed_form": "planar_pendulum"``) for its reaction; nothing
# here knows which model does.


class PlanarPendulum:
    """The closed form above as a ``references.ClosedForm``: for a run started at the bottom
    (x0 = 0, y0 = length, vy0 = 0) with length, mass and g > 0: the angle, the state and the
    tension R."""

    parameters = ("length", "mass", "g")
    initial = ("x", "y", "vx", "vy")
    quantities = ("theta", "x", "y", "vx", "vy", "R")

    def applies(self, values) -> bool:
        if not all(values[name] > 0 for name in self.parameters):
            return False
        return (values["x"] == 0.0 and values["vy"] == 0.0
                and abs(values["y"] - values["length"]) <= 1e-12 * values["length"])

    def solution(self, quantity: str, t, values) -> np.ndarray:
        return exact_pendulum(t, values["length"], values["mass"], values["g"], values["vx"])[quantity]


PLANAR_PENDULUM = PlanarPendulum()
references.register("planar_pendulum", PLANAR_PENDULUM)
