"""The metrics of one run's drift, each a small function of a recording.

    >>> import analyze
    >>> run = analyze.load("recordings/pendulum_acceleration_RK45_rtol1e-06.mcap")
    >>> r = analyze.residuals(run)                      # DataFrame: t and every residual
    >>> analyze.residual_stats(r["position_residual"])  # {'max': ..., 'final': ..., 'rms': ...}
    >>> law = analyze.growth_law(r["t"], r["position_residual"])
    >>> law.p, law.ci, law.r2                           # |r| envelope ~ a t^p, 95% CI of p, R^2
    >>> analyze.tension_error(run)                      # against the exact pendulum, or None
    >>> analyze.residual_check(run)                     # recorded channels vs recomputed
    >>> analyze.cost(run)                               # steps, nfev, ... (wall time if recorded)

Every residual is recomputed from the recorded states (``analyze.residuals``), never read
from the residual channels the simulator wrote; ``residual_check`` compares the two.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats as scipy_stats

from analyze.exact import exact_pendulum
from analyze.recordings import Recording
from analyze.residuals import recomputed_residuals

# the residuals of each model, in report order ("energy_drift" is E(t) - E(0))
RESIDUALS = {"pendulum": ("position_residual", "velocity_residual", "energy_drift"),
             "vehicle": ("rear_axle_residual", "front_axle_residual")}
COST_KEYS = ("steps", "nfev", "njev", "nlu", "wall_time_s")
FIT_START_FRACTION = 0.01  # the growth fit ignores the first 1% of the horizon (the start-up transient)
FIT_POINTS = 60  # log-spaced points on which the envelope is fitted (equal weight per decade of t)
AGREEMENT = 1e-12  # recorded and recomputed residuals agree to this, relative to max(1, |value|)


def _recomputable(recording: Recording) -> bool:
    """Samples, and the parameters the formulas need (a file cut before its run record has none)."""
    needs = {"pendulum": ("length", "mass", "g"), "vehicle": ("wheelbase",)}.get(recording.model)
    return not recording.data.empty and needs is not None and all(k in recording.parameters for k in needs)


def residuals(recording: Recording) -> pd.DataFrame:
    """``t`` and every residual of the run, recomputed from its states (empty for a run
    that recorded no sample, or whose parameters are unknown)."""
    if not _recomputable(recording):
        return pd.DataFrame(columns=["t", *RESIDUALS.get(recording.model, ())], dtype=float)
    frame = recomputed_residuals(recording)
    if "energy" in frame:
        frame["energy_drift"] = frame["energy"] - frame["energy"].iloc[0]
        frame = frame.drop(columns="energy")
    frame.insert(0, "t", recording.data["t"].to_numpy())
    return frame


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
    env = envelope(values)
    if t.size < 3 or not np.isfinite(env).all():
        return None
    if t_start is None:
        t_start = max(t[-1] * FIT_START_FRACTION, t[1] if t[0] <= 0 else t[0])
    if t_start <= 0 or t_start >= t[-1]:
        return None
    grid = np.geomspace(t_start, t[-1], FIT_POINTS)
    at = env[np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 1)]  # the envelope is a step function
    keep = at > 0
    if keep.sum() < 3:
        return None
    log_t, log_r = np.log(grid[keep]), np.log(at[keep])
    if np.ptp(log_r) == 0:  # a flat envelope: p = 0 exactly, nothing left to explain
        return GrowthLaw(p=0.0, ci=(0.0, 0.0), r2=1.0, a=float(at[keep][0]), t_start=float(t_start),
                         points=int(keep.sum()))
    fit = scipy_stats.linregress(log_t, log_r)
    half = scipy_stats.t.ppf(0.975, keep.sum() - 2) * fit.stderr
    return GrowthLaw(p=float(fit.slope), ci=(float(fit.slope - half), float(fit.slope + half)),
                     r2=float(fit.rvalue**2), a=float(np.exp(fit.intercept)),
                     t_start=float(t_start), points=int(keep.sum()))


def exact_applies(recording: Recording) -> bool:
    """The closed-form pendulum starts at the bottom: x0 = 0, y0 = l > 0, vy0 = 0."""
    if recording.model != "pendulum" or recording.data.empty:
        return False
    initial = {key[len("initial."):]: float(v) for key, v in recording.metadata.items() if key.startswith("initial.")}
    return initial.get("x") == 0.0 and initial.get("vy") == 0.0 and initial.get("y", 0.0) > 0


EXACT_BLOCK = 1_000_000  # samples of the closed form evaluated at once: its temporaries stay small


def exact_tension(recording: Recording, rows: slice = slice(None)) -> np.ndarray | None:
    """The exact pendulum's tension at the recorded times (``rows`` of them), or None where
    it does not apply."""
    if not exact_applies(recording):
        return None
    prm = recording.parameters
    v0 = float(recording.metadata["initial.vx"])
    return exact_pendulum(recording.data["t"].to_numpy()[rows], prm["length"], prm["mass"], prm["g"], v0)["R"]


def tension_error(recording: Recording) -> dict[str, float] | None:
    """max |R - R_exact| and that relative to max |R_exact|; None where the exact solution
    does not apply (another model, or a pendulum not started at the bottom). Computed in
    blocks, so that a run of 10^7 samples does not hold the closed form's temporaries."""
    if not exact_applies(recording):
        return None
    recorded = recording.data["R"].to_numpy()
    largest_error = largest_exact = final = 0.0
    for start in range(0, len(recorded), EXACT_BLOCK):
        rows = slice(start, start + EXACT_BLOCK)
        exact = exact_tension(recording, rows)
        error = np.abs(recorded[rows] - exact)
        largest_error, largest_exact = max(largest_error, float(error.max())), max(largest_exact, float(np.abs(exact).max()))
        final = float(error[-1])
    return {"max": largest_error, "relative": largest_error / largest_exact, "final": final}


def residual_check(recording: Recording) -> dict[str, float]:
    """For each residual channel the run recorded: max |recorded - recomputed|, relative to
    max(1, |value|). Above ``AGREEMENT`` the simulator and this reader disagree."""
    if not _recomputable(recording):
        return {}
    recomputed = recomputed_residuals(recording)
    out = {}
    for name in recomputed:
        if name in recording.data:
            recorded = recording.data[name].to_numpy()
            scale = max(1.0, float(np.max(np.abs(recorded))))
            out[name] = float(np.max(np.abs(recorded - recomputed[name].to_numpy())) / scale)
    return out


def cost(recording: Recording) -> dict[str, float | None]:
    """The solver's statistics as recorded; wall time only where the run was timed."""
    return {key: recording.stats.get(key) for key in COST_KEYS}
