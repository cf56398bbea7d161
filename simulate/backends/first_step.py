"""The first step of an explicit Runge-Kutta run: one rule, computed once, given to both
backends (scipy's ``first_step=`` and CyRK's ``first_step``).

scipy and CyRK each implement the rule of Hairer, Norsett and Wanner ("Solving Ordinary
Differential Equations I", sec. II.4), but not in the same floating-point operations, so
their first steps differed in the last bits and every later step inherited the
difference (at rtol 1e-10 the error estimate is a difference of nearly equal stage
sums, which turns a last-bit change into a ~1e-6 relative change of the next step).
Here the rule is written once, evaluated with the formulation's own right-hand side,
and both solvers are told the result instead of choosing.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from analyze.text import number, numbers
from simulate.errors import NumericalFailure

# the order of each method's embedded error estimate: the local error of a step h is
# ~ h^(order + 1), which is what the rule solves for
ERROR_ESTIMATOR_ORDER = {"RK23": 2, "RK45": 4, "DOP853": 7}
EVALUATIONS = 2  # right-hand sides the rule evaluates (at t0 and at t0 + h0)


def first_step(rhs: Callable[[float, np.ndarray], np.ndarray], y0: np.ndarray, duration: float, *,
               method: str, rtol: float, atol: float) -> float:
    """Hairer's initial step for ``method`` from ``(0, y0)``: an Euler probe of size
    ``h0 = 0.01 |y0| / |f0|`` measures how fast the derivative changes, and the step is
    the one whose estimated local error is 1 % of the tolerance. It is capped at half the
    run, the largest first step CyRK accepts. Raises ``NumericalFailure`` where the
    right-hand side cannot be evaluated."""
    order = ERROR_ESTIMATOR_ORDER[method]
    scale = atol + np.abs(y0) * rtol
    f0 = rhs(0.0, y0)
    d0, d1 = _rms(y0 / scale), _rms(f0 / scale)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    h0 = min(h0, duration)
    f1 = rhs(h0, y0 + h0 * f0)
    d2 = _rms((f1 - f0) / scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    step = float(min(100.0 * h0, h1, 0.5 * duration))
    if not np.isfinite(step):
        raise NumericalFailure(f"the right-hand side is not finite at the start: {numbers(f0)} at t=0, "
                               f"{numbers(f1)} at t={number(h0)}")
    if step <= 0.0:  # an atol so small that the error scale underflows what the derivative changes by
        raise NumericalFailure(f"no first step is small enough for atol={atol!r} and rtol={rtol!r} "
                               f"(the rule gives {step!r})")
    return step


def _rms(x: np.ndarray) -> float:
    """The root mean square of ``x``, scaled by its largest entry so that the squares of
    entries beyond 1e154 (a state divided by an atol of 1e-200) do not overflow."""
    largest = float(np.max(np.abs(x))) if x.size else 0.0
    if largest == 0.0 or not np.isfinite(largest):
        return largest
    return largest * float(np.sqrt(np.mean((x / largest) ** 2)))
