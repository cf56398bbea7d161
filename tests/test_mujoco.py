"""MuJoCo recordings (simulate/mujoco.py): checked against MuJoCo's own kinematics and
constraint violations (mj_kinematics / mj_forward on the recorded qpos), closed forms, and
analyze's recomputation from the recorded formulas."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import analyze  # noqa: E402
from analyze.cli import main as analyze_main  # noqa: E402
from simulate.cli import main as simulate_main  # noqa: E402
from simulate.errors import UsageError  # noqa: E402
from simulate.mujoco import MujocoRecorder, load_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FOUR_BAR = ROOT / "examples" / "four-bar.xml"

BOX = """<mujoco model="box">
  <option timestep="0.002"/>
  <worldbody><body name="box" pos="0 0 10"><freejoint name="box"/>
    <geom type="box" size="0.1 0.2 0.3" mass="2"/></body></worldbody>
</mujoco>"""

# a weld between two free bodies (body semantic, relpose and torquescale of its own), a connect
# with body anchors, and a joint coupling with a polynomial: each recorded residual is compared
# with MuJoCo's own efc_pos
COUPLED = """<mujoco model="coupled">
  <option timestep="0.001"><flag contact="disable"/></option>
  <worldbody>
    <body name="a" pos="0 0 1"><freejoint/><geom type="box" size="0.1 0.1 0.1" mass="1"/></body>
    <body name="b" pos="0.3 0 1" euler="0.2 0.1 0.3"><freejoint/><geom type="box" size="0.1 0.1 0.1" mass="1"/></body>
    <body name="arm" pos="0 1 0"><joint name="j1" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.05" mass="1"/>
      <body name="forearm" pos="0.5 0 0"><joint name="j2" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.05" mass="1"/></body></body>
    <body name="pin" pos="0 -1 1"><joint type="ball"/><geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.05" mass="1"/></body>
    <body name="slider1" pos="2 0 0"><joint name="s1" type="slide" axis="1 0 0"/><geom type="box" size="0.1 0.1 0.1" mass="1"/></body>
    <body name="slider2" pos="3 0 0"><joint name="s2" type="slide" axis="0 0 1"/><geom type="box" size="0.1 0.1 0.1" mass="1"/></body>
  </worldbody>
  <tendon>
    <fixed name="t1"><joint joint="s1" coef="1"/></fixed>
    <fixed name="t2"><joint joint="s2" coef="0.5"/></fixed>
  </tendon>
  <equality>
    <weld name="glue" body1="a" body2="b" torquescale="2" relpose="0.3 0 0 0.9 0.1 0.2 0.3"/>
    <connect body1="pin" body2="b" anchor="0 0 -0.5"/>
    <joint name="gear" joint1="j2" joint2="j1" polycoef="0.1 -0.5 0.2 0 0"/>
    <tendon name="belt" tendon1="t1" tendon2="t2" polycoef="0.2 2 0 0 0"/>
  </equality>
