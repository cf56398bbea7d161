"""The metrics of one run's drift, each a small function of a recording.

    >>> import analyze
    >>> run = analyze.load("recordings/study/run.mcap")
    >>> r = analyze.residuals(run)                      # DataFrame: t and every residual
    >>> analyze.residual_stats(r["position_residual"])  # {'max': ..., 'final': ..., 'rms': ...}
    >>> law = analyze.growth_law(r["t"], r["position_residual"])
    >>> law.p, law.ci, law.r2                           # |r| envelope ~ a t^p, 95% CI of p, R^2
    >>> analyze.reference_errors(run)                   # {name: {max, relative, final, field, unit}}: closed forms
    >>> analyze.residual_check(run)                     # recorded channels vs recomputed
    >>> analyze.cost(run)                               # steps, nfev, ... (wall time if recorded)
    >>> analyze.measure(run)                            # all of them at once (what the report uses)

Every residual is recomputed from the recorded states (``analyze.residuals``), never read
from the residual channels the simulator wrote; ``residual_check`` compares the two.
``residuals`` gives whole columns, for plotting; ``measure`` (behind the summary, the report,
``reference_errors`` and ``residual_check``) works through a run a block of samples at a time,
so that a run of 10^7 samples is measured in about the memory that holds its columns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.special import stdtrit

from analyze import references
from analyze.recordings import Recording
from analyze.recomputed import evaluate, recomputed_columns, recomputed_residuals

COST_KEYS = ("steps", "nfev", "njev", "nlu", "wall_time_s")
COUNTS = ("steps", "nfev", "njev", "nlu")  # integers, whatever the recording spelled them as
FIT_START_FRACTION = 0.01  # the growth fit ignores the first 1% of the horizon (the start-up transient)
FIT_POINTS = 60  # log-spaced points on which the envelope is fitted (equal weight per decade of t)
ROUND_OFF = 1e-12  # a drift measure that stays below this never left round-off: no law describes it
AGREEMENT = 1e-12  # recorded and recomputed residuals agree to this, relative to max(1, |value|)
SAME_TIME = 1e-9  # relative: a sample this close to a horizon counts as at it (t = k * sample_dt rounds)


def horizons(duration: float) -> list[float]:
    """The times a run is measured up to: 10, 100, 1000 ... s within ``duration``, then
    ``duration`` itself (a run of 5000 s: 10, 100, 1000, 5000; one of 3 s: 3)."""
    found = []
    decade = 10.0
    while decade <= duration * (1 + SAME_TIME):
        found.append(decade)
        decade *= 10
    if not found or found[-1] < duration * (1 - SAME_TIME):
        found.append(float(duration))
    return found


def drift_measures(recording: Recording) -> tuple[str, ...]:
    """What ``residuals`` and ``measure`` give of a run, in report order: every described
    residual, then ``<extra>_drift`` = value(t) - value(0) of every conserved extra."""
    return recording.description.drift_measures


def _with_drifts(recording: Recording, frame, start: dict[str, float]):
    """``frame`` (recomputed channels: a DataFrame, or name -> array) with each conserved
    extra's drift from its ``start`` value (taken from this frame's first row if absent)."""
    for extra in recording.description.extras:
        if extra.conserved:
            values = np.asarray(frame[extra.name])
            start.setdefault(extra.name, values[0])
            frame[extra.drift_name] = values - start[extra.name]
    return frame


def residuals(recording: Recording) -> pd.DataFrame:
    """``t`` and every drift measure of the run, recomputed from its states (empty for a run
    that recorded no sample)."""
    names = drift_measures(recording)
    if recording.data.empty:
        return pd.DataFrame(columns=["t", *names], dtype=float)
    frame = _with_drifts(recording, recomputed_residuals(recording), {})
    frame.insert(0, "t", recording.data["t"].to_numpy())
    return frame[["t", *names]]


def residual_stats(values) -> dict[str, float]:
    """max |r|, final r (signed) and RMS of one residual series."""
    r = np.asarray(values, dtype=float)
    if r.size == 0:
        return {"max": None, "final": None, "rms": None}
    return {"max": float(np.max(np.abs(r))), "final": float(r[-1]), "rms": float(np.sqrt(np.mean(r**2)))}


@dataclass(frozen=True)
class GrowthLaw:
    """max_{s<=t} |r(s)| ~ a t^p, fitted on log-log."""

    p: float  # the exponent
    ci: tuple[float, float]  # its 95% confidence interval (Student t on the slope's standard error)
    r2: float  # the fit's coefficient of determination
    a: float  # the prefactor
    t_start: float  # the fit used t >= t_start
    points: int  # number of (log-spaced) points fitted

    def as_dict(self) -> dict:
        return {"p": self.p, "ci": list(self.ci), "r2": self.r2, "a": self.a, "t_start": self.t_start,
                "points": self.points}


def envelope(values) -> np.ndarray:
    """The running maximum of |r|: the size the drift has reached by each time."""
    return np.maximum.accumulate(np.abs(np.asarray(values, dtype=float)))


def growth_law(t, values, t_start: float | None = None) -> GrowthLaw | None:
    """Fit log env(t) = log a + p log t, where env is the running maximum of |r|.

    The envelope is sampled at ``FIT_POINTS`` log-spaced times in [t_start, t_end] (so that
    each decade of t weighs the same, however densely the solver stepped), skipping
    ``t_start`` = 1% of the horizon by default, and any zero. The confidence interval comes
    from the regression's standard error; the envelope's samples are not independent, so
    read it as the fit's precision, not as a statistical guarantee. Returns None when
    fewer than 3 usable points remain.
    """
    t = np.asarray(t, dtype=float)
    grid = _fit_grid(t, t_start)
    if grid is None:
        return None
    env = envelope(values)
    return _fit(grid, env[grid.rows]) if np.isfinite(env).all() else None


@dataclass(frozen=True)
class _FitGrid:
    t_start: float
    times: np.ndarray  # log-spaced in [t_start, t_end]
    rows: np.ndarray  # the last sample at or before each of them (the envelope is a step function)


def _fit_grid(t: np.ndarray, t_start: float | None = None) -> _FitGrid | None:
    if t.size < 3:
        return None
    if t_start is None:
        t_start = max(t[-1] * FIT_START_FRACTION, t[1] if t[0] <= 0 else t[0])
    if t_start <= 0 or t_start >= t[-1]:
        return None
    times = np.geomspace(t_start, t[-1], FIT_POINTS)
    return _FitGrid(float(t_start), times, np.clip(np.searchsorted(t, times, side="right") - 1, 0, t.size - 1))


def _fit(grid: _FitGrid, at: np.ndarray) -> GrowthLaw | None:
    """The power law through the envelope's values ``at`` the grid's times."""
    keep = at > 0
    if keep.sum() < 3:
        return None
    log_t, log_r = np.log(grid.times[keep]), np.log(at[keep])
    if np.ptp(log_r) == 0:  # a flat envelope: p = 0 exactly, nothing left to explain
        return GrowthLaw(p=0.0, ci=(0.0, 0.0), r2=1.0, a=float(at[keep][0]), t_start=grid.t_start,
                         points=int(keep.sum()))
    slope, intercept, r2, stderr = least_squares_line(log_t, log_r)
    half = stdtrit(keep.sum() - 2, 0.975) * stderr  # Student's t quantile: a 95% interval
    return GrowthLaw(p=slope, ci=(slope - half, slope + half), r2=r2, a=math.exp(intercept),
                     t_start=grid.t_start, points=int(keep.sum()))


def least_squares_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float]:
    """Slope, intercept, r^2 and the slope's standard error of the least-squares line
    through ``(x, y)``, by scipy.stats.linregress's formulas (whose import costs a
    command more than the rest of its analysis)."""
    x_mean, y_mean = float(x.mean()), float(y.mean())
    dx, dy = x - x_mean, y - y_mean
    sxx, syy, sxy = float(dx @ dx), float(dy @ dy), float(dx @ dy)
    slope = sxy / sxx
    r = min(1.0, max(-1.0, sxy / math.sqrt(sxx * syy)))
    stderr = math.sqrt((1 - r * r) * syy / sxx / (x.size - 2))
    return slope, y_mean - slope * x_mean, r * r, stderr


def reference_errors(recording: Recording) -> dict[str, dict]:
    """Per reference of the run's description that applies (``analyze.references``: a closed
    form whose premises the run meets), by the error's name: max |field - exact|, that
    relative to max |exact|, |field - exact| at the end, the field and its unit. Empty where
    none applies (a description that names none; a run whose start or parameters break the
    closed form's premises)."""
    return measure(recording).references


def residual_check(recording: Recording) -> dict[str, float]:
    """For each residual and extra channel the run recorded: max |recorded - recomputed|,
    relative to max(1, |value|). Above ``AGREEMENT`` the simulator and this reader disagree."""
    return measure(recording).check


# -- every metric of a run, in one pass over blocks of samples --------------------------------

BLOCK = 200_000  # samples measured at once: what is derived from a run stays a few blocks' size
PLOT_POINTS = 4000  # a curve of a long run keeps about this many points (a few MB, whatever its length)


@dataclass(frozen=True)
class Curve:
    """A series reduced for drawing: per bucket of consecutive samples, its largest value
    (no peak is lost, as thinning would lose it) at the bucket's last time."""

    t: np.ndarray
    peak: np.ndarray


@dataclass(frozen=True)
class Drift:
    """What ``measure`` found in one run."""

    residuals: dict[str, dict]  # per residual: max, final, rms, growth (a GrowthLaw or None)
    curves: dict[str, Curve]  # per residual: |r| over log-spaced buckets of time
    check: dict[str, float]  # as ``residual_check``
    references: dict[str, dict]  # as ``reference_errors``: per closed-form comparison that applies
    reference_curves: dict[str, Curve]  # per comparison: |field - exact| over linearly spaced buckets of time
    # per horizon the run reached (``horizons`` of its duration): {"t": H, "max": max |r| up to H per
    # drift measure, "scaled": per residual that max over the largest |scale| up to H}
    by_horizon: list[dict]


class _Peaks:
    """The largest value in each bucket of rows, filled block by block. Buckets start at
    ``starts`` (increasing, the first 0), the last one ends with the run."""

    def __init__(self, t: np.ndarray, edges: np.ndarray):
        starts = np.concatenate([[0], np.searchsorted(t, edges)])
        if np.any(starts[1:] < starts[:-1]):  # sorted already where t is: a sort of sorted integers is not free
            starts = np.sort(starts)
        starts = starts[starts < t.size]  # no empty bucket once repeats are dropped (np.unique, without its hashing)
        self.starts = starts[np.concatenate([[True], starts[1:] > starts[:-1]])]
        self.peak = np.full(self.starts.size, -np.inf)
        self.t = t[np.append(self.starts[1:], t.size) - 1]

    def add(self, first: int, values: np.ndarray) -> None:
        low = np.searchsorted(self.starts, first, side="right") - 1
        high = np.searchsorted(self.starts, first + values.size)
        offsets = np.maximum(self.starts[low:high] - first, 0)  # the first bucket may have begun in an earlier block
        np.maximum(self.peak[low:high], np.maximum.reduceat(values, offsets), out=self.peak[low:high])

    def curve(self) -> Curve:
        return Curve(self.t, self.peak)


NO_SAMPLES = {"max": None, "final": None, "rms": None, "growth": None}


def _capture(rows: np.ndarray, at: np.ndarray, first: int, env: np.ndarray) -> None:
    """Copy into ``at`` the envelope ``env`` (of the block starting at row ``first``) at those
    of ``rows`` the block holds."""
    inside = (rows >= first) & (rows < first + env.size)
    at[inside] = env[rows[inside] - first]


class _Envelope:
    """The running maximum of a series of sizes, block by block, and its values at ``rows``."""

    def __init__(self, rows: np.ndarray):
        self.rows, self.at, self.reached = rows, np.full(rows.size, np.nan), 0.0

    def add(self, first: int, size: np.ndarray) -> np.ndarray:
        """Take the block of sizes starting at row ``first``; returns the envelope over it."""
        env = np.maximum(np.maximum.accumulate(size), self.reached)
        _capture(self.rows, self.at, first, env)
        self.reached = env[-1]
        return env


class _Track:
    """One residual, block by block: max |r|, final r, RMS, the envelope at the growth fit's
    rows and at the horizons' rows (``marks``), and the per-bucket maxima of |r|."""

    def __init__(self, t: np.ndarray, grid: _FitGrid | None, buckets: np.ndarray, marks: np.ndarray):
        self.grid, self.peaks, self.at_horizons = grid, _Peaks(t, buckets), _Envelope(marks)
        self.at = np.full(0 if grid is None else grid.rows.size, np.nan)
        self.squares, self.final, self.count = 0.0, np.nan, 0

    def add(self, first: int, r: np.ndarray) -> None:
        size = np.abs(r)
        env = self.at_horizons.add(first, size)
        if self.grid is not None:
            _capture(self.grid.rows, self.at, first, env)
        self.peaks.add(first, size)
        self.final = r[-1]
        self.squares += float(np.dot(r, r))
        self.count += r.size

    def result(self) -> dict:
        law = _fit(self.grid, self.at) if self.grid is not None and np.isfinite(self.at).all() else None
        return {"max": float(self.at_horizons.reached), "final": float(self.final),
                "rms": float(np.sqrt(self.squares / self.count)), "growth": law}


class _Error:
    """One closed-form comparison, block by block: max |field - exact|, max |exact|, the last
    error, and the per-bucket maxima of the error over linearly spaced times."""

    def __init__(self, comparison: references.Comparison, t: np.ndarray):
        self.comparison, self.peaks = comparison, _Peaks(t, np.linspace(t[0], t[-1], PLOT_POINTS))
        self.largest = self.largest_exact = self.final = 0.0

    def add(self, first: int, recorded: np.ndarray, t: np.ndarray) -> None:
        exact = self.comparison.exact(t)
        error = np.abs(recorded - exact)
        self.peaks.add(first, error)
        self.largest = float(np.maximum(self.largest, error.max()))  # NaN stays NaN
        self.largest_exact = float(np.maximum(self.largest_exact, np.abs(exact).max()))
        self.final = float(error[-1])

    def result(self) -> dict:
        relative = self.largest / self.largest_exact if self.largest_exact > 0 else math.nan
        return {"max": self.largest, "relative": relative, "final": self.final, "field": self.comparison.field,
                "unit": self.comparison.unit, "closed_form": self.comparison.closed_form_name}


def measure(recording: Recording) -> Drift:
    """Every drift metric of a run, computed ``BLOCK`` samples at a time: memory holds the
    run's columns and a few blocks' temporaries, however long the run."""
    names = drift_measures(recording)
    if recording.data.empty:
        return Drift({name: dict(NO_SAMPLES) for name in names}, {}, {}, {}, {}, [])
    data = recording.column_arrays()
    t = data["t"]
    grid = _fit_grid(t)
    log_buckets = np.geomspace(max(t[-1], 1e-300) * 1e-4, max(t[-1], 1e-300), PLOT_POINTS)
    reached, marks = _horizon_rows(t, _duration(recording, t))
    tracks = {name: _Track(t, grid, log_buckets, marks) for name in names}
    # each residual's scale (its description's formula of the state), as its running maximum at the marks
    scale_envelopes = {r.name: (r.scale, _Envelope(marks)) for r in recording.description.residuals}
    compared = {c.name: _Error(c, t) for c in references.comparisons(recording)}
    differences: dict[str, float] = {}
    scales: dict[str, float] = {}
    start: dict[str, float] = {}  # each conserved extra's first value
    for first in range(0, t.size, BLOCK):
        rows = slice(first, first + BLOCK)
        frame = recomputed_columns(recording, rows)
        for name in frame:  # the recorded channels against these
            recorded = data[name][rows]
            difference = np.max(np.abs(recorded - frame[name]))
            differences[name] = float(np.maximum(differences.get(name, 0.0), difference))  # NaN stays NaN
            scales[name] = float(np.maximum(scales.get(name, 1.0), np.max(np.abs(recorded))))
        frame = _with_drifts(recording, frame, start)
        for name, track in tracks.items():
            track.add(first, frame[name])
        for formula, envelope in scale_envelopes.values() if marks.size else ():
            envelope.add(first, np.abs(evaluate(recording, formula, rows)))
        for error in compared.values():
            error.add(first, data[error.comparison.field][rows], t[rows])
    return Drift(
        residuals={name: track.result() for name, track in tracks.items()},
        curves={name: track.peaks.curve() for name, track in tracks.items()},
        check={name: differences[name] / scales[name] for name in differences},
        references={name: error.result() for name, error in compared.items()},
        reference_curves={name: error.peaks.curve() for name, error in compared.items()},
        by_horizon=[{"t": horizon,
                     "max": {name: float(track.at_horizons.at[i]) for name, track in tracks.items()},
                     "scaled": {name: float(tracks[name].at_horizons.at[i] / _size(envelope.at[i]))
                                for name, (_, envelope) in scale_envelopes.items()}}
                    for i, horizon in enumerate(reached)])


def _duration(recording: Recording, t: np.ndarray) -> float:
    """The horizon the run was set (its ``duration``), else how far its samples go."""
    try:
        duration = float(recording.metadata.get("duration", ""))
    except ValueError:
        duration = math.nan
    return duration if math.isfinite(duration) and duration > 0 else float(t[-1])


def _horizon_rows(t: np.ndarray, duration: float) -> tuple[list[float], np.ndarray]:
    """The ``horizons`` of ``duration`` the samples reach, and the last row at or before each."""
    reached = [h for h in horizons(duration) if t[-1] >= h * (1 - SAME_TIME)] if t[-1] > 0 else []
    rows = np.searchsorted(t, np.asarray(reached) * (1 + SAME_TIME), side="right") - 1
    return reached, np.clip(rows, 0, t.size - 1).astype(int)


def _size(scale: float) -> float:
    """What a residual is divided by to be read against its scale: the largest |scale| so far,
    or 1 where that is not a positive number (a scale of "1", a state gone to NaN)."""
    return float(scale) if math.isfinite(scale) and scale > 0 else 1.0


def cost(recording: Recording) -> dict[str, float | None]:
    """The solver's statistics as recorded; wall time only where the run was timed."""
    found = {key: recording.stats.get(key) for key in COST_KEYS}
    return {key: int(value) if key in COUNTS and value is not None and float(value).is_integer() else value
            for key, value in found.items()}
