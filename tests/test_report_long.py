"""The report's section for long runs: which formulation wins at which horizon, on a short
long study, checked in headless Chromium against winners computed here from the recordings
(the plain ``mcap`` reader, the recorded channels, the description's scale formulas
evaluated by sympy): nothing of the report's own code."""

import json
import re

import numpy as np
import pytest
import sympy
from plain_mcap import read_with_plain_mcap
from test_report import CHROMIUM, CHROMIUM_FLAGS, needs_chromium

from analyze import cli as analyze_cli

SECTION = "Long runs: which formulation wins at which horizon"
ROUND_OFF = 1e-12  # below this every run ties (docs/report.md)


@pytest.fixture(scope="module")
def long_study(tmp_path_factory):
    """The long study's knife-edge runs (every formulation that applies, lagrange-dalembert
    among them) over 100 s, the shortest horizon that gets the section, and their report.
    To keep it cheap, one tolerance for all instead of the matched cost's (the matching's probe
    runs, tests/test_long_study.py, would triple the cost; the section reads whatever the runs
    are) and a sample every 0.1 s instead of 0.01 s."""
    import dataclasses

    from simulate import long_study, record

    recordings = tmp_path_factory.mktemp("long-study")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(long_study, "matched_rtol", lambda *args: 1e-5)
        runs = [(dataclasses.replace(run, sample_dt=0.1), filename)
                for run, filename in long_study.long_study_runs(duration=100.0, models=("knife-edge",))]
    for run, filename in runs:
        assert record(run, recordings / filename).status == "ok", filename
    out = tmp_path_factory.mktemp("report")
    assert analyze_cli.main(["report", str(recordings), "--out", str(out)]) == 0
    return recordings, out, runs


