"""The slider-crank, the double pendulum and the knife edge (models-more.md): first their
independent references (tests/reference/) against truths of their own, then the models
against those references under every formulation that applies."""

import json

import numpy as np
import pytest
from plain_mcap import read_with_plain_mcap
from reference.double_pendulum import double_pendulum_reference
from reference.knife_edge import knife_edge_reference
from reference.slider_crank import SUNDIALS_TABLE, crank_kinematics, slider_crank_reference
from scipy.integrate import solve_ivp

import analyze
from analyze.expressions import evaluate
from simulate import Run, UsageError, record, simulate
from simulate.models import get_model


def central_difference(function, t, h=1e-4):
    """d/dt of ``function(t)`` (a dict of arrays) by the fourth-order central difference."""
    f2, f1, b1, b2 = (function(t + d) for d in (2 * h, h, -h, -2 * h))
    return {name: (-f2[name] + 8 * f1[name] - 8 * b1[name] + b2[name]) / (12 * h) for name in f1}


# -- the references checked on their own ------------------------------------------------------

SLIDER_T = np.linspace(0.5, 9.5, 91)


def test_slider_crank_kinematics_derivatives_are_those_of_the_loop_closure():
    qc, h = np.linspace(-7.0, 7.0, 141), 1e-4
    kin = crank_kinematics(qc, 0.7)
    ahead, behind = crank_kinematics(qc + h, 0.7), crank_kinematics(qc - h, 0.7)
    assert np.allclose(kin["x"] - np.cos(kin["qr"]) - 0.7 * np.cos(qc), 0, atol=1e-15)
    assert np.allclose(-np.sin(kin["qr"]) - 0.7 * np.sin(qc), 0, atol=1e-15)
    for name, derivative in (("qr", "r1"), ("x", "x1"), ("r1", "r2"), ("x1", "x2")):
        assert np.allclose((ahead[name] - behind[name]) / (2 * h), kin[derivative], atol=1e-7), name


def test_slider_crank_reference_reproduces_the_sundials_table():
    """Within the table's rounding (half a unit of its fifth digit) plus the example's own
    integration error at rtol 1e-6 (allowed 5e-6)."""
    reference = slider_crank_reference(SUNDIALS_TABLE[:, 0])
    for column, name in enumerate(("crank_angle", "slider_x", "rod_angle"), start=1):
        printed = SUNDIALS_TABLE[:, column]
        half_unit = 0.5 * 10.0 ** (np.floor(np.log10(np.abs(printed))) - 4)
        assert np.all(np.abs(reference[name] - printed) <= half_unit + 5e-6), name


def test_slider_crank_reference_obeys_newton_and_the_energy_balance():
    """The crank row of Newton's equations, which the reactions were not computed from, and
    d/dt (T + k (l - l0)^2/2) = -c l'^2 + F (x' - sin(qr) qr') (the power of the damper and of
    the example's constant force)."""
    a, k, c, l0, F = 0.5, 1.0, 1.0, 1.0, 1.0
    ref = slider_crank_reference(SLIDER_T)
    s = k * (ref["spring_length"] - l0) + c * ref["slider_vx"] / 2
    crank_row = (1.0 * ref["qc_tt"] + s * a * np.sin(ref["crank_angle"]) / 2
                 - a * np.sin(ref["crank_angle"]) * ref["R_x"] + a * np.cos(ref["crank_angle"]) * ref["R_y"])
    assert np.max(np.abs(crank_row)) < 1e-12

    def energy(t):
        r = slider_crank_reference(t)
        return {"E": r["kinetic_energy"] + k * (r["spring_length"] - l0) ** 2 / 2}
    power = -c * (ref["slider_vx"] / 2) ** 2 + F * (ref["slider_vx"] - np.sin(ref["rod_angle"]) * ref["rod_rate"])
    assert np.max(np.abs(central_difference(energy, SLIDER_T)["E"] - power)) < 1e-8
    # the rates are the derivatives of the angles and the position
    rates = central_difference(lambda t: slider_crank_reference(t), SLIDER_T)
    for position, rate in (("crank_angle", "crank_rate"), ("slider_x", "slider_vx"), ("rod_angle", "rod_rate")):
        assert np.max(np.abs(rates[position] - ref[rate])) < 1e-8, rate
    assert np.max(np.abs(rates["slider_vx"] - ref["x_tt"])) < 1e-8


