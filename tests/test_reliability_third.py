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
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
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


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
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
    script = ("from simulate.kernels import llvm; from simulate.models import MODELS;"
              "llvm.rhs_address(MODELS['pendulum'], {formulation!r});"
              "print(llvm._kernels[('pendulum', {formulation!r})].from_cache)")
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


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_under_the_plugin_a_bound_that_selects_nothing_is_a_failing_item(recordings, tmp_path):
    bounds = tmp_path / "b.toml"
    bounds.write_text(BOUNDS + '\n[[bound]]\nmodel = "pendulm"\nresidual = "*"\nmax = "1"\n')
    result = pytest_in(tmp_path, "--driftlab-bounds", bounds, "--driftlab-recordings", recordings, "-q")
    assert result.returncode == 1, result.stdout + result.stderr
    assert "1 failed, 2 passed" in result.stdout and "bound[2]: selects no recording (model = 'pendulm'" in result.stdout
    missing = pytest_in(tmp_path, "--driftlab-bounds", bounds)
    assert missing.returncode == 4 and "--driftlab-bounds needs --driftlab-recordings" in missing.stderr


# -- 5: formulas nested deep, long or with huge numbers ------------------------------------------

SHAPES = {
    "nested minus": lambda n: "-" * n + "x1",
    "minus in parentheses": lambda n: "-(" * n + "x1" + ")" * n,
    "power tower": lambda n: "**".join(["x1"] * n),
    "flat sum": lambda n: " + ".join(["x1"] * n),
    "nested calls": lambda n: "sin(" * n + "x1" + ")" * n,
    "integer": lambda n: "1" * n + " * x1",
}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=st.sampled_from(sorted(SHAPES)), n=st.integers(1, 6000))
def test_any_nesting_or_size_of_formula_evaluates_or_is_one_clear_error(shape, n):
    from analyze.expressions import ExpressionError, parse

    text = SHAPES[shape](n)
    try:
        values = parse(text).evaluate({"x1": np.linspace(0.5, 1.5, 4)}, 4)
    except ExpressionError as error:
        message = str(error)
        assert len(message) < 300 and "\n" not in message, message
    else:
        assert values.shape == (4,)


HUGE_INTEGER = "1" + "0" * 400
DEEP = {"rod_residual": "-" * 1000 + "((x2 - x1)**2 + (y2 - y1)**2 - L**2)",
        "tower": "**".join(["x1"] * 1000), "sum": " + ".join(["x1"] * 1000)}


def test_a_recording_whose_formula_is_too_large_is_skipped_and_deep_ones_are_measured(tmp_path, capsys):
    folder = tmp_path / "in"
    folder.mkdir()
    t = np.linspace(0, 4, 41)
    write(folder / "good.mcap", dumbbell(t, 1e-6), run=RUN)
    write(folder / "huge.mcap", dumbbell(t, 1e-6), run=RUN,
          description=crafted(lambda d: d["residuals"][0].update(expression=f"{HUGE_INTEGER} * x1")))

    def deep(d):
        d["residuals"][0].update(expression=DEEP["rod_residual"])
        d["extras"][0].update(expression=DEEP["sum"])
        d["geometry"]["points"]["centre"] = [DEEP["tower"], DEEP["sum"]]
    write(folder / "deep.mcap", dumbbell(t, 1e-6), run=RUN, description=crafted(deep))
    code, out, err = analyze_main(capsys, "report", folder, "--out", tmp_path / "report")
    assert code == 4 and "huge.mcap" in err and "integer of 401 digits" in err and len(err.splitlines()) == 1, err
    assert (tmp_path / "report/report.html").exists()
    code, out, err = analyze_main(capsys, "summary", folder / "deep.mcap", "--json")
    import json
    (entry,) = json.loads(out)
    assert code == 0 and entry["residuals"]["rod_residual"]["max"] > 0
    code, out, err = analyze_main(capsys, "replay", folder / "deep.mcap", "--rrd", tmp_path / "deep.rrd")
    assert code == 0, err
    bounds = tmp_path / "b.toml"
    bounds.write_text(f'[[bound]]\nmodel = "dumbbell"\nresidual = "*"\nmax = "{DEEP["sum"].replace("x1", "rtol")}"\n')
    code, out, err = analyze_main(capsys, "check", folder / "deep.mcap", "--bounds", bounds)
    assert code in (0, 1) and "checks on 1 of 1 recordings" in out and err == "", err  # measured, against 1000 rtol
    bounds.write_text(f'[[bound]]\nmodel = "dumbbell"\nresidual = "*"\nmax = "{HUGE_INTEGER}"\n')
    code, out, err = analyze_main(capsys, "check", folder / "deep.mcap", "--bounds", bounds)
    assert code == 2 and len(err.splitlines()) == 1 and "bound[1].max" in err and "401 digits" in err, err


