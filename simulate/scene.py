"""A run's motion as ``foxglove.SceneUpdate`` messages on ``/<model>/scene`` (``--scene``), so
that Foxglove's 3D panel plays it beside the state topic's plots (docs/foxglove.md).

Everything drawn comes from the model's described geometry (docs/model-description.md),
read and evaluated with the recording's own formulas by ``analyze.geometry`` (the reader
``analyze replay`` uses): nothing here knows a model by name. Each message holds one entity per drawn thing, replaced by the next message
(same ids): ``links/<link>`` (a line), ``bodies/<point>`` (a sphere), ``fixed/<point>`` (a
small sphere for a point that never moves, such as a pivot), ``arrows/<arrow>`` (an arrow)
and ``trails/<point>`` (the point's path from the start up to now).

A planar mechanism's plane is the 3D scene's x-y plane (z = 0), with y flipped for a y-down
model so that "down" is down in Foxglove's top-down view; a spatial one (points of three
formulas) is drawn as described, z up, its arrows turned in space. Arrows are in force units in the
description: a typical force (the 95th percentile of every arrow's magnitude over the run)
is drawn ARROW_FRACTION of the geometry's ``size`` long, so the scale is known only once the
run is done; the sampled states are kept (at most MAX_MESSAGES rows) and the messages are
written when the recording is finished.

Cost is bounded: at most RATE messages per simulated second (the first sample in each
1/RATE s slot, and the last sample), at most MAX_MESSAGES in all (a longer run is drawn at a
coarser rate), and a trail of at most TRAIL_POINTS + 1 points (evenly strided over the path
so far), so a 10^6-sample run writes at most MAX_MESSAGES small messages.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from analyze import geometry as drawing
from analyze.description import DescriptionError, describe
from simulate.errors import UsageError

RATE = 30.0  # scene messages per simulated second, at most: a smooth playback, not every step
MAX_MESSAGES = 10_000
TRAIL_POINTS = 120
FRAME = "world"
BODY_DIAMETER, FIXED_DIAMETER = 0.12, 0.06  # of the mechanism's size
SHAFT_DIAMETER, HEAD_DIAMETER, HEAD_LENGTH = 0.02, 0.06, 0.12  # of the size; a head is at most 30% of an arrow
COLORS = {kind: Color(r=r, g=g, b=b, a=a) for kind, (r, g, b, a) in {
    "links": (0.12, 0.47, 0.71, 1.0), "bodies": (0.12, 0.47, 0.71, 1.0), "fixed": (0.6, 0.6, 0.6, 1.0),
    "arrows": (0.9, 0.24, 0.24, 1.0), "trails": (0.56, 0.73, 0.85, 0.8)}.items()}
LINE_PIXELS = {"links": 3.0, "trails": 1.5}


def topic(model_name: str) -> str:
    return f"/{model_name}/scene"


class SceneGeometry:
    """A model description's ``geometry``, read by ``analyze.description`` against the recorded
    fields, and evaluated over columns of samples by ``analyze.geometry`` (the replay's own
    reader), in the scene's frame: x, y (and z) with up up."""

    def __init__(self, description: Mapping | None, fields: Sequence[str], parameters: Mapping[str, float]):
        model = (description or {}).get("name", "this model")
        if not (description or {}).get("geometry"):
            raise UsageError(f"--scene needs the model's described geometry, which {model} does not have")
        try:
            self.description = describe(description, fields)
        except DescriptionError as error:
            raise UsageError(f"the geometry of {model} cannot be drawn: {error}") from None
        geometry = self.description.geometry
        self.parameters = {p.name: p.default for p in self.description.parameters} | dict(parameters)
        self.links = [(link.name, link.start, link.end) for link in geometry.links]
        self.bodies = list(geometry.bodies)
        self.arrows = [(arrow.name, arrow.at) for arrow in geometry.arrows]
        self.trails = list(geometry.trails)
        # points that never move (a pivot): drawn small, unless they are drawn as bodies already
        self.fixed = [name for name in geometry.points if geometry.fixed(name) and name not in self.bodies]

    def positions(self, columns: Mapping[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
        return drawing.positions(self.description, columns, self.parameters, n, dimensions=3)

    def vectors(self, columns: Mapping[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
        return drawing.vectors(self.description, columns, self.parameters, n, dimensions=3)

    def mechanism_size(self, columns: Mapping[str, np.ndarray]) -> float:
        return drawing.mechanism_size(self.description, self.parameters, columns)

    def arrow_scale(self, columns: Mapping[str, np.ndarray], size: float) -> float:
        """Length drawn per unit of force, as ``analyze replay`` draws it."""
        return drawing.arrow_scale(size, drawing.typical_force(self.description, self.parameters, columns))


class Decimator:
    """Picks the scene's samples from the run's blocks of rows as they come: the first sample
    of each ``interval``-long slot of simulated time, and (``last``) the run's last sample.
    Without a ``duration`` (a loop of the user's, ``simulate.open_recording``), the interval
    starts at 1/RATE and doubles whenever more than MAX_MESSAGES are kept: the first kept
    sample of each doubled slot is the first sample of that slot, so the result is the one
    the final interval would have picked."""

    def __init__(self, duration: float | None):
        self.interval = 1.0 / RATE if duration is None else max(1.0 / RATE, duration / MAX_MESSAGES)
        self.adapts = duration is None
        self.kept: list[np.ndarray] = []
        self._count = 0
        self._slot = -math.inf
        self._last: np.ndarray | None = None

    def take(self, rows: np.ndarray) -> None:
        if not len(rows):
            return
        slots = np.floor(rows[:, 0] / self.interval)
        new = np.diff(np.concatenate(([self._slot], slots))) > 0
        if new.any():
            self.kept.append(rows[new].copy())
            self._count += int(new.sum())
        self._slot = max(self._slot, float(slots[-1]))
        self._last = rows[-1].copy()
        while self.adapts and self._count > MAX_MESSAGES:
            self.interval *= 2
            kept = np.concatenate(self.kept)
            slots = np.floor(kept[:, 0] / self.interval)
            self.kept = [kept[np.diff(np.concatenate(([-math.inf], slots))) > 0]]
            self._count = len(self.kept[0])
            self._slot = float(slots[-1])

    def rows(self) -> np.ndarray:
        """Every kept sample, the run's last one included, in time order."""
        kept = list(self.kept)
        if self._last is not None and not (kept and kept[-1][-1, 0] == self._last[0]):
            kept.append(self._last[None])
        return np.concatenate(kept) if kept else np.empty((0, 0))


class SceneStream:
    """A run's scene: ``take`` sees every block of rows, ``messages`` yields the
    ``(log_time_ns, SceneUpdate bytes)`` of the sampled ones once the run is done."""

    message_class = SceneUpdate

    def __init__(self, model_name: str, description: Mapping | None, fields: Sequence[str],
                 parameters: Mapping[str, float], duration: float | None):
        self.topic = topic(model_name)
        self.fields = tuple(fields)
        self.geometry = SceneGeometry(description, fields, parameters)
        self.decimator = Decimator(duration)

    def take(self, rows: np.ndarray) -> None:
        self.decimator.take(rows)

    def messages(self) -> Iterator[tuple[int, bytes]]:
        rows = self.decimator.rows()
        n = len(rows)
        if not n:
            return
        columns = {name: rows[:, i] for i, name in enumerate(self.fields)}
        geometry = self.geometry
        points = geometry.positions(columns, n)
        vectors = geometry.vectors(columns, n)
        size = geometry.mechanism_size(columns)
        scale = geometry.arrow_scale(columns, size)
        scale_note = [KeyValuePair(key="scale", value=f"1 unit of force is drawn {scale:.4g} long")]
        trails = {name: _Trail(points[name]) for name in geometry.trails}
        log_times = np.rint(rows[:, 0] * 1e9).astype(np.int64).tolist()
        for i, log_time in enumerate(log_times):
            update = SceneUpdate()
            entity = lambda kind, name: _entity(update, kind, name, log_time)  # noqa: E731
            for name, start, end in geometry.links:
                _link(entity("links", name), points[start][i], points[end][i])
            for kind, names, diameter in (("bodies", geometry.bodies, BODY_DIAMETER),
                                          ("fixed", geometry.fixed, FIXED_DIAMETER)):
                for name in names:
                    sphere = entity(kind, name).spheres.add(color=COLORS[kind])
                    _place(sphere.pose, points[name][i])
                    sphere.size.x = sphere.size.y = sphere.size.z = diameter * size
            for name, at in geometry.arrows:
                arrow_entity = entity("arrows", name)
                arrow_entity.metadata.extend(scale_note)
                _arrow(arrow_entity, points[at][i], vectors[name][i] * scale, size)
            for name, trail in trails.items():
                trail.draw(entity("trails", name).lines.add(), i)
            yield log_time, update.SerializeToString()


class _Trail:
    """A point's path from the start up to sample ``i``, through every ``stride``-th sample
    (anchored at the first, so that drawn points stay put; at most TRAIL_POINTS of them) and
    the current one. The strided part is one LinePrimitive, grown as samples come and
    rebuilt when the stride grows; each message copies it (in C, not point by point)."""

    def __init__(self, points: np.ndarray):
        self.points = points  # drawn positions at every scene sample
        self.stride = 0
        self.line = LinePrimitive(type=LinePrimitive.LINE_STRIP, thickness=LINE_PIXELS["trails"],
                                  scale_invariant=True, color=COLORS["trails"])

    def draw(self, line: LinePrimitive, i: int) -> None:
        stride = -(-(i + 1) // TRAIL_POINTS)
        if stride != self.stride:
            self.stride = stride
            del self.line.points[:]
            for x, y, z in self.points[:i + 1:stride].tolist():
                self.line.points.add(x=x, y=y, z=z)
        elif i % stride == 0:
            self.line.points.append(_point(self.points[i]))
        line.CopyFrom(self.line)
        if i % stride:
            line.points.append(_point(self.points[i]))


def _entity(update: SceneUpdate, kind: str, name: str, log_time: int):
    entity = update.entities.add(id=f"{kind}/{name}", frame_id=FRAME)
    entity.timestamp.seconds, entity.timestamp.nanos = divmod(log_time, 1_000_000_000)  # log_time >= 0
    return entity


def _point(xyz) -> Point3:
    return Point3(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def _place(pose, xyz, direction=None) -> None:
    """A pose at ``xyz``, turned so that a primitive's x axis points along ``direction`` (a
    unit vector; None: not turned)."""
    pose.position.x, pose.position.y, pose.position.z = (float(c) for c in xyz)
    w, x, y, z = _turn_x_to(direction) if direction is not None else (1.0, 0.0, 0.0, 0.0)
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = w, x, y, z


def _turn_x_to(u) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of the shortest rotation taking the x axis to the unit
    vector ``u``: half-way between them, about their cross product (1 + u.x, 0, -u.z, u.y),
    normalized; about z by pi when u is -x."""
    w, x, y, z = 1.0 + float(u[0]), 0.0, -float(u[2]), float(u[1])
    norm = math.sqrt(w * w + y * y + z * z)
    if norm < 1e-12:
        return 0.0, 0.0, 0.0, 1.0
    return w / norm, x, y / norm, z / norm


def _link(entity, start, end) -> None:
    line = entity.lines.add(type=LinePrimitive.LINE_LIST, thickness=LINE_PIXELS["links"], scale_invariant=True,
                            color=COLORS["links"])
    line.points.extend([_point(start), _point(end)])


def _arrow(entity, at, drawn, size: float) -> None:
    """An arrow from ``at`` along ``drawn`` (already scaled to lengths); a zero force has length 0."""
    length = float(np.linalg.norm(drawn))
    length = length if math.isfinite(length) else 0.0
    head = min(0.3 * length, HEAD_LENGTH * size)
    arrow = entity.arrows.add(shaft_length=length - head, head_length=head, shaft_diameter=SHAFT_DIAMETER * size,
                              head_diameter=HEAD_DIAMETER * size, color=COLORS["arrows"])
    _place(arrow.pose, at, np.asarray(drawn, dtype=float) / length if length > 0 else None)


__all__ = ["SceneStream", "SceneGeometry", "Decimator", "topic", "RATE", "MAX_MESSAGES"]
