"""The report's figures (matplotlib, Agg): each function returns a Figure.

    >>> import analyze, analyze.figures as figures
    >>> run = analyze.load("recordings/pendulum_acceleration_RK45_rtol1e-06.mcap")
    >>> view = figures.view(run, analyze.measure(run))   # what is drawn of it: a few thousand points
    >>> figures.residuals_in_time([view], "pendulum").savefig("residuals.png")
    >>> figures.work_precision(entries, "pendulum")      # from summary entries alone

Figures are drawn from ``RunView``s, not from whole runs: a view keeps a few thousand points
of each curve (bucket maxima, so that no peak is lost), so the report holds one run's columns
at a time however many runs it covers, and a curve of 10^7 samples draws as fast as one of 10^3.
"""

from __future__ import annotations

from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from analyze.drift import PLOT_POINTS, RESIDUALS, Curve, Drift  # noqa: E402
from analyze.recordings import Recording  # noqa: E402

FLOOR = 1e-17  # |r| = 0 exactly is drawn at this floor on log axes
SOURCE_HORIZON = 10.0  # s: the source's pendulum runs
TRAJECTORY = {"pendulum": ("t", "x", "y"), "vehicle": ("x", "y")}  # the columns a trajectory draws


@dataclass(frozen=True)
class RunView:
    """What the figures draw of one run."""

    label: str  # ``variant``: the legend's name for it
    rtol: str
    t_end: float
    residuals: dict[str, Curve]  # max |r| per log-spaced bucket of time
    tension_error: Curve | None  # max |R - R_exact| per bucket of time
    trajectory: dict[str, np.ndarray]  # TRAJECTORY's columns, every k-th sample (the pendulum's first 10 s)


def view(recording: Recording, drift: Drift) -> RunView:
    """The run's ``RunView``, from its columns and its ``measure``."""
    data = recording.data
    if recording.model == "pendulum":
        data = data.iloc[:int(np.searchsorted(data["t"].to_numpy(), SOURCE_HORIZON, side="right"))]
    every = max(1, len(data) // (5 * PLOT_POINTS))  # smooth curves: a uniform subsample draws them faithfully
    return RunView(label=variant(recording), rtol=recording.metadata.get("rtol", ""),
                   t_end=float(recording.data["t"].iloc[-1]) if len(recording.data) else 0.0,
                   residuals=drift.curves, tension_error=drift.tension_curve,
                   trajectory={c: data[c].to_numpy()[::every].copy() for c in TRAJECTORY.get(recording.model, ())
                               if c in data})


def variant(entry_or_rec: dict | Recording) -> str:
    """A formulation and its options: 'velocity-naive (on_singular=lstsq)'."""
    if isinstance(entry_or_rec, Recording):
        options = {k[len("option."):]: v for k, v in entry_or_rec.metadata.items() if k.startswith("option.")}
        name = entry_or_rec.formulation
    else:
        options, name = entry_or_rec["options"], entry_or_rec["formulation"]
    shown = {k: v for k, v in options.items() if k == "on_singular"}  # the one option that changes the story
    return name + "".join(f" ({k}={v})" for k, v in shown.items())


def _colors(names):
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {name: cycle[i % len(cycle)] for i, name in enumerate(sorted(set(names)))}


def work_precision(entries: list[dict], model: str):
    """max |residual| against function evaluations, one line per formulation over its
    tolerance ladder (down and to the left is better)."""
    names = RESIDUALS[model]
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 4), squeeze=False)
    runs = [e for e in entries if e["model"] == model and e["status"] == "ok" and e["cost"]["nfev"]]
    colors = _colors(variant(e) for e in runs)
    for ax, name in zip(axes[0], names):
        for label in sorted(set(map(variant, runs))):
            line = sorted((e["cost"]["nfev"], max(e["residuals"][name]["max"] or 0, FLOOR))
                          for e in runs if variant(e) == label and name in e["residuals"])
            if line:
                ax.loglog(*zip(*line), "o-", color=colors[label], label=label, ms=4)
        ax.set_xlabel("function evaluations")
        ax.set_ylabel(f"max |{name}|")
        ax.set_title(name)
        ax.grid(True, which="major", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"{model}: work-precision")
    fig.tight_layout()
    return fig


def residuals_in_time(views: list[RunView], model: str):
    """|residual|(t) on log-log axes, the formulations overlaid (one tolerance)."""
    names = RESIDUALS[model]
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 4), squeeze=False)
    colors = _colors(v.label for v in views)
    for ax, name in zip(axes[0], names):
        for v in views:
            curve = v.residuals[name]
            keep = curve.t > 0
            ax.loglog(curve.t[keep], np.maximum(curve.peak[keep], FLOOR), color=colors[v.label], lw=0.6, alpha=0.5)
            ax.loglog(curve.t[keep], np.maximum(np.maximum.accumulate(curve.peak)[keep], FLOOR), color=colors[v.label],
                      lw=1.5, label=v.label)
        ax.set_xlim(left=max(v.t_end for v in views) * 1e-4)  # past the first steps
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"|{name}| (thin) and its envelope")
        ax.set_title(name)
        ax.grid(True, which="major", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    rtols = sorted({v.rtol for v in views})
    fig.suptitle(f"{model}: residuals in time, rtol {', '.join(rtols)}")
    fig.tight_layout()
    return fig


def trajectories(views: list[RunView], model: str):
    """As the source plots them: the pendulum's x(t), y(t) over the source's first 10 s
    (and its tension error against the exact one over the whole run); the car's path y(x)."""
    colors = _colors(v.label for v in views)
    if model == "pendulum":
        fig, axes = plt.subplots(3, 1, figsize=(10, 8))
        for v in views:
            first, c = v.trajectory, colors[v.label]
            axes[0].plot(first["t"], first["x"], color=c, lw=0.8, label=v.label)
            axes[1].plot(first["t"], first["y"], color=c, lw=0.8)
            if v.tension_error is not None:
                axes[2].semilogy(v.tension_error.t, np.maximum(v.tension_error.peak, FLOOR), color=c, lw=0.8)
        for ax, label in zip(axes, ("x [m]", "y [m] (down)", "|R - R_exact| [N]")):
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
        for ax in axes:
            ax.set_xlabel("t [s]")
        axes[0].legend(fontsize=7, ncol=3)
    else:
        fig, ax = plt.subplots(figsize=(7, 6))
        for v in views:
            ax.plot(v.trajectory["x"], v.trajectory["y"], color=colors[v.label], lw=1, label=v.label)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{model}: trajectories")
    fig.tight_layout()
    return fig
