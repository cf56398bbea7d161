"""Recordings -> one Rerun recording (``.rrd``): the scene, the time series and each run's
metadata, with a default blueprint, so that several runs overlay and drift shows side by side.

    analyze replay recordings/study/*.mcap --rrd study.rrd     then: rerun study.rrd

What is drawn comes from each recording's model description (its ``geometry``): no model is
known here by name. Entity tree (``<run>`` is a short unique name per run, e.g. the
formulation; ``<name>`` the geometry's names)::

    /scene/<run>/points/<name>    the fixed points (supports, pivots): static
    /scene/<run>/links/<name>     segments between two points
    /scene/<run>/bodies/<name>    points drawn as masses
    /scene/<run>/arrows/<name>    reactions and forces, at a point, scaled by the mechanism's size
    /scene/<run>/trails/<name>    the path of a point up to the time cursor
    /plots/<quantity>/<run>       one time-series view per residual, reaction and extra, one series per run
    /metadata/<run>               the run's metadata record, as a markdown table

Everything that changes with time is sent with ``send_columns`` on the ``sim_time``
duration timeline, a block of samples per call (never one ``log`` per row); style (colours,
radii, series names) is logged once, statically. The live stream of ``simulate ... --rerun``
(``simulate/live.py``) draws the same way through the public ``new_stream``, ``RunStream``
(one run, block by block as it is computed) and ``check_rrd_path``.

A scene view per mechanism (``mechanism_key``): a planar model is drawn with the 2D
archetypes in a 2D view, a spatial one (points of three formulas, z up) with Points3D,
LineStrips3D and Arrows3D in a 3D view; runs of one mechanism share a view, 3D if any is
spatial (the planar ones at z = 0). The geometry is evaluated by ``analyze.geometry``, the
reader the Foxglove scene uses too. Rerun's 2D view draws y downwards: a model whose y axis
points up (``y_down`` false) is drawn with y negated, so that its picture is not mirrored.
"""

from __future__ import annotations

import os
import re
import threading
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from analyze.description import Description
from analyze.locked_files import LockedTemporary, remove_stale_temporaries
from analyze.recordings import Recording
from analyze.geometry import OVERVIEW_SAMPLES, arrow_scale, extent, mechanism_size, positions, typical_force, world

APPLICATION_ID = "driftlab"
TIMELINE = "sim_time"
# Samples per send_columns call. Rerun's store keeps chunks of a few thousand rows anyway;
# smaller line-strip chunks keep `rerun rrd verify` fast (its cost per chunk grows with the
# square of the chunk's rows for line strips), larger ones cost Python overhead per call.
BLOCK_ROWS = 1024
# A fixed palette (Tableau 10): run i of a replay gets colour i, whatever the runs are.
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))
MARGIN_FRACTION = 0.6  # the scene's margin around every drawn point, in mechanism sizes (room for arrows)
# A long run's size, typical force and extent come from an even spread of at most this many
# of its samples (``load(path, most=...)``): they set the drawing's scales and frame, and a
# spread this dense misses no excursion that the frame's margin does not cover.
PREVIEW_SAMPLES = 2 * OVERVIEW_SAMPLES
UI = rr.Radius.ui_points
FLUSH_TIMEOUT_S = 60.0  # for Rerun to hand over the last bytes once everything is sent
PIPE_CHUNK = 1 << 20


class ReplayError(ValueError):
    """Bad replay input (an unusable output path), or an output that could not be written
    (a full disk); the message says which."""


def run_names(recordings: Sequence[Recording]) -> list[str]:
    """A short, unique, entity-path-safe name per run: the formulation if that tells the runs
    apart, else formulation, method and rtol, else the file name."""
    for name_of in (lambda r: r.formulation or r.model,
                    lambda r: f"{r.formulation}_{r.metadata.get('method', '')}_rtol{_rtol(r)}",
                    lambda r: r.path.stem):
        names = [safe_name(name_of(r)) for r in recordings]
        if len(set(names)) == len(names):
            return names
    return [f"{name}_{i}" for i, name in enumerate(names)]


def color(index: int) -> tuple[int, int, int]:
    return PALETTE[index % len(PALETTE)]


