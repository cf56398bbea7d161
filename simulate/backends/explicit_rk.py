"""scipy's RK23, RK45 and DOP853, stepped in the floating-point operations of CyRK's C++
solvers, so that the scipy backend and the cyrk backend take the same steps bit for bit.

The methods are the same (tableaux, error norms, step-size controller), but the same
formula can be evaluated in many orders, and at tight tolerances the error estimate is a
difference of nearly equal sums: a last-bit change in one stage moves the next step by
~1e-6 relative, and the two runs part after a few steps. So these steppers do what the
CyRK 0.20 binary does (read from ``rk.cpp``, ``cysolver.cpp`` and the compiled code):

- every sum ``c_0 k_0 + c_1 k_1 + ... + c_m k_m`` of a stage, of the solution and of the
  error estimate is evaluated as the compiler contracted it into fused multiply-adds:
  ``c_1 k_1`` rounded, then ``fma(c_0, k_0, .)``, then ``fma(c_j, k_j, .)`` for j = 2..m,
  with the terms in CyRK's order (it leaves out the zero ones); the state of a stage is
  ``fma(sum, h, y_old)``, its time ``fma(c, h, t_old)``;
- the error norm is ``h * sqrt(sum_i (dot_i / fma(max(|y_old|, |y_new|), rtol, atol))^2)
  / sqrt(n)``, the squares summed by ``fma`` in the order of the components (DOP853: its
  two norms, combined as ``h e5 / sqrt(fma(e3, 0.01, e5) n)``);
- the controller is ``RKSolver::p_step_implementation``: the step clamped to at least ten
  spacings of ``t``, cut to end exactly at ``t_bound``, grown by ``min(10, 0.9 err^-1/(p+1))``
  (at most 1 after a rejection) or shrunk by ``max(0.2, 0.9 err^-1/(p+1))``.

Python has no fused multiply-add before 3.13, and a call of libm's ``fma`` through ctypes
costs several microseconds. ``_fma`` computes it exactly instead: each factor split into
two halves of 26 bits (Veltkamp), whose four products are exact, and ``math.fsum`` rounds
the exact sum of those products and the addend once, which is what the fused operation
does. (Exact unless the partial products underflow, below ~1e-290, or a factor exceeds
~1e300; neither occurs in a run that meets its tolerances.) The constants' halves are
computed once; a stage's halves once per stage.

scipy's own classes stay the reference for the methods (tests check that these steppers
agree with them to within their integration error); this module's subclasses use only
scipy's public extension points, ``OdeSolver`` and ``DenseOutput``. The dense output
needs no bit-for-bit agreement and is evaluated with numpy (scipy's formulas).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import DenseOutput, OdeSolver

from analyze.text import number
from simulate.backends import dormand_prince

_SPLIT = 134217729.0  # 2**27 + 1: Veltkamp's constant, splits a double into two 26-bit halves
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0  # CyRK's (and scipy's) controller constants
_EPS_100 = 100.0 * float(np.finfo(np.float64).eps)
_fsum = math.fsum


def _halves(x: float) -> tuple[float, float]:
    """``x == hi + lo`` with ``hi`` and ``lo`` of at most 26 significant bits each."""
    scaled = _SPLIT * x
    hi = scaled - (scaled - x)
    return hi, x - hi


def _fma(a: float, b: float, c: float) -> float:
    """``a * b + c`` rounded once, as a fused multiply-add."""
    ah, al = _halves(a)
    bh, bl = _halves(b)
    return _fsum((ah * bh, ah * bl, al * bh, al * bl, c))


def _fma_square(x: float, c: float) -> float:
    """``fma(x, x, c)``, with ``x`` split once: a square added to an error norm's sum."""
    xh, xl = _halves(x)
    return _fsum((xh * xh, xh * xl, xl * xh, xl * xl, c))


