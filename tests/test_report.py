"""``analyze report`` and ``analyze summary`` on a reduced study: the page renders in a real
browser with every figure, summary.json agrees with a reader that shares no code with the
simulator or the analysis, and the report says which formulation keeps which constraint."""

import io
import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
from plain_mcap import read_with_plain_mcap

import analyze
from analyze import cli as analyze_cli
from analyze import references

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """``simulate study`` with a shorter ladder and horizons, then ``analyze report`` on it."""
    from simulate import cli as simulate_cli
    from simulate import study as study_module

    recordings = tmp_path_factory.mktemp("recordings")
    out = tmp_path_factory.mktemp("report")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(study_module, "RTOL_LADDER", (1e-4, 1e-7))
        patch.setattr(study_module, "HORIZONS", {"pendulum": 10.0, "vehicle": 20.0})
        assert simulate_cli.main(["study", "--models", "pendulum,vehicle", "--out", str(recordings)]) == 0
    assert analyze_cli.main(["report", str(recordings), "--out", str(out)]) == 0
    return recordings, out


def test_report_files_are_written_atomically_and_self_contained(study):
    recordings, out = study
    assert sorted(p.name for p in out.iterdir()) == ["figures", "report.html", "report.md", "summary.json"]
    page = (out / "report.html").read_text()
    sources = re.findall(r'<img[^>]* src="([^"]*)"', page)
    assert len(sources) == 6 and all(s.startswith("data:image/png;base64,") for s in sources)
    assert not re.search(r'(src|href)="(https?:)?//', page)  # nothing to fetch: readable offline
    markdown = (out / "report.md").read_text()
    linked = re.findall(r"!\[[^]]*\]\((figures/[^)]+\.png)\)", markdown)
    assert len(linked) == 6 and all((out / p).read_bytes().startswith(b"\x89PNG") for p in linked)
    assert not list(out.rglob("*.tmp"))


def open_in_chromium(page_path):
    """Load the page in headless Chromium with every non-local request refused: what loaded."""
    from playwright.sync_api import sync_playwright

    fetched = []

    def route(route):
        fetched.append(route.request.url)
        return route.continue_() if route.request.url.startswith(("file:", "data:")) else route.abort()

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page()
            page.route("**/*", route)
            page.goto(Path(page_path).as_uri(), wait_until="load")
            images = page.evaluate("Array.from(document.images)"
                                   ".map(i => [i.complete, i.naturalWidth, i.naturalHeight])")
            headings = page.evaluate("Array.from(document.querySelectorAll('h2')).map(h => h.textContent)")
            tables = page.evaluate("document.querySelectorAll('table').length")
        finally:
            browser.close()
    return images, headings, tables, [url for url in fetched if not url.startswith(("file:", "data:"))]


# Skipped locally without chromium; mandatory under CI=true, where a missing browser must fail.
needs_chromium = pytest.mark.skipif(not CHROMIUM.exists() and os.environ.get("CI") != "true",
                                    reason=f"needs Debian's chromium at {CHROMIUM}: apt-get install chromium "
                                           "(.ci/run installs it)")


@needs_chromium
def test_report_renders_every_figure_in_headless_chromium(study):
    _, out = study
    images, headings, tables, remote = open_in_chromium(out / "report.html")
    assert len(images) == 6 and all(complete and w > 100 and h > 100 for complete, w, h in images), images
    assert remote == []
    assert "Which formulation keeps which constraint, at what cost" in headings and tables >= 10


@pytest.mark.slow
@needs_chromium
def test_the_full_studys_report_renders(full_study, tmp_path):
    """``simulate study`` as it is (every built-in model, 326 runs), then its report in the browser:
    a section per model, each with its three figures."""
    from simulate.models import MODELS

    assert analyze_cli.main(["report", str(full_study), "--out", str(tmp_path / "report")]) == 0
    images, headings, tables, remote = open_in_chromium(tmp_path / "report" / "report.html")
    assert len(images) == 3 * len(MODELS) and all(complete and w > 100 and h > 100 for complete, w, h in images), images
    assert remote == [] and tables >= 10
    assert all(any(name in heading for heading in headings) for name in MODELS), headings
    entries = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert len(entries) == 326 and {entry["model"] for entry in entries} == set(MODELS)
    for e in entries:
        if (e["model"], e["formulation"]) == ("pendulum", "acceleration"):
            growth = e["residuals"]["position_residual"]["growth"]
            assert 1.4 < growth["p"] < 2.5 and growth["r2"] > 0.95, (e["file"], growth)


