"""The README's console sessions, run exactly as written, in a fresh folder: every command
gives the output the README shows (a line ending in "..." is shown cut short) and the exit
code it implies (2 where it shows an error); and a study's recordings are left as they were."""

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
SESSIONS = {title: block for title, block in
            re.findall(r"^## ([^\n]+)\n(?:(?!^## ).)*?```console\n(.*?)```", README, flags=re.S | re.M)}


def commands(block: str) -> list[tuple[str, list[str]]]:
    """(command, expected output lines) of a console block."""
    steps = []
    for line in block.splitlines():
        if line.startswith("$ "):
            steps.append((line[2:], []))
        else:
            steps[-1][1].append(line)
    return steps


def normal(text: str) -> str:
    return " ".join(text.split())


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
@pytest.mark.parametrize("title", ["An example session", "Your own mechanism"])
def test_a_readme_session_runs_as_written(title, tmp_path):
    assert title in SESSIONS, sorted(SESSIONS)
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    study = tmp_path / "recordings/study"  # a study's folder, which no single run may touch
    study.mkdir(parents=True)
    (study / "pendulum_acceleration_RK45_rtol1e-03.mcap").write_bytes(b"the study's recording")
    env = os.environ | {"PYTHONPATH": str(ROOT), "COLUMNS": "200"}
    for command, expected in commands(SESSIONS[title]):
        program, *args = shlex.split(command.split("#")[0])
        done = subprocess.run([sys.executable, "-m", f"{program}.cli", *args], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=600)
        shown = [normal(line) for line in (done.stdout + done.stderr).splitlines() if line.strip()]
        wants_error = any("error:" in line for line in expected)
        assert done.returncode == (2 if wants_error else 0), (command, done.stderr)
        for line in expected:
            want = normal(line.removesuffix("..."))
            assert any(got == want or (line.endswith("...") and got.startswith(want)) for got in shown), \
                (command, line, shown)
    assert [p.name for p in study.iterdir()] == ["pendulum_acceleration_RK45_rtol1e-03.mcap"]
    assert (study / "pendulum_acceleration_RK45_rtol1e-03.mcap").read_bytes() == b"the study's recording"
