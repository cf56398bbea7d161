"""``projection``: the acceleration level, with the state put back on the constraint
manifold after every accepted step.

Positions first: Gauss-Newton on ``phi(q) = 0`` (where the model has a position
constraint), each step the smallest correction in the mass-weighted norm,

    [ M  G^T ] [ dq ]   [  0   ]
    [ G   0  ] [ mu ] = [ -phi ]

then velocities onto ``G v = 0`` the same way. Weighting by ``M`` makes the correction the
one of least kinetic energy, independent of units; it needs no inverse of ``M``, only the
augmented matrix the dynamics already requires, so it works for the vehicle's massless
chassis too (there the heading rate is fixed by the constraints alone). The integrator
then goes on from the corrected state (see ``backends.scipy_ivp``).
"""

import types
from dataclasses import replace

import numpy as np

from analyze.text import number
from simulate.errors import NumericalFailure
from simulate.formulations.acceleration import Acceleration
from simulate.formulations.elimination import solve_in_place
from simulate.formulations.one_step import fixed_point_done

MAX_ITERATIONS = 10
NOT_CONVERGED, SINGULAR = 3, 4  # the correction's failure codes (and the compiled loop's: kernels.projection)
FAILURES = {NOT_CONVERGED: "projection onto phi = 0 did not converge at t={t}",
            SINGULAR: "the projection's linear system is singular at t={t}"}


class Projection(Acceleration):
    name = "projection"
    summary = "acceleration level + projection onto phi = 0 and G v = 0 after every step; no drift"
    corrects_state = True
    kernels = replace(Acceleration.kernels, loop="projection")  # acceleration's rows, a compiled loop of its own

    def __init__(self, model, p, **options):
        super().__init__(model, p, **options)
        functions = {"phi": model.phi, "mass_matrix": model.mass_matrix, "constraint_matrix": model.constraint_matrix}
        self._project = correction(IN_PYTHON | functions, self.n, self.k, model.phi is not None,
                                   lambda template, namespace: types.FunctionType(template.__code__, namespace))

    def project(self, t, y):
        q, v = self.split(y)
        failure = self._project(t, q, v, self.p)
        if failure:
            raise NumericalFailure(FAILURES[failure].format(t=number(t)))
        return np.array(q + v)


def correction(namespace: dict, n: int, k: int, holonomic: bool, copy):
    """``project(t, q, v, p)``: the templates below with ``namespace`` (the model's
    functions, the containers, the elimination and the end of the iteration, as
    ``IN_PYTHON`` has them) as their globals, each made by ``copy(template, globals)``: a
    plain copy for Python, numba's compilation for the compiled loop."""
    # this module's globals first: numba's cache finds a function's environment by its module
    namespace = globals() | namespace | {"N": n, "K": k, "HOLONOMIC": holonomic}
    namespace["_least_change"] = copy(_least_change, namespace)
    return copy(_project, namespace)


# The correction, written once: the Python formulation runs these two functions on lists
# (IN_PYTHON's containers), the compiled loop compiles them with numba on arrays
# (simulate.kernels.projection), so both correct a state to the same bits. N, K, HOLONOMIC,
# the model's functions and IN_PYTHON's names are their globals (``correction``); ``rows``
# of a model function's result is what indexing [i][j] reads cheapest (floats, not numpy's).
IN_PYTHON = {"vector": lambda size: [0.0] * size, "matrix": lambda size: [[0.0] * size for _ in range(size)],
             "rows": lambda array: array.tolist(), "solve_in_place": solve_in_place,
             "fixed_point_done": fixed_point_done}


def _least_change(t, q, rhs, p, change):
    """``change``: the ``d`` of least ``d^T M d`` with ``G d = rhs``; False if singular (G
    loses rank: the pendulum's mass at the pivot)."""
    M, G = rows(mass_matrix(q, p)), rows(constraint_matrix(t, q, p))  # noqa: F821
    system, b = matrix(N + K), vector(N + K)  # noqa: F821
    for i in range(N):  # noqa: F821
        for j in range(N):  # noqa: F821
            system[i][j] = M[i][j]
    for i in range(K):  # noqa: F821
        for j in range(N):  # noqa: F821
            system[j][N + i] = G[i][j]  # noqa: F821
            system[N + i][j] = G[i][j]  # noqa: F821
        b[N + i] = rhs[i]  # noqa: F821
    if not solve_in_place(system, b):
        return False
    for i in range(N):  # noqa: F821
        change[i] = b[i]
    return True


def _project(t, q, v, p) -> int:
    """``q`` and ``v`` put back on the manifold in place: Gauss-Newton on phi = 0 (each
    step the correction of least kinetic energy), then ``G v = 0``. 0, or a failure code."""
    change, rhs = vector(N), vector(K)  # noqa: F821
    if HOLONOMIC:  # noqa: F821
        # Newton stops at round-off, or where its step stalls at the floor phi's own round-off
        # sets (links of a few metres: phi is known to ~1e-15 only, and the step never shrinks below)
        converged, previous = False, np.inf
        for _ in range(MAX_ITERATIONS):
            position = rows(phi(q, p))  # noqa: F821 -- the holonomic rows of G; the others' rows stay put
            for i in range(len(position)):
                rhs[i] = -position[i]
            if not _least_change(t, q, rhs, p, change):  # noqa: F821
                return SINGULAR  # noqa: F821
            for i in range(N):  # noqa: F821
                q[i] += change[i]
            converged, previous = fixed_point_done(change, q, previous)  # noqa: F821
            if converged:
                break
        if not converged:
            return NOT_CONVERGED  # noqa: F821
    G = rows(constraint_matrix(t, q, p))  # noqa: F821
    for i in range(K):  # noqa: F821
        total = 0.0
        for j in range(N):  # noqa: F821
            total += G[i][j] * v[j]
        rhs[i] = -total
    if not _least_change(t, q, rhs, p, change):  # noqa: F821
        return SINGULAR  # noqa: F821
    for i in range(N):  # noqa: F821
        v[i] += change[i]
    return 0