# -- 6: geometry that evaluates to infinity -----------------------------------------------------


def test_a_point_that_evaluates_to_infinity_leaves_the_figures_drawn(tmp_path, capsys):
    def infinite(d):
        d["geometry"]["points"]["centre"] = ["1e308 * x1 * 10", "(y1 + y2)/2"]  # +-inf where x1 != 0
    path = write(tmp_path / "inf.mcap", dumbbell(np.linspace(0, 4, 41), 1e-6), run=RUN, description=crafted(infinite))
    code, out, err = analyze_main(capsys, "report", path, "--out", tmp_path / "report")
    assert code == 0, err
    figures = sorted(p.name for p in (tmp_path / "report/figures").iterdir())
    assert any("trajector" in name for name in figures), figures


# -- 8: TOML nested thousands deep, numbers of hundreds of digits -------------------------------

NESTED = "[" * 3000 + "]" * 3000


def test_toml_nested_thousands_deep_and_huge_numbers_are_one_line_errors(recordings, tmp_path, capsys):
    bounds = tmp_path / "deep.toml"
    bounds.write_text(f"{BOUNDS}why = {NESTED}\n")
    code, out, err = analyze_main(capsys, "check", recordings, "--bounds", bounds)
    assert code == 2 and err == f"analyze: error: {bounds}: not valid TOML: nested too deeply\n", err
    result = pytest_in(tmp_path, "--driftlab-bounds", bounds, "--driftlab-recordings", recordings, "-q")
    assert result.returncode == 2 and "nested too deeply" in result.stdout and "RecursionError" not in result.stdout
    sweep = tmp_path / "sweep.toml"
    for text, named in ((f'[sweep]\nmodels = ["pendulum"]\nrtol = {NESTED}\n', "nested too deeply"),
                        (f'[sweep]\nmodels = ["pendulum"]\nrtol = {"1" * 400}\n', "[sweep] rtol: an integer of 400"),
                        (f'[sweep]\nmodels = ["pendulum"]\n[pendulum]\nv0 = [{"[" * 60 + "1" + "]" * 60}]\n',
                         "[pendulum] v0: must be a number, got [[[[...]]]]")):
        sweep.write_text(text)
        code, out, err = simulate_main(capsys, "sweep", sweep, "--out", tmp_path / "swept")
        assert code == 2 and len(err.splitlines()) == 1 and named in err and len(err) < 300, err
        assert not (tmp_path / "swept").exists()


# -- 13 and 11: a model file that exits, and model "files" that are devices or FIFOs ------------


def test_a_model_file_that_calls_sys_exit_is_one_line_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("DRIFTLAB_CACHE", str(tmp_path / "cache"))
    loader.cache_dir.cache_clear()
    path = tmp_path / "quits.py"
    path.write_text("import sys\n" + MODEL_TEXT + "\nsys.exit(0)\n")
    try:
        code, out, err = simulate_main(capsys, "model", path, "--out", tmp_path / "out.mcap")
    finally:
        loader.cache_dir.cache_clear()
    assert code == 2 and len(err.splitlines()) == 1 and f"{path}:" in err and "sys.exit(0)" in err, err
    assert not (tmp_path / "out.mcap").exists()