def _terms(pairs) -> tuple:
    """A sum ``c_0 k_0 + c_1 k_1 + ...`` (``pairs``: coefficient, stage, in CyRK's order) as
    its compiled code evaluates it: ``c_1 k_1`` rounded, then ``c_0 k_0`` and every later
    term fused into the total. So: ``(c_1, stage 1)``, then the fused terms as
    ``(hi, lo, stage)`` (the coefficient's halves). A single term is ``c_0 k_0``, rounded."""
    pairs = list(pairs)
    if len(pairs) == 1:
        return (*pairs[0], ())
    (c1, j1) = pairs[1]
    return c1, j1, tuple((*_halves(c), j) for c, j in [pairs[0], *pairs[2:]])


class _Stages:
    """The stage derivatives of one step, each with its halves: ``value[j]``, ``hi[j]``, ``lo[j]`` (lists)."""

    __slots__ = ("value", "hi", "lo")

    def __init__(self, count: int):
        self.value, self.hi, self.lo = [None] * count, [None] * count, [None] * count

    def set(self, j: int, k: np.ndarray) -> None:
        scaled = _SPLIT * k
        hi = scaled - (scaled - k)  # numpy rounds each element as the scalar operations do
        self.value[j], self.hi[j], self.lo[j] = k.tolist(), hi.tolist(), (k - hi).tolist()

    def dot(self, terms: tuple) -> list:
        """``sum_j c_j k_j`` (every component), contracted as CyRK's compiled code does (``_terms``)."""
        c1, j1, fused = terms
        total = [c1 * k for k in self.value[j1]]
        hi, lo, fsum = self.hi, self.lo, _fsum
        for ch, cl, j in fused:
            total = [fsum((ch * kh, ch * kl, cl * kh, cl * kl, t)) for kh, kl, t in zip(hi[j], lo[j], total)]
        return total


def _step(total: list, h_halves: tuple, y_old: list) -> list:
    """``fma(total, h, y_old)`` per component: a stage's state, or the solution."""
    hh, hl = h_halves
    scaled = [_SPLIT * t for t in total]
    hi = [s - (s - t) for s, t in zip(scaled, total)]
    return [_fsum((th * hh, th * hl, tl * hh, tl * hl, y))
            for th, tl, y in zip(hi, [t - th for t, th in zip(total, hi)], y_old)]


