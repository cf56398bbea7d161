"""A recording's model description, read and checked: what every field is, each residual
and extra as a parsed formula, and how to draw the mechanism (docs/model-description.md).

    >>> from analyze.description import describe
    >>> model = describe(json_text_or_dict, fields=["t", "x", "y", ...])
    >>> model.residuals[0].name, model.residuals[0].expression.text
    ('position_residual', 'x**2 + y**2 - length**2')
    >>> model.geometry.points["mass"]            # (Expression, Expression): x, y (three in 3D)

This is all the analysis knows of a model: nothing in ``analyze`` is written for a model by
name. Whatever a description gets wrong (an unknown schema, a formula outside the
evaluator's syntax or naming what is not recorded, fields that do not match the roles) is a
``DescriptionError`` naming the key, before anything is computed from it.
"""

from __future__ import annotations

import json
import re
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import lru_cache

from analyze.expressions import Expression, ExpressionError, parse

SCHEMA = "driftlab.model/1"
LEVELS = ("position", "velocity", "norm")  # phi, G v, or a unit-norm condition (|e|^2 - 1 of a quaternion)


class DescriptionError(ValueError):
    """What is wrong with a description; ``key`` says where (``residuals[1].expression``)."""

    def __init__(self, key: str, what: str):
        super().__init__(f"{key}: {what}")
        self.key = key


@dataclass(frozen=True)
class Parameter:
    name: str
    default: float
    unit: str = ""
    help: str = ""
    positive: bool = False


@dataclass(frozen=True)
class Reaction:
    name: str
    help: str = ""
    one_sided: str = ""  # what a negative value means, for a reaction a device applies one way only


@dataclass(frozen=True)
class Residual:
    name: str
    expression: Expression  # the exact value the channel records
    scale: Expression  # the size it is measured against
    level: str  # "position" (phi), "velocity" (G v) or "norm" (a unit-norm condition)


@dataclass(frozen=True)
class Extra:
    name: str
    expression: Expression
    conserved: bool = False  # an exact invariant: the analysis measures its drift

    @property
    def drift_name(self) -> str:
        return f"{self.name}_drift"


@dataclass(frozen=True)
class Reference:
    """A recorded field to be compared with a closed form (``analyze.references``)."""

    name: str  # the error's name, e.g. "tension_error"
    field: str  # the recorded field
    closed_form: str  # the closed form's registered name (analyze.references)
    quantity: str  # what of the closed form's solution the field is compared with (default: the field's name)
    inputs: dict[str, str]  # the closed form's input -> the model's parameter or field, where the names differ


@dataclass(frozen=True)
class Link:
    name: str
    start: str  # point names
    end: str


@dataclass(frozen=True)
class Arrow:
    name: str
    at: str  # a point name
    vector: tuple[Expression, ...]  # in the units of a force; as many as a point's formulas


@dataclass(frozen=True)
class Geometry:
    points: dict[str, tuple[Expression, ...]]  # (x, y) in the plane, (x, y, z) in space (z up)
    links: tuple[Link, ...]
    bodies: tuple[str, ...]
    arrows: tuple[Arrow, ...]
    trails: tuple[str, ...]
    size: Expression
    y_down: bool  # of a planar geometry: its y axis points down

    @property
    def dimensions(self) -> int:
        """2 for a mechanism drawn in the plane, 3 for one drawn in space."""
        return len(next(iter(self.points.values())))

    def fixed(self, name: str) -> bool:
        """A point that never moves (a support, a pivot): its formulas name nothing."""
        return not any(coordinate.names for coordinate in self.points[name])


