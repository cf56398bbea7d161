"""The command line as a user meets it: defaults that reproduce the source, and bad
input refused with one line, exit code 2, and nothing written or lost."""

import pytest

import analyze
from simulate.errors import UsageError
from simulate.formulations import FORMULATIONS
from simulate.models import MODELS
from simulate.run import Run, check

BAD_INPUT = [
    (["pendulum", "--length", "0"], "length"),
    (["pendulum", "--length", "-1"], "length"),
    (["pendulum", "--mass", "-2"], "mass"),
    (["vehicle", "--wheelbase", "0"], "wheelbase"),
    (["vehicle", "--mass", "0"], "mass"),
    (["pendulum", "--g", "nan"], "nan"),
    (["pendulum", "--v0", "inf"], "inf"),
    (["pendulum", "--length", "abc"], "abc"),
    (["pendulum", "--duration", "-1"], "duration"),
    (["vehicle", "--duration", "0"], "duration"),
    (["pendulum", "--rtol", "0"], "rtol"),
    (["pendulum", "--rtol", "-1e-6"], "rtol"),
    (["pendulum", "--atol", "nan"], "atol"),
    (["pendulum", "--sample-dt", "0"], "sample_dt"),
    (["pendulum", "--formulation", "magic"], "magic"),
    (["vehicle", "--method", "Euler"], "Euler"),
    (["pendulum", "--x0", "0.5"], "position_residual"),  # off the circle
    (["pendulum", "--vy0", "0.3"], "velocity_residual"),  # radial velocity
    (["vehicle", "--vx0", "1.0"], "axle"),  # skidding sideways from the start
    (["pendulum", "--bogus", "1"], "--bogus"),
]


@pytest.mark.parametrize("args, named", BAD_INPUT, ids=[" ".join(a) for a, _ in BAD_INPUT])
def test_bad_input_is_refused_with_one_line(args, named, cli, tmp_path):
    out = tmp_path / "run.mcap"
    result = cli("simulate", *args, "--out", str(out))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert named in result.stderr and "Traceback" not in result.stderr
    assert list(tmp_path.iterdir()) == []  # no output, no temporary file


def test_existing_recording_is_untouched_by_a_refused_run(cli, tmp_path):
    out = tmp_path / "run.mcap"
    assert cli("simulate", "pendulum", "--duration", "1", "--out", str(out)).returncode == 0
    before = out.read_bytes()
    result = cli("simulate", "pendulum", "--length", "-1", "--out", str(out))
    assert result.returncode == 2
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


