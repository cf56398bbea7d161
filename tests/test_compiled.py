"""The compiled backend (``--backend cyrk``) against the scipy reference.

The kernels are compiled once per process (``simulate.kernels.templates`` keeps them) and loaded
from numba's disk cache after the first process, so these tests share them: the first
test to build a kernel pays its compilation (seconds without a cache), the rest reuse it.
"""

import ctypes
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("CyRK")  # a dependency where CyRK has wheels (x86-64 Linux: CI runs these)

from simulate import Run, simulate  # noqa: E402
from simulate.backends import cyrk_backend, scipy_ivp  # noqa: E402
from simulate.errors import UsageError  # noqa: E402
from simulate.formulations import FORMULATIONS  # noqa: E402
from simulate.kernels import llvm, templates  # noqa: E402
from simulate.kernels.abi import control_block, kernel_args  # noqa: E402
from simulate.models import MODELS  # noqa: E402

PAIRS = [(model, formulation) for model in ("pendulum", "vehicle")
         for formulation in ("acceleration", "baumgarte", "velocity-naive")]
OPTIONS = {"baumgarte": {"omega": 3.5, "zeta": 0.7}, "velocity-naive": {"on_singular": "lstsq"}}
TIGHT = {"rtol": 1e-10, "atol": 1e-13, "duration": 20.0}


def _call_kernel(compiler, model, formulation, t, y):
    """``compiler``'s right-hand side at (t, y), called as CyRK calls it."""
    signature = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p)
    kernel = signature(compiler.rhs_address(model, formulation.name))
    control = control_block()
    args = kernel_args(formulation, control)
    dy, y = np.empty_like(y), np.ascontiguousarray(y, dtype=float)
    kernel(dy.ctypes.data, t, y.ctypes.data, args.ctypes.data)
    assert control[1] == t
    return dy, control[2]


# every formulation on what the backend compiles it with (llvmlite where it can), and
# numba's acceleration and baumgarte too: the backend falls back on them for a model
# whose functions llvmlite's translation does not know (tests/test_compiled_ir.py)
KERNELS = [(model, formulation, compiler) for model in MODELS for formulation in cyrk_backend.FORMULATIONS
           for compiler in ("backend", "numba") if compiler == "backend" or formulation in llvm.FORMULATIONS]


@pytest.mark.parametrize("model_name,formulation_name,compiler_name", KERNELS)
def test_kernel_is_the_formulations_rhs(model_name, formulation_name, compiler_name):
    # bit for bit, which identical steps need (the same operations in the same order on
    # both sides); parameters and options away from their defaults, so a wrong args
    # layout shows
    model = MODELS[model_name]
    values = {prm.name: prm.default * 1.3 + 0.1 for prm in model.parameters}
    formulation = FORMULATIONS[formulation_name](model, model.parameter_vector(values),
                                                 **OPTIONS.get(formulation_name, {}))
    compiler = templates if compiler_name == "numba" else cyrk_backend.compiler(formulation)
    if compiler_name == "backend":  # every built-in model is translated, so a run needs no numba
        assert compiler is (llvm if formulation_name in llvm.FORMULATIONS else templates)
    rng = np.random.default_rng(6)
    for _ in range(20):
        t, y = rng.uniform(0, 10), rng.normal(size=2 * len(model.coordinates))
        dy, evaluations = _call_kernel(compiler, model, formulation, t, y)
        np.testing.assert_array_equal(dy, formulation.rhs(t, y))
        assert evaluations == 1.0


@pytest.mark.parametrize("model_name,formulation_name", PAIRS)
def test_same_steps_and_states_as_scipy(model_name, formulation_name):
    # RK45 against RK45 at rtol 1e-10 over 20 s, every formulation both have: the same
    # number of steps and evaluations, the same states on a common grid from the dense
    # outputs to 1e-10 (the steps are the same, test_identical_steps_on_both_backends)
    run = dict(model=model_name, formulation=formulation_name, sample_dt=0.25,
               formulation_options=OPTIONS.get(formulation_name, {}), **TIGHT)
    reference, compiled = simulate(Run(backend="scipy", **run)), simulate(Run(backend="cyrk", **run))
    assert compiled.status == reference.status == "ok"
    assert compiled.stats["steps"] == reference.stats["steps"]
    assert compiled.stats["nfev"] == reference.stats["nfev"]
    assert compiled.rows.shape == reference.rows.shape == (81, len(reference.fields))
    states = slice(1, 1 + 2 * len(MODELS[model_name].coordinates))
    assert np.max(np.abs(compiled.rows[:, states] - reference.rows[:, states])) <= 1e-10
    # the recorded columns (reactions) are computed by other code on each side (a stacked
    # np.linalg.solve here): the same to 1e-9 of the value
    np.testing.assert_allclose(compiled.rows, reference.rows, rtol=1e-9, atol=1e-9)