# -- a reader of its own: plain mcap + protobuf, residual formulas written here -------------

def read_plain(path):
    _, _, names, rows, _, metadata = read_with_plain_mcap(path)
    columns = dict(zip(names, rows.astype(float).reshape(len(rows), len(names)).T))
    return columns, metadata["run"]


def residuals_by_hand(c, meta):
    p = {k.split(".", 1)[1]: float(v) for k, v in meta.items() if k.startswith("parameter.")}
    if meta["model"] == "pendulum":
        energy = 0.5 * p["mass"] * (c["vx"] ** 2 + c["vy"] ** 2) - p["mass"] * p["g"] * c["y"]
        return {"position_residual": c["x"] ** 2 + c["y"] ** 2 - p["length"] ** 2,
                "velocity_residual": c["x"] * c["vx"] + c["y"] * c["vy"], "energy_drift": energy - energy[0]}
    th, a, w, h = c["theta"], c["alpha"], c["omega"], p["wheelbase"] / 2
    return {"rear_axle_residual": np.sin(th) * c["vx"] + np.cos(th) * c["vy"] + h * w,
            "front_axle_residual": np.sin(th + a) * c["vx"] + np.cos(th + a) * c["vy"] - h * np.cos(a) * w}


def test_summary_json_matches_residuals_recomputed_by_an_independent_reader(study):
    recordings, out = study
    entries = json.loads((out / "summary.json").read_text())
    # ggl: pendulum only; the fixed-step formulation once per model (rattle, lagrange-dalembert)
    assert len(entries) == len(list(recordings.glob("*.mcap"))) == (6 * 2 + 1 + 1) + (5 * 2 + 1 + 1)
    for entry in entries:
        columns, meta = read_plain(recordings / entry["file"])
        assert entry["status"] == meta["status"] and entry["samples"] == len(columns["t"])
        assert entry["cost"]["nfev"] == float(meta["stats.nfev"])
        assert entry["cost"]["steps"] == float(meta["stats.steps"])
        if not len(columns["t"]):
            assert all(r["max"] is None for r in entry["residuals"].values())
            continue
        mine = residuals_by_hand(columns, meta)
        assert set(mine) == set(entry["residuals"])
        for name, r in mine.items():
            got = entry["residuals"][name]
            expected = {"max": np.max(np.abs(r)), "final": r[-1], "rms": np.sqrt(np.mean(r**2))}
            for key, value in expected.items():
                # the recording's formula sums its terms in sympy's order (-length**2 + x**2 + y**2):
                # the same value to the round-off of its O(1) terms, 4 eps
                assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-15), (entry["file"], name, key)
            recorded = columns.get(name, columns.get("energy", r) - columns.get("energy", r)[0])
            assert np.max(np.abs(recorded - r)) <= 1e-12 * max(1.0, np.max(np.abs(r)))
        assert entry["recorded_residuals_agree"] is True


def test_acceleration_growth_exponents_come_with_their_fit_quality(study):
    _, out = study
    entries = json.loads((out / "summary.json").read_text())
    accel = [e for e in entries if e["model"] == "pendulum" and e["formulation"] == "acceleration"]
    assert len(accel) == 2
    for e in accel:
        growth = e["residuals"]["position_residual"]["growth"]
        low, high = growth["ci"]
        assert low < growth["p"] < high and growth["p"] > 0.5 and 0 <= growth["r2"] <= 1  # it grows; how well
    projection = [e for e in entries if e["formulation"] == "projection"]
    assert all(r["max"] < 1e-12 for e in projection for n, r in e["residuals"].items() if n != "energy_drift")
    assert all(set(e["reference_errors"]) == {"tension_error"} for e in entries
               if e["model"] == "pendulum" and e["samples"])
    assert all(e["reference_errors"] == {} for e in entries if e["model"] == "vehicle")  # it names no closed form


