"""Reliability, third round (issue 26): planted code, files replaced, names that collide,
control characters, formulas too deep to evaluate, bounds that match nothing, and the
Python API's rough edges. Each test failed on the code before the fix it names."""

import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_any_model import DESCRIPTION, RUN, crafted, dumbbell, write

from simulate.models import loader

ROOT = Path(__file__).resolve().parents[1]
MODEL_TEXT = (ROOT / "simulate/models/pendulum.py").read_text().replace('"pendulum"', '"my-pendulum"')


def python(code: str, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env=os.environ | {"PYTHONPATH": str(ROOT)} | env)


# -- 3: planted code from the cache ------------------------------------------------------------


def _plant(generated: Path, marker: Path) -> None:
    """Replace a generated module by one that leaves ``marker`` when it is imported."""
    generated.write_text(f"open({str(marker)!r}, 'w').close()\n" + generated.read_text())


LOAD = "from simulate.models import loader; print(loader.load({path!r}).name)"


def test_a_cache_folder_others_may_write_is_not_used(tmp_path):
    model, marker, cache = tmp_path / "model.py", tmp_path / "planted-code-ran", tmp_path / "shared"
    model.write_text(MODEL_TEXT)
    first = python(LOAD.format(path=str(model)), DRIFTLAB_CACHE=str(cache))
    assert first.returncode == 0, first.stderr
    assert stat.S_IMODE(cache.stat().st_mode) == 0o700 and stat.S_IMODE((cache / "models").stat().st_mode) == 0o700
    (generated,) = (cache / "models").glob("model_*.py")
    _plant(generated, marker)
    for folder in (cache, cache / "models"):
        folder.chmod(0o777)  # as a fallback folder under /tmp that someone else made
    second = python(LOAD.format(path=str(model)), DRIFTLAB_CACHE=str(cache))
    assert second.returncode == 0 and second.stdout.strip() == "my-pendulum", second.stderr
    assert not marker.exists(), "a module from a folder that others may write was imported"


@pytest.mark.skipif(os.getuid() != 0, reason="giving a folder to another user takes root")
def test_a_cache_folder_of_another_user_is_not_used(tmp_path):
    model, marker, fake_tmp = tmp_path / "model.py", tmp_path / "planted-code-ran", tmp_path / "tmp"
    model.write_text(MODEL_TEXT)
    fallback = fake_tmp / f"driftlab-{os.getuid()}"  # the predictable fallback's name
    blocked = tmp_path / "a-file"
    blocked.write_text("")  # the home cache cannot be made: the fallback is tried
    env = {"DRIFTLAB_CACHE": str(blocked / "cache"), "TMPDIR": str(fake_tmp)}
    fake_tmp.mkdir()
    assert python(LOAD.format(path=str(model)), **env).returncode == 0
    (generated,) = (fallback / "models").glob("model_*.py")
    _plant(generated, marker)
    for path in (fallback, fallback / "models", generated):
        os.chown(path, 65534, 65534)  # nobody's, as if planted before the user's first run
    where = "; used = loader.cache_dir(); print(used, used.stat().st_uid, oct(used.parent.stat().st_mode & 0o777))"
    second = python(LOAD.format(path=str(model)) + where, **env)
    assert second.returncode == 0, second.stderr
    assert not marker.exists(), "a module from another user's folder was imported"
    used, owner, mode = second.stdout.split()[-3:]
    assert Path(used).parent != fallback and int(owner) == os.getuid() and mode == "0o700"


def test_built_in_models_are_never_imported_from_the_cache(tmp_path):
    code = ("import sys; from simulate.models import MODELS, loader;"
            "print(sys.modules[MODELS['pendulum'].mass_matrix.__module__].__file__)")
    done = python(code, DRIFTLAB_CACHE=str(tmp_path))
    assert done.returncode == 0, done.stderr
    assert not list(tmp_path.rglob("pendulum_*.py"))
    assert not Path(done.stdout.strip()).is_relative_to(tmp_path)


