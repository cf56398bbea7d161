"""Reduced-coordinate reference of the slider-crank (models-more.md section 1), the mechanism of
the SUNDIALS example idasSlCrank_dns.

Independent of the project's simulator and of the model's declaration: no multipliers, no
augmented system, no spring gradient off the manifold. The mechanism has one degree of
freedom; its coordinate here is the crank angle ``qc``, and the loop closure gives the rest.

Derivation
----------
Loop closure ``B = A + (cos qr, sin qr)`` with ``B = (x, 0)``, ``A = a (cos qc, sin qc)``:

    sin qr = -a sin qc,    cos qr = +sqrt(1 - a^2 sin^2 qc),    x = cos qr + a cos qc

(``cos qr > 0``: the branch of the example's start ``qr = asin(-a)``; with ``a < 1`` the
root never vanishes, so the motion never changes branch). Differentiating ``sin qr`` twice
along ``qc``, with ``r' = dqr/dqc`` and so on:

    r'  = -a cos qc / cos qr
    r'' = (a sin qc + sin qr r'^2) / cos qr
    x'  = -sin qr r' - a sin qc
    x'' = -cos qr r'^2 - sin qr r'' - a cos qc

Spring. Its ends are the crank's midpoint ``C = A/2`` and the rod's midpoint, which on the
manifold is ``D = B - (cos qr, sin qr)/2 = A + (cos qr, sin qr)/2``. So ``D - C = ((a cos qc +
cos qr)/2, (a sin qc + sin qr)/2) = (x/2, 0)``: the spring is horizontal, its length is
``l = x/2`` and its rate ``x' qc'/2``. Its force ``s = k (l - l0) + c dl/dt`` (positive when
stretched) does the virtual work ``-s dl = -s (x'/2) dqc``.

The constant force's generalized force is the example's ``(0, F, -F sin qr)`` on
``(qc, x, qr)`` (models-more.md), i.e. virtual work ``F (dx - sin qr dqr) = F (x' - sin qr r')
dqc``.

Kinetic energy ``T = (J1 + m2 x'^2 + J2 r'^2) qc'^2 / 2 = mu(qc) qc'^2/2``. Lagrange's equation
``d/dt(mu qc') - mu_qc qc'^2/2 = Q`` gives

    mu qc'' = Q - (m2 x' x'' + J2 r' r'') qc'^2,
    Q = -s x'/2 + F (x' - sin qr r').

Reactions. Newton in the three coordinates, ``M q'' = f + G^T lam``, with ``G`` the loop
closure's Jacobian (rows ``(a sin qc, 1, sin qr)`` and ``(-a cos qc, 0, -cos qr)``). The
applied force on the manifold needs the spring's gradient there: with ``(D - C)/l = (1, 0)``,
``dl = d(D - C)_x = (a/2) sin qc dqc + dx + (1/2) sin qr dqr``, so ``f = -s ((a/2) sin qc, 1,
sin(qr)/2) + (0, F, -F sin qr)``. The ``x`` row gives ``lam_1 = m2 x_tt - f_x`` and the ``qr``
row ``lam_2 = (f_qr + sin qr lam_1 - J2 qr_tt) / cos qr``; the ``qc`` row is left over and is
checked in the tests (it holds only if the reduced equation is right).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["SUNDIALS_TABLE", "crank_kinematics", "slider_crank_reference"]

# The table that idasSlCrank_dns prints (LLNL/sundials, examples/idas/serial/idasSlCrank_dns.out,
# the expected output committed beside the example): t, y1 = qc, y2 = x, y3 = qr, five
# significant digits, computed by IDAS at rtol 1e-6, atol 1e-7.
SUNDIALS_TABLE = np.array([
    (0.00, 1.5708e+00, 8.6603e-01, -5.2360e-01),
    (0.40, 1.5299e+00, 8.8672e-01, -5.2312e-01),
    (0.80, 1.4072e+00, 9.5128e-01, -5.1591e-01),
    (1.20, 1.2039e+00, 1.0638e+00, -4.8559e-01),
    (1.60, 9.2524e-01, 1.2176e+00, -4.1084e-01),
    (2.00, 5.7904e-01, 1.3803e+00, -2.7714e-01),
    (2.40, 1.7783e-01, 1.4882e+00, -8.8565e-02),
    (2.80, -2.4460e-01, 1.4778e+00, 1.2138e-01),
    (3.20, -6.3618e-01, 1.3570e+00, 3.0161e-01),
    (3.60, -9.6169e-01, 1.1981e+00, 4.2254e-01),
    (4.00, -1.2064e+00, 1.0623e+00, 4.8609e-01),
    (4.40, -1.3632e+00, 9.7518e-01, 5.1125e-01),
    (4.80, -1.4300e+00, 9.3903e-01, 5.1789e-01),
    (5.20, -1.4081e+00, 9.5081e-01, 5.1599e-01),
    (5.60, -1.2995e+00, 1.0103e+00, 5.0261e-01),
    (6.00, -1.1080e+00, 1.1176e+00, 4.6386e-01),
    (6.40, -8.4049e-01, 1.2616e+00, 3.8168e-01),
    (6.80, -5.0621e-01, 1.4075e+00, 2.4487e-01),
    (7.20, -1.2091e-01, 1.4945e+00, 6.0346e-02),
    (7.60, 2.7894e-01, 1.4712e+00, -1.3811e-01),
    (8.00, 6.4422e-01, 1.3536e+00, -3.0500e-01),
    (8.40, 9.4289e-01, 1.2082e+00, -4.1657e-01),
    (8.80, 1.1604e+00, 1.0882e+00, -4.7630e-01),
    (9.20, 1.2895e+00, 1.0159e+00, -5.0105e-01),
    (9.60, 1.3276e+00, 9.9477e-01, -5.0669e-01),
    (10.00, 1.2757e+00, 1.0236e+00, -4.9881e-01),
])


def crank_kinematics(qc, a):
    """Loop closure along the crank angle: ``qr, x`` and their first and second derivatives
    with respect to ``qc`` (``r1, r2, x1, x2``), as a dict of arrays."""
    qc = np.asarray(qc, dtype=float)
    sin_qr = -a * np.sin(qc)
    cos_qr = np.sqrt(1.0 - sin_qr * sin_qr)
    r1 = -a * np.cos(qc) / cos_qr
    r2 = (a * np.sin(qc) + sin_qr * r1 * r1) / cos_qr
    x1 = -sin_qr * r1 - a * np.sin(qc)
    x2 = -cos_qr * r1 * r1 - sin_qr * r2 - a * np.cos(qc)
    return dict(qr=np.arctan2(sin_qr, cos_qr), x=cos_qr + a * np.cos(qc), sin_qr=sin_qr, cos_qr=cos_qr,
                r1=r1, r2=r2, x1=x1, x2=x2)


def slider_crank_reference(
    t_eval,
    crank_length=0.5,
    crank_inertia=1.0,
    rod_mass=1.0,
    rod_inertia=2.0,
    stiffness=1.0,
    damping=1.0,
    free_length=1.0,
    force=1.0,
    qc0=np.pi / 2,
    rate0=0.0,
    rtol=1e-12,
    atol=1e-12,
) -> dict[str, np.ndarray]:
    """The slider-crank at times ``t_eval`` (>= 0, sorted or not), from crank angle ``qc0``
    turning at ``rate0``. Returns the recorded fields ('crank_angle', 'slider_x', 'rod_angle',
    the rates 'crank_rate', 'slider_vx', 'rod_rate'), the reactions 'R_x', 'R_y', the
    'spring_length' and 'kinetic_energy', and the accelerations 'qc_tt', 'x_tt', 'qr_tt'."""
    a, J1, m2, J2 = float(crank_length), float(crank_inertia), float(rod_mass), float(rod_inertia)
    k, c, l0, F = float(stiffness), float(damping), float(free_length), float(force)
    if not 0 < a < 1:
        raise ValueError("crank_length must be in (0, 1): the crank must turn fully")

    def spring_force(kin, rate):
        return k * (kin["x"] / 2 - l0) + c * kin["x1"] * rate / 2

    def acceleration(qc, rate):
        kin = crank_kinematics(qc, a)
        s = spring_force(kin, rate)
        generalized_force = -s * kin["x1"] / 2 + F * (kin["x1"] - kin["sin_qr"] * kin["r1"])
        inertia = J1 + m2 * kin["x1"] ** 2 + J2 * kin["r1"] ** 2
        return (generalized_force - (m2 * kin["x1"] * kin["x2"] + J2 * kin["r1"] * kin["r2"]) * rate**2) / inertia

    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.size and t_eval.min() < 0:
        raise ValueError("t_eval must be >= 0 (the motion starts at t = 0)")
    times, order = np.unique(t_eval, return_inverse=True)
    if times[-1] == 0.0:
        qc, rate = np.full(times.shape, float(qc0)), np.full(times.shape, float(rate0))
    else:
        solution = solve_ivp(lambda _, s: [s[1], acceleration(s[0], s[1])], (0.0, times[-1]), [qc0, rate0],
                             method="DOP853", t_eval=times, rtol=rtol, atol=atol)
        if not solution.success:
            raise RuntimeError(f"solve_ivp failed: {solution.message}")
        qc, rate = solution.y

    kin = crank_kinematics(qc, a)
    qc_tt = acceleration(qc, rate)
    x_t, qr_t = kin["x1"] * rate, kin["r1"] * rate
    x_tt = kin["x1"] * qc_tt + kin["x2"] * rate**2
    qr_tt = kin["r1"] * qc_tt + kin["r2"] * rate**2
    s = spring_force(kin, rate)
    f_x = -s + F
    f_qr = -s * kin["sin_qr"] / 2 - F * kin["sin_qr"]
    R_x = m2 * x_tt - f_x
    R_y = (f_qr + kin["sin_qr"] * R_x - J2 * qr_tt) / kin["cos_qr"]
    out = dict(crank_angle=qc, slider_x=kin["x"], rod_angle=kin["qr"], crank_rate=rate, slider_vx=x_t,
               rod_rate=qr_t, R_x=R_x, R_y=R_y, spring_length=kin["x"] / 2,
               kinetic_energy=(J1 * rate**2 + m2 * x_t**2 + J2 * qr_t**2) / 2,
               qc_tt=qc_tt, x_tt=x_tt, qr_tt=qr_tt)
    return {name: np.asarray(values)[order].reshape(t_eval.shape) for name, values in out.items()}
