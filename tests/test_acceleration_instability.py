"""Why the acceleration-level pendulum "becomes unstable after about 1000 s at rtol 1e-11".

The index-1 formulation integrates ``d/dt (G v) = 0`` exactly, not ``G v = 0``: each step's
error leaves ``G v = x vx + y vy`` off zero, and nothing brings it back. That error has a
sign (it is the integrator's truncation error, not noise), so ``G v`` grows linearly,
``G v = a t``, and ``r^2 = x^2 + y^2 = l^2 + 2 int G v dt = l^2 + a t^2``: with ``a < 0`` the
cable shortens until the mass falls into the pivot at ``t* = l / sqrt(-a)``. There ``G = (x, y)``
vanishes, the augmented system turns singular, the central reaction whips the mass round
(energy error grows without bound, the tension turns negative) and the integrator gives up.

"rtol 1e-11" alone did not mean a tight run: atol stayed at ode45's default 1e-6, and the
error test divides each component's error by ``atol + rtol |y|``, so for states of order 1
the 1e-6 rules. With atol following rtol (the study's atol = rtol * 1e-3) the same run keeps
``r^2`` within 1e-6 of ``l^2`` and nothing happens for far longer.
"""

import numpy as np
import pytest

from simulate import Run, simulate


def pendulum(atol, duration, backend=None):
    return simulate(Run(model="pendulum", rtol=1e-11, atol=atol, duration=duration, sample_dt=1.0, backend=backend))


@pytest.mark.slow
def test_the_collapse_time_follows_from_the_linear_growth_of_g_v():
    run = pendulum(1e-6, 1100.0)
    t = run.column("t")
    x, y, vx, vy = (run.column(c) for c in ("x", "y", "vx", "vy"))
    assert run.status == "failed" and 1000 < t[-1] < 1100, (run.status, t[-1])
    early = t <= 500
    slope = np.polyfit(t[early], (x * vx + y * vy)[early], 1)[0]  # G v = a t
    assert slope < 0
    collapse = 1.0 / np.sqrt(-slope)  # l = 1: r^2 = 1 + a t^2 = 0
    assert abs(collapse - t[-1]) < 0.05 * t[-1], (collapse, t[-1])  # predicted from the first half
    r2 = x**2 + y**2
    curvature = np.polyfit(t[early], r2[early] - 1.0, 2)[0]  # r^2 - l^2 = a t^2 + ...
    assert abs(curvature / slope - 1) < 0.02, (curvature, slope)
    energy = 0.5 * (vx**2 + vy**2) - 9.81 * y
    assert energy[-1] - energy[0] > 5  # the fall into the pivot
    assert run.column("R").min() < 0  # the tension turns negative on the way


@pytest.mark.slow
def test_with_atol_following_rtol_nothing_happens():
    run = pendulum(1e-14, 1100.0, backend="cyrk")  # the same steps as scipy's, compiled: 180,000 of them
    r2 = run.column("x") ** 2 + run.column("y") ** 2
    assert run.status == "ok" and np.max(np.abs(r2 - 1.0)) < 1e-6
