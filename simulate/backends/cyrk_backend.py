"""The compiled backend: the formulation's right-hand side compiled to machine code,
integrated by CyRK's C++ Runge-Kutta solvers.

The right-hand side of ``acceleration`` and ``baumgarte`` is compiled by llvmlite from the
model's own functions (``simulate.kernels.llvm``), that of ``velocity-naive`` (and of a
model whose functions that translation does not know) by numba (``simulate.kernels.templates``).
CyRK's RK23, RK45 and DOP853 are scipy's: the same tableaux, error norms and step-size
control. The two backends take the same steps bit for bit: the first step is computed
once by driftlab's rule (``first_step``) and given to both, the scipy backend steps these
methods in CyRK's floating-point operations (``explicit_rk``), and the Python and the
compiled right-hand sides do the same operations (``docs/compiled.md``; the tests check it).
The whole integration is one C++ call, which is what makes it fast and also why
``projection`` cannot run on CyRK: there is no hook between steps to correct the state, so
it runs on a compiled RK45 loop of driftlab's own instead (``cyrk_projection``). The call
runs on a thread of its own, so that this one reports progress and takes Ctrl-C; a stop
reaches the solver through the compiled right-hand side (``simulate.kernels.abi``).

The solver is called through CyRK's C API with ctypes (``cyrk_api``), rather than through
its public ``nbsolve2_ivp``: that function is itself numba-compiled with the API's
addresses as constants, which numba cannot cache, and costs seconds of compilation in
every process; and CyRK's package imports numba, which a run compiled by llvmlite does
without. The C API's 25 positional arguments are CyRK's internals, so ``_solve`` is the
one place that calls it, and ``refuse`` checks that the installed CyRK is one it was
tested with (``INTERNALS_TESTED``). The compilers are imported on the first run, so
choosing another backend costs nothing.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from functools import cache

import numpy as np

from analyze.text import number
from simulate.backends import grid_points, installed, require_tested_version
from simulate.backends.base import Backend, Integration
from simulate.backends.first_step import EVALUATIONS, first_step
from simulate.errors import Interrupted, NumericalFailure, UsageError
from simulate.formulations import compiled_formulations, get_formulation
from simulate.formulations.base import Formulation
from simulate.models.base import Model

BLOCK = 4096  # samples handed on at a time, with a progress report after each block
PROGRESS_S = 0.1  # while CyRK runs, the t it has reached is reported this often
INTERNALS_TESTED = ((0, 20), (0, 21))  # the CyRK versions whose C API _solve was tested with
NO_COUNTS = {"steps": 0, "corrections": 0, "nfev": 0, "njev": 0, "nlu": 0}


class Cyrk(Backend):
    name = "cyrk"
    summary = ("compiled (by llvmlite, else numba) and integrated by CyRK's C++ solvers in scipy's steps; the "
               "default where llvmlite compiles the run and CyRK runs")
    kind = "ode"
    methods = ("RK45", "RK23", "DOP853")  # the explicit methods of CyRK that are also scipy's
    default_method = "RK45"
    compiled = True
    packages = ("CyRK", "numba")

    @property
    def formulations(self) -> tuple[str, ...]:
        """The explicit formulations with a compiled right-hand side, and those that correct
        the state with a compiled loop of their own (CyRK has no hook between steps)."""
        return compiled_formulations(lambda cls: cls.kind == "ode" and (
            cls.kernels.loop is not None if cls.corrects_state else cls.kernels.loop is None))

    def needs(self, formulation_class: type[Formulation]) -> tuple[str, ...]:
        return ("numba",) if formulation_class.corrects_state else self.packages  # a loop of driftlab's: no CyRK

    def refuse(self, formulation_class: type[Formulation], method: str) -> None:
        super().refuse(formulation_class, method)
        if formulation_class.corrects_state:
            if method != "RK45":
                raise UsageError(f"backend 'cyrk' runs formulation {formulation_class.name!r} with RK45 only, not "
                                 f"{method!r}: CyRK has no hook after each step, so the correction runs on a "
                                 "compiled RK45 loop of driftlab's own (use --method RK45, or --backend scipy)")
            return
        require_tested_version("CyRK", INTERNALS_TESTED, "backend 'cyrk'")

    def runs_by_default(self, model: Model, formulation_name: str, method: str | None) -> bool:
        """Where llvmlite compiles the run (no numba to load, which a short run would not
        recoup) by one of its methods and CyRK can run (installed in a tested version, on a
        CPU it was built for)."""
        kernels = get_formulation(formulation_name).kernels
        if kernels is None or not kernels.translated or kernels.loop is not None or method not in (None, *self.methods):
            return False
        if not _can_run():  # first: without llvmlite, simulate.kernels.llvm cannot even be imported
            return False
        from simulate.kernels import llvm

        return llvm.compiles(model, formulation_name)

    def worth_compiling(self, formulation_class: type[Formulation], model: Model | None = None) -> bool:
        """A correction's compiled loop, and a right-hand side that llvmlite compiles (for the
        model, where one is given: ``runs_by_default``); numba's right-hand side of a formulation
        it does not translate takes longer to compile than scipy takes for the study's runs."""
        if formulation_class.corrects_state:
            return True
        if model is None:
            return formulation_class.kernels is not None and formulation_class.kernels.translated
        return self.runs_by_default(model, formulation_class.name, None)

    def block_rows(self, formulation: Formulation) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """The recorded columns of a block of samples, computed by the compiled formulation."""
        return compiler(formulation).sample_rows_function(formulation.model, formulation)

    def solve(self, run: Integration) -> None:
        """The initial state and every accepted step (or the ``sample_dt`` grid, from dense
        output) to ``on_samples``, after the solve; ``on_progress(t)`` during the solve too."""
        if run.formulation.corrects_state:
            from simulate.backends import cyrk_projection
            return cyrk_projection.solve(run)
        _solve_compiled(run)

    def statistics(self, run: Integration) -> dict:
        if run.formulation.corrects_state:  # the projection loop's counts
            from simulate.backends import cyrk_projection
            return cyrk_projection.statistics(run.stats)
        return dict(run.stats)


