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
radii, series names) is logged once, statically. The same functions serve the live stream of
``simulate ... --rerun`` (``simulate/live.py``), block by block as the run is computed.

Rerun's 2D view draws y downwards: a model whose y axis points up (``y_down`` false) is
drawn with y negated, so that its picture is not mirrored.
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
from analyze.recomputed import evaluate_columns

APPLICATION_ID = "driftlab"
TIMELINE = "sim_time"
# Samples per send_columns call. Rerun's store keeps chunks of a few thousand rows anyway;
# smaller line-strip chunks keep `rerun rrd verify` fast (its cost per chunk grows with the
# square of the chunk's rows for line strips), larger ones cost Python overhead per call.
BLOCK_ROWS = 1024
# A fixed palette (Tableau 10): run i of a replay gets colour i, whatever the runs are.
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))
ARROW_FRACTION = 0.5  # a typical force's arrow is this fraction of the mechanism's size long
MARGIN_FRACTION = 0.6  # the scene's margin around every drawn point, in mechanism sizes (room for arrows)
OVERVIEW_SAMPLES = 100_000  # samples at a time for a run's extent and typical force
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


def _xy(description: Description, pair, columns: Mapping[str, np.ndarray], parameters: Mapping[str, float],
        size: int) -> np.ndarray:
    """A point's (or a vector's) formulas over the columns, as drawn: (size, 2), y flipped
    for a y-up model."""
    x, y = (evaluate_columns(e, columns, parameters, size) for e in pair)
    return np.column_stack([x, y if description.geometry.y_down else -y])


def mechanism_size(description: Description, parameters: Mapping[str, float], data: Mapping[str, np.ndarray]) -> float:
    """The geometry's ``size`` (its median over ``data``), 1 where it is not a positive number."""
    formula, n = description.geometry.size, len(data["t"])
    if n == 0 and formula.names - parameters.keys():
        return 1.0
    size = float(np.median(np.abs(evaluate_columns(formula, data, parameters, max(n, 1)))))
    return size if np.isfinite(size) and size > 0 else 1.0


