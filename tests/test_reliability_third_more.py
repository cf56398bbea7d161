"""Reliability, third round (issue 26), items 19 and 12: the pytest plugin's node ids and
duplicates, and the report of a model with many residuals. Each test failed on the code
before the fix it names."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from simulate import Run, record



# -- 19: the pytest plugin: node ids, brackets, a folder given twice -------------------------------

FAILING = '[[bound]]\nmodel = "pendulum"\nresidual = "position_residual"\nmax = "1e-300"\n'
HOLDING = '[[bound]]\nmodel = "pendulum"\nresidual = "*"\nmax = "1"\n'


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> Path:
    """Two short pendulum runs, one of them named with brackets."""
    folder = tmp_path_factory.mktemp("recordings")
    for formulation, name in (("baumgarte", "p[1].mcap"), ("projection", "p-projection.mcap")):
        assert record(Run(model="pendulum", formulation=formulation, duration=0.5, backend="scipy"),
                      folder / name).status == "ok"
    return folder


def pytest_in(folder: Path, *args) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "analyze.pytest_plugin", "-p", "no:cacheprovider",
                           "-o", "addopts=", "--rootdir", str(folder), *map(str, args)], capture_output=True, text=True,
                          cwd=folder, env=env,
                          timeout=300)


def test_the_plugin_runs_only_the_item_a_node_id_selects(recordings, tmp_path):
    bounds = tmp_path / "b.toml"
    bounds.write_text(HOLDING + "\n" + FAILING)
    chosen = "b.toml::p-projection.mcap::bound1-pendulum-all-residuals"  # one of four
    result = pytest_in(tmp_path, "--driftlab-bounds", bounds, "--driftlab-recordings", recordings, chosen, "-q")
    assert result.returncode == 0 and "1 passed" in result.stdout and "failed" not in result.stdout, result.stdout


def test_the_plugin_checks_a_recording_given_twice_once(recordings, tmp_path, capsys):
    bounds = tmp_path / "b.toml"
    bounds.write_text(FAILING)
    twice = ("--driftlab-recordings", recordings, "--driftlab-recordings", f"{recordings}/",
             "--driftlab-recordings", recordings / "p[1].mcap")
    result = pytest_in(tmp_path, "--driftlab-bounds", bounds, *twice, "-q")
    assert "2 failed" in result.stdout, result.stdout
    # one item each (pytest's short summary repeats each failure's message, in full under CI=true)
    assert result.stdout.count("FAILED b.toml::p-projection.mcap::") == 1, result.stdout
    assert result.stdout.count("FAILED b.toml::p(1).mcap::") == 1, result.stdout
    # and analyze itself: each file once, however often it is named
    import analyze
    assert sorted(p.name for p in analyze.load_each([recordings, recordings, recordings / "p[1].mcap"]).paths) == \
        ["p-projection.mcap", "p[1].mcap"]


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_a_recording_named_with_brackets_keeps_its_node_id_under_xdist(recordings, tmp_path):
    """pytest reads a ``[`` in a node id as the start of an item's parameters: under xdist
    (whose reports carry the id as text) ``p[1].mcap::bound1-...`` came back as ``...residuals]``."""
    bounds = tmp_path / "b.toml"
    bounds.write_text(FAILING)
    result = pytest_in(tmp_path, "-p", "xdist", "-n", "1", "--driftlab-bounds", bounds,
                       "--driftlab-recordings", recordings / "p[1].mcap", "-rf")
    failed = [line for line in result.stdout.splitlines() if line.startswith("FAILED")]
    assert len(failed) == 1, result.stdout + result.stderr
    assert failed[0].startswith("FAILED b.toml::p(1).mcap::bound1-pendulum-position_residual - "), failed
    assert "p[1].mcap: position_residual" in result.stdout  # the message names the file as it is


# -- 12: a report of a model with many residuals ---------------------------------------------------

def test_a_model_of_many_residuals_draws_a_bounded_number_of_panels(tmp_path):
    """One panel per residual (a chain of 50 bodies: a hundred) made the report's figures
    cost minutes whatever the samples; now the largest MAX_PANELS are drawn."""
    import numpy as np
    from test_any_model import DESCRIPTION, FIELDS, RUN, crafted, dumbbell, write

    import analyze
    from analyze import figures
    from analyze.drift import measure

    def many(description):  # the rod's residual scaled by 10^i: their sizes are known in order
        rod = description["residuals"][0]
        description["residuals"] += [dict(rod, name=f"scaled{i}", expression=f"1e{i} * ({rod['expression']})")
                                     for i in range(20)]

    columns = dumbbell(np.linspace(0.0, 4.0, 401), 1e-6)
    scaled = [f"scaled{i}" for i in range(20)]
    columns |= {name: 10.0**i * columns["rod_residual"] for i, name in enumerate(scaled)}  # as a writer records them
    fields = [f for f in FIELDS if f != "kinetic"] + scaled + ["kinetic"]
    write(tmp_path / "many.mcap", columns, crafted(many), fields=fields, run=RUN)
    assert DESCRIPTION["residuals"][0]["name"] == "rod_residual"  # (the original is left as it was)
    run = analyze.load(tmp_path / "many.mcap")
    drift = measure(run)
    view, entry = figures.view(run, drift), analyze.run_summary(run, drift)
    largest = [f"scaled{i}" for i in range(20 - figures.MAX_PANELS, 20)]
    for fig in (figures.residuals_in_time([view], "dumbbell"), figures.work_precision([entry], "dumbbell")):
        assert [ax.get_title() for ax in fig.axes] == largest, [ax.get_title() for ax in fig.axes]
        assert f"{figures.MAX_PANELS} of 23 drift measures" in fig._suptitle.get_text()


def chain(n: int) -> "Description":
    """A planar chain of ``n`` masses on rods hanging from a pivot, described as a user
    describes their own loop's model: two residuals per rod, one point per mass."""
    from simulate import Description

    residuals = []
    for i in range(n):
        px, py, pu, pw = ("0", "0", "0", "0") if i == 0 else (f"x{i-1}", f"y{i-1}", f"u{i-1}", f"w{i-1}")
        dx, dy = f"(x{i} - {px})", f"(y{i} - {py})"
        residuals += [(f"rod{i}", f"({dx}**2 + {dy}**2 - length**2)/2", "m^2", "position", "length**2"),
                      (f"rod{i}_rate", f"{dx}*(u{i} - {pu}) + {dy}*(w{i} - {pw})", "m^2/s", "velocity")]
    points = {"pivot": ["0", "0"]} | {f"b{i}": [f"x{i}", f"y{i}"] for i in range(n)}
    names = list(points)
    return Description(name=f"chain{n}", summary=f"planar chain of {n} masses", parameters={"length": (1.0, "m")},
                       coordinates={f"{a}{i}": "m" for i in range(n) for a in "xy"},
                       velocities={f"{a}{i}": "m/s" for i in range(n) for a in "uw"}, residuals=residuals,
                       geometry={"points": points, "links": [(names[i], names[i + 1]) for i in range(n)],
                                 "bodies": names[1:], "size": f"{n}*length"})