def plotted(description: Description) -> tuple[str, ...]:
    """The time series of a model: its residuals, reactions and extras."""
    return (*(r.name for r in description.residuals), *(r.name for r in description.reactions),
            *(e.name for e in description.extras))


def scene_entities(description: Description) -> dict[str, bool]:
    """The scene's entities under ``/scene/<run>/``, each with whether it moves (False: a
    fixed point, logged once)."""
    geometry = description.geometry
    return {**{f"points/{p}": False for p in geometry.points if geometry.fixed(p)},
            **{f"links/{link.name}": True for link in geometry.links},
            **{f"bodies/{b}": True for b in geometry.bodies},
            **{f"arrows/{arrow.name}": True for arrow in geometry.arrows},
            **{f"trails/{t}": True for t in geometry.trails}}


def view_dimensions(descriptions: Iterable[Description]) -> int:
    """3 if any of the descriptions (runs of one mechanism, drawn in one view) is spatial, else 2."""
    return max(d.geometry.dimensions for d in descriptions)


def mechanism_key(description: Description) -> str:
    """What runs drawn in one scene view share: the description's ``mechanism``, else its name."""
    return description.mechanism or description.name


def _drawn(description: Description, formulas, columns: Mapping[str, np.ndarray], parameters: Mapping[str, float],
           size: int, dimensions: int) -> np.ndarray:
    """A point's (or a vector's) formulas over the columns as the view draws them: (size, 2)
    with y down (Rerun's 2D view), or (size, 3) with z up."""
    xyz = world(description, formulas, columns, parameters, size, dimensions)
    if dimensions == 2:
        xyz[:, 1] = -xyz[:, 1]
    return xyz


# each archetype in the plane and in space
_ARCHETYPES = {2: (rr.Points2D, rr.LineStrips2D, rr.Arrows2D), 3: (rr.Points3D, rr.LineStrips3D, rr.Arrows3D)}


def log_run_style(rec: rr.RecordingStream, description: Description, name: str, rgb,
                  parameters: Mapping[str, float], scale: float, metadata: Mapping[str, str], title: str,
                  dimensions: int | None = None) -> None:
    """The static part of a run: colours, radii, draw order, series names, the fixed points,
    the metadata document. ``dimensions``: of the view the run is drawn in (3 lifts a planar
    run into a spatial view; default: the description's own)."""
    scene, geometry = f"scene/{name}", description.geometry
    d = dimensions or geometry.dimensions
    points, strips, arrows = _ARCHETYPES[d]
    order = (lambda value: {"draw_order": value}) if d == 2 else (lambda value: {})  # noqa: E731 (2D only)
    faint = tuple(int(0.55 * c + 0.45 * 255) for c in rgb)
    for point in geometry.points:
        if geometry.fixed(point):
            rec.log(f"{scene}/points/{point}", points(_drawn(description, geometry.points[point], {}, parameters, 1, d),
                                                      colors=[(200, 200, 200)], radii=UI(4.0), **order(20)),
                    static=True)
    for link in geometry.links:
        rec.log(f"{scene}/links/{link.name}", strips.from_fields(colors=[rgb], radii=UI(2.0), **order(10)), static=True)
    for body in geometry.bodies:
        rec.log(f"{scene}/bodies/{body}", points.from_fields(colors=[rgb], radii=UI(7.0), **order(25)), static=True)
    for arrow in geometry.arrows:
        rec.log(f"{scene}/arrows/{arrow.name}", arrows.from_fields(colors=[(230, 60, 60)], radii=UI(1.5), **order(30)),
                static=True)
    for trail in geometry.trails:
        rec.log(f"{scene}/trails/{trail}", strips.from_fields(colors=[faint], radii=UI(1.0), **order(5)), static=True)
    for quantity in plotted(description):
        rec.log(f"plots/{quantity}/{name}", rr.SeriesLines(colors=[rgb], names=name, widths=1.5), static=True)
    rows = "\n".join(f"| `{key}` | {value} |" for key, value in metadata.items())
    rec.log(f"metadata/{name}", rr.TextDocument(
        f"# {name}\n\n{title}\n\n{description.name}: {description.summary}\n\n"
        f"Arrows: a force of 1 is drawn {scale:.3g} long.\n\n| key | value |\n|---|---|\n{rows}\n",
        media_type=rr.MediaType.MARKDOWN), static=True)


