"""``baumgarte``: the acceleration level with feedback on the constraint errors.

Instead of ``G dv/dt = gamma`` the constraint rows read

    G dv/dt = gamma - 2 zeta omega (G v) - omega^2 phi(q)

so that the errors obey ``e'' + 2 zeta omega e' + omega^2 e = 0`` (``e = phi``) and decay
instead of accumulating; without a position constraint (the vehicle) only the velocity
term is there, and ``G v`` decays as ``exp(-2 zeta omega t)``.

Defaults: ``zeta = 1`` is critical damping (the fastest decay without overshoot);
``omega = 2 /s`` is of the order of the systems' own frequencies (the pendulum's
``sqrt(g/l) = 3.1 /s``, the steering's 1 /s): a larger omega buys no smaller residuals
but adds modes decaying at ``-omega`` that the error control must resolve (measured in
docs/formulations.md).
"""

import numpy as np

from simulate.formulations.base import AugmentedFormulation, Kernels, Option


class Baumgarte(AugmentedFormulation):
    name = "baumgarte"
    summary = "acceleration level with feedback -2 zeta omega (G v) - omega^2 phi; errors decay"
    options = (
        Option("omega", 2.0, "Baumgarte's natural frequency omega [1/s]"),
        Option("zeta", 1.0, "Baumgarte's damping ratio zeta (1: critical damping)"),
    )
    kernels = Kernels("baumgarte", options=("omega", "zeta"), feedback=True, translated=True)

    def constraint_rhs(self, t, q, v):
        # term by term, in the order of simulate.kernels.templates's, so that both backends' right-hand
        # sides are equal bit for bit (docs/compiled.md)
        model, p = self.model, self.p
        omega, zeta = self.settings["omega"], self.settings["zeta"]
        rows = model.gamma(t, q, v, p).tolist()
        for i, G_i in enumerate(model.constraint_matrix(t, q, p).tolist()):
            for j, G_ij in enumerate(G_i):
                rows[i] -= 2.0 * zeta * omega * G_ij * v[j]
        if model.phi is not None:  # the holonomic rows come first in G; phi has only those
            for i, position in enumerate(model.phi(q, p).tolist()):
                rows[i] -= omega * omega * position
        return rows

    def batch_constraint_rhs(self, batch, t, Q, V):
        # the model's batch functions have no phi: it is taken sample by sample
        model, p = self.model, self.p
        omega, zeta = self.settings["omega"], self.settings["zeta"]
        feedback = 2.0 * zeta * omega * np.einsum("skn,sn->sk", batch.constraint_matrix(t, Q, p), V)
        if model.phi is not None:  # the holonomic rows come first in G; phi has only those
            position = np.array([model.phi(q, p) for q in Q.tolist()])
            feedback[:, :position.shape[1]] += omega * omega * position
        return batch.gamma(t, Q, V, p) - feedback