def record_chain(folder: Path, n: int, samples: int = 46) -> Path:
    """A run of the chain swinging as one rod, its rods stretching as 1 + 10^-6 t^2, with
    ``samples`` samples, and two copies of it (three runs, each a row of the report)."""
    import shutil

    import numpy as np

    from simulate import Simulator, open_recording

    folder.mkdir()
    t = np.linspace(0.0, 1.0, samples)
    angle, rate = 0.3 * np.cos(t), -0.3 * np.sin(t)
    reach, reach_rate = np.arange(1, n + 1) * (1 + 1e-6 * t[:, None] ** 2), np.arange(1, n + 1) * 2e-6 * t[:, None]
    s, c = np.sin(angle)[:, None], np.cos(angle)[:, None]
    q = np.stack([reach * s, -reach * c], axis=2).reshape(samples, 2 * n)
    v = np.stack([reach_rate * s + reach * c * rate[:, None], -reach_rate * c + reach * s * rate[:, None]],
                 axis=2).reshape(samples, 2 * n)
    with open_recording(folder / "a.mcap", chain(n), simulator=Simulator(name="mine", version="1",
                                                                          integrator="exact", timestep=0.02)) as rec:
        rec.append_block(t, q, v)
        rec.stats["steps"] = samples
    for copy in ("b.mcap", "c.mcap"):
        shutil.copy(folder / "a.mcap", folder / copy)
    return folder


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_a_reports_cost_grows_with_the_description_not_its_square(tmp_path):
    """At fixed samples (46), a chain 8 times as long costs a report at most about 8 times as
    much (the figures' panels are bounded: less). Each formula copied every column of its
    rows, and checked its names against a fresh copy of all of them: 33 times as much,
    43 s of CPU for 400 bodies (docs/reliability.md)."""
    import json
    import time

    import analyze
    from analyze.report import write_report

    folders = {n: record_chain(tmp_path / f"chain{n}", n) for n in (50, 400)}
    write_report(analyze.load_each([folders[50]]), tmp_path / "warm")  # matplotlib's first figure loads its fonts
    cpu = {}
    for n, folder in folders.items():
        started = time.process_time()
        write_report(analyze.load_each([folder]), tmp_path / f"report{n}")
        cpu[n] = time.process_time() - started
    entries = json.loads((tmp_path / "report400" / "summary.json").read_text())
    assert len(entries) == 3 and len(entries[0]["residuals"]) == 800  # every rod's two residuals measured
    assert cpu[400] < 10 * cpu[50], cpu  # linear: at most 8; a square: 64


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_the_report_shows_its_progress_on_a_terminals_stderr(tmp_path):
    """On a terminal, `analyze report` shows a bar for the runs it reads and one for the
    figures it draws (most of a large report's time), on stderr only: stdout keeps its one
    line. Where stderr is no terminal (a script's), nothing is added."""
    import fcntl
    import pty
    import select
    import struct
    import termios

    folder = record_chain(tmp_path / "chain", 3)
    command = [sys.executable, "-m", "analyze.cli", "report", str(folder)]
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))  # a new pty is 0 wide: tqdm draws nothing
    process = subprocess.Popen([*command, "--out", str(tmp_path / "shown")], stdout=subprocess.PIPE,
                               stderr=follower, text=True)
    os.close(follower)
    shown = b""
    while True:  # read as it comes: a full terminal buffer would block the command
        if select.select([leader], [], [], 300)[0]:
            try:
                chunk = os.read(leader, 4096)
            except OSError:  # the command has ended and closed its side
                break
            if not chunk:
                break
            shown += chunk
    os.close(leader)
    stdout = process.stdout.read()
    assert process.wait(timeout=300) == 0
    assert stdout == f"report: {tmp_path}/shown/report.html, {tmp_path}/shown/report.md, {tmp_path}/shown/summary.json\n"
    text = shown.decode()
    assert "analysing: 100%" in text and "3/3 [" in text, text
    assert "drawing: 100%" in text and "figure" in text, text
    quiet = subprocess.run([*command, "--out", str(tmp_path / "quiet")], capture_output=True, text=True, timeout=300)
    assert quiet.returncode == 0 and quiet.stderr == "" and quiet.stdout.startswith("report: "), quiet


