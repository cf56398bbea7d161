"""The report's figures (matplotlib, Agg): each function takes recordings and returns a Figure.

    >>> import analyze.figures as figures
    >>> fig = figures.work_precision(runs, entries, "pendulum")
    >>> fig.savefig("wp.png")
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from analyze.drift import RESIDUALS, envelope, exact_tension, residuals  # noqa: E402
from analyze.recordings import Recording  # noqa: E402

FLOOR = 1e-17  # |r| = 0 exactly is drawn at this floor on log axes
SOURCE_HORIZON = 10.0  # s: the source's pendulum runs
MAX_POINTS = 4000  # per line: a long run's samples are thinned to about this many


def variant(entry_or_rec) -> str:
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


def residuals_in_time(recordings: list[Recording], model: str):
    """|residual|(t) on log-log axes, the formulations overlaid (one tolerance)."""
    names = RESIDUALS[model]
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 4), squeeze=False)
    colors = _colors(map(variant, recordings))
    for ax, name in zip(axes[0], names):
        for rec in recordings:
            frame = residuals(rec)
            t, r = frame["t"].to_numpy(), np.abs(frame[name].to_numpy())
            keep = (t > 0) & (np.arange(t.size) % max(1, t.size // MAX_POINTS) == 0)  # drawing 48k points shows no more
            ax.loglog(t[keep], np.maximum(r[keep], FLOOR), color=colors[variant(rec)], lw=0.6, alpha=0.5)
            ax.loglog(t[keep], np.maximum(envelope(r)[keep], FLOOR), color=colors[variant(rec)], lw=1.5,
                      label=variant(rec))
        ax.set_xlim(left=max(float(rec.data["t"].iloc[-1]) for rec in recordings) * 1e-4)  # past the first steps
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"|{name}| (thin) and its envelope")
        ax.set_title(name)
        ax.grid(True, which="major", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    rtols = sorted({rec.metadata.get("rtol") for rec in recordings})
    fig.suptitle(f"{model}: residuals in time, rtol {', '.join(rtols)}")
    fig.tight_layout()
    return fig


def trajectories(recordings: list[Recording], model: str):
    """As the source plots them: the pendulum's x(t), y(t) over the source's first 10 s
    (and its tension error against the exact one over the whole run); the car's path y(x)."""
    colors = _colors(map(variant, recordings))
    if model == "pendulum":
        fig, axes = plt.subplots(3, 1, figsize=(10, 8))
        for rec in recordings:
            d, c = rec.data, colors[variant(rec)]
            first = d[d["t"] <= SOURCE_HORIZON]
            axes[0].plot(first["t"], first["x"], color=c, lw=0.8, label=variant(rec))
            axes[1].plot(first["t"], first["y"], color=c, lw=0.8)
            exact = exact_tension(rec)
            if exact is not None:
                axes[2].semilogy(d["t"], np.maximum(np.abs(d["R"] - exact), FLOOR), color=c, lw=0.8)
        for ax, label in zip(axes, ("x [m]", "y [m] (down)", "|R - R_exact| [N]")):
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
        for ax in axes:
            ax.set_xlabel("t [s]")
        axes[0].legend(fontsize=7, ncol=3)
    else:
        fig, ax = plt.subplots(figsize=(7, 6))
        for rec in recordings:
            ax.plot(rec.data["x"], rec.data["y"], color=colors[variant(rec)], lw=1, label=variant(rec))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{model}: trajectories")
    fig.tight_layout()
    return fig