</mujoco>"""


def write(tmp_path, text, name):
    path = tmp_path / name
    path.write_text(text)
    return path


def run_loop(model, path, steps, every=1, every_step=True):
    data = mujoco.MjData(model)
    with MujocoRecorder(model, data, path, every_step=every_step) as rec:
        for i in range(steps):
            mujoco.mj_step(model, data)
            if (i + 1) % every == 0:
                rec.sample()
    return rec


@pytest.mark.parametrize("integrator", ["Euler", "RK4", "implicitfast"])
def test_the_four_bar_loop_residual_is_mujocos_own_at_every_sample(tmp_path, integrator):
    model = load_model(FOUR_BAR)
    model.opt.integrator = int(getattr(mujoco.mjtIntegrator, {"Euler": "mjINT_EULER", "RK4": "mjINT_RK4",
                                                               "implicitfast": "mjINT_IMPLICITFAST"}[integrator]))
    steps = 5000  # crosses a block boundary (4096 rows)
    run_loop(model, tmp_path / "fb.mcap", steps)
    run = analyze.load(tmp_path / "fb.mcap")
    assert len(run.data) == steps + 1 and run.status == "ok"
    qpos = run.data[["crank", "coupler", "rocker"]].to_numpy()
    check = mujoco.MjData(model)
    expected = np.empty((len(qpos), 3))
    for i, q in enumerate(qpos):  # MuJoCo's forward kinematics on the recorded qpos
        check.qpos[:] = q
        mujoco.mj_kinematics(model, check)
        expected[i] = check.site("coupler_tip").xpos - check.site("rocker_tip").xpos
    recorded = run.data[["loop_x_residual", "loop_y_residual", "loop_z_residual"]].to_numpy()
    np.testing.assert_allclose(recorded, expected, rtol=0, atol=1e-14)
    assert np.abs(recorded[:, :2]).max() > 1e-6  # the loop opens: something was measured
    assert np.abs(recorded[0]).max() < 1e-14  # the consistent start
    # the same run again, with MuJoCo's forward at each state before its step: the recorded
    # states are that run's, the reactions its equality forces at them
    again = mujoco.MjData(model)
    forces, states = np.empty((steps + 1, 3)), np.empty((steps + 1, 3))
    for i in range(steps + 1):
        mujoco.mj_forward(model, again)
        forces[i], states[i] = again.efc_force[:3], again.qpos
        mujoco.mj_step(model, again)
    np.testing.assert_array_equal(qpos, states)
    np.testing.assert_allclose(run.data[["loop_fx", "loop_fy", "loop_fz"]].to_numpy(), forces, rtol=1e-12, atol=1e-9)
    # analyze recomputes every residual and the energy from the formulas: the same values
    recomputed = analyze.recomputed_residuals(run)
    for name in recomputed:
        np.testing.assert_array_equal(recomputed[name].to_numpy(), run.data[name].to_numpy(), err_msg=name)
    meta = run.metadata
    assert meta["method"] == integrator and meta["option.solref"] == "0.02 1" and meta["option.step"] == "0.001"


def test_the_energy_is_mujocos_at_each_recorded_state(tmp_path):
    model = load_model(FOUR_BAR)
    run_loop(model, tmp_path / "fb.mcap", 300)
    run = analyze.load(tmp_path / "fb.mcap")
    check = mujoco.MjData(model)
    for i in (0, 1, 150, 300):
        check.qpos[:] = run.data[["crank", "coupler", "rocker"]].to_numpy()[i]
        check.qvel[:] = run.data[["crank_dot", "coupler_dot", "rocker_dot"]].to_numpy()[i]
        mujoco.mj_forward(model, check)
        assert run.data["energy"][i] == pytest.approx(check.energy.sum(), abs=1e-12)
    # released at rest from the consistent start: the potential energy of the rods' centres
    b_y = 2 * (15.5 + np.sqrt(119.9375)) / 10 - 2.875  # the coupler-rocker pin B (examples/four-bar.xml)
    g, centres = 9.81, {"crank": (1, 0.5), "coupler": (3, (1 + b_y) / 2), "rocker": (2.5, b_y / 2)}
    assert run.data["energy"][0] == pytest.approx(g * sum(m * y for m, y in centres.values()), rel=1e-12)


def test_a_free_falling_spinning_box_records_its_quaternion_norm(tmp_path):
    model = load_model(write(tmp_path, BOX, "box.xml"))
    data = mujoco.MjData(model)
    data.qvel[3:] = [3.0, -1.0, 2.0]  # spinning
    with MujocoRecorder(model, data, tmp_path / "box.mcap") as rec:
        for _ in range(500):
            mujoco.mj_step(model, data)
            rec.sample()
    run = analyze.load(tmp_path / "box.mcap")
    quat = run.data[["box_qw", "box_qx", "box_qy", "box_qz"]].to_numpy()
    np.testing.assert_array_equal(run.data["box_quat_norm_residual"].to_numpy(), (quat**2).sum(axis=1) - 1)
    assert np.abs(run.data["box_quat_norm_residual"]).max() < 1e-14  # MuJoCo normalises it every step
    assert np.ptp(quat[:, 1]) > 0.1  # it turned
    # no constraint: nothing to drift, still a recording; its centre falls freely (Euler: v_{n+1} first)
    t = run.data["t"].to_numpy()
    n = np.rint(t / 0.002)
    np.testing.assert_allclose(run.data["box_z"], 10 - 9.81 * 0.002**2 * n * (n + 1) / 2, rtol=0, atol=1e-10)
    assert run.description.residuals and all(r.level == "norm" for r in run.description.residuals)


def test_weld_connect_and_joint_equalities_record_mujocos_violations(tmp_path):
    model = load_model(write(tmp_path, COUPLED, "coupled.xml"))
    run_loop(model, tmp_path / "coupled.mcap", 200)
    run = analyze.load(tmp_path / "coupled.mcap")
    weld = [f"glue_{c}_residual" for c in ("x", "y", "z", "rx", "ry", "rz")]
    connect = [f"equality1_{c}_residual" for c in "xyz"]  # unnamed: its generated name
    gear = ["gear_residual", "belt_residual"]
    assert all(name in run.data for name in weld + connect + gear)
    forces = [f"glue_f{c}" for c in "xyz"] + [f"glue_t{c}" for c in "xyz"] + [f"equality1_f{c}" for c in "xyz"] + ["gear_f", "belt_f"]
    assert all(name in run.data for name in forces)
    coordinates = list(run.description.coordinates)
    check = mujoco.MjData(model)
    for i in (0, 57, 200):
        check.qpos[:] = run.data[coordinates].to_numpy()[i]
        mujoco.mj_forward(model, check)
        rows = check.efc_pos[:11]  # equality rows first, in order: weld 6, connect 3, joint 1, tendon 1
        np.testing.assert_allclose(run.data[weld + connect + gear].to_numpy()[i], rows, rtol=0, atol=1e-12)
    assert np.abs(run.data[weld[3:]].to_numpy()).max() > 1e-4  # the relpose is off the start: it pulls
    assert np.abs(run.data["belt_residual"]).max() > 1e-3  # the tendons start 0.2 m off their coupling


def test_simulate_help_does_not_import_mujoco():
    code = "import sys, simulate.cli; simulate.cli.build_parser(); print('mujoco' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.stdout.strip() == "False", done.stderr


def test_samples_must_follow_every_step_unless_told_otherwise(tmp_path):
    model = load_model(FOUR_BAR)
    data = mujoco.MjData(model)
    with MujocoRecorder(model, data, tmp_path / "unbound.mcap") as rec:
        mujoco.mj_step(model, data)
        MujocoRecorder.sample(rec)  # through the class: the same
    assert len(analyze.load(tmp_path / "unbound.mcap").data) == 2
    with pytest.raises(UsageError, match="every single mj_step"):
        run_loop(model, tmp_path / "skip.mcap", 40, every=2)
    assert not (tmp_path / "skip.mcap").exists()
    run_loop(model, tmp_path / "every2.mcap", 40, every=2, every_step=False)
    every2 = analyze.load(tmp_path / "every2.mcap").data
    run_loop(model, tmp_path / "all.mcap", 40)
    every1 = analyze.load(tmp_path / "all.mcap").data.iloc[::2].reset_index(drop=True)
    assert len(every2) == 21
    np.testing.assert_allclose(every2.to_numpy(), every1.to_numpy(), rtol=0, atol=1e-12)


DIVERGING = """<mujoco model="diverging">
  <option timestep="0.01"/>
  <worldbody><body name="b"><joint name="j" type="hinge" axis="0 0 1" stiffness="1e9" springref="1"/>
    <geom type="box" size="1 0.1 0.1" mass="1" contype="0" conaffinity="0"/></body></worldbody>