@cache
def _can_run() -> bool:
    from simulate.backends.cyrk_api import api

    if not installed("llvmlite"):
        return False
    try:
        BACKEND.refuse(get_formulation("acceleration"), BACKEND.default_method)
        api()
    except UsageError:
        return False
    return True


def _solve_compiled(run: Integration) -> None:
    from simulate.backends.cyrk_api import api
    from simulate.kernels.abi import control_block, kernel_args

    formulation, y0, duration, method, rtol, atol, sample_dt = (run.formulation, run.y0, run.duration, run.method,
                                                                run.rtol, run.atol, run.sample_dt)
    run.stats = NO_COUNTS
    formulation.check_start(0.0, y0)  # as on scipy: a failure here fails the run before its first sample
    step = first_step(formulation.rhs, y0, duration, method=method, rtol=rtol, atol=atol)
    y0 = np.ascontiguousarray(y0, dtype=np.float64)
    control = control_block()
    args = kernel_args(formulation, control)
    address = compiler(formulation).rhs_address(formulation.model, formulation.name)
    cyrk = api()
    result, stop = _solve_watched(lambda: _solve(cyrk, address, y0, float(duration), method, args, rtol, atol, step,
                                                 dense=sample_dt is not None), control, run.on_progress)
    if not result:
        raise MemoryError("CyRK could not allocate its solver")
    try:
        size, steps = cyrk.size(result), cyrk.steps(result)
        t = np.ctypeslib.as_array(cyrk.t(result), (size,)).copy()
        y = np.ctypeslib.as_array(cyrk.y(result), (size, cyrk.num_dy(result))).copy()
        run.stats = {"steps": int(steps), "corrections": 0, "nfev": int(control[2]) + EVALUATIONS, "njev": 0,
                     "nlu": 0}
        # CyRK may store the step it failed on (NaN from a singular system, say): keep the
        # states before the first non-finite one (y0 is finite, so at least y0)
        finite = np.all(np.isfinite(y), axis=1)
        kept = size if finite.all() else int(np.argmin(finite))
        t, y = t[:kept], y[:kept]
        run.t = float(t[-1])  # where a stop during the solve is reported
        reason = ""
        if stop is None and not cyrk.success(result):
            reason = f"CyRK {method} gave up after t={number(t[-1])}: {cyrk.message(cyrk.status(result))}"
        elif stop is None and kept < size:
            reason = f"the state is not finite after t={number(t[-1])}"
        if sample_dt is None:
            blocks = ((t[start:start + BLOCK], y[start:start + BLOCK]) for start in range(0, t.size, BLOCK))
        else:
            sampled_to = float(t[-1])
            if not cyrk.success(result):
                # CyRK keeps no dense output of a solve that failed or was stopped: solve again
                # to the last grid time the first one passed. It takes the same steps (they
                # depend on the states only) but its last, cut to end there, so the grid is
                # scipy's to round-off but in that last step (to the integration error)
                cyrk.free(result)
                result = 0  # freed: not again below, whatever _solve_again does
                grid = grid_points(max(1, int(sampled_to / sample_dt) - 1), sample_dt, sampled_to, finished=False)
                sampled_to = float(grid[-1]) if grid.size else 0.0
                result = _solve_again(cyrk, address, formulation, y0, sampled_to, method, rtol, atol, step)
            blocks = _dense_blocks(cyrk, result, y0, sample_dt, sampled_to, finished=not reason and stop is None)
        _hand_on(blocks, run, report=stop is None)
    finally:
        if result:
            cyrk.free(result)
    if stop is not None:
        raise stop
    if reason:
        raise NumericalFailure(reason)


