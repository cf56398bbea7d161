"""The README's first command on a fresh machine: what a plain ``pip install -e .`` gives
must run the main job (CI installs ``[dev]``, which a newcomer's first command does not), and
a machine without the compiled backend's packages (a platform without CyRK's wheels) must
run everything on the reference backends, with no traceback."""

import os
import re
import subprocess
import sys
import venv
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
COMPILED = ("CyRK", "numba", "llvmlite")
# imports CyRK, numba and llvmlite cannot make (as on a machine without them), then the CLI
HIDDEN = f"""
import sys
class Hide:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {COMPILED!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
sys.meta_path.insert(0, Hide())
import runpy
sys.argv = sys.argv[1:]
runpy.run_module(sys.argv[0] + ".cli", run_name="__main__")
"""


def first_command() -> str:
    commands = re.findall(r"```bash\n# install, run the study[^\n]*\n([^\n]+)\n", README)
    assert len(commands) == 1, "the README's first command is not where this test looks for it"
    return commands[0]


def test_the_readme_first_command_installs_no_extra():
    command = first_command()
    assert "pip install -e . &&" in command and "[" not in command, command
    assert "simulate study" in command and "analyze report recordings/study/" in command, command


def hidden(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", HIDDEN, *argv], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)


def backend_of(path: Path) -> str:
    sys.path.insert(0, str(ROOT / "tests"))
    from plain_mcap import read_with_plain_mcap

    return read_with_plain_mcap(path)[-1]["run"]["backend"]


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_without_the_compiled_packages_every_default_run_takes_the_references(tmp_path):
    done = hidden("simulate", "pendulum", "--duration", "5", "--out", "p.mcap", cwd=tmp_path)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    assert backend_of(tmp_path / "p.mcap") == "scipy"
    done = hidden("simulate", "pendulum", "--formulation", "baumgarte", "--duration", "5", "--out", "b.mcap",
                  cwd=tmp_path)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    assert backend_of(tmp_path / "b.mcap") == "scipy"
    done = hidden("analyze", "report", ".", "--out", "r", cwd=tmp_path)
    assert done.returncode == 0 and (tmp_path / "r/report.html").exists(), done.stderr
    # asked for by name, the compiled backend is refused in one line, naming what is missing
    done = hidden("simulate", "pendulum", "--backend", "cyrk", "--out", "c.mcap", cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "CyRK" in done.stderr, done.stderr
    assert not (tmp_path / "c.mcap").exists()


@pytest.mark.slow
def test_the_readme_first_command_after_a_plain_install(tmp_path):
    """A fresh virtual environment, ``pip install -e .`` as the README says (no extra), then
    the README's main job on a reduced study (one model): it runs, on the compiled backend
    where CyRK has wheels. ``--no-compile``: the same packages and files, without pip writing
    the .pyc of all 7,900 installed modules ahead of time (a third of pip's CPU time here);
    Python writes those of the modules the commands import, as they import them."""
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    env = {key: value for key, value in os.environ.items() if key not in ("PYTHONPATH", "VIRTUAL_ENV")}
    install = subprocess.run([python, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "--no-compile",
                              "-e", str(ROOT)], env=env, capture_output=True, text=True, timeout=1800)
    assert install.returncode == 0, install.stderr[-3000:]
    have = subprocess.run([python, "-c", "import importlib.util as u; print([m for m in ('pytest', 'CyRK') "
                           "if u.find_spec(m)])"], env=env, capture_output=True, text=True)
    assert "pytest" not in have.stdout, "the plain install has the dev extra's packages"
    binaries = env_dir / "bin"
    work = tmp_path / "work"
    work.mkdir()
    for argv in (["simulate", "study", "--models", "pendulum", "--out", "recordings/study"],
                 ["analyze", "report", "recordings/study/", "--out", "report/"]):
        done = subprocess.run([binaries / argv[0], *argv[1:]], cwd=work, env=env, capture_output=True, text=True,
                              timeout=900)
        assert done.returncode == 0 and "Traceback" not in done.stderr, (argv, done.stderr[-3000:])
    assert (work / "report/report.html").exists()
    if sys.platform == "linux" and os.uname().machine == "x86_64":  # CyRK's wheels: the fast path is installed
        assert "CyRK" in have.stdout
        recording = work / "recordings/study/pendulum_acceleration_RK45_rtol1e-06.mcap"
        assert backend_of(recording) == "cyrk"


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_without_numba_simulate_mujoco_records_in_a_python_loop(tmp_path):
    """``simulate mujoco`` takes its steps in compiled code where numba is installed; without it,
    the same recording from a Python loop, no traceback."""
    pytest.importorskip("mujoco")
    sys.path.insert(0, str(ROOT / "tests"))
    from plain_mcap import read_with_plain_mcap

    model = str(ROOT / "examples" / "four-bar.xml")
    done = hidden("simulate", "mujoco", model, "--duration", "0.05", "--out", "python.mcap", cwd=tmp_path)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    done = subprocess.run([sys.executable, "-m", "simulate.cli", "mujoco", model, "--duration", "0.05", "--out",
                           "compiled.mcap"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    python, compiled = (read_with_plain_mcap(tmp_path / name) for name in ("python.mcap", "compiled.mcap"))
    assert python[2] == compiled[2] and python[3].shape == compiled[3].shape == (51, len(python[2]))
    np.testing.assert_array_equal(python[3], compiled[3])
