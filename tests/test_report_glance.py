"""Issue 25 item 3, a report read at a glance: a verdict table and a table of contents at the
top, units from the model description on every axis, header and number, a failed or singular
run that sets no axis range, one colour per formulation in every report, counts as integers,
the fixed-step column header, reasons cut at a word, tick labels that do not overlap; and the
page as a person sees it, in headless Chromium. On a handful of 2 s pendulum runs."""

import html
import io
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import TABLEAU_COLORS

import analyze
from analyze import cli as analyze_cli
from analyze import figures, report
from analyze.summary import terminal_table
from simulate import Run, record
from simulate.models import MODELS

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")
needs_chromium = pytest.mark.skipif(not CHROMIUM.exists() and os.environ.get("CI") != "true",
                                    reason=f"needs Debian's chromium at {CHROMIUM}: apt-get install chromium")
VARIANTS = [("acceleration", {}), ("projection", {}), ("baumgarte", {}), ("velocity-naive", {}),
            ("velocity-naive", {"on_singular": "lstsq"})]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The pendulum for 2 s: four formulations at two tolerances (velocity-naive fails at once;
    carried on by least squares it leaves the circle), and RATTLE at a fixed step."""
    folder = tmp_path_factory.mktemp("runs")
    for formulation, options in VARIANTS:
        for rtol in (1e-4, 1e-7):
            run = Run(model="pendulum", formulation=formulation, formulation_options=options, rtol=rtol, duration=2.0)
            record(run, folder / run.base_filename())
    rattle = Run(model="pendulum", formulation="rattle", formulation_options={"step": 0.01}, duration=2.0)
    record(rattle, folder / rattle.base_filename())
    return folder


@pytest.fixture(scope="module")
def written(runs, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    assert analyze_cli.main(["report", str(runs), "--out", str(out)]) == 0
    entries = json.loads((out / "summary.json").read_text())
    return out, entries, (out / "report.md").read_text(), (out / "report.html").read_text()


def markdown_tables(markdown: str) -> list[tuple[str, list[str], list[list[str]]]]:
    """(the heading above it, header, rows) of every table in report.md."""
    found, heading = [], ""
    lines = markdown.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("#"):
            heading = lines[i].lstrip("# ")
        if lines[i].startswith("| ") and i + 1 < len(lines) and lines[i + 1].startswith("| ---"):
            cells = lambda line: [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]  # noqa: E731
            header, rows = cells(lines[i]), []
            i += 2
            while i < len(lines) and lines[i].startswith("| "):
                rows.append(cells(lines[i]))
                i += 1
            found.append((heading, header, rows))
            continue
        i += 1
    return found


def test_the_report_opens_with_a_verdict_table_then_its_contents(written):
    out, entries, markdown, page = written
    headings = re.findall(r"^(#+) (.*)$", markdown, re.M)
    assert headings[0] == ("#", "driftlab drift report") and headings[1][1].startswith("Verdict")
    assert markdown.index("**Contents**") < markdown.index(f"## {headings[2][1]}")  # the contents come next
    heading, header, rows = markdown_tables(markdown)[0]
    assert heading.startswith("Verdict") and header[:3] == ["model", "constraint or conserved quantity", "kept best by"]
    by_measure = {row[1]: row for row in rows}
    # projection keeps both constraints to round-off: it (and RATTLE, which holds them too) keeps them best
    for name, unit in (("position_residual", "m²"), ("velocity_residual", "m²/s")):
        row = by_measure[f"{name} [{unit}]"]
        assert "projection" in row[2] and row[3].startswith("≤ ") and row[3].endswith(f"{unit} (round-off)"), row
        assert "velocity-naive (on_singular=lstsq)" in row[5] and "past a singularity" in row[5], row
    worst = {e["formulation"]: e for e in entries if e["status"] == "ok"}
    assert worst["velocity-naive"]["residuals"]["position_residual"]["max"] > 1e-2  # it is lost indeed
    # the run that failed: its reason, cut at a word boundary
    failed = by_measure["(the runs themselves)"][5]
    reason = next(e["reason"] for e in entries if e["status"] == "failed")
    shown = re.search(r"every run failed: (.*?)(…|;|$)", html.unescape(failed))[1].replace("\\", "")
    assert reason.startswith(shown) and (len(shown) == len(reason) or reason[len(shown)] in " ,:;)"), (shown, reason)


def test_the_contents_link_to_every_section_in_both_files(written):
    _, _, markdown, page = written
    ids = re.findall(r'<h[1-4] id="([^"]+)"', page)
    assert len(ids) == len(set(ids))
    nav = re.search(r"<nav>(.*?)</nav>", page)[1]
    links = re.findall(r'href="#([^"]+)"', nav)
    sections = re.findall(r'<h2 id="([^"]+)"', page)
    assert links == sections[1:]  # every section after the verdict, in order
    md_links = re.findall(r"^- \[[^]]+\]\(#([^)]+)\)$", markdown, re.M)
    assert md_links == links
    # the anchors are the ones GitHub gives the headings of report.md (lower case, no punctuation)
    titles = re.findall(r"^## (.*)$", markdown, re.M)[1:]
    for title, anchor in zip(titles, md_links):
        plain = html.unescape(re.sub(r"\\(.)", r"\1", title.replace("`", "").replace("**", "")))
        assert anchor == re.sub(r"[^\w\- ]", "", plain.lower()).replace(" ", "-"), (title, anchor)


def test_every_table_header_and_number_carries_the_descriptions_unit(written):
    _, entries, markdown, _ = written
    units = MODELS["pendulum"].description["units"]
    assert units["position_residual"] == "m^2" and units["energy"] == "J"
    titles = [heading for heading, _, _ in markdown_tables(markdown)]
    assert "max |position_residual| [m²]" in titles and "max |velocity_residual| [m²/s]" in titles
    assert "max |energy_drift| [J]" in titles
    assert any(t.startswith("tension error max |R − R_exact| [N]") for t in titles), titles
    # the settings the runs share, with theirs: 'duration 2 s, ... length 1 m, mass 1 kg, g 9.81 m/s²'
    settings = re.search(r"^11 runs in .*$", markdown, re.M)[0]
    for shown in ("duration 2 s", "length 1 m", "mass 1 kg", "g 9.81 m/s²", "v0 1 m/s", "vx0 1 m/s", "y0 1 m"):
        assert shown in settings, (shown, settings)
    # the sentences' numbers: each max with its unit
    assert re.search(r"keeps `position_residual` to round-off \(max [\d.e+-]+ m²\)", markdown)
    assert re.search(r"`energy_drift` drift as .*?up to [\d.e+-]+ J by the end|bounded \(max [\d.e+-]+ J\)",
                     markdown) or "× rtol" in markdown


def test_the_figures_axes_carry_units(runs):
    recordings = [analyze.load(p) for p in sorted(runs.glob("*1e-07.mcap"))]
    recordings = [r for r in recordings if r.status == "ok"]
    drifts = [analyze.measure(r) for r in recordings]
    entries = [analyze.run_summary(r, d) for r, d in zip(recordings, drifts)]
    views = [figures.view(r, d) for r, d in zip(recordings, drifts)]
    labels = {ax.get_ylabel() for ax in figures.work_precision(entries, "pendulum",
                                                              units=report._units_of(entries)).axes}
    assert labels == {"max |position_residual| [m²]", "max |velocity_residual| [m²/s]", "max |energy_drift| [J]"}
    labels = {ax.get_ylabel() for ax in figures.residuals_in_time(views, "pendulum").axes}
    assert {label.split(" ")[0] + " " + label.split(" ")[-1] for label in labels} == {
        "|position_residual| [m²]", "|velocity_residual| [m²/s]", "|energy_drift| [J]"}, labels
    trajectory = figures.trajectories(views, "pendulum")
    assert trajectory.axes[0].get_xlabel() == "x [m]" and trajectory.axes[0].get_ylabel() == "y [m] (down)"
    assert {ax.get_ylabel() for ax in trajectory.axes[1:]} == {"x [m]", "y [m]", "|R − R_exact| [N]"}


def test_a_run_that_met_a_singularity_sets_no_axis_range(runs):
    """velocity-naive carried on by least squares leaves the circle: it is drawn, but the ranges
    are those of the runs that kept to it."""
    recordings = [analyze.load(p) for p in sorted(runs.glob("*1e-07.mcap"))]
    recordings = [r for r in recordings if r.status == "ok"]
    views = [figures.view(r, analyze.measure(r)) for r in recordings]
    singular = [v for v in views if not v.sound]
    sound = [v for v in views if v.sound]
    assert [v.variant for v in singular] == ["velocity-naive (on_singular=lstsq)"] and len(sound) == 3
    fig = figures.trajectories(views, "pendulum")
    fig.savefig(io.BytesIO(), format="png")  # lays it out: the equal aspect settles the path's limits
    path_ax, x_ax, y_ax = fig.axes[:3]
    stretched = 0
    for ax, name in ((x_ax, "x"), (y_ax, "y")):
        low = min(v.coordinates[name].min() for v in sound)
        high = max(v.coordinates[name].max() for v in sound)
        shown = sorted(ax.get_ylim())
        assert shown[0] >= low - 0.1 * (high - low) and shown[1] <= high + 0.1 * (high - low), (name, shown)
        stretched += any(v.coordinates[name].min() < shown[0] or v.coordinates[name].max() > shown[1]
                         for v in singular)
    assert stretched  # it would have stretched a panel
    sound_y = np.concatenate([y for v in sound for _, y in v.paths.values()])
    singular_y = np.concatenate([y for v in singular for _, y in v.paths.values()])
    top, bottom = sorted(path_ax.get_ylim())  # y points down: the larger limit is the bottom
    assert singular_y.max() > bottom >= sound_y.max()  # its fall past the circle is clipped


def test_a_formulation_has_the_same_colour_in_every_report(runs):
    """The palette is keyed by formulation name: projection is the same green whichever runs a
    report has; a variant keeps its formulation's colour; unknown names get a fixed fallback."""
    one = figures.formulation_colors(["acceleration", "projection"])
    other = figures.formulation_colors(["projection", "baumgarte", "velocity-naive (on_singular=lstsq)", "ggl"])
    assert one["projection"] == other["projection"] == figures.PALETTE["projection"]
    assert other["velocity-naive (on_singular=lstsq)"] == figures.PALETTE["velocity-naive"]
    mujoco = figures.formulation_colors(["mujoco-euler", "mujoco-rk4", "projection"])
    again = figures.formulation_colors(["mujoco-rk4", "acceleration", "mujoco-euler"])
    assert mujoco["mujoco-euler"] == again["mujoco-euler"] and mujoco["mujoco-rk4"] == again["mujoco-rk4"]
    assert mujoco["mujoco-euler"] != mujoco["mujoco-rk4"]
    assert not {mujoco["mujoco-euler"], mujoco["mujoco-rk4"]} & set(figures.PALETTE.values())
    # the figures of two reports over different runs draw projection in its colour
    for pattern in ("*1e-04.mcap", "*projection*"):
        recordings = [analyze.load(p) for p in sorted(runs.glob(pattern))]
        recordings = [r for r in recordings if r.status == "ok"]
        drifts = [analyze.measure(r) for r in recordings]
        entries = [analyze.run_summary(r, d) for r, d in zip(recordings, drifts)]
        views = [figures.view(r, d) for r, d in zip(recordings, drifts)]
        fig = figures.residuals_in_time(views, "pendulum", figures.formulation_colors(map(figures.variant, entries)))
        colours = {line.get_label(): line.get_color() for ax in fig.axes for line in ax.get_lines()
                   if not line.get_label().startswith("_")}
        assert colours["projection"] == figures.PALETTE["projection"], colours


