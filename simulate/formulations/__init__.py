"""Constraint formulations: one module each, all against the model contract."""

from simulate.errors import UsageError
from simulate.formulations.acceleration import Acceleration
from simulate.formulations.base import Formulation, Option
from simulate.formulations.baumgarte import Baumgarte
from simulate.formulations.ggl import GGL
from simulate.formulations.lagrange_dalembert import LagrangeDAlembert
from simulate.formulations.projection import Projection
from simulate.formulations.rattle import Rattle
from simulate.formulations.velocity import Velocity
from simulate.formulations.velocity_naive import VelocityNaive

FORMULATIONS: dict[str, type[Formulation]] = {cls.name: cls for cls in (Acceleration, VelocityNaive, Velocity, Baumgarte, Projection, GGL,
                                                                     Rattle, LagrangeDAlembert)}


def compiled_formulations(accepts) -> tuple[str, ...]:
    """The names, sorted, of the registered formulations with a compiled version
    (``Formulation.kernels``) that ``accepts(cls)``: what a compiled backend takes."""
    return tuple(sorted(name for name, cls in FORMULATIONS.items() if cls.kernels is not None and accepts(cls)))


def get_formulation(name: str) -> type[Formulation]:
    try:
        return FORMULATIONS[name]
    except KeyError:
        raise UsageError(f"unknown formulation {name!r} (known: {', '.join(FORMULATIONS)})") from None


__all__ = ["FORMULATIONS", "Formulation", "Option", "compiled_formulations", "get_formulation"]