def send_block(rec: rr.RecordingStream, description: Description, name: str, data: Mapping[str, np.ndarray],
               parameters: Mapping[str, float], scale: float,
               previous: Mapping[str, np.ndarray] | None = None, dimensions: int | None = None) -> dict[str, np.ndarray]:
    """Send one block of samples of a run (``data``: column -> array, ``t`` included) with one
    ``send_columns`` per entity. ``previous`` holds each trail's last position in the block
    before (its first segment starts there); returns this block's. ``dimensions``: as for
    ``log_run_style``."""
    col = {key: np.asarray(value, dtype=float) for key, value in data.items()}
    t = col["t"]
    if len(t) == 0:
        return dict(previous or {})
    n, geometry = len(t), description.geometry
    d = dimensions or geometry.dimensions
    points, _, arrows = _ARCHETYPES[d]
    index = [rr.TimeColumn(TIMELINE, duration=t)]
    at = positions(description, col, parameters, n, d)
    if d == 2:  # Rerun's 2D view draws y downwards
        at = {point: xy * [1.0, -1.0] for point, xy in at.items()}
    scene = {f"links/{link.name}": segments(at[link.start], at[link.end]) for link in geometry.links}
    scene |= {f"bodies/{body}": points.columns(positions=at[body]) for body in geometry.bodies}
    scene |= {f"arrows/{arrow.name}": arrows.columns(
        origins=at[arrow.at], vectors=scale * _drawn(description, arrow.vector, col, parameters, n, d))
        for arrow in geometry.arrows}
    last = {}
    for trail in geometry.trails:
        xy = at[trail]
        start = np.vstack([xy[:1] if not previous or trail not in previous else previous[trail][None], xy[:-1]])
        scene[f"trails/{trail}"] = segments(start, xy)
        last[trail] = xy[-1]
    for path, columns in scene.items():
        rec.send_columns(f"scene/{name}/{path}", indexes=index, columns=columns)
    for quantity in plotted(description):
        rec.send_columns(f"plots/{quantity}/{name}", indexes=index, columns=rr.Scalars.columns(scalars=col[quantity]))
    return last


# list<fixed_size_list<float32>[d]>, as Rerun's public API builds it (not its private _ARROW_DATATYPE)
_STRIPS = {2: (rr.components.LineStrip2DBatch, rr.LineStrips2D.descriptor_strips()),
           3: (rr.components.LineStrip3DBatch, rr.LineStrips3D.descriptor_strips())}
_STRIP_TYPES = {d: batch([[[0.0] * d, [1.0] * d]]).as_arrow_array().type for d, (batch, _) in _STRIPS.items()}


def segments(start: np.ndarray, end: np.ndarray) -> list[rr.ComponentColumn]:
    """A LineStrips2D (or, for 3 columns, LineStrips3D) column of one segment per row, ``start[i]
    -> end[i]``. The arrow array is built with numpy: ``LineStrips2D.columns`` converts strip by
    strip in Python, which is most of a replay's time otherwise."""
    d = start.shape[1]
    (batch, descriptor), strip_type = _STRIPS[d], _STRIP_TYPES[d]
    points = pa.FixedSizeListArray.from_arrays(np.stack([start, end], axis=1).astype(np.float32).reshape(-1),
                                               type=strip_type.value_type)
    strips = pa.ListArray.from_arrays(np.arange(0, 2 * len(start) + 1, 2, dtype=np.int32), points, type=strip_type)
    return [rr.ComponentColumn(descriptor, batch(strips))]