def test_the_palette_is_documented_and_the_readme_names_its_colours():
    documented = dict(re.findall(r"^\| `([\w-]+)` \| `(#[0-9a-f]{6})` \|", (ROOT / "docs/report.md").read_text(), re.M))
    assert documented == figures.PALETTE
    caption = re.search(r"\*From the report of `simulate study`.*?\*", (ROOT / "README.md").read_text(), re.S)[0]
    named = re.findall(r"`([\w-]+)`[^`(]*\((\w+)\)", caption)
    assert len(named) >= 3
    for formulation, colour in named:
        assert TABLEAU_COLORS[f"tab:{colour}"] == figures.PALETTE[formulation], (formulation, colour)


def test_counts_are_integers_and_the_text_has_no_raw_notation(written):
    _, entries, markdown, page = written
    assert "max_{" not in markdown and "max_{" not in page
    assert not re.search(r"\d(\.\d+)?e\+0*[1-5]\b", markdown.split("## Runs that did not finish")[0]), \
        re.findall(r".{40}\de\+0*[1-5]\b.{20}", markdown)
    for heading, _, rows in markdown_tables(markdown):
        if heading.startswith("function evaluations"):
            assert all(re.fullmatch(r"[\d,]+ \([\d,]+\)|", cell) for row in rows for cell in row[1:]), rows
    assert re.search(r"\b\d{1,3}(,\d{3})* function evaluations", markdown)
    assert report._g(103, 2) == "103" and report._g(20000.0, 3) == "20000" and report._g(1.5e-7, 2) == "1.5e-07"