@pytest.mark.parametrize("where", ["file-as-folder", "directory"])
def test_unwritable_output_path_is_refused(where, cli, tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("not a folder")
    out = blocker / "run.mcap" if where == "file-as-folder" else tmp_path
    result = cli("simulate", "pendulum", "--out", str(out))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert str(out) in result.stderr
    assert blocker.read_text() == "not a folder"


def test_defaults_reproduce_the_source_runs(cli, tmp_path):
    result = cli("simulate", "pendulum", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    pendulum = analyze.load(tmp_path / "recordings" / "pendulum_acceleration_RK45_rtol1e-03.mcap")
    assert pendulum.metadata["rtol"] == "0.001" and pendulum.metadata["atol"] == "1e-06"
    assert pendulum.parameters == {"length": 1.0, "mass": 1.0, "g": 9.81, "v0": 1.0}
    assert pendulum.data["t"].iloc[-1] == 10.0
    out = tmp_path / "car.mcap"
    assert cli("simulate", "vehicle", "--out", str(out)).returncode == 0
    vehicle = analyze.load(out)
    assert vehicle.metadata["rtol"] == "1e-05" and vehicle.metadata["atol"] == "1e-08"
    assert vehicle.data["t"].iloc[-1] == 120.0
    assert vehicle.parameters["drag"] == 0.1 and vehicle.parameters["steer_amplitude"] == 0.2


def test_options_reach_the_run(cli, tmp_path):
    out = tmp_path / "run.mcap"
    result = cli("simulate", "pendulum", "--length", "2", "--mass", "3", "--g", "1.62", "--x0", "2", "--y0", "0",
                 "--vx0", "0", "--vy0", "1", "--method", "DOP853", "--rtol", "1e-8", "--atol", "1e-10",
                 "--duration", "2", "--sample-dt", "0.5", "--out", str(out))
    assert result.returncode == 0, result.stderr
    rec = analyze.load(out)
    assert rec.parameters["length"] == 2.0 and rec.parameters["g"] == 1.62
    assert rec.metadata["method"] == "DOP853" and rec.metadata["sample_dt"] == "0.5"
    assert list(rec.data["t"]) == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert rec.data["x"].iloc[0] == 2.0 and rec.data["vy"].iloc[0] == 1.0


def test_help_names_the_corrected_vehicle_tolerance(cli):
    result = cli("simulate", "vehicle", "--help")
    assert result.returncode == 0 and "10^(8)" in result.stdout and "1e-8" in result.stdout


def test_analyze_refuses_what_is_not_a_recording(cli, tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"definitely not an mcap file")
    for path in (junk, tmp_path / "missing.mcap"):
        result = cli("analyze", "summary", str(path))
        assert result.returncode == 2 and str(path) in result.stderr and "Traceback" not in result.stderr


def test_study_records_every_formulation_and_goes_on_after_failures(cli, tmp_path, monkeypatch):
    from simulate import cli as simulate_cli
    from simulate import study

    monkeypatch.setattr(study, "RTOL_LADDER", (1e-4, 1e-6))
    monkeypatch.setattr(study, "HORIZONS", {"pendulum": 5.0, "vehicle": 5.0})
    assert simulate_cli.main(["study", "--models", "pendulum,vehicle", "--out", str(tmp_path)]) == 0  # the source's two
    table = analyze.summarize(analyze.load_all([tmp_path]))
    pendulum = table[table.model == "pendulum"]
    assert set(pendulum.formulation) == {"acceleration", "velocity-naive", "velocity", "baumgarte", "projection",
                                         "ggl", "rattle"}
    assert set(table[table.model == "vehicle"].formulation) == {"acceleration", "velocity-naive", "velocity",
                                                                "baumgarte", "projection", "lagrange-dalembert"}
    failed = table[table.status == "failed"]
    assert set(failed.formulation) == {"velocity-naive"} and len(failed) == 2  # one diagnosis per model
    # per model: each adaptive formulation and the lstsq variant at both tolerances, the diagnosis
    # once, the fixed-step formulation once
    assert len(pendulum) == 6 * 2 + 1 + 1 and len(table) - len(pendulum) == 5 * 2 + 1 + 1


def _refused(model: str, formulation: str) -> bool:
    """Whether a run refuses the formulation for the model (the truth the help must match)."""
    try:
        check(Run(model=model, formulation=formulation))
    except UsageError:
        return True
    return False


@pytest.mark.parametrize("model", sorted(MODELS))
def test_help_lists_only_the_formulations_and_options_that_apply(model, cli, monkeypatch):
    monkeypatch.setenv("COLUMNS", "10000")  # one line per option: nothing wrapped at a hyphen
    result = cli("simulate", model, "--help")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    (formulation_help,) = [line for line in lines if line.strip().startswith("--formulation NAME")]
    applying = {name for name in FORMULATIONS if not _refused(model, name)}  # what a run accepts
    assert applying and applying >= {"acceleration"}
    for name in FORMULATIONS:
        assert (f" {name}: " in formulation_help or f"; {name}: " in formulation_help) == (name in applying), name
    refused = set(FORMULATIONS) - applying
    assert not any(name in line for name in refused for line in lines if "--method" in line or "--formulation" in line)
    shown = {line.split()[0][2:].replace("-", "_") for line in lines if line.strip().startswith("--")}
    for name, cls in FORMULATIONS.items():
        for option in cls.options:
            expected = any(option in other.options for n, other in FORMULATIONS.items() if n in applying)
            assert (option.name in shown) == expected, (name, option.name)


def test_the_vehicle_help_no_longer_offers_ggl(cli, monkeypatch):
    monkeypatch.setenv("COLUMNS", "10000")
    assert _refused("vehicle", "ggl") and not _refused("pendulum", "ggl")
    assert "ggl" not in cli("simulate", "vehicle", "--help").stdout
    assert "ggl:" in cli("simulate", "pendulum", "--help").stdout
