"""The backend contract (``simulate.backends.base``): a backend written in tests/
(``solve_ivp_backend.SolveIvp``, one class) and registered with one line runs through
``simulate`` from Python and the command line, appears in ``--help``, and is refused in
one line (exit 2, nothing written) where its declared capabilities say so."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from simulate import Run, simulate
from simulate.backends import BACKENDS
from simulate.errors import UsageError
from solve_ivp_backend import SolveIvp

# the command line in a fresh process with the backend registered: its one line
SCRIPT = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); from simulate.backends import BACKENDS; "
          "from solve_ivp_backend import SolveIvp; BACKENDS.register('solve-ivp', SolveIvp); "
          "from simulate import cli; sys.exit(cli.main(sys.argv[1:]))")


def simulate_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", SCRIPT, *args], capture_output=True, text=True, timeout=300,
                          env=os.environ | {"COLUMNS": "10000"})  # wide: one help line per option


@pytest.fixture
def registered():
    BACKENDS.register("solve-ivp", SolveIvp)
    yield
    BACKENDS.unregister("solve-ivp")


def test_a_registered_backend_runs_through_simulate(registered):
    """solve_ivp's DOP853 and the scipy backend's (explicit_rk, CyRK's arithmetic) solve the
    same equations: at rtol 1e-11 they agree far below the pendulum's scale (1 m)."""
    settings = dict(model="pendulum", rtol=1e-11, atol=1e-13, duration=2.0, sample_dt=0.05)
    ours, reference = simulate(Run(backend="solve-ivp", **settings)), simulate(Run(backend="scipy", method="DOP853",
                                                                                    **settings))
    assert ours.status == reference.status == "ok"
    assert ours.rows.shape == reference.rows.shape == (41, len(ours.fields))
    assert np.array_equal(ours.column("t"), reference.column("t"))
    assert np.max(np.abs(ours.rows - reference.rows)) < 1e-8
    assert ours.stats["nfev"] > 0 and Run(backend="solve-ivp", **settings).base_filename().count("DOP853") == 1


def test_its_declared_capabilities_refuse_in_one_line(registered):
    refusals = [
        (dict(formulation="projection"), "backend 'solve-ivp' has no formulation 'projection' "
                                         "(it has: acceleration, baumgarte, velocity-naive; use --backend scipy)"),
        (dict(formulation="ggl"), "formulation 'ggl' is a DAE, which backend 'solve-ivp' does not integrate "
                                  "(use 'ida')"),
        (dict(method="BDF"), "unknown method 'BDF' for formulation 'acceleration' (known: RK45, DOP853, Radau)"),
    ]
    for settings, message in refusals:
        with pytest.raises(UsageError) as refused:
            simulate(Run(backend="solve-ivp", duration=0.1, **settings))
        assert str(refused.value) == message
    assert Run().backend_name() != "solve-ivp"  # it does not say it runs by default


def test_the_command_line_records_it_and_refuses_it(tmp_path):
    import analyze

    out = tmp_path / "ivp.mcap"
    done = simulate_cli("pendulum", "--backend", "solve-ivp", "--duration", "1", "--out", str(out))
    assert done.returncode == 0, done.stderr
    recording = analyze.load(out)
    assert recording.metadata["backend"] == "solve-ivp" and recording.metadata["method"] == "DOP853"
    assert recording.metadata["status"] == "ok" and float(recording.data["t"].iloc[-1]) == 1.0
    refused = tmp_path / "refused.mcap"
    done = simulate_cli("pendulum", "--backend", "solve-ivp", "--formulation", "projection", "--out", str(refused))
    assert done.returncode == 2 and not refused.exists()
    assert done.stderr == ("simulate: error: backend 'solve-ivp' has no formulation 'projection' (it has: "
                           "acceleration, baumgarte, velocity-naive; use --backend scipy)\n")


def test_help_lists_it_with_the_formulations_it_runs():
    (line,) = [line for line in simulate_cli("pendulum", "--help").stdout.splitlines() if line.strip().startswith("--backend NAME")]
    assert "solve-ivp (scipy's solve_ivp in one call (a backend of tests/); runs acceleration, velocity-naive, " \
           "baumgarte)" in line


def test_help_lists_every_built_in_backend(cli, monkeypatch):
    monkeypatch.setenv("COLUMNS", "10000")
    (line,) = [line for line in cli("simulate", "pendulum", "--help").stdout.splitlines() if line.strip().startswith("--backend NAME")]
    for name in BACKENDS:
        assert f" {name} (" in line or f"; {name} (" in line, name
