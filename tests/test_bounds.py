"""Bounds files and ``analyze check`` (analyze/bounds.py): a handful of the study's runs
against the shipped bounds (tests/bounds.toml), bounds tightened below what a run measured,
the JUnit XML, malformed files, ``analyze.assert_bounds``. What a run measured is computed
here from its recorded states with the constraint formulas written out (read with the plain
``mcap`` reader, tests/plain_mcap.py), not taken from ``analyze.measure``. ``analyze check`` runs in this process (``analyze.cli.main``, as the
console script calls it) except in two tests that start it as a user would: a fresh
interpreter costs seconds on a loaded machine."""

import json
import math
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from plain_mcap import pendulum_position_residual_max

import analyze
from analyze.exact import exact_pendulum
from analyze.cli import main as analyze_main
from simulate.study import study_runs

SHIPPED = Path(__file__).resolve().with_name("bounds.toml")
# the shipped bounds on a handful of the study's runs: most of its bounds select none of them
ON_A_HANDFUL = SHIPPED.read_text().replace("[[bound]]\n", "[[bound]]\nmay_match_nothing = true\n")
HANDFUL = ["pendulum_acceleration_RK45_rtol1e-04.mcap", "pendulum_projection_RK45_rtol1e-03.mcap",
           "pendulum_velocity_IDA_rtol1e-04.mcap", "pendulum_velocity-naive_RK45_rtol1e-03.mcap",
           "vehicle_baumgarte_RK45_rtol1e-04.mcap", "vehicle_velocity_IDA_rtol1e-04.mcap",
           "pendulum_baumgarte_RK45_rtol1e-05.mcap"]  # the last: no bound is at its tolerance
LIMIT_KEYS = ("max", "final", "growth_max", "growth_min", "quarter_growth_max", "quarter_growth_min",
              "last_quarter_min")


@pytest.fixture(scope="module")
def runs(study_recording) -> dict[str, Path]:
    """A few of the study's runs, both models, five formulations, by file name."""
    study = {run.base_filename(): run for run, _ in study_runs()}
    return {name: study_recording(study[name]) for name in HANDFUL}


@pytest.fixture
def check_cli(capsys):
    """``check_cli(*args)``: ``analyze check *args`` -> (exit code, stdout, stderr)."""
    def run(*args) -> tuple[int, str, str]:
        capsys.readouterr()
        code = analyze_main(["check", *map(str, args)])
        out, err = capsys.readouterr()
        return code, out, err

    return run


@pytest.fixture
def check_json(check_cli):
    """``check_json(paths, bounds, *extra)``: (exit code, the --json report)."""
    def run(paths, bounds: Path, *extra) -> tuple[int, dict]:
        code, out, err = check_cli(*paths, "--bounds", bounds, "--json", *extra)
        assert code in (0, 1), err
        return code, json.loads(out)

    return run


@pytest.fixture
def shipped(tmp_path) -> Path:
    path = tmp_path / "shipped.toml"
    path.write_text(ON_A_HANDFUL)
    return path


def test_a_handful_of_study_runs_keep_the_shipped_bounds(cli, check_json, runs, shipped):
    result = cli("analyze", "check", *map(str, runs.values()), "--bounds", str(shipped))
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr
    assert "EXCEEDED" not in result.stdout
    code, report = check_json(runs.values(), shipped)
    # as many checks as the file's rows say, read here on their own: per selected run, one per
    # limit key, or the status for an expected failure
    rows = tomllib.loads(SHIPPED.read_text())["bound"]
    expected = 0
    for path in runs.values():
        meta = analyze.load(path).metadata
        for row in rows:
            if row.get("formulation") != meta["formulation"] or row["model"] not in ("*", meta["model"]):
                continue
            if "rtol" in row and float(meta["rtol"]) not in row["rtol"]:
                continue
            if any(meta.get(f"option.{k}") != v for k, v in row.get("options", {}).items()):
                continue
            expected += 1 if row.get("expect") == "failed" else sum(key in row for key in LIMIT_KEYS)
    assert code == 0 and report["exceeded"] == 0 and report["recordings"] == len(HANDFUL)
    assert report["checks"] == len(report["results"]) == expected
    assert all(r["holds"] for r in report["results"])
    assert f"{expected} checks on {len(HANDFUL) - 1} of {len(HANDFUL)} recordings: all hold" in result.stdout
    naive = [r for r in report["results"] if "velocity-naive" in r["file"]]
    assert [(r["quantity"], r["measured"]) for r in naive] == [("status", "failed")]


