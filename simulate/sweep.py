"""Sweeps: a grid of runs (models x formulations x tolerances x parameters) from a TOML
file, run in parallel on the local cores or on a Dask cluster, one recording per point.

    [sweep]
    models = ["pendulum"]
    formulations = ["acceleration", "projection"]
    rtol = [1e-4, 1e-6, 1e-8]

    [pendulum]
    v0 = [1.0, 4.0]
    duration = 20

A list is a grid axis, a scalar is fixed. ``models`` names built-in or installed models, or
model files (``"models/hoop.py"``, relative to the sweep's file); each model's own section
is named after the model (``[hoop]``, the name its file declares). The whole file, and every point of the grid as
a ``Run``, is validated before any work starts. The recordings go to one folder with an
index, ``sweep.json``. A point that fails numerically is recorded as failed; a point
whose worker process dies is retried once, then marked failed ("worker lost twice").

Workers compute a point into their own temporary folder and send the bytes back, so the
folder is written by this process only and a Dask cluster needs no shared file system.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import multiprocessing
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
import tomllib
import uuid
from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from tqdm import tqdm

from analyze.locked_files import LockedTemporary, remove_stale_temporaries, write_atomically
from analyze.output import quiet_numerics, shown
from analyze.text import REASON_WIDTH, progress_bar, shorten
from simulate.errors import UsageError
from simulate.formulations import FORMULATIONS
from simulate.models import MODELS, distinct_models, get_model, is_model_file
from simulate.run import Run, _Prepared, record

INDEX = "sweep.json"
RUN_SETTINGS = {"rtol": float, "atol": float, "method": str, "duration": float, "sample_dt": float}
OPTIONS = {opt.name: opt for cls in FORMULATIONS.values() for opt in cls.options}
LOST_TWICE = "worker lost twice"
SCHEDULER_LOST = "lost with the Dask scheduler (rerun the sweep to resume)"
SCHEDULER_TIMEOUT_S = 10  # to connect to a Dask scheduler and hear from it
INDEX_EVERY_S = 1.0  # the index is rewritten at most this often while points complete


@dataclass(frozen=True)
class Point:
    run: Run
    file: str


# ---------------------------------------------------------------- the config file


def load(path: str | Path) -> list[Point]:
    """Every point of the sweep in ``path``, validated; raises UsageError naming the field."""
    path = Path(path)
    try:
        config = tomllib.loads(path.read_text())
    except OSError as error:
        raise UsageError(f"{str(path)!r}: cannot read: {error.strerror}") from None  # (a folder's name may be "")
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise UsageError(f"{path.name}: invalid TOML: {error}") from None
    except RecursionError:  # tomllib parses nested arrays and tables by recursion
        raise UsageError(f"{path.name}: invalid TOML: nested too deeply") from None
    try:
        return _points(config, path.parent)
    except UsageError as error:
        raise UsageError(f"{path.name}: {error}") from None


def _points(config: dict, folder: Path) -> list[Point]:
    sweep = config.get("sweep")
    if not isinstance(sweep, dict):
        raise UsageError("missing the [sweep] section")
    shared = {"models": str, "formulations": str} | RUN_SETTINGS | _option_types()
    axes = _section("sweep", sweep, shared)
    if "models" not in axes:
        raise UsageError("[sweep] models: missing (a list of: " + ", ".join(MODELS) + ")")
    for value in axes.get("formulations", ()):
        if value not in FORMULATIONS:
            raise UsageError(f"[sweep] formulations: unknown formulation {shown(value)} (known: {', '.join(FORMULATIONS)})")
    names = [_model(name, folder) for name in axes.pop("models")]
    models = {model.name: name for name, model in zip(names, distinct_models(names, "[sweep] models"))}
    formulations = axes.pop("formulations", ["acceleration"])
    for name in config:
        if name != "sweep" and name not in models:
            raise UsageError(f"unknown section [{name}] (sections: [sweep] and one per model of "
                             f"[sweep] models: {', '.join(models)})")
    for option in OPTIONS:
        if option in axes and not any(option in _option_names(f) for f in formulations):
            raise UsageError(f"[sweep] {option}: none of the formulations {formulations} takes it")
    points = [point for name, model in models.items()
              for point in _model_points(model, formulations, axes, config.get(name, {}))]
    if not points:
        raise UsageError(f"[sweep]: no point: none of the formulations {formulations} applies to {models}")
    return _unique(points)


def _model(name: str, folder: Path) -> str:
    """A model of ``[sweep] models``: a built-in or installed model's name, or a model file,
    its path relative to the sweep's file (made absolute: workers may run elsewhere)."""
    if is_model_file(name):
        name = str((folder / name).resolve())
    try:
        get_model(name)
    except UsageError as error:
        raise UsageError(f"[sweep] models: {error}") from None
    return name