PENDULUM_T = np.linspace(0.0, 3.0, 301)
SWUNG = dict(length1=0.7, length2=1.3, mass1=2.0, mass2=0.5, g=3.7, th1_0=2.5, th2_0=-1.0, rate1_0=0.4,
             rate2_0=-2.0)


@pytest.mark.parametrize("settings", [{}, SWUNG], ids=["default", "swung"])
def test_double_pendulum_reference_keeps_its_links_and_energy(settings):
    ref = double_pendulum_reference(PENDULUM_T, **settings)
    l1, l2 = settings.get("length1", 1.0), settings.get("length2", 1.0)
    dx, dy = ref["x2"] - ref["x1"], ref["y2"] - ref["y1"]
    assert np.max(np.abs(np.hypot(ref["x1"], ref["y1"]) - l1)) < 1e-14
    assert np.max(np.abs(np.hypot(dx, dy) - l2)) < 1e-14
    assert np.max(np.abs(ref["energy"] - ref["energy"][0])) < 1e-10 * max(1.0, abs(ref["energy"][0]))


@pytest.mark.parametrize("settings", [{}, SWUNG], ids=["default", "swung"])
def test_double_pendulum_reference_obeys_newton_with_its_tensions(settings):
    """Newton's Cartesian equations for each mass, the accelerations by differences in time."""
    t = PENDULUM_T[1:-1]
    ref = double_pendulum_reference(t, **settings)
    acc = central_difference(lambda s: double_pendulum_reference(s, **settings), t)
    m1, m2, g = settings.get("mass1", 1.0), settings.get("mass2", 1.0), settings.get("g", 9.81)
    l1, l2 = settings.get("length1", 1.0), settings.get("length2", 1.0)
    u1 = np.array([ref["x1"], ref["y1"]]) / l1
    u2 = np.array([ref["x2"] - ref["x1"], ref["y2"] - ref["y1"]]) / l2
    gravity = np.array([0.0, g])[:, None]
    a1, a2 = np.array([acc["vx1"], acc["vy1"]]), np.array([acc["vx2"], acc["vy2"]])
    scale = (m1 + m2) * g + np.max(np.abs(ref["R1"]))
    assert np.max(np.abs(m2 * a2 - m2 * gravity + ref["R2"] * u2)) < 1e-6 * scale
    assert np.max(np.abs(m1 * a1 - m1 * gravity + ref["R1"] * u1 - ref["R2"] * u2)) < 1e-6 * scale
    for position, velocity in (("x1", "vx1"), ("y1", "vy1"), ("x2", "vx2"), ("y2", "vy2")):
        assert np.max(np.abs(acc[position] - ref[velocity])) < 1e-8, velocity


KNIFE_T = np.linspace(0.0, 10.0, 501)
SKATES = [dict(), dict(mass=2.0, g=3.0, incline=1.1, x0=1.0, y0=-2.0, theta0=0.7, u0=1.5, omega0=-2.3),
          dict(theta0=0.4, u0=-0.5, omega0=0.0), dict(omega0=0.0)]


def skate_by_integration(t, mass=1.0, g=9.81, incline=0.5, x0=0.0, y0=0.0, theta0=0.0, u0=0.0, omega0=1.0):
    """The reduced equations x' = u cos th, y' = u sin th, th' = omega0, u' = g sin(incline) cos th."""
    solution = solve_ivp(lambda _, s: [s[3] * np.cos(s[2]), s[3] * np.sin(s[2]), omega0,
                                       g * np.sin(incline) * np.cos(s[2])],
                         (0.0, t[-1]), [x0, y0, theta0, u0], method="DOP853", t_eval=t, rtol=1e-13, atol=1e-13)
    return dict(zip(("x", "y", "theta", "u"), solution.y))


