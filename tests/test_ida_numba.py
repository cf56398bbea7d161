"""``--backend ida-numba``: IDA with ggl's and velocity's residual compiled by numba,
against the Python residual and the ``ida`` backend.

The kernels are compiled once per process (``simulate.kernels.templates`` keeps them) and loaded
from numba's disk cache after the first process; the first test to build one pays its
compilation (a second or two per model and formulation).
"""

import dataclasses
import importlib.util
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")  # a dependency of driftlab (CI runs these)

from analyze.text import number  # noqa: E402
from simulate import Run, simulate  # noqa: E402
from simulate.backends import ida_numba  # noqa: E402
from simulate.kernels.templates import dae_residual_function  # noqa: E402
from simulate.errors import Interrupted, UsageError  # noqa: E402
from simulate.formulations import FORMULATIONS  # noqa: E402
from simulate.models import MODELS, get_model  # noqa: E402
from simulate.run import _Prepared, check  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PENDULUM = MODELS["pendulum"]

# a user's model with both kinds of constraint, which no built-in one has: ggl's phi row
# for the plane and its mu = 0 row for the blade
SKATE = '''
    """A skate held on the plane z = 0 (holonomic) that cannot slide across its blade (not)."""
    import sympy as sp

    from simulate.models.builder import Mechanism

    m = Mechanism("plane-skate", "a skate held on the plane z = 0 that cannot slide across its blade")
    mass = m.parameter("mass", 1.0, "mass", unit="kg", positive=True)
    J = m.parameter("inertia", 0.5, "moment of inertia about z", unit="kg m^2", positive=True)
    g = m.parameter("g", 9.81, "gravitational acceleration", unit="m/s^2")
    slope = m.parameter("slope", 0.3, "gravity's tilt towards +x", unit="rad")
    x, vx = m.coordinate("x", "vx", unit="m")
    y, vy = m.coordinate("y", "vy", unit="m")
    z, vz = m.coordinate("z", "vz", unit="m")
    theta, omega = m.coordinate("theta", "omega", unit="rad")
    m.mass_matrix(sp.diag(mass, mass, mass, J))
    m.forces([mass * g * sp.sin(slope), 0, -mass * g * sp.cos(slope), 0])
    m.holonomic("plane", z, reaction="N", unit="m")
    m.nonholonomic("blade", [-sp.sin(theta), sp.cos(theta), 0, 0], reaction="R")
    m.extra("energy", mass * (vx**2 + vy**2 + vz**2) / 2 + J * omega**2 / 2
            - mass * g * (sp.sin(slope) * x - sp.cos(slope) * z), unit="J", conserved=True)
    m.initial_state(x=0, y=0, z=0, theta=0, vx=1, vy=0, vz=0, omega=1)
    m.run_defaults(duration=5.0, rtol=1e-6, atol=1e-9)
    m.draw(points={"contact": (x, y)}, bodies=["contact"], trails=["contact"], size=1, y_down=False)
    MODEL = m
'''


