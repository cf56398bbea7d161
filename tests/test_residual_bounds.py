"""driftlab's own residual bounds, tests/bounds.toml, run as a user's project runs theirs: the
runs recorded into a folder, then ``pytest --driftlab-bounds ... --driftlab-recordings ...``
(the plugin, analyze/pytest_plugin.py) in a fresh process. docs/bounds.md shows the table."""

import os
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from simulate.formulations import get_formulation
from simulate.study import study_runs

BOUNDS = Path(__file__).resolve().with_name("bounds.toml")
DOCS = Path(__file__).resolve().parents[1] / "docs" / "bounds.md"
ROWS = tomllib.loads(BOUNDS.read_text())["bound"]


def option(run, name: str):
    """A formulation option of the run: as given, else the formulation's default."""
    defaults = {opt.name: opt.default for opt in get_formulation(run.formulation).options}
    return run.formulation_options.get(name, defaults.get(name))


def applies(row: dict, run) -> bool:
    """The bounds file's selectors, read here on their own (not through analyze.bounds)."""
    return (row["model"] in ("*", run.model) and row.get("formulation", run.formulation) == run.formulation
            and (not row.get("rtol") or run.rtol in row["rtol"])
            and all(option(run, name) == value for name, value in row.get("options", {}).items()))


# the study's runs that some bound applies to (all of those at the bounds' tolerances)
BOUNDED = [(run, [number for number, row in enumerate(ROWS, 1) if applies(row, run)]) for run, _ in study_runs()]
BOUNDED = [(run, numbers) for run, numbers in BOUNDED if numbers]


def run_plugin(folder: Path, *args: str) -> subprocess.CompletedProcess:
    """pytest with the plugin in a fresh process: loaded by name, entry points off, so the
    same command works whether or not this checkout's pytest11 entry point is installed.
    (The bounds file's path makes this checkout its rootdir: its addopts, which ask for
    pytest-xdist, are not this run's.)"""
    env = {**os.environ, "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "analyze.pytest_plugin", "-p", "no:cacheprovider",
                           "-o", "addopts=",
                           "--driftlab-bounds", str(BOUNDS), "--driftlab-recordings", str(folder), *args],
                          capture_output=True, text=True, cwd=folder, env=env, timeout=600)


@pytest.mark.slow
def test_every_formulation_keeps_its_documented_bounds(full_study, tmp_path):
    """The plugin on the study's recordings that bounds apply to: one item per recording and bound."""
    folder = tmp_path / "recordings"
    folder.mkdir()
    names = {}  # per recording's file name: the bounds that apply to it
    for run, numbers in BOUNDED:
        path = full_study / run.base_filename()
        (folder / path.name).symlink_to(path)
        names[path.name] = numbers
    junit = tmp_path / "bounds.xml"
    result = run_plugin(folder, "-q", f"--junit-xml={junit}")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    # an item's class name ends with its recording's name, its name starts with its bound's
    collected = sorted((next(name for name in names if case.get("classname").endswith(f".{name}")),
                        case.get("name").split("-")[0]) for case in ET.parse(junit).getroot().iter("testcase"))
    # one item per (recording, bound that applies to it), every one of them passed
    expected = sorted((name, f"bound{number}") for name, numbers in names.items() for number in numbers)
    assert collected == expected
    assert f"{len(expected)} passed" in result.stdout


def markdown_table(rows: list[dict]) -> str:
    """tests/bounds.toml as docs/bounds.md shows it."""
    def growth(row):
        if "quarter_growth_min" in row:
            return f"grows (× {row['quarter_growth_min']:g}, last quarter ≥ `{row['last_quarter_min']}`)"
        return f"bounded (× {row['quarter_growth_max']:g})" if "quarter_growth_max" in row else "–"

    lines = ["| model | formulation | residual | rtol (atol = rtol × 1e-3) | max \\|r\\| below | growth | why |",
             "|---|---|---|---|---|---|---|"]
    for row in rows:
        if row.get("expect") == "failed":
            continue
        rtols = ", ".join(f"{r:g}" for r in row["rtol"])
        lines.append(f"| `{row['model']}` | `{row['formulation']}` | `{row['residual']}` | {rtols} | `{row['max']}` "
                     f"| {growth(row)} | {row['why'].replace('|', chr(92) + '|')} |")
    return "\n".join(lines)


def test_docs_show_the_bounds_table():
    assert markdown_table(ROWS) in DOCS.read_text(), "docs/bounds.md's table differs from tests/bounds.toml"


def test_every_row_is_checked_by_some_study_run():
    assert sorted({number for _, numbers in BOUNDED for number in numbers}) == list(range(1, len(ROWS) + 1))


@pytest.mark.slow
def test_the_whole_study_passes_the_shipped_bounds(cli, full_study):
    """``simulate study`` (every built-in model), then ``analyze check`` on it."""
    result = cli("analyze", "check", str(full_study), "--bounds", str(BOUNDS))
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr
    assert "all hold" in result.stdout and f"of {len(study_runs())} recordings" in result.stdout
