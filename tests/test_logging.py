"""The public logging API (simulate/log.py, docs/logging.md): loops written here by hand
record through it, and what they record is checked against the loops' own arrays, the plain
``mcap`` reader and ``analyze``'s recomputation from the description's formulas."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from plain_mcap import read_with_plain_mcap

import analyze
from analyze.cli import main as analyze_main
from simulate import Description, Simulator, UsageError, open_recording

ROOT = Path(__file__).resolve().parents[1]
LENGTH, G, H, STEPS = 1.0, 9.81, 2e-3, 1500


def pendulum_description(**changes) -> Description:
    """A pendulum in Cartesian coordinates, y up, with a measured field (its radius) and an
    extra that uses it."""
    arguments = dict(
        name="hand-pendulum", summary="mass on a rod, semi-implicit Euler in a test", mechanism="pendulum",
        parameters={"length": (LENGTH, "m"), "g": (G, "m/s^2")},
        coordinates={"x": "m", "y": "m"}, velocities={"vx": "m/s", "vy": "m/s"},
        reactions={"pull": "N/kg"}, measured={"radius": "m"},
        residuals=[("rod", "x**2 + y**2 - length**2", "m^2", "position", "length**2"),
                   ("rod_rate", "x*vx + y*vy", "m^2/s", "velocity")],
        extras=[("energy", "(vx**2 + vy**2)/2 + g*y", "J/kg", True), ("stretch", "radius - length", "m")],
        geometry={"points": {"pivot": ["0", "0"], "bob": ["x", "y"]}, "links": [("pivot", "bob")],
                  "bodies": ["bob"], "trails": ["bob"], "size": "length",
                  "arrows": {"pull": ("bob", ["-pull*x/length", "-pull*y/length"])}})
    return Description(**(arguments | changes))


SIMULATOR = Simulator(name="test-loop", version="0.1", integrator="semi-implicit Euler", timestep=H,
                      settings={"substeps": 1, "note": "by hand"})


def pendulum_loop():
    """The loop's own record of every sample: t, q, v, the pull and the radius."""
    q, v = np.array([LENGTH, 0.0]), np.array([0.0, 0.5])
    T, Q, V, pull, radius = [], [], [], [], []
    for step in range(STEPS):
        k = (v @ v - G * q[1]) / (q @ q)  # keeps d²/dt² |q|² = 0: the length itself drifts
        T.append(step * H), Q.append(q), V.append(v), pull.append(k * LENGTH), radius.append(np.hypot(*q))
        v = v + H * (-k * q + [0.0, -G])
        q = q + H * v
    return np.array(T), np.array(Q), np.array(V), np.array(pull)[:, None], np.array(radius)[:, None]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The loop recorded one sample at a time, and its arrays."""
    path = tmp_path_factory.mktemp("logged") / "hand.mcap"
    T, Q, V, pull, radius = loop = pendulum_loop()
    with open_recording(path, pendulum_description(), simulator=SIMULATOR) as rec:
        for i in range(len(T)):
            rec.append(T[i], Q[i], V[i], reactions=pull[i], measured=radius[i])
        rec.stats["steps"] = len(T) - 1
    return path, loop


def test_a_hand_written_loop_records_what_it_computed(recorded):
    path, (T, Q, V, pull, radius) = recorded
    summary, channel, names, rows, log_times, metadata = read_with_plain_mcap(path)
    assert channel.topic == "/hand-pendulum/state"
    assert names == ["t", "x", "y", "vx", "vy", "pull", "radius", "rod_residual", "rod_rate_residual", "energy",
                     "stretch"]
    assert np.array_equal(rows[:, :7], np.hstack([T[:, None], Q, V, pull, radius]))
    assert np.array_equal(log_times, np.rint(T * 1e9).astype(np.uint64))
    # the residuals, recorded by the recorder from the formulas, against the loop's own arrays
    x, y, vx, vy = Q[:, 0], Q[:, 1], V[:, 0], V[:, 1]
    np.testing.assert_allclose(rows[:, 7], x**2 + y**2 - LENGTH**2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rows[:, 8], x * vx + y * vy, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rows[:, 10], radius[:, 0] - LENGTH, rtol=1e-12, atol=1e-15)
    assert np.abs(rows[:, 7]).max() > 1e-3  # semi-implicit Euler with the pull at the acceleration level drifts
    run = metadata["run"]
    assert run["simulator"] == "test-loop" and run["simulator_version"] == "0.1" and run["version.test-loop"] == "0.1"
    assert run["method"] == "semi-implicit Euler" and float(run["timestep"]) == H == float(run["option.step"])
    assert run["option.substeps"] == "1" and run["option.note"] == "by hand" and run["status"] == "ok"
    assert float(run["initial.vy"]) == 0.5 and float(run["duration"]) == T[-1]
    assert float(run["stats.steps"]) == STEPS - 1 and float(run["parameter.g"]) == G
    description = json.loads(metadata["model"]["description"])
    assert description["mechanism"] == "pendulum" and description["measured"] == ["radius"]


def test_analyze_recomputes_the_recorded_residuals_from_the_formulas(recorded):
    path, _ = recorded
    run = analyze.load(path)
    assert run.description.mechanism == "pendulum" and run.description.measured == ("radius",)
    recomputed = analyze.recomputed_residuals(run)
    for name in ("rod_residual", "rod_rate_residual", "energy", "stretch"):
        assert np.array_equal(recomputed[name].to_numpy(), run.data[name].to_numpy()), name
    assert all(d <= 1e-12 for d in analyze.residual_check(run).values())
    entry = analyze.run_summary(run)
    assert entry["recorded_residuals_agree"] and entry["formulation"] == "test-loop"
    assert entry["cost"]["steps"] == STEPS - 1
    assert entry["residuals"]["rod_residual"]["max"] == np.abs(run.data["rod_residual"]).max()


def test_a_block_appended_at_once_is_the_same_file(recorded, tmp_path):
    path, (T, Q, V, pull, radius) = recorded
    again = tmp_path / "block.mcap"
    with open_recording(again, pendulum_description(), simulator=SIMULATOR) as rec:
        rec.append_block(T[:700], Q[:700], V[:700], reactions=pull[:700], measured=radius[:700])
        for i in range(700, 710):
            rec.append(T[i], Q[i], V[i], reactions=pull[i], measured=radius[i])
        rec.append_block(T[710:], Q[710:], V[710:], reactions=pull[710:], measured=radius[710:, 0])
        rec.stats["steps"] = len(T) - 1
    assert again.read_bytes() == path.read_bytes()


def test_uncompressed_chunks_hold_the_same_rows(recorded, tmp_path):
    path, (T, Q, V, pull, radius) = recorded
    plain = tmp_path / "plain.mcap"
    with open_recording(plain, pendulum_description(), simulator=SIMULATOR, compression="none") as rec:
        rec.append_block(T, Q, V, reactions=pull, measured=radius)
        rec.stats["steps"] = len(T) - 1
    summary, _, names, rows, log_times, _ = read_with_plain_mcap(plain)  # a third party's reader
    assert {c.compression for c in summary.chunk_indexes} == {""}
    _, _, names_z, rows_z, log_times_z, _ = read_with_plain_mcap(path)
    assert names == names_z
    np.testing.assert_array_equal(rows, rows_z)
    np.testing.assert_array_equal(log_times, log_times_z)
    assert analyze.load(plain).data.equals(analyze.load(path).data)
    assert plain.stat().st_size > path.stat().st_size
    with pytest.raises(UsageError, match="compression 'lz5'"):
        open_recording(tmp_path / "bad.mcap", pendulum_description(), simulator=SIMULATOR, compression="lz5")
    assert not (tmp_path / "bad.mcap").exists()


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_summary_report_replay_check_and_the_plugin_take_it(recorded, tmp_path, capsys):
    path, _ = recorded
    assert analyze_main(["summary", str(path)]) == 0
    out = capsys.readouterr().out
    assert "hand-pendulum:" in out and "test-loop" in out and "DISAGREES" not in out
    assert analyze_main(["report", str(path), "--out", str(tmp_path / "report")]) == 0
    assert "hand-pendulum" in (tmp_path / "report/report.md").read_text()
    assert analyze_main(["replay", str(path), "--rrd", str(tmp_path / "hand.rrd")]) == 0
    assert (tmp_path / "hand.rrd").stat().st_size > 0
    drift = float(np.abs(analyze.load(path).data["rod_residual"]).max())
    bounds = tmp_path / "bounds.toml"
    bounds.write_text(f'[[bound]]\nmodel = "hand-pendulum"\nformulation = "test-loop"\nresidual = "rod_residual"\n'
                      f'max = {drift * 1.01!r}\n\n[[bound]]\nmodel = "hand-pendulum"\nresidual = "rod_rate_residual"\n'
                      f'max = "1e-9"\n')
    assert analyze_main(["check", str(path), "--bounds", str(bounds)]) == 1  # the velocity level drifts too
    out = capsys.readouterr().out
    assert re.search(r"2 checks on 1 of 1 recordings", out), out
    project = tmp_path / "project"
    project.mkdir()
    (project / "recordings").mkdir()
    (project / "recordings" / path.name).symlink_to(path)
    (project / "bounds.toml").write_text(bounds.read_text())
    done = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-n", "0", "-q",
                           "--driftlab-bounds", "bounds.toml", "--driftlab-recordings", "recordings/"],
                          cwd=project, capture_output=True, text=True, timeout=300,
                          env=os.environ | {"PYTHONPATH": str(ROOT)})
    assert re.search(r"1 failed, 1 passed", done.stdout), done.stdout + done.stderr
    assert "rod_rate_residual" in done.stdout


def test_fewer_velocities_than_coordinates_and_a_norm_residual(tmp_path, capsys, rerun_cli):
    """A body spinning freely about a fixed axis, its orientation a quaternion (four
    coordinates) and its angular velocity three rates, the quaternion stepped by explicit
    Euler: its unit norm drifts, by (1 + (h w / 2)^2) per step."""
    w, h, steps = np.array([0.0, 0.0, 2.0]), 1e-2, 200
    description = Description(
        name="spinner", summary="a free body's quaternion, explicit Euler",
        coordinates={"qw": "", "qx": "", "qy": "", "qz": ""}, velocities={"wx": "rad/s", "wy": "rad/s", "wz": "rad/s"},
        residuals=[("unit", "qw**2 + qx**2 + qy**2 + qz**2 - 1", "", "norm")],
        geometry={"points": {"centre": ["0", "0", "0"], "tip": ["1 - 2*(qy**2 + qz**2)", "2*(qx*qy + qw*qz)",
                                                                  "2*(qx*qz - qw*qy)"]},
                  "links": [("centre", "tip")], "bodies": ["tip"]})
    q, T, Q = np.array([1.0, 0.0, 0.0, 0.0]), [], []
    for step in range(steps):
        T.append(step * h), Q.append(q)
        qw, qx, qy, qz = q
        q = q + h / 2 * np.array([-qx * w[0] - qy * w[1] - qz * w[2], qw * w[0] + qy * w[2] - qz * w[1],
                                  qw * w[1] + qz * w[0] - qx * w[2], qw * w[2] + qx * w[1] - qy * w[0]])
    path = tmp_path / "spinner.mcap"
    with open_recording(path, description, simulator=Simulator("euler-quaternion")) as rec:
        rec.append_block(T, Q, np.tile(w, (steps, 1)))
    run = analyze.load(path)
    assert run.description.velocities == ("wx", "wy", "wz") and len(run.description.coordinates) == 4
    expected = (1 + (h * 2.0 / 2) ** 2) ** np.arange(steps) - 1  # |q|^2 after k steps, minus 1
    np.testing.assert_allclose(run.data["unit_residual"], expected, rtol=1e-9, atol=1e-15)
    assert analyze.run_summary(run)["recorded_residuals_agree"]
    assert analyze_main(["summary", str(path)]) == 0 and "spinner:" in capsys.readouterr().out
    assert analyze_main(["report", str(path), "--out", str(tmp_path / "report")]) == 0
    assert analyze_main(["replay", str(path), "--rrd", str(tmp_path / "spin.rrd")]) == 0  # drawn in 3D
    assert subprocess.run([rerun_cli, "rrd", "verify", str(tmp_path / "spin.rrd")], timeout=120).returncode == 0
    from rerun.chunk import RrdReader

    tip = [chunk.to_record_batch() for chunk in RrdReader(tmp_path / "spin.rrd").stream()
           if chunk.entity_path == "/scene/euler-quaternion/bodies/tip" and not chunk.is_static]
    drawn = np.array([row[0] for batch in tip for row in batch.column("Points3D:positions").to_pylist()])
    qw, qz = np.array(Q)[:, 0], np.array(Q)[:, 3]  # qx = qy = 0: the tip is (1 - 2 qz², 2 qw qz, 0)
    np.testing.assert_allclose(drawn, np.column_stack([1 - 2 * qz**2, 2 * qw * qz, 0 * qw]), rtol=1e-6, atol=1e-6)


def test_an_existing_file_is_refused_without_overwrite(recorded, tmp_path):
    path = tmp_path / "there.mcap"
    path.write_bytes(b"a previous file")
    with pytest.raises(UsageError, match=f"{re.escape(repr(str(path)))} exists: pass overwrite=True"):
        open_recording(path, pendulum_description(), simulator=SIMULATOR)
    assert path.read_bytes() == b"a previous file"
    with open_recording(path, pendulum_description(), simulator=SIMULATOR, overwrite=True) as rec:
        rec.append(0.0, [1.0, 0.0], [0.0, 0.0], reactions=[0.0], measured=[1.0])
    assert analyze.load(path).data["x"].tolist() == [1.0]


@pytest.mark.parametrize("change, message", [
    ({"residuals": [("rod", "x**2 + z**2 - length**2", "m^2", "position")]}, r"unknown name 'z'"),
    ({"extras": [("energy", "vx**2 + mass", "J")]}, r"unknown name 'mass'"),
    ({"residuals": [("rod", "x**2", "m^2", "acceleration")]}, r"level 'acceleration' is not one of"),
    ({"measured": {"x": "m"}}, r"a field has two roles"),
    ({"geometry": {"points": {"a": ["0", "0"], "b": ["x", "y", "0"]}}}, r"points.b: must be \[x, y\], two formulas"),
    ({"geometry": {"points": {"a": ["0", "0"]}, "bodies": ["b"]}}, r"no point 'b'"),
    ({"geometry": {"points": {"a": 5}}}, r"geometry point 'a': must be 2 or 3 formulas"),
    ({"parameters": {"length": (1.0, "m", "rod")}}, r"parameter 'length': must be \(value, unit\) or a value"),
])
def test_a_bad_description_is_one_line_naming_it(change, message):
    with pytest.raises(UsageError, match=message) as error:
        pendulum_description(**change)
    assert "\n" not in str(error.value)


def test_a_wrong_row_or_an_exception_leaves_nothing(tmp_path):
    path = tmp_path / "runs" / "bad.mcap"
    with pytest.raises(UsageError, match=r"append: 3 coordinates given, the description has 2 \(x, y\)"):
        with open_recording(path, pendulum_description(), simulator=SIMULATOR) as rec:
            rec.append(0.0, [1.0, 0.0], [0.0, 0.0], reactions=[0.0], measured=[1.0])
            rec.append(0.1, [1.0, 0.0, 0.0], [0.0, 0.0], reactions=[0.0], measured=[1.0])
    assert list(path.parent.iterdir()) == []
    with pytest.raises(UsageError, match=r"append_block: velocities of shape \(2, 3\), must be \(2, 2\)"):
        with open_recording(path, pendulum_description(), simulator=SIMULATOR) as rec:
            rec.append_block([0, 1], np.zeros((2, 2)), np.zeros((2, 3)), reactions=np.zeros((2, 1)),
                             measured=np.zeros(2))
    with pytest.raises(UsageError, match=r"append: t = 0.5 must be finite, >= 0 and not before the last sample's"):
        with open_recording(path, pendulum_description(), simulator=SIMULATOR) as rec:
            rec.append(1.0, [1.0, 0.0], [0.0, 0.0], reactions=[0.0], measured=[1.0])
            rec.append(0.5, [1.0, 0.0], [0.0, 0.0], reactions=[0.0], measured=[1.0])
    assert list(path.parent.iterdir()) == []
    path.write_bytes(b"the previous run")
    with pytest.raises(ZeroDivisionError):
        with open_recording(path, pendulum_description(), simulator=SIMULATOR, overwrite=True) as rec:
            rec.append(0.0, [1.0, 0.0], [0.0, 0.0], reactions=[0.0], measured=[1.0])
            1 / 0
    assert [p.name for p in path.parent.iterdir()] == ["bad.mcap"] and path.read_bytes() == b"the previous run"


def test_a_failed_run_is_marked_and_never_replaces_a_file(tmp_path):
    path = tmp_path / "run.mcap"
    with open_recording(path, pendulum_description(), simulator=SIMULATOR) as rec:
        rec.append(0.0, [1.0, 0.0], [0.0, 0.0], reactions=[0.0], measured=[1.0])
        rec.fail("diverged at t=0.1 s")
    run = analyze.load(path)
    assert (run.status, run.reason) == ("failed", "diverged at t=0.1 s")
    with open_recording(path, pendulum_description(), simulator=SIMULATOR, overwrite=True) as rec:
        rec.fail("diverged again")
    assert rec.path == tmp_path / "run.failed.mcap" and analyze.load(rec.path).reason == "diverged again"
    assert analyze.load(path).reason == "diverged at t=0.1 s"


def test_a_declared_mechanism_or_a_model_name_is_its_own_description(tmp_path):
    """The built-in pendulum's own description, its residuals computed by the recorder from
    its formulas, equal to those driftlab's simulate records for the same states."""
    from simulate import Run, simulate
    from simulate.models.loader import load

    trajectory = simulate(Run(model="pendulum", rtol=1e-6, duration=1.0))
    names = trajectory.fields
    pick = lambda role: trajectory.rows[:, [names.index(n) for n in role]]  # noqa: E731
    path = tmp_path / "pendulum.mcap"
    with open_recording(path, "pendulum", simulator=Simulator("driftlab-again")) as rec:
        rec.append_block(trajectory.column("t"), pick(["x", "y"]), pick(["vx", "vy"]), reactions=pick(["R"]))
    run = analyze.load(path)
    for name in ("position_residual", "velocity_residual", "energy"):
        np.testing.assert_allclose(run.data[name], trajectory.column(name), rtol=1e-12, atol=1e-14)
    mechanism_file = ROOT / "examples/spherical_pendulum.py"
    from simulate.models.builder import declared_mechanism

    namespace = {}
    exec(compile(mechanism_file.read_text(), str(mechanism_file), "exec"), namespace)
    mechanism = declared_mechanism(namespace)
    model = load(mechanism_file)
    sphere = simulate(Run(model=str(mechanism_file), rtol=1e-8, duration=0.5))
    cols = lambda role: sphere.rows[:, [sphere.fields.index(n) for n in role]]  # noqa: E731
    with open_recording(tmp_path / "sphere.mcap", mechanism, simulator=Simulator("again"),
                        parameters={"length": 1.0}) as rec:
        rec.append_block(sphere.column("t"), cols(model.coordinates), cols(model.velocities),
                         reactions=cols(model.reactions))
    again = analyze.load(tmp_path / "sphere.mcap")
    for name in ("rod_residual", "rod_velocity_residual", "energy"):
        np.testing.assert_allclose(again.data[name], sphere.column(name), rtol=1e-12, atol=1e-14)
    with pytest.raises(UsageError, match="unknown parameter 'mass_of_it' of pendulum"):
        open_recording(tmp_path / "x.mcap", "pendulum", simulator=Simulator("x"), parameters={"mass_of_it": 1.0})


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_the_docs_example_runs_as_written(tmp_path):
    """docs/logging.md's example, in an empty folder, then its console session."""
    page = (ROOT / "docs/logging.md").read_text()
    (code,) = re.findall(r"```python\n(.*?)```", page, flags=re.S)
    (session,) = re.findall(r"```console\n(.*?)```", page, flags=re.S)
    env = os.environ | {"PYTHONPATH": str(ROOT), "COLUMNS": "200"}
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    run = analyze.load(tmp_path / "runs/mine.mcap")
    assert run.status == "ok" and len(run.data) == 5001 and analyze.run_summary(run)["recorded_residuals_agree"]
    for command, *expected in [block.split("\n") for block in session.strip().split("$ ")[1:]]:
        program, *args = command.split()
        done = subprocess.run([sys.executable, "-m", f"{program}.cli", *args], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, (command, done.stderr)
        shown = [" ".join(line.split()) for line in done.stdout.splitlines()]
        for line in filter(None, expected):
            want = " ".join(line.removesuffix("...").split())
            assert any(got.startswith(want) for got in shown), (command, line, shown)


def test_a_logged_run_carries_a_foxglove_scene_in_3d(tmp_path):
    """scene=True: the /<model>/scene channel of simulate --scene, drawn from the description's
    three-formula points (a point on a helix), decoded by the plain reader."""
    from plain_mcap import decode_topic

    description = Description(
        name="helix", coordinates={"phi": "rad", "h": "m"}, velocities={"w": "rad/s", "vh": "m/s"},
        geometry={"points": {"axis": ["0", "0", "h"], "tip": ["cos(phi)", "sin(phi)", "h"]},
                  "links": [("arm", "axis", "tip")], "bodies": ["tip"], "trails": ["tip"],
                  "arrows": {"inward": ("tip", ["-cos(phi)", "-sin(phi)", "0"])}})
    T = np.arange(2000) * 0.01
    Q, V = np.column_stack([1.5 * T, 0.1 * T]), np.tile([1.5, 0.1], (len(T), 1))
    path = tmp_path / "helix.mcap"
    with open_recording(path, description, simulator=Simulator("by-hand"), scene=True) as rec:
        rec.append_block(T, Q, V)
    _, messages = decode_topic(path, "/helix/scene")
    assert 20 * 30 <= len(messages) <= 20 * 30 + 2  # 30 a second, and the last sample
    for log_time, message in messages:
        i = int(np.flatnonzero(np.rint(T * 1e9) == log_time)[0])
        entities = {e.id: e for e in message.entities}
        tip = np.array([np.cos(Q[i, 0]), np.sin(Q[i, 0]), Q[i, 1]])
        position = entities["bodies/tip"].spheres[0].pose.position
        np.testing.assert_allclose([position.x, position.y, position.z], tip, atol=1e-12)
        arrow = entities["arrows/inward"].arrows[0]
        w, x, y, z = (getattr(arrow.pose.orientation, c) for c in "wxyz")
        along = [1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)]  # the turned x axis
        np.testing.assert_allclose(along, [-tip[0], -tip[1], 0], atol=1e-9)
    assert analyze.load(path).data["h"].tolist() == Q[:, 1].tolist()