@pytest.mark.parametrize("skate", SKATES)
def test_knife_edge_closed_form_agrees_with_a_direct_integration(skate):
    closed, integrated = knife_edge_reference(KNIFE_T, **skate), skate_by_integration(KNIFE_T, **skate)
    for name in ("x", "y", "theta", "u"):
        assert np.max(np.abs(closed[name] - integrated[name])) < 1e-9 * max(1.0, np.max(np.abs(closed[name]))), name


@pytest.mark.parametrize("skate", SKATES)
def test_knife_edge_closed_form_obeys_newton_and_keeps_its_energy(skate):
    t = KNIFE_T[1:-1]
    ref = knife_edge_reference(t, **skate)
    acc = central_difference(lambda s: knife_edge_reference(s, **skate), t)
    m, g, incline = skate.get("mass", 1.0), skate.get("g", 9.81), skate.get("incline", 0.5)
    gs = g * np.sin(incline)
    normal = np.array([-np.sin(ref["theta"]), np.cos(ref["theta"])])
    scale = m * gs + np.max(np.abs(ref["R"]))
    assert np.max(np.abs(m * acc["vx"] - m * gs - ref["R"] * normal[0])) < 1e-7 * scale
    assert np.max(np.abs(m * acc["vy"] - ref["R"] * normal[1])) < 1e-7 * scale
    assert np.max(np.abs(acc["x"] - ref["vx"])) < 1e-8 * max(1.0, np.max(np.abs(ref["vx"])))
    assert np.max(np.abs(-np.sin(ref["theta"]) * ref["vx"] + np.cos(ref["theta"]) * ref["vy"])) < 1e-13 * scale
    energy = m * (ref["vx"] ** 2 + ref["vy"] ** 2) / 2 - m * gs * ref["x"]
    assert np.max(np.abs(energy - energy[0])) < 1e-10 * max(1.0, np.max(np.abs(energy)))


# -- the models against their references --------------------------------------------------------

HOLONOMIC = ("acceleration", "baumgarte", "projection", "velocity", "ggl")
NON_HOLONOMIC = ("acceleration", "baumgarte", "projection", "velocity")
TIGHT = dict(rtol=1e-10, atol=1e-12)
# IDA's variable-order BDF is looser than Runge-Kutta at the same rtol (test_formulations.py
# bounds its global error by 500 rtol T |y|max, against 50 for scipy's methods): at rtol 1e-10 its
# states are good to a few 1e-7, so they are held to 1e-6 as the explicit ones are, and the
# reactions, recomputed from those states, to the same bound relative to their size.


def max_error(run, reference, names):
    return max(np.max(np.abs(run.column(name) - reference[name])) for name in names)


SLIDER_STATES = ("crank_angle", "slider_x", "rod_angle", "crank_rate", "slider_vx", "rod_rate")
SLIDER_CHANGED = dict(crank_length=0.3, crank_inertia=0.5, rod_mass=2.0, rod_inertia=0.7, stiffness=5.0,
                      damping=0.2, free_length=0.8, force=-2.0)


@pytest.mark.parametrize("formulation", HOLONOMIC)
def test_slider_crank_matches_its_reduced_reference(formulation):
    run = simulate(Run(model="slider-crank", formulation=formulation, duration=10.0, **TIGHT))
    assert run.status == "ok", run.reason
    reference = slider_crank_reference(run.column("t"))
    assert max_error(run, reference, SLIDER_STATES) < 1e-6
    assert max_error(run, reference, ("R_x", "R_y")) < 1e-6 * max(1.0, np.max(np.abs(reference["R_x"])))
    assert np.max(np.abs(reference["R_y"])) > 0.1  # the reactions are exercised, not trivially zero


