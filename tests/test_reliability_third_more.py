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
