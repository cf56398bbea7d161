"""The heavy top (Euler parameters) and the rolling disc: their independent references
(tests/reference/heavy_top.py: the classical top in Euler angles; reference/rolling_disc.py:
sympy.physics.mechanics' KanesMethod in minimal coordinates) checked on their own, then the
models against them under every formulation that takes them, over a short horizon (a second
shows agreement; drift over long ones is the study's), the invariants kept, and the
quaternion norm's residual drifting under the acceleration level and held under projection."""

import numpy as np
import pytest
from reference.heavy_top import heavy_top_reference
from reference.rolling_disc import rolling_disc_reference

import analyze
from analyze.recomputed import recomputed_residuals
from simulate import Run, record, simulate
from simulate.formulations import FORMULATIONS
from simulate.models import MODELS

TIGHT = dict(rtol=1e-10, atol=1e-12)
TOP_STATE = [f"top_e{i}" for i in range(4)] + [f"top_e{i}_rate" for i in range(4)]
TOP = dict(transverse_inertia=0.04, axial_inertia=0.05, spin0=10.0)  # the model's defaults
TOP_INVARIANTS = ("energy", "momentum_vertical", "momentum_axial")
DISC_STATE = ("x", "y", "yaw", "lean", "spin", "vx", "vy", "yaw_rate", "lean_rate", "spin_rate")
# fixed-step formulations are second order, tolerances do not apply: a step at which the
# error is below the bound (measured: top 7.3e-7 at 1.25e-4 over 0.5 s, disc 1.4e-7 at 2.5e-4
# over 1 s), and the order shown by halving it
FIXED = {"rattle": (1.25e-4, 0.5), "lagrange-dalembert": (2.5e-4, 1.0)}


def applicable(model):
    """Every formulation that takes the model, but velocity-naive: singular on every model,
    it stops at its diagnosis (test_formulations.py)."""
    return sorted(name for name, cls in FORMULATIONS.items() if not cls.refusal(MODELS[model]) and name != "velocity-naive")


def run_of(model, formulation, duration, **settings):
    if formulation in FIXED:
        step, duration = FIXED[formulation]
        return Run(model=model, formulation=formulation, formulation_options={"step": step}, backend="python",
                   duration=duration, sample_dt=0.01)
    return Run(model=model, formulation=formulation, duration=duration, sample_dt=0.01, **TIGHT, **settings)


def max_error(run, reference, names):
    return max(float(np.max(np.abs(run.column(name) - reference[name]))) for name in names)


# -- the references on their own -------------------------------------------------------------


def test_top_reference_is_a_unit_quaternion_path_that_keeps_its_energy():
    t = np.linspace(0.01, 3.0, 300)
    ref = heavy_top_reference(t, **TOP)
    e = np.array([ref[f"top_e{i}"] for i in range(4)])
    assert np.max(np.abs(np.sum(e**2, axis=0) - 1)) < 1e-14
    assert np.max(np.abs(ref["energy"] - ref["energy"][0])) < 1e-10
    h = 1e-5
    ahead, behind = heavy_top_reference(t + h, **TOP), heavy_top_reference(t - h, **TOP)
    for i in range(4):  # e' is the rate of e
        assert np.max(np.abs((ahead[f"top_e{i}"] - behind[f"top_e{i}"]) / (2 * h) - ref[f"top_e{i}_rate"])) < 1e-7
    assert 0.4 < ref["theta"].min() and ref["theta"].max() < 1.2  # away from the angles' singularity, nodding


def test_disc_reference_keeps_its_energy_and_rolls():
    t = np.linspace(0.0, 2.0, 201)
    ref = rolling_disc_reference(t)
    assert np.max(np.abs(ref["energy"] - ref["energy"][0])) < 1e-10
    # the contact advances at r times the rolling rate about the axle, along the disc's heading
    heading = np.array([np.cos(ref["yaw"]), np.sin(ref["yaw"])])
    speed = np.sum(np.array([ref["vx"], ref["vy"]]) * heading, axis=0)
    assert np.max(np.abs(np.hypot(ref["vx"], ref["vy"]) - np.abs(speed))) < 1e-10
    assert np.ptp(ref["lean"]) > 0.01 and np.ptp(ref["yaw"]) > 0.1  # it wobbles and turns


# -- the models against them ------------------------------------------------------------------


def test_the_formulations_that_apply():
    assert applicable("heavy-top") == ["acceleration", "baumgarte", "ggl", "projection", "rattle", "velocity"]
    assert applicable("rolling-disc") == ["acceleration", "baumgarte", "lagrange-dalembert", "projection", "velocity"]


@pytest.mark.parametrize("formulation", applicable("heavy-top"))
def test_heavy_top_matches_the_euler_angle_reference(formulation):
    run = simulate(run_of("heavy-top", formulation, 1.0))
    assert run.status == "ok", run.reason
    reference = heavy_top_reference(run.column("t"), **TOP)
    assert max_error(run, reference, TOP_STATE) < 1e-6
    assert max_error(run, reference, TOP_INVARIANTS) < 1e-6
    for name in TOP_INVARIANTS:  # conserved along the run itself
        assert np.ptp(run.column(name)) < 1e-6 * max(1.0, abs(run.column(name)[0])), name