def tightened(tmp_path: Path, limit: float) -> Path:
    """The shipped file with bound[1]'s max (pendulum, acceleration, position_residual) set to ``limit``."""
    text = ON_A_HANDFUL
    first_max = 'max = "100 * rtol * T"'
    assert text.index(first_max) < text.index("[[bound]]", text.index("[[bound]]") + 1)  # it is bound[1]'s
    path = tmp_path / "tightened.toml"
    path.write_text(text.replace(first_max, f"max = {limit!r}", 1))
    return path


def test_a_bound_tightened_below_what_a_run_measured_fails_naming_the_residual(check_cli, check_json, runs, tmp_path):
    run = runs["pendulum_acceleration_RK45_rtol1e-04.mcap"]
    measured = pendulum_position_residual_max(run)
    bounds = tightened(tmp_path, measured / 2)
    code, out, err = check_cli(*runs.values(), "--bounds", bounds)
    assert code == 1, err
    exceeded = [line for line in out.splitlines() if line.startswith("EXCEEDED")]
    assert exceeded == [f"EXCEEDED {run.name}: position_residual: max |r| {measured:.3g} > {measured / 2:.3g} "
                        f"({bounds}: bound[1].max)"]
    code, report = check_json(runs.values(), bounds)
    failing = [r for r in report["results"] if not r["holds"]]
    assert code == 1 and report["exceeded"] == 1 and len(failing) == 1
    assert (failing[0]["file"], failing[0]["bound"], failing[0]["residual"], failing[0]["quantity"]) == \
        (str(run), f"{bounds}: bound[1]", "position_residual", "max")
    assert failing[0]["measured"] == pytest.approx(measured, rel=1e-12)
    assert failing[0]["margin"] == pytest.approx(0.5, rel=1e-12)
    # twice what it measured, the same bound holds
    assert check_cli(run, "--bounds", tightened(tmp_path, 2 * measured))[0] == 0


def test_junit_xml_has_one_case_per_check_and_a_failure_for_the_exceeded_one(check_json, runs, tmp_path):
    run = runs["pendulum_acceleration_RK45_rtol1e-04.mcap"]
    out = tmp_path / "check.xml"
    bounds = tightened(tmp_path, pendulum_position_residual_max(run) / 2)
    code, report = check_json(runs.values(), bounds, "--junit-xml", out)
    assert code == 1
    suite = ET.parse(out).getroot().find("testsuite")
    cases = suite.findall("testcase")
    assert int(suite.get("tests")) == len(cases) == report["checks"]
    assert int(suite.get("failures")) == 1
    failed = [case for case in cases if case.find("failure") is not None]
    assert [(case.get("classname"), case.get("name")) for case in failed] == \
        [(run.name, "bound[1] position_residual max")]
    assert "position_residual: max |r|" in failed[0].find("failure").get("message")
    assert not list(tmp_path.glob(".check.xml.*"))  # no temporary left behind


MALFORMED = {
    "unknown key": ('model = "pendulum"\nresidual = "position_residual"\nmaxx = "1e-3"',
                    "bound[1]: unknown key 'maxx'"),
    "bad expression": ('model = "pendulum"\nresidual = "position_residual"\nmax = "50 * "', "bound[1].max"),
    "code in an expression": ('model = "pendulum"\nresidual = "position_residual"\n'
                              "max = \"__import__('os').system('touch pwned')\"", "bound[1].max"),
    "attribute access": ('model = "pendulum"\nresidual = "position_residual"\nmax = "rtol.__class__"', "bound[1].max"),
    "unknown name": ('model = "pendulum"\nresidual = "position_residual"\nmax = "50 * tol"', "bound[1].max"),
    "a residual no recording has": ('model = "pendulum"\nresidual = "positon_residual"\nmax = "1"',
                                    "bound[1].residual"),
    "a negative limit": ('model = "pendulum"\nresidual = "position_residual"\nmax = -1.0', "bound[1].max"),
    "a growth limit as text": ('model = "pendulum"\nresidual = "*"\ngrowth_max = "1.2"', "bound[1].growth_max"),
    "no model": ('residual = "position_residual"\nmax = "1"', "bound[1]: no 'model'"),
    "no limit": ('model = "pendulum"\nresidual = "position_residual"', "bound[1]: no limit"),
    "growth of the reaction error": ('model = "pendulum"\nresidual = "reaction_error"\ngrowth_max = 1.0',
                                     "bound[1].growth_max"),
    "growth of a reference error": ('model = "pendulum"\nresidual = "tension_error"\ngrowth_max = 1.0',
                                    "bound[1].growth_max: 'tension_error' is a reference error"),
}


