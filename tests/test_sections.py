"""Which runs the report and the summary put together (analyze/sections.py): two versions of
one model in one folder are two models (issue 26 item 7: the report raised KeyError:
'rod_residual' and the summary showed NaN), unless they declare one mechanism; then they are
one section, compared on what they share."""

import json
import re

import numpy as np
import pytest

from analyze.cli import main as analyze_main
from simulate import Description, Run, Simulator, open_recording, record

DECLARED = '''import sympy as sp
from simulate.models.builder import Mechanism
m = Mechanism("swing", "mass on a {constraint}")
l = m.parameter("length", 1.0, "length", unit="m", positive=True)
g = m.parameter("g", 9.81, "gravity", unit="m/s^2")
x, vx = m.coordinate("x", "vx", unit="m")
y, vy = m.coordinate("y", "vy", unit="m")
m.mass_matrix(sp.diag(1, 1))
m.forces([0, -g])
m.holonomic("{constraint}", (x**2 + y**2 - l**2) / 2, reaction="tension", scale=l**2, unit="m^2")
m.extra("energy", (vx**2 + vy**2) / 2 + g * y, unit="J", conserved=True)
m.initial_state(x=l, y=0)
m.run_defaults(duration=1.0, rtol=1e-6, atol=1e-9)
m.draw(points={{"pivot": (0, 0), "bob": (x, y)}}, links=[("link", "pivot", "bob")], bodies=["bob"], trails=["bob"],
       size=l)
MODEL = m
'''


def swing(constraint: str, mechanism: str | None) -> Description:
    """A mass on a circle of radius length, its constraint named ``constraint``."""
    return Description(
        name="swing", summary=f"mass on a {constraint}", mechanism=mechanism,
        parameters={"length": (1.0, "m"), "g": (0.0, "m/s^2")},  # no gravity: uniform circular motion
        coordinates={"x": "m", "y": "m"}, velocities={"vx": "m/s", "vy": "m/s"},
        residuals=[(constraint, "x**2 + y**2 - length**2", "m^2", "position"),
                   (f"{constraint}_velocity", "x*vx + y*vy", "m^2/s", "velocity")],
        extras=[("energy", "(vx**2 + vy**2)/2 + g*y", "J", True)],
        geometry={"points": {"pivot": ["0", "0"], "bob": ["x", "y"]}, "links": [("pivot", "bob")],
                  "bodies": ["bob"], "trails": ["bob"], "size": "length"})


def two_versions(tmp_path, mechanism: str | None = None):
    """A folder with a run of each version of the model 'swing': its constraint 'rod', then
    renamed 'cable' (the same motion, other residual names). The motion, a slightly perturbed
    circle, drifts off the constraint as t^2."""
    folder = tmp_path / "runs"
    folder.mkdir()
    t = np.linspace(0.0, 2.0, 401)
    r = 1 + 1e-6 * t**2
    q = np.column_stack((r * np.cos(t), r * np.sin(t)))
    v = np.column_stack((-r * np.sin(t), r * np.cos(t)))
    for constraint in ("rod", "cable"):
        with open_recording(folder / f"{constraint}.mcap", swing(constraint, mechanism),
                            simulator=Simulator("hand-written", integrator="exact", timestep=0.005)) as rec:
            rec.stats["steps"] = rec.stats["nfev"] = 400
            rec.append_block(t, q, v)
    return folder


def two_declared_versions(tmp_path):
    """As ``two_versions``, the model declared in a file, its constraint renamed in the second
    version (issue 26 item 7's case: simulate's runs, with a tolerance, drawn in time)."""
    folder = tmp_path / "runs"
    folder.mkdir()
    for constraint in ("rod", "cable"):
        source = tmp_path / f"{constraint}.py"
        source.write_text(DECLARED.format(constraint=constraint))
        run = Run(model=str(source), duration=1.0, backend="scipy")  # scipy: nothing to compile
        assert record(run, folder / f"{constraint}.mcap").status == "ok"
    return folder


def sections_of(markdown: str) -> list[str]:
    return re.findall(r"^## (swing.*)$", markdown, flags=re.M)


def test_two_versions_of_a_model_in_one_folder_are_two_models(tmp_path, capsys):
    folder = two_declared_versions(tmp_path)
    assert analyze_main(["report", str(folder), "--out", str(tmp_path / "report")]) == 0
    markdown = (tmp_path / "report" / "report.md").read_text()
    titles = sections_of(markdown)
    assert len(titles) == 2 and all(re.fullmatch(r"swing \(description [0-9a-f]{8}\)", t) for t in titles)
    assert "are reported as different models" in markdown
    entries = json.loads((tmp_path / "report" / "summary.json").read_text())
    by_file = {e["file"]: e for e in entries}
    assert by_file["rod.mcap"]["section"] != by_file["cable.mcap"]["section"]
    assert set(by_file["rod.mcap"]["residuals"]) == {"rod_residual", "rod_velocity_residual", "energy_drift"}
    assert by_file["rod.mcap"]["residuals"]["rod_residual"]["max"] == by_file["cable.mcap"]["residuals"][
        "cable_residual"]["max"] > 0  # the same run under two names
    # each section's tables are of its own residuals only
    for title in titles:
        body = markdown.split(f"## {title}\n")[1].split("\n## ")[0]
        own = "rod" if title == by_file["rod.mcap"]["section"] else "cable"
        other = "cable" if own == "rod" else "rod"
        assert f"### max |{own}_residual|" in body and f"{other}_residual" not in body

    capsys.readouterr()
    assert analyze_main(["summary", str(folder)]) == 0
    table = capsys.readouterr().out
    assert "NaN" not in table and "nan" not in table
    assert sorted(re.findall(r"^(swing.*):$", table, flags=re.M)) == sorted(titles)


def test_two_versions_that_declare_one_mechanism_are_one_section(tmp_path, capsys):
    folder = two_versions(tmp_path, mechanism="swing-mechanism")
    assert analyze_main(["report", str(folder), "--out", str(tmp_path / "report")]) == 0
    markdown = (tmp_path / "report" / "report.md").read_text()
    assert re.findall(r"^## (swing.*)$", markdown, flags=re.M) == ["swing-mechanism"]
    body = markdown.split("## swing-mechanism\n")[1]
    # both runs have the same settings: their rows are told apart by their description
    def table(title):
        section = re.split(rf"^### {re.escape(title)}(?: \[[^]]*\])?\n", body, flags=re.M)[1].split("###")[0]
        rows = re.findall(r"^\| (hand-written[^|]*) \| ([^|]+) \|$", section, flags=re.M)  # [unit] or not
        assert len(rows) == 2 and all("description=" in label for label, _ in rows)
        return [value.strip() for _, value in rows]

    # what they share is compared: a value in both rows; what they do not share has a value
    # in one row of its table and a dash in the other
    assert all(float(value) > 0 for value in table("max |energy_drift|"))
    assert sorted(table("max |rod_residual|")) == ["8e-06", "–"]  # 2 r dr at r = 1 + 4e-6
    assert sorted(table("max |cable_residual|")) == ["8e-06", "–"]

    capsys.readouterr()
    assert analyze_main(["summary", str(folder)]) == 0
    table = capsys.readouterr().out
    assert "NaN" not in table and "n/a" in table and "has no such measure" in table


def test_a_mechanism_is_a_name(tmp_path):
    from simulate.errors import UsageError
    from simulate.models.builder import Mechanism

    with pytest.raises(UsageError, match=r"mechanism 'four bar': must be letters, digits"):
        Mechanism("four-bar", "x", mechanism="four bar")