def test_a_model_path_that_is_a_device_or_a_fifo_is_refused_at_once(tmp_path, capsys):
    device, fifo = tmp_path / "zero.py", tmp_path / "fifo.py"
    device.symlink_to("/dev/zero")
    os.mkfifo(fifo)
    big = tmp_path / "big.py"
    with big.open("wb") as file:
        file.truncate(loader.MAX_DECLARATION + 1)  # sparse: no disk used
    for path, named in ((device, "not a regular file"), (fifo, "not a regular file"), (big, "larger than")):
        code, out, err = simulate_main(capsys, "model", path)
        assert code == 2 and len(err.splitlines()) == 1 and str(path) in err and named in err, err


# -- 16: error lines are bounded -------------------------------------------------------------------


def test_an_error_line_is_at_most_a_thousand_characters(tmp_path, capsys):
    from analyze.output import MAX_MESSAGE

    def claims(d):
        d["reactions"] = [{"name": f"R{i}", "help": "x"} for i in range(200_000)]  # no such columns
    path = write(tmp_path / "claims.mcap", dumbbell(np.linspace(0, 1, 11), 0.0), run=RUN, description=crafted(claims))
    code, out, err = analyze_main(capsys, "summary", path)
    assert code == 2 and len(err.splitlines()) == 1 and len(err) <= len("analyze: error: ") + MAX_MESSAGE + 1, err[:300]
    assert str(path) in err and "characters)" in err
    code, out, err = simulate_main(capsys, "pendulum", "--formulation", "x" * 100_000)
    assert code == 2 and len(err) <= len("simulate: error: ") + MAX_MESSAGE + 1


# -- 15: the Python API -------------------------------------------------------------------------


def test_the_python_api_takes_one_path_paths_and_none_and_refuses_the_rest_by_name(recordings, tmp_path):
    import re

    import analyze
    from simulate import Run, record
    from simulate.errors import UsageError

    assert sorted(r.path.name for r in analyze.load_all(str(recordings))) == ["p-baumgarte.mcap", "p-projection.mcap"]
    assert len(analyze.load_each(recordings)) == 2
    model = tmp_path / "mine.py"
    model.write_text(MODEL_TEXT)
    assert Run(model=model, duration=0.1).base_filename().startswith("my-pendulum_")
    assert Run(parameters=None, initial_state=None).parameters == {}
    with pytest.raises(UsageError, match=r"Run.initial_state: a mapping .* got str 'vx=2'"):
        Run(initial_state="vx=2")
    # every analyze.NAME the Python API's page shows exists
    shown = set(re.findall(r"analyze\.([A-Za-z_]+)\(", (ROOT / "docs/python-api.md").read_text()))
    assert shown and [name for name in sorted(shown) if not hasattr(analyze, name)] == []
    # record() replaces a file only when told to, as the CLI's --overwrite
    path = tmp_path / "run.mcap"
    path.write_bytes(b"precious")
    run = Run(duration=0.1, backend="scipy")
    with pytest.raises(UsageError, match="exists"):
        record(run, path)
    assert path.read_bytes() == b"precious"
    assert record(run, path, overwrite=True).status == "ok" and analyze.load(path).status == "ok"


# -- 10: decompression bombs ------------------------------------------------------------------------