@pytest.mark.parametrize("formulation", ("acceleration", pytest.param("ggl", marks=pytest.mark.slow)))
def test_slider_crank_with_other_parameters_and_a_spinning_start(formulation):
    a, qc0, rate0 = SLIDER_CHANGED["crank_length"], 0.4, -3.0
    kin = crank_kinematics(qc0, a)
    start = dict(crank_angle=qc0, slider_x=float(kin["x"]), rod_angle=float(kin["qr"]), crank_rate=rate0,
                 slider_vx=float(kin["x1"]) * rate0, rod_rate=float(kin["r1"]) * rate0)
    run = simulate(Run(model="slider-crank", formulation=formulation, parameters=SLIDER_CHANGED, initial_state=start,
                       duration=8.0, **TIGHT))
    reference = slider_crank_reference(run.column("t"), qc0=qc0, rate0=rate0, **SLIDER_CHANGED)
    assert max_error(run, reference, SLIDER_STATES) < 1e-6 * max(1.0, np.max(np.abs(reference["crank_rate"])))
    assert max_error(run, reference, ("R_x", "R_y")) < 1e-6 * np.max(np.abs(reference["R_x"]))


def test_slider_crank_at_the_examples_settings_reproduces_its_table():
    """ggl with IDA at rtol 1e-6, atol 1e-7, as idasSlCrank_dns integrates it. At that tolerance
    IDA's own error over the 10 s is a few 1e-5 (measured 3.2e-5 against the tight reference,
    held below 5e-5 here); the printed table then agrees to its rounding plus that error."""
    run = simulate(Run(model="slider-crank", formulation="ggl", sample_dt=0.4))
    assert run.column("t")[-1] == pytest.approx(10.0)
    reference = slider_crank_reference(run.column("t"))
    for column, name in enumerate(("crank_angle", "slider_x", "rod_angle"), start=1):
        assert np.max(np.abs(run.column(name) - reference[name])) < 5e-5, name
        printed = SUNDIALS_TABLE[:, column]
        half_unit = 0.5 * 10.0 ** (np.floor(np.log10(np.abs(printed))) - 4)
        assert np.all(np.abs(run.column(name) - printed) <= half_unit + 5e-5), name


DOUBLE_STATES = ("x1", "y1", "x2", "y2", "vx1", "vy1", "vx2", "vy2")
DOUBLE_SECONDS = 3.0  # chaotic: a 1e-10 difference grows by orders of magnitude in a few seconds


def swung_start(settings):
    """The Cartesian state of the reference's angles and rates."""
    start = double_pendulum_reference([0.0], **settings)
    return {name: float(start[name][0]) for name in DOUBLE_STATES}


@pytest.mark.parametrize("formulation", HOLONOMIC)
def test_double_pendulum_matches_its_two_angle_reference(formulation):
    run = simulate(Run(model="double-pendulum", formulation=formulation, duration=DOUBLE_SECONDS, **TIGHT))
    assert run.status == "ok", run.reason
    reference = double_pendulum_reference(run.column("t"))
    assert max_error(run, reference, DOUBLE_STATES) < 1e-6
    assert max_error(run, reference, ("R1", "R2")) < 1e-6 * np.max(np.abs(reference["R1"]))


@pytest.mark.parametrize("formulation", ("acceleration", pytest.param("ggl", marks=pytest.mark.slow)))
def test_double_pendulum_with_other_parameters_and_a_swung_start(formulation):
    parameters = {name: SWUNG[name] for name in ("length1", "length2", "mass1", "mass2", "g")}
    run = simulate(Run(model="double-pendulum", formulation=formulation, parameters=parameters,
                       initial_state=swung_start(SWUNG), duration=DOUBLE_SECONDS, **TIGHT))
    reference = double_pendulum_reference(run.column("t"), **SWUNG)
    assert max_error(run, reference, DOUBLE_STATES) < 1e-6 * max(1.0, np.max(np.abs(reference["vx2"])))
    assert max_error(run, reference, ("R1", "R2")) < 1e-6 * np.max(np.abs(reference["R1"]))


KNIFE_STATES = ("x", "y", "theta", "vx", "vy", "omega")


def skate_start(skate):
    theta0, u0 = skate.get("theta0", 0.0), skate.get("u0", 0.0)
    return dict(x=skate.get("x0", 0.0), y=skate.get("y0", 0.0), theta=theta0, vx=u0 * np.cos(theta0),
                vy=u0 * np.sin(theta0), omega=skate.get("omega0", 1.0))


