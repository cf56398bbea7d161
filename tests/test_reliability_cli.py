"""Reliability, second round (issue 13), the command-line side: runs that would never end,
full disks, Ctrl-C at any moment, recordings lost to a later run, messages that mislead,
and random argument lists to both CLIs."""

import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import analyze
from analyze import cli as analyze_cli
from simulate import Run, record
from simulate import cli as simulate_cli
from simulate import study
from simulate.backends import scipy_ivp
from simulate.errors import Interrupted
from simulate.formulations import get_formulation
from simulate.models import MODELS

PENDULUM = MODELS["pendulum"]


def main(capsys, program, *argv):
    """One in-process call of ``simulate`` / ``analyze``: (exit code, stdout, stderr)."""
    try:
        code = program.main([str(arg) for arg in argv])
    except SystemExit as stop:  # argparse's own refusals
        code = stop.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(code, err, *words):
    assert code == 2 and "Traceback" not in err and err.count("\n") == 1, err
    for word in words:
        assert word in err


def python(script: str, timeout: float = 120, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, text=True,
                          timeout=timeout, **kwargs)


# -- item 4: non-finite derivatives, out-of-range options and initial states -------------------------

@pytest.mark.parametrize("argv, named", [
    (["pendulum", "--formulation", "baumgarte", "--omega", "1e300"], "omega"),
    (["pendulum", "--formulation", "baumgarte", "--zeta", "1e-300"], "zeta"),
    (["pendulum", "--vx0", "1e300"], "vx0"),  # consistent (the pendulum hangs at x = 0), but overflows
])
def test_options_and_initial_states_beyond_their_ranges_are_refused(argv, named, tmp_path, capsys):
    out = tmp_path / "run.mcap"
    code, _, err = main(capsys, simulate_cli, *argv, "--duration", "1", "--out", out)
    assert_one_line_error(code, err, named)
    assert not out.exists()


def test_a_derivative_that_is_not_finite_at_the_start_fails_the_run_instead_of_hanging(tmp_path):
    """NaN forces from t = 0 (what omega = 1e300 gave): scipy's first step size is NaN and
    its step() retried for ever. Now the run ends as failed, recorded as such (exit 3)."""
    out = tmp_path / "nan.mcap"
    result = python(f"""
        import dataclasses, sys
        import numpy as np
        from simulate import cli, run
        from simulate.models import MODELS
        nan_forces = lambda t, q, v, p: np.full(2, np.nan)
        model = dataclasses.replace(MODELS["pendulum"], forces=nan_forces, batch=None)
        run.get_model = lambda name: model
        sys.exit(cli.main(["pendulum", "--duration", "1", "--out", {str(out)!r}]))
    """, timeout=120)
    assert result.returncode == 3, result.stderr
    assert "not finite" in result.stderr and "Traceback" not in result.stderr
    assert analyze.load(out).status == "failed"


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_a_signal_is_honoured_within_a_second_whatever_the_solver_does(tmp_path):
    """A right-hand side that never returns (a solver looping inside one step): SIGTERM
    still ends the command at once, exit 130, nothing left behind."""
    out = tmp_path / "stuck.mcap"
    script = f"""
        import sys
        from simulate import cli
        from simulate.formulations.acceleration import Acceleration
        plain = Acceleration.rhs
        def stuck(self, t, y):
            while t > 0.5:
                pass
            return plain(self, t, y)
        Acceleration.rhs = stuck
        print("started", flush=True)
        sys.exit(cli.main(["pendulum", "--duration", "10", "--backend", "scipy", "--out", {str(out)!r}]))
    """
    process = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        assert process.stdout.readline() == "started\n"
        deadline = time.monotonic() + 120
        while not any(p.name.endswith(".tmp") for p in tmp_path.iterdir()) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # well inside the endless step
        process.send_signal(signal.SIGTERM)
        sent = time.monotonic()
        _, stderr = process.communicate(timeout=60)
        elapsed = time.monotonic() - sent
    finally:
        process.kill()
    assert process.returncode == 130 and "Traceback" not in stderr, stderr
    assert elapsed < 10  # a second of grace, and the rest for a loaded machine
    assert list(tmp_path.iterdir()) == []


# -- item 5: one step across the whole grid -----------------------------------------------------------

