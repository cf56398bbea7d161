"""A mechanism ``analyze`` has never seen, recorded by "another tool" (the plain ``mcap``
writer and protobuf, no driftlab code): summary, report and replay take it from its model
description alone. A recording whose formulas try to run code is refused, naming the file
and the key; so is one without a description. ``analyze`` knows no model by name."""

import json
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.writer import CompressionType, Writer
from test_replay import contents, verify

import analyze
from analyze.cli import main

# A dumbbell: two masses m on a massless rod of length L, in free flight (no gravity). Exact
# motion: the centre moves uniformly, the rod spins at a constant rate w, each mass on a
# circle of radius L/2 about the centre, pulled in by the rod's tension T = m w^2 L/2.
L, M, W, U = 2.0, 0.5, 3.0, 0.4  # length, mass, spin rate, centre speed along x
DESCRIPTION = {
    "schema": "driftlab.model/1",
    "name": "dumbbell",
    "summary": "two masses on a rigid massless rod, spinning in free flight",
    "parameters": [{"name": "L", "default": 1.0, "unit": "m", "positive": True},
                   {"name": "m", "default": 1.0, "unit": "kg", "positive": True}],
    "coordinates": ["x1", "y1", "x2", "y2"],
    "velocities": ["u1", "w1", "u2", "w2"],
    "units": {"x1": "m", "y1": "m", "x2": "m", "y2": "m", "T": "N"},
    "reactions": [{"name": "T", "help": "the rod's tension"}],
    "residuals": [
        {"name": "rod_residual", "expression": "(x2 - x1)**2 + (y2 - y1)**2 - L**2", "scale": "L**2",
         "level": "position"},
        {"name": "spin_residual", "expression": "(x2 - x1)*(u2 - u1) + (y2 - y1)*(w2 - w1)",
         "scale": "L*sqrt((u2 - u1)**2 + (w2 - w1)**2)", "level": "velocity"},
    ],
    "extras": [{"name": "kinetic", "expression": "m*(u1**2 + w1**2 + u2**2 + w2**2)/2", "conserved": True}],
    "geometry": {
        "y_down": False, "size": "L",
        "points": {"one": ["x1", "y1"], "two": ["x2", "y2"], "centre": ["(x1 + x2)/2", "(y1 + y2)/2"],
                   "origin": ["0", "0"]},
        "links": [{"name": "rod", "from": "one", "to": "two"}],
        "bodies": ["one", "two"],
        "arrows": [{"name": "pull", "at": "one",
                    "vector": ["T*(x2 - x1)/hypot(x2 - x1, y2 - y1)", "T*(y2 - y1)/hypot(x2 - x1, y2 - y1)"]}],
        "trails": ["one", "centre"],
    },
}
FIELDS = ["t", "x1", "y1", "x2", "y2", "u1", "w1", "u2", "w2", "T", "rod_residual", "spin_residual", "kinetic"]


def dumbbell(t: np.ndarray, stretch: float) -> dict[str, np.ndarray]:
    """The exact motion, with the rod stretched by a factor 1 + stretch t^2 (a drift whose size
    is known in closed form), and the residual channels as the writer computes them."""
    half = 0.5 * L * (1 + stretch * t**2)
    rate = 0.5 * L * 2 * stretch * t  # d(half)/dt
    c, s = np.cos(W * t), np.sin(W * t)
    cx = U * t
    x1, y1, x2, y2 = cx - half * c, -half * s, cx + half * c, half * s
    u1, w1 = U + half * W * s - rate * c, -half * W * c - rate * s
    u2, w2 = U - half * W * s + rate * c, half * W * c + rate * s
    columns = {"t": t, "x1": x1, "y1": y1, "x2": x2, "y2": y2, "u1": u1, "w1": w1, "u2": u2, "w2": w2,
               "T": np.full_like(t, M * W**2 * L / 2)}
    columns["rod_residual"] = (2 * half) ** 2 - L**2
    columns["spin_residual"] = (2 * half) * (2 * rate)  # (p2 - p1) . (v2 - v1) = 2 half * 2 d(half)/dt
    columns["kinetic"] = M * (u1**2 + w1**2 + u2**2 + w2**2) / 2
    return columns


def state_class(fields):
    """A protobuf message of double fields numbered 1..N, built here (no driftlab code)."""
    file = descriptor_pb2.FileDescriptorProto(name="dumbbell.proto", package="other", syntax="proto3")
    message = file.message_type.add(name="State")
    for number, name in enumerate(fields, start=1):
        message.field.add(name=name, number=number, type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("other.State")), file