def _option_types() -> dict:
    return {name: str if opt.choices else float for name, opt in OPTIONS.items()}


def _option_names(formulation: str) -> set[str]:
    return {opt.name for opt in FORMULATIONS[formulation].options}


def _section(name: str, section, types: dict) -> dict[str, list]:
    """A section's keys as lists of values (a scalar is a list of one), checked against ``types``."""
    if not isinstance(section, dict):
        raise UsageError(f"{name}: must be a section [{name}], got {shown(section)}")
    axes = {}
    for key, raw in section.items():
        if key not in types:
            raise UsageError(f"[{name}] {key}: unknown key (known: {', '.join(types)})")
        values = raw if isinstance(raw, list) else [raw]
        if not values:
            raise UsageError(f"[{name}] {key}: an empty list")
        axes[key] = [_typed(f"[{name}] {key}", value, types[key]) for value in values]
    return axes


def _typed(where: str, value, kind: type):
    if kind is str:
        if not isinstance(value, str):
            raise UsageError(f"{where}: must be a string, got {shown(value)}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UsageError(f"{where}: must be a number, got {shown(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer of hundreds of digits
        raise UsageError(f"{where}: an integer of {len(str(abs(value)))} digits is beyond a float's range") from None
    if not math.isfinite(number):
        raise UsageError(f"{where}: must be a finite number, got {value!r}")
    return number


def _model_points(model_name: str, formulations: list[str], shared: dict, section) -> list[Point]:
    model = get_model(model_name)
    parameters = {prm.name: float for prm in model.parameters}
    initial = {f"{name}0": float for name in model.state_names}  # x0 = ... like the CLI's --x0
    axes = shared | _section(model.name, section, parameters | initial | RUN_SETTINGS | _option_types())
    varied = [key for key, values in axes.items() if len(values) > 1]
    points = []
    for formulation in formulations:
        cls = FORMULATIONS[formulation]
        if cls.needs_position_constraint and model.phi is None:
            continue  # as in the study: e.g. ggl has nothing to stabilize on the vehicle
        keys = [key for key in axes if key not in OPTIONS or key in _option_names(formulation)]
        for values in itertools.product(*(axes[key] for key in keys)):
            chosen = dict(zip(keys, values))
            run = Run(model=model_name, formulation=formulation,
                      parameters={k: v for k, v in chosen.items() if k in parameters},
                      initial_state={k[:-1]: v for k, v in chosen.items() if k in initial},
                      formulation_options={k: v for k, v in chosen.items() if k in OPTIONS},
                      **{k: v for k, v in chosen.items() if k in RUN_SETTINGS})
            points.append(Point(run, _filename(run, {k: chosen[k] for k in varied if k in chosen})))
    return points


def _filename(run: Run, varied: dict) -> str:
    """``Run.base_filename()`` (model, formulation, options, method, rtol) plus the other
    varied values, so the name says which point it is."""
    shown = {"method", "rtol"} | set(OPTIONS)
    extra = "".join(f"_{key}={value:g}" for key, value in varied.items() if key not in shown)
    return run.base_filename().removesuffix(".mcap") + extra + ".mcap"


def _unique(points: list[Point]) -> list[Point]:
    """Validate every point as simulate would, and make the file names unique (``:g`` and
    the default name's ``rtol1e-04`` round, so two points may share one)."""
    for point in points:
        try:
            _Prepared(point.run)
        except UsageError as error:
            raise UsageError(f"point {point.file.removesuffix('.mcap')}: {error}") from None
    counts = Counter(point.file for point in points)
    seen = Counter()
    unique = []
    for point in points:
        if counts[point.file] > 1:
            seen[point.file] += 1
            point = Point(point.run, point.file.removesuffix(".mcap") + f"_{seen[point.file]}.mcap")
        unique.append(point)
    return unique


# ---------------------------------------------------------------- one point, on a worker


_point_folder = None  # the temporary folder of the point this worker computes


def record_point(run: Run, file: str) -> tuple[dict, bytes]:
    """Compute one point (on a worker): its outcome and its recording's bytes."""
    global _point_folder
    quiet_numerics()  # a worker is a process of its own: the command's filter is not its
    with tempfile.TemporaryDirectory(prefix="driftlab-sweep-") as folder:
        _point_folder = folder  # for _exit_with_the_sweep to remove
        path = Path(folder) / file
        try:
            outcome = record(run, path)
        except Exception as error:  # anything else is this point's failure, not the sweep's
            return _failed(f"{type(error).__name__}: {error}")
        return {"status": outcome.status, "reason": outcome.reason, "stats": outcome.stats}, path.read_bytes()


# ---------------------------------------------------------------- running a sweep


class _Index:
    """``sweep.json``: one entry per point, rewritten atomically as points complete.

    A point whose entry in the folder's previous index has the same run settings, says it
    was recorded, and whose recording is still there, keeps that entry: it is not run
    again (resume). Every other point starts as ``pending``; entries of the previous index
    that are no point of this sweep are dropped, so the index lists this sweep only."""

    def __init__(self, out: Path, points: list[Point]):
        self.path = out / INDEX
        recorded = _recorded_entries(self.path)
        self.entries = []
        for point in points:
            entry = {"file": point.file, **asdict(point.run), "status": "pending", "reason": "", "attempts": 0,
                     "stats": {}, "recorded": False}
            done = recorded.get(point.file)
            if done is not None and _same_run(done, entry) and (out / point.file).is_file():
                entry = done
            self.entries.append(entry)
        self.written = 0.0
        self.write()

    def set(self, i: int, status: str, reason: str, stats: dict, attempts: int, recorded: bool) -> None:
        self.entries[i].update(status=status, reason=reason, stats=stats, attempts=attempts, recorded=recorded)
        if time.monotonic() - self.written > INDEX_EVERY_S:
            self.write()

    def write(self) -> None:
        # one entry a line, by json's C encoder (an indented dump is Python's: 20 ms for the study's 326 points)
        points = ",\n".join(json.dumps(entry) for entry in self.entries)
        write_atomically(self.path, f'{{"schema": "driftlab.sweep/1", "points": [\n{points}\n]}}\n'.encode())
        self.written = time.monotonic()


def _recorded_entries(path: Path) -> dict[str, dict]:
    """The entries of the index at ``path`` whose point was recorded, by file (none if the
    index is missing or unreadable: then every point is run)."""
    try:
        entries = json.loads(path.read_text())["points"]
        return {entry["file"]: entry for entry in entries if entry.get("recorded") is True}
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AttributeError):
        return {}


def _same_run(entry: dict, fresh: dict) -> bool:
    """Whether two entries are of the same point: every run setting equal (as JSON has them)."""
    settings = [field.name for field in fields(Run)]
    return json.loads(json.dumps({key: fresh[key] for key in settings})) == {key: entry.get(key) for key in settings}


def recorded_count(entries: list[dict]) -> int:
    return sum(entry["recorded"] for entry in entries)


class SweepInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM during a sweep; ``entries`` is its index as written: the finished
    points are in it (and in the folder), the others are ``pending``."""

    def __init__(self, entries: list[dict]):
        super().__init__()
        self.entries = entries


def run_sweep(points: list[Point], out: str | Path, *, workers: int | None = None, scheduler: str | None = None,
              progress: bool | None = None, label: str = "sweep") -> list[dict]:
    """Run every point not already recorded in ``out`` (see ``_Index``), locally on
    ``workers`` processes (default: every core) or on the Dask cluster at ``scheduler``;
    returns the index entries. Interrupted, it raises ``SweepInterrupted``."""
    out = Path(out)
    client = _dask_client(scheduler) if scheduler else None  # an unreachable cluster: nothing written
    try:
        out.mkdir(parents=True, exist_ok=True)
        index = _Index(out, points)
    except OSError as error:
        raise UsageError(f"cannot write in the output folder {str(out)!r}: {error.strerror}") from None
    todo = [i for i, entry in enumerate(index.entries) if not entry["recorded"]]
    _remove_stale_recordings(out, {points[i].file for i in todo})
    if len(todo) < len(points):
        tqdm.write(f"sweep: resuming in {out}/: {len(points) - len(todo)} of {len(points)} points already recorded "
                   "(skipped)")
    with progress_bar(len(todo), label, "run", progress) as bar:
        def finish(i: int, result: tuple[dict, bytes], attempts: int = 1) -> None:
            outcome, data = result
            if data:
                _write_recording(out / points[i].file, data)
            else:  # no recording (its worker was lost): no stale one from an earlier sweep either
                (out / points[i].file).unlink(missing_ok=True)
            index.set(i, outcome["status"], outcome["reason"], outcome["stats"], attempts, recorded=bool(data))
            if outcome["status"] != "ok":
                tqdm.write(f"{points[i].file}: {outcome['status']}: {shorten(outcome['reason'], REASON_WIDTH)}")
            bar.update()

        try:
            if client is not None:
                with _quiet_distributed(), client:  # (closing a client that lost its scheduler logs too)
                    _run_dask(points, todo, client, finish)
            else:
                _run_local(points, todo, workers or os.cpu_count() or 1, finish)
        except KeyboardInterrupt:
            raise SweepInterrupted(index.entries) from None
        finally:
            index.write()
    return index.entries


def _remove_stale_recordings(out: Path, files: set[str]) -> None:
    """What ``write_atomically`` does before each write, for every recording of the sweep
    at once: the temporaries of ``files`` that a killed writer left in ``out`` removed
    (found in one listing of the folder: globbing it once a point cost the study 0.25 s)."""
    for leftover in os.listdir(out):
        target = leftover[1:].rsplit(".", 2)[0] if leftover.startswith(".") and leftover.endswith(".tmp") else None
        if target in files:
            remove_stale_temporaries(out / target)


def _write_recording(path: Path, data: bytes) -> None:
    """``data`` at ``path``, whole or not at all (``analyze.locked_files``; its stale
    temporaries were removed when the sweep started, ``_remove_stale_recordings``)."""
    with LockedTemporary(path) as temporary:
        temporary.file.write(data)
        temporary.commit()


def _failed(reason: str) -> tuple[dict, bytes]:
    return {"status": "failed", "reason": reason, "stats": {}}, b""


# multiprocessing's forkserver listens on a Unix socket at TMPDIR/pymp-XXXXXXXX/listener-XXXXXXXX,
# and a socket's path has at most 107 bytes: under a deeper TMPDIR it fails to start
_FORKSERVER_SOCKET_SUFFIX = len("/pymp-XXXXXXXX/listener-XXXXXXXX")
_UNIX_SOCKET_PATH_MAX = 107


def _start_method() -> str:
    # forkserver (or spawn): no fork of a process that holds threads (tqdm's, the pool's);
    # the preload imports driftlab once in the server instead of once per worker
    socket_path = len(os.fsencode(tempfile.gettempdir())) + _FORKSERVER_SOCKET_SUFFIX
    if "forkserver" in multiprocessing.get_all_start_methods() and socket_path <= _UNIX_SOCKET_PATH_MAX:
        return "forkserver"
    return "spawn"


def _pool(workers: int, runs: list[Run] = ()) -> ProcessPoolExecutor:
    """The pool of ``workers`` processes. Under forkserver, the server imports driftlab and
    loads what ``runs`` need (``simulate.sweep_preload``) before it forks the first worker,
    so that every worker starts with them; a server already running (an earlier sweep of
    this process) is used as it is."""
    method = _start_method()
    context = multiprocessing.get_context(method)
    if method == "forkserver":
        context.set_forkserver_preload(["simulate.sweep", "simulate.sweep_preload"])
        _start_forkserver(runs)
    return ProcessPoolExecutor(workers, mp_context=context, initializer=_exit_with_the_sweep,
                               initargs=(_sweep_alive(),))


def _start_forkserver(runs: list[Run]) -> None:
    """Start multiprocessing's forkserver (if it is not running) with ``preload_runs(runs)``
    in its environment, which it reads once, as it starts."""
    from multiprocessing import forkserver

    from simulate.sweep_preload import ENVIRONMENT

    previous = os.environ.get(ENVIRONMENT)
    os.environ[ENVIRONMENT] = json.dumps(preload_runs(runs))
    try:
        forkserver.ensure_running()
    finally:
        if previous is None:
            del os.environ[ENVIRONMENT]
        else:
            os.environ[ENVIRONMENT] = previous


def preload_runs(runs: list[Run]) -> list[dict]:
    """One run of each kind among ``runs``: model, formulation, its options, backend and
    method, which decide what a run loads (its integrator, its compiled kernels)."""
    kinds = {}
    for run in runs:
        settings = {"model": run.model, "formulation": run.formulation,
                    "formulation_options": dict(run.formulation_options), "backend": run.backend, "method": run.method}
        kinds.setdefault(json.dumps(settings, sort_keys=True), settings)
    return list(kinds.values())


_alive_pipe = None  # (read end, write end) of this process's pipe to its workers; see _sweep_alive


def _sweep_alive():
    """The read end of a pipe whose write end never leaves this process (the workers get
    the read end only; forkserver and spawn fork nothing of this process), so the pipe
    closes when this process ends, however it ends: SIGKILL included. Without it, a killed
    sweep's workers live on, idle ones waiting for work for ever, a busy one finishing its
    point for hours (each holds the pool's queues at both ends, so sees no end)."""
    global _alive_pipe
    if _alive_pipe is None:
        _alive_pipe = multiprocessing.Pipe(duplex=False)
    return _alive_pipe[0]


def _exit_with_the_sweep(sweep_alive) -> None:
    """Pool initializer: a thread that waits on ``_sweep_alive()``'s pipe and ends the worker
    when the sweep is gone (a blocking read: no polling; and portable, unlike Linux's
    PR_SET_PDEATHSIG, which watches a worker's parent: the forkserver, not the sweep).
    The point in flight is lost with the sweep anyway; its temporary folder goes first."""

    def watch():
        try:
            while True:
                sweep_alive.recv_bytes()  # nothing is ever sent: this returns only at the end
        except (EOFError, OSError):
            pass
        folder = _point_folder
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-the-sweep").start()


def _run_local(points: list[Point], todo: list[int], workers: int, finish: Callable) -> None:
    """A process pool; when a worker process dies the pool breaks and every point in flight
    fails with it, so those are charged one loss and rerun one at a time: a second loss
    is then surely the point's own, and it is marked failed."""
    fresh, suspects, lost = deque(todo), deque(), Counter()
    pool, running = _pool(workers, [points[i].run for i in todo]), {}

    def start(queue: deque) -> None:
        i = queue[0]  # taken off the queue only once submitted, in case the pool just broke
        running[pool.submit(record_point, points[i].run, points[i].file)] = i
        queue.popleft()

    try:
        while fresh or suspects or running:
            try:
                if suspects:
                    if not running:
                        start(suspects)
                else:  # at most one point per worker in flight, so a break charges few points
                    while fresh and len(running) < workers:
                        start(fresh)
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                broken = any(isinstance(future.exception(), BrokenProcessPool) for future in done)
            except BrokenProcessPool:  # a worker died since the last wait
                broken = True
            if broken:
                done, _ = wait(running)  # the whole pool is gone: collect every point in flight
                pool.shutdown(wait=True)
                pool = _pool(workers)
            for future in done:
                i = running.pop(future)
                if not isinstance(future.exception(), BrokenProcessPool):
                    finish(i, future.result(), lost[i] + 1)
                    continue
                lost[i] += 1
                if lost[i] >= 2:
                    finish(i, _failed(LOST_TWICE), 2)
                else:
                    suspects.append(i)
    except BaseException:  # e.g. Ctrl-C: the points in flight are abandoned (they stay pending)
        _kill_workers(pool)
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _kill_workers(pool: ProcessPoolExecutor) -> None:
    """End the pool's worker processes now: ``shutdown`` alone lets each finish its point
    (an interpreter exiting waits for them), which may take hours."""
    if hasattr(pool, "kill_workers"):  # Python >= 3.14
        pool.kill_workers()
    else:
        for process in list(pool._processes.values()):  # what kill_workers does, before 3.14
            process.kill()
    # a worker killed while it wrote its result leaves part of a message in the result pipe,
    # and the pool's manager thread would wait for the rest for ever (the interpreter's exit
    # joins it): with this process's end of the pipe closed too, it reads end-of-file and ends
    writer = getattr(getattr(pool, "_result_queue", None), "_writer", None)
    if writer is not None:
        writer.close()


def _dask_client(scheduler: str):
    from distributed import Client

    _check_scheduler_answers(scheduler)
    try:
        return Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s")
    except (OSError, TimeoutError, ValueError, TypeError) as error:
        raise UsageError(f"cannot reach the Dask scheduler {scheduler!r}: {error}") from None


def _check_scheduler_answers(scheduler: str) -> None:
    """Connect and shake hands with the scheduler, within SCHEDULER_TIMEOUT_S. distributed
    waits for the handshake's answer without a deadline, so that a listener that accepts
    and never answers would hang ``Client(timeout=...)`` for ever."""
    import asyncio

    from distributed.comm import connect

    async def handshake():
        comm = await connect(scheduler, timeout=SCHEDULER_TIMEOUT_S)
        await comm.close()

    try:
        with _quiet_distributed():  # a signal meanwhile: asyncio would log the tasks it cancels
            asyncio.run(asyncio.wait_for(handshake(), SCHEDULER_TIMEOUT_S))
    except TimeoutError:
        raise UsageError(f"cannot reach the Dask scheduler {scheduler!r}: no answer within "
                         f"{SCHEDULER_TIMEOUT_S:g} s") from None
    except (OSError, ValueError, TypeError) as error:
        raise UsageError(f"cannot reach the Dask scheduler {scheduler!r}: {error}") from None


def _run_dask(points: list[Point], todo: list[int], client, finish: Callable) -> None:
    """Dask's scheduler reruns a lost worker's task on another worker by itself, up to its
    ``distributed.scheduler.allowed-failures`` times, and then raises KilledWorker; a
    point that raises it is resubmitted once, then marked failed. If the scheduler itself
    is lost, so are the points not yet back: they are marked failed, not recorded."""
    from distributed import KilledWorker, as_completed
    from distributed.client import FutureCancelledError

    sweep_id = uuid.uuid4().hex[:12]  # keys unique to this sweep, even on a shared cluster
    keys = {}  # task key -> (point, attempt)

    def submit(i: int, attempt: int):
        future = client.submit(record_point, points[i].run, points[i].file,
                               key=f"driftlab-sweep-{sweep_id}-{i}-{attempt}")
        keys[future.key] = i, attempt
        return future

    futures = as_completed([submit(i, 1) for i in todo])
    for future in futures:
        i, attempt = keys.pop(future.key)
        try:
            result = future.result()
        except KilledWorker:
            if attempt == 1:
                futures.add(submit(i, 2))
                continue
            result = _failed(LOST_TWICE)
        except FutureCancelledError as error:
            result = _failed(SCHEDULER_LOST if error.reason == "scheduler-connection-lost"
                             else f"cancelled on the cluster: {error.reason}")
        except Exception as error:  # e.g. a worker without driftlab installed
            result = _failed(f"{type(error).__name__}: {error}")
        future.release()  # the recording's bytes leave the cluster's memory
        finish(i, result, attempt)


@contextmanager
def _quiet_distributed():
    """distributed logs a lost scheduler connection as errors with tracebacks (and keeps
    trying to reconnect); the sweep says it in one line per point instead."""
    families = ("distributed", "tornado", "asyncio")  # each logger: dask's config sets some levels one by one
    loggers = [logging.getLogger(name) for name in (*families, *list(logging.root.manager.loggerDict))
               if name.split(".")[0] in families]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def command(config: Path, out: Path, workers: int | None, scheduler: str | None) -> int:
    """``simulate sweep``: 0 every point ok, 3 some failed (recorded as such) or lost; bad
    input raises UsageError (exit 2) before anything is written; 130 interrupted."""
    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    if workers is not None and scheduler:
        raise UsageError("--workers is for a local sweep; the Dask cluster at --scheduler has its own workers")
    points = load(config)
    _check_out_folder(out)
    # SIGINT and SIGTERM stop the sweep at once (simulate's handler waits for a run's next
    # step, which never comes in this process); the finished points stay, with the index
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        entries = run_sweep(points, out, workers=workers, scheduler=scheduler)
    except SweepInterrupted as stop:
        print(f"simulate: sweep interrupted: {recorded_count(stop.entries)} of {len(stop.entries)} points recorded "
              f"in {out}/ (index {out / INDEX}); rerun the same sweep to resume", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("simulate: sweep interrupted before any point ran; nothing written", file=sys.stderr)
        return 130
    _mention_other_recordings(out, points)
    failed = sum(entry["status"] != "ok" for entry in entries)
    print(f"sweep: {recorded_count(entries)} of {len(entries)} points recorded in {out}/ ({failed} failed); "
          f"index {out / INDEX}")
    return 3 if failed else 0


def _check_out_folder(out: Path) -> None:
    """Refuse an output folder that cannot be written before anything runs (and without
    creating it: an unreachable cluster must leave nothing behind)."""
    existing = next(folder for folder in (out, *out.parents) if folder.exists())
    if not existing.is_dir():
        raise UsageError(f"--out {str(out)!r} is not a folder" if existing == out else
                         f"--out {str(out)!r}: {str(existing)!r} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"--out {str(out)!r}: the folder {str(existing)!r} is not writable")


def _mention_other_recordings(out: Path, points: list[Point]) -> None:
    ours = {point.file for point in points}
    others = [path for path in out.glob("*.mcap") if path.name not in ours]
    if len(others) == 1:
        print(f"sweep: 1 recording in {out}/ not a point of this sweep: left as it is, not in its index")
    elif others:
        print(f"sweep: {len(others)} recordings in {out}/ not points of this sweep: left as they are, not in its index")
