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
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import zlib

from matplotlib.backends.backend_agg import RendererAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, Locator, LogFormatterSciNotation, LogLocator, NullFormatter, NullLocator

from analyze.drift import PLOT_POINTS, Curve, Drift
from analyze.recordings import Recording
from analyze.recomputed import evaluate
from analyze.sections import section_of

FLOOR = 1e-17  # |r| = 0 exactly is drawn at this floor on log axes
LINESTYLES = ("-", "--", ":", "-.")  # runs of one formulation that differ in something else
# a figure's panels at most (drift measures, coordinates): matplotlib lays every axes out on
# each draw, so a chain of 50 bodies (a hundred residuals and coordinates) took minutes to draw
# whatever its samples; the tables list every one
MAX_PANELS = 8
# One colour per formulation, the same in every report (docs/report.md lists them): the
# built-in formulations by name; any other (a model file's, another simulator's) from
# FALLBACK, by a hash of its name, so that it too keeps its colour from report to report.
PALETTE = {"acceleration": "#1f77b4", "baumgarte": "#ff7f0e", "projection": "#2ca02c",
           "velocity-naive": "#d62728", "velocity": "#9467bd", "ggl": "#8c564b", "rattle": "#e377c2",
           "lagrange-dalembert": "#17becf"}
FALLBACK = ("#7f7f7f", "#bcbd22", "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd",
            "#e6550d", "#31a354")


@dataclass(frozen=True)
class RunView:
    """What the figures draw of one run."""

    label: str  # the legend's name for it (by default its ``variant``)
    variant: str  # its formulation and options: its colour
    rtol: str
    t_end: float
    residuals: dict[str, Curve]  # max |r| per log-spaced bucket of time, per drift measure
    references: dict[str, tuple[str, Curve]]  # per closed-form comparison: its field, max |field - exact| per bucket
    coordinates: dict[str, np.ndarray]  # "t" and each coordinate, every k-th sample
    paths: dict[str, tuple[np.ndarray, np.ndarray]]  # each described trail point's (x, y), every k-th sample
    units: dict[str, str]
    y_down: bool
    path_unit: str = ""  # the unit of the paths' x and y, where the description says it
    sound: bool = True  # finished, and met no singularity: only such runs set the axes' ranges