def test_a_step_spanning_the_whole_grid_is_sampled_in_blocks_and_can_be_interrupted():
    """The pendulum at rest: its steps grow without bound and one covers the rest of a
    10^5 s grid of 0.1 s (10^6 points). They are handed on in bounded blocks, exactly at
    k * dt, and a stop requested after the first block is honoured there."""
    p = PENDULUM.parameter_vector({"v0": 0.0})
    formulation = get_formulation("acceleration")(PENDULUM, p)
    blocks = []

    def stop_soon(t):
        if sum(len(b) for b in blocks) > 10_000:
            raise Interrupted("SIGTERM")

    outcome = scipy_ivp.integrate(formulation, PENDULUM.consistent_initial_state(p, {}), 1e5, method="RK45",
                                  rtol=1e-6, atol=1e-9, sample_dt=0.1, on_progress=stop_soon,
                                  on_samples=lambda t, y: blocks.append(t))
    assert outcome.status == "interrupted"
    assert max(len(b) for b in blocks) <= 2**16  # never the 10^6 points at once
    times = np.concatenate(blocks)
    assert 10_000 < len(times) < 10_000 + 2**16
    assert np.array_equal(times, np.arange(len(times)) * 0.1)


def test_sampling_in_blocks_gives_the_grid_of_a_single_evaluation():
    """The same run sampled on a grid of 0.001 s over 20 s, each step's grid in blocks: the
    times are k * dt exactly, and the end of the run is kept."""
    p = PENDULUM.parameter_vector({"v0": 0.0})
    formulation = get_formulation("acceleration")(PENDULUM, p)
    blocks = []
    scipy_ivp.integrate(formulation, PENDULUM.consistent_initial_state(p, {}), 20.0, method="RK45", rtol=1e-6,
                        atol=1e-9, sample_dt=1e-3, on_samples=lambda t, y: blocks.append(t))
    times = np.concatenate(blocks)
    assert np.array_equal(times, np.arange(20_001) * 1e-3)


# -- item 12: a full disk ---------------------------------------------------------------------------

