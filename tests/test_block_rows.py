"""Per-sample quantities (reactions, residuals, extras) computed over blocks of samples
equal the ones computed sample by sample, to round-off: from a model's batch functions
(``model.batch``: written here by hand for the pendulum and the vehicle, from their
equations in the models' docstrings, independently of the scalar functions) and from
the compiled formulation (``--backend cyrk``)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from simulate.formulations import get_formulation
from simulate.models import MODELS
from simulate.run import DEFAULT_BACKEND, Run, _Prepared, simulate


def _pendulum_batch():
    length, mass, g = 0, 1, 2

    def constraint_matrix(t, Q, p):
        return Q[:, None, :]  # G = [x, y]

    return SimpleNamespace(
        mass_matrix=lambda Q, p: np.broadcast_to(p[mass] * np.eye(2), (len(Q), 2, 2)),
        forces=lambda t, Q, V, p: np.column_stack((np.zeros(len(Q)), np.full(len(Q), p[mass] * p[g]))),
        constraint_matrix=constraint_matrix,
        gamma=lambda t, Q, V, p: -np.sum(V * V, axis=1, keepdims=True),
        physical_reactions=lambda t, Q, V, LAM, p: -LAM * np.hypot(Q[:, :1], Q[:, 1:]),  # R = -lam r
        residual_values=lambda t, Q, V, p: np.column_stack((np.sum(Q * Q, axis=1) - p[length] ** 2,
                                                            np.sum(Q * V, axis=1))),
        extra_values=lambda t, Q, V, p: (0.5 * p[mass] * np.sum(V * V, axis=1) - p[mass] * p[g] * Q[:, 1])[:, None],
    )


def _vehicle_batch():
    wheelbase, mass, drag, mean, amplitude, frequency, drive = range(7)

    def driver(t, p):
        w = p[frequency]
        return p[mean] + p[amplitude] * np.sin(w * t), p[amplitude] * w * np.cos(w * t), np.full(len(t), p[drive])

    def constraint_matrix(t, Q, p):
        alpha, _, _ = driver(t, p)
        theta, half = Q[:, 2], np.full(len(t), 0.5 * p[wheelbase])
        rear = np.column_stack((np.sin(theta), np.cos(theta), half))
        front = np.column_stack((np.sin(theta + alpha), np.cos(theta + alpha), -half * np.cos(alpha)))
        return np.stack((rear, front), axis=1)

    def forces(t, Q, V, p):
        _, _, force = driver(t, p)
        c_speed = p[drag] * np.hypot(V[:, 0], V[:, 1])
        theta = Q[:, 2]
        return np.column_stack((force * np.cos(theta) - c_speed * V[:, 0],
                                -force * np.sin(theta) - c_speed * V[:, 1], np.zeros(len(t))))

    def gamma(t, Q, V, p):
        # d/dt (G v) = G dv/dt + (dG/dt) v: the rows of -(dG/dt) v
        alpha, rate, _ = driver(t, p)
        theta, vx, vy, omega = Q[:, 2], V[:, 0], V[:, 1], V[:, 2]
        front = theta + alpha
        return np.column_stack(((-np.cos(theta) * vx + np.sin(theta) * vy) * omega,
                                (-np.cos(front) * vx + np.sin(front) * vy) * (omega + rate)
                                - 0.5 * p[wheelbase] * np.sin(alpha) * omega * rate))

    def mass_matrix(Q, p):
        M = np.zeros((len(Q), 3, 3))
        M[:, 0, 0] = M[:, 1, 1] = p[mass]
        return M

    return SimpleNamespace(
        mass_matrix=mass_matrix, forces=forces, constraint_matrix=constraint_matrix, gamma=gamma,
        physical_reactions=lambda t, Q, V, LAM, p: LAM,  # the multipliers are the wheel reactions
        residual_values=lambda t, Q, V, p: np.einsum("skn,sn->sk", constraint_matrix(t, Q, p), V),
        extra_values=lambda t, Q, V, p: np.column_stack((np.hypot(V[:, 0], V[:, 1]), *driver(t, p))),
    )


BATCHES = {"pendulum": _pendulum_batch, "vehicle": _vehicle_batch}


class _WithBatch:
    """A model with batch functions of the test's (the models' own may not have any yet)."""

    def __init__(self, model, batch):
        self._model, self.batch = model, batch

    def __getattr__(self, name):
        return getattr(self._model, name)


CASES = [("pendulum", "acceleration", {}), ("pendulum", "baumgarte", {"omega": 3.5, "zeta": 0.7}),
         ("pendulum", "projection", {}), ("pendulum", "velocity", {}), ("pendulum", "ggl", {}),
         ("vehicle", "acceleration", {}), ("vehicle", "baumgarte", {"omega": 3.5, "zeta": 0.7}),
         ("vehicle", "velocity", {}), ("pendulum", "rattle", {}),
         ("vehicle", "lagrange-dalembert", {})]


def _states(model_name):
    """Times and states of a real run, and off-manifold ones (baumgarte's feedback then matters)."""
    run = simulate(Run(model=model_name, duration=5.0, sample_dt=0.01, parameters=_parameters(model_name)))
    width = 1 + 2 * len(MODELS[model_name].coordinates)
    t, y = run.rows[:, 0], run.rows[:, 1:width]
    rng = np.random.default_rng(3)
    return np.concatenate((t, rng.uniform(0, 10, 200))), np.vstack((y, rng.normal(size=(200, width - 1))))


def _parameters(model_name):  # away from the defaults, so that a parameter read wrongly shows
    return {prm.name: prm.default * 1.3 + 0.1 for prm in MODELS[model_name].parameters}


def _reference(formulation: str) -> str:
    """The reference backend of the formulation's kind (not cyrk, whose rows are compiled)."""
    return DEFAULT_BACKEND[get_formulation(formulation).kind]


@pytest.mark.parametrize("model_name,formulation,options", CASES)
def test_block_wise_rows_from_batch_functions_equal_per_sample_rows(model_name, formulation, options):
    prepared = _Prepared(Run(model=model_name, formulation=formulation, formulation_options=options,
                             parameters=_parameters(model_name), backend=_reference(formulation)))
    prepared.model = _WithBatch(prepared.model, BATCHES[model_name]())
    t, y = _states(model_name)
    block = prepared._batch_rows(prepared.model.batch, t, y)
    assert block is not None  # the formulation has a block-wise form
    np.testing.assert_allclose(block, prepared._rows_one_by_one(t, y), rtol=1e-11, atol=1e-11)
    np.testing.assert_array_equal(prepared.sample_rows(t, y), block)  # and sample_rows takes it


def test_without_a_block_wise_form_the_rows_are_taken_one_by_one():
    prepared = _Prepared(Run(formulation="velocity-naive", formulation_options={"on_singular": "lstsq"}))
    prepared.model = _WithBatch(prepared.model, _pendulum_batch())
    t, y = _states("pendulum")
    assert prepared._batch_rows(prepared.model.batch, t, y) is None
    np.testing.assert_array_equal(prepared.sample_rows(t, y), prepared._rows_one_by_one(t, y))


def test_a_singular_block_falls_back_to_the_sample_that_says_where():
    from simulate.errors import NumericalFailure

    prepared = _Prepared(Run(backend="scipy"))
    prepared.model = _WithBatch(prepared.model, _pendulum_batch())
    t, y = np.array([0.0, 0.5]), np.array([[0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0]])  # the mass at the pivot
    with pytest.raises(NumericalFailure, match="singular at t=0.5"):
        prepared.sample_rows(t, y)


@pytest.mark.parametrize("model_name,formulation,options",
                         [(m, f, o) for m in MODELS for f, o in (("acceleration", {}),
                                                                 ("baumgarte", {"omega": 3.5, "zeta": 0.7}),
                                                                 ("velocity-naive", {"on_singular": "lstsq"}))])
def test_compiled_block_rows_equal_per_sample_rows(model_name, formulation, options):
    pytest.importorskip("CyRK")
    prepared = _Prepared(Run(model=model_name, formulation=formulation, formulation_options=options,
                             parameters=_parameters(model_name), backend="cyrk"))
    t, y = _states(model_name)
    compiled = prepared.sample_rows(t, y)
    assert prepared._compiled_rows  # the cyrk backend's compiled rows were used
    np.testing.assert_allclose(compiled, prepared._rows_one_by_one(t, y), rtol=1e-11, atol=1e-11)


def test_the_hand_written_batch_is_the_models_physics():
    # the batch functions above are a second derivation: check them on one state against
    # the closed forms they transcribe (the pendulum's tension at the bottom: m v^2 / l + m g)
    batch, p = _pendulum_batch(), MODELS["pendulum"].parameter_vector({})
    prepared = _Prepared(Run(initial_state={"vx": 2.0}))
    rows = prepared._batch_rows(batch, np.array([0.0]), prepared.y0[None, :])
    assert rows[0, prepared.model.fields.index("R")] == pytest.approx(p[1] * 4.0 / p[0] + p[1] * p[2], rel=1e-14)
    assert math.isclose(rows[0, prepared.model.fields.index("energy")], 0.5 * 4.0 - 9.81 * 1.0, rel_tol=1e-14)


def test_negative_intervals_found_block_wise_are_the_runs_of_the_whole_sequence():
    from simulate.run import SignWatch

    model = MODELS["pendulum"]
    column = model.fields.index("R")
    rng = np.random.default_rng(5)
    values = np.repeat(rng.choice([-1.0, 1.0, np.nan], size=300, p=[0.45, 0.45, 0.1]), rng.integers(1, 4, 300))
    rows = np.zeros((len(values), len(model.fields)))
    rows[:, 0], rows[:, column] = np.arange(len(values)) * 0.5, values
    watch = SignWatch(model)
    cuts = np.sort(rng.choice(np.arange(1, len(values)), size=40, replace=False))
    for block in np.split(rows, cuts):
        watch.update(block)
    runs, start = [], None  # the runs of negative values, directly
    for i, value in enumerate(values):
        if value < 0 and start is None:
            start = i
        if not value < 0 and start is not None:
            runs.append([start * 0.5, (i - 1) * 0.5])
            start = None
    if start is not None:
        runs.append([start * 0.5, (len(values) - 1) * 0.5])
    assert watch.intervals["R"] == runs and len(runs) > 20