def view(recording: Recording, drift: Drift, label: str | None = None) -> RunView:
    """The run's ``RunView``, from its columns, its description and its ``measure``."""
    description = recording.description
    every = max(1, len(recording.data) // (5 * PLOT_POINTS))  # smooth curves: a uniform subsample draws them
    rows = slice(None, None, every)
    geometry = description.geometry
    columns = ("t", *description.coordinates)
    columns_of = recording.column_arrays()
    return RunView(label=label or variant(recording), variant=variant(recording),
                   rtol=recording.metadata.get("rtol", ""),
                   t_end=float(columns_of["t"][-1]) if len(recording.data) else 0.0,
                   residuals=drift.curves,
                   references={name: (drift.references[name]["field"], curve)
                               for name, curve in drift.reference_curves.items()},
                   coordinates={c: _finite(columns_of[c][rows]) for c in columns},
                   # a spatial model's path as seen from above (x, y; z is up)
                   paths={point: tuple(_finite(evaluate(recording, xy, rows)) for xy in geometry.points[point][:2])
                          for point in geometry.trails},
                   units=description.measure_units, y_down=geometry.y_down, path_unit=_path_unit(description),
                   sound=recording.status == "ok" and not recording.metadata.get("diagnosis"))


def _path_unit(description) -> str:
    """The unit of the trail points' coordinates: that of the fields or parameters they are
    (a point at (x, y) is in x's unit) when they agree, else that of the geometry's size (a
    length) when every name in it has one and the same unit; '' where the description does
    not say."""
    units = description.units | {p.name: p.unit for p in description.parameters if p.unit}

    def unit_of(formula) -> str | None:
        return units.get(formula.text.strip()) if formula.text.strip() in formula.names else None

    found = {unit_of(f) for point in description.geometry.trails for f in description.geometry.points[point][:2]}
    if len(found) == 1 and None not in found:
        return found.pop()
    # the size is a length: a sum or multiple of lengths (1 + crank_length, l1 + l2) is in their unit
    size = {units.get(name) for name in description.geometry.size.names}
    return size.pop() if len(size) == 1 and None not in size else ""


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


def formulation(variant_: str) -> str:
    """The formulation of a variant: 'velocity-naive (on_singular=lstsq)' -> 'velocity-naive'."""
    return variant_.split(" (", 1)[0]


def formulation_colors(variants: Iterable[str]) -> dict[str, str]:
    """Each variant's colour: its formulation's in PALETTE, the same in every report. A name
    PALETTE does not know takes FALLBACK's colour at the hash of its name (CRC-32), or the
    next one that no other formulation of these variants has."""
    names = sorted(set(variants))
    taken = {PALETTE[f] for f in map(formulation, names) if f in PALETTE}
    colours = {f: PALETTE[f] for f in map(formulation, names) if f in PALETTE}
    for f in dict.fromkeys(f for f in map(formulation, names) if f not in PALETTE):
        start = zlib.crc32(f.encode())
        free = [FALLBACK[(start + i) % len(FALLBACK)] for i in range(len(FALLBACK))]
        colours[f] = next((c for c in free if c not in taken), free[0])
        taken.add(colours[f])
    return {name: colours[formulation(name)] for name in names}


class _Styles:
    """Colour by formulation, line style by the runs of one colour that differ otherwise
    (two variants of a formulation, or its runs at two values of a parameter)."""

    def __init__(self, colors: dict[str, str] | None, items: Sequence[tuple[str, str]]):
        self.colors = formulation_colors(v for _, v in items) | (colors or {})
        self.styles: dict[str, tuple[str, str]] = {}
        for label, variant_ in dict.fromkeys(items):
            colour = self.colors[variant_]
            same = sum(1 for _, c in self.styles.values() if c == colour)
            self.styles[label] = (LINESTYLES[same % len(LINESTYLES)], colour)

    def __call__(self, label: str) -> dict:
        style, colour = self.styles[label]
        return {"color": colour, "linestyle": style}


def _legend_below(fig: Figure, axes):
    """One legend for the figure, below its axes, so that it covers no curve."""
    handles: dict[str, object] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    if handles:
        return fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=min(4, len(handles)),
                          fontsize=7, frameon=False)
    return None