class _CyRKStepper(OdeSolver):
    """The step of CyRK's ``RKSolver`` (see the module's docstring); subclasses give the
    tableau (``C``, ``A``, ``B`` as CyRK's term lists), the error estimate and the dense
    output. ``first_step`` is required: both backends are given the same one."""

    C: tuple  # stage times, stages 1..s-1
    A: tuple  # per stage 1..s-1: its terms
    B: tuple  # the solution's terms
    n_stages: int
    error_exponent: float
    stage_count: int  # stages kept (s + 1: the derivative at the end too, and DOP853's extra ones)
    halved_first_stage = False

    def __init__(self, fun, t0, y0, t_bound, *, first_step: float, rtol: float = 1e-3, atol: float = 1e-6,
                 max_step: float = np.inf, vectorized: bool = False, **extraneous):
        super().__init__(fun, t0, y0, t_bound, vectorized, support_complex=False)
        if self.direction < 0:
            raise ValueError("these steppers integrate forwards only")
        # as CyRK (and scipy): rtol no smaller than 100 machine epsilons
        self.rtol, self.atol, self.max_step = max(float(rtol), _EPS_100), float(atol), float(max_step)
        self.f = self.fun(self.t, self.y)
        self._next_step = float(first_step)
        self.h_abs = self._next_step
        self.t_old = None
        self._rtol_halves = _halves(self.rtol)
        self._sqrt_n = math.sqrt(float(self.n))
        self._stages = None
        self._h = None

    def _step_impl(self):
        t_old, t_end = float(self.t), float(self.t_bound)
        y_old = self.y.tolist()
        min_step = 10.0 * abs(math.nextafter(t_old, math.inf) - t_old)
        step_size = min(max(self._next_step, min_step), self.max_step)  # std::clamp
        rejected = False
        while True:
            if step_size < min_step:
                self._next_step = self.h_abs = step_size
                return False, self.TOO_SMALL_STEP
            h = step_size
            t_new = t_old + h
            if t_new - t_end > 0.0:
                t_new = t_end
                h = step_size = t_new - t_old
            try:
                stages, y_new, f_new = self._stages_of(t_old, y_old, h, t_new)
                error = self._error(stages, y_old, y_new, step_size)
            except (ValueError, OverflowError):  # math.fsum meets an infinity, or overflows
                return False, f"the step's sums are not finite at t={number(t_old)} (h={number(h)}): the state or its " \
                              "error estimate overflowed"
            if error < 1.0:
                factor = MAX_FACTOR
                if error != 0.0:
                    factor = min(factor, SAFETY / error ** self.error_exponent)
                if rejected:
                    factor = min(factor, 1.0)
                step_size *= factor
                break
            step_size *= max(MIN_FACTOR, SAFETY / error ** self.error_exponent)
            rejected = True
        self._stages, self._h, self._y_old = stages, h, y_old
        self.t_old, self.t = t_old, t_new
        self.y, self.f = np.array(y_new), f_new
        self._next_step = self.h_abs = step_size
        return True, None

    def _stages_of(self, t_old: float, y_old: list, h: float, t_new: float):
        """The stages of a step of ``h`` from ``(t_old, y_old)``: the stages, ``y_new`` (a
        list) and the derivative there (an array; FSAL: stage 0 of the next step)."""
        stages, fun, h_halves = _Stages(self.stage_count), self.fun, _halves(h)
        stages.set(0, self.f)
        for s, (c, terms) in enumerate(zip(self.C, self.A), start=1):
            if s == 1 and self.halved_first_stage:
                y = [y + h * k * 0.5 for y, k in zip(y_old, stages.value[0])]
            else:
                y = _step(stages.dot(terms), h_halves, y_old)
            stages.set(s, fun(_fma(c, h, t_old), np.array(y)))
        y_new = _step(stages.dot(self.B), h_halves, y_old)
        f_new = fun(t_new, np.array(y_new))
        stages.set(self.n_stages, f_new)
        return stages, y_new, f_new

    def _scales(self, y_old: list, y_new: list) -> list:
        """``atol + max(|y_old|, |y_new|) rtol`` per component, fused as CyRK's."""
        rh, rl, atol = *self._rtol_halves, self.atol
        out = []
        for a, b in zip(y_old, y_new):
            mh, ml = _halves(max(abs(a), abs(b)))
            out.append(_fsum((mh * rh, mh * rl, ml * rh, ml * rl, atol)))
        return out

    def _error(self, stages: _Stages, y_old: list, y_new: list, step_size: float) -> float:
        """RK23 and RK45: ``h sqrt(sum_i (E.K_i / scale_i)^2) / sqrt(n)``, as ``RKSolver::p_estimate_error``."""
        norm = 0.0
        for dot, scale in zip(stages.dot(self.E), self._scales(y_old, y_new)):
            norm = _fma_square(dot / scale, norm)
        return step_size * math.sqrt(norm) / self._sqrt_n

    def _stage_matrix(self, count: int) -> np.ndarray:
        """The first ``count`` stages as an ``(n, count)`` array."""
        return np.array(self._stages.value[:count]).T


class _PolynomialDense(DenseOutput):
    """RK23 and RK45's dense output: ``y_old + h Q (x, x^2, ...)``, ``x = (t - t_old) / h``."""

    def __init__(self, t_old, t, y_old, h, Q):
        super().__init__(t_old, t)
        self.h, self.Q, self.y_old = h, Q, y_old

    def _call_impl(self, t):
        x = (np.asarray(t) - self.t_old) / self.h
        powers = np.cumprod(np.repeat(x[None] if x.ndim == 0 else x[None, :], self.Q.shape[1], axis=0), axis=0)
        y = self.h * (self.Q @ powers)
        return (y + self.y_old) if x.ndim == 0 else (y + self.y_old[:, None])