@dataclass(frozen=True)
class Description:
    name: str
    summary: str
    parameters: tuple[Parameter, ...]
    coordinates: tuple[str, ...]
    velocities: tuple[str, ...]
    reactions: tuple[Reaction, ...]
    residuals: tuple[Residual, ...]
    extras: tuple[Extra, ...]
    units: dict[str, str]
    geometry: Geometry
    measured: tuple[str, ...] = ()  # recorded fields with no formula (a simulator's own world positions)
    mechanism: str = ""  # runs of one mechanism described differently (other simulators) share it
    references: tuple[Reference, ...] = ()  # closed forms its fields are compared with, where they apply

    @property
    def fields(self) -> tuple[str, ...]:
        """The state topic's fields, in the order the roles give them."""
        return ("t", *self.coordinates, *self.velocities, *(r.name for r in self.reactions), *self.measured,
                *(r.name for r in self.residuals), *(e.name for e in self.extras))

    @property
    def drift_measures(self) -> tuple[str, ...]:
        """What the analysis measures the drift of: every residual, then ``<extra>_drift`` of
        every conserved extra."""
        return (*(r.name for r in self.residuals), *(e.drift_name for e in self.extras if e.conserved))

    @property
    def measure_units(self) -> dict[str, str]:
        """The recorded units by name: the fields' (a residual's under its own name), each
        drift measure's (``<extra>_drift`` in its extra's unit) and the parameters'; a name
        with none recorded has none here."""
        return {**{p.name: p.unit for p in self.parameters if p.unit}, **self.units,
                **{e.drift_name: self.units[e.name] for e in self.extras if e.conserved and self.units.get(e.name)}}

    @property
    def recomputed(self) -> dict[str, Expression]:
        """Every recorded channel that has a formula (residuals and extras), by name."""
        return {item.name: item.expression for item in (*self.residuals, *self.extras)}


def describe(source: str | Mapping, fields: Sequence[str]) -> Description:
    """Read and check a description (JSON text or the parsed object) against the state
    topic's ``fields``."""
    if isinstance(source, str):  # a study's runs of one model carry the same text: parsed once (it is immutable)
        return _described(source, tuple(fields))
    return _describe(source, fields)


@lru_cache(maxsize=64)
def _described(text: str, fields: tuple[str, ...]) -> Description:
    try:
        source = json.loads(text)
    except (ValueError, RecursionError) as error:
        raise DescriptionError("description", f"not JSON ({error})") from None
    return _describe(source, fields)


def _describe(source: Mapping, fields: Sequence[str]) -> Description:
    reader = _Reader(source)
    if reader.text("schema") != SCHEMA:
        raise DescriptionError("description.schema", f"unknown schema {source.get('schema')!r} (known: {SCHEMA})")
    parameters = tuple(Parameter(name=item.name("name"), default=item.number("default"), unit=item.text("unit", ""),
                                 help=item.text("help", ""), positive=item.flag("positive"))
                       for item in reader.items("parameters"))
    reactions = tuple(Reaction(item.name("name"), item.text("help", ""), item.text("one_sided", ""))
                      for item in reader.items("reactions"))
    # as many velocities as coordinates or not: a quaternion's four coordinates have three rates
    coordinates, velocities = reader.names("coordinates"), reader.names("velocities")
    measured = reader.names("measured", required=False)
    residuals = [(item, item.name("name")) for item in reader.items("residuals")]
    extras = [(item, item.name("name")) for item in reader.items("extras")]
    expected = ("t", *coordinates, *velocities, *(r.name for r in reactions), *measured, *(n for _, n in residuals),
                *(n for _, n in extras))
    if tuple(fields) != expected:
        raise DescriptionError("description", f"the recorded fields ({', '.join(fields)}) are not the described "
                                              f"roles' ({', '.join(expected)})")
    if len(set(expected)) != len(expected):
        raise DescriptionError("description", f"a field has two roles ({', '.join(expected)})")
    known = (*fields, *(p.name for p in parameters))
    if len(set(known)) != len(known):
        raise DescriptionError("description.parameters", "a parameter has the name of a field")
    known = frozenset(known)  # every formula is checked against it

    def formula(item: _Reader, key: str, itself: str | None = None) -> Expression:
        expression = item.formula(key, known)
        if itself in expression.names:  # it would agree with its own channel whatever the simulator did
            raise DescriptionError(item.key(key), f"the formula of {itself!r} names {itself!r} itself")
        return expression

    described = Description(
        name=reader.model_name("name"), summary=reader.text("summary", ""), parameters=parameters,
        coordinates=coordinates, velocities=velocities, reactions=reactions,
        residuals=tuple(Residual(name, formula(item, "expression", name), formula(item, "scale"),
                                 item.choice("level", LEVELS)) for item, name in residuals),
        extras=tuple(Extra(name, formula(item, "expression", name), item.flag("conserved")) for item, name in extras),
        units=reader.mapping("units"),
        geometry=_geometry(reader.child("geometry"), known),
        measured=measured, mechanism=reader.text("mechanism", ""),
    )
    return replace(described, references=_references(reader, fields, known, described.drift_measures))


