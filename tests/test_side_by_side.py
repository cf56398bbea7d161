"""MuJoCo and driftlab on one mechanism (simulate/side_by_side.py; docs/mujoco.md, "Side by side with
driftlab"): the four-bar of examples/four-bar.xml and its declaration examples/four_bar.py, recorded by one
command, reported in one section, replayed in one 3D view; and the check that the two are the
same mechanism: MuJoCo's trajectory approaches driftlab's tight-tolerance one as its timestep
(and with it the stiffest solref MuJoCo allows) shrinks."""

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import analyze  # noqa: E402
from analyze.cli import main as analyze_main  # noqa: E402
from simulate import Run, simulate  # noqa: E402
from simulate.cli import main as simulate_main  # noqa: E402
from simulate.side_by_side import MUJOCO_INTEGRATORS, STIFF_SOLREF, TIMESTEPS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FOUR_BAR_XML = ROOT / "examples" / "four-bar.xml"
FOUR_BAR_PY = ROOT / "examples" / "four_bar.py"
DURATION = 0.5  # s: every kind of run, 33 of them, in a few seconds


@pytest.fixture(scope="module")
def side_by_side(tmp_path_factory):
    """The side-by-side study's folder and its report's folder."""
    base = tmp_path_factory.mktemp("side-by-side")
    folder, report = base / "recordings", base / "report"
    assert simulate_main(["study", "--side-by-side", str(FOUR_BAR_XML), "--models", str(FOUR_BAR_PY), "--duration",
                          str(DURATION), "--workers", "1", "--out", str(folder)]) == 0
    assert analyze_main(["report", str(folder), "--out", str(report)]) == 0
    return folder, report


@pytest.mark.slow  # the study's 33 runs and their report: about 15 s of CPU, shared by three tests
def test_one_command_records_mujoco_and_driftlab_on_one_mechanism(side_by_side, capsys):
    folder, _ = side_by_side
    runs = [analyze.load(path) for path in sorted(folder.glob("*.mcap"))]
    mujoco_runs = [r for r in runs if r.formulation == "mujoco"]
    driftlab = [r for r in runs if r.formulation != "mujoco"]
    # every integrator x timestep x solref (the file's, 0.02 1, and the stiff one), as MuJoCo ran them
    ran = {(r.metadata["method"], float(r.metadata["timestep"]), r.metadata["option.solref"]) for r in mujoco_runs}
    stiff = " ".join(f"{v:g}" for v in STIFF_SOLREF)
    assert ran == {(i, dt, s) for i in MUJOCO_INTEGRATORS for dt in TIMESTEPS for s in ("0.02 1", stiff)}
    assert {r.formulation for r in driftlab} == {"acceleration", "baumgarte", "projection", "ggl", "rattle"}
    assert all(r.status == "ok" for r in runs)
    # one mechanism, one horizon, one start: crank vertical, at rest
    assert {r.description.mechanism for r in runs} == {"four-bar"}
    for r in runs:
        assert r.data["t"].iloc[-1] == pytest.approx(DURATION, abs=1e-9)
        np.testing.assert_allclose(r.data[["crank", "coupler", "rocker"]].iloc[0], [np.pi / 2, -1.0794955545450794,
                                   1.3097786178893278], rtol=0, atol=1e-12)
    # the same residual, by name and meaning: the gap at B, coupler tip minus rocker tip
    for r in runs:
        assert r.description.units["loop_x_residual"] == "m"
    # driftlab's projection and RATTLE hold the loop to round-off; MuJoCo's soft connect does not
    gap = {r.path.name: float(np.hypot(r.data["loop_x_residual"], r.data["loop_y_residual"]).max()) for r in runs}
    assert max(v for k, v in gap.items() if "projection" in k or "rattle" in k) < 1e-13
    assert min(v for k, v in gap.items() if "mujoco" in k and "solref-file" in k) > 1e-5
    # the reactions mean the same too: the force of the rocker on the coupler at B (MuJoCo's
    # efc_force), once MuJoCo's soft constraint has taken the load (it starts at rest, unloaded)
    ours = analyze.load(folder / "four-bar-driftlab_projection_RK45_rtol1e-08.mcap").data
    theirs = analyze.load(folder / "mujoco_four-bar_RK4_dt0.00025_solref-0.002-1.mcap").data
    for t in (0.2, 0.4):
        mine = ours.iloc[int(np.argmin(np.abs(ours["t"] - t)))]
        other = theirs.iloc[int(np.argmin(np.abs(theirs["t"] - mine["t"])))]
        np.testing.assert_allclose(other[["loop_fx", "loop_fy"]].to_numpy(float), mine[["loop_fx", "loop_fy"]].to_numpy(float),
                                   rtol=2e-3)