def blueprint(runs: Sequence[tuple[Description, str]],
              bounds: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
              *, play_state: str | None = None) -> rrb.Blueprint:
    """The default layout for ``runs`` ((description, name) pairs): per mechanism (``mechanism_key``)
    a scene with every run overlaid, 2D for planar runs, 3D (z up) where any is spatial, framing
    ``bounds[key]`` = (low, high) corners if given; the metadata as tabs below; on the right
    one time-series view per quantity."""
    groups = {}
    for description, name in runs:
        groups.setdefault(mechanism_key(description), []).append((description, name))
    bounds = bounds or {}
    to_cursor = rrb.VisibleTimeRanges(timeline=TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                      end=rrb.TimeRangeBoundary.cursor_relative())
    scenes = []
    for key, members in groups.items():
        contents = [f"/scene/{name}/**" for _, name in members]
        overrides = {f"/scene/{name}/trails/{trail}": [to_cursor] for d, name in members for trail in d.geometry.trails}
        frame = bounds.get(key)
        if view_dimensions(d for d, _ in members) == 2:
            scenes.append(rrb.Spatial2DView(
                origin="/scene", name=f"{key} scene", contents=contents, overrides=overrides,
                visual_bounds=None if frame is None else rrb.VisualBounds2D(
                    x_range=(frame[0][0], frame[1][0]), y_range=(frame[0][1], frame[1][1]))))
        else:
            scenes.append(rrb.Spatial3DView(origin="/scene", name=f"{key} scene", contents=contents,
                                            overrides=overrides, eye_controls=_eye(frame)))
    quantities = dict.fromkeys(q for description, _ in runs for q in plotted(description))
    plots = [rrb.TimeSeriesView(origin=f"/plots/{quantity}", name=quantity,
                                plot_legend=rrb.PlotLegend(corner="LeftTop", visible=True))
             for quantity in quantities]
    documents = rrb.Tabs(*[rrb.TextDocumentView(origin=f"/metadata/{name}", name=name) for _, name in runs])
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*scenes, documents, row_shares=[3] * len(scenes) + [1]),
                       rrb.Vertical(*plots), column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state=play_state))


def _eye(frame) -> rrb.EyeControls3D:
    """A 3D view's eye, z up: looking at the middle of ``frame`` (low, high corners) from the
    front, a little to the side and above, far enough to see all of it."""
    if frame is None:
        return rrb.EyeControls3D(eye_up=[0.0, 0.0, 1.0])
    low, high = np.asarray(frame[0], dtype=float), np.asarray(frame[1], dtype=float)
    middle, radius = (low + high) / 2, max(float(np.linalg.norm(high - low)) / 2, 1e-9)
    return rrb.EyeControls3D(position=(middle + radius * np.array([0.9, -2.2, 1.0])).tolist(),
                             look_target=middle.tolist(), eye_up=[0.0, 0.0, 1.0])


def scene_bounds(size: float, extents) -> tuple[np.ndarray, np.ndarray]:
    """What a scene frames: every run's ``extent`` (low, high corners, one dimension count), with
    a margin of MARGIN_FRACTION of the mechanism's ``size``."""
    margin = MARGIN_FRACTION * size
    return (np.min([low for low, _ in extents], axis=0) - margin, np.max([high for _, high in extents], axis=0) + margin)


def new_stream() -> rr.RecordingStream:
    """A Rerun recording stream of driftlab's (its application id), neither the default nor
    the thread's: a replay's or a live run's, with sinks of the caller's choosing."""
    return rr.RecordingStream(APPLICATION_ID, make_default=False, make_thread_default=False)


class RunStream:
    """One run sent to ``rec`` block by block as its samples come, drawn as a replay draws it
    (the live stream of ``simulate ... --rerun``, ``simulate/live.py``): the blueprint at once,
    the viewer's time cursor following the newest sample; the run's style and its arrow scale
    with the first block (set by that block's forces, then kept: a later block cannot rescale
    what was sent); each block with ``send_columns``."""

    def __init__(self, rec: rr.RecordingStream, description: Description, label: str,
                 parameters: Mapping[str, float], metadata: Mapping[str, str] | None = None):
        self.rec, self.description, self.label = rec, description, label
        self.name = safe_name(label)  # its entity paths: /scene/<name>/..., /plots/<quantity>/<name>
        self.parameters, self.metadata = dict(parameters), dict(metadata or {})
        self._scale: float | None = None
        self._previous: dict[str, np.ndarray] | None = None
        rec.send_blueprint(blueprint([(description, self.name)], play_state="following"))

    def send(self, data: Mapping[str, np.ndarray]) -> None:
        """Send a block of samples (``data``: column -> array, ``t`` included), in pieces of
        ``BLOCK_ROWS``."""
        n = len(data["t"])
        if not n:
            return
        if self._scale is None:
            self._scale = arrow_scale(mechanism_size(self.description, self.parameters, data),
                                      typical_force(self.description, self.parameters, data))
            log_run_style(self.rec, self.description, self.name, color(0), self.parameters, self._scale,
                          self.metadata, f"{self.label} (live)")
        for start in range(0, n, BLOCK_ROWS):
            self._previous = send_block(self.rec, self.description, self.name,
                                        {key: value[start:start + BLOCK_ROWS] for key, value in data.items()},
                                        self.parameters, self._scale, self._previous)