def bomb_file(path: Path, zeros: int, declared: int, compression: str) -> Path:
    """An MCAP file of one chunk: ``zeros`` zero bytes compressed, declaring ``declared``
    bytes uncompressed (its records would be 9-byte nothings, each a turn of the reader's loop)."""
    import struct

    def text(value: str) -> bytes:
        return struct.pack("<I", len(value)) + value.encode()

    def record(opcode: int, content: bytes) -> bytes:
        return struct.pack("<BQ", opcode, len(content)) + content

    if compression == "zstd":
        import zstandard

        stream = zstandard.ZstdCompressor().compressobj()
        data = b"".join(stream.compress(bytes(2**20)) for _ in range(zeros // 2**20)) + stream.flush()
    else:
        import lz4.frame

        data = lz4.frame.compress(bytes(zeros))
    chunk = struct.pack("<QQQI", 0, 0, declared, 0) + text(compression) + struct.pack("<Q", len(data)) + data
    magic = b"\x89MCAP0\r\n"
    path.write_bytes(magic + record(0x01, text("") + text("bomb")) + record(0x06, chunk)
                     + record(0x0F, struct.pack("<QQI", 0, 0, 0)) + magic)
    return path


@pytest.mark.parametrize("compression, zeros, declared, named", [
    ("zstd", 8 * 2**20, 8 * 2**20, "a decompression bomb"),  # 8 MiB of zeros in a few hundred bytes
    ("lz4", 2**20, 1000, "does not match its size"),  # inflates past what it declares
])
def test_a_chunk_that_inflates_beyond_its_bounds_is_refused_at_once(compression, zeros, declared, named, tmp_path):
    import time

    import analyze
    from analyze.recordings import inflation_limit

    path = bomb_file(tmp_path / "bomb.mcap", zeros, declared, compression)
    started = time.perf_counter()
    with pytest.raises(analyze.RecordingError, match=named):
        analyze.load(path)
    assert time.perf_counter() - started < 1.0
    assert inflation_limit(10) == 2**12 and inflation_limit(274) == 27_400 and inflation_limit(10**7) == 2**28


# -- 18: the study folder is as readable as any folder the user makes -----------------------------


def test_the_study_folder_gets_the_mode_mkdir_would_give_it(tmp_path, capsys, monkeypatch):
    from simulate import study

    monkeypatch.setattr(study, "RTOL_LADDER", (1e-4,))
    monkeypatch.setattr(study, "HORIZONS", {"pendulum": 0.5})
    monkeypatch.setattr(study, "VARIANTS", [("acceleration", {})])
    monkeypatch.setattr(study, "FIXED_STEP", [])
    previous = os.umask(0o022)
    try:
        code, out, err = simulate_main(capsys, "study", "--models", "pendulum", "--workers", "1",
                                       "--out", tmp_path / "study")
    finally:
        os.umask(previous)
    assert code == 0, err
    assert stat.S_IMODE((tmp_path / "study").stat().st_mode) == 0o755


# -- 20: Ctrl-C while the command is still importing ------------------------------------------------


@pytest.mark.parametrize("program, argv", [("simulate", ["pendulum", "--duration", "1e6", "--backend", "scipy"]),
                                           ("analyze", ["summary", "no-such-folder"])])
def test_ctrl_c_at_any_moment_of_the_start_exits_130_in_one_line(program, argv, tmp_path):
    """The installed command (pyproject's entry point), SIGINT at several delays after numpy
    begins to import (``-X importtime`` says when): in the imports, the argument parsing or
    the run."""
    import signal
    import time
    import tomllib

    module, function = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"][program].split(":")
    for delay in (0.0, 0.05, 0.15, 0.3, 0.6):
        folder = tmp_path / str(delay)  # a run interrupted once it has started leaves its recording
        folder.mkdir()
        process = subprocess.Popen([sys.executable, "-X", "importtime", "-c",
                                    f"import sys; from {module} import {function}; sys.exit({function}())", *argv],
                                   cwd=folder, stderr=subprocess.PIPE, text=True,
                                   env=os.environ | {"PYTHONPATH": str(ROOT)})
        for line in process.stderr:  # until the heavy imports begin
            if line.startswith("import time:") and " numpy" in line:
                break
        time.sleep(delay)
        process.send_signal(signal.SIGINT)
        rest = process.stderr.read()
        process.wait(30)
        said = [line for line in rest.splitlines() if not line.startswith("import time:")]
        if program == "analyze" and process.returncode == 2:  # done before the signal came
            continue
        assert process.returncode == 130, (delay, process.returncode, said)
        assert len(said) == 1 and "Traceback" not in rest and "interrupted" in said[0], (delay, said)


def test_the_stop_raised_inside_an_extension_modules_import_still_exits_130(tmp_path, capsys, monkeypatch):
    """The grace period's KeyboardInterrupt can land while a C extension initializes (under
    load: Ctrl-C, then scipy still importing a second later), which turns it into
    ``ImportError: initialization failed``: still exit 130 in one line, no traceback."""
    import signal

    from simulate import cli

    def importing(args):
        cli.STOP._handle(signal.SIGINT, None)  # the first Ctrl-C: stop at the next safe point
        try:
            cli.STOP._overdue(signal.SIGALRM, None)  # no safe point within the grace period
        except KeyboardInterrupt:
            raise ImportError("initialization failed") from None

    monkeypatch.setattr(cli, "_run_one", importing)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["pendulum"]) == 130
    err = capsys.readouterr().err
    assert err == "simulate: interrupted at once; nothing written\n", err
    assert list(tmp_path.iterdir()) == []


# -- 17: numpy warnings, and a display that does not answer ---------------------------------------


def command(program: str, *argv, **env) -> subprocess.CompletedProcess:
    """The installed command, as pyproject's entry point runs it."""
    import tomllib

    module, function = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"][program].split(":")
    return subprocess.run([sys.executable, "-c", f"import sys; from {module} import {function}; sys.exit({function}())",
                           *map(str, argv)], capture_output=True, text=True, timeout=120,
                          env=os.environ | {"PYTHONPATH": str(ROOT)} | env)


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_no_numpy_warning_reaches_stderr(tmp_path):
    model = tmp_path / "expo.py"
    model.write_text(MODEL_TEXT.replace('m.extra("energy", mass * (vx**2 + vy**2) / 2 - mass * g * y,',
                                        'm.extra("energy", sp.exp(800 * vx),'))  # overflows at vx > 0.9
    assert "sp.exp(800 * vx)" in model.read_text()
    out = tmp_path / "e.mcap"
    cache = {"DRIFTLAB_CACHE": str(tmp_path / "cache")}
    done = command("simulate", "model", model, "--backend", "scipy", "--duration", "2", "--out", out, **cache)
    assert done.returncode == 0 and "Warning" not in done.stderr, done.stderr
    done = command("analyze", "summary", out)  # inf - inf in the drift, the recorded-against-recomputed check
    assert done.returncode == 0 and "Warning" not in done.stderr, done.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="X displays")
