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
A run is a sequence of C++ calls of up to 65,536 steps each (``SEGMENT_STEPS``), each
handed on before the next, which goes on with the step size the last one would have tried
next, so memory stays bounded and the steps are those of one call (docs/compiled.md). Many
steps per call are what make it fast, and also why ``projection`` cannot run on CyRK: there
is no hook between steps to correct the state, so it runs on a compiled RK45 loop of
driftlab's own instead (``cyrk_projection``). Each call runs on a thread of its own, so that
this one reports progress and takes Ctrl-C; a stop reaches the solver through the compiled
right-hand side (``simulate.kernels.abi``).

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
from simulate.backends import grid_blocks, installed, require_tested_version
from simulate.backends.base import Backend, Integration
from simulate.backends.cyrk_api import BUDGET_SPENT
from simulate.backends.first_step import EVALUATIONS, first_step
from simulate.errors import Interrupted, NumericalFailure, UsageError
from simulate.formulations import compiled_formulations, get_formulation
from simulate.formulations.base import Formulation
from simulate.models.base import Model

BLOCK = 4096  # samples handed on at a time, with a progress report after each block
SEGMENT_STEPS = 65536  # steps of one CyRK call at most: what it stores before they are handed on
SEGMENT_DENSE_STEPS = 16384  # on a --sample-dt grid, which keeps each step's interpolant too
MAX_RAM_MB = 256  # what CyRK may store in one call (it stops there), for a call without a budget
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
        output) to ``on_samples``, after each call; ``on_progress(t)`` during the calls too."""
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
    """The run as a sequence of CyRK calls of at most ``SEGMENT_STEPS`` steps each (on a
    grid ``SEGMENT_DENSE_STEPS``), every one handed on before the next starts, so that
    memory stays bounded however long the run, and a stop hands on one call's steps at most.
    Each call starts where the last one stopped, with the step size its solver would have
    tried next (``cyrk_api.next_step_size``), so the steps are those of one call: the
    derivative at the start is the one the last step ended with, and the step-size control
    carries nothing else from step to step."""
    from simulate.backends.cyrk_api import api
    from simulate.kernels.abi import control_block, kernel_args

    formulation, y0, duration, sample_dt = run.formulation, run.y0, float(run.duration), run.sample_dt
    run.stats = NO_COUNTS
    formulation.check_start(0.0, y0)  # as on scipy: a failure here fails the run before its first sample
    step = first_step(formulation.rhs, y0, duration, method=run.method, rtol=run.rtol, atol=run.atol)
    control = control_block()
    solve = _Segments(api(), compiler(formulation).rhs_address(formulation.model, formulation.name),
                      kernel_args(formulation, control), control, run)
    t, y = 0.0, np.ascontiguousarray(y0, dtype=np.float64)
    grid = None if sample_dt is None else _Grid(sample_dt, duration)
    run.on_samples(np.array([0.0]), y[None, :])
    steps = evaluations = 0
    try:
        while True:
            segment = solve(t, y, step, grid)
            steps += segment.steps
            # a later call's first evaluation (the derivative where it starts) repeats the last step's last
            evaluations += segment.evaluations - (t > 0.0)
            run.stats = {"steps": steps, "corrections": 0, "nfev": evaluations + EVALUATIONS, "njev": 0, "nlu": 0}
            if segment.end[0] > t:
                run.t = segment.end[0]  # where a stop is reported, and a failure on a grid
            _hand_on(segment.blocks, run, report=segment.stop is None)
            if segment.stop is not None:
                raise segment.stop
            if segment.failure:
                raise NumericalFailure(segment.failure)
            if segment.done:
                return
            t, y, step = segment.end
    finally:
        solve.free()


class _Segment:
    """One CyRK call's part of the run: its blocks of samples to hand on, its steps and
    evaluations, how it ended (``done``, ``stop``, ``failure``) and, if the run goes on,
    where the next call starts: ``end`` = (t, y, step size to try)."""

    def __init__(self, blocks, steps: int, evaluations: float, end: tuple, done=False, stop=None, failure=""):
        self.blocks, self.steps, self.evaluations, self.end = blocks, steps, evaluations, end
        self.done, self.stop, self.failure = done, stop, failure


class _Grid:
    """The ``sample_dt`` grid of a run: ``next`` is the index of the first grid time not yet sampled."""

    def __init__(self, dt: float, duration: float):
        self.dt, self.duration, self.next = dt, duration, 1

    def blocks(self, cyrk, result: int, y0: np.ndarray, to: float, finished: bool):
        """The grid times up to ``to`` not yet sampled, and the states there from the call's
        dense output, ``BLOCK`` at a time (one step of a run at rest may span the whole grid)."""
        for times in grid_blocks(self.next, self.dt, to, finished):
            states = np.empty((times.size, y0.size))
            # the last k * dt may pass the end by a rounding (grid_blocks leaves it room): CyRK's
            # dense output refuses a t outside the solve, so that one is taken at the end itself
            queried = np.minimum(times, self.duration)
            status = cyrk.call_vectorized(result, queried.ctypes.data, times.size, states.ctypes.data)
            if status != cyrk.NO_ERROR:  # states would hold whatever memory np.empty gave
                raise RuntimeError(f"CyRK's dense output at t={number(times[0])}..{number(times[-1])}: "
                                   f"{cyrk.message(status)}")
            self.next += times.size
            yield times, states


class _Segments:
    """Calls of CyRK from a state to the end of the run, each on a budget of steps."""

    def __init__(self, cyrk, address: int, args: np.ndarray, control: np.ndarray, run: Integration):
        self.cyrk, self.address, self.args, self.control, self.run = cyrk, address, args, control, run
        self.result = 0  # the last call's result, whose solver is kept (for its step size)

    def free(self) -> None:
        if self.result:
            self.cyrk.free(self.result)
            self.result = 0

    def __call__(self, t: float, y: np.ndarray, step: float, grid: _Grid | None) -> _Segment:
        """The next segment from (t, y), starting with ``step``: one call, or, where CyRK
        could not start the next one where it ended (a step size longer than half of what
        is left), solved again to end a step earlier, then 2, 4, ... steps (the same steps,
        fewer of them; at worst, the rest of the run in one call)."""
        budget, fewer = (SEGMENT_STEPS if grid is None else SEGMENT_DENSE_STEPS), 1
        while True:
            segment = self._segment(t, y, step, grid, budget)
            if segment is not None:
                return segment
            budget, fewer = max(0, self.steps - fewer), 2 * fewer

    def _call(self, t: float, y: np.ndarray, step: float, budget: int, dense: bool):
        """One call from (t, y) with ``step`` on ``budget`` steps (0: CyRK's memory bound
        only): copies of the times and states it stored, its status, and the Interrupted,
        if there was one (``self.steps``, ``self.evaluations``: its counts)."""
        self.free()
        cyrk, run = self.cyrk, self.run
        self.control[0] = 0.0  # the previous call's end set it
        before = float(self.control[2])
        result, stop = _solve_watched(lambda: _solve(cyrk, self.address, t, y, run.duration, run.method, self.args,
                                                     run.rtol, run.atol, step, budget, dense),
                                      self.control, run.on_progress)
        if not result:
            raise MemoryError("CyRK could not allocate its solver")
        self.result = result
        self.steps, self.evaluations = int(cyrk.steps(result)), int(self.control[2] - before)
        size = cyrk.size(result)
        stored_t = np.ctypeslib.as_array(cyrk.t(result), (size,)).copy() if size else np.empty(0)
        stored_y = np.ctypeslib.as_array(cyrk.y(result), (size, y.size)).copy() if size else np.empty((0, y.size))
        return stored_t, stored_y, cyrk.status(result), stop

    def _end(self) -> tuple[float, np.ndarray, float]:
        """Where the last call stopped, and the step size its solver would try next."""
        cyrk, result = self.cyrk, self.result
        return (float(cyrk.t_now(result)), np.ctypeslib.as_array(cyrk.y_now(result), (self.run.y0.size,)).copy(),
                cyrk.next_step_size(result))

    def _segment(self, t: float, y: np.ndarray, step: float, grid: _Grid | None, budget: int) -> _Segment | None:
        """One call as a ``_Segment``, or None if it must be solved again on fewer steps."""
        cyrk, method, duration = self.cyrk, self.run.method, self.run.duration
        stored_t, stored_y, status, stop = self._call(t, y, step, budget, dense=grid is not None)
        success, spent = cyrk.success(self.result), status in BUDGET_SPENT
        end = (t, None, 0.0)
        if spent:
            end = self._end()
            if end[2] > 0.5 * abs(duration - end[0]):  # CyRK's limit on a first step
                if budget == 0:
                    raise NumericalFailure(f"CyRK {method} cannot go on after t={number(end[0])}: its next step is "
                                           "more than half of what is left, and it stored as many steps as it may")
                return None
        # the first state stored is where the call started (already handed on). CyRK may
        # store the step it failed on (NaN from a singular system, say): keep the states
        # before the first non-finite one
        finite = np.all(np.isfinite(stored_y), axis=1)
        kept = finite.size if finite.all() else int(np.argmin(finite))
        reached = float(stored_t[kept - 1]) if kept else t
        if not spent:
            end = (reached, None, 0.0)
        failure = ""
        if stop is None and not success and not spent:
            failure = f"CyRK {method} gave up after t={number(reached)}: {cyrk.message(status)}"
        elif stop is None and kept < finite.size:
            failure = f"the state is not finite after t={number(reached)}"
        if grid is None:
            blocks = _blocks(stored_t[1:kept], stored_y[1:kept])
        else:
            # the grid up to the end of the call, or up to the step before the one it failed or
            # stopped on (a step it stores too, with the interpolant of a step it did not accept)
            last = kept - 1 if success or spent else min(kept, finite.size - 1) - 1
            sampled_to = float(stored_t[last]) if last >= 0 else t
            cyrk.allow_dense_output(self.result)
            blocks = grid.blocks(cyrk, self.result, y, sampled_to, finished=success and not failure)
        return _Segment(blocks, self.steps, self.evaluations, end, done=success and not failure, stop=stop,
                        failure=failure)


def _blocks(t: np.ndarray, y: np.ndarray):
    """``t`` and ``y`` in blocks of ``BLOCK`` samples."""
    return ((t[start:start + BLOCK], y[start:start + BLOCK]) for start in range(0, t.size, BLOCK))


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


def _solve(api, address: int, t_start: float, y0: np.ndarray, t_end: float, method: str, args: np.ndarray,
           rtol: float, atol: float, step: float, budget: int, dense: bool) -> int:
    """One call of CyRK's C solver from ``t_start`` to ``t_end`` with the compiled
    right-hand side at ``address``, starting with ``step``, on ``budget`` steps (0: its
    memory bound only): the solver's result (a pointer, with the solver kept for its step
    size and the dense output; the caller frees it)."""
    rtols, atols, no_t_eval = np.array([rtol]), np.array([atol]), np.empty(0)
    from simulate.backends.cyrk_api import METHOD_NUMBERS

    return api.solve(
        address, t_start, t_end, y0.ctypes.data, y0.size, METHOD_NUMBERS[method],
        0, 0,  # expected size (0: CyRK guesses), extra outputs
        args.ctypes.data, args.nbytes, budget, MAX_RAM_MB,  # max steps, max RAM [MB] (bounds budget 0)
        dense, no_t_eval.ctypes.data, 0,  # dense output (for a grid); no t_eval
        None, None, 0,  # pre-evaluation hook, events
        rtols.ctypes.data, 1, atols.ctypes.data, 1, np.inf, step,  # max step, first step
        True)  # keep the solver: its step size goes on to the next call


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
