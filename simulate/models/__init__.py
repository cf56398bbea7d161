"""The models driftlab simulates. Adding one means adding a module and a line here."""

from simulate.errors import UsageError
from simulate.models.base import Model, Parameter
from simulate.models.pendulum import PENDULUM
from simulate.models.vehicle import VEHICLE

MODELS: dict[str, Model] = {model.name: model for model in (PENDULUM, VEHICLE)}


def get_model(name: str) -> Model:
    try:
        return MODELS[name]
    except KeyError:
        raise UsageError(f"unknown model {name!r} (known: {', '.join(MODELS)})") from None


__all__ = ["MODELS", "Model", "Parameter", "get_model"]