def read_section(page_path):
    """The h2 headings, and per table under the section's h4 headings: its title and rows of cell texts."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page()
            page.goto(page_path.as_uri(), wait_until="load")
            headings = page.evaluate("Array.from(document.querySelectorAll('h2')).map(h => h.textContent)")
            tables = page.evaluate("""Array.from(document.querySelectorAll('h4')).map(h => {
                const table = h.nextElementSibling;
                return [h.textContent, Array.from(table.querySelectorAll('tr')).map(
                    row => Array.from(row.children).map(cell => cell.textContent))];
            })""")
        finally:
            browser.close()
    return headings, dict(tables)


def independent_maxima(path, horizons):
    """Per horizon: max |E(t) - E(0)| of each conserved extra (its recorded channel) and the
    largest over the residuals of max |r| / max |scale| up to it (the recorded residual
    channels; each scale, a formula of the description, evaluated with sympy)."""
    _, _, names, rows, _, metadata = read_with_plain_mcap(path)
    columns = dict(zip(names, rows.astype(float).T))
    description = json.loads(metadata["model"]["description"])
    parameters = {k.split(".", 1)[1]: float(v) for k, v in metadata["run"].items() if k.startswith("parameter.")}
    t = columns["t"]
    out = {}
    for horizon in horizons:
        upto = t <= horizon * (1 + 1e-9)
        energy = {f"{x['name']}_drift": np.max(np.abs(columns[x["name"]][upto] - columns[x["name"]][0]))
                  for x in description["extras"] if x.get("conserved")}
        scaled = []
        for residual in description["residuals"]:
            formula = sympy.sympify(residual["scale"])
            symbols = sorted(formula.free_symbols, key=str)
            values = [columns[s.name] if s.name in columns else parameters[s.name] for s in symbols]
            scale = np.broadcast_to(sympy.lambdify(symbols, formula, "numpy")(*values), t.shape)
            largest = np.max(np.abs(scale[upto]))
            scaled.append(np.max(np.abs(columns[residual["name"]][upto])) / (largest if largest > 0 else 1.0))
        out[horizon] = {"energy": energy, "residual": max(scaled)}
    return out


def winners(values):
    """The formulations with the smallest value, all of those below ROUND_OFF if any is."""
    best = min(values.values())
    return sorted(f for f, v in values.items() if (v < ROUND_OFF if best < ROUND_OFF else v == best)), best


def parse_cell(text):
    """'acceleration (8.1e-10)' or 'a, b: at round-off (≤ 9.4e-17)' -> (sorted names, value)."""
    match = re.fullmatch(r"(.+?)(?:: at round-off)? \((?:≤ )?([-+.\de]+)\)", text)
    assert match, text
    return sorted(match.group(1).split(", ")), float(match.group(2))


@pytest.mark.slow  # 5 runs of 100 s, their report and Chromium: 25 to 40 s on 2 shared cores
@needs_chromium
def test_the_long_run_section_names_the_winners_an_independent_reader_finds(long_study):
    recordings, out, runs = long_study
    horizons = [10.0, 100.0]
    maxima = {run.formulation: independent_maxima(recordings / filename, horizons) for run, filename in runs}
    headings, tables = read_section(out / "report.html")
    assert SECTION in headings
    header, *rows = tables["knife-edge: which formulation wins at which horizon"]
    assert header == ["up to t", "smallest max |energy_drift|", "smallest max residual / scale"]
    assert [row[0] for row in rows] == ["10 s", "100 s"]
    for horizon, row in zip(horizons, rows):
        for cell, values in ((row[1], {f: m[horizon]["energy"]["energy_drift"] for f, m in maxima.items()}),
                             (row[2], {f: m[horizon]["residual"] for f, m in maxima.items()})):
            expected_names, expected_value = winners(values)
            names, value = parse_cell(cell)
            assert names == expected_names, (horizon, cell, values)
            if expected_value >= ROUND_OFF:  # the winner's own value, to the 2 digits shown
                assert value == pytest.approx(expected_value, rel=0.05), (horizon, cell, values)
            else:  # the largest of the tied round-off values
                assert value == pytest.approx(max(v for v in values.values() if v < ROUND_OFF), rel=0.05)
    # the runs that hold the blade constraint by construction tie at round-off; the energy is a race
    assert parse_cell(rows[-1][2])[0] == ["lagrange-dalembert", "projection"]
    assert all(len(parse_cell(row[1])[0]) == 1 for row in rows)
    energy_table = tables["knife-edge: max |energy_drift| up to each horizon, and the growth exponent p of its "
                          "envelope ~ t^p [95% CI], R²"]
    assert energy_table[0] == ["run", "10 s", "100 s", "p"] and len(energy_table) == 1 + len(runs)
    # summary.json carries each run's maxima by horizon: the same numbers to round-off
    for entry in json.loads((out / "summary.json").read_text()):
        mine = maxima[entry["formulation"]]
        assert [h["t"] for h in entry["horizons"]] == horizons
        for measured in entry["horizons"]:
            expected = mine[measured["t"]]
            assert measured["max"]["energy_drift"] == pytest.approx(expected["energy"]["energy_drift"],
                                                                    rel=1e-9, abs=1e-13)
            assert max(measured["scaled"].values()) == pytest.approx(expected["residual"], rel=1e-9, abs=1e-15)


def test_a_race_of_formulations_gets_the_section_and_a_tolerance_ladder_does_not(tmp_path):
    """One run per formulation over 100 s: the section; a second tolerance of one of them: the
    runs are no race of formulations any more. And a horizon below 100 s gets none."""
    from simulate import Run, record
    from simulate.run import ATOL_PER_RTOL

    import analyze
    from analyze.report import render

    def knife_edge(formulation, rtol=1e-4, duration=100.0):
        run = Run(model="knife-edge", formulation=formulation, rtol=rtol, atol=rtol * ATOL_PER_RTOL,
                  duration=duration, sample_dt=1.0)
        return analyze.run_summary(analyze.load(record(run, tmp_path / run.default_filename()).path))

    race = [knife_edge("acceleration"), knife_edge("projection")]
    ladder = race + [knife_edge("acceleration", rtol=1e-3)]
    short = [knife_edge("acceleration", duration=50.0), knife_edge("projection", duration=50.0)]
    assert f"## {SECTION}" in render(race, [])[0]
    assert SECTION not in render(ladder, [])[0] and SECTION not in render(short, [])[0]
    assert [h["t"] for h in race[0]["horizons"]] == [10.0, 100.0]
    assert [h["t"] for h in short[0]["horizons"]] == [10.0, 50.0]


def test_horizons_are_the_decades_within_the_duration_and_its_end():
    from analyze.drift import horizons

    assert horizons(1e4) == [10.0, 100.0, 1000.0, 10000.0]
    assert horizons(5000.0) == [10.0, 100.0, 1000.0, 5000.0]
    assert horizons(3.0) == [3.0]
    assert horizons(100.0 * (1 - 1e-12)) == [10.0, 100.0]  # a duration that rounds off below a decade


@pytest.mark.slow  # 10^4 s of two runs and the acceleration's probes: about 25 s (the whole long study: 33 min)
def test_over_the_full_horizon_rattle_keeps_the_energy_bounded_and_overtakes_the_acceleration_level(tmp_path):
    """The long study at its own 10^4 s, for the pendulum's two extremes only (the whole study
    takes half an hour here: docs/structure-preserving.md): RATTLE's energy error stays where
    it is after the first periods, the acceleration level's grows as t^2, so the lead changes
    hands on the way."""
    from simulate import long_study, record
    from simulate.formulations import FORMULATIONS

    recordings = tmp_path / "long-study"
    recordings.mkdir()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(long_study, "FORMULATIONS", {f: FORMULATIONS[f] for f in ("acceleration", "rattle")})
        runs = long_study.long_study_runs(models=("pendulum",))
    assert [run.duration for run, _ in runs] == [1e4, 1e4]
    for run, filename in runs:
        assert record(run, recordings / filename).status == "ok", filename
    assert analyze_cli.main(["report", str(recordings), "--out", str(tmp_path / "report")]) == 0
    entries = {e["formulation"]: e for e in json.loads((tmp_path / "report" / "summary.json").read_text())}
    energy = {f: [h["max"]["energy_drift"] for h in e["horizons"]] for f, e in entries.items()}  # 10 ... 10^4 s
    assert energy["rattle"][-1] < 1.1 * energy["rattle"][1]  # bounded from 100 s on
    assert all(later > 50 * earlier for earlier, later in zip(energy["acceleration"], energy["acceleration"][1:]))
    assert entries["rattle"]["residuals"]["energy_drift"]["growth"]["p"] < 0.1
    assert entries["acceleration"]["residuals"]["energy_drift"]["growth"]["p"] > 1.8
    markdown = (tmp_path / "report" / "report.md").read_text()
    leads = re.findall(r"^\| (\d+) s \| (\S+) \(", markdown, flags=re.M)
    assert leads[0] == ("10", "acceleration") and leads[-2:] == [("1000", "rattle"), ("10000", "rattle")], leads
