"""driftlab's analysis side: reads MCAP recordings (from any tool that writes driftlab's
topics) and measures how well each run kept its constraints.

    >>> import analyze
    >>> run = analyze.load("recordings/study/run.mcap")
    >>> run.data                                    # t and every recorded field
    >>> analyze.recomputed_residuals(run)["position_residual"].abs().max()
    >>> run.description.residuals                   # what the recording says of its model
    >>> r = analyze.residuals(run)                  # t and every residual (energy as E(t) - E(0))
    >>> analyze.growth_law(r["t"], r["position_residual"]).p
    >>> analyze.reference_errors(run)               # per closed form its description names, where it applies
    >>> analyze.run_summary(run)                    # every metric: one entry of summary.json
    >>> analyze.write_report(analyze.load_each(["recordings/"]), "report/")   # one run in memory at a time
    >>> for block in analyze.read_blocks("long.mcap"): ...   # a chunk's samples at a time, whatever the run
    >>> analyze.assert_bounds(run, {"position_residual": "50 * rtol"})          # a bound, as a test

One module per job: recordings (MCAP -> Recording), description (the recorded model
description, checked), expressions (the safe evaluator of its formulas), recomputed (them,
recomputed), references (closed forms a description may name to compare a field with;
exact: the one built in), drift (the per-run
metrics), summary (one entry per run), figures, report (HTML, Markdown, summary.json),
replay (Rerun), bounds (bounds files, ``analyze check``), pytest_plugin, cli. Nothing here
is written for a model by name: what a model is comes from its recording.
"""

import importlib

# name -> the module that defines it, imported on first use: ``import analyze`` stays cheap
# (pandas, scipy and matplotlib load with the first function that needs them), so that its
# plain helpers (``analyze.expressions``, ``analyze.locked_files``, ``analyze.text``) serve ``simulate`` and
# the pytest plugin without the cost of the whole analysis
_EXPORTS = {
    "analyze.recordings": ("Recording", "RecordingError", "load", "load_all", "load_each", "read_blocks"),
    "analyze.description": ("Description", "DescriptionError", "describe"),
    "analyze.recomputed": ("recomputed_residuals",),
    "analyze.drift": ("Drift", "GrowthLaw", "cost", "drift_measures", "envelope", "growth_law", "measure",
                      "reference_errors", "residual_check", "residual_stats", "residuals"),
    "analyze.output": ("OutputError",),
    "analyze.report": ("write_report",),
    "analyze.summary": ("run_summaries", "run_summary", "summarize"),
    "analyze.bounds": ("Bound", "BoundsError", "Check", "assert_bounds", "check", "load_bounds"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = list(_MODULE_OF)


def __getattr__(name: str):
    if name not in _MODULE_OF:
        raise AttributeError(f"module 'analyze' has no attribute {name!r}")
    value = getattr(importlib.import_module(_MODULE_OF[name]), name)
    globals()[name] = value  # once: later lookups do not come here
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
