"""The formulation contract: a formulation in one module of tests/ (``critical_baumgarte``),
registered with one line, is listed by the command line's help and taken by the backends
its declared kernels fit, the compiled one included, with the same steps on both."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from critical_baumgarte import CriticalBaumgarte
from simulate import Run, simulate
from simulate.backends import BACKENDS
from simulate.formulations import FORMULATIONS

SCRIPT = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
          "from simulate.formulations import FORMULATIONS; from critical_baumgarte import CriticalBaumgarte; "
          "FORMULATIONS[CriticalBaumgarte.name] = CriticalBaumgarte; "
          "from simulate import cli; sys.exit(cli.main(sys.argv[1:]))")


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(FORMULATIONS, CriticalBaumgarte.name, CriticalBaumgarte)


def test_the_backends_read_what_it_runs_on_from_its_declaration(registered):
    assert "baumgarte-critical" in BACKENDS["cyrk"].formulations
    assert BACKENDS["scipy"].formulations is None  # every explicit formulation
    assert "baumgarte-critical" not in BACKENDS["ida-numba"].formulations + BACKENDS["numba"].formulations


def test_it_is_baumgarte_at_zeta_1_with_the_same_steps_compiled(registered):
    pytest.importorskip("CyRK")
    settings = dict(model="pendulum", rtol=1e-10, atol=1e-13, duration=2.0, formulation_options={"omega": 3.0})
    critical = simulate(Run(formulation="baumgarte-critical", backend="scipy", **settings))
    compiled = simulate(Run(formulation="baumgarte-critical", backend="cyrk", **settings))
    baumgarte = simulate(Run(formulation="baumgarte", backend="scipy", **{
        **settings, "formulation_options": {"omega": 3.0, "zeta": 1.0}}))
    assert critical.status == compiled.status == baumgarte.status == "ok"
    state = slice(0, 1 + 4)  # t and the state; the reactions agree to round-off (docs/compiled.md)
    assert np.array_equal(critical.rows, baumgarte.rows)
    assert np.array_equal(critical.rows[:, state], compiled.rows[:, state]) and len(critical.rows) > 100
    assert critical.stats["nfev"] == compiled.stats["nfev"]


def test_help_lists_it_and_the_compiled_backend_that_runs_it():
    done = subprocess.run([sys.executable, "-c", SCRIPT, "pendulum", "--help"], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "COLUMNS": "10000"})
    assert done.returncode == 0, done.stderr
    lines = [line.strip() for line in done.stdout.splitlines()]
    (formulations,) = [line for line in lines if line.startswith("--formulation NAME")]
    (backends,) = [line for line in lines if line.startswith("--backend NAME")]
    assert "; baumgarte-critical: baumgarte critically damped (zeta = 1)" in formulations
    cyrk = backends[backends.index("cyrk ("):]
    assert "runs acceleration, velocity-naive, baumgarte, projection, baumgarte-critical)" in cyrk.split("; python")[0]
