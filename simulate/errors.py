"""The ways a run can go wrong: the user asked for something impossible (exit code 2,
nothing written), or the numerics failed on a valid request (exit code 3, the recording
says why)."""


import math


class UsageError(ValueError):
    """Bad input: a one-line message that names the bad value."""


def positive_number(name: str, value, limits: tuple[float, float] = (0.0, math.inf)) -> float:
    """``value`` as a finite float > 0 within ``limits``, or a ``UsageError`` naming it."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number) or number <= 0:
        raise UsageError(f"{name} must be a finite number > 0, got {value!r}")
    low, high = limits
    if not low <= number <= high:
        raise UsageError(f"{name} must be within [{low:g}, {high:g}], got {value!r}")
    return number


class NumericalFailure(RuntimeError):
    """The integration could not go on; the message says why, for a student to read."""


class Interrupted(Exception):
    """A stop was requested (SIGINT, SIGTERM): the run ends at the next step with the
    samples so far, recorded with status ``interrupted``."""
