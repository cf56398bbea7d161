"""``projection`` compiled: an adaptive Dormand-Prince (RK45) loop of driftlab's own, in
numba, that puts the state back on the constraint manifold after every accepted step
(``backends.cyrk_projection`` runs it; ``--backend cyrk --formulation projection``).

CyRK runs a whole integration in one C++ call with no hook between steps, so it cannot
project. This loop is the scipy backend's (``backends.scipy_ivp`` stepping
``explicit_rk.RK45``, ``formulations.projection``) over the model's compiled functions:
the same tableau, error norm and step-size controller (``dormand_prince``,
``step_control``), the same dense output on a sampling grid with every grid sample
projected, and the projection itself compiled from ``formulations.projection``'s source
(``correction``: a state is corrected to the same bits). The steps are not the same
arithmetic (plain multiply-adds, not CyRK's fused ones), so they agree with the scipy
backend's to within the tolerance, not bit for bit.

The kernel runs a block of steps at a time and writes the recorded samples into arrays;
between blocks Python hands them on, reports progress and may stop the run (as
``backends.fixed_step_numba``). What a block leaves for the next is in arrays the caller
keeps: the state and its derivative, ``clock = [t, next step size, next grid index,
grid points of the last step still to emit (0 or 1)]``, and the last step's stages.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from simulate.formulations.projection import NOT_CONVERGED, SINGULAR, correction
from simulate.kernels import dormand_prince, step_control
from simulate.kernels.abi import kernels_of
from simulate.kernels.steps import fixed_point_done
from simulate.kernels.templates import instantiate, model_namespace, solve_in_place

ERROR_EXPONENT = 1.0 / (dormand_prince.ERROR_ESTIMATOR_ORDER + 1)
C, A, B, E, P = dormand_prince.C, dormand_prince.A, dormand_prince.B, dormand_prince.E, dormand_prince.P
# failure codes of the kernel (backends.cyrk_projection turns them into messages), after the
# correction's own (NOT_CONVERGED, SINGULAR: formulations.projection's)
TOO_SMALL_STEP, NOT_FINITE = 1, 2

_kernels: dict = {}
step_factor = njit(cache=True)(step_control.step_factor)  # the controller explicit_rk calls in Python


def kernel(model, formulation: str = "projection"):
    """The compiled block loop of ``formulation`` (a formulation whose kernels declare this
    ``loop``) on ``model``, built once per process, cached on disk."""
    kernels = kernels_of(formulation)
    key = (model.name, kernels.loop)
    if key not in _kernels:
        namespace = model_namespace(model, kernels) | {name: value for name, value in globals().items()
                                                       if name.isupper()} | {"step_factor": step_factor}
        namespace["_project"] = compiled_correction(model, formulation, namespace)
        for name in ("_derivative", "_emit"):
            namespace[name] = instantiate(globals()[name], namespace, model, kernels.loop, njit)
        _kernels[key] = instantiate(_projection_blocks, namespace, model, kernels.loop, njit)
    return _kernels[key]


def compiled_correction(model, formulation: str = "projection", namespace: dict | None = None):
    """``formulations.projection``'s correction on ``model``, compiled: ``project(t, q, v,
    p)`` in place, 0 or a failure code (``namespace``: the loop's, made here if not given)."""
    kernels = kernels_of(formulation)
    if namespace is None:
        namespace = model_namespace(model, kernels)
    compiled = {"vector": _vector, "matrix": _matrix, "rows": _rows, "solve_in_place": solve_in_place,
                "fixed_point_done": fixed_point_done} | {
        name: namespace[name] for name in ("phi", "mass_matrix", "constraint_matrix")}
    return correction(compiled, namespace["N"], namespace["K"], model.phi is not None,
                      lambda template, globals_: instantiate(template, globals_, model, kernels.loop, njit))


# N, K, N_P, SOLUTION (the acceleration level's augmented solution) and the model functions
# are the globals ``kernel`` gives each copy (simulate.kernels.templates.model_namespace);
# _project is formulations.projection's correction, compiled.
def _derivative(t, y, p, dy):  # pragma: no cover (runs compiled)
    """dy/dt of the acceleration level at ``(t, y)`` into ``dy`` (NaN where its system is singular)."""
    x = SOLUTION(t, y[:N], y[N:], p)  # noqa: F821
    for i in range(N):  # noqa: F821
        dy[i] = y[N + i]  # noqa: F821
        dy[N + i] = x[i]  # noqa: F821


@njit(cache=True)
def _vector(size):
    return np.zeros(size)


@njit(cache=True)
def _matrix(size):
    return np.zeros((size, size))


@njit(cache=True)
def _rows(array):
    return array


def _emit(clock, dt, stop, stages, y_old, t_old, h, p, out_t, out_y, recorded):  # pragma: no cover (runs compiled)
    """The grid points ``k dt <= stop`` from ``clock[2]`` on, from the last step's dense
    output, each projected, into the outputs until they are full: (recorded, failure code)."""
    size = 2 * N  # noqa: F821
    Q = stages.T @ P  # noqa: F821
    y = np.empty(size)
    while clock[2] * dt <= stop and recorded < out_t.shape[0]:
        t = clock[2] * dt
        x = (t - t_old) / h
        for i in range(size):
            total, power = 0.0, 1.0
            for k in range(Q.shape[1]):
                power *= x
                total += Q[i, k] * power
            y[i] = y_old[i] + h * total
        failure = _project(t, y[:N], y[N:], p)  # noqa: F821 (views: the corrections land in y)
        if failure:
            return recorded, failure
        out_t[recorded] = t
        out_y[recorded] = y
        recorded += 1
        clock[2] += 1.0
    return recorded, 0


def _projection_blocks(y, f, clock, stages, y_old, span, p, rtol, atol, duration, dt, max_steps,
                       out_t, out_y, counts):  # pragma: no cover (runs compiled)
    """Up to ``max_steps`` accepted steps from ``clock[0]``, recording every step's
    projected end (``dt`` = 0) or the ``dt`` grid. Returns (samples recorded, failure code,
    the t of a failure). ``counts``: [evaluations, steps, corrections]."""
    size = 2 * N  # noqa: F821
    recorded = 0
    if clock[3]:  # the last block ended with grid points of its last step still to emit
        recorded, failure = _emit(clock, dt, span[2], stages, y_old, span[0], span[1], p, out_t, out_y, recorded)
        if failure:
            return recorded, failure, clock[2] * dt
        if recorded == out_t.shape[0]:
            return recorded, 0, clock[0]
        clock[3] = 0.0
    t, step_size = clock[0], clock[1]
    y_new, scale = np.empty(size), np.empty(size)
    for _ in range(max_steps):
        if t >= duration:
            break
        min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
        step_size = max(step_size, min_step)
        rejected = False
        while True:
            if step_size < min_step:
                clock[0], clock[1] = t, step_size
                return recorded, TOO_SMALL_STEP, t
            h = step_size
            t_new = t + h
            if t_new - duration > 0.0:
                t_new = duration
                h = step_size = t_new - t
            stages[0] = f
            for s in range(1, 6):
                for i in range(size):
                    total = 0.0
                    for j in range(s):
                        total += A[s, j] * stages[j, i]
                    y_new[i] = y[i] + h * total
                _derivative(t + C[s] * h, y_new, p, stages[s])
            for i in range(size):
                total = 0.0
                for j in range(6):
                    total += B[j] * stages[j, i]
                y_new[i] = y[i] + h * total
            _derivative(t_new, y_new, p, stages[6])
            counts[0] += 6.0
            norm = 0.0
            for i in range(size):
                total = 0.0
                for j in range(7):
                    total += E[j] * stages[j, i]
                scale[i] = atol + max(abs(y[i]), abs(y_new[i])) * rtol
                norm += (total / scale[i]) ** 2
            error = h * np.sqrt(norm / size)
            step_size *= step_factor(error, ERROR_EXPONENT, rejected)
            if error < 1.0:
                break
            rejected = True
        counts[1] += 1.0
        for i in range(size):
            if not np.isfinite(y_new[i]):
                clock[0], clock[1] = t, step_size
                return recorded, NOT_FINITE, t_new
        y_old[:] = y
        span[0], span[1] = t, h
        span[2] = t_new + (1e-9 * dt if t_new >= duration else 0.0)  # the last grid point may round past the end
        t = t_new
        y[:] = y_new
        failure = _project(t, y[:N], y[N:], p)  # noqa: F821 (views: the corrections land in y)
        if failure:
            return recorded, failure, t
        _derivative(t, y, p, f)  # the integrator goes on from the corrected state
        counts[0] += 1.0
        counts[2] += 1.0
        clock[0], clock[1] = t, step_size
        if dt > 0.0:
            recorded, failure = _emit(clock, dt, span[2], stages, y_old, span[0], span[1], p, out_t, out_y, recorded)
            if failure:
                return recorded, failure, clock[2] * dt
            if clock[2] * dt <= span[2]:  # the outputs are full: the rest of this step's points next time
                clock[3] = 1.0
                return recorded, 0, t
        else:
            out_t[recorded] = t
            out_y[recorded] = y
            recorded += 1
        if recorded == out_t.shape[0]:
            break
    return recorded, 0, t


__all__ = ["kernel", "compiled_correction", "TOO_SMALL_STEP", "NOT_FINITE", "NOT_CONVERGED", "SINGULAR"]