CHAIN_DECLARATION = '''"""A planar chain of three masses on rods, declared by its energies."""
from simulate.models.builder import Mechanism

m = Mechanism("chain-of-three", "three masses on rods hanging from a pivot")
l = m.parameter("length", 1.0, "rod length", unit="m", positive=True)
g = m.parameter("g", 9.81, "gravity along -y", unit="m/s^2")
q = [m.coordinate(f"{a}{i}", f"v{a}{i}", unit="m") for i in range(3) for a in "xy"]
xs, ys = [x for x, _ in q[0::2]], [y for y, _ in q[1::2]]
m.kinetic_energy(sum(v**2 for _, v in q) / 2)
m.potential_energy(g * sum(ys))
for i in range(3):
    before = (xs[i - 1], ys[i - 1]) if i else (0, 0)
    m.holonomic(f"rod{i}", ((xs[i] - before[0])**2 + (ys[i] - before[1])**2 - l**2) / 2, unit="m^2")
m.initial_state(**{f"y{i}": -(i + 1) * l for i in range(3)})
m.run_defaults(duration=1.0, rtol=1e-6, atol=1e-9)
m.draw(points={f"b{i}": (xs[i], ys[i]) for i in range(3)}, links=[("r1", "b0", "b1"), ("r2", "b1", "b2")])
MODEL = m
'''


def test_a_slow_derivation_shows_its_steps_on_a_terminal(tmp_path, monkeypatch):
    """A derivation that is slow (here: at once, SLOW_S = 0) says so on a terminal and shows
    a bar of its steps (each generated function a step), which names the step it is at."""
    import io

    from simulate.models import loader

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    (tmp_path / "chain.py").write_text(CHAIN_DECLARATION)
    monkeypatch.setenv("DRIFTLAB_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(loader, "SLOW_S", 0.0)
    monkeypatch.setattr(sys, "stderr", Terminal())
    loader.cache_dir.cache_clear()  # this test's DRIFTLAB_CACHE, not the folder an earlier test's derivation filled
    try:
        model = loader.load(tmp_path / "chain.py")
    finally:
        loader.cache_dir.cache_clear()
    shown = sys.stderr.getvalue()
    assert model.name == "chain-of-three"
    assert shown.startswith(f"simulate: deriving the model of {tmp_path / 'chain.py'}"), shown
    assert "deriving chain-of-three: 100%" in shown and "19/19" in shown, shown
    assert "equations of motion" in shown and "batch code of forces" in shown, shown  # the steps, by name
    assert shown.rstrip().splitlines()[-1].startswith("simulate: derived in "), shown


def test_a_quick_derivation_or_a_script_sees_no_bar(tmp_path, capsys):
    """Only a slow derivation on a terminal shows its bar: with its delay unreached, or on a
    stderr that is not a terminal, nothing is printed."""
    from simulate.models import builder

    namespace = {"__name__": "__driftlab_model__"}
    exec(CHAIN_DECLARATION, namespace)
    source = builder.module_source(builder.declared_mechanism(namespace), "chain.py", progress=True, delay=600)
    quiet = builder.module_source(builder.declared_mechanism(namespace), "chain.py", progress=None)
    assert source == quiet and "def batch_forces(" in source
    assert capsys.readouterr().err == ""
