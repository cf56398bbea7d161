"""The figures of a mechanism's section whose runs come from different models (a MuJoCo model
and driftlab's declaration of the same mechanism, ``analyze.sections``): on what they share,
every kind of run on one work-precision figure and against one time axis.

    >>> from analyze import comparison
    >>> comparison.applies(entries)                  # runs of more than one model in the section
    >>> comparison.work_precision(entries, "four-bar", line_of)
    >>> comparison.in_time(views, "four-bar", colors)

A line of the work-precision figure is one way of running (a formulation, or a simulator
with its integrator and settings) over its cost knob: the tolerance ladder, or the fixed
step (a driftlab fixed-step formulation's, a simulator's timestep). Its cost is the one that
run counts: a run recorded by another simulator through the logging API (its ``simulator``
metadata) counts its steps, a driftlab run its force evaluations; the legend says which.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from matplotlib.figure import Figure

from matplotlib import colormaps

from analyze.figures import FLOOR, RunView, finish, panel
from analyze.sections import section_of, shared_measures

KNOBS = ("option.step",)  # with rtol (the tables' columns): the settings a line runs over
STEPS, EVALUATIONS = "steps", "force evaluations"


def applies(entries: list[dict]) -> bool:
    """Whether the section's runs come from more than one model (so that they need comparing)."""
    return len({e["model"] for e in entries}) > 1


def cost(entry: dict) -> tuple[float | None, str]:
    """(cost, what it counts) of a run: another simulator's steps, or driftlab's force evaluations."""
    if entry.get("simulator"):
        return entry["cost"]["steps"], STEPS
    return entry["cost"]["nfev"], EVALUATIONS


def measures(entries: list[dict]) -> list[str]:
    """The drift measures every run of the section has: what the figures compare."""
    return shared_measures(entries)


def _styles(labels, simulated) -> dict[str, dict]:
    """A colour of its own per line (a simulator's lines are many runs of one "formulation", so
    the report's colour by formulation would not tell them apart), dashed for a simulator's."""
    palette = colormaps["tab10"].colors
    return {label: {"color": palette[i % len(palette)], "linestyle": "--" if label in simulated else "-"}
            for i, label in enumerate(dict.fromkeys(labels))}


def work_precision(entries: list[dict], section: str, line_of: Callable[[dict], str]) -> Figure:
    """max |measure| against cost, one panel per shared measure, one line per ``line_of``
    (down and to the left is better); a simulator's lines are drawn with squares."""
    ours = [e for e in entries if section_of(e) == section]
    runs = [e for e in ours if e["status"] == "ok" and cost(e)[0]]
    names = measures(ours)
    fig = Figure(figsize=(5 * max(1, len(names)), 5))
    axes = fig.subplots(1, max(1, len(names)), squeeze=False)[0]
    labels = {e["path"]: f"{line_of(e)} [{cost(e)[1]}]" for e in runs}
    style = _styles(labels.values(), {label for label in labels.values() if label.endswith(f"[{STEPS}]")})
    for ax, name in zip(axes, names):
        for label in dict.fromkeys(labels[e["path"]] for e in runs):
            line = sorted((cost(e)[0], max(e["residuals"][name]["max"] or 0, FLOOR))
                          for e in runs if labels[e["path"]] == label)
            marker = "s" if label.endswith(f"[{STEPS}]") else "o"
            ax.loglog(*zip(*line), marker=marker, ms=4, label=label, **style[label])
        panel(ax, f"cost: {STEPS} (squares) or {EVALUATIONS} (circles)", f"max |{name}|", name)
    return finish(fig, axes, f"{section}: work-precision of every kind of run, on what they share")


def representatives(entries: list[dict], line_of: Callable[[dict], str]) -> list[dict]:
    """Per line, its ok run of median cost: one curve per way of running in the time figure."""
    lines: dict[str, list[dict]] = {}
    for e in entries:
        if e["status"] == "ok" and e["samples"] and cost(e)[0]:
            lines.setdefault(line_of(e), []).append(e)
    return [sorted(runs, key=lambda e: cost(e)[0])[(len(runs) - 1) // 2] for runs in lines.values()]


def in_time(views: list[RunView], section: str, names: list[str], simulated: set[str]) -> Figure:
    """|measure|(t) and its envelope on one linear time axis shared by every panel, one panel
    per shared measure (log |r|), the runs of every model overlaid; ``simulated``: the labels
    of another simulator's runs (dashed)."""
    fig = Figure(figsize=(5 * max(1, len(names)), 5))
    axes = fig.subplots(1, max(1, len(names)), squeeze=False, sharex=True)[0]
    style = _styles([v.label for v in views], simulated)
    for ax, name in zip(axes, names):
        for v in views:
            curve = v.residuals[name]
            keep = np.isfinite(curve.t) & np.isfinite(curve.peak)
            ax.semilogy(curve.t[keep], np.maximum(curve.peak[keep], FLOOR), lw=0.5, alpha=0.4, **style[v.label])
            ax.semilogy(curve.t[keep], np.maximum(np.maximum.accumulate(curve.peak[keep]), FLOOR), lw=1.4,
                        label=v.label, **style[v.label])
        panel(ax, "t [s]", f"|{name}| (thin) and its envelope", name)
    return finish(fig, axes, f"{section}: every kind of run against one time axis")


__all__ = ["applies", "cost", "in_time", "measures", "representatives", "work_precision"]
