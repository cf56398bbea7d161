"""driftlab's analysis side: reads MCAP recordings (from any tool that writes driftlab's
topics) and measures how well each run kept its constraints.

    >>> import analyze
    >>> run = analyze.load("recordings/pendulum_acceleration_RK45_rtol1e-03.mcap")
    >>> run.data[["t", "x", "y", "R"]]
    >>> analyze.recomputed_residuals(run)["position_residual"].abs().max()
    >>> r = analyze.residuals(run)                  # t and every residual (energy as E(t) - E(0))
    >>> analyze.growth_law(r["t"], r["position_residual"]).p
    >>> analyze.tension_error(run)["relative"]      # against the exact pendulum (analyze.exact)
    >>> analyze.run_summary(run)                    # every metric: one entry of summary.json
    >>> analyze.write_report(analyze.load_each(["recordings/"]), "report/")   # one run in memory at a time
    >>> analyze.assert_bounds(run, {"position_residual": "50 * rtol"})          # a bound, as a test

One module per job: recordings (MCAP -> Recording), residuals (the constraint formulas),
exact (the closed-form pendulum), drift (the per-run metrics), summary (one entry per run),
figures, report (HTML, Markdown, summary.json), bounds (bounds files, ``analyze check``),
pytest_plugin, cli.
"""

from analyze.recordings import Recording, RecordingError, load, load_all, load_each
from analyze.residuals import pendulum_residuals, recomputed_residuals, wheel_axle_residuals
from analyze.drift import (Drift, GrowthLaw, cost, envelope, exact_tension, growth_law, measure, residual_check,
                           residual_stats, residuals, tension_error)
from analyze.exact import exact_pendulum
from analyze.report import OutputError, write_report
from analyze.summary import run_summaries, run_summary, summarize
from analyze.bounds import Bound, BoundsError, Check, assert_bounds, check, load_bounds

__all__ = ["Recording", "RecordingError", "load", "load_all", "load_each", "measure", "Drift", "recomputed_residuals",
           "pendulum_residuals", "wheel_axle_residuals", "summarize", "run_summary", "run_summaries", "residuals", "residual_stats",
           "growth_law", "GrowthLaw", "envelope", "tension_error", "exact_tension", "exact_pendulum",
           "residual_check", "cost", "write_report", "OutputError", "load_bounds", "check", "assert_bounds", "Bound",
           "Check", "BoundsError"]