</mujoco>"""


def test_bad_input_is_one_line_and_a_diverging_run_exit_3(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run.mcap"
    assert simulate_main(["mujoco", str(tmp_path / "missing.xml"), "--out", str(out)]) == 2
    assert "missing.xml': no such file" in capsys.readouterr().err
    bad = write(tmp_path, '<mujoco><worldbody><geom size="x"/></worldbody></mujoco>', "bad.xml")
    assert simulate_main(["mujoco", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "XML Error: bad format in attribute 'size'" in err
    assert not out.exists()
    assert simulate_main(["mujoco", str(write(tmp_path, DIVERGING, "d.xml")), "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "MuJoCo diverged at t = 0.01 s" in err and "QACC" in err
    run = analyze.load(out)
    assert run.status == "failed" and "QACC" in run.reason and np.isfinite(run.data.to_numpy()).all()
    assert simulate_main(["mujoco", str(FOUR_BAR), "--duration", "0.01", "--out", str(out)]) == 2  # exists
    assert "exists" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "mujoco", None)  # as if it were not installed
    assert simulate_main(["mujoco", str(FOUR_BAR), "--out", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "driftlab[mujoco]" in err


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_the_command_records_and_the_pytest_plugin_bounds_it(tmp_path, capsys):
    out = tmp_path / "recordings" / "fb.mcap"
    out.parent.mkdir()
    assert simulate_main(["mujoco", str(FOUR_BAR), "--duration", "0.5", "--timestep", "0.002", "--integrator", "RK4",
                          "--out", str(out)]) == 0
    assert "250 MuJoCo steps" in capsys.readouterr().out
    run = analyze.load(out)
    assert run.metadata["method"] == "RK4" and run.metadata["timestep"] == "0.002" and len(run.data) == 251
    drift = float(np.abs(run.data["loop_x_residual"]).max())
    (tmp_path / "bounds.toml").write_text(
        f'[[bound]]\nmodel = "four-bar"\nformulation = "mujoco"\nresidual = "loop_x_residual"\nmax = {drift * 1.01!r}\n\n'
        f'[[bound]]\nmodel = "four-bar"\nresidual = "loop_y_residual"\nmax = {drift * 1e-3!r}\n')
    done = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-n", "0", "-q",
                           "--driftlab-bounds", "bounds.toml", "--driftlab-recordings", "recordings/"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env=os.environ | {"PYTHONPATH": str(ROOT)})
    assert "1 failed, 1 passed" in done.stdout, done.stdout + done.stderr


def test_a_mujoco_replay_passes_rerun_verify_in_3d(tmp_path, rerun_cli):
    from test_replay import contents, rows_of, views

    from analyze.replay import run_names

    out = tmp_path / "fb.mcap"
    assert simulate_main(["mujoco", str(FOUR_BAR), "--duration", "0.2", "--out", str(out)]) == 0
    assert analyze_main(["replay", str(out), "--rrd", str(tmp_path / "fb.rrd")]) == 0
    verified = subprocess.run([rerun_cli, "rrd", "verify", str(tmp_path / "fb.rrd")], capture_output=True, text=True,
                              timeout=120)
    assert verified.returncode == 0, verified.stdout + verified.stderr
    assert views(tmp_path / "fb.rrd")["four-bar scene"] == "3D"
    run = analyze.load(out)
    (name,) = run_names([run])
    entities = {path: e for path, e in contents(tmp_path / "fb.rrd").items() if path.startswith(f"/scene/{name}/")}
    kinds = {c.split(":")[0] for e in entities.values() for c in e["columns"] if ":" in c}
    assert kinds <= {"Points3D", "LineStrips3D", "Arrows3D"} and {"Points3D", "LineStrips3D"} <= kinds
    # the bodies where MuJoCo put them; the loop's two anchors, linked (the gap is the violation)
    np.testing.assert_allclose(rows_of(entities[f"/scene/{name}/bodies/coupler"], "Points3D:positions"),
                               run.data[["coupler_x", "coupler_y", "coupler_z"]].to_numpy(), rtol=0, atol=1e-6)
    assert f"/scene/{name}/links/loop_gap" in entities and f"/scene/{name}/links/coupler_link" in entities


def test_the_scene_option_draws_the_bodies_in_3d(tmp_path):
    from test_scene import _row_at, _scene, _states, _xyz

    out = tmp_path / "fb.mcap"
    assert simulate_main(["mujoco", str(FOUR_BAR), "--duration", "1", "--scene", "--out", str(out)]) == 0
    names, rows, log_times = _states(out, "four-bar")
    state = _row_at(names, rows, log_times)
    scene = _scene(out, "four-bar")
    assert 25 <= len(scene) <= 31  # at most 30 per simulated second
    for t, entities in scene:
        s = state(t)
        (coupler,) = entities["bodies/coupler"].spheres
        np.testing.assert_allclose(_xyz(coupler.pose.position), [s["coupler_x"], s["coupler_y"], s["coupler_z"]],
                                   rtol=0, atol=1e-12)
        (gap,) = entities["links/loop_gap"].lines
        np.testing.assert_allclose([_xyz(p) for p in gap.points],
                                   [[s[f"coupler_tip_{c}"] for c in "xyz"], [s[f"rocker_tip_{c}"] for c in "xyz"]],
                                   rtol=0, atol=1e-12)


def test_where_other_constraint_rows_come_and_go_the_reactions_are_still_the_equalitys(tmp_path):
    """A joint limit the rocker runs into: limit rows appear after the equality's, and the
    arena moves; the equality forces are read at each sample then."""
    text = FOUR_BAR.read_text().replace('<joint name="rocker" ref="1.3097786178893278"/>',
                                        '<joint name="rocker" ref="1.3097786178893278" limited="true" range="1.2 2"/>')
    model = load_model(write(tmp_path, text, "limited.xml"))
    steps = 1500
    run_loop(model, tmp_path / "limited.mcap", steps)
    run = analyze.load(tmp_path / "limited.mcap")
    again = mujoco.MjData(model)
    forces, limited = np.empty((steps + 1, 3)), 0
    for i in range(steps + 1):
        mujoco.mj_forward(model, again)
        forces[i] = again.efc_force[:3]
        limited += again.nefc > 3
        mujoco.mj_step(model, again)
    assert limited > 10  # the limit's rows came
    np.testing.assert_allclose(run.data[["loop_fx", "loop_fy", "loop_fz"]].to_numpy(), forces, rtol=1e-12, atol=1e-9)
    assert run.description.extras and not run.description.extras[0].conserved  # a limit is not conservative


def test_the_docs_example_runs_as_written(tmp_path):
    import re
    import shutil

    (example,) = re.findall(r"## Your own loop\n\n```python\n(.*?)```", (ROOT / "docs/mujoco.md").read_text(), re.S)
    (tmp_path / "examples").mkdir()
    shutil.copy(FOUR_BAR, tmp_path / "examples")
    done = subprocess.run([sys.executable, "-c", example], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env=os.environ | {"PYTHONPATH": str(ROOT)})
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
    run = analyze.load(tmp_path / "runs/mine.mcap")
    assert len(run.data) == 10_001 and run.description.mechanism == "four-bar"


def loop_switched(i: int) -> int:
    """The four-bar's loop equality: off for the steps from 300 to 599, on otherwise."""
    return 0 if 300 <= i < 600 else 1