@pytest.mark.parametrize("formulation", applicable("rolling-disc"))
def test_rolling_disc_matches_kanes_method(formulation):
    run = simulate(run_of("rolling-disc", formulation, 1.0))
    assert run.status == "ok", run.reason
    reference = rolling_disc_reference(run.column("t"))
    assert max_error(run, reference, DISC_STATE) < 1e-6
    assert np.ptp(run.column("energy")) < 1e-6 * abs(run.column("energy")[0])
    assert np.max(np.abs(run.column("R_x"))) + np.max(np.abs(run.column("R_y"))) > 0.1  # rolling takes force


@pytest.mark.parametrize("formulation", ["rattle", "lagrange-dalembert"])
def test_fixed_step_formulations_converge_at_second_order(formulation):
    model, state, reference = (("heavy-top", TOP_STATE, lambda t: heavy_top_reference(t, **TOP)) if formulation == "rattle"
                               else ("rolling-disc", DISC_STATE, rolling_disc_reference))
    errors = []
    for step in (2e-3, 1e-3):
        run = simulate(Run(model=model, formulation=formulation, formulation_options={"step": step}, backend="python",
                           duration=0.4, sample_dt=0.02))
        errors.append(max_error(run, reference(run.column("t")), state))
    assert 4 * 0.8 < errors[0] / errors[1] < 4 * 1.2, errors


def test_quaternion_norm_drifts_under_acceleration_and_stays_at_round_off_under_projection(tmp_path):
    """Recorded, and recomputed by analyze from the description's formula."""
    norms = {}
    for formulation in ("acceleration", "projection"):
        path = record(Run(model="heavy-top", formulation=formulation, duration=2.0, rtol=1e-6, atol=1e-9),
                      tmp_path / f"{formulation}.mcap").path
        recording = analyze.load(path)
        e = np.array([recording.data[f"top_e{i}"].to_numpy() for i in range(4)])
        by_hand = np.sum(e**2, axis=0) - 1
        recorded = recording.data["top_quaternion_norm_residual"].to_numpy()
        recomputed = recomputed_residuals(recording)["top_quaternion_norm_residual"].to_numpy()
        np.testing.assert_allclose(recorded, by_hand, rtol=0, atol=1e-15)
        np.testing.assert_allclose(recomputed, by_hand, rtol=0, atol=1e-15)
        norms[formulation] = np.abs(by_hand)
    drift, held = norms["acceleration"], norms["projection"]
    tenth = len(drift) // 10
    assert drift[-tenth:].max() > 100 * drift[:tenth].max() and drift[-tenth:].max() > 1e-7
    assert held.max() < 1e-15


def test_the_rolling_disc_replays_in_3d_where_its_states_put_it(tmp_path, rerun_cli):
    """The replay draws the disc with Rerun's 3D archetypes in a 3D view: its contact point on
    the plane at the recorded (x, y), its rim a circle of radius r about the centre, square to
    the axle, which is worked out here from yaw and lean by hand."""
    from test_replay import contents, rows_of, verify, views

    from analyze.replay import run_names, write_rrd

    record(Run(model="rolling-disc", duration=1.0, sample_dt=0.05), tmp_path / "disc.mcap")
    runs = [analyze.load(tmp_path / "disc.mcap")]
    write_rrd(runs, tmp_path / "disc.rrd")
    verify(rerun_cli, tmp_path / "disc.rrd")
    (name,) = run_names(runs)
    assert views(tmp_path / "disc.rrd")["rolling-disc scene"] == "3D"
    entities = contents(tmp_path / "disc.rrd")
    data = runs[0].data
    contact = rows_of(entities[f"/scene/{name}/arrows/friction"], "Arrows3D:origins")  # the arrow is at the contact
    np.testing.assert_allclose(contact, np.column_stack([data["x"], data["y"], 0 * data["x"]]), atol=1e-6)
    centre = rows_of(entities[f"/scene/{name}/bodies/centre"], "Points3D:positions")
    yaw, lean = data["yaw"].to_numpy(), data["lean"].to_numpy()
    axle = np.column_stack([-np.sin(yaw) * np.cos(lean), np.cos(yaw) * np.cos(lean), np.sin(lean)])
    np.testing.assert_allclose(centre[:, 2], 0.5 * np.cos(lean), atol=1e-6)
    for i in range(8):
        rim = rows_of(entities[f"/scene/{name}/links/rim_{i}"], "LineStrips3D:strips")[:, 0] - centre  # from rim i
        np.testing.assert_allclose(np.linalg.norm(rim, axis=1), 0.5, atol=1e-6)
        np.testing.assert_allclose(np.sum(rim * axle, axis=1), 0, atol=1e-6)
    assert {c.split(":")[0] for e in entities.values() for c in e["columns"] if ":" in c} >= {"Points3D", "LineStrips3D",
                                                                                                "Arrows3D"}
