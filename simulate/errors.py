"""The two ways a run can go wrong: the user asked for something impossible (exit code 2,
nothing written), or the numerics failed on a valid request (exit code 3, the recording
says why)."""


class UsageError(ValueError):
    """Bad input: a one-line message that names the bad value."""


class NumericalFailure(RuntimeError):
    """The integration could not go on; the message says why, for a student to read."""


class Interrupted(Exception):
    """A stop was requested (SIGINT, SIGTERM): the run ends at the next step with the
    samples so far, recorded with status ``interrupted``."""
