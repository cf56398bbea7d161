"""The pytest plugin (analyze/pytest_plugin.py), run as a user's project runs it: pytest in a
fresh process, in a temporary project holding a bounds file, a few recordings and a test of
its own. What the runs measured is computed here from their states."""

import os
import re
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from plain_mcap import pendulum_position_residual_max

from simulate.study import study_runs

RUNS = ["pendulum_acceleration_RK45_rtol1e-04.mcap", "pendulum_projection_RK45_rtol1e-03.mcap",
        "vehicle_baumgarte_RK45_rtol1e-04.mcap", "pendulum_velocity-naive_RK45_rtol1e-03.mcap"]
PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


@pytest.fixture(scope="module")
def project(study_recording, tmp_path_factory) -> Path:
    """bounds.toml (bound[2] set below what the projection run measured), recordings/ and a
    plain test of the project's own."""
    root = tmp_path_factory.mktemp("project")
    (root / "recordings").mkdir()
    study = {filename: run for run, filename in study_runs()}
    for name in RUNS:
        path = study_recording(study[name])
        (root / "recordings" / path.name).symlink_to(path)
    # far below: the projection run's residual is round-off, which the two readers' formulas (with
    # their terms in another order) round a little differently
    below = pendulum_position_residual_max(root / "recordings" / "pendulum_projection_RK45_rtol1e-03.mcap") / 1e3
    (root / "bounds.toml").write_text(f'''\
[[bound]]
model = "pendulum"
formulation = "acceleration"
residual = "position_residual"
max = "100 * rtol * T"
growth_min = 1.0

[[bound]]
model = "pendulum"
formulation = "projection"
residual = "position_residual"
max = {below!r}

[[bound]]
model = "vehicle"
residual = "*"
max = "10 * rtol"
quarter_growth_max = 1.5

[[bound]]
model = "*"
formulation = "velocity-naive"
options = {{ on_singular = "stop" }}
expect = "failed"
''')
    (root / "test_own.py").write_text("def test_own():\n    assert True\n")
    return root


def pytest_in(folder: Path, *args: str) -> subprocess.CompletedProcess:
    """pytest in a fresh process, the plugin loaded by name with entry points off (so the
    same command works whether or not this checkout's entry point is installed)."""
    env = {**os.environ, "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "analyze.pytest_plugin", "-p", "no:cacheprovider",
                           *args], capture_output=True, text=True, cwd=folder, env=env, timeout=600)


WITH_BOUNDS = ("--driftlab-bounds", "bounds.toml", "--driftlab-recordings", "recordings")
ITEMS = ["bounds.toml::pendulum_acceleration_RK45_rtol1e-04.mcap::bound1-pendulum-acceleration-position_residual",
         "bounds.toml::pendulum_projection_RK45_rtol1e-03.mcap::bound2-pendulum-projection-position_residual",
         "bounds.toml::pendulum_velocity-naive_RK45_rtol1e-03.mcap"
         "::bound4-velocity-naive-on_singular-stop-expect-failed",
         "bounds.toml::vehicle_baumgarte_RK45_rtol1e-04.mcap::bound3-vehicle-all-residuals"]


def test_one_item_per_recording_and_bound_passing_and_failing_as_the_bounds_say(project, tmp_path):
    junit = tmp_path / "plugin.xml"
    result = pytest_in(project, *WITH_BOUNDS, f"--junit-xml={junit}", "-q")
    assert result.returncode == 1, result.stdout + result.stderr
    assert "1 failed, 4 passed" in result.stdout
    measured = pendulum_position_residual_max(project / "recordings" / "pendulum_projection_RK45_rtol1e-03.mcap")
    # the failure says what was measured against what
    # (its own measure: round-off, which need not be the plain reader's to the bit)
    assert re.search(r"pendulum_projection_RK45_rtol1e-03\.mcap: position_residual: max \|r\| [0-9.e+-]+ > "
                     + re.escape(f"{measured / 1e3:.3g} (bounds.toml: bound[2].max)"), result.stdout), result.stdout
    # the JUnit XML parses, and holds every item: one per (recording, bound that applies), and the project's own test
    suite = ET.parse(junit).getroot().find("testsuite")
    cases = {case.get("name"): case for case in suite.iter("testcase")}
    assert (int(suite.get("tests")), int(suite.get("failures")), int(suite.get("errors"))) == (5, 1, 0)
    assert sorted(cases) == sorted([item.rpartition("::")[2] for item in ITEMS] + ["test_own"])
    for item in ITEMS:  # under the bounds file and its recording
        bounds, recording, name = item.split("::")
        assert cases[name].get("classname").endswith(f"{bounds}.{recording}")
    failed = [name for name, case in cases.items() if case.find("failure") is not None]
    assert failed == ["bound2-pendulum-projection-position_residual"]
    assert "position_residual: max |r|" in cases[failed[0]].find("failure").get("message")


def test_k_selects_by_model_formulation_and_residual(project):
    result = pytest_in(project, *WITH_BOUNDS, "-k", "pendulum and position_residual and not projection", "-v")
    assert result.returncode == 0, result.stdout + result.stderr
    ran = [line.split()[0] for line in result.stdout.splitlines() if " PASSED" in line or " FAILED" in line]
    assert ran == [ITEMS[0]]  # not the vehicle's, nor the projection's, nor velocity-naive's (no residual)


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_without_its_options_the_plugin_is_inert(project):
    result = pytest_in(project, "--collect-only", "-q")
    assert result.returncode == 0, result.stdout + result.stderr
    assert [line for line in result.stdout.splitlines() if "::" in line] == ["test_own.py::test_own"]
    half = pytest_in(project, "--driftlab-bounds", "bounds.toml")
    assert half.returncode == 4 and "--driftlab-bounds needs --driftlab-recordings" in half.stderr


def test_a_malformed_bounds_file_is_a_collection_error_naming_file_and_key(project, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[bound]]\nmodel = "pendulum"\nresidual = "position_residual"\n'
                   "max = \"__import__('os').system('touch pwned')\"\n")
    result = pytest_in(project, "--driftlab-bounds", str(bad), "--driftlab-recordings", "recordings", "-q")
    assert result.returncode == 2, result.stdout + result.stderr  # pytest: interrupted by a collection error
    assert f"{bad}: bound[1].max: expression" in result.stdout and "Traceback" not in result.stdout
    assert not (project / "pwned").exists()


def test_the_plugin_is_a_pytest11_entry_point():
    entry_points = tomllib.loads(PYPROJECT.read_text())["project"]["entry-points"]["pytest11"]
    assert entry_points == {"driftlab": "analyze.pytest_plugin"}