@pytest.fixture(scope="module")
def skate_file(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("skate") / "skate.py"
    path.write_text(textwrap.dedent(SKATE))
    return str(path)


def _cases():
    """(model name or file, formulation) for every model each DAE formulation takes."""
    models = [*MODELS, "examples/spherical_pendulum.py", "skate"]
    return [(name, formulation) for name in models for formulation in ida_numba.FORMULATIONS
            if name not in MODELS or not FORMULATIONS[formulation].refusal(MODELS[name])]


@pytest.mark.parametrize("model_name,formulation_name", _cases())
def test_compiled_residual_is_the_formulations(model_name, formulation_name, skate_file):
    # random (t, Y, dY/dt) and parameters away from their defaults, so that a wrong row,
    # a transposed G or a wrong parameter shows; the same to round-off (numpy's products
    # on one side, loops on the other)
    model = get_model(skate_file if model_name == "skate" else str(ROOT / model_name) if "/" in model_name
                      else model_name)
    values = {prm.name: prm.default * 1.3 + 0.1 for prm in model.parameters}
    formulation = FORMULATIONS[formulation_name](model, model.parameter_vector(values))
    residual = dae_residual_function(formulation)
    rng = np.random.default_rng(11)
    for _ in range(20):
        t, Y, Yp = rng.uniform(0, 10), rng.normal(size=formulation.size), rng.normal(size=formulation.size)
        expected, compiled = np.full(formulation.size, np.nan), np.full(formulation.size, np.nan)
        formulation.residual(t, Y, Yp, expected)
        assert residual(t, Y, Yp, compiled) is True
        assert np.max(np.abs(compiled - expected)) <= 1e-12 * max(1.0, np.max(np.abs(expected)))


def test_the_compiled_residual_says_when_it_is_not_finite():
    formulation = FORMULATIONS["velocity"](PENDULUM, PENDULUM.parameter_vector({}))
    residual, res = dae_residual_function(formulation), np.empty(formulation.size)
    Y, Yp = np.ones(formulation.size), np.ones(formulation.size)
    assert residual(0.0, Y, Yp, res) is True
    Yp[0] = np.inf  # only dx/dt - vx is then infinite
    assert residual(0.0, Y, Yp, res) is False and np.isinf(res[0]) and np.isfinite(res[1:]).all()


def _reference(duration: float) -> np.ndarray:
    """The pendulum's states on a 0.1 s grid, far more accurate than the runs compared:
    DOP853 at rtol 1e-12 (its index-1 drift over 20 s is of that order)."""
    run = Run(model="pendulum", formulation="acceleration", method="DOP853", rtol=1e-12, atol=1e-14,
              duration=duration, sample_dt=0.1)
    return simulate(run).rows[:, 1:5]


@pytest.mark.parametrize("formulation", ["ggl", "velocity"])
def test_a_run_agrees_with_the_same_run_on_ida(formulation):
    settings = dict(model="pendulum", formulation=formulation, rtol=1e-8, duration=20.0, sample_dt=0.1)
    python, compiled = simulate(Run(backend="ida", **settings)), simulate(Run(backend="ida-numba", **settings))
    assert python.status == compiled.status == "ok"
    assert python.rows.shape == compiled.rows.shape == (201, len(python.fields))
    # the same equations, so the same accuracy; not the same steps (the residuals differ
    # by round-off, and IDA's step choices with them), so the same only to within the
    # integration error: at rtol 1e-8 over 20 s, 1.3e-7 to 5.3e-7 on either backend
    # (measured; from rtol 1e-7 to 3e-9 the error of one backend was 0.3 to 4 times the other's)
    truth = _reference(20.0)
    for computed in (python, compiled):
        assert np.max(np.abs(computed.rows[:, 1:5] - truth)) < 1e-6
    assert np.max(np.abs(compiled.rows[:, 1:5] - python.rows[:, 1:5])) < 1e-6
    # the evaluations are counted as on ida: about as many (within 5% measured)
    assert 0.8 < compiled.stats["nfev"] / python.stats["nfev"] < 1.25
    # its constraints are held as well: ggl holds both, velocity G v (phi drifts slowly)
    _residuals_as_small(compiled, python, ("position_residual", "velocity_residual"))
    assert np.max(np.abs(compiled.column("velocity_residual"))) < 1e-8
    if formulation == "ggl":
        assert np.max(np.abs(compiled.column("position_residual"))) < 1e-8


def _residuals_as_small(compiled, python, names):
    """Each recorded residual of ``compiled`` at most a few times ``python``'s (the steps
    differ: 0.8 to 1.5 times measured)."""
    for name in names:
        assert np.max(np.abs(compiled.column(name))) <= 3 * np.max(np.abs(python.column(name))), name


def test_a_user_model_with_both_kinds_of_constraint_runs_as_on_ida(skate_file):
    settings = dict(model=skate_file, formulation="ggl", rtol=1e-8, duration=5.0, sample_dt=0.5)
    python, compiled = simulate(Run(backend="ida", **settings)), simulate(Run(backend="ida-numba", **settings))
    assert python.status == compiled.status == "ok"
    np.testing.assert_allclose(compiled.rows, python.rows, rtol=1e-6, atol=1e-7)
    for name in ("plane_residual", "plane_velocity_residual"):  # z and vz stay 0 (on both: exactly)
        assert np.max(np.abs(compiled.column(name))) < 1e-12, name
    _residuals_as_small(compiled, python, ("blade_residual",))


def test_the_recorded_rows_are_computed_compiled_as_in_python():
    # the index-1 reactions of the DAE formulations, from acceleration's compiled rows
    run = dict(model="double-pendulum", formulation="ggl", duration=1.0)
    compiled, python = _Prepared(Run(backend="ida-numba", **run)), _Prepared(Run(backend="ida", **run))
    rng = np.random.default_rng(3)
    t, y = rng.uniform(0, 10, 50), rng.normal(size=(50, 2 * len(compiled.model.coordinates)))
    assert compiled.rows_release_the_gil and not python.rows_release_the_gil
    np.testing.assert_allclose(compiled.sample_rows(t, y), python._rows_one_by_one(t, y), rtol=1e-11, atol=1e-11)


def _forces_that_turn_nan(t, q, v, p):
    """The pendulum's weight (p: length, mass, g, v0), NaN after t = 0.3, as an overflow would give."""
    return np.array((0.0, p[1] * p[2] if t <= 0.3 else np.nan))


def test_a_residual_that_is_not_finite_fails_the_run_in_one_line():
    model = dataclasses.replace(PENDULUM, name="pendulum-nan-after-0.3", forces=_forces_that_turn_nan, batch=None)
    p = model.parameter_vector({})
    samples = []
    outcome = ida_numba.integrate(FORMULATIONS["ggl"](model, p), model.consistent_initial_state(p, {}), 1.0,
                                  method="IDA", rtol=1e-6, atol=1e-9, on_samples=lambda t, y: samples.append((t, y)))
    assert outcome.status == "failed" and "\n" not in outcome.reason
    assert outcome.reason.startswith("the residual is not finite at t=")
    failed_at = float(outcome.reason.removeprefix("the residual is not finite at t="))
    times, states = np.concatenate([t for t, _ in samples]), np.concatenate([y for _, y in samples])
    # the steps up to t = 0.3 were taken and recorded, none after, and no NaN reached them
    assert 0.25 < times[-1] <= 0.3 <= failed_at and np.isfinite(states).all()  # failed_at: rounded to 6 digits
    assert outcome.stats["nfev"] > 0


def _through_scikit_sundae(monkeypatch):
    """ida-numba's runs as before backends.sundials_api: its compiled residual called from
    Python by scikit-sundae's IDA (the fallback where its libraries are not as expected)."""
    from simulate.backends import sundials_api

    def unavailable():
        raise sundials_api.Unavailable("hidden by the test")
    monkeypatch.setattr(sundials_api, "api", unavailable)


@pytest.mark.parametrize("model, formulation, rtol, duration", [
    ("pendulum", "ggl", 1e-9, 5.0), ("vehicle", "velocity", 1e-7, 5.0), ("heavy-top", "ggl", 1e-6, 0.5),
    ("rolling-disc", "velocity", 1e-8, 0.5)])
def test_ida_calling_the_compiled_residual_from_c_takes_scikit_sundaes_steps(model, formulation, rtol, duration,
                                                                              monkeypatch):
    # the same steps, counts and samples bit for bit, at once (a study's run) and one step a call (progress)
    run = Run(model=model, formulation=formulation, rtol=rtol, duration=duration, backend="ida-numba")
    from_c, progress = simulate(run), []
    stepped = ida_numba.integrate(_Prepared(run).formulation, _Prepared(run).y0, duration, method="IDA", rtol=rtol,
                                  atol=rtol * 1e-3, on_samples=lambda t, y: None, on_progress=progress.append)
    with monkeypatch.context() as patch:
        _through_scikit_sundae(patch)
        python = simulate(run)
    assert from_c.status == python.status == stepped.status == "ok"
    assert from_c.stats == python.stats == stepped.stats and from_c.stats["steps"] > 100
    assert np.array_equal(from_c.rows, python.rows)
    assert len(progress) == from_c.stats["steps"] and progress[-1] == duration


@pytest.mark.parametrize("at_once", [True, False])
@pytest.mark.parametrize("failure", ["residual", "ida"])
def test_a_failure_ends_the_run_as_through_scikit_sundae(failure, at_once, monkeypatch):
    # a residual that turns NaN at t = 0.3, or IDA's own failure (a tolerance it cannot meet)
    model = PENDULUM if failure == "ida" else dataclasses.replace(
        PENDULUM, name="pendulum-nan-after-0.3", forces=_forces_that_turn_nan, batch=None)
    p = model.parameter_vector({})
    rtol, atol = (1e-17, 1e-25) if failure == "ida" else (1e-6, 1e-9)

    def run():
        samples = []
        outcome = ida_numba.integrate(FORMULATIONS["ggl"](model, p), model.consistent_initial_state(p, {}), 1.0,
                                      method="IDA", rtol=rtol, atol=atol, on_samples=lambda t, y: samples.append(y),
                                      on_progress=None if at_once else lambda t: None)
        return outcome, np.concatenate(samples)

    (from_c, c_samples) = run()
    _through_scikit_sundae(monkeypatch)
    (python, python_samples) = run()
    assert (from_c.status, from_c.reason, from_c.stats) == (python.status, python.reason, python.stats)
    assert from_c.status == "failed" and np.array_equal(c_samples, python_samples)
    assert from_c.reason.startswith("IDA failed at t=0: " if failure == "ida" else "the residual is not finite")
    assert len(c_samples) > (0 if failure == "ida" else 10)


def test_progress_is_reported_and_a_stop_is_honoured_as_on_ida():
    formulation = FORMULATIONS["velocity"](PENDULUM, PENDULUM.parameter_vector({}))
    y0 = PENDULUM.consistent_initial_state(formulation.p, {})
    reported = []

    def progress(t):
        reported.append(t)
        if t > 1.0:
            raise Interrupted("a test")

    outcome = ida_numba.integrate(formulation, y0, 10.0, method="IDA", rtol=1e-6, atol=1e-9,
                                  on_samples=lambda t, y: None, on_progress=progress)
    assert outcome.status == "interrupted"
    assert outcome.reason == f"interrupted by a test at t={number(reported[-1])}"
    assert reported == sorted(reported) and 1.0 < reported[-1] < 2.0 and outcome.stats["nfev"] > 0


def test_without_numba_the_backend_is_refused_in_one_line(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "numba" else real(name, *a))
    with pytest.raises(UsageError, match=r"^backend 'ida-numba' needs numba: pip install 'driftlab\[fast\]'") as error:
        check(Run(formulation="ggl", backend="ida-numba"))
    assert "\n" not in str(error.value)
    check(Run(formulation="ggl", backend="ida"))  # the Python residual needs no numba


def test_a_formulation_it_does_not_compile_is_refused():
    with pytest.raises(UsageError, match="is an explicit ODE, which backend 'ida-numba' does not integrate"):
        check(Run(formulation="acceleration", backend="ida-numba"))

    class Index3(FORMULATIONS["velocity"]):  # a DAE formulation simulate.kernels.templates has no residual for
        name = "index-3"

    with pytest.raises(UsageError, match="^backend 'ida-numba' has no compiled formulation 'index-3' "
                                         r"\(it has: ggl, velocity; use --backend ida\)$"):
        ida_numba.refuse(Index3, "IDA")

