"""The source's MATLAB ``eom`` functions translated line by line to numpy: the baseline
that driftlab's formulations are measured against (full 5x5 and 8x8 systems, including
the trivial rows dq/dt = v, solved with ``np.linalg.solve`` as MATLAB's backslash)."""

import numpy as np


def pendulum_eom(t, y, m=1.0, g=9.81):
    M = np.eye(5)
    M[2, 4] = (y[0] / m) / np.sqrt(y[0] ** 2 + y[1] ** 2)
    M[3, 4] = (y[1] / m) / np.sqrt(y[0] ** 2 + y[1] ** 2)
    M[4, 2] = y[0]
    M[4, 3] = y[1]
    M[4, 4] = 0
    f = np.array([y[2], y[3], 0, g, -y[2] ** 2 - y[3] ** 2])
    sol = np.linalg.solve(M, f)
    return sol[:4]


def vehicle_eom(t, y, L=1.0, m=1.0, c=0.1):
    alpha, dadt, P = 0.1 + 0.2 * np.sin(t), 0.2 * np.cos(t), 0.2
    M = np.zeros((8, 8))
    M[0, 0] = 1
    M[1, 1] = 1
    M[2, 2] = 1
    M[3, 3] = m
    M[3, 6] = -np.sin(y[2] + alpha)
    M[3, 7] = -np.sin(y[2])
    M[4, 4] = m
    M[4, 6] = -np.cos(y[2] + alpha)
    M[4, 7] = -np.cos(y[2])
    M[5, 6] = np.cos(alpha)
    M[5, 7] = -1
    M[6, 3] = np.sin(y[2])
    M[6, 4] = np.cos(y[2])
    M[6, 5] = L / 2
    M[7, 3] = np.sin(y[2] + alpha)
    M[7, 4] = np.cos(y[2] + alpha)
    M[7, 5] = -L * np.cos(alpha) / 2
    v = np.sqrt(y[3] ** 2 + y[4] ** 2)
    f = np.array([
        y[3], y[4], y[5],
        P * np.cos(y[2]) - c * v * y[3],
        -P * np.sin(y[2]) - c * v * y[4],
        0,
        (-np.cos(y[2]) * y[3] + np.sin(y[2]) * y[4]) * y[5],
        (-np.cos(y[2] + alpha) * y[3] + np.sin(y[2] + alpha) * y[4]) * (y[5] + dadt)
        - np.sin(alpha) * L * y[5] * dadt / 2,  # the corrected sign (docs/models.md)
    ])
    sol = np.linalg.solve(M, f)
    return sol[:6]