def _solve_again(cyrk, address: int, formulation: Formulation, y0: np.ndarray, end: float, method: str,
                 rtol: float, atol: float, step: float) -> int:
    """A second solve from 0 to ``end`` with the same first step (at most half the span, as
    CyRK accepts), kept for its dense output: its result, or 0 if it did not succeed either
    (then the grid has only the initial state). It takes as long as the first took to get
    there; a second Ctrl-C stops it (``_solve_watched``)."""
    from simulate.kernels.abi import control_block, kernel_args

    if end <= 0.0:
        return 0
    control = control_block()  # the first one's stop is set
    args = kernel_args(formulation, control)
    result, stop = _solve_watched(lambda: _solve(cyrk, address, y0, end, method, args, rtol, atol,
                                                 min(step, end / 2), dense=True), control, None)
    if result and (stop is not None or not cyrk.success(result)):
        cyrk.free(result)
        return 0
    return result or 0


def _dense_blocks(api, result, y0: np.ndarray, sample_dt: float, t_end: float, finished: bool):
    """The initial state, then the ``sample_dt`` grid up to ``t_end`` from CyRK's dense
    output, ``BLOCK`` points at a time: a 10^7-sample run never holds more than a block.
    Without a result (``_solve_again``'s 0), the initial state only."""
    yield np.array([0.0]), y0[None, :]
    if not result:
        return
    first = max(1, int(t_end / sample_dt) - 1)  # the grid's last points, to count it without making it
    count = first - 1 + grid_points(first, sample_dt, t_end, finished).size
    for start in range(1, count + 1, BLOCK):
        times = np.arange(start, min(start + BLOCK, count + 1)) * sample_dt  # as grid_points computes them
        states = np.empty((times.size, y0.size))
        # the last k * dt may pass t_end by a rounding (grid_blocks leaves it room): CyRK's
        # dense output refuses a t outside the solve, so that one is taken at t_end itself
        queried = np.minimum(times, t_end)
        status = api.call_vectorized(result, queried.ctypes.data, times.size, states.ctypes.data)
        if status != api.NO_ERROR:  # states would hold whatever memory np.empty gave
            raise RuntimeError(f"CyRK's dense output at t={number(times[0])}..{number(times[-1])}: {api.message(status)}")
        yield times, states