def test_a_fixed_step_runs_column_says_so(written):
    _, _, markdown, _ = written
    headers = {tuple(header) for heading, header, _ in markdown_tables(markdown) if heading.startswith("max |")}
    assert headers and all(any(h.startswith("fixed step (no rtol") for h in header) for header in headers), headers
    assert "rtol –" not in markdown and "(atol )" not in markdown
    assert all(re.fullmatch(r"run|fixed step \(no rtol; method fixed-step\)|rtol [\d.e-]+ \(method RK45, atol [\d.e-]+\)", h)
               for header in headers for h in header), headers


def test_a_failed_runs_reason_is_cut_at_a_word_in_the_terminal_table(written):
    _, entries, _, _ = written
    table = terminal_table(entries)
    reason = next(e["reason"] for e in entries if e["status"] == "failed")
    assert len(reason) > 80  # long enough to be cut
    shown = re.search(re.escape(reason[:30]) + r".*?…", table)[0][:-1]
    assert reason.startswith(shown) and reason[len(shown)] in " ,;:", (shown, reason)  # a word ends there


def _overlaps(fig) -> list[tuple[str, str]]:
    """Pairs of visible tick labels of one axis whose boxes overlap, once the figure is drawn."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)  # as savefig renders it
    canvas.draw()
    renderer = canvas.get_renderer()
    found = []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            low, high = sorted(axis.get_view_interval())
            labels = [t for t in axis.get_ticklabels(minor=False) + axis.get_ticklabels(minor=True)
                      if t.get_visible() and t.get_text()]
            boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in labels]
            boxes = [(text, box) for text, box in boxes if box.width > 0]
            for i, (a, box_a) in enumerate(boxes):
                for b, box_b in boxes[i + 1:]:
                    if box_a.overlaps(box_b):
                        found.append((a, b))
    return found


@pytest.mark.parametrize("span", [1.2, 4.0, 400.0, 1e5])
def test_tick_labels_never_overlap_and_counts_read_as_integers(span):
    """Work-precision panels over counts from a fraction of a decade (2,000 to 2,400: matplotlib
    labelled its minor ticks '2×10³' side by side) to five decades."""
    entries = [{"model": "m", "status": "ok", "formulation": f, "options": {}, "file": f"{f}{n}",
                "cost": {"nfev": int(2000 * span ** (n / 4))},
                "residuals": {"a_residual": {"max": 10.0 ** -n}}}
               for f in ("acceleration", "projection") for n in range(5)]
    fig = figures.work_precision(entries, "m", units={"a_residual": "m^2"})
    assert _overlaps(fig) == []
    ticks = [t.get_text() for ax in fig.axes for t in ax.xaxis.get_ticklabels() if t.get_text()]
    assert ticks and all(re.fullmatch(r"\d{1,3}(,\d{3})*[kM]?", t) for t in ticks), ticks


def test_the_reports_figures_have_no_overlapping_tick_labels(runs):
    recordings = [r for r in analyze.load_all([runs])]
    drifts = [analyze.measure(r) for r in recordings]
    entries = [analyze.run_summary(r, d) for r, d in zip(recordings, drifts)]
    views = [figures.view(r, d) for r, d in zip(recordings, drifts)]
    grouping = report.group(entries, "pendulum")
    chosen = report._representative(views, grouping, entries)
    colors = figures.formulation_colors(map(figures.variant, entries))
    for fig in (figures.work_precision(entries, "pendulum", colors=colors, units=report._units_of(entries)),
                figures.residuals_in_time(chosen, "pendulum", colors), figures.trajectories(chosen, "pendulum", colors)):
        assert _overlaps(fig) == [], fig.get_suptitle()


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
@needs_chromium
def test_the_page_as_a_reader_sees_it(written, tmp_path):
    """In headless Chromium: the verdict table is on the first screen, each contents link takes
    the reader to its section, and every figure loads."""
    from playwright.sync_api import sync_playwright

    out, _, _, _ = written
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=["--headless", "--no-sandbox",
                                                                                  "--disable-gpu"])
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto((out / "report.html").as_uri(), wait_until="load")
            page.screenshot(path=str(tmp_path / "top.png"))
            top = page.evaluate("document.querySelector('table').getBoundingClientRect().top")
            assert top < 900  # the verdict is what the reader sees first
            first = page.evaluate("document.querySelector('table').rows[0].cells[2].textContent")
            assert first == "kept best by"
            links = page.evaluate("Array.from(document.querySelectorAll('nav a')).map(a => a.getAttribute('href'))")
            assert links
            for href in links:
                page.click(f"nav a[href='{href}']")
                where = page.evaluate(f"document.getElementById('{href[1:]}').getBoundingClientRect().top")
                assert abs(where) < 5 or page.evaluate("window.innerHeight + window.scrollY "
                                                       ">= document.body.scrollHeight - 2"), (href, where)
                page.evaluate("window.scrollTo(0, 0)")
            images = page.evaluate("Array.from(document.images).map(i => [i.complete, i.naturalWidth])")
            assert images and all(done and width > 100 for done, width in images)
        finally:
            browser.close()


def test_every_built_in_models_path_is_labelled_in_its_descriptions_length_unit():
    """The path panel's unit comes from the description: the trail point's fields (x, y in m),
    else the geometry's size, a length, when all it names share a unit (the slider-crank's
    1 + crank_length, in m); else none."""
    from analyze.description import describe

    for name, model in MODELS.items():
        description = describe(model.description, model.fields)
        # the heavy top's apex is a formula of its quaternion and its size mixes sqrt(kg m²/kg)
        # with a length: the description does not say, and nothing is derived
        assert figures._path_unit(description) == ("" if name == "heavy-top" else "m"), name
    crank = MODELS["slider-crank"].description
    assert crank["geometry"]["size"] == "crank_length + 1" or "crank_length" in crank["geometry"]["size"]
