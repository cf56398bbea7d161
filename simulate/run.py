"""A run is plain data: model + parameters + formulation + solver settings.

``simulate(run)`` computes it in memory; ``record(run, path)`` streams it to an MCAP file.
Both go through ``execute``, which validates everything before any work is done.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections import deque
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from simulate import backends
from simulate.errors import UsageError, positive_number
from simulate.formulations import get_formulation
from simulate.models import Model, get_model

if TYPE_CHECKING:
    from simulate.backends import Outcome


BACKENDS = backends.BACKENDS
DEFAULT_BACKEND = backends.REFERENCE  # the reference, by the formulation's kind
FLUSH_ROWS = 4096  # samples buffered before a block is handed on
# threads computing blocks' rows at once, where that is done without the GIL (compiled):
# at 1 us a sample the rows are the longest part of a densely sampled run, and the thread
# handing them on mostly waits for them
ROWS_THREADS = 2
RTOL_RANGE = (1e-13, 0.1)  # below ~100 machine epsilons no integrator can deliver; above, nothing is controlled
DURATION_RANGE = (1e-9, 1e7)
MAX_SAMPLES = 1e8  # a uniform grid of more samples than this is surely a typo in --sample-dt
# atol when only rtol is given: the source's own ratio (ode45's defaults 1e-3/1e-6, the
# vehicle's 1e-5/1e-8), so that "rtol 1e-9" means what the study's rtol-1e-9 row does
ATOL_PER_RTOL = 1e-3


@dataclass(frozen=True)
class Run:
    model: str = "pendulum"
    parameters: Mapping[str, float] = field(default_factory=dict)
    initial_state: Mapping[str, float] = field(default_factory=dict)  # e.g. {"vx": 2.0}
    formulation: str = "acceleration"
    formulation_options: Mapping[str, float] = field(default_factory=dict)
    method: str | None = None  # None: RK45 (like ode45) for explicit formulations, IDA for DAEs
    rtol: float | None = None  # None: the model's default (the source's)
    atol: float | None = None
    duration: float | None = None
    sample_dt: float | None = None  # None: record every accepted step
    backend: str | None = None  # None: default_backend's choice

    def __post_init__(self):
        """A model file may be a ``Path``, and None means no parameters; anything else of
        the wrong type is a ``UsageError`` naming the field, not an error from deep inside."""
        if isinstance(self.model, os.PathLike):
            object.__setattr__(self, "model", os.fspath(self.model))
        if not isinstance(self.model, str):
            raise UsageError(f"Run.model: a model's name or a model file's path, got {type(self.model).__name__}")
        for name in ("parameters", "initial_state", "formulation_options"):
            value = getattr(self, name)
            if value is None:
                object.__setattr__(self, name, {})
            elif not isinstance(value, Mapping):
                raise UsageError(f"Run.{name}: a mapping of names to values (such as {{'v0': 2.0}}), "
                                 f"got {type(value).__name__} {str(value)[:40]!r}")

    def base_filename(self) -> str:
        """Model, formulation, its options, method and rtol: ``pendulum_baumgarte-omega3_RK45_rtol1e-06.mcap``
        (a fixed-step formulation has no rtol: its step is among its options)."""
        model = get_model(self.model)  # self.model may be a model file's path: the name is the model's
        rtol = self.rtol if self.rtol is not None else model.default_rtol
        options = "".join(f"-{name}{value:g}" if isinstance(value, float) else f"-{value}"
                          for name, value in sorted(self.formulation_options.items()))
        method = self.method or backends.get_backend(self.backend_name()).default_method
        if get_formulation(self.formulation).kind == "step":
            return f"{model.name}_{self.formulation}{options}_{method}.mcap"
        return f"{model.name}_{self.formulation}{options}_{method}_rtol{rtol:.0e}.mcap"

    def default_filename(self) -> str:
        """``base_filename`` plus every other setting that differs from the model's defaults,
        as ``_name=value`` (``pendulum_acceleration_RK45_rtol1e-03_v0=2_duration=100.mcap``):
        two runs that differ get different names."""
        model = get_model(self.model)
        p = model.parameter_vector(self.parameters)
        defaults = dict(zip(model.state_names, model.consistent_initial_state(p, {})))
        changed = {prm.name: self.parameters[prm.name] for prm in model.parameters
                   if prm.name in self.parameters and float(self.parameters[prm.name]) != prm.default}
        changed |= {f"{name}0": value for name, value in self.initial_state.items()
                    if float(value) != defaults.get(name)}
        default_atol = model.default_atol if self.rtol is None else self.rtol * ATOL_PER_RTOL
        settings = {"atol": (self.atol, default_atol), "duration": (self.duration, model.default_duration),
                    "sample_dt": (self.sample_dt, None)}
        changed |= {name: value for name, (value, default) in settings.items()
                    if value is not None and float(value) != default}
        if self.backend not in (None, self.backend_name(default=True)):
            changed["backend"] = self.backend
        extra = "".join(f"_{name}={value:g}" if not isinstance(value, str) else f"_{name}={value}"
                        for name, value in changed.items())
        return self.base_filename().removesuffix(".mcap") + extra + ".mcap"

    def backend_name(self, default: bool = False) -> str:
        """The backend that integrates the run (``default``: the one it gets without ``backend``)."""
        if default or self.backend is None:
            return default_backend(self.model, self.formulation, self.method)
        return self.backend


def default_backend(model: str, formulation: str, method: str | None) -> str:
    """The backend of a run that names none (``backends.default_backend``): ``cyrk`` for the
    formulations it compiles with llvmlite (acceleration and baumgarte, on a model whose
    functions it translates) by one of its methods, where it can run (CyRK and llvmlite
    installed, a CPU CyRK was built for); otherwise the reference for the formulation's kind
    (scipy, ida, python). The benchmarked rule of docs/compiled.md#the-default-backend:
    such a run is faster on cyrk from a process's first run on, and takes scipy's steps."""
    return backends.default_backend(get_model(model), get_formulation(formulation), method)


@dataclass
class Trajectory:
    """A computed run: one row per sample, columns ``model.fields``."""

    run: Run
    fields: tuple[str, ...]
    rows: np.ndarray
    status: str
    reason: str
    stats: dict[str, float]

    def column(self, name: str) -> np.ndarray:
        return self.rows[:, self.fields.index(name)]


class _Prepared:
    """A validated run, ready to integrate."""

    def __init__(self, run: Run):
        self.run = run
        self.model: Model = get_model(run.model)
        formulation_class = get_formulation(run.formulation)
        kind = formulation_class.kind
        self.backend_name = run.backend_name()
        self.backend = backends.get_backend(self.backend_name)
        self.method = run.method or self.backend.default_method
        self.backend.refuse(formulation_class, self.method)
        self.backend.load()
        if kind == "step":  # a fixed step (the formulation's option), no error control
            for name in ("rtol", "atol"):
                if getattr(run, name) is not None:
                    raise UsageError(f"formulation {run.formulation!r} takes a fixed --step, not --{name} "
                                     "(tolerances are for the adaptive formulations)")
            self.rtol = self.atol = None
        else:
            self.rtol = _positive("rtol", run.rtol, self.model.default_rtol, RTOL_RANGE)
            default_atol = self.model.default_atol if run.rtol is None else self.rtol * ATOL_PER_RTOL
            self.atol = _positive("atol", run.atol, default_atol, self.backend.atol_range)
        self.duration = _positive("duration", run.duration, self.model.default_duration, DURATION_RANGE)
        self.sample_dt = None if run.sample_dt is None else _positive("sample_dt", run.sample_dt, None,
                                                                     (self.duration / MAX_SAMPLES, self.duration))
        self.p = self.model.parameter_vector(run.parameters)
        self.y0 = self.model.consistent_initial_state(self.p, run.initial_state)
        self.formulation = formulation_class(self.model, self.p, **run.formulation_options)
        self.backend.check_plan(self.formulation, self.duration, self.sample_dt)

    def sample_rows(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The recorded columns for states ``y`` at times ``t``, computed over the whole
        block at once where there is a way: compiled, where the backend compiles the
        formulation (cyrk, ida-numba); otherwise from the model's batch functions (``model.batch``)
        where the formulation has a block-wise form; otherwise sample by sample."""
        if self._compiled_rows is not None:
            return self._compiled_rows(t, y)
        batch = getattr(self.model, "batch", None)
        rows = self._batch_rows(batch, t, y) if batch is not None else None
        return rows if rows is not None else self._rows_one_by_one(t, y)

    @property
    def rows_release_the_gil(self) -> bool:
        """Whether ``sample_rows`` runs compiled without the GIL (cyrk's, ida-numba's), so that a block's
        rows can be computed on a thread while the previous block is recorded."""
        return self._compiled_rows is not None

    @cached_property
    def _compiled_rows(self) -> Callable[[np.ndarray, np.ndarray], np.ndarray] | None:
        """The backend's compiled ``rows(t, y)`` (cyrk's, ida-numba's), or None; made on first use, so
        that validating a run (``check``) loads no compiler."""
        return self.backend.block_rows(self.formulation)

    def _batch_rows(self, batch, t: np.ndarray, y: np.ndarray) -> np.ndarray | None:
        """The rows from the model's batch functions, or None where the formulation has no
        block-wise multipliers or a system of the block is singular (the sample-by-sample
        path then says where)."""
        n, p = len(self.model.coordinates), self.p
        Q, V = y[:, :n], y[:, n:]
        try:
            lam = self.formulation.batch_multipliers(batch, t, Q, V)
        except np.linalg.LinAlgError:
            return None
        if lam is None:
            return None
        return np.hstack((t[:, None], y, batch.physical_reactions(t, Q, V, lam, p),
                          batch.residual_values(t, Q, V, p), batch.extra_values(t, Q, V, p)))

    def _rows_one_by_one(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        model, p = self.model, self.p
        rows = np.empty((len(t), len(model.fields)))
        for i, (ti, yi) in enumerate(zip(t.tolist(), y)):
            q, v = self.formulation.split(yi)
            lam = self.formulation.multipliers(ti, yi)
            rows[i] = np.concatenate(([ti], yi, model.physical_reactions(ti, q, v, lam, p),
                                      model.residual_values(ti, q, v, p), model.extra_values(ti, q, v, p)))
        return rows

    def model_record(self) -> dict[str, str] | None:
        """The MCAP ``model`` metadata record: the model's description and this run's parameters."""
        if self.model.description is None:
            return None
        return {"description": json.dumps(self.model.description, sort_keys=True)} | self._parameter_entries()

    def scene(self):
        """The run's ``simulate.scene.SceneStream``, drawn from the model's described geometry."""
        from simulate.scene import SceneStream  # imports the foxglove schemas and analyze: only when asked for

        parameters = {prm.name: float(value) for prm, value in zip(self.model.parameters, self.p)}
        return SceneStream(self.model.name, self.model.description, self.model.fields, parameters, self.duration)

    def _parameter_entries(self) -> dict[str, str]:
        return {f"parameter.{prm.name}": repr(float(value)) for prm, value in zip(self.model.parameters, self.p)}

    def description(self, status: str, reason: str, stats: Mapping[str, float]) -> dict[str, str]:
        """The MCAP ``run`` metadata record: every string a reader needs to redo the run."""
        meta = {
            "schema": "driftlab.run/1",
            "model": self.model.name,
            "formulation": self.run.formulation,
            "backend": self.backend_name,
            "method": self.method,
            "rtol": "" if self.rtol is None else repr(self.rtol),
            "atol": "" if self.atol is None else repr(self.atol),
            "duration": repr(self.duration),
            "sample_dt": "" if self.sample_dt is None else repr(self.sample_dt),
            "status": status,
            "reason": reason,
            "diagnosis": self.formulation.diagnosis,
        }
        meta |= self._parameter_entries()
        meta |= {f"initial.{name}": repr(float(value)) for name, value in zip(self.model.state_names, self.y0)}
        meta |= {f"option.{name}": value if isinstance(value, str) else repr(value)
                 for name, value in self.formulation.settings.items()}
        meta |= {f"stats.{name}": repr(value) for name, value in stats.items()}
        meta |= {f"version.{name}": version for name, version in package_versions().items()}
        return meta


def package_versions() -> dict[str, str]:
    """The versions a run's metadata records (a copy: they are read once per process, since
    reading a package's metadata costs milliseconds, the whole of a short recording's set-up)."""
    return dict(_package_versions())


@lru_cache(maxsize=1)
def _package_versions() -> dict[str, str]:
    import importlib.metadata  # here: importing it costs more than numpy on some machines

    versions = {"python": platform.python_version()}
    for package in ("driftlab", "numpy", "scipy", "mcap", "mcap-protobuf-support", "protobuf"):
        try:
            versions[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            versions[package] = "unknown"
    return versions


def _positive(name: str, value, default, limits: tuple[float, float]):
    return default if value is None else positive_number(name, value, limits)


class SignWatch:
    """Intervals where a one-sided reaction (a cable's tension) turned negative."""

    def __init__(self, model: Model):
        self.columns = {name: model.fields.index(name) for name in model.one_sided_reactions}
        self.intervals: dict[str, list[list[float]]] = {name: [] for name in self.columns}
        self._open: dict[str, bool] = dict.fromkeys(self.columns, False)

    def update(self, rows: np.ndarray) -> None:
        t = rows[:, 0]
        for name, column in self.columns.items():
            negative = rows[:, column] < 0
            before = np.concatenate(([self._open[name]], negative[:-1]))  # was the previous sample negative?
            after = np.concatenate((negative[1:], [False]))
            starts, ends = np.flatnonzero(negative & ~before), np.flatnonzero(negative & ~after)
            spans = self.intervals[name]
            if self._open[name] and negative[:1].any():  # the interval open at the last block goes on
                spans[-1][1], ends = float(t[ends[0]]), ends[1:]
            spans.extend([float(t[start]), float(t[end])] for start, end in zip(starts, ends))
            if len(t):
                self._open[name] = bool(negative[-1])

    def warnings(self, model: Model) -> list[str]:
        return [f"{name} < 0 during {_spans(spans)}: {model.one_sided_reactions[name]}"
                for name, spans in self.intervals.items() if spans]


def _spans(spans: list[list[float]], shown: int = 5) -> str:
    text = ", ".join(f"t = {a:.4g}..{b:.4g} s" for a, b in spans[:shown])
    return text + (f" and {len(spans) - shown} more" if len(spans) > shown else "")


def execute(prepared: _Prepared, on_rows: Callable[[np.ndarray], None], *, timing: bool = False,
            on_progress: Callable[[float], None] | None = None) -> Outcome:
    """Integrate a validated run, handing its recorded rows to ``on_rows`` in blocks. Where
    the rows are computed without the GIL (``rows_release_the_gil``), each block's are
    computed on a thread of their own while the previous block is handed on."""
    buffer_t, buffer_y, buffered = [], [], 0
    watch = SignWatch(prepared.model)
    rows_ahead = ThreadPoolExecutor(ROWS_THREADS, thread_name_prefix="rows") if prepared.rows_release_the_gil else None
    computing = deque()  # futures of the rows of blocks not handed on yet, oldest first

    def hand_on(rows):
        watch.update(rows)
        on_rows(rows)

    def flush():
        nonlocal buffered
        if not buffered:
            return
        t, y = np.concatenate(buffer_t), np.concatenate(buffer_y)
        buffer_t.clear(), buffer_y.clear()
        buffered = 0
        if rows_ahead is None:
            hand_on(prepared.sample_rows(t, y))
            return
        computing.append(rows_ahead.submit(prepared.sample_rows, t, y))
        if len(computing) > ROWS_THREADS:
            hand_on(computing.popleft().result())

    def on_samples(t, y):
        nonlocal buffered
        buffer_t.append(t), buffer_y.append(y)
        buffered += len(t)
        if buffered >= FLUSH_ROWS:
            flush()

    started = time.perf_counter()
    try:
        outcome = prepared.backend.integrate(prepared.formulation, prepared.y0, prepared.duration,
                                             method=prepared.method, rtol=prepared.rtol, atol=prepared.atol,
                                             sample_dt=prepared.sample_dt, on_samples=on_samples,
                                             on_progress=on_progress)
        flush()
        while computing:
            hand_on(computing.popleft().result())
    finally:
        if rows_ahead is not None:
            rows_ahead.shutdown(cancel_futures=True)
    if timing:
        outcome.stats["wall_time_s"] = time.perf_counter() - started
    outcome.diagnosis = prepared.formulation.diagnosis
    outcome.warnings = watch.warnings(prepared.model)
    outcome.sign_intervals = {name: spans for name, spans in watch.intervals.items() if spans}
    return outcome


def check(run: Run) -> None:
    """Raise ``UsageError`` if the run cannot be done, before anything else is started."""
    _Prepared(run)


def simulate(run: Run, *, timing: bool = False) -> Trajectory:
    """Compute a run in memory."""
    blocks = []
    prepared = _Prepared(run)
    outcome = execute(prepared, blocks.append, timing=timing)
    rows = np.concatenate(blocks) if blocks else np.empty((0, len(prepared.model.fields)))
    return Trajectory(run, prepared.model.fields, rows, outcome.status, outcome.reason, outcome.stats)


def record(run: Run, path: str | Path, *, timing: bool = False,
           on_progress: Callable[[float], None] | None = None,
           also: Callable[[np.ndarray], None] | None = None, scene: bool = False,
           overwrite: bool = False) -> Outcome:
    """Compute a run and write it to ``path`` (an MCAP file), failed and interrupted runs
    included. An existing file at ``path`` is replaced only with ``overwrite`` (as the
    CLI's ``--overwrite``), else ``UsageError`` before anything runs; a run that did not
    finish never replaces one: it is written beside it as ``NAME.failed.mcap`` or
    ``NAME.interrupted.mcap`` (``outcome.path``).
    ``also(rows)`` receives every block of rows too (a live viewer, say). ``scene``: also a
    ``/<model>/scene`` channel of ``foxglove.SceneUpdate`` messages (``simulate/scene.py``)."""
    from simulate.recording import McapRecorder, check_writable  # mcap and protobuf: only to write

    path = Path(path)
    prepared = _Prepared(run)  # everything is validated before the file system is touched
    drawing = prepared.scene() if scene else None
    if not overwrite and path.exists() and not path.is_dir():
        raise UsageError(f"{path} exists: record(..., overwrite=True) replaces it")
    check_writable(path)
    recorder = McapRecorder(path, prepared.model.name, prepared.model.fields, prepared.model_record(), drawing)
    try:
        def sink(rows):
            recorder.write(rows)
            if also is not None:
                also(rows)

        outcome = execute(prepared, sink, timing=timing, on_progress=on_progress)
        outcome.path = path if outcome.status == "ok" or not path.exists() else \
            path.with_name(f"{path.stem}.{outcome.status}{path.suffix}")
        metadata = prepared.description(outcome.status, outcome.reason, outcome.stats)
        metadata |= {f"negative.{name}": json.dumps(spans) for name, spans in outcome.sign_intervals.items()}
        recorder.finish(metadata, outcome.path)
    except OSError as error:  # the disk is full, or the device failed: the temporary file goes
        recorder.abort()
        raise UsageError(f"cannot write {str(path)!r}: {error.strerror or error}") from None
    except BaseException:
        recorder.abort()
        raise
    return outcome


__all__ = ["Run", "Trajectory", "simulate", "record"]