@pytest.mark.parametrize("every_step", [True, False])
def test_an_equality_switched_off_and_on_records_its_activity_and_no_drift_while_off(tmp_path, every_step):
    model = load_model(FOUR_BAR)
    steps = 900
    data = mujoco.MjData(model)
    with MujocoRecorder(model, data, tmp_path / "fb.mcap", every_step=every_step) as rec:
        for i in range(steps):
            data.eq_active[0] = loop_switched(i)
            mujoco.mj_step(model, data)
            rec.sample()
    run = analyze.load(tmp_path / "fb.mcap")
    assert run.status == "ok" and len(run.data) == steps + 1
    # MuJoCo itself, with a forward at each state before its step: the activity, the loop's gap
    # by its own kinematics and its equality forces (none while the loop is off). Sampling every
    # step, a row has what the step from it used; otherwise what its sample saw (mj_getState),
    # the switch one row later
    again = mujoco.MjData(model)
    active, gap, forces = np.empty(steps + 1), np.empty((steps + 1, 3)), np.zeros((steps + 1, 3))
    for i in range(steps + 1):
        again.eq_active[0] = loop_switched(min(i, steps - 1)) if every_step else loop_switched(i - 1) if i else 1
        mujoco.mj_forward(model, again)
        active[i] = again.eq_active[0]
        gap[i] = again.site("coupler_tip").xpos - again.site("rocker_tip").xpos
        if active[i]:
            forces[i] = again.efc_force[:3]
        again.eq_active[0] = loop_switched(i)
        mujoco.mj_step(model, again)
    np.testing.assert_array_equal(run.data["loop_active"].to_numpy(), active)
    residual = run.data[["loop_x_residual", "loop_y_residual", "loop_z_residual"]].to_numpy()
    np.testing.assert_allclose(residual, active[:, None] * gap, rtol=0, atol=1e-14)
    off = active == 0
    assert off.sum() == 300 and np.abs(gap[off]).max() > 1e-2  # the loop opened while off: recorded as positions
    recorded_gap = run.data[["coupler_tip_x", "coupler_tip_y"]].to_numpy() - run.data[["rocker_tip_x", "rocker_tip_y"]].to_numpy()
    np.testing.assert_allclose(recorded_gap, gap[:, :2], rtol=0, atol=1e-14)
    np.testing.assert_allclose(run.data[["loop_fx", "loop_fy", "loop_fz"]].to_numpy(), forces, rtol=1e-9, atol=1e-8)
    assert np.abs(forces[600:]).max() > 1  # pulled shut again: the forces after the switch back were recomputed
    recomputed = analyze.recomputed_residuals(run)
    for name in recomputed:
        np.testing.assert_array_equal(recomputed[name].to_numpy(), run.data[name].to_numpy(), err_msg=name)