class RK23(_CyRKStepper):
    """Bogacki-Shampine 3(2), as scipy's ``RK23``, in CyRK's arithmetic."""

    order, error_estimator_order, n_stages, stage_count = 3, 2, 3, 4
    error_exponent = 1.0 / (2.0 + 1.0)
    C = (1.0 / 2.0, 3.0 / 4.0)
    A = (_terms([(1.0 / 2.0, 0)]), _terms([(3.0 / 4.0, 1)]))
    B = _terms([(2.0 / 9.0, 0), (1.0 / 3.0, 1), (4.0 / 9.0, 2)])
    E = _terms([(5.0 / 72.0, 0), (-1.0 / 12.0, 1), (-1.0 / 9.0, 2), (1.0 / 8.0, 3)])
    P = np.array([[1.0, -4.0 / 3.0, 5.0 / 9.0], [0.0, 1.0, -2.0 / 3.0], [0.0, 4.0 / 3.0, -8.0 / 9.0],
                  [0.0, -1.0, 1.0]])
    # CyRK's RK23 writes its first stage as y_old + h k_0 / 2: (h k_0) rounded, then halved
    # (exactly) and added, where every other stage multiplies its sum by h last
    halved_first_stage = True

    def _dense_output_impl(self):
        return _PolynomialDense(self.t_old, self.t, np.array(self._y_old), self._h, self._stage_matrix(4) @ self.P)


class RK45(_CyRKStepper):
    """Dormand-Prince 5(4), as scipy's ``RK45``, in CyRK's arithmetic."""

    order, error_estimator_order, n_stages, stage_count = 5, 4, 6, 7
    error_exponent = 1.0 / (4.0 + 1.0)
    C = tuple(float(c) for c in dormand_prince.C[1:])
    A = tuple(_terms(dormand_prince.nonzero_terms(row)) for row in dormand_prince.A[1:])
    B = _terms(dormand_prince.nonzero_terms(dormand_prince.B))
    E = _terms(dormand_prince.nonzero_terms(dormand_prince.E))
    P = dormand_prince.P

    def _dense_output_impl(self):
        return _PolynomialDense(self.t_old, self.t, np.array(self._y_old), self._h, self._stage_matrix(7) @ self.P)