@pytest.mark.parametrize("formulation", NON_HOLONOMIC)
@pytest.mark.parametrize("skate", SKATES[:3], ids=["default", "moving", "no-spin"])
def test_knife_edge_matches_its_closed_form(formulation, skate):
    parameters = {name: skate[name] for name in ("mass", "g", "incline") if name in skate}
    run = simulate(Run(model="knife-edge", formulation=formulation, parameters=parameters,
                       initial_state=skate_start(skate), duration=10.0, **TIGHT))
    assert run.status == "ok", run.reason
    reference = knife_edge_reference(run.column("t"), **skate)
    scale = max(1.0, max(np.max(np.abs(reference[name])) for name in KNIFE_STATES))
    assert max_error(run, reference, KNIFE_STATES) < 1e-6 * scale
    assert max_error(run, reference, ("R",)) < 1e-6 * max(1.0, np.max(np.abs(reference["R"])))


# -- what each formulation keeps, and what it refuses ---------------------------------------------

NEW_MODELS = ("slider-crank", "double-pendulum", "knife-edge")


@pytest.mark.parametrize("model", NEW_MODELS)
def test_projection_keeps_every_residual_below_1e_10(model):
    """At the model's own (loose) default tolerances, over its default duration."""
    run = simulate(Run(model=model, formulation="projection"))
    assert run.status == "ok", run.reason
    for name in get_model(model).residuals:
        assert np.max(np.abs(run.column(name))) < 1e-10, name


@pytest.mark.parametrize("model, size, rank", [("slider-crank", 8, 6), ("double-pendulum", 10, 8),
                                               ("knife-edge", 7, 6)])
def test_velocity_naive_is_diagnosed_as_singular(model, size, rank, cli, tmp_path):
    out = tmp_path / "naive.mcap"
    result = cli("simulate", model, "--formulation", "velocity-naive", "--out", str(out))
    assert result.returncode == 3, result.stderr
    assert "Traceback" not in result.stderr
    recording = analyze.load(out)  # the failed run is recorded, with its reason
    assert recording.status == "failed"
    assert f"{size}x{size}" in recording.reason and f"rank {rank} of {size}" in recording.reason
    assert "nothing determines" in recording.reason and recording.reason in result.stderr


def test_ggl_is_refused_on_the_knife_edge(cli, tmp_path):
    with pytest.raises(UsageError, match="non-holonomic"):
        simulate(Run(model="knife-edge", formulation="ggl"))
    out = tmp_path / "ggl.mcap"
    result = cli("simulate", "knife-edge", "--formulation", "ggl", "--out", str(out))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "non-holonomic" in result.stderr
    assert not out.exists()


# -- the recorded residuals are the page's formulas -------------------------------------------------

def slider_crank_residuals(c, a):
    return {"loop_x_residual": c["slider_x"] - np.cos(c["rod_angle"]) - a * np.cos(c["crank_angle"]),
            "loop_y_residual": -np.sin(c["rod_angle"]) - a * np.sin(c["crank_angle"]),
            "loop_vx_residual": a * np.sin(c["crank_angle"]) * c["crank_rate"] + c["slider_vx"]
            + np.sin(c["rod_angle"]) * c["rod_rate"],
            "loop_vy_residual": -a * np.cos(c["crank_angle"]) * c["crank_rate"] - np.cos(c["rod_angle"]) * c["rod_rate"]}


def double_pendulum_residuals(c, l1, l2):
    dx, dy, dvx, dvy = c["x2"] - c["x1"], c["y2"] - c["y1"], c["vx2"] - c["vx1"], c["vy2"] - c["vy1"]
    return {"link1_residual": c["x1"] ** 2 + c["y1"] ** 2 - l1**2, "link2_residual": dx**2 + dy**2 - l2**2,
            "link1_velocity_residual": c["x1"] * c["vx1"] + c["y1"] * c["vy1"],
            "link2_velocity_residual": dx * dvx + dy * dvy}


def knife_edge_residuals(c):
    return {"blade_residual": -np.sin(c["theta"]) * c["vx"] + np.cos(c["theta"]) * c["vy"]}


HAND_WRITTEN = {
    "slider-crank": (lambda c: slider_crank_residuals(c, 0.35), {"crank_length": 0.35}),
    "double-pendulum": (lambda c: double_pendulum_residuals(c, 1.2, 0.8), {"length1": 1.2, "length2": 0.8}),
    "knife-edge": (knife_edge_residuals, {"incline": 0.3}),
}


