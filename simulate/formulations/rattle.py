"""``rattle``: RATTLE (Andersen 1983; Leimkuhler & Skeel 1994), the velocity Verlet method
with the holonomic constraint enforced at every step: symplectic and time-reversible for a
constant mass matrix and conservative forces, ``phi(q) = 0`` and ``G v = 0`` held at every
step to the round-off of its Newton solve, the energy error bounded (O(h^2)) for
exponentially long times instead of growing.

One step from ``(q, v)`` at ``t``, with the constraint force ``G^T lam`` (the project's sign):

    v_half  = v + h/2 M^-1 (f(t, q, v) + G(q)^T lam)
    q'      = q + h v_half,                      lam such that phi(q') = 0   (Newton)
    v'      = v_half + h/2 M^-1 (f(t+h, q', v') + G(q')^T mu),   mu such that G(q') v' = 0

The position stage is k nonlinear equations in ``lam``, solved by Newton with the exact
Jacobian ``G(q') h^2/2 M^-1 G(q)^T``; the velocity stage is linear in ``mu``. Forces that
depend on the velocity (dampers) make ``v'`` implicit: it is found by fixed-point
iteration, which converges in a few sweeps for any damping resolved by the step, and is
exact in one for forces of the position alone. With such forces the method is no longer
symplectic (nothing that dissipates is) but stays second order and on the constraints.
"""

from __future__ import annotations

import numpy as np

from analyze.text import number
from simulate.errors import NumericalFailure
from simulate.formulations.base import Kernels
from simulate.formulations.one_step import NEWTON_ITERATIONS, FixedPoint, OneStepFormulation


class Rattle(OneStepFormulation):
    name = "rattle"
    summary = "RATTLE: symplectic fixed-step velocity Verlet on phi = 0 and G v = 0 (--step H)"
    needs_position_constraint = True
    kernels = Kernels("rattle", step="rattle", failures=("RATTLE's position stage did not converge",
                                                         "RATTLE's velocity stage did not converge"))

    @classmethod
    def refusal(cls, model):
        refused = super().refusal(model)
        if refused is None and _position_rows(model) != len(model.reactions):
            return (f"formulation 'rattle' needs every constraint of the {model.name} to be a position "
                    "constraint phi(q) = 0 (its velocity constraints are not integrable)")
        return refused


    def step(self, t, t_next, q, v):
        model, p, h = self.model, self.p, t_next - t
        q_list = q.tolist()
        M = model.mass_matrix(q_list, p)
        G = model.constraint_matrix(t, q_list, p)
        accelerations = self.solve(M, np.column_stack((self._forces(t, q, v), G.T)), "M", t)
        free, per_lam = accelerations[:, 0], accelerations[:, 1:]  # M^-1 f and M^-1 G^T
        lam = np.zeros(self.k)
        end = FixedPoint()  # round-off, or a step stalled at the floor phi's round-off sets
        for _ in range(NEWTON_ITERATIONS):
            v_half = v + 0.5 * h * (free + per_lam @ lam)
            q_new = q + h * v_half
            residual = model.phi(q_new.tolist(), p)
            jacobian = model.constraint_matrix(t_next, q_new.tolist(), p) @ (0.5 * h * h * per_lam)
            change = self.solve(jacobian, -residual, "RATTLE's position Jacobian", t)
            lam += change
            if end.done(0.5 * h * h * per_lam @ change, q_new):
                break
        else:
            raise NumericalFailure(f"RATTLE's position stage did not converge at t={number(t)} (step {number(h)} too large?)")
        v_half = v + 0.5 * h * (free + per_lam @ lam)
        q_new = q + h * v_half
        return q_new, self._velocity_stage(t_next, q_new, v_half, h)

    def _velocity_stage(self, t, q, v_half, h):
        """``v`` with ``v = v_half + h/2 M^-1 (f(t, q, v) + G^T mu)`` and ``G v = 0``."""
        model, p, q_list = self.model, self.p, q.tolist()
        M = model.mass_matrix(q_list, p)
        G = model.constraint_matrix(t, q_list, p)
        per_mu = self.solve(M, G.T, "M", t)  # M^-1 G^T
        schur = G @ per_mu
        v = v_half
        end = FixedPoint()
        for _ in range(NEWTON_ITERATIONS):
            f = self._forces(t, q, v)
            kicked = v_half + 0.5 * h * self.solve(M, f, "M", t)
            v_new = kicked + per_mu @ self.solve(schur, -(G @ kicked), "G M^-1 G^T", t)
            if end.done(v_new - v, v_new):
                # f is the force at v, equal to v_new to round-off: the next step starts with it
                self._carried = (t, q, v_new, f)
                return v_new
            v = v_new
        raise NumericalFailure(f"RATTLE's velocity stage did not converge at t={number(t)} (step {number(h)} too large?)")


def _position_rows(model) -> int:
    """How many of the model's constraints are position constraints (phi's rows; the rest of
    G's rows are velocity constraints)."""
    p = model.parameter_vector({})
    q0, _ = model.initial_state(p)
    return len(model.phi(list(q0), p))