def panel(ax, xlabel: str, ylabel: str, title: str) -> None:
    """A panel's axis labels, its title and the major grid, as the report's panels have them."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    # at the top of a log axis (which has no offset text to clear), as matplotlib would put it:
    # told so, it does not measure the axis' ticks again on each draw to find that out
    ax.set_title(title, y=1.0 if ax.get_yscale() == "log" else None)
    ax.grid(True, which="major", alpha=0.3)


def finish(fig: Figure, axes, title: str) -> Figure:
    """A figure's last touches: no minor ticks over decades, log labels as plain text, one
    legend below, its title; then its layout (``lay_out``)."""
    _no_minor_ticks_over_decades(axes)
    _plain_log_labels(axes)
    _ticks_in_view(axes)
    legend = _legend_below(fig, axes)
    lay_out(fig, fig.suptitle(title, y=1 - PAD / 72 / fig.get_figheight()), legend)
    return fig


PAD = 4  # points between the pieces of a figure: an axes' labels and its neighbour's, the titles, the legend


def lay_out(fig: Figure, title=None, legend=None) -> None:
    """Place the axes of ``fig`` (one row of a top-level grid; a cell holds one axes or a
    column of them, as ``trajectories`` has) so that no label is clipped or overlaps another,
    from each axes' decorations (tick labels, axis labels, title) measured once; ``title``
    (at the top) and ``legend`` (at the bottom) take their height. What matplotlib's
    constrained layout does, once per figure instead of on each draw of it (two passes and a
    dry draw per save: most of the report's time, docs/benchmarks.md). An equal-aspect axes
    (a path to scale) is measured again once placed: its limits, and so its tick labels,
    follow its box. Where the labels leave the axes no room (a legend taller than the
    figure), the figure is left to constrained layout, as every figure was before."""
    renderer = RendererAgg(int(fig.bbox.width) + 1, int(fig.bbox.height) + 1, fig.dpi)  # measures text, draws nothing
    columns: dict[int, list] = {}
    for ax in fig.axes:
        columns.setdefault(ax.get_subplotspec().get_topmost_subplotspec().colspan.start, []).append(ax)
    stacks = [sorted(columns[c], key=lambda ax: ax.get_subplotspec().rowspan.start) for c in sorted(columns)]
    ends = (fig.bbox.height - title.get_window_extent(renderer).y0 if title else 0.0,
            legend.get_window_extent(renderer).y1 if legend else 0.0)  # what the title and the legend take
    margins = {ax: _margins(ax, renderer) for ax in fig.axes}
    if not _place(fig, stacks, margins, ends):
        fig.set_layout_engine("constrained")
        return
    following = [ax for ax in fig.axes if ax.get_aspect() != "auto"]
    if following:
        margins |= {ax: _margins(ax, renderer) for ax in following}
        _place(fig, stacks, margins, ends)


def _margins(ax, renderer) -> tuple[float, float, float, float]:
    """How far the axes' decorations reach beyond its box: left, right, below, above (pixels),
    as matplotlib's ``get_tightbbox(for_layout_only=True)`` finds them (tick labels, axis
    labels, offset texts, titles), but worked out from the text the locators and formatters
    give and its extents: matplotlib makes, places and measures every tick to find them,
    which took as long as drawing the figure."""
    dpi = ax.get_figure(root=True).dpi
    ax.apply_aspect()  # an equal-aspect axes' limits, at its box
    box = ax.get_window_extent(renderer)
    xs, ys = _tick_label_boxes(ax.xaxis, box, renderer, dpi), _tick_label_boxes(ax.yaxis, box, renderer, dpi)

    def extent(text) -> tuple[float, float]:
        if not (text.get_visible() and text.get_text()):
            return 0.0, 0.0
        found = text.get_window_extent(renderer)
        return found.width, found.height

    left = max([box.x0 - b[0] for b in ys], default=0.0)
    if extent(ax.yaxis.label)[0]:
        left += ax.yaxis.labelpad * dpi / 72 + extent(ax.yaxis.label)[0]
    left = max([left] + [box.x0 - b[0] for b in xs])  # the first x label's overhang
    right = max([0.0] + [b[2] - box.x1 for b in xs])
    below = max([box.y0 - b[1] for b in xs], default=0.0)
    label, offset = extent(ax.xaxis.label)[1], extent(ax.xaxis.offsetText)[1]
    below += max(ax.xaxis.labelpad * dpi / 72 + label if label else 0.0, OFFSET_PAD * dpi / 72 + offset if offset else 0.0)
    below = max([below] + [box.y0 - b[1] for b in ys])
    offset = extent(ax.yaxis.offsetText)[1]
    above = max([0.0] + [b[3] - box.y1 for b in ys] + [OFFSET_PAD * dpi / 72 + offset if offset else 0.0])
    for title in (ax.title, ax._left_title, ax._right_title):
        if extent(title)[1]:  # above the offset text, if any, as matplotlib moves it
            above = max(above, (OFFSET_PAD * dpi / 72 + offset if offset else 0.0)
                        + ax.titleOffsetTrans.get_matrix()[1, 2] + extent(title)[1])
    return max(0.0, left), right, max(0.0, below), above


OFFSET_PAD = 3  # points: matplotlib's Axis.OFFSETTEXTPAD


def _tick_label_boxes(axis, box, renderer, dpi: float) -> list[tuple[float, float, float, float]]:
    """(x0, y0, x1, y1) in pixels of each tick label the axis draws, major and minor, where a
    draw puts it: its locators' ticks in view (``_InView``), its formatters' text, each label
    ``pad`` beyond the spine (below an x axis, centred on its tick; left of a y axis)."""
    found = []
    along_x = axis.axis_name == "x"
    transform = axis.axes.get_xaxis_transform() if along_x else axis.axes.get_yaxis_transform()
    for locations, formatter, ticks in ((axis.get_majorticklocs(), axis.major.formatter, axis.get_major_ticks(1)),
                                        (axis.get_minorticklocs(), axis.minor.formatter, axis.get_minor_ticks(1))):
        locations = np.asarray(locations, dtype=float)
        if not locations.size or not ticks[0].label1.get_visible():
            continue
        labels = formatter.format_ticks(locations)
        font = ticks[0].label1.get_fontproperties()
        pad = (ticks[0].get_tick_padding() + ticks[0].get_pad()) * dpi / 72
        _, line, low = renderer.get_text_width_height_descent("lp", font, ismath=False)  # a line's least height
        zeros = np.zeros_like(locations)
        at = transform.transform(np.column_stack([locations, zeros] if along_x else [zeros, locations]))
        for (x, y), text in zip(at, labels):
            if text:
                width, height, descent = renderer.get_text_width_height_descent(text, font, ismath=False)
                height, descent = max(height, line), max(descent, low)
                found.append((x - width / 2, box.y0 - pad - height, x + width / 2, box.y0 - pad) if along_x else
                             (box.x0 - pad - width, y - height / 2 - descent, box.x0 - pad, y + height / 2 + descent))
    return found


def _place(fig: Figure, stacks: list[list], margins: dict, ends: tuple[float, float]) -> bool:
    """Set each axes' position from the ``margins`` of its decorations (``lay_out``); False,
    placing nothing, where they leave the axes too little room."""
    width, height = fig.bbox.width, fig.bbox.height
    pad = PAD * fig.dpi / 72
    ratios = stacks[0][0].get_subplotspec().get_topmost_subplotspec().get_gridspec().get_width_ratios()
    top = height - pad - (ends[0] + pad if ends[0] else 0.0) - max(margins[stack[0]][3] for stack in stacks)
    bottom = pad + (ends[1] + pad if ends[1] else 0.0) + max(margins[stack[-1]][2] for stack in stacks)
    left = [max(margins[ax][0] for ax in stack) for stack in stacks]
    right = [max(margins[ax][1] for ax in stack) for stack in stacks]
    gaps = [right[i] + left[i + 1] + pad for i in range(len(stacks) - 1)]
    room = width - (left[0] + pad) - (right[-1] + pad) - sum(gaps)
    shares = [r / sum(ratios) for r in ratios] if ratios else [1 / len(stacks)] * len(stacks)
    rows = [[margins[upper][2] + margins[lower][3] + pad for upper, lower in zip(stack, stack[1:])] for stack in stacks]
    heights = [(top - bottom - sum(gap)) / len(stack) for stack, gap in zip(stacks, rows)]
    if room < 0.2 * width or min(heights) < 0.1 * height:
        return False
    x = left[0] + pad
    for i, (stack, share, gap, tall) in enumerate(zip(stacks, shares, rows, heights)):
        y = top
        for j, ax in enumerate(stack):
            ax.set_position([x / width, (y - tall) / height, room * share / width, tall / height])
            y -= tall + (gap[j] if j < len(gap) else 0.0)
        x += room * share + (gaps[i] if i < len(gaps) else 0.0)
    return True


class _PlainLogFormatter(LogFormatterSciNotation):
    """matplotlib's log labels ('10⁻⁵', '2×10⁻³' where it labels a minor tick) as plain text,
    not mathtext: parsing the mathtext of each label took a tenth of the report's time."""

    def __call__(self, x, pos=None):
        label = super().__call__(x, pos)
        if not label.startswith("$"):
            return label
        text = label.strip("$").removeprefix(r"\mathdefault{").removesuffix("}").replace(r"\times", "×")
        text = re.sub(r"\^\{(-?\d+)\}", lambda m: m.group(1).translate(_SUPERSCRIPTS), text)
        return text.replace("-", "−")


