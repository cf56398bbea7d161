"""Recordings -> one Rerun recording (``.rrd``): the scene, the time series and each run's
metadata, with a default blueprint, so that several runs overlay and drift shows side by side.

    analyze replay recordings/pendulum_*.mcap --rrd pendulum.rrd     then: rerun pendulum.rrd

Entity tree (``<run>`` is a short unique name per run, e.g. the formulation)::

    /scene/<run>/pivot, cable, mass, trail, forces/tension                     pendulum
    /scene/<run>/chassis, rear_wheel, front_wheel, path,
                 forces/rear_reaction, forces/front_reaction, forces/drive     vehicle
    /plots/<quantity>/<run>       one time-series view per quantity, one series per run
    /metadata/<run>               the run's metadata record, as a markdown table

Everything that changes with time is sent with ``send_columns`` on the ``sim_time``
duration timeline, a block of samples per call (never one ``log`` per row); style (colours,
radii, series names) is logged once, statically. The same functions serve the live stream of
``simulate ... --rerun`` (``simulate/live.py``), block by block as the run is computed.

Coordinates are the recorded ones: the 2D view's y axis points down, like the pendulum's.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from driftlab_files import LockedTemporary, remove_stale_temporaries
from analyze.recordings import Recording

APPLICATION_ID = "driftlab"
TIMELINE = "sim_time"
# Samples per send_columns call. Rerun's store keeps chunks of a few thousand rows anyway;
# smaller line-strip chunks keep `rerun rrd verify` fast (its cost per chunk grows with the
# square of the chunk's rows for line strips), larger ones cost Python overhead per call.
BLOCK_ROWS = 1024
# A fixed palette (Tableau 10): run i of a replay gets colour i, whatever the runs are.
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))
PLOTS = {
    "pendulum": ("position_residual", "velocity_residual", "R", "energy"),
    "vehicle": ("rear_axle_residual", "front_axle_residual", "R_R", "R_F", "speed"),
}
COLUMNS = {"pendulum": ("t", "x", "y", "R"), "vehicle": ("t", "x", "y", "theta", "alpha", "R_R", "R_F", "P")}  # the scene's
# The entities that accumulate: each sample adds the segment from the previous sample, and
# the blueprint shows them over (-inf, cursor], so the viewer draws the path up to now from
# O(n) data. (A line strip of the whole path up to each sample would be O(n^2).)
TRAILS = {"pendulum": "trail", "vehicle": "path"}
SCENE = {
    "pendulum": ("pivot", "cable", "mass", "trail", "forces/tension"),
    "vehicle": ("chassis", "rear_wheel", "front_wheel", "path", "forces/rear_reaction",
                "forces/front_reaction", "forces/drive"),
}
ARROW_LENGTH = {"pendulum": ("length", 0.5), "vehicle": ("wheelbase", 1.0)}  # a typical force's arrow
WHEEL = 0.35  # wheel length / wheelbase
UI = rr.Radius.ui_points


class ReplayError(ValueError):
    """Bad replay input (an unusable output path, an unknown model); the message says which."""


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


def arrow_scale(model: str, parameters: Mapping[str, float], typical: float) -> float:
    """Metres of arrow per newton: a ``typical`` force (``typical_force``; the largest of a
    model's runs, so that their arrows compare) is drawn ARROW_LENGTH long."""
    name, fraction = ARROW_LENGTH[model]
    return fraction * parameters.get(name, 1.0) / (typical if np.isfinite(typical) and typical > 0 else 1.0)


def typical_force(model: str, data) -> float:
    """The 95th percentile of a run's force magnitudes (0 without samples)."""
    columns = {"pendulum": ("R",), "vehicle": ("R_R", "R_F", "P")}[model]
    forces = np.concatenate([np.abs(np.asarray(data[c], dtype=float)) for c in columns])
    return float(np.percentile(forces, 95)) if forces.size else 0.0


def log_run_style(rec: rr.RecordingStream, model: str, name: str, rgb, parameters: Mapping[str, float],
                  scale: float, metadata: Mapping[str, str], title: str) -> None:
    """The static part of a run: colours, radii, draw order, series names, the pivot, the
    metadata document."""
    _check_model(model)
    scene = f"scene/{name}"
    strip = lambda path, radius, order, c=rgb: rec.log(  # noqa: E731
        f"{scene}/{path}", rr.LineStrips2D.from_fields(colors=[c], radii=UI(radius), draw_order=order), static=True)
    arrow = lambda path, c: rec.log(  # noqa: E731
        f"{scene}/{path}", rr.Arrows2D.from_fields(colors=[c], radii=UI(1.5), draw_order=30), static=True)
    faint = tuple(int(0.55 * c + 0.45 * 255) for c in rgb)
    if model == "pendulum":
        rec.log(f"{scene}/pivot", rr.Points2D([[0.0, 0.0]], colors=[(200, 200, 200)], radii=UI(4.0), draw_order=20),
                static=True)
        strip("cable", 1.5, 10)
        rec.log(f"{scene}/mass", rr.Points2D.from_fields(colors=[rgb], radii=UI(7.0), draw_order=25), static=True)
        strip("trail", 1.0, 5, faint)
        arrow("forces/tension", (230, 60, 60))
    else:
        strip("chassis", 2.5, 10)
        strip("rear_wheel", 4.0, 15, (60, 60, 60))
        strip("front_wheel", 4.0, 15, (60, 60, 60))
        strip("path", 1.0, 5, faint)
        arrow("forces/rear_reaction", (230, 60, 60))
        arrow("forces/front_reaction", (230, 60, 60))
        arrow("forces/drive", (40, 170, 60))
    for quantity in PLOTS[model]:
        rec.log(f"plots/{quantity}/{name}", rr.SeriesLines(colors=[rgb], names=name, widths=1.5), static=True)
    rows = "\n".join(f"| `{key}` | {value} |" for key, value in metadata.items())
    rec.log(f"metadata/{name}", rr.TextDocument(
        f"# {name}\n\n{title}\n\nArrows: 1 N is drawn {scale:.3g} m long.\n\n| key | value |\n|---|---|\n{rows}\n",
        media_type=rr.MediaType.MARKDOWN), static=True)


def send_block(rec: rr.RecordingStream, model: str, name: str, data: Mapping[str, np.ndarray],
               parameters: Mapping[str, float], scale: float, previous: np.ndarray | None = None) -> np.ndarray:
    """Send one block of samples of a run (``data``: column -> array, ``t`` included) with one
    ``send_columns`` per entity. ``previous`` is the last position of the block before (the
    trail's first segment starts there); returns this block's last position."""
    col = {key: np.asarray(value, dtype=float) for key, value in data.items()}
    t = col["t"]
    if len(t) == 0:
        return previous
    index = [rr.TimeColumn(TIMELINE, duration=t)]
    xy = np.column_stack([col["x"], col["y"]])
    start = np.vstack([xy[:1] if previous is None else previous[None], xy[:-1]])
    scene = {TRAILS[model]: segments(start, xy)}
    if model == "pendulum":
        pivot = np.zeros_like(xy)
        r = np.hypot(xy[:, 0], xy[:, 1])
        pull = -(col["R"] / np.where(r > 0, r, 1.0))[:, None] * xy  # the tension pulls the mass to the pivot
        scene |= {"cable": segments(pivot, xy),
                  "mass": rr.Points2D.columns(positions=xy),
                  "forces/tension": rr.Arrows2D.columns(origins=xy, vectors=scale * pull)}
    else:
        theta, alpha = col["theta"], col["alpha"]
        half = 0.5 * parameters.get("wheelbase", 1.0)
        e = np.column_stack([np.cos(theta), -np.sin(theta)])  # chassis direction (the model's sign convention)
        f = np.column_stack([np.cos(theta + alpha), -np.sin(theta + alpha)])  # front wheel's rolling direction
        n_r = np.column_stack([np.sin(theta), np.cos(theta)])  # rear axle
        n_f = np.column_stack([np.sin(theta + alpha), np.cos(theta + alpha)])  # front axle
        rear, front = xy - half * e, xy + half * e
        wheel = WHEEL * half
        scene |= {"chassis": segments(rear, front),
                  "rear_wheel": segments(rear - wheel * e, rear + wheel * e),
                  "front_wheel": segments(front - wheel * f, front + wheel * f),
                  "forces/rear_reaction": rr.Arrows2D.columns(origins=rear, vectors=scale * col["R_R"][:, None] * n_r),
                  "forces/front_reaction": rr.Arrows2D.columns(origins=front, vectors=scale * col["R_F"][:, None] * n_f),
                  "forces/drive": rr.Arrows2D.columns(origins=rear, vectors=scale * col["P"][:, None] * e)}
    for path, columns in scene.items():
        rec.send_columns(f"scene/{name}/{path}", indexes=index, columns=columns)
    for quantity in PLOTS[model]:
        rec.send_columns(f"plots/{quantity}/{name}", indexes=index, columns=rr.Scalars.columns(scalars=col[quantity]))
    return xy[-1]


def segments(start: np.ndarray, end: np.ndarray) -> list[rr.ComponentColumn]:
    """A LineStrips2D column of one segment per row, ``start[i] -> end[i]``. The arrow array is
    built with numpy: ``LineStrips2D.columns`` converts strip by strip in Python, which is most of
    a replay's time otherwise."""
    strip_type = rr.components.LineStrip2DBatch._ARROW_DATATYPE  # list<fixed_size_list<float32>[2]>
    points = pa.FixedSizeListArray.from_arrays(np.stack([start, end], axis=1).astype(np.float32).reshape(-1),
                                               type=strip_type.value_type)
    strips = pa.ListArray.from_arrays(np.arange(0, 2 * len(start) + 1, 2, dtype=np.int32), points, type=strip_type)
    return [rr.ComponentColumn(rr.LineStrips2D.descriptor_strips(), rr.components.LineStrip2DBatch(strips))]


def blueprint(runs: Sequence[tuple[str, str]], bounds: Mapping[str, tuple[float, float, float, float]] | None = None,
              *, play_state: str | None = None) -> rrb.Blueprint:
    """The default layout for ``runs`` ((model, name) pairs): per model a 2D scene with every
    run overlaid (framing ``bounds[model]`` = (xmin, xmax, ymin, ymax) if given), the metadata
    as tabs below; on the right one time-series view per quantity."""
    models = list(dict.fromkeys(model for model, _ in runs))
    bounds = bounds or {}
    to_cursor = rrb.VisibleTimeRanges(timeline=TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                      end=rrb.TimeRangeBoundary.cursor_relative())
    scenes = [rrb.Spatial2DView(
        origin="/scene", name=f"{model} scene", contents=[f"/scene/{name}/**" for m, name in runs if m == model],
        overrides={f"/scene/{name}/{TRAILS[model]}": [to_cursor] for m, name in runs if m == model},
        visual_bounds=rrb.VisualBounds2D(x_range=bounds[model][:2], y_range=bounds[model][2:]) if model in bounds else None)
        for model in models]
    plots = [rrb.TimeSeriesView(origin=f"/plots/{quantity}", name=quantity,
                                plot_legend=rrb.PlotLegend(corner="LeftTop", visible=True))
             for model in models for quantity in PLOTS[model]]
    documents = rrb.Tabs(*[rrb.TextDocumentView(origin=f"/metadata/{name}", name=name) for _, name in runs])
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*scenes, documents, row_shares=[3] * len(scenes) + [1]),
                       rrb.Vertical(*plots), column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state=play_state))