class DOP853(_CyRKStepper):
    """Dormand-Prince 8(5,3), as scipy's ``DOP853``, in CyRK's arithmetic (its coefficients
    are CyRK's literals, Hairer's values to 30 digits)."""

    order, error_estimator_order, n_stages, stage_count = 8, 7, 12, 16
    error_exponent = 1.0 / (7.0 + 1.0)
    C = (0.526001519587677318785587544488e-01, 0.789002279381515978178381316732e-01,
         0.118350341907227396726757197510, 0.281649658092772603273242802490, 0.333333333333333333333333333333,
         0.25, 0.307692307692307692307692307692, 0.651282051282051282051282051282, 0.6,
         0.857142857142857142857142857142, 1.0)
    A = tuple(_terms(row) for row in (
        [(5.26001519587677318785587544488e-2, 0)],
        [(1.97250569845378994544595329183e-2, 0), (5.91751709536136983633785987549e-2, 1)],
        [(2.95875854768068491816892993775e-2, 0), (8.87627564304205475450678981324e-2, 2)],
        [(2.41365134159266685502369798665e-1, 0), (-8.84549479328286085344864962717e-1, 2),
         (9.24834003261792003115737966543e-1, 3)],
        [(3.7037037037037037037037037037e-2, 0), (1.70828608729473871279604482173e-1, 3),
         (1.25467687566822425016691814123e-1, 4)],
        [(3.7109375e-2, 0), (1.70252211019544039314978060272e-1, 3), (6.02165389804559606850219397283e-2, 4),
         (-1.7578125e-2, 5)],
        [(3.70920001185047927108779319836e-2, 0), (1.70383925712239993810214054705e-1, 3),
         (1.07262030446373284651809199168e-1, 4), (-1.53194377486244017527936158236e-2, 5),
         (8.27378916381402288758473766002e-3, 6)],
        [(6.24110958716075717114429577812e-1, 0), (-3.36089262944694129406857109825, 3),
         (-8.68219346841726006818189891453e-1, 4), (2.75920996994467083049415600797e1, 5),
         (2.01540675504778934086186788979e1, 6), (-4.34898841810699588477366255144e1, 7)],
        [(4.77662536438264365890433908527e-1, 0), (-2.48811461997166764192642586468, 3),
         (-5.90290826836842996371446475743e-1, 4), (2.12300514481811942347288949897e1, 5),
         (1.52792336328824235832596922938e1, 6), (-3.32882109689848629194453265587e1, 7),
         (-2.03312017085086261358222928593e-2, 8)],
        [(-9.3714243008598732571704021658e-1, 0), (5.18637242884406370830023853209, 3),
         (1.09143734899672957818500254654, 4), (-8.14978701074692612513997267357, 5),
         (-1.85200656599969598641566180701e1, 6), (2.27394870993505042818970056734e1, 7),
         (2.49360555267965238987089396762, 8), (-3.0467644718982195003823669022, 9)],
        [(2.27331014751653820792359768449, 0), (-1.05344954667372501984066689879e1, 3),
         (-2.00087205822486249909675718444, 4), (-1.79589318631187989172765950534e1, 5),
         (2.79488845294199600508499808837e1, 6), (-2.85899827713502369474065508674, 7),
         (-8.87285693353062954433549289258, 8), (1.23605671757943030647266201528e1, 9),
         (6.43392746015763530355970484046e-1, 10)],
    ))
    B = _terms([(5.42937341165687622380535766363e-2, 0), (4.45031289275240888144113950566, 5),
                (1.89151789931450038304281599044, 6), (-5.8012039600105847814672114227, 7),
                (3.1116436695781989440891606237e-1, 8), (-1.52160949662516078556178806805e-1, 9),
                (2.01365400804030348374776537501e-1, 10), (4.47106157277725905176885569043e-2, 11)])
    # the third- and fifth-order error estimates (E3 folds B in, as CyRK's constants do)
    E3 = _terms([(5.42937341165687622380535766363e-2 - 0.244094488188976377952755905512, 0),
                 (4.45031289275240888144113950566, 5), (1.89151789931450038304281599044, 6),
                 (-5.8012039600105847814672114227, 7),
                 (3.1116436695781989440891606237e-1 - 0.733846688281611857341361741547, 8),
                 (-1.52160949662516078556178806805e-1, 9), (2.01365400804030348374776537501e-1, 10),
                 (4.47106157277725905176885569043e-2 - 0.220588235294117647058823529412e-1, 11)])
    E5 = _terms([(0.1312004499419488073250102996e-1, 0), (-0.1225156446376204440720569753e+1, 5),
                 (-0.4957589496572501915214079952, 6), (0.1664377182454986536961530415e+1, 7),
                 (-0.3503288487499736816886487290, 8), (0.3341791187130174790297318841, 9),
                 (0.8192320648511571246570742613e-1, 10), (-0.2235530786388629525884427845e-1, 11)])
    # the dense output's three extra stages (times, rows over stages 0..14) and its D rows
    C_EXTRA = (0.1, 0.2, 0.777777777777777777777777777778)
    A_EXTRA = (
        {0: 5.61675022830479523392909219681e-2, 6: 2.53500210216624811088794765333e-1,
         7: -2.46239037470802489917441475441e-1, 8: -1.24191423263816360469010140626e-1,
         9: 1.5329179827876569731206322685e-1, 10: 8.20105229563468988491666602057e-3,
         11: 7.56789766054569976138603589584e-3, 12: -8.298e-3},
        {0: 3.18346481635021405060768473261e-2, 5: 2.83009096723667755288322961402e-2,
         6: 5.35419883074385676223797384372e-2, 7: -5.49237485713909884646569340306e-2,
         10: -1.08347328697249322858509316994e-4, 11: 3.82571090835658412954920192323e-4,
         12: -3.40465008687404560802977114492e-4, 13: 1.41312443674632500278074618366e-1},
        {0: -4.28896301583791923408573538692e-1, 5: -4.69762141536116384314449447206,
         6: 7.68342119606259904184240953878, 7: 4.06898981839711007970213554331,
         8: 3.56727187455281109270669543021e-1, 12: -1.39902416515901462129418009734e-3,
         13: 2.9475147891527723389556272149, 14: -9.15095847217987001081870187138},
    )
    D_COLUMNS = (0, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15)
    D = np.array([
        [-0.84289382761090128651353491142e+1, 0.56671495351937776962531783590, -0.30689499459498916912797304727e+1,
         0.23846676565120698287728149680e+1, 0.21170345824450282767155149946e+1, -0.87139158377797299206789907490,
         0.22404374302607882758541771650e+1, 0.63157877876946881815570249290, -0.88990336451333310820698117400e-1,
         0.18148505520854727256656404962e+2, -0.91946323924783554000451984436e+1, -0.44360363875948939664310572000e+1],
        [0.10427508642579134603413151009e+2, 0.24228349177525818288430175319e+3, 0.16520045171727028198505394887e+3,
         -0.37454675472269020279518312152e+3, -0.22113666853125306036270938578e+2, 0.77334326684722638389603898808e+1,
         -0.30674084731089398182061213626e+2, -0.93321305264302278729567221706e+1, 0.15697238121770843886131091075e+2,
         -0.31139403219565177677282850411e+2, -0.93529243588444783865713862664e+1, 0.35816841486394083752465898540e+2],
        [0.19985053242002433820987653617e+2, -0.38703730874935176555105901742e+3, -0.18917813819516756882830838328e+3,
         0.52780815920542364900561016686e+3, -0.11573902539959630126141871134e+2, 0.68812326946963000169666922661e+1,
         -0.10006050966910838403183860980e+1, 0.77771377980534432092869265740, -0.27782057523535084065932004339e+1,
         -0.60196695231264120758267380846e+2, 0.84320405506677161018159903784e+2, 0.11992291136182789328035130030e+2],
        [-0.25693933462703749003312586129e+2, -0.15418974869023643374053993627e+3, -0.23152937917604549567536039109e+3,
         0.35763911791061412378285349910e+3, 0.93405324183624310003907691704e+2, -0.37458323136451633156875139351e+2,
         0.10409964950896230045147246184e+3, 0.29840293426660503123344363579e+2, -0.43533456590011143754432175058e+2,
         0.96324553959188282948394950600e+2, -0.39177261675615439165231486172e+2, -0.14972683625798562581422125276e+3],
    ])

    def _error(self, stages, y_old, y_new, step_size):
        """``h e5^2 / sqrt((e5^2 + e3^2 / 100) n)`` with ``e3``, ``e5`` the sums of squares of the
        scaled estimates, as ``DOP853::p_estimate_error``."""
        norm3 = norm5 = 0.0
        for dot3, dot5, scale in zip(stages.dot(self.E3), stages.dot(self.E5), self._scales(y_old, y_new)):
            inverse = 1.0 / scale
            norm3 = _fma_square(inverse * dot3, norm3)
            norm5 = _fma_square(inverse * dot5, norm5)
        if norm5 == 0.0 and norm3 == 0.0:
            return 0.0
        return step_size * norm5 / math.sqrt(_fma(norm3, 0.01, norm5) * float(self.n))

    def _dense_output_impl(self):
        h, y_old = self._h, np.array(self._y_old)
        K = np.zeros((self.n, 16))
        K[:, :13] = self._stage_matrix(13)
        for s, (c, row) in enumerate(zip(self.C_EXTRA, self.A_EXTRA), start=13):
            y = y_old + h * sum(coefficient * K[:, j] for j, coefficient in row.items())
            K[:, s] = self.fun(self.t_old + c * h, y)
        F = np.empty((7, self.n))
        delta = self.y - y_old
        F[0] = delta
        F[1] = h * K[:, 0] - delta
        F[2] = 2 * delta - h * (self.f + K[:, 0])
        F[3:] = h * (self.D @ K[:, self.D_COLUMNS].T)
        return _Dop853Dense(self.t_old, self.t, y_old, F)


class _Dop853Dense(DenseOutput):
    """DOP853's dense output, the alternating product of scipy's ``Dop853DenseOutput``."""

    def __init__(self, t_old, t, y_old, F):
        super().__init__(t_old, t)
        self.h, self.F, self.y_old = t - t_old, F, y_old

    def _call_impl(self, t):
        x = (np.asarray(t) - self.t_old) / self.h
        y = np.zeros((self.y_old.size,) + x.shape)
        for i, f in enumerate(reversed(self.F)):
            y += f if x.ndim == 0 else f[:, None]
            y *= x if i % 2 == 0 else 1 - x
        return y + (self.y_old if x.ndim == 0 else self.y_old[:, None])


METHODS = {"RK23": RK23, "RK45": RK45, "DOP853": DOP853}
