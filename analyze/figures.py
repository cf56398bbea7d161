"""The report's figures (matplotlib): each function returns a ``matplotlib.figure.Figure``.

    >>> import analyze, analyze.figures as figures
    >>> run = analyze.load("recordings/study/run.mcap")
    >>> view = figures.view(run, analyze.measure(run))   # what is drawn of it: a few thousand points
    >>> figures.residuals_in_time([view], run.model).savefig("residuals.png")
    >>> figures.work_precision(entries, run.model)      # from summary entries alone

The figures are made without pyplot, so importing this module chooses no backend: in a
notebook a returned figure shows inline, and ``savefig`` renders a file with Agg wherever
there is no display. What is drawn of a model comes from its recording's description: its
residuals, the paths of its described trail points, its coordinates against time.

Figures are drawn from ``RunView``s, not from whole runs: a view keeps a few thousand points
of each curve (bucket maxima, so that no peak is lost), so the report holds one run's columns
at a time however many runs it covers, and a curve of 10^7 samples draws as fast as one of 10^3.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib import rcParams
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from analyze.drift import PLOT_POINTS, Curve, Drift
from analyze.recordings import Recording
from analyze.recomputed import evaluate

FLOOR = 1e-17  # |r| = 0 exactly is drawn at this floor on log axes
LINESTYLES = ("-", "--", ":", "-.")  # runs of one formulation that differ in something else


@dataclass(frozen=True)
class RunView:
    """What the figures draw of one run."""

    label: str  # the legend's name for it (by default its ``variant``)
    variant: str  # its formulation and options: its colour
    rtol: str
    t_end: float
    residuals: dict[str, Curve]  # max |r| per log-spaced bucket of time, per drift measure
    tension_error: Curve | None  # max |R - R_exact| per bucket of time, where the exact solution applies
    coordinates: dict[str, np.ndarray]  # "t" and each coordinate, every k-th sample
    paths: dict[str, tuple[np.ndarray, np.ndarray]]  # each described trail point's (x, y), every k-th sample
    units: dict[str, str]
    y_down: bool


def view(recording: Recording, drift: Drift, label: str | None = None) -> RunView:
    """The run's ``RunView``, from its columns, its description and its ``measure``."""
    description = recording.description
    every = max(1, len(recording.data) // (5 * PLOT_POINTS))  # smooth curves: a uniform subsample draws them
    rows = slice(None, None, every)
    geometry = description.geometry
    columns = ("t", *description.coordinates)
    return RunView(label=label or variant(recording), variant=variant(recording),
                   rtol=recording.metadata.get("rtol", ""),
                   t_end=float(recording.data["t"].iloc[-1]) if len(recording.data) else 0.0,
                   residuals=drift.curves, tension_error=drift.tension_curve,
                   coordinates={c: _finite(recording.data[c].to_numpy()[rows]) for c in columns},
                   # a spatial model's path as seen from above (x, y; z is up)
                   paths={point: tuple(_finite(evaluate(recording, xy, rows)) for xy in geometry.points[point][:2])
                          for point in geometry.trails},
                   units=dict(description.units), y_down=geometry.y_down)


DRAWABLE = 1e100  # beyond, a value is left out of a figure: matplotlib's axis arithmetic overflows near 1e308


def _finite(values: np.ndarray) -> np.ndarray:
    """A copy with what no axis can show (infinities, magnitudes beyond ``DRAWABLE``) as
    NaN, which matplotlib leaves out: a point that evaluates to 1e308 * 10 would set an axis
    range it refuses to draw, and the whole report with it."""
    values = np.array(values, dtype=float)
    with np.errstate(invalid="ignore"):
        values[~(np.abs(values) <= DRAWABLE)] = np.nan
    return values


def variant(entry_or_rec: dict | Recording) -> str:
    """A formulation and its options: 'velocity-naive (on_singular=lstsq)'."""
    if isinstance(entry_or_rec, Recording):
        options = {k[len("option."):]: v for k, v in entry_or_rec.metadata.items() if k.startswith("option.")}
        name = entry_or_rec.formulation
    else:
        options, name = entry_or_rec["options"], entry_or_rec["formulation"]
    shown = {k: v for k, v in options.items() if k == "on_singular"}  # the one option that changes the story
    return name + "".join(f" ({k}={v})" for k, v in shown.items())


def formulation_colors(variants: Iterable[str]) -> dict[str, str]:
    """One colour per formulation variant: pass the same map to every figure of a report and
    a formulation has one colour throughout."""
    cycle = rcParams["axes.prop_cycle"].by_key()["color"]
    return {name: cycle[i % len(cycle)] for i, name in enumerate(sorted(set(variants)))}


class _Styles:
    """Colour by formulation, line style by the runs of one formulation that differ otherwise."""

    def __init__(self, colors: dict[str, str] | None, items: Sequence[tuple[str, str]]):
        self.colors = colors or formulation_colors(v for _, v in items)
        self.styles: dict[str, str] = {}
        for label, variant_ in dict.fromkeys(items):
            same = sum(1 for v in self.styles.values() if v[1] == variant_)
            self.styles[label] = (LINESTYLES[same % len(LINESTYLES)], variant_)

    def __call__(self, label: str) -> dict:
        style, variant_ = self.styles[label]
        return {"color": self.colors.get(variant_, "black"), "linestyle": style}


def _legend_below(fig: Figure, axes) -> None:
    """One legend for the figure, below its axes, so that it covers no curve."""
    handles: dict[str, object] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=min(4, len(handles)),
                   fontsize=7, frameon=False)