RK_METHODS = ["RK45", "DOP853", "RK23"]
# RK23 at rtol 1e-10 takes up to 14,000 steps a simulated second: over 0.5 s it takes 900 to
# 6,900 steps a model, more than RK45 over 20 s (336 to 5,939)
HORIZON = {"RK45": 20.0, "DOP853": 20.0, "RK23": 0.5}


@pytest.mark.parametrize("method", RK_METHODS)
@pytest.mark.parametrize("model_name", list(MODELS))
def test_identical_steps_on_both_backends(model_name, method):
    """Issue 12's "identical steps on both backends", for every explicit method both have
    on every model: every step recorded over 20 s (RK23: 0.5 s) at rtol 1e-10 (atol 1e-13), the two
    backends take the same steps, max |dt| <= 1e-12 over the step times and max |dx| <=
    1e-10 over the states (measured: 0, bit for bit, on the chaotic double pendulum too).
    The scipy backend's steppers do CyRK's floating-point operations and both right-hand
    sides do the same ones (docs/compiled.md)."""
    every_step = dict(model=model_name, method=method, **(TIGHT | {"duration": HORIZON[method]}))
    reference = simulate(Run(backend="scipy", **every_step))
    compiled = simulate(Run(backend="cyrk", **every_step))
    assert compiled.status == reference.status == "ok"
    assert compiled.stats["steps"] == reference.stats["steps"] > 50
    assert compiled.stats["nfev"] == reference.stats["nfev"]
    assert compiled.rows.shape == reference.rows.shape == (reference.stats["steps"] + 1, len(reference.fields))
    assert reference.rows[1, 0] == compiled.rows[1, 0]  # the shared first step
    assert reference.rows[-1, 0] == compiled.rows[-1, 0] == HORIZON[method]
    states = slice(1, 1 + 2 * len(MODELS[model_name].coordinates))
    assert np.max(np.abs(compiled.rows[:, 0] - reference.rows[:, 0])) <= 1e-12
    assert np.max(np.abs(compiled.rows[:, states] - reference.rows[:, states])) <= 1e-10


@pytest.mark.parametrize("method", ["RK45", "RK23", "DOP853"])
@pytest.mark.parametrize("model_name", list(MODELS))
def test_the_first_step_rule_is_scipys(model_name, method):
    # an independent implementation of the same rule: scipy's, when it chooses itself
    from scipy.integrate import DOP853, RK23, RK45

    from simulate.backends.first_step import first_step

    model = MODELS[model_name]
    p = model.parameter_vector({})
    formulation = FORMULATIONS["acceleration"](model, p)
    y0 = model.consistent_initial_state(p, {})
    solver = {"RK45": RK45, "RK23": RK23, "DOP853": DOP853}[method](formulation.rhs, 0.0, y0, 50.0,
                                                                   rtol=1e-8, atol=1e-11)
    solver.step()
    ours = first_step(formulation.rhs, y0, 50.0, method=method, rtol=1e-8, atol=1e-11)
    assert solver.step_size == pytest.approx(ours, rel=1e-12)