def extent(data) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) of a run's finite positions and the origin (the pendulum's
    pivot, the vehicle's start)."""
    x, y = (np.append(data[c].to_numpy(dtype=float), 0.0) for c in ("x", "y"))
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    return (x.min(), x.max(), y.min(), y.max())


def scene_bounds(model: str, parameters: Mapping[str, float], extents) -> tuple[float, float, float, float]:
    """What the 2D scene frames: every run's ``extent``, with a margin."""
    margin = {"pendulum": 0.2 * parameters.get("length", 1.0), "vehicle": parameters.get("wheelbase", 1.0)}[model]
    low_x, high_x, low_y, high_y = zip(*extents)
    return (min(low_x) - margin, max(high_x) + margin, min(low_y) - margin, max(high_y) + margin)


def send_recordings(rec: rr.RecordingStream, recordings: Iterable[Recording]) -> int:
    """Send every run of ``recordings`` to ``rec``, blueprint included; returns the number of
    samples. ``recordings`` is iterated twice: first for what the blueprint and the arrows
    need of every run (``_overview``), then to send them; with ``load_each(...)`` one run is
    in memory at a time (each file is read twice)."""
    names, scales, bounds, runs = _overview(recordings)
    rec.send_blueprint(blueprint(runs, bounds))
    samples, i = 0, 0
    for recording in recordings:  # (zip and enumerate would keep the run before alive while the next is read)
        samples += _send_run(rec, recording, names[i], color(i), scales[recording.model])
        i += 1
        del recording
    return samples


