"""The public logging API: a run of any simulation loop (your own, MuJoCo's, Drake's) recorded
as the same MCAP file ``simulate`` writes, so that ``analyze`` reads it (docs/logging.md).

    >>> from simulate import Description, Simulator, open_recording
    >>> with open_recording("runs/mine.mcap", description, simulator=Simulator("my-loop")) as rec:
    ...     rec.append(t, q, v)                   # one sample; rec.append_block(T, Q, V) for many

The model is a ``Description`` (plain names, units and formulas, no sympy), a declared
``simulate.models.builder.Mechanism`` or a built-in model's name. Either way the file carries
the model description of docs/model-description.md, and the residual and extra channels are
computed here from its formulas with ``analyze.expressions``, the evaluator ``analyze``
recomputes them with. Samples are buffered and computed a block at a time, so ``append``
costs a few array writes. The file is written under a temporary name and renamed when the
block closes (``simulate/recording.py``): an exception inside the block leaves nothing at the
path, and the file it would have replaced as it was.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analyze.description import SCHEMA, DescriptionError, describe
from simulate.errors import UsageError

BLOCK_ROWS = 4096  # samples buffered before their residuals are computed and written
LEVELS = ("position", "velocity", "norm")


@dataclass(frozen=True)
class Simulator:
    """What made the run: recorded in its ``run`` metadata (the report tells runs apart by it)."""

    name: str
    version: str = ""
    integrator: str = ""
    timestep: float | None = None  # s; None for an adaptive integrator
    settings: Mapping[str, object] = field(default_factory=dict)  # e.g. {"solref": "0.02 1"}

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise UsageError(f"simulator name must be a non-empty string, got {self.name!r}")
        if self.timestep is not None and not (_is_number(self.timestep) and float(self.timestep) > 0):
            raise UsageError(f"simulator timestep must be a number > 0 (s), got {self.timestep!r}")
        for name in self.settings:
            if not isinstance(name, str) or not name.isidentifier():
                raise UsageError(f"simulator setting name {name!r}: must be a name (letters, digits, '_')")


@dataclass(frozen=True)
class Description:
    """A model described without sympy: the recorded fields' roles and units, residuals and
    extras as formulas of them (the syntax of ``analyze/expressions.py``), and how to draw it.

    ``parameters`` name -> (value, unit); ``coordinates``, ``velocities``, ``measured``,
    ``reactions`` name -> unit, in order (velocities may be fewer than coordinates);
    ``residuals`` (name, formula, unit, level[, scale]) recorded as ``<name>_residual``,
    level ``position``, ``velocity`` or ``norm``; ``extras`` (name, formula, unit[,
    conserved]); ``geometry`` points name -> 2 or 3 formulas, links (from, to) or (name, from,
    to), bodies, trails, arrows name -> (point, formulas), size, y_down. Checked when made:
    a mistake is a ``UsageError`` naming it."""

    name: str
    summary: str = ""
    mechanism: str | None = None  # runs of one mechanism (other simulators, other descriptions) share it
    parameters: Mapping[str, tuple[float, str]] = field(default_factory=dict)
    coordinates: Mapping[str, str] = field(default_factory=dict)
    velocities: Mapping[str, str] = field(default_factory=dict)
    measured: Mapping[str, str] = field(default_factory=dict)
    reactions: Mapping[str, str] = field(default_factory=dict)
    residuals: Sequence[tuple] = ()
    extras: Sequence[tuple] = ()
    geometry: Mapping | None = None

    def __post_init__(self):
        checked(self.as_dict())

    def as_dict(self) -> dict:
        """The model description a recording carries (docs/model-description.md)."""
        units = {}
        for role in ("coordinates", "velocities", "measured", "reactions"):
            mapping = getattr(self, role)
            if not isinstance(mapping, Mapping):
                raise UsageError(f"description {role}: must be a mapping name -> unit, got {mapping!r}")
            units |= {name: str(unit) for name, unit in mapping.items() if unit}
        parameters = []
        for name, value in self.parameters.items():
            if isinstance(value, (tuple, list)) and len(value) != 2:
                raise UsageError(f"description parameter {name!r}: must be (value, unit) or a value, got {value!r}")
            value, unit = value if isinstance(value, (tuple, list)) else (value, "")
            if not (_is_number(value) and math.isfinite(float(value))):
                raise UsageError(f"description parameter {name!r}: its value must be a finite number, got {value!r}")
            parameters.append({"name": name, "default": float(value)} | ({"unit": str(unit)} if unit else {}))
        residuals = []
        for i, item in enumerate(self.residuals):
            if not isinstance(item, (tuple, list)) or len(item) not in (4, 5):
                raise UsageError(f"description residuals[{i}]: must be (name, formula, unit, level[, scale]), "
                                 f"got {item!r}")
            name, formula, unit, level, *scale = item
            if level not in LEVELS:
                raise UsageError(f"description residual {name!r}: level {level!r} is not one of {', '.join(LEVELS)}")
            channel = residual_field(name)
            residuals.append({"name": channel, "expression": _formula(formula), "level": level,
                              "scale": _formula(scale[0]) if scale else "1"})
            if unit:
                units[channel] = str(unit)
        extras = []
        for i, item in enumerate(self.extras):
            if not isinstance(item, (tuple, list)) or len(item) not in (3, 4):
                raise UsageError(f"description extras[{i}]: must be (name, formula, unit[, conserved]), got {item!r}")
            name, formula, unit, *conserved = item
            extras.append({"name": name, "expression": _formula(formula)}
                          | ({"conserved": True} if conserved and conserved[0] else {}))
            if unit:
                units[name] = str(unit)
        description = {
            "schema": SCHEMA, "name": self.name, "summary": self.summary, "parameters": parameters,
            "coordinates": list(self.coordinates), "velocities": list(self.velocities),
            "reactions": [{"name": name} for name in self.reactions], "residuals": residuals, "extras": extras,
            "units": units, "geometry": _geometry(self.geometry),
        }
        if self.measured:
            description["measured"] = list(self.measured)
        if self.mechanism is not None:
            description["mechanism"] = self.mechanism
        return description

    @property
    def fields(self) -> tuple[str, ...]:
        """The recorded fields, in order: t, coordinates, velocities, reactions, measured, residuals, extras."""
        return fields_of(self.as_dict())


def residual_field(name: str) -> str:
    """The field a residual named ``name`` is recorded as: ``<name>_residual``."""
    return name if str(name).endswith("_residual") else f"{name}_residual"


def fields_of(description: Mapping) -> tuple[str, ...]:
    return ("t", *description.get("coordinates", ()), *description.get("velocities", ()),
            *(r["name"] for r in description.get("reactions", ())), *description.get("measured", ()),
            *(r["name"] for r in description.get("residuals", ())), *(e["name"] for e in description.get("extras", ())))


def checked(description: Mapping):
    """``analyze.description.describe`` of a description dict, its complaint a ``UsageError``."""
    try:
        return describe(json.loads(json.dumps(description)), fields_of(description))
    except (DescriptionError, TypeError, KeyError, AttributeError) as error:
        raise UsageError(f"invalid model description: {error}") from None


def _formula(value) -> str:
    """A formula as the description's text: a number is written as one."""
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise UsageError(f"a formula must be a string (or a number), got {value!r}")
    return value if isinstance(value, str) else repr(float(value))


