"""The scipy backend's explicit Runge-Kutta steppers (``simulate.backends.explicit_rk``):
scipy's methods in CyRK's floating-point operations. That they take CyRK's steps bit for
bit is tests/test_compiled.py's; here, that they are scipy's methods and that their
fused multiply-add is exact."""

from fractions import Fraction

import numpy as np
import pytest
import scipy.integrate

from simulate.backends import explicit_rk
from simulate.backends.first_step import first_step
from simulate.formulations import FORMULATIONS
from simulate.models import MODELS


def test_fma_is_rounded_once():
    # against exact rational arithmetic (Fraction -> float rounds to nearest), on operands
    # where a*b + c cancels, where a rounded product would differ, and at random
    rng = np.random.default_rng(3)
    a = rng.normal(size=3000) * 10.0 ** rng.integers(-30, 30, 3000)
    b = rng.normal(size=3000) * 10.0 ** rng.integers(-30, 30, 3000)
    c = np.where(rng.random(3000) < 0.5, -a * b, rng.normal(size=3000) * 10.0 ** rng.integers(-60, 60, 3000))
    fused_differs = 0
    for x, y, z in zip(a.tolist(), b.tolist(), c.tolist()):
        exact = float(Fraction(x) * Fraction(y) + Fraction(z))
        assert explicit_rk._fma(x, y, z) == exact, (x, y, z)
        fused_differs += x * y + z != exact
    assert fused_differs > 1000  # the cancelling half: the test tells fused from unfused
    assert explicit_rk._fma(0.1, 10.0, -1.0) == 2.0 ** -54  # 0.1 is 1/10 + 2^-54 / 10


@pytest.mark.parametrize("method", ["RK45", "DOP853", "RK23"])
@pytest.mark.parametrize("model_name", ["pendulum", "vehicle"])
def test_the_steppers_are_scipys_methods(model_name, method):
    """The same method as scipy's own class, from the same first step: about the same
    number of steps, and on a grid from the dense outputs, states that differ by less
    than either differs from the truth (DOP853 at rtol 1e-13)."""
    model = MODELS[model_name]
    p = model.parameter_vector({})
    rhs = FORMULATIONS["acceleration"](model, p).rhs
    y0 = model.consistent_initial_state(p, {})
    duration, tolerances = 5.0, dict(rtol=1e-8, atol=1e-11)
    start = first_step(rhs, y0, duration, method=method, **tolerances)
    grid = np.linspace(0.0, duration, 51)
    runs = {}
    for name, solver_class in (("ours", explicit_rk.METHODS[method]), ("scipy", getattr(scipy.integrate, method))):
        solver = solver_class(rhs, 0.0, y0, duration, first_step=start, **tolerances)
        states, steps = [y0], 0
        while solver.status == "running":
            solver.step()
            steps += 1
            dense = solver.dense_output()
            inside = grid[(grid > solver.t_old) & (grid <= solver.t)]
            states += list(dense(inside).T)
        assert solver.status == "finished"
        runs[name] = (steps, np.array(states))
    truth = scipy.integrate.solve_ivp(rhs, (0.0, duration), y0, method="DOP853", t_eval=grid,
                                      rtol=1e-13, atol=1e-16).y.T
    (ours_steps, ours), (scipy_steps, theirs) = runs["ours"], runs["scipy"]
    assert ours.shape == theirs.shape == truth.shape
    assert abs(ours_steps - scipy_steps) <= max(2, 0.01 * scipy_steps)
    integration_error = min(np.max(np.abs(ours - truth)), np.max(np.abs(theirs - truth)))
    assert 0 < np.max(np.abs(ours - theirs)) < integration_error