def typical_force(description: Description, parameters: Mapping[str, float], data: Mapping[str, np.ndarray]) -> float:
    """The 95th percentile of a run's arrow lengths in force units (0 without samples), over
    at most OVERVIEW_SAMPLES evenly spread samples: it sets a drawing scale, not a result."""
    every = max(1, len(data["t"]) // OVERVIEW_SAMPLES)
    data = {name: np.asarray(values)[::every] for name, values in data.items()}
    n = len(data["t"])
    forces = [np.hypot(*_xy(description, arrow.vector, data, parameters, n).T) for arrow in description.geometry.arrows]
    forces = np.concatenate(forces) if forces else np.empty(0)
    forces = forces[np.isfinite(forces)]
    return float(np.percentile(forces, 95)) if forces.size else 0.0


def arrow_scale(size: float, typical: float) -> float:
    """Length of arrow per unit of force: a ``typical`` force (``typical_force``; the largest
    of a model's runs, so that their arrows compare) is drawn ARROW_FRACTION of the
    mechanism's ``size`` long."""
    return ARROW_FRACTION * size / (typical if np.isfinite(typical) and typical > 0 else 1.0)


def log_run_style(rec: rr.RecordingStream, description: Description, name: str, rgb,
                  parameters: Mapping[str, float], scale: float, metadata: Mapping[str, str], title: str) -> None:
    """The static part of a run: colours, radii, draw order, series names, the fixed points,
    the metadata document."""
    scene, geometry = f"scene/{name}", description.geometry
    faint = tuple(int(0.55 * c + 0.45 * 255) for c in rgb)
    for point in geometry.points:
        if geometry.fixed(point):
            rec.log(f"{scene}/points/{point}", rr.Points2D(_xy(description, geometry.points[point], {}, parameters, 1),
                                                          colors=[(200, 200, 200)], radii=UI(4.0), draw_order=20),
                    static=True)
    for link in geometry.links:
        rec.log(f"{scene}/links/{link.name}", rr.LineStrips2D.from_fields(colors=[rgb], radii=UI(2.0), draw_order=10),
                static=True)
    for body in geometry.bodies:
        rec.log(f"{scene}/bodies/{body}", rr.Points2D.from_fields(colors=[rgb], radii=UI(7.0), draw_order=25),
                static=True)
    for arrow in geometry.arrows:
        rec.log(f"{scene}/arrows/{arrow.name}", rr.Arrows2D.from_fields(colors=[(230, 60, 60)], radii=UI(1.5),
                                                                       draw_order=30), static=True)
    for trail in geometry.trails:
        rec.log(f"{scene}/trails/{trail}", rr.LineStrips2D.from_fields(colors=[faint], radii=UI(1.0), draw_order=5),
                static=True)
    for quantity in plotted(description):
        rec.log(f"plots/{quantity}/{name}", rr.SeriesLines(colors=[rgb], names=name, widths=1.5), static=True)
    rows = "\n".join(f"| `{key}` | {value} |" for key, value in metadata.items())
    rec.log(f"metadata/{name}", rr.TextDocument(
        f"# {name}\n\n{title}\n\n{description.name}: {description.summary}\n\n"
        f"Arrows: a force of 1 is drawn {scale:.3g} long.\n\n| key | value |\n|---|---|\n{rows}\n",
        media_type=rr.MediaType.MARKDOWN), static=True)


def send_block(rec: rr.RecordingStream, description: Description, name: str, data: Mapping[str, np.ndarray],
               parameters: Mapping[str, float], scale: float,
               previous: Mapping[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Send one block of samples of a run (``data``: column -> array, ``t`` included) with one
    ``send_columns`` per entity. ``previous`` holds each trail's last position in the block
    before (its first segment starts there); returns this block's."""
    col = {key: np.asarray(value, dtype=float) for key, value in data.items()}
    t = col["t"]
    if len(t) == 0:
        return dict(previous or {})
    n, geometry = len(t), description.geometry
    index = [rr.TimeColumn(TIMELINE, duration=t)]
    at = {point: _xy(description, geometry.points[point], col, parameters, n) for point in geometry.points
          if not geometry.fixed(point)}
    at |= {point: np.broadcast_to(_xy(description, geometry.points[point], {}, parameters, 1), (n, 2))
           for point in geometry.points if geometry.fixed(point)}
    scene = {f"links/{link.name}": segments(at[link.start], at[link.end]) for link in geometry.links}
    scene |= {f"bodies/{body}": rr.Points2D.columns(positions=at[body]) for body in geometry.bodies}
    scene |= {f"arrows/{arrow.name}": rr.Arrows2D.columns(
        origins=at[arrow.at], vectors=scale * _xy(description, arrow.vector, col, parameters, n))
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


# list<fixed_size_list<float32>[2]>, as Rerun's public API builds it (not its private _ARROW_DATATYPE)
_STRIP_TYPE = rr.components.LineStrip2DBatch([[[0.0, 0.0], [1.0, 1.0]]]).as_arrow_array().type


def segments(start: np.ndarray, end: np.ndarray) -> list[rr.ComponentColumn]:
    """A LineStrips2D column of one segment per row, ``start[i] -> end[i]``. The arrow array is
    built with numpy: ``LineStrips2D.columns`` converts strip by strip in Python, which is most of
    a replay's time otherwise."""
    strip_type = _STRIP_TYPE
    points = pa.FixedSizeListArray.from_arrays(np.stack([start, end], axis=1).astype(np.float32).reshape(-1),
                                               type=strip_type.value_type)
    strips = pa.ListArray.from_arrays(np.arange(0, 2 * len(start) + 1, 2, dtype=np.int32), points, type=strip_type)
    return [rr.ComponentColumn(rr.LineStrips2D.descriptor_strips(), rr.components.LineStrip2DBatch(strips))]


def blueprint(runs: Sequence[tuple[Description, str]],
              bounds: Mapping[str, tuple[float, float, float, float]] | None = None,
              *, play_state: str | None = None) -> rrb.Blueprint:
    """The default layout for ``runs`` ((description, name) pairs): per model a 2D scene with
    every run overlaid (framing ``bounds[model]`` = (xmin, xmax, ymin, ymax) if given), the
    metadata as tabs below; on the right one time-series view per quantity."""
    models = {description.name: description for description, _ in runs}
    bounds = bounds or {}
    to_cursor = rrb.VisibleTimeRanges(timeline=TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                      end=rrb.TimeRangeBoundary.cursor_relative())
    scenes = [rrb.Spatial2DView(
        origin="/scene", name=f"{model} scene",
        contents=[f"/scene/{name}/**" for d, name in runs if d.name == model],
        overrides={f"/scene/{name}/trails/{trail}": [to_cursor] for d, name in runs if d.name == model
                   for trail in d.geometry.trails},
        visual_bounds=rrb.VisualBounds2D(x_range=bounds[model][:2], y_range=bounds[model][2:]) if model in bounds else None)
        for model in models]
    quantities = dict.fromkeys(q for description in models.values() for q in plotted(description))
    plots = [rrb.TimeSeriesView(origin=f"/plots/{quantity}", name=quantity,
                                plot_legend=rrb.PlotLegend(corner="LeftTop", visible=True))
             for quantity in quantities]
    documents = rrb.Tabs(*[rrb.TextDocumentView(origin=f"/metadata/{name}", name=name) for _, name in runs])
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*scenes, documents, row_shares=[3] * len(scenes) + [1]),
                       rrb.Vertical(*plots), column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state=play_state))


def extent(description: Description, parameters: Mapping[str, float],
           data: Mapping[str, np.ndarray]) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) of every drawn point's finite positions over a run (and the
    origin), a block of samples at a time: what it allocates stays a block's size."""
    low, high = np.zeros(2), np.zeros(2)
    total = len(data["t"])
    for start in range(0, max(total, 1), OVERVIEW_SAMPLES):
        block = {name: np.asarray(values)[start:start + OVERVIEW_SAMPLES] for name, values in data.items()}
        n = len(block["t"])
        for pair in description.geometry.points.values():
            xy = _xy(description, pair, block, parameters, n if pair[0].names or pair[1].names else 1)
            with np.errstate(invalid="ignore"):
                low = np.fmin(low, np.nanmin(np.where(np.isfinite(xy), xy, np.nan), axis=0, initial=np.inf))
                high = np.fmax(high, np.nanmax(np.where(np.isfinite(xy), xy, np.nan), axis=0, initial=-np.inf))
    return (float(low[0]), float(high[0]), float(low[1]), float(high[1]))