def _geometry(geometry: Mapping | None) -> dict:
    if not isinstance(geometry, Mapping) or not geometry.get("points"):
        raise UsageError("description geometry: needs points to draw (name -> 2 or 3 formulas), "
                         f"got {geometry!r}")
    known = {"points", "links", "bodies", "trails", "arrows", "size", "y_down"}
    unknown = sorted(set(geometry) - known)
    if unknown:
        raise UsageError(f"description geometry: unknown key {', '.join(map(repr, unknown))} "
                         f"(known: {', '.join(sorted(known))})")
    links = []
    for link in geometry.get("links", ()):
        if not isinstance(link, (tuple, list)) or len(link) not in (2, 3):
            raise UsageError(f"description geometry link {link!r}: must be (from, to) or (name, from, to)")
        name, start, end = link if len(link) == 3 else (f"{link[0]}_{link[1]}", *link)
        links.append({"name": name, "from": start, "to": end})
    arrows = []
    for name, arrow in (geometry.get("arrows") or {}).items():
        if not isinstance(arrow, (tuple, list)) or len(arrow) != 2:
            raise UsageError(f"description geometry arrow {name!r}: must be (point, formulas), got {arrow!r}")
        arrows.append({"name": name, "at": arrow[0], "vector": _formulas_of(f"arrow {name!r}", arrow[1])})
    return {"points": {name: _formulas_of(f"point {name!r}", xyz) for name, xyz in geometry["points"].items()},
            "links": links, "bodies": list(geometry.get("bodies", ())), "trails": list(geometry.get("trails", ())),
            "arrows": arrows, "size": _formula(geometry.get("size", "1")), "y_down": bool(geometry.get("y_down", False))}