@pytest.mark.parametrize("model", NEW_MODELS)
def test_recorded_residuals_are_the_pages_formulas(model, tmp_path):
    """The recording, read by the plain mcap reader, against formulas written here from
    models-more.md, and against its own described formulas evaluated by analyze's evaluator.
    rtol 1e-3 so that the residuals are far from zero and the comparison means something."""
    formulas, parameters = HAND_WRITTEN[model]
    out = tmp_path / "run.mcap"
    record(Run(model=model, parameters=parameters, rtol=1e-3, atol=1e-6, duration=5.0), out)
    _, channel, names, rows, _, metadata = read_with_plain_mcap(out)
    assert channel.topic == f"/{model}/state"
    columns = dict(zip(names, rows.T))
    description = json.loads(metadata["model"]["description"])
    recorded_parameters = {name[len("parameter."):]: float(value) for name, value in metadata["model"].items()
                           if name.startswith("parameter.")}
    assert {name: recorded_parameters[name] for name in parameters} == parameters
    described = {entry["name"]: entry["expression"] for entry in description["residuals"]}
    expected = formulas(columns)
    assert list(described) == list(expected) == [name for name in names if "residual" in name]
    for name, values in expected.items():
        assert np.max(np.abs(values)) > 1e-9, name  # drifted: the check compares something
        np.testing.assert_allclose(columns[name], values, rtol=1e-12, atol=1e-14, err_msg=name)
        evaluated = evaluate(described[name], columns | recorded_parameters)
        np.testing.assert_allclose(columns[name], evaluated, rtol=1e-12, atol=1e-14, err_msg=name)


# -- the slider-crank's spring ------------------------------------------------------------------------

def slider_crank_states(count, seed, on_manifold):
    """Random states: on the loop closure (with rates along it) or anywhere."""
    rng = np.random.default_rng(seed)
    qc, rate = rng.uniform(-np.pi, np.pi, count), rng.uniform(-3, 3, count)
    if not on_manifold:
        return rng.uniform(-2, 2, (count, 3)), rng.uniform(-3, 3, (count, 3))
    kin = crank_kinematics(qc, 0.5)
    return (np.column_stack([qc, kin["x"], kin["qr"]]),
            np.column_stack([rate, kin["x1"] * rate, kin["r1"] * rate]))


def test_slider_crank_spring_is_horizontal_with_l_half_x_on_the_manifold():
    model = get_model("slider-crank")
    p = model.parameter_vector({})
    lengths = model.extras.index("spring_length")
    for q, v in zip(*slider_crank_states(50, 1, on_manifold=True)):
        assert model.extra_values(0.0, list(q), list(v), p)[lengths] == pytest.approx(q[1] / 2, rel=1e-14)


def test_slider_crank_spring_force_is_minus_tension_times_the_gradient_of_its_length():
    """Off the manifold too (the example's gradient is not simplified with the constraints):
    the applied force minus the example's force term, against -s dl/dq with dl/dq by central
    differences of the recorded spring length and s = k (l - l0) + c dl/dq . v."""
    model = get_model("slider-crank")
    prm = dict(crank_length=0.5, stiffness=3.0, damping=0.7, free_length=0.9, force=1.3)
    p = model.parameter_vector(prm)
    lengths, h = model.extras.index("spring_length"), 1e-6
    for q, v in zip(*slider_crank_states(50, 2, on_manifold=False)):
        def length(at):
            return model.extra_values(0.0, list(at), list(v), p)[lengths]
        gradient = np.array([(length(q + h * e) - length(q - h * e)) / (2 * h) for e in np.eye(3)])
        tension = prm["stiffness"] * (length(q) - prm["free_length"]) + prm["damping"] * gradient @ v
        spring = np.asarray(model.forces(0.0, list(q), list(v), p)) - [0.0, prm["force"], -prm["force"] * np.sin(q[2])]
        np.testing.assert_allclose(spring, -tension * gradient, rtol=1e-7, atol=1e-8)