def scene_bounds(size: float, extents) -> tuple[float, float, float, float]:
    """What the 2D scene frames: every run's ``extent``, with a margin of MARGIN_FRACTION of
    the mechanism's ``size``."""
    margin = MARGIN_FRACTION * size
    low_x, high_x, low_y, high_y = zip(*extents)
    return (min(low_x) - margin, max(high_x) + margin, min(low_y) - margin, max(high_y) + margin)


def send_recordings(rec: rr.RecordingStream, recordings: Iterable[Recording]) -> int:
    """Send every run of ``recordings`` to ``rec``, blueprint included; returns the number of
    samples. ``recordings`` is iterated twice: first for what the blueprint and the arrows
    need of every run (``_overview``), then to send them. With ``load_each(paths,
    most=PREVIEW_SAMPLES)`` memory holds one run's preview at a time, and the samples of a
    long run are read from its file a chunk at a time as they are sent."""
    names, scales, bounds, runs = _overview(recordings)
    rec.send_blueprint(blueprint(runs, bounds))
    samples, i = 0, 0
    for recording in recordings:  # (zip and enumerate would keep the run before alive while the next is read)
        samples += _send_run(rec, recording, names[i], color(i), scales[recording.description.name])
        i += 1
        del recording
    return samples


def _columns(recording: Recording) -> dict[str, np.ndarray]:
    return {key: recording.data[key].to_numpy(dtype=float) for key in recording.data.columns}


def _send_run(rec: rr.RecordingStream, recording: Recording, name: str, rgb, scale: float) -> int:
    """Send every sample of ``recording`` (a preview's are read from its file again, block by block)."""
    description = recording.description
    log_run_style(rec, description, name, rgb, recording.parameters, scale, recording.metadata,
                  f"`{recording.path}`: {recording.label}, status {recording.status or '?'}")
    previous, samples = None, 0
    for block in recording.blocks(BLOCK_ROWS):
        previous = send_block(rec, description, name, block, recording.parameters, scale, previous)
        samples += len(block["t"])
    return samples


def _overview(recordings: Iterable[Recording]):
    """Names, arrow scales and scene bounds (per model) and (description, name) pairs of the
    runs, from one pass that keeps none of their samples."""
    seen = []  # per run: the recording without its samples, its size, its typical force, its extent
    for recording in recordings:
        description, columns = recording.description, _columns(recording)
        seen.append((replace(recording, data=recording.data.iloc[:0]),
                     mechanism_size(description, recording.parameters, columns),
                     typical_force(description, recording.parameters, columns),
                     extent(description, recording.parameters, columns)))
        del recording, columns  # before the next file is read
    if not seen:
        raise ReplayError("no recording to replay")
    names = run_names([r for r, *_ in seen])
    models = dict.fromkeys(r.description.name for r, *_ in seen)
    ours = {model: [run for run in seen if run[0].description.name == model] for model in models}
    size = {model: max(s for _, s, _, _ in runs) for model, runs in ours.items()}
    scales = {model: arrow_scale(size[model], max(f for _, _, f, _ in runs)) for model, runs in ours.items()}
    bounds = {model: scene_bounds(size[model], [e for *_, e in runs]) for model, runs in ours.items()}
    return names, scales, bounds, [(r.description, name) for (r, *_), name in zip(seen, names)]


def write_rrd(recordings: Iterable[Recording], path: str | Path) -> int:
    """Write the replay of ``recordings`` (a list, or ``load_each(...)``: see
    ``send_recordings``) to ``path`` (``.rrd``), under a temporary name beside it and renamed
    when complete; returns the number of samples. A file that cannot be written (a full
    disk) raises ReplayError, and nothing is left at or beside ``path``."""
    path = Path(path)
    check_rrd_path(path)
    remove_stale_temporaries(path)  # what killed replays to this path left
    with LockedTemporary(path) as temporary:  # (discarded if anything below raises)
        rec = rr.RecordingStream(APPLICATION_ID, make_default=False, make_thread_default=False)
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
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "run"


__all__ = ["write_rrd", "send_recordings", "send_block", "log_run_style", "blueprint", "run_names", "plotted",
           "scene_entities", "mechanism_size", "typical_force", "arrow_scale", "safe_name", "ReplayError", "TIMELINE",
           "PREVIEW_SAMPLES"]
