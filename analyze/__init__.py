"""driftlab's analysis side: reads MCAP recordings (from any tool that writes driftlab's
topics) and measures how well each run kept its constraints.

    >>> import analyze
    >>> run = analyze.load("recordings/study/run.mcap")
    >>> run.data                                    # t and every recorded field
    >>> analyze.recomputed_residuals(run)["position_residual"].abs().max()
    >>> run.description.residuals                   # what the recording says of its model
    >>> r = analyze.residuals(run)                  # t and every residual (energy as E(t) - E(0))
    >>> analyze.growth_law(r["t"], r["position_residual"]).p
    >>> analyze.tension_error(run)["relative"]      # against the closed form (analyze.exact), where it applies
    >>> analyze.run_summary(run)                    # every metric: one entry of summary.json
    >>> analyze.write_report(analyze.load_each(["recordings/"]), "report/")   # one run in memory at a time
    >>> analyze.assert_bounds(run, {"position_residual": "50 * rtol"})          # a bound, as a test

One module per job: recordings (MCAP -> Recording), description (the recorded model
description, checked), expressions (the safe evaluator of its formulas), residuals (them,
recomputed), exact (a closed-form solution, where its premises hold), drift (the per-run
metrics), summary (one entry per run), figures, report (HTML, Markdown, summary.json),
replay (Rerun), bounds (bounds files, ``analyze check``), pytest_plugin, cli. Nothing here
is written for a model by name: what a model is comes from its recording.
"""

from analyze.recordings import Recording, RecordingError, load, load_all, load_each
from analyze.description import Description, DescriptionError, describe
from analyze.residuals import recomputed_residuals
from analyze.drift import (Drift, GrowthLaw, cost, drift_measures, envelope, exact_tension, growth_law, measure,
                           residual_check, residual_stats, residuals, tension_error)
from analyze.report import OutputError, write_report
from analyze.summary import run_summaries, run_summary, summarize
from analyze.bounds import Bound, BoundsError, Check, assert_bounds, check, load_bounds

__all__ = ["Recording", "RecordingError", "load", "load_all", "load_each", "measure", "Drift", "recomputed_residuals",
           "Description", "DescriptionError", "describe", "drift_measures", "summarize", "run_summary", "run_summaries", "residuals", "residual_stats",
           "growth_law", "GrowthLaw", "envelope", "tension_error", "exact_tension",
           "residual_check", "cost", "write_report", "OutputError", "load_bounds", "check", "assert_bounds", "Bound",
           "Check", "BoundsError"]