def _references(reader: _Reader, fields: Sequence[str], known: Collection[str],
                measures: Sequence[str]) -> tuple[Reference, ...]:
    """The optional ``references``: each error's name is its own (no drift measure's), and it
    names a recorded field and, for the closed form's inputs, parameters or fields."""
    found: list[Reference] = []
    for item in reader.items("references", required=False):
        name = item.name("name")
        if name in measures or name in (r.name for r in found):
            raise DescriptionError(item.key("name"), f"{name!r} is already a drift measure's or a reference's name")
        field = item.text("field")
        if field not in fields or field == "t":
            raise DescriptionError(item.key("field"), f"no recorded field {field!r}")
        inputs = item.mapping("inputs")
        for own, ours in inputs.items():
            if ours not in known:
                raise DescriptionError(f"{item.key('inputs')}.{own}", f"{ours!r} is no parameter or field")
        found.append(Reference(name, field, item.text("closed_form"), item.text("quantity", field), inputs))
    return tuple(found)


def _geometry(reader: _Reader, known: Collection[str]) -> Geometry:
    points = {}
    for name, item in reader.child("points").entries():
        points[name] = item.pair(known, len(next(iter(points.values()))) if points else None)
    if not points:
        raise DescriptionError(reader.key("points"), "no point to draw")
    dimensions = len(next(iter(points.values())))

    def point(item: _Reader, key: str) -> str:
        name = item.text(key)
        if name not in points:
            raise DescriptionError(item.key(key), f"no point {name!r} (points: {', '.join(points)})")
        return name

    def point_list(key: str) -> tuple[str, ...]:
        names = reader.names(key, required=False)
        for i, name in enumerate(names):
            if name not in points:
                raise DescriptionError(f"{reader.key(key)}[{i}]", f"no point {name!r} (points: {', '.join(points)})")
        return names

    return Geometry(
        points=points,
        links=tuple(Link(item.name("name"), point(item, "from"), point(item, "to"))
                    for item in reader.items("links", required=False)),
        bodies=point_list("bodies"),
        arrows=tuple(Arrow(item.name("name"), point(item, "at"), item.child("vector").pair(known, dimensions))
                     for item in reader.items("arrows", required=False)),
        trails=point_list("trails"),
        size=reader.formula("size", known),
        y_down=reader.flag("y_down"),
    )