def test_a_kernel_file_put_in_anothers_place_is_not_loaded(tmp_path):
    """Each kernel's file is checked against a hash of its own name's key and its code: the
    machine code of another kernel (valid in itself) under a kernel's name is compiled afresh."""
    pytest.importorskip("llvmlite")
    script = ("from simulate import compiled_ir; from simulate.models import MODELS;"
              "compiled_ir.rhs_address(MODELS['pendulum'], {formulation!r});"
              "print(compiled_ir._kernels[('pendulum', {formulation!r})].from_cache)")
    cache = tmp_path / "cache"
    for formulation in ("baumgarte", "acceleration"):
        done = python(script.format(formulation=formulation), DRIFTLAB_CACHE=str(cache))
        assert done.stdout.strip() == "False", done.stderr
    first, second = sorted((cache / "kernels").glob("*.o"), key=lambda path: path.stat().st_mtime)
    first.write_bytes(second.read_bytes())
    assert python(script.format(formulation="baumgarte"), DRIFTLAB_CACHE=str(cache)).stdout.strip() == "False"
    assert python(script.format(formulation="baumgarte"), DRIFTLAB_CACHE=str(cache)).stdout.strip() == "True"
    (cache / "kernels").chmod(0o777)
    (tmp_path / "tmp").mkdir()  # the fallback, new
    bypassed = python(script.format(formulation="baumgarte"), DRIFTLAB_CACHE=str(cache), TMPDIR=str(tmp_path / "tmp"))
    assert bypassed.stdout.strip() == "False"


# -- 1: --junit-xml never replaces what is not its own --------------------------------------------


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> Path:
    """A folder with two short pendulum runs."""
    from simulate import Run, record

    folder = tmp_path_factory.mktemp("recordings")
    for formulation in ("baumgarte", "projection"):
        outcome = record(Run(model="pendulum", formulation=formulation, duration=0.5, backend="scipy"),
                         folder / f"p-{formulation}.mcap")
        assert outcome.status == "ok"
    return folder


def analyze_main(capsys, *argv) -> tuple[int, str, str]:
    from analyze import cli

    try:
        code = cli.main([str(arg) for arg in argv])
    except SystemExit as stop:
        code = stop.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


BOUNDS = '[[bound]]\nmodel = "pendulum"\nresidual = "*"\nmax = "1"\n'


@pytest.fixture
def bounds(tmp_path) -> Path:
    path = tmp_path / "b.toml"
    path.write_text(BOUNDS)
    return path


def test_junit_xml_refuses_to_replace_a_recording_or_any_file_not_its_own(recordings, bounds, tmp_path, capsys):
    victim = tmp_path / "a.mcap"
    victim.write_bytes((recordings / "p-baumgarte.mcap").read_bytes())
    before = victim.read_bytes()
    code, out, err = analyze_main(capsys, "check", recordings, "--bounds", bounds, "--junit-xml", victim)
    assert code == 2 and err.startswith(f"analyze: error: {victim}: exists and is not a JUnit file") and out == ""
    assert victim.read_bytes() == before
    # a JUnit file it wrote itself is replaced
    junit = tmp_path / "check.xml"
    assert analyze_main(capsys, "check", recordings, "--bounds", bounds, "--junit-xml", junit)[0] == 0
    first = junit.read_bytes()
    assert analyze_main(capsys, "check", recordings, "--bounds", bounds, "--junit-xml", junit)[0] == 0
    assert junit.read_bytes() == first and first.startswith(b"<?xml")


def test_junit_xml_to_stdout_a_fifo_or_a_device_is_written_as_a_stream(recordings, bounds, tmp_path, capsys):
    import threading
    import xml.etree.ElementTree as ET

    code, out, err = analyze_main(capsys, "check", recordings, "--bounds", bounds, "--junit-xml", "-")
    cases = ET.fromstring(out).find("testsuite").findall("testcase")
    assert code == 0 and {case.get("classname") for case in cases} == {"p-baumgarte.mcap", "p-projection.mcap"}
    assert "all hold" in err  # the table goes to stderr, the XML alone to stdout
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    received = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_bytes()))
    reader.start()
    assert analyze_main(capsys, "check", recordings, "--bounds", bounds, "--junit-xml", fifo)[0] == 0
    reader.join(10)
    assert stat.S_ISFIFO(fifo.stat().st_mode) and ET.fromstring(received[0]).find("testsuite") is not None
    assert analyze_main(capsys, "check", recordings, "--bounds", bounds, "--junit-xml", "/dev/null")[0] == 0
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


# -- 2: two models of one name in a study or a sweep ---------------------------------------------