def test_acceleration_level_pendulum_drifts_as_a_power_law_over_a_long_run(tmp_path):
    """On the study's 100 s (50 periods) the envelope of x²+y²−l² is a clean power law."""
    from simulate import Run, record

    path = tmp_path / "long.mcap"
    record(Run(model="pendulum", rtol=1e-6, atol=1e-9, duration=100.0), path)
    frame = analyze.residuals(analyze.load(path))
    law = analyze.growth_law(frame["t"], frame["position_residual"])
    assert 1.5 < law.p < 2.3 and law.ci[1] - law.ci[0] < 0.2 and law.r2 > 0.95


def test_report_says_which_formulation_keeps_which_constraint_at_what_cost(study):
    _, out = study
    markdown = (out / "report.md").read_text()
    said = dict(re.findall(r"^- \*\*(\w+, [^*]+)\*\* (.*)$", markdown, flags=re.M))
    assert re.search(r"lets `position_residual` drift as t\^p, p = [\d.]+( to [\d.]+)? \(R² ≥ 0\.9\d\)",
                     said["pendulum, acceleration"])
    assert "keeps `position_residual` to round-off" in said["pendulum, projection"]
    assert "keeps `rear_axle_residual` to round-off" in said["vehicle, projection"]
    assert re.search(r"(keeps|holds) `velocity_residual`", said["pendulum, velocity"])
    assert "loses `position_residual`" in said["pendulum, velocity-naive (on_singular=lstsq)"]
    assert "× the function evaluations of `acceleration`" in said["pendulum, baumgarte"]
    # the velocity level's failure, in the failed runs' own words
    assert "rank 4 of 5" in markdown and "rank 6 of 8" in markdown and "nothing determines R" in markdown


# -- the summary command: the same entries, one code path --------------------------------------

