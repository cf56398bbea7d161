"""Reliability, third round (issue 26), items 12 and 17-20: Ctrl-C while a command is still
importing, the pytest plugin's node ids and duplicates, the study folder's mode, warnings
and a bad display, progress on long reports and derivations. Each test failed on the code
before the fix it names."""

import os
import signal
import subprocess
import sys
import textwrap
import time
import tomllib
from pathlib import Path

import pytest

from simulate import Run, record

ROOT = Path(__file__).resolve().parents[1]


def console_script(program: str) -> str:
    """What the console script ``program`` runs, as pyproject.toml declares it (a venv's
    generated script may predate the declaration)."""
    target = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"][program]
    module, function = target.split("#")[0].strip().split(":")
    return f"import sys\nfrom {module} import {function}\nsys.exit({function}())\n"


def one_line_130(result_code: int, err: str) -> None:
    assert result_code == 130 and "Traceback" not in err and err.count("\n") == 1, (result_code, err)


# -- 20: Ctrl-C while the command is still importing ------------------------------------------------

@pytest.mark.parametrize("program, argv, module", [
    ("simulate", ["pendulum", "--duration", "1"], "numpy"),  # the first of simulate.cli's own imports
    ("simulate", ["pendulum", "--duration", "1"], "simulate.formulations"),
    ("analyze", ["summary", "."], "pandas"),
    ("analyze", ["summary", "."], "analyze.drift"),
])
def test_ctrl_c_while_the_console_script_imports_exits_130_with_one_line(program, argv, module, tmp_path):
    """SIGINT sent by a meta-path hook while ``module`` is imported by the console script
    itself, before its ``main`` runs: the same moment every run."""
    hook = textwrap.dedent(f"""
        import os, signal, sys
        class CtrlC:
            def find_spec(self, name, path=None, target=None):
                if name == {module!r}:
                    sys.meta_path.remove(self)
                    os.kill(os.getpid(), signal.SIGINT)
                return None
        sys.meta_path.insert(0, CtrlC())
        sys.argv = [{program!r}, *{argv!r}]
    """)
    result = subprocess.run([sys.executable, "-c", hook + console_script(program)], capture_output=True, text=True,
                            cwd=tmp_path, timeout=120)
    one_line_130(result.returncode, result.stderr)
    assert os.listdir(tmp_path) == []


def _started_importing(pid: int, timeout: float = 60.0) -> None:
    """Until the process has loaded numpy's extension: past the interpreter's own start
    (which no program can guard), into the command's imports."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if "_multiarray_umath" in Path(f"/proc/{pid}/maps").read_text():
                return
        except FileNotFoundError:
            break
        time.sleep(0.002)
    raise AssertionError("the command never imported numpy")


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc to see what a process has loaded")
@pytest.mark.parametrize("delay", [0.0, 0.1, 0.3, 0.6, 1.2])
def test_ctrl_c_at_any_delay_after_simulate_starts_exits_130_with_one_line(delay, tmp_path):
    """A real SIGINT at several delays after the imports began: while importing, while the
    run sets up, during the run. Either nothing is written or the run is recorded as
    interrupted; never a traceback, never death by the signal."""
    out = tmp_path / "run.mcap"
    child = subprocess.Popen([sys.executable, "-c", f"import sys; sys.argv = ['simulate', 'pendulum', '--duration', "
                              f"'1e4', '--out', {str(out)!r}]\n" + console_script("simulate")],
                             stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, cwd=tmp_path)
    _started_importing(child.pid)
    time.sleep(delay)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=120)
    one_line_130(child.returncode, err)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left in ([], ["run.mcap"]), left  # never a temporary file beside it
    if left:
        import analyze
        assert analyze.load(out).status == "interrupted"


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
    assert result.stdout.count("p-projection.mcap: position_residual: max |r|") == 1, result.stdout
    assert result.stdout.count("p[1].mcap: position_residual: max |r|") == 1, result.stdout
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
