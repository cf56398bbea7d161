"""The compiled backend (``cyrk``) against the scipy reference, on the same problems in
the same run: time per step, and separately what the compiled backend costs once per
process (importing llvmlite and CyRK's C API, compiling or loading the kernel), cold and
cached.

Per-step times are steady state (the kernel already compiled; the best of a few runs)
and include handing every step's state on, as a recording does. For context, CyRK's
``pysolve_ivp`` runs the same C++ solver on the formulation's Python right-hand side.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from simulate.backends import cyrk_backend, scipy_ivp
from simulate.formulations import FORMULATIONS
from simulate.models import MODELS

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = {  # tight tolerances and long runs: the work the compiled backend is for
    "pendulum": {"rtol": 1e-10, "atol": 1e-13, "duration": 100.0},
    "vehicle": {"rtol": 1e-10, "atol": 1e-13, "duration": 120.0},
}
OVERHEAD = """
import time
import simulate.models
model = simulate.models.MODELS["pendulum"]
started = time.perf_counter()
from simulate.kernels import llvm
from simulate.backends.cyrk_api import api
api()
llvm._llvm()
imported = time.perf_counter()
llvm.rhs_address(model, "acceleration")
print(imported - started, time.perf_counter() - imported)
"""


def _best_run(backend, formulation, y0, settings, repeat: int) -> tuple[float, int]:
    """Seconds of the best of ``repeat`` runs, and the steps of one."""
    best, steps = float("inf"), 0
    for _ in range(repeat):
        started = time.perf_counter()
        outcome = backend.integrate(formulation, y0, settings["duration"], method="RK45", rtol=settings["rtol"],
                                    atol=settings["atol"], on_samples=lambda t, y: None)
        best, steps = min(best, time.perf_counter() - started), outcome.stats["steps"]
    return best, steps


def _pysolve_run(formulation, y0, settings, repeat: int) -> tuple[float, int]:
    from CyRK import pysolve_ivp

    best = float("inf")
    for _ in range(repeat):
        started = time.perf_counter()
        result = pysolve_ivp(formulation.rhs, (0.0, settings["duration"]), y0, rtol=settings["rtol"],
                             atol=settings["atol"])
        best = min(best, time.perf_counter() - started)
    return best, result.t.size - 1


def _overhead(cache_dir: str) -> tuple[float, float]:
    """(import, compile) seconds in a fresh process, with driftlab's cache in ``cache_dir``."""
    env = os.environ | {"DRIFTLAB_CACHE": cache_dir}
    done = subprocess.run([sys.executable, "-c", OVERHEAD], capture_output=True, text=True, check=True, cwd=ROOT,
                          env=env)
    imported, compiled = map(float, done.stdout.split())
    return imported, compiled


def _wall(*args: str) -> float:
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "simulate.cli", *args], capture_output=True, check=True, cwd=ROOT)
    return time.perf_counter() - started


def run(quick: bool = False) -> list[dict]:
    repeat = 1 if quick else 3
    rows = []
    scipy_seconds = {}
    for name, settings in PROBLEMS.items():
        settings = settings | ({"duration": settings["duration"] / 5} if quick else {})
        model = MODELS[name]
        p = model.parameter_vector({})
        formulation = FORMULATIONS["acceleration"](model, p)
        y0 = model.consistent_initial_state(p, {})
        _best_run(cyrk_backend, formulation, y0, settings, 1)  # compile (or load) the kernel first
        compiled, steps = _best_run(cyrk_backend, formulation, y0, settings, repeat + 2)
        reference, reference_steps = _best_run(scipy_ivp, formulation, y0, settings, repeat)
        assert steps == reference_steps, (name, steps, reference_steps)
        scipy_seconds[name] = reference
        label = f"{name} acceleration RK45 rtol {settings['rtol']:g}, {steps} steps"
        rows.append({"benchmark": f"time per step, cyrk, {name}", "driftlab": compiled / steps * 1e6,
                     "baseline": reference / steps * 1e6, "unit": "us", "ratio": reference / compiled,
                     "against": f"backend scipy ({label})"})
        python_rhs, python_steps = _pysolve_run(formulation, y0, settings, repeat)
        rows.append({"benchmark": f"time per step, pysolve_ivp, {name}", "driftlab": python_rhs / python_steps * 1e6,
                     "baseline": reference / steps * 1e6, "unit": "us", "ratio": reference / python_rhs,
                     "against": "backend scipy (context: CyRK's C++ RK45 on the Python rhs)"})
    with tempfile.TemporaryDirectory() as cache:
        for state in ("no cache", "cached"):
            imported, compiled = _overhead(cache)
            rows.append({"benchmark": f"cyrk once per process, {state}", "driftlab": imported + compiled,
                         "baseline": scipy_seconds["pendulum"], "unit": "s",
                         "ratio": scipy_seconds["pendulum"] / (imported + compiled),
                         "against": f"a whole scipy run of the pendulum problem (import {imported:.2f} s + "
                                    f"kernel {compiled:.2f} s)"})
    with tempfile.TemporaryDirectory() as out:
        default = _wall("pendulum", "--out", f"{out}/default.mcap")
        rows.append({"benchmark": "default pendulum run, wall", "driftlab": default, "baseline": 2.0, "unit": "s",
                     "ratio": 2.0 / default, "against": "the 2 s target (fresh process, imports included, the "
                                                       "default backend)"})
        walls: dict[str, list[float]] = {"cyrk": [], "scipy": []}
        for i in range(repeat):  # alternated, the best of each: the rule of run.default_backend
            for backend, times in walls.items():
                times.append(_wall("pendulum", "--backend", backend, "--out", f"{out}/{backend}{i}.mcap"))
        fast, reference = min(walls["cyrk"]), min(walls["scipy"])
        rows.append({"benchmark": "default pendulum run, cyrk, wall", "driftlab": fast, "baseline": reference,
                     "unit": "s", "ratio": reference / fast,
                     "against": f"the same run on backend scipy (fresh processes, kernel cached, best of {repeat})"})
    return rows