def _formulas_of(where: str, values) -> list[str]:
    if not isinstance(values, (tuple, list)):
        raise UsageError(f"description geometry {where}: must be 2 or 3 formulas (x, y[, z]), got {values!r}")
    return [_formula(e) for e in values]


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


class ClosesOnExit:
    """A recording as a ``with`` block: closed (written whole) when the block ends normally,
    aborted (nothing left at the path) when it ends by an exception."""

    def __enter__(self):
        return self

    def __exit__(self, kind, error, traceback) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()


class Recorder(ClosesOnExit):
    """An open recording (``open_recording``): ``append``, ``append_block``, ``fail``; closed
    by its ``with`` block (or ``close``). ``stats`` (steps, nfev, wall_time_s...) go to the run
    metadata as ``stats.<name>``, the cost the report shows; ``path`` is where the file is."""

    def __init__(self, path: Path, description: dict, parameters: dict[str, float], simulator: Simulator,
                 scene: bool = False, compression: str = "zstd"):
        from simulate.recording import McapRecorder  # mcap and protobuf: only to write

        self.description, self.simulator, self.parameters = description, simulator, parameters
        self.stats: dict[str, float] = {}
        self.status, self.reason = "ok", ""
        self.samples = 0
        self.fields = fields_of(description)
        self._first_row: np.ndarray | None = None
        self._last_t = 0.0  # the first sample's t is >= 0
        self._closed = False
        roles = {role: len(description.get(role, ())) for role in ("coordinates", "velocities", "reactions", "measured")}
        self._widths = roles
        self._names = {role: [item if isinstance(item, str) else item["name"] for item in description.get(role, ())]
                       for role in roles}
        self._inputs = ("t", *self.fields[1:1 + sum(roles.values())])
        self._formulas = _formulas(description, self._inputs)
        self._t = np.empty(BLOCK_ROWS)
        self._buffers = {role: np.empty((BLOCK_ROWS, width)) for role, width in roles.items()}
        self._filled = 0
        self._nq, self._nv, self._nr, self._nm = roles.values()  # append's checks, without a lookup
        self._q, self._v, self._r, self._m = self._buffers.values()
        record = {"description": json.dumps(description, sort_keys=True)} | _parameter_entries(parameters)
        drawing = None
        if scene:  # the Foxglove scene (docs/foxglove.md); the run's length is not known yet
            from simulate.scene import SceneStream

            drawing = SceneStream(description["name"], description, self.fields, parameters, None)
        self._recorder = McapRecorder(path, description["name"], self.fields, record, drawing, compression)
        self.path = path

    # -- samples -----------------------------------------------------------------------------

    def append(self, t, q, v, reactions=None, measured=None) -> None:
        """One sample: time ``t`` (s, not before the last one), coordinates ``q``, velocities
        ``v`` and, where the description has them, ``reactions`` and ``measured`` values."""
        # written out role by role, without a loop: this runs once per simulator step
        if self._closed:
            self._open()
        t = float(t)
        if not self._last_t <= t < math.inf:
            raise UsageError(f"append: t = {t!r} must be finite, >= 0 and not before the last sample's "
                             f"t = {self._last_t!r}")
        i = self._filled
        if len(q) != self._nq:
            self._wrong("coordinates", q)
        if len(v) != self._nv:
            self._wrong("velocities", v)
        if (len(reactions) != self._nr) if reactions is not None else self._nr:
            self._wrong("reactions", reactions)
        if (len(measured) != self._nm) if measured is not None else self._nm:
            self._wrong("measured", measured)
        self._t[i] = t
        self._q[i] = q
        self._v[i] = v
        if reactions is not None:
            self._r[i] = reactions
        if measured is not None:
            self._m[i] = measured
        self._last_t = t
        self._filled = i + 1
        if i + 1 == BLOCK_ROWS:
            self._flush()

    def _wrong(self, role: str, values) -> None:
        width = self._widths[role]
        given = "no" if values is None else len(values)
        raise UsageError(f"append: {given} {role} given, the description has {width} "
                         f"({', '.join(self._names[role]) or 'none'})")

    def append_block(self, T, Q, V, reactions=None, measured=None) -> None:
        """Many samples: ``T`` (n,) times, ``Q`` (n, coordinates), ``V`` (n, velocities), and
        ``reactions`` / ``measured`` (n, ...) where the description has them."""
        self._open()
        self._flush()
        T = np.asarray(T, dtype=float).reshape(-1)
        n = len(T)
        blocks = {}
        for role, values in (("coordinates", Q), ("velocities", V), ("reactions", reactions), ("measured", measured)):
            width = self._widths[role]
            if values is None:
                if width:
                    raise UsageError(f"append_block: no {role} given, the description has {width}")
                values = np.empty((n, 0))
            values = np.asarray(values, dtype=float)
            if values.ndim == 1 and width == 1:
                values = values[:, None]
            if values.shape != (n, width):
                raise UsageError(f"append_block: {role} of shape {values.shape}, must be ({n}, {width}) "
                                 f"(one row per time, {width} {role})")
            blocks[role] = values
        if n == 0:
            return
        bad = ~np.isfinite(T) | (T < 0) | (np.diff(T, prepend=self._last_t) < 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise UsageError(f"append_block: T[{i}] = {T[i]!r} must be finite, >= 0 and not before the sample "
                             "before it")
        self._write(T, [blocks[role] for role in self._widths])
        self._last_t = float(T[-1])

    def _append_checked(self, T: np.ndarray, inputs: list[np.ndarray]) -> None:
        """Samples whose times the caller has checked (finite, in order, not before the last):
        ``inputs`` the blocks of the input columns in field order, copied straight into the rows
        on the chunk thread (``MujocoRecorder``'s blocks, read from MuJoCo's memory in pieces,
        left alone until ``recording.BLOCKS_IN_FLIGHT`` more blocks are handed on)."""
        self._open()
        self._flush()
        if sum(values.shape[1] for values in inputs) != len(self._inputs) - 1 or any(len(v) != len(T) for v in inputs):
            raise RuntimeError(f"{[v.shape for v in inputs]}: not the description's {len(self._inputs) - 1} input columns")
        self._write(T, inputs, later=True)
        self._last_t = float(T[-1])

    def fail(self, reason: str) -> None:
        """Mark the run failed (it diverged, the simulator gave up), with ``reason``: the file is
        still written, with status ``failed``, as ``simulate`` writes a failed run."""
        self.status, self.reason = "failed", str(reason)

    # -- closing -----------------------------------------------------------------------------

    def close(self) -> None:
        """Write the file whole: the buffered samples, the run metadata, then the rename."""
        if self._closed:
            return
        try:
            self._flush()
            final = self.path
            if self.status != "ok" and final.exists():  # a failed run never replaces a file
                final = final.with_name(f"{final.stem}.{self.status}{final.suffix}")
            self._recorder.finish(self._metadata(), final)
            self.path = final
        except OSError as error:
            self.abort()
            raise UsageError(f"cannot write {str(self.path)!r}: {error.strerror or error}") from None
        except BaseException:
            self.abort()
            raise
        self._closed = True

    def abort(self) -> None:
        """Leave nothing: the temporary file goes, whatever was at the path stays as it was."""
        if not self._closed:
            self._closed = True
            self._recorder.abort()

    def _open(self) -> None:
        if self._closed:
            raise UsageError(f"the recording {str(self.path)!r} is closed")

    def _flush(self) -> None:
        n, self._filled = self._filled, 0
        if n:
            self._write(self._t[:n], [self._buffers[role][:n] for role in self._widths])

    def _write(self, t: np.ndarray, inputs: list[np.ndarray], later: bool = False) -> None:
        """The rows of ``t`` and ``inputs`` with their formulas' columns, into the file; ``later``:
        assembled on the chunk thread (``McapRecorder.write_made``: the caller leaves ``t`` and
        ``inputs`` alone until ``BLOCKS_IN_FLIGHT`` more blocks are handed on)."""
        n = len(t)
        if self._first_row is None:  # (the initial state's inputs, for the run metadata)
            self._first_row = np.concatenate([t[:1], *(values[0] for values in inputs)])
        self.samples += n

        def rows() -> np.ndarray:
            rows = np.empty((n, len(self.fields)))
            rows[:, 0] = t
            column = 1
            for values in inputs:
                rows[:, column:column + values.shape[1]] = values
                column += values.shape[1]
            columns = {name: rows[:, i] for i, name in enumerate(self._inputs)} | self.parameters
            for name, expression in self._formulas:  # in field order: a formula may use those before it
                rows[:, column] = columns[name] = expression.evaluate(columns, size=n)
                column += 1
            return rows

        if later:
            self._recorder.write_made(rows)
        else:
            self._recorder.write(rows(), owned=True)  # made here for this block alone

    def _metadata(self) -> dict[str, str]:
        from simulate.run import package_versions

        sim = self.simulator
        meta = {"schema": "driftlab.run/1", "model": self.description["name"],
                # a simulator's runs are the report's rows, as driftlab's formulations are
                "formulation": sim.name, "simulator": sim.name, "simulator_version": sim.version,
                "method": sim.integrator, "backend": "", "rtol": "", "atol": "",
                "timestep": "" if sim.timestep is None else repr(float(sim.timestep)),
                "duration": repr(self._last_t) if self.samples else "", "sample_dt": "",
                "status": self.status, "reason": self.reason, "diagnosis": ""}
        meta |= _parameter_entries(self.parameters)
        if self._first_row is not None:
            n = 1 + self._widths["coordinates"] + self._widths["velocities"]
            meta |= {f"initial.{name}": repr(float(value)) for name, value in zip(self.fields[1:n], self._first_row[1:n])}
        if sim.timestep is not None:  # as a fixed-step formulation's --step, so that the report groups by it
            meta["option.step"] = repr(float(sim.timestep))
        meta |= {f"option.{name}": value if isinstance(value, str) else repr(value) for name, value in sim.settings.items()}
        meta |= {f"stats.{name}": repr(float(value)) for name, value in self.stats.items()}
        meta |= {f"version.{name}": version for name, version in package_versions().items()}
        if sim.version:
            meta[f"version.{sim.name}"] = sim.version
        return meta


def _formulas(description: Mapping, inputs: Sequence[str]) -> list:
    """(field, parsed formula) of every residual and extra, in field order; each may name the
    inputs, the parameters and the channels before it (they are computed in that order)."""
    from analyze.expressions import ExpressionError, parse

    known = {*inputs, *(p["name"] for p in description.get("parameters", ()))}  # a set: checked once per formula
    found = []
    for kind in ("residuals", "extras"):
        for item in description.get(kind, ()):
            try:
                found.append((item["name"], parse(item["expression"], known)))
            except ExpressionError as error:
                raise UsageError(f"the formula of {item['name']!r}: {error}") from None
            known.add(item["name"])
    return found


def _parameter_entries(parameters: Mapping[str, float]) -> dict[str, str]:
    return {f"parameter.{name}": repr(float(value)) for name, value in parameters.items()}


def open_recording(path, model, *, simulator: Simulator, overwrite: bool = False,
                   parameters: Mapping[str, float] | None = None, scene: bool = False,
                   compression: str = "zstd") -> Recorder:
    """Open ``path`` (``.mcap``) to record a run of ``model``: a ``Description``, a declared
    ``Mechanism`` or a built-in model's name, with ``parameters`` overriding its values.
    An existing file is replaced only with ``overwrite=True``; ``scene``: also the Foxglove
    scene channel ``/<model>/scene`` (as ``simulate --scene``); ``compression``: the chunks'
    (``"zstd"``, or ``"none"``: larger files, less CPU per sample). Use it as a context manager:
    leaving the block writes the file whole, an exception leaves nothing."""
    if not isinstance(simulator, Simulator):
        raise UsageError(f"simulator must be a simulate.Simulator, got {type(simulator).__name__}")
    from simulate.recording import COMPRESSIONS

    if compression not in COMPRESSIONS:
        raise UsageError(f"compression {compression!r}: must be one of {', '.join(map(repr, COMPRESSIONS))}")
    description = _description_of(model)
    checked(description)
    values = {p["name"]: p["default"] for p in description["parameters"]}
    for name, value in (parameters or {}).items():
        if name not in values:
            raise UsageError(f"unknown parameter {name!r} of {description['name']} (known: {', '.join(values) or 'none'})")
        if not (_is_number(value) and math.isfinite(float(value))):
            raise UsageError(f"parameter {name!r} must be a finite number, got {value!r}")
        values[name] = float(value)
    for p in description["parameters"]:
        if p.get("positive") and not values[p["name"]] > 0:
            raise UsageError(f"{p['name']} must be > 0, got {values[p['name']]!r}")
    from simulate.recording import check_writable

    path = Path(path)
    check_writable(path)
    if path.exists() and not overwrite:
        raise UsageError(f"{str(path)!r} exists: pass overwrite=True to replace it")
    return Recorder(path, description, values, simulator, scene, compression)


def _description_of(model) -> dict:
    if isinstance(model, Description):
        return model.as_dict()
    from simulate.models.builder import Mechanism, description

    if isinstance(model, Mechanism):
        return description(model)
    if isinstance(model, str):
        from simulate.models import get_model

        found = get_model(model)
        if found.description is None:
            raise UsageError(f"model {found.name!r} has no description to record it with")
        return dict(found.description)
    raise UsageError(f"model must be a simulate.Description, a Mechanism or a model's name, got {type(model).__name__}")


__all__ = ["Description", "Simulator", "Recorder", "open_recording", "residual_field"]