def _send_run(rec: rr.RecordingStream, recording: Recording, name: str, rgb, scale: float) -> int:
    log_run_style(rec, recording.model, name, rgb, recording.parameters, scale, recording.metadata,
                  f"`{recording.path}`: {recording.label}, status {recording.status or '?'}")
    data = recording.data
    columns = {key: data[key].to_numpy(dtype=float) for key in data.columns}
    previous = None
    for start in range(0, len(data), BLOCK_ROWS):
        previous = send_block(rec, recording.model, name, {k: v[start:start + BLOCK_ROWS] for k, v in columns.items()},
                              recording.parameters, scale, previous)
    return len(data)


def _overview(recordings: Iterable[Recording]):
    """Names, arrow scales and scene bounds (per model) and (model, name) pairs of the runs,
    from one pass that keeps none of their samples."""
    seen = []  # per run: the recording without its samples, its typical force, its extent
    for recording in recordings:
        _check_model(recording.model)
        missing = [c for c in COLUMNS[recording.model] + PLOTS[recording.model] if c not in recording.data.columns]
        if missing:
            raise ReplayError(f"{recording.path}: no column {', '.join(missing)} to replay")
        seen.append((replace(recording, data=recording.data.iloc[:0]), typical_force(recording.model, recording.data),
                     extent(recording.data)))
        del recording  # before the next file is read
    names = run_names([r for r, _, _ in seen])
    models = dict.fromkeys(r.model for r, _, _ in seen)
    first = {model: next(r for r, _, _ in seen if r.model == model) for model in models}
    scales = {model: arrow_scale(model, first[model].parameters, max(f for r, f, _ in seen if r.model == model))
              for model in models}
    bounds = {model: scene_bounds(model, first[model].parameters, [e for r, _, e in seen if r.model == model])
              for model in models}
    return names, scales, bounds, [(r.model, name) for (r, _, _), name in zip(seen, names)]