def _hand_on(blocks, run: Integration, report: bool) -> None:
    """Each block to ``on_samples``, with a progress report after it (``report``); an
    ``Interrupted`` from the report drops the rest (``run.t``: that block's end)."""
    for times, states in blocks:
        run.on_samples(times, states)
        if report:
            run.t = float(times[-1])
            run.progress(run.t)


def compiler(formulation: Formulation):
    """The module that compiles ``formulation`` on its model: ``simulate.kernels.llvm``
    where it can (no numba to load), else numba's ``simulate.kernels.templates``. Both have
    ``rhs_address`` and ``sample_rows_function``."""
    from simulate.kernels import llvm

    if llvm.compiles(formulation.model, formulation.name):
        return llvm
    from simulate.kernels import templates

    return templates


def _solve(api, address: int, y0: np.ndarray, duration: float, method: str, args: np.ndarray,
           rtol: float, atol: float, step: float, dense: bool) -> int:
    """One call of CyRK's C solver from t = 0 to ``duration`` with the compiled
    right-hand side at ``address``, starting with ``step``: the solver's result (a
    pointer, kept alive, as the dense output needs it; the caller frees it)."""
    rtols, atols, no_t_eval = np.array([rtol]), np.array([atol]), np.empty(0)
    from simulate.backends.cyrk_api import METHOD_NUMBERS

    return api.solve(
        address, 0.0, duration, y0.ctypes.data, y0.size, METHOD_NUMBERS[method],
        0, 0,  # expected size (0: CyRK guesses), extra outputs
        args.ctypes.data, args.nbytes, 0, 2000,  # max steps (0: no limit), max RAM [MB]
        dense, no_t_eval.ctypes.data, 0,  # dense output (for a grid); no t_eval
        None, None, 0,  # pre-evaluation hook, events
        rtols.ctypes.data, 1, atols.ctypes.data, 1, np.inf, step,  # max step, first step
        True)  # keep the solver: the dense output needs it


def _solve_watched(solve: Callable[[], int], control: np.ndarray,
                   on_progress: Callable[[float], None] | None) -> tuple[int, Interrupted | None]:
    """``solve()`` (one call into CyRK, which ctypes makes without the GIL) on a thread of
    its own, while this thread reports the ``t`` it has reached every ``PROGRESS_S`` and
    stays free to take signals. An ``Interrupted`` from ``on_progress`` (or any exception
    here, KeyboardInterrupt say) sets the control block's stop flag, on which the compiled
    right-hand side answers NaN and CyRK ends at its next evaluation. Returns the result
    and the ``Interrupted``, if there was one."""
    out: dict[str, int] = {}
    worker = threading.Thread(target=lambda: out.setdefault("result", solve()), name="cyrk", daemon=True)
    worker.start()
    stop = None
    try:
        while worker.is_alive():
            worker.join(PROGRESS_S)
            if on_progress is not None and worker.is_alive():
                on_progress(float(control[1]))
    except Interrupted as requested:
        stop = requested
    finally:
        control[0] = 1.0  # a no-op once the solve is over; otherwise it ends the solve
        worker.join()
    return out["result"], stop


BACKEND = Cyrk()
# the formulations whose right-hand side CyRK integrates (projection: its own loop)
FORMULATIONS = tuple(name for name in BACKEND.formulations if not get_formulation(name).corrects_state)
integrate = BACKEND.integrate  # the module's entry point, for callers that hold the module