class _InView(Locator):
    """Another locator's ticks that are in the axis' view: matplotlib makes a tick (two lines
    and a label) for every location its locator gives, and a log locator gives a decade or two
    beyond the view on each side (eight minor ticks a decade): a third of the ticks made."""

    def __init__(self, locator: Locator):
        self.locator = locator

    def set_axis(self, axis) -> None:
        super().set_axis(axis)
        self.locator.set_axis(axis)

    def __call__(self):
        return self.tick_values(*self.axis.get_view_interval())

    def tick_values(self, vmin, vmax):
        locations = np.asarray(self.locator.tick_values(vmin, vmax), dtype=float)
        scale = self.axis.get_transform() if self.axis is not None else None  # on a log axis: decades
        place = (lambda v: np.asarray(v, dtype=float)) if scale is None else scale.transform
        with np.errstate(all="ignore"):
            at, (low, high) = place(locations), sorted(place(np.array([vmin, vmax], dtype=float)))
        slack = 1e-9 * (high - low)  # a tick at the edge of the view is kept, as matplotlib keeps it
        return locations[(at >= low - slack) & (at <= high + slack)]

    def view_limits(self, vmin, vmax):
        return self.locator.view_limits(vmin, vmax)

    def nonsingular(self, v0, v1):
        return self.locator.nonsingular(v0, v1)


