"""The report's figures are laid out by ``analyze.figures.lay_out`` (measured once per figure,
not by matplotlib's constrained layout on every draw: docs/benchmarks.md): every figure the
report draws, drawn as the report draws it, has every text inside the figure and none over
another axes' text or box, nor over the legend; and a figure whose labels leave no room is
left to constrained layout. On 2 s runs of the pendulum and the double pendulum (a path to
scale beside stacked coordinates; five drift measures side by side)."""

import io

import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.layout_engine import ConstrainedLayoutEngine

import analyze
from analyze import figures, report
from simulate import Run, record

DPI = 90  # the report's


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    folder = tmp_path_factory.mktemp("runs")
    for model in ("pendulum", "double-pendulum"):
        for formulation in ("acceleration", "projection", "velocity-naive"):
            run = Run(model=model, formulation=formulation, rtol=1e-6, duration=2.0)
            record(run, folder / run.base_filename())
    recordings = analyze.load_all([folder])
    drifts = [analyze.measure(r) for r in recordings]
    entries = [analyze.run_summary(r, d) for r, d in zip(recordings, drifts)]
    return report._figure_plan([figures.view(r, d) for r, d in zip(recordings, drifts)], entries)


def _pieces(fig, renderer):
    """(owner, what, box) of every text drawn: an axes' index or "figure"."""
    found = []
    for i, ax in enumerate(fig.axes):
        texts = [("title", ax.title), ("x label", ax.xaxis.label), ("y label", ax.yaxis.label),
                 ("x offset", ax.xaxis.offsetText), ("y offset", ax.yaxis.offsetText)]
        texts += [(f"tick label {tick.label1.get_text()!r}", tick.label1)
                  for axis in (ax.xaxis, ax.yaxis) for tick in axis._update_ticks()]  # the ticks a draw draws
        found += [(i, what, text.get_window_extent(renderer)) for what, text in texts
                  if text.get_visible() and text.get_text()]
    found += [("figure", "title", t.get_window_extent(renderer)) for t in fig.texts if t.get_text()]
    found += [("figure", "legend", legend.get_window_extent(renderer)) for legend in fig.legends]
    return found


def _clashes(fig, dpi: float) -> list[str]:
    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    width, height = fig.bbox.width, fig.bbox.height
    pieces = _pieces(fig, renderer)
    boxes = [ax.get_window_extent(renderer) for ax in fig.axes]
    found = [f"{owner} {what} leaves the figure" for owner, what, box in pieces
             if box.x0 < -1 or box.y0 < -1 or box.x1 > width + 1 or box.y1 > height + 1]
    found += [f"{owner} {what} over axes {i}" for owner, what, box in pieces for i, other in enumerate(boxes)
              if owner != i and box.overlaps(other)]
    found += [f"{a} {what_a} over {b} {what_b}" for k, (a, what_a, box_a) in enumerate(pieces)
              for b, what_b, box_b in pieces[k + 1:] if a != b and box_a.overlaps(box_b)]
    return found


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
@pytest.mark.parametrize("dpi", [DPI, 200])  # the report's; a notebook's savefig at 200: positions are fractions
def test_every_figure_of_the_report_has_its_texts_inside_and_apart(plan, dpi):
    assert len(plan) == 6
    for _, name, _, draw in plan:
        fig = draw()
        assert fig.get_layout_engine() is None, name  # laid out by lay_out, not left to constrained layout
        assert _clashes(fig, dpi) == [], (name, dpi)


def test_a_legend_that_leaves_no_room_is_left_to_constrained_layout():
    """A legend taller than its figure (a sweep of 240 rows, each a line of its own): no
    placement leaves the panel any height. The figure is left to constrained layout, as every
    figure was before, which cannot place it either (and says so): it is drawn, as it was."""
    entries = [{"model": "m", "status": "ok", "formulation": "acceleration", "options": {}, "file": f"row {n}",
                "cost": {"nfev": 1000 * (n + 1)}, "residuals": {"a_residual": {"max": 10.0 ** -(n % 10)}}}
               for n in range(240)]
    fig = figures.work_precision(entries, "m", label=lambda e: e["file"])
    assert isinstance(fig.get_layout_engine(), ConstrainedLayoutEngine)
    with pytest.warns(UserWarning, match="constrained_layout not applied"):
        fig.savefig(io.BytesIO(), format="png", dpi=DPI)