def write_rrd(recordings: Iterable[Recording], path: str | Path) -> int:
    """Write the replay of ``recordings`` (a list, or ``load_each(...)``: see
    ``send_recordings``) to ``path`` (``.rrd``), under a temporary name beside it and renamed
    when complete; returns the number of samples."""
    path = Path(path)
    check_rrd_path(path)
    remove_stale_temporaries(path)  # what killed replays to this path left
    temporary = LockedTemporary(path)  # rerun's file sink truncates it in place: the lock stays
    rec = rr.RecordingStream(APPLICATION_ID, make_default=False, make_thread_default=False)
    try:
        rec.save(temporary.path)
        samples = send_recordings(rec, recordings)
        rec.flush()
        rec.disconnect()
        temporary.commit()
    except BaseException:
        rec.disconnect()
        temporary.discard()
        raise
    return samples


def check_rrd_path(path: Path) -> None:
    if path.suffix != ".rrd":
        raise ReplayError(f"output path {str(path)!r} must end in .rrd")
    if path.is_dir():
        raise ReplayError(f"output path {str(path)!r} is a directory")
    if not path.parent.is_dir():
        raise ReplayError(f"output folder {str(path.parent)!r} does not exist")
    if not os.access(path.parent, os.W_OK):
        raise ReplayError(f"output folder {str(path.parent)!r} is not writable")


def _check_model(model: str) -> None:
    if model not in PLOTS:
        raise ReplayError(f"cannot replay model {model!r} (known: {', '.join(PLOTS)})")


def _rtol(recording: Recording) -> str:
    try:
        return f"{float(recording.metadata.get('rtol', '')):.0e}"
    except ValueError:
        return recording.metadata.get("rtol", "")


def safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "run"


__all__ = ["write_rrd", "send_recordings", "send_block", "log_run_style", "blueprint", "run_names",
           "safe_name", "ReplayError", "TIMELINE", "COLUMNS", "PLOTS", "SCENE"]
