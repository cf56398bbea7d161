"""The report's section for long runs: which formulation wins at which horizon, on the whole
long study (``simulate study --long``, 10^4 s), checked in headless Chromium against winners
computed here from the recordings (the plain ``mcap`` reader, the recorded channels, the
description's scale formulas evaluated by sympy): nothing of the report's own code."""

import json
import re

import numpy as np
import pytest
import sympy
from plain_mcap import read_with_plain_mcap
from test_report import CHROMIUM, CHROMIUM_FLAGS, needs_chromium

SECTION = "Long runs: which formulation wins at which horizon"
ROUND_OFF = 1e-12  # below this every run ties (docs/report.md)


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


LONG_HORIZONS = [10.0, 100.0, 1000.0, 10000.0]


@pytest.mark.slow  # the whole long study (17 runs of 10^4 s and their probes), its report and Chromium: minutes
@needs_chromium
def test_the_long_study_section_names_the_winners_an_independent_reader_finds(long_study):
    recordings, out, runs = long_study
    from simulate.long_study import LONG_MODELS

    assert sorted(runs) == sorted(LONG_MODELS)
    headings, tables = read_section(out / "report.html")
    assert SECTION in headings
    summary = {(e["model"], e["formulation"]): e for e in json.loads((out / "summary.json").read_text())}
    for model, files in runs.items():
        maxima = {formulation: independent_maxima(path, LONG_HORIZONS) for formulation, path in files.items()}
        header, *rows = tables[f"{model}: which formulation wins at which horizon"]
        assert header == ["up to t", "smallest max |energy_drift| [J]", "smallest max residual / scale (relative)"]
        assert [row[0] for row in rows] == ["10 s", "100 s", "1000 s", "10000 s"]
        for horizon, row in zip(LONG_HORIZONS, rows):
            for cell, values in ((row[1], {f: m[horizon]["energy"]["energy_drift"] for f, m in maxima.items()}),
                                 (row[2], {f: m[horizon]["residual"] for f, m in maxima.items()})):
                expected_names, expected_value = winners(values)
                names, value = parse_cell(cell)
                assert names == expected_names, (model, horizon, cell, values)
                if expected_value >= ROUND_OFF:  # the winner's own value, to the 2 digits shown
                    assert value == pytest.approx(expected_value, rel=0.05), (model, horizon, cell, values)
                else:  # the largest of the tied round-off values
                    assert value == pytest.approx(max(v for v in values.values() if v < ROUND_OFF), rel=0.05)
        (energy_table,) = [table for title, table in tables.items()  # the unit, where recorded, in brackets
                           if re.fullmatch(rf"{re.escape(model)}: max \|energy_drift\|( \[[^]]+\])? up to each horizon, "
                                           r"and the growth exponent p of its envelope ~ t\^p \[95% CI\], R²", title)]
        assert energy_table[0] == ["run", "10 s", "100 s", "1000 s", "10000 s", "p"]
        assert len(energy_table) == 1 + len(files)
        # summary.json carries each run's maxima by horizon: the same numbers to round-off
        for formulation, mine in maxima.items():
            entry = summary[model, formulation]
            assert [h["t"] for h in entry["horizons"]] == LONG_HORIZONS
            for measured in entry["horizons"]:
                expected = mine[measured["t"]]
                assert measured["max"]["energy_drift"] == pytest.approx(expected["energy"]["energy_drift"],
                                                                        rel=1e-9, abs=1e-13)
                assert max(measured["scaled"].values()) == pytest.approx(expected["residual"], rel=1e-9,
                                                                         abs=1e-15)
    # the knife edge's blade constraint, held by construction, is at round-off to the end
    knife_edge = tables["knife-edge: which formulation wins at which horizon"][-1]
    assert {"lagrange-dalembert", "projection"} <= set(parse_cell(knife_edge[2])[0])


@pytest.mark.slow  # shares the long study above
def test_over_the_full_horizon_rattle_keeps_the_energy_bounded_and_the_acceleration_level_does_not(long_study):
    """At matched cost over 10^4 s: RATTLE's energy error stays where it is after the first
    periods, the acceleration level's grows as t^2, and RATTLE has the smallest at 10^4 s."""
    _, out, _ = long_study
    entries = {(e["model"], e["formulation"]): e for e in json.loads((out / "summary.json").read_text())}
    energy = {f: [h["max"]["energy_drift"] for h in entries["pendulum", f]["horizons"]]
              for f in ("rattle", "acceleration")}  # 10 ... 10^4 s
    assert energy["rattle"][-1] < 1.1 * energy["rattle"][1]  # bounded from 100 s on
    assert all(later > 50 * earlier for earlier, later in zip(energy["acceleration"], energy["acceleration"][1:]))
    assert entries["pendulum", "rattle"]["residuals"]["energy_drift"]["growth"]["p"] < 0.1
    assert entries["pendulum", "acceleration"]["residuals"]["energy_drift"]["growth"]["p"] > 1.8
    last = {f: e["horizons"][-1]["max"]["energy_drift"] for (model, f), e in entries.items() if model == "pendulum"}
    assert min(last, key=last.get) == "rattle", last


@pytest.mark.slow  # shares the long study above
def test_the_long_study_spends_matched_evaluations(long_study):
    """Every run's force evaluations per simulated second, read from its recording's own
    statistics, against the budget of 200: within 1.25x on the pendulum and the knife edge,
    whose rtol the probes (1% of the horizon) find to within a factor 1.2. The chaotic
    double pendulum's adaptive runs change their pace over 10^4 s (the acceleration level's
    energy error grows to 10^2 J), so the first 100 s predict it only to within a factor 4
    (docs/structure-preserving.md)."""
    from mcap.reader import make_reader

    from simulate.long_study import EVALUATIONS_PER_SECOND

    _, _, runs = long_study
    assert "rattle" in runs["pendulum"] and "lagrange-dalembert" in runs["knife-edge"]
    assert "ggl" not in runs["knife-edge"]  # it needs a position constraint
    assert not any("velocity-naive" in files for files in runs.values())  # fails at its first evaluation
    for model, files in runs.items():
        factor = 4.0 if model == "double-pendulum" else 1.25
        for formulation, path in files.items():
            with open(path, "rb") as stream:
                run = next(m.metadata for m in make_reader(stream).iter_metadata() if m.name == "run")
            assert run["status"] == "ok" and float(run["duration"]) == 1e4, (model, formulation)
            rate = float(run["stats.nfev"]) / float(run["duration"])
            assert EVALUATIONS_PER_SECOND / factor <= rate <= EVALUATIONS_PER_SECOND * factor, (model, formulation, rate)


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
