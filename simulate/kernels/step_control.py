"""The step-size controller of scipy's and CyRK's explicit Runge-Kutta methods, written once:
plain Python on floats, called as it is by ``backends.explicit_rk`` and compiled by numba
for projection's loop (``kernels.projection``)."""

SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0  # scipy's and CyRK's


def step_factor(error: float, exponent: float, rejected: bool) -> float:
    """The factor of the next step size after a step whose error norm is ``error``: a step
    is accepted below 1 (then it grows at most tenfold, not at all right after a rejection),
    otherwise it is taken again, smaller (at most fivefold; the smallest where ``error`` is
    NaN, a non-finite stage). ``exponent``: 1 / (the error estimator's order + 1)."""
    if error < 1.0:
        factor = MAX_FACTOR
        if error != 0.0:
            factor = min(factor, SAFETY / error ** exponent)
        if rejected:
            factor = min(factor, 1.0)
        return factor
    factor = SAFETY / error ** exponent
    return factor if factor > MIN_FACTOR else MIN_FACTOR