def _ticks_in_view(axes) -> None:
    """Every axis' ticks through ``_InView`` (shared axes share their locators: wrapped once)."""
    for ax in axes:
        for axis in (ax.xaxis, ax.yaxis):
            for locator, setter in ((axis.get_major_locator(), axis.set_major_locator),
                                    (axis.get_minor_locator(), axis.set_minor_locator)):
                if not isinstance(locator, (_InView, NullLocator)):
                    setter(_InView(locator))


def _plain_log_labels(axes) -> None:
    """matplotlib's own log tick labels, as ``_PlainLogFormatter`` writes them."""
    for ax in axes:
        for axis in (ax.xaxis, ax.yaxis):
            for formatter, setter in ((axis.get_major_formatter(), axis.set_major_formatter),
                                      (axis.get_minor_formatter(), axis.set_minor_formatter)):
                if type(formatter) is LogFormatterSciNotation:
                    setter(_PlainLogFormatter(base=formatter._base, labelOnlyBase=formatter.labelOnlyBase,
                                              minor_thresholds=formatter.minor_thresholds,
                                              linthresh=formatter._linthresh))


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


_SUPERSCRIPTS = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def _largest(names: list[str], size: Callable[[str], float | None]) -> list[str]:
    """``names`` when they fit in ``MAX_PANELS``, else the ``MAX_PANELS`` of largest
    ``size`` (NaN or ``None``: smallest), in their own order."""
    if len(names) <= MAX_PANELS:
        return names

    def key(name):
        value = size(name)
        return value if value is not None and not math.isnan(value) else -math.inf

    kept = set(sorted(names, key=key, reverse=True)[:MAX_PANELS])
    return [name for name in names if name in kept]


def _of(shown: list, every: list, what: str) -> str:
    """The title's note when a figure shows only some of its panels."""
    return "" if len(shown) == len(every) else f" ({len(shown)} of {len(every)} {what}; the tables have every one)"


def _largest_value(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None and not math.isnan(v)]
    return max(kept) if kept else None


def _peak(curve: Curve) -> float | None:
    drawn = curve.peak[~np.isnan(curve.peak)]
    return float(drawn.max()) if drawn.size else None


def unit_text(unit: str) -> str:
    """A recorded unit as it is printed: 'm^2/s' -> 'm²/s', 'kg m^-1' -> 'kg m⁻¹'."""
    return re.sub(r"\^(-?\d+)", lambda m: m.group(1).translate(_SUPERSCRIPTS), unit or "")


def _label(name: str, units: dict[str, str], shown: str | None = None) -> str:
    """An axis label: ``shown`` (by default the name) with the name's unit, '[m²]', where
    the description records one."""
    shown = name if shown is None else shown
    return f"{shown} [{unit_text(units[name])}]" if units.get(name) else shown


def _count(value: float, _=None) -> str:
    """A count on an axis, as an integer: 2,000, 50k, 10M (never 2×10³)."""
    for start, size, suffix in ((1e6, 1e6, "M"), (1e4, 1e3, "k")):
        if value >= start:
            return f"{value / size:,.0f}{suffix}"
    return f"{value:,.0f}" if value >= 1 else f"{value:g}"