@pytest.mark.slow  # the study's 33 runs and their report: about 15 s of CPU, shared by three tests
def test_the_report_shows_them_in_one_section_grouped_by_integrator_timestep_and_solref(side_by_side):
    folder, report = side_by_side
    markdown = (report / "report.md").read_text()
    entries = json.loads((report / "summary.json").read_text())
    assert {e["section"] for e in entries} == {"four-bar"} and len(entries) == 33
    assert {e["model"] for e in entries} == {"four-bar", "four-bar-driftlab"}
    assert [line for line in markdown.splitlines() if line.startswith("## four-bar")] == ["## four-bar"]
    table = markdown.split("### max |loop_x_residual| [m]\n")[1].split("###")[0]
    labels = re.findall(r"^\| ([^|]+?) \|", table, flags=re.M)[1:]  # past the header
    for entry in entries:  # a row per MuJoCo run, named by what tells it apart
        if entry["formulation"] == "mujoco":
            o = entry["options"]
            assert f"mujoco (step={o['step']}, solref={o['solref']}), method={entry['method']}" in labels
    assert sum(label.startswith("mujoco") for label in labels) == 18
    assert {"acceleration, method=RK45", "baumgarte, method=RK45", "projection, method=RK45",
            "ggl, method=IDA"} <= set(labels)
    # one work-precision figure of every kind of run, each cost labelled, and one time axis
    figures = {path.name for path in (report / "figures").iterdir()}
    assert {"01_four-bar_side_by_side_work_precision.png", "01_four-bar_side_by_side_in_time.png"} <= figures
    assert "a simulator's steps (squares" in markdown and "driftlab's force evaluations (circles)" in markdown
    assert "loop_x_residual, loop_y_residual, energy_drift against one time axis" in markdown