def write(path: Path, columns: dict[str, np.ndarray], description=DESCRIPTION, fields=FIELDS,
          run: dict[str, str] | None = None, model_record: bool = True, parameters: dict[str, str] | None = None) -> Path:
    """A recording as another tool would write it with the plain ``mcap`` writer;
    ``parameters``: the ``parameter.*`` entries of both records (default: L and M's)."""
    cls, file = state_class(fields)
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD, chunk_size=64 * 1024)
        writer.start(profile="", library="another tool")
        schema = writer.register_schema("other.State", "protobuf",
                                        descriptor_pb2.FileDescriptorSet(file=[file]).SerializeToString())
        channel = writer.register_channel(f"/{DESCRIPTION['name']}/state", "protobuf", schema)
        parameters = {"parameter.L": repr(L), "parameter.m": repr(M)} if parameters is None else parameters
        if model_record:
            text = description if isinstance(description, str) else json.dumps(description)
            writer.add_metadata("model", {"description": text, **parameters})
        for i in range(len(columns["t"])):
            message = cls(**{name: float(columns[name][i]) for name in fields})
            time = int(columns["t"][i] * 1e9) if columns["t"][i] > 0 else 0  # a log time is unsigned; analyze reads t
            writer.add_message(channel, time, message.SerializeToString(), time)
        if run is not None:
            writer.add_metadata("run", {**run, **parameters})
        writer.finish()
    return path


RUN = {"model": "dumbbell", "formulation": "exact", "method": "closed form", "rtol": "1e-06", "atol": "1e-09",
       "duration": "4.0", "status": "ok", "reason": ""}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dumbbell")
    t = np.linspace(0.0, 4.0, 2001)
    write(folder / "drifting.mcap", dumbbell(t, 1e-6), run=RUN | {"formulation": "stretching"})
    write(folder / "exact.mcap", dumbbell(t, 0.0), run=RUN)
    return folder, t


def test_summary_measures_an_unseen_model_from_its_description(recorded):
    folder, t = recorded
    entries = {e["file"]: e for e in analyze.run_summaries(analyze.load_each([folder]))}
    stretched = entries["drifting.mcap"]
    assert list(stretched["residuals"]) == ["rod_residual", "spin_residual", "kinetic_drift"]
    # the rod's residual, in closed form: L^2 ((1 + e t^2)^2 - 1), largest at the end
    expected = L**2 * ((1 + 1e-6 * t[-1] ** 2) ** 2 - 1)
    assert stretched["residuals"]["rod_residual"]["max"] == pytest.approx(expected, rel=1e-9)
    growth = stretched["residuals"]["rod_residual"]["growth"]
    assert growth["p"] == pytest.approx(2.0, abs=0.02) and growth["r2"] > 0.999  # ~ 2 L^2 e t^2
    assert stretched["recorded_residuals_agree"] and set(stretched["recorded_disagreement"]) == {
        "rod_residual", "spin_residual", "kinetic"}
    exact = entries["exact.mcap"]
    assert exact["residuals"]["rod_residual"]["max"] < 1e-13 and exact["residuals"]["kinetic_drift"]["max"] < 1e-13
    assert exact["reference_errors"] == {} and exact["invariants"] == ["kinetic_drift"]


def test_report_and_summary_cli_take_an_unseen_model(recorded, tmp_path, cli):
    folder, _ = recorded
    result = cli("analyze", "summary", str(folder))
    assert result.returncode == 0 and result.stdout.startswith("dumbbell:"), result.stderr
    assert main(["report", str(folder), "--out", str(tmp_path / "report")]) == 0
    markdown = (tmp_path / "report" / "report.md").read_text()
    assert "\n## dumbbell\n" in markdown and "### max |rod_residual|" in markdown
    assert "**dumbbell, exact** keeps `rod_residual` to round-off" in markdown
    assert re.search(r"\*\*dumbbell, stretching\*\* lets `rod_residual` drift as t\^p, p = 2\.0\d ", markdown)
    figures = sorted(p.name for p in (tmp_path / "report" / "figures").iterdir())
    assert figures == ["01_dumbbell_residuals.png", "01_dumbbell_trajectories.png", "01_dumbbell_work_precision.png"]


def test_replay_draws_an_unseen_model_from_its_geometry(recorded, tmp_path, rerun_cli):
    folder, t = recorded
    assert main(["replay", str(folder / "exact.mcap"), "--rrd", str(tmp_path / "dumbbell.rrd")]) == 0
    verify(rerun_cli, tmp_path / "dumbbell.rrd")
    entities = contents(tmp_path / "dumbbell.rrd")
    for path in ("links/rod", "bodies/one", "bodies/two", "arrows/pull", "trails/one", "trails/centre"):
        assert entities[f"/scene/exact/{path}"]["rows"] == len(t), path
    assert entities["/scene/exact/points/origin"]["rows"] == 0 and entities["/scene/exact/points/origin"]["static"] == 1
    for quantity in ("rod_residual", "spin_residual", "T", "kinetic"):
        assert entities[f"/plots/{quantity}/exact"]["rows"] == len(t)
    strips = np.array([row[0] for row in pa.concat_arrays(
        entities["/scene/exact/links/rod"]["columns"]["LineStrips2D:strips"]).to_pylist()])
    np.testing.assert_allclose(np.linalg.norm(strips[:, 1] - strips[:, 0], axis=1), L, rtol=1e-6)  # the rod's length