CLOTH = """<mujoco model="cloth">
  <option timestep="0.001"><flag contact="disable"/></option>
  <worldbody>
    <flexcomp name="cloth" type="grid" count="3 3 1" spacing="0.1 0.1 0.1" mass="0.1" radius="0.005" dim="2">
      <edge equality="true"/>
      <pin id="0 1"/>
    </flexcomp>
  </worldbody>
</mujoco>"""


def test_a_flex_equality_records_each_edges_violation_as_mujoco_does(tmp_path):
    model = load_model(write(tmp_path, CLOTH, "cloth.xml"))
    assert mujoco.mjtEq(int(model.eq_type[0])) == mujoco.mjtEq.mjEQ_FLEX
    label = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY, 0) or "equality0"
    free = np.flatnonzero(~model.flexedge_rigid)  # pinned vertices 0 and 1: their edge is rigid, no row
    assert 0 < len(free) < model.nflexedge
    steps = 300
    run_loop(model, tmp_path / "cloth.mcap", steps)
    run = analyze.load(tmp_path / "cloth.mcap")
    names = [f"{label}_e{k}_residual" for k in free]
    assert [r.name for r in run.description.residuals] == names
    coordinates = list(run.description.coordinates)
    check, again = mujoco.MjData(model), mujoco.MjData(model)
    forces = np.empty((steps + 1, len(free)))
    for i in range(steps + 1):
        mujoco.mj_forward(model, again)
        forces[i] = again.efc_force[:len(free)]
        mujoco.mj_step(model, again)
    for i in (0, 120, 300):  # MuJoCo's own violation of each row: efc_pos at the recorded state
        check.qpos[:] = run.data[coordinates].to_numpy()[i]
        mujoco.mj_forward(model, check)
        rows = (check.efc_type == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)) & (check.efc_id == 0)
        np.testing.assert_allclose(run.data[names].to_numpy()[i], check.efc_pos[rows], rtol=0, atol=1e-14)
    assert np.abs(run.data[names].to_numpy()).max() > 1e-4  # the cloth sags: its edges stretch
    np.testing.assert_allclose(run.data[[f"{label}_f{k}" for k in free]].to_numpy(), forces, rtol=1e-12, atol=1e-9)
    recomputed = analyze.recomputed_residuals(run)
    for name in names:
        np.testing.assert_array_equal(recomputed[name].to_numpy(), run.data[name].to_numpy(), err_msg=name)