@pytest.mark.slow  # the study's 33 runs and their report: about 15 s of CPU, shared by three tests
def test_the_replay_passes_rerun_verify_with_mujoco_in_3d_beside_driftlab(side_by_side, tmp_path, rerun_cli):
    from test_replay import contents, rows_of, views

    from analyze.replay import run_names

    folder, _ = side_by_side
    rrd = tmp_path / "side-by-side.rrd"
    assert analyze_main(["replay", str(folder), "--rrd", str(rrd)]) == 0  # the whole study
    verified = subprocess.run([rerun_cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert verified.returncode == 0, verified.stdout + verified.stderr
    assert [name for name, kind in views(rrd).items() if name.endswith("scene")] == ["four-bar scene"]
    assert views(rrd)["four-bar scene"] == "3D"  # one view for the mechanism, in 3D
    everything = [analyze.load(path) for path in sorted(folder.glob("*.mcap"))]
    scene = dict(zip((r.path.name for r in everything), run_names(everything)))
    entities = contents(rrd)
    for file, name in scene.items():  # every run drawn, MuJoCo's from its bodies, in 3D archetypes
        kinds = {c.split(":")[0] for path, e in entities.items() if path.startswith(f"/scene/{name}/")
                 for c in e["columns"] if ":" in c}
        assert {"Points3D", "LineStrips3D"} <= kinds and not any(k.endswith("2D") for k in kinds), file
        if file.startswith("mujoco"):
            assert f"/scene/{name}/links/loop_gap" in entities and f"/scene/{name}/bodies/coupler" in entities
    names = ["mujoco_four-bar_RK4_dt0.001_solref-file.mcap", "four-bar-driftlab_projection_RK45_rtol1e-08.mcap"]
    runs = [analyze.load(folder / n) for n in names]
    mj, ours = (scene[n] for n in names)
    # both draw the crank pin A in one frame (MuJoCo's coupler body starts there): where each
    # run's own states put it, at the start the same point
    mujoco_a = rows_of(entities[f"/scene/{mj}/bodies/coupler"], "Points3D:positions")
    driftlab_a = rows_of(entities[f"/scene/{ours}/bodies/A"], "Points3D:positions")
    np.testing.assert_allclose(mujoco_a, runs[0].data[["coupler_x", "coupler_y", "coupler_z"]], atol=1e-6)
    crank = runs[1].data["crank"].to_numpy()
    np.testing.assert_allclose(driftlab_a, np.column_stack((np.cos(crank), np.sin(crank), 0 * crank)), atol=1e-6)
    np.testing.assert_allclose(mujoco_a[0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(driftlab_a[0], mujoco_a[0], atol=1e-12)


def test_bad_side_by_side_input_is_one_line_exit_2(tmp_path, capsys):
    args = ["study", "--side-by-side", str(FOUR_BAR_XML), "--out", str(tmp_path / "out")]
    assert simulate_main(args) == 2
    assert "give the driftlab declaration of the same mechanism with --models" in capsys.readouterr().err
    assert simulate_main([*args, "--models", "pendulum"]) == 2  # declares no mechanism
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'pendulum' declares the mechanism None, not 'four-bar'" in err
    assert simulate_main(["study", "--side-by-side", str(tmp_path / "none.xml"), "--models", str(FOUR_BAR_PY)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert simulate_main([*args, "--models", f"{FOUR_BAR_PY},{FOUR_BAR_PY}"]) == 2
    assert "two models named 'four-bar-driftlab'" in capsys.readouterr().err
    assert simulate_main([*args, "--models", str(FOUR_BAR_PY), "--long"]) == 2
    assert not (tmp_path / "out").exists()


def crank_at_one_second(integrator: str, timestep: float) -> float:
    """MuJoCo's crank angle at t = 1 s, at ``timestep`` and the stiffest solref MuJoCo takes at it
    (a time constant of 2 timesteps; critically damped)."""
    model = mujoco.MjModel.from_xml_path(str(FOUR_BAR_XML))
    model.opt.integrator = int(getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}"))
    model.opt.timestep = timestep
    model.eq_solref[:] = (2 * timestep, 1.0)
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=round(1.0 / timestep))
    assert data.time == pytest.approx(1.0, abs=1e-9)
    return float(data.qpos[0])


def test_mujoco_approaches_driftlab_as_its_timestep_and_solref_shrink():
    """docs/mujoco.md ("Side by side with driftlab") states the errors measured here."""
    reference = simulate(Run(model=str(FOUR_BAR_PY), formulation="acceleration", rtol=1e-10, atol=1e-12,
                             duration=1.0, sample_dt=1.0, backend="scipy"))
    assert reference.status == "ok" and reference.rows[-1, 0] == 1.0
    crank = reference.rows[-1, reference.fields.index("crank")]
    # an independent driftlab formulation agrees with it far below the errors measured next
    projected = simulate(Run(model=str(FOUR_BAR_PY), formulation="projection", rtol=1e-10, atol=1e-12,
                             duration=1.0, sample_dt=1.0, backend="scipy"))
    assert abs(projected.rows[-1, projected.fields.index("crank")] - crank) < 1e-9
    for integrator, order in (("RK4", 2), ("Euler", 1)):  # the soft constraint's error is O(timestep^2)
        errors = [abs(crank_at_one_second(integrator, dt) - crank) for dt in (1e-3, 2.5e-4, 6.25e-5)]
        ratios = [a / b for a, b in zip(errors, errors[1:])]
        assert all(r > 0.8 * 4**order for r in ratios), (integrator, errors)
        assert errors[-1] < (1e-6 if integrator == "RK4" else 1e-4), (integrator, errors)
