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


def session_folder(tmp_path_factory) -> Path:
    """The test session's temporary folder, the same for every xdist worker."""
    shared = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = shared.parent  # the session's folder, above each worker's own
    return shared


def made_once(tmp_path_factory, name: str, make) -> Path:
    """``make(folder)`` run once per test session for all the xdist workers (the README's
    command runs the suite on every core): the first worker to need it makes it under a
    lock, the others wait for it and read it. Returns the folder."""
    shared = session_folder(tmp_path_factory)
    folder, done = shared / name, shared / f"{name}.done"
    with open(shared / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            make(folder)
            done.touch()
    return folder


# ``python -c COMPILE_ONCE FOLDER WHICH``: every kernel that ``simulate study`` (WHICH ``all``)
# or ``simulate study --long`` (``long``) runs on, compiled (or loaded from the cache) by one
# short run each, each kernel once per test session: a process takes a kernel only under its
# lock in FOLDER (non-blocking: one that another process holds is skipped, then waited for)
# and marks it done there. The two studies' users run on both xdist workers at once; with
# empty caches (a fresh clone, CI) every process that needed a kernel compiled it, the
# study's two pool workers and both studies side by side the same kernels at the same time.
COMPILE_ONCE = """
import fcntl, sys
from pathlib import Path
from simulate import long_study
from simulate.formulations import FORMULATIONS
from simulate.models import get_model
from simulate.run import Run, simulate
from simulate.study import study_runs

folder, which = Path(sys.argv[1]), sys.argv[2]
kernels = {}  # (model, formulation, options, backend) -> a short run on it; the long study's first
for name in long_study.LONG_MODELS:
    for formulation, cls in FORMULATIONS.items():
        if formulation not in long_study.LEFT_OUT and not cls.refusal(get_model(name)):
            kernels[name, formulation, (), long_study._backend(formulation)] = None
needed = list(kernels)
for run, _ in study_runs():
    kernels.setdefault((run.model, run.formulation, tuple(sorted(run.formulation_options.items())), run.backend),
                       run.rtol)
if which == "all":  # from the other end: the long study's worker takes those first
    needed = list(reversed(kernels))


def compile_under_lock(index, key, blocking):
    with open(folder / f"{index}.lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            return False
        if not (folder / f"{index}.done").exists():
            model, formulation, options, backend = key
            simulate(Run(model=model, formulation=formulation, formulation_options=dict(options), backend=backend,
                         rtol=kernels[key], duration=0.5))
            (folder / f"{index}.done").touch()
        return True


order = {key: index for index, key in enumerate(kernels)}
held = [key for key in needed if not compile_under_lock(order[key], key, blocking=False)]
for key in held:  # another process's: wait until it is done (or take it, if that process died)
    compile_under_lock(order[key], key, blocking=True)
"""


def compiled_once(tmp_path_factory, which: str) -> None:
    """The kernels of ``simulate study`` (``which="all"``) or of ``simulate study --long``
    (``"long"``) compiled once per test session, shared by the xdist workers (``COMPILE_ONCE``),
    in a process of its own (numba's threads stay out of the pytest worker)."""
    folder = session_folder(tmp_path_factory) / "compiled-kernels"
    folder.mkdir(exist_ok=True)
    done = subprocess.run([sys.executable, "-c", COMPILE_ONCE, str(folder), which], capture_output=True, text=True,
                          timeout=1800)
    assert done.returncode == 0, done.stderr[-3000:]


@pytest.fixture(scope="session")
def full_study(tmp_path_factory) -> Path:
    """The folder of ``simulate study`` as it is (every built-in model), run once per test
    session: the slow tests of the full study's report and of the shipped bounds share it."""
    from simulate import cli as simulate_cli

    def study(folder):
        compiled_once(tmp_path_factory, "all")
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
        compiled_once(tmp_path_factory, "long")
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
