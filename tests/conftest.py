import fcntl
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

# the rerun CLI asks about telemetry on its first run; tests never phone home
os.environ.setdefault("RERUN_TELEMETRY_ENABLED", "false")


def run_cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    """Run a console script (``simulate`` / ``analyze``) as a user would, in a fresh process."""
    program, *rest = args
    return subprocess.run([sys.executable, "-m", f"{program}.cli", *rest], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


# the shared runs' users, each run's as one xdist unit ("--dist loadgroup" in pyproject.toml):
# spread over both workers, the second would wait, idle, for the first to make the run
SHARED_RUNS = ("long_study", "full_study")


def pytest_collection_modifyitems(config, items):
    """Longest first, so that on xdist's workers nothing long starts last and holds the suite
    up: the long study's users, the full study's, then the items marked slow, then the rest
    as collected (a deterministic order: every worker must collect the same)."""
    def rank(item):
        shared = [name for name in SHARED_RUNS if name in getattr(item, "fixturenames", ())]  # (a plugin's items have none)
        if shared:
            item.add_marker(pytest.mark.xdist_group(shared[0]))
            return SHARED_RUNS.index(shared[0])
        return len(SHARED_RUNS) + (item.get_closest_marker("slow") is None)

    items.sort(key=rank)


@pytest.fixture
def cli():
    return run_cli


# ``python -c SCHEDULER_TIMEOUT SECONDS ARGS...``: ``simulate ARGS...`` in a fresh process with the
# sweep's scheduler timeout at SECONDS (its default, 10 s, would only make a test wait longer
# for the same give-up)
SCHEDULER_TIMEOUT = """
import runpy, sys
import simulate.sweep
simulate.sweep.SCHEDULER_TIMEOUT_S = float(sys.argv[1])
sys.argv = ["simulate", *sys.argv[2:]]
runpy.run_module("simulate.cli", run_name="__main__")
"""


@pytest.fixture(scope="session")
def rerun_cli() -> str:
    """The ``rerun`` executable that rerun-sdk installed beside this interpreter."""
    found = shutil.which("rerun", path=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    assert found, "the rerun CLI (from rerun-sdk) is not installed"
    return found


@pytest.fixture(scope="session")
def study_recording(tmp_path_factory):
    """``study_recording(run)``: the path of ``run`` recorded (once per test session, into one
    temporary folder, under its default file name): the study's runs, shared by the tests of
    bounds that need a few of them."""
    from simulate import record

    folder = tmp_path_factory.mktemp("study")
    recorded = {}

    def path_of(run) -> Path:
        name = run.base_filename()  # unique among the study's runs (a Run holding dicts is not hashable)
        if name not in recorded:
            recorded[name] = record(run, folder / name).path
        return recorded[name]

    return path_of


def made_once(tmp_path_factory, name: str, make) -> Path:
    """``make(folder)`` run once per test session for all the xdist workers (the README's
    command runs the suite on every core): the first worker to need it makes it under a
    lock, the others wait for it and read it. Returns the folder."""
    shared = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = shared.parent  # the session's folder, above each worker's own
    folder, done = shared / name, shared / f"{name}.done"
    with open(shared / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            make(folder)
            done.touch()
    return folder


@pytest.fixture(scope="session")
def full_study(tmp_path_factory) -> Path:
    """The folder of ``simulate study`` as it is (every built-in model), run once per test
    session: the slow tests of the full study's report and of the shipped bounds share it."""
    from simulate import cli as simulate_cli

    def study(folder):
        assert simulate_cli.main(["study", "--out", str(folder / "recordings")]) == 0

    return made_once(tmp_path_factory, "full-study", study) / "recordings"


@pytest.fixture(scope="session")
def long_study(tmp_path_factory):
    """``simulate study --long`` as it is: the three conservative models over 10^4 s under
    every formulation that applies, at matched cost (the probes included), on the compiled
    backends, and its report, made once for every xdist worker (``made_once``): the one
    shared run of the claims that need 10^4 s (the long-runs report, RATTLE's and
    Lagrange-d'Alembert's bounded energy). ``{model: {formulation: recording}}`` with the folders."""
    from mcap.reader import make_reader

    from analyze import cli as analyze_cli

    def study_and_report(folder):
        # in a process of its own, as a user runs it: the study's worker pool, numba's and
        # CyRK's threads stay out of the pytest worker that the other tests then run in
        done = subprocess.run([sys.executable, "-m", "simulate.cli", "study", "--long", "--out",
                               str(folder / "recordings")], capture_output=True, text=True, timeout=3600)
        assert done.returncode == 0, done.stderr[-2000:]
        assert analyze_cli.main(["report", str(folder / "recordings"), "--out", str(folder / "report")]) == 0

    folder = made_once(tmp_path_factory, "long-study", study_and_report)
    recordings, out = folder / "recordings", folder / "report"
    runs = {}
    for path in sorted(recordings.glob("*.mcap")):
        with open(path, "rb") as stream:
            run = next(m.metadata for m in make_reader(stream).iter_metadata() if m.name == "run")
        runs.setdefault(run["model"], {})[run["formulation"]] = path
    return recordings, out, runs
