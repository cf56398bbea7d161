"""``lagrange-dalembert``: the discrete Lagrange-d'Alembert integrator for velocity
constraints ``A(t, q) v = 0`` (Cortes & Martinez 2001; the midpoint discrete constraint of
McLachlan & Perlmutter 2006), in kick-drift-kick form:

    M (v_half - v) = h/2 (f(t, q, v) + A(t, q)^T lam),      A(t + h/2, q + h/2 v_half) v_half = 0
    q'             = q + h v_half
    M (v' - v_half) = h/2 (f(t+h, q', v') + A(t+h, q')^T mu),   A(t+h, q') v' = 0

Joining the second kick of one step to the first of the next gives the discrete
Lagrange-d'Alembert equations of the Stormer-Verlet discrete Lagrangian,
``M (q_{k+1} - 2 q_k + q_{k-1}) / h^2 = f(q_k) + A(q_k)^T lambda_k`` with the discrete
constraint ``A((q_k + q_{k+1})/2) (q_{k+1} - q_k) = 0``: the constraint force stays in
the annihilator of the constraint distribution, as d'Alembert's principle asks, and the
method is second order and time-reversible. The end-of-step kick makes each recorded
state satisfy ``A v = 0`` to round-off.

Each kick is a linear augmented system ``[M -h/2 A^T; A 0] [v; lam] = [M v0 + h/2 f; 0]``,
not a product with ``M^-1``, so a singular mass matrix works (the vehicle's massless
chassis: its zero row is the chassis' moment balance, as in the index-1 system). The first
kick's constraint at the midpoint makes it nonlinear in ``v_half``, and a force of the
velocity (drag) makes the second one implicit: both are solved by fixed-point iteration.
Time enters through ``f(t, ...)`` at both ends of the step (the trapezoidal rule: the drunk
driver's drive force) and through the constraint at the midpoint and at the end (its
steering angle).
"""

from __future__ import annotations

import numpy as np

from analyze.text import number
from simulate.errors import NumericalFailure
from simulate.formulations.one_step import NEWTON_ITERATIONS, FixedPoint, OneStepFormulation


class LagrangeDAlembert(OneStepFormulation):
    name = "lagrange-dalembert"
    summary = "discrete Lagrange-d'Alembert: fixed-step, second order, A v = 0 held at every step (--step H)"

    @classmethod
    def refusal(cls, model):
        if model.phi is not None:
            return (f"formulation 'lagrange-dalembert' is for velocity constraints; the {model.name}'s "
                    "are position constraints phi(q) = 0 (use rattle)")
        return None


    def _kick(self, t, M, A_force, A_held, momentum, f, h):
        """``v`` with ``M v = momentum + h/2 (f + A_force^T lam)`` and ``A_held v = 0``."""
        n, k = self.n, self.k
        system = np.zeros((n + k, n + k))
        system[:n, :n] = M
        system[:n, n:] = -0.5 * h * A_force.T
        system[n:, :n] = A_held
        return self.solve(system, np.concatenate((momentum + 0.5 * h * f, np.zeros(k))), "the kick's system",
                          t)[:n]

    def step(self, t, t_next, q, v):
        model, p, h = self.model, self.p, t_next - t
        q_list = q.tolist()
        M = model.mass_matrix(q_list, p)
        A = model.constraint_matrix(t, q_list, p)
        f = self._forces(t, q, v)
        momentum = M @ v
        v_half = v
        middle = t + 0.5 * h
        iteration = FixedPoint()
        for _ in range(NEWTON_ITERATIONS):
            A_middle = model.constraint_matrix(middle, (q + 0.5 * h * v_half).tolist(), p)
            updated = self._kick(t, M, A, A_middle, momentum, f, h)
            if iteration.done(updated - v_half, updated):
                v_half = updated
                break
            v_half = updated
        else:
            raise NumericalFailure(f"the first kick did not converge at t={number(t)} (step {number(h)} too large?)")
        q_new = q + h * v_half
        q_list = q_new.tolist()
        M = model.mass_matrix(q_list, p)
        A = model.constraint_matrix(t_next, q_list, p)
        momentum = M @ v_half
        v_new = v_half
        iteration = FixedPoint()
        for _ in range(NEWTON_ITERATIONS):
            f = self._forces(t_next, q_new, v_new)
            updated = self._kick(t_next, M, A, A, momentum, f, h)
            if iteration.done(updated - v_new, updated):
                self._carried = (t_next, q_new, updated, f)  # f at v_new, equal to updated to round-off
                return q_new, updated
            v_new = updated
        raise NumericalFailure(f"the second kick did not converge at t={number(t)} (step {number(h)} too large?)")