def _no_minor_ticks_over_decades(axes) -> None:
    """No minor ticks on a log axis that spans three decades or more: matplotlib lays each
    of them out (unlabelled there) on every draw, which took more than half of a figure's
    time, and the major grid is what is read on such an axis. A narrower one keeps them:
    they carry its labels."""
    for ax in axes:
        for axis, (low, high) in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            low, high = sorted((low, high))
            if axis.get_scale() == "log" and low > 0 and high / low >= 1e3:
                axis.set_minor_locator(NullLocator())


def _label(name: str, units: dict[str, str]) -> str:
    return f"{name} [{units[name]}]" if units.get(name) else name


def work_precision(entries: list[dict], model: str, label: Callable[[dict], str] = variant,
                   colors: dict[str, str] | None = None) -> Figure:
    """max |drift measure| against function evaluations, one line per ``label`` (by default
    per formulation) over its tolerance ladder (down and to the left is better)."""
    runs = [e for e in entries if e["model"] == model and e["status"] == "ok" and e["cost"]["nfev"]]
    names = list(dict.fromkeys(name for e in entries if e["model"] == model for name in e["residuals"]))
    fig = Figure(figsize=(5 * max(1, len(names)), 4.6), layout="constrained")
    axes = fig.subplots(1, max(1, len(names)), squeeze=False)[0]
    style = _Styles(colors, [(label(e), variant(e)) for e in runs])
    for ax, name in zip(axes, names):
        for line_label in dict.fromkeys(map(label, runs)):
            line = sorted((e["cost"]["nfev"], max(e["residuals"][name]["max"] or 0, FLOOR))
                          for e in runs if label(e) == line_label and name in e["residuals"])
            if line:
                ax.loglog(*zip(*line), marker="o", ms=4, label=line_label, **style(line_label))
        ax.set_xlabel("function evaluations")
        ax.set_ylabel(f"max |{name}|")
        ax.set_title(name)
        ax.grid(True, which="major", alpha=0.3)
    _no_minor_ticks_over_decades(axes)
    _legend_below(fig, axes)
    fig.suptitle(f"{model}: work-precision")
    return fig


