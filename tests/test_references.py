"""Closed-form references are the description's to ask for (``analyze/references.py``): a
model of any name whose description names the planar pendulum for one of its fields gets the
comparison, under its own names; the built-in pendulum's description without it gets none;
a reference that cannot be made is refused where it is declared or read."""

import dataclasses

import numpy as np
import pytest

import analyze
from analyze.description import DescriptionError, describe
from analyze.exact import exact_pendulum
from simulate import Run, UsageError, record
from simulate.models import MODELS, get_model

# the pendulum under names of its own, its tension compared by a mapping of the closed form's inputs
HANGING = '''
import sympy as sp
from simulate.models.builder import Mechanism

m = Mechanism("hanging-mass", "a mass on a cable, y down, under names of its own")
l = m.parameter("l", 1.3, "cable length", unit="m", positive=True)
mb = m.parameter("mb", 0.7, "mass", unit="kg", positive=True)
grav = m.parameter("grav", 9.81, "gravity, along +y", unit="m/s^2")
u = m.parameter("u", 1.5, "initial speed at the bottom", unit="m/s")
x, vx = m.coordinate("px", "pvx", unit="m")
y, vy = m.coordinate("py", "pvy", unit="m")
m.mass_matrix(sp.diag(mb, mb))
m.forces([0, mb * grav])
lam = m.holonomic("cable", (x**2 + y**2 - l**2) / 2, reaction="T", scale=l**2)
m.reaction("T", -lam * sp.sqrt(x**2 + y**2), unit="N")
m.initial_state(px=0, py=l, pvx=u, pvy=0)
m.reference("rope_error", "T", "planar_pendulum", quantity="R",
            inputs={REFERENCE_INPUTS})
m.draw(points={"pivot": (0, 0), "bob": (x, y)}, links=[("cable", "pivot", "bob")], size=l, y_down=True)
MODEL = m
'''
INPUTS = '"length": "l", "mass": "mb", "g": "grav", "x": "px", "y": "py", "vx": "pvx", "vy": "pvy"'


def declared(tmp_path, inputs: str = INPUTS) -> str:
    path = tmp_path / "hanging.py"
    path.write_text(HANGING.replace("REFERENCE_INPUTS", inputs))
    return str(path)


def test_a_model_of_another_name_gets_the_comparison_its_description_names(tmp_path):
    path = tmp_path / "run.mcap"
    record(Run(model=declared(tmp_path), duration=3.0, rtol=1e-9, atol=1e-12), path)
    run = analyze.load(path)
    t, tension = run.data["t"].to_numpy(), run.data["T"].to_numpy()
    exact = exact_pendulum(t, 1.3, 0.7, 9.81, 1.5)["R"]  # by hand: the closed form at this model's values
    error = analyze.reference_errors(run)["rope_error"]
    assert error["max"] == pytest.approx(np.max(np.abs(tension - exact)), rel=1e-12) and 0 < error["max"] < 1e-6
    assert error["relative"] == pytest.approx(error["max"] / np.max(np.abs(exact)), rel=1e-12)
    assert (error["field"], error["unit"], error["closed_form"]) == ("T", "N", "planar_pendulum")
    summary = analyze.run_summary(run)
    assert set(summary["reference_errors"]) == {"rope_error"}
    assert "rope err" in analyze.summary.terminal_table([summary])  # the terminal table's column
    checks = analyze.assert_bounds(run, {"rope_error": 2 * error["max"], "reaction_error": 2 * error["max"]})
    assert [c.residual for c in checks] == ["rope_error", "reaction_error"]  # the former key: its reaction's


def test_the_pendulum_without_its_reference_is_compared_with_nothing(tmp_path):
    path = tmp_path / "run.mcap"
    record(Run(model="pendulum", duration=1.0), path)
    run = analyze.load(path)
    assert set(analyze.reference_errors(run)) == {"tension_error"}
    description = {key: value for key, value in MODELS["pendulum"].description.items() if key != "references"}
    plain = dataclasses.replace(run, model_description=describe(description, run.description.fields))
    assert analyze.reference_errors(plain) == {} and analyze.run_summary(plain)["reference_errors"] == {}


def test_a_closed_form_no_reader_knows_is_left_out(tmp_path):
    path = tmp_path / "run.mcap"
    record(Run(model="pendulum", duration=1.0), path)
    run = analyze.load(path)
    description = dict(MODELS["pendulum"].description)
    description["references"] = [{"name": "tension_error", "field": "R", "closed_form": "someone_elses"}]
    other = dataclasses.replace(run, model_description=describe(description, run.description.fields))
    assert analyze.reference_errors(other) == {}


@pytest.mark.parametrize("reference, key", [
    ({"name": "tension_error", "field": "Q", "closed_form": "planar_pendulum"}, "references[0].field"),
    ({"name": "energy_drift", "field": "R", "closed_form": "planar_pendulum"}, "references[0].name"),
    ({"name": "tension_error", "field": "R", "closed_form": "planar_pendulum", "inputs": {"g": "gravity"}},
     "references[0].inputs.g"),
    ({"name": "tension_error", "field": "R"}, "references[0].closed_form"),
])
def test_a_reference_the_description_cannot_make_is_refused_naming_the_key(reference, key):
    description = dict(MODELS["pendulum"].description, references=[reference])
    with pytest.raises(DescriptionError) as refused:
        describe(description, MODELS["pendulum"].fields)
    assert refused.value.key == f"description.{key}"


@pytest.mark.parametrize("inputs, message", [
    (INPUTS.replace('"g": "grav", ', ""), "input 'g' of 'planar_pendulum' needs a parameter 'g'"),
    (INPUTS + ', "omega": "u"', "closed form 'planar_pendulum' has no input 'omega'"),
])
def test_a_declared_reference_is_checked_where_it_is_declared(tmp_path, inputs, message):
    with pytest.raises(UsageError, match=message):
        get_model(declared(tmp_path, inputs))
