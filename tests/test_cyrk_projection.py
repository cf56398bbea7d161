"""``projection`` on the compiled backend (``--backend cyrk``): driftlab's own compiled RK45
loop with the projection after every step (``simulate.kernels.projection``), against the
scipy backend's Python loop, whose stepping is derived separately (scipy's ``OdeSolver``);
the correction itself is one source in two forms (``formulations.projection.correction``),
held to the same bits here.

The kernels are compiled once per model and cached on disk: the first process pays about
20 s a model, so these tests use few models.
"""

import dataclasses
import re

import numpy as np
import pytest

pytest.importorskip("numba")

from analyze.text import number  # noqa: E402
from simulate import Run, simulate  # noqa: E402
from simulate.backends import cyrk_backend, cyrk_projection, scipy_ivp  # noqa: E402
from simulate.errors import Interrupted, UsageError  # noqa: E402
from simulate.formulations import FORMULATIONS  # noqa: E402
from simulate.models import MODELS  # noqa: E402

SETTINGS = dict(formulation="projection", duration=20.0, rtol=1e-8, atol=1e-10)


def _both(model, **settings):
    run = SETTINGS | {"model": model} | settings
    return simulate(Run(backend="cyrk", **run)), simulate(Run(backend="scipy", **run))


@pytest.mark.parametrize("model", ["pendulum", "double-pendulum", "knife-edge"])
def test_the_compiled_loop_takes_the_scipy_steps(model):
    """Holonomic, chaotic and non-holonomic: the same steps and evaluations as the scipy
    backend, the recorded samples (projected from the dense output) equal to round-off."""
    compiled, reference = _both(model, sample_dt=0.1)
    assert compiled.status == reference.status == "ok"
    assert compiled.stats == reference.stats and compiled.stats["corrections"] == compiled.stats["steps"] > 100
    rows, expected = np.asarray(compiled.rows), np.asarray(reference.rows)
    assert rows.shape == expected.shape == (201, len(MODELS[model].fields))
    np.testing.assert_array_equal(rows[:, 0], expected[:, 0])  # the grid
    # the double pendulum is chaotic: 20 s multiply round-off by ~1e4
    np.testing.assert_allclose(rows, expected, rtol=0, atol=1e-9 * max(1.0, np.max(np.abs(expected))))


def test_every_step_is_on_the_manifold():
    """Every accepted step recorded, each projected: the pendulum's constraints, recomputed
    here from the recorded states, at round-off, and the cable length independent of the
    integrator's tolerance."""
    compiled, reference = _both("pendulum", rtol=1e-5, atol=1e-8, duration=50.0)
    assert len(compiled.rows) == compiled.stats["steps"] + 1 == reference.stats["steps"] + 1
    names = MODELS["pendulum"].fields
    rows = np.asarray(compiled.rows)
    x, y, vx, vy = (rows[:, names.index(name)] for name in ("x", "y", "vx", "vy"))
    assert np.max(np.abs(x**2 + y**2 - 1.0)) <= 1e-14
    assert np.max(np.abs(x * vx + y * vy)) <= 1e-13


def test_small_blocks_change_nothing(monkeypatch):
    """A kernel call ends after a few steps, or with the outputs full in the middle of a
    step's grid points (the rest come first in the next call): the same samples as in
    one call."""
    whole, _ = _both("knife-edge", sample_dt=0.01, duration=5.0)
    monkeypatch.setattr(cyrk_projection, "BLOCK_STEPS", 3)
    monkeypatch.setattr(cyrk_projection, "BLOCK_SAMPLES", 2)  # fewer than a step's grid points
    pieces, _ = _both("knife-edge", sample_dt=0.01, duration=5.0)
    np.testing.assert_array_equal(np.asarray(pieces.rows), np.asarray(whole.rows))
    assert pieces.stats == whole.stats


def _integrate(model, duration=1.0, **options):
    formulation = FORMULATIONS["projection"](model, model.parameter_vector({}))
    samples = []
    outcome = cyrk_backend.integrate(formulation, model.consistent_initial_state(formulation.p, {}), duration,
                                     method="RK45", rtol=1e-6, atol=1e-9,
                                     on_samples=lambda t, y: samples.append((t, y)), **options)
    return outcome, samples


def test_an_interruption_between_blocks_keeps_the_samples_so_far(monkeypatch):
    monkeypatch.setattr(cyrk_projection, "BLOCK_STEPS", 10)
    reached = []

    def stop_after_two_blocks(t):
        reached.append(t)
        if len(reached) == 2:
            raise Interrupted("SIGINT")

    outcome, samples = _integrate(MODELS["pendulum"], duration=10.0, on_progress=stop_after_two_blocks)
    assert outcome.status == "interrupted" and f"at t={number(reached[-1])}" in outcome.reason
    times = np.concatenate([t for t, _ in samples])
    assert times.size == 1 + 20 and times[-1] == reached[-1] < 10.0 and outcome.stats["steps"] == 20


