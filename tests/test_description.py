"""The model description a recording carries (docs/model-description.md), as ``analyze``
reads it: every role, formula and drawing checked before anything is computed, and every
complaint names the key that is wrong."""

import copy
import json

import numpy as np
import pytest

from analyze.description import DescriptionError, describe
from simulate.models import MODELS

PENDULUM = MODELS["pendulum"]


def changed(change) -> dict:
    description = copy.deepcopy(PENDULUM.description)
    change(description)
    return description


def test_the_pendulums_description_reads_as_its_roles():
    model = describe(json.dumps(PENDULUM.description), PENDULUM.fields)
    assert model.fields == PENDULUM.fields
    assert [r.name for r in model.residuals] == ["position_residual", "velocity_residual"]
    assert [r.level for r in model.residuals] == ["position", "velocity"]
    assert model.drift_measures == ("position_residual", "velocity_residual", "energy_drift")
    assert model.geometry.fixed("pivot") and not model.geometry.fixed("mass")
    assert [p.name for p in model.parameters] == ["length", "mass", "g", "v0"] and model.parameters[0].positive


@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_built_in_description_reads(name):
    model = MODELS[name]
    assert describe(model.description, model.fields).name == name


def test_the_described_formulas_are_the_equations_written_by_hand():
    """At random states, each described residual and extra equals the formula written here
    from the equations (not from the simulator's code)."""
    rng = np.random.default_rng(7)
    n = 50
    values = {name: rng.normal(size=n) for name in PENDULUM.fields} | {"length": 1.3, "mass": 0.7, "g": 9.81}
    model = describe(PENDULUM.description, PENDULUM.fields)
    x, y, vx, vy = (values[k] for k in ("x", "y", "vx", "vy"))
    by_hand = {"position_residual": x**2 + y**2 - 1.3**2, "velocity_residual": x * vx + y * vy,
               "energy": 0.7 * (vx**2 + vy**2) / 2 - 0.7 * 9.81 * y}
    for name, expression in model.recomputed.items():
        np.testing.assert_allclose(expression.evaluate(values), by_hand[name], rtol=1e-14, atol=1e-14)
    vehicle = MODELS["vehicle"]
    values = {name: rng.normal(size=n) for name in vehicle.fields} | {
        "wheelbase": 1.7, "mass": 1.0, "drag": 0.1, "steer_mean": 0.1, "steer_amplitude": 0.2, "steer_frequency": 1.3,
        "drive_force": 0.2}
    model = describe(vehicle.description, vehicle.fields)
    th, vx, vy, w, t = (values[k] for k in ("theta", "vx", "vy", "omega", "t"))
    alpha = 0.1 + 0.2 * np.sin(1.3 * t)
    rear = np.sin(th) * vx + np.cos(th) * vy + 1.7 / 2 * w  # the rear wheel does not skid along its axle
    front = np.sin(th + alpha) * vx + np.cos(th + alpha) * vy - 1.7 / 2 * np.cos(alpha) * w
    np.testing.assert_allclose(model.recomputed["rear_axle_residual"].evaluate(values), rear, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(model.recomputed["front_axle_residual"].evaluate(values), front, rtol=1e-13,
                               atol=1e-14)


BAD = {
    "unknown schema": (lambda d: d.update(schema="driftlab.model/9"), "description.schema", "unknown schema"),
    "no coordinates": (lambda d: d.pop("coordinates"), "description.coordinates", "missing"),
    "velocities": (lambda d: d.update(velocities=["vx"]), "description", "are not the described roles"),
    "measured": (lambda d: d.update(measured=["tip"]), "description", "are not the described roles"),
    "mechanism": (lambda d: d.update(mechanism=3), "description.mechanism", "must be a string"),
    "roles": (lambda d: d["extras"].append({"name": "power", "expression": "0"}), "description",
              "are not the described roles"),
    "unknown name": (lambda d: d["residuals"][0].update(expression="x**2 + z**2"),
                     "description.residuals[0].expression", "unknown name 'z'"),
    "syntax": (lambda d: d["residuals"][1].update(scale="length *"), "description.residuals[1].scale", "not valid"),
    "attribute": (lambda d: d["extras"][0].update(expression="mass.real"), "description.extras[0].expression",
                  "attribute access is not allowed"),
    "itself": (lambda d: d["residuals"][0].update(expression="position_residual"),
               "description.residuals[0].expression", "names 'position_residual' itself"),
    "level": (lambda d: d["residuals"][0].update(level="acceleration"), "description.residuals[0].level",
              "not one of position, velocity, norm"),
    "point": (lambda d: d["geometry"]["links"][0].update(to="bob"), "description.geometry.links[0].to",
              "no point 'bob'"),
    "pair": (lambda d: d["geometry"]["points"].update(mass=["x"]), "description.geometry.points.mass",
             "must be [x, y]"),
    "3D point in a planar geometry": (lambda d: d["geometry"]["points"].update(mass=["x", "y", "0"]),
                                      "description.geometry.points.mass", "must be [x, y], two formulas"),
    "2D arrow in a spatial geometry": (lambda d: d["geometry"]["points"].update(pivot=["0", "0", "0"], mass=["x", "y", "0"]),
                                       "description.geometry.arrows[0].vector", "must be [x, y, z], three formulas"),
    "number": (lambda d: d["parameters"][0].update(default="one"), "description.parameters[0].default",
               "must be a number"),
    "parameter is a field": (lambda d: d["parameters"][0].update(name="x"), "description.parameters",
                             "has the name of a field"),
    "trail": (lambda d: d["geometry"].update(trails=["bob"]), "description.geometry.trails[0]", "no point 'bob'"),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_what_is_wrong_is_named_by_its_key(case):
    change, key, what = BAD[case]
    with pytest.raises(DescriptionError) as error:
        describe(changed(change), PENDULUM.fields)
    assert error.value.key == key and str(error.value).startswith(f"{key}: ") and what in str(error.value)
    assert "\n" not in str(error.value)


def test_not_json_and_not_an_object_are_refused():
    with pytest.raises(DescriptionError, match=r"^description: not JSON"):
        describe("{'schema': ", PENDULUM.fields)
    with pytest.raises(DescriptionError, match=r"^description: must be a JSON object"):
        describe("[1, 2]", PENDULUM.fields)


def test_measured_fields_fewer_velocities_a_norm_level_and_3d_points_read():
    """What other simulators record: a quaternion's four coordinates and three rates, a
    measured world position with no formula, a unit-norm residual, points in space."""
    fields = ["t", "qw", "qx", "qy", "qz", "wx", "wy", "wz", "tip_z", "unit_residual", "height"]
    source = {"schema": "driftlab.model/1", "name": "spinner", "mechanism": "top", "parameters": [],
              "coordinates": ["qw", "qx", "qy", "qz"], "velocities": ["wx", "wy", "wz"], "reactions": [],
              "measured": ["tip_z"],
              "residuals": [{"name": "unit_residual", "expression": "qw**2 + qx**2 + qy**2 + qz**2 - 1", "scale": "1",
                             "level": "norm"}],
              "extras": [{"name": "height", "expression": "tip_z"}],
              "geometry": {"size": "1", "points": {"o": ["0", "0", "0"], "tip": ["2*(qx*qz + qw*qy)",
                                                                                "2*(qy*qz - qw*qx)", "tip_z"]},
                           "links": [{"name": "axis", "from": "o", "to": "tip"}],
                           "arrows": [{"name": "spin", "at": "tip", "vector": ["wx", "wy", "wz"]}]}}
    model = describe(source, fields)
    assert model.fields == tuple(fields) and model.measured == ("tip_z",) and model.mechanism == "top"
    assert model.residuals[0].level == "norm" and model.geometry.dimensions == 3
    assert not model.geometry.fixed("tip") and model.geometry.fixed("o")
    assert describe(PENDULUM.description, PENDULUM.fields).geometry.dimensions == 2
    assert describe(PENDULUM.description, PENDULUM.fields).mechanism == ""  # old recordings: no key