def full_disk_shell(command: str) -> subprocess.CompletedProcess:
    """``command`` run with /mnt-like FOLDER a 64 KiB tmpfs (a private mount namespace; root only)."""
    if shutil.which("unshare") is None:
        pytest.skip("unshare is not available")
    probe = subprocess.run(["unshare", "-m", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("no private mount namespace here (needs root)")
    return subprocess.run(["unshare", "-m", "sh", "-c", command], capture_output=True, text=True, timeout=300)


def test_a_full_disk_is_a_one_line_error_and_leaves_nothing(tmp_path):
    full = tmp_path / "full"
    full.mkdir()
    result = full_disk_shell(f"mount -t tmpfs -o size=64k tmpfs {full} && {sys.executable} -m simulate.cli pendulum "
                             f"--duration 100 --sample-dt 0.001 --out {full}/run.mcap; echo rc=$?; ls -A {full}")
    assert "rc=2\n" in result.stdout and result.stdout.endswith("rc=2\n"), result.stdout + result.stderr
    assert "Traceback" not in result.stderr and result.stderr.count("\n") == 1
    assert "run.mcap" in result.stderr and "No space left on device" in result.stderr


def test_a_replay_onto_a_full_disk_is_a_one_line_error_and_leaves_nothing(tmp_path):
    """A real full disk (a 64 KiB tmpfs; the replay is about 150 KiB), three replays in one
    process: with Rerun's own file sink on it, 1 replay in 4 hung in flush() or
    disconnect(), and the others logged Rerun's errors over several lines before ours."""
    source = tmp_path / "run.mcap"
    record(Run(model="pendulum", duration=20.0), source)
    full = tmp_path / "full"
    full.mkdir()
    script = tmp_path / "replays.py"
    script.write_text(f"import os\nfrom analyze.cli import main\nfor _ in range(3):\n"
                      f"    code = main(['replay', {str(source)!r}, '--rrd', {str(full / 'x.rrd')!r}])\n"
                      f"    print(f'rc={{code}}', os.listdir({str(full)!r}), flush=True)\n")
    result = full_disk_shell(f"mount -t tmpfs -o size=64k tmpfs {full} && timeout -s KILL 90 {sys.executable} {script}")
    assert result.stdout == "rc=2 []\n" * 3, result.stdout + result.stderr  # never hung (killed), nothing left
    assert result.stderr == f"analyze: error: cannot write {full}/x.rrd: No space left on device\n" * 3, result.stderr


# -- item 15: Ctrl-C at any moment --------------------------------------------------------------------

@pytest.mark.parametrize("program, argv, module", [
    ("simulate.cli", ["pendulum", "--duration", "1", "--backend", "scipy"], "scipy"),
    ("simulate.cli", ["pendulum", "--duration", "1"], "llvmlite.binding"),  # the default backend's compiler
    ("simulate.cli", ["study"], "simulate.sweep"),  # as the study starts its workers
    ("simulate.cli", ["pendulum", "--duration", "1"], "google.protobuf"),
])
def test_ctrl_c_while_the_command_starts_gives_no_traceback(program, argv, module, tmp_path):
    """Ctrl-C in the first half second: delivered here while ``module`` is being imported
    (a meta-path hook sends SIGINT to the process then), so the moment is the same every run."""
    result = python(f"""
        import os, runpy, signal, sys
        class CtrlC:
            def find_spec(self, name, path=None, target=None):
                if name == {module!r}:
                    sys.meta_path.remove(self)
                    os.kill(os.getpid(), signal.SIGINT)
                return None
        sys.meta_path.insert(0, CtrlC())
        sys.argv = ["simulate", *{argv!r}]
        runpy.run_module({program!r}, run_name="__main__")
    """, cwd=tmp_path)
    assert result.returncode == 130, result.stderr
    assert "Traceback" not in result.stderr and result.stderr.count("\n") == 1


@pytest.mark.parametrize("command", ["report", "replay"])
def test_ctrl_c_in_a_report_or_replay_exits_130_without_traceback(command, tmp_path, capsys, monkeypatch):
    source = tmp_path / "run.mcap"
    record(Run(model="pendulum", duration=2.0), source)

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    if command == "report":
        from analyze import report
        monkeypatch.setattr(report, "write_report", ctrl_c)
        argv = ["report", source, "--out", tmp_path / "report"]
    else:
        from analyze import replay
        monkeypatch.setattr(replay, "send_recordings", ctrl_c)
        argv = ["replay", source, "--rrd", tmp_path / "out.rrd"]
    code, _, err = main(capsys, analyze_cli, *argv)
    assert code == 130 and "Traceback" not in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


# -- item 17: tolerances IDA cannot honour ------------------------------------------------------------

@pytest.mark.parametrize("formulation", ["velocity", "ggl"])
def test_an_atol_that_ida_cannot_honour_is_refused_up_front(formulation, tmp_path, capsys):
    out = tmp_path / "run.mcap"
    code, _, err = main(capsys, simulate_cli, "pendulum", "--formulation", formulation, "--atol", "1e-200",
                        "--duration", "0.5", "--out", out)
    assert_one_line_error(code, err, "atol", "1e-200")
    assert not out.exists()
    # the smallest one accepted is honoured: the run completes
    code, _, err = main(capsys, simulate_cli, "pendulum", "--formulation", formulation, "--atol", "1e-140",
                        "--duration", "0.5", "--out", out)
    assert code == 0 and analyze.load(out).status == "ok", err


# -- item 20 and issue 14 item 1: no recording lost by accident -----------------------------------------

SMALL = ("--models", "pendulum,vehicle")  # with small_study: the source's two models (15 runs), not all seven


@pytest.fixture
def small_study(monkeypatch):
    monkeypatch.setattr(study, "RTOL_LADDER", (1e-4,))
    monkeypatch.setattr(study, "HORIZONS", {"pendulum": 1.0, "vehicle": 1.0})


def listing(folder):
    return sorted(p.name for p in folder.iterdir())


def test_a_study_rerun_replaces_its_folder_as_a_whole(small_study, tmp_path, capsys):
    out = tmp_path / "recordings" / "study"
    assert main(capsys, simulate_cli, "study", *SMALL, "--out", out)[0] == 0
    first = listing(out)
    assert main(capsys, simulate_cli, "study", *SMALL, "--out", out)[0] == 0
    assert listing(out) == first  # no ...failed.mcap added by the second study
    assert not any(".failed." in name for name in first)
    expected = {filename for _, filename in study.study_runs(["pendulum", "vehicle"])}
    assert {name for name in first if name.endswith(".mcap")} == expected
    assert listing(tmp_path / "recordings") == ["study"]  # nothing left beside it


def test_an_interrupted_study_leaves_the_previous_one_as_it_was(small_study, tmp_path, capsys, monkeypatch):
    out = tmp_path / "study"
    assert main(capsys, simulate_cli, "study", *SMALL, "--out", out)[0] == 0
    before = {name: (out / name).read_bytes() for name in listing(out)}
    runs = []

    def ctrl_c(t):
        raise Interrupted("SIGINT")

    def interrupted_third(run, path, **kwargs):
        runs.append(path)
        return record(run, path, **(kwargs | {"on_progress": ctrl_c} if len(runs) == 3 else kwargs))

    monkeypatch.setattr(simulate_cli, "record", interrupted_third)
    code, _, err = main(capsys, simulate_cli, "study", *SMALL, "--out", out, "--workers", "1")  # (record is patched here)
    assert code == 130 and "Traceback" not in err
    assert {name: (out / name).read_bytes() for name in listing(out)} == before
    assert listing(tmp_path) == ["study"]


# ``simulate study ARGS...`` with the pendulum's horizon 100 times its own (in the main process,
# which makes the runs): the pendulum's study then takes minutes, not the second or two it now does
LONG_PENDULUM_STUDY = """
import runpy, sys
import simulate.study
simulate.study.HORIZONS = {**simulate.study.HORIZONS, "pendulum": 100 * simulate.study.HORIZONS["pendulum"]}
sys.argv = ["simulate", *sys.argv[1:]]
runpy.run_module("simulate.cli", run_name="__main__")
"""


def start_study(out):
    """The pendulum's study over 100 times its horizon (minutes): mid-run for as long as a test needs."""
    return subprocess.Popen([sys.executable, "-c", LONG_PENDULUM_STUDY, "study", "--models", "pendulum", "--out",
                             str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def wait_for_study_folder(beside, taken=(), timeout=120.0):
    """A study's temporary folder beside ``beside`` (none of ``taken``), once it holds a recording."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for folder in beside.glob(".study.*.tmp"):
            if folder not in taken and any(folder.glob("*.mcap")):
                return folder
        time.sleep(0.05)
    raise AssertionError("no study started recording")


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_a_study_removes_what_a_killed_study_left_and_not_a_live_ones(small_study, tmp_path, capsys):
    recordings = tmp_path / "recordings"
    out = recordings / "study"
    older = recordings / ".study.d1y7ngv3.tmp"  # as studies left them before they locked their folder
    older.mkdir(parents=True)
    (older / "pendulum_acceleration_RK45_rtol1e-03.mcap").write_bytes(b"\0" * 100)
    killed = start_study(out)
    try:
        left = wait_for_study_folder(recordings, {older})
    finally:
        killed.kill()
        killed.wait(timeout=30)
    live = start_study(out)
    try:
        running = wait_for_study_folder(recordings, {older, left})
        assert main(capsys, simulate_cli, "study", "--models", "pendulum", "--out", out)[0] == 0
        assert sorted(recordings.glob(".*")) == [running]  # the killed study's and the older leftover are gone
        assert listing(out) == sorted([".driftlab-study", *(name for _, name in study.study_runs(["pendulum"]))])
        assert live.poll() is None and any(running.glob("*.mcap"))  # the live study goes on
        live.send_signal(signal.SIGTERM)
        _, stderr = live.communicate(timeout=60)
    finally:
        live.kill()
    assert live.returncode == 130 and "Traceback" not in stderr, stderr  # (its runs were on the worker pool)
    assert stderr.strip().splitlines()[-1] == f"study: interrupted by SIGTERM; {out}/ is left as it was", stderr
    assert listing(recordings) == ["study"]  # stopped, the live study removed its folder itself


def test_a_study_does_not_replace_a_folder_it_did_not_make(small_study, tmp_path, capsys):
    mine = tmp_path / "mine.mcap"
    record(Run(model="pendulum", duration=1.0), mine)
    code, _, err = main(capsys, simulate_cli, "study", "--out", tmp_path)
    assert_one_line_error(code, err, str(tmp_path))
    assert listing(tmp_path) == ["mine.mcap"]


def test_a_single_run_never_replaces_a_file_without_overwrite(tmp_path, capsys):
    out = tmp_path / "run.mcap"
    assert main(capsys, simulate_cli, "pendulum", "--duration", "1", "--out", out)[0] == 0
    before = out.read_bytes()
    code, _, err = main(capsys, simulate_cli, "pendulum", "--duration", "2", "--out", out)
    assert_one_line_error(code, err, str(out), "--overwrite")
    assert out.read_bytes() == before
    assert main(capsys, simulate_cli, "pendulum", "--duration", "2", "--out", out, "--overwrite")[0] == 0
    assert analyze.load(out).data["t"].iloc[-1] == 2.0


def test_default_file_names_name_every_setting_that_differs_from_the_defaults(tmp_path, capsys, monkeypatch):
    """Issue 14's example session: ``simulate vehicle --steer-amplitude 0.4 --sample-dt 0.05``
    overwrote the study's default-named vehicle run. Its name now says what differs, and
    single runs go to recordings/, the study to recordings/study/."""
    monkeypatch.chdir(tmp_path)
    assert main(capsys, simulate_cli, "pendulum", "--duration", "1")[0] == 0
    assert main(capsys, simulate_cli, "pendulum", "--duration", "1", "--v0", "2", "--rtol", "1e-8",
                "--atol", "1e-9", "--sample-dt", "0.01")[0] == 0
    code, _, err = main(capsys, simulate_cli, "pendulum", "--duration", "1", "--v0", "1")  # v0's default: the same name
    assert_one_line_error(code, err, "exists")
    assert listing(tmp_path / "recordings") == [
        "pendulum_acceleration_RK45_rtol1e-03_duration=1.mcap",
        "pendulum_acceleration_RK45_rtol1e-08_v0=2_atol=1e-09_duration=1_sample_dt=0.01.mcap"]
    other = "scipy" if Run(model="vehicle").backend_name() == "cyrk" else "cyrk"  # not the default backend
    names = {Run(model="vehicle", parameters={"steer_amplitude": 0.4}, sample_dt=0.05).default_filename(),
             Run(model="vehicle").default_filename(), Run(model="vehicle", backend=other).default_filename(),
             Run(model="vehicle", initial_state={"vx": 0.0}).default_filename()}  # vx0 = 0 is the default
    assert names == {"vehicle_acceleration_RK45_rtol1e-05_steer_amplitude=0.4_sample_dt=0.05.mcap",
                     "vehicle_acceleration_RK45_rtol1e-05.mcap", f"vehicle_acceleration_RK45_rtol1e-05_backend={other}.mcap"}
    assert simulate_cli.build_parser().parse_args(["study"]).out.as_posix() == "recordings/study"


# -- issue 14 item 4: atol follows rtol ---------------------------------------------------------------

def test_atol_follows_rtol_when_only_rtol_is_given(tmp_path, capsys):
    out = tmp_path / "run.mcap"
    assert main(capsys, simulate_cli, "pendulum", "--rtol", "1e-9", "--duration", "20", "--out", out)[0] == 0
    followed = analyze.load(out)
    assert float(followed.metadata["atol"]) == pytest.approx(1e-12, rel=1e-12)  # 1e-9 x 1e-3, the study's ratio
    given_atol = tmp_path / "given.mcap"
    assert main(capsys, simulate_cli, "pendulum", "--rtol", "1e-9", "--atol", "1e-6", "--duration", "20",
                "--out", given_atol)[0] == 0
    explicit = analyze.load(given_atol)
    assert float(explicit.metadata["atol"]) == 1e-6
    # what the user asked for: at "rtol 1e-9" the cable's length holds to ~1e-9 of itself, as in the
    # study's row; with atol left at 1e-6 the position error is allowed to be a thousand times that
    assert followed.data["position_residual"].abs().max() < 1e-3 * explicit.data["position_residual"].abs().max()
    defaults = tmp_path / "defaults.mcap"
    assert main(capsys, simulate_cli, "vehicle", "--duration", "1", "--out", defaults)[0] == 0
    assert analyze.load(defaults).metadata["atol"] == "1e-08"  # no rtol given: the model's own pair


# -- item 21: messages that mislead -------------------------------------------------------------------

def test_a_sweep_of_a_folder_names_the_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = main(capsys, simulate_cli, "sweep", ".", "--out", "out")
    assert_one_line_error(code, err, "'.'", "Is a directory")
    assert not (tmp_path / "out").exists()


def test_rerun_without_a_display_is_one_line_at_once(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("a display is always there")
    out = tmp_path / "run.mcap"
    code, _, err = main(capsys, simulate_cli, "pendulum", "--duration", "1", "--rerun", "--out", out)
    assert_one_line_error(code, err, "--rerun", "DISPLAY")
    assert not out.exists()


# -- random argument lists to both CLIs -----------------------------------------------------------------

VALUES = st.sampled_from(["0", "-1", "1", "2", "0.5", "1e-3", "1e-9", "1e300", "-1e300", "nan", "inf", "x", "",
                          "1e-200", "1e6"])
SIMULATE_OPTIONS = ["--length", "--mass", "--g", "--v0", "--wheelbase", "--drag", "--steer-amplitude", "--x0", "--y0",
                    "--vx0", "--vy0", "--omega0", "--omega", "--zeta", "--rtol", "--atol", "--sample-dt", "--method",
                    "--backend", "--formulation", "--on-singular", "--bogus"]
WORDS = st.sampled_from(["acceleration", "velocity", "ggl", "baumgarte", "projection", "velocity-naive", "RK45",
                         "LSODA", "IDA", "ida", "scipy", "lstsq", "stop", "--timing", "--overwrite"])


@st.composite
def simulate_argv(draw):
    argv = [draw(st.sampled_from(["pendulum", "vehicle", "rocket", "--nonsense"]))]
    for _ in range(draw(st.integers(0, 4))):
        option = draw(st.sampled_from(SIMULATE_OPTIONS))
        value = draw(st.one_of(VALUES, WORDS))
        argv += [option, value] if draw(st.booleans()) else [f"{option}={value}"]
    # a bounded horizon (a valid long one is a long run, not a bug), unless the value is refused
    return argv + ["--duration", draw(st.sampled_from(["0.2", "1", "0", "-2", "nan", "x"]))]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(argv=simulate_argv())
def test_simulate_answers_any_argument_list_with_a_documented_exit_code(argv, tmp_path, capsys):
    out = tmp_path / "prop" / "run.mcap"
    shutil.rmtree(out.parent, ignore_errors=True)
    code, _, err = main(capsys, simulate_cli, *argv, "--out", out)
    assert code in (0, 2, 3, 4, 130) and "Traceback" not in err, (argv, err)  # 4: analyze, some inputs unreadable
    if code == 2:
        assert err.count("\n") == 1, err
    if code == 0:
        assert analyze.load(out).status == "ok"
    elif code == 3:  # recorded as failed, under its own name beside the output path when it exists
        assert analyze.load(out).status == "failed"
    else:
        assert not out.exists()
    assert not [p for p in out.parent.glob("*") if p.name.endswith(".tmp")] if out.parent.exists() else True


@pytest.fixture(scope="module")
def analyze_inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("prop-analyze")
    record(Run(model="pendulum", duration=2.0), folder / "good.mcap")
    (folder / "bad.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(64))
    (folder / "empty").mkdir()
    return folder


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(command=st.sampled_from(["summary", "replay", "bogus"]),  # report: see the test below
       inputs=st.lists(st.sampled_from(["good.mcap", "bad.mcap", "missing.mcap", "empty", "."]), max_size=3),
       output=st.sampled_from(["out", "out.rrd", "good.mcap", "empty", "deep/er/out.rrd", ""]),
       extra=st.lists(st.sampled_from(["--json", "--out", "--rrd"]), max_size=2))
def test_analyze_answers_any_argument_list_with_a_documented_exit_code(command, inputs, output, extra, analyze_inputs,
                                                                      tmp_path, capsys):
    extra = [e for e in extra if e not in ("--serve-web", "--spawn")]  # (a viewer: serves until Ctrl-C, or spawned)
    target = tmp_path / "prop" / output if output else tmp_path / "prop"
    shutil.rmtree(tmp_path / "prop", ignore_errors=True)
    (tmp_path / "prop").mkdir()
    argv = [command, *(analyze_inputs / name for name in inputs)]
    argv += {"report": ["--out", target], "replay": ["--rrd", target]}.get(command, []) + extra
    before = sorted(p.name for p in analyze_inputs.iterdir())
    code, _, err = main(capsys, analyze_cli, *argv)
    assert code in (0, 2, 3, 4, 130) and "Traceback" not in err, (argv, err)  # 4: analyze, some inputs unreadable
    if code not in (0, 4) and output:  # 4: the good inputs were reported or replayed, the bad ones named
        assert not target.exists() or target.is_dir() and not any(target.iterdir()), argv
    if code == 4:
        assert "bad.mcap" in err, err
    assert sorted(p.name for p in analyze_inputs.iterdir()) == before  # the inputs are never touched


def test_a_report_refused_for_a_bad_recording_leaves_nothing_at_its_output(analyze_inputs, tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = main(capsys, analyze_cli, "report", analyze_inputs / "bad.mcap", "--out", out)
    assert code == 2 and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())
