"""The models driftlab simulates: the built-in ones, declared one file each beside this one
(``simulate.models.builder``), the user's own (a declaration file, named by its path) and
those installed packages provide (entry point group ``driftlab.models``). Adding a built-in
model means adding its file and a line to ``BUILT_IN``."""

from pathlib import Path

from simulate.errors import UsageError
from simulate.models import loader
from simulate.models.base import Model, Parameter

BUILT_IN = [
    "pendulum.py",
    "vehicle.py",
    "slider_crank.py",
    "double_pendulum.py",
    "knife_edge.py",
    "heavy_top.py",
    "rolling_disc.py",
]
MODELS: dict[str, Model] = {model.name: model for model in
                            (loader.load(Path(__file__).with_name(file), built_in=True) for file in BUILT_IN)}


def is_model_file(name: str) -> bool:
    """A model named by the path of its declaration file rather than by name."""
    return name.endswith(".py")


def get_model(name: str) -> Model:
    """A built-in model, the model of a declaration file (``path/to/model.py``), or one an
    installed package provides."""
    if name in MODELS:
        return MODELS[name]
    if is_model_file(name):
        return loader.load(name)
    points = loader.entry_points()
    if name in points:
        return loader.load_entry_point(points[name])
    known = [*MODELS, *points]
    raise UsageError(f"unknown model {name!r} (known: {', '.join(known)}; or the path of a model file, *.py)")


def distinct_models(names: list[str], where: str) -> list[Model]:
    """The models ``names`` give, each name and file once: two of one model name would write
    their runs to the same files, one set silently lost. ``UsageError`` naming both sources."""
    seen: dict[str, str] = {}
    models = []
    for name in names:
        model = get_model(name)
        if model.name in seen:
            raise UsageError(f"{where}: two models named {model.name!r}: {seen[model.name]} and {name} "
                             "(their runs would have the same file names; rename one)")
        seen[model.name] = name
        models.append(model)
    return models


__all__ = ["MODELS", "Model", "Parameter", "distinct_models", "get_model", "is_model_file"]