def forces_turning_nan(t, _q, _v, _p):  # the pendulum's, NaN after t = 0.3 (as an overflow would be)
    return np.array((0.0, _p[2] * _p[1] * (np.nan if t > 0.3 else 1.0)))


def test_a_non_finite_force_fails_the_run_as_on_scipy():
    # its own name: the compiled kernels are kept (and cached) per model name
    model = dataclasses.replace(MODELS["pendulum"], name="pendulum-turning-nan", forces=forces_turning_nan)
    outcome, samples = _integrate(model)
    formulation = FORMULATIONS["projection"](model, model.parameter_vector({}))
    reference = scipy_ivp.integrate(formulation, model.consistent_initial_state(formulation.p, {}), 1.0,
                                    method="RK45", rtol=1e-6, atol=1e-9, on_samples=lambda t, y: None)
    assert outcome.status == reference.status == "failed"
    for reason in (outcome.reason, reference.reason):  # at the same t to round-off (not the same arithmetic)
        found = re.fullmatch(r"RK45 gave up at t=(\S+): Required step size is less than spacing between numbers\.",
                             reason)
        assert found and float(found[1]) == pytest.approx(0.3, abs=1e-12)
    states = np.concatenate([y for _, y in samples])
    assert np.all(np.isfinite(states)) and len(states) > 1


def test_a_singular_start_fails_in_one_line_on_both_backends():
    model = MODELS["pendulum"]
    formulation = FORMULATIONS["projection"](model, model.parameter_vector({}))
    for backend in (cyrk_backend, scipy_ivp):  # the mass at the pivot: G = [x, y] = 0
        outcome = backend.integrate(formulation, np.array([0.0, 0.0, 1.0, 0.0]), 1.0, method="RK45", rtol=1e-6,
                                    atol=1e-9, on_samples=lambda t, y: None)
        assert outcome.status == "failed" and outcome.reason == "the projection's linear system is singular at t=0"


def test_other_methods_and_a_missing_numba_are_refused(monkeypatch):
    with pytest.raises(UsageError, match="projection' with RK45 only, not 'DOP853'"):
        simulate(Run(formulation="projection", backend="cyrk", method="DOP853"))
    import importlib.util
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "numba" else real(name, *a))
    with pytest.raises(UsageError, match=r"needs numba for formulation 'projection': pip install 'driftlab\[fast\]'"):
        simulate(Run(formulation="projection", backend="cyrk"))


def test_the_cli_records_projection_on_the_compiled_backend(cli, tmp_path):
    import analyze

    out = tmp_path / "projected.mcap"
    done = cli("simulate", "pendulum", "--formulation", "projection", "--backend", "cyrk", "--rtol", "1e-8",
               "--out", str(out))
    assert done.returncode == 0, done.stderr
    run = analyze.load(out)
    assert run.metadata["backend"] == "cyrk" and run.metadata["status"] == "ok"
    assert np.max(np.abs(run.data["position_residual"])) <= 1e-14


@pytest.mark.parametrize("model", ["pendulum", "double-pendulum", "vehicle"])
def test_the_compiled_correction_is_the_python_one_to_the_bit(model):
    """One source (formulations.projection's correction), two forms: the Python formulation's
    and the compiled loop's correct a state off the manifold to the same bits, and onto it
    (holonomic, chaotic, non-holonomic)."""
    from simulate.kernels.projection import compiled_correction

    declared = MODELS[model]
    formulation = FORMULATIONS["projection"](declared, declared.parameter_vector({}))
    compiled, p = compiled_correction(declared), np.array(formulation.p)
    rng = np.random.default_rng(11)
    start = declared.consistent_initial_state(formulation.p, {})
    for scale in (1e-9, 1e-6, 1e-3):
        state = start + scale * rng.normal(size=start.size)
        expected = formulation.project(0.5, state)
        corrected = state.copy()
        assert compiled(0.5, corrected[:formulation.n], corrected[formulation.n:], p) == 0
        assert corrected.view(np.int64).tolist() == expected.view(np.int64).tolist()
        q, v = expected[:formulation.n].tolist(), expected[formulation.n:].tolist()
        G = declared.constraint_matrix(0.5, q, formulation.p)
        assert np.max(np.abs(G @ expected[formulation.n:])) <= 1e-12 * max(1.0, np.max(np.abs(v)))
        if declared.phi is not None:
            assert np.max(np.abs(declared.phi(q, formulation.p))) <= 1e-12
