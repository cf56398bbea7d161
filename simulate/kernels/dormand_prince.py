"""The Dormand-Prince 5(4) tableau, as scipy's ``RK45`` (and CyRK's) has it: the nodes
``C``, the stage coefficients ``A``, the solution's weights ``B``, the error estimate's
``E`` over the seven stages (the derivative at the step's end, FSAL, last) and the dense
output's ``P``. Both ``explicit_rk.RK45`` and the compiled projection loop
(``simulate.kernels.projection``) step with these numbers. numpy only: the compiled path
imports no scipy for them."""

import numpy as np

ORDER, ERROR_ESTIMATOR_ORDER = 5, 4
C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1 / 5, 0.0, 0.0, 0.0, 0.0],
    [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
    [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
])
B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
P = np.array([
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
    [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
    [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
])


def nonzero_terms(row) -> list[tuple[float, int]]:
    """(coefficient, stage) of a row's nonzero entries, in stage order (the order CyRK's sums take)."""
    return [(float(c), j) for j, c in enumerate(row) if c != 0.0]
