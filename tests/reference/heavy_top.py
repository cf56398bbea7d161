"""Euler-angle reference of the heavy symmetric top (the model ``heavy-top``).

Independent of the project's simulator and of its rigid-body code: the classical top in
the z-x-z Euler angles (precession psi, nutation theta, spin phi), with the two cyclic
momenta as constants of the motion, integrated tightly, and mapped to the Euler parameters
afterwards. It holds wherever ``sin theta != 0`` (the angles' singularity: the axis
vertical), which the default motion keeps well away from.

Derivation
----------
With ``A`` the transverse moment about the vertex (``A_cm + m l^2``) and ``C`` the axial one,

    T = A (theta'^2 + psi'^2 sin^2 theta) / 2 + C (phi' + psi' cos theta)^2 / 2,   V = m g l cos theta

psi and phi are cyclic: ``p_phi = C (phi' + psi' cos theta)`` (the momentum about the axis)
and ``p_psi = A psi' sin^2 theta + p_phi cos theta`` (about the vertical) are constant, so

    psi'   = (p_psi - p_phi cos theta) / (A sin^2 theta)
    phi'   = p_phi / C - psi' cos theta
    theta'' = psi'^2 sin theta cos theta - p_phi psi' sin theta / A + m g l sin theta / A

The orientation is ``R = Rz(psi) Rx(theta) Rz(phi)``, the quaternion
``e = qz(psi) qx(theta) qz(phi)`` (Hamilton products), and ``e' = e (0, w) / 2`` with the body's
angular velocity ``w = (psi' sin theta sin phi + theta' cos phi, psi' sin theta cos phi -
theta' sin phi, psi' cos theta + phi')``.
"""

from __future__ import annotations

import numpy as np
from reference import tight_solution

__all__ = ["heavy_top_reference", "quaternion_product"]


def quaternion_product(p, q):
    """The Hamilton product of quaternions stacked along the first axis."""
    p0, p1, p2, p3 = p
    q0, q1, q2, q3 = q
    return np.array([p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3, p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
                     p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1, p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0])


def heavy_top_reference(t_eval, mass=1.0, length=0.1, transverse_inertia=0.002, axial_inertia=0.004, g=9.81,
                        theta0=0.5, psi_rate0=0.0, theta_rate0=0.0, spin0=50.0, rtol=1e-12, atol=1e-12):
    """The top at ``t_eval`` from psi = phi = 0, theta = theta0, with the rates psi_rate0 and
    theta_rate0 and the axial spin ``spin0`` (= phi' + psi' cos theta). Returns the angles
    'psi', 'theta', 'phi', the Euler parameters 'top_e0'..'top_e3' and their rates
    'top_e0_rate'.., the 'energy', 'momentum_vertical' and 'momentum_axial'."""
    A, C, mgl = transverse_inertia + mass * length**2, axial_inertia, mass * g * length
    p_phi = C * spin0
    p_psi = A * psi_rate0 * np.sin(theta0) ** 2 + p_phi * np.cos(theta0)

    def rates(theta):
        psi_rate = (p_psi - p_phi * np.cos(theta)) / (A * np.sin(theta) ** 2)
        return psi_rate, p_phi / C - psi_rate * np.cos(theta)

    def rhs(_, s):
        psi, theta, phi, theta_rate = s
        psi_rate, phi_rate = rates(theta)
        nutation = (psi_rate**2 * np.sin(theta) * np.cos(theta) - p_phi * psi_rate * np.sin(theta) / A
                    + mgl * np.sin(theta) / A)
        return [psi_rate, theta_rate, phi_rate, nutation]

    psi, theta, phi, theta_rate = tight_solution(rhs, [0.0, theta0, 0.0, theta_rate0], t_eval, rtol, atol)
    psi_rate, phi_rate = rates(theta)
    zero = np.zeros_like(psi)
    about_z = lambda a: np.array([np.cos(a / 2), zero, zero, np.sin(a / 2)])  # noqa: E731
    e = quaternion_product(quaternion_product(about_z(psi), np.array([np.cos(theta / 2), np.sin(theta / 2), zero, zero])),
                           about_z(phi))
    w = np.array([psi_rate * np.sin(theta) * np.sin(phi) + theta_rate * np.cos(phi),
                  psi_rate * np.sin(theta) * np.cos(phi) - theta_rate * np.sin(phi), psi_rate * np.cos(theta) + phi_rate])
    e_rate = quaternion_product(e, np.array([zero, *w])) / 2
    energy = (A * (theta_rate**2 + psi_rate**2 * np.sin(theta) ** 2) + C * (phi_rate + psi_rate * np.cos(theta)) ** 2) / 2 \
        + mgl * np.cos(theta)
    out = dict(psi=psi, theta=theta, phi=phi, energy=energy, momentum_vertical=p_psi + zero, momentum_axial=p_phi + zero,
               psi_rate=psi_rate, theta_rate=theta_rate, phi_rate=phi_rate)
    out |= {f"top_e{i}": e[i] for i in range(4)} | {f"top_e{i}_rate": e_rate[i] for i in range(4)}
    return out
