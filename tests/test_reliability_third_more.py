"""Reliability, third round (issue 26), items 19 and 12: the pytest plugin's node ids and
duplicates, and the report of a model with many residuals. Each test failed on the code
before the fix it names."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from simulate import Run, record



# -- 19: the pytest plugin: node ids, brackets, a folder given twice -------------------------------

FAILING = '[[bound]]\nmodel = "pendulum"\nresidual = "position_residual"\nmax = "1e-300"\n'
HOLDING = '[[bound]]\nmodel = "pendulum"\nresidual = "*"\nmax = "1"\n'


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> Path:
    """Two short pendulum runs, one of them named with brackets."""
    folder = tmp_path_factory.mktemp("recordings")
    for formulation, name in (("baumgarte", "p[1].mcap"), ("projection", "p-projection.mcap")):
        assert record(Run(model="pendulum", formulation=formulation, duration=0.5, backend="scipy"),
                      folder / name).status == "ok"
    return folder


def pytest_in(folder: Path, *args) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "analyze.pytest_plugin", "-p", "no:cacheprovider",
                           "-o", "addopts=", "--rootdir", str(folder), *map(str, args)], capture_output=True, text=True,
                          cwd=folder, env=env,
                          timeout=300)


def test_the_plugin_runs_only_the_item_a_node_id_selects(recordings, tmp_path):
    bounds = tmp_path / "b.toml"
    bounds.write_text(HOLDING + "\n" + FAILING)
    chosen = "b.toml::p-projection.mcap::bound1-pendulum-all-residuals"  # one of four
    result = pytest_in(tmp_path, "--driftlab-bounds", bounds, "--driftlab-recordings", recordings, chosen, "-q")
    assert result.returncode == 0 and "1 passed" in result.stdout and "failed" not in result.stdout, result.stdout


def test_the_plugin_checks_a_recording_given_twice_once(recordings, tmp_path, capsys):
    bounds = tmp_path / "b.toml"
    bounds.write_text(FAILING)
    twice = ("--driftlab-recordings", recordings, "--driftlab-recordings", f"{recordings}/",
             "--driftlab-recordings", recordings / "p[1].mcap")
    result = pytest_in(tmp_path, "--driftlab-bounds", bounds, *twice, "-q")
    assert "2 failed" in result.stdout, result.stdout
    # one item each (pytest's short summary repeats each failure's message, in full under CI=true)
    assert result.stdout.count("FAILED b.toml::p-projection.mcap::") == 1, result.stdout
    assert result.stdout.count("FAILED b.toml::p(1).mcap::") == 1, result.stdout
    # and analyze itself: each file once, however often it is named
    import analyze
    assert sorted(p.name for p in analyze.load_each([recordings, recordings, recordings / "p[1].mcap"]).paths) == \
        ["p-projection.mcap", "p[1].mcap"]


def test_a_recording_named_with_brackets_keeps_its_node_id_under_xdist(recordings, tmp_path):
    """pytest reads a ``[`` in a node id as the start of an item's parameters: under xdist
    (whose reports carry the id as text) ``p[1].mcap::bound1-...`` came back as ``...residuals]``."""
    bounds = tmp_path / "b.toml"
    bounds.write_text(FAILING)
    result = pytest_in(tmp_path, "-p", "xdist", "-n", "1", "--driftlab-bounds", bounds,
                       "--driftlab-recordings", recordings / "p[1].mcap", "-rf")
    failed = [line for line in result.stdout.splitlines() if line.startswith("FAILED")]
    assert len(failed) == 1, result.stdout + result.stderr
    assert failed[0].startswith("FAILED b.toml::p(1).mcap::bound1-pendulum-position_residual - "), failed
    assert "p[1].mcap: position_residual" in result.stdout  # the message names the file as it is


# -- 12: a report of a model with many residuals ---------------------------------------------------

def test_a_model_of_many_residuals_draws_a_bounded_number_of_panels(tmp_path):
    """One panel per residual (a chain of 50 bodies: a hundred) made the report's figures
    cost minutes whatever the samples; now the largest MAX_PANELS are drawn."""
    import numpy as np
    from test_any_model import DESCRIPTION, FIELDS, RUN, crafted, dumbbell, write

    import analyze
    from analyze import figures
    from analyze.drift import measure

    def many(description):  # the rod's residual scaled by 10^i: their sizes are known in order
        rod = description["residuals"][0]
        description["residuals"] += [dict(rod, name=f"scaled{i}", expression=f"1e{i} * ({rod['expression']})")
                                     for i in range(20)]

    columns = dumbbell(np.linspace(0.0, 4.0, 401), 1e-6)
    scaled = [f"scaled{i}" for i in range(20)]
    columns |= {name: 10.0**i * columns["rod_residual"] for i, name in enumerate(scaled)}  # as a writer records them
    fields = [f for f in FIELDS if f != "kinetic"] + scaled + ["kinetic"]
    write(tmp_path / "many.mcap", columns, crafted(many), fields=fields, run=RUN)
    assert DESCRIPTION["residuals"][0]["name"] == "rod_residual"  # (the original is left as it was)
    run = analyze.load(tmp_path / "many.mcap")
    drift = measure(run)
    view, entry = figures.view(run, drift), analyze.run_summary(run, drift)
    largest = [f"scaled{i}" for i in range(20 - figures.MAX_PANELS, 20)]
    for fig in (figures.residuals_in_time([view], "dumbbell"), figures.work_precision([entry], "dumbbell")):
        assert [ax.get_title() for ax in fig.axes] == largest, [ax.get_title() for ax in fig.axes]
        assert f"{figures.MAX_PANELS} of 23 drift measures" in fig._suptitle.get_text()