def malformed(tmp_path: Path, case: str) -> tuple[Path, str]:
    """A bounds file whose second bound is MALFORMED[case], and what its error must start with."""
    body, named = MALFORMED[case]
    bounds = tmp_path / "bounds.toml"
    bounds.write_text(f'[[bound]]\nmodel = "vehicle"\nresidual = "*"\nmax = "10 * rtol"\n\n[[bound]]\n{body}\n')
    return bounds, f"analyze: error: {bounds}: {named.replace('[1]', '[2]')}"


@pytest.mark.parametrize("case", MALFORMED)
def test_a_malformed_bounds_file_is_one_line_naming_the_file_and_key_exit_2(check_cli, runs, tmp_path, case,
                                                                           monkeypatch):
    monkeypatch.chdir(tmp_path)  # where the expression trying to run code would leave its file
    bounds, message = malformed(tmp_path, case)
    out = tmp_path / "check.xml"
    code, stdout, stderr = check_cli(runs["pendulum_acceleration_RK45_rtol1e-04.mcap"], "--bounds", bounds,
                                     "--junit-xml", out)
    assert code == 2 and len(stderr.splitlines()) == 1 and stderr.startswith(message), stderr
    assert stdout == "" and not out.exists() and not (tmp_path / "pwned").exists()


