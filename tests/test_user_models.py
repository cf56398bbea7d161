"""A model the user writes: ``simulate model PATH.py``, models installed through the entry
point group ``driftlab.models`` (``simulate models``), model files in studies and sweeps, and
a declaration with a mistake refused in one line naming the file."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from simulate import sweep
from simulate.models import MODELS
from simulate.recording import message_class
from simulate.study import study_runs
from tests.plain_mcap import read_with_plain_mcap

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples/spherical_pendulum.py"
DOCS = ROOT / "docs/models.md"


def run(*args: str, cwd=ROOT, env_extra: dict | None = None) -> subprocess.CompletedProcess:
    """``simulate`` / ``analyze`` in a fresh process, from the repository's root as in the docs."""
    program, *rest = args
    env = os.environ | {"PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), (env_extra or {}).get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, "-m", f"{program}.cli", *rest], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=600)


def test_the_docs_include_the_example_verbatim():
    assert EXAMPLE.read_text().strip() in DOCS.read_text()
    assert EXAMPLE.read_text().strip() in (ROOT / "README.md").read_text()
    assert len(EXAMPLE.read_text().splitlines()) < 30


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_a_spinning_top_by_its_energies_end_to_end(tmp_path, rerun_cli):
    """examples/spinning_top.py, a rigid body in Euler parameters in under 30 lines with no
    derivation of its own (no mass matrix, no forces): simulated, reported (its quaternion
    norm's drift among the residuals), replayed."""
    text = (ROOT / "examples/spinning_top.py").read_text()
    assert len(text.splitlines()) <= 30 and "mass_matrix" not in text and "forces" not in text
    out = tmp_path / "top.mcap"
    result = run("simulate", "model", "examples/spinning_top.py", "--duration", "0.5", "--out", str(out))
    assert result.returncode == 0, result.stderr
    report = run("analyze", "report", str(out), "--out", str(tmp_path / "report"))
    assert report.returncode == 0, report.stderr
    summary = json.loads((tmp_path / "report/summary.json").read_text())
    assert "cone_quaternion_norm_residual" in json.dumps(summary)
    assert "cone_quaternion_norm_residual" in (tmp_path / "report/report.md").read_text()  # drawn and tabled
    rrd = tmp_path / "top.rrd"
    replay = run("analyze", "replay", str(out), "--rrd", str(rrd))
    assert replay.returncode == 0, replay.stderr
    verified = subprocess.run([rerun_cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=300)
    assert verified.returncode == 0, verified.stderr
    from test_replay import views

    assert views(rrd)["spinning-top scene"] == "3D"  # the cone drawn in space


def test_a_user_model_runs_and_keeps_its_invariants(tmp_path):
    """The spherical pendulum conserves its energy and its angular momentum about the vertical,
    computed here from the recorded states by a reader that shares no code with driftlab."""
    out = tmp_path / "sphere.mcap"
    result = run("simulate", "model", "examples/spherical_pendulum.py", "--length", "1.5", "--x0", "1.5",
                 "--formulation", "projection", "--rtol", "1e-10", "--atol", "1e-12", "--duration", "5",
                 "--out", str(out))
    assert result.returncode == 0, result.stderr
    summary, channel, names, rows, _, metadata = read_with_plain_mcap(out)
    assert channel.topic == "/spherical-pendulum/state"
    assert (schema := next(iter(summary.schemas.values()))).name == "driftlab.SphericalPendulumState", schema.name
    assert names == ["t", "x", "y", "z", "vx", "vy", "vz", "tension", "rod_residual", "rod_velocity_residual", "energy"]
    description = json.loads(metadata["model"]["description"])
    assert description["name"] == "spherical-pendulum" and metadata["model"]["parameter.length"] == "1.5"
    assert [r["expression"] for r in description["residuals"]] == ["-length**2/2 + x**2/2 + y**2/2 + z**2/2",
                                                                 "vx*x + vy*y + vz*z"]
    col = {name: rows[:, i] for i, name in enumerate(names)}
    assert col["t"][-1] == 5.0
    radius = np.sqrt(col["x"] ** 2 + col["y"] ** 2 + col["z"] ** 2)
    np.testing.assert_allclose(radius, 1.5, atol=1e-10)  # projection holds the rod
    g = 9.81
    energy = (col["vx"] ** 2 + col["vy"] ** 2 + col["vz"] ** 2) / 2 + g * col["z"]
    np.testing.assert_allclose(energy, energy[0], atol=1e-7)
    angular_momentum = col["x"] * col["vy"] - col["y"] * col["vx"]
    np.testing.assert_allclose(angular_momentum, 1.5 * 1.0, atol=1e-7)
    assert col["z"].min() < -0.5  # it did swing down, not sit still
    # the tension holds the mass on the circle: m v^2 / l - m g z / l (z up), from the states
    expected_tension = ((col["vx"] ** 2 + col["vy"] ** 2 + col["vz"] ** 2) - g * col["z"]) / 1.5
    np.testing.assert_allclose(col["tension"], expected_tension, rtol=1e-6, atol=1e-6)


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_the_docs_example_end_to_end(tmp_path, rerun_cli):
    """Exactly the commands docs/models.md shows: simulate the example, then summary, report, replay."""
    out = tmp_path / "sphere.mcap"
    assert run("simulate", "model", "examples/spherical_pendulum.py", "--out", str(out)).returncode == 0
    summary = run("analyze", "summary", str(out))
    assert summary.returncode == 0, summary.stderr
    assert "spherical-pendulum" in summary.stdout and "rod max" in summary.stdout  # rod_residual's columns
    report = run("analyze", "report", str(out), "--out", str(tmp_path / "report"))
    assert report.returncode == 0, report.stderr
    assert "spherical-pendulum" in (tmp_path / "report/report.md").read_text()
    rrd = tmp_path / "sphere.rrd"
    replay = run("analyze", "replay", str(out), "--rrd", str(rrd))
    assert replay.returncode == 0, replay.stderr
    verified = subprocess.run([rerun_cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=300)
    assert verified.returncode == 0, verified.stderr


MISTAKES = {
    "an inconsistent initial state": (("x=l, y=0", "x=l, y=l"), "violates the constraint 'rod'"),
    "a parameter without default": (('"mass", 1.0, "mass"', '"mass", help="mass"'), "parameter 'mass' has no default"),
    "a syntax error": (("m.run_defaults(", "m.run_defaults(("), "syntax error"),
    "no MODEL": (("MODEL = m", "model = m"), "defines no MODEL"),
    "a parameter named like a run option": (('"g", 9.81', '"duration", 9.81'), "--duration"),
}


@pytest.mark.parametrize("mistake", MISTAKES)
def test_a_model_file_with_a_mistake_is_one_line_exit_2(tmp_path, mistake):
    (old, new), message = MISTAKES[mistake]
    path = tmp_path / "mine.py"
    path.write_text(EXAMPLE.read_text().replace(old, new))
    out = tmp_path / "out.mcap"
    result = run("simulate", "model", str(path), "--out", str(out))
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr, result.stderr
    assert str(path) in result.stderr and message in result.stderr, result.stderr
    assert not out.exists()


def test_a_missing_model_file_is_one_line_exit_2(tmp_path):
    result = run("simulate", "model", str(tmp_path / "nowhere.py"))
    assert result.returncode == 2 and "nowhere.py" in result.stderr and len(result.stderr.splitlines()) == 1


def installed_package(tmp_path: Path) -> Path:
    """A package on the path that provides the example through the entry point group, as
    ``pip install`` of a package with ``[project.entry-points."driftlab.models"]`` leaves it."""
    site = tmp_path / "site"
    (site / "swingers").mkdir(parents=True)
    (site / "swingers/__init__.py").write_text("")
    (site / "swingers/sphere.py").write_text(EXAMPLE.read_text())
    info = site / "swingers-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: swingers\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[driftlab.models]\nspherical-pendulum = swingers.sphere\n")
    return site


def test_installed_models_are_listed_and_run(tmp_path):
    env = {"PYTHONPATH": str(installed_package(tmp_path))}
    listing = run("simulate", "models", env_extra=env)
    assert listing.returncode == 0, listing.stderr
    lines = {line.split()[0]: line for line in listing.stdout.splitlines()}
    assert {"pendulum", "vehicle", "spherical-pendulum"} <= lines.keys()
    assert "built-in" in lines["pendulum"] and "entry point swingers.sphere" in lines["spherical-pendulum"]
    assert "mass on a rigid rod" in lines["spherical-pendulum"]
    out = tmp_path / "installed.mcap"
    result = run("simulate", "model", "spherical-pendulum", "--duration", "0.5", "--out", str(out), env_extra=env)
    assert result.returncode == 0, result.stderr
    assert read_with_plain_mcap(out)[1].topic == "/spherical-pendulum/state"


def test_a_broken_installed_model_is_named_and_the_rest_listed(tmp_path):
    site = installed_package(tmp_path)
    (site / "swingers/sphere.py").write_text(EXAMPLE.read_text().replace("MODEL = m", ""))
    listing = run("simulate", "models", env_extra={"PYTHONPATH": str(site)})
    assert listing.returncode == 2
    assert "sphere.py" in listing.stderr and "defines no MODEL" in listing.stderr
    assert "pendulum" in listing.stdout and "vehicle" in listing.stdout


def test_a_sweep_names_a_model_file_relative_to_itself(tmp_path):
    (tmp_path / "models").mkdir()
    (tmp_path / "models/sphere.py").write_text(EXAMPLE.read_text())
    config = tmp_path / "sweep.toml"
    config.write_text('[sweep]\nmodels = ["pendulum", "models/sphere.py"]\nformulations = ["acceleration", "ggl"]\n'
                      '[spherical-pendulum]\nlength = [1.0, 2.0]\nvy0 = 0.5\nduration = 0.2\n')
    points = sweep.load(config)
    spheres = [p for p in points if p.file.startswith("spherical-pendulum")]
    assert len(spheres) == 4 and len(points) == 6  # 2 formulations x 2 lengths, and the pendulum's 2
    assert {p.run.model for p in spheres} == {str((tmp_path / "models/sphere.py").resolve())}
    assert sorted(p.run.parameters["length"] for p in spheres) == [1.0, 1.0, 2.0, 2.0]
    assert all(p.run.initial_state == {"vy": 0.5} for p in spheres)


def test_a_sweep_point_off_the_constraint_is_refused_before_any_work(tmp_path):
    (tmp_path / "sphere.py").write_text(EXAMPLE.read_text())
    config = tmp_path / "sweep.toml"
    config.write_text('[sweep]\nmodels = ["sphere.py"]\n[spherical-pendulum]\nlength = [1.0, 2.0]\nx0 = 1.0\n')
    with pytest.raises(sweep.UsageError, match="rod_residual"):  # x0 = 1 is off the sphere of length 2
        sweep.load(config)


def test_a_sweep_runs_a_model_file(tmp_path):
    (tmp_path / "sphere.py").write_text(EXAMPLE.read_text())
    config = tmp_path / "sweep.toml"
    config.write_text('[sweep]\nmodels = ["sphere.py"]\n[spherical-pendulum]\nlength = [1.0, 2.0]\nduration = 0.2\n')
    result = run("simulate", "sweep", str(config), "--out", str(tmp_path / "out"), "--workers", "1")
    assert result.returncode == 0, result.stderr
    index = json.loads((tmp_path / "out/sweep.json").read_text())
    files = sorted(entry["file"] for entry in index["points"])
    assert len(files) == 2 and all(f.startswith("spherical-pendulum_") for f in files)
    for file in files:
        assert read_with_plain_mcap(tmp_path / "out" / file)[3][-1, 0] == 0.2


def test_an_unknown_sweep_model_is_named(tmp_path):
    config = tmp_path / "sweep.toml"
    config.write_text('[sweep]\nmodels = ["nowhere.py"]\n')
    with pytest.raises(sweep.UsageError, match=r"sweep.toml: \[sweep\] models: .*nowhere.py"):
        sweep.load(config)


def test_the_study_takes_any_model():
    assert {run.model for run, _ in study_runs()} == set(MODELS)  # by default every built-in
    runs = study_runs([str(EXAMPLE)])
    formulations = {run.formulation for run, _ in runs}
    assert {"ggl", "projection", "baumgarte"} <= formulations  # it has a position constraint
    assert all(re.match(r"spherical-pendulum_", filename) for _, filename in runs)
    assert {run.duration for run, _ in runs} == {10.0}  # its own default duration


def test_the_study_refuses_an_unknown_model(tmp_path):
    result = run("simulate", "study", "--models", "pendulum,bogus", "--out", str(tmp_path / "study"))
    assert result.returncode == 2 and "bogus" in result.stderr and len(result.stderr.splitlines()) == 1
    assert not (tmp_path / "study").exists()


@pytest.mark.parametrize("name, message", [("pendulum", "PendulumState"), ("slider-crank", "SliderCrankState"),
                                           ("double-pendulum", "DoublePendulumState"), ("knife_edge", "KnifeEdgeState")])
def test_protobuf_message_names_are_identifiers(name, message):
    assert message_class(name, ("t", "x")).DESCRIPTOR.name == message