def simulate_main(capsys, *argv) -> tuple[int, str, str]:
    from simulate import cli

    try:
        code = cli.main([str(arg) for arg in argv])
    except SystemExit as stop:
        code = stop.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_two_models_of_one_name_in_a_study_or_a_sweep_are_refused_naming_both(tmp_path, capsys):
    fake = tmp_path / "fake_knife.py"
    fake.write_text((ROOT / "simulate/models/knife_edge.py").read_text())  # still named knife-edge
    code, _, err = simulate_main(capsys, "study", "--models", f"knife-edge,{fake}", "--out", tmp_path / "study")
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "two models named 'knife-edge'" in err and str(fake) in err and "knife-edge and" in err
    assert not (tmp_path / "study").exists()
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('[sweep]\nmodels = ["knife-edge", "fake_knife.py"]\nrtol = [1e-4, 1e-6]\n')
    code, _, err = simulate_main(capsys, "sweep", sweep, "--out", tmp_path / "swept")
    assert code == 2 and "two models named 'knife-edge'" in err and "fake_knife.py" in err, err
    assert not (tmp_path / "swept").exists()


# -- 4: control characters never reach a terminal or the XML raw ----------------------------------

HOSTILE = "\x1b]0;pwned\x07\x1b[2J\u202e"  # a new window title, a cleared screen, right-to-left


def test_control_characters_are_escaped_in_tables_messages_and_junit_xml(tmp_path, capsys):
    import xml.etree.ElementTree as ET

    folder = tmp_path / "in"
    folder.mkdir()
    failed = RUN | {"status": "failed", "reason": f"step size underflow{HOSTILE}", "formulation": f"exact{HOSTILE}"}
    write(folder / f"run{HOSTILE}.mcap", dumbbell(np.linspace(0, 4, 41), 1e-6), run=failed)
    (folder / f"bad{HOSTILE}.mcap").write_bytes(b"not a recording")
    code, out, err = analyze_main(capsys, "summary", folder)
    assert code == 4 and "pwned" in out and "pwned" in err
    bounds = tmp_path / "b.toml"
    bounds.write_text('[[bound]]\nmodel = "dumbbell"\nresidual = "*"\nmax = "1e-30"\n')
    junit = tmp_path / "check.xml"
    code, check_out, check_err = analyze_main(capsys, "check", folder / f"run{HOSTILE}.mcap", "--bounds", bounds,
                                              "--junit-xml", junit)
    assert code == 1 and "EXCEEDED" in check_out
    for text in (out, err, check_out, check_err):
        assert not any(ord(c) < 32 and c != "\n" or 0x7f <= ord(c) < 0xa0 or c == "\u202e" for c in text), text
    assert "\\x1b]0;pwned\\x07" in out  # shown, escaped
    suite = ET.parse(junit).getroot().find("testsuite")  # well-formed
    assert all("\\x1b" in case.get("classname") for case in suite.findall("testcase"))


# -- 14 (and issue 25's item 4): a bound that selects no recording ---------------------------------


@pytest.mark.parametrize("model", ["pendulm", "pend*"])
def test_a_bound_that_selects_no_recording_is_an_error_naming_it(model, recordings, tmp_path, capsys):
    bounds = tmp_path / "b.toml"
    bounds.write_text(BOUNDS + f'\n[[bound]]\nmodel = "{model}"\nresidual = "*"\nmax = "1"\n')
    code, out, err = analyze_main(capsys, "check", recordings, "--bounds", bounds)
    assert code == 2 and out == "" and len(err.splitlines()) == 1, err
    assert err.startswith(f"analyze: error: {bounds}: bound[2]: selects no recording (model = '{model}'")
    assert "models: pendulum" in err
    bounds.write_text(bounds.read_text() + "may_match_nothing = true\n")
    code, out, err = analyze_main(capsys, "check", recordings, "--bounds", bounds)
    assert code == 0 and "all hold" in out, err


def pytest_in(folder: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "analyze.pytest_plugin", "-p", "no:cacheprovider",
                           "-o", "addopts=", *map(str, args)], capture_output=True, text=True, cwd=folder, env=env,
                          timeout=300)


def test_under_the_plugin_a_bound_that_selects_nothing_is_a_failing_item(recordings, tmp_path):
    bounds = tmp_path / "b.toml"
    bounds.write_text(BOUNDS + '\n[[bound]]\nmodel = "pendulm"\nresidual = "*"\nmax = "1"\n')
    result = pytest_in(tmp_path, "--driftlab-bounds", bounds, "--driftlab-recordings", recordings, "-q")
    assert result.returncode == 1, result.stdout + result.stderr
    assert "1 failed, 2 passed" in result.stdout and "bound[2]: selects no recording (model = 'pendulm'" in result.stdout
    missing = pytest_in(tmp_path, "--driftlab-bounds", bounds)
    assert missing.returncode == 4 and "--driftlab-bounds needs --driftlab-recordings" in missing.stderr