def test_a_malformed_bounds_file_in_a_fresh_process_is_exit_2_without_traceback(cli, runs, tmp_path):
    bounds, message = malformed(tmp_path, "code in an expression")
    result = cli("analyze", "check", str(runs["pendulum_acceleration_RK45_rtol1e-04.mcap"]), "--bounds", str(bounds),
                 cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.startswith(message) and len(result.stderr.splitlines()) == 1
    assert result.stdout == "" and not (tmp_path / "pwned").exists()


@pytest.mark.parametrize("text, named", [
    ("[[bound]\nmodel = 1", "not valid TOML"),
    ('[bounds]\nmodel = "pendulum"', "unknown key 'bounds'"),
    ("# nothing", "no [[bound]] tables"),
])
def test_a_bounds_file_that_is_no_list_of_bounds_is_exit_2(check_cli, runs, tmp_path, text, named):
    bounds = tmp_path / "bounds.toml"
    bounds.write_text(text)
    code, _, stderr = check_cli(runs["pendulum_acceleration_RK45_rtol1e-04.mcap"], "--bounds", bounds)
    assert code == 2 and stderr.startswith(f"analyze: error: {bounds}: {named}") and len(stderr.splitlines()) == 1


def test_missing_inputs_and_an_unwritable_junit_path_are_exit_2(check_cli, runs, tmp_path):
    run = runs["pendulum_acceleration_RK45_rtol1e-04.mcap"]
    code, _, err = check_cli(run, "--bounds", tmp_path / "none.toml")
    assert code == 2 and "none.toml: cannot read" in err
    code, _, err = check_cli(tmp_path / "no-such-folder", "--bounds", SHIPPED)
    assert code == 2 and "no-such-folder: no such file or folder" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = check_cli(empty, "--bounds", SHIPPED)
    assert code == 2 and "no recordings in" in err
    code, _, err = check_cli(run, "--bounds", SHIPPED, "--junit-xml", tmp_path / "no" / "x.xml")
    assert code == 2 and "x.xml: cannot write the JUnit XML" in err


def test_a_run_that_failed_fails_its_bounds_unless_it_is_expected_to(check_json, runs, tmp_path):
    naive, ok = runs["pendulum_velocity-naive_RK45_rtol1e-03.mcap"], runs["pendulum_acceleration_RK45_rtol1e-04.mcap"]
    bounds = tmp_path / "bounds.toml"
    bounds.write_text('[[bound]]\nmodel = "pendulum"\nresidual = "*"\nmax = "1"\n\n'
                      '[[bound]]\nmodel = "pendulum"\nformulation = "acceleration"\nexpect = "failed"\n')
    code, report = check_json([naive, ok], bounds)
    failing = {(Path(r["file"]).name, r["bound"][-8:], r["quantity"]) for r in report["results"] if not r["holds"]}
    # the failed run fails bound[1] on its status (with its reason); the run that finished fails bound[2]
    assert code == 1 and failing == {(naive.name, "bound[1]", "status"), (ok.name, "bound[2]", "status")}
    status = next(r for r in report["results"] if r["file"] == str(naive))
    assert status["measured"].startswith("failed: velocity-naive:") and "singular" in status["measured"]


def test_selectors_pick_the_runs_by_method_rtol_and_options(check_json, runs, tmp_path):
    bounds = tmp_path / "bounds.toml"
    bounds.write_text('[[bound]]\nmodel = "*"\nmethod = "IDA"\nresidual = "*"\nmax = "1"\n\n'
                      '[[bound]]\nmodel = "pendulum"\nrtol = [1e-5, 1e-3]\nresidual = "*"\nmax = "1"\n\n'
                      '[[bound]]\nmodel = "*"\noptions = { on_singular = "lstsq" }\nresidual = "*"\nmax = "1"\n'
                      "may_match_nothing = true\n")  # none of the runs has it
    code, report = check_json(runs.values(), bounds)
    picked = {(r["bound"][-8:], Path(r["file"]).name) for r in report["results"]}
    assert picked == {("bound[1]", "pendulum_velocity_IDA_rtol1e-04.mcap"),
                      ("bound[1]", "vehicle_velocity_IDA_rtol1e-04.mcap"),
                      ("bound[2]", "pendulum_projection_RK45_rtol1e-03.mcap"),
                      ("bound[2]", "pendulum_velocity-naive_RK45_rtol1e-03.mcap"),
                      ("bound[2]", "pendulum_baumgarte_RK45_rtol1e-05.mcap")}
    # "*": every residual of the run, once per limit
    vehicle = [r["residual"] for r in report["results"] if r["file"].endswith("vehicle_velocity_IDA_rtol1e-04.mcap")]
    assert sorted(vehicle) == ["front_axle_residual", "rear_axle_residual"]


def test_reaction_error_and_growth_limits(runs):
    path = runs["pendulum_acceleration_RK45_rtol1e-04.mcap"]
    rec = analyze.load(path)
    prm, data = rec.parameters, rec.data
    exact = exact_pendulum(data["t"].to_numpy(), prm["length"], prm["mass"], prm["g"], prm["v0"])["R"]
    reaction_error = float(np.max(np.abs(data["R"].to_numpy() - exact)))
    x, y = data["x"].to_numpy(), data["y"].to_numpy()
    p = analyze.growth_law(data["t"], x**2 + y**2 - prm["length"] ** 2).p
    holding = analyze.assert_bounds(rec, {"reaction_error": 2 * reaction_error,
                                          "position_residual": {"growth_max": p + 0.1, "growth_min": p - 0.1}})
    assert [(c.residual, c.quantity, c.holds) for c in holding] == [
        ("reaction_error", "max", True), ("position_residual", "growth_max", True),
        ("position_residual", "growth_min", True)]
    assert holding[0].measured == pytest.approx(reaction_error, rel=1e-12)
    assert holding[1].margin == pytest.approx(0.1, abs=1e-9) and holding[2].margin == pytest.approx(0.1, abs=1e-9)
    with pytest.raises(AssertionError, match=r"position_residual: growth exponent p \S+ > "):
        analyze.assert_bounds(rec, {"position_residual": {"growth_max": p - 0.1}})
    with pytest.raises(AssertionError, match="reaction_error: max"):
        analyze.assert_bounds(rec, {"reaction_error": reaction_error / 2})


def test_a_reference_error_is_bounded_by_its_name_and_by_the_former_key(runs):
    # the description names the pendulum's comparison "tension_error"; "reaction_error", the key
    # before references were generic, still bounds it (docs/bounds.md)
    rec = analyze.load(runs["pendulum_acceleration_RK45_rtol1e-04.mcap"])
    prm, data = rec.parameters, rec.data
    exact = exact_pendulum(data["t"].to_numpy(), prm["length"], prm["mass"], prm["g"], prm["v0"])["R"]
    error = np.abs(data["R"].to_numpy() - exact)
    by_name = analyze.assert_bounds(rec, {"tension_error": {"max": 2 * error.max(), "final": 2 * error[-1]}})
    former = analyze.assert_bounds(rec, {"reaction_error": {"max": 2 * error.max(), "final": 2 * error[-1]}})
    assert [(c.residual, c.quantity) for c in by_name] == [("tension_error", "max"), ("tension_error", "final")]
    assert [(c.residual, c.quantity) for c in former] == [("reaction_error", "max"), ("reaction_error", "final")]
    assert [c.measured for c in by_name] == [c.measured for c in former] == pytest.approx([error.max(), error[-1]],
                                                                                         rel=1e-12)
    with pytest.raises(AssertionError, match="tension_error: max"):
        analyze.assert_bounds(rec, {"tension_error": error.max() / 2})


def test_final_limits_read_the_last_sample(runs):
    path = runs["pendulum_acceleration_RK45_rtol1e-04.mcap"]
    rec = analyze.load(path)
    last = rec.data.iloc[-1]
    final = abs(last["x"] ** 2 + last["y"] ** 2 - rec.parameters["length"] ** 2)
    (check,) = analyze.assert_bounds(path, {"position_residual": {"final": 1.5 * final}})
    assert check.measured == pytest.approx(final, rel=1e-12) and check.margin == pytest.approx(1.5, rel=1e-12)
    with pytest.raises(AssertionError, match=r"position_residual: \|r\| at the end"):
        analyze.assert_bounds(path, {"position_residual": {"final": final / 1.5}})


def test_assert_bounds_takes_expressions_of_the_run_tolerances(runs):
    path = runs["pendulum_acceleration_RK45_rtol1e-04.mcap"]
    measured, rtol = pendulum_position_residual_max(path), 1e-4
    checks = analyze.assert_bounds(path, {"position_residual": f"{2 * measured / rtol!r} * rtol"})
    assert len(checks) == 1 and checks[0].limit == pytest.approx(2 * measured) and checks[0].holds
    with pytest.raises(AssertionError) as failure:
        analyze.assert_bounds(path, {"position_residual": f"{measured / rtol / 2!r} * rtol", "velocity_residual": 1.0})
    assert str(failure.value).splitlines() == [
        f"{path.name}: position_residual: max |r| {measured:.3g} > {measured / rtol / 2!r} * rtol = {measured / 2:.3g} "
        "(assert_bounds: bound[1].max)"]
    with pytest.raises(analyze.BoundsError, match="'no_such_residual'"):
        analyze.assert_bounds(path, {"no_such_residual": 1.0})
    with pytest.raises(analyze.BoundsError, match=r"bound\[1\]\.max"):
        analyze.assert_bounds(path, {"position_residual": "open('x')"})


def test_quarter_limits_read_the_runs_quarters(runs):
    """bounded / grows as the quarters' maxima say, computed here from the states."""
    path = runs["pendulum_acceleration_RK45_rtol1e-04.mcap"]
    rec = analyze.load(path)
    t = rec.data["t"].to_numpy()
    r = np.abs(rec.data["x"].to_numpy() ** 2 + rec.data["y"].to_numpy() ** 2 - rec.parameters["length"] ** 2)
    quarters = [np.max(r[(t >= i * t[-1] / 4) & (t <= (i + 1) * t[-1] / 4)]) for i in range(4)]
    growth = quarters[3] / quarters[0]
    later = max(quarters[1:]) / quarters[0]
    checks = analyze.assert_bounds(rec, {"position_residual": {"quarter_growth_min": growth / 1.01,
                                                               "quarter_growth_max": later * 1.01,
                                                               "last_quarter_min": quarters[3] * 0.99}})
    assert [c.measured for c in checks] == pytest.approx([later, growth, quarters[3]], rel=1e-12)
    assert math.isclose(checks[0].margin, 1.01, rel_tol=1e-12)
    with pytest.raises(AssertionError, match="in the last quarter / in the first"):
        analyze.assert_bounds(rec, {"position_residual": {"quarter_growth_min": growth * 1.01}})