def test_every_step_is_recorded_like_scipy():
    run = dict(model="vehicle", rtol=1e-6, atol=1e-9, duration=30.0)
    reference, compiled = simulate(Run(backend="scipy", **run)), simulate(Run(backend="cyrk", **run))
    assert len(compiled.rows) == len(reference.rows) == reference.stats["steps"] + 1
    # 1e-9 of the value: the double pendulum's link tensions reach ~60 N, and it is chaotic
    np.testing.assert_allclose(compiled.rows, reference.rows, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("formulation,message", [("ggl", "DAE"), ("rattle", "a fixed-step method")])
def test_refuses_what_it_cannot_integrate(formulation, message):
    with pytest.raises(UsageError, match=message):
        simulate(Run(formulation=formulation, backend="cyrk"))


def test_unknown_method_is_refused():
    with pytest.raises(UsageError, match="unknown method 'LSODA'"):
        simulate(Run(backend="cyrk", method="LSODA"))


def test_numerical_failure_is_an_outcome():
    # the mass at the pivot: G = [x, y] = 0, the augmented system is singular: the
    # first-step rule, which both backends evaluate first, finds it
    model = MODELS["pendulum"]
    formulation = FORMULATIONS["acceleration"](model, model.parameter_vector({}))
    samples = []
    outcome = cyrk_backend.integrate(formulation, np.array([0.0, 0.0, 1.0, 0.0]), 1.0, method="RK45", rtol=1e-6,
                                     atol=1e-9, on_samples=lambda t, y: samples.append((t, y)))
    assert outcome.status == "failed" and "singular at t=0" in outcome.reason
    reference = scipy_ivp.integrate(formulation, np.array([0.0, 0.0, 1.0, 0.0]), 1.0, method="RK45", rtol=1e-6,
                                    atol=1e-9, on_samples=lambda t, y: samples.append((t, y)))
    assert outcome.reason == reference.reason and samples == []  # as on scipy: before the first sample


def test_cli_records_with_the_compiled_backend(cli, tmp_path):
    import analyze

    out = tmp_path / "fast.mcap"
    done = cli("simulate", "pendulum", "--backend", "cyrk", "--rtol", "1e-8", "--out", str(out))
    assert done.returncode == 0, done.stderr
    run = analyze.load(out)
    assert run.metadata["backend"] == "cyrk" and run.metadata["status"] == "ok"
    refused = cli("simulate", "pendulum", "--backend", "cyrk", "--formulation", "ggl", "--out", str(out))
    assert refused.returncode == 2 and "is a DAE, which backend 'cyrk' does not integrate" in refused.stderr


def test_a_second_process_loads_the_kernel_from_the_cache():
    # the kernel is a copy of one template with its own name, not a closure: a closure's
    # cache key would change in every process (see simulate.kernels.templates)
    script = ("from simulate.kernels.templates import rhs_address, _kernels; from simulate.models import MODELS;"
              "rhs_address(MODELS['vehicle'], 'baumgarte'); print(_kernels[('vehicle', 'baumgarte')].cache_hits)")
    hits = [subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout.strip()
            for _ in range(2)]
    assert hits[1] == "1"


@pytest.mark.slow  # ~30 s: scipy at rtol 1e-10, and fresh processes with and without a cache
def test_backends_benchmark_runs_and_reports_each_row():
    from benchmarks import backends

    rows = backends.run(quick=True)  # it checks both backends take the same steps first
    assert [r["benchmark"] for r in rows][:2] == ["time per step, cyrk, pendulum", "time per step, pysolve_ivp, pendulum"]
    assert {"cyrk once per process, no cache", "cyrk once per process, cached"} <= {r["benchmark"] for r in rows}
    assert all(r["driftlab"] > 0 and r["baseline"] > 0 and r["ratio"] > 0 for r in rows)


def test_other_backends_never_import_numba():
    # a default (scipy) run must not pay numba's ~0.5 s import, let alone a compilation
    script = ("import sys; from simulate import Run, simulate; simulate(Run(duration=0.1));"
              "print('numba' in sys.modules, 'CyRK' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["False", "False"]


def test_velocity_naive_stops_with_the_same_diagnosis_as_scipy():
    reference = simulate(Run(formulation="velocity-naive", backend="scipy"))
    compiled = simulate(Run(formulation="velocity-naive", backend="cyrk"))
    assert compiled.status == reference.status == "failed" and "is singular" in compiled.reason
    assert compiled.reason == reference.reason and compiled.stats == reference.stats
    assert len(compiled.rows) == len(reference.rows) == 0


def test_a_run_is_interrupted_part_way_and_keeps_its_steps():
    """The solve runs on a thread; progress comes while it runs, and an ``Interrupted`` from
    the progress callback stops CyRK at its next evaluation (10^5 s would take ~10 s)."""
    from simulate.errors import Interrupted

    model = MODELS["pendulum"]
    formulation = FORMULATIONS["acceleration"](model, model.parameter_vector({}))
    reached, samples = [], []

    def on_progress(t):
        reached.append(t)
        if t > 0:
            raise Interrupted("SIGINT")

    outcome = cyrk_backend.integrate(formulation, model.consistent_initial_state(model.parameter_vector({}), {}),
                                     1e5, method="RK45", rtol=1e-10, atol=1e-13, on_progress=on_progress,
                                     on_samples=lambda t, y: samples.append((t, y)))
    t = np.concatenate([block for block, _ in samples])
    y = np.concatenate([block for _, block in samples])
    assert outcome.status == "interrupted" and outcome.reason.startswith("interrupted by SIGINT at t=")
    assert 0 < t[-1] < 1e4 and np.all(np.diff(t) > 0) and np.isfinite(y).all()
    assert abs(t[-1] - reached[-1]) < 1.0  # it stopped where the progress report saw it (steps ~0.01 s)
    assert len(t) <= outcome.stats["steps"] + 1 and outcome.stats["nfev"] >= 6 * (len(t) - 1)


def test_an_interrupted_run_on_a_grid_records_the_grid_up_to_the_stop():
    # CyRK keeps no dense output of a stopped solve: the backend solves again to the last
    # grid time passed. The samples are on the grid and on the pendulum's circle (np.empty's
    # zeros were recorded before)
    from simulate.errors import Interrupted

    model = MODELS["pendulum"]
    formulation = FORMULATIONS["acceleration"](model, model.parameter_vector({}))
    samples = []

    def on_progress(t):
        if t > 0:
            raise Interrupted("SIGINT")

    outcome = cyrk_backend.integrate(formulation, model.consistent_initial_state(model.parameter_vector({}), {}),
                                     1e5, method="RK45", rtol=1e-10, atol=1e-13, on_progress=on_progress,
                                     sample_dt=0.1, on_samples=lambda t, y: samples.append((t, y)))
    t = np.concatenate([block for block, _ in samples])
    y = np.concatenate([block for _, block in samples])
    assert outcome.status == "interrupted" and len(t) > 10
    np.testing.assert_array_equal(t, np.arange(len(t)) * 0.1)
    np.testing.assert_allclose(y[:, 0] ** 2 + y[:, 1] ** 2, 1.0, atol=1e-5)  # acceleration drifts ~1e-6


def test_the_grids_last_point_past_the_end_by_a_rounding_is_sampled():
    # 9 * 1e-3 is 0.009000000000000001, past the run's end 0.009: CyRK's dense output refuses
    # it, so it is taken at the end (np.empty's memory was recorded there before)
    run = dict(duration=0.009, sample_dt=1e-3)
    reference, compiled = simulate(Run(backend="scipy", **run)), simulate(Run(backend="cyrk", **run))
    assert compiled.rows.shape == reference.rows.shape == (10, len(reference.fields))
    np.testing.assert_allclose(compiled.rows[:, 1:5], reference.rows[:, 1:5], rtol=0, atol=1e-13)


def test_a_failed_run_on_a_grid_records_scipys_grid_up_to_the_failure():
    # the pendulum at a loose atol drifts into its pivot and the step size collapses at
    # t = 331 s on both backends: the same grid, equal to round-off but in the solve's last
    # (cut) step, whose point is within the integration error
    run = dict(model="pendulum", rtol=1e-11, atol=1e-2, duration=400.0, sample_dt=0.5)
    reference, compiled = simulate(Run(backend="scipy", **run)), simulate(Run(backend="cyrk", **run))
    assert compiled.status == reference.status == "failed"
    assert compiled.rows.shape == reference.rows.shape and compiled.rows[-1, 0] == reference.rows[-1, 0] == 331.0
    states = slice(1, 5)
    assert np.max(np.abs(compiled.rows[:-1, states] - reference.rows[:-1, states])) < 1e-12
    assert np.max(np.abs(compiled.rows[-1, states] - reference.rows[-1, states])) < 1e-2


@pytest.mark.parametrize("package,version,run", [
    ("CyRK", "0.21.0", dict(backend="cyrk")),
    ("scipy", "1.16.2", dict(formulation="projection")),
])
def test_private_interfaces_refuse_an_untested_version_in_one_line(monkeypatch, package, version, run):
    # the ctypes call into CyRK's C API, and projection's writes into scipy's solvers, rely on
    # internals: another version is refused before anything runs, naming the one installed
    from simulate import backends

    installed = backends.installed_version
    monkeypatch.setattr(backends, "installed_version", lambda name: version if name == package else installed(name))
    with pytest.raises(UsageError) as refused:
        simulate(Run(duration=0.1, **run))
    message = str(refused.value)
    assert f"this is {package} {version}" in message and "tested with" in message and "\n" not in message