def test_summary_json_is_the_reports_summary(study, capsys):
    recordings, out = study
    assert analyze_cli.main(["summary", str(recordings), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads((out / "summary.json").read_text())
    assert analyze_cli.main(["summary", str(recordings)]) == 0
    table = capsys.readouterr().out
    assert table.startswith("pendulum:") and "\nvehicle:" in table
    assert "position p [95% CI] R²" in table and "rear axle max" in table
    assert "file" in table.splitlines()[1] and "reason" in table.splitlines()[1]
    assert "is singular (rank 4 of 5" in table  # a failed run's reason, in the table


def test_python_api_flattens_the_same_entries(study):
    recordings, _ = study
    table = analyze.summarize(analyze.load_all([recordings]))
    assert {"residuals.position_residual.max", "residuals.position_residual.growth.p", "cost.nfev",
            "reference_errors.tension_error.max"} <= set(table.columns)


@pytest.mark.parametrize("case", ["missing", "not-mcap", "unwritable-out"])
def test_bad_input_is_one_line_and_exit_2(case, cli, study, tmp_path):
    recordings, _ = study
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    args = {"missing": [str(tmp_path / "nothing.mcap"), "--out", str(tmp_path / "r")],
            "not-mcap": [str(junk), "--out", str(tmp_path / "r")],
            "unwritable-out": [str(recordings), "--out", str(blocker / "report")]}[case]
    result = cli("analyze", "report", *args)
    assert result.returncode == 2, result.stderr
    assert result.stderr.startswith("analyze: error: ") and len(result.stderr.strip().splitlines()) == 1
    assert "Traceback" not in result.stderr
    assert blocker.read_text() == "a file, not a folder"


# -- the metrics, on data whose answer is known -------------------------------------------------

def test_growth_law_recovers_a_power_law():
    t = np.linspace(0, 100, 20001)
    law = analyze.growth_law(t, 3e-6 * t**1.5 * np.cos(40 * t) ** 2)  # oscillating under a t^1.5 envelope
    assert law.p == pytest.approx(1.5, abs=0.05) and law.ci[0] < law.p < law.ci[1] and law.r2 > 0.99
    assert analyze.growth_law(t, np.zeros_like(t)) is None  # zeros ignored: nothing left to fit
    flat = analyze.growth_law(t, np.full_like(t, 1e-16))
    assert flat.p == 0 and flat.ci == (0.0, 0.0)
    assert analyze.growth_law(t[:2], t[:2]) is None


def test_residual_stats():
    assert analyze.residual_stats([3.0, -4.0, 0.0, -1.0]) == {"max": 4.0, "final": -1.0,
                                                              "rms": math.sqrt(26 / 4)}


def test_a_recorded_residual_that_disagrees_is_reported(study):
    recordings, _ = study
    run = analyze.load(next(recordings.glob("pendulum_acceleration_*1e-07.mcap")))
    run.data["position_residual"] += 1e-6
    entry = analyze.run_summary(run)
    assert entry["recorded_residuals_agree"] is False
    assert entry["recorded_disagreement"]["position_residual"] == pytest.approx(1e-6, rel=1e-3)
    assert analyze.report.failures([entry]) == []


def test_exact_tension_only_for_a_pendulum_started_at_the_bottom(study, tmp_path):
    from simulate import Run, record

    path = tmp_path / "high.mcap"
    record(Run(model="pendulum", initial_state={"x": 0.6, "y": 0.8, "vx": 0.8, "vy": -0.6}, duration=1.0), path)
    assert analyze.reference_errors(analyze.load(path)) == {}
    recordings, _ = study
    bottom = analyze.load(next(recordings.glob("pendulum_ggl_*1e-07.mcap")))
    error = analyze.reference_errors(bottom)["tension_error"]
    assert error["relative"] < 1e-4 and error["field"] == "R" and error["unit"] == "N"


# -- the report never merges runs ------------------------------------------------------------

def markdown_table(markdown: str, model: str, title: str) -> tuple[list[str], dict[str, list[str]]]:
    """The header and the rows (label -> cells) of the table ``title`` in ``model``'s section."""
    section = markdown.split(f"\n## {model}\n", 1)[1].split("\n## ", 1)[0]
    lines = section.split(f"\n### {title}\n", 1)[1].strip().split("\n\n", 1)[0].splitlines()
    cells = [[c.strip() for c in line.strip("|").split(" | ")] for line in lines]
    return cells[0], {row[0]: row[1:] for row in cells[2:]}


def test_the_example_sweep_has_one_row_per_v0_and_formulation_and_a_cell_per_run(tmp_path):
    from simulate import cli as simulate_cli

    example = Path(__file__).resolve().parents[1] / "examples" / "sweep.toml"
    assert simulate_cli.main(["sweep", str(example), "--out", str(tmp_path / "sweep")]) == 0
    assert analyze_cli.main(["report", str(tmp_path / "sweep"), "--out", str(tmp_path / "report")]) == 0
    markdown = (tmp_path / "report" / "report.md").read_text()
    entries = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert len(entries) == 12
    header, rows = markdown_table(markdown, "pendulum", "max |position_residual| [m²]")
    # atol follows rtol (rtol x 1e-3), so the column says it once
    assert header == ["run", "rtol 0.0001 (atol 1e-07)", "rtol 1e-06 (atol 1e-09)", "rtol 1e-08 (atol 1e-11)"]
    assert set(rows) == {"acceleration, v0=1", "acceleration, v0=4", "projection, v0=1", "projection, v0=4"}
    for entry in entries:  # each run in its own cell, with its own number
        row = f"{entry['formulation']}, v0={entry['parameters']['v0']:g}"
        cell = rows[row][header.index(f"rtol {entry['rtol']:g} (atol {entry['atol']:g})") - 1]
        assert cell == f"{entry['residuals']['position_residual']['max']:.2g}", (entry["file"], cell)
    assert "12 runs in 4 rows, which differ in formulation, v0" in markdown
    said = dict(re.findall(r"^- \*\*(\w+, [^*]+)\*\* (.*)$", markdown, flags=re.M))
    assert {"pendulum, acceleration, v0=1", "pendulum, acceleration, v0=4", "pendulum, projection, v0=1",
            "pendulum, projection, v0=4"} == set(said)


def test_runs_that_differ_only_in_omega_are_two_rows_and_a_copy_a_third(tmp_path):
    from simulate import Run, record

    for omega in (5.0, 20.0):
        record(Run(model="pendulum", formulation="baumgarte", formulation_options={"omega": omega}, duration=2.0),
               tmp_path / "runs" / f"omega{omega:g}.mcap")
    (tmp_path / "runs" / "copy.mcap").write_bytes((tmp_path / "runs" / "omega5.mcap").read_bytes())
    analyze.write_report(analyze.load_each([tmp_path / "runs"]), tmp_path / "report")
    markdown = (tmp_path / "report" / "report.md").read_text()
    header, rows = markdown_table(markdown, "pendulum", "max |position_residual| [m²]")
    assert header == ["run", "rtol 0.001"]
    assert set(rows) == {"baumgarte (omega=20.0)", "baumgarte (omega=5.0), file=copy.mcap",
                         "baumgarte (omega=5.0), file=omega5.mcap"}
    assert rows["baumgarte (omega=20.0)"] != rows["baumgarte (omega=5.0), file=omega5.mcap"]
    assert rows["baumgarte (omega=5.0), file=copy.mcap"] == rows["baumgarte (omega=5.0), file=omega5.mcap"]


def test_one_value_reads_as_one_value_and_round_off_gets_no_growth_law(study):
    _, out = study
    entries = json.loads((out / "summary.json").read_text())
    one_rtol = [e for e in entries if e["model"] == "pendulum" and e["rtol"] == 1e-7
                and e["formulation"] in ("acceleration", "baumgarte", "projection")]
    said = analyze.report.conclusions(one_rtol)
    assert len(said) == 3
    assert not any("median over" in line or re.search(r"p = ([\d.]+) to \1\b", line) for line in said), said
    assert any("the function evaluations of `acceleration` at the same rtol." in line for line in said)
    markdown = (out / "report.md").read_text()
    _, rows = markdown_table(markdown, "pendulum", "growth exponent p of |position_residual|'s envelope ~ t^p "
                                                   "[95% CI], R²")
    # the two rtol columns, then the fixed-step run's (rattle: no rtol), empty for projection
    assert rows["projection"] == ["at round-off", "at round-off", ""]
    assert re.fullmatch(r"[\d.]+ \[[\d.]+, [\d.]+\] R² [\d.]+", rows["acceleration"][0])


def test_counts_are_integers_in_summary_json(study):
    _, out = study
    entries = json.loads((out / "summary.json").read_text())
    for entry in entries:
        counts = [entry["cost"][key] for key in ("steps", "nfev", "njev", "nlu")]
        assert all(count is None or isinstance(count, int) for count in counts), entry["cost"]  # None: not counted
        assert isinstance(entry["cost"]["steps"], int) and isinstance(entry["cost"]["nfev"], int)


def test_a_formulation_has_one_colour_in_every_figure_and_legends_cover_no_curve(study):
    from analyze import figures, report

    recordings, _ = study
    runs = [analyze.load(path) for path in sorted(recordings.glob("pendulum_*1e-07.mcap"))]
    runs = [run for run in runs if run.status == "ok"]
    drifts = [analyze.measure(run) for run in runs]
    entries = [analyze.run_summary(run, drift) for run, drift in zip(runs, drifts)]
    views = [figures.view(run, drift) for run, drift in zip(runs, drifts)]
    colors = figures.formulation_colors(map(figures.variant, entries))
    assert len(set(colors.values())) == len(colors) == len(runs)
    made = [figures.work_precision(entries, "pendulum", colors=colors), figures.residuals_in_time(views, "pendulum", colors),
            figures.trajectories(views, "pendulum", colors)]
    seen = {}
    for fig in made:
        fig.savefig(io.BytesIO(), format="png")  # lays it out
        for ax in fig.axes:
            for line in ax.get_lines():
                if not line.get_label().startswith("_"):
                    seen.setdefault(line.get_label(), set()).add(line.get_color())
            legend_box = fig.legends[0].get_window_extent()
            assert not legend_box.overlaps(ax.get_window_extent()), (fig.get_suptitle(), ax.get_title())
    assert seen and all(len(found) == 1 and found == {colors[label]} for label, found in seen.items()), seen
    assert report.build_figures(views, entries)  # the report draws the same figures


def test_a_pendulum_whose_premises_fail_is_analysed_without_the_closed_form(tmp_path):
    """The closed form needs g > 0 (issue 13 item 10: g <= 0 crashed summary and report)."""
    from simulate import Run, record

    for g in (0.0, -9.81):
        record(Run(model="pendulum", parameters={"g": g}, duration=1.0), tmp_path / "runs" / f"g{g:g}.mcap")
    for run in analyze.load_all([tmp_path / "runs"]):
        assert analyze.reference_errors(run) == {} and references.comparisons(run) == []
        assert analyze.run_summary(run)["residuals"]["position_residual"]["max"] < 1e-2
    assert analyze_cli.main(["summary", str(tmp_path / "runs")]) == 0
    assert analyze_cli.main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "report")]) == 0
    assert "tension error" not in (tmp_path / "report" / "report.md").read_text()