class _Reader:
    """One JSON object (or list) of the description, with the key it was found at, so that
    every complaint says where."""

    def __init__(self, value, key: str = "description"):
        self.value, self.path = value, key

    def key(self, key: str | int) -> str:
        return f"{self.path}[{key}]" if isinstance(key, int) else f"{self.path}.{key}"

    def _get(self, key: str, kind, required: bool = True, default=None):
        if not isinstance(self.value, dict):
            raise DescriptionError(self.path, f"must be a JSON object, got {_short(self.value)}")
        if key not in self.value:
            if required:
                raise DescriptionError(self.key(key), "missing")
            return default
        value = self.value[key]
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise DescriptionError(self.key(key), f"must be {_KINDS[kind]}, got {_short(value)}")
        return value

    def text(self, key: str, default: str | None = None) -> str:
        return self._get(key, str, required=default is None, default=default)

    def name(self, key: str) -> str:
        value = self.text(key)
        if not value.isidentifier() or value.startswith("_"):
            raise DescriptionError(self.key(key), f"{value!r} is not a name (letters, digits, '_')")
        return value

    def model_name(self, key: str) -> str:
        """A model's name, as in its topic ``/<name>/state``: hyphens allowed (``my-crane``)."""
        value = self.text(key)
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_-]*", value):
            raise DescriptionError(self.key(key), f"{value!r} is not a model name (letters, digits, '_', '-')")
        return value

    def number(self, key: str) -> float:
        return float(self._get(key, (int, float)))

    def flag(self, key: str) -> bool:
        return self._get(key, bool, required=False, default=False)

    def choice(self, key: str, allowed: Sequence[str]) -> str:
        value = self.text(key)
        if value not in allowed:
            raise DescriptionError(self.key(key), f"{value!r} is not one of {', '.join(allowed)}")
        return value

    def child(self, key: str) -> _Reader:
        return _Reader(self._get(key, (dict, list)), self.key(key))

    def items(self, key: str, required: bool = True) -> list[_Reader]:
        values = self._get(key, list, required=required, default=[])
        return [_Reader(value, f"{self.key(key)}[{i}]") for i, value in enumerate(values)]

    def names(self, key: str, required: bool = True) -> tuple[str, ...]:
        return tuple(item.value if isinstance(item.value, str) and item.value.isidentifier()
                     else _raise(item.path, f"must be a name, got {_short(item.value)}")
                     for item in self.items(key, required))

    def mapping(self, key: str) -> dict[str, str]:
        values = self._get(key, dict, required=False, default={})
        for name, value in values.items():
            if not isinstance(value, str):
                raise DescriptionError(f"{self.key(key)}.{name}", f"must be a string, got {_short(value)}")
        return dict(values)

    def entries(self) -> list[tuple[str, _Reader]]:
        if not isinstance(self.value, dict):
            raise DescriptionError(self.path, f"must be a JSON object, got {_short(self.value)}")
        return [(name if name.isidentifier() else _raise(self.path, f"{name!r} is not a name"),
                 _Reader(value, f"{self.path}.{name}")) for name, value in self.value.items()]

    def formula(self, key: str, known: Collection[str]) -> Expression:
        return _parse(self.text(key), known, self.key(key))

    def pair(self, known: Collection[str], dimensions: int | None = None) -> tuple[Expression, ...]:
        """[x, y] or [x, y, z] formulas; ``dimensions``: as many as the geometry's first point has."""
        allowed = (2, 3) if dimensions is None else (dimensions,)
        if not (isinstance(self.value, list) and len(self.value) in allowed):
            want = " or ".join({2: "[x, y], two formulas", 3: "[x, y, z], three formulas"}[n] for n in allowed)
            raise DescriptionError(self.path, f"must be {want} (as every point of the geometry); "
                                              f"got {_short(self.value)}")
        return tuple(_parse(text, known, f"{self.path}[{i}]") for i, text in enumerate(self.value))


def _parse(text, known: Collection[str], key: str) -> Expression:
    try:
        return parse(text, known)
    except ExpressionError as error:
        raise DescriptionError(key, str(error)) from None


def _raise(key: str, what: str):
    raise DescriptionError(key, what)


def _short(value) -> str:
    text = json.dumps(value) if not isinstance(value, str) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_KINDS = {str: "a string", bool: "true or false", list: "a list", dict: "an object", (int, float): "a number",
          (dict, list): "an object or a list"}


__all__ = ["Description", "DescriptionError", "describe", "Geometry", "Residual", "Extra", "Reaction", "Parameter",
           "Reference", "Link", "Arrow", "SCHEMA"]