def _count_axis(ax) -> None:
    """A log x axis of counts (function evaluations): plain integers, no minor labels
    (matplotlib labels every minor tick of a narrow axis in scientific notation,
    '2×10³3×10³4×10³', which overlaps); at 1, 2 and 5 of each decade on an axis of a decade
    or so, 1 and 3 on one of two, each power of ten on a wider one."""
    low, high = sorted(ax.get_xlim())
    decades = math.log10(high / low) if low > 0 else 99
    subs = (1.0, 2.0, 5.0) if decades <= 1.3 else (1.0, 3.0) if decades <= 2.3 else (1.0,)
    ax.xaxis.set_major_locator(LogLocator(base=10, subs=subs, numticks=5))  # at most ~5 powers: wide labels
    ax.xaxis.set_major_formatter(FuncFormatter(_count))
    ax.xaxis.set_minor_formatter(NullFormatter())


def _limits(ax, xs: list[np.ndarray], ys: list[np.ndarray], xmargin: float = 0.05, ymargin: float = 0.05) -> None:
    """The axes' ranges from these values only (the sound runs'), with a margin; what else
    is drawn is clipped to them."""
    def span(values, margin):
        values = [v[np.isfinite(v)] for v in values]
        values = [v for v in values if v.size]
        if not values:
            return None
        low, high = min(float(v.min()) for v in values), max(float(v.max()) for v in values)
        pad = (high - low) * margin or max(abs(high), 1.0) * margin
        return low - pad, high + pad
    ax.autoscale(False)
    for found, setter in ((span(xs, xmargin), ax.set_xlim), (span(ys, ymargin), ax.set_ylim)):
        if found is not None:
            setter(*found)