def send_recordings(rec: rr.RecordingStream, recordings: Iterable[Recording]) -> int:
    """Send every run of ``recordings`` to ``rec``, blueprint included; returns the number of
    samples. ``recordings`` is iterated twice: first for what the blueprint and the arrows
    need of every run (``_overview``), then to send them. With ``load_each(paths,
    most=PREVIEW_SAMPLES)`` memory holds one run's preview at a time, and the samples of a
    long run are read from its file a chunk at a time as they are sent."""
    names, scales, bounds, runs, dimensions = _overview(recordings)
    rec.send_blueprint(blueprint(runs, bounds))
    samples, i = 0, 0
    for recording in recordings:  # (zip and enumerate would keep the run before alive while the next is read)
        key = mechanism_key(recording.description)
        samples += _send_run(rec, recording, names[i], color(i), scales[key], dimensions[key])
        i += 1
        del recording
    return samples


def _columns(recording: Recording) -> dict[str, np.ndarray]:
    return {key: recording.data[key].to_numpy(dtype=float) for key in recording.data.columns}


def _send_run(rec: rr.RecordingStream, recording: Recording, name: str, rgb, scale: float, dimensions: int) -> int:
    """Send every sample of ``recording`` (a preview's are read from its file again, block by block)."""
    description = recording.description
    log_run_style(rec, description, name, rgb, recording.parameters, scale, recording.metadata,
                  f"`{recording.path}`: {recording.label}, status {recording.status or '?'}", dimensions)
    previous, samples = None, 0
    for block in recording.blocks(BLOCK_ROWS):
        previous = send_block(rec, description, name, block, recording.parameters, scale, previous, dimensions)
        samples += len(block["t"])
    return samples


def _overview(recordings: Iterable[Recording]):
    """Names, and per mechanism (``mechanism_key``) the arrow scale, scene bounds and view
    dimensions, and the (description, name) pairs of the runs, from one pass that keeps none
    of their samples."""
    seen = []  # per run: the recording without its samples, its size, its typical force, its extent
    for recording in recordings:
        description, columns = recording.description, _columns(recording)
        seen.append((replace(recording, data=recording.data.iloc[:0]),
                     mechanism_size(description, recording.parameters, columns),
                     typical_force(description, recording.parameters, columns),
                     extent(description, recording.parameters, columns, dimensions=3)))
        del recording, columns  # before the next file is read
    if not seen:
        raise ReplayError("no recording to replay")
    names = run_names([r for r, *_ in seen])
    keys = dict.fromkeys(mechanism_key(r.description) for r, *_ in seen)
    ours = {key: [run for run in seen if mechanism_key(run[0].description) == key] for key in keys}
    dimensions = {key: view_dimensions(r.description for r, *_ in runs) for key, runs in ours.items()}
    size = {key: max(s for _, s, _, _ in runs) for key, runs in ours.items()}
    scales = {key: arrow_scale(size[key], max(f for _, _, f, _ in runs)) for key, runs in ours.items()}
    bounds = {key: _flat_or_not(scene_bounds(size[key], [e for *_, e in runs]), dimensions[key])
              for key, runs in ours.items()}
    return names, scales, bounds, [(r.description, name) for (r, *_), name in zip(seen, names)], dimensions


def _flat_or_not(bounds: tuple[np.ndarray, np.ndarray], dimensions: int) -> tuple[np.ndarray, np.ndarray]:
    """A 3D extent's corners as the view frames them: (x, y) drawn with y down in 2D."""
    low, high = bounds
    if dimensions == 3:
        return low, high
    return np.array([low[0], -high[1]]), np.array([high[0], -low[1]])


