"""Replay throughput: ``analyze replay`` (``send_columns``, a block of samples per call) against
the same entities logged one row at a time with ``rr.log``, both written to an .rrd in one run.

The recording is a synthetic pendulum swing (every recorded column present), so that the
benchmark measures the replay alone, not a simulation or the MCAP reader.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import rerun as rr

from analyze.description import describe
from analyze.recordings import Recording
from analyze.replay import APPLICATION_ID, TIMELINE, plotted, write_rrd
from simulate.models import MODELS

PENDULUM = MODELS["pendulum"]


def swing(samples: int, duration: float = 100.0) -> Recording:
    """A pendulum of length 1 swinging through +-0.5 rad, sampled ``samples`` times."""
    t = np.linspace(0.0, duration, samples)
    w = 2 * np.pi / 2.0
    angle, rate = 0.5 * np.sin(w * t), 0.5 * w * np.cos(w * t)
    x, y = np.sin(angle), np.cos(angle)
    data = pd.DataFrame({"t": t, "x": x, "y": y, "vx": rate * y, "vy": -rate * x,
                         "R": 9.81 * y + rate ** 2, "position_residual": np.zeros(samples),
                         "velocity_residual": np.zeros(samples), "energy": 0.5 * rate ** 2 - 9.81 * y})
    return Recording(path=Path("swing.mcap"), model="pendulum", data=data,
                     metadata={"model": "pendulum", "formulation": "synthetic"},
                     parameters={prm.name: prm.default for prm in PENDULUM.parameters},
                     model_description=describe(PENDULUM.description, PENDULUM.fields))


def _per_row(recording: Recording, path: Path) -> None:
    """The baseline: the replay's pendulum entities, one ``log`` call per entity and sample."""
    rec = rr.RecordingStream(APPLICATION_ID, make_default=False, make_thread_default=False)
    rec.save(path)
    data = recording.data
    columns = {name: data[name].to_numpy() for name in data.columns}
    for i in range(len(data)):
        xy = np.array([columns["x"][i], columns["y"][i]])
        previous = xy if i == 0 else np.array([columns["x"][i - 1], columns["y"][i - 1]])
        rec.set_time(TIMELINE, duration=columns["t"][i])
        rec.log("scene/run/links/cable", rr.LineStrips2D([[[0.0, 0.0], xy]]))
        rec.log("scene/run/bodies/mass", rr.Points2D([xy]))
        rec.log("scene/run/trails/mass", rr.LineStrips2D([[previous, xy]]))
        rec.log("scene/run/arrows/tension", rr.Arrows2D(origins=[xy], vectors=[-0.05 * columns["R"][i] * xy]))
        for quantity in plotted(recording.description):
            rec.log(f"plots/{quantity}/run", rr.Scalars(columns[quantity][i]))
    rec.flush()
    rec.disconnect()


def _throughput(replay, recording: Recording, folder: Path, repeat: int) -> float:
    best = np.inf
    for i in range(repeat):
        started = time.perf_counter()
        replay(recording, folder / f"bench{i}.rrd")
        best = min(best, time.perf_counter() - started)
    return len(recording.data) / best


def run(quick: bool = False, samples: int | None = None, per_row_samples: int | None = None) -> list[dict]:
    samples = samples or (100_000 if quick else 1_000_000)
    per_row_samples = per_row_samples or (1_000 if quick else 5_000)
    repeat = 1 if quick else 3
    with tempfile.TemporaryDirectory() as folder:
        ours = _throughput(lambda r, p: write_rrd([r], p), swing(samples), Path(folder), repeat)
        baseline = _throughput(_per_row, swing(per_row_samples), Path(folder), repeat)
    return [{"benchmark": f"replay to .rrd, {samples:.0e} samples", "driftlab": ours, "baseline": baseline,
             "unit": "samples/s", "ratio": ours / baseline,
             "against": f"the same entities, one rr.log per entity and sample ({per_row_samples} samples)"}]