def test_rerun_with_a_display_that_does_not_answer_is_one_line_at_once(tmp_path, capsys, monkeypatch):
    import time

    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "run.mcap"
    for display in (":87", "localhost:87"):  # no X server there
        monkeypatch.setenv("DISPLAY", display)
        started = time.perf_counter()
        code, _, err = simulate_main(capsys, "pendulum", "--duration", "1", "--rerun", "--out", out)
        assert code == 2 and len(err.splitlines()) == 1 and f"DISPLAY={display} does not answer" in err, err
        assert time.perf_counter() - started < 5 and not out.exists()


# -- 12: a slow derivation says so --------------------------------------------------------------------


def test_a_slow_derivation_says_what_it_does_and_how_long_it_took(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("DRIFTLAB_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(loader, "SLOW_S", 0.0)  # every derivation is "slow": said
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)  # on a terminal (elsewhere: never)
    loader.cache_dir.cache_clear()
    path = tmp_path / "mine.py"
    path.write_text(MODEL_TEXT)
    try:
        loader.load(path)
        first = capsys.readouterr().err.splitlines()
        loader._loaded.clear()
        loader.load(path)  # from the cache: nothing to derive, nothing said
        second = capsys.readouterr().err
    finally:
        loader.cache_dir.cache_clear()
    said = [line.strip() for line in first if line.strip() and not line.lstrip().startswith("deriving my-pendulum:")]
    assert said == [f"simulate: deriving the model of {path} (sympy; once per version of the file)...", said[-1]], first
    assert said[-1].startswith("simulate: derived in ") and second == ""  # between them, only the builder's bar