def test_parameters_come_from_the_model_record_when_there_is_no_run_record(tmp_path):
    path = write(tmp_path / "norun.mcap", dumbbell(np.linspace(0, 1, 11), 0.0))
    recording = analyze.load(path)
    assert recording.metadata == {} and recording.parameters == {"L": L, "m": M}
    assert analyze.run_summary(recording)["residuals"]["rod_residual"]["max"] < 1e-13


def crafted(description_change) -> dict:
    description = json.loads(json.dumps(DESCRIPTION))
    description_change(description)
    return description


ATTACKS = {
    "import": (lambda d: d["residuals"][0].update(expression="__import__('os').system('touch PWNED')"),
               "description.residuals[0].expression"),
    "attribute": (lambda d: d["extras"][0].update(expression="x1.__class__.__mro__"),
                  "description.extras[0].expression"),
    "dunder name": (lambda d: d["geometry"]["points"]["one"].__setitem__(0, "__builtins__"),
                    "description.geometry.points.one[0]"),
    "lambda": (lambda d: d["geometry"].update(size="(lambda: 1)()"), "description.geometry.size"),
    "unknown name": (lambda d: d["residuals"][1].update(scale="length"), "description.residuals[1].scale"),
    "another model's": (lambda d: d.update(name="barbell"), "description.name"),
}


@pytest.mark.parametrize("attack", ATTACKS, ids=list(ATTACKS))
def test_a_recording_whose_formulas_try_to_run_code_is_refused(attack, tmp_path, capsys, monkeypatch):
    change, key = ATTACKS[attack]
    path = write(tmp_path / "crafted.mcap", dumbbell(np.linspace(0, 1, 11), 0.0), description=crafted(change), run=RUN)
    monkeypatch.chdir(tmp_path)  # where 'touch PWNED' would land
    with pytest.raises(analyze.RecordingError, match=re.escape(key)):
        analyze.load(path)
    for command in (["summary", str(path)], ["report", str(path), "--out", str(tmp_path / "report")],
                    ["replay", str(path), "--rrd", str(tmp_path / "out.rrd")]):
        assert main(command) == 2, command  # the CLI's entry point, in this process (faster; one real one below)
        error = capsys.readouterr().err
        assert error.count("\n") == 1 and error.startswith(f"analyze: error: {path}: ") and key in error, error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["crafted.mcap"]  # nothing ran, nothing was written


def test_the_cli_refuses_a_crafted_recording_in_one_line_with_exit_2(tmp_path, cli):
    change, key = ATTACKS["import"]
    path = write(tmp_path / "crafted.mcap", dumbbell(np.linspace(0, 1, 11), 0.0), description=crafted(change), run=RUN)
    result = cli("analyze", "summary", str(path), cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert result.stderr.startswith(f"analyze: error: {path}: invalid model description") and key in result.stderr
    assert "__import__" in result.stderr and "not allowed" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["crafted.mcap"]


def test_a_recording_without_a_description_is_an_error_naming_the_file(tmp_path, cli):
    path = write(tmp_path / "bare.mcap", dumbbell(np.linspace(0, 1, 11), 0.0), run=RUN, model_record=False)
    assert len(analyze.load(path).data) == 11  # its samples can be read
    result = cli("analyze", "summary", str(tmp_path))
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
    assert f"{path}: no model description (metadata record 'model', key 'description')" in result.stderr


def test_analyze_knows_no_built_in_model_by_name():
    """Outside the optional closed-form module, no file of ``analyze`` names a built-in model."""
    names = re.compile(r"pendulum|vehicle|slider[-_ ]?crank|knife[-_ ]?edge|wheelbase", re.IGNORECASE)
    folder = Path(analyze.__file__).parent
    found = {path.name: names.findall(path.read_text()) for path in folder.glob("*.py") if path.name != "exact.py"}
    assert len(found) >= 10 and not any(found.values()), {k: v for k, v in found.items() if v}


def test_a_described_parameter_without_a_value_is_an_error_naming_the_key(tmp_path):
    description = crafted(lambda d: d["parameters"].append({"name": "k", "default": 1.0}))
    path = write(tmp_path / "nok.mcap", dumbbell(np.linspace(0, 1, 11), 0.0), description=description, run=RUN)
    with pytest.raises(analyze.RecordingError, match=r"nok\.mcap: no value of the parameter 'k' \(key 'parameter\.k'"):
        analyze.load(path)


def test_a_report_over_several_models_has_a_section_per_model(recorded, tmp_path):
    from simulate import Run, record

    folder, _ = recorded
    record(Run(model="pendulum", duration=1.0), tmp_path / "pendulum.mcap")
    analyze.write_report(analyze.load_each([folder, tmp_path / "pendulum.mcap"]), tmp_path / "report")
    markdown = (tmp_path / "report" / "report.md").read_text()
    assert re.findall(r"^## (\w+)$", markdown, flags=re.M) == ["dumbbell", "pendulum"]
    assert len(re.findall(r"!\[[^]]*\]\(figures/", markdown)) == 6