def residuals_in_time(views: list[RunView], model: str, colors: dict[str, str] | None = None) -> Figure:
    """|drift measure|(t) on log-log axes, the runs overlaid (one tolerance)."""
    names = list(dict.fromkeys(name for v in views for name in v.residuals))
    fig = Figure(figsize=(5 * max(1, len(names)), 4.6), layout="constrained")
    axes = fig.subplots(1, max(1, len(names)), squeeze=False)[0]
    style = _Styles(colors, [(v.label, v.variant) for v in views])
    for ax, name in zip(axes, names):
        for v in views:
            curve = v.residuals[name]
            keep = (curve.t > 0) & np.isfinite(curve.t) & np.isfinite(curve.peak)  # NaN samples are not drawn
            ax.loglog(curve.t[keep], np.maximum(curve.peak[keep], FLOOR), lw=0.6, alpha=0.5, **style(v.label))
            ax.loglog(curve.t[keep], np.maximum(np.maximum.accumulate(curve.peak[keep]), FLOOR), lw=1.5,
                      label=v.label, **style(v.label))
        left = max(v.t_end for v in views) * 1e-4  # past the first steps
        if math.isfinite(left) and left > 0 and ax.has_data():
            ax.set_xlim(left=left)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"|{name}| (thin) and its envelope")
        ax.set_title(name)
        ax.grid(True, which="major", alpha=0.3)
    _no_minor_ticks_over_decades(axes)
    _legend_below(fig, axes)
    rtols = sorted({v.rtol for v in views})
    fig.suptitle(f"{model}: drift in time, rtol {', '.join(rtols)}")
    return fig


def trajectories(views: list[RunView], model: str, colors: dict[str, str] | None = None) -> Figure:
    """The motion: the paths of the model's described trail points (left, to scale), each
    coordinate against time (right) and, where the closed form applies (``analyze.exact``), the reaction's
    error against it."""
    coordinates = [c for c in views[0].coordinates if c != "t"]
    tension = any(v.tension_error is not None for v in views)
    paths = any(v.paths for v in views)
    rows = len(coordinates) + tension
    fig = Figure(figsize=(12 if paths else 9, max(4.5, 1.6 * rows + 1.2)), layout="constrained")
    grid = fig.add_gridspec(1, 2 if paths else 1, width_ratios=[1, 1.3] if paths else None)
    style = _Styles(colors, [(v.label, v.variant) for v in views])
    axes = []
    if paths:
        ax = fig.add_subplot(grid[0, 0])
        for v in views:
            for x, y in v.paths.values():
                ax.plot(x, y, lw=1, label=v.label, **style(v.label))
        ax.set_xlabel("x")
        ax.set_ylabel("y (down)" if views[0].y_down else "y")
        if views[0].y_down:
            ax.invert_yaxis()
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"path of {', '.join(dict.fromkeys(p for v in views for p in v.paths))}")
        ax.grid(True, alpha=0.3)
        axes.append(ax)
    column = grid[0, -1].subgridspec(rows, 1)
    shared = None
    for i, name in enumerate(coordinates):
        ax = fig.add_subplot(column[i], sharex=shared)
        shared = shared or ax
        for v in views:
            ax.plot(v.coordinates["t"], v.coordinates[name], lw=0.8, label=v.label, **style(v.label))
        ax.set_ylabel(_label(name, views[0].units))
        ax.grid(True, alpha=0.3)
        axes.append(ax)
    if tension:
        ax = fig.add_subplot(column[rows - 1], sharex=shared)
        for v in views:
            if v.tension_error is not None:
                ax.semilogy(v.tension_error.t, np.maximum(v.tension_error.peak, FLOOR), lw=0.8, label=v.label,
                            **style(v.label))
        ax.set_ylabel("|R − R_exact|")
        ax.grid(True, alpha=0.3)
        axes.append(ax)
    axes[-1].set_xlabel("t [s]")
    _no_minor_ticks_over_decades(axes)
    _legend_below(fig, axes)
    fig.suptitle(f"{model}: trajectories")
    return fig
