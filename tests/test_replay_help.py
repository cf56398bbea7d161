"""Issue 25 item 5, replay and help: ``analyze replay --spawn`` without a display is refused
in one line, ``--serve-web`` prints the address that serves the viewer, docs/replay.md names
the entity paths a replay really has, ``simulate study --help`` says what the study is, the
initial-state options give their units and defaults, and failure messages round their floats."""

import re
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from analyze.cli import main as analyze_main
from analyze.text import number, numbers, shorten
from simulate import Run, record
from simulate import cli as simulate_cli
from simulate.errors import Interrupted
from simulate.models import MODELS

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory):
    path = tmp_path_factory.mktemp("runs") / "pendulum.mcap"
    record(Run(model="pendulum", duration=0.5, sample_dt=0.01), path)
    return path


def test_spawn_without_a_display_is_refused_in_one_line_before_anything_is_written(pendulum, tmp_path, monkeypatch,
                                                                                  capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    started = time.perf_counter()
    assert analyze_main(["replay", str(pendulum), "--rrd", str(tmp_path / "out.rrd"), "--spawn"]) == 2
    assert time.perf_counter() - started < 5  # at once: no viewer waited for
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("analyze: error: --spawn needs a display"), err
    assert "Traceback" not in err and "--serve-web" in err
    assert list(tmp_path.iterdir()) == []  # nothing written


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_web_prints_the_address_of_the_viewer_it_serves(pendulum, tmp_path):
    """The printed address answers with Rerun's web viewer, and its ``url`` is the gRPC
    server that holds the replay; Ctrl-C ends serving with exit code 0."""
    web, grpc = _free_port(), _free_port()
    code = (f"import sys, analyze.cli as c; c.WEB_PORT, c.GRPC_PORT = {web}, {grpc}; "
            f"sys.exit(c.main(['replay', {str(pendulum)!r}, '--rrd', {str(tmp_path / 'out.rrd')!r}, '--serve-web']))")
    server = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = []
        while not any("serving" in line for line in lines):
            line = server.stdout.readline()
            assert line, (lines, server.stderr.read())
            lines.append(line)
        found = re.search(r"open (http://\S+) in a browser \(Ctrl-C to stop\)", lines[-1])
        assert found, lines
        url = found[1]
        assert url.startswith(f"http://localhost:{web}/?url=")
        with urllib.request.urlopen(url, timeout=30) as answer:
            assert answer.status == 200 and b"Rerun" in answer.read()
        data = urllib.parse.unquote(urllib.parse.urlparse(url).query.removeprefix("url="))
        assert data == f"rerun+http://127.0.0.1:{grpc}/proxy"
        with socket.create_connection(("127.0.0.1", grpc), timeout=10):
            pass  # the data's server listens where the viewer is told to look
    finally:
        server.send_signal(signal.SIGINT)
        out, err = server.communicate(timeout=60)
    assert server.returncode == 0, err
    assert (tmp_path / "out.rrd").stat().st_size > 0


def test_docs_replay_names_the_entity_paths_a_replay_writes(tmp_path):
    """docs/replay.md's tree for the pendulum and the vehicle, read back from a replay of each
    with rerun's own reader: every path it names is written, and every scene path written is named."""
    from rerun.chunk import RrdReader

    text = (DOCS / "replay.md").read_text()
    block = re.search(r"\n(    /scene/<run>/points/pivot.*?)\n\n", text, re.S)[1]
    documented: dict[str, set[str]] = {"every": set(re.findall(r"^    (/(?:plots|metadata)/\S+)", text, re.M))}
    entry = ""
    for line in block.splitlines():
        entry += " " + line.strip()
        found = re.search(r"\s(pendulum|vehicle)$", entry)
        if found:
            paths = entry[:found.start()].strip().split("/scene/<run>/", 1)[1]
            documented[found[1]] = {f"/scene/<run>/{p.strip()}" for p in paths.split(",")}
            entry = ""
    assert set(documented) == {"pendulum", "vehicle", "every"}, documented
    for name in ("pendulum", "vehicle"):
        run = Run(model=name, duration=0.2, sample_dt=0.1)
        record(run, tmp_path / f"{name}.mcap")
        assert analyze_main(["replay", str(tmp_path / f"{name}.mcap"), "--rrd", str(tmp_path / f"{name}.rrd")]) == 0
        written = {chunk.entity_path for chunk in RrdReader(tmp_path / f"{name}.rrd").stream()}
        run_name = "acceleration"
        scene = {p.replace(f"/scene/{run_name}/", "/scene/<run>/") for p in written if p.startswith("/scene/")}
        assert scene == documented[name], (name, scene ^ documented[name])
        assert f"/metadata/{run_name}" in written
        assert any(p.startswith("/plots/") and p.endswith(f"/{run_name}") for p in written)
        generic = {re.sub(r"^/plots/[^/]+/", "/plots/<quantity>/", p).replace(f"/{run_name}", "/<run>")
                   for p in written if not p.startswith("/scene/") and p != "/__properties"
                   and not p.startswith("/__")}
        assert generic == documented["every"], generic


def test_simulate_study_help_describes_the_study(capsys):
    with pytest.raises(SystemExit) as done:
        simulate_cli.main(["study", "--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    description = out.split("\n\n")[1]  # after the usage block, before the options
    assert description.startswith("Run the study:") and "tolerance ladder" in description
    assert "analyze report" in description and "Exit codes" in description


@pytest.mark.parametrize("model", list(MODELS))
def test_initial_state_options_show_their_units_and_the_defaults_a_run_starts_from(model, tmp_path, capsys):
    """Each --<state>0 option gives its unit (the model description's) and its default, and that
    default is where a run with no initial state given starts; "the source's" only for the
    source's models."""
    import analyze

    with pytest.raises(SystemExit):
        simulate_cli.main([model, "--help"])
    out = " ".join(capsys.readouterr().out.split())  # argparse wraps: one line of words
    definition = MODELS[model]
    units = definition.description["units"]
    path = tmp_path / "run.mcap"
    record(Run(model=model, duration=1e-3), path)
    start = analyze.load(path).data.iloc[0]
    for name in definition.state_names:
        unit = f" [{units[name]}]" if units.get(name) else ""
        found = re.search(rf"--{re.escape(name)}0 VALUE initial {re.escape(name)}{re.escape(unit)} \(default (\S+)\)",
                          out)
        assert found, (name, out[:2000])
        assert float(found[1]) == pytest.approx(start[name], rel=1e-5, abs=1e-12), name
    about_defaults = out[:out.index("formulation and solver:")]  # the description, parameters, initial state
    assert ("the source's" in about_defaults) == (model in ("pendulum", "vehicle")), model


def test_messages_round_their_floats_and_reasons_are_cut_at_a_word():
    assert number(89.62308440418708) == "89.6231" and number(0.0) == "0" and number(1e-300) == "1e-300"
    assert numbers(np.array([1.0, 1 / 3, np.nan])) == "[1, 0.333333, nan]"
    reason = "velocity-naive: the 8x8 system in [dq/dt, dv/dt, R_R, R_F] is singular (rank 6 of 8, condition number inf)"
    for width in range(20, len(reason)):
        cut = shorten(reason, width)
        assert len(cut) <= width and cut.endswith("…")
        words = cut[:-1].split()
        whole = [w.rstrip(",;:") for w in reason.split()]
        assert words and words == reason.split()[:len(words) - 1] + [whole[len(words) - 1]] or \
            words == reason.split()[:len(words)], (width, cut)  # whole words only, the last one's comma dropped
    assert shorten(reason, len(reason)) == reason


def test_a_runs_reason_prints_its_time_rounded(tmp_path):
    """An interrupted run's reason (as a failed one's) gives t to 6 digits, not repr's 17."""
    reached = []

    def stop_after_a_while(t):
        reached.append(t)
        if t > 0.37:
            raise Interrupted("a test")

    outcome = record(Run(model="pendulum", duration=5.0, backend="scipy"), tmp_path / "run.mcap",
                     on_progress=stop_after_a_while)
    assert outcome.status == "interrupted"
    found = re.fullmatch(r"interrupted by a test at t=(\S+)", outcome.reason)
    assert found and found[1] == number(reached[-1]) and len(found[1].replace(".", "").lstrip("0")) <= 6, outcome.reason
    assert repr(reached[-1]) != found[1]  # repr would have printed more
