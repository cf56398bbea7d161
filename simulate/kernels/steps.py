"""numba kernels of the fixed-step formulations (``backends.fixed_step_numba`` runs them).

Each kernel is a template copied once per model with the model's compiled functions and
sizes as its globals, by ``simulate.kernels.templates``'s template mechanism (``instantiate``): named
after the model and a hash of its source, and cached on disk. One block loop (``_blocks``:
the steps, their checks, the sampling and what one block carries to the next) calls a
formulation's step, the template its kernels' ``step`` names (``formulations.base.Kernels``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from simulate.formulations import one_step
from simulate.kernels.abi import kernels_of
from simulate.kernels.templates import instantiate, model_namespace, solve_in_place

_kernels: dict = {}


def kernel(model, formulation: str):
    """The compiled block loop of ``formulation`` for ``model`` (built once per process,
    cached on disk)."""
    kernels = kernels_of(formulation)
    key = (model.name, kernels.name)
    if key not in _kernels:
        namespace = model_namespace(model, kernels, base=globals())
        namespace["STEP"] = instantiate(TEMPLATES[kernels.step], namespace, model, kernels.name, njit)
        _kernels[key] = instantiate(_blocks, namespace, model, kernels.name, njit)
    return _kernels[key]


@njit(cache=True)
def solve(A, B):
    """``A^-1 B`` for a matrix ``B`` of right-hand sides (copies: solve_in_place overwrites);
    an empty result if ``A`` is singular."""
    X = np.empty_like(B)
    for j in range(B.shape[1]):
        a, b = A.copy(), B[:, j].copy()
        if not solve_in_place(a, b):
            return np.empty((0, 0))
        X[:, j] = b
    return X


@njit(cache=True)
def finite(q, v) -> bool:
    for i in range(q.shape[0]):
        if not (np.isfinite(q[i]) and np.isfinite(v[i])):
            return False
    return True


@njit(cache=True)
def store(out_t, out_y, row, t, q, v) -> None:
    """A recorded sample: ``t`` and the state ``[q, v]`` into row ``row`` of the outputs."""
    n = q.shape[0]
    out_t[row] = t
    out_y[row, :n] = q
    out_y[row, n:] = v


# N, K, STEP and the model functions are the globals ``kernel`` gives each copy.
def _blocks(state, p, h, duration, first, last, steps, every, iterations, out_t, out_y,
            counts, carry):  # pragma: no cover (runs compiled)
    """Steps ``first`` to ``last`` of a fixed-step run by STEP (a template below), every
    ``every``-th state recorded: (samples recorded, failure code or 0, the t it stopped at).
    ``carry``: [1, the last force] once a block has run, so that the next reuses it."""
    q, v = state[:N].copy(), state[N:].copy()  # noqa: F821
    carried = carry[1:].copy() if carry[0] else np.empty(0)  # the last force of a step, the first of the next
    recorded = 0
    t_next = first * h
    for index in range(first, last):
        t, t_next = index * h, (duration if index == steps - 1 else (index + 1) * h)
        if carried.size == 0:
            carried = forces(t, q, v, p)  # noqa: F821
            counts[0] += 1
        failure, q, v, carried = STEP(t, t_next, q, v, carried, p, iterations, counts)  # noqa: F821
        if failure:
            return recorded, failure, t
        counts[1] += 1
        if not finite(q, v):
            return recorded, 4, t_next
        if (index + 1) % every == 0 or index == steps - 1:
            store(out_t, out_y, recorded, t_next, q, v)
            recorded += 1
    state[:N], state[N:] = q, v  # noqa: F821
    carry[0], carry[1:] = 1.0, carried
    return recorded, 0, t_next


# The steps: (0 or a failure code, q and v at t_next, the force to carry into the next step).
# formulations.rattle.Rattle.step, line by line; see there for the method.
def _rattle_step(t, t_next, q, v, carried, p, iterations, counts):  # pragma: no cover (runs compiled)
    step = t_next - t
    M, G = mass_matrix(q, p), constraint_matrix(t, q, p)  # noqa: F821
    rhs = np.empty((N, K + 1))  # noqa: F821
    rhs[:, 0] = carried
    rhs[:, 1:] = G.T
    accelerations = solve(M, rhs)
    if accelerations.size == 0:
        return 3, q, v, carried
    free, per_lam = accelerations[:, 0].copy(), accelerations[:, 1:].copy()
    lam = np.zeros(K)  # noqa: F821
    done, previous = False, np.inf
    for _ in range(iterations):
        q_new = q + step * (v + 0.5 * step * (free + per_lam @ lam))
        jacobian = constraint_matrix(t_next, q_new, p) @ (0.5 * step * step * per_lam)  # noqa: F821
        change = solve(jacobian, -phi(q_new, p).reshape(K, 1))  # noqa: F821
        if change.size == 0:
            return 3, q, v, carried
        lam += change[:, 0]
        done, previous = fixed_point_done(0.5 * step * step * per_lam @ change[:, 0].copy(), q_new, previous)
        if done:
            break
    if not done:
        return 1, q, v, carried
    v_half = v + 0.5 * step * (free + per_lam @ lam)
    q = q + step * v_half
    M, G = mass_matrix(q, p), constraint_matrix(t_next, q, p)  # noqa: F821
    per_mu = solve(M, G.T.copy())
    if per_mu.size == 0:
        return 3, q, v, carried
    schur = G @ per_mu
    guess = v_half
    for _ in range(iterations):
        f = forces(t_next, q, guess, p)  # noqa: F821
        counts[0] += 1
        kick = solve(M, f.reshape(N, 1))  # noqa: F821
        if kick.size == 0:
            return 3, q, v, carried
        kicked = v_half + 0.5 * step * kick[:, 0]
        mu = solve(schur, -(G @ kicked).reshape(K, 1))  # noqa: F821
        if mu.size == 0:
            return 3, q, v, carried
        v_new = kicked + per_mu @ mu[:, 0].copy()
        converged, previous = fixed_point_done(v_new - guess, v_new, previous)
        guess = v_new
        if converged:
            return 0, q, guess, f
    return 2, q, v, carried


@njit(cache=True)
def kick(M, A_force, A_held, momentum, f, h):
    """``formulations.lagrange_dalembert``'s kick: ``v`` with ``M v = momentum + h/2 (f +
    A_force^T lam)`` and ``A_held v = 0``; an empty array if the system is singular."""
    n, k = M.shape[0], A_held.shape[0]
    system, rhs = np.zeros((n + k, n + k)), np.zeros(n + k)
    for i in range(n):
        for j in range(n):
            system[i, j] = M[i, j]
        rhs[i] = momentum[i] + 0.5 * h * f[i]
        for j in range(k):
            system[i, n + j] = -0.5 * h * A_force[j, i]
            system[n + j, i] = A_held[j, i]
    if not solve_in_place(system, rhs):
        return np.empty(0)
    return rhs[:n].copy()


fixed_point_done = njit(cache=True)(one_step.fixed_point_done)  # the Python formulations' own, compiled


# formulations.lagrange_dalembert.LagrangeDAlembert.step, line by line.
def _lagrange_dalembert_step(t, t_next, q, v, carried, p, iterations, counts):  # pragma: no cover (runs compiled)
    step = t_next - t
    M, A = mass_matrix(q, p), constraint_matrix(t, q, p)  # noqa: F821
    momentum = M @ v
    v_half, previous, done = v.copy(), np.inf, False
    for _ in range(iterations):
        A_middle = constraint_matrix(t + 0.5 * step, q + 0.5 * step * v_half, p)  # noqa: F821
        updated = kick(M, A, A_middle, momentum, carried, step)
        if updated.size == 0:
            return 3, q, v, carried
        done, previous = fixed_point_done(updated - v_half, updated, previous)
        v_half = updated
        if done:
            break
    if not done:
        return 1, q, v, carried
    q = q + step * v_half
    M, A = mass_matrix(q, p), constraint_matrix(t_next, q, p)  # noqa: F821
    momentum = M @ v_half
    guess, previous = v_half.copy(), np.inf
    for _ in range(iterations):
        f = forces(t_next, q, guess, p)  # noqa: F821
        counts[0] += 1
        updated = kick(M, A, A, momentum, f, step)
        if updated.size == 0:
            return 3, q, v, carried
        done, previous = fixed_point_done(updated - guess, updated, previous)
        guess = updated
        if done:
            return 0, q, guess, f
    return 2, q, v, carried


TEMPLATES = {"rattle": _rattle_step, "lagrange-dalembert": _lagrange_dalembert_step}  # by Kernels.step

__all__ = ["kernel"]
