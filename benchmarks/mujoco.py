"""The cost of recording a MuJoCo run (simulate/mujoco.py): a 10^5-step four-bar
(examples/four-bar.xml) stepped by ``mj_step`` in a Python loop, with ``MujocoRecorder.sample()``
after every step (the file written whole, closing included), against the same loop without
it, timed alternately in the same run. The ratio is loop / recording overhead: at least 4
means the recording costs at most 0.25x MuJoCo's own loop (issue 22)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

STEPS = 100_000


def _loop(model, steps: int, path: Path | None) -> float:
    import mujoco

    from simulate.mujoco import MujocoRecorder

    data = mujoco.MjData(model)
    step = mujoco.mj_step
    start = time.perf_counter()
    if path is None:
        for _ in range(steps):
            step(model, data)
    else:
        with MujocoRecorder(model, data, path, overwrite=True) as recorder:
            sample = recorder.sample
            for _ in range(steps):
                step(model, data)
                sample()
    return time.perf_counter() - start


def run(quick: bool) -> list[dict]:
    from simulate.mujoco import load_model

    model = load_model(Path(__file__).resolve().parents[1] / "examples" / "four-bar.xml")
    steps = STEPS // 10 if quick else STEPS
    bare, recorded = [], []
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "four-bar.mcap"
        for _ in range(2 if quick else 5):  # alternately, so that the machine's load falls on both alike
            bare.append(_loop(model, steps, None))
            recorded.append(_loop(model, steps, path))
    loop, overhead = min(bare), min(recorded) - min(bare)
    print(f"mujoco: {steps} steps, mj_step loop {loop:.3f} s, recorded {min(recorded):.3f} s: "
          f"the recording costs {overhead / loop:.3f}x the loop")
    return [{"benchmark": f"mujoco record {steps:.0e} steps", "driftlab": overhead, "baseline": loop, "unit": "s",
             "ratio": loop / overhead if overhead > 0 else float("inf"),
             "against": "MuJoCo's own mj_step loop (driftlab: the recording's extra time; >= 4: at most 0.25x)"}]
