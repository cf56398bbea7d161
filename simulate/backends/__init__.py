"""Integrators. A backend steps a formulation and hands the samples to a sink."""

from simulate.errors import UsageError

# scipy's integrators that backends.scipy_ivp steps, by name (here, so that the command
# line can list them without importing scipy)
SCIPY_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")


def require_tested_version(package: str, tested: tuple[tuple[int, int], tuple[int, int]], needed_for: str) -> None:
    """Raise ``UsageError`` unless ``package``'s installed version is within ``tested``
    (``[low, high)`` as (major, minor)): for the few places that rely on a package's
    internals, which may change in any release."""
    import importlib.metadata  # here, not on import: the command line's help does without it

    installed = importlib.metadata.version(package)
    major_minor = tuple(int(part) for part in installed.split(".")[:2])
    (low, high) = tested
    if not low <= major_minor < high:
        raise UsageError(f"{needed_for} relies on {package}'s internals, tested with {package} "
                         f"{'.'.join(map(str, low))} up to (not including) {'.'.join(map(str, high))}; "
                         f"this is {package} {installed}")