def _data_limits(ax, paths: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """The axes' data limits from these paths only (the sound runs'), for an equal-aspect
    panel that adjusts its limits to its box: what else is drawn is clipped to them."""
    ax.ignore_existing_data_limits = True  # the next update replaces the limits
    for x, y in paths:
        xy = np.column_stack([x, y])
        xy = xy[np.isfinite(xy).all(axis=1)]
        if len(xy):
            ax.update_datalim(xy)
    ax.autoscale_view()


def _sound(views: list[RunView]) -> list[RunView]:
    """The runs that set the axes' ranges: those that finished without a singularity (all of
    them where none did)."""
    return [v for v in views if v.sound] or views


def work_precision(entries: list[dict], model: str, label: Callable[[dict], str] = variant,
                   colors: dict[str, str] | None = None, units: dict[str, str] | None = None) -> Figure:
    """max |drift measure| against function evaluations, one line per ``label`` (by default
    per formulation) over its tolerance ladder (down and to the left is better)."""
    runs = [e for e in entries if section_of(e) == model and e["status"] == "ok" and e["cost"]["nfev"]]
    every = list(dict.fromkeys(name for e in entries if section_of(e) == model for name in e["residuals"]))
    names = _largest(every, lambda name: _largest_value(e["residuals"][name]["max"] for e in entries
                                                        if section_of(e) == model and name in e["residuals"]))
    fig = Figure(figsize=(5 * max(1, len(names)), 4.6))
    axes = fig.subplots(1, max(1, len(names)), squeeze=False)[0]
    style = _Styles(colors, [(label(e), variant(e)) for e in runs])
    for ax, name in zip(axes, names):
        for line_label in dict.fromkeys(map(label, runs)):
            line = sorted((e["cost"]["nfev"], max(e["residuals"][name]["max"] or 0, FLOOR))
                          for e in runs if label(e) == line_label and name in e["residuals"])
            if line:
                ax.loglog(*zip(*line), marker="o", ms=4, label=line_label, **style(line_label))
        panel(ax, "function evaluations (count; k: 1,000, M: 1,000,000)", _label(name, units or {}, f"max |{name}|"),
              name)
        if ax.has_data():
            _count_axis(ax)
    return finish(fig, axes, f"{model}: work-precision{_of(names, every, 'drift measures, the largest')}")


def residuals_in_time(views: list[RunView], model: str, colors: dict[str, str] | None = None) -> Figure:
    """|drift measure|(t) on log-log axes, the runs overlaid (one tolerance)."""
    every = list(dict.fromkeys(name for v in views for name in v.residuals))
    names = _largest(every, lambda name: _largest_value(_peak(v.residuals[name]) for v in views if name in v.residuals))
    fig = Figure(figsize=(5 * max(1, len(names)), 4.6))
    axes = fig.subplots(1, max(1, len(names)), squeeze=False)[0]
    style = _Styles(colors, [(v.label, v.variant) for v in views])
    for ax, name in zip(axes, names):
        for v in (v for v in views if name in v.residuals):  # a section's runs may measure different things
            curve = v.residuals[name]
            keep = (curve.t > 0) & np.isfinite(curve.t) & np.isfinite(curve.peak)  # NaN samples are not drawn
            ax.loglog(curve.t[keep], np.maximum(curve.peak[keep], FLOOR), lw=0.6, alpha=0.5, **style(v.label))
            ax.loglog(curve.t[keep], np.maximum(np.maximum.accumulate(curve.peak[keep]), FLOOR), lw=1.5,
                      label=v.label, **style(v.label))
        left = max(v.t_end for v in views) * 1e-4  # past the first steps
        if math.isfinite(left) and left > 0 and ax.has_data():
            ax.set_xlim(left=left)
        panel(ax, "t [s]", _label(name, views[0].units, f"|{name}| (thin), its running max"), name)
    rtols = sorted({v.rtol for v in views})
    return finish(fig, axes, f"{model}: drift in time, rtol {', '.join(rtols)}"
                             f"{_of(names, every, 'drift measures, the largest')}")


def trajectories(views: list[RunView], model: str, colors: dict[str, str] | None = None) -> Figure:
    """The motion: the paths of the model's described trail points (left, to scale), each
    coordinate against time (right) and, per closed-form comparison that applies to a run
    (``analyze.references``), the field's error against it."""
    every = list(dict.fromkeys(c for v in views for c in v.coordinates if c != "t"))  # runs may differ in them
    coordinates = every[:MAX_PANELS]
    compared = list(dict.fromkeys(name for v in views for name in v.references))
    paths = any(v.paths for v in views)
    rows = len(coordinates) + len(compared)
    fig = Figure(figsize=(12 if paths else 9, max(4.5, 1.6 * rows + 1.2)))
    grid = fig.add_gridspec(1, 2 if paths else 1, width_ratios=[1, 1.3] if paths else None)
    style = _Styles(colors, [(v.label, v.variant) for v in views])
    sound = _sound(views)  # a run that failed or met a singularity is drawn, clipped, but sets no range
    axes = []
    if paths:
        ax = fig.add_subplot(grid[0, 0])
        for v in views:
            for x, y in v.paths.values():
                ax.plot(x, y, lw=1, label=v.label, **style(v.label))
        unit = f" [{unit_text(views[0].path_unit)}]" if views[0].path_unit else ""
        ax.set_xlabel(f"x{unit}")
        ax.set_ylabel(f"y{unit} (down)" if views[0].y_down else f"y{unit}")
        _data_limits(ax, [xy for v in sound for xy in v.paths.values()])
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
        for v in (v for v in views if name in v.coordinates):
            ax.plot(v.coordinates["t"], v.coordinates[name], lw=0.8, label=v.label, **style(v.label))
        _limits(ax, [v.coordinates["t"] for v in views if name in v.coordinates],
                [v.coordinates[name] for v in sound if name in v.coordinates], xmargin=0.0)
        ax.set_ylabel(_label(name, next(v.units for v in views if name in v.coordinates)))
        ax.grid(True, alpha=0.3)
        axes.append(ax)
    for i, name in enumerate(compared, start=len(coordinates)):
        ax = fig.add_subplot(column[i], sharex=shared)
        for v in (v for v in views if name in v.references):
            field, curve = v.references[name]
            ax.semilogy(curve.t, np.maximum(curve.peak, FLOOR), lw=0.8, label=v.label, **style(v.label))
        ax.set_ylabel(_label(field, views[0].units, f"|{field} − {field}_exact|"))
        ax.grid(True, alpha=0.3)
        axes.append(ax)
    axes[-1].set_xlabel("t [s]")
    return finish(fig, axes, f"{model}: trajectories{_of(coordinates, every, 'coordinates, the first')}")