def write_rrd(recordings: Iterable[Recording], path: str | Path) -> int:
    """Write the replay of ``recordings`` (a list, or ``load_each(...)``: see
    ``send_recordings``) to ``path`` (``.rrd``), under a temporary name beside it and renamed
    when complete; returns the number of samples. A file that cannot be written (a full
    disk) raises ReplayError, and nothing is left at or beside ``path``."""
    path = Path(path)
    check_rrd_path(path)
    remove_stale_temporaries(path)  # what killed replays to this path left
    with LockedTemporary(path) as temporary:  # (discarded if anything below raises)
        rec = new_stream()
        sink = _PipeToFile(temporary.file)
        try:
            rec.save(sink.path)
        finally:
            sink.opened()
        try:
            samples = send_recordings(rec, recordings)
            rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as error:  # (Rerun's "Flush timed out")
            raise ReplayError(f"cannot write {path}: {' '.join(str(error).split())}") from None
        finally:
            rec.disconnect()  # closes the sink's end of the pipe: the copy reaches its end
            sink.join(FLUSH_TIMEOUT_S)
        try:
            if sink.is_alive():
                raise OSError(f"Rerun's file sink did not close within {FLUSH_TIMEOUT_S:g} s")
            if sink.error is not None:
                raise sink.error
            temporary.commit()
        except OSError as error:
            raise ReplayError(f"cannot write {path}: {error.strerror or error}") from None
    return samples


class _PipeToFile(threading.Thread):
    """Rerun's file sink writes into a pipe (``path``), and this thread copies the pipe to
    ``file``. Rerun's sink thus never meets a write error itself: on a full disk it logs
    it over several lines, and its flush() and disconnect() can then wait for ever
    (rerun-sdk 0.41: 1 replay in 4 on a full tmpfs). Here the error is an OSError of ours;
    after one the rest is read and dropped, so the sink never blocks on a full pipe."""

    def __init__(self, file):
        super().__init__(daemon=True, name="rrd-writer")  # daemon: a stuck sink never holds up exit
        self.file, self.error = file, None
        self._read_end, self._write_end = os.pipe()
        self.path = f"/dev/fd/{self._write_end}"  # the write end, for Rerun to open by name
        self.start()

    def opened(self) -> None:
        """Rerun holds its own descriptor of the write end now: ours goes, so that the
        pipe ends when Rerun closes it."""
        os.close(self._write_end)

    def run(self) -> None:
        try:
            while chunk := os.read(self._read_end, PIPE_CHUNK):
                if self.error is None:
                    try:
                        self.file.write(chunk)
                    except OSError as error:
                        self.error = error
        finally:
            os.close(self._read_end)


def check_rrd_path(path: Path) -> None:
    """Raise ``ReplayError`` (one line, naming it) unless ``path`` can be a .rrd written here:
    its suffix, not a folder, in a writable folder that exists."""
    if path.suffix != ".rrd":
        raise ReplayError(f"output path {str(path)!r} must end in .rrd")
    if path.is_dir():
        raise ReplayError(f"output path {str(path)!r} is a directory")
    if not path.parent.is_dir():
        raise ReplayError(f"output folder {str(path.parent)!r} does not exist")
    if not os.access(path.parent, os.W_OK):
        raise ReplayError(f"output folder {str(path.parent)!r} is not writable")


def _rtol(recording: Recording) -> str:
    try:
        return f"{float(recording.metadata.get('rtol', '')):.0e}"
    except ValueError:
        return recording.metadata.get("rtol", "")


def safe_name(name: str) -> str:
    """``name`` as one segment of an entity path (letters, digits, ``_.-``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "run"


__all__ = ["write_rrd", "send_recordings", "new_stream", "RunStream", "check_rrd_path", "send_block",
           "log_run_style", "blueprint", "run_names", "plotted", "scene_entities", "mechanism_size", "typical_force",
           "arrow_scale", "safe_name", "ReplayError", "TIMELINE", "PREVIEW_SAMPLES", "mechanism_key",
           "view_dimensions"]