def test_the_compiled_loop_records_what_mj_step_and_sample_in_a_python_loop_record(tmp_path):
    """``simulate mujoco``'s loop (``MujocoRecorder.step``: ``mj_step`` called from compiled code,
    the samples copied there) against the loop a user writes, bit for bit, over more than one
    block, on the four-bar (its equality rows read in place) and a spinning free body."""
    from simulate.mujoco import BLOCK_ROWS, compiled_step_address, record_steps

    assert compiled_step_address() is not None  # numba is installed by the test command
    for model in (load_model(FOUR_BAR), load_model(write(tmp_path, BOX, "box.xml"))):
        steps = BLOCK_ROWS + 123
        ours = record_steps(model, tmp_path / "compiled.mcap", steps * model.opt.timestep, overwrite=True)
        theirs = record_steps(model, tmp_path / "python.mcap", steps * model.opt.timestep, overwrite=True,
                              compiled=False)
        assert ours.status == theirs.status == "ok" and ours.samples == theirs.samples == steps + 1
        compiled, python = analyze.load(ours.path), analyze.load(theirs.path)
        assert list(compiled.data.columns) == list(python.data.columns)
        np.testing.assert_array_equal(compiled.data.to_numpy(), python.data.to_numpy())
        assert compiled.data["t"].iloc[-1] == pytest.approx(steps * model.opt.timestep)


def test_step_and_sample_take_a_recorders_samples_one_way_or_the_other(tmp_path):
    model = load_model(FOUR_BAR)
    data = mujoco.MjData(model)
    with MujocoRecorder(model, data, tmp_path / "a.mcap") as rec:
        mujoco.mj_step(model, data)
        rec.sample()
        assert rec.step(3) is False  # nothing done: the loop goes on with sample()
        mujoco.mj_step(model, data)
        rec.sample()
    assert rec.samples == 3 and data.time == pytest.approx(2 * model.opt.timestep)
    with MujocoRecorder(model, data, tmp_path / "b.mcap") as rec:
        assert rec.step(3)
        with pytest.raises(UsageError, match=r"sample\(\) after step\(\)"):
            rec.sample()
    assert rec.samples == 4 and data.time == pytest.approx(5 * model.opt.timestep)
    with MujocoRecorder(model, data, tmp_path / "c.mcap") as rec:
        for bad in (2.5, -1, True):
            with pytest.raises(UsageError, match=r"step\(.*\): the number of steps must be a whole number"):
                rec.step(bad)
